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
* substitution (:func:`platoon_smo.proofs.stealthy.substitution_check`): for a concrete W(s), dx(t) is the exact
  inverse Laplace transform and is substituted into d(dx)/dt = A_e dx + F_e Delta, dx(0) = 0 and
  C_e dx = -H Delta_y1;
* the nominal generator in the true plant (:func:`platoon_smo.proofs.stealthy.output_residual`): not stealthy
  for r_tau != 1;
* statement 2 (EOI unchanged): 1 => 2 since the observer is driven by (u_a, y) only; 2 => 1 fails
  during the reaching phase (:func:`reaching_counterexample`, exact).

The class of every design whose observer exists (key "stealthy" of claims.json) is
:func:`platoon_smo.proofs.stealthy.stealthy_classes`; the Laplace machinery is :mod:`platoon_smo.proofs.laplace`.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from math import ceil, factorial, log10

import sympy as sp
from sympy.polys.matrices import DomainMatrix

from platoon_smo.designer.extended import extend
from platoon_smo.designer.model import SYM, cacc2_printed
from platoon_smo.designer.transform import Transformed, selection_family

from ..derive import stealthy_second_derivative
from ..laplace import inverse_laplace, resolvent, s, t
from ..stealthy import (
    THEOREM_DESIGN,
    output_residual,
    physical_generator,
    same_class,
    stealthy_class,
    substitution_check,
    theorem_ext,
)
from ._base import Context, Evidence, erratum, num, precondition, record

__all__ = ["LABEL", "STATEMENT", "APPLIED_IN", "ERRATA", "UndetectableEvidence", "derive", "verdict", "check",
           "RAMP", "ROWS", "ITEMS", "FAILURES", "explicit_proof_rows", "printed_generator", "reaching_counterexample"]

LABEL = "thm:undetectable"

#: why the claim is checked only for the paper's y~ = [gap, rel_speed, v, a] (verdict "not-applicable" else)
PAPER_MODEL_ONLY = ('the theorem is stated for the design y1 = y~(2), h = 3 of the 4-output model (Delta_(3) = '
                    'Delta_(4) = 0 are its v_i and a_i)')

STATEMENT = ("For the design y_{i,1} = y~(2) (h = 3), equivalent: 1) the attack is stealthy; 2) nu_fil is "
             "unchanged for all t; 3) Delta_(1) = -tau_hat Delta y1'' - Delta y1', dDelta_(2)/dt = -Delta y1, "
             "Delta_(3) = Delta_(4) = 0.")

#: where the toolkit applies the result (corrected: true tau_{i-1}, +Delta y1, initial conditions)
APPLIED_IN = (("proofs/stealthy.py", "stealthy_attack"), ("attack/model.py", "generator"),
              ("simulation/scenarios.py", "build_scenario"), ("simulation/checks.py", "stealthy_equality_check"))

#: the errata this claim can report
ERRATA = ("thm:undetectable/delta2_sign", "thm:undetectable/tau", "thm:undetectable/initial_conditions",
          "thm:undetectable/proof_rows", "ssec:extended_sys/calH", "thm:undetectable/eoi_equivalence")

#: the items of statement 3: key -> in words
ITEMS = {"Delta_1": "Delta_(1) = Delta u", "Delta_2": "Delta_(2) = Delta gap", "Delta_3": "Delta_(3) = Delta v",
         "Delta_4": "Delta_(4) = Delta a"}

#: the rows of the explicit system in the proof: key -> the unknown
ROWS = {"ddDelta_y1": "Delta_y1''", "dDelta_2": "dDelta_(2)/dt", "dDelta_3": "dDelta_(3)/dt",
        "dDelta_4": "dDelta_(4)/dt"}

#: the ways the statement fails: key of evidence.failures -> in words
FAILURES = {"printed_not_stealthy": "statement 3 as printed is not stealthy",
            "tau_hat_not_stealthy": "tau_hat generator not stealthy in the true plant",
            "missing_initial_conditions": "statement 3 without initial conditions admits seen attacks",
            "s2_not_implies_s1": "statement 2 does not imply statement 1"}

