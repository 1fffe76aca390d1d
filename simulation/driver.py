"""The compiled closed loop: sim_driver.c linked with the generated observer bundle, called through ctypes.

:func:`build_driver` writes the codegen bundle (:func:`platoon_smo.codegen.bundle.write_bundle`) for the design, dt
and integration method, hashes its sources together with ``sim_driver.c`` and the compiler command,
and builds ``libsimloop.so`` with gcc into ``<build_root>/<hash>/`` unless it is already there (content
cache; the compiler's identity is part of the hash, and a cached library is loaded only after
:func:`platoon_smo.common.buildcache.load_verified` checked it against the sidecar written by the
build).  The default build root is ``build/simulation`` of the repository (gitignored) or
``$PLATOON_SMO_BUILD``; tests pass a temporary directory.  :meth:`CompiledLoop.run` runs all K samples
of all N cars in one C call (:mod:`.loop` documents the sample).

The C interface is ``sim_run(&inputs, observers, &buffers, &counters)``: three structs mirrored here by
:class:`SimInputs`, :class:`SimBuffers` and :class:`SimCounters`, checked against the library's layout table
(:func:`check_layout`) when it is loaded; its own error codes are :class:`SimStatus`.
"""

from __future__ import annotations

import ctypes
import enum
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from platoon_smo.common.buildcache import compiler_identity, load_verified, record
from platoon_smo.common.errors import ModelError, SignalError
from platoon_smo.common.temps import reap_stale, temp_prefix
from platoon_smo.designer.numeric import NumericDesign

from .loop import MEASUREMENTS, LoopInputs, LoopResult, observer_initial_state, observer_rows, recording_buffers
from .noise import loss_key, seed_key
from .plant import Platoon

__all__ = ["CompiledLoop", "PolicyTrace", "DETECTORS", "POLICY_STARTS", "SimStatus", "SimInputs", "SimBuffers",
           "SimCounters", "check_layout", "check_status", "build_driver", "compile_with_bundle", "default_build_root",
           "CFLAGS", "observer_initial_state"]

#: compiler flags of the driver library (no -ffast-math: the noise and the stealthy comparison need IEEE).
#: -fno-semantic-interposition (as the bundle's Makefile): calls inside a file to its own exported functions
#: (CasADi's casadi_sign, casadi_fmax, ...) are inlined instead of going through the PLT; nothing in the
#: library is meant to be interposed, and the results are bit-identical (bench_pipeline closed_loop)
#: -O3 -ffp-contract=off as the bundle's Makefile (faster, no result changed; no fused multiply-add on any compiler)
CFLAGS = ("-std=c99", "-O3", "-ffp-contract=off", "-fPIC", "-fno-semantic-interposition", "-shared", "-Wall",
          "-Wextra", "-Werror", "-Wno-unused-parameter")  # -Wno-unused-parameter: CasADi's generated file

_DRIVER_C = Path(__file__).with_name("sim_driver.c")


def default_build_root() -> Path:
    """$PLATOON_SMO_BUILD; else the repository's gitignored build/simulation when running from a checkout;
    else (an installed package, whose directory may not be writable) $XDG_CACHE_HOME/platoon-smo/simulation
    (default ~/.cache)."""
    env = os.environ.get("PLATOON_SMO_BUILD")
    if env:
        return Path(env)
    repo = Path(__file__).resolve().parents[1]
    if (repo / "pyproject.toml").is_file():
        return repo / "build" / "simulation"
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return cache / "platoon-smo" / "simulation"


