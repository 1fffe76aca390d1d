"""The ``attack`` subcommand (layer 5): worst-case undetected attacks per class, re-simulated in C."""

from __future__ import annotations

import argparse
import os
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
    """--class NAME, --window S, --step S and the program's settings (--horizon, --dt: deprecated aliases)."""
    from .spec import ProgramSpec  # not .program: the parser does not import cvxpy

    d = ProgramSpec("quantifiable")
    p.add_argument("--class", dest="attack_class", required=True, metavar="NAME",
                   help=f"attack class: one of {', '.join(CLASS_CHOICES)}")
    p.add_argument("--window", dest="horizon", type=float, default=d.horizon, metavar="S",
                   help=f"length of the attack window [s] (default {d.horizon:g}); codegen's --horizon is another "
                        "thing (the validity horizon of the e1 bound)")
    p.add_argument("--horizon", dest="horizon", type=float, action=_Deprecated, new="--window", help=argparse.SUPPRESS)
    p.add_argument("--start", type=float, default=None, metavar="S",
                   help="attack start [s] (default: the simulation scenarios' onset, 10 s)")
    p.add_argument("--step", dest="dt", type=float, default=d.dt, metavar="S",
                   help=f"step of the linear programs [s] (default {d.dt:g}); the C loop re-simulates at the "
                        "parameters' [simulation].dt (codegen's --dt is the bundle's sample time)")
    p.add_argument("--dt", dest="dt", type=float, action=_Deprecated, new="--step", help=argparse.SUPPRESS)
    p.add_argument("--threshold-fraction", type=float, default=d.threshold_fraction, metavar="F",
                   help=f"share of the threshold envelope the attack may use (default {d.threshold_fraction:g})")
    p.add_argument("--no-resim", action="store_true", help="skip the re-simulation in the compiled loop")
    from .spec import SOLVERS

    p.add_argument("--solver", default=d.solver, metavar="NAME",
                   help=f"the path that solves the programs: {', '.join(SOLVERS)} (default {d.solver}: "
                        "the same programs in sparse form, cut at the event sample, by HiGHS's simplex; clarabel: "
                        "the reference path, cvxpy + Clarabel over the whole window, several times slower)")
    from platoon_smo.codegen.design import add_design_arguments

    add_design_arguments(p)  # --design ORDER:H|FILE, --deploy paper|stabilised (option (b): all-time thresholds), --alpha
    p.add_argument("--jobs", type=int, choices=(1, 2), default=2 if (os.cpu_count() or 1) >= 2 else 1,
                   metavar="N", help="with --class all, 2 solves the first classes in a second process beside the "
                                     "last one (the same programs, the same results); default 2 with two or more CPUs")


class _Deprecated(argparse.Action):
    """An old spelling of an option: sets the same value, with a warning naming the new spelling."""

    def __init__(self, option_strings, dest, new: str, **kw):
        self.new = new
        super().__init__(option_strings, dest, **kw)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"platoon-smo attack: warning: {option_string} is deprecated (it meant something else in codegen); "
              f"use {self.new}", file=sys.stderr)
        setattr(namespace, self.dest, values)


def _warm_up(resim: bool) -> None:
    """The imports of :func:`_class_remote`, done in the worker while the main process chooses the design."""
    import platoon_smo.codegen.design  # noqa: F401
    import platoon_smo.designer.numeric  # noqa: F401
    import platoon_smo.proofs.bounds  # noqa: F401

    from . import envelope, program, summary  # noqa: F401
    if resim:
        from . import resim as _resim  # noqa: F401


def _class_remote(params_path, model_path, choice, specs, progress: bool, resim: bool, note, tmpdir) -> list:
    """Classes in a worker process, one after the other, start to end: :func:`_class_texts` of each spec in
    ``specs`` on the design the main process chose (``choice``, a DesignChoice: the worker does not enumerate
    the design space again), built from the same --params and --model, with its own programs and compiled
    loop (loaded from the cache the main process filled); temporary files go to the main process's private
    directory ``tmpdir``.  Returns the (document, texts, line) of each spec, in order.

    Each class builds its own programs (a fresh HiGHS model, or cvxpy problem and Clarabel solver), so a class
    solved here gives bit for bit what it gives in the main process."""
    import tempfile

    from platoon_smo.codegen.design import build
    from platoon_smo.designer.params import load_params, set_model_override

    from .envelope import threshold_envelope

    if tmpdir is not None:
        tempfile.tempdir = tmpdir
        os.environ["TMPDIR"] = tmpdir
    set_model_override(model_path)
    params = load_params(params_path)
    b = build(choice, params)
    sim = None
    if resim:
        from .resim import simulator
        sim = simulator(b.nd)
    say = (lambda s: print(s, flush=True)) if progress else (lambda s: None)
    thr = threshold_envelope(b.constants)
    return [_class_texts(b.nd, choice, spec, thr, b.constants, sim, note, say) for spec in specs]


