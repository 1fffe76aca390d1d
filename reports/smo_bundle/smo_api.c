/*
 * smo_api.c -- hand-written C API over the CasADi-generated observer (see smo_api.h): configuration,
 * initialisation, the raw step smo_step and the step core the policy shares, the loops, introspection.
 * The fault policy is in smo_policy.c, validation and checkpoints in smo_checkpoint.c (smo_internal.h).
 *
 * No dynamic allocation, no global mutable state: the generated functions are called with
 * pointer arrays and work buffers on the stack (one smo_work, sized from the generated *_SZ_*
 * macros of all eight functions and checked against their *_work() functions at init).
 */
#include "smo_internal.h"

static int smo_check_one_work(int (*work)(casadi_int *, casadi_int *, casadi_int *, casadi_int *)) {
    casadi_int a = 0, r = 0, iw = 0, w = 0;
    if (work(&a, &r, &iw, &w)) return SMO_ERR_GENERATED;
    if (a > SMO_SZ_ARG || r > SMO_SZ_RES || iw > SMO_SZ_IW || w > SMO_SZ_W) return SMO_ERR_WORK;
    return SMO_OK;
}

int smo_check_work(void) {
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
    cfg->n_bridge = SMO_DEFAULT_N_BRIDGE;
    cfg->n_age = 0;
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
        if (!(cfg->rho[j] > 0.0 && cfg->rho[j] <= SMO_RHO_MAX)) return SMO_ERR_CONFIG; /* NaN, Inf fail too */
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
    if (cfg->n_bridge < 0 || cfg->n_bridge > SMO_N_BRIDGE_MAX) return SMO_ERR_CONFIG;
    if (cfg->n_age < 0 || cfg->n_age > SMO_N_BRIDGE_MAX) return SMO_ERR_CONFIG;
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
    dst->n_bridge = src->n_bridge;
    dst->n_age = src->n_age;
}

void smo_pack(const smo_config *cfg, double par[SMO_NPAR]) {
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
int smo_precompute(const double par[SMO_NPAR], double pre[], double tab[][2 * SMO_P]) {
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
int smo_classify(const smo_config *cfg, const double *u_a, const double *y) {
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
void smo_reset_events(smo_state *st) {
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
    if (!smo_in_range(s, SMO_NS) || !smo_all_finite(ev, SMO_NEV)) return SMO_ERR_NUMERIC;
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
int smo_reinit(smo_state *st, const double y_meas[]) {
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
    st->u_prev_ref = NAN; /* no u_{i-1} received yet: nothing to predict a lost one from */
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
int smo_step_core(smo_state *st, const double u_a[], const double y_meas[], smo_output *out, double bound) {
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
    if (!smo_within(s_next, SMO_NS, bound) || !smo_all_finite(ev_next, SMO_NEV)) return SMO_ERR_NUMERIC;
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
#if SMO_RESIDUALS /* residual hook: the step alone has no residuals (smo_update reports them over these) */
        for (j = 0; j < SMO_RES_N; ++j) {
            o.residual[j] = NAN;
            o.residual_threshold[j] = NAN;
        }
        o.residual_armed = 0;
        o.residual_pad = 0;
#endif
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
    rc = smo_step_core(st, u_a, y_meas, out, DBL_MAX); /* the raw step: any finite result */
#if SMO_RESIDUALS /* residual hook: a sample the residuals do not see breaks their window (zeroed: already empty) */
    if (rc == SMO_OK && (st->res.n_in_block | st->res.n_valid | st->res.n_mem) != 0) smo_res_reset(&st->res);
#endif
    return rc;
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

const char *smo_strerror(int code) {
    switch (code) {
    case SMO_OK: return "ok";
    case SMO_ERR_NULL: return "a required pointer argument is NULL";
    case SMO_ERR_NONFINITE: return "non-finite input (NaN or +-Inf); state left untouched";
    case SMO_ERR_CONFIG: return "configuration out of range";
    case SMO_ERR_WORK: return "generated work sizes exceed the compiled buffers";
    case SMO_ERR_NUMERIC: return "the result would be non-finite (or beyond SMO_STATE_ABS_MAX); state left untouched";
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
