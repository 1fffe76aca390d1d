"""`lem:equivalent` (Lemma 3): "Assumption `ass:rank` holds iff p >= 1 + h".

Symbols: G = A21 A11^+ F1 - F2 (the matrix of `ass:rank`, p x (1 + h)), A11, A21, F1, F2 the blocks of
eq. (SMO_system) for one T; A_e, F_e, C_e the extended system of Sec. II-C; N a basis of null(C_e).

Both directions are checked over all (p+1) p! designs, in three families of T:

* ``selection`` and ``min_norm``: the designer's exact (generic over the positive parameters) rank checks;
* ``general`` (some admissible T): an upper bound valid for *every* T, and witnesses T.

The bound.  Every admissible T has C_e as its last p rows (C_e T^-1 = [0 I_p]), so
F2 = C_e F_e and A21 = C_e A_e T^-1[:, :n-p], whose columns span C_e A_e null(C_e).  Hence for every T
and any matrix X in place of A11^+, col(A21 X F1 - F2) lies in col[C_e F_e, C_e A_e N] and

    rank G <= min(1 + h, r_bar),  r_bar := rank [C_e F_e, C_e A_e N]            (T-free).

The printed G is not well posed: A11 is singular for every T (:func:`platoon_smo.proofs.rank.common_kernel`), the
issue defines T only up to a change of basis x1 -> M x1, and A11^+ does not commute with M, so rank(A21 A11^+ F1 - F2)
changes with M (erratum ``ass:rank/basis``).  The G that `thm:attack_est` uses is the final-value one,
G = -A21 L_F - F2 with L_F = lim_{s->0} (sI - A11)^-1 F1 (:func:`platoon_smo.proofs.rank.final_value_G`, defined
where ass:polesF holds, = A21 A11^-1 F1 - F2 for invertible A11).  It is invariant under M, and it is the value
at s = 0 of G(s) = -A21 (sI - A11)^-1 F1 - F2 = -P_B(s)^-1 P(s), P(s) = C_e (sI - A_e)^-1 F_e,
P_B(s) = C_e (sI - A_e)^-1 T^-1 [0; I] (invertible), and T_K multiplies G(s) by (I + A21 (sI - A11)^-1 K)^-1 on
the left.  So the normal rank of G(s) is T-free and bounds the rank of its value at 0:

    rank G <= r_P := normal rank of C_e (sI - A_e)^-1 F_e  (<= r_bar)          (every T with ass:polesF).

The general family decides ass:rank in this final-value form (:func:`platoon_smo.proofs.rank.decide_rank`,
ctx.rank_decisions): False where
min(r_bar, r_P) < 1 + h, True with an exact witness T (ctx.general's T_K, else a selection or min_norm T)
that satisfies ass:polesF and has rank G = 1 + h, None otherwise.  The (M, K) search of the printed form
(:func:`platoon_smo.proofs.rank.search_rank_witness`) is kept only as the evidence of erratum ``ass:rank/basis``.
"""

from __future__ import annotations

import ast
import sys
from dataclasses import dataclass

import sympy as sp

from platoon_smo.designer.assumptions import pair_poles
from platoon_smo.designer.transform import selection_family
from platoon_smo.proofs.rank import (
    blocks_at,
    blocks_MK,
    common_kernel,
    exact_rank,
    final_G,
    printed_G,
    search_rank_witness,
    witness_candidates,
)

from ..conditions import condition_text, inclusion_conditions, output_names
from ._base import Context, Evidence, erratum, precondition, record

__all__ = ["LABEL", "STATEMENT", "APPLIED_IN", "ERRATA", "EquivalentEvidence", "derive", "verdict", "check",
           "FAMILIES"]

LABEL = "lem:equivalent"

STATEMENT = ("Assumption ass:rank (rank(A21 A11^+ F1 - F2) = rank(F_e) = 1 + h) holds iff p >= 1 + h, i.e. the "
             "number of attacks in the state equation is at most the number of outputs.")

#: where the toolkit applies the result (in its corrected, T-free form)
APPLIED_IN = (("proofs/rank.py", "decide_rank"), ("designer/assumptions.py", "rank_check"),
              ("designer/summary.py", "design_space_json"))

#: the errata this claim can report
ERRATA = ("lem:equivalent/if", "ass:rank/basis")

