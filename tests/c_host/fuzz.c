/* A seeded, bounded fuzzer of an FMU's binary, in FMI 2.0 or 3.0: random sequences of calls with random
 * arguments (out of order, bad and mixed value references, wrong kinds, NULL arrays, nValues != nValueReferences,
 * absurd start times and steps, NaN and infinite values, reset, state save, restore and serialisation). Each
 * status is checked against a model of the FMI state machine as this project's FMUs keep it (docs/shim.md):
 *   - a call the state or the arguments forbid returns Error, any other OK (or Warning) -- except a valid step
 *     or exitInitializationMode, which may fail (Error) on what the random values made of the model, and then
 *     every later step is refused with Error until reset;
 *   - a state restored gives back the outputs it was saved with, bit for bit;
 *   - nothing returns Fatal, Discard or a status outside 0..4; nothing crashes (the test reads the exit) or
 *     hangs (an alarm ends the process after HANG_SECONDS in one sequence).
 * Usage: fuzz FMI UNZIPDIR MODEL_IDENTIFIER TOKEN SPEC SEED SEQUENCES LENGTH
 * A sequence starts on a new instance or a reset one and makes LENGTH calls. Exit 0 with a summary line,
 * 1 with the sequence and the calls that broke the model, 3 on a hang. */
#include <signal.h>
#include <time.h>
#include <unistd.h>

#include "api.h"

#define HANG_SECONDS 30
#define SAVED 2

static Api api;
static Spec spec;
static unsigned long long rng;
static long sequence;

static unsigned long long next(void) { /* xorshift64*: the same sequences from the same seed, anywhere */
    rng ^= rng >> 12, rng ^= rng << 25, rng ^= rng >> 27;
    return rng * 2685821657736338717ULL;
}
static int pick(int n) { return (int)(next() % (unsigned long long)n); }
static int chance(int percent) { return pick(100) < percent; }

static char history[32][160]; /* the last calls, for the report */
static long calls;

static void note(const char *format, ...) {
    va_list args;
    va_start(args, format);
    vsnprintf(history[calls % 32], sizeof history[0], format, args);
    va_end(args);
    calls++;
}


/* a crash or a hang: the calls that led to it, then the signal's default or exit 3 (the test reads the exit) */
static void crashed(int sig) {
    char line[200];
    int n = snprintf(line, sizeof line, "%s (signal %d) in sequence %ld; the last calls, oldest first:\n",
                     sig == SIGALRM ? "HANG" : "CRASH", sig, sequence);
    write(2, line, (size_t)n);
    for (long k = calls > 32 ? calls - 32 : 0; k < calls; k++) {
        n = snprintf(line, sizeof line, "  %s\n", history[k % 32]);
        write(2, line, (size_t)n);
    }
    if (sig == SIGALRM) _exit(3);
    signal(sig, SIG_DFL);
    raise(sig);
}

static int broke(const char *why, int status) {
    fprintf(stderr, "BROKEN in sequence %ld: %s (status %d); the last calls, oldest first:\n", sequence, why, status);
    for (long k = calls > 32 ? calls - 32 : 0; k < calls; k++) fprintf(stderr, "  %s\n", history[k % 32]);
    fprintf(stderr, "  last message: %s\n", log_last);
    return 1;
}

/* -- the model of the instance --------------------------------------------------------------------------- */
enum { INSTANTIATED, INITIALIZATION, STEPPING, TERMINATED };
typedef struct {
    int phase, failed;
    double t;
    double outputs[64];
} Model;
typedef struct {
    void *state;
    Model model;
} Saved;

static unsigned outputs[64], last_vr;
static size_t n_outputs;
static long counts[5];

/* a value reference: mostly one of `kind`, sometimes another kind's or one that names nothing */
static unsigned some_vr(char kind, char causality, int *valid, int setting) {
    int r = pick(100);
    if (r < 8) {
        *valid = 0;
        return r < 2 ? 0xFFFFFFFFu : last_vr + 1 + (unsigned)pick(1000); /* past the table, from its end on */
    }
    size_t start = (size_t)pick((int)spec.n);
    for (size_t k = 0; k < spec.n; k++) {
        const Var *v = &spec.v[(start + k) % spec.n];
        if (r < 15 && v->kind != kind) return *valid = 0, v->vr; /* the wrong kind */
        if (setting && v->variability == 'k') continue; /* left at its start value (tests/hosts.py, FUZZ_UNSET) */
        if (r >= 15 && v->kind == kind && (!causality || v->causality == causality)) return *valid = 1, v->vr;
    }
    *valid = 0;
    return 0xFFFFFFFEu;
}

