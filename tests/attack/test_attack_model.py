"""Tests of platoon_smo.attack.model, .envelope and .signals: the linear sliding-EOI model the programs use."""

from dataclasses import replace

import numpy as np
import pytest
import sympy as sp
from numpy.testing import assert_allclose

from platoon_smo.attack.envelope import fixed_point, threshold_envelope
from platoon_smo.attack.model import CLASSES, build_model, discretise, generator
from platoon_smo.attack.signals import attack_on_grid, program_attack
from platoon_smo.common.errors import ModelError, ParameterError
from platoon_smo.designer.numeric import numeric_design


@pytest.fixture(scope="module")
def nd():
    return numeric_design()  # chosen design (2,1,3,4), h = 3, Table 1


def _steady(nd, cls, w, T=40.0, dt=0.05):
    m = build_model(nd, cls)
    d = discretise(m, dt)
    N = int(round(T / dt))
    W = np.repeat(np.atleast_2d(w), N, axis=0)
    X = d.simulate(m.X0, W)
    return m, X, W


def test_constant_delta_u_gives_minus_d_on_nu_fil_rel_speed(nd):
    # finding 7 of the brief (hand-derived): constant Delta_u = d -> e_aprev -> d, nu_fil on rel_speed -> -d
    d = 0.7
    m, X, W = _steady(nd, "quantifiable", [d, 0, 0, 0])
    nu = m.out("nu_fil", X[-1:], W[-1:])[0]
    assert_allclose(nu, [-d, 0, 0, 0], atol=1e-9)
    e1 = m.out("e1", X[-1:], W[-1:])[0]
    assert_allclose(e1[1], d, rtol=1e-9)  # x1 = [p_prev, a_prev, p, v, a]: e_aprev


@pytest.mark.parametrize("delta", [[0.3, 0.0, 0.0, 0.0], [0.0, 0.4, 0.0, 0.0], [0.0, 0.0, -0.02, 0.0],
                                   [0.1, -0.2, 0.03, -0.1]])
def test_steady_eoi_equals_minus_G_delta(nd, delta):
    # thm:attack_est with erratum thm:attack_est/sign: nu_fil -> -G Delta, G from platoon_smo.codegen.observer
    from platoon_smo.codegen.observer import estimate_gain

    _, info = estimate_gain(nd)
    m, X, W = _steady(nd, "quantifiable", delta)
    assert_allclose(m.out("nu_fil", X[-1:], W[-1:])[0], -info["G"] @ np.array(delta), atol=1e-8)


def test_zero_attack_keeps_observer_quiet_and_platoon_settles(nd):
    # healthy, noiseless: nu_fil = 0; the Ploeg loop settles at gap = r + h_ref v = 1.5 + 0.7 * 8 = 7.1 m
    m, X, W = _steady(nd, "nonstealthy", np.zeros(build_model(nd, "nonstealthy").nw), T=80.0)
    assert_allclose(m.out("nu_fil", X[:-1], W), 0.0, atol=1e-14)
    assert_allclose(m.out("gap", X[-1:], W[-1:])[0, 0], 7.1, atol=1e-6)


def test_stealthy_eoi_vanishes_without_model_mismatch(nd):
    # thm:undetectable (2): with tau_hat = tau_{i-1} (r_tau = 1) a stealthy attack leaves nu_eq = 0
    nd1 = numeric_design(params=replace(nd.params, r_tau=1.0))
    m = build_model(nd1, "stealthy")
    d = discretise(m, 0.05)
    rng = np.random.default_rng(3)
    W = rng.uniform(-2, 2, size=(200, 1))
    X = d.simulate(m.X0, W)
    assert np.max(np.abs(m.out("attack", X[:-1], W))) > 0.1  # a real attack
    assert_allclose(m.out("nu_eq", X[:-1], W), 0.0, atol=1e-12)
    assert_allclose(m.out("nu_fil", X, np.vstack([W, W[-1:]])), 0.0, atol=1e-12)


def test_stealthy_generator_matches_proofs_transfer(nd):
    # platoon_smo.proofs.stealthy derives Delta(s) = M(s) Delta_Y1(s) (variant "true"); ours: Delta_u = tau s^2 + s,
    # Delta_gap = 1/s, Delta_v = Delta_a = 0 per unit Delta_Y1
    from platoon_smo.designer.model import parameter_values
    from platoon_smo.proofs.stealthy import s as S
    from platoon_smo.proofs.stealthy import stealthy_class

    sc = stealthy_class(nd.ext, "true")
    vals = parameter_values(nd.model, nd.params)
    gen = generator(nd, "stealthy")
    y2 = list(nd.ext.y2)
    for sv in (0.5 + 0.3j, 2.0, -0.7 + 1.1j):
        R = np.linalg.inv(sv * np.eye(gen.ng) - gen.Ag) @ gen.Bg
        tf = gen.Ca @ R + gen.Da  # [Delta_u, Delta_y~(1..4)] per unit w = Delta_y1''
        dy1 = (gen.Ca[2] @ R + gen.Da[2])[0]  # Delta_y~(2) = Delta_y1
        ours = np.array([tf[0, 0]] + [tf[j, 0] for j in y2]) / dy1
        theirs = np.array([complex(sp.N(e.subs(vals).subs(S, sv))) for e in sc.M[:, 0]])
        assert_allclose(ours, theirs, rtol=1e-10, atol=1e-12)


