"""Finite-memory parity residuals: a certified alarm for the attack directions the SMO cannot see.

Each residual is a linear functional of a sliding window of the measurements and of the known inputs
(u_i and the received u_{i-1}) that cancels the unknown state exactly, so its healthy value is a sum of
noise, uncertainty and input-holding terms over a window of finite length, bounded for all time by the
exact L1 gains of those terms (nothing integrates forever).

Sampling.  The bundle runs at dt.  The residual works on *blocks* of D consecutive bundle samples (a
residual period Ts = D dt, e.g. 10 ms): per block it keeps the block mean of the measurements y~ and the
exact effect of the block's inputs (held over each dt, as the bundle's own step assumes) on the state at
the block's end (delta_x) and on the block mean (delta_y).  A window is N blocks.  With X_n the (reduced)
state at the start of block n::

    X_{n+1} = Phi_D X_n + delta_x_n,      ybar_n - c = Cbar X_n + delta_y_n + zeta_n

and the residual::

    r = sum_n w_n (ybar_n - c - delta_y_n) - sum_n v_n delta_x_n,    v_j = sum_{n>j} w_n Cbar Phi_D^{n-1-j}

equals sum_n w_n Cbar Phi_D^n X_0 + (noise, uncertainty) terms; ``W O = 0`` (O the window's observability
matrix, rows Cbar Phi_D^n) cancels the state exactly.

Exactness.  The state is the observable part of the paper's model (:func:`reduced_model`, exact over QQ).
Phi_dt = e^{A dt} and the held-input matrix have entries in QQ[xi, psi], xi = e^{-dt/tau_i},
psi = e^{-dt/tau_hat_{i-1}} (the only exponentials of the model).  The LP's W, rounded, keeps all entries but
nx well-conditioned ones (:func:`dependent_rows`), which are solved from the others: W_dep = -W_free O_free
O_dep^{-1} makes W O = 0 an identity of rational functions of (xi, psi), so it holds at the actual values.
The deployed coefficients are that construction evaluated with mpmath (:data:`MP_DPS` digits) and rounded
once to doubles (no LAPACK in a generated constant); the test suite runs the same construction in the exact
field QQ(xi, psi) at a small window and checks that the residual of a healthy noise-free trajectory is 0 for
a symbolic initial state.

Threshold (for all time), per residual::

    thr = sum_{n,c} |w_{n,c}| zeta_bar_c                                   (noise, exact L1)
        + sum_j G_j (eta_j + jump_prev) + G_own jump_own + roundoff         (uncertainty, input holding)

G_j is the L1 norm over block j of the residual's kernel for an input on the u_{i-1} channel (which is
where eta~ enters: E = B_hat_{i-1}, and F = -E, so a u_{i-1} attack enters like -eta~): the sum over the
block's dt-intervals of |integral of the kernel| plus dt^2 sup|kernel'| per interval (a sign change inside
an interval costs at most that).  eta_j bounds |eta~| over block j:

- ``paper``: eta_j = eta_bar (ass:bound, any |eta~| <= eta_bar);
- ``structured`` (default): eta~ = (r_tau - 1)(u_{i-1} - a_{i-1}) with r_tau in ``r_tau_bounds``, and
  a_{i-1} the leader's lag of u_{i-1} (time constant tau_{i-1} = tau_hat / r_tau <= tau_max), so over the
  block |u_{i-1} - a_{i-1}| <= range of u_{i-1} over the block and the T_mem before it
  + e^{-T_mem / tau_max} (max |u_{i-1}| + a_max); eta_j = min(eta_bar, delta_bar that bound), with
  delta_bar = max |r_tau - 1|.  Computed from the received u_{i-1} (the healthy hypothesis).

Input holding: between two bundle samples the applied input may differ from the held sample by at most
``jump`` (|du/dt| <= J: jump = J dt; a V2V message held for T_hold needs J T_hold).  The bundle's lost-message
bridging (smo_policy.c, cfg.n_bridge) makes that hold explicit: with ``age`` the samples since u_{i-1} last
changed value (a NaN predicted by the last value and a bit-identical repeat alike, at most cfg.n_age: 0 by
default, when every u_{i-1} is taken as fresh), the
applied u_{i-1} is within J dt (1 + age) of the value used, so the C adds G_j J dt age_max_j per block j to
the constant threshold (age_max_j the largest age in the block) and widens the block's u_{i-1} range by
J dt age for the structured eta_j; at age 0 (a u_{i-1} that changes every sample) the threshold is the
formula above.

Measurement holding (smo_residual.c ``smo_res_hold_bounds``): a sensor held between its updates (radar
10-25 Hz, CAN 50-100 Hz at the bundle's 10 kHz) is admissible noise plus the change of the true output since
the update.  With age_c the samples since y~_c last changed value (a bit-identical repeat is a held value; its
age is the cap T_mem until the channel has changed once after a reset), the block mean's holding error is at most
h_{n,c} = R_c dt (sum of the block's ages) / D, R_c a bound of |dy_c/dt| over the memory from the data under the
healthy model: |a_i| <= max |a~| + zeta_a + R_a agemax_a dt (capped at a_max), R_a = |u_i - a_i| / tau_i with
|u_i - a_i| bounded like |u_{i-1} - a_{i-1}| above but from the own u_i and tau_i (exact), |a_{i-1}| <=
max |u_{i-1}| + its lag bound (capped at a_max); R_v = |a_i|, R_rs = |a_{i-1}| + |a_i|, R_gap = max |rel_speed~| +
zeta_rs + R_rs agemax_rs dt.  The threshold adds sum_{n,c} |w_{n,c}| h_{n,c}: 0 for fresh samples (every one new),
so the formula above is unchanged for them.  Without the term a hard brake with CAN at 50 Hz raises false alarms
on the a residual (tests/codegen/test_residual_hold.py); with it the residuals keep their steps (a 1 m/s^2 u_prev
step on radar 20 Hz / CAN 100 Hz / V2V 10 Hz data: alarmed 0.66 s after the onset).

Each residual is designed by an LP (cvxpy + Clarabel, status checked) for one attack direction (a step on
u_prev, gap, rel_speed, v or a): maximal response to a unit step present in the last ``lag`` blocks,
subject to W O = 0 and (design) threshold <= 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import mpmath as mp
import numpy as np
import sympy as sp

from platoon_smo.common.errors import ParameterError
from platoon_smo.proofs.v2v_hold import JERK_BOUND

__all__ = ["ReducedModel", "reduced_model", "Discretisation", "discretise", "Window", "window", "ResidualDesign",
           "design_residual", "design_all", "DIRECTIONS", "DEFAULT_TARGETS", "MP_DPS", "residual_of_trajectory",
           "ResidualBank", "full_model", "cancel_dependent",
           "dependent_rows", "finish_design", "Target", "residual_files", "residual_readme", "BLOCK_S", "block_samples",
           "longest_window_s"]

#: working precision of the deployed coefficients [decimal digits]; each constant is rounded to a double once
MP_DPS = 40

#: attack directions: name -> ("input", column of u_a) or ("output", the measurement's name in the model)
DIRECTIONS = {"u_prev": ("input", 0), "gap": ("output", "gap"), "rel_speed": ("output", "rel_speed"),
              "v": ("output", "v"), "a": ("output", "a")}


def _direction(rm: ReducedModel, direction: str) -> tuple[str, int]:
    """(kind, index): the u_a column, or the channel of y~ of the named measurement in this model."""
    kind, where = DIRECTIONS[direction]
    if kind == "input":
        return kind, where
    if where not in rm.outputs:
        raise ParameterError(f"attack direction {direction!r} needs the measurement {where!r}; the model measures "
                             f"{list(rm.outputs)}")
    return kind, rm.outputs.index(where)


@dataclass(frozen=True)
class Target:
    """The design point of one residual: window N blocks, response maximised for a step in the last ``lag`` blocks."""

    direction: str  #: attack direction (key of DIRECTIONS)
    n_blocks: int  #: window length N [blocks]
    lag: int  #: the response is maximised for a step present in the last L blocks, for every L in [lag, lag_hi]
    lag_hi: int  #: (the alarm then lasts from lag to lag_hi blocks after the onset)
    eta_nominal: float = 0.01  #: |eta~| assumed by the design LP (the deployed threshold uses the online bound)


#: the default bank at Ts = 10 ms (residual windows 0.3 to 2 s)
DEFAULT_TARGETS = (Target("u_prev", 150, 70, 149), Target("gap", 100, 10, 99), Target("rel_speed", 200, 150, 199),
                   Target("v", 40, 10, 39), Target("a", 30, 5, 29))


#: the residual period Ts [s]: a block is the bundle samples of 10 ms
BLOCK_S = 0.01


def block_samples(dt: float) -> int:
    """Bundle samples per residual block, D = round(BLOCK_S / dt) (at least 1)."""
    return max(1, round(BLOCK_S / float(dt)))


def longest_window_s(dt: float, targets=DEFAULT_TARGETS) -> float:
    """The longest residual window [s] at the bundle's dt: the time a residual needs to re-arm after a gap."""
    return max(t.n_blocks for t in targets) * block_samples(dt) * float(dt)


