"""A model in a TOML file: states, inputs, outputs and the matrices of eq. (full_CACC_model) as expressions.

The ``ss(A, B, C, D)`` habit without Python to write::

    name = "my_cacc"
    states = ["p_prev", "v_prev", "a_prev", "p", "v", "a"]
    inputs = ["u_prev", "u"]
    outputs = ["gap", "rel_speed", "v", "a"]
    A = [[0, 1, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0], [0, 0, "-1/(r_tau*tau_prev)", 0, 0, 0], ...]
    B = ...            # (n0, m), m = len(inputs)
    E = ...            # (n0, q): uncertainty directions eta~
    F = ...            # (n0, r): attack directions Delta u
    C = ...            # (p, n0)
    c = ["-L", 0, 0, 0]   # optional constant output offset c~ (default 0)
    [parameters]       # optional: more named positive parameters, with their values
    m = 1500.0

Entries are numbers or strings of arithmetic (``+ - * / ** ^ ( )``) over the named positive parameters:
those of the parameter file, ``tau_prev``, ``tau`` (car i's, also ``tau_i``), ``r_tau``, ``L``, ``tau_hat``
(= r_tau tau_prev), and those of ``[parameters]``.  An unknown symbol, a wrong shape, an unknown key or a
non-positive parameter raises :class:`~platoon_smo.common.errors.ModelError` naming it (CLI exit 2).
The strings are read by :func:`platoon_smo.common.expr.parse_expr`, never evaluated as Python: integer
powers up to 64, numbers exact (``0.1`` is 1/10), every size bounded (:mod:`platoon_smo.common.limits`).

A parameter file chooses the file with ``model = "path/to/model.toml"`` (relative to the parameter file);
every command also takes ``--model FILE`` (it replaces the parameter file's ``model``).
"""

from __future__ import annotations

import hashlib
import math
import re
from pathlib import Path

import sympy as sp

from platoon_smo.common.errors import ModelError, ParameterError
from platoon_smo.common.expr import ExprError, parse_expr
from platoon_smo.common.limits import MAX_EXPR_CHARS
from platoon_smo.common.validate import read_input_file, read_toml_file

from .model import SYM, LinearModel

__all__ = ["load_model_file", "is_model_file", "model_file_sha256", "KNOWN_SYMBOLS", "KEYS"]

#: the parameter file's symbols a model file may use (name -> sympy expression over positive symbols)
KNOWN_SYMBOLS = {"tau_prev": SYM.tau_prev, "tau": SYM.tau, "tau_i": SYM.tau, "r_tau": SYM.r_tau, "L": SYM.L,
                 "tau_hat": SYM.tau_hat}
#: top-level keys of a model file (required ones first)
KEYS = ("name", "states", "inputs", "outputs", "A", "B", "E", "F", "C", "c", "description", "parameters")
_REQUIRED = KEYS[:9]
_EXPR = re.compile(r"[A-Za-z0-9_+\-*/^(). ]+")
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*")


def is_model_file(name: str) -> bool:
    """A parameter file's ``model`` names a file (``*.toml``) rather than a built-in model."""
    return isinstance(name, str) and name.endswith(".toml")


def model_file_sha256(path) -> str:
    """The hex SHA-256 of the model file's bytes (part of the parameters' hash)."""
    return hashlib.sha256(read_input_file(Path(path), "model file")).hexdigest()


def _names(raw, key: str) -> tuple[str, ...]:
    v = raw[key]
    if (not isinstance(v, list) or not v or not all(isinstance(x, str) and _NAME.fullmatch(x) for x in v)
            or len(set(v)) != len(v)):
        raise ModelError(f"{key} must be a non-empty list of distinct names (letters, digits, _); got {v!r}")
    return tuple(v)


def _entry(x, where: str, symbols: dict) -> sp.Expr:
    if isinstance(x, bool):
        raise ModelError(f"{where} must be a number or an expression string; got {x!r}")
    if isinstance(x, int):
        return sp.Integer(x)
    if isinstance(x, float):
        if not math.isfinite(x):
            raise ModelError(f"{where} must be finite; got {x!r}")
        return sp.Rational(repr(x))
    if isinstance(x, str) and len(x) > MAX_EXPR_CHARS:
        raise ModelError(f"{where} must be an expression of at most {MAX_EXPR_CHARS} characters; got {len(x)}")
    if not isinstance(x, str) or not x.strip() or not _EXPR.fullmatch(x):
        raise ModelError(f"{where} must be a number or an arithmetic expression (+ - * / ^ ( ) over named "
                         f"parameters); got {x!r}")
    unknown = sorted(set(re.findall(r"(?<![0-9.])[A-Za-z_][A-Za-z0-9_]*", x)) - set(symbols))
    if unknown:
        raise ModelError(f"{where} = {x!r}: unknown symbol {unknown[0]!r}; the named positive parameters are "
                         f"{sorted(symbols)} (add others under [parameters])")
    try:
        return parse_expr(x, symbols, where)
    except ExprError as exc:
        raise ModelError(str(exc)) from None