#: the keys of reaching_counterexample(...) -> in words
REACHING_NOTES = {"Delta_y1_t": "Delta_y1(t) on [0, T1]", "k": "k (exact, q = exp(T1))",
                  "Delta_y1_coefficients": "Delta_y1 coefficients of t^1..t^5",
                  "healthy_e2_0": "healthy_e2(0) = rho/sigma",
                  "healthy_e_y_at_T1": "healthy_e_y_at_T1 (minimum on [0,T1])",
                  "bound_eps_de_y": "bound of eps |de_y| on [0,T1]", "de_T1_zero": "de(T1) = 0 exactly",
                  "de_solves_ode": "de solves the difference ODE", "signs_equal": "signs of e_y equal in both worlds",
                  "no_early_sliding": "no channel slides before T1"}

#: W(s) of the substitution check: a ramp of slope 1 filtered by 1/(2 s + 1) (w(0) = w'(0) = 0)
RAMP = 1 / (s ** 2 * (2 * s + 1))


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
    Returns derived and printed right-hand sides (printed convention by default, as the proof is written),
    keyed by :data:`ROWS` (the unknowns as :data:`ROWS` names them in words).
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
    names = dict(zip((ddy, d2, d3, d4), ROWS))
    readable = {D1: sp.Symbol("Delta_(1)"), y1: sp.Symbol("Delta_y1"), dy1: sp.Symbol("Delta_y1'"),
                x5: sp.Symbol("x15"), ti: sp.Symbol("tau_i")}
    to_hat = {SYM.r_tau: sp.Symbol("tau_hat") / SYM.tau_prev}
    show = lambda e: str(sp.expand(sp.expand(e).subs(to_hat)).xreplace(readable))  # noqa: E731
    rows = {}
    for k, nm in names.items():
        der = sp.factor(sol[k])
        rows[nm] = {"derived": show(der), "printed": show(printed[k]),
                    "agree": sp.simplify(der - printed[k]) == 0,
                    "agree_at_dx15_zero": sp.simplify((der - printed[k]).subs(x5, 0)) == 0}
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

    Returns "found" and the construction; :data:`REACHING_NOTES` says what each key means.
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
            "T1_s": str(T1), "Delta_y1_t": f"{eps} * t (T1 - t) (k0 + k1 t + k2 t^2 + k3 t^3)",
            "k": [str(x) for x in v], "eps": str(eps), "Delta_y1_coefficients": coeffs,
            "max_abs_Delta_y1_sampled": num(float(eps) * b_max, 6),
            "healthy_e2_0": [str(x) for x in c], "t_reach_s": [num(float(x), 6) for x in t_reach],
            "healthy_e_y_at_T1": [num(float(x), 6) for x in ey0_T1],
            "bound_eps_de_y": [num(float(eps * x), 6) for x in bounds],
            "de_T1_zero": bool(de_T1_zero), "de_solves_ode": bool(ode_ok),
            "signs_equal": bool(signs_kept), "no_early_sliding": bool(reaching_after_T1),
            "y_differs": "y1(Delta) - y1(0) = Delta_y1 = eps b(t) != 0 on (0, T1) "
                         "(the plant is not attacked: Delta = 0)"}


# --------------------------------------------------------------------------- the claim

_ITEM_FIELDS = {"printed": "printed (eq. car_model signs)", "printed_ours": "printed, read in our signs",
                "nominal_printed": "derived nominal, printed signs", "nominal_ours": "derived nominal, our signs",
                "true_ours": "derived true, our signs", "printed_equals_derived": "printed = derived (printed signs)"}
_SUB = {"true_in_true": "true generator, true plant", "nominal_in_nominal": "nominal generator, nominal plant "
        "(eta fixed)", "nominal_in_true": "nominal generator, true plant",
        "printed_in_nominal": "printed statement 3, printed signs, nominal plant"}
