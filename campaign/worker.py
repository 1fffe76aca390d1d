"""What a Dask worker runs: a chunk of runs through the compiled closed loop, and each run's outcomes.

A worker process keeps one cache (:func:`loop_for`): the numeric design and the compiled loop of each
(params, design, deploy option, tau, dt, method) are built or loaded once, on first use
(:func:`platoon_smo.simulation.driver.build_driver` keeps its own content-addressed cache on disk, so
a second worker on the same machine only loads the library).  The attacks of Sec. VI built at the
nominal point (knowledge "nominal") are cached the same way.

One run (:func:`run_one`):

1. the world: the true leader's engine tau_{i-1} = tau_hat / r_tau (tau_hat = r_tau tau_{i-1} of the
   params file, what car i's model uses: `ass:sys_uncertainty`), car i's own tau (known to car i, so
   the design is built at it), noise zeta~ uniform on noise * zeta_bar (`ass:bound`), N cars;
2. the attack on ``link`` from ``onset``: none; a step of ``magnitude`` on one channel of y~ or on the
   received u_{i-1}; or Sec. VI's construction (:func:`platoon_smo.simulation.scenarios.build_scenario`)
   scaled by ``magnitude``, built at the nominal point and replayed ("nominal") or rebuilt in the run's
   world ("exact"); either way built with the raw step's loop (:meth:`CompiledLoop.run`, the paper's
   setting: observer at the true state, the e1(0) = 0 thresholds), whatever detector then replays it;
3. the compiled loop (or the fault hook, :mod:`.plugins`) with the detector of the run's deploy option
   (:data:`platoon_smo.campaign.plugins.DETECTORS`): the bundle's fault policy ``smo_update``
   (:meth:`~platoon_smo.simulation.driver.CompiledLoop.run` with ``detector="policy"``, options "paper" and "stabilised": the
   deployed detector) or the raw ``smo_step`` of ``platoon-smo simulate`` (option "legacy"); the observer
   started at the true state (start "true") or from the first measurement as the deployed bundle's
   ``smo_init_from_measurement`` (start "measurement"; the policy does it in C, the legacy loop from
   :func:`measurement_start`); a leader
   manoeuvre (``leader`` > 0) is car 0's engine input d = leader sin(2 pi t / 20 s), added to the
   run after the attack is built (Sec. VI's constructions assume the paper's constant-speed leader;
   the loop is linear, so the stealthy construction, a difference of two worlds with the same
   leader, stays exact); the profile axes (:func:`_profile_inputs`, :mod:`platoon_smo.simulation.profiles`):
   a noise shape inside the bound on the monitored link (through delta_y, the uniform part's bound reduced
   to match), and a leader profile other than "sine" (car 0's d, the platoon started at its speed before
   the attack is built);
4. the outcomes (:data:`OUTCOME_COLUMNS`, :func:`measure`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from platoon_smo.common.errors import SignalError
from platoon_smo.common.io import dumps_json

from . import plugins
from .spec import CHANNELS, LEADER_PERIOD, PROFILE_DEFAULTS, RATE_AXES, params_from_fields

__all__ = ["WorkerSpec", "LoopEntry", "loop_for", "single_threaded_blas", "world_params", "run_one", "run_chunk",
           "measure", "measurement_start", "OUTCOME_COLUMNS", "RATE_OUTCOME_COLUMNS", "clear_cache", "run_rates"]

#: outcome columns -> dtype ("f8" NaN where undefined, "bool", "str")
OUTCOME_COLUMNS = {
    "alarm": "bool",  #: any alarm on the monitored link (the detector holds alarms for t < t_transient)
    "first_alarm": "f8",  #: time of the first alarm sample [s]
    "alarm_at_end": "bool",  #: the alarm is still raised at the last sample (a latched alarm)
    "alarm_fraction": "f8",  #: share of the samples at t >= t_transient with the alarm raised
    "alarm_before_onset": "bool",  #: an alarm at some t < onset (attack runs)
    "detected": "bool",  #: an alarm at some t >= onset (attack runs)
    "detection_delay": "f8",  #: first alarm at t >= onset minus onset [s]; NaN if none or alarm before onset
    "alarm_any_link": "bool",  #: any link's detector raised an alarm
    "crash": "bool",  #: the gap of the monitored link reached 0
    "crash_time": "f8",  #: [s]
    "closing_speed": "f8",  #: v_i - v_{i-1} at the crash [m/s] (> 0: car i runs into car i-1)
    "min_gap": "f8",  #: smallest true gap of the monitored link [m]
    "crash_any_link": "bool",
    "min_gap_any_link": "f8",
    "margin_1": "f8",  #: smallest distance of nu_fil to the nearer threshold, t >= t_transient, y channel 1
    "margin_2": "f8",
    "margin_3": "f8",
    "margin_4": "f8",
    "min_margin": "f8",  #: smallest of margin_1..4 (< 0: the EOI left the band, an alarm)
    "armed_at": "f8",  #: first sample at t >= t_transient with the monitored link's detector armed [s] (NaN: never)
    "unusable": "f8",  #: samples of the monitored link the policy bridged (NaN / implausible; legacy: 0)
    "trust_points": "f8",  #: trust points of the monitored link's policy, its first start included (legacy: 0)
    "build": "str",  #: content key of the compiled loop that ran (platoon_smo.simulation.driver)
    "error": "str",  #: "" or the SignalError of a run the loop refused
}

#: the outcome columns a campaign with sensor rates adds (:data:`platoon_smo.campaign.spec.RATE_AXES`)
RATE_OUTCOME_COLUMNS = {
    "blind_fraction": "f8",  #: share of the samples at t >= t_transient with the monitored link's detector not
    #: armed (policy: not in phase NORMAL; legacy: 0); the blind time of a lost V2V message, a gap, a hold
    "lost_messages": "f8",  #: V2V messages of the monitored link lost
}


@dataclass(frozen=True)
class WorkerSpec:
    """What every run of a campaign shares (small and picklable: sent with every chunk)."""

    params: dict  #: platoon_smo.campaign.spec.params_fields of the params file
    dt: float
    method: str
    t_end: float
    link: int
    build_dir: str | None = None

    @property
    def n_steps(self) -> int:
        """Samples per run K."""
        return int(round(self.t_end / self.dt))

    @property
    def params_key(self) -> str:
        """Hash of the params (part of the cache key)."""
        return hashlib.sha256(dumps_json(self.params).encode()).hexdigest()[:16]


@dataclass
class LoopEntry:
    """A numeric design and its compiled loop, cached per worker process."""

    key: tuple
    params: object  #: Params the design was built at (tau = the run's tau)
    nd: object
    loop: object
    t_transient: float
    build: str
    guess: object = None  #: the bundle's smo_gen_guess as a CasADi function (start = "measurement"), lazily


def measurement_start(entry: LoopEntry, platoon, inputs) -> tuple[np.ndarray, np.ndarray]:
    """(xt0 (N-1, 6), z0 (N-1, h)) from each link's first measurement y~(0), noise and attack included:
    what the deployed bundle's ``smo_init_from_measurement`` computes (the same generated expression,
    x~(0) = C~^+ (y~(0) - c~), z(0) = y2(0), :func:`platoon_smo.codegen.observer.build_functions`)."""
    from platoon_smo.simulation.noise import noise_block

    with _LOCK:
        if entry.guess is None:
            from platoon_smo.codegen.observer import build_functions

            entry.guess = build_functions(entry.nd, entry.loop.dt, entry.loop.method)["smo_gen_guess"]
    N = platoon.n
    y = platoon.measure(platoon.s0) + noise_block(inputs.seed, 0, 1, N - 1, inputs.zeta_bar, inputs.hold)[0]
    y[inputs.link - 1] += inputs.delta_y[0]
    xt0, z0 = [], []
    for j in range(N - 1):
        a, b = entry.guess(y[j])
        xt0.append(np.asarray(a, dtype=float).reshape(-1))
        z0.append(np.asarray(b, dtype=float).reshape(-1))
    return np.array(xt0), np.array(z0).reshape(N - 1, entry.nd.h)


_LOCK = threading.RLock()
_LOOPS: dict[tuple, LoopEntry] = {}
_ATTACKS: OrderedDict = OrderedDict()
_MAX_ATTACKS = 8  # each holds (K, 5) doubles: 24 MB at 60 s and dt = 1e-4


def clear_cache() -> None:
    """Forget the cached loops and nominal attacks of this process (tests, benchmarks)."""
    with _LOCK:
        _LOOPS.clear()
        _ATTACKS.clear()


def single_threaded_blas() -> bool:
    """Limit BLAS to one thread in this process; False if threadpoolctl is not installed.

    Called by every chunk (:func:`run_chunk`), so that every run of a campaign computes with the same
    BLAS (its results cannot depend on how many threads a BLAS call happened to get), and because the
    workers are the parallelism: with OpenBLAS's default threads on a 2-core machine one 8 x 8 expm (each
    car's exact ZOH step, :func:`platoon_smo.simulation.plant.build_platoon`) took 8 ms instead of
    12 us (thread start-up and sync, not arithmetic; bench/bench_campaign.py).  The limit stays for the
    life of the process: a worker process is the campaign's; the in-process cluster of
    :func:`platoon_smo.campaign.engine.run_campaign` restores the caller's limits when it ends.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return False
    threadpool_limits(1)
    return True


