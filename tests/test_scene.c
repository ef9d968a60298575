/* tests/test_scene.c - unit tests of the scene reader: numbers, vectors,
 * line syntax, error reporting and the values stored (SPEC §3, §4). */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "scene.h"
#include "check.h"
#include "same_scene.h"

enum { DIAG_CAP = 65536, TEXT_CAP = 65536 };

/* ------------------------------------------------------------------ */
/* helpers                                                             */

typedef struct Text {
    size_t n;
    char   s[TEXT_CAP];
} Text;

static void add(Text *t, const char *fmt, ...)
{
    va_list ap;
    int k;
    va_start(ap, fmt);
    k = vsnprintf(t->s + t->n, sizeof t->s - t->n, fmt, ap);
    va_end(ap);
    if (k < 0 || (size_t)k >= sizeof t->s - t->n) {
        fprintf(stderr, "test_scene: scene text too long\n");
        exit(2);
    }
    t->n += (size_t)k;
}

/* the diagnostics written to F (from its start) into DIAG; F closed */
static void read_diag(FILE *f, char *diag)
{
    size_t n;
    rewind(f);
    n = fread(diag, 1, DIAG_CAP - 1, f);
    diag[n] = '\0';
    fclose(f);
}

static FILE *diag_file(void)
{
    FILE *f = tmpfile();
    if (f == NULL) {
        perror("test_scene: tmpfile");
        exit(2);
    }
    return f;
}

/* texts read in pieces that gave another answer than the whole text */
static int npieces_bad, npieces_run;

/* TEXT read in pieces as scene_load reads a file on one thread, at a few
 * piece sizes: the same return, messages and Scene as the whole text
 * (RC, DIAG, SC) */
static void compare_pieces(const Scene *sc, const char *text, size_t len, int quiet, int rc,
                           const char *diag)
{
    static const size_t small[] = {1, 2, 3, 5, 16, 64, 4096}, big[] = {4096, 65536};
    static char pdiag[DIAG_CAP];
    const size_t *piece = len <= 65536 ? small : big;
    size_t np = len <= 65536 ? sizeof small / sizeof small[0] : sizeof big / sizeof big[0], i;
    for (i = 0; i < np; i++) {
        Scene ps;
        FILE *f = diag_file();
        int prc = scene_parse_pieces(&ps, "mem.txt", text, len, f, quiet, piece[i]);
        read_diag(f, pdiag);
        npieces_run++;
        if (prc != rc || strcmp(pdiag, diag) != 0 || (rc == 0 && !same_scene(&ps, sc))) {
            if (npieces_bad++ < 3)
                fprintf(stderr, "  in pieces of %zu: rc %d (whole %d), diag:\n%s---\n%s", piece[i],
                        prc, rc, pdiag, diag);
        }
        scene_free(&ps);
    }
}

/* scene_parse of TEXT[0..LEN) as "mem.txt" on THREADS threads; the
 * diagnostics into DIAG. Every text is also read in pieces
 * (compare_pieces). */
static int parse_threads(Scene *sc, const char *text, size_t len, int quiet, char *diag, int threads)
{
    FILE *f = diag_file();
    int rc = scene_parse(sc, "mem.txt", text, len, f, quiet, threads);
    read_diag(f, diag);
    compare_pieces(sc, text, len, quiet, rc, diag);
    return rc;
}

/* the same on one thread */
static int parse_len(Scene *sc, const char *text, size_t len, int quiet, char *diag)
{
    return parse_threads(sc, text, len, quiet, diag, 1);
}

static int parse(Scene *sc, const char *text, char *diag)
{
    return parse_len(sc, text, strlen(text), 0, diag);
}

static int count_lines(const char *s)
{
    int n = 0;
    for (; *s; s++) n += *s == '\n';
    return n;
}

/* line K (0-based) of S, without its newline, into OUT (cap 512); 0 if none */
static int nth_line(const char *s, int k, char *out)
{
    const char *e;
    size_t n;
    for (; k > 0; k--) {
        s = strchr(s, '\n');
        if (s == NULL) return 0;
        s++;
    }
    if (*s == '\0') return 0;
    e = strchr(s, '\n');
    n = e ? (size_t)(e - s) : strlen(s);
    if (n > 511) n = 511;
    memcpy(out, s, n);
    out[n] = '\0';
    return 1;
}

static int starts_with(const char *s, const char *prefix)
{
    return strncmp(s, prefix, strlen(prefix)) == 0;
}

/* line K of DIAG starts with "mem.txt:LINE: KIND: " (LINE 0: "mem.txt: KIND: ") */
static int diag_is(const char *diag, int k, unsigned line, const char *kind)
{
    char got[512], want[64];
    if (!nth_line(diag, k, got)) return 0;
    if (line > 0) snprintf(want, sizeof want, "mem.txt:%u: %s: ", line, kind);
    else snprintf(want, sizeof want, "mem.txt: %s: ", kind);
    return starts_with(got, want);
}

static int same_bits(double a, double b)
{
    return memcmp(&a, &b, sizeof a) == 0;
}

static int rnd(uint64_t *s, int n)
{
    return (int)(xorshift(s) % (uint64_t)n);
}

/* Three valid lines: G, M 0, C 0. */
#define HEAD \
    "G 4 3 2 (0.5 0.25 0) (1 1 1)\n" \
    "M 0 (0.1 0.1 0.1) (0.5 0.5 0.5) (0 0 0) 1 (0 0 0) 1 (1 1 1)\n" \
    "C 0 (0 0 5) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 100\n"

/* HEAD, PAD filler lines (blank, comment, blanks-only), ENTRY, one valid S.
 * ENTRY is on line 4 + PAD. With CRLF every line ends in "\r\n". */
static void scene_with(Text *t, const char *entry, int pad, int crlf)
{
    const char *eol = crlf ? "\r\n" : "\n";
    int k;
    t->n = 0;
    add(t, "G 4 3 2 (0.5 0.25 0) (1 1 1)%s", eol);
    add(t, "M 0 (0.1 0.1 0.1) (0.5 0.5 0.5) (0 0 0) 1 (0 0 0) 1 (1 1 1)%s", eol);
    add(t, "C 0 (0 0 5) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 100%s", eol);
    for (k = 0; k < pad; k++)
        add(t, "%s%s", k % 3 == 0 ? "" : k % 3 == 1 ? "# filler" : " \t ", eol);
    add(t, "%s%s", entry, eol);
    add(t, "S (9 9 9) 1 0%s", eol);
}

/* ENTRY is rejected with exactly one error, on its line */
static int bad_entry_crlf(const char *entry, int pad, int crlf)
{
    Text t;
    Scene sc;
    char diag[DIAG_CAP];
    int rc, ok;
    scene_with(&t, entry, pad, crlf);
    rc = parse(&sc, t.s, diag);
    ok = rc == -1 && count_lines(diag) == 1 && diag_is(diag, 0, 4 + (unsigned)pad, "error") &&
         sc.nsph == 0 && sc.mat == NULL;
    if (!ok) fprintf(stderr, "  entry \"%s\" (line %d): rc %d, diag:\n%s", entry, 4 + pad, rc, diag);
    scene_free(&sc);
    return ok;
}

static int bad_entry(const char *entry, int pad)
{
    return bad_entry_crlf(entry, pad, 0);
}

/* ENTRY is accepted without a message; SC holds the scene (caller frees) */
static int good_entry(Scene *sc, const char *entry)
{
    Text t;
    char diag[DIAG_CAP];
    int rc, ok;
    scene_with(&t, entry, 2, 0);
    rc = parse(sc, t.s, diag);
    ok = rc == 0 && diag[0] == '\0';
    if (!ok) fprintf(stderr, "  entry \"%s\": rc %d, diag:\n%s", entry, rc, diag);
    return ok;
}

/* the first sphere of ENTRY (an S line, before the filler S) */
static int good_sphere(const char *entry, double x, double y, double z, double r)
{
    Scene sc;
    int ok = good_entry(&sc, entry) && sc.nsph == 2 && same_bits(sc.sph_x[0], x) &&
             same_bits(sc.sph_y[0], y) && same_bits(sc.sph_z[0], z) && same_bits(sc.sph_r[0], r);
    if (!ok) fprintf(stderr, "  entry \"%s\": wrong sphere\n", entry);
    scene_free(&sc);
    return ok;
}

/* ------------------------------------------------------------------ */
/* §3 numbers                                                          */

