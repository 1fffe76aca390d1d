"""Sec. V (`sec:design`): the chosen design T_y = [e2 e1 e3 e4], h = 3, and the count of designs.

Symbols: T_y (output permutation, printed by its columns e_i), h (filter dimension, y_{i,2} in R^h), y1 / y2
(outputs kept in / filtered into the state equation); A11, E1, F1, A21, F2 of eq. (SMO_system) for one T.

The section claims that the chosen design satisfies `ass:polesE`, `ass:polesF` and `ass:rank` ("inherently")
and makes the largest class of attacks quantifiable (1 + h attacks in the state equation).  Checked here:
the printed design is parsed from the paper and compared with the rule re-derived here from the member
verdicts (:func:`rederive_choice`) and with ctx.chosen; the three
assumptions are decided for the chosen design in the selection and min_norm families (exact) and the
general family (ctx.general); the largest admissible h is searched in every family.  The footnote of the
proof of `thm:obsdesign` counts the designs; the printed count is parsed and evaluated.
"""

from __future__ import annotations

import math
import re
import sys
from dataclasses import dataclass

import sympy as sp
from sympy.parsing.sympy_parser import parse_expr, standard_transformations

from platoon_smo.common.numbers import show
from platoon_smo.designer.enumerate import ordering_classes
from platoon_smo.designer.extended import permutation_matrix

from ..conditions import output_names
from ._base import Context, Evidence, erratum, fmt, precondition, record

__all__ = ["LABEL", "STATEMENT", "APPLIED_IN", "ERRATA", "DesignEvidence", "derive", "verdict", "check",
           "printed_design", "printed_count", "admissible_by_family", "rederive_choice"]

LABEL = "sec:design"

#: why the claim is checked only for the paper's y~ = [gap, rel_speed, v, a] (verdict "not-applicable" else)
PAPER_MODEL_ONLY = ('Sec. V chooses h = 3, T_y = [e2 e1 e3 e4] among the p! (p+1) designs of that 4-output model '
                    "(this model's own chosen design is in design_space.json)")

STATEMENT = ("The chosen design h = 3, T_y = [e2 e1 e3 e4] (y1 = relative velocity) satisfies ass:polesE, ass:polesF "
             "and ass:rank inherently and makes the largest possible class of attacks quantifiable; the number of "
             "designs is p! (p+1) (footnote: 'p+1!').")

#: where the toolkit applies the result: the rule of Sec. V and the design it gives
APPLIED_IN = (("designer/enumerate.py", "choose_design"), ("designer/numeric.py", "CHOSEN"))

#: the errata this claim can report
ERRATA = ("sec:design/count", "sec:design/T")

def printed_design(tex: str) -> dict:
    """The design printed in Sec. V: h and the columns of T_y (1-based indices of e_i), with T_y built from them.

    Raises
    ------
    ValueError
        If the sentence "giving the design $h=..$, $T_y=...$" is not found.
    """
    m = re.search(r"giving the design \$h=(\d+)\$,\s*\$T_y=\\left\[\\begin\{matrix\}(.*?)\\end\{matrix\}", tex)
    if m is None:
        raise ValueError("printed design 'giving the design $h=..$, $T_y=..$' not found in the paper")
    cols = [int(c) for c in re.findall(r"e_(\d+)", m.group(2))]
    p = len(cols)
    T = sp.zeros(p, p)
    for k, j in enumerate(cols):
        T[j - 1, k] = 1  # column k of T_y is e_j
    return {"h": int(m.group(1)), "columns": cols, "T_y": T, "text": m.group(0)}


def printed_count(tex: str) -> dict:
    """The footnote's count "giving $...$ possible combinations", as printed and evaluated with sympy.

    The printed LaTeX is parsed with sympy's factorial notation (``1!`` is factorial(1)), i.e. with the usual
    precedence of the postfix factorial over +.
    """
    m = re.search(r"giving \$([^$]*)\$ possible combinations", tex)
    if m is None:
        raise ValueError("footnote 'giving $...$ possible combinations' not found in the paper")
    printed = m.group(1)
    expr = parse_expr(printed, local_dict={"p": sp.Symbol("p", positive=True, integer=True)},
                      transformations=standard_transformations)
    ctx_m = re.search(r"\\footnote\{\$T_y.*?possible combinations\.\}", tex, re.S)
    return {"printed": printed, "parsed": str(expr), "expr": expr,
            "footnote": ctx_m.group(0) if ctx_m else m.group(0)}


