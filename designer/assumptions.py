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
from sympy import QQ
from sympy.polys.constructor import construct_domain
from sympy.polys.matrices import DomainMatrix
from sympy.polys.polyerrors import CoercionFailed

__all__ = ["PairPoles", "RankCheck", "pair_poles", "rank_check", "is_hurwitz_poly",
           "controllable_subspace", "pinv", "generic_rank", "numeric_pair_poles", "numeric_rank", "NUMERIC_RTOL",
           "observed_poles", "text"]

#: relative tolerance of the numeric cross-checks: singular values (rank decisions) and the
#: coefficients of the characteristic polynomial of A on its controllable subspace.  Coefficients,
#: not eigenvalues, are compared because a Jordan block at 0 of size k moves its computed
#: eigenvalues by about eps**(1/k) while the coefficients stay accurate to about eps.
NUMERIC_RTOL = 1e-9

s = sp.Symbol("s")


# --------------------------------------------------------------------------- exact linear algebra
def _dm(M: sp.Matrix) -> DomainMatrix:
    """M over the field of its entries (see :func:`_dms`)."""
    return _dms(M)[0]


def _dms(*Ms) -> tuple[DomainMatrix, ...]:
    """The matrices over one field: the one ``_dm`` would build for their concatenation.

    For entries that are rational functions with rational coefficients (every matrix of the
    designer), the field is ZZ(x_1, ..., x_k) over their symbols, generators sorted as
    construct_domain sorts them, and each distinct entry is converted once per field (memoised):
    the blocks of eq. (SMO_system) share most of their entries.  An element of that field prints
    (to_sympy) exactly as in the field construct_domain would choose for any subset of the
    matrices.  Other entries (floats, algebraic numbers) take construct_domain's own choice.
    """
    Ms = [M if isinstance(M, sp.MatrixBase) else sp.Matrix(M) for M in Ms]
    flat = [e for M in Ms for row in M.tolist() for e in row]  # row-major
    try:
        syms: set = set()
        for e in flat:
            syms |= _symbols_of(e)
        K = _field_of(frozenset(syms))
        memo = _ELEMENTS.get(K)  # one memo per field: K is hashed once per call, not once per entry
        if memo is None:
            memo = _ELEMENTS[K] = {}
        elems = [_element(K, e, memo) for e in flat]
    except _NotRationalFunction:
        return _dms_constructed(Ms, flat)
    out, k = [], 0
    for M in Ms:
        r, c = M.shape
        out.append(DomainMatrix([elems[k + i * c: k + (i + 1) * c] for i in range(r)], (r, c), K))
        k += r * c
    return tuple(out)


class _NotRationalFunction(Exception):
    """An entry that is not a rational function over QQ (float, algebraic number, function)."""


_SYMBOLS: dict = {}
_ELEMENTS: dict = {}


def clear_caches() -> None:
    """Forget every memoised conversion and cached result of this module (for benchmarks)."""
    _SYMBOLS.clear()
    _ELEMENTS.clear()
    _TEXT.clear()
    _RANKS.clear()
    for f in (_field_of, _numerator_factors, _can_vanish, _pinv_cached, _hurwitz_cached, _roots_cached,
              _charpoly_poles, _pair_poles_cached, _rank_check_cached, _controllable_cached):
        f.cache_clear()


def _symbols_of(e) -> frozenset:
    out = _SYMBOLS.get(e)
    if out is None:
        if e.has(sp.Float) or not e.is_rational_function():
            raise _NotRationalFunction(e)
        out = _SYMBOLS[e] = frozenset(e.free_symbols)
    return out


@lru_cache(maxsize=256)
def _field_of(syms: frozenset):
    """ZZ(syms) with construct_domain's order of the generators (QQ without symbols)."""
    if not syms:
        return QQ
    K, _ = construct_domain(list(syms), field=True)
    return K


def _element(K, e, memo: dict):
    """K.from_sympy(e), memoised in ``memo`` (the memo of K in _ELEMENTS)."""
    out = memo.get(e)
    if out is None:
        try:
            out = memo[e] = K.from_sympy(e)
        except CoercionFailed as exc:
            raise _NotRationalFunction(e) from exc
    return out


def _dms_constructed(Ms, flat) -> tuple[DomainMatrix, ...]:
    """:func:`_dms` by sympy's domain construction over all entries."""
    if flat:
        K0, elems = construct_domain(flat)
        K = K0.get_field()
        if K != K0:
            elems = [K.convert_from(e, K0) for e in elems]
    else:
        K, elems = QQ, []
    out, k = [], 0
    for M in Ms:
        r, c = M.shape
        out.append(DomainMatrix([elems[k + i * c: k + (i + 1) * c] for i in range(r)], (r, c), K))
        k += r * c
    return tuple(out)


