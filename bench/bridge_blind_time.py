"""Blind time of the detector against the V2V loss rate, with lost-message bridging on and off.

    /work/venv/bin/python bench/bridge_blind_time.py [--t-end 60] [--seed 1] [--losses 0,5,10,20,30]

1. Builds the paper's design as a residual bundle (``codegen --residuals on``) in a temporary directory.
2. Records one healthy closed-loop run of ``--t-end`` s (the simulation's compiled loop, link 1, noise of the
   campaign's kind at Table 1's bounds, the leader manoeuvre 1 m/s^2 sin(2 pi t / 20 s) on car 0).
3. V2V at 10 Hz: u_{i-1} is a message every 1000 samples (dt = 1e-4 s); each message is lost i.i.d. with the
   loss rate (seeded).  Two ways to pass what the receiver has between messages: "nan" (NaN on every sample
   without a fresh message, as the bundle README says for a missing value) and "hold" (the last received value).
4. Replays each input through ``smo_update`` (binding, started with ``smo_init_from_measurement``) with the
   default ``cfg.n_bridge`` (bridging on) and with ``n_bridge = 0`` (off, the behaviour before bridging), and
   prints the share of time each alarm channel is *not armed*: the SMO (phase != NORMAL) and every residual
   (its bit of ``residual_armed`` clear), plus the unusable samples and the trust points.
Prints a table; asserts nothing.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from platoon_smo.codegen.binding import EVENTS, Observer  # noqa: E402
from platoon_smo.codegen.bundle import write_bundle  # noqa: E402
from platoon_smo.designer.numeric import numeric_design  # noqa: E402
from platoon_smo.designer.params import load_params  # noqa: E402

__all__ = ["main", "v2v"]

MSG = 1000  #: samples between 10 Hz messages at dt = 1e-4 s


def v2v(u: np.ndarray, loss: float, rng: np.random.Generator, period: int = MSG) -> tuple[np.ndarray, np.ndarray]:
    """(hold, nan) inputs of u_a: u_{i-1} sent every ``period`` samples, each lost with probability ``loss``."""
    from platoon_smo.simulation.rates import v2v_inputs

    return v2v_inputs(u, loss, rng, period)[:2]


def _record(params, nd, t_end: float, seed: int):
    """(u_a, y~) of one healthy closed-loop run with the leader manoeuvre."""
    from platoon_smo.simulation.driver import build_driver
    from platoon_smo.simulation.loop import LoopInputs, measurement_zeta_bar
    from platoon_smo.simulation.plant import build_platoon

    K = int(round(t_end / params.dt))
    d = np.sin(2 * np.pi * np.arange(K) * params.dt / 20.0)
    inp = LoopInputs(K, 1, np.zeros(K), np.zeros((K, 4)), 0, d, seed, 1, measurement_zeta_bar(nd, params.zeta_bar))
    res = build_driver(nd).run(build_platoon(params), inp)
    return np.stack([res.u_recv, res.pair[:, 1, 3]], axis=1), np.array(res.y_meas)


def _blind(lib: Path, U, Y, names, n_bridge=None) -> dict:
    """Share of samples each channel is not armed, unusable samples and trust points."""
    obs = Observer(lib)
    obs.init(y_meas=Y[0], **({} if n_bridge is None else {"n_bridge": n_bridge}))
    out = obs.run_update(U, Y)
    row = {"smo": float(np.mean(out["phase"] != 0))}
    for r, nm in enumerate(names):
        row[nm] = float(np.mean(((out["residual_armed"] >> r) & 1) == 0))
    row["unusable"] = float(np.mean((out["events"] & EVENTS["unusable"]) != 0))
    row["trust"] = int(np.count_nonzero(out["events"] & EVENTS["trust_point"]))
    row["alarm"] = float(np.mean(out["alarm"] != 0))
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=60.0, help="drive length [s] (default 60)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the noise and of the losses (default 1)")
    ap.add_argument("--losses", default="0,5,10,20,30", help="loss rates [%%] (default 0,5,10,20,30)")
    args = ap.parse_args(argv)
    params = load_params()
    nd = numeric_design(params=params)
    tmp = Path(tempfile.mkdtemp(prefix="bridge_bench_"))
    try:
        print("building the residual bundle ...", flush=True)
        summary = write_bundle(nd, tmp / "on", example=False, residuals=True)
        names = [r["name"] for r in summary["residuals"]["residuals"]]
        U, Y = _record(params, nd, args.t_end, args.seed)
        cols = ["smo", *names]
        print(f"\nnot-armed share of {args.t_end:g} s (healthy, leader manoeuvre); V2V 10 Hz, i.i.d. loss, seed "
              f"{args.seed}; bridging on = default n_bridge ({summary['default_config']['n_bridge']} samples), "
              "off = n_bridge 0")
        print("| loss % | pass | bridging | " + " | ".join(cols) + " | unusable | trust points | alarm |")
        print("|---" * (len(cols) + 6) + "|")
        for loss in (float(x) for x in args.losses.split(",")):
            hold, nan = v2v(U, loss / 100.0, np.random.default_rng(args.seed))
            for mode, inp in (("nan", nan), ("hold", hold)):
                for label, nb in (("on", None), ("off", 0)):
                    row = _blind(tmp / "on", inp, Y, names, nb)
                    print(f"| {loss:g} | {mode} | {label} | " + " | ".join(f"{row[c]:.3f}" for c in cols)
                          + f" | {row['unusable']:.3f} | {row['trust']} | {row['alarm']:.4f} |", flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
