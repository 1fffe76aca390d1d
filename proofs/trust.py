"""Which guarantees need a trusted initial condition, and the infinite-horizon form of `prop:err_bounds`.

Symbols (paper -> code): A11, A12, A21, E1, E2, F1, F2, D of eq. (SMO_system) for one T; e1 = x1_hat - x1;
G = -A21 (sI - A11)^-1 F1 - F2 at s = 0 (the final value of the EOI per unit constant attack, basis-invariant,
see :func:`eoi_final_value_G`); A_e, F_e, C_e the extended system of Sec. II-C; O = [A21; A21 A11; ...] the
observability matrix of (A11, A21).

Trust-dependent modes.  The SMO corrects only e2; e1 runs open loop, de1/dt = A11 e1 + A12 D zeta_1 - E1 eta
- F1 Delta (eq. (SMO_err_dyn)), and reaches the EOI only through A21 e1.  A mode of A11 that A21 sees (the
observable part of (A11, A21)) and that is not asymptotically stable never forgets an initial error: we call
it trust-dependent.  :func:`trust_modes` gives their eigenvalues and bases exactly.  Its steady EOI
signatures are A21 null(O A11) (the initial errors whose observed part stays constant).

Trust-relative attack directions.  An attack direction d whose steady signature G d lies in that span is
estimated only relative to a trusted initial condition (:func:`attack_trust`).  T-free:
:func:`ic_equivalent_attacks` gives the constant attacks that produce, for all t, exactly the output of a
change of the initial state (F_e d - A_e x0 unobservable, C_e x0 = 0): no observer can tell them from an
initial error, so every T that forgets initial errors (no trust-dependent mode) has them in ker G, and
rank G <= 1 + h - dim.  :func:`ramp_equivalent_noise` gives the constant noises on y1 that equal an initial
change plus a RAMP attack: where such a ramp reaches the EOI in steady state, bounded noise drives the EOI
without bound or an initial error does.

Infinite-horizon bound (:func:`infinite_horizon`).  For e1(0) = 0, per channel j,
sup_t |A21_j e1(t)| <= sum_k d_bar_k int_0^inf |A21_j e^{A11 s} b_k| ds,  b_k the columns of
B_d = [A12 D, -E1], d_bar = [zeta1_bar; eta_bar] (the L1 norm of the impulse response, the smallest bound
that holds for every admissible noise).  It is finite iff the minimal realisation of (A11, B_d, A21_j) is
Hurwitz (decided exactly).  The integral is bounded rigorously: on a grid s_k = k delta, with x_k = e^{A s_k} b,
f(s_k + tau) = c x_k + tau c A x_k + r(tau), |r(tau)| <= ||c|| (||A|| tau)^2 / 2 e^{||A|| tau} ||x_k|| (Taylor
remainder of the exponential series), so int |f| over the interval <= the exact integral of the linear part
+ ||c|| ||A||^2 e^{||A|| delta} ||x_k|| delta^3 / 6; beyond s_end a Lyapunov certificate P (exact rationals,
verified by Sylvester's criterion) gives |c e^{A s} b| <= ||c||_{P^-1} ||b||_P e^{-alpha s}.  Only the values
x_k are floating point (expm, relative error far below the safety factor :data:`FLOAT_SAFETY`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np
import sympy as sp
from sympy.polys.matrices import DomainMatrix

from platoon_smo.common import channels
from platoon_smo.common.errors import ModelError, SolverFailed
from platoon_smo.common.numbers import EXACT_SIG, rnd
from platoon_smo.common.portable import DPS, expm, max_real_root, mm, mv, to_float
from platoon_smo.designer.assumptions import controllable_subspace, is_hurwitz_poly, pair_poles, pinv, s
from platoon_smo.designer.model import parameter_values
from platoon_smo.designer.numeric import NumericDesign
from platoon_smo.designer.transform import Transformed

from .bounds import ThresholdConstants

__all__ = ["TrustModes", "trust_modes", "modes_of", "ICEquivalence", "ic_equivalent_attacks",
           "ramp_equivalent_noise", "eoi_final_value_G", "AttackTrust", "attack_trust", "LyapunovCertificate",
           "lyapunov_certificate", "ChannelBound", "l1_bound", "InfiniteHorizon", "infinite_horizon",
           "all_time_constants", "channel_status", "printed_poles_without_trust", "attack_names", "channel_names",
           "minimal_realisation", "blocks_at", "FLOAT_SAFETY", "GRID_STEPS", "TAIL_DECADES"]

#: relative safety factor on the floating-point part of the L1 bounds (expm values on the grid)
FLOAT_SAFETY = 1e-9
#: grid points of the L1 quadrature on [0, s_end]
GRID_STEPS = 20000
#: the grid ends where the certified tail e^{-alpha s} has fallen by this many decades
TAIL_DECADES = 10
#: ln 10, correctly rounded
_LN10 = 2.302585092994046


# --------------------------------------------------------------------------- exact linear algebra
def _dm(M) -> DomainMatrix:
    return DomainMatrix.from_Matrix(sp.Matrix(M)).to_field()


def _nullspace(M: sp.Matrix) -> sp.Matrix:
    """Columns spanning {x : M x = 0}, exact."""
    M = sp.Matrix(M)
    if M.cols == 0:
        return sp.zeros(0, 0)
    if M.rows == 0:
        return sp.eye(M.cols)
    ns = _dm(M).nullspace().to_Matrix()
    return ns.T if ns.rows else sp.zeros(M.cols, 0)


def _rank(M: sp.Matrix) -> int:
    M = sp.Matrix(M)
    return 0 if M.rows == 0 or M.cols == 0 else int(_dm(M).rank())


def _colspace(M: sp.Matrix) -> sp.Matrix:
    M = sp.Matrix(M)
    if M.rows == 0 or M.cols == 0 or _rank(M) == 0:
        return sp.zeros(M.rows, 0)
    return _dm(M).columnspace().to_Matrix()


def _rowbasis(M: sp.Matrix) -> sp.Matrix:
    """Rows spanning the row space of M (nonzero rows of its rref), exact."""
    M = sp.Matrix(M)
    if M.rows == 0 or M.cols == 0:
        return sp.zeros(0, M.cols)
    R, piv = _dm(M).rref()
    return R.to_Matrix()[: len(piv), :]


def _intersect(U: sp.Matrix, V: sp.Matrix) -> sp.Matrix:
    """Columns spanning col(U) ∩ col(V)."""
    if U.cols == 0 or V.cols == 0:
        return sp.zeros(U.rows, 0)
    ns = _nullspace(sp.Matrix.hstack(U, -V))
    return _colspace(U * ns[: U.cols, :]) if ns.cols else sp.zeros(U.rows, 0)


def _in_span(v: sp.Matrix, U: sp.Matrix) -> bool:
    if all(x == 0 for x in v):
        return True
    return U.cols > 0 and _rank(sp.Matrix.hstack(U, v)) == _rank(U)


def _cancel(M: sp.Matrix) -> sp.Matrix:
    return sp.Matrix(M).applyfunc(sp.cancel)


def _stable(p: sp.Expr) -> bool | None:
    """Re p < 0 for all positive symbols (True / False / None when it depends)."""
    r = sp.re(p)
    v = r.is_negative
    if v is None:
        v = sp.factor(sp.cancel(r)).is_negative
    return v


def _txt(e) -> str:
    return str(sp.factor(e)) if isinstance(e, sp.Expr) and e.free_symbols else str(e)


def _mtxt(M: sp.Matrix) -> list[list[str]]:
    return [[_txt(x) for x in M.row(i)] for i in range(M.rows)]


def _combo(coeffs, names) -> str:
    """'p_prev - p' from coefficients and names."""
    e = sum((sp.sympify(c) * sp.Symbol(n) for c, n in zip(coeffs, names)), sp.Integer(0))
    return str(sp.expand(e))


def _normalise_rows(M: sp.Matrix) -> sp.Matrix:
    """Each row divided by its first nonzero entry (a canonical scaling for bases of functionals)."""
    rows = []
    for i in range(M.rows):
        r = M.row(i)
        piv = next((x for x in r if x != 0), 1)
        rows.append(_cancel(r / piv))
    return sp.Matrix.vstack(*rows) if rows else M


def blocks_at(t: Transformed, vals: dict | None = None) -> dict[str, sp.Matrix]:
    """The exact blocks of eq. (SMO_system) for ``t`` (at ``vals`` when given, else symbolic), plus D."""
    out = {k: sp.Matrix(getattr(t, k)) for k in ("T", "A11", "A12", "A21", "A22", "E1", "E2", "F1", "F2")}
    out["D"] = sp.Matrix(t.ext.D)
    if vals:
        out = {k: v.xreplace(vals) for k, v in out.items()}
    return out


def attack_names(t: Transformed) -> list[str]:
    """Names of the components of Delta = [Delta u; Delta y2]: 'u_prev', then the y2 outputs."""
    outs = t.ext.model.outputs
    return ["u_prev"] + [outs[j - 1] for j in t.ext.y2]


def channel_names(t: Transformed) -> list[str]:
    """Names of the sliding channels y = [y1; z] (:func:`platoon_smo.common.channels.channel_names`)."""
    return channels.channel_names(t.ext.model.outputs, t.ext.y1, t.ext.y2)


# --------------------------------------------------------------------------- trust-dependent modes
@dataclass(frozen=True)
class TrustModes:
    """The modes of A11 that A21 sees, and which of them are not asymptotically stable (trust-dependent)."""

    observed: list  #: eigenvalues of A11 on the observable part of (A11, A21), with multiplicity (exact)
    trust_dependent: list  #: those with Re >= 0 (or undecided), with multiplicity
    undecided: list  #: poles whose sign depends on the parameters (symbolic case)
    left: sp.Matrix  #: (k, n-p) rows w: the mode coordinates w e1 (observable, left-invariant: w A11 = L w)
    right: sp.Matrix  #: (n-p, k) a basis of the trust-dependent generalised eigenvectors, modulo the unobservable
    unobservable: sp.Matrix  #: (n-p, r) basis of null(O): invisible to the EOI for every t
    steady_signatures: sp.Matrix  #: (p, q) basis of A21 null(O A11): constant EOI offsets of initial errors
    undriven_left: sp.Matrix  #: rows of ``left`` (combinations) that the healthy drive [A12 D, E1] never excites
    names: dict = field(default_factory=dict)  #: readable forms: "left" and "undriven" as combinations of x

    @property
    def trust_free(self) -> bool | None:
        """No trust-dependent mode (None when a sign is undecided)."""
        if self.undecided:
            return None
        return not self.trust_dependent

    def __repr__(self) -> str:
        return (f"TrustModes(trust_dependent={[str(x) for x in self.trust_dependent]}, "
                f"modes={self.names.get('left', [])}, undriven={self.names.get('undriven', [])})")

    def to_json(self) -> dict:
        """Exact expressions as strings."""
        return {"observed_eigenvalues": [_txt(x) for x in self.observed],
                "trust_dependent_eigenvalues": [_txt(x) for x in self.trust_dependent],
                "undecided": [_txt(x) for x in self.undecided], "trust_free": self.trust_free,
                "left_basis": _mtxt(self.left), "right_basis": _mtxt(self.right.T),
                "unobservable_basis": _mtxt(self.unobservable.T),
                "steady_signatures": _mtxt(self.steady_signatures.T),
                "undriven_left_basis": _mtxt(self.undriven_left), **self.names}


def _multiplicity(A: sp.Matrix, lam: sp.Expr) -> int:
    P = sp.Poly(sp.cancel(A.charpoly(s).as_expr()), s)
    q = sp.Poly(s - lam, s)
    m = 0
    while P.degree() > 0:
        Q, R = sp.div(P, q)
        if not R.is_zero and sp.cancel(R.as_expr()) != 0:
            break
        P, m = Q, m + 1
    return m


def trust_modes(t: Transformed, vals: dict | None = None) -> TrustModes:
    """Trust-dependent modes of (A11, A21) for one T, exact (at ``vals``, or symbolic when None).

    Parameters
    ----------
    t : Transformed
        The blocks of eq. (SMO_system) for one T.
    vals : dict, optional
        Exact parameter values (platoon_smo.designer.model.parameter_values); None keeps the symbols
        (signs are then decided for all positive parameters, else listed in ``undecided``).

    Examples
    --------
    The paper's chosen design 2134:3 (selection x1 = [p_prev, a_prev, p, v, a]): A21 sees two of the three
    zero eigenvalues of A11, the gap p_prev - p and v + a/10 (v once the a transient has died out).

    >>> from platoon_smo.designer.numeric import numeric_design
    >>> nd = numeric_design()
    >>> tm = trust_modes(nd.transformed, parameter_values(nd.model, nd.params))
    >>> [str(x) for x in tm.trust_dependent], tm.names["left"]
    (['0', '0'], ['-p + p_prev', 'a/10 + v'])
    """
    b = blocks_at(t, vals)
    n1 = b["A11"].rows
    return modes_of(b["A11"], b["A21"], sp.Matrix.hstack(b["A12"] * b["D"], b["E1"]), b["T"][:n1, :],
                    t.ext.state_names)


def modes_of(A11: sp.Matrix, A21: sp.Matrix, drive: sp.Matrix | None = None, T1: sp.Matrix | None = None,
             names=None) -> TrustModes:
    """:func:`trust_modes` for explicit matrices: de1/dt = A11 e1 + drive w, the EOI sees A21 e1.

    ``T1`` (rows of T for x1, default I) and ``names`` (of the coordinates T1 acts on, default e1_1, e1_2, ...)
    only name the modes.

    Examples
    --------
    A double integrator seen through its position: both zeros are trust-dependent (a Jordan block), the
    position is the only left eigenvector and the drive on the velocity reaches both:

    >>> tm = modes_of(sp.Matrix([[0, 1], [0, 0]]), sp.Matrix([[1, 0]]), sp.Matrix([[0], [1]]))
    >>> [str(x) for x in tm.trust_dependent], tm.names["left"], tm.names["undriven"]
    (['0', '0'], ['e1_1', 'e1_2'], [])
    """
    A11, A21 = sp.Matrix(A11), sp.Matrix(A21)
    n1 = A11.rows
    drive = sp.zeros(n1, 0) if drive is None else sp.Matrix(drive)
    T = sp.eye(n1) if T1 is None else sp.Matrix(T1)
    xnames = tuple(names) if names is not None else tuple(f"e1_{i + 1}" for i in range(T.cols))
    if n1 == 0:
        z = sp.zeros(0, 0)
        return TrustModes([], [], [], z, z, z, sp.zeros(A21.rows, 0), z, {"left": [], "undriven": []})
    obs = pair_poles(A11.T, A21.T)
    observed = list(obs.poles)
    flags = [(p, _stable(p)) for p in observed]
    dep = [p for p, f in flags if f is not True]
    und = [p for p, f in flags if f is None]
    Ob = _cancel(sp.Matrix.vstack(*[A21 * A11 ** k for k in range(n1)]))
    N = _nullspace(Ob)
    N = _normalise_rows(N.T).T if N.cols else N
    Rt = _colspace(Ob.T)  # observable functionals, as columns
    lefts, rights = [], []
    for lam in sorted(set(dep), key=sp.default_sort_key):
        m = _multiplicity(A11, lam)
        Mk = _cancel((A11 - lam * sp.eye(n1)) ** m)
        Vl = _nullspace(Mk.T)  # left generalised eigenvectors, as columns
        W = _intersect(Vl, Rt)
        lefts += [W[:, i].T for i in range(W.cols)]
        X = _nullspace(Mk)
        chosen = N
        for i in range(X.cols):
            if not _in_span(X[:, i], chosen):
                chosen = sp.Matrix.hstack(chosen, X[:, i])
                rights.append(X[:, i])
    left = _normalise_rows(sp.Matrix.vstack(*lefts)) if lefts else sp.zeros(0, n1)
    right = sp.Matrix.hstack(*rights) if rights else sp.zeros(n1, 0)
    sig = _colspace(_cancel(A21 * _nullspace(_cancel(Ob * A11)))) if n1 else sp.zeros(A21.rows, 0)
    # healthy drive of e1 (eq. (SMO_err_dyn)): which trust-dependent coordinates does it never reach?
    Q, _ = controllable_subspace(A11, drive) if drive.cols else (sp.zeros(n1, 0), [])
    if left.rows and Q.cols:
        coef = _nullspace((left * Q).T)  # u with (u left) Q = 0: the combinations the drive never reaches
        undriven = _normalise_rows(_cancel(coef.T * left)) if coef.cols else sp.zeros(0, n1)
    else:
        undriven = left
    T1 = T
    names = {"left": [_combo(list(_cancel(w * T1)), xnames) for w in (left.row(i) for i in range(left.rows))],
             "undriven": [_combo(list(_cancel(w * T1)), xnames) for w in (undriven.row(i)
                                                                          for i in range(undriven.rows))]}
    return TrustModes(observed, dep, und, left, right, N, sig, undriven, names)


# --------------------------------------------------------------------------- attacks and initial conditions
@dataclass(frozen=True)
class ICEquivalence:
    """Constant attacks indistinguishable, for all t, from a change of the initial state (T-free)."""

    basis: sp.Matrix  #: (1+h, k) directions d of Delta
    witnesses: sp.Matrix  #: (n, k) initial changes x0 (C_e x0 = 0, F_e d - A_e x0 unobservable)
    names: list  #: component names of Delta
    axes: dict  #: name -> bool: the unit attack on that component alone is IC-equivalent

    def __repr__(self) -> str:
        return f"ICEquivalence(dim={self.basis.cols}, axes={[k for k, v in self.axes.items() if v]})"

    def to_json(self) -> dict:
        """Exact basis and witnesses."""
        return {"dim": self.basis.cols, "basis": _mtxt(self.basis.T), "witnesses_x0": _mtxt(self.witnesses.T),
                "axes": self.axes, "names": self.names}


def _ext_at(ext, vals):
    at = (lambda M: sp.Matrix(M).xreplace(vals)) if vals else sp.Matrix
    return at(ext.A_e), at(ext.F_e), at(ext.C_e)


def _unobservable_e(A_e, C_e) -> sp.Matrix:
    Ob = _cancel(sp.Matrix.vstack(*[C_e * A_e ** k for k in range(A_e.rows)]))
    return _nullspace(Ob)


def ic_equivalent_attacks(t: Transformed, vals: dict | None = None) -> ICEquivalence:
    """The constant attacks d with y(Delta = d, x(0)) = y(0, x(0) + x0) for all t, for some x0 (T-free).

    For a constant d from t = 0 and an initial change x0, the output difference is
    C_e (sI - A_e)^-1 (F_e d / s - x0) = C_e (sI - A_e)^-1 (F_e d - A_e x0) / s - C_e x0 / s, identically
    zero iff C_e x0 = 0 and F_e d - A_e x0 lies in the unobservable subspace of (A_e, C_e).  Solved exactly.
    """
    ext = t.ext
    A_e, F_e, C_e = _ext_at(ext, vals)
    Nc = _nullspace(C_e)
    No = _unobservable_e(A_e, C_e)
    nd = F_e.cols
    M = sp.Matrix.hstack(F_e, -_cancel(A_e * Nc), *([-No] if No.cols else []))
    ns = _nullspace(M)
    D = _colspace(ns[:nd, :]) if ns.cols else sp.zeros(nd, 0)
    wit = []
    Ms = sp.Matrix.hstack(-_cancel(A_e * Nc), *([-No] if No.cols else []))
    for i in range(D.cols):  # the witness x0 of each basis vector, re-verified exactly
        a, free = Ms.gauss_jordan_solve(-F_e * D[:, i])
        a = a.subs({q: 0 for q in free})
        x0 = Nc * a[: Nc.cols, :]
        if any(x != 0 for x in _cancel(C_e * x0)) or not _in_span(_cancel(F_e * D[:, i] - A_e * x0), No):
            raise ModelError("IC-equivalent attack failed its exact re-verification")  # pragma: no cover
        wit.append(x0)
    names = attack_names(t)
    axes = {nm: _in_span(sp.eye(nd)[:, j], D) for j, nm in enumerate(names)}
    W = sp.Matrix.hstack(*wit) if wit else sp.zeros(A_e.rows, 0)
    return ICEquivalence(D, W, names, axes)


def ramp_equivalent_noise(t: Transformed, vals: dict | None = None) -> dict:
    """Constant noises c on y1 that equal, for all t, an initial change plus a ramp attack Delta(t) = r t (T-free).

    delta(t) = delta0 + delta1 t (+ an unobservable part) solves d delta/dt = A_e delta - F_e r t with
    C_e delta = D c iff A_e delta0 - delta1 and A_e delta1 - F_e r are unobservable, C_e delta0 = D c and
    C_e delta1 = 0.  Returns the exact solution space as pairs (c, r) and the witnesses (delta0, delta1).
    """
    ext = t.ext
    A_e, F_e, C_e = _ext_at(ext, vals)
    n, nd, ny1 = A_e.rows, F_e.cols, ext.p - ext.h
    D = sp.Matrix(ext.D)
    No = _unobservable_e(A_e, C_e)
    r_ = No.cols
    Z = lambda a, b: sp.zeros(a, b)  # noqa: E731
    # unknowns [delta0 (n), delta1 (n), r (nd), c (ny1), u0 (r_), u1 (r_)]
    rows = [sp.Matrix.hstack(A_e, -sp.eye(n), Z(n, nd), Z(n, ny1), -No, Z(n, r_)),
            sp.Matrix.hstack(Z(n, n), A_e, -F_e, Z(n, ny1), Z(n, r_), -No),
            sp.Matrix.hstack(C_e, Z(ext.p, n), Z(ext.p, nd), -D, Z(ext.p, 2 * r_)),
            sp.Matrix.hstack(Z(ext.p, n), C_e, Z(ext.p, nd), Z(ext.p, ny1), Z(ext.p, 2 * r_))]
    ns = _nullspace(sp.Matrix.vstack(*rows))
    cr = _colspace(ns[2 * n: 2 * n + nd + ny1, :]) if ns.cols else Z(nd + ny1, 0)
    pairs = [{"c": [_txt(x) for x in cr[nd:, i]], "r": [_txt(x) for x in cr[:nd, i]]} for i in range(cr.cols)]
    wit = [{"delta0": [_txt(x) for x in ns[:n, i]], "delta1": [_txt(x) for x in ns[n:2 * n, i]],
            "r": [_txt(x) for x in ns[2 * n:2 * n + nd, i]], "c": [_txt(x) for x in ns[2 * n + nd:2 * n + nd + ny1, i]]}
           for i in range(ns.cols) if any(x != 0 for x in ns[2 * n + nd:2 * n + nd + ny1, i])]
    return {"basis_r_c": cr, "pairs": pairs, "witnesses": wit, "state_names": list(ext.state_names),
            "attack_names": attack_names(t), "y1": [ext.model.outputs[j - 1] for j in ext.y1]}


def eoi_final_value_G(A11: sp.Matrix, A21: sp.Matrix, F1: sp.Matrix, F2: sp.Matrix) -> sp.Matrix | None:
    """G = -A21 (sI - A11)^-1 F1 - F2 at s = 0, or None when A21 (sI - A11)^-1 F1 has a pole at s = 0.

    Noiseless, in sliding, a constant attack Delta gives nu_fil -> -G Delta (erratum ``thm:attack_est/sign``).
    Equal to platoon_smo.proofs.rank.final_value_G where `ass:polesF` holds; defined also where
    a mode excited by F1 is not seen by A21 (which `ass:polesF` would exclude; erratum ``ass:polesE/observable``).

    Examples
    --------
    >>> eoi_final_value_G(sp.Matrix([[0, 0], [0, -1]]), sp.Matrix([[0, 1]]), sp.Matrix([[1], [1]]), sp.Matrix([[0]]))
    Matrix([[-1]])
    """
    A11, A21, F1, F2 = (sp.Matrix(X) for X in (A11, A21, F1, F2))
    if A11.rows == 0:
        return -F2
    X = DomainMatrix.from_Matrix(s * sp.eye(A11.rows) - A11).to_field().inv().to_Matrix()
    R = _cancel(A21 * X * F1)
    out = sp.zeros(*R.shape)
    for i in range(R.rows):
        for j in range(R.cols):
            num, den = sp.fraction(sp.cancel(R[i, j]))
            d0 = sp.cancel(den.subs(s, 0))
            if d0 == 0:
                return None
            out[i, j] = sp.cancel(num.subs(s, 0) / d0)
    return _cancel(-out - F2)


@dataclass(frozen=True)
class AttackTrust:
    """Which attack directions a T quantifies, and which only relative to a trusted initial condition."""

    G: sp.Matrix | None  #: (p, 1+h) EOI final value per unit constant attack (None: no final value)
    rank: int | None  #: rank G
    names: list  #: component names of Delta
    kernel: sp.Matrix  #: (1+h, k) constant attacks invisible in steady state
    trust_relative: sp.Matrix  #: (1+h, m) directions d with G d != 0 in the span of the steady IC signatures
    axes: dict  #: name -> {"visible", "quantifiable", "trust_relative", "estimate_moves_with_initial_error"}
    ic_equivalent: ICEquivalence  #: the T-free IC-equivalent constant attacks
    ic_equivalent_in_kernel_or_trust_span: bool  #: every IC-equivalent d has G d = 0 or G d in the trust span

    def __repr__(self) -> str:
        q = [k for k, v in self.axes.items() if v["quantifiable"]]
        tr = [k for k, v in self.axes.items() if v["trust_relative"]]
        return f"AttackTrust(rank={self.rank}, quantifiable={q}, trust_relative={tr})"

    def to_json(self) -> dict:
        """Exact matrices as strings."""
        return {"G": None if self.G is None else _mtxt(self.G), "rank_G": self.rank, "names": self.names,
                "kernel": _mtxt(self.kernel.T), "trust_relative_basis": _mtxt(self.trust_relative.T),
                "axes": self.axes, "ic_equivalent": self.ic_equivalent.to_json(),
                "ic_equivalent_in_kernel_or_trust_span": self.ic_equivalent_in_kernel_or_trust_span}


def attack_trust(t: Transformed, vals: dict | None = None, modes: TrustModes | None = None) -> AttackTrust:
    """Quantifiable and trust-relative attack directions of one T (exact).

    Per component j of Delta (the unit attack e_j alone): ``visible`` G e_j != 0; ``quantifiable``
    G^+ G e_j = e_j (the estimate -G^+ nu_fil recovers it); ``trust_relative`` G e_j != 0 lies in the span of
    the steady EOI offsets that initial errors in trust-dependent modes produce; ``estimate_moves_with_
    initial_error`` row j of G^+ [steady signatures] != 0.
    """
    b = blocks_at(t, vals)
    modes = modes or trust_modes(t, vals)
    names = attack_names(t)
    nd = b["F2"].cols
    G = eoi_final_value_G(b["A11"], b["A21"], b["F1"], b["F2"])
    ic = ic_equivalent_attacks(t, vals)
    S = modes.steady_signatures
    if G is None:
        axes = {nm: {"visible": None, "quantifiable": False, "trust_relative": None,
                     "estimate_moves_with_initial_error": None} for nm in names}
        return AttackTrust(None, None, names, sp.zeros(nd, 0), sp.zeros(nd, 0), axes, ic, False)
    Gp = pinv(G)
    rank = _rank(G)
    ker = _nullspace(G)
    pre = _nullspace(_cancel((sp.eye(G.rows) - S * pinv(S)) * G)) if S.cols else ker  # G d in span S
    tr = sp.zeros(nd, 0)
    for i in range(pre.cols):
        if not _in_span(pre[:, i], sp.Matrix.hstack(ker, tr)):
            tr = sp.Matrix.hstack(tr, pre[:, i])
    moves = _cancel(Gp * S) if S.cols else sp.zeros(nd, 0)
    axes = {}
    for j, nm in enumerate(names):
        e = sp.eye(nd)[:, j]
        g = _cancel(G * e)
        vis = any(x != 0 for x in g)
        axes[nm] = {"visible": vis, "quantifiable": _cancel(Gp * G * e) == e,
                    "trust_relative": bool(vis and S.cols and _in_span(g, S)),
                    "estimate_moves_with_initial_error": bool(moves.cols and any(x != 0 for x in moves.row(j)))}
    ok = all(_in_span(_cancel(G * ic.basis[:, i]), S) for i in range(ic.basis.cols))
    return AttackTrust(G, rank, names, ker, tr, axes, ic, ok)


def printed_poles_without_trust(t: Transformed, vals: dict | None = None) -> dict:
    """Can any T = T_K T_0 without trust-dependent modes satisfy the printed `ass:polesE` / `ass:polesF`?

    Such a T leaves only the unobservable modes of (A11, A21) off the open left half-plane (output injection
    cannot move them).  Where they are a simple eigenvalue 0 with right eigenvector w (one unobservable
    direction, as in the CACC model), A11 - K A21 has a left eigenvector l at 0 with l w != 0, and the pair
    (A11 - K A21, E1 - K E2) keeps the pole 0 unless l E1 = kappa E2 with kappa = l K.  So the printed
    assumption can hold only if  l A11 = kappa A21,  l E1 = kappa E2  (resp. l F1 = kappa F2)  has a
    solution with l w != 0.  Solved exactly for (l, kappa).
    """
    b = blocks_at(t, vals)
    A11, A21 = b["A11"], b["A21"]
    n1 = A11.rows
    modes = trust_modes(t, vals)
    N = modes.unobservable
    out = {"unobservable_dim": N.cols, "unobservable_basis": _mtxt(N.T),
           "unobservable_eigenvalues": None, "applies": False}
    if N.cols != 1:
        out["note"] = "the argument needs exactly one unobservable direction"
        return out
    w = N[:, 0]
    lam = _cancel((A11 * w))
    if any(x != 0 for x in lam):
        out["note"] = "the unobservable direction is not an eigenvector at 0"
        return out
    out["applies"], out["unobservable_eigenvalues"] = True, ["0"]
    for name, X1, X2 in (("ass:polesE", b["E1"], b["E2"]), ("ass:polesF", b["F1"], b["F2"])):
        M = sp.Matrix.vstack(sp.Matrix.hstack(A11, X1), sp.Matrix.hstack(-A21, -X2))  # [l, kappa] M = 0
        ns = _nullspace(M.T)  # columns [l; kappa]
        lw = [sp.cancel((ns[:n1, i].T * w)[0, 0]) for i in range(ns.cols)]
        out[name] = {"solutions_l_kappa": _mtxt(ns.T), "l_w": [_txt(x) for x in lw],
                     "some_T_without_trust_satisfies_it": any(x != 0 for x in lw)}
    return out


# --------------------------------------------------------------------------- Lyapunov certificate, L1 bounds
def _rat(x: float, den: int = 10 ** 12) -> sp.Rational:
    return sp.Rational(Fraction(float(x)).limit_denominator(den))


def _leading_minors_positive(M: sp.Matrix) -> bool:
    """Sylvester's criterion (exact): every leading principal minor of the symmetric M is > 0."""
    return all(M[:k, :k].det() > 0 for k in range(1, M.rows + 1))


