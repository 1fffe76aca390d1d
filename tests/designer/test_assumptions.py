"""Assumption checks on small systems whose answer is known by hand.

Copy these as a template for your own assumption-check CI tests: each builds a
pair whose poles you can read off, and asserts the verdict and the evidence.
"""

import numpy as np
import sympy as sp

from platoon_smo.designer.assumptions import is_hurwitz_poly, numeric_pair_poles, pair_poles, pinv, rank_check, s

a, b = sp.symbols("a b", positive=True)


def test_hurwitz_A_all_poles_stable():
    # A = diag(-a, -b), B reaches both modes: poles {-a, -b}, hand-derived
    res = pair_poles(sp.diag(-a, -b), sp.Matrix([1, 1]))
    assert res.verdict is True
    assert res.dim == 2
    assert sorted(map(str, res.poles)) == ["-a", "-b"]


def test_unstable_mode_that_B_cannot_reach_is_not_a_pole():
    # the +b mode is not controllable from B = e1: the only pole is -a
    res = pair_poles(sp.diag(-a, b), sp.Matrix([1, 0]))
    assert res.verdict is True
    assert res.poles == [-a]


def test_unstable_mode_that_B_reaches_fails():
    res = pair_poles(sp.diag(-a, b), sp.Matrix([0, 1]))
    assert res.verdict is False
    assert res.poles == [b]


def test_integrator_chain_driven_from_its_end_has_poles_at_zero():
    # x1' = x2, x2' = u: a double integrator, both poles 0, not in the open LHP
    res = pair_poles(sp.Matrix([[0, 1], [0, 0]]), sp.Matrix([0, 1]))
    assert res.verdict is False
    assert res.poles == [0, 0]


def test_repeated_eigenvalue_partly_controllable():
    # A = diag(1, 1, -a): the eigenvalue 1 is repeated; one B column reaches only one copy of it
    # (a repeated eigenvalue with two Jordan blocks needs two inputs to be fully controllable)
    A = sp.diag(1, 1, -a)
    res = pair_poles(A, sp.Matrix([1, 1, 0]))
    assert res.dim == 1 and res.poles == [1] and res.verdict is False
    res2 = pair_poles(sp.diag(-1, -1, b), sp.Matrix([1, 1, 0]))
    assert res2.dim == 1 and res2.poles == [-1] and res2.verdict is True


def test_degenerate_parameter_values_are_reported():
    # diag(-a, -b) with B = [1, 1]: controllable for a != b, one mode lost at a = b
    res = pair_poles(sp.diag(-a, -b), sp.Matrix([1, 1]))
    assert res.degenerate, "the coincidence a = b must be reported"
    (deg,) = res.degenerate
    assert deg["dim"] == 1
    assert deg["where"] in ("a = b", "b = a")


def test_parameter_dependent_stability_returns_conditions():
    # pole at b - a: stable iff a > b; the verdict depends on the parameters
    res = pair_poles(sp.Matrix([[b - a]]), sp.Matrix([1]))
    assert res.verdict is None
    assert res.conditions and sp.simplify(res.conditions[0] - (a - b)) == 0


def test_routh_hurwitz_on_textbook_polynomials():
    assert is_hurwitz_poly(s**2 + a * s + b)[0] is True          # both coefficients positive
    assert is_hurwitz_poly(s**3 + s**2 + s + 1)[0] is False     # Routh: 1*1 - 1*1 = 0 -> roots on jw axis
    assert is_hurwitz_poly(s**2 - a * s + b)[0] is False
    assert is_hurwitz_poly(s**3 + 2 * s**2 + 2 * s + 1)[0] is True  # (s+1)(s^2+s+1)


def test_rank_deficient_case():
    # G = A21 A11^+ F1 - F2 = [1, 1] (-I) I - 0 = [[-1, -1]]: rank 1, two attacks required
    res = rank_check(-sp.eye(2), sp.Matrix([[1, 1]]), sp.eye(2), sp.zeros(1, 2), required=2)
    assert res.verdict is False and res.rank == 1


def test_rank_full_case_and_degenerate_value():
    # G = [[a, 0], [0, a - b]]: rank 2 except at a = b
    res = rank_check(sp.eye(2), sp.diag(a, a - b), sp.eye(2), sp.zeros(2, 2), required=2)
    assert res.verdict is True and res.rank == 2
    assert [d["rank"] for d in res.degenerate] == [1]


def test_pinv_of_singular_symbolic_matrix():
    # hand-derived: pinv([[a, a], [0, 0]]) = [[1/(2a), 0], [1/(2a), 0]]
    P = pinv(sp.Matrix([[a, a], [0, 0]]))
    assert (P - sp.Matrix([[1 / (2 * a), 0], [1 / (2 * a), 0]])).applyfunc(sp.simplify) == sp.zeros(2, 2)


def test_numeric_cross_check_agrees_on_partly_controllable_pair():
    lam = numeric_pair_poles(np.diag([1.0, 1.0, -3.0]), np.array([[1.0], [1.0], [0.0]]))
    np.testing.assert_allclose(np.sort(lam.real), [1.0], rtol=0, atol=1e-12)
