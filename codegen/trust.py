"""The trust-point policy of the deployed detector and its proven constants (option (a), the paper's T).

Symbols (paper -> code): A11, A12, A21, A22, A22^s (``A22s``), E1, E2, D, rho, A_nu as in eq.
(SMO_system), (SMO), (EOI); e1 = x1_hat - x1, e2 = x2_hat - x2, e_y = e2 - D zeta_1 (healthy);
zeta~ the noise of y~ (bound ``zeta_bar``), eta~ the model uncertainty (bound ``eta_tilde_bar``);
C~, c~ the output map of eq. (car_model), S = T^-1 restricted to x~ (x~ = S x_T).

Why a policy is needed.  The SMO corrects x2 only; x1 follows de1/dt = A11 e1 + A12 D zeta_1 - E1 eta
whatever e_y does (the -A12 e_y injection of eq. (SMO) cancels A12 (e2 - D zeta_1) exactly).  An
error in a mode of A11 that is not asymptotically stable and that A21 sees (a *trust mode*; for the
chosen design the gap p_{i-1} - p_i and v_i) never decays, and the EOI reads -A21 e1 as a constant
attack (`lem:attack_est`).  `prop:err_bounds` and `thm:threshold` assume e1(0) = 0, which no
deployment has.  This module makes the initial error explicit instead:

* **trust point** (start, restart, checkpoint restore, long gap, numeric fault): the observer is
  re-initialised from one measurement (x~ = C~^+ (y~ - c~), z = y2, so e_y = 0), then the weighted
  residual r = y~ - y~_hat of ``n_window`` samples is averaged and the trust modes are corrected,
  x1_hat += K_corr r_bar with K_corr = V (W M V)^+ W (V: basis of the trust modes, M = C~ S_1 the map of
  x1 into y~, W = diag(1 / zeta_bar)).  Alarms are held through the window and ``n_hold`` more samples;
  then the thresholds restart at +-rho (their value at init), which `thm:threshold` needs as its only
  initial condition (|nu_fil| <= rho always holds).
* **short gap** (<= ``n_short`` unusable samples, from a bound): the observer coasts (model prediction,
  inputs held, nu = 0), holds alarms for the proven reaching time ``n_reach`` and then runs the same
  window correction (no re-initialisation); a longer gap is a trust point.
* **thresholds**: the constants of `thm:threshold` are computed from the error box that this policy
  guarantees after a trust point (not from e1(0) = 0), so that the healthy EOI stays inside them for
  every admissible noise, initial state and leader manoeuvre.

Proof of the error box (all elementwise, exact for the sampled linear error dynamics).  With
Phi = e^{A11 dt}, Psi = int_0^dt e^{A11 s} ds, L_m = sum_{l<m} Phi^l and a window of W samples after the
re-initialisation at sample 0 (its residual is 0 since C~ C~^+ = I), the error right after the correction is

    e1+ = F0 e1(0) + sum_{i=0}^{W} F(i) Psi (G1 zeta(i) + G_eta eta~(i))
          + (1/W) K_corr sum_{j=1}^{W} ((I - N2 D P1) zeta(j) - N2 e_y(j))
    F0 = Phi^{W+1} - (1/W) K_corr M Phi L_W,    F(i) = Phi^{W-i} - (1/W) K_corr M L_{W-i}

(G1 = A12 D P1 - E1_zeta2 P2, G_eta = -E1_eta~, N2 = C~ S_2 the map of x2 into y~, P1 / P2 select the y1 /
y2 entries of y~, |e_y| <= 2 rho dt the one-sample chattering band).  F0 annihilates the trust modes
(K_corr M V = V), so the prior error in them does not matter.  e1(0) is T_1x (C~^+ zeta(0) - B_n xi) after
a re-initialisation (xi = B_n^T x~ the part of the state one sample cannot see, bounded by the physical
ranges; the directions that A21 and y~ never see are dropped exactly as the unobservable subspace U),
or the post-coast box after a short gap.  For tau >= 0 after the correction,

    |A21 e1(tau)| <= sum_src |A21 e^{A11 tau} G_src| b_src
                     + int_0^tau |A21 e^{A11 s} [G1, G_eta]| ds [zeta_bar; eta_bar]

and w = sup_{tau in [t_hold, horizon]} of that (grid of ``GRID`` points, like ``proofs.bounds.e1_bound``;
the forced term is monotone in tau) replaces |A21| e1_tilde in ``proofs.bounds.threshold_constants``.
A channel whose w converges (horizon vs 10 horizon within ``CONVERGED_RTOL``) keeps its guarantee for
all time after a trust point; a channel with rho <= w + |A22 D| zeta1_bar + |E2| eta_bar has no sliding
guarantee and its threshold is +-rho (vacuous).

What the policy cannot distinguish: an attack that is present and constant on a trust mode at a trust
point (for the chosen design a gap or v-sensor bias, or a rel_speed bias integrated into the gap) is
absorbed by the window correction and reads as zero afterwards; a constant attack on a stable mode
(a_{i-1} through u_{i-1}, a_i) is still seen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from platoon_smo.common.errors import ModelError, ParameterError
from platoon_smo.common.portable import DPS, expm, mm, mv, to_float
from platoon_smo.designer.numeric import NumericDesign

__all__ = ["TrustPolicy", "Limits", "trust_policy", "build_policy_functions", "POLICY_FUNCTIONS", "physical_limits",
           "PHYSICAL", "WINDOW_S", "GRID",
           "STABLE_TOL", "CONVERGED_RTOL", "HOLD_TIME_CONSTANTS", "SHORT_GAP_MAX_S",
           "QUAD_ATOL"]

#: physical ranges behind the plausibility limits (our choice; Table 1 has none): |a|, |u| <= 10 m/s^2
#: (about 1 g, beyond any road vehicle), |v| <= 70 m/s (252 km/h), gap <= 250 m (automotive radar range)
PHYSICAL = {"a_max": 10.0, "v_max": 70.0, "gap_max": 250.0}

#: length of the residual-averaging window after a trust point [s]
WINDOW_S = 0.1
#: grid points of the sup over tau (as proofs.bounds._SUP_GRID)
GRID = 2001
#: an eigenvalue of A11 with Re > -STABLE_TOL is not asymptotically stable (a trust mode candidate)
STABLE_TOL = 1e-9
#: relative tolerance of 'a soft resync does not widen w'
CONVERGED_RTOL = 1e-9
#: the hold after the window lasts this many time constants of the slowest stable mode of A11
HOLD_TIME_CONSTANTS = 5.0
#: longest gap searched for the short-gap bound [s]
SHORT_GAP_MAX_S = 1.0
#: the integrand |Om e^{A t} G| of a forced bound counts as decayed (bound converged) below this
QUAD_ATOL = 1e-9


@dataclass(frozen=True)
class Limits:
    """Plausibility limits of the raw inputs (C ``smo_config`` u_lo/u_hi/y_lo/y_hi) and the state ranges."""

    u_lo: np.ndarray  #: (2,) lower limit of u_a = [u_{i-1} received, u_i] [m/s^2]
    u_hi: np.ndarray  #: (2,)
    y_lo: np.ndarray  #: (p,) lower limit of y~ (y~ order)
    y_hi: np.ndarray  #: (p,)
    x_range: np.ndarray  #: (n0,) |x~_k| <= x_range_k (inf for positions)

    def as_dict(self) -> dict:
        """JSON-friendly copy."""
        return {k: getattr(self, k).tolist() for k in ("u_lo", "u_hi", "y_lo", "y_hi", "x_range")}


def physical_limits(nd: NumericDesign, physical: dict | None = None) -> Limits:
    """Default plausibility limits: the physical range widened by the attack bound and the noise bound.

    A bounded attack (`ass:bound`, |Delta| <= Delta_bar) must reach the detector, so every limit is
    the physical range (:data:`PHYSICAL`) plus Delta_bar plus zeta_bar of the channel:
    gap in [-L - Delta_bar - zeta_bar, gap_max + Delta_bar + zeta_bar], |rel_speed| <= 2 v_max + ...,
    |v| <= v_max + ..., |a| <= a_max + ...; |u_{i-1}|, |u_i| <= a_max + Delta_u_bar.  Outputs of other
    models get +-inf (no limit).
    """
    ph = dict(PHYSICAL)
    ph.update(physical or {})
    for k, v in ph.items():
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ParameterError(f"physical range {k} must be a finite number > 0; got {v!r}")
    P = nd.params
    zb = np.asarray(P.zeta_bar, float)
    db = np.asarray(P.Delta_y_bar, float)
    lo, hi = [], []
    for j, name in enumerate(nd.model.outputs):
        m = db[j] + zb[j]
        if name == "gap":
            lo.append(-float(P.L) - m)
            hi.append(ph["gap_max"] + m)
        elif name == "rel_speed":
            lo.append(-2 * ph["v_max"] - m)
            hi.append(2 * ph["v_max"] + m)
        elif name == "v":
            lo.append(-ph["v_max"] - m)
            hi.append(ph["v_max"] + m)
        elif name == "a":
            lo.append(-ph["a_max"] - m)
            hi.append(ph["a_max"] + m)
        else:
            lo.append(-math.inf)
            hi.append(math.inf)
    um = ph["a_max"] + float(P.Delta_u_bar)
    xr = []
    for s in nd.model.states:
        if s.startswith("p"):
            xr.append(math.inf)
        elif s.startswith("v"):
            xr.append(ph["v_max"])
        elif s.startswith("a"):
            xr.append(ph["a_max"])
        else:
            xr.append(math.inf)
    return Limits(np.array([-um, -um]), np.array([um, um]), np.array(lo), np.array(hi), np.array(xr))


@dataclass(frozen=True)
class TrustPolicy:
    """The policy constants of one design at one dt, and the proofs behind them (see the module docstring).

    Sample counts are what the C API uses (``smo_config``); times are in seconds.
    """

    dt: float
    n_window: int  #: residual samples averaged after a trust point (0 when there are no trust modes)
    n_hold: int  #: samples held after the correction
    n_short: int  #: longest gap (unusable samples) bridged by coasting; longer -> trust point
    n_reach: int  #: samples held after a short gap (proven reaching time of the post-coast e_y)
    V: np.ndarray  #: (n1, m) orthonormal basis of the trust modes
    K_corr: np.ndarray  #: (n1, p) x1_hat += K_corr r_bar (r = y~ - y~_hat, y~ order)
    M: np.ndarray  #: (p, n1) map of x1 into y~
    Q1: np.ndarray  #: (n1, r1) orthonormal basis of U^perp in x1 (U: never seen by A21 or y~)
    w_a21: np.ndarray  #: (p,) sup |A21 e1| after the hold (replaces |A21| e1_tilde)
    rhs: np.ndarray  #: (p,) rho-condition right-hand side after the hold
    sliding: np.ndarray  #: (p,) bool, rho > rhs: sliding and a finite threshold on that channel
    all_time: np.ndarray  #: (p,) bool, the channel's bound converges with the horizon
    window_sliding: np.ndarray  #: (p,) bool, rho > rhs also through the window after a re-initialisation
    constants: object  #: proofs.bounds.ThresholdConstants built from w_a21 (for bundle.default_config)
    horizon: float
    report: dict = field(default_factory=dict)  #: numbers for design.json / the README
    #: the proof's linear maps (for independent checks): C_full (n1, m) and b_full (m,) map the sources
    #: after a re-initialisation to e1 right after the correction; labels (m,) name each column
    sources: dict = field(default_factory=dict, repr=False)

    def __repr__(self) -> str:  # short: the matrices are in report
        return (f"TrustPolicy(dt={self.dt!r}, n_window={self.n_window}, n_hold={self.n_hold}, "
                f"n_short={self.n_short}, n_reach={self.n_reach}, trust_modes={self.V.shape[1]}, "
                f"sliding={self.sliding.tolist()}, all_time={self.all_time.tolist()})")

    @property
    def hold_after_trust_point(self) -> float:
        """Proven length [s] of the alarm hold after a trust point: window + hold (+1 sample)."""
        return (1 + self.n_window + self.n_hold) * self.dt

    @property
    def hold_after_short_gap(self) -> float:
        """Proven length [s] of the alarm hold after the end of a short gap: reach + window + hold."""
        return (self.n_reach + self.n_window + self.n_hold) * self.dt


# ----------------------------------------------------------------------------------------------------
# Every constant below is computed so that it is the same on every CPU (platoon_smo.common.portable): the
# subspaces, the correction gain K_corr, T^-1 and the rates of A11 exactly (Rationals at the parameter values,
# rounded to doubles once); the matrix exponentials at high precision, rounded once; the bound arithmetic that
# follows with IEEE operations in a fixed order (mm, mv), no BLAS or LAPACK.
def _model_exact(nd: NumericDesign):
    """C~ and c~ of eq. (car_model) at the parameter values, exact."""
    import sympy as sp

    from platoon_smo.designer.model import parameter_values

    vals = parameter_values(nd.model, nd.params)
    return sp.Matrix(nd.model.C).xreplace(vals), sp.Matrix(nd.model.c).xreplace(vals)


def _model(nd: NumericDesign):
    """C~ and c~ as doubles (each entry rounded once)."""
    C, c = _model_exact(nd)
    return to_float(C), to_float(c).reshape(-1)


def _exact(M):
    """A float matrix of exact origin or a sympy matrix -> a sympy matrix of Rationals (nsimplify per entry)."""
    import sympy as sp

    return sp.Matrix(M).applyfunc(sp.nsimplify)


def _exact_T_inv(nd: NumericDesign):
    """S = T^-1 restricted to x~ (rows of x~), exact at the parameter values."""
    import sympy as sp

    from platoon_smo.designer.model import parameter_values

    T = _exact(sp.Matrix(nd.transformed.T).xreplace(parameter_values(nd.model, nd.params)))
    return T.inv()[: nd.model.n0, :]


def _orthonormal(B):
    """Orthonormal columns (Gram-Schmidt, exact) spanning the columns of the exact matrix B; a canonical basis
    when B is (the rref nullspace basis is), so the bounds below, taken in these coordinates, are too."""
    import sympy as sp

    if B.cols == 0:
        return sp.zeros(B.rows, 0)
    cols = sp.GramSchmidt([B[:, k] for k in range(B.cols)], orthonormal=True)
    return sp.Matrix.hstack(*cols)


def _vanloan(A: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """(e^{A t}, int_0^t e^{A s} ds)."""
    m = A.shape[0]
    Mx = np.zeros((2 * m, 2 * m))
    Mx[:m, :m] = A
    Mx[:m, m:] = np.eye(m)
    E = expm(Mx * t)
    return E[:m, :m], E[:m, m:]


#: powers of e^{A D} per block of the Riemann sums, and the re-anchoring period (cells) of their products
_BLOCK, _ANCHOR = 250, 5000


def _abs_int(Om: np.ndarray, A: np.ndarray, G: np.ndarray, t: float, cells: int | None = None) -> np.ndarray:
    """An upper bound of int_0^t |Om e^{A s} G| ds (elementwise): the upper Riemann sum on ``cells`` cells.

    On a cell [s_k, s_k + D], |Om e^{A s} G| <= |Om e^{A s_k}| |e^{A (s - s_k)}| |G| <= |Om e^{A s_k}| e^{|A| D} |G|
    (|e^{A sigma}| <= e^{|A| sigma} entrywise, nondecreasing in sigma), so the sum is an upper bound that
    converges as D -> 0 (overestimate about |A| D; default D <= 1 ms or t / 20000).
    """
    rows, cols = Om.shape[0], G.shape[1]
    if t <= 0:
        return np.zeros((rows, cols))
    n = cells or int(min(max(200, math.ceil(t / 1e-3)), 20000))
    D = t / n
    ED = expm(A * D)
    Mc = expm(np.abs(A) * D)
    # |Om e^{A k D}| summed over k < n, by blocks of _BLOCK powers of e^{A D}
    pw = [np.eye(A.shape[0])]
    for _ in range(_BLOCK - 1):
        pw.append(mm(pw[-1], ED))
    pw = np.array(pw)
    jump = mm(pw[-1], ED)
    acc = np.zeros((rows, A.shape[0]))
    R = Om.copy()
    for k0 in range(0, n, _BLOCK):
        if k0 and k0 % _ANCHOR == 0:
            R = mm(Om, expm(A * (k0 * D)))  # re-anchor: no round-off accumulation over long horizons
        nb = min(_BLOCK, n - k0)
        acc += np.abs(mm(R, pw[:nb])).sum(axis=0)
        R = mm(R, jump)
    return mm(mm(D * acc, Mc), np.abs(G))


def _expm_grid(A: np.ndarray, t0: float, t1: float, m: int) -> np.ndarray:
    """e^{A t} for m points t of linspace(t0, t1, m), by repeated multiplication re-anchored every 200."""
    ts = np.linspace(t0, t1, m)
    out = np.empty((m,) + A.shape)
    step = expm(A * (ts[1] - ts[0])) if m > 1 else np.eye(A.shape[0])
    for k, t in enumerate(ts):
        out[k] = expm(A * t) if k % 200 == 0 else mm(out[k - 1], step)
    return out


def _decays(Om: np.ndarray, A: np.ndarray, G: np.ndarray, t: float) -> bool:
    """|Om e^{A t} G| <= QUAD_ATOL: the integrand of the forced bound has decayed by t (it converges)."""
    return bool(np.all(np.abs(mm(mm(Om, expm(A * t)), G)) <= QUAD_ATOL))


@dataclass(frozen=True)
class _Subspaces:
    """The exact linear algebra of the policy (sympy, Rationals at the parameter values) and its doubles."""

    S: np.ndarray  #: (n0, n) T^-1 restricted to x~ (x~ = S x_T)
    U1: np.ndarray  #: (n1, u) orthonormal basis of U (x1 directions never seen by e2, A21 or y~)
    Q1: np.ndarray  #: (n1, r1) orthonormal basis of U^perp in x1 (Gram-Schmidt of the rref basis)
    V: np.ndarray  #: (n1, m) orthonormal basis of the trust modes
    K_corr: np.ndarray  #: (n1, p) V (W M V)^+ W, exact then rounded
    M: np.ndarray  #: (p, n1) C~ S_1
    N2: np.ndarray  #: (p, p) C~ S_2
    Cp: np.ndarray  #: (p, n0) C~^+
    null_C: np.ndarray  #: (n0, k) orthonormal basis of null(C~) (B_n), only the directions seen later
    sigma: float  #: slowest decay rate of the stable modes of A11 (inf: none)


def _cu_subspace(A11):
    """Exact basis of the generalised eigenspace of A11 for its eigenvalues with Re > -STABLE_TOL, and the
    slowest decay rate of the others (a double from DPS-digit roots).

    The characteristic polynomial is factored over Q; the subspace is the kernel of the product of the
    factors (to their multiplicity) whose roots are all not asymptotically stable, evaluated at A11.

    Raises
    ------
    ModelError
        If an irreducible factor has roots on both sides of Re = -STABLE_TOL (no rational basis exists).
    """
    import sympy as sp

    n1 = A11.rows
    _, factors = A11.charpoly().factor_list()
    keep = sp.eye(n1)
    sigma = math.inf
    for poly, k in factors:
        f = poly.as_expr()
        re = [sp.re(r) for r in poly.nroots(n=DPS, maxsteps=500)]
        cu = [x > -STABLE_TOL for x in re]
        if all(cu):
            fA = sp.zeros(n1, n1)
            for i, a in enumerate(reversed(poly.all_coeffs())):
                fA += a * A11 ** i
            keep = keep * fA ** k
        elif not any(cu):
            sigma = min(sigma, float(min(-x for x in re)))
        else:
            raise ModelError(f"the eigenvalues of A11 that are roots of {f} lie on both sides of Re = {-STABLE_TOL:g}: "
                             "the trust modes have no exact (rational) basis for this design")
    return keep.nullspace(), sigma


def _subspaces(nd: NumericDesign) -> _Subspaces:
    """U, Q1, the trust modes V, K_corr and the rest of the policy's linear algebra, exactly (module docstring)."""
    import sympy as sp

    from platoon_smo.designer.model import parameter_values

    n, p = nd.n, nd.p
    n1, n0 = n - p, nd.model.n0
    vals = parameter_values(nd.model, nd.params)
    blk = {k: _exact(sp.Matrix(getattr(nd.transformed, k)).xreplace(vals)) for k in ("A11", "A12", "A21", "A22")}
    A = sp.Matrix.vstack(sp.Matrix.hstack(blk["A11"], blk["A12"]), sp.Matrix.hstack(blk["A21"], blk["A22"]))
    T = _exact(sp.Matrix(nd.transformed.T).xreplace(vals))
    C = _exact(_model_exact(nd)[0])
    S = _exact_T_inv(nd)
    Cobs = sp.Matrix.vstack(sp.Matrix.hstack(sp.zeros(p, n1), sp.eye(p)), C * S)
    Om = sp.Matrix.vstack(*[Cobs * A ** i for i in range(n)])
    Ub = Om.nullspace()
    U = sp.Matrix.hstack(*Ub) if Ub else sp.zeros(n, 0)
    if U.cols and any(x != 0 for x in U[n1:, :]):  # pragma: no cover - [0 I] is part of Cobs
        raise ModelError("the unobservable subspace has x2 components")
    U1 = U[:n1, :]
    # projector onto U^perp in x1 (exact, basis-free) and a canonical orthonormal basis of U^perp
    P_perp = sp.eye(n1) - U1 * (U1.T * U1).inv() * U1.T if U1.cols else sp.eye(n1)
    Qb = U1.T.nullspace() if U1.cols else [sp.eye(n1)[:, k] for k in range(n1)]
    Q1 = _orthonormal(sp.Matrix.hstack(*Qb)) if Qb else sp.zeros(n1, 0)
    # trust modes: the not asymptotically stable modes of A11, projected onto U^perp
    if n1:
        Wcu, sigma = _cu_subspace(blk["A11"])
    else:
        Wcu, sigma = [], math.inf
    Vb = (P_perp * sp.Matrix.hstack(*Wcu)).columnspace() if Wcu else []
    Vb = sp.Matrix.hstack(*Vb) if Vb else sp.zeros(n1, 0)
    M = C * S[:, :n1]
    N2 = C * S[:, n1:]
    zb = nd.params.exact("zeta_bar")
    Wt = sp.diag(*[1 / z if z > 0 else sp.Integer(10) ** 12 for z in zb])
    if Vb.cols:
        X = Wt * M * Vb
        K = Vb * (X.T * X).inv() * X.T * Wt if X.rank() == X.cols else Vb * X.pinv() * Wt
    else:
        K = sp.zeros(n1, p)
    # the part of x~ one measurement cannot see: an orthogonal (rational) basis of null(C~), kept where its
    # e1 image is seen (not in U: exact test), then normalised
    T1x = T[:n1, :n0]
    Nb = C.nullspace()
    Nb = sp.GramSchmidt(Nb) if Nb else []
    seen = [v for v in Nb if any(x != 0 for x in P_perp * (-T1x * v))]
    null_C = sp.Matrix.hstack(*[v / sp.sqrt((v.T * v)[0, 0]) for v in seen]) if seen else sp.zeros(n0, 0)
    return _Subspaces(S=to_float(S), U1=to_float(_orthonormal(U1)) if U1.cols else np.zeros((n1, 0)),
                      Q1=to_float(Q1), V=to_float(_orthonormal(Vb)) if Vb.cols else np.zeros((n1, 0)),
                      K_corr=to_float(K), M=to_float(M), N2=to_float(N2), Cp=to_float(C.pinv()),
                      null_C=to_float(null_C) if seen else np.zeros((n0, 0)), sigma=sigma)


