"""The ``platoon-smo`` console script: a thin argparse layer over the library.

Each subcommand lives in the layer it belongs to, as a module that declares it with ``HELP``,
``add_arguments(parser)`` and ``run(args) -> int``, and optionally ``validate(args)`` (argument
checks that need the parameters, run before anything is computed), ``outputs(args)`` (the names it
writes, checked against what --out holds before anything is computed), ``WRITES = False`` (it writes
nothing), ``STAGED = False`` (it writes atomically into --out itself and resumes from what is there)
and ``SEEDED = True`` (its outputs depend on the noise seed).  This file only registers them
(:data:`COMMANDS`, name -> module) and reads each declaration into a :class:`Command` (:func:`command`),
which checks it: a missing or mistyped attribute, or a module attribute that is a near miss of one
(``WRITE = False``, ``Seeded``, ``output``), is an error instead of a silently kept default.

Every run of a writing command (:func:`main`):

1. checks every argument, the parameter file and the output location (bad input: one line on
   stderr, exit status 2, nothing written), and refuses to put outputs of another design or other
   parameters beside those --out holds (:func:`platoon_smo.common.manifest.refuse_mixed`, from the runs'
   ``provenance``; checked again under the folder's lock when the files move into place);
2. writes into a staging directory inside --out, and moves the files into place only when the
   command succeeded (:class:`platoon_smo.common.outputs.StagedRun`), recording them in
   ``DIR/manifest.json``; a directory that does not match its manifest is reported first;
3. exits 130 on SIGINT and 143 on SIGTERM with one line, leaving --out as it was; temporaries of
   runs that were killed are removed by the next run.

Without --out a command writes to ./reports; when ./reports already holds files, only
``platoon-smo report`` (the writer of the committed reports) may replace them, other commands
need --out DIR or --force.
"""

from __future__ import annotations

import argparse
import difflib
import importlib
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from platoon_smo.common.errors import AssumptionViolated, ModelError, ParameterError, SignalError, SolverFailed

__all__ = ["main", "build_parser", "COMMANDS", "Command", "command", "DEFAULT_OUT", "DEFAULT_OUT_WRITERS",
           "validate_args"]

DEFAULT_OUT = Path("reports")
#: commands that may replace a non-empty ./reports without --out or --force
DEFAULT_OUT_WRITERS = frozenset({"report"})

#: subcommand -> module providing HELP, add_arguments(parser), run(args)
COMMANDS: dict[str, str] = {
    "enumerate": "platoon_smo.designer.commands",
    "verify": "platoon_smo.proofs.commands",
    "design": "platoon_smo.codegen.design",
    "codegen": "platoon_smo.codegen.commands",
    "detect": "platoon_smo.codegen.detect",
    "simulate": "platoon_smo.simulation.commands",
    "faults": "platoon_smo.simulation.fault_commands",
    "attack": "platoon_smo.attack.commands",
    "residuals": "platoon_smo.attack.residual_commands",
    "campaign": "platoon_smo.campaign.commands",
    "report": "platoon_smo.report",
    "check": "platoon_smo.check",
    "options": "platoon_smo.options",
}

#: exit statuses
EXIT_BAD_INPUT, EXIT_FAILED, EXIT_SIGINT = 2, 1, 130

#: the declaration of a command: module attribute -> (Command field, required, type)
PROTOCOL: dict[str, tuple[str, bool, type]] = {
    "HELP": ("help", True, str),
    "add_arguments": ("add_arguments", True, Callable),
    "run": ("run", True, Callable),
    "validate": ("validate", False, Callable),
    "outputs": ("outputs", False, Callable),
    "WRITES": ("writes", False, bool),
    "STAGED": ("staged", False, bool),
    "SEEDED": ("seeded", False, bool),
}
_KIND_TEXT = {Callable: "a callable", str: "a non-empty str", bool: "True or False"}
#: how alike (difflib ratio, case folded) a module attribute must be to a protocol name to count as its misspelling
NEAR_MISS = 0.8


@dataclass(frozen=True)
class Command:
    """One subcommand as its module declares it (see the module docstring); fields checked on construction."""

    name: str
    module: str
    help: str
    add_arguments: Callable
    run: Callable
    validate: Callable | None = None
    outputs: Callable | None = None
    writes: bool = True
    staged: bool = True
    seeded: bool = False

    def __post_init__(self):
        for attr, (fname, required, kind) in PROTOCOL.items():
            v = getattr(self, fname)
            if v is None and not required:
                continue
            ok = callable(v) if kind is Callable else isinstance(v, kind)
            if not ok or (kind is str and not v.strip()):
                raise TypeError(f"command {self.name!r} ({self.module}): {attr} must be "
                                f"{_KIND_TEXT.get(kind, kind.__name__)}; got {v!r}")

    @classmethod
    def from_module(cls, name: str, module: str) -> Command:
        """Read the declaration of ``module``.

        Raises
        ------
        TypeError
            If a required attribute is missing, one has the wrong type, or a public module attribute is a near
            miss of a protocol name (a misspelling that would otherwise leave the default in force).
        """
        mod = importlib.import_module(module)
        names = {k.lower(): k for k in PROTOCOL}
        for k in vars(mod):
            if k in PROTOCOL or k.startswith("_"):
                continue
            close = difflib.get_close_matches(k.lower(), list(names), n=1, cutoff=NEAR_MISS)
            if close:
                raise TypeError(f"command {name!r} ({module}) declares {k!r}: did you mean {names[close[0]]!r}? "
                                f"(the command protocol is {sorted(PROTOCOL)})")
        missing = [k for k, (_, required, _) in PROTOCOL.items() if required and not hasattr(mod, k)]
        if missing:
            raise TypeError(f"command {name!r} ({module}) does not declare {missing}")
        return cls(name, module, **{f: getattr(mod, k) for k, (f, _, _) in PROTOCOL.items() if hasattr(mod, k)})

    def output_names(self, args) -> list[str]:
        """The names a run with ``args`` writes (empty when the command does not say)."""
        return list(self.outputs(args)) if self.outputs is not None else []


