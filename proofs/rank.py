"""Exact rank decisions behind `ass:rank` and `lem:equivalent`, shared by the claims and codegen.

Symbols: A11, A21, F1, F2 of eq. (SMO_system); G = A21 A11^+ F1 - F2 as printed in `ass:rank`
(:func:`G_matrix`) and the basis-invariant final-value form G = -A21 L_F - F2 with
L_F = lim_{s->0} (sI - A11)^-1 F1 (:func:`final_value_G`, erratum ``ass:rank/basis``); the T-free
bounds :func:`rank_bound` and :func:`transfer_rank` (normal rank of C_e (sI - A_e)^-1 F_e).
Ranks of rational-function matrices are generic: they hold off the degenerate set of the parameters.
"""

from __future__ import annotations

import sympy as sp
from platoon_smo.common.errors import AssumptionViolated
from platoon_smo.designer.assumptions import generic_rank, pair_poles, pinv
from platoon_smo.designer.extended import ExtendedSystem
from platoon_smo.proofs.derive import final_value_operator
from platoon_smo.proofs.derive import s as _s

__all__ = ["exact_rank", "G_matrix", "rank_bound", "final_value_G", "transfer_rank", "common_kernel"]


def exact_rank(M: sp.Matrix) -> int:
    """Exact rank over the field of the entries (rationals or rational functions).

    The designer's :func:`~platoon_smo.designer.assumptions.generic_rank` (memoised conversions).
    """
    return generic_rank(sp.Matrix(M))


def G_matrix(A11: sp.Matrix, A21: sp.Matrix, F1: sp.Matrix, F2: sp.Matrix) -> sp.Matrix:
    """G = A21 A11^+ F1 - F2 of `ass:rank` (exact Moore-Penrose pseudo-inverse; -F2 when x1 is empty)."""
    A11, A21, F1, F2 = (sp.Matrix(X) for X in (A11, A21, F1, F2))
    if A11.rows == 0:
        return -F2
    return (A21 * pinv(A11) * F1 - F2).applyfunc(sp.cancel)


def rank_bound(A_e: sp.Matrix, F_e: sp.Matrix, C_e: sp.Matrix) -> tuple[int, sp.Matrix]:
    """r_bar = rank [C_e F_e, C_e A_e N], N a basis of null(C_e): rank G <= r_bar for every admissible T.

    Examples
    --------
    Double integrator, position measured, attack on the force (textbook):

    >>> r, W = rank_bound(sp.Matrix([[0, 1], [0, 0]]), sp.Matrix([0, 1]), sp.Matrix([[1, 0]]))
    >>> r
    1
    """
    A_e, F_e, C_e = (sp.Matrix(X) for X in (A_e, F_e, C_e))
    ns = C_e.nullspace()
    N = sp.Matrix.hstack(*ns) if ns else sp.zeros(C_e.cols, 0)
    W = sp.Matrix.hstack(C_e * F_e, (C_e * A_e * N).applyfunc(sp.cancel))
    return exact_rank(W), W


def final_value_G(A11: sp.Matrix, A21: sp.Matrix, F1: sp.Matrix, F2: sp.Matrix) -> sp.Matrix | None:
    """G = -A21 L_F - F2, L_F = lim_{s->0} (sI - A11)^-1 F1 (thm:attack_est's G); None unless ass:polesF holds.

    Invariant under x1 -> M x1 (A11 -> M A11 M^-1, A21 -> A21 M^-1, F1 -> M F1); -F2 when x1 is empty.

    Examples
    --------
    Double integrator, x1 = vel, position measured (A11 = 0: no final value), and with K = 1 (A11 = -1):

    >>> final_value_G(sp.Matrix([[0]]), sp.Matrix([[1]]), sp.Matrix([[1]]), sp.Matrix([[0]])) is None
    True
    >>> final_value_G(sp.Matrix([[-1]]), sp.Matrix([[1]]), sp.Matrix([[1]]), sp.Matrix([[0]]))
    Matrix([[-1]])
    """
    A11, A21, F1, F2 = (sp.Matrix(X) for X in (A11, A21, F1, F2))
    if A11.rows == 0:
        return -F2
    # erratum ass:rank/basis: the printed A21 A11^+ F1 - F2 depends on the basis of x1 (A11 singular)
    if pair_poles(A11, F1).verdict is not True:
        return None
    try:
        L = final_value_operator(A11, F1)
    except AssumptionViolated:  # pragma: no cover - excluded by ass:polesF
        return None
    return (-A21 * L - F2).applyfunc(sp.cancel)


def transfer_rank(A_e: sp.Matrix, F_e: sp.Matrix, C_e: sp.Matrix) -> int:
    """r_P = normal rank of C_e (sI - A_e)^-1 F_e = rank [[sI - A_e, F_e], [C_e, 0]] - n (Rosenbrock), exact.

    T-free upper bound of the rank of the final-value G for every T (module docstring).

    Examples
    --------
    Double integrator, position measured, force attacked: 1/s^2 has rank 1; two copies of the same
    attack column give rank 1, not 2:

    >>> A, C = sp.Matrix([[0, 1], [0, 0]]), sp.Matrix([[1, 0]])
    >>> transfer_rank(A, sp.Matrix([0, 1]), C), transfer_rank(A, sp.Matrix([[0, 0], [1, 1]]), sp.eye(2))
    (1, 1)
    """
    A_e, F_e, C_e = (sp.Matrix(X) for X in (A_e, F_e, C_e))
    n = A_e.rows
    R = sp.Matrix.vstack(sp.Matrix.hstack(_s * sp.eye(n) - A_e, F_e),
                         sp.Matrix.hstack(C_e, sp.zeros(C_e.rows, F_e.cols)))
    return exact_rank(R) - n


def common_kernel(ext: ExtendedSystem) -> sp.Matrix:
    """A basis of null([A_e; C_e]): unobservable modes at s = 0, eigenvectors of A11 at 0 for every T.

    v with A_e v = 0, C_e v = 0 is v = T^-1 [w; 0] for every admissible T, and then A11 w = 0, A21 w = 0.
    """
    M = sp.Matrix.vstack(sp.Matrix(ext.A_e), sp.Matrix(ext.C_e))
    ns = M.nullspace()
    return sp.Matrix.hstack(*ns) if ns else sp.zeros(ext.n, 0)
