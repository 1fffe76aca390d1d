"""platoon_smo.proofs.derive, prop:err_bounds, thm:threshold, lem:attack_est and
platoon_smo.proofs.general_T, re-derived independently.

Textbook cases use small stand-ins of platoon_smo.designer.transform.Transformed (types.SimpleNamespace with the
attributes platoon_smo.proofs.derive reads: A11 .. F2, n1, ext.p, ext.h, ext.H, ext.D) whose answers are written
out by hand here.  The verdicts of the three claim modules are re-derived by other routes (numpy,
scipy.integrate.solve_ivp, scipy.linalg.expm, sympy dsolve) and, where the module computes the
verdict from a fact, the fact source is monkeypatched to show the verdict flips.
"""

import dataclasses
from types import SimpleNamespace as NS

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp
from scipy.linalg import expm, orth

from platoon_smo.common.errors import AssumptionViolated, SolverFailed
from platoon_smo.designer.extended import extend
from platoon_smo.designer.model import parameter_values
from platoon_smo.designer.summary import design_space_json
from platoon_smo.proofs.bounds import max_valid_horizon, threshold_constants
from platoon_smo.proofs.claims import lem_attack_est, prop_err_bounds, thm_threshold
from platoon_smo.proofs.derive import (
    equivalent_injection,
    final_value_operator,
    lyapunov_rate,
    reachability_rate,
    stealthy_second_derivative,
    threshold_recursion,
)
from platoon_smo.proofs.general_T import ALPHA, lmi_injection, verify_K

#: solve_ivp tolerances of the numeric integrations (rtol, atol)
IVP_RTOL, IVP_ATOL = 1e-10, 1e-12
#: |det(A11)| below this (A11 entries are O(10)) counts as numerically singular
DET_TOL = 1e-9
#: relative singular-value cut-off of the controllable-subspace basis (scipy.linalg.orth rcond)
CTRB_RCOND = 1e-9
#: a pole counts as stable when its real part is below -STAB_TOL
STAB_TOL = 1e-9
#: numeric poles vs the exact pole list of platoon_smo.proofs.general_T (observed worst 7e-15 on Table 1)
POLE_MATCH_TOL = 1e-8
#: Euler simulation of lem:attack_est (dt = 1e-4 s, 8 s) vs the exact final value
SIM_TOL = 1e-2


@pytest.fixture(scope="module")
def results(ctx):
    """check(ctx) of the three claim modules, once."""
    return {m.LABEL: m.check(ctx) for m in (prop_err_bounds, thm_threshold, lem_attack_est)}


def _vec(name, k):
    return sp.Matrix(sp.symbols(f"{name}1:{k + 1}"))


# --------------------------------------------------------------------------- textbook stand-ins
def _standin(D=None):
    """n1 = 1, p = 2, h = 1 (Delta = [Delta_1, Delta_2], eta 2, Delta_y1 1): hand-picked rationals."""
    R = sp.Rational
    H = sp.Matrix([[1], [0]])
    return NS(A11=sp.Matrix([[-2]]), A12=sp.Matrix([[1, 0]]), A21=sp.Matrix([[3], [1]]),
              A22=sp.Matrix([[2, 1], [1, -1]]), E1=sp.Matrix([[1, 0]]), E2=sp.Matrix([[0, 0], [0, R(1, 2)]]),
              F1=sp.Matrix([[1, 0]]), F2=sp.Matrix([[0, 0], [0, 5]]), n1=1,
              ext=NS(p=2, h=1, H=H, D=H if D is None else D))


def _syms():
    e1 = sp.Symbol("e1_1")
    D1, D2, et1, et2 = sp.symbols("Delta_1 Delta_2 eta_1 eta_2")
    y, dy, ddy = sp.symbols("Dy1_1 dDy1_1 ddDy1_1")
    ey1, ey2 = sp.symbols("ey_1 ey_2")
    s1, s2 = sp.symbols("sigma1 sigma2", positive=True)
    return e1, D1, D2, et1, et2, y, dy, ddy, ey1, ey2, s1, s2