# ---- the model --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ReducedModel:
    """The observable part of the paper's model at the parameters, exact over QQ: x_r = R x~."""

    R: sp.Matrix  #: (r, n0) rows spanning the observable subspace's dual (x_r = R x~)
    A: sp.Matrix  #: A_r with R A_hat = A_r R
    B: sp.Matrix  #: B_r = R B_hat (columns u_prev, u)
    E: sp.Matrix  #: E_r = R E (eta~ direction; equals the u_prev column)
    C: sp.Matrix  #: C_r with C = C_r R
    c: sp.Matrix  #: c~ (constant output offset)
    tau: sp.Rational  #: tau_i (own, known)
    tau_hat: sp.Rational  #: tau_hat_{i-1} (nominal of the leader)
    outputs: tuple[str, ...]

    @property
    def nx(self) -> int:
        """Dimension of the reduced state."""
        return self.A.shape[0]

    @property
    def p(self) -> int:
        """Number of measurements."""
        return self.C.shape[0]


def reduced_model(params) -> ReducedModel:
    """The observable reduction (R, A_r, B_r, E_r, C_r) of the paper's model at ``params``, exact.

    Raises ParameterError for a model without the two inputs (u_prev, u) and E equal to the u_prev column.
    """
    from platoon_smo.designer.model import SYM, model_for, parameter_values

    model = model_for(params)
    vals = parameter_values(model, params)
    A, B, E, C, c = (sp.Matrix(getattr(model, k).subs(vals)) for k in ("A", "B", "E", "C", "c"))
    if tuple(model.inputs) != ("u_prev", "u") or E != B[:, 0]:
        raise ParameterError(f"residuals need a model with inputs (u_prev, u) and E = the u_prev column of B; "
                             f"model {model.name!r} has inputs {list(model.inputs)}")
    n0 = A.shape[0]
    obs = sp.Matrix.vstack(*[C * A ** k for k in range(n0)])
    rows = []
    basis = sp.zeros(0, n0)
    for i in range(obs.shape[0]):
        cand = sp.Matrix.vstack(basis, obs[i, :])
        if cand.rank() > basis.shape[0]:
            basis = cand
            rows.append(i)
    R = basis
    # A_r: R A = A_r R; R has full row rank, so A_r = R A R^T (R R^T)^-1
    RRt_inv = (R * R.T).inv()
    Ar = R * A * R.T * RRt_inv
    Cr = C * R.T * RRt_inv
    if R * A != Ar * R or C != Cr * R:
        raise ParameterError("observable reduction failed: the observable subspace is not A-invariant")
    return ReducedModel(R, Ar, R * B, R * E, Cr, c, sp.nsimplify(vals[SYM.tau]),
                        sp.nsimplify(vals[SYM.tau_prev] * vals[SYM.r_tau]), tuple(model.outputs))


def full_model(params) -> ReducedModel:
    """The paper's model itself (R = I, all six states) in the same container, for the exactness test."""
    rm = reduced_model(params)
    from platoon_smo.designer.model import model_for, parameter_values

    model = model_for(params)
    vals = parameter_values(model, params)
    A, B, E, C, c = (sp.Matrix(getattr(model, k).subs(vals)) for k in ("A", "B", "E", "C", "c"))
    return ReducedModel(sp.eye(A.shape[0]), A, B, E, C, c, rm.tau, rm.tau_hat, rm.outputs)


# ---- arithmetic over QQ(xi, psi) or mpmath ------------------------------------------------------------
class _Field:
    """Minimal matrix arithmetic over one scalar type (an exact fraction field or mpmath numbers)."""

    def __init__(self, zero, one, conv):
        self.zero, self.one, self.conv = zero, one, conv

    def mat(self, M) -> list[list]:
        return [[self.conv(M[i, j]) for j in range(M.shape[1])] for i in range(M.shape[0])]

    def zeros(self, r, c):
        return [[self.zero for _ in range(c)] for _ in range(r)]

    def eye(self, n):
        return [[self.one if i == j else self.zero for j in range(n)] for i in range(n)]

    def mul(self, X, Y):
        cols = list(zip(*Y))
        return [[_dot(row, col, self.zero) for col in cols] for row in X]

    def add(self, X, Y):
        return [[a + b for a, b in zip(rx, ry)] for rx, ry in zip(X, Y)]

    def scale(self, X, s):
        return [[a * s for a in r] for r in X]


