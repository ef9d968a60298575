/* gen.c - write the deterministic benchmark scenes (SPEC §3 syntax, valid by §4).
 *
 *   bench/gen [-s SCALE] OUTDIR [SCENE...]
 *
 * Writes OUTDIR/<name>.txt for every scene (or only the ones named). SCALE
 * (default 1) multiplies the primitive counts; the image stays 1920x1080.
 * Every number comes from a fixed-seed splitmix64 stream per scene and is
 * printed with %.7g, so the files are the same bytes on every run. Each file
 * is written to <name>.txt.tmp and renamed into place, so a scene is complete
 * or absent. Exit status: 0 all written, 1 a write failed, 2 usage error. */
#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define GEN_W 1920
#define GEN_H 1080
#define GEN_PI 3.14159265358979323846

/* ------------------------------------------------------------------ */
/* small maths */

typedef struct V3 {
    double x, y, z;
} V3;

static inline V3 v3(double x, double y, double z)
{
    V3 r;
    r.x = x;
    r.y = y;
    r.z = z;
    return r;
}
static inline V3 v3_add(V3 a, V3 b) { return v3(a.x + b.x, a.y + b.y, a.z + b.z); }
static inline V3 v3_sub(V3 a, V3 b) { return v3(a.x - b.x, a.y - b.y, a.z - b.z); }
static inline V3 v3_scale(V3 a, double s) { return v3(a.x * s, a.y * s, a.z * s); }
static inline double v3_dot(V3 a, V3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
static inline V3 v3_cross(V3 a, V3 b)
{
    return v3(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}
static inline double v3_len(V3 a) { return sqrt(v3_dot(a, a)); }
static inline V3 v3_norm(V3 a) { return v3_scale(a, 1.0 / v3_len(a)); }

/* splitmix64 (Steele, Lea, Flood 2014): tiny, full period, good enough here */
typedef struct Rng {
    uint64_t s;
} Rng;

static uint64_t rng_next(Rng *r)
{
    uint64_t z = (r->s += UINT64_C(0x9E3779B97F4A7C15));
    z = (z ^ (z >> 30)) * UINT64_C(0xBF58476D1CE4E5B9);
    z = (z ^ (z >> 27)) * UINT64_C(0x94D049BB133111EB);
    return z ^ (z >> 31);
}

static void rng_seed(Rng *r, const char *name)   /* FNV-1a of the scene name */
{
    uint64_t h = UINT64_C(0xCBF29CE484222325);
    for (; *name; name++) h = (h ^ (unsigned char)*name) * UINT64_C(0x100000001B3);
    r->s = h;
}

static double rng_u01(Rng *r) { return (double)(rng_next(r) >> 11) * (1.0 / 9007199254740992.0); }
static double rng_range(Rng *r, double lo, double hi) { return lo + (hi - lo) * rng_u01(r); }
static uint32_t rng_below(Rng *r, uint32_t n) { return (uint32_t)(rng_u01(r) * n); }

/* ------------------------------------------------------------------ */
/* output */

typedef struct Out {
    FILE *f;
    char *path, *tmp;
    char *buf;
    int err;                 /* errno of the first failed write, or 0 */
    unsigned long nsph, ntri, nlight, ncam, nskip;
} Out;

static int out_open(Out *o, const char *dir, const char *name)
{
    size_t n = strlen(dir) + strlen(name) + 16;
    memset(o, 0, sizeof *o);
    o->path = malloc(n);
    o->tmp = malloc(n);
    o->buf = malloc((size_t)1 << 20);
    if (o->path == NULL || o->tmp == NULL || o->buf == NULL) {
        fprintf(stderr, "gen: error: out of memory\n");
        goto fail;
    }
    sprintf(o->path, "%s/%s.txt", dir, name);
    sprintf(o->tmp, "%s/%s.txt.tmp", dir, name);
    o->f = fopen(o->tmp, "w");
    if (o->f == NULL) {
        fprintf(stderr, "gen: error: cannot create '%s': %s\n", o->tmp, strerror(errno));
        goto fail;
    }
    (void)setvbuf(o->f, o->buf, _IOFBF, (size_t)1 << 20);   /* only a speed-up */
    return 0;
fail:
    free(o->path);
    free(o->tmp);
    free(o->buf);
    memset(o, 0, sizeof *o);
    return -1;
}

static void out_printf(Out *o, const char *fmt, ...)
{
    va_list ap;
    if (o->err) return;
    va_start(ap, fmt);
    if (vfprintf(o->f, fmt, ap) < 0) o->err = errno ? errno : EIO;
    va_end(ap);
}

/* Close and rename into place; on any failure remove the temporary file. */
static int out_close(Out *o)
{
    int rc = 0;
    if (!o->err && fflush(o->f) != 0) o->err = errno ? errno : EIO;
    if (!o->err && ferror(o->f)) o->err = EIO;
    if (fclose(o->f) != 0 && !o->err) o->err = errno ? errno : EIO;
    if (!o->err && rename(o->tmp, o->path) != 0) o->err = errno ? errno : EIO;
    if (o->err) {
        fprintf(stderr, "gen: error: cannot write '%s': %s\n", o->tmp, strerror(o->err));
        remove(o->tmp);
        rc = -1;
    } else {
        printf("%s: %lu spheres, %lu triangles, %lu lights, %lu cameras\n", o->path, o->nsph,
               o->ntri, o->nlight, o->ncam);
        if (o->nskip) printf("%s: %lu degenerate triangles skipped\n", o->path, o->nskip);
    }
    free(o->path);
    free(o->tmp);
    free(o->buf);
    memset(o, 0, sizeof *o);
    return rc;
}

/* A vertex as it will be read back: the printed text and the doubles that
 * text parses to, so the §4 zero-area test runs on exactly what the reader sees. */
typedef struct FVert {
    V3 p;
    char s[56];
} FVert;

static void fvert_set(FVert *v, V3 p)
{
    char a[3][16];
    double c[3];
    int k;
    c[0] = p.x;
    c[1] = p.y;
    c[2] = p.z;
    for (k = 0; k < 3; k++) {
        snprintf(a[k], sizeof a[k], "%.7g", c[k] == 0.0 ? 0.0 : c[k]); /* no "-0" */
        c[k] = strtod(a[k], NULL);
    }
    v->p = v3(c[0], c[1], c[2]);
    snprintf(v->s, sizeof v->s, "(%s %s %s)", a[0], a[1], a[2]);
}

/* §4 zero area is an exact test in double; also keep clear of triangles
 * whose normal could vanish once stored in float (sin of the angle < 1e-6). */
static int tri_ok(V3 a, V3 b, V3 c)
{
    V3 e1 = v3_sub(b, a), e2 = v3_sub(c, a), n = v3_cross(e1, e2);
    V3 fa = v3((float)a.x, (float)a.y, (float)a.z);
    V3 fb = v3((float)b.x, (float)b.y, (float)b.z);
    V3 fc = v3((float)c.x, (float)c.y, (float)c.z);
    V3 f1 = v3_sub(fb, fa), f2 = v3_sub(fc, fa), fn = v3_cross(f1, f2);
    double n2 = v3_dot(fn, fn);
    if (n.x == 0.0 && n.y == 0.0 && n.z == 0.0) return 0;
    return n2 > 1e-30 && n2 > 1e-12 * v3_dot(f1, f1) * v3_dot(f2, f2);
}

/* Emit T a b c; if INSIDE is given, order the vertices so the normal points
 * away from it (closed meshes wound outward, §6). Returns 1, or 0 if skipped. */
static int emit_tri(Out *o, const FVert *a, const FVert *b, const FVert *c, const V3 *inside,
                    int mat)
{
    if (!tri_ok(a->p, b->p, c->p)) {
        o->nskip++;
        return 0;
    }
    if (inside != NULL) {
        V3 n = v3_cross(v3_sub(b->p, a->p), v3_sub(c->p, a->p));
        V3 ctr = v3_scale(v3_add(v3_add(a->p, b->p), c->p), 1.0 / 3.0);
        if (v3_dot(n, v3_sub(ctr, *inside)) < 0.0) {
            const FVert *t = b;
            b = c;
            c = t;
        }
    }
    out_printf(o, "T %s %s %s %d\n", a->s, b->s, c->s, mat);
    o->ntri++;
    return 1;
}

static int emit_tri_p(Out *o, V3 a, V3 b, V3 c, const V3 *inside, int mat)
{
    FVert fa, fb, fc;
    fvert_set(&fa, a);
    fvert_set(&fb, b);
    fvert_set(&fc, c);
    return emit_tri(o, &fa, &fb, &fc, inside, mat);
}

static void emit_sphere(Out *o, V3 c, double r, int mat)
{
    out_printf(o, "S (%.7g %.7g %.7g) %.7g %d\n", c.x, c.y, c.z, r, mat);
    o->nsph++;
}

static void emit_light(Out *o, V3 p, V3 i)
{
    out_printf(o, "L (%.7g %.7g %.7g) (%.7g %.7g %.7g)\n", p.x, p.y, p.z, i.x, i.y, i.z);
    o->nlight++;
}

/* Light of colour COL (max 1) giving about E (0-255 units) at distance R. */
static void emit_light_e(Out *o, V3 p, V3 col, double e, double r)
{
    emit_light(o, p, v3_scale(col, 4.0 * GEN_PI * r * r * e));
}

static void emit_global(Out *o, int depth, V3 bg, V3 amb)
{
    out_printf(o, "G %d %d %d (%.7g %.7g %.7g) (%.7g %.7g %.7g)\n", GEN_W, GEN_H, depth, bg.x, bg.y,
               bg.z, amb.x, amb.y, amb.z);
}

/* Camera at EYE looking at AT, vertical field of view VFOV degrees. */
static void emit_camera(Out *o, int idx, V3 eye, V3 at, double vfov)
{
    V3 g = v3_sub(at, eye);
    double t = tan(vfov * GEN_PI / 360.0), r = t * GEN_W / GEN_H;
    out_printf(o, "C %d (%.7g %.7g %.7g) (%.7g %.7g %.7g) (0 1 0) %.7g %.7g %.7g %.7g 1 0 1e+07\n",
               idx, eye.x, eye.y, eye.z, g.x, g.y, g.z, -r, r, -t, t);
    o->ncam++;
}

/* M with grey-free shorthand: opaque unless ATT < 1. */
static void emit_mat(Out *o, int idx, V3 amb, V3 dif, V3 spec, double ex, V3 refl, double ri,
                     V3 att)
{
    out_printf(o,
               "M %d (%.7g %.7g %.7g) (%.7g %.7g %.7g) (%.7g %.7g %.7g) %.7g (%.7g %.7g %.7g) %.7g "
               "(%.7g %.7g %.7g)\n",
               idx, amb.x, amb.y, amb.z, dif.x, dif.y, dif.z, spec.x, spec.y, spec.z, ex, refl.x,
               refl.y, refl.z, ri, att.x, att.y, att.z);
}

/* Plain opaque material of colour C, specular S with exponent EX, mirror R. */
static void emit_opaque(Out *o, int idx, V3 c, double s, double ex, double r)
{
    emit_mat(o, idx, v3_scale(c, 0.5), c, v3(s, s, s), ex, v3(r, r, r), 1.0, v3(1, 1, 1));
}

/* ------------------------------------------------------------------ */
/* shapes */

/* Geodesic sphere: every icosahedron face cut into an N x N triangular grid,
 * projected on the sphere; 20 N^2 triangles. A vertex is (a A + b B) + c C
 * with integer weights, so the points of a shared edge (one weight 0) come out
 * bit-identical from both faces: the mesh is watertight. */
static int emit_icosphere(Out *o, V3 ctr, double rad, int n, int mat)
{
    static const int face[20][3] = {
        {0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4},
        {11, 10, 2}, {10, 7, 6}, {7, 1, 8},  {3, 9, 4},  {3, 4, 2},   {3, 2, 6}, {3, 6, 8},
        {3, 8, 9},  {4, 9, 5},  {2, 4, 11}, {6, 2, 10}, {8, 6, 7},   {9, 8, 1}};
    const double ph = (1.0 + sqrt(5.0)) / 2.0;
    V3 c[12];
    FVert *g;
    int f, i, j;
    c[0] = v3(-1, ph, 0), c[1] = v3(1, ph, 0), c[2] = v3(-1, -ph, 0), c[3] = v3(1, -ph, 0);
    c[4] = v3(0, -1, ph), c[5] = v3(0, 1, ph), c[6] = v3(0, -1, -ph), c[7] = v3(0, 1, -ph);
    c[8] = v3(ph, 0, -1), c[9] = v3(ph, 0, 1), c[10] = v3(-ph, 0, -1), c[11] = v3(-ph, 0, 1);
    if (n < 1) n = 1;
    g = malloc((size_t)(n + 1) * (size_t)(n + 1) * sizeof *g);
    if (g == NULL) {
        fprintf(stderr, "gen: error: out of memory\n");
        return -1;
    }
    for (f = 0; f < 20; f++) {
        V3 A = c[face[f][0]], B = c[face[f][1]], C = c[face[f][2]];
        for (i = 0; i <= n; i++)
            for (j = 0; i + j <= n; j++) {
                double a = n - i - j, b = i, cc = j;
                V3 p = v3_add(v3_add(v3_scale(A, a), v3_scale(B, b)), v3_scale(C, cc));
                fvert_set(&g[i * (n + 1) + j], v3_add(ctr, v3_scale(v3_norm(p), rad)));
            }
        for (i = 0; i < n; i++)
            for (j = 0; i + j < n; j++) {
                emit_tri(o, &g[i * (n + 1) + j], &g[(i + 1) * (n + 1) + j], &g[i * (n + 1) + j + 1],
                         &ctr, mat);
                if (i + j + 1 < n)
                    emit_tri(o, &g[(i + 1) * (n + 1) + j], &g[(i + 1) * (n + 1) + j + 1],
                             &g[i * (n + 1) + j + 1], &ctr, mat);
            }
    }
    free(g);
    return 0;
}

/* Torus knot (P, Q) on a torus of radii R0 > R1, z up before the frame
 * F (columns ex ey ez, then scaled by SC and moved to CTR). */
typedef struct Knot {
    int p, q;
    double r0, r1;
    V3 ctr;
    double sc;
} Knot;

static V3 knot_at(const Knot *k, double t)
{
    double rr = k->r0 + k->r1 * cos(k->q * t);
    V3 p = v3(rr * cos(k->p * t), k->r1 * sin(k->q * t), rr * sin(k->p * t)); /* y up */
    return v3_add(k->ctr, v3_scale(p, k->sc));
}

/* A closed tube of radius A (knot units, scaled by k->sc) around the knot: NU segments along it, NV around,
 * 2 NU NV triangles. The frame is Frenet's, a function of t alone, so the last
 * ring meets the first exactly (indices wrap). */
static int emit_tube(Out *o, const Knot *k, double a, int nu, int nv, int mat)
{
    FVert *ring = malloc((size_t)nu * (size_t)nv * sizeof *ring);
    V3 *ctr = malloc((size_t)nu * sizeof *ctr);
    int i, j;
    if (ring == NULL || ctr == NULL) {
        fprintf(stderr, "gen: error: out of memory\n");
        free(ring);
        free(ctr);
        return -1;
    }
    for (i = 0; i < nu; i++) {
        double t = 2.0 * GEN_PI * i / nu, h = 1e-4;
        V3 c = knot_at(k, t);
        V3 d1 = v3_sub(knot_at(k, t + h), knot_at(k, t - h));
        V3 d2 = v3_add(v3_sub(knot_at(k, t + h), v3_scale(c, 2.0)), knot_at(k, t - h));
        V3 T = v3_norm(d1);
        V3 N = v3_norm(v3_sub(d2, v3_scale(T, v3_dot(d2, T))));
        V3 B = v3_cross(T, N);
        ctr[i] = c;
        for (j = 0; j < nv; j++) {
            double th = 2.0 * GEN_PI * j / nv;
            V3 e = v3_add(v3_scale(N, cos(th)), v3_scale(B, sin(th)));
            fvert_set(&ring[i * nv + j], v3_add(c, v3_scale(e, a * k->sc)));
        }
    }
    for (i = 0; i < nu; i++) {
        int i1 = (i + 1) % nu;
        for (j = 0; j < nv; j++) {
            int j1 = (j + 1) % nv;
            V3 in = v3_scale(v3_add(ctr[i], ctr[i1]), 0.5);
            emit_tri(o, &ring[i * nv + j], &ring[i * nv + j1], &ring[i1 * nv + j], &in, mat);
            emit_tri(o, &ring[i1 * nv + j], &ring[i * nv + j1], &ring[i1 * nv + j1], &in, mat);
        }
    }
    free(ring);
    free(ctr);
    return 0;
}

/* Axis-aligned box LO-HI, 12 triangles wound outward. */
static void emit_box(Out *o, V3 lo, V3 hi, int mat)
{
    static const int quad[6][4] = {{0, 1, 3, 2}, {4, 5, 7, 6}, {0, 1, 5, 4},
                                   {2, 3, 7, 6}, {0, 2, 6, 4}, {1, 3, 7, 5}};
    V3 ctr = v3_scale(v3_add(lo, hi), 0.5);
    FVert v[8];
    int i;
    for (i = 0; i < 8; i++)
        fvert_set(&v[i], v3(i & 1 ? hi.x : lo.x, i & 2 ? hi.y : lo.y, i & 4 ? hi.z : lo.z));
    for (i = 0; i < 6; i++) {
        emit_tri(o, &v[quad[i][0]], &v[quad[i][1]], &v[quad[i][2]], &ctr, mat);
        emit_tri(o, &v[quad[i][0]], &v[quad[i][2]], &v[quad[i][3]], &ctr, mat);
    }
}

/* Horizontal quad at height Y over [X0,X1]x[Z0,Z1], normal +y. */
static void emit_floor(Out *o, double x0, double z0, double x1, double z1, double y, int mat)
{
    V3 below = v3((x0 + x1) / 2, y - 1.0, (z0 + z1) / 2);
    emit_tri_p(o, v3(x0, y, z0), v3(x0, y, z1), v3(x1, y, z1), &below, mat);
    emit_tri_p(o, v3(x0, y, z0), v3(x1, y, z1), v3(x1, y, z0), &below, mat);
}

/* Checkerboard of N x N tiles of materials M0/M1 over [-S,S]^2 at height Y. */
static void emit_checker(Out *o, double s, int n, double y, int m0, int m1)
{
    int i, j;
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++)
            emit_floor(o, -s + 2 * s * i / n, -s + 2 * s * j / n, -s + 2 * s * (i + 1) / n,
                       -s + 2 * s * (j + 1) / n, y, (i + j) % 2 ? m1 : m0);
}

/* Quad a b c d (in order around it) facing away from INSIDE. */
static void emit_quad(Out *o, V3 a, V3 b, V3 c, V3 d, V3 inside, int mat)
{
    emit_tri_p(o, a, b, c, &inside, mat);
    emit_tri_p(o, a, c, d, &inside, mat);
}

static double scaled(double n, double scale, double min)
{
    double v = floor(n * scale + 0.5);
    return v < min ? min : v;
}

static V3 hsv(double h, double s, double v)
{
    double r = fabs(h * 6.0 - 3.0) - 1.0, g = 2.0 - fabs(h * 6.0 - 2.0), b = 2.0 - fabs(h * 6.0 - 4.0);
    r = r < 0 ? 0 : r > 1 ? 1 : r;
    g = g < 0 ? 0 : g > 1 ? 1 : g;
    b = b < 0 ? 0 : b > 1 ? 1 : b;
    return v3(v * (1 - s + s * r), v * (1 - s + s * g), v * (1 - s + s * b));
}

/* N colourful opaque materials FIRST..FIRST+N-1; every third a little mirror. */
static void emit_palette(Out *o, Rng *r, int first, int n)
{
    int i;
    for (i = 0; i < n; i++) {
        V3 c = hsv((i + rng_u01(r) * 0.5) / n, 0.6, 0.85);
        emit_opaque(o, first + i, c, i % 2 ? 0.5 : 0.2, i % 2 ? 60 : 10, i % 3 == 2 ? 0.25 : 0.0);
    }
}

/* ------------------------------------------------------------------ */
/* scenes */

static int gen_spheres10k(Out *o, Rng *r, double scale)
{
    unsigned long n = (unsigned long)scaled(10000, scale, 1), i;
    double L = 40.0 * cbrt(n / 10000.0), h = L / 2;
    out_printf(o, "# spheres10k: %lu random spheres in a cube of side %.4g\n", n, L);
    emit_global(o, 2, v3(20, 24, 40), v3(40, 40, 40));
    emit_camera(o, 0, v3(0.3 * L, 0.25 * L, 1.1 * L), v3(0, 0, 0), 45);
    emit_palette(o, r, 0, 6);
    emit_light_e(o, v3(1.0 * L, 1.5 * L, 1.2 * L), v3(1, 0.95, 0.9), 170, 1.8 * L);
    emit_light_e(o, v3(-1.2 * L, 0.3 * L, 1.0 * L), v3(0.5, 0.6, 1), 90, 1.5 * L);
    for (i = 0; i < n; i++) {
        V3 c = v3(rng_range(r, -h, h), rng_range(r, -h, h), rng_range(r, -h, h));
        double rad = rng_range(r, 0.3, 0.9);
        emit_sphere(o, c, rad, (int)rng_below(r, 6));
    }
    return 0;
}

static int gen_spheres1m(Out *o, Rng *r, double scale)
{
    unsigned long n = (unsigned long)scaled(1000000, scale, 1), i;
    double L = 200.0 * cbrt(n / 1000000.0), h = L / 2, hole = 10.0;
    V3 eye = v3(0, 0, 0);
    out_printf(o, "# spheres1m: %lu random spheres in a cube of side %.4g, camera in a hollow\n", n,
               L);
    emit_global(o, 2, v3(10, 10, 20), v3(50, 50, 50));
    emit_camera(o, 0, eye, v3(1, 0.15, -2), 60);
    emit_palette(o, r, 0, 8);
    emit_light_e(o, v3(2, 4, 1), v3(1, 0.95, 0.85), 160, 20);
    emit_light_e(o, v3(-3, -2, 3), v3(0.6, 0.7, 1), 80, 20);
    for (i = 0; i < n;) {
        V3 c = v3(rng_range(r, -h, h), rng_range(r, -h, h), rng_range(r, -h, h));
        double rad = rng_range(r, 0.25, 0.5);
        int m = (int)rng_below(r, 8);
        if (v3_len(v3_sub(c, eye)) < hole && n > 1) continue;   /* keep the hollow */
        emit_sphere(o, c, rad, m);
        i++;
    }
    return 0;
}

static int gen_icosphere(Out *o, Rng *r, double scale)
{
    int n = (int)scaled(256.0 * sqrt(scale), 1.0, 1);
    (void)r;
    out_printf(o, "# icosphere: geodesic sphere of 20*%d^2 triangles on a checker floor\n", n);
    emit_global(o, 2, v3(30, 30, 45), v3(40, 40, 40));
    emit_camera(o, 0, v3(0.4, 1.9, 3.2), v3(0, 0.9, 0), 42);
    emit_opaque(o, 0, v3(0.85, 0.55, 0.3), 0.6, 80, 0.25);
    emit_opaque(o, 1, v3(0.8, 0.8, 0.8), 0, 1, 0.1);
    emit_opaque(o, 2, v3(0.15, 0.2, 0.35), 0, 1, 0.1);
    emit_light_e(o, v3(3, 6, 4), v3(1, 1, 1), 190, 7.5);
    emit_light_e(o, v3(-5, 3, 1), v3(0.5, 0.6, 0.9), 60, 6.5);
    emit_checker(o, 20, 16, 0.0, 1, 2);
    return emit_icosphere(o, v3(0, 1.02, 0), 1.0, n, 0);
}

/* fractal sum of sines, directions and phases from the stream */
typedef struct Wave {
    double kx, kz, ph, a;
} Wave;

static double terrain_h(const Wave *w, int nw, double x, double z)
{
    double h = 0;
    int i;
    for (i = 0; i < nw; i++) {
        double s = sin(w[i].kx * x + w[i].kz * z + w[i].ph);
        h += w[i].a * (i < 3 ? s : 1.0 - 2.0 * fabs(s));   /* ridges on top of hills */
    }
    return h;
}

static int gen_terrain(Out *o, Rng *r, double scale)
{
    enum { NW = 14 };
    Wave w[NW];
    int n = (int)scaled(1000.0 * sqrt(scale), 1.0, 2), i, j;
    double size = 1000.0, d = size / n, x0 = -size / 2;
    FVert *g;
    V3 eye, at;
    for (i = 0; i < NW; i++) {
        double lambda = 700.0 * pow(0.68, i), th = rng_range(r, 0, 2 * GEN_PI);
        w[i].kx = 2 * GEN_PI / lambda * cos(th);
        w[i].kz = 2 * GEN_PI / lambda * sin(th);
        w[i].ph = rng_range(r, 0, 2 * GEN_PI);
        w[i].a = 0.035 * lambda;
    }
    out_printf(o, "# terrain: %dx%d height field (%d triangles) at a grazing angle\n", n, n,
               2 * n * n);
    emit_global(o, 1, v3(140, 170, 220), v3(110, 115, 130));
    eye = v3(-430, 0, -430);
    eye.y = terrain_h(w, NW, eye.x, eye.z) + 25;
    for (i = -4; i <= 4; i++) /* clear the ground in front of the lens */
        for (j = -4; j <= 4; j++) {
            double hh = terrain_h(w, NW, eye.x + 5 * i, eye.z + 5 * j) + 8;
            if (hh > eye.y) eye.y = hh;
        }
    at = v3(200, eye.y - 100, 250);
    emit_camera(o, 0, eye, at, 40);
    emit_opaque(o, 0, v3(0.35, 0.55, 0.25), 0.05, 8, 0);
    emit_opaque(o, 1, v3(0.5, 0.45, 0.4), 0.1, 20, 0);
    emit_opaque(o, 2, v3(0.95, 0.95, 1.0), 0.3, 40, 0);
    emit_opaque(o, 3, v3(0.2, 0.35, 0.5), 0.6, 200, 0.4);
    emit_light_e(o, v3(-2800, 2000, 300), v3(1, 0.92, 0.8), 230, 3400);
    g = malloc((size_t)(n + 1) * (size_t)(n + 1) * sizeof *g);
    if (g == NULL) {
        fprintf(stderr, "gen: error: out of memory\n");
        return -1;
    }
    for (i = 0; i <= n; i++)
        for (j = 0; j <= n; j++) {
            double x = x0 + i * d, z = x0 + j * d;
            fvert_set(&g[i * (n + 1) + j], v3(x, terrain_h(w, NW, x, z), z));
        }
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) {
            const FVert *p00 = &g[i * (n + 1) + j], *p10 = &g[(i + 1) * (n + 1) + j];
            const FVert *p01 = &g[i * (n + 1) + j + 1], *p11 = &g[(i + 1) * (n + 1) + j + 1];
            double hc = (p00->p.y + p11->p.y) / 2, slope = fabs(p11->p.y - p00->p.y) / d;
            int m = hc > 45 ? 2 : slope > 0.7 ? 1 : hc < -35 ? 3 : 0;
            emit_tri(o, p00, p01, p10, NULL, m);
            emit_tri(o, p10, p01, p11, NULL, m);
        }
    free(g);
    return 0;
}