_CACHE: dict = {}


def _fingerprint(nd: NumericDesign, *args) -> str:
    import hashlib

    h = hashlib.sha256()
    for M in (nd.T, nd.A11, nd.A12, nd.A21, nd.A22, nd.E1, nd.E2, nd.F2, nd.D, nd.rho, nd.A22s, nd.A_nu,
              nd.zeta1_bar, nd.eta_bar, nd.Delta_bar, np.asarray(nd.params.zeta_bar, float)):
        h.update(np.ascontiguousarray(M, dtype=float).tobytes() + b"|")
    h.update(repr((nd.order, nd.h, nd.params.t_end, nd.params.eta_tilde_bar, nd.params.L, nd.params.Delta_u_bar,
                   tuple(nd.params.Delta_y_bar), nd.model.outputs, nd.model.states) + args).encode())
    return h.hexdigest()


def trust_policy(nd: NumericDesign, dt: float, horizon: float | None = None, window_s: float = WINDOW_S,
                 limits: Limits | None = None, hold_s: float | None = None) -> TrustPolicy:
    """Derive the trust-point policy and its threshold constants for ``nd`` sampled at ``dt`` (memoised).

    See :func:`_trust_policy` for the parameters.
    """
    lim = limits or physical_limits(nd)
    key = _fingerprint(nd, float(dt), horizon, float(window_s), hold_s,
                       tuple(np.concatenate([lim.u_lo, lim.u_hi, lim.y_lo, lim.y_hi, lim.x_range]).tolist()))
    if key not in _CACHE:
        if len(_CACHE) >= 32:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = _trust_policy(nd, dt, horizon, window_s, lim, hold_s)
    return _CACHE[key]