@dataclass
class CompiledLoop:
    """A built driver library for one design, dt and method."""

    lib: ctypes.CDLL
    path: Path
    nd: NumericDesign
    dt: float
    method: str
    bundle_summary: dict

    @property
    def observer_config(self) -> dict:
        """The configuration the loop's observers run with: the bundle's default with the thresholds of an
        observer started at the true state (``ideal_config``, e1(0) = 0) and no plausibility limits."""
        d = self.bundle_summary["default_config"]
        ideal = self.bundle_summary.get("ideal_config", {})
        return {"rho": d["rho"], "ratio": ideal.get("ratio", d["ratio"]), "t_bar": ideal.get("t_bar", d["t_bar"]),
                "epsilon": d["epsilon"], "t_transient": d["t_transient"], "threshold_mode": d["threshold_mode"]}

    def run(self, platoon: Platoon, inputs: LoopInputs, detector: str = "legacy", start: str = "true",
            initial=None, t_transient: float | None = None, threshold_mode: str | None = None,
            epsilon: float | None = None) -> LoopResult:
        """All K samples of the closed loop in C, one ``sim_run`` call.  None keeps the detector's configuration.

        ``detector`` (:data:`DETECTORS`): "legacy", the raw ``smo_step`` with the thresholds of an observer
        started at the true state and no plausibility limits (what ``platoon-smo simulate`` runs,
        :attr:`observer_config`); "policy", the DEPLOYED detector: the bundle's fault policy (``smo_update``)
        with its default configuration (thresholds, plausibility limits, trust-point window and hold), as the
        fault matrix's ``policy`` mode (``fault_driver.c``).  Its result's ``policy`` is the
        :class:`PolicyTrace` (when it was armed; its ``alarm`` is 0 while not).

        ``start`` (:data:`POLICY_STARTS`): "true", each link's observer at the true state
        (:func:`.loop.observer_initial_state`) or at ``initial`` = (xt0 (N-1, 6), z0 (N-1, h)) if given (e.g.
        from a first measurement, as the bundle's ``smo_init_from_measurement``); "measurement" (policy only):
        from its first usable measurement, as a deployed car does.

        Raises
        ------
        SignalError
            On bad inputs, a bad ``detector`` or ``start``, or when the observer reports an error (the code
            and the sample are named).
        """
        from platoon_smo.codegen.observer import THRESHOLD_MODES

        if detector not in DETECTORS:
            raise SignalError(f"detector must be one of {list(DETECTORS)}; got {detector!r}")
        if start not in POLICY_STARTS or (start == "measurement" and detector != "policy"):
            raise SignalError(f"start must be one of {list(POLICY_STARTS) if detector == 'policy' else ['true']} "
                              f"with detector {detector!r}; got {start!r}")
        if inputs.lost == "nan" and detector != "policy":
            raise SignalError("lost V2V messages as NaN (lost='nan') need the policy detector: the raw step "
                              "refuses a non-finite input")
        if initial is not None and detector != "legacy":
            raise SignalError("initial is the legacy detector's start; the policy starts with start='measurement'")
        if abs(platoon.dt - self.dt) > 1e-15 * max(1.0, self.dt):
            raise SignalError(f"the platoon is discretised at dt = {platoon.dt!r} but the observer at {self.dt!r}")
        N = platoon.n
        inputs.validate(N)
        K, M, nl = inputs.n_steps, inputs.decimate, N - 1
        xt0, z0 = self._starts(platoon, initial, start == "true")
        cfg = self.bundle_summary["default_config"]
        c = np.ascontiguousarray  # every array stays referenced here while the C runs
        arrays = {"Ad": c(platoon.Ad), "Bd": c(platoon.Bd), "s0": c(platoon.s0),
                  "zeta_bar": c(inputs.zeta_bar, dtype=float), "delta_u": c(inputs.delta_u),
                  "delta_y": c(inputs.delta_y), "d": c(inputs.d), "xt0": xt0, "z0": z0,
                  "n_hold_y": c(inputs.n_hold_y, dtype=np.int64)}
        ins = _struct(
            SimInputs, n=N, K=K, link=inputs.link, d_car=inputs.d_car, decimate=M, detector=DETECTORS[detector],
            start=POLICY_STARTS[start], L=platoon.L, r=platoon.r, h_ref=platoon.h_ref,
            key=seed_key(inputs.seed), hold=inputs.hold,
            use_defaults=int(t_transient is None and threshold_mode is None and epsilon is None),
            t_transient=float(cfg["t_transient"] if t_transient is None else t_transient),
            threshold_mode=THRESHOLD_MODES[cfg["threshold_mode"] if threshold_mode is None else threshold_mode],
            epsilon=float(cfg["epsilon"] if epsilon is None else epsilon),
            n_hold_u=int(inputs.n_hold_u), loss=float(inputs.loss), loss_key=loss_key(inputs.seed),
            lost_nan=int(inputs.lost == "nan"), **arrays)
        o = recording_buffers(K, N, M, self.nd.p, 1 + self.nd.h)  # the C loop writes every entry (markers too)
        trace = PolicyTrace(np.zeros(K, dtype=np.uint8), np.zeros(nl, dtype=np.int64), np.zeros(nl, dtype=np.int64))
        rec = _struct(SimBuffers, armed=trace.armed, **{k: o[k] for k, _ in SimBuffers._fields_ if k != "armed"})
        n_lost = np.zeros(nl, dtype=np.int64)
        cnt = _struct(SimCounters, n_unusable=trace.n_unusable, n_trust=trace.n_trust, n_lost=n_lost,
                      **{k: o[k] for k, _ in SimCounters._fields_ if k not in _TRACE_COUNTERS})
        obs = ctypes.create_string_buffer(self.lib.sim_sizeof(3) * nl)
        rc = self.lib.sim_run(ctypes.byref(ins), ctypes.cast(obs, ctypes.c_void_p), ctypes.byref(rec),
                              ctypes.byref(cnt))
        if rc != SimStatus.OK:
            what = self.lib.sim_strerror(rc) or self.lib.smo_strerror(rc)
            loop = "the compiled loop" + (" (policy)" if detector == "policy" else "")
            raise SignalError(f"{loop} failed with code {rc} ({what.decode()}) at sample {cnt.k_fail}")
        return LoopResult(platoon.dt, M, **o, link=inputs.link, backend="c", extra={"n_lost": n_lost},
                          policy=trace if detector == "policy" else None)

    def _starts(self, platoon: Platoon, initial, true_state: bool) -> tuple[np.ndarray, np.ndarray]:
        """(xt0 (N-1, 6), z0 (N-1, max(h, 1))) of the observers: ``initial``, the true state, or zeros (unused)."""
        nl = platoon.n - 1
        xt0 = np.zeros((nl, 6))
        z0 = np.zeros((nl, max(self.nd.h, 1)))
        if initial is not None:  # an explicit start (campaign's start = "measurement")
            a, b = (np.asarray(v, dtype=float) for v in initial)
            finite = bool(np.all(np.isfinite(a)) and np.all(np.isfinite(b)))
            if a.shape != (nl, 6) or b.shape != (nl, self.nd.h) or not finite:
                raise SignalError(f"initial must be finite arrays of shapes {(nl, 6)} and {(nl, self.nd.h)}; got "
                                  f"{a.shape} and {b.shape}")
            xt0[:] = a
            z0[:, :self.nd.h] = b
        elif true_state:
            for j in range(1, platoon.n):
                a, b = observer_initial_state(self.nd, platoon, j)
                xt0[j - 1] = a
                z0[j - 1, :self.nd.h] = b
        return xt0, z0


