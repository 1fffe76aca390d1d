/*
 * sim_driver.c -- the closed loop of a string of N cars, every follower running the generated
 * observer and detector (smo_api.h) on its predecessor; one call runs all K samples.
 *
 * Sample k (t_k = k dt), link j = car j observing car j-1 (j = 1..N-1), as simulation/loop.py:
 *   y~_j     = [p_{j-1} - p_j - L, v_{j-1} - v_j, v_j, a_j] + zeta~_j(k) (+ delta_y(k) on link `link`)
 *   u_recv_j = u_{j-1} + d_{j-1}(k)                              (+ delta_u(k) on link `link`)
 *   the detector of link j on ([u_recv_j, u_j], y_obs_j),  y_obs_j = y~_j[SIM_OBS_ROWS]: the model's outputs
 *   e = y~(1) - (r + h_ref y~(3)), de = y~(2) - h_ref y~(4)     (Ploeg controller, Sec. II-A)
 *   s_j <- Ad_j s_j + Bd_j [e, de, u_recv_j, d_j]                (exact ZOH step, plant.py)
 * The noise is the counter-based splitmix64 of simulation/noise.py (bit-identical, sim_common.h).
 * Sensor rates (sample-and-hold, every link): measurement c of y~_j refreshes every n_hold_y[c] samples (from
 * k = 0) with its value at that sample (truth + noise + attack), held in between for the observer AND the
 * controller; u_recv_j is a V2V message every n_hold_u samples, each (but the first) lost with probability
 * `loss` (sim_loss_draw, counter-based and seeded as the noise): the last message received stays held for
 * the controller, and for the observer too unless lost_nan (then NaN until the next message arrives).
 * All holds 1 and loss 0 is the loop without rates, bit for bit.
 * The controller reads all four measurements; the observer only the rows SIM_OBS_ROWS (sim_rows.h, written
 * at build time from the model's output names by driver.py; {0, 1, 2, 3} for the paper's y~).  Its arrays
 * (nu_fil, thresholds) have SMO_P columns, the estimate SMO_NDELTA.
 *
 * The detector of every link is one of two (sim_inputs.detector):
 *   SIM_LEGACY: the raw smo_step with the e1(0) = 0 thresholds and no plausibility limits (what
 *               `platoon-smo simulate` runs; sim_common.h's sim_legacy_config), started at (xt0, z0);
 *   SIM_POLICY: the DEPLOYED fault policy smo_update with the bundle's default configuration (its thresholds,
 *               plausibility limits, trust-point window and hold), as fault_driver.c's FD_POLICY; started at
 *               (xt0, z0) (start SIM_START_STATE) or from each link's first usable measurement (start
 *               SIM_START_MEASUREMENT: smo_init_from_measurement, a sample the limits refuse is skipped and the
 *               next one tried, then the policy's window and hold before it arms).
 *
 * The interface is three structs (mirrored field by field by ctypes.Structure in driver.py; sim_layout lets
 * the binding check the mirror when it loads the library): sim_inputs (what a run reads), sim_buffers (the
 * monitored link's records, full rate, and the decimated states of all cars) and sim_counters (per link).
 * Each is declared once, as an X-macro list, so that a new field is one line; the layout table comes from
 * the same list.  No dynamic allocation: the caller passes the N-1 observer states and every array.
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "smo_api.h"
#include "sim_rows.h"
#include "sim_common.h"

#if SMO_P < 1 || SMO_P > 4
#error "the closed loop measures four signals: the observer reads 1..4 of them"
#endif
static const int sim_rows[SMO_P] = SIM_OBS_ROWS;

/* the most cars one run takes (the loop's state lives on the stack) */
#define SIM_MAX_CARS 1024

/* sim_inputs.detector */
#define SIM_LEGACY 0
#define SIM_POLICY 1
/* sim_inputs.start */
#define SIM_START_STATE 0
#define SIM_START_MEASUREMENT 1

