/* grid_impl.h - what the grid's files share and grid.h does not export:
 * the margin rule, cell indexing, the skip structures' layout, and the
 * build's parts (SPEC §6, §8). Private: included by grid_*.c and the unit
 * tests only. */
#ifndef GRID_IMPL_H
#define GRID_IMPL_H

#include <math.h>
#include <stddef.h>
#include <stdint.h>

#include "grid.h"
#include "kernel.h"

/* ------------------------------------------------------------------ */
/* the margin rule                                                     */

/* Every fast path of the grid tests a superset of what brute force would
 * hit first, never less, because of one rule: float hit points and
 * distances are off by a few ulps of the coordinates involved, and every
 * cell, box and range is widened by more than that. The tolerances, each
 * from the base constants GRID_ULPS and GRID_SHIFT_ULPS:
 *
 *   margin_of       a primitive goes into every cell its bounds, widened by
 *                   it, overlap (2^-18 of the largest |coordinate|)
 *   place_half      the triangle-box test takes cells two margins larger
 *   sep_tolerance   and lets a projection be off by 4 * 2^-30 (GRID_ULPS /
 *                   4096) of the largest coordinate per unit of the axis,
 *                   far more than its rounding
 *   query_slack     a walk reaches this far beyond its range and each
 *                   cell's part: a margin's worth of the origin's and the
 *                   scene's coordinates, plus 2^-50 of a far origin's shift
 *   box_pad         the grid's box is padded by a quarter margin, so
 *                   nothing lies on its outer walls
 *   sheet_pad       a sheet's range is widened by SHEET_PAD margins
 *   bundle_allowance a bundle's lines are widened by the slack of its
 *                   farthest origin and their own rounding, times (2 + the
 *                   steepest slope)
 *
 * Why each skip loses no hit. A hit brute force returns is a point of a
 * primitive P at t in the query's range; its float point lies within a
 * margin of P, so P is in that point's cell (the placement), and the walk
 * visits every cell its range, widened by the slack, crosses. The mailbox
 * skips only a primitive already tested and weighed for the same query.
 * A cell whose occupied bit is clear holds nothing. A sub-grid's box is
 * its primitives' bounds widened by a margin, so a ray's part outside it
 * (by the slack) meets none of them. A sheet holds every point of its
 * cell's triangles, widened by sheet_pad, so a part wholly on one side
 * meets none. Past the layer a walk starts in, the occupied top cells lie
 * in the layer box ahead, and the walk ends a slack past leaving it. The
 * empty start stops a bundle allowance short of the first slab whose
 * cells under the bundle's lines hold anything, so each ray's walk starts
 * before any primitive it can meet. A shadow bundle tests each ray against
 * every primitive of every cell its lines, widened by the allowance,
 * cover, and walks it on its own in each sub-grid too wide for the bundle:
 * more cells than its own walk, never fewer. A hint is one more test,
 * weighed as any other, so it changes no answer. */
#define GRID_ULPS        (1.0 / 262144.0)              /* 2^-18 */
#define GRID_SHIFT_ULPS  (1.0 / 1125899906842624.0)    /* 2^-50 */
#define SHEET_PAD        4.0                           /* margins */
#define BUNDLE_LINE_ULPS 1e-12         /* the bundle's lines' own rounding, relative */

/* Single-precision triangle tests are used while every coordinate and the
 * ray origin stay within [2^-40, 2^40] in magnitude: beyond, products of
 * three coordinates leave the float range (the scene allows 1e18). */
#define GRID_FLOAT_MAX  1099511627776.0     /* 2^40 */
#define GRID_FLOAT_MIN  (1.0 / 1099511627776.0)

/* A ray whose origin has a coordinate more than GRID_FAR times the largest
 * |coordinate| of the primitives' bounds (a distant camera) is tested from
 * where its line enters the grid's box instead: from there, the float
 * test's rounding of the coordinates (three roundings of 2^-24 of (16 + 1)
 * times that coordinate) stays within the cells' doubled margin, which it
 * would not from a far origin; the hit distances stay in the query's
 * terms. */
#define GRID_FAR        16.0

/* the margin of grid G's cells */
HOT double margin_of(const Grid *g)
{
    return g->maxabs * GRID_ULPS;
}

/* the half size on an axis of a cell CELL wide, as the triangle-box test
 * takes it, for margin M */
HOT double place_half(double cell, double m)
{
    return 0.5 * cell + 2 * m;
}

/* the triangle-box test's tolerance where MAXABS bounds every coordinate */
HOT double sep_tolerance(double maxabs)
{
    return 4 * maxabs * (GRID_ULPS / 4096.0);
}

/* the pad of the grid's box, whose largest |coordinate| is MAXABS */
HOT double box_pad(double maxabs)
{
    return maxabs * (GRID_ULPS / 4.0) + 1e-300;
}

