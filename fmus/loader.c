/* Loader shim: the linux64 binary of our FMUs, in front of pythonfmu's binary.
 *
 * 1. Python. pythonfmu's binary uses libpython's symbols but does not declare the library, so a host
 *    that is not Python fails with "undefined symbol: _Py_NoneStruct"; numpy-free as our FMUs are,
 *    they still need an interpreter in the global scope. On the first fmi2Instantiate, unless the
 *    host already provides Python, the shim loads one globally: the library named by the environment
 *    variable AUV_COSIM_LIBPYTHON if set, else the one recorded at build time, else the same soname
 *    on the library path, else libpython3.X.so.1.0 for X = 14 down to 10 on the library path and in
 *    the usual prefixes. pythonfmu's binary calls only the stable ABI, so any CPython >= 3.10 will
 *    do. The shim starts that interpreter with its home set to the prefix that holds its standard
 *    library (found from the library's own path; left alone, an embedded interpreter guesses its
 *    prefix from whatever python3 is first on PATH and mixes another installation's standard
 *    library in), without signal handlers (the host owns them), and with the GIL released for
 *    pythonfmu's threads. pythonfmu then neither initialises nor finalises Python: its exit-time
 *    Py_Finalize, on a worker thread during library unload, corrupts the heap of a C host, so the
 *    interpreter is left to end with the process. Its library destructor would also assign to a
 *    static shared_ptr after an exit handler destroyed it; releasing that state when the last
 *    instance is freed, through its exported finalizePythonInterpreter, leaves nothing to free twice.
 *
 * 2. Statuses. pythonfmu's binary answers fmi2OK for every call that raised no Python exception, and
 *    our slaves never raise across FMI (fmus/fmi.py): they log what went wrong with status error.
 *    The shim wraps each instance, gives pythonfmu its own logger, and returns the worse of the
 *    returned and the logged status, so a bad value reference, a call in the wrong state or invalid
 *    parameters reach the host as fmi2Error (a logged warning as fmi2Warning). pythonfmu always logs
 *    to the shim; the shim passes warnings and errors to the host always, other messages when the
 *    host enabled debug logging (for the categories it named, if it named any).
 *
 * Built by fmus/build.py with -DLIBPYTHON="<path recorded at build time>" -DLIBPYTHON_SONAME="..."
 * -DREAL_BINARY="<model identifier>.pythonfmu.so".
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <wchar.h>

#include "fmi2FunctionTypes.h"

#define EXPORT __attribute__((visibility("default")))
#define MIN_MINOR 10
#define MAX_MINOR 14
#if defined(__x86_64__)
#define MULTIARCH "/usr/lib/x86_64-linux-gnu"
#elif defined(__aarch64__)
#define MULTIARCH "/usr/lib/aarch64-linux-gnu"
#else
#define MULTIARCH "/usr/lib"
#endif

static const char *const PREFIXES[] = {MULTIARCH, "/usr/lib64", "/usr/lib", "/usr/local/lib"};
static void *real = NULL;
static int live = 0; /* instances not yet freed */
static char problem[4096] = "";
static wchar_t home[4096];

static void *try_open(const char *name) { return dlopen(name, RTLD_NOW | RTLD_GLOBAL); }

/* The Python library to bring, by the search order above; NULL with `problem` set if none. */
static void *open_python(void) {
    const char *named = getenv("AUV_COSIM_LIBPYTHON");
    if (named && *named) {
        void *py = try_open(named);
        if (!py) snprintf(problem, sizeof problem, "AUV_COSIM_LIBPYTHON=%s cannot be loaded: %s", named, dlerror());
        return py;
    }
    void *py = try_open(LIBPYTHON);
    if (!py) py = try_open(LIBPYTHON_SONAME);
    for (int minor = MAX_MINOR; !py && minor >= MIN_MINOR; minor--) {
        char name[64], path[512];
        snprintf(name, sizeof name, "libpython3.%d.so.1.0", minor);
        py = try_open(name);
        for (size_t i = 0; !py && i < sizeof PREFIXES / sizeof PREFIXES[0]; i++) {
            snprintf(path, sizeof path, "%s/%s", PREFIXES[i], name);
            py = try_open(path);
        }
    }
    if (!py)
        snprintf(problem, sizeof problem,
                 "this FMU runs Python code and needs a CPython >= 3.%d shared library: none found (tried %s, %s, "
                 "and libpython3.%d..3.%d.so.1.0 on the library path and in " MULTIARCH
                 ", /usr/lib64, /usr/lib, /usr/local/lib); set AUV_COSIM_LIBPYTHON to the library's path",
                 MIN_MINOR, LIBPYTHON, LIBPYTHON_SONAME, MAX_MINOR, MIN_MINOR);
    return py;
}

