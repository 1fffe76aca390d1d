"""The faster exact paths of the proofs layer against the paths they replace.

claims.json is compared with the committed report by the end-to-end test; these tests pin the pieces:
the final-value operator of rational matrices over QQ(s) equals the symbolic route entry for entry
(including the pole at s = 0 it must refuse), the parameter values of the blocks equal
``Matrix.subs(vals).applyfunc(nsimplify)``, and the Euler corroboration with hoisted invariants is
bit-identical to the loop that recomputes them.
"""

import numpy as np
import pytest
import sympy as sp

from platoon_smo.common.errors import AssumptionViolated
from platoon_smo.designer.transform import min_norm, selection_family
from platoon_smo.proofs import derive
from platoon_smo.proofs.general_T import _blocks_at


def _numeric_blocks(ctx, limit=60):
    out = []
    for d in ctx.space.designs:
        for t in list(selection_family(d.ext))[:3] + [min_norm(d.ext)]:
            out.append(_blocks_at(t, ctx.vals))
            if len(out) >= limit:
                return out
    return out


def test_final_value_over_QQ_s_equals_the_symbolic_route(ctx):
    n_ok = 0
    for b in _numeric_blocks(ctx):
        for B in (b["F1"], b["E1"]):
            A, B = sp.ImmutableMatrix(b["A11"]), sp.ImmutableMatrix(B)
            if A.rows == 0:
                continue
            fast = derive._final_value_numeric(A, B)
            try:
                slow = derive._final_value_symbolic(A, B)
            except AssumptionViolated:
                assert fast is None
                continue
            assert fast is not None and sp.srepr(fast) == sp.srepr(sp.ImmutableMatrix(slow))
            n_ok += 1
    assert n_ok > 20
    # a pole at 0 (double integrator driven at the velocity): the fast path declines, the symbolic one raises
    A, B = sp.ImmutableMatrix([[0, 1], [0, 0]]), sp.ImmutableMatrix([0, 1])
    assert derive._final_value_numeric(A, B) is None
    with pytest.raises(AssumptionViolated):
        derive._final_value_symbolic(A, B)


def test_final_value_refuses_a_pole_at_zero_with_the_symbolic_message():
    with pytest.raises(AssumptionViolated, match="pole at s = 0"):
        derive.final_value_operator(sp.Matrix([[0, 1], [0, 0]]), sp.Matrix([0, 1]))
    assert derive.final_value_operator(sp.Matrix([[-2]]), sp.Matrix([[1]])) == sp.Matrix([[sp.Rational(1, 2)]])


def test_blocks_at_values_equal_subs_then_nsimplify(ctx):
    d = ctx.chosen
    for t in list(selection_family(d.ext))[:4] + [min_norm(d.ext)]:
        got = _blocks_at(t, ctx.vals)
        for k, M in got.items():
            want = sp.Matrix(getattr(t, k)).subs(ctx.vals).applyfunc(sp.nsimplify)
            assert sp.srepr(M) == sp.srepr(want), k
        got["A11"][0, 0] = 12345  # callers get their own copy
        assert _blocks_at(t, ctx.vals)["A11"] != got["A11"]


def test_error_simulation_with_hoisted_terms_is_bit_identical(ctx):
    nd = ctx.nd
    Delta = np.array([1.5, 0.4, -0.3, 0.2])
    got = derive.simulate_error_system(nd, Delta, t_end=0.05, Delta_y1=0.1)
    # the loop as it was: every term recomputed at every step
    A11, A21, F1, F2 = nd.A11, nd.A21, nd.F1, nd.F2
    A12, A22s, A22ms, H = nd.A12, nd.A22s, nd.A22 - nd.A22s, nd.H
    rho, Anu, dt = nd.rho, np.diag(nd.A_nu), 1e-4
    dy1 = np.full(H.shape[1], 0.1)
    e1, e2, nf = np.zeros(A11.shape[0]), np.zeros(A21.shape[0]), np.zeros(A21.shape[0])
    for _ in range(int(round(0.05 / dt))):
        ey = e2 - H @ dy1
        nu = -rho * np.sign(ey)
        de1 = A11 @ e1 + A12 @ (H @ dy1) - F1 @ Delta
        de2 = A21 @ e1 + A22s @ e2 + A22ms @ (H @ dy1) - F2 @ Delta + nu
        nf = nf + dt * Anu * (nf - nu)
        e1, e2 = e1 + dt * de1, e2 + dt * de2
    for k, v in (("e1", e1), ("e2", e2), ("nu_fil", nf)):
        assert np.array_equal(got[k], v), k


