"""platoon_smo.simulation building blocks: plant, noise, signals, the compiled loop against the numpy loop.

Tolerances are stated where used.  The compiled loop and the numpy loop run the same operations in
double precision (the observer step agrees to 1e-12 by tests/test_codegen_c.py; the plant and the
noise are the same arithmetic), so their trajectories are compared with atol = 1e-9 in m, m/s.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.signal import cont2discrete

from platoon_smo.common.errors import ParameterError, SignalError
from platoon_smo.designer.numeric import numeric_design
from platoon_smo.simulation.checks import estimate_bound
from platoon_smo.simulation.driver import build_driver
from platoon_smo.simulation.loop import LoopInputs, ReferenceLinkObserver, run_numpy
from platoon_smo.simulation.noise import noise_block, seed_key
from platoon_smo.simulation.plant import build_platoon, car_matrices
from platoon_smo.simulation.scenarios import (
    SimContext,
    _equivalent_system,
    attack_goal_signs,
    eoi_gain,
    sine_response_peak,
)
from platoon_smo.simulation.signals import filtered_ramp, sinusoid, step

needs_cc = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")

ZB = [0.15, 0.3, 0.03, 0.15]  # Table 1 zeta bars per channel of y~ (designer/data/table1.toml)


@pytest.fixture(scope="module")
def nd(params):
    return numeric_design(params=params)


@pytest.fixture(scope="module")
def loop(nd, build_root):
    return build_driver(nd, build_root=build_root)


# ---- plant -------------------------------------------------------------------------------------

@pytest.mark.parametrize("leader", [True, False])
def test_zoh_matches_scipy_cont2discrete(params, leader):
    pl = build_platoon(params, 3)
    j = 0 if leader else 1
    A, B = car_matrices(pl.tau[j], params.h_ref, params.kp, params.kd, leader)
    Ad, Bd, *_ = cont2discrete((A, B, np.eye(4), np.zeros((4, 4))), pl.dt, method="zoh")
    assert_allclose(pl.Ad[j], Ad, rtol=1e-12, atol=1e-15)
    assert_allclose(pl.Bd[j], Bd, rtol=1e-12, atol=1e-18)


def test_initial_state_is_table1(params):
    pl = build_platoon(params, 2)
    # Table 1: p_0 = 0, v_0 = 8, a_0 = 0; p_1 = -11.45, v_1 = 8, a_1 = 0; L = 4 -> gap 7.45 m
    assert_allclose(pl.s0[:, :3], [[0.0, 8.0, 0.0], [-11.45, 8.0, 0.0]], rtol=0, atol=1e-15)
    assert_allclose(pl.measure(pl.s0)[0], [7.45, 0.0, 8.0, 0.0], rtol=0, atol=1e-12)


def test_controller_error_signs(params):
    pl = build_platoon(params, 2)
    # Sec. II-A: e = y~(1) - (r + h_ref y~(3)), de = y~(2) - h_ref y~(4); by hand with r = 1.5, h_ref = 0.7
    e, de = pl.controller_inputs(np.array([[10.0, 1.0, 8.0, 2.0]]))
    assert_allclose([e[0], de[0]], [10.0 - (1.5 + 0.7 * 8.0), 1.0 - 0.7 * 2.0], rtol=1e-15)


@pytest.mark.parametrize("n, match", [(1, "integer >= 2"), (2.5, "integer >= 2"), (True, "integer >= 2")])
def test_build_platoon_rejects_bad_n(params, n, match):
    with pytest.raises(ParameterError, match=match):
        build_platoon(params, n)


def test_build_platoon_rejects_bad_dt(params):
    with pytest.raises(ParameterError, match="dt must be a positive"):
        build_platoon(params, 2, dt=-1.0)


# ---- noise -------------------------------------------------------------------------------------

def test_noise_bounded_zero_mean_and_deterministic():
    z = noise_block(1, 0, 200_000, 2, ZB)
    assert z.shape == (200_000, 2, 4)
    assert np.all(np.abs(z) <= np.array(ZB))
    # uniform on [-b, b): the sample mean has std b / sqrt(3 n); allow 5 standard deviations
    tol = 5 * np.array(ZB) / np.sqrt(3 * z.shape[0])
    assert np.all(np.abs(z.mean(axis=0)) <= tol)
    assert_allclose(noise_block(1, 0, 200_000, 2, ZB), z, rtol=0, atol=0)
    assert_allclose(noise_block(1, 1000, 1010, 2, ZB), z[1000:1010], rtol=0, atol=0)
    assert not np.allclose(noise_block(2, 0, 100, 2, ZB), z[:100])


def test_noise_hold_repeats_values():
    z = noise_block(3, 0, 40, 1, ZB, hold=10)
    assert np.all(z[0:10] == z[0]) and np.all(z[10:20] == z[10]) and not np.all(z[10] == z[0])


@pytest.mark.parametrize("kwargs, match", [({"seed": -1}, "seed must be an integer >= 0"),
                                           ({"zeta_bar": [1, 2]}, "zeta_bar must be 4"),
                                           ({"hold": 0}, "hold must be an integer")])
def test_noise_rejects_bad_input(kwargs, match):
    args = {"seed": 1, "k0": 0, "k1": 4, "n_links": 1, "zeta_bar": ZB, "hold": 1} | kwargs
    with pytest.raises(ParameterError, match=match):
        noise_block(**args)


def test_seed_key_differs_for_neighbouring_seeds():
    assert len({seed_key(s) for s in range(100)}) == 100


# ---- signals -----------------------------------------------------------------------------------

def test_filtered_ramp_derivatives_consistent():
    from scipy.integrate import cumulative_trapezoid as ct

    t = np.linspace(0.0, 20.0, 200_001)
    Y, y, yd, ydd = filtered_ramp(t, 2.0, 0.5, 1.0)
    # trapezoid error on this grid is O(h^2 max|f''|) ~ 1e-10; tolerance 1e-8
    for F, f in ((Y, y), (y, yd), (yd, ydd)):
        assert_allclose(ct(f, t, initial=0.0), F, rtol=0, atol=1e-8)
    assert y[t < 2.0].max() == 0 and yd[-1] == pytest.approx(0.5, rel=1e-6)  # slope 0.5 after the filter


def test_step_and_sinusoid():
    t = np.array([0.0, 1.0, 2.0])
    assert_allclose(step(t, 1.0, 3.0), [0, 3, 3], rtol=0)
    assert_allclose(sinusoid(t, 1.0, 2.0, np.pi / 2), [0, 0, 2.0], rtol=0, atol=1e-15)


@pytest.mark.parametrize("fn, args, match", [(filtered_ramp, (np.zeros(2), 0.0, 1.0, 0.0), "T must be"),
                                             (sinusoid, (np.zeros(2), 0.0, 1.0, -1.0), "omega must be"),
                                             (step, (np.zeros(2), float("nan"), 1.0), "t_on must be")])
def test_signals_reject_bad_parameters(fn, args, match):
    with pytest.raises(SignalError, match=match):
        fn(*args)


# ---- analytical sizing -------------------------------------------------------------------------

def test_eoi_gain_chosen_design(nd):
    # hand-derived (COMMON.md finding 7): nu_fil -> -Delta u on rel_speed (e_{a_prev} -> Delta u),
    # +5 Delta y2 on the z channels (F2 = -A_f = 5 I)
    assert_allclose(eoi_gain(nd), np.diag([-1.0, 5.0, 5.0, 5.0]), rtol=0, atol=1e-12)


def test_estimate_bound_chosen_design(nd):
    # |G^+ (A21 A11^+ |E1| + |E2|)| eta_bar with G^+ = diag(1, -1/5, -1/5, -1/5), eta_bar = [1, .15, .03, .15]
    assert_allclose(estimate_bound(nd), [1.0, 0.15, 0.03, 0.15], rtol=1e-12)


def test_attack_goal_signs(nd):
    # eq. (attack_goal) in our convention for Delta = [Delta u, Delta gap, Delta v, Delta a]
    assert_allclose(attack_goal_signs(nd), [1, 1, -1, -1])


@pytest.mark.parametrize("omega", [0.3, 1.6, 5.0])
def test_sine_response_peak_matches_lsim(nd, omega):
    from scipy.signal import lsim

    A, B = _equivalent_system(nd)
    n1 = nd.A11.shape[0]
    C = np.zeros((nd.p, A.shape[0]))
    C[:, n1:] = np.eye(nd.p)
    t = np.arange(0.0, 20.0 + 1e-12, 1e-3)
    U = np.column_stack([np.sin(omega * t), omega * np.cos(omega * t)])
    _, yout, _ = lsim((A, B, C, np.zeros((nd.p, 2))), U, t)
    # lsim interpolates the input linearly between samples (error O(dt^2 omega^2)); tolerance 1e-5
    assert_allclose(sine_response_peak(nd, omega, 20.0), np.abs(yout).max(axis=0), rtol=1e-5, atol=1e-8)


# ---- the loops ---------------------------------------------------------------------------------

def _inputs(K, link, d_car=0):
    t = np.arange(K) * 1e-4
    dy = np.zeros((K, 4))
    dy[:, 0] = np.where(t > 0.1, 0.3, 0.0)
    dy[:, 1] = 0.2 * np.sin(3 * t)
    return LoopInputs(K, link, np.where(t > 0.05, 0.7, 0.0), dy, d_car, 0.3 * np.sin(5 * t), 4, 1,
                      np.array(ZB), 50)


@needs_cc
@pytest.mark.parametrize("n, link, d_car", [(2, 1, 0), (3, 2, 1)])
def test_compiled_loop_matches_numpy_loop(params, nd, loop, n, link, d_car):
    pl = build_platoon(params, n)
    inp = _inputs(3000, link, d_car)
    rc = loop.run(pl, inp)
    rn = run_numpy(pl, inp, ReferenceLinkObserver.factory(nd, pl))
    for f in ("y_meas", "u_recv", "gap", "rel_speed", "pair", "states", "min_gap"):
        assert_allclose(getattr(rc, f), getattr(rn, f), rtol=0, atol=1e-9, err_msg=f)
    for f in ("nu_fil", "threshold", "threshold_lo", "estimate"):
        assert_allclose(getattr(rc, f), getattr(rn, f), rtol=0, atol=1e-9, err_msg=f)
    assert np.array_equal(rc.alarm, rn.alarm)
    assert np.array_equal(rc.first_alarm, rn.first_alarm)


@needs_cc
def test_compiled_noise_is_the_numpy_noise(params, loop):
    pl = build_platoon(params, 2)
    K = 500
    inp = LoopInputs(K, 1, np.zeros(K), np.zeros((K, 4)), -1, np.zeros(K), 7, 3, np.array(ZB), 10)
    r = loop.run(pl, inp)
    s = r.pair
    y_true = np.column_stack([s[:, 0, 0] - s[:, 1, 0] - pl.L, s[:, 0, 1] - s[:, 1, 1], s[:, 1, 1], s[:, 1, 2]])
    # same double arithmetic on both sides: equal up to the rounding of one addition (1e-13 on 100 m)
    assert_allclose(r.y_meas - y_true, noise_block(7, 0, K, 1, ZB, hold=3)[:, 0], rtol=0, atol=1e-12)


@needs_cc
def test_leader_keeps_constant_speed_without_disturbance(params, loop):
    pl = build_platoon(params, 2)
    K = 2000
    r = loop.run(pl, LoopInputs(K, 1, np.zeros(K), np.zeros((K, 4)), -1, np.zeros(K), 1, 1, np.array(ZB), 1))
    assert_allclose(r.pair[:, 0, 1], 8.0, rtol=0, atol=1e-12)  # Table 1: v_0 = 8 m/s, u_0 = 0
    assert_allclose(r.pair[:, 0, 3], 0.0, rtol=0, atol=0)


@pytest.mark.parametrize("field, value, match", [
    ("delta_u", np.zeros(3), r"delta_u must have shape \(10,\)"),
    ("delta_y", np.full((10, 4), np.nan), "delta_y must be finite; first non-finite value at sample 0"),
    ("link", 2, r"attacked link must be in 1..1"),
    ("d_car", 5, "d_car must be -1 or a car index"),
])
def test_loop_inputs_rejects_bad_signals(field, value, match):
    from dataclasses import replace

    K = 10
    good = LoopInputs(K, 1, np.zeros(K), np.zeros((K, 4)), -1, np.zeros(K), 1, 1, np.array(ZB), 1)
    with pytest.raises(SignalError, match=match):
        replace(good, **{field: value}).validate(2)


@needs_cc
def test_compiled_loop_rejects_mismatched_dt(params, loop):
    pl = build_platoon(params, 2, dt=1e-3)
    K = 10
    with pytest.raises(SignalError, match="discretised at dt"):
        loop.run(pl, LoopInputs(K, 1, np.zeros(K), np.zeros((K, 4)), -1, np.zeros(K), 1, 1, np.array(ZB), 1))


@needs_cc
def test_driver_build_is_cached(nd, loop, tmp_path_factory):
    again = build_driver(nd, build_root=loop.path.parents[1])
    assert again.path == loop.path


def test_context_inputs_default_to_zero(params, nd):
    pl = build_platoon(params, 2)
    ctx = SimContext(params, nd, pl, None, 5, 1)
    inp = ctx.inputs()
    assert inp.delta_u.shape == (5,) and not inp.delta_y.any() and inp.d_car == -1
