"""The ``attack`` subcommand (layer 5): worst-case undetected attacks per class, re-simulated in C."""

from __future__ import annotations

import argparse
import sys
import time

from platoon_smo.common import validate as V
from platoon_smo.common.limits import MAX_PROGRAM_STEPS as MAX_STEPS
from platoon_smo.common.limits import MAX_SAMPLES, MAX_START_STEPS, SAMPLE_BYTES
from platoon_smo.common.outputs import final_path

__all__ = ["HELP", "add_arguments", "validate", "outputs", "run", "CLASS_CHOICES", "MAX_STEPS", "SEEDED"]

HELP = "worst-case undetected attack per class by linear programming, re-simulated with the C observer"

#: the outputs depend on the noise seed (the re-simulation in the C loop)
SEEDED = True

#: values of --class
CLASS_CHOICES = ("quantifiable", "stealthy", "nonstealthy", "all")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """--class NAME, --horizon S and the program's settings."""
    from .program import ProgramSpec

    d = ProgramSpec("quantifiable")
    p.add_argument("--class", dest="attack_class", required=True, metavar="NAME",
                   help=f"attack class: one of {', '.join(CLASS_CHOICES)}")
    p.add_argument("--horizon", type=float, default=d.horizon, metavar="S",
                   help=f"length of the attack window [s] (default {d.horizon:g})")
    p.add_argument("--start", type=float, default=None, metavar="S",
                   help="attack start [s] (default: the simulation scenarios' onset, 10 s)")
    p.add_argument("--dt", type=float, default=d.dt, metavar="S", help=f"program step [s] (default {d.dt:g})")
    p.add_argument("--threshold-fraction", type=float, default=d.threshold_fraction, metavar="F",
                   help=f"share of the threshold envelope the attack may use (default {d.threshold_fraction:g})")
    p.add_argument("--no-resim", action="store_true", help="skip the re-simulation in the compiled loop")
    p.add_argument("--deploy", choices=("paper", "stabilised"), default="paper",
                   help="the detector attacked: the paper's T (default) or option (b), the stabilised T = T_K T_0 "
                        "with its all-time thresholds (platoon_smo.proofs.stabilised)")


def _classes(name: str) -> tuple[str, ...]:
    return ("quantifiable", "stealthy", "nonstealthy") if name == "all" else (name,)


def outputs(args) -> list[str]:
    """What a run writes into --out."""
    name = args.attack_class
    files = []
    for c in _classes(name):
        files += [f"attack_{c}.csv", f"attack_{c}.json"] + ([] if args.no_resim else [f"attack_{c}_resim.csv"])
    files += ["attack_summary.json", "attack_summary.md"] if name == "all" else [f"attack_{name}.md"]
    return files


def _start(args) -> float:
    if args.start is not None:
        return args.start
    try:
        from platoon_smo.simulation.scenarios import T_ON
        return float(T_ON)
    except ImportError:  # pragma: no cover - the simulation layer ships with the package
        return 10.0


def validate(args) -> None:
    """Check the arguments and their consequences before anything is computed.

    Raises
    ------
    ParameterError
        An unknown class, a bad horizon, dt, start or fraction, more than MAX_STEPS program steps, a
        healthy run before the start longer than MAX_START_STEPS steps, or (with the re-simulation) a
        closed-loop run longer than MAX_SAMPLES samples (the message names the value).
    """
    from platoon_smo.common.errors import ParameterError
    from platoon_smo.designer.params import load_params

    from .program import ProgramSpec
    from .resim import TAIL

    name = args.attack_class
    if name not in CLASS_CHOICES:
        raise ParameterError(f"--class must be one of {', '.join(CLASS_CHOICES)}; got {name!r}")
    if args.horizon == args.horizon and args.dt == args.dt and args.dt > 0 and args.horizon / args.dt > MAX_STEPS:
        raise ParameterError(f"--horizon {args.horizon:g} s at --dt {args.dt:g} s is {args.horizon / args.dt:.3g} "
                             f"program steps, more than {MAX_STEPS} (each step adds ~25 variables and ~60 constraints "
                             "to every LP); shorten --horizon or raise --dt")
    start = _start(args)
    for c in _classes(name):
        ProgramSpec(c, horizon=args.horizon, dt=args.dt, start=start, threshold_fraction=args.threshold_fraction)
    V.within_limit(start / args.dt, MAX_START_STEPS,
                   f"--start {start:g} s at --dt {args.dt:g} s: the healthy run before the attack (start / dt steps)",
                   "choose an earlier --start or a larger --dt (common.limits.MAX_START_STEPS)", bytes_each=100)
    if not args.no_resim:
        params = load_params(args.params)
        K = (start + args.horizon + TAIL) / params.dt
        V.within_limit(K, MAX_SAMPLES, f"--start {start:g} s + --horizon {args.horizon:g} s at dt = {params.dt:g} s: "
                       "the re-simulation in the C loop (samples)",
                       "choose an earlier --start, or --no-resim (common.limits.MAX_SAMPLES)", bytes_each=SAMPLE_BYTES)


