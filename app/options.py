"""``platoon-smo options``: the deployment options (paper T, stabilised T) side by side (option x property).

Reads what the layers below wrote, computes nothing of its own:

* ``claims.json`` -- its ``information_limit`` section (platoon_smo.proofs.limit: what any detector can see,
  the yardstick beside the options) and the finding ``thm:threshold-all-time`` (platoon_smo.proofs.claims.thm_threshold_all_time):
  per option, which attack directions are estimated (rank G), which only relative to a trusted start, and
  whether each channel's threshold holds for all time;
* ``faults.json`` and ``deploy_stabilised/faults.json`` -- the fault-injection matrix with the generated C
  in the loop (platoon_smo.simulation.faults): latched false alarms, time to clear after each fault,
  detection delay and estimate of each step attack;
* ``attack_summary.json`` and ``deploy_stabilised/attack_summary.json`` -- the worst-case undetected harm
  of each attack class, re-synthesised against each option (platoon_smo.attack);
* ``deploy_residuals/faults.json`` and ``residual_stealth.json`` -- option (c): the fault matrix of the bundle
  with the parity residuals (``faults --residuals on``), and each attack class replayed against those
  residuals (platoon_smo.attack.residual_stealth: which of the SMO's worst-case undetected attacks the residuals
  alarm, and when).

The options: **(legacy)** today's bundle, the paper's T without the fault policy (the ``legacy`` mode of
the matrix); **(a)** the paper's T with the trust-point policy (``smo_update``, the default bundle);
**(b)** the stabilised T = T_K T_0 of platoon_smo.proofs.stabilised with its all-time thresholds; **(c)** option
(a) with the finite-memory parity residuals of platoon_smo.codegen.residual in the bundle (``codegen --residuals
on``), whose alarms have all-time thresholds.
"""

from __future__ import annotations

import argparse
from contextlib import contextmanager
from pathlib import Path

from platoon_smo.common.errors import ParameterError
from platoon_smo.common.io import atomic_write_text, write_json
from platoon_smo.common.numbers import readable
from platoon_smo.common.outputs import final_path

__all__ = ["HELP", "add_arguments", "outputs", "run", "tradeoff", "markdown", "information_limit", "STABILISED_DIR",
           "RESIDUALS_DIR", "FILES"]

HELP = "the deployment options of the chosen design side by side (reads claims, faults and attack reports)"

#: where ``report`` writes the option-(b) runs of faults and attack, inside --out
STABILISED_DIR = "deploy_stabilised"
#: where ``report`` writes option (c)'s fault matrix (the bundle with the parity residuals), inside --out
RESIDUALS_DIR = "deploy_residuals"
#: what this command writes
FILES = ("options.json", "options.md")

