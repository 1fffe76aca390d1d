/*
 * smo_policy.c -- the fault policy (README "Fault policy"): smo_update as named steps, called in order
 * by the public function (the lost-message prediction of u_{i-1}, stuck detection, bridging an unusable
 * sample, ending a gap, the window residual, the step, the phase transitions), and the explicit trust points
 * smo_resync / smo_request_resync.
 */
#include "smo_internal.h"

/* one coasted sample: model prediction with the held inputs (only while a soft resync may follow) */
static int smo_coast(smo_state *st) {
    smo_work wk;
    double s_next[SMO_NS];
    wk.arg[0] = st->s;
    wk.arg[1] = st->u_last;
    wk.res[0] = s_next;
    if (SMO_CALL(GEN_COAST, wk)) return SMO_ERR_GENERATED;
    if (!smo_in_range(s_next, SMO_NS)) return SMO_ERR_NUMERIC;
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

/* ---- smo_update, one named step each ------------------------------------------------------------- */

/* stuck detection: a y~ channel bit-identical for cfg.n_stuck samples (NaN never equals) makes a usable
 * sample unusable.  Updates the counters (whatever becomes of the sample) and returns the classification. */
static int smo_detect_stuck(smo_state *st, const double y_meas[], int rc, int *events) {
    int j;
    for (j = 0; j < SMO_P; ++j) {
        if (y_meas[j] == st->y_prev[j]) {
            st->n_same[j] += 1;
        } else {
            st->n_same[j] = 0;
            if (isfinite(y_meas[j])) st->y_prev[j] = y_meas[j];
        }
        if (st->cfg.n_stuck > 0 && st->n_same[j] >= st->cfg.n_stuck && rc == SMO_OK) {
            rc = SMO_ERR_IMPLAUSIBLE;
            *events |= SMO_EVENT_STUCK;
        }
    }
    return rc;
}

/* lost-message bridging (README "Lost messages"): the age of u_{i-1} and, for a non-finite one, its prediction.
 * u_use = u_a, except a non-finite u_{i-1} within cfg.n_bridge consecutive non-finite ones, which becomes the last
 * finite u_{i-1} (zero-order hold: what a receiver holding the last message passes).  The age counts the samples
 * since u_{i-1} last changed value, a non-finite and a bit-identical one alike, capped at cfg.n_age (the hold the
 * residual thresholds cover, J dt (1 + age); 0 by default: every u_{i-1} is taken as fresh), so passing NaN for
 * a lost message and passing the held value give the same u_use and the same age for up to n_bridge lost
 * samples in a row; a longer run of non-finite ones has no prediction (unusable as before).  Updated for every
 * sample, usable or not. */
static void smo_predict_uprev(smo_state *st, const double u_a[], double u_use[], int *events) {
    const int64_t nb = st->cfg.n_bridge, na = st->cfg.n_age;
    const double x = u_a[0];
    memcpy(u_use, u_a, SMO_NU * sizeof u_a[0]);
    if (isfinite(x)) {
        st->u_lost = 0;
        if (x == st->u_prev_ref) {
            st->u_age = st->u_age < na ? st->u_age + 1 : na; /* a held message */
        } else { /* a new value (the first one too: the reference starts as NaN) */
            st->u_prev_ref = x;
            st->u_age = 0;
        }
        return;
    }
    st->u_lost = st->u_lost <= nb ? st->u_lost + 1 : nb + 1;
    if (st->u_lost <= nb && isfinite(st->u_prev_ref)) { /* lost: predicted by the last finite one */
        st->u_age = st->u_age < na ? st->u_age + 1 : na;
        u_use[0] = st->u_prev_ref;
        *events |= SMO_EVENT_BRIDGED;
    }
}

/* bridging an unusable sample: it opens or extends a gap; a short gap that began while armed is coasted */
static void smo_bridge(smo_state *st, int events, smo_output *out) {
    if (st->phase != SMO_PHASE_COAST && st->phase != SMO_PHASE_PENDING) {
        st->gap_soft = st->phase == SMO_PHASE_NORMAL;
        st->phase = SMO_PHASE_COAST;
        st->gap = 0;
    }
    if (st->phase == SMO_PHASE_COAST) {
        if (st->gap_soft && st->gap < st->cfg.n_short) {
            if (smo_coast(st) != SMO_OK) st->gap_soft = 0; /* cannot coast: the gap ends in a trust point */
        } else {
            st->gap_soft = 0; /* long gap: no blind dead-reckoning; a trust point follows */
        }
        st->gap += 1;
    }
    if (out) smo_report_unusable(st, events, out);
    st->k += 1;
    st->ev[SMO_EV_K] = (double)st->k;
}

/* ending a gap at a usable sample: a short soft gap waits the reaching time, a long one is a trust point */
static void smo_end_gap(smo_state *st) {
    if (st->phase != SMO_PHASE_COAST) return;
    if (st->gap_soft && st->gap <= st->cfg.n_short) {
        st->phase = SMO_PHASE_REACH;
        st->k_phase_end = st->k + st->cfg.n_reach;
        st->gap = 0;
    } else {
        st->phase = SMO_PHASE_PENDING;
    }
}

/* the window's residual at t_k (before the update); the trust-point sample itself has r = 0.  A residual
 * that would take the sum out of the state bound (or is not finite) is a numeric fault, SMO_ERR_NUMERIC: a
 * trust point from this sample (never a residual silently left out of the window's mean). */
static int smo_window_residual(smo_state *st, const double y_meas[]) {
    smo_work wk;
    double r[SMO_P];
    int j;
    if (st->phase != SMO_PHASE_WINDOW || st->k <= st->k_trust) return SMO_OK;
    wk.arg[0] = st->s;
    wk.arg[1] = y_meas;
    wk.res[0] = r;
    if (SMO_CALL(GEN_RESID, wk)) return SMO_ERR_GENERATED;
    for (j = 0; j < SMO_P; ++j) r[j] += st->acc[j];
    if (!smo_in_range(r, SMO_P)) return SMO_ERR_NUMERIC;
    memcpy(st->acc, r, sizeof r);
    st->n_acc += 1;
    return SMO_OK;
}

/* phase transitions, after the update to t_{k+1}: REACH -> WINDOW (or HOLD), WINDOW -> HOLD with the
 * correction of the trust modes, HOLD -> NORMAL with the thresholds restarted at +-rho.  A correction whose
 * result would leave the state bound is a numeric fault (SMO_ERR_NUMERIC: a trust point from this sample);
 * only the WINDOW phase can fail, and it runs on a copy (smo_use_sample). */
static int smo_transitions(smo_state *st, int *events) {
    smo_work wk;
    double rbar[SMO_P], s_next[SMO_NS];
    int j;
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
        if (!smo_in_range(s_next, SMO_NS)) return SMO_ERR_NUMERIC;
        memcpy(st->s, s_next, sizeof s_next);
        *events |= SMO_EVENT_CORRECTION;
        st->phase = SMO_PHASE_HOLD;
        st->k_phase_end = st->k + st->cfg.n_hold;
    }
    if (st->phase == SMO_PHASE_HOLD && st->k >= st->k_phase_end) {
        smo_reset_events(st);
        st->phase = SMO_PHASE_NORMAL;
        *events |= SMO_EVENT_REARMED;
    }
    return SMO_OK;
}

