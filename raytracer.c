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
/* Worker stacks hold the §7 recursion, at most TRACE_MAX_NESTING levels of
 * trace_ray and shade frames (a few hundred bytes each). */
#define WORKER_STACK ((size_t)64 << 20)

enum { EXIT_OK = 0, EXIT_FAIL = 1, EXIT_USAGE = 2 };

typedef struct Options {
    int         threads;
    const char *outdir;
    int         quiet, stats, brute;
} Options;

/* one camera's rendering, shared by its workers */
typedef struct Job {
    const Scene    *sc;
    const Grid     *g;
    const View     *view;
    unsigned char  *rgb;
    pthread_mutex_t lock;
    int             next_row, rows_done;    /* under lock */
    uint64_t        rays;                   /* under lock */
} Job;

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

static int parse_threads(const char *s, int *out)
{
    char *end;
    long v;
    if (*s < '0' || *s > '9') return -1;
    errno = 0;
    v = strtol(s, &end, 10);
    if (errno != 0 || *end != '\0' || v < 1 || v > MAX_THREADS) return -1;
    *out = (int)v;
    return 0;
}

/* The value of option ARGV[*I] if it is SHORT or LONG: "-j 4", "-j4",
 * "--threads 4", "--threads=4". Returns 1 and *val, 0 if it is another
 * option, -1 if the value is missing. */
