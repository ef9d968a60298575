/* kernel.h - the intersection tests of one ray with one primitive, and the
 * tie rule (SPEC §6): private to the grid's files, all static inline.
 *
 * One rule holds for every test here: a copy of a test (the four lanes,
 * the double one) does the same operations in the same order as the test
 * it copies, so it gives the same bits. Nothing may fuse a multiply and an
 * add in one copy and not the other: the Makefile builds with
 * -ffp-contract=off, and the pragma below says it for a clang build
 * without it (gcc in C99 mode does not fuse). */
#ifndef KERNEL_H
#define KERNEL_H

#include <math.h>
#include <stdint.h>

#include "grid.h"
#include "vec.h"

#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#endif

/* Triangle tests four at a time where SSE2 is there (every x86-64), unless
 * built with -DGRID_NO_SIMD; the portable path tests one at a time, with
 * the same answers. */
#if defined(__SSE2__) && !defined(GRID_NO_SIMD)
#include <emmintrin.h>
#define GRID_SIMD 1
#else
#define GRID_SIMD 0
#endif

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

#if GRID_SIMD
/* Four triangles V0 .. V3 (9 floats each) at once, tested as tri_test_f
 * tests each: the same float operations in the same order, lane by lane,
 * so the same distances. N: the lanes in use (1 to 4; the rest repeat
 * lane 0). KX, KY, KZ: the ray's axes, constants in each of the six copies
 * the caller picks from (a coordinate the ray's axes select then costs
 * nothing). Returns the mask of lanes hit, and in *ZERO the lanes with an
 * edge function of exactly zero, which tri_test_f must decide in double;
 * T holds the hit lanes' distances, unless both masks are empty. */
HOT int tri_test4_axes(const Ray *r, const float *v0, const float *v1, const float *v2,
                       const float *v3, int n, float t[4], int *zero, const int kx, const int ky,
                       const int kz)
{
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
        const __m128 sx = _mm_set1_ps(r->sx), sy = _mm_set1_ps(r->sy), zero4 = _mm_setzero_ps();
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
        const int zmask = _mm_movemask_ps(_mm_or_ps(_mm_or_ps(_mm_cmpeq_ps(u, zero4), _mm_cmpeq_ps(vv, zero4)),
                                                    _mm_cmpeq_ps(w, zero4)));
        /* signs by comparison, as tri_test_f takes them (not the sign bits) */
        const int nu = _mm_movemask_ps(_mm_cmplt_ps(u, zero4)), nv = _mm_movemask_ps(_mm_cmplt_ps(vv, zero4));
        const int nw = _mm_movemask_ps(_mm_cmplt_ps(w, zero4));
        const __m128 det = _mm_add_ps(_mm_add_ps(u, vv), w);
        const int dmask = _mm_movemask_ps(_mm_cmpeq_ps(det, zero4));
        /* one sign in all three (no zero), and a determinant */
        const int hits = ~((nu ^ nv) | (nu ^ nw) | zmask | dmask) & ((1 << n) - 1);
        *zero = zmask;
        if ((hits | (zmask & ((1 << n) - 1))) == 0) return 0;
        _mm_storeu_ps(t, _mm_div_ps(_mm_mul_ps(_mm_set1_ps(r->sz),
                                               _mm_add_ps(_mm_add_ps(_mm_mul_ps(u, az), _mm_mul_ps(vv, bz)),
                                                          _mm_mul_ps(w, cz))),
                                    det));
        return hits;
    }
}
#endif

#endif
