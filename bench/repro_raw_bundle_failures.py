"""Reproduce the failures of the raw use of the bundle (no fault policy) with the bundle's own API (ctypes binding).

    python bench/repro_raw_bundle_failures.py [--t-end S] [--healthy N] [--out DIR]

Uses only what an integrator has: the bundle built by ``write_bundle`` at Table 1's dt, the binding's
``Observer.init(y_meas=...)`` (``smo_init_from_measurement``), ``Observer.run`` (``smo_run``) and
``set_internal``, and recordings of the closed loop (two cars, the leader manoeuvring with seeded
sinusoidal engine inputs, noise uniform at Table 1's bounds zeta_bar, every sample a new value).
A NaN gap is "skipped" as the original bundle README said (``SMO_ERR_NONFINITE``: skip the sample), i.e.
its rows never reach the observer.  Prints one line per case; writes nothing unless --out.

Mechanism printed for the healthy runs: the latched alarm is on z_v, and it happens exactly when the
dead-reckoned v mode starts with |e_v(0) + e_a(0)/10| above threshold_v / 5 (A21 sees e_v with gain 5, the
v mode of A11 is an integrator: nu_fil(z_v) -> -5 (e_v(0) + e_a(0) tau) and never decays).
This is a script, not a test: it asserts nothing.  On the hardened bundle it configures the observer as
the bundle was before the fault policy (the legacy mode: the e1(0) = 0 thresholds of design.json's
``ideal_config``, no plausibility limits) and keeps using the raw step, so it reproduces the same failures;
``platoon-smo faults`` compares that use with the fault policy (``smo_update``).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from platoon_smo.codegen.binding import Observer  # noqa: E402
from platoon_smo.codegen.bundle import write_bundle  # noqa: E402
from platoon_smo.designer.numeric import numeric_design  # noqa: E402
from platoon_smo.designer.params import load_params  # noqa: E402
from platoon_smo.simulation.driver import build_driver  # noqa: E402
from platoon_smo.simulation.faults import leader_profile  # noqa: E402
from platoon_smo.simulation.loop import LoopInputs  # noqa: E402
from platoon_smo.simulation.plant import build_platoon  # noqa: E402

__all__ = ["main"]


def main(argv=None) -> int:
    """Build the bundle, configure it as before the fault policy, and print each case's line."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=40.0, help="recording length [s], at least 25 (faults from 20 s)")
    ap.add_argument("--healthy", type=int, default=100, help="healthy recordings (12 s each)")
    args = ap.parse_args(argv)
    if not args.t_end >= 25.0:  # the gap and freeze cases start at 20 s and last up to 5 s
        ap.error(f"--t-end must be >= 25 s (the fault cases start at 20 s and last up to 5 s); got {args.t_end!r}")
    P = load_params()
    nd = numeric_design(params=P)
    dt = P.dt
    plat = build_platoon(P, 2, dt)
    tmp = tempfile.mkdtemp(prefix="repro9_")
    loop = build_driver(nd, dt, P.method, Path(tmp) / "build")
    write_bundle(nd, Path(tmp) / "bundle", dt=dt)
    obs = Observer(Path(tmp) / "bundle")
    zb = np.asarray(P.zeta_bar, float)
    legacy = {}
    if "u_lo" in obs.default_config():  # the hardened bundle: configure it as the old one was
        import json

        ideal = json.loads((Path(tmp) / "bundle" / "design.json").read_text())["ideal_config"]
        inf = np.inf
        legacy = {"ratio": [inf if r == "inf" else r for r in ideal["ratio"]],
                  "t_bar": [inf if r == "inf" else r for r in ideal["t_bar"]],
                  "u_lo": [-inf, -inf], "u_hi": [inf, inf], "y_lo": [-inf] * 4, "y_hi": [inf] * 4}
    init = obs.init
    obs.init = lambda **kw: init(**kw, **legacy)
    rig = _Rig(P, dt, plat, loop, obs, zb)
    _healthy_starts(rig, args.healthy)
    U, Y, r = rig.record(3, args.t_end)
    _faults(rig, U, Y, r)
    _step_attacks(rig, args.t_end, len(U))
    _corrupt_checkpoints(rig, U, Y)
    return 0


class _Rig:
    """The closed loop that records, the bundle's observer configured as before the fault policy, and Table 1."""

    def __init__(self, P, dt: float, plat, loop, obs, zb: np.ndarray):
        self.P, self.dt, self.plat, self.loop, self.obs, self.zb = P, dt, plat, loop, obs, zb

    def record(self, seed, t_end, du=None, dy=None):
        """(U, Y, result) of a closed-loop recording: the inputs [u_recv, u_i] and the measurements the observer reads."""
        dt = self.dt
        K = int(round(t_end / dt))
        t = np.arange(K) * dt
        inp = LoopInputs(K, 1, np.zeros(K) if du is None else du(t), np.zeros((K, 4)) if dy is None else dy(t),
                         0, leader_profile(seed, t), seed, 1, self.zb, 1000)
        r = self.loop.run(self.plat, inp)
        return np.stack([r.u_recv, r.pair[:, 1, 3]], 1), r.y_meas.copy(), r

    def line(self, name, o, n_end=10_000):
        """Print a case's alarm samples, last alarm, whether it latched, and the final |nu_fil|."""
        al = o["alarm"].astype(bool)
        last = np.flatnonzero(al)[-1] * self.dt if al.any() else None
        print(f"{name:30s} alarm samples {int(al.sum()):7d}  last alarm {last}  latched {bool(al[-n_end:].any())}  "
              f"max|nu_fil| over the last 5 s {np.abs(o['nu_fil'][-50_000:]).max(0).round(3).tolist()}")


