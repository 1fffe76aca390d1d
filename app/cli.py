"""The ``platoon-smo`` console script: a thin argparse layer over the library.

Each subcommand lives in the layer it belongs to, as a module with ``HELP``,
``add_arguments(parser)`` and ``run(args) -> int``; this file only registers them.
Every subcommand takes ``--params FILE`` and ``--out DIR``.  Bad input (parameter
files, arguments) prints one clear message and exits with status 2, writing nothing.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

from platoon_smo.common.errors import AssumptionViolated, ModelError, ParameterError, SignalError, SolverFailed

__all__ = ["main", "build_parser", "COMMANDS"]

DEFAULT_OUT = Path("reports")

#: subcommand -> module providing HELP, add_arguments(parser), run(args)
COMMANDS: dict[str, str] = {
    "enumerate": "platoon_smo.designer.commands",
    "verify": "platoon_smo.proofs.commands",
    "codegen": "platoon_smo.codegen.commands",
    "simulate": "platoon_smo.simulation.commands",
    "attack": "platoon_smo.attack.commands",
    "campaign": "platoon_smo.campaign.commands",
    "report": "platoon_smo.report",
}


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse already exits 2; keep its message format
        super().error(message)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser, one subparser per entry of COMMANDS."""
    ap = _Parser(prog="platoon-smo",
                 description="Design, verify, generate and simulate SMO attack detectors for CACC platoons.")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    for name, modname in COMMANDS.items():
        mod = importlib.import_module(modname)
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        p.add_argument("--params", type=Path, default=None, metavar="FILE",
                       help="parameter file (TOML); default: Table 1 shipped with the package")
        p.add_argument("--out", type=Path, default=DEFAULT_OUT, metavar="DIR",
                       help="output directory (default: reports/)")
        mod.add_arguments(p)
        p.set_defaults(func=mod.run)
    return ap


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (2 for bad input, 1 for a failed solver)."""
    args = build_parser().parse_args(argv)
    try:
        if args.out.exists() and not args.out.is_dir():
            raise ParameterError(f"--out must be a directory; got {str(args.out)!r}, an existing file")
        return args.func(args)
    except (ParameterError, ModelError, AssumptionViolated, SignalError) as exc:
        print(f"platoon-smo {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except SolverFailed as exc:
        print(f"platoon-smo {args.command}: solver failed: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
