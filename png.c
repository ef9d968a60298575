/* png.c - see png.h. The image is filtered row by row (PNG's five filters,
 * the one with the least sum of absolute values per row), cut into bands of
 * rows, and each band deflated on its own (RFC 1951: LZ77 over a hash chain,
 * lazy matching, each block stored, fixed or dynamic Huffman, whichever is
 * smallest), the bands on worker threads. */
#define _POSIX_C_SOURCE 200809L
#include "png.h"
#include "par.h"

#include <errno.h>
#include <pthread.h>
#include <stdlib.h>
#include <string.h>

/* A band is about PNG_BAND_BYTES of filtered rows. Each band's deflate
 * stream but the last ends in an empty stored block, which leaves it
 * byte-aligned, so the streams join into one; the band boundaries depend on
 * the image's size only, so the bytes do not depend on the thread count.
 * A band starts with an empty window: large bands lose little by that. */
#define PNG_BAND_BYTES (512 * 1024)
#define PNG_IDAT_MAX   (1 << 20)    /* bytes of zlib stream per IDAT chunk */

#define WSIZE      32768            /* deflate's window */
#define WMASK      (WSIZE - 1)
#define HASH_BITS  15
#define HASH_SIZE  (1 << HASH_BITS)
#define MIN_MATCH  3
#define MAX_MATCH  258
#define BLOCK_SYMS 16384            /* symbols per deflate block */

/* Match search effort: follow at most MAX_CHAIN links, a quarter of them
 * when the pending match is GOOD_LEN long already; stop at NICE_LEN; do
 * not look for a better match after one of LAZY_LEN. zlib's level 6 but
 * with a chain of 8 instead of 128: on rendered images that costs about 5%
 * in size and saves about half the encoding time. */
#define MAX_CHAIN  8
#define GOOD_LEN   8
#define NICE_LEN   128
#define LAZY_LEN   16
#define TOO_FAR    4096             /* a 3-byte match farther than this costs more than literals */

/* ------------------------------------------------------------ checksums */

uint32_t png_crc32(uint32_t crc, const unsigned char *p, size_t n)
{
    uint32_t table[256];
    uint32_t k;
    for (k = 0; k < 256; k++) {
        uint32_t c = k;
        int b;
        for (b = 0; b < 8; b++) c = c & 1 ? 0xEDB88320u ^ (c >> 1) : c >> 1;
        table[k] = c;
    }
    crc = ~crc;
    while (n-- > 0) crc = table[(crc ^ *p++) & 0xFF] ^ (crc >> 8);
    return ~crc;
}

#define ADLER_MOD 65521u

uint32_t png_adler32(uint32_t adler, const unsigned char *p, size_t n)
{
    uint32_t a = adler & 0xFFFF, b = adler >> 16;
    while (n > 0) {
        /* 5552 bytes at most between reductions keep b below 2^32 */
        size_t m = n < 5552 ? n : 5552;
        n -= m;
        while (m-- > 0) {
            a += *p++;
            b += a;
        }
        a %= ADLER_MOD;
        b %= ADLER_MOD;
    }
    return b << 16 | a;
}

/* The Adler-32 of X followed by Y, from that of X (A1) and that of Y (A2,
 * N2 bytes): each of Y's bytes adds X's sum less the initial 1 to b. */
static uint32_t adler_combine(uint32_t a1, uint32_t a2, size_t n2)
{
    uint32_t s1 = a1 & 0xFFFF, r = (uint32_t)(n2 % ADLER_MOD);
    uint32_t a = (s1 + (a2 & 0xFFFF) + ADLER_MOD - 1) % ADLER_MOD;
    uint32_t b = (uint32_t)(((uint64_t)(a1 >> 16) + (a2 >> 16) +
                             (uint64_t)r * ((s1 + ADLER_MOD - 1) % ADLER_MOD)) % ADLER_MOD);
    return b << 16 | a;
}

/* ------------------------------------------------------------ filtering */

/* PNG's Paeth predictor. A wins when PA is at most the smaller of PB and
 * PC, so one minimum and two selections decide it (ties to A, then B, as
 * the PNG spec orders); compilers turn the selections into conditional
 * moves, which matters because the outcome is unpredictable. */
static inline unsigned paeth(unsigned a, unsigned b, unsigned c)
{
    int p1 = (int)b - (int)c, p2 = (int)a - (int)c;
    int pa = abs(p1), pb = abs(p2), pc = abs(p1 + p2);
    unsigned bc = pb <= pc ? b : c;
    int pbc = pb <= pc ? pb : pc;
    return pa <= pbc ? a : bc;
}

