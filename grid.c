/* grid.c - the two-level uniform grid: built by counting then scattering
 * into flat arrays, walked by a 3D-DDA (Amanatides and Woo, Eurographics
 * 1987) for nearest and any hits (SPEC §6, §8). */
#include "grid.h"

#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "mem.h"
#include "par.h"

/* Triangle tests four at a time where SSE2 is there (every x86-64), unless
 * built with -DGRID_NO_SIMD; the portable path tests one at a time, with
 * the same answers. */
#if defined(__SSE2__) && !defined(GRID_NO_SIMD)
#include <emmintrin.h>
#define GRID_SIMD 1
#else
#define GRID_SIMD 0
#endif

/* The lanes must round as the one-at-a-time test does: no multiply-add
 * fused in one and not the other. The Makefile says -ffp-contract=off;
 * this says it here too for a build without it (gcc in C99 mode does not
 * fuse; clang would, with FMA). */
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#endif

/* Two shapes of grid, chosen per scene. Primitives that fill space (clouds
 * of spheres or triangles) get about 2 top cells per primitive, and a
 * sub-grid in each top cell of more than 16.
 * Primitives that form surfaces leave most cells of such a grid empty and
 * crowd the rest, and get a coarse top level of 8 N^0.6 cells for N
 * primitives, with a sub-grid in every top cell of more than 4: for
 * surfaces of small triangles about N^0.6 top cells with one level of
 * nesting is optimal (Ize, Shirley and Parker, "Grid Creation Strategies
 * for Efficient Ray Tracing", 2007). From 32768 primitives on, N^0.8
 * cells is more: a big mesh on a wide floor (icosphere, teapot_stadium)
 * lies in a few of the cells the floor sets, and their sub-grids grow
 * with it (render time at one thread, fastest of 7: icosphere -2.8 %,
 * teapot_stadium -0.6 %, terrain level, but its build about 10 % longer;
 * 2 N^0.8, more than 8 N^0.6 from 1024 primitives on, -3.9 and -1.6 %).
 * Either way a sub-grid has 2 cells per primitive of its top cell. The constants were found by measuring the
 * bench scenes (sub-grids of 4 cells per primitive, before, took no
 * bench scene less time, and their cells twice the memory). */
#define GRID_VOLUME_LAMBDA   2.0
#define GRID_VOLUME_DENSE    16
#define GRID_SURFACE_LAMBDA  8.0
#define GRID_SURFACE_EXP     0.6
#define GRID_SURFACE_BIG_EXP 0.8      /* 1 N^0.8 where that is more */
#define GRID_SURFACE_DENSE   4
#define GRID_LAMBDA_SUB      2.0
#define GRID_SAMPLE          65536     /* primitives sampled to tell the shape */
#define GRID_MAX_AXIS   4096
#define GRID_MAX_CELLS  (1u << 26)
#define GRID_SUB_MAX_AXIS 128
/* Single-precision triangle tests are used while every coordinate and the
 * ray origin stay within [2^-40, 2^40] in magnitude: beyond, products of
 * three coordinates leave the float range (the scene allows 1e18). */
#define GRID_FLOAT_MAX  1099511627776.0     /* 2^40 */
#define GRID_FLOAT_MIN  (1.0 / 1099511627776.0)
/* float hit points and distances are off by a few ulps of the coordinates
 * involved: cells are widened, and walks reach, this share of them */
#define GRID_ULPS       (1.0 / 262144.0)        /* 2^-18 */
/* A ray whose origin has a coordinate more than GRID_FAR times the largest
 * |coordinate| of the primitives' bounds (a distant camera) is tested from
 * where its line enters the grid's box instead: from there, the float test's rounding of
 * the coordinates (three roundings of 2^-24 of (16 + 1) times that
 * coordinate) stays within the cells' doubled margin, which it would not
 * from a far origin; the hit distances stay in the query's terms. */
#define GRID_FAR        16.0
#define GRID_SHIFT_ULPS (1.0 / 1125899906842624.0)  /* 2^-50 */

/* The per-primitive and per-cell steps of the walks must be inlined into
 * them; gcc's heuristics leave some as calls, which cost a third of a
 * triangle test. */
#if defined(__GNUC__)
#define HOT static inline __attribute__((always_inline))
#define COLD static __attribute__((noinline))
#else
#define HOT static inline
#define COLD static
#endif

/* d's sign bit, as the walks take it: -0 counts as negative */
HOT int negative(double d)
{
    return d < 0 || (d == 0 && signbit(d));
}

/* coordinate K of P */
HOT double coord(Vec3 p, int k)
{
    return k == 0 ? p.x : k == 1 ? p.y : p.z;
}

void ray_init(Ray *r, Vec3 o, Vec3 d)
{
    const double dd[3] = {d.x, d.y, d.z}, ax = fabs(d.x), ay = fabs(d.y), az = fabs(d.z);
    const float df[3] = {(float)d.x, (float)d.y, (float)d.z};
    int kx, ky, kz, k;
    r->o = o;
    r->d = d;
    r->inv[0] = 1.0 / d.x;
    r->inv[1] = 1.0 / d.y;
    r->inv[2] = 1.0 / d.z;
    r->of[0] = (float)o.x;
    r->of[1] = (float)o.y;
    r->of[2] = (float)o.z;
    kz = ay > ax ? 1 : 0;
    if (az > (kz ? ay : ax)) kz = 2;
    kx = kz == 2 ? 0 : kz + 1;
    ky = kx == 2 ? 0 : kx + 1;
    if (dd[kz] < 0) {                 /* keep the winding's sign */
        k = kx; kx = ky; ky = k;
    }
    r->kx = kx; r->ky = ky; r->kz = kz;
    r->neg[0] = negative(d.x);
    r->neg[1] = negative(d.y);
    r->neg[2] = negative(d.z);
    r->sz = 1.0f / df[kz];
    r->sx = df[kx] * r->sz;
    r->sy = df[ky] * r->sz;
}

/* ------------------------------------------------------------------ */
/* primitive tests                                                     */

/* Watertight ray/triangle test in float: vertices translated to the ray
 * origin and sheared so the ray is the +z axis; the signs of the three 2D
 * edge functions decide, recomputed in double when one is exactly zero, so
 * a ray through a shared edge or vertex hits at least one of the triangles. */
HOT int tri_test_f(const Ray *r, const float *v, float *tout)
{
    const int kx = r->kx, ky = r->ky, kz = r->kz;
    const float ox = r->of[kx], oy = r->of[ky], oz = r->of[kz];
    const float sx = r->sx, sy = r->sy;
    const float az = v[kz] - oz, bz = v[3 + kz] - oz, cz = v[6 + kz] - oz;
    const float ax = (v[kx] - ox) - sx * az, ay = (v[ky] - oy) - sy * az;
    const float bx = (v[3 + kx] - ox) - sx * bz, by = (v[3 + ky] - oy) - sy * bz;
    const float cx = (v[6 + kx] - ox) - sx * cz, cy = (v[6 + ky] - oy) - sy * cz;
    float u = cx * by - cy * bx;
    float w = bx * ay - by * ax;
    float vv = ax * cy - ay * cx;
    float det, tt;
    /* one branch for the common miss: signs that differ, none zero */
    if (((u == 0.0f) | (vv == 0.0f) | (w == 0.0f)) == 0) {
        const int nu = u < 0.0f, nv = vv < 0.0f, nw = w < 0.0f;
        if ((nu ^ nv) | (nu ^ nw)) return 0;
    } else {
        double ud = (double)cx * by - (double)cy * bx;
        double vd = (double)ax * cy - (double)ay * cx;
        double wd = (double)bx * ay - (double)by * ax;
        if (((ud < 0) | (vd < 0) | (wd < 0)) & ((ud > 0) | (vd > 0) | (wd > 0))) return 0;
        u = (float)ud; vv = (float)vd; w = (float)wd;
    }
    det = u + vv + w;
    if (det == 0.0f) return 0;
    tt = r->sz * (u * az + vv * bz + w * cz);
    *tout = tt / det;
    return 1;
}

/* The same test in double, for scenes or origins outside the float range. */
HOT int tri_test_d(const Ray *r, const float *v, double *tout)
{
    const double dd[3] = {r->d.x, r->d.y, r->d.z}, oo[3] = {r->o.x, r->o.y, r->o.z};
    const int kx = r->kx, ky = r->ky, kz = r->kz;
    const double sx = dd[kx] / dd[kz], sy = dd[ky] / dd[kz], sz = 1.0 / dd[kz];
    const double az = v[kz] - oo[kz], bz = v[3 + kz] - oo[kz], cz = v[6 + kz] - oo[kz];
    const double ax = (v[kx] - oo[kx]) - sx * az, ay = (v[ky] - oo[ky]) - sy * az;
    const double bx = (v[3 + kx] - oo[kx]) - sx * bz, by = (v[3 + ky] - oo[ky]) - sy * bz;
    const double cx = (v[6 + kx] - oo[kx]) - sx * cz, cy = (v[6 + ky] - oo[ky]) - sy * cz;
    const double u = cx * by - cy * bx, vv = ax * cy - ay * cx, w = bx * ay - by * ax;
    double det;
    if ((u < 0 || vv < 0 || w < 0) && (u > 0 || vv > 0 || w > 0)) return 0;
    det = u + vv + w;
    if (det == 0) return 0;
    *tout = sz * (u * az + vv * bz + w * cz) / det;
    return 1;
}

int grid_triangle_test(const Ray *r, const float *v, float *t)
{
    return tri_test_f(r, v, t);
}

/* Roots t0 <= t1 of ray/sphere in double; 0 when the line misses. S: centre
 * and radius squared. The discriminant comes from the centre's distance to
 * the line and the near root from the product of the roots, so neither
 * cancels for small spheres far away. */
HOT int sph_roots(const Ray *r, const double *s, double *t0, double *t1)
{
    const double fx = r->o.x - s[0], fy = r->o.y - s[1], fz = r->o.z - s[2];
    const double b = fx * r->d.x + fy * r->d.y + fz * r->d.z;
    const double hx = fx - b * r->d.x, hy = fy - b * r->d.y, hz = fz - b * r->d.z;
    const double disc = s[3] - (hx * hx + hy * hy + hz * hz);
    double q, c;
    if (!(disc >= 0)) return 0;
    q = b >= 0 ? -b - sqrt(disc) : -b + sqrt(disc);
    c = fx * fx + fy * fy + fz * fz - s[3];
    if (q == 0) {
        *t0 = *t1 = 0;
    } else if (c / q < q) {
        *t0 = c / q;
        *t1 = q;
    } else {
        *t0 = q;
        *t1 = c / q;
    }
    return 1;
}

/* t in (tmin, limit), or (tmin, limit] when INCL */
HOT int in_range(double t, double tmin, double limit, int incl)
{
    return t > tmin && (t < limit || (incl && t == limit));
}

int grid_sphere_test(const Ray *r, Vec3 c, double radius, double tmin, double tmax, double *t)
{
    double s[4], t0, t1;
    s[0] = c.x; s[1] = c.y; s[2] = c.z; s[3] = radius * radius;
    if (!sph_roots(r, s, &t0, &t1)) return 0;
    if (in_range(t0, tmin, tmax, 0)) *t = t0;
    else if (in_range(t1, tmin, tmax, 0)) *t = t1;
    else return 0;
    return 1;
}

/* §6: of two hits at the same t, the primitive written first wins. */
HOT int precedes(const Grid *g, uint32_t a, uint32_t b)
{
    const uint32_t nt = g->ntri;
    if (g->id != NULL) {
        a = g->id[a];
        b = g->id[b];
    }
    if ((a < nt) == (b < nt)) return a < b;
    if (a >= nt) return g->sc->sph_order[a - nt] <= b;   /* sphere a, triangle b */
    return g->sc->sph_order[b - nt] > a;                 /* triangle a, sphere b */
}

/* ------------------------------------------------------------------ */
/* walks                                                               */

/* One query: its range, and for a nearest query the best hit so far. */
#define MAILBOX 16              /* recently tested primitives, per query */

typedef struct Query {
    uint32_t mailbox[MAILBOX];  /* a primitive tested once need not be again */
    double tmin, tmax;
    double tstart;          /* the walks start here if past tmin: nothing lies before */
    double shift;           /* the tests' ray starts this far along the query's */
    double slack;           /* how far float hit distances may be off */
    int    wide;            /* double-precision triangle tests */
    int    found;
    Hit    best;
} Query;

/* T is within query Q's range: (tmin, tmax), or once there is a best hit
 * (tmin, best.t], since a tie at best.t can still win */
HOT int in_query(const Query *q, double t, int any)
{
    if (any) return in_range(t, q->tmin, q->tmax, 0);   /* never found */
    return in_range(t, q->tmin, q->found ? q->best.t : q->tmax, q->found);
}

