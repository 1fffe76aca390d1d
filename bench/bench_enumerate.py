"""Time the full symbolic enumeration (120 designs, both T families, exact checks).

Run:  python bench/bench_enumerate.py [--repeat 3]

Prints wall time per stage side by side in one run: the exact enumeration alone,
with the numeric cross-check at Table 1's values, and the 24-design model without
an acceleration sensor.  Caches are cleared before each repetition so every run
does the full symbolic work.
"""

from __future__ import annotations

import argparse
import statistics
import time

from designer import assumptions, transform
from platoon_smo.designer.enumerate import enumerate_designs
from platoon_smo.designer.model import cacc2, cacc2_no_accel
from platoon_smo.designer.params import load_params


def _clear():
    assumptions._pair_poles_cached.cache_clear()
    assumptions._pinv_cached.cache_clear()
    transform._ext_dms.cache_clear()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    params = load_params()
    cases = {
        "cacc2, exact only (120 designs)": lambda: enumerate_designs(cacc2(), None, progress=False),
        "cacc2, exact + numeric check": lambda: enumerate_designs(cacc2(), params, progress=False),
        "cacc2_no_accel, exact (24 designs)": lambda: enumerate_designs(cacc2_no_accel(), None, progress=False),
    }
    times = {k: [] for k in cases}
    for _ in range(args.repeat):
        for name, fn in cases.items():  # interleaved, so machine noise hits every case alike
            _clear()
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    print(f"{'case':40s} {'median s':>9s} {'min s':>7s}  (n={args.repeat})")
    for name, ts in times.items():
        print(f"{name:40s} {statistics.median(ts):9.2f} {min(ts):7.2f}")


if __name__ == "__main__":
    main()
