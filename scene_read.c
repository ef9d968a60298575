/* scene_read.c - how the scene's bytes arrive (SPEC §4, §8): a file read in
 * pieces by one pass, or whole and parsed in chunks on several threads; and
 * the texts of the tests. The entries are scene.c's. */
#define _POSIX_C_SOURCE 200809L
#include "scene_impl.h"

#include <errno.h>
#include <fcntl.h>
#include <stdlib.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "mem.h"
#include "par.h"

/* A file that is not read on several threads is read in pieces into one
 * buffer, each piece's whole lines parsed and the rest moved to the front
 * for the next read: on one thread, copying a piece into a buffer that stays
 * in the caches costs less than the first touch of each mapped page
 * (bench/RESULTS.md). A file read whole is read a piece first, so that an
 * invalid start stops the reading at once (§4). */
#define SCENE_PIECE ((size_t)256 << 10)
#define SCENE_PIECE_MAX (SIZE_MAX / 4)   /* a buffer that may still double */

/* §4 */
static const char changed_msg[] = "the file changed while it was read";

#ifdef SCENE_TEST_HOOKS
/* The test build only (tests/raytracer_hooks): with RAYTRACER_TEST_PAUSE=FILE
 * in the environment, the reader stops after the first piece of a scene file
 * is read, creates FILE and waits (60 s at most) until it is removed, so that
 * a test can change the scene file at that very point. */
static void test_pause(void)
{
    const struct timespec tick = {0, 10000000L};
    const char *marker = getenv("RAYTRACER_TEST_PAUSE");
    int fd, i;
    if (marker == NULL || (fd = open(marker, O_WRONLY | O_CREAT | O_EXCL, 0666)) < 0) return;
    close(fd);
    for (i = 0; i < 6000 && access(marker, F_OK) == 0; i++) nanosleep(&tick, NULL);
}
#else
static void test_pause(void) {}
#endif

/* ------------------------------------------------------------------ */
/* the file                                                            */

/* The scene text with a '\0' after it: BUF[LEN] == '\0', BUF from mem_alloc. */
typedef struct Text {
    char  *buf;
    size_t len;
} Text;

/* One thread's share of a file read whole: bytes FROM to TO of the file
 * FD, read into BUF + FROM. */
typedef struct ReadSpan {
    int    fd;
    char  *buf;
    size_t from, to;
    int    err;                 /* errno of a read that failed, or 0 */
    int    shrank;              /* the file ended before TO */
} ReadSpan;

static void text_free(Text *t)
{
    mem_free(t->buf);
    memset(t, 0, sizeof *t);
}

static void *span_read(void *arg)
{
    ReadSpan *sp = arg;
    size_t at = sp->from;
    while (at < sp->to) {
        ssize_t got = pread(sp->fd, sp->buf + at, sp->to - at, (off_t)at);
        if (got < 0 && errno == EINTR) continue;
        if (got < 0) {
            sp->err = errno;
            break;
        }
        if (got == 0) {
            sp->shrank = 1;
            break;
        }
        at += (size_t)got;
    }
    return NULL;
}

/* The regular file FD of SIZE bytes (its fstat's), read whole into T on up
 * to THREADS threads, each a span of it, so that the copies from the page
 * cache, and the fresh pages they fill, are shared out. It is read, not
 * mapped: a mapped file that shrinks kills its reader (SIGBUS), where a read
 * comes back short and says so (§4). The first piece is read first, alone:
 * when it holds a NUL, the text is that piece (§4: the reader stops within
 * a read block of it). 0; 1 when the file's size changed meanwhile (shorter
 * or longer than SIZE); -1 with errno. */
