"""Sensor rates (sample-and-hold per measurement) and seeded V2V packet loss in the closed loops.

The held values are compared bit for bit (the same double operations at the refresh sample); the compiled
loop against the numpy loop with the tolerance of tests/simulation/test_simulation.py (atol 1e-9 in m, m/s).
The measured loss rate is checked against a binomial tolerance: 5 standard deviations of the count.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from numpy.testing import assert_allclose

from platoon_smo.common.errors import ParameterError, SignalError
from platoon_smo.designer.numeric import numeric_design
from platoon_smo.simulation.driver import build_driver
from platoon_smo.simulation.loop import LoopInputs, ReferenceLinkObserver, run_numpy
from platoon_smo.simulation.noise import loss_draws, noise_block
from platoon_smo.simulation.plant import build_platoon
from platoon_smo.simulation.rates import SensorRates, hold_samples

needs_cc = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
ZB = np.array([0.15, 0.3, 0.03, 0.15])
HOLDS = dict(n_hold_y=(5, 5, 2, 2), n_hold_u=10, loss=0.2)


@pytest.fixture(scope="module")
def nd(params):
    return numeric_design(params=params)


@pytest.fixture(scope="module")
def loop(nd, build_root):
    return build_driver(nd, build_root=build_root)


def _inputs(K, link=1, seed=4, **kw):
    t = np.arange(K) * 1e-4
    dy = np.zeros((K, 4))
    dy[:, 0] = np.where(t > 0.1, 0.3, 0.0)
    return LoopInputs(K, link, np.where(t > 0.05, 0.7, 0.0), dy, 0, 0.3 * np.sin(5 * t), seed, 1, ZB, 50, **kw)


def _true_y(pl, pair):
    s = pair
    return np.column_stack([s[:, 0, 0] - s[:, 1, 0] - pl.L, s[:, 0, 1] - s[:, 1, 1], s[:, 1, 1], s[:, 1, 2]])


@needs_cc
def test_held_channel_is_its_refresh_sample_until_the_next(params, loop):
    pl = build_platoon(params, 3)
    K = 2000
    inp = _inputs(K, link=2, **HOLDS)
    r = loop.run(pl, inp)
    fresh = _true_y(pl, r.pair) + noise_block(4, 0, K, 2, ZB)[:, 1] + inp.delta_y
    k = np.arange(K)
    for c, n in enumerate(HOLDS["n_hold_y"]):
        src = k - k % n  # the refresh sample every sample holds
        assert np.array_equal(r.y_meas[:, c], fresh[src, c]), c
    # u_recv: the last message received (held through a loss), constant between messages
    u_true = r.pair[:, 0, 3] + inp.delta_u
    m = k // 10
    lost = np.zeros(m[-1] + 1, bool)
    lost[1:] = loss_draws(4, 1, m[-1] + 1, 2)[:, 1] < 0.2
    last = np.maximum.accumulate(np.where(~lost, np.arange(lost.size), 0))  # last message not lost
    assert np.array_equal(r.u_recv, u_true[10 * last[m]])
    assert r.extra["n_lost"][1] == np.count_nonzero(lost)


@needs_cc
def test_all_holds_one_is_the_loop_without_rates(params, loop):
    pl = build_platoon(params, 3)
    a = loop.run(pl, _inputs(1500, link=2))
    b = loop.run(pl, _inputs(1500, link=2, n_hold_y=(1, 1, 1, 1), n_hold_u=1, loss=0.0))
    for f in ("y_meas", "u_recv", "nu_fil", "states", "pair", "alarm"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f


@needs_cc
@pytest.mark.parametrize("n, link", [(2, 1), (3, 2)])
def test_compiled_loop_with_rates_matches_numpy_loop(params, nd, loop, n, link):
    pl = build_platoon(params, n)
    inp = _inputs(3000, link, **HOLDS)
    rc = loop.run(pl, inp)
    rn = run_numpy(pl, inp, ReferenceLinkObserver.factory(nd, pl))
    for f in ("y_meas", "u_recv", "gap", "pair", "states", "nu_fil", "threshold", "estimate"):
        assert_allclose(getattr(rc, f), getattr(rn, f), rtol=0, atol=1e-9, err_msg=f)
    assert np.array_equal(rc.alarm, rn.alarm)
    assert np.array_equal(rc.extra["n_lost"], rn.extra["n_lost"])


@needs_cc
def test_loss_is_seeded_and_at_its_rate(params, loop):
    pl = build_platoon(params, 4)
    K, loss = 20000, 0.2
    r1 = loop.run(pl, _inputs(K, seed=9, n_hold_u=10, loss=loss))
    r2 = loop.run(pl, _inputs(K, seed=9, n_hold_u=10, loss=loss))
    r3 = loop.run(pl, _inputs(K, seed=10, n_hold_u=10, loss=loss))
    assert np.array_equal(r1.extra["n_lost"], r2.extra["n_lost"]) and np.array_equal(r1.u_recv, r2.u_recv)
    assert not np.array_equal(r1.u_recv, r3.u_recv)
    n_msg = 3 * ((K - 1) // 10)  # 3 links; message 0 is never lost
    lost = int(r1.extra["n_lost"].sum())
    assert abs(lost - loss * n_msg) <= 5 * np.sqrt(n_msg * loss * (1 - loss)), (lost, n_msg)


@needs_cc
def test_nan_mode_reaches_the_observer_not_the_controller(params, loop):
    pl = build_platoon(params, 3)
    K = 6000
    held = loop.run(pl, _inputs(K, link=2, **HOLDS), detector="policy")
    nan = loop.run(pl, _inputs(K, link=2, lost="nan", **HOLDS), detector="policy")
    for f in ("pair", "states", "gap", "y_meas"):  # the plant (and so the controller's inputs) is the same
        assert np.array_equal(getattr(held, f), getattr(nan, f)), f
    gone = np.isnan(nan.u_recv)
    assert gone.any() and not np.isnan(held.u_recv).any()
    assert np.array_equal(nan.u_recv[~gone], held.u_recv[~gone])
    assert np.count_nonzero(gone) == 10 * nan.extra["n_lost"][1]  # each lost message: its 10 samples
    # the policy predicts a lost u_prev by the last message (cfg.n_bridge): nothing unusable, the same verdicts
    assert nan.policy.n_unusable[1] == 0 and np.array_equal(nan.alarm, held.alarm)
    assert np.array_equal(nan.policy.armed, held.policy.armed)


@needs_cc
def test_nan_mode_needs_the_policy(params, loop):
    with pytest.raises(SignalError, match="policy"):
        loop.run(build_platoon(params, 2), _inputs(100, lost="nan", loss=0.5))


@pytest.mark.parametrize("kw, match", [
    (dict(n_hold_y=(1, 0, 1, 1)), "n_hold_y"), (dict(n_hold_u=0), "n_hold_u"), (dict(loss=1.5), "loss"),
    (dict(lost="drop"), "lost")])
def test_loop_inputs_refuse_bad_rates(kw, match):
    with pytest.raises(SignalError, match=match):
        _inputs(10, **kw).validate(2)


def test_rates_to_holds_and_refusals():
    assert SensorRates(25.0, 100.0, 10.0, 0.1).holds(1e-4) == {
        "n_hold_y": (400, 400, 100, 100), "n_hold_u": 1000, "loss": 0.1, "lost": "hold"}
    assert SensorRates().holds(1e-4)["n_hold_y"] == (1, 1, 1, 1) and SensorRates().default
    for hz, match in ((30.0, "not an integer number of samples"), (2e4, "faster than"), (0.5, "at least"),
                      (float("nan"), "finite")):
        with pytest.raises(ParameterError, match=match):
            hold_samples("radar_hz", hz, 1e-4)
    with pytest.raises(ParameterError, match="v2v_loss"):
        SensorRates(v2v_loss=1.0).check()


# ---- the fault driver ----------------------------------------------------------------------------

@needs_cc
def test_fault_rig_takes_the_rates(nd, build_root):
    from platoon_smo.simulation.faults import Case, build_rig

    rig = build_rig(nd, build_root=build_root)
    case = Case("healthy", "healthy")
    base, tr0 = rig.run(case, "policy", 1, 12.0, trace_every=100)
    assert "lost_messages" not in base.extra
    rig.rates = SensorRates(20.0, 100.0, 10.0, 0.3, "hold")
    held, tr1 = rig.run(case, "policy", 1, 12.0, trace_every=100)
    again, _ = rig.run(case, "policy", 1, 12.0)
    assert held.extra["lost_messages"] == again.extra["lost_messages"] > 0
    n_msg = 12 * 10 - 1
    assert abs(held.extra["lost_messages"] - 0.3 * n_msg) <= 5 * np.sqrt(n_msg * 0.3 * 0.7)
    assert not np.array_equal(tr0, tr1)
    rig.rates = SensorRates(20.0, 100.0, 10.0, 0.3, "nan")
    nan, tr2 = rig.run(case, "policy", 1, 12.0, trace_every=100)
    # a lost message within the bridge (0.5 s) is predicted by the last one: the policy sees what the hold gives
    assert nan.unusable == held.unusable and nan.latched == held.latched and nan.alarm_samples == held.alarm_samples
    assert np.array_equal(tr1[:, 19], tr2[:, 19])  # the gap: the plant does not see the detector's NaN


def test_faults_cli_refuses_a_rate_off_the_sample_grid(tmp_path, capsys):
    from platoon_smo.cli import main

    out = tmp_path / "out"
    assert main(["faults", "--radar-hz", "30", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "--radar-hz = 30 Hz is not an integer number of samples" in err and len(err.splitlines()) == 1
    assert not out.exists()


@needs_cc
def test_fault_rig_takes_a_leader_profile_and_a_noise_shape(nd, build_root):
    """faults --leader-profile / --noise-shape: the default leaves the recording bit for bit; a hard brake moves the
    plant (the gap record of the trace); a noise offset inside the bound raises no alarm."""
    from platoon_smo.simulation.faults import FAULT_PROFILE_DEFAULTS, Case, build_rig

    rig = build_rig(nd, build_root=build_root)
    case = Case("healthy", "healthy")
    base, tr0 = rig.run(case, "policy", 1, 12.0, trace_every=100)
    rig.profile = dict(FAULT_PROFILE_DEFAULTS)
    again, tr1 = rig.run(case, "policy", 1, 12.0, trace_every=100)
    assert np.array_equal(tr0, tr1) and base == again
    rig.profile = dict(FAULT_PROFILE_DEFAULTS, leader_profile="hard_brake")
    _, tr2 = rig.run(case, "policy", 1, 20.0, trace_every=100)
    assert not np.allclose(tr2[:120, 19], tr0[:120, 19])
    rig.profile = dict(FAULT_PROFILE_DEFAULTS, noise_shape="offset", noise_channel="gap", noise_shape_fraction=0.8)
    shaped, tr3 = rig.run(case, "policy", 1, 12.0, trace_every=100)
    # the shape is on the sensor: the controller reads it too, so the gap follows a biased measurement (0.8 of
    # zeta_bar = 0.12 m at most) and the detector stays silent
    assert not np.array_equal(tr3, tr0) and np.max(np.abs(tr3[:, 19] - tr0[:, 19])) < 0.5
    assert not shaped.latched and shaped.alarm_samples == 0


def test_faults_cli_takes_the_profile_knobs(tmp_path, capsys):
    from platoon_smo.cli import main

    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:  # an argparse refusal: exit 2, one line naming the option
        main(["faults", "--noise-fraction", "1.5", "--out", str(out)])
    assert exc.value.code == 2 and "--noise-fraction must be a finite number in [0, 1]" in capsys.readouterr().err
    assert not out.exists()
    assert main(["faults", "--cases", "healthy", "--seeds", "1", "--healthy", "0", "--t-end", "12", "--no-figures",
                 "--leader-profile", "hard_brake", "--noise-shape", "drift", "--out", str(out)]) == 0
    doc = json.loads((out / "faults.json").read_text())
    assert doc["profile"]["leader_profile"] == "hard_brake" and doc["profile"]["noise_shape"] == "drift"
