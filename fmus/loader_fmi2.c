/* Loader shim, FMI 2.0 half (see loader.c for the Python half).
 *
 * pythonfmu's binary answers fmi2OK for every call that raised no Python exception, and our slaves
 * never raise across FMI (fmus/table.py): they log what went wrong with status error. The shim wraps
 * each instance, gives pythonfmu its own logger, and returns the worse of the returned and the logged
 * status, so a bad value reference, a call in the wrong state or invalid parameters reach the host as
 * fmi2Error (a logged warning as fmi2Warning). pythonfmu always logs to the shim; the shim passes
 * warnings and errors to the host always, other messages when the host enabled debug logging (for
 * the categories it named, if it named any). Gets and sets the instance's shared table allows are
 * answered here, and doSteps call the instance's Python directly (loader.h, Table); the shim then keeps
 * what fmi2GetRealStatus and fmi2GetBooleanStatus report of the last step, as pythonfmu would.
 *
 * Whatever the host does, the shim keeps it alive and tells it the truth (docs/shim.md): a Fatal logged or
 * returned in a call is returned, and then every call but fmi2FreeInstance answers fmi2Fatal without
 * reaching the instance's Python, which the runtime has released; an exception that escapes the model's
 * handlers in a step fails the instance, whose later steps are refused; NULL arrays with n > 0 and an
 * Integer read of a value no fmi2Integer can hold are answered with fmi2Error here, never forwarded to the
 * runtime (which crashes on them).
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <dlfcn.h>

#include "fmi2FunctionTypes.h"
#include "loader.h"

/* One instance as the host sees it. */
typedef struct {
    fmi2Component inner;           /* pythonfmu's */
    fmi2CallbackFunctions host;    /* the host's callbacks */
    fmi2CallbackFunctions wrapped; /* given to pythonfmu, whose logger points back here */
    fmi2Status worst;              /* the worst status logged during the current call */
    Logging logging;               /* what the host asked to be logged */
    Table table;                   /* shared with the instance's Python */
    fmi2Real start;                /* the start time, from fmi2SetupExperiment */
    fmi2Real last_successful;      /* fmi2LastSuccessfulTime, of the steps the shim made */
    fmi2Boolean terminated;        /* fmi2Terminated: a step was refused */
    int fatal;                     /* a Fatal was returned: only fmi2FreeInstance is still answered */
    char *failure;                 /* why the instance's steps are refused (an exception escaped a step), or NULL */
    char *name;                    /* the instance's name, for the shim's own messages */
} Instance;

static void relay(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                  fmi2String message, ...) {
    Instance *in = (Instance *)env;
    if (status > in->worst) in->worst = status;
    if (!in->host.logger || !logging_wanted(&in->logging, status, category)) return;
    /* never a format: the runtime's texts embed a Python exception's repr as it is */
    in->host.logger(in->host.componentEnvironment, name, status, category, "%s", message ? message : "");
}

/* A contract violation answered here, with the reason (a format of the shim's own) logged. */
__attribute__((format(printf, 3, 4))) static fmi2Status refuse(Instance *in, const char *call, const char *why, ...) {
    char text[1024];
    int length = snprintf(text, sizeof text, "%s: ", call);
    va_list args;
    va_start(args, why);
    vsnprintf(text + length, sizeof text - (size_t)length, why, args);
    va_end(args);
    in->worst = fmi2OK;
    relay(in, in->name, fmi2Error, "logStatusError", text);
    return fmi2Error;
}

/* What a call returns: `status`, raised to the worst logged during it; a Fatal is kept. */
static fmi2Status outcome(Instance *in, fmi2Status status) {
    status = (fmi2Status)escalate(status, in->worst);
    if (status == fmi2Fatal) in->fatal = 1;
    return status;
}

/* forward a call on an instance: `args` name the instance's inner component as `in->inner` */
#define FORWARDING(name, args)                                                       \
    {                                                                                \
        Instance *in = (Instance *)c;                                                \
        if (!in) return fmi2Error;                                                   \
        if (in->fatal) return fmi2Fatal;                                             \
        RESOLVE(name);                                                               \
        if (!f) return fmi2Error;                                                    \
        in->worst = fmi2OK;                                                          \
        fmi2Status status = f args;                                                  \
        return outcome(in, status);                                                  \
    }
#define FORWARD(name, params, args) EXPORT fmi2Status name params FORWARDING(name, args)

