"""The state transformation T with C_e T^-1 = [0 I_p] (Sec. II-C, eq. (SMO_system)).

T is not unique, and A11, E1, F1 (and with them `ass:polesE`, `ass:polesF`) depend
on which T is chosen.  Two families are enumerated here:

* ``selection``: x1 is n-p of the extended state's own coordinates, T = [S; C_e],
  for every coordinate subset S that makes T invertible;
* ``min_norm``: T^-1 = [N, C_e^T (C_e C_e^T)^-1] with N a basis of null(C_e).

Every other admissible T is T_K = [[M, -M K], [0, I]] T_0 (see :func:`general_T`);
the search over K belongs to ``proofs``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from itertools import combinations
from math import gcd
from typing import Iterator

import sympy as sp
from sympy.polys.constructor import construct_domain
from sympy.polys.domains.domain import Domain
from sympy.polys.matrices import DomainMatrix
from sympy.polys.polyerrors import CoercionFailed

from platoon_smo.common.errors import ModelError

from .extended import ExtendedSystem, extend
from .model import filter_gain

__all__ = ["Transformed", "transform", "selection_family", "min_norm", "general_T", "FAMILIES"]

FAMILIES = ("selection", "min_norm")


@dataclass(frozen=True, repr=False)
class Transformed:
    """The blocks of eq. (SMO_system) for one T.  Names follow the paper."""

    ext: ExtendedSystem
    family: str  #: "selection", "min_norm" or "general"
    witness: tuple[str, ...]  #: the coordinates S chosen as x1 (selection), else ()
    T: sp.ImmutableMatrix  #: x_T = T x
    Tinv: sp.ImmutableMatrix  #: T^-1
    A11: sp.ImmutableMatrix  #: (n-p, n-p) block of T A_e T^-1
    A12: sp.ImmutableMatrix  #: (n-p, p)
    A21: sp.ImmutableMatrix  #: (p, n-p)
    A22: sp.ImmutableMatrix  #: (p, p)
    B1: sp.ImmutableMatrix  #: rows 1..n-p of T B_e
    B2: sp.ImmutableMatrix  #: rows n-p+1..n of T B_e
    E1: sp.ImmutableMatrix  #: rows 1..n-p of T E_e
    E2: sp.ImmutableMatrix  #: rows n-p+1..n of T E_e (= C_e E_e)
    F1: sp.ImmutableMatrix  #: rows 1..n-p of T F_e
    F2: sp.ImmutableMatrix  #: rows n-p+1..n of T F_e (= C_e F_e)

    @property
    def n1(self) -> int:
        """Dimension of x1 (n - p)."""
        return self.ext.n - self.ext.p

    def __repr__(self) -> str:
        return (f"Transformed(order={self.ext.order}, h={self.ext.h}, family={self.family!r}, "
                f"witness={self.witness}, n1={self.n1})")


def _dm(M) -> DomainMatrix:
    return DomainMatrix.from_Matrix(sp.Matrix(M))


# --------------------------------------------------------------------------- one field per model
# Every block of eq. (SMO_system) is a rational function of the model's symbols and the filter gains.
# All products are taken in one field K (built once per model), on sparse DomainMatrices, so that no
# product pays for sympy's domain construction (construct_domain) again.  K's generators are sorted
# as construct_domain sorts them for any single matrix, so an element prints exactly as it would in
# the smaller field of that matrix (same normalisation of numerator and denominator).

@lru_cache(maxsize=32)
def _field(model) -> Domain:
    """The field of rational functions containing every entry of the model and every f_j (cached)."""
    entries = [e for name in ("A", "B", "E", "F", "C", "c") for e in getattr(model, name)]
    entries += [filter_gain(j) for j in range(1, model.p + 1)]
    K, _ = construct_domain(entries, field=True)
    return K


#: memoised conversions between sympy expressions, domain elements and matrices (the same few
#: entries and blocks recur in every member T of every design; all keys are exact values)
_FROM_SYMPY: dict = {}
_SYMPY_OF: dict = {}
_MATRICES: dict = {}
_GROUND: dict = {}
#: lcm(d, q) and d / q of denominators in :func:`_split`, by (d, q) per ring: A_e of every design has
#: the same few denominators (products of the model's parameters and the f_j)
_LCMS: dict = {}
_QUOS: dict = {}
#: field.new(numerator, denominator) of :func:`_product`, by the pair, per field: the products of every member T
#: of every design have about 50 distinct entries among 4 000
_CANCELLED: dict = {}


def clear_caches() -> None:
    """Forget every memoised conversion and cached family of this module (for benchmarks)."""
    for d in (_FROM_SYMPY, _SYMPY_OF, _MATRICES, _GROUND, _LCMS, _QUOS, _CANCELLED):
        d.clear()
    for f in (_field, _ring_of, _ext_dms, _selections, _selection_family, _min_norm):
        f.cache_clear()


def _fast(K: Domain) -> bool:
    """Does the fast path apply: K a field of rational functions over ZZ or QQ?"""
    return K.is_FractionField and (K.domain.is_ZZ or K.domain.is_QQ)


class _NotInField(Exception):
    """An entry that is not an exact rational function in the generators of the model's field."""