/* The signed magnitude of each residual byte as PNG's heuristic counts it:
 * V below 128, otherwise 256 - V (the byte read as a two's complement
 * value). A lookup costs less than the arithmetic in the row loops. */
static void sabs_table(unsigned char *t)
{
    int v;
    for (v = 0; v < 256; v++) t[v] = (unsigned char)(v < 128 ? v : 256 - v);
}

/* Filter the row CUR (N bytes; PREV the row above, all zeros for the first
 * row) into OUT: the filter type byte, then N bytes. The filter with the
 * least sum of the bytes taken as signed values (SABS, from sabs_table)
 * wins (PNG's recommended heuristic; ties to the lower type). The sums come
 * from passes that store nothing, so no row-sized scratch per filter is
 * needed, and the winner's bytes from one more; the first 3 bytes have no
 * left neighbour (a = c = 0, where Paeth predicts b). Paeth has a loop of
 * its own so that neither loop runs out of registers. */
static void filter_row(const unsigned char *cur, const unsigned char *prev, size_t n,
                       const unsigned char *sabs, unsigned char *out)
{
    unsigned long s0 = 0, s1 = 0, s2 = 0, s3 = 0, s4 = 0, best_sum;
    size_t i, m = n < 3 ? n : 3;
    int best = 0;
    for (i = 0; i < m; i++) {
        unsigned x = cur[i], b = prev[i];
        s0 += sabs[x];
        s1 += sabs[x];
        s2 += sabs[(x - b) & 0xFF];
        s3 += sabs[(x - (b >> 1)) & 0xFF];
        s4 += sabs[(x - b) & 0xFF];
    }
    for (; i < n; i++) {
        unsigned x = cur[i], a = cur[i - 3], b = prev[i];
        s0 += sabs[x];
        s1 += sabs[(x - a) & 0xFF];
        s2 += sabs[(x - b) & 0xFF];
        s3 += sabs[(x - ((a + b) >> 1)) & 0xFF];
    }
    for (i = m; i < n; i++) s4 += sabs[(cur[i] - paeth(cur[i - 3], prev[i], prev[i - 3])) & 0xFF];
    best_sum = s0;
    if (s1 < best_sum) best = 1, best_sum = s1;
    if (s2 < best_sum) best = 2, best_sum = s2;
    if (s3 < best_sum) best = 3, best_sum = s3;
    if (s4 < best_sum) best = 4;
    out[0] = (unsigned char)best;
    out++;
    switch (best) {
    case 0:
        memcpy(out, cur, n);
        break;
    case 1:
        memcpy(out, cur, m);
        for (i = m; i < n; i++) out[i] = (unsigned char)(cur[i] - cur[i - 3]);
        break;
    case 2:
        for (i = 0; i < n; i++) out[i] = (unsigned char)(cur[i] - prev[i]);
        break;
    case 3:
        for (i = 0; i < m; i++) out[i] = (unsigned char)(cur[i] - (prev[i] >> 1));
        for (; i < n; i++) out[i] = (unsigned char)(cur[i] - ((cur[i - 3] + prev[i]) >> 1));
        break;
    default:
        for (i = 0; i < m; i++) out[i] = (unsigned char)(cur[i] - prev[i]);
        for (; i < n; i++) out[i] = (unsigned char)(cur[i] - paeth(cur[i - 3], prev[i], prev[i - 3]));
        break;
    }
}

/* ------------------------------------------------------------ bit output */

typedef struct Bits {
    unsigned char *buf;
    size_t pos, cap;
    uint64_t acc;                   /* pending bits, the first in bit 0 */
    int nacc;                       /* at most 31 between calls */
    int failed;                     /* an allocation failed: output lost */
} Bits;

/* Room for N more bytes: 0, or -1 (and FAILED set) */
static int room(Bits *bw, size_t n)
{
    if (bw->failed) return -1;
    if (bw->cap - bw->pos < n) {
        size_t cap = bw->cap * 2 + n + 64;
        unsigned char *p = cap > bw->cap ? realloc(bw->buf, cap) : NULL;
        if (p == NULL) {
            bw->failed = 1;
            return -1;
        }
        bw->buf = p;
        bw->cap = cap;
    }
    return 0;
}

/* Append the N (at most 16) low bits of V, least significant first (deflate's
 * order for everything but Huffman codes, which come bit-reversed). */
