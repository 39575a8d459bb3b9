/* A C host that drives the loader shim (fmus/loader*.c) where it once failed: one test per defect, named on the
 * command line; each exits 0 when the shim behaved, 1 saying what it did instead (a crash or an exit of the
 * process is a failure too). Usage:
 *   shim_host TEST FMI UNZIPDIR MODEL_IDENTIFIER TOKEN SPEC
 * TEST: threads, systemexit, lasttraceback, fatal, afterfatal, escaped, nullarrays, nvalues, race, reset,
 * integer, format, retake (tests/test_shim_hardening.py says what each checks); or speed, which is no test
 * but prints the cost of a get, a set and a doStep. SPEC: the variables, as api.h reads them. */
#include <time.h>

#include "api.h"

static Api api;
static Spec spec;
static unsigned out_vr, in_vr, int_vr; /* a Real output, a Real input or parameter, an Integer parameter */

#define EXPECT(cond, ...)                                   \
    if (!(cond)) {                                          \
        fprintf(stderr, "FAILED %s:%d: ", __FILE__, __LINE__); \
        fprintf(stderr, __VA_ARGS__);                       \
        fprintf(stderr, "\n");                              \
        return 1;                                           \
    }

static void *started(const char *name) {
    void *c = inst_new(&api, name);
    if (c && initialise(&api, c, 0.0) > WARNING) return NULL;
    return c;
}

/* -- 1 and 9: threads ------------------------------------------------------------------------------------ */
static pthread_barrier_t barrier;
static int rounds_per_thread = 1;

static void *one_life(void *arg) {
    int *failed = arg;
    for (int r = 0; r < rounds_per_thread; r++) {
        pthread_barrier_wait(&barrier); /* all threads instantiate at once */
        char name[32];
        snprintf(name, sizeof name, "thread%p", (void *)&name);
        void *c = started(name);
        double y;
        int s = c ? OK : ERROR;
        for (int k = 0; c && k < 5 && s <= WARNING; k++) s = do_step(&api, c, k * 0.05, 0.05);
        if (c && s <= WARNING) s = get_real(&api, c, &out_vr, 1, &y, 1);
        if (c) terminate(&api, c), inst_free(&api, c);
        if (s > WARNING) *failed = 1;
    }
    return NULL;
}

static int threads(int n, int rounds, int first_in_main) {
    if (first_in_main) { /* the race on the count, not on the first load */
        void *c = inst_new(&api, "first");
        EXPECT(c, "instantiation failed");
        inst_free(&api, c);
    }
    pthread_t t[8];
    int failed[8] = {0};
    rounds_per_thread = rounds;
    pthread_barrier_init(&barrier, NULL, (unsigned)n);
    for (int i = 0; i < n; i++) pthread_create(&t[i], NULL, one_life, &failed[i]);
    for (int i = 0; i < n; i++) pthread_join(t[i], NULL);
    for (int i = 0; i < n; i++) EXPECT(!failed[i], "thread %d: an instance failed", i);
    return 0;
}

/* -- Python faults ----------------------------------------------------------------------------------------- */
/* the model's step raises an exception whose text cannot be made: __str__ raises `raised` */
static int inject_unprintable(const char *raised) {
    char code[2048];
    snprintf(code, sizeof code,
             "%s"
             "class Unprintable(Exception):\n"
             "    def __str__(self):\n"
             "        raise %s\n"
             "def broken(t, h):\n"
             "    raise Unprintable()\n"
             "found()[0].step = broken\n",
             PY_FOUND, raised);
    return py(code);
}

/* 2: SystemExit escapes the model's guard in doStep: an error of the instance, never an exit of the host */
static int systemexit(void) {
    void *c = started("systemexit");
    EXPECT(c, "instantiation failed");
    EXPECT(inject_unprintable("SystemExit(77)") == 0, "injection failed");
    int s = do_step(&api, c, 0.0, 0.05);
    EXPECT(s == ERROR, "doStep returned %d, not Error", s);
    EXPECT(strstr(log_last, "Unprintable"), "the logged reason does not name the exception: %s", log_last);
    EXPECT(py("import sys\nassert not hasattr(sys, 'last_value'), 'sys.last_value set'\n") == 0, "sys.last_* set");
    inst_free(&api, c);
    return 0;
}

