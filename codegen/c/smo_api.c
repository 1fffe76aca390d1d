/*
 * smo_api.c -- hand-written C API over the CasADi-generated observer (see smo_api.h).
 *
 * No dynamic allocation, no global mutable state: the generated functions are called with
 * pointer arrays and work buffers on the stack (one smo_work, sized from the generated *_SZ_*
 * macros of all eight functions and checked against their *_work() functions at init).
 */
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
/* a state entry beyond this is a corrupt checkpoint (positions of 10^6 km) */
#define SMO_STATE_ABS_MAX 1e9
/* nu_fil and the thresholds may exceed rho by round-off only */
#define SMO_NUFIL_RTOL 1e-9

/* one finiteness accumulation instead of a branch per entry: x - x is +0 for a finite x and NaN for
 * +-Inf or NaN, and NaN propagates through the sum (IEEE 754; the bundle never uses -ffast-math) */
static double smo_finite_acc(double acc, const double *x, int n) {
    int i;
    for (i = 0; i < n; ++i) acc += x[i] - x[i];
    return acc;
}

static int smo_all_finite(const double *x, int n) { return smo_finite_acc(0.0, x, n) == 0.0; }

static int smo_check_one_work(int (*work)(casadi_int *, casadi_int *, casadi_int *, casadi_int *)) {
    casadi_int a = 0, r = 0, iw = 0, w = 0;
    if (work(&a, &r, &iw, &w)) return SMO_ERR_GENERATED;
    if (a > SMO_SZ_ARG || r > SMO_SZ_RES || iw > SMO_SZ_IW || w > SMO_SZ_W) return SMO_ERR_WORK;
    return SMO_OK;
}

static int smo_check_work(void) {
    int rc = smo_check_one_work(GEN_SZ(GEN_STEP, _work));
    if (rc == SMO_OK) rc = smo_check_one_work(GEN_SZ(GEN_INIT, _work));
    if (rc == SMO_OK) rc = smo_check_one_work(GEN_SZ(GEN_GUESS, _work));
    if (rc == SMO_OK) rc = smo_check_one_work(GEN_SZ(GEN_COAST, _work));
    if (rc == SMO_OK) rc = smo_check_one_work(GEN_SZ(GEN_RESID, _work));
    if (rc == SMO_OK) rc = smo_check_one_work(GEN_SZ(GEN_CORRECT, _work));
    if (rc == SMO_OK) rc = smo_check_one_work(GEN_SZ(GEN_PRE, _work));
    if (rc == SMO_OK) rc = smo_check_one_work(GEN_SZ(GEN_EXP, _work));
    return rc;
}

int smo_default_config(smo_config *cfg) {
    static const double rho[SMO_P] = SMO_DEFAULT_RHO;
    static const double ratio[SMO_P] = SMO_DEFAULT_RATIO;
    static const double t_bar[SMO_P] = SMO_DEFAULT_T_BAR;
    static const double u_lo[SMO_NU] = SMO_DEFAULT_U_LO;
    static const double u_hi[SMO_NU] = SMO_DEFAULT_U_HI;
    static const double y_lo[SMO_P] = SMO_DEFAULT_Y_LO;
    static const double y_hi[SMO_P] = SMO_DEFAULT_Y_HI;
    if (!cfg) return SMO_ERR_NULL;
    memset(cfg, 0, sizeof *cfg);
    memcpy(cfg->rho, rho, sizeof rho);
    memcpy(cfg->ratio, ratio, sizeof ratio);
    memcpy(cfg->t_bar, t_bar, sizeof t_bar);
    cfg->epsilon = SMO_DEFAULT_EPSILON;
    cfg->t_transient = SMO_DEFAULT_T_TRANSIENT;
    memcpy(cfg->u_lo, u_lo, sizeof u_lo);
    memcpy(cfg->u_hi, u_hi, sizeof u_hi);
    memcpy(cfg->y_lo, y_lo, sizeof y_lo);
    memcpy(cfg->y_hi, y_hi, sizeof y_hi);
    cfg->threshold_mode = SMO_DEFAULT_THRESHOLD_MODE;
    cfg->n_window = SMO_DEFAULT_N_WINDOW;
    cfg->n_hold = SMO_DEFAULT_N_HOLD;
    cfg->n_short = SMO_DEFAULT_N_SHORT;
    cfg->n_reach = SMO_DEFAULT_N_REACH;
    cfg->n_stuck = SMO_DEFAULT_N_STUCK;
    return SMO_OK;
}

/* lo < hi, neither NaN; +-INFINITY allowed (no limit) */
static int smo_limits_ok(const double *lo, const double *hi, int n) {
    int i;
    for (i = 0; i < n; ++i) {
        if (!(lo[i] < hi[i])) return 0;
    }
    return 1;
}