@dataclass(frozen=True)
class LyapunovCertificate:
    """P = P^T > 0 with A^T P + P A + 2 alpha P < 0 (exact rationals): ||e^{A t} x||_P <= e^{-alpha t} ||x||_P."""

    A: sp.Matrix
    P: sp.Matrix
    alpha: sp.Rational

    def verify(self) -> bool:
        """Exact check by Sylvester's criterion on P and on -(A^T P + P A + 2 alpha P)."""
        if self.P != self.P.T:
            return False
        Q = -(self.A.T * self.P + self.P * self.A + 2 * self.alpha * self.P)
        return _leading_minors_positive(self.P) and _leading_minors_positive(Q)

    def __repr__(self) -> str:
        return f"LyapunovCertificate(dim={self.A.rows}, alpha={self.alpha})"


def lyapunov_certificate(A: sp.Matrix, alpha: float | None = None, fraction: float = 0.5) -> LyapunovCertificate:
    """A verified certificate for a Hurwitz rational A; alpha defaults to ``fraction`` of its stability margin.

    Raises
    ------
    SolverFailed
        If A is not Hurwitz or the rounded P fails the exact check.
    """
    A = sp.Matrix(A)
    if A.rows == 0:
        return LyapunovCertificate(A, sp.zeros(0, 0), sp.Integer(1))
    # the margin from the roots of the characteristic polynomial (DPS digits) and P from the Lyapunov equation
    # solved exactly: the certificate is the same on every CPU
    margin = -max_real_root(A.charpoly())
    if not margin > 0:
        raise SolverFailed(f"A is not Hurwitz: max Re eig = {-margin:.6g}")
    a = _rat(fraction * margin if alpha is None else alpha, 10 ** 4)
    if not 0 < a < margin:
        raise SolverFailed(f"alpha = {a} must be in (0, {margin:.6g})")
    Pn = to_float(_lyapunov_exact(A + a * sp.eye(A.rows)))
    scale = float(np.max(np.abs(Pn)))
    P = sp.Matrix(A.rows, A.rows, lambda i, j: _rat(Pn[i, j] / scale) * _rat(scale, 10 ** 6))
    P = (P + P.T) / 2
    cert = LyapunovCertificate(A, P, a)
    if not cert.verify():
        raise SolverFailed(f"Lyapunov certificate failed its exact check (alpha = {a})")  # pragma: no cover
    return cert