/* X(type, name): what one run reads.  Arrays are row-major and owned by the caller. */
#define SIM_INPUTS(X)                                                                                        \
    X(int, n)                   /* cars N, 2..SIM_MAX_CARS (car 0 leads) */                                 \
    X(long, K)                  /* samples, >= 1 */                                                          \
    X(int, link)                /* the attacked and monitored link, 1..N-1 */                               \
    X(int, d_car)               /* the car whose engine input gets d, -1: none */                           \
    X(int, decimate)            /* samples between rows of states, >= 1 */                                  \
    X(int, detector)            /* SIM_LEGACY or SIM_POLICY */                                              \
    X(int, start)               /* SIM_START_STATE (both detectors) or SIM_START_MEASUREMENT (policy) */    \
    X(const double *, Ad)       /* (N, 4, 4) exact ZOH per car */                                           \
    X(const double *, Bd)       /* (N, 4, 4) */                                                              \
    X(const double *, s0)       /* (N, 4) [p, v, a, u] at t_0 */                                            \
    X(double, L)                /* standstill distance [m] */                                               \
    X(double, r)                /* Ploeg controller: r and h_ref */                                         \
    X(double, h_ref)                                                                                         \
    X(uint64_t, key)            /* the noise's key (noise.py seed_key) */                                   \
    X(long, hold)               /* samples one noise value is held, >= 1 */                                 \
    X(const double *, zeta_bar) /* (4,) noise bound of each measurement */                                  \
    X(const double *, delta_u)  /* (K,) attack on the received u of the link */                             \
    X(const double *, delta_y)  /* (K, 4) attack on its measurements */                                     \
    X(const double *, d)        /* (K,) engine input of car d_car */                                        \
    X(const double *, xt0)      /* (N-1, SMO_NXT) observer start (SIM_START_STATE) */                       \
    X(const double *, z0)       /* (N-1, max(SMO_H, 1)) */                                                   \
    X(int, use_defaults)        /* 1: the detector's configuration as it is; 0: the three below replace */  \
    X(double, t_transient)      /* its t_transient, threshold_mode and epsilon */                           \
    X(int, threshold_mode)                                                                                   \
    X(double, epsilon)                                                                                       \
    X(const long *, n_hold_y)   /* (4,) samples between refreshes of each measurement, >= 1 (1: every one) */ \
    X(long, n_hold_u)           /* samples between V2V messages u_{j-1}, >= 1 */                             \
    X(double, loss)             /* probability that a message (not the first) is lost, in [0, 1] */         \
    X(uint64_t, loss_key)       /* the loss draws' key (noise.py loss_key) */                              \
    X(int, lost_nan)            /* 1: the observer gets NaN until the next message (SIM_POLICY); 0: held */

/* X(type, name): the records, each named as the LoopResult field (or PolicyTrace field) it becomes */
#define SIM_BUFFERS(X)                                                                                       \
    X(double *, y_meas)         /* (K, 4) the link's attacked noisy measurements */                         \
    X(double *, u_recv)         /* (K,) the input it received */                                            \
    X(double *, nu_fil)         /* (K, SMO_P) */                                                             \
    X(double *, threshold)      /* (K, SMO_P) upper thresholds */                                           \
    X(double *, threshold_lo)   /* (K, SMO_P) lower thresholds */                                           \
    X(unsigned char *, alarm)   /* (K,) the detector's alarm */                                             \
    X(double *, estimate)       /* (K, SMO_NDELTA) */                                                        \
    X(double *, gap)            /* (K,) true gap and relative speed of the link */                          \
    X(double *, rel_speed)                                                                                   \
    X(double *, pair)           /* (K, 2, 4) states of cars link-1 and link at t_k */                       \
    X(double *, states)         /* ((K-1)/decimate + 1, N, 4) every car, every decimate samples */          \
    X(unsigned char *, armed)   /* (K,) SIM_POLICY: 1 while the policy is in phase NORMAL (else unused) */

