/*
 * sim_driver.c -- the closed loop of a string of N cars, every follower running the generated
 * observer and detector (smo_api.h) on its predecessor; one call runs all K samples.
 *
 * Sample k (t_k = k dt), link j = car j observing car j-1 (j = 1..N-1), as codegen/simulation/loop.py:
 *   y~_j     = [p_{j-1} - p_j - L, v_{j-1} - v_j, v_j, a_j] + zeta~_j(k) (+ delta_y(k) on link `link`)
 *   u_recv_j = u_{j-1} + d_{j-1}(k)                              (+ delta_u(k) on link `link`)
 *   smo_step(link j, [u_recv_j, u_j], y_obs_j),  y_obs_j = y~_j[SIM_OBS_ROWS]: the model's outputs, in its order
 *   e = y~(1) - (r + h_ref y~(3)), de = y~(2) - h_ref y~(4)     (Ploeg controller, Sec. II-A)
 *   s_j <- Ad_j s_j + Bd_j [e, de, u_recv_j, d_j]                (exact ZOH step, plant.py)
 * The noise is the counter-based splitmix64 of codegen/simulation/noise.py (bit-identical, sim_common.h).
 * The controller reads all four measurements; the observer only the rows SIM_OBS_ROWS (sim_rows.h, written
 * at build time from the model's output names by driver.py; {0, 1, 2, 3} for the paper's y~).  Its arrays
 * (nu_fil, thresholds) have SMO_P columns, the estimate SMO_NDELTA.
 * No dynamic allocation: the caller passes the N-1 observer states and every output array.
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "smo_api.h"
#include "sim_rows.h"
#include "sim_common.h"

#if SMO_P < 1 || SMO_P > 4
#error "the closed loop measures four signals: the observer reads 1..4 of them"
#endif
static const int sim_rows[SMO_P] = SIM_OBS_ROWS;

#define SIM_OK 0
#define SIM_ERR_ARG (-101)

int sim_sizeof_state(void) { return (int)sizeof(smo_state); }

/* sim_loop -- the one closed loop behind sim_run and sim_run_policy.  The plant, the noise, the measurements,
 * the received input and the controller are the same code for both; they differ only in the observer call:
 * policy = 0: the raw smo_step (every observer already initialised by the caller);
 * policy = 1: the deployed fault policy smo_update; an observer whose started[] is 0 starts from its first
 *             usable measurement (smo_init_from_measurement); armed_out / n_unusable / n_trust are written. */