_SUB_KEYS = ("dx0_zero", "ode_holds", "invariant")


@dataclass(frozen=True, repr=False)
class UndetectableEvidence(Evidence):
    """What `thm:undetectable`'s verdict and text are computed from (the theorem's design, every design)."""

    NOTES = {
        "delta2_sign_flipped": "dDelta_(2)/dt sign flipped (printed -Delta_y1, derived +Delta_y1)",
        "other_items_agree": "other items agree in the printed signs",
        "class_unique": "1 => 3 (class unique: kernel empty, no compatibility condition)",
        "proof_second_derivative_agrees": "proof_second_derivative_line_agrees (our signs)",
        "proof_explicit_rows": "the explicit system of the proof (printed signs), rows: "
                               + "; ".join(f"{k} = {v}" for k, v in ROWS.items()),
        "substitution": "exact substitution of W(s) = 1/(s^2 (2 s + 1)), a filtered ramp",
        **{f"substitution.{k}": v for k, v in _SUB.items()},
        "residual_nominal_in_true": "residual(s) per unit Delta_Y1: nominal generator in the true plant",
        "nominal_residual_zero_at_r_tau_1": "nominal residual vanishes at r_tau = 1",
        "residual_printed": "residual(s) per unit Delta_Y1: printed statement 3 (printed signs, nominal plant)",
        "step_without_initial_conditions": "initial conditions: Delta_y1 = 1 (step), Delta_(1) = 0, Delta_(2) = t",
        "H_equals_D": "H = D (calH = I)",
        "designs_with_this_class": "designs whose stealthy class (true plant, in Delta_u, Delta y~ coordinates) "
                                   "is this one",
        "statement_2.s1_implies_s2": "1 => 2", "statement_2.s2_implies_s1_sliding": "2 => 1 in ideal sliding on "
                                                                                  "[0, inf) in both worlds",
        "statement_2.s2_implies_s1_reaching": "2 => 1 in general (reaching phase)",
        **{f"statement_2.s2_implies_s1_reaching.{k}": v for k, v in REACHING_NOTES.items()},
        **{f"statement_3_items.{k}": v for k, v in ITEMS.items()},
        **{f"statement_3_items.Delta_1.{k}": v for k, v in _ITEM_FIELDS.items()},
        **{f"failures.{k}": v for k, v in FAILURES.items()},
    }

    design: dict  #: order, h, y1, y2 of the theorem's design
    chosen: tuple  #: (order, h) of ctx.chosen
    items: dict  #: statement 3 item by item (ITEMS keys)
    unique: bool  #: the class is unique (no kernel, no compatibility condition) for both plants
    delta2_flipped: bool  #: derived dDelta_(2)/dt = +Delta_y1, printed -Delta_y1
    rank: int  #: rank G(s) of the true-plant class
    nomP_delta2: sp.Expr  #: Delta_(2) of the nominal class in the printed signs, per unit Delta_Y1
    second_agrees: bool  #: the proof's double-derivative line agrees (our signs)
    rows: dict  #: explicit_proof_rows()
    sub: dict  #: _SUB keys -> substitution_check(...) with W = RAMP
    res_nom_true: sp.Matrix  #: output residual of the nominal generator in the true plant
    res_nom_true_rtau1: bool  #: ... vanishes at r_tau = 1
    res_printed: sp.Matrix  #: output residual of the printed statement 3 (printed signs, nominal plant)
    step: dict  #: substitution_check of a step Delta_y1 with the ODEs of statement 3
    H_is_D: bool
    n_same: int  #: designs whose stealthy class is this one
    n_designs: int
    reach: dict  #: reaching_counterexample(ctx)

    @property
    def rest_ok(self) -> bool:
        """Items 1, 3, 4 agree with the derivation in the printed signs."""
        return all(self.items[k]["printed_equals_derived"] for k in ("Delta_1", "Delta_3", "Delta_4"))

    @property
    def rows_slip(self) -> list[str]:
        """Rows of the proof's explicit system that disagree with the derivation."""
        return [k for k, v in self.rows["rows"].items() if not v["agree"]]

    @property
    def failures(self) -> dict[str, bool]:
        """FAILURES key -> whether the statement fails that way."""
        return {"printed_not_stealthy": not self.sub["printed_in_nominal"]["invariant"],
                "tau_hat_not_stealthy": not self.sub["nominal_in_true"]["invariant"],
                "missing_initial_conditions": not self.step["invariant"],
                "s2_not_implies_s1": bool(self.reach.get("found"))}

    def to_json(self) -> dict:
        sub = self.sub
        return self.with_notes({
            "design": self.design, "statement_3_items": self.items,
            "delta2_sign_flipped": bool(self.delta2_flipped), "other_items_agree": bool(self.rest_ok),
            "class_unique": bool(self.unique), "rank_G": self.rank,
            "proof_second_derivative_agrees": bool(self.second_agrees), "proof_explicit_rows": self.rows,
            "substitution": {
                "true_in_true": {k: sub["true_in_true"][k] for k in _SUB_KEYS},
                "nominal_in_nominal": {k: sub["nominal_in_nominal"][k] for k in _SUB_KEYS},
                "nominal_in_true": {k: sub["nominal_in_true"][k] for k in _SUB_KEYS}
                | {"residual_t": sub["nominal_in_true"]["residual"]},
                "printed_in_nominal": {k: sub["printed_in_nominal"][k] for k in _SUB_KEYS}
                | {"residual_t": sub["printed_in_nominal"]["residual"]},
                "Delta_t_true": sub["true_in_true"]["Delta_t"], "dx_t_true": sub["true_in_true"]["dx_t"]},
            "residual_nominal_in_true": [str(x) for x in self.res_nom_true],
            "nominal_residual_zero_at_r_tau_1": bool(self.res_nom_true_rtau1),
            "residual_printed": [str(x) for x in self.res_printed],
            "step_without_initial_conditions": {"invariant": self.step["invariant"],
                                                "residual_t": self.step["residual"]},
            "H_equals_D": bool(self.H_is_D),
            "designs_with_this_class": f"{self.n_same} of {self.n_designs}",
            "statement_2": {"s1_implies_s2": "holds: the observer eq. (SMO) and eq. (EOI) are driven by (u_a, y) "
                                             "only; identical inputs and initial state give identical nu_fil",
                            "s2_implies_s1_sliding": "holds: e_y = 0 and equal nu make x_hat (hence y = x_hat_2 + c) "
                                                     "identical",
                            "s2_implies_s1_reaching": self.reach},
            "failures": self.failures,
        })


