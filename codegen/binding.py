"""ctypes binding of a built deploy bundle: :class:`Observer` with ``init``, ``step`` and ``run``.

``run`` loops in C (``smo_run``, the raw step) and ``run_update`` (``smo_run_update``, the step with the
fault policy): one Python call for a whole recording.  Each Observer owns its own ``smo_state`` buffer,
so several observers of the same library run independently (the C code has no global mutable state).
The symbols carry the bundle's prefix (``design.json`` next to the library, default ``smo_``).
Symbols follow :mod:`platoon_smo.codegen.observer` (nu, nu_fil, rho,
thresholds of `thm:threshold`, estimate of `thm:attack_est`).

A bundle of ``codegen --residuals on`` (``SMO_RESIDUALS 1``) has a longer ``smo_output`` and ``smo_state``: the
binding reads its residuals' dimensions from ``smo_residual_design.h`` next to the library (cross-checked with
``design.json``), mirrors the extra fields, and returns ``residual`` and ``residual_threshold`` (R per sample) and
``residual_armed`` (:data:`RESIDUAL_FIELDS`); ``alarm_mask`` bit ``RESIDUAL_SHIFT + r`` is residual r.  Every
mirror is checked against the library's ``smo_sizeof_*`` at load: a mismatch raises :class:`BuildFailed`.
"""

from __future__ import annotations

import ctypes as C
import re
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from platoon_smo.common.errors import ParameterError, SignalError

__all__ = ["Observer", "build_library", "BuildFailed", "ERROR_CODES", "OUTPUT_FIELDS", "PHASES", "EVENTS",
           "CONFIG_FIELDS", "LayoutMismatch", "RESIDUAL_FIELDS", "RESIDUAL_SHIFT", "ResidualLayout", "residual_layout",
           "run_update_fields"]

#: error codes of smo_api.h
ERROR_CODES = {0: "SMO_OK", -1: "SMO_ERR_NULL", -2: "SMO_ERR_NONFINITE", -3: "SMO_ERR_CONFIG",
               -4: "SMO_ERR_WORK", -5: "SMO_ERR_NUMERIC", -6: "SMO_ERR_GENERATED", -7: "SMO_ERR_ARG",
               -8: "SMO_ERR_IMPLAUSIBLE", -9: "SMO_ERR_CHECKPOINT"}

#: fields of smo_output, in order
OUTPUT_FIELDS = ("t", "y", "e_y", "nu", "nu_fil", "threshold", "threshold_lo", "estimate", "xhat", "k",
                 "alarm", "alarm_mask", "alarm_raw", "alarm_mask_raw", "phase", "events")
_SCALAR_FIELDS = ("t", "k", "alarm", "alarm_mask", "alarm_raw", "alarm_mask_raw", "phase", "events",
                  "residual_armed")
#: fields a residual bundle's smo_output adds (returned by step/update/run/run_update; residual_pad is not)
RESIDUAL_FIELDS = ("residual_armed", "residual", "residual_threshold")
#: bit of residual 0 in alarm_mask (SMO_ALARM_RES_SHIFT of smo_residual.h)
RESIDUAL_SHIFT = 16

#: SMO_PHASE_* of smo_api.h
PHASES = {"normal": 0, "coast": 1, "reach": 2, "window": 3, "hold": 4, "pending": 5}
#: SMO_EVENT_* bits of smo_api.h
EVENTS = {"unusable": 1, "nonfinite": 2, "implausible": 4, "trust_point": 8, "correction": 16, "rearmed": 32,
          "numeric": 64, "stuck": 128, "bridged": 256}
#: fields of smo_config (dict keys of Observer.default_config)
CONFIG_FIELDS = ("rho", "ratio", "t_bar", "epsilon", "t_transient", "u_lo", "u_hi", "y_lo", "y_hi",
                 "threshold_mode", "n_window", "n_hold", "n_short", "n_reach", "n_stuck", "n_bridge", "n_age")