def test_equivalent_injection_textbook_by_hand():
    t = _standin()
    e1, D1, D2, et1, et2, y, dy, ddy, *_ = _syms()
    # e2 = H y = [y, 0], de2 = [dy, 0]. Row 1: dy = 3 e1 - s1 y + 0 + (2 + s1) y - 0 + nu1
    #   -> nu1 = dy - 3 e1 - 2 y.   Row 2: 0 = e1 - 0 - eta2/2 + (1) y - 5 Delta_2 + nu2
    #   -> nu2 = -e1 + eta2/2 - y + 5 Delta_2  (A22s drops out)
    hand = sp.Matrix([dy - 3 * e1 - 2 * y, -e1 + et2 / 2 - y + 5 * D2])
    ei = equivalent_injection(t)
    assert (ei["nu_eq"] - hand).applyfunc(sp.expand) == sp.zeros(2, 1)
    # printed -F2 Delta: derived - printed - E2 eta = 2 F2 Delta = [0, 10 Delta_2]
    assert (ei["derived_minus_printed"] - sp.Matrix([0, 10 * D2])).applyfunc(sp.expand) == sp.zeros(2, 1)
    assert ei["matches_corrected"] is True and ei["independent_of_A22s"] is True


def test_equivalent_injection_no_attack_term_agrees_with_printed():
    t = _standin()
    t.F2 = sp.zeros(2, 2)
    t.E2 = sp.zeros(2, 2)
    ei = equivalent_injection(t)
    assert ei["derived_minus_printed"] == sp.zeros(2, 1)


def test_lyapunov_rate_textbook_by_hand():
    t = _standin()
    e1, D1, D2, et1, et2, y, dy, ddy, ey1, ey2, s1, s2 = _syms()
    nu1, nu2 = sp.symbols("nu1 nu2")
    # e2 = ey + [y, 0]; de2 = A21 e1 + A22s e2 - E2 eta + (A22 - A22s) H y - F2 Delta + nu; de_y = de2 - H dy
    hand = sp.Matrix([3 * e1 - s1 * ey1 + 2 * y + nu1 - dy,
                      e1 - s2 * ey2 - et2 / 2 + y - 5 * D2 + nu2])
    ly = lyapunov_rate(t)
    assert (ly["de_y"] - hand).applyfunc(sp.expand) == sp.zeros(2, 1)
    assert ly["agree"] is True


def test_reachability_rate_textbook_by_hand_and_dzeta_flag():
    t = _standin(D=sp.Matrix([[1], [2]]))
    e1, D1, D2, et1, et2, y, dy, ddy, ey1, ey2, s1, s2 = _syms()
    nu1, nu2, z, dz = sp.symbols("nu1 nu2 zeta1 dzeta1")
    # e2 = ey + D z + H y; (A22 - A22s) e2 + A22s e2 ... -> A22 (D z + H y) + A22s ey; minus D dz + H dy
    # A22 D = [2 + 2, 1 - 2] = [4, -1]; A22 H = [2, 1]
    hand = sp.Matrix([3 * e1 - s1 * ey1 + 4 * z + 2 * y + nu1 - dz - dy,
                      e1 - s2 * ey2 - z + y - et2 / 2 - 5 * D2 + nu2 - 2 * dz])
    rr = reachability_rate(t)
    assert (rr["de_y"] - hand).applyfunc(sp.expand) == sp.zeros(2, 1)
    assert rr["agree"] is True and rr["has_dzeta"] is True
    assert reachability_rate(_standin(D=sp.zeros(2, 1)))["has_dzeta"] is False  # no zeta_1 -> no dzeta term


def test_stealthy_second_derivative_on_a_hand_trajectory():
    # n1 = p = 1, h = 0: dx1' = -dx1 + dx2 + Delta, dx2' = dx1, dx2 = -Dy1.  With Dy1 = sin t:
    # dx1 = -dDy1 = -cos t, Delta = dx1' + dx1 - dx2 = 2 sin t - cos t, and A21 A11 dx1 = cos t.
    one = sp.Matrix([[1]])
    t = NS(A11=-one, A12=one, A21=one, A22=sp.zeros(1, 1), E1=one, E2=sp.zeros(1, 1), F1=one,
           F2=sp.zeros(1, 1), n1=1, ext=NS(p=1, h=0, H=one, D=one))
    tt = sp.Symbol("t", real=True)
    sub = {sp.Symbol("Dy1_1"): sp.sin(tt), sp.Symbol("dDy1_1"): sp.cos(tt), sp.Symbol("ddDy1_1"): -sp.sin(tt),
           sp.Symbol("Delta_1"): 2 * sp.sin(tt) - sp.cos(tt), sp.Symbol("dDelta_1"): 2 * sp.cos(tt) + sp.sin(tt),
           sp.Symbol("dx1_1"): -sp.cos(tt)}
    sd = stealthy_second_derivative(t)
    assert sp.simplify(sd["derived"][0].subs(sub) - sp.cos(tt)) == 0
    assert sp.simplify(sd["printed"][0].subs(sub) - sp.cos(tt)) == 0
    lhs, rhs = sd["first"]
    assert sp.simplify((lhs - rhs)[0].subs(sub)) == 0  # the first-derivative identity holds on the trajectory
    assert sd["agree"] is True and sd["lhs_identity"] is True


