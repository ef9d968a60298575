/* png.h - encode an image as a PNG file in memory (SPEC §9): 8-bit RGB,
 * non-interlaced, a zlib stream of the project's own deflate. */
#ifndef PNG_H
#define PNG_H

#include <stddef.h>
#include <stdint.h>

/* Encode the W x H image RGB (3 bytes a pixel, top row first) as a complete
 * PNG file in memory, using up to THREADS threads; the bytes do not depend
 * on THREADS. Returns 0 with *OUT (malloc'd, caller frees) and *LEN, or -1
 * with errno set (ENOMEM; EINVAL for a size below 1x1) and *OUT NULL. */
int png_encode(const unsigned char *rgb, int w, int h, int threads, unsigned char **out, size_t *len);

/* CRC-32 (ISO 3309, as PNG's chunks use it) of N bytes at P, continuing
 * CRC (0 to start): png_crc32(0, "123456789", 9) is 0xCBF43926. */
uint32_t png_crc32(uint32_t crc, const unsigned char *p, size_t n);

/* Adler-32 (RFC 1950) of N bytes at P, continuing ADLER (1 to start). */
uint32_t png_adler32(uint32_t adler, const unsigned char *p, size_t n);

#endif
