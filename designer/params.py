"""Parameters: Table 1 (`tab:param`) as a frozen, validated dataclass loaded from TOML.

Every value is checked at construction.  A bad file raises
:class:`~platoon_smo.common.errors.ParameterError` whose message names the key, the value
found and what was expected; the CLI turns it into exit status 2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from types import MappingProxyType

import sympy as sp

from platoon_smo.common.errors import ParameterError
from platoon_smo.common.limits import MAX_DT, MAX_SEED, MIN_DT
from platoon_smo.common.validate import parse_toml, read_input_file

__all__ = ["Params", "load_params", "default_params_path", "params_sha256", "set_model_override", "model_override",
           "SCHEMA", "RANGES", "STABLE_STEP"]

#: table -> key -> kind ("float", "vector", "pair", "str").  Vectors are "per channel" (length p).
SCHEMA: dict[str, dict[str, str]] = {
    "": {"model": "str"},
    "initial": {k: "float" for k in ("p_prev", "v_prev", "a_prev", "p", "v", "a")},
    "vehicle": {"tau_prev": "float", "tau": "float", "L": "float", "r_tau": "float", "r_tau_bounds": "pair"},
    "controller": {"h_ref": "float", "r": "float", "kp": "float", "kd": "float"},
    "observer": {"a_fil": "vector", "A_nu": "vector", "A22s": "vector", "rho": "vector"},
    "bounds": {"Delta_u_bar": "float", "Delta_y_bar": "vector", "eta_tilde_bar": "float", "zeta_bar": "vector"},
    "simulation": {"dt": "float", "t_end": "float", "seed": "int", "method": "str", "boundary_layer": "float"},
}


#: optional keys: table -> key -> kind
OPTIONAL: dict[str, dict[str, str]] = {"": {"sensors": "strlist"}}

#: (table, key) -> (lo, hi, unit, reason): the range of every number, both ends included, checked after
#: the sign conditions of :class:`Params`.  Wide enough for any car and any tuning; narrow enough that
#: what follows from a value stays finite (kp = 1e300 made 29,998 NaN rows; tau = 1e-300 a singular
#: matrix).  Entries of vectors are checked one by one; "*" stands for every key of the table.
RANGES: dict[tuple[str, str], tuple[float, float, str, str]] = {
    ("initial", "*"): (-1e6, 1e6, "m, m/s or m/s^2", "a state of a car on a road"),
    ("vehicle", "tau_prev"): (1e-3, 100.0, "s", "a driveline lag; 1/tau is a pole of the model"),
    ("vehicle", "tau"): (1e-3, 100.0, "s", "a driveline lag; 1/tau is a pole of the model"),
    ("vehicle", "L"): (0.0, 100.0, "m", "a vehicle length"),
    ("vehicle", "r_tau"): (1e-3, 1e3, "", "a ratio of time constants"),
    ("vehicle", "r_tau_bounds"): (1e-3, 1e3, "", "bounds of a ratio of time constants"),
    ("controller", "h_ref"): (1e-3, 100.0, "s", "a time headway"),
    ("controller", "r"): (0.0, 1e3, "m", "a standstill distance"),
    ("controller", "kp"): (1e-6, 1e3, "1/s^2", "a spacing-controller gain; larger ones overflow the loop"),
    ("controller", "kd"): (1e-6, 1e3, "1/s", "a spacing-controller gain; larger ones overflow the loop"),
    ("observer", "a_fil"): (-1e6, -1e-9, "1/s", "a filter pole"),
    ("observer", "A_nu"): (-1e6, -1e-9, "1/s", "a filter pole"),
    ("observer", "A22s"): (-1e6, -1e-9, "1/s", "an observer gain"),
    ("observer", "rho"): (1e-9, 1e6, "", "a sliding gain"),
    ("bounds", "*"): (0.0, 1e6, "", "a bound on an attack, a disturbance or noise"),
    ("simulation", "dt"): (MIN_DT, MAX_DT, "s", "the SMO needs a small step; below 1 us a second is a "
                                                "million samples"),
    ("simulation", "t_end"): (1e-6, 1e6, "s", "a simulated horizon"),
    ("simulation", "boundary_layer"): (0.0, 1e3, "", "the width of sat(e/epsilon)"),
}

#: largest |pole| dt of a real pole that the fixed-step methods integrate stably (the real-axis end
#: of the stability region: 2 for explicit Euler, 2.785 for classical RK4)
STABLE_STEP = {"euler": 2.0, "rk4": 2.785}


def default_params_path() -> Path:
    """The Table 1 file shipped inside the package."""
    return Path(str(resources.files("platoon_smo.designer") / "data" / "table1.toml"))


def _where(table: str, key: str) -> str:
    return f"[{table}].{key}" if table else key


def _number(where: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{where} must be a number; got {value!r}")
    if not math.isfinite(value):
        raise ParameterError(f"{where} must be finite; got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Params:
    """Table 1 of the paper plus the bounds it leaves implicit.  Vectors are per channel of y~."""

    model: str  #: a built-in model (designer.model.MODELS) or a model file, made absolute when loaded (*.toml)
    initial: dict = field(repr=False)
    tau_prev: float
    tau: float
    L: float
    r_tau: float
    r_tau_bounds: tuple[float, float]
    h_ref: float
    r: float
    kp: float
    kd: float
    a_fil: tuple[float, ...]
    A_nu: tuple[float, ...]
    A22s: tuple[float, ...]
    rho: tuple[float, ...]
    Delta_u_bar: float
    Delta_y_bar: tuple[float, ...]
    eta_tilde_bar: float
    zeta_bar: tuple[float, ...]
    dt: float
    t_end: float
    seed: int
    method: str
    boundary_layer: float
    sensors: tuple[str, ...] | None = None  #: optional subset/order of the model's outputs
    source: str = "table1.toml"

    def __post_init__(self):
        def positive(key, table, v):
            if not v > 0:
                raise ParameterError(f"{_where(table, key)} must be > 0; got {v!r}")

        for key, table in (("tau_prev", "vehicle"), ("tau", "vehicle"), ("r_tau", "vehicle"),
                           ("h_ref", "controller"), ("kp", "controller"), ("kd", "controller")):
            positive(key, table, getattr(self, key))
        if self.L < 0:
            raise ParameterError(f"[vehicle].L must be >= 0; got {self.L!r}")
        lo, hi = self.r_tau_bounds
        if not 0 < lo < hi:
            raise ParameterError(
                f"[vehicle].r_tau_bounds must be [lo, hi] with 0 < lo < hi; got {[lo, hi]!r}")
        if not lo <= self.r_tau <= hi:
            raise ParameterError(
                f"[vehicle].r_tau_bounds {[lo, hi]!r} must bracket [vehicle].r_tau = {self.r_tau!r}")
        for key in ("a_fil", "A_nu", "A22s"):
            for j, v in enumerate(getattr(self, key)):
                if not v < 0:
                    raise ParameterError(
                        f"[observer].{key}[{j}] must be < 0 (the diagonal gain must be negative "
                        f"definite); got {v!r}")
        for j, v in enumerate(self.rho):
            if not v > 0:
                raise ParameterError(f"[observer].rho[{j}] must be > 0; got {v!r}")
        for key in ("Delta_y_bar", "zeta_bar"):
            for j, v in enumerate(getattr(self, key)):
                if v < 0:
                    raise ParameterError(f"[bounds].{key}[{j}] must be >= 0; got {v!r}")
        for key in ("Delta_u_bar", "eta_tilde_bar"):
            if getattr(self, key) < 0:
                raise ParameterError(f"[bounds].{key} must be >= 0; got {getattr(self, key)!r}")
        if not 0 < self.dt <= 0.1:
            raise ParameterError(f"[simulation].dt must be in (0, 0.1] s; got {self.dt!r}")
        if not self.t_end > self.dt:
            raise ParameterError(f"[simulation].t_end must be > dt = {self.dt!r}; got {self.t_end!r}")
        if self.seed < 0:
            raise ParameterError(f"[simulation].seed must be >= 0; got {self.seed!r}")
        if self.method not in ("euler", "rk4"):
            raise ParameterError(f"[simulation].method must be 'euler' or 'rk4'; got {self.method!r}")
        if self.boundary_layer < 0:
            raise ParameterError(f"[simulation].boundary_layer must be >= 0 (0 = sign); got {self.boundary_layer!r}")
        object.__setattr__(self, "initial", MappingProxyType(dict(self.initial)))
        lengths = {k: len(getattr(self, k)) for k in ("a_fil", "A_nu", "A22s", "rho", "Delta_y_bar", "zeta_bar")}
        if len(set(lengths.values())) != 1:
            raise ParameterError(f"per-channel vectors must all have the same length p; got lengths {lengths}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed >= MAX_SEED:
            raise ParameterError(f"[simulation].seed must be an integer in [0, 2**63); got {self.seed!r}")
        self._check_ranges()
        self._check_step()

    def _check_ranges(self) -> None:
        """Every number within :data:`RANGES` (the message names the key, the value, the range and why)."""
        for table, keys in SCHEMA.items():
            for key in keys:
                rng = RANGES.get((table, key)) or RANGES.get((table, "*"))
                if rng is None:
                    continue
                lo, hi, unit, why = rng
                v = self.initial[key] if table == "initial" else getattr(self, key)
                for j, x in (enumerate(v) if isinstance(v, tuple) else [(None, v)]):
                    if not lo <= x <= hi:
                        where = _where(table, key) + ("" if j is None else f"[{j}]")
                        raise ParameterError(f"{where} must be in [{lo:g}, {hi:g}]{' ' + unit if unit else ''} "
                                             f"({why}); got {x!r}")

    def _check_step(self) -> None:
        """dt small enough for the fixed-step method to integrate every real pole stably (:data:`STABLE_STEP`)."""
        limit = STABLE_STEP[self.method]
        poles = [("[vehicle].tau_prev", 1.0 / self.tau_prev), ("[vehicle].tau", 1.0 / self.tau),
                 ("[vehicle].tau_prev * r_tau", 1.0 / (self.tau_prev * self.r_tau))]
        poles += [(f"[observer].{k}[{j}]", abs(x)) for k in ("a_fil", "A_nu", "A22s")
                  for j, x in enumerate(getattr(self, k))]
        where, pole = max(poles, key=lambda wp: wp[1])
        if pole * self.dt > limit:
            raise ParameterError(f"[simulation].dt = {self.dt!r} s is too large for the pole {pole:.4g} 1/s of "
                                 f"{where}: {self.method} is unstable for |pole| dt > {limit} "
                                 f"(here {pole * self.dt:.3g}); use dt <= {limit / pole:.3g} s")

    @property
    def p(self) -> int:
        """Number of measured channels (length of y~)."""
        return len(self.rho)

    @property
    def tau_hat(self) -> float:
        """tau_hat_{i-1} = r_tau * tau_{i-1} (ass:sys_uncertainty)."""
        return self.r_tau * self.tau_prev

    def exact(self, key: str):
        """The value of ``key`` as an exact sympy Rational (decimal text, not binary float)."""
        v = getattr(self, key)
        if isinstance(v, tuple):
            return tuple(sp.Rational(repr(x)) for x in v)
        return sp.Rational(repr(v))


def params_sha256(params: Params) -> str:
    """The hex SHA-256 of the parameter values, canonical: sorted keys, floats by repr, no comments or source name.

    Two files that differ only in comments, layout or name hash the same; a different value, sensor set or
    model does not.  Output JSONs and design.json record it.
    """
    import dataclasses
    import hashlib
    import json

    from .model_file import is_model_file, model_file_sha256

    doc = {f.name: getattr(params, f.name) for f in dataclasses.fields(params) if f.name != "source"}
    doc["initial"] = dict(doc["initial"])
    if is_model_file(params.model):  # the model file's content, not where it lies
        doc["model"] = "file sha256 " + model_file_sha256(params.model)
    text = json.dumps(doc, sort_keys=True, default=list, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _parse(raw: dict, source: str) -> Params:
    flat: dict = {}
    known_tables = set(SCHEMA) - {""}
    top = set(SCHEMA[""]) | set(OPTIONAL[""]) | known_tables
    for key in raw:
        if key not in top:
            raise ParameterError(f"unknown key {key!r} at top level; expected one of {sorted(top)}")
    if "sensors" in raw:
        v = raw["sensors"]
        if (not isinstance(v, list) or not v or not all(isinstance(x, str) for x in v)
                or len(set(v)) != len(v)):
            raise ParameterError(f"sensors must be a non-empty list of distinct output names; got {v!r}")
        flat["sensors"] = tuple(v)
    for table, keys in SCHEMA.items():
        if table == "":
            section = raw
        else:
            if table not in raw:
                raise ParameterError(f"missing table [{table}]; expected keys {sorted(keys)}")
            section = raw[table]
            if not isinstance(section, dict):
                raise ParameterError(f"[{table}] must be a table; got {section!r}")
            for key in section:
                if key not in keys:
                    raise ParameterError(f"unknown key {_where(table, key)}; expected one of {sorted(keys)}")
        for key, kind in keys.items():
            where = _where(table, key)
            if key not in section:
                raise ParameterError(f"missing key {where} ({kind})")
            v = section[key]
            if kind == "str":
                if not isinstance(v, str):
                    raise ParameterError(f"{where} must be a string; got {v!r}")
            elif kind == "int":
                if isinstance(v, bool) or not isinstance(v, int):
                    raise ParameterError(f"{where} must be an integer; got {v!r}")
            elif kind == "float":
                v = _number(where, v)
            else:
                if not isinstance(v, list) or not v:
                    raise ParameterError(f"{where} must be a non-empty list of numbers; got {v!r}")
                v = tuple(_number(f"{where}[{j}]", x) for j, x in enumerate(v))
                if kind == "pair" and len(v) != 2:
                    raise ParameterError(f"{where} must be [lo, hi]; got {list(v)!r}")
            if table == "initial":
                flat.setdefault("initial", {})[key] = v
            else:
                flat[key] = v
    return Params(source=source, **flat)


def load_params(path: str | Path | None = None) -> Params:
    """Load and validate a parameter file; ``None`` loads Table 1 shipped with the package.

    Raises
    ------
    ParameterError
        If the file is unreadable, not a regular file, larger than 1 MiB
        (:data:`~platoon_smo.common.limits.MAX_PARAMS_BYTES`), not TOML, or any key is missing,
        unknown or out of range (:data:`RANGES`).
    """
    p = default_params_path() if path is None else Path(path)
    data = read_input_file(p, "parameter file")  # a regular file of at most 1 MiB, read without blocking
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ParameterError(f"cannot read parameter file {str(p)!r}: {exc}") from exc
    raw = parse_toml(text, f"parameter file {str(p)!r}")  # nesting bounded: never a RecursionError
    try:
        params = _parse(raw, p.name)
        params = _with_model_file(params, p)
        _check_model(params)
        return params
    except ParameterError as exc:
        raise ParameterError(f"{p.name}: {exc}") from None


#: a model file that replaces every parameter file's ``model`` (``--model FILE``; set by the CLI, see
#: :func:`set_model_override`)
_MODEL_OVERRIDE: list = [None]


def set_model_override(path) -> None:
    """``--model FILE``: every later :func:`load_params` of this process uses that model file (None: no override)."""
    _MODEL_OVERRIDE[0] = None if path is None else str(Path(path).resolve())


def model_override() -> str | None:
    """The --model FILE in force (:func:`set_model_override`), or None; a worker process sets it again."""
    return _MODEL_OVERRIDE[0]


def _with_model_file(params: Params, where: Path) -> Params:
    """Resolve ``model = "file.toml"`` relative to the parameter file (or apply --model FILE)."""
    import dataclasses

    from .model_file import is_model_file

    if _MODEL_OVERRIDE[0] is not None:
        return dataclasses.replace(params, model=_MODEL_OVERRIDE[0])
    if is_model_file(params.model):  # ``model`` becomes the file's absolute path (no new field: Params' keys stay)
        path = Path(params.model)
        path = path if path.is_absolute() else (where.resolve().parent / path)
        return dataclasses.replace(params, model=str(path.resolve()))
    return params


def _check_model(params: Params) -> None:
    """``model`` names a model, ``sensors`` are distinct outputs of it, and the per-channel vectors have its p."""
    from platoon_smo.common.errors import ModelError

    from .model import model_for

    try:
        model = model_for(params)
    except ModelError as exc:
        key = "sensors" if params.sensors is not None and str(exc).startswith("sensors") else "model"
        raise ParameterError(f"{key}: {exc}") from None
    if model.p != params.p:
        raise ParameterError(f"model {model.name!r} measures p = {model.p} outputs {list(model.outputs)} but the "
                             f"per-channel vectors of [observer] and [bounds] have length {params.p}; give one entry "
                             "per output, in the order of 'sensors'")