def _lyapunov_exact(A: sp.Matrix) -> sp.Matrix:
    """The symmetric P with A^T P + P A = -I, exactly (A Hurwitz and rational: a unique rational solution)."""
    m = A.rows
    # vec(A^T P + P A) = (I (x) A^T + A^T (x) I) vec(P), column-major vec
    K = sp.kronecker_product(sp.eye(m), A.T) + sp.kronecker_product(A.T, sp.eye(m))
    rhs = -sp.eye(m).reshape(m * m, 1)
    vecP = DomainMatrix.from_Matrix(K).to_field().lu_solve(DomainMatrix.from_Matrix(rhs).to_field()).to_Matrix()
    P = sp.Matrix(m, m, lambda i, j: vecP[j * m + i])
    return (P + P.T) / 2


def _qform_sqrt(v: sp.Matrix, M: sp.Matrix) -> float:
    """sqrt(v^T M v) as a float rounded up."""
    q = (v.T * M * v)[0, 0]
    return math.sqrt(float(q)) * (1 + 1e-12) if q > 0 else 0.0


@dataclass(frozen=True)
class ChannelBound:
    """sup_t |c e1(t)| <= bound for e1(0) = 0 and every admissible drive (the L1 norm of the impulse response)."""

    finite: bool | None  #: poles of the minimal realisation of (A, B, c) all in C^-
    bound: float  #: upper bound (inf when not finite)
    poles: list  #: exact poles of the minimal realisation
    dim: int  #: its dimension
    per_input: list  #: the bound per drive component (before multiplying by d_bar)
    certificate: LyapunovCertificate | None = None
    grid: dict = field(default_factory=dict)  #: s_end, steps, head, lipschitz slack, tail

    def __repr__(self) -> str:
        return f"ChannelBound(finite={self.finite}, bound={self.bound:.6g}, poles={[str(p) for p in self.poles]})"

    def to_json(self) -> dict:
        """Plain JSON (inf as the string 'inf')."""
        return {"finite": self.finite, "bound": _j(self.bound), "poles": [_txt(p) for p in self.poles],
                "dim": self.dim, "per_input_L1": [_j(x) for x in self.per_input],
                "certificate": None if self.certificate is None else {
                    "alpha": str(self.certificate.alpha), "P": _mtxt(self.certificate.P),
                    "verified_exactly": self.certificate.verify()},
                "grid": {k: _j(v) for k, v in self.grid.items()}}