/* Test primitive P for a hit within query Q's range: 1 and *tout, or 0. */
HOT int test_prim(const Grid *g, const Ray *r, uint32_t p, const Query *q, int any, double *tout)
{
    double t0, t1;
    if (p < g->ntri) {
        const float *v = g->tri_v + 9 * (size_t)p;
        if (q->wide) {
            if (!tri_test_d(r, v, &t0)) return 0;
        } else {
            float t;
            if (!tri_test_f(r, v, &t)) return 0;
            t0 = t;
        }
        t0 += q->shift;
        if (!in_query(q, t0, any)) return 0;
        *tout = t0;
        return 1;
    }
    if (!sph_roots(r, g->sph + 4 * (size_t)(p - g->ntri), &t0, &t1)) return 0;
    t0 += q->shift;
    t1 += q->shift;
    if (in_query(q, t0, any)) *tout = t0;
    else if (in_query(q, t1, any)) *tout = t1;
    else return 0;
    return 1;
}

/* Primitive P is hit at T (within the query's range: in_query): 1 when
 * that answers the query (an any hit); a nearer hit, or one at the same t
 * written earlier, becomes the best. */
HOT int keep(const Grid *g, uint32_t p, double t, Query *q, int any)
{
    if (any) {
        q->best.prim = p;
        return 1;
    }
    if (!q->found || t < q->best.t || precedes(g, p, q->best.prim)) {
        q->best.t = t;
        q->best.prim = p;
        q->found = 1;
    }
    return 0;
}

/* Test primitive P for query Q: 1 when that answers it. */
HOT int take(const Grid *g, const Ray *r, uint32_t p, Query *q, int any)
{
    double t;
    return test_prim(g, r, p, q, any, &t) && keep(g, p, t, q, any);
}

#if GRID_SIMD
/* Four triangles at once, tested as tri_test_f tests each: the same float
 * operations in the same order, lane by lane, so the same distances. A
 * lane with an edge function of exactly zero goes to tri_test_f, which
 * decides it in double. Then each hit is weighed as take weighs it. N:
 * the lanes in use (1 to 4; the rest repeat lane 0, which is harmless:
 * a primitive weighed twice changes nothing). KX, KY, KZ: the ray's axes,
 * constants in each of the six copies take4 picks from (a coordinate the
 * ray's axes select then costs nothing). */
HOT int take4_axes(const Grid *g, const Ray *r, const uint32_t *id, int n, Query *q, int any,
                   const int kx, const int ky, const int kz)
{
    const float *v0 = g->tri_v + 9 * (size_t)id[0];
    const float *v1 = n > 1 ? g->tri_v + 9 * (size_t)id[1] : v0;
    const float *v2 = n > 2 ? g->tri_v + 9 * (size_t)id[2] : v0;
    const float *v3 = n > 3 ? g->tri_v + 9 * (size_t)id[3] : v0;
    /* each triangle's nine floats as two vectors and one float, turned
     * into nine vectors of one coordinate of the four: p[3 j + k] holds
     * coordinate k of vertex j */
    __m128 p[9];
    {
        __m128 r0 = _mm_loadu_ps(v0), r1 = _mm_loadu_ps(v1), r2 = _mm_loadu_ps(v2), r3 = _mm_loadu_ps(v3);
        __m128 s0 = _mm_loadu_ps(v0 + 4), s1 = _mm_loadu_ps(v1 + 4), s2 = _mm_loadu_ps(v2 + 4);
        __m128 s3 = _mm_loadu_ps(v3 + 4);
        const __m128 z01 = _mm_unpacklo_ps(_mm_load_ss(v0 + 8), _mm_load_ss(v1 + 8));
        const __m128 z23 = _mm_unpacklo_ps(_mm_load_ss(v2 + 8), _mm_load_ss(v3 + 8));
        _MM_TRANSPOSE4_PS(r0, r1, r2, r3);
        _MM_TRANSPOSE4_PS(s0, s1, s2, s3);
        p[0] = r0; p[1] = r1; p[2] = r2; p[3] = r3;
        p[4] = s0; p[5] = s1; p[6] = s2; p[7] = s3;
        p[8] = _mm_movelh_ps(z01, z23);
    }
    {
        const __m128 ox = _mm_set1_ps(r->of[kx]), oy = _mm_set1_ps(r->of[ky]), oz = _mm_set1_ps(r->of[kz]);
        const __m128 sx = _mm_set1_ps(r->sx), sy = _mm_set1_ps(r->sy), zero = _mm_setzero_ps();
        const __m128 az = _mm_sub_ps(p[kz], oz), bz = _mm_sub_ps(p[3 + kz], oz);
        const __m128 cz = _mm_sub_ps(p[6 + kz], oz);
        const __m128 ax = _mm_sub_ps(_mm_sub_ps(p[kx], ox), _mm_mul_ps(sx, az));
        const __m128 ay = _mm_sub_ps(_mm_sub_ps(p[ky], oy), _mm_mul_ps(sy, az));
        const __m128 bx = _mm_sub_ps(_mm_sub_ps(p[3 + kx], ox), _mm_mul_ps(sx, bz));
        const __m128 by = _mm_sub_ps(_mm_sub_ps(p[3 + ky], oy), _mm_mul_ps(sy, bz));
        const __m128 cx = _mm_sub_ps(_mm_sub_ps(p[6 + kx], ox), _mm_mul_ps(sx, cz));
        const __m128 cy = _mm_sub_ps(_mm_sub_ps(p[6 + ky], oy), _mm_mul_ps(sy, cz));
        const __m128 u = _mm_sub_ps(_mm_mul_ps(cx, by), _mm_mul_ps(cy, bx));
        const __m128 w = _mm_sub_ps(_mm_mul_ps(bx, ay), _mm_mul_ps(by, ax));
        const __m128 vv = _mm_sub_ps(_mm_mul_ps(ax, cy), _mm_mul_ps(ay, cx));
        const int zmask = _mm_movemask_ps(_mm_or_ps(_mm_or_ps(_mm_cmpeq_ps(u, zero), _mm_cmpeq_ps(vv, zero)),
                                                    _mm_cmpeq_ps(w, zero)));
        /* signs by comparison, as tri_test_f takes them (not the sign bits) */
        const int nu = _mm_movemask_ps(_mm_cmplt_ps(u, zero)), nv = _mm_movemask_ps(_mm_cmplt_ps(vv, zero));
        const int nw = _mm_movemask_ps(_mm_cmplt_ps(w, zero));
        const __m128 det = _mm_add_ps(_mm_add_ps(u, vv), w);
        const int dmask = _mm_movemask_ps(_mm_cmpeq_ps(det, zero));
        /* one sign in all three (no zero), and a determinant */
        int hits = ~((nu ^ nv) | (nu ^ nw) | zmask | dmask) & ((1 << n) - 1), k;
        float t[4];
        if ((hits | (zmask & ((1 << n) - 1))) == 0) return 0;
        _mm_storeu_ps(t, _mm_div_ps(_mm_mul_ps(_mm_set1_ps(r->sz),
                                               _mm_add_ps(_mm_add_ps(_mm_mul_ps(u, az), _mm_mul_ps(vv, bz)),
                                                          _mm_mul_ps(w, cz))),
                                    det));
        for (k = 0; k < n; k++) {
            if (zmask >> k & 1) {
                if (take(g, r, id[k], q, any)) return 1;
            } else if (hits >> k & 1) {
                const double tk = t[k] + q->shift;
                if (in_query(q, tk, any) && keep(g, id[k], tk, q, any)) return 1;
            }
        }
        return 0;
    }
}

/* take4_axes for the ray's axes, told apart by kz and kx (ky is the
 * third) */
HOT int take4(const Grid *g, const Ray *r, const uint32_t *id, int n, Query *q, int any)
{
    switch (3 * r->kz + r->kx) {
    case 1: return take4_axes(g, r, id, n, q, any, 1, 2, 0);
    case 2: return take4_axes(g, r, id, n, q, any, 2, 1, 0);
    case 5: return take4_axes(g, r, id, n, q, any, 2, 0, 1);
    case 3: return take4_axes(g, r, id, n, q, any, 0, 2, 1);
    case 6: return take4_axes(g, r, id, n, q, any, 0, 1, 2);
    default: return take4_axes(g, r, id, n, q, any, 1, 0, 2);     /* 7 */
    }
}

/* take4 made once for each kind of query, each with the kind fixed */
static int take4_nearest(const Grid *g, const Ray *r, const uint32_t *id, int n, Query *q)
{
    return take4(g, r, id, n, q, 0);
}

static int take4_any(const Grid *g, const Ray *r, const uint32_t *id, int n, Query *q)
{
    return take4(g, r, id, n, q, 1);
}
#endif

/* whether ray R over [t0, t1] stays on one side of the sheet of CELL
 * (build_sheets), so that none of its primitives can be hit there; asked
 * of cells of SHEET_MIN primitives or more (of one, the test costs about
 * what the sheet's would) */
#define SHEET_FLOATS 5
#define SHEET_MIN    2
HOT int sheet_misses(const Grid *g, const Ray *r, size_t cell, double t0, double t1)
{
    const float *s;
    double a, b, v0, v1;
    if (g->sheet == NULL) return 0;
    s = g->sheet + SHEET_FLOATS * cell;
    a = s[0] * r->o.x + s[1] * r->o.y + s[2] * r->o.z;
    b = s[0] * r->d.x + s[1] * r->d.y + s[2] * r->d.z;
    v0 = a + b * t0;
    v1 = a + b * t1;
    return (v0 < s[3] && v1 < s[3]) || (v0 > s[4] && v1 > s[4]);
}

/* Test the primitives of CELL, which the ray crosses over [t0, t1]; 1
 * when the query is answered (any) */
HOT int visit(const Grid *g, const Ray *r, size_t cell, Query *q, int any, double t0, double t1)
{
    const uint32_t *p = g->cell_prims + g->cell_start[cell];
    const uint32_t *end = g->cell_prims + g->cell_start[cell + 1];
#if GRID_SIMD
    /* in cells of four primitives or more, triangles four at a time */
    const int batching = !q->wide && end - p >= 4;
    uint32_t batch[4];
    int n = 0;
#endif
    if (end - p >= SHEET_MIN && sheet_misses(g, r, cell, t0, t1)) return 0;
    for (; p < end; p++) {
        /* a primitive tested before has been weighed already */
        if (q->mailbox[*p % MAILBOX] == *p) continue;
        q->mailbox[*p % MAILBOX] = *p;
#if GRID_SIMD
        if (batching && *p < g->ntri) {
            batch[n++] = *p;
            if (n == 4) {
                if ((any ? take4_any : take4_nearest)(g, r, batch, 4, q)) return 1;
                n = 0;
            }
            continue;
        }
#endif
        if (take(g, r, *p, q, any)) return 1;
    }
#if GRID_SIMD
    if (n == 1) return take(g, r, batch[0], q, any);
    if (n > 1) return (any ? take4_any : take4_nearest)(g, r, batch, n, q);
#endif
    return 0;
}

/* whether cell C holds primitives */
HOT int occupied(const Grid *g, size_t c)
{
    return g->occupied[c >> 6] >> (c & 63) & 1;
}

/* cell (x, y, z) of level L */
HOT size_t cell_at(const GridLevel *L, int x, int y, int z)
{
    return L->first + ((size_t)z * (size_t)L->n[1] + (size_t)y) * (size_t)L->n[0] + (size_t)x;
}

/* the DDA's state on one axis */
typedef struct Axis {
    double tnext, tdelta;       /* t of the next wall; t between walls */
    long   stride;              /* cell index change per step */
    int    left;                /* steps until the walk leaves L */
} Axis;

/* the cell of L holding coordinate X on axis K, clamped to L */
HOT int cell_of(const GridLevel *L, int k, double x)
{
    const double c = (x - L->lo[k]) * L->inv_cell[k];
    return c <= 0 ? 0 : c >= L->n[k] ? L->n[k] - 1 : (int)c;
}

/* Axis K of the walk through L from t0 (inside L's box); returns the
 * index of the cell it starts in. */
HOT int axis_start(const GridLevel *L, const Ray *r, int k, double o, double d,
                   double t0, long scale, Axis *a)
{
    const int neg = r->neg[k];
    const int i = cell_of(L, k, o + t0 * d);
    a->left = neg ? i + 1 : L->n[k] - i;
    a->stride = neg ? -scale : scale;
    a->tdelta = L->cell[k] * fabs(r->inv[k]);
    /* d == 0: no wall is ever crossed (0 * inf would be NaN) */
    a->tnext = d == 0 ? INFINITY : (L->lo[k] + (i + !neg) * L->cell[k] - o) * r->inv[k];
    return i;
}

/* [*ta, *tb] clipped to the box [lo, hi]; 0 if nothing is left. On an axis
 * the ray runs parallel to, 0 * inf is NaN and leaves the range as it is. */