def loop_for(ws: WorkerSpec, design: str, deploy: str, tau: float) -> LoopEntry:
    """The cached design and compiled loop for (params, design, deploy, tau, dt, method); built on first use."""
    key = (ws.params_key, design, deploy, float(tau), ws.dt, ws.method, ws.build_dir)
    e = _LOOPS.get(key)
    if e is not None:
        return e
    with _LOCK:
        e = _LOOPS.get(key)
        if e is None:
            from platoon_smo.simulation.driver import build_driver

            P = dataclasses.replace(params_from_fields(ws.params), tau=float(tau))
            order_s, h_s = design.split(":")
            nd = plugins.design_for(tuple(int(c) for c in order_s), int(h_s), P, deploy)
            loop = build_driver(nd, ws.dt, ws.method, ws.build_dir, residuals=plugins.uses_residuals(deploy))
            tt = float(loop.bundle_summary["default_config"]["t_transient"])
            e = LoopEntry(key, P, nd, loop, tt, loop.path.parent.name)
            _LOOPS[key] = e
    return e


def world_params(entry: LoopEntry, r_tau: float, noise: float):
    """The true world's Params: tau_{i-1} = tau_hat / r_tau, zeta_bar scaled by ``noise``."""
    P = entry.params
    tau_hat = P.r_tau * P.tau_prev
    return dataclasses.replace(P, r_tau=float(r_tau), tau_prev=tau_hat / float(r_tau),
                               zeta_bar=tuple(float(noise) * z for z in P.zeta_bar))


