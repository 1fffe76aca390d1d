/*
 * smo_api.c -- hand-written C API over the CasADi-generated observer (see smo_api.h).
 *
 * No dynamic allocation, no global mutable state: the generated functions are called with
 * pointer arrays and work buffers on the stack, sized from the generated *_SZ_* macros and
 * checked against the generated *_work() functions at init.
 */
#include <math.h>
#include <string.h>

#include "smo_api.h"
#include "smo_generated.h"

#define SMO_MAX2(a, b) ((a) > (b) ? (a) : (b))
#define SMO_MAX3(a, b, c) SMO_MAX2(SMO_MAX2(a, b), c)
#define SMO_SZ_ARG SMO_MAX3(smo_gen_step_SZ_ARG, smo_gen_init_SZ_ARG, smo_gen_guess_SZ_ARG)
#define SMO_SZ_RES SMO_MAX3(smo_gen_step_SZ_RES, smo_gen_init_SZ_RES, smo_gen_guess_SZ_RES)
#define SMO_SZ_IW SMO_MAX3(smo_gen_step_SZ_IW, smo_gen_init_SZ_IW, smo_gen_guess_SZ_IW)
#define SMO_SZ_W SMO_MAX3(smo_gen_step_SZ_W, smo_gen_init_SZ_W, smo_gen_guess_SZ_W)

/* offsets of the packed parameter vector (codegen.observer.Layout.par_slices) */
#define SMO_PAR_RHO 0
#define SMO_PAR_RATIO (SMO_P)
#define SMO_PAR_TBAR (2 * SMO_P)
#define SMO_PAR_EPS (3 * SMO_P)
#define SMO_PAR_TTR (3 * SMO_P + 1)
#define SMO_PAR_MODE (3 * SMO_P + 2)

static int smo_all_finite(const double *x, int n) {
    int i;
    for (i = 0; i < n; ++i) {
        if (!isfinite(x[i])) return 0;
    }
    return 1;
}

static int smo_check_one_work(int (*work)(casadi_int *, casadi_int *, casadi_int *, casadi_int *)) {
    casadi_int a = 0, r = 0, iw = 0, w = 0;
    if (work(&a, &r, &iw, &w)) return SMO_ERR_GENERATED;
    if (a > SMO_SZ_ARG || r > SMO_SZ_RES || iw > SMO_SZ_IW || w > SMO_SZ_W) return SMO_ERR_WORK;
    return SMO_OK;
}

static int smo_check_work(void) {
    int rc = smo_check_one_work(smo_gen_step_work);
    if (rc == SMO_OK) rc = smo_check_one_work(smo_gen_init_work);
    if (rc == SMO_OK) rc = smo_check_one_work(smo_gen_guess_work);
    return rc;
}

void smo_default_config(smo_config *cfg) {
    static const double rho[SMO_P] = SMO_DEFAULT_RHO;
    static const double ratio[SMO_P] = SMO_DEFAULT_RATIO;
    static const double t_bar[SMO_P] = SMO_DEFAULT_T_BAR;
    if (!cfg) return;
    memcpy(cfg->rho, rho, sizeof rho);
    memcpy(cfg->ratio, ratio, sizeof ratio);
    memcpy(cfg->t_bar, t_bar, sizeof t_bar);
    cfg->epsilon = SMO_DEFAULT_EPSILON;
    cfg->t_transient = SMO_DEFAULT_T_TRANSIENT;
    cfg->threshold_mode = SMO_DEFAULT_THRESHOLD_MODE;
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
    if (cfg->threshold_mode != SMO_THRESHOLD_PRINTED && cfg->threshold_mode != SMO_THRESHOLD_ONCE)
        return SMO_ERR_CONFIG;
    return SMO_OK;
}

static void smo_pack(const smo_config *cfg, double par[SMO_NPAR]) {
    memcpy(par + SMO_PAR_RHO, cfg->rho, sizeof cfg->rho);
    memcpy(par + SMO_PAR_RATIO, cfg->ratio, sizeof cfg->ratio);
    memcpy(par + SMO_PAR_TBAR, cfg->t_bar, sizeof cfg->t_bar);
    par[SMO_PAR_EPS] = cfg->epsilon;
    par[SMO_PAR_TTR] = cfg->t_transient;
    par[SMO_PAR_MODE] = (double)cfg->threshold_mode;
}

int smo_init(smo_state *st, const smo_config *cfg, const double xtilde0[], const double z0[]) {
    const casadi_real *arg[SMO_SZ_ARG];
    casadi_real *res[SMO_SZ_RES];
    casadi_int iw[SMO_SZ_IW + 1];
    casadi_real w[SMO_SZ_W + 1];
    double par[SMO_NPAR], s[SMO_NS], ev[SMO_NEV];
    int rc;
    if (!st || !cfg || !xtilde0 || (SMO_H > 0 && !z0)) return SMO_ERR_NULL;
    rc = smo_check_config(cfg);
    if (rc != SMO_OK) return rc;
    rc = smo_check_work();
    if (rc != SMO_OK) return rc;
    if (!smo_all_finite(xtilde0, SMO_NXT) || (SMO_H > 0 && !smo_all_finite(z0, SMO_H)))
        return SMO_ERR_NONFINITE;
    smo_pack(cfg, par);
    arg[0] = xtilde0;
    arg[1] = SMO_H > 0 ? z0 : 0;
    arg[2] = par;
    res[0] = s;
    res[1] = ev;
    if (smo_gen_init(arg, res, iw, w, 0)) return SMO_ERR_GENERATED;
    if (!smo_all_finite(s, SMO_NS) || !smo_all_finite(ev, SMO_NEV)) return SMO_ERR_NUMERIC;
    st->cfg = *cfg;
    memcpy(st->par, par, sizeof par);
    memcpy(st->s, s, sizeof s);
    memcpy(st->ev, ev, sizeof ev);
    return SMO_OK;
}

