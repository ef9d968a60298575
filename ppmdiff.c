/* ppmdiff.c - compare two PPM images with a tolerance (SPEC §9): the test
 * loop's judge of rendered against reference images, and the graders'.
 *
 *   ppmdiff [--tol T] [--max-bad F] [--diff OUT.ppm] A B
 *
 * Prints "max=M bad=N (P%) psnr=X dB" (or "size WxH vs WxH") on stdout.
 * Exit status 0 when the sizes match and at most the fraction F of the
 * pixels have a channel more than T off, 1 when not, 2 on a usage error or
 * a file that cannot be read or written. */
#define _POSIX_C_SOURCE 200809L
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define PPM_MAX_PIXELS (1L << 28)   /* SPEC §4's largest image */

typedef struct Image {
    long w, h;
    unsigned char *rgb;
} Image;

static void usage(FILE *f)
{
    fputs("usage: ppmdiff [--tol T] [--max-bad F] [--diff OUT.ppm] A.ppm B.ppm\n"
          "Compare two PPM images (P6 or P3, maxval 255) and print\n"
          "  max=M bad=N (P%) psnr=X dB\n"
          "M the largest channel difference, N the pixels with a channel more than T\n"
          "off (P their share in percent), X the PSNR (inf for equal images); or\n"
          "  size WxH vs WxH\n"
          "when the sizes differ.\n"
          "  --tol T          levels a channel may differ, 0 to 255 (default 2)\n"
          "  --max-bad F      the largest share of bad pixels that passes, a\n"
          "                   fraction from 0 to 1 (default 0.001, that is 0.1%)\n"
          "  --diff OUT.ppm   write a P6 image of A's size: bad pixels red, the\n"
          "                   rest a dimmed grey copy of A\n"
          "  -h, --help       this text\n"
          "Exit status: 0 sizes equal and at most F bad, 1 not, 2 usage error or\n"
          "unreadable file.\n", f);
}

static int usage_error(const char *msg, const char *arg)
{
    fprintf(stderr, "ppmdiff: error: %s '%s'\n", msg, arg);
    fputs("usage: ppmdiff [--tol T] [--max-bad F] [--diff OUT.ppm] A.ppm B.ppm (--help: more)\n", stderr);
    return 2;
}

/* ------------------------------------------------------------ reading */

typedef struct Reader {
    const char *path;
    FILE *f;
    int failed;                     /* a message was printed */
} Reader;

static int file_error(Reader *rd, const char *msg)
{
    if (!rd->failed) fprintf(stderr, "%s: error: %s\n", rd->path, msg);
    rd->failed = 1;
    return -1;
}

/* The next byte; a read error is reported (and EOF returned). */
static int next_byte(Reader *rd)
{
    int c = getc(rd->f);
    if (c == EOF && ferror(rd->f)) {
        char msg[256];
        snprintf(msg, sizeof msg, "cannot read: %s", strerror(errno));
        file_error(rd, msg);
    }
    return c;
}

static int is_space(int c)
{
    return c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == '\v' || c == '\f';
}

/* The first byte after whitespace and '#' comments (to the end of the
 * line, as netpbm allows), or EOF. */
static int skip_blanks(Reader *rd)
{
    int c;
    for (;;) {
        c = next_byte(rd);
        if (c == '#')
            while (c != '\n' && c != EOF) c = next_byte(rd);
        if (c == EOF || !is_space(c)) return c;
    }
}

/* A decimal number of at most MAX after whitespace and '#' comments (to
 * the end of the line, as netpbm allows), ended by one whitespace byte,
 * which is consumed. WHAT names it in messages. */
static int read_number(Reader *rd, long max, const char *what, long *out)
{
    int c;
    long v = 0;
    char msg[128];
    c = skip_blanks(rd);
    if (rd->failed) return -1;
    if (c < '0' || c > '9') {
        snprintf(msg, sizeof msg, c == EOF ? "truncated: expected the %s, found the end of the file"
                                           : "expected the %s (a number), found '%c'", what, c);
        return file_error(rd, msg);
    }
    for (; c >= '0' && c <= '9'; c = next_byte(rd)) {
        v = v * 10 + (c - '0');
        if (v > max) {
            snprintf(msg, sizeof msg, "the %s is more than %ld", what, max);
            return file_error(rd, msg);
        }
    }
    if (rd->failed) return -1;
    if (c != EOF && !is_space(c)) {
        snprintf(msg, sizeof msg, "the %s is followed by '%c', not a blank", what, c);
        return file_error(rd, msg);
    }
    if (c == EOF) {
        snprintf(msg, sizeof msg, "truncated after the %s", what);
        return file_error(rd, msg);
    }
    *out = v;
    return 0;
}

/* After P3's last number: only whitespace and comments may follow. */
static int plain_trailer(Reader *rd)
{
    int c = skip_blanks(rd);
    if (rd->failed) return -1;
    return c == EOF ? 0 : file_error(rd, "more data after the image");
}

