/* grid_build.c - the grid's build: its shape, the count and scatter of the
 * primitives into the top level and the sub-grids, the cost model that
 * bounds them, and grid_build itself; the structures the walks skip by are
 * built in grid_skips.c (SPEC §8). */
#include "grid_impl.h"

#include <errno.h>
#include <math.h>
#include <string.h>

#include "mem.h"
#include "par.h"


/* Two shapes of grid, chosen per scene. Primitives that fill space (clouds
 * of spheres or triangles) get about 2 top cells per primitive, and a
 * sub-grid in each top cell of more than 16.
 * Primitives that form surfaces leave most cells of such a grid empty and
 * crowd the rest, and get a coarse top level of 8 N^0.6 cells for N
 * primitives, with a sub-grid in every top cell of more than 4: for
 * surfaces of small triangles about N^0.6 top cells with one level of
 * nesting is optimal (Ize, Shirley and Parker, "Grid Creation Strategies
 * for Efficient Ray Tracing", 2007). From 32768 primitives on, N^0.8
 * cells is more: a big mesh on a wide floor lies in a few of the cells
 * the floor sets, and their sub-grids would grow with it. Either way a
 * sub-grid has 2 cells per primitive of its top cell. The constants were
 * measured (bench/RESULTS.md, "Measurements behind the grid's
 * constants"). */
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

/* axis A of LV cut into its n[a] cells */
static void set_cells(GridLevel *lv, int a)
{
    lv->cell[a] = (lv->hi[a] - lv->lo[a]) / lv->n[a];
    lv->inv_cell[a] = lv->cell[a] > 0 ? 1.0 / lv->cell[a] : 0;
}

/* Cells per axis for about TARGET cells in all, as cubic as the box allows,
 * at most MAXAXIS per axis; an axis too thin for a cell gets one and the
 * others share its part. */
static void choose_resolution(GridLevel *lv, double target, int maxaxis)
{
    double ext[3], vol, k, widest = 0;
    int fixed[3] = {0, 0, 0}, nfree, a, round;
    for (a = 0; a < 3; a++) {
        ext[a] = lv->hi[a] - lv->lo[a];
        if (ext[a] > widest) widest = ext[a];
        lv->n[a] = 1;
    }
    /* in units of the widest extent, so that the volume neither underflows
     * (a box 1e-300 wide) nor overflows */
    for (a = 0; a < 3; a++) ext[a] = widest > 0 ? ext[a] / widest : 0;
    for (round = 0; round < 3; round++) {
        double rest = target;
        vol = 1;
        nfree = 0;
        for (a = 0; a < 3; a++) {
            if (fixed[a]) rest /= lv->n[a];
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
                lv->n[a] = 1;
                fixed[a] = 1;
            } else {
                lv->n[a] = n > maxaxis ? maxaxis : (int)(n + 0.5);
            }
        }
    }
    for (a = 0; a < 3; a++) {
        if (lv->n[a] < 1) lv->n[a] = 1;
        set_cells(lv, a);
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
 * cubic cell). Rooms a few times wider than high keep their cubic cells.
 * The factor and the growth bound were measured (bench/RESULTS.md). */
#define GRID_THIN_FACTOR 3
#define GRID_THIN_GROWTH 1.3

/* (n[a] never exceeds the widest's count, which choose_resolution keeps
 * within its bound, so tripling stays within it too) */
static void thin_axes(const Grid *g, GridLevel *lv)
{
    const uint32_t stride = sample_stride(g);
    double widest = 0, depth[3] = {0, 0, 0};
    uint32_t p, m = 0;
    int nmax = 0, a;
    for (a = 0; a < 3; a++) {
        if (lv->n[a] > nmax) nmax = lv->n[a];
        if (lv->cell[a] > widest) widest = lv->cell[a];
    }
    for (p = 0; p < g->nprim; p += stride) {
        double lo[3], hi[3];
        prim_bounds(g, p, lo, hi);
        for (a = 0; a < 3; a++) depth[a] += (hi[a] - lo[a]) * lv->inv_cell[a];
        m++;
    }
    for (a = 0; a < 3; a++) {
        const double e = depth[a] / m;
        if (GRID_THIN_FACTOR * lv->n[a] > nmax || !(2 * lv->cell[a] >= widest) ||
            !(1 + GRID_THIN_FACTOR * e <= GRID_THIN_GROWTH * (1 + e)))
            continue;
        lv->n[a] *= GRID_THIN_FACTOR;
        set_cells(lv, a);
    }
}
/* Spheres are solids, scattered through space: a scene of which they make
 * GRID_SPHERE_SHARE or more fills space, even where its triangles touch few
 * of the sample's cells (boxes under a crowd of spheres render faster in a
 * grid for a cloud: bench/RESULTS.md). */
