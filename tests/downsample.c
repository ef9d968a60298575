/* downsample.c - the mean of each K x K block of pixels of a binary PPM,
 * rounded half up: the test loop's model of SPEC §9's supersampling, from
 * an image rendered at K times the width and height.
 *
 *   downsample K IN.ppm OUT.ppm
 *
 * Exit status 0 when OUT is written; 1 when a channel of IN is 255 (its
 * radiance may have been clamped, and the mean of clamped values is not the
 * clamp of the mean, so such an image cannot model §9); 2 on a usage error
 * or a file that cannot be read or written. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

int main(int argc, char **argv)
{
    FILE *in, *out;
    long k, w, h, x, y, a, b, c;
    unsigned char *rgb, *small;
    char *end;
    size_t n;
    int status = 2;
    if (argc != 4 || (k = strtol(argv[1], &end, 10)) < 1 || k > 64 || *end != '\0') {
        fprintf(stderr, "usage: downsample K IN.ppm OUT.ppm\n");
        return 2;
    }
    if ((in = fopen(argv[2], "rb")) == NULL) {
        perror(argv[2]);
        return 2;
    }
    /* the header §2 writes: P6, width, height, 255, one newline */
    if (fscanf(in, "P6 %ld %ld 255", &w, &h) != 2 || getc(in) != '\n' || w < k || h < k ||
        w % k != 0 || h % k != 0 || (double)w * h > (double)(1L << 28)) {
        fprintf(stderr, "%s: not a P6 image, maxval 255, whose sides K divides\n", argv[2]);
        fclose(in);
        return 2;
    }
    n = (size_t)w * (size_t)h * 3;
    rgb = malloc(n);
    small = malloc(n / ((size_t)k * (size_t)k));
    if (rgb == NULL || small == NULL || fread(rgb, 1, n, in) != n || getc(in) != EOF) {
        fprintf(stderr, "%s: truncated, too long, or out of memory\n", argv[2]);
        goto out;
    }
    if (memchr(rgb, 255, n) != NULL) {
        fprintf(stderr, "%s: a channel is 255 (perhaps clamped): no model of a mean\n", argv[2]);
        status = 1;
        goto out;
    }
    for (y = 0; y < h / k; y++)
        for (x = 0; x < w / k; x++)
            for (c = 0; c < 3; c++) {
                long sum = 0;
                for (b = 0; b < k; b++)
                    for (a = 0; a < k; a++) sum += rgb[((y * k + b) * w + x * k + a) * 3 + c];
                /* floor(sum / k^2 + 1/2) in integers */
                small[(y * (w / k) + x) * 3 + c] = (unsigned char)((2 * sum + k * k) / (2 * k * k));
            }
    if ((out = fopen(argv[3], "wb")) == NULL) {
        perror(argv[3]);
        goto out;
    }
    n /= (size_t)k * (size_t)k;
    status = fprintf(out, "P6\n%ld %ld\n255\n", w / k, h / k) < 0 || fwrite(small, 1, n, out) != n;
    if (fclose(out) != 0 || status != 0) {
        perror(argv[3]);
        status = 2;
    }
out:
    fclose(in);
    free(rgb);
    free(small);
    return status;
}
