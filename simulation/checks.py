"""The checks of each scenario against the analytical conditions of the paper, with measured margins.

Every check returns ``{"pass": bool | None, "margin": float | None, "what": str, ...}``; a positive margin
means the condition holds with that much room (in the unit of the quantity), a negative one by how
much it fails.  A failed check is a finding (an erratum candidate), never a tolerance to widen.
``pass`` is null (with ``"status": "undecidable"`` or ``"vacuous"``) when the data cannot decide the
claim: that is neither a pass nor a fail, and is reported as such.

Conditions (symbols as in the paper; channels in y order, estimates in Delta order):

* detection (`thm:threshold`): for t_k >= t_transient, thr_lo_j(t_k) <= nu_fil_j(t_k) <= thr_hi_j(t_k);
  margin = min over t and the non-vacuous j of the distance to the nearer threshold (a channel whose
  thresholds are +-rho throughout cannot raise an alarm: "vacuous", reported separately).
* estimation (`thm:attack_est`): over the last ``WINDOW`` seconds (for every claim),
  |Delta_hat - Delta| <= bound with bound = |G^+ (A21 A11^+ |E1| + |E2|)| eta_bar (elementwise; the
  theorem's interval, its sign immaterial for the magnitude), judged per channel only where the bound
  can decide the claim (``DECIDE_FACTOR``, see :func:`estimate_check`).
* crash (Fig. 3): the first t with gap <= 0; "low speed" when |rel_speed| at the crash is below
  ``CRASH_SPEED_SPLIT``, "high speed" above.
* stealthy (`thm:undetectable` statement 2): max_t |nu_fil - nu_fil_ref| <= ``STEALTH_ATOL``.
"""

from __future__ import annotations

import numpy as np

from platoon_smo.common.channels import channel_names
from platoon_smo.common.numbers import rnd_floats as _r
from platoon_smo.designer.numeric import NumericDesign

from .loop import LoopResult

__all__ = ["estimate_bound", "bound_matrix", "detection_check", "estimate_check", "crash_info", "check_scenario",
           "stealthy_equality_check", "little_effect_check", "WINDOW", "CRASH_SPEED_SPLIT", "STEALTH_ATOL",
           "LITTLE_EFFECT_GAP", "DECIDE_FACTOR", "VACUOUS_RTOL"]

#: seconds at the end of the run over which the estimate error is measured ("lim t -> inf")
WINDOW = 5.0
#: |relative speed| [m/s] separating a low-speed from a high-speed crash (2 m/s = 7.2 km/h)
CRASH_SPEED_SPLIT = 2.0
#: nu_fil of the stealthy run and of its imitated world agree to this (a single differing sign of
#: nu in one sample changes nu_fil by about rho |A_nu| dt = 1.1e-3 at dt = 1e-4, far above it)
STEALTH_ATOL = 1e-9
#: "little effect on the platoon": the gap stays within this [m] of the healthy run's gap
LITTLE_EFFECT_GAP = 1.0
#: an estimate claim is decided on a channel only with this factor of room against the thm:attack_est
#: bound (|Delta| > k bound for "correct", error > k bound for "missed/wrong"); a fixed design constant,
#: not tuned to the runs (see estimate_check)
DECIDE_FACTOR = 2.0
#: a threshold equal to +-rho to this relative tolerance (rounding only) makes a channel vacuous
VACUOUS_RTOL = 1e-12


def bound_matrix(nd: NumericDesign) -> np.ndarray:
    """M = G^+ (A21 A11^+ |E1| + |E2|), G = A21 A11^+ F1 - F2: the bound of `thm:attack_est` is |M| eta_bar."""
    from platoon_smo.codegen.observer import estimate_gain

    gain, info = estimate_gain(nd)
    return np.linalg.pinv(info["G"]) @ (nd.A21 @ np.linalg.pinv(nd.A11) @ np.abs(nd.E1) + np.abs(nd.E2))


def estimate_bound(nd: NumericDesign) -> np.ndarray:
    """|G^+ (A21 A11^+ |E1| + |E2|)| eta_bar, the bound of `thm:attack_est` on |Delta_hat - Delta|."""
    return np.abs(bound_matrix(nd)) @ nd.eta_bar


