/* tests/test_trace.c - unit tests of the intersection tests, the grid
 * (watertight, equal to brute force, ties) and shading (SPEC §5, §6, §7). */
#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "grid.h"
#include "grid_impl.h"
#include "scene.h"
#include "trace.h"
#include "vec.h"
#include "check.h"

/* ------------------------------------------------------------------ */
/* helpers                                                             */

typedef struct Buf {
    char  *s;
    size_t n, cap;
} Buf;

static void bprintf(Buf *b, const char *fmt, ...)
{
    va_list ap;
    int k;
    for (;;) {
        size_t room = b->cap - b->n;
        if (b->s != NULL) {
            va_start(ap, fmt);
            k = vsnprintf(b->s + b->n, room, fmt, ap);
            va_end(ap);
            if (k < 0) exit(2);
            if ((size_t)k < room) {
                b->n += (size_t)k;
                return;
            }
        }
        b->cap = b->cap ? b->cap * 2 : 65536;
        b->s = realloc(b->s, b->cap);
        if (b->s == NULL) {
            fprintf(stderr, "test_trace: out of memory\n");
            exit(2);
        }
    }
}

/* TEXT parsed into SC (errors to stderr); 0 or -1 */
static int load(Scene *sc, const char *text)
{
    int rc = scene_parse(sc, "mem.txt", text, strlen(text), stderr, 1, 1);
    if (rc != 0) fprintf(stderr, "  (scene above did not parse)\n");
    return rc;
}

/* uniform in [0, 1) */
static double unif(uint64_t *s)
{
    return (double)(xorshift(s) >> 11) * (1.0 / 9007199254740992.0);
}

static double range(uint64_t *s, double lo, double hi)
{
    return lo + (hi - lo) * unif(s);
}

static Vec3 rand_dir(uint64_t *s)
{
    for (;;) {
        Vec3 v = v3(range(s, -1, 1), range(s, -1, 1), range(s, -1, 1));
        double l2 = v3_dot(v, v);
        if (l2 > 1e-4 && l2 <= 1) return v3_norm(v);
    }
}

static Vec3 tri_vertex(const Scene *sc, uint32_t t, int k)
{
    const float *v = sc->tri_v + 9 * (size_t)t + 3 * k;
    return v3(v[0], v[1], v[2]);
}

static int close_to(double a, double b)
{
    return fabs(a - b) <= 1e-9 * (fabs(b) > 1 ? fabs(b) : 1);
}

static int vclose(Vec3 a, double x, double y, double z)
{
    return close_to(a.x, x) && close_to(a.y, y) && close_to(a.z, z);
}

/* ------------------------------------------------------------------ */
/* the primitive tests                                                 */

static void test_sphere(void)
{
    Ray r;
    double t;
    uint64_t st = 12345;
    int k, nbad = 0;
    const Vec3 c = v3(0, 0, -5);

    ray_init(&r, v3(0, 0, 0), v3(0, 0, -1));
    t = -1;
    CHECK(grid_sphere_test(&r, c, 1, 0, INFINITY, &t) == 1 && t == 4);
    CHECK(grid_sphere_test(&r, c, 1, 4, INFINITY, &t) == 1 && t == 6);     /* (tmin, tmax) */
    CHECK(grid_sphere_test(&r, c, 1, 4.5, INFINITY, &t) == 1 && t == 6);
    CHECK(grid_sphere_test(&r, c, 1, 0, 4, &t) == 0);
    CHECK(grid_sphere_test(&r, c, 1, 0, 5, &t) == 1 && t == 4);
    CHECK(grid_sphere_test(&r, c, 1, 6, INFINITY, &t) == 0);
    CHECK(grid_sphere_test(&r, c, 1, 4.5, 5.5, &t) == 0);
    /* misses */
    CHECK(grid_sphere_test(&r, v3(0, 1.5, -5), 1, 0, INFINITY, &t) == 0);
    ray_init(&r, v3(0, 0, 0), v3(0, 1, 0));
    CHECK(grid_sphere_test(&r, c, 1, 0, INFINITY, &t) == 0);
    /* grazing: a tangent ray at distance exactly r hits once; just outside misses */
    ray_init(&r, v3(-5, 1, 0), v3(1, 0, 0));
    CHECK(grid_sphere_test(&r, v3(0, 0, 0), 1, 0, INFINITY, &t) == 1 && t == 5);
    ray_init(&r, v3(-5, nextafter(1.0, 2.0), 0), v3(1, 0, 0));
    CHECK(grid_sphere_test(&r, v3(0, 0, 0), 1, 0, INFINITY, &t) == 0);
    ray_init(&r, v3(-5, 1.0000001, 0), v3(1, 0, 0));
    CHECK(grid_sphere_test(&r, v3(0, 0, 0), 1, 0, INFINITY, &t) == 0);
    ray_init(&r, v3(-5, nextafter(1.0, 0.0), 0), v3(1, 0, 0));
    CHECK(grid_sphere_test(&r, v3(0, 0, 0), 1, 0, INFINITY, &t) == 1 && fabs(t - 5) < 1e-7);
    /* origin inside: the far root */
    ray_init(&r, c, v3(0, 0, -1));
    CHECK(grid_sphere_test(&r, c, 1, 0, INFINITY, &t) == 1 && t == 1);
    ray_init(&r, v3(0, 0, -4.5), v3(0, 0, -1));
    CHECK(grid_sphere_test(&r, c, 1, 0, INFINITY, &t) == 1 && t == 1.5);
    ray_init(&r, v3(0, 0, -4.5), v3(0, 0, 1));
    CHECK(grid_sphere_test(&r, c, 1, 0, INFINITY, &t) == 1 && t == 0.5);
    /* behind the origin: nothing for tmin 0; the first root for a lower tmin */
    ray_init(&r, v3(0, 0, 0), v3(0, 0, -1));
    CHECK(grid_sphere_test(&r, v3(0, 0, 5), 1, 0, INFINITY, &t) == 0);
    CHECK(grid_sphere_test(&r, v3(0, 0, 5), 1, -10, INFINITY, &t) == 1 && t == -6);
    /* random spheres and rays: a hit lies on the sphere, a miss passes outside */
    for (k = 0; k < 20000; k++) {
        Vec3 o = v3(range(&st, -10, 10), range(&st, -10, 10), range(&st, -10, 10));
        Vec3 cc = v3(range(&st, -10, 10), range(&st, -10, 10), range(&st, -10, 10));
        Vec3 d = k % 2 ? v3_norm(v3_sub(v3_madd(cc, rand_dir(&st), range(&st, 0, 3)), o)) : rand_dir(&st);
        double rad = range(&st, 0.1, 3), tc, dist;
        Vec3 oc = v3_sub(cc, o);
        int hit;
        ray_init(&r, o, d);
        hit = grid_sphere_test(&r, cc, rad, 0, INFINITY, &t);
        tc = v3_dot(oc, d);                          /* closest approach */
        dist = v3_len(v3_sub(oc, v3_scale(d, tc)));
        if (hit) {
            double e = v3_len(v3_sub(v3_madd(o, d, t), cc)) - rad;
            if (!(t > 0) || fabs(e) > 1e-9) nbad++;
            if (v3_len(oc) > rad * (1 + 1e-9) && t > tc + 1e-9) nbad++;  /* not the near root */
        } else if (dist < rad * (1 - 1e-9) && (tc > rad || v3_len(oc) < rad)) {
            nbad++;                                  /* the line enters ahead of o */
        }
    }
    CHECK(nbad == 0);
}

static void test_triangle(void)
{
    static const float tri[9] = {-1, -1, -5, 3, -1, -5, -1, 3, -5};
    static const float rev[9] = {-1, -1, -5, -1, 3, -5, 3, -1, -5};
    static const float right[9] = {0, 0, -5, 2, 0, -5, 0, 2, -5};
    static const float flat[9] = {0, 0, -5, 1, 0, -5, 2, 0, -5};
    static const float point[9] = {1, 1, -5, 1, 1, -5, 1, 1, -5};
    static const float alongz[9] = {0, 0, -1, 0, 0, -2, 0, 0, -3};
    Ray r;
    float t;
    uint64_t st = 777;
    int k, hits = 0;

    ray_init(&r, v3(0, 0, 0), v3(0, 0, -1));
    t = 0;
    CHECK(grid_triangle_test(&r, tri, &t) == 1 && t == 5);
    t = 0;
    CHECK(grid_triangle_test(&r, rev, &t) == 1 && t == 5);          /* two-sided */
    ray_init(&r, v3(0, 0, -10), v3(0, 0, 1));
    CHECK(grid_triangle_test(&r, tri, &t) == 1 && t == 5);          /* from behind */
    CHECK(grid_triangle_test(&r, rev, &t) == 1 && t == 5);
    /* behind the origin: reported, with a negative t */
    ray_init(&r, v3(0, 0, 0), v3(0, 0, 1));
    CHECK(grid_triangle_test(&r, tri, &t) == 1 && t == -5);
    /* misses */
    ray_init(&r, v3(0, 0, 0), v3_norm(v3(1, 0, -1)));
    CHECK(grid_triangle_test(&r, tri, &t) == 0);
    ray_init(&r, v3(1.5, 1.5, 0), v3(0, 0, -1));
    CHECK(grid_triangle_test(&r, tri, &t) == 0);
    ray_init(&r, v3(0, 0, 0), v3(1, 0, 0));                          /* parallel */
    CHECK(grid_triangle_test(&r, tri, &t) == 0);
    /* through a vertex, through an edge: on the boundary counts */
    {
        static const double at[6][2] = {{0, 0}, {2, 0}, {0, 2}, {1, 0}, {0, 1}, {1, 1}};
        for (k = 0; k < 6; k++) {
            ray_init(&r, v3(at[k][0], at[k][1], 0), v3(0, 0, -1));
            t = 0;
            CHECK(grid_triangle_test(&r, right, &t) == 1 && t == 5);
            ray_init(&r, v3(at[k][0], at[k][1], -9), v3(0, 0, 1));
            t = 0;
            CHECK(grid_triangle_test(&r, right, &t) == 1 && t == 4);
        }
        ray_init(&r, v3(1, -1e-6, 0), v3(0, 0, -1));                 /* just outside */
        CHECK(grid_triangle_test(&r, right, &t) == 0);
        ray_init(&r, v3(1.0000001, 1.0000001, 0), v3(0, 0, -1));
        CHECK(grid_triangle_test(&r, right, &t) == 0);
    }
    /* a zero-area triangle never hits */
    ray_init(&r, v3(0.5, 0, 0), v3(0, 0, -1));
    hits += grid_triangle_test(&r, flat, &t);
    ray_init(&r, v3(1, 0, 0), v3(0, 0, -1));
    hits += grid_triangle_test(&r, flat, &t);
    ray_init(&r, v3(0, 0, 0), v3(0, 0, -1));
    hits += grid_triangle_test(&r, flat, &t);
    ray_init(&r, v3(1, 1, 0), v3(0, 0, -1));
    hits += grid_triangle_test(&r, point, &t);
    ray_init(&r, v3(0, 0, 0), v3(0, 0, -1));
    hits += grid_triangle_test(&r, alongz, &t);
    ray_init(&r, v3(1, -3, -5), v3(0, 1, 0));                        /* in its line */
    hits += grid_triangle_test(&r, flat, &t);
    /* random rays: at the single point of POINT, and near (not exactly on:
     * that is a measure-zero case left to rounding) the segment of FLAT */
    for (k = 0; k < 5000; k++) {
        Vec3 o = v3(range(&st, -3, 3), range(&st, -3, 3), range(&st, -3, 3));
        Vec3 p = v3(range(&st, 0, 2), (k % 2 ? 1 : -1) * range(&st, 1e-4, 1e-2), -5);
        ray_init(&r, o, v3_norm(v3_sub(p, o)));
        hits += grid_triangle_test(&r, flat, &t);
        ray_init(&r, o, v3_norm(v3_sub(v3(1, 1, -5), o)));
        hits += grid_triangle_test(&r, point, &t);
    }
    CHECK(hits == 0);
    /* random rays at random points of a random triangle: a hit, with
     * o + t d on the triangle's plane; both windings agree */
    {
        int nbad = 0;
        for (k = 0; k < 20000; k++) {
            float v[9], w[9];
            Vec3 a, b, c, n, o, p, d;
            double s1 = range(&st, 0.01, 0.98), s2 = range(&st, 0.01, 0.99 - s1), e;
            float t2 = 0;
            int i;
            for (i = 0; i < 9; i++) v[i] = (float)range(&st, -5, 5);
            for (i = 0; i < 3; i++) {
                w[i] = v[i];
                w[3 + i] = v[6 + i];
                w[6 + i] = v[3 + i];
            }
            a = v3(v[0], v[1], v[2]); b = v3(v[3], v[4], v[5]); c = v3(v[6], v[7], v[8]);
            n = v3_cross(v3_sub(b, a), v3_sub(c, a));
            if (v3_len(n) < 1) continue;             /* skip slivers */
            n = v3_norm(n);
            p = v3_add(a, v3_add(v3_scale(v3_sub(b, a), s1), v3_scale(v3_sub(c, a), s2)));
            o = v3(range(&st, -8, 8), range(&st, -8, 8), range(&st, -8, 8));
            d = v3_norm(v3_sub(p, o));
            if (fabs(v3_dot(d, n)) < 0.05) continue;   /* skip grazing angles */
            ray_init(&r, o, d);
            if (!grid_triangle_test(&r, v, &t) || !grid_triangle_test(&r, w, &t2)) {
                nbad++;
                continue;
            }
            e = v3_dot(v3_sub(v3_madd(o, d, t), a), n);
            if (fabs(e) > 1e-4 || fabs(t - t2) > 1e-4 * (1 + fabs(t))) nbad++;
        }
        CHECK(nbad == 0);
    }
}

