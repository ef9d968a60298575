/* mem.h - large buffers (SPEC §8: scene files of hundreds of MB). */
#ifndef MEM_H
#define MEM_H

#include <stddef.h>

/* Like malloc, realloc and free, for the few big arrays (scene text and
 * primitives, grid, image). On Linux, blocks from 64 KB up are mappings of
 * their own: they grow by remapping, never by copying, are marked for huge
 * pages, and have their pages populated in one call when they are made or
 * grow - fresh memory otherwise costs a page fault each 4 KB, a sixth of
 * the time to read a million spheres. So a block is resident up to its
 * size (for a doubling array, up to twice what it holds). Blocks are
 * 64-byte aligned. A pointer from here goes back through mem_free only. */
void *mem_alloc(size_t n);
void *mem_realloc(void *p, size_t n);
void  mem_free(void *p);

#endif
