/* grid_walk.h - one query's walk through the grid: the Query, the tests
 * of a cell's primitives and the 3D-DDA of one level (Amanatides and Woo,
 * Eurographics 1987), shared by the single-ray queries (grid_walk.c) and
 * the bundles (grid_bundle.c). Private, all static inline: the walks must
 * inline them. */
#ifndef GRID_WALK_H
#define GRID_WALK_H

#include <string.h>

#include "grid_impl.h"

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

/* Query Q over (TMIN, TMAX), its walk starting at TSTART where that is
 * past TMIN: its ray not moved, no hit found yet. */
HOT void query_init(Query *q, double tmin, double tmax, double tstart)
{
    q->tmin = tmin;
    q->tmax = tmax;
    q->tstart = tstart;
    q->shift = 0;
    q->found = 0;
}

/* Query Q's triangle tests for a ray whose origin's largest |coordinate|
 * is M: in double where the float ones would leave their range. */
HOT void query_tests(const Grid *g, double m, Query *q)
{
    q->wide = g->float_unsafe || m > GRID_FLOAT_MAX;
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
    q->slack = query_slack(g, m, shift);
    *ta = (q->tstart > q->tmin ? q->tstart : q->tmin) - shift - q->slack;
    *tb = q->tmax - shift + q->slack;
}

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
HOT int weigh_hit(const Grid *g, uint32_t p, double t, Query *q, int any)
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

/* Test primitive P for query Q and weigh its hit: 1 when that answers Q. */
HOT int try_prim(const Grid *g, const Ray *r, uint32_t p, Query *q, int any)
{
    double t;
    return test_prim(g, r, p, q, any, &t) && weigh_hit(g, p, t, q, any);
}

#if GRID_SIMD
/* Triangles ID[0 .. n-1] (1 to 4) for query Q, four at a time
 * (tri_test4_axes, KX, KY, KZ the ray's axes), each hit weighed in lane
 * order as try_prim weighs it; a lane tri_test4_axes cannot decide goes to
 * try_prim. Lanes past N repeat lane 0, which is harmless: a primitive
 * weighed twice changes nothing. */
HOT int try_tris4_axes(const Grid *g, const Ray *r, const uint32_t *id, int n, Query *q, int any,
                       const int kx, const int ky, const int kz)
{
    const float *v0 = g->tri_v + 9 * (size_t)id[0];
    const float *v1 = n > 1 ? g->tri_v + 9 * (size_t)id[1] : v0;
    const float *v2 = n > 2 ? g->tri_v + 9 * (size_t)id[2] : v0;
    const float *v3 = n > 3 ? g->tri_v + 9 * (size_t)id[3] : v0;
    float t[4];
    int zero, k;
    const int hits = tri_test4_axes(r, v0, v1, v2, v3, n, t, &zero, kx, ky, kz);
    if ((hits | (zero & ((1 << n) - 1))) == 0) return 0;
    for (k = 0; k < n; k++) {
        if (zero >> k & 1) {
            if (try_prim(g, r, id[k], q, any)) return 1;
        } else if (hits >> k & 1) {
            const double tk = t[k] + q->shift;
            if (in_query(q, tk, any) && weigh_hit(g, id[k], tk, q, any)) return 1;
        }
    }
    return 0;
}

/* try_tris4_axes for the ray's axes, told apart by kz and kx (ky is the
 * third) */
HOT int try_tris4(const Grid *g, const Ray *r, const uint32_t *id, int n, Query *q, int any)
{
    switch (3 * r->kz + r->kx) {
    case 1: return try_tris4_axes(g, r, id, n, q, any, 1, 2, 0);
    case 2: return try_tris4_axes(g, r, id, n, q, any, 2, 1, 0);
    case 5: return try_tris4_axes(g, r, id, n, q, any, 2, 0, 1);
    case 3: return try_tris4_axes(g, r, id, n, q, any, 0, 2, 1);
    case 6: return try_tris4_axes(g, r, id, n, q, any, 0, 1, 2);
    default: return try_tris4_axes(g, r, id, n, q, any, 1, 0, 2);     /* 7 */
    }
}

/* try_tris4 made once for each kind of query, each with the kind fixed
 * (grid_walk.c) */
int try_tris4_nearest(const Grid *g, const Ray *r, const uint32_t *id, int n, Query *q);
int try_tris4_any(const Grid *g, const Ray *r, const uint32_t *id, int n, Query *q);
#endif

/* whether ray R over [t0, t1] stays on one side of the sheet of CELL
 * (build_sheets), so that none of its primitives can be hit there; asked
 * of cells of SHEET_MIN primitives or more (of one, the test costs about
 * what the sheet's would) */
