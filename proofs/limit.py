"""The information limit: which step attacks ANY zero-false-alarm detector can see, and how soon.

A step of size ``size`` on one attack direction (the received u_{i-1}, or one measurement of y~) that begins
at ``onset`` is *detectable* at time t when the data up to t are inconsistent with every healthy explanation:
some initial state, admissible noise |zeta_j| <= zeta_bar_j, and admissible uncertainty of the leader.  No
detector with zero false alarms can alarm earlier (a healthy world produces the same data), and the ideal
set-membership detector alarms exactly then.  By linearity the question for the worst-case noise is a linear
feasibility problem over a window; :func:`limit` solves it with Clarabel and records the solver's status.

Two uncertainty models of the leader (``uncertainty``):

* ``"paper"``: eq. (CACC_model) as the paper bounds it, an arbitrary signal |eta~(t)| <= eta_bar
  (`ass:bound`, Table 1: 1 m/s^2) entering a_{i-1} through E.  Since F = -E, a Delta u step is an eta~ step.
* ``"structured"``: eta~ = (r_tau - 1)(u_{i-1} - a_{i-1}) with one unknown *constant* r_tau in
  [vehicle].r_tau_bounds (`ass:sys_uncertainty`): the leader is a first-order lag tau' a' = u - a with
  tau' = tau_hat / r, r unknown in the interval.  For each fixed r the problem is linear; the interval is
  decided by branch and bound on r (:func:`_structured`): a feasible point r is a witness of "undetectable",
  and a cell [r_c - d, r_c + d] is cleared by the LP of the centre r_c widened by a certified bound on what
  another r of the cell can change in the leader's acceleration (:func:`_cell_bounds`: the sensitivity of a
  unit-gain lag to its rate, given the jumps of the held u_{i-1} and |u - a| <= LEADER_LAG_BOUND at the
  window's start, an added assumption stated where it is used).  A verdict the bisection cannot reach within
  MAX_DEPTH is "undecided" (counted as not detected: the delay stays an upper bound).

Discretisation
--------------
The data are taken at the sampling period ``h`` of a :class:`Grid` (a realistic sensor rate, e.g. 50 Hz),
not at the bundle's dt = 1e-4 s.  A detector that reads every 1e-4 s sample also reads these, and a healthy
explanation of all samples is one of the subset: data inconsistent at the grid's samples are inconsistent at
10 kHz, so every delay found here is an upper bound on the 10 kHz limit (the onset sits on a grid sample;
an onset between samples adds at most h).  The worst case ranges over the true noise and, for the paper's
model, the true eta~; the true leader of the structured model is Table 1's (``truth_ratio``), which on the
cruise drive (the leader at rest in acceleration) is no restriction: the truth is then the same for every
r_tau.  The converse does not hold: a step the grid calls undetectable may be detectable from denser data; the
exact continuous-time arguments (:func:`exact_verdict`) say which verdicts hold at any rate.  The model is
exact sympy (designer.model.cacc2 at the parameters' Rationals); Phi = exp(A h) and the input integrals are
computed from the Rationals with mpmath at 40 digits and rounded to float once.  The known inputs are held
between samples (ZOH: exact for the received u_{i-1}, a 10 Hz message held, and for the attack's step).  The
uncertainty eta~(t) of the paper's model is an arbitrary signal, not a held one: over one sample its effect
on the state is Gamma_E * mean(eta~) plus a remainder bounded componentwise by 2 eta_bar int |phi(s) -
Gamma_E / h| ds (phi(s) = exp(A (h - s)) E), and the LP admits that remainder as a free box (a superset of
the healthy explanations: "detectable" verdicts stay sound); an "undetectable" verdict needs a witness with a held
eta~ (a real signal), and a window between the two is "undecided".  Car i's own dynamics are exact and its input u_i
is known to it: it enters the data and every explanation alike and cancels; the LPs set it to 0.

Worst case and typical
----------------------
*Guaranteed* (worst case over the true noise and uncertainty): the data minus an explanation must lie in the
difference set of two admissible noise sequences (|.| <= 2 zeta_bar) and, for the paper's model, of two
admissible eta~ (|.| <= 2 eta_bar).  *Typical*: the true noise is drawn as the campaign draws it (uniform on
[-zeta_bar, zeta_bar], a fresh value every sample, at its bound; numpy's generator seeded per seed: the same
distribution as simulation/noise.py, not the same numbers), the true leader is Table 1's (tau_{i-1}), and an
explanation needs |data - C x'| <= zeta_bar: the delay of the optimal zero-false-alarm detector on that drive.

Every LP minimises rho, the smallest scale of the noise bound that explains the data (rho <= 1: a healthy
explanation exists); it is always feasible, so its status must be "Solved" or "AlmostSolved" (an optimum at
Clarabel's reduced tolerances), and the verdict keeps a margin: detectable needs rho > 1 + RHO_TOL, undetectable
rho <= 1 - RHO_TOL (ALMOST_TOL instead of RHO_TOL for an "AlmostSolved" LP); within the band the verdict is
"undecided".  Every status is counted in the row.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from platoon_smo.common.errors import ParameterError

__all__ = ["DIRECTIONS", "UNITS", "UNCERTAINTY", "Grid", "Drive", "LimitResult", "limit", "explain_margin",
           "discrete_model", "closed_form_measurement", "offset_channels", "exact_verdict", "RHO_TOL", "QUICK_GRID",
           "LEADER_LAG_BOUND", "limit_table", "undetectable_classes", "healthy_witness",
           "CAMPAIGN_SIZES", "TARGET_SIZES", "SEEDS", "cached_section", "lookup_cached"]

#: the attack directions: the received u_{i-1} and each measurement of y~ (eq. (full_CACC_model))
DIRECTIONS = ("u_prev", "gap", "rel_speed", "v", "a")
#: the unit of a step on each direction
UNITS = {"u_prev": "m/s^2", "gap": "m", "rel_speed": "m/s", "v": "m/s", "a": "m/s^2"}
#: the two uncertainty models of the leader
UNCERTAINTY = ("paper", "structured")
#: half-width of the band around rho = 1 in which a verdict is "undecided" (the LP's own accuracy is ~1e-8)
RHO_TOL = 1e-6
#: the structured model's one added assumption, used only to clear a cell of r_tau: a healthy leader's
#: acceleration lags its command by |u_{i-1} - a_{i-1}| <= 10 m/s^2 at the window's start (t_pre before the onset)
LEADER_LAG_BOUND = 10.0
#: deepest bisection of the r_tau interval (2^depth cells) before the structured verdict is "undecided"
MAX_DEPTH = 7
_OUT = ("gap", "rel_speed", "v", "a")


@dataclass(frozen=True)
class Grid:
    """The sampling of the data the limit is computed on.

    h : sampling period [s] (50 Hz = 0.02 s: CAN rate; a radar's 20 Hz = 0.05 s)
    t_pre : healthy data before the onset [s] (the drive before the attack; more can only help the detector)
    t_max : longest window after the onset searched [s]; a step not detected by then is "not within t_max"
    """

    h: float = 0.02
    t_pre: float = 2.0
    t_max: float = 10.0

    def __post_init__(self):
        for k in ("h", "t_pre", "t_max"):
            v = getattr(self, k)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not np.isfinite(v):
                raise ParameterError(f"grid {k} must be a finite number; got {v!r}")
        if not 1e-4 <= self.h <= 1.0:
            raise ParameterError(f"grid h must be in [1e-4, 1] s; got {self.h!r}")
        if not 0 <= self.t_pre <= 60 or not self.h <= self.t_max <= 120:
            raise ParameterError(f"grid t_pre must be in [0, 60] s and t_max in [h, 120] s; got "
                                 f"t_pre={self.t_pre!r}, t_max={self.t_max!r}")
        if (self.t_pre + self.t_max) / self.h > 20000:
            raise ParameterError(f"grid (t_pre + t_max) / h = {(self.t_pre + self.t_max) / self.h:.0f} samples; "
                                 "at most 20000 (use a coarser h)")

    @property
    def k_on(self) -> int:
        """The sample index of the onset (the first attacked sample)."""
        return int(round(self.t_pre / self.h))

    @property
    def n_post(self) -> int:
        """Samples after the onset searched."""
        return int(round(self.t_max / self.h))


#: the grid of the table in claims.json: 20 Hz (a radar's rate; the CAN channels are faster: an upper bound), 2 s of
#: healthy drive before the onset, 6 s searched after it
QUICK_GRID = Grid(h=0.05, t_pre=2.0, t_max=6.0)


@dataclass(frozen=True)
class Drive:
    """The true leader's input u_{i-1}(t) (held at the grid), from rest at t = 0; the onset is at t_onset.

    kind "cruise": u_{i-1} = 0, the paper's constant speed (Sec. VI-A); "sine": amplitude * sin(2 pi t / 20 s),
    the campaign's leader manoeuvre (campaign/spec.py ``leader``).
    """

    kind: str = "cruise"
    amplitude: float = 0.0
    t_onset: float = 10.0

    def __post_init__(self):
        if self.kind not in ("cruise", "sine"):
            raise ParameterError(f"drive kind must be 'cruise' or 'sine'; got {self.kind!r}")
        if not 0 <= self.amplitude <= 10:
            raise ParameterError(f"drive amplitude must be in [0, 10] m/s^2; got {self.amplitude!r}")

    def u(self, t: np.ndarray) -> np.ndarray:
        """u_{i-1} at the times t (held over each sample)."""
        if self.kind == "cruise":
            return np.zeros_like(t)
        return self.amplitude * np.sin(2 * np.pi * t / 20.0)


# ---------------------------------------------------------------------------------------------------------
# the model, discretised once from its exact matrices


@dataclass(frozen=True)
class Discrete:
    """The two-car model at one leader time constant, sampled at h (floats rounded once from 40 digits).

    Phi = exp(A h); Gu = int_0^h exp(A s) ds B[:, u_prev]; Ge = the same for E (eta~); box = per state, the bound
    int_0^h |phi_i(s) - Ge_i / h| ds of the remainder of a non-held eta~ of sup 1 (module docstring); C the
    measurement matrix; ratio = r: the leader's time constant is tau_hat / r.
    """

    h: float
    ratio: float
    tau_hat: float
    Phi: np.ndarray
    Gu: np.ndarray
    Ge: np.ndarray
    box: np.ndarray
    C: np.ndarray


def _exact_model(params):
    """(A, B, E, C) of the two-car model as exact sympy matrices at the parameters, and the model."""
    import sympy as sp

    from platoon_smo.designer.model import model_for, parameter_values

    model = model_for(params)
    if model.states != ("p_prev", "v_prev", "a_prev", "p", "v", "a") or tuple(model.outputs) != _OUT:
        raise ParameterError(f"the information limit is computed for the two-car model with y~ = [{', '.join(_OUT)}]; "
                             f"got {model.name!r} with outputs [{', '.join(model.outputs)}]")
    vals = parameter_values(model, params)
    A, B, E, C = (sp.Matrix(getattr(model, n)).subs(vals) for n in ("A", "B", "E", "C"))
    lead = A[:3, :3]
    if not (lead[0, 1] == 1 and lead[1, 2] == 1 and lead[2, 2] < 0 and all(
            lead[i, j] == 0 for i in range(3) for j in range(3) if (i, j) not in ((0, 1), (1, 2), (2, 2)))
            and all(A[i, j] == 0 for i in range(3) for j in range(3, 6)) and all(E[i] == 0 for i in (0, 1, 3, 4, 5))):
        raise ParameterError(f"model {model.name!r}: the leader block of A is not the lag chain of eq. (car_model)")
    return A, B, E, C


def _mpf(x):
    import mpmath as mp
    import sympy as sp

    x = sp.Rational(x)
    return mp.mpf(x.p) / x.q


def _discrete_cached(params, h_text: str, ratio_text: str) -> Discrete:
    from platoon_smo.designer.params import params_sha256

    key = (params_sha256(params), h_text, ratio_text)
    if key not in _DISCRETE:
        _DISCRETE[key] = _discretise(params, h_text, ratio_text)
    return _DISCRETE[key]


#: discretised models by (parameter hash, h, ratio)
_DISCRETE: dict = {}


def _discretise(params, h_text: str, ratio_text: str) -> Discrete:
    import mpmath as mp
    import sympy as sp

    A, B, E, C = _exact_model(params)
    ratio = sp.Rational(ratio_text)
    tau_hat = -1 / A[2, 2]
    A = A.copy()
    B = B.copy()
    A[2, 2] = A[2, 2] * ratio  # the leader's row: a' = r (u - a) / tau_hat
    B[2, 0] = B[2, 0] * ratio
    n = A.shape[0]
    with mp.workdps(40):
        hh = _mpf(sp.Rational(h_text))
        aug = mp.zeros(n + 2, n + 2)  # [[A, b_u, E], [0, 0, 0]]: one exp gives Phi and both input integrals
        for i in range(n):
            for j in range(n):
                aug[i, j] = _mpf(A[i, j])
            aug[i, n] = _mpf(B[i, 0])
            aug[i, n + 1] = _mpf(E[i, 0])
        X = mp.expm(aug * hh)
        Phi = [[X[i, j] for j in range(n)] for i in range(n)]
        Gu = [X[i, n] for i in range(n)]
        Ge = [X[i, n + 1] for i in range(n)]
        lam, e = -_mpf(A[2, 2]), _mpf(E[2, 0])
        # impulse response of E through the leader's chain p' = v, v' = a, a' = -lam a + e w (sigma = h - s)
        phis = [lambda g: (e / lam) * (g - (1 - mp.exp(-lam * g)) / lam),
                lambda g: (e / lam) * (1 - mp.exp(-lam * g)),
                lambda g: e * mp.exp(-lam * g)]
        box = []
        for i in range(3):
            f = (lambda g, i=i: phis[i](g) - Ge[i] / hh)
            assert abs(mp.quad(phis[i], [0, hh]) - Ge[i]) < mp.mpf(10) ** -30  # the closed form is Ge's integrand
            g0 = mp.findroot(f, (mp.mpf(0), hh), solver="bisect")  # each phi_i is monotone: one sign change
            box.append(mp.quad(lambda g: abs(f(g)), [0, g0, hh]))
        box += [mp.mpf(0)] * (n - 3)  # eta~ does not reach car i's own states
    fl = np.vectorize(float, otypes=[float])
    return Discrete(h=float(sp.Rational(h_text)), ratio=float(ratio), tau_hat=float(tau_hat), Phi=fl(np.array(Phi, dtype=object)),
                    Gu=fl(np.array(Gu, dtype=object)), Ge=fl(np.array(Ge, dtype=object)),
                    box=fl(np.array(box, dtype=object)), C=np.array(C.tolist(), dtype=float))


def discrete_model(params, h: float, ratio=1) -> Discrete:
    """The model sampled at h; ``ratio`` = r: the leader's time constant is tau_hat / r (1: the model's own)."""
    import sympy as sp

    return _discrete_cached(params, repr(float(h)), str(sp.Rational(repr(float(ratio)))))


# ---------------------------------------------------------------------------------------------------------
# one LP: the smallest noise scale rho that explains the data


@dataclass(frozen=True)
class Explanation:
    """What a healthy explanation may use over one window.

    dm : the explanation's discrete model (its leader rate); eta_bound : |eta~| per sample (0: none);
    eta_box : add the non-held remainder of eta~ as a box (see Discrete.box);
    cell : W (K,) for a cell [r_c - d, r_c + d] of the structured model (:func:`_cell_bounds`): over sample k
    the acceleration of a leader of another r of the cell differs from r_c's by at most W_k: a free box
    (h^2/2, h) W_k on (p_{i-1}, v_{i-1}).
    """

    dm: Discrete
    eta_bound: float = 0.0
    eta_box: bool = False
    cell: tuple | None = None


def explain_margin(x_true: np.ndarray, offset: np.ndarray, u_recv: np.ndarray, zb: np.ndarray,
                   ex: Explanation, want_witness: bool = False):
    """min rho s.t. some healthy explanation x' has |C x_k + offset_k - C x'_k| <= rho zb for every k.

    x_true : (K+1, 6) the true state at the samples; offset : (K+1, 4) what the data add to C x (attack +
    noise); u_recv : (K,) the received u_{i-1} held over each sample (the explanation's input).  Solved in the
    deviation delta = x' - x (small numbers): delta_{k+1} = Phi delta_k + Ge eta_k + boxes + f_k with
    f_k = Phi x_k + Gu u_k - x_{k+1} (0 when the truth follows the explanation's model and input).
    Returns (rho, Clarabel status) or, with ``want_witness``, (rho, status, x', eta) of the optimum.
    """
    import clarabel
    import scipy.sparse as sps

    dm = ex.dm
    K1, n = x_true.shape
    K = K1 - 1
    forcing = x_true[:-1] @ dm.Phi.T + np.outer(u_recv, dm.Gu) - x_true[1:]
    v = _Variables.of(ex, n, K)
    Aeq, b_eq = _dynamics_rows(dm, v, forcing, n, K)
    A_ineq, b_ineq = _margin_rows(ex, v, offset, zb, K)
    A = sps.vstack([Aeq, A_ineq]).tocsc()
    b = np.concatenate([b_eq, b_ineq])
    q = np.zeros(v.nv)
    q[v.o_rho] = 1.0
    P = sps.csc_matrix((v.nv, v.nv))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    solver = clarabel.DefaultSolver(P, q, A, b, [clarabel.ZeroConeT(n * K), clarabel.NonnegativeConeT(len(b_ineq))],
                                    settings)
    sol = solver.solve()
    status = str(sol.status)
    if status not in _ACCEPTED:
        return (float("nan"), status) + ((None, None) if want_witness else ())
    rho = float(sol.x[v.o_rho])
    if not want_witness:
        return rho, status
    x = np.asarray(sol.x)
    xp = x_true + x[:v.nx].reshape(K1, n)
    eta = x[v.o_eta:v.o_eta + v.n_eta] if v.use_eta else np.zeros(K)
    return rho, status, xp, eta


@dataclass(frozen=True)
class _Variables:
    """The variables of explain_margin's LP, in this order: delta (K+1 states), eta, boxes, cell boxes, rho."""

    use_eta: bool
    box_idx: list  #: the states with a free box (eta_box)
    cell_idx: list  #: the states of the cell box: p_{i-1}, v_{i-1}
    nx: int
    o_eta: int
    n_eta: int
    o_box: int
    n_box: int
    o_cell: int
    n_cell: int
    o_rho: int
    nv: int

    @classmethod
    def of(cls, ex: Explanation, n: int, K: int) -> _Variables:
        """The layout of the LP for an explanation ``ex`` of K samples of an n-state model."""
        use_eta = ex.eta_bound > 0
        box_idx = []
        if use_eta and ex.eta_box:
            box_idx = [i for i in range(n) if ex.dm.box[i] > 0]
        cell_idx = [0, 1] if ex.cell is not None else []  # p_{i-1}, v_{i-1}
        nx = n * (K + 1)
        o_eta = nx
        n_eta = K if use_eta else 0
        o_box = o_eta + n_eta
        n_box = K * len(box_idx)
        o_cell = o_box + n_box
        n_cell = K * len(cell_idx)
        o_rho = o_cell + n_cell
        return cls(use_eta, box_idx, cell_idx, nx, o_eta, n_eta, o_box, n_box, o_cell, n_cell, o_rho, o_rho + 1)


def _dynamics_rows(dm: Discrete, v: _Variables, forcing: np.ndarray, n: int, K: int):
    """(Aeq, b_eq) of x'_{k+1} - Phi x'_k - Ge eta_k - box_i e_ki - cell terms = Gu u_k, in the deviation delta."""
    import scipy.sparse as sps

    rows_eq, cols_eq, vals_eq = [], [], []
    b_eq = np.zeros(n * K)
    I_k = np.arange(K)
    for i in range(n):
        r = I_k * n + i
        rows_eq += [r]
        cols_eq += [(I_k + 1) * n + i]
        vals_eq += [np.ones(K)]
        for j in range(n):
            if dm.Phi[i, j] != 0:
                rows_eq += [r]
                cols_eq += [I_k * n + j]
                vals_eq += [np.full(K, -dm.Phi[i, j])]
        if v.use_eta and dm.Ge[i] != 0:
            rows_eq += [r]
            cols_eq += [v.o_eta + I_k]
            vals_eq += [np.full(K, -dm.Ge[i])]
        if i in v.box_idx:
            m = v.box_idx.index(i)
            rows_eq += [r]
            cols_eq += [v.o_box + I_k * len(v.box_idx) + m]
            vals_eq += [np.full(K, -1.0)]
        if i in v.cell_idx:
            m = v.cell_idx.index(i)
            rows_eq += [r]
            cols_eq += [v.o_cell + I_k * len(v.cell_idx) + m]
            vals_eq += [np.full(K, -1.0)]
        b_eq[r] = forcing[:, i]
    Aeq = sps.csr_matrix((np.concatenate(vals_eq), (np.concatenate(rows_eq), np.concatenate(cols_eq))),
                         shape=(n * K, v.nv))
    return Aeq, b_eq


def _margin_rows(ex: Explanation, v: _Variables, offset: np.ndarray, zb: np.ndarray, K: int):
    """(A_ineq, b_ineq) of |offset_k - C delta_k| <= rho zb and the two-sided bounds on eta, boxes and cell boxes."""
    import scipy.sparse as sps

    dm = ex.dm
    K1 = K + 1
    p = dm.C.shape[0]
    d = offset  # (K+1, p)
    Cs = sps.kron(sps.identity(K1), sps.csr_matrix(dm.C))  # (p K1, n K1)
    zcol = sps.csr_matrix(np.tile(zb, K1)[:, None])
    pad_mid = sps.csr_matrix((p * K1, v.nv - v.nx - 1))
    up = sps.hstack([-Cs, pad_mid, -zcol])
    lo = sps.hstack([Cs, pad_mid, -zcol])
    dd = d.reshape(-1)
    A_parts, b_parts = [up, lo], [-dd, dd]

    def bounds(o, cnt, bound_vec):
        """Rows -bound <= the cnt variables from offset o <= bound."""
        if cnt == 0:
            return
        S = sps.csr_matrix((np.ones(cnt), (np.arange(cnt), o + np.arange(cnt))), shape=(cnt, v.nv))
        A_parts.extend([S, -S])
        b_parts.extend([bound_vec, bound_vec])

    if v.use_eta:
        bounds(v.o_eta, v.n_eta, np.full(v.n_eta, ex.eta_bound))
    if v.box_idx:
        bounds(v.o_box, v.n_box, np.tile(np.array([dm.box[i] * ex.eta_bound for i in v.box_idx]), K))
    if ex.cell is not None:
        W = np.asarray(ex.cell, dtype=float)[:K]  # per sample: the bound on the acceleration difference
        box2 = (W[:, None] * np.array([dm.h * dm.h / 2, dm.h])).reshape(-1)  # its effect on (p, v) over a sample
        bounds(v.o_cell, v.n_cell, box2)
    return sps.vstack(A_parts).tocsc(), np.concatenate(b_parts)


#: Clarabel statuses whose solution is used: "AlmostSolved" is an optimum at the reduced tolerances (about
#: 1e-5 relative); the verdict then needs a margin of ALMOST_TOL instead of RHO_TOL (see _verdict)
_ACCEPTED = ("Solved", "AlmostSolved")
#: the undecided band of a verdict from an "AlmostSolved" LP
ALMOST_TOL = 1e-3


# ---------------------------------------------------------------------------------------------------------
# the true drive, the attack, and the windows


def _simulate(dm: Discrete, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
    """x_0..x_K of x_{k+1} = Phi x_k + Gu u_k (car i's own input 0: it cancels)."""
    X = np.empty((len(u) + 1, len(x0)))
    X[0] = x0
    for k, uk in enumerate(u):
        X[k + 1] = dm.Phi @ X[k] + dm.Gu * uk
    return X


@dataclass(frozen=True)
class _Window:
    """The longest window of one case: true states, received input, attack offset, the onset sample."""

    x_true: np.ndarray  # (K+1, 6)
    u_recv: np.ndarray  # (K,)
    attack: np.ndarray  # (K+1, 4) what the attack adds to the measurements
    k_on: int


def _window(params, grid: Grid, drive: Drive, direction: str, size: float, truth_ratio: float,
            shape: str = "step") -> _Window:
    if direction not in DIRECTIONS:
        raise ParameterError(f"attack direction must be one of {list(DIRECTIONS)}; got {direction!r}")
    if not np.isfinite(size):
        raise ParameterError(f"step size must be finite; got {size!r}")
    t_w = drive.t_onset - grid.t_pre
    if t_w < 0:
        raise ParameterError(f"the onset {drive.t_onset!r} s is earlier than grid t_pre {grid.t_pre!r} s")
    h = grid.h
    k_w = int(round(t_w / h))
    K = grid.k_on + grid.n_post
    dm = discrete_model(params, h, truth_ratio)
    ini = params.initial
    x0 = np.array([ini["p_prev"], ini["v_prev"], ini["a_prev"], ini["p"], ini["v"], ini["a"]], dtype=float)
    u_all = drive.u(np.arange(k_w + K) * h)
    X = _simulate(dm, x0, u_all)[k_w:]
    u = u_all[k_w:].copy()
    att = np.zeros((K + 1, len(_OUT)))
    prof = np.full(K + 1 - grid.k_on, float(size))
    if shape == "ramp":  # size per second from the onset
        prof = float(size) * np.arange(K + 1 - grid.k_on) * h
    elif shape != "step":
        raise ParameterError(f"attack shape must be 'step' or 'ramp'; got {shape!r}")
    if direction == "u_prev":
        u[grid.k_on:] += prof[:K - grid.k_on]
    else:
        att[grid.k_on:, _OUT.index(direction)] = prof
    return _Window(x_true=X, u_recv=u, attack=att, k_on=grid.k_on)


def _rho(params, win: _Window, n_att: int, noise: np.ndarray | None, zb: np.ndarray, ex: Explanation):
    """rho of the window ending at the n_att-th attacked sample (n_att >= 1)."""
    K = win.k_on + n_att - 1
    off = win.attack[:K + 1] + (0 if noise is None else noise[:K + 1])
    return explain_margin(win.x_true[:K + 1], off, win.u_recv[:K], zb, ex)


def _bounds(params):
    zeta = np.array(params.zeta_bar, dtype=float)
    return zeta, float(params.eta_tilde_bar)


def _verdict(rho: float, status: str = "Solved") -> bool | None:
    """True: no healthy explanation (rho > 1 + tol); False: one exists; None: within the band or not solved."""
    if not np.isfinite(rho):
        return None
    tol = RHO_TOL if status == "Solved" else ALMOST_TOL
    if rho > 1 + tol:
        return True
    if rho <= 1 - tol:
        return False
    return None


def _decide(params, win, n_att, noise, zb, uncertainty, eta_b, statuses) -> tuple[bool | None, dict]:
    """Is the window of n_att attacked samples inconsistent with every healthy explanation?  (verdict, detail)."""
    if uncertainty == "paper":
        # the outer LP (eta~ any signal: held part + remainder box) decides "detectable"; "undetectable" needs
        # the inner LP (eta~ held per sample: a real signal, so a real healthy world); between: undecided
        dm = discrete_model(params, _H[0], 1)
        rho, st = _rho(params, win, n_att, noise, zb, Explanation(dm, eta_bound=eta_b, eta_box=True))
        statuses[st] = statuses.get(st, 0) + 1
        v = _verdict(rho, st)
        if v is True:
            return True, {"rho": rho}
        rho_in, st = _rho(params, win, n_att, noise, zb, Explanation(dm, eta_bound=eta_b, eta_box=False))
        statuses[st] = statuses.get(st, 0) + 1
        return (False if _verdict(rho_in, st) is False else None), {"rho": rho, "rho_held_eta": rho_in}
    lo, hi = (float(x) for x in params.r_tau_bounds)
    K = win.k_on + n_att - 1
    cells = [(lo, hi)]
    min_rho = np.inf
    for _depth in range(MAX_DEPTH + 1):
        nxt = []
        for a, b in cells:
            rc, d = (a + b) / 2, (b - a) / 2
            dm = discrete_model(params, _H[0], rc)
            rho, st = _rho(params, win, n_att, noise, zb, Explanation(dm))
            statuses[st] = statuses.get(st, 0) + 1
            min_rho = min(min_rho, rho) if np.isfinite(rho) else min_rho
            v = _verdict(rho, st)
            if v is False:
                return False, {"rho": rho, "witness_r_tau": rc}
            cb = _cell_bounds(win.u_recv[:K], dm.h, dm.tau_hat, rc, d, LEADER_LAG_BOUND)
            rho_c, st = _rho(params, win, n_att, noise, zb, Explanation(dm, cell=cb))
            statuses[st] = statuses.get(st, 0) + 1
            if _verdict(rho_c, st) is not True:
                nxt += [(a, rc), (rc, b)]
        if not nxt:
            return True, {"rho": min_rho, "cells": len(cells)}
        cells = nxt
    return None, {"rho": min_rho, "cells_left": len(cells)}


def _cell_bounds(u: np.ndarray, h: float, tau_hat: float, r_c: float, d: float, lag: float) -> np.ndarray:
    """W: per sample k, what a leader of rate r in [r_c - d, r_c + d] can differ from r_c's in acceleration.

    For u held over each sample (jumps J_i at t_i = i h), a_r(t) = u(t) + (a(0) - u(0)) e^{-r t / tau_hat}
    - sum_i J_i e^{-r (t - t_i) / tau_hat}, and |d/dr e^{-r s / tau_hat}| = (s / tau_hat) e^{-r s / tau_hat}
    <= m(s) = (s / tau_hat) e^{-(r_c - d) s / tau_hat}; so |a_r - a_rc| <= d (|a(0) - u(0)| m(t) + sum_i |J_i|
    m(t - t_i)), with |a(0) - u(0)| <= ``lag`` (:data:`LEADER_LAG_BOUND`).  W_k = d (lag M_k + sum_i |J_i|
    M_{k-i}), M_j the max of m over sample j (m is unimodal, its peak at s = tau_hat / (r_c - d)).
    """
    K = len(u)
    rmin = r_c - d
    s0 = np.arange(K) * h
    s1 = s0 + h
    m = lambda s: (s / tau_hat) * np.exp(-rmin * s / tau_hat)  # noqa: E731
    peak = tau_hat / rmin
    mmax = np.where((s0 <= peak) & (peak <= s1), m(np.full(K, peak)), np.maximum(m(s0), m(s1)))
    J = np.abs(np.diff(np.concatenate([[u[0]], u]))) if K else np.zeros(0)
    MJ = np.convolve(J, mmax)[:K]
    return d * (lag * mmax + MJ)


#: the sampling period of the case in progress (one case at a time)
_H = [0.02]


def _first_detection(params, win, grid, noise, zb, uncertainty, eta_b, statuses):
    """(n_att, detail) of the first window inconsistent with every explanation, or (None, detail) within t_max.

    The verdict is monotone in the window (more data, fewer explanations): exponential search, then bisection.
    A window whose verdict is undecided counts as not (yet) detected: the delay stays an upper bound.
    """
    n_max = grid.n_post
    last_v, last_d = _decide(params, win, n_max, noise, zb, uncertainty, eta_b, statuses)
    if last_v is not True:
        return None, {"at_t_max": last_v, **last_d}
    lo, hi = 0, None  # lo: largest n known not detected (0: none); hi: smallest known detected
    n = 1
    while n < n_max:
        v, _ = _decide(params, win, n, noise, zb, uncertainty, eta_b, statuses)
        if v is True:
            hi = n
            break
        lo = n
        n *= 2
    if hi is None:
        hi = n_max
    while hi - lo > 1:
        mid = (lo + hi) // 2
        v, _ = _decide(params, win, mid, noise, zb, uncertainty, eta_b, statuses)
        if v is True:
            hi = mid
        else:
            lo = mid
    return hi, {}


@dataclass(frozen=True)
class LimitResult:
    """The information limit of one step attack (see :func:`limit`)."""

    direction: str
    size: float
    uncertainty: str
    detectable: bool | None  #: on the grid within t_max: True, False (explained at t_max), None (undecided)
    guaranteed_delay: float | None  #: s after the onset, worst-case noise; None: not within t_max
    typical_delay: dict | None  #: {"median", "min", "max", "detected", "seeds"} over seeded campaign noise
    exact: dict | None  #: the continuous-time verdict where one exists (closed_form_measurement, u_prev)
    solver: dict = field(default_factory=dict)  #: Clarabel statuses of every LP solved, counted
    grid: dict = field(default_factory=dict)
    detail: dict = field(default_factory=dict)

    def row(self) -> dict:
        """One row of the limit table (JSON)."""
        return {"attack": self.direction, "size": self.size, "unit": UNITS[self.direction],
                "uncertainty": self.uncertainty, "detectable": self.detectable,
                "guaranteed_delay_s": self.guaranteed_delay, "typical_delay_s": self.typical_delay,
                "exact": self.exact, "solver": self.solver}


def limit(params, direction: str, size: float, uncertainty: str = "paper", grid: Grid = Grid(),
          drive: Drive = Drive(), seeds=(), noise_level: float = 1.0, truth_ratio: float | None = None,
          shape: str = "step") -> LimitResult:
    """The information limit of a step of ``size`` on ``direction`` beginning at ``drive.t_onset``.

    Returns detectable? (any zero-false-alarm detector, worst-case noise and uncertainty, on the grid's
    samples within grid.t_max), the guaranteed delay (the first sample after the onset at which the data
    cannot be healthy, worst case; an upper bound for 10 kHz data) and, with ``seeds``, the typical delay
    (the same for seeded noise uniform at ``noise_level`` * zeta_bar, Table 1's true leader).  ``truth_ratio``:
    the true leader's time constant is tau_hat / truth_ratio (default params.r_tau: Table 1's tau_{i-1}).
    ``shape`` "ramp": the attack grows at ``size`` per second from the onset instead (no exact verdict).
    ``grid.t_pre = 0`` puts the onset at the start of the data: a bias present from the start.
    Every LP's Clarabel status is counted in ``solver`` (all "Solved" unless something failed).
    """
    if uncertainty not in UNCERTAINTY:
        raise ParameterError(f"uncertainty must be one of {list(UNCERTAINTY)}; got {uncertainty!r}")
    if not 0 <= noise_level <= 1:
        raise ParameterError(f"noise_level must be in [0, 1] (a fraction of zeta_bar); got {noise_level!r}")
    zeta, eta = _bounds(params)
    _H[0] = grid.h
    r_true = float(params.r_tau) if truth_ratio is None else float(truth_ratio)
    statuses: dict[str, int] = {}
    # worst case: the truth is the model's own leader (paper: eta~ = 0, the explanation gets 2 eta_bar) or
    # Table 1's (structured); noise enters as the difference set 2 zeta_bar
    win = _window(params, grid, drive, direction, size, 1.0 if uncertainty == "paper" else r_true, shape)
    n_det, det = _first_detection(params, win, grid, None, 2 * zeta, uncertainty, 2 * eta, statuses)
    detectable = True if n_det is not None else (False if det.get("at_t_max") is False else None)
    gdelay = None if n_det is None else round((n_det - 1) * grid.h, 12)
    typical = None
    if seeds:
        win_t = _window(params, grid, drive, direction, size, r_true, shape)
        delays = []
        for s in seeds:
            rng = np.random.default_rng(int(s))
            noise = noise_level * zeta * (2 * rng.random((win_t.x_true.shape[0], len(_OUT))) - 1)
            n_t, _ = _first_detection(params, win_t, grid, noise, zeta, uncertainty, eta, statuses)
            delays.append(None if n_t is None else round((n_t - 1) * grid.h, 12))
        got = [d for d in delays if d is not None]
        typical = {"seeds": list(seeds), "delays_s": delays, "detected": len(got),
                   "median": float(np.median(got)) if got else None, "min": min(got) if got else None,
                   "max": max(got) if got else None}
    return LimitResult(direction=direction, size=float(size), uncertainty=uncertainty, detectable=detectable,
                       guaranteed_delay=gdelay, typical_delay=typical,
                       exact=exact_verdict(params, direction, size, uncertainty) if shape == "step" and grid.t_pre > 0
                       else None,
                       solver=statuses, grid={"h": grid.h, "t_pre": grid.t_pre, "t_max": grid.t_max},
                       detail=det)


# ---------------------------------------------------------------------------------------------------------
# exact arguments (continuous time, any sampling rate)


def offset_channels(params) -> tuple[str, ...]:
    """The measurements a constant offset of which is another initial state: e_j = C x_c with O A x_c = 0.

    Exact (sympy): the free response from x_c keeps C x constant (C A^k x_c = 0 for k >= 1).  For the two-car
    model: gap (x_c = e_{p_{i-1}}) and v (x_c = e_v + e_{v_{i-1}}: both cars faster, the gap unchanged);
    not rel_speed (the gap would drift) nor a (car i's acceleration decays to its input).
    """
    import sympy as sp

    A, _, _, C = _exact_model(params)
    n = A.shape[0]
    obs = sp.Matrix.vstack(*[C * A ** k for k in range(n)])
    out = []
    for j, name in enumerate(_OUT):
        M = sp.Matrix.vstack(C, obs * A)
        rhs = sp.Matrix([1 if i == j else 0 for i in range(C.shape[0])] + [0] * (obs.shape[0]))
        if sp.Matrix.hstack(M, rhs).rank() == M.rank():
            out.append(name)
    return tuple(out)


def closed_form_measurement(params, direction: str, size) -> dict:
    """A step on one measurement, worst-case noise, continuous time, windows long before and after the onset.

    * |size| <= 2 zeta_bar_j: undetectable.  The true noise zeta_j = -size/2 after the onset (+size/2 before)
      gives data equal to a healthy world with the constant noise +size/2.
    * For a channel of :func:`offset_channels` (gap, v), undetectable up to |size| <= 4 zeta_bar_j: the true
      noise +size/4 -> -size/4 and a healthy world offset by size/2 (another initial state x_c) whose noise
      jumps -size/4 -> +size/4 give the same data (both noises admissible; the healthy noise may jump too).
    * |size| > 4 zeta_bar_j: detectable at the onset (delay 0+ at any rate): every explanation's C x' is
      continuous, so the healthy noise would have to jump by more than size - 2 zeta_bar_j > 2 zeta_bar_j.
    * Between, for rel_speed and a: detectable with a finite delay (the residual offset >= size - 2 zeta_bar_j
      persists and no healthy state can carry it: the gap drifts, car i's acceleration decays); the LP gives it.

    Exact: the comparisons are of Rationals.  The "twice the noise bound" of a common statement is the threshold
    only where no state can take the offset; for gap and v it is four times.
    """
    import sympy as sp

    j = _OUT.index(direction)
    zb = params.exact("zeta_bar")[j]
    offset = direction in offset_channels(params)
    lo = 2 * zb
    hi = 4 * zb
    s = abs(sp.Rational(repr(float(size))))
    if s > hi:
        v, delay = True, "0+"
    elif s <= (hi if offset else lo):
        v, delay = False, None
    else:
        v, delay = True, "finite (LP)"
    return {"detectable": v, "delay": delay, "undetectable_up_to": float(hi if offset else lo),
            "instant_above": float(hi), "offset_channel": offset,
            "argument": (f"{'an offset is another initial state: ' if offset else ''}undetectable up to "
                         f"{'4' if offset else '2'} zeta_bar[{direction}] = {float(hi if offset else lo):g} "
                         f"{UNITS[direction]}, at the onset above 4 zeta_bar = {float(hi):g}")}


def exact_verdict(params, direction: str, size, uncertainty: str) -> dict | None:
    """The continuous-time verdict where an exact argument exists, else None.

    Measurements: :func:`closed_form_measurement` (both uncertainty models: the argument uses the noise alone).
    u_prev, paper's model: F = -E, so Delta u enters a_{i-1}' exactly as -eta~ does; a step of |size| <= 2
    eta_bar is explained by eta~ = +size/2 in the attacked world and -size/2 in a healthy one (same data for
    every initial state and noise): undetectable at any rate.  Larger: not decided by this argument (the LP).
    """
    import sympy as sp

    if direction != "u_prev":
        return closed_form_measurement(params, direction, size)
    if uncertainty == "paper":
        bound = 2 * params.exact("eta_tilde_bar")
        s = sp.Rational(repr(float(size)))
        if abs(s) <= bound:
            return {"detectable": False, "threshold": float(bound),
                    "argument": f"F = -E: |Delta u| <= 2 eta_bar = {float(bound):g} m/s^2 is an eta~ step"}
        return {"detectable": None, "threshold": float(bound), "argument": "above 2 eta_bar: decided by the LP"}
    return None


# ---------------------------------------------------------------------------------------------------------
# the table


#: the step sizes of the campaign (examples/campaign_paper.toml, one [[attack]] class "step" per channel; a test
#: checks they agree) and the target sizes a deployed alarm is asked to detect
CAMPAIGN_SIZES = {"u_prev": (0.25, 0.5, 1.0, 2.0), "gap": (0.5, 1.0, 2.0, 5.0), "rel_speed": (0.1, 0.25, 0.5, 1.0),
                  "v": (0.05, 0.1, 0.25, 0.5), "a": (0.1, 0.25, 0.5, 1.0)}
TARGET_SIZES = {"u_prev": 1.0, "gap": 2.0, "rel_speed": 0.5, "v": 0.5, "a": 1.0}
#: the seeds of the typical delay
SEEDS = (1, 2, 3, 4, 5)


def limit_table(params, grid: Grid = QUICK_GRID, seeds=SEEDS, sizes=None, uncertainties=UNCERTAINTY,
                drive: Drive = Drive(), progress=None) -> list[dict]:
    """Rows attack | size | detectable? | guaranteed delay | typical delay for every uncertainty model and size.

    ``sizes``: {direction: sizes} (default :data:`CAMPAIGN_SIZES`, the targets among them marked "target").
    """
    sizes = CAMPAIGN_SIZES if sizes is None else sizes
    rows = []
    for unc in uncertainties:
        for d in DIRECTIONS:
            for s in sizes.get(d, ()):
                r = limit(params, d, s, unc, grid=grid, drive=drive, seeds=seeds)
                row = r.row()
                row["target"] = TARGET_SIZES.get(d) == s
                rows.append(row)
                if progress:
                    progress(row)
    return rows


def undetectable_classes(params, grid: Grid = QUICK_GRID) -> list[dict]:
    """The attacks no zero-false-alarm detector can see, each with its argument and, where one applies, the LP's
    verdict on an instance (worst-case noise; both uncertainty models unless said)."""
    zeta = dict(zip(_OUT, (float(x) for x in params.zeta_bar)))
    eta = float(params.eta_tilde_bar)
    offs = offset_channels(params)
    start = Grid(h=grid.h, t_pre=0.0, t_max=grid.t_max)
    out = []

    def lp(direction, size, unc, g=grid, shape="step"):
        r = limit(params, direction, size, unc, grid=g, shape=shape)
        return {"uncertainty": unc, "attack": direction, "size": size, "shape": shape, "detectable": r.detectable,
                "guaranteed_delay_s": r.guaranteed_delay, "solver": r.solver, "t_pre": g.t_pre, "t_max": g.t_max}

    for ch in offs:
        out.append({"class": f"bias on {ch} present from the start", "sizes": "any",
                    "argument": f"a constant offset of {ch} is another initial state (offset_channels)",
                    "instances": [lp(ch, 40 * zeta[ch], u, start) for u in UNCERTAINTY]})
    for ch in _OUT:
        k = 4 if ch in offs else 2
        out.append({"class": f"step on {ch} mid-drive", "sizes": f"|size| <= {k} zeta_bar = {k * zeta[ch]:g} "
                    f"{UNITS[ch]}", "argument": closed_form_measurement(params, ch, k * zeta[ch])["argument"],
                    "instances": [lp(ch, 0.95 * k * zeta[ch], u) for u in UNCERTAINTY]})
    out.append({"class": "step on u_prev (paper's uncertainty model)",
                "sizes": f"|size| <= 2 eta_bar = {2 * eta:g} m/s^2",
                "argument": "F = -E: the step is an eta~ step of the same size (exact_verdict)",
                "instances": [lp("u_prev", 2 * eta, "paper")]})
    out.append(_v2v_hold_class(params))
    out.append({"class": "ramp on gap mid-drive (paper's uncertainty model)",
                "sizes": f"|rate| <= 2 zeta_bar[rel_speed] = {2 * zeta['rel_speed']:g} m/s",
                "argument": "a healthy leader that drifts away: eta~ moves v_{i-1} by the rate, which the rel_speed "
                            "noise band hides; the gap then grows without bound (the structured model pins the "
                            "leader's acceleration: detected)",
                "instances": [lp("gap", 0.9 * 2 * zeta["rel_speed"], u, shape="ramp") for u in UNCERTAINTY]})
    out.append({"class": "gap and rel_speed moved together as a leader trajectory (paper's uncertainty model)",
                "sizes": "(s, ds/dt) with |tau_hat s^(3) + s^(2)| <= 2 eta_bar",
                "argument": "exactly a healthy leader driven by another admissible eta~ (the stealthy class of "
                            "Sec. VI in the noise-free limit); not an LP instance here"})
    out.append({"class": "shift of both absolute positions", "sizes": "any",
                "argument": "p_{i-1} and p_i are not measured: a common shift is unobservable (and harmless)"})
    return out


def _v2v_hold_class(params) -> dict:
    """The u_prev steps a V2V hold hides (proofs/v2v_hold.py), with the witness of each campaign size below the
    bound (both uncertainty models: the leader is the same in both worlds)."""
    from platoon_smo.proofs import v2v_hold

    up = v2v_hold.hidden_up_to()
    inst = []
    for s in CAMPAIGN_SIZES["u_prev"]:
        v = v2v_hold.verdict(params, s)
        inst.append({"uncertainty": "both", "attack": "u_prev", "size": s, "shape": "step, V2V held",
                     "detectable": v["detectable"],  # the witness's noise ratio to 3 digits (it comes from an LP)
                     "ratio": None if v["ratio"] is None else float(f"{v['ratio']:.3g}"),
                     "on_orbit": v["orbit_error"] is not None and v["orbit_error"] <= v2v_hold.ORBIT_TOL,
                     "t_pre": float(v2v_hold.V2V_PERIOD), "t_max": None})
    return {"class": f"step on u_prev under a V2V hold ({1 / float(v2v_hold.V2V_PERIOD):g} Hz messages, "
                     f"|du_(i-1)/dt| <= {float(v2v_hold.JERK_BOUND):g} m/s^3)",
            "sizes": f"|size| < J T / 4 = {float(up):g} m/s^2",
            "argument": v2v_hold.argument() + "; the witness: an LP over the dips of the "
                        "first periods, then a periodic orbit, re-simulated inside the noise",
            "instances": inst}


def healthy_witness(params, direction: str, size: float, uncertainty: str = "paper", grid: Grid = QUICK_GRID,
                    r_tau: float | None = None, shape: str = "step") -> dict:
    """A healthy world that explains the attacked data (worst-case noise) over the whole window, replayed.

    Solves the LP without the non-held box (eta~ held per sample: a real signal) and, for the structured model,
    at the leader rate ``r_tau`` (default Table 1's), then re-simulates the explanation from its x'_0 and eta~
    alone and returns ``max_ratio`` = max_k,j |C x_k + attack_k - C x'_k|_j / (2 zeta_bar_j): <= 1 means
    that healthy world (initial state x'_0, eta~, noise within zeta_bar) produces the attacked data.
    """
    zeta, eta = _bounds(params)
    r = float(params.r_tau) if r_tau is None else float(r_tau)
    win = _window(params, grid, Drive(), direction, size, 1.0 if uncertainty == "paper" else float(params.r_tau),
                  shape)
    dm = discrete_model(params, grid.h, 1.0 if uncertainty == "paper" else r)
    ex = Explanation(dm, eta_bound=2 * eta if uncertainty == "paper" else 0.0)
    rho, status, xp, eta_seq = explain_margin(win.x_true, win.attack, win.u_recv, 2 * zeta, ex, want_witness=True)
    if xp is None:
        return {"rho": rho, "status": status, "max_ratio": None}
    Xr = np.empty_like(win.x_true)
    Xr[0] = xp[0]
    for k in range(len(win.u_recv)):
        Xr[k + 1] = dm.Phi @ Xr[k] + dm.Gu * win.u_recv[k] + dm.Ge * eta_seq[k]
    resid = win.x_true @ dm.C.T + win.attack - Xr @ dm.C.T
    ratio = float(np.max(np.abs(resid) / (2 * zeta)))
    return {"rho": rho, "status": status, "max_ratio": ratio, "max_eta": float(np.max(np.abs(eta_seq), initial=0.0)),
            "eta_bound": 2 * eta if uncertainty == "paper" else 0.0}


# ---------------------------------------------------------------------------------------------------------
# the claims.json section (cached: the full table is ~1 minute of LPs)

#: bump when a change of this module changes the section (the cache key holds it)
LIMIT_VERSION = 3
#: the committed section for Table 1 (``python -m platoon_smo.proofs.limit --write-cache`` rewrites it)
CACHE_NAME = "limit_table1.json"


def _cache_key(params, grid: Grid, seeds) -> dict:
    from platoon_smo.designer.params import params_sha256

    return {"version": LIMIT_VERSION, "params_sha256": params_sha256(params),
            "grid": {"h": grid.h, "t_pre": grid.t_pre, "t_max": grid.t_max}, "seeds": list(seeds)}


def _findings(rows: list[dict], params) -> list[str]:
    """Sentences read from the rows (generated)."""
    out = []
    by = {(r["uncertainty"], r["attack"], r["size"]): r for r in rows}
    eta2 = 2 * float(params.eta_tilde_bar)
    up = [r for r in rows if r["attack"] == "u_prev" and r["uncertainty"] == "paper"]
    hidden = [r["size"] for r in up if r["detectable"] is False]
    if hidden:
        out.append(f"Paper's uncertainty model: no zero-false-alarm detector can see a u_prev step of "
                   f"{', '.join(f'{s:.4g}' for s in hidden)} m/s^2 under the worst case (F = -E: a step of at most "
                   f"2 eta_bar = {eta2:.4g} m/s^2 is an eta~ step; every campaign size is within it).")
    st = [r for r in rows if r["attack"] == "u_prev" and r["uncertainty"] == "structured" and r["detectable"]]
    if st:
        out.append("Structured model (unknown constant tau_{i-1}): every u_prev step tried is detectable; guaranteed "
                   "delay " + ", ".join(f"{r['guaranteed_delay_s']:.4g} s at {r['size']:.4g}" for r in st)
                   + " m/s^2 (on the cruise drive the leader's acceleration is pinned to its received input).")
    from platoon_smo.proofs import v2v_hold

    up = float(v2v_hold.hidden_up_to())
    if TARGET_SIZES["u_prev"] < up:
        out.append(f"Target u_prev >= {TARGET_SIZES['u_prev']:.4g} m/s^2 with V2V messages at "
                   f"{1 / float(v2v_hold.V2V_PERIOD):g} Hz held between them: not detectable by any zero-false-alarm "
                   f"detector while the true u_(i-1) may move at {float(v2v_hold.JERK_BOUND):g} m/s^3 between "
                   f"messages (a step of less than J T / 4 = {up:.4g} m/s^2 is a healthy u_(i-1) that dips between "
                   f"them); the rows above assume u_(i-1) received at every sample.")
    for d, s in TARGET_SIZES.items():
        for unc in UNCERTAINTY:
            r = by.get((unc, d, s))
            if r is not None and r["detectable"] is False:
                out.append(f"Target {d} >= {s:.4g} {UNITS[d]} ({unc} model): not detectable under worst-case noise "
                           f"({(r.get('exact') or {}).get('argument', 'LP')}); a guarantee is impossible there, "
                           f"only a statistical detection (typical delay "
                           f"{_typ_text(r['typical_delay_s'])}).")
    return out


def _typ_text(t) -> str:
    if not t:
        return "n/a"
    if t["median"] is None:
        return f"none of {len(t['seeds'])} seeds"
    return f"{t['median']:.4g} s [{t['min']:.4g}, {t['max']:.4g}], {t['detected']} of {len(t['seeds'])} seeds"


def compute_section(params, grid: Grid = QUICK_GRID, seeds=SEEDS, progress=None) -> dict:
    """The "information_limit" section of claims.json, computed (about a minute for Table 1)."""
    from platoon_smo.common.numbers import REPORT_SIG, round_floats

    try:
        _exact_model(params)
    except ParameterError as exc:
        return {"applicable": False, "reason": str(exc)}
    rows = limit_table(params, grid=grid, seeds=seeds, progress=progress)
    sec = {
        "applicable": True,
        "key": _cache_key(params, grid, seeds),
        "method": ("set membership over a window: a step is detectable once no healthy explanation (some "
                   "initial state, |zeta_j| <= zeta_bar_j, the leader's admissible uncertainty) fits the data; "
                   "worst case by the difference sets (2 zeta_bar, 2 eta_bar); an LP per window (Clarabel, status "
                   "counted per row); the structured model's r_tau interval by bisection with a certified "
                   "sensitivity bound per cell (proofs/limit.py)"),
        "discretisation": (f"data at h = {grid.h:.4g} s from {grid.t_pre:.4g} s before the onset to {grid.t_max:.4g} s "
                           "after; a detector reading the 1e-4 s samples reads these, so every delay is an upper "
                           "bound for 10 kHz data; an 'undetectable' verdict holds for this grid and window, and at "
                           "any rate where an exact argument ('exact') says so. Exact model (sympy), exp(A h) at 40 "
                           "digits rounded once; non-held eta~ admitted as an outer box"),
        "drive": "cruise: the leader's u_{i-1} = 0 (the paper's constant speed), onset at 10 s",
        "typical": (f"noise uniform on [-zeta_bar, zeta_bar] (the campaign's distribution at its bound), a fresh "
                    f"value every sample, seeds {list(seeds)}; Table 1's true leader (tau_{{i-1}} = "
                    f"{float(params.tau_prev):.4g} s)"),
        "assumptions": [f"structured model: |u_{{i-1}} - a_{{i-1}}| <= {LEADER_LAG_BOUND:.4g} m/s^2 at the window's "
                        "start (used only to clear cells of r_tau)",
                        "car i's own dynamics exact and its input known (it cancels)"],
        "offset_channels": list(offset_channels(params)),
        "rows": rows,
        "undetectable": undetectable_classes(params, grid),
    }
    sec["findings"] = _findings(rows, params)
    return round_floats(sec, REPORT_SIG)


def lookup_cached(params, grid: Grid = QUICK_GRID, seeds=SEEDS) -> tuple[dict | None, str]:
    """(the committed table of ``proofs/data/``, "") when it was made for these parameters, grid and seeds;
    else (None, why not: missing, unreadable, or made for other parameters).  Nothing is computed."""
    import json
    from importlib import resources

    where = f"proofs/data/{CACHE_NAME}"
    try:
        cached = json.loads((resources.files("platoon_smo.proofs") / "data" / CACHE_NAME).read_text())
    except OSError as exc:
        return None, f"the committed limit table {where} cannot be read ({exc.strerror or exc})"
    except ValueError as exc:
        return None, f"the committed limit table {where} is not valid JSON ({exc})"
    if not isinstance(cached, dict) or not isinstance(cached.get("rows"), list):
        return None, f"the committed limit table {where} is not a limit section (no rows)"
    if cached.get("key") != _cache_key(params, grid, seeds):
        return None, f"the committed limit table {where} is for other parameters, grid or seeds"
    return cached, ""


def cached_section(params, grid: Grid = QUICK_GRID, seeds=SEEDS) -> dict | None:
    """The committed table (``proofs/data/``) when it was made for these parameters, grid and seeds; else None
    (nothing is computed: for readers, such as the campaign's report, that must not spend a minute of LPs)."""
    return lookup_cached(params, grid, seeds)[0]


def information_limit_section(params, grid: Grid = QUICK_GRID, seeds=SEEDS) -> dict:
    """The section of claims.json: the committed cache when its key matches (parameters, grid, seeds, version),
    else computed with a progress line per row on stderr."""
    import sys

    try:
        _exact_model(params)
    except ParameterError as exc:
        return {"applicable": False, "reason": str(exc)}
    cached = cached_section(params, grid, seeds)
    if cached is not None:
        return cached
    print("information limit: no cached table for these parameters; computing it (about a minute of LPs)",
          file=sys.stderr, flush=True)
    return compute_section(params, grid, seeds, progress=lambda r: print(
        f"  limit {r['uncertainty']} {r['attack']} {r['size']:.4g}: detectable {r['detectable']}", file=sys.stderr,
        flush=True))


def _yes(x) -> str:
    """A verdict cell: yes, **no**, or undecided (the grid's outer and inner LPs disagree)."""
    return "undecided" if x is None else _cell(x)


def _cell(x) -> str:
    if x is None:
        return "n/a"
    if isinstance(x, bool):
        return "yes" if x else "**no**"
    if isinstance(x, float):
        return f"{x:.4g}"
    return str(x).replace("|", "\\|")


def limit_markdown(sec: dict) -> list[str]:
    """The "Information limit" section of claims.md."""
    L = ["", '<a id="information-limit"></a>', "", "## Information limit", ""]
    if not sec.get("applicable", False):
        return L + [f"Not computed: {sec.get('reason', 'not applicable')}."]
    L += ["What ANY detector with zero false alarms can see of a step attack that begins mid-drive, and how soon: "
          "the yardstick of an alarm. " + sec["method"] + ".", "",
          f"*Discretisation.* {sec['discretisation']}.", "", f"*Drive.* {sec['drive']}. *Typical delay.* "
          f"{sec['typical']}.", "", "*Assumptions.* " + "; ".join(sec["assumptions"]) + ".", ""]
    for f in sec["findings"]:
        L.append(f"- {f}")
    for unc in UNCERTAINTY:
        title = {"paper": "paper's model: arbitrary |eta~| <= eta_bar",
                 "structured": "structured model: unknown constant tau_{i-1} in the r_tau interval"}[unc]
        L += ["", f"**{title}**", "",
              "| attack | size | detectable? | guaranteed delay [s] | typical delay [s] median [min, max] (detected) "
              "| exact argument | LPs (status) |", "|---|---|---|---|---|---|---|"]
        for r in sec["rows"]:
            if r["uncertainty"] != unc:
                continue
            t = r["typical_delay_s"]
            typ = "n/a" if not t else ("none" if t["median"] is None else
                                       f"{t['median']:.4g} [{t['min']:.4g}, {t['max']:.4g}] ({t['detected']}/"
                                       f"{len(t['seeds'])})")
            ex = (r.get("exact") or {}).get("argument", "")
            st = ", ".join(f"{v} {k}" for k, v in sorted(r["solver"].items()))
            size = f"{r['size']:.4g} {r['unit']}" + (" (target)" if r.get("target") else "")
            L.append(f"| {r['attack']} | {size} | {_yes(r['detectable'])} | {_cell(r['guaranteed_delay_s'])} | "
                     f"{typ} | {_cell(ex)} | {st} |")
    L += ["", "**Attacks no detector can see** (worst-case noise)", "",
          "| class | sizes | why | LP instance |", "|---|---|---|---|"]
    for c in sec["undetectable"]:
        inst = "; ".join(_instance_text(i) for i in c.get("instances", [])) or "n/a"
        L.append(f"| {_cell(c['class'])} | {_cell(c['sizes'])} | {_cell(c['argument'])} | {inst} |")
    return L


def _instance_text(i: dict) -> str:
    """One LP instance of an undetectable class: its verdict, and for a re-simulated witness its noise ratio."""
    if "ratio" in i:
        w = "no witness" if i["ratio"] is None else f"witness at {i['ratio']:.3g} of the noise bound"
        return f"{i['attack']} {i['shape']} {i['size']:.4g}: detectable {_yes(i['detectable'])} ({w})"
    return (f"{i['uncertainty']}: {i['attack']} {i['shape']} {i['size']:.4g}, t_pre {i['t_pre']:.4g} s: "
            f"detectable {_yes(i['detectable'])}")


def main(argv=None) -> int:
    """``python -m platoon_smo.proofs.limit --write-cache``: recompute Table 1's section into proofs/data."""
    import argparse
    from pathlib import Path

    from platoon_smo.common.io import write_json
    from platoon_smo.designer.params import load_params

    ap = argparse.ArgumentParser(description="the information limit's table for Table 1")
    ap.add_argument("--write-cache", action="store_true", help="rewrite proofs/data/" + CACHE_NAME)
    args = ap.parse_args(argv)
    sec = compute_section(load_params(), progress=lambda r: print(
        f"{r['uncertainty']} {r['attack']} {r['size']:.4g}: {r['detectable']} {r['guaranteed_delay_s']}", flush=True))
    if args.write_cache:
        write_json(Path(__file__).resolve().parent / "data" / CACHE_NAME, sec)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
