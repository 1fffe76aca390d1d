"""The design as an artifact: ``design.json``, its one writer and its one loader.

A design is the choice (model, T_y order, h, deployment option) at given parameters.  Every command after
``enumerate`` takes it the same way (:func:`add_design_arguments`): ``--design ORDER:H``, ``--design FILE``
(a ``design.json`` written by ``platoon-smo design``) or nothing (the chosen design of the parameters' model,
:func:`platoon_smo.designer.enumerate.choose_design`), with ``--deploy paper|stabilised`` and ``--alpha A``.

:func:`choose` turns those options into a :class:`DesignChoice` (cheap: the design space is cached in the
process) whose :meth:`DesignChoice.ref` every output JSON and the manifest record (``provenance``);
:func:`build` computes the numeric design and its threshold constants; :func:`design_document` is what
``design.json`` holds; :func:`load_design_file` reads one back and validates it (a bad file raises
ParameterError naming the key: exit status 2).

A design file pins the design; it does not replace the computation: the commands recompute the design
from (order, h, deploy, alpha) at the parameters and refuse when the exact T differs from the file's (a
file of another version or another parameter set), or when the parameters' hash differs from the file's.
"""

from __future__ import annotations

import argparse
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from platoon_smo.common.errors import AssumptionViolated, ParameterError
from platoon_smo.common.limits import MAX_ALPHA, MAX_DESIGN_BYTES
from platoon_smo.common.validate import argtype, number
from platoon_smo.designer.advice import design_label as _label
from platoon_smo.designer.advice import no_design_message

__all__ = ["FORMAT", "KIND", "DESIGN_FILE", "DEPLOY", "DesignChoice", "Built", "add_design_arguments", "choose",
           "choose_from_args", "build", "design_document", "write_design", "load_design_file", "provenance",
           "no_design_message", "LOOP_OUTPUTS", "require_loop_outputs", "HELP", "add_arguments", "validate", "outputs", "run"]

#: format of design.json (bumped when a key changes meaning)
FORMAT = 1
#: value of design.json's "kind"
KIND = "platoon-smo design"
#: the file ``platoon-smo design`` writes into --out
DESIGN_FILE = "design.json"
#: deployment options: the paper's witness T, or option (b), the stabilised T = T_K T_0
DEPLOY = ("paper", "stabilised")
#: largest design file read (:data:`~platoon_smo.common.limits.MAX_DESIGN_BYTES`)
_MAX_BYTES = MAX_DESIGN_BYTES

_ORDER_H = re.compile(r"\s*[0-9](?:\s*,?\s*[0-9])*\s*:\s*[0-9]+\s*")


@dataclass(frozen=True)
class DesignChoice:
    """What --design / --deploy / --alpha select, before anything numeric is computed."""

    model: str  #: LinearModel.name (with the sensor choice, e.g. ``cacc2[gap,rel_speed,v]``)
    order: tuple[int, ...]  #: T_y as 1-based indices of y~
    h: int  #: number of filtered outputs
    deploy: str  #: one of DEPLOY
    alpha: float | None  #: decay rate of option (b) [1/s]; None for the paper's T (or the default ALPHA)
    source: str  #: "default", "ORDER:H" as given, or the design file's path
    params_sha256: str  #: platoon_smo.designer.params.params_sha256 of the parameters
    file_T: tuple | None = field(default=None, repr=False)  #: exact T of a design file (checked by build)

    def ref(self) -> dict:
        """The identity recorded in outputs and the manifest: two runs mix designs when their refs differ."""
        return {"model": self.model, "order": list(self.order), "h": self.h, "deploy": self.deploy,
                "alpha": self.alpha, "params_sha256": self.params_sha256}

    @property
    def label(self) -> str:
        """``2134:3`` (``2,1,3,4,5:3`` when p > 9), with the option when it is not the paper's."""
        o = ("".join if len(self.order) < 10 else ",".join)(str(j) for j in self.order)
        return f"{o}:{self.h}" + ("" if self.deploy == "paper" else f" ({self.deploy})")

    def __repr__(self) -> str:
        return f"DesignChoice({self.label}, model={self.model!r}, source={self.source!r})"


@dataclass(frozen=True, repr=False)
class Built:
    """A design computed at the parameters: NumericDesign, threshold constants, option (b)'s record."""

    choice: DesignChoice
    nd: object  #: platoon_smo.designer.numeric.NumericDesign
    constants: object  #: platoon_smo.proofs.bounds.ThresholdConstants (all-time ones for option (b))
    stabilised: object = None  #: platoon_smo.proofs.stabilised.StabilisedDesign, option (b) only
    record: dict | None = None  #: codegen.commands.deploy_record of option (b)

    def __repr__(self) -> str:
        return f"Built({self.choice.label}, model={self.choice.model!r})"