int smo_check_config(const smo_config *cfg) {
    int j;
    if (!cfg) return SMO_ERR_NULL;
    for (j = 0; j < SMO_P; ++j) {
        if (!(isfinite(cfg->rho[j]) && cfg->rho[j] > 0.0)) return SMO_ERR_CONFIG;
        if (!(cfg->ratio[j] >= 1.0)) return SMO_ERR_CONFIG;  /* NaN fails too; +Inf allowed */
        if (!(cfg->t_bar[j] >= 0.0)) return SMO_ERR_CONFIG;  /* NaN fails too; +Inf allowed */
    }
    if (!(isfinite(cfg->epsilon) && cfg->epsilon >= 0.0)) return SMO_ERR_CONFIG;
    if (!(isfinite(cfg->t_transient) && cfg->t_transient >= 0.0)) return SMO_ERR_CONFIG;
    if (!smo_limits_ok(cfg->u_lo, cfg->u_hi, SMO_NU) || !smo_limits_ok(cfg->y_lo, cfg->y_hi, SMO_P))
        return SMO_ERR_CONFIG;
    if (cfg->threshold_mode != SMO_THRESHOLD_PRINTED && cfg->threshold_mode != SMO_THRESHOLD_ONCE)
        return SMO_ERR_CONFIG;
    if (cfg->n_window < 0 || cfg->n_hold < 0 || cfg->n_short < 0 || cfg->n_reach < 0 || cfg->n_stuck < 0)
        return SMO_ERR_CONFIG;
    return SMO_OK;
}

/* field-by-field copy into zeroed memory: the caller's padding never reaches the state */
static void smo_copy_config(smo_config *dst, const smo_config *src) {
    memset(dst, 0, sizeof *dst);
    memcpy(dst->rho, src->rho, sizeof src->rho);
    memcpy(dst->ratio, src->ratio, sizeof src->ratio);
    memcpy(dst->t_bar, src->t_bar, sizeof src->t_bar);
    dst->epsilon = src->epsilon;
    dst->t_transient = src->t_transient;
    memcpy(dst->u_lo, src->u_lo, sizeof src->u_lo);
    memcpy(dst->u_hi, src->u_hi, sizeof src->u_hi);
    memcpy(dst->y_lo, src->y_lo, sizeof src->y_lo);
    memcpy(dst->y_hi, src->y_hi, sizeof src->y_hi);
    dst->threshold_mode = src->threshold_mode;
    dst->n_window = src->n_window;
    dst->n_hold = src->n_hold;
    dst->n_short = src->n_short;
    dst->n_reach = src->n_reach;
    dst->n_stuck = src->n_stuck;
}

static void smo_pack(const smo_config *cfg, double par[SMO_NPAR]) {
    memcpy(par + SMO_PAR_RHO, cfg->rho, sizeof cfg->rho);
    memcpy(par + SMO_PAR_RATIO, cfg->ratio, sizeof cfg->ratio);
    memcpy(par + SMO_PAR_TBAR, cfg->t_bar, sizeof cfg->t_bar);
    par[SMO_PAR_EPS] = cfg->epsilon;
    par[SMO_PAR_TTR] = cfg->t_transient;
    par[SMO_PAR_MODE] = (double)cfg->threshold_mode;
}

/* what the step needs of par alone, once per configuration instead of every sample (bit-identical):
 * pre, its subexpressions of par (exp(A_nu,jj t_bar_j), ...; codegen.bundle.split_parametric), and
 * tab, the event logic's exponentials of a period of n = 0..SMO_EXP_ROWS-1 samples (smo_gen_exp) */
static int smo_precompute(const double par[SMO_NPAR], double pre[], double tab[][2 * SMO_P]) {
    smo_work wk;
    double n[SMO_P];
    int i, j;
    wk.arg[0] = par;
    wk.res[0] = pre;
    if (SMO_CALL(GEN_PRE, wk)) return SMO_ERR_GENERATED;
    for (i = 0; i < SMO_EXP_ROWS; ++i) {
        for (j = 0; j < SMO_P; ++j) n[j] = (double)i;
        wk.arg[0] = n;
        wk.arg[1] = par;
        wk.res[0] = tab[i];
        if (SMO_CALL(GEN_EXP, wk)) return SMO_ERR_GENERATED;
    }
    return SMO_OK;
}

/* ex = [e^{a t~}; e^{a t_+}] of thm:threshold for the period of n_j = k - k_start_j samples that ends at t_k
 * (ev[SMO_EV_K] = k): row n_j of exp_tab, or smo_gen_exp for all channels when one period is longer.
 * k - k_start is exact in doubles (integers below 2^53), so a row and the generated function agree bit for
 * bit with the exponentials the unsplit step computes (codegen.observer.period_exps). */
static int smo_period_exps(const smo_state *st, const double ev[], double ex[2 * SMO_P]) {
    double n[SMO_P];
    int j, far = 0;
    for (j = 0; j < SMO_P; ++j) {
        n[j] = ev[SMO_EV_K] - ev[SMO_EV_KSTART + j];
        if (n[j] >= 0.0 && n[j] < (double)SMO_EXP_ROWS) {
            const double *row = st->exp_tab[(int)n[j]];
            ex[j] = row[j];
            ex[SMO_P + j] = row[SMO_P + j];
        } else {
            far = 1; /* NaN too */
        }
    }
    if (far) {
        smo_work wk;
        wk.arg[0] = n;
        wk.arg[1] = st->par;
        wk.res[0] = ex;
        if (SMO_CALL(GEN_EXP, wk)) return SMO_ERR_GENERATED;
    }
    return SMO_OK;
}

