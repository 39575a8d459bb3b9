/* A minimal non-Python FMI 2.0 co-simulation host: dlopen the FMU's binary, instantiate, set values,
 * initialise, step, print one output, free, dlclose; ROUNDS times over. Usage:
 *   host [-r ROUNDS] UNZIPDIR MODEL_IDENTIFIER GUID STEPS STEP_SIZE OUTPUT_VR [VR=VALUE ...]
 * Values are set before initialisation (parameters and inputs alike). Exit codes: 0 ok, 3 dlopen
 * failed, 4 instantiate failed, 5 an FMI call failed. */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%s status=%d] ", instance ? instance : "?", (int)status);
    vfprintf(stderr, message, args);
    fprintf(stderr, "\n");
    va_end(args);
    (void)env;
    (void)category;
}

#define LOAD(name) name##TYPE *name = (name##TYPE *)dlsym(lib, #name); \
    if (!name) { fprintf(stderr, "missing %s\n", #name); return 3; }
#define CHECK(call) if ((call) > fmi2Warning) { fprintf(stderr, "%s failed\n", #call); return 5; }

static int round_trip(char **argv, int argc) {
    char path[4096], uri[4200];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[0], argv[1]);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 3; }
    LOAD(fmi2Instantiate) LOAD(fmi2SetupExperiment) LOAD(fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationMode) LOAD(fmi2SetReal) LOAD(fmi2GetReal) LOAD(fmi2DoStep)
    LOAD(fmi2Terminate) LOAD(fmi2FreeInstance)
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    snprintf(uri, sizeof uri, "file://%s/resources", argv[0]);
    fmi2Component c = fmi2Instantiate("c_host", fmi2CoSimulation, argv[2], uri, &callbacks, fmi2False, fmi2True);
    if (!c) { fprintf(stderr, "fmi2Instantiate returned NULL\n"); return 4; }
    for (int i = 6; i < argc; i++) {
        unsigned vr; double value;
        if (sscanf(argv[i], "%u=%lf", &vr, &value) != 2) { fprintf(stderr, "bad %s\n", argv[i]); return 2; }
        fmi2ValueReference ref = vr;
        CHECK(fmi2SetReal(c, &ref, 1, &value))
    }
    int steps = atoi(argv[3]);
    double h = atof(argv[4]);
    CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0))
    CHECK(fmi2EnterInitializationMode(c))
    CHECK(fmi2ExitInitializationMode(c))
    for (int k = 0; k < steps; k++) CHECK(fmi2DoStep(c, k * h, h, fmi2True))
    fmi2ValueReference out = (fmi2ValueReference)atoi(argv[5]);
    double value;
    CHECK(fmi2GetReal(c, &out, 1, &value))
    printf("%.17g\n", value);
    fflush(stdout);
    CHECK(fmi2Terminate(c))
    fmi2FreeInstance(c);
    dlclose(lib);
    return 0;
}

int main(int argc, char **argv) {
    int rounds = 1;
    if (argc > 2 && strcmp(argv[1], "-r") == 0) {
        rounds = atoi(argv[2]);
        argv += 2;
        argc -= 2;
    }
    if (argc < 7) { fprintf(stderr, "usage: host [-r ROUNDS] DIR ID GUID STEPS H OUT_VR [VR=VALUE ...]\n"); return 2; }
    for (int r = 0; r < rounds; r++) {
        int rc = round_trip(argv + 1, argc - 1);
        if (rc) return rc;
    }
    return 0;
}