static int gen_random_tris(Out *o, Rng *r, double scale)
{
    unsigned long n = (unsigned long)scaled(500000, scale, 1), i;
    double L = 100.0 * cbrt(n / 500000.0), h = L / 2, s = 0.8;
    out_printf(o, "# random_tris: %lu random triangles in a cube of side %.4g\n", n, L);
    emit_global(o, 2, v3(20, 20, 30), v3(40, 40, 40));
    emit_camera(o, 0, v3(-0.3 * L, 0.25 * L, 1.05 * L), v3(0, 0, 0), 45);
    emit_palette(o, r, 0, 6);
    emit_light_e(o, v3(-0.2 * L, 1.4 * L, 1.4 * L), v3(1, 1, 0.95), 170, 1.8 * L);
    emit_light_e(o, v3(-1.5 * L, 0.0, 0.5 * L), v3(0.5, 0.6, 1), 80, 1.5 * L);
    for (i = 0; i < n;) {
        V3 c = v3(rng_range(r, -h, h), rng_range(r, -h, h), rng_range(r, -h, h)), p[3];
        int k, m = (int)rng_below(r, 6);
        for (k = 0; k < 3; k++)
            p[k] = v3_add(c, v3(rng_range(r, -s, s), rng_range(r, -s, s), rng_range(r, -s, s)));
        i += (unsigned long)emit_tri_p(o, p[0], p[1], p[2], NULL, m);
    }
    return 0;
}

