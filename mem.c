/* mem.c - big buffers: own mappings, populated, on huge pages where Linux
 * has them; plain malloc elsewhere. A header just before each block's data
 * says which. */
#if defined(__linux__)
#define _GNU_SOURCE            /* mremap; MAP_ANONYMOUS, MADV_* */
#endif
#include "mem.h"

#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#if defined(__linux__)
#include <sys/mman.h>
#include <unistd.h>
#endif

#define MEM_HEADER 64                    /* keeps malloc's alignment */
#define MEM_MAP_MIN ((size_t)64 << 10)   /* smaller blocks come from malloc */
#define MEM_HUGE ((size_t)2 << 20)       /* a huge page, where the system has them */

typedef struct Block {
    size_t mapped;                       /* size of the mapping; 0: malloc'd */
    size_t size;                         /* bytes asked for */
} Block;

static Block *header(void *data) { return (Block *)((char *)data - MEM_HEADER); }

#if defined(__linux__) && defined(MAP_ANONYMOUS) && defined(MREMAP_MAYMOVE)
#define MEM_MAPS 1
/* ThreadSanitizer does not see mremap give up the old pages: when another
 * thread's mapping takes their addresses, it reports a race with this one.
 * There, blocks grow by copying. */
#if defined(__SANITIZE_THREAD__)          /* gcc */
#define COPY_ALWAYS 1
#elif defined(__has_feature)              /* clang */
#if __has_feature(thread_sanitizer)
#define COPY_ALWAYS 1
#endif
#endif
#ifndef COPY_ALWAYS
#define COPY_ALWAYS 0
#endif

/* A mapped block: one page for the header (at its end, just before the
 * data), then the data, which starts on a huge-page boundary. A huge page
 * covers only an aligned 2 MB of a mapping; so placed, data of 2^k bytes is
 * all huge pages, where a header in front would push its last bytes into a
 * huge page of their own, and a mapping where the kernel puts it (at a page
 * boundary) would lose one at each end. */
static size_t page_size(void)
{
    long s = sysconf(_SC_PAGESIZE);
    return s >= MEM_HEADER ? (size_t)s : 4096;
}

static size_t map_size(size_t n)
{
    const size_t page = page_size();
    return page + ((n + page - 1) & ~(page - 1));
}

static char *base_of(void *data) { return (char *)data - page_size(); }

/* A fresh mapping of SIZE bytes whose data (from its second page) starts
 * on a huge-page boundary; the spare head and tail are given back. Where
 * there is no room for the spare (a limit on the address space), one
 * where the kernel puts it. NULL when there is no room at all. */
static char *map_aligned(size_t size)
{
    size_t head;
    char *p = MAP_FAILED;
    if (size <= SIZE_MAX - MEM_HUGE)
        p = mmap(NULL, size + MEM_HUGE, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (p == MAP_FAILED) {
        p = mmap(NULL, size, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
        return p == MAP_FAILED ? NULL : p;
    }
    head = (MEM_HUGE - ((uintptr_t)p + page_size()) % MEM_HUGE) % MEM_HUGE;
    if (head > 0) munmap(p, head);
    munmap(p + head + size, MEM_HUGE - head);
    return p + head;
}

/* The pages [FROM, SIZE) of the mapping at BASE, fresh: their page tables
 * made in one call rather than a fault per page. The whole mapping is
 * marked for huge pages (a mapping with parts marked and parts not is
 * several to the kernel, and mremap moves only one). Each call is a hint:
 * its failure changes nothing. */
static void prepare(char *base, size_t from, size_t size)
{
#if defined(MADV_HUGEPAGE)
    madvise(base, size, MADV_HUGEPAGE);
#endif
#if defined(MADV_POPULATE_WRITE)
    madvise(base + from, size - from, MADV_POPULATE_WRITE);
#else
    (void)base; (void)from; (void)size;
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
        char *p = map_aligned(size);
        if (p == NULL) return NULL;
        prepare(p, 0, size);
        p += page_size();
        b = header(p);
        b->mapped = size;
        b->size = n;
        return p;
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
    b = header(p);
#ifdef MEM_MAPS
    if (b->mapped > 0) {
        const size_t page = page_size(), size = map_size(n), old = b->mapped;
        char *base = (char *)p - page, *q;
        if (size == old) {
            b->size = n;
            return p;
        }
        if (COPY_ALWAYS || (old < MEM_HUGE + page && size >= MEM_HUGE + page)) {
            /* Copied, not moved, when it first reaches a huge page: its
             * old pages are small ones, and moved they would stay so. With
             * no room for a copy, it is remapped as below. */
            char *c = mem_alloc(n);
            if (c != NULL) {
                memcpy(c, p, b->size < n ? b->size : n);
                munmap(base, old);
                return c;
            }
            if (COPY_ALWAYS) return NULL;
        }
        q = mremap(base, old, size, 0);          /* in place; a shrink always is */
        if (q == MAP_FAILED && size >= MEM_HUGE + page) {
            /* no room to grow in place: moved whole to a fresh aligned
             * place, the old (huge) pages at its head */
            char *to = map_aligned(size);
            if (to != NULL) {
                q = mremap(base, old, size, MREMAP_MAYMOVE | MREMAP_FIXED, to);
                if (q == MAP_FAILED) munmap(to, size);
            }
        }
        /* or, with no room for both, wherever the kernel moves it */
        if (q == MAP_FAILED) q = mremap(base, old, size, MREMAP_MAYMOVE);
        if (q == MAP_FAILED) return NULL;
        if (size > old) prepare(q, old, size);
        b = header(q + page);
        b->mapped = size;
        b->size = n;
        return q + page;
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
    b = header(p);
#ifdef MEM_MAPS
    if (b->mapped > 0) {
        munmap(base_of(p), b->mapped);
        return;
    }
#endif
    free(b);
}