static int read_whole_file(int fd, size_t size, int threads, Text *t)
{
    ReadSpan span[PAR_MAX];
    size_t first = size < SCENE_PIECE ? size : SCENE_PIECE, rest = size - first;
    int n = threads < 1 ? 1 : threads < PAR_MAX ? threads : PAR_MAX, k, changed = 0, err = 0;
    ssize_t got;
    char past;
    memset(t, 0, sizeof *t);
    if (size >= SIZE_MAX / 2 || (t->buf = mem_alloc(size + 1)) == NULL) {
        errno = ENOMEM;
        return -1;
    }
    memset(span, 0, sizeof span);
    for (k = 0; k < n; k++) {
        span[k].fd = fd;
        span[k].buf = t->buf;
        span[k].from = first + rest / (size_t)n * (size_t)k;
        span[k].to = k + 1 < n ? first + rest / (size_t)n * (size_t)(k + 1) : size;
    }
    span[0].from = 0;                   /* the first piece, then the rest of span 0 */
    span[0].to = first;
    span_read(&span[0]);
    if (span[0].err != 0 || span[0].shrank) {
        err = span[0].err;
        changed = span[0].shrank;
        goto out;
    }
    test_pause();
    if (memchr(t->buf, '\0', first) != NULL) {
        size = first;
        goto out;
    }
    span[0].from = first;
    span[0].to = n > 1 ? span[1].from : size;
    par_run(span_read, span, sizeof *span, n);
    for (k = 0; k < n; k++) {
        if (err == 0) err = span[k].err;
        changed |= span[k].shrank;
    }
    if (err == 0 && !changed) {         /* longer than SIZE: it grew */
        do got = pread(fd, &past, 1, (off_t)size);
        while (got < 0 && errno == EINTR);
        if (got < 0) err = errno;
        changed = got > 0;
    }
out:
    if (err != 0) {
        text_free(t);
        errno = err;
        return -1;
    }
    t->buf[size] = '\0';
    t->len = size;
    return changed;
}

/* ------------------------------------------------------------------ */
/* the line pass on several threads                                   */

/* A file from CHUNKED_MIN bytes up is cut at line ends into one chunk
 * per thread (at most PAR_MAX). Each chunk first counts its lines and its
 * entries of each kind; then every array is made at its full size, here,
 * and each chunk reads its lines into its own slices of them, numbered and
 * placed as one pass would - so the chunks' threads allocate nothing (a
 * thread that does gets an arena of its own from malloc, 64 MB of address
 * space kept to the end) - and the warnings the chunks kept are shown in
 * order. A chunk shows no error: when one meets an error, or the G entry is
 * not there exactly once, the chunks' work is dropped and the file is read
 * again by one pass, which says it all in line order. */
#define CHUNKED_MIN ((size_t)4 << 20)

typedef struct Chunk {
    Lexer         lx;       /* line: the lines before the chunk */
    Builder       b;        /* cap_*: its entries of each kind, counted */
    Scene         sc;       /* slices */
    unsigned long lines;
    Issues        log;
} Chunk;

/* the chunk's lines, and its entries of each kind (an entry line that is no
 * error adds one element of its kind, and no other line does) */
static void *chunk_count(void *arg)
{
    Chunk *ck = arg;
    const char *p, *end = ck->lx.end;
    for (p = ck->lx.p; p < end; p = line_after(p, end)) {
        const char *q = past_blanks(p);
        if (ends_field(q[1], 0)) {
            switch (*q) {
            case 'S': ck->b.cap_sph++; break;
            case 'T': ck->b.cap_tri++; break;
            case 'M': ck->b.cap_mat++; break;
            case 'C': ck->b.cap_cam++; break;
            case 'L': ck->b.cap_light++; break;
            default: break;
            }
        }
        ck->lines++;
    }
    return NULL;
}

static void *chunk_parse(void *arg)
{
    Chunk *ck = arg;
    parse_lines(&ck->lx, &ck->b);
    return NULL;
}

static void add_counts(Counts *c, const Builder *b)
{
    c->sph += b->cap_sph;
    c->tri += b->cap_tri;
    c->mat += b->cap_mat;
    c->cam += b->cap_cam;
    c->light += b->cap_light;
}

