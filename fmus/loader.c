/* Loader shim, Python half: the part of our FMUs' binary that brings a Python for the runtime's binary.
 * The FMI half, loader_fmi2.c or loader_fmi3.c, is compiled with it into <model identifier>.so and
 * forwards the FMI calls to the runtime's binary (pythonfmu's for FMI 2.0, pythonfmu3's for FMI 3.0), but
 * for the gets, sets and doSteps it answers itself (loader.h, Table).
 *
 * The runtime's binary uses libpython's symbols but does not declare the library, so a host that is
 * not Python fails with "undefined symbol: _Py_NoneStruct"; numpy-free as our FMUs are, they still
 * need an interpreter in the global scope. On the first instantiation, unless the host already
 * provides Python, the shim loads one globally: the library named by the environment variable
 * AUV_COSIM_LIBPYTHON if set, else the one recorded at build time, else the same soname on the
 * library path, else libpython3.X.so.1.0 for X = 14 down to 10 on the library path and in the usual
 * prefixes. Both runtimes' binaries call only the stable ABI, so any CPython >= 3.10 will do. The
 * shim starts that interpreter with its home set to the prefix that holds its standard library
 * (found from the library's own path; left alone, an embedded interpreter guesses its prefix from
 * whatever python3 is first on PATH and mixes another installation's standard library in), without
 * signal handlers (the host owns them), and with the GIL released for the runtime's threads. The
 * runtime then neither initialises nor finalises Python: pythonfmu's exit-time Py_Finalize, on a
 * worker thread during library unload, corrupts the heap of a C host, so the interpreter is left to
 * end with the process. Its library destructor would also assign to a static shared_ptr after an exit
 * handler destroyed it; releasing that state when the last instance is freed, through the exported
 * finalizePythonInterpreter, leaves nothing to free twice.
 *
 * Built by fmus/build.py with -DLIBPYTHON="<path recorded at build time>" -DLIBPYTHON_SONAME="..."
 * -DREAL_BINARY="<model identifier>.<runtime>.so".
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <wchar.h>

#include "loader.h"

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
void *real = NULL;
char problem[4096] = "";
static int live = 0; /* instances not yet freed, changed atomically (and under `lifecycle`) */
static pthread_mutex_t lifecycle = PTHREAD_MUTEX_INITIALIZER;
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

static void resolve_python(void);

/* Two host threads making a process's first instances at once would otherwise both start Python (or one use
 * it half started): "Fatal Python error ... preinitialized", or a corrupt heap. */
static pthread_once_t loading = PTHREAD_ONCE_INIT;
static int loaded = 0;

static void load_once(void) {
    if (!dlsym(RTLD_DEFAULT, "Py_IsInitialized") && !start_python()) return;
    resolve_python();
    Dl_info self;
    if (!dladdr((void *)&load, &self) || !self.dli_fname) {
        snprintf(problem, sizeof problem, "cannot locate the FMU's own binary");
        return;
    }
    char path[4096];
    snprintf(path, sizeof path, "%s", self.dli_fname);
    char *slash = strrchr(path, '/');
    snprintf(slash ? slash + 1 : path, sizeof path - (slash ? (size_t)(slash + 1 - path) : 0), "%s", REAL_BINARY);
    real = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!real) {
        snprintf(problem, sizeof problem, "cannot load %s: %s", path, dlerror());
        return;
    }
    loaded = 1;
}

/* A failed load is not retried: its `problem` stays the answer for the process. */
int load(void) {
    pthread_once(&loading, load_once);
    return loaded;
}

int slave_present(const char *resources) {
    char path[4096], module[1024] = "";
    size_t length = strlen(resources);
    const char *sep = length && resources[length - 1] == '/' ? "" : "/";
    snprintf(path, sizeof path, "%s%sslavemodule.txt", resources, sep);
    FILE *file = fopen(path, "r");
    if (file) {
        if (!fgets(module, sizeof module, file)) module[0] = '\0';
        fclose(file);
    }
    module[strcspn(module, "\n")] = '\0'; /* the first line, as the runtime reads it */
    snprintf(path, sizeof path, "%s%s%s.py", resources, sep, module);
    file = fopen(path, "r");
    if (file) {
        fclose(file);
        return 1;
    }
    snprintf(problem, sizeof problem, "the FMU is incomplete: its slave script %s cannot be read", path);
    return 0;
}

