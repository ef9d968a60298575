/* grid_bundle.c - rays that share an origin or an apex, crossed through the
 * grid together: the shadow rays from a tile's points to one light, and
 * the empty start of a tile's primary rays (SPEC §8). Each ray's answer is
 * the single-ray query's (grid_impl.h: the margin rule). */
#include "grid_walk.h"

#include <math.h>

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
 * a time as try_cell takes them; 1 when one blocks it. */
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
                if (try_tris4_any(g, r, batch, 4, q)) return 1;
                nb = 0;
            }
        } else if (try_prim(g, r, p[k], q, 1)) {
            return 1;
        }
    }
    if (nb == 1) return try_prim(g, r, batch[0], q, 1);
    if (nb > 1) return try_tris4_any(g, r, batch, nb, q);
#else
    for (; k < n; k++)
        if (try_prim(g, r, p[k], q, 1)) return 1;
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
 * cells of LV in each slab for the bundle to cross LV as one: the cells the
 * lines cover across u and across v (at most LV's count on each, one for a
 * level one cell thick there, as over a floor), multiplied, at most
 * GRID_BUNDLE_SLAB. Such a ray tests the primitives of a few more cells
 * than its own walk would, and saves setting the walk up. The budget
 * takes 4 x 4 cells, or 16 across a flat sub-grid, 8 across one 2 cells
 * thick; a larger one makes dense meshes pay more than many lights gain
 * (bench/RESULTS.md). */
#define GRID_BUNDLE_SLAB 16.0
HOT int bundle_narrow(const Bundle *b, const GridLevel *lv, double s0, double s1)
{
    double lo, hi, cu, cv;
    bundle_span(b, b->u, s0, s1, &lo, &hi);
    cu = (hi - lo) * lv->inv_cell[b->u] + 1;
    if (cu > lv->n[b->u]) cu = lv->n[b->u];
    bundle_span(b, b->v, s0, s1, &lo, &hi);
    cv = (hi - lo) * lv->inv_cell[b->v] + 1;
    if (cv > lv->n[b->v]) cv = lv->n[b->v];
    return cu * cv <= GRID_BUNDLE_SLAB;
}

/* whether the bundle's lines where a is in [s0, s1] miss the box of LV,
 * which its primitives shrink within its cell */