#: the worker of --jobs 2, started by :func:`validate` (before the design is chosen) and taken by :func:`run`:
#: {id(args): (weak reference to args, ProcessPoolExecutor)}
_POOLS: dict = {}


def _start_worker(args):
    """Start the worker process of --jobs 2 (``--class all``) and its imports, so that they overlap the
    main process's design choice; None when the run is serial.  Idempotent for one ``args``."""
    if getattr(args, "jobs", 1) != 2 or len(_classes(args.attack_class)) < 2:
        return None
    owner, pool = _POOLS.get(id(args), (None, None))
    if pool is not None and owner() is not args:  # left by a run validated but never run, whose args had this id
        _POOLS.pop(id(args))
        pool.shutdown(wait=False, cancel_futures=True)
        pool = None
    if pool is None:
        import multiprocessing as mp
        import weakref
        from concurrent.futures import ProcessPoolExecutor

        pool = ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn"))
        _POOLS[id(args)] = (weakref.ref(args), pool)
        pool.submit(_warm_up, not args.no_resim)
    return pool


def _stop_worker(args) -> None:
    """Stop the worker of a run that ends before it was taken by :func:`run` (the choice failed, a signal)."""
    owner, pool = _POOLS.pop(id(args), (None, None))
    if pool is not None:
        _abort(pool)


def _abort(pool) -> None:
    """End the worker now, whatever it is doing (a signal or a failure here): waiting for the classes it
    solves would delay the exit by seconds; it writes nothing the run keeps (its texts come back by pickle,
    its temporaries are in this process's private directory)."""
    for proc in list((getattr(pool, "_processes", None) or {}).values()):  # no public way before Python 3.14
        proc.terminate()
    pool.shutdown(wait=True, cancel_futures=True)


def _class_texts(nd, choice, spec, thr, tc, sim, note, say) -> tuple[dict, dict[str, str], str]:
    """Solve one class, re-simulate its optimum: (summary document, {file name: text}, the line to print)."""
    from platoon_smo.codegen.design import provenance
    from platoon_smo.common.io import dumps_json

    from .program import solve_class
    from .summary import class_summary, program_csv, resim_csv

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
    doc["deploy"] = choice.deploy
    doc["provenance"] = provenance(choice)
    files = {f"attack_{spec.cls}.csv": program_csv(cr, cr.best)}
    if rs is not None:
        files[f"attack_{spec.cls}_resim.csv"] = resim_csv(rs, nd)
    files[f"attack_{spec.cls}.json"] = dumps_json(doc)  # what write_json writes
    h = doc["harm"]
    harm = (f"crash at {h['crash_time']:g} s, closing speed {h['closing_speed_at_crash']:.4g} m/s"
            if h["kind"] == "crash_speed" else f"no crash; min gap {h['min_gap']:.4g} m")
    verdict = ("not re-simulated" if rs is None else
               ("undetected" if rs.metrics["undetected"] else f"DETECTED at {rs.metrics['first_alarm_time']} s")
               + f" in the C loop (margin {rs.metrics['threshold_margin']:.3g})")
    return doc, files, f"{spec.cls}: {harm}; {len(cr.sweep)} LPs in {t_solve:.2f} s; {verdict}"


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


