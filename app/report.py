"""``platoon-smo report``: regenerate every report in ``reports/`` and write its index.

Runs the subcommands of the data flow (designer -> proofs -> codegen -> simulation -> attack),
each into the same directory, then writes ``README.md``, an index that links every file and
quotes the headline results from the JSON.  Nothing here computes a result of its own: it only
calls the layers below.

The steps form two lanes that share no file (:data:`LANE_STEPS`): [enumerate -> verify -> simulate -> option (b)'s
faults -> option (b)'s attack] and [codegen -> faults -> option (c)'s faults -> attack -> residuals].  With ``--jobs 2`` (the
default on a machine with two or more CPUs) the second lane runs in a child process beside the first;
every step writes the same files as in the serial order, and the steps' own output is printed in step
order.  ``--jobs 1`` runs the steps one after the other.

The index also quotes the campaign in ``campaign/`` when it is there (``platoon-smo campaign`` makes it,
``report`` does not).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import sys
import time
from pathlib import Path

from platoon_smo.common.errors import ModelError
from platoon_smo.common.io import atomic_write_text
from platoon_smo.common.manifest import MANIFEST
from platoon_smo.common.numbers import readable, show, show_text

from .options import RESIDUALS_DIR, STABILISED_DIR

__all__ = ["HELP", "add_arguments", "validate", "outputs", "run", "STEPS", "LANE_STEPS", "AFTER_STEPS", "LANES", "AFTER",
           "QUICK", "REPORT_HEALTHY", "step_id", "index_markdown"]

HELP = "regenerate all of reports/ (design space, claims, codegen bundle, simulations, attacks) and its index"

#: healthy drives per mode of the report's fault matrices: what the per-case comparison needs (the false-alarm
#: statistic is the campaign's, 12 000 healthy runs, which faults.md quotes beside this count); ``faults --healthy
#: 1000`` gives the full matrix
REPORT_HEALTHY = 100

#: (subcommand, extra arguments), in the order of the data flow
STEPS: list[tuple[str, list[str]]] = [
    ("enumerate", []),
    ("verify", ["--jobs", "1"]),  # the report's --jobs runs the lanes side by side: a step adds no process
    ("codegen", []),
    ("simulate", ["--scenario", "all"]),
    ("faults", ["--healthy", str(REPORT_HEALTHY)]),
    ("faults", ["--healthy", str(REPORT_HEALTHY), "--deploy", "stabilised", "--t-end", "30",  # its hold is longer
                "--out", "{out}/" + STABILISED_DIR]),
    ("faults", ["--healthy", str(REPORT_HEALTHY), "--residuals", "on", "--no-figures",  # option (c)
                "--out", "{out}/" + RESIDUALS_DIR]),
    ("attack", ["--class", "all", "--jobs", "1"]),
    ("attack", ["--class", "all", "--jobs", "1", "--deploy", "stabilised", "--out", "{out}/" + STABILISED_DIR]),
    ("residuals", []),  # the attack classes against the opt-in parity residuals (about 25 s CPU)
    ("options", []),
]


def step_id(name: str, extra: list[str]) -> str:
    """The name of a step in :data:`LANE_STEPS`: its subcommand, ``:stabilised`` for option (b)'s, ``:residuals``
    for option (c)'s."""
    if "stabilised" in extra and "--deploy" in extra:
        return name + ":stabilised"
    return name + (":residuals" if "--residuals" in extra else "")


#: the two lanes by step: no step of one reads a file the other writes.  Option (b)'s fault matrix and attacks (their
#: own folder, STABILISED_DIR) run beside option (a)'s, one of each in each lane: verify, the simulations and option
#: (b)'s steps in one, the C bundle, option (a)'s steps and option (c)'s fault matrix (RESIDUALS_DIR) in the other,
#: where the residuals' study follows it in the same process and reuses its residual design (the LPs, about 9 s CPU);
#: the two lanes then take about as long (the longest steps are the three fault matrices)
LANE_STEPS: tuple[tuple[str, ...], tuple[str, ...]] = (
    ("enumerate", "verify", "simulate", "faults:stabilised", "attack:stabilised"),
    ("codegen", "faults", "faults:residuals", "attack", "residuals"),
)
#: the steps that read what both lanes wrote (run after them, in turn)
AFTER_STEPS: tuple[str, ...] = ("options",)