/* scene_read_number(S) consumes LEN bytes and gives exactly WANT */
static int num_is(const char *s, int len, double want)
{
    double v = 12345.0;
    int n = scene_read_number(s, &v);
    if (n != len || !same_bits(v, want)) {
        fprintf(stderr, "  number \"%s\": returned %d, %.17g\n", s, n, v);
        return 0;
    }
    return 1;
}

static int num_rejected(const char *s)
{
    double v = 0;
    int n = scene_read_number(s, &v);
    if (n != 0) fprintf(stderr, "  number \"%s\": returned %d, %.17g\n", s, n, v);
    return n == 0;
}

static void test_numbers(void)
{
    double v = 1;
    int n;
    CHECK(num_is("-1", 2, -1.0));
    CHECK(num_is(".5", 2, 0.5));
    CHECK(num_is("2.", 2, 2.0));
    CHECK(num_is("+1", 2, 1.0));
    CHECK(num_is("1e-3", 4, 0.001));
    CHECK(num_is("1E+1", 4, 10.0));
    CHECK(num_is("1e1", 3, 10.0));
    CHECK(num_is("007", 3, 7.0));
    CHECK(num_is("0", 1, 0.0));
    CHECK(num_is("-0", 2, -0.0));
    CHECK(num_is("-0.0e5", 6, -0.0));
    n = scene_read_number("-0", &v);
    CHECK(n == 2 && v == 0 && signbit(v));
    n = scene_read_number("0", &v);
    CHECK(n == 1 && v == 0 && !signbit(v));
    CHECK(num_is("3.25", 4, 3.25));
    CHECK(num_is("-2.5e2", 6, -250.0));
    CHECK(num_is("0.1", 3, 0.1));
    CHECK(num_is("123456789012345678901234567890", 30, 123456789012345678901234567890.0));
    CHECK(num_is("9007199254740993", 16, 9007199254740992.0));   /* 2^53 + 1: ties to even */
    CHECK(num_is("1.7976931348623157e308", 22, 1.7976931348623157e308));
    /* a number ends at a blank, a parenthesis, a comma, '#', CR, LF */
    CHECK(num_is("12 x", 2, 12.0));
    CHECK(num_is("12\tx", 2, 12.0));
    CHECK(num_is("12)", 2, 12.0));
    CHECK(num_is("12(", 2, 12.0));
    CHECK(num_is("12,5", 2, 12.0));
    CHECK(num_is("12#c", 2, 12.0));
    CHECK(num_is("12\r\n", 2, 12.0));
    CHECK(num_is("12\n", 2, 12.0));
    /* rejected */
    CHECK(num_rejected(""));
    CHECK(num_rejected("."));
    CHECK(num_rejected("+"));
    CHECK(num_rejected("-"));
    CHECK(num_rejected("+."));
    CHECK(num_rejected("1e"));
    CHECK(num_rejected("1e+"));
    CHECK(num_rejected("1e-"));
    CHECK(num_rejected("e5"));
    CHECK(num_rejected(".e5"));
    CHECK(num_rejected("1.2.3"));
    CHECK(num_rejected("1..2"));
    CHECK(num_rejected("1e5.0"));
    CHECK(num_rejected("1e2e3"));
    CHECK(num_rejected("--1"));
    CHECK(num_rejected("+-1"));
    CHECK(num_rejected("nan"));
    CHECK(num_rejected("NaN"));
    CHECK(num_rejected("-nan"));
    CHECK(num_rejected("inf"));
    CHECK(num_rejected("-inf"));
    CHECK(num_rejected("infinity"));
    CHECK(num_rejected("0x1p3"));
    CHECK(num_rejected("0x10"));
    CHECK(num_rejected("1x"));
    CHECK(num_rejected("1f"));
    CHECK(num_rejected("1;"));
    CHECK(num_rejected("1\f"));
    CHECK(num_rejected("1\v"));
    CHECK(num_rejected(" 1"));
    /* overflow is -1; underflow is what strtod gives */
    CHECK(scene_read_number("1e999", &v) == -1);
    CHECK(scene_read_number("-1e999", &v) == -1);
    CHECK(scene_read_number("1.8e308", &v) == -1);
    CHECK(scene_read_number("123456789e99999999999", &v) == -1);
    CHECK(num_is("1e-400", 6, strtod("1e-400", NULL)));
    CHECK(num_is("1e-400", 6, 0.0));
    CHECK(num_is("-1e-400", 7, -0.0));
    CHECK(num_is("4.9406564584124654e-324", 23, strtod("4.9406564584124654e-324", NULL)));
    CHECK(num_is("2.5e-320", 8, strtod("2.5e-320", NULL)));
    CHECK(num_is("2.5e-320", 8, 2.5e-320));
    CHECK(num_is("1e-99999999999", 14, 0.0));
    CHECK(num_is("0e999999", 8, 0.0));
}

/* A random decimal: sign, leading zeros, 1-20 significant digits, trailing
 * zeros, a point anywhere (or none), an exponent in -30..30 (or none). *FAST:
 * an integer significand below 10^15 (< 2^53) and a power of ten within ±22,
 * Clinger's exact case; the rest needs the fallback. */
static void random_decimal(uint64_t *st, char *out, int *fast)
{
    char dig[64];
    int nsig = 1 + rnd(st, 20), lead = rnd(st, 4), trail = rnd(st, 4);
    int nd = 0, k, point, nfrac, e = 0, has_e = rnd(st, 3) != 0;
    size_t n = 0;
    for (k = 0; k < lead; k++) dig[nd++] = '0';
    dig[nd++] = (char)('1' + rnd(st, 9));
    for (k = 1; k < nsig; k++) dig[nd++] = (char)('0' + rnd(st, 10));
    for (k = 0; k < trail; k++) dig[nd++] = '0';
    switch (rnd(st, 4)) {
    case 0:  point = -1; break;              /* integer */
    case 1:  point = 0; break;               /* ".ddd" */
    case 2:  point = nd; break;              /* "ddd." */
    default: point = rnd(st, nd + 1); break; /* anywhere */
    }
    k = rnd(st, 3);
    if (k == 1) out[n++] = '-';
    else if (k == 2) out[n++] = '+';
    for (k = 0; k < nd; k++) {
        if (k == point) out[n++] = '.';
        out[n++] = dig[k];
    }
    if (point == nd) out[n++] = '.';
    nfrac = point < 0 ? 0 : nd - point;
    if (has_e) {
        e = rnd(st, 61) - 30;
        out[n++] = rnd(st, 2) ? 'e' : 'E';
        if (e >= 0 && rnd(st, 2)) out[n++] = '+';
        n += (size_t)sprintf(out + n, "%d", e);
    }
    out[n] = '\0';
    *fast = nsig + trail <= 15 && e - nfrac >= -22 && e - nfrac <= 22;
}

/* scene_read_number and strtod agree bit for bit on S (all of it read) */
static int agrees(const char *s, int *shown)
{
    double a = 0, b;
    int n = scene_read_number(s, &a);
    b = strtod(s, NULL);
    if (n == (int)strlen(s) && same_bits(a, b)) return 1;
    if ((*shown)++ < 10)
        fprintf(stderr, "  \"%s\": scene_read_number %d %.17g, strtod %.17g\n", s, n, a, b);
    return 0;
}

static void test_exactness(void)
{
    uint64_t st = UINT64_C(0x9e3779b97f4a7c15);
    char s[128];
    long k, nbad = 0, nfast = 0, nslow = 0;
    int fast, shown = 0, e;
    for (k = 0; k < 300000; k++) {
        random_decimal(&st, s, &fast);
        if (fast) nfast++;
        else nslow++;
        nbad += !agrees(s, &shown);
    }
    /* significands up to 2^53 with every power of ten of the fast path, and
     * the ones just above it and with more digits (fallback) */
    for (k = 0; k < 20000; k++) {
        uint64_t m = xorshift(&st);
        switch (k % 4) {
        case 0: m >>= 11; break;                                 /* < 2^53 */
        case 1: m = (UINT64_C(1) << 53) - (m & 1023); break;     /* just below */
        case 2: m = (UINT64_C(1) << 53) + 1 + (m & 1023); break; /* just above */
        default: break;                                          /* 64 bits */
        }
        e = (int)(k % 45) - 22;
        sprintf(s, "%llue%d", (unsigned long long)m, e);
        nbad += !agrees(s, &shown);
        sprintf(s, "-%llu.e%d", (unsigned long long)m, e - 1);
        nbad += !agrees(s, &shown);
    }
    /* halfway and near-halfway decimals: correct rounding needs every digit */
    {
        static const char *const hard[] = {
            "1.00000000000000011102230246251565404236316680908203125",
            "1.000000000000000111022302462515654042363166809082031250001",
            "1.00000000000000011102230246251565404236316680908203124999",
            "9007199254740993.0000000000000000000001",
            "9007199254740992.9999999999999999999",
            "2.2250738585072011e-308", "2.2250738585072012e-308",
            "4.9406564584124654e-324", "2.4703282292062327e-324", "2.4703282292062328e-324",
            "1.7976931348623158e308", "0.000000000000000000000000000000000000000001",
            "123456789012345678e-30", "8.98846567431158e307", "5e-324", "1e23", "1e22",
            "9.5e22", "4.35679e-10", "0.30000000000000004", "7.0e-10", "3.0e22",
        };
        size_t i;
        for (i = 0; i < sizeof hard / sizeof hard[0]; i++) nbad += !agrees(hard[i], &shown);
    }
    CHECK(nbad == 0);
    CHECK(nfast > 50000);
    CHECK(nslow > 50000);
}

