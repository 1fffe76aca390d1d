"""Independent sympy derivations behind the verdicts (not transcriptions of the paper).

Symbols: e1, e2 (observer errors), e_y, nu, nu_eq (equivalent output injection), Delta, Delta_y1,
eta, A11 .. F2 of eq. (SMO_system), A22^s (``A22s``) and A22^{-s} = A22 - A22^s of eq. (SMO),
A_nu of eq. (EOI), G = A21 X F1 - F2 with X the final-value operator of (A11, .).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import sympy as sp
from sympy import QQ
from sympy.polys.matrices import DomainMatrix

from platoon_smo.common.errors import AssumptionViolated
from platoon_smo.designer.assumptions import pinv
from platoon_smo.designer.transform import Transformed

__all__ = ["error_symbols", "equivalent_injection", "lyapunov_rate", "final_value_operator",
           "attack_estimate_chain", "threshold_recursion", "stealthy_second_derivative",
           "simulate_error_system", "reachability_rate", "s"]

s = sp.Symbol("s")


def error_symbols(t: Transformed) -> dict:
    """Column vectors of plain symbols for e1, Delta, eta, Delta_y1 and its derivatives, and A22^s."""
    n1, p, h = t.n1, t.ext.p, t.ext.h
    vec = lambda name, k: sp.Matrix(sp.symbols(f"{name}1:{k + 1}")) if k else sp.zeros(0, 1)  # noqa: E731
    sig = sp.symbols(f"sigma1:{p + 1}", positive=True)
    return {"e1": vec("e1_", n1), "Delta": vec("Delta_", 1 + h), "eta": vec("eta_", 1 + h),
            "dy1": vec("Dy1_", p - h), "ddy1": vec("dDy1_", p - h), "dddy1": vec("ddDy1_", p - h),
            "ey": vec("ey_", p), "A22s": -sp.diag(*sig)}


def _blocks(t: Transformed):
    return (sp.Matrix(t.A11), sp.Matrix(t.A12), sp.Matrix(t.A21), sp.Matrix(t.A22), sp.Matrix(t.E1),
            sp.Matrix(t.E2), sp.Matrix(t.F1), sp.Matrix(t.F2), sp.Matrix(t.ext.H))


def equivalent_injection(t: Transformed) -> dict:
    """nu_eq from eq. (SMO_err_dyn) in ideal sliding (e_y = 0, de_y/dt = 0), noiseless.

    e_y = e2 - H Delta_y1 = 0 gives e2 = H Delta_y1 and de2/dt = H dDelta_y1/dt; solving the e2 row of
    eq. (SMO_err_dyn) for nu.  Returns the derived nu_eq, the printed one of `lem:attack_est`
    (-A21 e1 - F2 Delta + H dDelta_y1 - A22 H Delta_y1, eta term without sign), and their difference.
    """
    A11, A12, A21, A22, E1, E2, F1, F2, H = _blocks(t)
    v = error_symbols(t)
    A22s = v["A22s"]
    A22ms = A22 - A22s
    e1, D, eta, y1, dy1 = v["e1"], v["Delta"], v["eta"], v["dy1"], v["ddy1"]
    e2 = H * y1
    de2 = H * dy1
    nu = sp.Matrix(sp.symbols(f"nu1:{t.ext.p + 1}"))
    rhs = A21 * e1 + A22s * e2 - E2 * eta + A22ms * H * y1 - F2 * D + nu
    sol = sp.solve(list(de2 - rhs), list(nu), dict=True)[0]
    nu_eq = nu.subs(sol).applyfunc(sp.expand)
    printed = (-A21 * e1 - F2 * D + H * dy1 - A22 * H * y1).applyfunc(sp.expand)
    corrected = (-A21 * e1 + F2 * D + H * dy1 - A22 * H * y1 + E2 * eta).applyfunc(sp.expand)
    diff_printed = (nu_eq - E2 * eta - printed).applyfunc(sp.expand)
    return {"nu_eq": nu_eq, "printed": printed, "corrected": corrected,
            "derived_minus_printed": diff_printed,
            "matches_corrected": (nu_eq - corrected).applyfunc(sp.expand) == sp.zeros(t.ext.p, 1),
            "independent_of_A22s": not (nu_eq.free_symbols & set().union(*[x.free_symbols for x in A22s]))}


def lyapunov_rate(t: Transformed) -> dict:
    """de_y/dt from eq. (SMO_err_dyn) with e2 = e_y + H Delta_y1 (noiseless), against the proof of `lem:attack_est`.

    The proof prints de_y/dt = A21 e1 + A22^s e_y - E2 eta - F2 Delta - H dDelta_y1 + A22 H Delta_y1 + nu.
    """
    A11, A12, A21, A22, E1, E2, F1, F2, H = _blocks(t)
    v = error_symbols(t)
    A22s = v["A22s"]
    e1, D, eta, y1, dy1, ey = v["e1"], v["Delta"], v["eta"], v["dy1"], v["ddy1"], v["ey"]
    nu = sp.Matrix(sp.symbols(f"nu1:{t.ext.p + 1}"))
    e2 = ey + H * y1
    de2 = A21 * e1 + A22s * e2 - E2 * eta + (A22 - A22s) * H * y1 - F2 * D + nu
    dey = (de2 - H * dy1).applyfunc(sp.expand)
    proof = (A21 * e1 + A22s * ey - E2 * eta - F2 * D - H * dy1 + A22 * H * y1 + nu).applyfunc(sp.expand)
    return {"de_y": dey, "proof_line": proof, "agree": (dey - proof).applyfunc(sp.expand) == sp.zeros(t.ext.p, 1)}


def final_value_operator(A: sp.Matrix, B: sp.Matrix) -> sp.Matrix:
    """L = lim_{s->0} (sI - A)^{-1} B, so that for constant w and x(0) = 0, dx/dt = A x + B w -> L w.

    Exists when every pole of the pair (A, B) is in C^- (final value theorem).  For Hurwitz A,
    L = -A^{-1} B.

    Raises
    ------
    AssumptionViolated
        If (sI - A)^{-1} B keeps a pole at s = 0.

    Examples
    --------
    >>> final_value_operator(sp.Matrix([[-2]]), sp.Matrix([[1]]))
    Matrix([[1/2]])
    """
    A, B = sp.Matrix(A), sp.Matrix(B)
    m = A.rows
    if m == 0:
        return sp.zeros(0, B.cols)
    return sp.Matrix(_final_value_cached(sp.ImmutableMatrix(A), sp.ImmutableMatrix(B)))


@lru_cache(maxsize=4096)
def _final_value_cached(A: sp.ImmutableMatrix, B: sp.ImmutableMatrix) -> sp.ImmutableMatrix:
    """:func:`final_value_operator` by content (the claims ask for the same pairs again and again)."""
    if not (A.free_symbols or B.free_symbols):
        L = _final_value_numeric(A, B)
        if L is not None:
            return L
    return sp.ImmutableMatrix(_final_value_symbolic(A, B))


def _final_value_numeric(A: sp.ImmutableMatrix, B: sp.ImmutableMatrix) -> sp.ImmutableMatrix | None:
    """The final-value operator of rational A, B over QQ(s): (sI - A)^-1 B entry by entry, each a reduced
    fraction n(s)/d(s), valued n(0)/d(0).  None when an entry has a pole at 0 (the symbolic path then
    raises with its message)."""
    K = QQ.frac_field(s)
    m = A.rows
    M = DomainMatrix([[K.from_sympy((s if i == j else 0) - A[i, j]) for j in range(m)] for i in range(m)],
                     (m, m), K)
    dB = DomainMatrix([[K.from_sympy(B[i, j]) for j in range(B.cols)] for i in range(B.rows)], B.shape, K)
    R = M.inv() * dB
    ring = K.field.ring
    out = sp.zeros(m, B.cols)
    for i, row in R.to_sdm().items():
        for j, v in row.items():
            n0, d0 = v.numer.evaluate(ring.gens[0], 0), v.denom.evaluate(ring.gens[0], 0)
            if not d0:
                return None
            out[i, j] = QQ.to_sympy(QQ.convert(n0) / QQ.convert(d0))
    return sp.ImmutableMatrix(out)


def _final_value_symbolic(A: sp.Matrix, B: sp.Matrix) -> sp.Matrix:
    m = A.rows
    X = DomainMatrix.from_Matrix(s * sp.eye(m) - A).to_field().inv().to_Matrix()
    R = (X * B).applyfunc(sp.cancel)
    out = sp.zeros(m, B.cols)
    for i in range(m):
        for j in range(B.cols):
            num, den = sp.fraction(sp.cancel(R[i, j]))
            if sp.cancel(den.subs(s, 0)) == 0:
                raise AssumptionViolated(f"(sI - A)^-1 B has a pole at s = 0 in entry ({i}, {j}): {R[i, j]}")
            out[i, j] = sp.cancel(num.subs(s, 0) / den.subs(s, 0))
    return out


def attack_estimate_chain(t: Transformed) -> dict:
    """Final values under constant Delta, eta (noiseless, Delta_y1 = 0, e1(0) = 0) and the estimate's sign.

    de1/dt = A11 e1 - E1 eta - F1 Delta  ->  e1(inf) = -L_F Delta - L_E eta,  L_B = lim (sI - A11)^{-1} B;
    nu_fil(inf) = nu_eq = -A21 e1(inf) + F2 Delta + E2 eta = -G Delta + (E2 + A21 L_E) eta
    with G = -A21 L_F - F2  (= A21 A11^{-1} F1 - F2 when A11 is invertible).
    Printed: e1 -> -A11^+ (F1 Delta + ...), nu_fil -> +(A21 A11^+ F1 - F2) Delta, Delta_hat = G^+ nu_fil.
    """
    A11, A12, A21, A22, E1, E2, F1, F2, H = _blocks(t)
    LF = final_value_operator(A11, F1)
    LE = final_value_operator(A11, E1)
    G = (-A21 * LF - F2).applyfunc(sp.cancel)
    Gp = (A21 * pinv(A11) * F1 - F2).applyfunc(sp.cancel) if A11.rows else -F2
    e1_fv_F = (-LF).applyfunc(sp.cancel)  # coefficient of Delta in e1(inf)
    e1_printed_F = (-pinv(A11) * F1).applyfunc(sp.cancel) if A11.rows else sp.zeros(0, F1.cols)
    eta_gain = (E2 + A21 * LE).applyfunc(sp.cancel)
    return {"L_F": LF, "G": G, "G_printed": Gp, "G_equals_printed": (G - Gp).applyfunc(sp.cancel) == sp.zeros(*G.shape),
            "e1_coeff": e1_fv_F, "e1_coeff_printed": e1_printed_F,
            "e1_sign_flipped": (e1_fv_F + e1_printed_F).applyfunc(sp.cancel) == sp.zeros(*e1_fv_F.shape),
            "nu_coeff": (-G).applyfunc(sp.cancel), "eta_gain": eta_gain}


def threshold_recursion() -> dict:
    """Response of eq. (EOI) (scalar channel, A_nu = a < 0) to nu = +rho for t+ then -rho for t-, and reverse.

    Returns both closed forms and which one the printed nu_bar_fil0 of `thm:threshold` equals.
    """
    a = sp.Symbol("a", negative=True)
    tp, tm, rho, n0 = sp.symbols("t_p t_m rho nu0", positive=True)

    def step(nu0, c, T):  # exact solution of dn/dt = a (n - c) over T
        return sp.exp(a * T) * nu0 + (1 - sp.exp(a * T)) * c

    plus_then_minus = sp.expand(step(step(n0, rho, tp), -rho, tm))
    minus_then_plus = sp.expand(step(step(n0, -rho, tm), rho, tp))
    printed = sp.expand(sp.exp(a * (tp + tm)) * n0 + (1 - 2 * sp.exp(a * tp) + sp.exp(a * (tp + tm))) * rho)
    ode_check = sp.simplify(sp.diff(step(n0, rho, tp), tp) - a * (step(n0, rho, tp) - rho)) == 0
    return {"plus_then_minus": plus_then_minus, "minus_then_plus": minus_then_plus, "printed": printed,
            "printed_is_minus_then_plus": sp.simplify(printed - minus_then_plus) == 0,
            "printed_is_plus_then_minus": sp.simplify(printed - plus_then_minus) == 0,
            "ode_check": ode_check}


def stealthy_second_derivative(t: Transformed) -> dict:
    """The proof of `thm:undetectable`: from dx2 = -H Delta_y1 (dx = x(Delta) - x(0)), differentiate twice.

    d/dt: A21 dx1 + A22 dx2 + F2 Delta = -H dDy1  =>  A21 dx1 = -H dDy1 + A22 H Dy1 - F2 Delta.
    d/dt again with d(dx1)/dt = A11 dx1 + A12 dx2 + F1 Delta gives A21 A11 dx1 = rhs; compared with
    the printed  -H ddDy1 + A22 H dDy1 + A21 A12 H Dy1 - F2 dDelta - A21 F1 Delta.
    """
    A11, A12, A21, A22, E1, E2, F1, F2, H = _blocks(t)
    v = error_symbols(t)
    n1, q = t.n1, 1 + t.ext.h
    dx1 = sp.Matrix(sp.symbols(f"dx1_1:{n1 + 1}"))
    D = v["Delta"]
    dD = sp.Matrix(sp.symbols(f"dDelta_1:{q + 1}"))
    y1, dy1, ddy1 = v["dy1"], v["ddy1"], v["dddy1"]
    dx2 = -H * y1
    # first derivative identity gives A21 dx1 in terms of the signals; differentiate it
    first_lhs = A21 * dx1
    first_rhs = -H * dy1 + A22 * H * y1 - F2 * D
    ddx1 = A11 * dx1 + A12 * dx2 + F1 * D
    second_lhs = A21 * ddx1  # d/dt of first_lhs
    second_rhs = -H * ddy1 + A22 * H * dy1 - F2 * dD  # d/dt of first_rhs
    derived = (second_rhs - (A21 * A12 * dx2 + A21 * F1 * D)).applyfunc(sp.expand)  # = A21 A11 dx1
    printed = (-H * ddy1 + A22 * H * dy1 + A21 * A12 * H * y1 - F2 * dD - A21 * F1 * D).applyfunc(sp.expand)
    consistent = (second_lhs - A21 * A12 * dx2 - A21 * F1 * D - A21 * A11 * dx1).applyfunc(sp.expand) == \
        sp.zeros(t.ext.p, 1)
    return {"derived": derived, "printed": printed, "first": (first_lhs, first_rhs), "lhs_identity": consistent,
            "agree": (derived - printed).applyfunc(sp.expand) == sp.zeros(t.ext.p, 1)}


def simulate_error_system(nd, Delta: np.ndarray, t_end: float = 8.0, dt: float = 1e-4,
                          Delta_y1: float = 0.0) -> dict:
    """Euler simulation of eq. (SMO_err_dyn) + eq. (EOI), noiseless, eta = 0, constant Delta, e(0) = 0.

    A numeric corroboration of the sign chain (tolerances are stated by the caller).
    """
    A11, A21, F1, F2 = nd.A11, nd.A21, nd.F1, nd.F2
    A12, A22s, A22ms, H = nd.A12, nd.A22s, nd.A22 - nd.A22s, nd.H
    rho, Anu = nd.rho, np.diag(nd.A_nu)
    dy1 = np.full(H.shape[1], Delta_y1)
    n1, p = A11.shape[0], A21.shape[0]
    e = np.zeros(n1 + p)  # e = [e1; e2]: e1 and e2 are views, so that elementwise steps run once on both
    e1, e2 = e[:n1], e[n1:]
    nf = np.zeros(p)
    steps = int(round(t_end / dt))
    # loop-invariant terms computed once, and every step written into preallocated arrays: the same
    # floating-point operations, in the same order for every element, as
    #   ey = e2 - H dy1;  nu = -rho sgn(ey);  de1 = A11 e1 + A12 H dy1 - F1 Delta;
    #   de2 = A21 e1 + A22s e2 + A22ms H dy1 - F2 Delta + nu;  nf += dt Anu (nf - nu);  e += dt de
    # (an elementwise operation on [x1; x2] is the same operation on x1 and on x2: bit-identical)
    Hdy1 = H @ dy1
    plus = np.concatenate([A12 @ Hdy1, A22ms @ Hdy1])  # [A12 H dy1; A22ms H dy1]
    minus = np.concatenate([F1 @ Delta, F2 @ Delta])  # [F1 Delta; F2 Delta]
    neg_rho, dtAnu = -rho, dt * Anu
    de = np.empty_like(e)
    de1, de2 = de[:n1], de[n1:]
    ey, nu, tmp, dnf = (np.empty_like(x) for x in (e2, e2, e2, nf))
    for _ in range(steps):
        np.subtract(e2, Hdy1, out=ey)
        np.multiply(neg_rho, np.sign(ey, out=nu), out=nu)
        np.matmul(A11, e1, out=de1)
        np.matmul(A21, e1, out=de2)
        de2 += np.matmul(A22s, e2, out=tmp)
        de += plus
        de -= minus
        de2 += nu
        np.subtract(nf, nu, out=dnf)
        np.multiply(dtAnu, dnf, out=dnf)
        nf += dnf
        de *= dt
        e += de
    e1, e2 = e1.copy(), e2.copy()
    return {"e1": e1, "e2": e2, "nu_fil": nf, "t_end": t_end, "dt": dt}


def reachability_rate(t: Transformed) -> dict:
    """de_y/dt with noise: e_y = e2 - D zeta_1 - H Delta_y1 (eq. (SMO_err_dyn)), e2 eliminated.

    Shows the terms the rho condition must dominate: A21 e1, A22 D zeta_1, A22 H Delta_y1, E2 eta,
    F2 Delta, H dDelta_y1/dt and D dzeta_1/dt.
    """
    A11, A12, A21, A22, E1, E2, F1, F2, H = _blocks(t)
    v = error_symbols(t)
    A22s, D = v["A22s"], sp.Matrix(t.ext.D)
    r = t.ext.p - t.ext.h
    z = sp.Matrix(sp.symbols(f"zeta1:{r + 1}")) if r else sp.zeros(0, 1)
    dz = sp.Matrix(sp.symbols(f"dzeta1:{r + 1}")) if r else sp.zeros(0, 1)
    e1, Dl, eta, y1, dy1, ey = v["e1"], v["Delta"], v["eta"], v["dy1"], v["ddy1"], v["ey"]
    nu = sp.Matrix(sp.symbols(f"nu1:{t.ext.p + 1}"))
    e2 = ey + D * z + H * y1
    de2 = A21 * e1 + A22s * e2 - E2 * eta + (A22 - A22s) * (D * z + H * y1) - F2 * Dl + nu
    dey = (de2 - D * dz - H * dy1).applyfunc(sp.expand)
    expected = (A21 * e1 + A22s * ey + A22 * D * z + A22 * H * y1 - E2 * eta - F2 * Dl - D * dz - H * dy1
                + nu).applyfunc(sp.expand)
    return {"de_y": dey, "agree": (dey - expected).applyfunc(sp.expand) == sp.zeros(t.ext.p, 1),
            "has_dzeta": bool(dey.free_symbols & set(dz))}
