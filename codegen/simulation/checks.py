"""The checks of each scenario against the analytical conditions of the paper, with measured margins.

Every check returns ``{"pass": bool, "margin": float | list, "what": str, ...}``; a positive margin
means the condition holds with that much room (in the unit of the quantity), a negative one by how
much it fails.  A failed check is a finding (an erratum candidate), never a tolerance to widen.

Conditions (symbols as in the paper; channels in y order, estimates in Delta order):

* detection (`thm:threshold`): for t_k >= t_transient, thr_lo_j(t_k) <= nu_fil_j(t_k) <= thr_hi_j(t_k);
  margin = min over t and j of the distance to the nearer threshold.
* estimation (`thm:attack_est`): over the last ``WINDOW`` seconds, |Delta_hat - Delta| <= bound with
  bound = |G^+ (A21 A11^+ |E1| + |E2|)| eta_bar (elementwise; the theorem's interval, its sign
  immaterial for the magnitude).
* crash (Fig. 3): the first t with gap <= 0; "low speed" when |rel_speed| at the crash is below
  ``CRASH_SPEED_SPLIT``, "high speed" above.
* stealthy (`thm:undetectable` statement 2): max_t |nu_fil - nu_fil_ref| <= ``STEALTH_ATOL``.
"""

from __future__ import annotations

import numpy as np

from designer.numeric import NumericDesign

from .loop import LoopResult

__all__ = ["estimate_bound", "detection_check", "estimate_check", "crash_info", "check_scenario",
           "WINDOW", "CRASH_SPEED_SPLIT", "STEALTH_ATOL", "LITTLE_EFFECT_GAP"]

#: seconds at the end of the run over which the estimate error is measured ("lim t -> inf")
WINDOW = 5.0
#: |relative speed| [m/s] separating a low-speed from a high-speed crash (2 m/s = 7.2 km/h)
CRASH_SPEED_SPLIT = 2.0
#: nu_fil of the stealthy run and of its imitated world agree to this (a single differing sign of
#: nu in one sample changes nu_fil by about rho |A_nu| dt = 1.1e-3 at dt = 1e-4, far above it)
STEALTH_ATOL = 1e-9
#: "little effect on the platoon": the gap stays within this [m] of the healthy run's gap
LITTLE_EFFECT_GAP = 1.0


def estimate_bound(nd: NumericDesign) -> np.ndarray:
    """|G^+ (A21 A11^+ |E1| + |E2|)| eta_bar, the bound of `thm:attack_est` on |Delta_hat - Delta|."""
    from codegen.observer import estimate_gain

    gain, info = estimate_gain(nd)
    M = np.linalg.pinv(info["G"]) @ (nd.A21 @ np.linalg.pinv(nd.A11) @ np.abs(nd.E1) + np.abs(nd.E2))
    return np.abs(M) @ nd.eta_bar


def _r(x):
    if isinstance(x, (list, tuple, np.ndarray)):
        return [_r(v) for v in np.asarray(x, dtype=float).tolist()]
    x = float(x)
    if not np.isfinite(x):
        return None
    return float(f"{x:.12g}")


def detection_check(res: LoopResult, t_transient: float) -> dict:
    """No alarm, and nu_fil inside [thr_lo, thr_hi] on every channel for t >= t_transient."""
    t = res.t
    sel = t >= t_transient
    up = res.threshold[sel] - res.nu_fil[sel]
    lo = res.nu_fil[sel] - res.threshold_lo[sel]
    m = np.minimum(up, lo)
    per_ch = m.min(axis=0)
    worst = int(np.argmin(m.min(axis=1)))
    first = res.first_alarm[res_link(res)]
    return {"pass": bool(per_ch.min() >= 0 and first < 0 and not res.alarm[sel].any()),
            "margin": _r(per_ch.min()), "margin_per_channel": _r(per_ch),
            "worst_time": _r(t[sel][worst]),
            "first_alarm_time": None if first < 0 else _r(first * res.dt),
            "what": "thr_lo <= nu_fil <= thr_hi on every channel and no alarm, t >= t_transient "
                    f"= {t_transient:g} s (thm:threshold)"}


def res_link(res: LoopResult) -> int:
    """Index of the monitored link in the per-link arrays."""
    return int(res.link) - 1


def _window(res: LoopResult) -> np.ndarray:
    t = res.t
    return t >= t[-1] - WINDOW


