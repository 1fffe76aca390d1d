"""Worst-case undetected attacks: one linear program per event sample, in cvxpy solved by Clarabel (the reference
path, ``ProgramSpec(solver="clarabel")``) or as the same program in sparse form solved by HiGHS
(:mod:`platoon_smo.attack.sparse`, the default).

Symbols: Delta = [Delta_u; Delta_y2], Delta_y1, nu_eq, nu_fil (EOI), rho, Delta_bar, nu_bar_inf (the
threshold envelope of :mod:`platoon_smo.attack.envelope`); gap and rel_speed are the true ones.

Formulation (exact at the samples of the ZOH model of :mod:`platoon_smo.attack.model`)
-----------------------------------------------------------------------------------
Variables: the states X_0..X_N and the held inputs w_0..w_{N-1} of the attack generator of one class.
Constraints, for every sample j up to the event sample k (right and left limits where the signal jumps):

* X_0 = healthy state at the attack start, X_{j+1} = Ad X_j + Bd w_j;
* |Delta_u| <= Delta_u_bar, |Delta_y~(i)| <= Delta_y_bar(i) (ass:bound) at every sample of the horizon;
* |nu_fil_j| <= f_thr nu_bar_inf                  (undetected: below the threshold);
* |nu_eq_j| <= f_slide rho                          (the observer keeps sliding, so nu_eq is the EOI's input).

Harm, two convex versions (the minimum over samples of the gap is concave in the attack, so the
program is solved for each candidate event sample k and the best k is kept -- exact over the grid):

* ``min_gap``:  minimise gap_k;
* ``crash_speed``: maximise the closing speed -rel_speed_k subject to gap_j >= 0 for j < k (and
  >= clearance until clearance_window before k: no grazing contact earlier) and gap_k <= 0 (k is the
  first sample at or past contact).  Only k with min_gap(k) <= 0 are tried.

The status of each solve must be in :data:`ACCEPTED`; the solution is re-simulated with numpy and every
constraint re-checked (tolerances :data:`VERIFY_RTOL`, :data:`VERIFY_ATOL`), else
:class:`~platoon_smo.common.errors.SolverFailed`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from platoon_smo.common.errors import ParameterError, SolverFailed
from platoon_smo.common.portable import mm, mv
from platoon_smo.designer.numeric import NumericDesign

from .model import Discrete, build_model, discretise
from .spec import ProgramSpec

__all__ = ["ProgramSpec", "Solution", "ClassResult", "AttackPrograms", "solve_class", "ACCEPTED",
           "VERIFY_RTOL", "VERIFY_ATOL", "attack_bounds", "CLARABEL_ATTEMPTS", "healthy_start"]

#: solver statuses accepted as a solution (anything else raises SolverFailed)
ACCEPTED = frozenset({"optimal"})  # cvxpy.OPTIMAL (cvxpy is imported by the reference path only)
#: statuses accepted for a crash program (no crash possible at that sample)
ACCEPTED_CRASH = frozenset({"optimal", "infeasible"})  # cvxpy.OPTIMAL, cvxpy.INFEASIBLE
#: Clarabel settings tried in turn: the defaults, then a larger static regularisation (the stealthy
#: programs are degenerate -- nu_eq is nearly independent of the attack -- and the default
#: factorisation can stall at NumericalError a few digits short of the optimum), then no equilibration
CLARABEL_ATTEMPTS = ({}, {"static_regularization_constant": 1e-7}, {"equilibrate_enable": False})
#: re-verification: a constraint g <= b counts as satisfied if g - b <= VERIFY_ATOL + VERIFY_RTOL |b|
VERIFY_RTOL = 1e-6
VERIFY_ATOL = 1e-6
#: bound used for constraints switched off after the event sample
_OFF = 1e4


def attack_bounds(nd: NumericDesign) -> np.ndarray:
    """[Delta_u_bar, bound on each of the four measurements [gap, rel_speed, v, a]] (ass:bound): Delta_y_bar
    of the model's outputs; 0 on a measurement outside the model (these programs attack the design's channels)."""
    from platoon_smo.simulation.loop import MEASUREMENTS, observer_rows

    P = nd.params
    out = np.zeros(1 + len(MEASUREMENTS))
    out[0] = P.Delta_u_bar
    out[[1 + r for r in observer_rows(nd)]] = np.asarray(P.Delta_y_bar, dtype=float)
    return out


@dataclass
class Solution:
    """One solved program: the event sample, the attack inputs, the states, the verification."""

    objective: str  #: "min_gap" or "crash_speed"
    k: int  #: event sample (0..N) counted from the attack start
    value: float  #: gap_k [m] (min_gap) or closing speed v_i - v_{i-1} at k [m/s] (crash_speed)
    status: str
    W: np.ndarray  #: (N, nw) held inputs
    X: np.ndarray  #: (N+1, nx) re-simulated states
    verification: dict


@dataclass
class ClassResult:
    """The outcome of the programs of one class."""

    spec: ProgramSpec
    threshold: np.ndarray  #: (p,) nu_bar_inf used (y order), before threshold_fraction
    disc: Discrete
    X_start: np.ndarray
    min_gap: Solution  #: best min-gap program over the grid
    crash: Solution | None  #: best crash-speed program (None: no crash possible in the horizon)
    first_crash_k: int | None  #: earliest event sample with min gap <= 0 found
    sweep: list = field(default_factory=list)  #: [(objective, k, status, value)]

    @property
    def best(self) -> Solution:
        """The crash-speed optimum when a crash is possible, else the min-gap optimum."""
        return self.crash if self.crash is not None else self.min_gap


class _ProgramsBase:
    """What the two paths share: the bounds of one class, the clearance, the re-verification of a solution."""

    def __init__(self, disc: Discrete, X_start: np.ndarray, spec: ProgramSpec, threshold: np.ndarray):
        nd = disc.model.nd
        self.disc, self.spec, self.N = disc, spec, spec.N
        self.thr = np.asarray(threshold, float) * spec.threshold_fraction
        self.slide = spec.slide_fraction * nd.rho
        self.bars = attack_bounds(nd)
        self.X_start = np.asarray(X_start, float)

    def _check_k(self, k: int) -> None:
        if not 1 <= k <= self.N:
            raise ParameterError(f"event sample k must be in 1..{self.N}; got {k}")

    def _finish(self, objective: str, k: int, W: np.ndarray, status: str, solver_val: float, settings: dict
                ) -> Solution:
        """Re-simulate and re-verify the inputs W the solver returned (``solver_val``: its objective, harm sign).

        Raises
        ------
        SolverFailed
            The re-verification fails, or the re-simulated objective differs from the solver's.
        """
        X, ver = self.verify(W, k, objective)
        val = mv(X[k], self.disc.model.outputs["gap" if objective == "min_gap" else "rel_speed"][0][0])
        if objective == "crash_speed":
            val = -val
        ver["objective_solver"] = float(solver_val)
        ver["solver_settings"] = dict(settings)
        if abs(val - solver_val) > VERIFY_ATOL + VERIFY_RTOL * max(1.0, abs(val)) * 10:
            raise SolverFailed(f"{self.spec.cls} {objective} k={k}: status {status!r} but the "
                               f"re-simulated objective {val!r} differs from the solver's {solver_val!r}")
        return Solution(objective, k, float(val), status, W, X, ver)

    def _clearance(self, k: int) -> np.ndarray:
        """Lower bound on gap_j for j < k in the crash program: clearance until the window, then 0."""
        cl = np.zeros(self.N + 1)
        kw = k - int(round(self.spec.clearance_window / self.spec.dt))
        if kw > 0:
            cl[:kw] = self.spec.clearance
        return cl

    def verify(self, W: np.ndarray, k: int, objective: str) -> tuple[np.ndarray, dict]:
        """Re-simulate W with numpy and recompute every constraint's worst violation up to sample k.

        Raises
        ------
        SolverFailed
            If any violation exceeds VERIFY_ATOL + VERIFY_RTOL |bound|.
        """
        m = self.disc.model
        X = self.disc.simulate(self.X_start, W)
        rows = {}

        def check(name, val, bound):
            excess = np.abs(val) - bound
            worst = float(np.max(excess - VERIFY_RTOL * np.abs(bound))) if val.size else -np.inf
            rows[name] = float(np.max(excess)) if val.size else None
            return worst <= VERIFY_ATOL

        ok = True
        for lim, Xs in (("right", X[:-1]), ("left", X[1:])):
            ok &= check(f"attack_{lim}", m.out("attack", Xs, W), self.bars[None, :])
            ok &= check(f"nu_eq_{lim}", m.out("nu_eq", Xs, W)[:k], self.slide[None, :])
        nu = mm(X[: k + 1], m.outputs["nu_fil"][0].T)
        ok &= check("nu_fil", nu, self.thr[None, :])
        gap = mv(X, m.outputs["gap"][0][0])
        if objective == "crash_speed":
            rows["gap_before"] = float(np.max(self._clearance(k)[:k] - gap[:k])) if k else None
            rows["gap_at"] = float(gap[k])
            ok &= (rows["gap_before"] is None or rows["gap_before"] <= VERIFY_ATOL) and gap[k] <= VERIFY_ATOL
        margin = self.thr[None, :] - np.abs(nu)
        env = self.thr / self.spec.threshold_fraction
        ver = {"max_excess": rows, "passed": bool(ok),
               "threshold_margin_min": [float(x) for x in margin.min(axis=0)],
               "envelope_margin_min": [float(x) for x in (env[None, :] - np.abs(nu)).min(axis=0)],
               "rtol": VERIFY_RTOL, "atol": VERIFY_ATOL}
        if not ok:
            raise SolverFailed(f"{self.spec.cls} {objective} k={k}: solver reported optimal but the "
                               f"re-simulated solution violates constraints: {rows}")
        return X, ver



class AttackPrograms(_ProgramsBase):
    """The two parametrised LPs of one class in cvxpy (compiled once, re-solved for each event sample k by
    Clarabel): the reference path."""

    def __init__(self, disc: Discrete, X_start: np.ndarray, spec: ProgramSpec, threshold: np.ndarray):
        import cvxpy as cp

        super().__init__(disc, X_start, spec, threshold)
        m = disc.model
        N, nx, nw, p = spec.N, m.nx, m.nw, m.nd.p
        X = cp.Variable((N + 1, nx), name="X")
        W = cp.Variable((N, nw), name="w")
        self.X, self.W = X, W

        def out(name, Xs):
            C, D = m.outputs[name]
            return Xs @ C.T + W @ D.T

        cons = [X[0] == self.X_start, X[1:] == X[:-1] @ disc.Ad.T + W @ disc.Bd.T]
        for Xs in (X[:-1], X[1:]):
            a = out("attack", Xs)
            cons += [a <= self.bars[None, :], -a <= self.bars[None, :]]
        self.Thr = cp.Parameter((N + 1, p), nonneg=True, name="threshold")
        self.Slide = cp.Parameter((N, p), nonneg=True, name="slide")
        nu = X @ m.outputs["nu_fil"][0].T
        cons += [nu <= self.Thr, -nu <= self.Thr]
        for Xs in (X[:-1], X[1:]):
            q = out("nu_eq", Xs)
            cons += [q <= self.Slide, -q <= self.Slide]
        gap = (X @ m.outputs["gap"][0].T)[:, 0]
        rel = (X @ m.outputs["rel_speed"][0].T)[:, 0]
        self.c = cp.Parameter(N + 1, name="select")
        self.mask = cp.Parameter(N + 1, nonneg=True, name="before")
        self.clear = cp.Parameter(N + 1, nonneg=True, name="clearance")
        self.p_gap = cp.Problem(cp.Minimize(self.c @ gap), cons)
        self.p_crash = cp.Problem(cp.Minimize(self.c @ rel),
                                  cons + [cp.multiply(self.mask, gap) >= self.clear, self.c @ gap <= 0])

    def _set(self, k: int) -> None:
        N, p = self.N, self.thr.size
        self._check_k(k)
        T = np.full((N + 1, p), _OFF)
        T[: k + 1] = self.thr
        S = np.full((N, p), _OFF)
        S[:k] = self.slide
        self.Thr.value = T
        self.Slide.value = S
        c = np.zeros(N + 1)
        c[k] = 1.0
        self.c.value = c
        mask = np.zeros(N + 1)
        mask[:k] = 1.0
        self.mask.value = mask
        self.clear.value = self._clearance(k)

    def solve(self, objective: str, k: int) -> Solution | None:
        """Solve the ``min_gap`` or ``crash_speed`` program for event sample k.

        Returns None for an infeasible crash program (no crash at k).

        Raises
        ------
        SolverFailed
            Status outside the accepted set, or the re-verification fails.
        """
        import cvxpy as cp

        self._set(k)
        prob = self.p_gap if objective == "min_gap" else self.p_crash
        accepted = ACCEPTED if objective == "min_gap" else ACCEPTED_CRASH
        tried = []
        for settings in CLARABEL_ATTEMPTS:
            try:
                with warnings.catch_warnings():  # the status is checked explicitly below
                    warnings.simplefilter("ignore", UserWarning)
                    prob.solve(solver=cp.CLARABEL, **settings)
            except cp.error.SolverError as exc:
                tried.append((settings, f"SolverError: {exc}"))
                continue
            tried.append((settings, prob.status))
            if prob.status in accepted:
                break
        else:
            raise SolverFailed(f"{self.spec.cls} {objective} k={k}: no Clarabel attempt returned a status in "
                               f"{sorted(accepted)}: {tried}")
        if prob.status == cp.INFEASIBLE:
            return None
        W = np.asarray(self.W.value, float)
        solver_val = prob.value if objective == "min_gap" else -prob.value
        return self._finish(objective, k, W, prob.status, solver_val, {"solver": "clarabel", **tried[-1][0]})


def healthy_start(disc: Discrete, spec: ProgramSpec) -> np.ndarray:
    """The state at the attack start after a healthy (w = 0) run from Table 1's initial state."""
    W0 = np.zeros((spec.k_start, disc.model.nw))
    return disc.simulate(disc.model.X0, W0)[-1]


