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

static smo_config cfg, bad;
static smo_state a, b, snap, ckpt, ckpt2;
static smo_output out, keep, outs[NSTEP];
static double U[NSTEP * SMO_NU], Y[NSTEP * SMO_P];

/* shared by the checks below, in the order main runs them */
static double xt0[SMO_NXT], z0[SMO_H + 1], y[SMO_P], u[SMO_NU];
static double s[SMO_NS], ev[SMO_NEV], s2[SMO_NS], ev2[SMO_NEV];
static long done = -1;

/* the configuration and the initialisations */
static void check_config_and_init(void) {
    memset(xt0, 0, sizeof xt0);
    memset(z0, 0, sizeof z0);
    CHECK(smo_default_config(NULL) == SMO_ERR_NULL, "default config NULL");
    CHECK(smo_default_config(&cfg) == SMO_OK, "default config");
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
    bad = cfg;
    bad.y_lo[0] = bad.y_hi[0];
    CHECK(smo_check_config(&bad) == SMO_ERR_CONFIG, "empty plausibility range rejected");
    bad = cfg;
    bad.u_hi[1] = NAN;
    CHECK(smo_check_config(&bad) == SMO_ERR_CONFIG, "NaN limit rejected");
    bad = cfg;
    bad.n_hold = -1;
    CHECK(smo_check_config(&bad) == SMO_ERR_CONFIG, "negative hold rejected");
    CHECK(smo_check_config(NULL) == SMO_ERR_NULL, "NULL config");
    CHECK(smo_init(NULL, &cfg, xt0, z0) == SMO_ERR_NULL, "NULL state");
    xt0[0] = INFINITY;
    CHECK(smo_init(&a, &cfg, xt0, z0) == SMO_ERR_NONFINITE, "non-finite xtilde0");
    xt0[0] = 0.0;
    CHECK(smo_init(&a, &cfg, xt0, z0) == SMO_OK, "init");
}

/* padding zeroed: two inits of the same data compare equal */
static void check_padding_and_runs(void) {
    int j, k;
    memset(&b, 0xa5, sizeof b);
    CHECK(smo_init(&b, &cfg, xt0, z0) == SMO_OK && memcmp(&a, &b, sizeof a) == 0, "equal states memcmp-equal");

    for (k = 0; k < NSTEP; ++k) {
        U[SMO_NU * k] = 0.3 * sin(0.01 * k);
        U[SMO_NU * k + 1] = 0.2 * cos(0.013 * k);
        for (j = 0; j < SMO_P; ++j) Y[SMO_P * k + j] = 0.5 * sin(0.002 * k * (j + 1)) + 0.01 * j;
    }
    CHECK(smo_init_from_measurement(&b, &cfg, Y) == SMO_OK, "init from measurement");
    CHECK(smo_run(&a, NSTEP, U, Y, outs, &done) == SMO_OK && done == NSTEP, "run");
    CHECK(smo_run(&b, NSTEP, U, Y, NULL, NULL) == SMO_OK, "run without outputs");
    CHECK(smo_run(&b, -1, U, Y, NULL, &done) == SMO_ERR_ARG, "negative n");
    CHECK(fabs(outs[NSTEP - 1].t - (NSTEP - 1) * SMO_DT) <= 1e-12 && outs[NSTEP - 1].k == NSTEP - 1, "time stamps");
}

/* non-finite and implausible input: error code, state and output untouched */
static void check_bad_input(void) {
    int j;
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
    u[0] = 1e300;
    CHECK(smo_step(&a, u, y, &out) == SMO_ERR_IMPLAUSIBLE, "1e300 on u_prev implausible");
    u[0] = U[0];
    y[0] = cfg.y_hi[0] + 1.0;
    CHECK(smo_step(&a, u, y, &out) == SMO_ERR_IMPLAUSIBLE, "measurement above its limit");
    y[0] = Y[0];
    CHECK(memcmp(&snap, &a, sizeof a) == 0, "state untouched on error");
    CHECK(memcmp(&keep, &out, sizeof out) == 0, "output untouched on error");
    CHECK(smo_step(&a, NULL, y, &out) == SMO_ERR_NULL, "NULL input");
}