static void put_bits(Bits *bw, uint32_t v, int n)
{
    bw->acc |= (uint64_t)v << bw->nacc;
    bw->nacc += n;
    if (bw->nacc >= 32) {
        if (room(bw, 4) == 0) {
            unsigned char *q = bw->buf + bw->pos;
            q[0] = (unsigned char)bw->acc;
            q[1] = (unsigned char)(bw->acc >> 8);
            q[2] = (unsigned char)(bw->acc >> 16);
            q[3] = (unsigned char)(bw->acc >> 24);
            bw->pos += 4;
        }
        bw->acc >>= 32;
        bw->nacc -= 32;
    }
}

/* Pad with zero bits to a byte boundary and write out the pending bytes. */
static void align_bits(Bits *bw)
{
    while (bw->nacc > 0) {
        if (room(bw, 1) == 0) bw->buf[bw->pos++] = (unsigned char)bw->acc;
        bw->acc >>= 8;
        bw->nacc = bw->nacc > 8 ? bw->nacc - 8 : 0;
    }
    bw->acc = 0;
}

/* ------------------------------------------------------------ Huffman codes */

#define NLITLEN 286                 /* literals, end of block, lengths */
#define NFIXED  288                 /* the fixed code has 2 more, unused ones */
#define NDIST   30
#define NCLEN   19

typedef struct Code {
    uint16_t code[NFIXED];          /* bit-reversed, ready for put_bits */
    uint8_t len[NFIXED];
} Code;

static const uint16_t len_base[29] = { 3, 4, 5, 6, 7, 8, 9, 10, 11, 13, 15, 17, 19, 23, 27, 31,
                                       35, 43, 51, 59, 67, 83, 99, 115, 131, 163, 195, 227, 258 };
static const uint8_t len_extra[29] = { 0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2,
                                       3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5, 0 };
static const uint16_t dist_base[30] = { 1, 2, 3, 4, 5, 7, 9, 13, 17, 25, 33, 49, 65, 97, 129, 193,
                                        257, 385, 513, 769, 1025, 1537, 2049, 3073, 4097, 6145,
                                        8193, 12289, 16385, 24577 };
static const uint8_t dist_extra[30] = { 0, 0, 0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6,
                                        7, 7, 8, 8, 9, 9, 10, 10, 11, 11, 12, 12, 13, 13 };
static const uint8_t clen_order[NCLEN] = { 16, 17, 18, 0, 8, 7, 9, 6, 10, 5, 11, 4, 12, 3, 13, 2,
                                           14, 1, 15 };

static int high_bit(unsigned x)
{
    int k = 0;
    while (x >>= 1) k++;
    return k;
}

/* RFC 1951 §3.2.5: the code of length L (3..258), less 257 */
static int len_code(int l)
{
    unsigned x = (unsigned)(l - MIN_MATCH);
    int k;
    if (x < 8) return (int)x;
    if (l == MAX_MATCH) return 28;
    k = high_bit(x);
    return 4 * (k - 1) + (int)((x >> (k - 2)) & 3);
}

/* the code of distance D (1..32768) */
static int dist_code(int d)
{
    unsigned x = (unsigned)(d - 1);
    int k;
    if (x < 4) return (int)x;
    k = high_bit(x);
    return 2 * k + (int)((x >> (k - 1)) & 1);
}

typedef struct Node {
    uint32_t freq;
    int16_t sym;                    /* a leaf's symbol, or -1 */
    int16_t parent;
} Node;

static int node_cmp(const void *x, const void *y)
{
    const Node *a = x, *b = y;
    if (a->freq != b->freq) return a->freq < b->freq ? -1 : 1;
    return a->sym - b->sym;
}

/* Huffman code lengths LEN for the N symbols of FREQ, none longer than
 * LIMIT. A tree with one used symbol gets a second one (a code of one
 * 1-bit symbol is incomplete, which some decoders refuse). Where the
 * optimal code is too deep, the frequencies are halved (kept above 0) and
 * the code built again: the flatter distribution gives a shallower tree. */
