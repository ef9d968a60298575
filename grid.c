/* grid.c - the uniform grid: built by counting then scattering into flat
 * arrays, walked by a 3D-DDA (Amanatides and Woo, Eurographics 1987) for
 * nearest and any hits (SPEC §6, §8). */
#include "grid.h"

#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "mem.h"

#define GRID_LAMBDA     2.0           /* cells per primitive */
#define GRID_MAX_AXIS   4096
#define GRID_MAX_CELLS  (1u << 26)
/* Single-precision triangle tests are used while every coordinate and the
 * ray origin stay within [2^-40, 2^40] in magnitude: beyond, products of
 * three coordinates leave the float range (the scene allows 1e18). */
#define GRID_FLOAT_MAX  1099511627776.0     /* 2^40 */
#define GRID_FLOAT_MIN  (1.0 / 1099511627776.0)

void ray_init(Ray *r, Vec3 o, Vec3 d)
{
    double dd[3], ad[3];
    float df[3];
    int kx, ky, kz, k;
    dd[0] = d.x; dd[1] = d.y; dd[2] = d.z;
    r->o = o;
    r->d = d;
    for (k = 0; k < 3; k++) {
        ad[k] = fabs(dd[k]);
        r->inv[k] = 1.0 / dd[k];
        df[k] = (float)dd[k];
    }
    r->of[0] = (float)o.x;
    r->of[1] = (float)o.y;
    r->of[2] = (float)o.z;
    kz = ad[1] > ad[0] ? 1 : 0;
    if (ad[2] > ad[kz]) kz = 2;
    kx = kz == 2 ? 0 : kz + 1;
    ky = kx == 2 ? 0 : kx + 1;
    if (dd[kz] < 0) {                 /* keep the winding's sign */
        k = kx; kx = ky; ky = k;
    }
    r->kx = kx; r->ky = ky; r->kz = kz;
    r->sx = df[kx] / df[kz];
    r->sy = df[ky] / df[kz];
    r->sz = 1.0f / df[kz];
}

/* ------------------------------------------------------------------ */
/* primitive tests                                                     */

/* Watertight ray/triangle test in float: vertices translated to the ray
 * origin and sheared so the ray is the +z axis; the signs of the three 2D
 * edge functions decide, recomputed in double when one is exactly zero, so
 * a ray through a shared edge or vertex hits at least one of the triangles. */
static inline int tri_test_f(const Ray *r, const float *v, float *tout)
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
    if (u == 0.0f || vv == 0.0f || w == 0.0f) {
        double ud = (double)cx * by - (double)cy * bx;
        double vd = (double)ax * cy - (double)ay * cx;
        double wd = (double)bx * ay - (double)by * ax;
        if ((ud < 0 || vd < 0 || wd < 0) && (ud > 0 || vd > 0 || wd > 0)) return 0;
        u = (float)ud; vv = (float)vd; w = (float)wd;
    } else if ((u < 0 || vv < 0 || w < 0) && (u > 0 || vv > 0 || w > 0)) {
        return 0;
    }
    det = u + vv + w;
    if (det == 0.0f) return 0;
    tt = r->sz * (u * az + vv * bz + w * cz);
    *tout = tt / det;
    return 1;
}

/* The same test in double, for scenes or origins outside the float range. */
static inline int tri_test_d(const Ray *r, const float *v, double *tout)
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
static inline int sph_roots(const Ray *r, const double *s, double *t0, double *t1)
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
static inline int in_range(double t, double tmin, double limit, int incl)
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
static inline int precedes(const Grid *g, uint32_t a, uint32_t b)
{
    const uint32_t nt = g->ntri;
    if ((a < nt) == (b < nt)) return a < b;
    if (a >= nt) return g->sc->sph_order[a - nt] <= b;   /* sphere a, triangle b */
    return g->sc->sph_order[b - nt] > a;                 /* triangle a, sphere b */
}

/* Test primitive P for a hit in (tmin, limit), or (tmin, limit] when INCL:
 * 1 and *tout, or 0. */
static inline int test_prim(const Grid *g, const Ray *r, uint32_t p, double tmin,
                            double limit, int incl, int wide, double *tout)
{
    double t0, t1;
    if (p < g->ntri) {
        const float *v = g->sc->tri_v + 9 * (size_t)p;
        if (wide) {
            if (!tri_test_d(r, v, &t0)) return 0;
        } else {
            float t;
            if (!tri_test_f(r, v, &t)) return 0;
            t0 = t;
        }
        if (!in_range(t0, tmin, limit, incl)) return 0;
        *tout = t0;
        return 1;
    }
    if (!sph_roots(r, g->sph + 4 * (size_t)(p - g->ntri), &t0, &t1)) return 0;
    if (in_range(t0, tmin, limit, incl)) *tout = t0;
    else if (in_range(t1, tmin, limit, incl)) *tout = t1;
    else return 0;
    return 1;
}