@dataclass(frozen=True)
class _Setup:
    """What every step of the policy's proof shares: the design sampled at dt, its exact subspaces, the window
    and hold lengths and the bounds of the sources (module docstring for the symbols)."""

    nd: NumericDesign
    lim: Limits
    sub: _Subspaces  #: S, Q1, V, K_corr, M, N2, C~^+, B_n, sigma (exact, rounded once)
    dt: float
    H: float  #: horizon [s]
    W: int  #: window samples
    n_hold: int
    t_hold: float  #: n_hold dt [s]
    A: np.ndarray  #: (n, n) [[A11, A12], [A21, A22]]
    C: np.ndarray  #: (p, n0) C~
    P1: np.ndarray  #: selects the y1 entries of y~
    P2: np.ndarray  #: selects the y2 entries of y~
    zb: np.ndarray  #: (p,) zeta_bar
    eb: float  #: eta_tilde_bar
    G1: np.ndarray  #: zeta~ (y~ order) -> de1/dt
    Geta: np.ndarray  #: eta~ -> de1/dt
    band: np.ndarray  #: (p,) |e_y| while sliding, one sample of chattering
    fixed: np.ndarray  #: (p,) the e1-free part of the rho condition

    @property
    def Gf(self) -> np.ndarray:
        """[G1, G_eta]: the forced sources of de1/dt."""
        return np.hstack([self.G1, self.Geta])

    @property
    def bf(self) -> np.ndarray:
        """Their bounds [zeta_bar; eta_bar]."""
        return np.concatenate([self.zb, [self.eb]])