int smo_init_from_measurement(smo_state *st, const smo_config *cfg, const double y_meas[]) {
    const casadi_real *arg[SMO_SZ_ARG];
    casadi_real *res[SMO_SZ_RES];
    casadi_int iw[SMO_SZ_IW + 1];
    casadi_real w[SMO_SZ_W + 1];
    double xt0[SMO_NXT], z0[SMO_H + 1];
    int rc;
    if (!st || !cfg || !y_meas) return SMO_ERR_NULL;
    if (!smo_all_finite(y_meas, SMO_P)) return SMO_ERR_NONFINITE;
    rc = smo_check_work();
    if (rc != SMO_OK) return rc;
    arg[0] = y_meas;
    res[0] = xt0;
    res[1] = z0;
    if (smo_gen_guess(arg, res, iw, w, 0)) return SMO_ERR_GENERATED;
    return smo_init(st, cfg, xt0, z0);
}

int smo_step(smo_state *st, const double u_a[2], const double y_meas[], smo_output *out) {
    const casadi_real *arg[SMO_SZ_ARG];
    casadi_real *res[SMO_SZ_RES];
    casadi_int iw[SMO_SZ_IW + 1];
    casadi_real w[SMO_SZ_W + 1];
    double s_next[SMO_NS], ev_next[SMO_NEV], alarm[SMO_P];
    smo_output o;
    int j;
    if (!st || !u_a || !y_meas) return SMO_ERR_NULL;
    if (!smo_all_finite(u_a, SMO_NU) || !smo_all_finite(y_meas, SMO_P)) return SMO_ERR_NONFINITE;
    arg[0] = st->s;
    arg[1] = st->ev;
    arg[2] = u_a;
    arg[3] = y_meas;
    arg[4] = st->par;
    res[0] = s_next;
    res[1] = ev_next;
    if (out) {
        res[2] = &o.t;
        res[3] = o.y;
        res[4] = o.e_y;
        res[5] = o.nu;
        res[6] = o.nu_fil;
        res[7] = o.threshold;
        res[8] = o.threshold_lo;
        res[9] = o.estimate;
        res[10] = alarm;
        res[11] = o.xhat;
    } else {
        for (j = 2; j < 12; ++j) res[j] = 0;
    }
    if (smo_gen_step(arg, res, iw, w, 0)) return SMO_ERR_GENERATED;
    if (!smo_all_finite(s_next, SMO_NS) || !smo_all_finite(ev_next, SMO_NEV)) return SMO_ERR_NUMERIC;
    memcpy(st->s, s_next, sizeof s_next);
    memcpy(st->ev, ev_next, sizeof ev_next);
    if (out) {
        o.alarm = 0;
        o.alarm_mask = 0;
        for (j = 0; j < SMO_P; ++j) {
            if (alarm[j] != 0.0) {
                o.alarm = 1;
                o.alarm_mask |= 1 << j;
            }
        }
        *out = o;
    }
    return SMO_OK;
}

int smo_run(smo_state *st, long n, const double *u_a, const double *y_meas, smo_output *out,
            long *n_done) {
    long k;
    int rc = SMO_OK;
    if (n_done) *n_done = 0;
    if (!st || (n > 0 && (!u_a || !y_meas))) return SMO_ERR_NULL;
    if (n < 0) return SMO_ERR_ARG;
    for (k = 0; k < n; ++k) {
        rc = smo_step(st, u_a + SMO_NU * k, y_meas + SMO_P * k, out ? out + k : 0);
        if (rc != SMO_OK) break;
        if (n_done) *n_done = k + 1;
    }
    return rc;
}

int smo_get_internal(const smo_state *st, double s[], double ev[]) {
    if (!st || !s || !ev) return SMO_ERR_NULL;
    memcpy(s, st->s, sizeof st->s);
    memcpy(ev, st->ev, sizeof st->ev);
    return SMO_OK;
}

int smo_set_internal(smo_state *st, const double s[], const double ev[]) {
    if (!st || !s || !ev) return SMO_ERR_NULL;
    if (!smo_all_finite(s, SMO_NS) || !smo_all_finite(ev, SMO_NEV)) return SMO_ERR_NONFINITE;
    memcpy(st->s, s, sizeof st->s);
    memcpy(st->ev, ev, sizeof st->ev);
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
    case SMO_ERR_ARG: return "negative size argument";
    default: return "unknown error code";
    }
}

size_t smo_sizeof_state(void) { return sizeof(smo_state); }
size_t smo_sizeof_config(void) { return sizeof(smo_config); }
size_t smo_sizeof_output(void) { return sizeof(smo_output); }

void smo_dims(int dims[9]) {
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
}

double smo_sample_time(void) { return SMO_DT; }