#: the families of T the statement is decided in
FAMILIES = ("selection", "min_norm", "general")


def _design_key(d) -> dict:
    return {"order": list(d.order), "h": d.h, "y1": list(d.ext.y1), "y2": list(d.ext.y2)}


def _basis_counterexamples(ctx: Context, dec: dict) -> list[dict]:
    """Designs (one per set y1 and h) with rank G <= r_P < 1 + h for every T where the printed A11^+ form still
    reaches 1 + h for some M.

    For each: the printed rank of the same T_0 and K with M = I and with the found M, the poles of (A11, F1) of
    that T, and (on ctx.general's T_K) the final-value G for M = I and for the found M (equal: basis-invariant).
    """
    out, seen = [], set()
    for d in ctx.space.designs:
        r = dec[(tuple(d.order), d.h)]
        cls = (tuple(sorted(d.ext.y1)), d.h)
        if r["verdict"] is not False or r["r_bar"] < r["required"] or cls in seen:
            continue
        seen.add(cls)  # one design per (set y1, h): the order within y1 and y2 is a relabelling
        base = next(selection_family(d.ext))
        w = search_rank_witness(base, ctx.vals, r["required"])
        if w is None:
            continue
        b = blocks_at(base, ctx.vals)
        M = sp.Matrix([[sp.Rational(x) for x in row] for row in ast.literal_eval(w["M"])])
        K = sp.Matrix([[sp.Rational(x) for x in row] for row in ast.literal_eval(w["K"])])
        bI, bM = blocks_MK(b, sp.eye(M.rows), K), blocks_MK(b, M, K)
        pf = pair_poles(bM["A11"], bM["F1"])
        cx = {**_design_key(d), "base_S": w["base_S"], "M": w["M"], "K": w["K"], "needed": r["required"],
              "rank_printed_M_eq_I": exact_rank(printed_G(bI)), "rank_printed_M": w["rank"],
              "polesF_at_this_T": pf.verdict, "poles_A11_F1_at_this_T": [str(x) for x in pf.poles],
              "r_P_every_T": r["r_P"], "r_bar": r["r_bar"]}
        tk = None if out else next((c for c in witness_candidates(d, ctx.general[(tuple(d.order), d.h)])
                                    if c[0] == "general_T_K"), None)
        if tk is not None and M.rows == tk[1].n1:  # the invariance demo once (first design)
            bk = blocks_MK(blocks_at(tk[1], ctx.vals), sp.eye(M.rows), tk[2])
            bkM = blocks_MK(bk, M, sp.zeros(M.rows, bk["A21"].rows))
            G1, G2 = final_G(bk), final_G(bkM)
            cx["general_T_K"] = {
                "base_S": list(tk[1].witness), "rank_final_value": None if G1 is None else exact_rank(G1),
                "final_value_G_same_for_M": G1 is not None and G2 is not None and G1 == G2,
                "rank_printed_M_eq_I": exact_rank(printed_G(bk)), "rank_printed_M": exact_rank(printed_G(bkM))}
        out.append(cx)
    return out