/* ------------------------------------------------------------------ */
/* watertightness                                                      */

static Vec3 put(Vec3 c, double rad, Vec3 u)
{
    return v3_madd(c, u, rad);
}

/* an octahedron subdivided LEVEL times, its vertices pushed onto the sphere */
static void subdivide(Buf *b, Vec3 c, double rad, Vec3 p, Vec3 q, Vec3 s, int level)
{
    if (level == 0) {
        Vec3 x = put(c, rad, p), y = put(c, rad, q), z = put(c, rad, s);
        bprintf(b, "T (%.17g %.17g %.17g) (%.17g %.17g %.17g) (%.17g %.17g %.17g) 0\n",
                x.x, x.y, x.z, y.x, y.y, y.z, z.x, z.y, z.z);
    } else {
        Vec3 pq = v3_norm(v3_add(p, q)), qs = v3_norm(v3_add(q, s)), sp = v3_norm(v3_add(s, p));
        subdivide(b, c, rad, p, pq, sp, level - 1);
        subdivide(b, c, rad, pq, q, qs, level - 1);
        subdivide(b, c, rad, sp, qs, s, level - 1);
        subdivide(b, c, rad, pq, qs, sp, level - 1);
    }
}

static void sphere_mesh(Buf *b, Vec3 c, double rad, int level)
{
    int sx, sy, sz;
    for (sx = -1; sx <= 1; sx += 2)
        for (sy = -1; sy <= 1; sy += 2)
            for (sz = -1; sz <= 1; sz += 2) {
                Vec3 x = v3(sx, 0, 0), y = v3(0, sy, 0), z = v3(0, 0, sz);
                if (sx * sy * sz > 0) subdivide(b, c, rad, x, y, z, level);
                else subdivide(b, c, rad, x, z, y, level);
            }
}

static void tri_line3(Buf *b, const double *p, const double *q, const double *r)
{
    bprintf(b, "T (%.17g %.17g %.17g) (%.17g %.17g %.17g) (%.17g %.17g %.17g) 0\n",
            p[0], p[1], p[2], q[0], q[1], q[2], r[0], r[1], r[2]);
}

/* a cube [lo, lo + size]^3, each face an N x N grid of squares, 2 triangles each */
static void cube_mesh(Buf *b, double lo, double size, int n)
{
    int axis, side, i, j, k;
    for (axis = 0; axis < 3; axis++)
        for (side = 0; side < 2; side++)
            for (i = 0; i < n; i++)
                for (j = 0; j < n; j++) {
                    double q[4][3], f = lo + side * size;
                    static const int corner[4][2] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
                    for (k = 0; k < 4; k++) {
                        q[k][axis] = f;
                        q[k][(axis + 1) % 3] = lo + size * (i + corner[k][0]) / n;
                        q[k][(axis + 2) % 3] = lo + size * (j + corner[k][1]) / n;
                    }
                    if ((i + j) % 2) {    /* both diagonals occur */
                        tri_line3(b, q[0], q[1], q[2]);
                        tri_line3(b, q[0], q[2], q[3]);
                    } else {
                        tri_line3(b, q[0], q[1], q[3]);
                        tri_line3(b, q[1], q[2], q[3]);
                    }
                }
}

/* the ray from O through P hits the mesh, in both the grid and brute force */
static int hits_mesh(const Grid *g, const Grid *bf, Vec3 o, Vec3 d, int *shown)
{
    Ray r;
    Hit h;
    int a, b;
    ray_init(&r, o, d);
    a = grid_nearest(g, &r, 0, INFINITY, &h);
    b = grid_nearest(bf, &r, 0, INFINITY, &h);
    if (a && b) return 1;
    if ((*shown)++ < 5)
        fprintf(stderr, "  leak: o (%.17g %.17g %.17g) d (%.17g %.17g %.17g) grid %d brute %d\n",
                o.x, o.y, o.z, d.x, d.y, d.z, a, b);
    return 0;
}

static void watertight_sphere(void)
{
    const Vec3 c = v3(0.25, -0.5, 0.75);
    const double rad = 2;
    Buf b = {NULL, 0, 0};
    Scene sc;
    Grid g, bf;
    uint64_t st = 4242;
    uint32_t t;
    int e, k, nmiss = 0, nray = 0, shown = 0;
    bprintf(&b, "G 8 8 0 (0 0 0) (0 0 0)\nM 0 (1 1 1) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)\n"
                "C 0 (0 0 9) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 100\n");
    sphere_mesh(&b, c, rad, 3);
    CHECK(load(&sc, b.s) == 0 && sc.ntri == 512);
    free(b.s);
    CHECK(grid_build(&g, &sc, 0, 1) == 0 && grid_build(&bf, &sc, 1, 1) == 0);
    for (t = 0; t < sc.ntri; t++)
        for (e = 0; e < 3; e++) {
            Vec3 a = tri_vertex(&sc, t, e), z = tri_vertex(&sc, t, (e + 1) % 3);
            for (k = 0; k < 6; k++) {
                /* the vertex, the midpoint, random points of the edge */
                double s = k == 0 ? 0 : k == 1 ? 0.5 : unif(&st);
                Vec3 p = v3_madd(a, v3_sub(z, a), s);
                Vec3 in = v3_madd(c, rand_dir(&st), range(&st, 0, 0.5 * rad));
                Vec3 out = v3_add(v3_madd(c, v3_sub(p, c), 3),
                                  v3_scale(rand_dir(&st), range(&st, 0, 0.2)));
                nmiss += !hits_mesh(&g, &bf, in, v3_norm(v3_sub(p, in)), &shown);
                nmiss += !hits_mesh(&g, &bf, c, v3_norm(v3_sub(p, c)), &shown);
                nmiss += !hits_mesh(&g, &bf, out, v3_norm(v3_sub(p, out)), &shown);
                nray += 3;
            }
        }
    /* the octahedron's own vertices, along the axes, from outside and inside */
    for (k = 0; k < 6; k++) {
        Vec3 ax = v3(k % 3 == 0, k % 3 == 1, k % 3 == 2);
        if (k >= 3) ax = v3_scale(ax, -1);
        nmiss += !hits_mesh(&g, &bf, v3_madd(c, ax, 3 * rad), v3_scale(ax, -1), &shown);
        nmiss += !hits_mesh(&g, &bf, c, ax, &shown);
        nray += 2;
    }
    /* from inside, any direction */
    for (k = 0; k < 5000; k++) {
        Vec3 in = v3_madd(c, rand_dir(&st), range(&st, 0, 0.9 * rad));
        nmiss += !hits_mesh(&g, &bf, in, rand_dir(&st), &shown);
        nray++;
    }
    CHECK(nray > 14000);
    CHECK(nmiss == 0);
    grid_free(&g);
    grid_free(&bf);
    scene_free(&sc);
}

static void watertight_cube(void)
{
    const double lo = -1.25, size = 3.5;   /* grid lines at exact multiples of 0.4375 */
    const int n = 8;
    Buf b = {NULL, 0, 0};
    Scene sc;
    Grid g, bf;
    uint64_t st = 99;
    int i, j, axis, side, nmiss = 0, shown = 0;
    bprintf(&b, "G 8 8 0 (0 0 0) (0 0 0)\nM 0 (1 1 1) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)\n"
                "C 0 (0 0 9) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 100\n");
    cube_mesh(&b, lo, size, n);
    CHECK(load(&sc, b.s) == 0 && sc.ntri == 6 * 64 * 2);
    free(b.s);
    CHECK(grid_build(&g, &sc, 0, 1) == 0 && grid_build(&bf, &sc, 1, 1) == 0);
    /* axis-parallel rays exactly through the grid lines and their crossings
     * (shared edges and vertices, edge functions exactly zero) */
    for (axis = 0; axis < 3; axis++)
        for (side = 0; side < 2; side++)
            for (i = 1; i < n; i++)
                for (j = 0; j <= 2 * n; j++) {
                    double o[3], d[3] = {0, 0, 0}, f = lo + side * size;
                    double x = lo + size * i / n, y = lo + size * j / (2 * n);
                    if (j == 0 || j == 2 * n) continue;
                    d[axis] = side ? 1 : -1;
                    o[(axis + 1) % 3] = x;
                    o[(axis + 2) % 3] = y;
                    o[axis] = lo + size / 2;                        /* inside */
                    nmiss += !hits_mesh(&g, &bf, v3(o[0], o[1], o[2]), v3(d[0], d[1], d[2]), &shown);
                    o[axis] = f + (side ? 4 : -4);                  /* outside */
                    d[axis] = -d[axis];
                    nmiss += !hits_mesh(&g, &bf, v3(o[0], o[1], o[2]), v3(d[0], d[1], d[2]), &shown);
                    /* swap the roles: the line along the other direction */
                    o[(axis + 1) % 3] = y;
                    o[(axis + 2) % 3] = x;
                    nmiss += !hits_mesh(&g, &bf, v3(o[0], o[1], o[2]), v3(d[0], d[1], d[2]), &shown);
                }
    /* oblique rays from inside at random points of every edge, the cube's
     * own edges and corners included */
    for (i = 0; i < (int)sc.ntri; i++)
        for (j = 0; j < 3; j++) {
            Vec3 a = tri_vertex(&sc, (uint32_t)i, j), z = tri_vertex(&sc, (uint32_t)i, (j + 1) % 3);
            Vec3 p = v3_madd(a, v3_sub(z, a), j == 0 ? 0 : unif(&st));
            Vec3 in = v3(range(&st, lo + 0.1, lo + size - 0.1), range(&st, lo + 0.1, lo + size - 0.1),
                         range(&st, lo + 0.1, lo + size - 0.1));
            nmiss += !hits_mesh(&g, &bf, in, v3_norm(v3_sub(p, in)), &shown);
        }
    CHECK(nmiss == 0);
    grid_free(&g);
    grid_free(&bf);
    scene_free(&sc);
}

