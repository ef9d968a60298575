/* scene_impl.h - what the scene reader's files share (SPEC §3, §4): the
 * Lexer and its messages (scene_lex.c), the entries and the checks that span
 * them (scene.c), and the ways the bytes arrive (scene_read.c). Private to
 * those files and the unit tests.
 *
 * Memory: the arrays that grow with the file (the Scene's, the checks'
 * tables, the text of a whole file) come from mem_alloc; buffers of a fixed
 * or a piece's size, from malloc. */
#ifndef SCENE_IMPL_H
#define SCENE_IMPL_H

#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "scene.h"

/* messages kept to be shown in line order: the checks that span entries
 * (§4), and the warnings a chunk met on its thread */
typedef struct Issue {
    unsigned long line;
    char msg[112];
} Issue;

typedef struct Issues {
    Issue  item[SCENE_MAX_ERRORS + 1];      /* > SCENE_MAX_WARNINGS too */
    int    n;
} Issues;

typedef struct Lexer {
    const char *path;
    FILE       *diag;
    int         quiet;
    const char *p;              /* cursor */
    const char *end;            /* end of what is read: the text's '\0', a
                                 * chunk's end, just after a line feed, or a
                                 * piece's, where a '\0' is written */
    unsigned long line;
    long        nerrors, nwarnings;
    int         fatal;          /* out of memory: stop at once */
    Issues     *log;            /* a chunk's: warnings kept, not shown */
    struct Source *src;         /* read in pieces: from here, again by the
                                 * checks; NULL: the text is p .. end */
    size_t      bom;            /* bytes of a byte-order mark skipped */
} Lexer;

/* What the line pass collects besides the Scene: lines for the checks that
 * span entries (§4), and capacities. */
typedef struct Builder {
    Scene         *sc;
    size_t         cap_sph, cap_tri, cap_mat, cap_cam, cap_light;
    unsigned long *mat_line, *cam_line;
    unsigned long  g_lines[SCENE_MAX_ERRORS + 2];   /* first G, then repeats */
    unsigned long  ng;
    uint32_t       ntri_written;                    /* T entries so far */
    int            ndropped;                        /* zero-area triangles */
    int            fixed;       /* the arrays are a chunk's slices: they cannot grow */
} Builder;

/* entries of each kind: a chunk's caps summed, over all chunks or those
 * before one */
typedef struct Counts {
    uint64_t sph, tri, mat, cam, light;
} Counts;

struct Source;                  /* scene_read.c: where the pieces come from */
typedef struct MatWalk MatWalk; /* scene.c: the checks' walk over the lines */

/* The line pass's per-number steps must be inlined into the entry readers'
 * quick forms; gcc's heuristics leave some as calls, which cost the reader
 * a few percent. */
#if defined(__GNUC__)
#define SCENE_HOT static inline __attribute__((always_inline))
#else
#define SCENE_HOT static inline
#endif

/* ------------------------------------------------------------------ */
/* bytes of the text                                                   */

static inline int is_digit(int c) { return c >= '0' && c <= '9'; }
static inline int is_blank(int c) { return c == ' ' || c == '\t'; }

/* the first byte at or after P that is no blank */
static inline const char *past_blanks(const char *p)
{
    while (is_blank(*p)) p++;
    return p;
}

/* the start of the line after the one P is in, or END */
static inline const char *line_after(const char *p, const char *end)
{
    const char *nl = memchr(p, '\n', (size_t)(end - p));
    return nl != NULL ? nl + 1 : end;
}

/* §3: a line ends at LF, CRLF or the end of the text */
static inline int at_line_end(const char *p)
{
    return *p == '\n' || *p == '\0' || (*p == '\r' && p[1] == '\n');
}

/* §3: a field ends at a blank, a parenthesis, a comment or the line end;
 * inside a vector a comma ends a number too. */
static inline int ends_field(int c, int in_vector)
{
    return c == ' ' || c == '\t' || c == '(' || c == ')' || c == '#' ||
           c == '\n' || c == '\r' || c == '\0' || (in_vector && c == ',');
}

/* §3: a byte that no line may hold (a CR is one unless an LF follows) */
static inline int is_control(const char *s)
{
    unsigned char c = (unsigned char)*s;
    if (c == '\r') return s[1] != '\n';
    return (c < 0x20 && c != '\t' && c != '\n' && c != '\0') || c == 0x7f;
}


/* ------------------------------------------------------------------ */
/* scene_lex.c: messages                                               */

void lex_init(Lexer *lx, const char *path, FILE *diag, int quiet);
/* §4: errors are counted; the 21st prints "too many errors" and the line
 * pass stops (it tests nerrors). LINE 0: a whole-file error. Returns -1. */