/* X(type, name): per link (N-1 entries each, written from the start), then the failing sample */
#define SIM_COUNTERS(X)                                                                                      \
    X(long *, first_alarm)      /* first alarm sample, -1: none */                                          \
    X(long *, first_crash)      /* first sample with gap <= 0, -1: none */                                  \
    X(double *, crash_rel_speed) /* relative speed at that sample */                                        \
    X(double *, min_gap)                                                                                     \
    X(long *, n_unusable)       /* SIM_POLICY: samples the policy bridged */                                \
    X(long *, n_trust)          /* SIM_POLICY: trust points taken (the first start included) */             \
    X(long *, n_lost)           /* V2V messages lost */                                                     \
    X(long, k_fail)             /* written: the sample of a failing smo_* call, -1 otherwise */

#define SIM_DECLARE(type, name) type name;
typedef struct { SIM_INPUTS(SIM_DECLARE) } sim_inputs;
typedef struct { SIM_BUFFERS(SIM_DECLARE) } sim_buffers;
typedef struct { SIM_COUNTERS(SIM_DECLARE) } sim_counters;
#undef SIM_DECLARE

/* the layout table sim_layout reads: one row per field of the three structs */
#define SIM_ROW_IN(type, name) {0, #name, offsetof(sim_inputs, name), sizeof(type)},
#define SIM_ROW_BUF(type, name) {1, #name, offsetof(sim_buffers, name), sizeof(type)},
#define SIM_ROW_CNT(type, name) {2, #name, offsetof(sim_counters, name), sizeof(type)},
static const sim_field sim_fields[] = {SIM_INPUTS(SIM_ROW_IN) SIM_BUFFERS(SIM_ROW_BUF) SIM_COUNTERS(SIM_ROW_CNT)};

/* sizeof the struct `which` (0 sim_inputs, 1 sim_buffers, 2 sim_counters, 3 smo_state), -1 for another */
long sim_sizeof(int which) {
    static const size_t sizes[] = {sizeof(sim_inputs), sizeof(sim_buffers), sizeof(sim_counters), sizeof(smo_state)};
    return which >= 0 && which < 4 ? (long)sizes[which] : -1;
}

/* field i of the layout table (its struct, offset and size); its name, NULL past the last */
const char *sim_layout(int i, int *which, long *offset, long *size) {
    return sim_field_row(sim_fields, (int)(sizeof sim_fields / sizeof sim_fields[0]), i, which, offset, size);
}

/* the first input out of range, SIM_OK if none */
static int sim_check(const sim_inputs *in) {
    int c;
    if (SMO_NU != 2) return SIM_ERR_INPUTS;
    if (in->n < 2 || in->n > SIM_MAX_CARS) return SIM_ERR_CARS;
    if (in->K < 1) return SIM_ERR_SAMPLES;
    if (in->link < 1 || in->link > in->n - 1) return SIM_ERR_LINK;
    if (in->d_car < -1 || in->d_car > in->n - 1) return SIM_ERR_D_CAR;
    if (in->decimate < 1 || in->hold < 1 || in->n_hold_u < 1) return SIM_ERR_DECIMATE;
    for (c = 0; c < 4; ++c)
        if (in->n_hold_y[c] < 1) return SIM_ERR_DECIMATE;
    if (!(in->loss >= 0.0 && in->loss <= 1.0) || (in->lost_nan && in->detector != SIM_POLICY)) return SIM_ERR_LOSS;
    if (in->detector != SIM_LEGACY && in->detector != SIM_POLICY) return SIM_ERR_DETECTOR;
    if (in->start != SIM_START_STATE && (in->start != SIM_START_MEASUREMENT || in->detector != SIM_POLICY))
        return SIM_ERR_START;
    return SIM_OK;
}

