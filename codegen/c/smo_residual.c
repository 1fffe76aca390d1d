/*
 * smo_residual.c -- the residual loop over the generated tables (smo_residual_tables.h), see smo_residual.h.
 *
 * Per usable sample: block sums of y~ and of the held inputs' effect (SMO_RES_NX + SMO_P taps per input), and
 * the age of each measurement (samples since it last changed value: a sensor held between its updates).
 * Per block end (every SMO_RES_D samples): the block's entry of the ring, the |eta~| bound of the block and
 * the bound of its measurement-holding error per channel, then each residual whose window is full: a dot
 * product over its window and its threshold.
 * No allocation, no global mutable state.
 */
#include <math.h>
#include <string.h>

#include "smo_api.h"
#include "smo_residual_tables.h"

void smo_res_reset(smo_residual_state *rs) { memset(rs, 0, sizeof *rs); }

/* the memory (the blocks of the last SMO_RES_NMEM, the one just completed included) scanned once */
typedef struct {
    double lo, hi;            /* range of u_{i-1} */
    double lo1, hi1;          /* range of the own u_i */
    double yabs[SMO_P];       /* max |y~_c| */
    double agemax[SMO_P];     /* largest age of y~_c [samples] */
} smo_res_scan_t;

static void smo_res_scan(const smo_residual_state *rs, smo_res_scan_t *m) {
    int64_t i;
    int j;
    m->lo = m->lo1 = INFINITY;
    m->hi = m->hi1 = -INFINITY;
    for (j = 0; j < SMO_P; ++j) m->yabs[j] = m->agemax[j] = 0.0;
    for (i = 0; i < rs->n_mem; ++i) {
        const double *b = rs->mem[(rs->mem_head - 1 - i + 2 * SMO_RES_NMEM) % SMO_RES_NMEM];
        if (b[0] < m->lo) m->lo = b[0];
        if (b[1] > m->hi) m->hi = b[1];
        if (b[2] < m->lo1) m->lo1 = b[2];
        if (b[3] > m->hi1) m->hi1 = b[3];
        for (j = 0; j < SMO_P; ++j) {
            if (b[4 + j] > m->yabs[j]) m->yabs[j] = b[4 + j];
            if (b[4 + SMO_P + j] > m->agemax[j]) m->agemax[j] = b[4 + SMO_P + j];
        }
    }
}

/* |u - a| of a car whose acceleration a lags its input u (first order), from the range [lo, hi] of u over the
 * memory: (hi - lo) + 2 jump + tail (max |u| + jump + a_max), tail = e^{-T_mem / tau} (the start of the memory) */
static double smo_res_lag_gap(double lo, double hi, double jump, double tail) {
    const double uabs = fabs(lo) > fabs(hi) ? fabs(lo) : fabs(hi);
    return (hi - lo) + 2.0 * jump + tail * (uabs + jump + SMO_RES_A_MAX);
}

/* |eta~| over the block just completed (SMO_RES_ETA_MODE 1: structured, 0: the paper's eta_bar) */
static double smo_res_eta(const smo_residual_state *rs, const smo_res_scan_t *m) {
#if SMO_RES_ETA_MODE
    const double b = SMO_RES_DELTA_BAR * smo_res_lag_gap(m->lo, m->hi, SMO_RES_JUMP_PREV, smo_res_tail[rs->n_mem - 1]);
    return b < SMO_RES_ETA_BAR ? b : SMO_RES_ETA_BAR;
#else
    (void)rs;
    (void)m;
    return SMO_RES_ETA_BAR;
#endif
}

static double smo_res_cap_a(double x) { return x < SMO_RES_A_MAX ? x : SMO_RES_A_MAX; }

/* the bound of the block mean's measurement-holding error, per channel: a measurement held for `age` samples
 * differs from the true output by at most R_c age dt, R_c a bound of |dy_c/dt| over the memory under the healthy
 * model (gap' = rel_speed, rel_speed' = a_{i-1} - a_i, v' = a_i, a_i' = (u_i - a_i) / tau_i), from the data:
 *   |u_i - a_i| <= lag_gap(u_i's range, tau_i)            (a_i lags the known u_i)
 *   |a_i|       <= |a~|max + zeta_a + R_a agemax_a dt       (a_max without an a sensor; capped at a_max)
 *   |a_{i-1}|   <= |u_{i-1}|max + lag_gap(u_{i-1}'s range, tau_max)   (capped at a_max)
 *   |rel_speed| <= |rel_speed~|max + zeta_rs + R_rs agemax_rs dt       (SMO_RES_V_MAX without the sensor)
 * so the block mean's error is at most R_c dt (sum of the block's ages) / D. */