/* ------------------------------------------------------------------ */
/* grid against brute force                                            */

static void tri_line(Buf *b, Vec3 p, Vec3 q, Vec3 r, int mat)
{
    bprintf(b, "T (%.9g %.9g %.9g) (%.9g %.9g %.9g) (%.9g %.9g %.9g) %d\n",
            p.x, p.y, p.z, q.x, q.y, q.z, r.x, r.y, r.z, mat);
}

/* A random scene of N entries at SCALE (FLAT: every triangle in the plane
 * z = 0): small and large triangles and spheres, interleaved, some written
 * twice (TWIN[p]: the earlier copy of primitive p, or p). Past 1000 entries
 * the primitives are smaller and none large, so that a cloud of many stays
 * a cloud. Returns the number of primitives. */
static uint32_t random_scene(Buf *b, uint64_t *st, double scale, int flat, uint32_t *twin, int n)
{
    const int many = n > 1000;
    const double size = many ? 0.15 : 1;
    uint32_t ntri = 0, nsph = 0, i;
    /* primitive numbers are only known once all triangles are counted:
     * remember (kind, index within kind) of each twin pair */
    uint32_t tw_kind[64], tw_a[64], tw_b[64], ntw = 0;
    int k;
    b->n = 0;
    bprintf(b, "G 8 8 0 (0 0 0) (0 0 0)\nC 0 (0 0 100) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 100\n");
    for (k = 0; k < 4; k++)
        bprintf(b, "M %d (0.1 0.1 0.1) (0.5 0.5 0.5) (0 0 0) 1 (0 0 0) 1 (1 1 1)\n", k);
    for (k = 0; k < n; k++) {
        int kind = (int)(xorshift(st) % 16);
        int dup = ntw < 64 && xorshift(st) % 12 == 0;
        Vec3 c = v3(range(st, -10, 10), range(st, -10, 10), flat ? 0 : range(st, -10, 10));
        if (kind < 10 || (flat && kind < 13) || (many && kind == 10)) {     /* small triangle */
            double s = range(st, 0.2, 2) * size;
            Vec3 p = v3_madd(c, rand_dir(st), s), q = v3_madd(c, rand_dir(st), s);
            Vec3 r = v3_madd(c, rand_dir(st), s);
            if (flat) p.z = q.z = r.z = 0;
            tri_line(b, v3_scale(p, scale), v3_scale(q, scale), v3_scale(r, scale), k % 4);
            if (dup) {
                tri_line(b, v3_scale(p, scale), v3_scale(q, scale), v3_scale(r, scale), (k + 1) % 4);
                tw_kind[ntw] = 0; tw_a[ntw] = ntri; tw_b[ntw] = ntri + 1; ntw++;
                ntri++;
            }
            ntri++;
        } else if (kind == 10) {                          /* large triangle */
            Vec3 p = v3(range(st, -15, 15), range(st, -15, 15), range(st, -15, 15));
            Vec3 q = v3(range(st, -15, 15), range(st, -15, 15), range(st, -15, 15));
            Vec3 r = v3(range(st, -15, 15), range(st, -15, 15), range(st, -15, 15));
            if (flat) p.z = q.z = r.z = 0;
            tri_line(b, v3_scale(p, scale), v3_scale(q, scale), v3_scale(r, scale), k % 4);
            ntri++;
        } else {                                          /* sphere */
            double rad = kind == 15 && !many && xorshift(st) % 4 == 0 ? range(st, 3, 8)
                                                                      : range(st, 0.05, 1) * size;
            int n2 = dup ? 2 : 1, m;
            for (m = 0; m < n2; m++)
                bprintf(b, "S (%.9g %.9g %.9g) %.9g %d\n", c.x * scale, c.y * scale, c.z * scale,
                        rad * scale, (k + m) % 4);
            if (dup) {
                tw_kind[ntw] = 1; tw_a[ntw] = nsph; tw_b[ntw] = nsph + 1; ntw++;
            }
            nsph += (uint32_t)n2;
        }
    }
    for (i = 0; i < ntri + nsph; i++) twin[i] = i;
    for (i = 0; i < ntw; i++) {
        uint32_t off = tw_kind[i] ? ntri : 0;
        twin[off + tw_b[i]] = off + tw_a[i];
    }
    return ntri + nsph;
}

/* a random point of primitive P */
static Vec3 point_on(const Scene *sc, uint32_t p, uint64_t *st)
{
    if (p < sc->ntri) {
        Vec3 a = tri_vertex(sc, p, 0), b = tri_vertex(sc, p, 1), c = tri_vertex(sc, p, 2);
        double s = unif(st), t = unif(st);
        if (s + t > 1) {
            s = 1 - s;
            t = 1 - t;
        }
        return v3_add(a, v3_add(v3_scale(v3_sub(b, a), s), v3_scale(v3_sub(c, a), t)));
    }
    p -= sc->ntri;
    return v3_madd(v3(sc->sph_x[p], sc->sph_y[p], sc->sph_z[p]), rand_dir(st), sc->sph_r[p]);
}

/* G's bit per cell is set exactly where the cell holds primitives, and
 * the bits past the last cell are clear */
static int occupied_ok(const Grid *g)
{
    size_t c, words = (g->ncells + 63) / 64;
    for (c = 0; c < words * 64; c++) {
        int bit = (int)(g->occupied[c / 64] >> (c % 64) & 1);
        int full = c < g->ncells && g->cell_start[c] != g->cell_start[c + 1];
        if (bit != full) return 0;
    }
    return 1;
}

/* The polygon P of N points (at most 12) cut to its part with coordinate
 * K at most (SIDE 1) or at least (SIDE 0) B, in place (Sutherland and
 * Hodgman, 1974). Returns the points left. */
static int cut(double p[12][3], int n, int k, double b, int side)
{
    double q[12][3];
    int i, m = 0, j;
    for (i = 0; i < n; i++) {
        const double *a = p[i], *c = p[(i + 1) % n];
        int ina = side ? a[k] <= b : a[k] >= b, inc = side ? c[k] <= b : c[k] >= b;
        if (ina && m < 12) {
            for (j = 0; j < 3; j++) q[m][j] = a[j];
            m++;
        }
        if (ina != inc && m < 12) {
            double t = (b - a[k]) / (c[k] - a[k]);
            for (j = 0; j < 3; j++) q[m][j] = a[j] + t * (c[j] - a[j]);
            q[m][k] = b;
            m++;
        }
    }
    memcpy(p, q, sizeof q);
    return m;
}

/* triangle V meets the box [lo - e, hi + e] */
static int meets(const float *v, const double lo[3], const double hi[3], double e)
{
    double p[12][3];
    int n = 3, i, k;
    for (i = 0; i < 3; i++)
        for (k = 0; k < 3; k++) p[i][k] = v[3 * i + k];
    for (k = 0; k < 3 && n > 0; k++) {
        n = cut(p, n, k, lo[k] - e, 0);
        if (n > 0) n = cut(p, n, k, hi[k] + e, 1);
    }
    return n > 0;
}

/* primitive P is in cell C's list */
static int in_cell(const Grid *g, size_t c, uint32_t p)
{
    uint32_t i;
    for (i = g->cell_start[c]; i < g->cell_start[c + 1]; i++)
        if (g->cell_prims[i] == p) return 1;
    return 0;
}

/* Every triangle is in every cell it meets, on every level: the top level's
 * cells for all triangles, a sub-grid's for those of its top cell. Cells are
 * taken larger by the grid's margin (grid_impl.h: margin_of), as
 * far as a walk needs them. *REFS: the references of triangles; *MET: the pairs of a
 * cell and a triangle that meets it. */
static int cells_ok(const Grid *g, size_t *refs, size_t *met)
{
    const double e = margin_of(g);
    const size_t ntop = (size_t)g->top.n[0] * g->top.n[1] * g->top.n[2];
    size_t c, s;
    uint32_t p;
    int bad = 0;
    *refs = *met = 0;
    for (c = 0; c < g->ncells; c++)
        for (p = g->cell_start[c]; p < g->cell_start[c + 1]; p++) *refs += g->cell_prims[p] < g->ntri;
    for (s = 0; s <= g->nsub; s++) {
        /* level s: the top (0), or sub-grid s - 1, whose top cell is tc */
        const GridLevel *lv = s == 0 ? &g->top : &g->sub[s - 1];
        size_t tc = 0;
        int x, y, z, k;
        if (s > 0)
            while (tc < ntop && g->cell_sub[tc] != (int32_t)(s - 1)) tc++;
        for (z = 0; z < lv->n[2]; z++)
            for (y = 0; y < lv->n[1]; y++)
                for (x = 0; x < lv->n[0]; x++) {
                    const int i[3] = {x, y, z};
                    const size_t cell = lv->cell0 + ((size_t)z * lv->n[1] + y) * lv->n[0] + x;
                    double lo[3], hi[3];
                    for (k = 0; k < 3; k++) {
                        lo[k] = lv->lo[k] + i[k] * lv->cell[k];
                        hi[k] = lo[k] + lv->cell[k];
                    }
                    for (p = 0; p < g->ntri; p++) {
                        if (s > 0 && !in_cell(g, tc, p)) continue;
                        if (!meets(g->tri_v + 9 * (size_t)p, lo, hi, e)) continue;
                        (*met)++;
                        if (!in_cell(g, cell, p)) bad++;
                    }
                }
    }
    return bad == 0;
}

/* A large slanted triangle among small spheres goes into the cells it
 * meets, not into all those of its bounds, which are all of them */