def test_final_value_operator_hurwitz_matches_hand_and_integration():
    A, B = sp.Matrix([[-1, 1], [0, -2]]), sp.Matrix([[0], [1]])
    # x2' = -2 x2 + 1 -> 1/2;  x1' = -x1 + x2 -> 1/2
    assert final_value_operator(A, B) == sp.Matrix([sp.Rational(1, 2), sp.Rational(1, 2)])
    An = np.array(A.tolist(), dtype=float)
    sol = solve_ivp(lambda _t, x: An @ x + [0.0, 1.0], (0, 30), [0.0, 0.0], rtol=IVP_RTOL, atol=IVP_ATOL)
    assert np.allclose(sol.y[:, -1], [0.5, 0.5], atol=1e-8)


def test_final_value_operator_singular_A_unreachable_zero_mode():
    # the integrator x1 is not driven: L = [0, 1] although A is singular
    assert final_value_operator(sp.Matrix([[0, 0], [0, -1]]), sp.Matrix([[0], [1]])) == sp.Matrix([0, 1])


@pytest.mark.parametrize("A,B", [([[0]], [[1]]), ([[0, 1], [0, -1]], [[0], [1]])])
def test_final_value_operator_raises_on_driven_integrator(A, B):
    with pytest.raises(AssumptionViolated):
        final_value_operator(sp.Matrix(A), sp.Matrix(B))


def test_final_value_operator_empty():
    assert final_value_operator(sp.zeros(0, 0), sp.zeros(0, 2)).shape == (0, 2)


def _filter_step_dsolve():
    """Exact solution of dn/dtau = a (n - c), n(0) = n0, at tau = T, by sympy dsolve."""
    a = sp.Symbol("a", negative=True)
    n0c, c, T, tau = sp.symbols("n0c c T tau")
    n = sp.Function("n")
    sol = sp.dsolve(sp.Eq(n(tau).diff(tau), a * (n(tau) - c)), n(tau), ics={n(0): n0c}).rhs
    return lambda start, cc, TT: sol.subs({n0c: start, c: cc}).subs(tau, TT)


def test_threshold_recursion_printed_is_minus_then_plus_by_dsolve():
    a = sp.Symbol("a", negative=True)
    tp, tm, rho, n0 = sp.symbols("t_p t_m rho nu0", positive=True)
    step = _filter_step_dsolve()
    mtp = step(step(n0, -rho, tm), rho, tp)
    ptm = step(step(n0, rho, tp), -rho, tm)
    rec = threshold_recursion()
    assert sp.simplify(rec["minus_then_plus"] - mtp) == 0
    assert sp.simplify(rec["plus_then_minus"] - ptm) == 0
    # the printed nu_bar_fil0 of thm:threshold, t~ = t+ + t-
    printed = sp.exp(a * (tp + tm)) * n0 + (1 - 2 * sp.exp(a * tp) + sp.exp(a * (tp + tm))) * rho
    assert sp.simplify(rec["printed"] - printed) == 0
    assert sp.simplify(printed - mtp) == 0 and sp.simplify(printed - ptm) != 0
    assert rec["printed_is_minus_then_plus"] is True and rec["printed_is_plus_then_minus"] is False
    assert rec["ode_check"] is True


def test_threshold_recursion_numeric_integration():
    a, tp, tm, rho, n0 = -0.8, 0.3, 0.5, 2.0, 0.1
    rhs = lambda t, n: a * (n - (-rho if t < tm else rho))  # noqa: E731  minus for t-, then plus for t+
    s1 = solve_ivp(rhs, (0, tm), [n0], rtol=IVP_RTOL, atol=IVP_ATOL)
    s2 = solve_ivp(rhs, (tm, tm + tp), s1.y[:, -1], rtol=IVP_RTOL, atol=IVP_ATOL)
    rec = threshold_recursion()
    sub = {sp.Symbol("a", negative=True): a, sp.Symbol("t_p", positive=True): tp,
           sp.Symbol("t_m", positive=True): tm, sp.Symbol("rho", positive=True): rho,
           sp.Symbol("nu0", positive=True): n0}
    assert abs(float(rec["printed"].subs(sub)) - s2.y[0, -1]) < 1e-8
    assert abs(float(rec["plus_then_minus"].subs(sub)) - s2.y[0, -1]) > 1e-2


