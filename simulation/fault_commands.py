"""The ``faults`` subcommand (simulation layer): the fault-injection matrix, the generated C in the loop."""

from __future__ import annotations

import argparse
import math

from platoon_smo.common.outputs import final_path
from platoon_smo.common.validate import argtype, integer, number

__all__ = ["HELP", "add_arguments", "outputs", "validate", "run"]

HELP = "fault-injection matrix: gaps, NaN bursts, freezes, restarts, restores, spikes, step attacks (C in the loop)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    """--design ORDER:H, --seeds N, --t-end S, --healthy N, --healthy-t-end S, --cases NAME,..., --no-figures."""
    p.add_argument("--seeds", type=argtype(integer, "--seeds", lo=1), default=3, metavar="N",
                   help="seeds per fault case, worst case reported (default 3)")
    p.add_argument("--t-end", type=argtype(number, "--t-end", lo=12.0, unit="s"), default=20.0, metavar="S",
                   help="length of a fault recording [s] (faults at 10 s; default 20)")
    p.add_argument("--healthy", type=argtype(integer, "--healthy", lo=0), default=1000, metavar="N",
                   help="healthy recordings with a measurement-based start (default 1000)")
    p.add_argument("--healthy-t-end", type=argtype(number, "--healthy-t-end", lo=1.0, unit="s"), default=20.0, metavar="S",
                   help="length of a healthy recording [s] (default 20)")
    p.add_argument("--cases", default=None, metavar="NAME,...", help="run only these cases (default: all)")
    p.add_argument("--thresholds", choices=("trust", "ideal"), default="trust",
                   help="the bundle's default thresholds for the policy mode (default trust)")
    from platoon_smo.codegen.design import add_design_arguments

    add_design_arguments(p)  # --design ORDER:H|FILE, --deploy paper|stabilised (option (b)), --alpha
    p.add_argument("--residuals", choices=("on", "off"), default="off",
                   help="build the bundle with the finite-memory parity residuals (codegen --residuals on): their "
                        "alarms count in every case (default off)")
    _add_rate_arguments(p)
    _add_profile_arguments(p)
    p.add_argument("--no-figures", action="store_true", help="skip the two figures")
    p.add_argument("--build-dir", default=None, metavar="DIR", help="cache of the compiled driver")


def _add_rate_arguments(p: argparse.ArgumentParser) -> None:
    """--radar-hz, --can-hz, --v2v-hz, --v2v-loss, --v2v-lost: the sensor rates (simulation/rates.py)."""
    for opt, what, typical in (("--radar-hz", "gap and rel_speed (a radar)", "10-25"),
                               ("--can-hz", "v and a (the CAN bus)", "50-100"),
                               ("--v2v-hz", "the received u_0 (V2V)", "10")):
        p.add_argument(opt, type=argtype(number, opt, lo=0.0, unit="Hz"), default=0.0, metavar="HZ",
                       help=f"rate of {what}, held between updates; {typical} Hz typical; an integer number of "
                            f"samples of dt (default 0: every sample)")
    p.add_argument("--v2v-loss", type=argtype(number, "--v2v-loss", lo=0.0, hi=0.99), default=0.0, metavar="P",
                   help="probability that a V2V message is lost, i.i.d. and seeded (0.1-0.3 typical; default 0)")
    p.add_argument("--v2v-lost", choices=("hold", "nan"), default="hold",
                   help="what the detector gets while a message is lost: the last one held, or NaN (default hold); "
                        "the controller always holds the last message")


def _add_profile_arguments(p: argparse.ArgumentParser) -> None:
    """--leader-profile, --noise-shape, --noise-channel, --noise-fraction: the recordings' drive and noise shape."""
    from .profiles import LEADER_PROFILES, NOISE_CHANNELS, NOISE_SHAPES

    p.add_argument("--leader-profile", choices=("default",) + tuple(x for x in LEADER_PROFILES if x != "sine"),
                   default="default", help="the leader's drive: the matrix's seeded sinusoids (default), a hard brake "
                                           "(-4..-6 m/s^2 for 1-3 s from 25 m/s) or a WLTC class 3b phase with stops")
    p.add_argument("--noise-shape", choices=NOISE_SHAPES, default="uniform",
                   help="the noise: uniform at zeta_bar (default), or a constant offset, a slow drift, a sinusoid or "
                        "all three of up to --noise-fraction of zeta_bar plus uniform noise on the rest (inside the bound)")
    p.add_argument("--noise-channel", choices=NOISE_CHANNELS, default="all", help="the shaped measurement(s)")
    p.add_argument("--noise-fraction", type=argtype(number, "--noise-fraction", lo=0.0, hi=1.0), default=0.5,
                   metavar="F", help="the shape's share of zeta_bar, 0..1 (default 0.5)")