static void test_cells(void)
{
    Buf b = {NULL, 0, 0};
    Scene sc;
    Grid g;
    uint64_t st = 11;
    size_t refs, met, c, big = 0;
    int k;
    bprintf(&b, "G 8 8 0 (0 0 0) (0 0 0)\nC 0 (0 0 100) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 100\n"
                "M 0 (0.1 0.1 0.1) (0.5 0.5 0.5) (0 0 0) 1 (0 0 0) 1 (1 1 1)\n"
                "T (-10 -10 -10) (10 -10 10) (0 10 -3) 0\n");
    for (k = 0; k < 2000; k++)
        bprintf(&b, "S (%.9g %.9g %.9g) 0.1 0\n", range(&st, -10, 10), range(&st, -10, 10),
                range(&st, -10, 10));
    CHECK(load(&sc, b.s) == 0 && grid_build(&g, &sc, 0, 1) == 0);
    CHECK(g.id == NULL && g.nsub == 0 && g.ncells > 500);
    for (c = 0; c < g.ncells; c++) big += in_cell(&g, c, 0);
    CHECK(cells_ok(&g, &refs, &met) && refs == big);
    CHECK(big > 0 && big < g.ncells / 3);
    grid_free(&g);
    scene_free(&sc);
    /* A sliver whose edge from A to -A spans binades: the normal, rounded,
     * is not square to its edges, and the three vertices project apart. */
    b.n = 0;
    bprintf(&b, "G 8 8 0 (0 0 0) (0 0 0)\nC 0 (0 0 100) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 100\n"
                "M 0 (0.1 0.1 0.1) (0.5 0.5 0.5) (0 0 0) 1 (0 0 0) 1 (1 1 1)\n"
                "T (-0.150083736 -0.0264989715 -0.0567512363) (0.150083736 0.0264989715 "
                "0.0567512363) (3.31990862e-18 5.67953748e-18 -7.66644692e-19) 0\n");
    for (k = 0; k < 2000; k++)
        bprintf(&b, "S (%.9g %.9g %.9g) 0.0001 0\n", range(&st, -0.2, 0.2), range(&st, -0.05, 0.05),
                range(&st, -0.08, 0.08));
    CHECK(load(&sc, b.s) == 0 && sc.ntri == 1 && grid_build(&g, &sc, 0, 1) == 0);
    free(b.s);
    CHECK(g.ncells > 500 && cells_ok(&g, &refs, &met) && met > 2);
    grid_free(&g);
    scene_free(&sc);
}

/* N entries (see random_scene), NRAYS rays; THREADS for the build */
/* FAR: 0, or the rays start FAR times the scene's half-width (15) away (a
 * distant camera) and most aim at it */
static void grid_vs_brute_one(double scale, int flat, uint64_t seed, int n, int nrays, int threads,
                              double far)
{
    Buf b = {NULL, 0, 0};
    Scene sc;
    Grid g, bf;
    uint64_t st = seed;
    uint32_t *twin = malloc(2 * (size_t)n * sizeof *twin), nprim, hint;
    int k, nbad = 0, nany = 0, nlater = 0, nhit = 0, shown = 0, naimed = 0, nlost = 0;
    if (twin == NULL) {
        CHECK(!"memory for the twins");
        return;
    }
    nprim = random_scene(&b, &st, scale, flat, twin, n);
    CHECK(load(&sc, b.s) == 0 && sc.ntri + sc.nsph == nprim);
    free(b.s);
    if (sc.ntri + sc.nsph != nprim) {
        scene_free(&sc);
        free(twin);
        return;
    }
    CHECK(grid_build(&g, &sc, 0, threads) == 0 && grid_build(&bf, &sc, 1, 1) == 0);
    CHECK(occupied_ok(&g));
    if (n <= 1000) {
        size_t refs, met;
        CHECK(cells_ok(&g, &refs, &met));
        CHECK(met > 0 && met <= refs);
    }
    CHECK(g.ncells > 1);
    /* a cloud this big is numbered in an order of the grid's own */
    CHECK(n > 65536 ? g.id != NULL : g.id == NULL);
    hint = UINT32_MAX;
    for (k = 0; k < nrays; k++) {
        Vec3 o, d;
        double tmin = 0, tmax = INFINITY;
        Hit hg, hb;
        Ray r;
        int fg, fb, ag, ab, ah, mode = k % 8, aimed = 0;
        if (far > 0) o = v3_scale(rand_dir(&st), far * 15);
        else if (k % 2) o = v3(range(&st, -12, 12), range(&st, -12, 12), range(&st, -12, 12));
        else do {
            o = v3(range(&st, -40, 40), range(&st, -40, 40), range(&st, -40, 40));
        } while (v3_maxabs(o) < 16);
        o = v3_scale(o, scale);
        if (mode < 4 || (far > 0 && mode < 7)) {   /* at a point of a primitive */
            aimed = 1;
            d = v3_sub(point_on(&sc, (uint32_t)(xorshift(&st) % nprim), &st), o);
            if (v3_maxabs(d) == 0) d = v3(1, 0, 0);
            d = v3_norm(d);
        } else if (mode < 6) {
            d = rand_dir(&st);
        } else {                         /* along an axis, or in a coordinate plane */
            int a = (int)(xorshift(&st) % 3);
            d = rand_dir(&st);
            if (mode == 6) d = v3(a == 0 ? (d.x < 0 ? -1 : 1) : 0, a == 1 ? (d.y < 0 ? -1 : 1) : 0,
                                  a == 2 ? (d.z < 0 ? -1 : 1) : 0);
            else d = v3_norm(v3(a == 0 ? 0 : d.x, a == 1 ? 0 : d.y, a == 2 ? 0 : d.z));
        }
        if (xorshift(&st) % 2) tmin = (far > 0 ? v3_len(o) : 0) + range(&st, far > 0 ? -20 : 0, 20) * scale;
        if (xorshift(&st) % 2) tmax = tmin + range(&st, 0, 40) * scale;
        ray_init(&r, o, d);
        hg.t = hb.t = -1;
        hg.prim = hb.prim = UINT32_MAX;
        fg = grid_nearest(&g, &r, tmin, tmax, &hg);
        fb = grid_nearest(&bf, &r, tmin, tmax, &hb);
        ag = grid_any(&g, &r, tmin, tmax);
        ab = grid_any(&bf, &r, tmin, tmax);
        /* a hint, kept from the last query or drawn (not always a primitive), never
         * changes the answer; after a block it names a primitive, after none it
         * names none */
        if (xorshift(&st) % 4 == 0) hint = (uint32_t)(xorshift(&st) % (nprim + 2));
        ah = grid_any_hint(&g, &r, tmin, tmax, &hint);
        if (ah != ab || (ah && hint >= nprim) || (!ah && hint != UINT32_MAX)) nany++;
        if (fg != fb || (fb && (hg.prim != hb.prim || hg.t != hb.t))) {
            nbad++;
            if (shown++ < 5)
                fprintf(stderr, "  grid %d %u %.17g, brute %d %u %.17g: o (%.17g %.17g %.17g) "
                        "d (%.17g %.17g %.17g) t (%.17g %.17g)\n", fg, hg.prim, hg.t, fb, hb.prim,
                        hb.t, o.x, o.y, o.z, d.x, d.y, d.z, tmin, tmax);
        }
        if (ag != ab || ab != fb) nany++;
        if (aimed && tmin == 0 && tmax == INFINITY) {
            naimed++;
            nlost += !fb;
        }
        if (fb) {
            double th = hb.t;
            nhit++;
            if (!(th > tmin && th < tmax)) nbad++;
            if (twin[hb.prim] != hb.prim) nlater++;     /* the later copy won a tie */
            /* the open interval up to the hit holds nothing; past it, both
             * find the same next surface (a clipped primary ray's re-cast) */
            if (grid_nearest(&g, &r, tmin, th, &hg) || grid_nearest(&bf, &r, tmin, th, &hb) ||
                grid_any(&g, &r, tmin, th) || grid_any(&bf, &r, tmin, th))
                nbad++;
            fg = grid_nearest(&g, &r, th, INFINITY, &hg);
            fb = grid_nearest(&bf, &r, th, INFINITY, &hb);
            if (fg != fb || (fb && (hg.prim != hb.prim || hg.t != hb.t || !(hb.t > th)))) nbad++;
            if (grid_any(&g, &r, th, INFINITY) != fb || grid_any(&bf, &r, th, INFINITY) != fb) nany++;
        }
    }
    CHECK(nbad == 0);
    CHECK(nany == 0);
    CHECK(nlater == 0);
    CHECK(nhit > nrays / 4);
    /* a ray aimed at a point of a primitive, its range open, hits, but for
     * a few float misses of slivers seen edge-on (brute force's too) */
    CHECK(naimed > nrays / 20 && nlost * 50 <= naimed);
    grid_free(&g);
    grid_free(&bf);
    scene_free(&sc);
    free(twin);
}

static void test_grid_vs_brute(void)
{
    grid_vs_brute_one(1, 0, 1, 400, 4000, 1, 0);
    grid_vs_brute_one(1, 0, 2, 400, 4000, 1, 0);
    grid_vs_brute_one(0.001, 0, 3, 400, 4000, 1, 0);
    grid_vs_brute_one(1, 1, 4, 400, 4000, 1, 0);    /* flat: one cell thick */
    grid_vs_brute_one(1e13, 0, 5, 400, 4000, 1, 0); /* beyond the float range */
    grid_vs_brute_one(1e-14, 0, 6, 400, 4000, 1, 0);    /* below it */
    /* a cloud of 70000: its own order, built on 1 and 3 threads */
    grid_vs_brute_one(1, 0, 7, 70000, 300, 1, 0);
    grid_vs_brute_one(1, 0, 8, 70000, 300, 3, 0);
    /* distant cameras: 30, 1e4 and 1e6 half-widths away (the first beyond
     * GRID_FAR times the largest coordinate, 16 * 10.3) */
    grid_vs_brute_one(1, 0, 9, 3000, 3000, 1, 30);
    grid_vs_brute_one(1, 0, 10, 3000, 3000, 1, 1e4);
    grid_vs_brute_one(1, 0, 11, 3000, 3000, 1, 1e6);
    grid_vs_brute_one(1e6, 0, 12, 3000, 3000, 1, 1e6);    /* and beyond the float range */
}

/* the grid and brute force answer the ray from O along D over (0, TMAX)
 * alike, nearest and any hit; 1 if so (and *HITS counts a hit) */
static int same_answers(const Grid *g, const Grid *bf, Vec3 o, Vec3 d, double tmax, int *hits)
{
    Ray r;
    Hit hg, hb;
    int fg, fb;
    ray_init(&r, o, d);
    fg = grid_nearest(g, &r, 0, tmax, &hg);
    fb = grid_nearest(bf, &r, 0, tmax, &hb);
    *hits += fb;
    if (fg != fb || (fb && (hg.prim != hb.prim || hg.t != hb.t))) return 0;
    return grid_any(g, &r, 0, tmax) == fb && grid_any(bf, &r, 0, tmax) == fb;
}

/* B holds a scene of one camera and a floor of 40 x 40 squares, 2
 * triangles each, over [-10, 10]^2 at y = 0 */
static void floor_scene(Buf *b)
{
    int i, j;
    b->n = 0;
    bprintf(b, "G 8 8 0 (0 0 0) (0 0 0)\nM 0 (1 1 1) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)\n"
               "C 0 (0 5 9) (0 -5 -9) (0 1 0) -1 1 -1 1 1 0 100\n");
    for (i = 0; i < 40; i++)
        for (j = 0; j < 40; j++) {
            double x0 = -10 + 0.5 * i, z0 = -10 + 0.5 * j, x1 = x0 + 0.5, z1 = z0 + 0.5;
            bprintf(b, "T (%g 0 %g) (%g 0 %g) (%g 0 %g) 0\nT (%g 0 %g) (%g 0 %g) (%g 0 %g) 0\n",
                    x0, z0, x0, z1, x1, z1, x0, z0, x1, z1, x1, z0);
        }
}

/* A floor of 3,200 triangles under a meshed sphere and a cube, in a box
 * seven times wider than it is high: the top level of its surface grid
 * has thinner layers than cubic cells would give (thin_axes), and the
 * grid still answers as brute force does, for rays down to the floor and
 * the objects and for rays from the floor up to lights. */