def _j(x):
    """A grid value for JSON: integers kept, +-inf as text, others by :func:`platoon_smo.common.numbers.rnd`."""
    if isinstance(x, (int, np.integer)):
        return int(x)
    x = float(x)
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return rnd(x, EXACT_SIG)


def minimal_realisation(A: sp.Matrix, B: sp.Matrix, c: sp.Matrix) -> tuple[sp.Matrix, sp.Matrix, sp.Matrix]:
    """(Am, Bm, cm) with c (sI - A)^-1 B = cm (sI - Am)^-1 Bm, controllable and observable, exact."""
    Q, _ = controllable_subspace(A, B)
    if Q.cols == 0:
        return sp.zeros(0, 0), sp.zeros(0, B.cols), sp.zeros(c.rows, 0)
    Qp = (Q.T * Q).inv() * Q.T
    Ac, Bc, cc = _cancel(Qp * A * Q), _cancel(Qp * B), _cancel(c * Q)
    Ob = _cancel(sp.Matrix.vstack(*[cc * Ac ** k for k in range(Ac.rows)]))
    R = _rowbasis(Ob)
    if R.rows == 0:
        return sp.zeros(0, 0), sp.zeros(0, B.cols), sp.zeros(c.rows, 0)
    Rp = R.T * (R * R.T).inv()
    Am, Bm, cm = _cancel(R * Ac * Rp), _cancel(R * Bc), _cancel(cc * Rp)
    if _cancel(R * Ac - Am * R) != sp.zeros(*R.shape) or _cancel(cc - cm * R) != sp.zeros(*cc.shape):
        raise ModelError("minimal realisation failed its exact check")  # pragma: no cover
    return Am, Bm, cm