def _grid(N: int, step: int) -> list[int]:
    ks = list(range(step, N + 1, step))
    if not ks or ks[-1] != N:
        ks.append(N)
    return ks


def _refine(evaluate, kb: int, step: int, lo: int, hi: int, better) -> int:
    """Local search at sample resolution around grid sample ``kb``: halve the spacing, move to the
    best of kb - s, kb, kb + s (within [lo, hi]) until s = 1.  Returns the best sample found."""
    s = step
    while s > 1:
        s = (s + 1) // 2
        for k in (kb - s, kb + s):
            if lo <= k <= hi and better(evaluate(k), evaluate(kb)):
                kb = k
    return kb


def _programs(disc: Discrete, X_start: np.ndarray, spec: ProgramSpec, threshold: np.ndarray):
    """The programs of one class on the path ``spec.solver``: HiGHS's sparse LP or the cvxpy reference."""
    if spec.solver == "highs":
        from .sparse import HighsPrograms

        return HighsPrograms(disc, X_start, spec, threshold)
    return AttackPrograms(disc, X_start, spec, threshold)


class _Sweep:
    """The solves of one class, each event sample's program solved once, recorded in the order solved."""

    def __init__(self, progs):
        self.progs = progs
        self.sweep: list = []  #: [(objective, k, status, value)]
        self.gap: dict[int, Solution] = {}
        self.crash: dict[int, Solution | None] = {}

    def gap_at(self, k: int) -> Solution:
        """The min-gap program at event sample k."""
        if k not in self.gap:
            s = self.gap[k] = self.progs.solve("min_gap", k)
            self.sweep.append(("min_gap", k, s.status, s.value))
        return self.gap[k]

    def crash_at(self, k: int) -> Solution | None:
        """The crash-speed program at event sample k (None: no crash at k)."""
        if k not in self.crash:
            s = self.crash[k] = self.progs.solve("crash_speed", k)
            self.sweep.append(("crash_speed", k, "infeasible" if s is None else s.status,
                               None if s is None else s.value))
        return self.crash[k]