HOT int bundle_misses(const Bundle *b, const GridLevel *lv, double s0, double s1)
{
    const double n0 = (s0 > lv->lo[b->a] ? s0 : lv->lo[b->a]) - b->e;
    const double n1 = (s1 < lv->hi[b->a] ? s1 : lv->hi[b->a]) + b->e;
    double lo, hi;
    if (n0 > n1) return 1;
    bundle_span(b, b->u, n0, n1, &lo, &hi);
    if (hi < lv->lo[b->u] || lo > lv->hi[b->u]) return 1;
    bundle_span(b, b->v, n0, n1, &lo, &hi);
    return hi < lv->lo[b->v] || lo > lv->hi[b->v];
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

/* Sub-grid SUB, of a top cell spanning [s0, s1] on axis a, for every
 * live ray there, each on its own. SUB's box lies in its cell: clipped to
 * it, a ray's range is what its own walk would give SUB. */
static void bundle_sub_rays(const Grid *g, Bundle *b, const GridLevel *sub, double s0, double s1)
{
    int j;
    for (j = b->nlive - 1; j >= 0; j--) {
        const int i = b->live[j];
        const Ray *r = &b->r[i];
        double t0 = b->ta[i] - b->q[i].slack, t1 = b->tb[i] + b->q[i].slack;
        if (b->ahi[i] < s0 || b->alo[i] > s1 || !clip(sub->lo, sub->hi, r, &t0, &t1)) continue;
        if (walk_level(g, sub, r, t0, t1, &b->q[i], NULL, 1)) bundle_block(b, j);
    }
}

/* The slabs [*i0, *i1] of LV across the bundle's axis a that [*alo, *ahi]
 * meets, the range clamped to LV's box; 0 when it misses the box. */
HOT int slab_range(const Bundle *b, const GridLevel *lv, double *alo, double *ahi, int *i0, int *i1)
{
    const int a = b->a;
    if (*alo < lv->lo[a]) *alo = lv->lo[a];
    if (*ahi > lv->hi[a]) *ahi = lv->hi[a];
    if (!(*alo <= *ahi)) return 0;
    *i0 = cell_of(lv, a, *alo);
    *i1 = cell_of(lv, a, *ahi);
    return 1;
}

/* Slab IA of LV within [alo, ahi]: its stretch [*s0, *s1] of a, and the
 * cells C[0] .. C[1] on axis u and C[2] .. C[3] on axis v that the
 * bundle's lines cover there; 0 when the lines pass outside LV's box
 * there, and meet none of its cells. */
HOT int slab_cells(const Bundle *b, const GridLevel *lv, int ia, double alo, double ahi, double *s0,
                   double *s1, int c[4])
{
    const int a = b->a, u = b->u, v = b->v;
    double ulo, uhi, vlo, vhi;
    *s0 = lv->lo[a] + ia * lv->cell[a];
    *s1 = *s0 + lv->cell[a];
    if (*s0 < alo) *s0 = alo;
    if (*s1 > ahi) *s1 = ahi;
    bundle_span(b, u, *s0, *s1, &ulo, &uhi);
    bundle_span(b, v, *s0, *s1, &vlo, &vhi);
    if (uhi < lv->lo[u] || ulo > lv->hi[u] || vhi < lv->lo[v] || vlo > lv->hi[v]) return 0;
    c[0] = cell_of(lv, u, ulo);
    c[1] = cell_of(lv, u, uhi);
    c[2] = cell_of(lv, v, vlo);
    c[3] = cell_of(lv, v, vhi);
    return 1;
}

/* the cell of LV at IA on the bundle's axis a, IU on u and IV on v */
HOT size_t slab_cell(const Bundle *b, const GridLevel *lv, int ia, int iu, int iv)
{
    int idx[3];
    idx[b->a] = ia;
    idx[b->u] = iu;
    idx[b->v] = iv;
    return cell_at(lv, idx[0], idx[1], idx[2]);
}

/* Level LV where a is in [alo, ahi], slab by slab from the rays' origins
 * towards the apex; on the top level (SUBS) a sub-grid the bundle is
 * narrow in is walked the same way, and one it is wide in ray by ray. */
static void bundle_level(const Grid *g, Bundle *b, const GridLevel *lv, double alo, double ahi,
                         int subs)
{
    const int up = b->up;
    int i0, i1, ia;
    if (!slab_range(b, lv, &alo, &ahi, &i0, &i1)) return;
    for (ia = up ? i0 : i1; up ? ia <= i1 : ia >= i0; ia += up ? 1 : -1) {
        double s0, s1;
        int iu, iv, cs[4];
        if (!slab_cells(b, lv, ia, alo, ahi, &s0, &s1, cs)) continue;
        for (iv = cs[2]; iv <= cs[3]; iv++) {
            for (iu = cs[0]; iu <= cs[1]; iu++) {
                const size_t c = slab_cell(b, lv, ia, iu, iv);
                int32_t si;
                if (!occupied(g, c)) continue;
                if (subs && (si = g->cell_sub[c]) >= 0) {
                    const GridLevel *sub = &g->sub[si];
                    if (bundle_misses(b, sub, s0, s1)) continue;
                    if (bundle_narrow(b, sub, s0, s1)) bundle_level(g, b, sub, s0 - b->e, s1 + b->e, 0);
                    else bundle_sub_rays(g, b, sub, s0 - b->e, s1 + b->e);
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
    b->e = bundle_allowance(g, mmax, xabs, kabs);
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
        /* grid_any's query, as walk_query starts it (bundle_lines took no
         * far origin and no origin the float tests cannot take) */
        query_init(qi, 0, tmax[i], 0);
        query_tests(g, b.m[i], qi);
        blocked[i] = *hint < g->nprim && try_prim(g, &r[i], *hint, qi, 1);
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

/* Where along a the first slab of LV within [alo, ahi] begins (on the
 * way the bundle goes) whose cells under its lines hold something they
 * can meet, or are too many; +-INFINITY (past ahi, alo) when none does.
 * On the top level (SUBS) a cell with a sub-grid counts from its own
 * first such slab there. */
static double first_slab(const Grid *g, const Bundle *b, const GridLevel *lv, double alo,
                         double ahi, int subs)
{
    const int up = b->up;
    const double none = up ? INFINITY : -INFINITY;
    int ia, i0, i1;
    if (!slab_range(b, lv, &alo, &ahi, &i0, &i1)) return none;
    for (ia = up ? i0 : i1; up ? ia <= i1 : ia >= i0; ia += up ? 1 : -1) {
        double s0, s1, best = none;
        int iu, iv, cs[4];
        /* lines outside the box there meet nothing */
        if (!slab_cells(b, lv, ia, alo, ahi, &s0, &s1, cs)) continue;
        if (cs[1] - cs[0] >= GRID_START_CELLS || cs[3] - cs[2] >= GRID_START_CELLS) return up ? s0 : s1;
        for (iv = cs[2]; iv <= cs[3]; iv++) {
            for (iu = cs[0]; iu <= cs[1]; iu++) {
                const size_t c = slab_cell(b, lv, ia, iu, iv);
                int32_t si;
                double f;
                if (!occupied(g, c)) continue;
                if (!subs || (si = g->cell_sub[c]) < 0) return up ? s0 : s1;
                /* a sub-grid's box the lines miss there: as if empty */
                if (bundle_misses(b, &g->sub[si], s0, s1)) continue;
                f = first_slab(g, b, &g->sub[si], s0 - b->e, s1 + b->e, 0);
                if (up ? f < best : f > best) best = f;
            }
        }
        if (best != none) return best;
    }
    return none;
}

void grid_empty_start(const Grid *g, const Ray *r, int n, double *tstart)
{
    const GridLevel *top = &g->top;
    Bundle b;
    double alo, ahi, stop, oa;
    int i, a;
    for (i = 0; i < n; i++) tstart[i] = 0;
    for (i = 1; i < n; i++)
        if (r[i].o.x != r[0].o.x || r[i].o.y != r[0].o.y || r[i].o.z != r[0].o.z) return;
    if (!bundle_lines(g, &b, r, n, r[0].o)) return;
    a = b.a;
    oa = coord(r[0].o, a);
    alo = b.up ? (oa > top->lo[a] ? oa : top->lo[a]) : top->lo[a];
    ahi = b.up ? top->hi[a] : (oa < top->hi[a] ? oa : top->hi[a]);
    if (!(alo < ahi)) return;
    stop = first_slab(g, &b, top, alo, ahi, 1);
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