def _grid_states(A: np.ndarray, B: np.ndarray, delta: float, steps: int, block: int = 256) -> np.ndarray:
    """x_k = e^{A k delta} B for k < steps, by blocks of powers of e^{A delta} (vectorised)."""
    Phi = expm(A * delta)
    pw = np.empty((block,) + A.shape)
    pw[0] = np.eye(A.shape[0])
    for j in range(1, block):
        pw[j] = mm(Phi, pw[j - 1])
    jump = mm(Phi, pw[-1])
    out = np.empty((steps,) + B.shape)
    X = B.copy()
    for k0 in range(0, steps, block):
        n = min(block, steps - k0)
        out[k0:k0 + n] = mm(pw[:n], X)
        X = mm(jump, X)
    return out


def _float_minimal(A: sp.Matrix, B: sp.Matrix, c: sp.Matrix, dim: int):
    """The minimal realisation in orthonormal float coordinates (for the grid; c e^{A s} B is basis-free).

    Its state space is W = C ∩ N^perp (C the controllable subspace, N its unobservable part, A-invariant), found
    exactly; an exact Gram-Schmidt basis of W is rounded once and A, B, c are compressed onto it with IEEE
    operations in a fixed order, so the floats are the same on every CPU.
    """
    Q, _ = controllable_subspace(A, B)
    Ob = sp.Matrix.vstack(*[c * A ** k * Q for k in range(Q.cols)])
    Nq = Ob.nullspace()  # unobservable part, in the coordinates of Q
    Wq = (sp.Matrix.hstack(*[Q * v for v in Nq]).T * Q).nullspace() if Nq else [sp.eye(Q.cols)[:, k]
                                                                              for k in range(Q.cols)]
    if len(Wq) != dim:  # pragma: no cover - minimal_realisation found the same dimension
        raise ModelError(f"minimal realisation: dimension {len(Wq)} against {dim}")
    W = to_float(sp.Matrix.hstack(*sp.GramSchmidt([Q * v for v in Wq], orthonormal=True)))
    Af, Bf, cf = (to_float(sp.Matrix(M)) for M in (A, B, c))
    return mm(mm(W.T, Af), W), mm(W.T, Bf), mm(cf, W).reshape(-1)