void lifecycle_lock(void) { pthread_mutex_lock(&lifecycle); }
void lifecycle_unlock(void) { pthread_mutex_unlock(&lifecycle); }

void instance_born(void) { __atomic_add_fetch(&live, 1, __ATOMIC_ACQ_REL); }

void instance_freed(void) {
    if (__atomic_sub_fetch(&live, 1, __ATOMIC_ACQ_REL) == 0) {
        void (*release)(void) = (void (*)(void))dlsym(real, "finalizePythonInterpreter");
        if (release) release();
    }
}

int logging_wanted(const Logging *logging, int status, const char *category) {
    if (status >= 1) return 1; /* warning and worse */
    if (!logging->on) return 0;
    if (logging->n == 0) return 1;
    for (size_t i = 0; i < logging->n; i++)
        if (category && strcmp(category, logging->categories[i]) == 0) return 1;
    return 0;
}

void logging_forget(Logging *logging) {
    for (size_t i = 0; i < logging->n; i++) free(logging->categories[i]);
    free(logging->categories);
    logging->categories = NULL;
    logging->n = 0;
}

int logging_set(Logging *logging, int on, size_t n, const char *const categories[]) {
    logging_forget(logging);
    logging->on = on;
    if (n == 0 || !categories) return 1;
    logging->categories = calloc(n, sizeof *logging->categories);
    if (!logging->categories) return 0;
    for (size_t i = 0; i < n; i++) logging->categories[i] = strdup(categories[i] ? categories[i] : "");
    logging->n = n;
    return 1;
}

static __thread Table *expected = NULL;

void table_expect(Table *table) { expected = table; }

/* Called by an instance's Python while the runtime creates it: the base of its table of `n` value
 * references (the access codes follow the values), kept across a reset, and the function that steps it;
 * NULL if no table is expected. */
EXPORT double *auv_cosim_table(size_t n, void *step) {
    Table *t = expected;
    if (!t) return NULL;
    if (t->values && t->n != n) table_free(t);
    if (!t->values) {
        t->values = calloc(n ? n : 1, sizeof(double) + 1);
        t->n = t->values ? n : 0;
    }
    t->step = t->values ? step : NULL;
    return t->values;
}

/* The Python functions table_step calls (all in the stable ABI), from the global scope where the runtime's
 * binary finds them too; resolved by load(). */
static struct {
    int ready;
    int (*ensure)(void);
    void (*release)(int);
    void *(*from_double)(double);
    void *(*call)(void *callable, ...);
    long (*as_long)(void *);
    void (*decref)(void *);
    void *(*occurred)(void);
    void (*fetch)(void **, void **, void **);
    void (*normalize)(void **, void **, void **);
    int (*set_traceback)(void *, void *);
    void (*clear)(void);
    void *(*import)(const char *);
    void *(*attribute)(void *, const char *);
    void *(*text)(const char *);
    void *(*join)(void *, void *);
    const char *(*utf8)(void *, long *);
} py;

static void resolve_python(void) {
    if (py.ready) return;
    py.ensure = (int (*)(void))dlsym(RTLD_DEFAULT, "PyGILState_Ensure");
    py.release = (void (*)(int))dlsym(RTLD_DEFAULT, "PyGILState_Release");
    py.from_double = (void *(*)(double))dlsym(RTLD_DEFAULT, "PyFloat_FromDouble");
    py.call = (void *(*)(void *, ...))dlsym(RTLD_DEFAULT, "PyObject_CallFunctionObjArgs");
    py.as_long = (long (*)(void *))dlsym(RTLD_DEFAULT, "PyLong_AsLong");
    py.decref = (void (*)(void *))dlsym(RTLD_DEFAULT, "Py_DecRef");
    py.occurred = (void *(*)(void))dlsym(RTLD_DEFAULT, "PyErr_Occurred");
    py.fetch = (void (*)(void **, void **, void **))dlsym(RTLD_DEFAULT, "PyErr_Fetch");
    py.normalize = (void (*)(void **, void **, void **))dlsym(RTLD_DEFAULT, "PyErr_NormalizeException");
    py.set_traceback = (int (*)(void *, void *))dlsym(RTLD_DEFAULT, "PyException_SetTraceback");
    py.clear = (void (*)(void))dlsym(RTLD_DEFAULT, "PyErr_Clear");
    py.import = (void *(*)(const char *))dlsym(RTLD_DEFAULT, "PyImport_ImportModule");
    py.attribute = (void *(*)(void *, const char *))dlsym(RTLD_DEFAULT, "PyObject_GetAttrString");
    py.text = (void *(*)(const char *))dlsym(RTLD_DEFAULT, "PyUnicode_FromString");
    py.join = (void *(*)(void *, void *))dlsym(RTLD_DEFAULT, "PyUnicode_Join");
    py.utf8 = (const char *(*)(void *, long *))dlsym(RTLD_DEFAULT, "PyUnicode_AsUTF8AndSize");
    py.ready = py.ensure && py.release && py.from_double && py.call && py.as_long && py.decref && py.occurred &&
               py.fetch && py.normalize && py.set_traceback && py.clear && py.import && py.attribute && py.text &&
               py.join && py.utf8;
}

