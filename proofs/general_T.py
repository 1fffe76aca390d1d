"""Some T for every design: does any T with C_e T^-1 = [0 I_p] satisfy `ass:polesE`, `ass:polesF`, `ass:rank`?

Symbols: A11, A21, E1, E2, F1, F2 of eq. (SMO_system); K the gain of T_K = [[I, -K], [0, I]] T_0, which
maps A11 -> A11 - K A21, E1 -> E1 - K E2, F1 -> F1 - K F2 (every admissible T is T_K T_0 up to a
change of basis of x1, which leaves the poles of the pairs unchanged).

Construction.  The poles of the pair (A, B) lie in C^- iff some A-invariant subspace V containing
im B has A|V Hurwitz (the controllable subspace is the smallest such V).  For a coordinate subspace
V (a subset of the x1 coordinates of a base T_0 from the selection or min_norm family) the
conditions split, for the rows "out" of V and "in" V:

* out:  K_out [A21 V, E2, F2] = [A11[out, V], E1[out], F1[out]]      -- linear, solved exactly;
* in:   A11[V, V] - K_in A21 V Hurwitz                                -- an output-injection
  problem, solved by an LMI (cvxpy + Clarabel): find P > I, Y with
  A^T P + P A - C^T Y^T - Y C + 2 alpha P < -eps I, K_in = P^-1 Y.

The solver status is checked against :data:`ACCEPTED`, K is rounded to rationals, and the result
is re-verified exactly at the parameter values with ``platoon_smo.designer.assumptions.pair_poles`` and
``rank_check``.  Scope: the verdicts are exact at the (rational) parameter values of the params file.
``True`` comes with K; ``False`` only where it is proven (ass:rank when p < 1 + h: the matrix has p
rows); everything else that the search does not find is ``None`` (undecided).

Designs that share y1 and y2 as sets share the search: K is mapped by the names of the x1
coordinates and of the output channels, then re-verified exactly on each design.
"""

from __future__ import annotations

from fractions import Fraction
from functools import lru_cache
from itertools import combinations

import numpy as np
import sympy as sp

from platoon_smo.common.channels import paper_channel_names
from platoon_smo.common.errors import SolverFailed
from platoon_smo.designer.assumptions import is_hurwitz_poly, pair_poles, rank_check, s
from platoon_smo.designer.extended import ExtendedSystem, extend
from platoon_smo.designer.model import LinearModel, parameter_values
from platoon_smo.designer.transform import Transformed, min_norm, selection_family

__all__ = ["lmi_injection", "general_family", "search_design", "verify_K", "entry_base", "entry_K", "ACCEPTED",
           "MAX_DEN", "ALPHA"]

#: accepted cvxpy statuses of the LMI (anything else: SolverFailed / next candidate)
ACCEPTED = {"optimal"}
#: denominators of the rounded K entries
MAX_DEN = 10 ** 4
#: decay rate required by the LMI (A - K C + alpha I Hurwitz)
ALPHA = 0.5
_LSTSQ_TOL = 1e-9


def _rat(x: float) -> sp.Rational:
    return sp.Rational(Fraction(float(x)).limit_denominator(MAX_DEN))


def _f(M: sp.Matrix) -> np.ndarray:
    return np.array(sp.Matrix(M).evalf(), dtype=float).reshape(M.shape)


def lmi_injection(A: np.ndarray, C: np.ndarray, alpha: float = ALPHA, eps: float = 1e-3) -> np.ndarray:
    """Output-injection gain K with A - K C + alpha I Hurwitz, from an LMI (cvxpy + Clarabel).

    Solves  P >= I,  A^T P + P A - C^T Y^T - Y C + 2 alpha P <= -eps I,  minimise ||Y||_F + tr P,
    K = P^-1 Y.  The status must be in :data:`ACCEPTED` and the eigenvalues of A - K C are re-checked.
    Solved once per process for the same content of A, C, alpha and eps (the general-T search meets the same
    output-injection problem in many designs: 30 calls, 14 distinct, for Table 1); every call returns a fresh
    array, and a failure is raised again.

    Raises
    ------
    SolverFailed
        Status outside ACCEPTED, or the returned K does not place the eigenvalues left of -alpha/2.

    Examples
    --------
    >>> K = lmi_injection(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[1.0, 0.0]]))  # double integrator
    >>> bool(np.all(np.linalg.eigvals(np.array([[0, 1], [0, 0]]) - K @ [[1, 0]]).real < 0))
    True
    """
    A, C = np.asarray(A, dtype=float), np.asarray(C, dtype=float)
    key = (A.shape, A.tobytes(), C.shape, C.tobytes(), float(alpha), float(eps))
    hit = _LMI.get(key)
    if hit is None:
        try:
            hit = _lmi_solve(A, C, alpha, eps)
        except SolverFailed as exc:
            hit = exc
        _LMI[key] = hit
    if isinstance(hit, SolverFailed):
        raise SolverFailed(str(hit))
    return hit.copy()


#: solved output-injection problems of this process: content key -> K, or the SolverFailed it raised
_LMI: dict = {}


def _lmi_solve(A: np.ndarray, C: np.ndarray, alpha: float, eps: float) -> np.ndarray:
    """:func:`lmi_injection`, solved."""
    import cvxpy as cp

    n, p = A.shape[0], C.shape[0]
    P = cp.Variable((n, n), symmetric=True)
    Y = cp.Variable((n, p))
    lhs = A.T @ P + P @ A - C.T @ Y.T - Y @ C + 2 * alpha * P
    cons = [P >> np.eye(n), (lhs + lhs.T) / 2 << -eps * np.eye(n)]
    prob = cp.Problem(cp.Minimize(cp.norm(Y, "fro") + cp.trace(P)), cons)
    try:
        prob.solve(solver=cp.CLARABEL)
    except cp.error.SolverError as exc:
        raise SolverFailed(f"LMI solver error: {exc}") from exc
    if prob.status not in ACCEPTED:
        raise SolverFailed(f"LMI status {prob.status!r} not in {sorted(ACCEPTED)}")
    K = np.linalg.solve(P.value, Y.value)
    worst = float(np.max(np.linalg.eigvals(A - K @ C).real))
    if worst > -alpha / 2:
        raise SolverFailed(f"LMI gain fails re-verification: max Re eig(A - K C) = {worst:.3g} > {-alpha / 2}")
    return K


def _hurwitz_exact(A: sp.Matrix) -> bool:
    if A.rows == 0:
        return True
    cp_ = A.charpoly(s).as_expr()
    v, _ = is_hurwitz_poly(cp_)
    return v is True


def _solve_exact(Mt: sp.Matrix, Bt: sp.Matrix) -> sp.Matrix | None:
    """A particular solution X of Mt X = Bt over the rationals (free parameters 0), or None."""
    try:
        sol, params = Mt.gauss_jordan_solve(Bt)
    except ValueError:
        return None
    return sol.subs({p: 0 for p in params})


def _candidate(blocks: dict, V: tuple[int, ...]) -> sp.Matrix | None:
    """K making the coordinate subspace V invariant, stable and containing im(E1 - K E2), im(F1 - K F2)."""
    A11, A21, E1, E2, F1, F2 = (blocks[k] for k in ("A11", "A21", "E1", "E2", "F1", "F2"))
    n1, p = A11.rows, A21.rows
    out = [i for i in range(n1) if i not in V]
    Vl = list(V)
    K = sp.zeros(n1, p)
    if out:
        Mt = sp.Matrix.hstack(A21[:, Vl] if Vl else sp.zeros(p, 0), E2, F2).T
        Bt = sp.Matrix.hstack(A11[out, Vl] if Vl else sp.zeros(len(out), 0), E1[out, :], F1[out, :]).T
        Mn, Bn = _f(Mt), _f(Bt)
        X, *_ = np.linalg.lstsq(Mn, Bn, rcond=None)
        if np.max(np.abs(Mn @ X - Bn), initial=0.0) > _LSTSQ_TOL * max(1.0, np.max(np.abs(Bn), initial=0.0)):
            return None
        Xe = _solve_exact(Mt, Bt)
        if Xe is None:
            return None
        for a, i in enumerate(out):
            K[i, :] = Xe[:, a].T
    if Vl:
        Avv, Cv = A11[Vl, Vl], A21[:, Vl]
        if _hurwitz_exact(Avv):
            Kin = sp.zeros(len(Vl), p)
        else:
            try:
                Kn = lmi_injection(_f(Avv), _f(Cv))
            except SolverFailed:
                return None
            Kin = sp.Matrix(len(Vl), p, lambda i, j: _rat(Kn[i, j]))
            if not _hurwitz_exact(Avv - Kin * Cv):
                return None
        for a, i in enumerate(Vl):
            K[i, :] = Kin[a, :]
    return K


def _blocks_at(t: Transformed, vals) -> dict:
    """A11, A21, E1, E2, F1, F2 of ``t`` at the parameter values: each entry ``nsimplify(e.subs(vals))``.

    Computed once per (T, values) and per distinct entry (the claims ask for the same bases again and
    again); every call returns fresh mutable copies.
    """
    at = _blocks_at_cached(t, frozenset(vals.items()))
    return {k: sp.Matrix(M) for k, M in at.items()}


@lru_cache(maxsize=1024)
def _blocks_at_cached(t: Transformed, vals_key: frozenset) -> dict:
    vals = dict(vals_key)

    def at(e):
        key = (e, vals_key)
        v = _AT.get(key)
        if v is None:
            v = _AT[key] = sp.nsimplify(e.subs(vals))  # Matrix.subs(vals).applyfunc(nsimplify), entrywise
        return v

    return {k: sp.ImmutableMatrix(getattr(t, k).applyfunc(at)) for k in ("A11", "A21", "E1", "E2", "F1", "F2")}


#: entry -> its value at the parameters (see :func:`_blocks_at`)
_AT: dict = {}


def verify_K(blocks: dict, K: sp.Matrix, required_rank: int) -> dict:
    """Exact re-verification of the three assumptions for T_K (at the parameter values)."""
    A11 = blocks["A11"] - K * blocks["A21"]
    E1 = blocks["E1"] - K * blocks["E2"]
    F1 = blocks["F1"] - K * blocks["F2"]
    pe, pf = pair_poles(A11, E1), pair_poles(A11, F1)
    rk = rank_check(A11, blocks["A21"], F1, blocks["F2"], required_rank)
    return {"ass:polesE": pe.verdict, "ass:polesF": pf.verdict, "ass:rank": rk.verdict,
            "poles": [str(p) for p in pe.poles], "rank": rk.rank}


def _channel_names(ext: ExtendedSystem) -> list[str]:
    """The columns of K in the paper's numbered notation (:func:`platoon_smo.common.channels.paper_channel_names`)."""
    return paper_channel_names(ext.y1, ext.y2)


def _bases(ext: ExtendedSystem) -> list[Transformed]:
    return list(selection_family(ext)) + [min_norm(ext)]


def search_design(ext: ExtendedSystem, vals, required_rank: int) -> dict | None:
    """Search base T_0 and coordinate subspaces V (smallest first) for a K satisfying ass:polesE and ass:polesF.

    Returns the first candidate verified exactly, preferring one that also satisfies ass:rank.
    """
    first = None
    for base in _bases(ext):
        blocks = _blocks_at(base, vals)
        n1 = blocks["A11"].rows
        for size in range(n1 + 1):
            for V in combinations(range(n1), size):
                K = _candidate(blocks, V)
                if K is None:
                    continue
                ver = verify_K(blocks, K, required_rank)
                if ver["ass:polesE"] is True and ver["ass:polesF"] is True:
                    hit = {"base": base, "K": K, "V": V, "verified": ver}
                    if ver["ass:rank"] is True:
                        return hit
                    if first is None:
                        first = hit
    # every V of every base is tried until one T also has ass:rank; else the first T with the poles
    return first


def rank_check_required(ext: ExtendedSystem) -> int:
    """rank(F_e), exactly: the rank that `ass:rank` requires of A21 A11^+ F1 - F2."""
    from sympy.polys.matrices import DomainMatrix

    return int(DomainMatrix.from_Matrix(sp.Matrix(ext.F_e)).to_field().rank())