_VEC = {"rho": "p", "ratio": "p", "t_bar": "p", "u_lo": "nu", "u_hi": "nu", "y_lo": "p", "y_hi": "p"}
_INT = ("n_window", "n_hold", "n_short", "n_reach", "n_stuck", "n_bridge", "n_age")

_MODES = {"printed": 0, "once": 1}


class BuildFailed(RuntimeError):
    """``make`` failed on a bundle; the message carries its output."""


class LayoutMismatch(BuildFailed):
    """The library's structs differ from the binding's mirrors (or the bundle's headers disagree): one line."""


def build_library(bundle_dir: str | Path, target: str = "libsmo.so") -> Path:
    """Run ``make <target>`` in the bundle (incremental) and return the path of the target."""
    d = Path(bundle_dir)
    if not (d / "Makefile").is_file():
        raise ParameterError(f"{str(d)!r} is not a codegen bundle (no Makefile); run `platoon-smo codegen` first")
    proc = subprocess.run(["make", "-s", "-C", str(d), target], capture_output=True, text=True)
    if proc.returncode != 0:
        raise BuildFailed(f"make {target} in {d} failed ({proc.returncode}):\n{proc.stdout}{proc.stderr}")
    return d / target


def _res_struct(P: int, res: ResidualLayout):
    """smo_residual_state of smo_residual.h for these dimensions."""
    dbl, i32, i64 = C.c_double, C.c_int32, C.c_int64

    class ResidualState(C.Structure):
        _fields_ = [("n_in_block", i64), ("n_valid", i64), ("head", i64), ("n_mem", i64), ("mem_head", i64),
                    ("age_max", i64), ("y_age", i64 * P), ("y_age_max", i64 * P), ("y_seen", i32), ("y_pad", i32),
                    ("y_last", dbl * P), ("agesum", dbl * P), ("yabs", dbl * P), ("u1min", dbl), ("u1max", dbl),
                    ("ysum", dbl * P), ("bx", dbl * res.nx), ("by", dbl * P), ("umin", dbl), ("umax", dbl),
                    ("ring", dbl * (P + res.nx + 1 + P) * res.nmax), ("mem", dbl * (4 + 2 * P) * res.nmem),
                    ("r", dbl * res.n), ("thr", dbl * res.n), ("mask", i32), ("armed", i32)]

    return ResidualState


def _structs(dims, npre: int = 1, exp_rows: int = 0, res: ResidualLayout | None = None):
    """(Config, Output, State) mirrors of smo_api.h; ``res``: the residual hook's fields (SMO_RESIDUALS 1)."""
    P, H, NX, NXT, ND, NS, NEV, NPAR, NU, _version = dims
    dbl, i32, i64, u32 = C.c_double, C.c_int, C.c_int64, C.c_uint32
    res_state = [("res", _res_struct(P, res))] if res is not None else []
    res_out = ([("residual_armed", i32), ("residual_pad", i32), ("residual", dbl * res.n),
                ("residual_threshold", dbl * res.n)] if res is not None else [])

    class Config(C.Structure):
        _fields_ = [("rho", dbl * P), ("ratio", dbl * P), ("t_bar", dbl * P), ("epsilon", dbl),
                    ("t_transient", dbl), ("u_lo", dbl * NU), ("u_hi", dbl * NU), ("y_lo", dbl * P),
                    ("y_hi", dbl * P), ("threshold_mode", i32), ("n_window", i32), ("n_hold", i32),
                    ("n_short", i32), ("n_reach", i32), ("n_stuck", i32), ("n_bridge", i32),
                    ("n_age", i32)]

    class State(C.Structure):
        _fields_ = [("magic", u32), ("version", u32), ("design_id", u32), ("checksum", u32), ("k", i64),
                    ("k_trust", i64), ("k_phase_end", i64), ("gap", i64), ("n_acc", i64), ("phase", C.c_int32),
                    ("gap_soft", C.c_int32), ("cfg", Config), ("par", dbl * NPAR), ("pre", dbl * max(npre, 1)),
                    ("exp_tab", dbl * (2 * P) * exp_rows), ("s", dbl * NS),
                    ("ev", dbl * NEV), ("acc", dbl * P), ("u_last", dbl * NU), ("y_prev", dbl * P),
                    ("n_same", i64 * P), ("u_prev_ref", dbl), ("u_age", i64), ("u_lost", i64)] + res_state

    class Output(C.Structure):
        _fields_ = [("t", dbl), ("y", dbl * P), ("e_y", dbl * P), ("nu", dbl * P), ("nu_fil", dbl * P),
                    ("threshold", dbl * P), ("threshold_lo", dbl * P), ("estimate", dbl * ND),
                    ("xhat", dbl * NX), ("k", i64), ("alarm", i32), ("alarm_mask", i32), ("alarm_raw", i32),
                    ("alarm_mask_raw", i32), ("phase", i32), ("events", i32)] + res_out

    return Config, Output, State


