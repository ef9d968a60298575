/* raytracer.c - the command line: options, output paths, threads, progress,
 * --stats and the loop over scenes and cameras (SPEC §1, §2). */
#define _POSIX_C_SOURCE 200809L
#include <errno.h>
#include <limits.h>
#include <pthread.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "diag.h"
#include "grid.h"
#include "mem.h"
#include "ppm.h"
#include "scene.h"
#include "trace.h"

#define RAYTRACER_VERSION "1.0"
#define MAX_THREADS 1024
/* Worker stacks hold the §7 recursion: at most TRACE_MAX_NESTING levels of
 * trace_ray and shade, 848 bytes a level with gcc 12 -O2 (-fstack-usage:
 * 336 and 512), so 17 MB at the deepest; about twice that for other
 * compilers and flags. */
#define WORKER_STACK ((size_t)32 << 20)

enum { EXIT_OK = 0, EXIT_FAIL = 1, EXIT_USAGE = 2 };

/* §9 --format: the image files of each camera, in this order */
enum { FORMAT_PPM = 1, FORMAT_PNG = 2 };
static const struct {
    int         bit;
    const char *name, *ext;
} formats[] = {{FORMAT_PPM, "ppm", ".ppm"}, {FORMAT_PNG, "png", ".png"}};
#define NFORMATS 2

/* An item of --camera's LIST: the indices LO to HI; RANGE if written A:B. */
typedef struct CamItem {
    int32_t lo, hi;
    int     range;
} CamItem;

typedef struct Options {
    int         threads;
    const char *outdir;
    int         quiet, stats, brute;
    int         formats;                /* FORMAT_ bits, at least one */
    CamItem    *cam_items;              /* --camera as given; NULL: every camera */
    size_t      ncam_items;
    CamItem    *cam_set;                /* the same sorted, overlaps merged */
    size_t      ncam_set;
    int         spp;                    /* §9 samples per pixel */
} Options;

/* §2: an image this call has written, by its directory's device and inode
 * and its file name (PATH + BASE), and the scene it is an image of. */
typedef struct Written {
    dev_t       dev;
    ino_t       ino;
    char       *path;                   /* malloc'd; NULL: a free slot */
    size_t      base;
    const char *scene;
} Written;

/* Open addressing, linear probing, at most half full. */
typedef struct WrittenSet {
    Written *slot;
    size_t   cap, n;
} WrittenSet;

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
          "Render every camera of each scene file to <scene>_<index>.ppm (or .png).\n"
          "\n"
          "  -j N, --threads N      worker threads, 1 to 1024 (default: online CPUs)\n"
          "  -o DIR, --output-dir DIR\n"
          "                         write the images into DIR instead of beside the scene\n"
          "  -q, --quiet            print nothing but errors\n"
          "      --stats            timing lines on stderr\n"
          "      --format LIST      the image files: ppm, png or ppm,png (default: ppm)\n"
          "      --png              the same as --format png\n"
          "      --camera LIST      only the cameras of LIST: indices and ranges A:B,\n"
          "                         comma-separated (--camera 0,3,10:12; --camera=-4)\n"
          "      --spp N            N samples per pixel on a sqrt(N) x sqrt(N) grid, N a\n"
          "                         perfect square 1 to 256 (default 1)\n"
          "  -h, --help             this help\n"
          "      --version          the version\n"
          "  --                     end of options\n"
          "\n"
          "Exit status: 0 all images written, 1 a scene or image failed, 2 usage error.\n",
          f);
}