#define SHEET_MIN    2
HOT int sheet_misses(const Grid *g, const Ray *r, size_t cell, double t0, double t1)
{
    const float *s;
    double a, b, v0, v1;
    if (g->sheet == NULL) return 0;
    s = sheet_at(g, cell);
    a = s[0] * r->o.x + s[1] * r->o.y + s[2] * r->o.z;
    b = s[0] * r->d.x + s[1] * r->d.y + s[2] * r->d.z;
    v0 = a + b * t0;
    v1 = a + b * t1;
    return (v0 < s[3] && v1 < s[3]) || (v0 > s[4] && v1 > s[4]);
}

/* Test the primitives of CELL, which the ray crosses over [t0, t1]; 1
 * when the query is answered (any) */
HOT int try_cell(const Grid *g, const Ray *r, size_t cell, Query *q, int any, double t0, double t1)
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
                if ((any ? try_tris4_any : try_tris4_nearest)(g, r, batch, 4, q)) return 1;
                n = 0;
            }
            continue;
        }
#endif
        if (try_prim(g, r, *p, q, any)) return 1;
    }
#if GRID_SIMD
    if (n == 1) return try_prim(g, r, batch[0], q, any);
    if (n > 1) return (any ? try_tris4_any : try_tris4_nearest)(g, r, batch, n, q);
#endif
    return 0;
}

/* the DDA's state on one axis */
typedef struct Axis {
    double tnext, tdelta;       /* t of the next wall; t between walls */
    long   stride;              /* cell index change per step */
    int    left;                /* steps until the walk leaves the level */
} Axis;

/* Axis K of the walk through LV from t0 (inside LV's box); returns the
 * index of the cell it starts in. */
HOT int axis_start(const GridLevel *lv, const Ray *r, int k, double o, double d,
                   double t0, long scale, Axis *a)
{
    const int neg = r->neg[k];
    const int i = cell_of(lv, k, o + t0 * d);
    a->left = neg ? i + 1 : lv->n[k] - i;
    a->stride = neg ? -scale : scale;
    a->tdelta = lv->cell[k] * fabs(r->inv[k]);
    /* d == 0: no wall is ever crossed (0 * inf would be NaN) */
    a->tnext = d == 0 ? INFINITY : (lv->lo[k] + (i + !neg) * lv->cell[k] - o) * r->inv[k];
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

/* the walk of a sub-grid met on the top level */
typedef int SubWalk(const Grid *g, const GridLevel *lv, const Ray *r, double ta, double tb,
                    Query *q);

/* Walk level LV with a 3D-DDA over t in [ta, tb], which the caller has
 * clipped to LV's box; on the top level a cell with a sub-grid is walked
 * by SUB_WALK (NULL on a sub-grid: no level below). Returns 1 when the
 * query is answered: an any hit, or a nearest hit that precedes the far
 * wall of its cell by the slack, so no later cell can hold a nearer one.
 * A nearest hit further on ends the range there (by the slack), so the
 * empty cells up to it need no test of their own; a walk that ends so
 * returns 0, and its caller weighs the hit at its own cell's wall.
 * Inlined with ANY and SUB_WALK fixed, into each query and each sub-grid
 * walk: shadow-ray-bound scenes pay for one copy taking them as
 * arguments. */
HOT int walk_level(const Grid *g, const GridLevel *lv, const Ray *r, double ta, double tb,
                   Query *q, SubWalk *sub_walk, int any)
{
    double t0 = ta, t1 = tb, tx, ty, tz;
    Axis x, y, z;
    const int ix = axis_start(lv, r, 0, r->o.x, r->d.x, t0, 1, &x);
    const int iy = axis_start(lv, r, 1, r->o.y, r->d.y, t0, lv->n[0], &y);
    const int iz = axis_start(lv, r, 2, r->o.z, r->d.z, t0, (long)lv->n[0] * lv->n[1], &z);
    size_t cell = cell_at(lv, ix, iy, iz);
    tx = x.tnext;
    ty = y.tnext;
    tz = z.tnext;
    for (;;) {
        /* the nearest wall; the same choice again below picks the axis */
        const double texit = tx < ty ? (tx < tz ? tx : tz) : (ty < tz ? ty : tz);
        if (occupied(g, cell)) {
            int32_t s;
            if (sub_walk != NULL && (s = g->cell_sub[cell]) >= 0) {
                /* t0: where the walk entered this cell. Most rays that
                 * cross such a cell miss its sub-grid's box (shrunk to its
                 * primitives), and the clip tells before a call. */
                const GridLevel *sub = &g->sub[s];
                double s0 = t0 - q->slack, s1 = texit + q->slack;
                if (clip(sub->lo, sub->hi, r, &s0, &s1) && sub_walk(g, sub, r, s0, s1, q)) return 1;
            } else if (try_cell(g, r, cell, q, any, t0 - q->slack, texit + q->slack)) {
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

#endif