def _design_json(lib_path: Path) -> dict:
    """design.json next to the library ({} if absent or unreadable)."""

    from platoon_smo.common.limits import MAX_DESIGN_BYTES
    from platoon_smo.common.validate import read_json_file

    f = lib_path.parent / "design.json"
    if f.is_file():
        try:
            d = read_json_file(f, "design file", limit=MAX_DESIGN_BYTES)  # regular, bounded, not too deep
            return d if isinstance(d, dict) else {}
        except (OSError, ValueError):
            return {}
    return {}


def _prefix_of(lib_path: Path) -> str:
    """The bundle's symbol prefix from design.json next to the library (default ``smo_``)."""
    return str(_design_json(lib_path).get("prefix", "smo_"))


@dataclass(frozen=True)
class ResidualLayout:
    """The residual hook of a bundle (smo_residual_design.h): names in bit order and the state's dimensions."""

    names: tuple[str, ...]  #: SMO_RES_NAMES: residual r alarms on alarm_mask bit RESIDUAL_SHIFT + r
    nx: int  #: SMO_RES_NX
    nmax: int  #: SMO_RES_NMAX (ring length)
    nmem: int  #: SMO_RES_NMEM (u_{i-1} range memory)
    source: str  #: the header it was read from

    @property
    def n(self) -> int:
        """SMO_RES_N."""
        return len(self.names)


_DEFINE = re.compile(r"^[ \t]*#[ \t]*define[ \t]+(\w+)[ \t]+(.*?)[ \t]*(?:/\*.*)?$", re.M)


def _defines(f: Path) -> dict[str, str]:
    """The object-like #define NAME VALUE lines of a header (comments after the value dropped)."""
    from platoon_smo.common.limits import MAX_DESIGN_BYTES
    from platoon_smo.common.validate import check_input_file

    check_input_file(f, "bundle header", MAX_DESIGN_BYTES)
    return {m.group(1): m.group(2) for m in _DEFINE.finditer(f.read_text(encoding="utf-8", errors="replace"))}


def _check_shift(h: Path) -> None:
    """smo_residual.h puts residual 0 on alarm_mask bit RESIDUAL_SHIFT, as the mirror reads it (a size check
    cannot see a moved bit)."""
    shift = _defines(h).get("SMO_ALARM_RES_SHIFT") if h.is_file() else None
    if shift is None or shift.strip() != str(RESIDUAL_SHIFT):
        raise LayoutMismatch(f"{str(h)!r}: expected '#define SMO_ALARM_RES_SHIFT {RESIDUAL_SHIFT}' (the bit of residual 0 "
                             f"in alarm_mask, as the binding reads it); got {shift!r}")


