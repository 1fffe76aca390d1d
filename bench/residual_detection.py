"""Detection, false alarms and cost of the parity residuals (``codegen --residuals on``) against the SMO alone.

    /work/venv/bin/python bench/residual_detection.py [--seeds N] [--healthy-seeds N] [--out FILE.json]

1. Builds two bundles of the paper's design in a temporary directory: the default one (SMO alone) and one
   with ``residuals=True``; compiles each bundle's libsmo.so with its own Makefile.
2. Records closed-loop runs of the paper's scenario with the simulation's compiled loop (the default
   bundle's SMO in the loop: a detector does not feed back, so the recording is the same whichever
   detector listens), noise of the campaign's kind (uniform, seeded, per sample; simulation/noise.py).
3. Replays each recording through the residual bundle's ``smo_update`` (the fault policy; started with
   ``smo_init_from_measurement`` at the first sample, as smo_replay) and reads ``alarm_mask``: bits
   0..p-1 are the SMO's channels, bits 16.. the residuals.
   - detection: steps at onset 10 s of u_prev (1, 2 m/s^2), gap (2, 5 m), rel_speed (0.5, 1 m/s),
     v (0.5 m/s), a (1 m/s^2), noise at Table 1's bounds, ``--seeds`` seeds each, 20 s runs;
   - false alarms: 60 s healthy runs: uniform noise at the bounds (``--healthy-seeds`` seeds), a leader
     manoeuvre (car 0's engine input 1 m/s^2 sin(2 pi t / 20 s), as the campaign's ``leader`` knob) with that
     noise, and biased noise inside the bounds: a constant offset at +-zeta_bar on each channel alone and
     on all channels at once (noise-free run plus the offset), and half the bound as offset plus half as
     uniform noise.
4. Cost: ``smo_run_update`` without outputs on a recorded healthy 60 s input, both libraries in this
   process, interleaved (3 rounds, best of each), ns per step.
Prints tables; asserts nothing.
"""

from __future__ import annotations

import argparse
import ctypes as C
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from platoon_smo.codegen.bundle import write_bundle  # noqa: E402
from platoon_smo.designer.numeric import numeric_design  # noqa: E402
from platoon_smo.designer.params import load_params  # noqa: E402
from platoon_smo.simulation.driver import build_driver  # noqa: E402
from platoon_smo.simulation.loop import LoopInputs, measurement_zeta_bar  # noqa: E402
from platoon_smo.simulation.plant import build_platoon  # noqa: E402

__all__ = ["main"]

ONSET = 10.0
STEPS = [("u_prev", 1.0), ("u_prev", 2.0), ("gap", 2.0), ("gap", 5.0), ("rel_speed", 0.5), ("rel_speed", 1.0),
         ("v", 0.5), ("a", 1.0)]
COLS = {"gap": 0, "rel_speed": 1, "v": 2, "a": 3}
RES_SHIFT = 16