static int gen_teapot_stadium(Out *o, Rng *r, double scale)
{
    int nv = (int)scaled(250.0 * sqrt(scale), 1.0, 3), nu = 4 * nv;
    Knot k;
    double S = 1000, Hw = 300;
    V3 in = v3(0, Hw / 2, 0);
    (void)r;
    k.p = 2, k.q = 3, k.r0 = 1.0, k.r1 = 0.42, k.ctr = v3(0, 40, 0), k.sc = 45;
    out_printf(o, "# teapot_stadium: a %d-triangle trefoil knot in a %gx%gx%g stadium\n",
               2 * nu * nv, 2 * S, Hw, 2 * S);
    emit_global(o, 2, v3(25, 30, 50), v3(40, 40, 40));
    emit_camera(o, 0, v3(95, 135, 190), v3(0, 32, 0), 40);
    emit_opaque(o, 0, v3(0.85, 0.75, 0.35), 0.8, 120, 0.35);
    emit_opaque(o, 1, v3(0.3, 0.55, 0.3), 0, 1, 0);
    emit_opaque(o, 2, v3(0.7, 0.35, 0.3), 0, 1, 0);
    emit_opaque(o, 3, v3(0.35, 0.4, 0.7), 0, 1, 0);
    emit_light_e(o, v3(150, 420, 250), v3(1, 0.97, 0.9), 200, 450);
    emit_light_e(o, v3(-600, 250, -500), v3(0.6, 0.7, 1), 120, 700);
    emit_floor(o, -S, -S, S, S, 0, 1);
    emit_quad(o, v3(-S, 0, -S), v3(S, 0, -S), v3(S, Hw, -S), v3(-S, Hw, -S), in, 2);
    emit_quad(o, v3(-S, 0, S), v3(S, 0, S), v3(S, Hw, S), v3(-S, Hw, S), in, 3);
    emit_quad(o, v3(-S, 0, -S), v3(-S, 0, S), v3(-S, Hw, S), v3(-S, Hw, -S), in, 3);
    emit_quad(o, v3(S, 0, -S), v3(S, 0, S), v3(S, Hw, S), v3(S, Hw, -S), in, 2);
    return emit_tube(o, &k, 0.17, nu, nv, 0);
}

