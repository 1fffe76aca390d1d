"""Healthy error bounds of `prop:err_bounds` and the constants of `thm:threshold`, in their correct forms.

Symbols (paper -> code): A11, A12, A21, A22, A22^s (``A22s``), A22^{-s} = A22 - A22^s, E1, E2, F2,
D, rho, A_nu, eta_bar, zeta1_bar (bar zeta_{i,1}), Delta_bar; e1 = x1_hat - x1, e2 = x2_hat - x2.

Derivation (healthy, Delta = Delta_y1 = 0, eq. (SMO_err_dyn))::

    de1/dt = A11 e1 - E1 eta + A12 D zeta_1
    de2/dt = A21 e1 + A22^s e2 - E2 eta + A22^{-s} D zeta_1 + nu,     nu = -rho sgn(e_y)

* e1 (erratum ``prop:err_bounds/e1_bound``).  By variation of constants,
  e1(t) = e^{A11 t} e1(0) + int_0^t e^{A11 (t-s)} (A12 D zeta_1 - E1 eta)(s) ds, so elementwise
  |e1(t)| <= |e^{A11 t}| |e1(0)| + int_0^t |e^{A11 s}| ds (|A12 D| zeta1_bar + |E1| eta_bar).
  The printed ``e^{A11 t} e1(0) -/+ A11^{-1} (I - e^{A11 t}) (...)`` uses e^{A11 s} instead of
  |e^{A11 s}| (an elementwise bound only when e^{A11 s} >= 0, i.e. A11 Metzler) and inverts A11,
  which is singular for the chosen design (integrators p_prev, p, v).  The bound grows with t when
  A11 has eigenvalues on the imaginary axis, so it is evaluated on a finite horizon (default
  ``params.t_end``).
* e2 while sliding: e_y = 0 gives e2 = D zeta_1, so e2_bar0 = zeta1_bar on the y1 channels, 0 on z.
* |de2/dt| while sliding: rho - w <= |de2/dt| <= rho + w with
  w = |A21| e1_tilde + |A22^s| e2_bar0 + |A22^{-s} D| zeta1_bar + |E2| eta_bar.
  The printed lower bound adds +|A21| e1_lower (erratum ``prop:err_bounds/e2dot_lower``); a lower
  bound must subtract the disturbance.
* the rho condition (reachability of e_y = 0, from d(e_y^T e_y)/dt with
  de_y/dt = A21 e1 + A22^s e_y + A22 D zeta_1 - E2 eta - F2 Delta + nu - D dzeta_1/dt):
  rho > |A21| e1_tilde + |A22 D| zeta1_bar + |E2| eta_bar (+ |F2| Delta_bar with attacks).
  The printed |A22| zeta1_bar needs the D (erratum ``prop:err_bounds/dims``); like the paper we take
  dzeta_1/dt = 0 (erratum ``prop:err_bounds/zeta_dot``: the derivative of the noise enters de_y/dt).
* t_bar = 2 e2_bar0 / e2dot_bar (`thm:threshold`, as printed: the SHORTEST time e2 needs to cross
  its band); ``t_bar_max`` = 2 e2_bar0 / e2dot_under is the longest (erratum ``thm:threshold/t_bar``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import quad_vec

from platoon_smo.common.errors import ParameterError
from platoon_smo.common.numbers import rnd
from platoon_smo.common.portable import expm, mm, mv
from platoon_smo.designer.numeric import NumericDesign

__all__ = ["ThresholdConstants", "threshold_constants", "abs_expm_integral", "e1_bound",
           "rho_condition", "max_valid_horizon", "ERRATA_IDS", "QUAD_EPSABS"]

#: absolute tolerance of the adaptive quadrature of |e^{A11 s}| (non-Metzler A11 only); the
#: quadrature's error estimate is added to the result so the bound stays an upper bound.
QUAD_EPSABS = 1e-10

#: grid points on [0, horizon] for sup_t |e^{A11 t}| |e1(0)|
_SUP_GRID = 2001

#: the printed forms this module replaces (ids of reports/claims.json "errata")
ERRATA_IDS = ("prop:err_bounds/e1_bound", "prop:err_bounds/e2dot_lower", "prop:err_bounds/dims",
              "prop:err_bounds/zeta_dot")


@dataclass(frozen=True)
class ThresholdConstants:
    """Constants of `prop:err_bounds` / `thm:threshold` for one numeric design (channels in y order)."""

    rho: np.ndarray  #: (p,) sliding gain used (from NumericDesign)
    A_nu: np.ndarray  #: (p,) diagonal of A_nu (< 0)
    e2_bar0: np.ndarray  #: (p,) healthy bound on |e2| (zeta1_bar on y1 channels, 0 on z)
    e2dot_bar: np.ndarray  #: (p,) upper bound on |de2/dt| while sliding, healthy
    e2dot_under: np.ndarray  #: (p,) lower bound on |de2/dt| while sliding, healthy (must be > 0)
    t_bar: np.ndarray  #: (p,) 2 e2_bar0 / e2dot_bar (thm:threshold)
    e1_tilde: np.ndarray  #: (n-p,) bound on |e1| used, valid on [0, horizon]
    horizon: float  #: s
    rho_condition: dict  #: {"holds", "margin", "attack_included": True, "rhs"} printed condition incl. |F2| Delta_bar
    errata: tuple[str, ...]  #: erratum ids of the printed forms corrected here
    # -- additive fields (not in the agreed interface, safe to ignore) ------------------------------
    rho_condition_healthy: dict = field(default_factory=dict)  #: same without |F2| Delta_bar
    w: np.ndarray = field(default_factory=lambda: np.zeros(0))  #: (p,) disturbance bound on de2/dt
    sliding_guaranteed: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))  #: e2dot_under > 0
    metzler: bool = False  #: A11 Metzler (e^{A11 s} >= 0, integral exact by Van Loan)
    #: (p,) 2 e2_bar0 / e2dot_under: the LONGEST one-sided period of nu compatible with the bounds
    #: (erratum ``thm:threshold/t_bar``; inf where e2dot_under <= 0 and e2_bar0 > 0)
    t_bar_max: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def valid(self) -> bool:
        """True when every channel has e2dot_under > 0 and the healthy rho condition holds."""
        return bool(np.all(self.sliding_guaranteed)) and bool(self.rho_condition_healthy.get("holds"))


def _is_metzler(A: np.ndarray) -> bool:
    off = A - np.diag(np.diag(A))
    return bool(np.all(off >= 0))


def abs_expm_integral(A: np.ndarray, t: float) -> np.ndarray:
    """int_0^t |e^{A s}| ds (elementwise absolute value).

    Exact (Van Loan: expm([[A, I], [0, 0]] t) has int_0^t e^{A s} ds in its upper right block)
    when A is Metzler, because then e^{A s} >= 0; the exponential is platoon_smo.common.portable's, so the
    result is the same on every CPU.  Otherwise adaptive quadrature with absolute tolerance
    :data:`QUAD_EPSABS`, its error estimate added (an upper bound; scipy's quad_vec, whose last bits may move
    with the CPU).

    Examples
    --------
    >>> round(float(abs_expm_integral(np.array([[-1.0]]), 1.0)[0, 0]), 15)   # 1 - e^-1
    0.632120558828558
    """
    A = np.asarray(A, dtype=float)
    m = A.shape[0]
    if m == 0:
        return np.zeros((0, 0))
    if t < 0 or not np.isfinite(t):
        raise ParameterError(f"horizon must be finite and >= 0; got {t!r}")
    if _is_metzler(A):
        M = np.zeros((2 * m, 2 * m))
        M[:m, :m] = A
        M[:m, m:] = np.eye(m)
        return expm(M * t)[:m, m:]
    val, err = quad_vec(lambda s: np.abs(expm(A * s)), 0.0, t, epsabs=QUAD_EPSABS, epsrel=0.0, limit=2000)
    return val + err


def e1_bound(nd: NumericDesign, horizon: float, e1_0: np.ndarray | None = None) -> np.ndarray:
    """e1_tilde >= |e1(t)| for all t in [0, horizon], healthy (erratum ``prop:err_bounds/e1_bound``).

    e1_tilde = sup_t |e^{A11 t}| |e1(0)| + int_0^horizon |e^{A11 s}| ds (|A12 D| zeta1_bar + |E1| eta_bar).
    The sup over t is taken on a grid of 2001 points (exact for e1(0) = 0, the default).
    """
    n1 = nd.A11.shape[0]
    e1_0 = np.zeros(n1) if e1_0 is None else np.asarray(e1_0, dtype=float).reshape(-1)
    if e1_0.shape != (n1,):
        raise ParameterError(f"e1_0 must have shape ({n1},); got {e1_0.shape}")
    if not np.all(np.isfinite(e1_0)):
        raise ParameterError(f"e1_0 must be finite; got {e1_0.tolist()}")
    drive = mv(np.abs(mm(nd.A12, nd.D)), nd.zeta1_bar) + mv(np.abs(nd.E1), nd.eta_bar)
    forced = mv(abs_expm_integral(nd.A11, horizon), drive)
    if np.any(e1_0):
        ts = np.linspace(0.0, horizon, _SUP_GRID)
        free = np.max([mv(np.abs(expm(nd.A11 * t)), np.abs(e1_0)) for t in ts], axis=0)
    else:
        free = np.zeros(n1)
    return free + forced


def rho_condition(nd: NumericDesign, e1_tilde: np.ndarray, attack: bool) -> dict:
    """The condition on rho of `prop:err_bounds` in its corrected form, per channel.

    rho > |A21| e1_tilde + |A22 D| zeta1_bar + |E2| eta_bar (+ |F2| Delta_bar when ``attack``).
    ``margin`` = rho - rhs (positive where it holds).
    """
    rhs = mv(np.abs(nd.A21), e1_tilde) + mv(np.abs(mm(nd.A22, nd.D)), nd.zeta1_bar) + mv(np.abs(nd.E2), nd.eta_bar)
    if attack:
        rhs = rhs + mv(np.abs(nd.F2), nd.Delta_bar)
    margin = nd.rho - rhs
    return {"holds": bool(np.all(margin > 0)), "margin": [rnd(m) for m in margin],
            "rhs": [rnd(r) for r in rhs], "attack_included": bool(attack)}


def threshold_constants(nd: NumericDesign, horizon: float | None = None,
                        e1_0: np.ndarray | None = None) -> ThresholdConstants:
    """The constants of `thm:threshold` from the corrected healthy bounds of `prop:err_bounds`.

    Parameters
    ----------
    nd : NumericDesign
    horizon : float, optional
        Length [s] of the interval on which the e1 bound must hold; default ``nd.params.t_end``.
    e1_0 : (n-p,) array, optional
        Initial observer error e1(0); default 0 (observer started at the true x1).

    Returns
    -------
    ThresholdConstants
        e2dot_under can be <= 0 (sliding not guaranteed on that channel over the horizon); see
        ``sliding_guaranteed`` and :func:`max_valid_horizon`.  Nothing is clipped.

    Raises
    ------
    ParameterError
        If ``horizon`` is not finite and > 0 or ``e1_0`` has the wrong shape.
    """
    horizon = float(nd.params.t_end if horizon is None else horizon)
    if not (np.isfinite(horizon) and horizon > 0):
        raise ParameterError(f"horizon must be finite and > 0 s; got {horizon!r}")
    p, h = nd.p, nd.h
    e1_tilde = e1_bound(nd, horizon, e1_0)
    e2_bar0 = mv(nd.D, nd.zeta1_bar)  # zeta1_bar on y1 channels, 0 on z
    A22ms = nd.A22 - nd.A22s
    w = (mv(np.abs(nd.A21), e1_tilde) + mv(np.abs(nd.A22s), e2_bar0) + mv(np.abs(mm(A22ms, nd.D)), nd.zeta1_bar)
         + mv(np.abs(nd.E2), nd.eta_bar))
    e2dot_bar = nd.rho + w
    e2dot_under = nd.rho - w  # erratum prop:err_bounds/e2dot_lower: printed +|A21| e1_lower
    t_bar = 2 * e2_bar0 / e2dot_bar
    with np.errstate(divide="ignore"):
        t_bar_max = np.where(e2_bar0 == 0, 0.0,
                             np.where(e2dot_under > 0, 2 * e2_bar0 / np.where(e2dot_under > 0, e2dot_under, 1.0),
                                      np.inf))
    a_nu = np.diag(nd.A_nu).copy()
    if np.any(a_nu >= 0):
        raise ParameterError(f"A_nu must be negative definite (eq. (EOI)); got diagonal {a_nu.tolist()}")
    if e2_bar0.shape != (p,) or p - h != nd.zeta1_bar.size:  # pragma: no cover - NumericDesign guarantees it
        raise ParameterError("inconsistent design dimensions")
    return ThresholdConstants(
        rho=nd.rho.copy(), A_nu=a_nu, e2_bar0=e2_bar0, e2dot_bar=e2dot_bar, e2dot_under=e2dot_under,
        t_bar=t_bar, e1_tilde=e1_tilde, horizon=horizon,
        rho_condition=rho_condition(nd, e1_tilde, attack=True), errata=ERRATA_IDS,
        rho_condition_healthy=rho_condition(nd, e1_tilde, attack=False), w=w,
        sliding_guaranteed=e2dot_under > 0, metzler=_is_metzler(nd.A11), t_bar_max=t_bar_max)


def max_valid_horizon(nd: NumericDesign, e1_0: np.ndarray | None = None, t_max: float = 1e4,
                      rtol: float = 1e-9) -> float:
    """Largest horizon [s] on which the healthy bounds are valid (every e2dot_under > 0 and the
    healthy rho condition holds), by bisection; ``inf`` if still valid at ``t_max``, 0 if never."""
    def ok(t):
        return threshold_constants(nd, t, e1_0).valid
    if ok(t_max):
        return float("inf")
    lo, hi = 0.0, t_max
    if not ok(1e-9):
        return 0.0
    while hi - lo > rtol * max(1.0, hi):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo
