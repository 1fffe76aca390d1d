/*
 * smo_api.h -- C API of the sliding-mode observer and attack detector of car i
 * (Keijzer & Ferrari, "Detection of network and sensor cyber-attacks in platoons ...").
 *
 * Hand-written API over the CasADi-generated code (smo_generated.c/.h).  The design
 * (T_y, h), the sample time dt and the integration scheme are fixed at generation and
 * described in smo_design.h (macros SMO_P, SMO_H, SMO_DT, ...).
 *
 * Properties: no dynamic allocation, no global mutable state, reentrant (all state lives in
 * the caller's smo_state; any number of observers may run in parallel in separate structs).
 * Every exported symbol carries the bundle's prefix SMO_PREFIX (smo_design.h; `platoon-smo codegen
 * --prefix`), so bundles of different designs link into one binary; the names below (smo_step, ...)
 * are macros for the prefixed symbols (define SMO_NO_SHORT_NAMES to use only SMO_SYM(step), ...).
 *
 * Two ways to run it, per sample t_k = k * SMO_DT, with the RAW received data:
 *   u_a[SMO_NU]      = [u_{i-1} as received over the network, u_i of car i itself]   [m/s^2]
 *   y_meas[SMO_P]    = the measurements y~ of car i in y~ order (attacked or not):
 *                      SMO_Y_NAMES, units SMO_Y_UNITS (see smo_design.h / README)
 * Names and indices (README "Channel names"): every array index counts from 0; measurements are named by
 * the model's outputs (SMO_Y_NAMES), the channels of y = [y1; z] (y, e_y, nu, nu_fil, threshold*, rho,
 * bits of alarm_mask) by SMO_Y_CHANNEL_NAMES ("z_" marks a filtered one), the attack estimate entries
 * Delta_u, Delta_<measurement>.
 *
 * smo_update -- the deployable step with the fault policy (README "Fault policy"): any sample is
 *   accepted; a lost u_{i-1} (NaN / +-Inf) is predicted by the last finite one for up to cfg.n_bridge
 *   samples in a row (SMO_EVENT_BRIDGED: the sample stays usable; README "Lost V2V message"); an unusable
 *   one (NaN, +-Inf, or outside the plausibility limits of smo_config) is bridged; gaps, restarts and restored checkpoints go through a trust point (re-initialisation
 *   from the measurement, a residual-averaging window that corrects the dead-reckoned modes, and an
 *   alarm hold of proven length).  out->alarm is the detector's decision; out->phase says whether it
 *   is armed.  A sample whose step, window residual sum or window correction would leave the state bound
 *   (a non-finite result, or an entry beyond SMO_STATE_ABS_MAX: possible only with wide or no plausibility
 *   limits, e.g. an input of 1e300) is a numeric fault: a trust point from it (so a window whose sum cannot
 *   take the sample restarts from it instead of leaving it out of its mean), or, if that fails too, the sample is
 *   bridged like a NaN (SMO_EVENT_NUMERIC | SMO_EVENT_UNUSABLE).  A residual bundle's residuals keep their own state within
 *   the same bound (smo_residual.h: a sample that would leave it empties their window).  So under every
 *   configuration smo_check_config accepts, the state after smo_update passes smo_check_state and smo_save.
 *   It fails only on NULL pointers (SMO_ERR_NULL), an uninitialised state (SMO_ERR_CHECKPOINT) or an
 *   exhausted counter (SMO_ERR_ARG), and then leaves the state untouched.
 *
 * smo_step -- the raw step of the paper (eq. (SMO), (EOI), thm:threshold, thm:attack_est): forms
 *   [y1; y2] = T_y y~, runs the input filter z, the SMO, the EOI, the threshold event logic, the alarm
 *   (after cfg.t_transient) and the attack estimate Delta_hat = -G^+ nu_fil, fills *out with the values
 *   at t_k and advances the state to t_{k+1}.  A residual bundle's residuals do not run in it: *out reports
 *   them not armed (residual_armed 0, residual and residual_threshold NaN), and their window empties (a sample
 *   they do not see breaks it; a later smo_update re-arms each after its window).  A non-finite input returns
 *   SMO_ERR_NONFINITE, one outside the plausibility limits SMO_ERR_IMPLAUSIBLE, a non-finite result
 *   SMO_ERR_NUMERIC; all leave the state and *out untouched.  The raw step has no state bound: it commits
 *   any finite result, so without plausibility limits a huge input can leave a state that smo_check_state
 *   and smo_save refuse (the paper's detector as it is, e.g. for comparisons; deploy smo_update).
 *
 * Every error return of every function leaves *st untouched (smo_run / smo_run_update: as the samples
 * before the failing one, *n_done, left it).
 */