def _items(Dp, Do, nomP, nom, true) -> dict:
    """Statement 3 item by item: printed (both sign conventions) against the derived classes."""
    return {k: {"printed": str(sp.factor(Dp[i])), "printed_ours": str(sp.factor(Do[i])),
                "nominal_printed": str(sp.factor(nomP.M[i, 0])), "nominal_ours": str(sp.factor(nom.M[i, 0])),
                "true_ours": str(sp.factor(true.M[i, 0])),
                "printed_equals_derived": sp.cancel(Dp[i] - nomP.M[i, 0]) == 0}
            for i, k in enumerate(ITEMS)}


def derive(ctx: Context) -> UndetectableEvidence:
    """The classes derived per plant and sign convention, the substitutions, the proof's rows, the reaching phase."""
    ext = theorem_ext(ctx.model)
    if ext is None:
        raise ValueError(f"thm:undetectable is stated for the 4-output model with rel_speed; got {ctx.model.name}")
    vals = ctx.vals
    nom, true = stealthy_class(ext, "nominal"), stealthy_class(ext, "true")
    extP = extend(cacc2_printed(), *THEOREM_DESIGN)
    nomP = stealthy_class(extP, "nominal")
    Dp, Y1 = printed_generator("printed")
    Do, _ = printed_generator("ours")
    W = RAMP  # substitution with a concrete filtered ramp (exact)
    sub = {"true_in_true": substitution_check(ext, true.M * W, sp.Matrix([W]), vals, "true"),
           "nominal_in_nominal": substitution_check(ext, nom.M * W, sp.Matrix([W]), vals, "nominal"),
           "nominal_in_true": substitution_check(ext, nom.M * W, sp.Matrix([W]), vals, "true"),
           "printed_in_nominal": substitution_check(extP, Dp * W, sp.Matrix([W]), vals, "nominal")}
    res_nom_true = output_residual(ext, nom.M, sp.Matrix([1]), "true")
    # the class in (Delta_u, Delta y~) coordinates, design by design (the imitated world does not depend on T_y, h)
    ref = physical_generator(true)
    same = [d for d in ctx.space.designs
            if (lambda g: len(g) == 1 and len(ref) == 1 and same_class(g[0], ref[0]))(
                physical_generator(stealthy_class(d.ext, "true")))]
    return UndetectableEvidence(
        design={"order": list(ext.order), "h": ext.h, "y1": list(ext.y1), "y2": list(ext.y2)},
        chosen=(tuple(ctx.chosen.order), ctx.chosen.h), items=_items(Dp, Do, nomP, nom, true),
        unique=nom.kernel.cols == 0 and nom.compat.rows == 0 and true.kernel.cols == 0 and true.compat.rows == 0,
        # dDelta_(2)/dt: derived +Delta_y1 in both conventions, printed -Delta_y1
        delta2_flipped=(nomP.M[1, 0] != 0 and sp.cancel(Dp[1] + nomP.M[1, 0]) == 0
                        and sp.cancel(Do[1] + nom.M[1, 0]) == 0),
        rank=true.rank, nomP_delta2=sp.factor(nomP.M[1, 0]),
        second_agrees=bool(stealthy_second_derivative(ctx.nd.transformed)["agree"]), rows=explicit_proof_rows(),
        sub=sub, res_nom_true=res_nom_true,
        res_nom_true_rtau1=res_nom_true.subs(SYM.r_tau, 1).applyfunc(sp.cancel) == sp.zeros(ext.p, 1),
        res_printed=output_residual(extP, Dp, Y1, "nominal"),
        # initial conditions: Delta_y1 = step satisfies statement 3 pointwise for t > 0 (Delta_(1) = 0,
        # dDelta_(2)/dt = Delta_y1 with the corrected sign) but is not stealthy
        step=substitution_check(ext, sp.Matrix([0, 1 / s ** 2, 0, 0]), sp.Matrix([1 / s]), vals, "true"),
        H_is_D=sp.Matrix(ext.H) == sp.Matrix(ext.D), n_same=len(same), n_designs=len(ctx.space.designs),
        reach=reaching_counterexample(ctx))