#define GRID_SPHERE_SHARE 0.25

/* 1 when the primitives form surfaces rather than fill space (the two
 * shapes above): in a grid of one cell per primitive over a sample of them,
 * fewer than half the cells are touched, and spheres are fewer than
 * GRID_SPHERE_SHARE of them. -1 when out of memory. */
static int looks_like_surfaces(const Grid *g)
{
    GridLevel lv = g->top;
    uint32_t stride = sample_stride(g), p, m = 0;
    size_t c, n, touched = 0;
    unsigned char *hit;
    if (g->nprim - g->ntri >= GRID_SPHERE_SHARE * g->nprim) return 0;
    for (p = 0; p < g->nprim; p += stride) m++;
    choose_resolution(&lv, m, GRID_MAX_AXIS);
    lv.cell0 = 0;
    n = level_cells(&lv);
    hit = mem_alloc(n);
    if (hit == NULL) return -1;
    memset(hit, 0, n);
    for (p = 0; p < g->nprim; p += stride) {
        double lo[3], hi[3];
        int c0[3], c1[3], x, y, z;
        prim_bounds(g, p, lo, hi);
        if (!box_cells(&lv, lo, hi, 0, c0, c1)) continue;
        for (z = c0[2]; z <= c1[2]; z++)
            for (y = c0[1]; y <= c1[1]; y++)
                for (x = c0[0]; x <= c1[0]; x++) hit[cell_at(&lv, x, y, z)] = 1;
    }
    for (c = 0; c < n; c++) touched += hit[c];
    mem_free(hit);
    return touched * 2 < n;
}
#define GRID_BUILD_MIN      16384       /* fewer primitives: one part */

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
    BuildPart *pt = arg;
    uint32_t p;
    box_empty(pt->lo, pt->hi);
    for (p = pt->p0; p < pt->p1; p++) {
        double lo[3], hi[3];
        prim_bounds(pt->g, p, lo, hi);
        box_add(pt->lo, pt->hi, lo, hi, 0);
    }
    return NULL;
}

/* Counts into the part's own array. Stops, its refs set past LIMIT (its
 * refs on entry), once it has counted more than LIMIT references or logged
 * GRID_PLACE_WORK times as many cells: the level is then over the budget
 * (build_top), and the log stays linear in it. */
static void *part_count_top(void *arg)
{
    BuildPart *pt = arg;
    const uint64_t limit = pt->refs, work = GRID_PLACE_WORK * limit;
    uint32_t p;
    pt->refs = 0;
    for (p = pt->p0; p < pt->p1 && !pt->log.failed; p++) {
        if (pt->refs > limit || pt->log.n > work) {
            pt->refs = limit + 1;
            break;
        }
        pt->refs += place_prim(pt->g, &pt->g->top, p, pt->start, NULL, 0, &pt->log);
    }
    return NULL;
}

/* backwards, so that each cell's share of the part stays ascending */
static void *part_scatter_top(void *arg)
{
    BuildPart *pt = arg;
    uint32_t p;
    for (p = pt->p1; p-- > pt->p0;)
        place_prim(pt->g, &pt->g->top, p, pt->start, pt->g->cell_prims, 1, &pt->log);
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

/* the surface area of the box [lo, hi], and of a cell of LV */
/* the surface area of a box of sides X, Y, Z */
static double surface_area(double x, double y, double z)
{
    return 2 * (x * y + y * z + z * x);
}

static double box_area(const double lo[3], const double hi[3])
{
    return surface_area(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]);
}

static double cell_area(const GridLevel *lv)
{
    return surface_area(lv->cell[0], lv->cell[1], lv->cell[2]);
}

/* the cost model's expected tests per ray that enters a box of area AREA,
 * of level LV inside it whose cells hold REFS references in all */
static double level_cost(const GridLevel *lv, double area, double refs)
{
    return cell_area(lv) / area * (GRID_COST_STEP * (double)level_cells(lv) + refs);
}

/* 1 when every cell of LV is wide enough for its inverse to be finite */
static int cells_finite(const GridLevel *lv)
{
    int k;
    for (k = 0; k < 3; k++)
        if (!(lv->inv_cell[k] < INFINITY)) return 0;
    return 1;
}

