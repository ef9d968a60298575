/* diag.c - see diag.h. */
#include "diag.h"

#include <string.h>

void diag_path(FILE *f, const char *path)
{
    const unsigned char *p = (const unsigned char *)path;
    for (;;) {
        size_t n = 0;
        while (p[n] >= 0x20 && p[n] != 0x7f) n++;        /* a run written as it is */
        if (n > 0) fwrite(p, 1, n, f);
        p += n;
        if (*p == '\0') break;
        fprintf(f, "\\x%02x", *p++);
    }
}