def _healthy_starts(rig: _Rig, n: int) -> None:
    """1. Healthy 12 s recordings from smo_init_from_measurement: how many latch, and the e_v(0) + tau e_a(0) split."""
    obs, P = rig.obs, rig.P
    latched, sep = 0, []
    for s in range(n):
        U, Y, r = rig.record(s, 12.0)
        obs.init(y_meas=Y[0])
        o = obs.run(U, Y)
        lat = bool(o["alarm"][-10_000:].any())
        latched += lat
        ev0 = Y[0, 2] - r.pair[0, 1, 1]
        ea0 = Y[0, 3] - r.pair[0, 1, 2]
        sep.append((lat, abs(ev0 + ea0 * P.tau), sorted(set(np.unique(o["alarm_mask"][o["alarm"] > 0]).tolist()))))
    lat_m = [x[1] for x in sep if x[0]]
    ok_m = [x[1] for x in sep if not x[0]]
    print(f"healthy 12 s, smo_init_from_measurement: {latched} of {n} latch an alarm; "
          f"alarm masks {sorted({m for x in sep for m in x[2]})}; |e_v(0)+tau e_a(0)| latched >= "
          f"{min(lat_m) if lat_m else None}, not latched <= {max(ok_m) if ok_m else None}; threshold_v/5 = "
          f"{o['threshold'][-1][2] / 5:.4f}")


def _faults(rig: _Rig, U: np.ndarray, Y: np.ndarray, r) -> None:
    """2. Faults on one drive (seed 3) from 20 s: skipped NaN gaps, a sensor freeze, spikes on u_prev."""
    obs, dt, P = rig.obs, rig.dt, rig.P
    K = len(U)
    k0 = int(20 / dt)
    obs.init(y_meas=Y[0])
    rig.line("healthy (seed 3)", obs.run(U, Y))
    for g in (0.01, 0.1, 0.5, 1.0, 5.0):
        keep = np.ones(K, bool)
        keep[k0:k0 + int(round(g / dt))] = False
        obs.init(y_meas=Y[0])
        rig.line(f"NaN gap {g} s, skipped", obs.run(U[keep], Y[keep]))
    Yf = Y.copy()
    Yf[k0:k0 + int(1 / dt)] = Y[k0]
    obs.init(y_meas=Y[0])
    rig.line("sensor freeze 1 s", obs.run(U, Yf))
    for sp in (1e3, 1e50, 1e300):
        Us = U.copy()
        Us[k0, 0] = sp
        obs.init(y_meas=Y[0])
        o = obs.run(Us, Y)
        rig.line(f"u_prev spike {sp:g}", o)
        xh = o["xhat"][-1]
        err = xh[0] - xh[2] - P.L - r.gap[-1]
        print(f"{'':30s} final z_gap-mode error {err:.4g} m, max |xhat| {np.abs(o['xhat']).max():.3g}")


def _step_attacks(rig: _Rig, t_end: float, K: int) -> None:
    """3. Step attacks from 20 s on each measurement and on u_prev, closed loop: first alarm and final estimate."""
    obs, dt = rig.obs, rig.dt
    t = np.arange(K) * dt
    for name, col, amp in (("gap +2 m", 0, 2.0), ("rel_speed +0.5 m/s", 1, 0.5), ("v -0.5 m/s", 2, -0.5),
                           ("a -1 m/s^2", 3, -1.0), ("u_prev +1 m/s^2", None, 1.0)):
        def dy(tt, col=col, amp=amp):
            d = np.zeros((len(tt), 4))
            if col is not None:
                d[tt >= 20, col] = amp
            return d
        du = (lambda tt, amp=amp: np.where(tt >= 20, amp, 0.0)) if col is None else None
        Ua, Ya, _ = rig.record(3, t_end, du=du, dy=dy)
        obs.init(y_meas=Ya[0])
        o = obs.run(Ua, Ya)
        fa = np.flatnonzero(o["alarm"].astype(bool) & (t >= 20))
        print(f"step attack {name:20s} first alarm after onset {None if not fa.size else round(fa[0] * dt - 20, 4)} s; "
              f"final estimate Delta_hat {o['estimate'][-1].round(3).tolist()}")


def _corrupt_checkpoints(rig: _Rig, U: np.ndarray, Y: np.ndarray) -> None:
    """4. Checkpoints with a corrupt sample counter: whether set_internal accepts them and later steps run."""
    obs = rig.obs
    obs.init(y_meas=Y[0])
    obs.run(U[:1000], Y[:1000])
    s, ev = obs.get_internal()
    for bad in (-1.0, 0.5, 1e300):
        ev2 = ev.copy()
        ev2[0] = bad
        obs.init(y_meas=Y[0])
        try:
            obs.set_internal(s, ev2)
            acc = "accepted"
            try:
                obs.run(U[1000:3000], Y[1000:3000])
                after = "later steps run"
            except Exception as exc:  # noqa: BLE001 - the point is to print what happens
                after = f"later steps fail: {exc}"
        except Exception as exc:  # noqa: BLE001
            acc, after = f"rejected ({exc})", ""
        print(f"set_internal with counter k = {bad:g}: {acc}; {after}")


if __name__ == "__main__":
    sys.exit(main())