OPTIONS = ("legacy", "a", "b", "c")
_NAMES = {"legacy": "paper's T, no fault policy (the first bundle)",
          "a": "(a) paper's T + trust-point policy (default bundle)",
          "b": "(b) stabilised T = T_K T_0, all-time thresholds",
          "c": "(c) option (a) + finite-memory parity residuals"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    """options takes only --out (the directory holding the reports it reads)."""


def outputs(args) -> list[str]:
    """What a run writes into --out."""
    return list(FILES)


def _load(path: Path) -> dict:
    """A report JSON of the layers below, read as untrusted input: a regular file, bounded, a JSON object."""
    from platoon_smo.common.limits import MAX_REPORT_JSON_BYTES
    from platoon_smo.common.validate import read_json_file

    if not path.exists() and not path.is_symlink():
        raise ParameterError(f"{path} is missing: run 'platoon-smo report' (or the command that writes it) "
                             "first") from None
    doc = read_json_file(path, "report", limit=MAX_REPORT_JSON_BYTES)
    if not isinstance(doc, dict):
        raise ParameterError(f"{path} must hold a JSON object; got {type(doc).__name__}: regenerate it with "
                             "'platoon-smo report'")
    return doc


@contextmanager
def _reading(path: Path, writer: str):
    """A report whose content is not what ``writer`` writes: one line naming it, never a traceback."""
    try:
        yield
    except (KeyError, TypeError, AttributeError, IndexError, ValueError) as exc:
        if isinstance(exc, ParameterError):
            raise
        raise ParameterError(f"{path} does not hold what '{writer}' writes ({type(exc).__name__}: {str(exc)[:80]}); "
                             f"regenerate it with 'platoon-smo {writer}'") from None


def _inputs(out: Path) -> dict[str, str]:
    """Every report options reads, relative to ``out``, and the command that writes it there."""
    o, b = str(out), str(out / STABILISED_DIR)
    return {"claims.json": f"platoon-smo verify --out {o}",
            "faults.json": f"platoon-smo faults --out {o}",
            f"{STABILISED_DIR}/faults.json": f"platoon-smo faults --deploy stabilised --t-end 30 --out {b}",
            "attack_summary.json": f"platoon-smo attack --class all --out {o}",
            f"{STABILISED_DIR}/attack_summary.json": f"platoon-smo attack --class all --deploy stabilised --out {b}",
            f"{RESIDUALS_DIR}/faults.json": f"platoon-smo faults --residuals on --out {out / RESIDUALS_DIR}",
            "residual_stealth.json": f"platoon-smo residuals --out {o}"}


def _require_inputs(out: Path) -> None:
    """Refuse, naming every missing report at once with the command that writes it."""
    for f in _inputs(out):  # present but not a regular file (a FIFO, a device): refused unread, by name
        if ((out / f).exists() or (out / f).is_symlink()) and not (out / f).is_file():
            _load(out / f)
    missing = {f: cmd for f, cmd in _inputs(out).items() if not (out / f).is_file()}
    if missing:
        n = len(missing)
        raise ParameterError(f"{out} lacks {n} input{'s' if n > 1 else ''} of 'options': "
                             + "; ".join(f"{f} (run '{cmd}')" for f, cmd in missing.items())
                             + f"; or run them all with 'platoon-smo report --out {out}'")


def _claim(claims: dict, label: str) -> dict:
    for c in claims["claims"]:
        if c["id"] == label:
            return c
    raise ParameterError(f"claims.json has no claim {label!r}; regenerate it with 'platoon-smo verify'")


def _fault_props(faults: dict, mode: str) -> dict:
    rows = faults["cases"]
    out = {"latched_healthy": None, "healthy_runs": None, "latched_fault_runs": 0, "time_to_clear": {},
           "detection_delay": {}, "estimated_within_20pct": {}, "meets_target": {}}
    hc = faults.get("healthy") or {}
    if mode in hc:
        out["latched_healthy"] = hc[mode]["latched"]
        out["healthy_runs"] = hc[mode]["recordings"]
    for r in rows:
        m = r[mode]
        if r["attack"]:
            out["detection_delay"][r["case"]] = m.get("detection_delay_max")
            out["estimated_within_20pct"][r["case"]] = m.get("estimated_within_20pct")
            out["meets_target"][r["case"]] = m.get("meets_target")
        else:
            out["latched_fault_runs"] += int(m["latched_runs"])
            out["time_to_clear"][r["case"]] = m.get("time_to_clear_max")
    return out


def _harm(attacks: dict) -> dict:
    out = {}
    for doc in attacks["classes"]:
        h = doc["harm"]
        rs = doc.get("resimulation") or {}
        out[doc["class"]] = {"kind": h["kind"], "closing_speed_at_crash": h.get("closing_speed_at_crash"),
                             "crash_time": h.get("crash_time"), "min_gap": h.get("min_gap"),
                             "undetected_in_C_loop": rs.get("undetected")}
    return out


def _residual_harm(harm: dict, stealth: dict) -> dict:
    """Option (c)'s worst undetected harm: option (a)'s, except the classes whose worst case the residuals alarm
    (residual_stealth.json: the class's attack replayed against the bundle with the residuals)."""
    out = {}
    for cls, h in harm.items():
        rep = (stealth.get("classes") or {}).get(cls) or {}
        if rep.get("alarmed"):
            out[cls] = {**h, "alarmed_by_residuals_at": rep["first_alarm_time"], "attack_onset": rep["attack_onset"]}
        else:
            out[cls] = dict(h)
    return out


def _residual_props(stealth: dict) -> dict:
    """The residuals of option (c)'s bundle: their names and the time each needs to re-arm after a gap (none when
    the study does not apply to the model: residual_stealth.json then records why)."""
    if not stealth.get("applicable"):
        return {"residuals": None, "residual_rearm_s": None}
    rb = stealth["residual_bundle"]
    return {"residuals": list(rb["names"]),
            "residual_rearm_s": {k: v.get("rearm_s") for k, v in rb["per_residual"].items()}}


def information_limit(claims: dict) -> list[dict] | None:
    """What ANY detector with zero false alarms can see (claims.json's ``information_limit``, proofs/limit.py).

    One row per attack direction and size: detectable? and the guaranteed delay [s] under each uncertainty
    model ("paper": any |eta~| <= eta_bar; "structured": an unknown constant tau_{i-1}), and the typical delay
    (median over the campaign's noise seeds) under the structured model.  None when claims.json has no
    computed section (a model the limit does not apply to)."""
    sec = claims.get("information_limit")
    if not sec or not sec.get("applicable"):
        return None
    rows: dict[tuple, dict] = {}
    for r in sec["rows"]:
        key = (r["attack"], r["size"])
        row = rows.setdefault(key, {"attack": r["attack"], "size": r["size"], "unit": r["unit"]})
        row[r["uncertainty"]] = {"detectable": r["detectable"], "guaranteed_delay_s": r["guaranteed_delay_s"],
                                 "typical_delay_s": (r.get("typical_delay_s") or {}).get("median")}
    return [rows[k] for k in sorted(rows, key=lambda k: (k[0], k[1]))]


def tradeoff(out: str | Path, campaigns: str | Path | None = None) -> dict:
    """The option x property table as data (see the module docstring for the sources).

    Raises
    ------
    ParameterError
        A source report is missing or malformed (the message names the file and the command that writes it).
    """
    out = Path(out)
    camp = out if campaigns is None else Path(campaigns)  # the campaign folders (not written by 'report')
    _require_inputs(out)
    paths = {"claims": out / "claims.json", "fa": out / "faults.json", "fb": out / STABILISED_DIR / "faults.json",
             "ha": out / "attack_summary.json", "hb": out / STABILISED_DIR / "attack_summary.json",
             "fc": out / RESIDUALS_DIR / "faults.json", "hc": out / "residual_stealth.json"}
    docs = {k: _load(p) for k, p in paths.items()}
    with _reading(paths["claims"], "verify"):
        finding = _claim(docs["claims"], "thm:threshold-all-time")["evidence"]
        trust = {"a": finding["paper_T"], "b": finding["option_b"]}
    table = {}
    for opt in OPTIONS:
        src = trust["b" if opt == "b" else "a"]
        fk, hk = {"b": ("fb", "hb"), "c": ("fc", "ha")}.get(opt, ("fa", "ha"))
        with _reading(paths["claims"], "verify"):
            axes = src["attacks"]["axes"]
            entry = {
                "name": _NAMES[opt],
                "rank_G": src["attacks"]["rank_G"],
                "estimated": [k for k, v in axes.items() if v["quantifiable"] and not v["trust_relative"]],
                "estimated_only_from_a_trusted_start": [k for k, v in axes.items() if v["trust_relative"]],
                "not_estimated": [k for k, v in axes.items() if not v["quantifiable"]],
                "threshold_status": src["status"],
                "all_time_on_every_channel": all(s == "all time" for s in src["status"].values()),
            }
        with _reading(paths[fk], "faults"):
            entry.update(_fault_props(docs[fk], "policy" if opt != "legacy" else "legacy"))
        with _reading(paths[hk], "attack"):
            entry["worst_undetected_harm"] = _harm(docs[hk])
        entry["realistic_false_alarms"] = _realistic_far(camp, opt)
        if opt == "c":
            with _reading(paths["hc"], "residuals"):
                entry["worst_undetected_harm"] = _residual_harm(entry["worst_undetected_harm"], docs["hc"])
                entry.update(_residual_props(docs["hc"]))
        table[opt] = entry
    with _reading(paths["claims"], "verify"):
        limit = information_limit(docs["claims"])
    return {"options": table, "channels": list(trust["a"]["status"]), "information_limit": limit,
            "sources": ["claims.json (thm:threshold-all-time, information_limit)", "faults.json",
                        f"{STABILISED_DIR}/faults.json",
                        "attack_summary.json", f"{STABILISED_DIR}/attack_summary.json",
                        f"{RESIDUALS_DIR}/faults.json", "residual_stealth.json"],
            "default": _default_option(table),
            "default_rule": _default_rule(table)}


#: the options the default can be (the legacy bundle has no fault policy)
_CANDIDATES = ("a", "b", "c")
#: the campaign folders (next to the reports, made by 'platoon-smo campaign') that measure an option's false alarms
#: under the realistic healthy inputs: option -> folder
REALISTIC = {"a": "campaign_realistic", "c": "campaign_residuals"}


def _realistic_far(out: Path, opt: str) -> dict | None:
    """An option's false-alarm rate over its realistic-input campaign (k, n, ci95), None when not measured."""
    folder = REALISTIC.get(opt)
    if folder is None or not (out / folder / "campaign.json").is_file():
        return None
    far = _load(out / folder / "campaign.json").get("false_alarm_rate") or {}
    return {"k": far.get("k"), "n": far.get("n"), "ci95": far.get("ci95"), "campaign": folder}


def _score(o: dict) -> tuple:
    """How an option ranks for the default: no latched false alarm in the fault matrix (healthy drives and fault
    runs); then the fewest false alarms under the realistic inputs (an option not measured there ranks last); then
    the attack cases of the fault matrix that meet their target; then the attack directions it estimates."""
    clean = (o["latched_healthy"] or 0) == 0 and o["latched_fault_runs"] == 0
    far = o.get("realistic_false_alarms")
    rate = far["k"] / far["n"] if far and far.get("n") else float("inf")
    return (clean, -rate, sum(bool(v) for v in o["meets_target"].values()), len(o["estimated"]))


def _default_option(table: dict) -> str:
    """The option the table shows best (:func:`_score`; ties go to the earlier of (a), (b), (c))."""
    return max(_CANDIDATES, key=lambda k: (_score(table[k]), -_CANDIDATES.index(k)))


def _default_rule(table: dict) -> str:
    """Why :func:`_default_option` chose its option, from the table's own numbers."""
    best = _default_option(table)
    parts = []
    for k in _CANDIDATES:
        o = table[k]
        met = sum(bool(v) for v in o["meets_target"].values())
        far = o.get("realistic_false_alarms")
        fa = f"{far['k']} of {far['n']} realistic healthy runs with an alarm" if far else "not measured on realistic inputs"
        parts.append(f"({k}) {(o['latched_healthy'] or 0) + o['latched_fault_runs']} latched false alarms, {fa}, "
                     f"{met} of {len(o['meets_target'])} attack cases meeting their target")
    return (f"the table's best is option ({best}): no latched false alarm in the fault matrix first, then the fewest "
            f"false alarms under the realistic inputs, then the most attack cases meeting their target: "
            + "; ".join(parts))


def _cell(x) -> str:
    if x is None:
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.4g}"
    if isinstance(x, (list, tuple)):
        return ", ".join(map(str, x)) if x else "none"
    return str(x)


