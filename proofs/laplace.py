"""Exact Laplace-domain machinery of the proofs layer: resolvent, inverse transform, final values.

Symbols: s the Laplace variable, t >= 0 time; (sI - A)^-1 the resolvent of a state matrix A.  Used by the
stealthy-attack derivation (:mod:`platoon_smo.proofs.stealthy`, `thm:undetectable`), `lem:undetectable` and
the free-response limit of `thm:attack_est`.  Everything is exact over the rational functions in s
(sympy's DomainMatrix); nothing here is numerical.
"""

from __future__ import annotations

from math import factorial

import sympy as sp
from sympy.polys.matrices import DomainMatrix

from platoon_smo.common.errors import AssumptionViolated
from platoon_smo.designer.assumptions import is_hurwitz_poly, s

__all__ = ["s", "t", "resolvent", "inverse_laplace", "free_output_limit"]

#: time, t >= 0
t = sp.Symbol("t", nonnegative=True)


def resolvent(A: sp.Matrix) -> sp.Matrix:
    """(sI - A)^{-1}, exactly over the rational functions in s.

    Examples
    --------
    >>> resolvent(sp.Matrix([[0, 1], [0, 0]]))
    Matrix([
    [1/s, s**(-2)],
    [  0,     1/s]])
    """
    A = sp.Matrix(A)
    return DomainMatrix.from_Matrix(s * sp.eye(A.rows) - A).to_field().inv().to_Matrix()


def inverse_laplace(F: sp.Expr) -> sp.Expr:
    """Exact inverse Laplace transform of a strictly proper rational F(s) (residues at every pole).

    f(t) = sum_poles a of mult m: 1/(m-1)! d^(m-1)/ds^(m-1) [(s - a)^m F(s) e^{s t}] at s = a.

    Raises
    ------
    ValueError
        If F is not rational in s or not strictly proper (its inverse would contain impulses).

    Examples
    --------
    >>> inverse_laplace(1 / (s * (s + 1)))
    1 - exp(-t)
    """
    F = sp.cancel(sp.sympify(F))
    if F == 0:
        return sp.Integer(0)
    num_, den = sp.fraction(F)
    if not (num_.is_polynomial(s) and den.is_polynomial(s)):
        raise ValueError(f"F(s) must be rational in s; got {F}")
    P, Q = sp.Poly(num_, s), sp.Poly(den, s)
    if P.degree() >= Q.degree():
        raise ValueError(f"F(s) must be strictly proper (no impulses); got degree {P.degree()} >= {Q.degree()}")
    poles = sp.roots(Q)
    if sum(poles.values()) != Q.degree():
        raise ValueError(f"could not find every pole of {den} exactly")
    out = sp.Integer(0)
    for a, m in poles.items():
        g = sp.cancel(F * (s - a) ** m)
        for j in range(m):
            dj = sp.diff(g, s, j).subs(s, a)
            out += sp.binomial(m - 1, j) * dj * t ** (m - 1 - j) * sp.exp(a * t) / factorial(m - 1)
    return sp.expand(out)


def free_output_limit(A21: sp.Matrix, A11: sp.Matrix) -> sp.Matrix:
    """W_y = lim_{t->oo} A21 e^{A11 t} = lim_{s->0} s A21 (sI - A11)^{-1} (final value theorem).

    Raises
    ------
    AssumptionViolated
        If some entry of s A21 (sI - A11)^{-1} has a pole outside C^- (the limit does not exist).

    Examples
    --------
    >>> free_output_limit(sp.Matrix([[1, 0]]), sp.Matrix([[0, 0], [0, -1]]))   # integrator keeps e(0)
    Matrix([[1, 0]])
    """
    A11, A21 = sp.Matrix(A11), sp.Matrix(A21)
    if A11.rows == 0:
        return sp.zeros(A21.rows, 0)
    R = (s * A21 * resolvent(A11)).applyfunc(sp.cancel)
    out = sp.zeros(*R.shape)
    for i in range(R.rows):
        for j in range(R.cols):
            n_, d_ = sp.fraction(sp.cancel(R[i, j]))
            ok, cond = is_hurwitz_poly(d_)
            if ok is not True:
                raise AssumptionViolated(f"s A21 (sI - A11)^-1 entry ({i}, {j}) = {R[i, j]} has poles outside C^- "
                                         f"(Hurwitz verdict {ok}, conditions {cond})")
            out[i, j] = sp.cancel(n_.subs(s, 0) / d_.subs(s, 0))
    return out
