"""platoon_smo.proofs.trust re-derived independently: trust-dependent modes (numpy, hand cases), the T-free
IC / ramp equivalences (simulated), the EOI final value G, and the infinite-horizon bound against simulated e1.

Tolerances are named where used: NUM_TOL for numpy rank / eigenvalue decisions, SIM_RTOL for simulated
trajectories against exact equalities (integration error of expm on a grid).
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import quad_vec
from scipy.linalg import expm, null_space, orth

from platoon_smo.designer.model import parameter_values
from platoon_smo.designer.numeric import numeric_design
from platoon_smo.proofs.rank import final_value_G
from platoon_smo.proofs.trust import (
    LyapunovCertificate,
    all_time_constants,
    attack_trust,
    blocks_at,
    channel_status,
    eoi_final_value_G,
    ic_equivalent_attacks,
    infinite_horizon,
    l1_bound,
    lyapunov_certificate,
    modes_of,
    printed_poles_without_trust,
    ramp_equivalent_noise,
    trust_modes,
)

NUM_TOL = 1e-9
SIM_RTOL = 1e-9


@pytest.fixture(scope="module")
def nd():
    return numeric_design()


@pytest.fixture(scope="module")
def vals(nd):
    return parameter_values(nd.model, nd.params)


def _f(M):
    return np.array(sp.Matrix(M).evalf(), dtype=float)


# --------------------------------------------------------------------------- trust-dependent modes
def test_paper_modes_rederived_with_numpy(nd):
    """Observable subspace by SVD of [A21; A21 A11; ...], A11 restricted to it: two eigenvalues at 0."""
    A11, A21 = nd.A11, nd.A21
    Ob = np.vstack([A21 @ np.linalg.matrix_power(A11, k) for k in range(5)])
    W = orth(Ob.T)  # observable functionals (orthonormal columns)
    assert W.shape[1] == 4
    assert np.allclose((np.eye(5) - W @ W.T) @ A11.T @ W, 0, atol=NUM_TOL)  # row space of Ob is A11^T-invariant
    Ao = W.T @ A11 @ W
    lam = np.linalg.eigvals(Ao)
    n_zero = int(np.sum(np.abs(lam) < 1e-6))
    assert n_zero == 2 and sorted(np.round(lam[np.abs(lam) >= 1e-6].real, 6)) == [-10.0, round(-100 / 11, 6)]
    # the unobservable direction is the common shift p_prev + p (x1 = [p_prev, a_prev, p, v, a])
    N = null_space(Ob, rcond=NUM_TOL)
    assert N.shape[1] == 1 and np.allclose(np.abs(N[:, 0]), [2 ** -0.5, 0, 2 ** -0.5, 0, 0])


def test_paper_modes_exact(nd, vals):
    tm = trust_modes(nd.transformed, vals)
    assert [str(x) for x in tm.trust_dependent] == ["0", "0"] and tm.trust_free is False
    A11 = sp.Matrix(nd.transformed.A11).xreplace(vals)
    # left eigenvectors: w A11 = 0, and the numpy observable functionals span them
    assert tm.left * A11 == sp.zeros(2, 5)
    assert tm.names["left"] == ["-p + p_prev", "a/10 + v"]
    assert tm.names["undriven"] == ["a/10 + v"]  # the gap integrates rel_speed noise, v + a/10 nothing
    assert [list(r) for r in tm.steady_signatures.T.tolist()] == [[0, 5, 0, 0], [0, 0, 5, 0]]  # z_gap, z_v


def test_paper_modes_symbolic_hold_for_random_positive_parameters(nd):
    tm = trust_modes(nd.transformed)
    assert [str(x) for x in tm.trust_dependent] == ["0", "0"] and tm.undecided == []
    assert tm.names["left"] == ["-p + p_prev", "a*tau_i + v"]
    rng = np.random.default_rng(3)
    A11 = sp.Matrix(nd.transformed.A11)
    for _ in range(5):
        sub = {x: sp.Rational(int(rng.integers(1, 50)), int(rng.integers(1, 50))) for x in A11.free_symbols
               | tm.left.free_symbols}
        assert (tm.left.xreplace(sub) * A11.xreplace(sub)) == sp.zeros(2, 5)


@pytest.mark.parametrize("A, C, drive, dep, left, undriven", [
    ([[0, 1], [0, 0]], [[1, 0]], [[0], [1]], ["0", "0"], ["e1_1", "e1_2"], []),       # double integrator
    ([[0, 0], [0, -1]], [[0, 1]], [[1], [1]], [], [], []),                              # the 0 mode unobservable
    ([[0, 0], [0, -1]], [[1, 1]], [[0], [1]], ["0"], ["e1_1"], ["e1_1"]),               # seen but never driven
    ([[0, 0], [0, -1]], [[1, 1]], [[1], [0]], ["0"], ["e1_1"], []),                     # seen and driven
    ([[0, 1], [-1, 0]], [[1, 0]], [[0], [0]], ["-I", "I"], ["e1_1 - I*e1_2", "e1_1 + I*e1_2"],
     ["e1_1 - I*e1_2", "e1_1 + I*e1_2"]),                                               # an oscillator
    ([[-1, 0], [0, -2]], [[1, 1]], [[1], [1]], [], [], []),                             # Hurwitz: trust-free
])
def test_modes_of_small_systems_known_by_hand(A, C, drive, dep, left, undriven):
    tm = modes_of(sp.Matrix(A), sp.Matrix(C), sp.Matrix(drive))
    assert sorted(str(x) for x in tm.trust_dependent) == sorted(dep)
    assert sorted(tm.names["left"]) == sorted(left)
    assert sorted(tm.names["undriven"]) == sorted(undriven)
    assert tm.trust_free is (not dep)


# --------------------------------------------------------------------------- attacks and initial conditions
def _ext_num(nd, vals):
    ext = nd.ext
    return _f(sp.Matrix(ext.A_e).xreplace(vals)), _f(sp.Matrix(ext.F_e).xreplace(vals)), _f(sp.Matrix(ext.C_e))


def _output(A, C, x0, B=None, w=None, t=np.linspace(0, 8, 81)):
    """y(t) = C x(t), dx/dt = A x + B w (w constant), exactly by the augmented matrix exponential."""
    n = A.shape[0]
    if B is None:
        return np.array([C @ expm(A * tk) @ x0 for tk in t])
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n] = A, B @ w
    return np.array([C @ (expm(M * tk) @ np.append(x0, 1.0))[:n] for tk in t])


def test_ic_equivalent_attacks_are_indistinguishable_in_simulation(nd, vals):
    ic = ic_equivalent_attacks(nd.transformed, vals)
    assert ic.basis.cols == 2 and ic.axes == {"u_prev": False, "gap": True, "v": True, "a": False}
    A, F, C = _ext_num(nd, vals)
    x = np.random.default_rng(0).normal(0, 1, A.shape[0])
    for i in range(2):
        d, x0 = _f(ic.basis[:, i]).reshape(-1), _f(ic.witnesses[:, i]).reshape(-1)
        y_att = _output(A, C, x, F, d)
        y_ic = _output(A, C, x + x0)
        assert np.allclose(y_att, y_ic, rtol=SIM_RTOL, atol=SIM_RTOL * np.abs(y_ic).max())


def test_a_constant_u_prev_attack_is_not_an_initial_change(nd, vals):
    """No x0 reproduces the output of a constant Delta u: least squares over x0 leaves a residual."""
    A, F, C = _ext_num(nd, vals)
    t = np.linspace(0, 8, 81)
    d = np.array([1.0, 0, 0, 0])
    y_att = _output(A, C, np.zeros(A.shape[0]), F, d, t).reshape(-1)
    Phi = np.vstack([C @ expm(A * tk) for tk in t])  # y_ic = Phi x0
    x0, *_ = np.linalg.lstsq(Phi, y_att, rcond=None)
    assert np.linalg.norm(Phi @ x0 - y_att) > 0.1 * np.linalg.norm(y_att)


def test_ramp_equivalent_noise_in_simulation(nd, vals):
    """Constant rel_speed noise c plus the ramp gap attack c t gives the output of the initial change delta0."""
    ramp = ramp_equivalent_noise(nd.transformed, vals)
    assert [p["c"] for p in ramp["pairs"]] == [["1"]] and ramp["pairs"][0]["r"] == ["0", "1", "0", "0"]
    w = ramp["witnesses"][0]
    A, F, C = _ext_num(nd, vals)
    n = A.shape[0]
    D = _f(nd.ext.D)
    d0 = np.array([float(sp.Rational(x)) for x in w["delta0"]])
    r = np.array([float(sp.Rational(x)) for x in w["r"]])
    c = np.array([float(sp.Rational(x)) for x in w["c"]])
    # ramp input: augment with the time t as a state (dt/dt = 1)
    M = np.zeros((n + 2, n + 2))
    M[:n, :n], M[:n, n] = A, F @ r
    M[n, n + 1] = 1.0
    x = np.random.default_rng(1).normal(0, 1, n)
    for tk in np.linspace(0, 10, 21):
        xa = (expm(M * tk) @ np.concatenate([x, [0.0, 1.0]]))[:n]
        y_noise_ramp = C @ xa + D @ c
        y_ic = C @ expm(A * tk) @ (x + d0)
        assert np.allclose(y_noise_ramp, y_ic, rtol=SIM_RTOL, atol=SIM_RTOL * (1 + np.abs(y_ic).max()))


def test_eoi_final_value_equals_the_printed_final_value_where_ass_polesF_holds(nd, vals):
    b = blocks_at(nd.transformed, vals)
    G = eoi_final_value_G(b["A11"], b["A21"], b["F1"], b["F2"])
    assert G == final_value_G(b["A11"], b["A21"], b["F1"], b["F2"])
    assert G == sp.diag(1, -5, -5, -5)


def test_eoi_final_value_undefined_where_A21_sees_a_driven_integrator():
    A11, A21 = sp.Matrix([[0]]), sp.Matrix([[1]])
    assert eoi_final_value_G(A11, A21, sp.Matrix([[1]]), sp.Matrix([[0]])) is None


def test_paper_attack_trust(nd, vals):
    at = attack_trust(nd.transformed, vals)
    assert at.rank == 4
    assert [k for k, v in at.axes.items() if v["trust_relative"]] == ["gap", "v"]
    assert [k for k, v in at.axes.items() if v["estimate_moves_with_initial_error"]] == ["gap", "v"]
    assert all(v["quantifiable"] for v in at.axes.values())
    assert at.ic_equivalent_in_kernel_or_trust_span is True


def test_printed_poles_fail_for_every_trust_free_T(nd, vals):
    pr = printed_poles_without_trust(nd.transformed, vals)
    assert pr["applies"] is True
    assert pr["ass:polesE"]["some_T_without_trust_satisfies_it"] is False
    assert pr["ass:polesF"]["some_T_without_trust_satisfies_it"] is False
    # independent numeric check: random K with A11 - K A21 trust-free excites the unobservable zero through -K E2
    A11, A21, E1, E2 = nd.A11, nd.A21, nd.E1, nd.E2
    rng = np.random.default_rng(5)
    for _ in range(5):
        K = rng.normal(0, 1, (5, 4))
        AK, EK = A11 - K @ A21, E1 - K @ E2
        lam, Vl = np.linalg.eig(AK.T)  # left eigenvectors
        i = int(np.argmin(np.abs(lam)))
        assert abs(lam[i]) < 1e-9  # the unobservable zero stays
        assert np.abs(Vl[:, i] @ EK).max() > 1e-6  # and the noise reaches it


# --------------------------------------------------------------------------- Lyapunov certificate and L1 bounds
def test_lyapunov_certificate_is_exact_and_a_bad_one_fails():
    A = sp.Matrix([[-1, 5], [0, -2]])
    c = lyapunov_certificate(A)
    assert c.verify() and 0 < c.alpha < 1
    assert not LyapunovCertificate(A, -c.P, c.alpha).verify()
    assert not LyapunovCertificate(A, c.P, sp.Integer(3)).verify()  # decay faster than the slowest mode
    with pytest.raises(Exception, match="not Hurwitz"):
        lyapunov_certificate(sp.Matrix([[0, 1], [0, 0]]))


def test_l1_bound_of_a_first_order_system_is_exact():
    """x' = -a x + w: int_0^inf e^{-a s} ds = 1/a, so sup |x| = w_bar / a; the bound must be just above."""
    b = l1_bound(sp.Matrix([[-2]]), sp.Matrix([[1]]), sp.Matrix([[1]]), [3.0])
    assert 1.5 <= b.bound <= 1.5 * (1 + 1e-4)
    assert b.certificate.verify()


