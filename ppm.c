/* ppm.c - binary PPM output through a temporary file and rename (SPEC §2). */
#define _POSIX_C_SOURCE 200809L
#include "ppm.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

/* Create "DIR/.NAME.PID-K.tmp" beside PATH = "DIR/NAME" with O_EXCL, so the
 * kernel applies the umask to mode 0666 as for any new file (§2). Returns the
 * descriptor and the name in *TMP (malloc'd), or -1 with errno. */
static int create_temp(const char *path, char **tmp)
{
    const char *slash = strrchr(path, '/');
    size_t dirlen = slash ? (size_t)(slash - path) + 1 : 0;
    size_t n = strlen(path) + 48;
    char *t = malloc(n);
    int k, fd = -1;
    *tmp = NULL;
    if (t == NULL) {
        errno = ENOMEM;
        return -1;
    }
    memcpy(t, path, dirlen);
    for (k = 0; k < 1000; k++) {
        snprintf(t + dirlen, n - dirlen, ".%s.%ld-%d.tmp", path + dirlen, (long)getpid(), k);
        fd = open(t, O_WRONLY | O_CREAT | O_EXCL, 0666);
        if (fd >= 0 || errno != EEXIST) break;
    }
    if (fd < 0) {
        int saved = errno;
        free(t);
        errno = saved;
        return -1;
    }
    *tmp = t;
    return fd;
}

int ppm_write(const char *path, int w, int h, const unsigned char *rgb)
{
    char *tmp;
    FILE *f;
    int fd, saved;
    size_t n = (size_t)w * (size_t)h * 3;
    fd = create_temp(path, &tmp);
    if (fd < 0) return -1;
    f = fdopen(fd, "wb");
    if (f == NULL) {
        saved = errno;
        close(fd);
        goto fail;
    }
    if (fprintf(f, "P6\n%d %d\n255\n", w, h) < 0 ||
        (n > 0 && fwrite(rgb, 1, n, f) != n) || fflush(f) != 0) {
        saved = errno;
        fclose(f);
        goto fail;
    }
    if (fclose(f) != 0 || rename(tmp, path) != 0) {
        saved = errno;
        goto fail;
    }
    free(tmp);
    return 0;
fail:
    unlink(tmp);
    free(tmp);
    errno = saved;
    return -1;
}

int ppm_check_dir(const char *path)
{
    const char *slash = strrchr(path, '/');
    char *dir;
    struct stat st;
    int rc;
    if (slash == NULL) return access(".", W_OK | X_OK);
    if (slash == path) return access("/", W_OK | X_OK);
    dir = malloc((size_t)(slash - path) + 1);
    if (dir == NULL) {
        errno = ENOMEM;
        return -1;
    }
    memcpy(dir, path, (size_t)(slash - path));
    dir[slash - path] = '\0';
    rc = stat(dir, &st);
    if (rc == 0 && !S_ISDIR(st.st_mode)) {
        errno = ENOTDIR;
        rc = -1;
    }
    if (rc == 0) rc = access(dir, W_OK | X_OK);
    free(dir);
    return rc;
}
