"""The fast path of the attack programs (platoon_smo.attack.sparse, HiGHS) against the reference path (cvxpy +
Clarabel) on every class: the same event samples visited, the same optima within REPORT_RTOL, the same crash
or no-crash outcome; and the exactness of its reformulation (deviations from the healthy run, states fixed)."""

import numpy as np
import pytest

from platoon_smo.attack.envelope import threshold_envelope
from platoon_smo.attack.model import CLASSES, build_model, discretise
from platoon_smo.attack.program import ProgramSpec, healthy_start, solve_class
from platoon_smo.attack.sparse import HighsPrograms, _reachable
from platoon_smo.common.errors import ParameterError
from platoon_smo.common.numbers import REPORT_RTOL
from platoon_smo.designer.numeric import numeric_design


@pytest.fixture(scope="module")
def nd():
    return numeric_design()


@pytest.fixture(scope="module")
def thr(nd):
    from platoon_smo.proofs.bounds import threshold_constants

    return threshold_envelope(threshold_constants(nd))


def _close(a, b):
    return abs(a - b) <= 1e-9 + REPORT_RTOL * max(abs(a), abs(b))


@pytest.mark.parametrize("cls", CLASSES)
def test_highs_path_gives_the_reference_optima_on_every_class(nd, thr, cls):
    # a 12 s window from 10 s: the stealthy and nonstealthy classes crash inside it (crash-speed programs),
    # the quantifiable one only at the end of the 20 s window (min-gap programs here)
    got = {s: solve_class(nd, ProgramSpec(cls, horizon=12.0, start=10.0, solver=s), thr) for s in ("highs", "clarabel")}
    fast, ref = got["highs"], got["clarabel"]
    assert [(o, k) for o, k, _, _ in fast.sweep] == [(o, k) for o, k, _, _ in ref.sweep]
    for (o, k, st_f, v_f), (_, _, st_r, v_r) in zip(fast.sweep, ref.sweep):
        assert (st_f == "infeasible") == (st_r == "infeasible"), (o, k, st_f, st_r)
        if v_r is not None:
            assert _close(v_f, v_r), (o, k, v_f, v_r)
    assert (fast.crash is None) == (ref.crash is None)
    assert fast.first_crash_k == ref.first_crash_k
    assert fast.best.k == ref.best.k and _close(fast.best.value, ref.best.value)
    assert fast.best.verification["passed"]
    assert fast.best.verification["solver_settings"]["solver"] == "highs"


def test_states_the_attack_cannot_move_are_the_leader_and_the_constant(nd):
    m = build_model(nd, "quantifiable")
    d = discretise(m, 0.1)
    frozen = {n for n, r in zip(m.state_names, _reachable(d.Ad, d.Bd)) if not r}
    assert {"p_prev", "v_prev", "a_prev", "one"} <= frozen
    assert not frozen & {"p", "v", "a", "u"}
    # frozen really means frozen: any input leaves those states on the healthy run
    rng = np.random.default_rng(0)
    W = rng.uniform(-1, 1, (30, m.nw))
    X, Xh = d.simulate(m.X0, W), d.simulate(m.X0, np.zeros_like(W))
    idx = [m.state_names.index(n) for n in frozen]
    assert np.array_equal(X[:, idx], Xh[:, idx])


def test_highs_program_matches_the_reference_at_one_sample_of_each_objective(nd, thr):
    from platoon_smo.attack.program import AttackPrograms

    spec = ProgramSpec("nonstealthy", horizon=4.0, start=6.0)
    d = discretise(build_model(nd, spec.cls), spec.dt)
    x0 = healthy_start(d, spec)
    fast, ref = HighsPrograms(d, x0, spec, thr), AttackPrograms(d, x0, spec, thr)
    for obj in ("min_gap", "crash_speed"):
        for k in (spec.N // 2, spec.N):
            a, b = fast.solve(obj, k), ref.solve(obj, k)
            assert (a is None) == (b is None)
            if a is not None:
                assert _close(a.value, b.value), (obj, k, a.value, b.value)
                assert a.verification["passed"]


def test_highs_program_rejects_an_event_sample_outside_the_window(nd, thr):
    spec = ProgramSpec("quantifiable", horizon=1.0, start=1.0)
    d = discretise(build_model(nd, spec.cls), spec.dt)
    progs = HighsPrograms(d, healthy_start(d, spec), spec, thr)
    with pytest.raises(ParameterError, match="event sample k must be in 1..10; got 11"):
        progs.solve("min_gap", 11)


def test_unknown_solver_is_refused_by_name():
    with pytest.raises(ParameterError, match="solver must be one of .*'highs'.*got 'cplex'"):
        ProgramSpec("quantifiable", solver="cplex")
