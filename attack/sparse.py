"""The attack programs as one sparse LP per class, cut at the event sample, solved by HiGHS's simplex from the
previous basis (the fast path).

Symbols as in :mod:`platoon_smo.attack.program`: X_j (states), w_j (held inputs), g_j (the attack generator's
states, the last ng entries of X_j), Delta = Ca g + Da w (the attacks), nu_eq, nu_fil, gap, rel_speed.

The same linear program as :class:`platoon_smo.attack.program.AttackPrograms` (cvxpy + Clarabel, the reference
path) in an exact form that HiGHS solves quickly:

* cut at the event sample k: the rows on nu_fil (j > k), nu_eq (j >= k) and the gap (j > k) are switched off
  (free rows), where the reference gives them a large bound (``_OFF``) instead: the two have the same optimum while
  that bound is inactive, which the test comparing the two paths on every class checks.  What stays after k is the
  bound |Delta| <= Delta_bar over the whole horizon, on the generator's states and inputs alone (Ca is zero
  outside g, and g's dynamics do not depend on the rest of the state);
* the variables are the deviations D_j = X_j - Xh_j from the healthy run Xh_{j+1} = Ad Xh_j from the same start
  (D_0 = 0, D_{j+1} = Ad D_j + Bd w_j): an affine change of variables, so the same program, whose states stay
  small where X holds positions of hundreds of metres (the simplex's tolerances are absolute);
* every two-sided bound -b <= a <= b is one ranged row; D_0 = 0 and the deviations of the states the attack
  cannot move (the leader, the constant: exactly 0 by the structure of Ad and Bd) are not columns; a row of Delta
  that is identically zero is left out;
* one model per class: for each event sample only the row bounds and the costs change, and HiGHS's simplex
  (:data:`WARM`) starts from the basis of the previous program (the programs of neighbouring samples share most of it).  The
  solves of a class happen in one order (:func:`platoon_smo.attack.program.solve_class`), single-threaded, so a
  class gives the same solution in any process.

The solution goes through the same numpy re-simulation and re-verification as the reference path.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from platoon_smo.common.errors import SolverFailed
from platoon_smo.common.portable import mv

from .program import Solution, _ProgramsBase
from .spec import SOLVERS

__all__ = ["HighsPrograms", "HIGHS_ATTEMPTS", "HIGHS_SOLVER"]

#: the solver named in the outputs of this path
HIGHS_SOLVER = SOLVERS["highs"]
#: HiGHS options of the retries after the warm-started dual simplex ends elsewhere than optimal (or infeasible,
#: for a crash program): a cold start with presolve, then the interior point method with crossover
HIGHS_ATTEMPTS = ({"solver": "simplex", "presolve": "on"}, {"solver": "ipm", "run_crossover": "on"})


#: HiGHS's feasibility tolerances, tighter than its defaults (1e-7): the generator integrates w up to three times
#: over the horizon, so a row satisfied to 1e-7 in the LP can miss by 1e-5 in the re-simulation (VERIFY_ATOL)
TOLERANCES = {"primal_feasibility_tolerance": 1e-9}
#: the simplex that re-solves from the previous basis, per class (measured: the dual simplex is the faster on
#: quantifiable and nonstealthy, the primal one on stealthy, whose dual re-solves also miss the re-verification
#: more often); a class not listed uses the dual simplex.  Only the speed depends on it: every solution is
#: re-verified, and a miss goes on to HIGHS_ATTEMPTS
WARM = {"stealthy": {"solver": "simplex", "simplex_strategy": 4}}
#: the dual simplex (HiGHS's simplex_strategy 1)
_DUAL = {"solver": "simplex", "simplex_strategy": 1}


def _highs(lp, settings: dict):
    """A silent single-threaded HiGHS instance holding ``lp`` (threads = 1: the same iterations, the same
    solution, on any machine).  highspy's core class: its ``Highs`` wrapper adds Python callbacks, and setting
    them up prints HiGHS's banner on stdout before any option can silence it."""
    import highspy

    h = highspy._Highs()
    for key, val in {"output_flag": False, "threads": 1, "random_seed": 0, **TOLERANCES, **settings}.items():
        h.setOptionValue(key, val)
    h.passModel(lp)
    return h


def _reachable(Ad: np.ndarray, Bd: np.ndarray) -> np.ndarray:
    """The states a deviation D_0 = 0 can leave zero on by the structure of D_{j+1} = Ad D_j + Bd w_j:
    those with an input, and those fed by a reachable state (their complement stays exactly 0)."""
    reach = np.any(Bd != 0, axis=1)
    while True:
        more = reach | np.any(Ad[:, reach] != 0, axis=1)
        if (more == reach).all():
            return reach
        reach = more


