"""The compiled closed loop: sim_driver.c linked with the generated observer bundle, called through ctypes.

:func:`build_driver` writes the codegen bundle (:func:`platoon_smo.codegen.bundle.write_bundle`) for the design, dt
and integration method, hashes its sources together with ``sim_driver.c`` and the compiler command,
and builds ``libsimloop.so`` with gcc into ``<build_root>/<hash>/`` unless it is already there (content
cache; the compiler's identity is part of the hash, and a cached library is loaded only after
:func:`platoon_smo.common.buildcache.load_verified` checked it against the sidecar written by the
build).  The default build root is ``build/simulation`` of the repository (gitignored) or
``$PLATOON_SMO_BUILD``; tests pass a temporary directory.  :meth:`CompiledLoop.run` runs all K samples
of all N cars in one C call (:mod:`.loop` documents the sample).
"""

from __future__ import annotations

import ctypes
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
from .noise import seed_key
from .plant import Platoon

__all__ = ["CompiledLoop", "PolicyTrace", "POLICY_STARTS", "build_driver", "compile_with_bundle", "default_build_root", "CFLAGS",
           "observer_initial_state"]

#: compiler flags of the driver library (no -ffast-math: the noise and the stealthy comparison need IEEE).
#: -fno-semantic-interposition (as the bundle's Makefile): calls inside a file to its own exported functions
#: (CasADi's casadi_sign, casadi_fmax, ...) are inlined instead of going through the PLT; nothing in the
#: library is meant to be interposed, and the results are bit-identical (issue 13, bench_pipeline closed_loop)
#: -O3 -ffp-contract=off as the bundle's Makefile (faster, no result changed; no fused multiply-add on any compiler)
CFLAGS = ("-std=c99", "-O3", "-ffp-contract=off", "-fPIC", "-fno-semantic-interposition", "-shared", "-Wall",
          "-Wextra", "-Werror", "-Wno-unused-parameter")  # -Wno-unused-parameter: CasADi's generated file

