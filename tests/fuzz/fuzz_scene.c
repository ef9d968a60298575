/* tests/fuzz/fuzz_scene.c - libFuzzer target for the scene reader (SPEC §3, §4).
 *
 * Each input is a scene file of any bytes. It goes through scene_parse (quiet
 * 0, so the warning paths run too), and then through checks that must hold
 * for every input; a failed check prints "fuzz_scene: invariant failed: ..."
 * and calls abort(), which libFuzzer reports as a crash. Built and run by
 * `make fuzz` (tests/fuzz/Makefile.inc); see tests/fuzz/README.md.
 *
 * What is checked, besides "no crash, no hang, no sanitizer report":
 *  - the diagnostics (§4): printable ASCII lines, each "NAME:LINE: error: ",
 *    "NAME:LINE: warning: ", "NAME: error: " or "NAME: warning: ", LINE
 *    within the input; failure <=> at least one error; at most 20 errors, then
 *    "too many errors" as the last; at most 20 warnings, then "N more
 *    warnings"; numbered errors (and warnings) in strictly increasing line
 *    order (one error per bad line, reported in line order);
 *  - on failure, the Scene is zeroed (scene.h);
 *  - on success: counts match the entry lines of the input (one G; as many
 *    C, M, L, S as lines starting with that letter; T lines minus the
 *    triangles dropped = ntri, and the drops match the warnings); camera
 *    indices in file order and material indices as the C and M lines say;
 *    each sphere's material (and, none dropped, each triangle's) and
 *    sph_order as its line and the T lines before it say; every
 *    value finite, the §3 magnitude bound (1e18) on coordinates, radii,
 *    image-plane bounds, distances, clip planes and intensities, the §4
 *    checks (image size, depth, radius, camera, light, material), materials
 *    sorted by index without duplicates, camera indices unique, every
 *    material slot < nmat, sph_order non-decreasing and <= ntri, every kept
 *    triangle with a computable normal;
 *  - the number reader (scene_read_number) at every field start of the
 *    input against an independent reading of the §3 grammar and strtod:
 *    same length, same bits, -1 exactly on overflow;
 *  - the input read in pieces (scene_parse_pieces, as scene_load reads a
 *    file on one thread) gives the same return, messages and Scene.
 */
#define _POSIX_C_SOURCE 200809L   /* fmemopen */
#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "scene.h"
#include "vec.h"
#include "../same_scene.h"

#define NAME "fuzz.txt"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static void fail(const char *fmt, ...)
{
    va_list ap;
    fputs("fuzz_scene: invariant failed: ", stderr);
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fputc('\n', stderr);
    abort();
}

#define CHECK(cond, what) do { if (!(cond)) fail("%s (%s:%d)", what, __FILE__, __LINE__); } while (0)

/* ------------------------------------------------------------------ */
/* the diagnostics: one FILE* on a memory buffer, opened once            */

#define DIAG_CAP (1 << 20)
static char  diag_buf[DIAG_CAP + 1];
static FILE *diag;
static char  pieces_buf[DIAG_CAP + 1];     /* the same, read in pieces */
static FILE *pieces_diag;

typedef struct DiagSummary {
    int nerr, nwarn;              /* lines, numbered or not, "too many"/"more" excluded */
    int too_many, err_after_too_many;
    int more;                     /* "N more warnings" seen */
    long more_count;              /* its N */
    int nwarn_numbered;
} DiagSummary;

static int is_digit(int c) { return c >= '0' && c <= '9'; }

