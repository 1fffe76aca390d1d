/*
 * fault_driver.c -- one recording of the fault-injection matrix with the generated detector in the loop:
 * two cars (car 0 leads, car 1 observes it), the closed loop of sim_driver.c (exact ZOH, Ploeg
 * controller on the attacked noisy measurements), a step attack on the link, and faults on the
 * DETECTOR's data path (acquisition: the controller keeps its own sensor values, so every fault case of
 * one seed shares the plant trajectory).  The detector runs the bundle's fault policy (smo_update) or,
 * for the before/after comparison, the use of the raw step the fault policy replaced (mode FD_LEGACY:
 * smo_step, the e1(0) = 0 thresholds, no plausibility limits, unusable samples skipped).
 * Metrics are accumulated on the fly; an optional decimated trace feeds the figures.
 *
 * Sample k (t_k = k dt): y~ = [gap, rel, v_1, a_1](s_k) + zeta~(k) + attack; u_recv = u_0 + d_0(k) + attack;
 * the detector sees (u_recv, u_1, y~) after the detector-side fault of that sample, and reads the rows
 * SIM_OBS_ROWS of y~ (sim_rows.h, its model's outputs in its order; all four for Table 1).  Per-channel
 * metrics and the trace fill SMO_P (nu_fil, thresholds) and SMO_NDELTA (estimate) entries of their 4; the
 * rest stay 0.
 * No dynamic allocation; the caller passes every array.
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "smo_api.h"
#include "sim_rows.h"
#include "sim_common.h"

#if SMO_P < 1 || SMO_P > 4 || SMO_NDELTA > 4
#error "the loop measures four signals: the detector reads 1..4 of them and estimates at most 4 attacks"
#endif
static const int fd_rows[SMO_P] = SIM_OBS_ROWS;

#define FD_POLICY 0
#define FD_LEGACY 1

/* detector-side fault kinds */
#define FD_NONE 0
#define FD_NAN 1     /* fields in `mask` NaN for n samples from k0 */
#define FD_FREEZE 2  /* fields in `mask` hold their value of k0 for n samples */
#define FD_SPIKE 3   /* fields in `mask` take `value` at k0 (n samples) */
#define FD_RESTART 4 /* the detector restarts at k0: a new state from the measurement */
#define FD_RESTORE 5 /* a checkpoint saved at k0 - n is restored at k0 (corrupt if value != 0) */

/* X(type, name): what one recording reads (the interface of fd_run, mirrored by faults.py's _FdInputs) */
#define FD_INPUTS(X)                                                                                         \
    X(long, K)                  /* samples, >= 1 */                                                          \
    X(const double *, Ad)       /* (2, 4, 4) exact ZOH per car */                                           \
    X(const double *, Bd)       /* (2, 4, 4) */                                                              \
    X(const double *, s0)       /* (2, 4) */                                                                 \
    X(double, L)                /* standstill distance; Ploeg controller r, h_ref */                        \
    X(double, r)                                                                                             \
    X(double, h_ref)                                                                                         \
    X(uint64_t, key)            /* the noise's key */                                                       \
    X(const double *, zeta_bar) /* (4,) */                                                                   \
    X(const double *, d)        /* (K,) engine input of the leader (manoeuvre) */                           \
    X(int, atk_ch)              /* attacked channel: 0..3 on y~, 4 on u_prev, -1 none */                    \
    X(double, atk_amp)          /* its size, from sample k_atk on */                                        \
    X(long, k_atk)                                                                                           \
    X(int, kind)                /* the detector-side fault FD_*, from k0 for n samples */                   \
    X(long, k0)                                                                                              \
    X(long, n)                                                                                               \
    X(int, mask)                /* bits 0..1 u_a, 2..5 y~: the fields it hits */                            \
    X(double, value)            /* FD_SPIKE: the value; FD_RESTORE: corrupt the checkpoint if != 0 */       \
    X(long, k_eval)             /* the sample after which the run is judged (the fault's end, the attack) */ \
    X(int, mode)                /* FD_POLICY or FD_LEGACY */                                                \
    X(int, n_stuck)             /* >= 0 overrides cfg.n_stuck; -1: the bundle's */                          \
    X(long, every)              /* the trace's period in samples; 0: no trace */