static int sim_loop(int policy, const smo_config *cfg, int n, long K, int link, int d_car,
                    int decimate, const double *Ad, const double *Bd, const double *s0,
                    double L, double r, double h_ref, uint64_t key, long hold, const double *zeta_bar,
                    const double *delta_u, const double *delta_y, const double *d, smo_state *obs,
                    unsigned char *started,
                    double *y_meas_out, double *u_recv_out, double *nu_fil_out, double *thr_out,
                    double *thr_lo_out, unsigned char *alarm_out, double *est_out, double *gap_out,
                    double *rel_out, double *pair_out, double *states_out,
                    long *first_alarm, long *first_crash, double *crash_rel, double *min_gap,
                    unsigned char *armed_out, long *n_unusable, long *n_trust, long *k_fail) {
    smo_output o;
    double s[4 * 1024], sn[4];
    double y[4], yo[SMO_P], ua[2], w[4], ur;
    int j, c, i, rc, armed = 0;
    long k;
    uint64_t kq;
    memcpy(s, s0, sizeof(double) * 4 * (size_t)n);
    for (k = 0; k < K; ++k) {
        kq = (uint64_t)(k / hold);
        if (k % decimate == 0) memcpy(states_out + (k / decimate) * 4 * n, s, sizeof(double) * 4 * (size_t)n);
        memcpy(pair_out + k * 8, s + 4 * (link - 1), sizeof(double) * 8);
        /* followers from the back, so every car still sees its predecessor's state at t_k */
        for (j = n - 1; j >= 1; --j) {
            const double *sp = s + 4 * (j - 1), *sj = s + 4 * j;
            double gap = sp[0] - sj[0] - L, rel = sp[1] - sj[1];
            y[0] = gap;
            y[1] = rel;
            y[2] = sj[1];
            y[3] = sj[2];
            for (c = 0; c < 4; ++c) y[c] += sim_noise(key, kq, n - 1, j - 1, c, zeta_bar[c]);
            ur = sp[3] + (d_car == j - 1 ? d[k] : 0.0);
            if (j == link) {
                for (c = 0; c < 4; ++c) y[c] += delta_y[4 * k + c];
                ur += delta_u[k];
            }
            if (gap < min_gap[j - 1]) min_gap[j - 1] = gap;
            if (gap <= 0.0 && first_crash[j - 1] < 0) {
                first_crash[j - 1] = k;
                crash_rel[j - 1] = rel;
            }
            ua[0] = ur;
            ua[1] = sj[3];
            for (c = 0; c < SMO_P; ++c) yo[c] = y[sim_rows[c]];
            if (!policy) {
                rc = smo_step(&obs[j - 1], ua, yo, &o);
                if (rc != SMO_OK) {
                    *k_fail = k;
                    return rc;
                }
            } else {
                memset(&o, 0, sizeof o);
                armed = 0;
                if (!started[j - 1]) {
                    rc = smo_init_from_measurement(&obs[j - 1], cfg, yo);
                    if (rc == SMO_OK) {
                        started[j - 1] = 1;
                        n_trust[j - 1] += 1;
                    } else if (rc != SMO_ERR_NONFINITE && rc != SMO_ERR_IMPLAUSIBLE) {
                        *k_fail = k;
                        return rc;
                    } else {
                        n_unusable[j - 1] += 1;
                    }
                }
                if (started[j - 1]) {
                    rc = smo_update(&obs[j - 1], ua, yo, &o);
                    if (rc != SMO_OK) {
                        *k_fail = k;
                        return rc;
                    }
                    if (o.events & SMO_EVENT_UNUSABLE) n_unusable[j - 1] += 1;
                    if (o.events & SMO_EVENT_TRUST_POINT) n_trust[j - 1] += 1;
                    armed = o.phase == SMO_PHASE_NORMAL;
                }
            }
            if (o.alarm && first_alarm[j - 1] < 0) first_alarm[j - 1] = k;
            if (j == link) {
                memcpy(y_meas_out + 4 * k, y, sizeof y);
                u_recv_out[k] = ur;
                memcpy(nu_fil_out + SMO_P * k, o.nu_fil, sizeof(double) * SMO_P);
                memcpy(thr_out + SMO_P * k, o.threshold, sizeof(double) * SMO_P);
                memcpy(thr_lo_out + SMO_P * k, o.threshold_lo, sizeof(double) * SMO_P);
                memcpy(est_out + SMO_NDELTA * k, o.estimate, sizeof(double) * SMO_NDELTA);
                alarm_out[k] = (unsigned char)o.alarm;
                if (policy) armed_out[k] = (unsigned char)armed;
                gap_out[k] = gap;
                rel_out[k] = rel;
            }
            /* exact ZOH step of car j with [e, de, u_recv, d] held */
            w[0] = y[0] - (r + h_ref * y[2]);
            w[1] = y[1] - h_ref * y[3];
            w[2] = ur;
            w[3] = (d_car == j ? d[k] : 0.0);
            for (i = 0; i < 4; ++i) {
                const double *a = Ad + 16 * j + 4 * i, *b = Bd + 16 * j + 4 * i;
                sn[i] = a[0] * sj[0] + a[1] * sj[1] + a[2] * sj[2] + a[3] * sj[3] +
                        b[0] * w[0] + b[1] * w[1] + b[2] * w[2] + b[3] * w[3];
            }
            memcpy(s + 4 * j, sn, sizeof sn);
        }
        /* the leader (car 0): no controller, engine input u_0 + d_0 */
        w[0] = w[1] = w[2] = 0.0;
        w[3] = (d_car == 0 ? d[k] : 0.0);
        for (i = 0; i < 4; ++i) {
            const double *a = Ad + 4 * i, *b = Bd + 4 * i;
            sn[i] = a[0] * s[0] + a[1] * s[1] + a[2] * s[2] + a[3] * s[3] + b[3] * w[3];
        }
        memcpy(s, sn, sizeof sn);
    }
    *k_fail = -1;
    return SIM_OK;
}

/* the per-link bookkeeping both entry points start from */
static void sim_reset_link(int j, long *first_alarm, long *first_crash, double *crash_rel, double *min_gap) {
    first_alarm[j] = -1;
    first_crash[j] = -1;
    crash_rel[j] = 0.0;
    min_gap[j] = INFINITY;
}

