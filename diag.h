/* diag.h - paths in messages (SPEC §4): written as given, control bytes
 * escaped, so that one message stays one line. The scene reader's messages
 * and raytracer.c's both print paths through it. */
#ifndef DIAG_H
#define DIAG_H

#include <stdio.h>

/* PATH to F, byte for byte, except that each control byte (below 0x20, and
 * 0x7f) is written \xNN (two lower-case hex digits); no quote marks added. */
void diag_path(FILE *f, const char *path);

#endif
