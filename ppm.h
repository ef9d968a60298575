/* ppm.h - write one binary PPM (P6) image, complete or not at all (SPEC §2). */
#ifndef PPM_H
#define PPM_H

#include <stddef.h>

/* Write the W x H image RGB (3 bytes a pixel, top row first) to PATH: into a
 * temporary file in the same directory, then renamed over PATH, with mode
 * 0666 & ~umask. Returns 0, or -1 with errno set and no file left behind
 * (PATH untouched, the temporary removed). */
int ppm_write(const char *path, int w, int h, const unsigned char *rgb);

/* The directory part of PATH can take a new file: 0, or -1 with errno. */
int ppm_check_dir(const char *path);

#endif
