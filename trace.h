/* trace.h - primary rays, shading and the rendering of rows (SPEC §5, §7). */
#ifndef TRACE_H
#define TRACE_H

#include <stdint.h>

#include "grid.h"
#include "scene.h"
#include "vec.h"

#define TRACE_MAX_NESTING 20000     /* §7: deeper traces return 0 */

/* A camera ready for rendering: the §5 basis and image plane. */
typedef struct View {
    const Camera *cam;
    int    width, height;
    Vec3   e, g, u, v;              /* position, unit gaze, right, up */
} View;

void view_init(View *view, const Scene *sc, const Camera *cam);

/* The unit direction of the primary ray through pixel (i, j), row 0 on top. */
Vec3 view_ray(const View *view, int i, int j);

/* Rows go to the threads in bands of TRACE_BAND: shading works on tiles
 * of pixels that many rows high. */
#define TRACE_BAND 8

/* Render rows [y0, y1) of VIEW into RGB (width * 3 bytes a row, row y0
 * first). Reads SC and G only. Adds the rays it issued (§1: primary,
 * reflected, refracted, shadow) to *RAYS. */
void trace_rows(const Scene *sc, const Grid *g, const View *view, int y0, int y1,
                unsigned char *rgb, uint64_t *rays);

/* The radiance of one pixel, before clamping (for the tests). */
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
