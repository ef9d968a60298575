/* scene.c - the scene reader's entries: each entry read into the Scene, the
 * checks that span entries, scene_free (SPEC §3, §4). How the bytes arrive
 * is scene_read.c's; the fields and messages are scene_lex.c's. */
#include "scene_impl.h"

#include <math.h>
#include <stdarg.h>
#include <stdlib.h>

#include "mem.h"
#include "vec.h"

/* ------------------------------------------------------------------ */
/* growth                                                              */

/* P resized to N elements of SIZE bytes; on overflow or allocation failure
 * P itself, with *FAIL set (and then every later call is a no-op) */
static void *resized(void *p, size_t n, size_t size, int *fail)
{
    void *q;
    if (*fail) return p;
    if (n == 0 || n > SIZE_MAX / size || (q = mem_realloc(p, n * size)) == NULL) {
        *fail = 1;
        return p;
    }
    return q;
}

/* room for one more element when COUNT == *CAP: doubles *CAP; -1 when
 * it cannot grow (a part's slices cannot) */
static int next_cap(const Builder *b, size_t count, size_t *cap, size_t *newcap)
{
    if (count < *cap) return 0;
    if (b->fixed || *cap > (size_t)UINT32_MAX / 2) return -1;      /* counts are uint32_t */
    *newcap = *cap ? *cap * 2 : 64;
    return 1;
}

/* The arrays of each kind resized to N elements (N > 0); *FAIL as for
 * resized */
static void grow_spheres(Scene *sc, size_t n, int *fail)
{
    sc->sph_x = resized(sc->sph_x, n, sizeof *sc->sph_x, fail);
    sc->sph_y = resized(sc->sph_y, n, sizeof *sc->sph_y, fail);
    sc->sph_z = resized(sc->sph_z, n, sizeof *sc->sph_z, fail);
    sc->sph_r = resized(sc->sph_r, n, sizeof *sc->sph_r, fail);
    sc->sph_mat = resized(sc->sph_mat, n, sizeof *sc->sph_mat, fail);
    sc->sph_order = resized(sc->sph_order, n, sizeof *sc->sph_order, fail);
}

static void grow_triangles(Scene *sc, size_t n, int *fail)
{
    sc->tri_v = resized(sc->tri_v, n, 9 * sizeof *sc->tri_v, fail);
    sc->tri_mat = resized(sc->tri_mat, n, sizeof *sc->tri_mat, fail);
}

/* materials and cameras with the lines they are on (LINE) */
static void grow_materials(Scene *sc, unsigned long **line, size_t n, int *fail)
{
    sc->mat = resized(sc->mat, n, sizeof *sc->mat, fail);
    *line = resized(*line, n, sizeof **line, fail);
}

static void grow_cameras(Scene *sc, unsigned long **line, size_t n, int *fail)
{
    sc->cam = resized(sc->cam, n, sizeof *sc->cam, fail);
    *line = resized(*line, n, sizeof **line, fail);
}

static void grow_lights(Scene *sc, size_t n, int *fail)
{
    sc->light = resized(sc->light, n, sizeof *sc->light, fail);
}

static int push_sphere(Builder *b, const double c[3], double r, int32_t mat)
{
    Scene *sc = b->sc;
    size_t nc;
    int g = next_cap(b, sc->nsph, &b->cap_sph, &nc);
    if (g < 0) return -1;
    if (g > 0) {
        int fail = 0;
        grow_spheres(sc, nc, &fail);
        if (fail) return -1;
        b->cap_sph = nc;
    }
    sc->sph_x[sc->nsph] = c[0];
    sc->sph_y[sc->nsph] = c[1];
    sc->sph_z[sc->nsph] = c[2];
    sc->sph_r[sc->nsph] = r;
    sc->sph_mat[sc->nsph] = (uint32_t)mat;        /* raw index until resolved */
    sc->sph_order[sc->nsph] = b->ntri_written;
    sc->nsph++;
    return 0;
}

static int push_triangle(Builder *b, const float v[9], int32_t mat)
{
    Scene *sc = b->sc;
    size_t nc;
    int g = next_cap(b, sc->ntri, &b->cap_tri, &nc);
    if (g < 0) return -1;
    if (g > 0) {
        int fail = 0;
        grow_triangles(sc, nc, &fail);
        if (fail) return -1;
        b->cap_tri = nc;
    }
    memcpy(sc->tri_v + 9 * (size_t)sc->ntri, v, 9 * sizeof *v);
    sc->tri_mat[sc->ntri] = (uint32_t)mat;
    sc->ntri++;
    b->ntri_written++;
    return 0;
}