@dataclass(frozen=True)
class _Window:
    """e1 right after the window correction of a re-initialisation, as a linear map of its sources."""

    Psi: np.ndarray  #: int_0^dt e^{A11 s} ds
    C0: np.ndarray  #: zeta~(0) -> e1(0)
    Bx: np.ndarray  #: the part of x~ one sample cannot see -> e1(0)
    xi_bar: np.ndarray  #: its bound
    F0: np.ndarray  #: e1(0) -> e1 after the correction
    C_win: np.ndarray  #: the window's own sources (noise, uncertainty, chattering) -> e1 after the correction
    b_win: np.ndarray  #: their bounds
    labels: tuple  #: (kind, sample, column) of every column of C_win


@dataclass(frozen=True)
class _AfterHold:
    """The sups over tau in [t_hold, horizon] after a full re-initialisation (what a short gap is compared with)."""

    beta1: np.ndarray  #: box of e1 in Q1 coordinates after the hold
    win_a21: np.ndarray  #: (GRID, p) the window's own noise seen by A21
    FQ: np.ndarray  #: (GRID, p, r1) |A21 e^{A11 tau} F0 Q1|
    forced_H: np.ndarray  #: (p,) forced part of |A21 e1| at the horizon
    w_full: np.ndarray  #: (p,) sup |A21 e1| after a full resync


