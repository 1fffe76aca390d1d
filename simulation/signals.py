"""Attack signal shapes of Sec. VI (steps, a filtered ramp, a sinusoid) with their exact derivatives."""

from __future__ import annotations

import numpy as np

from platoon_smo.common.errors import SignalError

__all__ = ["step", "filtered_ramp", "sinusoid"]


def _check(name: str, value: float, positive: bool = False) -> float:
    v = float(value)
    if not np.isfinite(v) or (positive and not v > 0):
        raise SignalError(f"{name} must be a finite number{' > 0' if positive else ''}; got {value!r}")
    return v


def step(t: np.ndarray, t_on: float, amplitude: float) -> np.ndarray:
    """amplitude for t >= t_on, else 0."""
    t_on, amplitude = _check("t_on", t_on), _check("amplitude", amplitude)
    return np.where(t >= t_on, amplitude, 0.0)


def filtered_ramp(t: np.ndarray, t_on: float, slope: float, T: float) -> tuple[np.ndarray, ...]:
    """A ramp of the given slope from t_on through the filter 1/(T s + 1)^2, and its derivatives.

    With s = t - t_on >= 0:  y = slope (s - 2T + (s + 2T) e^{-s/T}),
    y' = slope (1 - (1 + s/T) e^{-s/T}),  y'' = slope (s / T^2) e^{-s/T},  y = y' = y'' = 0 before t_on,
    and its integral Y = slope (s^2/2 - 2 T s + 3 T^2 - (T s + 3 T^2) e^{-s/T}) (Y(0) = 0; used for
    Delta gap = int Delta y1, `thm:undetectable` with erratum ``thm:undetectable/delta2_sign``).

    Returns
    -------
    (Y, y, y', y'') : four (K,) arrays
    """
    t_on, slope, T = _check("t_on", t_on), _check("slope", slope), _check("T", T, positive=True)
    s = np.maximum(t - t_on, 0.0)
    on = t >= t_on
    ex = np.exp(-s / T)
    y = slope * (s - 2 * T + (s + 2 * T) * ex)
    yd = slope * (1 - (1 + s / T) * ex)
    ydd = slope * (s / T**2) * ex
    Y = slope * (s**2 / 2 - 2 * T * s + 3 * T**2 - (T * s + 3 * T**2) * ex)
    return tuple(np.where(on, a, 0.0) for a in (Y, y, yd, ydd))


def sinusoid(t: np.ndarray, t_on: float, amplitude: float, omega: float) -> np.ndarray:
    """amplitude sin(omega (t - t_on)) for t >= t_on, else 0 (continuous at t_on)."""
    t_on, amplitude = _check("t_on", t_on), _check("amplitude", amplitude)
    omega = _check("omega", omega, positive=True)
    return np.where(t >= t_on, amplitude * np.sin(omega * (t - t_on)), 0.0)
