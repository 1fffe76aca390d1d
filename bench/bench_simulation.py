"""Benchmark of the closed-loop simulation, side by side in one run.

1. The compiled loop (sim_driver.c + the generated observer, one C call): the paper's 60 s at
   dt = 1e-4 s (600 000 samples), two cars, healthy.
2. The same loop in pure numpy (platoon_smo.simulation.loop.run_numpy with platoon_smo.codegen.reference's observer),
   on a shorter horizon, extrapolated per sample; its agreement with the compiled loop is printed.
3. python-control: the same sampled loop as a discrete-time ``control.nlsys`` (dt = 1e-4, states =
   the cars, the observer's continuous states and its event-logic registers) run by
   ``control.input_output_response``.  A continuous-time nlsys cannot express the loop: the
   sign function, the zero-order hold of the measurements and the event logic of thm:threshold
   are sampled-data operations (solve_ivp would chatter on sgn and has no discrete registers).
4. Scaling of the compiled loop in the number of cars N = 2 .. 100 (N - 1 observers).

Usage: ``python bench/bench_simulation.py [--numpy-seconds S] [--control-seconds S] [--scaling-seconds S]``.
Writes bench/out/bench_simulation.json (timings: not part of reports/).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np


def _best(fn, repeat: int) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _control_system(nd, pl, cfg):
    """The sampled loop as a discrete-time control.nlsys; returns (sys, x0)."""
    import control

    from platoon_smo.codegen.reference import ReferenceObserver
    from platoon_smo.simulation.loop import observer_initial_state

    ref = ReferenceObserver(nd, pl.dt, nd.params.method)
    par = cfg.par()
    xt0, z0 = observer_initial_state(nd, pl, 1)
    s0, ev0 = ref.init(xt0, z0, par)
    ns = s0.size
    x0 = np.concatenate([pl.s0.reshape(-1), s0, ev0])
    nf = slice(8 + nd.h + nd.n, 8 + nd.h + nd.n + nd.p)

    def upd(t, x, u, params):
        s = x[:8].reshape(2, 4)
        obs_s, obs_ev = x[8:8 + ns], x[8 + ns:]
        zeta, du, dy, d = u[:4], u[4], u[5:9], u[9]
        y = pl.measure(s)[0] + zeta + dy
        u_recv = s[0, 3] + d + du
        r = ref.step(obs_s, obs_ev, np.array([u_recv, s[1, 3]]), y, par)
        e, de = pl.controller_inputs(y[None, :])
        w = np.array([[0.0, 0.0, 0.0, d], [e[0], de[0], u_recv, 0.0]])
        sn = np.einsum("nij,nj->ni", pl.Ad, s) + np.einsum("nij,nj->ni", pl.Bd, w)
        return np.concatenate([sn.reshape(-1), r["s_next"], r["ev_next"]])

    def out(t, x, u, params):
        return x[nf]

    sys_ = control.nlsys(upd, out, inputs=10, outputs=nd.p, states=x0.size, dt=pl.dt, name="platoon_smo")
    return sys_, x0


def main() -> int:
    """Time the compiled loop, the numpy loop, python-control and the N-car scaling; write the JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--numpy-seconds", type=float, default=1.0, help="horizon of the numpy loop [s]")
    ap.add_argument("--control-seconds", type=float, default=0.2, help="horizon of python-control [s]")
    ap.add_argument("--scaling-seconds", type=float, default=10.0, help="horizon of the N-car scaling [s]")
    ap.add_argument("--out", type=Path, default=Path(__file__).with_name("out") / "bench_simulation.json")
    a = ap.parse_args()

    from platoon_smo.designer.numeric import numeric_design
    from platoon_smo.designer.params import load_params
    from platoon_smo.simulation.driver import build_driver
    from platoon_smo.simulation.loop import LoopInputs

    P = load_params()
    nd = numeric_design(params=P)
    dt = P.dt
    zb = np.array(P.zeta_bar)
    with tempfile.TemporaryDirectory() as build:
        t0 = time.perf_counter()
        loop = build_driver(nd, build_root=build)
        t_build = time.perf_counter() - t0
        from platoon_smo.simulation.plant import build_platoon

        def inputs(K):
            return LoopInputs(K, 1, np.zeros(K), np.zeros((K, 4)), -1, np.zeros(K), P.seed, 1, zb, 100)

        pl = build_platoon(P, 2)
        K = int(round(P.t_end / dt))
        t_c, res_c = _best(lambda: loop.run(pl, inputs(K)), 3)
        rows = {"compiled": {"horizon_s": P.t_end, "samples": K, "seconds": t_c, "samples_per_s": K / t_c}}
        print(f"build (bundle + gcc, not cached): {t_build:.2f} s")
        print(f"compiled loop  : {P.t_end:g} s at dt={dt:g} ({K} samples) in {t_c:.3f} s "
              f"-> {K / t_c:,.0f} samples/s")

        rows["numpy"] = _numpy_row(nd, pl, inputs, a.numpy_seconds, res_c, K, t_c)
        rows["python_control"] = _control_row(nd, pl, P, a.control_seconds, res_c, K)
        rows["scaling"] = _scaling_rows(loop, P, inputs, a.scaling_seconds)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(rows, indent=1, sort_keys=True) + "\n")
    print(f"wrote {a.out}")
    return 0