static void smo_res_hold_bounds(const smo_residual_state *rs, const smo_res_scan_t *m, double hold[SMO_P]) {
    static const int ch[4] = {SMO_RES_CH_GAP, SMO_RES_CH_RS, SMO_RES_CH_V, SMO_RES_CH_A};
    const int64_t hm = rs->n_mem - 1;
    const double uabs = fabs(m->lo) > fabs(m->hi) ? fabs(m->lo) : fabs(m->hi);
    const double r_a = smo_res_lag_gap(m->lo1, m->hi1, SMO_RES_JUMP_OWN, smo_res_tail_own[hm]) / SMO_RES_TAU_OWN;
    const double a_prev = smo_res_cap_a(uabs + smo_res_lag_gap(m->lo, m->hi, SMO_RES_JUMP_PREV, smo_res_tail[hm]));
    double a_own = SMO_RES_A_MAX, rate[4];
    int j, k;
    if (ch[3] >= 0) a_own = smo_res_cap_a(m->yabs[ch[3]] + smo_res_zb[ch[3]] + r_a * SMO_DT * m->agemax[ch[3]]);
    rate[1] = a_prev + a_own;
    rate[0] = ch[1] >= 0 ? m->yabs[ch[1]] + smo_res_zb[ch[1]] + rate[1] * SMO_DT * m->agemax[ch[1]] : SMO_RES_V_MAX;
    rate[2] = a_own;
    rate[3] = r_a;
    for (j = 0; j < SMO_P; ++j) hold[j] = 0.0;
    for (k = 0; k < 4; ++k) {
        if (ch[k] >= 0) hold[ch[k]] = rate[k] * SMO_DT * rs->agesum[ch[k]] / (double)SMO_RES_D;
    }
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

/* the block just completed enters the memory: its ranges of u_{i-1} and u_i, max |y~_c| and largest age of y~_c */
static void smo_res_remember(smo_residual_state *rs) {
    double *m = rs->mem[rs->mem_head];
    int j;
    m[0] = rs->umin;
    m[1] = rs->umax;
    m[2] = rs->u1min;
    m[3] = rs->u1max;
    for (j = 0; j < SMO_P; ++j) {
        m[4 + j] = rs->yabs[j];
        m[4 + SMO_P + j] = (double)rs->y_age_max[j];
    }
    rs->mem_head = (rs->mem_head + 1) % SMO_RES_NMEM;
    if (rs->n_mem < SMO_RES_NMEM) rs->n_mem += 1;
}

/* the block just completed enters the ring, then every residual whose window is full is evaluated; a block
 * whose entry would leave the bound empties the window instead (smo_residual.h) */
static void smo_res_block_end(smo_residual_state *rs) {
    double entry[SMO_P + SMO_RES_NX];
    smo_res_scan_t scan;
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
    smo_res_remember(rs);
    smo_res_scan(rs, &scan);
    /* the block's uncertainty bound: |eta~| plus the held u_{i-1}'s extra change, J dt age_max beyond the J dt of
     * smo_res_thr0 (a held or predicted u_{i-1} of age a is within J dt (1 + a) of the applied one) */
    slot[SMO_P + SMO_RES_NX] = smo_res_eta(rs, &scan) + SMO_RES_JUMP_PREV * (double)rs->age_max;
    smo_res_hold_bounds(rs, &scan, slot + SMO_RES_HOLD);
    for (j = 0; j < SMO_P; ++j) { /* stored within the state bound: a larger one (wide limits only) is held at it */
        double *x = slot + SMO_RES_HOLD + j;
        *x = *x >= 0.0 ? smo_res_saturate(*x) : SMO_RES_ABS_MAX;
    }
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
            for (j = 0; j < SMO_P; ++j) thr += fabs(w[n * SMO_P + j]) * b[SMO_RES_HOLD + j];
        }
        rs->r[r] = smo_res_saturate(acc); /* stored and reported within the bound; the alarm uses the exact ones */
        rs->thr[r] = smo_res_saturate(thr);
        rs->armed |= 1 << r;
        if (!(fabs(acc) <= thr)) rs->mask |= 1 << r; /* NaN alarms too (cannot happen on usable samples) */
    }
    rs->n_in_block = 0;
    rs->age_max = 0;
    memset(rs->y_age_max, 0, sizeof rs->y_age_max);
    memset(rs->agesum, 0, sizeof rs->agesum);
    memset(rs->yabs, 0, sizeof rs->yabs);
    memset(rs->ysum, 0, sizeof rs->ysum);
    memset(rs->bx, 0, sizeof rs->bx);
    memset(rs->by, 0, sizeof rs->by);
}