static inline int use_double(const Grid *g, const Ray *r)
{
    double m = v3_maxabs(r->o);
    return g->maxabs > GRID_FLOAT_MAX || g->maxabs < GRID_FLOAT_MIN || m > GRID_FLOAT_MAX;
}

/* ------------------------------------------------------------------ */
/* walks                                                               */

typedef struct Walk {
    int    i[3], step[3], out[3];
    double tnext[3];
    double slack;               /* t margin for float hit distances */
    double t1;                  /* end of the walk */
} Walk;

static inline double boundary_t(const Grid *g, const Ray *r, int axis, int cell)
{
    const double o = axis == 0 ? r->o.x : axis == 1 ? r->o.y : r->o.z;
    return (g->lo[axis] + cell * g->cell[axis] - o) * r->inv[axis];
}

/* Set up the walk over the cells the ray crosses for t in (tmin, tmax),
 * widened by the slack; 0 if it misses the bounds. */
static int walk_start(const Grid *g, const Ray *r, double tmin, double tmax, Walk *w)
{
    const double o[3] = {r->o.x, r->o.y, r->o.z}, d[3] = {r->d.x, r->d.y, r->d.z};
    double t0 = -INFINITY, t1 = INFINITY, ts;
    int k;
    /* float distances are off by a few ulps of the coordinates involved */
    w->slack = (v3_maxabs(r->o) + g->maxabs) * (1.0 / 262144.0);   /* 2^-18 */
    for (k = 0; k < 3; k++) {
        if (d[k] == 0) {
            if (o[k] < g->lo[k] || o[k] > g->hi[k]) return 0;
            continue;
        } else {
            double ta = (g->lo[k] - o[k]) * r->inv[k], tb = (g->hi[k] - o[k]) * r->inv[k];
            if (ta > tb) {
                double tmp = ta; ta = tb; tb = tmp;
            }
            if (ta > t0) t0 = ta;
            if (tb < t1) t1 = tb;
        }
    }
    if (!(t0 <= t1)) return 0;                 /* also a NaN direction */
    if (tmax + w->slack < t0 || tmin - w->slack > t1) return 0;
    ts = tmin - w->slack > t0 ? tmin - w->slack : t0;
    w->t1 = tmax + w->slack < t1 ? tmax + w->slack : t1;
    for (k = 0; k < 3; k++) {
        double x = (o[k] + ts * d[k] - g->lo[k]) * g->inv_cell[k];
        int c = x <= 0 ? 0 : x >= g->n[k] ? g->n[k] - 1 : (int)x;
        w->i[k] = c;
        if (d[k] > 0) {
            w->step[k] = 1;
            w->out[k] = g->n[k];
            w->tnext[k] = boundary_t(g, r, k, c + 1);
        } else if (d[k] < 0) {
            w->step[k] = -1;
            w->out[k] = -1;
            w->tnext[k] = boundary_t(g, r, k, c);
        } else {
            w->step[k] = 0;
            w->out[k] = -2;
            w->tnext[k] = INFINITY;
        }
    }
    return 1;
}

/* Step to the next cell; 0 when the walk leaves the grid or passes t1.
 * *texit: where the current cell ends. */
static inline int walk_next(const Grid *g, const Ray *r, Walk *w)
{
    int a = w->tnext[0] < w->tnext[1] ? 0 : 1;
    if (w->tnext[2] < w->tnext[a]) a = 2;
    if (w->tnext[a] > w->t1) return 0;
    w->i[a] += w->step[a];
    if (w->i[a] == w->out[a]) return 0;
    w->tnext[a] = boundary_t(g, r, a, w->i[a] + (w->step[a] > 0));
    return 1;
}

static inline double walk_exit(const Walk *w)
{
    double t = w->tnext[0] < w->tnext[1] ? w->tnext[0] : w->tnext[1];
    return w->tnext[2] < t ? w->tnext[2] : t;
}

static inline size_t cell_index(const Grid *g, const Walk *w)
{
    return ((size_t)w->i[2] * (size_t)g->n[1] + (size_t)w->i[1]) * (size_t)g->n[0] + (size_t)w->i[0];
}

static inline int nearest_in(const Grid *g, const Ray *r, const uint32_t *p, const uint32_t *end,
                             double tmin, double tmax, int wide, Hit *best, int found)
{
    double t;
    for (; p < end; p++) {
        if (found && *p == best->prim) continue;
        /* a tie at best->t can still win: test up to and including it */
        if (test_prim(g, r, *p, tmin, found ? best->t : tmax, found, wide, &t)) {
            if (!found || t < best->t || precedes(g, *p, best->prim)) {
                best->t = t;
                best->prim = *p;
                found = 1;
            }
        }
    }
    return found;
}