def run_rates(row: dict):
    """The run's :class:`~platoon_smo.simulation.rates.SensorRates` (the defaults where the table has no rates)."""
    from platoon_smo.simulation.rates import SensorRates

    kw = {a: row[a] for a in RATE_AXES if a in row}
    return SensorRates(**{a: (str(v) if a == "v2v_lost" else float(v)) for a, v in kw.items()})


def _inputs(ws: WorkerSpec, du, dy, seed: int, zeta_bar, leader: float = 0.0, rates=None):
    """LoopInputs of one run; ``leader`` > 0 adds the leader's manoeuvre as car 0's engine input d; ``rates``
    (a SensorRates) the sensor rates and V2V loss (None: every sample)."""
    from platoon_smo.simulation.loop import LoopInputs

    K = ws.n_steps
    hs = {} if rates is None or rates.default else rates.holds(ws.dt)
    if leader:
        d = float(leader) * np.sin(2 * np.pi * np.arange(K) * ws.dt / LEADER_PERIOD)
        return LoopInputs(K, ws.link, du, dy, 0, d, int(seed), 1, np.asarray(zeta_bar, float), K, **hs)
    return LoopInputs(K, ws.link, du, dy, -1, np.zeros(K), int(seed), 1, np.asarray(zeta_bar, float), K, **hs)