static void build_lengths(const uint32_t *freq, int n, int limit, uint8_t *len)
{
    Node node[2 * NLITLEN];
    uint32_t f[NLITLEN];
    int depth[2 * NLITLEN];
    int i, m = 0, used = 0;
    for (i = 0; i < n; i++) {
        f[i] = freq[i];
        used += f[i] > 0;
        len[i] = 0;
    }
    for (i = 0; used < 2 && i < n; i++)
        if (f[i] == 0) {
            f[i] = 1;
            used++;
        }
    for (;;) {
        int lf = 0, in = 0, next, maxd = 0;
        m = 0;
        for (i = 0; i < n; i++)
            if (f[i] > 0) {
                node[m].freq = f[i];
                node[m].sym = (int16_t)i;
                node[m].parent = -1;
                m++;
            }
        qsort(node, (size_t)m, sizeof node[0], node_cmp);
        /* two queues: the sorted leaves, and the internal nodes, made in
         * increasing order of weight at node[m...] */
        next = m;
        in = m;
        while (next < 2 * m - 1) {
            int pick[2], k;
            for (k = 0; k < 2; k++) {
                if (lf < m && (in >= next || node[lf].freq <= node[in].freq)) pick[k] = lf++;
                else pick[k] = in++;
            }
            node[next].freq = node[pick[0]].freq + node[pick[1]].freq;
            node[next].sym = -1;
            node[next].parent = -1;
            node[pick[0]].parent = node[pick[1]].parent = (int16_t)next;
            next++;
        }
        depth[2 * m - 2] = 0;
        for (i = 2 * m - 3; i >= 0; i--) {
            depth[i] = depth[node[i].parent] + 1;
            if (depth[i] > maxd) maxd = depth[i];
        }
        if (maxd <= limit) break;
        for (i = 0; i < n; i++)
            if (f[i] > 0) f[i] = (f[i] >> 1) | 1;
    }
    for (i = 0; i < m; i++) len[node[i].sym] = (uint8_t)depth[i];
}

/* RFC 1951 §3.2.2: canonical codes from the lengths, bit-reversed */
static void make_codes(const uint8_t *len, int n, uint16_t *code)
{
    int count[16] = { 0 }, next[16], i, b, c = 0;
    for (i = 0; i < n; i++) count[len[i]]++;
    count[0] = 0;
    for (b = 1; b < 16; b++) {
        c = (c + count[b - 1]) << 1;
        next[b] = c;
    }
    for (i = 0; i < n; i++) {
        int l = len[i], v, r = 0;
        if (l == 0) {
            code[i] = 0;
            continue;
        }
        v = next[l]++;
        for (b = 0; b < l; b++) r |= ((v >> b) & 1) << (l - 1 - b);
        code[i] = (uint16_t)r;
    }
}

/* RFC 1951 §3.2.6. All 288 lengths count: the unused 8-bit codes of 286
 * and 287 come before the 9-bit ones in code order. */
static void fixed_code(Code *lit, Code *dist)
{
    int i;
    for (i = 0; i < NFIXED; i++) lit->len[i] = i < 144 ? 8 : i < 256 ? 9 : i < 280 ? 7 : 8;
    for (i = 0; i < NDIST; i++) dist->len[i] = 5;
    make_codes(lit->len, NFIXED, lit->code);
    make_codes(dist->len, NDIST, dist->code);
}

/* The code lengths of a dynamic block as RFC 1951 §3.2.7's run-length
 * symbols: 16 repeats the previous length 3-6 times, 17 and 18 give 3-10
 * and 11-138 zeros. Returns the count; SYM and EXTRA get the symbols and
 * their repeat values. */
static int rle_lengths(const uint8_t *lens, int n, uint8_t *sym, uint8_t *extra)
{
    int i = 0, k = 0;
    while (i < n) {
        int v = lens[i], r = 1;
        while (i + r < n && lens[i + r] == v) r++;
        i += r;
        if (v == 0) {
            while (r >= 11) {
                int q = r < 138 ? r : 138;
                sym[k] = 18;
                extra[k++] = (uint8_t)(q - 11);
                r -= q;
            }
            if (r >= 3) {
                sym[k] = 17;
                extra[k++] = (uint8_t)(r - 3);
                r = 0;
            }
        } else {
            sym[k] = (uint8_t)v;
            extra[k++] = 0;
            r--;
            while (r >= 3) {
                int q = r < 6 ? r : 6;
                sym[k] = 16;
                extra[k++] = (uint8_t)(q - 3);
                r -= q;
            }
        }
        while (r-- > 0) {
            sym[k] = (uint8_t)v;
            extra[k++] = 0;
        }
    }
    return k;
}

/* ------------------------------------------------------------ deflate */

/* The symbols of one block: LL is a literal (0-255) or a match length plus
 * 256 (259-514) with its distance in DIST. */
typedef struct Symbols {
    uint16_t ll[BLOCK_SYMS];
    uint16_t dist[BLOCK_SYMS];
    int n;
    size_t start;                   /* the block's first input byte */
} Symbols;

/* One thread's working memory, reused from band to band. */
typedef struct Scratch {
    unsigned char *filt;            /* the band's filtered rows */
    unsigned char *zero;            /* a row of zeros: the first row's "above" */
    unsigned char sabs[256];        /* see sabs_table */
    int32_t head[HASH_SIZE];        /* the latest position of each hash, or -1 */
    int32_t prev[WSIZE];            /* the position before it with the same hash */
    Symbols sy;
    uint32_t flit[NLITLEN], fdist[NDIST];
} Scratch;

