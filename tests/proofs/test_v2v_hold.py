"""The V2V-hold limit (proofs/v2v_hold.py): a u_prev step of less than J T / 4 on 10 Hz messages is a healthy
u_{i-1} that dips between them.  The witness is checked as a healthy world independently of the module's own
re-simulation: its input keeps the jerk bound and meets every message, and a finer integration of the leader's
difference stays inside the noise and comes back to its orbit."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from platoon_smo.designer.params import load_params
from platoon_smo.proofs import v2v_hold

#: the closed-form step against a midpoint integration of 4000 sub-steps (error O(h^2 / 4000^2))
FOH_TOL = 1e-9


@pytest.fixture(scope="module")
def params():
    return load_params()


def _ode(z0, z1, x, tau, h, n=4000):
    """tau a' = z - a, v' = a, g' = v over one step, z linear from z0 to z1, by the midpoint rule."""
    dt = h / n
    for j in range(n):
        t = (j + 0.5) / n
        zm = z0 + (z1 - z0) * t
        a, v, g = x
        am = a + 0.5 * dt * (zm - a) / tau
        vm = v + 0.5 * dt * a
        x = np.array([a + dt * (zm - am) / tau, v + dt * am, g + dt * vm])
    return x


def test_first_order_hold_step_is_the_ode(params):
    tau, h = float(params.tau_prev), 1e-3
    M = v2v_hold._foh_step(tau, h)
    x = np.array([0.3, -0.1, 0.02])
    for z0, z1 in ((0.0, 1.0), (1.0, 1.0), (2.0, -1.5)):
        exact = M[:, :3] @ x + M[:, 3] * z0 + M[:, 4] * z1
        assert np.max(np.abs(exact - _ode(z0, z1, x, tau, h))) < FOH_TOL


def test_the_bound_is_j_t_over_4_exactly():
    assert v2v_hold.hidden_up_to() == Fraction(5, 4)
    assert v2v_hold.hidden_up_to(Fraction(1, 20), 20) == Fraction(1, 4)


@pytest.mark.parametrize("size", [0.25, 1.0, 1.2])
def test_steps_below_the_bound_are_undetectable(params, size):
    v = v2v_hold.verdict(params, size)
    assert v["detectable"] is False and v["ratio"] < 1 and v["orbit_error"] <= v2v_hold.ORBIT_TOL


@pytest.mark.parametrize("size", [1.25, 2.0])
def test_steps_at_or_above_the_bound_are_not_decided(params, size):
    assert v2v_hold.verdict(params, size)["detectable"] is None


def test_a_smaller_jerk_bound_hides_less(params):
    """At J = 30 m/s^3 the bound is 0.75 m/s^2: 1 m/s^2 is no longer hidden by this argument, 0.5 still is."""
    assert v2v_hold.verdict(params, 1.0, jerk=30)["detectable"] is None
    assert v2v_hold.verdict(params, 0.5, jerk=30)["detectable"] is False


def test_without_a_transient_there_is_no_witness(params):
    """The ramp before the onset leaves a velocity offset that the orbit alone cannot take back: with no free
    periods the LP is infeasible (the periodicity constraint is not vacuous)."""
    w = v2v_hold.witness(params, 1.0, m_tr=0)
    assert w["ratio"] is None


def test_the_witness_is_a_healthy_world(params):
    """Independent check: the input meets every message and the jerk bound; integrated 4x finer, the leader's
    difference stays inside 2 zeta_bar and is periodic at the end."""
    S, T, J, n = 1.0, float(v2v_hold.V2V_PERIOD), float(v2v_hold.JERK_BOUND), v2v_hold.N_FINE
    w = v2v_hold.witness(params, S)
    depth = np.array(w["depths"])
    z0, dip = v2v_hold._waveforms(S, n, depth.size, 2)
    z = z0 + sum(d * np.roll(dip, m * n) for m, d in enumerate(depth))
    msgs = z[n::n]
    assert np.all(z[:1] == 0) and np.allclose(msgs, S, atol=1e-12)           # healthy messages = attacked ones
    assert np.max(np.abs(np.diff(z))) / (T / n) <= J * (1 + 1e-12)          # |du'/dt| <= J
    fine = 4
    zf = np.interp(np.arange((z.size - 1) * fine + 1) / fine, np.arange(z.size), z)
    X = v2v_hold._simulate(v2v_hold._foh_step(float(params.tau_prev), T / n / fine), zf)
    zb = np.asarray(params.zeta_bar, dtype=float)
    assert np.max(np.abs(X[:, 2])) <= 2 * zb[0] and np.max(np.abs(X[:, 1])) <= 2 * zb[1]
    per = n * fine
    assert np.max(np.abs(X[-1] - X[-1 - per])) <= v2v_hold.ORBIT_TOL


def test_the_limit_section_lists_the_class(params):
    from platoon_smo.proofs.limit import cached_section

    sec = cached_section(params)
    cls = [c for c in sec["undetectable"] if "V2V hold" in c["class"]]
    assert len(cls) == 1
    got = {i["size"]: i["detectable"] for i in cls[0]["instances"]}
    assert got == {0.25: False, 0.5: False, 1.0: False, 2.0: None}
    assert any("V2V" in f for f in sec["findings"])