static int gen_glass_room(Out *o, Rng *r, double scale)
{
    double W = 10, Hh = 8, D = 10;
    int n = (int)scaled(40.0 * sqrt(scale), 1.0, 2), i;
    V3 in = v3(0, Hh / 2, 0);
    Knot tor;
    out_printf(o, "# glass_room: mirror walls, glass spheres, opaque objects; depth 6\n");
    emit_global(o, 6, v3(0, 0, 0), v3(40, 40, 40));
    emit_camera(o, 0, v3(-2.5, 3.2, 9.0), v3(0.5, 1.6, 0), 55);
    emit_opaque(o, 0, v3(0.75, 0.72, 0.65), 0, 1, 0);            /* floor, ceiling */
    emit_opaque(o, 1, v3(0.7, 0.3, 0.25), 0, 1, 0);              /* left wall */
    emit_mat(o, 2, v3(0, 0, 0), v3(0.05, 0.05, 0.05), v3(0.3, 0.3, 0.3), 200, v3(0.85, 0.85, 0.85),
             1, v3(1, 1, 1));                                    /* mirror */
    emit_mat(o, 3, v3(0, 0, 0), v3(0.02, 0.02, 0.02), v3(0.9, 0.9, 0.9), 150, v3(0.1, 0.1, 0.1),
             1.5, v3(0.1, 0.1, 0.1));                            /* clear glass */
    emit_mat(o, 4, v3(0, 0, 0), v3(0.02, 0.02, 0.02), v3(0.9, 0.9, 0.9), 150, v3(0.08, 0.08, 0.08),
             1.5, v3(0.1, 0.5, 0.35));                           /* tinted glass */
    emit_opaque(o, 5, v3(0.2, 0.45, 0.8), 0.5, 60, 0);
    emit_opaque(o, 6, v3(0.85, 0.7, 0.2), 0.7, 90, 0.3);
    emit_opaque(o, 7, v3(0.3, 0.7, 0.35), 0.2, 20, 0);
    emit_opaque(o, 8, v3(0.3, 0.45, 0.7), 0, 1, 0);              /* front wall */
    emit_light_e(o, v3(-3, Hh - 0.5, 2), v3(1, 0.95, 0.85), 200, 6);
    emit_light_e(o, v3(4, Hh - 0.5, -3), v3(0.9, 0.9, 1), 160, 6);
    emit_floor(o, -W, -D, W, D, 0, 0);
    emit_quad(o, v3(-W, Hh, -D), v3(W, Hh, -D), v3(W, Hh, D), v3(-W, Hh, D), in, 0);
    emit_quad(o, v3(-W, 0, -D), v3(W, 0, -D), v3(W, Hh, -D), v3(-W, Hh, -D), in, 2);
    emit_quad(o, v3(-W, 0, D), v3(W, 0, D), v3(W, Hh, D), v3(-W, Hh, D), in, 8);
    emit_quad(o, v3(-W, 0, -D), v3(-W, 0, D), v3(-W, Hh, D), v3(-W, Hh, -D), in, 1);
    emit_quad(o, v3(W, 0, -D), v3(W, 0, D), v3(W, Hh, D), v3(W, Hh, -D), in, 2);
    for (i = 0; i < 9; i++) {
        double rad = 0.6 + 0.5 * rng_u01(r);
        V3 c = v3(-5 + 2.5 * (i % 3) + rng_range(r, -0.5, 0.5), rad,
                  -3.5 + 2.8 * (i / 3) + rng_range(r, -0.5, 0.5));
        emit_sphere(o, c, rad, i % 3 == 1 ? 4 : 3);
    }
    for (i = 0; i < 12; i++) {
        double rad = 0.25 + 0.3 * rng_u01(r);
        emit_sphere(o, v3(rng_range(r, -8, 8), rad, rng_range(r, -8, 6)), rad, 5 + i % 3);
    }
    if (emit_icosphere(o, v3(4.8, 1.6, -1.0), 1.6, n, 6) != 0) return -1;
    emit_box(o, v3(-8.5, 0, -8.5), v3(-6.5, 3.0, -6.5), 7);
    tor.p = 1, tor.q = 0, tor.r0 = 1.0, tor.r1 = 0, tor.ctr = v3(1.0, 0.35, 3.5), tor.sc = 1.1;
    return emit_tube(o, &tor, 0.3, 4 * n, n, 5);
}

