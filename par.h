/* par.h - one piece of work split into parts, one thread each. */
#ifndef PAR_H
#define PAR_H

#include <stddef.h>

/* FN on each of the N parts of SIZE bytes at PARTS: part 0 on this thread,
 * parts 1 to PAR_MAX - 1 on threads of their own, any further ones here
 * after part 0; a part whose thread cannot start runs here too. Returns
 * when all are done. (The callers make at most PAR_MAX parts.) */
#define PAR_MAX 8
void par_run(void *(*fn)(void *), void *parts, size_t size, int n);

#endif
