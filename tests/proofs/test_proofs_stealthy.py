"""Tests of platoon_smo.proofs.stealthy: the derived generator of stealthy attacks (def:stealthy, thm:undetectable)."""

import numpy as np
import pytest
import sympy as sp
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from platoon_smo.common.errors import ParameterError, SignalError
from platoon_smo.designer.extended import extend
from platoon_smo.designer.model import SYM, cacc2, cacc2_printed
from platoon_smo.designer.params import load_params
from platoon_smo.proofs.stealthy import s, stealthy_attack, stealthy_class


def _ramp(t, a=1.0, T=2.0):
    """Ramp of slope a filtered by 1/(T s + 1): value, derivatives and integral (calculus)."""
    e = np.exp(-t / T)
    return (a * (t - T * (1 - e)), a * (1 - e), a * e / T, a * (t ** 2 / 2 - T * t + T * T * (1 - e)))


@pytest.mark.parametrize("variant, tau", [("true", SYM.tau_prev), ("nominal", SYM.r_tau * SYM.tau_prev)])
def test_chosen_design_generator(variant, tau):
    # hand-derived (module docstring): Delta u = tau s^2 + s, Delta_gap = 1/s, Delta_v = Delta_a = 0
    cls = stealthy_class(extend(cacc2(), (2, 1, 3, 4), 3), variant)
    want = sp.Matrix([s * (tau * s + 1), 1 / s, 0, 0])
    assert (cls.M - want).applyfunc(sp.cancel) == sp.zeros(4, 1)
    assert cls.kernel.cols == 0 and cls.compat.rows == 0 and cls.rank == 4


def test_printed_convention_gives_printed_signs():
    # with eq. (car_model)'s signs, Delta_(1) = -tau_hat Delta_y1'' - Delta_y1' as printed, but
    # dDelta_(2)/dt = +Delta_y1 (printed: -Delta_y1) -- erratum thm:undetectable/delta2_sign
    cls = stealthy_class(extend(cacc2_printed(), (2, 1, 3, 4), 3), "nominal")
    th = SYM.r_tau * SYM.tau_prev
    want = sp.Matrix([-s * (th * s + 1), 1 / s, 0, 0])
    assert (cls.M - want).applyfunc(sp.cancel) == sp.zeros(4, 1)


def test_compatibility_and_kernel():
    # y1 = [gap, rel_speed]: gap' = rel_speed must hold for the injections (Delta_gap = Delta_rel / s)
    cls = stealthy_class(extend(cacc2(), (1, 2, 3, 4), 2))
    assert cls.compat.rows == 1
    assert sp.cancel(cls.compat[0, 1] / cls.compat[0, 0] + 1 / s) == 0  # Delta_Y_gap - Delta_Y_rel / s = 0
    # h = p: 5 attack channels, 4 outputs -> a one-dimensional family invisible with Delta_y1 absent
    full = stealthy_class(extend(cacc2(), (1, 2, 3, 4), 4))
    assert full.kernel.cols == 1 and full.rank == 4


def test_attack_reproduces_imitated_world():
    # the true plant of car i-1 driven by u_a - Delta u: its output difference must cancel the injections
    P = load_params()
    t = np.linspace(0.0, 10.0, 5001)
    y, yd, ydd, iy = _ramp(t)
    r = stealthy_attack(t, y, yd, ydd, int_Delta_y1=iy)
    assert r["tau_used"] == "tau_prev" and r["tau"] == 0.1
    du = lambda tt: P.tau_prev * np.exp(-tt / 2) / 2 + (1 - np.exp(-tt / 2))  # noqa: E731
    sol = solve_ivp(lambda tt, x: [x[1], x[2], (-du(tt) - x[2]) / P.tau_prev], (0, 10), [0, 0, 0],
                    t_eval=t, rtol=1e-11, atol=1e-12)
    d_gap, d_rel = sol.y[0], sol.y[1]  # car i is not affected (zero initial difference)
    assert_allclose(r["Delta_y"][0], -d_gap, rtol=0, atol=1e-9)
    assert_allclose(r["Delta_y"][1], -d_rel, rtol=0, atol=1e-9)
    assert np.all(r["Delta_y"][2:] == 0)
    assert_allclose(r["Delta_u"], du(t), rtol=1e-13, atol=1e-13)


def test_attack_rejects_inconsistent_initial_condition():
    t = np.linspace(0.0, 1.0, 11)
    with pytest.raises(SignalError, match="derivative 1 of Delta_y1"):
        stealthy_attack(t, t, np.ones_like(t), np.zeros_like(t))


def test_attack_rejects_nonfinite_and_bad_variant():
    t = np.linspace(0.0, 1.0, 11)
    bad = np.zeros_like(t)
    bad[3] = np.nan
    with pytest.raises(SignalError, match="Delta_y1 must be finite"):
        stealthy_attack(t, bad, bad * 0, bad * 0)
    with pytest.raises(ParameterError, match="variant must be one of"):
        stealthy_attack(t, t * 0, t * 0, t * 0, variant="approx")


def test_attack_compatibility_violation():
    # design y1 = [gap, rel_speed]: arbitrary independent injections are not stealthy
    t = np.linspace(0.0, 1.0, 101)
    z = np.zeros((2, t.size))
    y = z.copy()
    y[0] = t ** 3
    with pytest.raises(SignalError, match="compatibility condition"):
        stealthy_attack(t, y, z, z, order=(1, 2, 3, 4), h=2)