static int gen_mirrors(Out *o, Rng *r, double scale)
{
    double Z = 8, W = 14, Hh = 9;
    int n = (int)scaled(30.0 * sqrt(scale), 1.0, 2), i;
    Knot tk;
    out_printf(o, "# mirrors: two facing parallel mirrors with objects between; depth 12\n");
    emit_global(o, 12, v3(50, 60, 90), v3(60, 60, 60));
    emit_camera(o, 0, v3(2.8, 2.6, 6.5), v3(-0.6, 1.4, -8), 60);
    emit_mat(o, 0, v3(0, 0, 0), v3(0.04, 0.04, 0.04), v3(0.2, 0.2, 0.2), 300, v3(0.9, 0.9, 0.9), 1,
             v3(1, 1, 1));
    emit_opaque(o, 1, v3(0.8, 0.8, 0.75), 0, 1, 0);
    emit_opaque(o, 2, v3(0.25, 0.25, 0.3), 0, 1, 0);
    emit_palette(o, r, 3, 5);
    emit_light_e(o, v3(0, 7.5, 0), v3(1, 0.95, 0.9), 220, 7);
    emit_light_e(o, v3(-5, 4, 4), v3(0.6, 0.7, 1), 120, 5);
    /* the mirrors: planes z = -Z and z = +Z, facing each other */
    emit_quad(o, v3(-W, 0, -Z), v3(W, 0, -Z), v3(W, Hh, -Z), v3(-W, Hh, -Z), v3(0, 1, 0), 0);
    emit_quad(o, v3(-W, 0, Z), v3(W, 0, Z), v3(W, Hh, Z), v3(-W, Hh, Z), v3(0, 1, 0), 0);
    emit_checker(o, W, 14, 0.0, 1, 2);
    for (i = 0; i < 40; i++) {
        double rad = 0.3 + 0.5 * rng_u01(r);
        emit_sphere(o, v3(rng_range(r, -10, 10), rad, rng_range(r, -6, 6)), rad,
                    3 + (int)rng_below(r, 5));
    }
    if (emit_icosphere(o, v3(-2.5, 1.5, -1), 1.5, n, 3) != 0) return -1;
    emit_box(o, v3(1.5, 0, -2.5), v3(3.5, 2.5, -0.5), 5);
    tk.p = 2, tk.q = 3, tk.r0 = 1.0, tk.r1 = 0.42, tk.ctr = v3(0.5, 2.0, 2.5), tk.sc = 1.0;
    return emit_tube(o, &tk, 0.18, 8 * n, n, 7);
}