/* MSG[0..N) against the §4 format; INPUT_LINES is the number of lines of the input */
static void check_diag(const char *msg, size_t n, unsigned long input_lines, DiagSummary *ds)
{
    const size_t namelen = sizeof NAME - 1;
    unsigned long last_err = 0, last_warn = 0;
    size_t i = 0;
    memset(ds, 0, sizeof *ds);
    CHECK(n < DIAG_CAP, "diagnostics longer than 1 MiB (the §4 caps do not hold)");
    for (i = 0; i < n; i++)
        if (!((msg[i] >= 0x20 && msg[i] < 0x7f) || msg[i] == '\n'))
            fail("diagnostics hold a non-printable byte 0x%02x at %lu: %.*s",
                 (unsigned char)msg[i], (unsigned long)i, (int)n, msg);
    CHECK(n == 0 || msg[n - 1] == '\n', "diagnostics do not end in a newline");
    i = 0;
    while (i < n) {
        const char *l = msg + i, *e = memchr(l, '\n', n - i), *r;
        size_t len = (size_t)(e - l);
        unsigned long line = 0;
        int numbered = 0, is_err;
        if (len < namelen + 1 || memcmp(l, NAME ":", namelen + 1) != 0)
            fail("diagnostic line not starting with '" NAME ":': %.*s", (int)len, l);
        r = l + namelen + 1;
        if (is_digit(*r)) {
            CHECK(*r != '0', "line number with a leading zero");
            for (; is_digit(*r) && r < e; r++) {
                CHECK(line < 100000000UL, "line number out of range");
                line = line * 10 + (unsigned long)(*r - '0');
            }
            CHECK(*r == ':', "no ':' after the line number");
            r++;
            numbered = 1;
            if (line < 1 || line > input_lines)
                fail("diagnostic names line %lu, the input has %lu: %.*s",
                     line, input_lines, (int)len, l);
        }
        if ((size_t)(e - r) >= 8 && memcmp(r, " error: ", 8) == 0) {
            is_err = 1;
            r += 8;
        } else if ((size_t)(e - r) >= 10 && memcmp(r, " warning: ", 10) == 0) {
            is_err = 0;
            r += 10;
        } else {
            fail("diagnostic neither ' error: ' nor ' warning: ': %.*s", (int)len, l);
            return;
        }
        CHECK(r < e, "empty diagnostic message");
        if (is_err) {
            if (!numbered && (size_t)(e - r) == 15 && memcmp(r, "too many errors", 15) == 0) {
                CHECK(!ds->too_many, "'too many errors' twice");
                CHECK(ds->nerr == SCENE_MAX_ERRORS, "'too many errors' not after 20 errors");
                ds->too_many = 1;
            } else {
                if (ds->too_many) fail("an error after 'too many errors': %.*s", (int)len, l);
                ds->nerr++;
                if (numbered) {
                    if (line <= last_err)
                        fail("error on line %lu after one on line %lu", line, last_err);
                    last_err = line;
                }
            }
        } else {
            char *end;
            long k;
            if (!numbered && is_digit(*r) &&
                (k = strtol(r, &end, 10), (size_t)(e - end) == 14 &&
                 memcmp(end, " more warnings", 14) == 0)) {
                CHECK(!ds->more, "'more warnings' twice");
                CHECK(ds->nwarn == SCENE_MAX_WARNINGS, "'more warnings' not after 20 warnings");
                CHECK(k >= 1, "'0 more warnings'");
                ds->more = 1;
                ds->more_count = k;
            } else {
                CHECK(!ds->more, "a warning after 'more warnings'");
                ds->nwarn++;
                if (numbered) {
                    ds->nwarn_numbered++;
                    if (line <= last_warn)
                        fail("warning on line %lu after one on line %lu", line, last_warn);
                    last_warn = line;
                }
            }
        }
        i += len + 1;
    }
    CHECK(ds->nerr <= SCENE_MAX_ERRORS, "more than 20 errors printed");
    CHECK(ds->nwarn <= SCENE_MAX_WARNINGS, "more than 20 warnings printed");
}

/* ------------------------------------------------------------------ */
/* the number reader against the §3 grammar and strtod                  */

static int ends_field(int c)     /* scene_read_number reads as in a vector */
{
    return c == ' ' || c == '\t' || c == '(' || c == ')' || c == '#' ||
           c == '\n' || c == '\r' || c == '\0' || c == ',';
}

