/*
 * smo_residual.c -- the residual loop over the generated tables (smo_residual_tables.h), see smo_residual.h.
 *
 * Per usable sample: block sums of y~ and of the held inputs' effect (SMO_RES_NX + SMO_P taps per input).
 * Per block end (every SMO_RES_D samples): the block's entry of the ring and the |eta~| bound of the block,
 * then each residual whose window is full: a dot product over its window and its threshold.
 * No allocation, no global mutable state.
 */
#include <math.h>
#include <string.h>

#include "smo_api.h"
#include "smo_residual_tables.h"

void smo_res_reset(smo_residual_state *rs) { memset(rs, 0, sizeof *rs); }

/* |eta~| over the block just completed (SMO_RES_ETA_MODE 1: structured, 0: the paper's eta_bar) */
static double smo_res_eta(const smo_residual_state *rs) {
#if SMO_RES_ETA_MODE
    double lo = INFINITY, hi = -INFINITY, uabs, b;
    int64_t i, h = rs->n_mem - 1; /* blocks of history before the one just completed */
    for (i = 0; i < rs->n_mem; ++i) {
        const double *m = rs->mem[(rs->mem_head - 1 - i + 2 * SMO_RES_NMEM) % SMO_RES_NMEM];
        if (m[0] < lo) lo = m[0];
        if (m[1] > hi) hi = m[1];
    }
    uabs = fabs(lo) > fabs(hi) ? fabs(lo) : fabs(hi);
    b = SMO_RES_DELTA_BAR * ((hi - lo) + 2.0 * SMO_RES_JUMP_PREV +
                             smo_res_tail[h] * (uabs + SMO_RES_JUMP_PREV + SMO_RES_A_MAX));
    return b < SMO_RES_ETA_BAR ? b : SMO_RES_ETA_BAR;
#else
    (void)rs;
    return SMO_RES_ETA_BAR;
#endif
}

/* every entry within the residual state's bound (a NaN fails too) */
static int smo_res_bounded(const double *x, long n) {
    long i;
    for (i = 0; i < n; ++i) {
        if (!(fabs(x[i]) <= SMO_RES_ABS_MAX)) return 0;
    }
    return 1;
}

/* x clamped to +-SMO_RES_ABS_MAX (never NaN here: sums of products of bounded entries and finite weights) */
static double smo_res_saturate(double x) {
    return x > SMO_RES_ABS_MAX ? SMO_RES_ABS_MAX : (x < -SMO_RES_ABS_MAX ? -SMO_RES_ABS_MAX : x);
}

/* the block just completed enters the ring, then every residual whose window is full is evaluated; a block
 * whose entry would leave the bound empties the window instead (smo_residual.h) */
static void smo_res_block_end(smo_residual_state *rs) {
    double entry[SMO_P + SMO_RES_NX];
    double *slot = rs->ring[rs->head];
    int j, r;
    int64_t n;
    for (j = 0; j < SMO_P; ++j) entry[j] = rs->ysum[j] / (double)SMO_RES_D - smo_res_c[j] - rs->by[j];
    for (j = 0; j < SMO_RES_NX; ++j) entry[SMO_P + j] = rs->bx[j];
    if (!smo_res_bounded(entry, SMO_P + SMO_RES_NX)) {
        smo_res_reset(rs);
        return;
    }
    memcpy(slot, entry, sizeof entry);
    rs->mem[rs->mem_head][0] = rs->umin;
    rs->mem[rs->mem_head][1] = rs->umax;
    rs->mem_head = (rs->mem_head + 1) % SMO_RES_NMEM;
    if (rs->n_mem < SMO_RES_NMEM) rs->n_mem += 1;
    /* the block's uncertainty bound: |eta~| plus the held u_{i-1}'s extra change, J dt age_max beyond the J dt of
     * smo_res_thr0 (a held or predicted u_{i-1} of age a is within J dt (1 + a) of the applied one) */
    slot[SMO_P + SMO_RES_NX] = smo_res_eta(rs) + SMO_RES_JUMP_PREV * (double)rs->age_max;
    rs->head = (rs->head + 1) % SMO_RES_NMAX;
    if (rs->n_valid < SMO_RES_NMAX) rs->n_valid += 1;
    rs->mask = 0;
    rs->armed = 0;
    for (r = 0; r < SMO_RES_N; ++r) {
        const int64_t len = smo_res_len[r];
        const double *w = smo_res_w + smo_res_off[r] * SMO_P, *v = smo_res_v + smo_res_off[r] * SMO_RES_NX;
        const double *g = smo_res_g + smo_res_off[r];
        double acc = 0.0, thr = smo_res_thr0[r];
        if (rs->n_valid < len) {
            rs->r[r] = 0.0;
            rs->thr[r] = 0.0;
            continue;
        }
        for (n = 0; n < len; ++n) { /* oldest block first */
            const double *b = rs->ring[(rs->head - len + n + SMO_RES_NMAX) % SMO_RES_NMAX];
            for (j = 0; j < SMO_P; ++j) acc += w[n * SMO_P + j] * b[j];
            for (j = 0; j < SMO_RES_NX; ++j) acc -= v[n * SMO_RES_NX + j] * b[SMO_P + j];
            thr += g[n] * b[SMO_P + SMO_RES_NX];
        }
        rs->r[r] = smo_res_saturate(acc); /* stored and reported within the bound; the alarm uses the exact ones */
        rs->thr[r] = smo_res_saturate(thr);
        rs->armed |= 1 << r;
        if (!(fabs(acc) <= thr)) rs->mask |= 1 << r; /* NaN alarms too (cannot happen on usable samples) */
    }
    rs->n_in_block = 0;
    rs->age_max = 0;
    memset(rs->ysum, 0, sizeof rs->ysum);
    memset(rs->bx, 0, sizeof rs->bx);
    memset(rs->by, 0, sizeof rs->by);
}

