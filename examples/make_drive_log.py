"""Write examples/drive_log.csv: a 30 s drive logged at a car's own rates, names and units (seeded).

The drive is simulated by platoon-smo's closed loop (Table 1, the chosen design, 10 kHz): car 0 leads with a
manoeuvre (engine input 1.0 sin(2 pi t / 20 s) m/s^2, as the campaigns' ``leader``), car 1 follows with the
Ploeg controller; no attack.  Its noisy measurements and inputs are then logged as a car's logger would:

* radar at 20 Hz (``t_radar_ms``): ``radar_range_cm`` (gap, cm, rounded to 1 cm) and ``radar_rate_kph``
  (rel_speed, km/h, 0.01 km/h);
* CAN at 100 Hz (``t_can_ms``): ``veh_speed_kph`` (v, km/h, 0.01), ``long_accel_g`` (a, g, 1e-4 g) and
  ``accel_cmd`` (u, m/s^2, 1e-3);
* V2V at 10 Hz (``t_v2v_ms``): ``v2v_accel_cmd`` (u_prev, m/s^2, 1e-3), 5 % of the messages lost at random
  and a burst of 5 lost messages at 21.0 s (a 0.6 s silence, longer than the 0.3 s timeout).

Every stamp (ms, 0.1 ms resolution) has a jitter of +-1 ms (uniform) on its nominal period; each row is one
message, the cells of the other sensors empty.  Run from the repository root:

    python examples/make_drive_log.py            # rewrites examples/drive_log.csv (same bytes every run)
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from platoon_smo.designer.numeric import numeric_design
from platoon_smo.designer.params import load_params
from platoon_smo.simulation.driver import build_driver
from platoon_smo.simulation.loop import LoopInputs, measurement_zeta_bar
from platoon_smo.simulation.plant import build_platoon

SEED = 20261222
T_END = 30.0
LEADER = 1.0  # m/s^2, amplitude of the leader's engine input
PERIOD = 20.0  # s
RATES = {"radar": 20.0, "can": 100.0, "v2v": 10.0}
V2V_LOSS = 0.05
BURST = (21.0, 5)  # start [s], messages lost in a row
JITTER_MS = 1.0
COLUMNS = ["t_radar_ms", "radar_range_cm", "radar_rate_kph", "t_can_ms", "veh_speed_kph", "long_accel_g",
           "accel_cmd", "t_v2v_ms", "v2v_accel_cmd"]


def simulate():
    """(dt, y_meas (K, 4) [gap, rel_speed, v, a], u_recv (K,), u (K,)) of the drive at the loop's dt."""
    P = load_params()
    nd = numeric_design(params=P)
    dt = P.dt
    K = int(round(T_END / dt))
    t = np.arange(K) * dt
    platoon = build_platoon(P, 2, dt)
    loop = build_driver(nd, dt, P.method)
    inp = LoopInputs(K, 1, np.zeros(K), np.zeros((K, 4)), 0, LEADER * np.sin(2 * np.pi * t / PERIOD), SEED % 1000,
                     1, measurement_zeta_bar(nd, P.zeta_bar), 100)
    res = loop.run(platoon, inp)
    return dt, res.y_meas, res.u_recv, res.pair[:, 1, 3]


def _f(x: float, digits: int) -> str:
    """x rounded to ``digits`` decimals, as a sensor of that resolution reports it (no "-0")."""
    s = f"{x:.{digits}f}"
    return f"{0:.{digits}f}" if float(s) == 0 else s


def main(out: Path) -> None:
    dt, Y, u_recv, u = simulate()
    K = len(u)
    rng = np.random.default_rng(SEED)
    rows = []  # (stamp ms, source, values)
    for src, rate in RATES.items():
        n = int(T_END * rate)
        nominal = np.arange(n) / rate * 1000.0
        stamp = np.round(nominal + rng.uniform(-JITTER_MS, JITTER_MS, n), 1)
        stamp = np.maximum(stamp, 0.0) + 0.0  # no negative (or -0) stamp
        k = np.minimum(np.floor(stamp / 1000.0 / dt + 1e-9).astype(int), K - 1)  # the sample the sensor read
        keep = np.ones(n, dtype=bool)
        if src == "v2v":
            keep &= rng.uniform(size=n) >= V2V_LOSS
            b0 = int(round(BURST[0] * rate))
            keep[b0:b0 + BURST[1]] = False
        for i in np.flatnonzero(keep):
            kk = k[i]
            if src == "radar":
                vals = [_f(Y[kk, 0] * 100, 0), _f(Y[kk, 1] * 3.6, 2)]
            elif src == "can":
                vals = [_f(Y[kk, 2] * 3.6, 2), _f(Y[kk, 3] / 9.80665, 4), _f(u[kk], 3)]
            else:
                vals = [_f(u_recv[kk], 3)]
            rows.append((stamp[i], src, vals))
    rows.sort(key=lambda r: (r[0], r[1]))
    lines = [",".join(COLUMNS)]
    for stamp, src, vals in rows:
        cells = [""] * len(COLUMNS)
        if src == "radar":
            cells[0:3] = [f"{stamp:.1f}"] + vals
        elif src == "can":
            cells[3:7] = [f"{stamp:.1f}"] + vals
        else:
            cells[7:9] = [f"{stamp:.1f}"] + vals
        lines.append(",".join(cells))
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"wrote {out} ({len(rows)} messages, {out.stat().st_size} bytes)")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).with_name("drive_log.csv"))
