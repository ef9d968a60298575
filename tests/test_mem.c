/* tests/test_mem.c - unit tests of mem.c: what a block holds survives every
 * way it can grow or shrink (malloc'd, mapped, copied when it first reaches
 * 2 MB, grown in place or moved), every block is aligned for any type, and
 * on Linux a block of 64 KB or more is 64-byte aligned and one of 2 MB or
 * more has its data on a 2 MB boundary, where huge pages can cover it
 * whole. */
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "check.h"
#include "mem.h"

#define MB ((size_t)1 << 20)

/* byte I of a block filled by fill(): a pattern that moving or copying a
 * page to the wrong place would break */
static unsigned char pattern(size_t i, unsigned seed)
{
    return (unsigned char)((i * 2654435761u) >> 13 ^ (i >> 12) ^ seed);
}

static void fill(unsigned char *p, size_t from, size_t to, unsigned seed)
{
    size_t i;
    for (i = from; i < to; i++) p[i] = pattern(i, seed);
}

static int holds(const unsigned char *p, size_t n, unsigned seed)
{
    size_t i;
    for (i = 0; i < n; i++)
        if (p[i] != pattern(i, seed)) return 0;
    return 1;
}

static int aligned(const void *p, size_t a) { return (uintptr_t)p % a == 0; }

/* aligned as mem.h promises for a block of N bytes */
static int block_aligned(const void *p, size_t n)
{
    int ok = aligned(p, sizeof(double)) && aligned(p, sizeof(void *)) && aligned(p, sizeof(uint64_t));
#if defined(__linux__)
    if (n >= 64 * 1024) ok &= aligned(p, 64);
    if (n >= 2 * MB) ok &= aligned(p, 2 * MB);
#else
    (void)n;
#endif
    return ok;
}

/* P resized to N bytes by mem_realloc; a failure is a failed check */
static unsigned char *resize(unsigned char *p, size_t n)
{
    unsigned char *q = mem_realloc(p, n);
    CHECK(q != NULL);
    return q;
}

static size_t min_size(size_t a, size_t b) { return a < b ? a : b; }

/* one block grown by doubling from 64 bytes to 64 MB, the way the reader's
 * arrays grow, then shrunk step by step, its contents checked each time */
static void doubling(unsigned seed)
{
    size_t n = 64, have = 0;
    unsigned char *p = NULL;
    int ok = 1, al = 1;
    for (; n <= 64 * MB; n *= 2) {
        unsigned char *q = resize(p, n);
        if (q == NULL) break;
        p = q;
        ok &= holds(p, have, seed);
        al &= block_aligned(p, n);
        fill(p, have, n, seed);
        have = n;
    }
    CHECK(ok);
    CHECK(al);
    for (n = have / 3; p != NULL && n >= 64; n /= 3) {
        unsigned char *q = resize(p, n);
        if (q == NULL) break;
        p = q;
        CHECK(holds(p, n, seed));
        CHECK(block_aligned(p, n));
    }
    mem_free(p);
}

/* blocks that straddle the sizes where the way of growing changes: just
 * below and above 64 KB (malloc to a mapping) and 2 MB (copied) */
static void edges(void)
{
    static const size_t sizes[] = {65535, 65536, 65537, 2 * MB - 64, 2 * MB, 2 * MB + 1,
                                   4 * MB + 4096, 3 * MB + 1};
    size_t i, j;
    for (i = 0; i < sizeof sizes / sizeof sizes[0]; i++)
        for (j = 0; j < sizeof sizes / sizeof sizes[0]; j++) {
            unsigned char *p = mem_alloc(sizes[i]), *q;
            size_t keep = min_size(sizes[i], sizes[j]);
            CHECK(p != NULL);
            if (p == NULL) continue;
            CHECK(block_aligned(p, sizes[i]));
            fill(p, 0, sizes[i], (unsigned)(i * 7 + j));
            q = resize(p, sizes[j]);
            if (q == NULL) {
                mem_free(p);
                continue;
            }
            CHECK(block_aligned(q, sizes[j]));
            CHECK(holds(q, keep, (unsigned)(i * 7 + j)));
            memset(q, 0xa5, sizes[j]);          /* all of it is writable */
            mem_free(q);
        }
}

/* many blocks at once, grown in turns, so that each finds its neighbours
 * in the way and has to move */
static void interleaved(void)
{
    enum { K = 6 };
    unsigned char *p[K] = {0};
    size_t n = 32 * 1024, have = 0;
    int k, ok = 1, failed = 0;
    /* on a failure, the round stops and HAVE stays what every block holds */
    for (; n <= 16 * MB && !failed; n *= 2) {
        for (k = 0; k < K; k++) {
            unsigned char *q = resize(p[k], n);
            if (q == NULL) {
                failed = 1;
                break;
            }
            p[k] = q;
            ok &= holds(p[k], have, (unsigned)k) && block_aligned(p[k], n);
            fill(p[k], have, n, (unsigned)k);
        }
        if (!failed) have = n;
    }
    for (k = 0; k < K; k++) {
        ok &= p[k] != NULL && holds(p[k], have, (unsigned)k);
        mem_free(p[k]);
    }
    CHECK(ok);
}

/* a block resized at random between 1 byte and 16 MB, its kept part
 * checked each time */
static void random_walk(void)
{
    uint64_t st = 0x9e3779b97f4a7c15u;
    unsigned char *p = NULL;
    size_t have = 0;
    int i, ok = 1;
    for (i = 0; i < 200; i++) {
        uint64_t r = xorshift(&st);
        size_t n = (size_t)1 << (r % 24), keep;
        unsigned char *q;
        n += (size_t)(xorshift(&st) % n);
        q = resize(p, n);
        if (q == NULL) break;
        p = q;
        keep = min_size(have, n);
        ok &= holds(p, keep, 3) && block_aligned(p, n);
        fill(p, keep, n, 3);
        have = n;
    }
    CHECK(ok);
    mem_free(p);
}

int main(void)
{
    doubling(1);
    doubling(2);
    edges();
    interleaved();
    random_walk();
    mem_free(NULL);                         /* as free(NULL): nothing */
    return check_summary();
}