#: detectors of :meth:`CompiledLoop.run` -> sim_inputs.detector (SIM_LEGACY, SIM_POLICY)
DETECTORS = {"legacy": 0, "policy": 1}
#: observer starts of :meth:`CompiledLoop.run` -> sim_inputs.start (SIM_START_STATE, SIM_START_MEASUREMENT)
POLICY_STARTS = {"true": 0, "measurement": 1}


class SimStatus(enum.IntEnum):
    """The drivers' own return codes (sim_common.h's SIM_OK, SIM_ERR_*; :func:`check_status` checks the library
    has a message for each and no more when it loads); any other nonzero code is the bundle's (smo_strerror)."""

    OK = 0
    ERR_INPUTS = -101
    ERR_CARS = -102
    ERR_SAMPLES = -103
    ERR_LINK = -104
    ERR_D_CAR = -105
    ERR_DECIMATE = -106
    ERR_DETECTOR = -107
    ERR_START = -108
    ERR_ATTACK = -109
    ERR_FAULT = -110
    ERR_LOSS = -111


_D, _U8, _L = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_ubyte), ctypes.POINTER(ctypes.c_long)
_I, _LONG, _F = ctypes.c_int, ctypes.c_long, ctypes.c_double


def _struct(S: type[ctypes.Structure], **values) -> ctypes.Structure:
    """An ``S`` with the given fields; an array becomes a pointer of the type its field declares (the caller
    keeps the array alive while the C runs; a copy made here would not be, so a non-contiguous one is refused)."""
    types = dict(S._fields_)
    for k, v in values.items():
        if isinstance(v, np.ndarray) and not v.flags.c_contiguous:
            raise ValueError(f"{S.__name__}.{k}: the array must be C-contiguous")
    return S(**{k: v.ctypes.data_as(types[k]) if isinstance(v, np.ndarray) else v for k, v in values.items()})