# --------------------------------------------------------------------------- derive.py on the chosen design
def test_chosen_nu_eq_minus_printed_is_2_F2_Delta(ctx):
    t = ctx.nd.transformed
    p, q = t.ext.p, 1 + t.ext.h
    Delta = _vec("Delta_", q)
    ei = equivalent_injection(t)
    two_F2_Delta = (2 * sp.Matrix(t.F2) * Delta).applyfunc(sp.expand)
    assert (ei["derived_minus_printed"] - two_F2_Delta).applyfunc(sp.expand) == sp.zeros(p, 1)
    assert two_F2_Delta != sp.zeros(p, 1)  # F2 Delta is a real term for the chosen design (f_j Delta_j)
    # nu_eq solves the e2 row of eq. (SMO_err_dyn) with e2 = H Dy1, de2 = H dDy1 (checked by substitution)
    H, A21, A22, E2, F2 = (sp.Matrix(x) for x in (t.ext.H, t.A21, t.A22, t.E2, t.F2))
    r = p - t.ext.h
    e1, eta, y, dy = _vec("e1_", t.n1), _vec("eta_", q), _vec("Dy1_", r), _vec("dDy1_", r)
    A22s = -sp.diag(*sp.symbols(f"sigma1:{p + 1}", positive=True))
    row = A21 * e1 + A22s * H * y - E2 * eta + (A22 - A22s) * H * y - F2 * Delta + ei["nu_eq"]
    assert (row - H * dy).applyfunc(sp.expand) == sp.zeros(p, 1)


def test_chosen_lyapunov_line_and_stealthy_identity(ctx):
    t = ctx.nd.transformed
    assert lyapunov_rate(t)["agree"] is True
    sd = stealthy_second_derivative(t)
    assert sd["agree"] is True and sd["lhs_identity"] is True
    rr = reachability_rate(t)
    assert rr["agree"] is True and rr["has_dzeta"] is True  # D != 0: the dzeta_1 term the paper omits


# --------------------------------------------------------------------------- prop:err_bounds
def test_chosen_A11_singular_numeric_and_exact(ctx):
    nd = ctx.nd
    assert abs(np.linalg.det(nd.A11)) < DET_TOL
    A11 = sp.Matrix(nd.transformed.A11)
    assert A11.det() == 0  # exact, for every positive parameter value
    eig = np.sort(np.linalg.eigvals(nd.A11).real)
    tp, ti, r = (float(ctx.vals[sp.Symbol(n, positive=True)]) for n in ("tau_prev", "tau_i", "r_tau"))
    assert np.allclose(eig, np.sort([0, 0, 0, -1 / (r * tp), -1 / ti]), atol=1e-9)


def test_err_bounds_verdict_and_preconditions(results):
    c, errata = results["prop:err_bounds"]
    assert c["verdict"] == "fails"
    pre = {p["key"]: p["holds"] for p in c["preconditions"]}
    assert pre["A11_invertible"] is False
    assert c["evidence"]["A11_det"] == "0"
    assert {"prop:err_bounds/e1_bound", "prop:err_bounds/e2dot_lower", "prop:err_bounds/e2dot_upper"} <= \
        {e["id"] for e in errata}


def test_non_metzler_counterexample_by_solve_ivp():
    A, w = np.array([[-1.0, -1.0], [0.0, -1.0]]), np.array([0.0, -1.0])
    wbar = np.abs(w)
    sol = solve_ivp(lambda _t, e: A @ e + w, (0, 1), [0.0, 0.0], rtol=IVP_RTOL, atol=IVP_ATOL)
    e_at_1 = sol.y[:, -1]
    printed_upper = -np.linalg.solve(A, (np.eye(2) - expm(A)) @ wbar)  # -A^-1 (I - e^{A}) w_bar
    assert abs(e_at_1[0] - (1 - 2 / np.e)) < 1e-8
    assert e_at_1[0] > 0 > printed_upper[0]  # the printed "upper bound" lies below the trajectory
    cx = prop_err_bounds.counterexample_non_metzler()
    tt = sp.Symbol("t")
    assert abs(float(sp.sympify(cx["e1_t"]).subs(tt, 1)) - e_at_1[0]) < 1e-8
    assert abs(float(sp.sympify(cx["printed_upper_t"]).subs(tt, 1)) - printed_upper[0]) < 1e-8
    assert cx["violated_at_t1"] is True


