/* raytracer.c - the command line: options, output paths, threads, progress,
 * --stats and the loop over scenes and cameras (SPEC §1, §2). */
#define _POSIX_C_SOURCE 200809L
#include <errno.h>
#include <limits.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "grid.h"
#include "mem.h"
#include "ppm.h"
#include "scene.h"
#include "trace.h"

#define RAYTRACER_VERSION "1.0"
#define MAX_THREADS 1024
/* Worker stacks hold the §7 recursion: at most TRACE_MAX_NESTING levels of
 * trace_ray and shade, under 800 bytes a level with gcc -O2 (-fstack-usage),
 * so 16 MB at the deepest; twice that for other compilers and flags. */
#define WORKER_STACK ((size_t)32 << 20)

enum { EXIT_OK = 0, EXIT_FAIL = 1, EXIT_USAGE = 2 };

typedef struct Options {
    int         threads;
    const char *outdir;
    int         quiet, stats, brute;
    int         spp;                    /* §9 samples per pixel */
} Options;

/* The worker threads, started once and given one camera after another. */
typedef struct Pool {
    pthread_mutex_t lock;
    pthread_cond_t  wake, idle;
    pthread_t       tid[MAX_THREADS];
    int             nthreads;
    /* the current camera, under lock */
    const Scene    *sc;
    const Grid     *g;
    const View     *view;
    unsigned char  *rgb;
    int             next_row, rows_done;
    int             busy;                   /* workers not done with it */
    unsigned long   job;                    /* counts the cameras given */
    uint64_t        rays;
    int             quit;
} Pool;

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + ts.tv_nsec * 1e-9;
}

static void usage(FILE *f)
{
    fputs("usage: raytracer [options] SCENE...\n"
          "Render every camera of each scene file to <scene>_<index>.ppm.\n"
          "\n"
          "  -j N, --threads N      worker threads, 1 to 1024 (default: online CPUs)\n"
          "  -o DIR, --output-dir DIR\n"
          "                         write the images into DIR instead of beside the scene\n"
          "  -q, --quiet            print nothing but errors\n"
          "      --stats            timing lines on stderr\n"
          "      --spp N            N samples per pixel on a sqrt(N) x sqrt(N) grid, N a\n"
          "                         perfect square 1 to 256 (default 1)\n"
          "  -h, --help             this help\n"
          "      --version          the version\n"
          "  --                     end of options\n"
          "\n"
          "Exit status: 0 all images written, 1 a scene or image failed, 2 usage error.\n",
          f);
}

static int usage_error(const char *fmt, const char *arg)
{
    fputs("raytracer: error: ", stderr);
    fprintf(stderr, fmt, arg);
    fputs("\nTry 'raytracer --help'.\n", stderr);
    return EXIT_USAGE;
}

/* a count from 1 to MAX, decimal digits only (no sign, no blank) */
static int parse_count(const char *s, long max, int *out)
{
    char *end;
    long v;
    if (*s < '0' || *s > '9') return -1;
    errno = 0;
    v = strtol(s, &end, 10);
    if (errno != 0 || *end != '\0' || v < 1 || v > max) return -1;
    *out = (int)v;
    return 0;
}

/* The value of option ARGV[*I] if it is SHORT (NULL: none) or LONG: "-j 4",
 * "-j4", "--threads 4", "--threads=4". Returns 1 and *val, 0 if it is
 * another option, -1 if the value is missing. */
static int option_value(int argc, char **argv, int *i, const char *shrt, const char *lng,
                        const char **val)
{
    const char *a = argv[*i];
    size_t n = strlen(lng);
    if ((shrt != NULL && strcmp(a, shrt) == 0) || strcmp(a, lng) == 0) {
        if (*i + 1 >= argc) return -1;
        *val = argv[++*i];
        return 1;
    }
    if (shrt != NULL && strncmp(a, shrt, 2) == 0 && a[2] != '\0') {
        *val = a + 2;
        return 1;
    }
    if (strncmp(a, lng, n) == 0 && a[n] == '=') {
        *val = a + n + 1;
        return 1;
    }
    return 0;
}

