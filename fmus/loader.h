/* What the FMI halves of the loader shim (loader_fmi2.c, loader_fmi3.c) use of its Python half. */
#ifndef AUV_COSIM_LOADER_H
#define AUV_COSIM_LOADER_H

#define EXPORT __attribute__((visibility("default")))

extern void *real;        /* the runtime's binary, once load() succeeded */
extern char problem[4096]; /* why load() failed */

/* Bring Python (unless the host has it) and open the runtime's binary, once per process whatever the threads
 * calling it; 0 with `problem` set on failure. */
int load(void);
/* Whether the slave script that <resources>/slavemodule.txt names can be read; 0 with `problem` set if
 * not. Both runtimes' binaries then call a NULL class and crash the host, so the shim refuses first. */
int slave_present(const char *resources);
/* Count instances, so the runtime's Python state is released with the last one. The runtime's instantiation
 * and freeing (and that release) run one at a time, under lifecycle_lock, whatever the host's threads do. */
void lifecycle_lock(void);
void lifecycle_unlock(void);
void instance_born(void);
void instance_freed(void);

/* What an instance's host asked to be logged (fmi2/fmi3SetDebugLogging): warnings and errors always,
 * other messages when logging is on, for the categories named if any were. The statuses OK, warning,
 * discard, error and fatal are 0..4 in both FMI versions. */
typedef struct {
    int on;
    size_t n;
    char **categories;
} Logging;

int logging_wanted(const Logging *logging, int status, const char *category);
/* 0 if memory ran out */
int logging_set(Logging *logging, int on, size_t n, const char *const categories[]);
void logging_forget(Logging *logging);
/* the status a call returns: the worse of what the runtime returned and a warning, error or fatal it logged */
int escalate(int returned, int logged);
enum { FATAL = 4 }; /* the status after which an instance refuses every call but free, in both FMI versions */

/* The variable table an instance shares with its Python (fmus/table.py, class Values): one double per
 * value reference, then one access code per value reference, which Python keeps current: the variable's
 * kind (bits 0-1: none, Real, Integer, Boolean) and whether the shim may set it itself now (bit 2:
 * inputs always, parameters until exitInitializationMode). A get or set whose every value reference the
 * codes allow is answered from the table, without calling Python; any other (a bad reference, a fixed
 * parameter, a tunable one the model must learn was set) goes to the runtime, which reports or marks it.
 * Python asks for its table with auv_cosim_table(n, step) while the runtime creates it (instantiation and
 * reset), and gives with it the function the shim steps it by; an instance made any other way keeps its
 * values in Python alone. */
enum { KIND_MASK = 3, REAL = 1, INTEGER = 2, BOOLEAN = 3, SETTABLE = 4 };
typedef struct {
    size_t n;
    double *values; /* n values, followed by n access codes, in one allocation */
    void *step;     /* the Python callable (t, h) -> outcome of a doStep; Python holds the reference */
} Table;

/* The table the runtime's next Python instance on this thread takes (NULL: none), around its creation. */
void table_expect(Table *table);
/* Whether every one of `vr` is a variable of `kind` (and, for `settable`, may be set by the shim now). */
int table_allows(const Table *table, int kind, int settable, const unsigned int vr[], size_t n);
/* The first of `vr` (allowed as INTEGER) whose value is not a finite whole number in the range of a 32-bit
 * Integer, which no conversion may read (undefined behaviour in C); n if none. */
size_t table_bad_integer(const Table *table, const unsigned int vr[], size_t n);
void table_free(Table *table);
/* Copy the values of `vr` out of the table into `v`, each converted by `value`, an expression of the double
 * `x`; or into the table from `v`, each converted from the `T` `x`. */
#define TABLE_READ(table, vr, n, v, value) \
    for (size_t i = 0; i < (n); i++) {     \
        double x = (table)->values[(vr)[i]]; \
        (v)[i] = value;                      \
    }
#define TABLE_WRITE(table, vr, n, v, T, value) \
    for (size_t i = 0; i < (n); i++) {         \
        T x = (v)[i];                          \
        (table)->values[(vr)[i]] = value;      \
    }
/* A doStep made by calling the instance's Python directly, past the runtime: STEP_DONE, STEP_LOGGED (done, and
 * messages wait in the runtime's queue), STEP_REFUSED (refused or failed, the reason among those messages),
 * STEP_RAISED (an exception escaped the model's handlers: it is formatted into `why` and on stderr, and
 * cleared; SystemExit and KeyboardInterrupt too, which never reach the host); or STEP_UNAVAILABLE, when the
 * call is the runtime's. */
enum { STEP_UNAVAILABLE = -1, STEP_DONE = 0, STEP_LOGGED = 1, STEP_REFUSED = 2, STEP_RAISED = 3 };
int table_step(const Table *table, double t, double h, char *why, size_t size);

/* `f`, the runtime's function `name`, looked up once; atomically, as host threads may race to the first call */
#define RESOLVE(name)                                                                \
    static name##TYPE *resolved_##name = NULL;                                       \
    name##TYPE *f = __atomic_load_n(&resolved_##name, __ATOMIC_ACQUIRE);             \
    if (!f) {                                                                        \
        f = (name##TYPE *)dlsym(real, #name);                                        \
        __atomic_store_n(&resolved_##name, f, __ATOMIC_RELEASE);                     \
    }

#endif