/* X(type, name): the metrics, accumulated on the fly (mirrored by faults.py's _Metrics) */
#define FD_METRICS(X)                                                                                        \
    X(long, n_alarm, )          /* alarm samples (whole run) */                                             \
    X(long, n_alarm_after, )    /* alarm samples at k >= k_eval */                                          \
    X(long, k_last_alarm, )     /* -1: none */                                                               \
    X(long, k_first_alarm_eval, ) /* first alarm at k >= k_eval, -1: none */                                  \
    X(long, k_last_rearm, )     /* last re-arm (policy) or last sample the detector resumed (legacy) */     \
    X(long, n_unusable, )                                                                                    \
    X(long, n_trust, )                                                                                       \
    X(long, n_numeric, )        /* legacy: steps refused as non-finite (a wedged state) */                  \
    X(long, n_held, )           /* samples not armed at k >= k_eval */                                      \
    X(long, restore_rc, )       /* smo_restore's code (FD_RESTORE) */                                       \
    X(long, k_tight, )          /* first sample after the last re-arm with every finite threshold within   \
                                 * twice its value just before the fault (sensitivity back), -1: never */   \
    X(double, max_abs_nu_fil, [4]) /* after the last re-arm (or k_eval for legacy) */                         \
    X(double, max_ratio, [4])   /* max nu_fil / thr_hi or nu_fil / thr_lo (same sign), after it */          \
    X(double, estimate_final, [4])                                                                           \
    X(double, estimate_mean_last, [4]) /* mean over the last second */

#define FD_DECLARE(type, name) type name;
#define FD_DECLARE_N(type, name, dims) type name dims;
typedef struct { FD_INPUTS(FD_DECLARE) } fd_inputs;
typedef struct { FD_METRICS(FD_DECLARE_N) } fd_metrics;
#undef FD_DECLARE
#undef FD_DECLARE_N

/* the layout table fd_layout reads: one row per field of fd_inputs (0) and fd_metrics (1) */
#define FD_ROW_IN(type, name) {0, #name, offsetof(fd_inputs, name), sizeof(type)},
#define FD_ROW_M(type, name, dims) {1, #name, offsetof(fd_metrics, name), sizeof(((fd_metrics *)0)->name)},
static const sim_field fd_fields[] = {FD_INPUTS(FD_ROW_IN) FD_METRICS(FD_ROW_M)};

/* field i of the layout table (its struct, offset and size); its name, NULL past the last */
const char *fd_layout(int i, int *which, long *offset, long *size) {
    return sim_field_row(fd_fields, (int)(sizeof fd_fields / sizeof fd_fields[0]), i, which, offset, size);
}

/* sizeof fd_inputs (0), fd_metrics (1), smo_state (2); -1 for another */
long fd_sizeof(int which) {
    static const size_t sizes[] = {sizeof(fd_inputs), sizeof(fd_metrics), sizeof(smo_state)};
    return which >= 0 && which < 3 ? (long)sizes[which] : -1;
}

static void fd_reset_after(fd_metrics *m) {
    int c;
    for (c = 0; c < 4; ++c) {
        m->max_abs_nu_fil[c] = 0.0;
        m->max_ratio[c] = 0.0;
    }
}

/*
 * One recording (fd_inputs documents the inputs); st and ckpt: the detector's state and checkpoint;
 * trace: (K / every, 1 + 4 * 4 + 3) or NULL.  SIM_OK, a SIM_ERR_* code (sim_common.h) or the first failing
 * smo_* code.
 */
