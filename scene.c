/* scene.c - the scene reader: one file -> one Scene (SPEC §3, §4). */
#define _POSIX_C_SOURCE 200809L
#if defined(__linux__)
#define _DEFAULT_SOURCE             /* MAP_ANONYMOUS */
#endif
#include "scene.h"

#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include "mem.h"
#include "par.h"
#include "vec.h"

/* messages kept to be shown in line order: the checks that span entries
 * (§4), and the warnings a part of the file met */
typedef struct Issue {
    unsigned long line;
    char msg[112];
} Issue;

typedef struct Issues {
    Issue  item[SCENE_MAX_ERRORS + 1];      /* > SCENE_MAX_WARNINGS too */
    int    n;
} Issues;

typedef struct Lexer {
    const char *path;
    FILE       *diag;
    int         quiet;
    const char *p;              /* cursor */
    const char *end;            /* end of what is read: the text's '\0', a
                                 * part's end, just after a line feed, or a
                                 * piece's, where a '\0' is written */
    unsigned long line;
    long        nerrors, nwarnings;
    int         fatal;          /* out of memory: stop at once */
    Issues     *log;            /* a part's: warnings kept, not shown */
    struct Source *src;         /* read in pieces: from here, again by the
                                 * checks; NULL: the text is p .. end */
    size_t      bom;            /* bytes of a byte-order mark skipped */
} Lexer;

/* What the line pass collects besides the Scene: lines for the checks that
 * span entries (§4), and capacities. */
typedef struct Builder {
    Scene         *sc;
    size_t         cap_sph, cap_tri, cap_mat, cap_cam, cap_light;
    unsigned long *mat_line, *cam_line;
    unsigned long  g_lines[SCENE_MAX_ERRORS + 2];   /* first G, then repeats */
    unsigned long  ng;
    uint32_t       ntri_written;                    /* T entries so far */
    int            ndropped;                        /* zero-area triangles */
    int            fixed;       /* the arrays are slices that cannot grow */
} Builder;

/* ------------------------------------------------------------------ */
/* messages                                                            */

static void report(Lexer *lx, unsigned long line, const char *kind,
                   const char *fmt, va_list ap)
{
    if (lx->diag == NULL) return;          /* a part of a file read ahead */
    if (line > 0)
        fprintf(lx->diag, "%s:%lu: %s: ", lx->path, line, kind);
    else
        fprintf(lx->diag, "%s: %s: ", lx->path, kind);
    vfprintf(lx->diag, fmt, ap);
    fputc('\n', lx->diag);
}

/* §4: errors are counted; the 21st prints "too many errors" and the line
 * pass stops (it tests nerrors). Always returns -1. */
static int error_at(Lexer *lx, unsigned long line, const char *fmt, ...)
{
    va_list ap;
    lx->nerrors++;
    if (lx->nerrors <= SCENE_MAX_ERRORS) {
        va_start(ap, fmt);
        report(lx, line, "error", fmt, ap);
        va_end(ap);
    } else if (lx->nerrors == SCENE_MAX_ERRORS + 1 && lx->diag != NULL) {
        fprintf(lx->diag, "%s: error: too many errors\n", lx->path);
    }
    return -1;
}

static void warning_at(Lexer *lx, unsigned long line, const char *fmt, ...)
{
    va_list ap;
    lx->nwarnings++;
    if (lx->log != NULL) {
        if (lx->log->n < SCENE_MAX_WARNINGS) {
            Issue *it = &lx->log->item[lx->log->n++];
            it->line = line;
            va_start(ap, fmt);
            vsnprintf(it->msg, sizeof it->msg, fmt, ap);
            va_end(ap);
        }
        return;
    }
    if (lx->quiet || lx->nwarnings > SCENE_MAX_WARNINGS) return;
    va_start(ap, fmt);
    report(lx, line, "warning", fmt, ap);
    va_end(ap);
}

static int out_of_memory(Lexer *lx)
{
    lx->fatal = 1;
    return error_at(lx, 0, "out of memory");
}

static inline int is_digit(int c) { return c >= '0' && c <= '9'; }
static inline int is_blank(int c) { return c == ' ' || c == '\t'; }

/* the first byte at or after P that is no blank */
static inline const char *past_blanks(const char *p)
{
    while (is_blank(*p)) p++;
    return p;
}

/* the start of the line after the one P is in, or END */
static inline const char *line_after(const char *p, const char *end)
{
    const char *nl = memchr(p, '\n', (size_t)(end - p));
    return nl != NULL ? nl + 1 : end;
}

/* §3: a line ends at LF, CRLF or the end of the text */
static inline int at_line_end(const char *p)
{
    return *p == '\n' || *p == '\0' || (*p == '\r' && p[1] == '\n');
}

/* §3: a field ends at a blank, a parenthesis, a comment or the line end;
 * inside a vector a comma ends a number too. */
static inline int ends_field(int c, int in_vector)
{
    return c == ' ' || c == '\t' || c == '(' || c == ')' || c == '#' ||
           c == '\n' || c == '\r' || c == '\0' || (in_vector && c == ',');
}

/* The "found ..." part of a message: what stands at S, at most 40 bytes of
 * it, quoted, non-printable bytes as \xNN. OUT holds 40 * 4 + 8 bytes. */
enum { FOUND_MAX = 40, FOUND_BUF = FOUND_MAX * 4 + 8 };
static const char *describe(const char *s, char *out)
{
    const unsigned char *q = (const unsigned char *)s;
    size_t n = 0;
    int k;
    if (*q == '\0') return "end of file";
    if (*q == '\n' || (*q == '\r' && q[1] == '\n')) return "end of line";
    if (*q == '#') return "a comment";
    out[n++] = '\'';
    if (*q == '(' || *q == ')' || *q == ',') {
        out[n++] = (char)*q;
    } else {
        for (k = 0; k < FOUND_MAX; k++, q++) {
            if (*q == ' ' || *q == '\t' || *q == '(' || *q == ')' || *q == '#' ||
                *q == '\n' || *q == '\0' || (*q == '\r' && q[1] == '\n'))
                break;
            if (*q < 0x20 || *q >= 0x7f) {
                static const char hex[] = "0123456789abcdef";
                out[n++] = '\\'; out[n++] = 'x';
                out[n++] = hex[*q >> 4]; out[n++] = hex[*q & 15];
            } else {
                out[n++] = (char)*q;
            }
        }
        if (k == FOUND_MAX && !(*q == ' ' || *q == '\t' || *q == '(' || *q == ')' ||
                                *q == '#' || *q == '\n' || *q == '\0' || *q == '\r')) {
            out[n++] = '.'; out[n++] = '.'; out[n++] = '.';
        }
    }
    out[n++] = '\'';
    out[n] = '\0';
    return out;
}

