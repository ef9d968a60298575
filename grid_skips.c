/* grid_skips.c - the build of the structures a walk skips by: the occupied
 * bits, the sheets of big sub-grids' cells and the layer boxes, each beside
 * its description; why a skip loses no hit is argued in grid_impl.h's
 * margin block (SPEC §6, §8). */
#include "grid_impl.h"

#include <math.h>
#include <string.h>

#include "mem.h"
#include "par.h"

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
 * float tests' range: the small sub-grids of a height field would double
 * the build for little, the big ones of a dense mesh gain most
 * (bench/RESULTS.md). */
#ifndef SHEET_SUB_MIN
#define SHEET_SUB_MIN 2048          /* references in a sub-grid with sheets */
#endif

static void cell_sheet(const Grid *g, size_t c, float *out)
{
    const uint32_t *p0 = g->cell_prims + g->cell_start[c], *end = g->cell_prims + g->cell_start[c + 1], *p;
    const double pad = sheet_pad(g);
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

/* the references in the cells of sub-grid S */
static size_t sub_refs(const Grid *g, uint32_t s)
{
    const GridLevel *lv = &g->sub[s];
    return g->cell_start[lv->cell0 + level_cells(lv)] - g->cell_start[lv->cell0];
}

static void *part_sheets(void *arg)
{
    RunPart *pt = arg;
    Grid *g = pt->g;
    size_t s, c;
    for (s = pt->i0; s < pt->i1; s++) {
        const GridLevel *lv = &g->sub[s];
        if (sub_refs(g, (uint32_t)s) < SHEET_SUB_MIN) continue;
        for (c = lv->cell0; c < lv->cell0 + level_cells(lv); c++) cell_sheet(g, c, sheet_at(g, c));
    }
    return NULL;
}

int build_sheets(Grid *g, int nparts)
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

int build_occupied(Grid *g, int nparts)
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
    const GridLevel *lv = &g->top;
    size_t c = 0;
    int a, i, idx[3];
    for (a = 0; a < 3; a++)
        for (i = 0; i < lv->n[a]; i++) bounds_empty(lo[a][i], hi[a][i]);
    for (idx[2] = 0; idx[2] < lv->n[2]; idx[2]++)
        for (idx[1] = 0; idx[1] < lv->n[1]; idx[1]++)
            for (idx[0] = 0; idx[0] < lv->n[0]; idx[0]++, c++) {
                if (!occupied(g, c)) continue;
                for (a = 0; a < 3; a++) bounds_add(lo[a][idx[a]], hi[a][idx[a]], idx, idx);
            }
}

/* the box of the top cells within bounds [c0, c1], or an empty one */
static void cell_box(const GridLevel *lv, const int c0[3], const int c1[3], double *box)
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
        box[k] = lv->lo[k] + c0[k] * lv->cell[k];
        box[3 + k] = c1[k] + 1 == lv->n[k] ? lv->hi[k] : lv->lo[k] + (c1[k] + 1) * lv->cell[k];
    }
}

int build_layers(Grid *g)
{
    const GridLevel *lv = &g->top;
    const size_t nall = (size_t)lv->n[0] + (size_t)lv->n[1] + (size_t)lv->n[2];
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
        lo[a] = lo[a - 1] + lv->n[a - 1];
        hi[a] = hi[a - 1] + lv->n[a - 1];
    }
    layer_bounds(g, lo, hi);
    for (a = 0; a < 3; a++) {
        int side;
        if (lv->n[a] < 3) continue;
        /* the cells past the first layer (side 0), or before the last */
        for (side = 0; side < 2; side++) {
            double area = 1;
            bounds_empty(c0, c1);
            for (i = 1 - side; i < lv->n[a] - side; i++) bounds_add(c0, c1, lo[a][i], hi[a][i]);
            for (k = 0; k < 3; k++)
                if (k != a) area *= c0[k] > c1[k] ? 0 : (double)(c1[k] - c0[k] + 1) / lv->n[k];
            if (area <= share) {
                share = area;
                best = a;
            }
        }
    }
    if (best >= 0) {
        n = lv->n[best];
        g->layer_box = mem_alloc((size_t)n * 12 * sizeof *g->layer_box);
        if (g->layer_box == NULL) goto fail;
        g->layer_axis = best;
        /* layers >= i, from the last down; then layers <= i */
        bounds_empty(c0, c1);
        for (i = n - 1; i >= 0; i--) {
            bounds_add(c0, c1, lo[best][i], hi[best][i]);
            cell_box(lv, c0, c1, layers_box(g, i, 1));
        }
        bounds_empty(c0, c1);
        for (i = 0; i < n; i++) {
            bounds_add(c0, c1, lo[best][i], hi[best][i]);
            cell_box(lv, c0, c1, layers_box(g, i, 0));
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