def _numpy_row(nd, pl, inputs, seconds: float, res_c, K: int, t_c: float) -> dict:
    """The numpy loop over ``seconds``: its rate, its 60 s extrapolation and its difference from the compiled loop."""
    from platoon_smo.simulation.loop import ReferenceLinkObserver, run_numpy

    dt = pl.dt
    Kn = int(round(seconds / dt))
    t_n, res_n = _best(lambda: run_numpy(pl, inputs(Kn), ReferenceLinkObserver.factory(nd, pl)), 1)
    dn = float(np.max(np.abs(res_n.nu_fil - res_c.nu_fil[:Kn])))
    dg = float(np.max(np.abs(res_n.gap - res_c.gap[:Kn])))
    print(f"numpy loop     : {seconds:g} s ({Kn} samples) in {t_n:.2f} s -> {Kn / t_n:,.0f} samples/s; "
          f"60 s would take ~{t_n / Kn * K:.0f} s ({t_n / Kn * K / t_c:.0f}x the compiled loop); "
          f"max |diff| vs compiled: nu_fil {dn:.1e}, gap {dg:.1e}")
    return {"horizon_s": seconds, "samples": Kn, "seconds": t_n, "samples_per_s": Kn / t_n,
            "extrapolated_60s_s": t_n / Kn * K, "max_diff_nu_fil_vs_compiled": dn,
            "max_diff_gap_vs_compiled": dg}


def _control_row(nd, pl, P, seconds: float, res_c, K: int) -> dict:
    """python-control's discrete-time nlsys over ``seconds`` (or why it was not measured)."""
    from platoon_smo.codegen.bundle import default_config
    from platoon_smo.simulation.noise import noise_block

    dt = pl.dt
    zb = np.array(P.zeta_bar)
    try:
        import control

        Kc = int(round(seconds / dt))
        sys_, x0 = _control_system(nd, pl, default_config(nd))
        T = np.arange(Kc) * dt
        U = np.zeros((10, Kc))
        U[:4] = noise_block(P.seed, 0, Kc, 1, zb)[:, 0].T
        t_p, resp = _best(lambda: control.input_output_response(sys_, T, U, x0), 1)
        dp = float(np.max(np.abs(np.asarray(resp.outputs).T - res_c.nu_fil[:Kc])))
        print(f"python-control : {seconds:g} s ({Kc} samples) in {t_p:.2f} s -> {Kc / t_p:,.0f} samples/s; "
              f"60 s would take ~{t_p / Kc * K:.0f} s; max |diff nu_fil| vs compiled {dp:.1e}")
        return {"version": control.__version__, "horizon_s": seconds, "samples": Kc,
                "seconds": t_p, "samples_per_s": Kc / t_p, "extrapolated_60s_s": t_p / Kc * K,
                "max_diff_nu_fil_vs_compiled": dp,
                "note": "discrete-time nlsys (dt = 1e-4); continuous-time cannot express the loop"}
    except ImportError as exc:
        print("python-control : not installed")
        return {"error": f"python-control not installed: {exc}"}


def _scaling_rows(loop, P, inputs, seconds: float) -> dict:
    """The compiled loop over ``seconds`` for platoons of 2 to 100 cars: ns per sample and follower."""
    from platoon_smo.simulation.plant import build_platoon

    Ks = int(round(seconds / P.dt))
    scaling = []
    print(f"scaling ({seconds:g} s, {Ks} samples):")
    for N in (2, 5, 10, 20, 50, 100):
        plN = build_platoon(P, N)
        tN, _ = _best(lambda: loop.run(plN, inputs(Ks)), 1)
        per = tN / (Ks * (N - 1))
        scaling.append({"vehicles": N, "seconds": tN, "ns_per_sample_per_follower": per * 1e9})
        print(f"  N = {N:3d}: {tN:7.3f} s   {per * 1e9:6.0f} ns per sample per follower")
    return {"horizon_s": seconds, "samples": Ks, "runs": scaling}


if __name__ == "__main__":
    raise SystemExit(main())