def _trust_policy(nd: NumericDesign, dt: float, horizon: float | None = None, window_s: float = WINDOW_S,
                  limits: Limits | None = None, hold_s: float | None = None) -> TrustPolicy:
    """Derive the trust-point policy and its threshold constants for ``nd`` sampled at ``dt``.

    Parameters
    ----------
    nd : NumericDesign (any T: the paper's selection, or a stabilised T_K T_0)
    dt : sample time [s]
    horizon : validity horizon [s] after a trust point; default ``params.t_end``
    window_s : residual-averaging window [s] (:data:`WINDOW_S`)
    limits : plausibility limits; default :func:`physical_limits`
    hold_s : hold after the correction [s]; default :data:`HOLD_TIME_CONSTANTS` time constants of the
        slowest stable mode of A11 (any value is sound: the thresholds use the sup after it)

    Raises
    ------
    ParameterError
        On a bad dt, horizon, window or hold.
    ModelError
        If the state that one sample cannot see enters the observed errors with an infinite range
        (no finite trust box exists).
    """
    s = _setup(nd, dt, horizon, window_s, limits, hold_s)
    win = _window(s)
    ah, extra = _after_hold(s, win)
    n_short, n_reach, short_info = _short_gap(s, ah)
    w_soft = short_info.pop("w_soft", None)
    W, n_hold = s.W, s.n_hold
    if n_short and (n_reach + W + n_hold) >= (1 + W + n_hold):
        # coasting would not re-arm the detector sooner than a trust point: every gap is long
        short_info.update({"n_short_bound": n_short, "short_gap_bound_s": n_short * s.dt, "n_short": 0,
                           "short_gap_s": 0.0, "n_reach": 0, "reach_s": 0.0,
                           "why": "a soft resync after the longest short gap re-arms no sooner than a trust point"})
        n_short, n_reach, w_soft = 0, 0, None
    w = ah.w_full if w_soft is None else np.maximum(ah.w_full, w_soft)
    tc, rhs, sliding = _constants(s, w, ah.beta1)
    # the free part is a sup over [t_hold, horizon] that has settled (stable modes decayed, trust modes
    # constant); the forced part is the one that can grow with the horizon
    all_time = sliding & extra["decayed"]
    sub, sigma = s.sub, s.sub.sigma
    report = {
        "trust_modes": int(sub.V.shape[1]), "V": sub.V.round(12).tolist(), "K_corr": sub.K_corr.round(12).tolist(),
        "window_s": W * s.dt, "hold_s": s.t_hold, "n_window": W, "n_hold": n_hold,
        "hold_after_trust_point_s": (1 + W + n_hold) * s.dt,
        "slowest_stable_rate": sigma if math.isfinite(sigma) else None,
        "w_a21": w.tolist(), "w_a21_full_resync": ah.w_full.tolist(), "rho_condition_rhs": rhs.tolist(),
        "sliding": sliding.tolist(), "all_time": all_time.tolist(),
        "window_sliding": extra["window_sliding"].tolist(),
        "forced_horizon": ah.forced_H.tolist(), "forced_decayed_by_horizon": extra["decayed"].tolist(),
        "invisible_state_bound": win.xi_bar.tolist(), "horizon_s": s.H, "dt": s.dt,
        "limits": s.lim.as_dict(), **short_info,
    }
    return TrustPolicy(dt=s.dt, n_window=W, n_hold=n_hold, n_short=n_short, n_reach=n_reach, V=sub.V,
                       K_corr=sub.K_corr, M=sub.M, Q1=sub.Q1, w_a21=w, rhs=rhs, sliding=sliding, all_time=all_time,
                       window_sliding=extra["window_sliding"], constants=tc, horizon=s.H, report=report,
                       sources={"C_full": extra["C_full"], "b_full": extra["b_full"], "labels": extra["labels"],
                                "null_C": sub.null_C, "t_hold": s.t_hold, "forced_H": ah.forced_H})


