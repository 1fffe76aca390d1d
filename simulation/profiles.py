"""Realistic healthy inputs: noise inside the bound that is not white, the leader's manoeuvres and drive cycles.

These are conditions under which the deployed detector must stay silent.

Noise shapes (:func:`apply_noise_shape`).  On the shaped channels c (one of :data:`MEASUREMENTS`, or all four)
the measurement noise of the monitored link becomes

    zeta_c(k) = s_c(t_k) + zeta~_c(k),   |s_c| <= f zeta_bar_c,   zeta~_c uniform on (1 - f) zeta_bar_c

(zeta~ is :mod:`.noise`'s counter-based stream with the bound ``zeta_bar - f zeta_bar``, s the deterministic
shape, carried by the loop's ``delta_y``), so |zeta_c| <= zeta_bar_c at every sample (`ass:bound`), up to
the rounding of one addition.  The kinds, with the seeded draws made once per run (:func:`shape_rng`):

* ``uniform``: s = 0 (the noise of :mod:`.noise`, today's);
* ``offset``: s = +-f zeta_bar, the sign per channel from the seed;
* ``drift``: a ramp from -f zeta_bar to +f zeta_bar over the whole drive (its direction per channel from the
  seed): a sensor whose bias drifts slowly through its whole tolerance;
* ``sine``: f zeta_bar sin(2 pi t / T + phi), T uniform in :data:`SINE_PERIOD_S` (5-60 s), phi uniform,
  both per channel;
* ``mixed``: the mean of the three (each at f / 3 of the bound).

``delta_y`` exists only for the monitored link, and the loop's ``zeta_bar`` is shared by every link: the other
links keep uniform noise, on the shaped channels with the smaller bound (1 - f) zeta_bar (inside the bound).

Leader profiles (:func:`leader_drive`).  Car 0 has no controller (:mod:`.plant`): tau_0 da/dt = d - a with d
its engine input.  A profile is an acceleration a_ref(t), continuous and bounded; d is its exact inversion
through car 0's zero-order-hold step, d_k = (a_ref(t_{k+1}) - Ad[2,2] a_ref(t_k)) / Bd[2,3], so the leader's
acceleration equals a_ref at every sample (its true tau_0, the world's, whatever r_tau; the speed follows to
within the inter-sample shape of a, O(dt |a'|)).  The platoon starts at the profile's speed, at the
controller's equilibrium (gap = r + h_ref v0, a = u = 0: :func:`platoon_at_speed`):

* ``sine``: d = A sin(2 pi t / 20 s) (the campaign's ``leader`` knob; Table 1's start, not this module);
* ``hard_brake``: cruise at :data:`CRUISE_SPEED` m/s, then from t_b uniform in :data:`BRAKE_ONSET_S` a braking
  of D uniform in :data:`BRAKE_DECEL` m/s^2 held H uniform in :data:`BRAKE_HOLD_S` s, entered and left with a
  jerk J uniform in :data:`BRAKE_JERK` m/s^3, then cruise again at the lower speed;
* ``city`` (WLTC class 3b low + medium phases, 0-1022 s), ``highway`` (high + extra-high, 1023-1800 s),
  ``wltc`` (the whole 1800 s cycle): the UN GTR 15 speed table (data/wltc_class3b.csv, 1 Hz) interpolated by
  a shape-preserving cubic (PCHIP: no overshoot below 0 at the stops, continuous acceleration); each starts
  and ends at a standstill (v0 = 0: the cars wait r apart) and repeats when the drive is longer.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from platoon_smo.common.errors import ParameterError

from .loop import MEASUREMENTS
from .plant import Platoon

__all__ = ["NOISE_SHAPES", "NOISE_CHANNELS", "LEADER_PROFILES", "CYCLES", "SINE_PERIOD_S", "CRUISE_SPEED",
           "BRAKE_DECEL", "BRAKE_HOLD_S", "BRAKE_JERK", "BRAKE_ONSET_S", "HARD_BRAKE_MIN_T_END", "LeaderDrive",
           "apply_noise_shape", "noise_shape", "shape_rng", "check_noise_shape", "check_leader_profile",
           "wltc_table", "cycle_speed", "leader_drive", "platoon_at_speed", "brake_parameters", "initial_speed"]

NOISE_SHAPES = ("uniform", "offset", "drift", "sine", "mixed")
NOISE_CHANNELS = ("all",) + MEASUREMENTS
#: range of the sine shape's period [s]
SINE_PERIOD_S = (5.0, 60.0)
LEADER_PROFILES = ("sine", "hard_brake", "city", "highway", "wltc")
#: drive cycles -> (first, last second) of data/wltc_class3b.csv
CYCLES = {"city": (0, 1022), "highway": (1023, 1800), "wltc": (0, 1800)}
#: hard_brake: the cruise speed before and the ranges its draws come from
CRUISE_SPEED = 25.0  # m/s (90 km/h): the hardest braking (6 m/s^2 for 3 s with ramps) leaves > 3 m/s
BRAKE_DECEL = (4.0, 6.0)  # m/s^2
BRAKE_HOLD_S = (1.0, 3.0)  # s
BRAKE_JERK = (8.0, 15.0)  # m/s^3: an emergency braking's build-up, ~0.3-0.75 s to full deceleration
BRAKE_ONSET_S = (5.0, 10.0)  # s
#: the shortest drive a hard brake fits in: its latest end (10 + 3 + 2 * 0.75 s) and 0.5 s of cruise
HARD_BRAKE_MIN_T_END = 15.0

_DATA = Path(__file__).with_name("data") / "wltc_class3b.csv"
_TAG_NOISE, _TAG_BRAKE = 0x5E1A, 0xB7A4


def shape_rng(seed: int, tag: int) -> np.random.Generator:
    """The generator of a run's draws (``tag`` keeps the noise shape's and the brake's streams apart)."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(tag)]))


