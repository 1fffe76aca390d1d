"""The closed-loop check functions of platoon_smo.simulation.checks on synthetic records with known answers.

Every check is fed data that must pass, data that must fail, and (estimate claims) data the
`thm:attack_est` bound cannot decide; no simulation is run here (fast, no compiler).
"""

from __future__ import annotations

import numpy as np
import pytest

from platoon_smo.simulation.checks import (
    CRASH_SPEED_SPLIT,
    DECIDE_FACTOR,
    LITTLE_EFFECT_GAP,
    STEALTH_ATOL,
    WINDOW,
    _crash_check,
    bound_matrix,
    check_scenario,
    detection_check,
    estimate_bound,
    estimate_check,
    little_effect_check,
    stealthy_equality_check,
)
from platoon_smo.simulation.loop import LoopResult
from platoon_smo.simulation.run import _errata, all_pass

DT = 0.01
K = 2001  # 20 s
RHO = np.array([11.0, 11.5, 11.0, 11.0])
NAMES = ["y~(2)", "y~(1)", "y~(3)", "y~(4)"]


def _result(**kw) -> LoopResult:
    """A LoopResult of K samples: healthy-looking defaults (nu_fil = 0, thresholds +-5, gap 10 m)."""
    z4 = np.zeros((K, 4))
    thr = np.full((K, 4), 5.0)
    d = dict(dt=DT, decimate=100, y_meas=z4.copy(), u_recv=np.zeros(K), nu_fil=z4.copy(), threshold=thr,
             threshold_lo=-thr, alarm=np.zeros(K, dtype=np.uint8), estimate=z4.copy(), gap=np.full(K, 10.0),
             rel_speed=np.zeros(K), pair=np.zeros((K, 2, 4)), states=np.zeros((K // 100 + 1, 2, 4)),
             first_alarm=-np.ones(1, dtype=np.int64), first_crash=-np.ones(1, dtype=np.int64),
             crash_rel_speed=np.zeros(1), min_gap=np.array([10.0]))
    d.update(kw)
    if "gap" in kw and "min_gap" not in kw:
        d["min_gap"] = np.array([float(np.min(kw["gap"]))])
    return LoopResult(**d)


def _t():
    return np.arange(K) * DT


# --------------------------------------------------------------------------------------------- detection
def test_detection_passes_inside_thresholds_and_ignores_the_transient():
    nu = np.zeros((K, 4))
    nu[:, 0] = 4.0  # 1.0 below the threshold 5 everywhere
    nu[:50, 2] = 9.0  # above, but only before t_transient = 1 s
    c = detection_check(_result(nu_fil=nu), 1.0, RHO, NAMES)
    assert c["pass"] is True and c["status"] == "pass"
    assert c["margin"] == pytest.approx(1.0)
    assert c["vacuous_channels"] == []


def test_detection_fails_above_the_threshold_or_on_alarm():
    nu = np.zeros((K, 4))
    nu[1500, 3] = 5.25
    c = detection_check(_result(nu_fil=nu), 1.0, RHO, NAMES)
    assert c["pass"] is False and c["status"] == "fail"
    assert c["margin"] == pytest.approx(-0.25)
    assert c["worst_time"] == pytest.approx(15.0)
    alarm = np.zeros(K, dtype=np.uint8)
    alarm[1200] = 1
    c = detection_check(_result(alarm=alarm, first_alarm=np.array([1200])), 1.0, RHO, NAMES)
    assert c["pass"] is False and c["first_alarm_time"] == pytest.approx(12.0)


def test_detection_marks_channels_with_threshold_rho_vacuous_and_excludes_them_from_the_margin():
    thr = np.full((K, 4), 5.0)
    thr[:, 1] = RHO[1]  # e2dot_under <= 0 on this channel: the threshold never leaves rho
    nu = np.zeros((K, 4))
    nu[:, 0] = 3.0  # margin 2 on a live channel; the vacuous one has margin 11.5
    c = detection_check(_result(threshold=thr, threshold_lo=-thr, nu_fil=nu), 1.0, RHO, NAMES)
    assert c["pass"] is True
    assert c["vacuous_channels"] == ["y~(1)"]
    assert [ch["vacuous"] for ch in c["channels"]] == [False, True, False, False]
    assert c["margin"] == pytest.approx(2.0)
    assert c["margin_per_channel"][1] is None
    assert c["vacuous_margin_per_channel"][1] == pytest.approx(11.5)
    # a threshold that equals rho only at some samples is not vacuous
    thr2 = thr.copy()
    thr2[1000, 1] = 10.0
    c2 = detection_check(_result(threshold=thr2, threshold_lo=-thr2), 1.0, RHO, NAMES)
    assert c2["vacuous_channels"] == []


def test_detection_all_vacuous_is_not_a_pass():
    thr = np.tile(RHO, (K, 1))
    c = detection_check(_result(threshold=thr, threshold_lo=-thr), 1.0, RHO, NAMES)
    assert c["pass"] is None and c["status"] == "vacuous" and c["margin"] is None


# --------------------------------------------------------------------------------------------- estimates
def _step(value, t_on=5.0):
    return np.where(_t() >= t_on, value, 0.0)


def _delta(*cols):
    return np.column_stack([c if np.ndim(c) else np.full(K, float(c)) for c in cols])


BOUND = np.array([1.0, 0.15, 0.03, 0.15])


def test_estimate_within_pass_fail_and_undecidable():
    delta = _delta(_step(3.0), _step(1.0), 0.0, 0.0)
    est = delta.copy()
    est[:, 0] += 0.5  # inside bound 1 on an attack of 3 > 2 * 1: decided pass
    est[:, 1] += 0.01
    c = estimate_check(_result(estimate=est), delta, BOUND, [0, 1], "within")
    assert c["pass"] is True and c["status"] == "pass"
    assert c["margin"] == pytest.approx(0.14)
    # error above the bound: fails
    bad = est.copy()
    bad[-1, 1] += 0.2
    c = estimate_check(_result(estimate=bad), delta, BOUND, [0, 1], "within")
    assert c["pass"] is False and c["channels"][1]["status"] == "fail"
    # attack 1.066 with bound 1 (quantifiable's Delta u): [0.066, 2.066] is accepted, nearly a zero
    # estimate -> undecidable, not a pass; an attack of 0.9: a zero estimate passes the bound too
    d2 = _delta(_step(1.066), 0.0, 0.0, 0.0)
    d09 = _delta(_step(0.9), 0.0, 0.0, 0.0)
    for d, e in ((d2, d2.copy()), (d2, d2 + 0.9), (d09, np.zeros((K, 4)))):
        c = estimate_check(_result(estimate=e), d, BOUND, [0], "within")
        assert c["pass"] is None and c["status"] == "undecidable" and c["margin"] is None
        assert c["channels"][0]["status"].startswith("undecidable")
        assert c["undecidable_channels"] == ["Delta(1)"]
    # a bound violation fails even where the channel is undecidable
    e = d2.copy()
    e[-1, 0] += 1.5
    assert estimate_check(_result(estimate=e), d2, BOUND, [0], "within")["pass"] is False
    # one decided pass and one undecidable channel: the check rests on the decided one
    d3 = _delta(_step(1.0), _step(1.0), 0.0, 0.0)
    c = estimate_check(_result(estimate=d3.copy()), d3, BOUND, [0, 1], "within")
    assert c["pass"] is True and c["decided_channels"] == ["Delta(2)"]


def test_estimate_outside_pass_fail_and_undecidable():
    delta = _delta(_step(1.0), _step(1000.0), 0.0, 0.0)
    zero = np.zeros((K, 4))
    # the estimate misses: Delta(2) decided (error 1000 > 2 * 0.15), Delta(1) undecidable (error ~ bound)
    c = estimate_check(_result(estimate=zero), delta, BOUND, [0, 1], "outside")
    assert c["pass"] is True and c["decided_channels"] == ["Delta(2)"]
    assert c["channels"][0]["status"].startswith("undecidable")
    assert c["margin"] == pytest.approx(1000.0 - DECIDE_FACTOR * 0.15)
    # only the undecidable channel: null, not a pass (error 1.0 + noise just above the bound 1.0)
    noisy = zero.copy()
    noisy[-10, 0] = -0.047
    c = estimate_check(_result(estimate=noisy), delta, BOUND, [0], "outside")
    assert c["pass"] is None and c["status"] == "undecidable"
    # the attack is estimated: the claim "missed" fails
    c = estimate_check(_result(estimate=delta + 0.01), delta, BOUND, [0, 1], "outside")
    assert c["pass"] is False and c["margin"] < 0


def test_estimate_wrong_where_delta_is_zero():
    delta = _delta(0.0, 0.0, 0.0, 0.0)
    est = np.zeros((K, 4))
    est[:, 1] = -1.14  # 7.6 bounds off the true 0
    est[:, 0] = 0.92  # inside the bound 1, but by a noise-sized amount: undecidable
    c = estimate_check(_result(estimate=est), delta, BOUND, [0, 1], "outside")
    assert c["pass"] is True and c["decided_channels"] == ["Delta(2)"]
    assert c["channels"][0]["status"].startswith("undecidable")
    # well inside the bound (0.3 <= 1 / DECIDE_FACTOR): estimated correctly, the claim "wrong" fails
    est[:, 0] = 0.3
    c = estimate_check(_result(estimate=est), delta, BOUND, [0, 1], "outside")
    assert c["pass"] is False and c["channels"][0]["status"] == "fail"
    # nothing decidable: null
    est[:, 1] = 0.2
    est[:, 0] = 0.92
    c = estimate_check(_result(estimate=est), delta, BOUND, [0, 1], "outside")
    assert c["pass"] is None and c["status"] == "undecidable" and c["margin"] is None


def test_estimate_uses_only_the_final_window_for_both_claims():
    delta = _delta(0.0, 0.0, 0.0, 0.0)
    est = np.zeros((K, 4))
    early = _t() < _t()[-1] - WINDOW - 1.0
    est[early, 1] = 5.0  # far off, but before the final window
    assert estimate_check(_result(estimate=est), delta, BOUND, [1], "outside")["pass"] is False
    d = _delta(0.0, _step(1.0), 0.0, 0.0)
    e = d.copy()
    e[early, 1] += 5.0
    assert estimate_check(_result(estimate=e), d, BOUND, [1], "within")["pass"] is True


def test_estimate_rejects_unknown_expectation():
    with pytest.raises(ValueError):
        estimate_check(_result(), np.zeros((K, 4)), BOUND, [0], "maybe")


# ------------------------------------------------------------------------------------- crash, effect, stealth
def _crashed(rel_speed):
    g = 10.0 - _t()
    k = int(np.argmax(g <= 0))
    return _result(gap=g, first_crash=np.array([k]), crash_rel_speed=np.array([rel_speed]))


def test_crash_checks():
    low, high = _crashed(-1.0), _crashed(-(CRASH_SPEED_SPLIT + 1.5))
    assert _crash_check(low, "low")["pass"] is True and _crash_check(low, "high")["pass"] is False
    assert _crash_check(high, "high")["pass"] is True and _crash_check(high, "low")["pass"] is False
    assert _crash_check(high, "high")["margin"] == pytest.approx(1.5)
    assert _crash_check(low, "low")["time"] == pytest.approx(10.0)
    none = _result()
    for kind in ("low", "high"):
        c = _crash_check(none, kind)
        assert c["pass"] is False and c["margin"] == pytest.approx(-10.0) and c["time"] is None


def test_little_effect_check():
    healthy = _result()
    assert little_effect_check(_result(gap=np.full(K, 10.0 + 0.5 * LITTLE_EFFECT_GAP)), healthy)["pass"] is True
    c = little_effect_check(_result(gap=np.full(K, 10.0 + 1.5 * LITTLE_EFFECT_GAP)), healthy)
    assert c["pass"] is False and c["margin"] == pytest.approx(-0.5 * LITTLE_EFFECT_GAP)
    # a crash fails even with a small deviation at most samples
    g = np.full(K, 10.0)
    g[-1] = -0.1
    c = little_effect_check(_result(gap=g, first_crash=np.array([K - 1])), healthy)
    assert c["pass"] is False and c["time"] is not None


def test_stealthy_equality_check():
    rng = np.random.default_rng(0)
    nu = rng.uniform(-11, 11, (K, 4))
    ref = _result(nu_fil=nu)
    c = stealthy_equality_check(_result(nu_fil=nu.copy()), ref)
    assert c["pass"] is True and c["max_abs_diff_nu_fil"] == 0.0
    nu2 = nu.copy()
    nu2[777, 2] += 1e3 * STEALTH_ATOL
    c = stealthy_equality_check(_result(nu_fil=nu2), ref)
    assert c["pass"] is False and c["max_abs_diff_nu_fil"] == pytest.approx(1e3 * STEALTH_ATOL, rel=1e-3)


# ------------------------------------------------------------------------------------- scenario assembly
def test_all_pass_is_three_valued():
    assert all_pass({"a": {"pass": True}, "b": {"pass": True}}) is True
    assert all_pass({"a": {"pass": True}, "b": {"pass": None}}) is None
    assert all_pass({"a": {"pass": False}, "b": {"pass": None}}) is False


def test_bound_of_table1_cannot_judge_delta_u(params):
    # bound = |M| eta_bar; with Table I the Delta u bound is eta_bar's first entry, the size of the
    # Sec. VI Delta u attacks (~1): the finding recorded as sim:<scenario>/attack_est_bound_resolution
    from platoon_smo.designer.numeric import numeric_design

    nd = numeric_design(params=params)
    b = estimate_bound(nd)
    assert np.allclose(b, np.abs(bound_matrix(nd)) @ nd.eta_bar, rtol=0, atol=1e-12)
    assert DECIDE_FACTOR * b[0] >= 1.0


def test_check_scenario_nonstealthy_undecidable_path_and_errata(params):
    """The chosen design with synthetic records: Delta(3), Delta(4) at half the bound are undecidable, so
    the check is null (not a pass), all_pass is null, and both findings are recorded."""
    from platoon_smo.designer.numeric import numeric_design

    nd = numeric_design(params=params)
    bound = estimate_bound(nd)
    delta = _delta(0.0, 0.0, _step(-0.5 * bound[2]), _step(-0.5 * bound[3]))
    est = delta.copy()
    est[:, 1] = -10 * bound[1]  # Delta(2) clearly wrong
    est[:, 0] = 0.9 * bound[0]  # Delta(1) within its bound by a noise-sized amount: undecidable
    thr = np.full((K, 4), 5.0)
    thr[:, 1] = nd.rho[1]
    res = _result(estimate=est, threshold=thr, threshold_lo=-thr)
    checks = check_scenario("nonstealthy", nd, res, delta, 1.0, healthy=_result())
    assert checks["estimates_3_4_correct"]["pass"] is None
    assert checks["estimates_1_2_wrong"]["pass"] is True
    assert checks["estimates_1_2_wrong"]["decided_channels"] == ["Delta(2)"]
    # channels are named by the scheme of platoon_smo.common.channels (the second channel: z_gap)
    assert checks["undetected"]["vacuous_channels"] == [f"z_{nd.model.outputs[nd.order[1] - 1]}"] == ["z_gap"]
    assert all_pass(checks) is None
    ids = [e["id"] for e in _errata("nonstealthy", checks, "x.csv")]
    assert ids == ["sim:nonstealthy/estimates_3_4_correct/undecidable", "sim:nonstealthy/attack_est_bound_resolution"]
    # Delta(3) estimated 2 bounds off at one sample: a violated bound fails, decidable or not
    est2 = est.copy()
    est2[-1, 2] += 2 * bound[2]
    checks2 = check_scenario("nonstealthy", nd, _result(estimate=est2), delta, 1.0, healthy=_result())
    assert checks2["estimates_3_4_correct"]["pass"] is False and all_pass(checks2) is False
    assert "sim:nonstealthy/estimates_3_4_correct" in [e["id"] for e in _errata("nonstealthy", checks2, "x.csv")]