@dataclass(frozen=True, repr=False)
class EquivalentEvidence(Evidence):
    """What `lem:equivalent`'s verdict and text are computed from (all designs, three families of T)."""

    NOTES = {
        "designs_with_p_ge_1_plus_h": "designs with p >= 1 + h",
        "rank_F_e_equals_1_plus_h": "rank(F_e) = 1 + h on every design",
        "A11_singular_for_every_T.null_A_e_C_e_on_x": "null([A_e; C_e]), its rows on x~",
        "general_family.iff_r_P_ge_1_plus_h_on_all":
            "ass:rank for some T iff r_P >= 1 + h, verified on all designs",
        "general_family.iff_r_bar_ge_1_plus_h_on_all":
            "ass:rank for some T iff r_bar >= 1 + h, verified on all designs",
        "general_family.r_bar_ge_1_plus_h_but_r_P_below": "designs with r_bar >= 1 + h > r_P",
        "general_family.printed_form_basis_counterexamples.rank_printed_M_eq_I":
            "rank(A21 A11^+ F1 - F2) with M = I",
        "general_family.printed_form_basis_counterexamples.polesF_at_this_T":
            "ass:polesF at T = [[M, -M K], [0, I]] T_0",
        "general_family.printed_form_basis_counterexamples.poles_A11_F1_at_this_T":
            "poles of (A11, F1) at that T",
    }

    names: list  #: output names of y~
    p: int
    n_designs: int
    n_p_ok: int  #: designs with p >= 1 + h
    fe_ok: bool  #: rank(F_e) = 1 + h on every design
    kernels: set  #: (dim, rows on x~) of null([A_e; C_e]) over the designs
    per_family: dict  #: family -> {"if_holds", "only_if_holds", "rank_true", "counterexamples"}
    sel_conds: list  #: inclusion conditions of ass:rank, selection family
    mn_conds: list  #: ... min_norm family
    general_sources: dict  #: source of the general-family witnesses -> count
    undecided: list  #: designs with ass:rank undecided for some T
    iff_P: bool  #: ass:rank for some T <=> r_P >= 1 + h on all designs
    iff_bar: bool  #: ass:rank for some T <=> r_bar >= 1 + h on all designs
    bar_not_enough: list  #: designs with r_bar >= 1 + h > r_P
    n_rank_true: int  #: designs with ass:rank for some T
    n_bar: int  #: ... decided False by r_bar
    n_P: int  #: ... decided False by r_P only
    basis_cx: list  #: _basis_counterexamples: the printed form changes with M
    number_ass_rank: str  #: compiled number of ass:rank

    @property
    def only_if(self) -> bool:
        """ass:rank => p >= 1 + h in every family."""
        return all(v["only_if_holds"] for v in self.per_family.values())

    def cond_text(self) -> str:
        """The selection family's condition in words."""
        return condition_text(self.sel_conds, self.names)

    def y1_text(self, c: dict) -> str:
        """'[rel_speed]' for a design record."""
        return "[" + ", ".join(self.names[j - 1] for j in c["y1"]) + "]"

    def to_json(self) -> dict:
        per = self.per_family
        return self.with_notes({
            "designs": self.n_designs, "designs_with_p_ge_1_plus_h": self.n_p_ok,
            "rank_F_e_equals_1_plus_h": self.fe_ok,
            "A11_singular_for_every_T": {
                "holds": all(k[0] >= 1 for k in self.kernels),
                "null_A_e_C_e_on_x": sorted({k[1] for k in self.kernels}),
                "note": "v = common shift of p_prev and p (A_e v = 0, C_e v = 0) is v = T^-1 [w; 0] with A11 w = 0 "
                        "for every admissible T: ass:rank always goes through the pseudo-inverse of a singular A11, "
                        "and A11^+ depends on T, also on the basis of x1 (erratum ass:rank/basis)"},
            "only_if_direction": {f: per[f]["only_if_holds"] for f in per},
            "if_direction": {f: per[f]["if_holds"] for f in per},
            "rank_holds_count": {f: per[f]["rank_true"] for f in per},
            "counterexamples_if": {f: per[f]["counterexamples"] for f in per},
            "selection_family_condition": [[self.names[j - 1] for j in S] for S in self.sel_conds],
            "min_norm_family_condition": [[self.names[j - 1] for j in S] for S in self.mn_conds],
            "general_family": {
                "form": "final-value G = -A21 L_F - F2 (platoon_smo.proofs.derive.final_value_operator), for T with "
                        "ass:polesF; basis-invariant (erratum ass:rank/basis)",
                "rank_true": self.n_rank_true,
                "rank_false_by_r_bar": self.n_bar, "rank_false_by_r_P_only": self.n_P,
                "witnesses_by_source": self.general_sources, "undecided": self.undecided,
                "r_bar_ge_1_plus_h_but_r_P_below": self.bar_not_enough,
                "iff_r_P_ge_1_plus_h_on_all": self.iff_P,
                "iff_r_bar_ge_1_plus_h_on_all": self.iff_bar,
                "printed_form_basis_counterexamples": self.basis_cx,
                "scope": "r_bar generic over positive parameters (an upper bound at every value); r_P and the "
                         "witnesses exact at the parameter values"},
        })