int builder_alloc(Scene *sc, Builder *b, const Counts *c)
{
    int fail = 0;
    if (c->sph > 0) grow_spheres(sc, (size_t)c->sph, &fail);
    if (c->tri > 0) grow_triangles(sc, (size_t)c->tri, &fail);
    if (c->mat > 0) grow_materials(sc, &b->mat_line, (size_t)c->mat, &fail);
    if (c->cam > 0) grow_cameras(sc, &b->cam_line, (size_t)c->cam, &fail);
    if (c->light > 0) grow_lights(sc, (size_t)c->light, &fail);
    return fail ? -1 : 0;
}

/* ------------------------------------------------------------------ */
/* entries                                                             */

static int parse_g(Lexer *lx, Builder *b)
{
    Scene *sc = b->sc;
    int32_t w, h, depth;
    double bg[3], amb[3];
    if (lex_int(lx, 'G', "the width", &w)) return -1;
    if (w < 1) return lex_error(lx, lx->line, "G: the width must be at least 1, found %ld", (long)w);
    if (lex_int(lx, 'G', "the height", &h)) return -1;
    if (h < 1) return lex_error(lx, lx->line, "G: the height must be at least 1, found %ld", (long)h);
    if ((int64_t)w * h > SCENE_MAX_PIXELS)
        return lex_error(lx, lx->line, "G: %ldx%ld is %lld pixels, more than 2^28 (%ld)",
                        (long)w, (long)h, (long long)w * h, (long)SCENE_MAX_PIXELS);
    if (lex_int(lx, 'G', "maxRayDepth", &depth)) return -1;
    if (depth < 0) return lex_error(lx, lx->line, "G: maxRayDepth must be >= 0, found %ld", (long)depth);
    if (lex_vec(lx, 'G', "the background colour", bg) ||
        lex_vec(lx, 'G', "the ambient light", amb) || lex_end_entry(lx, 'G'))
        return -1;
    if (b->ng < sizeof b->g_lines / sizeof b->g_lines[0]) b->g_lines[b->ng] = lx->line;
    if (b->ng++ == 0) {
        sc->width = w;
        sc->height = h;
        sc->max_depth = depth;
        memcpy(sc->background, bg, sizeof bg);
        memcpy(sc->ambient, amb, sizeof amb);
    }
    return 0;
}

static int parse_c(Lexer *lx, Builder *b)
{
    Scene *sc = b->sc;
    Camera c;
    Vec3 g, u;
    size_t nc;
    int gr;
    memset(&c, 0, sizeof c);
    if (lex_int(lx, 'C', "the camera index", &c.index) ||
        lex_coords(lx, 'C', "the position", c.pos) ||
        lex_coords(lx, 'C', "the gaze", c.gaze))
        return -1;
    g = v3_norm(v3_load(c.gaze));
    if (g.x == 0 && g.y == 0 && g.z == 0)
        return lex_error(lx, lx->line, "C: the gaze (0 0 0) is a zero vector");
    if (lex_coords(lx, 'C', "the up vector", c.up)) return -1;
    u = v3_norm(v3_load(c.up));
    if (u.x == 0 && u.y == 0 && u.z == 0)
        return lex_error(lx, lx->line, "C: the up vector (0 0 0) is a zero vector");
    if (v3_len(v3_cross(u, g)) < 1e-9)        /* §4: "parallel" */
        return lex_error(lx, lx->line, "C: the up vector (%g %g %g) is parallel to the gaze (%g %g %g)",
                        c.up[0], c.up[1], c.up[2], c.gaze[0], c.gaze[1], c.gaze[2]);
    if (lex_bounded(lx, 'C', "left", &c.left) || lex_bounded(lx, 'C', "right", &c.right))
        return -1;
    if (c.left == c.right)
        return lex_error(lx, lx->line, "C: left equals right (%g): the image plane has no width", c.left);
    if (lex_bounded(lx, 'C', "bottom", &c.bottom) || lex_bounded(lx, 'C', "top", &c.top))
        return -1;
    if (c.bottom == c.top)
        return lex_error(lx, lx->line, "C: bottom equals top (%g): the image plane has no height", c.bottom);
    if (lex_bounded(lx, 'C', "the distance", &c.distance)) return -1;
    if (!(c.distance > 0))
        return lex_error(lx, lx->line, "C: the distance must be > 0, found %g", c.distance);
    if (lex_bounded(lx, 'C', "nearClip", &c.near_clip)) return -1;
    if (c.near_clip < 0)
        return lex_error(lx, lx->line, "C: nearClip must be >= 0, found %g", c.near_clip);
    if (lex_bounded(lx, 'C', "farClip", &c.far_clip)) return -1;
    if (!(c.far_clip > c.near_clip))
        return lex_error(lx, lx->line, "C: farClip (%g) must be greater than nearClip (%g)",
                        c.far_clip, c.near_clip);
    if (lex_end_entry(lx, 'C')) return -1;
    gr = next_cap(b, sc->ncam, &b->cap_cam, &nc);
    if (gr < 0) return lex_out_of_memory(lx);
    if (gr > 0) {
        int fail = 0;
        grow_cameras(sc, &b->cam_line, nc, &fail);
        if (fail) return lex_out_of_memory(lx);
        b->cap_cam = nc;
    }
    b->cam_line[sc->ncam] = lx->line;
    sc->cam[sc->ncam++] = c;
    return 0;
}