/* chunk CK's slices of ALL and B's lines, from the counts AT of the chunks
 * before it */
static void chunk_slices(Chunk *ck, const Scene *all, const Builder *b, const Counts *at)
{
    Scene *sc = &ck->sc;
    if (all->sph_x != NULL) {
        sc->sph_x = all->sph_x + at->sph;
        sc->sph_y = all->sph_y + at->sph;
        sc->sph_z = all->sph_z + at->sph;
        sc->sph_r = all->sph_r + at->sph;
        sc->sph_mat = all->sph_mat + at->sph;
        sc->sph_order = all->sph_order + at->sph;
    }
    if (all->tri_v != NULL) {
        sc->tri_v = all->tri_v + 9 * at->tri;
        sc->tri_mat = all->tri_mat + at->tri;
    }
    if (all->mat != NULL) {
        sc->mat = all->mat + at->mat;
        ck->b.mat_line = b->mat_line + at->mat;
    }
    if (all->cam != NULL) {
        sc->cam = all->cam + at->cam;
        ck->b.cam_line = b->cam_line + at->cam;
    }
    if (all->light != NULL) sc->light = all->light + at->light;
}

/* the chunk read its lines without an error and filled its slices */
static int chunk_done(const Chunk *ck)
{
    const Scene *sc = &ck->sc;
    const Builder *b = &ck->b;
    return ck->lx.nerrors == 0 && !ck->lx.fatal && sc->nsph == b->cap_sph &&
           sc->ntri == b->cap_tri && sc->nmat == b->cap_mat && sc->ncam == b->cap_cam &&
           sc->nlight == b->cap_light;
}

/* The line pass over LX's text in up to THREADS chunks, into B: 1 when
 * done, 0 when the one pass must read it (and B is as it was). */
static int parse_chunks(Lexer *lx, Builder *b, int threads)
{
    Scene *sc = b->sc, all;
    Chunk *chunk;
    int n = threads < PAR_MAX ? threads : PAR_MAX, k, done = 0;
    size_t len = (size_t)(lx->end - lx->p);
    const char *at = lx->p;
    Counts c = {0, 0, 0, 0, 0};
    unsigned long lines = 0, ng = 0;
    if (n < 2 || len < CHUNKED_MIN) return 0;
    chunk = calloc((size_t)n, sizeof *chunk);
    if (chunk == NULL) return 0;
    for (k = 0; k < n; k++) {           /* chunks end after a line feed */
        const char *to = lx->end;
        if (k + 1 < n) {
            const char *cut = lx->p + len / (size_t)n * (size_t)(k + 1);
            to = cut < at ? at : line_after(cut, lx->end);
        }
        chunk[k].lx.path = lx->path;
        chunk[k].lx.quiet = lx->quiet;   /* no diag: errors unsaid, warnings kept */
        chunk[k].lx.log = lx->quiet ? NULL : &chunk[k].log;
        chunk[k].lx.p = at;
        chunk[k].lx.end = to;
        chunk[k].b.sc = &chunk[k].sc;
        chunk[k].b.fixed = 1;
        at = to;
    }
    par_run(chunk_count, chunk, sizeof *chunk, n);
    for (k = 0; k < n; k++) add_counts(&c, &chunk[k].b);
    memset(&all, 0, sizeof all);
    /* The shortest entries: "S(0 0 0)1 0" (11 bytes), a T 23, an M 40, a C
     * 37, an L 15. More counted than fits is a file of errors, for the one
     * pass (which stops at the 21st) rather than arrays at its size. */
    if (c.sph > UINT32_MAX || c.tri > UINT32_MAX || c.mat > UINT32_MAX || c.cam > UINT32_MAX ||
        c.light > UINT32_MAX || 11 * c.sph + 23 * c.tri + 40 * c.mat + 37 * c.cam + 15 * c.light > len)
        goto out;
    if (builder_alloc(&all, b, &c) != 0) goto out;
    memset(&c, 0, sizeof c);
    for (k = 0; k < n; k++) {           /* each chunk's slices and numbers */
        Chunk *ck = &chunk[k];
        chunk_slices(ck, &all, b, &c);
        ck->b.ntri_written = (uint32_t)c.tri;
        ck->lx.line = lines;
        add_counts(&c, &ck->b);
        lines += ck->lines;
    }
    par_run(chunk_parse, chunk, sizeof *chunk, n);
    for (k = 0; k < n; k++) {
        if (!chunk_done(&chunk[k])) goto out;
        ng += chunk[k].b.ng;
    }
    if (ng != 1) goto out;
    all.nsph = (uint32_t)c.sph;
    all.ntri = (uint32_t)c.tri;
    all.nmat = (uint32_t)c.mat;
    all.ncam = (uint32_t)c.cam;
    all.nlight = (uint32_t)c.light;
    for (k = 0; k < n; k++) {
        const Chunk *ck = &chunk[k];
        if (ck->b.ng > 0) {             /* the one G entry */
            all.width = ck->sc.width;
            all.height = ck->sc.height;
            all.max_depth = ck->sc.max_depth;
            memcpy(all.background, ck->sc.background, sizeof all.background);
            memcpy(all.ambient, ck->sc.ambient, sizeof all.ambient);
            b->g_lines[0] = ck->b.g_lines[0];
        }
        b->ndropped += ck->b.ndropped;
    }
    *sc = all;
    memset(&all, 0, sizeof all);
    done = 1;
    b->ng = 1;                          /* the checks read no more of B */
    for (k = 0; k < n; k++) {           /* the warnings, in line order */
        int i;
        for (i = 0; i < chunk[k].log.n; i++)
            lex_warning(lx, chunk[k].log.item[i].line, "%s", chunk[k].log.item[i].msg);
        lx->nwarnings += chunk[k].lx.nwarnings - chunk[k].log.n;
    }
out:
    if (!done) {                        /* B as it was */
        mem_free(b->mat_line);
        mem_free(b->cam_line);
        b->mat_line = b->cam_line = NULL;
    }
    scene_free(&all);                   /* zeroed when it became B's */
    free(chunk);
    return done;
}

