"""Benchmark of the campaign engine (platoon-smo campaign), side by side in one run.

1. The bare compiled loop of the detector the campaign runs (deploy "paper": the bundle's fault policy,
   ``CompiledLoop.run(detector="policy")``) on healthy runs (BLAS single-threaded, as on a worker), and next to it the
   raw step of ``platoon-smo simulate`` (``CompiledLoop.run``, deploy "legacy"): what the policy costs.
2. A worker's runs without Dask: ``platoon_smo.campaign.worker.run_one`` (world, attack, loop, outcomes)
   for the same runs, timed in interleaved pairs with 1. (the machine's load drifts), so that the median
   ratio is the per-run overhead the campaign adds to the bare loop.
3. The same campaign through Dask: an in-process LocalCluster with 1 and with 2 workers, and a
   ``dask scheduler`` plus one ``dask worker`` started as processes on 127.0.0.1.  For each: runs per
   second (while chunks were computed, and end to end with start-up, aggregation and figures), and
   the scheduling overhead 1 - sum(chunk compute time) / (wall time x worker threads).
4. An extrapolation to 10^6 runs (time per worker thread, and on 1 and 2 workers; the size of
   runs.parquet).

Usage: ``python bench/bench_campaign.py [--runs N] [--t-end S] [--repeat R]``.
Writes bench/out/bench_campaign.json (timings: not part of reports/).  The machine is shared: run it
on an otherwise idle machine, and read the CPU load printed next to the table.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

SPEC = """
[campaign]
seed = 1
doe = "sampled"
samples = {samples}
t_end = {t_end}
chunk = {chunk}

[sweep]
r_tau = {{range = [1.0, 1.2]}}
noise = {{range = [0.0, 1.0]}}

[[attack]]
class = "healthy"

[[attack]]
class = "step"
channel = "a"
magnitude = 1.0
onset = {onset}
"""


def _load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:  # pragma: no cover
        return "?"


def _scheduler(tmp: Path):
    """Start `dask scheduler` and one single-threaded `dask worker` on 127.0.0.1; returns (address, procs)."""
    dask = Path(sys.executable).with_name("dask")
    cmd = [str(dask)] if dask.exists() else [sys.executable, "-m", "dask"]
    sf = tmp / "scheduler.json"
    log = open(tmp / "dask.log", "w")
    # --no-dashboard still serves the HTTP routes: keep them on the loopback interface too
    sched = subprocess.Popen(cmd + ["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                    "--dashboard-address", "127.0.0.1:0", "--scheduler-file", str(sf)],
                             stdout=log, stderr=subprocess.STDOUT)
    t0 = time.monotonic()
    while not sf.exists() and time.monotonic() - t0 < 60:
        time.sleep(0.1)
    addr = json.loads(sf.read_text())["address"]
    worker = subprocess.Popen(cmd + ["worker", addr, "--nthreads", "1", "--nworkers", "1", "--no-dashboard",
                                     "--dashboard-address", "127.0.0.1:0", "--host", "127.0.0.1",
                                     "--memory-limit", "0"],
                              stdout=log, stderr=subprocess.STDOUT)
    return addr, [worker, sched]


def main() -> int:
    """Time the bare loop, run_one and the campaign engines; print the table and write the JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=48, help="sampled runs per attack (two attacks)")
    ap.add_argument("--t-end", type=float, default=30.0, help="horizon of each run [s]")
    ap.add_argument("--chunk", type=int, default=8, help="runs per Dask task")
    ap.add_argument("--repeat", type=int, default=7, help="interleaved (bare loop, run_one) timing pairs")
    ap.add_argument("--out", type=Path, default=Path(__file__).with_name("out") / "bench_campaign.json")
    a = ap.parse_args()

    from platoon_smo.campaign.spec import load_spec, params_fields, plan
    from platoon_smo.campaign.worker import WorkerSpec, loop_for, single_threaded_blas
    from platoon_smo.designer.params import load_params

    tmp = Path(tempfile.mkdtemp(prefix="bench_campaign_"))
    build = tmp / "build"
    spec_path = tmp / "bench.toml"
    spec_path.write_text(SPEC.format(samples=a.runs, t_end=a.t_end, chunk=a.chunk, onset=min(10.0, a.t_end / 2)))
    spec = load_spec(spec_path)
    table = plan(spec)
    n_runs = int(table["run"].size)
    P = load_params()
    ws = WorkerSpec(params_fields(P), spec.dt, spec.method, spec.t_end, 1, str(build))
    single_threaded_blas()  # as on a worker
    entry = loop_for(ws, "2134:3", "paper", P.tau)  # builds the library once
    K = ws.n_steps
    rows = [{k: v[i] for k, v in table.items()} for i in range(n_runs)]
    healthy = [r for r in rows if r["class"] == "healthy"][: max(a.repeat, 3)]
    results, ratio = _loop_pairs(ws, entry, healthy)
    results.update({"runs": n_runs, "t_end": a.t_end, "samples_per_run": K, "chunk": spec.chunk, "engines": {},
                    "load_before": _load()})
    print(f"load average before: {results['load_before']} (2 cores shared)")
    results["engines"] = _engines(spec, spec_path, tmp, build, n_runs)
    results["extrapolation_1e6"] = _extrapolation(results["engines"], n_runs)
    _print_results(results, ratio, a.t_end, K, spec.chunk, n_runs)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(results, indent=1, sort_keys=True) + "\n")
    print(f"-> {a.out}")
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