def test_e2dot_counterexample_recomputed(ctx):
    nd = ctx.nd
    witness = list(nd.transformed.witness)
    i_aprev = witness.index("a_prev")
    rho, zb = float(nd.rho[0]), float(nd.zeta1_bar[0])
    A22ms = nd.A22 - nd.A22s
    cx = prop_err_bounds.counterexample_e2dot(ctx)
    for sign in (+1, -1):
        e1 = np.zeros(nd.A11.shape[0])
        e1[i_aprev] = 2.0 * sign
        # sliding (e_y = e2 - D zeta_1 = 0), noiseless eta = 0: the rel_speed row of eq. (SMO_err_dyn)
        real = []
        for nu0 in (rho, -rho):
            for z in (-zb, 0.0, zb):
                e2 = nd.D @ [z]
                nu = np.zeros(nd.p)
                nu[0] = nu0
                de2 = nd.A21 @ e1 + nd.A22s @ e2 + A22ms @ (nd.D @ [z]) + nu
                real.append(abs(de2[0]))
        noise = (abs(A22ms[0, 0]) + abs(nd.A22s[0, 0])) * zb + float(np.abs(nd.E2[0]) @ nd.eta_bar)
        lower = float(np.abs(nd.A21[0]) @ e1) - noise + rho  # printed, with the signed e1 bound e1(0)
        upper = float(np.abs(nd.A21[0]) @ e1) + noise + rho
        got = cx["e1_aprev_plus_2" if sign > 0 else "e1_aprev_minus_2"]
        assert np.isclose(got["printed_lower"], lower) and np.isclose(got["printed_upper"], upper)
        assert np.isclose(got["realisable_min"], min(real)) and np.isclose(got["realisable_max"], max(real))
        if sign > 0:
            assert min(real) < lower and got["lower_violated"] is True
        else:
            assert max(real) > upper and got["upper_violated"] is True


def test_e1_grows_without_limit_on_a_healthy_trajectory(ctx, results):
    # zeta_1 = zeta1_bar constant, eta = 0, e1(0) = 0: de1/dt = A11 e1 + A12 D zeta_1 (exact via expm)
    nd = ctx.nd
    n1 = nd.A11.shape[0]
    M = np.zeros((n1 + 1, n1 + 1))
    M[:n1, :n1], M[:n1, n1] = nd.A11, nd.A12 @ nd.D @ nd.zeta1_bar
    e = {T: expm(M * T)[:n1, n1] for T in (20.0, 40.0, 80.0)}
    i = list(nd.transformed.witness).index("p_prev")
    slope = (e[40.0][i] - e[20.0][i]) / 20.0
    assert slope > 0 and abs((e[80.0][i] - e[40.0][i]) / 40.0 - slope) < 1e-9  # linear growth: unbounded
    ev = results["prop:err_bounds"][0]["evidence"]
    g = ev["e1_bound_growth"]
    assert g["slope_per_s_20_40"][i] >= slope - 1e-9 and g["e1_tilde_40s"][i] >= e[40.0][i] - 1e-9
    assert ev["printed_statement_violations"] == {
        "A11_singular": True, "e1_bound_unbounded": True, "e1_bound_non_metzler": True,
        "e2dot_lower_violated": True, "e2dot_upper_violated": True}


def _no_counterexamples(monkeypatch):
    monkeypatch.setattr(prop_err_bounds, "counterexample_non_metzler", lambda: {"violated_at_t1": False})
    monkeypatch.setattr(prop_err_bounds, "counterexample_e2dot", lambda _c: {
        k: {"printed_lower": 0.0, "printed_upper": 0.0, "realisable_min": 0.0, "realisable_max": 0.0,
            "lower_violated": False, "upper_violated": False} for k in ("e1_aprev_plus_2", "e1_aprev_minus_2")})


def _with_A11(ctx, lam):
    """ctx stand-in whose chosen design has A11 = -lam I (exact and numeric), all else unchanged."""
    nd = ctx.nd
    t = dataclasses.replace(nd.transformed, A11=sp.ImmutableMatrix(-lam * sp.eye(nd.transformed.n1)))
    nd2 = dataclasses.replace(nd, A11=-lam * np.eye(nd.A11.shape[0]), transformed=t)
    return NS(nd=nd2, tc=ctx.tc, chosen=ctx.chosen, number=ctx.number, horizon_ok=max_valid_horizon(nd2))


def test_err_bounds_verdict_follows_its_facts(ctx, monkeypatch):
    _no_counterexamples(monkeypatch)
    c, _ = prop_err_bounds.check(ctx)  # A11 still singular, e1 bound still growing
    assert c["verdict"] == "fails"
    c, _ = prop_err_bounds.check(_with_A11(ctx, 10.0))  # A11 Hurwitz, invertible, no counterexample
    assert not any(c["evidence"]["printed_statement_violations"].values())
    assert c["verdict"] != "fails"


