/*
 * fuzz_main.c -- a deterministic driver for a libFuzzer-style target, without libFuzzer (gcc only).
 *
 * Usage: fuzz_X [--mutate SEED N] [--write I FILE] CORPUS_FILE...
 *
 * Runs the target on every corpus file, then on N inputs made from them by seeded mutations (splitmix64 of
 * SEED: bit flips, interesting bytes, inserted, deleted, duplicated and spliced ranges, long runs of one
 * byte, and CSV fields replaced by tokens such as nan, 1e308 or 5e-324).  Input i depends only on SEED, i and the corpus, so a finding reproduces: the driver writes the
 * input it was running to fuzz-crash.bin on SIGABRT / SIGSEGV, and --write I FILE writes input I without
 * running anything.  Prints one summary line; exit 0 if no target call aborted.
 */
#define _POSIX_C_SOURCE 200809L
#include <fcntl.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

#define MAX_LEN 16384
#define MAX_FILES 256

static uint8_t cur[MAX_LEN];
static volatile size_t cur_len;
static volatile long cur_index = -1;

static uint64_t splitmix64(uint64_t *s) {
    uint64_t z = (*s += 0x9e3779b97f4a7c15ULL);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
}

static size_t below(uint64_t *s, size_t n) { return n ? (size_t)(splitmix64(s) % n) : 0; }