def _loop_pairs(ws, entry, healthy: list) -> tuple[dict, float]:
    """The bare loop (policy, raw step) and run_one interleaved on the same healthy runs, and their median ratio."""
    from platoon_smo.campaign.worker import _inputs, run_one, world_params
    from platoon_smo.simulation.plant import build_platoon

    K = ws.n_steps
    run_one(ws, healthy[0])  # warm
    bare, raw, direct, inside = [], [], [], []
    for r in healthy:
        world = world_params(entry, r["r_tau"], r["noise"])
        pl = build_platoon(world, int(r["vehicles"]), ws.dt)
        inp = _inputs(ws, np.zeros(K), np.zeros((K, 4)), int(r["seed"]), world.zeta_bar, float(r["leader"]))
        t0 = time.perf_counter()
        entry.loop.run(pl, inp, detector="policy", start=r["start"])  # the detector of deploy "paper" (the spec's)
        bare.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        entry.loop.run(pl, inp)  # the raw step (deploy "legacy", platoon-smo simulate)
        raw.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        _, s_in = run_one(ws, r)
        direct.append(time.perf_counter() - t0)
        inside.append(s_in)
    bare_s, raw_s, direct_s, loop_in = (float(np.median(x)) for x in (bare, raw, direct, inside))
    ratio = float(np.median(np.array(direct) / np.array(bare)))
    return {"bare_loop_s": bare_s, "bare_raw_step_loop_s": raw_s,
            "policy_vs_raw_step": float(np.median(np.array(bare) / np.array(raw))),
            "run_one_s": direct_s, "loop_inside_run_one_s": loop_in,
            "overhead_vs_bare": ratio - 1.0, "pairs": len(healthy)}, ratio


