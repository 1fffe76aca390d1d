"""The ``codegen`` subcommand: write the deploy bundle of one design (codegen layer)."""

from __future__ import annotations

import argparse
import math
import re

from platoon_smo.common.errors import ParameterError

__all__ = ["HELP", "add_arguments", "run", "parse_design", "BUNDLE_DIR", "SUMMARY_FILE"]

HELP = "generate the C observer and detector (CasADi) and write the deploy bundle"

#: the bundle goes to DIR/BUNDLE_DIR, its summary to DIR/SUMMARY_FILE
BUNDLE_DIR = "smo_bundle"
SUMMARY_FILE = "codegen.json"


def parse_design(text: str, p: int) -> tuple[tuple[int, ...], int]:
    """Parse ``ORDER:H`` (``2134:3`` or ``2,1,3,4:3``) into (order, h) for p outputs.

    Raises
    ------
    ParameterError
        Naming the value when it is not ORDER:H, ORDER is not a permutation of 1..p, or h is
        not in 0..p.
    """
    m = re.fullmatch(r"\s*([0-9](?:\s*,?\s*[0-9])*)\s*:\s*([0-9]+)\s*", text or "")
    if not m:
        raise ParameterError(f"--design must be ORDER:H, e.g. 2134:3 or 2,1,3,4:3; got {text!r}")
    digits = m.group(1)
    parts = [s for s in re.split(r"[,\s]+", digits) if s] if "," in digits else list(digits.replace(" ", ""))
    order = tuple(int(s) for s in parts)
    h = int(m.group(2))
    if sorted(order) != list(range(1, p + 1)):
        raise ParameterError(f"--design {text!r}: ORDER must be a permutation of 1..{p} "
                             f"(each index of y~ once); got {list(order)}")
    if not 0 <= h <= p:
        raise ParameterError(f"--design {text!r}: H must be in 0..{p}; got {h}")
    return order, h


def _positive(name):
    def conv(s: str) -> float:
        try:
            v = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number; got {s!r}") from None
        if not (math.isfinite(v) and v > 0):
            raise argparse.ArgumentTypeError(f"{name} must be a finite number > 0; got {s!r}")
        return v
    return conv


def _nonneg(name):
    def conv(s: str) -> float:
        try:
            v = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number; got {s!r}") from None
        if not (math.isfinite(v) and v >= 0):
            raise argparse.ArgumentTypeError(f"{name} must be a finite number >= 0; got {s!r}")
        return v
    return conv


def add_arguments(p: argparse.ArgumentParser) -> None:
    """--design ORDER:H, --dt S, --method, --threshold-mode, --transient S, --epsilon E, --horizon S, --prefix, --thresholds."""
    p.add_argument("--design", default=None, metavar="ORDER:H",
                   help="design (T_y order, h), e.g. 2134:3 or 2,1,3,4:3; default the chosen design of Sec. V")
    p.add_argument("--dt", type=_positive("--dt"), default=None, metavar="S",
                   help="sample time [s]; default [simulation].dt of the parameters")
    p.add_argument("--method", choices=("euler", "rk4"), default=None,
                   help="fixed-step integration; default [simulation].method")
    p.add_argument("--threshold-mode", choices=("once", "printed"), default="once",
                   help="thm:threshold recursion: band margin applied once (default) or as printed")
    p.add_argument("--transient", type=_nonneg("--transient"), default=None, metavar="S",
                   help="alarm suppressed for t < S; default 5 / min|A_nu|")
    p.add_argument("--epsilon", type=_nonneg("--epsilon"), default=None, metavar="E",
                   help="boundary layer sat(e/E); 0 = sgn; default [simulation].boundary_layer")
    p.add_argument("--horizon", type=_positive("--horizon"), default=None, metavar="S",
                   help="validity horizon of the e1 bound [s]; default [simulation].t_end")
    p.add_argument("--prefix", default="smo_", metavar="NAME_",
                   help="C symbol prefix of every exported function (two bundles link into one binary); default smo_")
    p.add_argument("--thresholds", choices=("trust", "ideal"), default="trust",
                   help="default thresholds: from the trust-point policy (default) or e1(0) = 0 as the paper")


def run(args) -> int:
    """Write DIR/smo_bundle/ (the bundle) and DIR/codegen.json (its summary)."""
    from platoon_smo.common.io import write_json
    from platoon_smo.designer.model import get_model
    from platoon_smo.designer.numeric import CHOSEN, numeric_design
    from platoon_smo.designer.params import load_params

    from .bundle import write_bundle

    params = load_params(args.params)
    model = get_model(params.model)
    order, h = parse_design(args.design, model.p) if args.design is not None else CHOSEN
    nd = numeric_design(order, h, params=params, model=model)
    dt = params.dt if args.dt is None else args.dt
    if dt > 0.1:
        raise ParameterError(f"--dt must be <= 0.1 s for the sliding mode to be meaningful; got {dt!r}")
    out = args.out / BUNDLE_DIR
    summary = write_bundle(nd, out, dt=dt, method=args.method, threshold_mode=args.threshold_mode,
                           t_transient=args.transient, epsilon=args.epsilon, horizon=args.horizon,
                           prefix=getattr(args, "prefix", "smo_"), thresholds=getattr(args, "thresholds", "trust"))
    summary["bundle_dir"] = BUNDLE_DIR
    write_json(args.out / SUMMARY_FILE, summary)
    print(f"codegen: design {list(nd.order)}, h = {nd.h}, dt = {summary['dt']} s, {summary['method']}, "
          f"threshold {summary['default_config']['threshold_mode']}; wrote {out}/ "
          f"({len(summary['files'])} files) and {args.out / SUMMARY_FILE}")
    return 0