def _dot(a, b, zero):
    s = zero
    for x, y in zip(a, b):
        if x and y:
            s = s + x * y
    return s


XI, PSI = sp.symbols("xi psi", positive=True)


@lru_cache(maxsize=8)
def _exact_field(extra: tuple = ()):
    """QQ(xi, psi, *extra): the exact field of the discretisation (extra: e.g. a symbolic initial state)."""
    return sp.QQ.frac_field(XI, PSI, *extra)


def _to_xi_psi(expr, dt, tau, tau_hat):
    """An expression in exp(q) atoms (q rational) as a polynomial in xi = e^{-dt/tau}, psi = e^{-dt/tau_hat}."""
    expr = sp.expand(expr)
    rep = {}
    for at in expr.atoms(sp.exp):
        q = sp.nsimplify(at.args[0])
        k1, k2 = q / (-dt / tau), q / (-dt / tau_hat)
        if k1.is_integer and k1 >= 0:
            rep[at] = XI ** int(k1)
        elif k2.is_integer and k2 >= 0:
            rep[at] = PSI ** int(k2)
        else:
            raise ParameterError(f"unexpected exponential {at} in the discretisation")
    return sp.expand(expr.xreplace(rep))


@dataclass(frozen=True)
class Discretisation:
    """Phi_dt = e^{A dt} and the held-input matrix Gamma_dt = int_0^dt e^{A s} ds B, entries in QQ[xi, psi]."""

    Phi: sp.Matrix  #: polynomial entries in XI, PSI
    Gamma: sp.Matrix
    dt: sp.Rational
    xi: float  #: e^{-dt/tau_i} (for the record)
    psi: float  #: e^{-dt/tau_hat}


def discretise(rm: ReducedModel, dt) -> Discretisation:
    """Exact ZOH discretisation at dt (sympy matrix exponential of the augmented matrix [[A, B], [0, 0]])."""
    dt = sp.nsimplify(dt)
    n, m = rm.nx, rm.B.shape[1]
    M = sp.zeros(n + m, n + m)
    M[:n, :n] = rm.A
    M[:n, n:] = rm.B
    Ex = (M * dt).exp()
    conv = sp.Matrix(n + m, n + m, lambda i, j: _to_xi_psi(Ex[i, j], dt, rm.tau, rm.tau_hat))
    return Discretisation(conv[:n, :n], conv[:n, n:], dt, float(sp.exp(-dt / rm.tau)), float(sp.exp(-dt / rm.tau_hat)))


def _field_exact(extra: tuple = ()):
    K = _exact_field(tuple(extra))
    return _Field(K.zero, K.one, lambda e: K.from_sympy(sp.nsimplify(e)))


def _field_mp(disc: Discretisation, rm: ReducedModel):
    xi = mp.exp(-mp.mpf(disc.dt.p) / disc.dt.q / (mp.mpf(rm.tau.p) / rm.tau.q))
    psi = mp.exp(-mp.mpf(disc.dt.p) / disc.dt.q / (mp.mpf(rm.tau_hat.p) / rm.tau_hat.q))

    def conv(e):
        e = sp.nsimplify(e)
        if e.is_Rational:
            return mp.mpf(e.p) / e.q
        poly = sp.Poly(e, XI, PSI)
        s = mp.mpf(0)
        for (i, j), co in poly.terms():
            s += (mp.mpf(co.p) / co.q) * xi ** i * psi ** j
        return s

    return _Field(mp.mpf(0), mp.mpf(1), conv)


# ---- the window -------------------------------------------------------------------------------------------
@dataclass
class Window:
    """Block-level matrices of a window of N blocks of D samples, in one arithmetic (exact or mpmath)."""

    F: _Field = field(repr=False)
    D: int
    N: int
    PhiD: list  #: Phi_dt^D
    Cbar: list  #: block mean output matrix (1/D) sum_m C Phi_dt^m
    Gx: list  #: Gx[m] (nx x nu): effect of the input held over sample m of a block on the state at the block's end
    Gy: list  #: Gy[m] (p x nu): ... on the block mean of the output
    O: list  # noqa: E741  (N p) x nx observability matrix, row (n, c) = Cbar Phi_D^n row c
    PhiD_pows: list  #: Phi_D^n, n = 0..N-1
    nx: int
    p: int
    nu: int
    Phi_dt: list = field(repr=False, default=None)
    Gamma_dt: list = field(repr=False, default=None)


def window(rm: ReducedModel, disc: Discretisation, D: int, N: int, exact: bool = False, extra: tuple = ()) -> Window:
    """The block-level matrices of a window (exact in QQ(xi, psi, *extra) or at MP_DPS digits)."""
    if D < 1 or N < 2:
        raise ParameterError(f"a residual window needs D >= 1 samples per block and N >= 2 blocks; got D={D}, N={N}")
    with mp.workdps(MP_DPS):
        F = _field_exact(extra) if exact else _field_mp(disc, rm)
        Phi = F.mat(disc.Phi)
        Gam = F.mat(disc.Gamma)
        C = F.mat(rm.C)
        nx, p, nu = rm.nx, rm.p, rm.B.shape[1]
        pows = [F.eye(nx)]
        for _ in range(D):
            pows.append(F.mul(pows[-1], Phi))
        invD = F.conv(sp.Rational(1, D))
        Cbar = F.zeros(p, nx)
        for m in range(D):
            Cbar = F.add(Cbar, F.mul(C, pows[m]))
        Cbar = F.scale(Cbar, invD)
        Gx = [F.mul(pows[D - 1 - m], Gam) for m in range(D)]
        # Gy[m] = (1/D) sum_{m' = m+1}^{D-1} C Phi^{m'-1-m} Gamma = (1/D) S_{D-2-m}, S_k = sum_{j<=k} C Phi^j Gamma
        S, acc = [], F.zeros(p, nu)
        for j in range(D - 1):
            acc = F.add(acc, F.mul(C, F.mul(pows[j], Gam)))
            S.append(acc)
        Gy = [F.scale(S[D - 2 - m], invD) if m <= D - 2 else F.zeros(p, nu) for m in range(D)]
        PhiD = pows[D]
        Dp = [F.eye(nx)]
        for _ in range(N - 1):
            Dp.append(F.mul(Dp[-1], PhiD))
        O = []  # noqa: E741
        for n in range(N):
            O.extend(F.mul(Cbar, Dp[n]))
    return Window(F, D, N, PhiD, Cbar, Gx, Gy, O, Dp, nx, p, nu, Phi, Gam)