/* Options up to the first scene path; returns the index of that path, or
 * -1 - exit status when the program is to stop. */
static int parse_options(int argc, char **argv, Options *opt)
{
    int i;
    long ncpu = sysconf(_SC_NPROCESSORS_ONLN);
    memset(opt, 0, sizeof *opt);
    opt->threads = ncpu < 1 ? 1 : ncpu > MAX_THREADS ? MAX_THREADS : (int)ncpu;
    opt->spp = 1;
    for (i = 1; i < argc; i++) {
        const char *a = argv[i], *val;
        int r;
        if (strcmp(a, "--") == 0) return i + 1;
        if (a[0] != '-' || a[1] == '\0') return i;       /* "-" is a path */
        if (strcmp(a, "-h") == 0 || strcmp(a, "--help") == 0) {
            usage(stdout);
            return -1 - EXIT_OK;
        }
        if (strcmp(a, "--version") == 0) {
            printf("raytracer %s\n", RAYTRACER_VERSION);
            return -1 - EXIT_OK;
        }
        if (strcmp(a, "-q") == 0 || strcmp(a, "--quiet") == 0) {
            opt->quiet = 1;
            continue;
        }
        if (strcmp(a, "--stats") == 0) {
            opt->stats = 1;
            continue;
        }
        if (strcmp(a, "--brute-force") == 0) {       /* testing aid: no grid */
            opt->brute = 1;
            continue;
        }
        r = option_value(argc, argv, &i, "-j", "--threads", &val);
        if (r < 0) return -1 - usage_error("option '%s' needs a thread count", a);
        if (r > 0) {
            if (parse_count(val, MAX_THREADS, &opt->threads) != 0)
                return -1 - usage_error("bad thread count '%s' (1 to 1024)", val);
            continue;
        }
        r = option_value(argc, argv, &i, "-o", "--output-dir", &val);
        if (r < 0) return -1 - usage_error("option '%s' needs a directory", a);
        if (r > 0) {
            if (*val == '\0') return -1 - usage_error("empty output directory%s", "");
            opt->outdir = val;
            continue;
        }
        r = option_value(argc, argv, &i, NULL, "--spp", &val);
        if (r < 0) return -1 - usage_error("option '%s' needs a sample count", a);
        if (r > 0) {
            if (parse_count(val, TRACE_MAX_SPP, &opt->spp) != 0 || trace_spp_side(opt->spp) == 0)
                return -1 - usage_error("bad --spp sample count '%s' (a perfect square, 1 to 256)", val);
            continue;
        }
        return -1 - usage_error("unknown option '%s'", a);
    }
    return i;
}

/* §2: <stem>_<index>.ppm, the stem being the scene path without the
 * extension of its basename (a leading dot is no extension); with DIR, the
 * stem's basename inside DIR. NULL when out of memory. */
static char *output_path(const char *scene, const char *dir, int32_t index)
{
    const char *base = strrchr(scene, '/'), *dot;
    size_t stem_len, n;
    char *out;
    base = base ? base + 1 : scene;
    dot = strrchr(base, '.');
    stem_len = dot && dot != base ? (size_t)(dot - scene) : strlen(scene);
    if (dir != NULL) {
        size_t dl = strlen(dir), bl = stem_len - (size_t)(base - scene);
        n = dl + 1 + bl + 16;
        out = malloc(n);
        if (out == NULL) return NULL;
        snprintf(out, n, "%s%s%.*s_%ld.ppm", dir, dl > 0 && dir[dl - 1] == '/' ? "" : "/",
                 (int)bl, base, (long)index);
    } else {
        n = stem_len + 16;
        out = malloc(n);
        if (out == NULL) return NULL;
        snprintf(out, n, "%.*s_%ld.ppm", (int)stem_len, scene, (long)index);
    }
    return out;
}

/* Rows are taken TRACE_BAND at a time under the lock (§8), so the threads stay
 * busy however uneven the rows; each row is a pure function of the scene,
 * so the image does not depend on which thread renders it. */