def command(name: str) -> Command:
    """The :class:`Command` registered as ``name`` in :data:`COMMANDS`, read from its module at each call (the
    import is cached by Python; reading the attributes again keeps a patched or reloaded module in force)."""
    return Command.from_module(name, COMMANDS[name])


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        """One line on stderr and exit status 2 (argparse's status; its usage block is left out)."""
        m = re.match(r"argument (\S+?)(?:/\S+)?: (.*)$", message, re.S)
        if m and m.group(2).startswith(m.group(1) + " "):  # our validators name the option already
            message = m.group(2)
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _version() -> str:
    """The installed distribution's version (package metadata)."""
    from importlib import metadata

    try:
        return metadata.version("platoon-smo")
    except metadata.PackageNotFoundError:  # run from a source tree that is not installed
        return "unknown (not installed)"


def build_parser(full: set[str] | None = None) -> argparse.ArgumentParser:
    """The argument parser, one subparser per entry of COMMANDS.

    Parameters
    ----------
    full : set of str, optional
        The subcommands whose own arguments are added (their ``add_arguments`` may import a layer's
        numerical stack); None adds all.  The others get only ``--params``/``--out`` and their help
        line, so ``platoon-smo --help`` imports nothing heavy.
    """
    from platoon_smo.common.validate import argtype, out_path

    ap = _Parser(prog="platoon-smo",
                 description="Design, verify, generate and simulate SMO attack detectors for CACC platoons.")
    ap.add_argument("--version", action="version", version=f"platoon-smo {_version()}")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        cmd = command(name)
        p = sub.add_parser(name, help=cmd.help, description=cmd.help)
        p.add_argument("--params", type=Path, default=None, metavar="FILE",
                       help="parameter file (TOML); default: Table 1 shipped with the package")
        p.add_argument("--model", type=Path, default=None, metavar="FILE",
                       help="model file (TOML: states, inputs, outputs, A, B, E, F, C, c over named positive "
                            "parameters); replaces the parameter file's model")
        p.add_argument("--out", type=argtype(out_path, "--out"), default=None, metavar="DIR",
                       help="output directory (default: reports/; when it holds files, only 'report' "
                            "replaces them without --force)")
        if cmd.writes:
            p.add_argument("--force", action="store_true",
                           help="write into ./reports even when --out is not given and it holds files")
        if full is None or name in full:
            cmd.add_arguments(p)
        p.set_defaults(func=cmd.run)
    return ap


def _command_of(argv: list[str]) -> set[str]:
    """The subcommand named in argv (the first token that is one), as a set for build_parser."""
    return {next((a for a in argv if a in COMMANDS), "")} - {""}


def _resolve_out(args) -> None:
    """Default --out, and the rule that protects a non-empty ./reports from commands that write."""
    explicit = args.out is not None
    if not explicit:
        args.out = DEFAULT_OUT
    if explicit or not command(args.command).writes:
        return
    try:
        held = args.out.is_dir() and any(not e.name.startswith(".") for e in args.out.iterdir())
    except OSError:
        held = False
    if held and (args.command in DEFAULT_OUT_WRITERS or getattr(args, "force", False)):
        _say(args, "note", f"no --out given: replacing the results in ./{args.out} (in a checkout: the committed "
                           "reports); they change only if this run succeeds")
        return
    if held:
        raise ParameterError(f"no --out given and ./{args.out} already holds results (in a checkout: the committed "
                             f"reports, which only 'platoon-smo report' regenerates); pass --out DIR, or --force to "
                             f"overwrite ./{args.out}")


def _model_file(args) -> Path | None:
    """--model FILE, checked (a readable regular file of at most 1 MiB)."""
    from platoon_smo.common.validate import check_input_file

    m = getattr(args, "model", None)
    if m is not None:
        check_input_file(m, "model file")
    return m


