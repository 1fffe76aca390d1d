"""Realistic healthy inputs (platoon_smo.simulation.profiles): noise shapes inside the bound, the leader's hard
brake and drive cycles (exact through car 0's engine), the platoon started at the profile's speed."""

import hashlib
from pathlib import Path

import numpy as np
import pytest

from platoon_smo.common.errors import ParameterError
from platoon_smo.designer.params import load_params
from platoon_smo.simulation import profiles as pr
from platoon_smo.simulation.noise import noise_block
from platoon_smo.simulation.plant import build_platoon

ZB = np.array([0.15, 0.3, 0.03, 0.15])  # Table 1's zeta_bar
#: the sum of two rounded parts of the bound may pass it by a few ulps
ULPS = 4 * np.finfo(float).eps


@pytest.mark.parametrize("kind", pr.NOISE_SHAPES)
@pytest.mark.parametrize("channel", pr.NOISE_CHANNELS)
def test_shape_plus_uniform_stays_inside_the_bound_at_every_sample(kind, channel):
    K, dt = 200_000, 1e-3  # 200 s: the sines' periods (5-60 s) and the whole drift are covered
    for f in (0.3, 1.0):
        for seed in (0, 7):
            s, zr = pr.noise_shape(kind, channel, f, ZB, K, dt, seed)
            total = s + noise_block(seed, 0, K, 1, zr)[:, 0]
            assert np.all(np.abs(total) <= ZB * (1 + ULPS))
            shaped = np.zeros(4, bool) if kind == "uniform" else (
                np.ones(4, bool) if channel == "all" else np.arange(4) == pr.NOISE_CHANNELS.index(channel) - 1)
            assert np.all(s[:, ~shaped] == 0) and np.all(zr[~shaped] == ZB[~shaped])
            if kind in ("offset", "drift", "sine"):  # the shape reaches its share of the bound
                assert np.allclose(np.abs(s[:, shaped]).max(axis=0), f * ZB[shaped], rtol=2e-3)


def test_shapes_are_what_they_say():
    K, dt, f = 100_001, 1e-3, 0.8
    off, _ = pr.noise_shape("offset", "all", f, ZB, K, dt, 3)
    assert np.all(off == off[0]) and np.allclose(np.abs(off[0]), f * ZB)
    dr, _ = pr.noise_shape("drift", "gap", f, ZB, K, dt, 3)
    assert abs(dr[0, 0]) == pytest.approx(f * ZB[0]) and dr[-1, 0] == pytest.approx(-dr[0, 0])
    assert np.all(np.diff(np.sign(dr[-1, 0]) * dr[:, 0]) > 0)  # a monotone ramp through the whole tolerance
    sn, _ = pr.noise_shape("sine", "v", f, ZB, K, dt, 3)
    assert abs(sn[:, 2].mean()) < 0.3 * f * ZB[2]  # 100 s of a sine of period <= 60 s


def test_uniform_leaves_the_noise_as_it_was():
    dy = np.zeros((10, 4))
    zb = pr.apply_noise_shape(dy, "uniform", "all", 0.5, ZB, 1e-4, 1)
    assert np.array_equal(zb, ZB) and not dy.any()


@pytest.mark.parametrize("bad", [("pink", "all", 0.5), ("sine", "speed", 0.5), ("sine", "all", 1.5),
                                 ("sine", "all", True)])
def test_bad_shape_refused(bad):
    with pytest.raises(ParameterError, match="noise"):
        pr.check_noise_shape(*bad)


def _leader_run(profile, t_end, dt=1e-3, n=3, seed=2):
    """Car 0's states along the profile, with the numpy step of the plant (car 0 is not coupled back)."""
    P = load_params()
    pl = pr.platoon_at_speed(build_platoon(P, n, dt), pr.initial_speed(profile))
    K = int(round(t_end / dt))
    ld = pr.leader_drive(profile, pl, K, seed)
    s = pl.s0[0].copy()
    out = np.zeros((K + 1, 4))
    out[0] = s
    Ad, Bd = pl.Ad[0], pl.Bd[0]
    for k in range(K):  # 4-state recursion (fast enough at dt = 1 ms)
        s = Ad @ s + Bd[:, 3] * ld.d[k]
        out[k + 1] = s
    return pl, ld, out, np.arange(K + 1) * dt