/* a usable sample in any phase: ending a gap, a pending trust point, the window residual, the step and
 * the phase transitions.  Leaves st partly updated on failure: smo_use_sample runs it on a copy. */
static int smo_use_in_phase(smo_state *st, const double u_a[], const double y_meas[], smo_output *o, int *events,
                            int *phase_at_sample) {
    int rc;
    smo_end_gap(st);
    if (st->phase == SMO_PHASE_PENDING) {
        rc = smo_reinit(st, y_meas);
        if (rc != SMO_OK) return rc;
        *events |= SMO_EVENT_TRUST_POINT;
    }
    rc = smo_window_residual(st, y_meas);
    if (rc != SMO_OK) return rc;
    *phase_at_sample = st->phase;
    rc = smo_step_core(st, u_a, y_meas, o, SMO_STATE_ABS_MAX);
    if (rc != SMO_OK) return rc;
    memcpy(st->u_last, u_a, sizeof st->u_last);
    return smo_transitions(st, events);
}

/* a numeric fault (the step would leave the state range): a trust point from this sample, then the step
 * once more, on a copy of st */
static int smo_numeric_retry(smo_state *st, const double u_a[], const double y_meas[], smo_output *o,
                             int *events, int *phase_at_sample) {
    smo_state tmp;
    int rc, ev = SMO_EVENT_NUMERIC | SMO_EVENT_TRUST_POINT;
    memcpy(&tmp, st, sizeof tmp);
    rc = smo_reinit(&tmp, y_meas);
    if (rc != SMO_OK) return rc;
    *phase_at_sample = tmp.phase;
    rc = smo_step_core(&tmp, u_a, y_meas, o, SMO_STATE_ABS_MAX);
    if (rc != SMO_OK) return rc;
    memcpy(tmp.u_last, u_a, sizeof tmp.u_last);
    rc = smo_transitions(&tmp, &ev);
    if (rc != SMO_OK) return rc;
    memcpy(st, &tmp, sizeof tmp);
    *events |= ev;
    return SMO_OK;
}