/* 3: after a raised step nothing of the instance outlives its free (sys.last_traceback held it) */
static int lasttraceback(void) {
    void *c = started("lasttraceback");
    EXPECT(c, "instantiation failed");
    EXPECT(inject_unprintable("ValueError('no text')") == 0, "injection failed");
    EXPECT(do_step(&api, c, 0.0, 0.05) == ERROR, "doStep did not return Error");
    inst_free(&api, c);
    EXPECT(py("alive = found()\n"
              "import sys\n"
              "assert not alive, f'{len(alive)} instance(s) alive after free, held by ' \\\n"
              "    f'{[type(r).__name__ for r in gc.get_referrers(alive[0])]}'\n"
              "assert not hasattr(sys, 'last_traceback'), 'sys.last_traceback set'\n") == 0,
           "the instance outlived its free");
    return 0;
}

/* the runtime's Python fails in the call that passes the step's messages on (a Fatal of the runtime) */
static int inject_fatal(void) {
    char code[2048];
    snprintf(code, sizeof code,
             "%s"
             "def patch(i):\n"
             "    step = i.step\n"
             "    def chatty(t, h):\n"
             "        step(t, h)\n"
             "        i.report('a message, so the shim has the runtime pass it on')\n"
             "    def broken(*args):\n"
             "        raise RuntimeError('the runtime fails')\n"
             "    i.step = chatty\n"
             "    i.%s = broken\n"
             "patch(found()[0])\n",
             PY_FOUND, api.fmi == 2 ? "get_real" : "get_float64");
    return py(code);
}

/* 4: a Fatal logged during doStep is returned as Fatal */
static int fatal(void) {
    void *c = started("fatal");
    EXPECT(c, "instantiation failed");
    EXPECT(inject_fatal() == 0, "injection failed");
    int s = do_step(&api, c, 0.0, 0.05);
    EXPECT(s == FATAL, "doStep returned %d, not Fatal (worst logged %d: %s)", s, log_worst, log_last);
    inst_free(&api, c);
    return 0;
}

/* 5: after a Fatal every call but free answers Fatal without reaching the released Python; the process
 * goes on with new instances */
static int afterfatal(void) {
    void *c = started("afterfatal");
    EXPECT(c, "instantiation failed");
    EXPECT(inject_fatal() == 0, "injection failed");
    int first = do_step(&api, c, 0.0, 0.05); /* checked last: what follows it is the point here */
    EXPECT(py("import gc\ngc.collect()\n") == 0, "gc failed");
    double y;
    int i = 0;
    int s = do_step(&api, c, 0.05, 0.05);
    EXPECT(s == FATAL, "a doStep after Fatal returned %d", s);
    s = get_real(&api, c, &out_vr, 1, &y, 1);
    EXPECT(s == FATAL, "a get after Fatal returned %d", s);
    s = set_int(&api, c, &int_vr, 1, &i, 1);
    EXPECT(s == FATAL, "a set after Fatal returned %d", s);
    s = reset(&api, c);
    EXPECT(s == FATAL, "a reset after Fatal returned %d", s);
    s = terminate(&api, c);
    EXPECT(s == FATAL, "terminate after Fatal returned %d", s);
    EXPECT(first == FATAL, "the doStep that failed returned %d, not Fatal", first);
    inst_free(&api, c);
    void *d = started("after");
    EXPECT(d, "a new instance after a Fatal failed");
    for (int k = 0; k < 3; k++) EXPECT(do_step(&api, d, k * 0.05, 0.05) == OK, "a new instance's step failed");
    inst_free(&api, d);
    return 0;
}

