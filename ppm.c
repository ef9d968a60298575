/* ppm.c - image files (PPM, PNG) through a temporary file and rename, and
 * the thread that removes the temporary files when a signal ends the
 * program (SPEC §2, §9). */
#define _POSIX_C_SOURCE 200809L
#include "ppm.h"
#include "png.h"

#include <errno.h>
#include <fcntl.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

/* A temporary file being written: its name and the image's, both relative
 * to the directory AT, on the list the signal thread empties. */
typedef struct Pending {
    int             at;         /* the directory's descriptor, or AT_FDCWD */
    char           *tmp;        /* malloc'd */
    const char     *final;      /* points into the caller's path */
    struct Pending *prev, *next;
} Pending;

/* §2 makes this state process-wide: a signal may reach any thread, and the
 * signal thread must then find every temporary file in flight. A writer
 * holds pending_lock while it creates, renames or removes its temporary
 * file, so the list always names exactly the files that exist. */
static pthread_mutex_t pending_lock = PTHREAD_MUTEX_INITIALIZER;
static Pending *pending;                /* under pending_lock */
static int sig_stopping;                /* under pending_lock */
/* set by ppm_signals_start before the thread starts, read-only while it runs */
static sigset_t sig_caught, sig_old_mask;
static pthread_t sig_thread;
static int sig_running;

/* Long enough for ".rt-PID-K.tmp" with any PID and K, so a temporary name
 * fits wherever the image's name fits (NAME_MAX is at least 14, POSIX). */
#define TMP_NAME_MAX 48

static void link_pending(Pending *p)
{
    p->prev = NULL;
    p->next = pending;
    if (pending != NULL) pending->prev = p;
    pending = p;
}

static void unlink_pending(Pending *p)
{
    if (p->prev != NULL) p->prev->next = p->next;
    else pending = p->next;
    if (p->next != NULL) p->next->prev = p->prev;
}

#ifdef PPM_TEST_HOOKS
/* Test build only (tests/raytracer_hooks): with RAYTRACER_TEST_HOLD=FILE,
 * the writer that creates FILE first writes its process ID into it once its
 * temporary file exists, then waits there up to 20 s, so that a test can
 * send a signal inside that window and know it did. */
static void test_hold(void)
{
    const struct timespec tick = {0, 10000000L};
    const char *marker = getenv("RAYTRACER_TEST_HOLD");
    char buf[32];
    int fd, n, k;
    if (marker == NULL) return;
    fd = open(marker, O_WRONLY | O_CREAT | O_EXCL, 0666);
    if (fd < 0) return;
    n = snprintf(buf, sizeof buf, "%ld\n", (long)getpid());
    n = (int)write(fd, buf, (size_t)n);
    (void)n;
    close(fd);
    for (k = 0; k < 2000; k++) nanosleep(&tick, NULL);
}
#else
static void test_hold(void) {}
#endif

/* Create a temporary file ".rt-PID-K.tmp" beside PATH = "DIR/NAME", K the
 * first number from 0 whose name is free (O_EXCL: never an existing file or
 * a symlink), so the kernel applies the umask to mode 0666 as for any new
 * file (§2). The short name fits wherever NAME fits; the directory is opened
 * and the names taken relative to it, so the temporary's path is no longer
 * than the image's (where the directory cannot be read, the full paths do).
 * Fills *P, listed as pending, and returns the descriptor, or -1 with errno. */
static int create_temp(const char *path, Pending *p)
{
    const char *slash = strrchr(path, '/');
    size_t dirlen = slash ? (size_t)(slash - path) + 1 : 0, off;
    char *t = malloc(dirlen + TMP_NAME_MAX);
    int k, fd = -1, saved;
    if (t == NULL) {
        errno = ENOMEM;
        return -1;
    }
    memcpy(t, path, dirlen);
    t[dirlen] = '\0';
    p->at = open(dirlen > 0 ? t : ".", O_RDONLY | O_DIRECTORY);
    if (p->at >= 0) {
        off = 0;
        p->final = path + dirlen;
    } else if (errno == EACCES) {       /* a directory we may write, not list */
        p->at = AT_FDCWD;
        off = dirlen;
        p->final = path;
    } else {
        goto fail;
    }
    p->tmp = t;
    for (k = 0; k < 1000; k++) {
        snprintf(t + off, TMP_NAME_MAX, ".rt-%ld-%d.tmp", (long)getpid(), k);
        pthread_mutex_lock(&pending_lock);
        fd = openat(p->at, t, O_WRONLY | O_CREAT | O_EXCL, 0666);
        if (fd >= 0) link_pending(p);
        pthread_mutex_unlock(&pending_lock);
        if (fd >= 0) return fd;
        if (errno != EEXIST) break;
    }
fail:
    saved = errno;
    if (p->at >= 0) close(p->at);
    free(t);
    errno = saved;
    return -1;
}

/* Rename P's temporary file over the image (KEEP) or remove it; either way
 * it leaves the list. Returns 0, or -1 with errno (the temporary then
 * removed; without KEEP, errno as it was). */
static int finish_temp(Pending *p, int keep)
{
    int rc = keep ? 0 : -1, saved = errno;
    pthread_mutex_lock(&pending_lock);
    if (keep) {
        rc = renameat(p->at, p->tmp, p->at, p->final);
        saved = errno;
    }
    if (rc != 0) unlinkat(p->at, p->tmp, 0);
    unlink_pending(p);
    pthread_mutex_unlock(&pending_lock);
    if (p->at != AT_FDCWD) close(p->at);
    free(p->tmp);
    errno = saved;
    return rc;
}