/* ------------------------------------------------------------------ */
/* §3 vectors, fields, comments, line ends                             */

static void test_syntax(void)
{
    Scene sc;
    Text t;
    char diag[DIAG_CAP];
    int rc;

    CHECK(good_sphere("S ( 1 2 3 ) 4 0", 1, 2, 3, 4));
    CHECK(good_sphere("S (1,2,3) 4 0", 1, 2, 3, 4));
    CHECK(good_sphere("S (1, 2 ,3) 4 0", 1, 2, 3, 4));
    CHECK(good_sphere("S (1,2 3) 4 0", 1, 2, 3, 4));
    CHECK(good_sphere("S (1 ,2, 3) 4 0", 1, 2, 3, 4));
    CHECK(good_sphere("S (\t1\t,\t2\t3\t) 4 0", 1, 2, 3, 4));
    CHECK(good_sphere("S(0 0 0) 1 0", 0, 0, 0, 1));
    CHECK(good_sphere("S(0 0 0)1 0", 0, 0, 0, 1));
    CHECK(good_sphere("S (-1 .5 2.) 1e-3 0", -1, 0.5, 2, 0.001));
    CHECK(good_sphere("S (+1 1E+1 007) 1 0", 1, 10, 7, 1));
    CHECK(good_sphere("S (-0 0 0) 1 0", -0.0, 0, 0, 1));
    CHECK(good_sphere("S (1e-400 0 0) 1 0", 0, 0, 0, 1));
    CHECK(good_sphere("S (1e18 -1e18 0) 1e18 0", 1e18, -1e18, 0, 1e18));
    CHECK(good_sphere("S (0 0 0) 1 0#x", 0, 0, 0, 1));
    CHECK(good_sphere("S (0 0 0) 1 0 # comment", 0, 0, 0, 1));
    CHECK(good_sphere("S (0 0 0) 1 0#", 0, 0, 0, 1));
    CHECK(good_sphere("S\t(0\t0\t0)\t1\t0", 0, 0, 0, 1));
    CHECK(good_sphere(" \t S (0 0 0) 1 0 \t", 0, 0, 0, 1));
    CHECK(good_sphere("S (0 0 0) 1 0 # caf\xc3\xa9 \xe2\x82\xac", 0, 0, 0, 1));
    CHECK(good_entry(&sc, "T(0 0 0)(1 0 0)(0 1 0) 0") && sc.ntri == 1);
    scene_free(&sc);
    CHECK(good_entry(&sc, "T (0 0 0)(1 0 0)(0 1 0)0") && sc.ntri == 1);
    scene_free(&sc);
    CHECK(good_entry(&sc, "# S (0 0 0) 1 0") && sc.nsph == 1);
    scene_free(&sc);
    CHECK(good_entry(&sc, "   \t# indented comment") && sc.nsph == 1);
    scene_free(&sc);
    CHECK(good_entry(&sc, " \t ") && sc.nsph == 1);
    scene_free(&sc);
    CHECK(good_entry(&sc, "L (1 2 3) (4 5 6)") && sc.nlight == 1);
    scene_free(&sc);

    /* vector errors */
    CHECK(bad_entry("S (,1 2 3) 1 0", 0));
    CHECK(bad_entry("S (1 2 3,) 1 0", 1));
    CHECK(bad_entry("S (1,,2 3) 1 0", 2));
    CHECK(bad_entry("S (1, ,2 3) 1 0", 2));
    CHECK(bad_entry("S (1 2) 1 0", 3));
    CHECK(bad_entry("S (1 2 3 4) 1 0", 4));
    CHECK(bad_entry("S () 1 0", 4));
    CHECK(bad_entry("S (1 2 3 1 0", 5));
    CHECK(bad_entry("S 1 2 3) 1 0", 6));
    CHECK(bad_entry("S ((1 2 3)) 1 0", 7));
    CHECK(bad_entry("S (1 2 3)) 1 0", 7));
    CHECK(bad_entry("S (1 2 3) 1 0)", 8));
    CHECK(bad_entry("S (1 2 3) 1,5 0", 9));
    CHECK(bad_entry("S (1 2 3) 1, 0", 9));
    CHECK(bad_entry("S (1 2 3), 1 0", 9));
    CHECK(bad_entry("S (1 2 3) 1 0,", 9));
    CHECK(bad_entry("S (1 2 3) (1 1 1) 0", 10));
    CHECK(bad_entry("S 1 (1 2 3) 0", 10));
    CHECK(bad_entry("S (0 0 0#) 1 0", 11));
    CHECK(bad_entry("S (0 0 0) 1 #0", 11));
    CHECK(bad_entry("S (0 0 0) 1", 12));
    CHECK(bad_entry("S (0 0 0) 1 0 0", 12));
    CHECK(bad_entry("S", 12));
    /* numbers in fields */
    CHECK(bad_entry("S (. 0 0) 1 0", 0));
    CHECK(bad_entry("S (+ 0 0) 1 0", 0));
    CHECK(bad_entry("S (1e 0 0) 1 0", 0));
    CHECK(bad_entry("S (1e+ 0 0) 1 0", 0));
    CHECK(bad_entry("S (1.2.3 0 0) 1 0", 0));
    CHECK(bad_entry("S (nan 0 0) 1 0", 1));
    CHECK(bad_entry("S (0 inf 0) 1 0", 1));
    CHECK(bad_entry("S (0 0 -inf) 1 0", 1));
    CHECK(bad_entry("S (0x1p3 0 0) 1 0", 1));
    CHECK(bad_entry("S (0 0 0) 1e999 0", 1));
    CHECK(bad_entry("S (1e999 0 0) 1 0", 1));
    CHECK(bad_entry("S (1e19 0 0) 1 0", 1));
    CHECK(bad_entry("S (0 0 0) 2e18 0", 1));
    CHECK(bad_entry("L (0 0 0) (1e19 1 1)", 1));
    CHECK(bad_entry("S (0 0 0) 1 0.0", 2));
    CHECK(bad_entry("S (0 0 0) 1 0.", 2));
    CHECK(bad_entry("S (0 0 0) 1 1e0", 2));
    CHECK(bad_entry("S (0 0 0) 1 2147483648", 2));
    CHECK(bad_entry("G 4.0 3 2 (0 0 0) (1 1 1)", 2));
    CHECK(bad_entry("C 1.5 (0 0 5) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 100", 2));
    /* entry letters */
    CHECK(bad_entry("X (0 0 0) 1 0", 3));
    CHECK(bad_entry("s (0 0 0) 1 0", 3));
    CHECK(bad_entry("SS (0 0 0) 1 0", 3));
    CHECK(bad_entry("\xef\xbb\xbfS (0 0 0) 1 0", 3));    /* a BOM not at the start */
    /* control characters */
    CHECK(bad_entry("S (0 0 0) 1 0\rS (1 1 1) 1 0", 4));  /* lone CR */
    CHECK(bad_entry(" \r ", 4));
    CHECK(bad_entry("S (0 0 0) 1 0\f", 4));
    CHECK(bad_entry("\f", 4));
    CHECK(bad_entry("S (0 0 0)\f1 0", 4));
    CHECK(bad_entry("S\v(0 0 0) 1 0", 4));
    CHECK(bad_entry("S (0 0 0) 1 0 \x01", 4));
    CHECK(bad_entry("# a comment with a form feed \f here", 5));
    CHECK(bad_entry("S (0 0 0) 1 0 # lone \r CR", 5));
    /* CRLF files: the same rules, the same line numbers */
    CHECK(bad_entry_crlf("S (0 0 0) 1 0 0", 3, 1));
    CHECK(bad_entry_crlf("S (0 0 0) 1 0\r", 3, 1));   /* CR CR LF */
    /* §4 validation, a sample */
    CHECK(bad_entry("S (0 0 0) 0 0", 1));
    CHECK(bad_entry("S (0 0 0) -1 0", 1));
    CHECK(bad_entry("L (0 0 0) (1 -1 1)", 1));
    CHECK(bad_entry("M 1 (0 0 0) (0 0 0) (0 0 0) -1 (0 0 0) 1 (1 1 1)", 1));
    CHECK(bad_entry("C 1 (0 0 5) (0 0 0) (0 1 0) -1 1 -1 1 1 0 100", 1));
    CHECK(bad_entry("C 1 (0 0 5) (0 0 -1) (0 0 0) -1 1 -1 1 1 0 100", 1));
    CHECK(bad_entry("C 1 (0 0 5) (0 0 -1) (0 0 2) -1 1 -1 1 1 0 100", 1));
    CHECK(bad_entry("C 1 (0 0 5) (0 0 -1) (0 1 0) 1 1 -1 1 1 0 100", 1));
    CHECK(bad_entry("C 1 (0 0 5) (0 0 -1) (0 1 0) -1 1 1 1 1 0 100", 1));
    CHECK(bad_entry("C 1 (0 0 5) (0 0 -1) (0 1 0) -1 1 -1 1 0 0 100", 1));
    CHECK(bad_entry("C 1 (0 0 5) (0 0 -1) (0 1 0) -1 1 -1 1 1 -1 100", 1));
    CHECK(bad_entry("C 1 (0 0 5) (0 0 -1) (0 1 0) -1 1 -1 1 1 5 5", 1));

    /* the whole file: CRLF, BOM, a last line without newline, tabs */
    rc = parse(&sc, "G 4 3 2 (0 0 0) (1 1 1)\r\n"
                    "M 0 (0 0 0) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)\r\n"
                    "\r\n"
                    "# comment\r\n"
                    "C 0 (0 0 5) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 100\r\n"
                    "S (1 2 3) 4 0\r\n", diag);
    CHECK(rc == 0 && diag[0] == '\0' && sc.nsph == 1 && sc.sph_r[0] == 4 && sc.ncam == 1);
    scene_free(&sc);
    rc = parse(&sc, "\xef\xbb\xbfG 4 3 2 (0 0 0) (1 1 1)\n"
                    "M 0 (0 0 0) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)\n"
                    "C 0 (0 0 5) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 100\n", diag);
    CHECK(rc == 0 && diag[0] == '\0' && sc.width == 4 && sc.ncam == 1);
    scene_free(&sc);
    rc = parse(&sc, "\xef\xbb\xbf# a comment first\n" HEAD, diag);
    CHECK(rc == 0 && diag[0] == '\0' && sc.width == 4);
    scene_free(&sc);
    rc = parse(&sc, "\xef\xbb\xbf\xef\xbb\xbf" HEAD, diag);    /* only one BOM is skipped */
    CHECK(rc == -1 && count_lines(diag) == 1 && diag_is(diag, 0, 1, "error"));
    scene_free(&sc);
    rc = parse(&sc, HEAD "S (1 2 3) 4 0", diag);
    CHECK(rc == 0 && diag[0] == '\0' && sc.nsph == 1 && sc.sph_z[0] == 3 && sc.sph_r[0] == 4);
    scene_free(&sc);
    rc = parse(&sc, HEAD "S (1 2 3) 4 0\r\n", diag);
    CHECK(rc == 0 && diag[0] == '\0' && sc.nsph == 1);
    scene_free(&sc);
    rc = parse(&sc, HEAD "S (1 2 3) 4", diag);                  /* truncated last line */
    CHECK(rc == -1 && count_lines(diag) == 1 && diag_is(diag, 0, 4, "error"));
    scene_free(&sc);
    rc = parse(&sc, HEAD "S (1 2 3) 4 0\r", diag);              /* lone CR at the end */
    CHECK(rc == -1 && count_lines(diag) == 1 && diag_is(diag, 0, 4, "error"));
    scene_free(&sc);
    rc = parse(&sc, "G\t4\t3\t2\t(0\t0\t0)\t(1\t1\t1)\n\tM 0 (0 0 0) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)\n"
                    "C 0 (0 0 5) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 100\n", diag);
    CHECK(rc == 0 && diag[0] == '\0' && sc.width == 4 && sc.height == 3);
    scene_free(&sc);

    /* messages: what was found, quoted, at most 40 characters, \xNN */
    scene_with(&t, "S (0 0 0 4) 1 0", 0, 0);
    rc = parse(&sc, t.s, diag);
    CHECK(rc == -1 && diag_is(diag, 0, 4, "error") && strstr(diag, "'4'") != NULL);
    scene_free(&sc);
    scene_with(&t, "S (0 0 0) 1 0 "
                   "xxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx", 0, 0);
    rc = parse(&sc, t.s, diag);
    CHECK(rc == -1 && diag_is(diag, 0, 4, "error"));
    CHECK(strstr(diag, "'xxxxxxxxxxxxxxxxxxxx") != NULL);
    CHECK(strstr(diag, "xxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx") == NULL);   /* 41 */
    scene_free(&sc);
    scene_with(&t, "S (0 0 0) 1 \x01", 0, 0);
    rc = parse(&sc, t.s, diag);
    CHECK(rc == -1 && diag_is(diag, 0, 4, "error") && strstr(diag, "\\x01") != NULL &&
          strchr(diag, '\x01') == NULL);
    scene_free(&sc);
    scene_with(&t, "S (0 0 0) 1 \xff", 0, 0);
    rc = parse(&sc, t.s, diag);
    CHECK(rc == -1 && diag_is(diag, 0, 4, "error") &&
          (strstr(diag, "\\xff") != NULL || strstr(diag, "\\xFF") != NULL) &&
          strchr(diag, '\xff') == NULL);
    scene_free(&sc);
}