static uint64_t extra_bits(const uint32_t *flit, const uint32_t *fdist)
{
    uint64_t bits = 0;
    int i;
    for (i = 0; i < 29; i++) bits += (uint64_t)flit[257 + i] * len_extra[i];
    for (i = 0; i < NDIST; i++) bits += (uint64_t)fdist[i] * dist_extra[i];
    return bits;
}

static uint64_t code_bits(const uint32_t *freq, const uint8_t *len, int n)
{
    uint64_t bits = 0;
    int i;
    for (i = 0; i < n; i++) bits += (uint64_t)freq[i] * len[i];
    return bits;
}

static void put_symbols(Bits *bw, const Symbols *sy, const Code *lit, const Code *dist)
{
    int i;
    for (i = 0; i < sy->n; i++) {
        int v = sy->ll[i];
        if (v < 256) {
            put_bits(bw, lit->code[v], lit->len[v]);
        } else {
            int l = v - 256, d = sy->dist[i], lc = len_code(l), dc = dist_code(d);
            put_bits(bw, lit->code[257 + lc], lit->len[257 + lc]);
            put_bits(bw, (uint32_t)(l - len_base[lc]), len_extra[lc]);
            put_bits(bw, dist->code[dc], dist->len[dc]);
            put_bits(bw, (uint32_t)(d - dist_base[dc]), dist_extra[dc]);
        }
    }
    put_bits(bw, lit->code[256], lit->len[256]);
}

/* Stored blocks for the N bytes at P; the last one final if FINAL. */
static void put_stored(Bits *bw, const unsigned char *p, size_t n, int final)
{
    do {
        size_t m = n < 65535 ? n : 65535;
        put_bits(bw, final && m == n, 3);
        align_bits(bw);
        if (room(bw, m + 4) == 0) {
            unsigned char *q = bw->buf + bw->pos;
            q[0] = (unsigned char)m;
            q[1] = (unsigned char)(m >> 8);
            q[2] = (unsigned char)~m;
            q[3] = (unsigned char)(~m >> 8);
            memcpy(q + 4, p, m);
            bw->pos += m + 4;
        }
        p += m;
        n -= m;
    } while (n > 0);
}

/* Write the block of the symbols in S->sy, covering the input bytes IN from
 * S->sy.start to END, in the cheapest of the three block types. */
static void put_block(Bits *bw, Scratch *s, const unsigned char *in, size_t end, int final)
{
    Symbols *sy = &s->sy;
    Code lit, dist, flit, fdist, cl;
    uint8_t seq[NLITLEN + NDIST], rsym[NLITLEN + NDIST], rext[NLITLEN + NDIST];
    uint32_t fcl[NCLEN] = { 0 };
    int i, nlit = NLITLEN, ndist = NDIST, nclen = NCLEN, nrle;
    uint64_t extra, dyn, fix, stored;
    size_t nin = end - sy->start;

    memset(s->flit, 0, sizeof s->flit);
    memset(s->fdist, 0, sizeof s->fdist);
    for (i = 0; i < sy->n; i++) {
        int v = sy->ll[i];
        if (v < 256) {
            s->flit[v]++;
        } else {
            s->flit[257 + len_code(v - 256)]++;
            s->fdist[dist_code(sy->dist[i])]++;
        }
    }
    s->flit[256] = 1;
    build_lengths(s->flit, NLITLEN, 15, lit.len);
    build_lengths(s->fdist, NDIST, 15, dist.len);
    while (nlit > 257 && lit.len[nlit - 1] == 0) nlit--;
    while (ndist > 1 && dist.len[ndist - 1] == 0) ndist--;
    memcpy(seq, lit.len, (size_t)nlit);
    memcpy(seq + nlit, dist.len, (size_t)ndist);
    nrle = rle_lengths(seq, nlit + ndist, rsym, rext);
    for (i = 0; i < nrle; i++) fcl[rsym[i]]++;
    build_lengths(fcl, NCLEN, 7, cl.len);
    while (nclen > 4 && cl.len[clen_order[nclen - 1]] == 0) nclen--;

    extra = extra_bits(s->flit, s->fdist);
    dyn = 3 + 5 + 5 + 4 + 3 * (uint64_t)nclen + code_bits(fcl, cl.len, NCLEN) +
          2 * (uint64_t)fcl[16] + 3 * (uint64_t)fcl[17] + 7 * (uint64_t)fcl[18] +
          code_bits(s->flit, lit.len, NLITLEN) + code_bits(s->fdist, dist.len, NDIST) + extra;
    fixed_code(&flit, &fdist);
    fix = 3 + code_bits(s->flit, flit.len, NLITLEN) + code_bits(s->fdist, fdist.len, NDIST) + extra;
    stored = 8 * ((uint64_t)nin + 5 * (nin / 65535 + 1)) + 7;

    if (stored < dyn && stored < fix) {
        put_stored(bw, in + sy->start, nin, final);
    } else if (fix <= dyn) {
        put_bits(bw, (uint32_t)(final | 1 << 1), 3);
        put_symbols(bw, sy, &flit, &fdist);
    } else {
        put_bits(bw, (uint32_t)(final | 2 << 1), 3);
        put_bits(bw, (uint32_t)(nlit - 257), 5);
        put_bits(bw, (uint32_t)(ndist - 1), 5);
        put_bits(bw, (uint32_t)(nclen - 4), 4);
        for (i = 0; i < nclen; i++) put_bits(bw, cl.len[clen_order[i]], 3);
        make_codes(cl.len, NCLEN, cl.code);
        for (i = 0; i < nrle; i++) {
            int v = rsym[i];
            put_bits(bw, cl.code[v], cl.len[v]);
            if (v == 16) put_bits(bw, rext[i], 2);
            else if (v == 17) put_bits(bw, rext[i], 3);
            else if (v == 18) put_bits(bw, rext[i], 7);
        }
        make_codes(lit.len, NLITLEN, lit.code);
        make_codes(dist.len, NDIST, dist.code);
        put_symbols(bw, sy, &lit, &dist);
    }
    sy->n = 0;
    sy->start = end;
}

