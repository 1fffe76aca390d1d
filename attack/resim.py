"""Re-simulation of an optimal attack with the generated C observer in the compiled closed loop.

The program assumed ideal sliding, a noiseless observer and the threshold at its envelope; here the
same attack (exact between program samples, :mod:`.signals`) is injected into the compiled loop of
:mod:`platoon_smo.simulation.driver` (true platoon, Ploeg controller, generated SMO with sgn, EOI and the
event-based threshold of `thm:threshold`, seeded noise), and the verdict is measured: first alarm,
crash time and relative speed, min gap, margin to the threshold.  A noiseless run of the same attack
measures how well the program's linear model predicts the C observer's nu_fil.

The paper's hand-crafted attack of each class (Sec. VI, as built by
:func:`platoon_smo.simulation.scenarios.build_scenario`) is run on the same window for the comparison.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from platoon_smo.common.errors import ParameterError, SignalError
from platoon_smo.common.numbers import rnd_floats as _r
from platoon_smo.common.portable import mm, mv
from platoon_smo.designer.numeric import NumericDesign
from platoon_smo.simulation.loop import to_measurements

from .program import ClassResult, Solution
from .signals import attack_on_grid
from .spec import TAIL as _TAIL

__all__ = ["Resim", "resimulate", "handcrafted", "loop_metrics", "simulator", "TAIL"]


@dataclass
class Resim:
    """One re-simulation: the attack applied at the simulation rate and the loop's result."""

    attack: np.ndarray  #: (K, 1+p) [Delta_u, Delta_y~(1..p)] at t = k dt
    inputs: object  #: platoon_smo.simulation.loop.LoopInputs of the noisy run
    result: object  #: platoon_smo.simulation.loop.LoopResult
    metrics: dict
    noiseless: object | None = None  #: LoopResult of the same attack without noise
    model_error: dict | None = None  #: predicted vs simulated nu_fil (noiseless run)


class simulator:  # noqa: N801 - a small cache object, used like a function
    """The compiled loop for a design (built once; cached by the simulation layer on disk)."""

    def __init__(self, nd: NumericDesign, build_root=None):
        from platoon_smo.simulation.driver import build_driver
        from platoon_smo.simulation.plant import build_platoon

        self.nd = nd
        self.drv = build_driver(nd, build_root=build_root)
        self.platoon = build_platoon(nd.params)
        self.dt = self.platoon.dt

    def run(self, inputs):
        """Run LoopInputs through the compiled loop."""
        return self.drv.run(self.platoon, inputs)

    def inputs(self, delta_u: np.ndarray, delta_y: np.ndarray, noise: bool = True, seed: int | None = None):
        """LoopInputs for link 1 of the two-car platoon."""
        from platoon_smo.simulation.loop import LoopInputs, measurement_zeta_bar

        P = self.nd.params
        K = delta_u.shape[0]
        zb = measurement_zeta_bar(self.nd, P.zeta_bar) if noise else np.zeros(4)  # (4,): 0 off the model
        return LoopInputs(K, 1, np.ascontiguousarray(delta_u, float), np.ascontiguousarray(delta_y, float), -1,
                          np.zeros(K), int(P.seed if seed is None else seed), 1, zb, 100)


def loop_metrics(res, t_from: float, t_transient: float, k_event: int | None = None) -> dict:
    """Verdict of one run: first alarm, crash, min gap (null after a crash), margins to the thresholds.

    Margins, the max |nu_fil| and "undetected" are taken from max(t_from, t_transient) to the crash
    (if any), else to the event sample ``k_event`` (default: the end of the run).
    """
    t = res.t
    fc = int(res.first_crash[0])
    k_end = fc if fc >= 0 else (t.size - 1 if k_event is None else int(k_event))
    sel = (t >= max(t_from, t_transient)) & (np.arange(t.size) <= k_end)
    if not sel.any():
        why = "crashes" if fc >= 0 else "ends"
        raise SignalError(f"the re-simulated run {why} at {k_end * res.dt:.6g} s, before the detector is judged "
                          f"(from max(start, t_transient) = {max(t_from, t_transient):.6g} s): there is nothing to "
                          "verify; the attack must run past that time")
    up = (res.threshold[sel] - res.nu_fil[sel]).min(axis=0)
    lo = (res.nu_fil[sel] - res.threshold_lo[sel]).min(axis=0)
    per = np.minimum(up, lo)
    fa = int(res.first_alarm[0])
    nu_max = np.abs(res.nu_fil[sel]).max(axis=0)
    return {"first_alarm_time": None if fa < 0 else _r(fa * res.dt),
            "undetected": bool(fa < 0 or fa > k_end),
            "verdict_until_time": _r(k_end * res.dt),
            "crash_time": None if fc < 0 else _r(fc * res.dt),
            "closing_speed_at_crash": None if fc < 0 else _r(-res.crash_rel_speed[0]),
            "min_gap": None if fc >= 0 else _r(res.gap[sel].min()) if sel.any() else None,
            "threshold_margin_per_channel": _r(per), "threshold_margin": _r(per.min()),
            "max_abs_nu_fil": _r(nu_max),
            "threshold_min": _r(res.threshold[sel].min(axis=0)),
            "from_time": _r(max(t_from, t_transient))}


#: seconds simulated past the event sample, so a crash at the event is seen despite sampling (defined in
#: :mod:`.spec`, where the command's checks read it without importing the solver stack)
TAIL = _TAIL


