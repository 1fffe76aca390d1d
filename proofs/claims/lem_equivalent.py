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

The printed G is not well posed: A11 is singular for every T (:func:`common_kernel`), the issue defines T
only up to a change of basis x1 -> M x1, and A11^+ does not commute with M, so rank(A21 A11^+ F1 - F2)
changes with M (erratum ``ass:rank/basis``).  The G that `thm:attack_est` uses is the final-value one,
G = -A21 L_F - F2 with L_F = lim_{s->0} (sI - A11)^-1 F1 (:func:`final_value_G`, defined where ass:polesF
holds, = A21 A11^-1 F1 - F2 for invertible A11).  It is invariant under M, and it is the value at s = 0 of
G(s) = -A21 (sI - A11)^-1 F1 - F2 = -P_B(s)^-1 P(s), P(s) = C_e (sI - A_e)^-1 F_e, P_B(s) = C_e (sI - A_e)^-1
T^-1 [0; I] (invertible), and T_K multiplies G(s) by (I + A21 (sI - A11)^-1 K)^-1 on the left.  So the
normal rank of G(s) is T-free and bounds the rank of its value at 0:

    rank G <= r_P := normal rank of C_e (sI - A_e)^-1 F_e  (<= r_bar)          (every T with ass:polesF).

The general family decides ass:rank in this final-value form (:func:`general_rank_decisions`): False where
min(r_bar, r_P) < 1 + h, True with an exact witness T (ctx.general's T_K, else a selection or min_norm T)
that satisfies ass:polesF and has rank G = 1 + h, None otherwise.  The (M, K) search of the printed form
(:func:`search_rank_witness`) is kept only as the evidence of erratum ``ass:rank/basis``.
"""

from __future__ import annotations

import ast

import sympy as sp
from platoon_smo.designer.assumptions import pair_poles
from platoon_smo.designer.transform import selection_family
from platoon_smo.proofs.rank import (blocks_at, blocks_MK, common_kernel, exact_rank, final_G, printed_G,
                                     search_rank_witness, witness_candidates)

from ..conditions import condition_text, inclusion_conditions, output_names
from ._base import Context, claim, erratum

__all__ = ["LABEL", "check"]

LABEL = "lem:equivalent"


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
              "rank_printed_M=I": exact_rank(printed_G((bI))), "rank_printed_M": w["rank"],
              "ass:polesF_at_this_T": pf.verdict, "poles_(A11,F1)_at_this_T": [str(x) for x in pf.poles],
              "r_P_every_T": r["r_P"], "r_bar": r["r_bar"]}
        tk = None if out else next((c for c in witness_candidates(d, ctx.general[(tuple(d.order), d.h)])
                                    if c[0] == "general_T_K"), None)
        if tk is not None and M.rows == tk[1].n1:  # the invariance demo once (first design)
            bk = blocks_MK(blocks_at(tk[1], ctx.vals), sp.eye(M.rows), tk[2])
            G1 = final_G((bk))
            G2 = final_G((blocks_MK(bk, M, sp.zeros(M.rows, bk["A21"].rows))))
            cx["general_T_K"] = {
                "base_S": list(tk[1].witness), "rank_final_value": None if G1 is None else exact_rank(G1),
                "final_value_G_same_for_M": G1 is not None and G2 is not None and G1 == G2,
                "rank_printed_M=I": exact_rank(printed_G((bk))),
                "rank_printed_M": exact_rank(printed_G((blocks_MK(bk, M, sp.zeros(M.rows, bk["A21"].rows)))))}
        out.append(cx)
    return out


def check(ctx: Context):
    space = ctx.space
    names = output_names(ctx.model)
    p = ctx.model.p
    dec = ctx.rank_decisions
    rows, fe_ok, kernels = [], True, set()
    per_family = {f: {"if_holds": True, "only_if_holds": True, "rank_true": 0, "counterexamples": []}
                  for f in ("selection", "min_norm", "general")}
    general_sources = {"general_T_K": 0, "selection": 0, "min_norm": 0}
    class_seen: dict[str, set] = {f: set() for f in per_family}
    for d in space.designs:
        ext, h = d.ext, d.h
        req = 1 + h
        rFe = exact_rank(ext.F_e)
        fe_ok &= rFe == req
        ker = common_kernel(ext)
        kernels.add((ker.cols, tuple(str(x) for x in ker[: ext.model.n0, :])))
        r = dec[(tuple(d.order), h)]
        sel_ranks = sorted({m.rank.rank for m in d.members["selection"]})
        mn_rank = d.members["min_norm"][0].rank.rank
        fam_rank = {"selection": max(sel_ranks) == req, "min_norm": mn_rank == req, "general": r["verdict"]}
        if r["verdict"] is True:
            general_sources[r["by"]] += 1
        for f, ok in fam_rank.items():
            per_family[f]["rank_true"] += ok is True
            if p >= req and ok is False:
                per_family[f]["if_holds"] = False
                key = (tuple(sorted(ext.y1)), h)
                if key not in class_seen[f]:  # one counterexample per (set y1, h)
                    class_seen[f].add(key)
                    cx = {**_design_key(d), "p": p, "needed": req}
                    if f == "selection":
                        best = max(d.members["selection"], key=lambda m: m.rank.rank)
                        cx.update({"rank_found_max_over_selection_T": best.rank.rank, "ranks_over_selection_T":
                                   sel_ranks, "T_witness_S": list(best.witness),
                                   "rank_at_params": exact_rank(printed_G((blocks_at(
                                       next(t for t in selection_family(ext) if t.witness == best.witness), ctx.vals))))})
                    elif f == "min_norm":
                        cx.update({"rank_found": mn_rank})
                    else:
                        cx.update({"r_bar_every_T": r["r_bar"], "r_P_every_T": r["r_P"],
                                   "bound_matrix": r["bound_matrix"]})
                    per_family[f]["counterexamples"].append(cx)
            if p < req and ok is True:
                per_family[f]["only_if_holds"] = False
        rows.append({"design": d, "r": r, "req": req})
    # correct characterisations
    sel_conds = inclusion_conditions(space.designs, lambda d: d.family_verdict("selection")["ass:rank"], p)
    mn_conds = inclusion_conditions(space.designs, lambda d: d.family_verdict("min_norm")["ass:rank"], p)
    undecided = [_design_key(x["design"]) for x in rows if x["r"]["verdict"] is None]
    iff_P = all((x["r"]["r_P"] >= x["req"]) == (x["r"]["verdict"] is True) for x in rows) and not undecided
    iff_bar = all((x["r"]["r_bar"] >= x["req"]) == (x["r"]["verdict"] is True) for x in rows) and not undecided
    bar_not_enough = [{**_design_key(x["design"]), "r_bar": x["r"]["r_bar"], "r_P": x["r"]["r_P"],
                       "needed": x["req"]} for x in rows if x["r"]["r_bar"] >= x["req"] > x["r"]["r_P"]]
    n_bar = sum(1 for x in rows if x["r"]["by"] == "r_bar")
    n_P = sum(1 for x in rows if x["r"]["by"] == "r_P")
    basis_cx = _basis_counterexamples(ctx, dec)
    n_p_ok = sum(1 for d in space.designs if p >= 1 + d.h)
    only_if = all(per_family[f]["only_if_holds"] for f in per_family)
    if_any = any(per_family[f]["if_holds"] for f in per_family)
    if_all = all(per_family[f]["if_holds"] for f in per_family)
    verdict = "holds" if (only_if and if_all) else ("coordinate-dependent" if only_if and if_any else "fails")
    cond_txt = condition_text(sel_conds, names)
    evidence = {
        "designs": len(space.designs), "designs_with_p_ge_1+h": n_p_ok,
        "rank_F_e_equals_1+h_for_all": fe_ok,
        "A11_singular_for_every_T": {
            "holds": all(k[0] >= 1 for k in kernels),
            "null_of_[A_e;C_e]_on_x~": sorted({k[1] for k in kernels}),
            "note": "v = common shift of p_prev and p (A_e v = 0, C_e v = 0) is v = T^-1 [w; 0] with A11 w = 0 "
                    "for every admissible T: ass:rank always goes through the pseudo-inverse of a singular A11, "
                    "and A11^+ depends on T, also on the basis of x1 (erratum ass:rank/basis)"},
        "only_if_direction": {f: per_family[f]["only_if_holds"] for f in per_family},
        "if_direction": {f: per_family[f]["if_holds"] for f in per_family},
        "rank_holds_count": {f: per_family[f]["rank_true"] for f in per_family},
        "counterexamples_if": {f: per_family[f]["counterexamples"] for f in per_family},
        "selection_family_condition": [[names[j - 1] for j in S] for S in sel_conds],
        "min_norm_family_condition": [[names[j - 1] for j in S] for S in mn_conds],
        "general_family": {
            "form": "final-value G = -A21 L_F - F2 (platoon_smo.proofs.derive.final_value_operator), for T with ass:polesF; "
                    "basis-invariant (erratum ass:rank/basis)",
            "rank_true": sum(1 for x in rows if x["r"]["verdict"] is True),
            "rank_false_by_r_bar": n_bar, "rank_false_by_r_P_only": n_P,
            "witnesses_by_source": general_sources, "undecided": undecided,
            "r_bar_ge_1+h_but_r_P_below": bar_not_enough,
            "iff_r_P_ge_1+h_verified_on_all_designs": iff_P,
            "iff_r_bar_ge_1+h_verified_on_all_designs": iff_bar,
            "printed_form_basis_counterexamples": basis_cx,
            "scope": "r_bar generic over positive parameters (an upper bound at every value); r_P and the "
                     "witnesses exact at the parameter values"},
    }
    pre = [{"name": "rank(F_e) = 1 + h (second equality of ass:rank)", "holds": fe_ok,
            "detail": "F_e = diag(F, -A_f), F = -B_hat_(i-1) != 0 and A_f invertible; exact rank on all designs"}]
    def _y(c):
        return "[" + ", ".join(names[j - 1] for j in c["y1"]) + "]"
    sel_cx = per_family["selection"]["counterexamples"]
    gen_cx = per_family["general"]["counterexamples"]
    ex_sel = (f"e.g. y1 = {_y(sel_cx[0])}, h = {sel_cx[0]['h']}: rank {sel_cx[0]['rank_found_max_over_selection_T']}"
              f" < {sel_cx[0]['needed']}") if sel_cx else "no counterexample"
    ex_gen = "; ".join(f"y1 = {_y(c)}, h = {c['h']}: rank <= {min(c['r_bar_every_T'], c['r_P_every_T'])}"
                       for c in gen_cx) or "none"
    only_if_txt = "holds for every T: G has p rows" if only_if else "FAILS (a design with p < 1 + h has ass:rank)"
    if_txt = ("holds in every family" if if_all else
              "fails in the families " + ", ".join(f for f in per_family if not per_family[f]["if_holds"]))
    if iff_P:
        gen_iff = (f"for some T (final-value G, ass:polesF) it holds iff r_P = normal rank of C_e (sI - A_e)^-1 F_e "
                   f">= 1 + h (verified on all {len(space.designs)} designs: bound for every T, exact witness T)")
    else:
        gen_iff = (f"for some T (final-value G) r_P >= 1 + h is necessary; {len(undecided)} designs stay undecided")
    bx = basis_cx[0] if basis_cx else None
    basis_txt = ("" if bx is None else
                 f" The printed A11^+ form depends on the basis of x1: y1 = {_y(bx)}, h = {bx['h']}, same T_0 and K, "
                 f"rank {bx['rank_printed_M=I']} with M = I and {bx['rank_printed_M']} with another M, while the "
                 f"final-value G has rank <= r_P = {bx['r_P_every_T']} for every T.")
    summary = (f"The 'only if' direction (ass:rank => p >= 1 + h) {only_if_txt}. The 'if' direction "
               f"(p >= 1 + h => ass:rank) {if_txt}: selection T ({ex_sel}); for every T (final-value G), "
               f"rank G <= min(r_bar, r_P) < 1 + h on {n_bar + n_P - (len(space.designs) - n_p_ok)} designs with "
               f"p >= 1 + h ({ex_gen}). The printed proof proves only the 'only if' direction (twice). A11 is "
               f"singular for every T.{basis_txt} Correct: for selection and min_norm T (printed form), ass:rank "
               f"holds iff {cond_txt}; {gen_iff}; r_bar = rank[C_e F_e, C_e A_e N] >= 1 + h is not sufficient "
               f"({len(bar_not_enough)} designs).")
    stmt = ("Assumption ass:rank (rank(A21 A11^+ F1 - F2) = rank(F_e) = 1 + h) holds iff p >= 1 + h, i.e. the "
            "number of attacks in the state equation is at most the number of outputs.")
    gen_correct = ("for some admissible T with ass:polesF (final-value G = -A21 L_F - F2): ass:rank iff the normal "
                   "rank of C_e (sI - A_e)^-1 F_e is 1 + h" if iff_P else
                   "for some admissible T: normal rank of C_e (sI - A_e)^-1 F_e = 1 + h is necessary (not shown "
                   "sufficient on every design)")
    errata = [erratum(
        "lem:equivalent/if", "lem:equivalent (Lemma 3) and its proof",
        "ass:rank holds iff p >= 1 + h (the proof's 'if' part shows ass:rank => p >= 1 + h, its 'only if' part "
        "the contrapositive of the same implication)",
        f"ass:rank => p >= 1 + h only (necessary, not sufficient). For the selection and min_norm T: ass:rank "
        f"iff {cond_txt}. {gen_correct[0].upper() + gen_correct[1:]} (a T-free condition: rank G <= normal rank "
        f"of C_e (sI - A_e)^-1 F_e <= rank[C_e F_e, C_e A_e N] for every T, N a basis of null(C_e))",
        "counterexamples (design, h, rank found vs needed): "
        + "; ".join(f"y1 = {c['y1']}, h = {c['h']}: rank {c['rank_found_max_over_selection_T']} < {c['needed']} "
                    f"(selection T, best S = {c['T_witness_S']})"
                    for c in per_family["selection"]["counterexamples"])
        + "; every T: " + "; ".join(f"y1 = {c['y1']}, h = {c['h']}: rank <= min(r_bar = {c['r_bar_every_T']}, "
                                   f"r_P = {c['r_P_every_T']}) < {c['needed']}"
                                   for c in per_family["general"]["counterexamples"]))]
    if bx is not None:
        tk = bx.get("general_T_K") or {}
        errata.append(erratum(
            "ass:rank/basis", f"ass:rank ({ctx.number('ass:rank')}) with T of eq. (SMO_system), used by "
                              "lem:equivalent and thm:attack_est",
            "rank(A21 A11^+ F1 - F2) = rank(F_e) = 1 + h, T defined only up to a change of basis x1 -> M x1",
            "A11 is singular for every admissible T and A11^+ does not commute with M, so the printed rank depends "
            "on M (ill-posed). Correct: rank(G) = 1 + h with the final-value G = -A21 L_F - F2, L_F = "
            "lim_{s->0} (sI - A11)^-1 F1, for a T with ass:polesF (= A21 A11^-1 F1 - F2 when A11 is invertible; "
            "invariant under M; the G of thm:attack_est's estimate); rank G <= normal rank of "
            "C_e (sI - A_e)^-1 F_e for every T",
            f"design {bx['order']}, h = {bx['h']} (y1 = {_y(bx)}): T_0 = selection x1 = {bx['base_S']}, K = "
            f"{bx['K']}: rank(A21 A11^+ F1 - F2) = {bx['rank_printed_M=I']} with M = I and {bx['rank_printed_M']} "
            f"with M = {bx['M']} (exact at the parameter values); at that T ass:polesF is "
            f"{bx['ass:polesF_at_this_T']} (poles of (A11, F1) {bx['poles_(A11,F1)_at_this_T']}: no final value). "
            f"Final-value G: rank <= r_P = {bx['r_P_every_T']} < {bx['needed']} for every T; on the general "
            f"family's T_K rank {tk.get('rank_final_value')}, same G for M: {tk.get('final_value_G_same_for_M')} "
            f"(printed form there: {tk.get('rank_printed_M=I')} with M = I, {tk.get('rank_printed_M')} with M); "
            f"{len(bar_not_enough)} designs with r_bar >= 1 + h > r_P ({len(basis_cx)} classes of set y1 and h, "
            f"each with such an M)"))
    return claim(ctx, LABEL, verdict, stmt, summary, evidence, pre), errata