def test_l1_bound_of_an_oscillating_response_against_quadrature():
    A = sp.Matrix([[-sp.Rational(1, 5), 3], [-3, -sp.Rational(1, 5)]])
    B, c = sp.Matrix([[1], [0]]), sp.Matrix([[1, 0]])
    b = l1_bound(A, B, c, [1.0])
    An = _f(A)
    q, err = quad_vec(lambda s: abs((expm(An * s) @ np.array([1.0, 0]))[0]), 0, 200, epsabs=1e-12, limit=5000)
    assert q <= b.bound <= q * (1 + 1e-3)


def test_l1_bound_is_infinite_for_a_driven_integrator_seen_by_the_output():
    b = l1_bound(sp.Matrix([[0, 0], [0, -1]]), sp.Matrix([[1], [1]]), sp.Matrix([[1, 0]]), [1.0])
    assert b.finite is False and b.bound == np.inf
    b2 = l1_bound(sp.Matrix([[0, 0], [0, -1]]), sp.Matrix([[1], [1]]), sp.Matrix([[0, 1]]), [1.0])
    assert b2.finite is True and 1.0 <= b2.bound <= 1.0001  # the integrator is invisible to this output


def test_paper_infinite_horizon_channels(nd):
    ih = infinite_horizon(nd)
    tc = all_time_constants(nd, ih)
    st = channel_status(ih, tc)
    assert st == {"rel_speed": "all time", "z_gap": "finite horizon only", "z_v": "all time from a trusted start",
                  "z_a": "all time"}
    assert tc.e2dot_under[1] == -np.inf and tc.horizon == np.inf
    # the z_gap response to a constant admissible rel_speed noise grows like 5 * zeta1_bar * t (gap = int rel_speed)
    A11, A21, A12D = nd.A11, nd.A21, nd.A12 @ nd.D
    n = A11.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n] = A11, A12D[:, 0] * nd.zeta1_bar[0]
    for tk in (10.0, 100.0):
        e1 = (expm(M * tk) @ np.append(np.zeros(n), 1.0))[:n]
        assert (A21 @ e1)[1] == pytest.approx(5 * 0.3 * tk, rel=1e-9)