def check_noise_shape(kind: str, channel: str, fraction: float) -> None:
    """Raise ParameterError naming the first bad one of (kind, channel, fraction)."""
    if kind not in NOISE_SHAPES:
        raise ParameterError(f"the noise shape must be one of {list(NOISE_SHAPES)}; got {kind!r}")
    if channel not in NOISE_CHANNELS:
        raise ParameterError(f"the noise channel must be one of {list(NOISE_CHANNELS)}; got {channel!r}")
    if isinstance(fraction, bool) or not isinstance(fraction, (int, float)) or not 0.0 <= fraction <= 1.0:
        raise ParameterError(f"the noise shape's fraction f of zeta_bar must be a number in [0, 1]; got {fraction!r}")


def _unit_shape(kind: str, rng: np.random.Generator, t: np.ndarray, c: int) -> np.ndarray:
    """s_c / (f zeta_bar_c) of channel c: |.| <= 1 (draws: 4 channels' worth each, whichever c is asked)."""
    span = max(float(t[-1]), 1e-300)
    if kind == "offset":
        return np.full(t.shape, rng.choice((-1.0, 1.0), size=4)[c])
    if kind == "drift":
        return rng.choice((-1.0, 1.0), size=4)[c] * np.clip(2.0 * t / span - 1.0, -1.0, 1.0)
    if kind == "sine":
        period, phase = rng.uniform(*SINE_PERIOD_S, size=4)[c], rng.uniform(0.0, 2 * np.pi, size=4)[c]
        return np.sin(2 * np.pi * t / period + phase)
    parts = [_unit_shape(k, rng, t, c) for k in ("offset", "drift", "sine")]  # mixed
    return (parts[0] + parts[1] + parts[2]) / 3.0


def apply_noise_shape(delta_y: np.ndarray, kind: str, channel: str, fraction: float, zeta_bar, dt: float,
                      seed: int) -> np.ndarray:
    """Add the shape s (see the module docstring) to ``delta_y`` (K, 4) in place; return the (4,) bound of
    the uniform part to give the loop (``zeta_bar`` where no shape is added).  ``uniform`` or f = 0 leave
    ``delta_y`` and ``zeta_bar`` as they are (the same arrays' values: bit-identical runs)."""
    check_noise_shape(kind, channel, fraction)
    zb = np.array(zeta_bar, dtype=float)
    if kind == "uniform" or fraction == 0.0:
        return zb
    t = np.arange(delta_y.shape[0]) * float(dt)
    cols = range(4) if channel == "all" else (MEASUREMENTS.index(channel),)
    for c in cols:
        amp = float(fraction) * zb[c]
        if amp > 0.0:
            delta_y[:, c] += amp * _unit_shape(kind, shape_rng(seed, _TAG_NOISE + c), t, c)
        zb[c] = zb[c] - amp
    return zb