def validate_args(args) -> None:
    """Every check that can be made before computing: the parameter file and values, the command's arguments.

    Raises
    ------
    ParameterError
        The first bad input, named.
    """
    from platoon_smo.common.validate import check_input_file
    from platoon_smo.designer.params import load_params

    if args.params is not None:
        check_input_file(args.params, "parameter file")
    load_params(args.params)
    cmd = command(args.command)
    if cmd.validate is not None:
        cmd.validate(args)


def run_record(args) -> dict:
    """The manifest's record of this run (:func:`platoon_smo.common.manifest.run_record`)."""
    from platoon_smo.common.manifest import run_record as record
    from platoon_smo.designer.params import default_params_path

    pfile = default_params_path() if args.params is None else Path(args.params)
    return record(args, pfile, seeded=command(args.command).seeded or args.command == "report")


def _say(args, kind: str, text: str) -> None:
    print(f"platoon-smo {args.command}: {kind}: {text}", file=sys.stderr, flush=True)


def _execute(args) -> int:
    """:func:`_run` with --model FILE in force for this run only."""
    from platoon_smo.designer.params import set_model_override

    try:
        return _run(args)
    finally:
        set_model_override(None)


def _run(args) -> int:
    from platoon_smo.common.manifest import check, refuse_mixed
    from platoon_smo.common.outputs import StagedRun, private_tempdir
    from platoon_smo.common.validate import check_targets, output_dir
    from platoon_smo.designer.params import set_model_override

    cmd = command(args.command)
    set_model_override(_model_file(args))
    _resolve_out(args)
    if not cmd.writes:
        return args.func(args)
    output_dir(args.out)
    validate_args(args)
    if not cmd.staged:  # it writes atomically, chunk by chunk, into --out itself (campaign)
        return args.func(args)
    if cmd.outputs is not None:
        check_targets(args.out, cmd.output_names(args) + ["manifest.json"])
    prov, names = getattr(args, "provenance", None), cmd.output_names(args)
    refuse_mixed(args.out, prov, names)
    if cmd.seeded and hasattr(args, "seed"):  # one noise seed per directory, as one design
        from platoon_smo.common.manifest import refuse_other_seed
        from platoon_smo.designer.params import load_params

        seed = load_params(args.params).seed if args.seed is None else args.seed
        refuse_other_seed(args.out, seed, names)
    state = check(args.out)
    for p in state.problems:
        _say(args, "warning", f"{args.out}/ {p} (see 'platoon-smo check --out {args.out}')")
    final = args.out
    with private_tempdir(), StagedRun(final) as run:
        if run.reaped:
            n = len(run.reaped)
            _say(args, "note", f"removed {n} {'temporary' if n == 1 else 'temporaries'} of runs that were killed "
                               f"({', '.join(run.reaped[:3])}{', ...' if len(run.reaped) > 3 else ''})")
        args.out, args.final_out = run.stage, final
        try:
            status = args.func(args)
        finally:
            args.out = final
        if status in (0, 3):  # 3: checks failed (a finding): the outputs are complete
            # under the folder's lock: a run that committed meanwhile (another design) is refused too
            run.commit(run_record(args), recheck=lambda doc: refuse_mixed(final, prov, names, doc))
            args.committed = True
    return status


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status.

    0 success; 1 a solver failed or the system refused (disk full, ...); 2 bad input (nothing
    written); 3 a check failed (``simulate --strict``, ``check``); 130 SIGINT; 128 + N another signal N (143 SIGTERM).

    As the console script (``argv`` None) the process ends after it: a second Ctrl-C while the message of
    the first is printed still exits 130, and one during Python's shutdown (Dask's exit handlers) is
    ignored, so that it can neither turn the status into -2 nor print a traceback.
    """
    if argv is not None:
        return _main(argv)
    import signal

    try:
        status = _main(None)
    except KeyboardInterrupt:
        status = EXIT_SIGINT
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the process exits now
    return status


def _main(argv: list[str] | None) -> int:
    from platoon_smo.common.outputs import Terminated, signals_as_exceptions

    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        args = build_parser(_command_of(argv)).parse_args(argv)
    except KeyboardInterrupt:
        print("platoon-smo: interrupted", file=sys.stderr)
        return EXIT_SIGINT
    try:
        with signals_as_exceptions():
            return _execute(args)
    except (ParameterError, ModelError, AssumptionViolated, SignalError) as exc:
        _say(args, "error", str(exc))
        return EXIT_BAD_INPUT
    except SolverFailed as exc:
        _say(args, "solver failed", str(exc))
        return EXIT_FAILED
    except (KeyboardInterrupt, Terminated) as exc:
        what = "SIGINT" if isinstance(exc, KeyboardInterrupt) else f"signal {exc.signum}"
        left = ("its outputs were already in place" if getattr(args, "committed", False)
                else "nothing of this run was written")
        _say(args, "interrupted", f"stopped by {what}; {left}")
        return EXIT_SIGINT if isinstance(exc, KeyboardInterrupt) else 128 + exc.signum
    except MemoryError:
        _say(args, "error", "out of memory")
        return EXIT_FAILED
    except OSError as exc:
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        _say(args, "error", f"{exc.strerror or exc}{where}")
        return EXIT_FAILED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