/* checkpoint round trip; a copied state continues identically */
static void check_internals(void) {
    int rc;
    CHECK(smo_get_internal(&a, s, ev) == SMO_OK, "get internal");
    CHECK(smo_set_internal(&b, s, ev) == SMO_OK, "set internal");
    memcpy(s2, s, sizeof s);
    s2[0] = NAN;
    CHECK(smo_set_internal(&b, s2, ev) == SMO_ERR_NONFINITE, "set internal rejects NaN");
    memcpy(&snap, &b, sizeof b);
    memcpy(ev2, ev, sizeof ev);
    ev2[SMO_EV_K] = -1.0;
    CHECK(smo_set_internal(&b, s, ev2) == SMO_ERR_CHECKPOINT, "counter -1 rejected");
    ev2[SMO_EV_K] = 1e300;
    CHECK(smo_set_internal(&b, s, ev2) == SMO_ERR_CHECKPOINT, "counter 1e300 rejected");
    ev2[SMO_EV_K] = 0.5;
    CHECK(smo_set_internal(&b, s, ev2) == SMO_ERR_CHECKPOINT, "counter 0.5 rejected");
    memcpy(ev2, ev, sizeof ev);
    ev2[SMO_EV_LAST] = 2.0;
    CHECK(smo_set_internal(&b, s, ev2) == SMO_ERR_CHECKPOINT, "sign 2 rejected");
    memcpy(ev2, ev, sizeof ev);
    ev2[SMO_EV_KSTART] = ev[SMO_EV_K] + 1.0;
    CHECK(smo_set_internal(&b, s, ev2) == SMO_ERR_CHECKPOINT, "event start after k rejected");
    memcpy(ev2, ev, sizeof ev);
    ev2[SMO_EV_HI] = 2.0 * cfg.rho[0];
    CHECK(smo_set_internal(&b, s, ev2) == SMO_ERR_CHECKPOINT, "threshold beyond rho rejected");
    memcpy(s2, s, sizeof s);
    s2[SMO_S_NU_FIL] = 2.0 * cfg.rho[0];
    CHECK(smo_set_internal(&b, s2, ev) == SMO_ERR_CHECKPOINT, "nu_fil beyond rho rejected");
    CHECK(memcmp(&snap, &b, sizeof b) == 0, "rejected internals leave the state untouched");
    memcpy(&snap, &a, sizeof a);
    rc = smo_step(&a, u, y, &out);
    CHECK(rc == SMO_OK, "step");
    memcpy(&keep, &out, sizeof out);
    CHECK(smo_step(&snap, u, y, &out) == SMO_OK && memcmp(&keep, &out, sizeof out) == 0, "copy is independent");
}

/* save / restore: checksum, corrupt checkpoints never reach the state */
static void check_save_restore(void) {
    int rc;
    CHECK(smo_save(&a, &ckpt) == SMO_OK, "save");
    CHECK(smo_check_state(&a) == SMO_OK, "live state valid");
    memset(&b, 0, sizeof b);
    CHECK(smo_step(&b, u, y, &out) == SMO_ERR_CHECKPOINT, "zeroed state is not a state");
    CHECK(smo_restore(&b, &ckpt) == SMO_OK, "restore");
    CHECK(b.phase == SMO_PHASE_PENDING, "restore asks for a trust point");
    memcpy(&ckpt2, &ckpt, sizeof ckpt);
    ckpt2.k = -1;
    CHECK(smo_restore(&b, &ckpt2) == SMO_ERR_CHECKPOINT, "checksum catches a changed counter");
    memcpy(&ckpt2, &ckpt, sizeof ckpt);
    ckpt2.design_id ^= 1u;
    CHECK(smo_restore(&b, &ckpt2) == SMO_ERR_CHECKPOINT, "other design rejected");
    memcpy(&snap, &b, sizeof b);
    memcpy(&ckpt2, &ckpt, sizeof ckpt);
    ckpt2.ev[SMO_EV_K] = 0.5;
    ckpt2.checksum = 0;
    CHECK(smo_check_state(&ckpt2) == SMO_ERR_CHECKPOINT && smo_save(&ckpt2, &snap) == SMO_ERR_CHECKPOINT,
          "save refuses an invalid state");
    memcpy(&snap, &b, sizeof b);
    CHECK(smo_restore(&b, &ckpt2) == SMO_ERR_CHECKPOINT && memcmp(&snap, &b, sizeof b) == 0,
          "bad checkpoint leaves the state untouched");
    rc = smo_update(&b, u, y, &out);
    CHECK(rc == SMO_OK && (out.events & SMO_EVENT_TRUST_POINT) && out.alarm == 0, "trust point after restore");
}

