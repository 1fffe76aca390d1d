"""The ``platoon-smo`` console script: a thin argparse layer over the library.

Every subcommand takes ``--params FILE``.  Bad input (parameter files, arguments)
prints one clear message and exits with status 2; nothing is written then.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from designer.errors import AssumptionViolated, ModelError, ParameterError, SignalError, SolverFailed

__all__ = ["main", "build_parser"]

DEFAULT_OUT = Path("reports")


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", type=Path, default=None, metavar="FILE",
                   help="parameter file (TOML); default: Table 1 shipped with the package")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, metavar="DIR", help="output directory (default: reports/)")


def _cmd_enumerate(args) -> int:
    from designer.enumerate import enumerate_designs
    from designer.io import atomic_write_text, write_json
    from designer.model import get_model
    from designer.params import load_params
    from designer.summary import design_space_json, design_space_markdown

    params = load_params(args.params)
    model = get_model(params.model)
    space = enumerate_designs(model, params)
    doc = design_space_json(space)
    write_json(args.out / "design_space.json", doc)
    atomic_write_text(args.out / "design_space.md", design_space_markdown(space))
    ch = doc["chosen"]
    chosen = "none" if ch is None else f"order {ch['order']}, h = {ch['h']}"
    print(f"{len(space.designs)} designs of model {model.name}; chosen: {chosen}; "
          f"wrote {args.out / 'design_space.json'} and {args.out / 'design_space.md'}")
    return 0


COMMANDS = {"enumerate": (_cmd_enumerate, "enumerate every (T_y, h) and decide its assumptions")}


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (subcommands are registered in COMMANDS)."""
    ap = argparse.ArgumentParser(prog="platoon-smo", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (fn, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        _add_common(p)
        extra = getattr(fn, "add_arguments", None)
        if extra:
            extra(p)
        p.set_defaults(func=fn)
    return ap


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (2 for bad input)."""
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        return args.func(args)
    except (ParameterError, ModelError, AssumptionViolated, SignalError) as exc:
        print(f"platoon-smo {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except SolverFailed as exc:
        print(f"platoon-smo {args.command}: solver failed: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