def _to_K(M, K: Domain) -> DomainMatrix:
    """A sympy matrix as a sparse DomainMatrix over K (entries converted one by one, no domain search).

    Raises
    ------
    _NotInField
        For an entry with a float or outside K (the caller then takes the reference path).
    """
    rows, cols = M.shape
    d: dict[int, dict[int, object]] = {}
    memo = _per_domain(_FROM_SYMPY, K)
    for (i, j), e in M.todok().items():
        v = memo.get(e)
        if v is None:
            if e.has(sp.Float):
                raise _NotInField(e)
            try:
                v = memo[e] = K.from_sympy(e)
            except CoercionFailed as exc:
                raise _NotInField(e) from exc
        if v:
            d.setdefault(i, {})[j] = v
    return DomainMatrix(d, (rows, cols), K)


def _per_domain(memo: dict, K) -> dict:
    """The memo of one domain (or ring) inside ``memo``: hashing K once per matrix, not once per entry
    (a domain's hash is not cached by sympy and costs more than the entry's)."""
    out = memo.get(K)
    if out is None:
        out = memo[K] = {}
    return out


def _to_sympy(K: Domain, v) -> sp.Expr:
    """K.to_sympy, memoised by value (the same few entries recur in every T A_e T^-1)."""
    memo = _per_domain(_SYMPY_OF, K)
    e = memo.get(v)
    if e is None:
        e = memo[v] = K.to_sympy(v)
    return e


def _to_matrix(M: DomainMatrix, r0: int = 0, r1: int | None = None, c0: int = 0,
               c1: int | None = None) -> sp.ImmutableMatrix:
    """Rows r0..r1-1, columns c0..c1-1 of a DomainMatrix over K as an ImmutableMatrix (default: all).

    Read from the sparse rows directly (no extract) and only the nonzero entries are converted.
    """
    nr, nc = M.shape
    r1 = nr if r1 is None else r1
    c1 = nc if c1 is None else c1
    rows, cols = r1 - r0, c1 - c0
    flat = [sp.S.Zero] * (rows * cols)
    K = M.domain
    memo = _per_domain(_SYMPY_OF, K)
    for i, row in M.to_sdm().items():
        if not r0 <= i < r1:
            continue
        base = (i - r0) * cols - c0
        for j, v in row.items():
            if c0 <= j < c1:
                e = memo.get(v)
                if e is None:
                    e = memo[v] = K.to_sympy(v)
                flat[base + j] = e
    key = (rows, cols, tuple(flat))
    out = _MATRICES.get(key)
    if out is None:
        out = _MATRICES[key] = sp.ImmutableMatrix(rows, cols, flat, copy=False)  # sympy entries: no sympify pass
    return out


