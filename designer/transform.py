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
from typing import Iterator

import sympy as sp
from sympy.polys.matrices import DomainMatrix

from platoon_smo.common.errors import ModelError
from .extended import ExtendedSystem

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


@lru_cache(maxsize=256)
def _ext_dms(ext: ExtendedSystem) -> tuple[DomainMatrix, ...]:
    """A_e, B_e, E_e, F_e, C_e as DomainMatrices, converted once per design."""
    return tuple(_dm(M) for M in (ext.A_e, ext.B_e, ext.E_e, ext.F_e, ext.C_e))


def _blocks(ext: ExtendedSystem, T: sp.Matrix, Tinv: sp.Matrix, family: str, witness) -> Transformed:
    """All blocks of eq. (SMO_system), computed exactly over the field of rational functions."""
    n1, n = ext.n - ext.p, ext.n
    dT, dTi = _dm(T), _dm(Tinv)
    dA, dB, dE, dF, dC = _ext_dms(ext)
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


def transform(ext: ExtendedSystem, T: sp.Matrix, family: str = "general", witness=()) -> Transformed:
    """Apply an arbitrary T (checked: invertible and C_e T^-1 = [0 I_p])."""
    T = sp.Matrix(T)
    if T.shape != (ext.n, ext.n):
        raise ModelError(f"T must be ({ext.n}, {ext.n}); got shape {T.shape}")
    if sp.cancel(T.det()) == 0:
        raise ModelError("T must be invertible; det(T) = 0")
    return _blocks(ext, T, T.inv(), family, witness)


def selection_family(ext: ExtendedSystem) -> Iterator[Transformed]:
    """Every T = [S; C_e] where S selects n-p coordinates of x and T is invertible (family (a))."""
    n1, n, p = ext.n - ext.p, ext.n, ext.p
    names = ext.state_names
    C = sp.Matrix(ext.C_e)
    for idx in combinations(range(n), n1):
        rest = [j for j in range(n) if j not in idx]
        CJ = C.extract(list(range(p)), rest)
        if _dm(CJ).det() == 0:  # det T = +-det(C_e[:, rest])
            continue
        S = sp.zeros(n1, n)
        for r, j in enumerate(idx):
            S[r, j] = 1
        T = sp.Matrix.vstack(S, C)
        # x_I = x1 and C_J x_J + C_I x_I = x2 give T^-1 in closed form
        CJi = _dm(CJ).to_field().inv().to_Matrix()
        CI = C.extract(list(range(p)), list(idx))
        Tinv = sp.zeros(n, n)
        for r, j in enumerate(idx):
            Tinv[j, r] = 1
        lower = (-CJi * CI).row_join(CJi)
        for r, j in enumerate(rest):
            Tinv[j, :] = lower[r, :]
        yield _blocks(ext, T, Tinv, "selection", [names[j] for j in idx])


def min_norm(ext: ExtendedSystem) -> Transformed:
    """T^-1 = [N, C_e^T (C_e C_e^T)^-1], N = sympy's basis of null(C_e) (family (b))."""
    C = sp.Matrix(ext.C_e)
    N = sp.Matrix.hstack(*C.nullspace()) if ext.n > ext.p else sp.zeros(ext.n, 0)
    R = C.T * (C * C.T).inv()
    Tinv = sp.Matrix.hstack(N, R) if N.cols else R
    return _blocks(ext, Tinv.inv(), Tinv, "min_norm", ())


def general_T(base: Transformed, K: sp.Matrix) -> Transformed:
    """T_K = [[I, -K], [0, I]] T_0: x1' = x1 - K x2, the general admissible T up to a basis of x1.

    Then A11' = A11 - K A21, E1' = E1 - K E2, F1' = F1 - K F2.
    """
    n1, p = base.n1, base.ext.p
    K = sp.Matrix(K)
    if K.shape != (n1, p):
        raise ModelError(f"K must be ({n1}, {p}); got shape {K.shape}")
    M = sp.Matrix(sp.BlockMatrix([[sp.eye(n1), -K], [sp.zeros(p, n1), sp.eye(p)]]))
    Minv = sp.Matrix(sp.BlockMatrix([[sp.eye(n1), K], [sp.zeros(p, n1), sp.eye(p)]]))
    return _blocks(base.ext, M * base.T, base.Tinv * Minv, "general", ())
