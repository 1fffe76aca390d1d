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
 * Sample k (t_k = k dt): y~ = [gap, rel, v_1, a_1](s_k) + zeta~(k) + attack; u_recv = u_0 + d_0(k) + attack,
 * each held at its sensor rate (n_hold_y, n_hold_u; a lost V2V message held, or NaN to the detector: lost_nan);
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
    X(long, every)              /* the trace's period in samples; 0: no trace */                            \
    X(const long *, n_hold_y)   /* (4,) samples between refreshes of each measurement, >= 1 (sim_driver.c) */ \
    X(long, n_hold_u)           /* samples between V2V messages u_0, >= 1 */                                \
    X(double, loss)             /* probability that a message (not the first) is lost, in [0, 1] */         \
    X(uint64_t, loss_key)       /* the loss draws' key (noise.py loss_key) */                              \
    X(int, lost_nan)            /* 1: the detector gets NaN until the next message; 0: the last one held */  \
    X(const double *, dy)       /* (K, 4) added to the measurements (a noise shape inside the bound), NULL: 0 */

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
    X(long, n_lost, )           /* V2V messages lost */                                                     \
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

static long fd_snapshot_size(void);

/* sizeof fd_inputs (0), fd_metrics (1), smo_state (2), fd_snapshot (3); -1 for another */
long fd_sizeof(int which) {
    static const size_t sizes[] = {sizeof(fd_inputs), sizeof(fd_metrics), sizeof(smo_state)};
    if (which == 3) return fd_snapshot_size();
    return which >= 0 && which < 3 ? (long)sizes[which] : -1;
}

static void fd_reset_after(fd_metrics *m) {
    int c;
    for (c = 0; c < 4; ++c) {
        m->max_abs_nu_fil[c] = 0.0;
        m->max_ratio[c] = 0.0;
    }
}

/* one recording in progress: the capsule every step of the loop takes */
typedef struct {
    const fd_inputs *in;
    smo_config cfg;
    smo_state *st, *ckpt;
    fd_metrics *m;
    double *trace;
    double s[8];        /* [p, v, a, u] of car 0 and car 1 */
    double yfrz[6];     /* FD_FREEZE: the detector's sample at k0 (u_a, y~) */
    double sum_est[4];  /* the estimates summed over the last second (armed samples) */
    double thr_pre[4];  /* the tighter of the two thresholds just before the fault, per channel */
    long n_last;
    int started;        /* the detector has a state */
    sim_clock ck;       /* sensor rates: which measurements and messages refresh at this sample */
    double yh[4], uh;   /* the held measurements and the last message received */
    int lost;           /* the message of this hold interval was lost */
} fd_capsule;

/* sample k */
typedef struct {
    double y[4];     /* the measurements the controller reads (noise and attack included) */
    double ur;       /* the received u_0 the controller reads (the last message) */
    double uo;       /* the one the detector reads (NaN while the message is lost, lost_nan) */
    double yd[4], ud[2], yo[SMO_P]; /* the detector's copy after its fault; the rows it reads */
    double gap;
    smo_output o;
    int armed;       /* the detector's alarm is its decision */
} fd_sample;

/* the measurements and the received input at t_k, attack included, after the sensor rates (sim_driver.c's
 * sim_measure: a channel refreshes on its clock, a message every n_hold_u samples unless lost) */
