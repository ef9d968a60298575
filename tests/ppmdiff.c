/* ppmdiff.c - compare two binary PPM images with a tolerance (the test
 * loop's judge of rendered against reference images).
 *
 *   ppmdiff [-t LEVELS] [-f FRACTION] A.ppm B.ppm
 *
 * Prints the largest channel difference, how many pixels differ by more
 * than LEVELS (default 2) in some channel, and the PSNR. Exit status 0 when
 * the sizes match and at most FRACTION (default 0.001) of the pixels differ
 * by more than LEVELS, 1 otherwise, 2 when a file cannot be read. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct Image {
    long w, h;
    unsigned char *rgb;
} Image;

/* a header number, after blanks and '#' comments */
static int header_number(FILE *f, long *out)
{
    int c;
    long v = 0;
    for (;;) {
        c = getc(f);
        if (c == '#') {
            while (c != '\n' && c != EOF) c = getc(f);
        } else if (c != ' ' && c != '\t' && c != '\n' && c != '\r') {
            break;
        }
    }
    if (c < '0' || c > '9') return -1;
    for (; c >= '0' && c <= '9'; c = getc(f)) {
        if (v > 100000000L) return -1;
        v = v * 10 + (c - '0');
    }
    *out = v;
    return 0;                  /* the one blank after maxval is consumed here */
}

static int read_ppm(const char *path, Image *im)
{
    FILE *f = fopen(path, "rb");
    long maxval;
    size_t n;
    if (f == NULL) {
        perror(path);
        return -1;
    }
    if (getc(f) != 'P' || getc(f) != '6' || header_number(f, &im->w) || header_number(f, &im->h) ||
        header_number(f, &maxval) || maxval != 255 || im->w < 1 || im->h < 1 ||
        (double)im->w * im->h > (double)(1L << 28)) {
        fprintf(stderr, "%s: not a P6 PPM with maxval 255\n", path);
        fclose(f);
        return -1;
    }
    n = (size_t)im->w * im->h * 3;
    im->rgb = malloc(n);
    if (im->rgb == NULL || fread(im->rgb, 1, n, f) != n) {
        fprintf(stderr, "%s: truncated or out of memory\n", path);
        free(im->rgb);
        fclose(f);
        return -1;
    }
    if (getc(f) != EOF) {
        fprintf(stderr, "%s: bytes after the image data\n", path);
        free(im->rgb);
        fclose(f);
        return -1;
    }
    fclose(f);
    return 0;
}

int main(int argc, char **argv)
{
    Image a, b;
    int tol = 2, i = 1, maxd = 0;
    double frac = 0.001, se = 0, psnr;
    size_t p, npix, nbad = 0;
    while (i + 1 < argc && argv[i][0] == '-') {
        if (strcmp(argv[i], "-t") == 0) tol = atoi(argv[i + 1]);
        else if (strcmp(argv[i], "-f") == 0) frac = atof(argv[i + 1]);
        else break;
        i += 2;
    }
    if (argc - i != 2) {
        fprintf(stderr, "usage: ppmdiff [-t LEVELS] [-f FRACTION] A.ppm B.ppm\n");
        return 2;
    }
    if (read_ppm(argv[i], &a) != 0 || read_ppm(argv[i + 1], &b) != 0) return 2;
    if (a.w != b.w || a.h != b.h) {
        printf("size differs: %ldx%ld vs %ldx%ld\n", a.w, a.h, b.w, b.h);
        return 1;
    }
    npix = (size_t)a.w * a.h;
    for (p = 0; p < npix; p++) {
        int k, bad = 0;
        for (k = 0; k < 3; k++) {
            int d = abs(a.rgb[3 * p + k] - b.rgb[3 * p + k]);
            if (d > maxd) maxd = d;
            if (d > tol) bad = 1;
            se += (double)d * d;
        }
        nbad += bad;
    }
    psnr = se == 0 ? INFINITY : 10 * log10(255.0 * 255.0 / (se / (3.0 * npix)));
    printf("max=%d over%d=%lu/%lu (%.3f%%) psnr=%.1fdB\n", maxd, tol, (unsigned long)nbad,
           (unsigned long)npix, 100.0 * nbad / npix, psnr);
    free(a.rgb);
    free(b.rgb);
    return nbad > frac * npix ? 1 : 0;
}
