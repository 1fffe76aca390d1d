"""CompiledLoop.run (sim_driver.c's sim_run) with detector "policy": the closed loop with the bundle's fault
policy (smo_update) on every link, next to the legacy raw step that platoon-smo simulate keeps; and the
struct interface's checks (the ctypes mirrors against the library's layout table, the named codes)."""

import ctypes

import numpy as np
import pytest

from platoon_smo.common.errors import ModelError, SignalError
from platoon_smo.designer.numeric import numeric_design
from platoon_smo.designer.params import load_params
from platoon_smo.simulation.driver import SimBuffers, SimCounters, SimInputs, SimStatus, build_driver, check_layout
from platoon_smo.simulation.loop import LoopInputs
from platoon_smo.simulation.plant import build_platoon


@pytest.fixture(scope="module")
def rig(build_root):
    P = load_params()
    loop = build_driver(numeric_design(params=P), build_root=build_root)
    return P, loop, build_platoon(P, 3)


def _inputs(K, dy=None):
    return LoopInputs(K, 1, np.zeros(K), np.zeros((K, 4)) if dy is None else dy, -1, np.zeros(K), 5, 1,
                      np.asarray(load_params().zeta_bar, float), 100)


def test_the_plant_is_the_same_and_the_policy_arms_after_its_window_and_hold(rig):
    P, loop, pl = rig
    K = 20000
    raw = loop.run(pl, _inputs(K))
    for start in ("true", "measurement"):
        res = loop.run(pl, _inputs(K), detector="policy", start=start)
        tr = res.policy
        assert np.array_equal(res.states, raw.states) and np.array_equal(res.min_gap, raw.min_gap)
        assert np.array_equal(res.y_meas, raw.y_meas)  # same noise, bit for bit
        cfg = loop.bundle_summary["default_config"]
        k_arm = 0 if start == "true" else cfg["n_window"] + cfg["n_hold"] + 1  # the trust sample has no residual
        assert tr.armed[:k_arm].sum() == 0 and tr.armed[k_arm:].all(), start
        assert tr.n_trust.tolist() == ([0, 0] if start == "true" else [1, 1]) and tr.n_unusable.tolist() == [0, 0]
        assert not res.alarm.any()


def test_an_implausible_sample_is_bridged_not_refused(rig):
    """A spike beyond the plausibility limits: the raw loop has no limits; the policy bridges the sample."""
    P, loop, pl = rig
    K = 20000
    dy = np.zeros((K, 4))
    dy[12000, 0] = 1e4  # m: beyond y_hi of the gap
    res = loop.run(pl, _inputs(K, dy), detector="policy", start="measurement")
    tr = res.policy
    assert tr.n_unusable.tolist() == [1, 0] and tr.armed[12000] == 0


def test_a_bad_detector_or_start_is_refused(rig):
    P, loop, pl = rig
    with pytest.raises(SignalError, match="start must be one of"):
        loop.run(pl, _inputs(100), detector="policy", start="warm")
    with pytest.raises(SignalError, match="start must be one of"):
        loop.run(pl, _inputs(100), start="measurement")  # the legacy step starts at a state
    with pytest.raises(SignalError, match="detector must be one of"):
        loop.run(pl, _inputs(100), detector="paper")
    assert loop.run(pl, _inputs(100)).policy is None


def test_a_mirror_that_differs_from_the_c_struct_is_caught(rig):
    """Two fields swapped (same type and size: sizeof alone would not see it), one renamed, one missing."""
    P, loop, pl = rig
    check_layout(loop.lib, "sim", {0: SimInputs, 1: SimBuffers, 2: SimCounters})  # the real mirrors agree
    f = list(SimBuffers._fields_)
    variants = {"swapped": [f[1], f[0], *f[2:]], "renamed": [("ymeas", f[0][1]), *f[1:]], "missing": f[:-1]}
    for fields in variants.values():
        bad = type("BadBuffers", (ctypes.Structure,), {"_fields_": fields})
        with pytest.raises(ModelError, match="does not mirror"):
            check_layout(loop.lib, "sim", {1: bad})


def test_a_bad_argument_returns_its_named_code(rig):
    """The C check behind the Python one: a link out of range is SIM_ERR_LINK with its message."""
    P, loop, pl = rig
    ins = SimInputs(n=3, K=10, link=5, d_car=-1, decimate=1, hold=1)
    cnt = SimCounters()
    rc = loop.lib.sim_run(ctypes.byref(ins), None, ctypes.byref(SimBuffers()), ctypes.byref(cnt))
    assert rc == SimStatus.ERR_LINK and cnt.k_fail == -1
    assert loop.lib.sim_strerror(rc) == b"the monitored link is not in 1..N-1"