/* 1 when sub-grid LV of a top cell of TOP holding N primitives, whose
 * cells hold REFS references, pays: it costs less than GRID_COST_SUB
 * times N tests per ray */
static int sub_pays(const GridLevel *lv, const GridLevel *top, size_t n, double refs)
{
    return GRID_COST_STEP + level_cost(lv, cell_area(top), refs) < GRID_COST_SUB * (double)n;
}

/* Sub_level's choice of LV's cells (its box set) for the N references P of
 * a top cell of TOP, none wider than EXT on each axis: GRID_LAMBDA_SUB
 * cells per primitive, where the cost model says that pays; 1, else 0.
 * The references are first bounded by N times the cells a box EXT wide,
 * widened by the margin, can span (its width in cells plus two, and one
 * more for rounding), and counted by bounds only where that bound is too
 * loose to tell: the cost grows with them. */
static int sub_choose(const Grid *g, GridLevel *lv, const GridLevel *top, const uint32_t *p,
                      size_t n, const double ext[3])
{
    const double m2 = 2 * margin_of(g);
    double most = (double)n;
    int k;
    choose_resolution(lv, GRID_LAMBDA_SUB * (double)n, GRID_SUB_MAX_AXIS);
    if (!cells_finite(lv)) return 0;
    for (k = 0; k < 3; k++) {
        const double span = floor((ext[k] + m2) * lv->inv_cell[k]) + 3;
        most *= span < lv->n[k] ? span : lv->n[k];
    }
    return sub_pays(lv, top, n, most) || sub_pays(lv, top, n, (double)bound_refs(g, lv, p, n));
}

/* A dense top cell's sub-grid: the cell's box shrunk to its primitives,
 * with about GRID_LAMBDA_SUB cells per primitive where the cost model
 * wants it; 1, else 0 where the cell is better left as it is. */
static int sub_level(const Grid *g, const GridLevel *top, size_t c, GridLevel *lv)
{
    const uint32_t *p, *end;
    size_t n, rest = c;
    int idx[3], k;
    double blo[3], bhi[3], ext[3] = {0, 0, 0};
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
        for (k = 0; k < 3; k++)
            if (hi[k] - lo[k] > ext[k]) ext[k] = hi[k] - lo[k];
    }
    for (k = 0; k < 3; k++) {
        double clo = top->lo[k] + idx[k] * top->cell[k];
        double chi = idx[k] + 1 == top->n[k] ? top->hi[k] : clo + top->cell[k];
        lv->lo[k] = blo[k] > clo ? blo[k] : clo;
        lv->hi[k] = bhi[k] < chi ? bhi[k] : chi;
    }
    return sub_choose(g, lv, top, p - n, n, ext);
}

/* sub_est: 0 for a sub-grid the cost model wants, UINT64_MAX where not */
static void *part_sub_levels(void *arg)
{
    BuildPart *pt = arg;
    Grid *g = pt->g;
    size_t c;
    for (c = pt->c0; c < pt->c1; c++)
        if (g->cell_sub[c] >= 0)
            pt->sub_est[g->cell_sub[c]] = sub_level(g, &g->top, c, &g->sub[g->cell_sub[c]]) ? 0 : UINT64_MAX;
    return NULL;
}

/* sub_est: each sub-grid's references counted by bounds */
static void *part_sub_bounds(void *arg)
{
    BuildPart *pt = arg;
    Grid *g = pt->g;
    size_t c, ntop = level_cells(&g->top);
    for (c = pt->c0; c < pt->c1; c++) {
        const uint32_t *p, *end;
        if (g->cell_sub[c] < 0) continue;
        top_refs(g, c, ntop, &p, &end);
        pt->sub_est[g->cell_sub[c]] = bound_refs(g, &g->sub[g->cell_sub[c]], p, (size_t)(end - p));
    }
    return NULL;
}

/* As part_count_top: stops, its refs set past LIMIT, once over it or
 * GRID_PLACE_WORK times as many cells logged. */
static void *part_count_subs(void *arg)
{
    BuildPart *pt = arg;
    Grid *g = pt->g;
    const uint64_t limit = pt->refs, work = GRID_PLACE_WORK * limit;
    size_t c, ntop = level_cells(&g->top);
    pt->refs = 0;
    for (c = pt->c0; c < pt->c1 && !pt->log.failed; c++) {
        const uint32_t *p, *end;
        if (g->cell_sub[c] < 0) continue;
        for (top_refs(g, c, ntop, &p, &end); p < end; p++) {
            if (pt->refs > limit || pt->log.n > work) {
                pt->refs = limit + 1;
                return NULL;
            }
            pt->refs += place_prim(g, &g->sub[g->cell_sub[c]], *p, g->cell_start, NULL, 0, &pt->log);
        }
    }
    return NULL;
}