static int parse_m(Lexer *lx, Builder *b)
{
    Scene *sc = b->sc;
    Material m;
    size_t nc;
    int gr, k;
    memset(&m, 0, sizeof m);
    if (lex_int(lx, 'M', "the material index", &m.index) ||
        lex_vec(lx, 'M', "ambient", m.ambient) ||
        lex_vec(lx, 'M', "diffuse", m.diffuse) ||
        lex_vec(lx, 'M', "specular", m.specular) ||
        lex_number(lx, 'M', "specExp", &m.spec_exp))
        return -1;
    if (m.spec_exp < 0)
        return lex_error(lx, lx->line, "M: specExp must be >= 0, found %g", m.spec_exp);
    if (lex_vec(lx, 'M', "reflection", m.reflection) ||
        lex_number(lx, 'M', "refrIndex", &m.refr_index) ||
        lex_vec(lx, 'M', "attenuation", m.attenuation))
        return -1;
    for (k = 0; k < 3; k++) {
        if (m.attenuation[k] < 1) m.transparent = 1;      /* §7 */
        if (m.reflection[k] != 0) m.reflective = 1;
        if (m.specular[k] != 0) m.specular_on = 1;
    }
    if (m.transparent && !(m.refr_index > 0))
        return lex_error(lx, lx->line,
                        "M: refrIndex must be > 0 on a transparent material "
                        "(attenuation below 1), found %g", m.refr_index);
    if (lex_end_entry(lx, 'M')) return -1;
    gr = next_cap(b, sc->nmat, &b->cap_mat, &nc);
    if (gr < 0) return lex_out_of_memory(lx);
    if (gr > 0) {
        int fail = 0;
        grow_materials(sc, &b->mat_line, nc, &fail);
        if (fail) return lex_out_of_memory(lx);
        b->cap_mat = nc;
    }
    b->mat_line[sc->nmat] = lx->line;
    sc->mat[sc->nmat++] = m;
    return 0;
}

static int parse_l(Lexer *lx, Builder *b)
{
    Scene *sc = b->sc;
    Light l;
    size_t nc;
    int gr;
    if (lex_coords(lx, 'L', "the position", l.pos) ||
        lex_coords(lx, 'L', "the intensity", l.intensity))
        return -1;
    if (l.intensity[0] < 0 || l.intensity[1] < 0 || l.intensity[2] < 0)
        return lex_error(lx, lx->line, "L: negative intensity (%g %g %g)",
                        l.intensity[0], l.intensity[1], l.intensity[2]);
    if (lex_end_entry(lx, 'L')) return -1;
    gr = next_cap(b, sc->nlight, &b->cap_light, &nc);
    if (gr < 0) return lex_out_of_memory(lx);
    if (gr > 0) {
        int fail = 0;
        grow_lights(sc, nc, &fail);
        if (fail) return lex_out_of_memory(lx);
        b->cap_light = nc;
    }
    sc->light[sc->nlight++] = l;
    return 0;
}

