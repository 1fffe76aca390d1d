# Fuzz harnesses of the C bundle: smo_replay's reader (fuzz_replay) and smo_restore (fuzz_restore).
#
#   make -C tests/fuzz BUNDLE=DIR            gcc form: both harnesses linked with the bundle's `make sanitize`
#                                            objects (libsmo_san.a: -fsanitize=address,undefined), driven by
#                                            fuzz_main.c (deterministic seeded mutations; what pytest runs)
#   make -C tests/fuzz BUNDLE=DIR run RUNS=N seeded run of N mutations per harness (default 2000)
#   make -C tests/fuzz BUNDLE=DIR libfuzzer  clang form (Debian package clang): the harnesses built with
#                                            -fsanitize=fuzzer,address,undefined from the bundle's sources
#   make -C tests/fuzz BUNDLE=DIR fuzz SECONDS=600   run both libFuzzer harnesses on copies of the corpus
#
# BUNDLE is a directory made by `platoon-smo codegen` (absolute, or relative to tests/fuzz); the programs
# go to BUNDLE/fuzz/.  The committed corpus (corpus/replay: CSV files for a bundle at dt = 0.001 s of the
# default model; corpus/restore: edits of a fresh checkpoint) is never written: libFuzzer grows a copy.

BUNDLE ?= $(error set BUNDLE=DIR, a bundle made by platoon-smo codegen)
OUT = $(BUNDLE)/fuzz
CC ?= cc
CLANG ?= clang
RUNS ?= 2000
SEED ?= 1
SECONDS ?= 600
HERE := $(dir $(abspath $(lastword $(MAKEFILE_LIST))))
SAN = -std=c99 -O1 -g -Wall -Wextra -Werror -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all
# the bundle's library sources (every smo_*.c but the two programs), for the clang form
LIB_SRC = $(filter-out %/smo_replay.c %/smo_selftest.c,$(wildcard $(BUNDLE)/smo_*.c))
LIBFUZZER = -std=c99 -O1 -g -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all -Wno-unused-parameter
ENV = ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1

.PHONY: all run libfuzzer fuzz

all: $(OUT)/fuzz_replay $(OUT)/fuzz_restore

$(BUNDLE)/libsmo_san.a: FORCE
	$(MAKE) -s -C $(BUNDLE) libsmo_san.a

FORCE:

$(OUT)/fuzz_replay: $(HERE)fuzz_replay.c $(HERE)fuzz_main.c $(BUNDLE)/libsmo_san.a $(BUNDLE)/smo_replay.c
	mkdir -p $(OUT)
	$(CC) $(SAN) -I$(BUNDLE) $(HERE)fuzz_replay.c $(HERE)fuzz_main.c $(BUNDLE)/libsmo_san.a -lm -o $@

$(OUT)/fuzz_restore: $(HERE)fuzz_restore.c $(HERE)fuzz_main.c $(BUNDLE)/libsmo_san.a
	mkdir -p $(OUT)
	$(CC) $(SAN) -I$(BUNDLE) $(HERE)fuzz_restore.c $(HERE)fuzz_main.c $(BUNDLE)/libsmo_san.a -lm -o $@

run: all
	$(ENV) $(OUT)/fuzz_replay --mutate $(SEED) $(RUNS) $(HERE)corpus/replay/*
	$(ENV) $(OUT)/fuzz_restore --mutate $(SEED) $(RUNS) $(HERE)corpus/restore/*

libfuzzer: $(OUT)/libfuzz_replay $(OUT)/libfuzz_restore

$(OUT)/libfuzz_replay: $(HERE)fuzz_replay.c $(LIB_SRC)
	mkdir -p $(OUT)
	$(CLANG) $(LIBFUZZER) -I$(BUNDLE) $(HERE)fuzz_replay.c $(LIB_SRC) -lm -o $@

$(OUT)/libfuzz_restore: $(HERE)fuzz_restore.c $(LIB_SRC)
	mkdir -p $(OUT)
	$(CLANG) $(LIBFUZZER) -I$(BUNDLE) $(HERE)fuzz_restore.c $(LIB_SRC) -lm -o $@

fuzz: libfuzzer
	mkdir -p $(OUT)/corpus_replay $(OUT)/corpus_restore
	cp -n $(HERE)corpus/replay/* $(OUT)/corpus_replay/
	cp -n $(HERE)corpus/restore/* $(OUT)/corpus_restore/
	cd $(OUT) && $(ENV) ./libfuzz_replay -max_total_time=$(SECONDS) -max_len=16384 corpus_replay
	cd $(OUT) && $(ENV) ./libfuzz_restore -max_total_time=$(SECONDS) corpus_restore
