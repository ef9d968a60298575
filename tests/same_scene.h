/* tests/same_scene.h - two Scenes compared bit for bit, for the unit tests
 * and the fuzz harness (both compare the reader's two ways of reading a
 * text: whole, and in pieces). */
#ifndef SAME_SCENE_H
#define SAME_SCENE_H

#include <string.h>

#include "scene.h"

/* N bytes at P and Q are the same (empty arrays may be NULL) */
static int same_bytes(const void *p, const void *q, size_t n)
{
    return n == 0 || memcmp(p, q, n) == 0;
}

/* A and B hold the same scene, bit for bit */
static int same_scene(const Scene *a, const Scene *b)
{
    return a->width == b->width && a->height == b->height && a->max_depth == b->max_depth &&
           same_bytes(a->background, b->background, sizeof a->background) &&
           same_bytes(a->ambient, b->ambient, sizeof a->ambient) && a->nmat == b->nmat &&
           a->ncam == b->ncam && a->nlight == b->nlight && a->nsph == b->nsph && a->ntri == b->ntri &&
           same_bytes(a->mat, b->mat, a->nmat * sizeof *a->mat) &&
           same_bytes(a->cam, b->cam, a->ncam * sizeof *a->cam) &&
           same_bytes(a->light, b->light, a->nlight * sizeof *a->light) &&
           same_bytes(a->sph_x, b->sph_x, a->nsph * sizeof *a->sph_x) &&
           same_bytes(a->sph_y, b->sph_y, a->nsph * sizeof *a->sph_y) &&
           same_bytes(a->sph_z, b->sph_z, a->nsph * sizeof *a->sph_z) &&
           same_bytes(a->sph_r, b->sph_r, a->nsph * sizeof *a->sph_r) &&
           same_bytes(a->sph_mat, b->sph_mat, a->nsph * sizeof *a->sph_mat) &&
           same_bytes(a->sph_order, b->sph_order, a->nsph * sizeof *a->sph_order) &&
           same_bytes(a->tri_v, b->tri_v, 9 * (size_t)a->ntri * sizeof *a->tri_v) &&
           same_bytes(a->tri_mat, b->tri_mat, a->ntri * sizeof *a->tri_mat);
}

#endif