/* SMO_OK, SMO_ERR_NONFINITE or SMO_ERR_IMPLAUSIBLE for one sample (u_a may be NULL: y only) */
static int smo_classify(const smo_config *cfg, const double *u_a, const double *y) {
    int j, bad = SMO_OK;
    /* non-finite anywhere wins over implausible anywhere */
    if (smo_finite_acc(u_a ? smo_finite_acc(0.0, u_a, SMO_NU) : 0.0, y, SMO_P) != 0.0) return SMO_ERR_NONFINITE;
    for (j = 0; u_a && j < SMO_NU; ++j) {
        if (u_a[j] < cfg->u_lo[j] || u_a[j] > cfg->u_hi[j]) bad = SMO_ERR_IMPLAUSIBLE;
    }
    for (j = 0; j < SMO_P; ++j) {
        if (y[j] < cfg->y_lo[j] || y[j] > cfg->y_hi[j]) bad = SMO_ERR_IMPLAUSIBLE;
    }
    return bad;
}

/* the thresholds' event state as at init, at the current counter (thm:threshold's initial condition) */
static void smo_reset_events(smo_state *st) {
    int j;
    st->ev[SMO_EV_K] = (double)st->k;
    for (j = 0; j < SMO_P; ++j) {
        st->ev[SMO_EV_LAST + j] = 0.0;
        st->ev[SMO_EV_KSTART + j] = (double)st->k;
        st->ev[SMO_EV_HI0 + j] = st->cfg.rho[j];
        st->ev[SMO_EV_LO0 + j] = -st->cfg.rho[j];
        st->ev[SMO_EV_HI + j] = st->cfg.rho[j];
        st->ev[SMO_EV_LO + j] = -st->cfg.rho[j];
    }
}

/* s, ev from the generated init at x~(0), z(0); counter and event starts at st->k */
static int smo_load_initial(smo_state *st, const double xtilde0[], const double z0[]) {
    smo_work wk;
    double s[SMO_NS], ev[SMO_NEV];
    int j;
    wk.arg[0] = xtilde0;
    wk.arg[1] = SMO_H > 0 ? z0 : 0;
    wk.arg[2] = st->par;
    wk.res[0] = s;
    wk.res[1] = ev;
    if (SMO_CALL(GEN_INIT, wk)) return SMO_ERR_GENERATED;
    if (!smo_all_finite(s, SMO_NS) || !smo_all_finite(ev, SMO_NEV)) return SMO_ERR_NUMERIC;
    ev[SMO_EV_K] = (double)st->k;
    for (j = 0; j < SMO_P; ++j) ev[SMO_EV_KSTART + j] = (double)st->k;
    memcpy(st->s, s, sizeof s);
    memcpy(st->ev, ev, sizeof ev);
    return SMO_OK;
}

/* the phase after a trust point at the current sample */
static void smo_enter_window(smo_state *st) {
    memset(st->acc, 0, sizeof st->acc);
    st->n_acc = 0;
    st->k_trust = st->k;
    st->gap = 0;
    st->gap_soft = 0;
    if (st->cfg.n_window > 0) {
        st->phase = SMO_PHASE_WINDOW;
        st->k_phase_end = st->k;
    } else {
        st->phase = SMO_PHASE_HOLD;
        st->k_phase_end = st->k + 1 + st->cfg.n_hold;
    }
}

/* re-initialise from one usable measurement, keeping cfg and k (a trust point) */
static int smo_reinit(smo_state *st, const double y_meas[]) {
    smo_work wk;
    double xt0[SMO_NXT], z0[SMO_H + 1];
    int rc;
    wk.arg[0] = y_meas;
    wk.res[0] = xt0;
    wk.res[1] = z0;
    if (SMO_CALL(GEN_GUESS, wk)) return SMO_ERR_GENERATED;
    rc = smo_load_initial(st, xt0, z0);
    if (rc != SMO_OK) return rc;
    smo_enter_window(st);
    memcpy(st->y_prev, y_meas, sizeof st->y_prev);
    memset(st->n_same, 0, sizeof st->n_same);
    return SMO_OK;
}

static int smo_begin(smo_state *st, const smo_config *cfg) {
    memset(st, 0, sizeof *st);
    st->magic = SMO_STATE_MAGIC;
    st->version = SMO_STATE_VERSION;
    st->design_id = SMO_DESIGN_ID;
    st->k_trust = -1;
    smo_copy_config(&st->cfg, cfg);
    smo_pack(&st->cfg, st->par);
    return smo_precompute(st->par, st->pre, st->exp_tab);
}