def _norm2_up(M: np.ndarray) -> float:
    """The 2-norm of a float matrix, rounded up: sqrt of the largest root of the exact characteristic polynomial of
    M^T M (M's doubles taken as Rationals), DPS digits (no LAPACK: the same on every CPU)."""
    if M.size == 0:
        return 0.0
    Mr = sp.Matrix(M.shape[0], M.shape[1], lambda i, j: sp.Rational(float(M[i, j])))
    top = max_real_root((Mr.T * Mr).charpoly())  # a double within half an ulp: one ulp more, and the sqrt's
    return math.nextafter(math.nextafter(math.sqrt(max(top, 0.0)), math.inf), math.inf)


def _exp(x: float) -> float:
    """e^x correctly rounded (DPS digits): the libm's exp may differ in its last bit by CPU."""
    import mpmath

    with mpmath.workdps(DPS):
        return float(mpmath.exp(mpmath.mpf(x)))


def l1_bound(A: sp.Matrix, B: sp.Matrix, c: sp.Matrix, d_bar, steps: int = GRID_STEPS) -> ChannelBound:
    """Upper bound on sup_t |c x(t)|, dx/dt = A x + B w, x(0) = 0, |w_k| <= d_bar_k (exact rational A, B, c).

    sum_k d_bar_k int_0^inf |c e^{A s} b_k| ds, rigorously bounded (module docstring); inf when the minimal
    realisation of (A, B, c) has a pole off the open left half-plane (then some admissible constant w makes
    |c x(t)| grow without bound, so no finite bound exists).
    """
    A, B, c = sp.Matrix(A), sp.Matrix(B), sp.Matrix(c)
    d_bar = [float(x) for x in d_bar]
    Am, Bm, cm = minimal_realisation(A, B, c)
    if Am.rows == 0:
        return ChannelBound(True, 0.0, [], 0, [0.0] * B.cols)
    cp = sp.factor(Am.charpoly(s).as_expr())
    verdict, _ = is_hurwitz_poly(cp)
    poles = sorted(sp.Poly(cp, s).all_roots() if not cp.free_symbols - {s} else sp.roots(cp, s, multiple=True),
                   key=sp.default_sort_key)
    if verdict is not True:
        return ChannelBound(verdict, math.inf, poles, Am.rows, [math.inf] * B.cols)
    cert = lyapunov_certificate(Am)
    a = float(cert.alpha)
    kap_c = _qform_sqrt(cm.T, cert.P.inv())  # ||c||_{P^-1}
    bP = [_qform_sqrt(Bm[:, k], cert.P) for k in range(Bm.cols)]
    s_end = TAIL_DECADES * _LN10 / a
    delta = s_end / steps
    An, Bn, cn = _float_minimal(A, B, c, Am.rows)
    cAn = (cn[:, None] * An).sum(axis=0)
    nA, nc = _norm2_up(An), float(np.sqrt((cn * cn).sum()))
    Xs = _grid_states(An, Bn, delta, steps)  # (steps, m, ncols): x_k = e^{A s_k} B
    a0, a1 = (cn[None, :, None] * Xs).sum(axis=1), (cAn[None, :, None] * Xs).sum(axis=1)
    xn = np.sqrt((Xs * Xs).sum(axis=1))
    # on [s_k, s_k + delta]: c e^{A tau} x_k = a0 + a1 tau + r(tau),
    # |r| <= ||c|| (||A|| tau)^2 / 2 e^{||A|| tau} ||x_k||
    b_ = a0 + a1 * delta
    same = a0 * b_ >= 0
    with np.errstate(divide="ignore", invalid="ignore"):
        lin = np.where(same, delta * np.abs(a0 + b_) / 2, (a0 ** 2 + b_ ** 2) / (2 * np.abs(a1)))
    head = lin.sum(axis=0)
    slack = (nc * nA ** 2 * _exp(nA * delta) * delta ** 3 / 6) * xn.sum(axis=0)
    tail = np.array([kap_c * bk * _exp(-a * s_end) / a for bk in bP])
    per = (head + slack + tail) * (1 + FLOAT_SAFETY) + FLOAT_SAFETY * np.array([kap_c * bk / a for bk in bP])
    d_bar = np.asarray(d_bar, dtype=float)
    bound = float((per * d_bar).sum())  # a fixed order of additions (np.dot may use BLAS)
    grid = {"s_end": s_end, "steps": steps, "delta": delta, "head": float((head * d_bar).sum()),
            "taylor_remainder": float((slack * d_bar).sum()), "tail": float((tail * d_bar).sum()),
            "norm_A": nA, "kappa_c": kap_c}
    return ChannelBound(True, bound, poles, Am.rows, [float(x) for x in per], cert, grid)