def _vacuous(res: LoopResult, sel: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """(p,) channels whose thresholds are +-rho at every t >= t_transient (to ``VACUOUS_RTOL``).

    |nu_fil_j| <= rho_j always holds (nu_fil is a stable low-pass of nu = -rho sgn(e_y), started inside
    [-rho, rho]; each RK4/ZOH step is a convex combination), so there no alarm is possible: the channel's
    check cannot fail.  This is the case where e2dot_under <= 0 (ratio = +inf, no sliding guarantee).
    """
    rho = np.asarray(rho, dtype=float)
    tol = VACUOUS_RTOL * np.abs(rho)
    hi = np.max(np.abs(res.threshold[sel] - rho), axis=0) <= tol
    lo = np.max(np.abs(res.threshold_lo[sel] + rho), axis=0) <= tol
    return hi & lo


def detection_check(res: LoopResult, t_transient: float, rho, names=None) -> dict:
    """No alarm, and nu_fil inside [thr_lo, thr_hi] on every channel for t >= t_transient.

    Channels whose thresholds equal +-rho throughout (:func:`_vacuous`) are marked ``"vacuous": true``:
    no alarm is possible there, so they are not evidence; ``margin`` / ``margin_per_channel`` cover the
    non-vacuous channels only (null for vacuous ones) and the vacuous channels' distances to +-rho are
    reported separately in ``vacuous_margin_per_channel``.  ``pass`` still requires the condition on
    every channel and no alarm; if every channel is vacuous, ``pass`` is null (status "vacuous").
    """
    t = res.t
    sel = t >= t_transient
    up = res.threshold[sel] - res.nu_fil[sel]
    lo = res.nu_fil[sel] - res.threshold_lo[sel]
    m = np.minimum(up, lo)
    per_ch = m.min(axis=0)
    p = per_ch.size
    names = list(names) if names is not None else [f"channel {j + 1}" for j in range(p)]
    vac = _vacuous(res, sel, rho)
    live = ~vac
    first = res.first_alarm[res_link(res)]
    holds = bool(per_ch.min() >= 0 and first < 0 and not res.alarm[sel].any())
    if live.any():
        mlive = np.where(live[None, :], m, np.inf)
        worst = int(np.argmin(mlive.min(axis=1)))
        margin, worst_time, status = _r(per_ch[live].min()), _r(t[sel][worst]), ("pass" if holds else "fail")
        passed = holds
    else:
        margin, worst_time = None, None
        status, passed = ("vacuous", None) if holds else ("fail", False)
    channels = [{"channel": names[j], "vacuous": bool(vac[j]), "margin": _r(per_ch[j])} for j in range(p)]
    return {"pass": passed, "status": status, "margin": margin,
            "margin_per_channel": [None if vac[j] else _r(per_ch[j]) for j in range(p)],
            "vacuous_channels": [names[j] for j in range(p) if vac[j]],
            "vacuous_margin_per_channel": [_r(per_ch[j]) if vac[j] else None for j in range(p)],
            "channels": channels, "worst_time": worst_time,
            "first_alarm_time": None if first < 0 else _r(first * res.dt),
            "what": "thr_lo <= nu_fil <= thr_hi on every channel and no alarm, t >= t_transient "
                    f"= {t_transient:g} s (thm:threshold); margin over the non-vacuous channels (a channel "
                    "whose threshold is +-rho throughout cannot raise an alarm: vacuous, reported apart)"}


def res_link(res: LoopResult) -> int:
    """Index of the monitored link in the per-link arrays."""
    return int(res.link) - 1


def _window(res: LoopResult) -> np.ndarray:
    t = res.t
    return t >= t[-1] - WINDOW


def _combine(statuses) -> tuple[bool | None, str]:
    """Check-level (pass, status) from per-channel statuses: any "fail" -> (False, "fail"); else any
    "pass" -> (True, "pass"); else (None, "undecidable").  Undecidable channels are never pass evidence."""
    st = list(statuses)
    if "fail" in st:
        return False, "fail"
    if "pass" in st:
        return True, "pass"
    return None, "undecidable"


def estimate_check(res: LoopResult, delta: np.ndarray, bound: np.ndarray, channels, expect: str) -> dict:
    """Estimate error over the last WINDOW seconds (the same window for every expectation) against the
    `thm:attack_est` bound, channel by channel, with whether the bound can decide the claim there.

    Per channel j (over the window): a_j = min |Delta_j|, err_max_j / err_min_j = max / min
    |Delta_hat_j - Delta_j|, b_j = bound_j, k = ``DECIDE_FACTOR``.

    expect "within" (the attack is estimated correctly):
      * err_max > b: "fail" (the bound of `thm:attack_est` is violated, whether or not it is decidable);
      * else a > k b: "pass" (margin b - err_max);
      * else "undecidable: |Delta| <= k*bound": the bound holds but a zero estimate would satisfy it
        too (the interval [Delta - b, Delta + b] contains 0), so it is no evidence of estimation.

    expect "outside" (the attack is missed, or estimated wrongly):
      * err_min > k b: "pass" (margin err_min - k b): the estimate stays at least (k - 1) b outside
        every value the theorem allows.  For a missed attack (Delta_hat ~ 0, err ~ |Delta|) this is the
        condition |Delta| > k b; where Delta = 0 (a "wrong" estimate) it is |Delta_hat| > k b;
      * err_max <= b and (a > k b or err_max <= b / k): "fail" (margin err_max - b): the estimate is
        within the bound, and clearly so (the bound separates the attack from 0, or the error is well
        inside it): the claim is false;
      * else "undecidable: b/k < error, min error <= k*bound": the error is within a noise-sized
        distance of the bound (e.g. a missed attack no larger than k b: err ~ |Delta| ~ b).

    The check passes when no channel fails and at least one passes; if every channel is undecidable
    ``pass`` is null and ``status`` "undecidable" (not a pass).  ``margin`` is the minimum over the
    decided channels (null if none).
    """
    if expect not in ("within", "outside"):
        raise ValueError(f"expect must be 'within' or 'outside'; got {expect!r}")
    k = DECIDE_FACTOR
    w = _window(res)
    e = np.abs(res.estimate[w] - delta[w])
    err_max, err_min = e.max(axis=0), e.min(axis=0)
    a = np.min(np.abs(delta[w]), axis=0)
    ch = list(channels)
    per, marg = [], []
    for j in ch:
        b = float(bound[j])
        d = {"channel": f"Delta({j + 1})", "bound": _r(b), "attack_min_abs": _r(a[j]),
             "error_max": _r(err_max[j]), "error_min": _r(err_min[j]),
             "attack_exceeds_bound": bool(a[j] > k * b),
             # information only (no pass evidence): the error relative to the attack, null where Delta = 0
             "relative_error": _r(err_max[j] / a[j]) if a[j] > 0 else None}
        if expect == "within":
            if err_max[j] > b:
                st, m = "fail", b - err_max[j]
            elif a[j] > k * b:
                st, m = "pass", b - err_max[j]
            else:
                st, m = f"undecidable: |Delta| <= {k:g}*bound", None
                d["bound_minus_error_max"] = _r(b - err_max[j])
        else:
            if err_max[j] <= b and (a[j] > k * b or err_max[j] <= b / k):
                st, m = "fail", err_max[j] - b
            elif err_min[j] > k * b:
                st, m = "pass", err_min[j] - k * b
            else:
                st, m = f"undecidable: {b / k:.6g} < error, min error <= {k:g}*bound", None
        d["status"], d["margin"] = st, (None if m is None else _r(m))
        per.append(d)
        if m is not None:
            marg.append(m)
    passed, status = _combine("pass" if d["status"] == "pass" else "fail" if d["status"] == "fail"
                              else "undecidable" for d in per)
    lab = ", ".join(str(c + 1) for c in ch)
    if expect == "within":
        what = (f"max |Delta_hat - Delta| over the last {WINDOW:g} s <= thm:attack_est bound on Delta({lab}); "
                f"judged only where min |Delta| > {k:g}*bound (elsewhere a zero estimate passes too)")
    else:
        what = (f"min |Delta_hat - Delta| over the last {WINDOW:g} s > {k:g}*thm:attack_est bound on "
                f"Delta({lab}) (the attack is not estimated); fails where max error <= bound and clearly so")
    return {"pass": passed, "status": status, "margin": None if not marg else _r(min(marg)),
            "decided_channels": [d["channel"] for d in per if not d["status"].startswith("undecidable")],
            "undecidable_channels": [d["channel"] for d in per if d["status"].startswith("undecidable")],
            "channels": per, "decide_factor": k, "window_s": WINDOW,
            "margin_per_channel": [d["margin"] for d in per], "error": _r(err_max), "bound": _r(bound),
            "final_estimate": _r(res.estimate[-1]), "final_attack": _r(delta[-1]), "what": what}


def crash_info(res: LoopResult) -> dict:
    """First crash on the monitored link: time and relative speed, or nulls."""
    j = res_link(res)
    k = int(res.first_crash[j])
    if k < 0:
        return {"time": None, "rel_speed": None, "min_gap": _r(res.min_gap[j])}
    return {"time": _r(k * res.dt), "rel_speed": _r(res.crash_rel_speed[j]), "min_gap": _r(res.min_gap[j])}


def _crash_check(res: LoopResult, kind: str) -> dict:
    c = crash_info(res)
    if c["time"] is None:
        return {"pass": False, "margin": _r(-res.min_gap[res_link(res)]),
                "what": f"a {kind}-speed crash (gap <= 0) as in Fig. 3; none: margin = -min gap", **c}
    v = abs(c["rel_speed"])
    if kind == "low":
        marg = CRASH_SPEED_SPLIT - v
    else:
        marg = v - CRASH_SPEED_SPLIT
    return {"pass": bool(marg > 0), "margin": _r(marg),
            "what": f"a {kind}-speed crash as in Fig. 3: |rel_speed| at the crash "
                    f"{'<' if kind == 'low' else '>'} {CRASH_SPEED_SPLIT:g} m/s", **c}


def stealthy_equality_check(res: LoopResult, reference: LoopResult) -> dict:
    """`thm:undetectable` statement 2: max_t |nu_fil - nu_fil_ref| <= STEALTH_ATOL, with car i's data."""
    d_nu = float(np.max(np.abs(res.nu_fil - reference.nu_fil)))
    d_y = float(np.max(np.abs(res.y_meas - reference.y_meas)))
    d_u = float(np.max(np.abs(res.u_recv - reference.u_recv)))
    d_est = float(np.max(np.abs(res.estimate - reference.estimate)))
    d_alarm = int(np.sum(res.alarm != reference.alarm))
    return {"pass": bool(d_nu <= STEALTH_ATOL), "margin": _r(STEALTH_ATOL - d_nu),
            "max_abs_diff_nu_fil": _r(d_nu), "max_abs_diff_y_meas": _r(d_y), "max_abs_diff_u_recv": _r(d_u),
            "max_abs_diff_estimate": _r(d_est), "samples_with_different_alarm": d_alarm,
            "what": f"max_t |nu_fil - nu_fil_ref| <= {STEALTH_ATOL:g} (thm:undetectable, statement 2)"}


def little_effect_check(res: LoopResult, healthy: LoopResult) -> dict:
    """Fig. 3 (middle): no crash and |gap - gap_healthy| <= LITTLE_EFFECT_GAP at every sample."""
    dev = float(np.max(np.abs(res.gap - healthy.gap)))
    c = crash_info(res)
    return {"pass": bool(dev <= LITTLE_EFFECT_GAP and c["time"] is None), "margin": _r(LITTLE_EFFECT_GAP - dev),
            "max_gap_deviation_from_healthy": _r(dev), **c,
            "what": f"no crash and |gap - gap_healthy| <= {LITTLE_EFFECT_GAP:g} m (Fig. 3, middle)"}


def check_scenario(name: str, nd: NumericDesign, res: LoopResult, delta: np.ndarray, t_transient: float,
                   healthy: LoopResult | None = None, reference: LoopResult | None = None) -> dict:
    """All checks of one scenario (see the module docstring)."""
    bound = estimate_bound(nd)
    nd_ = 1 + nd.h
    names = channel_names(nd.model.outputs, nd.ext.y1, nd.ext.y2)  # platoon_smo.common.channels
    out = {"no_false_alarm" if name == "healthy" else "undetected": detection_check(res, t_transient, nd.rho,
                                                                                    names)}
    if name == "quantifiable":
        out["estimates_converge"] = estimate_check(res, delta, bound, range(nd_), "within")
        out["crash_low_speed"] = _crash_check(res, "low")
    elif name == "stealthy":
        out["nu_fil_equals_reference"] = stealthy_equality_check(res, reference)
        active = [j for j in range(nd_) if np.any(np.abs(delta[_window(res), j]) > 0)]
        out["estimates_miss_attack"] = estimate_check(res, delta, bound, active, "outside")
        out["crash_high_speed"] = _crash_check(res, "high")
    elif name == "nonstealthy":
        kept = list(range(2, nd_))  # Delta(3..1+h): the filtered outputs other than the gap (Table 1: v, a)
        out["estimates_" + "_".join(str(j + 1) for j in kept) + "_correct"] = estimate_check(res, delta, bound, kept,
                                                                                             "within")
        # Delta(1) = Delta(2) = 0 here: "not estimated correctly" = |Delta_hat| > DECIDE_FACTOR * bound over
        # the same final window as the 'correct' check (Delta y1 != 0 breaks ass:noH)
        out["estimates_1_2_wrong"] = estimate_check(res, delta, bound, [0, 1], "outside")
        out["little_effect"] = little_effect_check(res, healthy)
    for c in out.values():
        if "channels" in c and "decide_factor" in c:
            c["bound_terms"] = {"eta_bar": _r(nd.eta_bar), "abs_M": _r(np.abs(bound_matrix(nd))),
                                "note": "bound = |M| eta_bar, M = G^+ (A21 A11^+ |E1| + |E2|) (thm:attack_est)"}
    return out
