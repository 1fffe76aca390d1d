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

import sympy as sp
from sympy.parsing.sympy_parser import parse_expr, standard_transformations

from platoon_smo.designer.enumerate import ordering_classes
from platoon_smo.designer.extended import permutation_matrix

from ..conditions import output_names
from ._base import Context, claim, erratum, fmt

__all__ = ["LABEL", "check", "printed_design", "printed_count", "admissible_by_family",
           "rederive_choice"]

LABEL = "sec:design"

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


def check(ctx: Context):
    space, tex = ctx.space, ctx.tex
    p = ctx.model.p
    names = output_names(ctx.model)
    pr = printed_design(tex)
    rederived = rederive_choice(space.designs)
    c = ctx.chosen
    same_choice = rederived is not None and tuple(rederived.order) == tuple(c.order) and rederived.h == c.h
    matches_printed = (rederived is not None and pr["T_y"] == permutation_matrix(rederived.order)
                       and pr["h"] == rederived.h)
    # the three assumptions for the chosen design, per family
    sel_all = [m for m in c.members["selection"] if m.all_hold]
    mn = c.members["min_norm"][0]
    r_c = ctx.rank_decisions[(tuple(c.order), c.h)]  # ass:rank in the final-value form
    g = {**ctx.general[(tuple(c.order), c.h)], "ass:rank": r_c["verdict"], "all": r_c["all"]}
    w = sel_all[0] if sel_all else None
    fam = {"selection": bool(sel_all), "min_norm": mn.all_hold, "general": g["all"] is True}
    chosen_ev = {
        "order": list(c.order), "h": c.h, "y1": [names[j - 1] for j in c.ext.y1],
        "y2": [names[j - 1] for j in c.ext.y2], "quantifiable_attacks": 1 + c.h,
        "selection": None if w is None else {
            "witness_x1": list(w.witness), "members_with_all_three": len(sel_all),
            "members": len(c.members["selection"]),
            "poles_(A11,E1)": [str(x) for x in w.polesE.poles], "poles_(A11,F1)": [str(x) for x in w.polesF.poles],
            "rank_G": w.rank.rank, "rank_needed": w.rank.required,
            "rank_degenerate": w.rank.degenerate, "polesE_degenerate": w.polesE.degenerate},
        "min_norm": {"ass:polesE": mn.polesE.verdict, "ass:polesF": mn.polesF.verdict, "ass:rank": mn.rank.verdict,
                     "poles_(A11,E1)": [str(x) for x in mn.polesE.poles], "rank_G": mn.rank.rank},
        "general": {a: g[a] for a in ("ass:polesE", "ass:polesF", "ass:rank", "all")},
    }
    adm = admissible_by_family(ctx)
    classes = {f: _max_class(ds) for f, ds in adm.items()}
    h_best = max((v["h_max"] for v in classes.values() if v["h_max"] is not None), default=None)
    largest = h_best is not None and c.h == h_best
    ties = sorted({s for v in classes.values() if v["h_max"] == h_best for s in v["y1_sets_at_h_max"]})
    same_h_orders = [list(d.order) for d in adm["selection"] if d.h == c.h and set(d.ext.y1) == set(c.ext.y1)]
    # footnote count
    cnt = printed_count(tex)
    printed_val = int(cnt["expr"].subs(sp.Symbol("p", positive=True, integer=True), p))
    correct_val = (p + 1) * math.factorial(p)
    oc = ordering_classes(space.designs)
    count_ev = {"footnote": cnt["footnote"], "printed": cnt["printed"], "printed_parsed": cnt["parsed"],
                "printed_value_at_p": printed_val, "p": p, "correct_(p+1)*p!": correct_val,
                "enumerated": len(space.designs), "printed_is_correct": printed_val == len(space.designs),
                "distinct_designs_up_to_order_in_y1_y2": len(oc), "2**p": 2 ** p,
                "order_within_y1_y2_changes_no_verdict": all(o["uniform"] for o in oc)}
    holds_sel = same_choice and matches_printed and fam["selection"] and largest
    if holds_sel and fam["min_norm"]:
        verdict = "holds" if len(ties) == 1 else "holds-with-conditions"
    elif holds_sel:
        verdict = "coordinate-dependent"
    else:
        verdict = "fails"
    evidence = {
        "printed": {"text": pr["text"], "T_y_columns": pr["columns"], "T_y": fmt(pr["T_y"]), "h": pr["h"],
                    "T_y_symmetric": pr["T_y"] == pr["T_y"].T},
        "rederived": {"order": None if rederived is None else list(rederived.order),
                      "h": None if rederived is None else rederived.h, "rule": "rederive_choice (from the member "
                      "verdicts): all three assumptions for one T (selection or min_norm), largest h, smallest order"},
        "rederived_equals_ctx_chosen": same_choice, "printed_equals_rederived": matches_printed,
        "chosen": chosen_ev,
        "largest_class": {"per_family": {f: {"h_max": v["h_max"], "y1_sets_at_h_max":
                                             [[names[j - 1] for j in s] for s in v["y1_sets_at_h_max"]],
                                             "admissible_designs": len(adm[f])} for f, v in classes.items()},
                          "h_best": h_best, "chosen_has_h_best": largest,
                          "y1_sets_at_h_best_any_family": [[names[j - 1] for j in s] for s in ties],
                          "equivalent_orders_of_chosen": same_h_orders},
        "design_count": count_ev,
    }
    pre = [{"name": "ass:polesE, ass:polesF, ass:rank for one selection T", "holds": fam["selection"],
            "detail": "" if w is None else f"x1 = {list(w.witness)}"},
           {"name": "same for the min_norm T", "holds": fam["min_norm"],
            "detail": f"poles of (A11, E1) {chosen_ev['min_norm']['poles_(A11,E1)']}"}]
    tie_txt = ", ".join("[" + ", ".join(names[j - 1] for j in s) + "]" for s in ties)
    summary = (f"The rule of Sec. V, re-derived from the member verdicts, gives order "
               f"{None if rederived is None else list(rederived.order)}, h = "
               f"{None if rederived is None else rederived.h} (printed T_y columns {pr['columns']}, h = {pr['h']}: "
               f"match {matches_printed}). For the selection T with x1 = {None if w is None else list(w.witness)} "
               f"the poles of (A11, E1) are {chosen_ev['selection'] and chosen_ev['selection']['poles_(A11,E1)']} "
               f"and rank G = {None if w is None else w.rank.rank} = 1 + h; for the min_norm T ass:polesE "
               f"{'holds' if mn.polesE.verdict else 'fails'} (poles {chosen_ev['min_norm']['poles_(A11,E1)']}), so "
               f"'inherently satisfied' depends on T. No admissible design has h > {h_best}; at h = {h_best} the y1 "
               f"sets admissible in some family are {tie_txt} (general T adds more than the selection family), "
               f"so the choice is largest but not unique for general T. The footnote's count "
               f"'{cnt['printed']}' evaluates to {printed_val}, the enumeration has {len(space.designs)} = (p+1) p! "
               f"designs ({len(oc)} = 2^p distinct up to the order within y1 and y2).")
    stmt = ("The chosen design h = 3, T_y = [e2 e1 e3 e4] (y1 = relative velocity) satisfies ass:polesE, ass:polesF "
            "and ass:rank inherently and makes the largest possible class of attacks quantifiable; the number of "
            "designs is p! (p+1) (footnote: 'p+1!').")
    errata = [erratum(
        "sec:design/count", "proof of thm:obsdesign (Theorem 3), footnote; Sec. V",
        f"giving ${cnt['printed']}$ possible combinations (parsed: {cnt['parsed']} = {printed_val} for p = {p})",
        f"(p+1) p! = (p+1)! = {correct_val} combinations ({len(oc)} = 2^p distinct designs up to the order within "
        f"y1 and y2, which changes no verdict)",
        f"platoon_smo.designer.enumerate.enumerate_designs enumerates {len(space.designs)} designs"), erratum(
        "sec:design/T", "Sec. V, choice of the design and 'inherently satisfied'",
        "by lem:equivalent and thm:obsdesign, h = p - 1 with y1 = y~(2) makes ass:polesE, ass:polesF and ass:rank "
        "inherently satisfied",
        f"they hold for the selection T with x1 = {None if w is None else list(w.witness)} (direct exact check: "
        f"rank G = {None if w is None else w.rank.rank}), not for the min_norm T (poles "
        f"{chosen_ev['min_norm']['poles_(A11,E1)']}); lem:equivalent cannot give ass:rank (its 'if' direction is "
        f"false, erratum lem:equivalent/if)",
        f"min_norm verdicts {chosen_ev['min_norm']}")]
    return claim(ctx, LABEL, verdict, stmt, summary, evidence, pre), errata