/* The prefix above the library `lib` that holds lib/python3.<minor>/os.py, into `out`; 0 if none. */
static int find_home(const char *lib, int minor, char *out, size_t n) {
    char dir[4096];
    if (!realpath(lib, dir)) snprintf(dir, sizeof dir, "%s", lib); /* /lib may be a link to /usr/lib */
    for (int up = 0; up < 4; up++) {
        char *cut = strrchr(dir, '/');
        if (!cut || cut == dir) return 0;
        *cut = '\0';
        char probe[4200];
        snprintf(probe, sizeof probe, "%s/lib/python3.%d/os.py", dir, minor);
        if (access(probe, R_OK) == 0) {
            snprintf(out, n, "%s", dir);
            return 1;
        }
    }
    return 0;
}

static int start_python(void) {
    void *py = open_python();
    if (!py) return 0;
    const char *(*version)(void) = (const char *(*)(void))dlsym(py, "Py_GetVersion");
    void (*initialize)(int) = (void (*)(int))dlsym(py, "Py_InitializeEx");
    void *(*release_gil)(void) = (void *(*)(void))dlsym(py, "PyEval_SaveThread");
    void (*set_home)(const wchar_t *) = (void (*)(const wchar_t *))dlsym(py, "Py_SetPythonHome");
    int major = 0, minor = 0;
    Dl_info where;
    if (!version || !initialize || !release_gil || sscanf(version(), "%d.%d", &major, &minor) != 2 ||
        !dladdr((void *)initialize, &where) || !where.dli_fname) {
        snprintf(problem, sizeof problem, "the Python library found is not a usable CPython (no Py_InitializeEx)");
        return 0;
    }
    if (major != 3 || minor < MIN_MINOR) {
        snprintf(problem, sizeof problem, "%s is Python %d.%d; this FMU needs CPython >= 3.%d", where.dli_fname,
                 major, minor, MIN_MINOR);
        return 0;
    }
    if (!getenv("PYTHONHOME")) {
        char prefix[4096];
        if (!find_home(where.dli_fname, minor, prefix, sizeof prefix)) {
            /* Py_InitializeEx would abort the host without its standard library */
            snprintf(problem, sizeof problem, "%s: no standard library (lib/python3.%d/os.py) in the prefixes above it; "
                     "set PYTHONHOME to its installation prefix", where.dli_fname, minor);
            return 0;
        }
        mbstowcs(home, prefix, sizeof home / sizeof home[0] - 1);
        if (set_home) {
            set_home(home);
        } else {
            setenv("PYTHONHOME", prefix, 0);
            initialize(0);
            unsetenv("PYTHONHOME");
            release_gil();
            return 1;
        }
    }
    initialize(0);
    release_gil();
    return 1;
}

static int load(void) {
    if (real) return 1;
    if (!dlsym(RTLD_DEFAULT, "Py_IsInitialized") && !start_python()) return 0;
    Dl_info self;
    if (!dladdr((void *)&load, &self) || !self.dli_fname) {
        snprintf(problem, sizeof problem, "cannot locate the FMU's own binary");
        return 0;
    }
    char path[4096];
    snprintf(path, sizeof path, "%s", self.dli_fname);
    char *slash = strrchr(path, '/');
    snprintf(slash ? slash + 1 : path, sizeof path - (slash ? (size_t)(slash + 1 - path) : 0), "%s", REAL_BINARY);
    real = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!real) {
        snprintf(problem, sizeof problem, "cannot load %s: %s", path, dlerror());
        return 0;
    }
    return 1;
}

/* One instance as the host sees it. */
typedef struct {
    fmi2Component inner;           /* pythonfmu's */
    fmi2CallbackFunctions host;    /* the host's callbacks */
    fmi2CallbackFunctions wrapped; /* given to pythonfmu, whose logger points back here */
    fmi2Status worst;              /* the worst status logged during the current call */
    int logging;                   /* fmi2SetDebugLogging's loggingOn */
    size_t n_categories;
    char **categories;
} Instance;

static int wanted(const Instance *in, fmi2Status status, fmi2String category) {
    if (status >= fmi2Warning) return 1;
    if (!in->logging) return 0;
    if (in->n_categories == 0) return 1;
    for (size_t i = 0; i < in->n_categories; i++)
        if (category && strcmp(category, in->categories[i]) == 0) return 1;
    return 0;
}

static void relay(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                  fmi2String message, ...) {
    Instance *in = (Instance *)env;
    if (status > in->worst) in->worst = status;
    if (!in->host.logger || !wanted(in, status, category)) return;
    char text[16384];
    va_list args;
    va_start(args, message);
    vsnprintf(text, sizeof text, message ? message : "", args);
    va_end(args);
    in->host.logger(in->host.componentEnvironment, name, status, category, "%s", text);
}

