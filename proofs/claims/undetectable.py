"""`thm:undetectable` (Theorem 4): the stealthy attacks of the chosen design, and of every design.

Symbols (paper -> code): Delta = [Delta u; Delta y2] (``Delta``, Delta_(1) = Delta u), Delta y1
(``Delta_y1``, the injection on y1 = y~(2) = rel_speed for the theorem's design), A_e, F_e, C_e, H of
`ssec:extended_sys`, tau_hat = r_tau tau_{i-1}, dx = x(Delta) - x(0) (attacked minus imitated
healthy world), w the free signal of a stealthy class, W(s) its Laplace transform.

What is checked (item by item against statement 3 and the proof):

* the generator, derived by :func:`platoon_smo.proofs.stealthy.stealthy_class` ("nominal": tau_hat with eta held
  fixed, as printed; "true": tau_{i-1}), in our output convention and in the printed one
  (``cacc2_printed``);
* the proof's double-derivative line (:func:`platoon_smo.proofs.derive.stealthy_second_derivative`) and the
  explicit system the proof writes next (:func:`explicit_proof_rows`);
* substitution (:func:`substitution_check`): for a concrete W(s), dx(t) is the exact inverse Laplace
  transform and is substituted into d(dx)/dt = A_e dx + F_e Delta, dx(0) = 0 and C_e dx = -H Delta_y1;
* the nominal generator in the true plant (:func:`output_residual`): not stealthy for r_tau != 1;
* statement 2 (EOI unchanged): 1 => 2 since the observer is driven by (u_a, y) only; 2 => 1 fails
  during the reaching phase (:func:`reaching_counterexample`, exact).

:func:`stealthy_classes` writes the class of every design whose observer exists (key "stealthy" of
claims.json).
"""

from __future__ import annotations

from functools import lru_cache
from math import ceil, factorial, log10

import sympy as sp
from sympy.polys.matrices import DomainMatrix

from platoon_smo.designer.extended import ExtendedSystem, extend
from platoon_smo.designer.model import SYM, cacc2_printed
from platoon_smo.designer.transform import Transformed, selection_family

from ..derive import stealthy_second_derivative
from ..stealthy import VARIANTS, StealthyClass, s, stealthy_class
from ._base import Context, claim, erratum, num

__all__ = ["LABEL", "THEOREM_DESIGN", "RAMP", "check", "stealthy_classes", "physical_generator", "describe",
           "inverse_laplace", "resolvent", "plant_matrices", "output_residual", "substitution_check",
           "explicit_proof_rows",
           "printed_generator", "reaching_counterexample", "t"]

LABEL = "thm:undetectable"

#: the design of Sec. V the theorem is stated for: T_y = [e2 e1 e3 e4], h = 3 (y1 = rel_speed)
THEOREM_DESIGN = ((2, 1, 3, 4), 3)

#: W(s) of the substitution check: a ramp of slope 1 filtered by 1/(2 s + 1) (w(0) = w'(0) = 0)
RAMP = 1 / (s ** 2 * (2 * s + 1))

t = sp.Symbol("t", nonnegative=True)


# --------------------------------------------------------------------------- exact machinery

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


def plant_matrices(ext: ExtendedSystem, plant: str) -> tuple[sp.Matrix, sp.Matrix]:
    """(A, F) of the plant the attack acts on: "nominal" (tau_hat, eta fixed) or "true" (tau_{i-1})."""
    if plant not in VARIANTS:
        raise ValueError(f"plant must be one of {VARIANTS}; got {plant!r}")
    A, F = sp.Matrix(ext.A_e), sp.Matrix(ext.F_e)
    if plant == "true":  # the physical car i-1: tau_hat -> tau_{i-1}, eta~ absorbed
        A, F = A.subs(SYM.r_tau, 1), F.subs(SYM.r_tau, 1)
    return A, F


def resolvent(A: sp.Matrix) -> sp.Matrix:
    """(sI - A)^{-1}, exactly over the rational functions in s."""
    return DomainMatrix.from_Matrix(s * sp.eye(A.rows) - sp.Matrix(A)).to_field().inv().to_Matrix()


def output_residual(ext: ExtendedSystem, Delta_s: sp.Matrix, Delta_y1_s: sp.Matrix, plant: str = "true") -> sp.Matrix:
    """Y(Delta, Delta_y1)(s) - Y(0, 0)(s) = C_e (sI - A)^{-1} F_e Delta(s) + H Delta_Y1(s) (zero iff stealthy)."""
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
        "Delta(t)", "Delta_y1(t)", "dx(t)" (strings), "plant".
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
            "residual": [str(x) for x in res], "Delta(t)": [str(x) for x in D_t],
            "Delta_y1(t)": [str(x) for x in Y_t], "dx(t)": [str(x) for x in X_t]}