def _harm_cell(o: dict, cls: str):
    """The worst undetected harm of a class, or when the residuals alarm that worst case."""
    h = o["worst_undetected_harm"].get(cls) or {}
    if h.get("alarmed_by_residuals_at") is not None:
        return (f"alarmed by the residuals {h['alarmed_by_residuals_at'] - h['attack_onset']:.2g} s after the onset "
                f"(the SMO alone: {_cell(h.get('closing_speed_at_crash'))})")
    return h.get("closing_speed_at_crash")


def _limit_markdown(rows: list[dict] | None) -> list[str]:
    """The information limit beside the options: what a detector at the limit would alarm, and how soon."""
    if not rows:
        return []

    def cell(r, unc, key):
        e = r.get(unc)
        if e is None:
            return "—"
        if key == "detectable":
            return _cell(e["detectable"])
        if key == "typical_delay_s":  # measured under the campaign's noise, whatever the guarantee
            return "not detected" if e[key] is None else _cell(e[key])
        return _cell(e[key]) if e["detectable"] else "never"

    L = ["", "## The information limit (any detector)", "",
         "What ANY detector with zero false alarms can see of a step that begins mid-drive, from "
         "[claims.md](claims.md#information-limit): the yardstick for the rows above. A size the limit calls "
         "detectable but no option alarms is detection coverage the data hold and the paper's observer does not "
         "use. \"never\" is proven: under worst-case admissible noise no detector can alarm it without false alarms; "
         "the typical delay is that of the limit's own test under the campaign's noise (5 seeds).", "",
         "| attack | size | detectable? paper's model / structured | guaranteed delay [s] paper's model / "
         "structured | typical delay [s] (structured, median) |", "|---|---|---|---|---|"]
    for r in rows:
        L.append(f"| {r['attack']} | {r['size']:.4g} {r['unit']} | {cell(r, 'paper', 'detectable')} / "
                 f"{cell(r, 'structured', 'detectable')} | {cell(r, 'paper', 'guaranteed_delay_s')} / "
                 f"{cell(r, 'structured', 'guaranteed_delay_s')} | {cell(r, 'structured', 'typical_delay_s')} |")
    return L


