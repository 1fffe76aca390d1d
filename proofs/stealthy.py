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
from sympy.polys.matrices import DomainMatrix

from platoon_smo.common.errors import ModelError, ParameterError, SignalError
from platoon_smo.designer.extended import ExtendedSystem, extend
from platoon_smo.designer.model import SYM, LinearModel, model_for, parameter_values
from platoon_smo.designer.numeric import CHOSEN
from platoon_smo.designer.params import Params, load_params

from .laplace import inverse_laplace, resolvent, s, t

__all__ = ["StealthyClass", "stealthy_class", "stealthy_attack", "stealthy_classes", "VARIANTS", "THEOREM_DESIGN",
           "s", "plant_matrices", "output_residual", "substitution_check", "physical_generator", "describe",
           "stealthy_entries", "same_class", "theorem_ext"]

#: "true": the attacker knows tau_{i-1} (physically stealthy); "nominal": tau_hat as printed.
VARIANTS = ("true", "nominal")

#: the design of Sec. V that `thm:undetectable` is stated for: T_y = [e2 e1 e3 e4], h = 3 (y1 = rel_speed)
THEOREM_DESIGN = ((2, 1, 3, 4), 3)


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


def plant_matrices(ext: ExtendedSystem, variant: str = "true") -> tuple[sp.Matrix, sp.Matrix]:
    """(A, F) of the plant the attack acts on: "nominal" (A_e, F_e with tau_hat, eta held fixed) or "true"
    (tau_hat -> tau_{i-1}: the physical car i-1, eta~ absorbed).

    Raises
    ------
    ParameterError
        If ``variant`` is not one of :data:`VARIANTS`.
    """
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
def _resolvent_dm(A: sp.ImmutableMatrix) -> DomainMatrix:
    """(sI - A)^-1 over the field of its entries, once per content of A: the designs that differ only in the order of
    y1 share A_e (about half of the 120)."""
    return DomainMatrix.from_Matrix(s * sp.eye(A.rows) - A).to_field().inv()


@lru_cache(maxsize=None)
def _class_cached(ext: ExtendedSystem, variant: str) -> StealthyClass:
    A, F = plant_matrices(ext, variant)
    p, h = ext.p, ext.h
    dX = _resolvent_dm(sp.ImmutableMatrix(A))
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


def output_residual(ext: ExtendedSystem, Delta_s: sp.Matrix, Delta_y1_s: sp.Matrix, plant: str = "true") -> sp.Matrix:
    """Y(Delta, Delta_y1)(s) - Y(0, 0)(s) = C_e (sI - A)^{-1} F_e Delta(s) + H Delta_Y1(s) (zero iff stealthy).

    ``plant`` is a variant of :func:`plant_matrices` ("true" or "nominal").
    """
    A, F = plant_matrices(ext, plant)
    R = sp.Matrix(ext.C_e) * resolvent(A) * F * sp.Matrix(Delta_s) + sp.Matrix(ext.H) * sp.Matrix(Delta_y1_s)
    return R.applyfunc(sp.factor)