int smo_init(smo_state *st, const smo_config *cfg, const double xtilde0[SMO_NXT], const double z0[]) {
    smo_state tmp;
    int rc;
    if (!st || !cfg || !xtilde0 || (SMO_H > 0 && !z0)) return SMO_ERR_NULL;
    rc = smo_check_config(cfg);
    if (rc != SMO_OK) return rc;
    rc = smo_check_work();
    if (rc != SMO_OK) return rc;
    if (!smo_all_finite(xtilde0, SMO_NXT) || (SMO_H > 0 && !smo_all_finite(z0, SMO_H))) return SMO_ERR_NONFINITE;
    rc = smo_begin(&tmp, cfg);
    if (rc != SMO_OK) return rc;
    rc = smo_load_initial(&tmp, xtilde0, z0);
    if (rc != SMO_OK) return rc;
    tmp.phase = SMO_PHASE_NORMAL;
    memcpy(st, &tmp, sizeof tmp);
    return SMO_OK;
}

int smo_init_from_measurement(smo_state *st, const smo_config *cfg, const double y_meas[SMO_P]) {
    smo_state tmp;
    int rc;
    if (!st || !cfg || !y_meas) return SMO_ERR_NULL;
    rc = smo_check_config(cfg);
    if (rc != SMO_OK) return rc;
    rc = smo_check_work();
    if (rc != SMO_OK) return rc;
    rc = smo_classify(cfg, 0, y_meas);
    if (rc != SMO_OK) return rc;
    rc = smo_begin(&tmp, cfg);
    if (rc != SMO_OK) return rc;
    rc = smo_reinit(&tmp, y_meas);
    if (rc != SMO_OK) return rc;
    memcpy(st, &tmp, sizeof tmp);
    return SMO_OK;
}

static int smo_live(const smo_state *st) {
    return st->magic == SMO_STATE_MAGIC && st->version == SMO_STATE_VERSION && st->design_id == SMO_DESIGN_ID;
}

static void smo_mask(const smo_output *o, int *any, int *mask) {
    int j;
    *any = 0;
    *mask = 0;
    for (j = 0; j < SMO_P; ++j) {
        if (o->nu_fil[j] > o->threshold[j] || o->nu_fil[j] < o->threshold_lo[j]) {
            *any = 1;
            *mask |= 1 << j;
        }
    }
}

/* the generated step on validated input; commits only a finite result */
static int smo_step_core(smo_state *st, const double u_a[], const double y_meas[], smo_output *out) {
    smo_work wk;
    double s_next[SMO_NS], ev_next[SMO_NEV], alarm[SMO_P], ev_fix[SMO_NEV], ex[2 * SMO_P];
    const double *ev_in = st->ev;
    smo_output o;
    int j;
    if (st->k >= SMO_K_MAX) return SMO_ERR_ARG;
    if (st->ev[SMO_EV_K] != (double)st->k) {
        /* the integer counter is authoritative (every API path keeps ev[SMO_EV_K] equal to it) */
        memcpy(ev_fix, st->ev, sizeof ev_fix);
        ev_fix[SMO_EV_K] = (double)st->k;
        ev_in = ev_fix;
    }
    if (smo_period_exps(st, ev_in, ex) != SMO_OK) return SMO_ERR_GENERATED;
    if (out) { /* the generated step writes every double of o (dense outputs); the rest is set below */
        o.alarm = 0;
        o.alarm_mask = 0;
        o.events = 0;
    }
    wk.arg[SMO_IN_S] = st->s;
    wk.arg[SMO_IN_EV] = ev_in;
    wk.arg[SMO_IN_U_A] = u_a;
    wk.arg[SMO_IN_Y_MEAS] = y_meas;
    wk.arg[SMO_IN_PAR] = st->par;
    wk.arg[SMO_IN_EX] = ex;
    wk.arg[SMO_IN_PRE] = st->pre;
    for (j = 0; j < SMO_N_OUT; ++j) wk.res[j] = 0;
    wk.res[SMO_OUT_S_NEXT] = s_next;
    wk.res[SMO_OUT_EV_NEXT] = ev_next;
    if (out) {
        wk.res[SMO_OUT_T] = &o.t;
        wk.res[SMO_OUT_Y] = o.y;
        wk.res[SMO_OUT_E_Y] = o.e_y;
        wk.res[SMO_OUT_NU] = o.nu;
        wk.res[SMO_OUT_NU_FIL] = o.nu_fil;
        wk.res[SMO_OUT_THR_HI] = o.threshold;
        wk.res[SMO_OUT_THR_LO] = o.threshold_lo;
        wk.res[SMO_OUT_ESTIMATE] = o.estimate;
        wk.res[SMO_OUT_ALARM] = alarm;
        wk.res[SMO_OUT_XHAT] = o.xhat;
    }
    if (SMO_CALL(GEN_STEP, wk)) return SMO_ERR_GENERATED;
    if (smo_finite_acc(smo_finite_acc(0.0, s_next, SMO_NS), ev_next, SMO_NEV) != 0.0) return SMO_ERR_NUMERIC;
    memcpy(st->s, s_next, sizeof s_next);
    memcpy(st->ev, ev_next, sizeof ev_next);
    if (out) {
        o.k = st->k;
        o.phase = st->phase;
        for (j = 0; j < SMO_P; ++j) {
            if (alarm[j] != 0.0) {
                o.alarm = 1;
                o.alarm_mask |= 1 << j;
            }
        }
        smo_mask(&o, &o.alarm_raw, &o.alarm_mask_raw);
        memcpy(out, &o, sizeof o);
    }
    st->k += 1;
    st->ev[SMO_EV_K] = (double)st->k;
    return SMO_OK;
}

