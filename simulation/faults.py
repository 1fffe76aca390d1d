"""The fault-injection matrix, with the generated detector in the loop (``fault_driver.c``).

Every recording is the closed loop of two cars (the leader manoeuvring with seeded sinusoidal engine
inputs, noise uniform at Table 1's bounds zeta_bar, one new value per sample), run in C together with the
bundle's detector.  Two ways to run the detector are compared on the same recordings:

* ``policy``: the deployed use, ``smo_update`` (the fault policy of :mod:`platoon_smo.codegen.trust`: trust
  points, the residual window, the proven hold, plausibility limits) with the bundle's default thresholds;
* ``legacy``: the use the fault policy replaced, ``smo_step`` with the e1(0) = 0 thresholds, no plausibility limits, an
  unusable sample skipped (the old README's advice), a checkpoint written back as it is.

Faults act on the detector's data path (acquisition); the controller keeps its own sensor values, so all
fault cases of one seed share the plant trajectory.  Step attacks act on the link (controller and detector
see them).  Per case: latched alarm (an alarm in the last second), alarm samples, time to clear (from the
end of the fault until the detector is armed and silent for the rest of the run), max |nu_fil| and max
nu_fil / threshold after recovery, detection delay and the final estimate of an attack.

Outputs of :func:`write_matrix` (``--out``): ``faults.json``, ``faults.md``, ``fig_fault_alarm.png`` (the alarm
around three faults, legacy vs policy) and ``fig_fault_clear.png`` (time to clear against gap length).
"""

from __future__ import annotations

import copy
import ctypes
import dataclasses
import io
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from platoon_smo.common.channels import math_label
from platoon_smo.common.errors import ParameterError, SignalError
from platoon_smo.common.io import atomic_write_bytes, atomic_write_text, write_json
from platoon_smo.common.numbers import readable
from platoon_smo.designer.numeric import NumericDesign

from .loop import MEASUREMENTS, measurement_zeta_bar, observer_rows
from .noise import loss_key, seed_key
from .plant import build_platoon
from .rates import SensorRates
from .run import rounded

__all__ = ["Case", "CaseResult", "FaultRig", "build_rig", "default_cases", "leader_profile", "run_matrix",
           "write_matrix", "healthy_counts", "FAULT_PROFILE_DEFAULTS", "MODES", "KINDS", "ATTACK_CHANNELS", "FIELDS",
           "GAP_LENGTHS",
           "FAULT_FILES"]

_DRIVER_C = Path(__file__).with_name("fault_driver.c")

#: the recordings' drive and noise (FaultRig.profile): "default" = the matrix's seeded sinusoids from Table 1's start;
#: otherwise a profile of simulation.profiles (hard_brake, city, highway, wltc) and a noise shape inside the bound
FAULT_PROFILE_DEFAULTS = {"leader_profile": "default", "noise_shape": "uniform", "noise_channel": "all",
                          "noise_shape_fraction": 0.5}

#: detector modes of fault_driver.c
MODES = {"policy": 0, "legacy": 1}
#: detector-side fault kinds of fault_driver.c
KINDS = {"none": 0, "nan": 1, "freeze": 2, "spike": 3, "restart": 4, "restore": 5}
#: attacked channel -> index in fault_driver.c (y~ order, then u_prev)
ATTACK_CHANNELS = {"gap": 0, "rel_speed": 1, "v": 2, "a": 3, "u_prev": 4}
#: fields of the detector's sample, bit index of the fault mask
FIELDS = {"u_prev": 0, "u": 1, "gap": 2, "rel_speed": 3, "v": 4, "a": 5}
#: gap lengths of the matrix [s]
GAP_LENGTHS = (0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0)
#: files written by write_matrix
FAULT_FILES = ("faults.json", "faults.md", "fig_fault_alarm.png", "fig_fault_clear.png")

#: seconds at the end of a run that decide "latched"
_LATCH_S = 1.0
#: estimate criterion of a step attack: within 20 % by the end of a 15 s window
_EST_RTOL = 0.2
_EST_WINDOW = 15.0
_DETECT_S = 2.0


#: FaultRig.run_shared: the worlds (leader drive, noise shape), snapshots and results a rig keeps at most, and the
#: fewest shared first samples worth a snapshot
_MAX_WORLDS = 8
_MAX_SNAPSHOTS = 64
_MAX_RESULTS = 4096
_MIN_SHARED_SAMPLES = 1000


def _fault_samples(case: "Case", dt: float) -> int:
    """The samples of the case's fault (fd_inputs.n): a burst, a freeze, a spike, the checkpoint's age; else 0."""
    return max(1, int(round(case.duration / dt))) if case.kind in ("nan", "freeze", "spike", "restore") else 0


def _split_sample(case: "Case", dt: float, K: int) -> int:
    """The first sample at which the case's inputs act in fault_driver.c: the sample before the fault (where the
    thresholds before it are taken), the fault's end (the run is judged from there), the attack's onset, and the
    checkpoint a restore writes back (saved n samples before the fault).  Before it, the recording is the one of
    any case with the same length, mode, n_stuck and world."""
    k0 = int(round(case.t0 / dt))
    first = [k0 - 1, int(round(case.t_end_fault / dt)), K]
    if case.attack:
        first.append(int(round((case.t0 if case.t_attack is None else case.t_attack) / dt)))
    if case.kind == "restore":
        first.append(k0 - _fault_samples(case, dt))
    return min(first)


_D, _I, _L = ctypes.POINTER(ctypes.c_double), ctypes.c_int, ctypes.c_long


class _FdInputs(ctypes.Structure):
    """fd_inputs of fault_driver.c, field by field (checked against its layout table when the rig loads)."""

    _fields_ = [("K", _L), ("Ad", _D), ("Bd", _D), ("s0", _D), ("L", ctypes.c_double), ("r", ctypes.c_double),
                ("h_ref", ctypes.c_double), ("key", ctypes.c_uint64), ("zeta_bar", _D), ("d", _D), ("atk_ch", _I),
                ("atk_amp", ctypes.c_double), ("k_atk", _L), ("kind", _I), ("k0", _L), ("n", _L), ("mask", _I),
                ("value", ctypes.c_double), ("k_eval", _L), ("mode", _I), ("n_stuck", _I), ("every", _L),
                ("n_hold_y", ctypes.POINTER(ctypes.c_long)), ("n_hold_u", _L), ("loss", ctypes.c_double),
                ("loss_key", ctypes.c_uint64), ("lost_nan", _I), ("dy", _D)]


