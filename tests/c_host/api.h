/* One interface over an FMU's FMI 2.0 or FMI 3.0 co-simulation binary, for the C hosts that drive the shim
 * hard (shim_host.c: a test per defect of the shim's past; fuzz.c: random call sequences). Statuses are
 * OK 0, Warning 1, Discard 2, Error 3, Fatal 4 in both versions. Header only: each host is one file.
 *
 * The FMU's variables come from a spec file tests/hosts.py writes, one line per variable:
 *   VR KIND CAUSALITY VARIABILITY   (KIND r, i or b; CAUSALITY o, i, p or n (independent); VARIABILITY t tunable, f fixed, c continuous,
 *                                  k a parameter the fuzzer leaves at its start value)
 * The host also reaches the FMU's Python (the shim puts libpython in the global scope) to inject faults the
 * model's own code never makes: py() runs Python code with the GIL, in __main__. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"
#include "fmi3FunctionTypes.h"

enum { OK = 0, WARNING = 1, DISCARD = 2, ERROR = 3, FATAL = 4 };

/* -- what the FMU logged: the last message and the worst status since log_clear() ------------------- */
static pthread_mutex_t log_lock = PTHREAD_MUTEX_INITIALIZER;
static char log_last[16384];
static int log_worst = -1;
static int log_quiet = 0; /* 1: keep messages off stderr (the fuzzer's millions of refusals) */

static void log_clear(void) {
    pthread_mutex_lock(&log_lock);
    log_last[0] = '\0';
    log_worst = -1;
    pthread_mutex_unlock(&log_lock);
}

static void log_keep(int status, const char *text) {
    pthread_mutex_lock(&log_lock);
    snprintf(log_last, sizeof log_last, "%s", text);
    if (status > log_worst) log_worst = status;
    pthread_mutex_unlock(&log_lock);
    if (!log_quiet) fprintf(stderr, "[status=%d] %s\n", status, text);
}

/* FMI 2.0 hosts read the message as a printf format, as the standard says */
static void logger2(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                    fmi2String message, ...) {
    char text[16384];
    va_list args;
    va_start(args, message);
    vsnprintf(text, sizeof text, message ? message : "", args);
    va_end(args);
    (void)env, (void)instance, (void)category;
    log_keep((int)status, text);
}

static void logger3(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)env, (void)category;
    log_keep((int)status, message ? message : "");
}

/* -- the FMU's variables ----------------------------------------------------------------------------- */
typedef struct {
    unsigned vr;
    char kind, causality, variability;
} Var;

typedef struct {
    Var *v;
    size_t n;
} Spec;

static int spec_read(Spec *spec, const char *path) {
    FILE *file = fopen(path, "r");
    if (!file) return 0;
    spec->v = NULL;
    spec->n = 0;
    Var var;
    while (fscanf(file, "%u %c %c %c", &var.vr, &var.kind, &var.causality, &var.variability) == 4) {
        spec->v = realloc(spec->v, (spec->n + 1) * sizeof *spec->v);
        spec->v[spec->n++] = var;
    }
    fclose(file);
    return spec->n > 0;
}

/* the value reference of the first variable of `kind` and `causality` (0: any), or -1 */
static long spec_find(const Spec *spec, char kind, char causality) {
    for (size_t i = 0; i < spec->n; i++)
        if (spec->v[i].kind == kind && (!causality || spec->v[i].causality == causality)) return spec->v[i].vr;
    return -1;
}

/* -- the binary ---------------------------------------------------------------------------------------- */
typedef struct {
    int fmi;
    void *lib;
    const char *dir, *token;
    /* FMI 2.0 */
    fmi2InstantiateTYPE *i2;
    fmi2SetupExperimentTYPE *setup2;
    fmi2EnterInitializationModeTYPE *enter2;
    fmi2ExitInitializationModeTYPE *exit2;
    fmi2DoStepTYPE *step2;
    fmi2GetRealTYPE *getr2;
    fmi2SetRealTYPE *setr2;
    fmi2GetIntegerTYPE *geti2;
    fmi2SetIntegerTYPE *seti2;
    fmi2GetBooleanTYPE *getb2;
    fmi2SetBooleanTYPE *setb2;
    fmi2TerminateTYPE *term2;
    fmi2ResetTYPE *reset2;
    fmi2FreeInstanceTYPE *free2;
    fmi2GetFMUstateTYPE *gets2;
    fmi2SetFMUstateTYPE *sets2;
    fmi2FreeFMUstateTYPE *frees2;
    fmi2SerializedFMUstateSizeTYPE *size2;
    fmi2SerializeFMUstateTYPE *ser2;
    fmi2DeSerializeFMUstateTYPE *deser2;
    fmi2GetBooleanStatusTYPE *bstatus2;
    fmi2GetRealStatusTYPE *rstatus2;
    fmi2GetStringTYPE *gets2str;
    fmi2SetStringTYPE *sets2str;
    /* FMI 3.0 */
    fmi3InstantiateCoSimulationTYPE *i3;
    fmi3EnterInitializationModeTYPE *enter3;
    fmi3ExitInitializationModeTYPE *exit3;
    fmi3DoStepTYPE *step3;
    fmi3GetFloat64TYPE *getr3;
    fmi3SetFloat64TYPE *setr3;
    fmi3GetInt32TYPE *geti3;
    fmi3SetInt32TYPE *seti3;
    fmi3GetBooleanTYPE *getb3;
    fmi3SetBooleanTYPE *setb3;
    fmi3TerminateTYPE *term3;
    fmi3ResetTYPE *reset3;
    fmi3FreeInstanceTYPE *free3;
    fmi3GetFMUStateTYPE *gets3;
    fmi3SetFMUStateTYPE *sets3;
    fmi3FreeFMUStateTYPE *frees3;
    fmi3SerializedFMUStateSizeTYPE *size3;
    fmi3SerializeFMUStateTYPE *ser3;
    fmi3DeserializeFMUStateTYPE *deser3;
} Api;

