/* vec.h - double-precision 3-vectors for geometry and shading (SPEC §5-§7). */
#ifndef VEC_H
#define VEC_H

#include <math.h>

#define VEC_PI 3.14159265358979323846   /* M_PI is not C99 */

typedef struct Vec3 { double x, y, z; } Vec3;

static inline Vec3 v3(double x, double y, double z)
{
    Vec3 r;
    r.x = x; r.y = y; r.z = z;
    return r;
}
static inline Vec3 v3_load(const double *p) { return v3(p[0], p[1], p[2]); }
static inline Vec3 v3_add(Vec3 a, Vec3 b) { return v3(a.x + b.x, a.y + b.y, a.z + b.z); }
static inline Vec3 v3_sub(Vec3 a, Vec3 b) { return v3(a.x - b.x, a.y - b.y, a.z - b.z); }
static inline Vec3 v3_mul(Vec3 a, Vec3 b) { return v3(a.x * b.x, a.y * b.y, a.z * b.z); }
static inline Vec3 v3_scale(Vec3 a, double s) { return v3(a.x * s, a.y * s, a.z * s); }
/* a + s b */
static inline Vec3 v3_madd(Vec3 a, Vec3 b, double s)
{
    return v3(a.x + b.x * s, a.y + b.y * s, a.z + b.z * s);
}
static inline double v3_dot(Vec3 a, Vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
static inline Vec3 v3_cross(Vec3 a, Vec3 b)
{
    return v3(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}
static inline double v3_maxabs(Vec3 a)
{
    double m = fabs(a.x);
    if (fabs(a.y) > m) m = fabs(a.y);
    if (fabs(a.z) > m) m = fabs(a.z);
    return m;
}
/* a / s component by component; not a * (1 / s), which is inf for a
 * subnormal s */
static inline Vec3 v3_div(Vec3 a, double s) { return v3(a.x / s, a.y / s, a.z / s); }
/* Length without overflow or underflow: scene values reach 1e18, so squares
 * reach 1e36 and products of two such vectors 1e72 - still finite in double,
 * but a cross product of cross products is not; rescale outside a safe band. */
static inline double v3_len(Vec3 a)
{
    double l2 = v3_dot(a, a), m;
    if (l2 > 1e-280 && l2 < 1e280) return sqrt(l2);
    m = v3_maxabs(a);
    if (!(m > 0) || !isfinite(m)) return m;
    a = v3_div(a, m);
    return m * sqrt(v3_dot(a, a));
}
/* Unit vector along a; (0 0 0) for a zero or non-finite a. */
static inline Vec3 v3_norm(Vec3 a)
{
    double l2 = v3_dot(a, a), m;
    if (l2 > 1e-280 && l2 < 1e280) return v3_scale(a, 1.0 / sqrt(l2));
    m = v3_maxabs(a);
    if (!(m > 0) || !isfinite(m)) return v3(0, 0, 0);
    a = v3_div(a, m);
    return v3_scale(a, 1.0 / sqrt(v3_dot(a, a)));
}

#endif
