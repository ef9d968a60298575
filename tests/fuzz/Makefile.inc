# tests/fuzz/Makefile.inc - the fuzz harness of the scene reader (README.md
# beside this file); `include tests/fuzz/Makefile.inc` in the top-level Makefile.
#   make fuzz [FUZZ_SECONDS=60] [FUZZ_CC=clang]
# Needs clang with libFuzzer (Debian 12: apt-get install clang libclang-rt-14-dev). The corpus,
# tests/fuzz/corpus/, is seeded from tests/scenes/ and tests/invalid/ (new
# seeds are copied in on every run, nothing is overwritten) and merged down to
# the inputs that add coverage after it; a crash, hang or failed invariant
# stops the run and is written to tests/fuzz/artifacts/.
FUZZ_CC      ?= clang
FUZZ_SECONDS ?= 60
FUZZ_CFLAGS  = -std=c99 -g -O1 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all
FUZZ_LIMITS  = -max_len=65536 -timeout=10 -rss_limit_mb=2048
FUZZ_OPTS    = $(FUZZ_LIMITS) -dict=tests/fuzz/scene.dict \
               -artifact_prefix=tests/fuzz/artifacts/ -print_final_stats=1

FUZZ_SOURCES = scene.c scene_lex.c scene_read.c diag.c mem.c par.c
tests/fuzz/fuzz_scene: tests/fuzz/fuzz_scene.c tests/same_scene.h $(FUZZ_SOURCES) diag.h scene.h scene_impl.h mem.h par.h vec.h
	$(FUZZ_CC) $(FUZZ_CFLAGS) -I. -o $@ tests/fuzz/fuzz_scene.c $(FUZZ_SOURCES) -lm -lpthread

fuzz: tests/fuzz/fuzz_scene
	@mkdir -p tests/fuzz/corpus tests/fuzz/artifacts
	@for f in tests/scenes/*.txt tests/invalid/*.txt; do \
	    d=tests/fuzz/corpus/seed_$$(basename "$$(dirname "$$f")")_$$(basename "$$f"); \
	    [ -e "$$d" ] || cp "$$f" "$$d"; \
	done
	tests/fuzz/fuzz_scene $(FUZZ_OPTS) -max_total_time=$(FUZZ_SECONDS) tests/fuzz/corpus
	@# libFuzzer keeps every input it ever added: keep those that add coverage
	rm -rf tests/fuzz/corpus.new && mkdir tests/fuzz/corpus.new
	tests/fuzz/fuzz_scene -merge=1 $(FUZZ_LIMITS) \
	    tests/fuzz/corpus.new tests/fuzz/corpus 2>tests/fuzz/artifacts/merge.log
	rm -rf tests/fuzz/corpus && mv tests/fuzz/corpus.new tests/fuzz/corpus

.PHONY: fuzz