HOT int clip(const double lo[3], const double hi[3], const Ray *r, double *ta, double *tb)
{
    const double o[3] = {r->o.x, r->o.y, r->o.z};
    double t0 = *ta, t1 = *tb;
    int k;
    for (k = 0; k < 3; k++) {
        const double n = ((r->neg[k] ? hi : lo)[k] - o[k]) * r->inv[k];
        const double f = ((r->neg[k] ? lo : hi)[k] - o[k]) * r->inv[k];
        if (n > t0) t0 = n;
        if (f < t1) t1 = f;
    }
    *ta = t0;
    *tb = t1;
    return t0 <= t1;                          /* false for NaN too */
}

static int walk_sub_nearest(const Grid *g, const GridLevel *L, const Ray *r, double ta,
                            double tb, Query *q);
static int walk_sub_any(const Grid *g, const GridLevel *L, const Ray *r, double ta, double tb,
                        Query *q);

/* Walk level L with a 3D-DDA over t in [ta, tb], which the caller has
 * clipped to L's box; on the top level (SUBS) a cell with a sub-grid is
 * walked in turn. Returns 1
 * when the query is answered: an any hit, or a nearest hit that precedes
 * the far wall of its cell by the slack, so no later cell can hold a nearer
 * one. A nearest hit further on ends the range there (by the slack), so
 * the empty cells up to it need no test of their own; a walk that ends so
 * returns 0, and its caller weighs the hit at its own cell's wall. */
/* (inlined, with ANY fixed: the top level into each query, a sub-grid's
 * walk into walk_sub_nearest and walk_sub_any; as one call taking both as
 * arguments, shadow-ray-bound scenes ran 5% slower) */
HOT int walk_level(const Grid *g, const GridLevel *L, const Ray *r, double ta, double tb,
                   Query *q, int subs, int any)
{
    double t0 = ta, t1 = tb, tx, ty, tz;
    Axis x, y, z;
    const int ix = axis_start(L, r, 0, r->o.x, r->d.x, t0, 1, &x);
    const int iy = axis_start(L, r, 1, r->o.y, r->d.y, t0, L->n[0], &y);
    const int iz = axis_start(L, r, 2, r->o.z, r->d.z, t0, (long)L->n[0] * L->n[1], &z);
    size_t cell = cell_at(L, ix, iy, iz);
    tx = x.tnext;
    ty = y.tnext;
    tz = z.tnext;
    for (;;) {
        /* the nearest wall; the same choice again below picks the axis */
        const double texit = tx < ty ? (tx < tz ? tx : tz) : (ty < tz ? ty : tz);
        if (occupied(g, cell)) {
            int32_t s;
            if (subs && (s = g->cell_sub[cell]) >= 0) {
                /* t0: where the walk entered this cell. Most rays that
                 * cross such a cell miss its sub-grid's box (shrunk to its
                 * primitives), and the clip tells before a call. */
                const GridLevel *S = &g->sub[s];
                double s0 = t0 - q->slack, s1 = texit + q->slack;
                if (clip(S->lo, S->hi, r, &s0, &s1) && (any ? walk_sub_any : walk_sub_nearest)(g, S, r, s0, s1, q))
                    return 1;
            } else if (visit(g, r, cell, q, any, t0 - q->slack, texit + q->slack)) {
                return 1;
            }
            if (!any && q->found) {
                const double tbest = q->best.t - q->shift;      /* in the walk's terms */
                if (tbest < texit - q->slack) return 1;
                /* the hit lies further on: the walk need not pass it */
                if (tbest + q->slack < t1) t1 = tbest + q->slack;
            }
        }
        if (texit > t1) return 0;
        t0 = texit;
        if (tx < ty && tx < tz) {
            if (--x.left == 0) return 0;
            cell += (size_t)x.stride;
            tx += x.tdelta;
        } else if (!(tx < ty) && ty < tz) {
            if (--y.left == 0) return 0;
            cell += (size_t)y.stride;
            ty += y.tdelta;
        } else {
            if (--z.left == 0) return 0;
            cell += (size_t)z.stride;
            tz += z.tdelta;
        }
    }
}

/* a sub-grid's walk, made once for each kind of query */
static int walk_sub_nearest(const Grid *g, const GridLevel *L, const Ray *r, double ta,
                            double tb, Query *q)
{
    return walk_level(g, L, r, ta, tb, q, 0, 0);
}

static int walk_sub_any(const Grid *g, const GridLevel *L, const Ray *r, double ta, double tb,
                        Query *q)
{
    return walk_level(g, L, r, ta, tb, q, 0, 1);
}

/* Where a walk of ray R over [ta, tb] on the top level (clipped to its
 * box) may end: past the layer along g->layer_axis where it starts, it
 * meets occupied cells only in the box of those of the layers ahead, so
 * it ends where it leaves that box, or misses it, by SLACK (the float
 * tests' hit points lie in the cells of their primitives). */
HOT double layer_cut(const Grid *g, const Ray *r, double ta, double tb, double slack)
{
    const GridLevel *L = &g->top;
    const int a = g->layer_axis, up = !r->neg[a];
    const double o = coord(r->o, a), d = coord(r->d, a);
    const double *box;
    double t0, t1 = tb;
    int i;
    if (d == 0) return tb;
    i = cell_of(L, a, o + ta * d);
    /* from the last layer the walk ends at the box's wall anyway */
    if (up ? i + 1 >= L->n[a] : i == 0) return tb;
    t0 = (L->lo[a] + (i + up) * L->cell[a] - o) * r->inv[a];     /* the layer's far wall */
    box = g->layer_box + 12 * (size_t)(up ? i + 1 : i - 1) + (up ? 0 : 6);
    if (box[0] <= box[3]) {
        double s0 = t0 - slack;
        if (clip(box, box + 3, r, &s0, &t1)) t0 = t1;
    }
    return t0 + slack < tb ? t0 + slack : tb;
}

/* For a walk of query Q (range set, shift SHIFT) from a ray whose
 * origin's largest |coordinate| is M: Q's mailbox (holding HINT, tested
 * already) and slack, and in *TA, *TB the walks' range in the tests'
 * terms, not yet clipped to the grid's box. */
HOT void query_range(const Grid *g, double m, double shift, uint32_t hint, Query *q, double *ta,
                     double *tb)
{
    memset(q->mailbox, 0xff, sizeof q->mailbox);
    if (hint < g->nprim) q->mailbox[hint % MAILBOX] = hint;
    /* Float hit distances are off by a few ulps of the coordinates
     * involved, and a moved origin's by a few of the shift: walks reach
     * this far beyond their range. */
    q->slack = (m + g->maxabs) * GRID_ULPS + fabs(shift) * GRID_SHIFT_ULPS;
    *ta = (q->tstart > q->tmin ? q->tstart : q->tmin) - shift - q->slack;
    *tb = q->tmax - shift + q->slack;
}

/* Answer query Q from ray R, whose origin's largest |coordinate| is M,
 * with the tests' distances Q's shift short of the query's. */
HOT int query_from(const Grid *g, const Ray *r, double m, uint32_t hint, Query *q, int any)
{
    uint32_t p;
    double ta, tb;
    q->wide = g->float_unsafe || m > GRID_FLOAT_MAX;
    q->found = 0;
    if (hint < g->nprim && take(g, r, hint, q, any)) return 1;
    if (g->brute) {
        for (p = 0; p < g->nprim; p++)
            if (take(g, r, p, q, any)) return 1;
        return q->found;
    }
    if (g->ncells == 0) return 0;
    query_range(g, m, q->shift, hint, q, &ta, &tb);
    if (!clip(g->top.lo, g->top.hi, r, &ta, &tb)) return q->found;
    if (g->layer_box != NULL) tb = layer_cut(g, r, ta, tb, q->slack);
    return walk_level(g, &g->top, r, ta, tb, q, 1, any) || q->found;
}

/* A far origin (GRID_FAR): the tests and the walk start where the line of
 * ray R enters the grid's box, which holds every primitive: *MOVED from
 * there, and Q's shift the distance to it (whatever the query's range, so
 * that a re-cast from a hit meets the same distances). 0 when R's line
 * misses the box. */
COLD int move_origin(const Grid *g, const Ray *r, Ray *moved, Query *q)
{
    double s = -INFINITY, e = INFINITY;
    if (!clip(g->top.lo, g->top.hi, r, &s, &e)) return 0;
    ray_init(moved, v3_madd(r->o, r->d, s), r->d);
    q->shift = s;
    return 1;
}

/* Answer query Q (range set; ANY: an any-hit query), trying primitive
 * HINT first (any value; one that is not a primitive is skipped). */
HOT int query(const Grid *g, const Ray *r, uint32_t hint, Query *q, int any)
{
    Ray moved;
    double m = v3_maxabs(r->o);
    q->shift = 0;
    if (m > GRID_FAR * g->maxabs) {
        if (!move_origin(g, r, &moved, q)) return 0;
        r = &moved;
        m = v3_maxabs(r->o);
    }
    return query_from(g, r, m, hint, q, any);
}

int grid_nearest(const Grid *g, const Ray *r, double tmin, double tmax, Hit *h)
{
    return grid_nearest_from(g, r, tmin, tmax, tmin, h);
}

int grid_nearest_from(const Grid *g, const Ray *r, double tmin, double tmax, double tstart, Hit *h)
{
    Query q;
    q.tmin = tmin;
    q.tmax = tmax;
    q.tstart = tstart;
    if (!query(g, r, UINT32_MAX, &q, 0)) return 0;
    *h = q.best;
    if (g->id != NULL) h->prim = g->id[h->prim];
    return 1;
}

int grid_any(const Grid *g, const Ray *r, double tmin, double tmax)
{
    uint32_t none = UINT32_MAX;
    return grid_any_hint(g, r, tmin, tmax, &none);
}

int grid_any_hint(const Grid *g, const Ray *r, double tmin, double tmax, uint32_t *hint)
{
    Query q;
    q.tmin = tmin;
    q.tmax = tmax;
    q.tstart = tmin;
    if (!query(g, r, *hint, &q, 1)) {
        *hint = UINT32_MAX;
        return 0;
    }
    *hint = q.best.prim;
    return 1;
}

/* ------------------------------------------------------------------ */
/* shadow rays in bundles                                              */

/* Rays from nearby points to one light cross the same top cells, so a
 * bundle of them crosses the top level once: slab by slab along the axis
 * they all move along, through the cells that the bounds of their lines
 * cover there. Each ray is still tested on its own, against every
 * primitive of those cells, and by its own walk in each sub-grid it
 * meets (or, in one the bundle is narrow in, by the same slabs there):
 * more than its own walk would test, never less, so its answer is
 * grid_any's: any hit in its range is one. */
#define GRID_BUNDLE_CELLS 2.0       /* widest bundle across the top level, in its cells */
#define BUNDLE_MAILBOX    64

typedef struct Bundle {
    const Ray *r;
    Query     *q;
    double     ta[GRID_BUNDLE_MAX], tb[GRID_BUNDLE_MAX];    /* ranges, in the grid's box */
    double     alo[GRID_BUNDLE_MAX], ahi[GRID_BUNDLE_MAX];  /* what they span along axis a */
    int        live[GRID_BUNDLE_MAX], nlive;                /* rays not yet blocked */
    unsigned char *blocked;
    uint32_t  *hint;
    int        a, u, v, up;         /* the slabs' axis, the other two, and the way along a */
    double     x[3];                /* the apex the lines are measured from */
    double     klo[3], khi[3];      /* bounds of d[k] / d[a] (k = u, v) */
    double     clo[3], chi[3];      /* bounds of where the lines cross a = x[a] */
    double     e;                   /* rounding allowance, in length */
    double     m[GRID_BUNDLE_MAX];  /* each ray's origin's largest |coordinate| */
    uint32_t   mailbox[BUNDLE_MAILBOX];
} Bundle;

/* ray B->live[j] is blocked by its query's primitive */
HOT void bundle_block(Bundle *b, int j)
{
    const int i = b->live[j];
    b->blocked[i] = 1;
    *b->hint = b->q[i].best.prim;
    b->live[j] = b->live[--b->nlive];
}

/* Primitives P[0 .. n-1] for the any query Q of ray R, triangles four at
 * a time as visit takes them; 1 when one blocks it. */
HOT int list_any(const Grid *g, const Ray *r, const uint32_t *p, int n, Query *q)
{
    int k = 0;
#if GRID_SIMD
    uint32_t batch[4];
    int nb = 0;
    for (; k < n; k++) {
        if (p[k] < g->ntri) {
            batch[nb++] = p[k];
            if (nb == 4) {
                if (take4_any(g, r, batch, 4, q)) return 1;
                nb = 0;
            }
        } else if (take(g, r, p[k], q, 1)) {
            return 1;
        }
    }
    if (nb == 1) return take(g, r, batch[0], q, 1);
    if (nb > 1) return take4_any(g, r, batch, nb, q);
#else
    for (; k < n; k++)
        if (take(g, r, p[k], q, 1)) return 1;
#endif
    return 0;
}