class _Metrics(ctypes.Structure):
    """fd_metrics of fault_driver.c, field by field."""

    _fields_ = [("n_alarm", ctypes.c_long), ("n_alarm_after", ctypes.c_long), ("k_last_alarm", ctypes.c_long),
                ("k_first_alarm_eval", ctypes.c_long), ("k_last_rearm", ctypes.c_long),
                ("n_unusable", ctypes.c_long), ("n_trust", ctypes.c_long), ("n_numeric", ctypes.c_long),
                ("n_held", ctypes.c_long), ("restore_rc", ctypes.c_long), ("n_lost", ctypes.c_long),
                ("k_tight", ctypes.c_long),
                ("max_abs_nu_fil", ctypes.c_double * 4), ("max_ratio", ctypes.c_double * 4),
                ("estimate_final", ctypes.c_double * 4), ("estimate_mean_last", ctypes.c_double * 4)]


@dataclass(frozen=True)
class Case:
    """One row of the matrix: a detector-side fault, a step attack, or nothing (healthy).

    t0 [s]: the fault's start (restart / restore: its instant); duration [s]: NaN burst, gap, freeze
    length, or how old the restored checkpoint is; fields: which sample fields it hits; value: the spike's
    value (restore: 1 = corrupt the checkpoint's counter).
    """

    name: str
    group: str
    kind: str = "none"
    t0: float = 0.0
    duration: float = 0.0
    fields: tuple[str, ...] = ()
    value: float = 0.0
    attack: str | None = None
    amplitude: float = 0.0
    n_stuck: int = -1  #: >= 0: the policy's stuck-sensor detection (cfg.n_stuck) for this case; -1: default (off)
    t_attack: float | None = None  #: attack onset when it differs from t0 (an attack after a fault)

    @property
    def t_end_fault(self) -> float:
        """When the fault is over (the run is judged from here; an attack: its onset)."""
        if self.attack:
            return self.t0 if self.t_attack is None else self.t_attack
        if self.kind in ("nan", "freeze"):
            return self.t0 + self.duration
        if self.kind == "spike":
            return self.t0 + max(self.duration, 0.0)
        return self.t0


def default_cases(t_fault: float = 10.0, t_attack: float = 5.0) -> list[Case]:
    """The matrix: NaN bursts, gaps, freezes, a restart, restores, spikes and step attacks."""
    ys = ("gap", "rel_speed", "v", "a")
    cases = [Case("healthy", "healthy")]
    for g in (0.01, 0.1, 0.5, 1.0, 5.0):
        cases.append(Case(f"nan_v_{g:g}s", "nan burst", "nan", t_fault, g, ("v",)))
    for g in GAP_LENGTHS:
        cases.append(Case(f"gap_{g:g}s", "data gap", "nan", t_fault, g, tuple(FIELDS)))
    for g in (0.1, 0.5, 1.0, 2.0):
        cases.append(Case(f"freeze_{g:g}s", "sensor freeze", "freeze", t_fault, g, ys))
    for g in (0.5, 1.0, 2.0):  # with stuck detection for sensors refreshing at >= 100 Hz
        cases.append(Case(f"freeze_{g:g}s_stuck100", "sensor freeze", "freeze", t_fault, g, ys, n_stuck=100))
    cases.append(Case("restart", "restart", "restart", t_fault))
    cases.append(Case("restore_stale_2s", "checkpoint", "restore", t_fault, 2.0))
    cases.append(Case("restore_corrupt", "checkpoint", "restore", t_fault, 2.0, value=1.0))
    for v in (1e3, 1e50, 1e300):
        for f in ("u_prev",) + ys:
            cases.append(Case(f"spike_{f}_{v:g}", "spike", "spike", t_fault, 1e-4, (f,), v))
    for ch, amp in (("gap", 2.0), ("rel_speed", 0.5), ("v", -0.5), ("a", -1.0), ("u_prev", 1.0)):
        cases.append(Case(f"attack_{ch}", "step attack", attack=ch, amplitude=amp, t0=t_attack))
    # the blind spot: a gap bias already present at a trust point (a restart at the attack's onset)
    cases.append(Case("attack_gap_at_restart", "step attack", "restart", t_attack, attack="gap", amplitude=2.0))
    # what a trust point costs: the same attacks starting 1 s after a restart (thresholds still narrowing)
    for ch, amp in (("v", -0.5), ("a", -1.0)):
        cases.append(Case(f"attack_{ch}_1s_after_restart", "step attack", "restart", t_attack, attack=ch,
                          amplitude=amp, t_attack=t_attack + 1.0))
    return cases


def leader_profile(seed: int, t: np.ndarray) -> np.ndarray:
    """The leader's engine input [m/s^2]: three seeded sinusoids (0.2-0.8 m/s^2, 0.1-1 rad/s), 0 at t = 0."""
    rng = np.random.default_rng(seed)
    d = np.zeros_like(t)
    for _ in range(3):
        A, w, ph = rng.uniform(0.2, 0.8), rng.uniform(0.1, 1.0), rng.uniform(0, 2 * np.pi)
        d += A * np.sin(w * t + ph) - A * np.sin(ph)
    return d


@dataclass
class CaseResult:
    """The metrics of one case in one mode on one seed (JSON-ready via :meth:`as_dict`)."""

    case: str
    mode: str
    seed: int
    t_end: float
    latched: bool
    alarm_samples: int
    alarm_samples_after: int
    time_to_clear: float | None  #: s after the fault's end; None when latched
    detection_delay: float | None  #: attacks: s from the onset to the first alarm
    max_abs_nu_fil: list  #: after recovery, per channel (y order)
    max_ratio: list  #: nu_fil / threshold after recovery, per channel
    estimate: list  #: mean over the last second
    unusable: int
    trust_points: int
    refused_steps: int  #: legacy: steps refused as non-finite (a wedged state)
    restore_rc: int
    time_to_sensitive: float | None = None  #: s after the fault's end until every finite threshold is within
    #: twice its pre-fault value again (None: never, or no fault)
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        """Rounded dict."""
        return rounded(self.__dict__)