static int nearest_walk(const Grid *g, const Ray *r, double tmin, double tmax, Hit *h, int wide)
{
    Walk w;
    int found = 0;
    if (g->brute || g->ncells == 0) {
        uint32_t p;
        for (p = 0; p < g->nprim; p++)
            found = nearest_in(g, r, &p, &p + 1, tmin, tmax, wide, h, found);
        return found;
    }
    if (!walk_start(g, r, tmin, tmax, &w)) return 0;
    do {
        size_t c = cell_index(g, &w);
        found = nearest_in(g, r, g->cell_prims + g->cell_start[c],
                           g->cell_prims + g->cell_start[c + 1], tmin, tmax, wide, h, found);
        /* done once the best hit precedes the cell's far wall by the slack */
        if (found && h->t < walk_exit(&w) - w.slack) break;
    } while (walk_next(g, r, &w));
    return found;
}

int grid_nearest(const Grid *g, const Ray *r, double tmin, double tmax, Hit *h)
{
    return use_double(g, r) ? nearest_walk(g, r, tmin, tmax, h, 1)
                            : nearest_walk(g, r, tmin, tmax, h, 0);
}

static inline int any_in(const Grid *g, const Ray *r, const uint32_t *p, const uint32_t *end,
                         double tmin, double tmax, int wide)
{
    double t;
    for (; p < end; p++)
        if (test_prim(g, r, *p, tmin, tmax, 0, wide, &t)) return 1;
    return 0;
}

static int any_walk(const Grid *g, const Ray *r, double tmin, double tmax, int wide)
{
    Walk w;
    if (g->brute || g->ncells == 0) {
        uint32_t p;
        for (p = 0; p < g->nprim; p++)
            if (any_in(g, r, &p, &p + 1, tmin, tmax, wide)) return 1;
        return 0;
    }
    if (!walk_start(g, r, tmin, tmax, &w)) return 0;
    do {
        size_t c = cell_index(g, &w);
        if (any_in(g, r, g->cell_prims + g->cell_start[c], g->cell_prims + g->cell_start[c + 1],
                   tmin, tmax, wide))
            return 1;
    } while (walk_next(g, r, &w));
    return 0;
}

int grid_any(const Grid *g, const Ray *r, double tmin, double tmax)
{
    return use_double(g, r) ? any_walk(g, r, tmin, tmax, 1) : any_walk(g, r, tmin, tmax, 0);
}

/* ------------------------------------------------------------------ */
/* build                                                               */

