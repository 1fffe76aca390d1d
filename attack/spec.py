"""Settings of the worst-case attack programs of one class (:class:`ProgramSpec`), without the solver stack.

The ``attack`` command's parser and argument checks use it; importing it does not import cvxpy (the
programs themselves are in :mod:`platoon_smo.attack.program`, which re-exports ProgramSpec).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from platoon_smo.common.errors import ParameterError

from .model import CLASSES

__all__ = ["ProgramSpec", "TAIL", "SOLVERS"]

#: the paths that solve the programs (``ProgramSpec.solver``) and the name each writes into the outputs:
#: ``highs``, the sparse programs cut at the event sample (platoon_smo.attack.sparse, the default, several times
#: faster); ``clarabel``, the full-horizon programs in cvxpy (platoon_smo.attack.program.AttackPrograms, the
#: reference path the tests compare it with)
SOLVERS = {"highs": "HiGHS simplex, warm-started (sparse LP cut at the event sample)", "clarabel": "cvxpy + Clarabel"}

#: seconds the re-simulation runs past the event sample (:data:`platoon_smo.attack.resim.TAIL`)
TAIL = 0.5


@dataclass(frozen=True)
class ProgramSpec:
    """Settings of the attack programs of one class.

    Attributes
    ----------
    cls : attack class (quantifiable, stealthy, nonstealthy)
    horizon : length [s] of the attack window
    dt : program step [s] (exact ZOH)
    start : time [s] the attack starts (healthy before)
    slide_fraction : |nu_eq| <= slide_fraction * rho keeps the observer sliding
    threshold_fraction : |nu_fil| <= threshold_fraction * nu_bar_inf (1 = the envelope itself)
    sweep : spacing [s] of the coarse grid of event samples
    clearance : crash_speed programs keep gap >= clearance [m] until ``clearance_window`` s before the
        event sample (and gap >= 0 until the event), so the crash happens at the event and not at an
        earlier grazing contact (which noise would turn into one)
    clearance_window : see ``clearance`` [s]
    solver : the path that solves the programs, a key of :data:`SOLVERS` (the same optima, within the
        solvers' tolerances)

    The defaults leave 10 % of the threshold and of rho for what the program does not model (noise,
    chattering, the sampled loop): with ``threshold_fraction = 1`` the re-simulated optimum of the
    quantifiable class crosses the C threshold on the v and a channels by a few 1e-3 (measured).
    """

    cls: str
    horizon: float = 20.0
    dt: float = 0.1
    start: float = 5.0
    slide_fraction: float = 0.9
    threshold_fraction: float = 0.9
    sweep: float = 2.0
    clearance: float = 0.5
    clearance_window: float = 1.0
    solver: str = "highs"

    def __post_init__(self):
        if self.cls not in CLASSES:
            raise ParameterError(f"attack class must be one of {list(CLASSES)}; got {self.cls!r}")
        if self.solver not in SOLVERS:
            raise ParameterError(f"solver must be one of {list(SOLVERS)}; got {self.solver!r}")
        for key in ("horizon", "dt", "sweep"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ParameterError(f"{key} must be a finite number > 0 s; got {v!r}")
        if not (np.isfinite(self.start) and self.start >= 0):
            raise ParameterError(f"start must be a finite number >= 0 s; got {self.start!r}")
        for key in ("slide_fraction", "threshold_fraction"):
            v = getattr(self, key)
            if not (np.isfinite(v) and 0 < v <= 1):
                raise ParameterError(f"{key} must be in (0, 1]; got {v!r}")
        if not (np.isfinite(self.clearance) and self.clearance >= 0):
            raise ParameterError(f"clearance must be a finite number >= 0 m; got {self.clearance!r}")
        if not (np.isfinite(self.clearance_window) and self.clearance_window >= 0):
            raise ParameterError(f"clearance_window must be a finite number >= 0 s; got {self.clearance_window!r}")
        if self.dt > self.horizon:
            raise ParameterError(f"dt = {self.dt!r} s must not exceed the horizon {self.horizon!r} s")
        for key in ("horizon", "start", "sweep"):
            ratio = getattr(self, key) / self.dt
            if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio):
                raise ParameterError(f"{key} = {getattr(self, key)!r} s must be a multiple of dt = {self.dt!r} s")

    @property
    def N(self) -> int:
        """Number of program steps."""
        return int(round(self.horizon / self.dt))

    @property
    def k_start(self) -> int:
        """Samples of healthy run before the attack."""
        return int(round(self.start / self.dt))