#define SYM(field, name)                                                    \
    if (!(api->field = (void *)dlsym(api->lib, #name))) {                   \
        fprintf(stderr, "missing %s\n", #name);                             \
        return 0;                                                           \
    }

/* dlopen <dir>/binaries/<platform>/<id>.so of FMI version `fmi` */
static int api_open(Api *api, int fmi, const char *dir, const char *id, const char *token) {
    char path[4096];
    memset(api, 0, sizeof *api);
    api->fmi = fmi, api->dir = dir, api->token = token;
    snprintf(path, sizeof path, "%s/binaries/%s/%s.so", dir, fmi == 2 ? "linux64" : "x86_64-linux", id);
    api->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!api->lib) {
        fprintf(stderr, "dlopen: %s\n", dlerror());
        return 0;
    }
    if (fmi == 2) {
        SYM(i2, fmi2Instantiate) SYM(setup2, fmi2SetupExperiment) SYM(enter2, fmi2EnterInitializationMode)
        SYM(exit2, fmi2ExitInitializationMode) SYM(step2, fmi2DoStep) SYM(getr2, fmi2GetReal)
        SYM(setr2, fmi2SetReal) SYM(geti2, fmi2GetInteger) SYM(seti2, fmi2SetInteger) SYM(getb2, fmi2GetBoolean)
        SYM(setb2, fmi2SetBoolean) SYM(term2, fmi2Terminate) SYM(reset2, fmi2Reset) SYM(free2, fmi2FreeInstance)
        SYM(gets2, fmi2GetFMUstate) SYM(sets2, fmi2SetFMUstate) SYM(frees2, fmi2FreeFMUstate)
        SYM(size2, fmi2SerializedFMUstateSize) SYM(ser2, fmi2SerializeFMUstate)
        SYM(deser2, fmi2DeSerializeFMUstate) SYM(bstatus2, fmi2GetBooleanStatus) SYM(rstatus2, fmi2GetRealStatus)
        SYM(gets2str, fmi2GetString) SYM(sets2str, fmi2SetString)
    } else {
        SYM(i3, fmi3InstantiateCoSimulation) SYM(enter3, fmi3EnterInitializationMode)
        SYM(exit3, fmi3ExitInitializationMode) SYM(step3, fmi3DoStep) SYM(getr3, fmi3GetFloat64)
        SYM(setr3, fmi3SetFloat64) SYM(geti3, fmi3GetInt32) SYM(seti3, fmi3SetInt32) SYM(getb3, fmi3GetBoolean)
        SYM(setb3, fmi3SetBoolean) SYM(term3, fmi3Terminate) SYM(reset3, fmi3Reset) SYM(free3, fmi3FreeInstance)
        SYM(gets3, fmi3GetFMUState) SYM(sets3, fmi3SetFMUState) SYM(frees3, fmi3FreeFMUState)
        SYM(size3, fmi3SerializedFMUStateSize) SYM(ser3, fmi3SerializeFMUState)
        SYM(deser3, fmi3DeserializeFMUState)
    }
    return 1;
}

static fmi2CallbackFunctions callbacks2 = {logger2, calloc, free, NULL, NULL};

static void *inst_new(const Api *api, const char *name) {
    char where[4200];
    if (api->fmi == 2) {
        snprintf(where, sizeof where, "file://%s/resources", api->dir);
        return api->i2(name, fmi2CoSimulation, api->token, where, &callbacks2, fmi2False, fmi2False);
    }
    snprintf(where, sizeof where, "%s/resources/", api->dir);
    return api->i3(name, api->token, where, fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0, NULL, logger3,
                   NULL);
}

static int setup(const Api *a, void *c, double t0) { return a->fmi == 2 ? a->setup2(c, 0, 0.0, t0, 0, 0.0) : OK; }
/* FMI 3.0 takes the start time here, FMI 2.0 in setup() */
static int enter_init(const Api *a, void *c, double t0) {
    return a->fmi == 2 ? a->enter2(c) : a->enter3(c, false, 0.0, t0, false, 0.0);
}
static int exit_init(const Api *a, void *c) { return a->fmi == 2 ? a->exit2(c) : a->exit3(c); }
static int initialise(const Api *a, void *c, double t0) {
    int s = setup(a, c, t0);
    int e = enter_init(a, c, t0);
    int x = exit_init(a, c);
    return s > e ? (s > x ? s : x) : (e > x ? e : x);
}
static int do_step(const Api *a, void *c, double t, double h) {
    if (a->fmi == 2) return a->step2(c, t, h, fmi2True);
    bool event, terminate, early;
    double reached;
    return a->step3(c, t, h, true, &event, &terminate, &early, &reached);
}
/* `nv` is FMI 3.0's nValues; FMI 2.0 has none */
static int get_real(const Api *a, void *c, const unsigned *vr, size_t n, double *v, size_t nv) {
    return a->fmi == 2 ? a->getr2(c, vr, n, v) : a->getr3(c, vr, n, v, nv);
}
static int set_real(const Api *a, void *c, const unsigned *vr, size_t n, const double *v, size_t nv) {
    return a->fmi == 2 ? a->setr2(c, vr, n, v) : a->setr3(c, vr, n, v, nv);
}
static int get_int(const Api *a, void *c, const unsigned *vr, size_t n, int *v, size_t nv) {
    return a->fmi == 2 ? a->geti2(c, vr, n, v) : a->geti3(c, vr, n, v, nv);
}
static int set_int(const Api *a, void *c, const unsigned *vr, size_t n, const int *v, size_t nv) {
    return a->fmi == 2 ? a->seti2(c, vr, n, v) : a->seti3(c, vr, n, v, nv);
}
/* Booleans as int (fmi2Boolean) either way; NULL `v` passes as NULL */
static int get_bool(const Api *a, void *c, const unsigned *vr, size_t n, int *v, size_t nv) {
    if (a->fmi == 2) return a->getb2(c, vr, n, v);
    bool b[64];
    int s = a->getb3(c, vr, n, v ? b : NULL, nv);
    for (size_t i = 0; v && i < nv && i < 64; i++) v[i] = b[i];
    return s;
}
static int set_bool(const Api *a, void *c, const unsigned *vr, size_t n, const int *v, size_t nv) {
    if (a->fmi == 2) return a->setb2(c, vr, n, v);
    bool b[64];
    for (size_t i = 0; v && i < nv && i < 64; i++) b[i] = v[i] != 0;
    return a->setb3(c, vr, n, v ? b : NULL, nv);
}
static int terminate(const Api *a, void *c) { return a->fmi == 2 ? a->term2(c) : a->term3(c); }
static int reset(const Api *a, void *c) { return a->fmi == 2 ? a->reset2(c) : a->reset3(c); }
static void inst_free(const Api *a, void *c) {
    if (a->fmi == 2) a->free2(c);
    else a->free3(c);
}
static int get_state(const Api *a, void *c, void **s) { return a->fmi == 2 ? a->gets2(c, s) : a->gets3(c, s); }
static int set_state(const Api *a, void *c, void *s) { return a->fmi == 2 ? a->sets2(c, s) : a->sets3(c, s); }
static int free_state(const Api *a, void *c, void **s) { return a->fmi == 2 ? a->frees2(c, s) : a->frees3(c, s); }
/* a state through its serialised bytes: serialise `s`, free nothing, deserialise into `*out` */
static int state_round_trip(const Api *a, void *c, void *s, void **out) {
    size_t n = 0;
    int st = a->fmi == 2 ? a->size2(c, s, &n) : a->size3(c, s, &n);
    if (st > WARNING) return st;
    unsigned char *bytes = malloc(n ? n : 1);
    st = a->fmi == 2 ? a->ser2(c, s, (fmi2Byte *)bytes, n) : a->ser3(c, s, bytes, n);
    if (st <= WARNING) st = a->fmi == 2 ? a->deser2(c, (const fmi2Byte *)bytes, n, out) : a->deser3(c, bytes, n, out);
    free(bytes);
    return st;
}

/* -- the FMU's Python ------------------------------------------------------------------------------------ */
/* Run `code` in __main__ with the GIL; 0 if it raised nothing. */
static int py(const char *code) {
    int (*ensure)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "PyGILState_Ensure");
    void (*release)(int) = (void (*)(int))dlsym(RTLD_DEFAULT, "PyGILState_Release");
    int (*run)(const char *) = (int (*)(const char *))dlsym(RTLD_DEFAULT, "PyRun_SimpleString");
    if (!ensure || !release || !run) {
        fprintf(stderr, "no Python in the process\n");
        return -1;
    }
    int gil = ensure();
    int failed = run(code);
    release(gil);
    return failed;
}

/* `found()`: the model instances alive (the objects whose class steps through the shim) */
static const char *const PY_FOUND =
    "import gc, sys\n"
    "def found():\n"
    "    gc.collect()\n"
    "    return [o for o in gc.get_objects() if hasattr(type(o), '_shim_step') and hasattr(o, 'v')]\n";
