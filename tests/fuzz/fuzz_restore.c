/*
 * fuzz_restore.c -- fuzz target for smo_restore: checkpoint bytes edited at will.
 *
 * Input: one control byte, then edits of three bytes each (offset high, offset low, value).  The target
 * makes four valid checkpoints once (default configuration in the window phase and armed, no limits with
 * stuck detection, and one saved inside a gap), takes the one the control byte names (bits 0-1), XORs each
 * edit's value into the byte at its offset (modulo sizeof(smo_state)) and, if bit 2 is set, recomputes the
 * checksum (FNV-1a, as smo_api.c) so that the field checks, not the checksum, must catch the edit.  The
 * input means the same for every design although the layout differs: edit nothing = a valid checkpoint.
 *
 * Checked (abort() on a breach): a refused checkpoint leaves the target state untouched; an accepted one
 * passes smo_check_state, and 64 samples of smo_update (healthy, NaN, huge, implausible) each return SMO_OK
 * (or SMO_ERR_ARG with the state untouched once the counter is exhausted) and keep it valid and saveable.
 *
 * Entry point: LLVMFuzzerTestOneInput (libFuzzer's; fuzz_main.c drives it without libFuzzer).
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "smo_api.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

#define NSEED 4
#define NRUN 64

static smo_state seeds[NSEED];
static double Y0[SMO_P], YS[SMO_P]; /* centre and width of the default plausibility box */

static uint32_t fnv1a(const smo_state *st) {
    const unsigned char *b = (const unsigned char *)st;
    size_t i, skip0 = offsetof(smo_state, checksum), skip1 = skip0 + sizeof st->checksum;
    uint32_t h = 2166136261u;
    for (i = 0; i < sizeof *st; ++i) {
        if (i >= skip0 && i < skip1) continue;
        h ^= b[i];
        h *= 16777619u;
    }
    return h;
}

/* a plausible sample k of a smooth drive (near the centre of the default plausibility box) */
static void sample(int k, double u[SMO_NU], double y[SMO_P]) {
    int j;
    for (j = 0; j < SMO_NU; ++j) u[j] = 0.1 * sin(0.01 * k + j);
    for (j = 0; j < SMO_P; ++j) y[j] = Y0[j] + 1e-5 * sin(0.003 * k + j) * YS[j];
}

static void make_seeds(void) {
    smo_config cfg;
    smo_state st;
    double u[SMO_NU], y[SMO_P];
    int i, j, k, n[NSEED];
    smo_default_config(&cfg);
    for (j = 0; j < SMO_P; ++j) {
        Y0[j] = 0.5 * (cfg.y_lo[j] + cfg.y_hi[j]);
        YS[j] = cfg.y_hi[j] - cfg.y_lo[j];
    }
    n[0] = 10;
    n[1] = 1 + cfg.n_window + cfg.n_hold + 50; /* armed */
    n[2] = 200;
    n[3] = 300;
    for (i = 0; i < NSEED; ++i) {
        smo_default_config(&cfg);
        if (i == 2) {
            for (j = 0; j < SMO_NU; ++j) cfg.u_lo[j] = -INFINITY, cfg.u_hi[j] = INFINITY;
            for (j = 0; j < SMO_P; ++j) cfg.y_lo[j] = -INFINITY, cfg.y_hi[j] = INFINITY;
            cfg.n_stuck = 3;
        }
        if (i == 3) cfg.n_short = 20;
        sample(0, u, y);
        if (smo_init_from_measurement(&st, &cfg, y) != SMO_OK) abort();
        for (k = 1; k < n[i]; ++k) {
            sample(k, u, y);
            if (i == 3 && k > 280) y[0] = NAN; /* saved inside a gap */
            if (smo_update(&st, u, y, 0) != SMO_OK) abort();
        }
        if (smo_save(&st, &seeds[i]) != SMO_OK) abort();
    }
}

static long n_refused, n_accepted, n_exhausted; /* printed at exit with FUZZ_STATS=1 */

static void print_stats(void) {
    fprintf(stderr, "fuzz_restore: refused %ld, accepted %ld (counter exhausted in %ld)\n", n_refused, n_accepted,
            n_exhausted);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    static int ready;
    smo_state ck, st, before;
    unsigned char *b = (unsigned char *)&ck;
    double u[SMO_NU], y[SMO_P];
    size_t i;
    int k, rc;
    if (!ready) {
        make_seeds();
        ready = 1;
        if (getenv("FUZZ_STATS")) atexit(print_stats);
    }
    if (size == 0) return 0;
    memcpy(&ck, &seeds[data[0] % NSEED], sizeof ck);
    for (i = 1; i + 2 < size; i += 3) b[(((size_t)data[i] << 8) | data[i + 1]) % sizeof ck] ^= data[i + 2];
    if (data[0] & 4) {
        ck.checksum = 0;
        ck.checksum = fnv1a(&ck);
    }
    memset(&st, 0x5a, sizeof st);
    memcpy(&before, &st, sizeof st);
    rc = smo_restore(&st, &ck);
    if (rc != SMO_OK) {
        if (rc != SMO_ERR_CHECKPOINT || memcmp(&st, &before, sizeof st) != 0) abort();
        n_refused += 1;
        return 0;
    }
    n_accepted += 1;
    if (smo_check_state(&st) != SMO_OK) abort();
    for (k = 0; k < NRUN; ++k) {
        sample(k, u, y);
        if (k % 7 == 3) y[k % SMO_P] = NAN;
        if (k % 11 == 5) u[0] = 1e300;
        if (k % 13 == 8) y[0] = -1e308;
        memcpy(&before, &st, sizeof st);
        rc = smo_update(&st, u, y, 0);
        if (rc == SMO_ERR_ARG && memcmp(&st, &before, sizeof st) == 0) { /* counter exhausted */
            n_exhausted += 1;
            break;
        }
        if (rc != SMO_OK || smo_check_state(&st) != SMO_OK) abort();
    }
    if (smo_save(&st, &ck) != SMO_OK) abort();
    return 0;
}
