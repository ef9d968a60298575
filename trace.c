/* trace.c - primary rays with clipping, Blinn-Phong shading, shadows,
 * reflection and refraction (SPEC §5, §6, §7). */
#include "trace.h"

#include <math.h>
#include <string.h>

/* §6: secondary rays start off the surface by 2^-19 of the largest
 * coordinate of a hit triangle and its hit point (16 float ulps), and by
 * 2^-30 of |centre| + radius for spheres - but never less than what the
 * float triangles near a sphere's hit point can resolve, 2^-25 of it. */
#define TRI_EPS   (1.0 / 524288.0)
#define SPH_EPS   (1.0 / 1073741824.0)
#define NEAR_EPS  (1.0 / 33554432.0)
/* a shadow ray stops just short of its light */
#define SHADOW_END (1.0 - 1.0 / 8388608.0)

/* §7 recursion: each level of trace_ray and shade sits on the worker's stack,
 * up to TRACE_MAX_NESTING of them; what they call and leave (the direct
 * light, with its shadow ray) is kept out of their frames. */
#if defined(__GNUC__)
#define NOINLINE __attribute__((noinline))
#else
#define NOINLINE
#endif

#define TRACE_HINTS 256
/* Tiles of pixels shade together: the shadow rays of their primary hits
 * to each of the first TRACE_BUNDLED lights go as one bundle. */
#define TRACE_TILE_W  8
#define TRACE_TILE_H  TRACE_BAND
#define TRACE_BUNDLED 64

typedef struct Tracer {
    const Scene *sc;
    const Grid  *g;
    uint64_t     rays;
    uint32_t     hint[TRACE_HINTS];   /* blocker of light j's last shadow ray, or none; slot j % TRACE_HINTS */
} Tracer;

/* A hit ready for shading. */
typedef struct Surface {
    Vec3     p, n;          /* point, outward unit normal */
    double   t, eps;        /* distance (refined), offset for new rays */
    uint32_t mat;
} Surface;

void view_init(View *view, const Scene *sc, const Camera *cam, int spp)
{
    Vec3 w;
    view->cam = cam;
    view->width = sc->width;
    view->height = sc->height;
    view->side = trace_spp_side(spp);
    view->e = v3_load(cam->pos);
    view->g = v3_norm(v3_load(cam->gaze));
    w = v3_scale(view->g, -1);
    view->u = v3_norm(v3_cross(v3_load(cam->up), w));
    view->v = v3_cross(w, view->u);
}

Vec3 view_ray(const View *view, int i, int j, int a, int b)
{
    const Camera *c = view->cam;
    /* §9: i + 0.5 becomes i + (a + 0.5) / k, which is i + 0.5 at k = 1 */
    double x = i + (a + 0.5) / view->side, y = j + (b + 0.5) / view->side;
    double su = c->left + (c->right - c->left) * x / view->width;
    double sv = c->top - (c->top - c->bottom) * y / view->height;
    Vec3 d = v3_add(v3_add(v3_scale(view->u, su), v3_scale(view->v, sv)),
                    v3_scale(view->g, c->distance));
    return v3_norm(d);
}

static NOINLINE void surface_at(const Tracer *tr, const Ray *ray, const Hit *h, Surface *s)
{
    const Scene *sc = tr->sc;
    if (h->prim < sc->ntri) {
        const float *v = sc->tri_v + 9 * (size_t)h->prim;
        Vec3 a = v3(v[0], v[1], v[2]), b = v3(v[3], v[4], v[5]), c = v3(v[6], v[7], v[8]);
        Vec3 n = v3_cross(v3_sub(b, a), v3_sub(c, a));
        double den = v3_dot(ray->d, n), m;
        s->t = h->t;
        if (den != 0) {     /* the float distance, refined in double */
            double t = v3_dot(v3_sub(a, ray->o), n) / den;
            if (isfinite(t) && t > 0) s->t = t;
        }
        s->p = v3_madd(ray->o, ray->d, s->t);
        s->n = v3_norm(n);
        s->mat = sc->tri_mat[h->prim];
        m = v3_maxabs(a);
        if (v3_maxabs(b) > m) m = v3_maxabs(b);
        if (v3_maxabs(c) > m) m = v3_maxabs(c);
        if (v3_maxabs(s->p) > m) m = v3_maxabs(s->p);
        s->eps = TRI_EPS * m;
    } else {
        uint32_t k = h->prim - sc->ntri;
        Vec3 c = v3(sc->sph_x[k], sc->sph_y[k], sc->sph_z[k]);
        double r = sc->sph_r[k], near;
        s->t = h->t;
        s->p = v3_madd(ray->o, ray->d, s->t);
        s->n = v3_scale(v3_sub(s->p, c), 1.0 / r);
        s->mat = sc->sph_mat[k];
        s->eps = SPH_EPS * (v3_maxabs(c) + r);
        near = NEAR_EPS * v3_maxabs(s->p);
        if (s->eps < near) s->eps = near;
    }
    if (!(s->eps > 0)) s->eps = 1e-300;
}