def test_generator_rejects_unknown_class(nd):
    with pytest.raises(ParameterError, match="attack class must be one of"):
        generator(nd, "sneaky")


def test_stealthy_generator_needs_rel_speed_alone_in_y1():
    nd2 = numeric_design(order=(2, 1, 3, 4), h=2)  # y1 = [rel_speed, gap]
    with pytest.raises(ModelError, match="stealthy generator is derived for model cacc2 with y1"):
        generator(nd2, "stealthy")


def test_discretise_rejects_bad_step(nd):
    with pytest.raises(ParameterError, match="program step dt must be finite and > 0"):
        discretise(build_model(nd, "quantifiable"), 0.0)


@pytest.mark.parametrize("cls", CLASSES)
def test_zoh_matches_fine_integration(nd, cls):
    # exact ZOH at dt = 0.1 equals 100 exact ZOH steps of 1e-3 with the same held input
    m = build_model(nd, cls)
    rng = np.random.default_rng(0)
    W = rng.uniform(-1, 1, size=(5, m.nw))
    X = discretise(m, 0.1).simulate(m.X0, W)
    Xf = discretise(m, 1e-3).simulate(m.X0, np.repeat(W, 100, axis=0))
    assert_allclose(X[-1], Xf[-1], rtol=1e-9, atol=1e-9)


def test_attack_on_grid_is_exact_between_samples(nd):
    # stealthy: within a sample, with w = j held, Delta_gap(t_k + s) = g + y s + d s^2/2 + j s^3/6
    m = build_model(nd, "stealthy")
    d = discretise(m, 0.1)
    W = np.array([[1.0], [-0.5], [0.25]])
    X = d.simulate(m.X0, W)
    A = attack_on_grid(d, X, W, 0.01)
    assert_allclose(A[::10], program_attack(d, X, W), atol=1e-13)
    y, dy, g = X[1, -3:]
    j = W[1, 0]
    for q in range(10):
        s_ = q * 0.01
        assert_allclose(A[10 + q, 1], g + y * s_ + dy * s_**2 / 2 + j * s_**3 / 6, atol=1e-13)
        assert_allclose(A[10 + q, 0], nd.params.tau_prev * j + dy + j * s_, atol=1e-13)


def test_attack_on_grid_rejects_incommensurate_step(nd):
    m = build_model(nd, "quantifiable")
    d = discretise(m, 0.1)
    W = np.zeros((2, m.nw))
    with pytest.raises(ParameterError, match="integer multiple of the simulation step"):
        attack_on_grid(d, d.simulate(m.X0, W), W, 0.03)


# --------------------------------------------------------------------------- threshold envelope
@pytest.mark.parametrize("ratio", [1.03, 1.34, 3.0])
def test_fixed_point_increases_from_w_to_rho(ratio):
    # nu0*(t_-) -> rho (r - 1)/(r + 1) as t_- -> 0 (= w), increases with t_-, -> rho for long periods
    rho, a = 11.0, -1.0
    ts = np.logspace(-7, 0.5, 40)  # beyond a few seconds it equals rho to rounding
    vals = np.array([fixed_point(rho, a, t, ratio) for t in ts])
    assert np.all(np.diff(vals) > 0)
    assert_allclose(vals[0], rho * (ratio - 1) / (ratio + 1), rtol=1e-5)
    assert 0.99 * rho < fixed_point(rho, a, 20.0, ratio) <= rho


class _TC:  # hand-made ThresholdConstants (only the fields the envelope reads)
    def __init__(self, e2dot_bar, e2dot_under, t_bar):
        self.rho = np.array([11.0, 11.5])
        self.A_nu = np.array([-1.0, -1.0])
        self.e2dot_bar = np.array(e2dot_bar)
        self.e2dot_under = np.array(e2dot_under)
        self.t_bar = np.array(t_bar)


def test_envelope_hand_values():
    # channel 1: w = (12.6 - 9.4)/2 = 1.6, t_bar = 0 -> 1.6; channel 2: e2dot_under < 0 -> rho = 11.5
    assert_allclose(threshold_envelope(_TC([12.6, 57.25], [9.4, -34.25], [0.0, 0.0])), [1.6, 11.5], rtol=1e-14)
    # t_bar = 0.5: e^{-0.5} 1.6 + (1 - e^{-0.5}) 11
    e = np.exp(-0.5)
    assert_allclose(threshold_envelope(_TC([12.6, 12.0], [9.4, 11.0], [0.5, 0.0]))[0], e * 1.6 + (1 - e) * 11.0,
                    rtol=1e-14)


def test_envelope_of_chosen_design_is_below_rho(nd):
    from platoon_smo.proofs.bounds import threshold_constants

    thr = threshold_envelope(threshold_constants(nd))
    assert np.all(thr > 0) and np.all(thr <= nd.rho)
    assert_allclose(thr[1], nd.rho[1])  # z_gap: no sliding guarantee from the bounds (e2dot_under < 0)