static fmi2Status escalate(fmi2Status returned, fmi2Status logged) {
    return (logged == fmi2Warning || logged == fmi2Error) && logged > returned ? logged : returned;
}

static void forget_categories(Instance *in) {
    for (size_t i = 0; i < in->n_categories; i++) free(in->categories[i]);
    free(in->categories);
    in->categories = NULL;
    in->n_categories = 0;
}

#define RESOLVE(name) static name##TYPE *f = NULL; if (!f) f = (name##TYPE *)dlsym(real, #name)
/* forward a call on an instance: `args` name the instance's inner component as `in->inner` */
#define FORWARD(name, params, args)                                                  \
    EXPORT fmi2Status name params {                                                  \
        Instance *in = (Instance *)c;                                                \
        if (!in) return fmi2Error;                                                   \
        RESOLVE(name);                                                               \
        if (!f) return fmi2Error;                                                    \
        in->worst = fmi2OK;                                                          \
        fmi2Status status = f args;                                                  \
        return escalate(status, in->worst);                                          \
    }

EXPORT const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                     fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn) {
    if (!load()) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                              "%s", problem);
        return NULL;
    }
    RESOLVE(fmi2Instantiate);
    Instance *in = calloc(1, sizeof *in);
    if (!in || !f) {
        free(in);
        return NULL;
    }
    if (functions) in->host = *functions;
    in->wrapped = in->host;
    in->wrapped.logger = relay;
    in->wrapped.componentEnvironment = in;
    in->logging = loggingOn;
    in->inner = f(instanceName, fmuType, fmuGUID, fmuResourceLocation, &in->wrapped, visible, fmi2True);
    if (!in->inner) {
        free(in);
        return NULL;
    }
    live++;
    return in;
}

EXPORT void fmi2FreeInstance(fmi2Component c) {
    Instance *in = (Instance *)c;
    if (!in || !real) return;
    RESOLVE(fmi2FreeInstance);
    if (f) f(in->inner);
    forget_categories(in);
    free(in);
    if (--live == 0) {
        void (*release)(void) = (void (*)(void))dlsym(real, "finalizePythonInterpreter");
        if (release) release();
    }
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    Instance *in = (Instance *)c;
    if (!in) return fmi2Error;
    forget_categories(in);
    in->logging = on;
    if (n > 0 && cat) {
        in->categories = calloc(n, sizeof *in->categories);
        if (!in->categories) return fmi2Error;
        for (size_t i = 0; i < n; i++) in->categories[i] = strdup(cat[i] ? cat[i] : "");
        in->n_categories = n;
    }
    return fmi2OK;
}

FORWARD(fmi2SetupExperiment, (fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd,
        fmi2Real t1), (in->inner, td, tol, t0, sd, t1))
FORWARD(fmi2EnterInitializationMode, (fmi2Component c), (in->inner))
FORWARD(fmi2ExitInitializationMode, (fmi2Component c), (in->inner))
FORWARD(fmi2Terminate, (fmi2Component c), (in->inner))
FORWARD(fmi2Reset, (fmi2Component c), (in->inner))
FORWARD(fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]), (in->inner, vr, n, v))
FORWARD(fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]),
        (in->inner, vr, n, v))
FORWARD(fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]),
        (in->inner, vr, n, v))
FORWARD(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]),
        (in->inner, vr, n, v))
FORWARD(fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]),
        (in->inner, vr, n, v))
FORWARD(fmi2SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]),
        (in->inner, vr, n, v))
FORWARD(fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]),
        (in->inner, vr, n, v))
FORWARD(fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]),
        (in->inner, vr, n, v))
FORWARD(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *s), (in->inner, s))
FORWARD(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate s), (in->inner, s))
FORWARD(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *s), (in->inner, s))
FORWARD(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t *n), (in->inner, s, n))
FORWARD(fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n), (in->inner, s, b, n))
FORWARD(fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s),
        (in->inner, b, n, s))
FORWARD(fmi2GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference u[], size_t nu,
        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real df[]),
        (in->inner, u, nu, z, nz, dv, df))
FORWARD(fmi2SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
        const fmi2Integer order[], const fmi2Real v[]), (in->inner, vr, n, order, v))
FORWARD(fmi2GetRealOutputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
        const fmi2Integer order[], fmi2Real v[]), (in->inner, vr, n, order, v))
FORWARD(fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet), (in->inner, t, h, noSet))
FORWARD(fmi2CancelStep, (fmi2Component c), (in->inner))
FORWARD(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status *v), (in->inner, k, v))
FORWARD(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Real *v), (in->inner, k, v))
FORWARD(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v), (in->inner, k, v))
FORWARD(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v), (in->inner, k, v))
FORWARD(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String *v), (in->inner, k, v))