def _pivot_factors(M: sp.Matrix) -> tuple[int, list[sp.Expr]]:
    """Generic rank of M and the irreducible factors of its pivots' numerators.

    The rank can drop only where the product of the pivots vanishes, so those
    factors bound the degenerate set from outside.
    """
    if M.rows == 0 or M.cols == 0:
        return 0, []
    return _pivot_factors_dm(_dm(M))


def _pivot_factors_dm(dm: DomainMatrix) -> tuple[int, list[sp.Expr]]:
    """:func:`_pivot_factors` of a DomainMatrix over a field."""
    nr, nc = dm.shape
    if nr == 0 or nc == 0:
        return 0, []
    K = dm.domain
    rows = [list(r) for r in dm.to_list()]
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
        for fac in _numerator_factors(K.to_sympy(pv)):
            if fac not in factors:
                factors.append(fac)
    return len(pivots), factors


@lru_cache(maxsize=4096)
def _numerator_factors(e: sp.Expr) -> tuple[sp.Expr, ...]:
    """The irreducible factors with symbols of the numerator of ``e`` (cached: pivots recur)."""
    num = sp.numer(sp.together(e))
    return tuple(fac for fac, _ in sp.factor_list(num)[1] if fac.free_symbols)


@lru_cache(maxsize=4096)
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
    """A basis of the controllable subspace of (A, B) and the pivot factors of its Krylov matrix.

    Computed once per content of (A, B) (the trust analysis asks for the same pair once per output channel
    and state coordinate); every call returns a fresh matrix and list.
    """
    Q, factors = _controllable_cached(sp.ImmutableMatrix(A), sp.ImmutableMatrix(B))
    return sp.Matrix(Q), list(factors)


@lru_cache(maxsize=1024)
def _controllable_cached(A: sp.ImmutableMatrix, B: sp.ImmutableMatrix) -> tuple[sp.ImmutableMatrix, tuple]:
    n = A.rows
    if B.cols == 0 or n == 0:
        return sp.ImmutableMatrix(sp.zeros(n, 0)), ()
    dQ, factors = _controllable_dm(*_dms(A, B))
    return sp.ImmutableMatrix(dQ.to_Matrix() if dQ.shape[1] else sp.zeros(n, 0)), tuple(factors)


def _controllable_dm(dA: DomainMatrix, dB: DomainMatrix) -> tuple[DomainMatrix, list[sp.Expr]]:
    """:func:`controllable_subspace` over the field of dA and dB (exact Krylov matrix [B, AB, ...])."""
    n = dA.shape[0]
    blocks, cur = [], dB
    for _ in range(n):
        blocks.append(cur)
        cur = dA * cur
    Kr = blocks[0].hstack(*blocks[1:])
    rank, factors = _pivot_factors_dm(Kr)
    basis = Kr.columnspace() if rank else DomainMatrix.zeros((n, 0), dA.domain)
    return basis, factors


def generic_rank(M: sp.Matrix) -> int:
    """Rank of M over the field of rational functions of its entries (exact; the rank for all
    parameter values off the degenerate set).

    Examples
    --------
    >>> a = sp.Symbol("a", positive=True)
    >>> generic_rank(sp.Matrix([[a, 1], [a**2, a]]))
    1
    """
    if M.rows == 0 or M.cols == 0:
        return 0
    dm = _dm(M)
    K = dm.domain
    if not (K.is_QQ or K.is_ZZ or (K.is_FractionField and (K.domain.is_ZZ or K.domain.is_QQ))):
        return int(dm.rank())  # floats or algebraic numbers: elimination in the given row order, no memo
    # exact entries: the rank does not depend on the order of the rows (designs that differ in the order of
    # y1 have row-permuted matrices), so it is memoised by the rows as a multiset
    key = (K, M.cols, tuple(sorted(map(tuple, M.tolist()), key=hash)))
    out = _RANKS.get(key)
    if out is None:
        out = _RANKS[key] = int(dm.rank())
    return out