def test_hard_brake_reaches_the_asked_deceleration_for_the_asked_time():
    for seed in (0, 1, 2):
        b = pr.brake_parameters(seed)
        assert pr.BRAKE_DECEL[0] <= b["decel"] <= pr.BRAKE_DECEL[1] and pr.BRAKE_HOLD_S[0] <= b["hold"] <= pr.BRAKE_HOLD_S[1]
        pl, ld, s, t = _leader_run("hard_brake", 20.0, seed=seed)
        a = s[:, 2]
        assert np.allclose(a, ld.a_ref, atol=1e-9)  # exact at every sample (ZOH inversion)
        full = np.abs(a + b["decel"]) < 1e-6
        assert (t[full][-1] - t[full][0]) == pytest.approx(b["hold"], abs=2e-3)
        assert a.min() == pytest.approx(-b["decel"], abs=1e-9)
        assert np.max(np.abs(np.diff(a))) / pl.dt <= b["jerk"] * (1 + 1e-6)  # ramps at jerk J
        assert s[0, 1] == pr.CRUISE_SPEED and s[:, 1].min() > 3.0  # from cruise; never stops
        assert np.allclose(a[t > b["t_b"] + b["hold"] + 2 * b["decel"] / b["jerk"] + 0.01], 0.0, atol=1e-9)


@pytest.mark.parametrize("profile", ["city", "highway"])
def test_cycle_follows_the_vendored_table_with_stops(profile):
    lo, hi = pr.CYCLES[profile]
    pl, ld, s, t = _leader_run(profile, 300.0)
    tt, vv = pr.wltc_table()
    sec = np.arange(0, 301)
    v_at = s[(sec / pl.dt).round().astype(int), 1]
    assert np.max(np.abs(v_at - vv[lo + sec])) < 1e-3  # m/s: the table's speeds at its own seconds
    assert s[:, 1].min() > -1e-6 and v_at[0] == 0.0  # never reversing
    stops = np.diff((pr.cycle_speed(profile, np.arange(hi - lo + 1.0)) < 1e-9).astype(int)) == 1
    assert np.count_nonzero(stops) >= {"city": 6, "highway": 2}[profile]  # the cycle's stops (and its end)
    assert s[0, 1] == 0.0 and np.all(np.abs(s[:, 2]) < 2.0)  # from a standstill; |a| bounded, continuous


def test_the_platoon_starts_at_equilibrium():
    P = load_params()
    pl = pr.platoon_at_speed(build_platoon(P, 4, 1e-3), 10.0)
    y = pl.measure(pl.s0)
    e, de = pl.controller_inputs(y)
    assert np.allclose(e, 0) and np.allclose(de, 0) and np.all(y[:, 0] == pytest.approx(P.r + P.h_ref * 10.0))
    still = pr.platoon_at_speed(pl, 0.0)
    assert np.allclose(still.measure(still.s0)[:, 0], P.r)


def test_eta_tilde_stays_within_its_bound():
    """|eta~| = |r_tau - 1| |u_0 - a_0| <= eta_tilde_bar (ass:bound) for every profile over r_tau's bounds."""
    P = load_params()
    worst = max(abs(b - 1) for b in P.r_tau_bounds)
    for profile in ("hard_brake", "city", "highway"):
        for r in P.r_tau_bounds:
            import dataclasses

            W = dataclasses.replace(P, r_tau=r, tau_prev=P.r_tau * P.tau_prev / r)
            pl = build_platoon(W, 2, 1e-3)
            ld = pr.leader_drive(profile, pl, 200_000, 0)
            assert worst * np.max(np.abs(ld.d - ld.a_ref[:-1])) <= P.eta_tilde_bar


def test_bad_profiles_refused():
    with pytest.raises(ParameterError, match="one of"):
        pr.check_leader_profile("autobahn")
    with pytest.raises(ParameterError, match="at least 15"):
        pr.check_leader_profile("hard_brake", 10.0)
    with pytest.raises(ParameterError, match="amplitude"):
        pr.check_leader_profile("city", 100.0, 0.5)


def test_vendored_table_is_the_gtr15_class3b_trace():
    t, v = pr.wltc_table()
    assert t.tolist() == list(range(1801)) and (v * 3.6).sum() == pytest.approx(83758.6, abs=1e-6)
    assert v.max() * 3.6 == pytest.approx(131.3)
    text = Path(pr.__file__).with_name("data").joinpath("wltc_class3b.csv").read_bytes()
    assert hashlib.sha256(text).hexdigest() == "e683a566a11bed34c2538e237bee218f428e8ee7b5cd07a688e7f030b9821ede"