static void *worker(void *arg)
{
    Pool *pl = arg;
    unsigned long seen = 0;
    pthread_mutex_lock(&pl->lock);
    for (;;) {
        uint64_t rays = 0;
        while (!pl->quit && pl->job == seen) pthread_cond_wait(&pl->wake, &pl->lock);
        if (pl->quit) break;
        seen = pl->job;
        while (pl->next_row < pl->view->height) {
            int y = pl->next_row, n = pl->view->height - y < TRACE_BAND ? pl->view->height - y : TRACE_BAND;
            pl->next_row += n;
            pthread_mutex_unlock(&pl->lock);
            trace_rows(pl->sc, pl->g, pl->view, y, y + n,
                       pl->rgb + (size_t)y * pl->view->width * 3, &rays);
            pthread_mutex_lock(&pl->lock);
            pl->rows_done += n;
        }
        pl->rays += rays;
        if (--pl->busy == 0) pthread_cond_signal(&pl->idle);
    }
    pthread_mutex_unlock(&pl->lock);
    return NULL;
}

/* Start up to N workers; 0, or -1 with errno when none could be. */
static int pool_start(Pool *pl, int n)
{
    pthread_attr_t attr;
    int k, err = 0;
    memset(pl, 0, sizeof *pl);
    if ((err = pthread_attr_init(&attr)) != 0) goto none;
    pthread_attr_setstacksize(&attr, WORKER_STACK);
    if ((err = pthread_mutex_init(&pl->lock, NULL)) != 0) goto attr;
    if ((err = pthread_cond_init(&pl->wake, NULL)) != 0) goto lock;
    if ((err = pthread_cond_init(&pl->idle, NULL)) != 0) goto wake;
    for (k = 0; k < n; k++) {
        err = pthread_create(&pl->tid[k], &attr, worker, pl);
        if (err != 0) break;                /* fewer threads will do */
        pl->nthreads++;
    }
    if (pl->nthreads > 0) {
        pthread_attr_destroy(&attr);
        return 0;
    }
    pthread_cond_destroy(&pl->idle);        /* none started: undo it all */
wake:
    pthread_cond_destroy(&pl->wake);
lock:
    pthread_mutex_destroy(&pl->lock);
attr:
    pthread_attr_destroy(&attr);
none:
    errno = err;
    return -1;
}

static void pool_stop(Pool *pl)
{
    int k;
    pthread_mutex_lock(&pl->lock);
    pl->quit = 1;
    pthread_cond_broadcast(&pl->wake);
    pthread_mutex_unlock(&pl->lock);
    for (k = 0; k < pl->nthreads; k++) pthread_join(pl->tid[k], NULL);
    pthread_cond_destroy(&pl->wake);
    pthread_cond_destroy(&pl->idle);
    pthread_mutex_destroy(&pl->lock);
}

static void show_progress(const char *path, int32_t index, int done, int total)
{
    fprintf(stderr, "\r%s camera %ld: %3d%%", path, (long)index,
            total > 0 ? (int)(100.0 * done / total) : 100);
    fflush(stderr);
}

/* Render VIEW into RGB with the pool; returns the rays traced. */
static uint64_t render(Pool *pl, const Scene *sc, const Grid *g, const View *view,
                       unsigned char *rgb, int progress, const char *path)
{
    const struct timespec tick = {0, 100000000L};
    uint64_t rays;
    pthread_mutex_lock(&pl->lock);
    pl->sc = sc;
    pl->g = g;
    pl->view = view;
    pl->rgb = rgb;
    pl->next_row = 0;
    pl->rows_done = 0;
    pl->rays = 0;
    pl->busy = pl->nthreads;
    pl->job++;
    pthread_cond_broadcast(&pl->wake);
    while (pl->busy > 0) {
        if (progress) {
            int done = pl->rows_done;
            pthread_mutex_unlock(&pl->lock);
            show_progress(path, view->cam->index, done, view->height);
            nanosleep(&tick, NULL);
            pthread_mutex_lock(&pl->lock);
        } else {
            pthread_cond_wait(&pl->idle, &pl->lock);
        }
    }
    rays = pl->rays;
    pthread_mutex_unlock(&pl->lock);
    if (progress) fprintf(stderr, "\r\033[K");
    return rays;
}