def admissible_by_family(ctx: Context) -> dict[str, list]:
    """Designs with ass:polesE, ass:polesF and ass:rank for one and the same T, per family.

    General family: ass:rank in the basis-invariant final-value form (erratum ass:rank/basis), as decided by
    platoon_smo.proofs.rank.general_rank_decisions (ctx.rank_decisions).
    """
    dec = ctx.rank_decisions
    out = {"selection": [], "min_norm": [], "general": []}
    for d in ctx.space.designs:
        for f in ("selection", "min_norm"):
            if d.family_verdict(f)["all"]:
                out[f].append(d)
        if dec[(tuple(d.order), d.h)]["all"] is True:
            out["general"].append(d)
    return out


def rederive_choice(designs) -> object | None:
    """Sec. V's rule from the member verdicts: some selection or min_norm T with ass:polesE, ass:polesF and ass:rank
    (each verdict True), then the largest h, then the smallest order.  None if no design is admissible.

    Written out here (not platoon_smo.designer.enumerate.choose_design), so comparing it with ctx.chosen is a check.
    """
    adm = [d for d in designs
           if any(m.polesE.verdict is True and m.polesF.verdict is True and m.rank.verdict is True
                  for f in ("selection", "min_norm") for m in d.members[f])]
    if not adm:
        return None
    h_max = max(d.h for d in adm)
    return min((d for d in adm if d.h == h_max), key=lambda d: tuple(d.order))


def _max_class(ds: list) -> dict:
    if not ds:
        return {"h_max": None, "y1_sets_at_h_max": []}
    hm = max(d.h for d in ds)
    return {"h_max": hm, "y1_sets_at_h_max": sorted({tuple(sorted(d.ext.y1)) for d in ds if d.h == hm})}


@dataclass(frozen=True, repr=False)
class DesignEvidence(Evidence):
    """What `sec:design`'s verdict and text are computed from."""

    NOTES = {"chosen.selection.poles_A11_E1": "poles of (A11, E1) of the selection witness",
             "chosen.selection.poles_A11_F1": "poles of (A11, F1) of the selection witness",
             "chosen.min_norm.poles_A11_E1": "poles of (A11, E1) of the min_norm T",
             "design_count.correct_count": "(p+1) p!", "design_count.two_pow_p": "2**p"}

    names: list  #: output names of y~
    printed: dict  #: printed_design(tex)
    rederived: object | None  #: rederive_choice(designs): the DesignResult, or None
    same_choice: bool  #: rederived is ctx.chosen
    matches_printed: bool  #: rederived is the printed design
    chosen: dict  #: the chosen design's three assumptions per family (JSON)
    witness: tuple | None  #: x1 of the first selection member with all three
    witness_rank: int | None  #: its rank G
    families_all: dict  #: family -> all three assumptions for one T of that family
    admissible: dict  #: family -> number of admissible designs
    classes: dict  #: family -> {"h_max", "y1_sets_at_h_max"}
    h_best: int | None
    chosen_h: int
    ties: list  #: y1 sets (1-based) admissible at h_best in some family
    same_h_orders: list  #: orders of the chosen y1 set at the chosen h (selection family)
    count: dict  #: printed_count(tex)
    printed_value: int  #: the printed count at p
    p: int
    n_designs: int
    n_classes: int  #: designs up to the order within y1 and y2
    uniform: bool  #: the order within y1 and y2 changes no verdict

    @property
    def largest(self) -> bool:
        """The chosen design has the largest admissible h."""
        return self.h_best is not None and self.chosen_h == self.h_best

    def _y1(self, sets) -> list:
        return [[self.names[j - 1] for j in st] for st in sets]

    def to_json(self) -> dict:
        pr, r = self.printed, self.rederived
        return self.with_notes({
            "printed": {"text": pr["text"], "T_y_columns": pr["columns"], "T_y": fmt(pr["T_y"]), "h": pr["h"],
                        "T_y_symmetric": pr["T_y"] == pr["T_y"].T},
            "rederived": {"order": None if r is None else list(r.order), "h": None if r is None else r.h,
                          "rule": "rederive_choice (from the member verdicts): all three assumptions for one T "
                                  "(selection or min_norm), largest h, smallest order"},
            "rederived_equals_ctx_chosen": self.same_choice, "printed_equals_rederived": self.matches_printed,
            "chosen": self.chosen,
            "largest_class": {"per_family": {f: {"h_max": v["h_max"],
                                                 "y1_sets_at_h_max": self._y1(v["y1_sets_at_h_max"]),
                                                 "admissible_designs": self.admissible[f]}
                                             for f, v in self.classes.items()},
                              "h_best": self.h_best, "chosen_has_h_best": self.largest,
                              "y1_sets_at_h_best_any_family": self._y1(self.ties),
                              "equivalent_orders_of_chosen": self.same_h_orders},
            "design_count": {"footnote": self.count["footnote"], "printed": self.count["printed"],
                             "printed_parsed": self.count["parsed"], "printed_value_at_p": self.printed_value,
                             "p": self.p, "correct_count": (self.p + 1) * math.factorial(self.p),
                             "enumerated": self.n_designs, "printed_is_correct": self.printed_value == self.n_designs,
                             "distinct_designs_up_to_order_in_y1_y2": self.n_classes, "two_pow_p": 2 ** self.p,
                             "order_within_y1_y2_changes_no_verdict": self.uniform},
        })