def _base_like(ext: ExtendedSystem, base_family: str, S: tuple[str, ...]) -> Transformed | None:
    if base_family == "min_norm":
        return min_norm(ext)
    for t in selection_family(ext):
        if set(t.witness) == set(S):
            return t
    return None


def _map_K(K: sp.Matrix, rows_from, cols_from, rows_to, cols_to) -> sp.Matrix:
    out = sp.zeros(len(rows_to), len(cols_to))
    ri = {n: i for i, n in enumerate(rows_from)}
    ci = {n: j for j, n in enumerate(cols_from)}
    for i, rn in enumerate(rows_to):
        for j, cn in enumerate(cols_to):
            out[i, j] = K[ri[rn], ci[cn]]
    return out


def general_family(model: LinearModel, params, designs=None) -> dict:
    """The third family ``"general"`` of design_space.json: {(order, h): {...}} for every design.

    Each value has "ass:polesE", "ass:polesF", "ass:rank" (True / False / None), "all" (one T for
    all three), and the evidence "base" (family and S of T_0), "K" (rows: x1 of T_0, columns: y) as
    rational strings, "poles" of (A11 - K A21, E1 - K E2), "scope".
    """
    from itertools import permutations

    vals = parameter_values(model, params)
    p = model.p
    todo = designs or [(order, h) for h in range(p + 1) for order in permutations(range(1, p + 1))]
    cache: dict = {}
    out = {}
    for order, h in todo:
        ext = extend(model, order, h)
        req = rank_check_required(ext)  # ass:rank asks for rank(F_e) (= 1 + h in the CACC model)
        key = (tuple(sorted(ext.y1)), tuple(sorted(ext.y2)))
        entry = {"scope": f"exact at the parameter values of {getattr(params, 'source', 'params')}",
                 "ass:polesE": None, "ass:polesF": None, "ass:rank": False if p < req else None,
                 "all": False if p < req else None, "base": None, "K": None, "poles": None}
        if key not in cache:
            hit = search_design(ext, vals, req)
            cache[key] = None if hit is None else {
                "family": hit["base"].family, "S": tuple(hit["base"].witness),
                "rows": list(hit["base"].witness) if hit["base"].family == "selection" else None,
                "cols": _channel_names(ext), "K": hit["K"], "n1": hit["K"].rows, "V": hit["V"]}
        c = cache[key]
        if c is not None:
            base = _base_like(ext, c["family"], c["S"])
            if base is not None:
                if c["family"] == "selection":
                    K = _map_K(c["K"], c["rows"], c["cols"], list(base.witness), _channel_names(ext))
                else:
                    K = _map_K(c["K"], list(range(c["n1"])), c["cols"], list(range(c["n1"])), _channel_names(ext))
                ver = verify_K(_blocks_at(base, vals), K, req)
                if ver["ass:polesE"] is True and ver["ass:polesF"] is True:
                    entry.update({"ass:polesE": True, "ass:polesF": True,
                                  "ass:rank": True if ver["ass:rank"] else entry["ass:rank"],
                                  "all": True if ver["ass:rank"] else entry["all"],
                                  "base": {"family": base.family, "S": list(base.witness)},
                                  "K": [[str(x) for x in K.row(i)] for i in range(K.rows)],
                                  "K_columns": _channel_names(ext), "poles": ver["poles"],
                                  "rank": ver["rank"]})
        out[(tuple(order), h)] = entry
    return out


def entry_base(ext: ExtendedSystem, entry: dict) -> Transformed | None:
    """The base T_0 of a general-family entry (its "base": family and S), or None if the design has no such member."""
    if entry.get("base") is None:
        return None
    if entry["base"]["family"] == "selection":
        return next((t for t in selection_family(ext) if list(t.witness) == list(entry["base"]["S"])), None)
    return min_norm(ext)


def entry_K(entry: dict) -> sp.Matrix:
    """The gain K of a general-family entry (rows: x1 of T_0, columns: y), exact."""
    return sp.Matrix([[sp.Rational(x) for x in row] for row in entry["K"]])