static int read_image(const char *path, Image *im)
{
    Reader rd;
    long maxval, v;
    int magic0, magic1, rc = -1;
    size_t n, i;
    char msg[128];
    memset(im, 0, sizeof *im);
    rd.path = path;
    rd.failed = 0;
    rd.f = fopen(path, "rb");
    if (rd.f == NULL) {
        snprintf(msg, sizeof msg, "cannot open: %s", strerror(errno));
        return file_error(&rd, msg);
    }
    magic0 = next_byte(&rd);
    magic1 = magic0 == 'P' ? next_byte(&rd) : EOF;
    if (rd.failed) goto out;
    if (magic0 != 'P' || (magic1 != '6' && magic1 != '3')) {
        if (magic0 == 'P' && magic1 >= '1' && magic1 <= '7')
            snprintf(msg, sizeof msg, "a P%c file, not a PPM (P6 or P3)", magic1);
        else
            snprintf(msg, sizeof msg, "not a PPM file (P6 or P3)");
        file_error(&rd, msg);
        goto out;
    }
    if (read_number(&rd, PPM_MAX_PIXELS, "width", &im->w) != 0 ||
        read_number(&rd, PPM_MAX_PIXELS, "height", &im->h) != 0 ||
        read_number(&rd, 65535, "maxval", &maxval) != 0)
        goto out;
    if (im->w < 1 || im->h < 1 || im->h > PPM_MAX_PIXELS / im->w) {
        snprintf(msg, sizeof msg, "%ldx%ld: a size from 1x1 to 2^28 pixels expected", im->w, im->h);
        file_error(&rd, msg);
        goto out;
    }
    if (maxval != 255) {
        snprintf(msg, sizeof msg, "maxval %ld: only 255 is read", maxval);
        file_error(&rd, msg);
        goto out;
    }
    n = (size_t)im->w * (size_t)im->h * 3;
    im->rgb = malloc(n);
    if (im->rgb == NULL) {
        file_error(&rd, "out of memory");
        goto out;
    }
    if (magic1 == '6') {
        size_t got = fread(im->rgb, 1, n, rd.f);
        if (got != n) {
            if (ferror(rd.f)) {
                snprintf(msg, sizeof msg, "cannot read: %s", strerror(errno));
                file_error(&rd, msg);
            } else {
                snprintf(msg, sizeof msg, "truncated: %lu of %lu bytes of pixels", (unsigned long)got,
                         (unsigned long)n);
                file_error(&rd, msg);
            }
            goto out;
        }
        if (next_byte(&rd) != EOF) {
            file_error(&rd, "more data after the image");
            goto out;
        }
        if (rd.failed) goto out;
    } else {
        for (i = 0; i < n; i++) {
            /* the last number may end the file */
            if (i + 1 == n) {
                int c;
                v = 0;
                c = skip_blanks(&rd);
                if (rd.failed) goto out;
                if (c < '0' || c > '9') {
                    file_error(&rd, c == EOF ? "truncated: fewer numbers than pixels"
                                             : "expected a number in the pixels");
                    goto out;
                }
                for (; c >= '0' && c <= '9' && v <= 255; c = next_byte(&rd)) v = v * 10 + (c - '0');
                if (rd.failed) goto out;
                if (v > 255) {
                    file_error(&rd, "a pixel value above the maxval 255");
                    goto out;
                }
                if (c != EOF && !is_space(c)) {
                    file_error(&rd, "expected a number in the pixels");
                    goto out;
                }
                if (c != EOF && plain_trailer(&rd) != 0) goto out;
            } else if (read_number(&rd, 255, "pixel value", &v) != 0) {
                goto out;
            }
            im->rgb[i] = (unsigned char)v;
        }
    }
    rc = 0;
out:
    if (rd.f != NULL) fclose(rd.f);
    if (rc != 0) {
        free(im->rgb);
        im->rgb = NULL;
    }
    return rc;
}

/* ------------------------------------------------------------ the diff image */

/* Bad pixels full red; the rest A's luma (Rec. 601 weights) at a third, so
 * the red stands out. Returns 0, or -1 after a message (no file left). */
static int write_diff(const char *path, const Image *a, const Image *b, int tol)
{
    size_t npix = (size_t)a->w * (size_t)a->h, p;
    unsigned char *out = malloc(npix * 3);
    FILE *f;
    int ok;
    if (out == NULL) {
        fprintf(stderr, "%s: error: out of memory\n", path);
        return -1;
    }
    for (p = 0; p < npix; p++) {
        const unsigned char *x = a->rgb + 3 * p, *y = b->rgb + 3 * p;
        int k, bad = 0;
        for (k = 0; k < 3; k++)
            if (abs(x[k] - y[k]) > tol) bad = 1;
        if (bad) {
            out[3 * p] = 255;
            out[3 * p + 1] = out[3 * p + 2] = 0;
        } else {
            int g = (77 * x[0] + 150 * x[1] + 29 * x[2]) / 256 / 3;
            out[3 * p] = out[3 * p + 1] = out[3 * p + 2] = (unsigned char)g;
        }
    }
    f = fopen(path, "wb");
    ok = f != NULL && fprintf(f, "P6\n%ld %ld\n255\n", a->w, a->h) > 0 &&
         fwrite(out, 1, npix * 3, f) == npix * 3;
    if (f != NULL && fclose(f) != 0) ok = 0;
    if (!ok) {
        fprintf(stderr, "%s: error: cannot write: %s\n", path, strerror(errno));
        if (f != NULL) remove(path);
    }
    free(out);
    return ok ? 0 : -1;
}

