/* Loader shim, FMI 3.0 half (see loader.c for the Python half).
 *
 * As for FMI 2.0 (loader_fmi2.c), each instance is wrapped: pythonfmu3's binary logs to the shim, the
 * shim passes warnings and errors to the host always and other messages when the host enabled debug
 * logging, and a call returns the worse of the status pythonfmu3 returned and the status logged
 * during it. Beyond that, the shim makes up for pythonfmu3 0.3's binary where it breaks FMI 3.0:
 *
 * - Functions it does not implement throw a C++ exception out of a C function, which aborts the host
 *   (Float32/Int8/.../UInt32, Binary, Clock access, variable dependencies, adjoint derivatives,
 *   clock intervals and shifts, scheduled execution). Those, and the model-exchange and
 *   configuration-mode functions a co-simulation FMU without structural parameters has no use for,
 *   are answered here with fmi3Error and a message naming the function.
 * - Its fmi3EnterInitializationMode drops the start time: the shim sets the independent variable
 *   first (value reference TIME_VR, given at build time), which our FMI 3.0 adapter (fmus/fmi3.py)
 *   takes as the start time, as FMI 2.0's fmi2SetupExperiment gives it.
 * - Its fmi3DoStep never writes eventHandlingNeeded and earlyReturn: the shim sets them to false.
 *
 * Gets and sets of scalars the instance's shared table allows are answered here, and doSteps call the
 * instance's Python directly (loader.h, Table). The shim's guarantees to a host are those of the FMI 2.0 half
 * (docs/shim.md), and a get or set whose nValues is not its nValueReferences (every variable here is a
 * scalar) is refused with fmi3Error: pythonfmu3 would answer fmi3OK and leave a Python exception pending.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <dlfcn.h>

#include "fmi3FunctionTypes.h"
#include "loader.h"

#ifndef TIME_VR
#error "build with -DTIME_VR=<value reference of the independent variable>"
#endif

/* One instance as the host sees it. */
typedef struct {
    fmi3Instance inner;            /* pythonfmu3's */
    fmi3InstanceEnvironment env;   /* the host's */
    fmi3LogMessageCallback log;    /* the host's logger, may be NULL */
    fmi3Status worst;              /* the worst status logged during the current call */
    Logging logging;               /* what the host asked to be logged */
    Table table;                   /* shared with the instance's Python */
    int fatal;                     /* a Fatal was returned: only fmi3FreeInstance is still answered */
    char *failure;                 /* why the instance's steps are refused (an exception escaped a step), or NULL */
} Instance;

static void relay(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    Instance *in = (Instance *)env;
    if (status > in->worst) in->worst = status;
    if (in->log && logging_wanted(&in->logging, status, category))
        in->log(in->env, status, category, message ? message : "");
}

/* A contract violation answered here, with the reason (a format of the shim's own) logged. */
__attribute__((format(printf, 3, 4))) static fmi3Status refuse(Instance *in, const char *call, const char *why, ...) {
    char text[1024];
    int length = snprintf(text, sizeof text, "%s: ", call);
    va_list args;
    va_start(args, why);
    vsnprintf(text + length, sizeof text - (size_t)length, why, args);
    va_end(args);
    in->worst = fmi3OK;
    relay(in, fmi3Error, "logStatusError", text);
    return fmi3Error;
}

/* What a call returns: `status`, raised to the worst logged during it; a Fatal is kept. */
static fmi3Status outcome(Instance *in, fmi3Status status) {
    status = (fmi3Status)escalate(status, in->worst);
    if (status == fmi3Fatal) in->fatal = 1;
    return status;
}

/* forward a call on an instance: `args` name the instance's inner component as `in->inner` */
#define FORWARDING(name, args)                                                       \
    {                                                                                \
        Instance *in = (Instance *)c;                                                \
        if (!in) return fmi3Error;                                                   \
        if (in->fatal) return fmi3Fatal;                                             \
        RESOLVE(name);                                                               \
        if (!f) return fmi3Error;                                                    \
        in->worst = fmi3OK;                                                          \
        fmi3Status status = f args;                                                  \
        return outcome(in, status);                                                  \
    }
