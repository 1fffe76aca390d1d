"""claims.json and claims.md: every verdict of the proofs layer as data and as a document to read.

``verify_document(ctx)`` runs every claim module (:mod:`platoon_smo.proofs.claims`), the general-T search
(:mod:`platoon_smo.proofs.general_T`) and the stealthy classes of every design, and returns the JSON document;
``claims_markdown(doc)`` renders it for a human reader.  Both are deterministic.
"""

from __future__ import annotations

import re

from platoon_smo.common.numbers import MISSING, readable

from .claims import Context, check_all, check_modules
from .claims._base import VERDICT_MEANING

__all__ = ["verify_document", "claims_markdown", "general_family_decided", "VERDICT_MEANING",
           "evidence_markdown", "anchor", "SIDE_MODULES"]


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
#: thresholds and thm:attack_est stay in the first; measured by CPU of each process's share, both running).
#: The second process also derives the stealthy class of every design for the document's "stealthy" list
#: (stealthy.stealthy_entries): thm:undetectable derives them all there anyway; the first only selects and
#: labels them with the general family
SIDE_MODULES = ("prop_err_bounds", "thm_threshold", "lem_attack_est", "lem_undetectable", "thm_undetectable")


def _warm() -> None:
    """The second process's imports (the claim modules and what they import), while the first enumerates."""
    from .claims import modules

    modules()


def _side_checks(params_path, names, space=None) -> tuple[dict, dict]:
    """check_modules in a spawned worker, on a Context of its own loaded from the same parameter file, and the
    stealthy entries of every design (stealthy.stealthy_entries).

    ``space``: the first process's design space of the same model and parameters (pickled: about 0.1 MB), used
    as the Context's own (the enumeration is not repeated); its content is what this Context would compute.
    """
    from .stealthy import stealthy_entries

    ctx = Context.load(params_path, progress=False)
    if space is not None:
        if space.model != ctx.model or space.params_source != ctx.params.source:
            raise ValueError(f"the design space handed to the second process is of model {space.model.name!r}, "
                             f"params {space.params_source!r}; its Context has {ctx.model.name!r}, "
                             f"{ctx.params.source!r}")
        ctx.design_space = space
    done = check_modules(ctx, names)
    return done, stealthy_entries(ctx.space)


def verify_document(ctx: Context, progress: bool | None = None, jobs: int = 1, params_path=None) -> dict:
    """The claims.json document: {"claims", "errata", "stealthy", ...} (deterministic).

    ``jobs=2`` checks :data:`SIDE_MODULES` in a second (spawned) process on a Context loaded from
    ``params_path`` (the file ``ctx`` was loaded from; None: Table 1) and given this process's design space
    (enumerated once, while the worker imports), while this one checks the others; the document is the same
    as with ``jobs=1`` (every module reads only its Context).
    """
    from .claims import MODULES
    from .limit import information_limit_section
    from .stealthy import stealthy_classes

    if jobs not in (1, 2):
        raise ValueError(f"jobs must be 1 or 2; got {jobs!r}")
    done = None
    if jobs == 2:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn")) as pool:
            warm = pool.submit(_warm)  # the worker starts and imports while this process enumerates
            space = ctx.space  # enumerated once: the worker gets this one
            fut = pool.submit(_side_checks, params_path, SIDE_MODULES, space)
            warm.result()
            done = check_modules(ctx, [m for m in MODULES if m not in SIDE_MODULES])
            general = general_family_decided(ctx)
            side, entries = fut.result()
            done.update(side)
            stealthy = stealthy_classes(ctx.space, general, entries=entries)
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
        "information_limit": information_limit_section(ctx.params),  # proofs/limit.py (cached for Table 1)
    }


def _cell(x) -> str:
    """A markdown table cell: a readable value, pipes escaped, on one line."""
    if isinstance(x, (list, tuple)) and x and all(isinstance(r, (list, tuple)) for r in x):
        s = "; ".join("[" + ", ".join(readable(v) for v in r) + "]" for r in x)  # a matrix: one row per [...]
    elif isinstance(x, (list, tuple)):
        s = ", ".join(readable(v) for v in x) if x else "(none)"
    elif isinstance(x, dict):
        s = "; ".join(f"{k}: {_cell(v)}" for k, v in x.items()) if x else "(none)"
    else:
        s = readable(x) if x is not None else MISSING
    return s.replace("|", "\\|").replace("\n", " ") or "(empty)"


def anchor(label: str) -> str:
    """The HTML id of a claim's section in claims.md (``prop:err_bounds`` -> ``prop-err_bounds``)."""
    return re.sub(r"[^A-Za-z0-9_-]", "-", label)


def _flat(d: dict, prefix: str = "") -> list[tuple[str, object]]:
    """(dotted key, value) rows of a nested dict; lists of dicts stay one value (rendered as their own table)."""
    rows = []
    for k in sorted(d):
        v, key = d[k], f"{prefix}{k}"
        if isinstance(v, dict) and v:
            rows += _flat(v, key + ".")
        else:
            rows.append((key, v))
    return rows