/* length of the §3 number at S followed by a field end, or 0 */
static size_t grammar_number(const char *s)
{
    const char *q = s;
    int ndig = 0;
    if (*q == '+' || *q == '-') q++;
    while (is_digit(*q)) q++, ndig++;
    if (*q == '.') {
        q++;
        while (is_digit(*q)) q++, ndig++;
    }
    if (ndig == 0) return 0;
    if (*q == 'e' || *q == 'E') {
        q++;
        if (*q == '+' || *q == '-') q++;
        if (!is_digit(*q)) return 0;
        while (is_digit(*q)) q++;
    }
    return ends_field((unsigned char)*q) ? (size_t)(q - s) : 0;
}

static void check_number(const char *s)
{
    double got = 12345.0, want;
    char *end;
    size_t len = grammar_number(s);
    int r = scene_read_number(s, &got);
    if (len == 0) {
        if (r != 0) fail("scene_read_number accepts '%.40s' (%d), the grammar does not", s, r);
        return;
    }
    errno = 0;
    want = strtod(s, &end);
    CHECK((size_t)(end - s) == len, "strtod and the grammar disagree (harness bug)");
    if (isinf(want)) {
        if (r != -1) fail("'%.40s' overflows, scene_read_number returns %d", s, r);
        return;
    }
    if (r != (int)len)
        fail("scene_read_number('%.40s') = %d, expected %lu", s, r, (unsigned long)len);
    if (memcmp(&got, &want, sizeof got) != 0)
        fail("scene_read_number('%.60s') = %.17g, strtod gives %.17g", s, got, want);
}

/* ------------------------------------------------------------------ */
/* the Scene                                                           */

static int finite_n(const double *v, int n)
{
    int i;
    for (i = 0; i < n; i++)
        if (!isfinite(v[i])) return 0;
    return 1;
}

static int bounded_n(const double *v, int n)
{
    int i;
    for (i = 0; i < n; i++)
        if (!isfinite(v[i]) || fabs(v[i]) > SCENE_MAX_COORD) return 0;
    return 1;
}

static int cmp_i32(const void *a, const void *b)
{
    int32_t x = *(const int32_t *)a, y = *(const int32_t *)b;
    return x < y ? -1 : x > y;
}

/* What the input's lines say, read without scene.c: how many lines start
 * with each letter and, for an accepted scene (where every such line is a
 * valid entry), the index of each C and M line, the material index (the
 * last field) of each S and T line, and the T lines before each S line. */
typedef struct Counts {
    unsigned long g, c, m, l, s, t;
    long *c_idx, *m_idx, *s_mat, *t_mat;
    unsigned long *s_tri_before;
} Counts;

static int cmp_long(const void *a, const void *b)
{
    long x = *(const long *)a, y = *(const long *)b;
    return x < y ? -1 : x > y;
}