def residual_layout(lib_path: str | Path) -> ResidualLayout | None:
    """The residual hook of the bundle next to ``lib_path``, or None for a bundle without residuals.

    Read from smo_design.h (``SMO_RESIDUALS``) and smo_residual_design.h, the headers the library was compiled
    from; without smo_design.h, design.json's ``residuals`` says whether there are any.  The names are checked
    against design.json's ``residuals.residuals[].name`` when it records them.

    Raises
    ------
    LayoutMismatch
        A residual bundle whose smo_residual_design.h is missing or incomplete, or whose names disagree with
        design.json's.
    """
    d = Path(lib_path).parent
    doc = _design_json(Path(lib_path)).get("residuals")
    design_h, res_h = d / "smo_design.h", d / "smo_residual_design.h"
    if design_h.is_file():
        on = _defines(design_h).get("SMO_RESIDUALS", "0").strip() not in ("0", "")
    else:
        on = bool(doc)
    if not on:
        return None
    if not res_h.is_file():
        raise LayoutMismatch(f"{str(d)!r} is a residual bundle (SMO_RESIDUALS 1 / design.json 'residuals') but has no "
                          "smo_residual_design.h: the binding reads the residuals' dimensions from it; expected the "
                          "whole bundle directory of 'platoon-smo codegen --residuals on'")
    defs = _defines(res_h)
    try:
        n, nx, nmax, nmem = (int(defs[k]) for k in ("SMO_RES_N", "SMO_RES_NX", "SMO_RES_NMAX", "SMO_RES_NMEM"))
        names = tuple(re.findall(r'"([^"]*)"', defs["SMO_RES_NAMES"]))
    except (KeyError, ValueError) as exc:
        raise LayoutMismatch(f"{str(res_h)!r}: expected integer SMO_RES_N, SMO_RES_NX, SMO_RES_NMAX, SMO_RES_NMEM and "
                          f"SMO_RES_NAMES {{\"name\", ...}}; {exc!r} is missing or not an integer") from None
    if len(names) != n or n < 1 or min(nx, nmax, nmem) < 0:
        raise LayoutMismatch(f"{str(res_h)!r}: SMO_RES_N = {n} but SMO_RES_NAMES has {len(names)} names {list(names)} "
                          f"(SMO_RES_NX = {nx}, SMO_RES_NMAX = {nmax}, SMO_RES_NMEM = {nmem}); expected N >= 1 names")
    _check_shift(d / "smo_residual.h")
    recorded = doc.get("residuals") if isinstance(doc, dict) else None
    if isinstance(recorded, list):
        rec = tuple(str(r.get("name")) if isinstance(r, dict) else repr(r) for r in recorded)
        if rec != names:
            raise LayoutMismatch(f"{str(d)!r}: smo_residual_design.h names the residuals {list(names)} but design.json "
                              f"records {list(rec)}; expected the same residuals in the same order (a mixed bundle?)")
    return ResidualLayout(names, nx, nmax, nmem, str(res_h))


#: rows of smo_state.exp_tab when design.json does not say (codegen.bundle.EXP_ROWS; state version >= 4)
_EXP_ROWS = 32