static void *part_scatter_subs(void *arg)
{
    BuildPart *pt = arg;
    Grid *g = pt->g;
    size_t c, ntop = level_cells(&g->top);
    /* backwards through the cells too, to read the log from its end */
    for (c = pt->c1; c-- > pt->c0;) {
        const uint32_t *p, *q;
        if (g->cell_sub[c] < 0) continue;
        for (top_refs(g, c, ntop, &p, &q); q-- > p;)
            place_prim(g, &g->sub[g->cell_sub[c]], *q, g->cell_start, g->cell_prims, 1, &pt->log);
    }
    return NULL;
}

/* Top cells split into N parts of about equal references. */
static void split_cells(const Grid *g, BuildPart *part, int n)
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

/* The sub-grids whose references EST (UINT64_MAX: not wanted) fit in what
 * is LEFT, in top-cell order (cell_sub renumbered, the others -1). */
static void keep_subgrids(Grid *g, const uint64_t *est, uint64_t left)
{
    uint32_t kept = 0;
    size_t c;
    for (c = 0; c < g->ncells; c++) {
        const int32_t s = g->cell_sub[c];
        if (s < 0) continue;
        g->cell_sub[c] = -1;
        if (est[s] > left) continue;
        left -= est[s];
        g->sub[kept] = g->sub[s];
        g->cell_sub[c] = (int32_t)kept++;
    }
    g->nsub = kept;
}

/* Lay the sub-grids' cells out after the top level's, in top-cell order,
 * and count their references into them: 0, with *TOTAL_CELLS and the
 * references *REFS; 1 when these are more than LEFT (nothing is
 * allocated for them); -1 when out of memory. */
static int count_subs(Grid *g, BuildPart *part, int nparts, uint64_t left, size_t *total_cells,
                      uint64_t *refs)
{
    const size_t ntop = g->ncells;
    uint64_t logged = 0;
    uint32_t *start;
    size_t i;
    int k;
    *total_cells = ntop;
    *refs = 0;
    for (i = 0; i < g->nsub; i++) {
        g->sub[i].cell0 = (uint32_t)*total_cells;
        *total_cells += level_cells(&g->sub[i]);
        if (*total_cells >= UINT32_MAX) return -1;
    }
    start = mem_realloc(g->cell_start, (*total_cells + 1) * sizeof *start);
    if (start == NULL) return -1;
    g->cell_start = start;
    /* As for the top level: count each sub-grid's cells (after start[ntop],
     * the top level's end, which the first sub-grid cell's count starts
     * from) */
    start[ntop] = (uint32_t)g->nrefs;
    memset(start + ntop + 1, 0, (*total_cells - ntop) * sizeof *start);
    for (k = 0; k < nparts; k++) part[k].refs = left;
    par_run(part_count_subs, part, sizeof *part, nparts);
    for (k = 0; k < nparts; k++) {
        if (part[k].log.failed) return -1;
        *refs += part[k].refs;
        logged += part[k].log.n;
    }
    /* on the totals, as build_top */
    if (*refs > left || logged > GRID_PLACE_WORK * left) {
        for (k = 0; k < nparts; k++) part[k].log.n = 0;
        start[ntop] = (uint32_t)g->nrefs;
        return 1;
    }
    return 0;
}

/* Sub-grids in the top cells holding more than DENSE primitives where the
 * cost model wants them: their cells and references are appended to the
 * top level's arrays. All that it wants are kept where their references
 * fit the budget; else those of them that fit, in top-cell order, by
 * their references counted by bounds (keep_subgrids). */