def verdict(ev: UndetectableEvidence) -> str:
    """'fails' on any failure of the statement or of the derived class, else 'holds'."""
    derived_ok = ev.sub["true_in_true"]["invariant"] and ev.sub["nominal_in_nominal"]["invariant"] and ev.unique
    return "fails" if any(ev.failures.values()) or not derived_ok else "holds"


def preconditions(ev: UndetectableEvidence) -> list[dict]:
    """The design the theorem is stated for, and the reading of def:stealthy."""
    return [
        precondition("chosen_is_theorem_design", "the chosen design is the theorem's (T_y = [e2 e1 e3 e4], h = 3)",
                     ev.chosen == (THEOREM_DESIGN[0], THEOREM_DESIGN[1]),
                     f"chosen order {list(ev.chosen[0])}, h = {ev.chosen[1]}"),
        precondition("imitated_world", "def:stealthy compares with the imitated healthy world (same u_a, noise, "
                     "initial state)", True,
                     "the only reading under which a nonzero Delta u can be stealthy; see lem:undetectable"),
        precondition("eta_shared", "eta the same in both worlds (statement 3 with tau_hat)",
                     bool(ev.sub["nominal_in_true"]["invariant"]),
                     "eta~ = (r_tau - 1)(u_{i-1} - a_{i-1}) depends on the true u_{i-1} and a_{i-1}, which the "
                     "attack changes relative to the imitated world; holds only for r_tau = 1"),
    ]