int smo_step(smo_state *st, const double u_a[SMO_NU], const double y_meas[SMO_P], smo_output *out) {
    int rc;
    if (!st || !u_a || !y_meas) return SMO_ERR_NULL;
    if (!smo_live(st)) return SMO_ERR_CHECKPOINT;
    rc = smo_classify(&st->cfg, u_a, y_meas);
    if (rc != SMO_OK) return rc;
    return smo_step_core(st, u_a, y_meas, out);
}

/* one coasted sample: model prediction with the held inputs (only while a soft resync may follow) */
static int smo_coast(smo_state *st) {
    smo_work wk;
    double s_next[SMO_NS];
    wk.arg[0] = st->s;
    wk.arg[1] = st->u_last;
    wk.res[0] = s_next;
    if (SMO_CALL(GEN_COAST, wk)) return SMO_ERR_GENERATED;
    if (!smo_all_finite(s_next, SMO_NS)) return SMO_ERR_NUMERIC;
    memcpy(st->s, s_next, sizeof s_next);
    return SMO_OK;
}

/* what smo_update reports for an unusable sample: the state's values, NaN where nothing was computed */
static void smo_report_unusable(const smo_state *st, int events, smo_output *out) {
    smo_output o;
    int j;
    memset(&o, 0, sizeof o);
    o.t = (double)st->k * SMO_DT;
    o.k = st->k;
    for (j = 0; j < SMO_P; ++j) {
        o.y[j] = NAN;
        o.e_y[j] = NAN;
        o.nu[j] = NAN;
        o.nu_fil[j] = st->s[SMO_S_NU_FIL + j];
        o.threshold[j] = st->ev[SMO_EV_HI + j];
        o.threshold_lo[j] = st->ev[SMO_EV_LO + j];
    }
    for (j = 0; j < SMO_NDELTA; ++j) o.estimate[j] = NAN;
    memcpy(o.xhat, st->s + SMO_S_XHAT, sizeof o.xhat);
    o.phase = st->phase;
    o.events = events;
    memcpy(out, &o, sizeof o);
}

