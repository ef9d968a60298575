/* scene_lex.c - the scene reader's lexer: messages, fields and §3's exact
 * numbers (SPEC §3, §4). */
#include "scene_impl.h"

#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdlib.h>

#include "diag.h"

/* ------------------------------------------------------------------ */
/* messages                                                            */

/* One message: "PATH:LINE: KIND: " (LINE 0: "PATH: KIND: "), the message,
 * a line feed. The path as diag_path writes it (§4). */
static void report(Lexer *lx, unsigned long line, const char *kind,
                   const char *fmt, va_list ap)
{
    if (lx->diag == NULL) return;          /* a chunk on its thread: errors unsaid */
    diag_path(lx->diag, lx->path);
    if (line > 0)
        fprintf(lx->diag, ":%lu: %s: ", line, kind);
    else
        fprintf(lx->diag, ": %s: ", kind);
    vfprintf(lx->diag, fmt, ap);
    fputc('\n', lx->diag);
}

static void say(Lexer *lx, unsigned long line, const char *kind, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    report(lx, line, kind, fmt, ap);
    va_end(ap);
}

int lex_error(Lexer *lx, unsigned long line, const char *fmt, ...)
{
    va_list ap;
    lx->nerrors++;
    if (lx->nerrors <= SCENE_MAX_ERRORS) {
        va_start(ap, fmt);
        report(lx, line, "error", fmt, ap);
        va_end(ap);
    } else if (lx->nerrors == SCENE_MAX_ERRORS + 1) {
        say(lx, 0, "error", "too many errors");
    }
    return -1;
}

void lex_warning(Lexer *lx, unsigned long line, const char *fmt, ...)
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

void lex_more_warnings(Lexer *lx)
{
    if (!lx->quiet && lx->nwarnings > SCENE_MAX_WARNINGS)
        say(lx, 0, "warning", "%ld more warnings", lx->nwarnings - SCENE_MAX_WARNINGS);
}

int lex_out_of_memory(Lexer *lx)
{
    lx->fatal = 1;
    return lex_error(lx, 0, "out of memory");
}

const char *lex_describe(const char *s, char *out)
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


/* "X: control character '\x0c' where WHAT was expected", for a byte S
 * that is_control; returns -1 */
static int control_error(Lexer *lx, char entry, const char *what, const char *s)
{
    if (*s == '\r')
        return lex_error(lx, lx->line, "%c: lone carriage return (lines end in LF or CRLF)%s%s%s",
                        entry, what ? " where " : "", what ? what : "", what ? " was expected" : "");
    return lex_error(lx, lx->line, "%c: control character '\\x%02x'%s%s%s", entry,
                    (unsigned char)*s, what ? " where " : "", what ? what : "",
                    what ? " was expected" : "");
}

/* "X: expected WHAT, found '...'" for the entry of letter X */
int lex_expected(Lexer *lx, char entry, const char *what, const char *at)
{
    char buf[FOUND_BUF];
    if (is_control(at)) return control_error(lx, entry, what, at);
    return lex_error(lx, lx->line, "%c: expected %s, found %s", entry, what,
                    lex_describe(at, buf));
}

/* ------------------------------------------------------------------ */
/* numbers                                                             */

const double lex_pow10_exact[23] = {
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
const char *lex_scan_number_full(const char *s, int in_vector, double *out, int *overflow)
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
        v = dexp < 0 ? v / lex_pow10_exact[-dexp] : v * lex_pow10_exact[dexp];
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


int scene_read_number(const char *s, double *out)
{
    int overflow;
    const char *q = lex_scan_number(s, 1, out, &overflow);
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
        return lex_error(lx, lx->line, "%c: number '%.*s' %s overflows a double",
                        entry, (int)(q - s), s, where);
    }
    return lex_expected(lx, entry, expect, s);
}

