"""Every row of the README's speed table, the new code beside the old one in one run, with the target of each.

    python bench/bench_pipeline.py [--rows help,enumerate,verify,c_step,closed_loop,attack,report,tests]
                                   [--repeat R] [--baseline REV] [--baseline-c REV]

Each row runs the same work on two trees: the working tree (``new``, as installed) and an old revision
(``old``, exported with ``git archive`` and laid out as the ``platoon_smo`` package by bench/_baseline.py;
nothing is installed), interleaved old, new, old, new ... so that machine noise hits both alike.  Every
command writes into a fresh temporary directory, never into reports/.  Old revisions:

* ``--baseline`` (default BASELINE): the command rows help, enumerate, verify, report, tests;
* ``--baseline-c`` (default BASELINE_C, by default the same tree): the rows
  c_step (steps/s of smo_run in a C loop, no outputs; new also with the opt-in ``make native`` library),
  closed_loop (the paper's 60 s at dt = 1e-4 s, two cars, healthy, one sim_run call) and attack
  (``attack --class all --no-resim``; new with its default --jobs).

Figures: CPU = user + system time of the command and every process it waited for (resource.getrusage
of the children), wall = elapsed time; c_step is the median rate of single passes over the recording in
each repetition, closed_loop the best wall of three runs inside each repetition.  The table gives the
median over the repetitions (min or best in brackets), the target and whether the new median meets it.
Outputs of the two trees are compared: the files of a command by the rules of ``platoon_smo.compare``
(manifest.json excepted: it records the arguments; the attack solver's name and settings excepted:
SOLVER_KEYS), and for c_step / closed_loop a SHA-256 of the outputs and the final state (bit for bit).
``report`` and ``tests`` are not in the default rows (they
take minutes).  Both trees are byte-compiled first (as ``pip install`` does), so that a machine with
PYTHONDONTWRITEBYTECODE set does not count a compile of every imported module in each run.  Asserts nothing;
writes bench/out/bench_pipeline.json.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shlex
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _baseline import ROOT, materialise, rev_of, tree_env  # noqa: E402

#: main at the start of the round that made attack, report and the tests fast enough to iterate: the default "old"
#: side of the command rows
BASELINE = "67e9e19"
#: the default "old" side of c_step, closed_loop and attack (a separate flag: the C rows can be held against another tree)
BASELINE_C = BASELINE

#: row -> (what, target value, unit, measure): measure "cpu" or "wall"
ROWS = {
    "help": ("platoon-smo --help", 0.5, "s wall", "wall"),
    "enumerate": ("platoon-smo enumerate (120 designs, exact)", 2.0, "s CPU", "cpu"),
    "enumerate_no_accel": ("platoon-smo enumerate --params examples/no_accel.toml (24 designs)", None, "s CPU", "cpu"),
    "verify": ("platoon-smo verify", 10.0, "s wall", "wall"),
    "c_step": ("C observer step (smo_run, no outputs)", 8e6, "steps/s", "rate"),
    "closed_loop": ("60 s closed loop at 10 kHz (2 cars)", 0.15, "s wall", "wall"),
    "attack": ("platoon-smo attack --class all --no-resim (3 classes)", 3 * 1.5, "s wall", "wall"),
    "report": ("platoon-smo report (new: --jobs 2)", 60.0, "s wall", "wall"),
    "tests": ("test suite: the README command's pytest part, on both trees", 120.0, "s wall", "wall"),
}
DEFAULT_ROWS = ("help", "enumerate", "enumerate_no_accel", "verify", "c_step", "closed_loop", "attack")
#: rows measured against --baseline-c
C_ROWS = ("c_step", "closed_loop", "attack")

#: c_step: bundle of the chosen design at dt = 1e-4 s, rk4; the example recording through smo_run
_C_STEP = r"""
import hashlib, json, subprocess, sys, tempfile, time, ctypes as C
from pathlib import Path
import numpy as np
from platoon_smo.codegen.binding import Observer
from platoon_smo.codegen.bundle import write_bundle
from platoon_smo.designer.numeric import numeric_design
seconds = float(sys.argv[1])
with tempfile.TemporaryDirectory() as tmp:
    write_bundle(numeric_design(), tmp, dt=1e-4, method="rk4")
    rows = np.loadtxt(Path(tmp) / "example_input.csv", delimiter=",", skiprows=1)
    U, Y = np.ascontiguousarray(rows[:, 1:3]), np.ascontiguousarray(rows[:, 3:])
    n = len(U)
    libs = {"portable": "libsmo.so"}
    subprocess.run(["make", "-s", "-C", tmp, "libsmo.so"], check=True, capture_output=True)
    if "native:" in (Path(tmp) / "Makefile").read_text():
        subprocess.run(["make", "-s", "-C", tmp, "native"], check=True, capture_output=True)
        libs["native"] = "libsmo_native.so"
    res = {}
    dp = C.POINTER(C.c_double)
    for name, lib in libs.items():
        obs = Observer(Path(tmp) / lib)
        obs.init(y_meas=Y[0])
        out = obs.run(U, Y)  # the outputs and the final state of one pass, for the bit-for-bit comparison
        s, ev = obs.get_internal()
        h = hashlib.sha256()
        for a in (out["nu_fil"], out["threshold"], out["threshold_lo"], out["estimate"], out["alarm"], s, ev):
            h.update(np.ascontiguousarray(a).tobytes())
        Up, Yp = U.ctypes.data_as(dp), Y.ctypes.data_as(dp)
        rates, t_end = [], time.perf_counter() + seconds
        while time.perf_counter() < t_end or len(rates) < 5:
            t0 = time.perf_counter()
            if obs.lib.smo_run(obs._state, n, Up, Yp, None, None):
                raise RuntimeError("smo_run failed")
            rates.append(n / (time.perf_counter() - t0))
        rates.sort()
        res[name] = {"rate": rates[len(rates) // 2], "best_pass": rates[-1], "sha256": h.hexdigest()}
print(json.dumps(res))
"""

#: closed_loop: the paper's 60 s, healthy, two cars, as bench/bench_simulation.py
_CLOSED_LOOP = r"""
import hashlib, json, tempfile, time
import numpy as np
from platoon_smo.designer.numeric import numeric_design
from platoon_smo.designer.params import load_params
from platoon_smo.simulation.driver import build_driver
from platoon_smo.simulation.loop import LoopInputs
from platoon_smo.simulation.plant import build_platoon
P = load_params()
with tempfile.TemporaryDirectory() as build:
    loop = build_driver(numeric_design(params=P), build_root=build)
    pl = build_platoon(P, 2)
    K = int(round(P.t_end / P.dt))
    inp = LoopInputs(K, 1, np.zeros(K), np.zeros((K, 4)), -1, np.zeros(K), P.seed, 1, np.array(P.zeta_bar), 100)
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        r = loop.run(pl, inp)
        best = min(best, time.perf_counter() - t0)
    h = hashlib.sha256()
    for a in (r.y_meas, r.nu_fil, r.threshold, r.threshold_lo, r.estimate, r.alarm, r.states):
        h.update(np.ascontiguousarray(a).tobytes())
print(json.dumps({"portable": {"wall": best, "samples": K, "sha256": h.hexdigest()}}))
"""


def _argv(row: str, out: Path, side: str) -> list[str]:
    py = [sys.executable, "-m", "platoon_smo"]
    if row == "help":
        return py + ["--help"]
    if row == "enumerate":
        return py + ["enumerate", "--out", str(out)]
    if row == "enumerate_no_accel":
        return py + ["enumerate", "--params", str(ROOT / "examples" / "no_accel.toml"), "--out", str(out)]
    if row == "verify":
        return py + ["verify", "--out", str(out)]
    if row == "attack":
        return py + ["attack", "--class", "all", "--no-resim", "--out", str(out)]
    if row == "report":
        return py + ["report", "--out", str(out)] + (["--jobs", "2"] if side == "new" else [])
    if row == "tests":
        args = _readme_pytest_args(ROOT)  # the same command on both trees (old: its own tests and markers)
        return [sys.executable, "-m", "pytest", *args, "-p", "no:cacheprovider"]
    raise ValueError(row)


def _compile_bytecode(trees) -> None:
    """Byte-compile every side's package once, as ``pip install`` does: with PYTHONDONTWRITEBYTECODE set (as on
    some CI machines) each run would otherwise compile the ~100 modules it imports again (about 0.1 s CPU), a cost
    an installed package never pays.  Both sides alike; ``None`` is the working tree's package folders."""
    import tomllib

    for tree in trees:
        if tree is None:
            dirs = sorted({ROOT / d for d in tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
                           ["package-dir"].values()})
        else:
            dirs = [tree]
        subprocess.run([sys.executable, "-m", "compileall", "-q", *map(str, dirs)], check=True,
                       stdout=subprocess.DEVNULL)


def _readme_pytest_args(root: Path) -> list[str]:
    """The arguments of ``python -m pytest`` in the README's test command (what CI runs, see .ci/run)."""
    text = (root / "README.md").read_text()
    block = text.split("<!-- test-command -->", 1)[1].split("<!-- /test-command -->", 1)[0]
    cmd = [ln for ln in block.splitlines() if "-m pytest" in ln][-1]
    return shlex.split(cmd.split("-m pytest", 1)[1].split("&&")[0])  # -m "not slow" is one argument


def _run(argv: list[str], tree: Path | None, cwd: Path) -> tuple[float, float, int]:
    """(cpu, wall, exit status) of one command with ``platoon_smo`` imported from ``tree``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run(argv, env=tree_env(tree), cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                         text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if res.returncode not in (0,):
        print(f"  ! {' '.join(argv[1:4])} exited {res.returncode}: {res.stderr[-400:]}", file=sys.stderr)
    return cpu, wall, res.returncode


#: keys that name the solver path of the attack programs (its name and settings), not a result: ignored beside
#: platoon_smo.compare.ATTACK_POINT_KEYS when the attack row compares the two trees' outputs
SOLVER_KEYS = ("*program.solver", "*program.verification.solver_settings*", "*program.verification.clarabel_settings*")


def _same_tree(a: Path, b: Path) -> bool:
    """The outputs of the two sides agree by the rules of ``platoon_smo.compare`` (exact files byte for byte,
    numbers within REPORT_RTOL, LP optima by value, the optimal points free), manifest.json excepted (it records
    the arguments) and the attack solver's name and settings (:data:`SOLVER_KEYS`)."""
    from platoon_smo import compare

    rules = list(compare.ATTACK_POINT_KEYS)
    try:
        compare.ATTACK_POINT_KEYS = tuple(rules) + SOLVER_KEYS
        diffs, _ = compare.compare_dirs(a, b)
    finally:
        compare.ATTACK_POINT_KEYS = tuple(rules)
    return not [d for d in diffs if d.path != "manifest.json"]


def _checkout(rev: str, work: Path) -> Path:
    """The files of revision ``rev`` (its tests run there, importing its package tree)."""
    dest = work / "old_checkout"
    if not dest.exists():
        tar = subprocess.run(["git", "archive", "--format=tar", rev], cwd=ROOT, check=True, capture_output=True).stdout
        dest.mkdir()
        subprocess.run(["tar", "-x", "-C", str(dest)], input=tar, check=True)
    return dest


def _snippet(row: str, tree: Path | None, seconds: float) -> dict:
    """c_step / closed_loop in a fresh interpreter importing ``tree`` ({variant: figures and sha256})."""
    code = _C_STEP if row == "c_step" else _CLOSED_LOOP
    res = subprocess.run([sys.executable, "-c", code, str(seconds)], env=tree_env(tree), cwd=ROOT,
                         capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"{row} snippet failed ({res.returncode}):\n{res.stderr[-2000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def _fmt(x: float, unit: str) -> str:
    return f"{x:.3g}" if unit == "steps/s" else f"{x:.2f}"


def main(argv=None) -> int:
    """Measure every row asked for, old beside new, write bench/out/bench_pipeline.json and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", default=",".join(DEFAULT_ROWS),
                    help=f"comma-separated rows out of {', '.join(ROWS)} (default: {','.join(DEFAULT_ROWS)})")
    ap.add_argument("--repeat", type=int, default=3, help="repetitions per side (default 3; tests: 1)")
    ap.add_argument("--baseline", default=BASELINE, help=f"old revision of the command rows (default {BASELINE})")
    ap.add_argument("--baseline-c", default=BASELINE_C,
                    help=f"old revision of {', '.join(C_ROWS)} (default {BASELINE_C})")
    ap.add_argument("--c-seconds", type=float, default=3.0, help="c_step: timing per library and side (default 3)")
    a = ap.parse_args(argv)
    rows = [r.strip() for r in a.rows.split(",") if r.strip()]
    unknown = [r for r in rows if r not in ROWS]
    if unknown:
        ap.error(f"unknown rows {unknown}; expected some of {list(ROWS)}")
    revs = {"cmd": rev_of(a.baseline), "c": rev_of(a.baseline_c)}
    work = Path(tempfile.mkdtemp(prefix="bench_pipeline_"))
    trees = {k: materialise(r, work / "trees") for k, r in revs.items()
             if any((row in C_ROWS) == (k == "c") for row in rows)}
    _compile_bytecode([*trees.values(), None])
    load0 = os.getloadavg()
    print(f"old = {revs['cmd'][:12]} (command rows), {revs['c'][:12]} ({', '.join(C_ROWS)}); new = working tree "
          f"{ROOT}; cpus = {os.cpu_count()}; load average {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}", flush=True)
    results = []
    try:
        for row in rows:
            results.append(_measure_row(row, a, revs, trees, work))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    load1 = os.getloadavg()
    outdir = Path(__file__).parent / "out"
    outdir.mkdir(exist_ok=True)
    (outdir / "bench_pipeline.json").write_text(json.dumps({"baselines": revs, "rows": results, "load": [load0, load1]},
                                                           indent=1, sort_keys=True) + "\n")
    print(f"\nload average at the end {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f} on {os.cpu_count()} CPUs")
    _print_table(results)
    return 0


def _measure_row(row: str, a, revs: dict, trees: dict, work: Path) -> dict:
    """One row of the table: its repetitions on both sides, their medians and bests, and whether it met its target."""
    what, target, unit, measure = ROWS[row]
    kind = "c" if row in C_ROWS else "cmd"
    rev, old_tree = revs[kind], trees[kind]
    n = 1 if row == "tests" else a.repeat
    figs = {"old": [], "new": [], "new_native": []}
    same = None
    for rep in range(n):
        if row in ("c_step", "closed_loop"):
            s = _snippet_repetition(row, old_tree, a.c_seconds, figs, measure, unit)
        else:
            s = _command_repetition(row, rev, old_tree, work, rep, figs)
        if s is not None:
            same = s if same is None else (same and s)
    higher = measure == "rate"
    res = {"row": row, "what": what, "measure": measure, "unit": unit, "target": target, "baseline": rev,
           "outputs_identical": same, "runs": figs}
    for side in [sd for sd in figs if figs[sd]]:
        vals = [f[measure] for f in figs[side]]
        res[f"{side}_median"] = statistics.median(vals)
        res[f"{side}_best"] = max(vals) if higher else min(vals)
    fig = res["new_median"]  # c_step too: the median of each side's median pass rate
    res["met"] = None if target is None else (fig >= target if higher else fig <= target)
    if figs["new_native"]:
        res["met_native"] = res["new_native_best"] >= target
    return res


def _snippet_repetition(row: str, old_tree, seconds: float, figs: dict, measure: str, unit: str) -> bool:
    """One repetition of a C row (c_step, closed_loop) on both sides; whether every library computed the same."""
    got = {side: _snippet(row, tree, seconds) for side, tree in (("old", old_tree), ("new", None))}
    for side in ("old", "new"):
        for variant, f in got[side].items():
            key = side if variant == "portable" else f"{side}_{variant}"
            if key in figs:
                figs[key].append(f)
            print(f"  {row:<19} {key}: {_fmt(f[measure], unit)} {unit}", flush=True)
    hashes = {f["sha256"] for g in got.values() for f in g.values()}
    return len(hashes) == 1


def _command_repetition(row: str, rev: str, old_tree, work: Path, rep: int, figs: dict) -> bool | None:
    """One repetition of a command row on both sides; whether their outputs agree (None when one side wrote none)."""
    outs = {}
    for side, tree in (("old", old_tree), ("new", None)):
        out = work / f"{row}_{side}_{rep}"
        cwd = _checkout(rev, work) if (row == "tests" and side == "old") else ROOT
        cpu, wall, rc = _run(_argv(row, out, side), tree, cwd)
        figs[side].append({"cpu": cpu, "wall": wall, "rc": rc})
        outs[side] = out
        print(f"  {row:<19} {side}: {cpu:7.2f} s CPU {wall:7.2f} s wall (exit {rc})", flush=True)
    same = _same_tree(outs["old"], outs["new"]) if outs["old"].exists() and outs["new"].exists() else None
    for o in outs.values():
        shutil.rmtree(o, ignore_errors=True)
    return same


def _print_table(results: list) -> None:
    """The Markdown table of the rows: old and new (median, best), target, met, outputs agree."""
    print("\n| row | old | new | target | met | outputs agree (platoon_smo.compare) |\n|---|---|---|---|---|---|")
    for r in results:
        u = r["unit"]
        tgt = "-" if r["target"] is None else (f">= {r['target']:.3g} {u}" if r["measure"] == "rate"
                                               else f"<= {r['target']:g} {u}")
        met = {True: "yes", False: "**no**", None: "-"}[r["met"]]
        ident = {True: "yes", False: "**NO**", None: "-"}[r["outputs_identical"]]
        new = f"{_fmt(r['new_median'], u)} ({_fmt(r['new_best'], u)}) {u}"
        if "new_native_median" in r:
            new += f"; make native {_fmt(r['new_native_median'], u)} ({_fmt(r['new_native_best'], u)})"
            met += f"; native {'yes' if r['met_native'] else '**no**'}"
        print(f"| {r['what']} | {_fmt(r['old_median'], u)} ({_fmt(r['old_best'], u)}) {u} | {new} | {tgt} | {met} | "
              f"{ident} |")
    print("(median over the repetitions, best in brackets; c_step: each repetition's median pass; every target is "
          "judged on the median)")


if __name__ == "__main__":
    raise SystemExit(main())