/* §3: a byte that no line may hold (a CR is one unless an LF follows) */
static inline int is_control(const char *s)
{
    unsigned char c = (unsigned char)*s;
    if (c == '\r') return s[1] != '\n';
    return (c < 0x20 && c != '\t' && c != '\n' && c != '\0') || c == 0x7f;
}

/* "X: control character '\x0c' where WHAT was expected", for a byte S
 * that is_control; returns -1 */
static int control_error(Lexer *lx, char entry, const char *what, const char *s)
{
    if (*s == '\r')
        return error_at(lx, lx->line, "%c: lone carriage return (lines end in LF or CRLF)%s%s%s",
                        entry, what ? " where " : "", what ? what : "", what ? " was expected" : "");
    return error_at(lx, lx->line, "%c: control character '\\x%02x'%s%s%s", entry,
                    (unsigned char)*s, what ? " where " : "", what ? what : "",
                    what ? " was expected" : "");
}

/* "X: expected WHAT, found '...'" for the entry of letter X */
static int expected(Lexer *lx, char entry, const char *what, const char *at)
{
    char buf[FOUND_BUF];
    if (is_control(at)) return control_error(lx, entry, what, at);
    return error_at(lx, lx->line, "%c: expected %s, found %s", entry, what,
                    describe(at, buf));
}

/* ------------------------------------------------------------------ */
/* numbers                                                             */

static const double pow10_exact[23] = {
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11,
    1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22
};

/* §3 number: [+-] digits [. digits] [(e|E) [+-] digits], a digit at least,
 * then a field end. Returns the end of the number, or NULL on a syntax error;
 * *overflow is set (and NULL returned) when it overflows a double.
 *
 * Exact fast path (Clinger, "How to read floating point numbers accurately",
 * PLDI 1990): an integer significand m <= 2^53 and a power of ten within ±22
 * are both exact doubles, so one IEEE multiplication or division gives the
 * correctly rounded result, the same bytes as strtod. Everything else - more
 * significant digits, larger exponents - goes to strtod. */
static const char *scan_number_full(const char *s, int in_vector, double *out, int *overflow)
{
    const char *q = s;
    uint64_t m = 0;
    long dexp = 0;
    int nsig = 0, ndig = 0, inexact = 0, neg = 0;
    *overflow = 0;
    if (*q == '+' || *q == '-') neg = *q++ == '-';
    for (; is_digit(*q); q++, ndig++) {
        if (nsig < 19) {
            m = m * 10 + (unsigned)(*q - '0');
            nsig += m != 0;
        } else {
            inexact |= *q != '0';
            if (dexp < 100000) dexp++;
            else inexact = 1;                 /* past the cap: strtod decides */
        }
    }
    if (*q == '.') {
        for (q++; is_digit(*q); q++, ndig++) {
            if (nsig < 19) {
                m = m * 10 + (unsigned)(*q - '0');
                nsig += m != 0;
                if (dexp > -100000) dexp--;
                else inexact = 1;
            } else {
                inexact |= *q != '0';
            }
        }
    }
    if (ndig == 0) return NULL;
    if (*q == 'e' || *q == 'E') {
        long e = 0;
        int eneg = 0;
        q++;
        if (*q == '+' || *q == '-') eneg = *q++ == '-';
        if (!is_digit(*q)) return NULL;
        for (; is_digit(*q); q++) {
            if (e < 100000) e = e * 10 + (*q - '0');
            else inexact = 1;
        }
        dexp += eneg ? -e : e;
    }
    if (!ends_field(*q, in_vector)) return NULL;
    if (m == 0) {
        *out = neg ? -0.0 : 0.0;
    } else if (!inexact && m <= (UINT64_C(1) << 53) && dexp >= -22 && dexp <= 22) {
        double v = (double)m;
        v = dexp < 0 ? v / pow10_exact[-dexp] : v * pow10_exact[dexp];
        *out = neg ? -v : v;
    } else {
        char *end;
        double v;
        errno = 0;
        v = strtod(s, &end);
        if (end != q) return NULL;            /* cannot happen: same syntax */
        if (errno == ERANGE && fabs(v) > 1.0) {
            *overflow = 1;
            return NULL;
        }
        *out = v;                             /* §3: underflow is what strtod gives */
    }
    return q;
}

/* The common case first: at most 19 digits in all, no exponent, a field
 * end, and then an exact conversion (as above). It gives what
 * scan_number_full gives, without its bookkeeping; anything else goes
 * there. */
static inline const char *scan_number(const char *s, int in_vector, double *out, int *overflow)
{
    const char *q = s;
    uint64_t m = 0;
    int nd = 0, nf = 0, neg = 0;
    if (*q == '+' || *q == '-') neg = *q++ == '-';
    for (; is_digit(*q) && nd < 19; q++, nd++) m = m * 10 + (unsigned)(*q - '0');
    if (*q == '.')
        for (q++; is_digit(*q) && nd < 19; q++, nd++, nf++) m = m * 10 + (unsigned)(*q - '0');
    /* a field end is no digit and no exponent; nf <= nd <= 19 <= 22; m == 0
     * gives a zero of the right sign */
    if (nd > 0 && ends_field(*q, in_vector) && m <= (UINT64_C(1) << 53)) {
        double v = (double)m / pow10_exact[nf];
        *overflow = 0;
        *out = neg ? -v : v;
        return q;
    }
    return scan_number_full(s, in_vector, out, overflow);
}

int scene_read_number(const char *s, double *out)
{
    int overflow;
    const char *q = scan_number(s, 1, out, &overflow);
    if (q == NULL) return overflow ? -1 : 0;
    return (int)(q - s);
}

static inline void skip_blanks(Lexer *lx) { lx->p = past_blanks(lx->p); }

/* A number at S that does not parse: EXPECT is what the message says was
 * expected, WHERE the field, for an overflow. */
static int bad_number(Lexer *lx, char entry, const char *expect, const char *where,
                      const char *s, int overflow, int in_vector)
{
    if (overflow) {
        const char *q = s;
        while (!ends_field(*q, in_vector)) q++;
        if (q - s > FOUND_MAX) q = s + FOUND_MAX;
        return error_at(lx, lx->line, "%c: number '%.*s' %s overflows a double",
                        entry, (int)(q - s), s, where);
    }
    return expected(lx, entry, expect, s);
}

/* one number field; WHAT reads "a number for the radius" in messages */
static int read_number(Lexer *lx, char entry, const char *what, double *out)
{
    const char *s, *q;
    int overflow;
    char buf[64];
    skip_blanks(lx);
    s = lx->p;
    q = scan_number(s, 0, out, &overflow);
    if (q == NULL) {
        char where[64];
        snprintf(buf, sizeof buf, "a number for %s", what);
        snprintf(where, sizeof where, "for %s", what);
        return bad_number(lx, entry, buf, where, s, overflow, 0);
    }
    lx->p = q;
    return 0;
}