/* the policy step: every sample accepted, bad ones bridged, re-armed after the proven hold */
static void check_policy(void) {
    int k, saw;
    CHECK(smo_init_from_measurement(&b, &cfg, Y) == SMO_OK, "init from measurement (policy)");
    CHECK(smo_run_update(&b, NSTEP, U, Y, outs, &done) == SMO_OK && done == NSTEP, "run_update");
    CHECK(outs[0].phase != SMO_PHASE_NORMAL && outs[0].alarm == 0, "held after the initial trust point");
    saw = 0;
    for (k = 0; k < NSTEP; ++k) saw |= outs[k].events;
    CHECK((saw & SMO_EVENT_CORRECTION) || cfg.n_window == 0, "window correction applied");
    if (1 + cfg.n_window + cfg.n_hold < NSTEP) CHECK(saw & SMO_EVENT_REARMED, "re-armed");
    y[0] = NAN;
    CHECK(smo_update(&b, u, y, &out) == SMO_OK && (out.events & SMO_EVENT_NONFINITE) && out.alarm == 0,
          "NaN sample bridged");
    y[0] = Y[0];
    u[0] = 1e300;
    CHECK(smo_update(&b, u, y, &out) == SMO_OK && (out.events & SMO_EVENT_IMPLAUSIBLE), "1e300 bridged");
    u[0] = U[0];
    CHECK(smo_update(&b, u, y, &out) == SMO_OK && (out.events & SMO_EVENT_TRUST_POINT || cfg.n_short > 0),
          "gap ends in a trust point");
    CHECK(smo_resync(&b, y) == SMO_OK && b.phase != SMO_PHASE_NORMAL, "explicit resync");
    y[1] = NAN;
    CHECK(smo_resync(&b, y) == SMO_ERR_NONFINITE, "resync needs a usable sample");
    y[1] = Y[1];
    CHECK(smo_request_resync(&b) == SMO_OK && b.phase == SMO_PHASE_PENDING, "request resync");
    CHECK(smo_update(NULL, u, y, &out) == SMO_ERR_NULL, "update NULL");
}

/* no plausibility limits (+-INFINITY): huge finite inputs are numeric faults, never an invalid state */
static void check_no_limits(void) {
    int j;
    bad = cfg;
    for (j = 0; j < SMO_NU; ++j) bad.u_lo[j] = -INFINITY, bad.u_hi[j] = INFINITY;
    for (j = 0; j < SMO_P; ++j) bad.y_lo[j] = -INFINITY, bad.y_hi[j] = INFINITY;
    CHECK(smo_init_from_measurement(&b, &bad, Y) == SMO_OK, "init without limits");
    CHECK(smo_run_update(&b, NSTEP, U, Y, 0, &done) == SMO_OK, "run_update without limits");
    for (j = 0; j < SMO_P; ++j) y[j] = Y[j];
    for (j = 0; j < SMO_NU; ++j) u[j] = U[j];
    u[0] = 1e308;
    CHECK(smo_update(&b, u, y, &out) == SMO_OK && (out.events & SMO_EVENT_NUMERIC) &&
              (out.events & SMO_EVENT_UNUSABLE) && smo_check_state(&b) == SMO_OK,
          "1e308 without limits bridged, state valid");
    u[0] = U[0];
    y[0] = 1e300;
    CHECK(smo_update(&b, u, y, &out) == SMO_OK && (out.events & SMO_EVENT_UNUSABLE) && smo_check_state(&b) == SMO_OK,
          "1e300 without limits bridged, state valid");
    snap = b;
    CHECK(smo_resync(&b, y) == SMO_ERR_NUMERIC && memcmp(&snap, &b, sizeof b) == 0, "resync from 1e300 refused");
    CHECK(smo_save(&b, &ckpt2) == SMO_OK, "saveable after huge inputs");
    bad.rho[0] = SMO_RHO_MAX;
    CHECK(smo_check_config(&bad) == SMO_OK, "rho at SMO_RHO_MAX accepted");
    bad.rho[0] = 2.0 * SMO_RHO_MAX;
    CHECK(smo_check_config(&bad) == SMO_ERR_CONFIG, "rho beyond SMO_RHO_MAX refused");

}

/* introspection and error strings */
static void check_introspection(void) {
    int dims[SMO_NDIMS];
    smo_dims(dims);
    CHECK(dims[0] == SMO_P && dims[5] == SMO_NS && dims[8] == SMO_NU && dims[9] == SMO_STATE_VERSION, "dims");
    CHECK(smo_sizeof_state() == sizeof(smo_state) && smo_sizeof_output() == sizeof(smo_output), "sizes");
    CHECK(smo_sample_time() == SMO_DT, "sample time");
    CHECK(strcmp(smo_strerror(SMO_ERR_NONFINITE), smo_strerror(12345)) != 0, "strerror");
    CHECK(strcmp(smo_strerror(SMO_ERR_IMPLAUSIBLE), smo_strerror(SMO_ERR_CHECKPOINT)) != 0, "strerror new codes");
}

int main(void) {
    check_config_and_init();
    check_padding_and_runs();
    check_bad_input();
    check_internals();
    check_save_restore();
    check_policy();
    check_no_limits();
    check_introspection();
    printf("smo_selftest: %s (%d failure%s)\n", failures ? "FAILED" : "passed", failures, failures == 1 ? "" : "s");
    return failures ? 1 : 0;
}
