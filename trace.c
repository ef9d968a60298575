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

void view_init(View *view, const Scene *sc, const Camera *cam)
{
    Vec3 w;
    view->cam = cam;
    view->width = sc->width;
    view->height = sc->height;
    view->e = v3_load(cam->pos);
    view->g = v3_norm(v3_load(cam->gaze));
    w = v3_scale(view->g, -1);
    view->u = v3_norm(v3_cross(v3_load(cam->up), w));
    view->v = v3_cross(w, view->u);
}

Vec3 view_ray(const View *view, int i, int j)
{
    const Camera *c = view->cam;
    double su = c->left + (c->right - c->left) * (i + 0.5) / view->width;
    double sv = c->top - (c->top - c->bottom) * (j + 0.5) / view->height;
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

static Vec3 shade(Tracer *tr, const Ray *ray, const Surface *s, int k, int level);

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

static Vec3 trace_ray(Tracer *tr, Vec3 o, Vec3 d, int k, int level)
{
    Ray ray;
    Hit h;
    Surface s;
    if (level > TRACE_MAX_NESTING) return v3(0, 0, 0);
    ray_init(&ray, o, d);
    tr->rays++;
    if (!grid_nearest(tr->g, &ray, 0, INFINITY, &h)) return v3_load(tr->sc->background);
    surface_at(tr, &ray, &h, &s);
    return shade(tr, &ray, &s, k, level);
}

/* the direct light of every point light at S, seen along D: §7's sum; PO
 * is S's point moved off the surface along NF, where shadow rays start */
static NOINLINE Vec3 direct_light(Tracer *tr, const Material *m, const Surface *s, Vec3 po,
                                  Vec3 d, Vec3 nf)
{
    const Scene *sc = tr->sc;
    Vec3 L = v3(0, 0, 0), view = v3_scale(d, -1);
    Vec3 kd = v3_load(m->diffuse), ks = v3_load(m->specular);
    uint32_t j;
    for (j = 0; j < sc->nlight; j++) {
        const Light *lt = &sc->light[j];
        Vec3 x = v3_load(lt->pos), lv = v3_sub(x, s->p), l, sv, E;
        double r2 = v3_dot(lv, lv), r = sqrt(r2), ndl, sd;
        if (!(r > 0)) continue;
        l = v3_scale(lv, 1.0 / r);
        ndl = v3_dot(nf, l);
        if (!(ndl > 0)) continue;                 /* facing away: no ray */
        sv = v3_sub(x, po);
        sd = v3_len(sv);
        if (sd > 0) {
            Ray shadow;
            ray_init(&shadow, po, v3_scale(sv, 1.0 / sd));
            tr->rays++;
            if (grid_any_hint(tr->g, &shadow, 0, sd * SHADOW_END, &tr->hint[j % TRACE_HINTS]))
                continue;
        }
        E = v3_scale(v3_load(lt->intensity), 1.0 / (4 * VEC_PI * r2));
        L = v3_add(L, v3_scale(v3_mul(kd, E), ndl));
        if (m->specular_on) {
            Vec3 hv = v3_norm(v3_add(l, view));
            double ndh = v3_dot(nf, hv);
            if (ndh < 0) ndh = 0;
            if (ndh > 1) ndh = 1;                 /* rounding; pow must not blow up */
            L = v3_add(L, v3_scale(v3_mul(ks, E), spec_pow(ndh, m->spec_exp)));
        }
    }
    return L;
}

static Vec3 shade(Tracer *tr, const Ray *ray, const Surface *s, int k, int level)
{
    const Scene *sc = tr->sc;
    const Material *m = &sc->mat[s->mat];
    Vec3 d = ray->d, L, t;
    double dn = v3_dot(d, s->n), dnf = dn < 0 ? dn : -dn;    /* d . nf, exactly */
    Vec3 nf = dn < 0 ? s->n : v3_scale(s->n, -1);
    if (dn < 0 || !m->transparent) {          /* entering, or opaque */
        Vec3 po = v3_madd(s->p, nf, s->eps);
        L = v3_add(v3_mul(v3_load(m->ambient), v3_load(sc->ambient)),
                   direct_light(tr, m, s, po, d, nf));
        if (k < sc->max_depth && m->reflective) {
            Vec3 rd = v3_norm(v3_madd(d, nf, -2 * dnf));
            Vec3 c = trace_ray(tr, po, rd, k + 1, level + 1);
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
 * most MAX_RECASTS of them (then the background, as for a miss). */
#define MAX_RECASTS 64
static Vec3 primary(Tracer *tr, const View *view, Vec3 d)
{
    const Camera *c = view->cam;
    double dg = v3_dot(d, view->g);
    double tlo = c->near_clip / dg, thi = c->far_clip / dg;
    Ray ray;
    Hit h;
    Surface s;
    int iter;
    ray_init(&ray, view->e, d);
    tr->rays++;                                  /* re-casts count once */
    for (iter = 0; iter < MAX_RECASTS; iter++) {
        double depth;
        if (!grid_nearest(tr->g, &ray, tlo, thi, &h)) break;
        surface_at(tr, &ray, &h, &s);
        depth = s.t * dg;
        if (depth < c->near_clip) {
            tlo = h.t;
            continue;
        }
        if (depth > c->far_clip) break;
        return shade(tr, &ray, &s, 0, 0);
    }
    return v3_load(tr->sc->background);
}

static void tracer_init(Tracer *tr, const Scene *sc, const Grid *g)
{
    uint32_t n = sc->nlight < TRACE_HINTS ? sc->nlight : TRACE_HINTS;
    tr->sc = sc;
    tr->g = g;
    tr->rays = 0;
    memset(tr->hint, 0xff, n * sizeof tr->hint[0]);     /* no blocker yet */
}

Vec3 trace_pixel(const Scene *sc, const Grid *g, const View *view, int i, int j,
                 uint64_t *rays)
{
    Tracer tr;
    Vec3 L;
    tracer_init(&tr, sc, g);
    L = primary(&tr, view, view_ray(view, i, j));
    *rays += tr.rays;
    return L;
}

void trace_rows(const Scene *sc, const Grid *g, const View *view, int y0, int y1,
                unsigned char *rgb, uint64_t *rays)
{
    Tracer tr;
    int i, j;
    tracer_init(&tr, sc, g);
    for (j = y0; j < y1; j++) {
        for (i = 0; i < view->width; i++) {
            Vec3 L = primary(&tr, view, view_ray(view, i, j));
            rgb[0] = trace_to_byte(L.x);
            rgb[1] = trace_to_byte(L.y);
            rgb[2] = trace_to_byte(L.z);
            rgb += 3;
        }
    }
    *rays += tr.rays;
}