static int option_value(int argc, char **argv, int *i, const char *shrt, const char *lng,
                        const char **val)
{
    const char *a = argv[*i];
    size_t n = strlen(lng);
    if (strcmp(a, shrt) == 0 || strcmp(a, lng) == 0) {
        if (*i + 1 >= argc) return -1;
        *val = argv[++*i];
        return 1;
    }
    if (strncmp(a, shrt, 2) == 0 && a[2] != '\0') {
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
            if (parse_threads(val, &opt->threads) != 0)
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

static void *worker(void *arg)
{
    Job *job = arg;
    const int w = job->view->width, h = job->view->height;
    uint64_t rays = 0;
    int finished = 0;                       /* a row of ours is done */
    for (;;) {
        int y;
        pthread_mutex_lock(&job->lock);
        job->rows_done += finished;
        y = job->next_row < h ? job->next_row++ : h;
        pthread_mutex_unlock(&job->lock);
        if (y >= h) break;
        finished = 1;
        trace_rows(job->sc, job->g, job->view, y, y + 1, job->rgb + (size_t)y * w * 3, &rays);
    }
    pthread_mutex_lock(&job->lock);
    job->rays += rays;
    pthread_mutex_unlock(&job->lock);
    return NULL;
}

static void show_progress(const char *path, int32_t index, int done, int total)
{
    fprintf(stderr, "\r%s camera %ld: %3d%%", path, (long)index,
            total > 0 ? (int)(100.0 * done / total) : 100);
    fflush(stderr);
}

/* Render VIEW with NTHREADS workers (rows taken one at a time); 0, or -1
 * with errno when no thread could be started. */
static int render(Job *job, int nthreads, int progress, const char *path)
{
    pthread_t tid[MAX_THREADS];
    pthread_attr_t attr;
    int k, started = 0, err = 0;
    job->next_row = 0;
    job->rows_done = 0;
    job->rays = 0;
    if (pthread_attr_init(&attr) != 0) return -1;
    pthread_attr_setstacksize(&attr, WORKER_STACK);
    for (k = 0; k < nthreads; k++) {
        err = pthread_create(&tid[k], &attr, worker, job);
        if (err != 0) break;
        started++;
    }
    pthread_attr_destroy(&attr);
    if (started == 0) {
        errno = err;
        return -1;
    }
    if (progress) {
        const struct timespec tick = {0, 100000000L};
        for (;;) {
            int done;
            pthread_mutex_lock(&job->lock);
            done = job->rows_done;
            pthread_mutex_unlock(&job->lock);
            show_progress(path, job->view->cam->index, done, job->view->height);
            if (done >= job->view->height) break;
            nanosleep(&tick, NULL);
        }
    }
    for (k = 0; k < started; k++) pthread_join(tid[k], NULL);
    if (progress) fprintf(stderr, "\r\033[K");
    return 0;
}

/* One scene file: read, build, render each camera; the exit status. */
static int run_scene(const char *path, const Options *opt)
{
    Scene sc;
    Grid g;
    Job job;
    double t0 = now(), t1, t2;
    unsigned char *rgb = NULL;
    uint32_t c;
    int status = EXIT_OK;
    int progress = !opt->quiet && isatty(STDERR_FILENO);
    if (scene_load(&sc, path, stderr, opt->quiet) != 0) return EXIT_FAIL;
    t1 = now();
    if (grid_build(&g, &sc, opt->brute) != 0) {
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
    memset(&job, 0, sizeof job);
    pthread_mutex_init(&job.lock, NULL);
    for (c = 0; c < sc.ncam && rgb != NULL; c++) {
        View view;
        char *out = output_path(path, opt->outdir, sc.cam[c].index);
        double r0, r1;
        if (out == NULL) {
            fprintf(stderr, "%s: error: out of memory\n", path);
            status = EXIT_FAIL;
            break;
        }
        if (ppm_check_dir(out) != 0) {      /* fail before the work, not after */
            fprintf(stderr, "%s: error: cannot write %s: %s\n", path, out, strerror(errno));
            status = EXIT_FAIL;
            free(out);
            continue;
        }
        view_init(&view, &sc, &sc.cam[c]);
        job.sc = &sc;
        job.g = &g;
        job.view = &view;
        job.rgb = rgb;
        r0 = now();
        if (render(&job, opt->threads, progress, path) != 0) {
            fprintf(stderr, "%s: error: cannot start threads: %s\n", path, strerror(errno));
            status = EXIT_FAIL;
            free(out);
            break;
        }
        r1 = now();
        if (ppm_write(out, sc.width, sc.height, rgb) != 0) {
            fprintf(stderr, "%s: error: cannot write %s: %s\n", path, out, strerror(errno));
            status = EXIT_FAIL;
        }
        if (opt->stats)
            fprintf(stderr, "stats: %s camera %ld: %ldx%ld rays=%llu render=%.3fs %.2f Mrays/s\n",
                    path, (long)sc.cam[c].index, (long)sc.width, (long)sc.height,
                    (unsigned long long)job.rays, r1 - r0,
                    r1 > r0 ? job.rays / (r1 - r0) * 1e-6 : 0.0);
        free(out);
    }
    pthread_mutex_destroy(&job.lock);
    mem_free(rgb);
    grid_free(&g);
    scene_free(&sc);

    return status;
}

int main(int argc, char **argv)
{
    Options opt;
    int first = parse_options(argc, argv, &opt), i, status = EXIT_OK;
    if (first < 0) return -1 - first;

    if (first >= argc) return usage_error("no scene file given%s", "");
    /* §2: a file size limit is a write error (EFBIG), not a signal */
    signal(SIGXFSZ, SIG_IGN);
    for (i = first; i < argc; i++) {
        int s = run_scene(argv[i], &opt);
        if (s > status) status = s;
    }
#ifdef GRID_COUNT
    {
        extern unsigned long long cnt_cells[2], cnt_tests[2], cnt_queries[2], cnt_steps[2], cnt_walks[2];
        int k;
        double cost = 0;
        for (k = 0; k < 2; k++) {
            fprintf(stderr, "%s: queries %llu steps/q %.2f walks/q %.2f visits/q %.2f tests/q %.2f\n", k ? "any" : "nearest",
                    cnt_queries[k], (double)cnt_steps[k] / cnt_queries[k], (double)cnt_walks[k] / cnt_queries[k],
                    (double)cnt_cells[k] / cnt_queries[k], (double)cnt_tests[k] / cnt_queries[k]);
            cost += 10.0 * cnt_steps[k] + 60.0 * cnt_walks[k] + 35.0 * cnt_tests[k] + 60.0 * cnt_queries[k];
        }
        fprintf(stderr, "cost %.3f Gcycles\n", cost * 1e-9);
    }
#endif
    return status;
}