/* The checks every get and set makes before the table or the runtime sees it. */
#define ARRAYS_CHECKED(name)                                                                     \
    Instance *in = (Instance *)c;                                                                \
    if (!in) return fmi2Error;                                                                   \
    if (in->fatal) return fmi2Fatal;                                                             \
    if (n && (!vr || !v)) return refuse(in, #name, "NULL value-reference or value array with n > 0");
/* a get or set answered from the table where it allows (`value` converts one value), else forwarded; an
 * Integer read (`integer`) of a value no fmi2Integer can hold is refused */
#define GET(name, T, kind, value, integer)                                                       \
    static fmi2Status forward_##name(fmi2Component c, const fmi2ValueReference vr[], size_t n, T v[]) \
        FORWARDING(name, (in->inner, vr, n, v))                                                  \
    EXPORT fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t n, T v[]) {     \
        ARRAYS_CHECKED(name)                                                                     \
        if (!table_allows(&in->table, kind, 0, vr, n)) return forward_##name(c, vr, n, v);      \
        size_t bad = integer ? table_bad_integer(&in->table, vr, n) : n;                         \
        if (bad < n) return refuse(in, #name, "value reference %u holds %g, not a whole number an fmi2Integer " \
                                   "can hold", vr[bad], in->table.values[vr[bad]]);                        \
        TABLE_READ(&in->table, vr, n, v, value)                                                  \
        return fmi2OK;                                                                           \
    }
#define SET(name, T, kind, value)                                                                \
    static fmi2Status forward_##name(fmi2Component c, const fmi2ValueReference vr[], size_t n, const T v[]) \
        FORWARDING(name, (in->inner, vr, n, v))                                                  \
    EXPORT fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t n, const T v[]) { \
        ARRAYS_CHECKED(name)                                                                     \
        if (!table_allows(&in->table, kind, 1, vr, n)) return forward_##name(c, vr, n, v);      \
        TABLE_WRITE(&in->table, vr, n, v, T, value)                                              \
        return fmi2OK;                                                                           \
    }

/* The folder pythonfmu makes of the resource URI: "%20" read as a space, the first "file://" dropped. */
static const char *resource_folder(const char *uri, char *folder, size_t size) {
    size_t n = 0;
    for (const char *s = uri ? uri : ""; *s && n + 1 < size; n++)
        if (strncmp(s, "%20", 3) == 0) folder[n] = ' ', s += 3;
        else folder[n] = *s++;
    folder[n] = '\0';
    char *scheme = strstr(folder, "file://");
    if (scheme) memmove(scheme, scheme + 7, strlen(scheme + 7) + 1);
    return folder;
}

EXPORT const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                     fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn) {
    char folder[4096];
    if (!load() || !slave_present(resource_folder(fmuResourceLocation, folder, sizeof folder))) {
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
    in->logging.on = loggingOn;
    in->name = strdup(instanceName ? instanceName : "");
    lifecycle_lock();
    table_expect(&in->table);
    in->inner = f(instanceName, fmuType, fmuGUID, fmuResourceLocation, &in->wrapped, visible, fmi2True);
    table_expect(NULL);
    if (in->inner) instance_born();
    lifecycle_unlock();
    if (!in->inner) {
        table_free(&in->table);
        free(in->name);
        free(in);
        return NULL;
    }
    return in;
}

EXPORT void fmi2FreeInstance(fmi2Component c) {
    Instance *in = (Instance *)c;
    if (!in || !real) return;
    RESOLVE(fmi2FreeInstance);
    lifecycle_lock();
    /* After its Fatal the runtime has released the instance's Python references; its free would release them
     * again and pass on messages through them (a use-after-free: pythonfmu3 crashed in clearLogBuffer). Its
     * small C++ object is left behind instead. */
    if (f && !in->fatal) f(in->inner);
    instance_freed();
    lifecycle_unlock();
    logging_forget(&in->logging);
    table_free(&in->table);
    free(in->failure);
    free(in->name);
    free(in);
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    Instance *in = (Instance *)c;
    if (!in) return fmi2Error;
    if (in->fatal) return fmi2Fatal;
    return logging_set(&in->logging, on, n, cat) ? fmi2OK : fmi2Error;
}

static fmi2Status forward_fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0,
                                              fmi2Boolean sd, fmi2Real t1)
    FORWARDING(fmi2SetupExperiment, (in->inner, td, tol, t0, sd, t1))
EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd,
                                      fmi2Real t1) {
    fmi2Status status = forward_fmi2SetupExperiment(c, td, tol, t0, sd, t1);
    if (status <= fmi2Warning) ((Instance *)c)->start = ((Instance *)c)->last_successful = t0;
    return status;
}
FORWARD(fmi2EnterInitializationMode, (fmi2Component c), (in->inner))
FORWARD(fmi2ExitInitializationMode, (fmi2Component c), (in->inner))
FORWARD(fmi2Terminate, (fmi2Component c), (in->inner))

/* The runtime makes the instance's Python anew, which takes the same table and gives its own step: the old
 * one is dropped first, so that a new Python that did not take the table leaves no step to call. */
static fmi2Status forward_fmi2Reset(fmi2Component c) FORWARDING(fmi2Reset, (in->inner))
EXPORT fmi2Status fmi2Reset(fmi2Component c) {
    Instance *in = (Instance *)c;
    if (!in) return fmi2Error;
    if (in->fatal) return fmi2Fatal;
    void *before = in->table.step;
    in->table.step = NULL;
    table_expect(&in->table);
    fmi2Status status = forward_fmi2Reset(c);
    table_expect(NULL);
    free(in->failure);
    in->failure = before && !in->table.step ? strdup("fmi2Reset: the model's Python was not made anew") : NULL;
    in->terminated = fmi2False;
    in->start = in->last_successful = 0.0;
    return in->failure && status < fmi2Error ? refuse(in, "fmi2Reset", "%s", in->failure) : status;
}