# ---------------------------------------------- realistic healthy inputs: noise shapes, leader

def _profile_knobs(row: dict) -> dict:
    """The run's profile axes (:data:`platoon_smo.campaign.spec.PROFILE_AXES`; a row without them: defaults)."""
    return {k: row.get(k, v) for k, v in PROFILE_DEFAULTS.items()}


def _profile_platoon(row: dict, platoon):
    """The platoon at the leader profile's starting speed (``sine``: as built, Table 1's start)."""
    from platoon_smo.simulation.profiles import initial_speed, platoon_at_speed

    v0 = initial_speed(_profile_knobs(row)["leader_profile"])
    return platoon if v0 is None else platoon_at_speed(platoon, v0)


def _profile_inputs(ws: WorkerSpec, row: dict, platoon, du, dy, seed: int, zeta_bar, rates=None):
    """LoopInputs of one run with its noise shape (added to ``dy`` in place, the uniform part's bound reduced),
    its leader profile (car 0's d) and its sensor ``rates`` (:func:`_inputs`); the profile axes at their
    defaults: exactly :func:`_inputs`."""
    from platoon_smo.simulation.loop import LoopInputs
    from platoon_smo.simulation.profiles import apply_noise_shape, leader_drive

    kn = _profile_knobs(row)
    zb = np.asarray(zeta_bar, float)
    if kn["noise_shape"] != "uniform":
        zb = apply_noise_shape(dy, kn["noise_shape"], kn["noise_channel"], float(kn["noise_shape_fraction"]), zb,
                               ws.dt, seed)
    if kn["leader_profile"] == "sine":
        return _inputs(ws, du, dy, seed, zb, float(row["leader"]), rates)
    K = ws.n_steps
    d = leader_drive(kn["leader_profile"], platoon, K, seed).d
    hs = {} if rates is None or rates.default else rates.holds(ws.dt)
    return LoopInputs(K, ws.link, du, dy, 0, d, int(seed), 1, zb, K, **hs)


def _context(ws: WorkerSpec, entry: LoopEntry, world, platoon, seed: int, onset: float):
    from platoon_smo.simulation.scenarios import SimContext

    run = lambda inp: entry.loop.run(platoon, inp)  # noqa: E731
    return SimContext(world, entry.nd, platoon, run, ws.n_steps, int(seed), link=ws.link, hold=1,
                      decimate=ws.n_steps, t_on=float(onset))


def _nominal_attack(ws: WorkerSpec, entry: LoopEntry, cls: str, onset: float) -> tuple[np.ndarray, np.ndarray]:
    """Sec. VI's construction at the nominal point (the params file's world and seed, link + 1 cars)."""
    key = (entry.key, cls, float(onset), ws.n_steps, ws.link)
    with _LOCK:
        hit = _ATTACKS.get(key)
        if hit is not None:
            _ATTACKS.move_to_end(key)
            return hit
        from platoon_smo.simulation.plant import build_platoon
        from platoon_smo.simulation.scenarios import build_scenario

        P = entry.params
        platoon = build_platoon(P, ws.link + 1, ws.dt)
        sc = build_scenario(cls, _context(ws, entry, P, platoon, P.seed, onset))
        hit = (sc.inputs.delta_u.copy(), sc.inputs.delta_y.copy())
        _ATTACKS[key] = hit
        while len(_ATTACKS) > _MAX_ATTACKS:
            _ATTACKS.popitem(last=False)
        return hit


def _colmin(x: np.ndarray) -> np.ndarray:
    """Column minima of a C-contiguous (K, p) array; the same values as ``x.min(axis=0)``, 8x faster for
    p = 4 (numpy reduces a narrow axis 0 element by element; here 64 rows at a time, then the rest)."""
    K, p = x.shape
    m = K - K % 64
    parts = []
    if m:
        parts.append(x[:m].reshape(-1, 64 * p).min(axis=0).reshape(64, p).min(axis=0))
    if m < K:
        parts.append(x[m:].min(axis=0))
    return np.min(parts, axis=0)