class SimInputs(ctypes.Structure):
    """sim_inputs of sim_driver.c, field by field (what one run reads; the C file documents each field)."""

    _fields_ = [("n", _I), ("K", _LONG), ("link", _I), ("d_car", _I), ("decimate", _I), ("detector", _I),
                ("start", _I), ("Ad", _D), ("Bd", _D), ("s0", _D), ("L", _F), ("r", _F), ("h_ref", _F),
                ("key", ctypes.c_uint64), ("hold", _LONG), ("zeta_bar", _D), ("delta_u", _D), ("delta_y", _D),
                ("d", _D), ("xt0", _D), ("z0", _D), ("use_defaults", _I), ("t_transient", _F),
                ("threshold_mode", _I), ("epsilon", _F), ("n_hold_y", _L), ("n_hold_u", _LONG), ("loss", _F),
                ("loss_key", ctypes.c_uint64), ("lost_nan", _I)]


class SimBuffers(ctypes.Structure):
    """sim_buffers of sim_driver.c: the records, named as the :class:`.loop.LoopResult` field they fill
    (``armed``: :class:`PolicyTrace`)."""

    _fields_ = [("y_meas", _D), ("u_recv", _D), ("nu_fil", _D), ("threshold", _D), ("threshold_lo", _D),
                ("alarm", _U8), ("estimate", _D), ("gap", _D), ("rel_speed", _D), ("pair", _D), ("states", _D),
                ("armed", _U8)]


class SimCounters(ctypes.Structure):
    """sim_counters of sim_driver.c: per link (LoopResult's markers, PolicyTrace's counts), then k_fail."""

    _fields_ = [("first_alarm", _L), ("first_crash", _L), ("crash_rel_speed", _D), ("min_gap", _D),
                ("n_unusable", _L), ("n_trust", _L), ("n_lost", _L), ("k_fail", _LONG)]


#: the counters that go to the PolicyTrace, not the LoopResult (n_lost: LoopResult.extra["n_lost"])
_TRACE_COUNTERS = ("n_unusable", "n_trust", "n_lost", "k_fail")


def check_layout(lib: ctypes.CDLL, prefix: str, structs: dict[int, type[ctypes.Structure]]) -> None:
    """Compare the ctypes mirrors ``structs`` (number in the C layout table -> Structure) with the library's
    table (``<prefix>_layout``: name, offset and size of every field, in order) and sizes (``<prefix>_sizeof``).

    Raises
    ------
    ModelError
        Naming the first field that differs (a field added, removed, renamed, reordered or retyped on one side).
    """
    layout, sizeof = getattr(lib, prefix + "_layout"), getattr(lib, prefix + "_sizeof")
    layout.restype = ctypes.c_char_p
    layout.argtypes = [_I, ctypes.POINTER(_I), ctypes.POINTER(_LONG), ctypes.POINTER(_LONG)]
    sizeof.restype, sizeof.argtypes = _LONG, [_I]
    c_side: dict[int, list] = {w: [] for w in structs}
    w, off, size = _I(), _LONG(), _LONG()
    i = 0
    while (name := layout(i, ctypes.byref(w), ctypes.byref(off), ctypes.byref(size))) is not None:
        c_side.setdefault(w.value, []).append((name.decode(), off.value, size.value))
        i += 1
    for which, S in structs.items():
        mine = [(f[0], getattr(S, f[0]).offset, getattr(S, f[0]).size) for f in S._fields_]
        if mine != c_side[which] or sizeof(which) != ctypes.sizeof(S):
            diff = next((f"{a} against C's {b}" for a, b in zip(mine, c_side[which]) if a != b),
                        f"{len(mine)} fields of {ctypes.sizeof(S)} bytes against C's {len(c_side[which])} of "
                        f"{sizeof(which)}")
            raise ModelError(f"{S.__name__} does not mirror its C struct in {prefix}_layout: (name, offset, size) "
                             f"{diff}")


