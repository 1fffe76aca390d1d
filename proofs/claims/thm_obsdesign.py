"""`thm:obsdesign` (Theorem 3): "the observer and threshold exist iff Delta y1 includes Delta y~(2)".

Symbols: y1 (the outputs kept in the output equation, y_{i,1} = first p - h rows of T_y y~), y~(2) the
relative velocity; A11, E1 of eq. (SMO_system); the proof reduces existence to `ass:polesE` (poles of
(A11, E1) in C^-), so the theorem is: ass:polesE holds iff y~(2) is in y1.

ass:polesE depends on the state transformation T, which the paper leaves open.  The statement is decided
in each family of T, over all (p+1) p! designs:

* ``selection``: some T whose x1 is a subset of the extended state's coordinates (designer, exact);
* ``min_norm``: the T with T^-1 = [null(C_e), C_e^+] (designer, exact);
* ``general``: some admissible T at all (platoon_smo.proofs.general_T via ctx.general, exact at the parameter values).

The condition "ass:polesE iff S is a subset of y1" is re-derived from the space: every subset S of the
outputs is tested against every design (:func:`platoon_smo.proofs.conditions.inclusion_conditions`).
"""

from __future__ import annotations

import sympy as sp

from platoon_smo.designer.assumptions import pair_poles

from ..conditions import condition_text, inclusion_conditions, output_names
from ..general_T import entry_base, entry_K
from ._base import Context, claim, erratum, fmt, num

__all__ = ["LABEL", "check", "family_verdicts", "threshold_precondition", "REL_SPEED"]

LABEL = "thm:obsdesign"

#: 1-based index of the relative velocity measurement y~(2) in y~ (the paper's Delta y~_{i,(2)})
REL_SPEED = 2


def family_verdicts(ctx: Context, d) -> dict[str, bool | None]:
    """ass:polesE for one design in each family (selection, min_norm: some member; general: some T)."""
    g = ctx.general[(tuple(d.order), d.h)]
    return {"selection": d.family_verdict("selection")["ass:polesE"],
            "min_norm": d.family_verdict("min_norm")["ass:polesE"], "general": g["ass:polesE"]}


def _reverify_general(ctx: Context, d) -> dict:
    """Exact re-check of ctx.general's T_K for ass:polesE: poles of (A11 - K A21, E1 - K E2) at the values."""
    e = ctx.general[(tuple(d.order), d.h)]
    base, K = entry_base(d.ext, e), entry_K(e)
    A11 = (sp.Matrix(base.A11) - K * sp.Matrix(base.A21)).xreplace(ctx.vals)
    E1 = (sp.Matrix(base.E1) - K * sp.Matrix(base.E2)).xreplace(ctx.vals)
    pe = pair_poles(A11, E1)
    return {"order": list(d.order), "h": d.h, "y1": list(d.ext.y1), "base": e["base"], "K": e["K"],
            "poles": [str(x) for x in pe.poles], "ass:polesE": pe.verdict}


def threshold_precondition(ctx: Context) -> dict:
    """Does ass:polesE suffice for the threshold?  The healthy bounds of `prop:err_bounds` on the chosen design.

    The proof of `thm:obsdesign` takes "rho and A22^s can always be chosen" for granted; with the corrected e1
    bound (driven by |A12 D| zeta1_bar + |E1| eta_bar through a singular A11, so it grows with t) the
    sliding condition e2dot_under > 0 of `thm:threshold` holds only for horizons below
    platoon_smo.proofs.bounds.max_valid_horizon.  Computed on the chosen design at the params file's horizon t_end.
    """
    from ..bounds import max_valid_horizon

    tc = ctx.tc
    t_ok = max_valid_horizon(ctx.nd, t_max=tc.horizon)  # inf: valid over the whole horizon
    holds = bool(tc.valid)
    below = None if t_ok == float("inf") else num(t_ok, 6)
    return {"holds": holds, "horizon_s": tc.horizon, "valid_for_horizons_below_s": below,
            "e2dot_under": num(tc.e2dot_under), "sliding_guaranteed": [bool(x) for x in tc.sliding_guaranteed],
            "detail": (f"chosen design {list(ctx.chosen.order)}, h = {ctx.chosen.h} (ass:polesE holds): "
                       f"prop:err_bounds' e1 bound grows through |A12 D| zeta1_bar and the singular A11; e2dot_under = "
                       f"{num(tc.e2dot_under)} at t_end = {tc.horizon} s, so sliding (and the threshold of "
                       f"thm:threshold) is guaranteed "
                       + ("over the whole horizon" if holds else
                          f"only for horizons < {num(t_ok, 6)} s (platoon_smo.proofs.bounds.max_valid_horizon)"))}