static void check_scene(const Scene *sc, Counts *ct, const DiagSummary *ds)
{
    uint32_t i, k;
    long drops, total_warnings;
    CHECK(sc->width >= 1 && sc->height >= 1, "width or height < 1");
    CHECK((int64_t)sc->width * sc->height <= SCENE_MAX_PIXELS, "more than 2^28 pixels");
    CHECK(sc->max_depth >= 0, "maxRayDepth < 0");
    CHECK(finite_n(sc->background, 3) && finite_n(sc->ambient, 3), "background/ambient not finite");

    CHECK(ct->g == 1, "accepted without exactly one G line");
    CHECK(sc->ncam == ct->c, "ncam != number of C lines");
    CHECK(sc->nmat == ct->m, "nmat != number of M lines");
    CHECK(sc->nlight == ct->l, "nlight != number of L lines");
    CHECK(sc->nsph == ct->s, "nsph != number of S lines");
    CHECK(sc->ntri <= ct->t, "ntri > number of T lines");
    drops = (long)(ct->t - sc->ntri);
    total_warnings = ds->nwarn + (ds->more ? ds->more_count : 0);
    if (total_warnings != drops + (sc->ncam == 0))
        fail("%ld warnings for %ld dropped triangles and %u cameras",
             total_warnings, drops, (unsigned)sc->ncam);
    CHECK(ds->nwarn_numbered <= drops, "more numbered warnings than dropped triangles");

    CHECK(sc->nmat == 0 || sc->mat != NULL, "nmat > 0, mat NULL");
    for (i = 0; i < sc->nmat; i++) {
        const Material *m = &sc->mat[i];
        int tr = 0, rf = 0, sp = 0;
        if (i > 0 && !(sc->mat[i - 1].index < m->index))
            fail("materials not sorted by index without duplicates: slot %u index %ld after %ld",
                 (unsigned)i, (long)m->index, (long)sc->mat[i - 1].index);
        CHECK(finite_n(m->ambient, 3) && finite_n(m->diffuse, 3) && finite_n(m->specular, 3) &&
              finite_n(m->reflection, 3) && finite_n(m->attenuation, 3) &&
              isfinite(m->spec_exp) && isfinite(m->refr_index), "material value not finite");
        CHECK(m->spec_exp >= 0, "specExp < 0");
        for (k = 0; k < 3; k++) {
            tr |= m->attenuation[k] < 1;
            rf |= m->reflection[k] != 0;
            sp |= m->specular[k] != 0;
        }
        CHECK(!!m->transparent == tr, "transparent flag wrong");
        CHECK(!!m->reflective == rf, "reflective flag wrong");
        CHECK(!!m->specular_on == sp, "specular_on flag wrong");
        CHECK(!tr || m->refr_index > 0, "transparent material with refrIndex <= 0");
    }

    CHECK(sc->ncam == 0 || sc->cam != NULL, "ncam > 0, cam NULL");
    for (i = 0; i < sc->ncam; i++) {
        const Camera *c = &sc->cam[i];
        double b[7];
        Vec3 g, w, u, v;
        b[0] = c->left; b[1] = c->right; b[2] = c->bottom; b[3] = c->top;
        b[4] = c->distance; b[5] = c->near_clip; b[6] = c->far_clip;
        CHECK(bounded_n(c->pos, 3) && bounded_n(c->gaze, 3) && bounded_n(c->up, 3) &&
              bounded_n(b, 7), "camera value not finite or above 1e18");
        CHECK(c->left != c->right, "left == right");
        CHECK(c->bottom != c->top, "bottom == top");
        CHECK(c->distance > 0, "distance <= 0");
        CHECK(c->near_clip >= 0, "nearClip < 0");
        CHECK(c->far_clip > c->near_clip, "farClip <= nearClip");
        /* §5: the basis the renderer builds must exist */
        g = v3_norm(v3_load(c->gaze));
        CHECK(!(g.x == 0 && g.y == 0 && g.z == 0), "zero gaze accepted");
        CHECK(v3_len(v3_cross(v3_norm(v3_load(c->up)), g)) >= 1e-9, "up parallel to gaze accepted");
        w = v3_scale(g, -1);
        u = v3_norm(v3_cross(v3_load(c->up), w));
        v = v3_cross(w, u);
        CHECK(isfinite(u.x) && isfinite(u.y) && isfinite(u.z) && fabs(v3_len(u) - 1) < 1e-6,
              "camera u axis not a unit vector");
        CHECK(isfinite(v.x) && isfinite(v.y) && isfinite(v.z) && fabs(v3_len(v) - 1) < 1e-6,
              "camera v axis not a unit vector");
    }
    if (sc->ncam > 1) {
        int32_t *idx = malloc(sc->ncam * sizeof *idx);
        CHECK(idx != NULL, "harness out of memory");
        for (i = 0; i < sc->ncam; i++) idx[i] = sc->cam[i].index;
        qsort(idx, sc->ncam, sizeof *idx, cmp_i32);
        for (i = 1; i < sc->ncam; i++)
            if (idx[i] == idx[i - 1]) fail("two cameras with index %ld", (long)idx[i]);
        free(idx);
    }

    CHECK(sc->nlight == 0 || sc->light != NULL, "nlight > 0, light NULL");
    for (i = 0; i < sc->nlight; i++) {
        const Light *l = &sc->light[i];
        CHECK(bounded_n(l->pos, 3) && bounded_n(l->intensity, 3),
              "light value not finite or above 1e18");
        CHECK(l->intensity[0] >= 0 && l->intensity[1] >= 0 && l->intensity[2] >= 0,
              "negative light intensity");
    }

    CHECK(sc->nsph == 0 || (sc->sph_x && sc->sph_y && sc->sph_z && sc->sph_r &&
                            sc->sph_mat && sc->sph_order), "nsph > 0, an array NULL");
    for (i = 0; i < sc->nsph; i++) {
        double c[4];
        c[0] = sc->sph_x[i]; c[1] = sc->sph_y[i]; c[2] = sc->sph_z[i]; c[3] = sc->sph_r[i];
        CHECK(bounded_n(c, 4), "sphere value not finite or above 1e18");
        CHECK(c[3] > 0, "radius <= 0");
        if (sc->sph_mat[i] >= sc->nmat)
            fail("sphere %u: material slot %lu, nmat %u", (unsigned)i,
                 (unsigned long)sc->sph_mat[i], (unsigned)sc->nmat);
        CHECK(sc->sph_order[i] <= sc->ntri, "sph_order > ntri");
        CHECK(i == 0 || sc->sph_order[i - 1] <= sc->sph_order[i], "sph_order decreasing");
    }

    /* the entries as written: camera indices in file order, material
     * indices sorted, each sphere's (and, none dropped, each triangle's)
     * material and the triangles written before each sphere */
    for (i = 0; i < sc->ncam; i++)
        if (sc->cam[i].index != ct->c_idx[i])
            fail("camera %u has index %ld, its C line %ld", (unsigned)i,
                 (long)sc->cam[i].index, ct->c_idx[i]);
    qsort(ct->m_idx, ct->m, sizeof *ct->m_idx, cmp_long);
    for (i = 0; i < sc->nmat; i++)
        if (sc->mat[i].index != ct->m_idx[i])
            fail("material slot %u has index %ld, the sorted M lines %ld", (unsigned)i,
                 (long)sc->mat[i].index, ct->m_idx[i]);
    for (i = 0; i < sc->nsph; i++) {
        if (sc->sph_mat[i] < sc->nmat && sc->mat[sc->sph_mat[i]].index != ct->s_mat[i])
            fail("sphere %u: material %ld, its S line says %ld", (unsigned)i,
                 (long)sc->mat[sc->sph_mat[i]].index, ct->s_mat[i]);
        if (drops == 0 ? sc->sph_order[i] != ct->s_tri_before[i]
                       : sc->sph_order[i] > ct->s_tri_before[i] ||
                         sc->sph_order[i] + (unsigned long)drops < ct->s_tri_before[i])
            fail("sphere %u: sph_order %lu, %lu T lines before it, %ld dropped", (unsigned)i,
                 (unsigned long)sc->sph_order[i], ct->s_tri_before[i], drops);
    }
    if (drops == 0)
        for (i = 0; i < sc->ntri; i++)
            if (sc->tri_mat[i] < sc->nmat && sc->mat[sc->tri_mat[i]].index != ct->t_mat[i])
                fail("triangle %u: material %ld, its T line says %ld", (unsigned)i,
                     (long)sc->mat[sc->tri_mat[i]].index, ct->t_mat[i]);

    CHECK(sc->ntri == 0 || (sc->tri_v && sc->tri_mat), "ntri > 0, an array NULL");
    for (i = 0; i < sc->ntri; i++) {
        const float *f = sc->tri_v + 9 * (size_t)i;
        double d[9], l;
        Vec3 a, n;
        for (k = 0; k < 9; k++) d[k] = f[k];
        CHECK(bounded_n(d, 9), "triangle vertex not finite or above 1e18");
        if (sc->tri_mat[i] >= sc->nmat)
            fail("triangle %u: material slot %lu, nmat %u", (unsigned)i,
                 (unsigned long)sc->tri_mat[i], (unsigned)sc->nmat);
        a = v3_load(d);
        n = v3_cross(v3_sub(v3_load(d + 3), a), v3_sub(v3_load(d + 6), a));
        l = v3_len(n);
        CHECK(l > 0 && isfinite(l), "kept triangle without a computable normal");
    }
}

