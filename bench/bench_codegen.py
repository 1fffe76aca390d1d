"""Steps per second of the observer/detector step, side by side in one run.

    /work/venv/bin/python bench/bench_codegen.py [--dt S] [--method rk4|euler] [--seconds S] [--old-rev REV]

Measures, for the chosen design (or --design ORDER:H):
  1. the generated C in a C loop (smo_run through one ctypes call), with and without outputs;
  2. the step with the fault policy, smo_update (looped by smo_run_update: plausibility checks, stuck tracking,
     phases), no outputs (C_STEPS: the C steps timed side by side; a further detector step is one more row);
  3. the pre-hardening step (smo_api.c/.h of git revision --old-rev, default the commit before the
     hardening, compiled against the same generated code), no outputs;
  4. the numpy reference (platoon_smo.codegen.reference), one Python call per step;
  5. the CasADi function called from Python (casadi.Function.__call__ on numpy arrays), per step.
All on the same recorded input (the bundle's example recording).  Prints a table; asserts nothing.
"""

from __future__ import annotations

import argparse
import ctypes as C
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from platoon_smo.codegen.binding import Observer  # noqa: E402
from platoon_smo.codegen.bundle import _generate_casadi, write_bundle  # noqa: E402
from platoon_smo.codegen.commands import parse_design  # noqa: E402
from platoon_smo.codegen.observer import build_functions  # noqa: E402
from platoon_smo.codegen.reference import ReferenceObserver  # noqa: E402
from platoon_smo.designer.numeric import CHOSEN, numeric_design  # noqa: E402

__all__ = ["main"]

#: the last commit before the C API was hardened (plausibility limits, validated checkpoints, the fault policy):
#: its smo_api.c/.h are the "old" step
OLD_REV = "8784d36"
_REPO = Path(__file__).resolve().parents[1]


def _old_library(bundle: Path, rev: str, funcs: dict) -> Path | None:
    """libsmo_old.so: git's smo_api.c/.h of ``rev`` built with the generated code of ``funcs`` (the
    unsplit step of codegen.observer: the old API passes no ``pre``), or None."""
    if shutil.which("git") is None:
        return None
    old = bundle / "old"
    old.mkdir(exist_ok=True)
    for name in ("smo_api.c", "smo_api.h"):
        proc = subprocess.run(["git", "-C", str(_REPO), "show", f"{rev}:codegen/c/{name}"], capture_output=True)
        if proc.returncode != 0:
            return None
        (old / name).write_bytes(proc.stdout)
    shutil.copy(bundle / "smo_design.h", old / "smo_design.h")
    for name, data in _generate_casadi(funcs, "smo_").items():
        (old / name).write_bytes(data)
    lib = old / "libsmo_old.so"
    cmd = ["cc", "-std=c99", "-O2", "-fPIC", "-shared", "-Wno-unused-parameter", "-I", str(old),
           str(old / "smo_api.c"), str(old / "smo_generated.c"), "-o", str(lib), "-lm"]
    return lib if subprocess.run(cmd, capture_output=True).returncode == 0 else None


def _timeit(fn, min_seconds: float) -> tuple[int, float]:
    """Call fn() (which returns the number of steps it did) until min_seconds have passed."""
    steps, t0 = 0, time.perf_counter()
    while True:
        steps += fn()
        dt = time.perf_counter() - t0
        if dt >= min_seconds:
            return steps, dt


def _pass_rates(fn, min_seconds: float) -> tuple[int, float, float, float]:
    """Time single passes of fn() (steps per call) until min_seconds have passed: (steps, seconds, median rate,
    best rate).  The median is the figure to judge (the target is on it); the best shows the machine's noise."""
    rates, steps, t_all = [], 0, time.perf_counter()
    while True:
        t0 = time.perf_counter()
        k = fn()
        dt = time.perf_counter() - t0
        rates.append(k / dt)
        steps += k
        if time.perf_counter() - t_all >= min_seconds and len(rates) >= 5:
            return steps, time.perf_counter() - t_all, statistics.median(rates), max(rates)


#: the C steps timed as a C loop over the example recording, no outputs: (row label, the loop's function in the
#: bundle's library).  smo_run loops the observer step (smo_step), smo_run_update the deployable step with the
#: fault policy (smo_update).  A further detector step goes here as one more (label, loop function) row.
C_STEPS = [
    ("C loop (smo_run), no outputs", "smo_run"),
    ("policy step smo_update (C loop smo_run_update), no outputs", "smo_run_update"),
]