#ifndef SMO_API_H
#define SMO_API_H

#include <stddef.h>
#include <stdint.h>

#include "smo_design.h"

#ifdef __cplusplus
extern "C" {
#endif

/* ---- symbol prefix ------------------------------------------------------------------------- */
#define SMO_CAT_(a, b) a##b
#define SMO_CAT(a, b) SMO_CAT_(a, b)
#define SMO_SYM(name) SMO_CAT(SMO_PREFIX, name)
#ifndef SMO_NO_SHORT_NAMES
#define smo_default_config SMO_SYM(default_config)
#define smo_check_config SMO_SYM(check_config)
#define smo_init SMO_SYM(init)
#define smo_init_from_measurement SMO_SYM(init_from_measurement)
#define smo_step SMO_SYM(step)
#define smo_update SMO_SYM(update)
#define smo_resync SMO_SYM(resync)
#define smo_request_resync SMO_SYM(request_resync)
#define smo_run SMO_SYM(run)
#define smo_run_update SMO_SYM(run_update)
#define smo_get_internal SMO_SYM(get_internal)
#define smo_set_internal SMO_SYM(set_internal)
#define smo_save SMO_SYM(save)
#define smo_restore SMO_SYM(restore)
#define smo_check_state SMO_SYM(check_state)
#define smo_strerror SMO_SYM(strerror)
#define smo_sizeof_state SMO_SYM(sizeof_state)
#define smo_sizeof_config SMO_SYM(sizeof_config)
#define smo_sizeof_output SMO_SYM(sizeof_output)
#define smo_dims SMO_SYM(dims)
#define smo_sample_time SMO_SYM(sample_time)
#endif

/* ---- error codes ------------------------------------------------------------------------- */
#define SMO_OK 0
#define SMO_ERR_NULL (-1)        /* a required pointer argument is NULL */
#define SMO_ERR_NONFINITE (-2)   /* an input is NaN or +-Inf; state untouched */
#define SMO_ERR_CONFIG (-3)      /* smo_config out of range (see smo_config) */
#define SMO_ERR_WORK (-4)        /* generated work sizes exceed the compiled buffers */
#define SMO_ERR_NUMERIC (-5)     /* the result would be non-finite (or beyond SMO_STATE_ABS_MAX); state untouched */
#define SMO_ERR_GENERATED (-6)   /* the generated function reported failure */
#define SMO_ERR_ARG (-7)         /* a size argument is negative, or the sample counter is exhausted */
#define SMO_ERR_IMPLAUSIBLE (-8) /* a finite input outside the plausibility limits; state untouched */
#define SMO_ERR_CHECKPOINT (-9)  /* state or checkpoint invalid (uninitialised, corrupt, other design) */

/* ---- bounds of the state (smo_check_state) and of the configuration (smo_check_config) ---------- */
#define SMO_STATE_ABS_MAX 1e9 /* |every entry of s|, |acc| <= this (positions of 10^6 km); an init, a
                               * trust point, or smo_update's step, coast, window sum or correction whose
                               * result leaves it is a numeric fault */
#define SMO_NUFIL_RTOL 1e-9   /* nu_fil and the thresholds may exceed rho by this relative round-off only */
/* rho[j] <= SMO_RHO_MAX: nu_fil is part of s and reaches up to rho (1 + SMO_NUFIL_RTOL), so a larger
 * rho would let a healthy trajectory leave the state bound (unsaveable, then bridged as numeric faults) */
#define SMO_RHO_MAX (SMO_STATE_ABS_MAX / (1.0 + SMO_NUFIL_RTOL))

/* ---- threshold recursion (thm:threshold), see README ------------------------------------- */
#define SMO_THRESHOLD_PRINTED 0 /* base = nu_bar_fil(t_{2k-2}), as printed (margin compounds) */
#define SMO_THRESHOLD_ONCE 1    /* base = nu_bar_fil0(t_{2k-2}) (band margin applied once)   */

/* ---- policy phases (smo_update) and per-sample events ----------------------------------------- */
#define SMO_PHASE_NORMAL 0  /* armed: out->alarm is the detector's decision */
#define SMO_PHASE_COAST 1   /* inside a gap of unusable samples */
#define SMO_PHASE_REACH 2   /* after a short gap: waiting the proven reaching time */
#define SMO_PHASE_WINDOW 3  /* after a trust point: averaging the residual of the dead-reckoned modes */
#define SMO_PHASE_HOLD 4    /* after the correction: the proven hold, then the thresholds restart */
#define SMO_PHASE_PENDING 5 /* a trust point happens at the next usable sample (after smo_restore) */

#define SMO_EVENT_UNUSABLE 1     /* this sample was not used (see the next two bits) */
#define SMO_EVENT_NONFINITE 2    /* ... because a field is NaN or +-Inf */
#define SMO_EVENT_IMPLAUSIBLE 4  /* ... because a field is outside the plausibility limits */
#define SMO_EVENT_TRUST_POINT 8  /* the observer was re-initialised from this sample */
#define SMO_EVENT_CORRECTION 16  /* the window correction was applied after this sample (one that would leave
                                  * the state bound is not: SMO_EVENT_NUMERIC, a trust point instead) */
