/* par.h - one piece of work split into parts, one thread each. */
#ifndef PAR_H
#define PAR_H

#include <stddef.h>

/* FN on each of the N parts (N at most PAR_MAX) of SIZE bytes at PARTS:
 * part 0 on this thread, the others on threads of their own; a part whose
 * thread cannot start runs here, after part 0. Returns when all are done. */
#define PAR_MAX 8
void par_run(void *(*fn)(void *), void *parts, size_t size, int n);

#endif