/* one run in progress: the capsule every step of the loop takes */
typedef struct {
    const sim_inputs *in;
    smo_config cfg;
    smo_state *obs;                      /* N-1 observers */
    unsigned char started[SIM_MAX_CARS]; /* per link: the observer has a state */
    sim_buffers *rec;
    sim_counters *cnt;
    sim_clock ck;                        /* which measurements and messages refresh at this sample */
    double yh[4 * SIM_MAX_CARS];         /* per link: the held measurements (noise and attack included) */
    double uh[SIM_MAX_CARS];             /* per link: the last message received */
    unsigned char lost[SIM_MAX_CARS];    /* per link: the message of this hold interval was lost */
} sim_capsule;

/* one link at one sample */
typedef struct {
    double y[4];     /* the measurements y~ the controller reads (noise and attack included) */
    double yo[SMO_P]; /* the observer's rows of them */
    double ua[2];    /* [u_recv, u_j] the observer reads (u_recv NaN while a lost message, lost_nan) */
    double ur, gap, rel; /* ur: the u_recv the controller reads (the last message received) */
    smo_output o;
    int armed;       /* SIM_POLICY: phase NORMAL (the alarm is the decision) */
} sim_sample;

/* the observer of link j (0-based) on the sample, by the run's detector: SMO_OK or the failing smo_* code */
static int sim_observe(sim_capsule *cap, int j, sim_sample *x) {
    smo_state *st = &cap->obs[j];
    sim_counters *cnt = cap->cnt;
    int rc;
    if (cap->in->detector == SIM_LEGACY) return smo_step(st, x->ua, x->yo, &x->o);
    memset(&x->o, 0, sizeof x->o);
    x->armed = 0;
    if (!cap->started[j]) {
        rc = smo_init_from_measurement(st, &cap->cfg, x->yo);
        if (rc == SMO_OK) {
            cap->started[j] = 1;
            cnt->n_trust[j] += 1;
        } else if (rc != SMO_ERR_NONFINITE && rc != SMO_ERR_IMPLAUSIBLE) {
            return rc;
        } else {
            cnt->n_unusable[j] += 1;
        }
    }
    if (cap->started[j]) {
        rc = smo_update(st, x->ua, x->yo, &x->o);
        if (rc != SMO_OK) return rc;
        if (x->o.events & SMO_EVENT_UNUSABLE) cnt->n_unusable[j] += 1;
        if (x->o.events & SMO_EVENT_TRUST_POINT) cnt->n_trust[j] += 1;
        x->armed = x->o.phase == SMO_PHASE_NORMAL;
    }
    return SMO_OK;
}

/* sample k of the monitored link into the records */
static void sim_record(sim_capsule *cap, long k, const sim_sample *x) {
    sim_buffers *rec = cap->rec;
    memcpy(rec->y_meas + 4 * k, x->y, sizeof x->y);
    rec->u_recv[k] = x->ua[0]; /* what the observer received (NaN while a message is lost, lost_nan) */
    memcpy(rec->nu_fil + SMO_P * k, x->o.nu_fil, sizeof(double) * SMO_P);
    memcpy(rec->threshold + SMO_P * k, x->o.threshold, sizeof(double) * SMO_P);
    memcpy(rec->threshold_lo + SMO_P * k, x->o.threshold_lo, sizeof(double) * SMO_P);
    memcpy(rec->estimate + SMO_NDELTA * k, x->o.estimate, sizeof(double) * SMO_NDELTA);
    rec->alarm[k] = (unsigned char)x->o.alarm;
    if (cap->in->detector == SIM_POLICY) rec->armed[k] = (unsigned char)x->armed;
    rec->gap[k] = x->gap;
    rec->rel_speed[k] = x->rel;
}