def _setup(nd: NumericDesign, dt: float, horizon: float | None, window_s: float, limits: Limits | None,
           hold_s: float | None) -> _Setup:
    """Check the arguments; the exact subspaces, the window, the stable modes and the hold."""
    dt = float(dt)
    if not (math.isfinite(dt) and dt > 0):
        raise ParameterError(f"dt must be a finite number > 0 s; got {dt!r}")
    H = float(nd.params.t_end if horizon is None else horizon)
    if not (math.isfinite(H) and H > 0):
        raise ParameterError(f"horizon must be a finite number > 0 s; got {horizon!r}")
    if not (math.isfinite(window_s) and window_s >= 0):
        raise ParameterError(f"window must be a finite number >= 0 s; got {window_s!r}")
    lim = limits or physical_limits(nd)
    p = nd.p
    C, _ = _model(nd)
    sub = _subspaces(nd)
    P1 = np.eye(p)[[j - 1 for j in nd.ext.y1]]
    P2 = np.eye(p)[[j - 1 for j in nd.ext.y2]]
    W = int(round(window_s / dt)) if sub.V.shape[1] else 0
    # --- the stable modes and the hold -----------------------------------------------------------------
    sigma = sub.sigma
    t_hold = (HOLD_TIME_CONSTANTS / sigma if math.isfinite(sigma) else 0.0) if hold_s is None else float(hold_s)
    if not (math.isfinite(t_hold) and t_hold >= 0):
        raise ParameterError(f"hold must be a finite number >= 0 s; got {hold_s!r}")
    n_hold = int(math.ceil(t_hold / dt - 1e-9))
    return _Setup(
        nd=nd, lim=lim, sub=sub, dt=dt, H=H, W=W, n_hold=n_hold, t_hold=n_hold * dt,
        A=np.block([[nd.A11, nd.A12], [nd.A21, nd.A22]]), C=C, P1=P1, P2=P2,
        zb=np.asarray(nd.params.zeta_bar, float), eb=float(nd.params.eta_tilde_bar),
        G1=mm(mm(nd.A12, nd.D), P1) - mm(nd.E1[:, 1:], P2), Geta=-nd.E1[:, :1], band=2.0 * nd.rho * dt,
        fixed=mv(np.abs(mm(nd.A22, nd.D)), nd.zeta1_bar) + mv(np.abs(nd.E2), nd.eta_bar))


def _window(s: _Setup) -> _Window:
    """Sources of e1 right after the correction (full re-initialisation) and the window maps."""
    nd, sub, W, p = s.nd, s.sub, s.W, s.nd.p
    n1, n0 = nd.n - p, nd.model.n0
    Phi, Psi = _vanloan(nd.A11, s.dt)
    T1x = nd.T[:n1, :n0]
    null_C = sub.null_C  # B_n, only the directions whose e1 image is seen (not in U; exact)
    with np.errstate(invalid="ignore"):  # an exact 0 entry times an infinite range counts 0
        xi_bar = (np.where(np.abs(null_C.T) > 0, np.abs(null_C.T) * s.lim.x_range, 0.0).sum(axis=1)
                  if null_C.shape[1] else np.zeros(0))
    for k in range(null_C.shape[1]):
        if not math.isfinite(xi_bar[k]):
            raise ModelError(f"the part of x~ that one measurement cannot see (direction "
                             f"{null_C[:, k].round(6).tolist()} of x~) is observed later but has no finite "
                             "physical range: no finite trust box")
    # window maps
    Phis = [np.eye(n1)]
    for _ in range(W + 1):
        Phis.append(mm(Phis[-1], Phi))
    Ls = [np.zeros((n1, n1))]
    for j in range(W + 1):
        Ls.append(Ls[-1] + Phis[j])
    K_corr, N2 = sub.K_corr, sub.N2
    KM = mm(K_corr, sub.M)
    invW = 1.0 / W if W else 0.0
    F0 = Phis[W + 1] - mm(mm(invW * KM, Phi), Ls[W])
    cols, bounds, labels = [], [], []
    for i in range(W + 1):
        Fi = Phis[W - i] - mm(invW * KM, Ls[W - i])
        cz = mm(mm(Fi, Psi), s.G1)
        if i >= 1:
            cz = cz + mm(invW * K_corr, np.eye(p) - mm(mm(N2, nd.D), s.P1))
        cols.append(cz)
        bounds.append(s.zb)
        labels += [("zeta", i, c) for c in range(p)]
        cols.append(mm(mm(Fi, Psi), s.Geta))
        bounds.append([s.eb])
        labels.append(("eta", i, 0))
        if i >= 1:
            cols.append(mm(-invW * K_corr, N2))
            bounds.append(s.band)
            labels += [("e_y", i, c) for c in range(p)]
    return _Window(Psi=Psi, C0=mm(T1x, sub.Cp), Bx=-mm(T1x, null_C), xi_bar=xi_bar, F0=F0, C_win=np.hstack(cols),
                   b_win=np.concatenate([np.asarray(b, float) for b in bounds]), labels=tuple(labels))


#: grid points per chunk of _after_hold's free terms: a chunk's products (chunk x rows x the thousands of source
#: columns) stay in the cache (64 took four times as long); every entry is the same IEEE sequence at any chunk size
_FREE_CHUNK = 4


def _after_hold(s: _Setup, win: _Window) -> tuple[_AfterHold, dict]:
    """The sups over tau after the hold; also (dict) the channels whose forced bound decays, sliding through
    the window, and the proof's full source map (C_full, b_full, labels)."""
    nd, p = s.nd, s.nd.p
    Q1, H, Gf, bf = s.sub.Q1, s.H, s.Gf, s.bf
    exps = _expm_grid(nd.A11, s.t_hold, H, GRID)  # (GRID, n1, n1)

    def free_terms(Cs, bs, Om):
        """(GRID, rows): |Om e^{A11 tau} Cs| bs for every tau of the grid (in chunks of _FREE_CHUNK)."""
        out = np.empty((GRID, Om.shape[0]))
        for a in range(0, GRID, _FREE_CHUNK):
            R = mm(mm(Om, exps[a:a + _FREE_CHUNK]), Cs)
            out[a:a + _FREE_CHUNK] = mv(np.abs(R), bs)
        return out

    F0, C0, Bx = win.F0, win.C0, win.Bx
    forced_H = mv(_abs_int(nd.A21, nd.A11, Gf, H), bf)
    decayed = np.array([_decays(nd.A21[j:j + 1], nd.A11, Gf, H) for j in range(p)])
    win_a21 = free_terms(win.C_win, win.b_win, nd.A21)  # the window's own noise, common to both kinds of resync
    w_full = np.max(win_a21 + free_terms(np.hstack([mm(F0, C0), mm(F0, Bx)]), np.concatenate([s.zb, win.xi_bar]),
                                         nd.A21), axis=0) + forced_H
    # box of e1 in Q1 coordinates after the hold (start box of a short gap); a full re-initialisation:
    # zeta~(0) also enters e1(0) (as a separate source: |a| + |b| >= |a + b|, an upper bound)
    C_full = np.hstack([win.C_win, mm(F0, C0), mm(F0, Bx)])
    b_full = np.concatenate([win.b_win, s.zb, win.xi_bar])
    labels = list(win.labels) + [("zeta0", 0, c) for c in range(p)] + [("xi", 0, k) for k in range(Bx.shape[1])]
    beta1 = np.max(free_terms(C_full, b_full, Q1.T), axis=0) + mv(_abs_int(Q1.T, nd.A11, Gf, H), bf)
    # through the window after a re-initialisation (sliding needed for the residual of the y1 channels)
    pre = np.zeros(p)
    Cpre = np.hstack([C0, Bx])
    bpre = np.concatenate([s.zb, win.xi_bar])
    for t in np.linspace(0.0, (s.W + 1) * s.dt, 51):
        pre = np.maximum(pre, mv(np.abs(mm(mm(nd.A21, expm(nd.A11 * t)), Cpre)), bpre))
    pre = pre + mv(_abs_int(nd.A21, nd.A11, Gf, (s.W + 1) * s.dt), bf)
    FQ = np.abs(mm(mm(nd.A21, exps), mm(F0, Q1)))  # (GRID, p, r1)
    ah = _AfterHold(beta1=beta1, win_a21=win_a21, FQ=FQ, forced_H=forced_H, w_full=w_full)
    return ah, {"decayed": decayed, "window_sliding": nd.rho > pre + s.fixed, "C_full": C_full, "b_full": b_full,
                "labels": labels}