static int gen_lights64(Out *o, Rng *r, double scale)
{
    int g = (int)scaled(36.0 * sqrt(scale), 1.0, 2), i, j;
    double S = 20;
    out_printf(o, "# lights64: 64 coloured point lights over a few thousand triangles\n");
    emit_global(o, 1, v3(5, 5, 10), v3(20, 20, 20));
    emit_camera(o, 0, v3(0, 24, 23), v3(0, 0, -6), 50);
    emit_opaque(o, 0, v3(0.8, 0.8, 0.8), 0.3, 40, 0);
    emit_opaque(o, 1, v3(0.6, 0.6, 0.65), 0.3, 40, 0.2);
    emit_palette(o, r, 2, 6);
    for (i = 0; i < 8; i++)
        for (j = 0; j < 8; j++) {
            V3 c = hsv(rng_u01(r), 0.7, 1.0);
            V3 p = v3(-S + S * (2 * i + 1) / 8.0 + rng_range(r, -1, 1), rng_range(r, 3.5, 5.5),
                      -S + S * (2 * j + 1) / 8.0 + rng_range(r, -1, 1));
            emit_light(o, p, v3_scale(c, 13000));
        }
    for (i = 0; i < g; i++)
        for (j = 0; j < g; j++)
            emit_floor(o, -S + 2 * S * i / g, -S + 2 * S * j / g, -S + 2 * S * (i + 1) / g,
                       -S + 2 * S * (j + 1) / g, 0, (i + j) % 2);
    for (i = 0; i < 5; i++)
        for (j = 0; j < 5; j++) {
            double x = -16 + 8 * i, z = -16 + 8 * j;
            if ((i + j) % 2)
                emit_box(o, v3(x - 1, 0, z - 1), v3(x + 1, rng_range(r, 1.5, 3.0), z + 1),
                         2 + (i + j) % 6);
            else if (emit_icosphere(o, v3(x, 1.2, z), 1.2, (int)scaled(4 * sqrt(scale), 1, 1),
                                    2 + (i * 5 + j) % 6) != 0)
                return -1;
        }
    return 0;
}