int smo_update(smo_state *st, const double u_a[SMO_NU], const double y_meas[SMO_P], smo_output *out) {
    smo_work wk;
    smo_output o;
    double r[SMO_P], rbar[SMO_P], s_next[SMO_NS];
    int rc, j, events = 0, phase_at_sample, armed;
    if (!st || !u_a || !y_meas) return SMO_ERR_NULL;
    if (!smo_live(st)) return SMO_ERR_CHECKPOINT;
    if (st->k >= SMO_K_MAX) return SMO_ERR_ARG;
    rc = smo_classify(&st->cfg, u_a, y_meas);
    /* stuck sensors: a y~ channel bit-identical for cfg.n_stuck samples (NaN never equals) */
    for (j = 0; j < SMO_P; ++j) {
        if (y_meas[j] == st->y_prev[j]) {
            st->n_same[j] += 1;
        } else {
            st->n_same[j] = 0;
            if (isfinite(y_meas[j])) st->y_prev[j] = y_meas[j];
        }
        if (st->cfg.n_stuck > 0 && st->n_same[j] >= st->cfg.n_stuck && rc == SMO_OK) {
            rc = SMO_ERR_IMPLAUSIBLE;
            events |= SMO_EVENT_STUCK;
        }
    }
    if (rc != SMO_OK) {
        /* unusable sample: bridge it */
        events |= SMO_EVENT_UNUSABLE | (rc == SMO_ERR_NONFINITE ? SMO_EVENT_NONFINITE : SMO_EVENT_IMPLAUSIBLE);
        if (st->phase != SMO_PHASE_COAST && st->phase != SMO_PHASE_PENDING) {
            st->gap_soft = st->phase == SMO_PHASE_NORMAL;
            st->phase = SMO_PHASE_COAST;
            st->gap = 0;
        }
        if (st->phase == SMO_PHASE_COAST) {
            if (st->gap_soft && st->gap < st->cfg.n_short) {
                rc = smo_coast(st);
                if (rc != SMO_OK) st->gap_soft = 0; /* cannot coast: the gap ends in a trust point */
            } else {
                st->gap_soft = 0; /* long gap: no blind dead-reckoning; a trust point follows */
            }
            st->gap += 1;
        }
        if (out) smo_report_unusable(st, events, out);
#if SMO_RESIDUALS /* residual hook: an unusable sample leaves the window */
        smo_res_reset(&st->res);
        if (out) smo_res_report(&st->res, out->residual, out->residual_threshold, &out->residual_armed, &j);
#endif
        st->k += 1;
        st->ev[SMO_EV_K] = (double)st->k;
        return SMO_OK;
    }
    /* usable sample: end of a gap, pending trust point */
    if (st->phase == SMO_PHASE_COAST) {
        if (st->gap_soft && st->gap <= st->cfg.n_short) {
            st->phase = SMO_PHASE_REACH;
            st->k_phase_end = st->k + st->cfg.n_reach;
            st->gap = 0;
        } else {
            st->phase = SMO_PHASE_PENDING;
        }
    }
    if (st->phase == SMO_PHASE_PENDING) {
        rc = smo_reinit(st, y_meas);
        if (rc != SMO_OK) return rc;
        events |= SMO_EVENT_TRUST_POINT;
    }
    /* the window's residual at t_k (before the update); the trust-point sample itself has r = 0 */
    if (st->phase == SMO_PHASE_WINDOW && st->k > st->k_trust) {
        wk.arg[0] = st->s;
        wk.arg[1] = y_meas;
        wk.res[0] = r;
        if (SMO_CALL(GEN_RESID, wk)) return SMO_ERR_GENERATED;
        if (smo_all_finite(r, SMO_P)) {
            for (j = 0; j < SMO_P; ++j) st->acc[j] += r[j];
            st->n_acc += 1;
        }
    }
    phase_at_sample = st->phase;
    rc = smo_step_core(st, u_a, y_meas, &o);
    if (rc == SMO_ERR_NUMERIC) {
        /* never wedge: a trust point from this sample, then the step once more */
        rc = smo_reinit(st, y_meas);
        if (rc != SMO_OK) return rc;
        events |= SMO_EVENT_NUMERIC | SMO_EVENT_TRUST_POINT;
        phase_at_sample = st->phase;
        rc = smo_step_core(st, u_a, y_meas, &o);
    }
    if (rc != SMO_OK) return rc;
    memcpy(st->u_last, u_a, sizeof st->u_last);
#if SMO_RESIDUALS /* residual hook: the usable sample enters the residuals' window */
    smo_res_sample(&st->res, u_a, y_meas);
#endif
    /* phase transitions, after the update to t_{k+1} */
    if (st->phase == SMO_PHASE_REACH && st->k >= st->k_phase_end) {
        memset(st->acc, 0, sizeof st->acc);
        st->n_acc = 0;
        st->k_trust = st->k - 1; /* the next residual counts */
        if (st->cfg.n_window > 0) {
            st->phase = SMO_PHASE_WINDOW;
        } else {
            st->phase = SMO_PHASE_HOLD;
            st->k_phase_end = st->k + st->cfg.n_hold;
        }
    }
    if (st->phase == SMO_PHASE_WINDOW && st->n_acc >= st->cfg.n_window) {
        for (j = 0; j < SMO_P; ++j) rbar[j] = st->acc[j] / (double)st->n_acc;
        wk.arg[0] = st->s;
        wk.arg[1] = rbar;
        wk.res[0] = s_next;
        if (SMO_CALL(GEN_CORRECT, wk)) return SMO_ERR_GENERATED;
        if (smo_all_finite(s_next, SMO_NS)) memcpy(st->s, s_next, sizeof s_next);
        events |= SMO_EVENT_CORRECTION;
        st->phase = SMO_PHASE_HOLD;
        st->k_phase_end = st->k + st->cfg.n_hold;
    }
    if (st->phase == SMO_PHASE_HOLD && st->k >= st->k_phase_end) {
        smo_reset_events(st);
        st->phase = SMO_PHASE_NORMAL;
        events |= SMO_EVENT_REARMED;
    }
    if (out) {
        armed = phase_at_sample == SMO_PHASE_NORMAL;
        o.phase = phase_at_sample;
        o.events = events;
        o.alarm = armed ? o.alarm_raw : 0;
        o.alarm_mask = armed ? o.alarm_mask_raw : 0;
#if SMO_RESIDUALS /* residual hook: the residuals' alarm bits (armed by their own full window) */
        {
            int rmask;
            smo_res_report(&st->res, o.residual, o.residual_threshold, &o.residual_armed, &rmask);
            o.residual_pad = 0;
            o.alarm_mask |= rmask;
            o.alarm_mask_raw |= rmask;
            o.alarm = o.alarm_mask != 0;
            o.alarm_raw = o.alarm_mask_raw != 0;
        }
#endif
        memcpy(out, &o, sizeof o);
    }
    return SMO_OK;
}

int smo_resync(smo_state *st, const double y_meas[SMO_P]) {
    smo_state tmp;
    int rc;
    if (!st || !y_meas) return SMO_ERR_NULL;
    if (!smo_live(st)) return SMO_ERR_CHECKPOINT;
    rc = smo_classify(&st->cfg, 0, y_meas);
    if (rc != SMO_OK) return rc;
    memcpy(&tmp, st, sizeof tmp);
    rc = smo_reinit(&tmp, y_meas);
    if (rc != SMO_OK) return rc;
    memcpy(st, &tmp, sizeof tmp);
    return SMO_OK;
}

int smo_request_resync(smo_state *st) {
    if (!st) return SMO_ERR_NULL;
    if (!smo_live(st)) return SMO_ERR_CHECKPOINT;
    st->phase = SMO_PHASE_PENDING;
#if SMO_RESIDUALS /* residual hook: a resync (e.g. restarted sensors) leaves the window */
    smo_res_reset(&st->res);
#endif
    return SMO_OK;
}

