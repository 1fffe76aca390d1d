"""claims.json and claims.md: every verdict of the proofs layer as data and as a document to read.

``verify_document(ctx)`` runs every claim module (:mod:`platoon_smo.proofs.claims`), the general-T search
(:mod:`platoon_smo.proofs.general_T`) and the stealthy classes of every design, and returns the JSON document;
``claims_markdown(doc)`` renders it for a human reader.  Both are deterministic.
"""

from __future__ import annotations

import json

from .claims import Context, check_all, check_modules

__all__ = ["verify_document", "claims_markdown", "general_family_decided", "VERDICT_MEANING", "SIDE_MODULES"]

#: what each verdict means (printed in claims.md)
VERDICT_MEANING = {
    "holds": "the statement is true as printed, under its own hypotheses",
    "holds-with-conditions": "true only under conditions the paper does not state (listed), or in a corrected form",
    "coordinate-dependent": "true for some choices of the transformation T and false for others",
    "fails": "false as printed; a verified counterexample is given and the toolkit uses the corrected form",
}


def general_family_decided(ctx: Context) -> dict:
    """ctx.general with ``ass:rank`` decided as `lem:equivalent` decides it (computed once: ``ctx.general_decided``).

    ass:rank is decided in the basis-invariant final-value form (erratum ``ass:rank/basis``,
    :func:`platoon_smo.proofs.rank.decided_general_family`): False where the T-free bound
    min(r_bar, r_P) < 1 + h, True only with an exact witness T that satisfies ass:polesF and has
    rank(-A21 L_F - F2) = 1 + h, None otherwise.  "all" is True only when that witness also passes
    ass:polesE, False when ass:rank is False, else None.
    """
    return ctx.general_decided


#: claim modules a two-process verify checks in the second process: none of them reads ctx.general,
#: and together they take about half of the work (the general-T family, lem:equivalent, the all-time
#: thresholds and the stealthy classes of every design stay in the first)
SIDE_MODULES = ("prop_err_bounds", "thm_threshold", "lem_attack_est", "lem_undetectable", "thm_undetectable")


def _side_checks(params_path, names) -> dict:
    """check_modules in a spawned worker, on a Context of its own loaded from the same parameter file."""
    return check_modules(Context.load(params_path, progress=False), names)


def verify_document(ctx: Context, progress: bool | None = None, jobs: int = 1, params_path=None) -> dict:
    """The claims.json document: {"claims", "errata", "stealthy", ...} (deterministic).

    ``jobs=2`` checks :data:`SIDE_MODULES` in a second (spawned) process on a Context loaded from
    ``params_path`` (the file ``ctx`` was loaded from; None: Table 1) while this one checks the others;
    the document is the same as with ``jobs=1`` (every module reads only its Context).
    """
    from .claims import MODULES
    from .stealthy import stealthy_classes

    if jobs not in (1, 2):
        raise ValueError(f"jobs must be 1 or 2; got {jobs!r}")
    done = None
    if jobs == 2:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn")) as pool:
            fut = pool.submit(_side_checks, params_path, SIDE_MODULES)
            done = check_modules(ctx, [m for m in MODULES if m not in SIDE_MODULES])
            stealthy = stealthy_classes(ctx.space, general_family_decided(ctx))
            done.update(fut.result())
    claims, errata = check_all(ctx, progress, done=done)
    if done is None:
        stealthy = stealthy_classes(ctx.space, general_family_decided(ctx))
    return {
        "paper": "Keijzer & Ferrari, Detection of Network and Sensor Cyber-Attacks in Platoons of Cooperative "
                 "Autonomous Vehicles: a Sliding-Mode Observer Approach (proofs/data/paper.tex)",
        "model": ctx.model.name,
        "params": ctx.params.source,
        "verdicts": VERDICT_MEANING,
        "claims": claims,
        "errata": errata,
        "stealthy": stealthy,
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