/* [lo, hi]: the bounds of the bundle's lines on axis K (u or v) where
 * a is in [s0, s1] */
HOT void bundle_span(const Bundle *b, int k, double s0, double s1, double *lo, double *hi)
{
    const double a0 = s0 - b->x[b->a], a1 = s1 - b->x[b->a];
    const double p0 = a0 * b->klo[k], p1 = a0 * b->khi[k], p2 = a1 * b->klo[k], p3 = a1 * b->khi[k];
    const double m01 = p0 < p1 ? p0 : p1, m23 = p2 < p3 ? p2 : p3;
    const double x01 = p0 < p1 ? p1 : p0, x23 = p2 < p3 ? p3 : p2;
    const double mn = m01 < m23 ? m01 : m23, mx = x01 < x23 ? x23 : x01;
    *lo = b->x[k] + b->clo[k] + mn - b->e;
    *hi = b->x[k] + b->chi[k] + mx + b->e;
}

/* whether a ray of the bundle, where a is in [s0, s1], meets few enough
 * cells of L in each slab for the bundle to cross L as one: the cells the
 * lines cover across u and across v (at most L's count on each, one for a
 * level one cell thick there, as over a floor), multiplied, at most
 * GRID_BUNDLE_SLAB. Such a ray tests the primitives of a few more cells
 * than its own walk would, and saves setting the walk up. The budget
 * takes 4 x 4 cells, or 16 across a flat sub-grid, 8 across one 2 cells
 * thick. (Render time at one thread, against a bound of 2 cells on each
 * axis and 8 across a sub-grid of one cell thinner than an eighth of its
 * cells, fastest of 3 to 5 alternating runs: lights64 -7.5 to -11.6 %,
 * terrain -4 to -7 %, the rest within 1 %; a budget of 25 or more:
 * lights64 -8 to -12 %, but icosphere +6 to +9 %.) */
#define GRID_BUNDLE_SLAB 16.0
HOT int bundle_narrow(const Bundle *b, const GridLevel *L, double s0, double s1)
{
    double lo, hi, cu, cv;
    bundle_span(b, b->u, s0, s1, &lo, &hi);
    cu = (hi - lo) * L->inv_cell[b->u] + 1;
    if (cu > L->n[b->u]) cu = L->n[b->u];
    bundle_span(b, b->v, s0, s1, &lo, &hi);
    cv = (hi - lo) * L->inv_cell[b->v] + 1;
    if (cv > L->n[b->v]) cv = L->n[b->v];
    return cu * cv <= GRID_BUNDLE_SLAB;
}

/* whether the bundle's lines where a is in [s0, s1] miss the box of L,
 * which its primitives shrink within its cell */
HOT int bundle_misses(const Bundle *b, const GridLevel *L, double s0, double s1)
{
    const double n0 = (s0 > L->lo[b->a] ? s0 : L->lo[b->a]) - b->e;
    const double n1 = (s1 < L->hi[b->a] ? s1 : L->hi[b->a]) + b->e;
    double lo, hi;
    if (n0 > n1) return 1;
    bundle_span(b, b->u, n0, n1, &lo, &hi);
    if (hi < L->lo[b->u] || lo > L->hi[b->u]) return 1;
    bundle_span(b, b->v, n0, n1, &lo, &hi);
    return hi < L->lo[b->v] || lo > L->hi[b->v];
}

/* The primitives of cell C, for every live ray. */
HOT void bundle_list(const Grid *g, Bundle *b, size_t c)
{
    const uint32_t *p = g->cell_prims + g->cell_start[c];
    const uint32_t *end = g->cell_prims + g->cell_start[c + 1];
    uint32_t list[BUNDLE_MAILBOX];
    int j;
    while (p < end && b->nlive > 0) {
        int n = 0;
        /* a primitive tested for the whole bundle need not be again */
        for (; p < end && n < BUNDLE_MAILBOX; p++) {
            if (b->mailbox[*p % BUNDLE_MAILBOX] == *p) continue;
            b->mailbox[*p % BUNDLE_MAILBOX] = *p;
            list[n++] = *p;
        }
        if (n == 0) break;
        /* every live ray, whatever its span: the primitive may reach
         * cells where a ray skipped here would meet it */
        for (j = b->nlive - 1; j >= 0; j--)
            if (list_any(g, &b->r[b->live[j]], list, n, &b->q[b->live[j]])) bundle_block(b, j);
    }
}

/* Sub-grid S, of a top cell spanning [s0, s1] on axis a, for every live
 * ray there, each on its own. S's box lies in its cell: clipped to it, a
 * ray's range is what its own walk would give S. */
static void bundle_sub_rays(const Grid *g, Bundle *b, const GridLevel *S, double s0, double s1)
{
    int j;
    for (j = b->nlive - 1; j >= 0; j--) {
        const int i = b->live[j];
        const Ray *r = &b->r[i];
        double t0 = b->ta[i] - b->q[i].slack, t1 = b->tb[i] + b->q[i].slack;
        if (b->ahi[i] < s0 || b->alo[i] > s1 || !clip(S->lo, S->hi, r, &t0, &t1)) continue;
        if (walk_level(g, S, r, t0, t1, &b->q[i], 0, 1)) bundle_block(b, j);
    }
}

/* The slabs [*i0, *i1] of L across the bundle's axis a that [*alo, *ahi]
 * meets, the range clamped to L's box; 0 when it misses the box. */
HOT int slab_range(const Bundle *b, const GridLevel *L, double *alo, double *ahi, int *i0, int *i1)
{
    const int a = b->a;
    if (*alo < L->lo[a]) *alo = L->lo[a];
    if (*ahi > L->hi[a]) *ahi = L->hi[a];
    if (!(*alo <= *ahi)) return 0;
    *i0 = cell_of(L, a, *alo);
    *i1 = cell_of(L, a, *ahi);
    return 1;
}

/* Slab IA of L within [alo, ahi]: its stretch [*s0, *s1] of a, and the
 * cells C[0] .. C[1] on axis u and C[2] .. C[3] on axis v that the
 * bundle's lines cover there; 0 when the lines pass outside L's box
 * there, and meet none of its cells. */
HOT int slab_cells(const Bundle *b, const GridLevel *L, int ia, double alo, double ahi, double *s0,
                   double *s1, int c[4])
{
    const int a = b->a, u = b->u, v = b->v;
    double ulo, uhi, vlo, vhi;
    *s0 = L->lo[a] + ia * L->cell[a];
    *s1 = *s0 + L->cell[a];
    if (*s0 < alo) *s0 = alo;
    if (*s1 > ahi) *s1 = ahi;
    bundle_span(b, u, *s0, *s1, &ulo, &uhi);
    bundle_span(b, v, *s0, *s1, &vlo, &vhi);
    if (uhi < L->lo[u] || ulo > L->hi[u] || vhi < L->lo[v] || vlo > L->hi[v]) return 0;
    c[0] = cell_of(L, u, ulo);
    c[1] = cell_of(L, u, uhi);
    c[2] = cell_of(L, v, vlo);
    c[3] = cell_of(L, v, vhi);
    return 1;
}

/* the cell of L at IA on the bundle's axis a, IU on u and IV on v */
HOT size_t slab_cell(const Bundle *b, const GridLevel *L, int ia, int iu, int iv)
{
    int idx[3];
    idx[b->a] = ia;
    idx[b->u] = iu;
    idx[b->v] = iv;
    return cell_at(L, idx[0], idx[1], idx[2]);
}

/* Level L where a is in [alo, ahi], slab by slab from the rays' origins
 * towards the apex; on the top level (SUBS) a sub-grid the bundle is
 * narrow in is walked the same way, and one it is wide in ray by ray. */
static void bundle_level(const Grid *g, Bundle *b, const GridLevel *L, double alo, double ahi,
                         int subs)
{
    const int up = b->up;
    int i0, i1, ia;
    if (!slab_range(b, L, &alo, &ahi, &i0, &i1)) return;
    for (ia = up ? i0 : i1; up ? ia <= i1 : ia >= i0; ia += up ? 1 : -1) {
        double s0, s1;
        int iu, iv, cs[4];
        if (!slab_cells(b, L, ia, alo, ahi, &s0, &s1, cs)) continue;
        for (iv = cs[2]; iv <= cs[3]; iv++) {
            for (iu = cs[0]; iu <= cs[1]; iu++) {
                const size_t c = slab_cell(b, L, ia, iu, iv);
                int32_t sub;
                if (!occupied(g, c)) continue;
                if (subs && (sub = g->cell_sub[c]) >= 0) {
                    const GridLevel *S = &g->sub[sub];
                    if (bundle_misses(b, S, s0, s1)) continue;
                    if (bundle_narrow(b, S, s0, s1)) bundle_level(g, b, S, s0 - b->e, s1 + b->e, 0);
                    else bundle_sub_rays(g, b, S, s0 - b->e, s1 + b->e);
                } else {
                    bundle_list(g, b, c);
                }
                if (b->nlive == 0) return;
            }
        }
    }
}

/* The bounds of the lines of rays R[0 .. n-1] about APEX, in *B (its axis,
 * slopes, offsets and rounding allowance): 0 when the rays do not make a
 * bundle (too many, all not moving the same way along one axis, a far
 * origin, or a grid the bundles do not serve). */
static int bundle_lines(const Grid *g, Bundle *b, const Ray *r, int n, Vec3 apex)
{
    double sum[3] = {0, 0, 0}, mmax = 0, kabs, xabs;
    int i, a, up;
    /* in a grid over a cloud, whose top cells are small, a bundle would
     * make each ray test the primitives of many cells it does not cross */
    if (n < 1 || n > GRID_BUNDLE_MAX || !g->surfaces || g->float_unsafe || g->ncells == 0) return 0;
    for (i = 0; i < n; i++) {
        const double m = b->m[i] = v3_maxabs(r[i].o);
        if (m > GRID_FAR * g->maxabs || m > GRID_FLOAT_MAX) return 0;
        if (m > mmax) mmax = m;
        sum[0] += r[i].d.x;
        sum[1] += r[i].d.y;
        sum[2] += r[i].d.z;
    }
    /* the slabs cross the axis the rays move along most */
    a = fabs(sum[1]) > fabs(sum[0]) ? 1 : 0;
    if (fabs(sum[2]) > fabs(sum[a])) a = 2;
    up = sum[a] > 0;
    b->up = up;
    b->a = a;
    b->u = a == 0 ? 1 : 0;
    b->v = a == 2 ? 1 : 2;
    b->x[0] = apex.x;
    b->x[1] = apex.y;
    b->x[2] = apex.z;
    xabs = v3_maxabs(apex);
    {
        /* the slopes by the rays' own 1 / d[a]: as near as d[k] / d[a],
         * and no division (the allowance below covers either rounding) */
        const int u = b->u, v = b->v;
        double kulo = INFINITY, kuhi = -INFINITY, kvlo = INFINITY, kvhi = -INFINITY;
        double culo = INFINITY, cuhi = -INFINITY, cvlo = INFINITY, cvhi = -INFINITY;
        for (i = 0; i < n; i++) {
            const double o[3] = {r[i].o.x, r[i].o.y, r[i].o.z}, d[3] = {r[i].d.x, r[i].d.y, r[i].d.z};
            const double oa = o[a] - b->x[a];
            double ku, kv, cu, cv;
            /* every ray moves the same way along a, and not too slowly */
            if (!(up ? d[a] > 0.25 : d[a] < -0.25)) return 0;
            ku = d[u] * r[i].inv[a];
            kv = d[v] * r[i].inv[a];
            cu = o[u] - b->x[u] - oa * ku;     /* off the apex's line */
            cv = o[v] - b->x[v] - oa * kv;
            kulo = ku < kulo ? ku : kulo;
            kuhi = ku > kuhi ? ku : kuhi;
            kvlo = kv < kvlo ? kv : kvlo;
            kvhi = kv > kvhi ? kv : kvhi;
            culo = cu < culo ? cu : culo;
            cuhi = cu > cuhi ? cu : cuhi;
            cvlo = cv < cvlo ? cv : cvlo;
            cvhi = cv > cvhi ? cv : cvhi;
        }
        b->klo[u] = kulo; b->khi[u] = kuhi; b->clo[u] = culo; b->chi[u] = cuhi;
        b->klo[v] = kvlo; b->khi[v] = kvhi; b->clo[v] = cvlo; b->chi[v] = cvhi;
        kabs = fabs(kulo) > fabs(kuhi) ? fabs(kulo) : fabs(kuhi);
        if (fabs(kvlo) > kabs) kabs = fabs(kvlo);
        if (fabs(kvhi) > kabs) kabs = fabs(kvhi);
    }
    /* the lines' rounding, and the walks' reach beyond each range */
    b->e = ((mmax + g->maxabs) * GRID_ULPS + (mmax + g->maxabs + xabs) * 1e-12) * (2 + kabs);
    return 1;
}

