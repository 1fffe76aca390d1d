"""`prop:err_bounds` (Lemma 1): the healthy bounds on e1, e2 and de2/dt, and the condition on rho.

Symbols: A11, A12, A21, A22, E1, E2, F2, D of eq. (SMO_system) for the chosen design's selection witness;
e1_tilde >= |e1|, e2_bar0, e2dot_bar / e2dot_under the bounds of the lemma.  The printed bounds are tested
against the chosen design (A11 singular, noise drives a zero pole) and two counterexamples
(:func:`counterexample_non_metzler`, :func:`counterexample_e2dot`); the corrected forms are
:mod:`platoon_smo.proofs.bounds`.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np
import sympy as sp

from platoon_smo.common.numbers import show
from platoon_smo.designer.assumptions import pair_poles

from ..bounds import e1_bound, threshold_constants
from ..derive import reachability_rate
from ._base import Context, Evidence, erratum, fmt, num, precondition, record

__all__ = ["LABEL", "STATEMENT", "APPLIED_IN", "ERRATA", "ErrBoundsEvidence", "derive", "verdict", "check",
           "counterexample_non_metzler", "counterexample_e2dot", "VIOLATIONS"]

LABEL = "prop:err_bounds"

STATEMENT = ("Under ass:bound and ass:polesE and a lower bound on rho, the healthy observer errors satisfy "
             "explicit bounds on e1 (through A11^-1), |e2| <= zeta1_bar, and upper/lower bounds on |de2/dt| "
             "while sliding, with sgn(de2/dt) = -sgn(e_y).")

#: where the toolkit applies the result (in its corrected form)
APPLIED_IN = (("proofs/bounds.py", "e1_bound"), ("proofs/bounds.py", "threshold_constants"),
              ("codegen/bundle.py", "default_config"))

#: the errata this claim can report
ERRATA = ("prop:err_bounds/e1_bound", "prop:err_bounds/e2dot_lower", "prop:err_bounds/e2dot_upper",
          "prop:err_bounds/dims", "prop:err_bounds/zeta_dot")

#: the ways the printed statement is violated: key of evidence.printed_statement_violations -> in words
VIOLATIONS = {
    "A11_singular": "A11 singular (the printed bound inverts A11)",
    "e1_bound_unbounded": "e1 bound grows without limit (zero eigenvalue of A11 driven by noise)",
    "e1_bound_non_metzler": "printed e1 bound violated for a non-Metzler A11",
    "e2dot_lower_violated": "printed lower |de2/dt| bound violated",
    "e2dot_upper_violated": "printed upper |de2/dt| bound violated",
}


def counterexample_non_metzler() -> dict:
    """de/dt = A e + w, A = [[-1, -1], [0, -1]], w = [0, -1] (|w| <= w_bar = [0, 1]), e(0) = 0.

    The printed upper bound -A^{-1}(I - e^{A t}) w_bar = int_0^t e^{A s} ds w_bar has first entry
    -(1 - (1 + t) e^{-t}) < 0, but e_1(t) = 1 - (1 + t) e^{-t} > 0: the printed form is not a bound.
    Returns "A", "e1_t" (e_1(t)), "printed_upper_t" (the printed bound's first entry) and "violated_at_t1".
    """
    t, u = sp.symbols("t u", positive=True)
    A = sp.Matrix([[-1, -1], [0, -1]])
    eAt = sp.exp(-u) * sp.Matrix([[1, -u], [0, 1]])
    if sp.simplify(sp.diff(eAt, u) - A * eAt) != sp.zeros(2, 2):  # pragma: no cover - identity check
        raise AssertionError("e^{A u} wrong")
    w, wbar = sp.Matrix([0, -1]), sp.Matrix([0, 1])
    e = (eAt * w).applyfunc(lambda x: sp.integrate(x, (u, 0, t)))
    printed = (-A.inv() * (sp.eye(2) - eAt.subs(u, t)) * wbar).applyfunc(sp.simplify)
    return {"A": fmt(A), "e1_t": str(sp.simplify(e[0])), "printed_upper_t": str(sp.simplify(printed[0])),
            "violated_at_t1": bool(sp.N(e[0].subs(t, 1)) > sp.N(printed[0].subs(t, 1)))}


def counterexample_e2dot(ctx: Context) -> dict:
    """Chosen design, Table 1, t = 0, e1(0) = +-2 on a_{i-1}, sliding (e2 = zeta_1 on rel_speed).

    The rel_speed row of eq. (SMO_err_dyn): de2/dt = (e_aprev - e_a) - e2 + zeta_1 + nu (A22 row 0 = 0,
    A22^s = -1, A22^{-s} = +1, E2, F2 rows 0 = 0), so |de2/dt| = |2 -/+ rho|.  Keys "e1_aprev_plus_2" and
    "e1_aprev_minus_2" (e1(0) = +2 and -2 on a_{i-1}).
    """
    nd = ctx.nd
    rho = float(nd.rho[0])
    zb = float(nd.zeta1_bar[0])
    a21 = nd.A21[0]
    out = {}
    for sign in (+1, -1):
        e1 = np.zeros(nd.A11.shape[0])
        e1[1] = 2.0 * sign  # a_prev is x1[1] of the witness [p_prev, a_prev, p, v, a]
        # printed bounds at t = 0: e1_bar = e1_under = e1(0)
        A22ms = nd.A22 - nd.A22s
        noise = (abs(A22ms[0, 0]) + abs(nd.A22s[0, 0])) * zb + float(np.abs(nd.E2[0]) @ nd.eta_bar)
        printed_lower = float(np.abs(a21) @ e1) - noise + rho
        printed_upper = float(np.abs(a21) @ e1) + noise + rho
        # realisable while sliding: e2 = zeta (e_y = 0), any zeta in [-zb, zb]; nu = -rho sgn(e_y) = -+rho
        vals = []
        for nu in (rho, -rho):
            for zeta in (-zb, 0.0, zb):
                de2 = float(a21 @ e1) + nd.A22s[0, 0] * zeta + A22ms[0, 0] * zeta + nu
                vals.append(abs(de2))
        key = "e1_aprev_plus_2" if sign > 0 else "e1_aprev_minus_2"
        out[key] = {"printed_lower": num(printed_lower), "printed_upper": num(printed_upper),
                    "realisable_min": num(min(vals)), "realisable_max": num(max(vals)),
                    "lower_violated": bool(min(vals) < printed_lower),
                    "upper_violated": bool(max(vals) > printed_upper)}
    return out


@dataclass(frozen=True, repr=False)
class ErrBoundsEvidence(Evidence):
    """What `prop:err_bounds`' verdict and text are computed from (chosen design, Table 1)."""

    NOTES = {"e1_bound_growth.noise_poles": "poles of (A11, [A12 D, E1]): the noise drive of e1",
             **{f"printed_statement_violations.{k}": v for k, v in VIOLATIONS.items()}}
    DATA_MAPS = ("A11_eigenvalues",)

    witness: tuple  #: x1 of the selection witness T
    order: tuple  #: y order of the chosen design
    det: sp.Expr  #: det(A11), exact
    eig: dict  #: eigenvalues of A11 (text) -> multiplicity
    noise_poles: object  #: PairPoles of (A11, [A12 D, E1])
    b20: np.ndarray  #: corrected e1_tilde at 20 s
    b40: np.ndarray  #: ... at 40 s
    polesE: object  #: PairPoles of (A11, E1) of the witness (ass:polesE)
    bounds_ok: bool  #: ass:bound: finite non-negative Delta_bar, eta_bar, zeta1_bar
    bounds: dict  #: {"Delta_bar", "eta_bar", "zeta1_bar"}
    cx_non_metzler: dict  #: counterexample_non_metzler()
    cx_e2dot: dict  #: counterexample_e2dot(ctx)
    reach: dict  #: platoon_smo.proofs.derive.reachability_rate
    horizon_ok: float  #: longest horizon on which the healthy rho condition holds
    tc: object  #: ThresholdConstants at the params file's horizon
    tc_short: object  #: ThresholdConstants at min(1 s, horizon_ok / 2)

    @property
    def slope(self) -> np.ndarray:
        """Growth of the corrected e1 bound per second between 20 s and 40 s."""
        return (self.b40 - self.b20) / 20.0

    @property
    def unbounded(self) -> bool:
        """A pole of the noise drive of e1 off the open left half-plane: e1 grows without limit."""
        return self.noise_poles.verdict is False

    @property
    def violations(self) -> dict[str, bool]:
        """Key of :data:`VIOLATIONS` -> whether the printed statement is violated that way."""
        return {"A11_singular": self.det == 0, "e1_bound_unbounded": self.unbounded,
                "e1_bound_non_metzler": bool(self.cx_non_metzler["violated_at_t1"]),
                "e2dot_lower_violated": any(v["lower_violated"] for v in self.cx_e2dot.values()),
                "e2dot_upper_violated": any(v["upper_violated"] for v in self.cx_e2dot.values())}

    def to_json(self) -> dict:
        tc, tc_ok, slope = self.tc, self.tc_short, self.slope
        return self.with_notes({
            "A11_det": str(self.det), "A11_eigenvalues": self.eig,
            "e1_bound_growth": {"x1": [str(w) for w in self.witness],
                                "noise_poles": [str(p) for p in self.noise_poles.poles],
                                "all_in_open_LHP": self.noise_poles.verdict,
                                "e1_tilde_20s": num(self.b20), "e1_tilde_40s": num(self.b40),
                                "slope_per_s_20_40": num(slope),
                                "consequence": (f"a constant admissible noise drives e1 without limit; the bound "
                                                f"grows by up to {num(float(slope.max()))} per s on "
                                                f"{self.witness[int(np.argmax(slope))]}"
                                                if self.unbounded else "bounded")},
            "corrected_e1_bound": "|e1(t)| <= |e^{A11 t}| |e1(0)| + int_0^t |e^{A11 s}| ds (|A12 D| zeta1_bar + "
                                  "|E1| eta_bar)",
            "corrected_e2dot": "rho - w <= |de2/dt| <= rho + w, w = |A21| e1_tilde + |A22^s| e2_bar0 + |A22^{-s} D| "
                               "zeta1_bar + |E2| eta_bar",
            "chosen_design_at_horizon": {"horizon_s": tc.horizon, "e1_tilde": num(tc.e1_tilde), "w": num(tc.w),
                                         "e2dot_bar": num(tc.e2dot_bar), "e2dot_under": num(tc.e2dot_under),
                                         "e2_bar0": num(tc.e2_bar0)},
            "chosen_design_valid_horizon_s": num(self.horizon_ok),
            "chosen_design_at_short_horizon": {"horizon_s": tc_ok.horizon, "e2dot_under": num(tc_ok.e2dot_under),
                                               "rho_condition_healthy": tc_ok.rho_condition_healthy},
            "counterexample_printed_e1_bound_non_metzler": self.cx_non_metzler,
            "counterexample_printed_e2dot_bounds": self.cx_e2dot,
            "zeta_dot_term": {"derived_de_y": str(list(self.reach["de_y"])),
                              "matches_expected_form": self.reach["agree"],
                              "contains_dzeta": self.reach["has_dzeta"],
                              "note": "the reachability condition also needs rho > ... + |D| zeta1_dot_bar, "
                                      "absent from the paper (like the paper, platoon_smo.proofs.bounds takes "
                                      "dzeta_1/dt = 0)"},
            "printed_statement_violations": self.violations,
        })


def derive(ctx: Context) -> ErrBoundsEvidence:
    """The facts on the chosen design: A11, the noise drive of e1, both counterexamples, the horizons."""
    nd, tc = ctx.nd, ctx.tc
    t = nd.transformed
    A11 = sp.Matrix(t.A11)
    # Does the healthy e1 grow without limit?  Exactly: the noise enters de1/dt through [A12 D, E1]; a pole
    # of that pair off the open left half-plane lets a constant admissible noise drive e1 to infinity, so
    # every bound grows.  The corrected bound's slope between 20 s and 40 s is recorded as illustration.
    drive = sp.Matrix.hstack(sp.Matrix(t.A12) * sp.Matrix(t.ext.D), sp.Matrix(t.E1))
    wit = next(m for m in ctx.chosen.members["selection"] if tuple(m.witness) == tuple(t.witness))
    horizon_ok = ctx.horizon_ok  # max_valid_horizon(nd), once per Context
    return ErrBoundsEvidence(
        witness=tuple(t.witness), order=tuple(nd.order), det=sp.factor(A11.det()),
        eig={str(k): v for k, v in A11.eigenvals().items()}, noise_poles=pair_poles(A11, drive),
        b20=e1_bound(nd, 20.0), b40=e1_bound(nd, 40.0), polesE=wit.polesE,
        bounds_ok=bool(all(np.all(np.isfinite(b)) and np.all(b >= 0)
                           for b in (nd.Delta_bar, nd.eta_bar, nd.zeta1_bar))),
        bounds={"Delta_bar": nd.Delta_bar, "eta_bar": nd.eta_bar, "zeta1_bar": nd.zeta1_bar},
        cx_non_metzler=counterexample_non_metzler(), cx_e2dot=counterexample_e2dot(ctx),
        reach=reachability_rate(t), horizon_ok=horizon_ok, tc=tc,
        tc_short=threshold_constants(nd, horizon=min(1.0, horizon_ok / 2)))


def verdict(ev: ErrBoundsEvidence) -> str:
    """'fails' on any violation of the printed statement; else 'holds' only with every hypothesis met."""
    if any(ev.violations.values()):
        return "fails"
    if not (ev.tc.rho_condition_healthy["holds"] and ev.bounds_ok and ev.polesE.verdict is not False):
        return "holds-with-conditions"
    return "holds"


def preconditions(ev: ErrBoundsEvidence) -> list[dict]:
    """The hypotheses of the lemma on the chosen design."""
    tc, b = ev.tc, ev.bounds
    return [
        precondition("ass_bound", "ass:bound", ev.bounds_ok,
                     f"finite non-negative bounds Delta_bar = {num(b['Delta_bar'])}, eta_bar = {num(b['eta_bar'])}, "
                     f"zeta1_bar = {num(b['zeta1_bar'])}"),
        precondition("ass_polesE", "ass:polesE (chosen design, selection witness)", ev.polesE.verdict,
                     f"x1 = {list(ev.witness)}; poles of (A11, E1) = {[str(p) for p in ev.polesE.poles]}"),
        precondition("A11_invertible", "A11 invertible (the printed bound inverts it)", ev.det != 0,
                     f"det(A11) = {ev.det}; eigenvalues {ev.eig}"),
        precondition("rho_condition", "rho condition with |F2| Delta_bar (printed)", tc.rho_condition["holds"],
                     f"margins per channel {tc.rho_condition['margin']} (y order {list(ev.order)})"),
        precondition("rho_condition_healthy", f"rho condition healthy over the horizon {tc.horizon} s",
                     tc.rho_condition_healthy["holds"],
                     f"margins {tc.rho_condition_healthy['margin']}; holds for horizons < {num(ev.horizon_ok)} s"),
    ]


def summary(ev: ErrBoundsEvidence) -> str:
    """The violations in words and the horizon on which the corrected forms hold."""
    failures = [VIOLATIONS[k] for k, v in ev.violations.items() if v]
    tc = ev.tc
    return (("As printed the bounds fail: " + "; ".join(failures) + ". " if failures else
             "The printed bounds hold at the chosen design. ")
            + "Corrected forms (platoon_smo.proofs.bounds) hold on a finite horizon; with Table 1 the "
            f"healthy rho condition holds only for horizons < {num(ev.horizon_ok)} s"
            + ("" if tc.rho_condition["holds"] else
               " and the printed one (with |F2| Delta_bar) fails on the channels with margins "
               f"{[m for m in num(tc.rho_condition['margin']) if m < 0]}") + ".")


def errata(ev: ErrBoundsEvidence) -> list[dict]:
    """The five printed forms the toolkit replaces."""
    cx2 = ev.cx_e2dot
    return [
        erratum("prop:err_bounds/e1_bound", "prop:err_bounds (Lemma 1), e1 bounds",
                "e1_bar = e^{A11 t} e1(0) - A11^{-1}(I - e^{A11 t})(|A12| zeta1_bar + |E1| eta_bar), "
                "e1_under with +",
                "|e1(t)| <= |e^{A11 t}| |e1(0)| + int_0^t |e^{A11 s}| ds (|A12 D| zeta1_bar + |E1| eta_bar), "
                "on a finite horizon",
                f"A11 of the chosen design is singular (det = {ev.det}, eigenvalues {ev.eig}); for non-Metzler A11 "
                f"the printed form is not a bound: {ev.cx_non_metzler}"),
        erratum("prop:err_bounds/e2dot_lower", "prop:err_bounds (Lemma 1), lower bound on |de2/dt|",
                "|A21| e1_under - (|A22^{-s}| + |A22^s|) zeta1_bar - |E2| eta_bar + rho",
                "rho - |A21| e1_tilde - |A22^s| e2_bar0 - |A22^{-s} D| zeta1_bar - |E2| eta_bar",
                f"chosen design, e1(0) = +2 on a_(i-1): printed lower bound "
                f"{cx2['e1_aprev_plus_2']['printed_lower']} > realisable |de2/dt| = "
                f"{cx2['e1_aprev_plus_2']['realisable_min']}"),
        erratum("prop:err_bounds/e2dot_upper", "prop:err_bounds (Lemma 1), upper bound on |de2/dt|",
                "|A21| e1_bar + ... (signed upper bound e1_bar)",
                "|A21| e1_tilde + ... with e1_tilde >= |e1|",
                f"chosen design, e1(0) = -2 on a_(i-1): printed upper bound "
                f"{cx2['e1_aprev_minus_2']['printed_upper']} < realisable {cx2['e1_aprev_minus_2']['realisable_max']}"),
        erratum("prop:err_bounds/dims", "prop:err_bounds (Lemma 1) and lem:attack_est, rho condition",
                "|A12| zeta1_bar, |A22| zeta1_bar (A12 is (n-p) x p, A22 p x p, zeta1_bar has p-h entries)",
                "|A12 D| zeta1_bar, |A22 D| zeta1_bar (zeta_1 enters through D)",
                "dimensions of eq. (SMO_system): y = x2 + c + D zeta_1 + H Delta_y1"),
        erratum("prop:err_bounds/zeta_dot", "prop:err_bounds (Lemma 1), rho condition",
                "rho > |A21| e1_tilde + |A22| zeta1_bar + |E2| eta_bar + |F2| Delta_bar",
                "rho > |A21| e1_tilde + |A22 D| zeta1_bar + |E2| eta_bar + |F2| Delta_bar + |D| zeta1_dot_bar",
                "de_y/dt = A21 e1 + A22^s e_y + A22 D zeta_1 - E2 eta - F2 Delta + nu - D dzeta_1/dt "
                "(derived from eq. (SMO_err_dyn) with e2 = e_y + D zeta_1)"),
    ]


def headline(ev: ErrBoundsEvidence) -> str:
    """The verdict in one line (the verdict table of claims.md)."""
    n = sum(bool(v) for v in ev.violations.values())
    if n:
        return (f"{n} of the printed bounds fail (A11 is singular, the e1 bound grows without limit); "
                f"corrected bounds hold only on horizons < {show(ev.horizon_ok)} s.")
    return f"The printed bounds hold at the chosen design, on horizons < {show(ev.horizon_ok)} s."


def corrected(ev: ErrBoundsEvidence) -> dict:
    """The corrected bounds (platoon_smo.proofs.bounds) and whether they hold with Table 1 over the horizon."""
    return {"holds": bool(ev.horizon_ok > 0),  # the corrected bounds hold on the horizon [0, horizon_ok)
            "form": f"bounds with e^{{A11 t}} instead of A11^-1 (platoon_smo.proofs.bounds); the healthy rho condition "
                    f"holds only on horizons < {show(ev.horizon_ok)} s, not over {show(ev.tc.horizon)} s"}


def check(ctx: Context):
    """The claim record of `prop:err_bounds` and its errata: :func:`derive`, then everything else from the evidence."""
    return record(ctx, sys.modules[__name__])