/* The common shape of an entry's fields, read straight through, without
 * the full readers' handling of commas, messages and other forms of a
 * field: a vector of three numbers in parentheses, blanks between fields
 * (no comma), magnitudes within SCENE_MAX_COORD.
 * NULL where the line is anything else; the entry is then read again by
 * the full readers, which say what is wrong or take what this does not
 * (commas, comments, other forms of a field) - the same numbers either
 * way, from the same conversion. */
SCENE_HOT const char *quick_number(const char *p, int in_vector, double *out)
{
    int overflow;
    p = lex_scan_number(past_blanks(p), in_vector, out, &overflow);
    return p != NULL && fabs(*out) <= SCENE_MAX_COORD ? p : NULL;
}

static inline const char *quick_vec(const char *p, double out[3])
{
    p = past_blanks(p);
    if (*p != '(') return NULL;
    if ((p = quick_number(p + 1, 1, &out[0])) == NULL || (p = quick_number(p, 1, &out[1])) == NULL ||
        (p = quick_number(p, 1, &out[2])) == NULL)
        return NULL;
    p = past_blanks(p);
    return *p == ')' ? p + 1 : NULL;
}

/* a material index of 1 to 9 digits (no sign), then the line end */
static inline const char *quick_index_end(const char *p, int32_t *out)
{
    int32_t v = 0;
    int n = 0;
    for (p = past_blanks(p); is_digit(*p) && n < 9; p++, n++) v = v * 10 + (*p - '0');
    if (n == 0) return NULL;
    p = past_blanks(p);
    if (!at_line_end(p)) return NULL;
    *out = v;
    return p;
}

static int parse_s(Lexer *lx, Builder *b)
{
    double c[3], r;
    int32_t mat;
    const char *p = quick_vec(lx->p, c);
    if (p != NULL && (p = quick_number(p, 0, &r)) != NULL && r > 0 &&
        (p = quick_index_end(p, &mat)) != NULL) {
        lx->p = p;
    } else {
        if (lex_coords(lx, 'S', "the centre", c) || lex_bounded(lx, 'S', "the radius", &r))
            return -1;
        if (!(r > 0))
            return lex_error(lx, lx->line, "S: the radius must be > 0, found %g", r);
        if (lex_int(lx, 'S', "the material index", &mat) || lex_end_entry(lx, 'S')) return -1;
    }
    if (push_sphere(b, c, r, mat) != 0) return lex_out_of_memory(lx);
    return 0;
}

/* the stored (float) triangle has a computable normal */
static int float_normal_ok(const float v[9])
{
    Vec3 a = v3(v[0], v[1], v[2]);
    Vec3 n = v3_cross(v3_sub(v3(v[3], v[4], v[5]), a), v3_sub(v3(v[6], v[7], v[8]), a));
    double l = v3_len(n);
    return l > 0 && isfinite(l);
}

static int parse_t(Lexer *lx, Builder *b)
{
    double v[9];
    float f[9];
    int32_t mat;
    int k;
    Vec3 a, n;
    const char *p = quick_vec(lx->p, v);
    if (p != NULL && (p = quick_vec(p, v + 3)) != NULL && (p = quick_vec(p, v + 6)) != NULL &&
        (p = quick_index_end(p, &mat)) != NULL)
        lx->p = p;
    else if (lex_coords(lx, 'T', "v1", v) || lex_coords(lx, 'T', "v2", v + 3) ||
             lex_coords(lx, 'T', "v3", v + 6) ||
             lex_int(lx, 'T', "the material index", &mat) || lex_end_entry(lx, 'T'))
        return -1;
    for (k = 0; k < 9; k++) f[k] = (float)v[k];
    /* §4: zero area in double from the parsed values; or, once stored in
     * float, no normal. Dropped, but kept until the materials are checked. */
    a = v3_load(v);
    n = v3_cross(v3_sub(v3_load(v + 3), a), v3_sub(v3_load(v + 6), a));
    if (n.x == 0 && n.y == 0 && n.z == 0) {
        lex_warning(lx, lx->line, "T: triangle with zero area (collinear vertices) dropped");
        f[0] = NAN;
        b->ndropped++;
    } else if (!float_normal_ok(f)) {
        lex_warning(lx, lx->line, "T: triangle too thin for single precision (no normal) dropped");
        f[0] = NAN;
        b->ndropped++;
    }
    if (push_triangle(b, f, mat) != 0) return lex_out_of_memory(lx);
    return 0;
}