/* a usable sample, all or nothing: SMO_OK with st advanced, or an error with st untouched.  Armed, and in
 * the reaching time and the hold, nothing changes the state before the step, the step commits only a result
 * in range, and no transition after it can fail: the sample runs on st itself.  Ending a gap, a pending
 * trust point and the window change the state before the step: the sample runs on a copy. */
static int smo_use_sample(smo_state *st, const double u_a[], const double y_meas[], smo_output *o, int *events,
                          int *phase_at_sample) {
    int rc;
    *phase_at_sample = st->phase;
    if (st->phase == SMO_PHASE_NORMAL || st->phase == SMO_PHASE_REACH || st->phase == SMO_PHASE_HOLD) {
        rc = smo_step_core(st, u_a, y_meas, o, SMO_STATE_ABS_MAX);
        if (rc == SMO_OK) {
            memcpy(st->u_last, u_a, sizeof st->u_last);
            return smo_transitions(st, events); /* no correction from these phases: cannot fail */
        }
    } else {
        smo_state tmp;
        int ev = *events;
        memcpy(&tmp, st, sizeof tmp);
        rc = smo_use_in_phase(&tmp, u_a, y_meas, o, &ev, phase_at_sample);
        if (rc == SMO_OK) {
            memcpy(st, &tmp, sizeof tmp);
            *events = ev;
            return SMO_OK;
        }
    }
    return smo_numeric_retry(st, u_a, y_meas, o, events, phase_at_sample);
}

int smo_update(smo_state *st, const double u_a[SMO_NU], const double y_meas[SMO_P], smo_output *out) {
    smo_output o;
    double u_use[SMO_NU];
    int rc, events = 0, phase_at_sample, armed;
    if (!st || !u_a || !y_meas) return SMO_ERR_NULL;
    if (!smo_live(st)) return SMO_ERR_CHECKPOINT;
    if (st->k >= SMO_K_MAX) return SMO_ERR_ARG;
    /* from here on every sample is accepted: no error return follows */
    smo_predict_uprev(st, u_a, u_use, &events);
    rc = smo_detect_stuck(st, y_meas, smo_classify(&st->cfg, u_use, y_meas), &events);
    if (rc == SMO_OK) {
        rc = smo_use_sample(st, u_use, y_meas, &o, &events, &phase_at_sample);
        if (rc != SMO_OK) events |= SMO_EVENT_NUMERIC; /* not even a trust point keeps the state in range */
    } else {
        events |= rc == SMO_ERR_NONFINITE ? SMO_EVENT_NONFINITE : SMO_EVENT_IMPLAUSIBLE;
    }
    if (rc != SMO_OK) {
        smo_bridge(st, events | SMO_EVENT_UNUSABLE, out);
#if SMO_RESIDUALS /* residual hook: an unusable sample leaves the window */
        smo_res_reset(&st->res);
        if (out) {
            int rmask;
            smo_res_report(&st->res, out->residual, out->residual_threshold, &out->residual_armed, &rmask);
            out->residual_pad = 0;
        }
#endif
        return SMO_OK;
    }
#if SMO_RESIDUALS /* residual hook: the usable sample enters the residuals' window */
    smo_res_sample(&st->res, u_use, y_meas, st->u_age);
#endif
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