def test_physical_generator_memoised_per_class_returns_fresh_copies():
    """stealthy.physical_generator is derived once per class: equal to the derivation, fresh dicts and matrices
    on every call (a caller's edit does not leak), and another class gives its own generator (the two designs
    share the physical class but not its coordinates Delta)."""
    from platoon_smo.designer.extended import extend
    from platoon_smo.designer.model import cacc2
    from platoon_smo.proofs import stealthy

    model = cacc2()
    a = stealthy.stealthy_class(extend(model, (2, 1, 3, 4), 3), "true")
    b = stealthy.stealthy_class(extend(model, (1, 2, 3, 4), 1), "true")
    for cls in (a, b):
        want = stealthy._physical_generator(cls)
        got = stealthy.physical_generator(cls)
        assert [(g["free"], g["Delta"], g["Delta_y1"], g["channels"]) for g in got] == \
            [(g["free"], g["Delta"], g["Delta_y1"], g["channels"]) for g in want]
        got[0]["Delta"][0, 0] = 12345
        got[0]["channels"]["Delta_u"] = 0
        again = stealthy.physical_generator(cls)
        assert again[0]["Delta"] == want[0]["Delta"] and again[0]["channels"] == want[0]["channels"]
    ga, gb = stealthy.physical_generator(a), stealthy.physical_generator(b)
    assert [g["Delta"] for g in ga] != [g["Delta"] for g in gb]  # h = 3 against h = 1: 4 against 2 rows


def test_laurent_memoised_by_expression():
    """stealthy._laurent: memoised terms equal the computation, callers get their own dict, other expressions
    other terms (None for a non-Laurent expression)."""
    from platoon_smo.proofs import stealthy

    s = stealthy.s
    tau = sp.Symbol("tau", positive=True)
    for e in (tau * s ** 2 + s, 1 / s, 3 / s ** 2 - s, 1 / (s + 1)):
        assert stealthy._laurent(e) == stealthy._laurent_terms(e)
        got = stealthy._laurent(e)
        if got is not None:
            got[99] = 1
            assert 99 not in stealthy._laurent(e)
    assert stealthy._laurent(tau * s ** 2 + s) == {2: tau, 1: 1}
    assert stealthy._laurent(1 / (s + 1)) is None


def test_context_horizon_ok_is_the_bisection_of_its_design(ctx):
    """Context.horizon_ok (shared by prop:err_bounds, thm:threshold and thm:threshold-all-time) is
    bounds.max_valid_horizon of the Context's own design, computed once."""
    from platoon_smo.proofs.bounds import max_valid_horizon

    assert ctx.horizon_ok == max_valid_horizon(ctx.nd)
    assert "horizon_ok" in ctx.__dict__ and "horizon_ok" in repr(ctx)


def test_second_process_refuses_a_design_space_of_other_parameters():
    """verify --jobs 2 hands its design space to the second process, which checks it is of its own model and
    parameter file before using it (a space of another model is refused, naming both)."""
    from pathlib import Path

    from platoon_smo.designer.enumerate import design_space
    from platoon_smo.designer.model import model_for
    from platoon_smo.designer.params import load_params
    from platoon_smo.proofs.verify import _side_checks

    no_accel = Path(__file__).resolve().parents[2] / "examples" / "no_accel.toml"
    params = load_params(no_accel)
    space = design_space(model_for(params), params)
    with pytest.raises(ValueError, match="design space handed to the second process"):
        _side_checks(None, (), space)


def test_lmi_injection_memoised_by_content():
    """general_T.lmi_injection solves each (A, C, alpha, eps) once per process: the same content gives the same
    K as a fresh solve (a copy: editing it does not leak), other content another K, a failure is raised again."""
    from platoon_smo.common.errors import SolverFailed
    from platoon_smo.proofs import general_T

    A, C = np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[1.0, 0.0]])
    K1 = general_T.lmi_injection(A, C)
    assert np.array_equal(K1, general_T._lmi_solve(A, C, general_T.ALPHA, 1e-3))
    K1[0, 0] = 1e9
    K2 = general_T.lmi_injection(A.copy(), C.copy())
    assert K2[0, 0] != 1e9 and np.array_equal(K2, general_T._lmi_solve(A, C, general_T.ALPHA, 1e-3))
    K3 = general_T.lmi_injection(A, C, alpha=2.0)
    assert not np.array_equal(K3, K2)
    assert np.max(np.linalg.eigvals(A - K3 @ C).real) <= -1.0
    K4 = general_T.lmi_injection(np.array([[0.0, 2.0], [0.0, 0.0]]), C)
    assert not np.array_equal(K4, K2)
    for _ in range(2):
        with pytest.raises(SolverFailed):
            general_T.lmi_injection(np.array([[1.0]]), np.array([[0.0]]))
