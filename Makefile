# raytracer - see README.md. Pure C99 and POSIX threads.
CC      ?= cc
CFLAGS  ?= -O2
CFLAGS  += -std=c99 -pedantic -Wall -Wextra
LDLIBS   = -lm -lpthread
OBJS     = raytracer.o scene.o grid.o trace.o ppm.o mem.o
LIBOBJS  = scene.o grid.o trace.o ppm.o mem.o
TESTS    = tests/test_scene tests/test_trace
TOOLS    = tests/ppmdiff

all: raytracer

raytracer: $(OBJS)
	$(CC) $(CFLAGS) $(LDFLAGS) -o $@ $(OBJS) $(LDLIBS)

raytracer.o: raytracer.c grid.h mem.h ppm.h scene.h trace.h vec.h
scene.o: scene.c mem.h scene.h vec.h
grid.o: grid.c grid.h mem.h scene.h vec.h
trace.o: trace.c trace.h grid.h scene.h vec.h
ppm.o: ppm.c ppm.h
mem.o: mem.c mem.h

tests/test_%: tests/test_%.c $(LIBOBJS) tests/check.h
	$(CC) $(CFLAGS) -I. $(LDFLAGS) -o $@ $< $(LIBOBJS) $(LDLIBS)

tests/ppmdiff: tests/ppmdiff.c
	$(CC) $(CFLAGS) $(LDFLAGS) -o $@ tests/ppmdiff.c $(LDLIBS)

test: raytracer $(TESTS) $(TOOLS)
	sh tests/run.sh ./raytracer

include bench/Makefile.inc

clean:
	rm -f raytracer $(OBJS) $(TESTS) $(TOOLS) bench/gen bench/rss

.PHONY: all test clean