/* the UTF-8 byte-order mark (§3) at the start of BUF[0..LEN) */
static int has_bom(const char *buf, size_t len)
{
    return len >= 3 && (unsigned char)buf[0] == 0xef && (unsigned char)buf[1] == 0xbb &&
           (unsigned char)buf[2] == 0xbf;
}

/* §4: a NUL is reported on its own line, after the lines before it, and
 * nothing from the start of its line on is read. For the NUL at NUL in
 * BUF, which starts at a line start: where its line starts, and in
 * *BEFORE how many lines come before it. */
static size_t nul_line_start(const char *buf, const char *nul, unsigned long *before)
{
    const char *ls = nul, *q;
    while (ls > buf && ls[-1] != '\n') ls--;
    *before = 0;
    for (q = buf; (q = memchr(q, '\n', (size_t)(ls - q))) != NULL; q++) (*before)++;
    return (size_t)(ls - buf);
}

/* Parse BUF[0..LEN) with BUF[LEN] == '\0'; may write into BUF. */
static int parse_buffer(Scene *sc, Lexer *lx, char *buf, size_t len, int threads)
{
    Builder b;
    char *nul;
    unsigned long nul_line = 0;
    memset(&b, 0, sizeof b);
    b.sc = sc;
    lx->p = buf;
    lx->end = buf + len;
    nul = memchr(buf, '\0', len);
    if (nul != NULL) {
        size_t ls = nul_line_start(buf, nul, &nul_line);
        nul_line++;
        buf[ls] = '\0';
        lx->end = buf + ls;
    }
    if (has_bom(buf, (size_t)(lx->end - buf))) lx->p = buf + 3;
    {
        const char *start = lx->p;
        if (!parse_chunks(lx, &b, threads)) parse_lines(lx, &b);
        lx->p = start;                  /* for the checks' walk */
    }
    return parse_finish(sc, lx, &b, nul_line);
}