def main(argv=None) -> int:
    """Time every implementation of the step on the bundle's example recording and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--design", default=None, metavar="ORDER:H")
    ap.add_argument("--dt", type=float, default=1e-4)
    ap.add_argument("--method", choices=("euler", "rk4"), default="rk4")
    ap.add_argument("--seconds", type=float, default=1.5, help="minimum wall time per measurement")
    ap.add_argument("--old-rev", default=OLD_REV, help="git revision of the pre-hardening smo_api.c/.h")
    args = ap.parse_args(argv)
    order, h = parse_design(args.design, 4) if args.design else CHOSEN
    nd = numeric_design(order, h)
    with tempfile.TemporaryDirectory() as tmp:
        write_bundle(nd, tmp, dt=args.dt, method=args.method)
        obs = Observer(tmp)
        rows = np.loadtxt(Path(tmp) / "example_input.csv", delimiter=",", skiprows=1)
        U = np.ascontiguousarray(rows[:, 1:3])
        Y = np.ascontiguousarray(rows[:, 3:])
        n = len(U)
        obs.init(y_meas=Y[0])

        def c_loop_out():
            obs.run(U, Y)
            return n

        dp = C.POINTER(C.c_double)
        Up, Yp = U.ctypes.data_as(dp), Y.ctypes.data_as(dp)
        old_path = _old_library(Path(tmp), args.old_rev, build_functions(nd, args.dt, args.method))
        old_fn = None if old_path is None else _old_step(old_path, n, Up, Yp)
        numpy_ref, casadi_py, f = _python_steps(nd, args.dt, args.method, obs.par(), U, Y)
        rows_out = []
        impls = [("C loop (smo_run), outputs to numpy", c_loop_out)]
        impls += [(label, _c_loop(tmp, func, Y[0], n, Up, Yp)) for label, func in C_STEPS]
        if old_fn is not None:
            impls.append((f"pre-hardening smo_run ({args.old_rev}), no outputs", old_fn))
        impls += [("numpy reference, per step", numpy_ref),
                  ("CasADi Function call from Python, per step", casadi_py)]
        for name, fn in impls:
            fn()  # warm-up
            steps, sec, med, best = _pass_rates(fn, args.seconds)
            rows_out.append((name, steps, sec, med, best))
        ops = f.n_instructions()
    _print_table(rows_out, nd, args, ops, old_fn is not None)
    return 0


def _c_loop(tmp, func: str, y0, n: int, Up, Yp):
    """A pass of the C loop ``func`` over the recording, on its own state (initialised as obs)."""
    o = Observer(tmp)
    o.init(y_meas=y0)
    loop = getattr(o.lib, func)

    def run():
        rc = loop(o._state, n, Up, Yp, None, None)
        if rc:
            raise RuntimeError(f"{func} returned {rc}")
        return n
    return run


def _old_step(old_path: Path, n: int, Up, Yp):
    """A pass of the pre-hardening smo_run over the recording, on a state started from the first measurement."""
    old = C.CDLL(str(old_path))
    old.smo_sizeof_state.restype = old.smo_sizeof_config.restype = C.c_size_t
    ost = C.create_string_buffer(int(old.smo_sizeof_state()))
    ocfg = C.create_string_buffer(int(old.smo_sizeof_config()))
    old.smo_default_config(ocfg)
    if old.smo_init_from_measurement(ost, ocfg, Yp) != 0:
        raise RuntimeError("old smo_init_from_measurement failed")

    def old_fn():
        rc = old.smo_run(ost, C.c_long(n), Up, Yp, None, None)
        if rc:
            raise RuntimeError(rc)
        return n
    return old_fn


def _python_steps(nd, dt: float, method: str, par, U, Y):
    """(numpy reference, CasADi Function call, the CasADi step): 500 steps per call from Python, each on its state."""
    n = len(U)
    ref = ReferenceObserver(nd, dt, method)
    s, ev = ref.init(*ref.guess(Y[0]), par)
    state = {"s": s, "ev": ev, "k": 0}
    m = 500

    def numpy_ref():
        for _ in range(m):
            k = state["k"] % n
            r = ref.step(state["s"], state["ev"], U[k], Y[k], par)
            state["s"], state["ev"], state["k"] = r["s_next"], r["ev_next"], state["k"] + 1
        return m

    f = build_functions(nd, dt, method)["smo_gen_step"]
    cs = {"s": s.copy(), "ev": ev.copy(), "k": 0}

    def casadi_py():
        for _ in range(m):
            k = cs["k"] % n
            r = f(cs["s"], cs["ev"], U[k], Y[k], par)
            cs["s"], cs["ev"], cs["k"] = np.asarray(r[0]).ravel(), np.asarray(r[1]).ravel(), cs["k"] + 1
        return m
    return numpy_ref, casadi_py, f


def _print_table(rows_out: list, nd, args, ops: int, old_measured: bool) -> None:
    """The table of steps per second of each implementation, relative to the C loop."""
    c_rate = rows_out[1][3]
    print(f"observer step, design {list(nd.order)}, h = {nd.h}, dt = {args.dt} s, {args.method}; "
          f"{ops} CasADi instructions per step; {platform.processor() or platform.machine()}, "
          f"python {platform.python_version()}; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    print(f"{'implementation':60s} {'steps':>10s} {'seconds':>8s} {'median steps/s':>15s} {'best':>10s} {'vs C':>8s}")
    for name, steps, sec, med, best in rows_out:
        print(f"{name:60s} {steps:10d} {sec:8.3f} {med:15.4g} {best:10.4g} {c_rate / med:7.2f}x")
    print("(steps/s of single passes over the recording: the median is the figure, the best the least disturbed pass; "
          f"target of smo_run >= 8e6 on the median: {'met' if c_rate >= 8e6 else 'not met'} here)")
    if not old_measured:
        print(f"(pre-hardening step not measured: git or revision {args.old_rev} unavailable)")


if __name__ == "__main__":
    sys.exit(main())