int grid_any_bundle(const Grid *g, const Ray *r, const double *tmax, int n, Vec3 apex,
                    uint32_t *hint, unsigned char *blocked)
{
    Bundle b;
    Query q[GRID_BUNDLE_MAX];
    double alo = INFINITY, ahi = -INFINITY, far;
    int i, k, a, nblocked;
    if (n < 2 || !bundle_lines(g, &b, r, n, apex)) goto single;
    a = b.a;
    b.r = r;
    b.q = q;
    b.blocked = blocked;
    b.hint = hint;
    b.nlive = 0;
    for (i = 0; i < n; i++) {
        Query *qi = &q[i];
        double ta, tb, e0, e1;
        /* grid_any's query, as query_from starts it: the bundles take no
         * far origin (no shift) and no wide tests */
        qi->tmin = 0;
        qi->tmax = tmax[i];
        qi->tstart = 0;
        qi->shift = 0;
        qi->wide = 0;
        qi->found = 0;
        blocked[i] = *hint < g->nprim && take(g, &r[i], *hint, qi, 1);
        if (blocked[i]) continue;
        query_range(g, b.m[i], 0, *hint, qi, &ta, &tb);
        if (!clip(g->top.lo, g->top.hi, &r[i], &ta, &tb)) continue;
        b.ta[i] = ta;
        b.tb[i] = tb;
        e0 = coord(r[i].o, a) + ta * coord(r[i].d, a);
        e1 = coord(r[i].o, a) + tb * coord(r[i].d, a);
        b.alo[i] = (e0 < e1 ? e0 : e1) - b.e;
        b.ahi[i] = (e0 < e1 ? e1 : e0) + b.e;
        if (b.alo[i] < alo) alo = b.alo[i];
        if (b.ahi[i] > ahi) ahi = b.ahi[i];
        b.live[b.nlive++] = i;
    }
    if (b.nlive == 0) goto done;
    /* a bundle wider than a few cells would make each ray test too much */
    far = fabs(alo - b.x[a]) > fabs(ahi - b.x[a]) ? fabs(alo - b.x[a]) : fabs(ahi - b.x[a]);
    for (k = 0; k < 3; k++) {
        if (k == a) continue;
        if (b.chi[k] - b.clo[k] + far * (b.khi[k] - b.klo[k]) > GRID_BUNDLE_CELLS * g->top.cell[k])
            goto single;
    }
    memset(b.mailbox, 0xff, sizeof b.mailbox);
    if (*hint < g->nprim) b.mailbox[*hint % BUNDLE_MAILBOX] = *hint;
    bundle_level(g, &b, &g->top, alo, ahi, 1);
done:
    for (i = 0; i < n && !blocked[i]; i++) {}
    if (i == n) *hint = UINT32_MAX;
    return 1;
single:
    /* each ray tries the last blocker found, or the hint given */
    for (i = 0, nblocked = 0; i < n; i++) {
        uint32_t h = *hint;
        blocked[i] = (unsigned char)grid_any_hint(g, &r[i], 0, tmax[i], &h);
        if (blocked[i]) {
            *hint = h;
            nblocked++;
        }
    }
    if (nblocked == 0) *hint = UINT32_MAX;
    return 0;
}

/* The rays from one point cross the same empty cells before they reach
 * an occupied one: the bundle of their lines goes slab by slab from the
 * point, as the shadow bundles do, until a slab where the cells its lines
 * cover hold something, or are more than GRID_START_CELLS across; a top
 * cell with a sub-grid holds something from the first such slab of the
 * sub-grid, walked the same way (never, where its box is missed). Before
 * that slab every ray meets only cells that no primitive's cells (widened
 * by its margin) reach: its walk may start there. */
#define GRID_START_CELLS 4

/* Where along a the first slab of L within [alo, ahi] begins (on the
 * way the bundle goes) whose cells under its lines hold something they
 * can meet, or are too many; +-INFINITY (past ahi, alo) when none does.
 * On the top level (SUBS) a cell with a sub-grid counts from its own
 * first such slab there. */
static double first_slab(const Grid *g, const Bundle *b, const GridLevel *L, double alo,
                         double ahi, int subs)
{
    const int up = b->up;
    const double none = up ? INFINITY : -INFINITY;
    int ia, i0, i1;
    if (!slab_range(b, L, &alo, &ahi, &i0, &i1)) return none;
    for (ia = up ? i0 : i1; up ? ia <= i1 : ia >= i0; ia += up ? 1 : -1) {
        double s0, s1, best = none;
        int iu, iv, cs[4];
        /* lines outside the box there meet nothing */
        if (!slab_cells(b, L, ia, alo, ahi, &s0, &s1, cs)) continue;
        if (cs[1] - cs[0] >= GRID_START_CELLS || cs[3] - cs[2] >= GRID_START_CELLS) return up ? s0 : s1;
        for (iv = cs[2]; iv <= cs[3]; iv++) {
            for (iu = cs[0]; iu <= cs[1]; iu++) {
                const size_t c = slab_cell(b, L, ia, iu, iv);
                int32_t sub;
                double f;
                if (!occupied(g, c)) continue;
                if (!subs || (sub = g->cell_sub[c]) < 0) return up ? s0 : s1;
                /* a sub-grid's box the lines miss there: as if empty */
                if (bundle_misses(b, &g->sub[sub], s0, s1)) continue;
                f = first_slab(g, b, &g->sub[sub], s0 - b->e, s1 + b->e, 0);
                if (up ? f < best : f > best) best = f;
            }
        }
        if (best != none) return best;
    }
    return none;
}

void grid_empty_start(const Grid *g, const Ray *r, int n, double *tstart)
{
    const GridLevel *L = &g->top;
    Bundle b;
    double alo, ahi, stop, oa;
    int i, a;
    for (i = 0; i < n; i++) tstart[i] = 0;
    for (i = 1; i < n; i++)
        if (r[i].o.x != r[0].o.x || r[i].o.y != r[0].o.y || r[i].o.z != r[0].o.z) return;
    if (!bundle_lines(g, &b, r, n, r[0].o)) return;
    a = b.a;
    oa = coord(r[0].o, a);
    alo = b.up ? (oa > L->lo[a] ? oa : L->lo[a]) : L->lo[a];
    ahi = b.up ? L->hi[a] : (oa < L->hi[a] ? oa : L->hi[a]);
    if (!(alo < ahi)) return;
    stop = first_slab(g, &b, L, alo, ahi, 1);
    /* past the box, if no slab holds anything */
    if (stop == INFINITY) stop = ahi;
    if (stop == -INFINITY) stop = alo;
    /* short of the slab by the lines' rounding allowance */
    stop += b.up ? -b.e : b.e;
    for (i = 0; i < n; i++) {
        const double t = (stop - oa) / coord(r[i].d, a);
        tstart[i] = t > 0 ? t : 0;
    }
}

/* ------------------------------------------------------------------ */
/* build                                                               */

static void prim_bounds(const Grid *g, uint32_t p, double lo[3], double hi[3])
{
    int k;
    if (p < g->ntri) {
        /* compared in float: the same answers, widened exactly */
        const float *v = g->tri_v + 9 * (size_t)p;
        for (k = 0; k < 3; k++) {
            const float a = v[k], b = v[3 + k], c = v[6 + k];
            lo[k] = a < b ? (a < c ? a : c) : (b < c ? b : c);
            hi[k] = a > b ? (a > c ? a : c) : (b > c ? b : c);
        }
    } else {
        const double *s = g->sph + 4 * (size_t)(p - g->ntri);
        double r = sqrt(s[3]);
        for (k = 0; k < 3; k++) {
            lo[k] = s[k] - r;
            hi[k] = s[k] + r;
        }
    }
}

/* the margin that keeps a primitive in every cell its float hit points can
 * fall in: hit points are off by ulps of the coordinates */
static double margin_of(const Grid *g)
{
    return g->maxabs * GRID_ULPS;
}

/* the cells [c0, c1] of level L that the box [lo, hi], widened by the
 * margin, overlaps; 0 if it misses the level's box */
static int box_cells(const GridLevel *L, const double lo[3], const double hi[3], double margin,
                     int c0[3], int c1[3])
{
    int k;
    for (k = 0; k < 3; k++) {
        double a, b;
        if (lo[k] - margin > L->hi[k] || hi[k] + margin < L->lo[k]) return 0;
        a = (lo[k] - margin - L->lo[k]) * L->inv_cell[k];
        b = (hi[k] + margin - L->lo[k]) * L->inv_cell[k];
        c0[k] = a <= 0 ? 0 : a >= L->n[k] ? L->n[k] - 1 : (int)a;
        c1[k] = b <= 0 ? 0 : b >= L->n[k] ? L->n[k] - 1 : (int)b;
    }
    return 1;
}

/* axis A of L cut into its n[a] cells */
static void set_cells(GridLevel *L, int a)
{
    L->cell[a] = (L->hi[a] - L->lo[a]) / L->n[a];
    L->inv_cell[a] = L->cell[a] > 0 ? 1.0 / L->cell[a] : 0;
}

/* Cells per axis for about TARGET cells in all, as cubic as the box allows,
 * at most MAXAXIS per axis; an axis too thin for a cell gets one and the
 * others share its part. */
static void choose_resolution(GridLevel *L, double target, int maxaxis)
{
    double ext[3], vol, k;
    int fixed[3] = {0, 0, 0}, nfree, a, round;
    for (a = 0; a < 3; a++) {
        ext[a] = L->hi[a] - L->lo[a];
        L->n[a] = 1;
    }
    for (round = 0; round < 3; round++) {
        double rest = target;
        vol = 1;
        nfree = 0;
        for (a = 0; a < 3; a++) {
            if (fixed[a]) rest /= L->n[a];
            else {
                vol *= ext[a];
                nfree++;
            }
        }
        if (nfree == 0) break;
        k = pow(rest / vol, 1.0 / nfree);
        for (a = 0; a < 3; a++) {
            double n;
            if (fixed[a]) continue;
            n = ext[a] * k;
            if (!(n >= 1)) {             /* also NaN from a zero extent */
                L->n[a] = 1;
                fixed[a] = 1;
            } else {
                L->n[a] = n > maxaxis ? maxaxis : (int)(n + 0.5);
            }
        }
    }
    for (a = 0; a < 3; a++) {
        if (L->n[a] < 1) L->n[a] = 1;
        set_cells(L, a);
    }
}

/* every how many primitives one is sampled, for about GRID_SAMPLE */
static uint32_t sample_stride(const Grid *g)
{
    return g->nprim > GRID_SAMPLE ? g->nprim / GRID_SAMPLE : 1;
}

/* A surface grid's top level in a flat box - a floor or a terrain under
 * the scene, a stadium lower than it is wide - gets GRID_THIN_FACTOR times
 * the layers of the cubic choice on each axis with at most 1/GRID_THIN_FACTOR
 * of the widest's cells: a floor's triangles fill every cell of the bottom
 * layer, and a ray that comes down to it or leaves it for a light pays in
 * each of that layer's cells it crosses, fewer in a thinner layer. But a
 * primitive meets about 1 + e layers where e is its depth in layers, and
 * where the primitives are deep (a city's walls) the thinner layers only
 * put them in more cells: an axis is kept where the mean of 1 + e over a
 * sample would grow by more than GRID_THIN_GROWTH. So is an axis whose
 * cells are already less than half as deep as the widest (too thin for a
 * cubic cell). Measured on the bench scenes (render instructions at
 * 480x270, one thread), three times the vertical layers: teapot_stadium
 * -14.7 %, lights64 -11.5 %, icosphere -8.7 %, terrain -0.8 %, multicam
 * +3.3 % (its render time +2 to +9 % in three bench runs; its 1 + e grows
 * by 44 %, lights64's by 24 %, the others' by 2 to 12 %); twice: -8.7,
 * -8.8, -9.6, -1.3 and +0.8 %. The rooms of glass_room and mirrors, 2.5 and
 * 3 times wider than high, keep their cubic cells: with the vertical's 9
 * and 8 layers tripled (to their widest's 23), their renders took 2 % more
 * and 2.5 % less time. */
#define GRID_THIN_FACTOR 3
#define GRID_THIN_GROWTH 1.3

/* (n[a] never exceeds the widest's count, which choose_resolution keeps
 * within its bound, so tripling stays within it too) */