GET(fmi2GetReal, fmi2Real, REAL, x, 0)
GET(fmi2GetInteger, fmi2Integer, INTEGER, (fmi2Integer)x, 1)
GET(fmi2GetBoolean, fmi2Boolean, BOOLEAN, x != 0.0 ? fmi2True : fmi2False, 0)
/* a get or set of a type the table does not hold, checked as above and forwarded */
#define CHECKED(name, V)                                                                         \
    static fmi2Status forward_##name(fmi2Component c, const fmi2ValueReference vr[], size_t n, V v[]) \
        FORWARDING(name, (in->inner, vr, n, v))                                                  \
    EXPORT fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t n, V v[]) {     \
        ARRAYS_CHECKED(name)                                                                     \
        return forward_##name(c, vr, n, v);                                                      \
    }
CHECKED(fmi2GetString, fmi2String)
SET(fmi2SetReal, fmi2Real, REAL, x)
SET(fmi2SetInteger, fmi2Integer, INTEGER, (double)x)
SET(fmi2SetBoolean, fmi2Boolean, BOOLEAN, x ? 1.0 : 0.0)
CHECKED(fmi2SetString, const fmi2String)
FORWARD(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *s), (in->inner, s))
FORWARD(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate s), (in->inner, s))
/* FMI 2.0 has the freed state's pointer set to NULL, which pythonfmu's binary leaves to the host */
static fmi2Status forward_fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) FORWARDING(fmi2FreeFMUstate, (in->inner, s))
EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    fmi2Status status = forward_fmi2FreeFMUstate(c, s);
    if (s && status <= fmi2Warning) *s = NULL;
    return status;
}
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

/* Messages the model logged during a call the shim answered: the runtime passes them on (through relay) at
 * the end of any call of its own, here a get of nothing, whose status counts too (a Fatal, if the runtime's
 * Python failed in it). */
static fmi2Status deliver(Instance *in) {
    RESOLVE(fmi2GetReal);
    const fmi2ValueReference none = 0;
    fmi2Real value = 0.0;
    return f ? f(in->inner, &none, 0, &value) : fmi2Error;
}

static fmi2Status forward_fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet)
    FORWARDING(fmi2DoStep, (in->inner, t, h, noSet))
EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet) {
    Instance *in = (Instance *)c;
    if (!in) return fmi2Error;
    if (in->fatal) return fmi2Fatal;
    if (in->failure) return refuse(in, "fmi2DoStep", "refusing to step after an earlier failure: %s", in->failure);
    char why[8192];
    int made = table_step(&in->table, t, h, why, sizeof why);
    if (made == STEP_UNAVAILABLE) return forward_fmi2DoStep(c, t, h, noSet);
    in->worst = fmi2OK;
    fmi2Status delivered = made == STEP_DONE ? fmi2OK : deliver(in);
    if (made == STEP_RAISED) { /* past the model's handlers: the instance cannot be trusted to step again */
        char text[8400];
        snprintf(text, sizeof text, "doStep at t = %.17g s: the model's Python raised: %s", t, why);
        free(in->failure);
        in->failure = strdup(text);
        relay(in, in->name, fmi2Error, "logStatusError", text);
    }
    int done = made == STEP_DONE || made == STEP_LOGGED;
    if (done) in->last_successful = t + h; /* a refused step (from any t, NaN too) leaves it where it was */
    if (!done) in->terminated = fmi2True; /* as pythonfmu's binary: a step not done asks the host to stop */
    return outcome(in, (fmi2Status)escalate(done ? fmi2OK : fmi2Discard, delivered));
}

FORWARD(fmi2CancelStep, (fmi2Component c), (in->inner))
FORWARD(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status *v), (in->inner, k, v))
static fmi2Status forward_fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v)
    FORWARDING(fmi2GetRealStatus, (in->inner, k, v))
EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    Instance *in = (Instance *)c;
    if (!in || in->fatal || !in->table.step || k != fmi2LastSuccessfulTime || !v)
        return forward_fmi2GetRealStatus(c, k, v);
    *v = in->last_successful;
    return fmi2OK;
}
FORWARD(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v), (in->inner, k, v))
static fmi2Status forward_fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v)
    FORWARDING(fmi2GetBooleanStatus, (in->inner, k, v))
EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    Instance *in = (Instance *)c;
    if (!in || in->fatal || !in->table.step || k != fmi2Terminated || !v) return forward_fmi2GetBooleanStatus(c, k, v);
    *v = in->terminated;
    return fmi2OK;
}
FORWARD(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String *v), (in->inner, k, v))
