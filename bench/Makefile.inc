# bench/Makefile.inc - benchmark rules (bench/bench.sh); `include bench/Makefile.inc`
# in the top-level Makefile, which provides CC, CFLAGS and the raytracer target.
#   make bench [SCALE=0.1] [RUNS=3] [THREADS=N] [EMBREE_REF=path]
#              [BASELINE=path | BASELINE_REV=git-revision]   (the environment carries these)
bench/gen: bench/gen.c
	$(CC) $(CFLAGS) $(LDFLAGS) -o $@ bench/gen.c -lm
bench/rss: bench/rss.c
	$(CC) $(CFLAGS) $(LDFLAGS) -o $@ bench/rss.c
bench: raytracer bench/gen bench/rss
	SCALE='$(SCALE)' RUNS='$(RUNS)' THREADS='$(THREADS)' sh bench/bench.sh ./raytracer
.PHONY: bench