#define SMO_EVENT_REARMED 32     /* the hold ended after this sample; thresholds restarted at +-rho */
#define SMO_EVENT_NUMERIC 64     /* the step, window sum or correction would leave the state bound: trust
                                  * point instead (bridged if that fails too: with SMO_EVENT_UNUSABLE) */
#define SMO_EVENT_STUCK 128      /* ... unusable because a y~ channel is stuck (cfg.n_stuck) */
#define SMO_EVENT_BRIDGED 256    /* u_{i-1} was NaN / +-Inf (a lost V2V message) and was replaced by its
                                  * prediction, the last finite u_{i-1} (cfg.n_bridge; README "Lost messages") */

/* Runtime configuration, copied into the state by smo_init.  smo_default_config fills the values
 * derived at generation (codegen.trust / proofs.bounds of the design; README). */
typedef struct {
    double rho[SMO_P];    /* sliding gain per channel of y, in (0, SMO_RHO_MAX]   [units of y / s] */
    double ratio[SMO_P];  /* e2dot_bar / e2dot_under, >= 1; +INFINITY = no guarantee (thr = +-rho) */
    double t_bar[SMO_P];  /* band-crossing margin of thm:threshold, >= 0 (may be +INFINITY) [s] */
    double epsilon;       /* boundary layer: nu = -rho sat(e_y/epsilon); 0 = -rho sgn(e_y)   */
    double t_transient;   /* smo_step only: alarm suppressed while t_k < t_transient, >= 0  [s] */
    double u_lo[SMO_NU];  /* plausibility limits of u_a (lo < hi; +-INFINITY = no limit) [m/s^2] */
    double u_hi[SMO_NU];
    double y_lo[SMO_P];   /* plausibility limits of y~ (y~ order, units SMO_Y_UNITS)            */
    double y_hi[SMO_P];
    int threshold_mode;   /* SMO_THRESHOLD_PRINTED or SMO_THRESHOLD_ONCE                        */
    int n_window;         /* smo_update: residual samples averaged after a trust point, >= 0     */
    int n_hold;           /* smo_update: samples held after the correction, >= 0                 */
    int n_short;          /* smo_update: longest gap bridged by coasting; longer = trust point   */
    int n_reach;          /* smo_update: samples held after a short gap (reaching time), >= 0    */
    int n_stuck;          /* smo_update: a y~ channel bit-identical for this many samples is stuck
                           * (unusable until it changes); 0 = off (default: sensors may hold values) */
    int n_bridge;         /* smo_update: a non-finite u_{i-1} (lost message) is predicted by the last finite
                           * u_{i-1} while that is at most n_bridge samples old; 0 = off (every lost message
                           * is an unusable sample); 0 <= n_bridge <= SMO_N_BRIDGE_MAX (smo_design.h)        */
    int n_age;            /* residuals: the longest age of a held or predicted u_{i-1} their thresholds cover
                           * (J dt (1 + age), age = samples since u_{i-1} last changed, capped at n_age); 0 =
                           * every u_{i-1} taken as fresh (the default: a held V2V stream is then outside the
                           * residuals' bound; set n_age = n_bridge for held messages, README "Held V2V
                           * messages"); 0 <= n_age <= SMO_N_BRIDGE_MAX                                       */
} smo_config;

