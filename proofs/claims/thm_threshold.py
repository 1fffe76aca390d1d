"""`thm:threshold` (Theorem 1): the event-based detection threshold nu_bar_fil of eq. (threshold).

Symbols: A_nu (``a``) and nu_fil of eq. (EOI); t_- / t_+ the lengths of a negative / positive period of nu;
t_bar = 2 e2_bar0 / e2dot_bar; rho.  The recursion of eq. (threshold) is solved exactly
(:func:`platoon_smo.proofs.derive.threshold_recursion`) and compared with both orders of the periods, its
fixed points under periodic switching are computed (:func:`recursion_fixed_points`), and t_bar is compared
with the longest positive period the bounds of `prop:err_bounds` allow (platoon_smo.proofs.bounds).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np
import sympy as sp

from platoon_smo.common.numbers import show

from ..derive import threshold_recursion
from ._base import Context, Evidence, erratum, num, precondition, record

__all__ = ["LABEL", "STATEMENT", "APPLIED_IN", "ERRATA", "ThresholdEvidence", "derive", "verdict", "check",
           "recursion_fixed_points"]

LABEL = "thm:threshold"

STATEMENT = ("With rho as in prop:err_bounds, the EOI of eq. (EOI) stays below the threshold nu_bar_fil of eq. "
             "(threshold), computed per sign-change period of nu from the bounds of prop:err_bounds, so the "
             "detector has no false alarms.")

#: where the toolkit applies the result (in its corrected form)
APPLIED_IN = (("codegen/observer.py", "build_functions"), ("codegen/c/smo_api.h", "t_bar"),
              ("codegen/bundle.py", "default_config"), ("attack/envelope.py", "threshold_envelope"),
              ("simulation/checks.py", "detection_check"))

#: the errata this claim can report
ERRATA = ("thm:threshold/order", "thm:threshold/t_bar", "thm:threshold/recursion", "thm:threshold/proposition")

#: the y1 channel of the chosen design (the only channel with e2_bar0 > 0)
CHANNEL = 0


def recursion_fixed_points() -> dict:
    """Fixed points of eq. (threshold) for periodic switching (t_-, t_+ = r t_-), exactly, and their t_- -> 0 limits.

    Printed: nu_bar(t_2k) = theta nu0(t_2k) + (1 - theta) rho with nu0(t_2k) = beta nu_bar(t_2k-2)
    + (1 - 2 gamma + beta) rho, theta = e^{a t_bar}, beta = e^{a t~}, gamma = e^{a t+}: the base is the
    previous THRESHOLD, so the margin (1 - theta) rho is compounded every period.  "Once": the base is
    the previous nu0 (the filter's own worst case), the margin applied once.
    """
    a = sp.Symbol("a", negative=True)
    tm, r, tb, rho = sp.symbols("t_m r t_bar rho", positive=True)
    x = sp.Symbol("x")
    th, beta, gamma = sp.exp(a * tb), sp.exp(a * tm * (1 + r)), sp.exp(a * r * tm)
    printed = sp.solve(sp.Eq(x, th * (beta * x + (1 - 2 * gamma + beta) * rho) + (1 - th) * rho), x)[0]
    nu0 = sp.solve(sp.Eq(x, beta * x + (1 - 2 * gamma + beta) * rho), x)[0]
    once = th * nu0 + (1 - th) * rho
    # once / rho = theta nu0 / rho + (1 - theta) with theta free of t_m: its limit is theta lim(nu0 / rho) + 1 - theta
    # (the limit of the whole quotient is the same value, found by a far longer Gruntz expansion)
    once_limit = th * sp.limit(nu0 / rho, tm, 0, "+") + (1 - th)
    return {"printed": sp.simplify(printed / rho), "once": sp.simplify(once / rho),
            "printed_limit_fast_switching": sp.limit(printed / rho, tm, 0, "+"),
            "once_limit_fast_switching": sp.simplify(once_limit),
            "symbols": (a, tm, r, tb, rho)}


@dataclass(frozen=True, repr=False)
class ThresholdEvidence(Evidence):
    """What `thm:threshold`'s verdict and text are computed from (chosen design, Table 1)."""

    NOTES = {"difference_is_conservative": "the difference minus-then-plus - plus-then-minus is "
                                           "2 rho (1 - e^{a t+})(1 - e^{a t-}) (>= 0: the printed order is an "
                                           "upper bound of the stated one)"}
    DATA_MAPS = ("recursion_fixed_point_over_rho.rel_speed_channel",)

    rec: dict  #: platoon_smo.proofs.derive.threshold_recursion()
    gap: sp.Expr  #: minus-then-plus - plus-then-minus, factored
    conservative: bool  #: gap == 2 rho (1 - e^{a t+})(1 - e^{a t-})
    tc: object  #: ThresholdConstants of the chosen design
    from_zero_printed: float  #: rel_speed channel, nu_fil from 0: the printed (8) after t_bar
    from_zero_reach: float  #: ... reachable after the longest admissible positive period
    horizon_ok: float  #: longest horizon with e2dot_under > 0
    witness: tuple  #: x1 of the selection witness
    polesE: object  #: PairPoles of (A11, E1) of the witness
    fixed_points: dict  #: recursion_fixed_points()
    fixed_points_num: dict  #: "t_minus=...s" -> printed / once fixed points over rho, rel_speed channel
    number_err_bounds: str  #: compiled number of prop:err_bounds

    @property
    def tb(self) -> float:
        """Printed t_bar on the rel_speed channel [s]."""
        return float(self.tc.t_bar[CHANNEL])

    @property
    def tbm(self) -> float:
        """Longest admissible one-sided period on the rel_speed channel [s]."""
        return float(self.tc.t_bar_max[CHANNEL])

    @property
    def printed_tbar_covers(self) -> bool:
        """The printed t_bar is at least the longest admissible positive period on every channel."""
        return bool(np.all(self.tc.t_bar >= self.tc.t_bar_max))

    @property
    def order_ok(self) -> bool:
        """The printed recursion is the stated order, or bounds it from above."""
        return bool(self.rec["printed_is_plus_then_minus"] or self.conservative)

    def to_json(self) -> dict:
        rec, tc, fp = self.rec, self.tc, self.fixed_points
        return self.with_notes({
            "filter_step": "dnu_fil/dt = a (nu_fil - c) over T: nu_fil(T) = e^{aT} nu_fil(0) + (1 - e^{aT}) c "
                           f"(checked by substitution: {rec['ode_check']})",
            "plus_then_minus": str(rec["plus_then_minus"]), "minus_then_plus": str(rec["minus_then_plus"]),
            "printed_nu_bar_fil0": str(rec["printed"]),
            "printed_equals_minus_then_plus": rec["printed_is_minus_then_plus"],
            "printed_equals_plus_then_minus": rec["printed_is_plus_then_minus"],
            "difference_minus_then_plus_minus_plus_then_minus": str(self.gap),
            "difference_is_conservative": self.conservative,
            "t_bar_printed": num(tc.t_bar), "t_bar_longest_admissible": [num(x) if np.isfinite(x) else "inf"
                                                                         for x in tc.t_bar_max],
            "rel_speed_channel_from_nu_fil_0": {"printed_threshold_after_t_bar": num(self.from_zero_printed),
                                                "reachable_after_longest_positive_period": num(self.from_zero_reach)},
            "recursion_fixed_point_over_rho": {"printed": str(fp["printed"]), "once": str(fp["once"]),
                                               "printed_as_t_minus_to_0": str(fp["printed_limit_fast_switching"]),
                                               "once_as_t_minus_to_0": str(fp["once_limit_fast_switching"]),
                                               "rel_speed_channel": self.fixed_points_num},
            "t_k_plus": "t_k+ = (e2dot_bar / e2dot_under) t_k- is the longest positive period after a negative one "
                        "(crossing the same band at the slowest and fastest rates), consistent with a worst case; "
                        "t_bar = 2 e2_bar0 / e2dot_bar is the shortest time to cross the band 2 e2_bar0",
            "printed_t_bar_covers_longest_period": self.printed_tbar_covers,
        })


def derive(ctx: Context) -> ThresholdEvidence:
    """The facts: the recursion solved exactly, t_bar against the longest period, the fixed points."""
    nd, tc = ctx.nd, ctx.tc
    rec = threshold_recursion()
    a = sp.Symbol("a", negative=True)
    tp, tm, rho = sp.symbols("t_p t_m rho", positive=True)
    gap = sp.factor(sp.expand(rec["minus_then_plus"] - rec["plus_then_minus"]))
    want = sp.factor(2 * rho * (1 - sp.exp(a * tp)) * (1 - sp.exp(a * tm)))
    # t_bar: printed = shortest one-sided period; the longest admissible one is 2 e2_bar0 / e2dot_under
    anu, r = float(tc.A_nu[CHANNEL]), float(tc.rho[CHANNEL])
    tb, tbm = float(tc.t_bar[CHANNEL]), float(tc.t_bar_max[CHANNEL])
    wit = next(m for m in ctx.chosen.members["selection"] if tuple(m.witness) == tuple(nd.transformed.witness))
    fp = recursion_fixed_points()
    a_s, tm_s, r_s, tb_s, _ = fp["symbols"]
    at = {a_s: anu, r_s: float(tc.e2dot_bar[CHANNEL] / tc.e2dot_under[CHANNEL]), tb_s: tbm}
    fp_num = {f"t_minus={dtm:g}s": {"printed_over_rho": num(float(fp["printed"].subs(at).subs(tm_s, dtm)), 6),
                                   "once_over_rho": num(float(fp["once"].subs(at).subs(tm_s, dtm)), 6)}
              for dtm in (1e-4, 1e-2, 1.0)}
    return ThresholdEvidence(
        rec=rec, gap=gap, conservative=sp.simplify(gap - want) == 0, tc=tc,
        from_zero_printed=(1 - np.exp(anu * tb)) * r, from_zero_reach=(1 - np.exp(anu * tbm)) * r,
        horizon_ok=ctx.horizon_ok, witness=tuple(wit.witness), polesE=wit.polesE, fixed_points=fp,
        fixed_points_num=fp_num, number_err_bounds=ctx.number("prop:err_bounds"))


def preconditions(ev: ThresholdEvidence) -> list[dict]:
    """The hypotheses of the theorem on the chosen design."""
    tc = ev.tc
    return [
        precondition("ass_polesE", "ass:polesE (chosen design, selection witness)", ev.polesE.verdict,
                     f"x1 = {list(ev.witness)}; poles of (A11, E1) = {[str(p) for p in ev.polesE.poles]}"),
        precondition("sliding_guaranteed", "e2dot_under > 0 on every channel (sliding guaranteed) over the horizon",
                     bool(np.all(tc.sliding_guaranteed)),
                     f"e2dot_under = {num(tc.e2dot_under)} at horizon {tc.horizon} s; valid for horizons < "
                     f"{num(ev.horizon_ok)} s (z_gap channel: the e1 bound grows with t)"),
        precondition("A_nu_negative", "A_nu < 0 (eq. (EOI))", bool(np.all(tc.A_nu < 0)),
                     f"A_nu = {num(tc.A_nu)} as shipped; Table 1 prints +I_4 (erratum tab:param/A_nu)"),
    ]


def verdict(ev: ThresholdEvidence) -> str:
    """From the computed facts: the printed recursion must bound the stated order (conservative), and the printed
    t_bar must cover the longest admissible positive period.  Where it does not, nu_fil exceeds the printed
    threshold under the paper's own bounds: the statement is false as printed ("fails"), and only the corrected
    form (t_bar_max, :func:`corrected`) holds, under the preconditions."""
    pre_ok = all(p["holds"] is not False for p in preconditions(ev))
    if not (ev.order_ok and ev.printed_tbar_covers):
        return "fails"
    return "holds" if ev.rec["printed_is_plus_then_minus"] and pre_ok else "holds-with-conditions"


def summary(ev: ThresholdEvidence) -> str:
    """The verdict in three sentences."""
    return ("The recursion is the exact EOI response to a negative period followed by a positive one, the "
            "reverse of the order the statement assumes; the printed order ends higher by "
            "2 rho (1 - e^{A t+})(1 - e^{A t-}) >= 0, so it still bounds the stated order (conservative). "
            "t_bar = 2 e2_bar0 / e2dot_bar is the shortest one-sided period; a positive period may last up to "
            "2 e2_bar0 / e2dot_under under the same bounds, and then nu_fil exceeds (8) "
            f"(rel_speed channel from 0: {num(ev.from_zero_reach)} > {num(ev.from_zero_printed)}). The threshold "
            f"needs e2dot_under > 0, which for Table 1 and the chosen T holds only on horizons < "
            f"{num(ev.horizon_ok)} s.")


def errata(ev: ThresholdEvidence) -> list[dict]:
    """The order of the periods, t_bar, the compounding recursion and the 'Proposition' reference."""
    rec, fp = ev.rec, ev.fixed_points
    return [
        erratum("thm:threshold/order", "thm:threshold (Theorem 1), nu_bar_fil0",
                "e^{A t~} nu_bar(t_{2k-2}) + (1 - 2 e^{A t+} + e^{A t~}) rho, with nu > 0 on [t_{2k}, t_{2k+1}]",
                "that expression is the response to nu < 0 for t- THEN nu > 0 for t+; for the stated order "
                "(positive then negative) it is e^{A t~} nu_bar + (2 e^{A t-} - e^{A t~} - 1) rho, which it "
                "bounds from above",
                f"exact solution of eq. (EOI): printed == minus-then-plus: {rec['printed_is_minus_then_plus']}; "
                f"difference {ev.gap} >= 0"),
        erratum("thm:threshold/t_bar", "thm:threshold (Theorem 1), t_bar",
                "t_bar = 2 e2_bar0 / e2dot_bar",
                "t_bar = 2 e2_bar0 / e2dot_under (the longest one-sided period the bounds allow); "
                "platoon_smo.proofs.bounds returns both (t_bar, t_bar_max)",
                f"rel_speed channel, chosen design: printed {num(ev.tb)} s < admissible {num(ev.tbm)} s; from "
                f"nu_fil = 0 the printed (8) gives {num(ev.from_zero_printed)} but {num(ev.from_zero_reach)} is "
                f"reachable"),
        erratum("thm:threshold/recursion", "thm:threshold (Theorem 1), eq. (threshold)",
                "nu_bar_fil0(t_2k) = e^{A t~} nu_bar_fil(t_{2k-2}) + ...: the base is the previous threshold, "
                "which already contains the margin (1 - e^{A t_bar}) rho",
                "base = the previous nu_bar_fil0 (the filter's worst case), margin (1 - e^{A t_bar}) rho added once; "
                "the printed form still bounds the EOI but compounds the margin every period",
                f"fixed point of the printed recursion / rho -> {fp['printed_limit_fast_switching']} as the switching "
                f"period t_- -> 0 (the sliding regime, nu switches every sample): the threshold tends to rho, "
                f"which |nu_fil| <= rho never exceeds, so no attack can be detected; the once form tends to "
                f"{fp['once_limit_fast_switching']}. rel_speed channel of the chosen design: {ev.fixed_points_num}"),
        erratum("thm:threshold/proposition", "Sec. III-C, thm:threshold, thm:attack_est",
                "'Proposition \\ref{prop:err_bounds}'", "Lemma 1 (prop:err_bounds is a lemma environment)",
                f"compiled number of prop:err_bounds: {ev.number_err_bounds}"),
    ]


def headline(ev: ThresholdEvidence) -> str:
    """The verdict in one line (the verdict table of claims.md)."""
    if not ev.order_ok:
        return "The printed recursion is below the stated order of periods: the threshold can be exceeded."
    if not ev.printed_tbar_covers:
        return (f"The printed t_bar is too short: nu_fil reaches {show(ev.from_zero_reach)} > "
                f"{show(ev.from_zero_printed)} (the threshold); with the longest period it bounds nu_fil.")
    return "The threshold bounds the EOI once the unstated preconditions hold."


def corrected(ev: ThresholdEvidence) -> dict:
    """The threshold with the longest admissible positive period t_bar_max in place of t_bar."""
    return {"holds": bool(ev.order_ok),
            "form": "eq. (threshold) with t_bar_max = 2 e2_bar0 / e2dot_under in place of t_bar; needs "
                    f"e2dot_under > 0, on the chosen design only for horizons < {show(ev.horizon_ok)} s"}


def check(ctx: Context):
    """The claim record of `thm:threshold` and its errata: :func:`derive`, then everything else from the evidence."""
    return record(ctx, sys.modules[__name__])
