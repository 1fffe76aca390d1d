"""claims.json and claims.md: every verdict of the proofs layer as data and as a document to read.

``verify_document(ctx)`` runs every claim module (:mod:`proofs.claims`), the general-T search
(:mod:`proofs.general_T`) and the stealthy classes of every design, and returns the JSON document;
``claims_markdown(doc)`` renders it for a human reader.  Both are deterministic.
"""

from __future__ import annotations

import ast
import json

from .claims import Context, check_all

__all__ = ["verify_document", "claims_markdown", "general_family_decided", "VERDICT_MEANING"]

#: what each verdict means (printed in claims.md)
VERDICT_MEANING = {
    "holds": "the statement is true as printed, under its own hypotheses",
    "holds-with-conditions": "true only under conditions the paper does not state (listed), or in a corrected form",
    "coordinate-dependent": "true for some choices of the transformation T and false for others",
    "fails": "false as printed; a verified counterexample is given and the toolkit uses the corrected form",
}


def general_family_decided(ctx: Context) -> dict:
    """ctx.general with ``ass:rank`` decided where `lem:equivalent`'s analysis decides it.

    proofs.general_T leaves ass:rank undecided (None) where its T_K does not reach rank 1 + h.  Two
    further facts from :mod:`proofs.claims.equivalent` decide it: the T-free bound
    rank G <= r_bar = rank [C_e F_e, C_e A_e N] (False where r_bar < 1 + h, for every T), and an exact
    witness T = [[M, -M K], [0, I]] T_0 (True).  "all" (one T for the three assumptions) becomes True
    only when that witness also passes ass:polesE and ass:polesF, checked exactly; otherwise it stays
    None (no single T found, none excluded).
    """
    import sympy as sp

    from designer.assumptions import pair_poles
    from designer.transform import selection_family

    from .claims.equivalent import G_matrix, exact_rank, rank_bound, search_rank_witness

    out = {}
    for d in ctx.space.designs:
        e = dict(ctx.general[(tuple(d.order), d.h)])
        req = 1 + d.h
        if e["ass:rank"] is None:
            rbar, _ = rank_bound(d.ext.A_e, d.ext.F_e, d.ext.C_e)
            if rbar < req:
                e["ass:rank"], e["all"] = False, False
                e["rank_evidence"] = f"rank G <= r_bar = rank [C_e F_e, C_e A_e N] = {rbar} < 1 + h = {req} for every T"
            else:
                base = list(selection_family(d.ext))[0]
                w = search_rank_witness(base, ctx.vals, req)
                if w is not None:
                    e["ass:rank"] = True
                    e["rank_evidence"] = {"T": "[[M, -M K], [0, I]] T_0", "base_S": w["base_S"], "M": w["M"],
                                          "K_rank": w["K"], "rank": w["rank"]}
                    # fmt() output: nested lists of integer strings
                    M, K = (sp.Matrix([[sp.Rational(x) for x in row] for row in ast.literal_eval(w[k])])
                            for k in ("M", "K"))
                    b = {k: sp.Matrix(getattr(base, k)).xreplace(ctx.vals) for k in ("A11", "A21", "E1", "E2", "F1", "F2")}
                    Mi = M.inv()
                    A11 = M * (b["A11"] - K * b["A21"]) * Mi
                    pe = pair_poles(A11, M * (b["E1"] - K * b["E2"])).verdict
                    pf = pair_poles(A11, M * (b["F1"] - K * b["F2"])).verdict
                    G = G_matrix(A11, b["A21"] * Mi, M * (b["F1"] - K * b["F2"]), b["F2"])
                    if pe is True and pf is True and exact_rank(G) == req:
                        e["all"] = True  # else stays None: no single T found, none excluded
        out[(tuple(d.order), d.h)] = e
    return out


