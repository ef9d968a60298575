/* mem.c - big buffers: own mappings, populated, with a huge-page hint on
 * Linux; plain malloc elsewhere. Each block starts with a header saying
 * which. */
#if defined(__linux__)
#define _GNU_SOURCE            /* mremap; MAP_ANONYMOUS, MADV_* */
#endif
#include "mem.h"

#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#if defined(__linux__)
#include <sys/mman.h>
#endif

#define MEM_HEADER 64                    /* keeps the data 64-byte aligned */
#define MEM_MAP_MIN ((size_t)64 << 10)   /* smaller blocks come from malloc */

typedef struct Block {
    size_t mapped;                       /* size of the mapping; 0: malloc'd */
    size_t size;                         /* bytes asked for */
} Block;

#if defined(__linux__) && defined(MAP_ANONYMOUS) && defined(MREMAP_MAYMOVE)
#define MEM_MAPS 1
static size_t map_size(size_t n)
{
    const size_t page = 4096;
    return (n + MEM_HEADER + page - 1) & ~(page - 1);
}

static void hint(void *p, size_t size)
{
#if defined(MADV_HUGEPAGE)
    madvise(p, size, MADV_HUGEPAGE);     /* a hint: its failure changes nothing */
#else
    (void)p; (void)size;
#endif
}

static void populate(void *p, size_t size)
{
#if defined(MADV_POPULATE_WRITE)
    madvise(p, size, MADV_POPULATE_WRITE);
#else
    (void)p; (void)size;
#endif
}
#endif

void *mem_alloc(size_t n)
{
    Block *b;
    if (n > SIZE_MAX - 2 * MEM_MAP_MIN) return NULL;
#ifdef MEM_MAPS
    if (n >= MEM_MAP_MIN) {
        size_t size = map_size(n);
        void *p = mmap(NULL, size, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
        if (p == MAP_FAILED) return NULL;
        hint(p, size);
        populate(p, size);
        b = p;
        b->mapped = size;
        b->size = n;
        return (char *)p + MEM_HEADER;
    }
#endif
    b = malloc(n + MEM_HEADER);
    if (b == NULL) return NULL;
    b->mapped = 0;
    b->size = n;
    return (char *)b + MEM_HEADER;
}

void *mem_realloc(void *p, size_t n)
{
    Block *b;
    if (p == NULL) return mem_alloc(n);
    if (n > SIZE_MAX - 2 * MEM_MAP_MIN) return NULL;
    b = (Block *)((char *)p - MEM_HEADER);
#ifdef MEM_MAPS
    if (b->mapped > 0) {
        size_t size = map_size(n), old = b->mapped;
        void *q;
        if (size == old) return p;
#ifdef __SANITIZE_THREAD__
        /* ThreadSanitizer does not see mremap give up the old pages: when
         * another thread's mapping takes their addresses, it reports a
         * race with this one. Copy there instead. */
        if ((q = mem_alloc(n)) == NULL) return NULL;
        memcpy(q, p, b->size < n ? b->size : n);
        munmap(b, old);
        return q;
#else
        q = mremap(b, old, size, MREMAP_MAYMOVE);
        if (q == MAP_FAILED) return NULL;
        hint(q, size);
        if (size > old) populate((char *)q + old, size - old);
        b = q;
        b->mapped = size;
        b->size = n;
        return (char *)q + MEM_HEADER;
#endif
    }
    if (n >= MEM_MAP_MIN) {          /* outgrows malloc: move to a mapping */
        void *q = mem_alloc(n);
        if (q == NULL) return NULL;
        memcpy(q, p, b->size);
        free(b);
        return q;
    }
#endif
    b = realloc(b, n + MEM_HEADER);
    if (b == NULL) return NULL;
    b->size = n;
    return (char *)b + MEM_HEADER;
}

void mem_free(void *p)
{
    Block *b;
    if (p == NULL) return;
    b = (Block *)((char *)p - MEM_HEADER);
#ifdef MEM_MAPS
    if (b->mapped > 0) {
        munmap(b, b->mapped);
        return;
    }
#endif
    free(b);
}