def _family_counterexample(f: str, d, r: dict, ctx: Context) -> dict:
    """One counterexample of the 'if' direction in family ``f`` (design ``d``, general decision ``r``)."""
    ext, req = d.ext, 1 + d.h
    cx = {**_design_key(d), "p": ctx.model.p, "needed": req}
    if f == "selection":
        best = max(d.members["selection"], key=lambda m: m.rank.rank)
        t_best = next(t for t in selection_family(ext) if t.witness == best.witness)
        cx.update({"rank_found_max_over_selection_T": best.rank.rank,
                   "ranks_over_selection_T": sorted({m.rank.rank for m in d.members["selection"]}),
                   "T_witness_S": list(best.witness),
                   "rank_at_params": exact_rank(printed_G(blocks_at(t_best, ctx.vals)))})
    elif f == "min_norm":
        cx.update({"rank_found": d.members["min_norm"][0].rank.rank})
    else:
        cx.update({"r_bar_every_T": r["r_bar"], "r_P_every_T": r["r_P"], "bound_matrix": r["bound_matrix"]})
    return cx


def derive(ctx: Context) -> EquivalentEvidence:
    """Both directions in each family of T over every design, the T-free bounds and the basis counterexamples."""
    space, p = ctx.space, ctx.model.p
    dec = ctx.rank_decisions
    fe_ok, kernels, rows = True, set(), []
    per_family = {f: {"if_holds": True, "only_if_holds": True, "rank_true": 0, "counterexamples": []}
                  for f in FAMILIES}
    general_sources = {"general_T_K": 0, "selection": 0, "min_norm": 0}
    class_seen: dict[str, set] = {f: set() for f in FAMILIES}
    for d in space.designs:
        ext, req = d.ext, 1 + d.h
        fe_ok &= exact_rank(ext.F_e) == req
        ker = common_kernel(ext)
        kernels.add((ker.cols, tuple(str(x) for x in ker[: ext.model.n0, :])))
        r = dec[(tuple(d.order), d.h)]
        sel_max = max(m.rank.rank for m in d.members["selection"])
        fam_rank = {"selection": sel_max == req, "min_norm": d.members["min_norm"][0].rank.rank == req,
                    "general": r["verdict"]}
        if r["verdict"] is True:
            general_sources[r["by"]] += 1
        for f, ok in fam_rank.items():
            per_family[f]["rank_true"] += ok is True
            if p >= req and ok is False:
                per_family[f]["if_holds"] = False
                key = (tuple(sorted(ext.y1)), d.h)
                if key not in class_seen[f]:  # one counterexample per (set y1, h)
                    class_seen[f].add(key)
                    per_family[f]["counterexamples"].append(_family_counterexample(f, d, r, ctx))
            if p < req and ok is True:
                per_family[f]["only_if_holds"] = False
        rows.append((d, r, req))
    undecided = [_design_key(d) for d, r, _ in rows if r["verdict"] is None]
    return EquivalentEvidence(
        names=output_names(ctx.model), p=p, n_designs=len(space.designs),
        n_p_ok=sum(1 for d in space.designs if p >= 1 + d.h), fe_ok=fe_ok, kernels=kernels, per_family=per_family,
        sel_conds=inclusion_conditions(space.designs, lambda d: d.family_verdict("selection")["ass:rank"], p),
        mn_conds=inclusion_conditions(space.designs, lambda d: d.family_verdict("min_norm")["ass:rank"], p),
        general_sources=general_sources, undecided=undecided,
        iff_P=all((r["r_P"] >= req) == (r["verdict"] is True) for _, r, req in rows) and not undecided,
        iff_bar=all((r["r_bar"] >= req) == (r["verdict"] is True) for _, r, req in rows) and not undecided,
        bar_not_enough=[{**_design_key(d), "r_bar": r["r_bar"], "r_P": r["r_P"], "needed": req}
                        for d, r, req in rows if r["r_bar"] >= req > r["r_P"]],
        n_rank_true=sum(1 for _, r, _ in rows if r["verdict"] is True),
        n_bar=sum(1 for _, r, _ in rows if r["by"] == "r_bar"), n_P=sum(1 for _, r, _ in rows if r["by"] == "r_P"),
        basis_cx=_basis_counterexamples(ctx, dec), number_ass_rank=ctx.number("ass:rank"))