class HighsPrograms(_ProgramsBase):
    """The programs of one class as one sparse LP in HiGHS, re-solved for each event sample k from the last basis."""

    def __init__(self, disc, X_start, spec, threshold):
        import highspy

        super().__init__(disc, X_start, spec, threshold)
        m = disc.model
        nx, nw, ng, N = m.nx, m.nw, m.gen.ng, self.N
        i_g = nx - ng
        Ca, Da = m.outputs["attack"]
        if np.any(Ca[:, :i_g]) or (ng and np.any(disc.Ad[i_g:, :i_g])):
            raise SolverFailed("the sparse programs need an attack map on the generator states alone and an "
                               "autonomous generator")
        p = self.thr.size
        nX = (N + 1) * nx
        ncol = nX + N * nw
        kron = lambda a, b: sp.kron(a, sp.csr_matrix(b), format="csr")  # noqa: E731

        def shift(n, cols, off):
            """(n, cols) selection: row i picks block i + off."""
            return sp.csr_matrix((np.ones(n), (np.arange(n), np.arange(n) + off)), shape=(n, cols))

        Xsel = sp.eye(nX, ncol, format="csr")
        Wsel = sp.eye(N * nw, ncol, k=nX, format="csr")
        blocks, self._rows = [], {}

        def add(name, M):
            start = sum(b.shape[0] for b in blocks)
            blocks.append(M)
            self._rows[name] = np.arange(start, start + M.shape[0])

        add("dynamics", (kron(shift(N, N + 1, 1), np.eye(nx)) - kron(shift(N, N + 1, 0), disc.Ad)) @ Xsel
            - kron(sp.eye(N), disc.Bd) @ Wsel)  # X_{j+1} = Ad X_j + Bd w_j
        live = np.any(Ca, axis=1) | np.any(Da, axis=1)  # rows of Delta that are not identically 0
        for off, lim in ((0, "right"), (1, "left")):  # Delta at (X_j, w_j) and at (X_{j+1}, w_j)
            add(f"attack_{lim}", kron(shift(N, N + 1, off), Ca[live]) @ Xsel + kron(sp.eye(N), Da[live]) @ Wsel)
        add("nu_fil", kron(sp.eye(N + 1), m.outputs["nu_fil"][0]) @ Xsel)
        Ceq, Deq = m.outputs["nu_eq"]
        for off, lim in ((0, "right"), (1, "left")):
            add(f"nu_eq_{lim}", kron(shift(N, N + 1, off), Ceq) @ Xsel + kron(sp.eye(N), Deq) @ Wsel)
        self._gap_C, self._rel_C = m.outputs["gap"][0][0], m.outputs["rel_speed"][0][0]
        add("gap", kron(sp.eye(N + 1), self._gap_C[None, :]) @ Xsel)
        A = sp.vstack(blocks, format="csc")
        A.sum_duplicates()
        A.eliminate_zeros()
        A.sort_indices()
        nrow = A.shape[0]
        Xh = disc.simulate(self.X_start, np.zeros((N, nw)))  # the healthy run: X = Xh + D
        self._offset = A @ np.concatenate([Xh.ravel(), np.zeros(N * nw)])  # each row's value on the healthy run
        self._offset[self._rows["dynamics"]] = 0.0  # D obeys the same dynamics (Xh is exact up to round-off)
        self._Xh = Xh
        self._lo, self._hi = np.zeros(nrow), np.zeros(nrow)
        bars = self.bars[live]
        for lim in ("right", "left"):
            r = self._rows[f"attack_{lim}"]
            self._lo[r], self._hi[r] = np.tile(-bars, N), np.tile(bars, N)
        self._p, self._nx, self._nw, self._ncol, self._nX = p, nx, nw, ncol, nX
        lp = highspy.HighsLp()
        # the columns of the LP: every w, and the deviations the attack can move (D_0 = 0 and the states the attack
        # cannot move, the leader and the constant, stay exactly 0: left out, their rows keep what the others give)
        keep = np.ones(ncol, bool)
        keep[:nx] = False
        keep[:nX].reshape(N + 1, nx)[:, ~_reachable(disc.Ad, disc.Bd)] = False
        self._keep = np.flatnonzero(keep)
        A = A[:, self._keep].tocsc()
        A.sort_indices()
        nc = self._keep.size
        lp.num_col_, lp.num_row_ = nc, nrow
        lp.col_cost_, lp.col_lower_, lp.col_upper_ = np.zeros(nc), np.full(nc, -np.inf), np.full(nc, np.inf)
        lp.row_lower_, lp.row_upper_ = self._lo, self._hi
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_, lp.a_matrix_.index_, lp.a_matrix_.value_ = A.indptr, A.indices, A.data
        lp.a_matrix_.num_col_, lp.a_matrix_.num_row_ = nc, nrow
        self._lp = lp
        self._h = None  # the warm HiGHS instance, made at the first solve

    def _bounds(self, objective: str, k: int):
        """(row lower, row upper, cost) of the program at event sample k."""
        N, p = self.N, self._p
        lo, hi = self._lo.copy(), self._hi.copy()
        inf = np.inf
        r = self._rows["nu_fil"]  # |nu_fil_j| <= f_thr nu_bar_inf, j <= k
        lo[r], hi[r] = np.tile(-self.thr, N + 1), np.tile(self.thr, N + 1)
        lo[r[(k + 1) * p:]], hi[r[(k + 1) * p:]] = -inf, inf
        for lim in ("right", "left"):  # |nu_eq| <= f_slide rho, j < k
            r = self._rows[f"nu_eq_{lim}"]
            lo[r], hi[r] = np.tile(-self.slide, N), np.tile(self.slide, N)
            lo[r[k * p:]], hi[r[k * p:]] = -inf, inf
        r = self._rows["gap"]
        lo[r], hi[r] = -inf, inf
        cost = np.zeros(self._ncol)
        cx = slice(k * self._nx, (k + 1) * self._nx)
        if objective == "min_gap":
            cost[cx] = self._gap_C
        else:
            cost[cx] = self._rel_C
            lo[r[:k]] = self._clearance(k)[:k]  # gap_j >= clearance_j before k
            hi[r[k]] = 0.0  # gap_k <= 0
        return lo - self._offset, hi - self._offset, cost

    def solve(self, objective: str, k: int) -> Solution | None:
        """Solve the ``min_gap`` or ``crash_speed`` program for event sample k (as
        :meth:`platoon_smo.attack.program.AttackPrograms.solve`).

        Returns None for an infeasible crash program (no crash at k).

        Raises
        ------
        SolverFailed
            Neither the warm start nor a retry of :data:`HIGHS_ATTEMPTS` ends optimal (or infeasible, for a crash
            program), or the re-verification fails.
        """
        import highspy

        self._check_k(k)
        lo, hi, cost_full = self._bounds(objective, k)
        cost = cost_full[self._keep]
        MS = highspy.HighsModelStatus
        nrow, ncol = lo.size, cost.size
        tried, failure = [], None
        warm = WARM.get(self.spec.cls, _DUAL)
        for settings in ({"warm_start": True, **warm}, *HIGHS_ATTEMPTS):
            if "warm_start" in settings:
                if self._h is None:
                    self._h = _highs(self._lp, warm)
                h = self._h
                h.changeRowsBounds(nrow, np.arange(nrow, dtype=np.int32), lo, hi)
                h.changeColsCost(ncol, np.arange(ncol, dtype=np.int32), cost)
            else:
                self._h = None  # the next program starts again from a fresh instance
                lp = self._lp
                lp.row_lower_, lp.row_upper_, lp.col_cost_ = lo, hi, cost
                h = _highs(lp, settings)
            h.run()
            st = h.getModelStatus()
            tried.append((settings, h.modelStatusToString(st)))
            if st == MS.kInfeasible and objective == "crash_speed":
                return None
            if st != MS.kOptimal:
                continue
            x = np.zeros(self._ncol)
            x[self._keep] = h.getSolution().col_value
            W = x[self._nX:].reshape(self.N, self._nw)
            value = float(h.getInfo().objective_function_value)
            value += float(mv(cost_full[:self._nX], self._Xh.ravel()))  # the healthy run's part of the objective
            try:
                return self._finish(objective, k, W, "optimal", value if objective == "min_gap" else -value,
                                    {"solver": "highs", "highs_options": dict(settings)})
            except SolverFailed as exc:  # an optimal basis whose solution misses the re-verification: next attempt
                failure = exc
                tried[-1] = (settings, f"optimal, re-verification failed: {exc}")
        if failure is not None and len(tried) == 1 + len(HIGHS_ATTEMPTS) and all("re-verification" in t for _, t in tried):
            raise failure
        raise SolverFailed(f"{self.spec.cls} {objective} k={k}: no HiGHS attempt ended optimal and re-verified"
                           f"{' (or infeasible)' if objective == 'crash_speed' else ''}: {tried}")
