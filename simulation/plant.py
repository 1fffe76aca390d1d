"""The true vehicles and the Ploeg controller of Sec. II-A, discretised exactly for a sample-and-hold loop.

Each car j of a string of N (car 0 leads) has the state s_j = [p_j, v_j, a_j, u_j]:

    dp/dt = v,  dv/dt = a,  da/dt = (u + d - a) / tau_j                 (eq. (car_model), true tau_j)
    du/dt = -u / h_ref + kp e + kd de + u_recv / h_ref                  (Sec. II-A, Ploeg et al. 2011)

with e = y~_a(1) - (r + h_ref y~_a(3)) and de = y~_a(2) - h_ref y~_a(4) formed from the attacked, noisy
measurements of car j, u_recv the input of car j-1 as received over the network, and d an additive
engine disturbance (zero except in the imitated world of the stealthy scenario, where the car "really
applies" the input the attacker pretends it sent).  Car 0 (the leader) has no controller: du_0/dt = 0,
u_0(0) = 0, so it drives at constant speed unless d moves it.  Car j broadcasts the input its engine
receives, u_j + d_j.

The loop samples the measurements at t_k and holds e, de, u_recv and d over [t_k, t_k + dt]; the car
and controller dynamics are linear, so the step is the exact zero-order-hold discretisation
s_{k+1} = Ad s_k + Bd w_k with w = [e, de, u_recv, d] (matrix exponential; no integration error).
The measurement sign convention is the designer's (positive gap while car j is behind car j-1, rel_speed
= v_{j-1} - v_j; erratum ``eq:car_model/sign``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from platoon_smo.common.errors import ParameterError
from platoon_smo.designer.params import Params

__all__ = ["Platoon", "build_platoon", "car_matrices", "zoh", "STATE_NAMES", "INPUT_NAMES"]

#: per-car state
STATE_NAMES = ("p", "v", "a", "u")
#: per-car held input over one sample
INPUT_NAMES = ("e", "de", "u_recv", "d")


def car_matrices(tau: float, h_ref: float, kp: float, kd: float, leader: bool) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time (A, B) of one car with its controller, state [p, v, a, u], input [e, de, u_recv, d].

    The leader has no controller (its row of u is zero), so u stays at its initial value 0.
    """
    A = np.zeros((4, 4))
    B = np.zeros((4, 4))
    A[0, 1] = 1.0
    A[1, 2] = 1.0
    A[2, 2] = -1.0 / tau
    A[2, 3] = 1.0 / tau
    B[2, 3] = 1.0 / tau
    if not leader:
        A[3, 3] = -1.0 / h_ref
        B[3, 0] = kp
        B[3, 1] = kd
        B[3, 2] = 1.0 / h_ref
    return A, B


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation: expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]].

    Examples
    --------
    >>> Ad, Bd = zoh(np.array([[0.0]]), np.array([[1.0]]), 0.5)   # integrator: Ad = 1, Bd = dt
    >>> float(Ad[0, 0]), float(Bd[0, 0])
    (1.0, 0.5)
    """
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = expm(M * dt)
    return E[:n, :n], E[:n, n:]


@dataclass(frozen=True)
class Platoon:
    """A string of N cars (car 0 leads), exactly discretised at dt.

    Attributes
    ----------
    n : number of cars N >= 2 (N - 1 links; link j is car j observing car j-1)
    dt : sample time [s]
    tau : (N,) true engine time constants tau_j
    L : car length L_i [m] (all cars)
    h_ref, r, kp, kd : Ploeg controller (Sec. II-A)
    A, B : (N, 4, 4) continuous-time matrices per car
    Ad, Bd : (N, 4, 4) exact zero-order-hold matrices per car
    s0 : (N, 4) initial states [p, v, a, u]
    """

    n: int
    dt: float
    tau: np.ndarray
    L: float
    h_ref: float
    r: float
    kp: float
    kd: float
    A: np.ndarray
    B: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    s0: np.ndarray

    def measure(self, s: np.ndarray) -> np.ndarray:
        """Noise-free y~ of every link, (N-1, 4): [gap, rel_speed, v_j, a_j] for car j = 1..N-1."""
        gap = s[:-1, 0] - s[1:, 0] - self.L
        rel = s[:-1, 1] - s[1:, 1]
        return np.stack([gap, rel, s[1:, 1], s[1:, 2]], axis=1)

    def controller_inputs(self, y_meas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """e and de of the Ploeg controller from the (attacked, noisy) y~ of each link, (N-1,) each."""
        e = y_meas[:, 0] - (self.r + self.h_ref * y_meas[:, 2])
        de = y_meas[:, 1] - self.h_ref * y_meas[:, 3]
        return e, de


def build_platoon(params: Params, n_vehicles: int = 2, dt: float | None = None) -> Platoon:
    """The platoon of Table 1: car 0 and car 1 start as in Table 1; further cars repeat the same spacing.

    Parameters
    ----------
    params : Params (Table 1 and the [simulation] table)
    n_vehicles : N >= 2
    dt : sample time; default params.dt

    Raises
    ------
    ParameterError
        If N < 2 or dt is not positive.
    """
    if isinstance(n_vehicles, bool) or not isinstance(n_vehicles, (int, np.integer)) or n_vehicles < 2:
        raise ParameterError(f"the number of vehicles must be an integer >= 2; got {n_vehicles!r}")
    dt = params.dt if dt is None else float(dt)
    if not (np.isfinite(dt) and dt > 0):
        raise ParameterError(f"dt must be a positive number of seconds; got {dt!r}")
    n = int(n_vehicles)
    ini = params.initial
    # car 0 = car i-1 of Table 1, car 1 = car i; car j >= 2 copies car 1's engine and the same spacing
    tau = np.array([params.tau_prev] + [params.tau] * (n - 1))
    spacing = ini["p_prev"] - ini["p"]
    s0 = np.zeros((n, 4))
    s0[0] = [ini["p_prev"], ini["v_prev"], ini["a_prev"], 0.0]
    for j in range(1, n):
        s0[j] = [ini["p_prev"] - j * spacing, ini["v"], ini["a"], ini["a"]]  # u(0) = a(0): engine at rest
    A = np.zeros((n, 4, 4))
    B = np.zeros((n, 4, 4))
    Ad = np.zeros((n, 4, 4))
    Bd = np.zeros((n, 4, 4))
    for j in range(n):
        A[j], B[j] = car_matrices(tau[j], params.h_ref, params.kp, params.kd, leader=(j == 0))
        Ad[j], Bd[j] = zoh(A[j], B[j], dt)
    return Platoon(n, dt, tau, params.L, params.h_ref, params.r, params.kp, params.kd, A, B, Ad, Bd, s0)