# --------------------------------------------------------------------------- generators per design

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

    Derived once per class (cached); each call returns fresh lists and dicts.

    The class is Delta(s) = M Delta_Y1 + N Phi with compat Delta_Y1 = 0: a basis of the Delta_Y1 allowed by
    compat (one free y1 channel each), then the kernel columns (one free Delta coordinate each).

    Returns
    -------
    list of dict
        "free" (channel name of w), "Delta" ((1+h, 1) Matrix), "Delta_y1" ((p-h, 1) Matrix),
        "channels" ({"Delta_u": e(s), <output name>: e(s), ...} in y~ order: injection = e(s) W(s)).
    """
    return [{**g, "Delta": sp.Matrix(g["Delta"]), "Delta_y1": sp.Matrix(g["Delta_y1"]),
             "channels": dict(g["channels"])} for g in _generator_cached(cls)]


@lru_cache(maxsize=None)
def _generator_cached(cls: StealthyClass) -> tuple[dict, ...]:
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
        out.append({"free": free, "Delta": sp.ImmutableMatrix(D), "Delta_y1": sp.ImmutableMatrix(Y), "channels": ch})
    return tuple(out)


def _laurent(expr: sp.Expr) -> dict[int, sp.Expr] | None:
    """{k: c_k} with expr = sum c_k s^k, or None when expr is not a Laurent polynomial in s (cached)."""
    out = _laurent_cached(sp.sympify(expr))
    return None if out is None else dict(out)


@lru_cache(maxsize=None)
def _laurent_cached(expr: sp.Expr) -> tuple | None:
    num_, den = sp.fraction(sp.cancel(expr))
    Q = sp.Poly(den, s)
    if len(Q.terms()) != 1:
        return None
    (m,), cq = Q.terms()[0]
    out: dict[int, sp.Expr] = {}
    for (k,), c in sp.Poly(num_, s).terms():
        out[k - m] = sp.factor(c / cq)
    return tuple(out.items())


@lru_cache(maxsize=None)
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


@lru_cache(maxsize=None)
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


def _same_class(a: dict, b: dict) -> bool:
    """Two generators span the same line in the (Delta_u, Delta y~) coordinates."""
    keys = list(a["channels"])
    if keys != list(b["channels"]):
        return False
    M = sp.Matrix([[a["channels"][k] for k in keys], [b["channels"][k] for k in keys]])
    return DomainMatrix.from_Matrix(M).to_field().rank() == 1


def stealthy_classes(ctx: Context, variant: str = "true", general: dict | None = None) -> list[dict]:
    """The stealthy class of every design whose observer exists and whose attacks are estimated.

    Criterion: the observer exists, i.e. ``ass:polesE`` holds for some T
    (``general[(order, h)]["ass:polesE"] is True``; `thm:obsdesign`).  "quantified" says whether the
    design also estimates attacks (``ass:polesE``, ``ass:polesF``, ``ass:rank`` for one T: "all"), and
    "criterion" names the first family that has such a T.  The class itself does not depend on T
    (def:stealthy involves only the extended system), so this only selects which designs are listed.

    Each entry is :meth:`StealthyClass.to_json` plus "description" (:func:`describe`), "criterion",
    "free" (the free signals) and "same_class_as_theorem_design" (the generators span the same line in
    the (Delta_u, Delta y~) coordinates as the one of `thm:undetectable`'s design).  Order: (h, order).
    Every design is derived directly (about 3 s for all 120; no mapping between orderings needed).
    ``general`` replaces ``ctx.general`` (e.g. platoon_smo.proofs.verify.general_family_decided(ctx)).
    """
    general = ctx.general if general is None else general
    designs = sorted(ctx.space.designs, key=lambda d: (d.h, tuple(d.order)))
    ref_ext = _theorem_ext(ctx)
    ref = physical_generator(stealthy_class(ref_ext, variant)) if ref_ext is not None else []
    out = []
    for d in designs:
        g = general[(tuple(d.order), d.h)]
        if g["ass:polesE"] is not True:
            continue
        fam = next((f for f in ("selection", "min_norm") if d.family_verdict(f)["all"]),
                   "general" if g["all"] is True else None)
        cls = stealthy_class(d.ext, variant)
        gens = physical_generator(cls)
        entry = cls.to_json()
        same = len(gens) == len(ref) == 1 and _same_class(gens[0], ref[0])
        entry.update({"description": describe(cls), "criterion": fam, "quantified": g["all"],
                      "free": [x["free"] for x in gens],
                      "same_class_as_theorem_design": bool(same)})
        out.append(entry)
    return out


def _theorem_ext(ctx: Context) -> ExtendedSystem | None:
    order, h = THEOREM_DESIGN
    if ctx.model.p != len(order) or "rel_speed" not in ctx.model.outputs:
        return None
    return extend(ctx.model, order, h)


# --------------------------------------------------------------------------- the printed statement

def printed_generator(convention: str = "printed") -> tuple[sp.Matrix, sp.Matrix]:
    """Statement 3 of `thm:undetectable` as (Delta(s), Delta_Y1(s)) per unit Delta_Y1, for T_y = [e2 e1 e3 e4].

    ``"printed"``: in eq. (car_model)'s output signs, Delta_(1) = -tau_hat s^2 - s, Delta_(2) = -1/s.
    ``"ours"``: the same statement in our signs (Delta rel_speed and Delta gap change sign, Delta u does not):
    Delta_(1) = tau_hat s^2 + s, Delta_(2) = -1/s.
    """
    th = SYM.tau_hat
    if convention == "printed":
        D = sp.Matrix([-th * s ** 2 - s, -1 / s, 0, 0])
    elif convention == "ours":
        D = sp.Matrix([th * s ** 2 + s, -1 / s, 0, 0])
    else:
        raise ValueError(f"convention must be 'printed' or 'ours'; got {convention!r}")
    return D, sp.Matrix([1])


def _theorem_transformed(model) -> Transformed:
    """The chosen witness x1 = [p_prev, a_prev, p, v, a] of the theorem's design (the proof's x_{1,(5)} = a_i)."""
    ext = extend(model, *THEOREM_DESIGN)
    return next(tt for tt in selection_family(ext) if tt.witness == ("p_prev", "a_prev", "p", "v", "a"))


def explicit_proof_rows(model=None) -> dict:
    """The explicit system of the proof, solved from the derived double-derivative identity.

    Unknowns: Delta_y1'', dDelta_(2..4)/dt and dx1_2 (a_{i-1}); dx1_5 = x_{1,(5)}(Delta) - x_{1,(5)}(0) kept.
    Returns derived and printed right-hand sides (printed convention by default, as the proof is written).
    """
    model = model or cacc2_printed()
    tt = _theorem_transformed(model)
    r = stealthy_second_derivative(tt)
    dx1 = sp.Matrix(sp.symbols("dx1_1:6"))
    A21, A11 = sp.Matrix(tt.A21), sp.Matrix(tt.A11)
    fl, fr = r["first"]
    # names of platoon_smo.proofs.derive.error_symbols: Dy1_1 = Delta_y1, dDy1_1 = its derivative, ddDy1_1 = the second
    ddy, d2, d3, d4, dx12 = sp.symbols("ddDy1_1 dDelta_2 dDelta_3 dDelta_4 dx1_2")
    sol = sp.solve(list(A21 * A11 * dx1 - r["derived"]) + [(fl - fr)[0]], [ddy, d2, d3, d4, dx12], dict=True)
    if len(sol) != 1:  # pragma: no cover - the identity is linear with a unique solution
        raise ValueError(f"explicit rows not unique: {sol}")
    sol = sol[0]
    th, ti = SYM.tau_hat, SYM.tau
    D1, y1, dy1, x5 = sp.Symbol("Delta_1"), sp.Symbol("Dy1_1"), sp.Symbol("dDy1_1"), sp.Symbol("dx1_5")
    printed = {ddy: -(dy1 + D1) / th + x5 / ti, d2: y1, d3: x5, d4: -x5 / ti}
    names = {ddy: "Delta_y1''", d2: "dDelta_(2)/dt", d3: "dDelta_(3)/dt", d4: "dDelta_(4)/dt"}
    readable = {D1: sp.Symbol("Delta_(1)"), y1: sp.Symbol("Delta_y1"), dy1: sp.Symbol("Delta_y1'"),
                x5: sp.Symbol("x15"), ti: sp.Symbol("tau_i")}
    to_hat = {SYM.r_tau: sp.Symbol("tau_hat") / SYM.tau_prev}
    show = lambda e: str(sp.expand(sp.expand(e).subs(to_hat)).xreplace(readable))  # noqa: E731
    rows = {}
    for k, nm in names.items():
        der = sp.factor(sol[k])
        rows[nm] = {"derived": show(der), "printed": show(printed[k]),
                    "agree": sp.simplify(der - printed[k]) == 0,
                    "agree_at_dx1_5=0": sp.simplify((der - printed[k]).subs(x5, 0)) == 0}
    return {"model": model.name, "rows": rows, "second_derivative_line_agrees": bool(r["agree"])}


# --------------------------------------------------------------------------- statement 2 (EOI)

def _sup_bound(expr: sp.Expr, T1: sp.Expr, sub: dict, numbers: dict) -> sp.Float:
    """Bound of sup |expr(t)| on [0, T1]: expr = sum_(m, a) C_(m,a) t^m e^{a t} with a <= 0 and C linear in
    the unknowns ``sub`` maps; the bound is sum |C| T1^m, each |C| exact (``numbers`` then substituted)
    and evaluated to 30 digits."""
    groups: dict = {}
    for term in sp.Add.make_args(sp.expand(expr)):
        if term == 0:
            continue
        cf, rest = term.as_independent(t)
        groups[rest] = groups.get(rest, 0) + cf
    tot = sp.Integer(0)
    for rest, cf in groups.items():
        for e in rest.atoms(sp.exp):
            a = sp.diff(e.args[0], t)
            if a.is_positive or sp.diff(e.args[0], t, 2) != 0:
                raise ValueError(f"term {rest} is not of the form t^m e^(a t) with a <= 0")
        m = sp.degree(rest.replace(sp.exp, lambda x: sp.Integer(1)), t) if rest != 1 else 0
        tot += abs(sp.N(sp.cancel(cf.subs(sub)).subs(numbers), 30)) * T1 ** m
    return sp.N(tot, 30)


def reaching_counterexample(ctx: Context, T1=sp.Rational(1, 4)) -> dict:
    """An attack that changes y but leaves nu (hence nu_fil) unchanged for all t >= 0: 2 does not imply 1.

    Healthy world (theorem's design, noiseless, eta = 0: constant speeds, u_{i-1} = a_{i-1} = 0): observer
    error e1(0) = 0, e2(0) = c > 0 with c_j = rho_j / sigma_j (sigma = -diag A22^s), so each channel
    reaches e_y = 0 at t_r = ln 2 / sigma_j with e2_j(t) = (c_j + rho_j/sigma_j) e^{-sigma_j t} - rho_j/sigma_j
    (e1 = 0 throughout).  Attack: Delta = 0, Delta_y1 = eps b(t) on [0, T1], 0 afterwards, with
    b = t (T1 - t) (k0 + k1 t + k2 t^2 + k3 t^3) chosen so that the error difference de caused by b
    (eq. (SMO_err_dyn) with nu equal in both worlds: de1' = A11 de1 + A12 H b, de2' = A21 de1 +
    A22^s de2 + A22^{-s} H b) is exactly 0 at T1, hence for all t >= T1.  If also |de_y| < e_y^0 on [0, T1]
    (checked with a rigorous bound), the signs of e_y, and so nu = -rho sgn(e_y), agree in both worlds at
    every t: nu_fil is the same, while y1 differs by eps b on (0, T1).
    """
    params = ctx.params
    ext = extend(ctx.model, *THEOREM_DESIGN)
    tt = _theorem_transformed(ctx.model)
    vals = ctx.vals
    ev = lambda M: sp.Matrix(M).xreplace(vals)  # noqa: E731
    A11, A12, A21, A22, H = ev(tt.A11), ev(tt.A12), ev(tt.A21), ev(tt.A22), sp.Matrix(ext.H)
    idx = [j - 1 for j in ext.order]
    sig = [-params.exact("A22s")[k] for k in idx]
    rho = [params.exact("rho")[k] for k in idx]
    A22s = -sp.diag(*sig)
    n1, p = A11.rows, A22.rows
    Abar = sp.Matrix(sp.BlockMatrix([[A11, sp.zeros(n1, p)], [A21, A22s]]))
    Bbar = sp.Matrix.vstack(A12 * H, (A22 - A22s) * H)
    k = sp.symbols("k0:4")
    b_t = sp.expand(t * (T1 - t) * sum(k[i] * t ** i for i in range(4)))
    b_s = sum(c * factorial(e) / s ** (e + 1) for (e,), c in sp.Poly(b_t, t).terms())
    de_s = (resolvent(Abar) * Bbar * b_s).applyfunc(sp.cancel)
    de_t = de_s.applyfunc(lambda e: sp.collect(sp.expand(inverse_laplace(e)), k))
    cond = sp.Matrix([[sp.expand(de_t[i].subs(t, T1)).coeff(kk) for kk in k] for i in range(de_t.rows)])
    # every exponential in cond is e^{r} with r an integer multiple of T1: write it q^(r/T1), q = e^{T1},
    # so the conditions are rational in q and exact linear algebra over QQ(q) is fast
    q = sp.Symbol("q", positive=True)
    qmap = {}
    for e in cond.atoms(sp.exp):
        m = e.args[0] / T1
        if not m.is_integer:
            raise ValueError(f"exponential {e} is not a power of e^T1")
        qmap[e] = q ** int(m)
    cond = cond.xreplace(qmap).applyfunc(sp.cancel)
    null = DomainMatrix.from_Matrix(cond).to_field().nullspace().to_Matrix()
    if null.rows == 0:
        return {"found": False, "reason": "the conditions de(T1) = 0 have only the zero solution"}
    v = null.row(0).T
    v = (v / next(x for x in v if x != 0)).applyfunc(sp.factor)
    sub = dict(zip(k, v))
    de_T1_zero = (cond * v).applyfunc(sp.cancel) == sp.zeros(cond.rows, 1)
    qval = sp.exp(T1)
    ode_ok = (de_t.diff(t) - Abar * de_t - Bbar * b_t).applyfunc(sp.expand) == sp.zeros(de_t.rows, 1)  # for all k
    de_y = (de_t[n1:, :] - H * b_t).applyfunc(sp.expand)  # e_y = e2 - H Delta_y1, linear in k
    c = [rho[j] / sig[j] for j in range(p)]
    ey0_T1 = [(c[j] + rho[j] / sig[j]) * sp.exp(-sig[j] * T1) - rho[j] / sig[j] for j in range(p)]
    t_reach = [sp.log(1 + sig[j] * c[j] / rho[j]) / sig[j] for j in range(p)]
    bounds = [_sup_bound(de_y[j], T1, sub, {q: qval}) for j in range(p)]
    # eps: a power of ten below half the smallest ratio healthy margin / bound over the affected channels
    ratio = min(float(ey0_T1[j] / bounds[j]) for j in range(p) if bounds[j] != 0) / 2
    eps = sp.Rational(1, 10 ** max(0, ceil(-log10(ratio))))
    signs_kept = all(bool(eps * bounds[j] < sp.N(ey0_T1[j], 30)) for j in range(p))
    reaching_after_T1 = all(bool(t_reach[j] > T1) for j in range(p))
    bc = [float(sp.N(sp.cancel(sp.expand(b_t.subs(sub)).coeff(t, m)).subs(q, qval), 20)) for m in range(6)]
    grid = [float(T1) * i / 200 for i in range(201)]
    b_max = max(abs(sum(c * x ** m for m, c in enumerate(bc))) for x in grid)  # sampled, for the record only
    coeffs = [num(float(eps) * bc[m], 6) for m in range(1, 6)]
    return {"found": bool(de_T1_zero and ode_ok and signs_kept and reaching_after_T1),
            "T1_s": str(T1), "Delta_y1(t) on [0, T1]": f"{eps} * t (T1 - t) (k0 + k1 t + k2 t^2 + k3 t^3)",
            "k (exact, q = exp(T1))": [str(x) for x in v], "eps": str(eps), "Delta_y1 coefficients of t^1..t^5": coeffs,
            "max_abs_Delta_y1_sampled": num(float(eps) * b_max, 6),
            "healthy_e2(0) = rho/sigma": [str(x) for x in c], "t_reach_s": [num(float(x), 6) for x in t_reach],
            "healthy_e_y_at_T1 (minimum on [0,T1])": [num(float(x), 6) for x in ey0_T1],
            "bound_eps_de_y_on_[0,T1]": [num(float(eps * x), 6) for x in bounds],
            "de(T1) = 0 exactly": bool(de_T1_zero), "de solves the difference ODE": bool(ode_ok),
            "signs of e_y equal in both worlds": bool(signs_kept),
            "no channel slides before T1": bool(reaching_after_T1),
            "y differs": "y1(Delta) - y1(0) = Delta_y1 = eps b(t) != 0 on (0, T1) "
                         "(the plant is not attacked: Delta = 0)"}


# --------------------------------------------------------------------------- the claim

def check(ctx: Context):
    ext = _theorem_ext(ctx)
    if ext is None:
        raise ValueError(f"thm:undetectable is stated for the 4-output model with rel_speed; got {ctx.model.name}")
    vals = ctx.vals
    chosen_ok = tuple(ctx.chosen.order) == THEOREM_DESIGN[0] and ctx.chosen.h == THEOREM_DESIGN[1]
    nom, true = stealthy_class(ext, "nominal"), stealthy_class(ext, "true")
    extP = extend(cacc2_printed(), *THEOREM_DESIGN)
    nomP = stealthy_class(extP, "nominal")
    Dp, Y1 = printed_generator("printed")
    Do, _ = printed_generator("ours")
    items = {}
    names = ("Delta_(1) = Delta u", "Delta_(2) = Delta gap", "Delta_(3) = Delta v", "Delta_(4) = Delta a")
    for i, nm in enumerate(names):
        items[nm] = {"printed (eq. car_model signs)": str(sp.factor(Dp[i])),
                     "printed, read in our signs": str(sp.factor(Do[i])),
                     "derived nominal, printed signs": str(sp.factor(nomP.M[i, 0])),
                     "derived nominal, our signs": str(sp.factor(nom.M[i, 0])),
                     "derived true, our signs": str(sp.factor(true.M[i, 0])),
                     "printed = derived (printed signs)": sp.cancel(Dp[i] - nomP.M[i, 0]) == 0}
    unique = nom.kernel.cols == 0 and nom.compat.rows == 0 and true.kernel.cols == 0 and true.compat.rows == 0
    # dDelta_(2)/dt: derived +Delta_y1 in both conventions, printed -Delta_y1
    delta2_flipped = (nomP.M[1, 0] != 0 and sp.cancel(Dp[1] + nomP.M[1, 0]) == 0
                      and sp.cancel(Do[1] + nom.M[1, 0]) == 0)
    rest_ok = all(items[k]["printed = derived (printed signs)"] for k in (names[0], names[2], names[3]))
    # substitution with a concrete filtered ramp (exact)
    W = RAMP
    keys = ("dx0_zero", "ode_holds", "invariant")
    sub_true = substitution_check(ext, true.M * W, sp.Matrix([W]), vals, "true")
    sub_nom = substitution_check(ext, nom.M * W, sp.Matrix([W]), vals, "nominal")
    sub_nom_in_true = substitution_check(ext, nom.M * W, sp.Matrix([W]), vals, "true")
    sub_printed = substitution_check(extP, Dp * W, sp.Matrix([W]), vals, "nominal")
    res_nom_true = output_residual(ext, nom.M, sp.Matrix([1]), "true")
    res_printed = output_residual(extP, Dp, Y1, "nominal")
    res_nom_true_at_rtau1 = res_nom_true.subs(SYM.r_tau, 1).applyfunc(sp.cancel) == sp.zeros(ext.p, 1)
    # initial conditions: Delta_y1 = step satisfies statement 3 pointwise for t > 0 (Delta_(1) = 0,
    # dDelta_(2)/dt = Delta_y1 with the corrected sign) but is not stealthy
    step_check = substitution_check(ext, sp.Matrix([0, 1 / s ** 2, 0, 0]), sp.Matrix([1 / s]), vals, "true")
    rows = explicit_proof_rows()
    rows_slip = [k for k, v in rows["rows"].items() if not v["agree"]]
    second_ours = stealthy_second_derivative(ctx.nd.transformed)
    reach = reaching_counterexample(ctx)
    H_is_D = sp.Matrix(ext.H) == sp.Matrix(ext.D)
    # the class in (Delta_u, Delta y~) coordinates, design by design (the imitated world does not depend on T_y, h)
    ref = physical_generator(true)
    same = [d for d in ctx.space.designs
            if (lambda g: len(g) == 1 and len(ref) == 1 and _same_class(g[0], ref[0]))(
                physical_generator(stealthy_class(d.ext, "true")))]

    pre = [
        {"name": "the chosen design is the theorem's (T_y = [e2 e1 e3 e4], h = 3)", "holds": chosen_ok,
         "detail": f"chosen order {list(ctx.chosen.order)}, h = {ctx.chosen.h}"},
        {"name": "def:stealthy compares with the imitated healthy world (same u_a, noise, initial state)",
         "holds": True,
         "detail": "the only reading under which a nonzero Delta u can be stealthy; see lem:undetectable"},
        {"name": "eta the same in both worlds (statement 3 with tau_hat)", "holds": bool(sub_nom_in_true["invariant"]),
         "detail": "eta~ = (r_tau - 1)(u_{i-1} - a_{i-1}) depends on the true u_{i-1} and a_{i-1}, which the "
                   "attack changes relative to the imitated world; holds only for r_tau = 1"},
    ]
    evidence = {
        "design": {"order": list(ext.order), "h": ext.h, "y1": list(ext.y1), "y2": list(ext.y2)},
        "statement_3_items": items,
        "dDelta_(2)/dt sign flipped (printed -Delta_y1, derived +Delta_y1)": bool(delta2_flipped),
        "other items agree in the printed signs": bool(rest_ok),
        "1 => 3 (class unique: kernel empty, no compatibility condition)": bool(unique),
        "rank_G": true.rank,
        "proof_second_derivative_line_agrees (our signs)": bool(second_ours["agree"]),
        "proof_explicit_rows (printed signs)": rows,
        "substitution (W(s) = 1/(s^2 (2 s + 1)), filtered ramp)": {
            "true generator, true plant": {k: sub_true[k] for k in keys},
            "nominal generator, nominal plant (eta fixed)": {k: sub_nom[k] for k in keys},
            "nominal generator, true plant": {k: sub_nom_in_true[k] for k in keys}
            | {"residual(t)": sub_nom_in_true["residual"]},
            "printed statement 3, printed signs, nominal plant": {k: sub_printed[k] for k in keys}
            | {"residual(t)": sub_printed["residual"]},
            "Delta(t) true": sub_true["Delta(t)"], "dx(t) true": sub_true["dx(t)"]},
        "residual(s) per unit Delta_Y1: nominal generator in the true plant": [str(x) for x in res_nom_true],
        "nominal residual vanishes at r_tau = 1": bool(res_nom_true_at_rtau1),
        "residual(s) per unit Delta_Y1: printed statement 3 (printed signs, nominal plant)":
            [str(x) for x in res_printed],
        "initial conditions: Delta_y1 = 1 (step), Delta_(1) = 0, Delta_(2) = t": {
            "invariant": step_check["invariant"], "residual(t)": step_check["residual"]},
        "H = D (calH = I)": bool(H_is_D),
        "designs whose stealthy class (true plant, in Delta_u, Delta y~ coordinates) is this one":
            f"{len(same)} of {len(ctx.space.designs)}",
        "statement_2": {"1 => 2": "holds: the observer eq. (SMO) and eq. (EOI) are driven by (u_a, y) only; "
                                  "identical inputs and initial state give identical nu_fil",
                        "2 => 1 in ideal sliding on [0, inf) in both worlds": "holds: e_y = 0 and equal nu make "
                        "x_hat (hence y = x_hat_2 + c) identical",
                        "2 => 1 in general (reaching phase)": reach},
    }
    failures = {"statement 3 as printed is not stealthy": not sub_printed["invariant"],
                "tau_hat generator not stealthy in the true plant": not sub_nom_in_true["invariant"],
                "statement 3 without initial conditions admits seen attacks": not step_check["invariant"],
                "statement 2 does not imply statement 1": bool(reach.get("found"))}
    derived_ok = sub_true["invariant"] and sub_nom["invariant"] and unique
    verdict = "fails" if any(failures.values()) or not derived_ok else "holds"
    evidence["failures"] = failures
    summary = (f"Derived for T_y = [e2 e1 e3 e4], h = 3 (our signs): every stealthy attack is Delta u = "
               f"tau Delta_y1'' + Delta_y1', dDelta_(2)/dt = +Delta_y1, Delta_(3) = Delta_(4) = 0 with "
               f"Delta_y1(0) = Delta_y1'(0) = 0 (unique: {unique}, rank G = {true.rank}; exact substitution of a "
               f"filtered ramp: invariant = {sub_true['invariant']}; the same class for {len(same)} of "
               f"{len(ctx.space.designs)} designs: the data of the imitated world). Printed statement 3: "
               f"dDelta_(2)/dt = -Delta_y1 leaves the residual {res_printed[1]} on z_gap; with tau_hat it is "
               f"stealthy only while eta is held fixed, in the true plant the residual on rel_speed is "
               f"{res_nom_true[0]} (zero only for r_tau = 1), "
               f"so the attacker needs tau_{{i-1}}; the initial conditions are missing (a step Delta_y1 satisfies "
               f"the ODEs, residual {step_check['residual'][0]}). Statement 2: stealthy => nu_fil unchanged holds; "
               f"the converse " + ("fails: an attack on rel_speed during the observer's reaching phase leaves nu "
                                   "unchanged at every t while y changes." if reach.get("found")
                                   else "was not refuted by the reaching-phase construction."))
    errata = []
    if delta2_flipped:
        errata.append(erratum(
            "thm:undetectable/delta2_sign", "thm:undetectable (Theorem 4), statement 3",
            "dDelta_(2)/dt = -Delta y1", "dDelta_(2)/dt = +Delta y1 (with Delta_(2)(0) = 0), in either output "
            "sign convention (the proof itself writes +Delta y1)",
            f"stealthy_class (printed signs, tau_hat): Delta_(2) = {sp.factor(nomP.M[1, 0])} * Delta_Y1; the printed "
            f"form leaves the output residual {[str(x) for x in res_printed]} * Delta_Y1(s)"))
    if not sub_nom_in_true["invariant"] and sub_true["invariant"]:
        errata.append(erratum(
            "thm:undetectable/tau", "thm:undetectable (Theorem 4), statement 3",
            "Delta_(1) = -tau_hat_{i-1} Delta y1'' - Delta y1'",
            "Delta_(1) = -tau_{i-1} Delta y1'' - Delta y1' (true time constant; printed signs; ours: + both "
            "terms): with tau_hat the attack is stealthy only for the nominal model with eta held fixed",
            f"output residual of the tau_hat generator in the true plant: {[str(x) for x in res_nom_true]} "
            f"* Delta_Y1(s), zero iff r_tau = 1; exact substitution of W = 1/(s^2 (2s+1)): residual(t) = "
            f"{sub_nom_in_true['residual'][:2]}"))
    if not step_check["invariant"]:
        errata.append(erratum(
            "thm:undetectable/initial_conditions", "thm:undetectable (Theorem 4), statement 3",
            "no initial conditions", "Delta y1(0) = Delta y1'(0) = 0 and Delta_(2..4)(0) = 0 (dx(0) = 0)",
            f"Delta y1 = 1 (t >= 0), Delta_(1) = 0, Delta_(2) = t satisfy the (sign-corrected) ODEs for t > 0 "
            f"but the output residual is {step_check['residual']}; Delta y1'(0) != 0 would need an impulse in "
            f"Delta u (a_(i-1) of the imitated world jumps), excluded by ass:bound"))
    if rows_slip:
        errata.append(erratum(
            "thm:undetectable/proof_rows", "proof of thm:undetectable, the explicit system in x_{1,(5)}",
            "; ".join(f"{k} = {rows['rows'][k]['printed']}" for k in rows_slip),
            "; ".join(f"{k} = {rows['rows'][k]['derived']}" for k in rows_slip),
            "solved from the proof's own double-derivative identity (which is right: "
            f"{rows['second_derivative_line_agrees']}) with the witness x1 = [p_prev, a_prev, p, v, a], printed "
            "signs; the slips vanish with x15 = 0 ("
            f"{all(v['agree_at_dx1_5=0'] for v in rows['rows'].values())}), so the conclusion is unaffected"))
    if H_is_D:
        errata.append(erratum(
            "ssec:extended_sys/calH", "Sec. II-C (H = [calH; 0] of the extended system), used in lem:attack_est, "
            "lem:undetectable, thm:undetectable", "calH (never defined)",
            "calH = I_{p-h}: Delta y1 enters y_{i,1} = C_1 x~ + c_1 + Delta y1 + zeta_1 with unit gain, so H = D",
            "the output equation of y_{i,1} in Sec. II-C has Delta y1 with coefficient 1; platoon_smo.designer.extended "
            "builds H = D = [I_{p-h}; 0]"))
    if reach.get("found"):
        errata.append(erratum(
            "thm:undetectable/eoi_equivalence", "thm:undetectable (Theorem 4), statements 1 <=> 2 and the proof",
            "nu_fil(Delta, Delta y1, t) = nu_fil(0, 0, t) for all t implies stealthy (step: "
            "sgn(e_y(Delta)) - sgn(e_y(0)) = 0 => sgn(e_y(Delta)) = 0 => e_y(Delta) = e_y(0))",
            "stealthy => nu_fil unchanged; the converse holds only while both observers slide; sgn is not "
            "injective, so during the reaching phase an attack can change y without changing nu",
            f"exact counterexample (T1 = {reach['T1_s']} s, Delta_y1 = {reach['Delta_y1(t) on [0, T1]']}, "
            f"k = {reach['k (exact, q = exp(T1))']}, Delta = 0): de(T1) = 0 exactly, signs kept by a bound"))
    stmt = ("For the design y_{i,1} = y~(2) (h = 3), equivalent: 1) the attack is stealthy; 2) nu_fil is "
            "unchanged for all t; 3) Delta_(1) = -tau_hat Delta y1'' - Delta y1', dDelta_(2)/dt = -Delta y1, "
            "Delta_(3) = Delta_(4) = 0.")
    return claim(ctx, LABEL, verdict, stmt, summary, evidence, pre), errata