static void fd_measure(fd_capsule *cap, long k, fd_sample *x) {
    const fd_inputs *in = cap->in;
    const double *sp = cap->s, *sj = cap->s + 4;
    const int atk = in->atk_ch >= 0 && k >= in->k_atk;
    double y[4];
    int c;
    sim_clock_tick(&cap->ck, in->n_hold_y, in->n_hold_u);
    x->gap = sp[0] - sj[0] - in->L;
    y[0] = x->gap;
    y[1] = sp[1] - sj[1];
    y[2] = sj[1];
    y[3] = sj[2];
    for (c = 0; c < 4; ++c) {
        if (!cap->ck.fresh[c]) continue;
        cap->yh[c] = y[c] + sim_noise(in->key, (uint64_t)k, 1, 0, c, in->zeta_bar[c]); /* one link, noise hold 1 */
        if (in->dy) cap->yh[c] += in->dy[4 * k + c];
        if (atk && in->atk_ch == c) cap->yh[c] += in->atk_amp;
    }
    memcpy(x->y, cap->yh, sizeof x->y);
    if (cap->ck.fresh_u) {
        cap->lost = in->loss > 0.0 && cap->ck.m > 0 && sim_loss_draw(in->loss_key, cap->ck.m, 1, 0) < in->loss;
        if (cap->lost) {
            cap->m->n_lost += 1;
        } else {
            cap->uh = sp[3] + in->d[k];
            if (atk && in->atk_ch == 4) cap->uh += in->atk_amp;
        }
    }
    x->ur = cap->uh;
    x->uo = in->lost_nan && cap->lost ? NAN : x->ur;
}

/* the detector's copy of the sample, after the detector-side fault */
static void fd_detector_sample(fd_capsule *cap, long k, fd_sample *x) {
    const fd_inputs *in = cap->in;
    const int kind = in->kind;
    int c;
    x->ud[0] = x->uo;
    x->ud[1] = cap->s[4 + 3];
    memcpy(x->yd, x->y, sizeof x->y);
    if (kind == FD_FREEZE && k == in->k0) {
        memcpy(cap->yfrz, x->ud, sizeof x->ud);
        memcpy(cap->yfrz + 2, x->y, sizeof x->y);
    }
    if ((kind == FD_NAN || kind == FD_FREEZE || kind == FD_SPIKE) && k >= in->k0 && k < in->k0 + in->n) {
        for (c = 0; c < 6; ++c) {
            double *f = c < 2 ? &x->ud[c] : &x->yd[c - 2];
            if (!(in->mask & (1 << c))) continue;
            if (kind == FD_NAN) *f = NAN;
            else if (kind == FD_FREEZE) *f = cap->yfrz[c];
            else *f = in->value;
        }
    }
    for (c = 0; c < SMO_P; ++c) x->yo[c] = x->yd[fd_rows[c]];
}

/* FD_RESTART: a new state from k0's measurement; FD_RESTORE: the checkpoint saved at k0 - n written back at k0 */
static int fd_restart_restore(fd_capsule *cap, long k) {
    const fd_inputs *in = cap->in;
    smo_state *st = cap->st, *ckpt = cap->ckpt;
    int rc;
    if (in->kind == FD_RESTART && k == in->k0) cap->started = 0;
    if (in->kind != FD_RESTORE || !st || !ckpt || !cap->started) return SMO_OK;
    if (k == in->k0 - in->n) {
        rc = smo_save(st, ckpt);
        if (rc != SMO_OK) return rc;
        if (in->value != 0.0) { /* corrupt counter (what used to wedge every later step) */
            ckpt->k = -1;
            ckpt->ev[SMO_EV_K] = -1.0;
        }
    }
    if (k == in->k0) {
        if (in->mode == FD_POLICY) {
            cap->m->restore_rc = smo_restore(st, ckpt);
            if (cap->m->restore_rc != SMO_OK) {
                rc = smo_request_resync(st); /* the README: a rejected checkpoint -> a trust point */
                if (rc != SMO_OK) return rc;
            }
        } else {
            memcpy(st, ckpt, sizeof *st); /* the legacy use: smo_set_internal accepted it as is */
            st->checksum = 0;
            cap->m->restore_rc = SMO_OK;
        }
    }
    return SMO_OK;
}

