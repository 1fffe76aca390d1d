"""The ``codegen`` subcommand: write the deploy bundle of one design (codegen layer)."""

from __future__ import annotations

import argparse
import dataclasses
import re

from platoon_smo.common import validate as V
from platoon_smo.common.errors import ParameterError
from platoon_smo.common.limits import MAX_EXAMPLE_SAMPLES, MAX_HORIZON, MIN_DT
from platoon_smo.common.outputs import final_path

__all__ = ["HELP", "add_arguments", "validate", "outputs", "run", "parse_design", "deploy_record", "BUNDLE_DIR",
           "SUMMARY_FILE", "DEPLOY", "SEEDED"]

#: the outputs depend on the noise seed (the example recording of the bundle)
SEEDED = True

HELP = "generate the C observer and detector (CasADi) and write the deploy bundle"

#: the bundle goes to DIR/BUNDLE_DIR, its summary to DIR/SUMMARY_FILE
BUNDLE_DIR = "smo_bundle"
SUMMARY_FILE = "codegen.json"
#: deployment options of --deploy: the paper's T, or option (b) (platoon_smo.proofs.stabilised)
DEPLOY = ("paper", "stabilised")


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


def add_arguments(p: argparse.ArgumentParser) -> None:
    """--design ORDER:H, --dt S, --method, --threshold-mode, --transient S, --epsilon E, --horizon S, --prefix, --thresholds."""
    from platoon_smo.designer.params import RANGES

    from .design import add_design_arguments

    add_design_arguments(p)  # --design ORDER:H|FILE, --deploy, --alpha
    p.add_argument("--dt", type=V.argtype(V.number, "--dt", lo=0, lo_open=True, unit="s"), default=None, metavar="S",
                   help="sample time [s]; default [simulation].dt of the parameters")
    p.add_argument("--method", choices=("euler", "rk4"), default=None,
                   help="fixed-step integration; default [simulation].method")
    p.add_argument("--threshold-mode", choices=("once", "printed"), default="once",
                   help="thm:threshold recursion: band margin applied once (default) or as printed")
    p.add_argument("--transient", type=V.argtype(V.number, "--transient", lo=0, hi=MAX_HORIZON, unit="s",
                                                 why="the limit MAX_HORIZON"), default=None, metavar="S",
                   help="alarm suppressed for t < S; default 5 / min|A_nu|")
    p.add_argument("--epsilon", type=V.argtype(V.number, "--epsilon", lo=0, hi=RANGES[("simulation", "boundary_layer")][1],
                                            why="the range of [simulation].boundary_layer"), default=None, metavar="E",
                   help="boundary layer sat(e/E); 0 = sgn; default [simulation].boundary_layer")
    p.add_argument("--horizon", type=V.argtype(V.number, "--horizon", lo=0, lo_open=True, unit="s"), default=None, metavar="S",
                   help=f"validity horizon of the e1 bound [s], at most {MAX_HORIZON:g}; default [simulation].t_end "
                        "(paper only)")

    p.add_argument("--prefix", default="smo_", metavar="NAME_",
                   help="C symbol prefix of every exported function (two bundles link into one binary); default smo_")
    p.add_argument("--thresholds", choices=("trust", "ideal"), default="trust",
                   help="default thresholds: from the trust-point policy (default) or e1(0) = 0 as the paper")
    p.add_argument("--residuals", choices=("on", "off"), default="off",
                   help="add the finite-memory parity residuals (codegen.residual: alarms on u_prev, gap, rel_speed, "
                        "v, a with thresholds valid for all time) to the bundle; default off")
    p.add_argument("--residual-eta", choices=("structured", "paper"), default="structured",
                   help="uncertainty model of the residuals' thresholds: eta~ = (r_tau - 1)(u_prev - a_prev) bounded "
                        "from the received u_prev (default), or the paper's |eta~| <= eta_bar")

def outputs(args) -> list[str]:
    """What a run writes into --out (a trailing / marks a directory)."""
    return [BUNDLE_DIR + "/", SUMMARY_FILE]


