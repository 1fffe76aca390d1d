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

The bound is a generic rank over the positive parameters, so at any parameter value rank G <= r_bar still
holds.  Witnesses of rank G = 1 + h are searched in the selection and min_norm members, in the general
family (ctx.general, T_K) and, where those fail, among T = [[M, -M K], [0, I]] T_0 with small integer M, K
(M changes the basis of x1, which A11^+ does not commute with); witnesses are exact at the parameter values.
"""

from __future__ import annotations

import random

import sympy as sp
from sympy.polys.matrices import DomainMatrix

from designer.assumptions import pinv
from designer.extended import ExtendedSystem
from designer.transform import Transformed

from ._base import Context, claim, erratum, fmt
from .obsdesign import _cond_text, inclusion_conditions, output_names

__all__ = ["LABEL", "check", "G_matrix", "exact_rank", "rank_bound", "common_kernel", "search_rank_witness",
           "SEARCH_SEED", "SEARCH_TRIALS"]

LABEL = "lem:equivalent"

#: seed and number of trials of the (M, K) witness search (deterministic)
SEARCH_SEED = 0
SEARCH_TRIALS = 40


def exact_rank(M: sp.Matrix) -> int:
    """Exact rank over the field of the entries (rationals or rational functions)."""
    M = sp.Matrix(M)
    if M.rows == 0 or M.cols == 0:
        return 0
    return int(DomainMatrix.from_Matrix(M).to_field().rank())


def G_matrix(A11: sp.Matrix, A21: sp.Matrix, F1: sp.Matrix, F2: sp.Matrix) -> sp.Matrix:
    """G = A21 A11^+ F1 - F2 of `ass:rank` (exact Moore-Penrose pseudo-inverse; -F2 when x1 is empty)."""
    A11, A21, F1, F2 = (sp.Matrix(X) for X in (A11, A21, F1, F2))
    if A11.rows == 0:
        return -F2
    return (A21 * pinv(A11) * F1 - F2).applyfunc(sp.cancel)


def rank_bound(A_e: sp.Matrix, F_e: sp.Matrix, C_e: sp.Matrix) -> tuple[int, sp.Matrix]:
    """r_bar = rank [C_e F_e, C_e A_e N], N a basis of null(C_e): rank G <= r_bar for every admissible T.

    Examples
    --------
    Double integrator, position measured, attack on the force (textbook):

    >>> r, W = rank_bound(sp.Matrix([[0, 1], [0, 0]]), sp.Matrix([0, 1]), sp.Matrix([[1, 0]]))
    >>> r
    1
    """
    A_e, F_e, C_e = (sp.Matrix(X) for X in (A_e, F_e, C_e))
    ns = C_e.nullspace()
    N = sp.Matrix.hstack(*ns) if ns else sp.zeros(C_e.cols, 0)
    W = sp.Matrix.hstack(C_e * F_e, (C_e * A_e * N).applyfunc(sp.cancel))
    return exact_rank(W), W


def common_kernel(ext: ExtendedSystem) -> sp.Matrix:
    """A basis of null([A_e; C_e]): unobservable modes at s = 0, eigenvectors of A11 at 0 for every T.

    v with A_e v = 0, C_e v = 0 is v = T^-1 [w; 0] for every admissible T, and then A11 w = 0, A21 w = 0.
    """
    M = sp.Matrix.vstack(sp.Matrix(ext.A_e), sp.Matrix(ext.C_e))
    ns = M.nullspace()
    return sp.Matrix.hstack(*ns) if ns else sp.zeros(ext.n, 0)


def _blocks_at(t: Transformed, vals) -> dict[str, sp.Matrix]:
    return {k: sp.Matrix(getattr(t, k)).xreplace(vals) for k in ("A11", "A21", "F1", "F2")}


def _blocks_MK(b: dict, M: sp.Matrix, K: sp.Matrix) -> dict[str, sp.Matrix]:
    """Blocks for T = [[M, -M K], [0, I]] T_0: A11 -> M (A11 - K A21) M^-1, A21 -> A21 M^-1, F1 -> M (F1 - K F2)."""
    Mi = M.inv()
    return {"A11": M * (b["A11"] - K * b["A21"]) * Mi, "A21": b["A21"] * Mi,
            "F1": M * (b["F1"] - K * b["F2"]), "F2": b["F2"]}


def search_rank_witness(base: Transformed, vals, required: int, seed: int = SEARCH_SEED,
                        trials: int = SEARCH_TRIALS) -> dict | None:
    """Deterministic search of T = [[M, -M K], [0, I]] T_0 (integer M, K in -3..3) with rank G = ``required``.

    Exact at ``vals``.  Returns {"M", "K", "rank", "trial"} as strings/ints, or None.
    """
    b = _blocks_at(base, vals)
    n1, p = b["A11"].rows, b["A21"].rows
    rng = random.Random(seed)
    for trial in range(trials):
        M = sp.Matrix(n1, n1, lambda i, j: rng.randint(-3, 3))
        K = sp.Matrix(n1, p, lambda i, j: rng.randint(-3, 3)) if trial % 2 else sp.zeros(n1, p)
        if M.det() == 0:
            continue
        bb = _blocks_MK(b, M, K)
        r = exact_rank(G_matrix(bb["A11"], bb["A21"], bb["F1"], bb["F2"]))
        if r == required:
            return {"base_S": list(base.witness), "M": fmt(M), "K": fmt(K), "rank": r, "trial": trial}
    return None


def _K_of(entry: dict) -> sp.Matrix:
    return sp.Matrix([[sp.Rational(x) for x in row] for row in entry["K"]])


def _general_rank(ctx: Context, d, req: int) -> dict | None:
    """Exact re-verification of ctx.general's T_K for ass:rank (rank at the parameter values)."""
    e = ctx.general[(tuple(d.order), d.h)]
    if e.get("K") is None or e["base"] is None or e["base"]["family"] != "selection":
        return None
    base = next(m for m in _selection(d.ext) if list(m.witness) == list(e["base"]["S"]))
    b = _blocks_at(base, ctx.vals)
    K = _K_of(e)
    bb = _blocks_MK(b, sp.eye(b["A11"].rows), K)
    r = exact_rank(G_matrix(bb["A11"], bb["A21"], bb["F1"], bb["F2"]))
    return {"base_S": list(base.witness), "K": fmt(K), "rank": r} if r == req else None