/* 6: an exception that escapes the model's handlers fails the instance: later steps are refused */
static int escaped(void) {
    void *c = started("escaped");
    EXPECT(c, "instantiation failed");
    EXPECT(inject_unprintable("ValueError('no text')") == 0, "injection failed");
    EXPECT(do_step(&api, c, 0.0, 0.05) == ERROR, "the raising doStep did not return Error");
    EXPECT(py("found()[0].step = lambda t, h: None\n") == 0, "injection failed"); /* the model recovered */
    for (int k = 1; k < 4; k++) {
        int s = do_step(&api, c, k * 0.05, 0.05);
        EXPECT(s == ERROR, "doStep %d after the failure returned %d, not Error", k, s);
    }
    EXPECT(strstr(log_last, "earlier failure"), "the refusal does not say why: %s", log_last);
    EXPECT(reset(&api, c) <= WARNING, "reset failed");
    EXPECT(initialise(&api, c, 0.0) <= WARNING, "initialisation after reset failed");
    EXPECT(do_step(&api, c, 0.0, 0.05) == OK, "a step after reset was refused: %s", log_last);
    inst_free(&api, c);
    return 0;
}

/* 7: NULL arrays with n > 0 are refused with Error and a reason, never forwarded */
static int nullarrays(void) {
    void *c = started("nullarrays");
    EXPECT(c, "instantiation failed");
    double y[2];
    int i[2];
    unsigned vr[2] = {out_vr, out_vr};
    struct { const char *what; int status; } calls[10];
    int n = 0;
#define CALL(expr) log_clear(), calls[n].what = #expr, calls[n].status = (expr), n++
    CALL(get_real(&api, c, NULL, 2, y, 2));
    CALL(get_real(&api, c, vr, 2, NULL, 2));
    CALL(set_real(&api, c, NULL, 2, y, 2));
    CALL(set_real(&api, c, &in_vr, 1, NULL, 1));
    CALL(get_int(&api, c, NULL, 1, i, 1));
    CALL(get_int(&api, c, &int_vr, 1, NULL, 1));
    CALL(set_int(&api, c, &int_vr, 1, NULL, 1));
    CALL(get_bool(&api, c, NULL, 1, i, 1));
    if (api.fmi == 2) { /* the kind no variable has: checked the same */
        fmi2String text[1];
        CALL(api.gets2str(c, NULL, 1, text));
        CALL(api.sets2str(c, &out_vr, 1, NULL));
    }
    for (int k = 0; k < n; k++) EXPECT(calls[k].status == ERROR, "%s returned %d", calls[k].what, calls[k].status);
    EXPECT(strstr(log_last, "NULL"), "the refusal does not say why: %s", log_last);
    EXPECT(do_step(&api, c, 0.0, 0.05) == OK, "the instance is broken after the refusals");
    inst_free(&api, c);
    return 0;
}

/* 8: FMI 3.0 gets and sets with nValues != nValueReferences are refused, and nothing is left pending */
static int nvalues(void) {
    void *c = started("nvalues");
    EXPECT(c, "instantiation failed");
    double y[3] = {0.0, 0.0, 0.0};
    int i[3] = {0, 0, 0};
    EXPECT(get_real(&api, c, &out_vr, 1, y, 2) == ERROR, "getFloat64 with 2 values for 1 reference not Error");
    EXPECT(get_real(&api, c, &out_vr, 1, y, 0) == ERROR, "getFloat64 with 0 values for 1 reference not Error");
    EXPECT(get_int(&api, c, &int_vr, 1, i, 3) == ERROR, "getInt32 with 3 values for 1 reference not Error");
    EXPECT(set_real(&api, c, &in_vr, 1, y, 2) == ERROR, "setFloat64 with 2 values for 1 reference not Error");
    EXPECT(strstr(log_last, "value references"), "the refusal does not say why: %s", log_last);
    int s = do_step(&api, c, 0.0, 0.05);
    EXPECT(s == OK, "the next doStep returned %d: %s", s, log_last);
    inst_free(&api, c);
    return 0;
}

