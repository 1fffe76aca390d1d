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

import sys
from dataclasses import dataclass

import sympy as sp

from platoon_smo.designer.assumptions import pair_poles

from ..conditions import condition_text, inclusion_conditions, output_names
from ..general_T import entry_base, entry_K
from ._base import Context, Evidence, erratum, fmt, num, precondition, record

__all__ = ["LABEL", "STATEMENT", "APPLIED_IN", "ERRATA", "ObsDesignEvidence", "derive", "verdict", "check",
           "family_verdicts", "threshold_precondition", "REL_SPEED", "FAMILIES"]

LABEL = "thm:obsdesign"

STATEMENT = ("The observer (SMO) and threshold (threshold) exist, i.e. ass:polesE holds, iff Delta y1 includes the "
             "relative velocity measurement attack Delta y~(2) (y~(2) in y1).")

#: where the toolkit applies the result: ass:polesE decided for every design in every family of T
APPLIED_IN = (("designer/enumerate.py", "enumerate_designs"), ("proofs/general_T.py", "general_family"),
              ("designer/numeric.py", "numeric_design"))

#: the errata this claim can report
ERRATA = ("thm:obsdesign/T",)

#: the families of T the statement is decided in
FAMILIES = ("selection", "min_norm", "general")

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


def _design_ref(d) -> dict | None:
    return None if d is None else {"order": list(d.order), "h": d.h, "y1": list(d.ext.y1)}


@dataclass(frozen=True, repr=False)
class ObsDesignEvidence(Evidence):
    """What `thm:obsdesign`'s verdict and text are computed from (all designs, three families of T)."""

    n_designs: int
    names: list  #: output names of y~
    per_family: dict  #: family -> {"holds", "count_polesE", "condition", "if_direction_fails_on", ...}
    conditions: dict  #: family -> inclusion_conditions (1-based subsets S of y~)
    undecided: dict  #: family -> number of designs with ass:polesE undecided
    chosen: dict  #: the chosen design under min_norm (poles of (A11, E1)) and its selection witness
    reverified: list  #: general T_K witnesses re-verified exactly (one per y1 set without y~(2))
    threshold: dict  #: threshold_precondition(ctx)

    def holds_in(self, family: str) -> bool:
        """Both directions hold in ``family`` and nothing is undecided there."""
        return self.per_family[family]["holds"]

    def condition(self, family: str) -> str:
        """The condition found in ``family``, in words."""
        return condition_text(self.conditions[family], self.names)

    def to_json(self) -> dict:
        return {"designs": self.n_designs, "per_family": self.per_family, "undecided": self.undecided,
                "chosen_design": self.chosen, "general_witnesses_reverified": self.reverified,
                "general_witnesses_reverified_all_hold": all(r["ass:polesE"] is True for r in self.reverified),
                "threshold_given_polesE": {k: v for k, v in self.threshold.items() if k != "detail"},
                "scope": "selection/min_norm exact over the positive parameters (generic); general exact at "
                         "the parameter values of the params file"}


def derive(ctx: Context) -> ObsDesignEvidence:
    """ass:polesE per family for every design, the conditions found, the chosen design, the re-verified T_K."""
    space = ctx.space
    p = ctx.model.p
    names = output_names(ctx.model)
    table = {(d.order, d.h): family_verdicts(ctx, d) for d in space.designs}
    conds = {f: inclusion_conditions(space.designs, lambda d, f=f: table[(d.order, d.h)][f] is True, p)
             for f in FAMILIES}
    undecided = {f: sum(1 for d in space.designs if table[(d.order, d.h)][f] is None) for f in FAMILIES}
    stated = lambda d: REL_SPEED in d.ext.y1  # noqa: E731 - the theorem's condition
    per, only_if_general = {}, []
    for f in FAMILIES:
        if_fail = [d for d in space.designs if stated(d) and table[(d.order, d.h)][f] is not True]
        only_if_fail = [d for d in space.designs if not stated(d) and table[(d.order, d.h)][f] is True]
        per[f] = {"holds": not if_fail and not only_if_fail and undecided[f] == 0,
                  "count_polesE": sum(1 for d in space.designs if table[(d.order, d.h)][f] is True),
                  "condition": [[names[j - 1] for j in S] for S in conds[f]],
                  "if_direction_fails_on": len(if_fail), "only_if_direction_fails_on": len(only_if_fail),
                  "first_if_counterexample": _design_ref(if_fail[0] if if_fail else None),
                  "first_only_if_counterexample": _design_ref(only_if_fail[0] if only_if_fail else None)}
        if f == "general":
            only_if_general = only_if_fail
    # the chosen design under min_norm: poles of (A11, E1) (exact, generic) and at the parameter values
    c = ctx.chosen
    mn = c.members["min_norm"][0]
    from platoon_smo.designer.transform import min_norm
    t_mn = min_norm(c.ext)
    pe_vals = pair_poles(sp.Matrix(t_mn.A11).xreplace(ctx.vals), sp.Matrix(t_mn.E1).xreplace(ctx.vals))
    sel_ok = [m for m in c.members["selection"] if m.polesE.verdict is True]
    chosen = {"order": list(c.order), "h": c.h, "y1": list(c.ext.y1),
              "min_norm_polesE": mn.polesE.verdict, "min_norm_poles": [str(x) for x in mn.polesE.poles],
              "min_norm_poles_at_params": [str(x) for x in pe_vals.poles],
              "min_norm_has_pole_at_0": any(sp.simplify(x) == 0 for x in mn.polesE.poles),
              "min_norm_A11": fmt(sp.Matrix(t_mn.A11)), "min_norm_E1": fmt(sp.Matrix(t_mn.E1)),
              "selection_members_with_polesE": len(sel_ok),
              "selection_witness": None if not sel_ok else {"S": list(sel_ok[0].witness),
                                                            "poles": [str(x) for x in sel_ok[0].polesE.poles]}}
    # re-verify the general witnesses on one design per y1 set that lacks y~(2) (the only-if counterexamples)
    seen, reverified = set(), []
    for d in only_if_general:
        key = tuple(sorted(d.ext.y1))
        if key not in seen:
            seen.add(key)
            reverified.append(_reverify_general(ctx, d))
    return ObsDesignEvidence(len(space.designs), names, per, conds, undecided, chosen, reverified,
                             threshold_precondition(ctx))