static const Var *var_of(unsigned vr) {
    for (size_t k = 0; k < spec.n; k++)
        if (spec.v[k].vr == vr) return &spec.v[k];
    return NULL;
}

/* whether the FMU takes a set of `vr` in `phase`: inputs always, parameters until initialised, tunable ones after */
static int settable(unsigned vr, int phase) {
    const Var *v = var_of(vr);
    if (!v || v->causality == 'o' || v->causality == 'n') return 0; /* FMI 3.0's time: only by enterInitializationMode */
    return v->causality == 'i' || phase <= INITIALIZATION || v->variability == 't';
}

static double some_double(void) {
    static const double odd[] = {NAN, INFINITY, -INFINITY, 1e300, -1e300, 1e-300, 0.0, -0.0, 3e9, 2147483647.0};
    return chance(85) ? (pick(2001) - 1000) / 100.0 : odd[pick(sizeof odd / sizeof odd[0])];
}

#define EXPECT(cond, why)                            \
    if (!(cond)) return broke(why, s)
#define CLASS(s) ((s) <= WARNING ? OK : (s))

static int read_outputs(void *c, double *v) {
    return get_real(&api, c, outputs, n_outputs, v, n_outputs);
}

static double spent[16]; /* seconds per kind of call, printed with FUZZ_PROFILE set, to tune the test's bounds */
static long made_of[16];
static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static int call(void *c, Model *m, Saved saved[SAVED], int op);

/* How often each kind of call (the cases of call()) is made, out of their sum: the costly ones (a reset makes
 * the model's Python anew, a state restored unpickles the model's objects) less often, so that the test's
 * thousands of sequences fit in its time; FMI 3.0 has no kind 14. */
static const int WEIGHT[15] = {6, 4, 4, 24, 24, 24, 22, 22, 22, 22, 4, 4, 4, 1, 13};

/* one call at random on instance `c` (modelled by `m`); 0 if the status was the one the model allows */
static int one_call(void *c, Model *m, Saved saved[SAVED]) {
    int kinds = api.fmi == 2 ? 15 : 14, total = 0, op = 0;
    for (int k = 0; k < kinds; k++) total += WEIGHT[k];
    for (int r = pick(total); r >= WEIGHT[op]; op++) r -= WEIGHT[op];
    double start = now();
    int broken = call(c, m, saved, op);
    spent[op] += now() - start, made_of[op]++;
    return broken;
}

