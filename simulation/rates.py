"""Sensor rates and V2V packet loss of the closed loops, in Hz, and the integer holds they are at a sample time.

A real car does not measure every sample of the observer: its radar gives gap and rel_speed at 10-25 Hz,
the CAN bus v and a at 50-100 Hz, and the V2V link the predecessor's u_{i-1} at 10 Hz with 10-30 % of the
messages lost.  Each value is held between updates (sample-and-hold), which is what the loops feed at their
dt (:class:`platoon_smo.simulation.loop.LoopInputs` ``n_hold_y``, ``n_hold_u``, ``loss``, ``lost``;
sim_driver.c and fault_driver.c's sim_measure / fd_measure).  A rate of 0 means every sample (the loop
without rates, bit for bit); any other rate must be an integer number of samples: 1 / (rate dt) in 1, 2, ...
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from platoon_smo.common.errors import ParameterError

__all__ = ["SensorRates", "hold_samples", "v2v_inputs", "RATE_RANGES", "LOST_MODES", "MAX_LOSS"]

#: what the observer gets while a V2V message is lost (:data:`platoon_smo.simulation.loop.LOST_MODES`)
LOST_MODES = ("hold", "nan")
#: the typical range of each rate [Hz] (documentation and the CLI's help; any rate >= MIN_HZ is taken)
RATE_RANGES = {"radar_hz": (10.0, 25.0), "can_hz": (50.0, 100.0), "v2v_hz": (10.0, 10.0)}
#: the slowest rate taken [Hz]: below it the Ploeg controller (time gap 0.5 s) is not closed
MIN_HZ = 1.0
#: the largest loss probability taken (a link losing every message is no link)
MAX_LOSS = 0.99


def hold_samples(where: str, hz: float, dt: float) -> int:
    """Samples one value of a ``hz`` sensor is held at sample time ``dt``: 1 / (hz dt), an integer >= 1; 0 Hz: 1.

    Raises
    ------
    ParameterError
        Naming ``where`` and the value: not a number, below MIN_HZ, faster than 1 / dt, or not an integer
        number of samples.
    """
    if isinstance(hz, bool) or not isinstance(hz, (int, float)) or not math.isfinite(hz):
        raise ParameterError(f"{where} must be a rate in Hz (a finite number; 0: every sample); got {hz!r}")
    if hz == 0:
        return 1
    if hz < MIN_HZ:
        raise ParameterError(f"{where} must be 0 (every sample) or at least {MIN_HZ:g} Hz; got {hz!r}")
    n = 1.0 / (hz * dt)
    if n < 1 - 1e-9:
        raise ParameterError(f"{where} = {hz:g} Hz is faster than the loop's sample rate 1/dt = {1 / dt:g} Hz "
                             f"(dt = {dt:g} s): a sensor cannot refresh more often than the loop samples it")
    if abs(n - round(n)) > 1e-6 * n:
        raise ParameterError(f"{where} = {hz:g} Hz is not an integer number of samples of dt = {dt:g} s "
                             f"(1 / (rate dt) = {n:.6g}); a held value lasts whole samples: take a rate "
                             f"1 / (n dt), e.g. {1 / (math.floor(n) * dt):g} or {1 / (math.ceil(n) * dt):g} Hz")
    return int(round(n))


@dataclass(frozen=True)
class SensorRates:
    """The rates of one run [Hz] (0: every sample), the V2V loss probability and what a lost message gives
    the observer (:data:`LOST_MODES`).  The defaults are the loop without rates."""

    radar_hz: float = 0.0  #: gap and rel_speed
    can_hz: float = 0.0  #: v and a
    v2v_hz: float = 0.0  #: u_{i-1}
    v2v_loss: float = 0.0
    v2v_lost: str = "hold"

    def check(self) -> SensorRates:
        """Raise ParameterError naming the first bad field (the rates: :func:`hold_samples`)."""
        x = self.v2v_loss
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not 0.0 <= x <= MAX_LOSS:
            raise ParameterError(f"v2v_loss is the probability that a V2V message is lost and must be in "
                                 f"[0, {MAX_LOSS:g}] (0.1-0.3 is typical); got {x!r}")
        if self.v2v_lost not in LOST_MODES:
            raise ParameterError(f"v2v_lost must be one of {list(LOST_MODES)} (a lost message reaches the "
                                 f"observer as the last one held, or as NaN); got {self.v2v_lost!r}")
        return self

    def holds(self, dt: float) -> dict:
        """The LoopInputs fields of these rates at ``dt``: n_hold_y (4,), n_hold_u, loss, lost."""
        self.check()
        radar, can = hold_samples("radar_hz", self.radar_hz, dt), hold_samples("can_hz", self.can_hz, dt)
        return {"n_hold_y": (radar, radar, can, can), "n_hold_u": hold_samples("v2v_hz", self.v2v_hz, dt),
                "loss": float(self.v2v_loss), "lost": self.v2v_lost}

    @property
    def default(self) -> bool:
        """Every sample, nothing lost, lost messages held: the loop without rates."""
        return self == SensorRates()


def v2v_inputs(u, loss: float, rng, period: int):
    """A recorded u_a (n, 2) as a receiver of 10 Hz-style V2V messages would pass it: u_{i-1} sent every ``period``
    samples, each message but the first lost with probability ``loss`` (draws from ``rng``, one per message).

    Returns (hold, nan, got): u_a with a lost message's samples holding the last one received, the same with them
    NaN, and the sample indices of the messages received."""
    import numpy as np

    k_msg = np.arange(0, len(u), period)
    got = k_msg[(rng.random(k_msg.size) >= loss) | (k_msg == 0)]
    src = got[np.searchsorted(got, np.arange(len(u)), side="right") - 1]
    hold, nan = u.copy(), u.copy()
    hold[:, 0] = u[src, 0]
    nan[:, 0] = np.nan
    nan[got, 0] = u[got, 0]
    return hold, nan, got
