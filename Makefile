# raytracer - see README.md. Pure C99 and POSIX threads.
CC      ?= cc
CFLAGS  ?= -O2
override CFLAGS += -std=c99 -pedantic -Wall -Wextra -ffp-contract=off
LDLIBS   = -lm -lpthread
GRIDOBJS = grid_build.o grid_skips.o grid_place.o grid_order.o grid_walk.o grid_bundle.o
SCENE_OBJS = scene.o scene_lex.o scene_read.o
OBJS     = raytracer.o $(SCENE_OBJS) $(GRIDOBJS) trace.o ppm.o png.o mem.o par.o diag.o
LIBOBJS  = $(SCENE_OBJS) $(GRIDOBJS) trace.o ppm.o png.o mem.o par.o diag.o
TESTS    = tests/test_scene tests/test_trace tests/test_mem tests/test_png
TOOLS    = tests/waitsig tests/downsample tests/raytracer_hooks

all: raytracer ppmdiff

raytracer: $(OBJS)
	$(CC) $(CFLAGS) $(LDFLAGS) -o $@ $(OBJS) $(LDLIBS)

raytracer.o: raytracer.c diag.h grid.h mem.h ppm.h scene.h trace.h vec.h
scene.o: scene.c mem.h scene.h scene_impl.h vec.h
scene_lex.o: scene_lex.c diag.h scene.h scene_impl.h
scene_read.o: scene_read.c mem.h par.h scene.h scene_impl.h
GRID_H = grid.h scene.h vec.h
grid_build.o: grid_build.c grid_impl.h kernel.h $(GRID_H) mem.h par.h
grid_skips.o: grid_skips.c grid_impl.h kernel.h $(GRID_H) mem.h par.h
grid_place.o: grid_place.c grid_impl.h kernel.h $(GRID_H) mem.h
grid_order.o: grid_order.c grid_impl.h kernel.h $(GRID_H) mem.h par.h
grid_walk.o: grid_walk.c grid_walk.h grid_impl.h kernel.h $(GRID_H)
grid_bundle.o: grid_bundle.c grid_walk.h grid_impl.h kernel.h $(GRID_H)
trace.o: trace.c trace.h grid.h scene.h vec.h
ppm.o: ppm.c ppm.h png.h
png.o: png.c png.h par.h
mem.o: mem.c mem.h
par.o: par.c par.h
diag.o: diag.c diag.h

# -Wshadow: a test's own nfail or ncheck would hide check.h's counters
tests/test_%: tests/test_%.c $(LIBOBJS) tests/check.h tests/same_scene.h grid_impl.h kernel.h png.h
	$(CC) $(CFLAGS) -Wshadow -I. $(LDFLAGS) -o $@ $< $(LIBOBJS) $(LDLIBS)

# the program with the test hooks, for the cases of tests/run.sh that act
# inside a window: the reader's (scene_read.c, SCENE_TEST_HOOKS: change a
# scene file while it is read) and ppm.c's (PPM_TEST_HOOKS: a signal while
# a temporary file is open); never installed, never the program tested otherwise
tests/scene_read_hooks.o: scene_read.c mem.h par.h scene.h scene_impl.h
	$(CC) $(CFLAGS) -DSCENE_TEST_HOOKS -c -o $@ scene_read.c
tests/ppm_hooks.o: ppm.c ppm.h png.h
	$(CC) $(CFLAGS) -DPPM_TEST_HOOKS -c -o $@ ppm.c
HOOK_OBJS = $(filter-out scene_read.o ppm.o,$(OBJS)) tests/scene_read_hooks.o tests/ppm_hooks.o
tests/raytracer_hooks: $(HOOK_OBJS)
	$(CC) $(CFLAGS) $(LDFLAGS) -o $@ $(HOOK_OBJS) $(LDLIBS)

ppmdiff: ppmdiff.c
	$(CC) $(CFLAGS) $(LDFLAGS) -o $@ ppmdiff.c -lm

tests/waitsig: tests/waitsig.c
	$(CC) $(CFLAGS) $(LDFLAGS) -o $@ tests/waitsig.c

tests/downsample: tests/downsample.c
	$(CC) $(CFLAGS) $(LDFLAGS) -o $@ tests/downsample.c $(LDLIBS)

test: raytracer ppmdiff $(TESTS) $(TOOLS)
	sh tests/run.sh ./raytracer

# The whole test loop again in build directories of their own, so the normal
# build is left alone: under the sanitizers (build/asan, build/tsan; UBSan
# stops at the first report; ulimit -v cases are skipped, since ASan and
# TSan reserve more address space than they allow), and on the portable
# build (build/portable: -DGRID_NO_SIMD, the triangle tests one at a time,
# as on machines without SSE2).
SAN_FLAGS_asan = -fsanitize=address,undefined -fno-sanitize-recover=all
SAN_FLAGS_tsan = -fsanitize=thread
LOOP_CFLAGS_asan     = -O1 -g -fno-omit-frame-pointer $(SAN_FLAGS_asan)
LOOP_CFLAGS_tsan     = -O1 -g -fno-omit-frame-pointer $(SAN_FLAGS_tsan)
LOOP_CFLAGS_portable = -O2 -DGRID_NO_SIMD
LOOP_ENV_asan = SKIP_ULIMIT_V=1
LOOP_ENV_tsan = SKIP_ULIMIT_V=1
LOOP_SOURCES  = *.c *.h Makefile tests
# bench's sources (for the include), not bench/out's generated scenes
LOOP_BENCH    = bench/Makefile.inc bench/*.c bench/*.sh

sanitize: build/asan
tsan: build/tsan
portable: build/portable
build/asan build/tsan build/portable: FORCE
	rm -rf $@ && mkdir -p $@/bench && cp -R $(LOOP_SOURCES) $@/ && cp $(LOOP_BENCH) $@/bench/
	rm -rf $@/tests/fuzz/corpus $@/tests/fuzz/artifacts
	$(MAKE) -C $@ clean
	$(LOOP_ENV_$(@F)) $(MAKE) -C $@ test CFLAGS='$(LOOP_CFLAGS_$(@F))' LDFLAGS='$(SAN_FLAGS_$(@F))'

# valgrind's memcheck on a small scene: no leak, no error
valgrind: raytracer
	valgrind --leak-check=full --show-leak-kinds=all --errors-for-leak-kinds=all \
		--error-exitcode=99 -q ./raytracer -o /tmp tests/scenes/p09_glass_sphere.txt \
		tests/invalid/duplicate_m.txt tests/invalid/nul_byte.txt; test $$? -eq 1
	valgrind --leak-check=full --show-leak-kinds=all --errors-for-leak-kinds=all \
		--error-exitcode=99 -q ./raytracer -j2 -o /tmp tests/scenes/p16_multi_cam.txt

FORCE:

include bench/Makefile.inc
include tests/fuzz/Makefile.inc

clean:
	rm -f raytracer ppmdiff $(OBJS) $(TESTS) $(TOOLS) tests/scene_read_hooks.o tests/ppm_hooks.o bench/gen bench/rss tests/fuzz/fuzz_scene
	rm -rf build

.PHONY: all test clean sanitize tsan portable valgrind FORCE