/* the widening of a cell's sheet */
HOT double sheet_pad(const Grid *g)
{
    return SHEET_PAD * margin_of(g);
}

/* how far a walk reaches beyond its range, for a ray whose origin's
 * largest |coordinate| is M and whose tests start SHIFT along it */
HOT double query_slack(const Grid *g, double m, double shift)
{
    return (m + g->maxabs) * GRID_ULPS + fabs(shift) * GRID_SHIFT_ULPS;
}

/* a bundle's allowance, in length: its origins' largest |coordinate|
 * MMAX, its apex's XABS, and the steepest slope of its lines KABS */
HOT double bundle_allowance(const Grid *g, double mmax, double xabs, double kabs)
{
    return (query_slack(g, mmax, 0) + (mmax + g->maxabs + xabs) * BUNDLE_LINE_ULPS) * (2 + kabs);
}

/* ------------------------------------------------------------------ */
/* cells                                                               */

/* the number of cells of level LV */
HOT size_t level_cells(const GridLevel *lv)
{
    return (size_t)lv->n[0] * (size_t)lv->n[1] * (size_t)lv->n[2];
}

/* cell (x, y, z) of level LV */
HOT size_t cell_at(const GridLevel *lv, int x, int y, int z)
{
    return lv->cell0 + ((size_t)z * (size_t)lv->n[1] + (size_t)y) * (size_t)lv->n[0] + (size_t)x;
}

/* the cell of LV holding coordinate X on axis K, clamped to LV */
HOT int cell_of(const GridLevel *lv, int k, double x)
{
    const double c = (x - lv->lo[k]) * lv->inv_cell[k];
    return c <= 0 ? 0 : c >= lv->n[k] ? lv->n[k] - 1 : (int)c;
}

/* whether cell C holds primitives */
HOT int occupied(const Grid *g, size_t c)
{
    return g->occupied[c >> 6] >> (c & 63) & 1;
}

/* ------------------------------------------------------------------ */
/* the skip structures' layout                                         */

/* A cell's sheet: n[3], lo, hi (build_sheets in grid_build.c) */
#define SHEET_FLOATS 5

HOT float *sheet_at(const Grid *g, size_t c)
{
    return g->sheet + SHEET_FLOATS * c;
}

/* the box (lo[3], then hi[3]) of the occupied top cells in the layers
 * >= I along g->layer_axis (AHEAD_UP) or in those <= I */
HOT double *layers_box(const Grid *g, int i, int ahead_up)
{
    return g->layer_box + 12 * (size_t)i + (ahead_up ? 0 : 6);
}

/* ------------------------------------------------------------------ */
/* the kernels alone, for the unit tests (grid_walk.c)                 */

/* The single-precision triangle test: 1 and *t where the ray meets the
 * triangle V (9 floats), whatever the sign of t. */
int grid_triangle_test(const Ray *r, const float *v, float *t);

/* The double-precision sphere test: 1 and *t, the first root in
 * (tmin, tmax). */
int grid_sphere_test(const Ray *r, Vec3 c, double radius, double tmin, double tmax, double *t);

/* ------------------------------------------------------------------ */
/* the build's tuning: the cost model and the reference budget         */

/* The cost model that bounds the grid whatever the arrangement (SPEC §8).
 * A ray that enters a box of surface area A meets a convex part of it of
 * area a with probability a / A (the surface-area heuristic: MacDonald and
 * Booth, "Heuristics for ray tracing using space subdivision", 1990), so a
 * grid level over the box costs, in primitive tests per ray, the sum over
 * its cells of a / A times one step plus the cell's references; those are
 * counted by the primitives' bounds, never fewer than placement makes.
 * A cell is refined into a sub-grid only where that costs less than
 * testing its references (the termination rule of Wald and Havran, "On
 * building fast kd-trees for ray tracing", 2006): coincident or mutually
 * overlapping primitives, which no cut separates, stay together and are
 * tested once per ray.
 *
 *   GRID_COST_STEP   a step of the walk, in primitive tests: a bit test
 *                    and a compare of three wall distances against a
 *                    triangle test's few dozen operations
 *   GRID_COST_SUB    the classic rule overstates a sub-grid's cost (walks
 *                    stop at their first hit, sheets skip cells) and, taken
 *                    as it is, drops sub-grids that pay on dense meshes: a
 *                    sub-grid is refused only where it costs more than this
 *                    many times its cell's references, as coincident
 *                    primitives' does (about the cells a ray crosses times
 *                    the references)
 *   GRID_REF_BUDGET, all levels together hold at most GRID_REF_BUDGET
 *   GRID_REF_MIN     references per primitive plus GRID_REF_MIN, checked
 *                    on the counts before the references are allocated,
 *                    so the memory is linear in the primitives; small
 *                    scenes of a few thousand primitives can hold a few
 *                    tens per primitive, within GRID_REF_MIN
 *   GRID_PLACE_WORK  a level's count stops once it has tried this many
 *                    times the budget's cells, the level then taken to be
 *                    over it, so that the count's log stays linear too;
 *                    and a coarser top level whose bounds' count is over
 *                    the budget is counted as placement would only where
 *                    its bounds hold at most this many times the budget
 *                    (big triangles' bounds hold far more cells than they
 *                    meet)
 *
 * The factor and the minimum were measured (bench/RESULTS.md). */