/* 10: fmi2Reset clears fmi2Terminated and the last successful time */
static int reset_status(void) {
    void *c = started("reset");
    EXPECT(c, "instantiation failed");
    EXPECT(do_step(&api, c, 0.0, 0.05) == OK, "doStep failed");
    EXPECT(do_step(&api, c, 0.05, -1.0) == ERROR, "a negative step was not refused");
    fmi2Boolean terminated = fmi2False;
    fmi2Real last = -1.0;
    EXPECT(api.bstatus2(c, fmi2Terminated, &terminated) == OK && terminated, "fmi2Terminated not set by the refusal");
    EXPECT(reset(&api, c) == OK, "reset failed");
    EXPECT(api.bstatus2(c, fmi2Terminated, &terminated) == OK, "fmi2GetBooleanStatus failed after reset");
    EXPECT(!terminated, "fmi2Terminated still set after reset");
    EXPECT(setup(&api, c, 2.5) == OK, "setup failed");
    EXPECT(api.rstatus2(c, fmi2LastSuccessfulTime, &last) == OK, "fmi2GetRealStatus failed");
    EXPECT(last == 2.5, "fmi2LastSuccessfulTime is %g after reset to start 2.5", last);
    EXPECT(enter_init(&api, c, 2.5) == OK && exit_init(&api, c) == OK, "initialisation after reset failed");
    EXPECT(do_step(&api, c, 2.5, 0.05) == OK, "doStep after reset failed");
    EXPECT(api.rstatus2(c, fmi2LastSuccessfulTime, &last) == OK && last == 2.55, "last successful time %g", last);
    inst_free(&api, c);
    return 0;
}

/* an Integer read of a value no Integer holds (NaN, out of range, a fraction) is refused, not converted */
static int integer(void) {
    void *c = started("integer");
    EXPECT(c, "instantiation failed");
    const char *bad[] = {"float('nan')", "float('inf')", "3e9", "-2147483649.0", "0.5"};
    for (size_t k = 0; k < sizeof bad / sizeof bad[0]; k++) {
        char code[1024];
        snprintf(code, sizeof code, "%sfound()[0].v._values[%u] = %s\n", PY_FOUND, int_vr, bad[k]);
        EXPECT(py(code) == 0, "injection failed");
        int v = 12345;
        int s = get_int(&api, c, &int_vr, 1, &v, 1);
        EXPECT(s == ERROR, "an Integer read of %s returned %d (value %d)", bad[k], s, v);
    }
    EXPECT(strstr(log_last, "whole number"), "the refusal does not say why: %s", log_last);
    inst_free(&api, c);
    return 0;
}

/* a message of the model's that looks like a format reaches the host as it is */
static int format(void) {
    void *c = started("format");
    EXPECT(c, "instantiation failed");
    char code[2048];
    snprintf(code, sizeof code,
             "%s"
             "def patch(i):\n"
             "    step = i.step\n"
             "    def chatty(t, h):\n"
             "        step(t, h)\n"
             "        i.log('100%%s of %%n the %%s%%s%%s%%s steps', %s.warning)\n"
             "    i.step = chatty\n"
             "patch(found()[0])\n",
             PY_FOUND, api.fmi == 2 ? "sys.modules[type(i).log.__module__].Fmi2Status"
                                    : "sys.modules[type(i).log.__module__].Fmi3Status");
    EXPECT(py(code) == 0, "injection failed");
    log_clear();
    EXPECT(do_step(&api, c, 0.0, 0.05) <= WARNING, "doStep failed");
    EXPECT(strcmp(log_last, "100%s of %n the %s%s%s%s steps") == 0, "the host got: %s", log_last);
    inst_free(&api, c);
    return 0;
}

/* a reset whose new Python did not take the table: the old step is never called, steps are refused */
static int retake(void) {
    void *c = started("retake");
    EXPECT(c, "instantiation failed");
    EXPECT(py(PY_FOUND) == 0 &&
           py("table = sys.modules[type(found()[0].v).__module__]\n"
              "table._shared_table = lambda *args: None\n") == 0, "injection failed");
    int s = reset(&api, c);
    EXPECT(py("gc.collect()\n") == 0, "gc failed");
    EXPECT(s == ERROR, "a reset that lost the table returned %d", s);
    initialise(&api, c, 0.0);
    s = do_step(&api, c, 0.0, 0.05);
    EXPECT(s == ERROR, "a step after the lost table returned %d", s);
    inst_free(&api, c);
    return 0;
}