/* the detector on the sample (a start from the measurement first if it has no state): SMO_OK or the failing code */
static int fd_detect(fd_capsule *cap, long k, fd_sample *x) {
    fd_metrics *m = cap->m;
    smo_output *o = &x->o;
    int rc;
    memset(o, 0, sizeof *o);
    x->armed = 0;
    if (!cap->started) {
        rc = smo_init_from_measurement(cap->st, &cap->cfg, x->yo);
        if (rc == SMO_OK) {
            cap->started = 1;
            m->n_trust += 1;
            if (cap->in->mode == FD_LEGACY) m->k_last_rearm = k;
        } else if (rc != SMO_ERR_NONFINITE && rc != SMO_ERR_IMPLAUSIBLE) {
            return rc;
        }
    }
    if (!cap->started) return SMO_OK;
    if (cap->in->mode == FD_POLICY) {
        rc = smo_update(cap->st, x->ud, x->yo, o);
        if (rc != SMO_OK) return rc;
        if (o->events & SMO_EVENT_UNUSABLE) m->n_unusable += 1;
        if (o->events & SMO_EVENT_TRUST_POINT) m->n_trust += 1;
        if (o->events & SMO_EVENT_REARMED) {
            m->k_last_rearm = k;
            m->k_tight = -1;
            fd_reset_after(m);
        }
        x->armed = o->phase == SMO_PHASE_NORMAL;
        return SMO_OK;
    }
    rc = smo_step(cap->st, x->ud, x->yo, o);
    if (rc == SMO_ERR_NONFINITE || rc == SMO_ERR_IMPLAUSIBLE) {
        m->n_unusable += 1; /* skipped: state untouched, no output */
    } else if (rc == SMO_ERR_NUMERIC) {
        m->n_numeric += 1; /* the legacy use aborts here; counted to see how long it lasts */
    } else if (rc != SMO_OK) {
        return rc;
    } else {
        x->armed = (double)k * SMO_DT >= cap->cfg.t_transient;
    }
    return SMO_OK;
}

/* the metrics of sample k */
static void fd_account(fd_capsule *cap, long k, const fd_sample *x) {
    const fd_inputs *in = cap->in;
    const smo_output *o = &x->o;
    fd_metrics *m = cap->m;
    const int judged = in->mode == FD_LEGACY || m->k_last_rearm >= 0; /* policy: only after a re-arm */
    int c;
    if (x->armed && k == in->k0 - 1) {
        for (c = 0; c < SMO_P; ++c) cap->thr_pre[c] = fmin(o->threshold[c], -o->threshold_lo[c]);
    }
    if (x->armed && k >= in->k_eval && m->k_tight < 0 && judged) {
        int tight = 1;
        for (c = 0; c < SMO_P; ++c) {
            const double t = cap->thr_pre[c];
            if (t < cap->cfg.rho[c] && (o->threshold[c] > 2.0 * t || -o->threshold_lo[c] > 2.0 * t)) tight = 0;
        }
        if (tight) m->k_tight = k;
    }
    if (!x->armed) {
        if (k >= in->k_eval && cap->started) m->n_held += 1;
        return;
    }
    if (o->alarm) {
        m->n_alarm += 1;
        m->k_last_alarm = k;
        if (k >= in->k_eval) {
            m->n_alarm_after += 1;
            if (m->k_first_alarm_eval < 0) m->k_first_alarm_eval = k;
        }
    }
    if (k >= in->k_eval && judged) {
        for (c = 0; c < SMO_P; ++c) {
            double a = fabs(o->nu_fil[c]), q;
            if (a > m->max_abs_nu_fil[c]) m->max_abs_nu_fil[c] = a;
            q = o->nu_fil[c] >= 0 ? o->nu_fil[c] / o->threshold[c] : o->nu_fil[c] / o->threshold_lo[c];
            if (q > m->max_ratio[c]) m->max_ratio[c] = q;
        }
    }
    if (k >= in->K - (long)(1.0 / SMO_DT + 0.5)) {
        for (c = 0; c < SMO_NDELTA; ++c) cap->sum_est[c] += o->estimate[c];
        cap->n_last += 1;
    }
    memcpy(m->estimate_final, o->estimate, sizeof o->estimate);
}

/* the decimated trace row of sample k (an alarm anywhere in a row's samples marks it) */
static void fd_trace(const fd_capsule *cap, long k, const fd_sample *x) {
    const long every = cap->in->every;
    const smo_output *o = &x->o;
    int c;
    if (!cap->trace || every <= 0) return;
    if (k % every == 0) {
        double *row = cap->trace + (k / every) * 20;
        row[0] = (double)k * SMO_DT;
        for (c = 0; c < SMO_P; ++c) {
            row[1 + c] = o->nu_fil[c];
            row[5 + c] = o->threshold[c];
            row[9 + c] = o->threshold_lo[c];
        }
        for (c = 0; c < SMO_NDELTA; ++c) row[13 + c] = o->estimate[c];
        row[17] = (double)(x->armed && o->alarm);
        row[18] = cap->started ? (double)(cap->in->mode == FD_POLICY ? o->phase : (x->armed ? 0 : 4)) : 5.0;
        row[19] = x->gap;
    }
    if (x->armed && o->alarm) cap->trace[(k / every) * 20 + 17] = 1.0;
}