def verify_document(ctx: Context, progress: bool | None = None) -> dict:
    """The claims.json document: {"claims", "errata", "stealthy", ...} (deterministic)."""
    claims, errata = check_all(ctx, progress)
    from .claims.undetectable import stealthy_classes

    return {
        "paper": "Keijzer & Ferrari, Detection of Network and Sensor Cyber-Attacks in Platoons of Cooperative "
                 "Autonomous Vehicles: a Sliding-Mode Observer Approach (proofs/data/paper.tex)",
        "model": ctx.model.name,
        "params": ctx.params.source,
        "verdicts": VERDICT_MEANING,
        "claims": claims,
        "errata": errata,
        "stealthy": stealthy_classes(ctx, general=general_family_decided(ctx)),
    }


def _cell(x) -> str:
    s = x if isinstance(x, str) else json.dumps(x, sort_keys=True)
    return s.replace("|", "\\|").replace("\n", " ")


def _evidence_lines(ev, indent: int = 0) -> list[str]:
    pad = "  " * indent
    out = []
    for k in sorted(ev) if isinstance(ev, dict) else range(len(ev)):
        v = ev[k]
        if isinstance(v, dict) and v:
            out.append(f"{pad}- **{k}**:")
            out += _evidence_lines(v, indent + 1)
        else:
            s = v if isinstance(v, str) else json.dumps(v, sort_keys=True)
            out.append(f"{pad}- **{k}**: `{s}`" if len(s) < 160 and "`" not in s else f"{pad}- **{k}**: {s}")
    return out


def claims_markdown(doc: dict) -> str:
    """claims.md: an index, one section per claim, the errata table and the stealthy classes."""
    L = ["# Claims of the paper, checked", "",
         f"Paper: {doc['paper']}. Model `{doc['model']}`, parameters `{doc['params']}`. Generated by "
         "`platoon-smo verify`; do not edit. Every verdict is re-derived by the test suite.", "",
         "Verdicts: " + "; ".join(f"**{k}**: {v}" for k, v in doc["verdicts"].items()) + ".", "",
         "| claim | number | verdict | summary |", "|---|---|---|---|"]
    for c in doc["claims"]:
        L.append(f"| [`{c['id']}`](#{c['id'].replace(':', '')}) | {c['number']} | **{c['verdict']}** | "
                 f"{_cell(c['summary'])} |")
    for c in doc["claims"]:
        L += ["", f"## {c['id'].replace(':', '')}", "",
              f"`{c['id']}` ({c['number']}): **{c['verdict']}**", "",
              f"*Statement (our words).* {c['statement']}", "", f"*Verdict.* {c['summary']}", "",
              "*Preconditions.*", "", "| precondition | holds | detail |", "|---|---|---|"]
        for p in c["preconditions"]:
            h = {True: "yes", False: "**no**", None: "n/a"}[p["holds"]]
            L.append(f"| {_cell(p['name'])} | {h} | {_cell(p.get('detail', ''))} |")
        L += ["", "*Evidence.*", ""] + _evidence_lines(c["evidence"])
    L += ["", "## Errata", "",
          f"{len(doc['errata'])} places where the paper is wrong or inconsistent. The toolkit uses the "
          "corrected form everywhere; the code names the erratum id in a comment.", "",
          "| id | where | printed | correct | evidence |", "|---|---|---|---|---|"]
    for e in doc["errata"]:
        L.append(f"| `{e['id']}` | {_cell(e['where'])} | {_cell(e['printed'])} | {_cell(e['correct'])} | "
                 f"{_cell(e['evidence'])} |")
    st = doc.get("stealthy") or []
    if st:
        L += ["", "## Stealthy attacks of every design", "",
              "Generator of all attacks with y(Delta, Delta y1) = y(0, 0) (`def:stealthy`), derived per design "
              "(`thm:undetectable` is the chosen design's case). Full expressions in claims.json under `stealthy`.",
              "", "| order | h | y1 | rank G | description |", "|---|---|---|---|---|"]
        for d in st:
            L.append(f"| {d.get('order')} | {d.get('h')} | {_cell(d.get('Delta_y1', ''))} | {d.get('rank_G')} | "
                     f"{_cell(d.get('description', ''))} |")
    return "\n".join(L) + "\n"
