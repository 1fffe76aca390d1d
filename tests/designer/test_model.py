"""The CACC model against the paper's equations (car_model), (CACC_model), (full_CACC_model)."""

import pytest
import sympy as sp

from platoon_smo.common.errors import ModelError
from platoon_smo.designer.model import (
    SYM,
    LinearModel,
    cacc2,
    cacc2_no_accel,
    cacc2_printed,
    get_model,
    parameter_values,
)

t = sp.Symbol("t")


def test_car_model_is_a_lagged_triple_integrator():
    m = cacc2()
    tau, th = SYM.tau, SYM.r_tau * SYM.tau_prev
    # eq. (car_model): p' = v, v' = a, a' = (u - a)/tau; car i-1 with tau_hat (eq. CACC_model)
    expected_A = sp.diag(sp.Matrix([[0, 1, 0], [0, 0, 1], [0, 0, -1 / th]]),
                         sp.Matrix([[0, 1, 0], [0, 0, 1], [0, 0, -1 / tau]]))
    assert m.A == expected_A
    assert m.B == sp.diag(sp.Matrix([0, 0, 1 / th]), sp.Matrix([0, 0, 1 / tau]))


def test_uncertainty_term_reproduces_the_true_dynamics():
    # E eta~ with eta~ = (r_tau - 1)(u_{i-1} - a_{i-1}) turns the tau_hat model into the true tau_{i-1} one
    m = cacc2()
    u, a = sp.symbols("u a")
    eta = (SYM.r_tau - 1) * (u - a)
    model_rhs = m.A[2, 2] * a + m.B[2, 0] * u + m.E[2, 0] * eta
    true_rhs = (u - a) / SYM.tau_prev
    assert sp.simplify(model_rhs - true_rhs) == 0


def test_attack_on_received_input_enters_with_F_equal_minus_B_prev():
    # u_a = u + Delta_u, so the true input is u_a - Delta_u: F = -B_hat_{i-1} (eq. full_CACC_model)
    m = cacc2()
    assert m.F == -m.B[:, 0]
    assert m.F == -m.E


def test_outputs_physically_consistent_sign_convention(params):
    m = cacc2()
    x0 = sp.Matrix([params.initial[k] for k in m.states]).applyfunc(sp.nsimplify)
    y0 = m.C * x0 + m.c.subs(SYM.L, sp.nsimplify(params.L))
    # Table 1: p_{i-1}(0) = 0, p_i(0) = -11.45, L = 4 -> gap 7.45 m > 0 (not crashed at t = 0)
    assert y0[0] == sp.Rational(745, 100)
    assert y0[1] == 0 and y0[2] == 8 and y0[3] == 0
    # the printed signs of eq. (car_model) would start at a negative gap, i.e. crashed by y~(1) <= 0
    mp = cacc2_printed()
    yp = mp.C * x0 + mp.c.subs(SYM.L, sp.nsimplify(params.L))
    assert yp[0] < 0


def test_gap_derivative_is_rel_speed():
    m = cacc2()
    # d/dt (C x) row 1 = C A x row 1 must equal row 2 of C x (kinematics)
    assert (m.C[0, :] * m.A) == m.C[1, :]


def test_no_accel_model_drops_one_output():
    m = cacc2_no_accel()
    assert m.p == 3 and m.outputs == ("gap", "rel_speed", "v")


def test_symbols_must_be_positive():
    x = sp.Symbol("x")
    with pytest.raises(ModelError, match=r"symbol x in A must be declared positive=True"):
        LinearModel("bad", ("s",), ("u",), ("y",), [[x]], [[1]], [[1]], [[1]], [[1]], [[0]])


def test_shape_errors_name_the_matrix():
    with pytest.raises(ModelError, match=r"C must be \(1, 1\); got shape \(1, 2\)"):
        LinearModel("bad", ("s",), ("u",), ("y",), [[-1]], [[1]], [[1]], [[1]], [[1, 0]], [[0]])


def test_unknown_model_name():
    with pytest.raises(ModelError, match=r"unknown model 'cacc3'; expected one of"):
        get_model("cacc3")


def test_parameter_values_are_exact(params):
    vals = parameter_values(cacc2(), params)
    assert vals[SYM.tau_prev] == sp.Rational(1, 10) and vals[SYM.r_tau] == sp.Rational(11, 10)
    assert vals[sp.Symbol("f_1", positive=True)] == 5