def _engines(spec, spec_path: Path, tmp: Path, build: Path, n_runs: int) -> dict:
    """The campaign through each engine (local cluster of 1 and 2 workers, a scheduler process): its timings."""
    from platoon_smo.campaign.engine import run_campaign
    from platoon_smo.campaign.worker import clear_cache

    engines = [("local, 1 worker", {"workers": 1}), ("local, 2 workers", {"workers": 2}),
               ("scheduler + 1 worker process (127.0.0.1)", None)]
    results, procs = {}, []
    try:
        for name, kw in engines:
            clear_cache()
            if kw is None:
                addr, procs = _scheduler(tmp)
                kw = {"scheduler": addr}
            out = tmp / name.split(",")[0].replace(" ", "_") / name.replace(" ", "_").replace(",", "")
            t0 = time.perf_counter()
            res = run_campaign(spec, out, spec_path.read_text(), build_dir=build, progress=False, **kw)
            total = time.perf_counter() - t0
            th = max(res.threads, 1)
            eff = res.compute_seconds / (res.cluster_seconds * th)
            results[name] = {
                "threads": th, "cluster_s": res.cluster_seconds, "total_s": total,
                "runs_per_s": n_runs / res.cluster_seconds, "runs_per_s_end_to_end": n_runs / total,
                "compute_s": res.compute_seconds, "scheduling_overhead": 1.0 - eff,
                "per_task_overhead_s": (res.cluster_seconds * th - res.compute_seconds) / res.chunks,
                "runs_parquet_bytes": (out / "runs.parquet").stat().st_size, "load_after": _load()}
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
    return results


def _extrapolation(engines: dict, n_runs: int) -> dict:
    """10^6 runs: time per worker thread and on 1 and 2 workers, and the size of runs.parquet."""
    per_run_thread = min(e["cluster_s"] * e["threads"] / n_runs for e in engines.values())
    pq_bytes = max(e["runs_parquet_bytes"] for e in engines.values()) / n_runs
    return {
        "per_run_per_thread_s": per_run_thread,
        "hours_on_1_worker": 1e6 / engines["local, 1 worker"]["runs_per_s"] / 3600,
        "hours_on_2_workers": 1e6 / engines["local, 2 workers"]["runs_per_s"] / 3600,
        "core_hours": 1e6 * per_run_thread / 3600,
        "runs_parquet_MB": 1e6 * pq_bytes / 1e6, "run_table_MB": 1e6 * 18 * 8 / 1e6}


def _print_results(results: dict, ratio: float, t_end: float, K: int, chunk: int, n_runs: int) -> None:
    """The table of the loop, run_one and the engines, and the extrapolation."""
    bare_s, raw_s, direct_s = results["bare_loop_s"], results["bare_raw_step_loop_s"], results["run_one_s"]
    print()
    print(f"one run: {t_end:g} s drive, {K} samples, 2 cars, chunk = {chunk}, {n_runs} runs")
    print(f"{'':44s} {'s/run':>8s} {'runs/s':>8s} {'vs bare':>8s}")
    print(f"{'bare compiled loop, policy detector':44s} {bare_s:8.3f} {1 / bare_s:8.2f} {'1.00':>8s}")
    print(f"{'bare compiled loop, raw step (run)':44s} {raw_s:8.3f} {1 / raw_s:8.2f} {raw_s / bare_s:8.2f}")
    print(f"{'worker run_one, no Dask':44s} {direct_s:8.3f} {1 / direct_s:8.2f} {ratio:8.2f}  (median of "
          f"{results['pairs']} interleaved pairs)")
    print()
    print(f"{'engine':44s} {'runs/s':>8s} {'e2e':>8s} {'sched %':>8s} {'ms/task':>8s} {'load':>16s}")
    for name, e in results["engines"].items():
        print(f"{name:44s} {e['runs_per_s']:8.2f} {e['runs_per_s_end_to_end']:8.2f} "
              f"{100 * e['scheduling_overhead']:8.1f} {1e3 * e['per_task_overhead_s']:8.1f} {e['load_after']:>16s}"
              f"  {'< 5 %' if e['scheduling_overhead'] < 0.05 else '>= 5 % (target: < 5 %)'}")
    x = results["extrapolation_1e6"]
    print()
    print(f"10^6 runs: {x['core_hours']:.1f} worker-thread hours ({x['per_run_per_thread_s']:.3f} s per run and "
          f"thread); {x['hours_on_1_worker']:.1f} h on 1 worker, {x['hours_on_2_workers']:.1f} h on 2; "
          f"runs.parquet ~{x['runs_parquet_MB']:.0f} MB, run table in memory ~{x['run_table_MB']:.0f} MB")


if __name__ == "__main__":
    sys.exit(main())