/* One scene file: read, build, render each camera; the exit status. */
static int run_scene(const char *path, const Options *opt, Pool *pool, int *pool_up)
{
    Scene sc;
    Grid g;
    double t0 = now(), t1, t2;
    unsigned char *rgb = NULL;
    uint32_t c;
    int status = EXIT_OK;
    int progress = !opt->quiet && isatty(STDERR_FILENO);
    if (scene_load(&sc, path, stderr, opt->quiet, opt->threads) != 0) return EXIT_FAIL;
    t1 = now();
    if (grid_build(&g, &sc, opt->brute, opt->threads) != 0) {
        fprintf(stderr, "%s: error: cannot build the grid: %s\n", path, strerror(errno));
        scene_free(&sc);
        return EXIT_FAIL;
    }
    t2 = now();
    if (opt->stats)
        fprintf(stderr, "stats: %s: parse=%.3fs build=%.3fs primitives=%lu cells=%lu refs=%lu subgrids=%lu\n",
                path, t1 - t0, t2 - t1, (unsigned long)sc.nsph + sc.ntri, (unsigned long)g.ncells,
                (unsigned long)g.nrefs, (unsigned long)g.nsub);
    if (sc.ncam > 0) {
        rgb = mem_alloc((size_t)sc.width * (size_t)sc.height * 3);
        if (rgb == NULL) {
            fprintf(stderr, "%s: error: out of memory for a %ldx%ld image\n", path,
                    (long)sc.width, (long)sc.height);
            status = EXIT_FAIL;
        }
    }
    if (sc.ncam > 0 && rgb != NULL && !*pool_up) {
        if (pool_start(pool, opt->threads) != 0) {
            fprintf(stderr, "%s: error: cannot start threads: %s\n", path, strerror(errno));
            status = EXIT_FAIL;
            mem_free(rgb);
            rgb = NULL;
        } else {
            *pool_up = 1;
        }
    }
    for (c = 0; c < sc.ncam && rgb != NULL; c++) {
        View view;
        char *out = output_path(path, opt->outdir, sc.cam[c].index);
        double r0, r1;
        uint64_t rays;
        if (out == NULL) {
            fprintf(stderr, "%s: error: out of memory\n", path);
            status = EXIT_FAIL;
            break;
        }
        /* fail before the work, not after: the directory is the same for all */
        if (c == 0 && ppm_check_dir(out) != 0) {
            fprintf(stderr, "%s: error: cannot write %s: %s\n", path, out, strerror(errno));
            status = EXIT_FAIL;
            free(out);
            break;
        }
        view_init(&view, &sc, &sc.cam[c], opt->spp);
        r0 = now();
        rays = render(pool, &sc, &g, &view, rgb, progress, path);
        r1 = now();
        if (ppm_write(out, sc.width, sc.height, rgb) != 0) {
            fprintf(stderr, "%s: error: cannot write %s: %s\n", path, out, strerror(errno));
            status = EXIT_FAIL;
        }
        if (opt->stats)
            fprintf(stderr, "stats: %s camera %ld: %ldx%ld rays=%llu render=%.3fs %.2f Mrays/s\n",
                    path, (long)sc.cam[c].index, (long)sc.width, (long)sc.height,
                    (unsigned long long)rays, r1 - r0, r1 > r0 ? rays / (r1 - r0) * 1e-6 : 0.0);
        free(out);
    }
    mem_free(rgb);
    grid_free(&g);
    scene_free(&sc);

    return status;
}

int main(int argc, char **argv)
{
    Options opt;
    Pool pool;
    int first = parse_options(argc, argv, &opt), i, status = EXIT_OK, pool_up = 0;
    if (first < 0) return -1 - first;

    if (first >= argc) return usage_error("no scene file given%s", "");
    /* §2: a file size limit is a write error (EFBIG), not a signal */
    signal(SIGXFSZ, SIG_IGN);
    for (i = first; i < argc; i++) {
        int s = run_scene(argv[i], &opt, &pool, &pool_up);
        if (s > status) status = s;
    }
    if (pool_up) pool_stop(&pool);
    return status;
}