/* ---- residual hook (codegen --residuals on; smo_residual.h): state in smo_state.res, outputs and alarm bits ---- */
#ifndef SMO_RESIDUALS
#define SMO_RESIDUALS 0
#endif
#if SMO_RESIDUALS
#include "smo_residual.h"
#endif

/* length of smo_state.pre: SMO_NPRE (smo_design.h), at least 1 (C99 has no empty arrays) */
#define SMO_NPRE_DIM (SMO_NPRE > 0 ? SMO_NPRE : 1)

/* The whole observer state.  Plain data, no pointers, padding zeroed: equal states compare equal
 * with memcmp.  Checkpoint it with smo_save / smo_restore (validated, checksummed). */
typedef struct {
    uint32_t magic;       /* SMO_STATE_MAGIC */
    uint32_t version;     /* SMO_STATE_VERSION */
    uint32_t design_id;   /* SMO_DESIGN_ID: checkpoints of another bundle are rejected */
    uint32_t checksum;    /* FNV-1a of the rest, set by smo_save (0 in a live state) */
    int64_t k;            /* sample counter: t_k = k SMO_DT (ev[SMO_EV_K] mirrors it) */
    int64_t k_trust;      /* sample of the last trust point, -1 if none */
    int64_t k_phase_end;  /* REACH / HOLD end at this sample */
    int64_t gap;          /* consecutive unusable samples (COAST) */
    int64_t n_acc;        /* residual samples accumulated (WINDOW) */
    int32_t phase;        /* SMO_PHASE_* */
    int32_t gap_soft;     /* the gap began while armed: a short one may end in a soft resync */
    smo_config cfg;
    double par[SMO_NPAR]; /* cfg packed for the generated code */
    double pre[SMO_NPRE_DIM]; /* the step's subexpressions of par alone (smo_gen_pre at init) */
    double exp_tab[SMO_EXP_ROWS][2 * SMO_P]; /* row n: [e^{a t~}; e^{a t_+}] of thm:threshold for a period of
                                              * n samples (smo_gen_exp at init; longer ones on demand) */
    double s[SMO_NS];     /* [z (H); x_T hat (NX); nu_fil (P)] */
    double ev[SMO_NEV];   /* [k; last sign; k start; thr_hi0; thr_lo0; thr_hi; thr_lo] (P each) */
    double acc[SMO_P];    /* residual sum of the window (y~ order) */
    double u_last[SMO_NU]; /* last usable u_a (held while coasting) */
    double y_prev[SMO_P];  /* last finite value of each y~ channel (stuck detection) */
    int64_t n_same[SMO_P]; /* consecutive samples equal to y_prev */
    double u_prev_ref;     /* last finite u_{i-1} received (the prediction of a lost one); NaN: none yet */
    int64_t u_age;         /* samples since u_{i-1} last changed value (a predicted or bit-identical one
                            * counts), 0 .. cfg.n_bridge */
    int64_t u_lost;        /* consecutive non-finite u_{i-1}, 0 .. cfg.n_bridge + 1 (beyond n_bridge: none
                            * predicted, the sample is unusable) */
#if SMO_RESIDUALS /* residual hook */
    smo_residual_state res; /* the residuals' window (smo_residual.h); saved with the state, reset on restore */
#endif
} smo_state;