def _matrix(raw, key: str, rows: int | None, cols: int | None, symbols: dict) -> sp.Matrix:
    v = raw[key]
    if key == "c" and isinstance(v, list) and all(not isinstance(r, list) for r in v):
        v = [[x] for x in v]  # a column given as a flat list
    if not isinstance(v, list) or not v or not all(isinstance(r, list) and r for r in v):
        raise ModelError(f"{key} must be a list of rows (lists); got {v!r:.120}")
    if len({len(r) for r in v}) != 1:
        raise ModelError(f"{key} must have rows of one length; got lengths {[len(r) for r in v]}")
    shape = (len(v), len(v[0]))
    want = (rows if rows is not None else shape[0], cols if cols is not None else shape[1])
    if shape != want:
        raise ModelError(f"{key} must be {want}; got shape {shape}")
    return sp.Matrix([[_entry(x, f"{key}[{i}][{j}]", symbols) for j, x in enumerate(r)] for i, r in enumerate(v)])


def load_model_file(path) -> LinearModel:
    """Read and validate a model file (see the module docstring) into a :class:`LinearModel`.

    Raises
    ------
    ModelError
        Unreadable or not TOML, an unknown or missing key, a bad name list, a wrong shape, an unknown
        symbol, a parameter that is not a positive number or that shadows a known one.
    """
    p = Path(path)
    try:
        raw = read_toml_file(p, "model file")  # a regular file, bounded in size and nesting
    except ParameterError as exc:  # unreadable, too large, not a file, not TOML, nested too deeply
        raise ModelError(str(exc)) from None
    try:
        return _build(raw)
    except ModelError as exc:
        raise ModelError(f"model file {p.name}: {exc}") from None


def _build(raw: dict) -> LinearModel:
    unknown = sorted(set(raw) - set(KEYS))
    if unknown:
        raise ModelError(f"unknown key {unknown[0]!r}; expected some of {list(KEYS)}")
    missing = [k for k in _REQUIRED if k not in raw]
    if missing:
        raise ModelError(f"missing key {missing[0]!r} (required: {list(_REQUIRED)})")
    name = raw["name"]
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ModelError(f"name must be a name (letters, digits, _); got {name!r}")
    symbols = dict(KNOWN_SYMBOLS)
    values = []
    extra = raw.get("parameters", {})
    if not isinstance(extra, dict):
        raise ModelError(f"[parameters] must be a table of name = positive number; got {extra!r}")
    for k, v in extra.items():
        if not _NAME.fullmatch(k) or k in KNOWN_SYMBOLS:
            raise ModelError(f"[parameters].{k}: a parameter needs a new name (not one of {sorted(KNOWN_SYMBOLS)})")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not v > 0:
            raise ModelError(f"[parameters].{k} must be a finite number > 0 (parameters are positive); got {v!r}")
        s = sp.Symbol(k, positive=True)
        symbols[k] = s
        values.append((s, sp.Rational(repr(float(v))) if isinstance(v, float) else sp.Integer(v)))
    states, inputs, outputs = _names(raw, "states"), _names(raw, "inputs"), _names(raw, "outputs")
    n0, m, p = len(states), len(inputs), len(outputs)
    A = _matrix(raw, "A", n0, n0, symbols)
    B = _matrix(raw, "B", n0, m, symbols)
    E = _matrix(raw, "E", n0, None, symbols)
    F = _matrix(raw, "F", n0, None, symbols)
    C = _matrix(raw, "C", p, n0, symbols)
    c = _matrix(raw, "c", p, 1, symbols) if "c" in raw else sp.zeros(p, 1)
    desc = raw.get("description", "")
    if not isinstance(desc, str):
        raise ModelError(f"description must be a string; got {desc!r}")
    return LinearModel(name, states, inputs, outputs, A, B, E, F, C, c, desc, tuple(values))
