/*
 * smo_checkpoint.c -- validation and checkpoints: smo_check_state, smo_save / smo_restore (checksummed),
 * smo_get_internal / smo_set_internal (validated like a checkpoint).
 */
#include "smo_internal.h"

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
    /* lost-message bridging: the reference is a finite u_{i-1} or NaN (none yet), the counts within their caps */
    if (isinf(st->u_prev_ref) || st->u_age < 0 || st->u_age > st->cfg.n_age || st->u_lost < 0 ||
        st->u_lost > (int64_t)st->cfg.n_bridge + 1)
        return SMO_ERR_CHECKPOINT;
#if SMO_RESIDUALS /* residual hook */
    if (smo_res_check(&st->res) != 0 || st->res.age_max > st->cfg.n_age) return SMO_ERR_CHECKPOINT;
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
    tmp.u_prev_ref = NAN; /* ... and the last message is of unknown age: no prediction from it */
    tmp.u_age = 0;
    tmp.u_lost = 0;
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
    int rc, j;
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
    for (j = 0; j < SMO_P; ++j) {
        if (st->n_same[j] > st->k) st->n_same[j] = st->k; /* no more equal samples than the counter has seen */
    }
    return SMO_OK;
}