def _verdict_of(results: dict[str, bool]) -> str:
    if all(results.values()):
        return "holds"
    return "coordinate-dependent" if any(results.values()) else "fails"


def check(ctx: Context):
    space = ctx.space
    p = ctx.model.p
    names = output_names(ctx.model)
    fams = ("selection", "min_norm", "general")
    table = {(d.order, d.h): family_verdicts(ctx, d) for d in space.designs}
    conds = {f: inclusion_conditions(space.designs, lambda d, f=f: table[(d.order, d.h)][f] is True, p) for f in fams}
    undecided = {f: sum(1 for d in space.designs if table[(d.order, d.h)][f] is None) for f in fams}
    stated = lambda d: REL_SPEED in d.ext.y1  # noqa: E731 - the theorem's condition
    per = {}
    for f in fams:
        if_fail = [d for d in space.designs if stated(d) and table[(d.order, d.h)][f] is not True]
        only_if_fail = [d for d in space.designs if not stated(d) and table[(d.order, d.h)][f] is True]
        per[f] = {"holds": not if_fail and not only_if_fail and undecided[f] == 0,
                  "count_polesE": sum(1 for d in space.designs if table[(d.order, d.h)][f] is True),
                  "condition": [[names[j - 1] for j in S] for S in conds[f]],
                  "if_direction_fails_on": len(if_fail), "only_if_direction_fails_on": len(only_if_fail),
                  "first_if_counterexample": (None if not if_fail else
                                              {"order": list(if_fail[0].order), "h": if_fail[0].h,
                                               "y1": list(if_fail[0].ext.y1)}),
                  "first_only_if_counterexample": (None if not only_if_fail else
                                                   {"order": list(only_if_fail[0].order), "h": only_if_fail[0].h,
                                                    "y1": list(only_if_fail[0].ext.y1)})}
        per[f]["_only_if"] = only_if_fail
    # the chosen design under min_norm: poles of (A11, E1) (exact, generic) and at the parameter values
    c = ctx.chosen
    mn = c.members["min_norm"][0]
    from platoon_smo.designer.transform import min_norm
    t_mn = min_norm(c.ext)
    pe_vals = pair_poles(sp.Matrix(t_mn.A11).xreplace(ctx.vals), sp.Matrix(t_mn.E1).xreplace(ctx.vals))
    sel_ok = [m for m in c.members["selection"] if m.polesE.verdict is True]
    chosen_ev = {"order": list(c.order), "h": c.h, "y1": list(c.ext.y1),
                 "min_norm_polesE": mn.polesE.verdict, "min_norm_poles": [str(x) for x in mn.polesE.poles],
                 "min_norm_poles_at_params": [str(x) for x in pe_vals.poles],
                 "min_norm_has_pole_at_0": any(sp.simplify(x) == 0 for x in mn.polesE.poles),
                 "min_norm_A11": fmt(sp.Matrix(t_mn.A11)), "min_norm_E1": fmt(sp.Matrix(t_mn.E1)),
                 "selection_members_with_polesE": len(sel_ok),
                 "selection_witness": None if not sel_ok else {"S": list(sel_ok[0].witness),
                                                               "poles": [str(x) for x in sel_ok[0].polesE.poles]}}
    # re-verify the general witnesses on one design per y1 set that lacks y~(2) (the only-if counterexamples)
    seen, reverified = set(), []
    for d in per["general"]["_only_if"]:
        key = tuple(sorted(d.ext.y1))
        if key not in seen:
            seen.add(key)
            reverified.append(_reverify_general(ctx, d))
    for f in fams:
        per[f].pop("_only_if")
    results = {f: per[f]["holds"] for f in fams}
    thr = threshold_precondition(ctx)
    verdict = _verdict_of(results)
    evidence = {"designs": len(space.designs), "per_family": per, "undecided": undecided,
                "chosen_design": chosen_ev, "general_witnesses_reverified": reverified,
                "general_witnesses_reverified_all_hold": all(r["ass:polesE"] is True for r in reverified),
                "threshold_given_polesE": {k: v for k, v in thr.items() if k != "detail"},
                "scope": "selection/min_norm exact over the positive parameters (generic); general exact at "
                         "the parameter values of the params file"}
    pre = [{"name": "ass:bound", "holds": True, "detail": "independent of the design (the proof sets it aside)"},
           {"name": "the threshold exists on the horizon once ass:polesE holds (thm:threshold needs the healthy "
                    "bounds of prop:err_bounds)", "holds": thr["holds"], "detail": thr["detail"]}]

    def _c(f):
        return condition_text(conds[f], names)
    def _fam_txt(f):
        r = per[f]
        if r["holds"]:
            return "the theorem holds"
        parts = []
        if r["if_direction_fails_on"]:
            cx = r["first_if_counterexample"]
            parts.append(f"'if' fails on {r['if_direction_fails_on']} designs (e.g. {cx['order']}, h = {cx['h']})")
        if r["only_if_direction_fails_on"]:
            cx = r["first_only_if_counterexample"]
            parts.append(f"'only if' fails on {r['only_if_direction_fails_on']} designs (e.g. y1 = "
                         f"{[names[j - 1] for j in cx['y1']]}, h = {cx['h']})")
        return "; ".join(parts) or f"undecided on {undecided[f]} designs"
    holding = [f for f in fams if per[f]["holds"]]
    summary = (f"Decided per family of T over {len(space.designs)} designs. Selection T: ass:polesE holds iff "
               f"{_c('selection')} ({per['selection']['count_polesE']} designs): {_fam_txt('selection')}. "
               f"min_norm T: iff {_c('min_norm')} ({per['min_norm']['count_polesE']} designs): "
               f"{_fam_txt('min_norm')}; the chosen design {list(c.order)}, h = {c.h} has min_norm poles of "
               f"(A11, E1) {chosen_ev['min_norm_poles']} (pole at 0: {chosen_ev['min_norm_has_pole_at_0']}). "
               f"Some T (general): ass:polesE holds on {per['general']['count_polesE']} designs: "
               f"{_fam_txt('general')}. The statement holds for the families {holding or 'none'} only"
               + ("." if thr["holds"] else
                  f", and its 'if' direction only as 'the observer exists': the threshold also needs the healthy "
                  f"bounds of prop:err_bounds, which on the chosen design hold only for horizons < "
                  f"{thr['valid_for_horizons_below_s']} s (not t_end = {thr['horizon_s']} s)."))
    stmt = ("The observer (SMO) and threshold (threshold) exist, i.e. ass:polesE holds, iff Delta y1 includes the "
            "relative velocity measurement attack Delta y~(2) (y~(2) in y1).")
    errata = [erratum(
        "thm:obsdesign/T", "thm:obsdesign (Theorem 3) and its proof",
        "the observer and threshold exist iff Delta y1 includes Delta y~(2) (T not specified)",
        f"with x1 chosen among the extended state's coordinates (selection T): ass:polesE holds for some such T "
        f"iff {_c('selection')}; with T^-1 = [null(C_e), C_e^+]: iff {_c('min_norm')}; for some admissible T: "
        f"{_c('general')} ({per['general']['count_polesE']} of {len(space.designs)} designs)",
        f"chosen design {list(c.order)}, h = {c.h}: min_norm poles of (A11, E1) {chosen_ev['min_norm_poles']}; "
        f"general T_K witnesses re-verified exactly (y1 without y~(2), all poles in C^-): "
        f"{[(r['y1'], r['ass:polesE']) for r in reverified]}")]
    return claim(ctx, LABEL, verdict, stmt, summary, evidence, pre), errata