def _crash_better(a: Solution | None, b: Solution | None) -> bool:
    """a is a crash, and a faster one than b (or b none)."""
    return a is not None and (b is None or a.value > b.value)


def _first_crash(sw: _Sweep, grid: list[int], first: int) -> int:
    """The first event sample with min gap <= 0, by bisection between the last grid sample without a crash and
    ``first``, the first with one (assumes min_gap(k) changes sign once there)."""
    lo = max([k for k in grid if k < first] or [0])
    hi = first
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if sw.gap_at(mid).value <= 0:
            hi = mid
        else:
            lo = mid
    return hi


def solve_class(nd: NumericDesign, spec: ProgramSpec, threshold: np.ndarray, progress=None) -> ClassResult:
    """Solve the programs of one class over a grid of event samples and keep the worst case.

    Parameters
    ----------
    nd : the numeric design (chosen design of Sec. V by default)
    spec : ProgramSpec
    threshold : (p,) threshold envelope nu_bar_inf (y order)
    progress : optional callable(str) for progress messages

    Notes
    -----
    1. ``min_gap`` on the grid of event samples (spacing ``spec.sweep``) in increasing order, stopping
       at the first grid sample where a crash (gap <= 0) is possible.  Without a crash, the best grid
       sample is refined by a local search at sample resolution (:func:`_refine`): harm = min gap.
    2. With a crash: the first crash sample is located by bisection between the last grid sample
       without and the first with a crash (:func:`_first_crash`), then ``crash_speed`` is solved on the
       grid from it to the horizon and refined locally: harm = the largest closing speed at contact.  The
       grid and local search make the result the best over the samples visited (a valid attack; a lower
       bound on the worst case over all k).
    """
    say = progress or (lambda s: None)
    disc = discretise(build_model(nd, spec.cls), spec.dt)
    X_start = healthy_start(disc, spec)
    sw = _Sweep(_programs(disc, X_start, spec, threshold))
    thr = np.asarray(threshold, float)
    N = spec.N
    step = max(1, int(round(spec.sweep / spec.dt)))
    grid = _grid(N, step)
    first = next((k for k in grid if sw.gap_at(k).value <= 0), None)
    if first is None:
        kb = min(grid, key=lambda k: sw.gap[k].value)
        kb = _refine(sw.gap_at, kb, step, 1, N, lambda a, b: a.value < b.value)
        say(f"{spec.cls}: no crash within the horizon; min gap {sw.gap[kb].value:.4g} m")
        return ClassResult(spec, thr, disc, X_start, sw.gap[kb], None, None, sw.sweep)
    first = _first_crash(sw, grid, first)
    say(f"{spec.cls}: first possible crash at {first * spec.dt:.4g} s after the attack start")
    cgrid = [first] + [k for k in grid if k > first]
    for k in cgrid:
        sw.crash_at(k)
    feas = [k for k in cgrid if sw.crash[k] is not None]
    if feas:
        kb = max(feas, key=lambda k: sw.crash[k].value)
        _refine(sw.crash_at, kb, step, first, N, _crash_better)
    say(f"{spec.cls}: crash-speed sweep done ({len(sw.crash)} programs)")
    cands = [s for s in sw.crash.values() if s is not None]
    best_crash = max(cands, key=lambda s: (s.value, -s.k)) if cands else None
    best_gap = min(sw.gap.values(), key=lambda s: (s.value, s.k))
    return ClassResult(spec, thr, disc, X_start, best_gap, best_crash, first, sw.sweep)