/* ------------------------------------------------------------------ */

static void count_lines(const char *buf, size_t len, Counts *ct, unsigned long *nlines)
{
    size_t i = 0;
    memset(ct, 0, sizeof *ct);
    *nlines = 0;
    if (len >= 3 && (unsigned char)buf[0] == 0xef && (unsigned char)buf[1] == 0xbb &&
        (unsigned char)buf[2] == 0xbf)
        i = 3;
    while (i < len) {
        const char *nl;
        (*nlines)++;
        while (i < len && (buf[i] == ' ' || buf[i] == '\t')) i++;
        if (i < len) {
            switch (buf[i]) {
            case 'G': ct->g++; break;
            case 'C': ct->c++; break;
            case 'M': ct->m++; break;
            case 'L': ct->l++; break;
            case 'S': ct->s++; break;
            case 'T': ct->t++; break;
            default: break;
            }
        }
        nl = memchr(buf + i, '\n', len - i);
        if (nl == NULL) break;
        i = (size_t)(nl - buf) + 1;
    }
}

/* the integer field starting after blanks at P */
static long int_at(const char *p)
{
    while (*p == ' ' || *p == '\t') p++;
    return strtol(p, NULL, 10);
}

/* the last field of the entry starting at P: an integer */
static long last_int(const char *p)
{
    const char *e = p;
    while (*e != '#' && *e != '\n' && *e != '\r' && *e != '\0') e++;
    while (e > p && (e[-1] == ' ' || e[-1] == '\t')) e--;
    while (e > p && is_digit(e[-1])) e--;
    if (e > p && (e[-1] == '+' || e[-1] == '-')) e--;
    return strtol(e, NULL, 10);
}

