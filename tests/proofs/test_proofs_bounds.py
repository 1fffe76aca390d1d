"""Tests of platoon_smo.proofs.bounds: the corrected healthy bounds of prop:err_bounds and thm:threshold's constants."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from platoon_smo.common.errors import ParameterError
from platoon_smo.designer.numeric import numeric_design
from platoon_smo.proofs.bounds import abs_expm_integral, e1_bound, max_valid_horizon, threshold_constants


@pytest.fixture(scope="module")
def nd():
    return numeric_design()  # chosen design, Table 1


# --------------------------------------------------------------------------- textbook integrals
@pytest.mark.parametrize("t", [0.0, 0.5, 3.0])
def test_abs_expm_integral_scalar(t):
    # int_0^t e^{-s} ds = 1 - e^{-t} (calculus)
    assert_allclose(abs_expm_integral(np.array([[-1.0]]), t), [[1 - np.exp(-t)]], rtol=1e-13, atol=1e-15)


def test_abs_expm_integral_double_integrator():
    # e^{A s} = [[1, s], [0, 1]] for A = [[0, 1], [0, 0]]; integral [[t, t^2/2], [0, t]]
    t = 2.5
    assert_allclose(abs_expm_integral(np.array([[0.0, 1.0], [0.0, 0.0]]), t),
                    [[t, t * t / 2], [0, t]], rtol=1e-12, atol=1e-12)


def test_abs_expm_integral_non_metzler_uses_absolute_value():
    # A = [[-1, -1], [0, -1]]: e^{A s} = e^{-s} [[1, -s], [0, 1]]; |.| integrates s e^{-s}:
    # int_0^t s e^{-s} ds = 1 - (1 + t) e^{-t}  (integration by parts)
    t = 4.0
    want = [[1 - np.exp(-t), 1 - (1 + t) * np.exp(-t)], [0, 1 - np.exp(-t)]]
    got = abs_expm_integral(np.array([[-1.0, -1.0], [0.0, -1.0]]), t)
    assert_allclose(got, want, rtol=1e-9, atol=1e-9)
    assert np.all(got >= np.array(want) - 1e-12)  # an upper bound: error estimate added


def test_abs_expm_integral_rejects_negative_horizon():
    with pytest.raises(ParameterError, match="horizon must be finite and >= 0"):
        abs_expm_integral(np.array([[-1.0, 2.0], [-3.0, -1.0]]), -1.0)


# --------------------------------------------------------------------------- the chosen design
def test_chosen_A11_is_metzler_and_singular(nd):
    # finding 2 of the brief: eigenvalues {0, 0, 0, -1/tau_hat, -1/tau}
    lam = np.sort(np.linalg.eigvals(nd.A11).real)
    assert_allclose(lam, [-10.0, -1 / 0.11, 0, 0, 0], atol=1e-12)
    assert threshold_constants(nd).metzler


@pytest.mark.parametrize("T", [1.0, 7.0, 60.0])
def test_e1_bound_chosen_design_hand_derived(nd, T):
    # hand-derived: x1 = [p_prev, a_prev, p, v, a], e1(0) = 0.  d e_pprev/dt = e_v + zeta_1 with e_v = 0
    # -> 0.3 T; d e_aprev/dt = -(e_aprev + eta~)/tau_hat -> eta_bar (1 - e^{-T/tau_hat}); the rest 0.
    tau_hat = 1.1 * 0.1
    assert_allclose(e1_bound(nd, T), [0.3 * T, 1 - np.exp(-T / tau_hat), 0, 0, 0], rtol=1e-10, atol=1e-12)


def test_e1_bound_with_initial_error(nd):
    # e1(0) = unit error on a: |e_a| = e^{-t/tau}, |e_v| = tau (1 - e^{-t/tau}) (monotone -> sup at T),
    # e_p = e_pprev = tau (t - tau (1 - e^{-t/tau})) (p and p_prev are both driven by e_v).
    T, tau = 2.0, 0.1
    got = e1_bound(nd, T, np.array([0, 0, 0, 0, 1.0]))
    ev = tau * (1 - np.exp(-T / tau))
    ep = tau * (T - tau * (1 - np.exp(-T / tau)))
    assert_allclose(got, [0.3 * T + ep, 1 - np.exp(-T / 0.11), ep, ev, 1.0], rtol=1e-9)


def test_threshold_constants_default_horizon_numbers(nd):
    tc = threshold_constants(nd)
    assert tc.horizon == 60.0  # params.t_end
    # hand-derived from the corrected formulas with e1_tilde = [18, 1, 0, 0, 0] (approx., 1 - e^{-545}):
    # w = |A21| e1 + |A22s| e2_bar0 + |A22^{-s} D| zeta1_bar + |E2| eta_bar
    #   = [1 + 0.3 + 0.3, 5*18 + 0.75, 5*0.03, 5*0.15]
    w = np.array([1.6, 90.75, 0.15, 0.75])
    assert_allclose(tc.w, w, rtol=1e-12)
    assert_allclose(tc.e2_bar0, [0.3, 0, 0, 0], rtol=0, atol=0)
    assert_allclose(tc.e2dot_bar, tc.rho + w, rtol=1e-12)
    assert_allclose(tc.e2dot_under, tc.rho - w, rtol=1e-12)
    assert_allclose(tc.t_bar, [0.6 / 12.6, 0, 0, 0], rtol=1e-12)
    assert_allclose(tc.A_nu, [-1, -1, -1, -1], rtol=0)
    # the z_gap channel: healthy sliding not guaranteed over 60 s (integrated rel_speed noise)
    assert tc.sliding_guaranteed.tolist() == [True, False, True, True]
    assert all(np.isfinite(getattr(tc, k)).all() for k in ("e2dot_bar", "e2dot_under", "t_bar", "e1_tilde"))


def test_rho_condition_fails_with_attack_term(nd):
    # Table 1: |F2| Delta_bar = 5 * 10 = 50 on the z channels > rho = 11.5, 11, 11 (finding 3)
    rc = threshold_constants(nd, horizon=1.0).rho_condition
    assert rc["attack_included"] and not rc["holds"]
    assert_allclose(rc["margin"][2:], [11 - 0.15 - 50, 11 - 0.75 - 50], rtol=1e-12)
    healthy = threshold_constants(nd, horizon=1.0).rho_condition_healthy
    assert healthy["holds"] and not healthy["attack_included"]


def test_max_valid_horizon_chosen_design(nd):
    # z_gap channel: rho - (5 * 0.3 T + 5 * 0.15) > 0  <=>  T < (11.5 - 0.75) / 1.5 = 7.1666... s
    assert_allclose(max_valid_horizon(nd), 10.75 / 1.5, rtol=1e-7)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("inf"), float("nan")])
def test_threshold_constants_rejects_bad_horizon(nd, bad):
    with pytest.raises(ParameterError, match="horizon must be finite and > 0"):
        threshold_constants(nd, horizon=bad)


def test_threshold_constants_rejects_bad_e1_0(nd):
    with pytest.raises(ParameterError, match=r"e1_0 must have shape \(5,\)"):
        threshold_constants(nd, e1_0=np.zeros(3))