# --------------------------------------------------------------------------- the infinite-horizon prop:err_bounds
def _exact_vec(x) -> list[sp.Rational]:
    return [sp.Rational(repr(float(v))) for v in np.asarray(x, dtype=float).reshape(-1)]


@dataclass(frozen=True)
class InfiniteHorizon:
    """The all-time healthy bounds of `prop:err_bounds` (e1(0) = 0) for one numeric design."""

    channels: list  #: names of y = [y1; z]
    A21e1: list  #: ChannelBound per channel: sup_t |(A21 e1)_j|
    e1: list  #: ChannelBound per x1 coordinate: sup_t |e1_i| (inf on modes the drive integrates)
    ic_decays: list  #: per channel: the free response A21_j e^{A11 t} e1(0) -> 0 for every e1(0) (exact)
    ic_poles: list  #: per channel: poles of the observable part of (A11, A21_j)

    def bound(self) -> np.ndarray:
        """(p,) sup_t |A21 e1| per channel (inf where no finite bound exists)."""
        return np.array([b.bound for b in self.A21e1])

    def e1_tilde(self) -> np.ndarray:
        """(n-p,) sup_t |e1_i| per coordinate."""
        return np.array([b.bound for b in self.e1])

    def __repr__(self) -> str:
        return (f"InfiniteHorizon({dict(zip(self.channels, [f'{b.bound:.4g}' for b in self.A21e1]))}, "
                f"ic_decays={dict(zip(self.channels, self.ic_decays))})")

    def to_json(self) -> dict:
        """Plain JSON."""
        return {"channels": self.channels, "A21_e1": {c: b.to_json() for c, b in zip(self.channels, self.A21e1)},
                "e1_tilde": [_j(b.bound) for b in self.e1],
                "ic_decays": dict(zip(self.channels, self.ic_decays)),
                "ic_poles": {c: [_txt(p) for p in ps] for c, ps in zip(self.channels, self.ic_poles)},
                "method": "L1 norm of the impulse response of the minimal realisation of (A11, [A12 D, -E1], A21_j); "
                          "rigorous grid quadrature with an exact Lyapunov certificate for the tail "
                          "(platoon_smo.proofs.trust)"}


