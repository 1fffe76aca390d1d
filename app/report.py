"""``platoon-smo report``: regenerate every report in ``reports/`` and write its index.

Runs the subcommands in the order of the data flow (designer -> proofs -> codegen ->
simulation -> attack), each into the same directory, then writes ``README.md``,
an index that links every file and quotes the headline results from the JSON (including the
campaign in ``campaign/`` when it is there: ``platoon-smo campaign`` makes it, ``report`` does not).
Nothing here computes a result of its own: it only calls the layers below.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from platoon_smo.common.errors import ModelError
from platoon_smo.common.io import atomic_write_text

__all__ = ["HELP", "add_arguments", "run", "STEPS", "index_markdown"]

HELP = "regenerate all of reports/ (design space, claims, codegen bundle, simulations, attacks) and its index"

#: (subcommand, extra arguments), in the order of the data flow
STEPS: list[tuple[str, list[str]]] = [
    ("enumerate", []),
    ("verify", []),
    ("codegen", []),
    ("simulate", ["--scenario", "all"]),
    ("attack", ["--class", "all"]),
]


def add_arguments(p: argparse.ArgumentParser) -> None:
    """report takes only the common --params and --out."""


def _load(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _describe(name: str) -> str:
    table = {
        "design_space": "every (T_y, h) with its assumption verdicts per family of T",
        "claims": "verdict on every formal claim of the paper, and the errata",
        "codegen": "summary of the generated C observer/detector bundle",
        "sim_": "closed-loop simulation",
        "fig_": "figure",
        "attack_": "worst-case undetected attack",
    }
    for k, v in table.items():
        if name.startswith(k):
            return v
    return ""


def _findings(out: Path, attacks: dict | None) -> list[str]:
    """Contradictions with Sec. VI, computed from the JSON (no text is fixed in advance)."""
    F = []
    for p in sorted(out.glob("sim_*.json")):
        for c in (_load(p) or {}).get("errata_candidates") or []:
            if isinstance(c, dict) and "found" in c:
                F.append(f"[{p.stem}]({p.name}) `{c.get('id', '')}`: {c['found']}"
                         + (f" (paper: {c['printed']})" if c.get("printed") else ""))
            else:
                F.append(f"[{p.stem}]({p.name}): {c if isinstance(c, str) else json.dumps(c, sort_keys=True)}")
    # the classes for which Sec. VI concludes that the harm is limited
    paper = {"quantifiable": "significant, but limited harm (a low-speed crash)",
             "nonstealthy": "the potential harm while avoiding detection is very limited"}
    for c in (attacks or {}).get("classes", []):
        cmp_ = c.get("comparison", {})
        r, hc = cmp_.get("optimal_resimulated", {}), cmp_.get("handcrafted", {})
        v_opt, v_hc = r.get("closing_speed_at_crash"), hc.get("closing_speed_at_crash")
        if c.get("class") in paper and r.get("undetected") and v_opt is not None and (v_hc is None or v_opt > v_hc):
            was = (f"a crash at {v_hc} m/s" if v_hc is not None else f"no crash (min gap {hc.get('min_gap')} m)")
            F.append(f"{c.get('class')}: the paper concludes \"{paper.get(c.get('class'), '')}\"; an undetected "
                     f"attack of this class (re-simulated with the C observer) crashes at {v_opt} m/s closing speed "
                     f"after {r.get('crash_time')} s, where the paper's hand-crafted attack gives {was}.")
        if (c.get("handcrafted") or {}).get("exceeds_Delta_bar"):
            F.append(f"{c.get('class')}: the paper's hand-crafted attack violates `ass:bound` before the crash "
                     f"(max |Delta| = {c['handcrafted'].get('max_abs_Delta')} > Delta_bar until "
                     f"{c['handcrafted'].get('max_abs_Delta_until_time')} s).")
    return F


def _campaign_section(out: Path) -> list[str]:
    """The campaign of ``out/campaign/`` (written by ``platoon-smo campaign examples/campaign_paper.toml
    --out reports/campaign``, not by ``report``: it takes tens of minutes), quoted from its campaign.json."""
    cp = _load(out / "campaign" / "campaign.json")
    if not cp:
        return []
    far, runs = cp.get("false_alarm_rate") or {}, cp.get("runs") or {}

    def ci(r):
        lo, hi = (r.get("ci95") or [None, None])
        return f"{r.get('k')} of {r.get('n')} runs: {r.get('estimate')} [{lo}, {hi}]"

    L = ["## Campaign: detection statistics at scale (Dask)", "",
         f"- `{cp.get('name')}` (spec hash `{cp.get('spec_hash')}`): {runs.get('total')} runs of the C loop "
         f"({runs.get('reference')} at the nominal point), made by `platoon-smo campaign "
         f"examples/{cp.get('name')}.toml --out {out.name}/campaign`.",
         f"- False alarms of healthy runs (95 % Clopper-Pearson), per healthy attack (the pooled rate mixes their "
         f"conditions: {ci(far)}):"]
    L += [f"  - {r.get('attack')}: {ci(r)}" for r in far.get("by_variant") or []]
    L += ["- [campaign/campaign.md](campaign/campaign.md) (detection probability of each attack against its size, "
          "harm, the paper's single runs) · [campaign/campaign.json](campaign/campaign.json)", "",
          "![detection](campaign/fig_detection.png)", ""]
    return L


def index_markdown(out: Path) -> str:
    """The index ``reports/README.md``: links and headline results, deterministic."""
    L = ["# platoon-smo reports", "",
         "Generated by `platoon-smo report` from the code in this repository; do not edit by hand. "
         "Every number below comes from the JSON file it links.", ""]
    ds = _load(out / "design_space.json")
    if ds:
        ch = ds.get("chosen") or {}
        inv = ds.get("ordering_invariance", {})
        L += ["## Design space", "",
              f"- {len(ds.get('designs', []))} designs of model `{ds['model']['name']}`; "
              f"ordering invariance {'holds' if inv.get('holds') else 'FAILS'} ({inv.get('groups')} classes).",
              f"- Chosen by the Sec. V rule: order {ch.get('order')}, h = {ch.get('h')}, "
              f"x1 = {ch.get('witness')}.",
              "- [design_space.md](design_space.md) · [design_space.json](design_space.json)", ""]
    cl = _load(out / "claims.json")
    if cl:
        L += ["## Claims of the paper", "", "| claim | number | verdict | summary |", "|---|---|---|---|"]
        for c in cl.get("claims", []):
            summary = str(c.get("summary", "")).replace("|", "\\|").replace("\n", " ")
            L.append(f"| `{c.get('id')}` | {c.get('number')} | **{c.get('verdict')}** | {summary} |")
        L += ["", f"{len(cl.get('errata', []))} errata: see [claims.md](claims.md) · [claims.json](claims.json)", ""]
    cg = _load(out / "codegen.json")
    if cg:
        d = cg.get("design", {})
        L += ["## Generated observer and detector", "",
              f"- Design order {d.get('order')}, h = {d.get('h')}; dt = {cg.get('dt')} s, {cg.get('method')}; "
              f"threshold mode `{(cg.get('default_config') or {}).get('threshold_mode')}`; "
              f"{len(cg.get('files', []))} files in [{cg.get('bundle_dir')}/]({cg.get('bundle_dir')}/) "
              f"(integrator's guide: [{cg.get('bundle_dir')}/README.md]({cg.get('bundle_dir')}/README.md)).",
              f"- Errata the generated code relies on: {', '.join(f'`{e}`' for e in cg.get('errata', []))}.",
              "- [codegen.json](codegen.json)", ""]
    sims = sorted(p for p in out.glob("sim_*.json"))
    if sims:
        L += ["## Simulations (generated C observer in the loop)", "",
              "| scenario | first alarm [s] | crash [s] | rel. speed at crash [m/s] | checks |",
              "|---|---|---|---|---|"]
        for p in sims:
            s = _load(p) or {}
            checks = s.get("checks", {})
            word = {True: "pass", False: "**FAIL**", None: "undecidable"}
            passed = [f"{k}: {word[v.get('pass')]}" for k, v in sorted(checks.items())]
            crash = s.get("crash") or {}
            L.append(f"| [{p.stem}]({p.name}) | {s.get('first_alarm_time')} | {crash.get('time', '—')} | "
                     f"{crash.get('rel_speed', '—')} | {'; '.join(passed)} |")
        L += ["", "Figures (Fig. 1 to 3 of the paper, three attack scenarios side by side): "
              "[fig_estimates.png](fig_estimates.png) · [fig_eoi.png](fig_eoi.png) · "
              "[fig_platoon.png](fig_platoon.png)", "", "![platoon](fig_platoon.png)", ""]
    at = _load(out / "attack_summary.json")
    if at:
        L += ["## Worst-case undetected attacks (cvxpy + Clarabel)", "",
              "| class | optimal: crash [s] / closing speed [m/s] | re-simulated in C: undetected, margin | "
              "paper's hand-crafted attack: crash [s] / closing speed / min gap [m] |", "|---|---|---|---|"]
        for c in at.get("classes", []):
            cmp_ = c.get("comparison", {})
            o, r, hc = cmp_.get("optimal_program", {}), cmp_.get("optimal_resimulated", {}), cmp_.get("handcrafted", {})
            L.append(f"| {c.get('class')} | {o.get('crash_time')} / {o.get('closing_speed_at_crash')} | "
                     f"{'yes' if r.get('undetected') else '**no**'}, {r.get('threshold_margin')} | "
                     f"{hc.get('crash_time')} / {hc.get('closing_speed_at_crash')} / {hc.get('min_gap')} |")
        L += ["", "- [attack_summary.md](attack_summary.md) · [attack_summary.json](attack_summary.json)", ""]
    L += _campaign_section(out)
    findings = _findings(out, at)
    if findings:
        L += ["## Findings of the simulation and optimisation layers", "",
              "Where the closed loop or the attack programs contradict the paper's Sec. VI (the proofs layer "
              "cannot see these results: data flows one way).", ""] + [f"- {f}" for f in findings] + [""]
    files = sorted(p.name for p in out.iterdir() if p.is_file() and p.name != "README.md" and not p.name.startswith("."))
    dirs = sorted(p.name for p in out.iterdir() if p.is_dir())
    L += ["## All files", ""]
    L += [f"- [{f}]({f}) {('— ' + _describe(f)) if _describe(f) else ''}".rstrip() for f in files]
    L += [f"- [{d}/]({d}/)" for d in dirs]
    return "\n".join(L) + "\n"


def run(args) -> int:
    """Run every step of STEPS into args.out, then write the index."""
    from .cli import COMMANDS, build_parser

    out: Path = args.out
    missing = [name for name, _ in STEPS if name not in COMMANDS]
    if missing:  # a build without a layer cannot regenerate reports/ in full
        raise ModelError(f"report: subcommands {missing} are not registered in platoon_smo.cli.COMMANDS")
    steps = STEPS
    parser = build_parser()
    for k, (name, extra) in enumerate(steps, 1):
        argv = [name, "--out", str(out), *extra]
        if args.params is not None:
            argv += ["--params", str(args.params)]
        print(f"[{k}/{len(steps)}] platoon-smo {' '.join(argv)}", file=sys.stderr, flush=True)
        t0 = time.monotonic()
        sub = parser.parse_args(argv)
        status = sub.func(sub)
        if status != 0:
            print(f"report: step {name} failed with status {status}", file=sys.stderr)
            return status
        print(f"      done in {time.monotonic() - t0:.1f} s", file=sys.stderr, flush=True)
    atomic_write_text(out / "README.md", index_markdown(out))
    print(f"wrote {out / 'README.md'}")
    return 0