static void flat_box(void)
{
    Buf b = {NULL, 0, 0};
    Scene sc;
    Grid g, bf;
    uint64_t st = 777;
    int i, nbad = 0, hits = 0, lit = 0;
    floor_scene(&b);
    sphere_mesh(&b, v3(-3, 1.5, 2), 1.5, 3);
    cube_mesh(&b, 0.5, 2.5, 4);
    CHECK(load(&sc, b.s) == 0 && sc.ntri == 3200 + 512 + 6 * 16 * 2);
    CHECK(grid_build(&g, &sc, 0, 1) == 0 && grid_build(&bf, &sc, 1, 1) == 0);
    /* 20 x 3 x 20 units: cubic cells would give the vertical a third of
     * the others' depth in cells; it has several layers, each thinner */
    CHECK(g.top.n[1] > 1 && 2 * g.top.cell[1] < g.top.cell[0] && 2 * g.top.cell[1] < g.top.cell[2]);
    for (i = 0; i < 20000; i++) {
        /* from above to a random point of a random primitive */
        Vec3 o = v3(range(&st, -12, 12), range(&st, 0.5, 8), range(&st, -12, 12));
        Vec3 p = point_on(&sc, (uint32_t)(xorshift(&st) % sc.ntri), &st);
        Vec3 f = v3(range(&st, -10, 10), 1e-4, range(&st, -10, 10));
        Vec3 light = v3(range(&st, -10, 10), range(&st, 3, 6), range(&st, -10, 10));
        Vec3 sv = v3_sub(light, f);
        int before;
        nbad += !same_answers(&g, &bf, o, v3_norm(v3_sub(p, o)), INFINITY, &hits);
        /* a shadow ray from just above the floor to a light */
        before = hits;
        nbad += !same_answers(&g, &bf, f, v3_norm(sv), v3_len(sv), &hits);
        lit += hits == before;
    }
    CHECK(nbad == 0);
    CHECK(hits > 20000 && lit > 2000 && lit < 19000);
    grid_free(&g);
    grid_free(&bf);
    scene_free(&sc);
    /* the same floor under 300 wall triangles as high as the box: thinner layers
     * would put every wall in more of them, and the cells stay as cubic as
     * they were */
    floor_scene(&b);
    for (i = 0; i < 150; i++) {
        double x = range(&st, -9, 9), z = range(&st, -9, 9), w = range(&st, 0.05, 0.2);
        bprintf(&b, "T (%g 0 %g) (%g 0 %g) (%g 3 %g) 0\nT (%g 0 %g) (%g 3 %g) (%g 3 %g) 0\n",
                x, z, x + w, z, x + w, z, x, z, x + w, z, x, z);
    }
    CHECK(load(&sc, b.s) == 0 && sc.ntri == 3500);
    free(b.s);
    CHECK(grid_build(&g, &sc, 0, 1) == 0);
    CHECK(!(2 * g.top.cell[1] < g.top.cell[0]));
    grid_free(&g);
    scene_free(&sc);
}

/* A fan of triangles sharing the vertex P, the corner of their bounds, so
 * that P is the corner of a sub-grid's box: rays through P that enter the
 * box through one face there and leave it through another touch the box
 * at P alone, where the clip to the box (widened by the margin) must still
 * keep them (grid_build.c: sub_level). They get brute force's answers. */
static void load_grids(Buf *b, Scene *sc, Grid *g, Grid *bf);

static void subgrid_corner(void)
{
    Buf b = {NULL, 0, 0};
    Scene sc;
    Grid g, bf;
    uint64_t st = 4711;
    const Vec3 p = v3(0.3125, -0.1875, 0.4375);
    int i, nbad = 0, hits = 0;
    bprintf(&b, "G 8 8 0 (0 0 0) (0 0 0)\nM 0 (1 1 1) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)\n"
                "C 0 (0 0 9) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 100\n");
    for (i = 0; i < 200; i++) {
        const Vec3 q = v3_add(p, v3(range(&st, 0.01, 0.5), range(&st, 0, 0.5), range(&st, 0, 0.5)));
        const Vec3 r = v3_add(p, v3(range(&st, 0, 0.5), range(&st, 0.01, 0.5), range(&st, 0, 0.5)));
        tri_line(&b, p, q, r, 0);
    }
    load_grids(&b, &sc, &g, &bf);
    CHECK(g.nsub > 0);
    for (i = 0; i < 20000; i++) {
        /* in through the face x = p.x, out through y = p.y, at P */
        const Vec3 d = v3_norm(v3(range(&st, 0.05, 1), -range(&st, 0.05, 1), range(&st, -1, 1)));
        const Vec3 o = v3_madd(p, d, -range(&st, 0.5, 3));
        nbad += !same_answers(&g, &bf, o, v3_norm(v3_sub(p, o)), INFINITY, &hits);
    }
    CHECK(nbad == 0);
    CHECK(hits > 1000);
    grid_free(&g);
    grid_free(&bf);
    scene_free(&sc);
}

/* B's scene in *SC (B's text freed), its grid *G and a brute-force one *BF */
static void load_grids(Buf *b, Scene *sc, Grid *g, Grid *bf)
{
    CHECK(load(sc, b->s) == 0);
    free(b->s);
    CHECK(grid_build(g, sc, 0, 1) == 0 && grid_build(bf, sc, 1, 1) == 0);
}

/* a floor, a sphere and a cube of triangles: *SC, its grid *G (over
 * surfaces, with sub-grids) and a brute-force one *BF */
static void bundle_scene(Scene *sc, Grid *g, Grid *bf)
{
    Buf b = {NULL, 0, 0};
    floor_scene(&b);
    sphere_mesh(&b, v3(-3, 1.5, 2), 1.5, 3);
    cube_mesh(&b, 0.5, 2.5, 4);
    load_grids(&b, sc, g, bf);
    CHECK(g->surfaces && g->nsub > 0);
}

/* sub-grids of G one cell thick on axis y, over the floor: a bundle
 * meets one cell of them across y, so bundles up to GRID_BUNDLE_SLAB
 * cells wide across the other axis cross them as one (grid_bundle.c:
 * bundle_narrow) */
static uint32_t thin_subgrids(const Grid *g)
{
    uint32_t i, n = 0;
    for (i = 0; i < g->nsub; i++) n += g->sub[i].n[1] == 1;
    return n;
}

/* Bundles of shadow rays (grid_any_bundle) answer each of their rays as
 * grid_any does on brute force: from patches of flat_box's floor, sphere
 * and cube, narrow and wide, to lights above, low beside, under the
 * floor, among the objects and far away; some rays aimed off their light,
 * and hints none, wrong and kept. Most go as bundles, through the floor's
 * thin sub-grids too. */
static void test_bundles(void)
{
    static const double spreads[3] = {0.002, 0.05, 0.6};
    Scene sc;
    Grid g, bf;
    uint64_t st = 4242;
    uint32_t hint = UINT32_MAX;
    int i, k, nbad = 0, nhint = 0, nbundled = 0, nblocked = 0, nfree = 0, nrays = 0;
    bundle_scene(&sc, &g, &bf);
    CHECK(thin_subgrids(&g) > 0);
    for (i = 0; i < 6000; i++) {
        Ray r[GRID_BUNDLE_MAX];
        double tmax[GRID_BUNDLE_MAX];
        unsigned char blocked[GRID_BUNDLE_MAX];
        const int n = 2 + (int)(xorshift(&st) % (GRID_BUNDLE_MAX - 1));
        const double spread = spreads[i % 3];
        const Vec3 c = point_on(&sc, (uint32_t)(xorshift(&st) % sc.ntri), &st);
        Vec3 apex;
        int any = 0;
        switch (i % 5) {
        case 0: apex = v3(range(&st, -10, 10), range(&st, 3, 8), range(&st, -10, 10)); break;
        case 1: apex = v3(range(&st, 11, 14), range(&st, 0.2, 1), range(&st, -10, 10)); break;
        case 2: apex = v3(range(&st, -10, 10), range(&st, -3, -0.5), range(&st, -10, 10)); break;
        case 3: apex = v3(range(&st, -5, 4), range(&st, 0.5, 3), range(&st, -1, 4)); break;
        default: apex = v3(range(&st, -1000, 1000), 1000, range(&st, -1000, 1000)); break;
        }
        if (i % 4 == 0) hint = UINT32_MAX;
        else if (i % 4 == 1) hint = (uint32_t)(xorshift(&st) % g.nprim);
        for (k = 0; k < n; k++) {
            Vec3 o = v3_add(c, v3(range(&st, -spread, spread), range(&st, 0, spread / 4),
                                  range(&st, -spread, spread)));
            Vec3 aim = i % 7 == 0 && k == 0 ? v3_add(apex, v3(0.3, -0.2, 0.1)) : apex;
            ray_init(&r[k], o, v3_norm(v3_sub(aim, o)));
            tmax[k] = v3_len(v3_sub(apex, o)) * (1 - 1.0 / 8388608.0);
        }
        nbundled += grid_any_bundle(&g, r, tmax, n, apex, &hint, blocked);
        for (k = 0; k < n; k++) {
            const int want = grid_any(&bf, &r[k], 0, tmax[k]);
            nbad += blocked[k] != want;
            nblocked += want;
            nfree += !want;
            any |= want;
            nrays++;
        }
        /* the hint: a primitive when some ray was blocked, none when none */
        nhint += (hint < g.nprim) != any;
    }
    CHECK(nbad == 0 && nhint == 0);
    CHECK(nbundled > 3000 && nblocked > nrays / 10 && nfree > nrays / 10);
    grid_free(&g);
    grid_free(&bf);
    scene_free(&sc);
}

/* The sheets of a surface grid's cells (grid_build.c: build_sheets), over a
 * floor and a sphere of 32768 triangles (its sub-grids get sheets): they
 * hold every vertex of every triangle of their cells, most are thin, and
 * the walks that pass cells by them still give brute force's answers, to
 * rays from near the sphere, grazing it or not, nearest and any. */
static void test_sheets(void)
{
    Buf b = {NULL, 0, 0};
    Scene sc;
    Grid g, bf;
    uint64_t st = 99;
    size_t c, nthin = 0, nfull = 0, nbad = 0;
    int i, nwrong = 0, nhit = 0;
    floor_scene(&b);
    sphere_mesh(&b, v3(0, 1.5, 0), 1.5, 6);
    load_grids(&b, &sc, &g, &bf);
    CHECK(g.surfaces && g.sheet != NULL);
    for (c = 0; g.sheet != NULL && c < g.ncells; c++) {
        const float *s = g.sheet + 5 * c;
        uint32_t k;
        if (s[0] == 0 && s[1] == 0 && s[2] == 0) continue;     /* none */
        for (k = g.cell_start[c]; k < g.cell_start[c + 1]; k++) {
            const float *v = g.tri_v + 9 * (size_t)g.cell_prims[k];
            int j;
            for (j = 0; j < 3; j++) {
                const double d = (double)s[0] * v[3 * j] + (double)s[1] * v[3 * j + 1] +
                                 (double)s[2] * v[3 * j + 2];
                nbad += !(d >= s[3] && d <= s[4]);
            }
        }
        nthin += s[4] - s[3] < 0.01;
        nfull++;
    }
    CHECK(nbad == 0);
    CHECK(nfull > 1000 && nthin > nfull / 2);
    for (i = 0; i < 3000; i++) {
        const Vec3 p = point_on(&sc, (uint32_t)(xorshift(&st) % sc.ntri), &st);
        const Vec3 o = v3_add(p, v3(range(&st, -0.01, 0.01), range(&st, -0.01, 0.01), range(&st, -0.01, 0.01)));
        Vec3 d = v3_norm(v3(range(&st, -1, 1), range(&st, -1, 1), range(&st, -1, 1)));
        Ray r;
        Hit hg, hb;
        int fg, fb;
        /* every other ray nearly along the surface: across the direction to the centre */
        if (i % 2) d = v3_norm(v3_sub(d, v3_scale(v3_norm(v3_sub(o, v3(0, 1.5, 0))),
                                                  v3_dot(d, v3_norm(v3_sub(o, v3(0, 1.5, 0)))) * 0.99)));
        ray_init(&r, o, d);
        fg = grid_nearest(&g, &r, 1e-6, 1e9, &hg);
        fb = grid_nearest(&bf, &r, 1e-6, 1e9, &hb);
        nwrong += fg != fb || (fg && (hg.t != hb.t || hg.prim != hb.prim));
        nwrong += grid_any(&g, &r, 1e-6, 1e9) != grid_any(&bf, &r, 1e-6, 1e9);
        nhit += fb;
    }
    CHECK(nwrong == 0 && nhit > 1000);
    grid_free(&g);
    grid_free(&bf);
    scene_free(&sc);
}