def noise_shape(kind: str, channel: str, fraction: float, zeta_bar, n_steps: int, dt: float,
                seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(s (K, 4), bound of the uniform part (4,)): :func:`apply_noise_shape` on zeros."""
    s = np.zeros((int(n_steps), 4))
    return s, apply_noise_shape(s, kind, channel, fraction, zeta_bar, dt, seed)


def check_leader_profile(profile: str, t_end: float | None = None, amplitude: float = 0.0) -> None:
    """Raise ParameterError if ``profile`` is unknown, a hard brake does not fit in ``t_end``, or an amplitude
    (the sine's) is given to another profile."""
    if profile not in LEADER_PROFILES:
        raise ParameterError(f"the leader profile must be one of {list(LEADER_PROFILES)}; got {profile!r}")
    if profile != "sine" and amplitude:
        raise ParameterError(f"the leader amplitude {amplitude!r} m/s^2 is the 'sine' profile's; the profile "
                             f"{profile!r} takes none (give leader = 0)")
    if profile == "hard_brake" and t_end is not None and t_end < HARD_BRAKE_MIN_T_END:
        raise ParameterError(f"a hard brake needs a drive of at least {HARD_BRAKE_MIN_T_END:g} s (it starts at up "
                             f"to {BRAKE_ONSET_S[1]:g} s and lasts up to 4.5 s); got t_end = {t_end!r} s")


@lru_cache(maxsize=1)
def wltc_table() -> tuple[np.ndarray, np.ndarray]:
    """(t [s], v [m/s]) of the vendored WLTC class 3b table (1801 rows, 1 Hz)."""
    raw = np.loadtxt(_DATA, delimiter=",", comments="#", skiprows=4, usecols=(0, 1))
    return raw[:, 0], raw[:, 1] / 3.6


def _cycle_interpolant(profile: str):
    from scipy.interpolate import PchipInterpolator

    lo, hi = CYCLES[profile]
    t, v = wltc_table()
    return PchipInterpolator(t[lo:hi + 1] - lo, v[lo:hi + 1]), float(hi - lo)


def cycle_speed(profile: str, t: np.ndarray, derivative: int = 0) -> np.ndarray:
    """The cycle's speed (``derivative`` 1: acceleration) at times t >= 0, repeated past its end."""
    f, period = _cycle_interpolant(profile)
    return f(np.mod(np.asarray(t, dtype=float), period), derivative)


def brake_parameters(seed: int) -> dict:
    """The hard brake's draws: onset t_b [s], deceleration D [m/s^2], hold H [s], jerk J [m/s^3]."""
    rng = shape_rng(seed, _TAG_BRAKE)
    return {"t_b": rng.uniform(*BRAKE_ONSET_S), "decel": rng.uniform(*BRAKE_DECEL),
            "hold": rng.uniform(*BRAKE_HOLD_S), "jerk": rng.uniform(*BRAKE_JERK)}


def _brake_accel(t: np.ndarray, seed: int) -> np.ndarray:
    """a_ref of the hard brake: 0, a ramp down to -D at jerk J, -D for H s, a ramp back to 0, 0."""
    b = brake_parameters(seed)
    ramp = b["decel"] / b["jerk"]
    t1 = b["t_b"] + ramp + b["hold"]
    down = np.clip((t - b["t_b"]) / ramp, 0.0, 1.0)
    up = np.clip((t - t1) / ramp, 0.0, 1.0)
    return -b["decel"] * (down - up)


@dataclass(frozen=True)
class LeaderDrive:
    """Car 0's engine input ``d`` (K,), the speed ``v0`` the platoon starts at, and a_ref (K + 1,)."""

    d: np.ndarray
    v0: float
    a_ref: np.ndarray


def leader_drive(profile: str, platoon: Platoon, n_steps: int, seed: int, amplitude: float = 0.0,
                 period: float = 20.0) -> LeaderDrive:
    """d of the profile (see the module docstring) for K = ``n_steps`` samples of ``platoon``'s dt.

    ``sine`` keeps the platoon's own start (v0 = its s0[0, 1]); the others start at their own speed
    (:func:`platoon_at_speed` builds that platoon).
    """
    check_leader_profile(profile, amplitude=amplitude)
    t = np.arange(int(n_steps) + 1) * platoon.dt
    if profile == "sine":
        a = float(amplitude) * np.sin(2 * np.pi * t / period)
        return LeaderDrive(a[:-1].copy(), float(platoon.s0[0, 1]), np.full(t.shape, np.nan))
    a_ref = _brake_accel(t, seed) if profile == "hard_brake" else cycle_speed(profile, t, 1)
    v0 = initial_speed(profile)
    phi, gain = platoon.Ad[0, 2, 2], platoon.Bd[0, 2, 3]
    d = (a_ref[1:] - phi * a_ref[:-1]) / gain
    return LeaderDrive(d, v0, a_ref)


def platoon_at_speed(platoon: Platoon, v0: float) -> Platoon:
    """The same platoon started at speed v0 at the controller's equilibrium: a = u = 0, every gap r + h_ref v0
    (car 0 where it was).  v0 = 0: a standstill, the cars r apart."""
    if not (np.isfinite(v0) and v0 >= 0):
        raise ParameterError(f"the platoon's initial speed must be a finite number >= 0 m/s; got {v0!r}")
    s0 = np.zeros_like(platoon.s0)
    spacing = platoon.L + platoon.r + platoon.h_ref * float(v0)
    s0[:, 0] = platoon.s0[0, 0] - spacing * np.arange(platoon.n)
    s0[:, 1] = float(v0)
    return dataclasses.replace(platoon, s0=s0)


def initial_speed(profile: str) -> float | None:
    """The speed [m/s] a profile starts the platoon at (None: ``sine`` keeps the platoon's own start)."""
    check_leader_profile(profile)
    if profile == "sine":
        return None
    if profile == "hard_brake":
        return CRUISE_SPEED
    return float(cycle_speed(profile, np.zeros(1))[0])
