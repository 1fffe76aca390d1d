/*
 * smo_internal.h -- what the hand-written C files of the bundle share.  Not part of the API (that is
 * smo_api.h): the declarations below may change with any version of the bundle.
 *
 *   smo_api.c         configuration, initialisation, the raw step and the step core, introspection
 *   smo_policy.c      the fault policy: smo_update as named steps, smo_resync, smo_request_resync
 *   smo_checkpoint.c  validation and checkpoints: smo_check_state, smo_save, smo_restore, get/set internal
 *
 * A function shared between these files has external linkage under the bundle's prefix (the macros below
 * map smo_step_core to SMO_SYM(internal_step_core), ...), so bundles of different designs still link into
 * one binary.  A new C file of the bundle includes this header, declares what it shares in a section of its
 * own at the end (with its own prefixed macros), and is added to LIB_SRC in the Makefile and to
 * LIBRARY_SOURCES in codegen/bundle.py.
 */
#ifndef SMO_INTERNAL_H
#define SMO_INTERNAL_H

#include <float.h>
#include <math.h>
#include <string.h>

#include "smo_api.h"
#include "smo_generated.h"

/* ---- the generated functions under the bundle's prefix ---------------------------------------- */
#define GEN_STEP SMO_SYM(gen_step)
#define GEN_INIT SMO_SYM(gen_init)
#define GEN_GUESS SMO_SYM(gen_guess)
#define GEN_COAST SMO_SYM(gen_coast)
#define GEN_RESID SMO_SYM(gen_resid)
#define GEN_CORRECT SMO_SYM(gen_correct)
#define GEN_PRE SMO_SYM(gen_pre)
#define GEN_EXP SMO_SYM(gen_exp)
#define GEN_SZ(f, what) SMO_CAT(f, what)

#define SMO_MAX2(a, b) ((a) > (b) ? (a) : (b))
#define SMO_MAX8(what)                                                                              \
    SMO_MAX2(SMO_MAX2(SMO_MAX2(GEN_SZ(GEN_STEP, what), GEN_SZ(GEN_INIT, what)),                     \
                      SMO_MAX2(GEN_SZ(GEN_GUESS, what), GEN_SZ(GEN_COAST, what))),                  \
             SMO_MAX2(SMO_MAX2(GEN_SZ(GEN_RESID, what), GEN_SZ(GEN_CORRECT, what)),                 \
                      SMO_MAX2(GEN_SZ(GEN_PRE, what), GEN_SZ(GEN_EXP, what))))
#define SMO_SZ_ARG SMO_MAX8(_SZ_ARG)
#define SMO_SZ_RES SMO_MAX8(_SZ_RES)
#define SMO_SZ_IW SMO_MAX8(_SZ_IW)
#define SMO_SZ_W SMO_MAX8(_SZ_W)

/* work buffers of one call of a generated function (on the caller's stack) */
typedef struct {
    const casadi_real *arg[SMO_SZ_ARG + 1];
    casadi_real *res[SMO_SZ_RES + 1];
    casadi_int iw[SMO_SZ_IW + 1];
    casadi_real w[SMO_SZ_W + 1];
} smo_work;

#define SMO_CALL(f, wk) f((wk).arg, (wk).res, (wk).iw, (wk).w, 0)

/* offsets of the packed parameter vector (codegen.observer.Layout.par_slices) */
#define SMO_PAR_RHO 0
#define SMO_PAR_RATIO (SMO_P)
#define SMO_PAR_TBAR (2 * SMO_P)
#define SMO_PAR_EPS (3 * SMO_P)
#define SMO_PAR_TTR (3 * SMO_P + 1)
#define SMO_PAR_MODE (3 * SMO_P + 2)

/* the counter stays exact in the double ev[SMO_EV_K] of the generated code */
#define SMO_K_MAX 9007199254740991LL /* 2^53 - 1 */

/* one finiteness accumulation instead of a branch per entry: x - x is +0 for a finite x and NaN for
 * +-Inf or NaN, and NaN propagates through the sum (IEEE 754; the bundle never uses -ffast-math) */
static inline double smo_finite_acc(double acc, const double *x, int n) {
    int i;
    for (i = 0; i < n; ++i) acc += x[i] - x[i];
    return acc;
}

static inline int smo_all_finite(const double *x, int n) { return smo_finite_acc(0.0, x, n) == 0.0; }

/* every entry within +-bound; bound = DBL_MAX: every entry finite (a NaN fails the comparison too) */
static inline int smo_within(const double *x, int n, double bound) {
    int i, ok = 1;
    for (i = 0; i < n; ++i) ok &= fabs(x[i]) <= bound;
    return ok;
}

/* every entry finite and within the state bound SMO_STATE_ABS_MAX */
static inline int smo_in_range(const double *x, int n) { return smo_within(x, n, SMO_STATE_ABS_MAX); }

static inline int smo_live(const smo_state *st) {
    return st->magic == SMO_STATE_MAGIC && st->version == SMO_STATE_VERSION && st->design_id == SMO_DESIGN_ID;
}

/* ---- smo_api.c ------------------------------------------------------------------------------------ */
#define smo_check_work SMO_SYM(internal_check_work)
#define smo_pack SMO_SYM(internal_pack)
#define smo_precompute SMO_SYM(internal_precompute)
#define smo_classify SMO_SYM(internal_classify)
#define smo_reset_events SMO_SYM(internal_reset_events)
#define smo_reinit SMO_SYM(internal_reinit)
#define smo_step_core SMO_SYM(internal_step_core)

/* every generated function's work sizes within the compiled buffers: SMO_OK, SMO_ERR_WORK or _GENERATED */
int smo_check_work(void);
/* cfg packed into the generated code's parameter vector (codegen.observer.Layout.par_slices) */
void smo_pack(const smo_config *cfg, double par[SMO_NPAR]);
/* pre and exp_tab of smo_state from par (smo_gen_pre, smo_gen_exp at n = 0..SMO_EXP_ROWS-1) */
int smo_precompute(const double par[SMO_NPAR], double pre[], double tab[][2 * SMO_P]);
/* SMO_OK, SMO_ERR_NONFINITE or SMO_ERR_IMPLAUSIBLE for one sample (u_a may be NULL: y only) */
int smo_classify(const smo_config *cfg, const double *u_a, const double *y);
/* the thresholds' event state as at init, at the current counter */
void smo_reset_events(smo_state *st);
/* a trust point: re-initialise from one usable measurement, keeping cfg and k; st partly written on failure */
int smo_reinit(smo_state *st, const double y_meas[]);
/* the generated step on validated input; commits (and fills *out) only a result with |s| <= bound (the
 * policy: SMO_STATE_ABS_MAX; the raw smo_step: DBL_MAX, any finite result), else SMO_ERR_NUMERIC */
int smo_step_core(smo_state *st, const double u_a[], const double y_meas[], smo_output *out, double bound);

#endif /* SMO_INTERNAL_H */