static int write_all(int fd, const unsigned char *b, size_t n)
{
    while (n > 0) {
        ssize_t w = write(fd, b, n < ((size_t)1 << 30) ? n : (size_t)1 << 30);
        if (w < 0 && errno == EINTR) continue;
        if (w < 0) return -1;
        b += w;
        n -= (size_t)w;
    }
    return 0;
}

/* HEAD then BODY as the file PATH, complete or not at all. */
static int write_file(const char *path, const unsigned char *head, size_t nhead,
                      const unsigned char *body, size_t nbody)
{
    Pending p;
    int fd = create_temp(path, &p), saved;
    if (fd < 0) return -1;
    test_hold();
    if (write_all(fd, head, nhead) != 0 || write_all(fd, body, nbody) != 0) {
        saved = errno;
        close(fd);
        errno = saved;
        return finish_temp(&p, 0);
    }
    return finish_temp(&p, close(fd) == 0);
}

int ppm_write(const char *path, int w, int h, const unsigned char *rgb)
{
    char head[64];
    int n = snprintf(head, sizeof head, "P6\n%d %d\n255\n", w, h);
    return write_file(path, (const unsigned char *)head, (size_t)n, rgb,
                      (size_t)w * (size_t)h * 3);
}

int ppm_write_png(const char *path, int w, int h, const unsigned char *rgb, int threads)
{
    unsigned char *png;
    size_t len;
    int rc, saved;
    if (png_encode(rgb, w, h, threads, &png, &len) != 0) return -1;
    rc = write_file(path, NULL, 0, png, len);
    saved = errno;
    free(png);
    errno = saved;
    return rc;
}

int ppm_check_dir(const char *path, struct stat *st)
{
    const char *slash = strrchr(path, '/');
    size_t n = slash == NULL ? 0 : slash == path ? 1 : (size_t)(slash - path);
    char *dir = malloc(n + 2);
    int rc;
    if (dir == NULL) {
        errno = ENOMEM;
        return -1;
    }
    if (n == 0) {
        strcpy(dir, ".");
    } else {
        memcpy(dir, path, n);
        dir[n] = '\0';
    }
    rc = stat(dir, st);
    if (rc == 0 && !S_ISDIR(st->st_mode)) {
        errno = ENOTDIR;
        rc = -1;
    }
    if (rc == 0) rc = access(dir, W_OK | X_OK);
    free(dir);
    return rc;
}

/* Wait for a signal of sig_caught; remove the temporary files in flight and
 * die of it (§2), or end when ppm_signals_stop sends its own. SIGPIPE is
 * not among them: it can only come from writing stdout or stderr when
 * they are a pipe nobody reads, never while a temporary file is open, so
 * its default action leaves nothing behind. */
static void *signal_thread(void *arg)
{
    siginfo_t info;
    sigset_t one;
    struct sigaction dfl;
    Pending *p;
    int s;
    (void)arg;
    for (;;) {
        s = sigwaitinfo(&sig_caught, &info);
        if (s < 0) continue;                    /* EINTR */
        pthread_mutex_lock(&pending_lock);
        if (sig_stopping && info.si_pid == getpid()) {
            pthread_mutex_unlock(&pending_lock);
            return NULL;
        }
        break;
    }
    /* The lock stays held: no temporary file is created or renamed after
     * this. unlinkat is safe with the other threads running on. */
    for (p = pending; p != NULL; p = p->next) unlinkat(p->at, p->tmp, 0);
    memset(&dfl, 0, sizeof dfl);
    dfl.sa_handler = SIG_DFL;
    sigemptyset(&dfl.sa_mask);
    sigaction(s, &dfl, NULL);
    sigemptyset(&one);
    sigaddset(&one, s);
    raise(s);                                   /* pending on this thread */
    pthread_sigmask(SIG_UNBLOCK, &one, NULL);   /* the default action: death */
    _exit(128 + s);                             /* not reached */
}

int ppm_signals_start(void)
{
    static const int sigs[] = {SIGHUP, SIGINT, SIGTERM};
    pthread_attr_t attr;
    size_t k;
    int err, any = 0;
    if (sig_running) return 0;
    sigemptyset(&sig_caught);
    for (k = 0; k < sizeof sigs / sizeof sigs[0]; k++) {
        struct sigaction sa;
        /* one ignored at the start (nohup, a shell's background job) stays so */
        if (sigaction(sigs[k], NULL, &sa) == 0 && sa.sa_handler != SIG_IGN) {
            sigaddset(&sig_caught, sigs[k]);
            any = 1;
        }
    }
    if (!any) return 0;
    if ((err = pthread_attr_init(&attr)) != 0) goto out;
    pthread_attr_setstacksize(&attr, (size_t)256 << 10);
    err = pthread_sigmask(SIG_BLOCK, &sig_caught, &sig_old_mask);
    if (err == 0) {
        err = pthread_create(&sig_thread, &attr, signal_thread, NULL);
        if (err != 0) pthread_sigmask(SIG_SETMASK, &sig_old_mask, NULL);
    }
    pthread_attr_destroy(&attr);
out:
    if (err != 0) {
        errno = err;
        return -1;
    }
    sig_running = 1;
    return 0;
}

void ppm_signals_stop(void)
{
    int s;
    if (!sig_running) return;
    pthread_mutex_lock(&pending_lock);
    sig_stopping = 1;
    pthread_mutex_unlock(&pending_lock);
    for (s = 1; !sigismember(&sig_caught, s); s++) {}
    pthread_kill(sig_thread, s);
    pthread_join(sig_thread, NULL);
    sig_running = 0;
    sig_stopping = 0;
    pthread_sigmask(SIG_SETMASK, &sig_old_mask, NULL);
}
