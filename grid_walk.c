/* grid_walk.c - the single-ray queries: nearest hit and any hit, by a walk
 * of the top level and of the sub-grids it meets (SPEC §6, §8). */
#include "grid_walk.h"

#include <math.h>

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

int grid_triangle_test(const Ray *r, const float *v, float *t)
{
    return tri_test_f(r, v, t);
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

#if GRID_SIMD
int try_tris4_nearest(const Grid *g, const Ray *r, const uint32_t *id, int n, Query *q)
{
    return try_tris4(g, r, id, n, q, 0);
}

int try_tris4_any(const Grid *g, const Ray *r, const uint32_t *id, int n, Query *q)
{
    return try_tris4(g, r, id, n, q, 1);
}
#endif

/* a sub-grid's walk, made once for each kind of query */
static int walk_sub_nearest(const Grid *g, const GridLevel *lv, const Ray *r, double ta,
                            double tb, Query *q)
{
    return walk_level(g, lv, r, ta, tb, q, NULL, 0);
}

static int walk_sub_any(const Grid *g, const GridLevel *lv, const Ray *r, double ta, double tb,
                        Query *q)
{
    return walk_level(g, lv, r, ta, tb, q, NULL, 1);
}

/* Where a walk of ray R over [ta, tb] on the top level (clipped to its
 * box) may end: past the layer along g->layer_axis where it starts, it
 * meets occupied cells only in the box of those of the layers ahead, so
 * it ends where it leaves that box, or misses it, by SLACK (the float
 * tests' hit points lie in the cells of their primitives). */
HOT double layer_cut(const Grid *g, const Ray *r, double ta, double tb, double slack)
{
    const GridLevel *top = &g->top;
    const int a = g->layer_axis, up = !r->neg[a];
    const double o = coord(r->o, a), d = coord(r->d, a);
    const double *box;
    double t0, t1 = tb;
    int i;
    if (d == 0) return tb;
    i = cell_of(top, a, o + ta * d);
    /* from the last layer the walk ends at the box's wall anyway */
    if (up ? i + 1 >= top->n[a] : i == 0) return tb;
    t0 = (top->lo[a] + (i + up) * top->cell[a] - o) * r->inv[a];     /* the layer's far wall */
    box = layers_box(g, up ? i + 1 : i - 1, up);
    if (box[0] <= box[3]) {
        double s0 = t0 - slack;
        if (clip(box, box + 3, r, &s0, &t1)) t0 = t1;
    }
    return t0 + slack < tb ? t0 + slack : tb;
}

/* Answer query Q from ray R, whose origin's largest |coordinate| is M,
 * with the tests' distances Q's shift short of the query's, trying
 * primitive HINT first. */
HOT int walk_query(const Grid *g, const Ray *r, double m, uint32_t hint, Query *q, int any)
{
    uint32_t p;
    double ta, tb;
    query_tests(g, m, q);
    if (hint < g->nprim && try_prim(g, r, hint, q, any)) return 1;
    if (g->brute) {
        for (p = 0; p < g->nprim; p++)
            if (try_prim(g, r, p, q, any)) return 1;
        return q->found;
    }
    if (g->ncells == 0) return 0;
    query_range(g, m, q->shift, hint, q, &ta, &tb);
    if (!clip(g->top.lo, g->top.hi, r, &ta, &tb)) return q->found;
    if (g->layer_box != NULL) tb = layer_cut(g, r, ta, tb, q->slack);
    return walk_level(g, &g->top, r, ta, tb, q, any ? walk_sub_any : walk_sub_nearest, any) ||
           q->found;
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

/* Answer query Q (query_init; ANY: an any-hit query), trying primitive
 * HINT first (any value; one that is not a primitive is skipped). */
HOT int run_query(const Grid *g, const Ray *r, uint32_t hint, Query *q, int any)
{
    Ray moved;
    double m = v3_maxabs(r->o);
    if (m > GRID_FAR * g->maxabs) {
        if (!move_origin(g, r, &moved, q)) return 0;
        r = &moved;
        m = v3_maxabs(r->o);
    }
    return walk_query(g, r, m, hint, q, any);
}

int grid_nearest(const Grid *g, const Ray *r, double tmin, double tmax, Hit *h)
{
    return grid_nearest_from(g, r, tmin, tmax, tmin, h);
}

int grid_nearest_from(const Grid *g, const Ray *r, double tmin, double tmax, double tstart, Hit *h)
{
    Query q;
    query_init(&q, tmin, tmax, tstart);
    if (!run_query(g, r, UINT32_MAX, &q, 0)) return 0;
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
    query_init(&q, tmin, tmax, tmin);
    if (!run_query(g, r, *hint, &q, 1)) {
        *hint = UINT32_MAX;
        return 0;
    }
    *hint = q.best.prim;
    return 1;
}