def _indices(names) -> tuple[int, ...]:
    """Indices into STEPS of the steps ``names`` (each exactly once)."""
    ids = [step_id(n, extra) for n, extra in STEPS]
    missing = [n for n in names if ids.count(n) != 1]
    if missing:
        raise ModelError(f"report: steps {missing} are not exactly one step of STEPS ({ids})")
    return tuple(ids.index(n) for n in names)


#: LANE_STEPS and AFTER_STEPS as indices into STEPS (what the runner iterates)
LANES: tuple[tuple[int, ...], tuple[int, ...]] = tuple(_indices(lane) for lane in LANE_STEPS)
AFTER: tuple[int, ...] = _indices(AFTER_STEPS)


#: --quick: the extra arguments of each step for a smoke run of the whole pipeline on short horizons (a
#: parameter file or model checked end to end in about a minute; not the committed reports/)
QUICK: dict[str, list[str]] = {
    "simulate": ["--t-end", "20", "--healthy-seeds", "1"],
    "faults": ["--seeds", "1", "--healthy", "3", "--healthy-t-end", "5"],
    "attack": ["--window", "8"],
}


#: steps that take --design (the report passes its own --design to them)
DESIGNED = frozenset({"codegen", "simulate", "faults", "attack"})


def _default_jobs() -> int:
    return 2 if (os.cpu_count() or 1) >= 2 else 1


def add_arguments(p: argparse.ArgumentParser) -> None:
    """--jobs N: 2 runs the two lanes of LANES in parallel, 1 runs every step in turn."""
    p.add_argument("--jobs", type=int, choices=(1, 2), default=_default_jobs(), metavar="N",
                   help="1: run the steps one after the other; 2: run [enumerate, verify, simulate, option (b)'s "
                        "steps] beside [codegen, faults, option (c)'s faults, attack, residuals] in two processes "
                        "(default: 2 with two or more CPUs)")
    p.add_argument("--design", default=None, metavar="ORDER:H|FILE",
                   help="the design of every step that takes one (codegen, simulate, faults, attack; option (b)'s "
                        "steps take its ORDER:H); default the chosen design of the parameters' model")
    p.add_argument("--quick", action="store_true",
                   help="a smoke run of every step on short horizons (simulate 20 s, one fault seed, an 8 s attack "
                        "window): checks a parameter file or model end to end in about a minute; needs an --out "
                        "other than reports/")


def _with_design(args) -> list[tuple[str, list[str]]]:
    """STEPS with ``--design ORDER:H`` of the report's design added to the steps of DESIGNED (none without --design),
    and the :data:`QUICK` arguments with ``--quick``."""
    model = [] if getattr(args, "model", None) is None else ["--model", str(Path(args.model).resolve())]
    quick = getattr(args, "quick", False)
    steps = [(n, extra + (QUICK.get(n, []) if quick else [])) for n, extra in STEPS]  # QUICK's last: it overrides
    if getattr(args, "design", None) is None:
        return [(n, extra + model) for n, extra in steps]
    from platoon_smo.codegen.design import choose_from_args

    c = choose_from_args(args)
    if c.deploy != "paper":
        from platoon_smo.common.errors import ParameterError
        raise ParameterError(f"--design {args.design}: the report's design must be deploy 'paper' (option (b) is "
                             f"derived from it in {STABILISED_DIR}/); the file is deploy {c.deploy!r}")
    lbl = ",".join(map(str, c.order)) + f":{c.h}"
    return [(n, extra + model + (["--design", lbl] if n in DESIGNED else [])) for n, extra in steps]


def _steps(args):
    """(name, parsed arguments) of every step, writing into ``args.out``."""
    from .cli import COMMANDS, build_parser

    missing = [name for name, _ in STEPS if name not in COMMANDS]
    if missing:  # a build without a layer cannot regenerate reports/ in full
        raise ModelError(f"report: subcommands {missing} are not registered in platoon_smo.cli.COMMANDS")
    parser = build_parser({name for name, _ in STEPS})
    subs = []
    for name, extra in _with_design(args):
        argv = _argv(name, extra, args.out, args.params)
        subs.append((argv, parser.parse_args(argv)))
    return subs


def validate(args) -> None:
    """Validate every step's arguments before the first one runs."""
    from platoon_smo.codegen.design import choose_from_args, provenance

    from .cli import validate_args

    if getattr(args, "quick", False) and Path(args.out).resolve() == (Path.cwd() / "reports").resolve():
        from platoon_smo.common.errors import ParameterError
        raise ParameterError(f"--quick writes a smoke-test report on short horizons; --out {args.out} would replace "
                             "the committed reports/: give another --out DIR")
    for _, sub in _steps(args):
        validate_args(sub)
    args.provenance = provenance(choose_from_args(args))


