/*
 * sim_common.h -- what the two closed loops (sim_driver.c, fault_driver.c) share: their error codes, the
 * layout table their Python mirrors are checked against, the measurement noise and the configuration the
 * raw smo_step runs with.  Written next to each driver at build time
 * (platoon_smo.simulation.driver.driver_headers), after smo_api.h and <stddef.h>; one driver per library
 * includes it, so sim_strerror is defined (and exported) here.
 */
#ifndef SIM_COMMON_H
#define SIM_COMMON_H

/* the drivers' own codes, below the smo_* codes of smo_api.h (mirrored by driver.py's SimStatus) */
enum {
    SIM_OK = 0,
    SIM_ERR_INPUTS = -101,   /* the bundle does not take the loop's two inputs [u_recv, u] */
    SIM_ERR_CARS = -102,     /* the number of cars is not in 2..SIM_MAX_CARS */
    SIM_ERR_SAMPLES = -103,  /* the number of samples is below 1 */
    SIM_ERR_LINK = -104,     /* the monitored link is not in 1..N-1 */
    SIM_ERR_D_CAR = -105,    /* the disturbed car is not -1 or in 0..N-1 */
    SIM_ERR_DECIMATE = -106, /* decimate, hold or a trace's every is below its least value */
    SIM_ERR_DETECTOR = -107, /* an unknown detector (mode) */
    SIM_ERR_START = -108,    /* an unknown observer start, or one its detector does not take */
    SIM_ERR_ATTACK = -109,   /* the attacked channel is not -1 or in 0..4 */
    SIM_ERR_FAULT = -110,    /* a fault's length is negative */
    SIM_ERR_LOSS = -111      /* a V2V loss outside [0, 1], or lost messages as NaN without the fault policy */
};

/* the message of a SIM_ERR_* code, NULL for another (the smo_* codes: smo_strerror) */
const char *sim_strerror(int code) {
    switch (code) {
    case SIM_OK: return "no error";
    case SIM_ERR_INPUTS: return "the bundle does not take the loop's two inputs [u_recv, u]";
    case SIM_ERR_CARS: return "the number of cars is out of range";
    case SIM_ERR_SAMPLES: return "the number of samples is below 1";
    case SIM_ERR_LINK: return "the monitored link is not in 1..N-1";
    case SIM_ERR_D_CAR: return "the disturbed car is not -1 or a car";
    case SIM_ERR_DECIMATE: return "decimate, hold or the trace's period is below 1";
    case SIM_ERR_DETECTOR: return "unknown detector";
    case SIM_ERR_START: return "unknown observer start, or one the detector does not take";
    case SIM_ERR_ATTACK: return "the attacked channel is not -1 or 0..4";
    case SIM_ERR_FAULT: return "a fault's length is negative";
    case SIM_ERR_LOSS: return "the V2V loss is not in [0, 1], or lost messages as NaN without the fault policy";
    default: return NULL;
    }
}

/* one row of a driver's layout table: field `name` of its struct number `which` (offsetof, sizeof) */
typedef struct {
    int which;
    const char *name;
    size_t offset, size;
} sim_field;

/* row i of a table of n rows into (*which, *offset, *size); its name, NULL past the last */
static const char *sim_field_row(const sim_field *t, int n, int i, int *which, long *offset, long *size) {
    if (i < 0 || i >= n) return NULL;
    *which = t[i].which;
    *offset = (long)t[i].offset;
    *size = (long)t[i].size;
    return t[i].name;
}

/* splitmix64's finaliser: the counter-based noise of simulation/noise.py (splitmix64), bit-identical */
static uint64_t sim_mix(uint64_t z) {
    z ^= z >> 30;
    z *= 0xBF58476D1CE4E5B9ULL;
    z ^= z >> 27;
    z *= 0x94D049BB133111EBULL;
    z ^= z >> 31;
    return z;
}

/* noise value c of link j (0-based, of n_links) in hold block kq = k / hold, uniform in [-bar, bar];
 * kq is computed once per sample by the caller, not per value (a 64-bit division) */
static double sim_noise(uint64_t key, uint64_t kq, int n_links, int j, int c, double bar) {
    uint64_t idx = (kq * (uint64_t)n_links + (uint64_t)j) * 4u + (uint64_t)c;
    uint64_t z = sim_mix(key + idx * 0x9E3779B97F4A7C15ULL);
    double u = (double)(z >> 11) * (1.0 / 9007199254740992.0);
    return bar * (2.0 * u - 1.0);
}

/* the V2V loss draw of message m of link j (0-based, of n_links): uniform in [0, 1) on 53 bits, a pure
 * function of (loss_key, m, j) as simulation/noise.py's loss_draws; message m is lost if the draw < loss */
static double sim_loss_draw(uint64_t loss_key, uint64_t m, int n_links, int j) {
    uint64_t idx = m * (uint64_t)n_links + (uint64_t)j;
    return (double)(sim_mix(loss_key + idx * 0x9E3779B97F4A7C15ULL) >> 11) * (1.0 / 9007199254740992.0);
}

/* sample-and-hold of one run: which of the 4 measurements refresh at this sample (countdowns, no division) */
typedef struct {
    long left[4];  /* samples until channel c refreshes (0: this sample) */
    long left_u;   /* samples until the next V2V message */
    uint64_t m;    /* index of the V2V message of this sample (fresh_u), of the last one otherwise */
    uint64_t n_msg; /* messages so far */
    int fresh[4], fresh_u;
} sim_clock;

/* the clock at sample 0: every channel and the first message fresh */
static void sim_clock_start(sim_clock *ck) {
    memset(ck, 0, sizeof *ck);
}

/* this sample's refresh flags from the countdowns, then the countdowns advanced to the next sample */
static void sim_clock_tick(sim_clock *ck, const long *n_hold_y, long n_hold_u) {
    int c;
    for (c = 0; c < 4; ++c) {
        ck->fresh[c] = ck->left[c] == 0;
        ck->left[c] = (ck->left[c] == 0 ? n_hold_y[c] : ck->left[c]) - 1;
    }
    ck->fresh_u = ck->left_u == 0;
    if (ck->fresh_u) ck->m = ck->n_msg++;
    ck->left_u = (ck->left_u == 0 ? n_hold_u : ck->left_u) - 1;
}

/* the raw smo_step's configuration in the studies (simulate, the fault matrix's legacy mode): the observer
 * starts at the TRUE state (the paper's setting, e1(0) = 0), so the thresholds of that case, and no
 * plausibility limits (the studies explore attacks and crashes beyond them) */
static void sim_legacy_config(smo_config *cfg) {
    static const double ratio[SMO_P] = SMO_IDEAL_RATIO, t_bar[SMO_P] = SMO_IDEAL_T_BAR;
    int c;
    memcpy(cfg->ratio, ratio, sizeof ratio);
    memcpy(cfg->t_bar, t_bar, sizeof t_bar);
    for (c = 0; c < SMO_NU; ++c) {
        cfg->u_lo[c] = -INFINITY;
        cfg->u_hi[c] = INFINITY;
    }
    for (c = 0; c < SMO_P; ++c) {
        cfg->y_lo[c] = -INFINITY;
        cfg->y_hi[c] = INFINITY;
    }
}

#endif