#: generic_rank of exact matrices, by (field, columns, rows sorted by hash)
_RANKS: dict = {}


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
    positive when the verdict is None (it depends on the parameters).  Cached by polynomial.
    """
    verdict, conditions = _hurwitz_cached(sp.sympify(poly))
    return verdict, list(conditions)


@lru_cache(maxsize=4096)
def _hurwitz_cached(poly: sp.Expr) -> tuple[bool | None, tuple[sp.Expr, ...]]:
    verdict, conditions = _hurwitz(poly)
    return verdict, tuple(conditions)


def _hurwitz(poly: sp.Expr) -> tuple[bool | None, list[sp.Expr]]:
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
    return list(_roots_cached(factor))


@lru_cache(maxsize=4096)
def _roots_cached(factor: sp.Expr) -> tuple[sp.Expr, ...]:
    P = sp.Poly(factor, s)
    if P.degree() <= 2:
        rts = sp.roots(P)
        out = []
        for r, m in rts.items():
            out += [sp.factor(r)] * m
        return tuple(out)
    return tuple(sp.CRootOf(P, k) for k in range(P.degree()))  # pragma: no cover - not met in the CACC model


# --------------------------------------------------------------------------- results
#: expression -> str(expression) (:func:`text`)
_TEXT: dict = {}


def text(e) -> str:
    """str(e), memoised by expression: the members of every design print the same few poles again and again
    (sympy's printer is deterministic, so the memo changes no character)."""
    out = _TEXT.get(e)
    if out is None:
        out = _TEXT[e] = str(e)
    return out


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
        return {"holds": self.verdict, "poles": [text(p) for p in self.poles], "dim": self.dim,
                "conditions": [text(c) for c in self.conditions], "degenerate": self.degenerate}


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
    if B.cols == 0 or A.rows == 0:
        return True, [], 0, [], []
    dA, dB = _dms(A, B)
    dQ, factors = _controllable_dm(dA, dB)
    dim = dQ.shape[1]
    if dim == 0:
        return True, [], 0, [], factors
    Ac = _restriction(dA, dQ)
    # the expression of sympy's Matrix.charpoly(s) (PurePoly over the matrix's domain), from the
    # DomainMatrix directly
    cp_expr = sp.PurePoly(Ac.charpoly(), s, domain=Ac.domain).as_expr()
    verdict, poles, conditions = _charpoly_poles(cp_expr)
    return verdict, list(poles), dim, list(conditions), factors


def _restriction(dA: DomainMatrix, dQ: DomainMatrix) -> DomainMatrix:
    """A restricted to the A-invariant span of Q's columns: the unique Ac with A Q = Q Ac.

    Solved on dim independent rows R of Q (the pivots of rref(Q^T)): Ac = Q_R^-1 (A Q)_R, the same
    exact matrix as (Q^T Q)^-1 Q^T A Q (:func:`_restriction_reference`, tested) without the products
    of high degree in Q^T Q.
    """
    _, rows = dQ.transpose().rref()
    rows = list(rows)
    cols = list(range(dQ.shape[1]))
    return dQ.extract(rows, cols).inv() * (dA.extract(rows, list(range(dA.shape[1]))) * dQ)


def _restriction_reference(dA: DomainMatrix, dQ: DomainMatrix) -> DomainMatrix:
    """(Q^T Q)^-1 Q^T A Q: the least-squares form of :func:`_restriction`."""
    return (dQ.transpose() * dQ).inv() * dQ.transpose() * dA * dQ


@lru_cache(maxsize=4096)
def _charpoly_poles(cp_expr: sp.Expr) -> tuple[bool | None, tuple, tuple]:
    """Verdict, sorted poles and Routh conditions of a characteristic polynomial (cached by expression)."""
    cp = sp.factor_list(sp.numer(sp.together(cp_expr)))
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
    return verdict, tuple(poles), tuple(conditions)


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
        dA21, dP, dF1, dF2 = _dms(A21, _pinv_cached(sp.ImmutableMatrix(A11)), F1, F2)
        return _pivot_factors_dm(dA21 * dP * dF1 - dF2)
    return _pivot_factors(-sp.Matrix(F2))


def rank_check(A11: sp.Matrix, A21: sp.Matrix, F1: sp.Matrix, F2: sp.Matrix, required: int) -> RankCheck:
    """`ass:rank`: rank(A21 A11^+ F1 - F2) == ``required`` (= rank(F_e) = 1 + h for the CACC model).

    The rank is the generic rank over the positive parameters; values at which it
    drops are listed in ``degenerate``.  Results are cached by the content of the matrices.
    """
    im = sp.ImmutableMatrix
    return _rank_check_cached(im(A11), im(A21), im(F1), im(F2), int(required))


@lru_cache(maxsize=None)
def _rank_check_cached(A11: sp.ImmutableMatrix, A21: sp.ImmutableMatrix, F1: sp.ImmutableMatrix,
                       F2: sp.ImmutableMatrix, required: int) -> RankCheck:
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