@dataclass
class PolicyTrace:
    """What the policy detector adds to the LoopResult (its ``policy``): ``armed`` (K,) uint8 of the monitored
    link (1: phase NORMAL, the alarm is the detector's decision), and per link (N-1,) the samples the policy
    bridged (``n_unusable``) and its trust points (``n_trust``, the first start included)."""

    armed: np.ndarray
    n_unusable: np.ndarray
    n_trust: np.ndarray

    def __repr__(self) -> str:
        return (f"PolicyTrace(armed {int(np.count_nonzero(self.armed))}/{self.armed.size}, "
                f"unusable {self.n_unusable.tolist()}, trust {self.n_trust.tolist()})")


def _declare(lib: ctypes.CDLL) -> None:
    """Argument types of the library's entry points, and the check of its structs and codes against the mirrors."""
    lib.sim_run.restype = _I
    lib.sim_run.argtypes = [ctypes.POINTER(SimInputs), ctypes.c_void_p, ctypes.POINTER(SimBuffers),
                            ctypes.POINTER(SimCounters)]
    lib.sim_strerror.restype = ctypes.c_char_p
    lib.sim_strerror.argtypes = [_I]
    lib.smo_strerror.restype = ctypes.c_char_p
    lib.smo_strerror.argtypes = [_I]
    check_layout(lib, "sim", {0: SimInputs, 1: SimBuffers, 2: SimCounters})
    check_status(lib)


def check_status(lib: ctypes.CDLL) -> None:
    """Every :class:`SimStatus` has a message in the library's sim_strerror, and the code past the last has none."""
    lib.sim_strerror.restype, lib.sim_strerror.argtypes = ctypes.c_char_p, [_I]
    missing = [s.name for s in SimStatus if lib.sim_strerror(s.value) is None]
    if missing or lib.sim_strerror(min(SimStatus) - 1) is not None:
        raise ModelError(f"SimStatus does not mirror sim_common.h's codes (no message for {missing}, or C has more)")


def compile_with_bundle(nd: NumericDesign, driver_c: Path, lib_name: str, dt: float | None = None,
                        method: str | None = None, build_root: str | Path | None = None, cc: str | None = None,
                        bundle_kwargs: dict | None = None,
                        extra_files: dict[str, str] | None = None) -> tuple[ctypes.CDLL, Path, dict]:
    """Write the bundle of ``nd``, build ``driver_c`` with its C into a cached shared library, verify and load it.

    The cache key hashes the bundle's files, the driver source, the compiler command and the compiler's
    identity (see the module docstring); a cached library is loaded only if this cache built it (sidecar
    sha256, owner, permissions: platoon_smo.common.buildcache).  ``bundle_kwargs`` go to
    :func:`platoon_smo.codegen.bundle.write_bundle`; ``extra_files`` (name -> text) are written next to the
    bundle's files before hashing (build-time headers of the driver, e.g. ``sim_rows.h``).

    Returns
    -------
    (lib, path, summary) : the loaded library, its cache path and the bundle summary

    Raises
    ------
    ModelError
        If no C compiler is found, the build fails (the compiler's message is included), or a library just
        built does not verify.
    """
    from platoon_smo.codegen.bundle import LIBRARY_SOURCES, RESIDUAL_SOURCES, write_bundle

    dt = float(nd.params.dt if dt is None else dt)
    method = nd.params.method if method is None else method
    cc = cc or os.environ.get("CC") or "gcc"
    if shutil.which(cc) is None:
        raise ModelError(f"C compiler {cc!r} not found (set $CC); the compiled loop needs one")
    root = Path(build_root) if build_root is not None else default_build_root()
    with tempfile.TemporaryDirectory(prefix="smo_bundle_") as tmp:
        summary = write_bundle(nd, tmp, dt=dt, method=method, example=False, **(bundle_kwargs or {}))
        for name, text in (extra_files or {}).items():
            (Path(tmp) / name).write_text(text)
        h = hashlib.sha256()
        for name in sorted(os.listdir(tmp)):
            h.update(name.encode() + b"\0" + (Path(tmp) / name).read_bytes() + b"\0")
        h.update(driver_c.read_bytes())
        h.update(" ".join((cc,) + CFLAGS).encode())
        h.update(compiler_identity(cc).encode())
        key = h.hexdigest()[:20]
        dest = root / key
        lib_path = dest / lib_name
        lib, why = load_verified(lib_path, key)
        if lib is None:
            if os.path.lexists(lib_path):
                print(f"platoon-smo: ignoring the cached {lib_path}: {why}; rebuilding it", file=sys.stderr)
            dest.mkdir(parents=True, exist_ok=True)
            reap_stale(dest)
            work = Path(tempfile.mkdtemp(prefix=temp_prefix("build"), dir=dest))
            try:
                for name in os.listdir(tmp):
                    shutil.copy(Path(tmp) / name, work / name)
                shutil.copy(driver_c, work / driver_c.name)
                out = work / lib_name
                sources = [*LIBRARY_SOURCES, *(RESIDUAL_SOURCES if (work / RESIDUAL_SOURCES[0]).exists() else ())]
                cmd = [cc, *CFLAGS, "-I", str(work), str(work / driver_c.name),
                       *[str(work / s) for s in sources], "-o", str(out), "-lm"]
                proc = subprocess.run(cmd, capture_output=True, text=True)
                if proc.returncode != 0:
                    raise ModelError(f"building {driver_c.name} failed ({' '.join(cmd)}):\n{proc.stderr}")
                os.replace(out, lib_path)  # atomic: a concurrent builder sees the old or the new library
                record(lib_path, key)
            finally:
                shutil.rmtree(work, ignore_errors=True)
            lib, why = load_verified(lib_path, key)
            if lib is None:
                raise ModelError(f"the library just built at {lib_path} does not verify: {why}")
    return lib, lib_path, summary


