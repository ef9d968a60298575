/* trace.h - primary rays, shading and the rendering of rows (SPEC §5, §7). */
#ifndef TRACE_H
#define TRACE_H

#include <stdint.h>

#include "grid.h"
#include "scene.h"
#include "vec.h"

#define TRACE_MAX_NESTING 20000     /* §7: deeper traces return 0 */

#define TRACE_MAX_SPP  256          /* §9: samples per pixel, at most */
#define TRACE_MAX_SIDE 16           /* its square root */

/* §9: k when SPP is a perfect square k * k from 1 to TRACE_MAX_SPP, else 0 */
static inline int trace_spp_side(long spp)
{
    int k;
    for (k = 1; k <= TRACE_MAX_SIDE; k++)
        if ((long)k * k == spp) return k;
    return 0;
}

/* A camera ready for rendering: the §5 basis and image plane, and the §9
 * sample grid. */
typedef struct View {
    const Camera *cam;
    int    width, height;
    int    side;                    /* §9's k: k * k samples a pixel */
    Vec3   e, g, u, v;              /* position, unit gaze, right, up */
} View;

/* SPP: samples per pixel, one trace_spp_side accepts. */
void view_init(View *view, const Scene *sc, const Camera *cam, int spp);

/* The unit direction of the primary ray of sample (a, b), 0 <= a, b <
 * view->side, of pixel (i, j), row 0 on top (§5, §9); (0, 0) at one sample
 * a pixel is its centre. */
Vec3 view_ray(const View *view, int i, int j, int a, int b);

/* Rows go to the threads in bands of TRACE_BAND: shading works on tiles
 * of pixels that many rows high. */
#define TRACE_BAND 8

/* Render rows [y0, y1) of VIEW into RGB (width * 3 bytes a row, row y0
 * first). Reads SC and G only. Adds the rays it issued (§1: primary,
 * reflected, refracted, shadow; every sample's) to *RAYS. A pixel of several
 * samples is their mean (§9), summed in one order, sample row by sample
 * row, left to right, so its bytes do not depend on how rows are split. */
void trace_rows(const Scene *sc, const Grid *g, const View *view, int y0, int y1,
                unsigned char *rgb, uint64_t *rays);

/* The radiance of one pixel, before clamping: the mean of its samples in
 * trace_rows' order, each traced alone (for the tests). */
Vec3 trace_pixel(const Scene *sc, const Grid *g, const View *view, int i, int j,
                 uint64_t *rays);

/* §2: radiance to a byte: clamped to [0, 255], rounded half up, NaN to 0. */
static inline unsigned char trace_to_byte(double L)
{
    if (!(L > 0)) return 0;
    if (L >= 255) return 255;
    return (unsigned char)floor(L + 0.5);
}

#endif