static void on_signal(int sig) {
    char msg[64] = "fuzz: input written to fuzz-crash.bin (mutation ", digits[24];
    size_t k = strlen(msg), d = 0;
    long i = cur_index;
    ssize_t w;
    int fd = open("fuzz-crash.bin", O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (fd >= 0) {
        w = write(fd, cur, cur_len);
        close(fd);
    }
    if (i < 0) msg[k++] = '-', i = 1; /* a corpus file itself */
    do digits[d++] = (char)('0' + i % 10), i /= 10; while (i && d < sizeof digits);
    while (d && k + 3 < sizeof msg) msg[k++] = digits[--d];
    msg[k++] = ')';
    msg[k++] = '\n';
    w = write(2, msg, k);
    (void)w;
    signal(sig, SIG_DFL);
    raise(sig);
}

static uint8_t *load(const char *path, size_t *len) {
    FILE *fp = fopen(path, "rb");
    uint8_t *buf = malloc(MAX_LEN);
    if (!fp || !buf) {
        fprintf(stderr, "fuzz: cannot read '%s'\n", path);
        exit(2);
    }
    *len = fread(buf, 1, MAX_LEN, fp);
    fclose(fp);
    return buf;
}

/* input i of the mutation stream into cur */
static void mutate(uint64_t seed, long i, uint8_t *const *files, const size_t *lens, int nfiles) {
    static const char *const tokens[] = {"nan", "-nan", "inf", "-inf", "1e308", "-1e308", "1e300", "1e999", "5e-324",
                                         "-0", "0x1p-1074", "1e9", "", "  ", "1,2", "\n"};
    static const uint8_t interesting[] = {0, 0xff, 0x7f, 0x80, '\n', '\r', ',', ' ', '-', '+', '.', 'e', '9', '0',
                                          'n', 'a', 'i', 'f'};
    uint64_t s = seed * 0x100000001b3ULL ^ (uint64_t)i;
    int f = (int)below(&s, (size_t)nfiles), m, nm = 1 + (int)below(&s, 8);
    size_t len = lens[f];
    memcpy(cur, files[f], len);
    for (m = 0; m < nm; ++m) {
        size_t at = below(&s, len + 1), n = 1 + below(&s, 64);
        switch (below(&s, 10)) {
        case 0: /* flip a bit */
            if (len) cur[below(&s, len)] ^= (uint8_t)(1u << below(&s, 8));
            break;
        case 1: /* an interesting byte */
            if (len) cur[below(&s, len)] = interesting[below(&s, sizeof interesting)];
            break;
        case 2: /* a random byte */
            if (len) cur[below(&s, len)] = (uint8_t)splitmix64(&s);
            break;
        case 3: /* insert an interesting byte */
            if (len < MAX_LEN) {
                memmove(cur + at + 1, cur + at, len - at);
                cur[at] = interesting[below(&s, sizeof interesting)];
                ++len;
            }
            break;
        case 4: /* delete a range */
            if (at < len) {
                if (n > len - at) n = len - at;
                memmove(cur + at, cur + at + n, len - at - n);
                len -= n;
            }
            break;
        case 5: /* duplicate a range (longer lines, repeated rows) */
            if (at < len) {
                if (n > len - at) n = len - at;
                if (len + n <= MAX_LEN) {
                    memmove(cur + at + n, cur + at, len - at);
                    len += n;
                }
            }
            break;
        case 6: { /* a long run of one byte (beyond the line buffer) */
            size_t run = 3000 + below(&s, 3000);
            uint8_t c = interesting[below(&s, sizeof interesting)];
            if (len + run <= MAX_LEN) {
                memmove(cur + at + run, cur + at, len - at);
                memset(cur + at, c, run);
                len += run;
            }
            break;
        }
        case 7:
        case 8: { /* replace the field around `at` (bytes between , or a line end) by a token */
            const char *tok = tokens[below(&s, sizeof tokens / sizeof *tokens)];
            size_t b0 = at, b1 = at, tl = strlen(tok);
            while (b0 > 0 && cur[b0 - 1] != ',' && cur[b0 - 1] != '\n') --b0;
            while (b1 < len && cur[b1] != ',' && cur[b1] != '\n' && cur[b1] != '\r') ++b1;
            if (len - (b1 - b0) + tl <= MAX_LEN) {
                memmove(cur + b0 + tl, cur + b1, len - b1);
                memcpy(cur + b0, tok, tl);
                len = len - (b1 - b0) + tl;
            }
            break;
        }
        default: { /* splice a range of another corpus file over this one */
            int g = (int)below(&s, (size_t)nfiles);
            size_t from = below(&s, lens[g] + 1);
            if (n > lens[g] - from) n = lens[g] - from;
            if (at + n > len) n = len - at;
            memcpy(cur + at, files[g] + from, n);
            break;
        }
        }
    }
    cur_len = len;
}

int main(int argc, char **argv) {
    uint8_t *files[MAX_FILES];
    size_t lens[MAX_FILES];
    uint64_t seed = 0;
    long n = 0, i, write_i = -1;
    const char *write_to = 0;
    int a = 1, nfiles = 0;
    while (a < argc && strncmp(argv[a], "--", 2) == 0) {
        if (strcmp(argv[a], "--mutate") == 0 && a + 2 < argc) {
            seed = strtoull(argv[a + 1], 0, 10);
            n = strtol(argv[a + 2], 0, 10);
            a += 3;
        } else if (strcmp(argv[a], "--write") == 0 && a + 2 < argc) {
            write_i = strtol(argv[a + 1], 0, 10);
            write_to = argv[a + 2];
            a += 3;
        } else {
            fprintf(stderr, "usage: %s [--mutate SEED N] [--write I FILE] CORPUS_FILE...\n", argv[0]);
            return 2;
        }
    }
    for (; a < argc && nfiles < MAX_FILES; ++a, ++nfiles) files[nfiles] = load(argv[a], &lens[nfiles]);
    if (nfiles == 0) {
        fprintf(stderr, "%s: no corpus files\n", argv[0]);
        return 2;
    }
    if (write_to) {
        FILE *fp = fopen(write_to, "wb");
        mutate(seed, write_i, files, lens, nfiles);
        if (!fp || fwrite(cur, 1, cur_len, fp) != cur_len) return 2;
        fclose(fp);
        return 0;
    }
    signal(SIGABRT, on_signal);
    signal(SIGSEGV, on_signal);
    for (i = 0; i < nfiles; ++i) {
        memcpy(cur, files[i], lens[i]);
        cur_len = lens[i];
        LLVMFuzzerTestOneInput(cur, cur_len);
    }
    for (i = 0; i < n; ++i) {
        cur_index = i;
        mutate(seed, i, files, lens, nfiles);
        LLVMFuzzerTestOneInput(cur, cur_len);
    }
    printf("%s: %d corpus files and %ld mutations (seed %llu): no finding\n", argv[0], nfiles, n,
           (unsigned long long)seed);
    for (i = 0; i < nfiles; ++i) free(files[i]);
    return 0;
}