/* ------------------------------------------------------------------ */
/* §4 reporting: lines, going on, limits, checks that span entries     */

static void test_reporting(void)
{
    Scene sc;
    Text t;
    char diag[DIAG_CAP], line[512];
    int rc, k, ok;

    /* two bad lines: two errors, in order, the reader goes on between */
    rc = parse(&sc, HEAD "S (0 0 0) 1\nS (0 0 0) 1 0\n\nT (0 0 0) (1 0 0) 0\nS (1 1 1) 1 0\n", diag);
    CHECK(rc == -1 && count_lines(diag) == 2 && diag_is(diag, 0, 4, "error") &&
          diag_is(diag, 1, 7, "error"));
    scene_free(&sc);

    /* 25 bad lines: exactly 20 errors, then "too many errors", nothing else */
    t.n = 0;
    add(&t, HEAD);
    for (k = 0; k < 25; k++) add(&t, "S (0 0 0) 1 0\nS (%d 0 0) -1 0\n", k);
    add(&t, "S (0 0 0) 1 7\n");        /* a missing material: no cross check runs */
    rc = parse(&sc, t.s, diag);
    ok = rc == -1 && count_lines(diag) == 21;
    for (k = 0; k < 20; k++) ok = ok && diag_is(diag, k, 5 + 2 * (unsigned)k, "error");
    CHECK(ok);
    CHECK(nth_line(diag, 20, line) && strcmp(line, "mem.txt: error: too many errors") == 0);
    scene_free(&sc);
    /* 21 bad lines: the same */
    t.n = 0;
    add(&t, HEAD);
    for (k = 0; k < 21; k++) add(&t, "Q %d\n", k);
    rc = parse(&sc, t.s, diag);
    ok = rc == -1 && count_lines(diag) == 21;
    for (k = 0; k < 20; k++) ok = ok && diag_is(diag, k, 4 + (unsigned)k, "error");
    CHECK(ok);
    CHECK(nth_line(diag, 20, line) && strcmp(line, "mem.txt: error: too many errors") == 0);
    scene_free(&sc);

    /* checks that span entries run only when every line parsed */
    rc = parse(&sc, HEAD "S (0 0 0) 1 9\nS (0 0 0) 1\nM 0 (0 0 0) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)\n"
                    "G 1 1 0 (0 0 0) (0 0 0)\n", diag);
    CHECK(rc == -1 && count_lines(diag) == 1 && diag_is(diag, 0, 5, "error"));
    scene_free(&sc);
    rc = parse(&sc, "S (0 0 0) 1 0\nS (0 0 0) 1\n", diag);       /* no G, missing M */
    CHECK(rc == -1 && count_lines(diag) == 1 && diag_is(diag, 0, 2, "error"));
    scene_free(&sc);
    /* ... and then report in line order, a duplicate on its later line */
    rc = parse(&sc, "G 4 3 2 (0 0 0) (1 1 1)\n"                                  /* 1 */
                    "M 0 (0 0 0) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)\n"         /* 2 */
                    "T (0 0 0) (1 0 0) (0 1 0) 5\n"                              /* 3: no M 5 */
                    "C 1 (0 0 5) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 100\n"           /* 4 */
                    "M 0 (1 1 1) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)\n"         /* 5: dup M */
                    "S (0 0 0) 1 0\n"                                            /* 6 */
                    "G 4 3 2 (0 0 0) (1 1 1)\n"                                  /* 7: dup G */
                    "C 1 (0 0 5) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 100\n"           /* 8: dup C */
                    "S (0 0 0) 1 9\n"                                            /* 9: no M 9 */
                    "M 1 (0 0 0) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)\n"         /* 10 */
                    "C 2 (0 0 5) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 100\n"           /* 11 */
                    "M 0 (0 0 0) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)\n"         /* 12: dup M */
                    "S (0 0 0) 1 1\n", diag);                                    /* 13 */
    CHECK(rc == -1 && count_lines(diag) == 6);
    CHECK(diag_is(diag, 0, 3, "error") && diag_is(diag, 1, 5, "error") &&
          diag_is(diag, 2, 7, "error") && diag_is(diag, 3, 8, "error") &&
          diag_is(diag, 4, 9, "error") && diag_is(diag, 5, 12, "error"));
    CHECK(nth_line(diag, 0, line) && strstr(line + strlen("mem.txt:3: error: "), "5") != NULL);
    scene_free(&sc);
    /* no G: a whole-file error */
    rc = parse(&sc, "M 0 (0 0 0) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)\nS (0 0 0) 1 0\n", diag);
    CHECK(rc == -1 && count_lines(diag) == 1 && diag_is(diag, 0, 0, "error"));
    scene_free(&sc);
    rc = parse_len(&sc, "", 0, 0, diag);
    CHECK(rc == -1 && count_lines(diag) == 1 && diag_is(diag, 0, 0, "error"));
    scene_free(&sc);
    rc = parse(&sc, "# only a comment\n\n", diag);
    CHECK(rc == -1 && count_lines(diag) == 1 && diag_is(diag, 0, 0, "error"));
    scene_free(&sc);
    /* many cross-entry errors: capped like the others, lowest lines first */
    t.n = 0;
    add(&t, HEAD);
    for (k = 0; k < 25; k++) add(&t, "S (0 0 0) 1 %d\n", 25 - k);
    rc = parse(&sc, t.s, diag);
    ok = rc == -1 && count_lines(diag) == 21;
    for (k = 0; k < 20; k++) ok = ok && diag_is(diag, k, 4 + (unsigned)k, "error");
    CHECK(ok);
    CHECK(nth_line(diag, 20, line) && strcmp(line, "mem.txt: error: too many errors") == 0);
    scene_free(&sc);

    /* a NUL byte is reported on its line */
    {
        static const char nul5[] = HEAD "S (0 0 0) 1 0\nS (0 0\0 0) 1 0\nS (0 0 0) 1 0\n";
        static const char nul1[] = "\0" HEAD;
        static const char nul_after_bad[] = HEAD "S (0 0 0) 1\n\nS (0 0 0) 1 0 # \0\n";
        static const char nul_comment[] = HEAD "# \0\n";
        rc = parse_len(&sc, nul5, sizeof nul5 - 1, 0, diag);
        CHECK(rc == -1 && count_lines(diag) == 1 && diag_is(diag, 0, 5, "error"));
        scene_free(&sc);
        rc = parse_len(&sc, nul1, sizeof nul1 - 1, 0, diag);
        CHECK(rc == -1 && count_lines(diag) == 1 && diag_is(diag, 0, 1, "error"));
        scene_free(&sc);
        rc = parse_len(&sc, nul_after_bad, sizeof nul_after_bad - 1, 0, diag);
        CHECK(rc == -1 && count_lines(diag) == 2 && diag_is(diag, 0, 4, "error") &&
              diag_is(diag, 1, 6, "error"));
        scene_free(&sc);
        rc = parse_len(&sc, nul_comment, sizeof nul_comment - 1, 0, diag);
        CHECK(rc == -1 && count_lines(diag) == 1 && diag_is(diag, 0, 4, "error"));
        scene_free(&sc);
        rc = parse_len(&sc, HEAD, sizeof HEAD, 0, diag);      /* the terminator too */
        CHECK(rc == -1 && count_lines(diag) == 1 && diag_is(diag, 0, 4, "error"));
        scene_free(&sc);
    }

    /* warnings: 25 zero-area triangles, 20 lines, then one with the count */
    t.n = 0;
    add(&t, HEAD);
    for (k = 0; k < 25; k++) add(&t, "T (0 0 0) (%d 0 0) (%d 0 0) 0\n", k + 1, 2 * k + 3);
    rc = parse(&sc, t.s, diag);
    ok = rc == 0 && sc.ntri == 0 && count_lines(diag) == 21;
    for (k = 0; k < 20; k++) ok = ok && diag_is(diag, k, 4 + (unsigned)k, "warning");
    CHECK(ok);
    CHECK(diag_is(diag, 20, 0, "warning") && nth_line(diag, 20, line) &&
          strstr(line + strlen("mem.txt: warning: "), "5") != NULL && strstr(line, "more warnings") != NULL);
    scene_free(&sc);
    rc = parse_len(&sc, t.s, t.n, 1, diag);
    CHECK(rc == 0 && sc.ntri == 0 && diag[0] == '\0');
    scene_free(&sc);
    /* a scene without a camera: a whole-file warning, silenced by quiet */
    rc = parse(&sc, "G 4 3 2 (0 0 0) (1 1 1)\n", diag);
    CHECK(rc == 0 && count_lines(diag) == 1 && diag_is(diag, 0, 0, "warning"));
    scene_free(&sc);
    rc = parse_len(&sc, "G 4 3 2 (0 0 0) (1 1 1)\n", strlen("G 4 3 2 (0 0 0) (1 1 1)\n"), 1, diag);
    CHECK(rc == 0 && diag[0] == '\0');
    scene_free(&sc);
    /* a zero-area triangle's warning is on its line */
    rc = parse(&sc, HEAD "\nT (1 1 1) (1 1 1) (2 2 2) 0\n", diag);
    CHECK(rc == 0 && sc.ntri == 0 && count_lines(diag) == 1 && diag_is(diag, 0, 5, "warning"));
    scene_free(&sc);
}