def test_err_bounds_growth_test_on_a_slowly_converging_hurwitz_A11(ctx, monkeypatch):
    _no_counterexamples(monkeypatch)
    c, _ = prop_err_bounds.check(_with_A11(ctx, 1.0))
    assert c["evidence"]["printed_statement_violations"]["e1_bound_unbounded"] is False


# --------------------------------------------------------------------------- thm:threshold
def test_threshold_verdict_and_evidence(ctx, results):
    c, errata = results["thm:threshold"]
    # the printed t_bar is too short, so nu_fil exceeds the printed (8): false as printed, the corrected form holds
    assert c["verdict"] == "fails" and c["corrected"]["holds"] is True and "t_bar_max" in c["corrected"]["form"]
    ev = c["evidence"]
    assert ev["printed_equals_minus_then_plus"] is True and ev["printed_equals_plus_then_minus"] is False
    assert ev["difference_is_conservative"] is True
    tc = ctx.tc
    anu, r = float(tc.A_nu[0]), float(tc.rho[0])
    tb, tbm = float(tc.t_bar[0]), float(tc.t_bar_max[0])
    assert anu < 0 and tb < tbm
    # the printed t_bar does not cover the longest positive period -> only the corrected form holds
    assert ev["printed_t_bar_covers_longest_period"] is bool(np.all(tc.t_bar >= tc.t_bar_max)) is False
    printed8, reach = (1 - np.exp(anu * tb)) * r, (1 - np.exp(anu * tbm)) * r
    got = ev["rel_speed_channel_from_nu_fil_0"]
    assert np.isclose(got["printed_threshold_after_t_bar"], printed8)
    assert np.isclose(got["reachable_after_longest_positive_period"], reach) and reach > printed8
    pre = {p["key"]: p["holds"] for p in c["preconditions"]}
    assert pre["A_nu_negative"] is bool(np.all(np.asarray(tc.A_nu) < 0)) is True
    # the sliding precondition is the sign of e2dot_under at the default horizon (False: the z_gap channel's
    # e1 bound grows with t), and holds on half the valid horizon
    slide = pre["sliding_guaranteed"]
    assert slide is bool(np.all(tc.e2dot_under > 0))
    short = threshold_constants(ctx.nd, horizon=max_valid_horizon(ctx.nd) / 2)
    assert np.all(short.e2dot_under > 0)
    assert {"thm:threshold/order", "thm:threshold/t_bar", "thm:threshold/recursion"} <= {e["id"] for e in errata}


def test_threshold_difference_is_nonnegative_numerically():
    rec = threshold_recursion()
    a, tp, tm, rho = sp.Symbol("a", negative=True), *sp.symbols("t_p t_m rho", positive=True)
    gap = sp.lambdify((a, tp, tm, rho), rec["minus_then_plus"] - rec["plus_then_minus"])
    rng = np.random.default_rng(0)
    for _ in range(50):
        aa, p_, m_, r_ = -rng.uniform(0.1, 5), rng.uniform(0, 3), rng.uniform(0, 3), rng.uniform(0.1, 20)
        want = 2 * r_ * (1 - np.exp(aa * p_)) * (1 - np.exp(aa * m_))
        assert abs(gap(aa, p_, m_, r_) - want) < 1e-9 * max(1.0, r_) and want >= 0


def _fp_map(x, a, tm, r, tb):
    """One period of the printed eq. (threshold) recursion, over rho (independent transcription)."""
    th, beta, gamma = np.exp(a * tb), np.exp(a * tm * (1 + r)), np.exp(a * r * tm)
    return th * (beta * x + (1 - 2 * gamma + beta)) + (1 - th)


def test_recursion_fixed_points_numeric():
    fp = thm_threshold.recursion_fixed_points()
    a_s, tm_s, r_s, tb_s, _ = fp["symbols"]
    a, r, tb = -1.0, 1.5, 0.2
    printed = sp.lambdify((a_s, tm_s, r_s, tb_s), fp["printed"])
    once = sp.lambdify((a_s, tm_s, r_s, tb_s), fp["once"])
    for tm in (1.0, 1e-2):
        x = printed(a, tm, r, tb)
        assert abs(_fp_map(x, a, tm, r, tb) - x) < 1e-12  # it is a fixed point of the printed map
    # iterating the printed map from 0 converges to it (|theta beta| < 1)
    x = 0.0
    for _ in range(2000):
        x = _fp_map(x, a, 1e-2, r, tb)
    assert abs(x - printed(a, 1e-2, r, tb)) < 1e-9
    # fast switching: the printed fixed point -> rho (vacuous threshold), the "once" form -> (r + 1 - 2 theta)/(r + 1)
    for tm in (1e-5, 1e-6):
        assert abs(printed(a, tm, r, tb) - 1.0) < 1e-3
    th = np.exp(a * tb)
    once_lim = (r + 1 - 2 * th) / (r + 1)
    assert abs(once(a, 1e-6, r, tb) - once_lim) < 1e-4 and once_lim < 1.0 - 1e-2
    assert fp["printed_limit_fast_switching"] == 1
    assert sp.simplify(fp["once_limit_fast_switching"] - (r_s + 1 - 2 * sp.exp(a_s * tb_s)) / (r_s + 1)) == 0