def estimate_check(res: LoopResult, delta: np.ndarray, bound: np.ndarray, channels, expect: str) -> dict:
    """Estimate error over the last WINDOW seconds against the `thm:attack_est` bound.

    expect "within": max |Delta_hat - Delta| <= bound on ``channels`` (margin = bound - error);
    expect "outside": the error exceeds the bound on each of ``channels`` (margin = error - bound).
    """
    w = _window(res)
    err = np.max(np.abs(res.estimate[w] - delta[w]), axis=0)
    ch = list(channels)
    if expect == "within":
        marg = bound[ch] - err[ch]
        what = (f"max |Delta_hat - Delta| over the last {WINDOW:g} s <= thm:attack_est bound on "
                f"Delta({', '.join(str(c + 1) for c in ch)})")
    else:
        marg = err[ch] - bound[ch]
        what = (f"max |Delta_hat - Delta| over the last {WINDOW:g} s exceeds the thm:attack_est bound on "
                f"Delta({', '.join(str(c + 1) for c in ch)}) (the attack is not estimated)")
    return {"pass": bool(np.all(marg > 0) if expect == "outside" else np.all(marg >= 0)),
            "margin": _r(marg.min()), "margin_per_channel": _r(marg), "error": _r(err), "bound": _r(bound),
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


def check_scenario(name: str, nd: NumericDesign, res: LoopResult, delta: np.ndarray, t_transient: float,
                   healthy: LoopResult | None = None, reference: LoopResult | None = None) -> dict:
    """All checks of one scenario (see the module docstring)."""
    bound = estimate_bound(nd)
    nd_ = 1 + nd.h
    out = {"no_false_alarm" if name == "healthy" else "undetected": detection_check(res, t_transient)}
    if name == "quantifiable":
        out["estimates_converge"] = estimate_check(res, delta, bound, range(nd_), "within")
        out["crash_low_speed"] = _crash_check(res, "low")
    elif name == "stealthy":
        d_nu = float(np.max(np.abs(res.nu_fil - reference.nu_fil)))
        d_y = float(np.max(np.abs(res.y_meas - reference.y_meas)))
        d_u = float(np.max(np.abs(res.u_recv - reference.u_recv)))
        d_est = float(np.max(np.abs(res.estimate - reference.estimate)))
        d_alarm = int(np.sum(res.alarm != reference.alarm))
        out["nu_fil_equals_reference"] = {
            "pass": bool(d_nu <= STEALTH_ATOL), "margin": _r(STEALTH_ATOL - d_nu),
            "max_abs_diff_nu_fil": _r(d_nu), "max_abs_diff_y_meas": _r(d_y), "max_abs_diff_u_recv": _r(d_u),
            "max_abs_diff_estimate": _r(d_est), "samples_with_different_alarm": d_alarm,
            "what": f"max_t |nu_fil - nu_fil_ref| <= {STEALTH_ATOL:g} (thm:undetectable, statement 2)"}
        active = [j for j in range(nd_) if np.any(np.abs(delta[_window(res), j]) > 0)]
        out["estimates_miss_attack"] = estimate_check(res, delta, bound, active, "outside")
        out["crash_high_speed"] = _crash_check(res, "high")
    elif name == "nonstealthy":
        out["estimates_3_4_correct"] = estimate_check(res, delta, bound, [2, 3], "within")
        # Delta(1) = Delta(2) = 0 here, so "not estimated correctly" is measured after the onset
        sel = res.t >= float(res.extra.get("t_on", 0.0))
        err = np.max(np.abs(res.estimate[sel] - delta[sel]), axis=0)
        marg = err[:2] - bound[:2]
        out["estimates_1_2_wrong"] = {
            "pass": bool(np.all(marg > 0)), "margin": _r(marg.min()), "margin_per_channel": _r(marg),
            "error": _r(err[:2]), "bound": _r(bound[:2]),
            "what": "max over t >= t_on of |Delta_hat - Delta| exceeds the thm:attack_est bound on Delta(1), "
                    "Delta(2) (Delta y1 != 0 breaks ass:noH)"}
        dev = float(np.max(np.abs(res.gap - healthy.gap)))
        c = crash_info(res)
        out["little_effect"] = {
            "pass": bool(dev <= LITTLE_EFFECT_GAP and c["time"] is None), "margin": _r(LITTLE_EFFECT_GAP - dev),
            "max_gap_deviation_from_healthy": _r(dev), **c,
            "what": f"no crash and |gap - gap_healthy| <= {LITTLE_EFFECT_GAP:g} m (Fig. 3, middle)"}
    return out