void smo_res_sample(smo_residual_state *rs, const double u_a[SMO_NU], const double y_meas[SMO_P], int64_t age) {
    const double *gx = smo_res_gx[rs->n_in_block], *gy = smo_res_gy[rs->n_in_block];
    /* the applied u_{i-1} lies in u_a[0] +- J dt age (+ the J dt within the interval that smo_res_eta adds) */
    const double widen = SMO_RES_JUMP_PREV * (double)age, ulo = u_a[0] - widen, uhi = u_a[0] + widen;
    double ysum[SMO_P], bx[SMO_RES_NX], by[SMO_P];
    int j;
    for (j = 0; j < SMO_P; ++j) ysum[j] = rs->ysum[j] + y_meas[j];
    for (j = 0; j < SMO_RES_NX; ++j) bx[j] = rs->bx[j] + (gx[2 * j] * u_a[0] + gx[2 * j + 1] * u_a[1]);
    for (j = 0; j < SMO_P; ++j) by[j] = rs->by[j] + (gy[2 * j] * u_a[0] + gy[2 * j + 1] * u_a[1]);
    if (!smo_res_bounded(ysum, SMO_P) || !smo_res_bounded(bx, SMO_RES_NX) || !smo_res_bounded(by, SMO_P) ||
        !smo_res_bounded(&ulo, 1) || !smo_res_bounded(&uhi, 1)) {
        smo_res_reset(rs); /* unusable for the residuals: the window empties, as after a NaN */
        return;
    }
    memcpy(rs->ysum, ysum, sizeof ysum);
    memcpy(rs->bx, bx, sizeof bx);
    memcpy(rs->by, by, sizeof by);
    if (rs->n_in_block == 0 || ulo < rs->umin) rs->umin = ulo;
    if (rs->n_in_block == 0 || uhi > rs->umax) rs->umax = uhi;
    if (rs->n_in_block == 0 || age > rs->age_max) rs->age_max = age;
    rs->n_in_block += 1;
    if (rs->n_in_block == SMO_RES_D) smo_res_block_end(rs);
}

int smo_res_check(const smo_residual_state *rs) {
    if (rs->n_in_block < 0 || rs->n_in_block >= SMO_RES_D || rs->n_valid < 0 || rs->n_valid > SMO_RES_NMAX ||
        rs->head < 0 || rs->head >= SMO_RES_NMAX || rs->n_mem < 0 || rs->n_mem > SMO_RES_NMEM || rs->mem_head < 0 ||
        rs->mem_head >= SMO_RES_NMEM || rs->age_max < 0 || rs->age_max > SMO_N_BRIDGE_MAX)
        return -1;
    if ((rs->mask & ~((1 << SMO_RES_N) - 1)) || (rs->armed & ~((1 << SMO_RES_N) - 1)) || (rs->mask & ~rs->armed))
        return -1;
    if (!smo_res_bounded(rs->ysum, SMO_P) || !smo_res_bounded(rs->bx, SMO_RES_NX) || !smo_res_bounded(rs->by, SMO_P) ||
        !smo_res_bounded(&rs->umin, 1) || !smo_res_bounded(&rs->umax, 1) ||
        !smo_res_bounded(&rs->ring[0][0], (long)SMO_RES_NMAX * SMO_RES_STRIDE) ||
        !smo_res_bounded(&rs->mem[0][0], 2L * SMO_RES_NMEM) || !smo_res_bounded(rs->r, SMO_RES_N) ||
        !smo_res_bounded(rs->thr, SMO_RES_N))
        return -1;
    return 0;
}

void smo_res_report(const smo_residual_state *rs, double r[SMO_RES_N], double thr[SMO_RES_N], int *armed,
                    int *mask) {
    int i;
    for (i = 0; i < SMO_RES_N; ++i) {
        const int on = (rs->armed >> i) & 1;
        r[i] = on ? rs->r[i] : NAN;
        thr[i] = on ? rs->thr[i] : NAN;
    }
    *armed = rs->armed;
    *mask = rs->mask << SMO_ALARM_RES_SHIFT;
}