/* ------------------------------------------------------------------ */
/* where the values land                                               */

static void test_values(void)
{
    Scene sc;
    char diag[DIAG_CAP];
    const Material *m;
    const Camera *c;
    int rc, k;

    rc = parse(&sc, "G 640 480 5 (0.1 0.2 0.3) (10 20 30)\n"
                    "C 007 (1 2 3) (0 0 -2) (0 3 0) -1.5 1.25 -0.75 0.5 2 0.125 100\n"
                    "C -1 (4 5 6) (1 0 0) (0 0 1) 2 -2 3 -3 1 0 1e18\n"
                    "M 100 (0.1 0.2 0.3) (0.4 0.5 0.6) (0.7 0.8 0.9) 32 (0.25 0 0) 1.5 (1 0.5 1)\n"
                    "M -5 (0 0 0) (0 0 0) (0 0 0) 0 (0 0 0) 0 (1 1 1)\n"
                    "M 7 (0 0 0) (0 0 0) (0 0 0) 1 (0 0 0) -2 (2 1 1)\n"
                    "M 2147483647 (0 0 0) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 0.999)\n"
                    "M -2147483648 (2 -1 0) (0 0 0) (0 0 1e-9) 1 (0 0 0) 0.5 (1 1 1)\n"
                    "L (1 2 3) (10 20 30)\n"
                    "L (-1 -2 -3) (0 0 0)\n"
                    "S (0 0 0) 1 7\n"
                    "S (1 0 0) 2 100\n"
                    "S (2 0 0) 3 -5\n"
                    "S (3 0 0) 4 -2147483648\n"
                    "T (0 0 0) (1 0 0) (0 1 0) -5\n"
                    "T (0 0 1) (1 0 1) (0 1 1) 2147483647\n"
                    "T (0 0 2) (1 0 2) (0 1 2) 7\n", diag);
    CHECK(rc == 0 && diag[0] == '\0');
    if (rc != 0) {
        scene_free(&sc);
        return;
    }
    CHECK(sc.width == 640 && sc.height == 480 && sc.max_depth == 5);
    CHECK(sc.background[0] == 0.1 && sc.background[1] == 0.2 && sc.background[2] == 0.3);
    CHECK(sc.ambient[0] == 10 && sc.ambient[1] == 20 && sc.ambient[2] == 30);
    CHECK(sc.ncam == 2);
    c = &sc.cam[0];
    CHECK(c->index == 7 && c->pos[0] == 1 && c->pos[1] == 2 && c->pos[2] == 3);
    CHECK(c->gaze[0] == 0 && c->gaze[1] == 0 && c->gaze[2] == -2);
    CHECK(c->up[0] == 0 && c->up[1] == 3 && c->up[2] == 0);
    CHECK(c->left == -1.5 && c->right == 1.25 && c->bottom == -0.75 && c->top == 0.5);
    CHECK(c->distance == 2 && c->near_clip == 0.125 && c->far_clip == 100);
    c = &sc.cam[1];
    CHECK(c->index == -1 && c->pos[0] == 4 && c->gaze[0] == 1 && c->up[2] == 1);
    CHECK(c->left == 2 && c->right == -2 && c->bottom == 3 && c->top == -3 && c->far_clip == 1e18);
    CHECK(sc.nlight == 2);
    CHECK(sc.light[0].pos[0] == 1 && sc.light[0].pos[1] == 2 && sc.light[0].pos[2] == 3);
    CHECK(sc.light[0].intensity[0] == 10 && sc.light[0].intensity[1] == 20 &&
          sc.light[0].intensity[2] == 30);
    CHECK(sc.light[1].pos[2] == -3 && sc.light[1].intensity[0] == 0);

    /* materials: one slot each; the S/T slot holds the index written */
    CHECK(sc.nmat == 5);
    CHECK(sc.nsph == 4 && sc.ntri == 3);
    if (sc.nmat == 5 && sc.nsph == 4 && sc.ntri == 3) {
        static const int32_t sph_idx[4] = {7, 100, -5, INT32_MIN};
        static const int32_t tri_idx[3] = {-5, INT32_MAX, 7};
        int ok = 1;
        for (k = 0; k < 4; k++)
            ok = ok && sc.sph_mat[k] < sc.nmat && sc.mat[sc.sph_mat[k]].index == sph_idx[k];
        for (k = 0; k < 3; k++)
            ok = ok && sc.tri_mat[k] < sc.nmat && sc.mat[sc.tri_mat[k]].index == tri_idx[k];
        CHECK(ok);
        m = &sc.mat[sc.sph_mat[1]];                  /* M 100 */
        CHECK(m->ambient[0] == 0.1 && m->ambient[1] == 0.2 && m->ambient[2] == 0.3);
        CHECK(m->diffuse[0] == 0.4 && m->diffuse[1] == 0.5 && m->diffuse[2] == 0.6);
        CHECK(m->specular[0] == 0.7 && m->specular[1] == 0.8 && m->specular[2] == 0.9);
        CHECK(m->spec_exp == 32 && m->refr_index == 1.5);
        CHECK(m->reflection[0] == 0.25 && m->reflection[1] == 0 && m->reflection[2] == 0);
        CHECK(m->attenuation[0] == 1 && m->attenuation[1] == 0.5 && m->attenuation[2] == 1);
        CHECK(m->transparent && m->reflective && m->specular_on);
        m = &sc.mat[sc.sph_mat[2]];                  /* M -5: opaque, refrIndex 0 allowed */
        CHECK(!m->transparent && !m->reflective && !m->specular_on && m->refr_index == 0 &&
              m->spec_exp == 0);
        m = &sc.mat[sc.sph_mat[0]];                  /* M 7: attenuation > 1, refrIndex < 0 */
        CHECK(!m->transparent && m->refr_index == -2 && m->attenuation[0] == 2);
        m = &sc.mat[sc.tri_mat[1]];                  /* M 2147483647: just below 1 */
        CHECK(m->transparent && !m->reflective);
        m = &sc.mat[sc.sph_mat[3]];                  /* coefficients as written */
        CHECK(!m->transparent && m->specular_on && m->ambient[0] == 2 && m->ambient[1] == -1 &&
              m->refr_index == 0.5);
    }
    CHECK(sc.sph_x[1] == 1 && sc.sph_r[1] == 2 && sc.sph_r[3] == 4);
    CHECK(sc.tri_v[9 + 2] == 1.0f && sc.tri_v[18 + 8] == 2.0f && sc.tri_v[3] == 1.0f);
    scene_free(&sc);

    /* refrIndex <= 0 is an error on a transparent material only */
    CHECK(bad_entry("M 1 (0 0 0) (0 0 0) (0 0 0) 1 (0 0 0) 0 (1 1 0.5)", 0));
    CHECK(bad_entry("M 1 (0 0 0) (0 0 0) (0 0 0) 1 (0 0 0) -1 (0 1 1)", 0));
    CHECK(good_entry(&sc, "M 1 (0 0 0) (0 0 0) (0 0 0) 1 (0 0 0) 0 (1 1 1)"));
    scene_free(&sc);
    CHECK(good_entry(&sc, "M 1 (0 0 0) (0 0 0) (0 0 0) 1 (0 0 0) -1 (1 1.5 1)"));
    scene_free(&sc);
    /* integer ranges */
    CHECK(bad_entry("M 2147483648 (0 0 0) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)", 0));
    CHECK(bad_entry("M -2147483649 (0 0 0) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)", 0));
    CHECK(bad_entry("G 0 3 2 (0 0 0) (1 1 1)", 0));        /* (and a duplicate G: no matter) */
    CHECK(bad_entry("G 3 -1 2 (0 0 0) (1 1 1)", 0));
    CHECK(bad_entry("G 3 3 -1 (0 0 0) (1 1 1)", 0));
    CHECK(bad_entry("G 16384 16385 0 (0 0 0) (1 1 1)", 0));
    rc = parse(&sc, "G 16384 16384 0 (-1 0 0) (0 -2 0)\n", diag);     /* 2^28 pixels: fine */
    CHECK(rc == 0 && sc.width == 16384 && sc.background[0] == -1 && sc.ambient[1] == -2);
    scene_free(&sc);

    /* material after its objects; zero-area triangles dropped; sph_order */
    rc = parse(&sc, "G 4 3 2 (0 0 0) (1 1 1)\n"
                    "S (0 0 0) 1 3\n"                                /* before any T: 0 */
                    "T (1 0 0) (2 0 0) (1 1 0) 3\n"                  /* kept: A */
                    "T (0 0 0) (1 1 1) (2 2 2) 3\n"                  /* zero area */
                    "S (1 0 0) 1 3\n"                                /* after A: 1 */
                    "T (0 0 0) (0 0 0) (5 6 7) 3\n"                  /* zero area */
                    "T (2 0 0) (3 0 0) (2 1 0) 3\n"                  /* kept: B */
                    "T (4 4 4) (4 4 4) (4 4 4) 3\n"                  /* zero area */
                    "S (2 0 0) 1 3\n"                                /* after B: 2 */
                    "S (3 0 0) 1 3\n"                                /* 2 */
                    "T (3 0 0) (4 0 0) (3 1 0) 3\n"                  /* kept: C */
                    "T (0 0 0) (1 1 0) (1.0000000000001 1 1e-50) 3\n"  /* flat in float */
                    "S (4 0 0) 1 3\n"                                /* 3 */
                    "C 0 (0 0 5) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 100\n"
                    "M 3 (0 0 0) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)\n", diag);
    CHECK(rc == 0 && (count_lines(diag) == 3 || count_lines(diag) == 4));
    CHECK(diag_is(diag, 0, 4, "warning") && diag_is(diag, 1, 6, "warning") &&
          diag_is(diag, 2, 8, "warning"));
    CHECK(count_lines(diag) == 3 || diag_is(diag, 3, 12, "warning"));
    CHECK(sc.ntri == 3 && sc.nsph == 5 && sc.nmat == 1);
    if (sc.ntri == 3 && sc.nsph == 5) {
        CHECK(sc.tri_v[0] == 1.0f && sc.tri_v[9] == 2.0f && sc.tri_v[18] == 3.0f);
        CHECK(sc.tri_v[7] == 1.0f && sc.tri_v[16] == 1.0f && sc.tri_v[25] == 1.0f);
        CHECK(sc.sph_order[0] == 0 && sc.sph_order[1] == 1 && sc.sph_order[2] == 2 &&
              sc.sph_order[3] == 2 && sc.sph_order[4] == 3);
        CHECK(sc.sph_mat[4] == 0 && sc.tri_mat[2] == 0);
    }
    scene_free(&sc);
    /* sph_order without drops */
    rc = parse(&sc, HEAD "T (0 0 0) (1 0 0) (0 1 0) 0\nT (0 0 0) (1 0 0) (0 1 0) 0\nS (0 0 0) 1 0\n"
                    "T (0 0 0) (1 0 0) (0 1 0) 0\nS (0 0 0) 1 0\n", diag);
    CHECK(rc == 0 && sc.ntri == 3 && sc.nsph == 2 && sc.sph_order[0] == 2 && sc.sph_order[1] == 3);
    scene_free(&sc);

    /* a failed parse leaves the Scene zeroed */
    rc = parse(&sc, HEAD "S (0 0 0) 1 0\nT (0 0 0) (1 0 0) (0 1 0) 0\nL (0 0 0) (1 1 1)\nS (0 0 0) 1 1\n",
               diag);
    CHECK(rc == -1 && sc.nsph == 0 && sc.ntri == 0 && sc.nmat == 0 && sc.ncam == 0 &&
          sc.nlight == 0 && sc.mat == NULL && sc.sph_x == NULL && sc.tri_v == NULL &&
          sc.cam == NULL && sc.light == NULL && sc.width == 0);
    scene_free(&sc);
}