#define FORWARD(name, params, args) EXPORT fmi3Status name params FORWARDING(name, args)
/* answer a call this FMU does not support, saying so */
#define REFUSE(name, params, why)                                                    \
    EXPORT fmi3Status name params {                                                  \
        Instance *in = (Instance *)c;                                                \
        if (in && in->fatal) return fmi3Fatal;                                       \
        if (in && in->log) in->log(in->env, fmi3Error, "logStatusError", #name ": " why); \
        return fmi3Error;                                                            \
    }

EXPORT const char *fmi3GetVersion(void) { return "3.0"; }

EXPORT fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                                fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                                fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                                const fmi3ValueReference required[], size_t nRequired,
                                                fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage,
                                                fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)intermediateUpdate; /* the FMU declares no intermediate update */
    if (!load() || !slave_present(resourcePath ? resourcePath : "")) {
        if (logMessage) logMessage(env, fmi3Error, "logStatusError", problem);
        return NULL;
    }
    RESOLVE(fmi3InstantiateCoSimulation);
    Instance *in = calloc(1, sizeof *in);
    if (!in || !f) {
        free(in);
        return NULL;
    }
    in->env = env;
    in->log = logMessage;
    in->logging.on = loggingOn;
    lifecycle_lock();
    table_expect(&in->table);
    in->inner = f(instanceName, instantiationToken, resourcePath, visible, fmi3True, eventModeUsed,
                  earlyReturnAllowed, required, nRequired, in, relay, NULL);
    table_expect(NULL);
    if (in->inner) instance_born();
    lifecycle_unlock();
    if (!in->inner) {
        table_free(&in->table);
        free(in);
        return NULL;
    }
    return in;
}

static fmi3Instance refuse_instantiation(fmi3String kind, fmi3InstanceEnvironment env, fmi3LogMessageCallback log) {
    if (log) {
        char text[256];
        snprintf(text, sizeof text, "this FMU is for co-simulation only; %s is not supported", kind);
        log(env, fmi3Error, "logStatusError", text);
    }
    return NULL;
}

EXPORT fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                                 fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                                 fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage) {
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    return refuse_instantiation("model exchange", env, logMessage);
}

EXPORT fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                                      fmi3String resourcePath, fmi3Boolean visible,
                                                      fmi3Boolean loggingOn, fmi3InstanceEnvironment env,
                                                      fmi3LogMessageCallback logMessage,
                                                      fmi3ClockUpdateCallback clockUpdate,
                                                      fmi3LockPreemptionCallback lockPreemption,
                                                      fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    return refuse_instantiation("scheduled execution", env, logMessage);
}

EXPORT void fmi3FreeInstance(fmi3Instance c) {
    Instance *in = (Instance *)c;
    if (!in || !real) return;
    RESOLVE(fmi3FreeInstance);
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
    free(in);
}

EXPORT fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cat[]) {
    Instance *in = (Instance *)c;
    if (!in) return fmi3Error;
    if (in->fatal) return fmi3Fatal;
    return logging_set(&in->logging, on, n, cat) ? fmi3OK : fmi3Error;
}

EXPORT fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                              fmi3Float64 startTime, fmi3Boolean stopTimeDefined,
                                              fmi3Float64 stopTime) {
    Instance *in = (Instance *)c;
    if (!in) return fmi3Error;
    if (in->fatal) return fmi3Fatal;
    fmi3SetFloat64TYPE *set;
    {
        RESOLVE(fmi3SetFloat64);
        set = f;
    }
    RESOLVE(fmi3EnterInitializationMode);
    if (!f || !set) return fmi3Error;
    in->worst = fmi3OK;
    const fmi3ValueReference time = TIME_VR;
    fmi3Status status = set(in->inner, &time, 1, &startTime, 1);
    fmi3Status entered = status == fmi3Fatal ? status
                       : f(in->inner, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime);
    return outcome(in, entered > status ? entered : status);
}

/* Messages the model logged during a call the shim answered: the runtime passes them on (through relay) at
 * the end of any call of its own, here a get of nothing, whose status counts too (a Fatal, if the runtime's
 * Python failed in it). */
static fmi3Status deliver(Instance *in) {
    RESOLVE(fmi3GetFloat64);
    const fmi3ValueReference none = 0;
    fmi3Float64 value = 0.0;
    return f ? f(in->inner, &none, 0, &value, 0) : fmi3Error;
}

