"""CompiledLoop.run_policy (sim_driver.c's sim_run_policy): the closed loop with the bundle's fault policy
(smo_update) on every link, next to the raw CompiledLoop.run that platoon-smo simulate keeps."""

import numpy as np
import pytest

from platoon_smo.common.errors import SignalError
from platoon_smo.designer.numeric import numeric_design
from platoon_smo.designer.params import load_params
from platoon_smo.simulation.driver import build_driver
from platoon_smo.simulation.loop import LoopInputs
from platoon_smo.simulation.plant import build_platoon


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    P = load_params()
    loop = build_driver(numeric_design(params=P), build_root=tmp_path_factory.mktemp("policy_build"))
    return P, loop, build_platoon(P, 3)


def _inputs(K, dy=None):
    return LoopInputs(K, 1, np.zeros(K), np.zeros((K, 4)) if dy is None else dy, -1, np.zeros(K), 5, 1,
                      np.asarray(load_params().zeta_bar, float), 100)


def test_the_plant_is_the_same_and_the_policy_arms_after_its_window_and_hold(rig):
    P, loop, pl = rig
    K = 20000
    raw = loop.run(pl, _inputs(K))
    for start in ("true", "measurement"):
        res, tr = loop.run_policy(pl, _inputs(K), start=start)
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
    res, tr = loop.run_policy(pl, _inputs(K, dy), start="measurement")
    assert tr.n_unusable.tolist() == [1, 0] and tr.armed[12000] == 0


def test_a_bad_start_is_refused(rig):
    P, loop, pl = rig
    with pytest.raises(SignalError, match="start must be one of"):
        loop.run_policy(pl, _inputs(100), start="warm")