/* Texts whose reading in pieces has corners of its own, each read whole
 * and in pieces (parse compares the two): undefined materials found by
 * reading the text again, after a byte-order mark, on a last line without
 * a line feed, after a NUL; lines longer than the pieces; CRLF. */
static void test_pieces(void)
{
    static const char bom[] = "\xef\xbb\xbf";
    char long_line[3000];
    char *t = malloc(1 << 16);
    Scene sc;
    char diag[DIAG_CAP];
    int k, before = npieces_run;
    if (t == NULL) exit(2);
    memset(long_line, ' ', sizeof long_line - 1);
    long_line[sizeof long_line - 1] = '\0';
    for (k = 0; k < 6; k++) {
        int n = 0, rc;
        if (k == 1 || k == 5) n += sprintf(t + n, "%sS (0 0 0) 1 8\n", bom);
        if (k == 2) n += sprintf(t + n, "%s", long_line);
        n += sprintf(t + n, "%s", k == 3 ? "G 4 3 2 (0.5 0.25 0) (1 1 1)\r\n" : HEAD);
        if (k == 3)
            n += sprintf(t + n, "M 0 (0.1 0.1 0.1) (0.5 0.5 0.5) (0 0 0) 1 (0 0 0) 1 (1 1 1)\r\n"
                                "C 0 (0 0 5) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 100\r\n");
        n += sprintf(t + n, "T (0 0 0) (1 0 0) (0 1 0) 3\n# %s\nS (0 0 0) 1 0\n", long_line);
        n += sprintf(t + n, "S%s(1 1 1) 2 4%s", k == 2 ? long_line : " ", k == 4 ? "" : "\n");
        if (k == 5) t[n++] = '\0';             /* then no line is checked */
        if (k != 4) n += sprintf(t + n, "S (0 0 0) 1 5\n");
        rc = parse_len(&sc, t, (size_t)n, 0, diag);
        CHECK(rc == -1 && (k == 5 ? strstr(diag, "NUL") != NULL
                                  : strstr(diag, "material 3 is not defined") != NULL));
        CHECK((k == 1) == (strstr(diag, ":1: error: S: material 8") != NULL));
        scene_free(&sc);
    }
    free(t);
    CHECK(npieces_run > before);
    /* a file that changed before it was read again: an error, never a
     * scene with its material indices unmapped. The walk reads only the
     * lines' first letters, so a changed material index still gets the
     * pass's message. */
    {
        static const char *const again[] = {
            HEAD "T (0 0 0) (1 0 0) (0 1 0) 7\n",           /* a T for the S */
            HEAD,                                            /* one S fewer */
            HEAD "S (0 0 0) 1 0\n",                         /* the material defined */
            HEAD "S (0 0 0) 1 7\n",                         /* no change */
        };
        const char *text = HEAD "S (0 0 0) 1 7\n";
        for (k = 0; k < 4; k++) {
            FILE *f = diag_file();
            int rc = scene_parse_changed(&sc, "mem.txt", text, strlen(text), again[k],
                                         strlen(again[k]), f, 0, 16);
            read_diag(f, diag);
            CHECK(rc == -1 && sc.nsph == 0 && sc.mat == NULL);
            CHECK(strcmp(diag, k < 2 ? "mem.txt: error: the file changed while it was read\n"
                                     : "mem.txt:4: error: S: material 7 is not defined (no M entry)\n") == 0);
            scene_free(&sc);
        }
    }
}

