/* mem.h - large buffers (SPEC §8: scene files of hundreds of MB). */
#ifndef MEM_H
#define MEM_H

#include <stddef.h>

/* Like malloc, realloc and free, for the few big arrays (scene text and
 * primitives, grid, image). On Linux, blocks from 64 KB up are mappings of
 * their own, their data on a 2 MB boundary and marked for huge pages, and
 * their pages populated in one call when they are made or grow - fresh
 * memory otherwise costs a page fault each 4 KB, and in a virtual machine
 * those made a quarter of the time to read a million spheres. They grow by
 * remapping (copied once, when they first reach 2 MB, so that their first
 * pages are huge ones too). So a block is resident up to its size (for a
 * doubling array, up to twice what it holds). Blocks are aligned as
 * malloc's are; mapped ones, 64-byte aligned at least.
 * A pointer from here goes back through mem_free only. */
void *mem_alloc(size_t n);
void *mem_realloc(void *p, size_t n);
void  mem_free(void *p);

#endif
