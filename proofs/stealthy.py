"""Stealthy attacks (`def:stealthy`, `lem:undetectable`, `thm:undetectable`) for every design, derived.

Symbols (paper -> code): Delta = [Delta u; Delta y2] (``Delta``), Delta y1 (``Delta_y1``), H, F_e, A_e,
C_e, tau_hat = r_tau tau_{i-1} (``tau_hat``), tau_{i-1} (``tau_prev``).

Derivation.  Let dx = x(Delta) - x(0) be the difference of the extended state between the attacked
world and the imitated healthy one (same known input u, same noise, same initial state).  It obeys
d(dx)/dt = A_e dx + F_e Delta, dx(0) = 0, and output invariance (`def:stealthy`, written on eq.
(SMO_system) as x2(Delta) - x2(0) = -H Delta_y1) is C_e dx = -H Delta_y1.  In the Laplace domain::

    G(s) Delta(s) = -H Delta_Y1(s),        G(s) = C_e (sI - A_e)^{-1} F_e   (p x (1+h))

Gauss-Jordan elimination of [G | -H] over the rational functions in s gives every stealthy attack:
Delta(s) = M(s) Delta_Y1(s) + N(s) Phi(s) with Phi free (``kernel``, empty when rank G = 1 + h),
provided the compatibility conditions C(s) Delta_Y1(s) = 0 hold (``compat``: e.g. Delta y1 on the
v or a channel must vanish).  Because the filter is invertible, dz = 0 and this forces
Delta y~ = -C dx~ on *every* channel of y~: the attacked data are those of the imitated world.

Which model the attacker uses.  The physical car i-1 has time constant tau_{i-1}; the observer's
model has tau_hat and the mismatch eta~ = (r_tau - 1)(u_{i-1} - a_{i-1}), which depends on the
TRUE u_{i-1} and so differs between the two worlds.  Data that equal the imitated world's (what
stealthiness means for car i) therefore need the true model: ``variant="true"`` (default) replaces
tau_hat by tau_{i-1} in A_e and F_e.  ``variant="nominal"`` keeps tau_hat, as statement 3 of
`thm:undetectable` prints it; it is stealthy only for the nominal model with eta held fixed.

For the chosen design (y1 = rel_speed = v_{i-1} - v_i, y2 = [gap, v_i, a_i]) the result is
(erratum ``thm:undetectable/delta2_sign``: the paper prints dDelta_(2)/dt = -Delta y1; erratum
``eq:car_model`` for the sign of Delta_(1) in our output convention)::

    Delta u       = tau Delta_y1'' + Delta_y1'     (tau = tau_{i-1} true, or tau_hat for "nominal")
    Delta y~(gap) = int_0^t Delta_y1               (dDelta_(2)/dt = +Delta y1)
    Delta y~(v)   = Delta y~(a) = 0
    with Delta_y1(0) = Delta_y1'(0) = 0            (else the data jump at t = 0)
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import sympy as sp
from scipy.integrate import cumulative_trapezoid
from scipy.signal import lsim
from sympy.polys.matrices import DomainMatrix

from platoon_smo.common.errors import ModelError, ParameterError, SignalError
from platoon_smo.designer.extended import ExtendedSystem, extend
from platoon_smo.designer.model import SYM, LinearModel, model_for, parameter_values
from platoon_smo.designer.numeric import CHOSEN
from platoon_smo.designer.params import Params, load_params

__all__ = ["StealthyClass", "stealthy_class", "stealthy_attack", "VARIANTS", "s"]

s = sp.Symbol("s")

#: "true": the attacker knows tau_{i-1} (physically stealthy); "nominal": tau_hat as printed.
VARIANTS = ("true", "nominal")


@dataclass(frozen=True)
class StealthyClass:
    """Every stealthy attack of one design: Delta(s) = M(s) Delta_Y1(s) + N(s) Phi(s), C(s) Delta_Y1 = 0."""

    ext: ExtendedSystem
    variant: str
    G: sp.ImmutableMatrix  #: (p, 1+h) transfer C_e (sI - A_e)^{-1} F_e from Delta to the output
    M: sp.ImmutableMatrix  #: (1+h, p-h) particular generator from Delta_Y1
    kernel: sp.ImmutableMatrix  #: (1+h, k) attacks with Delta_y1 = 0 and no effect on y (k = 1+h - rank G)
    compat: sp.ImmutableMatrix  #: (c, p-h) rows: compat * Delta_Y1(s) = 0 is required

    @property
    def rank(self) -> int:
        """rank G(s) (generic)."""
        return self.G.cols - self.kernel.cols

    def to_json(self) -> dict:
        """Exact expressions as strings (deterministic)."""
        e = self.ext
        names = ["Delta_u"] + [f"Delta_y~({j}):{e.model.outputs[j - 1]}" for j in e.y2]
        return {"order": list(e.order), "h": e.h, "variant": self.variant,
                "Delta": names, "Delta_y1": [f"Delta_y~({j}):{e.model.outputs[j - 1]}" for j in e.y1],
                "M": [[str(_factor(x)) for x in self.M.row(i)] for i in range(self.M.rows)],
                "kernel": [[str(_factor(x)) for x in self.kernel.row(i)] for i in range(self.kernel.rows)],
                "compat": [[str(_factor(x)) for x in self.compat.row(i)] for i in range(self.compat.rows)],
                "rank_G": self.rank}


def _model_for(ext: ExtendedSystem, variant: str) -> tuple[sp.Matrix, sp.Matrix]:
    if variant not in VARIANTS:
        raise ParameterError(f"variant must be one of {VARIANTS}; got {variant!r}")
    A, F = sp.Matrix(ext.A_e), sp.Matrix(ext.F_e)
    if variant == "true":
        A, F = A.subs(SYM.r_tau, 1), F.subs(SYM.r_tau, 1)
    return A, F


_FACTORED: dict = {}


def _factor(e: sp.Expr) -> sp.Expr:
    """sp.factor, memoised by expression (the designs share most entries of G and of its rref)."""
    out = _FACTORED.get(e)
    if out is None:
        out = _FACTORED[e] = sp.factor(e)
    return out


@lru_cache(maxsize=None)
def _class_cached(ext: ExtendedSystem, variant: str) -> StealthyClass:
    A, F = _model_for(ext, variant)
    n, p, h = ext.n, ext.p, ext.h
    dX = DomainMatrix.from_Matrix(s * sp.eye(n) - A).to_field().inv()
    # G = C_e (sI - A)^-1 F over the field of (sI - A)^-1, each entry factored (canonical form)
    dC, dF = (DomainMatrix.from_Matrix(sp.Matrix(M)).convert_to(dX.domain) for M in (ext.C_e, F))
    G = (dC * dX * dF).to_Matrix().applyfunc(_factor)
    q, r = G.cols, p - h
    aug = sp.Matrix.hstack(G, -sp.Matrix(ext.H)) if r else G
    R, piv = DomainMatrix.from_Matrix(aug).to_field().rref()
    R = R.to_Matrix().applyfunc(_factor)
    piv = [c for c in piv if c < q]
    free = [c for c in range(q) if c not in piv]
    M = sp.zeros(q, r)
    N = sp.zeros(q, len(free))
    compat_rows = []
    for i in range(R.rows):
        lead = next((c for c in range(R.cols) if R[i, c] != 0), None)
        if lead is None:
            continue
        if lead >= q:  # a row without Delta: a condition on Delta_Y1 alone
            compat_rows.append(R[i, q:])
            continue
        M[lead, :] = R[i, q:] if r else sp.zeros(1, 0)
        for k, c in enumerate(free):
            N[lead, k] = -R[i, c]
    for k, c in enumerate(free):
        N[c, k] = 1
    compat = sp.Matrix.vstack(*compat_rows) if compat_rows else sp.zeros(0, r)
    im = sp.ImmutableMatrix
    return StealthyClass(ext, variant, im(G), im(M.applyfunc(_factor)), im(N.applyfunc(_factor)),
                         im(compat.applyfunc(_factor)))


def stealthy_class(ext: ExtendedSystem, variant: str = "true") -> StealthyClass:
    """Derive the generator of all stealthy attacks of a design (see the module docstring).

    Parameters
    ----------
    ext : ExtendedSystem
        The design (T_y, h) (`ssec:extended_sys`).
    variant : "true" or "nominal"
        Model the attacker uses for car i-1: tau_{i-1} (default) or tau_hat (as printed).
    """
    return _class_cached(ext, variant)


def _split(expr: sp.Expr) -> tuple[list[float], sp.Expr, sp.Expr]:
    """expr(s) = sum_k c_k s^k + num(s)/den(s) (strictly proper part)."""
    num, den = sp.fraction(sp.cancel(sp.together(expr)))
    q, rem = sp.div(sp.Poly(num, s), sp.Poly(den, s))
    coeffs = [float(c) for c in reversed(q.all_coeffs())] if not q.is_zero else []
    return coeffs, rem.as_expr(), den


def _as_2d(name: str, a, rows: int, N: int | None) -> np.ndarray:
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 1:
        arr = arr.reshape(1, -1)
    if arr.ndim != 2 or arr.shape[0] != rows or (N is not None and arr.shape[1] != N):
        want = f"({rows}, {N})" if N is not None else f"({rows}, N)"
        raise SignalError(f"{name} must have shape {want} (or (N,) for one channel); got {np.shape(a)}")
    if not np.all(np.isfinite(arr)):
        raise SignalError(f"{name} must be finite; found {int(np.sum(~np.isfinite(arr)))} non-finite values")
    return arr


def stealthy_attack(t, Delta_y1, dDelta_y1, ddDelta_y1, order=CHOSEN[0], h: int = CHOSEN[1],
                    params: Params | None = None, model: LinearModel | None = None, variant: str = "true",
                    int_Delta_y1=None, ic_atol: float = 1e-9,
                    compat_rtol: float = 1e-6) -> dict:
    """The stealthy attack (`thm:undetectable`, corrected) generated by a given Delta y1 trajectory.

    Parameters
    ----------
    t : (N,) array, s, strictly increasing, t[0] = 0 is the instant the attack may start.
    Delta_y1 : (N,) or (p-h, N) array
        Injection on the channels y1 of the design, in the order of T_y (chosen design: rel_speed, m/s).
    dDelta_y1, ddDelta_y1 : same shape
        Its first and second time derivatives (exact, as the attacker designs them).
    order, h : the design; default the chosen one of Sec. V.
    params : Params (default Table 1): tau_{i-1}, r_tau, filter gains.
    model : LinearModel (default the one ``params`` names, with its optional ``sensors`` choice: model_for).
    variant : "true" (default: tau_{i-1}, physically stealthy) or "nominal" (tau_hat, as printed).
    int_Delta_y1 : optional array of int_0^t Delta_y1; when given it is used for every 1/s factor
        (exact); otherwise the cumulative trapezoid rule on ``t`` is used.
    ic_atol : tolerance of the initial-condition check: Delta_y1 and its derivatives below the
        order that the generator differentiates must vanish at t[0] (dx(0) = 0).
    compat_rtol : tolerance (relative to max(1, max |Delta_y1|)) of the compatibility conditions.

    Returns
    -------
    dict
        ``"Delta_u"`` (N,) m/s^2 injection on the received u_{i-1};
        ``"Delta_y"`` (p, N) injection on every channel of y~, in y~ order
        ([gap, rel_speed, v, a] for cacc2); ``"Delta"`` (1+h, N) in the design's order
        [Delta u; Delta y2]; ``"tau_used"`` ("tau_prev" or "tau_hat") and ``"tau"`` its value;
        ``"formulas"`` the generator M(s) entries as strings; ``"compat"``; ``"variant"``.

    Raises
    ------
    SignalError
        Non-finite or misshaped arrays, t not increasing, inconsistent initial conditions,
        a compatibility condition violated, or a derivative of order > 2 needed.
    AssumptionViolated / ModelError
        Bad design.

    Notes
    -----
    The attacked data equal those of the imitated world (car i-1 applying the received
    u_{i-1,a} = u_{i-1} + Delta u, no attack), which is what `def:stealthy` asks.  Errata
    ``thm:undetectable/delta2_sign`` and ``thm:undetectable/tau`` apply.
    """
    params = params or load_params()
    model = model or model_for(params)
    ext = extend(model, order, h)
    p, r = ext.p, ext.p - ext.h
    if r == 0:
        raise ModelError("design has no y1 (h = p): stealthy attacks are the kernel, not driven by Delta_y1")
    t = np.asarray(t, dtype=float).reshape(-1)
    N = t.size
    if N < 2 or not np.all(np.isfinite(t)) or not np.all(np.diff(t) > 0):
        raise SignalError("t must be a finite, strictly increasing array of at least 2 samples")
    derivs = [_as_2d("Delta_y1", Delta_y1, r, N), _as_2d("dDelta_y1", dDelta_y1, r, N),
              _as_2d("ddDelta_y1", ddDelta_y1, r, N)]
    integ = (_as_2d("int_Delta_y1", int_Delta_y1, r, N) if int_Delta_y1 is not None
             else cumulative_trapezoid(derivs[0], t, axis=1, initial=0.0))
    cls = stealthy_class(ext, variant)
    vals = parameter_values(model, params)

    def apply(expr: sp.Expr, j: int) -> np.ndarray:
        """Time-domain action of expr(s) on Delta_y1[j]: derivatives, integral, or a filter."""
        coeffs, rem, den = _split(sp.sympify(expr).subs(vals))
        sig = np.zeros(N)
        if len(coeffs) > 3:
            raise SignalError(f"generator entry {expr} needs derivative order {len(coeffs) - 1} > 2")
        for k, c in enumerate(coeffs):
            if c:
                for kk in range(k):
                    if abs(derivs[kk][j][0]) > ic_atol:
                        raise SignalError(
                            f"derivative {kk} of Delta_y1[{j}] must be 0 at t[0] (dx(0) = 0); "
                            f"got {derivs[kk][j][0]!r}")
                sig += c * derivs[k][j]
        if rem != 0:
            num_p, den_p = sp.Poly(rem, s), sp.Poly(den, s)
            if den_p.degree() == 1 and den_p.eval(0) == 0 and num_p.degree() == 0:
                sig += float(num_p.LC() / den_p.LC()) * integ[j]
            else:  # general strictly proper filter from zero initial state
                nn = [float(c) for c in num_p.all_coeffs()]
                dd = [float(c) for c in den_p.all_coeffs()]
                sig += lsim((nn, dd), derivs[0][j], t)[1]
        return sig

    scale = max(1.0, float(np.max(np.abs(derivs[0]))))
    for row in range(cls.compat.rows):
        res = sum(apply(cls.compat[row, j], j) for j in range(r))
        worst = float(np.max(np.abs(res)))
        if worst > compat_rtol * scale:
            raise SignalError(f"Delta_y1 violates the compatibility condition {list(cls.compat.row(row))} "
                              f"* Delta_Y1(s) = 0 of design {list(ext.order)}, h={ext.h} (stealthy attacks "
                              f"need it): residual {worst:.3g} > {compat_rtol:g} * {scale:.3g}")
    q = cls.M.rows
    out = np.zeros((q, N))
    for i in range(q):
        for j in range(r):
            if cls.M[i, j] != 0:
                out[i] += apply(cls.M[i, j], j)
    Delta_y = np.zeros((p, N))
    for k, jj in enumerate(ext.y1):
        Delta_y[jj - 1] = derivs[0][k]
    for k, jj in enumerate(ext.y2):
        Delta_y[jj - 1] = out[1 + k]
    tau_used = "tau_prev" if variant == "true" else "tau_hat"
    tau_val = params.tau_prev if variant == "true" else params.tau_hat
    return {"t": t, "Delta_u": out[0].copy(), "Delta_y": Delta_y, "Delta": out, "variant": variant,
            "tau_used": tau_used, "tau": float(tau_val),
            "formulas": [[str(sp.factor(x)) for x in cls.M.row(i)] for i in range(q)],
            "compat": [[str(x) for x in cls.compat.row(i)] for i in range(cls.compat.rows)]}