/* §4 NUL: the text ends at the start of the NUL's line, which is reported
 * after the errors of the lines before it, wherever the NUL falls: in the
 * first line (with and without a byte-order mark), near and across the
 * 64 KB blocks the reader searches ahead, on the last byte. Line 7 is an
 * error of its own. */
static void test_nul(void)
{
    enum { LINES = 9000 };
    static const size_t at[] = {0, 1, 30, 65535, 65536, 65537, 131071, 131072, 131073,
                                150000, 0 /* the last byte, below */};
    size_t cap = LINES * 64, len = 0, k;
    char *text = malloc(cap), *diag = malloc(DIAG_CAP);
    int bom, i;
    if (text == NULL || diag == NULL) {
        CHECK(!"memory for the NUL test");
        free(text);
        free(diag);
        return;
    }
    for (bom = 0; bom < 2; bom++) {
        len = 0;
        if (bom) len += (size_t)sprintf(text, "\xef\xbb\xbf");
        len += (size_t)sprintf(text + len, "G 4 3 1 (0 0 0) (0 0 0)\n"
                               "M 0 (0 0 0) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)\n");
        for (i = 3; i <= LINES; i++)
            len += (size_t)sprintf(text + len, i == 7 ? "bogus\n" : "S (%d 0 0) 1 0%*s\n", i,
                                   i % 37, "");
        for (k = 0; k < sizeof at / sizeof at[0]; k++) {
            size_t x = k + 1 == sizeof at / sizeof at[0] ? len - 1 : at[k] + 3 * (size_t)bom;
            unsigned line;
            Scene sc;
            int rc;
            char keep = text[x];
            text[x] = '\0';
            line = 1 + (unsigned)count_lines(text);
            rc = parse_len(&sc, text, len, 1, diag);
            text[x] = keep;
            if (line > 7)
                CHECK(rc == -1 && diag_is(diag, 0, 7, "error") && diag_is(diag, 1, line, "error") &&
                      strstr(diag, "NUL") != NULL && count_lines(diag) == 2);
            else
                CHECK(rc == -1 && diag_is(diag, 0, line, "error") && strstr(diag, "NUL") != NULL &&
                      count_lines(diag) == 1);
        }
    }
    free(text);
    free(diag);
}

/* ------------------------------------------------------------------ */
/* the quick path for S and T                                          */

/* S and T lines of the common shape are read by a quick path, anything
 * else by the full readers. A comment after the last field sends a line to
 * the full readers, so each random line is read both ways, and the two
 * must give the same status, the same messages and the same Scene bit for
 * bit: numbers in every form (signs, points, exponents, 1-20 digits, ones
 * that overflow or pass 1e18), blanks and tabs of every width, commas,
 * material indices with signs, leading zeros or too many digits, CRLF and
 * a last line with no line end. */
static void random_field(uint64_t *st, char *out)
{
    int fast;
    switch (rnd(st, 6)) {
    case 0:  sprintf(out, "%d", rnd(st, 2000) - 1000); break;
    case 1:  sprintf(out, "%.*f", rnd(st, 9), (rnd(st, 2000001) - 1000000) / 1000.0); break;
    case 2:  sprintf(out, "-0.%07d", rnd(st, 10000000)); break;
    default: random_decimal(st, out, &fast); break;
    }
}