/* the controller of car 1 on its own (attacked, noisy) sensor values; the exact ZOH of both cars */
static void fd_advance(fd_capsule *cap, long k, const fd_sample *x) {
    const fd_inputs *in = cap->in;
    double *s = cap->s, *sj = cap->s + 4, sn[4], w[4];
    int i;
    w[0] = x->y[0] - (in->r + in->h_ref * x->y[2]);
    w[1] = x->y[1] - in->h_ref * x->y[3];
    w[2] = x->ur;
    w[3] = 0.0;
    for (i = 0; i < 4; ++i) {
        const double *a = in->Ad + 16 + 4 * i, *b = in->Bd + 16 + 4 * i;
        sn[i] = a[0] * sj[0] + a[1] * sj[1] + a[2] * sj[2] + a[3] * sj[3] + b[0] * w[0] + b[1] * w[1] +
                b[2] * w[2] + b[3] * w[3];
    }
    memcpy(s + 4, sn, sizeof sn);
    for (i = 0; i < 4; ++i) {
        const double *a = in->Ad + 4 * i, *b = in->Bd + 4 * i;
        sn[i] = a[0] * s[0] + a[1] * s[1] + a[2] * s[2] + a[3] * s[3] + b[3] * in->d[k];
    }
    memcpy(s, sn, sizeof sn);
}

/* the first input out of range, SIM_OK if none */
static int fd_check(const fd_inputs *in) {
    int c;
    if (SMO_NU != 2) return SIM_ERR_INPUTS;
    if (in->K < 1) return SIM_ERR_SAMPLES;
    if (in->n < 0) return SIM_ERR_FAULT;
    if (in->every < 0) return SIM_ERR_DECIMATE;
    if (in->atk_ch < -1 || in->atk_ch > 4) return SIM_ERR_ATTACK;
    if (in->mode != FD_POLICY && in->mode != FD_LEGACY) return SIM_ERR_DETECTOR;
    if (in->n_hold_u < 1) return SIM_ERR_DECIMATE;
    for (c = 0; c < 4; ++c)
        if (in->n_hold_y[c] < 1) return SIM_ERR_DECIMATE;
    if (!(in->loss >= 0.0 && in->loss <= 1.0)) return SIM_ERR_LOSS;
    return SIM_OK;
}

/* a recording stopped before sample k: what fd_resume continues from (plain data; the capsule's pointers are set
 * again on resume) */
typedef struct {
    fd_capsule cap;
    smo_state st, ckpt;
    fd_metrics m;
    long k;
} fd_snapshot;

/* a recording at sample 0 in cap (its inputs checked by the caller) */
static void fd_begin(fd_capsule *cap, const fd_inputs *in, smo_state *st, smo_state *ckpt, fd_metrics *m,
                     double *trace) {
    int c;
    memset(cap, 0, sizeof *cap);
    cap->in = in;
    cap->st = st;
    cap->ckpt = ckpt;
    cap->m = m;
    cap->trace = trace;
    memset(m, 0, sizeof *m);
    m->k_last_alarm = m->k_first_alarm_eval = m->k_last_rearm = m->k_tight = -1;
    for (c = 0; c < 4; ++c) cap->thr_pre[c] = INFINITY;
    fd_reset_after(m);
    smo_default_config(&cap->cfg);
    if (in->n_stuck >= 0) cap->cfg.n_stuck = in->n_stuck;
    /* a held V2V stream (a message every n_hold_u > 1 samples): its integrator covers every held or bridged
     * u_{i-1} by the residuals' input-holding bound up to the bridge (cfg.n_age = cfg.n_bridge; the bundle
     * README, "Held V2V messages"); without residuals n_age changes nothing */
    if (in->n_hold_u > 1) cap->cfg.n_age = cap->cfg.n_bridge;
    if (in->mode == FD_LEGACY) sim_legacy_config(&cap->cfg); /* as sim_run's legacy detector (sim_common.h) */
    memcpy(cap->s, in->s0, sizeof cap->s);
    sim_clock_start(&cap->ck);
}

