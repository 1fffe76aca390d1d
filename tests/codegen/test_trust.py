"""The trust-point policy's proof (codegen/trust.py), checked independently.

* the trust modes of the chosen design are exactly the gap p_{i-1} - p_i and v_i (exact subspaces);
* the window correction is exact on them (K_corr M V = V) and the error box does not depend on their
  prior error (F0 V = 0 modulo the unobservable subspace);
* the bound w = sup |A21 e1| after the hold is an upper bound that a worst-case input nearly attains: the
  linear error dynamics are integrated from scratch (fine RK4 of de1/dt = A11 e1 + G1 zeta + G_eta eta with
  piecewise-constant inputs, the residual formed from C~ S e_T, the initial error from x~_hat - x~) with the
  adversarial input the proof's coefficients name, and with random inputs.
Tolerances are named where they are used.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp
from scipy.linalg import expm

from platoon_smo.codegen.trust import _model, physical_limits, trust_policy
from platoon_smo.designer.numeric import numeric_design

DT = 1e-3  # a 100-sample window keeps the independent simulation short


@pytest.fixture(scope="module")
def nd():
    return numeric_design()


@pytest.fixture(scope="module")
def pol(nd):
    return trust_policy(nd, DT)


def test_trust_modes_of_the_chosen_design_are_gap_and_v(nd, pol):
    # exact: x1 = [p_prev, a_prev, p, v, a]; A11's eigenvalue 0 has the generalised eigenspace
    # {p_prev, p, v}; A21 sees p_prev - p and v; p_prev + p is never seen (U)
    lam = sp.Symbol("lam")
    assert sp.Matrix(nd.transformed.A11).charpoly(lam).as_expr().as_poly(lam).coeff_monomial(1) == 0
    want = np.array([[1, 0, -1, 0, 0], [0, 0, 0, 1, 0]], float).T / np.array([math.sqrt(2), 1.0])
    P_want = want @ np.linalg.pinv(want)
    P_got = pol.V @ pol.V.T
    assert np.allclose(P_got, P_want, atol=1e-12)
    assert pol.V.shape[1] == 2 and pol.n_window == 100


def test_correction_is_exact_on_the_trust_modes(pol):
    assert np.allclose(pol.K_corr @ pol.M @ pol.V, pol.V, atol=1e-12)


def test_a_design_whose_integrator_is_unseen_has_no_trust_modes():
    """T_y order 2134, h = 1: A11 has eigenvalue 0 (p_prev + p) that neither A21 nor y~ sees, so there is
    nothing to correct (no window) and every sliding channel keeps its bound for all time."""
    ndx = numeric_design((2, 1, 3, 4), 1)
    assert np.isclose(np.linalg.eigvals(ndx.A11).real, 0).any()
    p = trust_policy(ndx, DT)
    assert p.V.shape[1] == 0 and p.n_window == 0 and np.allclose(p.K_corr, 0)
    assert np.all(p.all_time == p.sliding)


def _simulate(nd, pol, signs_of, rng, tau, sub=10):
    """|A21 e1(tau)| after a re-initialisation, the window and its correction, for the input chosen by
    ``signs_of(kind, i, c)`` (+-1, or None for a random value); everything integrated from scratch."""
    C, c_t = _model(nd)
    lim = physical_limits(nd)
    n, p = nd.n, nd.p
    n1 = n - p
    Cp = np.linalg.pinv(C)
    Tinv = np.linalg.inv(nd.T)
    S = Tinv[: nd.model.n0, :]
    zb = np.asarray(nd.params.zeta_bar, float)
    eb = float(nd.params.eta_tilde_bar)
    y1 = [j - 1 for j in nd.ext.y1]
    y2 = [j - 1 for j in nd.ext.y2]
    W = pol.n_window
    band = 2.0 * nd.rho * DT

    def val(kind, i, c, bound):
        s = signs_of(kind, i, c)
        return bound * (rng.uniform(-1, 1) if s is None else s)

    # initial error from states: true x~ with the invisible a_prev at its worst, x~_hat = C~^+ (y~ - c~)
    x_true = np.zeros(nd.model.n0)
    nullC = pol.sources["null_C"]
    xi_bar = np.abs(nullC.T) @ np.nan_to_num(lim.x_range, posinf=0.0)
    for k in range(nullC.shape[1]):
        x_true += nullC[:, k] * val("xi", 0, k, xi_bar[k])
    zeta0 = np.array([val("zeta0", 0, c, zb[c]) for c in range(p)])
    zs = [np.array([val("zeta", i, c, zb[c]) for c in range(p)]) for i in range(W + 1)]
    zs[0] = zs[0] * 0 + zeta0 if signs_of("zeta", 0, 0) is None else zs[0]
    x_hat = Cp @ (C @ x_true + zeta0)
    e1 = (nd.T[:n1, : nd.model.n0] @ (x_hat - x_true))
    G1 = nd.A12 @ nd.D @ np.eye(p)[y1] - nd.E1[:, 1:] @ np.eye(p)[y2]
    Ge = -nd.E1[:, 0]

    def step(e, zeta, eta, h):
        f = lambda x: nd.A11 @ x + G1 @ zeta + Ge * eta  # noqa: E731
        for _ in range(sub):
            k1 = f(e)
            k2 = f(e + h / sub / 2 * k1)
            k3 = f(e + h / sub / 2 * k2)
            k4 = f(e + h / sub * k3)
            e = e + h / sub / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return e

    acc = np.zeros(p)
    for i in range(W + 1):
        if i >= 1:
            ey = np.array([val("e_y", i, c, band[c]) for c in range(p)])
            e2 = nd.D @ (np.eye(p)[y1] @ zs[i]) + ey
            acc += -(C @ S @ np.concatenate([e1, e2])) + zs[i]
        e1 = step(e1, zs[i], val("eta", i, 0, eb), DT)
    e1 = e1 + pol.K_corr @ (acc / W)
    # after the correction: the proof's forced term, adversarial in continuous time (fine steps)
    j = 2  # z_v
    m = int(round(tau / DT)) * 4
    h = tau / m
    for q in range(m):
        t_left = tau - q * h
        R = nd.A21[j] @ expm(nd.A11 * t_left)
        zeta = zb * np.sign(R @ G1) if signs_of("post", q, 0) == 1 else zb * rng.uniform(-1, 1, p)
        eta = eb * np.sign(R @ Ge) if signs_of("post", q, 0) == 1 else eb * rng.uniform(-1, 1)
        e1 = step(e1, zeta, eta, h)
    return nd.A21 @ e1


def test_bound_is_an_upper_bound_and_nearly_attained(nd, pol):
    j = 2  # z_v, the channel the measurement start used to latch
    tau = pol.sources["t_hold"]
    row = nd.A21[j] @ expm(nd.A11 * tau) @ pol.sources["C_full"]
    sign = {lab: (1.0 if v >= 0 else -1.0) for lab, v in zip(pol.sources["labels"], row)}

    def worst(kind, i, c):
        if kind == "post":
            return 1
        return sign.get((kind, i, c), 0.0)

    rng = np.random.default_rng(0)
    w_sim = abs(_simulate(nd, pol, worst, rng, tau)[j])
    assert w_sim <= pol.w_a21[j] * (1 + 1e-6) + 1e-9  # RK4 at dt/10 vs the exact map: 1e-6 relative
    # zeta(0) enters twice in the proof (init and dynamics) and is bounded as two sources: a little slack
    assert w_sim >= 0.9 * pol.w_a21[j]
    for seed in range(3):
        r = abs(_simulate(nd, pol, lambda *a: None, np.random.default_rng(seed), tau)[j])
        assert r <= pol.w_a21[j]


def test_thresholds_use_the_trust_box_not_e1_zero(nd, pol):
    from platoon_smo.proofs.bounds import threshold_constants

    tc0 = threshold_constants(nd)
    # z_v: e1(0) = 0 says |A21 e1| = 0 (no drive into the v mode); after a trust point it is 5 |e_v|
    assert (np.abs(nd.A21) @ tc0.e1_tilde)[2] == 0.0
    assert pol.w_a21[2] > 0.1
    assert pol.constants.e2dot_under[2] < tc0.e2dot_under[2]