/* Rays from one point, as a tile's primary rays: where grid_empty_start
 * lets their walks start, nothing lies before (brute force finds no hit
 * there), and the nearest hit found from there is brute force's. */
static void test_empty_start(void)
{
    static const double spreads[3] = {0.001, 0.02, 0.3};
    Scene sc;
    Grid g, bf;
    uint64_t st = 777;
    int i, k, nbad = 0, nbefore = 0, nskip = 0, nhit = 0, nrays = 0;
    bundle_scene(&sc, &g, &bf);
    for (i = 0; i < 3000; i++) {
        Ray r[GRID_BUNDLE_MAX];
        double tstart[GRID_BUNDLE_MAX];
        const int n = 1 + (int)(xorshift(&st) % GRID_BUNDLE_MAX);
        const double spread = spreads[i % 3];
        Vec3 eye, aim;
        switch (i % 4) {
        case 0: eye = v3(range(&st, -12, 12), range(&st, 0.1, 6), range(&st, -12, 12)); break;
        case 1: eye = v3(range(&st, -30, 30), range(&st, 10, 30), range(&st, -30, 30)); break;
        case 2: eye = v3(range(&st, -4, 4), range(&st, 0.05, 0.3), 14); break;
        default: eye = v3(range(&st, -5, 4), range(&st, 0.5, 3), range(&st, -1, 4)); break;
        }
        aim = point_on(&sc, (uint32_t)(xorshift(&st) % sc.ntri), &st);
        for (k = 0; k < n; k++) {
            Vec3 t = v3_add(aim, v3(range(&st, -spread, spread), range(&st, -spread, spread),
                                    range(&st, -spread, spread)));
            ray_init(&r[k], eye, v3_norm(v3_sub(t, eye)));
        }
        grid_empty_start(&g, r, n, tstart);
        for (k = 0; k < n; k++) {
            Hit hg, hb;
            const int fg = grid_nearest_from(&g, &r[k], 0, INFINITY, tstart[k], &hg);
            const int fb = grid_nearest(&bf, &r[k], 0, INFINITY, &hb);
            nbad += fg != fb || (fb && (hg.t != hb.t || hg.prim != hb.prim));
            nbefore += fb && hb.t < tstart[k];
            nskip += tstart[k] > 0;
            nhit += fb && tstart[k] > 0;
            nrays++;
        }
    }
    CHECK(nbad == 0 && nbefore == 0);
    CHECK(nskip > nrays / 4 && nhit > nrays / 8);
    grid_free(&g);
    grid_free(&bf);
    scene_free(&sc);
}

/* A floor far wider than the meshed sphere and the sphere on it: past
 * the floor's layer, the top level's occupied cells lie in the objects'
 * box, and a walk ends where its ray leaves that box (layer_cut). Rays
 * from the floor up (most of them miss the box), from above down, from
 * under the floor, level with the objects and from among them get brute
 * force's answers, nearest and any. A floor under objects spread over it
 * gets no layer boxes. */
static void test_layers(void)
{
    Buf b = {NULL, 0, 0};
    Scene sc;
    Grid g, bf;
    uint64_t st = 31337;
    int i, nbad = 0, hits = 0, up = 0, uphits = 0;
    floor_scene(&b);
    sphere_mesh(&b, v3(0, 1, 0), 0.8, 3);
    bprintf(&b, "S (1.2 0.35 0.4) 0.35 0\n");
    CHECK(load(&sc, b.s) == 0);
    CHECK(grid_build(&g, &sc, 0, 1) == 0 && grid_build(&bf, &sc, 1, 1) == 0);
    CHECK(g.surfaces && g.layer_box != NULL && g.layer_axis == 1);
    for (i = 0; i < 40000; i++) {
        const uint32_t nprim = sc.ntri + sc.nsph, nfloor = 3200;
        /* a point of an object, or of anything */
        const uint32_t pick = i % 3 ? nfloor + (uint32_t)(xorshift(&st) % (nprim - nfloor))
                                    : (uint32_t)(xorshift(&st) % nprim);
        Vec3 o, d, p = point_on(&sc, pick, &st);
        int before = hits;
        switch (i % 5) {
        case 0:     /* from just above the floor, up: to an object, or anywhere */
            o = v3(range(&st, -10, 10), range(&st, 1e-5, 0.01), range(&st, -10, 10));
            d = i % 2 ? v3_norm(v3_sub(p, o)) : rand_dir(&st);
            if (d.y < 0) d.y = -d.y;
            break;
        case 1:     /* from above, down to a point of a primitive */
            o = v3(range(&st, -12, 12), range(&st, 0.5, 8), range(&st, -12, 12));
            d = v3_norm(v3_sub(p, o));
            break;
        case 2:     /* from under the floor, up */
            o = v3(range(&st, -10, 10), range(&st, -3, -0.01), range(&st, -10, 10));
            d = v3_norm(v3_sub(p, o));
            break;
        case 3:     /* level with the objects */
            o = v3(range(&st, -12, 12), range(&st, 0.02, 1.9), range(&st, -12, 12));
            d = v3_norm(v3(range(&st, -1, 1), range(&st, -0.05, 0.05), range(&st, -1, 1)));
            break;
        default:    /* from among the objects, any way */
            o = v3(range(&st, -1.5, 1.5), range(&st, 0.01, 2), range(&st, -1.5, 1.5));
            d = rand_dir(&st);
            break;
        }
        nbad += !same_answers(&g, &bf, o, d, INFINITY, &hits);
        if (i % 5 == 0) {
            up++;
            uphits += hits > before;
        }
    }
    CHECK(nbad == 0);
    CHECK(hits > 20000 && uphits > up / 4 && uphits < up - up / 4);
    grid_free(&g);
    grid_free(&bf);
    scene_free(&sc);
    /* the floor under nine meshed spheres spread over it: their box is
     * most of the floor's */
    floor_scene(&b);
    for (i = 0; i < 9; i++) sphere_mesh(&b, v3(-7 + 7 * (i % 3), 1, -7 + 7 * (i / 3)), 0.8, 2);
    CHECK(load(&sc, b.s) == 0);
    free(b.s);
    CHECK(grid_build(&g, &sc, 0, 1) == 0 && g.surfaces && g.top.n[1] >= 3 && g.layer_box == NULL);
    grid_free(&g);
    scene_free(&sc);
}

/* bundle_scene's floor, meshed sphere and cube (3,904 triangles) with
 * small spheres on the floor: a grid over surfaces while the spheres are
 * fewer than a quarter of the primitives, over a cloud from a quarter on
 * (GRID_SPHERE_SHARE) */
static void test_sphere_share(void)
{
    static const int nsph[2] = {1301, 1302};
    uint64_t st = 99;
    int k, i;
    for (k = 0; k < 2; k++) {
        Buf b = {NULL, 0, 0};
        Scene sc;
        Grid g;
        floor_scene(&b);
        sphere_mesh(&b, v3(-3, 1.5, 2), 1.5, 3);
        cube_mesh(&b, 0.5, 2.5, 4);
        for (i = 0; i < nsph[k]; i++)
            bprintf(&b, "S (%.9g 0.1 %.9g) 0.05 0\n", range(&st, -9.5, 9.5), range(&st, -9.5, 9.5));
        CHECK(load(&sc, b.s) == 0 && sc.ntri == 3904);
        free(b.s);
        CHECK(grid_build(&g, &sc, 0, 1) == 0);
        CHECK(g.surfaces == (k == 0));
        grid_free(&g);
        scene_free(&sc);
    }
}

/* ------------------------------------------------------------------ */
/* the build on several threads                                        */

/* the grids G and H hold the same cells and references, bit for bit */
static int same_grid(const Grid *g, const Grid *h)
{
    if (g->ncells != h->ncells || g->nrefs != h->nrefs || g->nsub != h->nsub) return 0;
    if (memcmp(&g->top, &h->top, sizeof g->top) != 0 || g->maxabs != h->maxabs) return 0;
    if (memcmp(g->cell_start, h->cell_start, (g->ncells + 1) * sizeof *g->cell_start) != 0)
        return 0;
    if (memcmp(g->cell_prims, h->cell_prims, g->nrefs * sizeof *g->cell_prims) != 0) return 0;
    if ((g->id == NULL) != (h->id == NULL) ||
        (g->id != NULL && (memcmp(g->id, h->id, g->nprim * sizeof *g->id) != 0 ||
                           memcmp(g->tri_v, h->tri_v, 9 * (size_t)g->ntri * sizeof *g->tri_v) != 0)))
        return 0;
    return g->nsub == 0 || (memcmp(g->sub, h->sub, g->nsub * sizeof *g->sub) == 0 &&
                            memcmp(g->cell_sub, h->cell_sub,
                                   (size_t)g->top.n[0] * g->top.n[1] * g->top.n[2] * sizeof *g->cell_sub) == 0);
}

/* tie J (0 to 9) of the big cloud: a sphere and a triangle both at t = 5
 * from (X, Y, 20) down -z, the sphere written first when FIRST */
static void tie_at(int j, int *x, int *y, int *first)
{
    *x = j * 2 - 10;
    *y = 9 - j * 2;
    *first = j % 2;
}

/* Scenes big enough for the build to be split (a surface: a sphere of
 * 32768 triangles in a box; a volume: 70000 random small spheres and
 * triangles, which the grid numbers in an order of its own): the grid
 * built on 2, 3, 8 and 64 threads is the one built on 1. */