def _design_arg(text: str) -> str:
    if not text or not text.strip():
        raise argparse.ArgumentTypeError("--design must be ORDER:H (e.g. 2134:3) or a design.json file; got ''")
    return text


def add_design_arguments(p: argparse.ArgumentParser, deploy: bool = True) -> None:
    """--design ORDER:H|FILE, and (``deploy``) --deploy paper|stabilised and --alpha A."""
    p.add_argument("--design", type=_design_arg, default=None, metavar="ORDER:H|FILE",
                   help="design: T_y order and h (2134:3 or 2,1,3,4:3), or a design.json of 'platoon-smo design'; "
                        "default the chosen design of the parameters' model (Sec. V's rule)")
    if deploy:
        p.add_argument("--deploy", choices=DEPLOY, default=None,
                       help="which T: the paper's witness (default), or the stabilised T = T_K T_0 of option (b) "
                            "(no trust-dependent mode; all-time thresholds); default the design file's, else paper")
        p.add_argument("--alpha", type=argtype(number, "--alpha", lo=0, hi=MAX_ALPHA, lo_open=True, unit="1/s",
                                        why="the limit MAX_ALPHA"), default=None, metavar="A",
                       help="decay rate [1/s] of the stabilised modes (--deploy stabilised); default "
                            "platoon_smo.proofs.stabilised.ALPHA")


def _admissible_list(space, k: int = 3) -> str:
    from platoon_smo.designer.transform import FAMILIES

    ok = [d for d in space.designs if any(d.family_verdict(f)["all"] for f in FAMILIES)]
    ok.sort(key=lambda d: (-d.h, d.order))
    shown = ", ".join(_label(d.order, d.h) for d in ok[:k])
    return f"{len(ok)} admissible designs, e.g. {shown}" if ok else "no admissible design"


def choose(params, design: str | None = None, deploy: str | None = None, alpha: float | None = None,
           model=None) -> DesignChoice:
    """The design the options select (see the module docstring).

    Raises
    ------
    ParameterError
        A malformed ORDER:H, an unreadable or invalid design file, a file of another model or other
        parameters, --deploy/--alpha contradicting the file, --alpha without --deploy stabilised.
    AssumptionViolated
        No design of the model is admissible (the message names the measurement to add), or ORDER:H names
        a design whose observer does not exist (the message names admissible ones).
    """
    from platoon_smo.designer.enumerate import chosen_design, design_space
    from platoon_smo.designer.model import model_for
    from platoon_smo.designer.params import params_sha256

    from .commands import parse_design

    model = model or model_for(params)
    sha = params_sha256(params)
    file_T = None
    if design is not None and not _ORDER_H.fullmatch(design):
        doc = load_design_file(design, design_symbols(model))
        if doc["model"]["name"] != model.name:
            raise ParameterError(f"--design {design}: the file is a design of model {doc['model']['name']!r}; the "
                                 f"parameters choose model {model.name!r}")
        if doc["params"]["sha256"] != sha:
            raise ParameterError(f"--design {design}: the file was made with other parameters (sha256 "
                                 f"{doc['params']['sha256'][:12]}..., file {doc['params']['source']!r}) than --params "
                                 f"({sha[:12]}...); run 'platoon-smo design' with these parameters")
        if deploy is not None and deploy != doc["deploy"]:
            raise ParameterError(f"--deploy {deploy} contradicts --design {design} (a design with deploy "
                                 f"{doc['deploy']!r}); leave --deploy out")
        if alpha is not None and alpha != doc["alpha"]:
            raise ParameterError(f"--alpha {alpha!r} contradicts --design {design} (alpha {doc['alpha']!r})")
        order, h, deploy, alpha, file_T = tuple(doc["order"]), doc["h"], doc["deploy"], doc["alpha"], doc["T"]
        source = str(design)
    else:
        deploy = deploy or "paper"
        if deploy not in DEPLOY:
            raise ParameterError(f"--deploy must be one of {list(DEPLOY)}; got {deploy!r}")
        if deploy == "paper" and alpha is not None:
            raise ParameterError(f"--alpha {alpha!r} applies only to --deploy stabilised")
        if design is None:  # the rule's first admissible design: no need for the whole design space
            chosen = chosen_design(model)
            if chosen is None:
                raise AssumptionViolated(no_design_message(model, params))
            order, h, source = tuple(chosen.order), chosen.h, "default"
        else:
            space = design_space(model, params, progress=False)
            order, h = parse_design(design, model.p)
            source = design
            d = space.get(order, h)
            if not any(m.polesE.verdict is True for m in d.members["selection"]):
                chosen = ("" if space.chosen is None else
                          f"; the chosen design is {_label(space.chosen.order, space.chosen.h)}")
                raise AssumptionViolated(
                    f"--design {design}: design {_label(order, h)} of model {model.name!r} has no observer: no T "
                    f"of the selection family satisfies ass:polesE (an unstable or uncontrollable pole of "
                    f"(A11, E1)); {_admissible_list(space)}{chosen} (see 'platoon-smo enumerate')")
    return DesignChoice(model.name, tuple(order), int(h), deploy, alpha, source, sha,
                        None if file_T is None else tuple(tuple(r) for r in file_T))