static void parse_entry(Lexer *lx, Builder *b)
{
    const char *s = lx->p;
    char c = *s, buf[FOUND_BUF];
    if (!ends_field(s[1], 0) ||
        !(c == 'G' || c == 'C' || c == 'M' || c == 'L' || c == 'S' || c == 'T')) {
        if (c >= 'a' && c <= 'z' && ends_field(s[1], 0))
            lex_error(lx, lx->line, "unknown entry type %s (entry letters are upper case)",
                     lex_describe(s, buf));
        else
            lex_error(lx, lx->line, "unknown entry type %s (expected G, C, M, L, S or T)",
                     lex_describe(s, buf));
        return;
    }
    lx->p = s + 1;
    switch (c) {
    case 'G': parse_g(lx, b); break;
    case 'C': parse_c(lx, b); break;
    case 'M': parse_m(lx, b); break;
    case 'L': parse_l(lx, b); break;
    case 'S': parse_s(lx, b); break;
    default:  parse_t(lx, b); break;
    }
}

void parse_lines(Lexer *lx, Builder *b)
{
    const char *p = lx->p;
    while (p < lx->end && lx->nerrors <= SCENE_MAX_ERRORS && !lx->fatal) {
        lx->line++;
        lx->p = p = past_blanks(p);
        if (*p == '#')
            lex_comment(lx);
        else if (*p == '\r' && p[1] != '\n')
            lex_error(lx, lx->line, "lone carriage return (lines end in LF or CRLF)");
        else if (is_control(p))
            lex_error(lx, lx->line, "control character '\\x%02x' in the line", (unsigned char)*p);
        else if (*p != '\n' && *p != '\r' && *p != '\0')
            parse_entry(lx, b);
        /* a line read to its end stops at its LF: no search */
        p = *lx->p == '\n' ? lx->p + 1 : line_after(lx->p, lx->end);
    }
}

/* ------------------------------------------------------------------ */
/* checks that span entries (§4), run when every line parsed           */

/* keep the SCENE_MAX_ERRORS + 1 lowest lines */
static void add_issue(Issues *is, unsigned long line, const char *fmt, ...)
{
    va_list ap;
    int i, worst = 0;
    if (is->n < (int)(sizeof is->item / sizeof is->item[0])) {
        i = is->n++;
    } else {
        for (i = 1; i < is->n; i++)
            if (is->item[i].line > is->item[worst].line) worst = i;
        if (line >= is->item[worst].line) return;
        i = worst;
    }
    is->item[i].line = line;
    va_start(ap, fmt);
    vsnprintf(is->item[i].msg, sizeof is->item[i].msg, fmt, ap);
    va_end(ap);
}

static int cmp_issue(const void *a, const void *b)
{
    const Issue *x = a, *y = b;
    return x->line < y->line ? -1 : x->line > y->line;
}

typedef struct IndexLine {
    int32_t       index;
    uint32_t      slot;
    unsigned long line;
} IndexLine;

static int cmp_index_line(const void *a, const void *b)
{
    const IndexLine *x = a, *y = b;
    if (x->index != y->index) return x->index < y->index ? -1 : 1;
    return x->line < y->line ? -1 : x->line > y->line;
}

/* slot of material INDEX in the sorted table, or UINT32_MAX */
static uint32_t find_material(const Material *mat, uint32_t n, int32_t index)
{
    uint32_t lo = 0, hi = n;
    while (lo < hi) {
        uint32_t mid = lo + (hi - lo) / 2;
        if (mat[mid].index < index) lo = mid + 1;
        else hi = mid;
    }
    return lo < n && mat[lo].index == index ? lo : UINT32_MAX;
}

/* Material slots by index: a lookup table when the indices are dense
 * enough (its size is then bounded by the number of M entries, so by the
 * file size), else binary search in the sorted materials. */
typedef struct MatIndex {
    const Scene *sc;
    uint32_t    *table;         /* slot of index mat[0].index + i, or UINT32_MAX */
    uint32_t     span;
} MatIndex;