@dataclass
class FaultRig:
    """The built fault driver for one design, dt and method, with the platoon of the parameters."""

    lib: ctypes.CDLL
    path: Path
    nd: NumericDesign
    dt: float
    summary: dict
    #: the sensor rates and V2V loss of every recording (default: every sample, nothing lost)
    rates: SensorRates = field(default_factory=SensorRates)
    #: the leader's drive and the noise shape of every recording (simulation.profiles; default: the matrix's
    #: seeded sinusoids from Table 1's start, uniform noise)
    profile: dict = field(default_factory=lambda: dict(FAULT_PROFILE_DEFAULTS))

    def __post_init__(self):
        self.platoon = build_platoon(self.nd.params, 2, self.dt)
        self.state = ctypes.create_string_buffer(self.lib.fd_sizeof(2))
        self.ckpt = ctypes.create_string_buffer(self.lib.fd_sizeof(2))
        #: what :meth:`run_shared` reuses within this rig (never on disk): the recordings' worlds, the snapshots of
        #: their shared first samples (fd_prefix) and the results, each keyed by everything that determines it
        self._worlds: dict = {}
        self._snapshots: dict = {}
        self._results: dict = {}

    @property
    def policy(self) -> dict:
        """The bundle's trust-point policy report (design.json)."""
        return self.summary["trust_policy"]

    def _world_key(self) -> str:
        """What every recording of this rig shares besides its case, mode, seed and length (rates and profile)."""
        return repr((self.rates, sorted(self.profile.items())))

    def _shared_world(self, K: int, seed: int):
        """:meth:`_world`, computed once per (K, seed, rates and profile) for the last few."""
        key = (K, seed, self._world_key())
        if key not in self._worlds:
            if len(self._worlds) >= _MAX_WORLDS:
                self._worlds.pop(next(iter(self._worlds)))
            self._worlds[key] = self._world(K, seed)
        return self._worlds[key]

    def _world(self, K: int, seed: int):
        """(platoon, the leader's d, zeta_bar of the uniform part, the noise shape dy (K, 4) or None) of a recording:
        the matrix's seeded sinusoids and uniform noise by default, else :attr:`profile`'s drive and shape."""
        from .profiles import apply_noise_shape, initial_speed, leader_drive, platoon_at_speed

        zb = np.ascontiguousarray(measurement_zeta_bar(self.nd, self.nd.params.zeta_bar))  # (4,): 0 off the model
        prof = self.profile
        if prof["leader_profile"] == "default":
            pl, d = self.platoon, np.ascontiguousarray(leader_profile(seed, np.arange(K) * self.dt))
        else:
            v0 = initial_speed(prof["leader_profile"])
            pl = self.platoon if v0 is None else platoon_at_speed(self.platoon, v0)
            d = np.ascontiguousarray(leader_drive(prof["leader_profile"], pl, K, seed).d)
        if prof["noise_shape"] == "uniform":
            return pl, d, zb, None
        dy = np.zeros((K, 4))
        zb = np.ascontiguousarray(apply_noise_shape(dy, prof["noise_shape"], prof["noise_channel"],
                                                    float(prof["noise_shape_fraction"]), zb, self.dt, seed))
        return pl, d, zb, dy

    def run(self, case: Case, mode: str, seed: int, t_end: float, trace_every: int = 0):
        """One recording; returns (CaseResult, trace or None)."""
        K, ins, keep = self._inputs(case, mode, seed, t_end, trace_every, self._world)
        m = _Metrics()
        tr = None
        if trace_every:
            tr = np.zeros(((K - 1) // trace_every + 1, 20))
        P = lambda a: a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))  # noqa: E731
        rc = self.lib.fd_run(ctypes.byref(ins), self.state, self.ckpt, ctypes.byref(m),
                             P(tr) if tr is not None else None)
        del keep  # the arrays ins points into lived until here
        return self._result(case, mode, seed, t_end, K, rc, m), tr

    def run_shared(self, case: Case, mode: str, seed: int, t_end: float) -> CaseResult:
        """:meth:`run` without a trace, the same result, computed once per rig: a recording asked for again is
        the first one's result, and the samples before its fault (or attack) come from the snapshot of a
        recording whose inputs act alike until then (:func:`_split_sample`; fd_prefix, fd_resume)."""
        key = (case, mode, seed, float(t_end), self._world_key())
        if key in self._results:
            return copy.deepcopy(self._results[key])
        K, ins, keep = self._inputs(case, mode, seed, t_end, 0, self._shared_world)
        m = _Metrics()
        k_split = _split_sample(case, self.dt, K)
        if k_split < _MIN_SHARED_SAMPLES:
            rc = self.lib.fd_run(ctypes.byref(ins), self.state, self.ckpt, ctypes.byref(m), None)
        else:
            snap = self._snapshot(ins, (mode, seed, K, int(case.n_stuck), k_split, self._world_key()), k_split)
            rc = self.lib.fd_resume(ctypes.byref(ins), self.state, self.ckpt, ctypes.byref(m), snap)
        del keep
        res = self._result(case, mode, seed, t_end, K, rc, m)
        if len(self._results) >= _MAX_RESULTS:
            self._results.pop(next(iter(self._results)))
        self._results[key] = copy.deepcopy(res)
        return res

    def _snapshot(self, ins, key: tuple, k_split: int):
        """The state before sample ``k_split`` of the recordings of ``key`` (fd_prefix of ``ins``), once per rig."""
        if key not in self._snapshots:
            if len(self._snapshots) >= _MAX_SNAPSHOTS:
                self._snapshots.pop(next(iter(self._snapshots)))
            snap = ctypes.create_string_buffer(self.lib.fd_sizeof(3))
            rc = self.lib.fd_prefix(ctypes.byref(ins), snap, k_split)
            if rc != 0:
                raise SignalError(f"fault_driver failed with code {rc} on the first {k_split} samples of "
                                  f"{key[:3]}")
            self._snapshots[key] = snap
        return self._snapshots[key]

    def _inputs(self, case: Case, mode: str, seed: int, t_end: float, trace_every: int, world):
        """(K, the fd_inputs of the recording, the arrays they point into) with the world ``world(K, seed)``."""
        if mode not in MODES:
            raise ParameterError(f"mode must be one of {sorted(MODES)}; got {mode!r}")
        dt = self.dt
        K = int(round(t_end / dt))
        if K < 10 or not math.isfinite(t_end):
            raise ParameterError(f"t_end must be a finite number of seconds >= 10 dt; got {t_end!r}")
        pl, d, zb, dy = world(K, seed)
        k0 = int(round(case.t0 / dt))
        n = _fault_samples(case, dt)
        mask = 0
        for f in case.fields:
            mask |= 1 << FIELDS[f]
        k_eval = int(round(case.t_end_fault / dt))
        atk = ATTACK_CHANNELS[case.attack] if case.attack else -1
        P = lambda a: a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))  # noqa: E731
        Ad, Bd, s0 = (np.ascontiguousarray(a) for a in (pl.Ad, pl.Bd, pl.s0))
        k_atk = int(round((case.t0 if case.t_attack is None else case.t_attack) / dt))
        hs = self.rates.holds(dt)
        n_hold_y = np.ascontiguousarray(hs["n_hold_y"], dtype=np.int64)
        ins = _FdInputs(K, P(Ad), P(Bd), P(s0), pl.L, pl.r, pl.h_ref, seed_key(seed), P(zb), P(d), atk,
                        float(case.amplitude), k_atk, KINDS[case.kind], k0, n, mask, float(case.value), k_eval,
                        MODES[mode], int(case.n_stuck), int(trace_every),
                        n_hold_y.ctypes.data_as(ctypes.POINTER(ctypes.c_long)), hs["n_hold_u"], hs["loss"],
                        loss_key(seed), int(hs["lost"] == "nan"), P(dy) if dy is not None else None)
        return K, ins, (Ad, Bd, s0, zb, d, dy, n_hold_y)

    def _result(self, case: Case, mode: str, seed: int, t_end: float, K: int, rc: int, m) -> CaseResult:
        """The CaseResult of a recording from fd_run's (or fd_resume's) return code and metrics."""
        dt = self.dt
        if rc != 0:
            raise SignalError(f"fault_driver failed with code {rc} on case {case.name!r} ({mode}, seed {seed})")
        k_eval = int(round(case.t_end_fault / dt))
        n_latch = int(round(_LATCH_S / dt))
        latched = m.k_last_alarm >= K - n_latch if not case.attack else False
        if case.attack:
            ttc = None
        elif latched:
            ttc = None
        else:
            resume = (m.k_last_rearm + 1) if mode == "policy" else k_eval
            last = m.k_last_alarm + 1 if m.k_last_alarm >= k_eval else 0
            ttc = max(0, max(resume, last) - k_eval) * dt
        delay = (m.k_first_alarm_eval - k_eval) * dt if case.attack and m.k_first_alarm_eval >= 0 else None
        tts = (m.k_tight - k_eval) * dt if (m.k_tight >= 0 and not case.attack and case.kind != "none") else None
        p, nd_ = self.nd.p, 1 + self.nd.h  # the driver fills p (1 + h) of the 4 entries
        res = CaseResult(case.name, mode, seed, t_end, bool(latched), int(m.n_alarm), int(m.n_alarm_after), ttc,
                         delay, list(m.max_abs_nu_fil)[:p], list(m.max_ratio)[:p], list(m.estimate_mean_last)[:nd_],
                         int(m.n_unusable), int(m.n_trust), int(m.n_numeric), int(m.restore_rc), tts)
        if not self.rates.default:
            res.extra["lost_messages"] = int(m.n_lost)
        return res