/* the loop of smo_run and smo_run_update: `step` on each sample until the first failure */
static int smo_run_with(int (*step)(smo_state *, const double *, const double *, smo_output *), smo_state *st,
                        long n, const double *u_a, const double *y_meas, smo_output *out, long *n_done) {
    long k;
    int rc = SMO_OK;
    if (n_done) *n_done = 0;
    if (!st || (n > 0 && (!u_a || !y_meas))) return SMO_ERR_NULL;
    if (n < 0) return SMO_ERR_ARG;
    for (k = 0; k < n; ++k) {
        rc = step(st, u_a + SMO_NU * k, y_meas + SMO_P * k, out ? out + k : 0);
        if (rc != SMO_OK) break;
        if (n_done) *n_done = k + 1;
    }
    return rc;
}

int smo_run(smo_state *st, long n, const double *u_a, const double *y_meas, smo_output *out,
            long *n_done) {
    return smo_run_with(smo_step, st, n, u_a, y_meas, out, n_done);
}

int smo_run_update(smo_state *st, long n, const double *u_a, const double *y_meas, smo_output *out,
                   long *n_done) {
    return smo_run_with(smo_update, st, n, u_a, y_meas, out, n_done);
}

/* ---- validation and checkpoints --------------------------------------------------------------- */
static int smo_is_count(double x, double k_max) {
    return isfinite(x) && x >= 0.0 && x <= k_max && floor(x) == x;
}

/* the vectors s, ev against the configuration: SMO_OK, SMO_ERR_NONFINITE or SMO_ERR_CHECKPOINT */
static int smo_check_vectors(const smo_config *cfg, const double s[], const double ev[]) {
    int j;
    double k;
    if (!smo_all_finite(s, SMO_NS) || !smo_all_finite(ev, SMO_NEV)) return SMO_ERR_NONFINITE;
    for (j = 0; j < SMO_NS; ++j) {
        if (fabs(s[j]) > SMO_STATE_ABS_MAX) return SMO_ERR_CHECKPOINT;
    }
    k = ev[SMO_EV_K];
    if (!smo_is_count(k, (double)SMO_K_MAX)) return SMO_ERR_CHECKPOINT;
    for (j = 0; j < SMO_P; ++j) {
        double rho = cfg->rho[j], last = ev[SMO_EV_LAST + j];
        if (fabs(s[SMO_S_NU_FIL + j]) > rho * (1.0 + SMO_NUFIL_RTOL)) return SMO_ERR_CHECKPOINT;
        if (last != -1.0 && last != 0.0 && last != 1.0) return SMO_ERR_CHECKPOINT;
        if (!smo_is_count(ev[SMO_EV_KSTART + j], k)) return SMO_ERR_CHECKPOINT;
        rho *= 1.0 + SMO_NUFIL_RTOL;
        if (fabs(ev[SMO_EV_HI0 + j]) > rho || fabs(ev[SMO_EV_LO0 + j]) > rho) return SMO_ERR_CHECKPOINT;
        if (fabs(ev[SMO_EV_HI + j]) > rho || fabs(ev[SMO_EV_LO + j]) > rho) return SMO_ERR_CHECKPOINT;
    }
    return SMO_OK;
}

int smo_check_state(const smo_state *st) {
    double par[SMO_NPAR], pre[SMO_NPRE_DIM], tab[SMO_EXP_ROWS][2 * SMO_P];
    int j;
    if (!st) return SMO_ERR_NULL;
    if (!smo_live(st)) return SMO_ERR_CHECKPOINT;
    if (smo_check_config(&st->cfg) != SMO_OK) return SMO_ERR_CHECKPOINT;
    memset(par, 0, sizeof par);
    smo_pack(&st->cfg, par);
    if (memcmp(par, st->par, sizeof par) != 0) return SMO_ERR_CHECKPOINT;
    memset(pre, 0, sizeof pre);
    if (smo_precompute(par, pre, tab) != SMO_OK || memcmp(pre, st->pre, sizeof pre) != 0 ||
        memcmp(tab, st->exp_tab, sizeof tab) != 0)
        return SMO_ERR_CHECKPOINT;
    if (st->k < 0 || st->k > SMO_K_MAX || st->ev[SMO_EV_K] != (double)st->k) return SMO_ERR_CHECKPOINT;
    if (smo_check_vectors(&st->cfg, st->s, st->ev) != SMO_OK) return SMO_ERR_CHECKPOINT;
    if (st->phase < SMO_PHASE_NORMAL || st->phase > SMO_PHASE_PENDING) return SMO_ERR_CHECKPOINT;
    if (st->gap_soft != 0 && st->gap_soft != 1) return SMO_ERR_CHECKPOINT;
    if (st->k_trust < -1 || st->k_trust > st->k) return SMO_ERR_CHECKPOINT;
    if (st->gap < 0 || st->gap > st->k || st->n_acc < 0 || st->n_acc > st->cfg.n_window) return SMO_ERR_CHECKPOINT;
    if (st->k_phase_end < 0 || st->k_phase_end > st->k + 1 + (int64_t)st->cfg.n_hold + st->cfg.n_reach)
        return SMO_ERR_CHECKPOINT;
    if (!smo_all_finite(st->acc, SMO_P) || !smo_all_finite(st->u_last, SMO_NU) || !smo_all_finite(st->y_prev, SMO_P))
        return SMO_ERR_CHECKPOINT;
    for (j = 0; j < SMO_P; ++j) {
        if (fabs(st->acc[j]) > SMO_STATE_ABS_MAX) return SMO_ERR_CHECKPOINT;
        if (st->n_same[j] < 0 || st->n_same[j] > st->k + 1) return SMO_ERR_CHECKPOINT;
    }
#if SMO_RESIDUALS /* residual hook */
    if (smo_res_check(&st->res) != 0) return SMO_ERR_CHECKPOINT;
#endif
    return SMO_OK;
}