static void mat_index_init(MatIndex *mi, const Scene *sc)
{
    uint32_t i;
    mi->sc = sc;
    mi->table = NULL;
    mi->span = 0;
    if (sc->nmat > 0) {
        int64_t range = (int64_t)sc->mat[sc->nmat - 1].index - sc->mat[0].index + 1;
        if (range <= 4 * (int64_t)sc->nmat + 4096 &&
            (mi->table = mem_alloc((size_t)range * sizeof *mi->table)) != NULL) {
            mi->span = (uint32_t)range;
            memset(mi->table, 0xff, (size_t)range * sizeof *mi->table);
            for (i = 0; i < sc->nmat; i++)
                mi->table[(uint32_t)(sc->mat[i].index - sc->mat[0].index)] = i;
        }
    }
}

/* slot of material INDEX, or UINT32_MAX */
static uint32_t slot_of(const MatIndex *mi, int32_t index)
{
    if (mi->table != NULL) {
        uint32_t off = (uint32_t)index - (uint32_t)mi->sc->mat[0].index;   /* wraps past span */
        return off < mi->span ? mi->table[off] : UINT32_MAX;
    }
    return find_material(mi->sc->mat, mi->sc->nmat, index);
}

/* slot of each raw material index in RAW[0..N), written back if WRITE;
 * returns how many have no M entry */
static uint32_t map_materials(const MatIndex *mi, uint32_t *raw, uint32_t n, int write)
{
    uint32_t i, slot = UINT32_MAX, nbad = 0;
    int32_t last = 0;
    for (i = 0; i < n; i++) {
        int32_t idx = (int32_t)raw[i];
        if (i == 0 || idx != last) slot = slot_of(mi, idx);
        last = idx;
        if (slot == UINT32_MAX) nbad++;
        else if (write) raw[i] = slot;
    }
    return nbad;
}

/* resolve_materials' walk: the S and T lines so far, and where issues go */
struct MatWalk {
    Scene          *sc;
    const MatIndex *mi;
    Issues         *is;
    uint32_t        isph, itri;
};

void walk_line(MatWalk *w, int c, unsigned long line)
{
    int32_t raw;
    if (c == 'S' && w->isph < w->sc->nsph) raw = (int32_t)w->sc->sph_mat[w->isph++];
    else if (c == 'T' && w->itri < w->sc->ntri) raw = (int32_t)w->sc->tri_mat[w->itri++];
    else return;
    if (slot_of(w->mi, raw) == UINT32_MAX)
        add_issue(w->is, line, "%c: material %ld is not defined (no M entry)", c, (long)raw);
}

/* Map the raw material indices of S and T to slots. If some are unknown,
 * nothing is mapped and each unknown one becomes an issue on its line, found
 * by walking the text again (a file read in pieces is read again): every
 * line parsed, so its first letter says which entry it is. */
static void resolve_materials(Lexer *lx, Scene *sc, Issues *is)
{
    unsigned long line = 0;
    const char *p;
    MatIndex mi;
    MatWalk w;
    mat_index_init(&mi, sc);
    if (map_materials(&mi, sc->sph_mat, sc->nsph, 0) + map_materials(&mi, sc->tri_mat, sc->ntri, 0) == 0) {
        map_materials(&mi, sc->sph_mat, sc->nsph, 1);
        map_materials(&mi, sc->tri_mat, sc->ntri, 1);
        mem_free(mi.table);
        return;
    }
    w.sc = sc;
    w.mi = &mi;
    w.is = is;
    w.isph = w.itri = 0;
    if (lx->src != NULL) source_walk(lx, &w);
    else
        for (p = lx->p; p < lx->end; p = line_after(p, lx->end)) walk_line(&w, *past_blanks(p), ++line);
    /* A file read again may have changed since the pass. A walk that met
     * every S and T entry met each unknown index too, as an issue; one
     * that did not leaves indices unmapped, which must not reach the
     * renderer. */
    if (w.isph != sc->nsph || w.itri != sc->ntri)
        lex_error(lx, 0, "the file changed while it was read");
    mem_free(mi.table);
}

static void check_duplicates(Scene *sc, Builder *b, Issues *is, int cameras, IndexLine *il)
{
    uint32_t i, n = cameras ? sc->ncam : sc->nmat;
    for (i = 0; i < n; i++) {
        il[i].index = cameras ? sc->cam[i].index : sc->mat[i].index;
        il[i].line = cameras ? b->cam_line[i] : b->mat_line[i];
        il[i].slot = i;
    }
    qsort(il, n, sizeof *il, cmp_index_line);
    for (i = 1; i < n; i++)
        if (il[i].index == il[i - 1].index) {
            uint32_t first = i - 1;
            while (first > 0 && il[first - 1].index == il[i].index) first--;
            add_issue(is, il[i].line, "%c: duplicate %s index %ld (first defined on line %lu)",
                      cameras ? 'C' : 'M', cameras ? "camera" : "material",
                      (long)il[i].index, il[first].line);
        }
}

