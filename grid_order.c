/* grid_order.c - a cloud's primitives renumbered along a Z-order (Morton)
 * curve, so that neighbours in space are near in memory (SPEC §8). */
#include "grid_impl.h"

#include <string.h>

#include "mem.h"
#include "par.h"

/* Clouds of primitives written in no order in space (random points, say)
 * send each ray's tests all over memory. From GRID_SORT_MIN primitives up,
 * a volume grid numbers its triangles, and its spheres, along a Z-order
 * (Morton) curve through the centres of their boxes, and keeps its own
 * copy of them in that order. (Surfaces are left in file order: meshes are
 * written in an order that is near in space already, and the curve's was
 * no better for them.) */
#define GRID_SORT_BITS 10               /* per axis: spread3's masks are for 10 */

/* the low 10 bits of X, two zero bits after each */
static uint32_t spread3(uint32_t x)
{
    x &= 0x3ff;
    x = (x | x << 16) & 0x030000ffu;
    x = (x | x << 8) & 0x0300f00fu;
    x = (x | x << 4) & 0x030c30c3u;
    x = (x | x << 2) & 0x09249249u;
    return x;
}

static uint32_t curve_key(const Grid *g, uint32_t p)
{
    const double top = (double)((1u << GRID_SORT_BITS) - 1);
    double lo[3], hi[3];
    uint32_t c[3];
    int k;
    prim_bounds(g, p, lo, hi);
    for (k = 0; k < 3; k++) {
        double x = ((lo[k] + hi[k]) * 0.5 - g->top.lo[k]) / (g->top.hi[k] - g->top.lo[k]) * top;
        c[k] = x >= 1 ? (x < top ? (uint32_t)x : (uint32_t)top) : 0;    /* NaN: 0 */
    }
    return spread3(c[0]) | spread3(c[1]) << 1 | spread3(c[2]) << 2;
}

/* A[0..N) (key << 32 | number) in key order, equal keys in number order:
 * least significant digit first, 3 passes of 10 bits through a scratch
 * buffer; -1 when out of memory. */
static int sort_keys(uint64_t *a, size_t n)
{
    uint64_t *src = a, *dst = mem_alloc((n ? n : 1) * sizeof *dst), *t;
    size_t count[1u << GRID_SORT_BITS];
    int pass;
    if (dst == NULL) return -1;
    for (pass = 0; pass < 3; pass++) {
        const int shift = 32 + GRID_SORT_BITS * pass;
        const uint64_t mask = (1u << GRID_SORT_BITS) - 1;
        size_t i, sum = 0;
        memset(count, 0, sizeof count);
        for (i = 0; i < n; i++) count[src[i] >> shift & mask]++;
        for (i = 0; i < sizeof count / sizeof count[0]; i++) {
            size_t c = count[i];
            count[i] = sum;
            sum += c;
        }
        for (i = 0; i < n; i++) dst[count[src[i] >> shift & mask]++] = src[i];
        t = src;
        src = dst;
        dst = t;
    }
    /* three passes, one per axis: the keys end in the scratch buffer */
    memcpy(a, src, n * sizeof *a);
    mem_free(src);
    return 0;
}

static void *part_keys(void *arg)
{
    BuildPart *pt = arg;
    uint32_t i;
    for (i = pt->p0; i < pt->p1; i++) pt->key[i] = (uint64_t)curve_key(pt->g, i) << 32 | i;
    return NULL;
}

/* the new order's triangles and spheres, from the sorted keys */
static void *part_gather(void *arg)
{
    BuildPart *pt = arg;
    Grid *g = pt->g;
    const uint32_t nt = g->ntri;
    uint32_t i;
    for (i = pt->p0; i < pt->p1; i++) {
        uint32_t from = (uint32_t)pt->key[i];
        g->id[i] = from;
        if (i < nt)
            memcpy(g->tri_own + 9 * (size_t)i, g->sc->tri_v + 9 * (size_t)from, 9 * sizeof *g->tri_own);
        else
            memcpy(pt->sph + 4 * (size_t)(i - nt), g->sph + 4 * (size_t)(from - nt), 4 * sizeof *pt->sph);
    }
    return NULL;
}

int reorder_prims(Grid *g, BuildPart *part, int nparts)
{
    const uint32_t n = g->nprim, nt = g->ntri, ns = n - nt;
    uint64_t *key = mem_alloc((size_t)n * sizeof *key);
    double *sph = NULL;
    int k, rc = -1;
    if (key == NULL) return -1;
    for (k = 0; k < nparts; k++) part[k].key = key;
    par_run(part_keys, part, sizeof *part, nparts);
    /* triangles and spheres each among themselves: the spheres' numbers
     * stay after the triangles' */
    if (sort_keys(key, nt) != 0 || sort_keys(key + nt, ns) != 0) goto out;
    g->id = mem_alloc((size_t)n * sizeof *g->id);
    g->tri_own = mem_alloc((nt ? (size_t)nt : 1) * 9 * sizeof *g->tri_own);
    sph = mem_alloc((ns ? (size_t)ns : 1) * 4 * sizeof *sph);
    if (g->id == NULL || g->tri_own == NULL || sph == NULL) goto out;
    for (k = 0; k < nparts; k++) part[k].sph = sph;
    par_run(part_gather, part, sizeof *part, nparts);
    mem_free(g->sph);
    g->sph = sph;
    sph = NULL;
    g->tri_v = g->tri_own;
    rc = 0;
out:
    mem_free(sph);
    mem_free(key);
    return rc;
}