def _selection(ext):
    from designer.transform import selection_family
    return list(selection_family(ext))


def _design_key(d) -> dict:
    return {"order": list(d.order), "h": d.h, "y1": list(d.ext.y1), "y2": list(d.ext.y2)}


def check(ctx: Context):
    space = ctx.space
    names = output_names(ctx.model)
    p = ctx.model.p
    rows, fe_ok, kernels = [], True, set()
    per_family = {f: {"if_holds": True, "only_if_holds": True, "rank_true": 0, "counterexamples": []}
                  for f in ("selection", "min_norm", "general")}
    general_sources = {"selection": 0, "min_norm": 0, "general_T_K": 0, "search_M_K": 0}
    searched, bound_fail, undecided = [], [], []
    class_seen: dict[str, set] = {f: set() for f in per_family}
    for d in space.designs:
        ext, h = d.ext, d.h
        req = 1 + h
        rFe = exact_rank(ext.F_e)
        fe_ok &= rFe == req
        ker = common_kernel(ext)
        kernels.add((ker.cols, tuple(str(x) for x in ker[: ext.model.n0, :])))
        rbar, W = rank_bound(ext.A_e, ext.F_e, ext.C_e)
        sel_ranks = sorted({m.rank.rank for m in d.members["selection"]})
        mn_rank = d.members["min_norm"][0].rank.rank
        fam_rank = {"selection": max(sel_ranks) == req, "min_norm": mn_rank == req}
        # the general family: bound (every T) and witnesses
        witness = None
        if rbar < req:
            g_ok = False
            bound_fail.append({**_design_key(d), "r_bar": rbar, "needed": req, "p": p})
        else:
            m_sel = next((m for m in d.members["selection"] if m.rank.verdict), None)
            if m_sel is not None:
                witness, src = {"family": "selection", "S": list(m_sel.witness), "rank": m_sel.rank.rank}, "selection"
            elif d.members["min_norm"][0].rank.verdict:
                witness, src = {"family": "min_norm", "rank": mn_rank}, "min_norm"
            else:
                w = _general_rank(ctx, d, req)
                src = "general_T_K"
                if w is None:
                    w = search_rank_witness(_selection(ext)[0], ctx.vals, req)
                    src = "search_M_K"
                    if w is not None:
                        searched.append({**_design_key(d), **w})
                witness = None if w is None else {"family": src, **w}
            if witness is not None:
                general_sources[src] += 1
            g_ok = True if witness is not None else None
            if witness is None:
                undecided.append(_design_key(d))
        fam_rank["general"] = g_ok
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
                                   "rank_at_params": exact_rank(G_matrix(**_blocks_at(
                                       next(t for t in _selection(ext) if t.witness == best.witness), ctx.vals)))})
                    elif f == "min_norm":
                        cx.update({"rank_found": mn_rank})
                    else:
                        cx.update({"r_bar_every_T": rbar, "bound_matrix": fmt(W)})
                    per_family[f]["counterexamples"].append(cx)
            if p < req and ok is True:
                per_family[f]["only_if_holds"] = False
        rows.append({"design": d, "rbar": rbar, "req": req, "general": g_ok, "fam": fam_rank})
    # correct characterisations
    sel_conds = inclusion_conditions(space.designs, lambda d: d.family_verdict("selection")["ass:rank"], p)
    mn_conds = inclusion_conditions(space.designs, lambda d: d.family_verdict("min_norm")["ass:rank"], p)
    iff_bound = all((r["rbar"] >= r["req"]) == (r["general"] is True) for r in rows)
    n_p_ok = sum(1 for d in space.designs if p >= 1 + d.h)
    only_if = all(per_family[f]["only_if_holds"] for f in per_family)
    if_any = any(per_family[f]["if_holds"] for f in per_family)
    if_all = all(per_family[f]["if_holds"] for f in per_family)
    verdict = "holds" if (only_if and if_all) else ("coordinate-dependent" if only_if and if_any else "fails")
    cond_txt = _cond_text(sel_conds, names)
    evidence = {
        "designs": len(space.designs), "designs_with_p_ge_1+h": n_p_ok,
        "rank_F_e_equals_1+h_for_all": fe_ok,
        "A11_singular_for_every_T": {
            "holds": all(k[0] >= 1 for k in kernels),
            "null_of_[A_e;C_e]_on_x~": sorted({k[1] for k in kernels}),
            "note": "v = common shift of p_prev and p (A_e v = 0, C_e v = 0) is v = T^-1 [w; 0] with A11 w = 0 "
                    "for every admissible T: ass:rank always goes through the pseudo-inverse of a singular A11, "
                    "and A11^+ depends on T"},
        "only_if_direction": {f: per_family[f]["only_if_holds"] for f in per_family},
        "if_direction": {f: per_family[f]["if_holds"] for f in per_family},
        "rank_holds_count": {f: per_family[f]["rank_true"] for f in per_family},
        "counterexamples_if": {f: per_family[f]["counterexamples"] for f in per_family},
        "selection_family_condition": [[names[j - 1] for j in S] for S in sel_conds],
        "min_norm_family_condition": [[names[j - 1] for j in S] for S in mn_conds],
        "general_family": {"r_bar_below_1+h": len(bound_fail), "witnesses_by_source": general_sources,
                           "search_witnesses": searched, "undecided": undecided,
                           "iff_r_bar_ge_1+h_verified_on_all_designs": iff_bound and not undecided,
                           "scope": "r_bar generic over positive parameters (an upper bound at every value); "
                                    "witnesses exact at the parameter values (selection/min_norm ranks generic)"},
    }
    pre = [{"name": "rank(F_e) = 1 + h (second equality of ass:rank)", "holds": fe_ok,
            "detail": "F_e = diag(F, -A_f), F = -B_hat_(i-1) != 0 and A_f invertible; exact rank on all designs"}]
    def _y(c):
        return "[" + ", ".join(names[j - 1] for j in c["y1"]) + "]"
    sel_cx = per_family["selection"]["counterexamples"]
    gen_cx = per_family["general"]["counterexamples"]
    ex_sel = (f"e.g. y1 = {_y(sel_cx[0])}, h = {sel_cx[0]['h']}: rank {sel_cx[0]['rank_found_max_over_selection_T']}"
              f" < {sel_cx[0]['needed']}") if sel_cx else "no counterexample"
    ex_gen = "; ".join(f"y1 = {_y(c)}, h = {c['h']}" for c in gen_cx) or "none"
    only_if_txt = "holds for every T: G has p rows" if only_if else "FAILS (a design with p < 1 + h has ass:rank)"
    if_txt = ("holds in every family" if if_all else
              "fails in the families " + ", ".join(f for f in per_family if not per_family[f]["if_holds"]))
    summary = (f"The 'only if' direction (ass:rank => p >= 1 + h) {only_if_txt}. The 'if' direction "
               f"(p >= 1 + h => ass:rank) {if_txt}: selection T ({ex_sel}); for every T, r_bar = "
               f"rank[C_e F_e, C_e A_e N] bounds rank G, and r_bar < 1 + h on "
               f"{len(bound_fail) - (len(space.designs) - n_p_ok)} designs with p >= 1 + h ({ex_gen}). The printed "
               f"proof proves only the 'only if' direction (twice). A11 is singular for every T, so the rank depends "
               f"on T through A11^+. Correct: for selection and min_norm T, ass:rank holds iff {cond_txt}; for some "
               f"T it holds iff r_bar >= 1 + h (verified on all {len(space.designs)} designs: "
               f"{iff_bound and not undecided}).")
    stmt = ("Assumption ass:rank (rank(A21 A11^+ F1 - F2) = rank(F_e) = 1 + h) holds iff p >= 1 + h, i.e. the "
            "number of attacks in the state equation is at most the number of outputs.")
    errata = [erratum(
        "lem:equivalent/if", "lem:equivalent (Lemma 3) and its proof",
        "ass:rank holds iff p >= 1 + h (the proof's 'if' part shows ass:rank => p >= 1 + h, its 'only if' part "
        "the contrapositive of the same implication)",
        f"ass:rank => p >= 1 + h only (necessary, not sufficient). For the selection and min_norm T: ass:rank "
        f"iff {cond_txt}. For some admissible T: ass:rank iff rank[C_e F_e, C_e A_e N] >= 1 + h, N a basis of "
        f"null(C_e) (a T-free condition, since rank G <= rank[C_e F_e, C_e A_e N] for every T)",
        "counterexamples (design, h, rank found vs needed): "
        + "; ".join(f"y1 = {c['y1']}, h = {c['h']}: rank {c['rank_found_max_over_selection_T']} < {c['needed']} "
                    f"(selection T, best S = {c['T_witness_S']})"
                    for c in per_family["selection"]["counterexamples"])
        + "; every T: " + "; ".join(f"y1 = {c['y1']}, h = {c['h']}: rank <= {c['r_bar_every_T']} < {c['needed']}"
                                   for c in per_family["general"]["counterexamples"]))]
    return claim(ctx, LABEL, verdict, stmt, summary, evidence, pre), errata