def _worst_case(A11, Bd, c, d_bar, T, steps=20000):
    """|c e1(T)| for the admissible drive w_k(t) = d_k sgn(c e^{A11 (T - t)} b_k) (the maximiser), by a
    midpoint rule on the exact impulse response: int_0^T |c e^{A11 s} b_k| ds d_k."""
    ds = T / steps
    s = (np.arange(steps) + 0.5) * ds
    Phi = expm(A11 * ds)
    X = expm(A11 * ds / 2) @ Bd
    tot = np.zeros(Bd.shape[1])
    for _ in range(steps):
        tot += np.abs(c @ X) * ds
        X = Phi @ X
    del s
    return float(tot @ d_bar)


@pytest.fixture(scope="module")
def stab():
    from platoon_smo.proofs.stabilised import stabilised_design
    return stabilised_design()


def test_infinite_horizon_bound_against_simulated_worst_case_and_random_noise(stab):
    nd, ih = stab.nd, stab.horizon
    Bd = np.hstack([nd.A12 @ nd.D, -nd.E1])
    d_bar = np.concatenate([nd.zeta1_bar, nd.eta_bar])
    rng = np.random.default_rng(11)
    for j, b in enumerate(ih.A21e1):
        assert b.finite
        wc = _worst_case(nd.A11, Bd, nd.A21[j], d_bar, T=60.0)
        assert wc <= b.bound  # the worst admissible drive stays below the bound
        # and it is nearly attained: within 2 %, or (tiny channels, where the grid's absolute Taylor remainder
        # dominates) within 1e-4 rho_j of it, negligible where the bound is used (w_j against rho_j)
        assert wc >= 0.98 * b.bound or b.bound - wc <= 1e-4 * nd.rho[j], (j, wc, b.bound, b.grid)
    # random admissible noise, held over 0.01 s, integrated exactly (ZOH): |A21 e1| stays below every bound
    n, m = nd.A11.shape[0], Bd.shape[1]
    dt = 0.01
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = nd.A11, Bd
    E = expm(M * dt)
    Ad, Bdd = E[:n, :n], E[:n, n:]
    e1 = np.zeros(n)
    peak = np.zeros(nd.p)
    w = d_bar * np.sign(rng.uniform(-1, 1, m))
    for k in range(6000):
        if k % 50 == 0:
            w = d_bar * np.sign(rng.uniform(-1, 1, m))
        e1 = Ad @ e1 + Bdd @ w
        peak = np.maximum(peak, np.abs(nd.A21 @ e1))
    assert np.all(peak <= ih.bound()), (peak, ih.bound())