def substitution_check(ext: ExtendedSystem, Delta_s: sp.Matrix, Delta_y1_s: sp.Matrix, vals: dict,
                       plant: str = "true") -> dict:
    """Time-domain check by substitution at the parameter values ``vals`` (all exact).

    Delta(t), Delta_y1(t) and dx(t) = L^-1[(sI - A)^{-1} F_e Delta(s)] are computed with
    :func:`inverse_laplace`; then dx(0) = 0, d(dx)/dt - A dx - F_e Delta = 0 and C_e dx + H Delta_y1 = 0
    are checked by substitution (sympy expand, identically in t).

    Returns
    -------
    dict
        "dx0_zero", "ode_holds", "invariant" (bools), "residual" (the output residual r(t) as strings),
        "Delta_t", "Delta_y1_t", "dx_t" (Delta(t), Delta_y1(t), dx(t) as strings), "plant".
    """
    A, F = plant_matrices(ext, plant)
    A, F = A.xreplace(vals), F.xreplace(vals)
    D_s = sp.Matrix(Delta_s).xreplace(vals).applyfunc(sp.cancel)
    Y_s = sp.Matrix(Delta_y1_s).xreplace(vals).applyfunc(sp.cancel)
    X_s = (resolvent(A) * F * D_s).applyfunc(sp.cancel)
    D_t, Y_t, X_t = (M.applyfunc(inverse_laplace) for M in (D_s, Y_s, X_s))
    ode = (X_t.diff(t) - A * X_t - F * D_t).applyfunc(sp.expand)
    res = (sp.Matrix(ext.C_e) * X_t + sp.Matrix(ext.H) * Y_t).applyfunc(sp.expand)
    return {"plant": plant, "dx0_zero": X_t.subs(t, 0).applyfunc(sp.simplify) == sp.zeros(X_t.rows, 1),
            "ode_holds": ode == sp.zeros(ode.rows, 1), "invariant": res == sp.zeros(res.rows, 1),
            "residual": [str(x) for x in res], "Delta_t": [str(x) for x in D_t],
            "Delta_y1_t": [str(x) for x in Y_t], "dx_t": [str(x) for x in X_t]}


def _channel_names(ext: ExtendedSystem) -> tuple[list[str], list[str]]:
    """Names of the Delta coordinates and of the Delta_y1 coordinates (as in StealthyClass.to_json)."""
    out = ext.model.outputs
    return (["Delta_u"] + [f"Delta_y~({j}):{out[j - 1]}" for j in ext.y2],
            [f"Delta_y~({j}):{out[j - 1]}" for j in ext.y1])


def _nullspace_rref(C: sp.Matrix) -> list[tuple[int, sp.Matrix]]:
    """(free column, basis vector with 1 there) of null(C) over the rational functions in s."""
    n = C.cols
    if C.rows == 0:
        return [(c, sp.eye(n)[:, c]) for c in range(n)]
    R, piv = DomainMatrix.from_Matrix(C).to_field().rref()
    R = R.to_Matrix()
    out = []
    for c in (c for c in range(n) if c not in piv):
        v = sp.zeros(n, 1)
        v[c] = 1
        for i, pc in enumerate(piv):
            v[pc] = sp.factor(-R[i, c])
        out.append((c, v))
    return out


def physical_generator(cls: StealthyClass) -> list[dict]:
    """Every free signal w of a stealthy class, with the attack it generates on every channel.

    The class is Delta(s) = M Delta_Y1 + N Phi with compat Delta_Y1 = 0: a basis of the Delta_Y1 allowed by
    compat (one free y1 channel each), then the kernel columns (one free Delta coordinate each).

    Returns
    -------
    list of dict
        "free" (channel name of w), "Delta" ((1+h, 1) Matrix), "Delta_y1" ((p-h, 1) Matrix),
        "channels" ({"Delta_u": e(s), <output name>: e(s), ...} in y~ order: injection = e(s) W(s)).
        Derived once per class (``stealthy_classes``, ``describe`` and `thm:undetectable` all ask for it); every
        call returns fresh dicts and matrices.
    """
    return [{"free": free, "Delta": sp.Matrix(D), "Delta_y1": sp.Matrix(Y), "channels": dict(ch)}
            for free, D, Y, ch in _physical_cached(cls)]


@lru_cache(maxsize=None)
def _physical_cached(cls: StealthyClass) -> tuple:
    """:func:`physical_generator` of ``cls`` as (free, D, Y, channel items) with immutable matrices."""
    return tuple((g["free"], sp.ImmutableMatrix(g["Delta"]), sp.ImmutableMatrix(g["Delta_y1"]),
                  tuple(g["channels"].items())) for g in _physical_generator(cls))