static void test_parallel_build(void)
{
    Buf b = {NULL, 0, 0};
    uint64_t st = 99;
    int scene, k;
    static const int threads[] = {2, 3, 8, 64};
    for (scene = 0; scene < 2; scene++) {
        Scene sc;
        Grid one, many;
        b.n = 0;
        bprintf(&b, "G 8 8 0 (0 0 0) (0 0 0)\nC 0 (0 0 9) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 100\n"
                    "M 0 (1 0 0) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)\n");
        if (scene == 0) {
            sphere_mesh(&b, v3(0.5, -0.25, 0.125), 3, 6);
            cube_mesh(&b, -5, 10, 1);
        } else {
            for (k = 0; k < 35000; k++) {
                Vec3 c = v3(range(&st, -10, 10), range(&st, -10, 10), range(&st, -10, 10));
                Vec3 p = v3_madd(c, rand_dir(&st), 0.3), q = v3_madd(c, rand_dir(&st), 0.3);
                bprintf(&b, "S (%.9g %.9g %.9g) %.9g 0\n", c.x, c.y, c.z, range(&st, 0.05, 0.3));
                tri_line(&b, c, p, q, 0);
                /* §6 ties above the cloud, written here and there: a sphere
                 * and a triangle both at t = 5 from (x, y, 20) down -z; the
                 * one written first wins */
                if (k % 3500 == 0) {
                    int x, y, first;
                    char sph[64], tri[128];
                    tie_at(k / 3500, &x, &y, &first);
                    snprintf(sph, sizeof sph, "S (%d %d 14) 1 0\n", x, y);
                    snprintf(tri, sizeof tri, "T (%d %d 15) (%d %d 15) (%d %d 15) 0\n", x - 1, y - 1,
                             x + 3, y - 1, x - 1, y + 3);
                    bprintf(&b, "%s%s", first ? sph : tri, first ? tri : sph);
                }
            }
        }
        if (load(&sc, b.s) != 0) {
            CHECK(!"the big scene loads");
            continue;
        }
        CHECK(sc.ntri + sc.nsph > 16384);
        CHECK(grid_build(&one, &sc, 0, 1) == 0);
        CHECK(occupied_ok(&one));
        /* the surface has sub-grids, the volume its own order */
        CHECK(scene == 0 ? one.nsub > 0 && one.id == NULL : one.id != NULL);
        for (k = 0; scene == 1 && k < 10; k++) {
            int x, y, first;
            Ray r;
            Hit h;
            tie_at(k, &x, &y, &first);
            ray_init(&r, v3(x, y, 20), v3(0, 0, -1));
            CHECK(grid_nearest(&one, &r, 0, INFINITY, &h) && h.t == 5 &&
                  (first ? h.prim >= sc.ntri : h.prim < sc.ntri));
        }
        for (k = 0; k < (int)(sizeof threads / sizeof threads[0]); k++) {
            CHECK(grid_build(&many, &sc, 0, threads[k]) == 0);
            CHECK(same_grid(&one, &many));
            grid_free(&many);
        }
        grid_free(&one);
        scene_free(&sc);
    }
    free(b.s);
}

/* More primitives than the grid numbers in 32 bits: grid_build says so
 * with EOVERFLOW (not ENOMEM), before it reads any of them (the counts
 * are faked; the arrays are NULL), and leaves the grid zeroed. */
static void test_too_many(void)
{
    static const Grid zero;
    Scene sc;
    Grid g;
    memset(&sc, 0, sizeof sc);
    sc.ntri = 3000000000u;
    sc.nsph = 1294967296u;                  /* GRID_MAX_PRIMS + 1 in all */
    errno = 0;
    CHECK(grid_build(&g, &sc, 0, 1) == -1 && errno == EOVERFLOW);
    CHECK(memcmp(&g, &zero, sizeof g) == 0);
}

/* ------------------------------------------------------------------ */
/* §6 ties                                                             */

/* nearest along -z from the origin, in the grid and brute force: prim */
static int tie_winner(const char *text, double want_t, uint32_t *winner)
{
    Scene sc;
    Grid g, bf;
    Ray r;
    Hit hg, hb;
    int ok;
    Buf b = {NULL, 0, 0};
    int k;
    bprintf(&b, "G 8 8 0 (0 0 0) (0 0 0)\nC 0 (0 0 9) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 100\n"
                "M 1 (1 0 0) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)\n"
                "M 2 (0 1 0) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)\n%s", text);
    for (k = 0; k < 40; k++)                     /* fillers, so the grid has cells */
        bprintf(&b, "S (%d %d %d) 0.25 1\nT (%d 0 -20) (%d 1 -20) (%d 0 -21) 2\n",
                k % 5 * 4 - 8, k / 5 % 4 * 4 - 8, -10 - k % 3 * 4, k - 20, k - 20, k - 19);
    if (load(&sc, b.s) != 0) {
        free(b.s);
        return 0;
    }
    free(b.s);
    ok = grid_build(&g, &sc, 0, 1) == 0 && grid_build(&bf, &sc, 1, 1) == 0;
    ray_init(&r, v3(0, 0, 0), v3(0, 0, -1));
    ok = ok && grid_nearest(&g, &r, 0, INFINITY, &hg) && grid_nearest(&bf, &r, 0, INFINITY, &hb) &&
         hg.prim == hb.prim && hg.t == want_t && hb.t == want_t;
    /* the same through trace's own ray path: a hit from farther away */
    ray_init(&r, v3(0, 0, 3), v3(0, 0, -1));
    ok = ok && grid_nearest(&g, &r, 0, INFINITY, &hg) && hg.prim == hb.prim;
    *winner = hb.prim;
    /* report in the terms of the file: a triangle index, or ntri + sphere */
    if (ok && hb.prim >= sc.ntri) *winner = 1000 + (hb.prim - sc.ntri);
    grid_free(&g);
    grid_free(&bf);
    scene_free(&sc);
    return ok;
}

static void test_ties(void)
{
    uint32_t w = 0;
    const char *t1 = "T (-1 -1 -5) (3 -1 -5) (-1 3 -5) 1\n";
    const char *t2 = "T (-1 -1 -5) (3 -1 -5) (-1 3 -5) 2\n";
    const char *t2r = "T (-1 -1 -5) (-1 3 -5) (3 -1 -5) 2\n";   /* the other winding */
    const char *s1 = "S (0 0 -6) 1 1\n";
    const char *s2 = "S (0 0 -6) 1 2\n";
    char text[512];
    /* two identical triangles: the first written (triangle 0) */
    snprintf(text, sizeof text, "%s%s", t1, t2);
    CHECK(tie_winner(text, 5, &w) && w == 0);
    snprintf(text, sizeof text, "%s%s", t2r, t1);
    CHECK(tie_winner(text, 5, &w) && w == 0);
    /* two identical spheres: sphere 0 */
    snprintf(text, sizeof text, "%s%s", s1, s2);
    CHECK(tie_winner(text, 5, &w) && w == 1000);
    snprintf(text, sizeof text, "%s%s", s2, s1);
    CHECK(tie_winner(text, 5, &w) && w == 1000);
    /* a sphere and a triangle both at t = 5: the one written first */
    snprintf(text, sizeof text, "%s%s", s1, t2);
    CHECK(tie_winner(text, 5, &w) && w == 1000);
    snprintf(text, sizeof text, "%s%s", t2, s1);
    CHECK(tie_winner(text, 5, &w) && w == 0);
    /* the filler triangles are written after: sphere first, even behind them */
    snprintf(text, sizeof text, "T (50 50 50) (51 50 50) (50 51 50) 1\n%s%s", s2, t1);
    CHECK(tie_winner(text, 5, &w) && w == 1000);
    snprintf(text, sizeof text, "T (50 50 50) (51 50 50) (50 51 50) 1\n%s%s", t1, s2);
    CHECK(tie_winner(text, 5, &w) && w == 1);
    /* three at once: sphere, triangle, sphere */
    snprintf(text, sizeof text, "%s%s%s", s2, t1, s1);
    CHECK(tie_winner(text, 5, &w) && w == 1000);
    snprintf(text, sizeof text, "%s%s%s", t1, s2, s1);
    CHECK(tie_winner(text, 5, &w) && w == 0);
}

/* ------------------------------------------------------------------ */
/* §5, §7 shading                                                      */

/* the radiance of the 1x1 image of TEXT, and the rays issued */
static int render1(const char *text, Vec3 *L, uint64_t *rays)
{
    Scene sc;
    Grid g;
    View view;
    if (load(&sc, text) != 0) return 0;
    if (grid_build(&g, &sc, 0, 1) != 0 || sc.ncam < 1) {
        scene_free(&sc);
        return 0;
    }
    view_init(&view, &sc, &sc.cam[0], 1);
    *rays = 0;
    *L = trace_pixel(&sc, &g, &view, 0, 0, rays);
    grid_free(&g);
    scene_free(&sc);
    return 1;
}

/* A floor y = 0 seen straight down from (0 1 0); M 0 is the floor's. */
#define FLOOR_CAM "C 0 (0 1 0) (0 -1 0) (0 0 -1) -1 1 -1 1 1 0 100\n"
#define FLOOR     "T (-10 0 10) (10 0 10) (0 0 -10) 0\n"

