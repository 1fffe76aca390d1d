/*
 * sim_common.h -- what the two closed loops (sim_driver.c, fault_driver.c) share: the measurement noise
 * and the configuration the raw smo_step runs with.  Written next to each driver at build time
 * (platoon_smo.simulation.driver.driver_headers), after smo_api.h.
 */
#ifndef SIM_COMMON_H
#define SIM_COMMON_H

/* splitmix64's finaliser: the counter-based noise of codegen/simulation/noise.py, bit-identical */
static uint64_t sim_mix(uint64_t z) {
    z ^= z >> 30;
    z *= 0xBF58476D1CE4E5B9ULL;
    z ^= z >> 27;
    z *= 0x94D049BB133111EBULL;
    z ^= z >> 31;
    return z;
}

/* noise value c of link j (0-based, of n_links) in hold block kq = k / hold, uniform in [-bar, bar];
 * kq is computed once per sample by the caller, not per value (a 64-bit division; issue 13) */
static double sim_noise(uint64_t key, uint64_t kq, int n_links, int j, int c, double bar) {
    uint64_t idx = (kq * (uint64_t)n_links + (uint64_t)j) * 4u + (uint64_t)c;
    uint64_t z = sim_mix(key + idx * 0x9E3779B97F4A7C15ULL);
    double u = (double)(z >> 11) * (1.0 / 9007199254740992.0);
    return bar * (2.0 * u - 1.0);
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