/* the age of each measurement (a bit-identical repeat is a held value), its block sum and max, and max |y~_c|;
 * before y~_c has changed once since the reset its age is unknown: counted as SMO_RES_AGE_CAP */
static void smo_res_ages(smo_residual_state *rs, const double y_meas[SMO_P]) {
    int j;
    for (j = 0; j < SMO_P; ++j) {
        const int32_t init = 1 << j, seen = 1 << (8 + j);
        int64_t a;
        if ((rs->y_seen & init) && y_meas[j] == rs->y_last[j]) {
            rs->y_age[j] = rs->y_age[j] < SMO_RES_AGE_CAP ? rs->y_age[j] + 1 : SMO_RES_AGE_CAP;
        } else {
            if (rs->y_seen & init) rs->y_seen |= seen;
            rs->y_seen |= init;
            rs->y_last[j] = y_meas[j];
            rs->y_age[j] = 0;
        }
        a = (rs->y_seen & seen) ? rs->y_age[j] : SMO_RES_AGE_CAP;
        rs->agesum[j] += (double)a;
        if (a > rs->y_age_max[j]) rs->y_age_max[j] = a;
        if (fabs(y_meas[j]) > rs->yabs[j]) rs->yabs[j] = fabs(y_meas[j]);
    }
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
    smo_res_ages(rs, y_meas);
    if (rs->n_in_block == 0 || ulo < rs->umin) rs->umin = ulo;
    if (rs->n_in_block == 0 || uhi > rs->umax) rs->umax = uhi;
    if (rs->n_in_block == 0 || u_a[1] < rs->u1min) rs->u1min = u_a[1];
    if (rs->n_in_block == 0 || u_a[1] > rs->u1max) rs->u1max = u_a[1];
    if (rs->n_in_block == 0 || age > rs->age_max) rs->age_max = age;
    rs->n_in_block += 1;
    if (rs->n_in_block == SMO_RES_D) smo_res_block_end(rs);
}

/* the measurement ages within [0, SMO_RES_AGE_CAP], their block sums within [0, SMO_RES_D SMO_RES_AGE_CAP] */
static int smo_res_check_ages(const smo_residual_state *rs) {
    int j;
    for (j = 0; j < SMO_P; ++j) {
        if (rs->y_age[j] < 0 || rs->y_age[j] > SMO_RES_AGE_CAP || rs->y_age_max[j] < 0 ||
            rs->y_age_max[j] > SMO_RES_AGE_CAP || !(rs->agesum[j] >= 0.0) ||
            rs->agesum[j] > (double)SMO_RES_D * (double)SMO_RES_AGE_CAP)
            return -1;
    }
    return 0;
}

int smo_res_check(const smo_residual_state *rs) {
    if (rs->n_in_block < 0 || rs->n_in_block >= SMO_RES_D || rs->n_valid < 0 || rs->n_valid > SMO_RES_NMAX ||
        rs->head < 0 || rs->head >= SMO_RES_NMAX || rs->n_mem < 0 || rs->n_mem > SMO_RES_NMEM || rs->mem_head < 0 ||
        rs->mem_head >= SMO_RES_NMEM || rs->age_max < 0 || rs->age_max > SMO_N_BRIDGE_MAX ||
        (rs->y_seen & ~(((1 << SMO_P) - 1) | (((1 << SMO_P) - 1) << 8))) || rs->y_pad != 0)
        return -1;
    if (smo_res_check_ages(rs) != 0) return -1;
    if ((rs->mask & ~((1 << SMO_RES_N) - 1)) || (rs->armed & ~((1 << SMO_RES_N) - 1)) || (rs->mask & ~rs->armed))
        return -1;
    if (!smo_res_bounded(rs->ysum, SMO_P) || !smo_res_bounded(rs->bx, SMO_RES_NX) || !smo_res_bounded(rs->by, SMO_P) ||
        !smo_res_bounded(&rs->umin, 1) || !smo_res_bounded(&rs->umax, 1) ||
        !smo_res_bounded(&rs->ring[0][0], (long)SMO_RES_NMAX * SMO_RES_STRIDE) ||
        !smo_res_bounded(&rs->mem[0][0], (long)SMO_RES_MEMW * SMO_RES_NMEM) || !smo_res_bounded(rs->r, SMO_RES_N) ||
        !smo_res_bounded(rs->y_last, SMO_P) || !smo_res_bounded(rs->agesum, SMO_P) ||
        !smo_res_bounded(rs->yabs, SMO_P) || !smo_res_bounded(&rs->u1min, 1) || !smo_res_bounded(&rs->u1max, 1) ||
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