/* ------------------------------------------------------------------ */
/* the one pass over a file read in pieces                            */

/* where the pieces come from: the file FD, or TEXT[0..LEN) (the tests'),
 * read again as AGAIN[0..AGAIN_LEN) when AGAIN is not NULL (a file changed
 * in between); PIECE: the size of the reads */
typedef struct Source {
    int         fd;
    const char *text, *again;
    size_t      len, at, piece, again_len;
    int         replay;         /* TEXT is what FD gave: read it in full pieces */
    uintmax_t   size;           /* a regular file's size at its fstat; 0: unknown */
    uintmax_t   nread;          /* bytes FD gave */
    /* A pipe or a device cannot be read again: what it gives is kept here
     * for the checks' walk, as it is read (so the reading still stops at an
     * invalid start). */
    int         keep;
    char       *kept;
    size_t      nkept, cap_kept;
} Source;

/* a source of the file FD, or (FD -1) of TEXT[0..LEN), read again as AGAIN */
static void source_init(Source *src, int fd, const char *text, size_t len, const char *again,
                        size_t again_len)
{
    memset(src, 0, sizeof *src);
    src->fd = fd;
    src->text = text;
    src->len = len;
    src->again = again;
    src->again_len = again_len;
}

/* the open file FD, of the type and size ST gives */
static void source_init_file(Source *src, int fd, const struct stat *st)
{
    source_init(src, fd, NULL, 0, NULL, 0);
    if (S_ISREG(st->st_mode)) src->size = st->st_size > 0 ? (uintmax_t)st->st_size : 0;
    else src->keep = 1;
}

static void source_free(Source *src)
{
    mem_free(src->kept);
    src->kept = NULL;
}

/* §4: a regular file gave more bytes than its size, or (AT_END) fewer */
static int source_resized(const Source *src, int at_end)
{
    return src->size > 0 && (src->nread > src->size || (at_end && src->nread != src->size));
}

/* GOT bytes at DST kept, when SRC keeps what it reads: 0, or -1 (ENOMEM) */
static int source_keep(Source *src, const char *dst, size_t got)
{
    if (src->cap_kept - src->nkept < got) {
        size_t cap = src->cap_kept ? src->cap_kept : SCENE_PIECE;
        char *nk;
        while (cap - src->nkept < got) {
            if (cap > SIZE_MAX / 2) {
                errno = ENOMEM;
                return -1;
            }
            cap *= 2;
        }
        if ((nk = mem_realloc(src->kept, cap)) == NULL) {
            errno = ENOMEM;
            return -1;
        }
        src->kept = nk;
        src->cap_kept = cap;
    }
    memcpy(src->kept + src->nkept, dst, got);
    src->nkept += got;
    return 0;
}

/* up to N bytes into DST: how many (0 at the end), or -1 with errno. A
 * test's text gives short reads of 1 to N bytes, as a file may. */
static ssize_t source_read(Source *src, char *dst, size_t n)
{
    if (src->text == NULL) {
        ssize_t got;
        do got = read(src->fd, dst, n);
        while (got < 0 && errno == EINTR);
        if (got > 0) {
            src->nread += (size_t)got;
            if (src->keep && source_keep(src, dst, (size_t)got) != 0) return -1;
        }
        return got;
    }
    if (n > 1 && !src->replay) n = 1 + src->at % n;
    if (n > src->len - src->at) n = src->len - src->at;
    memcpy(dst, src->text + src->at, n);
    src->at += n;
    return (ssize_t)n;
}

/* back to the start of SRC: 0, or -1 with errno */
static int source_rewind(Source *src)
{
    if (src->keep) {                    /* what the pipe or device gave */
        src->text = src->kept != NULL ? src->kept : "";
        src->len = src->nkept;
        src->replay = 1;
        src->keep = 0;
    }
    if (src->text != NULL) {
        if (src->again != NULL) {
            src->text = src->again;
            src->len = src->again_len;
        }
        src->at = 0;
        return 0;
    }
    return lseek(src->fd, 0, SEEK_SET) == 0 ? 0 : -1;
}

