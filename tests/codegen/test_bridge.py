"""Lost-message bridging: a non-finite u_{i-1} is predicted by the last finite one for cfg.n_bridge samples.

Drives come from the simulation's compiled closed loop (link 1, noise at Table 1's bounds), replayed through a
residual bundle's ``smo_update`` by the binding.  V2V at 10 Hz: a message every 1000 samples of dt = 1e-4 s,
passed either as NaN between messages ("nan") or as the held value ("hold").
"""

from __future__ import annotations

import ctypes
import shutil

import numpy as np
import pytest

from platoon_smo.codegen.binding import EVENTS, Observer
from platoon_smo.codegen.bundle import bridge_samples, write_bundle
from platoon_smo.designer.numeric import numeric_design
from platoon_smo.designer.params import load_params

pytestmark = pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None, reason="needs make and cc")

MSG = 1000  # samples between 10 Hz messages
ONSET = 5.0


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    from platoon_smo.simulation.driver import build_driver
    from platoon_smo.simulation.plant import build_platoon

    params = load_params()
    nd = numeric_design(params=params)
    d = tmp_path_factory.mktemp("bridge") / "smo_bundle"
    summary = write_bundle(nd, d, residuals=True, example=False)
    return {"params": params, "nd": nd, "dir": d, "summary": summary, "loop": build_driver(nd),
            "platoon": build_platoon(params)}


def _record(rig, T, attack=0.0, leader=None):
    """(u_a, y~) of a closed-loop run of T s: leader input d(t) on car 0, u_{i-1} attack from ONSET."""
    from platoon_smo.simulation.loop import LoopInputs, measurement_zeta_bar

    params = rig["params"]
    K = int(round(T / params.dt))
    du = np.zeros(K)
    du[int(round(ONSET / params.dt)):] = attack
    t = np.arange(K) * params.dt
    d = np.sin(2 * np.pi * t / 20.0) if leader is None else leader(t)
    inp = LoopInputs(K, 1, du, np.zeros((K, 4)), 0, d, 1, 1, measurement_zeta_bar(rig["nd"], params.zeta_bar))
    res = rig["loop"].run(rig["platoon"], inp)
    return np.stack([res.u_recv, res.pair[:, 1, 3]], axis=1), np.array(res.y_meas)


def _v2v(u, loss, seed, period=MSG):
    """(hold, nan, got) inputs: u_{i-1} sent every ``period`` samples, each message lost with probability ``loss``."""
    from platoon_smo.simulation.rates import v2v_inputs

    return v2v_inputs(u, loss, np.random.default_rng(seed), period)


def _run(rig, U, Y, **cfg):
    obs = Observer(rig["dir"])
    obs.init(y_meas=Y[0], **cfg)
    return obs.run_update(U, Y)


def _longest_nan_run(x):
    best = cur = 0
    for v in np.isnan(x):
        cur = cur + 1 if v else 0
        best = max(best, cur)
    return best


@pytest.mark.parametrize("attack", [0.0, 2.0])
@pytest.mark.parametrize("loss,seed", [(0.0, 1), (0.1, 1), (0.3, 3)])
def test_nan_and_hold_give_bit_identical_outputs(rig, attack, loss, seed):
    u, y = _record(rig, 12.0, attack)
    hold, nan, _ = _v2v(u, loss, seed)
    assert _longest_nan_run(nan[:, 0]) <= bridge_samples(rig["params"].dt)  # the contract: gaps within the bridge
    a, b = _run(rig, hold, y), _run(rig, nan, y)
    for f in a:
        if f == "events":
            assert np.array_equal(a[f] & ~EVENTS["bridged"], b[f] & ~EVENTS["bridged"])
        else:
            assert np.array_equal(a[f], b[f], equal_nan=True), f
    assert not (a["events"] & EVENTS["bridged"]).any()
    assert ((b["events"] & EVENTS["bridged"]) != 0).sum() == np.isnan(nan[1:, 0]).sum()
    assert not (b["events"] & EVENTS["unusable"]).any()


def test_a_nan_every_half_second_no_longer_blinds_the_detector(rig):
    u, y = _record(rig, 8.0, 2.0)
    U = u.copy()
    U[2500::5000, 0] = np.nan
    k_on = int(round(ONSET / rig["params"].dt))
    old, new = _run(rig, U, y, n_bridge=0), _run(rig, U, y)
    # before: every NaN is an unusable sample, a trust point (0.65 s hold): the SMO and the residuals never arm
    assert (old["phase"] != 0).all() and (old["alarm"][k_on:] == 0).all()
    assert (old["events"] & EVENTS["unusable"]).sum() == np.isnan(U[:, 0]).sum()
    # now: bridged, armed as without the NaNs, and the +2 m/s^2 attack raises the u_prev residual's alarm
    clean = _run(rig, u, y)
    assert np.array_equal(new["phase"], clean["phase"]) and np.array_equal(new["residual_armed"], clean["residual_armed"])
    assert not (new["events"] & EVENTS["unusable"]).any()
    assert (new["alarm"][:k_on] == 0).all()
    bit = 1 << 16  # residual 0: u_prev
    hit = np.flatnonzero(new["alarm_mask"][k_on:] & bit)
    assert hit.size and hit[0] * rig["params"].dt < 1.0