/* FNV-1a over the state without its checksum field */
static uint32_t smo_fnv1a(const smo_state *st) {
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

int smo_save(const smo_state *st, smo_state *ckpt) {
    int rc;
    if (!st || !ckpt) return SMO_ERR_NULL;
    rc = smo_check_state(st);
    if (rc != SMO_OK) return rc;
    memcpy(ckpt, st, sizeof *st);
    ckpt->checksum = 0;
    ckpt->checksum = smo_fnv1a(ckpt);
    return SMO_OK;
}

int smo_restore(smo_state *st, const smo_state *ckpt) {
    smo_state tmp;
    if (!st || !ckpt) return SMO_ERR_NULL;
    memcpy(&tmp, ckpt, sizeof tmp);
    if (!smo_live(&tmp) || smo_fnv1a(&tmp) != tmp.checksum) return SMO_ERR_CHECKPOINT;
    tmp.checksum = 0;
    if (smo_check_state(&tmp) != SMO_OK) return SMO_ERR_CHECKPOINT;
    if (smo_check_work() != SMO_OK) return SMO_ERR_CHECKPOINT;
    tmp.phase = SMO_PHASE_PENDING; /* the time since the checkpoint is unknown: trust point next */
#if SMO_RESIDUALS /* residual hook: ... and the residuals re-arm (their window is not continuous with it) */
    smo_res_reset(&tmp.res);
#endif
    tmp.gap = 0;
    tmp.gap_soft = 0;
    memcpy(st, &tmp, sizeof tmp);
    return SMO_OK;
}

int smo_get_internal(const smo_state *st, double s[SMO_NS], double ev[SMO_NEV]) {
    if (!st || !s || !ev) return SMO_ERR_NULL;
    memcpy(s, st->s, sizeof st->s);
    memcpy(ev, st->ev, sizeof st->ev);
    return SMO_OK;
}

int smo_set_internal(smo_state *st, const double s[SMO_NS], const double ev[SMO_NEV]) {
    int rc;
    if (!st || !s || !ev) return SMO_ERR_NULL;
    if (!smo_live(st)) return SMO_ERR_CHECKPOINT;
    rc = smo_check_vectors(&st->cfg, s, ev);
    if (rc != SMO_OK) return rc;
    memcpy(st->s, s, sizeof st->s);
    memcpy(st->ev, ev, sizeof st->ev);
    st->k = (int64_t)ev[SMO_EV_K];
    if (st->k_trust > st->k) st->k_trust = st->k;
    if (st->gap > st->k) st->gap = st->k;
    if (st->k_phase_end > st->k + 1 + (int64_t)st->cfg.n_hold + st->cfg.n_reach) st->k_phase_end = st->k;
    return SMO_OK;
}

const char *smo_strerror(int code) {
    switch (code) {
    case SMO_OK: return "ok";
    case SMO_ERR_NULL: return "a required pointer argument is NULL";
    case SMO_ERR_NONFINITE: return "non-finite input (NaN or +-Inf); state left untouched";
    case SMO_ERR_CONFIG: return "configuration out of range";
    case SMO_ERR_WORK: return "generated work sizes exceed the compiled buffers";
    case SMO_ERR_NUMERIC: return "the update produced a non-finite value; state left untouched";
    case SMO_ERR_GENERATED: return "the generated function reported failure";
    case SMO_ERR_ARG: return "negative size argument, or the sample counter is exhausted";
    case SMO_ERR_IMPLAUSIBLE: return "input outside the plausibility limits; state left untouched";
    case SMO_ERR_CHECKPOINT: return "state or checkpoint invalid (uninitialised, corrupt or of another bundle)";
    default: return "unknown error code";
    }
}

size_t smo_sizeof_state(void) { return sizeof(smo_state); }
size_t smo_sizeof_config(void) { return sizeof(smo_config); }
size_t smo_sizeof_output(void) { return sizeof(smo_output); }

void smo_dims(int dims[SMO_NDIMS]) {
    if (!dims) return;
    dims[0] = SMO_P;
    dims[1] = SMO_H;
    dims[2] = SMO_NX;
    dims[3] = SMO_NXT;
    dims[4] = SMO_NDELTA;
    dims[5] = SMO_NS;
    dims[6] = SMO_NEV;
    dims[7] = SMO_NPAR;
    dims[8] = SMO_NU;
    dims[9] = SMO_STATE_VERSION;
}

double smo_sample_time(void) { return SMO_DT; }