static void prim_bounds(const Grid *g, uint32_t p, double lo[3], double hi[3])
{
    int k;
    if (p < g->ntri) {
        const float *v = g->sc->tri_v + 9 * (size_t)p;
        for (k = 0; k < 3; k++) {
            double a = v[k], b = v[3 + k], c = v[6 + k];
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

/* cell range [c0, c1] of P's bounds, widened by the margin, per axis */
static void prim_cells(const Grid *g, uint32_t p, double margin, int c0[3], int c1[3])
{
    double lo[3], hi[3];
    int k;
    prim_bounds(g, p, lo, hi);
    for (k = 0; k < 3; k++) {
        double a = (lo[k] - margin - g->lo[k]) * g->inv_cell[k];
        double b = (hi[k] + margin - g->lo[k]) * g->inv_cell[k];
        c0[k] = a <= 0 ? 0 : a >= g->n[k] ? g->n[k] - 1 : (int)a;
        c1[k] = b <= 0 ? 0 : b >= g->n[k] ? g->n[k] - 1 : (int)b;
    }
}

/* Cells per axis: about GRID_LAMBDA per primitive, cubes as far as the
 * bounds allow; an axis too thin for a cell gets one and the others share
 * its part. */
static void choose_resolution(Grid *g)
{
    double ext[3], target = GRID_LAMBDA * g->nprim, vol, k;
    int fixed[3] = {0, 0, 0}, nfree, a, round;
    if (target > GRID_MAX_CELLS) target = GRID_MAX_CELLS;
    for (a = 0; a < 3; a++) ext[a] = g->hi[a] - g->lo[a];
    for (round = 0; round < 3; round++) {
        double rest = target;
        vol = 1;
        nfree = 0;
        for (a = 0; a < 3; a++) {
            if (fixed[a]) rest /= g->n[a];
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
                g->n[a] = 1;
                fixed[a] = 1;
            } else {
                g->n[a] = n > GRID_MAX_AXIS ? GRID_MAX_AXIS : (int)(n + 0.5);
            }
        }
    }
    for (a = 0; a < 3; a++) {
        if (g->n[a] < 1) g->n[a] = 1;
        g->cell[a] = ext[a] / g->n[a];
        g->inv_cell[a] = g->cell[a] > 0 ? 1.0 / g->cell[a] : 0;
    }
}

int grid_build(Grid *g, const Scene *sc, int brute)
{
    uint32_t p, s;
    size_t c;
    uint64_t nrefs = 0;
    double margin;
    int k;
    memset(g, 0, sizeof *g);
    g->sc = sc;
    g->ntri = sc->ntri;
    g->brute = brute;
    if ((uint64_t)sc->ntri + sc->nsph > UINT32_MAX) {
        errno = ENOMEM;
        return -1;
    }
    g->nprim = sc->ntri + sc->nsph;
    g->sph = mem_alloc((sc->nsph ? sc->nsph : 1) * 4 * sizeof *g->sph);
    if (g->sph == NULL) goto nomem;
    for (s = 0; s < sc->nsph; s++) {
        g->sph[4 * (size_t)s] = sc->sph_x[s];
        g->sph[4 * (size_t)s + 1] = sc->sph_y[s];
        g->sph[4 * (size_t)s + 2] = sc->sph_z[s];
        g->sph[4 * (size_t)s + 3] = sc->sph_r[s] * sc->sph_r[s];
    }
    if (g->nprim == 0) return 0;
    for (k = 0; k < 3; k++) {
        g->lo[k] = INFINITY;
        g->hi[k] = -INFINITY;
    }
    for (p = 0; p < g->nprim; p++) {
        double lo[3], hi[3];
        prim_bounds(g, p, lo, hi);
        for (k = 0; k < 3; k++) {
            if (lo[k] < g->lo[k]) g->lo[k] = lo[k];
            if (hi[k] > g->hi[k]) g->hi[k] = hi[k];
        }
    }
    for (k = 0; k < 3; k++) {
        double m = fabs(g->lo[k]) > fabs(g->hi[k]) ? fabs(g->lo[k]) : fabs(g->hi[k]);
        if (m > g->maxabs) g->maxabs = m;
    }
    /* pad, so that nothing lies on the outer walls */
    for (k = 0; k < 3; k++) {
        double pad = g->maxabs * (1.0 / 1048576.0) + 1e-300;
        g->lo[k] -= pad;
        g->hi[k] += pad;
    }
    if (brute) return 0;
    choose_resolution(g);
    g->ncells = (size_t)g->n[0] * g->n[1] * g->n[2];
    g->cell_start = mem_alloc((g->ncells + 1) * sizeof *g->cell_start);
    if (g->cell_start == NULL) goto nomem;
    memset(g->cell_start, 0, (g->ncells + 1) * sizeof *g->cell_start);
    /* The margin keeps a primitive in every cell its float hit points can
     * fall in: hit points are off by ulps of the coordinates. */
    margin = g->maxabs * (1.0 / 262144.0);
    for (p = 0; p < g->nprim; p++) {
        int c0[3], c1[3], x, y, z;
        prim_cells(g, p, margin, c0, c1);
        for (z = c0[2]; z <= c1[2]; z++)
            for (y = c0[1]; y <= c1[1]; y++)
                for (x = c0[0]; x <= c1[0]; x++)
                    g->cell_start[((size_t)z * g->n[1] + y) * g->n[0] + x]++;
        nrefs += (uint64_t)(c1[0] - c0[0] + 1) * (c1[1] - c0[1] + 1) * (c1[2] - c0[2] + 1);
        if (nrefs > UINT32_MAX) goto nomem;
    }
    g->nrefs = (size_t)nrefs;
    /* cell_start[c] = end of cell c; the scatter below counts it down to
     * the start, walking primitives backwards so each cell stays ascending */
    for (c = 1; c <= g->ncells; c++) g->cell_start[c] += g->cell_start[c - 1];
    g->cell_prims = mem_alloc((g->nrefs ? g->nrefs : 1) * sizeof *g->cell_prims);
    if (g->cell_prims == NULL) goto nomem;
    for (p = g->nprim; p-- > 0;) {
        int c0[3], c1[3], x, y, z;
        prim_cells(g, p, margin, c0, c1);
        for (z = c0[2]; z <= c1[2]; z++)
            for (y = c0[1]; y <= c1[1]; y++)
                for (x = c0[0]; x <= c1[0]; x++)
                    g->cell_prims[--g->cell_start[((size_t)z * g->n[1] + y) * g->n[0] + x]] = p;
    }
    return 0;
nomem:
    grid_free(g);
    errno = ENOMEM;
    return -1;
}

void grid_free(Grid *g)
{
    mem_free(g->sph);
    mem_free(g->cell_start);
    mem_free(g->cell_prims);
    memset(g, 0, sizeof *g);
}
