/* grid_place.c - which cells of a level a primitive goes into: a
 * sphere into those of its bounds, a triangle into those of them it
 * meets, by separating axes with room for rounding (SPEC §8). */
#include "grid_impl.h"

#include "mem.h"

void prim_bounds(const Grid *g, uint32_t p, double lo[3], double hi[3])
{
    int k;
    if (p < g->ntri) {
        /* compared in float: the same answers, widened exactly */
        const float *v = g->tri_v + 9 * (size_t)p;
        for (k = 0; k < 3; k++) {
            const float a = v[k], b = v[3 + k], c = v[6 + k];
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

uint64_t bound_cells(const Grid *g, const GridLevel *lv, uint32_t p)
{
    double lo[3], hi[3];
    int c0[3], c1[3];
    prim_bounds(g, p, lo, hi);
    if (!box_cells(lv, lo, hi, margin_of(g), c0, c1)) return 0;
    return (uint64_t)(c1[0] - c0[0] + 1) * (uint64_t)(c1[1] - c0[1] + 1) *
           (uint64_t)(c1[2] - c0[2] + 1);
}

uint64_t bound_refs(const Grid *g, const GridLevel *lv, const uint32_t *p, size_t n)
{
    uint64_t refs = 0;
    size_t i;
    for (i = 0; i < n; i++) refs += bound_cells(g, lv, p[i]);
    return refs;
}

/* Which cells of its bounds a triangle meets: the axes that can part a
 * triangle from a box (Akenine-Moeller, "Fast 3D triangle-box overlap
 * testing", 2001), less the box's own three, which the bounds have tried.
 * The triangle's normal is tried for every triangle whose bounds span more
 * than one cell; the nine edge axes (an edge crossed with a box axis) only
 * for those that span GRID_SEP_CELLS cells or more, where they part most
 * (smaller ones gain less from them than they cost the build). Each axis
 * keeps the triangle's projection [lo, hi] and a cell's half extent rad
 * along it; a cell whose centre's projection is more than rad outside
 * [lo, hi] is parted from the triangle. The cells are taken twice the
 * margin larger, and rad grows by 2^-30 of what the projections are made
 * of, far more than their rounding, so no cell a triangle meets, nor one
 * its float hit points can fall in, is taken for one it misses. */
#define GRID_SEP_CELLS 8

typedef struct Sep {
    int    naxes;               /* 1: the normal; 10: and the edge axes */
    double a[10][3], lo[10], hi[10], rad[10];
} Sep;

/* axis A, along which the vertices project to P0, P1, P2 */
static void sep_axis(Sep *s, const double a[3], double p0, double p1, double p2,
                     const double h[3], double tol)
{
    const int x = s->naxes++;
    const double fa0 = fabs(a[0]), fa1 = fabs(a[1]), fa2 = fabs(a[2]);
    double lo = p0 < p1 ? p0 : p1, hi = p0 < p1 ? p1 : p0;
    if (p2 < lo) lo = p2;
    if (p2 > hi) hi = p2;
    s->a[x][0] = a[0];
    s->a[x][1] = a[1];
    s->a[x][2] = a[2];
    s->lo[x] = lo;
    s->hi[x] = hi;
    s->rad[x] = fa0 * h[0] + fa1 * h[1] + fa2 * h[2] + (fa0 + fa1 + fa2) * tol;
}

/* V: the triangle; H: the cells' half sizes; MAXABS bounds every
 * coordinate of the triangle and of the cells' centres */
static void sep_init(Sep *s, const float *v, const double h[3], double maxabs, int edges)
{
    const double tol = sep_tolerance(maxabs);
    double w[3][3], e[3][3], a[3], p[3];
    int j, k;
    for (j = 0; j < 3; j++)
        for (k = 0; k < 3; k++) w[j][k] = v[3 * j + k];
    for (j = 0; j < 3; j++)              /* edge j: from vertex j to the next */
        for (k = 0; k < 3; k++) e[j][k] = w[j == 2 ? 0 : j + 1][k] - w[j][k];
    s->naxes = 0;
    a[0] = e[0][1] * e[1][2] - e[0][2] * e[1][1];
    a[1] = e[0][2] * e[1][0] - e[0][0] * e[1][2];
    a[2] = e[0][0] * e[1][1] - e[0][1] * e[1][0];
    /* Rounded, the normal need not be square to the edges: where an edge
     * spans binades (a sliver), the vertices project apart by far more
     * than the tolerance. So each of the three is projected. */
    for (j = 0; j < 3; j++) p[j] = a[0] * w[j][0] + a[1] * w[j][1] + a[2] * w[j][2];
    sep_axis(s, a, p[0], p[1], p[2], h, tol);
    if (!edges) return;
    for (j = 0; j < 3; j++) {
        /* vertices j and j + 1 project to the same point; the third apart */
        const double *u = w[j], *o = w[j == 0 ? 2 : j - 1];
        for (k = 0; k < 3; k++) {        /* box axis k crossed with edge j */
            const int k1 = k == 2 ? 0 : k + 1, k2 = k1 == 2 ? 0 : k1 + 1;
            double pu;
            a[k] = 0;
            a[k1] = -e[j][k2];
            a[k2] = e[j][k1];
            pu = a[k1] * u[k1] + a[k2] * u[k2];
            sep_axis(s, a, pu, pu, a[k1] * o[k1] + a[k2] * o[k2], h, tol);
        }
    }
}

/* 1 when an axis parts the triangle from the cell centred at C */
HOT int sep_miss(const Sep *s, const double c[3])
{
    int x;
    for (x = 0; x < s->naxes; x++) {
        const double p = s->a[x][0] * c[0] + s->a[x][1] * c[1] + s->a[x][2] * c[2];
        if (s->lo[x] - p > s->rad[x] || p - s->hi[x] > s->rad[x]) return 1;
    }
    return 0;
}

static int log_room(BitLog *log, uint64_t more)
{
    size_t cap = log->cap ? log->cap : 4096;
    uint64_t *w;
    if (log->n + more <= log->cap) return 0;
    while (cap < log->n + more) {
        if (cap > SIZE_MAX / 4) return -1;
        cap *= 2;
    }
    w = mem_realloc(log->w, cap / 8);
    if (w == NULL) return -1;
    log->w = w;
    log->cap = cap;
    return 0;
}

/* one reference to P in CELL: counted (FILL 0) or stored (FILL 1) */
HOT void add_ref(uint32_t *start, uint32_t *prims, size_t cell, uint32_t p, int fill)
{
    if (fill) prims[--start[cell]] = p;
    else start[cell]++;
}

/* Count (FILL 0) or scatter (FILL 1) primitive P into the cells of LV it
 * overlaps: counting adds one to start[cell], scattering stores P at
 * --start[cell]. A sphere goes into every cell its bounds overlap, a
 * triangle into those of them that Sep does not part it from: counting
 * tries them and logs the answers, scattering reads them back. Returns the
 * number of cells; 0 when the log cannot grow (LOG->failed set). */
uint64_t place_prim(const Grid *g, const GridLevel *lv, uint32_t p, uint32_t *start,
                      uint32_t *prims, int fill, BitLog *log)
{
    double lo[3], hi[3], c[3];
    const double m = margin_of(g);
    int c0[3], c1[3], x, y, z;
    uint64_t nc, placed = 0;
    size_t bit;
    Sep s;
    prim_bounds(g, p, lo, hi);
    if (!box_cells(lv, lo, hi, m, c0, c1)) return 0;
    nc = (uint64_t)(c1[0] - c0[0] + 1) * (c1[1] - c0[1] + 1) * (c1[2] - c0[2] + 1);
    if (p >= g->ntri || nc == 1) {      /* every cell of the bounds */
        for (z = c0[2]; z <= c1[2]; z++)
            for (y = c0[1]; y <= c1[1]; y++)
                for (x = c0[0]; x <= c1[0]; x++) add_ref(start, prims, cell_at(lv, x, y, z), p, fill);
        return nc;
    }
    if (fill) {
        log->n -= (size_t)nc;
        bit = log->n;
    } else {
        double h[3];
        int k;
        if (log_room(log, nc) != 0) {
            log->failed = 1;
            return 0;
        }
        bit = log->n;
        log->n += (size_t)nc;
        for (k = 0; k < 3; k++) h[k] = place_half(lv->cell[k], m);
        sep_init(&s, g->tri_v + 9 * (size_t)p, h, g->maxabs + m, nc >= GRID_SEP_CELLS);
    }
    for (z = c0[2]; z <= c1[2]; z++) {
        c[2] = lv->lo[2] + (z + 0.5) * lv->cell[2];
        for (y = c0[1]; y <= c1[1]; y++) {
            c[1] = lv->lo[1] + (y + 0.5) * lv->cell[1];
            for (x = c0[0]; x <= c1[0]; x++) {
                uint64_t *w = &log->w[bit / 64], b = (uint64_t)1 << (bit % 64);
                bit++;
                if (fill) {
                    if (!(*w & b)) continue;
                } else {
                    c[0] = lv->lo[0] + (x + 0.5) * lv->cell[0];
                    if (sep_miss(&s, c)) {
                        *w &= ~b;
                        continue;
                    }
                    *w |= b;
                }
                add_ref(start, prims, cell_at(lv, x, y, z), p, fill);
                placed++;
            }
        }
    }
    return placed;
}