/* ------------------------------------------------------------ main */

/* An option's value: "--opt V" or "--opt=V"; NULL (and *I unchanged) if
 * ARGV[*I] is not OPT. *MISSING is set when the value is absent. */
static const char *option_value(int argc, char **argv, int *i, const char *opt, int *missing)
{
    size_t n = strlen(opt);
    if (strncmp(argv[*i], opt, n) != 0) return NULL;
    if (argv[*i][n] == '=') return argv[*i] + n + 1;
    if (argv[*i][n] != '\0') return NULL;
    if (*i + 1 >= argc) {
        *missing = 1;
        return NULL;
    }
    return argv[++*i];
}

int main(int argc, char **argv)
{
    Image a, b;
    int tol = 2, i, maxd = 0, rc;
    double frac = 0.001, se = 0, psnr;
    const char *diff = NULL, *v;
    size_t p, npix, nbad = 0;
    for (i = 1; i < argc && argv[i][0] == '-' && argv[i][1] != '\0'; i++) {
        int missing = 0;
        char *end;
        if (strcmp(argv[i], "--") == 0) {
            i++;
            break;
        }
        if (strcmp(argv[i], "-h") == 0 || strcmp(argv[i], "--help") == 0) {
            usage(stdout);
            return 0;
        }
        if ((v = option_value(argc, argv, &i, "--tol", &missing)) != NULL) {
            long t;
            errno = 0;
            t = strtol(v, &end, 10);
            if (*v < '0' || *v > '9' || *end != '\0' || errno != 0 || t > 255)
                return usage_error("--tol: expected a whole number from 0 to 255, found", v);
            tol = (int)t;
        } else if ((v = option_value(argc, argv, &i, "--max-bad", &missing)) != NULL) {
            errno = 0;
            frac = strtod(v, &end);
            if (((*v < '0' || *v > '9') && *v != '.') || *end != '\0' || errno != 0 || !(frac >= 0 && frac <= 1))
                return usage_error("--max-bad: expected a fraction from 0 to 1, found", v);
        } else if ((v = option_value(argc, argv, &i, "--diff", &missing)) != NULL) {
            if (*v == '\0') return usage_error("--diff: expected a file name, found", v);
            diff = v;
        } else if (missing) {
            return usage_error("missing the value of", argv[i]);
        } else {
            return usage_error("unknown option", argv[i]);
        }
    }
    if (argc - i != 2) {
        fprintf(stderr, "ppmdiff: error: expected two images, found %d\n", argc - i);
        fputs("usage: ppmdiff [--tol T] [--max-bad F] [--diff OUT.ppm] A.ppm B.ppm (--help: more)\n", stderr);
        return 2;
    }
    if (read_image(argv[i], &a) != 0) return 2;
    if (read_image(argv[i + 1], &b) != 0) {
        free(a.rgb);
        return 2;
    }
    if (a.w != b.w || a.h != b.h) {
        printf("size %ldx%ld vs %ldx%ld\n", a.w, a.h, b.w, b.h);
        free(a.rgb);
        free(b.rgb);
        return 1;
    }
    npix = (size_t)a.w * (size_t)a.h;
    for (p = 0; p < npix; p++) {
        int k, bad = 0;
        for (k = 0; k < 3; k++) {
            int d = abs(a.rgb[3 * p + k] - b.rgb[3 * p + k]);
            if (d > maxd) maxd = d;
            if (d > tol) bad = 1;
            se += (double)d * d;
        }
        nbad += (size_t)bad;
    }
    /* PSNR over all channels: 10 log10(255^2 / mean squared difference) */
    psnr = se == 0 ? 0 : 10 * log10(255.0 * 255.0 / (se / (3.0 * (double)npix)));
    if (se == 0) printf("max=%d bad=%lu (%.4f%%) psnr=inf dB\n", maxd, (unsigned long)nbad, 100.0 * (double)nbad / (double)npix);
    else printf("max=%d bad=%lu (%.4f%%) psnr=%.2f dB\n", maxd, (unsigned long)nbad, 100.0 * (double)nbad / (double)npix, psnr);
    rc = (double)nbad > frac * (double)npix ? 1 : 0;
    if (diff != NULL && write_diff(diff, &a, &b, tol) != 0) rc = 2;
    if (fflush(stdout) != 0 || ferror(stdout)) {
        fprintf(stderr, "ppmdiff: error: cannot write the result: %s\n", strerror(errno));
        rc = 2;
    }
    free(a.rgb);
    free(b.rgb);
    return rc;
}