def test_threshold_verdict_follows_its_facts(ctx, monkeypatch):
    # if the printed recursion were the LOWER of the two orders (not conservative), the verdict is "fails"
    real = threshold_recursion()
    swapped = dict(real, minus_then_plus=real["plus_then_minus"], plus_then_minus=real["minus_then_plus"])
    monkeypatch.setattr(thm_threshold, "threshold_recursion", lambda: swapped)
    c, _ = thm_threshold.check(ctx)
    assert c["evidence"]["difference_is_conservative"] is False
    assert c["verdict"] == "fails" and c["corrected"]["holds"] is False  # not even the corrected form bounds it


# --------------------------------------------------------------------------- lem:attack_est
def test_attack_est_lemma_verdict_and_simulated_limit(ctx, results):
    c, errata = results["lem:attack_est"]
    assert c["verdict"] == "fails"
    assert [e["id"] for e in errata] == ["lem:attack_est/F2_sign"]
    nd = ctx.nd
    sim = c["evidence"]["simulation"]
    Delta = np.array(sim["Delta"])
    T = sim["t_end_s"]
    # e1 decouples (Delta_y1 = 0): de1/dt = A11 e1 - F1 Delta, e1(0) = 0 -> exact value at T via expm
    n1 = nd.A11.shape[0]
    M = np.zeros((n1 + 1, n1 + 1))
    M[:n1, :n1], M[:n1, n1] = nd.A11, -nd.F1 @ Delta
    e1 = expm(M * T)[:n1, n1]
    derived, printed = -nd.A21 @ e1 + nd.F2 @ Delta, -nd.A21 @ e1 - nd.F2 @ Delta
    nu_end = np.array(sim["nu_fil_end"])
    assert np.max(np.abs(nu_end - derived)) < SIM_TOL
    assert np.max(np.abs(nu_end - printed)) > 2 * np.max(np.abs(nd.F2 @ Delta)) - SIM_TOL
    assert np.allclose(sim["derived_limit"], derived, atol=1e-6)


def test_attack_est_lemma_verdict_flips_with_the_derivation(ctx, monkeypatch):
    real = lem_attack_est.equivalent_injection

    def agreeing(t):
        out = real(t)
        return dict(out, derived_minus_printed=sp.zeros(t.ext.p, 1))

    monkeypatch.setattr(lem_attack_est, "equivalent_injection", agreeing)
    monkeypatch.setattr(lem_attack_est, "simulate_error_system",  # skip the 2 s simulation: not a verdict input
                        lambda nd, D: {"e1": np.zeros(nd.A11.shape[0]), "nu_fil": np.zeros(nd.p), "t_end": 0.0,
                                       "dt": 0.0})
    c, _ = lem_attack_est.check(ctx)
    assert c["verdict"] == "holds-with-conditions"


# --------------------------------------------------------------------------- platoon_smo.proofs.general_T
def test_lmi_injection_double_integrator_decay_alpha():
    A, C = np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[1.0, 0.0]])
    K = lmi_injection(A, C)
    assert K.shape == (2, 1)
    eig = np.linalg.eigvals(A - K @ C)
    # the LMI certifies (A - K C)^T P + P (A - K C) + 2 alpha P < 0, i.e. every Re eig < -alpha
    assert np.max(eig.real) < -ALPHA
    # char. poly s^2 + k1 s + k2: Hurwitz iff k1, k2 > 0
    assert K[0, 0] > 0 and K[1, 0] > 0


def test_lmi_injection_infeasible_raises():
    # unstable mode that C does not see: no K helps, the solver status is not 'optimal'
    with pytest.raises(SolverFailed):
        lmi_injection(np.array([[1.0]]), np.array([[0.0]]))


def _blocks_1():
    m = lambda x: sp.Matrix([[x]])  # noqa: E731
    return {"A11": m(0), "A21": m(1), "E1": m(1), "E2": m(0), "F1": m(1), "F2": m(0)}


@pytest.mark.parametrize("k,poles,stable,rank", [(1, ["-1"], True, 1), (0, ["0"], False, 0),
                                                 (-1, ["1"], False, 1)])