/* §3: integer fields have no fraction or exponent and fit 32 bits */
static int read_int(Lexer *lx, char entry, const char *what, int32_t *out)
{
    const char *s, *q;
    int64_t v = 0;
    int neg = 0, ndig = 0, big = 0;
    char buf[64];
    skip_blanks(lx);
    s = q = lx->p;
    if (*q == '+' || *q == '-') neg = *q++ == '-';
    for (; is_digit(*q); q++, ndig++) {
        if (v <= INT64_C(10000000000)) v = v * 10 + (*q - '0');
        else big = 1;
    }
    if (ndig == 0 || !ends_field(*q, 0)) {
        snprintf(buf, sizeof buf, "an integer for %s", what);
        return expected(lx, entry, buf, s);
    }
    if (neg) v = -v;
    if (big || v > INT32_MAX || v < INT32_MIN)
        return error_at(lx, lx->line, "%c: %s %.*s does not fit in 32 bits",
                        entry, what, (int)(q - s > FOUND_MAX ? FOUND_MAX : q - s), s);
    *out = (int32_t)v;
    lx->p = q;
    return 0;
}

/* §3 vector: '(' three numbers ')', one optional comma between two numbers */
static int read_vec(Lexer *lx, char entry, const char *what, double out[3])
{
    const char *q;
    char buf[64];
    int i, overflow;
    skip_blanks(lx);
    if (*lx->p != '(') {
        snprintf(buf, sizeof buf, "'(' to open %s", what);
        return expected(lx, entry, buf, lx->p);
    }
    lx->p++;
    for (i = 0; i < 3; i++) {
        skip_blanks(lx);
        if (i > 0 && *lx->p == ',') {
            lx->p++;
            skip_blanks(lx);
            if (*lx->p == ',')
                return error_at(lx, lx->line, "%c: doubled ',' in %s", entry, what);
        } else if (i == 0 && *lx->p == ',') {
            return error_at(lx, lx->line, "%c: ',' before the first number of %s",
                            entry, what);
        }
        q = scan_number(lx->p, 1, &out[i], &overflow);
        if (q == NULL) {
            char where[64];
            snprintf(buf, sizeof buf, "a number (%d of 3) in %s", i + 1, what);
            snprintf(where, sizeof where, "in %s", what);
            return bad_number(lx, entry, buf, where, lx->p, overflow, 1);
        }
        lx->p = q;
    }
    skip_blanks(lx);
    if (*lx->p == ',')
        return error_at(lx, lx->line, "%c: ',' after the last number of %s", entry, what);
    if (*lx->p != ')') {
        snprintf(buf, sizeof buf, "')' after 3 numbers of %s", what);
        return expected(lx, entry, buf, lx->p);
    }
    lx->p++;
    return 0;
}

/* §3: magnitudes above 1e18 are errors, so that every product stays finite */
static int check_magnitude(Lexer *lx, char entry, const char *what, const double *v, int n)
{
    int i;
    for (i = 0; i < n; i++)
        if (fabs(v[i]) > SCENE_MAX_COORD)
            return error_at(lx, lx->line, "%c: %s: magnitude of %g exceeds 1e18",
                            entry, what, v[i]);
    return 0;
}

static int read_coords(Lexer *lx, char entry, const char *what, double out[3])
{
    if (read_vec(lx, entry, what, out) != 0) return -1;
    return check_magnitude(lx, entry, what, out, 3);
}

static int read_bounded(Lexer *lx, char entry, const char *what, double *out)
{
    if (read_number(lx, entry, what, out) != 0) return -1;
    return check_magnitude(lx, entry, what, out, 1);
}

/* A '#' comment to the end of the line. §3: control characters other than
 * tab and the CR of a CRLF are errors, in comments too. */
static int skip_comment(Lexer *lx)
{
    const unsigned char *p = (const unsigned char *)lx->p;
    for (;; p++) {
        if (*p >= 0x20 && *p != 0x7f) continue;
        if (*p == '\t') continue;
        if (at_line_end((const char *)p)) break;
        lx->p = (const char *)p;
        return error_at(lx, lx->line, "control character '\\x%02x' in a comment", *p);
    }
    lx->p = (const char *)p;
    return 0;
}

/* after the last field: blanks, an optional comment, then the line end */
static int end_entry(Lexer *lx, char entry)
{
    char buf[FOUND_BUF];
    const char *p;
    skip_blanks(lx);
    p = lx->p;
    if (*p == '#') return skip_comment(lx);
    if (at_line_end(p)) return 0;
    if (is_control(p)) return control_error(lx, entry, NULL, p);
    return error_at(lx, lx->line, "%c: unexpected extra field %s", entry, describe(p, buf));
}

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

/* ------------------------------------------------------------------ */
/* entries                                                             */

