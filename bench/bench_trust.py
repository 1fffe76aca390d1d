"""Wall time of the trust analysis and of option (b), side by side in one run.

    /work/venvs/a9/bin/python bench/bench_trust.py [--repeat N]

Measures (warm: the first call of each is made once before timing, so imports and caches are excluded):
  1. platoon_smo.proofs.trust.trust_modes of the chosen design (rational at Table 1, and symbolic);
  2. attack_trust (G, IC-equivalent attacks, trust-relative directions);
  3. infinite_horizon (all-time L1 bounds, 9 channels and coordinates) for the paper's T;
  4. platoon_smo.proofs.stabilised.stabilised_design (alpha = ALPHA, and keep_undriven);
  5. the claim module thm:threshold-all-time (its stabilised designs cached on the Context, as in verify).
Prints a table (median over --repeat runs); asserts nothing.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from platoon_smo.designer.model import parameter_values  # noqa: E402
from platoon_smo.designer.numeric import numeric_design  # noqa: E402
from platoon_smo.proofs.claims import Context  # noqa: E402
from platoon_smo.proofs.claims import thm_threshold_all_time as all_time  # noqa: E402
from platoon_smo.proofs.stabilised import stabilised_design  # noqa: E402
from platoon_smo.proofs.trust import attack_trust, infinite_horizon, trust_modes  # noqa: E402

__all__ = ["main"]


def _time(fn, repeat: int) -> float:
    fn()  # warm
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return statistics.median(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    nd = numeric_design()
    vals = parameter_values(nd.model, nd.params)
    ctx = Context.load()
    ctx.nd  # noqa: B018 - the chosen design, computed once like in verify
    rows = [
        ("trust_modes (Table 1, rational)", lambda: trust_modes(nd.transformed, vals)),
        ("trust_modes (symbolic)", lambda: trust_modes(nd.transformed)),
        ("attack_trust", lambda: attack_trust(nd.transformed, vals)),
        ("infinite_horizon (paper T)", lambda: infinite_horizon(nd)),
        ("stabilised_design()", lambda: stabilised_design()),
        ("stabilised_design(keep_undriven=True)", lambda: stabilised_design(keep_undriven=True)),
        ("claim thm:threshold-all-time (cached designs)", lambda: all_time.check(ctx)),
    ]
    print(f"# bench_trust: python {platform.python_version()}, {platform.machine()}, median of {args.repeat}")
    print(f"{'what':48s} {'seconds':>9s}")
    for name, fn in rows:
        print(f"{name:48s} {_time(fn, args.repeat):9.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