EXPORT fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSetPrior,
                             fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                             fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    Instance *in = (Instance *)c;
    if (!in) return fmi3Error;
    if (in->fatal) return fmi3Fatal;
    fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
    fmi3Float64 reached = t;
    fmi3Status status;
    char why[8192];
    int made = in->failure ? STEP_REFUSED : table_step(&in->table, t, h, why, sizeof why);
    in->worst = fmi3OK;
    if (in->failure) {
        status = refuse(in, "fmi3DoStep", "refusing to step after an earlier failure: %s", in->failure);
    } else if (made == STEP_UNAVAILABLE) {
        RESOLVE(fmi3DoStep);
        if (!f) return fmi3Error;
        status = f(in->inner, t, h, noSetPrior, &event, &terminate, &early, &reached);
    } else { /* as pythonfmu3's binary reports a step of our adapter's */
        fmi3Status delivered = made == STEP_DONE ? fmi3OK : deliver(in);
        if (made == STEP_RAISED) { /* past the model's handlers: the instance cannot be trusted to step again */
            char text[8400];
            snprintf(text, sizeof text, "doStep at t = %.17g s: the model's Python raised: %s", t, why);
            in->failure = strdup(text);
            relay(in, fmi3Error, "logStatusError", text);
        }
        int done = made == STEP_DONE || made == STEP_LOGGED;
        status = (fmi3Status)escalate(done ? fmi3OK : fmi3Error, delivered);
        reached = done ? t + h : t;
    }
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False; /* no event mode */
    if (earlyReturn) *earlyReturn = fmi3False;                 /* never returns early */
    if (terminateSimulation) *terminateSimulation = terminate;
    if (lastSuccessfulTime) *lastSuccessfulTime = reached;
    return outcome(in, status);
}

FORWARD(fmi3ExitInitializationMode, (fmi3Instance c), (in->inner))
FORWARD(fmi3EnterEventMode, (fmi3Instance c), (in->inner))
FORWARD(fmi3EnterStepMode, (fmi3Instance c), (in->inner))
FORWARD(fmi3Terminate, (fmi3Instance c), (in->inner))

/* The runtime makes the instance's Python anew, which takes the same table and gives its own step: the old
 * one is dropped first, so that a new Python that did not take the table leaves no step to call. */
static fmi3Status forward_fmi3Reset(fmi3Instance c) FORWARDING(fmi3Reset, (in->inner))
EXPORT fmi3Status fmi3Reset(fmi3Instance c) {
    Instance *in = (Instance *)c;
    if (!in) return fmi3Error;
    if (in->fatal) return fmi3Fatal;
    void *before = in->table.step;
    in->table.step = NULL;
    table_expect(&in->table);
    fmi3Status status = forward_fmi3Reset(c);
    table_expect(NULL);
    free(in->failure);
    in->failure = before && !in->table.step ? strdup("fmi3Reset: the model's Python was not made anew") : NULL;
    return in->failure && status < fmi3Error ? refuse(in, "fmi3Reset", "%s", in->failure) : status;
}