def verdict(ev: ObsDesignEvidence) -> str:
    """'holds' in every family, 'coordinate-dependent' in some, 'fails' in none."""
    results = [ev.holds_in(f) for f in FAMILIES]
    if all(results):
        return "holds"
    return "coordinate-dependent" if any(results) else "fails"


def preconditions(ev: ObsDesignEvidence) -> list[dict]:
    """ass:bound (set aside by the proof) and the threshold's own precondition."""
    return [precondition("ass_bound", "ass:bound", True, "independent of the design (the proof sets it aside)"),
            precondition("threshold_exists", "the threshold exists on the horizon once ass:polesE holds "
                         "(thm:threshold needs the healthy bounds of prop:err_bounds)", ev.threshold["holds"],
                         ev.threshold["detail"])]


def _family_text(ev: ObsDesignEvidence, f: str) -> str:
    r = ev.per_family[f]
    if r["holds"]:
        return "the theorem holds"
    parts = []
    if r["if_direction_fails_on"]:
        cx = r["first_if_counterexample"]
        parts.append(f"'if' fails on {r['if_direction_fails_on']} designs (e.g. {cx['order']}, h = {cx['h']})")
    if r["only_if_direction_fails_on"]:
        cx = r["first_only_if_counterexample"]
        parts.append(f"'only if' fails on {r['only_if_direction_fails_on']} designs (e.g. y1 = "
                     f"{[ev.names[j - 1] for j in cx['y1']]}, h = {cx['h']})")
    return "; ".join(parts) or f"undecided on {ev.undecided[f]} designs"


def summary(ev: ObsDesignEvidence) -> str:
    """The verdict per family, the chosen design's min_norm poles and the threshold's horizon."""
    per, c, thr = ev.per_family, ev.chosen, ev.threshold
    holding = [f for f in FAMILIES if per[f]["holds"]]
    return (f"Decided per family of T over {ev.n_designs} designs. Selection T: ass:polesE holds iff "
            f"{ev.condition('selection')} ({per['selection']['count_polesE']} designs): "
            f"{_family_text(ev, 'selection')}. min_norm T: iff {ev.condition('min_norm')} "
            f"({per['min_norm']['count_polesE']} designs): {_family_text(ev, 'min_norm')}; the chosen design "
            f"{c['order']}, h = {c['h']} has min_norm poles of (A11, E1) {c['min_norm_poles']} (pole at 0: "
            f"{c['min_norm_has_pole_at_0']}). Some T (general): ass:polesE holds on {per['general']['count_polesE']} "
            f"designs: {_family_text(ev, 'general')}. The statement holds for the families {holding or 'none'} only"
            + ("." if thr["holds"] else
               f", and its 'if' direction only as 'the observer exists': the threshold also needs the healthy "
               f"bounds of prop:err_bounds, which on the chosen design hold only for horizons < "
               f"{thr['valid_for_horizons_below_s']} s (not t_end = {thr['horizon_s']} s)."))


def errata(ev: ObsDesignEvidence) -> list[dict]:
    """Erratum ``thm:obsdesign/T``: the statement depends on T."""
    c = ev.chosen
    return [erratum(
        "thm:obsdesign/T", "thm:obsdesign (Theorem 3) and its proof",
        "the observer and threshold exist iff Delta y1 includes Delta y~(2) (T not specified)",
        f"with x1 chosen among the extended state's coordinates (selection T): ass:polesE holds for some such T "
        f"iff {ev.condition('selection')}; with T^-1 = [null(C_e), C_e^+]: iff {ev.condition('min_norm')}; for "
        f"some admissible T: {ev.condition('general')} ({ev.per_family['general']['count_polesE']} of "
        f"{ev.n_designs} designs)",
        f"chosen design {c['order']}, h = {c['h']}: min_norm poles of (A11, E1) {c['min_norm_poles']}; "
        f"general T_K witnesses re-verified exactly (y1 without y~(2), all poles in C^-): "
        f"{[(r['y1'], r['ass:polesE']) for r in ev.reverified]}")]


def headline(ev: ObsDesignEvidence) -> str:
    """The verdict in one line (the verdict table of claims.md)."""
    good = [f for f in FAMILIES if ev.holds_in(f)]
    bad = [f for f in FAMILIES if not ev.holds_in(f)]
    return (f"Holds for the {', '.join(good) or 'no'} T, fails for the {', '.join(bad) or 'no'} T; the threshold "
            "also needs the healthy bounds of Lemma 1 (finite horizon).")


def corrected(ev: ObsDesignEvidence) -> dict:
    """The theorem restricted to the families of T in which it holds."""
    good = [f for f in FAMILIES if ev.holds_in(f)]
    return {"holds": bool(good), "form": f"the statement for the {', '.join(good) or 'no'} family of T, "
                                         "on horizons where the healthy bounds hold"}


def check(ctx: Context):
    """The claim record of `thm:obsdesign` and its errata: :func:`derive`, then everything else from the evidence."""
    return record(ctx, sys.modules[__name__])