def _solver(args) -> str:
    """--solver (the default of ProgramSpec for arguments made without it)."""
    from .spec import ProgramSpec

    return getattr(args, "solver", None) or ProgramSpec.solver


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
        An unknown class or solver, a bad horizon, dt, start or fraction, more than MAX_STEPS program steps, a
        healthy run before the start longer than MAX_START_STEPS steps, or (with the re-simulation) a
        closed-loop run longer than MAX_SAMPLES samples (the message names the value).
    """
    from platoon_smo.common.errors import ParameterError
    from platoon_smo.designer.params import load_params

    from .spec import TAIL, ProgramSpec  # not .program, .resim: the checks do not import cvxpy

    name = args.attack_class
    if name not in CLASS_CHOICES:
        raise ParameterError(f"--class must be one of {', '.join(CLASS_CHOICES)}; got {name!r}")
    if args.horizon == args.horizon and args.dt == args.dt and args.dt > 0 and args.horizon / args.dt > MAX_STEPS:
        raise ParameterError(f"--window {args.horizon:g} s at --step {args.dt:g} s is {args.horizon / args.dt:.3g} "
                             f"program steps, more than {MAX_STEPS} (each step adds ~25 variables and ~60 constraints "
                             "to every LP); shorten --window or raise --step")
    start = _start(args)
    for c in _classes(name):
        ProgramSpec(c, horizon=args.horizon, dt=args.dt, start=start, threshold_fraction=args.threshold_fraction,
                    solver=_solver(args))
    V.within_limit(start / args.dt, MAX_START_STEPS,
                   f"--start {start:g} s at --step {args.dt:g} s: the healthy run before the attack (start / step)",
                   "choose an earlier --start or a larger --step (common.limits.MAX_START_STEPS)", bytes_each=100)
    params = load_params(args.params)
    from platoon_smo.codegen.design import choose_from_args, provenance, require_loop_outputs

    require_loop_outputs(params, "attack", subset=True)
    if not args.no_resim:
        K = (start + args.horizon + TAIL) / params.dt
        V.within_limit(K, MAX_SAMPLES, f"--start {start:g} s + --window {args.horizon:g} s at dt = {params.dt:g} s: "
                       "the re-simulation in the C loop (samples)",
                       "choose an earlier --start, or --no-resim (common.limits.MAX_SAMPLES)", bytes_each=SAMPLE_BYTES)
    _start_worker(args)  # its start-up beside the design choice (which enumerates the design space)
    try:
        args.provenance = provenance(choose_from_args(args, params))
    except BaseException:
        _stop_worker(args)
        raise


def run(args) -> int:
    """Write DIR/attack_<class>.csv, attack_<class>_resim.csv, attack_<class>.json and attack_summary.{json,md}."""
    validate(args)  # idempotent; the CLI has called it before staging the run
    pool = _start_worker(args)  # started by validate: the worker of --jobs 2, or None
    _POOLS.pop(id(args), None)
    try:
        status = _run(args, pool)
    except BaseException:
        if pool is not None:
            _abort(pool)
        raise
    if pool is not None:
        pool.shutdown()
    return status


def _submit(pool, args, choice, remote, quiet: bool, resim: bool, note):
    """The worker's share of the classes (:func:`_class_remote`), submitted to ``pool``: its future."""
    import tempfile

    from platoon_smo.designer.params import model_override

    return pool.submit(_class_remote, args.params, model_override(), choice, remote, not quiet, resim, note,
                       tempfile.gettempdir())


def _run(args, pool) -> int:
    """:func:`run` with the worker ``pool`` of --jobs 2 (None: every class here)."""
    from platoon_smo.codegen.design import build, choose_from_args, provenance
    from platoon_smo.common.io import atomic_write_text, write_json
    from platoon_smo.designer.params import load_params

    from .envelope import threshold_envelope
    from .spec import ProgramSpec
    from .summary import markdown

    name = args.attack_class
    classes = _classes(name)
    params = load_params(args.params)
    start = _start(args)
    specs = [ProgramSpec(c, horizon=args.horizon, dt=args.dt, start=start, threshold_fraction=args.threshold_fraction,
                         solver=_solver(args)) for c in classes]
    choice = choose_from_args(args, params)
    quiet = not sys.stdout.isatty()
    say = (lambda s: None) if quiet else (lambda s: print(s, flush=True))
    note = "skipped (--no-resim)" if args.no_resim else None
    # --jobs 2: the worker solves the first classes (quantifiable, stealthy), this process the last one
    # (nonstealthy, about as many LPs of twice the cost): the worker imported the solver stack while this
    # process chose the design; this one imports it now.  Without the re-simulation the worker starts as soon
    # as the design is chosen (it builds the design itself); with it, once this process has compiled the loop
    # the worker loads from the cache
    remote = specs[:-1] if pool is not None else []
    fut = _submit(pool, args, choice, remote, quiet, False, note) if remote and args.no_resim else None
    b = build(choice, params)
    nd, tc = b.nd, b.constants  # option (b): the all-time thresholds
    thr = threshold_envelope(tc)
    sim = None
    if not args.no_resim:
        from .resim import simulator
        sim = simulator(nd)
    if remote and fut is None:
        fut = _submit(pool, args, choice, remote, quiet, sim is not None, note)
    from platoon_smo.common.progress import Progress

    with Progress(len(specs), "attack", enabled=quiet) as beat:  # on a pipe: a line every 10 s
        done = {}
        for spec in specs:
            if spec in remote:
                continue
            beat.say(f"class {spec.cls}" + (f" (and {', '.join(r.cls for r in remote)} in the worker)" if remote else ""))
            done[spec.cls] = _class_texts(nd, choice, spec, thr, tc, sim, note, say)
            beat.update()
        if fut is not None:
            beat.say(f"waiting for {', '.join(r.cls for r in remote)} in the worker")
            done.update(zip((spec.cls for spec in remote), fut.result()))
            beat.update(len(remote))
    docs = []
    for spec in specs:  # the order and the bytes of the serial run
        doc, files, line = done[spec.cls]
        for fname, text in files.items():
            atomic_write_text(args.out / fname, text)
        print(line)
        docs.append(doc)
    if name == "all":
        write_json(args.out / "attack_summary.json", {"classes": docs, "provenance": provenance(choice)})
        atomic_write_text(args.out / "attack_summary.md", markdown(docs))
    else:
        atomic_write_text(args.out / f"attack_{name}.md", markdown(docs))
    print(f"wrote {final_path(args, args.out)}/attack_*.csv, attack_*.json and the Markdown summary")
    return 0
