/*
 * smo_selftest.c -- exercises every function of smo_api.h, including the error paths, so that
 * `make sanitize` runs all of the C under -fsanitize=address,undefined.  Exit status 0 = pass;
 * each failed check prints one line naming it.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "smo_api.h"

static int failures = 0;

#define CHECK(cond, what)                                   \
    do {                                                    \
        if (!(cond)) {                                      \
            printf("FAIL %s (line %d)\n", what, __LINE__);  \
            ++failures;                                     \
        }                                                   \
    } while (0)

#define NSTEP 2000

int main(void) {
    smo_config cfg, bad;
    smo_state a, b, snap;
    smo_output out, keep, outs[NSTEP];
    double xt0[SMO_NXT], z0[SMO_H + 1], y[SMO_P], u[SMO_NU];
    double U[NSTEP * SMO_NU], Y[NSTEP * SMO_P];
    double s[SMO_NS], ev[SMO_NEV];
    int dims[9], j, k, rc;
    long done = -1;

    memset(xt0, 0, sizeof xt0);
    memset(z0, 0, sizeof z0);
    smo_default_config(&cfg);
    CHECK(smo_check_config(&cfg) == SMO_OK, "default config valid");
    bad = cfg;
    bad.rho[0] = -1.0;
    CHECK(smo_check_config(&bad) == SMO_ERR_CONFIG, "negative rho rejected");
    bad = cfg;
    bad.ratio[0] = NAN;
    CHECK(smo_init(&a, &bad, xt0, z0) == SMO_ERR_CONFIG, "NaN ratio rejected by init");
    bad = cfg;
    bad.threshold_mode = 7;
    CHECK(smo_check_config(&bad) == SMO_ERR_CONFIG, "bad mode rejected");
    CHECK(smo_check_config(NULL) == SMO_ERR_NULL, "NULL config");
    CHECK(smo_init(NULL, &cfg, xt0, z0) == SMO_ERR_NULL, "NULL state");
    xt0[0] = INFINITY;
    CHECK(smo_init(&a, &cfg, xt0, z0) == SMO_ERR_NONFINITE, "non-finite xtilde0");
    xt0[0] = 0.0;
    CHECK(smo_init(&a, &cfg, xt0, z0) == SMO_OK, "init");

    for (k = 0; k < NSTEP; ++k) {
        U[SMO_NU * k] = 0.3 * sin(0.01 * k);
        U[SMO_NU * k + 1] = 0.2 * cos(0.013 * k);
        for (j = 0; j < SMO_P; ++j) Y[SMO_P * k + j] = 0.5 * sin(0.002 * k * (j + 1)) + 0.01 * j;
    }
    CHECK(smo_init_from_measurement(&b, &cfg, Y) == SMO_OK, "init from measurement");
    CHECK(smo_run(&a, NSTEP, U, Y, outs, &done) == SMO_OK && done == NSTEP, "run");
    CHECK(smo_run(&b, NSTEP, U, Y, NULL, NULL) == SMO_OK, "run without outputs");
    CHECK(smo_run(&b, -1, U, Y, NULL, &done) == SMO_ERR_ARG, "negative n");
    CHECK(fabs(outs[NSTEP - 1].t - (NSTEP - 1) * SMO_DT) <= 1e-12, "time stamps");

    /* non-finite input: error code, state and output untouched */
    for (j = 0; j < SMO_P; ++j) y[j] = Y[j];
    for (j = 0; j < SMO_NU; ++j) u[j] = U[j];
    memcpy(&snap, &a, sizeof a);
    memset(&keep, 0x5a, sizeof keep);
    memcpy(&out, &keep, sizeof out);
    y[SMO_P - 1] = NAN;
    CHECK(smo_step(&a, u, y, &out) == SMO_ERR_NONFINITE, "NaN measurement");
    y[SMO_P - 1] = Y[SMO_P - 1];
    u[0] = -INFINITY;
    CHECK(smo_step(&a, u, y, &out) == SMO_ERR_NONFINITE, "-Inf input");
    CHECK(memcmp(&snap, &a, sizeof a) == 0, "state untouched on error");
    CHECK(memcmp(&keep, &out, sizeof out) == 0, "output untouched on error");
    u[0] = U[0];
    CHECK(smo_step(&a, NULL, y, &out) == SMO_ERR_NULL, "NULL input");

    /* checkpoint round trip; a copied state continues identically */
    CHECK(smo_get_internal(&a, s, ev) == SMO_OK, "get internal");
    CHECK(smo_set_internal(&b, s, ev) == SMO_OK, "set internal");
    s[0] = NAN;
    CHECK(smo_set_internal(&b, s, ev) == SMO_ERR_NONFINITE, "set internal rejects NaN");
    memcpy(&snap, &a, sizeof a);
    rc = smo_step(&a, u, y, &out);
    CHECK(rc == SMO_OK, "step");
    memcpy(&keep, &out, sizeof out);
    CHECK(smo_step(&snap, u, y, &out) == SMO_OK && memcmp(&keep, &out, sizeof out) == 0, "copy is independent");

    smo_dims(dims);
    CHECK(dims[0] == SMO_P && dims[5] == SMO_NS && dims[8] == SMO_NU, "dims");
    CHECK(smo_sizeof_state() == sizeof(smo_state) && smo_sizeof_output() == sizeof(smo_output), "sizes");
    CHECK(smo_sample_time() == SMO_DT, "sample time");
    CHECK(strcmp(smo_strerror(SMO_ERR_NONFINITE), smo_strerror(12345)) != 0, "strerror");

    printf("smo_selftest: %s (%d failure%s)\n", failures ? "FAILED" : "passed", failures, failures == 1 ? "" : "s");
    return failures ? 1 : 0;
}