/* resolve_materials' walk over the text read again in pieces: the first
 * byte past the blanks of each line the pass read (lx->line of them) */
void source_walk(Lexer *lx, MatWalk *w)
{
    char *buf = malloc(lx->src->piece);
    unsigned long line = 1;
    size_t skip = lx->bom;
    int start = 1;
    ssize_t got = 0, i;
    if (buf == NULL) {
        lex_out_of_memory(lx);
        return;
    }
    if (source_rewind(lx->src) != 0) {
        lex_error(lx, 0, "cannot read: %s", strerror(errno));
        free(buf);
        return;
    }
    while (line <= lx->line && (got = source_read(lx->src, buf, lx->src->piece)) > 0)
        for (i = 0; i < got && line <= lx->line; i++) {
            if (skip > 0) {
                skip--;
                continue;
            }
            if (start && !is_blank(buf[i])) {
                walk_line(w, buf[i], line);
                start = 0;
            }
            if (buf[i] == '\n') {
                line++;
                start = 1;
            }
        }
    if (got < 0) lex_error(lx, 0, "cannot read: %s", strerror(errno));
    free(buf);
}

/* the last line feed in BUF[0..N), or NULL */
static char *last_lf(char *buf, size_t n)
{
    while (n > 0)
        if (buf[--n] == '\n') return buf + n;
    return NULL;
}

/* The one pass over SRC in pieces of PIECE bytes (at least 1; the buffer
 * doubles while a line is longer, so a line of L bytes costs up to 2L of
 * memory), into SC: what parse_buffer
 * gives for the whole text on one thread, message for message. But for a
 * read that fails: the lines before it are parsed and say what they say,
 * then "cannot read" (parse_buffer says only that); either way the scene
 * is dropped. */
static int parse_pieces(Scene *sc, Lexer *lx, Source *src, size_t piece)
{
    Builder b;
    char *buf, *nb;
    size_t cap = piece < 1 ? 1 : piece > SCENE_PIECE_MAX ? SCENE_PIECE_MAX : piece, have = 0;
    unsigned long nul_line = 0;
    int end_of_text = 0, first = 1, failed = 0, paused = 0;
    memset(&b, 0, sizeof b);
    b.sc = sc;
    src->piece = cap;
    lx->src = src;
    /* malloc, not mem_alloc: a buffer this size is not worth a mapping of
     * its own, and it is made once and stays in the caches */
    buf = malloc(cap + 1);
    if (buf == NULL) lex_out_of_memory(lx);
    while (!end_of_text && lx->nerrors <= SCENE_MAX_ERRORS && !lx->fatal) {
        size_t lines, start = 0;
        char *lf, *nul, saved;

        /* Fill the buffer; each read is looked at before the next: a NUL
         * ends the text (§4: the reading stops at once; and a NUL in a
         * line longer than the buffer does not grow it). The bytes kept
         * from the last piece hold none. */
        nul = NULL;
        while (have < cap && nul == NULL) {
            ssize_t got = source_read(src, buf + have, cap - have);
            if (got < 0) {              /* the scene is dropped: no more lines */
                lex_error(lx, 0, "cannot read: %s", strerror(errno));
                failed = 1;
                break;
            }
            if (source_resized(src, got == 0)) {
                lex_error(lx, 0, "%s", changed_msg);
                failed = 1;
                break;
            }
            if (got == 0) {
                end_of_text = 1;
                break;
            }
            nul = memchr(buf + have, '\0', (size_t)got);
            have += (size_t)got;
        }
        if (failed) break;
        if (!paused && src->text == NULL) {
            test_pause();
            paused = 1;
        }
        if (nul != NULL) {
            lines = nul_line_start(buf, nul, &nul_line);
            nul_line += lx->line + 1;
            end_of_text = 1;
        } else {
            /* the whole lines: up to the last line feed, or all at the end */
            lf = end_of_text ? NULL : last_lf(buf, have);
            if (!end_of_text && lf == NULL) {   /* a line longer than the buffer */
                if (cap > SCENE_PIECE_MAX || (nb = realloc(buf, cap * 2 + 1)) == NULL) {
                    lex_out_of_memory(lx);
                    break;
                }
                buf = nb;
                cap *= 2;
                continue;
            }
            lines = end_of_text ? have : (size_t)(lf - buf) + 1;
        }
        if (first && has_bom(buf, lines)) start = lx->bom = 3;
        first = 0;
        saved = buf[lines];
        buf[lines] = '\0';
        lx->p = buf + start;
        lx->end = buf + lines;
        parse_lines(lx, &b);
        buf[lines] = saved;
        memmove(buf, buf + lines, have - lines);
        have -= lines;
    }
    free(buf);
    lx->p = lx->end = NULL;             /* the checks read SRC again */
    return parse_finish(sc, lx, &b, nul_line);
}

