/*
 * smo_residual.h -- finite-memory parity residuals next to the SMO (internal header of the bundle).
 *
 * Compiled in only when the bundle was generated with `platoon-smo codegen --residuals on` (smo_design.h then
 * defines SMO_RESIDUALS 1).  smo_update calls smo_res_sample once per usable sample and ORs the residual
 * alarm bits (SMO_ALARM_RES_*, from bit SMO_ALARM_RES_SHIFT) into out->alarm_mask; an unusable sample,
 * smo_restore and smo_request_resync reset the window (smo_res_reset).  The residual state lives in
 * smo_state.res (plain data, zeroed = reset), so smo_save / smo_restore carry it and smo_check_state
 * validates it; a restored state re-arms the residuals (window cleared: the time since the checkpoint is
 * unknown, so its blocks are not continuous with the next sample).
 *
 * Each residual r is a linear functional of the last SMO_RES_LEN[r] blocks of SMO_RES_D samples (block means
 * of y~, the exact effect of the held inputs) that cancels the unknown state exactly (codegen/residual.py);
 * its threshold is the exact L1 gain of the noise plus the uncertainty bound of each block and the bound of each
 * block's measurement-holding error (a sensor held between its updates: smo_residual.c smo_res_hold_bounds), valid
 * for all time.
 *
 * State bound: every entry of smo_residual_state (block sums, input effects, the u_{i-1} range, the ring, the
 * residuals and thresholds) stays within +-SMO_RES_ABS_MAX, which smo_res_check (and so smo_check_state and
 * smo_save) requires.  A usable sample that would take a block sum, an input effect or the u_{i-1} range beyond
 * it, or complete a block whose ring entry would (possible only with wide or no plausibility limits: y~
 * beyond about SMO_RES_ABS_MAX / SMO_RES_D summed over a block, 1e7 at SMO_RES_D = 100), is unusable for the
 * residuals: their window empties as after a NaN (the SMO uses the sample as usual), and each residual re-arms
 * after its window of usable samples.  A residual or threshold beyond the bound is stored and reported
 * saturated at +-SMO_RES_ABS_MAX; its alarm bit compares the exact values.
 */
#ifndef SMO_RESIDUAL_H
#define SMO_RESIDUAL_H

#include <stdint.h>

#include "smo_design.h"
#include "smo_residual_design.h"

/* bit of residual r in smo_output.alarm_mask (the SMO's channels keep bits 0 .. SMO_P-1) */
#define SMO_ALARM_RES_SHIFT 16
#define SMO_ALARM_RES(r) (1 << (SMO_ALARM_RES_SHIFT + (r)))
#define SMO_ALARM_RES_ALL (((1 << SMO_RES_N) - 1) << SMO_ALARM_RES_SHIFT)

/* bound of every entry of smo_residual_state (the SMO's state bound, smo_api.h) */
#define SMO_RES_ABS_MAX SMO_STATE_ABS_MAX

/* per block in the ring: [e = ybar - c - delta_y (SMO_P); delta_x (SMO_RES_NX); |eta~| bound of the block;
 * the bound of the block mean's measurement-holding error per channel (SMO_P)] */
#define SMO_RES_STRIDE (SMO_P + SMO_RES_NX + 1 + SMO_P)
/* index of the holding bounds in a ring entry */
#define SMO_RES_HOLD (SMO_P + SMO_RES_NX + 1)
/* per block in the memory: [min, max of u_{i-1}; min, max of u_i; max |y~_c| (SMO_P); largest age of y~_c (SMO_P)] */
#define SMO_RES_MEMW (4 + 2 * SMO_P)

typedef struct {
    int64_t n_in_block; /* samples accumulated in the current block, 0 .. SMO_RES_D-1 */
    int64_t n_valid;    /* consecutive complete blocks in the ring since the last reset (capped at SMO_RES_NMAX) */
    int64_t head;       /* ring index of the next block */
    int64_t n_mem;      /* consecutive blocks in the u_{i-1} range memory (capped at SMO_RES_NMEM) */
    int64_t mem_head;   /* index of the next block in mem */
    int64_t age_max;    /* largest u_{i-1} age (smo_state.u_age) over the current block, 0 .. SMO_N_BRIDGE_MAX */
    int64_t y_age[SMO_P];   /* samples since y~_c last changed value (a held measurement), 0 .. SMO_RES_AGE_CAP */
    int64_t y_age_max[SMO_P]; /* largest y_age over the current block (SMO_RES_AGE_CAP while not yet known) */
    int32_t y_seen;     /* bit c: y~_c changed value since the last reset (before that its age is unknown: the cap) */
    int32_t y_pad;
    double y_last[SMO_P];   /* the last value of y~_c */
    double agesum[SMO_P];   /* sum of y~_c's ages over the current block (the cap while unknown) */
    double yabs[SMO_P];     /* max |y~_c| over the current block */
    double u1min, u1max;    /* range of the own u_i over the current block */
    double ysum[SMO_P]; /* sum of y~ over the current block */
    double bx[SMO_RES_NX]; /* the current block's input effect on the state at its end */
    double by[SMO_P];      /* ... on its mean output */
    double umin, umax;     /* range of the received u_{i-1} over the current block */
    double ring[SMO_RES_NMAX][SMO_RES_STRIDE];
    double mem[SMO_RES_NMEM][SMO_RES_MEMW]; /* per block: SMO_RES_MEMW */
    double r[SMO_RES_N];         /* the residuals at the last block end (0 until armed) */
    double thr[SMO_RES_N];       /* their thresholds */
    int32_t mask;  /* bit r: |r| > thr at the last block end (residual r armed) */
    int32_t armed; /* bit r: the window of residual r is full */
} smo_residual_state;

#define smo_res_reset SMO_SYM(res_reset)
#define smo_res_sample SMO_SYM(res_sample)
#define smo_res_check SMO_SYM(res_check)
#define smo_res_report SMO_SYM(res_report)

/* the window empty (a gap, a restart, a restored checkpoint); the zeroed struct is the reset state */
void smo_res_reset(smo_residual_state *rs);
/* one usable sample (finite, plausible): accumulate; at a block end evaluate every armed residual (a sample
 * the state bound refuses empties the window instead).  age: samples since u_{i-1} last changed value
 * (smo_state.u_age, <= cfg.n_bridge): the applied u_{i-1} is within SMO_RES_JUMP_PREV (1 + age) of u_a[0] over
 * this sample's interval, which the block's input-holding term and its |eta~| bound take in (README). */
void smo_res_sample(smo_residual_state *rs, const double u_a[SMO_NU], const double y_meas[SMO_P], int64_t age);
/* 0 if the state is consistent (counts in range, every entry within +-SMO_RES_ABS_MAX), else -1 */
int smo_res_check(const smo_residual_state *rs);
/* the values at the last block end: residuals and thresholds (NaN while not armed), armed bits, alarm bits
 * already shifted into the alarm_mask position */
void smo_res_report(const smo_residual_state *rs, double r[SMO_RES_N], double thr[SMO_RES_N], int *armed,
                    int *mask);

#endif /* SMO_RESIDUAL_H */