def build_rig(nd: NumericDesign, dt: float | None = None, method: str | None = None, build_root=None,
              bundle_kwargs: dict | None = None) -> FaultRig:
    """Generate the bundle of ``nd`` (any option), build the fault driver with it (cached), load it."""
    from .driver import check_layout, compile_with_bundle, driver_headers

    dt = float(nd.params.dt if dt is None else dt)
    lib, path, summary = compile_with_bundle(nd, _DRIVER_C, "libfaults.so", dt, method, build_root,
                                             bundle_kwargs=bundle_kwargs,
                                             extra_files=driver_headers(nd))
    v = ctypes.c_void_p
    lib.fd_run.restype = ctypes.c_int
    lib.fd_run.argtypes = [ctypes.POINTER(_FdInputs), v, v, ctypes.POINTER(_Metrics), ctypes.POINTER(ctypes.c_double)]
    lib.fd_prefix.restype = lib.fd_resume.restype = ctypes.c_int
    lib.fd_prefix.argtypes = [ctypes.POINTER(_FdInputs), v, ctypes.c_long]
    lib.fd_resume.argtypes = [ctypes.POINTER(_FdInputs), v, v, ctypes.POINTER(_Metrics), v]
    check_layout(lib, "fd", {0: _FdInputs, 1: _Metrics})
    return FaultRig(lib, path, nd, dt, summary)


# ---- the matrix -----------------------------------------------------------------------------------------
def _delta_index(nd: NumericDesign, channel: str) -> int | None:
    """Index of the attacked channel in Delta = [Delta u; Delta y2], None if it is in y1 (not quantifiable)."""
    if channel == "u_prev":
        return 0
    if channel not in nd.model.outputs:  # a measurement the detector does not read (controller only)
        return None
    j = nd.model.outputs.index(channel) + 1
    return 1 + list(nd.ext.y2).index(j) if j in nd.ext.y2 else None