def summary(ev: UndetectableEvidence) -> str:
    """The derived class and the four ways the printed statement fails, in words."""
    return (f"Derived for T_y = [e2 e1 e3 e4], h = 3 (our signs): every stealthy attack is Delta u = "
            f"tau Delta_y1'' + Delta_y1', dDelta_(2)/dt = +Delta_y1, Delta_(3) = Delta_(4) = 0 with "
            f"Delta_y1(0) = Delta_y1'(0) = 0 (unique: {ev.unique}, rank G = {ev.rank}; exact substitution of a "
            f"filtered ramp: invariant = {ev.sub['true_in_true']['invariant']}; the same class for {ev.n_same} of "
            f"{ev.n_designs} designs: the data of the imitated world). Printed statement 3: "
            f"dDelta_(2)/dt = -Delta_y1 leaves the residual {ev.res_printed[1]} on z_gap; with tau_hat it is "
            f"stealthy only while eta is held fixed, in the true plant the residual on rel_speed is "
            f"{ev.res_nom_true[0]} (zero only for r_tau = 1), "
            f"so the attacker needs tau_{{i-1}}; the initial conditions are missing (a step Delta_y1 satisfies "
            f"the ODEs, residual {ev.step['residual'][0]}). Statement 2: stealthy => nu_fil unchanged holds; "
            f"the converse " + ("fails: an attack on rel_speed during the observer's reaching phase leaves nu "
                                "unchanged at every t while y changes." if ev.reach.get("found")
                                else "was not refuted by the reaching-phase construction."))