static void thin_axes(const Grid *g, GridLevel *L)
{
    const uint32_t stride = sample_stride(g);
    double widest = 0, depth[3] = {0, 0, 0};
    uint32_t p, m = 0;
    int nmax = 0, a;
    for (a = 0; a < 3; a++) {
        if (L->n[a] > nmax) nmax = L->n[a];
        if (L->cell[a] > widest) widest = L->cell[a];
    }
    for (p = 0; p < g->nprim; p += stride) {
        double lo[3], hi[3];
        prim_bounds(g, p, lo, hi);
        for (a = 0; a < 3; a++) depth[a] += (hi[a] - lo[a]) * L->inv_cell[a];
        m++;
    }
    for (a = 0; a < 3; a++) {
        const double e = depth[a] / m;
        if (GRID_THIN_FACTOR * L->n[a] > nmax || !(2 * L->cell[a] >= widest) ||
            !(1 + GRID_THIN_FACTOR * e <= GRID_THIN_GROWTH * (1 + e)))
            continue;
        L->n[a] *= GRID_THIN_FACTOR;
        set_cells(L, a);
    }
}

static size_t level_cells(const GridLevel *L)
{
    return (size_t)L->n[0] * (size_t)L->n[1] * (size_t)L->n[2];
}

/* Which cells of its bounds a triangle meets: the axes that can part a
 * triangle from a box (Akenine-Moeller, "Fast 3D triangle-box overlap
 * testing", 2001), less the box's own three, which the bounds have tried.
 * The triangle's normal is tried for every triangle whose bounds span more
 * than one cell; the nine edge axes (an edge crossed with a box axis) only
 * for those that span GRID_SEP_CELLS cells or more, where they part most
 * (smaller ones gain less from them than they cost the build). Each axis
 * keeps the triangle's projection [lo, hi] and a cell's half extent rad
 * along it; a cell whose centre's projection is more than rad outside
 * [lo, hi] is parted from the triangle. The cells are taken twice the
 * margin larger, and rad grows by 2^-30 of what the projections are made
 * of, far more than their rounding, so no cell a triangle meets, nor one
 * its float hit points can fall in, is taken for one it misses. */
#define GRID_SEP_CELLS 8

typedef struct Sep {
    int    naxes;               /* 1: the normal; 10: and the edge axes */
    double a[10][3], lo[10], hi[10], rad[10];
} Sep;

/* axis A, along which the vertices project to P0, P1, P2 */
static void sep_axis(Sep *s, const double a[3], double p0, double p1, double p2,
                     const double h[3], double tol)
{
    const int x = s->naxes++;
    const double fa0 = fabs(a[0]), fa1 = fabs(a[1]), fa2 = fabs(a[2]);
    double lo = p0 < p1 ? p0 : p1, hi = p0 < p1 ? p1 : p0;
    if (p2 < lo) lo = p2;
    if (p2 > hi) hi = p2;
    s->a[x][0] = a[0];
    s->a[x][1] = a[1];
    s->a[x][2] = a[2];
    s->lo[x] = lo;
    s->hi[x] = hi;
    s->rad[x] = fa0 * h[0] + fa1 * h[1] + fa2 * h[2] + (fa0 + fa1 + fa2) * tol;
}

/* V: the triangle; H: the cells' half sizes; MAXABS bounds every
 * coordinate of the triangle and of the cells' centres */
static void sep_init(Sep *s, const float *v, const double h[3], double maxabs, int edges)
{
    const double tol = 4 * maxabs * (1.0 / 1073741824.0);
    double w[3][3], e[3][3], a[3], p[3];
    int j, k;
    for (j = 0; j < 3; j++)
        for (k = 0; k < 3; k++) w[j][k] = v[3 * j + k];
    for (j = 0; j < 3; j++)              /* edge j: from vertex j to the next */
        for (k = 0; k < 3; k++) e[j][k] = w[j == 2 ? 0 : j + 1][k] - w[j][k];
    s->naxes = 0;
    a[0] = e[0][1] * e[1][2] - e[0][2] * e[1][1];
    a[1] = e[0][2] * e[1][0] - e[0][0] * e[1][2];
    a[2] = e[0][0] * e[1][1] - e[0][1] * e[1][0];
    /* Rounded, the normal need not be square to the edges: where an edge
     * spans binades (a sliver), the vertices project apart by far more
     * than the tolerance. So each of the three is projected. */
    for (j = 0; j < 3; j++) p[j] = a[0] * w[j][0] + a[1] * w[j][1] + a[2] * w[j][2];
    sep_axis(s, a, p[0], p[1], p[2], h, tol);
    if (!edges) return;
    for (j = 0; j < 3; j++) {
        /* vertices j and j + 1 project to the same point; the third apart */
        const double *u = w[j], *o = w[j == 0 ? 2 : j - 1];
        for (k = 0; k < 3; k++) {        /* box axis k crossed with edge j */
            const int k1 = k == 2 ? 0 : k + 1, k2 = k1 == 2 ? 0 : k1 + 1;
            double pu;
            a[k] = 0;
            a[k1] = -e[j][k2];
            a[k2] = e[j][k1];
            pu = a[k1] * u[k1] + a[k2] * u[k2];
            sep_axis(s, a, pu, pu, a[k1] * o[k1] + a[k2] * o[k2], h, tol);
        }
    }
}

/* 1 when an axis parts the triangle from the cell centred at C */
HOT int sep_miss(const Sep *s, const double c[3])
{
    int x;
    for (x = 0; x < s->naxes; x++) {
        const double p = s->a[x][0] * c[0] + s->a[x][1] * c[1] + s->a[x][2] * c[2];
        if (s->lo[x] - p > s->rad[x] || p - s->hi[x] > s->rad[x]) return 1;
    }
    return 0;
}

/* What the count pass found for each cell it tried, a bit per cell, in
 * the order it tried them; the scatter pass, which takes the primitives
 * in the opposite order, reads it back from the end instead of trying the
 * axes again. One per part of the build. */
typedef struct Log {
    uint64_t *w;
    size_t    n, cap;           /* bits */
    int       failed;           /* out of memory */
} Log;

static int log_room(Log *log, uint64_t more)
{
    size_t cap = log->cap ? log->cap : 4096;
    uint64_t *w;
    if (log->n + more <= log->cap) return 0;
    while (cap < log->n + more) {
        if (cap > SIZE_MAX / 4) return -1;
        cap *= 2;
    }
    w = mem_realloc(log->w, cap / 8);
    if (w == NULL) return -1;
    log->w = w;
    log->cap = cap;
    return 0;
}

/* one reference to P in CELL: counted (FILL 0) or stored (FILL 1) */
HOT void add_ref(uint32_t *start, uint32_t *prims, size_t cell, uint32_t p, int fill)
{
    if (fill) prims[--start[cell]] = p;
    else start[cell]++;
}

/* Count (FILL 0) or scatter (FILL 1) primitive P into the cells of L it
 * overlaps: counting adds one to start[cell], scattering stores P at
 * --start[cell]. A sphere goes into every cell its bounds overlap, a
 * triangle into those of them that Sep does not part it from: counting
 * tries them and logs the answers, scattering reads them back. Returns the
 * number of cells; 0 when the log cannot grow (LOG->failed set). */
static uint64_t place(const Grid *g, const GridLevel *L, uint32_t p, uint32_t *start,
                      uint32_t *prims, int fill, Log *log)
{
    double lo[3], hi[3], c[3];
    const double m = margin_of(g);
    int c0[3], c1[3], x, y, z;
    uint64_t nc, placed = 0;
    size_t bit;
    Sep s;
    prim_bounds(g, p, lo, hi);
    if (!box_cells(L, lo, hi, m, c0, c1)) return 0;
    nc = (uint64_t)(c1[0] - c0[0] + 1) * (c1[1] - c0[1] + 1) * (c1[2] - c0[2] + 1);
    if (p >= g->ntri || nc == 1) {      /* every cell of the bounds */
        for (z = c0[2]; z <= c1[2]; z++)
            for (y = c0[1]; y <= c1[1]; y++)
                for (x = c0[0]; x <= c1[0]; x++) add_ref(start, prims, cell_at(L, x, y, z), p, fill);
        return nc;
    }
    if (fill) {
        log->n -= (size_t)nc;
        bit = log->n;
    } else {
        double h[3];
        int k;
        if (log_room(log, nc) != 0) {
            log->failed = 1;
            return 0;
        }
        bit = log->n;
        log->n += (size_t)nc;
        for (k = 0; k < 3; k++) h[k] = 0.5 * L->cell[k] + 2 * m;
        sep_init(&s, g->tri_v + 9 * (size_t)p, h, g->maxabs + m, nc >= GRID_SEP_CELLS);
    }
    for (z = c0[2]; z <= c1[2]; z++) {
        c[2] = L->lo[2] + (z + 0.5) * L->cell[2];
        for (y = c0[1]; y <= c1[1]; y++) {
            c[1] = L->lo[1] + (y + 0.5) * L->cell[1];
            for (x = c0[0]; x <= c1[0]; x++) {
                uint64_t *w = &log->w[bit / 64], b = (uint64_t)1 << (bit % 64);
                bit++;
                if (fill) {
                    if (!(*w & b)) continue;
                } else {
                    c[0] = L->lo[0] + (x + 0.5) * L->cell[0];
                    if (sep_miss(&s, c)) {
                        *w &= ~b;
                        continue;
                    }
                    *w |= b;
                }
                add_ref(start, prims, cell_at(L, x, y, z), p, fill);
                placed++;
            }
        }
    }
    return placed;
}

/* Spheres are solids, scattered through space: a scene of which they make
 * GRID_SPHERE_SHARE or more fills space. (A city of 15,000 boxes under
 * 120,000 spheres, multicam, touches a third of such a sample's cells; in
 * a grid for a cloud its render takes 7 % fewer instructions and 16 to
 * 24 % less time. The other bench scenes hold 40 spheres at most.) */
#define GRID_SPHERE_SHARE 0.25

/* 1 when the primitives form surfaces rather than fill space (see the top of
 * the file): in a grid of one cell per primitive over a sample of them,
 * fewer than half the cells are touched, and spheres are fewer than
 * GRID_SPHERE_SHARE of them. -1 when out of memory. */
static int looks_like_surfaces(const Grid *g)
{
    GridLevel L = g->top;
    uint32_t stride = sample_stride(g), p, m = 0;
    size_t c, n, touched = 0;
    unsigned char *hit;
    if (g->nprim - g->ntri >= GRID_SPHERE_SHARE * g->nprim) return 0;
    for (p = 0; p < g->nprim; p += stride) m++;
    choose_resolution(&L, m, GRID_MAX_AXIS);
    L.first = 0;
    n = level_cells(&L);
    hit = calloc(n, 1);
    if (hit == NULL) return -1;
    for (p = 0; p < g->nprim; p += stride) {
        double lo[3], hi[3];
        int c0[3], c1[3], x, y, z;
        prim_bounds(g, p, lo, hi);
        if (!box_cells(&L, lo, hi, 0, c0, c1)) continue;
        for (z = c0[2]; z <= c1[2]; z++)
            for (y = c0[1]; y <= c1[1]; y++)
                for (x = c0[0]; x <= c1[0]; x++) hit[cell_at(&L, x, y, z)] = 1;
    }
    for (c = 0; c < n; c++) touched += hit[c];
    free(hit);
    return touched * 2 < n;
}

/* The build's loops over primitives and over top cells are split into
 * parts, one thread each. A part writes only its own counters, or cells
 * no other part touches, and the parts' results are joined in part order,
 * so the grid is the same bit for bit for any number of threads. */
#define GRID_BUILD_MIN      16384       /* fewer primitives: one part */

typedef struct Part {
    Grid     *g;
    uint32_t  p0, p1;       /* primitives [p0, p1) */
    size_t    c0, c1;       /* top cells [c0, c1) */
    uint32_t *start;        /* top level: this part's counts, then cursors */
    double    lo[3], hi[3]; /* bounds of its primitives */
    uint64_t  refs;         /* references it counted */
    Log       log;          /* the count's answers, for the scatter */
    uint64_t *key;          /* reorder: curve keys, then the sorted ones */
    double   *sph;          /* reorder: the spheres in the new order */
} Part;

/* the box [lo, hi]: empty, or grown to hold [a - m, b + m] */
static void box_empty(double lo[3], double hi[3])
{
    int k;
    for (k = 0; k < 3; k++) {
        lo[k] = INFINITY;
        hi[k] = -INFINITY;
    }
}

static void box_add(double lo[3], double hi[3], const double a[3], const double b[3], double m)
{
    int k;
    for (k = 0; k < 3; k++) {
        if (a[k] - m < lo[k]) lo[k] = a[k] - m;
        if (b[k] + m > hi[k]) hi[k] = b[k] + m;
    }
}

static void *part_bounds(void *arg)
{
    Part *pt = arg;
    uint32_t p;
    box_empty(pt->lo, pt->hi);
    for (p = pt->p0; p < pt->p1; p++) {
        double lo[3], hi[3];
        prim_bounds(pt->g, p, lo, hi);
        box_add(pt->lo, pt->hi, lo, hi, 0);
    }
    return NULL;
}

/* counts into the part's own array; stops past UINT32_MAX references,
 * which fails the build */