_DRIVER_C = Path(__file__).with_name("sim_driver.c")
#: the recording buffers (platoon_smo.simulation.loop.recording_buffers) in the order sim_run takes them
_RECORDED = ("y_meas", "u_recv", "nu_fil", "threshold", "threshold_lo", "alarm", "estimate", "gap", "rel_speed",
             "pair", "states", "first_alarm", "first_crash", "crash_rel_speed", "min_gap")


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

    def run(self, platoon: Platoon, inputs: LoopInputs, t_transient: float | None = None,
            threshold_mode: str | None = None, epsilon: float | None = None, initial=None) -> LoopResult:
        """All K samples of the closed loop in C.  None keeps the bundle's default configuration.

        ``initial`` = (xt0 (N-1, 6), z0 (N-1, h)) starts each link's observer there (e.g. from a first
        measurement, as the bundle's ``smo_init_from_measurement``); None: at the true state
        (:func:`.loop.observer_initial_state`).

        Raises
        ------
        SignalError
            On bad inputs, or when the observer reports an error (the code and the sample are named).
        """
        from platoon_smo.codegen.observer import THRESHOLD_MODES

        if abs(platoon.dt - self.dt) > 1e-15 * max(1.0, self.dt):
            raise SignalError(f"the platoon is discretised at dt = {platoon.dt!r} but the observer at {self.dt!r}")
        N = platoon.n
        inputs.validate(N)
        K, link, M = inputs.n_steps, inputs.link, inputs.decimate
        nl = N - 1
        xt0 = np.zeros((nl, 6))
        z0 = np.zeros((nl, max(self.nd.h, 1)))
        if initial is None:
            for j in range(1, N):
                a, b = observer_initial_state(self.nd, platoon, j)
                xt0[j - 1] = a
                z0[j - 1, :self.nd.h] = b
        else:  # an explicit start (campaign's start = "measurement")
            a, b = (np.asarray(v, dtype=float) for v in initial)
            finite = bool(np.all(np.isfinite(a)) and np.all(np.isfinite(b)))
            if a.shape != (nl, 6) or b.shape != (nl, self.nd.h) or not finite:
                raise SignalError(f"initial must be finite arrays of shapes {(nl, 6)} and {(nl, self.nd.h)}; got "
                                  f"{a.shape} and {b.shape}")
            xt0[:] = a
            z0[:, :self.nd.h] = b
        use_defaults = t_transient is None and threshold_mode is None and epsilon is None
        cfg = self.bundle_summary["default_config"]
        tt = float(cfg["t_transient"] if t_transient is None else t_transient)
        mode = THRESHOLD_MODES[cfg["threshold_mode"] if threshold_mode is None else threshold_mode]
        eps = float(cfg["epsilon"] if epsilon is None else epsilon)
        obs = ctypes.create_string_buffer(self.lib.sim_sizeof_state() * nl)
        o = recording_buffers(K, N, M, self.nd.p, 1 + self.nd.h)  # the C loop writes every entry (markers too)
        k_fail = ctypes.c_long(0)
        c = np.ascontiguousarray
        arrs = [c(platoon.Ad), c(platoon.Bd), c(platoon.s0)]
        ins = [c(inputs.zeta_bar, dtype=float), c(inputs.delta_u), c(inputs.delta_y), c(inputs.d), c(xt0), c(z0)]
        P = lambda a: a.ctypes.data_as(ctypes.c_void_p)  # noqa: E731
        rc = self.lib.sim_run(
            N, K, link, inputs.d_car, M, P(arrs[0]), P(arrs[1]), P(arrs[2]),
            ctypes.c_double(platoon.L), ctypes.c_double(platoon.r), ctypes.c_double(platoon.h_ref),
            ctypes.c_uint64(seed_key(inputs.seed)), ctypes.c_long(inputs.hold), P(ins[0]),
            P(ins[1]), P(ins[2]), P(ins[3]), P(ins[4]), P(ins[5]),
            ctypes.c_double(tt), ctypes.c_int(mode), ctypes.c_double(eps), ctypes.c_int(int(use_defaults)),
            ctypes.cast(obs, ctypes.c_void_p), *(P(o[k]) for k in _RECORDED), ctypes.byref(k_fail))
        if rc != 0:
            what = "bad driver arguments" if rc == -101 else self.lib.smo_strerror(rc).decode()
            raise SignalError(f"the compiled loop failed with code {rc} ({what}) at sample {k_fail.value}")
        return LoopResult(platoon.dt, M, **o, link=link, backend="c")


    def run_policy(self, platoon: Platoon, inputs: LoopInputs, start: str = "measurement",
                   t_transient: float | None = None, threshold_mode: str | None = None,
                   epsilon: float | None = None) -> tuple[LoopResult, PolicyTrace]:
        """All K samples of the closed loop in C with the DEPLOYED detector on every link: the bundle's
        fault policy (``smo_update``) with its default configuration (thresholds, plausibility limits,
        trust-point window and hold), as the fault matrix's ``policy`` mode (``fault_driver.c``).

        ``start`` = "measurement": each observer starts from its first usable measurement
        (``smo_init_from_measurement``, as a deployed car does); "true": at the true state
        (:func:`.loop.observer_initial_state`, ``smo_init``).  :meth:`run` (the raw ``smo_step``, what
        ``platoon-smo simulate`` runs) is unchanged.  The LoopResult's ``alarm`` is the policy's decision
        (0 while it is not armed); the :class:`PolicyTrace` says when it was armed.

        Raises
        ------
        SignalError
            On bad inputs, a bad ``start``, or when the observer reports an error (code and sample named).
        """
        from platoon_smo.codegen.observer import THRESHOLD_MODES

        if start not in POLICY_STARTS:
            raise SignalError(f"start must be one of {list(POLICY_STARTS)}; got {start!r}")
        if abs(platoon.dt - self.dt) > 1e-15 * max(1.0, self.dt):
            raise SignalError(f"the platoon is discretised at dt = {platoon.dt!r} but the observer at {self.dt!r}")
        N = platoon.n
        inputs.validate(N)
        K, link, M = inputs.n_steps, inputs.link, inputs.decimate
        nl = N - 1
        xt0 = np.zeros((nl, 6))
        z0 = np.zeros((nl, max(self.nd.h, 1)))
        if start == "true":
            for j in range(1, N):
                a, b = observer_initial_state(self.nd, platoon, j)
                xt0[j - 1] = a
                z0[j - 1, :self.nd.h] = b
        use_defaults = t_transient is None and threshold_mode is None and epsilon is None
        cfg = self.bundle_summary["default_config"]
        tt = float(cfg["t_transient"] if t_transient is None else t_transient)
        mode = THRESHOLD_MODES[cfg["threshold_mode"] if threshold_mode is None else threshold_mode]
        eps = float(cfg["epsilon"] if epsilon is None else epsilon)
        obs = ctypes.create_string_buffer(self.lib.sim_sizeof_state() * nl)
        o = recording_buffers(K, N, M, self.nd.p, 1 + self.nd.h)
        armed = np.zeros(K, dtype=np.uint8)
        n_unusable = np.zeros(nl, dtype=np.int64)
        n_trust = np.zeros(nl, dtype=np.int64)
        k_fail = ctypes.c_long(0)
        c = np.ascontiguousarray
        arrs = [c(platoon.Ad), c(platoon.Bd), c(platoon.s0)]
        ins = [c(inputs.zeta_bar, dtype=float), c(inputs.delta_u), c(inputs.delta_y), c(inputs.d), c(xt0), c(z0)]
        P = lambda a: a.ctypes.data_as(ctypes.c_void_p)  # noqa: E731
        rc = self.lib.sim_run_policy(
            N, K, link, inputs.d_car, M, P(arrs[0]), P(arrs[1]), P(arrs[2]),
            ctypes.c_double(platoon.L), ctypes.c_double(platoon.r), ctypes.c_double(platoon.h_ref),
            ctypes.c_uint64(seed_key(inputs.seed)), ctypes.c_long(inputs.hold), P(ins[0]),
            P(ins[1]), P(ins[2]), P(ins[3]), P(ins[4]), P(ins[5]), ctypes.c_int(POLICY_STARTS[start]),
            ctypes.c_double(tt), ctypes.c_int(mode), ctypes.c_double(eps), ctypes.c_int(int(use_defaults)),
            ctypes.cast(obs, ctypes.c_void_p), *(P(o[k]) for k in _RECORDED), P(armed), P(n_unusable),
            P(n_trust), ctypes.byref(k_fail))
        if rc != 0:
            what = "bad driver arguments" if rc == -101 else self.lib.smo_strerror(rc).decode()
            raise SignalError(f"the compiled loop (policy) failed with code {rc} ({what}) at sample {k_fail.value}")
        return LoopResult(platoon.dt, M, **o, link=link, backend="c"), PolicyTrace(armed, n_unusable, n_trust)