/* Everything the observer says about sample t_k.  Channel order is y = [y1; z] = T_y order
 * (SMO_Y_CHANNELS in smo_design.h), estimate order is Delta = [Delta u; Delta y2].  For an unusable
 * sample (smo_update) y, e_y, nu and estimate are NaN. */
typedef struct {
    double t;                      /* t_k = k * SMO_DT [s] */
    double y[SMO_P];               /* extended output y = [y1; z] */
    double e_y[SMO_P];             /* output error e_y = y_hat - y */
    double nu[SMO_P];              /* output injection nu = -rho sgn(e_y) */
    double nu_fil[SMO_P];          /* EOI nu_fil (eq. EOI) */
    double threshold[SMO_P];       /* upper threshold nu_bar_fil (thm:threshold) */
    double threshold_lo[SMO_P];    /* lower threshold (mirror construction) */
    double estimate[SMO_NDELTA];   /* attack estimate Delta_hat = -G^+ nu_fil (thm:attack_est) */
    double xhat[SMO_NX];           /* state estimate x_T hat = [x1 hat; x2 hat] */
    int64_t k;                     /* sample counter */
    int alarm;                     /* smo_step: outside and t_k >= t_transient; smo_update: outside and armed */
    int alarm_mask;                /* bit j set: channel j (0-based, y order) counts in alarm */
    int alarm_raw;                 /* nu_fil outside the thresholds, whatever the phase */
    int alarm_mask_raw;
    int phase;                     /* SMO_PHASE_* while this sample was processed */
    int events;                    /* SMO_EVENT_* bits */
#if SMO_RESIDUALS /* residual hook: alarm_mask bit SMO_ALARM_RES_SHIFT + r (SMO_ALARM_RES_*) is residual r */
    /* smo_update only: the raw smo_step runs no residuals and reports none (armed 0, residual and threshold NaN) */
    int residual_armed;                       /* bit r: the window of residual r is full */
    int residual_pad;                         /* 0 */
    double residual[SMO_RES_N];               /* residual r at the last block end (NaN while not armed) */
    double residual_threshold[SMO_RES_N];     /* its certified threshold (NaN while not armed) */
#endif
} smo_output;

/* Fill cfg with the defaults derived at generation (SMO_DEFAULT_* in smo_design.h).
 * SMO_OK, or SMO_ERR_NULL. */
int smo_default_config(smo_config *cfg);

/* Check a configuration: SMO_OK or SMO_ERR_CONFIG / SMO_ERR_NULL. */
int smo_check_config(const smo_config *cfg);

/* Start the observer at a TRUSTED physical state estimate xtilde0[SMO_NXT] (SMO_XTILDE_NAMES) and
 * the input filter state z0[SMO_H]; nu_fil(0) = 0, thresholds +-rho, k = 0, phase NORMAL.  Both inits
 * also compute what the step needs of the configuration alone: par, pre and exp_tab (smo_state). */
int smo_init(smo_state *st, const smo_config *cfg, const double xtilde0[SMO_NXT], const double z0[]);

/* Start from one measurement (a trust point at k = 0): x~(0) = C~^+ (y~ - c~), z(0) = y2 of y_meas;
 * smo_update then runs the window and the hold.  SMO_ERR_IMPLAUSIBLE past the limits, SMO_ERR_NUMERIC if
 * the initial state would leave the state bound (both: st untouched; wait for the next sample). */