/* one number field; WHAT reads "a number for the radius" in messages */
int lex_number(Lexer *lx, char entry, const char *what, double *out)
{
    const char *s, *q;
    int overflow;
    char buf[64];
    skip_blanks(lx);
    s = lx->p;
    q = lex_scan_number(s, 0, out, &overflow);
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
int lex_int(Lexer *lx, char entry, const char *what, int32_t *out)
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
        return lex_expected(lx, entry, buf, s);
    }
    if (neg) v = -v;
    if (big || v > INT32_MAX || v < INT32_MIN)
        return lex_error(lx, lx->line, "%c: %s %.*s does not fit in 32 bits",
                        entry, what, (int)(q - s > FOUND_MAX ? FOUND_MAX : q - s), s);
    *out = (int32_t)v;
    lx->p = q;
    return 0;
}

/* §3 vector: '(' three numbers ')', one optional comma between two numbers */
int lex_vec(Lexer *lx, char entry, const char *what, double out[3])
{
    const char *q;
    char buf[64];
    int i, overflow;
    skip_blanks(lx);
    if (*lx->p != '(') {
        snprintf(buf, sizeof buf, "'(' to open %s", what);
        return lex_expected(lx, entry, buf, lx->p);
    }
    lx->p++;
    for (i = 0; i < 3; i++) {
        skip_blanks(lx);
        if (i > 0 && *lx->p == ',') {
            lx->p++;
            skip_blanks(lx);
            if (*lx->p == ',')
                return lex_error(lx, lx->line, "%c: doubled ',' in %s", entry, what);
        } else if (i == 0 && *lx->p == ',') {
            return lex_error(lx, lx->line, "%c: ',' before the first number of %s",
                            entry, what);
        }
        q = lex_scan_number(lx->p, 1, &out[i], &overflow);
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
        return lex_error(lx, lx->line, "%c: ',' after the last number of %s", entry, what);
    if (*lx->p != ')') {
        snprintf(buf, sizeof buf, "')' after 3 numbers of %s", what);
        return lex_expected(lx, entry, buf, lx->p);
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
            return lex_error(lx, lx->line, "%c: %s: magnitude of %g exceeds 1e18",
                            entry, what, v[i]);
    return 0;
}

int lex_coords(Lexer *lx, char entry, const char *what, double out[3])
{
    if (lex_vec(lx, entry, what, out) != 0) return -1;
    return check_magnitude(lx, entry, what, out, 3);
}

int lex_bounded(Lexer *lx, char entry, const char *what, double *out)
{
    if (lex_number(lx, entry, what, out) != 0) return -1;
    return check_magnitude(lx, entry, what, out, 1);
}

/* A '#' comment to the end of the line. §3: control characters other than
 * tab and the CR of a CRLF are errors, in comments too. */
int lex_comment(Lexer *lx)
{
    const unsigned char *p = (const unsigned char *)lx->p;
    for (;; p++) {
        if (*p >= 0x20 && *p != 0x7f) continue;
        if (*p == '\t') continue;
        if (at_line_end((const char *)p)) break;
        lx->p = (const char *)p;
        return lex_error(lx, lx->line, "control character '\\x%02x' in a comment", *p);
    }
    lx->p = (const char *)p;
    return 0;
}

/* after the last field: blanks, an optional comment, then the line end */
int lex_end_entry(Lexer *lx, char entry)
{
    char buf[FOUND_BUF];
    const char *p;
    skip_blanks(lx);
    p = lx->p;
    if (*p == '#') return lex_comment(lx);
    if (at_line_end(p)) return 0;
    if (is_control(p)) return control_error(lx, entry, NULL, p);
    return lex_error(lx, lx->line, "%c: unexpected extra field %s", entry, lex_describe(p, buf));
}

void lex_init(Lexer *lx, const char *path, FILE *diag, int quiet)
{
    memset(lx, 0, sizeof *lx);
    lx->path = path;
    lx->diag = diag;
    lx->quiet = quiet;
}