def choose_from_args(args, params=None) -> DesignChoice:
    """:func:`choose` from a command's parsed --params, --design, --deploy, --alpha (missing ones: defaults)."""
    from platoon_smo.designer.params import load_params

    params = params or load_params(args.params)
    return choose(params, getattr(args, "design", None), getattr(args, "deploy", None), getattr(args, "alpha", None))


def provenance(choice: DesignChoice | None, params=None) -> dict:
    """What every output JSON records under "provenance": the design's ref and the parameters' hash."""
    from platoon_smo.designer.params import params_sha256

    sha = choice.params_sha256 if choice is not None else params_sha256(params)
    return {"design": None if choice is None else choice.ref(), "params_sha256": sha}


#: the measurements the compiled closed loops (simulation/sim_driver.c, fault_driver.c) and the attack programs
#: (attack/model.py) are written for: y~ of the two-car model in this order
LOOP_OUTPUTS = ("gap", "rel_speed", "v", "a")


def require_loop_outputs(params, command: str, subset: bool = False) -> None:
    """Refuse, before computing, a sensor set the closed loop of ``command`` does not take (exit 2).

    ``subset``: the command's loop feeds its observer any of the four measurements, in the model's order
    (``simulate``: platoon_smo.simulation.loop.observer_rows); else it takes exactly LOOP_OUTPUTS.

    Raises
    ------
    ParameterError
        Naming the model's outputs and the ones the loop needs.
    """
    from platoon_smo.designer.model import model_for

    model = model_for(params)
    outs = tuple(model.outputs)
    if subset and model.n0 == 6 and set(outs) <= set(LOOP_OUTPUTS) and len(set(outs)) == len(outs):
        return
    if subset:
        raise ParameterError(
            f"{command}: model {model.name!r} measures {list(outs)}; the closed loop of '{command}' measures "
            f"y~ = {list(LOOP_OUTPUTS)} of the two-car model and its observer reads distinct ones of them")
    if outs != LOOP_OUTPUTS or model.n0 != 6:
        raise ParameterError(
            f"{command}: model {model.name!r} measures {list(model.outputs)}; the closed loop of '{command}' (the "
            f"compiled driver and its Ploeg controller{', and the attack programs' if command == 'attack' else ''}) "
            f"takes exactly y~ = {list(LOOP_OUTPUTS)} of the two-car model; 'enumerate', 'design' and 'codegen' take "
            f"any sensor set")


def _mtxt(M) -> list[list[str]]:
    import sympy as sp

    M = sp.Matrix(M)
    return [[sp.sstr(M[i, j]) for j in range(M.cols)] for i in range(M.rows)]


def build(choice: DesignChoice, params, model=None) -> Built:
    """Compute the design at the parameters (numeric design, threshold constants, option (b)'s record).

    Raises
    ------
    ParameterError
        The choice came from a design file whose exact T differs from the one recomputed here.
    """
    from platoon_smo.designer.model import model_for
    from platoon_smo.designer.numeric import numeric_design
    from platoon_smo.proofs.bounds import threshold_constants

    from .commands import deploy_record

    model = model or model_for(params)
    sd = record = None
    if choice.deploy == "stabilised":
        from platoon_smo.proofs.stabilised import ALPHA, stabilised_design

        sd = stabilised_design(choice.order, choice.h, params, alpha=ALPHA if choice.alpha is None else choice.alpha)
        nd, tc, record = sd.nd, sd.constants, deploy_record(sd)
    else:
        nd = numeric_design(choice.order, choice.h, params=params, model=model)
        tc = threshold_constants(nd)
    if choice.file_T is not None:
        got = tuple(tuple(r) for r in _mtxt(nd.transformed.T))
        if got != choice.file_T:
            raise ParameterError(f"--design {choice.source}: the file's exact T differs from the T recomputed for "
                                 f"design {choice.label} at these parameters (file {list(map(list, choice.file_T))}, "
                                 f"recomputed {list(map(list, got))}); write it again with 'platoon-smo design'")
    return Built(choice, nd, tc, sd, record)


