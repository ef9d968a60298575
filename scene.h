/* scene.h - read a scene file into flat arrays (SPEC §3, §4). */
#ifndef SCENE_H
#define SCENE_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

#define SCENE_MAX_PIXELS  (1L << 28)  /* §4: width * height */
#define SCENE_MAX_COORD   1e18        /* §3: larger magnitudes are errors */
#define SCENE_MAX_ERRORS  20          /* §4: then "too many errors" */
#define SCENE_MAX_WARNINGS 20

typedef struct Material {
    double ambient[3], diffuse[3], specular[3], reflection[3], attenuation[3];
    double spec_exp, refr_index;
    int    transparent;              /* §7: some attenuation channel < 1 */
    int    reflective;               /* reflection != (0 0 0) */
    int    specular_on;              /* specular != (0 0 0) */
    int32_t index;                   /* as written in the M entry */
} Material;

typedef struct Camera {
    int32_t index;                   /* as written: names the output file */
    double pos[3], gaze[3], up[3];   /* as written */
    double left, right, bottom, top, distance, near_clip, far_clip;
} Camera;

typedef struct Light {
    double pos[3], intensity[3];
} Light;

typedef struct Scene {
    int32_t  width, height, max_depth;
    double   background[3], ambient[3];

    uint32_t  nmat;                  /* sorted by index; S/T refer to slots */
    Material *mat;
    uint32_t  ncam;                  /* in file order */
    Camera   *cam;
    uint32_t  nlight;
    Light    *light;

    /* Spheres, in file order: double, so that the §6 offset of 2^-30 of the
     * sphere's magnitude is meaningful. */
    uint32_t  nsph;
    double   *sph_x, *sph_y, *sph_z, *sph_r;
    uint32_t *sph_mat;               /* material slot */
    uint32_t *sph_order;             /* triangles written before it (§6 ties) */

    /* Triangles, in file order, zero-area ones dropped: 9 floats each
     * (v1, v2, v3), the layout the intersection loop reads. */
    uint32_t  ntri;
    float    *tri_v;
    uint32_t *tri_mat;
} Scene;

/* Read PATH into *sc, a big file on up to THREADS threads (the Scene and
 * the messages do not depend on how many). Errors, and warnings unless
 * QUIET, go to DIAG as "PATH:LINE: error: ...". Returns 0 and the caller
 * owns *sc (scene_free), or -1 with *sc freed and zeroed. */
int  scene_load(Scene *sc, const char *path, FILE *diag, int quiet, int threads);

/* The same from a buffer of LEN bytes (no terminator needed; may hold NULs,
 * which are reported). NAME is the PATH of the messages. */
int  scene_parse(Scene *sc, const char *name, const char *buf, size_t len,
                 FILE *diag, int quiet, int threads);

/* scene_parse's answer, the messages too, with the text read as
 * scene_load reads a file on one thread: in pieces of PIECE bytes (from 1;
 * the buffer doubles while a line is longer), in short reads of varying
 * length. For the tests, which compare the two on every text. */
int  scene_parse_pieces(Scene *sc, const char *name, const char *buf, size_t len,
                        FILE *diag, int quiet, size_t piece);

/* The same, but what is read again after the line pass (the lines of
 * undefined materials) is AGAIN[0..AGAIN_LEN): a file that changed in
 * between. For the tests. */
int  scene_parse_changed(Scene *sc, const char *name, const char *buf, size_t len,
                         const char *again, size_t again_len, FILE *diag, int quiet,
                         size_t piece);

void scene_free(Scene *sc);          /* safe on a zeroed or half-built Scene */

/* §3 number syntax and conversion, exposed for the unit tests: parses the
 * number at S (ending at a blank, '(', ')', ',', '#', CR, LF or NUL) into
 * *out; returns the number of bytes consumed, 0 if S holds no valid number,
 * -1 if it overflows a double. */
int  scene_read_number(const char *s, double *out);

#endif