def outputs(args) -> list[str]:
    """What a run writes into --out: the outputs of every step and the index."""
    from .cli import command

    names = ["README.md"]
    for _, sub in _steps(args):
        if Path(sub.out) != Path(args.out):  # a step that writes into a subfolder of --out
            rel = Path(sub.out).relative_to(args.out).as_posix() + "/"
            names += [rel] if rel not in names else []
            continue
        names += [n for n in command(sub.command).output_names(sub) if n not in names]
    return names


def _load(path: Path):
    """A JSON object the run wrote, or None (missing, not a regular file, not an object)."""
    from platoon_smo.common.limits import MAX_REPORT_JSON_BYTES
    from platoon_smo.common.validate import read_json_file

    try:
        doc = read_json_file(path, "report", limit=MAX_REPORT_JSON_BYTES)
    except ValueError:  # ParameterError: missing, a FIFO, too large, not JSON, nested too deeply
        return None
    return doc if isinstance(doc, dict) else None


def _describe(name: str) -> str:
    table = {
        "design_space": "every (T_y, h) with its assumption verdicts per family of T",
        "claims": "verdict on every formal claim of the paper, and the errata",
        "codegen": "summary of the generated C observer/detector bundle",
        "sim_": "closed-loop simulation",
        "fig_": "figure",
        "attack_": "worst-case undetected attack",
        "residual_stealth": "the attack classes against the parity residuals (exact kernel decision, replays)",
        "options": "the deployment options side by side, with the information limit",
        MANIFEST: "the files of each run with their sha256, the command, parameters and package versions",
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


#: the campaign folders the index quotes when they are there (each written by ``platoon-smo campaign
#: examples/<spec>.toml --out reports/<folder>``, not by ``report``: they take tens of minutes)
CAMPAIGN_DIRS = {"campaign": "the paper's detector at scale (option (a), the paper's drive)",
                 "campaign_realistic": "option (a) under realistic healthy inputs",
                 "campaign_residuals": "option (c), the default bundle with the parity residuals",
                 "campaign_long": "20-minute drives of option (a)"}


def _campaign_section(out: Path) -> list[str]:
    """One section per campaign folder of :data:`CAMPAIGN_DIRS` under ``out``, quoted from its campaign.json."""
    L: list[str] = []
    for folder, what in CAMPAIGN_DIRS.items():
        L += _one_campaign(out, folder, what)
    return L


def _one_campaign(out: Path, folder: str, what: str) -> list[str]:
    cp = _load(out / folder / "campaign.json")
    if not cp:
        return []
    far, runs = cp.get("false_alarm_rate") or {}, cp.get("runs") or {}

    def ci(r):
        lo, hi = (r.get("ci95") or [None, None])
        return f"{r.get('k')} of {r.get('n')} runs: {r.get('estimate')} [{lo}, {hi}]"

    L = [f"## Campaign `{folder}/`: {what}", "",
         f"- `{cp.get('name')}` (spec hash `{cp.get('spec_hash')}`): {runs.get('total')} runs of the C loop "
         f"({runs.get('reference')} at the nominal point), made by `platoon-smo campaign "
         f"examples/{cp.get('name')}.toml --out DIR/{folder}` (DIR: the folder of this index).",
         "- Detectors (deploy option): " + "; ".join(f"`{k}` = {v.get('step')}, {v.get('T')}"
                                                     for k, v in sorted((cp.get("detectors") or {}).items())) + ".",
         f"- False alarms of healthy runs (95 % Clopper-Pearson), per healthy attack (the pooled rate mixes their "
         f"conditions: {ci(far)}):"]
    L += [f"  - {r.get('attack')} (`{r.get('deploy')}`, start {r.get('start')}): {ci(r)}; latched "
          f"{(r.get('latched') or {}).get('k')}" for r in far.get("by_variant") or []]
    t = cp.get("targets") or {}
    if t.get("steps"):
        met = [r for r in t["steps"] if r.get("met") is True]
        missed = [f"{r['attack']} {r['magnitude']}" for r in t["steps"] if r.get("met") is False]
        L.append(f"- Targets (campaign.md \"Targets\"): {len(met)} step rows met, {len(missed)} not"
                 + (f" ({', '.join(missed)})" if missed else "") + "; zero false alarms over >= 10^4 healthy runs: "
                 + ("met" if (t.get("false_alarms") or {}).get("met") else "not met") + ".")
    L += [f"- [{folder}/campaign.md]({folder}/campaign.md) · [{folder}/campaign.json]({folder}/campaign.json)", ""]
    if (out / folder / "fig_detection.png").is_file() and cp.get("detection"):
        L += [f"![detection]({folder}/fig_detection.png)", ""]
    return L


def index_markdown(out: Path, final: Path | None = None) -> str:
    """The index ``reports/README.md``: links and headline results, deterministic.

    ``final``: where ``out`` (a run's staging directory) is committed; the campaign, which ``report`` does not
    make, is looked up there (default ``out``)."""
    L = ["# platoon-smo reports", "",
         "Generated by `platoon-smo report` from the code in this repository; do not edit by hand. "
         "Every number below comes from the JSON file it links.", ""]
    L += _design_space_section(out) + _claims_section(out) + _options_section(out) + _codegen_section(out)
    L += _simulations_section(out)
    at = _load(out / "attack_summary.json")
    L += _attacks_section(at)
    L += _residuals_section(out)
    L += _campaign_section(out if final is None else Path(final))
    findings = _findings(out, at)
    if findings:
        L += ["## Findings of the simulation and optimisation layers", "",
              "Where the closed loop or the attack programs contradict the paper's Sec. VI (the proofs layer "
              "cannot see these results: data flows one way).", ""] + [f"- {show_text(f)}" for f in findings] + [""]
    return "\n".join(L + _files_section(out)) + "\n"


def _design_space_section(out: Path) -> list[str]:
    """The index's "Design space" section: the number of designs, ordering invariance and the chosen design."""
    ds = _load(out / "design_space.json")
    if not ds:
        return []
    ch = ds.get("chosen") or {}
    inv = ds.get("ordering_invariance", {})
    return ["## Design space", "",
            f"- {len(ds.get('designs', []))} designs of model `{ds['model']['name']}`; "
            f"ordering invariance {'holds' if inv.get('holds') else 'FAILS'} ({inv.get('groups')} classes).",
            f"- Chosen by the Sec. V rule: order {ch.get('order')}, h = {ch.get('h')}, "
            f"x1 = {ch.get('witness')}.",
            "- [design_space.md](design_space.md) · [design_space.json](design_space.json)", ""]


def _claims_section(out: Path) -> list[str]:
    """The index's "Claims of the paper" section: one row per claim with its verdict."""
    cl = _load(out / "claims.json")
    if not cl:
        return []
    L = ["## Claims of the paper", "", "| claim | number | verdict | summary |", "|---|---|---|---|"]
    for c in cl.get("claims", []):
        summary = readable(str(c.get("headline") or c.get("summary", ""))).replace("|", "\\|").replace("\n", " ")
        L.append(f"| `{c.get('id')}` | {c.get('number')} | **{c.get('verdict')}** | {summary} |")
    return L + ["", f"{len(cl.get('errata', []))} errata: see [claims.md](claims.md) · [claims.json](claims.json)", ""]


def _options_section(out: Path) -> list[str]:
    """The index's "Deployment options" section: the trade-off table as platoon-smo options wrote it."""
    opt = out / "options.md"
    if not opt.is_file():
        return []
    table = [ln for ln in opt.read_text().splitlines() if ln.startswith("|")]
    return ["## Deployment options (option x property)", "", *table, "",
            "Which to deploy and why: [options.md](options.md) · [options.json](options.json); the "
            "option-(b) fault matrix and attacks are in [deploy_stabilised/](deploy_stabilised/), option (c)'s fault "
            "matrix in [deploy_residuals/](deploy_residuals/).", ""]


def _codegen_section(out: Path) -> list[str]:
    """The index's "Generated observer and detector" section: the bundle's design, sample time and errata."""
    cg = _load(out / "codegen.json")
    if not cg:
        return []
    d = cg.get("design", {})
    return ["## Generated observer and detector", "",
            f"- Design order {d.get('order')}, h = {d.get('h')}; dt = {cg.get('dt')} s, {cg.get('method')}; "
            f"threshold mode `{(cg.get('default_config') or {}).get('threshold_mode')}`; "
            f"{len(cg.get('files', []))} files in [{cg.get('bundle_dir')}/]({cg.get('bundle_dir')}/) "
            f"(integrator's guide: [{cg.get('bundle_dir')}/README.md]({cg.get('bundle_dir')}/README.md)).",
            f"- Errata the generated code relies on: {', '.join(f'`{e}`' for e in cg.get('errata', []))}.",
            "- [codegen.json](codegen.json)", ""]


def _simulations_section(out: Path) -> list[str]:
    """The index's "Simulations" section: one row per sim_*.json (first alarm, crash, checks) and the figures."""
    sims = sorted(p for p in out.glob("sim_*.json"))
    if not sims:
        return []
    L = ["## Simulations (generated C observer in the loop)", "",
         "| scenario | first alarm [s] | crash [s] | rel. speed at crash [m/s] | checks |",
         "|---|---|---|---|---|"]
    for p in sims:
        s = _load(p) or {}
        checks = s.get("checks", {})
        word = {True: "pass", False: "**FAIL**", None: "undecidable"}
        passed = [f"{k}: {word[v.get('pass')]}" for k, v in sorted(checks.items())]
        crash = s.get("crash") or {}
        fa = s.get("first_alarm_time")
        L.append(f"| [{p.stem}]({p.name}) | {'none' if fa is None else show(fa)} | "
                 f"{'—' if crash.get('time') is None else show(crash['time'])} | "
                 f"{'—' if crash.get('rel_speed') is None else show(crash['rel_speed'])} | {'; '.join(passed)} |")
    return L + ["", "Figures (as Fig. 1 to 3 of the paper, three attack scenarios side by side): "
                "[fig_estimates.png](fig_estimates.png) · [fig_eoi.png](fig_eoi.png) · "
                "[fig_platoon.png](fig_platoon.png)", "", "![platoon](fig_platoon.png)", ""]


def _attacks_section(at: dict | None) -> list[str]:
    """The index's "Worst-case undetected attacks" section from attack_summary.json's content ``at``."""
    if not at:
        return []
    L = ["## Worst-case undetected attacks (linear programs, re-simulated in the C loop)", "",
         "| class | optimal: crash [s] / closing speed [m/s] | re-simulated in C: undetected, margin | "
         "paper's hand-crafted attack: crash [s] / closing speed / min gap [m] |", "|---|---|---|---|"]
    for c in at.get("classes", []):
        cmp_ = c.get("comparison", {})
        o, r, hc = cmp_.get("optimal_program", {}), cmp_.get("optimal_resimulated", {}), cmp_.get("handcrafted", {})
        d_ = lambda v: "—" if v is None else show(v)  # noqa: E731 - no crash / no min gap
        L.append(f"| {c.get('class')} | {d_(o.get('crash_time'))} / {d_(o.get('closing_speed_at_crash'))} | "
                 f"{'yes' if r.get('undetected') else '**no**'}, {d_(r.get('threshold_margin'))} | "
                 f"{d_(hc.get('crash_time'))} / {d_(hc.get('closing_speed_at_crash'))} / {d_(hc.get('min_gap'))} |")
    return L + ["", "The hand-crafted attack is the run of the simulation table above (`simulate --scenario`, "
                "sized on the healthy run over the whole simulation horizon), so both tables give it the same "
                "crash time and speed; the closing speed here is v_i - v_(i-1) > 0, the relative speed there "
                "v_(i-1) - v_i < 0.", "",
                "- [attack_summary.md](attack_summary.md) · [attack_summary.json](attack_summary.json)", ""]


def _residuals_section(out: Path) -> list[str]:
    """The index's "attack classes against the parity residuals" section from residual_stealth.json."""
    rs = _load(out / "residual_stealth.json")
    if not rs or not rs.get("applicable"):
        return []
    k = rs.get("kernel_inclusion") or {}
    caught = [c for c, r in (rs.get("classes") or {}).items() if r.get("alarmed")]
    missed = [c for c, r in (rs.get("classes") or {}).items() if not r.get("alarmed")]
    kernel = "yes (exact)" if k.get("stealthy_image_annihilated") and k.get("W_O_zero") else "**not established**"
    return ["## The attack classes against the parity residuals (opt-in, `codegen --residuals on`)", "",
            f"- The stealthy class of `thm:undetectable` is in the residuals' kernel: {kernel}.",
            f"- Worst-case optima (re-simulated in the C loop) the residuals alarm: {', '.join(caught) or 'none'}; "
            f"they miss: {', '.join(missed) or 'none'}.",
            "- [residual_stealth.md](residual_stealth.md) · [residual_stealth.json](residual_stealth.json)", ""]


def _files_section(out: Path) -> list[str]:
    """The index's "All files" section: every file (and the manifest, written after the index) and folder."""
    files = sorted({p.name for p in out.iterdir() if p.is_file() and p.name != "README.md"
                    and not p.name.startswith(".")} | {MANIFEST})  # the manifest is written after the index
    dirs = sorted(p.name for p in out.iterdir() if p.is_dir() and not p.name.startswith("."))
    L = ["## All files", ""]
    L += [f"- [{f}]({f}) {('— ' + _describe(f)) if _describe(f) else ''}".rstrip() for f in files]
    return L + [f"- [{d}/]({d}/)" for d in dirs]


def _argv(name: str, extra: list[str], out: Path, params) -> list[str]:
    """The step's argv; "{out}" in ``extra`` is the report's --out (a step may write into a subfolder)."""
    argv = [name, "--out", str(out), *(a.replace("{out}", str(out)) for a in extra)]
    if params is not None:
        argv += ["--params", str(params)]
    return argv


class _NoTTY(io.TextIOBase):
    """stderr for a lane running beside another: the same stream, but progress bars stay off."""

    def __init__(self, stream):
        self._stream = stream

    def write(self, text):
        return self._stream.write(text)

    def flush(self):
        self._stream.flush()

    def isatty(self):
        return False


def _cpu_seconds() -> float:
    """CPU seconds (user + system) of this process and of the children it waited for (a step's compiler runs)."""
    import resource

    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _run_step(k: int, total: int, name: str, extra: list[str], out: Path, params, capture: bool,
              final: Path | None = None):
    """Run step k (1-based) of ``total`` into ``out`` (the report's staging directory, which becomes ``final``);
    returns (status, its stdout if captured, seconds).  The step's messages name ``final``, not the stage."""
    from platoon_smo.common.outputs import final_path

    from .cli import build_parser

    argv = _argv(name, extra, out, params)
    shown = argv if final is None else _argv(name, extra, final, params)
    print(f"[{k}/{total}] platoon-smo {' '.join(shown)}", file=sys.stderr, flush=True)
    t0, c0 = time.monotonic(), _cpu_seconds()
    sub = build_parser({name}).parse_args(argv)
    if final is not None:  # what final_path(sub, ...) shows: the step's --out after the report's commit
        sub.final_out = final_path(argparse.Namespace(out=Path(out), final_out=Path(final)), Path(sub.out))
    from platoon_smo.designer.params import set_model_override

    set_model_override(getattr(sub, "model", None))  # a lane in its own process gets the report's --model too
    buf = io.StringIO()
    from platoon_smo.common.progress import Progress

    with contextlib.redirect_stdout(buf) if capture else contextlib.nullcontext(), \
            Progress(total, "report", enabled=not sys.stderr.isatty()) as beat:  # on a pipe: a line every 10 s
        beat.done, beat.note = k - 1, f"step {name}"
        status = sub.func(sub)
    dt = time.monotonic() - t0
    if status == 0:
        print(f"      {step_id(name, extra)} done in {dt:.1f} s wall, {_cpu_seconds() - c0:.1f} s CPU",
              file=sys.stderr, flush=True)
    return status, buf.getvalue(), dt


def _die_with_parent(parent: int | None = None) -> None:
    """Linux: the lane gets SIGKILL when the report process dies (a killed report leaves no orphan lane
    computing into its staging directory, holding its pipes).  Elsewhere a no-op.

    The death signal is armed only from here on: a report killed while this child was still starting (spawn,
    imports) would leave it running its whole lane.  So the child also checks that its parent ``parent`` is
    still the report, and ends at once if it is not (a SIGKILL can land during the child's start once
    enumerate is fast)."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes
    import signal

    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # pragma: no cover - not glibc
        pass
    if parent is not None and os.getppid() != parent:
        os._exit(128 + int(signal.SIGKILL))  # the report died before the death signal was armed


def _run_lane(steps, lane: tuple[int, ...], out: Path, params, conn, final: Path | None = None,
              parent: int | None = None) -> None:
    """Run the steps of one lane in a child process and send [(index, status or exception, stdout)].

    The lane stops at the first step that fails, as the serial report does.  ``parent``: the report's pid.
    """
    _die_with_parent(parent)
    sys.stderr = _NoTTY(sys.__stderr__)
    done = []
    try:
        for i in lane:
            name, extra = steps[i]
            buf = io.StringIO()
            try:
                with contextlib.redirect_stdout(buf):
                    status, _, _ = _run_step(i + 1, len(steps), name, extra, out, params, capture=False,
                                             final=final)
            except Exception as exc:  # re-raised by the parent, in step order
                done.append((i, exc, buf.getvalue()))
                break
            done.append((i, status, buf.getvalue()))
            if status != 0:
                break
    finally:
        conn.send(done)
        conn.close()


def _serial(steps, out: Path, params, only: tuple[int, ...] | None = None, final: Path | None = None) -> int:
    for k, (name, extra) in enumerate(steps, 1):
        if only is not None and k - 1 not in only:
            continue
        status, _, _ = _run_step(k, len(steps), name, extra, out, params, capture=False, final=final)
        if status != 0:
            print(f"report: step {name} failed with status {status}", file=sys.stderr)
            return status
    return 0


def _parallel(steps, lanes, out: Path, params, final: Path | None = None) -> int:
    """Lane 2 in a child process, lane 1 here; stdout of the steps in step order, the first failure wins.

    A failing step of lane 1 stops lane 2 too (the child is terminated), as it would never have
    started in the serial order.
    """
    import multiprocessing as mp

    first, second = lanes
    print(f"[lanes] {' -> '.join(steps[i][0] for i in first)} beside {' -> '.join(steps[i][0] for i in second)} "
          "(2 processes; --jobs 1 runs them in turn)", file=sys.stderr, flush=True)
    ctx = mp.get_context("spawn")
    recv, send = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_run_lane, args=(steps, second, out, params, send, final, os.getpid()),
                        name="platoon-smo report lane 2")
    child.start()
    send.close()
    mine: list[tuple[int, object, str]] = []
    theirs: list[tuple[int, object, str]] = []
    saved, sys.stderr = sys.stderr, _NoTTY(sys.stderr)
    try:
        for i in first:
            name, extra = steps[i]
            try:
                status, text, _ = _run_step(i + 1, len(steps), name, extra, out, params, capture=True, final=final)
            except Exception as exc:
                mine.append((i, exc, ""))
                break
            mine.append((i, status, text))
            if status != 0:
                break
        failed = any(isinstance(st, BaseException) or st != 0 for _, st, _ in mine)
        if not failed:
            try:
                theirs = recv.recv()
            except EOFError:  # the child died without a word (killed, out of memory)
                theirs = [(second[0], RuntimeError(f"report: lane {[steps[i][0] for i in second]} ended "
                                                   f"without a result (exit code {child.exitcode})"), "")]
    finally:
        sys.stderr = saved
        if child.is_alive() and (not theirs or failed):
            child.terminate()
        child.join()
        recv.close()
    for i, status, text in sorted(mine + theirs, key=lambda r: r[0]):
        sys.stdout.write(text)
        if isinstance(status, BaseException):
            sys.stdout.flush()
            raise status
        if status != 0:
            print(f"report: step {steps[i][0]} failed with status {status}", file=sys.stderr)
            return status
    sys.stdout.flush()
    return 0


def run(args) -> int:
    """Run every step of STEPS into args.out (the two LANES in parallel with --jobs 2, then AFTER), then the index.

    The CLI stages the whole report (:class:`platoon_smo.common.outputs.StagedRun`): the files move
    into place only after the index is written, so an interrupted report leaves the old one intact.
    """
    from platoon_smo.common.outputs import final_path

    from .cli import validate_args

    out: Path = args.out
    for _, sub in _steps(args):  # every step's arguments, before the first computes
        validate_args(sub)
    jobs = getattr(args, "jobs", 1)
    steps = _with_design(args)
    lanes = tuple(i for i in range(len(steps)) if i not in AFTER)
    final = final_path(args, out)
    if jobs == 2:
        status = _parallel(steps, LANES, out, args.params, final)
        if status == 0:
            status = _serial(steps, out, args.params, only=AFTER, final=final)
    else:
        status = _serial(steps, out, args.params, only=lanes + AFTER, final=final)
    if status != 0:
        return status
    atomic_write_text(out / "README.md", index_markdown(out, final_path(args, out)))
    print(f"wrote {final_path(args, out / 'README.md')}")
    return 0