static int call(void *c, Model *m, Saved saved[SAVED], int op) {
    int s = OK;
    unsigned vr[6];
    size_t n = (size_t)pick(6);
    int all_valid = 1;
    char kind = "rrrib"[pick(5)];
    for (size_t k = 0; k < n; k++) {
        int valid;
        vr[k] = some_vr(kind, 0, &valid, op == 8 || op == 9);
        all_valid &= valid;
    }
    int null_array = n > 0 && chance(5);
    size_t nv = api.fmi == 3 && chance(5) ? n + 1 - (size_t)pick(2) * 2 * (n > 0) : n; /* n+1 or n-1 */
    int shape_ok = !null_array && nv == n;
    switch (op) {
    case 0: { /* setupExperiment (FMI 3.0: nothing) / the start time */
        double t0 = chance(90) ? pick(100) / 10.0 : some_double();
        note("setup(t0=%g)", t0);
        s = setup(&api, c, t0);
        if (api.fmi == 2) {
            EXPECT(CLASS(s) == (m->phase == INSTANTIATED && isfinite(t0) ? OK : ERROR), "setupExperiment");
            if (s == OK) m->t = t0;
        }
        break;
    }
    case 1: {
        double t0 = api.fmi == 3 ? pick(100) / 10.0 : m->t;
        note("enterInitializationMode(t0=%g)", t0);
        s = enter_init(&api, c, t0);
        EXPECT(CLASS(s) == (m->phase == INSTANTIATED ? OK : ERROR), "enterInitializationMode");
        if (s == OK) m->phase = INITIALIZATION, m->t = t0;
        break;
    }
    case 2:
        note("exitInitializationMode");
        s = exit_init(&api, c);
        if (m->phase != INITIALIZATION) {
            EXPECT(s == ERROR, "exitInitializationMode out of order");
        } else {
            EXPECT(CLASS(s) == OK || s == ERROR, "exitInitializationMode");
            m->phase = STEPPING; /* even when the model refused its parameters: then it refuses to step */
            m->failed = s == ERROR;
        }
        break;
    case 3:
    case 4:
    case 5: { /* doStep, mostly a good one */
        static const double absurd[] = {-0.05, 0.0, NAN, INFINITY, -INFINITY, 1e300, 1e-300, 1e6, 5e-324};
        double h = chance(80) ? 0.05 * (1 + pick(3)) : absurd[pick(sizeof absurd / sizeof absurd[0])];
        double t = chance(95) ? m->t : some_double();
        note("doStep(t=%g, h=%g)", t, h);
        s = do_step(&api, c, t, h);
        int valid = h > 0.0 && isfinite(h) && isfinite(t);
        if (m->phase != STEPPING || m->failed || !valid) {
            EXPECT(s == ERROR, "a doStep the state or its arguments forbid");
        } else {
            EXPECT(CLASS(s) == OK || s == ERROR, "doStep");
            if (s == ERROR) m->failed = 1;
            else m->t = t + h;
        }
        break;
    }
    case 6:
    case 7: { /* get */
        double d[8];
        int i[8];
        note("get%c(n=%zu, nv=%zu, null=%d, valid=%d)", kind, n, nv, null_array, all_valid);
        if (kind == 'r') s = get_real(&api, c, null_array && chance(50) ? NULL : vr, n, null_array ? NULL : d, nv);
        else if (kind == 'i') s = get_int(&api, c, null_array ? NULL : vr, n, i, nv);
        else s = get_bool(&api, c, null_array ? NULL : vr, n, i, nv);
        EXPECT(CLASS(s) == (all_valid && shape_ok ? OK : ERROR), "get");
        break;
    }
    case 8:
    case 9: { /* set */
        double d[8];
        int i[8];
        int allowed = all_valid && shape_ok;
        for (size_t k = 0; k < n; k++) {
            allowed &= settable(vr[k], m->phase);
            d[k] = some_double(), i[k] = chance(50) ? pick(5) : (int)next();
        }
        const Var *alone = n == 1 ? var_of(vr[0]) : NULL;
        if (alone && alone->causality == 'n' && kind == 'r' && shape_ok) /* FMI 3.0's time alone: the start time */
            allowed = m->phase == INSTANTIATED && isfinite(d[0]);
        note("set%c(n=%zu, nv=%zu, null=%d, valid=%d, settable=%d)", kind, n, nv, null_array, all_valid, allowed);
        if (kind == 'r') s = set_real(&api, c, vr, n, null_array ? NULL : d, nv);
        else if (kind == 'i') s = set_int(&api, c, null_array ? NULL : vr, n, i, nv);
        else s = set_bool(&api, c, vr, n, null_array ? NULL : i, nv);
        EXPECT(CLASS(s) == (allowed ? OK : ERROR), "set");
        break;
    }
    case 10: { /* save a state, sometimes through its bytes */
        int slot = pick(SAVED);
        note("getFMUState(slot %d)", slot);
        if (saved[slot].state) {
            EXPECT((s = free_state(&api, c, &saved[slot].state)) == OK, "freeFMUState");
            EXPECT(!saved[slot].state, "freeFMUState left the state's pointer set");
        }
        s = get_state(&api, c, &saved[slot].state);
        EXPECT(s == OK, "getFMUState");
        if (chance(50)) {
            void *copy = NULL;
            s = state_round_trip(&api, c, saved[slot].state, &copy);
            EXPECT(s == OK, "serialize/deserializeFMUState");
            EXPECT((s = free_state(&api, c, &saved[slot].state)) == OK, "freeFMUState");
            saved[slot].state = copy;
        }
        saved[slot].model = *m;
        EXPECT((s = read_outputs(c, saved[slot].model.outputs)) == OK, "a get of the outputs");
        break;
    }
    case 11: { /* restore one */
        int slot = pick(SAVED);
        if (!saved[slot].state) break;
        note("setFMUState(slot %d)", slot);
        s = set_state(&api, c, saved[slot].state);
        EXPECT(s == OK, "setFMUState");
        *m = saved[slot].model;
        double now[64];
        EXPECT((s = read_outputs(c, now)) == OK, "a get of the outputs");
        EXPECT(memcmp(now, m->outputs, n_outputs * sizeof now[0]) == 0, "a restored state's outputs differ");
        break;
    }
    case 12:
        note("terminate");
        s = terminate(&api, c);
        EXPECT(m->phase != STEPPING || s == OK, "terminate");
        EXPECT(CLASS(s) == OK || s == ERROR, "terminate");
        if (s == OK) m->phase = TERMINATED;
        break;
    case 13:
        note("reset");
        s = reset(&api, c);
        EXPECT(s == OK, "reset");
        m->phase = INSTANTIATED, m->failed = 0, m->t = 0.0;
        break;
    case 14: { /* FMI 2.0's status of the last step */
        fmi2Boolean terminated = 7;
        fmi2Real last = NAN;
        note("getBooleanStatus/getRealStatus");
        s = api.bstatus2(c, fmi2Terminated, &terminated);
        EXPECT(s == OK && (terminated == fmi2True || terminated == fmi2False), "fmi2GetBooleanStatus");
        s = api.rstatus2(c, fmi2LastSuccessfulTime, &last);
        EXPECT(s == OK && isfinite(last), "fmi2GetRealStatus");
        break;
    }
    }
    if (s >= 0 && s <= FATAL) counts[s]++;
    EXPECT(s >= OK && s <= ERROR && s != DISCARD, "a status other than OK, Warning or Error");
    return 0;
}