/* Not a test: the cost of a get, a set and a doStep through the shim, in ns per call, each the best of 25
 * batches (the least disturbed by other processes), printed for comparing two builds of the shim. */
static double ns_now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return 1e9 * ts.tv_sec + ts.tv_nsec;
}

static int speed(void) {
    void *c = started("speed");
    EXPECT(c, "instantiation failed");
    unsigned outs[6], ins[6];
    size_t no = 0, ni = 0;
    for (size_t k = 0; k < spec.n; k++) {
        if (spec.v[k].kind == 'r' && spec.v[k].causality == 'o' && no < 6) outs[no++] = spec.v[k].vr;
        if (spec.v[k].kind == 'r' && spec.v[k].causality == 'i' && ni < 6) ins[ni++] = spec.v[k].vr;
    }
    double y[6] = {0}, best[3] = {1e300, 1e300, 1e300}, t = 0.0;
    const int batch[3] = {20000, 20000, 200};
    for (int round = 0; round < 25; round++) {
        for (int kind = 0; kind < 3; kind++) {
            if (kind == 1 && !ni) continue;
            double start = ns_now();
            for (int k = 0; k < batch[kind]; k++) {
                if (kind == 0) get_real(&api, c, outs, no, y, no);
                else if (kind == 1) set_real(&api, c, ins, ni, y, ni);
                else do_step(&api, c, t, 0.05), t += 0.05;
            }
            double each = (ns_now() - start) / batch[kind];
            if (each < best[kind]) best[kind] = each;
        }
    }
    printf("speed: get of %zu Reals %.1f ns, set of %zu Reals %.1f ns, doStep %.0f ns\n", no, best[0], ni,
           ni ? best[1] : 0.0, best[2]);
    inst_free(&api, c);
    return 0;
}

int main(int argc, char **argv) {
    if (argc != 7) {
        fprintf(stderr, "usage: shim_host TEST FMI UNZIPDIR MODEL_IDENTIFIER TOKEN SPEC\n");
        return 2;
    }
    const char *test = argv[1];
    if (!api_open(&api, atoi(argv[2]), argv[3], argv[4], argv[5]) || !spec_read(&spec, argv[6])) return 2;
    long o = spec_find(&spec, 'r', 'o'), in = spec_find(&spec, 'r', 'i'), n = spec_find(&spec, 'i', 0);
    out_vr = (unsigned)o, in_vr = (unsigned)(in >= 0 ? in : spec_find(&spec, 'r', 'p')), int_vr = (unsigned)n;
    if (o < 0 || n < 0) {
        fprintf(stderr, "the FMU has no Real output or no Integer\n");
        return 2;
    }
    int failed = strcmp(test, "threads") == 0         ? threads(2, 1, 0)
                 : strcmp(test, "race") == 0          ? threads(4, 3, 1)
                 : strcmp(test, "systemexit") == 0    ? systemexit()
                 : strcmp(test, "lasttraceback") == 0 ? lasttraceback()
                 : strcmp(test, "fatal") == 0         ? fatal()
                 : strcmp(test, "afterfatal") == 0    ? afterfatal()
                 : strcmp(test, "escaped") == 0       ? escaped()
                 : strcmp(test, "nullarrays") == 0    ? nullarrays()
                 : strcmp(test, "nvalues") == 0       ? nvalues()
                 : strcmp(test, "reset") == 0         ? reset_status()
                 : strcmp(test, "integer") == 0       ? integer()
                 : strcmp(test, "format") == 0        ? format()
                 : strcmp(test, "retake") == 0        ? retake()
                 : strcmp(test, "speed") == 0         ? speed()
                                                      : 2;
    if (failed == 2) fprintf(stderr, "no test %s\n", test);
    if (!failed) printf("passed %s\n", test);
    fflush(stdout);
    return failed;
}