static int gen_multicam(Out *o, Rng *r, double scale)
{
    unsigned long nb = (unsigned long)scaled(15000, scale, 4), ns = (unsigned long)scaled(120000, scale, 4), i;
    double S = 200;
    unsigned long side = (unsigned long)ceil(sqrt((double)nb));
    double cell = 2 * S / side, zs = -S + cell * (8 * floor(side / 16.0) + 0.5);
    out_printf(o, "# multicam: a city of %lu boxes and %lu spheres, 4 cameras\n", nb, ns);
    emit_global(o, 2, v3(120, 150, 200), v3(50, 50, 55));
    emit_camera(o, 0, v3(-150, 160, 180), v3(0, 0, 0), 45);            /* aerial */
    emit_camera(o, 1, v3(-S - 3, 3.5, zs), v3(0, 8, zs), 55);          /* down a street */
    emit_camera(o, 2, v3(40, 25, 40), v3(10, 2, 10), 50);              /* close up */
    emit_camera(o, 3, v3(240, 45, -240), v3(0, 0, 0), 32);            /* from afar */
    emit_opaque(o, 0, v3(0.45, 0.45, 0.45), 0, 1, 0);
    emit_palette(o, r, 1, 7);
    emit_light_e(o, v3(900, 1400, 600), v3(1, 0.95, 0.85), 180, 1700);
    emit_light_e(o, v3(-800, 600, -400), v3(0.5, 0.6, 0.9), 60, 1000);
    emit_floor(o, -2 * S, -2 * S, 2 * S, 2 * S, 0, 0);
    for (i = 0; i < nb; i++) {   /* boxes on a block grid, every 8th row and column low: streets */
        double cx = -S + cell * (i % side + 0.5), cz = -S + cell * (i / side + 0.5);
        double w = cell * rng_range(r, 0.25, 0.42), dd = cell * rng_range(r, 0.25, 0.42);
        double hgt = 2 + 30 * pow(rng_u01(r), 3.0);
        if (i % side % 8 == 0 || i / side % 8 == 0) hgt = 0.3;
        emit_box(o, v3(cx - w, 0, cz - dd), v3(cx + w, hgt, cz + dd), 1 + (int)(i % 7));
    }
    for (i = 0; i < ns; i++) {
        double rad = rng_range(r, 0.15, 0.6);
        V3 c = v3(rng_range(r, -S, S), rng_u01(r) < 0.7 ? rad : rng_range(r, 5, 45),
                  rng_range(r, -S, S));
        emit_sphere(o, c, rad, 1 + (int)rng_below(r, 7));
    }
    return 0;
}

