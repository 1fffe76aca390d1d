"""The campaign spec (TOML): what a campaign sweeps, validated like the params file, and the runs it plans.

Every bad key or value raises :class:`~platoon_smo.common.errors.ParameterError` whose message names
the key, the value found and what was expected (the CLI exits with status 2 and writes nothing).

The file (``examples/campaign_small.toml`` is a worked example)::

    [campaign]
    seed = 2024          # campaign seed (integer >= 0): every run's noise seed and draws derive from it
    doe = "sampled"      # "grid" (Cartesian product x `seeds`) or "sampled" (`samples` draws per cell)
    samples = 20         # sampled: runs per (attack, magnitude, onset); grid: `seeds = N` instead
    t_end = 30.0         # s, horizon of every run (default [simulation].t_end)
    # dt, method         # observer sample time / integration (default the params file's [simulation])
    # link = 1           # attacked and monitored link (car `link` observes car `link - 1`)
    # chunk = 16         # runs per Dask task (default: a cost model aiming at ~2 s per task, and at
                         # most ~2000 part files)
    # params = "my.toml" # parameter file, relative to this file (default Table 1, or --params)

    [sweep]              # the axes; each is a value, a list of values, {values = [...]} or
                         # {range = [lo, hi]} (sampled: uniform; grid: add levels = n for linspace)
    r_tau = {range = [1.0, 1.2]}   # within [vehicle].r_tau_bounds: sets the leader's true tau_{i-1}
    noise = {range = [0.0, 1.0]}   # fraction of [bounds].zeta_bar, 0 .. 1 (its bound)
    tau = 0.1                      # car i's own engine constant; a value list only (each is a design)
    vehicles = [2, 3]              # platoon length N
    leader = 0.0                   # m/s^2: the leader's input u_0 = leader sin(2 pi t / 20 s); 0 is the paper's
                                   # constant speed, where eta~ = (r_tau - 1)(u_0 - a_0) = 0: r_tau has no effect
    design = ["2134:3"]            # detector designs, ORDER:H as in `codegen --design`
    start = "true"                 # observer start: "true" state (as simulate) or "measurement" (as the
                                   # bundle's smo_init_from_measurement: the raw step latches false alarms)
    deploy = ["paper"]             # the detector (campaign/plugins.py DETECTORS): "paper" = option (a), the
                                   # deployed bundle (paper's T, fault policy smo_update); "stabilised" =
                                   # option (b); "legacy" = the raw smo_step of platoon-smo simulate
    fault = ["none"]               # faults of the fault-injection matrix
    # sensor rates (sample-and-hold on every link, simulation/rates.py); 0 = every sample (the default, the
    # loop without rates); a rate must be an integer number of samples of dt and at most 1/dt
    radar_hz = 0.0                 # Hz, gap and rel_speed (a radar: 10-25 typical); a value list only
    can_hz = 0.0                   # Hz, v and a (the CAN bus: 50-100 typical); a value list only
    v2v_hz = 0.0                   # Hz, the received u_{i-1} (V2V: 10 typical); a value list only
    v2v_loss = 0.0                 # probability in [0, 0.99] that a V2V message is lost (0.1-0.3 typical),
                                   # i.i.d. and seeded per run; takes a range
    v2v_lost = "hold"              # what the observer gets while a message is lost: "hold" (the last one)
                                   # or "nan" (the fault policy bridges it; deploy "legacy" refuses it); the
                                   # controller always holds the last message received
    leader_profile = "sine"        # car 0's drive: "sine" (the `leader` amplitude above), "hard_brake"
                                   # (-4..-6 m/s^2 for 1..3 s from 25 m/s, jerk-limited; t_end >= 15 s),
                                   # "city" / "highway" / "wltc" (WLTC class 3b with stops, from standstill)
    noise_shape = "uniform"        # the monitored link's noise: "uniform" (as above), or a deterministic
                                   # "offset" | "drift" | "sine" (period 5..60 s) | "mixed" shape of up to
    noise_shape_fraction = 0.5     # f * noise * zeta_bar plus uniform noise on (1 - f) of it: inside the bound
    noise_channel = "all"          # the shaped measurement: all | gap | rel_speed | v | a

    [[attack]]
    class = "healthy"              # healthy | step | quantifiable | stealthy | nonstealthy
    samples = 200                  # per-attack override of the count (and `sweep = {...}` of the axes)

    [[attack]]
    class = "step"
    channel = "gap"                # gap | rel_speed | v | a | u_prev
    magnitude = [0.5, 1.0, 2.0]    # step: the signed size in the channel's unit (m, m/s, m/s^2)
    onset = 10.0                   # s (default 10 s, Sec. VI's T_ON)

    [[attack]]
    class = "quantifiable"         # Sec. VI's constructions; magnitude scales them (1 = the paper's)
    magnitude = [0.5, 1.0, 2.0]
    knowledge = "nominal"          # "nominal": built once at the nominal point and replayed in every
                                   # run; "exact": rebuilt in each run's own world (perfect knowledge)

The nominal point is the params file (r_tau, tau, noise at its bound, seed ``[simulation].seed``) with
the fewest cars the link needs: for every cell, magnitude, onset, design and deploy option the plan
adds one run there (role ``"reference"``), the paper's single run next to the statistics.  All other
runs (role ``"sample"``) take the noise seed ``derive_seed(campaign seed, run index)``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from platoon_smo.common.channels import UNITS
from platoon_smo.common.errors import ParameterError
from platoon_smo.common.io import dumps_json
from platoon_smo.common.limits import MAX_ATTACK_MAGNITUDE, MAX_CAMPAIGN_RUNS, MAX_DT, MAX_SPEC_BYTES, MIN_DT
from platoon_smo.common.limits import MAX_SAMPLES as LIMIT_SAMPLES
from platoon_smo.common.validate import parse_toml, read_input_file
from platoon_smo.designer.params import RANGES, Params, load_params
from platoon_smo.simulation.noise import GOLDEN, splitmix64
from platoon_smo.simulation.profiles import LEADER_PROFILES, NOISE_CHANNELS, NOISE_SHAPES, check_leader_profile

from . import plugins

__all__ = ["CampaignSpec", "AttackCell", "Axis", "load_spec", "parse_spec", "plan", "derive_seeds",
           "chunk_ranges", "params_fields", "params_from_fields", "design_label", "parse_design",
           "CLASSES", "SEC6_CLASSES", "CHANNELS", "CHANNEL_UNITS", "AXES", "DOES", "KNOWLEDGE",
           "MAX_RUNS", "MAX_SAMPLES", "RUN_COST_S", "CHUNK_TARGET_S", "MAX_PARTS", "T_ON", "LEADER_PERIOD", "STARTS",
           "INPUT_COLUMNS", "PROFILE_AXES", "PROFILE_DEFAULTS", "RATE_AXES", "RATE_DEFAULTS", "input_columns"]

#: attack classes: no attack, a step on one channel, and Sec. VI's three constructions
CLASSES = ("healthy", "step", "quantifiable", "stealthy", "nonstealthy")
SEC6_CLASSES = ("quantifiable", "stealthy", "nonstealthy")
#: step channels -> ("y", column of y~) or ("u", None) for the received u_{i-1}
CHANNELS = {"gap": ("y", 0), "rel_speed": ("y", 1), "v": ("y", 2), "a": ("y", 3), "u_prev": ("u", None)}
CHANNEL_UNITS = {c: UNITS[c] for c in CHANNELS}
#: realistic healthy inputs: noise shapes and the leader's drive -----------------------------------------------
#: the sweep axes of platoon_smo.simulation.profiles, after the others (so a spec that leaves them at their
#: defaults plans the same runs, and hashes the same: :meth:`AttackCell.to_json` leaves default ones out):
#:   leader_profile = "sine" | "hard_brake" | "city" | "highway" | "wltc"   car 0's drive ("sine": the
#:       `leader` amplitude; the others take leader = 0, start the platoon at their own speed and need no
#:       more: a hard brake 4-6 m/s^2 for 1-3 s from 25 m/s, t_end >= 15 s; city / highway / wltc: WLTC
#:       class 3b phases with stops, from a standstill, repeated past their 1022 / 777 / 1800 s)
#:   noise_shape = "uniform" | "offset" | "drift" | "sine" | "mixed"   the monitored link's noise: a
#:       deterministic shape up to noise_shape_fraction * the run's bound (noise * zeta_bar) plus uniform
#:       noise on the rest, so it stays inside the bound ("uniform": today's, the fraction ignored)
#:   noise_channel = "all" | "gap" | "rel_speed" | "v" | "a"   the shaped measurement(s)
#:   noise_shape_fraction = 0 .. 1   f, the shape's share of the bound (a value, a list or a range)
PROFILE_DEFAULTS = {"leader_profile": "sine", "noise_shape": "uniform", "noise_channel": "all",
                    "noise_shape_fraction": 0.5}
PROFILE_AXES = tuple(PROFILE_DEFAULTS)
_STRING_AXES = ("design", "deploy", "start", "fault", "leader_profile", "noise_shape", "noise_channel")
#: the sweep axes, outermost first in a grid (runs sharing a compiled loop stay together)
AXES = ("design", "deploy", "start", "tau", "vehicles", "fault", "leader", "r_tau", "noise", "radar_hz", "can_hz",
        "v2v_hz", "v2v_loss", "v2v_lost") + PROFILE_AXES
#: the sensor-rate axes (simulation/rates.py): at their defaults (:data:`RATE_DEFAULTS`) they leave a spec's
#: hash, its run table and its outcome columns as they were without them
RATE_AXES = ("radar_hz", "can_hz", "v2v_hz", "v2v_loss", "v2v_lost")
RATE_DEFAULTS = {"radar_hz": 0.0, "can_hz": 0.0, "v2v_hz": 0.0, "v2v_loss": 0.0, "v2v_lost": "hold"}
#: the axes whose values are strings
_STRING_AXES = _STRING_AXES + ("v2v_lost",)
#: observer starts: at the true state (as platoon-smo simulate) or from the first measurement (as the
#: bundle's smo_init_from_measurement: x~(0) = C~^+ (y~(0) - c~), z(0) = y2(0), noise included)
STARTS = ("true", "measurement")
DOES = ("grid", "sampled")
KNOWLEDGE = ("nominal", "exact")
#: Sec. VI's attack onset [s] (platoon_smo.simulation.scenarios.T_ON), the default onset
T_ON = 10.0
#: largest number of runs one spec may plan (:data:`platoon_smo.common.limits.MAX_CAMPAIGN_RUNS`)
MAX_RUNS = MAX_CAMPAIGN_RUNS
#: largest number of samples a run may have (:data:`platoon_smo.common.limits.MAX_SAMPLES`)
MAX_SAMPLES = LIMIT_SAMPLES
#: cost model of the default chunk size: seconds per sample and link of the compiled loop (measured
#: with bench/bench_simulation.py, ~0.25 s per 600 000 samples, rounded up); a constant, so that the
#: chunk layout (and so resuming) depends on the spec alone, never on the machine
RUN_COST_S = 4e-7
#: the default chunk aims at this many seconds of compute per Dask task (scheduling costs ~2 ms)
CHUNK_TARGET_S = 2.0
#: ... but makes no more than about this many part files (10^6 runs: chunks of 500)
MAX_PARTS = 2000
_MAX_CHUNK = 4096

_TOP = {"campaign", "sweep", "attack"}
_CAMPAIGN_KEYS = {"seed", "doe", "samples", "seeds", "t_end", "dt", "method", "link", "chunk", "params", "name"}
_ATTACK_KEYS = {"class", "name", "channel", "magnitude", "onset", "knowledge", "samples", "seeds", "sweep"}
_CONTINUOUS = ("r_tau", "noise", "leader", "noise_shape_fraction", "v2v_loss")
#: period [s] of the leader's manoeuvre u_0(t) = leader * sin(2 pi t / LEADER_PERIOD)
LEADER_PERIOD = 20.0


# ---------------------------------------------- realistic healthy inputs: the axes' checks


def _profile_axis_value(name: str, w: str, x):
    """One value of a profile axis (named ``w`` in messages), checked."""
    if name == "noise_shape_fraction":
        x = _number(w, x)
        if not 0.0 <= x <= 1.0:
            raise ParameterError(f"{w} is the noise shape's share of the bound and must lie in [0, 1]; got {x!r}")
        return x
    choices = {"leader_profile": LEADER_PROFILES, "noise_shape": NOISE_SHAPES, "noise_channel": NOISE_CHANNELS}
    return _str(w, x, choices[name])


def _profile_axis_default(name: str, axis) -> bool:
    """A profile axis left at its default (left out of the spec hash: old specs keep theirs)."""
    return name in PROFILE_DEFAULTS and axis.values == (PROFILE_DEFAULTS[name],)


def _check_profile_cell(w: str, axes: dict, t_end: float) -> None:
    """A non-sine leader profile with a non-zero `leader` amplitude, or a hard brake longer than t_end: refused."""
    lead = axes["leader"]
    amps = lead.values if lead.values is not None else lead.range
    for prof in axes["leader_profile"].values:
        try:
            check_leader_profile(prof, t_end, max(abs(a) for a in amps))
        except ParameterError as exc:
            raise ParameterError(f"{w}: leader_profile = {prof!r}: {exc}") from None


@dataclass(frozen=True)
class Axis:
    """One sweep axis: discrete ``values``, or a continuous ``range`` (``levels`` points in a grid)."""

    name: str
    values: tuple | None = None
    range: tuple[float, float] | None = None
    levels: int | None = None

    def grid_values(self) -> tuple:
        """The values a grid takes: the list, or ``levels`` evenly spaced points of the range."""
        if self.values is not None:
            return self.values
        lo, hi = self.range
        return tuple(float(x) for x in np.linspace(lo, hi, self.levels))

    def to_json(self) -> dict:
        """Normalised form (part of the spec hash)."""
        if self.values is not None:
            return {"values": list(self.values)}
        d = {"range": list(self.range)}
        if self.levels is not None:
            d["levels"] = self.levels
        return d


@dataclass(frozen=True)
class AttackCell:
    """One ``[[attack]]`` entry with its sweep resolved (campaign axes overridden by its own)."""

    index: int
    name: str
    cls: str
    channel: str  #: "" unless class = "step"
    magnitudes: tuple[float, ...]  #: () for healthy
    onsets: tuple[float, ...]  #: () for healthy
    knowledge: str  #: "" unless a Sec. VI class
    count: int  #: samples (sampled) or seeds (grid) per magnitude and onset
    axes: dict  #: axis name -> Axis

    def to_json(self) -> dict:
        """Normalised form (part of the spec hash)."""
        return {"name": self.name, "class": self.cls, "channel": self.channel, "magnitude": list(self.magnitudes),
                "onset": list(self.onsets), "knowledge": self.knowledge, "count": self.count,
                "sweep": {a: self.axes[a].to_json() for a in AXES
                          if not (_profile_axis_default(a, self.axes[a]) or _default_rate(self.axes[a]))}}

    @property
    def uses_rates(self) -> bool:
        """Some sensor-rate axis is off its default (the run table then has the rate columns)."""
        return any(not _default_rate(self.axes[a]) for a in RATE_AXES)

    @property
    def uses_profiles(self) -> bool:
        """Some profile axis is off its default (the run table then has the profile columns)."""
        return any(not _profile_axis_default(a, self.axes[a]) for a in PROFILE_AXES)


def _default_rate(ax: Axis) -> bool:
    """A sensor-rate axis at its single default value (left out of the spec hash: specs without rates keep it)."""
    return ax.name in RATE_AXES and ax.values == (RATE_DEFAULTS[ax.name],)


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign spec.  ``normalized`` (JSON) and ``hash`` identify it for resuming."""

    source: str
    name: str
    seed: int
    doe: str
    t_end: float
    dt: float
    method: str
    link: int
    chunk: int
    params: Params = dataclasses.field(repr=False)
    cells: tuple[AttackCell, ...] = dataclasses.field(repr=False)
    normalized: dict = dataclasses.field(repr=False)
    hash: str = ""
    text: str = dataclasses.field(default="", repr=False)  #: the spec file's text (copied to DIR/spec.toml)

    @property
    def n_steps(self) -> int:
        """Samples per run, K = round(t_end / dt)."""
        return int(round(self.t_end / self.dt))