def _physical_generator(cls: StealthyClass) -> list[dict]:
    """:func:`physical_generator`, derived."""
    ext = cls.ext
    dn, yn = _channel_names(ext)
    r = ext.p - ext.h
    gens = []
    if r:
        for c, v in _nullspace_rref(sp.Matrix(cls.compat)):
            gens.append((yn[c], (sp.Matrix(cls.M) * v).applyfunc(sp.factor), v))
    if cls.kernel.cols:  # the kernel columns belong, in order, to the non-pivot columns of rref(G)
        _, piv = DomainMatrix.from_Matrix(sp.Matrix(cls.G)).to_field().rref()
        free = [c for c in range(cls.G.cols) if c not in piv]
        for k, c in enumerate(free):
            gens.append((dn[c], sp.Matrix(cls.kernel[:, k]), sp.zeros(r, 1)))
    out = []
    for free, D, Y in gens:
        ch = {"Delta_u": D[0]}
        for j in range(1, ext.p + 1):
            name = ext.model.outputs[j - 1]
            ch[name] = Y[ext.y1.index(j)] if j in ext.y1 else D[1 + ext.y2.index(j)]
        out.append({"free": free, "Delta": D, "Delta_y1": Y, "channels": ch})
    return out


def _laurent(expr: sp.Expr) -> dict[int, sp.Expr] | None:
    """{k: c_k} with expr = sum c_k s^k, or None when expr is not a Laurent polynomial in s.

    Memoised by expression (``describe`` reads every channel twice, and the designs share most channels).
    """
    key = sp.sympify(expr)
    if key not in _LAURENT:
        _LAURENT[key] = _laurent_terms(key)
    out = _LAURENT[key]
    return None if out is None else dict(out)


#: expression -> its Laurent terms (:func:`_laurent`)
_LAURENT: dict = {}


def _laurent_terms(expr: sp.Expr) -> dict[int, sp.Expr] | None:
    """:func:`_laurent`, computed."""
    num_, den = sp.fraction(sp.cancel(sp.sympify(expr)))
    Q = sp.Poly(den, s)
    if len(Q.terms()) != 1:
        return None
    (m,), cq = Q.terms()[0]
    out: dict[int, sp.Expr] = {}
    for (k,), c in sp.Poly(num_, s).terms():
        out[k - m] = sp.factor(c / cq)
    return out


def _op(expr: sp.Expr, w: str = "w") -> str:
    """Time-domain reading of expr(s) acting on w: derivatives w', integrals int w, or a filter."""
    expr = sp.factor(expr)
    if expr == 0:
        return "0"
    terms = _laurent(expr)
    if terms is None:
        return f"[{expr}](s) {w}"
    parts = []
    for k in sorted(terms, reverse=True):
        sig = w + "'" * k if 0 < k <= 3 else (f"{w}^({k})" if k > 3 else "int " * (-k) + w)
        c = terms[k]
        parts.append(sig if c == 1 else (f"-{sig}" if c == -1 else f"{c}*{sig}"))
    return " + ".join(parts).replace("+ -", "- ")


def _ic_order(channels: dict) -> int:
    """d = the highest derivative of w any channel uses: w^(j)(0) = 0 is needed for j < d (dx(0) = 0)."""
    d = 0
    for e in channels.values():
        terms = _laurent(e)
        if terms is None:
            num_, den = sp.fraction(sp.cancel(e))
            d = max(d, sp.degree(num_, s) - sp.degree(den, s))
        elif terms:
            d = max(d, max(terms))
    return int(d)


def describe(cls: StealthyClass) -> str:
    """One plain line: the free signal, the attack on every channel, the compatibility conditions."""
    ext = cls.ext
    gens = physical_generator(cls)
    if not gens:
        return "no stealthy attack (the only attack with y(Delta, Delta y1) = y(0, 0) is zero)"
    tags = {ext.model.outputs[j - 1]: "y1" for j in ext.y1} | {ext.model.outputs[j - 1]: "y2" for j in ext.y2}
    lines = []
    for g in gens:
        d = _ic_order(g["channels"])
        ic = f", w^(j)(0) = 0 for j < {d}" if d else ""
        chans = "; ".join(f"{k} = {_op(v)}" + (f" [{tags[k]}]" if k in tags else "") for k, v in g["channels"].items())
        lines.append(f"w = {g['free']} free{ic}: {chans}")
    tail = f" ({cls.compat.rows} compatibility condition(s) on Delta_y1, kernel dim {cls.kernel.cols})"
    return " | ".join(lines) + tail


