"""Time the worst-case attack programs (issue 6), side by side in one run.

    python bench/bench_attack.py [--horizon S] [--dt S] [--repeat R]

For each class (quantifiable, stealthy, nonstealthy) at the default horizon:
  1. the whole search of ``platoon_smo.attack.program.solve_class`` (all LPs of the event-sample sweep);
  2. one ``min_gap`` LP at the last sample, through cvxpy with Clarabel (parameters re-set, so cvxpy
     reuses its compiled problem), against the same LP through cvxpy with SciPy's HiGHS when
     available, and the agreement of their optima.
Prints a table with the target of issue 13 (whole search <= 1.5 s per class) and writes
bench/out/bench_attack.json. Asserts nothing; not part of reports/.

Why the target is not met by solving the LPs in parallel: Clarabel (through cvxpy's solver cache)
returns bit-different solutions for the first solve of a problem (a new solver) and for later ones
(an updated solver), and an updated solver keeps the settings of an earlier retry; a worker process
would need to reproduce both to give the serial results exactly.  The column ``fresh = updated`` shows
the first on one LP.  The column ``history-free`` shows what a worker would not need: an updated solve
of the last sample gives the same bits after the solves of samples N/4 and N/2 as after the solve of
N/2 alone (the data of the earlier solves leave no trace; only "fresh or updated" and the settings do).
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--horizon", type=float, default=20.0, help="attack window [s] (default 20)")
    ap.add_argument("--dt", type=float, default=0.1, help="program step [s] (default 0.1)")
    ap.add_argument("--repeat", type=int, default=3, help="repetitions of the single LP (best of)")
    a = ap.parse_args(argv)

    import cvxpy as cp
    import numpy as np

    from platoon_smo.attack.envelope import threshold_envelope
    from platoon_smo.attack.model import build_model, discretise
    from platoon_smo.attack.program import AttackPrograms, ProgramSpec, healthy_start, solve_class
    from platoon_smo.designer.numeric import numeric_design
    from platoon_smo.proofs.bounds import threshold_constants

    nd = numeric_design()
    thr = threshold_envelope(threshold_constants(nd))
    rows = []
    for cls in ("quantifiable", "stealthy", "nonstealthy"):
        spec = ProgramSpec(cls, horizon=a.horizon, dt=a.dt, start=10.0)
        t0, c0 = time.perf_counter(), time.process_time()
        cr = solve_class(nd, spec, thr)
        t_search, c_search = time.perf_counter() - t0, time.process_time() - c0
        disc = discretise(build_model(nd, cls), spec.dt)
        progs = AttackPrograms(disc, healthy_start(disc, spec), spec, thr)
        fresh = progs.solve("min_gap", spec.N)  # compile once (a new Clarabel solver)
        hist = []  # the last sample on an updated solver, after different earlier data
        for ks in ((spec.N // 4, spec.N // 2), (spec.N // 2,)):
            p2 = AttackPrograms(disc, healthy_start(disc, spec), spec, thr)
            for k in ks:
                p2.solve("min_gap", max(1, k))
            hist.append(p2.solve("min_gap", spec.N).W)
        best = float("inf")
        for _ in range(a.repeat):
            t0 = time.perf_counter()
            sol = progs.solve("min_gap", spec.N)
            best = min(best, time.perf_counter() - t0)
        row = {"class": cls, "LPs_in_search": len(cr.sweep), "search_s": round(t_search, 3),
               "search_cpu_s": round(c_search, 3), "target_s": 1.5,
               "fresh_equals_updated": bool(np.array_equal(fresh.W, sol.W)),
               "updated_history_free": bool(np.array_equal(hist[0], hist[1]) and np.array_equal(hist[0], sol.W)),
               "one_LP_clarabel_s": round(best, 4), "one_LP_value_clarabel": sol.value,
               "variables": int(sum(v.size for v in progs.p_gap.variables())),
               "constraints": int(sum(c.size for c in progs.p_gap.constraints))}
        if "SCIPY" in cp.installed_solvers():
            best_h = float("inf")
            for _ in range(a.repeat):
                t0 = time.perf_counter()
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    progs.p_gap.solve(solver=cp.SCIPY, scipy_options={"method": "highs"})
                best_h = min(best_h, time.perf_counter() - t0)
            row.update({"one_LP_highs_s": round(best_h, 4), "one_LP_value_highs": float(progs.p_gap.value),
                        "highs_status": progs.p_gap.status})
        rows.append(row)
        print(json.dumps(row), flush=True)
    out = Path(__file__).parent / "out"
    out.mkdir(exist_ok=True)
    (out / "bench_attack.json").write_text(json.dumps({"horizon": a.horizon, "dt": a.dt, "rows": rows},
                                                      indent=1, sort_keys=True) + "\n")
    print(f"\n{'class':<14}{'LPs':>5}{'search [s]':>12}{'CPU [s]':>9}{'target':>8}{'1 LP Clarabel [s]':>19}"
          f"{'1 LP HiGHS [s]':>16}  fresh = updated  history-free")
    for r in rows:
        print(f"{r['class']:<14}{r['LPs_in_search']:>5}{r['search_s']:>12.2f}{r['search_cpu_s']:>9.2f}"
              f"{'<= 1.5':>8}{r['one_LP_clarabel_s']:>19.4f}{r.get('one_LP_highs_s', float('nan')):>16.4f}"
              f"  {'yes' if r['fresh_equals_updated'] else 'no (bits differ)':<15}  "
              f"{'yes' if r['updated_history_free'] else 'no (bits differ)'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