static void test_quick_path(void)
{
    static const char *const blanks[] = {" ", "  ", "\t", " \t", ""};
    static const char *const mats[] = {"0", "0", "0", "00", "+0", "-0", "0000000000", "1", "07",
                                       "2147483648", "9999999999"};
    static char a[4096], b[4096], da[DIAG_CAP], db[DIAG_CAP];
    uint64_t st = UINT64_C(0x2545f4914f6cdd1d);
    int k, nsame = 0, ngood = 0, nshown = 0;
    for (k = 0; k < 6000; k++) {
        char f[10][128], body[2048];
        const char *eol = rnd(&st, 4) == 0 ? "\r\n" : rnd(&st, 8) == 0 ? "" : "\n";
        const char *mat = mats[rnd(&st, (int)(sizeof mats / sizeof mats[0]))];
        int tri = k & 1, nf = tri ? 9 : 4, i, comma = rnd(&st, 8) == 0;
        size_t n = 0;
        Scene sa, sb;
        int ra, rb;
        for (i = 0; i < nf; i++) random_field(&st, f[i]);
        /* mostly numbers the quick path takes, so that both paths are used */
        if (rnd(&st, 3) != 0)
            for (i = 0; i < nf; i++) sprintf(f[i], "%.*f", rnd(&st, 7), (rnd(&st, 200001) - 100000) / 997.0);
        n += (size_t)sprintf(body + n, "%c", tri ? 'T' : 'S');
        for (i = 0; i < (tri ? 3 : 1); i++) {
            int j;
            n += (size_t)sprintf(body + n, "%s(%s", blanks[rnd(&st, 4)], blanks[rnd(&st, 5)]);
            for (j = 0; j < 3; j++)
                n += (size_t)sprintf(body + n, "%s%s%s", j == 0 ? "" : comma && j == 1 ? "," : blanks[rnd(&st, 4)],
                                     f[3 * i + j], blanks[rnd(&st, 5)]);
            n += (size_t)sprintf(body + n, ")");
        }
        if (!tri) n += (size_t)sprintf(body + n, "%s%s", blanks[rnd(&st, 4)], f[3]);
        n += (size_t)sprintf(body + n, "%s%s%s", blanks[rnd(&st, 4)], mat, blanks[rnd(&st, 5)]);
        sprintf(a, "%s%s%s", HEAD, body, eol);
        sprintf(b, "%s%s #c%s", HEAD, body, eol);
        ra = parse(&sa, a, da);
        rb = parse(&sb, b, db);
        if (ra == rb && strcmp(da, db) == 0 && (ra != 0 || same_scene(&sa, &sb))) {
            nsame++;
        } else if (nshown++ < 5) {
            fprintf(stderr, "  quick path: \"%s\": rc %d / %d, diag:\n%s---\n%s", body, ra, rb, da, db);
        }
        ngood += ra == 0;
        scene_free(&sa);
        scene_free(&sb);
    }
    CHECK(nsame == 6000);
    CHECK(ngood > 2000);                    /* most lines are good ones */
    CHECK(ngood < 5500);                    /* and some are errors */
}

enum { BIG_LINES = 200000 };

/* the big file, VARIANT: 0 good; 1 an error late; 2 a zero-area triangle
 * (a warning); 3 a second G; 4 no G; 5 an undefined material late; 6 a
 * material index defined twice, far apart; 7 a NUL late; 8 CRLF line ends,
 * a byte-order mark and comments; 9 zero-area triangles all along (25
 * warnings: 20 shown, in line order, and a count) */
static size_t big_text(char *t, int variant)
{
    size_t n = 0;
    int i;
    const char *eol = variant == 8 ? "\r\n" : "\n";
    if (variant == 8) n += (size_t)sprintf(t + n, "\xef\xbb\xbf# a big scene%s", eol);
    for (i = 1; i <= BIG_LINES; i++) {
        if (i == BIG_LINES / 2 && variant != 4)
            n += (size_t)sprintf(t + n, "G 32 24 3 (0.1 0.2 0.3) (0.5 0.5 0.5)%s", eol);
        else if (i == BIG_LINES / 5 * 4 && variant == 3)
            n += (size_t)sprintf(t + n, "G 8 8 1 (0 0 0) (0 0 0)%s", eol);
        else if (i == BIG_LINES / 5 * 4 && variant == 1)
            n += (size_t)sprintf(t + n, "S (1 2) 3 0%s", eol);
        else if ((i == BIG_LINES / 5 * 4 && variant == 2) || (variant == 9 && i % 8000 == 11))
            n += (size_t)sprintf(t + n, "T (0 0 0) (1 1 1) (2 2 2) 1%s", eol);
        else if (i == BIG_LINES / 5 * 4 && variant == 5)
            n += (size_t)sprintf(t + n, "S (1 2 3) 4 77%s", eol);
        else if (i == BIG_LINES / 5 * 4 && variant == 7)
            n += (size_t)sprintf(t + n, "S (1 2 3) 4 0 %c%s", 0, eol);
        else if (i % 10000 == 7 || (variant == 6 && i == BIG_LINES - 3))
            n += (size_t)sprintf(t + n, "M %d (0.1 0.1 0.1) (0.5 0.5 0.5) (0.2 0.2 0.2) %d (0 0 0) 1 (1 1 1)%s",
                                 variant == 6 && i == BIG_LINES - 3 ? 7 : i / 10000, i % 7 + 1, eol);
        else if (i % 20011 == 3)
            n += (size_t)sprintf(t + n, "C %d (0 0 %d) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 100%s", i, i % 9, eol);
        else if (i % 15013 == 5)
            n += (size_t)sprintf(t + n, "L (%d 5 5) (100 100 100)%s", i % 11, eol);
        else if (variant == 8 && i % 97 == 0)
            n += (size_t)sprintf(t + n, "   # comment %d%s", i, eol);
        else if (i % 3)
            n += (size_t)sprintf(t + n, "T (%d.5 0 -%d) (%d 1.25 -3) (0.125 %d -4) %d%s", i % 1000, i % 17,
                                 i % 13, i % 5 + 1, i % 10 < 3 ? 0 : 1, eol);
        else
            n += (size_t)sprintf(t + n, "S (%d.25 %d 0.5) %d.5 %d%s", i % 997, -(i % 31), i % 3, i % 2, eol);
    }
    return n;
}

/* A big file (7 MB, so that it is read in parts) parsed on 2, 3 and 8
 * threads gives what one thread gives: the same Scene, bit for bit, and
 * the same messages - for a good file, with materials, cameras, lights
 * and the G entry here and there, and for each way a part can go wrong. */
static void test_big_parts(void)
{
    char *text = malloc((size_t)BIG_LINES * 64), *d1 = malloc(DIAG_CAP), *dn = malloc(DIAG_CAP);
    static const int threads[] = {2, 3, 8};
    int variant, k;
    if (text == NULL || d1 == NULL || dn == NULL) {
        CHECK(!"memory for the big files");
        free(text);
        free(d1);
        free(dn);
        return;
    }
    for (variant = 0; variant <= 9; variant++) {
        size_t len = big_text(text, variant);
        int quiet;
        CHECK(len > ((size_t)4 << 20) + 65536);
        for (quiet = 0; quiet < 2; quiet++) {
            Scene one;
            int rc1 = parse_threads(&one, text, len, quiet, d1, 1);
            /* the good file is good; each other one says something */
            CHECK(variant == 0 || variant == 8 ? rc1 == 0 && d1[0] == '\0'
                  : variant == 2 ? rc1 == 0 && (quiet || count_lines(d1) == 1)
                  : variant == 9 ? rc1 == 0 && (quiet ? d1[0] == '\0' : count_lines(d1) == 21)
                  : rc1 == -1 && d1[0] != '\0');
            for (k = 0; k < (int)(sizeof threads / sizeof threads[0]); k++) {
                Scene many;
                int rcn = parse_threads(&many, text, len, quiet, dn, threads[k]);
                CHECK(rcn == rc1 && strcmp(d1, dn) == 0);
                CHECK(rcn != 0 || same_scene(&one, &many));
                scene_free(&many);              /* zeroed when it failed */
            }
            scene_free(&one);
        }
    }
    free(text);
    free(d1);
    free(dn);
}

int main(void)
{
    test_numbers();
    test_exactness();
    test_syntax();
    test_reporting();
    test_nul();
    test_pieces();
    test_big_parts();
    test_quick_path();
    test_values();
    /* every text above, read in pieces too, gave the same answers */
    CHECK(npieces_run > 1000);
    CHECK(npieces_bad == 0);
    return check_summary();
}