#define VALUES(T) (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, T v[], size_t nv)
#define CONST_VALUES(T) (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const T v[], size_t nv)
#define VALUE_ARGS (in->inner, vr, nvr, v, nv)
/* The checks every get and set of values makes before the table or the runtime sees it. */
#define ARRAYS_CHECKED(name)                                                                     \
    Instance *in = (Instance *)c;                                                                \
    if (__builtin_expect(!in || in->fatal || nv != nvr || (nvr && (!vr || !v)), 0))              \
        return !in ? fmi3Error : in->fatal ? fmi3Fatal                                           \
             : nv != nvr ? refuse(in, #name, "%zu values for %zu value references of scalars", nv, nvr) \
                         : refuse(in, #name, "NULL value-reference or value array with n > 0");
/* a get or set of scalars answered from the table where it allows (`value` converts one value), else
 * forwarded; an Int32 read (`integer`) of a value no fmi3Int32 can hold is refused */
#define GET(name, T, kind, value, integer)                                                       \
    static fmi3Status forward_##name VALUES(T) FORWARDING(name, VALUE_ARGS)                      \
    EXPORT fmi3Status name VALUES(T) {                                                           \
        ARRAYS_CHECKED(name)                                                                     \
        if (!table_allows(&in->table, kind, 0, vr, nvr)) return forward_##name(c, vr, nvr, v, nv); \
        size_t bad = integer ? table_bad_integer(&in->table, vr, nvr) : nvr;                     \
        if (bad < nvr) return refuse(in, #name, "value reference %u holds %g, not a whole number an fmi3Int32 " \
                                     "can hold", vr[bad], in->table.values[vr[bad]]);                      \
        TABLE_READ(&in->table, vr, nvr, v, value)                                                \
        return fmi3OK;                                                                           \
    }
#define SET(name, T, kind, value)                                                                \
    static fmi3Status forward_##name CONST_VALUES(T) FORWARDING(name, VALUE_ARGS)                \
    EXPORT fmi3Status name CONST_VALUES(T) {                                                     \
        ARRAYS_CHECKED(name)                                                                     \
        if (!table_allows(&in->table, kind, 1, vr, nvr)) return forward_##name(c, vr, nvr, v, nv); \
        TABLE_WRITE(&in->table, vr, nvr, v, T, value)                                            \
        return fmi3OK;                                                                           \
    }
/* a get or set of a type the table does not hold, checked as above and forwarded */
#define CHECKED(name, params)                                                                    \
    static fmi3Status forward_##name params FORWARDING(name, VALUE_ARGS)                         \
    EXPORT fmi3Status name params {                                                              \
        ARRAYS_CHECKED(name)                                                                     \
        return forward_##name(c, vr, nvr, v, nv);                                                \
    }
GET(fmi3GetFloat64, fmi3Float64, REAL, x, 0)
GET(fmi3GetInt32, fmi3Int32, INTEGER, (fmi3Int32)x, 1)
GET(fmi3GetBoolean, fmi3Boolean, BOOLEAN, x != 0.0, 0)
SET(fmi3SetFloat64, fmi3Float64, REAL, x)
SET(fmi3SetInt32, fmi3Int32, INTEGER, (double)x)
SET(fmi3SetBoolean, fmi3Boolean, BOOLEAN, x ? 1.0 : 0.0)
CHECKED(fmi3GetInt64, VALUES(fmi3Int64))
CHECKED(fmi3GetUInt64, VALUES(fmi3UInt64))
CHECKED(fmi3GetString, VALUES(fmi3String))
CHECKED(fmi3SetInt64, CONST_VALUES(fmi3Int64))
CHECKED(fmi3SetUInt64, CONST_VALUES(fmi3UInt64))
CHECKED(fmi3SetString, CONST_VALUES(fmi3String))

#define NO_SUCH_TYPE "this FMU has no variables of this type"
REFUSE(fmi3GetFloat32, VALUES(fmi3Float32), NO_SUCH_TYPE)
REFUSE(fmi3GetInt8, VALUES(fmi3Int8), NO_SUCH_TYPE)
REFUSE(fmi3GetUInt8, VALUES(fmi3UInt8), NO_SUCH_TYPE)
REFUSE(fmi3GetInt16, VALUES(fmi3Int16), NO_SUCH_TYPE)
REFUSE(fmi3GetUInt16, VALUES(fmi3UInt16), NO_SUCH_TYPE)
REFUSE(fmi3GetUInt32, VALUES(fmi3UInt32), NO_SUCH_TYPE)
REFUSE(fmi3SetFloat32, CONST_VALUES(fmi3Float32), NO_SUCH_TYPE)
REFUSE(fmi3SetInt8, CONST_VALUES(fmi3Int8), NO_SUCH_TYPE)
REFUSE(fmi3SetUInt8, CONST_VALUES(fmi3UInt8), NO_SUCH_TYPE)
REFUSE(fmi3SetInt16, CONST_VALUES(fmi3Int16), NO_SUCH_TYPE)
REFUSE(fmi3SetUInt16, CONST_VALUES(fmi3UInt16), NO_SUCH_TYPE)
REFUSE(fmi3SetUInt32, CONST_VALUES(fmi3UInt32), NO_SUCH_TYPE)
REFUSE(fmi3GetBinary, (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, size_t sizes[], fmi3Binary v[],
       size_t nv), NO_SUCH_TYPE)
REFUSE(fmi3SetBinary, (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const size_t sizes[],
       const fmi3Binary v[], size_t nv), NO_SUCH_TYPE)
REFUSE(fmi3GetClock, (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Clock v[]), NO_SUCH_TYPE)
REFUSE(fmi3SetClock, (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock v[]), NO_SUCH_TYPE)

FORWARD(fmi3GetFMUState, (fmi3Instance c, fmi3FMUState *s), (in->inner, s))
FORWARD(fmi3SetFMUState, (fmi3Instance c, fmi3FMUState s), (in->inner, s))
/* FMI 3.0 has the freed state's pointer set to NULL, which pythonfmu3's binary leaves to the host */
static fmi3Status forward_fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *s) FORWARDING(fmi3FreeFMUState, (in->inner, s))
EXPORT fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *s) {
    fmi3Status status = forward_fmi3FreeFMUState(c, s);
    if (s && status <= fmi3Warning) *s = NULL;
    return status;
}
FORWARD(fmi3SerializedFMUStateSize, (fmi3Instance c, fmi3FMUState s, size_t *n), (in->inner, s, n))
FORWARD(fmi3SerializeFMUState, (fmi3Instance c, fmi3FMUState s, fmi3Byte b[], size_t n), (in->inner, s, b, n))
FORWARD(fmi3DeserializeFMUState, (fmi3Instance c, const fmi3Byte b[], size_t n, fmi3FMUState *s),
        (in->inner, b, n, s))

