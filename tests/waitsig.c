/* tests/waitsig.c - run a command and say how it ended, for the signal cases
 * of run.sh (SPEC §2): a shell's status 130 could also be exit(130), so
 * this tells death by a signal from an exit.
 *
 *   waitsig COMMAND [ARG...]
 *
 * Starts COMMAND with SIGHUP, SIGINT, SIGPIPE and SIGTERM at their default
 * actions and unblocked (a shell's background job would ignore SIGINT),
 * waits for it, and prints "signal NAME" (or "signal N") or "exit N" on
 * stdout. Exit 0 when it could run and wait for it, 2 when not. */
#define _POSIX_C_SOURCE 200809L
#include <errno.h>
#include <signal.h>
#include <stdio.h>
#include <string.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

static const struct {
    int         sig;
    const char *name;
} names[] = {{SIGHUP, "HUP"}, {SIGINT, "INT"}, {SIGPIPE, "PIPE"}, {SIGTERM, "TERM"},
             {SIGKILL, "KILL"}, {SIGSEGV, "SEGV"}, {SIGBUS, "BUS"}, {SIGABRT, "ABRT"}};

int main(int argc, char **argv)
{
    sigset_t none;
    pid_t pid;
    int status;
    size_t k;
    if (argc < 2) {
        fputs("usage: waitsig COMMAND [ARG...]\n", stderr);
        return 2;
    }
    fflush(stdout);
    pid = fork();
    if (pid < 0) {
        perror("waitsig: fork");
        return 2;
    }
    if (pid == 0) {
        for (k = 0; k < 4; k++) signal(names[k].sig, SIG_DFL);
        sigemptyset(&none);
        sigprocmask(SIG_SETMASK, &none, NULL);
        execvp(argv[1], argv + 1);
        fprintf(stderr, "waitsig: cannot run %s: %s\n", argv[1], strerror(errno));
        _exit(127);
    }
    while (waitpid(pid, &status, 0) < 0) {
        if (errno != EINTR) {
            perror("waitsig: waitpid");
            return 2;
        }
    }
    if (WIFSIGNALED(status)) {
        int s = WTERMSIG(status);
        for (k = 0; k < sizeof names / sizeof names[0]; k++)
            if (names[k].sig == s) break;
        if (k < sizeof names / sizeof names[0]) printf("signal %s\n", names[k].name);
        else printf("signal %d\n", s);
    } else {
        printf("exit %d\n", WEXITSTATUS(status));
    }
    return 0;
}