def errata(ev: UndetectableEvidence) -> list[dict]:
    """The sign of dDelta_(2)/dt, tau, the initial conditions, the proof's rows, calH and statement 2."""
    out, sub, rows, reach = [], ev.sub, ev.rows, ev.reach
    if ev.delta2_flipped:
        out.append(erratum(
            "thm:undetectable/delta2_sign", "thm:undetectable (Theorem 4), statement 3",
            "dDelta_(2)/dt = -Delta y1", "dDelta_(2)/dt = +Delta y1 (with Delta_(2)(0) = 0), in either output "
            "sign convention (the proof itself writes +Delta y1)",
            f"stealthy_class (printed signs, tau_hat): Delta_(2) = {ev.nomP_delta2} * Delta_Y1; the printed "
            f"form leaves the output residual {[str(x) for x in ev.res_printed]} * Delta_Y1(s)"))
    if not sub["nominal_in_true"]["invariant"] and sub["true_in_true"]["invariant"]:
        out.append(erratum(
            "thm:undetectable/tau", "thm:undetectable (Theorem 4), statement 3",
            "Delta_(1) = -tau_hat_{i-1} Delta y1'' - Delta y1'",
            "Delta_(1) = -tau_{i-1} Delta y1'' - Delta y1' (true time constant; printed signs; ours: + both "
            "terms): with tau_hat the attack is stealthy only for the nominal model with eta held fixed",
            f"output residual of the tau_hat generator in the true plant: {[str(x) for x in ev.res_nom_true]} "
            f"* Delta_Y1(s), zero iff r_tau = 1; exact substitution of W = 1/(s^2 (2s+1)): residual(t) = "
            f"{sub['nominal_in_true']['residual'][:2]}"))
    if not ev.step["invariant"]:
        out.append(erratum(
            "thm:undetectable/initial_conditions", "thm:undetectable (Theorem 4), statement 3",
            "no initial conditions", "Delta y1(0) = Delta y1'(0) = 0 and Delta_(2..4)(0) = 0 (dx(0) = 0)",
            f"Delta y1 = 1 (t >= 0), Delta_(1) = 0, Delta_(2) = t satisfy the (sign-corrected) ODEs for t > 0 "
            f"but the output residual is {ev.step['residual']}; Delta y1'(0) != 0 would need an impulse in "
            f"Delta u (a_(i-1) of the imitated world jumps), excluded by ass:bound"))
    if ev.rows_slip:
        out.append(erratum(
            "thm:undetectable/proof_rows", "proof of thm:undetectable, the explicit system in x_{1,(5)}",
            "; ".join(f"{ROWS[k]} = {rows['rows'][k]['printed']}" for k in ev.rows_slip),
            "; ".join(f"{ROWS[k]} = {rows['rows'][k]['derived']}" for k in ev.rows_slip),
            "solved from the proof's own double-derivative identity (which is right: "
            f"{rows['second_derivative_line_agrees']}) with the witness x1 = [p_prev, a_prev, p, v, a], printed "
            "signs; the slips vanish with x15 = 0 ("
            f"{all(v['agree_at_dx15_zero'] for v in rows['rows'].values())}), so the conclusion is unaffected"))
    if ev.H_is_D:
        out.append(erratum(
            "ssec:extended_sys/calH", "Sec. II-C (H = [calH; 0] of the extended system), used in lem:attack_est, "
            "lem:undetectable, thm:undetectable", "calH (never defined)",
            "calH = I_{p-h}: Delta y1 enters y_{i,1} = C_1 x~ + c_1 + Delta y1 + zeta_1 with unit gain, so H = D",
            "the output equation of y_{i,1} in Sec. II-C has Delta y1 with coefficient 1; "
            "platoon_smo.designer.extended builds H = D = [I_{p-h}; 0]"))
    if reach.get("found"):
        out.append(erratum(
            "thm:undetectable/eoi_equivalence", "thm:undetectable (Theorem 4), statements 1 <=> 2 and the proof",
            "nu_fil(Delta, Delta y1, t) = nu_fil(0, 0, t) for all t implies stealthy (step: "
            "sgn(e_y(Delta)) - sgn(e_y(0)) = 0 => sgn(e_y(Delta)) = 0 => e_y(Delta) = e_y(0))",
            "stealthy => nu_fil unchanged; the converse holds only while both observers slide; sgn is not "
            "injective, so during the reaching phase an attack can change y without changing nu",
            f"exact counterexample (T1 = {reach['T1_s']} s, Delta_y1 = {reach['Delta_y1_t']}, "
            f"k = {reach['k']}, Delta = 0): de(T1) = 0 exactly, signs kept by a bound"))
    return out


def headline(ev: UndetectableEvidence) -> str:
    """The verdict in one line (the verdict table of claims.md)."""
    bad = [FAILURES[k] for k, v in ev.failures.items() if v]
    if bad:
        return (f"{len(bad)} failures, e.g. {bad[0]}; the derived class (dDelta_(2)/dt = +Delta_y1, zero initial "
                "conditions) is stealthy.")
    return "Every stealthy attack is of the printed form."


def corrected(ev: UndetectableEvidence) -> dict:
    """The derived class of stealthy attacks (our signs, with initial conditions), checked by substitution."""
    ok = bool(ev.sub["true_in_true"]["invariant"] and ev.sub["nominal_in_nominal"]["invariant"] and ev.unique)
    return {"holds": ok,
            "form": "Delta u = tau Delta_y1'' + Delta_y1', dDelta_(2)/dt = +Delta_y1, Delta_(3) = Delta_(4) = 0, "
                    "Delta_y1(0) = Delta_y1'(0) = 0 (tau_{i-1} known to the attacker)"}


def check(ctx: Context):
    """The claim record of `thm:undetectable` and its errata: :func:`derive`, then everything else from the evidence."""
    return record(ctx, sys.modules[__name__])