/* §7 refract(d, n, eta) with n facing the ray; 0 on total internal reflection */
static int refract(Vec3 d, Vec3 n, double eta, Vec3 *out)
{
    double c = -v3_dot(d, n);
    double q = 1 - eta * eta * (1 - c * c);
    if (q < 0) return 0;
    *out = v3_norm(v3_add(v3_scale(d, eta), v3_scale(n, eta * c - sqrt(q))));
    return 1;
}

/* A hit a tile found before shading it (defined with the tiles). */
typedef struct TileHit TileHit;

static Vec3 shade(Tracer *tr, const Ray *ray, const Surface *s, int k, int level,
                  const Vec3 *bundled, const TileHit *refl);

/* x^e for the Blinn-Phong factor, x in [0, 1]: whole exponents up to 4096
 * (the usual ones) by repeated squaring, a few ulps from pow and several
 * times faster; the rest by pow. 0^0 is 1 either way (§7). */
static double spec_pow(double x, double e)
{
    double r = 1;
    unsigned n;
    if (!(e >= 0 && e <= 4096) || e != (double)(unsigned)e) return pow(x, e);
    for (n = (unsigned)e; n > 0; n >>= 1) {
        if (n & 1) r *= x;
        x *= x;
    }
    return r;
}

/* RAY's nearest hit, ready for shading: 1 and *S, or 0 (the background) */
static int cast(Tracer *tr, const Ray *ray, Surface *s)
{
    Hit h;
    if (!grid_nearest(tr->g, ray, 0, INFINITY, &h)) return 0;
    surface_at(tr, ray, &h, s);
    return 1;
}

static Vec3 trace_ray(Tracer *tr, Vec3 o, Vec3 d, int k, int level)
{
    Ray ray;
    Surface s;
    if (level > TRACE_MAX_NESTING) return v3(0, 0, 0);
    ray_init(&ray, o, d);
    tr->rays++;
    if (!cast(tr, &ray, &s)) return v3_load(tr->sc->background);
    return shade(tr, &ray, &s, k, level, NULL, NULL);
}

/* §7: the light LT reaching S, whose normal facing the ray is NF: its unit
 * direction *L, squared distance *R2 and NF . L; 0 when it gives none (S
 * at the light, or facing away: no shadow ray) */
static int light_at(const Light *lt, const Surface *s, Vec3 nf, Vec3 *l, double *r2, double *ndl)
{
    Vec3 lv = v3_sub(v3_load(lt->pos), s->p);
    double r;
    *r2 = v3_dot(lv, lv);
    r = sqrt(*r2);
    if (!(r > 0)) return 0;
    *l = v3_scale(lv, 1.0 / r);
    *ndl = v3_dot(nf, *l);
    return *ndl > 0;
}

/* the shadow ray from PO to the light LT and the end of its range; 0 when
 * PO is at the light (no ray: nothing can block it) */
static int shadow_ray(const Light *lt, Vec3 po, Ray *ray, double *tmax)
{
    Vec3 sv = v3_sub(v3_load(lt->pos), po);
    double sd = v3_len(sv);
    if (!(sd > 0)) return 0;
    ray_init(ray, po, v3_scale(sv, 1.0 / sd));
    *tmax = sd * SHADOW_END;
    return 1;
}

/* §7's term of light LT, reaching a surface of material M along unit L
 * (squared distance R2, NF . L = NDL; NF its normal facing the viewer,
 * VIEW the unit direction to the viewer), added to *SUM */