int fd_run(const fd_inputs *in, smo_state *st, smo_state *ckpt, fd_metrics *m, double *trace) {
    const long K = in->K, k_atk = in->k_atk, k0 = in->k0, n = in->n, k_eval = in->k_eval, every = in->every;
    const double *Ad = in->Ad, *Bd = in->Bd, *zeta_bar = in->zeta_bar, *d = in->d;
    const double L = in->L, r = in->r, h_ref = in->h_ref, atk_amp = in->atk_amp, value = in->value;
    const int atk_ch = in->atk_ch, kind = in->kind, mask = in->mask, mode = in->mode;
    const uint64_t key = in->key;
    smo_config cfg;
    smo_output o;
    double s[8], sn[4], y[4], yd[4], yo[SMO_P], yfrz[6], ud[2], w[4], ur;
    double sum_est[4], thr_pre[4];
    long k, n_last = 0;
    int i, c, rc, armed, started;
    if (SMO_NU != 2) return SIM_ERR_INPUTS;
    if (K < 1) return SIM_ERR_SAMPLES;
    if (n < 0) return SIM_ERR_FAULT;
    if (every < 0) return SIM_ERR_DECIMATE;
    if (atk_ch < -1 || atk_ch > 4) return SIM_ERR_ATTACK;
    if (mode != FD_POLICY && mode != FD_LEGACY) return SIM_ERR_DETECTOR;
    memset(m, 0, sizeof *m);
    m->k_last_alarm = m->k_first_alarm_eval = m->k_last_rearm = m->k_tight = -1;
    for (c = 0; c < 4; ++c) thr_pre[c] = INFINITY;
    fd_reset_after(m);
    memset(sum_est, 0, sizeof sum_est);
    memset(yfrz, 0, sizeof yfrz);
    smo_default_config(&cfg);
    if (in->n_stuck >= 0) cfg.n_stuck = in->n_stuck;
    if (mode == FD_LEGACY) sim_legacy_config(&cfg); /* as sim_run (sim_common.h) */
    memcpy(s, in->s0, sizeof s);
    started = 0;
    for (k = 0; k < K; ++k) {
        const double *sp = s, *sj = s + 4;
        double gap = sp[0] - sj[0] - L, rel = sp[1] - sj[1];
        y[0] = gap;
        y[1] = rel;
        y[2] = sj[1];
        y[3] = sj[2];
        for (c = 0; c < 4; ++c) y[c] += sim_noise(key, (uint64_t)k, 1, 0, c, zeta_bar[c]); /* one link, hold 1 */
        ur = sp[3] + d[k];
        if (atk_ch >= 0 && k >= k_atk) {
            if (atk_ch < 4) y[atk_ch] += atk_amp;
            else ur += atk_amp;
        }
        /* the detector's copy of the sample, after the detector-side fault */
        ud[0] = ur;
        ud[1] = sj[3];
        memcpy(yd, y, sizeof y);
        if (kind == FD_FREEZE && k == k0) {
            memcpy(yfrz, ud, sizeof ud);
            memcpy(yfrz + 2, y, sizeof y);
        }
        if ((kind == FD_NAN || kind == FD_FREEZE || kind == FD_SPIKE) && k >= k0 && k < k0 + n) {
            for (c = 0; c < 6; ++c) {
                double *f = c < 2 ? &ud[c] : &yd[c - 2];
                if (!(mask & (1 << c))) continue;
                if (kind == FD_NAN) *f = NAN;
                else if (kind == FD_FREEZE) *f = yfrz[c];
                else *f = value;
            }
        }
        for (c = 0; c < SMO_P; ++c) yo[c] = yd[fd_rows[c]];
        if (kind == FD_RESTART && k == k0) started = 0;
        if (kind == FD_RESTORE && st && ckpt) {
            if (k == k0 - n && started) {
                rc = smo_save(st, ckpt);
                if (rc != SMO_OK) return rc;
                if (value != 0.0) { /* corrupt counter (what used to wedge every later step) */
                    ckpt->k = -1;
                    ckpt->ev[SMO_EV_K] = -1.0;
                }
            }
            if (k == k0 && started) {
                if (mode == FD_POLICY) {
                    m->restore_rc = smo_restore(st, ckpt);
                    if (m->restore_rc != SMO_OK) {
                        rc = smo_request_resync(st); /* the README: a rejected checkpoint -> a trust point */
                        if (rc != SMO_OK) return rc;
                    }
                } else {
                    memcpy(st, ckpt, sizeof *st); /* the legacy use: smo_set_internal accepted it as is */
                    st->checksum = 0;
                    m->restore_rc = SMO_OK;
                }
            }
        }
        memset(&o, 0, sizeof o);
        armed = 0;
        if (!started) {
            rc = smo_init_from_measurement(st, &cfg, yo);
            if (rc == SMO_OK) {
                started = 1;
                m->n_trust += 1;
                if (mode == FD_LEGACY) m->k_last_rearm = k;
            } else if (rc != SMO_ERR_NONFINITE && rc != SMO_ERR_IMPLAUSIBLE) {
                return rc;
            }
        }
        if (started) {
            if (mode == FD_POLICY) {
                rc = smo_update(st, ud, yo, &o);
                if (rc != SMO_OK) return rc;
                if (o.events & SMO_EVENT_UNUSABLE) m->n_unusable += 1;
                if (o.events & SMO_EVENT_TRUST_POINT) m->n_trust += 1;
                if (o.events & SMO_EVENT_REARMED) {
                    m->k_last_rearm = k;
                    m->k_tight = -1;
                    fd_reset_after(m);
                }
                armed = o.phase == SMO_PHASE_NORMAL;
            } else {
                rc = smo_step(st, ud, yo, &o);
                if (rc == SMO_ERR_NONFINITE || rc == SMO_ERR_IMPLAUSIBLE) {
                    m->n_unusable += 1; /* skipped: state untouched, no output */
                } else if (rc == SMO_ERR_NUMERIC) {
                    m->n_numeric += 1; /* the old README: abort; counted here to see how long it lasts */
                } else if (rc != SMO_OK) {
                    return rc;
                } else {
                    armed = (double)k * SMO_DT >= cfg.t_transient;
                }
            }
        }
        if (armed && k == k0 - 1) {
            for (c = 0; c < SMO_P; ++c) thr_pre[c] = fmin(o.threshold[c], -o.threshold_lo[c]);
        }
        if (armed && k >= k_eval && m->k_tight < 0 && (mode == FD_LEGACY || m->k_last_rearm >= 0)) {
            int tight = 1;
            for (c = 0; c < SMO_P; ++c) {
                if (thr_pre[c] < cfg.rho[c] && (o.threshold[c] > 2.0 * thr_pre[c] || -o.threshold_lo[c] > 2.0 * thr_pre[c]))
                    tight = 0;
            }
            if (tight) m->k_tight = k;
        }
        if (armed) {
            if (o.alarm) {
                m->n_alarm += 1;
                m->k_last_alarm = k;
                if (k >= k_eval) {
                    m->n_alarm_after += 1;
                    if (m->k_first_alarm_eval < 0) m->k_first_alarm_eval = k;
                }
            }
            if (k >= k_eval && (mode == FD_LEGACY || m->k_last_rearm >= 0)) {
                for (c = 0; c < SMO_P; ++c) {
                    double a = fabs(o.nu_fil[c]), q;
                    if (a > m->max_abs_nu_fil[c]) m->max_abs_nu_fil[c] = a;
                    q = o.nu_fil[c] >= 0 ? o.nu_fil[c] / o.threshold[c] : o.nu_fil[c] / o.threshold_lo[c];
                    if (q > m->max_ratio[c]) m->max_ratio[c] = q;
                }
            }
            if (k >= K - (long)(1.0 / SMO_DT + 0.5)) {
                for (c = 0; c < SMO_NDELTA; ++c) sum_est[c] += o.estimate[c];
                n_last += 1;
            }
            memcpy(m->estimate_final, o.estimate, sizeof o.estimate);
        } else if (k >= k_eval && started) {
            m->n_held += 1;
        }
        if (trace && every > 0 && k % every == 0) {
            double *row = trace + (k / every) * 20;
            row[0] = (double)k * SMO_DT;
            for (c = 0; c < SMO_P; ++c) {
                row[1 + c] = o.nu_fil[c];
                row[5 + c] = o.threshold[c];
                row[9 + c] = o.threshold_lo[c];
            }
            for (c = 0; c < SMO_NDELTA; ++c) row[13 + c] = o.estimate[c];
            row[17] = (double)(armed && o.alarm);
            row[18] = started ? (double)(mode == FD_POLICY ? o.phase : (armed ? 0 : 4)) : 5.0;
            row[19] = gap;
        }
        if (trace && every > 0 && armed && o.alarm) trace[(k / every) * 20 + 17] = 1.0;
        /* controller of car 1 on its own (attacked, noisy) sensor values; exact ZOH of both cars */
        w[0] = y[0] - (r + h_ref * y[2]);
        w[1] = y[1] - h_ref * y[3];
        w[2] = ur;
        w[3] = 0.0;
        for (i = 0; i < 4; ++i) {
            const double *a = Ad + 16 + 4 * i, *b = Bd + 16 + 4 * i;
            sn[i] = a[0] * sj[0] + a[1] * sj[1] + a[2] * sj[2] + a[3] * sj[3] + b[0] * w[0] + b[1] * w[1] +
                    b[2] * w[2] + b[3] * w[3];
        }
        memcpy(s + 4, sn, sizeof sn);
        for (i = 0; i < 4; ++i) {
            const double *a = Ad + 4 * i, *b = Bd + 4 * i;
            sn[i] = a[0] * s[0] + a[1] * s[1] + a[2] * s[2] + a[3] * s[3] + b[3] * d[k];
        }
        memcpy(s, sn, sizeof sn);
    }
    for (c = 0; c < SMO_NDELTA; ++c) m->estimate_mean_last[c] = n_last ? sum_est[c] / (double)n_last : NAN;
    return SIM_OK;
}
