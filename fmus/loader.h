/* What the FMI halves of the loader shim (loader_fmi2.c, loader_fmi3.c) use of its Python half. */
#ifndef AUV_COSIM_LOADER_H
#define AUV_COSIM_LOADER_H

#define EXPORT __attribute__((visibility("default")))

extern void *real;        /* the runtime's binary, once load() succeeded */
extern char problem[4096]; /* why load() failed */

/* Bring Python (unless the host has it) and open the runtime's binary; 0 with `problem` set on failure. */
int load(void);
/* Whether the slave script that <resources>/slavemodule.txt names can be read; 0 with `problem` set if
 * not. Both runtimes' binaries then call a NULL class and crash the host, so the shim refuses first. */
int slave_present(const char *resources);
/* Count instances, so the runtime's Python state is released with the last one. */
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
/* the status a call returns: the worse of what the runtime returned and a warning or error it logged */
int escalate(int returned, int logged);

#endif
