"""Tests of the claim modules thm:attack_est (platoon_smo.proofs.claims.thm_attack_est) and tab:param
(platoon_smo.proofs.claims.tab_param).

Each verdict and erratum is re-derived here by an independent route (numpy/scipy instead of the sympy
final-value operator, plain arithmetic on the parsed table, regular expressions on the LaTeX source).
"""

import json
import re

import numpy as np
import pytest
import sympy as sp
from numpy.testing import assert_allclose
from scipy.linalg import expm

from platoon_smo.common.errors import AssumptionViolated
from platoon_smo.proofs.claims import tab_param, thm_attack_est
from platoon_smo.proofs.derive import final_value_operator, simulate_error_system
from platoon_smo.proofs.laplace import free_output_limit


@pytest.fixture(scope="module")
def est(ctx):
    return thm_attack_est.check(ctx)


@pytest.fixture(scope="module")
def tab(ctx):
    return tab_param.check(ctx)


def _errata(result):
    return {e["id"]: e for e in result[1]}


def _van_loan_integral(A: np.ndarray, t: float) -> np.ndarray:
    """int_0^t e^{A s} ds from expm([[A, I], [0, 0]] t) (Van Loan)."""
    m = A.shape[0]
    M = np.zeros((2 * m, 2 * m))
    M[:m, :m], M[:m, m:] = A, np.eye(m)
    return expm(M * t)[:m, m:]


# --------------------------------------------------------------------------- textbook final values
def test_final_value_operator_textbook_2x2():
    # x1' = -x1 + w, x2' = x1 - 2 x2: constant w gives x1 -> w, x2 -> x1 / 2 = w / 2 (hand-derived)
    L = final_value_operator(sp.Matrix([[-1, 0], [1, -2]]), sp.Matrix([1, 0]))
    assert L == sp.Matrix([sp.Integer(1), sp.Rational(1, 2)])


def test_final_value_operator_singular_A_with_stable_pair():
    # A = diag(0, -1), B = e2: the integrator is not driven; x2' = -x2 + w -> w.  Equals -A^+ B here.
    A, B = sp.Matrix([[0, 0], [0, -1]]), sp.Matrix([0, 1])
    L = final_value_operator(A, B)
    assert L == sp.Matrix([0, 1])
    assert L == -A.pinv() * B


def test_final_value_operator_rejects_driven_integrator():
    with pytest.raises(AssumptionViolated, match="pole at s = 0"):
        final_value_operator(sp.Matrix([[0]]), sp.Matrix([[1]]))


def test_free_output_limit_integrator_plus_lag():
    # A = [[0, 1], [0, -1]]: e^{At} = [[1, 1 - e^-t], [0, e^-t]] (hand-derived); C e^{At} -> [1, 1]
    W = free_output_limit(sp.Matrix([[1, 0]]), sp.Matrix([[0, 1], [0, -1]]))
    assert W == sp.Matrix([[1, 1]])
    assert_allclose(np.array([[1.0, 0.0]]) @ expm(np.array([[0.0, 1.0], [0.0, -1.0]]) * 40.0), [[1, 1]], atol=1e-12)


def test_free_output_limit_rejects_double_integrator():
    # C e^{At} = [1, t] for the double integrator: no limit
    with pytest.raises(AssumptionViolated, match="poles outside"):
        free_output_limit(sp.Matrix([[1, 0]]), sp.Matrix([[0, 1], [0, 0]]))


# --------------------------------------------------------------------------- thm:attack_est
def test_attack_est_verdict_and_errata_ids(est):
    c, _ = est
    assert c["id"] == "thm:attack_est" and c["number"] == "Theorem 2"
    assert c["verdict"] == "fails"
    # "thm:attack_est/sign" is referenced by codegen: the id must stay exactly this
    assert {"thm:attack_est/sign", "thm:attack_est/e1_final", "thm:attack_est/e1_initial"} <= set(_errata(est))


def test_attack_est_sign_chain_rederived_numerically(ctx):
    # independent of platoon_smo.proofs.derive: e1(oo) = -lim int_0^T e^{A11 s} ds F1 Delta (Van Loan, T large; the F1
    # direction is the stable a_(i-1) mode), nu_eq = -A21 e1 + F2 Delta (corrected lem:attack_est),
    # G = A21 pinv(A11) F1 - F2 with numpy's pseudo-inverse
    nd = ctx.nd
    G = nd.A21 @ np.linalg.pinv(nd.A11) @ nd.F1 - nd.F2
    Gp = np.linalg.pinv(G)
    D = np.array(thm_attack_est.SIM_DELTA)
    e1 = -_van_loan_integral(nd.A11, 40.0) @ nd.F1 @ D
    nu = -nd.A21 @ e1 + nd.F2 @ D
    assert_allclose(-Gp @ nu, D, atol=1e-9)  # corrected estimate recovers Delta
    assert_allclose(Gp @ nu, -D, atol=1e-9)  # printed G^+ nu_fil gives -Delta
    # printed e1 final value -A11^+ F1 Delta has the opposite sign
    assert_allclose(e1, np.linalg.pinv(nd.A11) @ nd.F1 @ D, atol=1e-9)
    assert np.max(np.abs(e1)) > 0.1