def _extended(cr: ClassResult, sol: Solution, tail_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """The solution's states and inputs up to the event plus ``tail_steps`` program steps: the
    program's own inputs after the event where it has them (bounded, constraints off), then the last
    input held."""
    k = sol.k
    W = sol.W[k:k + tail_steps]
    if W.shape[0] < tail_steps:
        W = np.vstack([W, np.repeat(sol.W[-1:], tail_steps - W.shape[0], axis=0)])
    Xt = cr.disc.simulate(sol.X[k], W)
    return np.vstack([sol.X[:k], Xt]), np.vstack([sol.W[:k], W])


def _full_attack(sim: simulator, cr: ClassResult, sol: Solution, tail: float = TAIL) -> tuple[np.ndarray, int]:
    """The attack at every simulation sample from 0 to the event plus ``tail`` (zeros before the start).

    Returns the (K, 1+4) attack (Delta_u, then the four measurements [gap, rel_speed, v, a]; zero on one
    outside the model) and the simulation sample of the event.
    """
    spec = cr.spec
    nt = int(np.ceil(tail / cr.disc.dt - 1e-9))
    X, W = _extended(cr, sol, nt)
    A = attack_on_grid(cr.disc, X, W, sim.dt, k_end=sol.k + nt)  # (., 1+p): Delta_u, the model's outputs
    A = np.hstack([A[:, :1], to_measurements(cr.disc.model.nd, A[:, 1:])])  # on the four measurements
    k0 = int(round(spec.start / sim.dt))
    if abs(k0 * sim.dt - spec.start) > 1e-9:
        raise ParameterError(f"attack start {spec.start!r} s is not a multiple of the simulation dt {sim.dt!r} s")
    full = np.zeros((k0 + A.shape[0], A.shape[1]))
    full[k0:] = A
    return full, k0 + int(round(sol.k * cr.disc.dt / sim.dt))


def resimulate(sim: simulator, cr: ClassResult, sol: Solution | None = None, seed: int | None = None,
               t_transient: float | None = None) -> Resim:
    """Run the optimal attack ``sol`` (default ``cr.best``) in the compiled loop, with and without noise.

    The run covers [0, start + event time + TAIL]; after the event sample the program's constraints
    are off, so the verdict "undetected" counts alarms before the crash (or before the event when
    there is no crash).
    """
    sol = cr.best if sol is None else sol
    tt = float(sim.drv.bundle_summary["default_config"]["t_transient"] if t_transient is None else t_transient)
    full, k_event = _full_attack(sim, cr, sol)
    inputs = sim.inputs(full[:, 0], full[:, 1:], noise=True, seed=seed)
    res = sim.run(inputs)
    quiet = sim.run(sim.inputs(full[:, 0], full[:, 1:], noise=False))
    metrics = loop_metrics(res, cr.spec.start, tt, k_event)
    metrics["noiseless"] = loop_metrics(quiet, cr.spec.start, tt, k_event)
    # the program's prediction of nu_fil at its samples vs the noiseless C run
    m = cr.disc.model
    step = int(round(cr.disc.dt / sim.dt))
    k0 = int(round(cr.spec.start / sim.dt))
    idx = k0 + step * np.arange(sol.k + 1)
    pred = mm(sol.X[: sol.k + 1], m.outputs["nu_fil"][0].T)
    got = quiet.nu_fil[idx]
    err = np.abs(pred - got).max(axis=0)
    gap_pred = mv(sol.X[: sol.k + 1], m.outputs["gap"][0][0])
    gap_err = float(np.max(np.abs(gap_pred - quiet.gap[idx])))
    model_error = {"max_abs_nu_fil_error": _r(err), "max_abs_gap_error": _r(gap_err),
                   "what": "program prediction at its samples vs the noiseless compiled loop"}
    return Resim(full, inputs, res, metrics, quiet, model_error)


def handcrafted(sim: simulator, cls: str, t_on: float, t_end: float | None = None,
                t_transient: float | None = None) -> dict:
    """The paper's hand-crafted attack of class ``cls`` (the ``simulate --scenario`` scenario) on [0, t_end].

    ``t_end`` defaults to the [simulation] horizon of the parameters, the one ``simulate`` runs: the scenario
    sizes its steps on the room the healthy run of the same length leaves below the thresholds, so only that
    horizon gives the very run of sim_<cls>.json (a 40 s run leaves more room than a 60 s one: the quantifiable
    steps were 0.3 % larger and crashed at 16.36 s instead of 16.37 s).
    """
    from platoon_smo.simulation.scenarios import SimContext, build_scenario

    P = sim.nd.params
    tt = float(sim.drv.bundle_summary["default_config"]["t_transient"] if t_transient is None else t_transient)
    t_end = float(P.t_end if t_end is None else t_end)
    K = int(round(t_end / sim.dt))  # as simulation.run.simulate
    ctx = SimContext(P, sim.nd, sim.platoon, sim.run, K, int(P.seed), t_on=t_on)
    sc = build_scenario(cls, ctx)
    res = sim.run(sc.inputs)
    out = loop_metrics(res, t_on, tt)
    # the same window as the other metrics: from the onset to the crash (after a crash the attack has
    # done its harm; the paper's ramp keeps growing there, which says nothing about ass:bound)
    fc = int(res.first_crash[0])
    k_end = fc if fc >= 0 else sc.delta.shape[0] - 1
    dmax = np.abs(sc.delta[int(round(t_on / sim.dt)): k_end + 1]).max(axis=0) if K > 0 else None
    out["max_abs_Delta"] = _r(dmax)
    out["max_abs_Delta_until_time"] = _r(k_end * sim.dt)
    out["exceeds_Delta_bar"] = bool(np.any(dmax > sim.nd.Delta_bar + 1e-12))
    out["description"] = sc.description
    return out