int  lex_error(Lexer *lx, unsigned long line, const char *fmt, ...);
/* kept in lx->log when there is one, else shown unless quiet (capped) */
void lex_warning(Lexer *lx, unsigned long line, const char *fmt, ...);
int  lex_out_of_memory(Lexer *lx);             /* sets fatal; returns -1 */
/* §4: "PATH: warning: N more warnings" for those past the cap, unless quiet */
void lex_more_warnings(Lexer *lx);

/* The "found ..." part of a message: what stands at S, at most 40 bytes of
 * it, quoted, non-printable bytes as \xNN. OUT holds FOUND_BUF bytes. */
enum { FOUND_MAX = 40, FOUND_BUF = FOUND_MAX * 4 + 8 };
const char *lex_describe(const char *s, char *out);

/* ------------------------------------------------------------------ */
/* scene_lex.c: fields                                                 */

/* Each reads one field of the entry of letter ENTRY at lx->p, past the
 * blanks before it, and moves lx->p past it; WHAT names the field in the
 * messages ("a number for WHAT"). 0, or -1 after an error on lx->line. */
int lex_number(Lexer *lx, char entry, const char *what, double *out);
int lex_int(Lexer *lx, char entry, const char *what, int32_t *out);    /* §3 integers */
int lex_vec(Lexer *lx, char entry, const char *what, double out[3]);
int lex_coords(Lexer *lx, char entry, const char *what, double out[3]); /* |v| <= 1e18 */
int lex_bounded(Lexer *lx, char entry, const char *what, double *out);  /* |v| <= 1e18 */
/* a '#' comment to the end of the line (control characters are errors) */
int lex_comment(Lexer *lx);
/* after the last field: blanks, an optional comment, then the line end */
int lex_end_entry(Lexer *lx, char entry);
/* "X: expected WHAT, found '...'" for the entry of letter X; returns -1 */
int lex_expected(Lexer *lx, char entry, const char *what, const char *at);

/* §3 numbers: the text at S up to a field end (a comma too, IN_VECTOR) into
 * *out. Returns the end of the number, or NULL on a syntax error, with
 * *overflow set when it overflows a double. */
extern const double lex_pow10_exact[23];     /* 1e0 .. 1e22, each exact */
const char *lex_scan_number_full(const char *s, int in_vector, double *out, int *overflow);

/* The common case first: at most 19 digits in all, no exponent, a field
 * end, and then an exact conversion (Clinger's, as lex_scan_number_full
 * says). It gives what lex_scan_number_full gives, without its bookkeeping;
 * anything else goes there. Inline here because the entry readers' quick
 * forms call it for every number. */
SCENE_HOT const char *lex_scan_number(const char *s, int in_vector, double *out, int *overflow)
{
    const char *q = s;
    uint64_t m = 0;
    int nd = 0, nf = 0, neg = 0;
    if (*q == '+' || *q == '-') neg = *q++ == '-';
    for (; is_digit(*q) && nd < 19; q++, nd++) m = m * 10 + (unsigned)(*q - '0');
    if (*q == '.')
        for (q++; is_digit(*q) && nd < 19; q++, nd++, nf++) m = m * 10 + (unsigned)(*q - '0');
    /* a field end is no digit and no exponent; nf <= nd <= 19 <= 22; m == 0
     * gives a zero of the right sign */
    if (nd > 0 && ends_field(*q, in_vector) && m <= (UINT64_C(1) << 53)) {
        double v = (double)m / lex_pow10_exact[nf];
        *overflow = 0;
        *out = neg ? -v : v;
        return q;
    }
    return lex_scan_number_full(s, in_vector, out, overflow);
}

/* ------------------------------------------------------------------ */
/* scene.c: entries and checks                                         */

/* The line pass over lx->p .. lx->end (a '\0' at the end): every line once,
 * lx->line counting them; after an error, on with the next line. */
void parse_lines(Lexer *lx, Builder *b);
/* After the line pass into B: the error of a NUL on line NUL_LINE (0:
 * none), the checks that span entries, the count of warnings not shown.
 * The checks read the text again: lx->p .. lx->end, or lx->src. Frees B's
 * tables. 0, or -1 with SC freed. */
int  parse_finish(Scene *sc, Lexer *lx, Builder *b, unsigned long nul_line);
/* SC's arrays and B's line tables made at the counts C: 0, or -1 */
int  builder_alloc(Scene *sc, Builder *b, const Counts *c);
/* the checks' walk: line LINE, whose first byte past the blanks is C */
void walk_line(MatWalk *w, int c, unsigned long line);

/* ------------------------------------------------------------------ */
/* scene_read.c                                                        */

/* walk_line for each of the first lx->line lines of lx->src, read again */
void source_walk(Lexer *lx, MatWalk *w);

#endif
