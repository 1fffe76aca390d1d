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
 *
 * Per sample t_k = k * SMO_DT call smo_step once with the RAW received data:
 *   u_a[2]           = [u_{i-1} as received over the network, u_i of car i itself]   [m/s^2]
 *   y_meas[SMO_P]    = the measurements y~ of car i in y~ order (attacked or not):
 *                      SMO_Y_NAMES, units SMO_Y_UNITS (see smo_design.h / README)
 * smo_step forms [y1; y2] = T_y y~, runs the input filter z, the SMO (eq. SMO), the EOI
 * (eq. EOI), the threshold event logic (thm:threshold), the alarm and the attack estimate
 * (thm:attack_est, with the corrected sign Delta_hat = -G^+ nu_fil), and fills smo_output
 * with the values at t_k.  Then it advances the internal state to t_{k+1}.
 *
 * Errors: every function returns SMO_OK (0) or a negative code.  A non-finite input
 * (NaN, +Inf, -Inf) makes smo_step return SMO_ERR_NONFINITE and leaves BOTH the state and
 * *out untouched; the caller may skip the sample and call again with the next one.
 */
#ifndef SMO_API_H
#define SMO_API_H

#include <stddef.h>

#include "smo_design.h"

#ifdef __cplusplus
extern "C" {
#endif

/* ---- error codes ------------------------------------------------------------------------- */
#define SMO_OK 0
#define SMO_ERR_NULL (-1)      /* a required pointer argument is NULL */
#define SMO_ERR_NONFINITE (-2) /* an input is NaN or +-Inf; state untouched */
#define SMO_ERR_CONFIG (-3)    /* smo_config out of range (see smo_config) */
#define SMO_ERR_WORK (-4)      /* generated work sizes exceed the compiled buffers */
#define SMO_ERR_NUMERIC (-5)   /* the update produced a non-finite value; state untouched */
#define SMO_ERR_GENERATED (-6) /* the generated function reported failure */
#define SMO_ERR_ARG (-7)       /* a size argument is negative */

/* ---- threshold recursion (thm:threshold), see README ------------------------------------- */
#define SMO_THRESHOLD_PRINTED 0 /* base = nu_bar_fil(t_{2k-2}), as printed (margin compounds) */
#define SMO_THRESHOLD_ONCE 1    /* base = nu_bar_fil0(t_{2k-2}) (band margin applied once)   */

/* Runtime configuration, copied into the state by smo_init.  smo_default_config fills the
 * values derived at generation (proofs.bounds.threshold_constants of the design). */
typedef struct {
    double rho[SMO_P];    /* sliding gain per channel of y, > 0                [units of y / s] */
    double ratio[SMO_P];  /* e2dot_bar / e2dot_under, >= 1; +INFINITY = no guarantee (thr = +-rho) */
    double t_bar[SMO_P];  /* band-crossing margin of thm:threshold, >= 0 (may be +INFINITY) [s] */
    double epsilon;       /* boundary layer: nu = -rho sat(e_y/epsilon); 0 = -rho sgn(e_y)   */
    double t_transient;   /* alarm suppressed while t_k < t_transient, >= 0                 [s] */
    int threshold_mode;   /* SMO_THRESHOLD_PRINTED or SMO_THRESHOLD_ONCE                        */
} smo_config;

/* The whole observer state.  Plain data, no pointers: may be copied with memcpy/assignment
 * (checkpointing) and needs no cleanup. */
typedef struct {
    smo_config cfg;
    double par[SMO_NPAR]; /* cfg packed for the generated code */
    double s[SMO_NS];     /* [z (H); x_T hat (NX); nu_fil (P)] */
    double ev[SMO_NEV];   /* [k; last sign; k start; thr_hi0; thr_lo0; thr_hi; thr_lo] (P each) */
} smo_state;

/* Everything the observer says about sample t_k.  Channel order is y = [y1; z] = T_y order
 * (SMO_Y_CHANNELS in smo_design.h), estimate order is Delta = [Delta u; Delta y2]. */
typedef struct {
    double t;                      /* t_k = k * SMO_DT [s] */
    double y[SMO_P];               /* extended output y = [y1; z] */
    double e_y[SMO_P];             /* output error e_y = y_hat - y */
    double nu[SMO_P];              /* output injection nu = -rho sgn(e_y) */
    double nu_fil[SMO_P];          /* EOI nu_fil (eq. EOI) */
    double threshold[SMO_P];       /* upper threshold nu_bar_fil (thm:threshold), > 0 */
    double threshold_lo[SMO_P];    /* lower threshold (mirror construction), < 0 */
    double estimate[SMO_NDELTA];   /* attack estimate Delta_hat = -G^+ nu_fil (thm:attack_est) */
    double xhat[SMO_NX];           /* state estimate x_T hat = [x1 hat; x2 hat] */
    int alarm;                     /* 1 if any channel is outside its thresholds (t_k >= t_transient) */
    int alarm_mask;                /* bit j set: channel j (0-based, y order) outside */
} smo_output;

/* Fill cfg with the defaults derived at generation (SMO_DEFAULT_* in smo_design.h). */
void smo_default_config(smo_config *cfg);

/* Check a configuration: SMO_OK or SMO_ERR_CONFIG / SMO_ERR_NULL. */
int smo_check_config(const smo_config *cfg);

/* Start the observer at the physical state estimate xtilde0[SMO_NXT] (SMO_XTILDE_NAMES) and
 * the input filter state z0[SMO_H]; nu_fil(0) = 0, thresholds +-rho, k = 0. */
int smo_init(smo_state *st, const smo_config *cfg, const double xtilde0[], const double z0[]);

/* Start from one measurement: x~(0) = C~^+ (y~ - c~) (minimum norm), z(0) = y2 of y_meas. */
int smo_init_from_measurement(smo_state *st, const smo_config *cfg, const double y_meas[]);

/* One sample: see the header comment.  out may be NULL (state advanced, nothing reported). */
int smo_step(smo_state *st, const double u_a[2], const double y_meas[], smo_output *out);

/* n samples in a loop: u_a is n x 2 and y_meas n x SMO_P (row-major), out an array of n
 * (or NULL).  Stops at the first failing sample and returns its code; *n_done (may be NULL)
 * receives the number of samples completed. */
int smo_run(smo_state *st, long n, const double *u_a, const double *y_meas, smo_output *out,
            long *n_done);

/* Copy the internal vectors out / in (checkpointing, tests).  set rejects non-finite values. */
int smo_get_internal(const smo_state *st, double s[], double ev[]);
int smo_set_internal(smo_state *st, const double s[], const double ev[]);

/* A static string describing an error code. */
const char *smo_strerror(int code);

/* Introspection for bindings: sizes of the structs and the dimensions
 * dims[0..8] = P, H, NX, NXT, NDELTA, NS, NEV, NPAR, NU. */
size_t smo_sizeof_state(void);
size_t smo_sizeof_config(void);
size_t smo_sizeof_output(void);
void smo_dims(int dims[9]);
double smo_sample_time(void);

#ifdef __cplusplus
}
#endif

#endif /* SMO_API_H */
