/* A minimal non-Python FMI 3.0 co-simulation host, the twin of host.c: dlopen the FMU's binary,
 * instantiate, set values, initialise (from START_TIME), step, print one output, free, dlclose;
 * ROUNDS times over. Then, once, it calls a function pythonfmu3's binary does not implement
 * (fmi3GetFloat32) and reports its status: the FMU must answer, not abort the host. Usage:
 *   host3 [-r ROUNDS] [-t START_TIME] UNZIPDIR MODEL_IDENTIFIER TOKEN STEPS STEP_SIZE OUTPUT_VR [VR=VALUE ...]
 * Values are Float64, set before initialisation. Exit codes: 0 ok, 3 dlopen failed, 4 instantiate
 * failed, 5 an FMI call failed, 6 the unimplemented function did not answer fmi3Error. */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3FunctionTypes.h"

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    fprintf(stderr, "[%s status=%d %s] %s\n", env ? (const char *)env : "?", (int)status, category ? category : "",
            message ? message : "");
}

#define LOAD(name) name##TYPE *name = (name##TYPE *)dlsym(lib, #name); \
    if (!name) { fprintf(stderr, "missing %s\n", #name); return 3; }
#define CHECK(call) if ((call) > fmi3Warning) { fprintf(stderr, "%s failed\n", #call); return 5; }

static int round_trip(char **argv, int argc, double t0, int probe) {
    char path[4096], resources[4200];
    snprintf(path, sizeof path, "%s/binaries/x86_64-linux/%s.so", argv[0], argv[1]);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 3; }
    LOAD(fmi3InstantiateCoSimulation) LOAD(fmi3EnterInitializationMode) LOAD(fmi3ExitInitializationMode)
    LOAD(fmi3SetFloat64) LOAD(fmi3GetFloat64) LOAD(fmi3DoStep) LOAD(fmi3Terminate) LOAD(fmi3FreeInstance)
    LOAD(fmi3GetFloat32)
    snprintf(resources, sizeof resources, "%s/resources/", argv[0]);
    fmi3Instance c = fmi3InstantiateCoSimulation("c_host3", argv[2], resources, fmi3False, fmi3False, fmi3False,
                                                 fmi3False, NULL, 0, (fmi3InstanceEnvironment) "c_host3", logger,
                                                 NULL);
    if (!c) { fprintf(stderr, "fmi3InstantiateCoSimulation returned NULL\n"); return 4; }
    for (int i = 6; i < argc; i++) {
        unsigned vr; double value;
        if (sscanf(argv[i], "%u=%lf", &vr, &value) != 2) { fprintf(stderr, "bad %s\n", argv[i]); return 2; }
        fmi3ValueReference ref = vr;
        CHECK(fmi3SetFloat64(c, &ref, 1, &value, 1))
    }
    int steps = atoi(argv[3]);
    double h = atof(argv[4]);
    CHECK(fmi3EnterInitializationMode(c, fmi3False, 0.0, t0, fmi3False, 0.0))
    CHECK(fmi3ExitInitializationMode(c))
    for (int k = 0; k < steps; k++) {
        fmi3Boolean event = 7, terminate = 7, early = 7; /* not a boolean: the FMU must write them */
        fmi3Float64 reached = -1.0;
        CHECK(fmi3DoStep(c, t0 + k * h, h, fmi3True, &event, &terminate, &early, &reached))
        if (event != fmi3False || terminate != fmi3False || early != fmi3False || reached != t0 + k * h + h) {
            fprintf(stderr, "doStep left event=%d terminate=%d early=%d reached=%g\n", event, terminate, early,
                    reached);
            return 5;
        }
    }
    fmi3ValueReference out = (fmi3ValueReference)atoi(argv[5]);
    double value;
    CHECK(fmi3GetFloat64(c, &out, 1, &value, 1))
    printf("%.17g\n", value);
    fflush(stdout);
    if (probe) {
        fmi3Float32 f;
        fmi3Status status = fmi3GetFloat32(c, &out, 1, &f, 1);
        fprintf(stderr, "fmi3GetFloat32 answered %d\n", (int)status);
        if (status != fmi3Error) return 6;
    }
    CHECK(fmi3Terminate(c))
    fmi3FreeInstance(c);
    dlclose(lib);
    return 0;
}

int main(int argc, char **argv) {
    int rounds = 1;
    double t0 = 0.0;
    while (argc > 2 && (strcmp(argv[1], "-r") == 0 || strcmp(argv[1], "-t") == 0)) {
        if (argv[1][1] == 'r') rounds = atoi(argv[2]);
        else t0 = atof(argv[2]);
        argv += 2;
        argc -= 2;
    }
    if (argc < 7) {
        fprintf(stderr, "usage: host3 [-r ROUNDS] [-t START] DIR ID TOKEN STEPS H OUT_VR [VR=VALUE ...]\n");
        return 2;
    }
    for (int r = 0; r < rounds; r++) {
        int rc = round_trip(argv + 1, argc - 1, t0, r == 0);
        if (rc) return rc;
    }
    return 0;
}
