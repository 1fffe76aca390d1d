"""platoon_smo.proofs.estimate_interval: the certified intervals of Delta_hat on the paper's T (Table 1), exact where
the result is exact, and the error system checked against the observer's own algebra."""

import numpy as np
import pytest
import sympy as sp

from platoon_smo.designer.numeric import numeric_design
from platoon_smo.proofs.estimate_interval import component_bound, error_system, estimate_intervals, interval_summary


@pytest.fixture(scope="module")
def nd():
    return numeric_design()


@pytest.fixture(scope="module")
def ivs(nd):
    return {iv.name: iv for iv in estimate_intervals(nd)}


def test_the_gain_is_the_observers(nd):
    """K_est = -G^+ is the gain codegen/observer.py puts in the C (diag(-1, 1/5, 1/5, 1/5) for Table 1)."""
    from platoon_smo.codegen.observer import estimate_gain

    es = error_system(nd)
    assert es.K_est == sp.diag(-1, sp.Rational(1, 5), sp.Rational(1, 5), sp.Rational(1, 5))
    assert np.array_equal(np.array(es.K_est.tolist(), dtype=float), estimate_gain(nd)[0])


def test_paper_T_bounded_components_and_their_exact_values(ivs):
    """u_prev: 2 zeta_rel + eta~ = 1.6 (direct 0.3 + L1 0.3 + 1.0); v: zeta_v; a: zeta_a; enclosures within 1e-3."""
    exact = {"u_prev": 1.6, "v": 0.03, "a": 0.15}
    for name, val in exact.items():
        iv = ivs[name]
        assert iv.kind == "all time" and val <= iv.bound <= val * (1 + 1e-3), (name, iv.bound)
    assert ivs["u_prev"].direct == "3/10"


def test_gap_grows_by_the_rel_speed_bound_per_second(ivs):
    """The gap estimate integrates rel_speed noise: c1 = zeta_bar(rel_speed) = 3/10 exactly, c0 = 0.3 + 0.15."""
    g = ivs["gap"]
    assert g.kind == "grows linearly" and g.c1_exact == "3/10" and g.bound == float("inf")
    assert 0.45 <= g.c0 <= 0.45 * (1 + 1e-6)


def test_alarm_decisions(ivs):
    """Certified only where the interval is all-time, forgets the start and the direction is estimated: u_prev, a;
    both duplicate a channel alarm (rel_speed, z_a). v is bounded but carries the trust-point bias; gap grows."""
    assert [n for n, iv in ivs.items() if iv.alarm_certified] == ["u_prev", "a"]
    assert {n: iv.duplicates_channel for n, iv in ivs.items()} == {"u_prev": "rel_speed", "gap": "z_gap", "v": "z_v",
                                                                  "a": "z_a"}
    assert not ivs["v"].forgets_start and ivs["v"].trust_bias_row == ["0", "0", "0", "-1", "-1/10"]
    assert all(x == "0" for iv in ivs.values() for x in iv.unestimated_row)


def test_component_bound_kinds_on_small_systems():
    """1/(s+1): L1 = 1; an integrator: c1 = 1; a double integrator: no bound of either form."""
    one = component_bound(sp.Matrix([[-1]]), sp.Matrix([[1]]), sp.Matrix([[1]]), sp.Matrix([[0]]), [sp.Integer(1)])
    assert one["kind"] == "all time" and 1 <= one["bound"] <= 1 + 1e-6
    integ = component_bound(sp.Matrix([[0, 0], [0, -1]]), sp.Matrix([[1], [1]]), sp.Matrix([[1, 1]]),
                            sp.Matrix([[0]]), [sp.Integer(2)])
    assert integ["kind"] == "grows linearly" and integ["c1_exact"] == "2" and 2 <= integ["c0"] <= 2 + 1e-6
    dbl = component_bound(sp.Matrix([[0, 1], [0, 0]]), sp.Matrix([[0], [1]]), sp.Matrix([[1, 0]]), sp.Matrix([[0]]),
                          [sp.Integer(1)])
    assert dbl["kind"] == "unbounded"


def test_summary_adds_the_chattering_band(nd):
    s = interval_summary(nd, [2 * 11.5 * 1e-4] * 4)
    c = s["components"]
    assert s["alarm_certified"] == ["u_prev", "a"]
    assert c["u_prev"]["bound_total"] == pytest.approx(c["u_prev"]["bound"] + 1.0 * 2.3e-3)
    assert c["gap"]["bound_total"] == "inf"