def _constants(s: _Setup, w: np.ndarray, beta1: np.ndarray):
    """The constants of `thm:threshold` from w = sup |A21 e1| after the hold: (ThresholdConstants, rhs, sliding)."""
    from platoon_smo.proofs.bounds import ThresholdConstants, rho_condition

    nd, rho = s.nd, s.nd.rho
    rhs = w + s.fixed
    sliding = rho > rhs
    e2_bar0 = mv(nd.D, nd.zeta1_bar)
    A22ms = nd.A22 - nd.A22s
    ww = w + mv(np.abs(nd.A22s), e2_bar0) + mv(np.abs(mm(A22ms, nd.D)), nd.zeta1_bar) + mv(np.abs(nd.E2), nd.eta_bar)
    e2dot_bar = rho + ww
    e2dot_under = rho - ww
    with np.errstate(divide="ignore"):
        t_bar_max = np.where(e2_bar0 == 0, 0.0, np.where(e2dot_under > 0, 2 * e2_bar0 / np.where(
            e2dot_under > 0, e2dot_under, 1.0), np.inf))
    e1_tilde = mv(np.abs(s.sub.Q1), beta1)
    hc = rho_condition(nd, np.zeros(nd.n - nd.p), attack=False)
    hc.update({"holds": bool(np.all(sliding)), "margin": [float(f"{x:.12g}") for x in rho - rhs],
               "rhs": [float(f"{x:.12g}") for x in rhs]})
    ac = dict(hc)
    rhs_a = rhs + mv(np.abs(nd.F2), nd.Delta_bar)
    ac.update({"holds": bool(np.all(rho > rhs_a)), "margin": [float(f"{x:.12g}") for x in rho - rhs_a],
               "rhs": [float(f"{x:.12g}") for x in rhs_a], "attack_included": True})
    tc = ThresholdConstants(
        rho=rho.copy(), A_nu=np.diag(nd.A_nu).copy(), e2_bar0=e2_bar0, e2dot_bar=e2dot_bar,
        e2dot_under=e2dot_under, t_bar=2 * e2_bar0 / e2dot_bar, e1_tilde=e1_tilde, horizon=s.H,
        rho_condition=ac, errata=("prop:err_bounds/e1_bound", "prop:err_bounds/e2dot_lower",
                                  "prop:err_bounds/dims", "prop:err_bounds/zeta_dot", "prop:err_bounds/e1_0"),
        rho_condition_healthy=hc, w=ww, sliding_guaranteed=e2dot_under > 0,
        metzler=False, t_bar_max=t_bar_max)
    return tc, rhs, sliding


def _coast(s: _Setup):
    """(A_r, G, b) of the coast error dynamics in the coordinates [Q1^T e1; e2] (:func:`_short_gap`)."""
    nd, Q1 = s.nd, s.sub.Q1
    n, p = nd.n, nd.p
    n1, r1 = n - p, Q1.shape[1]
    Qf = np.zeros((n, r1 + p))
    Qf[:n1, :r1] = Q1
    Qf[n1:, r1:] = np.eye(p)
    E = np.vstack([nd.E1, nd.E2])
    B = np.vstack([nd.B1, nd.B2])
    Ac = s.A - mm(mm(mm(E[:, 1:], s.P2), s.C), s.sub.S)
    Ar = mm(mm(Qf.T, Ac), Qf)
    Gc = mm(Qf.T, np.hstack([-E[:, :1], B[:, :2]]))
    return Ar, Gc, np.concatenate([[float(nd.params.eta_tilde_bar)], s.lim.u_hi - s.lim.u_lo])