/* ------------------------------------------------------------------ */

typedef struct Gen {
    const char *name;
    int (*fn)(Out *, Rng *, double);
} Gen;

static const Gen gens[] = {
    {"spheres10k", gen_spheres10k},   {"spheres1m", gen_spheres1m},
    {"icosphere", gen_icosphere},     {"terrain", gen_terrain},
    {"random_tris", gen_random_tris}, {"teapot_stadium", gen_teapot_stadium},
    {"glass_room", gen_glass_room},   {"mirrors", gen_mirrors},
    {"lights64", gen_lights64},       {"multicam", gen_multicam},
};
#define NGENS (sizeof gens / sizeof gens[0])

static void usage(FILE *f)
{
    size_t i;
    fprintf(f, "usage: gen [-s SCALE] OUTDIR [SCENE...]\nscenes:");
    for (i = 0; i < NGENS; i++) fprintf(f, " %s", gens[i].name);
    fprintf(f, "\n");
}

int main(int argc, char **argv)
{
    double scale = 1.0;
    int a = 1, status = 0;
    size_t i;
    const char *dir;
    while (a < argc && argv[a][0] == '-') {
        if (!strcmp(argv[a], "-h") || !strcmp(argv[a], "--help")) {
            usage(stdout);
            return 0;
        } else if (!strcmp(argv[a], "-s") && a + 1 < argc) {
            char *end;
            errno = 0;
            scale = strtod(argv[a + 1], &end);
            if (end == argv[a + 1] || *end || errno || !(scale > 0 && scale <= 100)) {
                fprintf(stderr, "gen: error: -s: expected a number in (0, 100], found '%s'\n",
                        argv[a + 1]);
                return 2;
            }
            a += 2;
        } else if (!strcmp(argv[a], "--")) {
            a++;
            break;
        } else {
            fprintf(stderr, "gen: error: unknown option '%s'\n", argv[a]);
            usage(stderr);
            return 2;
        }
    }
    if (a >= argc) {
        usage(stderr);
        return 2;
    }
    dir = argv[a++];
    for (i = (size_t)a; i < (size_t)argc; i++) {
        size_t k;
        for (k = 0; k < NGENS && strcmp(argv[i], gens[k].name); k++) {
        }
        if (k == NGENS) {
            fprintf(stderr, "gen: error: unknown scene '%s'\n", argv[i]);
            usage(stderr);
            return 2;
        }
    }
    for (i = 0; i < NGENS; i++) {
        Out o;
        Rng r;
        int k, want = a >= argc;
        for (k = a; k < argc; k++) want |= !strcmp(argv[k], gens[i].name);
        if (!want) continue;
        if (out_open(&o, dir, gens[i].name) != 0) {
            status = 1;
            continue;
        }
        rng_seed(&r, gens[i].name);
        if (gens[i].fn(&o, &r, scale) != 0 && !o.err) o.err = ENOMEM;
        if (out_close(&o) != 0) status = 1;
        if (fflush(stdout) != 0) status = 1;
    }
    return status;
}