def healthy_counts(rig: FaultRig, n: int, t_end: float, first_seed: int = 0, modes=("legacy", "policy"),
                   progress=None) -> dict:
    """False alarms over ``n`` healthy recordings (measurement-based start) per mode; ``progress(name, mode)`` after each."""
    out = {}
    case = Case("healthy", "healthy")

    def one(mode, s):
        r = rig.run_shared(case, mode, s, t_end)
        if progress:
            progress("healthy", mode)
        return r

    by_mode = {mode: [] for mode in modes}
    for s in range(first_seed, first_seed + n):  # a seed's modes in turn: they share its world (rig.run_shared)
        for mode in modes:
            by_mode[mode].append(one(mode, s))
    for mode in modes:
        runs = by_mode[mode]
        alarmed = [r.seed for r in runs if r.alarm_samples > 0]
        latched = [r.seed for r in runs if r.latched]
        ratio = np.max([r.max_ratio for r in runs], axis=0)
        out[mode] = {"recordings": n, "t_end": t_end, "with_alarm": len(alarmed), "latched": len(latched),
                     "alarm_samples": int(sum(r.alarm_samples for r in runs)),
                     "seeds_with_alarm": alarmed[:50], "max_ratio_per_channel": ratio.tolist(),
                     "max_abs_nu_fil_per_channel": np.max([r.max_abs_nu_fil for r in runs], axis=0).tolist()}
    return out


def run_matrix(rig: FaultRig, cases=None, seeds=(0, 1, 2), t_end: float = 20.0, attack_t_end: float | None = None,
               healthy: int = 1000, healthy_t_end: float = 20.0, progress=None) -> dict:
    """Run every case in both modes on every seed, plus the healthy count; returns the JSON dict."""
    nd = rig.nd
    cases = default_cases() if cases is None else list(cases)
    pol = rig.policy
    bound_trust = float(pol["hold_after_trust_point_s"])
    rows = []
    for c in cases:
        te = (attack_t_end or (c.t_end_fault + _EST_WINDOW + 1.0)) if c.attack else t_end
        if not c.attack and c.t_end_fault + _LATCH_S + bound_trust > te:
            raise ParameterError(f"t_end {te} s is too short for case {c.name} (fault until {c.t_end_fault} s)")
        per_mode = {}
        for mode in MODES:
            res = [rig.run_shared(c, mode, s, te) for s in seeds]
            per_mode[mode] = _summarise(nd, c, res)
            if progress:
                progress(c.name, mode)
        rows.append({"case": c.name, "group": c.group, "kind": c.kind, "t0": c.t0, "duration": c.duration,
                     "fields": list(c.fields), "value": c.value, "attack": c.attack, "amplitude": c.amplitude,
                     "t_end": te, **per_mode})
    counts = healthy_counts(rig, healthy, healthy_t_end, progress=progress) if healthy else {}
    reads = {}
    if observer_rows(nd) != tuple(range(len(MEASUREMENTS))):  # another sensor set: say what the detector reads
        reads = {"observer_reads": {
            "measurements": list(MEASUREMENTS), "detector_reads": list(nd.model.outputs),
            "noise_bound": dict(zip(MEASUREMENTS, measurement_zeta_bar(nd, nd.params.zeta_bar).tolist())),
            "note": "faults and attacks act on the four measurements; the controller reads all four, the detector "
                    "only its model's outputs (a case on another measurement reaches the controller alone); a "
                    "measurement outside the model has no zeta_bar in the parameters: noise-free (0)"}}
    if not rig.rates.default:  # the loop without rates writes what it always wrote
        reads["sensor_rates"] = {**dataclasses.asdict(rig.rates), **rig.rates.holds(rig.dt),
                                 "note": "sample-and-hold per channel; the first V2V message is never lost"}
    if rig.profile != FAULT_PROFILE_DEFAULTS:  # likewise the matrix's own drive and noise
        reads["profile"] = dict(rig.profile, note="simulation.profiles: the leader's drive from its own start, the "
                                                  "noise shape inside zeta_bar (uniform noise on the rest)")
    return rounded({**reads,
        "design": {"order": list(nd.order), "h": nd.h, "channels": rig.summary["design"]["channels"],
                   "witness": list(nd.transformed.witness)},
        "dt": rig.dt, "seeds": list(seeds), "policy": {k: pol.get(k) for k in (
            "n_window", "n_hold", "hold_after_trust_point_s", "n_short", "short_gap_s", "hold_after_short_gap_s",
            "trust_modes", "sliding", "all_time", "w_a21")},
        "thresholds": {"policy": rig.summary["default_config"]["ratio"],
                       "legacy": rig.summary["ideal_config"]["ratio"]},
        "proven_bound_s": {"trust_point": bound_trust, "short_gap": pol.get("hold_after_short_gap_s")},
        "healthy": counts, "cases": rows,
        "targets": _targets(rows, counts),
        "noise": "uniform at zeta_bar, a new value every sample (simulation.noise, seeded)",
        "leader": "three seeded sinusoids on the leader's engine (simulation.faults.leader_profile)",
    })