static void *part_count_top(void *arg)
{
    Part *pt = arg;
    uint32_t p;
    pt->refs = 0;
    for (p = pt->p0; p < pt->p1 && pt->refs <= UINT32_MAX && !pt->log.failed; p++)
        pt->refs += place(pt->g, &pt->g->top, p, pt->start, NULL, 0, &pt->log);
    return NULL;
}

/* backwards, so that each cell's share of the part stays ascending */
static void *part_scatter_top(void *arg)
{
    Part *pt = arg;
    uint32_t p;
    for (p = pt->p1; p-- > pt->p0;)
        place(pt->g, &pt->g->top, p, pt->start, pt->g->cell_prims, 1, &pt->log);
    return NULL;
}

/* The references of top cell C, [*p, *end). The top level's end is read
 * from nrefs: while the sub-grids are made, cell_start[ntop] is the first
 * sub-grid cell's counter. */
static void top_refs(const Grid *g, size_t c, size_t ntop, const uint32_t **p, const uint32_t **end)
{
    *p = g->cell_prims + g->cell_start[c];
    *end = g->cell_prims + (c + 1 < ntop ? g->cell_start[c + 1] : g->nrefs);
}

/* A dense top cell's sub-grid: the cell's box shrunk to its primitives. */
static void sub_level(const Grid *g, const GridLevel *top, size_t c, GridLevel *L)
{
    const uint32_t *p, *end;
    size_t n, rest = c;
    int idx[3], k;
    double blo[3], bhi[3];
    top_refs(g, c, level_cells(top), &p, &end);
    n = (size_t)(end - p);
    idx[0] = (int)(rest % (size_t)top->n[0]);
    rest /= (size_t)top->n[0];
    idx[1] = (int)(rest % (size_t)top->n[1]);
    idx[2] = (int)(rest / (size_t)top->n[1]);
    box_empty(blo, bhi);
    for (; p < end; p++) {
        double lo[3], hi[3];
        prim_bounds(g, *p, lo, hi);
        box_add(blo, bhi, lo, hi, margin_of(g));
    }
    for (k = 0; k < 3; k++) {
        double clo = top->lo[k] + idx[k] * top->cell[k];
        double chi = idx[k] + 1 == top->n[k] ? top->hi[k] : clo + top->cell[k];
        L->lo[k] = blo[k] > clo ? blo[k] : clo;
        L->hi[k] = bhi[k] < chi ? bhi[k] : chi;
    }
    choose_resolution(L, GRID_LAMBDA_SUB * (double)n, GRID_SUB_MAX_AXIS);
}

static void *part_sub_levels(void *arg)
{
    Part *pt = arg;
    Grid *g = pt->g;
    size_t c;
    for (c = pt->c0; c < pt->c1; c++)
        if (g->cell_sub[c] >= 0) sub_level(g, &g->top, c, &g->sub[g->cell_sub[c]]);
    return NULL;
}


static void *part_count_subs(void *arg)
{
    Part *pt = arg;
    Grid *g = pt->g;
    size_t c, ntop = level_cells(&g->top);
    pt->refs = 0;
    for (c = pt->c0; c < pt->c1 && pt->refs <= UINT32_MAX && !pt->log.failed; c++) {
        const uint32_t *p, *end;
        if (g->cell_sub[c] < 0) continue;
        for (top_refs(g, c, ntop, &p, &end); p < end; p++)
            pt->refs += place(g, &g->sub[g->cell_sub[c]], *p, g->cell_start, NULL, 0, &pt->log);
    }
    return NULL;
}

static void *part_scatter_subs(void *arg)
{
    Part *pt = arg;
    Grid *g = pt->g;
    size_t c, ntop = level_cells(&g->top);
    /* backwards through the cells too, to read the log from its end */
    for (c = pt->c1; c-- > pt->c0;) {
        const uint32_t *p, *q;
        if (g->cell_sub[c] < 0) continue;
        for (top_refs(g, c, ntop, &p, &q); q-- > p;)
            place(g, &g->sub[g->cell_sub[c]], *q, g->cell_start, g->cell_prims, 1, &pt->log);
    }
    return NULL;
}

/* Top cells split into N parts of about equal references. */
static void split_cells(const Grid *g, Part *part, int n)
{
    size_t c = 0;
    int k;
    for (k = 0; k < n; k++) {
        uint64_t want = g->nrefs * (uint64_t)(k + 1) / (uint64_t)n;
        part[k].c0 = c;
        if (k + 1 == n) c = g->ncells;
        else
            while (c < g->ncells && g->cell_start[c] < want) c++;
        part[k].c1 = c;
    }
}

/* Sub-grids in the top cells holding more than DENSE primitives: their
 * cells and references are appended to the top level's arrays. */
static int build_subgrids(Grid *g, Part *part, int nparts, uint32_t dense)
{
    size_t ntop = g->ncells, c, i, total_cells = ntop;
    uint64_t total_refs = g->nrefs;
    uint32_t *start, *prims;
    int k;
    for (c = 0; c < ntop; c++) {
        g->cell_sub[c] = -1;
        if (g->cell_start[c + 1] - g->cell_start[c] > dense) g->cell_sub[c] = (int32_t)g->nsub++;
    }
    if (g->nsub == 0) return 0;
    g->sub = mem_alloc(g->nsub * sizeof *g->sub);
    if (g->sub == NULL) return -1;
    split_cells(g, part, nparts);
    par_run(part_sub_levels, part, sizeof *part, nparts);
    /* the sub-grids' cells follow the top level's, in top-cell order */
    for (i = 0; i < g->nsub; i++) {
        g->sub[i].first = (uint32_t)total_cells;
        total_cells += level_cells(&g->sub[i]);
        if (total_cells >= UINT32_MAX) return -1;
    }
    start = mem_realloc(g->cell_start, (total_cells + 1) * sizeof *start);
    if (start == NULL) return -1;
    g->cell_start = start;
    /* As for the top level: count each sub-grid's cells (after start[ntop],
     * the top level's end), turn the counts into ends, then scatter each
     * top cell's list backwards so that each cell stays ascending. */
    memset(start + ntop + 1, 0, (total_cells - ntop) * sizeof *start);
    par_run(part_count_subs, part, sizeof *part, nparts);
    for (k = 0; k < nparts; k++) {
        if (part[k].log.failed) return -1;
        total_refs += part[k].refs;
    }
    if (total_refs > UINT32_MAX) return -1;
    for (i = ntop + 1; i < total_cells; i++) start[i] += start[i - 1];
    start[total_cells] = start[total_cells - 1];
    prims = mem_realloc(g->cell_prims, (size_t)total_refs * sizeof *prims);
    if (prims == NULL) return -1;
    g->cell_prims = prims;
    par_run(part_scatter_subs, part, sizeof *part, nparts);
    g->ncells = total_cells;
    g->nrefs = (size_t)total_refs;
    return 0;
}

/* Count every primitive into the top level, part by part, then turn the
 * counts into each part's cursors: cell c holds part 0's primitives, then
 * part 1's, and so on, each part's ascending. */
static int build_top(Grid *g, Part *part, int nparts)
{
    uint64_t run = 0;
    size_t c;
    int k, rc = -1;
    part[0].start = g->cell_start;      /* part 0 counts into the grid's own */
    for (k = 1; k < nparts; k++) {
        part[k].start = mem_alloc(g->ncells * sizeof *part[k].start);
        if (part[k].start == NULL) goto out;
        memset(part[k].start, 0, g->ncells * sizeof *part[k].start);
    }
    memset(g->cell_start, 0, (g->ncells + 1) * sizeof *g->cell_start);
    par_run(part_count_top, part, sizeof *part, nparts);
    for (k = 0; k < nparts; k++) {
        if (part[k].log.failed) goto out;
        run += part[k].refs;
    }
    if (run > UINT32_MAX) goto out;
    g->nrefs = (size_t)run;
    run = 0;
    for (c = 0; c < g->ncells; c++) {
        uint32_t pos;
        for (k = 0; k < nparts; k++) run += part[k].start[c];
        pos = (uint32_t)run;
        for (k = nparts; k-- > 0;) {
            uint32_t n = part[k].start[c];
            part[k].start[c] = pos;
            pos -= n;
        }
    }
    g->cell_start[g->ncells] = (uint32_t)run;
    g->cell_prims = mem_alloc((g->nrefs ? g->nrefs : 1) * sizeof *g->cell_prims);
    if (g->cell_prims == NULL) goto out;
    par_run(part_scatter_top, part, sizeof *part, nparts);
    rc = 0;
out:
    for (k = 0; k < nparts; k++) {
        if (k > 0) mem_free(part[k].start);
        part[k].start = NULL;
    }
    return rc;
}

/* Clouds of primitives written in no order in space (random points, say)
 * send each ray's tests all over memory. From GRID_SORT_MIN primitives up,
 * a volume grid numbers its triangles, and its spheres, along a Z-order
 * (Morton) curve through the centres of their boxes, and keeps its own
 * copy of them in that order. (Surfaces are left in file order: meshes are
 * written in an order that is near in space already, and the curve's was
 * no better for them.) */
#define GRID_SORT_MIN  65536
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
    Part *pt = arg;
    uint32_t i;
    for (i = pt->p0; i < pt->p1; i++) pt->key[i] = (uint64_t)curve_key(pt->g, i) << 32 | i;
    return NULL;
}

