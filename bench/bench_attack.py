"""Time the worst-case attack programs, the two solver paths side by side in one run.

    python bench/bench_attack.py [--horizon S] [--dt S] [--repeat R]

For each class (quantifiable, stealthy, nonstealthy) at the default window, the whole search of
``platoon_smo.attack.program.solve_class`` (every LP of the event-sample sweep), interleaved R times:

  1. ``solver="highs"`` (the default): one sparse LP per class, cut at the event sample, re-solved by HiGHS's
     simplex from the previous basis (platoon_smo.attack.sparse);
  2. ``solver="clarabel"`` (the reference path): the full-window programs in cvxpy, solved by Clarabel.

Figures: CPU (time.process_time, this process; both paths are single-threaded) and wall, median over the
repetitions (best in brackets); the agreement of the two optima (relative difference, REPORT_RTOL the rule of
platoon_smo.compare) and whether the two visited the same event samples.  Prints a table with the target
(<= 1.5 s per class) and writes bench/out/bench_attack.json.  Asserts nothing; not part of reports/.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--horizon", type=float, default=20.0, help="attack window [s] (default 20)")
    ap.add_argument("--dt", type=float, default=0.1, help="program step [s] (default 0.1)")
    ap.add_argument("--repeat", type=int, default=3, help="repetitions of each search (median, best)")
    a = ap.parse_args(argv)

    from platoon_smo.attack.envelope import threshold_envelope
    from platoon_smo.attack.program import ProgramSpec, solve_class
    from platoon_smo.common.numbers import REPORT_RTOL
    from platoon_smo.designer.numeric import numeric_design
    from platoon_smo.proofs.bounds import threshold_constants

    nd = numeric_design()
    thr = threshold_envelope(threshold_constants(nd))
    load0 = os.getloadavg()
    rows = []
    for cls in ("quantifiable", "stealthy", "nonstealthy"):
        figs = {"highs": [], "clarabel": []}
        res = {}
        for _ in range(a.repeat):
            for solver in figs:
                spec = ProgramSpec(cls, horizon=a.horizon, dt=a.dt, start=10.0, solver=solver)
                t0, c0 = time.perf_counter(), time.process_time()
                res[solver] = solve_class(nd, spec, thr)
                figs[solver].append((time.process_time() - c0, time.perf_counter() - t0))
        f, r = res["highs"], res["clarabel"]
        rel = abs(f.best.value - r.best.value) / max(abs(f.best.value), abs(r.best.value))
        row = {"class": cls, "LPs": len(f.sweep), "target_s": 1.5, "best_value_highs": f.best.value,
               "best_value_clarabel": r.best.value, "relative_difference": rel, "within_REPORT_RTOL": rel <= REPORT_RTOL,
               "same_event_samples": [s[:2] for s in f.sweep] == [s[:2] for s in r.sweep]}
        for solver, fs in figs.items():
            row[f"{solver}_cpu_s"] = statistics.median(c for c, _ in fs)
            row[f"{solver}_cpu_best_s"] = min(c for c, _ in fs)
            row[f"{solver}_wall_s"] = statistics.median(w for _, w in fs)
        rows.append(row)
        print(json.dumps(row), flush=True)
    load1 = os.getloadavg()
    out = Path(__file__).parent / "out"
    out.mkdir(exist_ok=True)
    (out / "bench_attack.json").write_text(json.dumps({"horizon": a.horizon, "dt": a.dt, "rows": rows,
                                                       "load": [load0, load1], "cpus": os.cpu_count()},
                                                      indent=1, sort_keys=True) + "\n")
    print(f"\nload average {load0[0]:.2f} at the start, {load1[0]:.2f} at the end, on {os.cpu_count()} CPUs")
    print(f"{'class':<14}{'LPs':>5}{'HiGHS CPU [s]':>15}{'Clarabel CPU [s]':>18}{'HiGHS wall [s]':>16}{'target':>8}"
          f"{'rel. diff':>11}  same samples")
    for r in rows:
        print(f"{r['class']:<14}{r['LPs']:>5}{r['highs_cpu_s']:>9.2f} ({r['highs_cpu_best_s']:.2f})"
              f"{r['clarabel_cpu_s']:>11.2f} ({r['clarabel_cpu_best_s']:.2f}){r['highs_wall_s']:>16.2f}{'<= 1.5':>8}"
              f"{r['relative_difference']:>11.1e}  {'yes' if r['same_event_samples'] else 'NO'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