def same_class(a: dict, b: dict) -> bool:
    """Two generators span the same line in the (Delta_u, Delta y~) coordinates."""
    keys = list(a["channels"])
    if keys != list(b["channels"]):
        return False
    M = sp.Matrix([[a["channels"][k] for k in keys], [b["channels"][k] for k in keys]])
    return DomainMatrix.from_Matrix(M).to_field().rank() == 1


def stealthy_classes(space, general: dict, variant: str = "true", entries: dict | None = None) -> list[dict]:
    """The stealthy class of every design whose observer exists, and whether its attacks are estimated.

    Criterion: the observer exists, i.e. ``ass:polesE`` holds for some T
    (``general[(order, h)]["ass:polesE"] is True``; `thm:obsdesign`).  "quantified" says whether the
    design also estimates attacks (``ass:polesE``, ``ass:polesF``, ``ass:rank`` for one T: "all"), and
    "criterion" names the first family that has such a T.  The class itself does not depend on T
    (def:stealthy involves only the extended system), so this only selects which designs are listed.

    Parameters
    ----------
    space : platoon_smo.designer.enumerate.DesignSpace
    general : {(order, h): entry} of the general family (e.g. ``Context.general_decided``, which has
        ass:rank decided as `lem:equivalent` decides it)
    variant : "true" (default) or "nominal" (:func:`plant_matrices`)
    entries : {(order, h): entry} of :func:`stealthy_entries` derived elsewhere (another process, the same
        space and variant); designs it lacks are derived here

    Returns
    -------
    list of dict
        :meth:`StealthyClass.to_json` plus "description" (:func:`describe`), "criterion", "quantified",
        "free" (the free signals) and "same_class_as_theorem_design" (the generators span the same line in
        the (Delta_u, Delta y~) coordinates as the one of `thm:undetectable`'s design).  Order: (h, order).
        Every design is derived directly (about 3 s for all 120; no mapping between orderings needed).
    """
    designs = sorted(space.designs, key=lambda d: (d.h, tuple(d.order)))
    derived = dict(entries) if entries is not None else {}
    out = []
    for d in designs:
        key = (tuple(d.order), d.h)
        g = general[key]
        if g["ass:polesE"] is not True:
            continue
        fam = next((f for f in ("selection", "min_norm") if d.family_verdict(f)["all"]),
                   "general" if g["all"] is True else None)
        if key not in derived:
            derived.update(stealthy_entries(space, variant, [d]))
        entry = dict(derived[key])
        entry.update({"description": entry.pop("description"), "criterion": fam, "quantified": g["all"],
                      "free": entry.pop("free"), "same_class_as_theorem_design": entry.pop("same_class_as_theorem_design")})
        out.append(entry)
    return out


def stealthy_entries(space, variant: str = "true", designs=None) -> dict:
    """{(order, h): entry} of :func:`stealthy_classes` before the general family selects and labels them.

    The entry is :meth:`StealthyClass.to_json` plus "description", "free" and "same_class_as_theorem_design";
    it depends only on the design (not on T), so another process can derive it (``verify --jobs 2``).
    ``designs``: default every design of ``space``.
    """
    ref_ext = theorem_ext(space.model)
    ref = physical_generator(stealthy_class(ref_ext, variant)) if ref_ext is not None else []
    out = {}
    for d in (space.designs if designs is None else designs):
        cls = stealthy_class(d.ext, variant)
        gens = physical_generator(cls)
        entry = cls.to_json()
        same = len(gens) == len(ref) == 1 and same_class(gens[0], ref[0])
        entry.update({"description": describe(cls), "free": [x["free"] for x in gens],
                      "same_class_as_theorem_design": bool(same)})
        out[(tuple(d.order), d.h)] = entry
    return out


