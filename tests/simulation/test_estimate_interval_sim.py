"""Evidence for platoon_smo.proofs.estimate_interval with the generated C (CompiledLoop.run, detector "policy",
observer at the true state, no attack): |Delta_hat - Delta| stays inside the certified all-time intervals under a
constant noise bias at the bound and under uniform noise; the gap estimate grows at the stated rate; and the
intervals are not loose by a factor 2 (a bias at the bound exceeds half of them)."""

import numpy as np
import pytest

from platoon_smo.codegen.bundle import estimate_interval
from platoon_smo.designer.numeric import numeric_design
from platoon_smo.designer.params import load_params
from platoon_smo.simulation.driver import build_driver
from platoon_smo.simulation.loop import LoopInputs
from platoon_smo.simulation.plant import build_platoon

NAMES = ("u_prev", "gap", "v", "a")  # Delta order; measurements (gap, rel_speed, v, a)


@pytest.fixture(scope="module")
def rig(build_root):
    P = load_params()
    nd = numeric_design(params=P)
    loop = build_driver(nd, build_root=build_root)
    return P, loop, build_platoon(P, 2), estimate_interval(nd, P.dt)["components"]


def _run(rig, t_end, bias, noise=False, seed=5):
    P, loop, pl, _ = rig
    K = int(round(t_end / P.dt))
    zb = np.asarray(P.zeta_bar, float)
    inp = LoopInputs(K, 1, np.zeros(K), np.tile(np.asarray(bias, float), (K, 1)), -1, np.zeros(K), seed, 1,
                     zb if noise else np.zeros(4), 1000)
    return loop.run(pl, inp, detector="policy", start="true").estimate, np.arange(K) * P.dt


def _inside(est, t, comps):
    """Every all-time component inside its bound, and the gap inside c0 + c1 t, at every sample."""
    for k, name in enumerate(NAMES):
        c = comps[name]
        lim = c["bound_total"] if c["kind"] == "all time" else c["c0_total"] + c["c1_per_s"] * t
        assert np.all(np.abs(est[:, k]) <= lim), (name, float(np.max(np.abs(est[:, k]) - lim)))


@pytest.mark.parametrize("sign", [1, -1])
def test_a_constant_bias_at_the_bound_stays_inside_and_the_gap_grows_at_c1(rig, sign):
    P, _, _, comps = rig
    est, t = _run(rig, 60.0, sign * np.asarray(P.zeta_bar, float))
    _inside(est, t, comps)
    # the gap estimate, in its sliding mode, grows by c1 = zeta_bar(rel_speed) per second (t in [5 s, 7 s])...
    i5, i7 = int(5 / P.dt), int(7 / P.dt)
    slope = (est[i7, 1] - est[i5, 1]) / 2
    assert abs(abs(slope) - comps["gap"]["c1_per_s"]) <= 0.01 * comps["gap"]["c1_per_s"]
    # ...until z_gap leaves its sliding mode at |G^+| rho = rho_gap / 5 (nu_fil is a low-pass of -rho sgn e_y)
    assert abs(est[-1, 1]) == pytest.approx(P.rho[0] / 5, rel=1e-6)
    # not loose by a factor 2: the constant biases reach (almost) the whole v and a intervals
    for k in (2, 3):
        assert np.max(np.abs(est[int(20 / P.dt):, k])) > comps[NAMES[k]]["bound_total"] / 2


def test_uniform_noise_stays_inside(rig):
    est, t = _run(rig, 60.0, np.zeros(4), noise=True)
    _inside(est, t, rig[3])


def test_the_test_can_fail_a_halved_bound_is_exceeded(rig):
    """With the bounds halved the bias run fails the same check (v and a at their bound, gap above c0/2 + c1/2 t)."""
    P, _, _, comps = rig
    half = {n: {**c, "bound_total": c["bound_total"] / 2 if c["kind"] == "all time" else "inf",
                "c0_total": c["c0_total"] / 2, "c1_per_s": c["c1_per_s"] / 2} for n, c in comps.items()}
    est, t = _run(rig, 20.0, np.asarray(P.zeta_bar, float))
    with pytest.raises(AssertionError):
        _inside(est, t, half)
    for k in (1, 2, 3):  # each of gap, v, a alone exceeds its halved interval
        c = half[NAMES[k]]
        lim = c["bound_total"] if c["kind"] == "all time" else c["c0_total"] + c["c1_per_s"] * t
        assert np.any(np.abs(est[:, k]) > lim), NAMES[k]


def test_u_prev_rel_speed_part_is_reached_by_a_flipping_bias(rig):
    """u_prev's zeta part is 2 zeta_bar(rel_speed) (direct + L1): a bias flipping sign every 10 s reaches > 3/4 of it.
    (Its eta~ part, 1.0, is not simulable as noise: the simulator has no model uncertainty, and eta~ enters as a
    Delta u attack would, E1 = -F1 on that column.)"""
    P, loop, pl, comps = rig
    K = int(round(40.0 / P.dt))
    zr = P.zeta_bar[1]
    dy = np.zeros((K, 4))
    dy[:, 1] = zr * np.where((np.arange(K) * P.dt // 10) % 2 == 0, -1.0, 1.0)
    inp = LoopInputs(K, 1, np.zeros(K), dy, -1, np.zeros(K), 5, 1, np.zeros(4), 1000)
    est = loop.run(pl, inp, detector="policy", start="true").estimate
    peak = float(np.max(np.abs(est[int(5 / P.dt):, 0])))
    assert 0.75 * 2 * zr < peak <= comps["u_prev"]["bound_total"]


@pytest.mark.slow
def test_a_600_s_drive_stays_inside(rig):
    P = rig[0]
    for bias, noise in ((np.asarray(P.zeta_bar, float), False), (np.zeros(4), True)):
        est, t = _run(rig, 600.0, bias, noise=noise)
        _inside(est, t, rig[3])


def test_the_bundle_records_the_interval(rig):
    """design.json carries estimate_interval (what this file checks against), the README says what it means."""
    s = rig[1].bundle_summary["estimate_interval"]
    assert s["alarm_certified"] == ["u_prev", "a"] and s["components"]["gap"]["kind"] == "grows linearly"
    readme = (rig[1].path.parent / "bundle" / "README.md")
    if readme.is_file():
        assert "Delta_hat for `gap` has no all-time interval" in readme.read_text()