#: observer starts of :meth:`CompiledLoop.run_policy` -> sim_run_policy's ``start``
POLICY_STARTS = {"true": 0, "measurement": 1}


@dataclass
class PolicyTrace:
    """What :meth:`CompiledLoop.run_policy` adds to the LoopResult: ``armed`` (K,) uint8 of the monitored
    link (1: phase NORMAL, the alarm is the detector's decision), and per link (N-1,) the samples the policy
    bridged (``n_unusable``) and its trust points (``n_trust``, the first start included)."""

    armed: np.ndarray
    n_unusable: np.ndarray
    n_trust: np.ndarray

    def __repr__(self) -> str:
        return (f"PolicyTrace(armed {int(np.count_nonzero(self.armed))}/{self.armed.size}, "
                f"unusable {self.n_unusable.tolist()}, trust {self.n_trust.tolist()})")


def _declare(lib: ctypes.CDLL) -> None:
    v, d, i, L = ctypes.c_void_p, ctypes.c_double, ctypes.c_int, ctypes.c_long
    lib.sim_run.restype = i
    lib.sim_run.argtypes = ([i, L, i, i, i, v, v, v, d, d, d, ctypes.c_uint64, L, v, v, v, v, v, v, d, i, d, i, v]
                            + [v] * 16)
    lib.sim_run_policy.restype = i
    lib.sim_run_policy.argtypes = ([i, L, i, i, i, v, v, v, d, d, d, ctypes.c_uint64, L, v, v, v, v, v, v, i, d, i,
                                    d, i, v] + [v] * 19)
    lib.sim_sizeof_state.restype = i
    lib.smo_strerror.restype = ctypes.c_char_p
    lib.smo_strerror.argtypes = [i]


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
    from platoon_smo.codegen.bundle import LIBRARY_SOURCES, write_bundle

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
                cmd = [cc, *CFLAGS, "-I", str(work), str(work / driver_c.name),
                       *[str(work / s) for s in LIBRARY_SOURCES], "-o", str(out), "-lm"]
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
                 build_root: str | Path | None = None, cc: str | None = None) -> CompiledLoop:
    """Generate the observer bundle, build (or reuse) the driver library, and load it.

    Parameters
    ----------
    nd : NumericDesign
    dt, method : sample time and integration scheme of the observer; default the [simulation] table
    build_root : cache directory; default :func:`default_build_root`
    cc : C compiler; default $CC or gcc

    Raises
    ------
    ModelError
        If no C compiler is found or the build fails (the compiler's message is included).
    """
    dt = float(nd.params.dt if dt is None else dt)
    method = nd.params.method if method is None else method
    lib, lib_path, summary = compile_with_bundle(nd, _DRIVER_C, "libsimloop.so", dt, method, build_root, cc,
                                                 extra_files=driver_headers(nd))
    _declare(lib)
    return CompiledLoop(lib, lib_path, nd, dt, method, summary)