def test_a_gap_longer_than_the_bridge_ends_in_the_old_handling(rig):
    u, y = _record(rig, 3.0)
    nb = bridge_samples(rig["params"].dt)
    k0 = 10000
    U = u.copy()
    U[k0:k0 + nb + 10, 0] = np.nan
    out, old = _run(rig, U, y), _run(rig, U, y, n_bridge=0)
    ev = out["events"]
    assert (ev[k0:k0 + nb] & EVENTS["bridged"]).all() and not (ev[k0:k0 + nb] & EVENTS["unusable"]).any()
    assert (ev[k0 + nb:k0 + nb + 10] & EVENTS["unusable"]).all()
    # past the bridge the gap is handled as before (coast / trust point at its end), in the same phases
    assert (ev[k0 + nb + 10:] & EVENTS["trust_point"]).any() == (old["events"][k0 + 10:] & EVENTS["trust_point"]).any()
    assert out["phase"][k0 + nb + 10] != 0


def _triangle(slope, amp):
    """A leader input of jerk +-slope between -amp and +amp [m/s^2]."""
    period = 4 * amp / slope
    return lambda t: amp * (4 * np.abs((t / period) % 1.0 - 0.5) - 1.0)


def test_the_threshold_takes_the_age_and_covers_a_held_input_of_high_jerk(rig):
    """u_{i-1} of jerk 0.9 J held for T_bridge: healthy with the age term (cfg.n_age = T_bridge), alarms without it
    (n_age = 0, the default: every u_{i-1} taken as fresh, a held stream outside the bound)."""
    J = rig["summary"]["residuals"]["jump"][0] / rig["params"].dt
    nb = bridge_samples(rig["params"].dt)
    u, y = _record(rig, 6.0, leader=_triangle(0.9 * J, 2.0))
    hold, nan, _ = _v2v(u, 0.0, 1, period=nb)
    # the bound itself: the applied u_{i-1} is within J dt (1 + age) of the held value
    age = np.arange(len(u)) % nb
    assert (np.abs(u[:, 0] - hold[:, 0]) <= J * rig["params"].dt * (1 + age)).all()
    fresh, held, nan_out = _run(rig, u, y, n_age=nb), _run(rig, hold, y, n_age=nb), _run(rig, nan, y, n_age=nb)
    assert np.array_equal(held["alarm_mask"], nan_out["alarm_mask"])
    armed = (fresh["residual_armed"] & held["residual_armed"] & 1) != 0
    assert armed.any()
    # the u_prev residual's threshold grows with the age (and is the same threshold for fresh samples otherwise)
    assert (held["residual_threshold"][armed, 0] > fresh["residual_threshold"][armed, 0] + 1.0).all()
    assert not (held["alarm_mask"] >> 16).any() and not (fresh["alarm_mask"] >> 16).any()
    mutant = _run(rig, hold, y)  # the default n_age = 0: a held value never ages, the threshold J dt
    assert (mutant["alarm_mask"] >> 16).any()
    assert np.array_equal(mutant["alarm_mask"], _run(rig, nan, y)["alarm_mask"])  # NaN and hold still agree


def test_config_checkpoint_and_set_internal_cover_the_bridge(rig):
    obs = Observer(rig["dir"])
    nb = bridge_samples(rig["params"].dt)
    assert obs.default_config()["n_bridge"] == nb
    assert obs.default_config()["n_age"] == 0
    for bad in (-1, bridge_samples(rig["params"].dt, 1.0) + 1):
        for key in ("n_bridge", "n_age"):
            with pytest.raises(Exception):
                obs.init(y_meas=np.zeros(4) + 1.0, **{key: bad})
    u, y = _record(rig, 1.0)
    hold, nan, _ = _v2v(u, 0.2, 2)
    obs.init(y_meas=y[0], n_age=nb)
    obs.run_update(nan[:7550], y[:7550])
    st = obs.state()
    assert 0 < st.u_age <= nb and st.u_lost > 0 and np.isfinite(st.u_prev_ref) and st.res.age_max > 0
    ck = obs.save()
    other = Observer(rig["dir"])
    other.init(y_meas=y[0])
    other.restore(ck)
    # restored: the last message is of unknown age (no prediction), the counts restart
    rs = other.state()
    assert np.isnan(rs.u_prev_ref) and rs.u_age == 0 and rs.u_lost == 0
    out = other.update([np.nan, u[7550, 1]], y[7550])
    assert out["events"] & EVENTS["unusable"] and not out["events"] & EVENTS["bridged"]
    # a corrupt count is refused by the checkpoint's validation
    for field, value in (("u_age", nb + 1), ("u_lost", nb + 2), ("u_prev_ref", np.inf)):
        bad = Observer(rig["dir"])
        bad.init(y_meas=y[0], n_age=nb)
        bad.run_update(nan[:100], y[:100])
        st = bad.state()
        setattr(st, field, value)
        ctypes.memmove(bad._state, ctypes.addressof(st), ctypes.sizeof(st))  # the live state, corrupted
        with pytest.raises(Exception):
            bad.save()
    # set_internal to a smaller counter keeps the state valid (the ages are bounded by n_bridge, not by k)
    s, ev = obs.get_internal()
    ev = ev.copy()
    ev[0] = 3.0
    ev[5:9] = np.minimum(ev[5:9], 3.0)  # the channels' event starts within [0, k]
    obs.set_internal(s, ev)
    obs.save()