static int build_subgrids(Grid *g, BuildPart *part, int nparts, uint32_t dense)
{
    const uint64_t most = ref_budget(g) < UINT32_MAX ? ref_budget(g) : UINT32_MAX;
    const uint64_t left = most > g->nrefs ? most - g->nrefs : 0;
    size_t ntop = g->ncells, c, i, total_cells;
    uint64_t total_refs, *est;
    uint32_t *start, *prims;
    int k, rc;
    for (c = 0; c < ntop; c++) {
        g->cell_sub[c] = -1;
        if (g->cell_start[c + 1] - g->cell_start[c] > dense) g->cell_sub[c] = (int32_t)g->nsub++;
    }
    if (g->nsub == 0) return 0;
    g->sub = mem_alloc(g->nsub * sizeof *g->sub);
    est = mem_alloc(g->nsub * sizeof *est);
    if (g->sub == NULL || est == NULL) {
        mem_free(est);
        return -1;
    }
    split_cells(g, part, nparts);
    for (k = 0; k < nparts; k++) part[k].sub_est = est;
    par_run(part_sub_levels, part, sizeof *part, nparts);
    keep_subgrids(g, est, UINT64_MAX - 1);
    rc = g->nsub == 0 ? 0 : count_subs(g, part, nparts, left, &total_cells, &total_refs);
    if (rc == 1) {
        par_run(part_sub_bounds, part, sizeof *part, nparts);
        keep_subgrids(g, est, left);
        rc = g->nsub == 0 ? 0 : count_subs(g, part, nparts, left, &total_cells, &total_refs);
        if (rc == 1) rc = -1;       /* cannot be: bounds count no fewer */
    }
    mem_free(est);
    if (rc != 0 || g->nsub == 0) return rc;
    total_refs += g->nrefs;
    /* turn the counts into ends, then scatter each top cell's list
     * backwards so that each cell stays ascending */
    start = g->cell_start;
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

static void *part_bound_refs(void *arg)
{
    BuildPart *pt = arg;
    uint32_t p;
    pt->refs = 0;
    for (p = pt->p0; p < pt->p1; p++) pt->refs += bound_cells(pt->g, pt->level, p);
    return NULL;
}

/* place_prim's count of the part's primitives in its level, into its own
 * counters (start), stopping past REFS; its log keeps one primitive's
 * answers at a time */
static void *part_place_refs(void *arg)
{
    BuildPart *pt = arg;
    const uint64_t limit = pt->refs;
    uint32_t p;
    pt->refs = 0;
    for (p = pt->p0; p < pt->p1 && pt->refs <= limit && !pt->log.failed; p++) {
        pt->refs += place_prim(pt->g, pt->level, p, pt->start, NULL, 0, &pt->log);
        pt->log.n = 0;
    }
    return NULL;
}

/* The references of all primitives in LV: counted by bounds (EXACT 0) or
 * as place_prim makes them (EXACT 1), then only up to a little past
 * LIMIT; UINT64_MAX when out of memory. */
static uint64_t level_refs(BuildPart *part, int nparts, const GridLevel *lv, int exact,
                           uint64_t limit)
{
    uint64_t refs = 0;
    int k, failed = 0;
    for (k = 0; k < nparts; k++) {
        part[k].level = lv;
        part[k].refs = limit;
        if (!exact) continue;
        part[k].start = mem_alloc(level_cells(lv) * sizeof *part[k].start);
        if (part[k].start == NULL) failed = 1;
        else memset(part[k].start, 0, level_cells(lv) * sizeof *part[k].start);
    }
    if (!failed) par_run(exact ? part_place_refs : part_bound_refs, part, sizeof *part, nparts);
    for (k = 0; k < nparts; k++) {
        refs += part[k].refs;
        if (part[k].log.failed) failed = 1;
        part[k].log.failed = 0;
        mem_free(part[k].start);
        part[k].start = NULL;
    }
    return failed ? UINT64_MAX : refs;
}

/* The top level of TARGET cells was over the budget (build_top): the
 * cheapest by the cost model of coarser ones (TARGET cells halving) that
 * fits, down to a single cell, which always does. A level whose bounds'
 * count is over the budget is counted as place_prim would, where that is
 * at most GRID_PLACE_WORK times the budget. -1 when out of memory. */
static int size_top(Grid *g, BuildPart *part, int nparts, double target)
{
    const double area = box_area(g->top.lo, g->top.hi);
    const uint64_t budget = ref_budget(g);
    GridLevel lv = g->top, best = g->top;
    double best_cost;
    choose_resolution(&best, 1, 1);
    best_cost = GRID_COST_STEP + g->nprim;
    for (target *= 0.5; target >= 2; target *= 0.5) {
        uint64_t refs;
        choose_resolution(&lv, target, GRID_MAX_AXIS);
        refs = level_refs(part, nparts, &lv, 0, 0);
        if (refs / GRID_PLACE_WORK <= budget) refs = level_refs(part, nparts, &lv, 1, budget);
        if (refs == UINT64_MAX) return -1;
        if (refs <= budget && level_cost(&lv, area, (double)refs) < best_cost) {
            best = lv;
            best_cost = level_cost(&lv, area, (double)refs);
        }
    }
    g->top = best;
    return 0;
}

/* Count every primitive into the top level, part by part, then turn the
 * counts into each part's cursors: cell c holds part 0's primitives, then
 * part 1's, and so on, each part's ascending. 1, nothing scattered, when
 * the level is over the budget (the counting stops there); -1 when out of
 * memory. */
static int build_top(Grid *g, BuildPart *part, int nparts)
{
    const uint64_t limit = ref_budget(g) < UINT32_MAX ? ref_budget(g) : UINT32_MAX;
    uint64_t run = 0, logged = 0;
    size_t c;
    int k, rc = -1;
    part[0].start = g->cell_start;      /* part 0 counts into the grid's own */
    for (k = 1; k < nparts; k++) {
        part[k].start = mem_alloc(g->ncells * sizeof *part[k].start);
        if (part[k].start == NULL) goto out;
        memset(part[k].start, 0, g->ncells * sizeof *part[k].start);
    }
    memset(g->cell_start, 0, (g->ncells + 1) * sizeof *g->cell_start);
    for (k = 0; k < nparts; k++) part[k].refs = limit;
    par_run(part_count_top, part, sizeof *part, nparts);
    for (k = 0; k < nparts; k++) {
        if (part[k].log.failed) goto out;
        run += part[k].refs;
        logged += part[k].log.n;
    }
    /* on the totals, which a part's early stop only confirms: the same
     * answer for any number of parts */
    if (run > limit || logged > GRID_PLACE_WORK * limit) {
        for (k = 0; k < nparts; k++) part[k].log.n = 0;
        rc = 1;
        goto out;
    }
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

int grid_build(Grid *g, const Scene *sc, int brute, int threads)
{
    BuildPart part[PAR_MAX];
    uint32_t s;
    uint32_t dense;
    double target;
    int k, nparts = 1, ok = 0, err = ENOMEM, rc;
    memset(g, 0, sizeof *g);
    memset(part, 0, sizeof part);
    g->sc = sc;
    g->ntri = sc->ntri;
    g->tri_v = sc->tri_v;
    g->brute = brute;
    if ((uint64_t)sc->ntri + sc->nsph > GRID_MAX_PRIMS) {
        err = EOVERFLOW;
        goto done;
    }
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
        double pad = box_pad(g->maxabs);
        g->top.lo[k] -= pad;
        g->top.hi[k] += pad;
    }
    g->float_unsafe = g->maxabs > GRID_FLOAT_MAX || g->maxabs < GRID_FLOAT_MIN;
    if (brute) return 0;
    {
        const int surface = looks_like_surfaces(g);
        double big;
        if (surface < 0) goto done;
        big = pow(g->nprim, GRID_SURFACE_BIG_EXP);
        target = surface ? GRID_SURFACE_LAMBDA * pow(g->nprim, GRID_SURFACE_EXP)
                         : GRID_VOLUME_LAMBDA * g->nprim;
        if (surface && big > target) target = big;
        g->surfaces = surface;
        if (!surface && g->nprim >= GRID_SORT_MIN && reorder_prims(g, part, nparts) != 0) goto done;
        dense = surface ? GRID_SURFACE_DENSE : GRID_VOLUME_DENSE;
        if (target > GRID_MAX_CELLS) target = GRID_MAX_CELLS;
        choose_resolution(&g->top, target, GRID_MAX_AXIS);
        if (surface) thin_axes(g, &g->top);
    }
    g->ncells = level_cells(&g->top);
    g->cell_start = mem_alloc((g->ncells + 1) * sizeof *g->cell_start);
    g->cell_sub = mem_alloc(g->ncells * sizeof *g->cell_sub);
    if (g->cell_start == NULL || g->cell_sub == NULL) goto done;
    rc = build_top(g, part, nparts);
    if (rc == 1) {
        /* over the budget: a coarser level, whose arrays fit in these */
        if (size_top(g, part, nparts, target) != 0) goto done;
        g->ncells = level_cells(&g->top);
        rc = build_top(g, part, nparts);
    }
    ok = rc == 0 && build_subgrids(g, part, nparts, dense) == 0 &&
         build_occupied(g, nparts) == 0 && build_sheets(g, nparts) == 0 && build_layers(g) == 0;
done:
    for (k = 0; k < PAR_MAX; k++) mem_free(part[k].log.w);
    if (ok) return 0;
    grid_free(g);
    errno = err;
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
