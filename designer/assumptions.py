"""Exact assumption checks: `ass:polesE`, `ass:polesF` and `ass:rank`.

Every check works over the field of rational functions in the model's positive
symbols, so a verdict holds for *all* positive parameter values except on the
degenerate set it reports.  Symbolic ranks are generic ranks: where a pivot of
the elimination can vanish for positive parameters, the check is repeated on
that variety and the values at which the result changes are listed.

A numeric cross-check at given parameter values (:func:`numeric_pair_poles`,
:func:`numeric_rank`) uses a stated tolerance.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import sympy as sp
from sympy.polys.matrices import DomainMatrix

__all__ = ["PairPoles", "RankCheck", "pair_poles", "rank_check", "is_hurwitz_poly",
           "controllable_subspace", "pinv", "numeric_pair_poles", "numeric_rank", "NUMERIC_RTOL",
           "observed_poles"]

#: relative tolerance of the numeric cross-checks: singular values (rank decisions) and the
#: coefficients of the characteristic polynomial of A on its controllable subspace.  Coefficients,
#: not eigenvalues, are compared because a Jordan block at 0 of size k moves its computed
#: eigenvalues by about eps**(1/k) while the coefficients stay accurate to about eps.
NUMERIC_RTOL = 1e-9

s = sp.Symbol("s")


# --------------------------------------------------------------------------- exact linear algebra
def _dm(M: sp.Matrix) -> DomainMatrix:
    return DomainMatrix.from_Matrix(sp.Matrix(M)).to_field()


def _pivot_factors(M: sp.Matrix) -> tuple[int, list[sp.Expr]]:
    """Generic rank of M and the irreducible factors of its pivots' numerators.

    The rank can drop only where the product of the pivots vanishes, so those
    factors bound the degenerate set from outside.
    """
    if M.rows == 0 or M.cols == 0:
        return 0, []
    dm = _dm(M)
    K = dm.domain
    rows = [list(r) for r in dm.to_list()]
    nr, nc = len(rows), len(rows[0])
    piv_row, pivots = 0, []
    for col in range(nc):
        pr = next((r for r in range(piv_row, nr) if rows[r][col] != K.zero), None)
        if pr is None:
            continue
        rows[piv_row], rows[pr] = rows[pr], rows[piv_row]
        pv = rows[piv_row][col]
        pivots.append(pv)
        for r in range(piv_row + 1, nr):
            if rows[r][col] != K.zero:
                f = rows[r][col] / pv
                rows[r] = [a - f * b for a, b in zip(rows[r], rows[piv_row])]
        piv_row += 1
        if piv_row == nr:
            break
    factors: list[sp.Expr] = []
    for pv in pivots:
        num = sp.numer(sp.together(K.to_sympy(pv)))
        for fac, _ in sp.factor_list(num)[1]:
            if fac.free_symbols and fac not in factors:
                factors.append(fac)
    return len(pivots), factors


def _can_vanish(expr: sp.Expr) -> bool:
    """False when a polynomial in positive symbols has coefficients of one sign (never zero)."""
    poly = sp.Poly(sp.expand(expr), *sorted(expr.free_symbols, key=str))
    signs = {sp.sign(c) for c in poly.coeffs()}
    return len(signs) > 1


def _solve_positive(expr: sp.Expr) -> dict | None:
    """One substitution {symbol: value} that makes ``expr`` vanish with positive symbols, or None."""
    for sym in sorted(expr.free_symbols, key=str):
        for sol in sp.solve(expr, sym):
            if sol.is_positive is not False and sol.free_symbols:
                return {sym: sol}
            if sol.is_positive:
                return {sym: sol}
    return None


def _degenerate_values(factors) -> list[tuple[dict, str]]:
    """(substitution, its text) for every pivot factor that can vanish at positive parameter values.

    The substitution is one point of that factor's zero set (:func:`_solve_positive`); a verdict computed
    generically may change there (the degenerate set of the check).
    """
    out = []
    for fac in factors:
        if not _can_vanish(fac):
            continue
        sub = _solve_positive(fac)
        if sub is not None:
            out.append((sub, " , ".join(f"{k} = {v}" for k, v in sub.items())))
    return out


def controllable_subspace(A: sp.Matrix, B: sp.Matrix) -> tuple[sp.Matrix, list[sp.Expr]]:
    """A basis of the controllable subspace of (A, B) and the pivot factors of its Krylov matrix."""
    n = A.rows
    if B.cols == 0 or n == 0:
        return sp.zeros(n, 0), []
    blocks, cur = [], sp.Matrix(B)
    for _ in range(n):
        blocks.append(cur)
        cur = (A * cur).applyfunc(sp.cancel)
    Kr = sp.Matrix.hstack(*blocks)
    rank, factors = _pivot_factors(Kr)
    basis = _dm(Kr).columnspace().to_Matrix() if rank else sp.zeros(n, 0)
    return basis, factors


def pinv(A: sp.Matrix) -> sp.Matrix:
    """Moore-Penrose pseudo-inverse over rational functions, from a full-rank factorisation A = Bf Cf.

    Valid generically (off the degenerate set where the rank of A drops).

    Examples
    --------
    >>> pinv(sp.Matrix([[1, 0], [0, 0]]))
    Matrix([
    [1, 0],
    [0, 0]])
    """
    return sp.Matrix(_pinv_cached(sp.ImmutableMatrix(A)))


@lru_cache(maxsize=None)
def _pinv_cached(A: sp.ImmutableMatrix) -> sp.ImmutableMatrix:
    if A.rows == 0 or A.cols == 0:
        return sp.zeros(A.cols, A.rows)
    dA = _dm(A)
    rref, pivots = dA.rref()
    r = len(pivots)
    if r == 0:
        return sp.zeros(A.cols, A.rows)
    Bf = dA.extract(list(range(A.rows)), list(pivots))
    Cf = rref.extract(list(range(r)), list(range(A.cols)))
    P = Cf.transpose() * (Cf * Cf.transpose()).inv() * (Bf.transpose() * Bf).inv() * Bf.transpose()
    return sp.ImmutableMatrix(P.to_Matrix())


# --------------------------------------------------------------------------- stability of polynomials
def _sign(expr: sp.Expr) -> bool | None:
    """True if expr > 0 for all positive symbols, False if <= 0 for all, None if it depends."""
    e = sp.factor(sp.cancel(expr))
    if e.is_positive:
        return True
    if e.is_nonpositive:
        return False
    return None


def is_hurwitz_poly(poly: sp.Expr) -> tuple[bool | None, list[sp.Expr]]:
    """Routh-Hurwitz test of a monic-izable polynomial in ``s`` with coefficients over positive symbols.

    Returns (verdict, conditions): ``conditions`` are the expressions that must be
    positive when the verdict is None (it depends on the parameters).
    """
    P = sp.Poly(sp.cancel(poly), s)
    coeffs = [sp.cancel(c / P.LC()) for c in P.all_coeffs()]
    deg = P.degree()
    if deg == 0:
        return True, []
    # Routh array, first column must be positive
    row0 = coeffs[0::2]
    row1 = coeffs[1::2] + [0] * (len(row0) - len(coeffs[1::2]))
    first = [row0[0], row1[0]]
    rows = [row0, row1]
    for _ in range(deg - 1):
        a, b = rows[-2], rows[-1]
        if b[0] == 0:
            return (False if _sign(first[-1]) is False else None), [first[-1]]
        new = [sp.cancel((b[0] * a[k + 1] - a[0] * b[k + 1]) / b[0]) if k + 1 < len(b) and k + 1 < len(a)
               else 0 for k in range(len(a) - 1)] + [0]
        rows.append(new)
        first.append(new[0])
    first = first[: deg + 1]
    conditions, verdict = [], True
    for c in first[1:]:
        sg = _sign(c)
        if sg is False:
            return False, [c]
        if sg is None:
            verdict = None
            conditions.append(sp.factor(c))
    return verdict, conditions


def _roots_of(factor: sp.Expr) -> list[sp.Expr]:
    P = sp.Poly(factor, s)
    if P.degree() <= 2:
        rts = sp.roots(P)
        out = []
        for r, m in rts.items():
            out += [sp.factor(r)] * m
        return out
    return [sp.CRootOf(P, k) for k in range(P.degree())]  # pragma: no cover - not met in the CACC model


# --------------------------------------------------------------------------- results
@dataclass
class PairPoles:
    """Poles of the pair (A, B): the eigenvalues of A restricted to its controllable subspace from B."""

    verdict: bool | None  #: all poles in the open left half-plane for all positive parameters?
    poles: list[sp.Expr]  #: with multiplicity
    dim: int  #: dimension of the controllable subspace
    conditions: list[sp.Expr] = field(default_factory=list)  #: must be > 0 where verdict is None
    degenerate: list[dict] = field(default_factory=list)  #: parameter values where the result changes

    def to_json(self) -> dict:
        """Exact expressions as strings."""
        return {"holds": self.verdict, "poles": [str(p) for p in self.poles], "dim": self.dim,
                "conditions": [str(c) for c in self.conditions], "degenerate": self.degenerate}


@dataclass
class RankCheck:
    """`ass:rank`: rank(A21 A11^+ F1 - F2) against rank(F_e)."""

    verdict: bool
    rank: int
    required: int
    degenerate: list[dict] = field(default_factory=list)

    def to_json(self) -> dict:
        """Plain JSON."""
        return {"holds": self.verdict, "rank": self.rank, "required": self.required,
                "degenerate": self.degenerate}


def _poles_core(A: sp.Matrix, B: sp.Matrix):
    Q, factors = controllable_subspace(A, B)
    dim = Q.cols
    if dim == 0:
        return True, [], 0, [], factors
    dQ = _dm(Q)
    QtQ = dQ.transpose() * dQ
    Ac = (QtQ.inv() * dQ.transpose() * _dm(A) * dQ).to_Matrix()
    cp = sp.factor_list(sp.numer(sp.together(Ac.charpoly(s).as_expr())))
    poles, verdict, conditions = [], True, []
    for fac, mult in cp[1]:
        if not fac.has(s):
            continue
        v, conds = is_hurwitz_poly(fac)
        poles += _roots_of(fac) * mult
        if v is False:
            verdict = False
        elif v is None and verdict is not False:
            verdict = None
        conditions += conds
    poles.sort(key=sp.default_sort_key)
    return verdict, poles, dim, conditions, factors


@lru_cache(maxsize=None)
def _pair_poles_cached(A: sp.ImmutableMatrix, B: sp.ImmutableMatrix) -> PairPoles:
    verdict, poles, dim, conditions, factors = _poles_core(A, B)
    degenerate = []
    for sub, where in _degenerate_values(factors):
        v2, poles2, dim2, _, _ = _poles_core(A.subs(sub), B.subs(sub))
        if dim2 != dim or v2 != verdict:
            degenerate.append({"where": where, "holds": v2, "dim": dim2, "poles": [str(p) for p in poles2]})
    return PairPoles(verdict, poles, dim, conditions, degenerate)


def pair_poles(A: sp.Matrix, B: sp.Matrix) -> PairPoles:
    """Decide whether every pole of the pair (A, B) lies in the open left half-plane.

    The poles of (A, B) are the poles of (sI - A)^-1 B: the eigenvalues of A
    restricted to its controllable subspace from B, with multiplicity.  An
    eigenvalue that A repeats can be partly controllable; the Krylov basis counts
    exactly the controllable part.

    Parameters
    ----------
    A : (m, m) sympy.Matrix
    B : (m, k) sympy.Matrix

    Returns
    -------
    PairPoles
        verdict (True / False / None when it depends on the parameters), the
        poles as exact expressions, the conditions, and the degenerate values.

    Examples
    --------
    >>> import sympy as sp
    >>> a = sp.Symbol("a", positive=True)
    >>> pair_poles(sp.Matrix([[-a, 0], [0, 1]]), sp.Matrix([1, 0])).verdict   # unstable mode unreachable
    True
    """
    return _pair_poles_cached(sp.ImmutableMatrix(A), sp.ImmutableMatrix(B))


def _rank_core(A11, A21, F1, F2):
    if A11.rows:
        G = (_dm(A21) * _dm(pinv(sp.Matrix(A11))) * _dm(F1) - _dm(F2)).to_Matrix()
    else:
        G = -sp.Matrix(F2)
    return _pivot_factors(G)


def rank_check(A11: sp.Matrix, A21: sp.Matrix, F1: sp.Matrix, F2: sp.Matrix, required: int) -> RankCheck:
    """`ass:rank`: rank(A21 A11^+ F1 - F2) == ``required`` (= rank(F_e) = 1 + h for the CACC model).

    The rank is the generic rank over the positive parameters; values at which it
    drops are listed in ``degenerate``.
    """
    rank, factors = _rank_core(A11, A21, F1, F2)
    degenerate = []
    for sub, where in _degenerate_values(factors):
        r2, _ = _rank_core(A11.subs(sub), A21.subs(sub), F1.subs(sub), F2.subs(sub))
        if r2 != rank:
            degenerate.append({"where": where, "rank": r2, "holds": r2 == required})
    return RankCheck(rank == required, rank, required, degenerate)


def observed_poles(A: sp.Matrix, B: sp.Matrix, C: sp.Matrix) -> PairPoles:
    """Poles of C (sI - A)^-1 B: the eigenvalues of A on the part controllable from B and observable from C.

    The minimal-realisation poles (Kalman decomposition, exact).  With C = A21 and B = E1 this is the
    part of the pair (A11, E1) of `ass:polesE` that the sliding channels see (a mode of A11 that A21
    does not see never enters de2/dt of eq. (SMO_err_dyn)).

    Examples
    --------
    >>> import sympy as sp
    >>> A = sp.Matrix([[0, 0], [0, -1]])                       # an integrator nobody sees
    >>> observed_poles(A, sp.Matrix([1, 1]), sp.Matrix([[0, 1]])).poles
    [-1]
    """
    A, B, C = sp.Matrix(A), sp.Matrix(B), sp.Matrix(C)
    Q, _ = controllable_subspace(A, B)
    if Q.cols == 0:
        return PairPoles(True, [], 0)
    dQ = _dm(Q)
    Qp = (dQ.transpose() * dQ).inv() * dQ.transpose()
    Ac = (Qp * _dm(A) * dQ).to_Matrix()
    Cc = (_dm(C) * dQ).to_Matrix() if C.rows else sp.zeros(0, Q.cols)
    return pair_poles(Ac.T, Cc.T)


# --------------------------------------------------------------------------- numeric cross-checks
def _num_rank(M: np.ndarray, rtol: float) -> int:
    if M.size == 0:
        return 0
    sv = np.linalg.svd(M, compute_uv=False)
    return int(np.sum(sv > rtol * max(1.0, sv[0])))


def numeric_pair_poles(A: np.ndarray, B: np.ndarray, rtol: float = NUMERIC_RTOL) -> np.ndarray:
    """Eigenvalues of A on the controllable subspace of (A, B), by an SVD of the Krylov matrix.

    Numerically this test is not robust for large or badly scaled systems; it is
    a cross-check of the exact result, with rank tolerance ``rtol``.
    """
    n = A.shape[0]
    if n == 0 or B.shape[1] == 0:
        return np.zeros(0, dtype=complex)
    Kr = np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(n)])
    U, sv, _ = np.linalg.svd(Kr)
    r = int(np.sum(sv > rtol * max(1.0, sv[0])))
    Q = U[:, :r]
    return np.linalg.eigvals(Q.T @ A @ Q)


def numeric_rank(M: np.ndarray, rtol: float = NUMERIC_RTOL) -> int:
    """Numeric rank with relative singular-value tolerance ``rtol``."""
    return _num_rank(M, rtol)
