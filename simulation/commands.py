"""The ``simulate`` subcommand (simulation layer): Sec. VI's scenarios with the generated observer in the loop."""

from __future__ import annotations

import argparse
import sys

from platoon_smo.codegen.design import provenance
from platoon_smo.common import validate as V
from platoon_smo.common.limits import MAX_HEALTHY_SEEDS, MAX_SAMPLES, MAX_SEED, MAX_VEHICLES, SAMPLE_BYTES
from platoon_smo.common.outputs import final_path

__all__ = ["HELP", "add_arguments", "validate", "outputs", "run", "SEEDED"]

#: the outputs depend on the noise seed
SEEDED = True

HELP = "closed-loop attack simulations (healthy, quantifiable, stealthy, nonstealthy) checked against the paper"


def add_arguments(p: argparse.ArgumentParser) -> None:
    """--scenario NAME|all, --seed S, --vehicles N, --link J, --t-end S, --csv-every S, --strict, --build-dir DIR."""
    from .run import CSV_EVERY, HEALTHY_SEEDS
    from .scenarios import SCENARIOS

    p.add_argument("--scenario", default="all", choices=list(SCENARIOS) + ["all"],
                   help="scenario to run (default: all)")
    p.add_argument("--seed", type=int, default=None, help="noise seed (default: [simulation].seed)")
    p.add_argument("--vehicles", type=int, default=2, metavar="N",
                   help="cars in the string, car 0 leads (default 2: the paper's pair)")
    p.add_argument("--link", type=int, default=1, metavar="J",
                   help="attacked link: car J observing car J-1 (default 1)")
    p.add_argument("--t-end", type=float, default=None, metavar="S", help="horizon [s] (default [simulation].t_end)")
    p.add_argument("--csv-every", type=float, default=CSV_EVERY, metavar="S",
                   help=f"seconds between CSV rows (default {CSV_EVERY:g})")
    p.add_argument("--healthy-seeds", type=int, default=HEALTHY_SEEDS, metavar="K",
                   help=f"seeds of the healthy no-false-alarm check (default {HEALTHY_SEEDS})")
    p.add_argument("--strict", action="store_true",
                   help="exit with status 3 when a check fails or is undecided (default: exit 0, a failed check "
                        "named in one warning line on stderr and recorded in the JSON)")
    p.add_argument("--build-dir", default=None, metavar="DIR",
                   help="cache of the compiled loop (default $PLATOON_SMO_BUILD or build/simulation)")
    from platoon_smo.codegen.design import add_design_arguments

    add_design_arguments(p, deploy=False)  # --design ORDER:H|FILE


def outputs(args) -> list[str]:
    """What a run writes into --out."""
    from .figures import figure_files, links_figure_file
    from .scenarios import SCENARIOS

    names = list(SCENARIOS) if args.scenario == "all" else [args.scenario]
    files = [f"sim_{nm}.{ext}" for nm in names for ext in ("csv", "json")]
    if "stealthy" in names:
        files.append("sim_stealthy_reference.csv")
    files += list(figure_files(names))  # one-scenario runs have their own names: never overwrite the three-column ones
    if getattr(args, "vehicles", 2) > 2:  # every link of the platoon
        files += [f"sim_{nm}_links.csv" for nm in names] + [links_figure_file(nm) for nm in names]
    return files


def validate(args) -> None:
    """Check the arguments and their consequences before anything is computed.

    Raises
    ------
    ParameterError
        A bad seed (outside [0, 2**63)), number of vehicles, horizon, CSV spacing, number of healthy
        seeds or build directory, or a run of more than MAX_SAMPLES samples (the message names the value).
    """
    from platoon_smo.common.errors import ParameterError
    from platoon_smo.designer.params import load_params

    from .driver import default_build_root
    from .scenarios import T_ON

    if args.healthy_seeds < 1:
        raise ParameterError(f"--healthy-seeds must be >= 1; got {args.healthy_seeds}")
    if args.healthy_seeds > MAX_HEALTHY_SEEDS:
        raise ParameterError(f"--healthy-seeds must be <= {MAX_HEALTHY_SEEDS} (each is one more full closed-loop "
                             f"run; common.limits.MAX_HEALTHY_SEEDS); got {args.healthy_seeds}")
    params = load_params(args.params)
    from platoon_smo.codegen.design import require_loop_outputs

    require_loop_outputs(params, "simulate", subset=True)
    seed = params.seed if args.seed is None else V.seed(args.seed, "--seed")
    if seed + args.healthy_seeds > MAX_SEED:
        raise ParameterError(f"--seed {seed} with --healthy-seeds {args.healthy_seeds}: the healthy check uses seeds "
                             f"up to {seed + args.healthy_seeds - 1}, beyond 2**63 - 1")
    if isinstance(args.vehicles, bool) or not isinstance(args.vehicles, int) or args.vehicles < 2:
        raise ParameterError(f"--vehicles must be an integer >= 2; got {args.vehicles!r}")
    if args.vehicles > MAX_VEHICLES:
        raise ParameterError(f"--vehicles must be <= {MAX_VEHICLES} (the compiled loop's fixed state size); "
                             f"got {args.vehicles}")
    if isinstance(args.link, bool) or not isinstance(args.link, int) or not 1 <= args.link <= args.vehicles - 1:
        raise ParameterError(f"--link must be in 1..{args.vehicles - 1} for {args.vehicles} vehicles; "
                             f"got {args.link!r}")
    t_end = params.t_end if args.t_end is None else args.t_end
    if isinstance(t_end, (int, float)) and t_end == t_end and t_end != float("inf"):
        if not t_end > T_ON + 5.0:
            raise ParameterError(f"t_end must exceed the attack onset {T_ON:g} s by at least 5 s; got {t_end!r}")
        samples = t_end / params.dt
        if samples > MAX_SAMPLES:
            raise ParameterError(f"--t-end {t_end:g} s at dt = {params.dt:g} s is {samples:.3g} samples, more than "
                                 f"the {MAX_SAMPLES:.0e} whose records fit in memory (~{SAMPLE_BYTES} B each, "
                                 f"measured: {V.human_bytes(samples * SAMPLE_BYTES)}); shorten --t-end")
    elif args.t_end is not None:
        raise ParameterError(f"--t-end must be a finite number of seconds; got {args.t_end!r}")
    every = V.number(args.csv_every, "--csv-every", lo=0, hi=t_end, lo_open=True, unit="s",
                     why="seconds between CSV rows, at most the horizon")
    if every < params.dt:
        raise ParameterError(f"--csv-every must be >= dt = {params.dt:g} s (one row per sample at most); got {every!r}")
    root = args.build_dir if args.build_dir is not None else default_build_root()
    V.output_dir(V.out_path(str(root), "--build-dir"), "--build-dir" if args.build_dir is not None
                 else "the build cache ($PLATOON_SMO_BUILD or build/simulation)")
    args.provenance = provenance(_choice(args, params))