def _num(a):
    import numpy as np

    a = np.asarray(a, dtype=float)
    return [float(f"{x:.15g}") if math.isfinite(x) else ("inf" if x > 0 else "-inf" if x < 0 else "nan")
            for x in a.reshape(-1)] if a.ndim <= 1 else [_num(r) for r in a]


def _constants_json(tc) -> dict:
    import dataclasses

    import numpy as np

    out = {}
    for f in dataclasses.fields(tc):
        v = getattr(tc, f.name)
        if isinstance(v, np.ndarray):
            out[f.name] = _num(v) if v.dtype != bool else [bool(x) for x in v.reshape(-1)]
        elif isinstance(v, float):
            out[f.name] = _num([v])[0]
        elif isinstance(v, tuple):
            out[f.name] = list(v)
        else:
            out[f.name] = json.loads(json.dumps(v, default=str))
    return out


def design_document(b: Built, params) -> dict:
    """The content of design.json (deterministic; numbers to 15 significant digits)."""
    import numpy as np

    nd, c = b.nd, b.choice
    t = nd.transformed
    from platoon_smo.common.portable import to_float
    from platoon_smo.proofs.rank import G_matrix

    from .observer import _exact_blocks

    G = to_float(G_matrix(**_exact_blocks(nd)))  # ass:rank's G = A21 A11^+ F1 - F2, exact, rounded once
    numeric = {k: _num(getattr(nd, k)) for k in ("A11", "A12", "A21", "A22", "B1", "B2", "E1", "E2", "F1", "F2",
                                                 "D", "H", "A_f", "c", "c2", "Delta_bar", "eta_bar", "zeta1_bar")}
    numeric.update({"G": _num(G), "rho": _num(nd.rho), "A22s": _num(np.diag(nd.A22s)),
                    "A_nu": _num(np.diag(nd.A_nu)), "T": _num(nd.T)})
    y_names = [nd.model.outputs[j - 1] for j in nd.ext.y1] + ["z_" + nd.model.outputs[j - 1] for j in nd.ext.y2]
    return {
        "format": FORMAT, "kind": KIND,
        "about": "a design of platoon-smo: pass it to any command as --design FILE",
        "model": {"name": nd.model.name, "states": list(nd.model.states), "outputs": list(nd.model.outputs),
                  "p": nd.p},
        "params": {"source": getattr(params, "source", ""), "sha256": c.params_sha256},
        "order": list(c.order), "h": c.h, "deploy": c.deploy, "alpha": c.alpha,
        "label": c.label, "source": c.source,
        "T_source": nd.T_source, "witness": list(t.witness), "family": t.family,
        "state_x": list(nd.ext.state_names), "channels_y": y_names,
        "T": _mtxt(t.T), "K": None if b.record is None else b.record["K"],
        "numeric": numeric, "threshold_constants": _constants_json(b.constants),
        "deploy_record": b.record,
    }


def write_design(path, doc: dict) -> Path:
    """Write design.json atomically (the one writer)."""
    from platoon_smo.common.io import write_json

    return write_json(path, doc, sig=None)


#: key -> (type check, what is expected) of design.json's required keys
def _is_matrix_of_str(v) -> bool:
    return isinstance(v, list) and v and all(isinstance(r, list) and r and all(isinstance(x, str) for x in r)
                                               for r in v) and len({len(r) for r in v}) == 1


_REQUIRED = {
    "format": (lambda v: v == FORMAT, f"{FORMAT}"),
    "kind": (lambda v: v == KIND, repr(KIND)),
    "model": (lambda v: isinstance(v, dict) and isinstance(v.get("name"), str)
              and isinstance(v.get("outputs"), list), "an object with 'name' and 'outputs'"),
    "params": (lambda v: isinstance(v, dict) and isinstance(v.get("sha256"), str)
               and re.fullmatch(r"[0-9a-f]{64}", v["sha256"]) is not None and isinstance(v.get("source"), str),
               "an object with 'source' and a 64-hex 'sha256'"),
    "order": (lambda v: isinstance(v, list) and v and all(isinstance(x, int) and not isinstance(x, bool) for x in v)
              and sorted(v) == list(range(1, len(v) + 1)), "a permutation of 1..p"),
    "h": (lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0, "an integer >= 0"),
    "deploy": (lambda v: v in DEPLOY, f"one of {list(DEPLOY)}"),
    "alpha": (lambda v: v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)
                                      and math.isfinite(v) and 0 < v <= MAX_ALPHA), f"null or a number in (0, {MAX_ALPHA:g}]"),
    "T": (_is_matrix_of_str, "a square matrix of sympy strings"),
    "numeric": (lambda v: isinstance(v, dict), "an object"),
    "threshold_constants": (lambda v: isinstance(v, dict), "an object"),
}


