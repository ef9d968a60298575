/* grid.h - the two-level uniform grid over a Scene's spheres and triangles,
 * and the two queries the shading needs: nearest hit and any hit (SPEC §6, §8). */
#ifndef GRID_H
#define GRID_H

#include <stddef.h>
#include <stdint.h>

#include "scene.h"
#include "vec.h"

/* A ray as the queries read it: the double origin and unit direction, and
 * what the single-precision watertight triangle test (Woop, Benthin and
 * Wald, JCGT 2013) precomputes per ray. Set by ray_init. */
typedef struct Ray {
    Vec3   o, d;
    double inv[3];          /* 1 / d, per axis (inf where d is 0) */
    int    neg[3];          /* d's sign bit, per axis */
    float  of[3];           /* origin in float */
    int    kx, ky, kz;      /* kz: the axis of largest |d| */
    float  sx, sy, sz;      /* shear to the ray's frame */
} Ray;

void ray_init(Ray *r, Vec3 o, Vec3 d);

/* A hit: t along the ray and the primitive as the Scene numbers it,
 * triangles first (0 .. ntri-1), then spheres (ntri + sphere index). */
typedef struct Hit {
    double   t;
    uint32_t prim;
} Hit;

/* One uniform grid: the top level over all primitives, or the sub-grid of
 * a dense top cell. Its cells are cell_start[cell0 .. cell0 + n0*n1*n2]. */
typedef struct GridLevel {
    double   lo[3], hi[3];      /* box */
    double   cell[3], inv_cell[3];
    int      n[3];              /* cells per axis */
    uint32_t cell0;             /* its first cell's index */
} GridLevel;

/* The grid numbers its primitives as the Scene does (triangles, then
 * spheres) or, for big clouds of primitives, in an order of its own that
 * keeps neighbours in space near in memory: then ID maps its numbers to
 * the Scene's, and it holds its own copy of the triangles. */
typedef struct Grid {
    const Scene *sc;
    uint32_t   ntri, nprim;
    const float *tri_v;         /* 9 per triangle: the Scene's, or tri_own */
    float     *tri_own;
    uint32_t  *id;              /* grid number -> Scene number, or NULL */
    double    *sph;             /* 4 per sphere: centre, radius squared */
    int        brute;           /* no cells: every query tests everything */
    double     maxabs;          /* largest |coordinate| of the bounds */
    int        float_unsafe;    /* maxabs outside the float tests' range */
    int        surfaces;        /* shaped for surfaces, not a cloud (a coarse top level) */
    GridLevel  top;
    GridLevel *sub;             /* sub-grids of the dense top cells */
    uint32_t   nsub;
    int32_t   *cell_sub;        /* per top cell: its sub-grid, or -1 */
    uint32_t  *cell_start;      /* top cells, then each sub-grid's; + 1 */
    uint32_t  *cell_prims;      /* primitive numbers, ascending in each cell */
    uint64_t  *occupied;        /* a bit per cell: it holds primitives */
    float     *sheet;           /* per cell, or NULL: n[3], lo, hi, with lo <= n . x <= hi
                                 * for every point x of its triangles (grid_build.c) */
    int        layer_axis;      /* the axis of layer_box, where that is not NULL */
    double    *layer_box;       /* per top layer i along it: the box of the occupied top
                                 * cells in layers >= i, then of those in layers <= i */
    size_t     ncells, nrefs;   /* all levels */
} Grid;

/* Build the grid over SC, which must outlive it and not change, on up to
 * THREADS threads (the grid does not depend on how many). BRUTE makes a
 * grid without cells whose queries test every primitive (for tests).
 * Returns 0, or -1 with *g zeroed and errno set: EOVERFLOW for more than
 * GRID_MAX_PRIMS primitives (the grid numbers them in 32 bits), ENOMEM
 * when out of memory. */
#define GRID_MAX_PRIMS 4294967295u
int  grid_build(Grid *g, const Scene *sc, int brute, int threads);
void grid_free(Grid *g);            /* safe on a zeroed Grid */

/* Nearest hit with tmin < t < tmax: 1 and *h, or 0. Of hits at the same t
 * the primitive written first in the scene file wins (§6), so the answer
 * does not depend on the traversal. */
int  grid_nearest(const Grid *g, const Ray *r, double tmin, double tmax, Hit *h);

/* The same answer, the walk starting at TSTART where that is past TMIN:
 * a t before which nothing lies on the ray (grid_empty_start). */
int  grid_nearest_from(const Grid *g, const Ray *r, double tmin, double tmax, double tstart,
                       Hit *h);

/* For rays R[0 .. n-1] from one point (a tile's primary rays; at most
 * GRID_BUNDLE_MAX), in TSTART[i] a t >= 0 such that ray i meets nothing
 * in the grid for t in [0, TSTART[i]) (0 where nothing is known): a start
 * for queries whose TMIN is 0 or more. */
void grid_empty_start(const Grid *g, const Ray *r, int n, double *tstart);

/* Some hit with tmin < t < tmax (shadow rays): 1 or 0. */
int  grid_any(const Grid *g, const Ray *r, double tmin, double tmax);

/* The same answer, trying first the primitive *HINT (any value; one that
 * is not a primitive is skipped), which is set to the blocker found, in the
 * grid's numbering, or to UINT32_MAX when there is none: shadow rays to one
 * light from nearby points tend to meet the same blocker, and an unblocked
 * ray's neighbour tends to be unblocked too, when trying the old blocker
 * would be a test lost. */
int  grid_any_hint(const Grid *g, const Ray *r, double tmin, double tmax, uint32_t *hint);

/* Shadow rays to one point APEX, at most GRID_BUNDLE_MAX: ray R[i], with
 * range (0, TMAX[i]), aimed at APEX from its origin (or near it: a ray off
 * the point only costs time). Sets BLOCKED[i] to grid_any's answer for
 * it. *HINT is tried first on every ray (any value), and set to the
 * blocker of one of them, or to UINT32_MAX when none is blocked. Returns
 * 1 when the rays crossed the grid as one bundle, 0 when one by one (too
 * few, too far apart, or a grid or origin the bundles do not serve). */
#define GRID_BUNDLE_MAX 64
int  grid_any_bundle(const Grid *g, const Ray *r, const double *tmax, int n, Vec3 apex,
                     uint32_t *hint, unsigned char *blocked);

#endif