def verdict(ev: EquivalentEvidence) -> str:
    """'holds' if both directions hold in every family, 'coordinate-dependent' if 'if' holds in some, else 'fails'."""
    if_all = all(v["if_holds"] for v in ev.per_family.values())
    if_any = any(v["if_holds"] for v in ev.per_family.values())
    if ev.only_if and if_all:
        return "holds"
    return "coordinate-dependent" if ev.only_if and if_any else "fails"


def preconditions(ev: EquivalentEvidence) -> list[dict]:
    """The second equality of ass:rank."""
    return [precondition("rank_F_e", "rank(F_e) = 1 + h (second equality of ass:rank)", ev.fe_ok,
                         "F_e = diag(F, -A_f), F = -B_hat_(i-1) != 0 and A_f invertible; exact rank on all designs")]


def summary(ev: EquivalentEvidence) -> str:
    """Both directions, the corrected conditions and the basis dependence, in words."""
    per, y = ev.per_family, ev.y1_text
    sel_cx, gen_cx = per["selection"]["counterexamples"], per["general"]["counterexamples"]
    ex_sel = (f"e.g. y1 = {y(sel_cx[0])}, h = {sel_cx[0]['h']}: rank {sel_cx[0]['rank_found_max_over_selection_T']}"
              f" < {sel_cx[0]['needed']}") if sel_cx else "no counterexample"
    ex_gen = "; ".join(f"y1 = {y(c)}, h = {c['h']}: rank <= {min(c['r_bar_every_T'], c['r_P_every_T'])}"
                       for c in gen_cx) or "none"
    only_if_txt = "holds for every T: G has p rows" if ev.only_if else "FAILS (a design with p < 1 + h has ass:rank)"
    if_txt = ("holds in every family" if all(v["if_holds"] for v in per.values()) else
              "fails in the families " + ", ".join(f for f in per if not per[f]["if_holds"]))
    if ev.iff_P:
        gen_iff = (f"for some T (final-value G, ass:polesF) it holds iff r_P = normal rank of C_e (sI - A_e)^-1 F_e "
                   f">= 1 + h (verified on all {ev.n_designs} designs: bound for every T, exact witness T)")
    else:
        gen_iff = f"for some T (final-value G) r_P >= 1 + h is necessary; {len(ev.undecided)} designs stay undecided"
    bx = ev.basis_cx[0] if ev.basis_cx else None
    basis_txt = ("" if bx is None else
                 f" The printed A11^+ form depends on the basis of x1: y1 = {y(bx)}, h = {bx['h']}, same T_0 and K, "
                 f"rank {bx['rank_printed_M_eq_I']} with M = I and {bx['rank_printed_M']} with another M, while the "
                 f"final-value G has rank <= r_P = {bx['r_P_every_T']} for every T.")
    return (f"The 'only if' direction (ass:rank => p >= 1 + h) {only_if_txt}. The 'if' direction "
            f"(p >= 1 + h => ass:rank) {if_txt}: selection T ({ex_sel}); for every T (final-value G), "
            f"rank G <= min(r_bar, r_P) < 1 + h on {ev.n_bar + ev.n_P - (ev.n_designs - ev.n_p_ok)} designs with "
            f"p >= 1 + h ({ex_gen}). The printed proof proves only the 'only if' direction (twice). A11 is "
            f"singular for every T.{basis_txt} Correct: for selection and min_norm T (printed form), ass:rank "
            f"holds iff {ev.cond_text()}; {gen_iff}; r_bar = rank[C_e F_e, C_e A_e N] >= 1 + h is not sufficient "
            f"({len(ev.bar_not_enough)} designs).")