def _choice(args, params):
    """The design of --design (deploy paper only: the scenarios' thresholds are the paper's)."""
    from platoon_smo.codegen.design import choose_from_args
    from platoon_smo.common.errors import ParameterError

    choice = choose_from_args(args, params)
    if choice.deploy != "paper":
        raise ParameterError(f"--design {args.design}: simulate runs the paper's T (deploy 'paper'); the design file "
                             f"is deploy {choice.deploy!r} (its detector is exercised by 'faults' and 'attack')")
    return choice


def run(args) -> int:
    """Write DIR/sim_<scenario>.csv/.json (and the stealthy reference), and the figures.

    A failed check is a finding, not an error: it is printed and recorded in the JSON's
    ``errata_candidates``, and the status is 0 unless ``--strict`` (then 3, also when a check is undecided).
    Bad arguments raise ParameterError (exit 2).
    """
    from platoon_smo.codegen.design import build
    from platoon_smo.common.io import stamp_json
    from platoon_smo.designer.params import load_params

    from .figures import write_figures
    from .run import simulate
    from .scenarios import SCENARIOS

    validate(args)  # idempotent; the CLI has called it before staging the run
    params = load_params(args.params)
    choice = _choice(args, params)
    nd = build(choice, params).nd
    names = list(SCENARIOS) if args.scenario == "all" else [args.scenario]
    from platoon_smo.common.progress import Progress

    with Progress(2, "simulate", enabled=not sys.stderr.isatty()) as beat:  # on a pipe: a line every 10 s
        beat.say(f"scenarios {', '.join(names)}")
        outcomes = simulate(names, params=params, out=args.out, seed=args.seed, vehicles=args.vehicles,
                            link=args.link, t_end=args.t_end, build_root=args.build_dir, csv_every=args.csv_every,
                            nd=nd, healthy_seeds=args.healthy_seeds)
        beat.update(1, note="figures")
        figs = write_figures(outcomes, nd, args.out)
        beat.update(1)
    stamp_json([args.out / f"sim_{nm}.json" for nm in outcomes], provenance(choice))
    bad, failures = 0, []
    for nm, o in outcomes.items():
        s = o.summary
        crash = s["crash"]
        crash_txt = "no crash" if crash["time"] is None else f"crash at {crash['time']:g} s, {crash['rel_speed']:+.3g} m/s"
        alarm = "no alarm" if s["first_alarm_time"] is None else f"alarm at {s['first_alarm_time']:g} s"
        failed = [k for k, c in s["checks"].items() if c["pass"] is False]
        undecided = [k for k, c in s["checks"].items() if c["pass"] is None]
        bad += len(failed) + (len(undecided) if args.strict else 0)
        failures += [f"{nm}: {k}" for k in failed]
        verdict = ("all checks pass" if not failed and not undecided else
                   "; ".join(([f"FAILED: {', '.join(failed)}"] if failed else [])
                             + ([f"UNDECIDED: {', '.join(undecided)}"] if undecided else [])))
        shown = final_path(args, args.out / f"sim_{nm}.json")
        print(f"{nm}: {alarm}, {crash_txt}; {verdict} -> {shown}")
    if figs:
        print("figures: " + ", ".join(str(final_path(args, p)) for p in figs))
    if failures:  # a finding, not an error: one line on stderr, so that a pipe or a CI log shows it
        print(f"platoon-smo simulate: warning: {len(failures)} check{'s' if len(failures) > 1 else ''} failed "
              f"({', '.join(failures)}); the outputs are written, each check's margin is in sim_<scenario>.json; "
              + ("exit status 3 (--strict)" if args.strict else "exit status 0 (--strict makes it 3)"),
              file=sys.stderr, flush=True)
    return 3 if (bad and args.strict) else 0