def _summarise(nd, c: Case, res: list[CaseResult]) -> dict:
    """Worst case over the seeds."""
    ttc = [r.time_to_clear for r in res]
    d = {"latched_runs": sum(r.latched for r in res), "alarm_samples_max": max(r.alarm_samples for r in res),
         "alarm_samples_after_max": max(r.alarm_samples_after for r in res),
         "time_to_clear_max": None if any(x is None for x in ttc) or c.attack else max(ttc),
         "max_abs_nu_fil": np.max([r.max_abs_nu_fil for r in res], axis=0).tolist(),
         "max_ratio": np.max([r.max_ratio for r in res], axis=0).tolist(),
         "unusable": res[0].unusable, "trust_points": res[0].trust_points,
         "refused_steps_max": max(r.refused_steps for r in res), "restore_rc": res[0].restore_rc,
         "time_to_sensitive_max": (None if any(r.time_to_sensitive is None for r in res)
                                   else max(r.time_to_sensitive for r in res))}
    if c.attack:
        delays = [r.detection_delay for r in res]
        d["detection_delay_max"] = None if any(x is None for x in delays) else max(delays)
        d["detected_within_2s"] = all(x is not None and x <= _DETECT_S for x in delays)
        idx = _delta_index(nd, c.attack)
        if idx is None and c.attack not in nd.model.outputs and c.attack != "u_prev":
            d["estimate"] = None
            d["estimated_within_20pct"] = False
            d["why_not_estimated"] = (f"the attacked measurement {c.attack} is not an output of model "
                                      f"{nd.model.name!r}: only the controller reads it, the detector cannot see it")
        elif idx is None:
            d["estimate"] = None
            d["estimated_within_20pct"] = False
            d["why_not_estimated"] = ("the attacked output is in y1 (ass:noH fails): thm:attack_est does not "
                                      "apply; the observer integrates it into the dead-reckoned gap")
        else:
            est = [r.estimate[idx] for r in res]
            rel = [abs(e - c.amplitude) / abs(c.amplitude) for e in est]
            d["estimate"] = est
            d["estimate_rel_error_max"] = max(rel)
            d["estimated_within_20pct"] = max(rel) <= _EST_RTOL
        d["meets_target"] = d["detected_within_2s"] or d["estimated_within_20pct"]
        if not d["meets_target"] and c.kind != "none" and (c.t_attack is None or c.t_attack <= c.t0):
            d["why_not_estimated"] = ("the attack was already present at a trust point: the window corrected it "
                                      "into the dead-reckoned mode (what the policy cannot distinguish)")
    return d


def _targets(rows, counts) -> dict:
    """The matrix's targets, evaluated (policy mode): no latched false alarm, every step attack detected within
    _DETECT_S or estimated within _EST_RTOL."""
    faults = [r for r in rows if not r["attack"]]
    attacks = [r for r in rows if r["attack"]]
    return {
        "zero_latched_false_alarms_policy": (all(r["policy"]["latched_runs"] == 0 for r in faults)
                                             and (not counts or counts["policy"]["latched"] == 0)),
        "zero_latched_false_alarms_legacy": (all(r["legacy"]["latched_runs"] == 0 for r in faults)
                                             and (not counts or counts["legacy"]["latched"] == 0)),
        "attacks_meeting_target_policy": [r["case"] for r in attacks if r["policy"]["meets_target"]],
        "attacks_missing_target_policy": [r["case"] for r in attacks if not r["policy"]["meets_target"]],
        "attacks_meeting_target_legacy": [r["case"] for r in attacks if r["legacy"]["meets_target"]],
    }


# ---- files ----------------------------------------------------------------------------------------------
def _fmt(x, nd=3):
    if x is None:
        return "latched" if nd == "ttc" else "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.{nd}g}" if isinstance(nd, int) else f"{x:.3g}"
    return str(x)


def _campaign_false_alarms(out: Path) -> dict | None:
    """The campaign's pooled false-alarm rate (``false_alarm_rate`` of campaign/campaign.json in ``out`` or up to two
    folders above it: a run's staging directory, option (b)'s folder of the report; as ``platoon-smo campaign``
    writes it; None without one): the statistic the matrix's healthy count is not."""
    for f in (d / "campaign" / "campaign.json" for d in (out, out.parent, out.parent.parent)):
        if f.is_file():
            import json

            far = json.loads(f.read_text()).get("false_alarm_rate") or {}
            return {k: far.get(k) for k in ("k", "n", "estimate", "ci95")}
    return None


