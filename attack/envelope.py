"""The healthy steady envelope of the detection threshold of `thm:threshold`, fixed for the programs.

Symbols: rho (sliding gain), A_nu (EOI gain, < 0), e2dot_bar / e2dot_under (upper / lower bounds on
|de2/dt| while sliding, `prop:err_bounds` in the corrected form of :mod:`platoon_smo.proofs.bounds`), t_bar =
2 e2_bar0 / e2dot_bar, w = (e2dot_bar - e2dot_under) / 2 = rho-independent disturbance bound.

Derivation
----------
`thm:threshold` follows the EOI through one period of nu = -rho (length t_-) followed by one of
nu = +rho (length t_+ = (e2dot_bar / e2dot_under) t_-; finding 6: the printed nu_bar_fil0 is the
response to the negative period first).  With a = -A_nu > 0, beta = e^{-a (t_- + t_+)} and
gamma = e^{-a t_+}, the recursion nu0_{k} = beta nu0_{k-1} + (1 - 2 gamma + beta) rho has the fixed point::

    nu0*(t_-) = rho (1 - 2 gamma + beta) / (1 - beta)

which increases with t_- (checked in the tests) from its limit at fast switching (t_- -> 0)::

    nu0*(0+) = rho (t_+ - t_-) / (t_+ + t_-) = rho (e2dot_bar - e2dot_under) / (e2dot_bar + e2dot_under) = w

(the equivalent injection's average cannot exceed the disturbance bound).  The initial positive
excursion of length t_bar adds ``e^{A_nu t_bar} nu0 + (1 - e^{A_nu t_bar}) rho`` (eq. (threshold)).
Where e2dot_under <= 0 (sliding not guaranteed by the bounds, e.g. the z_gap channel, whose e1 bound
grows with the horizon) the threshold can only be rho.  The envelope used by the programs is

    nu_bar_inf = e^{A_nu t_bar} min(w, rho) + (1 - e^{A_nu t_bar}) rho

the smallest value the threshold takes in healthy sliding (the infimum over t_-): an attack kept
below it is below the threshold of eq. (threshold) whatever the switching times.  We apply t_bar once;
if the recursion fed the thresholded value back (as eq. (threshold) can be read), channels with
t_bar > 0 would tend to rho at fast switching, i.e. a larger threshold, so ours stays conservative.
"""

from __future__ import annotations

import numpy as np

from platoon_smo.common.numbers import rnd
from platoon_smo.common.portable import exp

__all__ = ["threshold_envelope", "fixed_point", "envelope_json"]


def fixed_point(rho: float, a_nu: float, t_minus: float, ratio: float) -> float:
    """nu0* of the recursion of `thm:threshold` for switching periods t_- and t_+ = ratio t_-.

    Parameters
    ----------
    rho : sliding gain of the channel (> 0)
    a_nu : diagonal entry of A_nu (< 0)
    t_minus : length [s] of a negative period (> 0)
    ratio : t_+ / t_- = e2dot_bar / e2dot_under (>= 1)
    """
    tp = ratio * t_minus
    beta = float(exp(a_nu * (t_minus + tp)))
    gamma = float(exp(a_nu * tp))
    return float(rho * (1 - 2 * gamma + beta) / (1 - beta))


def threshold_envelope(tc) -> np.ndarray:
    """nu_bar_inf per channel (y order) from :class:`platoon_smo.proofs.bounds.ThresholdConstants` ``tc``."""
    rho = np.asarray(tc.rho, float)
    a = np.asarray(tc.A_nu, float)
    w = (np.asarray(tc.e2dot_bar, float) - np.asarray(tc.e2dot_under, float)) / 2.0
    nu0 = np.where(np.asarray(tc.e2dot_under) > 0, np.minimum(w, rho), rho)
    al = exp(a * np.asarray(tc.t_bar, float))  # mpmath's, rounded once: numpy's exp depends on the CPU
    return al * nu0 + (1 - al) * rho


def envelope_json(tc) -> dict:
    """The envelope with the constants it came from (rounded to 12 significant digits)."""
    r = lambda v: [rnd(x) for x in np.asarray(v, float)]  # noqa: E731
    return {"threshold": r(threshold_envelope(tc)), "rho": r(tc.rho), "A_nu": r(tc.A_nu),
            "e2dot_bar": r(tc.e2dot_bar), "e2dot_under": r(tc.e2dot_under), "t_bar": r(tc.t_bar),
            "bounds_horizon": rnd(tc.horizon),
            "formula": "e^{A_nu t_bar} min(w, rho) + (1 - e^{A_nu t_bar}) rho, w = (e2dot_bar - e2dot_under)/2; "
                       "rho where e2dot_under <= 0",
            "errata": list(tc.errata)}
