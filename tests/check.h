/* tests/check.h - the unit tests' harness: CHECK reports a failed condition
 * in GNU form (FILE:LINE: check failed: COND) and counts it; check_summary
 * ends each test's main. */
#ifndef CHECK_H
#define CHECK_H

#include <stdint.h>
#include <stdio.h>

static int nfail, ncheck;

#define CHECK(c) do { ncheck++; if (!(c)) { nfail++; \
    fprintf(stderr, "%s:%d: check failed: %s\n", __FILE__, __LINE__, #c); } } while (0)

/* "N checks, M failed" on stdout; the exit status of the test */
static int check_summary(void)
{
    printf("%d checks, %d failed\n", ncheck, nfail);
    return nfail != 0;
}

/* the unit tests' random numbers (xorshift64, Marsaglia 2003): the same
 * sequence on every machine */
static uint64_t xorshift(uint64_t *s)
{
    uint64_t x = *s;
    x ^= x << 13;
    x ^= x >> 7;
    x ^= x << 17;
    return *s = x;
}

#endif