def _split(M: DomainMatrix, K: Domain) -> tuple[DomainMatrix, object]:
    """M = N / d for M over K (a field of rational functions) or over QQ / ZZ: N over K's polynomial
    ring, d the lcm of the denominators of M's entries (an element of that ring)."""
    R = _ring_of(K)
    ring = K.field.ring
    sdm = M.to_sdm()
    F = M.domain
    if F.is_QQ or F.is_ZZ:  # T and T^-1: integer denominators
        den = 1
        for row in sdm.values():
            for v in row.values():
                q = F.denom(v)
                den = den * q // gcd(den, q) if q != 1 else den
        rows = {i: {j: _ground(ring, int(F.numer(v)) * (den // int(F.denom(v)))) for j, v in row.items()}
                for i, row in sdm.items()}
        return DomainMatrix(rows, M.shape, R), _ground(ring, den)
    one = ring.one
    d = one
    lcms, quos = _per_domain(_LCMS, ring), _per_domain(_QUOS, ring)
    for row in sdm.values():
        for v in row.values():
            q = v.denom
            if q != one and q != d:
                key = (d, q)
                nd = lcms.get(key)
                if nd is None:
                    nd = lcms[key] = d.lcm(q)
                d = nd

    def scaled(v):
        q = v.denom
        if q == d:
            return v.numer
        key = (d, q)
        c = quos.get(key)
        if c is None:
            c = quos[key] = d.exquo(q)
        return v.numer * c

    rows = {i: {j: scaled(v) for j, v in row.items()} for i, row in sdm.items()}
    return DomainMatrix(rows, M.shape, R), d


@lru_cache(maxsize=32)
def _ring_of(K: Domain) -> Domain:
    """K.get_ring() (built once: sympy builds a new ring domain on every call)."""
    return K.get_ring()


def _ground(ring, c: int):
    """The constant polynomial c of ``ring`` (memoised)."""
    memo = _per_domain(_GROUND, ring)
    out = memo.get(c)
    if out is None:
        out = memo[c] = ring.ground_new(c)
    return out


def _product(K: Domain, *parts) -> DomainMatrix:
    """The product of matrices given as (N, d) pairs of :func:`_split`, as a DomainMatrix over K.

    Over a field of rational functions the product is taken over its polynomial ring,
    (N1/d1)(N2/d2)... = (N1 N2 ...)/(d1 d2 ...), and each nonzero entry is cancelled once: the same
    (canonical) field elements as multiplying in K, without a gcd per multiply-add.
    """
    N, d = parts[0]
    for Nm, dm in parts[1:]:
        N, d = N * Nm, d * dm
    field = K.field
    memo = _per_domain(_CANCELLED, K)

    def cancelled(v):
        key = (v, d)
        out = memo.get(key)
        if out is None:
            out = memo[key] = field.new(v, d)
        return out

    rows = {i: {j: cancelled(v) for j, v in row.items()} for i, row in N.to_sdm().items()}
    return DomainMatrix(rows, N.shape, K)


@dataclass(frozen=True)
class _ExtDM:
    """The matrices of one extended system over the model's field K, converted once per design."""

    K: Domain
    A: tuple  #: A_e as (N, d) (:func:`_split`)
    BEF: tuple[DomainMatrix, ...]  #: B_e, E_e, F_e over K
    BEF_split: tuple  #: B_e, E_e, F_e as (N, d)
    C: tuple  #: C_e as (N, d)
    C_BEF: tuple[DomainMatrix, ...]  #: C_e B_e, C_e E_e, C_e F_e over K (the rows x2 of T B_e, ... for every T)


@lru_cache(maxsize=256)
def _ext_dms(ext: ExtendedSystem) -> _ExtDM | None:
    """:class:`_ExtDM` of a design (cached); None when the fast path does not apply to its model."""
    K = _field(ext.model)
    if not _fast(K):  # pragma: no cover - every model of the paper is one of rational functions
        return None
    try:
        A, B, E, F, C = (_to_K(M, K) for M in (ext.A_e, ext.B_e, ext.E_e, ext.F_e, ext.C_e))
    except _NotInField:  # pragma: no cover
        return None
    sA, sC = _split(A, K), _split(C, K)
    sBEF = tuple(_split(M, K) for M in (B, E, F))
    return _ExtDM(K, sA, (B, E, F), sBEF, sC, tuple(_product(K, sC, sM) for sM in sBEF))


def _blocks_dm(ext: ExtendedSystem, dT: DomainMatrix, dTi: DomainMatrix, T, Tinv, family: str,
               witness, selected: tuple[int, ...] | None = None) -> Transformed:
    """All blocks of eq. (SMO_system), computed exactly over the field of rational functions.

    ``selected``: T = [S; C_e] with S the rows e_j^T, j in ``selected`` (the selection family); then
    T M = [M[selected, :]; C_e M] is read off instead of multiplied, and C_e T^-1 = [0 I] was checked
    by the caller.
    """
    X = _ext_dms(ext)
    if X is None:  # pragma: no cover - every model of the paper is one of rational functions
        return _blocks_reference(ext, T, Tinv, family, witness)
    n1, n, p = ext.n - ext.p, ext.n, ext.p
    K = X.K
    sTi = _split(dTi, K)
    if selected is None:
        sT = _split(dT, K)
        check = _product(K, X.C, sTi)
        want = DomainMatrix({i: {n1 + i: K.one} for i in range(p)}, (p, n), K)
        if check != want:
            raise ModelError(f"T does not satisfy C_e T^-1 = [0 I_p]; got C_e T^-1 = {check.to_Matrix().tolist()}")
        # each of T A_e T^-1, T B_e, ... as (rows x1, rows x2): (matrix, first row, last row + 1) twice
        TA, TB, TE, TF = (((M, 0, n1), (M, n1, n)) for M in
                          [_product(K, sT, X.A, sTi)] + [_product(K, sT, sM) for sM in X.BEF_split])
    else:
        rows = list(selected)
        NP, dP = X.A[0] * sTi[0], X.A[1] * sTi[1]  # A_e T^-1 = NP / dP
        TA = ((_product(K, (NP.extract(rows, list(range(n))), dP)), 0, n1), (_product(K, X.C, (NP, dP)), 0, p))
        TB, TE, TF = (((M.extract(rows, list(range(M.shape[1]))), 0, n1), (CM, 0, p))
                      for M, CM in zip(X.BEF, X.C_BEF))

    def blk(part, c0: int, c1: int | None = None) -> sp.ImmutableMatrix:
        M, r0, r1 = part
        c1 = M.shape[1] if c1 is None else c1
        if r1 == r0 or c1 == c0:
            return sp.ImmutableMatrix(sp.zeros(r1 - r0, c1 - c0))
        return _to_matrix(M, r0, r1, c0, c1)

    T = T if isinstance(T, sp.ImmutableMatrix) else sp.ImmutableMatrix(T)
    Tinv = Tinv if isinstance(Tinv, sp.ImmutableMatrix) else sp.ImmutableMatrix(Tinv)
    return Transformed(
        ext, family, tuple(witness), T, Tinv,
        blk(TA[0], 0, n1), blk(TA[0], n1, n), blk(TA[1], 0, n1), blk(TA[1], n1, n),
        blk(TB[0], 0), blk(TB[1], 0), blk(TE[0], 0), blk(TE[1], 0), blk(TF[0], 0), blk(TF[1], 0))


def _blocks_reference(ext: ExtendedSystem, T: sp.Matrix, Tinv: sp.Matrix, family: str, witness) -> Transformed:
    """The blocks by plain DomainMatrix products, each matrix in the domain sympy constructs for it.

    The reference for :func:`_blocks_dm` (tests compare the two on every member of every design)
    and its fallback for a model whose entries are not rational functions.
    """
    n1, n = ext.n - ext.p, ext.n
    dT, dTi = _dm(T), _dm(Tinv)
    dA, dB, dE, dF, dC = (_dm(M) for M in (ext.A_e, ext.B_e, ext.E_e, ext.F_e, ext.C_e))
    want = sp.Matrix.hstack(sp.zeros(ext.p, n1), sp.eye(ext.p))
    check = (dC * dTi).to_Matrix()
    if check != want:
        raise ModelError(f"T does not satisfy C_e T^-1 = [0 I_p]; got C_e T^-1 = {check.tolist()}")
    TA = dT * dA * dTi
    TB, TE, TF = dT * dB, dT * dE, dT * dF
    top, bot, left, right = list(range(n1)), list(range(n1, n)), list(range(n1)), list(range(n1, n))

    def blk(M: DomainMatrix, rows, cols) -> sp.ImmutableMatrix:
        if not rows or not cols:
            return sp.ImmutableMatrix(sp.zeros(len(rows), len(cols)))
        return sp.ImmutableMatrix(M.extract(rows, cols).to_Matrix())

    ub, ue, uf = (list(range(M.shape[1])) for M in (TB, TE, TF))
    return Transformed(
        ext, family, tuple(witness), sp.ImmutableMatrix(T), sp.ImmutableMatrix(Tinv),
        blk(TA, top, left), blk(TA, top, right), blk(TA, bot, left), blk(TA, bot, right),
        blk(TB, top, ub), blk(TB, bot, ub), blk(TE, top, ue), blk(TE, bot, ue), blk(TF, top, uf), blk(TF, bot, uf))


def _blocks(ext: ExtendedSystem, T: sp.Matrix, Tinv: sp.Matrix, family: str, witness) -> Transformed:
    """:func:`_blocks_dm` for T and T^-1 given as sympy matrices (any exact T; others: the reference)."""
    K = _field(ext.model)
    try:
        dT, dTi = _to_K(sp.Matrix(T), K), _to_K(sp.Matrix(Tinv), K)
    except _NotInField:
        return _blocks_reference(ext, T, Tinv, family, witness)
    return _blocks_dm(ext, dT, dTi, T, Tinv, family, witness)


def transform(ext: ExtendedSystem, T: sp.Matrix, family: str = "general", witness=()) -> Transformed:
    """Apply an arbitrary T (checked: invertible and C_e T^-1 = [0 I_p])."""
    T = sp.Matrix(T)
    if T.shape != (ext.n, ext.n):
        raise ModelError(f"T must be ({ext.n}, {ext.n}); got shape {T.shape}")
    if sp.cancel(T.det()) == 0:
        raise ModelError("T must be invertible; det(T) = 0")
    return _blocks(ext, T, T.inv(), family, witness)


def _dm_exact(M) -> DomainMatrix:
    """M as a sparse DomainMatrix over the smallest field of its own entries (QQ for C_e of a model
    with numeric C)."""
    return DomainMatrix.from_Matrix(sp.Matrix(M)).to_sparse().to_field()


def _bareiss_det(a: list[list[int]]) -> int:
    """Determinant of a square integer matrix (list of rows, modified in place), fraction-free."""
    n, sign, prev = len(a), 1, 1
    for k in range(n - 1):
        if a[k][k] == 0:
            sw = next((i for i in range(k + 1, n) if a[i][k] != 0), None)
            if sw is None:
                return 0
            a[k], a[sw] = a[sw], a[k]
            sign = -sign
        akk = a[k][k]
        for i in range(k + 1, n):
            aik, ai, ak = a[i][k], a[i], a[k]
            for j in range(k + 1, n):
                ai[j] = (ai[j] * akk - aik * ak[j]) // prev  # exact (Bareiss)
        prev = akk
    return sign * a[n - 1][n - 1] if n else 1


def _nonsingular_test(C: sp.Matrix):
    """``f(cols)``: is the square submatrix C[:, cols] invertible?  Exact.

    Integer C (every model of the paper) uses fraction-free elimination on Python ints, a few
    microseconds per test (11 k tests for the 120 designs); other C the determinant over its domain.
    """
    rows = C.tolist()
    if all(e.is_Integer for r in rows for e in r):
        rows = [[int(e) for e in r] for r in rows]
        return lambda cols: _bareiss_det([[r[j] for j in cols] for r in rows]) != 0
    dC = _dm_exact(C)
    prow = list(range(C.rows))
    return lambda cols: dC.extract(prow, list(cols)).det() != 0


def selection_family(ext: ExtendedSystem) -> Iterator[Transformed]:
    """Every T = [S; C_e] where S selects n-p coordinates of x and T is invertible (family (a)).

    The members are computed once per design (cached; Transformed is immutable).
    """
    return iter(_selection_family(ext))


@lru_cache(maxsize=256)
def _selections(C_e: sp.ImmutableMatrix) -> tuple[tuple[tuple[int, ...], tuple[int, ...], dict, dict], ...]:
    """Every admissible selection for this C_e: (I, J, CJ^-1, -CJ^-1 C_I) for x1 = x_I, T = [S_I; C_e].

    Cached by the content of C_e: designs with the same ordered y1 and h share C_e (the order of y2 does
    not enter it), so the 11 k determinant tests and the inverses over QQ are done once per C_e, not
    once per design.  The SDM rows returned are shared: callers copy them (:func:`_selection_family`).
    """
    p, n = C_e.shape
    n1 = n - p
    dC = _dm_exact(C_e)
    prow = list(range(p))
    nonsingular = _nonsingular_test(C_e)
    out = []
    for idx in combinations(range(n), n1):
        rest = tuple(j for j in range(n) if j not in idx)
        if not nonsingular(rest):  # det T = +-det(C_e[:, rest])
            continue
        # x_I = x1 and C_J x_J + C_I x_I = x2 give T^-1 in closed form:
        # T^-1[I, :] = [I 0], T^-1[J, :] = [-CJ^-1 C_I, CJ^-1]
        dCJi = dC.extract(prow, list(rest)).inv()
        lower = (-(dCJi * dC.extract(prow, list(idx)))).to_sdm()
        out.append((idx, rest, dCJi.to_sdm(), lower))
    return tuple(out)


# --------------------------------------------------------------------------- designs that differ in the order of y1
# Two designs with the same h and the same ordered y2 whose y1 differ only in order have C_e' = Pi C_e (Pi a
# permutation of the first p - h rows) and the same A_e, B_e, E_e, F_e.  For either family T' = diag(I, Pi) T:
# the selection family picks the same coordinate sets S (det C_e'[:, J] = +-det C_e[:, J]) and C_J'^-1 =
# C_J^-1 Pi^T; the min-norm family has null(C_e') = null(C_e) with the same basis (the reduced row echelon form
# does not depend on the order of the rows) and C_e'^T (C_e' C_e'^T)^-1 = C_e^T (C_e C_e^T)^-1 Pi^T.  So every
# block of eq. (SMO_system) of the one is a permutation of the other's rows or columns, the same exact entries:
# the families are computed once, for y1 in ascending order, and permuted for the other orders.

def _sorted_twin(ext: ExtendedSystem) -> tuple[ExtendedSystem, list[int]] | None:
    """(the design with y1 ascending, same h and y2; rows) with C_e of ``ext`` = C_e of the twin's rows ``rows``;
    None when y1 is ascending already."""
    y1 = list(ext.y1)
    asc = sorted(y1)
    if y1 == asc:
        return None
    twin = extend(ext.model, tuple(asc) + tuple(ext.y2), ext.h)
    return twin, [asc.index(j) for j in y1] + list(range(len(y1), ext.p))


def _permuted(ext: ExtendedSystem, t: Transformed, rows: list[int]) -> Transformed:
    """The member of ``ext`` with T' = diag(I, Pi) T from the twin's member ``t`` (x2' = Pi x2: x2'[k] = x2[rows[k]])."""
    n1, n = t.n1, t.ext.n
    r = list(range(n1)) + [n1 + k for k in rows]
    every = list(range(n))

    def rows_of(M: sp.ImmutableMatrix) -> sp.ImmutableMatrix:
        return M.extract(rows, list(range(M.cols))) if M.rows else M

    return Transformed(
        ext, t.family, t.witness, t.T.extract(r, every), t.Tinv.extract(every, r),
        t.A11, t.A12.extract(list(range(n1)), rows) if n1 else t.A12, rows_of(t.A21),
        t.A22.extract(rows, rows), t.B1, rows_of(t.B2), t.E1, rows_of(t.E2), t.F1, rows_of(t.F2))


@lru_cache(maxsize=256)
def _selection_family(ext: ExtendedSystem) -> tuple[Transformed, ...]:
    twin = _sorted_twin(ext)
    if twin is not None:
        return tuple(_permuted(ext, t, twin[1]) for t in _selection_family(twin[0]))
    n1, n, p = ext.n - ext.p, ext.n, ext.p
    names = ext.state_names
    dC = _dm_exact(ext.C_e)
    F = dC.domain
    want = DomainMatrix({i: {n1 + i: F.one} for i in range(p)}, (p, n), F)
    out = []
    for idx, rest, CJi, lower in _selections(ext.C_e):
        T: dict[int, dict[int, object]] = {r: {j: F.one} for r, j in enumerate(idx)}
        for i, row in dC.to_sdm().items():
            T[n1 + i] = dict(row)
        Ti: dict[int, dict[int, object]] = {j: {r: F.one} for r, j in enumerate(idx)}
        for r, j in enumerate(rest):
            row = {c: v for c, v in lower.get(r, {}).items()}
            row.update({n1 + c: v for c, v in CJi.get(r, {}).items()})
            if row:
                Ti[j] = row
        dT, dTi = DomainMatrix(T, (n, n), F), DomainMatrix(Ti, (n, n), F)
        if dC * dTi != want:  # pragma: no cover - true by construction; checked as for any T
            raise ModelError(f"T does not satisfy C_e T^-1 = [0 I_p]; got C_e T^-1 = "
                             f"{(dC * dTi).to_Matrix().tolist()}")
        out.append(_blocks_dm(ext, dT, dTi, _to_matrix(dT), _to_matrix(dTi), "selection",
                              [names[j] for j in idx], selected=idx))
    return tuple(out)


def min_norm(ext: ExtendedSystem) -> Transformed:
    """T^-1 = [N, C_e^T (C_e C_e^T)^-1], N = sympy's basis of null(C_e) (family (b)).  Cached per design."""
    return _min_norm(ext)


@lru_cache(maxsize=256)
def _min_norm(ext: ExtendedSystem) -> Transformed:
    twin = _sorted_twin(ext)
    if twin is not None:
        return _permuted(ext, _min_norm(twin[0]), twin[1])
    dC = _dm_exact(ext.C_e)
    N = _nullspace(dC)
    R = dC.transpose() * (dC * dC.transpose()).inv()
    dTi = N.hstack(R) if N.shape[1] else R
    dT = dTi.inv()
    return _blocks_dm(ext, dT, dTi, _to_matrix(dT), _to_matrix(dTi), "min_norm", ())


def _nullspace(dC: DomainMatrix) -> DomainMatrix:
    """The basis of null(C) of sympy's Matrix.nullspace, as columns: one vector per free column j of
    the reduced row echelon form (1 at j, minus the rref entries of column j at the pivots)."""
    rref, pivots = dC.rref()
    m, n = dC.shape
    K = dC.domain
    ref = rref.to_sdm()
    free = [j for j in range(n) if j not in pivots]
    cols: dict[int, dict[int, object]] = {}
    for c, j in enumerate(free):
        cols.setdefault(j, {})[c] = K.one
        for r, pc in enumerate(pivots):
            v = ref.get(r, {}).get(j)
            if v:
                cols.setdefault(pc, {})[c] = -v
    return DomainMatrix(cols, (n, len(free)), K)


def general_T(base: Transformed, K: sp.Matrix) -> Transformed:
    """T_K = [[I, -K], [0, I]] T_0: x1' = x1 - K x2, the general admissible T up to a basis of x1.

    Then A11' = A11 - K A21, E1' = E1 - K E2, F1' = F1 - K F2.
    """
    n1, p = base.n1, base.ext.p
    K = sp.Matrix(K)
    if K.shape != (n1, p):
        raise ModelError(f"K must be ({n1}, {p}); got shape {K.shape}")
    M, Minv = sp.eye(n1 + p), sp.eye(n1 + p)
    M[:n1, n1:], Minv[:n1, n1:] = -K, K
    return _blocks(base.ext, M * base.T, base.Tinv * Minv, "general", ())