static uint32_t hash3(const unsigned char *p)
{
    uint32_t v = (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16;
    return (v * 2654435761u) >> (32 - HASH_BITS);
}

/* Enter position I (with 3 bytes after it) in the chains; returns the
 * previous position of its hash, or -1. */
static int32_t insert(Scratch *s, const unsigned char *in, size_t i)
{
    uint32_t h = hash3(in + i);
    int32_t old = s->head[h];
    s->prev[i & WMASK] = old;
    s->head[h] = (int32_t)i;
    return old;
}

/* How many of the first LIMIT bytes at P and Q are equal. Eight at a time
 * while they agree (memcpy: no alignment assumed); where eight differ, a
 * little-endian GCC or Clang build counts the equal bytes from the lowest
 * set bit of their XOR, anything else (and -DGRID_NO_SIMD) byte by byte. */
static int match_length(const unsigned char *p, const unsigned char *q, int limit)
{
    int l = 0;
    while (l + 8 <= limit) {
        uint64_t x, y;
        memcpy(&x, p + l, 8);
        memcpy(&y, q + l, 8);
        if (x != y) {
#if defined(__GNUC__) && defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__ && \
    !defined(GRID_NO_SIMD)
            return l + (__builtin_ctzll(x ^ y) >> 3);
#else
            break;
#endif
        }
        l += 8;
    }
    while (l < limit && p[l] == q[l]) l++;
    return l;
}

/* The longest match for position I of the N bytes at IN longer than BEST,
 * among the chain from CAND: its length (0 if none) and distance *DIST. */
static int longest_match(const Scratch *s, const unsigned char *in, size_t n, size_t i,
                         int32_t cand, int best, int *dist)
{
    const unsigned char *p = in + i;
    int limit = n - i < MAX_MATCH ? (int)(n - i) : MAX_MATCH;
    int chain = best >= GOOD_LEN ? MAX_CHAIN / 4 : MAX_CHAIN, found = 0;
    if (limit < MIN_MATCH || best >= limit) return 0;
    while (cand >= 0 && i - (size_t)cand <= WSIZE && chain-- > 0) {
        const unsigned char *q = in + cand;
        int32_t next = s->prev[cand & WMASK];
        if (q[best] == p[best] && q[0] == p[0] && q[1] == p[1]) {
            int l = match_length(p, q, limit);
            if (l > best) {
                best = l;
                found = 1;
                *dist = (int)(i - (size_t)cand);
                if (l >= NICE_LEN || l >= limit) break;
            }
        }
        /* a link that does not go back was overwritten by a newer position */
        if (next >= cand) break;
        cand = next;
    }
    if (!found || (best == MIN_MATCH && *dist > TOO_FAR)) return 0;
    return best;
}

static void emit(Bits *bw, Scratch *s, const unsigned char *in, size_t at, int ll, int dist)
{
    Symbols *sy = &s->sy;
    if (sy->n == BLOCK_SYMS) put_block(bw, s, in, at, 0);
    sy->ll[sy->n] = (uint16_t)ll;
    sy->dist[sy->n] = (uint16_t)dist;
    sy->n++;
}

/* Deflate the N bytes at IN into BW: blocks ending with a final one if
 * LAST, otherwise with an empty stored block (byte-aligned, not final). */
static void deflate_band(Bits *bw, Scratch *s, const unsigned char *in, size_t n, int last)
{
    size_t i = 0;
    int have = 0, plen = 0, pdist = 0;
    memset(s->head, 0xFF, sizeof s->head);
    s->sy.n = 0;
    s->sy.start = 0;
    while (i < n) {
        int len = 0, dist = 0;
        int32_t cand = i + MIN_MATCH <= n ? insert(s, in, i) : -1;
        if (!(have && plen >= LAZY_LEN)) len = longest_match(s, in, n, i, cand, have ? plen : MIN_MATCH - 1, &dist);
        if (have && len <= plen) {
            size_t end = i - 1 + (size_t)plen;
            emit(bw, s, in, i - 1, 256 + plen, pdist);
            for (i++; i < end; i++)
                if (i + MIN_MATCH <= n) insert(s, in, i);
            have = 0;
            continue;
        }
        if (have) emit(bw, s, in, i - 1, in[i - 1], 0);
        if (len >= MIN_MATCH) {
            have = 1;
            plen = len;
            pdist = dist;
        } else {
            have = 0;
            emit(bw, s, in, i, in[i], 0);
        }
        i++;
    }
    /* no match is pending here: one at I has 3 bytes, so the loop ran on */
    put_block(bw, s, in, n, last);
    if (!last) put_stored(bw, in, 0, 0);
    align_bits(bw);
}

/* ------------------------------------------------------------ bands, threads */

typedef struct Band {
    unsigned char *z;               /* the band's deflate stream (malloc'd) */
    size_t zlen, nraw;              /* its size, and the filtered bytes it holds */
    uint32_t adler;
    int done;
} Band;

typedef struct Job {
    const unsigned char *rgb;
    size_t rowbytes;                /* 3 * width */
    int h, rows_per_band, nbands, next;
    Band *band;
    pthread_mutex_t mu;
} Job;

typedef struct Worker {
    Job *job;
} Worker;

static void encode_band(Job *jb, Scratch *s, int k)
{
    Band *b = &jb->band[k];
    int y0 = k * jb->rows_per_band, y1 = y0 + jb->rows_per_band, y;
    size_t rb = jb->rowbytes, n;
    Bits bw;
    if (y1 > jb->h) y1 = jb->h;
    for (y = y0; y < y1; y++) {
        const unsigned char *cur = jb->rgb + (size_t)y * rb;
        filter_row(cur, y > 0 ? cur - rb : s->zero, rb, s->sabs, s->filt + (size_t)(y - y0) * (rb + 1));
    }
    n = (size_t)(y1 - y0) * (rb + 1);
    memset(&bw, 0, sizeof bw);
    bw.cap = n / 4 + 1024;
    bw.buf = malloc(bw.cap);
    if (bw.buf == NULL) return;
    deflate_band(&bw, s, s->filt, n, k == jb->nbands - 1);
    if (bw.failed) {
        free(bw.buf);
        return;
    }
    b->z = bw.buf;
    b->zlen = bw.pos;
    b->nraw = n;
    b->adler = png_adler32(1, s->filt, n);
    b->done = 1;
}

/* A worker takes the next band until none is left; a worker whose scratch
 * cannot be allocated takes none (the bands it leaves go to the others, and
 * png_encode fails only if some band is left undone). */
static void *worker(void *arg)
{
    Job *jb = ((Worker *)arg)->job;
    size_t n = (size_t)jb->rows_per_band * (jb->rowbytes + 1);
    Scratch *s = malloc(sizeof *s);
    if (s == NULL) return NULL;
    sabs_table(s->sabs);
    s->filt = malloc(n);
    s->zero = calloc(jb->rowbytes, 1);
    if (s->filt != NULL && s->zero != NULL) {
        for (;;) {
            int k;
            pthread_mutex_lock(&jb->mu);
            k = jb->next < jb->nbands ? jb->next++ : -1;
            pthread_mutex_unlock(&jb->mu);
            if (k < 0) break;
            encode_band(jb, s, k);
        }
    }
    free(s->filt);
    free(s->zero);
    free(s);
    return NULL;
}

static unsigned char *put_u32(unsigned char *q, uint32_t v)
{
    q[0] = (unsigned char)(v >> 24);
    q[1] = (unsigned char)(v >> 16);
    q[2] = (unsigned char)(v >> 8);
    q[3] = (unsigned char)v;
    return q + 4;
}

/* A chunk of type TYPE with the N bytes of data already at Q + 8: its
 * length, type and CRC around them. Returns the end of the chunk. */
static unsigned char *seal_chunk(unsigned char *q, const char *type, size_t n)
{
    put_u32(q, (uint32_t)n);
    memcpy(q + 4, type, 4);
    return put_u32(q + 8 + n, png_crc32(0, q + 4, n + 4));
}

int png_encode(const unsigned char *rgb, int w, int h, int threads, unsigned char **out, size_t *len)
{
    static const unsigned char sig[8] = { 137, 'P', 'N', 'G', '\r', '\n', 26, '\n' };
    Job jb;
    Worker wk[PAR_MAX];
    size_t zlen, nchunks, total, done, rb;
    uint32_t adler = 1;
    unsigned char *png = NULL, *q, *zs;
    int k, nw, rc = -1;

    *out = NULL;
    *len = 0;
    if (w < 1 || h < 1 || (size_t)w > ((size_t)-1 - 1) / 12) {
        errno = EINVAL;
        return -1;
    }
    memset(&jb, 0, sizeof jb);
    rb = (size_t)w * 3;
    jb.rgb = rgb;
    jb.rowbytes = rb;
    jb.h = h;
    jb.rows_per_band = PNG_BAND_BYTES / (rb + 1) > 0 ? (int)(PNG_BAND_BYTES / (rb + 1)) : 1;
    if (jb.rows_per_band > h) jb.rows_per_band = h;
    jb.nbands = (h - 1) / jb.rows_per_band + 1;
    jb.band = calloc((size_t)jb.nbands, sizeof *jb.band);
    if (jb.band == NULL) {
        errno = ENOMEM;
        return -1;
    }
    if (pthread_mutex_init(&jb.mu, NULL) != 0) {
        free(jb.band);
        errno = ENOMEM;
        return -1;
    }
    nw = threads < 1 ? 1 : threads;
    if (nw > PAR_MAX) nw = PAR_MAX;
    if (nw > jb.nbands) nw = jb.nbands;
    for (k = 0; k < nw; k++) wk[k].job = &jb;
    par_run(worker, wk, sizeof wk[0], nw);

    zlen = 2 + 4;                   /* zlib header and Adler-32 */
    for (k = 0; k < jb.nbands; k++) {
        if (!jb.band[k].done) goto out;
        zlen += jb.band[k].zlen;
        adler = k == 0 ? jb.band[k].adler : adler_combine(adler, jb.band[k].adler, jb.band[k].nraw);
    }
    nchunks = (zlen + PNG_IDAT_MAX - 1) / PNG_IDAT_MAX;
    total = 8 + 25 + zlen + 12 * nchunks + 12;
    png = malloc(total);
    if (png == NULL) goto out;

    memcpy(png, sig, 8);
    q = put_u32(png + 16, (uint32_t)w);
    q = put_u32(q, (uint32_t)h);
    memcpy(q, "\x08\x02\x00\x00\x00", 5);   /* 8 bits, RGB, deflate, filters, no interlace */
    q = seal_chunk(png + 8, "IHDR", 13);

    /* the zlib stream, laid out after room for the IDAT headers, then moved
     * forward piece by piece between them (each move lands before its source) */
    zs = q + 12 * nchunks;
    zs[0] = 0x78;                   /* deflate, 32 KB window */
    zs[1] = 0x9C;                   /* default level, no dictionary; CMF*256+FLG is 0 mod 31 */
    done = 2;
    for (k = 0; k < jb.nbands; k++) {
        memcpy(zs + done, jb.band[k].z, jb.band[k].zlen);
        done += jb.band[k].zlen;
    }
    put_u32(zs + done, adler);
    for (done = 0; done < zlen; done += PNG_IDAT_MAX) {
        size_t m = zlen - done < PNG_IDAT_MAX ? zlen - done : PNG_IDAT_MAX;
        memmove(q + 8, zs + done, m);
        q = seal_chunk(q, "IDAT", m);
    }
    q = seal_chunk(q, "IEND", 0);
    *out = png;
    *len = (size_t)(q - png);
    rc = 0;
out:
    pthread_mutex_destroy(&jb.mu);
    for (k = 0; k < jb.nbands; k++) free(jb.band[k].z);
    free(jb.band);
    if (rc != 0) errno = ENOMEM;
    return rc;
}