def _npre_of(lib_path: Path, lib, dims, res: ResidualLayout | None = None) -> tuple[int, int]:
    """Length of smo_state.pre and rows of smo_state.exp_tab: design.json's dims.npre and dims.exp_rows, else
    the default rows (none before state version 4) and what the state's size leaves for pre."""
    d = _design_json(lib_path).get("dims", {})
    npre, rows = d.get("npre"), d.get("exp_rows")
    if not (isinstance(rows, int) and rows >= 0):
        rows = _EXP_ROWS if dims[9] >= 4 else 0
    if isinstance(npre, int) and npre >= 0:
        return npre, rows
    base = C.sizeof(_structs(dims, 1, rows, res)[2]) - C.sizeof(C.c_double)
    return max((int(lib.smo_sizeof_state()) - base) // C.sizeof(C.c_double), 1), rows


class _Lib:
    """The bundle's functions under their short names (``smo_step`` -> ``<prefix>step``)."""

    def __init__(self, lib: C.CDLL, prefix: str):
        self._lib, self._prefix = lib, prefix

    def __getattr__(self, name: str):
        if not name.startswith("smo_"):
            raise AttributeError(name)
        f = getattr(self._lib, self._prefix + name[len("smo_"):])
        setattr(self, name, f)
        return f


def _vec(x, n: int, name: str) -> np.ndarray:
    a = np.ascontiguousarray(np.asarray(x, dtype=float).reshape(-1))
    if a.shape != (n,):
        raise SignalError(f"{name} must have {n} elements; got shape {np.shape(x)}")
    return a


def _ptr(a: np.ndarray):
    return a.ctypes.data_as(C.POINTER(C.c_double))


class Observer:
    """One observer instance over a built bundle library.

    Parameters
    ----------
    library : path of ``libsmo.so``, or of a bundle directory (built with make if needed)

    Examples
    --------
    >>> obs = Observer("reports/smo_bundle")            # doctest: +SKIP
    >>> obs.init(y_meas=y0)                              # doctest: +SKIP
    >>> out = obs.run(U, Y)                              # doctest: +SKIP
    >>> out["alarm"].any()                               # doctest: +SKIP
    """

    def __init__(self, library: str | Path, prefix: str | None = None):
        path = Path(library)
        if path.is_dir():
            path = build_library(path)
        self.path = path.resolve()
        self.prefix = _prefix_of(self.path) if prefix is None else prefix
        from platoon_smo.common.limits import MAX_LIBRARY_BYTES
        from platoon_smo.common.validate import check_input_file

        check_input_file(self.path, "bundle library", MAX_LIBRARY_BYTES)  # dlopen of a FIFO would block
        self.cdll = C.CDLL(str(self.path))
        self.lib = lib = _Lib(self.cdll, self.prefix)
        dims = (C.c_int * 10)()
        lib.smo_dims(dims)
        self.dims = tuple(int(v) for v in dims)
        self.p, self.h, self.nx, self.nxt, self.ndelta, self.ns, self.nev, self.npar, self.nu, self.version = self.dims
        for fn in ("smo_sizeof_state", "smo_sizeof_config", "smo_sizeof_output"):
            getattr(lib, fn).restype = C.c_size_t
        #: the residual hook (codegen --residuals on), None without; residual_names in alarm_mask bit order
        self.residuals = residual_layout(self.path)
        self.residual_names = self.residuals.names if self.residuals is not None else ()
        self.output_fields = OUTPUT_FIELDS + (RESIDUAL_FIELDS if self.residuals is not None else ())
        self.npre, self.exp_rows = _npre_of(self.path, lib, self.dims, self.residuals)
        self.Config, self.Output, self.State = _structs(self.dims, self.npre, self.exp_rows, self.residuals)
        self._check_layout()
        lib.smo_sample_time.restype = C.c_double
        lib.smo_strerror.restype = C.c_char_p
        lib.smo_strerror.argtypes = [C.c_int]
        self.dt = float(lib.smo_sample_time())
        self._state = C.create_string_buffer(int(lib.smo_sizeof_state()))
        self._initialised = False
        dp = C.POINTER(C.c_double)
        lib.smo_init.argtypes = [C.c_void_p, C.POINTER(self.Config), dp, dp]
        lib.smo_init_from_measurement.argtypes = [C.c_void_p, C.POINTER(self.Config), dp]
        lib.smo_step.argtypes = [C.c_void_p, dp, dp, C.POINTER(self.Output)]
        lib.smo_update.argtypes = [C.c_void_p, dp, dp, C.POINTER(self.Output)]
        lib.smo_resync.argtypes = [C.c_void_p, dp]
        lib.smo_request_resync.argtypes = [C.c_void_p]
        lib.smo_run.argtypes = [C.c_void_p, C.c_long, dp, dp, C.POINTER(self.Output), C.POINTER(C.c_long)]
        lib.smo_run_update.argtypes = [C.c_void_p, C.c_long, dp, dp, C.POINTER(self.Output), C.POINTER(C.c_long)]
        lib.smo_get_internal.argtypes = [C.c_void_p, dp, dp]
        lib.smo_set_internal.argtypes = [C.c_void_p, dp, dp]
        lib.smo_save.argtypes = [C.c_void_p, C.c_void_p]
        lib.smo_restore.argtypes = [C.c_void_p, C.c_void_p]
        lib.smo_check_state.argtypes = [C.c_void_p]
        lib.smo_check_config.argtypes = [C.POINTER(self.Config)]
        lib.smo_default_config.argtypes = [C.POINTER(self.Config)]

    def _check_layout(self) -> None:
        """The library's struct sizes against the mirrors: BuildFailed on any difference."""
        lib = self.lib
        sizes = {"config": (lib.smo_sizeof_config(), C.sizeof(self.Config)),
                 "output": (lib.smo_sizeof_output(), C.sizeof(self.Output)),
                 "state": (lib.smo_sizeof_state(), C.sizeof(self.State))}
        if all(c == m for c, m in sizes.values()):
            return
        res = (f"{self.residuals.n} residuals {list(self.residuals.names)} (from {self.residuals.source})"
               if self.residuals is not None else "no residuals (no SMO_RESIDUALS 1 in smo_design.h next to it)")
        raise LayoutMismatch(f"struct layout mismatch between {self.path} and the binding: "
                          + ", ".join(f"{k} {c} vs {m}" for k, (c, m) in sizes.items())
                          + f" bytes (the library's sizeof vs the mirror's); the mirror has {res}: expected the "
                          "library built from the headers next to it (rebuild it with make)")

    # -- configuration --------------------------------------------------------------------------
    def default_config(self) -> dict:
        """The configuration compiled into the bundle (smo_default_config)."""
        cfg = self.Config()
        self.lib.smo_default_config(C.byref(cfg))
        return self._cfg_dict(cfg)

    def _cfg_dict(self, cfg) -> dict:
        mode = {v: k for k, v in _MODES.items()}[cfg.threshold_mode]
        d = {k: np.array(getattr(cfg, k)[:]) for k in _VEC}
        d.update({"epsilon": cfg.epsilon, "t_transient": cfg.t_transient, "threshold_mode": mode})
        d.update({k: int(getattr(cfg, k)) for k in _INT})
        return {k: d[k] for k in CONFIG_FIELDS}

    def _cfg_struct(self, overrides: dict):
        d = self.default_config()
        unknown = set(overrides) - set(d)
        if unknown:
            raise ParameterError(f"unknown configuration keys {sorted(unknown)}; expected some of {sorted(d)}")
        d.update({k: v for k, v in overrides.items() if v is not None})
        cfg = self.Config()
        for key, dim in _VEC.items():
            n = self.p if dim == "p" else self.nu
            v = np.asarray(d[key], dtype=float).reshape(-1)
            if v.shape != (n,):
                raise ParameterError(f"config {key} must have {n} elements; got {v.tolist()}")
            getattr(cfg, key)[:] = v.tolist()
        cfg.epsilon = float(d["epsilon"])
        cfg.t_transient = float(d["t_transient"])
        for key in _INT:
            v = d[key]
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise ParameterError(f"config {key} must be an integer number of samples; got {v!r}")
            cfg.__setattr__(key, int(v))
        if d["threshold_mode"] not in _MODES:
            raise ParameterError(f"threshold_mode must be one of {sorted(_MODES)}; got {d['threshold_mode']!r}")
        cfg.threshold_mode = _MODES[d["threshold_mode"]]
        rc = self.lib.smo_check_config(C.byref(cfg))
        if rc != 0:
            raise ParameterError(f"configuration rejected by smo_check_config ({ERROR_CODES.get(rc, rc)}): "
                                 f"{ {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in d.items()} } "
                                 "(0 < rho <= SMO_RHO_MAX = 1e9 / (1 + 1e-9), ratio >= 1, t_bar >= 0, epsilon >= 0, "
                                 "t_transient >= 0, lo < hi, sample counts >= 0 expected)")
        return cfg

    def _check(self, rc: int, what: str):
        if rc != 0:
            msg = self.lib.smo_strerror(rc).decode()
            raise SignalError(f"{what}: {ERROR_CODES.get(rc, rc)} ({msg})")

    # -- API --------------------------------------------------------------------------------------
    def init(self, xtilde0=None, z0=None, y_meas=None, **config) -> None:
        """Start the observer: from ``xtilde0`` (and ``z0``) or from one measurement ``y_meas``.

        Keyword arguments override the default configuration (rho, ratio, t_bar, epsilon,
        t_transient, threshold_mode).
        """
        cfg = self._cfg_struct(config)
        if y_meas is not None:
            if xtilde0 is not None or z0 is not None:
                raise ParameterError("give either y_meas or xtilde0 (and z0), not both")
            y = _vec(y_meas, self.p, "y_meas")
            rc = self.lib.smo_init_from_measurement(self._state, C.byref(cfg), _ptr(y))
        else:
            if xtilde0 is None:
                raise ParameterError("init needs xtilde0 (and z0) or y_meas")
            xt = _vec(xtilde0, self.nxt, "xtilde0")
            z = _vec(np.zeros(self.h) if z0 is None else z0, self.h, "z0")
            rc = self.lib.smo_init(self._state, C.byref(cfg), _ptr(xt), _ptr(z) if self.h else None)
        self._check(rc, "smo_init")
        self._initialised = True

    def _need_init(self):
        if not self._initialised:
            raise SignalError("Observer.init must be called before step/run")

    def _out_dict(self, o) -> dict:
        return {f: (np.array(getattr(o, f)[:]) if f not in _SCALAR_FIELDS else getattr(o, f))
                for f in self.output_fields}

    def step(self, u_a, y_meas) -> dict:
        """One sample; returns the smo_output fields.  Non-finite input raises SignalError, state untouched."""
        self._need_init()
        u = _vec(u_a, self.nu, "u_a")
        y = _vec(y_meas, self.p, "y_meas")
        o = self.Output()
        self._check(self.lib.smo_step(self._state, _ptr(u), _ptr(y), C.byref(o)), "smo_step")
        return self._out_dict(o)

    def update(self, u_a, y_meas) -> dict:
        """One sample with the fault policy (``smo_update``): never rejects data; returns the smo_output fields."""
        self._need_init()
        u = np.ascontiguousarray(np.asarray(u_a, dtype=float).reshape(-1))
        y = np.ascontiguousarray(np.asarray(y_meas, dtype=float).reshape(-1))
        if u.shape != (self.nu,) or y.shape != (self.p,):
            raise SignalError(f"update needs u_a ({self.nu},) and y_meas ({self.p},); got {u.shape} and {y.shape}")
        o = self.Output()
        self._check(self.lib.smo_update(self._state, _ptr(u), _ptr(y), C.byref(o)), "smo_update")
        return self._out_dict(o)

    def resync(self, y_meas) -> None:
        """A trust point now (``smo_resync``): re-initialise from y_meas; SignalError if it is unusable."""
        self._need_init()
        y = _vec(y_meas, self.p, "y_meas")
        self._check(self.lib.smo_resync(self._state, _ptr(y)), "smo_resync")

    def request_resync(self) -> None:
        """Make the next usable sample of update/run_update a trust point (``smo_request_resync``)."""
        self._need_init()
        self._check(self.lib.smo_request_resync(self._state), "smo_request_resync")

    def save(self) -> bytes:
        """A validated, checksummed checkpoint of the state (``smo_save``)."""
        self._need_init()
        buf = C.create_string_buffer(C.sizeof(self.State))
        self._check(self.lib.smo_save(self._state, buf), "smo_save")
        return bytes(buf.raw)

    def restore(self, checkpoint: bytes) -> None:
        """Restore a checkpoint (``smo_restore``); SignalError (state untouched) if it is corrupt."""
        data = bytes(checkpoint)
        if len(data) != C.sizeof(self.State):
            raise SignalError(f"a checkpoint has {C.sizeof(self.State)} bytes; got {len(data)}")
        buf = C.create_string_buffer(data, len(data))
        self._check(self.lib.smo_restore(self._state, buf), "smo_restore")
        self._initialised = True

    def state(self):
        """A copy of the state as the ctypes struct (fields of smo_state)."""
        return self.State.from_buffer_copy(self._state.raw[:C.sizeof(self.State)])

    def step_code(self, u_a, y_meas) -> int:
        """Like :meth:`step` but returns the C return code and discards the outputs (for tests)."""
        self._need_init()
        u = np.ascontiguousarray(np.asarray(u_a, dtype=float).reshape(self.nu))
        y = np.ascontiguousarray(np.asarray(y_meas, dtype=float).reshape(self.p))
        return int(self.lib.smo_step(self._state, _ptr(u), _ptr(y), None))

    def run(self, U, Y) -> dict:
        """Loop smo_step over the rows of U (n, 2) and Y (n, p) in C; returns a dict of stacked arrays.

        Raises SignalError at the first sample the C code rejects, naming its index.
        """
        return self._run("smo_run", U, Y)

    def run_update(self, U, Y) -> dict:
        """Loop smo_update (the fault policy) over the rows of U (n, 2) and Y (n, p) in C (NaN allowed).

        A residual bundle's outputs add ``residual`` and ``residual_threshold`` (n, R; NaN while not armed) and
        ``residual_armed`` (n,): bit r says residual r's window is full (:attr:`residual_names` in bit order).
        """
        return self._run("smo_run_update", U, Y)

    def _run(self, fn: str, U, Y) -> dict:
        self._need_init()
        U = np.ascontiguousarray(np.asarray(U, dtype=float))
        Y = np.ascontiguousarray(np.asarray(Y, dtype=float))
        if U.ndim != 2 or U.shape[1] != self.nu or Y.ndim != 2 or Y.shape[1] != self.p or len(U) != len(Y):
            raise SignalError(f"run needs U (n, {self.nu}) and Y (n, {self.p}); got {U.shape} and {Y.shape}")
        n = len(U)
        out = (self.Output * n)()
        done = C.c_long(0)
        rc = getattr(self.lib, fn)(self._state, n, _ptr(U), _ptr(Y), out, C.byref(done))
        arr = np.frombuffer(out, dtype=np.dtype(self.Output), count=n) if n else None
        res = {f: (np.array(arr[f]) if n else np.zeros((0,))) for f in self.output_fields}
        if rc != 0:
            msg = self.lib.smo_strerror(rc).decode()
            raise SignalError(f"{fn} stopped at sample {done.value} of {n}: {ERROR_CODES.get(rc, rc)} ({msg})")
        return res

    def get_internal(self) -> tuple[np.ndarray, np.ndarray]:
        """(s, ev): the internal vectors (layout platoon_smo.codegen.observer.Layout)."""
        s, ev = np.zeros(self.ns), np.zeros(self.nev)
        self._check(self.lib.smo_get_internal(self._state, _ptr(s), _ptr(ev)), "smo_get_internal")
        return s, ev

    def set_internal(self, s, ev) -> None:
        """Overwrite the internal vectors (checkpoint restore, tests)."""
        self._need_init()
        s = _vec(s, self.ns, "s")
        ev = _vec(ev, self.nev, "ev")
        self._check(self.lib.smo_set_internal(self._state, _ptr(s), _ptr(ev)), "smo_set_internal")

    def state_bytes(self) -> bytes:
        """A copy of the raw smo_state (for the no-change-on-error test and checkpoints)."""
        return bytes(self._state.raw)

    def par(self) -> np.ndarray:
        """The packed parameter vector of the current configuration (as the generated code sees it)."""
        self._need_init()
        d = self._cfg_dict(self.state().cfg)
        return np.concatenate([d["rho"], d["ratio"], d["t_bar"],
                               [d["epsilon"], d["t_transient"], _MODES[d["threshold_mode"]]]])


def run_update_fields(observer: Observer, U, Y, chunk: int, kept) -> dict:
    """``observer.run_update`` over U, Y ``chunk`` rows at a time (the state carries over), keeping only the
    fields ``kept``: a long recording without every output field of every sample in memory at once."""
    parts: dict = {f: [] for f in kept}
    for a in range(0, len(U), max(int(chunk), 1)):
        o = observer.run_update(U[a:a + chunk], Y[a:a + chunk])
        for f in kept:
            parts[f].append(o[f])
        del o
    return {f: np.concatenate(v) for f, v in parts.items()}