/* samples k_from .. k_to - 1: SMO_OK or the first failing smo_* code */
static int fd_span(fd_capsule *cap, long k_from, long k_to) {
    fd_sample x;
    long k;
    int rc;
    for (k = k_from; k < k_to; ++k) {
        fd_measure(cap, k, &x);
        fd_detector_sample(cap, k, &x);
        rc = fd_restart_restore(cap, k);
        if (rc != SMO_OK) return rc;
        rc = fd_detect(cap, k, &x);
        if (rc != SMO_OK) return rc;
        fd_account(cap, k, &x);
        fd_trace(cap, k, &x);
        fd_advance(cap, k, &x);
    }
    return SMO_OK;
}

/* the metrics that need the whole run */
static void fd_finish(fd_capsule *cap) {
    int c;
    for (c = 0; c < SMO_NDELTA; ++c)
        cap->m->estimate_mean_last[c] = cap->n_last ? cap->sum_est[c] / (double)cap->n_last : NAN;
}

/*
 * One recording (fd_inputs documents the inputs); st and ckpt: the detector's state and checkpoint;
 * trace: (K / every, 1 + 4 * 4 + 3) or NULL.  SIM_OK, a SIM_ERR_* code (sim_common.h) or the first failing
 * smo_* code.
 */
int fd_run(const fd_inputs *in, smo_state *st, smo_state *ckpt, fd_metrics *m, double *trace) {
    fd_capsule cap;
    int rc = fd_check(in);
    if (rc != SIM_OK) return rc;
    fd_begin(&cap, in, st, ckpt, m, trace);
    rc = fd_span(&cap, 0, in->K);
    if (rc != SMO_OK) return rc;
    fd_finish(&cap);
    return SIM_OK;
}

/*
 * The samples 0 .. k_stop - 1 of a recording (as fd_run, no trace), stopped into snap.  Recordings whose inputs
 * act alike before k_stop (the fault, the attack and the samples that judge the run all come later; the same
 * K, mode, n_stuck and world) continue from it with fd_resume as fd_run would have computed them.
 */
int fd_prefix(const fd_inputs *in, fd_snapshot *snap, long k_stop) {
    int rc = fd_check(in);
    if (rc != SIM_OK) return rc;
    if (k_stop < 0 || k_stop > in->K) return SIM_ERR_SAMPLES;
    memset(snap, 0, sizeof *snap);
    fd_begin(&snap->cap, in, &snap->st, &snap->ckpt, &snap->m, NULL);
    rc = fd_span(&snap->cap, 0, k_stop);
    if (rc != SMO_OK) return rc;
    snap->k = k_stop;
    return SIM_OK;
}

/* fd_run of a recording from the snapshot of its first samples (fd_prefix), no trace */
int fd_resume(const fd_inputs *in, smo_state *st, smo_state *ckpt, fd_metrics *m, const fd_snapshot *snap) {
    fd_capsule cap;
    int rc = fd_check(in);
    if (rc != SIM_OK) return rc;
    if (snap->k < 0 || snap->k > in->K) return SIM_ERR_SAMPLES;
    cap = snap->cap;
    cap.in = in;
    cap.st = st;
    cap.ckpt = ckpt;
    cap.m = m;
    cap.trace = NULL;
    memcpy(st, &snap->st, sizeof *st);
    memcpy(ckpt, &snap->ckpt, sizeof *ckpt);
    memcpy(m, &snap->m, sizeof *m);
    rc = fd_span(&cap, snap->k, in->K);
    if (rc != SMO_OK) return rc;
    fd_finish(&cap);
    return SIM_OK;
}

static long fd_snapshot_size(void) {
    return (long)sizeof(fd_snapshot);
}