def _longest(ok, hi: int) -> int:
    """The largest k in [1, hi] with ok(k), by bisection (ok(1) holds; ok is taken as monotone)."""
    lo = 1
    if ok(hi):
        return hi
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def _short_gap(s: _Setup, ah: _AfterHold):
    """The longest coast (unusable samples, inputs held, nu = 0) that a soft resync recovers from.

    Coast error dynamics (the z filter is fed the prediction, so zeta_2 is replaced by the prediction error
    P2 C~ S e_T): de_T/dt = A_c e_T - E_eta~ eta~ + B_u du,  A_c = A - E_zeta2 P2 C~ S, |du| <= u_hi - u_lo.
    In the coordinates [Q1^T e1; e2] (U is A_c-invariant), |e(g)| <= |e^{A_r g}| beta0 + int_0^g |e^{A_r s} G| ds b.
    A gap of g is short if afterwards (i) rho_j > |A21 e1| + fixed_j on every channel that slides when
    healthy and every y1 channel the residual uses, over the reaching time and the window (sup over 1 s):
    then |e_y,j| reaches 0 within |e_y,j| / (rho_j - rhs_j) (per channel, as `prop:err_bounds`' Lyapunov
    argument); and (ii) the soft resync (window correction without re-initialisation) leaves w no larger
    than a full resync does, so that short gaps do not widen the thresholds.
    Returns (n_short, n_reach, info with the post-window w of a soft resync).
    """
    nd, dt, W = s.nd, s.dt, s.W
    Q1, N2 = s.sub.Q1, s.sub.N2
    p, r1 = nd.p, Q1.shape[1]
    Ar, Gc, bc = _coast(s)
    beta1, w_full = ah.beta1, ah.w_full
    beta0 = np.concatenate([beta1, mv(np.abs(nd.D), nd.zeta1_bar) + s.band])
    rho = nd.rho
    healthy = rho > w_full + s.fixed
    need = healthy | (np.abs(N2).sum(axis=0) > 0)
    info = {"short_gap_channels_checked": need.tolist()}
    if not np.all(np.isfinite(bc)) or not np.all(np.isfinite(beta0)):
        info.update({"n_short": 0, "why": "infinite input range or start box"})
        return 0, 0, info
    A21r = mm(nd.A21, Q1)
    Ao = mm(mm(Q1.T, nd.A11), Q1)
    E_o = _expm_grid(Ao, 0.0, 1.0, 101)
    Gf, bf = s.Gf, s.bf
    forced_1 = mv(_abs_int(nd.A21, nd.A11, Gf, 1.0), bf)
    tolw = 1e-12 + CONVERGED_RTOL * np.abs(w_full)

    def evaluate(g):
        Eg = expm(Ar * g)
        forced = mv(_abs_int(np.eye(r1 + p), Ar, Gc, g, cells=max(20, int(round(g / dt)))), bc)
        b1 = (mv(np.abs(Eg), beta0) + forced)[:r1]
        # e_y = e2 - D zeta_1 with zeta constant over the gap (erratum prop:err_bounds/zeta_dot, as the
        # healthy bounds): e_y(g) = [e^{A_r g} (eps_y(0) + [0; D zeta_1])]_2 - D zeta_1 + forced
        Dz = np.zeros((r1 + p, nd.D.shape[1]))
        Dz[r1:] = nd.D
        ey = (mv(np.abs(Eg), np.concatenate([beta1, s.band])) + mv(np.abs(mm(Eg, Dz) - Dz), nd.zeta1_bar)
              + forced)[r1:]
        pre = np.max(mv(np.abs(mm(A21r, E_o)), b1), axis=0) + forced_1
        rhs = pre + s.fixed
        if not np.all(rho[need] > rhs[need]):
            return False, math.inf, None, "rho condition"
        t_r = float(np.max(np.where(need, ey / np.where(rho > rhs, rho - rhs, 1.0), 0.0)))
        if t_r > 1.0:
            return False, t_r, None, "reaching time > 1 s"
        n_r = int(math.ceil(t_r / dt - 1e-9))
        # box at the start of the window: sup over the reaching time (e1 follows the healthy dynamics)
        bstart = np.max([mv(np.abs(expm(Ao * t)), b1) for t in np.linspace(0.0, n_r * dt, 21)], axis=0) \
            + mv(_abs_int(Q1.T, nd.A11, Gf, n_r * dt), bf)
        w_soft = np.max(ah.win_a21 + mv(ah.FQ, bstart), axis=0) + ah.forced_H
        if np.any(w_soft[healthy] > w_full[healthy] + tolw[healthy]):
            return False, t_r, w_soft, "soft resync would widen the thresholds"
        return True, t_r, w_soft, ""

    ok1, _, _, why = evaluate(dt)
    if not ok1:
        info.update({"n_short": 0, "n_reach": 0, "why": f"one coasted sample already fails: {why}"})
        return 0, 0, info
    lo = _longest(lambda k: evaluate(k * dt)[0], max(1, int(SHORT_GAP_MAX_S / dt)))
    _, t_r, w_soft, _ = evaluate(lo * dt)
    why_not = evaluate((lo + 1) * dt)[3]
    n_reach = int(math.ceil(t_r / dt - 1e-9))
    info.update({"n_short": int(lo), "short_gap_s": lo * dt, "n_reach": n_reach, "reach_s": n_reach * dt,
                 "hold_after_short_gap_s": (n_reach + W) * dt + s.t_hold, "w_soft": w_soft,
                 "w_a21_soft_resync": w_soft.tolist(), "coast_du_bound": bc[1:].tolist(),
                 "longer_gap_fails_by": why_not})
    return int(lo), n_reach, info


#: generated C functions of the policy (besides observer.FUNCTION_NAMES)
POLICY_FUNCTIONS = ("smo_gen_coast", "smo_gen_resid", "smo_gen_correct")


def build_policy_functions(nd: NumericDesign, pol: TrustPolicy, dt: float, method: str = "rk4") -> dict:
    """The SX functions of the policy, code-generated next to the observer's.

    ``smo_gen_coast(s, u_a) -> s_next``: one sample of pure model prediction (no output injection, nu = 0):
    dxhat/dt = A xhat + B [u_a; c2], dz/dt = A_f (z - y2_hat), dnu_fil/dt = A_nu nu_fil, with y~_hat =
    C~ S xhat + c~ (Euler or RK4 like the step); ``smo_gen_resid(s, y_meas) -> r``: r = y~ - y~_hat (y~ order);
    ``smo_gen_correct(s, r_bar) -> s_next``: x1_hat += K_corr r_bar.
    """
    import casadi as ca

    from .observer import METHODS, integrate, layout

    if method not in METHODS:
        raise ParameterError(f"method must be one of {list(METHODS)}; got {method!r}")
    L = layout(nd)
    p, h, n = L.p, L.h, L.n
    n1 = n - p
    ss = L.s_slices()
    C, c = _model(nd)
    CS = to_float(_exact(_model_exact(nd)[0]) * _exact_T_inv(nd))
    A = np.block([[nd.A11, nd.A12], [nd.A21, nd.A22]])
    B = np.vstack([nd.B1, nd.B2])
    a_nu = np.diag(nd.A_nu)
    y2 = [j - 1 for j in nd.ext.y2]
    dm = lambda M: ca.DM(np.asarray(M, dtype=float))  # noqa: E731

    s = ca.SX.sym("s", L.ns)
    u_a = ca.SX.sym("u_a", 2)
    y_meas = ca.SX.sym("y_meas", p)
    r_bar = ca.SX.sym("r_bar", p)
    u = ca.vertcat(u_a, dm(nd.c2.reshape(-1, 1))) if h else u_a

    def yhat(sv):
        return ca.mtimes(dm(CS), sv[ss["xhat"]]) + dm(c.reshape(-1, 1))

    def f(sv):
        z, xhat, nf = sv[ss["z"]], sv[ss["xhat"]], sv[ss["nu_fil"]]
        yh = yhat(sv)
        dz = ca.mtimes(dm(nd.A_f), z - ca.vertcat(*[yh[j] for j in y2])) if h else ca.SX(0, 1)
        dx = ca.mtimes(dm(A), xhat) + ca.mtimes(dm(B), u)
        return ca.vertcat(dz, dx, dm(a_nu.reshape(-1, 1)) * nf)

    s_next = integrate(f, s, dt, method)
    coast = ca.Function("smo_gen_coast", [s, u_a], [s_next], ["s", "u_a"], ["s_next"])
    resid = ca.Function("smo_gen_resid", [s, y_meas], [y_meas - yhat(s)], ["s", "y_meas"], ["r"])
    dx1 = ca.mtimes(dm(pol.K_corr), r_bar) if n1 else ca.SX(0, 1)
    corr = ca.vertcat(s[: h], s[h: h + n1] + dx1, s[h + n1:])
    correct = ca.Function("smo_gen_correct", [s, r_bar], [corr], ["s", "r_bar"], ["s_next"])
    return {"smo_gen_coast": coast, "smo_gen_resid": resid, "smo_gen_correct": correct}