class Bundle:
    """A compiled bundle's libsmo.so with opaque state/config buffers and the output struct from its dims."""

    def __init__(self, d: Path, residual_names=()):
        subprocess.run(["make", "-s", "-C", str(d), "libsmo.so"], check=True, capture_output=True)
        self.lib = lib = C.CDLL(str(d / "libsmo.so"))
        dims = (C.c_int * 10)()
        lib.smo_dims(dims)
        P, NX, ND = dims[0], dims[2], dims[4]
        self.P = P
        nres = len(residual_names)
        dbl, i32, i64 = C.c_double, C.c_int, C.c_int64
        fields = [("t", dbl), ("y", dbl * P), ("e_y", dbl * P), ("nu", dbl * P), ("nu_fil", dbl * P),
                  ("threshold", dbl * P), ("threshold_lo", dbl * P), ("estimate", dbl * ND), ("xhat", dbl * NX),
                  ("k", i64), ("alarm", i32), ("alarm_mask", i32), ("alarm_raw", i32), ("alarm_mask_raw", i32),
                  ("phase", i32), ("events", i32)]
        if nres:
            fields += [("residual_armed", i32), ("residual_pad", i32), ("residual", dbl * nres),
                       ("residual_threshold", dbl * nres)]
        self.Output = type("Output", (C.Structure,), {"_fields_": fields})
        lib.smo_sizeof_output.restype = C.c_size_t
        lib.smo_sizeof_state.restype = C.c_size_t
        lib.smo_sizeof_config.restype = C.c_size_t
        if lib.smo_sizeof_output() != C.sizeof(self.Output):
            raise RuntimeError(f"output struct size {lib.smo_sizeof_output()} != {C.sizeof(self.Output)}")
        self.cfg = C.create_string_buffer(lib.smo_sizeof_config())
        self.st = C.create_string_buffer(lib.smo_sizeof_state())
        lib.smo_default_config(self.cfg)
        lib.smo_run_update.argtypes = [C.c_void_p, C.c_long, C.c_void_p, C.c_void_p, C.c_void_p, C.c_void_p]

    def start(self, y0: np.ndarray) -> None:
        rc = self.lib.smo_init_from_measurement(self.st, self.cfg, np.ascontiguousarray(y0).ctypes.data_as(C.c_void_p))
        if rc != 0:
            raise RuntimeError(f"smo_init_from_measurement: {rc}")

    def run(self, u: np.ndarray, y: np.ndarray, chunk: int = 20000, outputs: bool = True):
        """alarm_mask per sample (int32), or None without outputs."""
        K = len(u)
        u = np.ascontiguousarray(u, dtype=float)
        y = np.ascontiguousarray(y, dtype=float)
        masks = np.zeros(K, dtype=np.int32) if outputs else None
        out = (self.Output * chunk)() if outputs else None
        done = C.c_long(0)
        for k0 in range(0, K, chunk):
            n = min(chunk, K - k0)
            rc = self.lib.smo_run_update(self.st, n, u[k0:].ctypes.data, y[k0:].ctypes.data,
                                         C.addressof(out) if outputs else None, C.byref(done))
            if rc != 0:
                raise RuntimeError(f"smo_run_update: {rc} at {k0 + done.value}")
            if outputs:
                arr = np.frombuffer(out, dtype=np.dtype({"names": ["m"], "formats": ["<i4"],
                                                          "offsets": [self.Output.alarm_mask.offset],
                                                          "itemsize": C.sizeof(self.Output)}), count=n)
                masks[k0:k0 + n] = arr["m"]
        return masks


def record(loop, platoon, params, nd, K, seed, noise, du=None, dy=None, leader=0.0):
    """(u_a (K, 2), y_meas (K, 4)) of one closed-loop run on link 1."""
    zb = measurement_zeta_bar(nd, params.zeta_bar) * noise
    d = np.zeros(K)
    if leader:
        d = leader * np.sin(2 * np.pi * np.arange(K) * params.dt / 20.0)
    inp = LoopInputs(K, 1, np.zeros(K) if du is None else du, np.zeros((K, 4)) if dy is None else dy,
                     0 if leader else -1, d, seed, 1, zb)
    res = loop.run(platoon, inp)
    u = np.stack([res.u_recv, res.pair[:, 1, 3]], axis=1)
    return u, np.array(res.y_meas)


def first(mask_bits, k0):
    idx = np.nonzero(mask_bits[k0:])[0]
    return None if idx.size == 0 else int(idx[0])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10, help="seeds per attack step (default 10)")
    ap.add_argument("--healthy-seeds", type=int, default=24, help="healthy seeds at the noise bound (default 24)")
    ap.add_argument("--out", type=Path, default=None, help="write the results as JSON")
    ap.add_argument("--cost-only", action="store_true", help="only the cost (one healthy recording)")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds of the cost measurement (default 3)")
    ap.add_argument("--keep", type=Path, default=None, help="copy the two bundles into this directory")
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="residual_bench_"))
    try:
        return _main(args, tmp)
    finally:
        if args.keep:
            shutil.copytree(tmp, args.keep, dirs_exist_ok=True)
        shutil.rmtree(tmp, ignore_errors=True)