def _own_interval(k: int, n: int) -> str:
    """k of n with its Clopper-Pearson 95 % interval (the campaign's rule, platoon_smo.campaign.stats)."""
    from scipy.stats import beta

    lo = 0.0 if k == 0 else float(beta.ppf(0.025, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(0.975, k + 1, n - k))
    return f"{k} of {n} [{lo:.3g}, {hi:.3g}]"


def _markdown(res: dict, campaign: dict | None = None) -> str:
    ch = res["design"]["channels"]
    pol = res["policy"]
    lines = [
        "# Fault-injection matrix", "",
        f"Design T_y order {res['design']['order']}, h = {res['design']['h']}, dt = {res['dt']} s; seeds "
        f"{res['seeds']} (worst case shown); noise {res['noise']}; leader {res['leader']}.", "",
        "* **policy**: `smo_update` with the bundle's default thresholds (the trust-point policy: window "
        f"{pol['n_window']} samples, hold {pol['n_hold']} samples, re-armed {pol['hold_after_trust_point_s']} s "
        "after a trust point: the proven bound).",
        "* **legacy**: `smo_step` with the e1(0) = 0 thresholds, no plausibility limits, unusable samples "
        "skipped, checkpoints written back as they are (the bundle before the fault policy).", "",
        "## Healthy drives, measurement-based start", "",
        "| mode | recordings | length [s] | with an alarm | latched | max nu_fil / threshold per channel |",
        "|---|---|---|---|---|---|"]
    for mode, c in res["healthy"].items():
        lines.append(f"| {mode} | {c['recordings']} | {c['t_end']} | {c['with_alarm']} | {c['latched']} | "
                     + ", ".join(f"{ch[j]} {_fmt(v)}" for j, v in enumerate(c["max_ratio_per_channel"])) + " |")
    if res["healthy"]:
        own = "; ".join(f"{mode} {_own_interval(c['with_alarm'], c['recordings'])}" for mode, c in res["healthy"].items())
        if campaign:
            lo, hi = campaign.get("ci95") or [None, None]
            far = (f"the campaign's: {campaign.get('k')} of {campaign.get('n')} healthy runs [{lo}, {hi}] "
                   "(campaign/campaign.json)")
        else:
            far = "the campaign's: not in this folder (`platoon-smo campaign` writes campaign/campaign.json)"
        lines += ["", f"False-alarm rate with an alarm (95 % Clopper-Pearson): these drives' {own}; {far}.  The "
                  "healthy drives here are what the per-case comparison needs; the statistic is the campaign's."]
    lines += ["", "## Faults", "",
              "time to clear: from the end of the fault until the detector is armed and silent for the rest "
              "of the run (policy: the re-arming after the hold; \"latched\": an alarm in the last second).  "
              "max ratio: the largest nu_fil / threshold after recovery (< 1: inside the thresholds).", "",
              "time to sensitive: until every finite threshold is within twice its value before the fault (after a "
              "trust point the thresholds restart at +-rho and narrow at the EOI's rate).", "",
              "| case | legacy: latched / alarm samples / time to clear [s] | policy: latched / alarm samples / "
              "time to clear [s] | policy time to sensitive [s] | policy max ratio after recovery | "
              "policy max abs nu_fil after recovery |",
              "|---|---|---|---|---|---|"]
    for r in res["cases"]:
        if r["attack"]:
            continue
        lg, po = r["legacy"], r["policy"]
        ttc_l = "latched" if lg["latched_runs"] else _fmt(lg["time_to_clear_max"])
        if lg["refused_steps_max"]:
            ttc_l = f"wedged: {lg['refused_steps_max']} steps refused"
        ttc_p = "latched" if po["latched_runs"] else _fmt(po["time_to_clear_max"])
        lines.append(f"| {r['case']} | {_fmt(bool(lg['latched_runs']))} / {lg['alarm_samples_max']} / {ttc_l} | "
                     f"{_fmt(bool(po['latched_runs']))} / {po['alarm_samples_max']} / {ttc_p} | "
                     f"{_fmt(po['time_to_sensitive_max'])} | {max(po['max_ratio']):.3g} "
                     f"({ch[int(np.argmax(po['max_ratio']))]}) | "
                     + ", ".join(f"{v:.3g}" for v in po["max_abs_nu_fil"]) + " |")
    lines += ["", "## Step attacks (onset at t0; 15 s window)", "",
              "Target: an alarm within 2 s, or (quantifiable classes) the estimate within 20 % at the end.", "",
              "| attack | size | legacy delay [s] | policy delay [s] | policy estimate (rel. error) | meets target |",
              "|---|---|---|---|---|---|"]
    # (rows *_1s_after_restart: the attack starts 1 s after a restart, the thresholds still narrowing)
    for r in res["cases"]:
        if not r["attack"]:
            continue
        lg, po = r["legacy"], r["policy"]
        est = ("n/a: " + po["why_not_estimated"]) if po["estimate"] is None else \
            f"{', '.join(f'{e:.3g}' for e in po['estimate'])} ({po['estimate_rel_error_max']:.2g})"
        if po["estimate"] is not None and po.get("why_not_estimated"):
            est += "; " + po["why_not_estimated"]
        lines.append(f"| {r['case'][len('attack_'):]} | {r['amplitude']} | {_fmt(lg['detection_delay_max'])} | "
                     f"{_fmt(po['detection_delay_max'])} | {est} | {_fmt(po['meets_target'])} |")
    t = res["targets"]
    lines += ["", "## Targets", "",
              f"* 0 latched false alarms (policy): **{_fmt(t['zero_latched_false_alarms_policy'])}**; "
              f"legacy: {_fmt(t['zero_latched_false_alarms_legacy'])}.",
              f"* attacks meeting the target (policy): {t['attacks_meeting_target_policy']}; missing: "
              f"{t['attacks_missing_target_policy']}.", ""]
    return readable("\n".join(lines))  # 4 significant digits, no Python reprs


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    return buf.getvalue()


def _design_label(rig: FaultRig) -> str:
    """``design 2134:3, deploy paper`` of the rig, for figure titles."""
    nd = rig.nd
    return f"design {''.join(map(str, nd.order))}:{nd.h}, deploy {getattr(nd, 'deploy', 'paper')}"


#: plotted range of a channel's position in its threshold band (beyond it the curve is clipped, and says so)
_BAND_CLIP = 8.0


def _band(tr: np.ndarray, p: int) -> np.ndarray:
    """(n, p) position of nu_fil in [threshold_lo, threshold]: -1 and +1 are the thresholds, |x| > 1 outside."""
    nu, up, lo = tr[:, 1:1 + p], tr[:, 5:5 + p], tr[:, 9:9 + p]
    half = (up - lo) / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(half > 0, (nu - (up + lo) / 2) / np.where(half > 0, half, 1.0), np.nan)


def _figures(rig: FaultRig, out: Path, seed: int, t_end: float) -> list[Path]:
    """fig_fault_alarm.png and fig_fault_clear.png of the fault matrix, written into ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return [_alarm_figure(plt, rig, out, seed, t_end), _clear_figure(plt, rig, out, seed, t_end)]


def _alarm_figure(plt, rig: FaultRig, out: Path, seed: int, t_end: float) -> Path:
    """fig_fault_alarm.png: per picked fault, each channel's EOI in its threshold band, legacy beside the policy."""
    ch = rig.summary["design"]["channels"]
    p = len(ch)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    picks = [c for c in default_cases() if c.name in ("gap_0.5s", "spike_u_prev_1e+300", "restart")]
    every = max(1, int(round(1e-3 / rig.dt)))
    fig, axes = plt.subplots(len(picks), 2, figsize=(11, 2.7 * len(picks) + 0.9), sharex=True, squeeze=False)
    for row, c in enumerate(picks):
        traces = {mode: rig.run(c, mode, seed, t_end, trace_every=every)[1] for mode in ("legacy", "policy")}
        t = traces["legacy"][:, 0]
        sel = (t >= c.t0 - 2.0) & (t <= c.t_end_fault + 4.0)
        peak = max(float(np.nanmax(np.abs(np.where(tr[sel, 18:19] != 0, np.nan, _band(tr[sel], p))), initial=0.0))
                   for tr in traces.values())
        lim = min(max(1.6, 1.15 * peak), _BAND_CLIP)  # one scale for both columns of a row
        for col, mode in enumerate(("legacy", "policy")):
            ax = axes[row][col]
            _band_panel(ax, rig, c, traces[mode], sel, mode, ch, colors, lim, peak)
            if col == 0:
                ax.set_ylabel(r"$\nu_{fil}$ in its threshold band" + "\n" + r"($\pm 1$ = threshold) [1]", fontsize=9)
            if row == len(picks) - 1:
                ax.set_xlabel("$t$ [s]")
    seen = {}
    for ax in axes.flat:  # one legend entry per label of any panel (alarm and shading are not in every panel)
        handles, labels = ax.get_legend_handles_labels()
        for h, lab in zip(handles, labels):
            seen.setdefault(lab, h)
    fig.legend(list(seen.values()), list(seen.keys()), loc="lower center", ncol=min(len(seen), 5), fontsize=8,
               frameon=False)
    fig.suptitle(f"Faults, legacy against the fault policy: each channel's EOI relative to its thresholds "
                 f"({_design_label(rig)}, seed {seed})", fontsize=10)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    path = atomic_write_bytes(out / "fig_fault_alarm.png", _png(fig))
    plt.close(fig)
    return path


def _band_panel(ax, rig: FaultRig, c: Case, tr: np.ndarray, sel, mode: str, ch, colors, lim: float,
                peak: float) -> None:
    """One panel of fig_fault_alarm.png: the band positions of one mode's trace around a fault, its alarm marked."""
    p = len(ch)
    ts = tr[sel, 0]
    held = tr[sel, 18] != 0
    band = np.where(held[:, None], np.nan, _band(tr[sel], p))
    for k in range(p):
        ax.plot(ts, np.clip(band[:, k], -lim, lim), lw=0.9, color=colors[k % len(colors)],
                label=math_label(ch[k]) + f" ({ch[k]})")
    ax.axhline(1.0, color="k", ls="--", lw=0.7, label="thresholds (upper, lower)")
    ax.axhline(-1.0, color="k", ls="--", lw=0.7)
    ax.fill_between(ts, 0, 1, where=held, color="0.85", transform=ax.get_xaxis_transform(),
                    label="not armed (no alarm possible)")
    ax.axvspan(c.t0, max(c.t_end_fault, c.t0 + rig.dt), color="orange", alpha=0.3, label="fault")
    al = tr[sel, 17] > 0
    if al.any():  # the C output's alarm, and which of the plotted channels are outside their band then
        out_ch = [ch[k] for k in range(p) if np.any(np.abs(band[al, k]) > 1)]
        ax.fill_between(ts, 0.0, 0.06, where=al, color="r", transform=ax.get_xaxis_transform(), lw=0,
                        label="alarm (C output)")
        ax.text(0.99, 0.08, "alarm: " + (", ".join(out_ch) if out_ch else "a sample between two plotted"),
                transform=ax.transAxes, ha="right", va="bottom", fontsize=7, color="r")
    if peak * 1.15 > lim:
        ax.text(0.01, 0.97, f"clipped at $\\pm${lim:g}", transform=ax.transAxes, va="top", fontsize=7)
    ax.set_ylim(-lim, lim)
    what = "legacy: raw smo_step, e1(0) = 0 thresholds" if mode == "legacy" else "policy: smo_update"
    ax.set_title(f"{c.name} ({c.group}); {what}", fontsize=9)


def _clear_figure(plt, rig: FaultRig, out: Path, seed: int, t_end: float) -> Path:
    """fig_fault_clear.png: the time to clear an alarm after a data gap against the gap's length, per mode."""
    fig, ax = plt.subplots(figsize=(6.8, 4.0))
    bound = float(rig.policy["hold_after_trust_point_s"])
    res = {m: [] for m in MODES}
    for g in GAP_LENGTHS:
        c = Case(f"gap_{g:g}s", "data gap", "nan", 10.0, g, tuple(FIELDS))
        for m in MODES:
            r = rig.run_shared(c, m, seed, t_end)  # the matrix's own recording when it ran this one
            res[m].append(r.time_to_clear)
    cleared = [v for m in MODES for v in res[m] if v is not None]
    top = 1.25 * max(cleared + [bound])
    latched_y = 1.12 * top  # a row of its own above the time axis: a latched alarm has no time to clear
    for m, mk, color in (("legacy", "o", "tab:blue"), ("policy", "s", "tab:orange")):
        y = np.array([np.nan if v is None else v for v in res[m]], dtype=float)
        ax.plot(GAP_LENGTHS, y, mk + "-", color=color, label=m)
        lat = [g for g, v in zip(GAP_LENGTHS, res[m]) if v is None]
        if lat:
            ax.plot(lat, [latched_y] * len(lat), "x", color=color, ms=8, mew=2,
                    label=f"{m}: latched (not cleared by the end of the recording, t = {t_end:g} s)")
    ax.axhline(bound, color="k", ls="--", lw=0.8, label=f"proven bound {bound:.3g} s (policy)")
    if any(v is None for m in MODES for v in res[m]):
        ax.axhline(top, color="0.6", lw=0.6)
        ax.set_ylim(-0.03 * top, 1.22 * top)
        ticks = [tk for tk in ax.get_yticks() if 0 <= tk < top]
        ax.set_yticks(ticks + [latched_y], [f"{tk:g}" for tk in ticks] + ["latched"])
    else:
        ax.set_ylim(-0.03 * top, top)
    ax.set_xscale("log")
    ax.set_xlabel("length of the data gap [s] (NaN on every input from 10 s)")
    ax.set_ylabel("time to clear after the gap [s]")
    ax.set_title(f"Time to clear an alarm after a data gap ({_design_label(rig)}, seed {seed})", fontsize=9)
    ax.legend(fontsize=7.5, loc="center right")
    fig.tight_layout()
    path = atomic_write_bytes(out / "fig_fault_clear.png", _png(fig))
    plt.close(fig)
    return path


def write_matrix(rig: FaultRig, out: Path, figures: bool = True, **kw) -> dict:
    """Run the matrix (:func:`run_matrix` keywords) and write faults.json, faults.md and the figures."""
    res = run_matrix(rig, **kw)
    out = Path(out)
    write_json(out / "faults.json", res)
    atomic_write_text(out / "faults.md", _markdown(res, _campaign_false_alarms(out)))
    if figures:
        if kw.get("progress"):
            kw["progress"]("figures", None)
        _figures(rig, out, int(res["seeds"][0]), float(kw.get("t_end", 20.0)))
    return res


def _with(case: Case, **kw) -> Case:
    return replace(case, **kw)