/* The pending exception's traceback as traceback.format_exception gives it, into `why`; the exception is
 * cleared. Not PyErr_Print: it ends the process on SystemExit (Py_Exit), runs a Python host's sys.excepthook
 * and keeps the traceback, with the instance's frames, in sys.last_traceback past fmi2FreeInstance. An
 * exception raised while formatting (a __str__ that raises, SystemExit included) is cleared too, and `why`
 * then names the exception's type alone. */
static void format_exception(char *why, size_t size) {
    void *type = NULL, *value = NULL, *tb = NULL;
    py.fetch(&type, &value, &tb);
    py.normalize(&type, &value, &tb);
    snprintf(why, size, "an exception that could not be formatted");
    void *module = py.import("traceback");
    void *format = module ? py.attribute(module, "format_exception") : NULL;
    if (value && tb) py.set_traceback(value, tb);
    void *lines = format && value ? py.call(format, value, NULL) : NULL;
    void *empty = lines ? py.text("") : NULL;
    void *joined = empty ? py.join(empty, lines) : NULL;
    const char *text = joined ? py.utf8(joined, NULL) : NULL;
    if (text) {
        snprintf(why, size, "%s", text);
    } else if (type) {
        py.clear();
        void *name = py.attribute(type, "__qualname__");
        const char *n = name ? py.utf8(name, NULL) : NULL;
        if (n) snprintf(why, size, "%s (its text could not be formatted)", n);
        py.decref(name);
    }
    py.clear();
    void *held[] = {joined, empty, lines, format, module, tb, value, type};
    for (size_t i = 0; i < sizeof held / sizeof held[0]; i++) py.decref(held[i]); /* Py_DecRef takes NULL */
    py.clear(); /* a destructor run by those releases may raise too */
    size_t end = strlen(why);
    while (end && why[end - 1] == '\n') why[--end] = '\0';
}

int table_step(const Table *table, double t, double h, char *why, size_t size) {
    if (!table->step || !py.ready) return STEP_UNAVAILABLE;
    int gil = py.ensure();
    void *time = py.from_double(t), *length = py.from_double(h);
    void *result = time && length ? py.call(table->step, time, length, NULL) : NULL;
    long outcome = result ? py.as_long(result) : STEP_RAISED;
    py.decref(result);
    py.decref(time);
    py.decref(length);
    if (py.occurred()) {
        format_exception(why, size);
        fprintf(stderr, "doStep at t = %.17g s: the model's Python raised:\n%s\n", t, why);
        outcome = STEP_RAISED;
    } else if (outcome < STEP_DONE || outcome > STEP_REFUSED) {
        snprintf(why, size, "the model's step gave no outcome of a doStep (%ld)", outcome);
        outcome = STEP_RAISED;
    }
    py.release(gil);
    return (int)outcome;
}

int table_allows(const Table *table, int kind, int settable, const unsigned int vr[], size_t n) {
    if (!table->values || (n && !vr)) return 0;
    const unsigned char *access = (const unsigned char *)(table->values + table->n);
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= table->n) return 0;
        unsigned char code = access[vr[i]];
        if ((code & KIND_MASK) != kind || (settable && !(code & SETTABLE))) return 0;
    }
    return 1;
}

size_t table_bad_integer(const Table *table, const unsigned int vr[], size_t n) {
    for (size_t i = 0; i < n; i++) {
        double x = table->values[vr[i]];
        if (!(x >= -2147483648.0 && x <= 2147483647.0) || x != floor(x)) return i; /* NaN fails the first */
    }
    return n;
}

void table_free(Table *table) {
    free(table->values);
    table->values = NULL;
    table->n = 0;
    table->step = NULL;
}

int escalate(int returned, int logged) { return logged != 2 && logged > returned ? logged : returned; }
