/*
 * fuzz_replay.c -- fuzz target for smo_replay's reader: any bytes as a CSV file.
 *
 * The bytes go to replay_stream() (smo_replay.c, included without its main) in both modes, policy and
 * --raw.  Besides what the sanitizers catch, the target checks smo_replay's contract and abort()s if it
 * breaks: the exit status is 0, 1 or 2; status 0 writes nothing on stderr; a refusal (1 or 2) writes
 * exactly one line on stderr, and that line names a line number, an empty file or a file without rows.
 *
 * Entry point: LLVMFuzzerTestOneInput (libFuzzer's; fuzz_main.c drives it without libFuzzer).
 */
#define _POSIX_C_SOURCE 200809L
#define SMO_REPLAY_NO_MAIN
#include "smo_replay.c"

#include <stddef.h>
#include <stdint.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static void check_messages(int status, const char *err, size_t len) {
    size_t i, lines = 0;
    for (i = 0; i < len; ++i) lines += err[i] == '\n';
    if (status != 0 && status != 1 && status != 2) abort();
    if (status == 0 && len != 0) abort();
    if (status != 0) {
        if (lines != 1 || err[len - 1] != '\n') abort();
        if (!strstr(err, " line ") && !strstr(err, "is empty") && !strstr(err, "no usable data rows")) abort();
    }
}

static long n_status[3]; /* inputs by exit status, printed at exit with FUZZ_STATS=1 */

static void print_stats(void) {
    fprintf(stderr, "fuzz_replay: exit status 0: %ld, 1: %ld, 2: %ld (both modes)\n", n_status[0], n_status[1],
            n_status[2]);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    static FILE *sink;
    smo_config cfg;
    int raw;
    if (!sink) {
        sink = fopen("/dev/null", "w");
        if (!sink) abort();
        if (getenv("FUZZ_STATS")) atexit(print_stats);
    }
    smo_default_config(&cfg);
    for (raw = 0; raw < 2; ++raw) {
        char *err = NULL;
        size_t len = 0;
        FILE *in = size ? fmemopen((void *)data, size, "r") : fopen("/dev/null", "r");
        FILE *es = open_memstream(&err, &len);
        int status;
        if (!in || !es) abort();
        status = replay_stream(in, "fuzz", raw, &cfg, sink, es);
        fclose(in);
        fclose(es);
        check_messages(status, err, len);
        n_status[status] += 1;
        free(err);
    }
    return 0;
}
