/* What the FMI halves of the loader shim (loader_fmi2.c, loader_fmi3.c) use of its Python half. */
#ifndef AUV_COSIM_LOADER_H
#define AUV_COSIM_LOADER_H

#define EXPORT __attribute__((visibility("default")))

extern void *real;        /* the runtime's binary, once load() succeeded */
extern char problem[4096]; /* why load() failed */

/* Bring Python (unless the host has it) and open the runtime's binary; 0 with `problem` set on failure. */
int load(void);
/* Count instances, so the runtime's Python state is released with the last one. */
void instance_born(void);
void instance_freed(void);

#endif