int smo_init_from_measurement(smo_state *st, const smo_config *cfg, const double y_meas[SMO_P]);

/* The raw step (see the header comment).  out may be NULL (state advanced, nothing reported). */
int smo_step(smo_state *st, const double u_a[SMO_NU], const double y_meas[SMO_P], smo_output *out);

/* The step with the fault policy (see the header comment).  out may be NULL. */
int smo_update(smo_state *st, const double u_a[SMO_NU], const double y_meas[SMO_P], smo_output *out);

/* A trust point now: re-initialise from y_meas (usable: finite and plausible) keeping the
 * configuration and the counter; smo_update then runs the window and the hold.  Call it before
 * passing the same sample to smo_update.  SMO_ERR_NONFINITE / SMO_ERR_IMPLAUSIBLE / SMO_ERR_NUMERIC leave
 * st untouched. */
int smo_resync(smo_state *st, const double y_meas[SMO_P]);

/* Make the next usable sample of smo_update a trust point (e.g. after a restart of the sensors). */
int smo_request_resync(smo_state *st);

/* n samples in a loop (smo_step / smo_update): u_a is n x SMO_NU and y_meas n x SMO_P (row-major),
 * out an array of n (or NULL).  smo_run stops at the first failing sample and returns its code;
 * *n_done (may be NULL) receives the number of samples completed. */
int smo_run(smo_state *st, long n, const double *u_a, const double *y_meas, smo_output *out,
            long *n_done);
int smo_run_update(smo_state *st, long n, const double *u_a, const double *y_meas, smo_output *out,
                   long *n_done);

/* Copy the internal vectors out / in (tests, low-level checkpointing).  set validates them like
 * smo_check_state (counter a non-negative integer below 2^53, signs in {-1,0,1}, event starts in
 * [0, k], thresholds and nu_fil within +-rho, |s| <= SMO_STATE_ABS_MAX): SMO_ERR_NONFINITE or
 * SMO_ERR_CHECKPOINT leave st untouched; the counter k follows ev[SMO_EV_K], and the policy's counts that
 * depend on it (k_trust, gap, k_phase_end, n_same) are clamped to the new k, so that the state still passes
 * smo_check_state and smo_save (the u_{i-1} counts u_age, u_lost and the residuals' age_max are bounded by
 * cfg.n_bridge, not by k: they are left as they are). */
int smo_get_internal(const smo_state *st, double s[SMO_NS], double ev[SMO_NEV]);
int smo_set_internal(smo_state *st, const double s[SMO_NS], const double ev[SMO_NEV]);

/* Checkpoints: smo_save copies st into *ckpt with its checksum; smo_restore validates *ckpt
 * (magic, version, design, checksum, configuration, every field as smo_set_internal) and copies it
 * into *st, which then makes a trust point at the next usable sample of smo_update (the time since
 * the checkpoint is unknown).  On any failure *st is untouched and the code is SMO_ERR_CHECKPOINT. */
int smo_save(const smo_state *st, smo_state *ckpt);
int smo_restore(smo_state *st, const smo_state *ckpt);

/* Validate a live state (as smo_restore, without the checksum): SMO_OK or SMO_ERR_CHECKPOINT. */
int smo_check_state(const smo_state *st);

/* A static string describing an error code. */
const char *smo_strerror(int code);

/* Introspection for bindings: sizes of the structs and the dimensions
 * dims[0..SMO_NDIMS-1] = P, H, NX, NXT, NDELTA, NS, NEV, NPAR, NU, STATE_VERSION. */
#define SMO_NDIMS 10
size_t smo_sizeof_state(void);
size_t smo_sizeof_config(void);
size_t smo_sizeof_output(void);
void smo_dims(int dims[SMO_NDIMS]);
double smo_sample_time(void);

#ifdef __cplusplus
}
#endif

#endif /* SMO_API_H */