_COMMON_H = Path(__file__).with_name("sim_common.h")


def driver_headers(nd: NumericDesign) -> dict[str, str]:
    """The build-time headers of both drivers (sim_driver.c, fault_driver.c): ``sim_rows.h`` of the design and
    ``sim_common.h`` (the noise and the raw step's configuration they share), name -> text."""
    return {"sim_rows.h": rows_header(nd), "sim_common.h": _COMMON_H.read_text(encoding="utf-8")}


def rows_header(nd: NumericDesign) -> str:
    """sim_rows.h: SIM_OBS_ROWS, the rows of [gap, rel_speed, v, a] the observer reads (:func:`.loop.observer_rows`)."""
    rows = observer_rows(nd)
    names = ", ".join(MEASUREMENTS[r] for r in rows)
    return ("/* generated by platoon_smo.simulation.driver: the observer's y~ = [" + names + "] */\n"
            "#define SIM_OBS_ROWS {" + ", ".join(str(r) for r in rows) + "}\n")


def build_driver(nd: NumericDesign, dt: float | None = None, method: str | None = None,
                 build_root: str | Path | None = None, cc: str | None = None,
                 residuals: bool = False) -> CompiledLoop:
    """Generate the observer bundle, build (or reuse) the driver library, and load it.

    Parameters
    ----------
    nd : NumericDesign
    dt, method : sample time and integration scheme of the observer; default the [simulation] table
    build_root : cache directory; default :func:`default_build_root`
    cc : C compiler; default $CC or gcc
    residuals : build the bundle with the finite-memory parity residuals (``codegen --residuals on``): their
        alarm bits join the policy's alarm (detector "policy" only; the raw step has no residuals)

    Raises
    ------
    ModelError
        If no C compiler is found or the build fails (the compiler's message is included).
    """
    dt = float(nd.params.dt if dt is None else dt)
    method = nd.params.method if method is None else method
    lib, lib_path, summary = compile_with_bundle(nd, _DRIVER_C, "libsimloop.so", dt, method, build_root, cc,
                                                 bundle_kwargs={"residuals": True} if residuals else None,
                                                 extra_files=driver_headers(nd))
    _declare(lib)
    return CompiledLoop(lib, lib_path, nd, dt, method, summary)