static void test_shading(void)
{
    char text[2048];
    Vec3 L;
    uint64_t rays = 99;
    double E;

    /* ambient only: exactly ka * ambientLight */
    snprintf(text, sizeof text, "G 1 1 0 (7 8 9) (100 40 10)\n" FLOOR_CAM FLOOR
             "M 0 (0.5 0.25 1) (0.9 0.9 0.9) (0.5 0.5 0.5) 10 (0 0 0) 1 (1 1 1)\n");
    CHECK(render1(text, &L, &rays) && L.x == 50 && L.y == 10 && L.z == 10);
    CHECK(rays == 1);
    /* the same seen from below: two-sided */
    snprintf(text, sizeof text, "G 1 1 0 (7 8 9) (100 40 10)\n"
             "C 0 (0 -1 0) (0 1 0) (0 0 -1) -1 1 -1 1 1 0 100\n" FLOOR
             "M 0 (0.5 0.25 1) (0.9 0.9 0.9) (0.5 0.5 0.5) 10 (0 0 0) 1 (1 1 1)\n");
    CHECK(render1(text, &L, &rays) && L.x == 50 && L.y == 10 && L.z == 10 && rays == 1);
    /* a sphere, ambient only */
    snprintf(text, sizeof text, "G 1 1 3 (7 8 9) (100 40 10)\n"
             "C 0 (0 0 0) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 100\nS (0 0 -5) 1 3\n"
             "M 3 (0.5 0.25 1) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)\n");
    CHECK(render1(text, &L, &rays) && L.x == 50 && L.y == 10 && L.z == 10 && rays == 1);
    /* a miss: the background, exactly */
    snprintf(text, sizeof text, "G 1 1 0 (7 8 9) (100 40 10)\n"
             "C 0 (0 1 0) (0 1 0) (0 0 -1) -1 1 -1 1 1 0 100\n" FLOOR
             "M 0 (0.5 0.25 1) (0.9 0.9 0.9) (0.5 0.5 0.5) 10 (0 0 0) 1 (1 1 1)\n"
             "L (0 4 0) (1000 1000 1000)\n");
    CHECK(render1(text, &L, &rays) && L.x == 7 && L.y == 8 && L.z == 9);
    CHECK(rays == 1);

    /* one light straight above: diffuse kd I / (4 pi r^2), r = 4 */
    snprintf(text, sizeof text, "G 1 1 0 (7 8 9) (10 10 10)\n" FLOOR_CAM FLOOR
             "M 0 (0.1 0.2 0.3) (0.5 0.25 1) (0 0 0) 10 (0 0 0) 1 (1 1 1)\n"
             "L (0 4 0) (1000 2000 3000)\n");
    E = 1 / (4 * VEC_PI * 16);
    CHECK(render1(text, &L, &rays) && vclose(L, 1 + 0.5 * 1000 * E, 2 + 0.25 * 2000 * E, 3 + 3000 * E));
    CHECK(rays == 2);
    /* two such lights add up; each costs a shadow ray */
    snprintf(text, sizeof text, "G 1 1 0 (7 8 9) (10 10 10)\n" FLOOR_CAM FLOOR
             "M 0 (0.1 0.2 0.3) (0.5 0.25 1) (0 0 0) 10 (0 0 0) 1 (1 1 1)\n"
             "L (0 4 0) (1000 2000 3000)\nL (0 2 0) (100 0 0)\n");
    CHECK(render1(text, &L, &rays) &&
          vclose(L, 1 + 0.5 * 1000 * E + 0.5 * 100 / (4 * VEC_PI * 4), 2 + 0.25 * 2000 * E, 3 + 3000 * E));
    CHECK(rays == 3);
    /* a light below the floor: no contribution and no shadow ray */
    snprintf(text, sizeof text, "G 1 1 0 (7 8 9) (10 10 10)\n" FLOOR_CAM FLOOR
             "M 0 (0.1 0.2 0.3) (0.5 0.25 1) (0.5 0.5 0.5) 0 (0 0 0) 1 (1 1 1)\n"
             "L (0 -4 0) (1000 2000 3000)\n");
    CHECK(render1(text, &L, &rays) && vclose(L, 1, 2, 3));
    CHECK(rays == 1);
    /* a light in shadow: the ray is issued, the light does not count */
    snprintf(text, sizeof text, "G 1 1 0 (7 8 9) (10 10 10)\n" FLOOR_CAM FLOOR
             "M 0 (0.1 0.2 0.3) (0.5 0.25 1) (0.5 0.5 0.5) 0 (0 0 0) 1 (1 1 1)\n"
             "M 1 (0 0 0) (0 0 0) (0 0 0) 1 (0 0 0) 1.5 (0.5 0.5 0.5)\n"
             "L (0 4 0) (1000 2000 3000)\nS (0 2.5 0) 0.5 1\n");
    CHECK(render1(text, &L, &rays) && vclose(L, 1, 2, 3));
    CHECK(rays == 2);

    /* specular: light at (3 4 0), r = 5, n.l = 0.8, (n.h)^2 = 0.9 */
    E = 1000 / (4 * VEC_PI * 25);
    snprintf(text, sizeof text, "G 1 1 0 (7 8 9) (10 10 10)\n" FLOOR_CAM FLOOR
             "M 0 (0.1 0.2 0.3) (0.2 0.2 0.2) (0.5 1 2) 0 (0 0 0) 1 (1 1 1)\n"
             "L (3 4 0) (1000 1000 1000)\n");
    CHECK(render1(text, &L, &rays) &&            /* specExp 0: a factor of 1 */
          vclose(L, 1 + E * (0.16 + 0.5), 2 + E * (0.16 + 1), 3 + E * (0.16 + 2)));
    CHECK(rays == 2);
    snprintf(text, sizeof text, "G 1 1 0 (7 8 9) (10 10 10)\n" FLOOR_CAM FLOOR
             "M 0 (0.1 0.2 0.3) (0.2 0.2 0.2) (0.5 1 2) 2 (0 0 0) 1 (1 1 1)\n"
             "L (3 4 0) (1000 1000 1000)\n");
    CHECK(render1(text, &L, &rays) &&
          vclose(L, 1 + E * (0.16 + 0.5 * 0.9), 2 + E * (0.16 + 0.9), 3 + E * (0.16 + 2 * 0.9)));
    snprintf(text, sizeof text, "G 1 1 0 (7 8 9) (10 10 10)\n" FLOOR_CAM FLOOR
             "M 0 (0.1 0.2 0.3) (0.2 0.2 0.2) (0.5 1 2) 10 (0 0 0) 1 (1 1 1)\n"
             "L (3 4 0) (1000 1000 1000)\n");
    E *= pow(0.9, 5);
    CHECK(render1(text, &L, &rays) &&
          vclose(L, 1 + 1000 / (4 * VEC_PI * 25) * 0.16 + E * 0.5, 2 + 1000 / (4 * VEC_PI * 25) * 0.16 + E,
                 3 + 1000 / (4 * VEC_PI * 25) * 0.16 + E * 2));

    /* reflection: the reflected ray goes up and meets the background */
    snprintf(text, sizeof text, "G 1 1 1 (8 16 32) (10 10 10)\n" FLOOR_CAM FLOOR
             "M 0 (0.1 0.2 0.3) (0 0 0) (0 0 0) 1 (0.5 0.25 0.125) 1 (1 1 1)\n");
    CHECK(render1(text, &L, &rays) && vclose(L, 1 + 4, 2 + 4, 3 + 4));
    CHECK(rays == 2);
    snprintf(text, sizeof text, "G 1 1 0 (8 16 32) (10 10 10)\n" FLOOR_CAM FLOOR
             "M 0 (0.1 0.2 0.3) (0 0 0) (0 0 0) 1 (0.5 0.25 0.125) 1 (1 1 1)\n");
    CHECK(render1(text, &L, &rays) && vclose(L, 1, 2, 3));      /* maxRayDepth 0 */
    CHECK(rays == 1);

    /* clipping: the floor at depth 1 before nearClip 2 is skipped; the ray
     * goes on to a second floor at depth 3, and counts once */
    snprintf(text, sizeof text, "G 1 1 0 (7 8 9) (10 10 10)\n"
             "C 0 (0 1 0) (0 -1 0) (0 0 -1) -1 1 -1 1 1 2 100\n" FLOOR
             "T (-10 -2 10) (10 -2 10) (0 -2 -10) 1\n"
             "M 0 (0.1 0.2 0.3) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)\n"
             "M 1 (0.5 0.5 0.5) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)\n");
    CHECK(render1(text, &L, &rays) && vclose(L, 5, 5, 5));
    CHECK(rays == 1);
    snprintf(text, sizeof text, "G 1 1 0 (7 8 9) (10 10 10)\n"
             "C 0 (0 1 0) (0 -1 0) (0 0 -1) -1 1 -1 1 1 0 0.5\n" FLOOR
             "M 0 (0.1 0.2 0.3) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)\n");
    CHECK(render1(text, &L, &rays) && L.x == 7 && L.y == 8 && L.z == 9);   /* beyond farClip */
    CHECK(rays == 1);
}

/* §9 supersampling. trace_rows' tiles and bundles give each pixel the mean
 * of its samples that trace_pixel gives by single rays, bit for bit (both
 * sum in one order), however the rows are split, with the same rays, on a
 * scene of shadows, a mirror and glass, at 1, 4, 9 and 16 samples. And the
 * sample grid is §9's: sample (a, b) lies a to the right, b down; the
 * middle sample of 9 is the pixel's centre; 4 samples are the pixels of the
 * image twice as wide and high, bit for bit. */
static void test_supersampling(void)
{
    static const char text[] = "G 13 11 2 (10 20 30) (20 20 20)\n"
        "C 0 (0 2 6) (0 -0.3 -1) (0 1 0) -1 1 -0.8 0.8 1.5 0 100\n"
        "M 0 (0.5 0.5 0.5) (0.6 0.6 0.6) (0.3 0.3 0.3) 20 (0 0 0) 1 (1 1 1)\n"
        "M 1 (0.1 0.1 0.1) (0.2 0.2 0.2) (0.5 0.5 0.5) 50 (0.6 0.6 0.6) 1 (1 1 1)\n"
        "M 2 (0 0 0) (0.1 0.1 0.1) (0.5 0.5 0.5) 80 (0.1 0.1 0.1) 1.5 (0.2 0.3 0.4)\n"
        "L (3 6 4) (240000 240000 240000)\nL (-4 3 2) (80000 40000 20000)\n"
        "T (-20 -1 -20) (-20 -1 20) (20 -1 20) 0\nT (-20 -1 -20) (20 -1 20) (20 -1 -20) 0\n"
        "S (-1 0 0) 1 1\nS (1.2 -0.2 0.5) 0.8 2\nS (0.2 1.5 -2) 0.6 0\n";
    static const int spps[4] = {1, 4, 9, 16}, cuts[4] = {0, 3, 4, 11};
    enum { W = 13, H = 11 };
    unsigned char want[W * H * 3], whole[W * H * 3], split[W * H * 3];
    Scene sc;
    Grid g;
    View view, twice;
    int n, i, j, a, b, c, nsame = 0;
    if (load(&sc, text) != 0) {
        CHECK(0);
        return;
    }
    if (grid_build(&g, &sc, 0, 1) != 0) {
        CHECK(0);
        scene_free(&sc);
        return;
    }
    for (n = 0; n < 4; n++) {
        uint64_t rays_px = 0, rays_whole = 0, rays_split = 0;
        view_init(&view, &sc, &sc.cam[0], spps[n]);
        for (j = 0; j < H; j++)
            for (i = 0; i < W; i++) {
                Vec3 L = trace_pixel(&sc, &g, &view, i, j, &rays_px);
                unsigned char *o = want + (j * W + i) * 3;
                o[0] = trace_to_byte(L.x);
                o[1] = trace_to_byte(L.y);
                o[2] = trace_to_byte(L.z);
            }
        trace_rows(&sc, &g, &view, 0, H, whole, &rays_whole);
        for (c = 0; c < 3; c++)
            trace_rows(&sc, &g, &view, cuts[c], cuts[c + 1], split + cuts[c] * W * 3, &rays_split);
        CHECK(memcmp(whole, want, sizeof want) == 0 && memcmp(split, want, sizeof want) == 0);
        CHECK(rays_px == rays_whole && rays_px == rays_split);
        CHECK(rays_px >= (uint64_t)spps[n] * W * H);
    }
    view_init(&view, &sc, &sc.cam[0], 9);
    twice = view;
    twice.side = 1;
    {
        Vec3 d00 = view_ray(&view, 5, 4, 0, 0), d20 = view_ray(&view, 5, 4, 2, 0);
        Vec3 d02 = view_ray(&view, 5, 4, 0, 2), mid = view_ray(&view, 5, 4, 1, 1);
        Vec3 centre = view_ray(&twice, 5, 4, 0, 0);
        /* the image plane's coordinates su / distance and sv / distance */
        double u00 = v3_dot(d00, view.u) / v3_dot(d00, view.g), v00 = v3_dot(d00, view.v) / v3_dot(d00, view.g);
        double u20 = v3_dot(d20, view.u) / v3_dot(d20, view.g), v20 = v3_dot(d20, view.v) / v3_dot(d20, view.g);
        double u02 = v3_dot(d02, view.u) / v3_dot(d02, view.g), v02 = v3_dot(d02, view.v) / v3_dot(d02, view.g);
        CHECK(u20 > u00 + 1e-3 && fabs(v20 - v00) < 1e-12);
        CHECK(v02 < v00 - 1e-3 && fabs(u02 - u00) < 1e-12);
        CHECK(mid.x == centre.x && mid.y == centre.y && mid.z == centre.z);
    }
    view_init(&view, &sc, &sc.cam[0], 4);
    twice.width = 2 * W;
    twice.height = 2 * H;
    for (j = 0; j < H; j++)
        for (i = 0; i < W; i++)
            for (b = 0; b < 2; b++)
                for (a = 0; a < 2; a++) {
                    Vec3 d = view_ray(&view, i, j, a, b), e = view_ray(&twice, 2 * i + a, 2 * j + b, 0, 0);
                    nsame += d.x == e.x && d.y == e.y && d.z == e.z;
                }
    CHECK(nsame == 4 * W * H);
    grid_free(&g);
    scene_free(&sc);
}

int main(void)
{
    test_sphere();
    test_triangle();
    watertight_sphere();
    watertight_cube();
    test_cells();
    test_grid_vs_brute();
    flat_box();
    subgrid_corner();
    test_bundles();
    test_sheets();
    test_empty_start();
    test_layers();
    test_sphere_share();
    test_parallel_build();
    test_too_many();
    test_ties();
    test_shading();
    test_supersampling();
    return check_summary();
}