def test_attack_est_simulation_corroborates(est):
    sim = est[0]["evidence"]["simulation"]
    assert sim["max_abs_err_corrected"] <= thm_attack_est.SIM_ATOL
    assert sim["max_abs_printed_plus_Delta"] <= thm_attack_est.SIM_ATOL
    assert sim["max_abs_err_printed"] > 100 * thm_attack_est.SIM_ATOL


def test_attack_est_second_simulation_other_attack(ctx):
    # another constant attack, all signs flipped from SIM_DELTA; tolerance from the EOI filter tail
    # e^{A_nu t} max|G Delta| max|G^+| plus the Euler chattering rho dt |A_nu| max|G^+| (both derived)
    nd = ctx.nd
    D = -np.array(thm_attack_est.SIM_DELTA)
    t_end, dt = 6.0, 1e-4
    sim = simulate_error_system(nd, D, t_end=t_end, dt=dt)
    G = nd.A21 @ np.linalg.pinv(nd.A11) @ nd.F1 - nd.F2
    Gp = np.linalg.pinv(G)
    a = float(np.max(np.diag(nd.A_nu)))
    tol = (np.exp(a * t_end) * np.max(np.abs(G @ D)) + 2 * np.max(nd.rho) * dt * abs(a)) * np.max(np.abs(Gp))
    assert np.max(np.abs(-Gp @ sim["nu_fil"] - D)) <= tol
    assert np.max(np.abs(Gp @ sim["nu_fil"] - D)) > 10 * tol


def test_attack_est_A11_singular_but_pinv_form_equals_final_value(est, ctx, space):
    ev = est[0]["evidence"]
    assert ev["A11_det"] == "0"
    assert ev["G_equals_printed"] is True
    sv = ev["all_designs"]
    # re-count the observer members (ass:polesE) from the design space itself
    n = sum(sum(m.polesE.verdict is True for m in d.members["selection"])
            + (d.members["min_norm"][0].polesE.verdict is True) for d in space.designs)
    assert sv["members_with_observer"] == n > 0
    assert sv["G_equals_printed"] == n and sv["G_differs"] == []
    assert sv["A11_singular"] == n
    assert sv["e1_sign_opposite_to_printed"] == sv["e1_coeff_nonzero"] == n
    assert sv["printed_eta_bound_equals_derived"] == sv["members_with_rank"]


def test_attack_est_eta_bound_rederived(est, ctx):
    # printed |G^+ (A21 A11^+ |E1| + |E2|)| eta_bar vs derived |G^+ (E2 - A21 int e^{A11 s} ds E1)| eta_bar
    nd = ctx.nd
    G = nd.A21 @ np.linalg.pinv(nd.A11) @ nd.F1 - nd.F2
    Gp = np.linalg.pinv(G)
    printed = np.abs(Gp @ (nd.A21 @ np.linalg.pinv(nd.A11) @ np.abs(nd.E1) + np.abs(nd.E2))) @ nd.eta_bar
    derived = np.abs(Gp @ (nd.E2 - nd.A21 @ _van_loan_integral(nd.A11, 40.0) @ nd.E1)) @ nd.eta_bar
    assert_allclose(printed, derived, atol=1e-9)
    ev = est[0]["evidence"]
    assert_allclose([float(sp.Rational(x)) for x in ev["eta_bound_printed"]], printed, atol=1e-12)
    assert ev["eta_bound_equal"] is True


def test_attack_est_initial_error_bias(ctx, est):
    # e1(0) = unit error on p_(i-1): A21 e^{A11 t} e1(0) does not decay, the estimate of Delta(2) (gap) is
    # biased by G^+ A21 e^{A11 t} e1(0) (t = 30 and 60 s agree: converged)
    nd = ctx.nd
    e10 = np.zeros(nd.A11.shape[0])
    e10[list(nd.transformed.witness).index("p_prev")] = 1.0
    G = nd.A21 @ np.linalg.pinv(nd.A11) @ nd.F1 - nd.F2
    b30 = np.linalg.pinv(G) @ nd.A21 @ expm(nd.A11 * 30.0) @ e10
    b60 = np.linalg.pinv(G) @ nd.A21 @ expm(nd.A11 * 60.0) @ e10
    assert_allclose(b30, b60, atol=1e-12)
    assert_allclose(b60, [0, -1, 0, 0], atol=1e-12)  # hand-derived: G^+ = diag(1, -1/f, -1/f, -1/f)
    assert "thm:attack_est/e1_initial" in _errata(est)
    assert est[0]["evidence"]["free_response"]["agrees"] is True