static void add_light(const Material *m, const Light *lt, Vec3 l, double r2, double ndl, Vec3 nf,
                      Vec3 view, Vec3 *sum)
{
    Vec3 E = v3_scale(v3_load(lt->intensity), 1.0 / (4 * VEC_PI * r2));
    *sum = v3_add(*sum, v3_scale(v3_mul(v3_load(m->diffuse), E), ndl));
    if (m->specular_on) {
        Vec3 hv = v3_norm(v3_add(l, view));
        double ndh = v3_dot(nf, hv);
        if (ndh < 0) ndh = 0;
        if (ndh > 1) ndh = 1;                 /* rounding; pow must not blow up */
        *sum = v3_add(*sum, v3_scale(v3_mul(v3_load(m->specular), E), spec_pow(ndh, m->spec_exp)));
    }
}

/* the direct light of every point light at S, seen along D: §7's sum; PO
 * is S's point moved off the surface along NF, where shadow rays start.
 * BUNDLED, where a tile found the shadows of the first TRACE_BUNDLED
 * lights: the sum of their terms, in order; the rest are cast here. */
static NOINLINE Vec3 direct_light(Tracer *tr, const Material *m, const Surface *s, Vec3 po,
                                  Vec3 d, Vec3 nf, const Vec3 *bundled)
{
    const Scene *sc = tr->sc;
    Vec3 L = v3(0, 0, 0), view = v3_scale(d, -1);
    uint32_t j = 0;
    if (bundled != NULL) {
        L = *bundled;
        j = TRACE_BUNDLED;
    }
    for (; j < sc->nlight; j++) {
        const Light *lt = &sc->light[j];
        Vec3 l;
        Ray shadow;
        double r2, ndl, tmax;
        if (!light_at(lt, s, nf, &l, &r2, &ndl)) continue;
        if (shadow_ray(lt, po, &shadow, &tmax)) {
            tr->rays++;
            if (grid_any_hint(tr->g, &shadow, 0, tmax, &tr->hint[j % TRACE_HINTS])) continue;
        }
        add_light(m, lt, l, r2, ndl, nf, view, &L);
    }
    return L;
}

/* S's normal facing a ray along D, and D . that normal (exactly) */
static Vec3 facing(Vec3 d, const Surface *s, double *dnf)
{
    double dn = v3_dot(d, s->n);
    *dnf = dn < 0 ? dn : -dn;
    return dn < 0 ? s->n : v3_scale(s->n, -1);
}

/* whether shade lights S, seen along D, by its own point lights: entering,
 * or opaque; a ray leaving a transparent object is not shaded (§7) */
static int lit_side(const Material *m, Vec3 d, const Surface *s)
{
    return v3_dot(d, s->n) < 0 || !m->transparent;
}

/* the mirror direction of D off a surface of normal NF facing it, D . NF
 * being DNF */
static Vec3 reflect_dir(Vec3 d, Vec3 nf, double dnf)
{
    return v3_norm(v3_madd(d, nf, -2 * dnf));
}

static NOINLINE Vec3 shade_found(Tracer *tr, const TileHit *p, int k, int level);

/* BUNDLED and REFL: what a tile found for its primary hit S (or NULL): the
 * light of its first lights (direct_light), the hit of its reflection */
static Vec3 shade(Tracer *tr, const Ray *ray, const Surface *s, int k, int level,
                  const Vec3 *bundled, const TileHit *refl)
{
    const Scene *sc = tr->sc;
    const Material *m = &sc->mat[s->mat];
    Vec3 d = ray->d, L, t;
    double dnf;
    Vec3 nf = facing(d, s, &dnf);
    if (lit_side(m, d, s)) {
        Vec3 po = v3_madd(s->p, nf, s->eps);
        L = v3_add(v3_mul(v3_load(m->ambient), v3_load(sc->ambient)),
                   direct_light(tr, m, s, po, d, nf, bundled));
        if (k < sc->max_depth && m->reflective) {
            Vec3 c = refl != NULL ? shade_found(tr, refl, k + 1, level + 1)
                                  : trace_ray(tr, po, reflect_dir(d, nf, dnf), k + 1, level + 1);
            L = v3_add(L, v3_mul(v3_load(m->reflection), c));
        }
        if (m->transparent && k < sc->max_depth && refract(d, nf, 1.0 / m->refr_index, &t)) {
            Vec3 c = trace_ray(tr, v3_madd(s->p, nf, -s->eps), t, k + 1, level + 1);
            Vec3 pass = v3(1 - m->attenuation[0], 1 - m->attenuation[1], 1 - m->attenuation[2]);
            L = v3_add(L, v3_mul(pass, c));
        }
        return L;
    }
    /* exiting a transparent object: no local shading, same depth (§7) */
    if (!refract(d, nf, m->refr_index, &t)) return v3(0, 0, 0);
    return trace_ray(tr, v3_madd(s->p, nf, -s->eps), t, k, level + 1);
}

