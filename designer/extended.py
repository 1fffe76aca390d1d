"""The extended system of Sec. II-C (`ssec:extended_sys`) for one design (T_y, h)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import sympy as sp

from platoon_smo.common.errors import ModelError
from platoon_smo.common.reprs import short_repr

from .model import LinearModel, filter_gain

__all__ = ["ExtendedSystem", "HasDesign", "extend", "permutation_matrix"]


def permutation_matrix(order: tuple[int, ...]) -> sp.Matrix:
    """T_y with (T_y y~)_k = y~(order[k]) (1-based ``order``)."""
    p = len(order)
    T = sp.zeros(p, p)
    for k, j in enumerate(order):
        T[k, j - 1] = 1
    return T


@dataclass(frozen=True, repr=False)
class ExtendedSystem:
    """Extended system x = [x~; z] of Sec. II-C for one design.  Attribute names follow the paper."""

    model: LinearModel
    order: tuple[int, ...]  #: 1-based indices of y~ in the rows of T_y y~
    h: int  #: dimension of y_{i,2} (the filtered outputs)
    T_y: sp.ImmutableMatrix  #: output permutation
    A_f: sp.ImmutableMatrix  #: filter gain matrix A_f = -diag(f_j) < 0
    A_e: sp.ImmutableMatrix  #: [[A, 0], [-A_f C_2, A_f]]
    B_e: sp.ImmutableMatrix  #: [[B, 0], [0, -A_f]], input [u_a; c_2]
    E_e: sp.ImmutableMatrix  #: [[E, 0], [0, -A_f]], uncertainty [eta~; zeta_2]
    F_e: sp.ImmutableMatrix  #: [[F, 0], [0, -A_f]], attack Delta = [Delta u; Delta y_2]
    C_e: sp.ImmutableMatrix  #: [[C_1, 0], [0, I_h]]
    c: sp.ImmutableMatrix  #: [c_1; 0]
    D: sp.ImmutableMatrix  #: [I_{p-h}; 0], noise zeta_1
    H: sp.ImmutableMatrix  #: [I_{p-h}; 0], output attack Delta y_1 (the paper's calligraphic H is I)

    @property
    def y1(self) -> tuple[int, ...]:
        """1-based indices of y~ kept in the output equation (y_{i,1})."""
        return self.order[: self.model.p - self.h]

    @property
    def y2(self) -> tuple[int, ...]:
        """1-based indices of y~ moved into the state equation through the filter z (y_{i,2})."""
        return self.order[self.model.p - self.h:]

    @property
    def n(self) -> int:
        """Dimension of the extended state x = [x~; z]."""
        return self.model.n0 + self.h

    @property
    def p(self) -> int:
        """Dimension of the extended output y = [y_1; z] (equals the model's p)."""
        return self.model.p

    @property
    def state_names(self) -> tuple[str, ...]:
        """Names of the extended state: the model's states, then z_j for each filtered channel j."""
        return self.model.states + tuple(f"z_{j}" for j in self.y2)

    @property
    def filter_symbols(self) -> tuple[sp.Symbol, ...]:
        """f_j for the filtered channels, in the order of y_2."""
        return tuple(filter_gain(j) for j in self.y2)

    def __repr__(self) -> str:
        return short_repr(self, ("order", "h", "y1", "y2", "n", "p"))[:-1] + f", model={self.model.name!r})"


class HasDesign:
    """Mixin of the results that carry one design's extended system as ``ext``: its order, h, n and p."""

    __slots__ = ()
    ext: ExtendedSystem

    @property
    def order(self) -> tuple[int, ...]:
        """1-based indices of y~ in the rows of T_y y~."""
        return self.ext.order

    @property
    def h(self) -> int:
        """Filter dimension."""
        return self.ext.h

    @property
    def n(self) -> int:
        """Extended state dimension."""
        return self.ext.n

    @property
    def p(self) -> int:
        """Output dimension."""
        return self.ext.p


def _assemble(blocks: list[list[sp.MatrixBase]]) -> sp.ImmutableMatrix:
    """The block matrix [[M11, M12, ...], ...] with the blocks' own entries (no BlockMatrix detour)."""
    flat, cols = [], sum(M.cols for M in blocks[0])
    for brow in blocks:
        lists = [M.tolist() for M in brow]
        for i in range(brow[0].rows):
            for L in lists:
                flat += L[i]
    # copy=False: the entries are sympy objects already (no sympify pass); the same matrix otherwise
    return sp.ImmutableMatrix(len(flat) // cols if cols else sum(r[0].rows for r in blocks), cols, flat, copy=False)


def _block_diag(M1: sp.MatrixBase, M2: sp.MatrixBase) -> sp.ImmutableMatrix:
    """sp.diag(M1, M2), assembled in one pass."""
    return _assemble([[M1, sp.zeros(M1.rows, M2.cols)], [sp.zeros(M2.rows, M1.cols), M2]])


def extend(model: LinearModel, order, h: int) -> ExtendedSystem:
    """Build the extended system of Sec. II-C for T_y given by ``order`` and filter dimension ``h``.

    Parameters
    ----------
    model : LinearModel
    order : sequence of int
        A permutation of 1..p: row k of T_y y~ is y~(order[k]).
    h : int
        0 <= h <= p, number of outputs filtered into the state equation.

    Raises
    ------
    ModelError
        If ``order`` is not a permutation of 1..p or ``h`` is outside 0..p.
    """
    return _extend(model, tuple(int(j) for j in order), h)


@lru_cache(maxsize=1024)
def _extend(model: LinearModel, order: tuple[int, ...], h: int) -> ExtendedSystem:
    """:func:`extend`, once per (model, order, h): ExtendedSystem is immutable.

    The blocks are assembled from the model's entries directly (flat lists, one ImmutableMatrix each):
    T_y C picks rows of C, and -A_f C_2 = diag(f_j) C_2 scales them, the same expressions as the matrix
    algebra of :func:`_extend_reference` (tested on every design) without its products and copies.
    """
    p = model.p
    if sorted(order) != list(range(1, p + 1)):
        raise ModelError(f"order must be a permutation of 1..{p}; got {list(order)}")
    if not 0 <= h <= p:
        raise ModelError(f"h must be in 0..{p}; got {h}")
    im = sp.ImmutableMatrix
    zero, one = sp.S.Zero, sp.S.One
    n0, n = model.n0, model.n0 + h
    C = model.C.tolist()
    Cy = [C[j - 1] for j in order]  # T_y C: row k is row order[k] of C
    gains = [filter_gain(j) for j in order[p - h:]]  # -A_f = diag(f_j) of the filtered channels
    T_y = [[one if c == j - 1 else zero for c in range(p)] for j in order]

    def flat(rows):
        return [e for r in rows for e in r]

    def mat(nr, nc, rows) -> sp.ImmutableMatrix:
        return im(nr, nc, flat(rows), copy=False)  # sympy entries: no sympify pass

    def blk(M: sp.MatrixBase) -> sp.ImmutableMatrix:  # [[M, 0], [0, -A_f]]
        if not h:
            return M if isinstance(M, sp.ImmutableMatrix) else im(M)
        k = M.cols
        rows = [r + [zero] * h for r in M.tolist()]
        rows += [[zero] * k + [gains[i] if c == i else zero for c in range(h)] for i in range(h)]
        return mat(M.rows + h, k + h, rows)

    if h:  # [[A, 0], [-A_f C_2, A_f]]
        rows = [r + [zero] * h for r in model.A.tolist()]
        rows += [[g * e for e in Cy[p - h + i]] + [-gains[i] if c == i else zero for c in range(h)]
                 for i, g in enumerate(gains)]
        A_e = mat(n, n, rows)
        A_f = mat(h, h, [[-gains[i] if c == i else zero for c in range(h)] for i in range(h)])
    else:
        A_e = model.A if isinstance(model.A, sp.ImmutableMatrix) else im(model.A)
        A_f = im(sp.zeros(0, 0))
    C_e = mat(p, n, [r + [zero] * h for r in Cy[: p - h]]
              + [[zero] * n0 + [one if c == i else zero for c in range(h)] for i in range(h)])
    # as the reference builds it (vstack): an all-zero c keeps the domain of model.c, not ZZ
    c = im(sp.Matrix.vstack(model.c.extract([j - 1 for j in order[: p - h]], [0]), sp.zeros(h, 1)))
    D = mat(p, p - h, [[one if c == i else zero for c in range(p - h)] for i in range(p - h)]
            + [[zero] * (p - h)] * h)
    ext = ExtendedSystem(model, order, h, mat(p, p, T_y), A_f, A_e, blk(model.B), blk(model.E),
                         blk(model.F), C_e, c, D, D)
    if ext.C_e.shape != (p, ext.n):
        raise ModelError(f"C_e must be ({p}, {ext.n}); got {ext.C_e.shape}")  # pragma: no cover
    return ext


def _extend_reference(model: LinearModel, order: tuple[int, ...], h: int) -> ExtendedSystem:
    """:func:`_extend` by sympy matrix algebra (T_y C, sp.diag, -A_f C_2): the reference the tests
    compare the fast path with."""
    p = model.p
    if sorted(order) != list(range(1, p + 1)):
        raise ModelError(f"order must be a permutation of 1..{p}; got {list(order)}")
    if not 0 <= h <= p:
        raise ModelError(f"h must be in 0..{p}; got {h}")
    T_y = permutation_matrix(order)
    Cy, cy = T_y * model.C, T_y * model.c
    C1, C2 = Cy[: p - h, :], Cy[p - h:, :]
    c1 = cy[: p - h, :]
    A_f = -sp.diag(*[filter_gain(j) for j in order[p - h:]]) if h else sp.zeros(0, 0)
    n0 = model.n0
    minus_Af = -A_f

    def blk(top_left, bottom_right):
        return _block_diag(top_left, bottom_right) if h else sp.Matrix(top_left)

    if h:  # [[A, 0], [-A_f C_2, A_f]]
        A_e = _assemble([[model.A, sp.zeros(n0, h)], [minus_Af * C2, A_f]])
    else:
        A_e = model.A
    B_e = blk(model.B, minus_Af)
    E_e = blk(model.E, minus_Af)
    F_e = blk(model.F, minus_Af)
    C_e = blk(C1, sp.eye(h))
    c = sp.Matrix.vstack(c1, sp.zeros(h, 1))
    D = sp.Matrix.vstack(sp.eye(p - h), sp.zeros(h, p - h))
    im = sp.ImmutableMatrix
    ext = ExtendedSystem(model, order, h, im(T_y), im(A_f), im(A_e), im(B_e), im(E_e), im(F_e),
                         im(C_e), im(c), im(D), im(D))
    if ext.C_e.shape != (p, ext.n):
        raise ModelError(f"C_e must be ({p}, {ext.n}); got {ext.C_e.shape}")  # pragma: no cover
    return ext