def markdown(doc: dict) -> str:
    """The table as Markdown: one column per option, one row per property."""
    t = doc["options"]
    cols = list(OPTIONS)
    L = ["# Deployment options of the chosen design", "",
         "| property | " + " | ".join(t[o]["name"] for o in cols) + " |",
         "|---|" + "---|" * len(cols)]

    def row(label, fn):
        L.append(f"| {label} | " + " | ".join(_cell(fn(t[o])) for o in cols) + " |")

    row("rank G (attack directions estimated)", lambda o: o["rank_G"])
    row("estimated", lambda o: o["estimated"])
    row("estimated only from a trusted start", lambda o: o["estimated_only_from_a_trusted_start"])
    row("not estimated (detected while they change)", lambda o: o["not_estimated"])
    for c in doc["channels"]:
        row(f"threshold on {c}", lambda o, c=c: o["threshold_status"][c])
    row("latched false alarms, healthy drives (measurement start)",
        lambda o: None if o["latched_healthy"] is None else f"{o['latched_healthy']} of {o['healthy_runs']}")
    row("latched false alarms, fault runs", lambda o: o["latched_fault_runs"])
    cases = sorted({k for o in t.values() for k in o["time_to_clear"]})
    for k in cases:
        row(f"time to clear after {k} [s]", lambda o, k=k: o["time_to_clear"].get(k))
    attacks = sorted({k for o in t.values() for k in o["detection_delay"]})
    for k in attacks:
        row(f"{k}: detection delay [s] / estimated within 20 %",
            lambda o, k=k: f"{_cell(o['detection_delay'].get(k))} / {_cell(o['estimated_within_20pct'].get(k))}")
    classes = sorted({k for o in t.values() for k in o["worst_undetected_harm"]})
    for k in classes:
        row(f"worst undetected {k} attack: closing speed at crash [m/s]", lambda o, k=k: _harm_cell(o, k))
    row("false alarms under realistic inputs (campaign)", lambda o: None if not o.get("realistic_false_alarms") else
        f"{o['realistic_false_alarms']['k']} of {o['realistic_false_alarms']['n']} "
        f"(`{o['realistic_false_alarms']['campaign']}/`)")
    row("parity residuals (all-time thresholds)", lambda o: o.get("residuals"))
    row("residual re-arm after a gap [s], longest",
        lambda o: max(o["residual_rearm_s"].values()) if o.get("residual_rearm_s") else None)
    L += _limit_markdown(doc.get("information_limit"))
    L += ["", f"Default: {doc['default_rule']}.", "",
          "Sources: " + ", ".join(f"`{s}`" for s in doc["sources"]) + ". The legacy and (a) columns share the "
          "paper's T, so their attack synthesis is the same; (b)'s is re-run against its own thresholds; (c)'s "
          "SMO is (a)'s, and each class's worst case for (a) is replayed against its residuals "
          "([residual_stealth.md](residual_stealth.md)).", ""]
    return readable("\n".join(L))  # 4 significant digits, no Python reprs


def run(args) -> int:
    """Write DIR/options.json and DIR/options.md from the reports in DIR.

    The reports are read where they are: in the staging directory when ``report`` runs this step (the steps
    before wrote them there), else in the final DIR (a run of its own stages only what it writes).
    """
    src = args.out if (Path(args.out) / "claims.json").exists() else final_path(args, args.out)
    doc = tradeoff(src, campaigns=final_path(args, args.out))
    write_json(args.out / "options.json", doc)
    atomic_write_text(args.out / "options.md", markdown(doc))
    print(f"options: wrote {final_path(args, args.out / 'options.json')} and options.md")
    return 0