# --------------------------------------------------------------------------------------------- helpers

def _number(where: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ParameterError(f"{where} must be a number; got {v!r}")
    if not math.isfinite(v):
        raise ParameterError(f"{where} must be finite; got {v!r}")
    return float(v)


def _int(where: str, v, lo: int | None = None, hi: int | None = None) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ParameterError(f"{where} must be an integer; got {v!r}")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        rng = f">= {lo}" if hi is None else f"in {lo}..{hi}"
        raise ParameterError(f"{where} must be an integer {rng}; got {v!r}")
    return int(v)


def _str(where: str, v, choices=None) -> str:
    if not isinstance(v, str) or not v:
        raise ParameterError(f"{where} must be a non-empty string; got {v!r}")
    if choices is not None and v not in choices:
        raise ParameterError(f"{where} must be one of {list(choices)}; got {v!r}")
    return v


def _numbers(where: str, v, check) -> tuple[float, ...]:
    """A number or a non-empty list of distinct numbers, each passed through ``check(where_j, x)``."""
    items = v if isinstance(v, list) else [v]
    if not items:
        raise ParameterError(f"{where} must be a number or a non-empty list of numbers; got {v!r}")
    out = tuple(check(f"{where}[{j}]" if isinstance(v, list) else where, x) for j, x in enumerate(items))
    if len(set(out)) != len(out):
        raise ParameterError(f"{where} must not repeat a value; got {v!r}")
    return out


def design_label(order, h) -> str:
    """``ORDER:H``, e.g. ``2134:3`` (the CLI's ``--design`` form)."""
    return "".join(str(int(j)) for j in order) + f":{int(h)}"


def parse_design(where: str, v, p: int) -> str:
    """A design as ``"2134:3"`` or ``{order = [2, 1, 3, 4], h = 3}``, checked against p outputs; its label."""
    if isinstance(v, str):
        txt = v
        if ":" not in txt or not txt.split(":")[0].isdigit() or not txt.split(":")[1].isdigit():
            raise ParameterError(f"{where} must be ORDER:H (e.g. '2134:3') or {{order = [...], h = H}}; got {v!r}")
        order, h = [int(c) for c in txt.split(":")[0]], int(txt.split(":")[1])
    elif isinstance(v, dict):
        extra = set(v) - {"order", "h"}
        if extra or "order" not in v or "h" not in v:
            raise ParameterError(f"{where} must be {{order = [...], h = H}}; got {v!r}")
        order = v["order"]
        if not isinstance(order, list) or not all(isinstance(j, int) and not isinstance(j, bool) for j in order):
            raise ParameterError(f"{where}.order must be a list of integers; got {order!r}")
        h = _int(f"{where}.h", v["h"])
    else:
        raise ParameterError(f"{where} must be ORDER:H (e.g. '2134:3') or {{order = [...], h = H}}; got {v!r}")
    if sorted(order) != list(range(1, p + 1)):
        raise ParameterError(f"{where}: the order must be a permutation of 1..{p} (the outputs y~); got {order!r}")
    if not 0 <= h <= p:
        raise ParameterError(f"{where}: h must be in 0..{p}; got {h!r}")
    return design_label(order, h)


def params_fields(P: Params) -> dict:
    """The fields of a Params as a plain, picklable and JSON-ready dict."""
    d = {f.name: getattr(P, f.name) for f in dataclasses.fields(P)}
    d["initial"] = dict(d["initial"])
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


def params_from_fields(d: dict) -> Params:
    """Inverse of :func:`params_fields` (validated again by Params)."""
    kw = dict(d)
    for k in ("r_tau_bounds", "a_fil", "A_nu", "A22s", "rho", "Delta_y_bar", "zeta_bar"):
        kw[k] = tuple(kw[k])
    if kw.get("sensors") is not None:
        kw["sensors"] = tuple(kw["sensors"])
    return Params(**kw)


# ----------------------------------------------------------------------------------------------- axes

def _axis(where: str, name: str, v, doe: str, P: Params, link: int) -> Axis:
    """Parse one sweep axis and check its values against their declared bounds."""

    def check_value(w, x):
        """One value of the axis, checked against its bounds."""
        return _axis_value(name, w, x, P, link)

    if isinstance(v, dict) and name != "design":
        keys = set(v)
        if keys == {"values"}:
            vals = v["values"]
            if not isinstance(vals, list) or not vals:
                raise ParameterError(f"{where}.values must be a non-empty list; got {vals!r}")
        elif keys in ({"range"}, {"range", "levels"}):
            return _range_axis(where, name, v, doe, check_value)
        else:
            raise ParameterError(f"{where} must be a value, a list, {{values = [...]}} or {{range = [lo, hi]}}; "
                                 f"got {v!r}")
    else:
        vals = v if isinstance(v, list) else [v]
        if not vals:
            raise ParameterError(f"{where} must not be an empty list")
    out = tuple(check_value(f"{where}[{j}]", x) for j, x in enumerate(vals))
    if len(set(out)) != len(out):
        raise ParameterError(f"{where} must not repeat a value; got {v!r}")
    return Axis(name, values=out)


def _range_axis(where: str, name: str, v: dict, doe: str, check_value) -> Axis:
    """A continuous axis given as {range = [lo, hi]} (with levels = N in a grid), its ends checked."""
    if name not in _CONTINUOUS:
        raise ParameterError(f"{where}: only {list(_CONTINUOUS)} take a range; {name} takes a value "
                             f"or a list of values" + (" (each tau is a design of its own, built once "
                                                       "per worker)" if name == "tau" else "")
                             + f"; got {v!r}")
    r = v["range"]
    if not isinstance(r, list) or len(r) != 2:
        raise ParameterError(f"{where}.range must be [lo, hi]; got {r!r}")
    lo, hi = check_value(f"{where}.range[0]", r[0]), check_value(f"{where}.range[1]", r[1])
    if not lo < hi:
        raise ParameterError(f"{where}.range must have lo < hi; got {r!r}")
    levels = None
    if doe == "grid":
        if "levels" not in v:
            raise ParameterError(f"{where}: a range in a grid needs levels = N (N >= 2 evenly spaced "
                                 f"points), or give values; got {v!r}")
        levels = _int(f"{where}.levels", v["levels"], 2, 1000)
    elif "levels" in v:
        raise ParameterError(f"{where}.levels applies to doe = 'grid' only (a sampled range is drawn "
                             f"uniformly); got {v!r}")
    return Axis(name, range=(lo, hi), levels=levels)


def _axis_value(name: str, w: str, x, P: Params, link: int):
    """The value ``x`` (named ``w`` in messages) of the sweep axis ``name``, checked against its declared bounds."""
    lo_r, hi_r = P.r_tau_bounds
    if name == "r_tau":
        x = _number(w, x)
        if not lo_r <= x <= hi_r:
            raise ParameterError(f"{w} must lie within [vehicle].r_tau_bounds = {[lo_r, hi_r]} "
                                 f"(ass:sys_uncertainty); got {x!r}")
        return x
    if name == "noise":
        x = _number(w, x)
        if not 0.0 <= x <= 1.0:
            raise ParameterError(f"{w} is a fraction of [bounds].zeta_bar and must lie in [0, 1] "
                                 f"(ass:bound: the noise is bounded by zeta_bar); got {x!r}")
        return x
    if name == "leader":
        x = _number(w, x)
        # |u_0 - a_0| <= leader * omega * tau_{i-1} for u_0 = leader sin(omega t) from rest (tau da/dt = u - a),
        # so |eta~| = |r_tau - 1| |u_0 - a_0| stays within [bounds].eta_tilde_bar (ass:bound) if:
        omega = 2 * math.pi / LEADER_PERIOD
        worst = max(abs(lo_r - 1), abs(hi_r - 1)) * x * omega * (P.r_tau * P.tau_prev / lo_r)
        if x < 0 or worst > P.eta_tilde_bar:
            raise ParameterError(f"{w} is the amplitude [m/s^2] of the leader's input u_0 = A sin(2 pi t / "
                                 f"{LEADER_PERIOD:g} s) and must be >= 0 with |r_tau - 1| A omega tau_(i-1) <= "
                                 f"[bounds].eta_tilde_bar = {P.eta_tilde_bar:g} (ass:bound); got {x!r}")
        return x
    if name in PROFILE_AXES:
        return _profile_axis_value(name, w, x)
    if name == "tau":
        x = _number(w, x)
        lo_tau, hi_tau = RANGES[("vehicle", "tau")][:2]
        if not lo_tau <= x <= hi_tau:
            raise ParameterError(f"{w} (car i's engine time constant) must be in [{lo_tau:g}, {hi_tau:g}] s "
                                 f"(the range of [vehicle].tau); got {x!r}")
        return x
    if name == "vehicles":
        return _int(w, x, link + 1, 1024)
    if name == "design":
        return parse_design(w, x, P.p)
    if name == "deploy":
        x = _str(w, x)
        plugins.check_deploy(w, x)
        return x
    if name == "start":
        return _str(w, x, STARTS)
    if name == "fault":
        x = _str(w, x)
        plugins.check_fault(w, x)
        return x
    return _rate_value(name, w, x)


def _rate_value(name: str, w: str, x):
    """A value of a sensor-rate axis (the rates' sample counts are checked against dt by :func:`_check_rates`)."""
    from platoon_smo.simulation.rates import LOST_MODES, MAX_LOSS

    if name == "v2v_lost":
        return _str(w, x, LOST_MODES)
    x = _number(w, x)
    if name == "v2v_loss":
        if not 0.0 <= x <= MAX_LOSS:
            raise ParameterError(f"{w} is the probability that a V2V message is lost and must be in "
                                 f"[0, {MAX_LOSS:g}] (0.1-0.3 typical); got {x!r}")
        return x
    if name in ("radar_hz", "can_hz", "v2v_hz"):
        if x < 0:
            raise ParameterError(f"{w} is a sensor rate in Hz and must be 0 (every sample) or positive; got {x!r}")
        return x
    raise AssertionError(name)  # pragma: no cover


def _check_rates(where: str, axes: dict, dt: float) -> None:
    """Every rate an integer number of samples of dt and at most 1/dt; NaN messages only with the fault policy."""
    from platoon_smo.simulation.rates import hold_samples

    for a in ("radar_hz", "can_hz", "v2v_hz"):
        for j, hz in enumerate(axes[a].values):
            hold_samples(f"{where}.{a}" + (f"[{j}]" if len(axes[a].values) > 1 else ""), hz, dt)
    raw = [d for d in axes["deploy"].values if not plugins.uses_policy(d)]
    if "nan" in axes["v2v_lost"].values and raw:
        raise ParameterError(f"{where}.v2v_lost = 'nan' passes a lost V2V message to the detector as NaN, which "
                             f"only the fault policy bridges; deploy {raw} runs the raw smo_step (use "
                             f"v2v_lost = 'hold' there, or a deploy option with the policy)")  # pragma: no cover


def _default_axes(P: Params) -> dict:
    from platoon_smo.designer.numeric import CHOSEN

    return {"design": design_label(*CHOSEN), "deploy": "paper", "start": "true", "tau": P.tau, "vehicles": None,
            "fault": "none",
            "leader": 0.0, "r_tau": P.r_tau, "noise": 1.0, **RATE_DEFAULTS, **PROFILE_DEFAULTS}


def _sweep(where: str, raw, doe: str, P: Params, link: int, base: dict | None) -> dict:
    if not isinstance(raw, dict):
        raise ParameterError(f"{where} must be a table of axes; got {raw!r}")
    for k in raw:
        if k not in AXES:
            raise ParameterError(f"unknown axis {where}.{k}; expected one of {list(AXES)}")
    out = dict(base) if base is not None else {}
    defaults = _default_axes(P)
    for a in AXES:
        if a in raw:
            out[a] = _axis(f"{where}.{a}", a, raw[a], doe, P, link)
        elif a not in out:
            d = defaults[a] if a != "vehicles" else link + 1
            out[a] = Axis(a, values=(d,))
    return out


# -------------------------------------------------------------------------------------------- parsing

@dataclass(frozen=True)
class _Campaign:
    """The validated [campaign] table (and the parameters it names), what the attacks are parsed against."""

    P: Params
    seed: int
    doe: str
    dt: float
    method: str
    t_end: float
    K: int  #: samples per run
    link: int
    name: str
    count_key: str  #: "samples" (sampled) or "seeds" (grid)
    other: str  #: the count key that does not apply
    default_count: int | None


def _campaign_table(raw: dict, source: str, base_dir: Path | None, params_path) -> _Campaign:
    """The top-level keys and the [campaign] table: parameters, seed, doe, dt, method, t_end, link, name, count."""
    for k in raw:
        if k not in _TOP:
            raise ParameterError(f"unknown key {k!r} at top level; expected {sorted(_TOP)}")
    if "campaign" not in raw or not isinstance(raw["campaign"], dict):
        raise ParameterError(f"missing table [campaign] (keys {sorted(_CAMPAIGN_KEYS)})")
    c = raw["campaign"]
    for k in c:
        if k not in _CAMPAIGN_KEYS:
            raise ParameterError(f"unknown key [campaign].{k}; expected one of {sorted(_CAMPAIGN_KEYS)}")
    # the parameter file: the spec's own, or --params, or Table 1
    if "params" in c and params_path is not None:
        raise ParameterError(f"give the parameter file either as [campaign].params = {c['params']!r} or with "
                             f"--params {str(params_path)!r}, not both")
    if "params" in c:
        rel = Path(_str("[campaign].params", c["params"]))
        ppath = rel if rel.is_absolute() or base_dir is None else Path(base_dir) / rel
    else:
        ppath = params_path
    try:
        P = load_params(ppath)
    except ParameterError as exc:
        raise ParameterError(f"[campaign].params: {exc}") from None
    for k in ("seed", "doe"):
        if k not in c:
            raise ParameterError(f"missing key [campaign].{k}" + (" (an integer >= 0)" if k == "seed"
                                                                   else f" (one of {list(DOES)})"))
    seed = _int("[campaign].seed", c["seed"], 0, 2**63 - 1)
    doe = _str("[campaign].doe", c["doe"], DOES)
    dt = _number("[campaign].dt", c["dt"]) if "dt" in c else P.dt
    if not MIN_DT <= dt <= MAX_DT:  # the parameter file's own range ([simulation].dt)
        raise ParameterError(f"[campaign].dt must be in [{MIN_DT:g}, {MAX_DT:g}] s (the range of [simulation].dt: "
                             f"the SMO needs a small step; below {MIN_DT:g} s a second is a million samples); "
                             f"got {dt!r}")
    from platoon_smo.codegen.observer import METHODS

    method = _str("[campaign].method", c["method"], sorted(METHODS)) if "method" in c else P.method
    t_end = _number("[campaign].t_end", c["t_end"]) if "t_end" in c else P.t_end
    lo_t, hi_t = RANGES[("simulation", "t_end")][:2]
    if not lo_t <= t_end <= hi_t:
        raise ParameterError(f"[campaign].t_end must be in [{lo_t:g}, {hi_t:g}] s (the range of "
                             f"[simulation].t_end); got {t_end!r}")
    K = int(round(t_end / dt))
    if K < 2:
        raise ParameterError(f"[campaign].t_end = {t_end!r} s is less than two samples of dt = {dt!r} s")
    if K > MAX_SAMPLES:
        raise ParameterError(f"[campaign].t_end = {t_end:g} s at dt = {dt:g} s is {K:.3g} samples, more than "
                             f"the {MAX_SAMPLES:.0e} a run may record; shorten t_end")
    link = _int("[campaign].link", c["link"], 1, 1023) if "link" in c else 1
    name = _str("[campaign].name", c["name"]) if "name" in c else Path(source).stem
    count_key, other = ("samples", "seeds") if doe == "sampled" else ("seeds", "samples")
    if other in c:
        raise ParameterError(f"[campaign].{other} does not apply to doe = {doe!r} (use {count_key}); "
                             f"got {other} = {c[other]!r}")
    default_count = _int(f"[campaign].{count_key}", c[count_key], 1, MAX_RUNS) if count_key in c else None
    return _Campaign(P, seed, doe, dt, method, t_end, K, link, name, count_key, other, default_count)


def _magnitudes(w: str, a: dict, cls: str, channel: str) -> tuple[float, ...]:
    """An attack's magnitudes: a step's non-zero signed size, or the positive scale of a Sec. VI construction."""
    if cls == "step":
        if "magnitude" not in a:
            raise ParameterError(f"missing key {w}.magnitude (the step size in "
                                 f"{CHANNEL_UNITS[channel]}, a number or a list)")

        def mag(wj, x):
            x = _number(wj, x)
            if x == 0 or abs(x) > MAX_ATTACK_MAGNITUDE:
                raise ParameterError(f"{wj} must be non-zero (a zero step is the healthy class) and of size "
                                     f"at most {MAX_ATTACK_MAGNITUDE:g} {CHANNEL_UNITS[channel]} (the limit "
                                     f"MAX_ATTACK_MAGNITUDE); got {x!r}")
            return x
    else:
        def mag(wj, x):
            x = _number(wj, x)
            if not 0 < x <= MAX_ATTACK_MAGNITUDE:
                raise ParameterError(f"{wj} scales Sec. VI's {cls} attack (1 = the paper's) and must be "
                                     f"in (0, {MAX_ATTACK_MAGNITUDE:g}] (the limit MAX_ATTACK_MAGNITUDE); "
                                     f"got {x!r}")
            return x
    return _numbers(f"{w}.magnitude", a.get("magnitude", 1.0), mag)


def _attack(i: int, a: dict, cp: _Campaign, base: dict, names: set) -> AttackCell:
    """One [[attack]] table as an AttackCell (its class, channel, magnitudes, onsets, knowledge, count, sweep);
    its name is added to ``names`` (the names of the attacks before it)."""
    w = f"attack[{i}]"
    for k in a:
        if k not in _ATTACK_KEYS:
            raise ParameterError(f"unknown key {w}.{k}; expected one of {sorted(_ATTACK_KEYS)}")
    if "class" not in a:
        raise ParameterError(f"missing key {w}.class (one of {list(CLASSES)})")
    cls = _str(f"{w}.class", a["class"], CLASSES)
    channel = ""
    if cls == "step":
        if "channel" not in a:
            raise ParameterError(f"missing key {w}.channel (one of {list(CHANNELS)}) for a step attack")
        channel = _str(f"{w}.channel", a["channel"], list(CHANNELS))
    elif "channel" in a:
        raise ParameterError(f"{w}.channel applies to class = 'step' only; got channel = {a['channel']!r} "
                             f"for class {cls!r}")
    nm = _str(f"{w}.name", a["name"]) if "name" in a else (f"step_{channel}" if cls == "step" else cls)
    if nm in names:
        raise ParameterError(f"{w}.name: two attacks are named {nm!r}; give each a distinct name")
    names.add(nm)
    if cls == "healthy":
        for k in ("magnitude", "onset", "knowledge"):
            if k in a:
                raise ParameterError(f"{w}.{k} does not apply to class = 'healthy'; got {a[k]!r}")
        mags, onsets, knowledge = (), (), ""
    else:
        mags = _magnitudes(w, a, cls, channel)

        def onset(wj, x):
            x = _number(wj, x)
            if not 0.0 <= x < cp.t_end:
                raise ParameterError(f"{wj} must be in [0, t_end = {cp.t_end:g}) s; got {x!r}")
            return x
        onsets = _numbers(f"{w}.onset", a.get("onset", T_ON), onset)
        if cls in SEC6_CLASSES:
            knowledge = _str(f"{w}.knowledge", a["knowledge"], KNOWLEDGE) if "knowledge" in a else "nominal"
        elif "knowledge" in a:
            raise ParameterError(f"{w}.knowledge applies to Sec. VI's classes {list(SEC6_CLASSES)} only; "
                                 f"got {a['knowledge']!r} for class {cls!r}")
        else:
            knowledge = ""
    if cp.other in a:
        raise ParameterError(f"{w}.{cp.other} does not apply to doe = {cp.doe!r} (use {cp.count_key}); "
                             f"got {a[cp.other]!r}")
    if cp.count_key in a:
        count = _int(f"{w}.{cp.count_key}", a[cp.count_key], 1, MAX_RUNS)
    elif cp.default_count is not None:
        count = cp.default_count
    else:
        raise ParameterError(f"missing key {cp.count_key}: give [campaign].{cp.count_key} or {w}.{cp.count_key} "
                             f"(runs per magnitude and onset)")
    axes = _sweep(f"{w}.sweep", a.get("sweep", {}), cp.doe, cp.P, cp.link, base)
    _check_rates(f"{w}.sweep" if "sweep" in a else "[sweep]", axes, cp.dt)
    _check_profile_cell(w, axes, cp.t_end)
    return AttackCell(i, nm, cls, channel, mags, onsets, knowledge, count, axes)


def parse_spec(raw: dict, source: str = "<spec>", base_dir: Path | None = None,
               params_path: str | Path | None = None) -> CampaignSpec:
    """Validate a parsed TOML spec (see the module docstring); ``params_path`` is the CLI's --params.

    Raises
    ------
    ParameterError
        Naming the key, the value and what was expected.
    """
    cp = _campaign_table(raw, source, base_dir, params_path)
    base = _sweep("[sweep]", raw.get("sweep", {}), cp.doe, cp.P, cp.link, None)
    _check_rates("[sweep]", base, cp.dt)
    atk = raw.get("attack")
    if not isinstance(atk, list) or not atk or not all(isinstance(a, dict) for a in atk):
        raise ParameterError(f"the spec needs at least one [[attack]] table (class one of {list(CLASSES)}); "
                             f"got {atk!r}")
    names: set = set()
    spec_cells = tuple(_attack(i, a, cp, base, names) for i, a in enumerate(atk))
    n_runs = _count_runs(spec_cells, cp.doe)
    if n_runs > MAX_RUNS:
        raise ParameterError(f"the spec plans {n_runs} runs, more than the {MAX_RUNS} one campaign may hold; "
                             f"reduce samples/seeds or the sweep")
    c = raw["campaign"]
    if "chunk" in c:
        chunk = _int("[campaign].chunk", c["chunk"], 1, _MAX_CHUNK)
    else:
        chunk = _default_chunk(spec_cells, cp.K, cp.doe)
    normalized = {
        # 2: deploy "paper" runs the fault policy (smo_update); "legacy" is the raw step format 1 ran
        "format": 2,
        "campaign": {"name": cp.name, "seed": cp.seed, "doe": cp.doe, "t_end": cp.t_end, "dt": cp.dt,
                     "method": cp.method, "link": cp.link, "chunk": chunk, "runs": n_runs},
        "params": {"source": cp.P.source, "values": params_fields(cp.P)},
        "attacks": [cell.to_json() for cell in spec_cells],
    }
    hashed = {**normalized, "campaign": {k: v for k, v in normalized["campaign"].items() if k != "name"}}
    h = hashlib.sha256(dumps_json(hashed).encode()).hexdigest()[:16]  # the name (file stem) is a label only
    return CampaignSpec(source, cp.name, cp.seed, cp.doe, cp.t_end, cp.dt, cp.method, cp.link, chunk, cp.P,
                        spec_cells, normalized, h)


def load_spec(path: str | Path, params_path: str | Path | None = None) -> CampaignSpec:
    """Read and validate a spec file.

    Raises
    ------
    ParameterError
        If the file is unreadable, not TOML, or any key is missing, unknown or out of range.
    """
    p = Path(path)
    data = read_input_file(p, "campaign spec", limit=MAX_SPEC_BYTES)  # a regular file, read without blocking
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ParameterError(f"cannot read campaign spec {str(p)!r}: {exc}") from None
    raw = parse_toml(text, f"campaign spec {str(p)!r}")  # nesting bounded: never a RecursionError
    try:
        return dataclasses.replace(parse_spec(raw, p.name, p.parent, params_path), text=text)
    except ParameterError as exc:
        raise ParameterError(f"{p.name}: {exc}") from None


# ------------------------------------------------------------------------------------------- planning

def _n_ref(cell: AttackCell) -> int:
    nm = max(1, len(cell.magnitudes)) * max(1, len(cell.onsets))
    return nm * len(cell.axes["design"].values) * len(cell.axes["deploy"].values)


def _n_sample(cell: AttackCell, doe: str) -> int:
    nm = max(1, len(cell.magnitudes)) * max(1, len(cell.onsets))
    if doe == "sampled":
        return nm * cell.count
    return nm * cell.count * math.prod(len(cell.axes[a].grid_values()) for a in AXES)


def _count_runs(cells, doe: str) -> int:
    return sum(_n_ref(c) + _n_sample(c, doe) for c in cells)


def _default_chunk(cells, K: int, doe: str) -> int:
    """Runs per task from the constant cost model (see RUN_COST_S): ~CHUNK_TARGET_S of compute."""
    tot_runs, tot_cost = 0, 0.0
    for c in cells:
        n = _n_sample(c, doe)
        veh = c.axes["vehicles"].grid_values()
        links = float(np.mean([v - 1 for v in veh]))
        mult = 1.0
        if c.knowledge == "exact":
            mult = 3.0 if c.cls == "stealthy" else 2.0
        tot_runs += n
        tot_cost += n * K * links * RUN_COST_S * mult
    per_run = tot_cost / max(tot_runs, 1)
    by_cost = math.ceil(CHUNK_TARGET_S / max(per_run, 1e-9))
    by_parts = math.ceil((tot_runs + sum(_n_ref(c) for c in cells)) / MAX_PARTS)
    return int(min(_MAX_CHUNK, max(1, by_cost, by_parts)))


_GOLDEN = np.uint64(GOLDEN)


def derive_seeds(campaign_seed: int, run_index) -> np.ndarray:
    """Noise seed of each run: splitmix64(k + (index + 1) * golden) >> 1, k the campaign's SeedSequence key.

    A pure function of (campaign seed, run index): it does not depend on chunking, on the number of
    workers or on the order in which runs complete.  63 bits, so it fits a signed int64 column.
    """
    key = np.random.SeedSequence(int(campaign_seed)).generate_state(1, np.uint64)[0]
    idx = np.asarray(run_index, dtype=np.uint64)
    with np.errstate(over="ignore"):
        z = splitmix64(key + (idx + np.uint64(1)) * _GOLDEN)
    return (z >> np.uint64(1)).astype(np.int64)


#: input columns of the run table, in order
INPUT_COLUMNS = ("run", "role", "cell", "attack", "class", "channel", "magnitude", "onset", "knowledge", "design",
                 "deploy", "start", "fault", "tau", "vehicles", "leader", "r_tau", "noise", "seed")


def input_columns(spec: CampaignSpec) -> tuple[str, ...]:
    """The run table's columns: :data:`INPUT_COLUMNS`, then the sensor-rate axes if a cell sets one and the profile
    axes if a cell sets one (a spec without them keeps its run table, and a committed campaign its runs.parquet)."""
    return (INPUT_COLUMNS + (RATE_AXES if any(c.uses_rates for c in spec.cells) else ())
            + (PROFILE_AXES if any(c.uses_profiles for c in spec.cells) else ()))


def plan(spec: CampaignSpec) -> dict[str, np.ndarray]:
    """The run table: one entry per run, columns :data:`INPUT_COLUMNS` (numpy arrays, strings as object).

    Reference runs (the nominal point, see the module docstring) come first, then the sample runs cell
    by cell.  Sampled draws come from ``default_rng(SeedSequence(campaign seed, spawn_key=(cell,)))``.
    Any change to the order or the draws of this plan must bump ``normalized["format"]`` (part of the
    spec hash), so that part files of the old plan are never resumed as the new one's.
    """
    P = spec.params
    cols: dict[str, list] = {k: [] for k in INPUT_COLUMNS + RATE_AXES + PROFILE_AXES if k not in ("run", "seed")}

    def add(cell, n, mag, on, axes_vals, role):
        cols["role"].append(np.full(n, role, dtype=object))
        cols["cell"].append(np.full(n, cell.index, dtype=np.int32))
        cols["attack"].append(np.full(n, cell.name, dtype=object))
        cols["class"].append(np.full(n, cell.cls, dtype=object))
        cols["channel"].append(np.full(n, cell.channel, dtype=object))
        cols["knowledge"].append(np.full(n, cell.knowledge, dtype=object))
        cols["magnitude"].append(np.broadcast_to(np.asarray(mag, float), (n,)).copy())
        cols["onset"].append(np.broadcast_to(np.asarray(on, float), (n,)).copy())
        for a in AXES:
            v = axes_vals[a]
            dtype = object if a in _STRING_AXES else (np.int32 if a == "vehicles" else float)
            arr = np.empty(n, dtype=dtype)
            arr[:] = v
            cols[a].append(arr)

    def mag_onsets(cell):
        if cell.cls == "healthy":
            return [(np.nan, np.nan)]
        return [(m, o) for m in cell.magnitudes for o in cell.onsets]

    for cell in spec.cells:  # reference runs: the nominal point
        for d in cell.axes["design"].values:
            for dep in cell.axes["deploy"].values:
                for m, o in mag_onsets(cell):
                    add(cell, 1, m, o, {"design": d, "deploy": dep, "start": "true", "tau": P.tau,
                                        "vehicles": spec.link + 1,
                                        "fault": "none", "leader": 0.0, "r_tau": P.r_tau, "noise": 1.0,
                                        **RATE_DEFAULTS, **PROFILE_DEFAULTS},
                        "reference")
    n_ref = sum(len(x) for x in cols["role"])
    for cell in spec.cells:
        mo = mag_onsets(cell)
        if spec.doe == "grid":
            values = [cell.axes[a].grid_values() for a in AXES]
            combos = list(itertools.product(*values))
            for m, o in mo:
                n = len(combos) * cell.count
                idx = np.repeat(np.arange(len(combos)), cell.count)
                vals = {a: np.array([combos[i][k] for i in idx], dtype=object) for k, a in enumerate(AXES)}
                vals = {a: (v.astype(float) if a not in _STRING_AXES + ("vehicles",) else
                            v.astype(np.int32) if a == "vehicles" else v) for a, v in vals.items()}
                add(cell, n, m, o, vals, "sample")
        else:
            rng = np.random.default_rng(np.random.SeedSequence(spec.seed, spawn_key=(cell.index,)))
            n = cell.count * len(mo)
            vals = {}
            for a in AXES:
                ax = cell.axes[a]
                if ax.values is not None:
                    pick = rng.integers(0, len(ax.values), size=n) if len(ax.values) > 1 else np.zeros(n, int)
                    arr = np.empty(n, dtype=object if a in _STRING_AXES else
                                   (np.int32 if a == "vehicles" else float))
                    arr[:] = [ax.values[i] for i in pick]
                    vals[a] = arr
                else:
                    lo, hi = ax.range
                    vals[a] = lo + (hi - lo) * rng.random(n)
            for j, (m, o) in enumerate(mo):
                sl = slice(j * cell.count, (j + 1) * cell.count)
                add(cell, cell.count, m, o, {a: v[sl] for a, v in vals.items()}, "sample")
    table = {k: (np.concatenate(v) if v else np.array([])) for k, v in cols.items()}
    n = len(table["role"])
    table["run"] = np.arange(n, dtype=np.int64)
    seeds = derive_seeds(spec.seed, table["run"])
    seeds[:n_ref] = P.seed  # the paper's single runs keep the params file's seed
    table["seed"] = seeds
    return {k: table[k] for k in input_columns(spec)}


def chunk_ranges(n_runs: int, chunk: int) -> list[tuple[int, int]]:
    """[lo, hi) run ranges of the chunks: consecutive runs, ``chunk`` per task (the last may be shorter)."""
    return [(lo, min(n_runs, lo + chunk)) for lo in range(0, n_runs, chunk)]