def errata(ev: EquivalentEvidence) -> list[dict]:
    """The false 'if' direction, and the basis dependence of the printed ass:rank."""
    per = ev.per_family
    gen_correct = ("for some admissible T with ass:polesF (final-value G = -A21 L_F - F2): ass:rank iff the normal "
                   "rank of C_e (sI - A_e)^-1 F_e is 1 + h" if ev.iff_P else
                   "for some admissible T: normal rank of C_e (sI - A_e)^-1 F_e = 1 + h is necessary (not shown "
                   "sufficient on every design)")
    out = [erratum(
        "lem:equivalent/if", "lem:equivalent (Lemma 3) and its proof",
        "ass:rank holds iff p >= 1 + h (the proof's 'if' part shows ass:rank => p >= 1 + h, its 'only if' part "
        "the contrapositive of the same implication)",
        f"ass:rank => p >= 1 + h only (necessary, not sufficient). For the selection and min_norm T: ass:rank "
        f"iff {ev.cond_text()}. {gen_correct[0].upper() + gen_correct[1:]} (a T-free condition: rank G <= normal "
        f"rank of C_e (sI - A_e)^-1 F_e <= rank[C_e F_e, C_e A_e N] for every T, N a basis of null(C_e))",
        "counterexamples (design, h, rank found vs needed): "
        + "; ".join(f"y1 = {c['y1']}, h = {c['h']}: rank {c['rank_found_max_over_selection_T']} < {c['needed']} "
                    f"(selection T, best S = {c['T_witness_S']})" for c in per["selection"]["counterexamples"])
        + "; every T: " + "; ".join(f"y1 = {c['y1']}, h = {c['h']}: rank <= min(r_bar = {c['r_bar_every_T']}, "
                                   f"r_P = {c['r_P_every_T']}) < {c['needed']}"
                                   for c in per["general"]["counterexamples"]))]
    bx = ev.basis_cx[0] if ev.basis_cx else None
    if bx is not None:
        tk = bx.get("general_T_K") or {}
        out.append(erratum(
            "ass:rank/basis", f"ass:rank ({ev.number_ass_rank}) with T of eq. (SMO_system), used by "
                              "lem:equivalent and thm:attack_est",
            "rank(A21 A11^+ F1 - F2) = rank(F_e) = 1 + h, T defined only up to a change of basis x1 -> M x1",
            "A11 is singular for every admissible T and A11^+ does not commute with M, so the printed rank depends "
            "on M (ill-posed). Correct: rank(G) = 1 + h with the final-value G = -A21 L_F - F2, L_F = "
            "lim_{s->0} (sI - A11)^-1 F1, for a T with ass:polesF (= A21 A11^-1 F1 - F2 when A11 is invertible; "
            "invariant under M; the G of thm:attack_est's estimate); rank G <= normal rank of "
            "C_e (sI - A_e)^-1 F_e for every T",
            f"design {bx['order']}, h = {bx['h']} (y1 = {ev.y1_text(bx)}): T_0 = selection x1 = {bx['base_S']}, K = "
            f"{bx['K']}: rank(A21 A11^+ F1 - F2) = {bx['rank_printed_M_eq_I']} with M = I and {bx['rank_printed_M']} "
            f"with M = {bx['M']} (exact at the parameter values); at that T ass:polesF is "
            f"{bx['polesF_at_this_T']} (poles of (A11, F1) {bx['poles_A11_F1_at_this_T']}: no final value). "
            f"Final-value G: rank <= r_P = {bx['r_P_every_T']} < {bx['needed']} for every T; on the general "
            f"family's T_K rank {tk.get('rank_final_value')}, same G for M: {tk.get('final_value_G_same_for_M')} "
            f"(printed form there: {tk.get('rank_printed_M_eq_I')} with M = I, {tk.get('rank_printed_M')} with M); "
            f"{len(ev.bar_not_enough)} designs with r_bar >= 1 + h > r_P ({len(ev.basis_cx)} classes of set y1 and "
            f"h, each with such an M)"))
    return out


def headline(ev: EquivalentEvidence) -> str:
    """The verdict in one line (the verdict table of claims.md)."""
    bad = [f for f, v in ev.per_family.items() if not v["if_holds"]]
    if not bad:
        return "Both directions hold in every family of T."
    return (f"'only if' holds; 'if' (p >= 1 + h => ass:rank) fails for the {', '.join(bad)} T: "
            f"ass:rank holds for some T iff r_P >= 1 + h.")


def corrected(ev: EquivalentEvidence) -> dict:
    """ass:rank for some T iff r_P >= 1 + h (decided on every design, or undecided where ev.undecided)."""
    return {"holds": None if ev.undecided else True,
            "form": "ass:rank holds for some T iff r_P = normal rank of C_e (sI - A_e)^-1 F_e >= 1 + h "
                    f"(bound and exact witness on {ev.n_designs} designs; undecided on {len(ev.undecided)})"}


def check(ctx: Context):
    """The claim record of `lem:equivalent` and its errata: :func:`derive`, then everything else from the evidence."""
    return record(ctx, sys.modules[__name__])