/* fill the arrays of CT from BUF (NUL-terminated, no NUL inside: accepted) */
static void collect_fields(const char *buf, size_t len, Counts *ct)
{
    size_t i = 0;
    unsigned long nc = 0, nm = 0, ns = 0, nt = 0;
    ct->c_idx = malloc((ct->c + 1) * sizeof *ct->c_idx);
    ct->m_idx = malloc((ct->m + 1) * sizeof *ct->m_idx);
    ct->s_mat = malloc((ct->s + 1) * sizeof *ct->s_mat);
    ct->t_mat = malloc((ct->t + 1) * sizeof *ct->t_mat);
    ct->s_tri_before = malloc((ct->s + 1) * sizeof *ct->s_tri_before);
    CHECK(ct->c_idx && ct->m_idx && ct->s_mat && ct->t_mat && ct->s_tri_before,
          "harness out of memory");
    if (len >= 3 && (unsigned char)buf[0] == 0xef && (unsigned char)buf[1] == 0xbb &&
        (unsigned char)buf[2] == 0xbf)
        i = 3;
    while (i < len) {
        const char *nl;
        while (i < len && (buf[i] == ' ' || buf[i] == '\t')) i++;
        if (i < len) {
            const char *p = buf + i;
            switch (*p) {
            case 'C': ct->c_idx[nc++] = int_at(p + 1); break;
            case 'M': ct->m_idx[nm++] = int_at(p + 1); break;
            case 'S': ct->s_tri_before[ns] = nt; ct->s_mat[ns++] = last_int(p); break;
            case 'T': ct->t_mat[nt++] = last_int(p); break;
            default: break;
            }
        }
        nl = memchr(buf + i, '\n', len - i);
        if (nl == NULL) break;
        i = (size_t)(nl - buf) + 1;
    }
    CHECK(nc == ct->c && nm == ct->m && ns == ct->s && nt == ct->t, "harness line count");
}

