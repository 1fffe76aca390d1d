"""Time the exact enumeration (120 designs, both T families), the new code beside the old one in one run.

Run:  python bench/bench_enumerate.py [--repeat 3] [--baseline REV]

Cases: the exact enumeration alone, with the numeric cross-check at Table 1's values (what
``platoon-smo enumerate`` does), and the 24-design model without an acceleration sensor.  Each case
runs in a fresh interpreter (cold caches, no import time in the figure) on two trees: the working
tree (new) and the revision ``--baseline`` (old, exported by bench/_baseline.py), interleaved.  The
figure is the CPU time of ``enumerate_designs`` (time.process_time); the design_space.json text
of the two trees is compared.  Target: the whole command <= 2 s CPU, see
bench/bench_pipeline.py for that row.  Asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _baseline import materialise, rev_of, run_python  # noqa: E402

BASELINE = "f61b56d"

SNIPPET = """
import hashlib, json, time
from platoon_smo.designer.enumerate import enumerate_designs
from platoon_smo.designer.model import {model}
from platoon_smo.designer.params import load_params
from platoon_smo.designer.summary import design_space_json
params = {params}
t0 = time.process_time()
space = enumerate_designs({model}(), params, progress=False)
cpu = time.process_time() - t0
doc = json.dumps(design_space_json(space), sort_keys=True)
print(json.dumps({{"cpu": cpu, "sha": hashlib.sha256(doc.encode()).hexdigest()}}))
"""

CASES = {
    "cacc2, exact only (120 designs)": ("cacc2", "None"),
    "cacc2, exact + numeric check": ("cacc2", "load_params()"),
    "cacc2_no_accel, exact (24 designs)": ("cacc2_no_accel", "None"),
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--baseline", default=BASELINE, help=f"the old revision (default {BASELINE})")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench_enumerate_") as tmp:
        old = materialise(rev_of(args.baseline), Path(tmp))
        times = {k: {"old": [], "new": []} for k in CASES}
        shas = {k: {"old": set(), "new": set()} for k in CASES}
        for _ in range(args.repeat):
            for name, (model, params) in CASES.items():  # interleaved, so machine noise hits every case alike
                for side, tree in (("old", old), ("new", None)):
                    text = run_python(SNIPPET.format(model=model, params=params), tree)
                    r = json.loads(text.strip().splitlines()[-1])
                    times[name][side].append(r["cpu"])
                    shas[name][side].add(r["sha"])
    print(f"old = {args.baseline}, new = working tree; CPU s of enumerate_designs, median (min), n = {args.repeat}")
    print(f"{'case':38s} {'old':>14s} {'new':>14s} {'speed-up':>9s}  same output")
    for name in CASES:
        o, n = times[name]["old"], times[name]["new"]
        same = shas[name]["old"] == shas[name]["new"] and len(shas[name]["new"]) == 1
        print(f"{name:38s} {statistics.median(o):8.2f} ({min(o):4.2f}) {statistics.median(n):8.2f} ({min(n):4.2f}) "
              f"{statistics.median(o) / statistics.median(n):8.1f}x  {'yes' if same else 'NO'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