def profile_of(args) -> dict:
    """FaultRig.profile of the command line."""
    return {"leader_profile": args.leader_profile, "noise_shape": args.noise_shape,
            "noise_channel": args.noise_channel, "noise_shape_fraction": float(args.noise_fraction)}


def rates_of(args):
    """The SensorRates of the command line, its rates checked against dt (ParameterError naming the option; the
    loss and the lost mode are bounded by argparse)."""
    from .rates import SensorRates, hold_samples

    r = SensorRates(args.radar_hz, args.can_hz, args.v2v_hz, args.v2v_loss, args.v2v_lost)
    for opt, hz in (("--radar-hz", r.radar_hz), ("--can-hz", r.can_hz), ("--v2v-hz", r.v2v_hz)):
        hold_samples(opt, hz, args.dt)
    return r.check()


def outputs(args) -> list[str]:
    """What a run writes into --out (FAULT_FILES; the figures unless --no-figures)."""
    from .faults import FAULT_FILES

    return [f for f in FAULT_FILES if not (args.no_figures and f.endswith(".png"))]


def validate(args) -> None:
    """Choose the design before staging (exit 2 when bad) and record its provenance."""
    from platoon_smo.codegen.design import choose_from_args, provenance, require_loop_outputs
    from platoon_smo.designer.params import load_params

    params = load_params(args.params)
    require_loop_outputs(params, "faults", subset=True)
    _check_work(args, params.dt)
    args.dt = params.dt
    rates_of(args)
    choice = choose_from_args(args, params)
    args.provenance = provenance(choice)
    _check_lengths(args, params, choice)


def _check_work(args, dt: float) -> None:
    """--cases names cases of the matrix (at least one), and the matrix's work is within the limits of
    platoon_smo.common.limits (counts and samples), before anything is built."""
    from platoon_smo.common.errors import ParameterError
    from platoon_smo.common.limits import MAX_FAULT_HEALTHY, MAX_FAULT_SAMPLES, MAX_FAULT_SEEDS, MAX_SAMPLES
    from platoon_smo.common.validate import within_limit

    from .faults import default_cases

    known = [c.name for c in default_cases()]
    n_cases = len(known)
    if args.cases is not None:
        want = [c.strip() for c in args.cases.split(",") if c.strip()]
        if not want:  # "" or ",,,": not "every case"
            raise ParameterError(f"--cases must name at least one case (leave it out for all); got {args.cases!r}; "
                                 f"the cases are {known}")
        bad = [c for c in want if c not in known]
        if bad:
            raise ParameterError(f"unknown --cases {bad}; expected some of {sorted(known)}")
        n_cases = len(set(want))
    within_limit(args.seeds, MAX_FAULT_SEEDS, f"--seeds {args.seeds}: the seeds per case", "the limit MAX_FAULT_SEEDS")
    within_limit(args.healthy, MAX_FAULT_HEALTHY, f"--healthy {args.healthy}: the healthy recordings",
                 "the limit MAX_FAULT_HEALTHY")
    for name, t in (("--t-end", args.t_end), ("--healthy-t-end", args.healthy_t_end)):
        within_limit(t / dt, MAX_SAMPLES, f"{name} {t:g} s at dt = {dt:g} s: the samples of one recording",
                     "shorten it")
    total = (n_cases * args.seeds * args.t_end + args.healthy * args.healthy_t_end) / dt
    within_limit(total, MAX_FAULT_SAMPLES, f"the fault matrix ({n_cases} cases x {args.seeds} seeds x {args.t_end:g} s, "
                 f"{args.healthy} healthy x {args.healthy_t_end:g} s at dt = {dt:g} s): its samples",
                 "fewer seeds, --healthy or shorter recordings (the limit MAX_FAULT_SAMPLES)")


