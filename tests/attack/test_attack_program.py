"""Tests of platoon_smo.attack.program: the cvxpy/Clarabel programs against an independent condensed LP
solved by scipy.optimize.linprog (HiGHS), and every error path."""

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.optimize import linprog

import platoon_smo.attack.program as prog
from platoon_smo.attack.envelope import threshold_envelope
from platoon_smo.attack.model import build_model, discretise
from platoon_smo.attack.program import AttackPrograms, ProgramSpec, attack_bounds, healthy_start, solve_class
from platoon_smo.common.errors import ParameterError, SolverFailed
from platoon_smo.designer.numeric import numeric_design


@pytest.fixture(scope="module")
def nd():
    return numeric_design()


@pytest.fixture(scope="module")
def thr(nd):
    from platoon_smo.proofs.bounds import threshold_constants

    return threshold_envelope(threshold_constants(nd))


def _condensed_lp(nd, spec, thr, k, objective):
    """The same program, written independently in condensed form (states eliminated) for linprog."""
    m = build_model(nd, spec.cls)
    d = discretise(m, spec.dt)
    x0 = healthy_start(d, spec)
    N, nx, nw = spec.N, m.nx, m.nw
    # X_j = Phi_j x0 + Gam_j w,  w = [w_0; ...; w_{N-1}]
    Phi = [np.eye(nx)]
    Gam = [np.zeros((nx, N * nw))]
    for j in range(N):
        Phi.append(d.Ad @ Phi[-1])
        G = d.Ad @ Gam[-1]
        G[:, j * nw:(j + 1) * nw] += d.Bd
        Gam.append(G)
    Sel = lambda j: np.eye(N * nw)[j * nw:(j + 1) * nw]  # noqa: E731
    A_ub, b_ub = [], []

    def box(C, D, j_state, j_in, bound):  # |C X_js + D w_ji| <= bound
        Mx = C @ Gam[j_state] + D @ Sel(j_in)
        c0 = C @ Phi[j_state] @ x0
        A_ub.extend([Mx, -Mx])
        b_ub.extend([bound - c0, bound + c0])

    bars = attack_bounds(nd)
    slide = spec.slide_fraction * nd.rho
    t_used = spec.threshold_fraction * thr
    Ca, Da = m.outputs["attack"]
    Ce, De = m.outputs["nu_eq"]
    Cn = m.outputs["nu_fil"][0]
    for j in range(N):
        box(Ca, Da, j, j, bars)
        box(Ca, Da, j + 1, j, bars)
        if j < k:
            box(Ce, De, j, j, slide)
            box(Ce, De, j + 1, j, slide)
    for j in range(k + 1):
        box(Cn, np.zeros((nd.p, nw)), j, 0, t_used)
    cg = m.outputs["gap"][0][0]
    cr = m.outputs["rel_speed"][0][0]
    if objective == "min_gap":
        c, c0 = cg @ Gam[k], cg @ Phi[k] @ x0
    else:
        c, c0 = cr @ Gam[k], cr @ Phi[k] @ x0
        kw = k - int(round(spec.clearance_window / spec.dt))
        for j in range(k):
            lb = spec.clearance if j < kw else 0.0
            A_ub.append(-(cg @ Gam[j])[None, :])
            b_ub.append(np.array([cg @ Phi[j] @ x0 - lb]))
        A_ub.append((cg @ Gam[k])[None, :])
        b_ub.append(np.array([-(cg @ Phi[k] @ x0)]))
    res = linprog(c, A_ub=np.vstack(A_ub), b_ub=np.concatenate(b_ub), bounds=(None, None), method="highs")
    return res, c0


@pytest.mark.parametrize("cls", ["quantifiable", "nonstealthy", "stealthy"])
def test_min_gap_equals_independent_linprog(nd, thr, cls):
    spec = ProgramSpec(cls, horizon=2.0, dt=0.1, start=1.0)
    m = build_model(nd, cls)
    d = discretise(m, spec.dt)
    progs = AttackPrograms(d, healthy_start(d, spec), spec, thr)
    for k in (7, spec.N):
        sol = progs.solve("min_gap", k)
        ref, c0 = _condensed_lp(nd, spec, thr, k, "min_gap")
        assert ref.status == 0
        # both solvers stop at ~1e-8 relative optimality; the LP value is O(1..10) m
        assert_allclose(sol.value, ref.fun + c0, rtol=1e-6, atol=1e-6)


def test_crash_speed_equals_independent_linprog(nd, thr):
    spec = ProgramSpec("nonstealthy", horizon=4.0, dt=0.1, start=1.0)
    m = build_model(nd, spec.cls)
    d = discretise(m, spec.dt)
    progs = AttackPrograms(d, healthy_start(d, spec), spec, thr)
    k = spec.N
    sol = progs.solve("crash_speed", k)
    ref, c0 = _condensed_lp(nd, spec, thr, k, "crash_speed")
    assert ref.status == 0 and sol is not None
    assert_allclose(sol.value, -(ref.fun + c0), rtol=1e-6, atol=1e-6)  # closing speed = -rel_speed
    assert sol.verification["passed"]