/* the exact ZOH step of car j (its 4x4 blocks of Ad, Bd) from state sj with the held input w into sn */
static void sim_advance(const sim_inputs *in, int j, const double *sj, const double *w, double *sn) {
    int i;
    for (i = 0; i < 4; ++i) {
        const double *a = in->Ad + 16 * j + 4 * i, *b = in->Bd + 16 * j + 4 * i;
        sn[i] = a[0] * sj[0] + a[1] * sj[1] + a[2] * sj[2] + a[3] * sj[3] +
                b[0] * w[0] + b[1] * w[1] + b[2] * w[2] + b[3] * w[3];
    }
}

/* the held measurements and message of link j (1-based) at sample k: a channel refreshes (true value, noise
 * and attack at k) on its clock, a message arrives every n_hold_u samples unless lost (held: the last one) */
static void sim_measure(sim_capsule *cap, long k, int j, const double *s, uint64_t kq, sim_sample *x) {
    const sim_inputs *in = cap->in;
    const double *sp = s + 4 * (j - 1), *sj = s + 4 * j, truth[4] = {sp[0] - sj[0] - in->L, sp[1] - sj[1], sj[1], sj[2]};
    double *yh = cap->yh + 4 * (j - 1);
    int c;
    x->gap = truth[0];
    x->rel = truth[1];
    for (c = 0; c < 4; ++c) {
        if (!cap->ck.fresh[c]) continue;
        yh[c] = truth[c] + sim_noise(in->key, kq, in->n - 1, j - 1, c, in->zeta_bar[c]);
        if (j == in->link) yh[c] += in->delta_y[4 * k + c];
    }
    memcpy(x->y, yh, sizeof x->y);
    if (cap->ck.fresh_u) {
        cap->lost[j - 1] = in->loss > 0.0 && cap->ck.m > 0 &&
                           sim_loss_draw(in->loss_key, cap->ck.m, in->n - 1, j - 1) < in->loss;
        if (cap->lost[j - 1]) {
            cap->cnt->n_lost[j - 1] += 1;
        } else {
            cap->uh[j - 1] = sp[3] + (in->d_car == j - 1 ? in->d[k] : 0.0);
            if (j == in->link) cap->uh[j - 1] += in->delta_u[k];
        }
    }
    x->ur = cap->uh[j - 1];
    x->ua[0] = in->lost_nan && cap->lost[j - 1] ? NAN : x->ur;
    x->ua[1] = sj[3];
}

/* all K samples; every observer already started (or, SIM_POLICY, waiting for a usable measurement) */
static int sim_loop(sim_capsule *cap) {
    const sim_inputs *in = cap->in;
    sim_counters *cnt = cap->cnt;
    const int n = in->n, link = in->link, d_car = in->d_car, decimate = in->decimate;
    const long K = in->K, hold = in->hold;
    const double r = in->r, h_ref = in->h_ref, *d = in->d;
    sim_sample x;
    double s[4 * SIM_MAX_CARS], sn[4], w[4];
    const double *y = x.y;
    int j, c, i, rc;
    long k;
    uint64_t kq;
    x.armed = 0;
    memcpy(s, in->s0, sizeof(double) * 4 * (size_t)n);
    for (k = 0; k < K; ++k) {
        kq = (uint64_t)(k / hold);
        sim_clock_tick(&cap->ck, in->n_hold_y, in->n_hold_u);
        if (k % decimate == 0) memcpy(cap->rec->states + (k / decimate) * 4 * n, s, sizeof(double) * 4 * (size_t)n);
        memcpy(cap->rec->pair + k * 8, s + 4 * (link - 1), sizeof(double) * 8);
        /* followers from the back, so every car still sees its predecessor's state at t_k */
        for (j = n - 1; j >= 1; --j) {
            const double *sj = s + 4 * j;
            sim_measure(cap, k, j, s, kq, &x);
            if (x.gap < cnt->min_gap[j - 1]) cnt->min_gap[j - 1] = x.gap;
            if (x.gap <= 0.0 && cnt->first_crash[j - 1] < 0) {
                cnt->first_crash[j - 1] = k;
                cnt->crash_rel_speed[j - 1] = x.rel;
            }
            for (c = 0; c < SMO_P; ++c) x.yo[c] = y[sim_rows[c]];
            rc = sim_observe(cap, j - 1, &x);
            if (rc != SMO_OK) {
                cnt->k_fail = k;
                return rc;
            }
            if (x.o.alarm && cnt->first_alarm[j - 1] < 0) cnt->first_alarm[j - 1] = k;
            if (j == link) sim_record(cap, k, &x);
            /* car j with [e, de, u_recv, d] held */
            w[0] = y[0] - (r + h_ref * y[2]);
            w[1] = y[1] - h_ref * y[3];
            w[2] = x.ur;
            w[3] = (d_car == j ? d[k] : 0.0);
            sim_advance(in, j, sj, w, sn);
            memcpy(s + 4 * j, sn, sizeof sn);
        }
        /* the leader (car 0): no controller, engine input u_0 + d_0 */
        w[3] = (d_car == 0 ? d[k] : 0.0);
        for (i = 0; i < 4; ++i) {
            const double *a = in->Ad + 4 * i, *b = in->Bd + 4 * i;
            sn[i] = a[0] * s[0] + a[1] * s[1] + a[2] * s[2] + a[3] * s[3] + b[3] * w[3];
        }
        memcpy(s, sn, sizeof sn);
    }
    cnt->k_fail = -1;
    return SIM_OK;
}

