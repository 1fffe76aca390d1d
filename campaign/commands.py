"""The ``campaign`` subcommand: detection statistics at scale, on Dask."""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["HELP", "add_arguments", "run"]

#: the campaign writes its chunks atomically into --out and resumes from them: not staged by the CLI
STAGED = False

HELP = ("detection statistics at scale on Dask: false-alarm rate, detection probability and harm over a "
        "TOML spec of sweeps (resumable; see examples/campaign_small.toml)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """SPEC, --scheduler ADDRESS, --workers N, --build-dir DIR."""
    p.add_argument("spec", type=Path, metavar="SPEC.toml", help="the campaign spec (TOML)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="address of a running Dask scheduler, e.g. tcp://10.0.0.5:8786 (default: an in-process "
                        "LocalCluster)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="workers of the local cluster (default: the CPUs available)")
    p.add_argument("--build-dir", default=None, metavar="DIR",
                   help="cache of the compiled loop on the workers (default $PLATOON_SMO_BUILD or build/simulation)")


def _kept(out: Path) -> str:
    """What an interrupted campaign left in ``out``, said truthfully (parts/ is gone once the runs are merged)."""
    from .store import MANIFEST, PARTS, RUNS

    if (out / RUNS).is_file():  # written atomically once every chunk is in (then parts/ is removed)
        return (f"every run is in {out / RUNS}; re-run the same command to write the summary and the figures "
                "(nothing is computed again)")
    if (out / PARTS).is_dir() and any((out / PARTS).glob("part-*.parquet")):
        return f"the chunks already in {out / PARTS} are kept: re-run the same command to compute the rest"
    if (out / MANIFEST).is_file():
        return "no chunk was finished; re-run the same command to start again"
    return f"nothing was written to {out}"


def run(args) -> int:
    """Run or resume the campaign into --out; print what was computed and the headline numbers.

    Bad specs, a directory holding another campaign, an unreachable scheduler: ParameterError (exit 2,
    nothing written).  Ctrl-C keeps the chunks already written (exit 130; re-run the same command).
    """
    import importlib.util
    import sys

    from platoon_smo.common.errors import ParameterError

    missing = [m for m in ("dask", "distributed", "pyarrow") if importlib.util.find_spec(m) is None]
    if missing:
        raise ParameterError(f"platoon-smo campaign needs {', '.join(missing)}: pip install 'platoon-smo[campaign]'")
    from .engine import run_campaign
    from .spec import load_spec

    spec = load_spec(args.spec, params_path=args.params)
    text = spec.text  # the bytes load_spec read (a regular file, bounded, read once)
    try:
        res = run_campaign(spec, args.out, text, scheduler=args.scheduler, workers=args.workers,
                           build_dir=args.build_dir)
    except KeyboardInterrupt:
        print(f"platoon-smo campaign: interrupted; {_kept(args.out)}", file=sys.stderr)
        return 130
    s = res.summary
    far = s["false_alarm_rate"]
    rate = (f"{far['estimate']:.3g} [{far['ci95'][0]:.3g}, {far['ci95'][1]:.3g}] over {far['n']} healthy runs"
            if far["n"] else "no healthy runs")
    computed_runs = (f"{res.computed} of {res.chunks} chunks computed ({res.reused} kept"
                     + (f", {res.invalid} invalid parts redone" if res.invalid else "") + ")")
    if res.computed and res.cluster_seconds > 0:
        computed_runs += f" on {res.threads} worker threads in {res.cluster_seconds:.1f} s"
    print(f"campaign {spec.name} ({spec.hash}): {res.runs} runs; {computed_runs}; total {res.seconds:.1f} s")
    print(f"false-alarm rate {rate}")
    print(f"-> {args.out / 'campaign.json'}, {args.out / 'runs.parquet'}, {args.out / 'campaign.md'}")
    return 0