int scene_load(Scene *sc, const char *path, FILE *diag, int quiet, int threads)
{
    Lexer lx;
    struct stat st;
    Text text;
    int rc = -1, fd, ok;
    memset(sc, 0, sizeof *sc);
    memset(&text, 0, sizeof text);
    lex_init(&lx, path, diag, quiet);
    fd = open(path, O_RDONLY);
    ok = fd >= 0 && fstat(fd, &st) == 0;
    if (ok && S_ISDIR(st.st_mode)) {
        errno = EISDIR;
        ok = 0;
    }
    /* A regular file big enough for the chunks on the threads whole; any
     * other file, pipe or device in pieces. */
    if (ok && S_ISREG(st.st_mode) && threads >= 2 && (uintmax_t)st.st_size >= CHUNKED_MIN) {
        int r = (uintmax_t)st.st_size >= SIZE_MAX / 2 ? (errno = ENOMEM, -1)
                : read_whole_file(fd, (size_t)st.st_size, threads, &text);
        ok = r >= 0;
        if (r > 0) lex_error(&lx, 0, "%s", changed_msg);
        if (r == 0) rc = parse_buffer(sc, &lx, text.buf, text.len, threads);
        text_free(&text);
    } else if (ok) {
        Source src;
        source_init_file(&src, fd, &st);
        rc = parse_pieces(sc, &lx, &src, SCENE_PIECE);
        source_free(&src);
    }
    if (!ok) lex_error(&lx, 0, "cannot read: %s", strerror(errno));
    if (fd >= 0) close(fd);
    return rc;
}

int scene_parse(Scene *sc, const char *name, const char *text, size_t len,
                FILE *diag, int quiet, int threads)
{
    Lexer lx;
    char *buf;
    int rc;
    memset(sc, 0, sizeof *sc);
    lex_init(&lx, name, diag, quiet);
    buf = malloc(len + 1);
    if (buf == NULL) {
        lex_error(&lx, 0, "out of memory");
        return -1;
    }
    memcpy(buf, text, len);
    buf[len] = '\0';
    rc = parse_buffer(sc, &lx, buf, len, threads);
    free(buf);
    return rc;
}

int scene_parse_changed(Scene *sc, const char *name, const char *text, size_t len,
                        const char *again, size_t again_len, FILE *diag, int quiet,
                        size_t piece)
{
    Lexer lx;
    Source src;
    memset(sc, 0, sizeof *sc);
    lex_init(&lx, name, diag, quiet);
    source_init(&src, -1, text, len, again, again_len);
    return parse_pieces(sc, &lx, &src, piece);
}

int scene_parse_pieces(Scene *sc, const char *name, const char *text, size_t len,
                       FILE *diag, int quiet, size_t piece)
{
    return scene_parse_changed(sc, name, text, len, NULL, 0, diag, quiet, piece);
}