def test_attack_est_rho_precondition_matches_bounds(est, ctx):
    pre = {p["key"]: p for p in est[0]["preconditions"]}
    assert pre["rho_condition"]["holds"] is ctx.tc.rho_condition["holds"] is False


# --------------------------------------------------------------------------- table parser
SMALL = r"""
\begin{table}[h]\caption{x}\label{tab:small}
\begin{tabular}{c|c||c|c}
 Parameter & Value & Parameter & Value \\\hline
 $a$ & $-2.5\,[m]$ & $b$ & $0.3\frac{m}{s}$\\
 $c$ & $-5\cdot I_2 [s^{-1}]$ & $d$ & $I_3\,[s^{-1}]$\\\hline
 $e$ & \multicolumn{3}{c}{$[1~0.5]^\top\,\left[\frac{m}{s^2}~m\right]$}\\
 $f$ & \multicolumn{3}{c}{$\text{diag}([2~3])\,\left[-~s\right]$}\\
\end{tabular}
\end{table}
"""


def test_parse_table_textbook():
    t = tab_param.parse_table(SMALL, "tab:small")
    assert set(t) == {"a", "b", "c", "d", "e", "f"}
    assert t["a"].values == (sp.Rational(-5, 2),) and t["a"].dims == ((1, 0),)
    assert t["b"].values == (sp.Rational(3, 10),) and t["b"].dims == ((1, -1),)
    assert t["c"].kind == "identity" and t["c"].values == (-5, -5) and t["c"].dims == ((0, -1),) * 2
    assert t["d"].values == (1, 1, 1)
    assert t["e"].kind == "vector" and t["e"].values == (1, sp.Rational(1, 2)) and t["e"].dims == ((1, -2), (1, 0))
    assert t["f"].kind == "diag" and t["f"].values == (2, 3) and t["f"].dims == ((0, 0), (0, 1))


def test_parse_table_missing_label():
    with pytest.raises(ValueError, match="no table"):
        tab_param.parse_table(SMALL, "tab:nope")


@pytest.mark.parametrize("u, want", [("m", (1, 0)), ("s^{-2}", (0, -2)), (r"\frac{m}{s^2}", (1, -2)),
                                     ("-", (0, 0)), ("km", None)])
def test_parse_unit(u, want):
    assert tab_param.parse_unit(u) == want


# --------------------------------------------------------------------------- tab:param
def test_table_every_retyped_name_is_in_the_tex(ctx):
    parsed = tab_param.parse_table(ctx.tex)
    assert set(parsed) == set(tab_param.TABLE_KEYS)
    body = ctx.tex[ctx.tex.index(r"\label{tab:param}"):]
    for name in tab_param.TABLE_KEYS:
        assert f"${name}$" in body


def test_table_verdict_and_errata(tab):
    c, _ = tab
    assert c["id"] == "tab:param" and c["number"] == "Table I"
    assert c["verdict"] == "fails"
    want = {"tab:param/A_nu", "tab:param/speed", "tab:param/initial_gap", "tab:param/rho", "tab:param/h_notation",
            "tab:param/r_tau", "tab:param/M_units", "tab:param/gain_units", "eq:car_model/sign"}
    assert set(_errata(tab)) == want


def test_table_A_nu_sign_from_tex(ctx, tab, params):
    # the printed A_nu is +I_4 (regular expression on the LaTeX, not the parser) while eq. (EOI) needs A_nu < 0
    m = re.search(r"\$A_\\nu\$ & \$(-?)\s*I_4", ctx.tex)
    assert m and m.group(1) == ""
    assert re.search(r"A_\\nu\\prec\s*0", ctx.tex)
    assert all(a < 0 for a in params.A_nu)  # shipped departure
    cmp = tab[0]["evidence"]["printed_vs_shipped"]
    assert [k for k, v in cmp.items() if v["status"] != "same"] == [r"A_\nu"]
    assert cmp[r"A_\nu"]["status"] == "tab:param/A_nu"
    assert tab[0]["evidence"]["unexplained_differences"] == []
    # unstable filter: dnu/dt = (nu_fil - 1) from 0 gives 1 - e^t
    got = tab[0]["evidence"]["EOI_filter"]["as_float"]
    assert got == pytest.approx(1 - np.exp(10.0), rel=1e-11)  # num() keeps 12 digits