def _v_of_w(win: Window, W) -> list:
    """v_j = sum_{n>j} w_n Cbar Phi_D^{n-1-j} (rows of length nx), W a list of N rows of length p."""
    F = win.F
    v = [[F.zero] * win.nx for _ in range(win.N)]
    # backward recursion: u_j = sum_{n>j} w_n Cbar Phi_D^{n-1-j};  u_{N-1} = 0, u_{j} = w_{j+1} Cbar + u_{j+1} Phi_D
    for j in range(win.N - 2, -1, -1):
        a = F.mul([W[j + 1]], win.Cbar)[0]
        b = F.mul([v[j + 1]], win.PhiD)[0]
        v[j] = [x + y for x, y in zip(a, b)]
    return v


def cancel_dependent(win: Window, W_free: dict, dep_rows: list[tuple[int, int]]) -> list:
    """W with the entries at dep_rows solved so that W O = 0 (exactly in the window's arithmetic).

    W_free maps (n, c) -> value for the other entries (missing ones are 0).
    """
    F = win.F
    p = win.p
    rows = [win.O[n * p + c] for n, c in dep_rows]
    # b = - sum_free w O_free  (1 x nx)
    b = [F.zero] * win.nx
    for (n, c), w in W_free.items():
        if (n, c) in dep_rows or not w:
            continue
        r = win.O[n * p + c]
        b = [bb - w * x for bb, x in zip(b, r)]
    sol = _solve_left(F, rows, b)
    W = [[F.zero] * p for _ in range(win.N)]
    for (n, c), w in W_free.items():
        W[n][c] = w
    for (n, c), s in zip(dep_rows, sol):
        W[n][c] = s
    return W


def _solve_left(F: _Field, rows: list, b: list) -> list:
    """x with sum_i x_i rows[i] = b (rows square and invertible), Gauss-Jordan in the field."""
    n = len(rows)
    # transpose system: M^T x = b, M^T[k][i] = rows[i][k]
    A = [[rows[i][k] for i in range(n)] + [b[k]] for k in range(n)]
    for col in range(n):
        piv = None
        best = None
        for r in range(col, n):
            if A[r][col]:
                if best is None:
                    piv = r
                    best = A[r][col]
                    if not isinstance(best, mp.mpf):
                        break
                elif abs(A[r][col]) > abs(best):
                    piv, best = r, A[r][col]
        if piv is None:
            raise ParameterError("the dependent rows of the window's observability matrix are singular")
        A[col], A[piv] = A[piv], A[col]
        inv = F.one / A[col][col]
        A[col] = [x * inv for x in A[col]]
        for r in range(n):
            if r != col and A[r][col]:
                f = A[r][col]
                A[r] = [x - f * y for x, y in zip(A[r], A[col])]
    return [A[k][n] for k in range(n)]