/*
 * sim_run -- the one entry: all K samples of the closed loop with the detector in->detector on every link.
 * Returns SIM_OK, a SIM_ERR_* code (sim_common.h; nothing written but cnt->k_fail = -1), or the first failing
 * smo_* code (cnt->k_fail its sample; -1 when an observer failed to start).
 */
int sim_run(const sim_inputs *in, smo_state *obs, sim_buffers *rec, sim_counters *cnt) {
    sim_capsule cap;
    int j, rc = sim_check(in);
    cnt->k_fail = -1;
    if (rc != SIM_OK) return rc;
    cap.in = in;
    cap.obs = obs;
    cap.rec = rec;
    cap.cnt = cnt;
    smo_default_config(&cap.cfg); /* SIM_POLICY: the deployed configuration, limits included */
    if (in->detector == SIM_LEGACY) sim_legacy_config(&cap.cfg); /* the true-state thresholds, no limits */
    /* a held V2V stream (a message every n_hold_u > 1 samples): its integrator covers every held or bridged
     * u_{i-1} by the residuals' input-holding bound up to the bridge (cfg.n_age = cfg.n_bridge; the bundle
     * README, "Held V2V messages"); without residuals n_age changes nothing */
    if (in->n_hold_u > 1) cap.cfg.n_age = cap.cfg.n_bridge;
    if (!in->use_defaults) {
        cap.cfg.t_transient = in->t_transient;
        cap.cfg.threshold_mode = in->threshold_mode;
        cap.cfg.epsilon = in->epsilon;
    }
    for (j = 0; j < in->n - 1; ++j) {
        cap.started[j] = 0;
        if (in->start == SIM_START_STATE) {
            rc = smo_init(&obs[j], &cap.cfg, in->xt0 + j * SMO_NXT, in->z0 + j * (SMO_H > 0 ? SMO_H : 1));
            if (rc != SMO_OK) return rc;
            cap.started[j] = 1;
        }
        cnt->first_alarm[j] = -1;
        cnt->first_crash[j] = -1;
        cnt->crash_rel_speed[j] = 0.0;
        cnt->min_gap[j] = INFINITY;
        cnt->n_unusable[j] = 0;
        cnt->n_trust[j] = 0;
        cnt->n_lost[j] = 0;
        cap.lost[j] = 0;
    }
    sim_clock_start(&cap.ck);
    return sim_loop(&cap);
}