def _drive(nd: NumericDesign, b: dict) -> tuple[sp.Matrix, list]:
    Bd = sp.Matrix.hstack(b["A12"] * b["D"], -b["E1"])
    d_bar = _exact_vec(nd.zeta1_bar) + _exact_vec(nd.eta_bar)
    return Bd, d_bar


def infinite_horizon(nd: NumericDesign, steps: int = GRID_STEPS) -> InfiniteHorizon:
    """Infinite-horizon healthy bounds of `prop:err_bounds` for e1(0) = 0, per channel and per x1 coordinate.

    Examples
    --------
    >>> from platoon_smo.designer.numeric import numeric_design
    >>> ih = infinite_horizon(numeric_design())          # the paper's T: the gap integrates rel_speed noise
    >>> [c for c, b in zip(ih.channels, ih.A21e1) if not b.finite]
    ['z_gap']
    """
    vals = parameter_values(nd.model, nd.params)
    b = blocks_at(nd.transformed, vals)
    Bd, d_bar = _drive(nd, b)
    A11, A21 = b["A11"], b["A21"]
    names = channel_names(nd.transformed)
    ch = [l1_bound(A11, Bd, A21[j, :], d_bar, steps) for j in range(A21.rows)]
    e1 = [l1_bound(A11, Bd, sp.eye(A11.rows)[i, :], d_bar, steps) for i in range(A11.rows)]
    ic = [pair_poles(A11.T, A21[j, :].T) for j in range(A21.rows)]
    return InfiniteHorizon(names, ch, e1, [p.verdict is True for p in ic], [list(p.poles) for p in ic])


def all_time_constants(nd: NumericDesign, ih: InfiniteHorizon | None = None) -> ThresholdConstants:
    """The constants of `thm:threshold` valid for all time (horizon = inf), from :func:`infinite_horizon`.

    As platoon_smo.proofs.bounds.threshold_constants, with |A21| e1_tilde replaced by the per-channel bound
    on |A21 e1| (sharper, and finite where e1 has an unbounded part that A21 does not see).  A channel with
    e2dot_under <= 0 (or an infinite bound) has no all-time sliding guarantee: its threshold is rho.
    """
    ih = ih or infinite_horizon(nd)
    a21 = ih.bound()
    e2_bar0 = mv(nd.D, nd.zeta1_bar)
    A22ms = nd.A22 - nd.A22s
    w = (a21 + mv(np.abs(nd.A22s), e2_bar0) + mv(np.abs(mm(A22ms, nd.D)), nd.zeta1_bar) + mv(np.abs(nd.E2), nd.eta_bar))
    e2dot_bar = nd.rho + w
    e2dot_under = nd.rho - w
    with np.errstate(invalid="ignore", divide="ignore"):
        t_bar = np.where(np.isfinite(e2dot_bar), 2 * e2_bar0 / e2dot_bar, 0.0)
        t_bar_max = np.where(e2_bar0 == 0, 0.0, np.where(e2dot_under > 0, 2 * e2_bar0 / np.where(
            e2dot_under > 0, e2dot_under, 1.0), np.inf))

    def cond(attack: bool) -> dict:
        rhs = a21 + mv(np.abs(mm(nd.A22, nd.D)), nd.zeta1_bar) + mv(np.abs(nd.E2), nd.eta_bar)
        if attack:
            rhs = rhs + mv(np.abs(nd.F2), nd.Delta_bar)
        margin = nd.rho - rhs
        return {"holds": bool(np.all(margin > 0)), "margin": [_j(m) for m in margin], "rhs": [_j(r) for r in rhs],
                "attack_included": attack}

    from .bounds import ERRATA_IDS, _is_metzler

    return ThresholdConstants(
        rho=nd.rho.copy(), A_nu=np.diag(nd.A_nu).copy(), e2_bar0=e2_bar0, e2dot_bar=e2dot_bar,
        e2dot_under=e2dot_under, t_bar=t_bar, e1_tilde=ih.e1_tilde(), horizon=math.inf,
        rho_condition=cond(True), errata=ERRATA_IDS, rho_condition_healthy=cond(False), w=w,
        sliding_guaranteed=e2dot_under > 0, metzler=_is_metzler(nd.A11), t_bar_max=t_bar_max)


def channel_status(ih: InfiniteHorizon, tc: ThresholdConstants) -> dict[str, str]:
    """Per channel: 'all time' (finite, sliding margin, initial errors decay), 'all time from a trusted start'
    (finite and a margin, but an initial error in a trust-dependent mode never decays on it), 'vacuous'
    (finite but no sliding margin: threshold = rho), 'finite horizon only' (no finite bound exists)."""
    out = {}
    for j, c in enumerate(ih.channels):
        b = ih.A21e1[j]
        if not b.finite:
            out[c] = "finite horizon only"
        elif not tc.e2dot_under[j] > 0:
            out[c] = "vacuous"
        elif ih.ic_decays[j]:
            out[c] = "all time"
        else:
            out[c] = "all time from a trusted start"
    return out
