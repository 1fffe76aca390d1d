"""The information limit of a u_prev step when u_{i-1} arrives as V2V messages, held between them.

The paper's model receives u_{i-1}(t) itself.  A V2V link delivers samples: a message every ``period`` T
(10 Hz: T = 0.1 s), which the receiver holds.  Between two messages the true u_{i-1} is unknown; all a
detector may assume is a bound on how fast it moves, |du_{i-1}/dt| <= J (the residuals' jerk bound,
:data:`JERK_BOUND`, also the one of their input-holding term).  Then a step of |S| < J T / 4 on the messages
is seen by **no** detector with zero false alarms, at any sensor rate and for all time:

* the attacked world: true input u (constant on the cruise drive), messages u(t_m) + S from the onset;
* a healthy world with the same leader and the true input u' = u + z, where z = 0 before the onset, rises
  from 0 to S over the last period before it (slope S / T <= J) and afterwards dips from S to S - D_m and
  back within each period m (slope 2 D_m / T <= J, so 0 <= D_m <= J T / 2), so that z(t_m) = S at every
  message: the healthy messages u'(t_m) are the attacked ones;
* the two worlds differ in the leader's acceleration by the lag of z, in rel_speed by its integral and in the
  gap by the double integral; car i's own signals are the same (its input is computed from the same data);
* with D_m = 2 S from some period M on, z has zero mean per period and the difference is periodic; before M
  the depths D_m are chosen by an LP (cvxpy + Clarabel) so that the difference reaches that periodic orbit at
  t_M and stays inside the noise: |Delta gap| <= 2 zeta_bar[gap], |Delta rel_speed| <= 2 zeta_bar[rel_speed]
  at every sample of a fine grid; the attacked world's noise + Delta y / 2 and the healthy one's - Delta y / 2
  are then both admissible and give the same data.

The orbit needs D = 2 S <= J T / 2, i.e. |S| <= J T / 4, and reaching it needs a period mean S - D_m / 2 < 0,
i.e. |S| < J T / 4: a step of at least J T / 4 is not decided by this argument.  The proof is the solved LP
(status checked) re-simulated exactly (the lag driven by a piecewise-linear z: closed-form first-order hold),
its largest ratio within the noise and its end state on the orbit within :data:`ORBIT_TOL`.  The structured
model's leader (a constant unknown tau_{i-1}) is the same in both worlds, so the argument holds for it; under the
paper's model the healthy world's eta~ = (r_tau - 1)(u' - a') moves by at most max|r_tau - 1| 2 S (0.5 m/s^2 at
S = 1.25), inside eta_bar on the cruise drive, and that model already hides every u_prev step of at most 2 eta_bar.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

#: |d u_{i-1}/dt| <= JERK_BOUND m/s^3: the jerk of the predecessor's commanded acceleration the residuals assume
#: (codegen.residual.design_all's input-holding term uses the same number)
JERK_BOUND = Fraction(50)
#: the V2V message period [s] of the limit table's row (10 Hz, the issue's realistic rate)
V2V_PERIOD = Fraction(1, 10)
#: fine samples per message period of the witness (even: the dip's vertex is a sample)
N_FINE = 100
#: periods of the LP's transient before the periodic orbit
N_TRANSIENT = 40
#: the re-simulated witness must end on the orbit within this (m/s^2, m/s, m)
ORBIT_TOL = 1e-9
#: accepted Clarabel statuses, and the margin below 1 the LP's ratio must keep
_ACCEPTED = ("optimal",)
RATIO_TOL = 1e-6


def hidden_up_to(period=V2V_PERIOD, jerk=JERK_BOUND) -> Fraction:
    """J T / 4 (exact): below it a u_prev step under a V2V hold of ``period`` s is undetectable."""
    return Fraction(jerk) * Fraction(period) / 4


def _foh_step(tau: float, h: float) -> np.ndarray:
    """The exact one-step map of (a, v, g) for tau a' = z - a, v' = a, g' = v, z linear over the step:
    x_{k+1} = P x_k + q0 z_k + q1 z_{k+1} (rows a, v, g; columns of P: a, v, g)."""
    from platoon_smo.common.portable import exp

    e = float(exp(-h / tau))
    i0 = tau * (1 - e)                        # int_0^h e^{-t/tau}
    i1 = tau * h - tau * i0                   # int_0^h (h - t) e^{-t/tau}
    P = np.array([[e, 0.0, 0.0], [i0, 1.0, 0.0], [i1, h, 1.0]])
    # the responses to z(t) = z_k (1 - t/h) + z_{k+1} t / h from rest, in closed form
    ra1 = h - i0                              # a(h) for z = t / h, times h
    rv1 = h * h / 2 - tau * h + tau * i0      # int a for z = t / h, times h
    rg1 = h ** 3 / 6 - tau * h * h / 2 + tau * i1  # int (h - t) a, for z = t / h, times h
    step = np.array([1 - e, h - i0, h * h / 2 - i1])  # z = 1 over the step
    lin = np.array([ra1, rv1, rg1]) / h
    return np.column_stack([P, step - lin, lin])


def _simulate(M: np.ndarray, z: np.ndarray, x0=None) -> np.ndarray:
    """States (len(z), 3) of the FOH map ``M`` driven by the vertex values ``z`` from ``x0`` (default rest)."""
    P, q0, q1 = M[:, :3], M[:, 3], M[:, 4]
    X = np.empty((z.size, 3))
    X[0] = 0.0 if x0 is None else x0
    for k in range(z.size - 1):
        X[k + 1] = P @ X[k] + q0 * z[k] + q1 * z[k + 1]
    return X


def _tri(n: int) -> np.ndarray:
    """0 -> 1 -> 0 over one period, at its n + 1 fine samples."""
    j = np.arange(n + 1)
    return 1.0 - np.abs(2.0 * j / n - 1.0)


def _waveforms(S: float, n: int, m_tr: int, n_tail: int) -> tuple[np.ndarray, np.ndarray]:
    """The vertex values of z on the fine grid of one ramp period, ``m_tr`` free periods and ``n_tail`` periods of
    the orbit (D = 2 S): (z with every free depth 0, the unit dip -tri of free period 0 alone)."""
    K = (1 + m_tr + n_tail) * n + 1
    z0 = np.full(K, S)
    z0[:n + 1] = S * np.arange(n + 1) / n                   # the ramp to S before the onset
    tri = _tri(n)
    for m in range(1 + m_tr, 1 + m_tr + n_tail):            # the orbit's periods
        z0[m * n:(m + 1) * n + 1] = S - 2 * S * tri
    dip = np.zeros(K)
    dip[n:2 * n + 1] = -tri
    return z0, dip


def witness(params, size, period=V2V_PERIOD, jerk=JERK_BOUND, n: int = N_FINE, m_tr: int = N_TRANSIENT,
            n_tail: int = 2) -> dict:
    """The healthy world of the module's argument for a u_prev step of ``size`` (LP over the transient depths).

    Returns ``ratio`` (the largest |Delta y_j| / (2 zeta_bar_j) over the ramp, the transient and a period of the
    orbit, re-simulated), ``orbit_error`` (the state's change over the last period: 0 on the orbit), the LP's
    ``status`` and the depths; ``ratio`` None when the argument does not apply (|size| >= J T / 4)."""
    import cvxpy as cp

    S, T, J = abs(float(size)), float(period), float(jerk)
    if Fraction(repr(abs(float(size)))) >= hidden_up_to(period, jerk):
        return {"ratio": None, "status": "not applicable: |size| >= J T / 4", "orbit_error": None}
    M = _foh_step(float(params.tau_prev), T / n)
    z0, dip = _waveforms(S, n, m_tr, n_tail)
    X0, R = _simulate(M, z0), _simulate(M, dip)
    K = z0.size
    # the response to depth m is the dip's, delayed by m periods (the map is the same every step)
    A = np.zeros((m_tr, K, 3))
    for m in range(m_tr):
        A[m, m * n:] = R[:K - m * n]
    zb = np.asarray(params.zeta_bar, dtype=float)
    lim = np.array([2 * zb[0], 2 * zb[1]])                  # gap (the g state), rel_speed (the v state)
    D, rho = cp.Variable(m_tr), cp.Variable()
    Y = [X0[:, 2] + A[:, :, 2].T @ D, X0[:, 1] + A[:, :, 1].T @ D]
    end, prev = K - 1, K - 1 - n
    cons = [D >= 0, D <= J * T / 2,
            X0[end] - X0[prev] + (A[:, end, :] - A[:, prev, :]).T @ D == 0]
    cons += [cp.abs(Y[c]) <= rho * lim[c] for c in range(2)]
    prob = cp.Problem(cp.Minimize(rho), cons)
    prob.solve(solver=cp.CLARABEL)
    if prob.status not in _ACCEPTED or D.value is None:
        return {"ratio": None, "status": prob.status, "orbit_error": None}
    depth = np.clip(D.value, 0.0, J * T / 2)                  # inside the slope bound exactly
    z = z0 + np.tensordot(depth, np.stack([np.roll(dip, m * n) for m in range(m_tr)]), axes=1)
    X = _simulate(M, z)
    ratio = float(max(np.max(np.abs(X[:, 2])) / lim[0], np.max(np.abs(X[:, 1])) / lim[1]))
    return {"ratio": ratio, "status": prob.status, "lp_ratio": float(rho.value),
            "orbit_error": float(np.max(np.abs(X[end] - X[prev]))), "depths": depth.tolist(),
            "max_slope": float(max(S / T, 2 * depth.max() / T)), "jerk": J}


def verdict(params, size, period=V2V_PERIOD, jerk=JERK_BOUND) -> dict:
    """detectable False (with the witness) for |size| < J T / 4 when the witness is inside the noise and on its
    orbit, else None (not decided by this argument)."""
    up = hidden_up_to(period, jerk)
    w = witness(params, size, period, jerk)
    ok = w["ratio"] is not None and w["ratio"] <= 1 - RATIO_TOL and w["orbit_error"] <= ORBIT_TOL
    return {"detectable": False if ok else None, "hidden_up_to": float(up), "period_s": float(period),
            "jerk": float(jerk), "ratio": w["ratio"], "orbit_error": w["orbit_error"], "status": w["status"],
            "argument": argument(period, jerk)}


def argument(period=V2V_PERIOD, jerk=JERK_BOUND) -> str:
    """The argument in one sentence (no LP: the class's text)."""
    return (f"V2V every {float(period):g} s held, |du_(i-1)/dt| <= {float(jerk):g} m/s^3: a healthy u_(i-1) that "
            f"dips between the messages hides a step of less than J T / 4 = {float(hidden_up_to(period, jerk)):g} "
            "m/s^2 (proofs/v2v_hold.py)")