def derive(ctx: Context) -> DesignEvidence:
    """The printed design and count, the re-derived choice, the chosen design's assumptions per family."""
    space, tex = ctx.space, ctx.tex
    p = ctx.model.p
    names = output_names(ctx.model)
    pr = printed_design(tex)
    rederived = rederive_choice(space.designs)
    c = ctx.chosen
    # the three assumptions for the chosen design, per family
    sel_all = [m for m in c.members["selection"] if m.all_hold]
    mn = c.members["min_norm"][0]
    r_c = ctx.rank_decisions[(tuple(c.order), c.h)]  # ass:rank in the final-value form
    g = {**ctx.general[(tuple(c.order), c.h)], "ass:rank": r_c["verdict"], "all": r_c["all"]}
    w = sel_all[0] if sel_all else None
    chosen = {
        "order": list(c.order), "h": c.h, "y1": [names[j - 1] for j in c.ext.y1],
        "y2": [names[j - 1] for j in c.ext.y2], "quantifiable_attacks": 1 + c.h,
        "selection": None if w is None else {
            "witness_x1": list(w.witness), "members_with_all_three": len(sel_all),
            "members": len(c.members["selection"]),
            "poles_A11_E1": [str(x) for x in w.polesE.poles], "poles_A11_F1": [str(x) for x in w.polesF.poles],
            "rank_G": w.rank.rank, "rank_needed": w.rank.required,
            "rank_degenerate": w.rank.degenerate, "polesE_degenerate": w.polesE.degenerate},
        "min_norm": {"ass:polesE": mn.polesE.verdict, "ass:polesF": mn.polesF.verdict, "ass:rank": mn.rank.verdict,
                     "poles_A11_E1": [str(x) for x in mn.polesE.poles], "rank_G": mn.rank.rank},
        "general": {a: g[a] for a in ("ass:polesE", "ass:polesF", "ass:rank", "all")},
    }
    adm = admissible_by_family(ctx)
    classes = {f: _max_class(ds) for f, ds in adm.items()}
    h_best = max((v["h_max"] for v in classes.values() if v["h_max"] is not None), default=None)
    cnt = printed_count(tex)
    oc = ordering_classes(space.designs)
    return DesignEvidence(
        names=names, printed=pr, rederived=rederived,
        same_choice=rederived is not None and tuple(rederived.order) == tuple(c.order) and rederived.h == c.h,
        matches_printed=(rederived is not None and pr["T_y"] == permutation_matrix(rederived.order)
                         and pr["h"] == rederived.h),
        chosen=chosen, witness=None if w is None else tuple(w.witness), witness_rank=None if w is None else w.rank.rank,
        families_all={"selection": bool(sel_all), "min_norm": mn.all_hold, "general": g["all"] is True},
        admissible={f: len(ds) for f, ds in adm.items()}, classes=classes, h_best=h_best, chosen_h=c.h,
        ties=sorted({st for v in classes.values() if v["h_max"] == h_best for st in v["y1_sets_at_h_max"]}),
        same_h_orders=[list(d.order) for d in adm["selection"] if d.h == c.h and set(d.ext.y1) == set(c.ext.y1)],
        count=cnt, printed_value=int(cnt["expr"].subs(sp.Symbol("p", positive=True, integer=True), p)), p=p,
        n_designs=len(space.designs), n_classes=len(oc), uniform=all(o["uniform"] for o in oc))


def verdict(ev: DesignEvidence) -> str:
    """'holds' when the printed design is the rule's and all three assumptions hold for the selection and
    min_norm T with a unique largest class; 'coordinate-dependent' when only the selection T has them."""
    holds_sel = ev.same_choice and ev.matches_printed and ev.families_all["selection"] and ev.largest
    if holds_sel and ev.families_all["min_norm"]:
        return "holds" if len(ev.ties) == 1 else "holds-with-conditions"
    if holds_sel:
        return "coordinate-dependent"
    return "fails"