def measure(res, onset: float, t_transient: float, link: int, trace=None) -> dict:
    """The outcomes of one run (see :data:`OUTCOME_COLUMNS`) from its LoopResult; ``trace`` is the
    :class:`~platoon_smo.simulation.driver.PolicyTrace` of a policy run (the margins then count only the
    armed samples at t >= t_transient: while the policy holds its alarm the thresholds are not in force)."""
    j = link - 1
    dt = res.dt
    al = np.flatnonzero(res.alarm)
    nan = float("nan")
    out = {"alarm": bool(al.size), "first_alarm": float(al[0] * dt) if al.size else nan,
           "alarm_before_onset": False, "detected": False, "detection_delay": nan}
    if np.isfinite(onset):
        k_on = int(np.ceil(onset / dt - 1e-9))
        before = bool(al.size and al[0] < k_on)
        after = al[al >= k_on]
        out["alarm_before_onset"] = before
        out["detected"] = bool(after.size)
        if after.size and not before:
            out["detection_delay"] = float(after[0] * dt - onset)
    out["alarm_at_end"] = bool(res.alarm[-1])
    k_tr0 = min(int(np.ceil(t_transient / dt - 1e-9)), res.alarm.size - 1)
    out["alarm_fraction"] = float(np.count_nonzero(res.alarm[k_tr0:]) / (res.alarm.size - k_tr0))
    out["alarm_any_link"] = bool(np.any(res.first_alarm >= 0))
    fc = int(res.first_crash[j])
    out["crash"] = fc >= 0
    out["crash_time"] = float(fc * dt) if fc >= 0 else nan
    out["closing_speed"] = float(-res.crash_rel_speed[j]) if fc >= 0 else nan
    out["min_gap"] = float(res.min_gap[j])
    out["crash_any_link"] = bool(np.any(res.first_crash >= 0))
    out["min_gap_any_link"] = float(np.min(res.min_gap))
    k_tr = int(np.ceil(t_transient / dt - 1e-9))
    if trace is not None:
        k0 = min(k_tr, res.alarm.size)
        on = np.flatnonzero(trace.armed[k0:])
        out["armed_at"] = float((on[0] + k0) * dt) if on.size else nan
        out["unusable"] = float(trace.n_unusable[j])
        out["trust_points"] = float(trace.n_trust[j])
        keep = trace.armed[k_tr:].astype(bool) if k_tr < res.nu_fil.shape[0] else np.zeros(0, bool)
        if keep.all():
            keep = None  # every sample: the fast path below
    else:
        out["armed_at"] = float(min(k_tr, res.alarm.size - 1) * dt)
        out["unusable"] = 0.0
        out["trust_points"] = 0.0
        keep = None
    if k_tr < res.nu_fil.shape[0] and (keep is None or keep.any()):
        nu, hi, lo = res.nu_fil[k_tr:], res.threshold[k_tr:], res.threshold_lo[k_tr:]
        if keep is not None:
            nu, hi, lo = nu[keep], hi[keep], lo[keep]
        buf = np.subtract(hi, nu)
        m = _colmin(buf)
        np.subtract(nu, lo, out=buf)
        m = np.minimum(m, _colmin(buf))
    else:
        m = np.full(4, nan)
    for c in range(4):
        out[f"margin_{c + 1}"] = float(m[c])
    out["min_margin"] = float(np.min(m))
    return out