def theorem_ext(model: LinearModel) -> ExtendedSystem | None:
    """The extended system of :data:`THEOREM_DESIGN`; None for a model without its four outputs."""
    order, h = THEOREM_DESIGN
    if model.p != len(order) or "rel_speed" not in model.outputs:
        return None
    return extend(model, order, h)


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
    t, derivs, integ = _checked_signals(t, Delta_y1, dDelta_y1, ddDelta_y1, int_Delta_y1, r)
    cls = stealthy_class(ext, variant)
    vals = parameter_values(model, params)

    def apply(expr: sp.Expr, j: int) -> np.ndarray:
        """Time-domain action of expr(s) on Delta_y1[j]: derivatives, integral, or a filter."""
        return _time_action(expr, vals, j, t, derivs, integ, ic_atol)

    _check_compatibility(cls, ext, apply, derivs, compat_rtol)
    q = cls.M.rows
    out = np.zeros((q, t.size))
    for i in range(q):
        for j in range(r):
            if cls.M[i, j] != 0:
                out[i] += apply(cls.M[i, j], j)
    Delta_y = np.zeros((p, t.size))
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


def _checked_signals(t, Delta_y1, dDelta_y1, ddDelta_y1, int_Delta_y1, r: int):
    """(t, [Delta_y1, its two derivatives], int_0^t Delta_y1) as float arrays, after checking shapes and values."""
    t = np.asarray(t, dtype=float).reshape(-1)
    N = t.size
    if N < 2 or not np.all(np.isfinite(t)) or not np.all(np.diff(t) > 0):
        raise SignalError("t must be a finite, strictly increasing array of at least 2 samples")
    derivs = [_as_2d("Delta_y1", Delta_y1, r, N), _as_2d("dDelta_y1", dDelta_y1, r, N),
              _as_2d("ddDelta_y1", ddDelta_y1, r, N)]
    if int_Delta_y1 is not None:
        integ = _as_2d("int_Delta_y1", int_Delta_y1, r, N)
    else:  # scipy.integrate and scipy.signal are imported here: verify never takes this path (~0.5 s of imports)
        from scipy.integrate import cumulative_trapezoid

        integ = cumulative_trapezoid(derivs[0], t, axis=1, initial=0.0)
    return t, derivs, integ


def _time_action(expr: sp.Expr, vals: dict, j: int, t: np.ndarray, derivs: list, integ: np.ndarray,
                 ic_atol: float) -> np.ndarray:
    """Time-domain action of expr(s) at the parameter values ``vals`` on Delta_y1[j]: derivatives, integral, or a filter."""
    coeffs, rem, den = _split(sp.sympify(expr).subs(vals))
    sig = np.zeros(t.size)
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
            from scipy.signal import lsim

            sig += lsim((nn, dd), derivs[0][j], t)[1]
    return sig


def _check_compatibility(cls, ext, apply, derivs: list, compat_rtol: float) -> None:
    """Raise SignalError unless every compatibility condition compat * Delta_Y1(s) = 0 holds to compat_rtol."""
    r = ext.p - ext.h
    scale = max(1.0, float(np.max(np.abs(derivs[0]))))
    for row in range(cls.compat.rows):
        res = sum(apply(cls.compat[row, j], j) for j in range(r))
        worst = float(np.max(np.abs(res)))
        if worst > compat_rtol * scale:
            raise SignalError(f"Delta_y1 violates the compatibility condition {list(cls.compat.row(row))} "
                              f"* Delta_Y1(s) = 0 of design {list(ext.order)}, h={ext.h} (stealthy attacks "
                              f"need it): residual {worst:.3g} > {compat_rtol:g} * {scale:.3g}")