def _selected_cases(args):
    from platoon_smo.common.errors import ParameterError

    from .faults import default_cases

    cases = default_cases()
    if args.cases:
        want = [c.strip() for c in args.cases.split(",") if c.strip()]
        known = {c.name for c in cases}
        bad = [c for c in want if c not in known]
        if bad:
            raise ParameterError(f"unknown --cases {bad}; expected some of {sorted(known)}")
        cases = [c for c in cases if c.name in want]
    return cases


def _check_lengths(args, params, choice) -> None:
    """Refuse, before any work, a --t-end too short for a fault case to end, re-arm and show no latch (exit 2).

    A case needs its fault's end + the latch check + the detector's hold after a trust point (the bundle's
    trust policy: 0.65 s for option (a), 5.0 s for option (b) at Table 1).
    """
    from platoon_smo.codegen.design import build
    from platoon_smo.codegen.trust import trust_policy
    from platoon_smo.common.errors import ParameterError

    from .faults import _LATCH_S

    cases = [c for c in _selected_cases(args) if not c.attack]
    if not cases:
        return
    hold = float(trust_policy(build(choice, params).nd, params.dt).report["hold_after_trust_point_s"])
    if getattr(args, "residuals", "off") == "on":  # the residuals re-arm once their longest window is full again
        from platoon_smo.codegen.residual import longest_window_s

        hold = max(hold, longest_window_s(params.dt))
    need = {c.name: c.t_end_fault + _LATCH_S + hold for c in cases}
    short = sorted((n for n, t in need.items() if t > args.t_end), key=lambda n: -need[n])
    if short:
        worst = short[0]
        c = next(x for x in cases if x.name == worst)
        fix = math.ceil(need[worst] * 10 - 1e-9) / 10
        deploy = "" if choice.deploy == "paper" else f" with --deploy {choice.deploy}"
        deploy += " with --residuals on" if getattr(args, "residuals", "off") == "on" else ""
        raise ParameterError(f"--t-end {args.t_end:g} s is too short for {len(short)} fault case(s){deploy} "
                             f"({', '.join(short[:4])}{', ...' if len(short) > 4 else ''}): {worst} needs "
                             f"{need[worst]:.3g} s (fault until {c.t_end_fault:g} s + {_LATCH_S:g} s latch check + "
                             f"{hold:.3g} s hold after a trust point or residual window); pass --t-end {fix:g}, or leave "
                             "these cases out with --cases")


def run(args) -> int:
    """Write DIR/faults.json, DIR/faults.md and the figures."""
    from platoon_smo.codegen.design import build, choose_from_args, provenance
    from platoon_smo.common.io import stamp_json
    from platoon_smo.designer.params import load_params

    from .faults import build_rig, write_matrix

    params = load_params(args.params)
    choice = choose_from_args(args, params)
    nd = build(choice, params).nd  # option (b): its bundle takes the all-time thresholds
    cases = _selected_cases(args)
    rig = build_rig(nd, build_root=args.build_dir,
                    bundle_kwargs={"thresholds": args.thresholds, "residuals": args.residuals == "on"})
    args.dt = params.dt
    rig.rates = rates_of(args)
    rig.profile = profile_of(args)
    args.out.mkdir(parents=True, exist_ok=True)
    from platoon_smo.common.progress import Progress

    def step(name, mode):  # both modes of each case and healthy drive; then the figures' recordings
        bar.update(1, note=f"{name} ({mode})") if mode else bar.say("the figures' recordings")

    with Progress(2 * (len(cases) + args.healthy), "faults", eta=True) as bar:
        res = write_matrix(rig, args.out, figures=not args.no_figures, cases=cases, seeds=tuple(range(args.seeds)),
                           t_end=args.t_end, healthy=args.healthy, healthy_t_end=args.healthy_t_end, progress=step)
    stamp_json([args.out / "faults.json"], provenance(choice))
    t = res["targets"]
    hc = res["healthy"]
    print(f"faults: design {list(nd.order)}, h = {nd.h}, deploy {nd.deploy}; {len(res['cases'])} cases x {args.seeds} seeds; "
          + (f"healthy {args.healthy}: legacy {hc['legacy']['latched']} latched / {hc['legacy']['with_alarm']} "
             f"with an alarm, policy {hc['policy']['latched']} / {hc['policy']['with_alarm']}; " if hc else "")
          + f"0 latched (policy): {t['zero_latched_false_alarms_policy']}; "
            f"wrote {final_path(args, args.out)}/faults.json, faults.md")
    return 0
