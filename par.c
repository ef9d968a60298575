/* par.c - see par.h. */
#include "par.h"

#include <pthread.h>

void par_run(void *(*fn)(void *), void *parts, size_t size, int n)
{
    pthread_t tid[PAR_MAX];
    int started[PAR_MAX], m = n < PAR_MAX ? n : PAR_MAX, k;
    char *p = parts;
    for (k = 1; k < m; k++) started[k] = pthread_create(&tid[k], NULL, fn, p + (size_t)k * size) == 0;
    fn(p);
    for (k = m; k < n; k++) fn(p + (size_t)k * size);
    for (k = 1; k < m; k++) {
        if (started[k]) pthread_join(tid[k], NULL);
        else fn(p + (size_t)k * size);
    }
}