/* §5: the nearest hit whose depth along the view axis is in [near, far];
 * a hit in front of the near plane is skipped and the ray goes on, past at
 * most MAX_RECASTS of them (then the background, as for a miss). 1 and
 * *RAY, *S: the surface to shade; 0: the background. */
#define MAX_RECASTS 64
static int primary_hit(Tracer *tr, const View *view, const Ray *ray, double tstart, Surface *s)
{
    const Camera *c = view->cam;
    double dg = v3_dot(ray->d, view->g);
    double tlo = c->near_clip / dg, thi = c->far_clip / dg;
    Hit h;
    int iter;
    tr->rays++;                                  /* re-casts count once */
    for (iter = 0; iter < MAX_RECASTS; iter++) {
        double depth;
        if (!grid_nearest_from(tr->g, ray, tlo, thi, tstart, &h)) break;
        surface_at(tr, ray, &h, s);
        depth = s->t * dg;
        if (depth < c->near_clip) {
            tlo = h.t;
            continue;
        }
        if (depth > c->far_clip) break;
        return 1;
    }
    return 0;
}

static void tracer_init(Tracer *tr, const Scene *sc, const Grid *g)
{
    uint32_t n = sc->nlight < TRACE_HINTS ? sc->nlight : TRACE_HINTS;
    tr->sc = sc;
    tr->g = g;
    tr->rays = 0;
    memset(tr->hint, 0xff, n * sizeof tr->hint[0]);     /* no blocker yet */
}

/* §9: the mean of a pixel's samples, SUM being their sum */
static Vec3 sample_mean(const View *view, Vec3 sum)
{
    double n = (double)view->side * view->side;
    return v3(sum.x / n, sum.y / n, sum.z / n);
}

/* the radiance of sample (a, b) of pixel (i, j), by single rays */
static Vec3 trace_sample(Tracer *tr, const View *view, int i, int j, int a, int b)
{
    Ray ray;
    Surface s;
    ray_init(&ray, view->e, view_ray(view, i, j, a, b));
    if (primary_hit(tr, view, &ray, 0, &s)) return shade(tr, &ray, &s, 0, 0, NULL, NULL);
    return v3_load(tr->sc->background);
}

Vec3 trace_pixel(const Scene *sc, const Grid *g, const View *view, int i, int j,
                 uint64_t *rays)
{
    Tracer tr;
    Vec3 L;
    int a, b;
    tracer_init(&tr, sc, g);
    if (view->side == 1) {
        L = trace_sample(&tr, view, i, j, 0, 0);
    } else {
        L = v3(0, 0, 0);
        for (b = 0; b < view->side; b++)
            for (a = 0; a < view->side; a++) L = v3_add(L, trace_sample(&tr, view, i, j, a, b));
        L = sample_mean(view, L);
    }
    *rays += tr.rays;
    return L;
}

/* A hit of one of a tile's rays, between its query and its shading. */
struct TileHit {
    Ray      ray;
    Surface  s;
    Vec3     po, nf;        /* where its shadow rays start; its normal, facing the ray */
    double   dnf;           /* ray . nf */
    int      hit, lit;      /* a surface to shade; lit by its own point lights */
    Vec3     bundled;       /* the terms of the lights j < TRACE_BUNDLED not blocked */
};

/* A tile's pixel: its primary hit, and, where that is a mirror, the hit
 * of the reflection, the first ray its shading casts. */
typedef struct Pixel {
    TileHit at[2];
    int   reflects;         /* at[1] is set */
} Pixel;