def test_infeasible_crash_returns_none_and_linprog_agrees(nd, thr):
    # 0.5 s after the attack starts no class can close a 7 m gap (first possible crash is later)
    spec = ProgramSpec("quantifiable", horizon=1.0, dt=0.1, start=1.0)
    m = build_model(nd, spec.cls)
    d = discretise(m, spec.dt)
    progs = AttackPrograms(d, healthy_start(d, spec), spec, thr)
    assert progs.solve("crash_speed", 5) is None
    ref, _ = _condensed_lp(nd, spec, thr, 5, "crash_speed")
    assert ref.status == 2  # linprog: infeasible


def test_solve_class_keeps_the_best_visited_program(nd, thr):
    spec = ProgramSpec("quantifiable", horizon=6.0, dt=0.1, start=1.0, sweep=1.0)
    cr = solve_class(nd, spec, thr)
    crash = [v for o, _, st, v in cr.sweep if o == "crash_speed" and st == "optimal"]
    gaps = [v for o, _, _, v in cr.sweep if o == "min_gap"]
    assert cr.crash is not None and cr.best is cr.crash
    assert_allclose(cr.crash.value, max(crash), rtol=0, atol=0)
    assert_allclose(cr.min_gap.value, min(gaps), rtol=0, atol=0)
    # the first crash sample found by bisection: min gap <= 0 there, > 0 one sample before
    k1 = cr.first_crash_k
    vals = {k: v for o, k, _, v in cr.sweep if o == "min_gap"}
    assert vals[k1] <= 0 and vals[k1 - 1] > 0


def test_no_crash_within_short_horizon_reports_min_gap(nd, thr):
    cr = solve_class(nd, ProgramSpec("stealthy", horizon=1.0, dt=0.1, start=1.0, sweep=0.5), thr)
    assert cr.crash is None and cr.first_crash_k is None
    assert cr.best is cr.min_gap and cr.min_gap.value > 0


def test_verify_rejects_a_violating_solution(nd, thr):
    spec = ProgramSpec("quantifiable", horizon=1.0, dt=0.1, start=1.0)
    m = build_model(nd, spec.cls)
    d = discretise(m, spec.dt)
    progs = AttackPrograms(d, healthy_start(d, spec), spec, thr)
    W = np.full((spec.N, m.nw), 50.0)  # |Delta| = 50 > Delta_bar = 10
    with pytest.raises(SolverFailed, match="violates constraints"):
        progs.verify(W, spec.N, "min_gap")


def test_unaccepted_status_raises_solver_failed(nd, thr, monkeypatch):
    monkeypatch.setattr(prog, "CLARABEL_ATTEMPTS", ({"max_iter": 1},))
    spec = ProgramSpec("quantifiable", horizon=1.0, dt=0.1, start=1.0)
    m = build_model(nd, spec.cls)
    d = discretise(m, spec.dt)
    progs = AttackPrograms(d, healthy_start(d, spec), spec, thr)
    with pytest.raises(SolverFailed, match="no Clarabel attempt returned a status in"):
        progs.solve("min_gap", spec.N)


def test_event_sample_out_of_range(nd, thr):
    spec = ProgramSpec("quantifiable", horizon=1.0, dt=0.1, start=1.0)
    m = build_model(nd, spec.cls)
    d = discretise(m, spec.dt)
    progs = AttackPrograms(d, healthy_start(d, spec), spec, thr)
    with pytest.raises(ParameterError, match=r"event sample k must be in 1..10; got 11"):
        progs.solve("min_gap", 11)


@pytest.mark.parametrize("kw, match", [
    ({"cls": "loud"}, "attack class must be one of"),
    ({"horizon": -1.0}, "horizon must be a finite number > 0"),
    ({"dt": float("nan")}, "dt must be a finite number > 0"),
    ({"horizon": 1.05}, r"horizon = 1.05 s must be a multiple of dt"),
    ({"start": -2.0}, "start must be a finite number >= 0"),
    ({"threshold_fraction": 1.5}, r"threshold_fraction must be in \(0, 1\]"),
    ({"slide_fraction": 0.0}, r"slide_fraction must be in \(0, 1\]"),
    ({"clearance": -0.1}, "clearance must be a finite number >= 0"),
    ({"dt": 0.5, "horizon": 0.2, "sweep": 0.5}, "must not exceed the horizon"),
])
def test_program_spec_rejects_bad_values(kw, match):
    args = {"cls": "quantifiable", **kw}
    cls = args.pop("cls")
    with pytest.raises(ParameterError, match=match):
        ProgramSpec(cls, **args)