#define GRID_COST_STEP   0.5
#define GRID_COST_SUB    4.0
#define GRID_REF_BUDGET  16
#define GRID_REF_MIN     65536
#define GRID_PLACE_WORK  16

/* the most references grid G's levels may hold together */
HOT uint64_t ref_budget(const Grid *g)
{
    return (uint64_t)GRID_REF_BUDGET * g->nprim + GRID_REF_MIN;
}

/* ------------------------------------------------------------------ */
/* the build's parts (grid_build.c, grid_place.c, grid_order.c)        */

/* What the count pass found for each cell it tried, a bit per cell, in
 * the order it tried them; the scatter pass, which takes the primitives
 * in the opposite order, reads it back from the end instead of trying the
 * axes again. One per part of the build. */
typedef struct BitLog {
    uint64_t *w;
    size_t    n, cap;           /* bits */
    int       failed;           /* out of memory */
} BitLog;

/* The build's loops over primitives and over top cells are split into
 * parts, one thread each. A part writes only its own counters, or cells
 * no other part touches, and the parts' results are joined in part order,
 * so the grid is the same bit for bit for any number of threads. */
typedef struct BuildPart {
    Grid     *g;
    uint32_t  p0, p1;       /* primitives [p0, p1) */
    size_t    c0, c1;       /* top cells [c0, c1) */
    uint32_t *start;        /* top level: this part's counts, then cursors */
    double    lo[3], hi[3]; /* bounds of its primitives */
    uint64_t  refs;         /* references it counted */
    const GridLevel *level; /* size_top: the level its primitives are counted in */
    uint64_t *sub_est;      /* sub-grids: per candidate, its references by bounds */
    BitLog    log;          /* the count's answers, for the scatter */
    uint64_t *key;          /* reorder: curve keys, then the sorted ones */
    double   *sph;          /* reorder: the spheres in the new order */
} BuildPart;

/* grid_place.c: the bounds of primitive P */
void prim_bounds(const Grid *g, uint32_t p, double lo[3], double hi[3]);

/* the cells [c0, c1] of level LV that the box [lo, hi], widened by
 * MARGIN, overlaps; 0 if it misses the level's box (inline: the build
 * calls it for every primitive in every level, several times) */
HOT int box_cells(const GridLevel *lv, const double lo[3], const double hi[3], double margin,
                  int c0[3], int c1[3])
{
    int k;
    for (k = 0; k < 3; k++) {
        double a, b;
        if (lo[k] - margin > lv->hi[k] || hi[k] + margin < lv->lo[k]) return 0;
        a = (lo[k] - margin - lv->lo[k]) * lv->inv_cell[k];
        b = (hi[k] + margin - lv->lo[k]) * lv->inv_cell[k];
        c0[k] = a <= 0 ? 0 : a >= lv->n[k] ? lv->n[k] - 1 : (int)a;
        c1[k] = b <= 0 ? 0 : b >= lv->n[k] ? lv->n[k] - 1 : (int)b;
    }
    return 1;
}

/* grid_place.c: the references primitive P would make in LV, counted by
 * its bounds (at least what place_prim makes), and those of the N
 * primitives P */
uint64_t bound_cells(const Grid *g, const GridLevel *lv, uint32_t p);
uint64_t bound_refs(const Grid *g, const GridLevel *lv, const uint32_t *p, size_t n);

/* grid_place.c: count (FILL 0) or scatter (FILL 1) primitive P into the
 * cells of LV it meets; the number of cells, 0 when LOG cannot grow
 * (LOG->failed set) */
uint64_t place_prim(const Grid *g, const GridLevel *lv, uint32_t p, uint32_t *start,
                    uint32_t *prims, int fill, BitLog *log);

/* grid_order.c: a cloud's primitives renumbered along a Z-order curve
 * (g->id, g->tri_own); 0, or -1 when out of memory */
#define GRID_SORT_MIN  65536            /* primitives in a cloud so renumbered */
int reorder_prims(Grid *g, BuildPart *part, int nparts);

/* grid_skips.c: the occupied bits, the sheets and the layer boxes of a
 * grid whose cells are filled, built on up to NPARTS threads; 0, or -1
 * when out of memory */
int build_occupied(Grid *g, int nparts);
int build_sheets(Grid *g, int nparts);
int build_layers(Grid *g);

#endif