/* P, the reflection of a tile's primary hit, found for the tile, shaded
 * as trace_ray would at depth K */
static NOINLINE Vec3 shade_found(Tracer *tr, const TileHit *p, int k, int level)
{
    if (!p->hit) return v3_load(tr->sc->background);
    return shade(tr, &p->ray, &p->s, k, level, &p->bundled, NULL);
}

/* P's hit (P->hit, P->ray and P->s set) made ready for its shadow rays */
static void point_ready(const Scene *sc, TileHit *p)
{
    p->lit = p->hit && lit_side(&sc->mat[p->s.mat], p->ray.d, &p->s);
    p->bundled = v3(0, 0, 0);
    if (p->lit) {
        p->nf = facing(p->ray.d, &p->s, &p->dnf);
        p->po = v3_madd(p->s.p, p->nf, p->s.eps);
    }
}

/* The shadow rays to light J of the tile's lit points of one kind (AT:
 * primary hits, or their reflections' hits), as one bundle; the light's
 * term is added to the first lights' sum of each point it reaches, as
 * direct_light adds it, light by light in order. */
static void tile_shadows(Tracer *tr, Pixel *px, int n, uint32_t j, int at)
{
    const Scene *sc = tr->sc;
    const Light *lt = &sc->light[j];
    Ray ray[GRID_BUNDLE_MAX];
    Vec3 l[GRID_BUNDLE_MAX];
    double tmax[GRID_BUNDLE_MAX], r2[GRID_BUNDLE_MAX], ndl[GRID_BUNDLE_MAX];
    unsigned char blocked[GRID_BUNDLE_MAX];
    int who[GRID_BUNDLE_MAX], rayof[GRID_BUNDLE_MAX], nr = 0, nl = 0, k;
    for (k = 0; k < n; k++) {
        const TileHit *p = &px[k].at[at];
        if ((at && !px[k].reflects) || !p->lit || !light_at(lt, &p->s, p->nf, &l[nl], &r2[nl], &ndl[nl]))
            continue;
        /* a point at the light has no shadow ray: nothing blocks it */
        rayof[nl] = shadow_ray(lt, p->po, &ray[nr], &tmax[nr]) ? nr++ : -1;
        who[nl++] = k;
    }
    if (nr > 0) {
        tr->rays += (uint64_t)nr;
        grid_any_bundle(tr->g, ray, tmax, nr, v3_load(lt->pos), &tr->hint[j % TRACE_HINTS], blocked);
    }
    for (k = 0; k < nl; k++) {
        TileHit *p = &px[who[k]].at[at];
        if (rayof[k] >= 0 && blocked[rayof[k]]) continue;
        add_light(&sc->mat[p->s.mat], lt, l[k], r2[k], ndl[k], p->nf, v3_scale(p->ray.d, -1), &p->bundled);
    }
}

/* The samples [sx, sx + w) of sample rows [sy, sy + h) of the block of
 * pixels whose top left pixel is (X0, Y0), counting samples from that
 * pixel's first, into OUT (row after row, STRIDE apart): primary hits
 * first, and the hits of their reflections, then the shadow rays of both
 * kinds to the first lights by bundles, then the shading, which reads those
 * and casts everything else as single rays. At one sample a pixel, the
 * samples are the pixels. */