def test_table_speed_and_initial_gap(ctx, tab):
    t = tab_param.parse_table(ctx.tex)
    val = lambda k: t[k].values[0]  # noqa: E731
    text_speed = sp.Rational(re.search(r"constant speed of \$([\d.]+)", ctx.tex).group(1))
    assert text_speed == sp.Rational(17, 2) and val("v_0(0)") == val("v_1(0)") == 8
    gap = val("p_0(0)") - val("p_1(0)") - val("L_1")  # our convention p_(i-1) - p_i - L_i
    assert gap == sp.Rational(745, 100)
    assert val("r") + val("h") * text_speed == gap  # the positions are the equilibrium at 8.5 m/s
    assert gap - (val("r") + val("h") * val("v_1(0)")) == sp.Rational(35, 100)  # 0.35 m off at 8 m/s
    ev = tab[0]["evidence"]["initial_gap"]
    assert ev["offset_from_equilibrium_table_speed_m"] == "0.35" and ev["gap0_equals_equilibrium_at_text_speed"]


def test_table_car_model_sign_printed_gap(ctx, tab):
    t = tab_param.parse_table(ctx.tex)
    printed = t["p_1(0)"].values[0] - t["p_0(0)"].values[0] - t["L_1"].values[0]  # p_i - p_(i-1) - L_i
    assert printed == sp.Rational(-1545, 100)
    assert tab[0]["evidence"]["car_model_sign"]["printed_gap_at_t0_m"] == "-15.45"
    assert "-15.45" in _errata(tab)["eq:car_model/sign"]["evidence"]


def test_table_rho_condition_fails_with_F2_Delta_bar(ctx, tab):
    nd = ctx.nd
    F2D = np.abs(nd.F2) @ nd.Delta_bar
    assert_allclose(F2D, [0, 50, 50, 50], atol=1e-12)  # f = 5 on the z channels, Delta_bar = 10 (Table I)
    assert np.all(F2D[1:] > np.max(nd.rho))  # no reading of M's order saves the condition
    ev = tab[0]["evidence"]["rho_condition"]
    assert ev["with_attack"]["holds"] is False and ev["F2_Delta_bar_alone_exceeds_every_M_entry_on"] == [1, 2, 3]


def test_table_units(tab):
    u = tab[0]["evidence"]["units"]
    # du/dt [m s^-3] = k_p e [m] = k_d de/dt [m s^-1] in the printed controller (hand-derived)
    assert u["k_p"]["required_dims"] == ["s^-3"] and u["k_p"]["printed_dims"] == ["s^-2"]
    assert u["k_d"]["required_dims"] == ["s^-2"] and u["k_d"]["printed_dims"] == ["s^-1"]
    # rho has units of y per second; the printed M carries the units of y~ = [gap, rel_speed, v, a]
    assert u["M"]["printed_dims"] == ["m", "m s^-1", "m s^-1", "m s^-2"]
    assert u["M"]["required_dims"] == ["m s^-1", "m s^-2", "m s^-2", "m s^-3"]
    assert sorted(tab[0]["evidence"]["units_inconsistent"]) == ["M", "k_d", "k_p"]


def test_table_ours(tab, params):
    ours = tab[0]["evidence"]["ours_not_in_table"]
    assert "[vehicle].r_tau_bounds = (1.0, 1.2)" in ours
    assert any(o.startswith("[bounds].Delta_y_bar[1] (rel_speed)") for o in ours)
    assert any(o.startswith("[observer].a_fil[1] (rel_speed)") for o in ours)
    assert all(any(o.startswith(f"[simulation].{k}") for o in ours) for k in ("dt", "t_end", "seed", "method"))
    # nothing the table gives is listed as ours
    assert not any(o.startswith(("[observer].rho", "[observer].A22s", "[vehicle].tau", "[bounds].zeta_bar"))
                   for o in ours)


def test_table_h_notation(ctx, tab):
    t = tab_param.parse_table(ctx.tex)
    assert t["h"].dims == ((0, 1),) and ctx.chosen.h == 3
    assert "h_ref = 0.7 s" in _errata(tab)["tab:param/h_notation"]["correct"]


def test_table_check_is_deterministic(ctx, tab):
    again = tab_param.check(ctx)
    assert json.dumps(again, sort_keys=False) == json.dumps(tab, sort_keys=False)