/* the new order's triangles and spheres, from the sorted keys */
static void *part_gather(void *arg)
{
    Part *pt = arg;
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

static int reorder(Grid *g, Part *part, int nparts)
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

/* A part's run of the N items (words, cells) that N items split into
 * NPARTS runs, one for each part's thread. */
typedef struct RunPart {
    Grid  *g;
    size_t i0, i1;              /* items [i0, i1) */
} RunPart;

static void run_parts(RunPart *part, Grid *g, size_t n, int nparts)
{
    int k;
    for (k = 0; k < nparts; k++) {
        part[k].g = g;
        part[k].i0 = n * (size_t)k / (size_t)nparts;
        part[k].i1 = n * (size_t)(k + 1) / (size_t)nparts;
    }
}

/* One bit per cell of every level, set where the cell holds primitives:
 * the walks' test of each cell they cross, in an array a 32nd the size of
 * cell_start, so that more of it stays in the caches. Made on the parts'
 * threads, each its own run of whole 64-bit words. */
static void *part_occupied(void *arg)
{
    RunPart *pt = arg;
    Grid *g = pt->g;
    size_t w;
    for (w = pt->i0; w < pt->i1; w++) {
        size_t c0 = 64 * w, c1 = c0 + 64 < g->ncells ? c0 + 64 : g->ncells, c;
        uint64_t bits = 0;
        for (c = c0; c < c1; c++) bits |= (uint64_t)(g->cell_start[c] != g->cell_start[c + 1]) << (c - c0);
        g->occupied[w] = bits;
    }
    return NULL;
}

/* The sheet of each cell: a unit normal n, the mean of its triangles'
 * (each turned to agree with the first's), and the range [lo, hi] of n . x
 * over their vertices, widened by 4 margins and rounded outward to
 * float. Every point of those triangles lies in it, inside the cell or
 * not. A walk that finds the ray's part in the cell (widened by the
 * slack) wholly on one side of it tests none of the cell's primitives: a
 * hit there would be a point of the sheet. Over a surface of small
 * triangles, the sheet is a sliver: a ray grazing the surface, or crossing
 * a corner of a cell the surface only clips, misses it, as a shadow ray
 * leaving a curved mesh does from its second or third cell on. A cell
 * holding a sphere, or whose triangles' normals cancel, gets the whole
 * space (lo = -inf, hi = inf). Only the cells of sub-grids of
 * SHEET_SUB_MIN references or more get sheets (the others all zero,
 * which no ray misses), and none where the grid's coordinates leave the
 * float tests' range: in the small sub-grids of a height field (terrain)
 * sheets doubled the build for a few percent of the render at most, in
 * the big ones of a dense mesh they save 13 to 15 % of it (icosphere,
 * teapot_stadium: render time at one thread, fastest of 4). */
#define SHEET_PAD    4.0             /* margins */
#ifndef SHEET_SUB_MIN
#define SHEET_SUB_MIN 2048          /* references in a sub-grid with sheets */
#endif

static void cell_sheet(const Grid *g, size_t c, float *out)
{
    const uint32_t *p0 = g->cell_prims + g->cell_start[c], *end = g->cell_prims + g->cell_start[c + 1], *p;
    const double pad = SHEET_PAD * margin_of(g);
    Vec3 n = v3(0, 0, 0), first = v3(0, 0, 0), unit;
    double len, lo = INFINITY, hi = -INFINITY;
    int have = 0, j;
    out[0] = out[1] = out[2] = 0;
    out[3] = -INFINITY;
    out[4] = INFINITY;
    for (p = p0; p < end; p++) {
        const float *v = g->tri_v + 9 * (size_t)*p;
        Vec3 a, m;
        double l;
        if (*p >= g->ntri) return;
        a = v3(v[0], v[1], v[2]);
        m = v3_cross(v3_sub(v3(v[3], v[4], v[5]), a), v3_sub(v3(v[6], v[7], v[8]), a));
        l = v3_len(m);
        if (!(l > 0)) continue;
        if (!have) {
            first = m;
            have = 1;
        }
        n = v3_madd(n, m, v3_dot(m, first) < 0 ? -1 / l : 1 / l);
    }
    len = v3_len(n);
    if (!(len > 0)) return;
    out[0] = (float)(n.x / len);
    out[1] = (float)(n.y / len);
    out[2] = (float)(n.z / len);
    unit = v3(out[0], out[1], out[2]);
    for (p = p0; p < end; p++) {
        const float *v = g->tri_v + 9 * (size_t)*p;
        for (j = 0; j < 3; j++) {
            const double d = v3_dot(unit, v3(v[3 * j], v[3 * j + 1], v[3 * j + 2]));
            if (d < lo) lo = d;
            if (d > hi) hi = d;
        }
    }
    lo -= pad;
    hi += pad;
    out[3] = (float)lo;
    out[4] = (float)hi;
    if (out[3] > lo) out[3] = nextafterf(out[3], -INFINITY);
    if (out[4] < hi) out[4] = nextafterf(out[4], INFINITY);
}

/* the references in sub-grid S's cells */
static size_t sub_refs(const Grid *g, uint32_t s)
{
    const GridLevel *L = &g->sub[s];
    return g->cell_start[L->first + level_cells(L)] - g->cell_start[L->first];
}

static void *part_sheets(void *arg)
{
    RunPart *pt = arg;
    Grid *g = pt->g;
    size_t s, c;
    for (s = pt->i0; s < pt->i1; s++) {
        const GridLevel *L = &g->sub[s];
        if (sub_refs(g, (uint32_t)s) < SHEET_SUB_MIN) continue;
        for (c = L->first; c < L->first + level_cells(L); c++) cell_sheet(g, c, g->sheet + SHEET_FLOATS * c);
    }
    return NULL;
}

static int build_sheets(Grid *g, int nparts)
{
    RunPart part[PAR_MAX];
    uint32_t s;
    if (!g->surfaces || g->ntri == 0 || g->float_unsafe) return 0;
    for (s = 0; s < g->nsub && sub_refs(g, s) < SHEET_SUB_MIN; s++) {}
    if (s == g->nsub) return 0;
    g->sheet = mem_alloc(g->ncells * SHEET_FLOATS * sizeof *g->sheet);
    if (g->sheet == NULL) return -1;
    /* all zero: n = 0, lo = hi = 0, which no ray's part misses */
    memset(g->sheet, 0, g->ncells * SHEET_FLOATS * sizeof *g->sheet);
    run_parts(part, g, g->nsub, nparts);
    par_run(part_sheets, part, sizeof *part, nparts);
    return 0;
}

static int build_occupied(Grid *g, int nparts)
{
    RunPart part[PAR_MAX];
    size_t nwords = (g->ncells + 63) / 64;
    g->occupied = mem_alloc(nwords * sizeof *g->occupied);
    if (g->occupied == NULL) return -1;
    run_parts(part, g, nwords, nparts);
    par_run(part_occupied, part, sizeof *part, nparts);
    return 0;
}

/* The layer boxes (Grid.layer_box) along the axis where they cut most:
 * where the occupied cells past the first layer, or before the last, lie
 * in a box of at most GRID_LAYER_SHARE of the layers' cross-section (a
 * scene on a floor much wider than it); none (axis -1) elsewhere. */
#define GRID_LAYER_SHARE 0.25

/* cell bounds [c0[k], c1[k]] on each axis: none, and grown by [lo, hi] */
static void bounds_empty(int c0[3], int c1[3])
{
    int k;
    for (k = 0; k < 3; k++) {
        c0[k] = INT32_MAX;
        c1[k] = -1;
    }
}

static void bounds_add(int c0[3], int c1[3], const int lo[3], const int hi[3])
{
    int k;
    for (k = 0; k < 3; k++) {
        if (lo[k] < c0[k]) c0[k] = lo[k];
        if (hi[k] > c1[k]) c1[k] = hi[k];
    }
}

/* the bounds LO[a][i], HI[a][i] of the occupied top cells in each layer
 * i along each axis a, in one pass over the cells */
static void layer_bounds(const Grid *g, int (*lo[3])[3], int (*hi[3])[3])
{
    const GridLevel *L = &g->top;
    size_t c = 0;
    int a, i, idx[3];
    for (a = 0; a < 3; a++)
        for (i = 0; i < L->n[a]; i++) bounds_empty(lo[a][i], hi[a][i]);
    for (idx[2] = 0; idx[2] < L->n[2]; idx[2]++)
        for (idx[1] = 0; idx[1] < L->n[1]; idx[1]++)
            for (idx[0] = 0; idx[0] < L->n[0]; idx[0]++, c++) {
                if (!occupied(g, c)) continue;
                for (a = 0; a < 3; a++) bounds_add(lo[a][idx[a]], hi[a][idx[a]], idx, idx);
            }
}

/* the box of the top cells within bounds [c0, c1], or an empty one */
static void cell_box(const GridLevel *L, const int c0[3], const int c1[3], double *box)
{
    int k;
    if (c0[0] > c1[0]) {
        for (k = 0; k < 3; k++) {
            box[k] = INFINITY;
            box[3 + k] = -INFINITY;
        }
        return;
    }
    for (k = 0; k < 3; k++) {
        box[k] = L->lo[k] + c0[k] * L->cell[k];
        box[3 + k] = c1[k] + 1 == L->n[k] ? L->hi[k] : L->lo[k] + (c1[k] + 1) * L->cell[k];
    }
}

static int build_layers(Grid *g)
{
    const GridLevel *L = &g->top;
    const size_t nall = (size_t)L->n[0] + (size_t)L->n[1] + (size_t)L->n[2];
    double share = GRID_LAYER_SHARE;
    int (*lo[3])[3], (*hi[3])[3];
    int best = -1, a, i, k, n, c0[3], c1[3];
    g->layer_axis = 0;
    /* a cloud of primitives fills its box: no layer's box would cut */
    if (!g->surfaces) return 0;
    lo[0] = mem_alloc(nall * sizeof *lo[0]);
    hi[0] = mem_alloc(nall * sizeof *hi[0]);
    if (lo[0] == NULL || hi[0] == NULL) goto fail;
    for (a = 1; a < 3; a++) {
        lo[a] = lo[a - 1] + L->n[a - 1];
        hi[a] = hi[a - 1] + L->n[a - 1];
    }
    layer_bounds(g, lo, hi);
    for (a = 0; a < 3; a++) {
        int side;
        if (L->n[a] < 3) continue;
        /* the cells past the first layer (side 0), or before the last */
        for (side = 0; side < 2; side++) {
            double area = 1;
            bounds_empty(c0, c1);
            for (i = 1 - side; i < L->n[a] - side; i++) bounds_add(c0, c1, lo[a][i], hi[a][i]);
            for (k = 0; k < 3; k++)
                if (k != a) area *= c0[k] > c1[k] ? 0 : (double)(c1[k] - c0[k] + 1) / L->n[k];
            if (area <= share) {
                share = area;
                best = a;
            }
        }
    }
    if (best >= 0) {
        n = L->n[best];
        g->layer_box = mem_alloc((size_t)n * 12 * sizeof *g->layer_box);
        if (g->layer_box == NULL) goto fail;
        g->layer_axis = best;
        /* layers >= i, from the last down; then layers <= i */
        bounds_empty(c0, c1);
        for (i = n - 1; i >= 0; i--) {
            bounds_add(c0, c1, lo[best][i], hi[best][i]);
            cell_box(L, c0, c1, g->layer_box + 12 * (size_t)i);
        }
        bounds_empty(c0, c1);
        for (i = 0; i < n; i++) {
            bounds_add(c0, c1, lo[best][i], hi[best][i]);
            cell_box(L, c0, c1, g->layer_box + 12 * (size_t)i + 6);
        }
    }
    mem_free(lo[0]);
    mem_free(hi[0]);
    return 0;
fail:
    mem_free(lo[0]);
    mem_free(hi[0]);
    return -1;
}

int grid_build(Grid *g, const Scene *sc, int brute, int threads)
{
    Part part[PAR_MAX];
    uint32_t s;
    uint32_t dense;
    int k, nparts = 1, ok = 0;
    memset(g, 0, sizeof *g);
    memset(part, 0, sizeof part);
    g->sc = sc;
    g->ntri = sc->ntri;
    g->tri_v = sc->tri_v;
    g->brute = brute;
    if ((uint64_t)sc->ntri + sc->nsph > UINT32_MAX) goto done;
    g->nprim = sc->ntri + sc->nsph;
    g->sph = mem_alloc((sc->nsph ? sc->nsph : 1) * 4 * sizeof *g->sph);
    if (g->sph == NULL) goto done;
    for (s = 0; s < sc->nsph; s++) {
        g->sph[4 * (size_t)s] = sc->sph_x[s];
        g->sph[4 * (size_t)s + 1] = sc->sph_y[s];
        g->sph[4 * (size_t)s + 2] = sc->sph_z[s];
        g->sph[4 * (size_t)s + 3] = sc->sph_r[s] * sc->sph_r[s];
    }
    if (g->nprim == 0) return 0;
    nparts = threads < 1 || g->nprim < GRID_BUILD_MIN ? 1
           : threads > PAR_MAX ? PAR_MAX : threads;
    for (k = 0; k < nparts; k++) {
        part[k].g = g;
        part[k].p0 = (uint32_t)((uint64_t)g->nprim * (uint64_t)k / (uint64_t)nparts);
        part[k].p1 = (uint32_t)((uint64_t)g->nprim * (uint64_t)(k + 1) / (uint64_t)nparts);
    }
    par_run(part_bounds, part, sizeof *part, nparts);
    box_empty(g->top.lo, g->top.hi);
    for (k = 0; k < nparts; k++) box_add(g->top.lo, g->top.hi, part[k].lo, part[k].hi, 0);
    for (k = 0; k < 3; k++) {
        double m = fabs(g->top.lo[k]) > fabs(g->top.hi[k]) ? fabs(g->top.lo[k]) : fabs(g->top.hi[k]);
        if (m > g->maxabs) g->maxabs = m;
    }
    /* pad, so that nothing lies on the outer walls */
    for (k = 0; k < 3; k++) {
        double pad = g->maxabs * (1.0 / 1048576.0) + 1e-300;
        g->top.lo[k] -= pad;
        g->top.hi[k] += pad;
    }
    g->float_unsafe = g->maxabs > GRID_FLOAT_MAX || g->maxabs < GRID_FLOAT_MIN;
    if (brute) return 0;
    {
        int surface = looks_like_surfaces(g);
        const double big = pow(g->nprim, GRID_SURFACE_BIG_EXP);
        double target = surface ? GRID_SURFACE_LAMBDA * pow(g->nprim, GRID_SURFACE_EXP)
                                : GRID_VOLUME_LAMBDA * g->nprim;
        if (surface && big > target) target = big;
        if (surface < 0) goto done;
        g->surfaces = surface;
        if (!surface && g->nprim >= GRID_SORT_MIN && reorder(g, part, nparts) != 0) goto done;
        dense = surface ? GRID_SURFACE_DENSE : GRID_VOLUME_DENSE;
        choose_resolution(&g->top, target > GRID_MAX_CELLS ? GRID_MAX_CELLS : target, GRID_MAX_AXIS);
        if (surface) thin_axes(g, &g->top);
    }
    g->ncells = level_cells(&g->top);
    g->cell_start = mem_alloc((g->ncells + 1) * sizeof *g->cell_start);
    g->cell_sub = mem_alloc(g->ncells * sizeof *g->cell_sub);
    if (g->cell_start == NULL || g->cell_sub == NULL) goto done;
    ok = build_top(g, part, nparts) == 0 && build_subgrids(g, part, nparts, dense) == 0 &&
         build_occupied(g, nparts) == 0 && build_sheets(g, nparts) == 0 && build_layers(g) == 0;
done:
    for (k = 0; k < PAR_MAX; k++) mem_free(part[k].log.w);
    if (ok) return 0;
    grid_free(g);
    errno = ENOMEM;
    return -1;
}

void grid_free(Grid *g)
{
    mem_free(g->sph);
    mem_free(g->tri_own);
    mem_free(g->id);
    mem_free(g->sub);
    mem_free(g->cell_sub);
    mem_free(g->cell_start);
    mem_free(g->cell_prims);
    mem_free(g->occupied);
    mem_free(g->sheet);
    mem_free(g->layer_box);
    memset(g, 0, sizeof *g);
}
