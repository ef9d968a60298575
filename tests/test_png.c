/* tests/test_png.c - unit tests of the PNG encoder (png.c, SPEC §9).
 *
 *   test_png                      the checks below, then "N checks, M failed"
 *   test_png --write DIR          the edge-case images as DIR/NAME.ppm and
 *                                 DIR/NAME.png, for run.sh to decode with
 *                                 pngtopnm and compare
 *   test_png --encode [-j N] IN.ppm OUT.png
 *                                 encode a P6 file (run.sh: the reference images)
 *
 * The checksums are checked against the check values their specifications
 * publish, the encoder's output for structure (chunks, CRCs, the zlib
 * header and Adler-32), sizes against what the data allows, and the bytes
 * for independence from the thread count. Whether the pixels come back is
 * for an independent decoder (pngtopnm in run.sh). */
#define _POSIX_C_SOURCE 200809L
#include "png.h"
#include "check.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct Img {
    const char *name;
    int w, h;
    unsigned char *rgb;
} Img;

static uint32_t be32(const unsigned char *p)
{
    return (uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 | (uint32_t)p[2] << 8 | p[3];
}

/* The filtered data's size: a filter byte a row */
static size_t raw_size(int w, int h)
{
    return (size_t)h * ((size_t)w * 3 + 1);
}

/* The chunk structure of PNG at P (N bytes): signature, IHDR of W x H
 * 8-bit RGB, IDATs, IEND last, every CRC right. The IDAT data is
 * concatenated into *Z (malloc'd), *ZLEN bytes. Returns 0 when all hold. */
static int parse_png(const unsigned char *p, size_t n, int w, int h, unsigned char **z, size_t *zlen)
{
    static const unsigned char sig[8] = { 137, 80, 78, 71, 13, 10, 26, 10 };
    size_t at = 8, nz = 0;
    int nchunk = 0, seen_end = 0;
    unsigned char *zz = malloc(n);
    *z = NULL;
    if (zz == NULL || n < 8 + 25 + 12 || memcmp(p, sig, 8) != 0) goto bad;
    while (at + 12 <= n && !seen_end) {
        uint32_t len = be32(p + at);
        const unsigned char *type = p + at + 4;
        if (len > n - at - 12) goto bad;
        if (be32(p + at + 8 + len) != png_crc32(0, type, len + 4)) goto bad;
        if (nchunk == 0) {
            if (memcmp(type, "IHDR", 4) != 0 || len != 13 || be32(type + 4) != (uint32_t)w ||
                be32(type + 8) != (uint32_t)h || memcmp(type + 12, "\x08\x02\x00\x00\x00", 5) != 0)
                goto bad;
        } else if (memcmp(type, "IDAT", 4) == 0) {
            memcpy(zz + nz, type + 4, len);
            nz += len;
        } else if (memcmp(type, "IEND", 4) == 0 && len == 0) {
            seen_end = 1;
        } else {
            goto bad;
        }
        at += 12 + len;
        nchunk++;
    }
    if (!seen_end || at != n || nz < 6) goto bad;
    *z = zz;
    *zlen = nz;
    return 0;
bad:
    free(zz);
    return -1;
}

static unsigned char *encode(const Img *im, int threads, size_t *len)
{
    unsigned char *out = NULL;
    if (png_encode(im->rgb, im->w, im->h, threads, &out, len) != 0) return NULL;
    return out;
}

/* ------------------------------------------------------------ a decoder
 * A small inflater (RFC 1951) and unfilter of the test's own, so that many
 * random images can be round-tripped here; pngtopnm, written by others,
 * checks the same in run.sh. It counts the block types it met. */

typedef struct Inflate {
    const unsigned char *in;
    size_t n, bit;                  /* input and the next bit's index */
    unsigned char *out;
    size_t nout, cap;
    int bad;                        /* malformed input, or output past CAP */
    int nblock[3];                  /* stored, fixed, dynamic blocks seen */
} Inflate;

static unsigned get_bits(Inflate *z, int n)
{
    unsigned v = 0;
    int k;
    for (k = 0; k < n; k++, z->bit++) {
        if (z->bit >= 8 * z->n) {
            z->bad = 1;
            return 0;
        }
        v |= (unsigned)(z->in[z->bit >> 3] >> (z->bit & 7) & 1) << k;
    }
    return v;
}

/* a canonical code: how many codes of each length, the symbols in code order */
typedef struct Huff {
    int count[16];
    int sym[288];
} Huff;

static int huff_make(Huff *hf, const unsigned char *len, int n)
{
    int offs[16], k, left = 1;
    memset(hf->count, 0, sizeof hf->count);
    for (k = 0; k < n; k++) hf->count[len[k]]++;
    for (k = 1; k < 16; k++) {
        left = 2 * left - hf->count[k];
        if (left < 0) return -1;    /* over-subscribed */
    }
    offs[1] = 0;
    for (k = 1; k < 15; k++) offs[k + 1] = offs[k] + hf->count[k];
    for (k = 0; k < n; k++)
        if (len[k] != 0) hf->sym[offs[len[k]]++] = k;
    return 0;
}

static int huff_decode(Inflate *z, const Huff *hf)
{
    int code = 0, first = 0, index = 0, l;
    for (l = 1; l < 16; l++) {
        code |= (int)get_bits(z, 1);
        if (code - first < hf->count[l]) return hf->sym[index + code - first];
        index += hf->count[l];
        first = (first + hf->count[l]) << 1;
        code <<= 1;
    }
    z->bad = 1;
    return 0;
}

static void put_out(Inflate *z, unsigned char c)
{
    if (z->nout >= z->cap) z->bad = 1;
    else z->out[z->nout++] = c;
}

static const short lbase[29] = { 3, 4, 5, 6, 7, 8, 9, 10, 11, 13, 15, 17, 19, 23, 27, 31, 35,
                                 43, 51, 59, 67, 83, 99, 115, 131, 163, 195, 227, 258 };
static const short dbase[30] = { 1, 2, 3, 4, 5, 7, 9, 13, 17, 25, 33, 49, 65, 97, 129, 193, 257,
                                 385, 513, 769, 1025, 1537, 2049, 3073, 4097, 6145, 8193,
                                 12289, 16385, 24577 };

static void codes(Inflate *z, const Huff *lit, const Huff *dist)
{
    while (!z->bad) {
        int s = huff_decode(z, lit);
        if (s < 256) {
            put_out(z, (unsigned char)s);
        } else if (s == 256) {
            return;
        } else if (s > 285) {
            z->bad = 1;
        } else {
            int l = lbase[s - 257], d, k;
            s -= 257;
            if (s >= 8 && s < 28) l += (int)get_bits(z, (s - 4) / 4);
            s = huff_decode(z, dist);
            if (s > 29) {
                z->bad = 1;
                return;
            }
            d = dbase[s] + (s >= 4 ? (int)get_bits(z, (s - 2) / 2) : 0);
            if ((size_t)d > z->nout) {
                z->bad = 1;
                return;
            }
            for (k = 0; k < l; k++) put_out(z, z->out[z->nout - (size_t)d]);
        }
    }
}

static void inflate_block_dynamic(Inflate *z)
{
    static const unsigned char order[19] = { 16, 17, 18, 0, 8, 7, 9, 6, 10, 5, 11, 4, 12, 3, 13, 2, 14, 1, 15 };
    unsigned char len[320], cl[19];
    int nlit = (int)get_bits(z, 5) + 257, ndist = (int)get_bits(z, 5) + 1, ncl = (int)get_bits(z, 4) + 4;
    int k = 0;
    Huff hc, hl, hd;
    memset(cl, 0, sizeof cl);
    for (k = 0; k < ncl; k++) cl[order[k]] = (unsigned char)get_bits(z, 3);
    if (huff_make(&hc, cl, 19) != 0) z->bad = 1;
    k = 0;
    while (!z->bad && k < nlit + ndist) {
        int s = huff_decode(z, &hc), r, v = 0;
        if (s < 16) {
            len[k++] = (unsigned char)s;
            continue;
        }
        if (s == 16) {
            if (k == 0) z->bad = 1;
            else v = len[k - 1];
            r = 3 + (int)get_bits(z, 2);
        } else {
            r = s == 17 ? 3 + (int)get_bits(z, 3) : 11 + (int)get_bits(z, 7);
        }
        if (k + r > nlit + ndist) z->bad = 1;
        while (!z->bad && r-- > 0) len[k++] = (unsigned char)v;
    }
    if (z->bad || len[256] == 0 || huff_make(&hl, len, nlit) != 0 || huff_make(&hd, len + nlit, ndist) != 0) {
        z->bad = 1;
        return;
    }
    codes(z, &hl, &hd);
}

/* Inflate the zlib stream Z (N bytes) into OUT (CAP bytes): the size, or -1 */
static long inflate_zlib(const unsigned char *zs, size_t n, unsigned char *out, size_t cap, int *nblock)
{
    Inflate z;
    int final = 0, k;
    memset(&z, 0, sizeof z);
    if (n < 6 || (zs[0] & 0x0F) != 8 || (zs[0] * 256 + zs[1]) % 31 != 0) return -1;
    z.in = zs + 2;
    z.n = n - 6;
    z.out = out;
    z.cap = cap;
    while (!final && !z.bad) {
        int type;
        final = (int)get_bits(&z, 1);
        type = (int)get_bits(&z, 2);
        if (type == 0) {
            size_t at = (z.bit + 7) / 8, m;
            if (at + 4 > z.n || (z.in[at] ^ z.in[at + 2]) != 0xFF || (z.in[at + 1] ^ z.in[at + 3]) != 0xFF) {
                z.bad = 1;
                break;
            }
            m = (size_t)z.in[at] | (size_t)z.in[at + 1] << 8;
            if (at + 4 + m > z.n || z.nout + m > z.cap) {
                z.bad = 1;
                break;
            }
            memcpy(z.out + z.nout, z.in + at + 4, m);
            z.nout += m;
            z.bit = 8 * (at + 4 + m);
        } else if (type == 1) {
            unsigned char len[288];
            Huff hl, hd;
            for (k = 0; k < 288; k++) len[k] = k < 144 ? 8 : k < 256 ? 9 : k < 280 ? 7 : 8;
            huff_make(&hl, len, 288);
            memset(len, 5, 30);
            huff_make(&hd, len, 30);
            codes(&z, &hl, &hd);
        } else if (type == 2) {
            inflate_block_dynamic(&z);
        } else {
            z.bad = 1;
        }
        if (type < 3) nblock[type]++;
    }
    /* the stream ends within its last byte, and the Adler-32 follows */
    if (z.bad || (z.bit + 7) / 8 != z.n ||
        png_adler32(1, out, z.nout) != be32(zs + n - 4))
        return -1;
    return (long)z.nout;
}

/* Undo the filters of the W x H image's rows RAW into RGB: 0, or -1 */
static int unfilter(const unsigned char *raw, int w, int h, unsigned char *rgb)
{
    size_t rb = (size_t)w * 3, i;
    int y;
    for (y = 0; y < h; y++) {
        const unsigned char *f = raw + (size_t)y * (rb + 1) + 1;
        unsigned char *cur = rgb + (size_t)y * rb, *up = y > 0 ? cur - rb : NULL;
        int t = f[-1];
        if (t > 4) return -1;
        for (i = 0; i < rb; i++) {
            int a = i >= 3 ? cur[i - 3] : 0, b = up ? up[i] : 0, c = up && i >= 3 ? up[i - 3] : 0, pr;
            int p = a + b - c, pa = abs(p - a), pb = abs(p - b), pc = abs(p - c);
            switch (t) {
            case 0: pr = 0; break;
            case 1: pr = a; break;
            case 2: pr = b; break;
            case 3: pr = (a + b) / 2; break;
            default: pr = pa <= pb && pa <= pc ? a : pb <= pc ? b : c; break;
            }
            cur[i] = (unsigned char)(f[i] + pr);
        }
    }
    return 0;
}

/* PNG (LEN bytes) decodes to exactly IM's pixels */
static int round_trips(const unsigned char *png, size_t len, const Img *im, int *nblock)
{
    unsigned char *z = NULL, *raw = NULL, *rgb = NULL;
    size_t zlen, nraw = raw_size(im->w, im->h), nb = (size_t)im->w * im->h * 3;
    int ok = 0;
    if (parse_png(png, len, im->w, im->h, &z, &zlen) != 0) return 0;
    raw = malloc(nraw);
    rgb = malloc(nb);
    if (raw != NULL && rgb != NULL && inflate_zlib(z, zlen, raw, nraw, nblock) == (long)nraw &&
        unfilter(raw, im->w, im->h, rgb) == 0 && memcmp(rgb, im->rgb, nb) == 0)
        ok = 1;
    free(z);
    free(raw);
    free(rgb);
    return ok;
}

/* The edge cases: shapes, one colour, noise, runs. Each made here from a
 * rule, so what the decoder must give back is known without the encoder. */
static int make_images(Img *im, int max)
{
    uint64_t seed = 0x9E3779B97F4A7C15u;
    int n = 0, k;
    size_t i;
    struct { const char *name; int w, h, kind; } spec[] = {
        { "one_pixel", 1, 1, 5 },       { "column", 1, 300, 1 },      { "row", 300, 1, 1 },
        { "wide_row", 1 << 14, 3, 1 },  { "solid", 640, 480, 0 },     { "noise", 300, 200, 2 },
        { "gradient", 1920, 200, 3 },   { "far_repeat", 5461, 8, 4 }, { "noise_column", 1, 5000, 2 },
        { "sparse", 16, 16, 5 },       { "two_by_two", 2, 2, 5 },
    };
    for (k = 0; k < (int)(sizeof spec / sizeof spec[0]) && n < max; k++) {
        Img *m = &im[n];
        size_t nb = (size_t)spec[k].w * spec[k].h * 3, rb = (size_t)spec[k].w * 3;
        m->name = spec[k].name;
        m->w = spec[k].w;
        m->h = spec[k].h;
        m->rgb = malloc(nb);
        if (m->rgb == NULL) return -1;
        for (i = 0; i < nb; i++) {
            size_t x = i % rb / 3, y = i / rb, c = i % 3;
            switch (spec[k].kind) {
            case 0: m->rgb[i] = (unsigned char)(c == 0 ? 200 : c == 1 ? 30 : 77); break;
            case 1: m->rgb[i] = (unsigned char)((x * 7 + y * 13 + c * 50) % 256); break;
            case 2: m->rgb[i] = (unsigned char)(xorshift(&seed) >> 56); break;
            case 3: m->rgb[i] = (unsigned char)((x + 2 * y + 40 * c) / 8 + (x / 64 % 2) * 60); break;
            case 5:
                /* black with a few bright pixels: small enough for a fixed
                 * code, whose 9-bit literals (144-255) it needs */
                m->rgb[i] = (unsigned char)(x * y % 7 == 0 ? (c == 0 ? 200 + x : c == 1 ? 150 + y : 250) : 0);
                break;
            default:
                /* rows A B A B ... of noise: the filtered rows repeat 2 rows
                 * (2 * (3 * 5461 + 1) = 32768 bytes) back, deflate's largest distance */
                m->rgb[i] = y % 2 == 0 ? (unsigned char)((x * 2654435761u + c * 40503u) >> 13)
                                       : (unsigned char)((x * 2246822519u + c * 3266489917u) >> 11);
                break;
            }
        }
        n++;
    }
    return n;
}

static int write_file(const char *path, const char *head, const unsigned char *p, size_t n)
{
    FILE *f = fopen(path, "wb");
    int ok = f != NULL && fputs(head, f) >= 0 && fwrite(p, 1, n, f) == n;
    if (f != NULL && fclose(f) != 0) ok = 0;
    if (!ok) fprintf(stderr, "test_png: %s: %s\n", path, strerror(errno));
    return ok ? 0 : -1;
}

static int write_images(const char *dir)
{
    Img im[16];
    int n = make_images(im, 16), k, rc = 0;
    if (n < 0) return 1;
    for (k = 0; k < n; k++) {
        char path[4096], head[64];
        size_t len;
        unsigned char *png = encode(&im[k], 2, &len);
        snprintf(head, sizeof head, "P6\n%d %d\n255\n", im[k].w, im[k].h);
        snprintf(path, sizeof path, "%s/%s.ppm", dir, im[k].name);
        if (write_file(path, head, im[k].rgb, (size_t)im[k].w * im[k].h * 3) != 0) rc = 1;
        snprintf(path, sizeof path, "%s/%s.png", dir, im[k].name);
        if (png == NULL || write_file(path, "", png, len) != 0) rc = 1;
        free(png);
        free(im[k].rgb);
    }
    return rc;
}

/* a P6 file with maxval 255 and no comments, as tests/expected/ holds */
static int encode_file(const char *in, const char *outp, int threads)
{
    FILE *f = fopen(in, "rb");
    int w, h, rc = 1;
    unsigned char *rgb = NULL, *png = NULL;
    size_t n, len;
    if (f == NULL || fscanf(f, "P6 %d %d 255", &w, &h) != 2 || getc(f) != '\n' || w < 1 || h < 1) {
        fprintf(stderr, "test_png: %s: not a P6 file\n", in);
        goto out;
    }
    n = (size_t)w * h * 3;
    rgb = malloc(n);
    if (rgb == NULL || fread(rgb, 1, n, f) != n) {
        fprintf(stderr, "test_png: %s: truncated\n", in);
        goto out;
    }
    if (png_encode(rgb, w, h, threads, &png, &len) != 0) {
        fprintf(stderr, "test_png: %s: %s\n", in, strerror(errno));
        goto out;
    }
    rc = write_file(outp, "", png, len) != 0;
out:
    if (f != NULL) fclose(f);
    free(rgb);
    free(png);
    return rc;
}

int main(int argc, char **argv)
{
    Img im[16];
    int n, k, nblock[3] = { 0, 0, 0 };
    uint64_t seed = 12345;
    if (argc == 3 && strcmp(argv[1], "--write") == 0) return write_images(argv[2]);
    if (argc == 4 && strcmp(argv[1], "--encode") == 0) return encode_file(argv[2], argv[3], 1);
    if (argc == 6 && strcmp(argv[1], "--encode") == 0 && strcmp(argv[2], "-j") == 0)
        return encode_file(argv[4], argv[5], atoi(argv[3]));
    if (argc != 1) {
        fprintf(stderr, "usage: test_png [--write DIR | --encode [-j N] IN.ppm OUT.png]\n");
        return 2;
    }

    /* the check values of the specifications: CRC-32 of "123456789"
     * (ISO 3309 / ITU-T V.42, as in the PNG specification's sample code) and
     * the Adler-32 of "Wikipedia" (RFC 1950's algorithm; a widely
     * published example), whole and in two pieces */
    CHECK(png_crc32(0, (const unsigned char *)"123456789", 9) == 0xCBF43926u);
    CHECK(png_crc32(png_crc32(0, (const unsigned char *)"1234", 4), (const unsigned char *)"56789", 5) ==
          0xCBF43926u);
    CHECK(png_crc32(0, (const unsigned char *)"", 0) == 0);
    CHECK(png_crc32(0, (const unsigned char *)"IEND", 4) == 0xAE426082u);  /* every PNG's last 4 bytes */
    CHECK(png_adler32(1, (const unsigned char *)"Wikipedia", 9) == 0x11E60398u);
    CHECK(png_adler32(png_adler32(1, (const unsigned char *)"Wiki", 4), (const unsigned char *)"pedia", 5) ==
          0x11E60398u);
    CHECK(png_adler32(1, (const unsigned char *)"", 0) == 1);
    {
        /* n = 2^20 bytes of 0xFF, from the definition: a = 1 + 255 n and
         * b = n + 255 n (n + 1) / 2, mod 65521: a = 267386881 mod 65521 =
         * 61201, b = 140187867283456 mod 65521 = 36488 (every reduction
         * taken, so the 5552-byte runs between them are exercised) */
        size_t nb = 1u << 20;
        unsigned char *ff = malloc(nb);
        uint64_t nn = nb, a = (1 + 255 * nn) % 65521, b = (nn + 255 * (nn * (nn + 1) / 2 % 65521)) % 65521;
        CHECK(ff != NULL);
        if (ff != NULL) {
            memset(ff, 0xFF, nb);
            CHECK(a == 61201 && b == 36488);
            CHECK(png_adler32(1, ff, nb) == (uint32_t)(b << 16 | a));
            free(ff);
        }
    }

    /* bad sizes are refused, not encoded */
    {
        unsigned char px[3] = { 1, 2, 3 }, *out = (unsigned char *)px;
        size_t len = 5;
        CHECK(png_encode(px, 0, 1, 1, &out, &len) == -1 && errno == EINVAL && out == NULL && len == 0);
        CHECK(png_encode(px, 1, -1, 1, &out, &len) == -1 && errno == EINVAL);
    }

    n = make_images(im, 16);
    CHECK(n > 0);
    for (k = 0; k < n; k++) {
        size_t len, len1, zlen, raw = raw_size(im[k].w, im[k].h);
        unsigned char *png = encode(&im[k], 1, &len1), *z = NULL;
        static const int threads[] = { 2, 3, 8, 64 };
        int t, same = 1;
        CHECK(png != NULL);
        if (png == NULL) continue;
        /* the same bytes for any number of threads */
        for (t = 0; t < 4; t++) {
            unsigned char *p2 = encode(&im[k], threads[t], &len);
            if (p2 == NULL || len != len1 || memcmp(p2, png, len) != 0) same = 0;
            free(p2);
        }
        if (!same) fprintf(stderr, "test_png: %s: bytes depend on the thread count\n", im[k].name);
        CHECK(same);
        CHECK(round_trips(png, len1, &im[k], nblock));
        CHECK(parse_png(png, len1, im[k].w, im[k].h, &z, &zlen) == 0);
        if (z != NULL) {
            /* zlib header: deflate, 32 KB window, FCHECK right, no dictionary */
            CHECK(z[0] == 0x78 && (z[0] * 256 + z[1]) % 31 == 0 && (z[1] & 0x20) == 0);
            /* no growth beyond stored blocks and a small overhead: the
             * zlib header and checksum, block headers, band ends */
            CHECK(zlen <= 6 + raw + raw / 2000 + 64);
            free(z);
        }
        if (strcmp(im[k].name, "solid") == 0) {
            /* 921600 bytes of one colour: runs of 258 cost a few bits each */
            CHECK(len1 < 3000);
        } else if (strcmp(im[k].name, "far_repeat") == 0) {
            /* rows 3 to 7 repeat rows 1 to 5 at distance 32768: without
             * matches that far, all 8 rows would cost their full size */
            CHECK(len1 < raw / 2);
        } else if (strcmp(im[k].name, "noise") == 0) {
            /* incompressible: stored blocks, so little beyond the raw size */
            CHECK(len1 > raw && len1 < raw + 200);
        } else if (strcmp(im[k].name, "gradient") == 0) {
            CHECK(len1 < raw / 8);
        }
        free(png);
        free(im[k].rgb);
    }

    /* random images: sizes, and content from flat through gradients and
     * repeats to noise, so blocks of every type and all symbols occur */
    for (k = 0; k < 60; k++) {
        Img r;
        size_t len, i, nb;
        unsigned char *p1, *p3;
        int noise = (int)(xorshift(&seed) % 9), period = 1 + (int)(xorshift(&seed) % 500);
        r.name = "random";
        r.w = 1 + (int)(xorshift(&seed) % (k < 50 ? 200 : 1500));
        r.h = 1 + (int)(xorshift(&seed) % (k < 50 ? 100 : 400));
        nb = (size_t)r.w * r.h * 3;
        r.rgb = malloc(nb);
        CHECK(r.rgb != NULL);
        if (r.rgb == NULL) break;
        for (i = 0; i < nb; i++) {
            unsigned v = (unsigned)(i / 3 % (size_t)r.w + i / ((size_t)r.w * 3) * 3 + i % 3 * 70);
            if (noise > 0) v += (unsigned)(xorshift(&seed) >> (64 - noise));
            if (i % (size_t)(period * 3) < 3 && noise > 6) v = (unsigned)(xorshift(&seed) >> 56);
            r.rgb[i] = (unsigned char)(noise == 8 ? (unsigned char)(xorshift(&seed) >> 56) : v);
        }
        p1 = encode(&r, 1, &len);
        CHECK(p1 != NULL && round_trips(p1, len, &r, nblock));
        p3 = encode(&r, 3, &i);
        CHECK(p1 != NULL && p3 != NULL && i == len && memcmp(p1, p3, len) == 0);
        free(p1);
        free(p3);
        free(r.rgb);
    }
    /* all three block types were written (and read back) */
    CHECK(nblock[0] > 0 && nblock[1] > 0 && nblock[2] > 0);
    printf("blocks: %d stored, %d fixed, %d dynamic\n", nblock[0], nblock[1], nblock[2]);
    return check_summary();
}