def _main(args, tmp: Path) -> int:
    """Build both bundles, then measure detection, false alarms and cost (or the cost alone)."""
    params = load_params()
    nd = numeric_design(params=params)
    dt = params.dt
    print("building bundles (off, on) ...", flush=True)
    write_bundle(nd, tmp / "off", example=True)
    summary = write_bundle(nd, tmp / "on", example=True, residuals=True)
    names = [r["name"] for r in summary["residuals"]["residuals"]]
    off, on = Bundle(tmp / "off"), Bundle(tmp / "on", names)
    loop = build_driver(nd)
    platoon = build_platoon(params)
    rig = _Rig(loop, platoon, params, nd, on, names)
    results = {"residuals": summary["residuals"], "detection": [], "healthy": [], "cost": {}}

    if args.cost_only:
        K = int(round(60.0 / dt))
        u, y = record(loop, platoon, params, nd, K, 1, 1.0)
        _cost(off, on, u, y, args.rounds, results)
        if args.out:
            args.out.write_text(json.dumps(results, indent=1, default=float))
        return 0

    results["detection"] = _detection(rig, args.seeds)
    results["healthy"], keep_u, keep_y = _false_alarms(rig, args.healthy_seeds)
    _cost(off, on, keep_u, keep_y, args.rounds, results)
    if args.out:
        args.out.write_text(json.dumps(results, indent=1, default=float))
    return 0


class _Rig:
    """The compiled loop that records, the residual bundle that replays, and the alarm bits of each detector."""

    def __init__(self, loop, platoon, params, nd, on: Bundle, names: list):
        self.loop, self.platoon, self.params, self.nd, self.on, self.names = loop, platoon, params, nd, on, names
        self.res_mask = sum(1 << (RES_SHIFT + r) for r in range(len(names)))
        self.smo_mask = (1 << on.P) - 1

    def record(self, K, seed, noise, du=None, dy=None, leader=0.0):
        """(u, y) of a closed-loop recording (:func:`record`)."""
        return record(self.loop, self.platoon, self.params, self.nd, K, seed, noise, du, dy, leader=leader)


def _detection(rig: _Rig, seeds: int) -> list[dict]:
    """Steps at ONSET of each of STEPS: P(detect) and delay of the residuals and the SMO; prints the table."""
    dt = rig.params.dt
    K = int(round(20.0 / dt))
    k_on = int(round(ONSET / dt))
    print("\ndetection: step at 10 s, noise uniform at zeta_bar; delay of the first alarm after the onset [s]")
    print("| attack | size | runs | residual P(detect) | residual delay median [min, max] | by residual | "
          "SMO P(detect) | SMO delay median | alarms before onset |")
    print("|---|---|---|---|---|---|---|---|---|")
    rows = []
    for direction, size in STEPS:
        delays, smo_delays, pre, which = [], [], 0, {}
        for seed in range(1, seeds + 1):
            du = np.zeros(K)
            dy = np.zeros((K, 4))
            if direction == "u_prev":
                du[k_on:] = size
            else:
                dy[k_on:, COLS[direction]] = size
            u, y = rig.record(K, seed, 1.0, du, dy)
            rig.on.start(y[0])
            m = rig.on.run(u, y)
            if np.any(m[:k_on] & rig.res_mask):
                pre += 1
            kr = first(m & rig.res_mask, k_on)
            ks = first(m & rig.smo_mask, k_on)
            if kr is not None:
                delays.append(kr * dt)
                bits = int(m[k_on + kr]) >> RES_SHIFT
                for r, nm in enumerate(rig.names):
                    if bits >> r & 1:
                        which[nm] = which.get(nm, 0) + 1
            if ks is not None:
                smo_delays.append(ks * dt)
        n = seeds
        rows.append({"attack": direction, "size": size, "runs": n, "residual_detected": len(delays),
                     "residual_delay": delays, "smo_detected": len(smo_delays), "smo_delay": smo_delays,
                     "pre_onset_alarms": pre, "first_bits": which})
        dl = (f"{np.median(delays):.3g} [{min(delays):.3g}, {max(delays):.3g}]" if delays else "-")
        sd = f"{np.median(smo_delays):.3g}" if smo_delays else "-"
        print(f"| {direction} | {size:g} | {n} | {len(delays)}/{n} | {dl} | "
              f"{', '.join(f'{k} {v}' for k, v in sorted(which.items()))} | {len(smo_delays)}/{n} | {sd} | {pre} |",
              flush=True)
    return rows


