/* rss.c - run a command, then report its wall time and peak memory (bench/bench.sh).
 *
 *   bench/rss CMD [ARG...]
 *
 * Prints one line on stderr after CMD ends:
 *   wall=S.SSS maxrss_kb=N status=N
 * status is CMD's exit status, or 128 + the signal that killed it, or 127 if
 * it could not be run; rss exits with the same status. */
#define _DEFAULT_SOURCE   /* wait4 is BSD, not POSIX; glibc hides it without this */
#include <errno.h>
#include <signal.h>
#include <stdio.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/time.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + ts.tv_nsec * 1e-9;
}

int main(int argc, char **argv)
{
    struct rusage ru;
    pid_t pid, w;
    int st = 0, status;
    long kb;
    double t0, t1;
    if (argc < 2) {
        fprintf(stderr, "usage: rss CMD [ARG...]\n");
        return 2;
    }
    fflush(stderr);
    t0 = now();
    pid = fork();
    if (pid < 0) {
        fprintf(stderr, "rss: error: fork: %s\n", strerror(errno));
        return 127;
    }
    if (pid == 0) {
        execvp(argv[1], argv + 1);
        fprintf(stderr, "rss: error: cannot run '%s': %s\n", argv[1], strerror(errno));
        _exit(127);
    }
    memset(&ru, 0, sizeof ru);
    do
        w = wait4(pid, &st, 0, &ru);
    while (w < 0 && errno == EINTR);
    t1 = now();
    if (w < 0) {
        fprintf(stderr, "rss: error: wait4: %s\n", strerror(errno));
        return 127;
    }
    status = WIFEXITED(st) ? WEXITSTATUS(st) : WIFSIGNALED(st) ? 128 + WTERMSIG(st) : 127;
    kb = (long)ru.ru_maxrss;
#ifdef __APPLE__
    kb /= 1024;       /* bytes there, kilobytes on Linux and the BSDs */
#endif
    if (fprintf(stderr, "wall=%.3f maxrss_kb=%ld status=%d\n", t1 - t0, kb, status) < 0)
        return status ? status : 1;
    return status;
}