def preconditions(ev: DesignEvidence) -> list[dict]:
    """All three assumptions for one T, in the selection and the min_norm family."""
    return [precondition("selection_all_three", "ass:polesE, ass:polesF, ass:rank for one selection T",
                         ev.families_all["selection"], "" if ev.witness is None else f"x1 = {list(ev.witness)}"),
            precondition("min_norm_all_three", "same for the min_norm T", ev.families_all["min_norm"],
                         f"poles of (A11, E1) {ev.chosen['min_norm']['poles_A11_E1']}")]


def summary(ev: DesignEvidence) -> str:
    """The re-derived choice, the witness, the largest class and the count, in words."""
    r, pr, c, cnt = ev.rederived, ev.printed, ev.chosen, ev.count
    tie_txt = ", ".join("[" + ", ".join(ev.names[j - 1] for j in st) + "]" for st in ev.ties)
    return (f"The rule of Sec. V, re-derived from the member verdicts, gives order "
            f"{None if r is None else list(r.order)}, h = "
            f"{None if r is None else r.h} (printed T_y columns {pr['columns']}, h = {pr['h']}: "
            f"match {ev.matches_printed}). For the selection T with x1 = "
            f"{None if ev.witness is None else list(ev.witness)} "
            f"the poles of (A11, E1) are {c['selection'] and c['selection']['poles_A11_E1']} "
            f"and rank G = {ev.witness_rank} = 1 + h; for the min_norm T ass:polesE "
            f"{'holds' if c['min_norm']['ass:polesE'] else 'fails'} (poles {c['min_norm']['poles_A11_E1']}), so "
            f"'inherently satisfied' depends on T. No admissible design has h > {ev.h_best}; at h = {ev.h_best} the "
            f"y1 sets admissible in some family are {tie_txt} (general T adds more than the selection family), "
            f"so the choice is largest but not unique for general T. The footnote's count "
            f"'{cnt['printed']}' evaluates to {ev.printed_value}, the enumeration has {ev.n_designs} = (p+1) p! "
            f"designs ({ev.n_classes} = 2^p distinct up to the order within y1 and y2).")


def errata(ev: DesignEvidence) -> list[dict]:
    """The footnote's count and 'inherently satisfied'."""
    cnt, mn = ev.count, ev.chosen["min_norm"]
    return [erratum(
        "sec:design/count", "proof of thm:obsdesign (Theorem 3), footnote; Sec. V",
        f"giving ${cnt['printed']}$ possible combinations (parsed: {cnt['parsed']} = {ev.printed_value} for "
        f"p = {ev.p})",
        f"(p+1) p! = (p+1)! = {(ev.p + 1) * math.factorial(ev.p)} combinations ({ev.n_classes} = 2^p distinct "
        f"designs up to the order within y1 and y2, which changes no verdict)",
        f"platoon_smo.designer.enumerate.enumerate_designs enumerates {ev.n_designs} designs"), erratum(
        "sec:design/T", "Sec. V, choice of the design and 'inherently satisfied'",
        "by lem:equivalent and thm:obsdesign, h = p - 1 with y1 = y~(2) makes ass:polesE, ass:polesF and ass:rank "
        "inherently satisfied",
        f"they hold for the selection T with x1 = {None if ev.witness is None else list(ev.witness)} (direct exact "
        f"check: rank G = {ev.witness_rank}), not for the min_norm T (poles {mn['poles_A11_E1']}); lem:equivalent "
        f"cannot give ass:rank (its 'if' direction is false, erratum lem:equivalent/if)",
        f"min_norm verdicts {mn}")]


def headline(ev: DesignEvidence) -> str:
    """The verdict in one line (the verdict table of claims.md)."""
    fam = [f for f, v in ev.families_all.items() if v]
    return (f"The rule gives the printed design (match: {show(ev.matches_printed)}); all three assumptions hold "
            f"for the {', '.join(fam) or 'no'} T, so 'inherently satisfied' depends on T.")


def corrected(ev: DesignEvidence) -> dict:
    """The design rule with the family of T named."""
    return {"holds": bool(ev.families_all["selection"]),
            "form": "the rule holds for the selection T (the min_norm T fails ass:polesE on the chosen design)"}


def check(ctx: Context):
    """The claim record of `sec:design` and its errata: :func:`derive`, then everything else from the evidence."""
    return record(ctx, sys.modules[__name__])
