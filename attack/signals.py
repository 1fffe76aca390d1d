"""The optimal attack as a signal: exact values between the program's samples, at any finer rate.

The program holds its decision w_k over [t_k, t_k + dt]; the attack generator dg/dt = Ag g + Bg w is
linear, so g(t_k + s) = e^{Ag s} g_k + int_0^s e^{Ag r} dr Bg w_k exactly, and the injections
[Delta_u; Delta_y~] = Ca g + Da w (:class:`platoon_smo.attack.model.Generator`).  The exponentials and products
are platoon_smo.common.portable's (no BLAS or LAPACK: the same bits on every CPU).
"""

from __future__ import annotations

import numpy as np

from platoon_smo.common.errors import ParameterError
from platoon_smo.common.portable import mm, zoh

from .model import Discrete

__all__ = ["attack_on_grid", "program_attack"]


def program_attack(disc: Discrete, X: np.ndarray, W: np.ndarray) -> np.ndarray:
    """(N, 1+p) injections [Delta_u, Delta_y~(1..p)] at the program samples t_0..t_{N-1} (right limits)."""
    return disc.model.out("attack", X[:-1], W)


def attack_on_grid(disc: Discrete, X: np.ndarray, W: np.ndarray, dt_fine: float, k_end: int | None = None
                   ) -> np.ndarray:
    """Injections at t = j dt_fine, j = 0 .. k_end * (dt / dt_fine) - 1 (relative to the attack start).

    Parameters
    ----------
    disc : the discretised model the program used (step dt)
    X, W : (N+1, nx) states and (N, nw) held inputs of a solution
    dt_fine : the finer step; dt must be an integer multiple of it
    k_end : number of program intervals to cover (default all N)

    Returns
    -------
    (K, 1+p) array [Delta_u, Delta_y~(1..p)] in y~ order.

    Raises
    ------
    ParameterError
        If dt is not an integer multiple of dt_fine.
    """
    gen = disc.model.gen
    ratio = disc.dt / dt_fine
    M = int(round(ratio))
    if M < 1 or abs(ratio - M) > 1e-9 * ratio:
        raise ParameterError(f"the program step {disc.dt!r} s must be an integer multiple of the "
                             f"simulation step {dt_fine!r} s")
    N = W.shape[0] if k_end is None else int(k_end)
    ng = gen.ng
    G = X[:N, X.shape[1] - ng:] if ng else np.zeros((N, 0))
    Wk = W[:N]
    out = np.empty((N, M, gen.Ca.shape[0]))
    for m in range(M):
        if ng:
            Phi, Gam = zoh(gen.Ag, gen.Bg, m * dt_fine) if m else (np.eye(ng), np.zeros_like(gen.Bg))
            g = mm(G, Phi.T) + mm(Wk, Gam.T)
            out[:, m] = mm(g, gen.Ca.T) + mm(Wk, gen.Da.T)
        else:
            out[:, m] = mm(Wk, gen.Da.T)
    return out.reshape(N * M, -1)