def _is_records(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(r, dict) for r in v)


def _records_table(rows: list[dict]) -> list[str]:
    cols = sorted({k for r in rows for k in r})
    return (["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
            + ["| " + " | ".join(_cell(r.get(c)) for c in cols) + " |" for r in rows])


def evidence_markdown(ev: dict) -> list[str]:
    """The evidence of one claim as tables: the top-level values in one table, then one table per nested
    object (rows = its dotted keys) and per list of records (columns = their keys).  ``notes`` (what a key
    means, by dotted path) becomes the third column "meaning"."""
    notes = ev.get("notes", {}) if isinstance(ev.get("notes"), dict) else {}
    ev = {k: v for k, v in ev.items() if k != "notes"}

    def table(rows, prefix=""):
        plain = [(k, v) for k, v in rows if not _is_records(v)]
        meant = any(prefix + k in notes for k, _ in plain)
        out = (["| quantity | value | meaning |", "|---|---|---|"] if meant else
               ["| quantity | value |", "|---|---|"])
        for k, v in plain:
            m = f" {_cell(notes[prefix + k])} |" if prefix + k in notes else " |"
            out.append(f"| {k} | {_cell(v)} |" + (m if meant else ""))
        tails = []
        for k, v in rows:
            if _is_records(v):
                tails += ["", f"**{prefix + k}** ({len(v)} rows)", ""] + _records_table(v)
        return (out if plain else []) + tails

    top = [(k, v) for k, v in sorted(ev.items()) if not (isinstance(v, dict) and v)]
    L = table(top)
    for k in sorted(ev):
        v = ev[k]
        if isinstance(v, dict) and v:
            block = table(_flat(v), k + ".")
            L += (["", f"**{k}**", ""] if block and block[0] else []) + block  # records only: their own headings
    return L


def claims_markdown(doc: dict) -> str:
    """claims.md: the verdict vocabulary, a one-page verdict table, one section per claim (headed by its compiled
    number and label, evidence as tables), the errata table and the stealthy classes.  Numbers are shown to 4
    significant digits (claims.json keeps them in full)."""
    L = ["# Claims of the paper, checked", "",
         f"Paper: {doc['paper']}. Model `{doc['model']}`, parameters `{doc['params']}`. Generated by "
         "`platoon-smo verify`; do not edit. Every verdict is re-derived by the test suite. Numbers are shown to "
         "4 significant digits; claims.json has them in full.", "",
         "## Verdicts", "",
         "| claim | verdict | corrected form | in one line |", "|---|---|---|---|"]
    for c in doc["claims"]:
        cor = c.get("corrected")
        cf = MISSING if cor is None else {True: "holds", False: "**fails**", None: "undecided"}[cor["holds"]]
        L.append(f"| [{c['number']}](#{anchor(c['id'])}) `{c['id']}` | **{c['verdict']}** | {cf} | "
                 f"{_cell(c.get('headline') or c['summary'])} |")
    L += ["", "What the verdicts mean (a verdict judges the statement as printed; the column \"corrected form\" "
          "says whether the corrected statement given in the claim's section holds):", "",
          "| verdict | meaning |", "|---|---|"]
    order = [k for k in VERDICT_MEANING if k in doc["verdicts"]] + sorted(set(doc["verdicts"]) - set(VERDICT_MEANING))
    L += [f"| **{k}** | {_cell(doc['verdicts'][k])} |" for k in order]
    for c in doc["claims"]:
        L += ["", f'<a id="{anchor(c["id"])}"></a>', "", f"## {c['number']}: `{c['id']}`", "",
              f"**Verdict: {c['verdict']}.** {readable(c.get('headline', ''))}", "",
              f"*Statement (our words).* {readable(c['statement'])}", "", f"*Finding.* {readable(c['summary'])}", ""]
        cor = c.get("corrected")
        if cor is not None:
            h = {True: "holds", False: "fails", None: "undecided"}[cor["holds"]]
            L += [f"*Corrected form ({h}).* {readable(cor['form'])}", ""]
        L += ["*Preconditions.*", "", "| precondition | holds | detail |", "|---|---|---|"]
        for p in c["preconditions"]:
            h = {True: "yes", False: "**no**", None: MISSING}[p["holds"]]
            L.append(f"| {_cell(p['name'])} | {h} | {_cell(p.get('detail', ''))} |")
        L += ["", "*Evidence.*", ""] + evidence_markdown(c["evidence"])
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
            L.append(f"| {_cell(d.get('order'))} | {_cell(d.get('h'))} | {_cell(d.get('Delta_y1', ''))} | "
                     f"{_cell(d.get('rank_G'))} | {_cell(d.get('description', ''))} |")
    if doc.get("information_limit"):
        from .limit import limit_markdown

        L += limit_markdown(doc["information_limit"])
    return "\n".join(L) + "\n"
