/* ppm.h - image files, complete or not at all: binary PPM (P6) and PNG
 * through one temporary-file-and-rename path, whose temporary files a
 * signal does not leave behind (SPEC §2, §9). */
#ifndef PPM_H
#define PPM_H

#include <stddef.h>
#include <sys/stat.h>

/* Write the W x H image RGB (3 bytes a pixel, top row first) to PATH: into a
 * temporary file ".rt-PID-K.tmp" in the same directory, then renamed over
 * PATH, with mode 0666 & ~umask. Returns 0, or -1 with errno set and no file
 * left behind (PATH untouched, the temporary removed). Any thread may call
 * it. */
int ppm_write(const char *path, int w, int h, const unsigned char *rgb);

/* The same image as a PNG file (§9, png.h's encoder on up to THREADS
 * threads, before the temporary file is made), by the same path and with
 * the same outcome as ppm_write. */
int ppm_write_png(const char *path, int w, int h, const unsigned char *rgb, int threads);

/* The directory part of PATH can take a new file: 0 with its status in
 * *DIR (the device and inode that name it), or -1 with errno. */
int ppm_check_dir(const char *path, struct stat *dir);

/* §2: from here on SIGINT, SIGTERM and SIGHUP (those not ignored when the
 * program started) remove the temporary files being written, then kill the
 * process with the signal's default action. Blocks them in the calling
 * thread and starts a thread that waits for them, so it must be called
 * before any other thread is started: threads inherit the mask. Returns 0,
 * or -1 with errno (no thread could be started; nothing changed). */
int ppm_signals_start(void);

/* Stop that thread and restore the signal mask (a signal that came in the
 * meantime then acts). Safe without ppm_signals_start. */
void ppm_signals_stop(void);

#endif