/* Returns SIM_OK, SIM_ERR_ARG, or the first negative smo_* code (with *k_fail the sample). */
int sim_run(int n, long K, int link, int d_car, int decimate,
            const double *Ad, const double *Bd, const double *s0,
            double L, double r, double h_ref,
            uint64_t key, long hold, const double *zeta_bar,
            const double *delta_u, const double *delta_y, const double *d,
            const double *xt0, const double *z0,
            double t_transient, int threshold_mode, double epsilon, int use_defaults,
            smo_state *obs,
            double *y_meas_out, double *u_recv_out, double *nu_fil_out, double *thr_out,
            double *thr_lo_out, unsigned char *alarm_out, double *est_out, double *gap_out,
            double *rel_out, double *pair_out, double *states_out,
            long *first_alarm, long *first_crash, double *crash_rel, double *min_gap, long *k_fail) {
    smo_config cfg;
    int j, rc;
    if (n < 2 || n > 1024 || K < 1 || link < 1 || link > n - 1 || d_car < -1 || d_car > n - 1 ||
        decimate < 1 || hold < 1 || SMO_NU != 2)
        return SIM_ERR_ARG;
    smo_default_config(&cfg);
    sim_legacy_config(&cfg); /* the true-state thresholds, no plausibility limits (sim_common.h) */
    if (!use_defaults) {
        cfg.t_transient = t_transient;
        cfg.threshold_mode = threshold_mode;
        cfg.epsilon = epsilon;
    }
    for (j = 1; j < n; ++j) {
        rc = smo_init(&obs[j - 1], &cfg, xt0 + (j - 1) * SMO_NXT, z0 + (j - 1) * (SMO_H > 0 ? SMO_H : 1));
        if (rc != SMO_OK) {
            *k_fail = -1;
            return rc;
        }
        sim_reset_link(j - 1, first_alarm, first_crash, crash_rel, min_gap);
    }
    return sim_loop(0, &cfg, n, K, link, d_car, decimate, Ad, Bd, s0, L, r, h_ref, key, hold, zeta_bar,
                    delta_u, delta_y, d, obs, 0, y_meas_out, u_recv_out, nu_fil_out, thr_out, thr_lo_out,
                    alarm_out, est_out, gap_out, rel_out, pair_out, states_out, first_alarm, first_crash,
                    crash_rel, min_gap, 0, 0, 0, k_fail);
}

/*
 * sim_run_policy -- the same closed loop with the DEPLOYED detector: every link runs the bundle's fault
 * policy (smo_update, codegen/c/smo_api.c) with the bundle's default configuration (its thresholds, its
 * plausibility limits, the trust-point window and hold), as simulation/fault_driver.c does in mode
 * FD_POLICY.  sim_run above (the raw smo_step with the e1(0) = 0 thresholds and no limits, what
 * `platoon-smo simulate` runs) shares the loop (sim_loop) and differs only in the observer call.
 *
 * start = 0: each observer starts at (xt0, z0) (smo_init, armed from t_transient on);
 * start = 1: from its first usable measurement y~ (smo_init_from_measurement, noise and attack included;
 *            a sample the limits refuse is skipped and the next one tried), then the policy's window and
 *            hold before it arms.
 * Extra outputs: armed_out (K,) of the monitored link (1: phase NORMAL, out->alarm is the decision);
 * n_unusable / n_trust (N-1,) per link: samples the policy bridged, trust points it took (the first included).
 */
int sim_run_policy(int n, long K, int link, int d_car, int decimate,
                   const double *Ad, const double *Bd, const double *s0,
                   double L, double r, double h_ref,
                   uint64_t key, long hold, const double *zeta_bar,
                   const double *delta_u, const double *delta_y, const double *d,
                   const double *xt0, const double *z0, int start,
                   double t_transient, int threshold_mode, double epsilon, int use_defaults,
                   smo_state *obs,
                   double *y_meas_out, double *u_recv_out, double *nu_fil_out, double *thr_out,
                   double *thr_lo_out, unsigned char *alarm_out, double *est_out, double *gap_out,
                   double *rel_out, double *pair_out, double *states_out,
                   long *first_alarm, long *first_crash, double *crash_rel, double *min_gap,
                   unsigned char *armed_out, long *n_unusable, long *n_trust, long *k_fail) {
    smo_config cfg;
    unsigned char started[1024];
    int j, rc;
    if (n < 2 || n > 1024 || K < 1 || link < 1 || link > n - 1 || d_car < -1 || d_car > n - 1 ||
        decimate < 1 || hold < 1 || (start != 0 && start != 1) || SMO_NU != 2)
        return SIM_ERR_ARG;
    smo_default_config(&cfg); /* the deployed configuration, limits included */
    if (!use_defaults) {
        cfg.t_transient = t_transient;
        cfg.threshold_mode = threshold_mode;
        cfg.epsilon = epsilon;
    }
    for (j = 1; j < n; ++j) {
        started[j - 1] = 0;
        if (start == 0) {
            rc = smo_init(&obs[j - 1], &cfg, xt0 + (j - 1) * SMO_NXT, z0 + (j - 1) * (SMO_H > 0 ? SMO_H : 1));
            if (rc != SMO_OK) {
                *k_fail = -1;
                return rc;
            }
            started[j - 1] = 1;
        }
        sim_reset_link(j - 1, first_alarm, first_crash, crash_rel, min_gap);
        n_unusable[j - 1] = 0;
        n_trust[j - 1] = 0;
    }
    return sim_loop(1, &cfg, n, K, link, d_car, decimate, Ad, Bd, s0, L, r, h_ref, key, hold, zeta_bar,
                    delta_u, delta_y, d, obs, started, y_meas_out, u_recv_out, nu_fil_out, thr_out, thr_lo_out,
                    alarm_out, est_out, gap_out, rel_out, pair_out, states_out, first_alarm, first_crash,
                    crash_rel, min_gap, armed_out, n_unusable, n_trust, k_fail);
}