static void counts_free(Counts *ct)
{
    free(ct->c_idx);
    free(ct->m_idx);
    free(ct->s_mat);
    free(ct->t_mat);
    free(ct->s_tri_before);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static const Scene zero;
    Scene sc;
    Counts ct;
    DiagSummary ds;
    unsigned long nlines;
    long dlen;
    char *buf;
    size_t i;
    int rc;

    if (diag == NULL) {
        diag = fmemopen(diag_buf, DIAG_CAP, "w");
        pieces_diag = fmemopen(pieces_buf, DIAG_CAP, "w");
        if (diag == NULL || pieces_diag == NULL) {
            perror("fuzz_scene: fmemopen");
            abort();
        }
    }
    rewind(diag);
    rewind(pieces_diag);

    memset(&sc, 0x5a, sizeof sc);           /* scene_parse must set every field */
    rc = scene_parse(&sc, NAME, (const char *)data, size, diag, 0, 1);
    fflush(diag);
    dlen = ftell(diag);
    CHECK(dlen >= 0 && dlen <= DIAG_CAP, "ftell on the diagnostics");

    buf = malloc(size + 1);                 /* a NUL-terminated copy */
    CHECK(buf != NULL, "harness out of memory");
    memcpy(buf, data, size);
    buf[size] = '\0';
    count_lines(buf, size, &ct, &nlines);

    check_diag(diag_buf, (size_t)dlen, nlines, &ds);
    CHECK(rc == 0 || rc == -1, "scene_parse returns neither 0 nor -1");
    {
        /* read in pieces (as a file is on one thread) of 1 to 64 bytes,
         * chosen by the input: the same answer, messages and Scene */
        Scene ps;
        long plen;
        int prc = scene_parse_pieces(&ps, NAME, (const char *)data, size, pieces_diag, 0,
                                     1 + (size > 0 ? data[size / 2] % 64 : 0));
        fflush(pieces_diag);
        plen = ftell(pieces_diag);
        CHECK(prc == rc, "read in pieces: another return");
        CHECK(plen == dlen && memcmp(pieces_buf, diag_buf, (size_t)dlen) == 0,
              "read in pieces: other messages");
        CHECK(rc != 0 || same_scene(&ps, &sc), "read in pieces: another Scene");
        scene_free(&ps);
    }
    if (rc == 0) {
        CHECK(ds.nerr == 0 && !ds.too_many, "success, yet an error printed");
        CHECK(memchr(data, '\0', size) == NULL, "a NUL byte accepted");
        CHECK(ct.g == 1, "accepted without exactly one G line");
        collect_fields(buf, size, &ct);
        check_scene(&sc, &ct, &ds);
        counts_free(&ct);
        scene_free(&sc);
        CHECK(memcmp(&sc, &zero, sizeof sc) == 0, "scene_free leaves the Scene not zeroed");
    } else {
        CHECK(ds.nerr >= 1, "failure without an error message");
        CHECK(memcmp(&sc, &zero, sizeof sc) == 0, "failure leaves the Scene not zeroed");
        scene_free(&sc);                    /* safe on a zeroed Scene */
    }

    for (i = 0; i < size; i++)
        if (i == 0 || ends_field((unsigned char)buf[i - 1]))
            check_number(buf + i);
    free(buf);
    return 0;
}