def run(args) -> int:
    """Write DIR/attack_<class>.csv, attack_<class>_resim.csv, attack_<class>.json and attack_summary.{json,md}."""
    from platoon_smo.common.io import atomic_write_text, write_json
    from platoon_smo.designer.numeric import numeric_design
    from platoon_smo.designer.params import load_params
    from platoon_smo.proofs.bounds import threshold_constants

    from .envelope import threshold_envelope
    from .program import ProgramSpec, solve_class
    from .summary import class_summary, markdown, program_csv, resim_csv

    validate(args)  # idempotent; the CLI has called it before staging the run
    name = args.attack_class
    classes = _classes(name)
    params = load_params(args.params)
    start = _start(args)
    specs = [ProgramSpec(c, horizon=args.horizon, dt=args.dt, start=start, threshold_fraction=args.threshold_fraction)
             for c in classes]
    if getattr(args, "deploy", "paper") == "stabilised":
        from platoon_smo.proofs.stabilised import stabilised_design

        sd = stabilised_design(params=params)
        nd, tc = sd.nd, sd.constants  # all-time thresholds (issue 9, option (b))
    else:
        nd = numeric_design(params=params)
        tc = threshold_constants(nd)
    thr = threshold_envelope(tc)
    quiet = not sys.stdout.isatty()
    say = (lambda s: None) if quiet else (lambda s: print(s, flush=True))
    sim, note = None, None
    if not args.no_resim:
        from .resim import simulator
        sim = simulator(nd)
    else:
        note = "skipped (--no-resim)"
    docs = []
    for spec in specs:
        t0 = time.perf_counter()
        cr = solve_class(nd, spec, thr, progress=say)
        t_solve = time.perf_counter() - t0
        rs = hand = None
        if sim is not None:
            from .resim import handcrafted, resimulate
            rs = resimulate(sim, cr)
            # the simulate run itself (its horizon, not the attack window): one result per hand-crafted attack
            hand = handcrafted(sim, spec.cls, spec.start)
        doc = class_summary(cr, tc, rs, hand, note)
        doc["deploy"] = getattr(args, "deploy", "paper")
        docs.append(doc)
        out = args.out
        atomic_write_text(out / f"attack_{spec.cls}.csv", program_csv(cr, cr.best))
        if rs is not None:
            atomic_write_text(out / f"attack_{spec.cls}_resim.csv", resim_csv(rs))
        write_json(out / f"attack_{spec.cls}.json", doc)
        h = doc["harm"]
        harm = (f"crash at {h['crash_time']:g} s, closing speed {h['closing_speed_at_crash']:.4g} m/s"
                if h["kind"] == "crash_speed" else f"no crash; min gap {h['min_gap']:.4g} m")
        verdict = ("not re-simulated" if rs is None else
                   ("undetected" if rs.metrics["undetected"] else f"DETECTED at {rs.metrics['first_alarm_time']} s")
                   + f" in the C loop (margin {rs.metrics['threshold_margin']:.3g})")
        print(f"{spec.cls}: {harm}; {len(cr.sweep)} LPs in {t_solve:.2f} s; {verdict}")
    if name == "all":
        write_json(args.out / "attack_summary.json", {"classes": docs})
        atomic_write_text(args.out / "attack_summary.md", markdown(docs))
    else:
        atomic_write_text(args.out / f"attack_{name}.md", markdown(docs))
    print(f"wrote {final_path(args, args.out)}/attack_*.csv, attack_*.json and the Markdown summary")
    return 0