#define NOT_PROVIDED "not provided by this FMU (its model description declares no such capability)"
REFUSE(fmi3GetNumberOfVariableDependencies, (fmi3Instance c, fmi3ValueReference vr, size_t *n), NOT_PROVIDED)
REFUSE(fmi3GetVariableDependencies, (fmi3Instance c, fmi3ValueReference dependent, size_t elementOfDependent[],
       fmi3ValueReference independents[], size_t elementOfIndependents[], fmi3DependencyKind kinds[], size_t n),
       NOT_PROVIDED)
REFUSE(fmi3GetDirectionalDerivative, (fmi3Instance c, const fmi3ValueReference unknowns[], size_t nu,
       const fmi3ValueReference knowns[], size_t nk, const fmi3Float64 seed[], size_t ns, fmi3Float64 sens[],
       size_t nsens), NOT_PROVIDED)
REFUSE(fmi3GetAdjointDerivative, (fmi3Instance c, const fmi3ValueReference unknowns[], size_t nu,
       const fmi3ValueReference knowns[], size_t nk, const fmi3Float64 seed[], size_t ns, fmi3Float64 sens[],
       size_t nsens), NOT_PROVIDED)
REFUSE(fmi3GetOutputDerivatives, (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Int32 order[],
       fmi3Float64 v[], size_t nv), NOT_PROVIDED)
REFUSE(fmi3EnterConfigurationMode, (fmi3Instance c), "this FMU has no structural parameters")
REFUSE(fmi3ExitConfigurationMode, (fmi3Instance c), "this FMU has no structural parameters")
REFUSE(fmi3GetIntervalDecimal, (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 intervals[],
       fmi3IntervalQualifier q[]), "this FMU has no clocks")
REFUSE(fmi3GetIntervalFraction, (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3UInt64 counters[],
       fmi3UInt64 resolutions[], fmi3IntervalQualifier q[]), "this FMU has no clocks")
REFUSE(fmi3GetShiftDecimal, (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 shifts[]),
       "this FMU has no clocks")
REFUSE(fmi3GetShiftFraction, (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3UInt64 counters[],
       fmi3UInt64 resolutions[]), "this FMU has no clocks")
REFUSE(fmi3SetIntervalDecimal, (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
       const fmi3Float64 intervals[]), "this FMU has no clocks")
REFUSE(fmi3SetIntervalFraction, (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
       const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]), "this FMU has no clocks")
REFUSE(fmi3SetShiftDecimal, (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 shifts[]),
       "this FMU has no clocks")
REFUSE(fmi3SetShiftFraction, (fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
       const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]), "this FMU has no clocks")
REFUSE(fmi3ActivateModelPartition, (fmi3Instance c, fmi3ValueReference clock, fmi3Float64 t),
       "this FMU is not for scheduled execution")
REFUSE(fmi3EvaluateDiscreteStates, (fmi3Instance c), "this FMU is for co-simulation without event mode")
REFUSE(fmi3UpdateDiscreteStates, (fmi3Instance c, fmi3Boolean *needUpdate, fmi3Boolean *terminate,
       fmi3Boolean *nominalsChanged, fmi3Boolean *valuesChanged, fmi3Boolean *nextDefined, fmi3Float64 *next),
       "this FMU is for co-simulation without event mode")

#define ME_ONLY "a model-exchange function; this FMU is for co-simulation only"
REFUSE(fmi3EnterContinuousTimeMode, (fmi3Instance c), ME_ONLY)
REFUSE(fmi3CompletedIntegratorStep, (fmi3Instance c, fmi3Boolean noSetPrior, fmi3Boolean *enterEventMode,
       fmi3Boolean *terminate), ME_ONLY)
REFUSE(fmi3SetTime, (fmi3Instance c, fmi3Float64 time), ME_ONLY)
REFUSE(fmi3SetContinuousStates, (fmi3Instance c, const fmi3Float64 x[], size_t n), ME_ONLY)
REFUSE(fmi3GetContinuousStateDerivatives, (fmi3Instance c, fmi3Float64 dx[], size_t n), ME_ONLY)
REFUSE(fmi3GetEventIndicators, (fmi3Instance c, fmi3Float64 z[], size_t n), ME_ONLY)
REFUSE(fmi3GetContinuousStates, (fmi3Instance c, fmi3Float64 x[], size_t n), ME_ONLY)
REFUSE(fmi3GetNominalsOfContinuousStates, (fmi3Instance c, fmi3Float64 nominals[], size_t n), ME_ONLY)
REFUSE(fmi3GetNumberOfEventIndicators, (fmi3Instance c, size_t *n), ME_ONLY)
REFUSE(fmi3GetNumberOfContinuousStates, (fmi3Instance c, size_t *n), ME_ONLY)