def dependent_rows(win: Window) -> list[tuple[int, int]]:
    """nx entries (n, c) of W whose rows of O are well conditioned: pivoted Gram-Schmidt over the rows of O (the
    row with the largest part orthogonal to those chosen, relative to its norm), at MP_DPS digits.  ``win`` must be
    an mpmath window (the indices then serve the exact window of the same D, N too)."""
    if not isinstance(win.F.zero, mp.mpf):
        raise ParameterError("dependent_rows needs the mpmath window (the same D and N as the exact one)")
    with mp.workdps(MP_DPS):
        rows = [[x for x in r] for r in win.O]
        norms = [mp.sqrt(sum(x * x for x in r)) for r in rows]
        basis, chosen = [], []
        for _ in range(win.nx):
            best, best_i, best_v = mp.mpf(0), None, None
            for i, r in enumerate(rows):
                if norms[i] == 0 or (i // win.p, i % win.p) in chosen:
                    continue
                v = list(r)
                for q in basis:
                    d = sum(x * y for x, y in zip(v, q))
                    v = [x - d * y for x, y in zip(v, q)]
                nv = mp.sqrt(sum(x * x for x in v))
                if nv / norms[i] > best:
                    best, best_i, best_v = nv / norms[i], i, [x / nv for x in v]
            if best_i is None or best < mp.mpf(10) ** -20:
                raise ParameterError(f"the window of {win.N} blocks does not observe the state (rank {len(chosen)} < "
                                     f"{win.nx})")
            basis.append(best_v)
            chosen.append((best_i // win.p, best_i % win.p))
    return chosen


def residual_of_trajectory(win: Window, W, ybar: list, dx: list, dy: list, c: list):
    """r = sum_n w_n (ybar_n - c - delta_y_n) - sum_n v_n delta_x_n (window's arithmetic)."""
    F = win.F
    v = _v_of_w(win, W)
    r = F.zero
    for n in range(win.N):
        for k in range(win.p):
            r = r + W[n][k] * (ybar[n][k] - c[k] - dy[n][k])
        for k in range(win.nx):
            r = r - v[n][k] * dx[n][k]
    return r


# ---- the design -------------------------------------------------------------------------------------------
@dataclass
class ResidualDesign:
    """One designed residual: coefficients (doubles, rounded once from MP_DPS digits) and its threshold terms."""

    direction: str
    N: int
    lag: int
    W: np.ndarray  #: (N, p) weights of the block means
    V: np.ndarray  #: (N, nx) weights of the blocks' input effects delta_x
    G_prev: np.ndarray  #: (N,) L1 of the u_{i-1}-channel kernel over block j (eta~ and the u_{i-1} holding)
    G_own: float  #: L1 of the u_i-channel kernel over the window (u_i holding)
    noise_gain: float  #: sum |w_{n,c}| zeta_bar_c
    response: np.ndarray  #: (N+1,) response to a unit step present in the last L blocks, L = 0..N
    lp_status: str
    lp_value: float
    cancel_check: float  #: max |W O| / max|W| |O| at MP_DPS digits (the construction's exactness, numerically)
    kernel_prev: np.ndarray = field(repr=False, default=None)  #: (N, D) u_{i-1} kernel per dt-interval
    lag_hi: int = 0  #: the design's longest lag [blocks]

    def threshold(self, eta_blocks, jump_prev: float, jump_own: float, roundoff: float = 0.0) -> float:
        """The certified threshold for given per-block |eta~| bounds (oldest block first)."""
        eta = np.broadcast_to(np.asarray(eta_blocks, dtype=float), (self.N,))
        return float(self.noise_gain + self.G_prev @ (eta + jump_prev) + self.G_own * jump_own + roundoff)


def _float_window(win: Window):
    """Float64 copies of the window's matrices for the LP."""
    f = lambda X: np.array([[float(x) for x in r] for r in X])  # noqa: E731
    return (f(win.O), f(win.Cbar), f(win.PhiD), np.array([f(g) for g in win.Gx]), np.array([f(g) for g in win.Gy]))


def _lin_v(win, PhiD, Cbar):
    """The linear map W (N p,) -> v (N nx,) as a matrix."""
    N, p, nx = win.N, win.p, win.nx
    M = np.zeros((N * nx, N * p))
    # v_j = sum_{n>j} w_n Cbar PhiD^{n-1-j}
    P = [np.eye(nx)]
    for _ in range(N):
        P.append(P[-1] @ PhiD)
    for j in range(N):
        for n in range(j + 1, N):
            M[j * nx:(j + 1) * nx, n * p:(n + 1) * p] = (Cbar @ P[n - 1 - j]).T
    return M


def design_residual(rm: ReducedModel, disc: Discretisation, D: int, target: Target, zeta_bar, jump=(0.0, 0.0),
                    win: Window | None = None) -> ResidualDesign:
    """LP design of one residual (cvxpy + Clarabel); raises ParameterError unless the LP is solved optimally."""
    import cvxpy as cp

    if target.direction not in DIRECTIONS:
        raise ParameterError(f"unknown attack direction {target.direction!r}; expected one of {list(DIRECTIONS)}")
    if not 1 <= target.lag <= target.lag_hi <= target.n_blocks:
        raise ParameterError(f"lags must satisfy 1 <= lag <= lag_hi <= N = {target.n_blocks}; got "
                             f"[{target.lag}, {target.lag_hi}]")
    win = win or window(rm, disc, D, target.n_blocks)
    N, p = win.N, win.p
    O, Cbar, PhiD, Gx, Gy = _float_window(win)  # noqa: E741
    Mv = _lin_v(win, PhiD, Cbar)
    zb = np.asarray(zeta_bar, dtype=float)
    # block-summed kernels of the two input channels: kappa_j = w_j . sum_m Gy_m + v_j . sum_m Gx_m
    sGy, sGx = Gy.sum(axis=0), Gx.sum(axis=0)  # (p, nu), (nx, nu)
    Kw = np.zeros((2, N, N * p))
    for ch in range(2):
        Kv = np.kron(np.eye(N), sGx[:, ch][None, :]) @ Mv
        Kw[ch] = np.kron(np.eye(N), sGy[:, ch][None, :]) + Kv
    kind, col = _direction(rm, target.direction)
    S = []
    for L in range(target.lag, target.lag_hi + 1):
        if kind == "output":
            s = np.zeros(N * p)
            for n in range(N - L, N):
                s[n * p + col] = 1.0
        else:
            s = -Kw[0][N - L:].sum(axis=0)
        S.append(s)
    S = np.array(S)
    w = cp.Variable(N * p)
    t = cp.Variable()
    thr = (cp.sum(cp.multiply(np.tile(zb, N), cp.abs(w))) + (target.eta_nominal + jump[0]) * cp.norm1(Kw[0] @ w)
           + jump[1] * cp.norm1(Kw[1] @ w))
    prob = cp.Problem(cp.Maximize(t), [O.T @ w == 0, thr <= 1, S @ w >= t])
    prob.solve(solver=cp.CLARABEL)
    if prob.status != cp.OPTIMAL:
        raise ParameterError(f"residual LP for {target.direction!r} (N={N}, lags [{target.lag}, {target.lag_hi}]) ended "
                             f"with status {prob.status!r}")
    w_lp = np.asarray(w.value).reshape(N, p)
    return finish_design(rm, disc, win, target, w_lp, zb, str(prob.status), float(prob.value))


#: the LP's weights are rounded to this many significant digits, and entries below FREE_ZERO of the largest set to 0,
#: before the exact construction: a solver's last bits (which may differ between CPUs) do not reach a generated
#: constant; the thresholds are computed for the rounded W, so they stay exact
FREE_DIGITS = 9
FREE_ZERO = 1e-8


def _rounded_free(w_lp: np.ndarray) -> dict:
    """(n, c) -> the LP weight rounded to FREE_DIGITS significant digits (decimal text), tiny ones 0."""
    big = float(np.abs(w_lp).max())
    out = {}
    for (n, c), x in np.ndenumerate(w_lp):
        out[(n, c)] = "0" if abs(x) < FREE_ZERO * big else f"{float(x):.{FREE_DIGITS}g}"
    return out


def finish_design(rm, disc, win: Window, target: Target, w_lp: np.ndarray, zb, status="given", value=float("nan")):
    """Exact cancellation (W_dep from W_free at MP_DPS digits), then the threshold terms of the final W."""
    N, p, nx, D = win.N, win.p, win.nx, win.D
    with mp.workdps(MP_DPS):
        F = win.F
        W_r = {(n, c): mp.mpf(x) for (n, c), x in _rounded_free(w_lp).items()}
        W = cancel_dependent(win, W_r, dependent_rows(win))
        v = _v_of_w(win, W)
        # cancellation, numerically at MP_DPS digits
        worst = mp.mpf(0)
        scale = max(abs(x) for r in W for x in r) * max(abs(x) for r in win.O for x in r)
        for k in range(nx):
            s = F.zero
            for n in range(N):
                for c in range(p):
                    s += W[n][c] * win.O[n * p + c][k]
            worst = max(worst, abs(s))
        cancel = float(worst / scale)
        # per dt-interval kernels of both input channels
        kern = np.zeros((2, N, D))
        for j in range(N):
            for m in range(D):
                for ch in range(2):
                    a = _dot([W[j][c] for c in range(p)], [win.Gy[m][c][ch] for c in range(p)], F.zero)
                    b = _dot(v[j], [win.Gx[m][k][ch] for k in range(nx)], F.zero)
                    kern[ch, j, m] = float(a + b)
        # slack for a sign change of the kernel inside a dt-interval: dt^2 sup |kernel'| per interval.  The kernel of
        # an input on channel ch at time s is w . (block mean of C e^{A (t - s)} B_ch) + v . e^{A (t_end - s)} B_ch,
        # its derivative bounded entrywise with |e^{A s}| <= e^{|A| s} (the series): per block
        # |w| . |C| M_ch + |v| . M_ch, M_ch = e^{|A| Ts} |A B_ch| (mpmath, a design margin, not a deployed constant)
        Ts = disc.dt * D
        absA = mp.matrix([[abs(mp.mpf(sp.nsimplify(x).p) / sp.nsimplify(x).q) for x in row] for row in rm.A.tolist()])
        AB = rm.A * rm.B
        absAB = mp.matrix([[abs(mp.mpf(sp.nsimplify(x).p) / sp.nsimplify(x).q) for x in row] for row in AB.tolist()])
        M = mp.expm(absA * (mp.mpf(Ts.p) / Ts.q)) * absAB
        Mf = np.array([[float(M[i, j]) for j in range(M.cols)] for i in range(M.rows)])
        Cabs = np.abs(np.array(rm.C, dtype=float))
        Wf = np.array([[float(x) for x in r] for r in W])
        Vf = np.array([[float(x) for x in r] for r in v])
        dt = float(disc.dt)
        slack = np.array([(np.abs(Wf) @ (Cabs @ Mf[:, ch]) + np.abs(Vf) @ Mf[:, ch]) * dt * dt * D * (1 + 1e-9)
                          for ch in range(2)])
    G_prev = np.abs(kern[0]).sum(axis=1) + slack[0]
    G_own = float(np.abs(kern[1]).sum() + slack[1].sum())
    noise = float((np.abs(Wf) * zb[None, :]).sum())
    kind, col = _direction(rm, target.direction)
    resp = np.zeros(N + 1)
    for L in range(N + 1):
        if kind == "output":
            resp[L] = Wf[N - L:, col].sum()
        else:
            resp[L] = -kern[0][N - L:].sum()
    return ResidualDesign(target.direction, N, target.lag, Wf, Vf, G_prev, G_own, noise, resp, status, value, cancel,
                          kern[0], target.lag_hi)


@dataclass
class ResidualBank:
    """All residuals of one bundle and the block-level input taps they share."""

    D: int
    dt: float
    designs: list
    Gx: np.ndarray  #: (D, nx, nu)
    Gy: np.ndarray  #: (D, p, nu)
    c: np.ndarray  #: (p,) output offset
    zeta_bar: np.ndarray
    eta_bar: float
    delta_bar: float
    tau_max: float
    a_max: float
    t_mem: float
    jump: tuple
    roundoff: np.ndarray  #: per residual
    tau_own: sp.Rational = sp.Rational(1, 10)  #: tau_i, the own engine's time constant (exact; the hold bound of a)
    outputs: tuple = ("gap", "rel_speed", "v", "a")  #: the measurements in y~ order

    @property
    def n_max(self) -> int:
        """Longest window [blocks]."""
        return max(d.N for d in self.designs)


def design_all(params, D: int = 100, targets=DEFAULT_TARGETS, jerk: float = float(JERK_BOUND), a_max: float = 10.0,
               t_mem: float = 1.0, progress=None) -> ResidualBank:
    """The default bank: one residual per attack direction at Ts = D dt."""
    rm = reduced_model(params)
    dt = sp.nsimplify(repr(float(params.dt)))
    disc = discretise(rm, dt)
    zb = np.asarray(params.zeta_bar, dtype=float)
    jump = (jerk * float(dt), jerk * float(dt))
    designs = []
    wins = {}
    # a direction on a measurement the model does not have is left out (e.g. no a sensor: no residual for a)
    targets = [t for t in targets if DIRECTIONS[t.direction][0] == "input" or DIRECTIONS[t.direction][1] in rm.outputs]
    for t in targets:
        if progress:
            progress(f"residual {t.direction}: window {t.n_blocks} blocks of {D} samples, LP")
        win = wins.get(t.n_blocks) or window(rm, disc, D, t.n_blocks)
        wins[t.n_blocks] = win
        designs.append(design_residual(rm, disc, D, t, zb, jump, win=win))
    win = wins[max(wins)]
    with mp.workdps(MP_DPS):
        Gx = np.array([[[float(x) for x in r] for r in g] for g in win.Gx])
        Gy = np.array([[[float(x) for x in r] for r in g] for g in win.Gy])
    lo, hi = params.r_tau_bounds
    delta_bar = max(abs(lo - 1.0), abs(hi - 1.0))
    tau_max = float(rm.tau_hat) / lo
    # round-off of the C evaluation: |fl(sum) - sum| <= n u sum |terms| (n terms, u = 2^-53), with the terms
    # bounded by the plausibility ranges (|y| <= 300, |delta| <= 1): a generous constant per residual
    u = 2.0 ** -53
    ro = []
    for d in designs:
        n_terms = d.N * (rm.p + rm.nx)
        ro.append(4 * n_terms * u * (np.abs(d.W).sum() * 300.0 + np.abs(d.V).sum() * 10.0))
    return ResidualBank(D, float(dt), designs, Gx, Gy, np.array(rm.c, dtype=float).ravel(), zb,
                        float(params.eta_tilde_bar), delta_bar, tau_max, a_max, t_mem, jump, np.array(ro),
                        sp.Rational(rm.tau), tuple(rm.outputs))


# ---- the C tables -----------------------------------------------------------------------------------------
#: |rel_speed| bound [m/s] the gap's hold bound takes when the model has no rel_speed sensor
V_MAX = 70.0


def _c_list(values, per_line: int = 4) -> str:
    vals = [repr(float(x)) if math.isfinite(float(x)) else "0.0" for x in values]
    lines = [", ".join(vals[i:i + per_line]) for i in range(0, len(vals), per_line)]
    return "{\n    " + ",\n    ".join(lines) + "}"


#: the banks designed in this process, by (parameters, D, targets): a second bundle of the same design (a test, the
#: campaign's workers, the report's steps) reuses the LPs instead of solving them again
_BANKS: dict = {}


def _bank(params, D: int, targets: tuple, progress=None) -> ResidualBank:
    """:func:`design_all` at (params, D, targets), once per process (at most 4 kept)."""
    key = (repr(params), D, targets)
    if key not in _BANKS:
        if len(_BANKS) >= 4:
            _BANKS.pop(next(iter(_BANKS)))
        _BANKS[key] = design_all(params, D=D, targets=targets, progress=progress)
    return _BANKS[key]


def _design_header(bank: ResidualBank, names: list, D: int, n_mem: int, eta_mode: str, p: int, nx: int) -> str:
    """smo_residual_design.h: the bank's dimensions, its uncertainty and holding constants, the names and bits."""
    return "\n".join([
        "/* smo_residual_design.h -- generated by `platoon-smo codegen --residuals on`; do not edit.",
        f" * {len(names)} parity residuals over blocks of {D} samples (Ts = {bank.dt * D!r} s); codegen/residual.py. */",
        "#ifndef SMO_RESIDUAL_DESIGN_H", "#define SMO_RESIDUAL_DESIGN_H", "",
        f"#define SMO_RES_N {len(names)}", f"#define SMO_RES_D {D}", f"#define SMO_RES_NX {nx}",
        f"#define SMO_RES_NMAX {bank.n_max}", f"#define SMO_RES_NMEM {n_mem}",
        f"#define SMO_RES_ETA_MODE {1 if eta_mode == 'structured' else 0} /* 1: structured eta~, 0: eta_bar */",
        f"#define SMO_RES_ETA_BAR {bank.eta_bar!r} /* m/s^2, ass:bound */",
        f"#define SMO_RES_DELTA_BAR {bank.delta_bar!r} /* max |r_tau - 1| over r_tau_bounds */",
        f"#define SMO_RES_A_MAX {bank.a_max!r} /* m/s^2, |a_{{i-1}}| at the start of the memory (physical range) */",
        f"#define SMO_RES_JUMP_PREV {bank.jump[0]!r} /* m/s^2, |u_{{i-1}}(t) - held sample| within dt */",
        f"#define SMO_RES_JUMP_OWN {bank.jump[1]!r} /* m/s^2, |u_i(t) - held sample| within dt */",
        f"#define SMO_RES_TAU_OWN {float(bank.tau_own)!r} /* s, tau_i: a_i lags u_i (the hold bound of a) */",
        f"#define SMO_RES_AGE_CAP {n_mem * D} /* samples: the longest measurement hold the bound counts (T_mem) */",
        f"#define SMO_RES_V_MAX {V_MAX!r} /* m/s, |rel_speed| without a rel_speed sensor (the gap's hold bound) */",
        *[f"#define SMO_RES_CH_{tag} {bank.outputs.index(nm) if nm in bank.outputs else -1} /* y~ index of {nm} */"
          for tag, nm in (("GAP", "gap"), ("RS", "rel_speed"), ("V", "v"), ("A", "a"))],
        "#define SMO_RES_NAMES {" + ", ".join(f'"{n}"' for n in names) + "}",
        *[f"#define SMO_ALARM_RES_{n.upper()} (1 << ({16 + r}))" for r, n in enumerate(names)],
        "", "#endif /* SMO_RESIDUAL_DESIGN_H */", ""])


def residual_files(params, dt: float, eta_mode: str = "structured", targets=DEFAULT_TARGETS, D: int = 100,
                   progress=None) -> tuple[dict[str, bytes], dict]:
    """The generated smo_residual_design.h and smo_residual_tables.h, the hand-written smo_residual.c/.h, and a
    summary for design.json.  ``eta_mode``: "structured" (default) or "paper" (|eta~| <= eta_bar)."""
    import dataclasses
    from pathlib import Path

    if eta_mode not in ("structured", "paper"):
        raise ParameterError(f"residual eta model must be 'structured' or 'paper'; got {eta_mode!r}")
    bank = _bank(dataclasses.replace(params, dt=float(dt)), D, tuple(targets), progress)
    n_mem = int(round(bank.t_mem / (bank.dt * D)))
    with mp.workdps(MP_DPS):
        Ts = mp.mpf(sp.nsimplify(repr(bank.dt)).p) / sp.nsimplify(repr(bank.dt)).q * D
        tail = [float(mp.exp(-h * Ts / mp.mpf(repr(bank.tau_max)))) for h in range(n_mem)]
        tau_own = mp.mpf(bank.tau_own.p) / bank.tau_own.q
        tail_own = [float(mp.exp(-h * Ts / tau_own)) for h in range(n_mem)]
    thr0 = [d.noise_gain + float(d.G_prev.sum()) * bank.jump[0] + d.G_own * bank.jump[1] + ro
            for d, ro in zip(bank.designs, bank.roundoff)]
    offs = np.concatenate([[0], np.cumsum([d.N for d in bank.designs])[:-1]]).astype(int)
    names = [d.direction for d in bank.designs]
    p, nx = bank.Gy.shape[1], bank.Gx.shape[1]
    design_h = _design_header(bank, names, D, n_mem, eta_mode, p, nx)
    W = np.concatenate([d.W.ravel() for d in bank.designs])
    V = np.concatenate([d.V.ravel() for d in bank.designs])
    G = np.concatenate([d.G_prev for d in bank.designs])
    gx = bank.Gx.reshape(D, nx * 2)
    gy = bank.Gy.reshape(D, p * 2)
    tables_h = "\n".join([
        "/* smo_residual_tables.h -- generated by `platoon-smo codegen --residuals on`; do not edit.",
        f" * Each constant: mpmath at {MP_DPS} digits, rounded once to a double.  Included by smo_residual.c only. */",
        "#ifndef SMO_RESIDUAL_TABLES_H", "#define SMO_RESIDUAL_TABLES_H", "",
        "static const int smo_res_len[SMO_RES_N] = {" + ", ".join(str(d.N) for d in bank.designs) + "};",
        "static const int smo_res_off[SMO_RES_N] = {" + ", ".join(str(int(o)) for o in offs) + "};",
        "/* threshold terms that do not depend on the data: noise L1, input holding, round-off */",
        f"static const double smo_res_thr0[SMO_RES_N] = {_c_list(thr0)};",
        f"static const double smo_res_c[SMO_P] = {_c_list(bank.c)};",
        "/* e^(-h Ts / tau_max), h = 0 .. SMO_RES_NMEM-1 */",
        f"static const double smo_res_tail[SMO_RES_NMEM] = {_c_list(tail)};",
        "/* e^(-h Ts / tau_i), h = 0 .. SMO_RES_NMEM-1 (the own engine lag) */",
        f"static const double smo_res_tail_own[SMO_RES_NMEM] = {_c_list(tail_own)};",
        "/* zeta_bar of each measurement (y~ order) */",
        f"static const double smo_res_zb[SMO_P] = {_c_list(bank.zeta_bar)};",
        "/* taps of sample m of a block: [delta_x_j += gx[m][2j] u_prev + gx[m][2j+1] u] */",
        f"static const double smo_res_gx[SMO_RES_D][2 * SMO_RES_NX] = {{{', '.join(_c_list(r) for r in gx)}}};",
        f"static const double smo_res_gy[SMO_RES_D][2 * SMO_P] = {{{', '.join(_c_list(r) for r in gy)}}};",
        f"static const double smo_res_w[{W.size}] = {_c_list(W)};",
        f"static const double smo_res_v[{V.size}] = {_c_list(V)};",
        f"static const double smo_res_g[{G.size}] = {_c_list(G)};",
        "", "#endif /* SMO_RESIDUAL_TABLES_H */", ""])
    here = Path(__file__).with_name("c")
    files = {"smo_residual_design.h": design_h.encode(), "smo_residual_tables.h": tables_h.encode(),
             "smo_residual.c": (here / "smo_residual.c").read_bytes(), "smo_residual.h": (here / "smo_residual.h").read_bytes()}
    summary = {"block_samples": D, "Ts": bank.dt * D, "eta_model": eta_mode, "eta_bar": bank.eta_bar,
               "delta_bar": bank.delta_bar, "tau_max": bank.tau_max, "a_max": bank.a_max, "t_mem": bank.t_mem,
               "jump": list(bank.jump), "residuals": [
                   {"name": d.direction, "bit": 16 + r, "window_blocks": d.N, "window_s": d.N * bank.dt * D,
                    "rearm_s": d.N * bank.dt * D, "lags": [d.lag, d.lag_hi],
                    "noise_l1": d.noise_gain, "eta_gain": float(d.G_prev.sum()), "u_own_gain": d.G_own,
                    "threshold_const": thr0[r], "lp_status": d.lp_status, "cancel_check": d.cancel_check,
                    "response_per_unit_step_at_lag": float(d.response[d.lag])}
                   for r, d in enumerate(bank.designs)]}
    return files, summary


_HEADER = ("| r | residual (LP design for a step on) | alarm bit | window [blocks] | re-arm after a gap [s] | noise L1 | "
           "G (eta gain) | threshold without eta | response to a unit step |\n|---|---|---|---|---|---|---|---|---|")


def residual_readme(summary: dict) -> str:
    """The section appended to a residual bundle's README.md: the residuals of this bundle and their numbers."""
    rs = summary["residuals"]
    Ts = summary["Ts"]
    rows = "\n".join(
        f"| {r} | `{x['name']}` | `SMO_ALARM_RES_{x['name'].upper()}` (bit {x['bit']}) | {x['window_blocks']} "
        f"({x['window_s']:.3g} s) | {x['rearm_s']:.3g} | {x['noise_l1']:.4g} | {x['eta_gain']:.4g} | "
        f"{x['threshold_const']:.4g} | {x['response_per_unit_step_at_lag']:.4g} after {x['lags'][0] * Ts:.3g} s |"
        for r, x in enumerate(rs))
    eta = ("structured: per block min(eta_bar, delta_bar (range of the received u_prev over the block and the "
           f"{summary['t_mem']:g} s before it + 2 jump + e^(-h Ts / tau_max) (max |u_prev| + jump + a_max))), "
           f"delta_bar = {summary['delta_bar']:.4g}, tau_max = {summary['tau_max']:.4g} s, a_max = "
           f"{summary['a_max']:g} m/s^2" if summary["eta_model"] == "structured"
           else f"the paper's |eta~| <= eta_bar = {summary['eta_bar']:g} m/s^2 on every block")
    D = summary["block_samples"]
    return f"""
## Parity residuals (this bundle: `codegen --residuals on`)

{len(rs)} finite-memory residuals run next to the SMO inside `smo_update` (`smo_residual.c`, tables in
`smo_residual_tables.h`, design in `codegen/residual.py`).  Each is a linear functional of the last N blocks of
{summary['block_samples']} samples (Ts = {Ts:g} s: block means of y~ and the exact effect of the held inputs) that
cancels the unknown state exactly, so its healthy value is bounded **for all time** by

    threshold = noise L1 (sum |w| zeta_bar, exact) + sum_j G_j (eta_j + jump_prev) + G_own jump_own + round-off
              + sum_(n,c) |w_(n,c)| h_(n,c)   (measurement holding: 0 for samples that are all new)

with eta_j the |eta~| bound of block j ({eta}); jump = {summary['jump'][0]:g} m/s^2 is the largest change of an
input between two bundle samples (|du/dt| <= {summary['jump'][0] / (Ts / summary['block_samples']):g} m/s^3).  A
u_prev held or predicted for `age` samples (a lost message within `cfg.n_bridge`, or a bit-identical repeat: the
samples since it last changed value, capped at `cfg.n_age`, 0 by default: every u_prev taken as fresh, so a held
V2V stream is outside this bound unless n_age covers its period) is within jump (1 + age) of the applied one: the
block's jump_prev term uses the block's largest age, and its u_prev range for eta_j is widened by jump age.
**Held V2V messages** (one every T s, the receiver holding the last): set `cfg.n_age = cfg.n_bridge`, so that every
held or bridged u_prev is inside the bound.  The u_prev residual then loses its steps on held data, and no detector
could keep them: with the true u_{{i-1}} free to move at J between messages, a u_prev step of less than J T / 4
(1.25 m/s^2 at 10 Hz and J = 50 m/s^3) is a healthy u_{{i-1}} that dips between the messages (`proofs/v2v_hold.py`;
claims.md, Information limit).
**Held measurements** (a radar at 10-25 Hz, CAN at 50-100 Hz fed at the bundle's dt): a measurement that repeats
bit for bit is taken as held; h_(n,c) bounds block n's holding error of channel c, R_c (ages of the block) dt / D
with R_c a bound of |dy_c/dt| from the data under the healthy model (rel_speed for gap, |a_{{i-1}}| + |a_i| for
rel_speed, |a_i| for v, |u_i - a_i| / tau_i for a; codegen/residual.py), so a held sensor is inside the
certificate, at the price of a larger threshold while the data move fast (a hard brake) and a value held since
before a reset counted as held for T_mem.  A sensor held longer than T_mem (1 s) is outside it.  `out.alarm_mask` bit
16 + r is residual r while |r| > threshold at its last block end; `out.alarm` is any bit (SMO channels and
residuals); `out.residual`, `out.residual_threshold` give the values (NaN while not armed), `out.residual_armed`
bit r says its window is full.  The SMO's bits and phases are unchanged.

{_HEADER}
{rows}

A step of size S on the residual's direction raises its alarm (typical noise) once S times the response exceeds
the threshold; the worst-case noise can take up to the threshold away, so S >= 2 threshold / response is
detected for every admissible noise.  **Fault policy**: a lost u_prev within `cfg.n_bridge` is predicted and
stays in the window (README "Lost V2V message"); an unusable sample (NaN, implausible, stuck), a
`smo_request_resync` and a `smo_restore` empty the window; each residual re-arms after its window of usable
samples (column "re-arm").  The residual state is part of `smo_state` (`res`): `smo_save` stores it,
`smo_check_state` validates it, `smo_restore` clears it (re-arm, as the SMO's trust point).  The raw
`smo_step` runs no residuals: its `out.residual_armed` is 0, `out.residual` and `out.residual_threshold` are
NaN, and it empties their window.  **State bound**: every entry of the residual state stays within
`SMO_RES_ABS_MAX` (= `SMO_STATE_ABS_MAX`, 1e9), so under every configuration `smo_check_config` accepts the
state after `smo_update` stays valid and saveable.  Without plausibility limits a usable sample that would take
a block sum beyond it (y~ of about 1e9 / {D} over a block of {D} samples), an input effect or the u_prev
range empties the window as a NaN does (the SMO uses the sample); a residual beyond it is
reported saturated at +-1e9 and its alarm compares the exact value.
"""