def _healthy_cases(nd, params, healthy_seeds: int) -> list[tuple]:
    """The healthy kinds (kind, seed, noise, offset, leader): noise at the bounds, a leader manoeuvre, biased noise."""
    zb = measurement_zeta_bar(nd, params.zeta_bar)
    cases = [("uniform at bound", s, 1.0, None, 0.0) for s in range(1, healthy_seeds + 1)]
    cases += [("uniform at bound, leader 1 m/s^2 sine", s, 1.0, None, 1.0) for s in range(1, 7)]
    for c in range(4):
        for sgn in (+1, -1):
            off_c = np.zeros(4)
            off_c[c] = sgn * zb[c]
            cases.append((f"offset {'+' if sgn > 0 else '-'}zeta_bar on {list(COLS)[c]}", 1, 0.0, off_c, 0.0))
    for sgn in (+1, -1):
        cases.append((f"offset {'+' if sgn > 0 else '-'}zeta_bar on all", 1, 0.0, sgn * zb, 0.0))
        cases.append((f"offset {'+' if sgn > 0 else '-'}zeta_bar/2 on all + uniform zeta_bar/2", 2, 0.5,
                      sgn * zb / 2, 0.0))
    return cases


def _false_alarms(rig: _Rig, healthy_seeds: int):
    """60 s healthy runs of each kind: the alarms of the residuals and the SMO; (rows, u and y of the first run)."""
    K = int(round(60.0 / rig.params.dt))
    cases = _healthy_cases(rig.nd, rig.params, healthy_seeds)
    print("\nfalse alarms: 60 s healthy runs (alarm at any sample after the start)")
    print("| healthy kind | runs | residual alarms | SMO alarms | largest |r|/thr |")
    print("|---|---|---|---|---|")
    agg = {}
    keep_u = keep_y = None
    for kind, seed, noise, offset, leader in cases:
        u, y = rig.record(K, seed, noise, leader=leader)
        if offset is not None:
            y = y + offset[None, :]
        if keep_u is None:
            keep_u, keep_y = u, y
        rig.on.start(y[0])
        m = rig.on.run(u, y)
        ratio = _max_ratio(rig.on, u, y, len(rig.names))
        a = agg.setdefault(kind, [0, 0, 0, 0.0])
        a[0] += 1
        a[1] += int(np.any(m & rig.res_mask))
        a[2] += int(np.any(m & rig.smo_mask))
        a[3] = max(a[3], ratio)
    rows = []
    for kind, (n, nr, ns, ratio) in agg.items():
        rows.append({"kind": kind, "runs": n, "residual_alarms": nr, "smo_alarms": ns, "max_ratio": ratio})
        print(f"| {kind} | {n} | {nr} | {ns} | {ratio:.3f} |", flush=True)
    return rows, keep_u, keep_y


def _cost(off: Bundle, on: Bundle, u, y, rounds: int, results: dict) -> None:
    """smo_run_update without outputs over the recording, both bundles interleaved, best of ``rounds``."""
    print(f"\ncost: smo_run_update without outputs, {len(u)} samples of a healthy recording, best of {rounds} "
          "interleaved rounds")
    best = {"off": np.inf, "on": np.inf}
    for _ in range(rounds):
        for nm, b in (("off", off), ("on", on)):
            b.start(y[0])
            t0 = time.perf_counter()
            b.run(u, y, chunk=len(u), outputs=False)
            best[nm] = min(best[nm], (time.perf_counter() - t0) / len(u) * 1e9)
    results["cost"] = {"ns_per_step_smo": best["off"], "ns_per_step_smo_and_residuals": best["on"],
                       "ratio": best["on"] / best["off"], "rounds": rounds}
    print(f"| bundle | ns/step |\n|---|---|\n| SMO alone (default) | {best['off']:.0f} |\n"
          f"| SMO + residuals | {best['on']:.0f} |\n| ratio | {best['on'] / best['off']:.2f} |")


def _max_ratio(b: Bundle, u, y, nres: int) -> float:
    """Largest |r| / thr over the run (from the outputs at each block end)."""
    b.start(y[0])
    K = len(u)
    chunk = 20000
    out = (b.Output * chunk)()
    done = C.c_long(0)
    best = 0.0
    for k0 in range(0, K, chunk):
        n = min(chunk, K - k0)
        b.lib.smo_run_update(b.st, n, u[k0:].ctypes.data, y[k0:].ctypes.data, C.addressof(out), C.byref(done))
        r = np.array([[o.residual[i] for i in range(nres)] for o in out[:n:100]])
        t = np.array([[o.residual_threshold[i] for i in range(nres)] for o in out[:n:100]])
        with np.errstate(invalid="ignore"):
            q = np.abs(r) / t
        if np.any(np.isfinite(q)):
            best = max(best, float(np.nanmax(q)))
    return best


if __name__ == "__main__":
    sys.exit(main())