def test_verify_K_hand_case(k, poles, stable, rank):
    # A11 - K A21 = -k; E1 - K E2 = F1 - K F2 = 1 (controllable): the pole is -k.
    # G = A21 (A11 - K A21)^+ F1 - F2 = (-k)^+ : rank 1 unless k = 0
    v = verify_K(_blocks_1(), sp.Matrix([[k]]), 1)
    assert v["poles"] == poles
    assert v["ass:polesE"] is stable and v["ass:polesF"] is stable
    assert v["rank"] == rank and v["ass:rank"] is (rank == 1)


def _ctrb_poles(A, B):
    """Eigenvalues of A on the controllable subspace of (A, B): orthonormal Krylov iteration (numpy/scipy)."""
    n = A.shape[0]
    if not B.size or np.max(np.abs(B), initial=0.0) == 0.0:
        return np.zeros(0, dtype=complex)
    Q = orth(B, rcond=CTRB_RCOND)
    while True:
        Qn = orth(np.hstack([Q, A @ Q]), rcond=CTRB_RCOND)
        if Qn.shape[1] == Q.shape[1] or Qn.shape[1] == n:
            Q = Qn
            break
        Q = Qn
    return np.linalg.eigvals(Q.T @ A @ Q)


def _numeric_blocks(ext, vals, S):
    """Blocks of eq. (SMO_system) for T = [S; C_e] in floats (independent of platoon_smo.designer.transform)."""
    f = lambda M: np.array(sp.Matrix(M).subs(vals).evalf(), dtype=float)  # noqa: E731
    A, E, F, C = f(ext.A_e), f(ext.E_e), f(ext.F_e), f(ext.C_e)
    names = list(ext.state_names)
    Srows = np.zeros((len(S), ext.n))
    for r, name in enumerate(S):
        Srows[r, names.index(name)] = 1.0
    T = np.vstack([Srows, C])
    Ti = np.linalg.inv(T)
    n1 = len(S)
    TA, TE, TF = T @ A @ Ti, T @ E, T @ F
    return {"A11": TA[:n1, :n1], "A21": TA[n1:, :n1], "E1": TE[:n1], "E2": TE[n1:], "F1": TF[:n1], "F2": TF[n1:]}


def test_general_family_K_gives_stable_poles_numerically(ctx):
    vals = parameter_values(ctx.model, ctx.params)
    checked = 0
    for (order, h), e in sorted(ctx.general.items()):
        if e["K"] is None:
            continue
        assert e["base"]["family"] == "selection"  # every K found so far is on a selection base
        ext = extend(ctx.model, order, h)
        b = _numeric_blocks(ext, vals, e["base"]["S"])
        K = np.array([[float(sp.Rational(x)) for x in row] for row in e["K"]])
        assert e["K_columns"] == [f"y~({j})" for j in ext.y1] + [f"z_{j}" for j in ext.y2]
        A = b["A11"] - K @ b["A21"]
        for pair in ("E", "F"):
            poles = _ctrb_poles(A, b[f"{pair}1"] - K @ b[f"{pair}2"])
            assert np.all(poles.real < -STAB_TOL), ((order, h), pair, poles)
        # cross-check the exact pole list of (A11 - K A21, E1 - K E2) recorded by platoon_smo.proofs.general_T
        pe = np.sort_complex(_ctrb_poles(A, b["E1"] - K @ b["E2"]))
        exact = np.sort_complex(np.array([complex(sp.N(sp.sympify(p))) for p in e["poles"]]))
        assert len(pe) == len(exact) and np.allclose(pe, exact, atol=POLE_MATCH_TOL), ((order, h), pe, exact)
        checked += 1
    assert checked == len(ctx.space.designs)


# --------------------------------------------------------------------------- design_space.json, general family
def test_design_space_json_general_family(ctx, space):
    js = design_space_json(space, ctx.general)
    assert len(js["designs"]) == len(space.designs)
    counts = {}
    for d in js["designs"]:
        g = d["general"]
        for k in ("ass:polesE", "ass:polesF", "ass:rank"):
            assert k in g and g[k] in (True, False, None), (d["order"], d["h"], k, g.get(k))
        assert g["ass:polesE"] == g["ass:polesF"]  # E_e and F_e share their column space
        # ass:rank is proven False exactly when the p rows of G cannot reach rank 1 + h
        assert (g["ass:rank"] is False) == (space.model.p < 1 + d["h"])
        counts[g["ass:rank"]] = counts.get(g["ass:rank"], 0) + 1
    assert all(d["general"]["ass:polesE"] is True for d in js["designs"])
    assert counts[False] == sum(1 for d in space.designs if d.h == space.model.p)