int main(int argc, char **argv) {
    if (argc != 9) {
        fprintf(stderr, "usage: fuzz FMI UNZIPDIR MODEL_IDENTIFIER TOKEN SPEC SEED SEQUENCES LENGTH\n");
        return 2;
    }
    if (!api_open(&api, atoi(argv[1]), argv[2], argv[3], argv[4]) || !spec_read(&spec, argv[5])) return 2;
    rng = strtoull(argv[6], NULL, 10) * 2654435761ULL + 88172645463325252ULL;
    long sequences = atol(argv[7]), length = atol(argv[8]);
    for (size_t k = 0; k < spec.n; k++)
        if (spec.v[k].vr > last_vr) last_vr = spec.v[k].vr;
    for (size_t k = 0; k < spec.n && n_outputs < 64; k++)
        if (spec.v[k].causality == 'o' && spec.v[k].kind == 'r') outputs[n_outputs++] = spec.v[k].vr;
    log_quiet = 1;
    signal(SIGALRM, crashed);
    signal(SIGSEGV, crashed);
    signal(SIGABRT, crashed);
    signal(SIGBUS, crashed);
    void *c = NULL;
    Model m;
    Saved saved[SAVED] = {{NULL, {0}}, {NULL, {0}}};
    long made = 0;
    for (sequence = 0; sequence < sequences; sequence++) {
        alarm(HANG_SECONDS);
        int s = OK;
        /* most sequences go on from where the last one left the instance; some on a new one or a reset one */
        int fresh = !c || pick(1000) < 5, renew = fresh || chance(2);
        if (fresh) {
            for (int k = 0; c && k < SAVED; k++)
                if (saved[k].state) free_state(&api, c, &saved[k].state);
            if (c) note("freeInstance"), inst_free(&api, c);
            note("instantiate");
            c = inst_new(&api, "fuzzed");
            made++;
            EXPECT(c, "instantiation");
        } else if (renew) {
            note("reset");
            EXPECT((s = reset(&api, c)) == OK, "reset");
        }
        if (renew) m.phase = INSTANTIATED, m.failed = 0, m.t = 0.0;
        if (chance(3)) { /* the instance argument itself: FMI forbids NULL, the FMU answers Error */
            note("doStep(NULL)");
            EXPECT((s = do_step(&api, NULL, 0.0, 0.05)) == ERROR, "a doStep of no instance");
        }
        if (renew && chance(70)) { /* as a host begins, so that the calls after initialisation are reached */
            note("initialise");
            s = initialise(&api, c, 0.0);
            EXPECT(s == OK, "initialisation with the start values");
            m.phase = STEPPING;
        }
        for (long k = 0; k < length; k++)
            if (one_call(c, &m, saved)) return 1;
    }
    alarm(0);
    for (int k = 0; c && k < SAVED; k++)
        if (saved[k].state) free_state(&api, c, &saved[k].state);
    if (c) inst_free(&api, c);
    printf("fuzz fmi%d %s seed %s: %ld sequences, %ld calls, %ld instances; OK %ld, Warning %ld, Error %ld\n",
           api.fmi, argv[3], argv[6], sequences, calls, made, counts[OK], counts[WARNING], counts[ERROR]);
    for (int op = 0; getenv("FUZZ_PROFILE") && op < 16; op++)
        if (made_of[op]) fprintf(stderr, "call kind %2d: %6ld calls, %8.1f us each\n", op, made_of[op],
                                 1e6 * spent[op] / made_of[op]);
    return 0;
}