static int usage_error(const char *fmt, ...)
{
    va_list ap;
    fputs("raytracer: error: ", stderr);
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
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

/* §9 --camera: a number of LIST at *P, an optional sign and decimal
 * digits; 0 and *P past it, -1 if there is none, -2 if it does not fit 32
 * bits. */
static int parse_index(const char **p, int32_t *v)
{
    const char *s = *p;
    int neg = 0, ndig = 0;
    int64_t x = 0;
    if (*s == '+' || *s == '-') neg = *s++ == '-';
    for (; *s >= '0' && *s <= '9'; s++, ndig++)
        if (x <= (int64_t)1 << 32) x = x * 10 + (*s - '0');     /* stays out of range */
    if (ndig == 0) return -1;
    if (neg) x = -x;
    if (x < INT32_MIN || x > INT32_MAX) return -2;
    *v = (int32_t)x;
    *p = s;
    return 0;
}

static int by_lo(const void *a, const void *b)
{
    const CamItem *x = a, *y = b;
    return x->lo < y->lo ? -1 : x->lo > y->lo;
}

/* §9 --camera LIST into opt->cam_items and, sorted and merged, cam_set.
 * Returns 0, or the exit status after a message (a malformed LIST is a
 * usage error). */
static int parse_cameras(const char *list, Options *opt)
{
    size_t n = 1, k, m;
    const char *p = list, *item;
    CamItem *it, *set;
    if (*list == '\0') return usage_error("--camera: an empty list");
    for (item = list; *item != '\0'; item++) n += *item == ',';
    it = malloc(n * sizeof *it);
    set = malloc(n * sizeof *set);
    if (it == NULL || set == NULL) {
        free(it);
        free(set);
        fputs("raytracer: error: out of memory\n", stderr);
        return EXIT_FAIL;
    }
    for (k = 0; k < n; k++) {
        int r;
        item = p;
        r = parse_index(&p, &it[k].lo);
        it[k].hi = it[k].lo;
        it[k].range = r == 0 && *p == ':';
        if (it[k].range) {
            p++;
            r = parse_index(&p, &it[k].hi);
        }
        if (r == 0 && *p != ',' && *p != '\0') r = -1;
        if (r == 0 && it[k].lo > it[k].hi) r = -3;
        if (r != 0) {
            size_t len = strcspn(item, ",");
            free(it);
            free(set);
            if (len == 0) return usage_error("--camera '%s': an empty item", list);
            if (r == -2) return usage_error("--camera '%s': '%.*s' is out of the 32-bit range",
                                            list, (int)len, item);
            if (r == -3) return usage_error("--camera '%s': the range '%.*s' ends before it starts",
                                            list, (int)len, item);
            return usage_error("--camera '%s': expected an index or a range A:B, found '%.*s'",
                               list, (int)len, item);
        }
        p++;                                    /* past ',' or the end */
    }
    memcpy(set, it, n * sizeof *it);
    qsort(set, n, sizeof *set, by_lo);
    for (m = 0, k = 1; k < n; k++) {            /* merge overlapping or adjacent */
        if ((int64_t)set[k].lo <= (int64_t)set[m].hi + 1) {
            if (set[k].hi > set[m].hi) set[m].hi = set[k].hi;
        } else {
            set[++m] = set[k];
        }
    }
    free(opt->cam_items);                       /* given twice: the last counts */
    free(opt->cam_set);
    opt->cam_items = it;
    opt->ncam_items = n;
    opt->cam_set = set;
    opt->ncam_set = m + 1;
    return EXIT_OK;
}

/* §9 --format LIST into *FORMATS: "ppm", "png", comma-separated. Returns
 * 0, or the exit status after a message. */
static int parse_formats(const char *list, int *bits)
{
    const char *p = list;
    *bits = 0;
    if (*list == '\0') return usage_error("--format: an empty list (ppm, png or ppm,png)");
    for (;;) {
        size_t len = strcspn(p, ","), f;
        for (f = 0; f < NFORMATS; f++)
            if (len == strlen(formats[f].name) && strncmp(p, formats[f].name, len) == 0) break;
        if (len == 0) return usage_error("--format '%s': an empty item", list);
        if (f == NFORMATS)
            return usage_error("--format '%s': unknown format '%.*s' (ppm or png)", list, (int)len, p);
        *bits |= formats[f].bit;
        if (p[len] == '\0') return EXIT_OK;
        p += len + 1;
    }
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
    opt->formats = FORMAT_PPM;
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
        if (strcmp(a, "--png") == 0) {
            opt->formats = FORMAT_PNG;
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
            if (*val == '\0') return -1 - usage_error("empty output directory");
            opt->outdir = val;
            continue;
        }
        r = option_value(argc, argv, &i, NULL, "--format", &val);
        if (r < 0) return -1 - usage_error("option '%s' needs a list of formats", a);
        if (r > 0) {
            if ((r = parse_formats(val, &opt->formats)) != EXIT_OK) return -1 - r;
            continue;
        }
        /* §9: always takes its argument, so "--camera -4" selects camera -4 */
        r = option_value(argc, argv, &i, NULL, "--camera", &val);
        if (r < 0) return -1 - usage_error("option '%s' needs a list of cameras", a);
        if (r > 0) {
            if ((r = parse_cameras(val, opt)) != EXIT_OK) return -1 - r;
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

/* §2: <stem>_<index><EXT>, the stem being the scene path without the
 * extension of its basename (a leading dot is no extension); with DIR, the
 * stem's basename inside DIR. NULL when out of memory. */
static char *output_path(const char *scene, const char *dir, int32_t index, const char *ext)
{
    const char *base = strrchr(scene, '/'), *dot;
    size_t stem_len, n;
    char *out;
    base = base ? base + 1 : scene;
    dot = strrchr(base, '.');
    stem_len = dot && dot != base ? (size_t)(dot - scene) : strlen(scene);
    if (dir != NULL) {
        size_t dl = strlen(dir), bl = stem_len - (size_t)(base - scene);
        n = dl + 1 + bl + 16 + strlen(ext);
        out = malloc(n);
        if (out == NULL) return NULL;
        snprintf(out, n, "%s%s%.*s_%ld%s", dir, dl > 0 && dir[dl - 1] == '/' ? "" : "/",
                 (int)bl, base, (long)index, ext);
    } else {
        n = stem_len + 16 + strlen(ext);
        out = malloc(n);
        if (out == NULL) return NULL;
        snprintf(out, n, "%.*s_%ld%s", (int)stem_len, scene, (long)index, ext);
    }
    return out;
}

static size_t base_offset(const char *path)
{
    const char *slash = strrchr(path, '/');
    return slash ? (size_t)(slash - path) + 1 : 0;
}

/* FNV-1a over the name, the device and inode folded in */
static size_t written_hash(dev_t dev, ino_t ino, const char *name)
{
    uint64_t h = 14695981039346656037u ^ (uint64_t)dev * 0x9E3779B97F4A7C15u ^ (uint64_t)ino;
    for (; *name != '\0'; name++) h = (h ^ (unsigned char)*name) * 1099511628211u;
    return (size_t)(h ^ h >> 32);
}

/* The slot of (DEV, INO, NAME) in WS, or the free slot where it goes. */
static Written *written_slot(const WrittenSet *ws, dev_t dev, ino_t ino, const char *name)
{
    size_t k = written_hash(dev, ino, name) & (ws->cap - 1);
    for (;; k = (k + 1) & (ws->cap - 1)) {
        Written *w = &ws->slot[k];
        if (w->path == NULL ||
            (w->dev == dev && w->ino == ino && strcmp(w->path + w->base, name) == 0))
            return w;
    }
}

/* Room for M more entries, so that adding them cannot fail: 0, or -1. */
static int written_reserve(WrittenSet *ws, size_t m)
{
    WrittenSet big;
    size_t k;
    if (ws->n + m <= ws->cap / 2) return 0;
    big.n = ws->n;
    for (big.cap = 64; big.cap / 2 < ws->n + m; big.cap *= 2)
        if (big.cap > SIZE_MAX / 4 / sizeof *big.slot) return -1;
    big.slot = calloc(big.cap, sizeof *big.slot);
    if (big.slot == NULL) return -1;
    for (k = 0; k < ws->cap; k++) {
        Written *w = &ws->slot[k];
        if (w->path != NULL) *written_slot(&big, w->dev, w->ino, w->path + w->base) = *w;
    }
    free(ws->slot);
    *ws = big;
    return 0;
}

static void written_free(WrittenSet *ws)
{
    size_t k;
    for (k = 0; k < ws->cap; k++) free(ws->slot[k].path);
    free(ws->slot);
    memset(ws, 0, sizeof *ws);
}

/* The images of one scene: the cameras selected, in file order, and the
 * paths of each camera's images, one for each format of --format. */
typedef struct Plan {
    uint32_t   *cam;
    uint32_t    ncam;
    int         fmt[NFORMATS];          /* the indices into formats[] */
    size_t      nfmt;
    char      **out;                    /* ncam * nfmt paths; NULL once in the set */
    struct stat dir;                    /* their directory */
} Plan;

static void plan_free(Plan *pl)
{
    size_t k;
    for (k = 0; k < pl->ncam * pl->nfmt && pl->out != NULL; k++) free(pl->out[k]);
    free(pl->out);
    free(pl->cam);
    memset(pl, 0, sizeof *pl);
}

/* §9: the first of the sorted camera indices IDX[0..N) that is >= V */
static uint32_t lower_bound(const int32_t *idx, uint32_t n, int32_t v)
{
    uint32_t lo = 0, hi = n;
    while (lo < hi) {
        uint32_t mid = lo + (hi - lo) / 2;
        if (idx[mid] < v) lo = mid + 1;
        else hi = mid;
    }
    return lo;
}

static int by_index(const void *a, const void *b)
{
    int32_t x = *(const int32_t *)a, y = *(const int32_t *)b;
    return x < y ? -1 : x > y;
}

static void error_head(const char *path)
{
    diag_path(stderr, path);
    fputs(": error: ", stderr);
}

/* "SCENE: error: cannot write OUT: strerror(ERR)" */
static void cannot_write(const char *scene, const char *out, int err)
{
    error_head(scene);
    fputs("cannot write ", stderr);
    diag_path(stderr, out);
    fprintf(stderr, ": %s\n", strerror(err));
}

/* §9: the cameras of SC that --camera selects into PL->cam. Each lone index
 * must be a camera of the scene and each range must hold one; every item
 * that fails gets its message. Returns 0, or -1 (ENOMEM or a failed item;
 * the messages printed). */
static int select_cameras(const char *path, const Scene *sc, const Options *opt, Plan *pl)
{
    int32_t *idx = NULL;
    uint32_t c, n = sc->ncam;
    size_t k;
    int rc = -1;
    pl->cam = malloc((n > 0 ? n : 1) * sizeof *pl->cam);
    idx = malloc((n > 0 ? n : 1) * sizeof *idx);
    if (pl->cam == NULL || idx == NULL) {
        error_head(path);
        fputs("out of memory\n", stderr);
        goto out;
    }
    for (c = 0; c < n; c++) idx[c] = sc->cam[c].index;
    qsort(idx, n, sizeof *idx, by_index);
    rc = 0;
    for (k = 0; k < opt->ncam_items; k++) {
        const CamItem *it = &opt->cam_items[k];
        uint32_t j = lower_bound(idx, n, it->lo);
        if (j < n && idx[j] <= it->hi) continue;
        error_head(path);
        if (it->range)
            fprintf(stderr, "no camera in %ld:%ld\n", (long)it->lo, (long)it->hi);
        else
            fprintf(stderr, "no camera %ld\n", (long)it->lo);
        rc = -1;
    }
    for (c = 0; c < n && rc == 0; c++) {
        int32_t v = sc->cam[c].index;
        int in = opt->cam_set == NULL;
        if (!in) {      /* the last range of the set starting at or below v */
            size_t lo = 0, hi = opt->ncam_set;
            while (lo < hi) {
                size_t mid = lo + (hi - lo) / 2;
                if (opt->cam_set[mid].lo <= v) lo = mid + 1;
                else hi = mid;
            }
            in = lo > 0 && v <= opt->cam_set[lo - 1].hi;
        }
        if (in) pl->cam[pl->ncam++] = c;
    }
out:
    free(idx);
    return rc;
}

/* Everything about SC's images that can fail before the grid is built: the
 * cameras selected (§9), their paths, the directory (§1: an I/O error), and
 * §2's collisions with the images WS holds. Returns 0, or -1 after a
 * message. */
static int plan_images(const char *path, const Scene *sc, const Options *opt,
                       WrittenSet *ws, Plan *pl)
{
    size_t k, n, f;
    memset(pl, 0, sizeof *pl);
    for (f = 0; f < NFORMATS; f++)
        if (opt->formats & formats[f].bit) pl->fmt[pl->nfmt++] = (int)f;
    if (select_cameras(path, sc, opt, pl) != 0) return -1;
    if (pl->ncam == 0) return 0;
    n = (size_t)pl->ncam * pl->nfmt;
    pl->out = calloc(n, sizeof *pl->out);
    if (pl->out == NULL || written_reserve(ws, n) != 0) goto nomem;
    for (k = 0; k < n; k++) {
        int32_t index = sc->cam[pl->cam[k / pl->nfmt]].index;
        pl->out[k] = output_path(path, opt->outdir, index, formats[pl->fmt[k % pl->nfmt]].ext);
        if (pl->out[k] == NULL) goto nomem;
    }
    /* fail before the work, not after: the directory is the same for all */
    if (ppm_check_dir(pl->out[0], &pl->dir) != 0) {
        cannot_write(path, pl->out[0], errno);
        return -1;
    }
    for (k = 0; k < n; k++) {
        const char *name = pl->out[k] + base_offset(pl->out[k]);
        const Written *w = written_slot(ws, pl->dir.st_dev, pl->dir.st_ino, name);
        if (w->path != NULL) {
            error_head(path);
            diag_path(stderr, pl->out[k]);
            fputs(" is the same file as an image of ", stderr);
            diag_path(stderr, w->scene);
            fputs("; no image of this scene is written\n", stderr);
            return -1;
        }
    }
    return 0;
nomem:
    error_head(path);
    fputs("out of memory\n", stderr);
    return -1;
}

/* The image at PL->out[K], written, goes into WS (room reserved). */
static void add_written(WrittenSet *ws, Plan *pl, size_t k, const char *scene)
{
    char *out = pl->out[k];
    size_t base = base_offset(out);
    Written *w = written_slot(ws, pl->dir.st_dev, pl->dir.st_ino, out + base);
    if (w->path != NULL) return;
    w->dev = pl->dir.st_dev;
    w->ino = pl->dir.st_ino;
    w->path = out;
    w->base = base;
    w->scene = scene;
    ws->n++;
    pl->out[k] = NULL;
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

/* "PATH: error: " on stderr, PATH as §4 writes paths (diag_path); the
 * caller writes the rest of the message */
static void show_progress(const char *path, int32_t index, int done, int total)
{
    fputc('\r', stderr);
    diag_path(stderr, path);
    fprintf(stderr, " camera %ld: %3d%%", (long)index,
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

/* One scene file: read, check its images' names, build, render each
 * selected camera; the exit status. WS holds the images written so far. */
static int run_scene(const char *path, const Options *opt, Pool *pool, int *pool_up,
                     WrittenSet *ws)
{
    Scene sc;
    Grid g;
    Plan plan;
    double t0 = now(), t1, t2;
    unsigned char *rgb = NULL;
    uint32_t k;
    size_t f;
    int status = EXIT_OK;
    int progress = !opt->quiet && isatty(STDERR_FILENO);
    if (scene_load(&sc, path, stderr, opt->quiet, opt->threads) != 0) return EXIT_FAIL;
    t1 = now();
    if (plan_images(path, &sc, opt, ws, &plan) != 0) {
        plan_free(&plan);
        scene_free(&sc);
        return EXIT_FAIL;
    }
    if (grid_build(&g, &sc, opt->brute, opt->threads) != 0) {
        int err = errno;
        error_head(path);
        if (err == EOVERFLOW)
            fprintf(stderr, "too many primitives (%llu; at most %lu)\n",
                    (unsigned long long)sc.ntri + sc.nsph, (unsigned long)GRID_MAX_PRIMS);
        else
            fprintf(stderr, "cannot build the grid: %s\n", strerror(err));
        plan_free(&plan);
        scene_free(&sc);
        return EXIT_FAIL;
    }
    t2 = now();
    if (opt->stats) {
        fputs("stats: ", stderr);
        diag_path(stderr, path);
        fprintf(stderr, ": parse=%.3fs build=%.3fs primitives=%lu cells=%lu refs=%lu subgrids=%lu\n",
                t1 - t0, t2 - t1, (unsigned long)sc.nsph + sc.ntri, (unsigned long)g.ncells,
                (unsigned long)g.nrefs, (unsigned long)g.nsub);
    }
    if (plan.ncam > 0) {
        rgb = mem_alloc((size_t)sc.width * (size_t)sc.height * 3);
        if (rgb == NULL) {
            error_head(path);
            fprintf(stderr, "out of memory for a %ldx%ld image\n", (long)sc.width, (long)sc.height);
            status = EXIT_FAIL;
        }
    }
    if (plan.ncam > 0 && rgb != NULL && !*pool_up) {
        if (pool_start(pool, opt->threads) != 0) {
            int err = errno;
            error_head(path);
            fprintf(stderr, "cannot start threads: %s\n", strerror(err));
            status = EXIT_FAIL;
            mem_free(rgb);
            rgb = NULL;
        } else {
            *pool_up = 1;
        }
    }
    for (k = 0; k < plan.ncam && rgb != NULL; k++) {
        const Camera *cam = &sc.cam[plan.cam[k]];
        View view;
        double r0, r1;
        uint64_t rays;
        view_init(&view, &sc, cam, opt->spp);
        r0 = now();
        rays = render(pool, &sc, &g, &view, rgb, progress, path);
        r1 = now();
        for (f = 0; f < plan.nfmt; f++) {
            size_t o = k * plan.nfmt + f;
            int rc = formats[plan.fmt[f]].bit == FORMAT_PNG
                ? ppm_write_png(plan.out[o], sc.width, sc.height, rgb, opt->threads)
                : ppm_write(plan.out[o], sc.width, sc.height, rgb);
            if (rc == 0) {
                add_written(ws, &plan, o, path);
            } else {
                cannot_write(path, plan.out[o], errno);
                status = EXIT_FAIL;
            }
        }
        if (opt->stats) {
            fputs("stats: ", stderr);
            diag_path(stderr, path);
            fprintf(stderr, " camera %ld: %ldx%ld rays=%llu render=%.3fs %.2f Mrays/s\n",
                    (long)cam->index, (long)sc.width, (long)sc.height,
                    (unsigned long long)rays, r1 - r0, r1 > r0 ? rays / (r1 - r0) * 1e-6 : 0.0);
        }
    }
    mem_free(rgb);
    plan_free(&plan);
    grid_free(&g);
    scene_free(&sc);

    return status;
}

int main(int argc, char **argv)
{
    Options opt;
    Pool pool;
    WrittenSet written;
    int first = parse_options(argc, argv, &opt), i, status = EXIT_OK, pool_up = 0;
    if (first < 0 || first >= argc) {
        free(opt.cam_items);
        free(opt.cam_set);
        if (first < 0) return -1 - first;
        return usage_error("no scene file given");
    }
    /* §2: a file size limit is a write error (EFBIG), not a signal */
    signal(SIGXFSZ, SIG_IGN);
    /* §2: before any thread starts, so that all of them leave the signals
     * to the one that removes the temporary files */
    if (ppm_signals_start() != 0) {
        fprintf(stderr, "raytracer: error: cannot start the signal thread: %s\n", strerror(errno));
        free(opt.cam_items);
        free(opt.cam_set);
        return EXIT_FAIL;
    }
    memset(&written, 0, sizeof written);
    for (i = first; i < argc; i++) {
        int s = run_scene(argv[i], &opt, &pool, &pool_up, &written);
        if (s > status) status = s;
    }
    if (pool_up) pool_stop(&pool);
    written_free(&written);
    free(opt.cam_items);
    free(opt.cam_set);
    ppm_signals_stop();
    return status;
}
