"""Finite-memory parity residuals (codegen.residual): exact cancellation of the state, and thresholds that can fail."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from platoon_smo.codegen import residual as R
from platoon_smo.designer.params import load_params

D_SMALL, N_SMALL = 3, 4  # a small window, so the whole check runs in the exact field QQ(xi, psi, x0)


@pytest.fixture(scope="module")
def exact_setup():
    params = load_params()
    rm = R.reduced_model(params)
    full = R.full_model(params)
    dt = sp.Rational(1, 10000)
    x0 = sp.symbols("x0_1:7")
    disc = R.discretise(rm, dt)
    win = R.window(rm, disc, D_SMALL, N_SMALL, exact=True, extra=x0)
    dep = R.dependent_rows(R.window(rm, disc, D_SMALL, N_SMALL))  # chosen at MP_DPS digits, as for a deployed W
    return params, rm, full, dt, x0, win, dep


def _pattern_w(win):
    """Some nonzero free weights (rationals), the same for every run."""
    return {(n, c): win.F.conv(sp.Rational((3 * n + 5 * c) % 7 - 3, 4)) for n in range(win.N) for c in range(win.p)}


def _healthy_blocks(full, dt, x0, win, inputs):
    """Block means of y~ - c~ ... of the paper's 6-state model from the symbolic x0, inputs held over each dt (exact)."""
    F = win.F
    disc6 = R.discretise(full, dt)
    Phi, Gam = F.mat(disc6.Phi), F.mat(disc6.Gamma)
    C, c = F.mat(full.C), [F.conv(v) for v in full.c]
    x = [[F.conv(s)] for s in x0]
    ybar, dxs, dys = [], [], []
    k = 0
    for _n in range(win.N):
        acc = [F.zero] * win.p
        dx = [F.zero] * win.nx
        dy = [F.zero] * win.p
        for m in range(win.D):
            y = F.mul(C, x)
            acc = [a + yy[0] + cc for a, yy, cc in zip(acc, y, c)]
            u = [[F.conv(inputs[k][0])], [F.conv(inputs[k][1])]]
            x = F.add(F.mul(Phi, x), F.mul(Gam, u))
            # the blocks' input effects from the reduced window's taps (what the C code accumulates)
            gx = F.mul(win.Gx[m], u)
            gy = F.mul(win.Gy[m], u)
            dx = [a + b[0] for a, b in zip(dx, gx)]
            dy = [a + b[0] for a, b in zip(dy, gy)]
            k += 1
        inv = F.conv(sp.Rational(1, win.D))
        ybar.append([a * inv for a in acc])
        dxs.append(dx)
        dys.append(dy)
    return ybar, dxs, dys, c


def _inputs(n):
    return [(sp.Rational((7 * k) % 11 - 5, 3), sp.Rational((5 * k) % 13 - 6, 7)) for k in range(n)]


def test_residual_of_a_healthy_noise_free_trajectory_is_exactly_zero_for_a_symbolic_initial_state(exact_setup):
    params, rm, full, dt, x0, win, dep = exact_setup
    W = R.cancel_dependent(win, _pattern_w(win), dep)
    ybar, dx, dy, c = _healthy_blocks(full, dt, x0, win, _inputs(win.N * win.D))
    r = R.residual_of_trajectory(win, W, ybar, dx, dy, c)
    assert r == win.F.zero
    # and W O = 0 as an identity in QQ(xi, psi)
    for k in range(win.nx):
        assert sum((W[n][cc] * win.O[n * win.p + cc][k] for n in range(win.N) for cc in range(win.p)), win.F.zero) == 0


def test_a_non_cancelling_residual_is_caught(exact_setup):
    params, rm, full, dt, x0, win, dep = exact_setup
    W = R.cancel_dependent(win, _pattern_w(win), dep)
    W[1][2] = W[1][2] + win.F.conv(sp.Rational(1, 1000))  # break the cancellation by one entry
    ybar, dx, dy, c = _healthy_blocks(full, dt, x0, win, [(0, 0)] * (win.N * win.D))
    r = R.residual_of_trajectory(win, W, ybar, dx, dy, c)
    assert r != win.F.zero
    assert set(sp.sympify(str(r.as_expr())).free_symbols) & set(x0)  # it depends on the unknown initial state


def test_a_wrong_input_term_is_caught(exact_setup):
    """The known-input term must be subtracted with the taps of the model: a residual without it is not 0."""
    params, rm, full, dt, x0, win, dep = exact_setup
    W = R.cancel_dependent(win, _pattern_w(win), dep)
    ybar, dx, dy, c = _healthy_blocks(full, dt, x0, win, _inputs(win.N * win.D))
    zero_dx = [[win.F.zero] * win.nx for _ in dx]
    assert R.residual_of_trajectory(win, W, ybar, zero_dx, dy, c) != win.F.zero


@pytest.fixture(scope="module")
def deployed():
    params = load_params()
    rm = R.reduced_model(params)
    disc = R.discretise(rm, sp.Rational(1, 10000))
    tg = R.Target("v", 20, 5, 19)
    d = R.design_residual(rm, disc, 100, tg, params.zeta_bar, (5e-3, 5e-3))
    return params, d


def test_deployed_construction_cancels_the_state_at_working_precision(deployed):
    params, d = deployed
    assert d.lp_status == "optimal"
    assert d.cancel_check < 1e-30  # W O / (|W| |O|) at MP_DPS = 40 digits; doubles then round each entry once
    # the exact construction (dependent entries solved from the rounded LP weights) keeps the LP's threshold budget
    assert d.threshold(0.01, 5e-3, 5e-3) <= 1.001


def test_noise_threshold_is_the_exact_l1_gain_so_a_smaller_one_is_exceeded_by_admissible_noise(deployed):
    params, d = deployed
    zb = np.asarray(params.zeta_bar)
    # block means of noise within the bounds, signs of W: the residual's noise term reaches sum |w| zeta_bar
    worst = float((d.W * (np.sign(d.W) * zb[None, :])).sum())
    assert worst == pytest.approx(d.noise_gain, rel=1e-12)
    thr = d.threshold(0.0, 0.0, 0.0)
    assert worst <= thr
    assert worst > 0.99 * thr  # a threshold 1 % too small raises an alarm on admissible healthy noise
    rng = np.random.default_rng(3)
    for _ in range(200):  # any admissible noise stays inside
        noise = rng.uniform(-1, 1, d.W.shape) * zb[None, :]
        assert abs(float((d.W * noise).sum())) <= thr


def test_uncertainty_threshold_covers_the_worst_eta():
    params = load_params()
    rm = R.reduced_model(params)
    disc = R.discretise(rm, sp.Rational(1, 10000))
    d = R.design_residual(rm, disc, 100, R.Target("u_prev", 30, 10, 29), params.zeta_bar, (5e-3, 5e-3))
    eta = 0.3
    worst = float(np.abs(d.kernel_prev).sum()) * eta  # eta~ = eta sgn(kernel) held over each dt
    assert worst <= float(d.G_prev.sum()) * eta
    assert worst > 0.99 * float(d.G_prev.sum()) * eta


def test_unknown_direction_and_bad_lags_fail_loudly():
    params = load_params()
    rm = R.reduced_model(params)
    disc = R.discretise(rm, sp.Rational(1, 10000))
    with pytest.raises(Exception, match="unknown attack direction"):
        R.design_residual(rm, disc, 10, R.Target("speed", 10, 2, 9), params.zeta_bar)
    with pytest.raises(Exception, match="lags must satisfy"):
        R.design_residual(rm, disc, 10, R.Target("v", 10, 0, 9), params.zeta_bar)