def run_one(ws: WorkerSpec, row: dict) -> tuple[dict, float]:
    """One run; returns (outcomes, seconds spent inside the compiled loop of the measured run)."""
    from platoon_smo.simulation.plant import build_platoon

    entry = loop_for(ws, row["design"], row["deploy"], row["tau"])
    world = world_params(entry, row["r_tau"], row["noise"])
    platoon = _profile_platoon(row, build_platoon(world, int(row["vehicles"]), ws.dt))
    K = ws.n_steps
    cls, onset, m, seed = row["class"], float(row["onset"]), float(row["magnitude"]), int(row["seed"])
    t = np.arange(K) * ws.dt
    du, dy = np.zeros(K), np.zeros((K, 4))
    try:
        if cls == "step":
            kind, col = CHANNELS[row["channel"]]
            on = np.where(t >= onset, m, 0.0)
            if kind == "u":
                du = on
            else:
                dy[:, col] = on
        elif cls != "healthy":
            if row["knowledge"] == "nominal":
                ndu, ndy = _nominal_attack(ws, entry, cls, onset)
                du, dy = m * ndu, m * ndy
            else:
                from platoon_smo.simulation.scenarios import build_scenario

                sc = build_scenario(cls, _context(ws, entry, world, platoon, seed, onset))
                du, dy = m * sc.inputs.delta_u, m * sc.inputs.delta_y
        inputs = _profile_inputs(ws, row, platoon, du, dy, seed, world.zeta_bar, run_rates(row))
        trace = None
        if plugins.uses_policy(row["deploy"]) and row["fault"] == plugins.BUILTIN_FAULT:
            t0 = time.perf_counter()
            res = entry.loop.run(platoon, inputs, detector="policy", start=row["start"])
            trace = res.policy
        else:
            initial = measurement_start(entry, platoon, inputs) if row["start"] == "measurement" else None
            t0 = time.perf_counter()
            res = plugins.run_with_fault(entry.loop, platoon, inputs, row["fault"], initial=initial,
                                         detector="policy" if plugins.uses_policy(row["deploy"]) else "legacy")
        loop_s = time.perf_counter() - t0
    except SignalError as exc:
        out = {k: (False if v == "bool" else "" if v == "str" else float("nan"))
               for k, v in {**OUTCOME_COLUMNS, **RATE_OUTCOME_COLUMNS}.items()}
        out["build"], out["error"] = entry.build, str(exc)
        return out, 0.0
    out = measure(res, onset, entry.t_transient, ws.link, trace)
    out.update(_blind(res, entry.t_transient, ws.link, trace))
    out["build"], out["error"] = entry.build, ""
    return out, loop_s


def _blind(res, t_transient: float, link: int, trace) -> dict:
    """:data:`RATE_OUTCOME_COLUMNS` of one run: the blind share after t_transient and the lost messages."""
    k_tr = min(int(np.ceil(t_transient / res.dt - 1e-9)), res.alarm.size - 1)
    blind = 0.0 if trace is None else float(1.0 - np.count_nonzero(trace.armed[k_tr:]) / (res.alarm.size - k_tr))
    lost = res.extra.get("n_lost")
    return {"blind_fraction": blind, "lost_messages": float(lost[link - 1]) if lost is not None else 0.0}


def run_chunk(ws: WorkerSpec, rows: dict) -> dict:
    """All runs of one chunk (``rows``: input columns of the run table); the Dask task.

    Returns ``{"columns": outcome columns (numpy), "seconds": wall time of the chunk, "loop_seconds":
    time inside the compiled loop, "pid": the worker process}``; timings never reach runs.parquet.
    """
    t0 = time.perf_counter()
    single_threaded_blas()
    n = len(rows["run"])
    kinds = {**OUTCOME_COLUMNS, **(RATE_OUTCOME_COLUMNS if "v2v_loss" in rows else {})}
    cols = {k: [] for k in kinds}
    loop_s = 0.0
    for i in range(n):
        o, s = run_one(ws, {k: v[i] for k, v in rows.items()})
        loop_s += s
        for k in kinds:
            cols[k].append(o[k])
    out = {}
    for k, kind in kinds.items():
        out[k] = np.array(cols[k], dtype=bool if kind == "bool" else object if kind == "str" else np.float64)
    return {"columns": out, "seconds": time.perf_counter() - t0, "loop_seconds": loop_s, "pid": os.getpid()}