def design_symbols(model) -> dict:
    """The names a design file's exact T may use: the model's symbols and the filter gains f_j, with their assumptions."""
    from platoon_smo.designer.model import filter_gain

    syms = set(model.symbols) | {filter_gain(j) for j in range(1, model.p + 1)}
    return {str(s): s for s in syms}


def load_design_file(path, symbols: dict | None = None) -> dict:
    """Read and validate a design.json (the one loader).

    The entries of T are read by :func:`platoon_smo.common.expr.parse_expr` (never evaluated as Python) over
    ``symbols``, the model's declared symbols (name -> sympy Symbol, :func:`design_symbols`; default: none).

    Raises
    ------
    ParameterError
        Unreadable, not JSON, or a key missing or of the wrong kind (the message names the key); a T entry
        outside the expression grammar, T not square, or len(order) / h inconsistent with the model's outputs.
    """
    from platoon_smo.common.expr import parse_expr
    from platoon_smo.common.validate import parse_json, read_input_file

    p = Path(path)
    data = read_input_file(p, "design file", limit=_MAX_BYTES)
    doc = parse_json(data, f"design file {str(p)!r}")  # nesting bounded: never a RecursionError
    if not isinstance(doc, dict):
        raise ParameterError(f"design file {str(p)!r} must hold a JSON object; got {type(doc).__name__}")
    for key, (ok, want) in _REQUIRED.items():
        if key not in doc:
            raise ParameterError(f"design file {str(p)!r}: missing key {key!r} ({want})")
        if not ok(doc[key]):
            raise ParameterError(f"design file {str(p)!r}: key {key!r} must be {want}; got {doc[key]!r:.200}")
    n = len(doc["T"])
    if len(doc["T"][0]) != n:
        raise ParameterError(f"design file {str(p)!r}: key 'T' must be square; got {n} x {len(doc['T'][0])}")
    pm = len(doc["model"]["outputs"])
    if len(doc["order"]) != pm:
        raise ParameterError(f"design file {str(p)!r}: key 'order' has {len(doc['order'])} entries for a model "
                             f"with {pm} outputs")
    if doc["h"] > pm:
        raise ParameterError(f"design file {str(p)!r}: key 'h' must be in 0..{pm}; got {doc['h']}")
    states = doc["model"].get("states")
    if isinstance(states, list) and n != len(states) + doc["h"]:  # checked before any entry is parsed
        raise ParameterError(f"design file {str(p)!r}: key 'T' must be {len(states) + doc['h']} x "
                             f"{len(states) + doc['h']} (the model's {len(states)} states and h = {doc['h']} "
                             f"filter states); got {n} x {n}")
    symbols = dict(symbols or {})
    for i, row in enumerate(doc["T"]):  # parsed, never evaluated: the file may come from anyone
        for j, x in enumerate(row):
            parse_expr(x, symbols, f"design file {str(p)!r}: key 'T[{i}][{j}]'")
    if doc["deploy"] == "paper" and doc["alpha"] is not None:
        raise ParameterError(f"design file {str(p)!r}: key 'alpha' must be null for deploy 'paper'")
    return doc


# ------------------------------------------------------------------ the ``design`` subcommand
HELP = "write design.json: one design (model, params hash, T_y order, h, deploy option, exact T/K, numeric blocks)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    """--design ORDER:H|FILE, --deploy paper|stabilised, --alpha A."""
    add_design_arguments(p)


def validate(args) -> None:
    """Choose the design before staging (bad ORDER:H, file, --alpha: ParameterError) and record its provenance."""
    args.provenance = provenance(choose_from_args(args))


def outputs(args) -> list[str]:
    """What a run writes into --out."""
    return [DESIGN_FILE]


def run(args) -> int:
    """Write DIR/design.json."""
    from platoon_smo.common.outputs import final_path
    from platoon_smo.designer.params import load_params

    params = load_params(args.params)
    choice = choose_from_args(args, params)
    b = build(choice, params)
    doc = design_document(b, params)
    doc["provenance"] = provenance(choice)
    write_design(args.out / DESIGN_FILE, doc)
    print(f"design: model {choice.model}, design {choice.label}, T from {b.nd.T_source}; "
          f"wrote {final_path(args, args.out / DESIGN_FILE)}")
    return 0