static int parse_g(Lexer *lx, Builder *b)
{
    Scene *sc = b->sc;
    int32_t w, h, depth;
    double bg[3], amb[3];
    if (read_int(lx, 'G', "the width", &w)) return -1;
    if (w < 1) return error_at(lx, lx->line, "G: the width must be at least 1, found %ld", (long)w);
    if (read_int(lx, 'G', "the height", &h)) return -1;
    if (h < 1) return error_at(lx, lx->line, "G: the height must be at least 1, found %ld", (long)h);
    if ((int64_t)w * h > SCENE_MAX_PIXELS)
        return error_at(lx, lx->line, "G: %ldx%ld is %lld pixels, more than 2^28 (%ld)",
                        (long)w, (long)h, (long long)w * h, (long)SCENE_MAX_PIXELS);
    if (read_int(lx, 'G', "maxRayDepth", &depth)) return -1;
    if (depth < 0) return error_at(lx, lx->line, "G: maxRayDepth must be >= 0, found %ld", (long)depth);
    if (read_vec(lx, 'G', "the background colour", bg) ||
        read_vec(lx, 'G', "the ambient light", amb) || end_entry(lx, 'G'))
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
    if (read_int(lx, 'C', "the camera index", &c.index) ||
        read_coords(lx, 'C', "the position", c.pos) ||
        read_coords(lx, 'C', "the gaze", c.gaze))
        return -1;
    g = v3_norm(v3_load(c.gaze));
    if (g.x == 0 && g.y == 0 && g.z == 0)
        return error_at(lx, lx->line, "C: the gaze (0 0 0) is a zero vector");
    if (read_coords(lx, 'C', "the up vector", c.up)) return -1;
    u = v3_norm(v3_load(c.up));
    if (u.x == 0 && u.y == 0 && u.z == 0)
        return error_at(lx, lx->line, "C: the up vector (0 0 0) is a zero vector");
    if (v3_len(v3_cross(u, g)) < 1e-9)        /* §4: "parallel" */
        return error_at(lx, lx->line, "C: the up vector (%g %g %g) is parallel to the gaze (%g %g %g)",
                        c.up[0], c.up[1], c.up[2], c.gaze[0], c.gaze[1], c.gaze[2]);
    if (read_bounded(lx, 'C', "left", &c.left) || read_bounded(lx, 'C', "right", &c.right))
        return -1;
    if (c.left == c.right)
        return error_at(lx, lx->line, "C: left equals right (%g): the image plane has no width", c.left);
    if (read_bounded(lx, 'C', "bottom", &c.bottom) || read_bounded(lx, 'C', "top", &c.top))
        return -1;
    if (c.bottom == c.top)
        return error_at(lx, lx->line, "C: bottom equals top (%g): the image plane has no height", c.bottom);
    if (read_bounded(lx, 'C', "the distance", &c.distance)) return -1;
    if (!(c.distance > 0))
        return error_at(lx, lx->line, "C: the distance must be > 0, found %g", c.distance);
    if (read_bounded(lx, 'C', "nearClip", &c.near_clip)) return -1;
    if (c.near_clip < 0)
        return error_at(lx, lx->line, "C: nearClip must be >= 0, found %g", c.near_clip);
    if (read_bounded(lx, 'C', "farClip", &c.far_clip)) return -1;
    if (!(c.far_clip > c.near_clip))
        return error_at(lx, lx->line, "C: farClip (%g) must be greater than nearClip (%g)",
                        c.far_clip, c.near_clip);
    if (end_entry(lx, 'C')) return -1;
    gr = next_cap(b, sc->ncam, &b->cap_cam, &nc);
    if (gr < 0) return out_of_memory(lx);
    if (gr > 0) {
        int fail = 0;
        grow_cameras(sc, &b->cam_line, nc, &fail);
        if (fail) return out_of_memory(lx);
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
    if (read_int(lx, 'M', "the material index", &m.index) ||
        read_vec(lx, 'M', "ambient", m.ambient) ||
        read_vec(lx, 'M', "diffuse", m.diffuse) ||
        read_vec(lx, 'M', "specular", m.specular) ||
        read_number(lx, 'M', "specExp", &m.spec_exp))
        return -1;
    if (m.spec_exp < 0)
        return error_at(lx, lx->line, "M: specExp must be >= 0, found %g", m.spec_exp);
    if (read_vec(lx, 'M', "reflection", m.reflection) ||
        read_number(lx, 'M', "refrIndex", &m.refr_index) ||
        read_vec(lx, 'M', "attenuation", m.attenuation))
        return -1;
    for (k = 0; k < 3; k++) {
        if (m.attenuation[k] < 1) m.transparent = 1;      /* §7 */
        if (m.reflection[k] != 0) m.reflective = 1;
        if (m.specular[k] != 0) m.specular_on = 1;
    }
    if (m.transparent && !(m.refr_index > 0))
        return error_at(lx, lx->line,
                        "M: refrIndex must be > 0 on a transparent material "
                        "(attenuation below 1), found %g", m.refr_index);
    if (end_entry(lx, 'M')) return -1;
    gr = next_cap(b, sc->nmat, &b->cap_mat, &nc);
    if (gr < 0) return out_of_memory(lx);
    if (gr > 0) {
        int fail = 0;
        grow_materials(sc, &b->mat_line, nc, &fail);
        if (fail) return out_of_memory(lx);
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
    if (read_coords(lx, 'L', "the position", l.pos) ||
        read_coords(lx, 'L', "the intensity", l.intensity))
        return -1;
    if (l.intensity[0] < 0 || l.intensity[1] < 0 || l.intensity[2] < 0)
        return error_at(lx, lx->line, "L: negative intensity (%g %g %g)",
                        l.intensity[0], l.intensity[1], l.intensity[2]);
    if (end_entry(lx, 'L')) return -1;
    gr = next_cap(b, sc->nlight, &b->cap_light, &nc);
    if (gr < 0) return out_of_memory(lx);
    if (gr > 0) {
        int fail = 0;
        grow_lights(sc, nc, &fail);
        if (fail) return out_of_memory(lx);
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
static inline const char *quick_number(const char *p, int in_vector, double *out)
{
    int overflow;
    p = scan_number(past_blanks(p), in_vector, out, &overflow);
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
        if (read_coords(lx, 'S', "the centre", c) || read_bounded(lx, 'S', "the radius", &r))
            return -1;
        if (!(r > 0))
            return error_at(lx, lx->line, "S: the radius must be > 0, found %g", r);
        if (read_int(lx, 'S', "the material index", &mat) || end_entry(lx, 'S')) return -1;
    }
    if (push_sphere(b, c, r, mat) != 0) return out_of_memory(lx);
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
    else if (read_coords(lx, 'T', "v1", v) || read_coords(lx, 'T', "v2", v + 3) ||
             read_coords(lx, 'T', "v3", v + 6) ||
             read_int(lx, 'T', "the material index", &mat) || end_entry(lx, 'T'))
        return -1;
    for (k = 0; k < 9; k++) f[k] = (float)v[k];
    /* §4: zero area in double from the parsed values; or, once stored in
     * float, no normal. Dropped, but kept until the materials are checked. */
    a = v3_load(v);
    n = v3_cross(v3_sub(v3_load(v + 3), a), v3_sub(v3_load(v + 6), a));
    if (n.x == 0 && n.y == 0 && n.z == 0) {
        warning_at(lx, lx->line, "T: triangle with zero area (collinear vertices) dropped");
        f[0] = NAN;
        b->ndropped++;
    } else if (!float_normal_ok(f)) {
        warning_at(lx, lx->line, "T: triangle too thin for single precision (no normal) dropped");
        f[0] = NAN;
        b->ndropped++;
    }
    if (push_triangle(b, f, mat) != 0) return out_of_memory(lx);
    return 0;
}

static void parse_entry(Lexer *lx, Builder *b)
{
    const char *s = lx->p;
    char c = *s, buf[FOUND_BUF];
    if (!ends_field(s[1], 0) ||
        !(c == 'G' || c == 'C' || c == 'M' || c == 'L' || c == 'S' || c == 'T')) {
        if (c >= 'a' && c <= 'z' && ends_field(s[1], 0))
            error_at(lx, lx->line, "unknown entry type %s (entry letters are upper case)",
                     describe(s, buf));
        else
            error_at(lx, lx->line, "unknown entry type %s (expected G, C, M, L, S or T)",
                     describe(s, buf));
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

/* The line pass: every line once; after an error, on with the next line. */
static void parse_lines(Lexer *lx, Builder *b)
{
    const char *p = lx->p;
    while (p < lx->end && lx->nerrors <= SCENE_MAX_ERRORS && !lx->fatal) {
        lx->line++;
        lx->p = p = past_blanks(p);
        if (*p == '#')
            skip_comment(lx);
        else if (*p == '\r' && p[1] != '\n')
            error_at(lx, lx->line, "lone carriage return (lines end in LF or CRLF)");
        else if (is_control(p))
            error_at(lx, lx->line, "control character '\\x%02x' in the line", (unsigned char)*p);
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
typedef struct MatWalk {
    Scene          *sc;
    const MatIndex *mi;
    Issues         *is;
    uint32_t        isph, itri;
} MatWalk;

/* line LINE, whose first byte past the blanks is C */
static void walk_line(MatWalk *w, int c, unsigned long line)
{
    int32_t raw;
    if (c == 'S' && w->isph < w->sc->nsph) raw = (int32_t)w->sc->sph_mat[w->isph++];
    else if (c == 'T' && w->itri < w->sc->ntri) raw = (int32_t)w->sc->tri_mat[w->itri++];
    else return;
    if (slot_of(w->mi, raw) == UINT32_MAX)
        add_issue(w->is, line, "%c: material %ld is not defined (no M entry)", c, (long)raw);
}

static void walk_pieces(Lexer *lx, MatWalk *w);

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
    if (lx->src != NULL) walk_pieces(lx, &w);
    else
        for (p = lx->p; p < lx->end; p = line_after(p, lx->end)) walk_line(&w, *past_blanks(p), ++line);
    /* A file read again may have changed since the pass. A walk that met
     * every S and T entry met each unknown index too, as an issue; one
     * that did not leaves indices unmapped, which must not reach the
     * renderer. */
    if (w.isph != sc->nsph || w.itri != sc->ntri)
        error_at(lx, 0, "the file changed while it was read");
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
    Issues *is;
    IndexLine *il;
    uint32_t i, n;
    int k;
    is = calloc(1, sizeof *is);
    n = sc->nmat > sc->ncam ? sc->nmat : sc->ncam;
    il = mem_alloc((n ? n : 1) * sizeof *il);
    if (is == NULL || il == NULL) {
        free(is);
        mem_free(il);
        return out_of_memory(lx);
    }
    if (b->ng == 0) error_at(lx, 0, "no G entry (image size, depth, background, ambient)");
    for (i = 1; i < b->ng && i < sizeof b->g_lines / sizeof b->g_lines[0]; i++)
        add_issue(is, b->g_lines[i], "G: duplicate G entry (the first is on line %lu)",
                  b->g_lines[0]);
    check_duplicates(sc, b, is, 1, il);
    check_duplicates(sc, b, is, 0, il);
    /* the materials in index order, permuted in place (a million of them
     * take 150 MB): slot i takes the material il[i].slot, cycle by cycle */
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
        error_at(lx, is->item[k].line, "%s", is->item[k].msg);
    free(is);
    mem_free(il);
    if (lx->nerrors > 0) return -1;
    if (b->ndropped > 0) compact_triangles(sc);
    if (sc->ncam == 0) warning_at(lx, 0, "no camera (C entry): nothing to render");
    return 0;
}

/* ------------------------------------------------------------------ */
/* the file                                                            */

/* The scene text with a '\0' after it: BUF[LEN] == '\0'. MAPPED is the size
 * of the mapping when the file is mapped, 0 when BUF is from mem_alloc. */
typedef struct Text {
    char  *buf;
    size_t len, mapped;
} Text;

/* A regular file mapped privately (writable: the reader may cut it at a NUL)
 * over an anonymous mapping one page longer, so the byte after the file is
 * a zero even when its size is a multiple of the page size. Mapping reads
 * the page cache in place: no copy, no fresh memory to clear - a third of the
 * reading time of a 130 MB scene. -1 when the system cannot: read instead. */
static int map_file(int fd, size_t len, Text *t)
{
#if defined(__linux__) && defined(MAP_ANONYMOUS)
    long page = sysconf(_SC_PAGESIZE);
    size_t size;
    void *base, *f;
    if (page <= 0 || len > SIZE_MAX - 2 * (size_t)page) return -1;
    size = (len / (size_t)page + 1) * (size_t)page;
    base = mmap(NULL, size, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (base == MAP_FAILED) return -1;
    f = mmap(base, len, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_FIXED, fd, 0);
    if (f == MAP_FAILED) {
        munmap(base, size);
        return -1;
    }
#ifdef MADV_POPULATE_READ
    /* the page tables in one call rather than a fault per page (Linux 5.14;
     * an older kernel says EINVAL and the faults happen as before) */
    (void)madvise(f, len, MADV_POPULATE_READ);
#endif
    t->buf = base;
    t->len = len;
    t->mapped = size;
    t->buf[len] = '\0';
    return 0;
#else
    (void)fd; (void)len; (void)t;
    return -1;
#endif
}

static void text_free(Text *t)
{
#if defined(__linux__) && defined(MAP_ANONYMOUS)
    if (t->mapped > 0) munmap(t->buf, t->mapped);
    else
#endif
        mem_free(t->buf);
    memset(t, 0, sizeof *t);
}

/* The whole of the open file FD (ST: its fstat): mapped, or read() into
 * one buffer. -1 with errno. */
static int read_whole_file(int fd, const struct stat *st, Text *t)
{
    char *buf = NULL, *nb;
    size_t cap = 65536, n = 0;
    ssize_t got;
    int saved;
    memset(t, 0, sizeof *t);
    if (S_ISREG(st->st_mode) && st->st_size > 0) {
        if ((uintmax_t)st->st_size >= SIZE_MAX / 2) {
            errno = ENOMEM;
            return -1;
        }
        if (map_file(fd, (size_t)st->st_size, t) == 0) return 0;
        cap = (size_t)st->st_size + 1;     /* +1: EOF is seen without a regrow */
    }
    buf = mem_alloc(cap + 1);
    if (buf == NULL) {
        errno = ENOMEM;
        return -1;
    }
    for (;;) {
        if (n == cap) {
            if (cap > SIZE_MAX / 4) {
                errno = ENOMEM;
                goto fail;
            }
            nb = mem_realloc(buf, cap * 2 + 1);
            if (nb == NULL) {
                errno = ENOMEM;
                goto fail;
            }
            buf = nb;
            cap *= 2;
        }
        got = read(fd, buf + n, cap - n);
        if (got < 0) {
            if (errno == EINTR) continue;
            goto fail;
        }
        if (got == 0) break;
        n += (size_t)got;
    }
    buf[n] = '\0';
    t->buf = buf;
    t->len = n;
    return 0;
fail:
    saved = errno;
    mem_free(buf);
    errno = saved;
    return -1;
}

/* ------------------------------------------------------------------ */
/* the line pass on several threads                                   */

/* A file from PARSE_SPLIT_MIN bytes up is cut at line ends into one part
 * per thread (at most PAR_MAX). Each part first counts its lines and its
 * entries of each kind; then every array is made at its full size, here,
 * and each part reads its lines into its own slices of them, numbered and
 * placed as one pass would - so the parts' threads allocate nothing (a
 * thread that does gets an arena of its own from malloc, 64 MB of address
 * space kept to the end) - and the warnings the parts kept are shown in
 * order. A part shows no error: when one meets an error, or the G entry is
 * not there exactly once, the parts' work is dropped and the file is read
 * again by one pass, which says it all in line order. */
#define PARSE_SPLIT_MIN ((size_t)4 << 20)

typedef struct Part {
    Lexer         lx;       /* line: the lines before the part */
    Builder       b;        /* cap_*: its entries of each kind, counted */
    Scene         sc;       /* slices */
    unsigned long lines;
    Issues        log;
} Part;

/* the part's lines, and its entries of each kind (an entry line that is no
 * error adds one element of its kind, and no other line does) */
static void *part_count(void *arg)
{
    Part *pt = arg;
    const char *p, *end = pt->lx.end;
    for (p = pt->lx.p; p < end; p = line_after(p, end)) {
        const char *q = past_blanks(p);
        if (ends_field(q[1], 0)) {
            switch (*q) {
            case 'S': pt->b.cap_sph++; break;
            case 'T': pt->b.cap_tri++; break;
            case 'M': pt->b.cap_mat++; break;
            case 'C': pt->b.cap_cam++; break;
            case 'L': pt->b.cap_light++; break;
            default: break;
            }
        }
        pt->lines++;
    }
    return NULL;
}

static void *part_read(void *arg)
{
    Part *pt = arg;
    parse_lines(&pt->lx, &pt->b);
    return NULL;
}

/* entries of each kind: a part's caps summed, over all parts or those
 * before one */
typedef struct Counts {
    uint64_t sph, tri, mat, cam, light;
} Counts;

static void add_counts(Counts *c, const Builder *b)
{
    c->sph += b->cap_sph;
    c->tri += b->cap_tri;
    c->mat += b->cap_mat;
    c->cam += b->cap_cam;
    c->light += b->cap_light;
}

/* SC's arrays and B's lines made at the counts C */
static int make_arrays(Scene *sc, Builder *b, const Counts *c)
{
    int fail = 0;
    if (c->sph > 0) grow_spheres(sc, (size_t)c->sph, &fail);
    if (c->tri > 0) grow_triangles(sc, (size_t)c->tri, &fail);
    if (c->mat > 0) grow_materials(sc, &b->mat_line, (size_t)c->mat, &fail);
    if (c->cam > 0) grow_cameras(sc, &b->cam_line, (size_t)c->cam, &fail);
    if (c->light > 0) grow_lights(sc, (size_t)c->light, &fail);
    return fail ? -1 : 0;
}

/* part PT's slices of ALL and B's lines, from the counts AT of the parts
 * before it */
static void slice(Part *pt, const Scene *all, const Builder *b, const Counts *at)
{
    Scene *sc = &pt->sc;
    if (all->sph_x != NULL) {
        sc->sph_x = all->sph_x + at->sph;
        sc->sph_y = all->sph_y + at->sph;
        sc->sph_z = all->sph_z + at->sph;
        sc->sph_r = all->sph_r + at->sph;
        sc->sph_mat = all->sph_mat + at->sph;
        sc->sph_order = all->sph_order + at->sph;
    }
    if (all->tri_v != NULL) {
        sc->tri_v = all->tri_v + 9 * at->tri;
        sc->tri_mat = all->tri_mat + at->tri;
    }
    if (all->mat != NULL) {
        sc->mat = all->mat + at->mat;
        pt->b.mat_line = b->mat_line + at->mat;
    }
    if (all->cam != NULL) {
        sc->cam = all->cam + at->cam;
        pt->b.cam_line = b->cam_line + at->cam;
    }
    if (all->light != NULL) sc->light = all->light + at->light;
}

/* the part read its lines without an error and filled its slices */
static int part_done(const Part *pt)
{
    const Scene *sc = &pt->sc;
    const Builder *b = &pt->b;
    return pt->lx.nerrors == 0 && !pt->lx.fatal && sc->nsph == b->cap_sph &&
           sc->ntri == b->cap_tri && sc->nmat == b->cap_mat && sc->ncam == b->cap_cam &&
           sc->nlight == b->cap_light;
}

/* The line pass over LX's text in up to THREADS parts, into B: 1 when
 * done, 0 when the one pass must read it (and B is as it was). */
static int parse_parts(Lexer *lx, Builder *b, int threads)
{
    Scene *sc = b->sc, all;
    Part *part;
    int n = threads < PAR_MAX ? threads : PAR_MAX, k, done = 0;
    size_t len = (size_t)(lx->end - lx->p);
    const char *at = lx->p;
    Counts c = {0, 0, 0, 0, 0};
    unsigned long lines = 0, ng = 0;
    if (n < 2 || len < PARSE_SPLIT_MIN) return 0;
    part = calloc((size_t)n, sizeof *part);
    if (part == NULL) return 0;
    for (k = 0; k < n; k++) {           /* parts end after a line feed */
        const char *to = lx->end;
        if (k + 1 < n) {
            const char *cut = lx->p + len / (size_t)n * (size_t)(k + 1);
            to = cut < at ? at : line_after(cut, lx->end);
        }
        part[k].lx.path = lx->path;
        part[k].lx.quiet = lx->quiet;   /* no diag: errors unsaid, warnings kept */
        part[k].lx.log = lx->quiet ? NULL : &part[k].log;
        part[k].lx.p = at;
        part[k].lx.end = to;
        part[k].b.sc = &part[k].sc;
        part[k].b.fixed = 1;
        at = to;
    }
    par_run(part_count, part, sizeof *part, n);
    for (k = 0; k < n; k++) add_counts(&c, &part[k].b);
    memset(&all, 0, sizeof all);
    /* The shortest entries: "S(0 0 0)1 0" (11 bytes), a T 23, an M 40, a C
     * 37, an L 15. More counted than fits is a file of errors, for the one
     * pass (which stops at the 21st) rather than arrays at its size. */
    if (c.sph > UINT32_MAX || c.tri > UINT32_MAX || c.mat > UINT32_MAX || c.cam > UINT32_MAX ||
        c.light > UINT32_MAX || 11 * c.sph + 23 * c.tri + 40 * c.mat + 37 * c.cam + 15 * c.light > len)
        goto out;
    if (make_arrays(&all, b, &c) != 0) goto out;
    memset(&c, 0, sizeof c);
    for (k = 0; k < n; k++) {           /* each part's slices and numbers */
        Part *pt = &part[k];
        slice(pt, &all, b, &c);
        pt->b.ntri_written = (uint32_t)c.tri;
        pt->lx.line = lines;
        add_counts(&c, &pt->b);
        lines += pt->lines;
    }
    par_run(part_read, part, sizeof *part, n);
    for (k = 0; k < n; k++) {
        if (!part_done(&part[k])) goto out;
        ng += part[k].b.ng;
    }
    if (ng != 1) goto out;
    all.nsph = (uint32_t)c.sph;
    all.ntri = (uint32_t)c.tri;
    all.nmat = (uint32_t)c.mat;
    all.ncam = (uint32_t)c.cam;
    all.nlight = (uint32_t)c.light;
    for (k = 0; k < n; k++) {
        const Part *pt = &part[k];
        if (pt->b.ng > 0) {             /* the one G entry */
            all.width = pt->sc.width;
            all.height = pt->sc.height;
            all.max_depth = pt->sc.max_depth;
            memcpy(all.background, pt->sc.background, sizeof all.background);
            memcpy(all.ambient, pt->sc.ambient, sizeof all.ambient);
            b->g_lines[0] = pt->b.g_lines[0];
        }
        b->ndropped += pt->b.ndropped;
    }
    *sc = all;
    memset(&all, 0, sizeof all);
    done = 1;
    b->ng = 1;                          /* the checks read no more of B */
    for (k = 0; k < n; k++) {           /* the warnings, in line order */
        int i;
        for (i = 0; i < part[k].log.n; i++)
            warning_at(lx, part[k].log.item[i].line, "%s", part[k].log.item[i].msg);
        lx->nwarnings += part[k].lx.nwarnings - part[k].log.n;
    }
out:
    if (!done) {                        /* B as it was */
        mem_free(b->mat_line);
        mem_free(b->cam_line);
        b->mat_line = b->cam_line = NULL;
    }
    scene_free(&all);                   /* zeroed when it became B's */
    free(part);
    return done;
}

/* After the line pass into B: the error of a NUL on line NUL_LINE (0:
 * none), the checks that span entries, the count of warnings not shown.
 * 0, or -1 with SC freed. */
static int parse_end(Scene *sc, Lexer *lx, Builder *b, unsigned long nul_line)
{
    if (nul_line > 0 && lx->nerrors <= SCENE_MAX_ERRORS)
        error_at(lx, nul_line, "NUL byte in the file (not a text scene?)");
    if (lx->nerrors == 0) check_scene(lx, b);
    if (!lx->quiet && lx->nwarnings > SCENE_MAX_WARNINGS)
        fprintf(lx->diag, "%s: warning: %ld more warnings\n", lx->path,
                lx->nwarnings - SCENE_MAX_WARNINGS);
    mem_free(b->mat_line);
    mem_free(b->cam_line);
    if (lx->nerrors > 0) {
        scene_free(sc);
        return -1;
    }
    return 0;
}

/* the UTF-8 byte-order mark (§3) at the start of BUF[0..LEN) */
static int has_bom(const char *buf, size_t len)
{
    return len >= 3 && (unsigned char)buf[0] == 0xef && (unsigned char)buf[1] == 0xbb &&
           (unsigned char)buf[2] == 0xbf;
}

/* §4: a NUL is reported on its own line, after the lines before it, and
 * nothing from the start of its line on is read. For the NUL at NUL in
 * BUF, which starts at a line start: where its line starts, and in
 * *BEFORE how many lines come before it. */
static size_t nul_line_start(const char *buf, const char *nul, unsigned long *before)
{
    const char *ls = nul, *q;
    while (ls > buf && ls[-1] != '\n') ls--;
    *before = 0;
    for (q = buf; (q = memchr(q, '\n', (size_t)(ls - q))) != NULL; q++) (*before)++;
    return (size_t)(ls - buf);
}

/* Parse BUF[0..LEN) with BUF[LEN] == '\0'; may write into BUF. */
static int parse_buffer(Scene *sc, Lexer *lx, char *buf, size_t len, int threads)
{
    Builder b;
    char *nul;
    unsigned long nul_line = 0;
    memset(&b, 0, sizeof b);
    b.sc = sc;
    lx->p = buf;
    lx->end = buf + len;
    nul = memchr(buf, '\0', len);
    if (nul != NULL) {
        size_t ls = nul_line_start(buf, nul, &nul_line);
        nul_line++;
        buf[ls] = '\0';
        lx->end = buf + ls;
    }
    if (has_bom(buf, (size_t)(lx->end - buf))) lx->p = buf + 3;
    {
        const char *start = lx->p;
        if (!parse_parts(lx, &b, threads)) parse_lines(lx, &b);
        lx->p = start;                  /* for the checks' walk */
    }
    return parse_end(sc, lx, &b, nul_line);
}

/* ------------------------------------------------------------------ */
/* the one pass over a file read in pieces                            */

/* A file that is not read on several threads is read in pieces into one
 * buffer, each piece's whole lines parsed and the rest moved to the front
 * for the next read. A page of the page cache mapped into the process costs
 * about 1.4 us at its first touch on the machines measured (16 ms for a
 * 44 MB file, each page touched once), where read() copies the same 44 MB
 * in 4.3 ms into a buffer that stays in the caches. */
#define SCENE_PIECE ((size_t)256 << 10)
#define SCENE_PIECE_MAX (SIZE_MAX / 4)   /* a buffer that may still double */

/* where the pieces come from: the file FD, or TEXT[0..LEN) (the tests'),
 * read again as AGAIN[0..AGAIN_LEN) when AGAIN is not NULL (a file changed
 * in between); PIECE: the size of the reads */
typedef struct Source {
    int         fd;
    const char *text, *again;
    size_t      len, at, piece, again_len;
} Source;

/* a source of the file FD, or (FD -1) of TEXT[0..LEN), read again as AGAIN */
static void source_init(Source *src, int fd, const char *text, size_t len, const char *again,
                        size_t again_len)
{
    memset(src, 0, sizeof *src);
    src->fd = fd;
    src->text = text;
    src->len = len;
    src->again = again;
    src->again_len = again_len;
}

/* up to N bytes into DST: how many (0 at the end), or -1 with errno. A
 * text gives short reads of 1 to N bytes, as a file may. */
static ssize_t source_read(Source *src, char *dst, size_t n)
{
    if (src->text == NULL) {
        ssize_t got;
        do got = read(src->fd, dst, n);
        while (got < 0 && errno == EINTR);
        return got;
    }
    if (n > 1) n = 1 + src->at % n;
    if (n > src->len - src->at) n = src->len - src->at;
    memcpy(dst, src->text + src->at, n);
    src->at += n;
    return (ssize_t)n;
}

/* back to the start of SRC: 0, or -1 with errno */
static int source_rewind(Source *src)
{
    if (src->text != NULL) {
        if (src->again != NULL) {
            src->text = src->again;
            src->len = src->again_len;
        }
        src->at = 0;
        return 0;
    }
    return lseek(src->fd, 0, SEEK_SET) == 0 ? 0 : -1;
}

/* resolve_materials' walk over the text read again in pieces: the first
 * byte past the blanks of each line the pass read (lx->line of them) */
static void walk_pieces(Lexer *lx, MatWalk *w)
{
    char *buf = malloc(lx->src->piece);
    unsigned long line = 1;
    size_t skip = lx->bom;
    int start = 1;
    ssize_t got = 0, i;
    if (buf == NULL) {
        out_of_memory(lx);
        return;
    }
    if (source_rewind(lx->src) != 0) {
        error_at(lx, 0, "cannot read: %s", strerror(errno));
        free(buf);
        return;
    }
    while (line <= lx->line && (got = source_read(lx->src, buf, lx->src->piece)) > 0)
        for (i = 0; i < got && line <= lx->line; i++) {
            if (skip > 0) {
                skip--;
                continue;
            }
            if (start && !is_blank(buf[i])) {
                walk_line(w, buf[i], line);
                start = 0;
            }
            if (buf[i] == '\n') {
                line++;
                start = 1;
            }
        }
    if (got < 0) error_at(lx, 0, "cannot read: %s", strerror(errno));
    free(buf);
}

/* the last line feed in BUF[0..N), or NULL */
static char *last_lf(char *buf, size_t n)
{
    while (n > 0)
        if (buf[--n] == '\n') return buf + n;
    return NULL;
}

/* The one pass over SRC in pieces of PIECE bytes (at least 1; the buffer
 * doubles while a line is longer, so a line of L bytes costs up to 2L of
 * memory, where a mapped file costs none), into SC: what parse_buffer
 * gives for the whole text on one thread, message for message. But for a
 * read that fails: the lines before it are parsed and say what they say,
 * then "cannot read" (parse_buffer says only that); either way the scene
 * is dropped. */
static int parse_pieces(Scene *sc, Lexer *lx, Source *src, size_t piece)
{
    Builder b;
    char *buf, *nb;
    size_t cap = piece < 1 ? 1 : piece > SCENE_PIECE_MAX ? SCENE_PIECE_MAX : piece, have = 0;
    unsigned long nul_line = 0;
    int end_of_text = 0, first = 1, failed = 0;
    memset(&b, 0, sizeof b);
    b.sc = sc;
    src->piece = cap;
    lx->src = src;
    /* malloc, not mem_alloc: a buffer this size is not worth a mapping of
     * its own, and it is made once and stays in the caches */
    buf = malloc(cap + 1);
    if (buf == NULL) out_of_memory(lx);
    while (!end_of_text && lx->nerrors <= SCENE_MAX_ERRORS && !lx->fatal) {
        size_t lines, start = 0;
        char *lf, *nul, saved;
        while (have < cap) {            /* fill the buffer */
            ssize_t got = source_read(src, buf + have, cap - have);
            if (got < 0) {              /* the scene is dropped: no more lines */
                error_at(lx, 0, "cannot read: %s", strerror(errno));
                failed = 1;
                break;
            }
            if (got == 0) {
                end_of_text = 1;
                break;
            }
            have += (size_t)got;
        }
        if (failed) break;
        /* a NUL ends the text (looked for in the whole buffer, so that a
         * NUL in a line longer than the buffer does not grow it) */
        nul = memchr(buf, '\0', have);
        if (nul != NULL) {
            lines = nul_line_start(buf, nul, &nul_line);
            nul_line += lx->line + 1;
            end_of_text = 1;
        } else {
            /* the whole lines: up to the last line feed, or all at the end */
            lf = end_of_text ? NULL : last_lf(buf, have);
            if (!end_of_text && lf == NULL) {   /* a line longer than the buffer */
                if (cap > SCENE_PIECE_MAX || (nb = realloc(buf, cap * 2 + 1)) == NULL) {
                    out_of_memory(lx);
                    break;
                }
                buf = nb;
                cap *= 2;
                continue;
            }
            lines = end_of_text ? have : (size_t)(lf - buf) + 1;
        }
        if (first && has_bom(buf, lines)) start = lx->bom = 3;
        first = 0;
        saved = buf[lines];
        buf[lines] = '\0';
        lx->p = buf + start;
        lx->end = buf + lines;
        parse_lines(lx, &b);
        buf[lines] = saved;
        memmove(buf, buf + lines, have - lines);
        have -= lines;
    }
    free(buf);
    lx->p = lx->end = NULL;             /* the checks read SRC again */
    return parse_end(sc, lx, &b, nul_line);
}

static void lex_init(Lexer *lx, const char *path, FILE *diag, int quiet)
{
    memset(lx, 0, sizeof *lx);
    lx->path = path;
    lx->diag = diag;
    lx->quiet = quiet;
}

int scene_load(Scene *sc, const char *path, FILE *diag, int quiet, int threads)
{
    Lexer lx;
    struct stat st;
    Text text;
    int rc = -1, fd, ok;
    memset(sc, 0, sizeof *sc);
    lex_init(&lx, path, diag, quiet);
    fd = open(path, O_RDONLY);
    ok = fd >= 0 && fstat(fd, &st) == 0;
    if (ok && S_ISDIR(st.st_mode)) {
        errno = EISDIR;
        ok = 0;
    }
    /* A regular file (which the checks can read again) in pieces, unless
     * it is big enough for the parts on the threads; anything else whole. */
    if (ok && S_ISREG(st.st_mode) && (threads < 2 || (uintmax_t)st.st_size < PARSE_SPLIT_MIN)) {
        Source src;
        source_init(&src, fd, NULL, 0, NULL, 0);
        rc = parse_pieces(sc, &lx, &src, SCENE_PIECE);
    } else if (ok) {
        ok = read_whole_file(fd, &st, &text) == 0;
        if (ok) {
            rc = parse_buffer(sc, &lx, text.buf, text.len, threads);
            text_free(&text);
        }
    }
    if (!ok) error_at(&lx, 0, "cannot read: %s", strerror(errno));
    if (fd >= 0) close(fd);
    return rc;
}

int scene_parse(Scene *sc, const char *name, const char *text, size_t len,
                FILE *diag, int quiet, int threads)
{
    Lexer lx;
    char *buf;
    int rc;
    memset(sc, 0, sizeof *sc);
    lex_init(&lx, name, diag, quiet);
    buf = malloc(len + 1);
    if (buf == NULL) {
        error_at(&lx, 0, "out of memory");
        return -1;
    }
    memcpy(buf, text, len);
    buf[len] = '\0';
    rc = parse_buffer(sc, &lx, buf, len, threads);
    free(buf);
    return rc;
}

int scene_parse_changed(Scene *sc, const char *name, const char *text, size_t len,
                        const char *again, size_t again_len, FILE *diag, int quiet,
                        size_t piece)
{
    Lexer lx;
    Source src;
    memset(sc, 0, sizeof *sc);
    lex_init(&lx, name, diag, quiet);
    source_init(&src, -1, text, len, again, again_len);
    return parse_pieces(sc, &lx, &src, piece);
}

int scene_parse_pieces(Scene *sc, const char *name, const char *text, size_t len,
                       FILE *diag, int quiet, size_t piece)
{
    return scene_parse_changed(sc, name, text, len, NULL, 0, diag, quiet, piece);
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