def validate(args) -> None:
    """Check the arguments and their consequences before anything is computed.

    Raises
    ------
    ParameterError
        A dt outside [MIN_DT, 0.1] s or unstable for the method, an example recording (3 s at dt)
        longer than MAX_EXAMPLE_SAMPLES, a horizon beyond MAX_HORIZON (the message names the value).
    """
    from platoon_smo.designer.params import load_params

    from .bundle import _EXAMPLE
    from .design import choose_from_args, provenance

    params = load_params(args.params)
    choice = choose_from_args(args, params)  # the design, the sensors, --deploy/--alpha (exit 2 when bad)
    args.provenance = provenance(choice)
    if choice.deploy == "stabilised" and args.horizon is not None:
        raise ParameterError(f"--horizon {args.horizon!r} applies only to --deploy paper (the stabilised bundle's "
                             "thresholds hold for all time)")
    dt = params.dt if args.dt is None else args.dt
    if dt > 0.1:
        raise ParameterError(f"--dt must be <= 0.1 s for the sliding mode to be meaningful; got {dt!r}")
    if dt < MIN_DT:
        raise ParameterError(f"--dt must be >= {MIN_DT:g} s (common.limits.MIN_DT); got {dt!r}")
    V.within_limit(round(_EXAMPLE["t_end"] / dt), MAX_EXAMPLE_SAMPLES,
                   f"--dt {dt!r} s: the example recording of the bundle ({_EXAMPLE['t_end']:g} s / dt samples)",
                   "raise --dt (common.limits.MAX_EXAMPLE_SAMPLES)", bytes_each=7 * 8 + 90)
    if args.dt is not None or args.method is not None:
        try:  # the stability of the fixed step, as for the parameter file's own dt and method
            dataclasses.replace(params, dt=dt, method=params.method if args.method is None else args.method)
        except ParameterError as exc:
            raise ParameterError(f"--dt {dt!r} / --method: {exc}") from None
    if args.horizon is not None and args.horizon > MAX_HORIZON:
        raise ParameterError(f"--horizon must be <= {MAX_HORIZON:g} s (11.6 days: the e1 bound grows with the "
                             f"horizon and overflows far beyond it; common.limits.MAX_HORIZON); got {args.horizon!r}")


def run(args) -> int:
    """Write DIR/smo_bundle/ (the bundle) and DIR/codegen.json (its summary)."""
    from platoon_smo.common.io import write_json
    from platoon_smo.common.numbers import EXACT_SIG
    from platoon_smo.designer.params import load_params

    from .bundle import write_bundle
    from .design import build, choose_from_args, provenance

    params = load_params(args.params)
    choice = choose_from_args(args, params)
    deploy = choice.deploy
    if deploy == "stabilised" and args.horizon is not None:
        raise ParameterError(f"--horizon {args.horizon!r} applies only to --deploy paper (the stabilised bundle's "
                             "thresholds hold for all time)")
    dt = params.dt if args.dt is None else args.dt
    if dt > 0.1:
        raise ParameterError(f"--dt must be <= 0.1 s for the sliding mode to be meaningful; got {dt!r}")
    b = build(choice, params)
    nd, record = b.nd, b.record
    constants = b.constants if deploy == "stabilised" else None  # the paper's: from --horizon, in write_bundle
    out = args.out / BUNDLE_DIR
    summary = write_bundle(nd, out, dt=dt, method=args.method, threshold_mode=args.threshold_mode,
                           t_transient=args.transient, epsilon=args.epsilon, horizon=args.horizon,
                           constants=constants, deploy=record, prefix=getattr(args, "prefix", "smo_"),
                           thresholds=getattr(args, "thresholds", "trust"),
                           residuals=getattr(args, "residuals", "off") == "on",
                           residual_eta=getattr(args, "residual_eta", "structured"))
    summary["bundle_dir"] = BUNDLE_DIR
    summary["provenance"] = provenance(choice)
    write_json(args.out / SUMMARY_FILE, summary, EXACT_SIG)
    print(f"codegen: design {list(nd.order)}, h = {nd.h}, "
          + ("" if record is None else f"deploy {deploy} (alpha = {record['alpha']}), ")
          + f"dt = {summary['dt']} s, {summary['method']}, "
          f"threshold {summary['default_config']['threshold_mode']}; wrote {final_path(args, out)}/ "
          f"({len(summary['files'])} files) and {final_path(args, args.out / SUMMARY_FILE)}")
    return 0


def deploy_record(sd) -> dict:
    """What design.json / codegen.json record of a stabilised design: option, exact T and K (sympy strings), facts."""
    from platoon_smo.proofs.trust import _mtxt, channel_names

    v = sd.verification
    chan = channel_names(sd.nd.transformed)
    return {
        "option": "stabilised", "constants_source": "platoon_smo.proofs.trust.all_time_constants (horizon inf)",
        "T_0": f"{sd.base.family} x1 = {list(sd.base.witness)}", "alpha": sd.alpha,
        "K": _mtxt(sd.K), "K_rows": list(sd.base.witness), "K_columns": chan, "T": _mtxt(sd.T),
        "state_x": list(sd.nd.ext.state_names),
        "verification": {k: v[k] for k in ("ok", "observable_poles", "stabilised_part_decay", "ass:polesE",
                                           "ass:polesF", "ass:polesE_observed", "ass:polesF_observed",
                                           "rank_G", "rank_G_bound_without_trust", "scope")},
        "rank_G": sd.attacks.rank, "rank_needed": 1 + sd.h,
        "quantifiable": [k for k, a in sd.attacks.axes.items() if a["quantifiable"]],
        "steady_invisible": [k for k, a in sd.attacks.axes.items() if not a["visible"]],
        "status": dict(sd.status), "trust_free": sd.modes.trust_free,
        "all_time_A21_e1_bound": [float(f"{b.bound:.12g}") for b in sd.horizon.A21e1]}