static void trace_tile(Tracer *tr, const View *view, int x0, int y0, int sx, int sy, int w, int h,
                       Vec3 *out, size_t stride)
{
    const int side = view->side;
    const Scene *sc = tr->sc;
    Pixel px[TRACE_TILE_W * TRACE_TILE_H];
    uint32_t nb = sc->nlight < TRACE_BUNDLED ? sc->nlight : TRACE_BUNDLED, j;
    Ray eye[TRACE_TILE_W * TRACE_TILE_H];
    double tstart[TRACE_TILE_W * TRACE_TILE_H];
    int n = w * h, k, nrefl = 0;
    if (n <= 0) return;
    /* the primary rays pass the empty cells before the scene together */
    for (k = 0; k < n; k++) {
        int cx = sx + k % w, cy = sy + k / w;
        ray_init(&eye[k], view->e, view_ray(view, x0 + cx / side, y0 + cy / side, cx % side, cy % side));
    }
    grid_empty_start(tr->g, eye, n, tstart);
    for (k = 0; k < n; k++) {
        TileHit *p = &px[k].at[0];
        p->ray = eye[k];
        p->hit = primary_hit(tr, view, &p->ray, tstart[k], &p->s);
        point_ready(sc, p);
        /* shade's first ray here: its reflection (§7), at depth 1 */
        px[k].reflects = p->lit && sc->max_depth > 0 && sc->mat[p->s.mat].reflective;
        if (px[k].reflects) {
            TileHit *q = &px[k].at[1];
            ray_init(&q->ray, p->po, reflect_dir(p->ray.d, p->nf, p->dnf));
            tr->rays++;
            q->hit = cast(tr, &q->ray, &q->s);
            point_ready(sc, q);
            nrefl++;
        }
    }
    for (j = 0; j < nb; j++) {
        tile_shadows(tr, px, n, j, 0);
        if (nrefl > 0) tile_shadows(tr, px, n, j, 1);
    }
    for (k = 0; k < n; k++) {
        const TileHit *p = &px[k].at[0];
        Vec3 L = v3_load(sc->background);
        if (p->hit) L = shade(tr, &p->ray, &p->s, 0, 0, &p->bundled, px[k].reflects ? &px[k].at[1] : NULL);
        out[(size_t)(k / w) * stride + (size_t)(k % w)] = L;
    }
}

/* The radiance of pixels [x0, x0 + w) of rows [y0, y0 + h), at most a
 * tile's, into L (row after row). Their samples go through tiles of
 * TRACE_TILE_W x TRACE_TILE_H samples, a band of sample rows at a time,
 * and each band is added to the pixels' sums sample row by sample row,
 * left to right: the order trace_pixel sums in, whatever the tiles. */
static void trace_block(Tracer *tr, const View *view, int x0, int y0, int w, int h, Vec3 *L)
{
    const int side = view->side, sw = w * side, sh = h * side;
    Vec3 band[TRACE_TILE_H * TRACE_TILE_W * TRACE_MAX_SIDE];
    int sx, sy, r, c, k;
    if (side == 1) {
        trace_tile(tr, view, x0, y0, 0, 0, w, h, L, (size_t)w);
        return;
    }
    for (k = 0; k < w * h; k++) L[k] = v3(0, 0, 0);
    for (sy = 0; sy < sh; sy += TRACE_TILE_H) {
        const int bh = sh - sy < TRACE_TILE_H ? sh - sy : TRACE_TILE_H;
        for (sx = 0; sx < sw; sx += TRACE_TILE_W) {
            const int tw = sw - sx < TRACE_TILE_W ? sw - sx : TRACE_TILE_W;
            trace_tile(tr, view, x0, y0, sx, sy, tw, bh, band + sx, (size_t)sw);
        }
        for (r = 0; r < bh; r++)
            for (c = 0; c < sw; c++) {
                Vec3 *sum = &L[(sy + r) / side * w + c / side];
                *sum = v3_add(*sum, band[r * sw + c]);
            }
    }
    for (k = 0; k < w * h; k++) L[k] = sample_mean(view, L[k]);
}

void trace_rows(const Scene *sc, const Grid *g, const View *view, int y0, int y1,
                unsigned char *rgb, uint64_t *rays)
{
    const size_t stride = (size_t)view->width * 3;
    Tracer tr;
    int x, y;
    tracer_init(&tr, sc, g);
    for (y = y0; y < y1; y += TRACE_TILE_H) {
        const int h = y1 - y < TRACE_TILE_H ? y1 - y : TRACE_TILE_H;
        for (x = 0; x < view->width; x += TRACE_TILE_W) {
            const int w = view->width - x < TRACE_TILE_W ? view->width - x : TRACE_TILE_W;
            Vec3 L[TRACE_TILE_W * TRACE_TILE_H];
            int k;
            trace_block(&tr, view, x, y, w, h, L);
            for (k = 0; k < w * h; k++) {
                unsigned char *o = rgb + (size_t)(y - y0 + k / w) * stride + (size_t)(x + k % w) * 3;
                o[0] = trace_to_byte(L[k].x);
                o[1] = trace_to_byte(L[k].y);
                o[2] = trace_to_byte(L[k].z);
            }
        }
    }
    *rays += tr.rays;
}