/* Drop the zero-area triangles (marked by a NaN first coordinate) and renumber
 * the sphere order (triangles written before each sphere) to match. */
static void compact_triangles(Scene *sc)
{
    uint32_t i, j = 0, s = 0, seen = 0;
    for (i = 0; i < sc->ntri; i++) {
        while (s < sc->nsph && sc->sph_order[s] == seen) sc->sph_order[s++] = j;
        seen++;
        if (isnan(sc->tri_v[9 * (size_t)i])) continue;
        if (j != i) {
            memmove(sc->tri_v + 9 * (size_t)j, sc->tri_v + 9 * (size_t)i, 9 * sizeof *sc->tri_v);
            sc->tri_mat[j] = sc->tri_mat[i];
        }
        j++;
    }
    for (; s < sc->nsph; s++) sc->sph_order[s] = j;
    sc->ntri = j;
}

static int check_scene(Lexer *lx, Builder *b)
{
    Scene *sc = b->sc;
    Issues issues, *is = &issues;
    IndexLine *il;
    uint32_t i, n;
    int k;
    is->n = 0;
    n = sc->nmat > sc->ncam ? sc->nmat : sc->ncam;
    il = mem_alloc((n ? n : 1) * sizeof *il);
    if (il == NULL) return lex_out_of_memory(lx);
    if (b->ng == 0) lex_error(lx, 0, "no G entry (image size, depth, background, ambient)");
    for (i = 1; i < b->ng && i < sizeof b->g_lines / sizeof b->g_lines[0]; i++)
        add_issue(is, b->g_lines[i], "G: duplicate G entry (the first is on line %lu)",
                  b->g_lines[0]);
    check_duplicates(sc, b, is, 1, il);
    check_duplicates(sc, b, is, 0, il);
    /* the materials in index order, permuted in place (a copy would double
     * the largest array of a scene of materials): slot i takes the material
     * il[i].slot, cycle by cycle */
    for (i = 0; i < sc->nmat; i++) {
        uint32_t j = i;
        Material first = sc->mat[i];
        while (il[j].slot != UINT32_MAX) {
            uint32_t from = il[j].slot;
            il[j].slot = UINT32_MAX;
            sc->mat[j] = from == i ? first : sc->mat[from];
            j = from;
        }
    }
    resolve_materials(lx, sc, is);
    qsort(is->item, (size_t)is->n, sizeof is->item[0], cmp_issue);
    for (k = 0; k < is->n && lx->nerrors <= SCENE_MAX_ERRORS; k++)
        lex_error(lx, is->item[k].line, "%s", is->item[k].msg);
    mem_free(il);
    if (lx->nerrors > 0) return -1;
    if (b->ndropped > 0) compact_triangles(sc);
    if (sc->ncam == 0) lex_warning(lx, 0, "no camera (C entry): nothing to render");
    return 0;
}

int parse_finish(Scene *sc, Lexer *lx, Builder *b, unsigned long nul_line)
{
    if (nul_line > 0 && lx->nerrors <= SCENE_MAX_ERRORS)
        lex_error(lx, nul_line, "NUL byte in the file (not a text scene?)");
    if (lx->nerrors == 0) check_scene(lx, b);
    lex_more_warnings(lx);
    mem_free(b->mat_line);
    mem_free(b->cam_line);
    if (lx->nerrors > 0) {
        scene_free(sc);
        return -1;
    }
    return 0;
}

void scene_free(Scene *sc)
{
    mem_free(sc->mat);
    mem_free(sc->cam);
    mem_free(sc->light);
    mem_free(sc->sph_x);
    mem_free(sc->sph_y);
    mem_free(sc->sph_z);
    mem_free(sc->sph_r);
    mem_free(sc->sph_mat);
    mem_free(sc->sph_order);
    mem_free(sc->tri_v);
    mem_free(sc->tri_mat);
    memset(sc, 0, sizeof *sc);
}
