"""The four scenarios of Sec. VI: healthy, quantifiable, stealthy, non-stealthy.

Symbols: Delta = [Delta u; Delta y2] (the chosen design's attack vector, ``Delta(1..1+h)``), Delta y1
(the attack on the outputs kept in the output equation: y~(2) = rel_speed for the chosen design),
G = A21 A11^+ F1 - F2 (`thm:attack_est`), nu_fil (eq. (EOI)).

* ``healthy``: no attack.
* ``quantifiable``: steps from ``t_on`` on Delta u and on the filtered outputs, Delta y~(2) = 0
  (`ass:noH`).  Signs from eq. (attack_goal) in our output convention: Delta y~(1) (gap), Delta y~(2)
  and Delta u positive ("maximal"), Delta y~(3) (v_i) and Delta y~(4) (a_i) negative ("minimal").
  Size: the analytical steady-state EOI is nu_fil -> -G Delta (erratum ``thm:attack_est/sign``); each
  channel is given ``FRACTION`` of the room the healthy run leaves below its threshold,
  room_j = min_t threshold_j - max_t |nu_fil_j| over t >= t_on, and |Delta_j| <= Delta_bar_j
  (`ass:bound`).
* ``stealthy`` (`thm:undetectable`): the imitated world is the healthy world in which car j-1 really
  applied the input that car j receives: its engine gets the extra input Delta u_gen =
  tau_{j-1} Delta y1'' + Delta y1' (true model; erratum ``thm:undetectable/tau``) with Delta y1 a
  filtered ramp of positive slope.  The real world's attack is the difference of car j's data between
  the imitated world and the healthy real world (car j-1 unattacked), so car j's data are those of
  the imitated world up to rounding: Delta u = u_recv^ref - u_recv^real, Delta y~ = y~^ref - y~^real
  (car j's own states coincide in both worlds, so Delta y~(3) = Delta y~(4) = 0).
* ``nonstealthy``: Delta y1 = A sin(omega (t - t_on)), Delta(1) = Delta(2) = 0, Delta(3), Delta(4) as in
  ``quantifiable``.  A and omega from the sliding-mode equivalent dynamics (noiseless, e_y = 0):
  de1/dt = A11 e1 + A12 H Delta y1,  nu_eq = -A21 e1 - A22 H Delta y1 + H dDelta y1/dt
  (lem:attack_est with erratum ``lem:attack_est/F2_sign``), filtered by eq. (EOI): omega maximises the
  amplitude A that keeps the peak of |nu_fil| below ``FRACTION`` of the room left by the
  Delta(3), Delta(4) steps.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.linalg import expm

from platoon_smo.common.errors import AssumptionViolated, ParameterError
from platoon_smo.designer.numeric import NumericDesign

from .loop import LoopInputs, LoopResult, measurement_zeta_bar, observer_rows, to_measurements
from .plant import Platoon
from .signals import filtered_ramp, sinusoid, step

__all__ = ["Scenario", "SimContext", "SCENARIOS", "build_scenario", "attack_goal_signs", "eoi_gain",
           "FRACTION", "T_ON", "STEALTHY_SLOPE", "STEALTHY_T", "sine_response_peak"]

SCENARIOS = ("healthy", "quantifiable", "stealthy", "nonstealthy")

#: share of the room below the threshold an attack may use (the rest absorbs noise and transients)
FRACTION = 0.5
#: attack onset [s]: after the observer's and the platoon's initial transients
T_ON = 10.0
#: slope [m/s^2] and filter time constant [s] of the stealthy filtered ramp Delta y1
STEALTHY_SLOPE = 1.0
STEALTHY_T = 1.0

#: sign of eq. (attack_goal) per measurement (our convention: gap, rel_speed maximal; v_i, a_i minimal)
_GOAL_Y = {"gap": +1.0, "rel_speed": +1.0, "v": -1.0, "a": -1.0}


@dataclass(frozen=True)
class SimContext:
    """What every scenario builder needs.

    run : callable(LoopInputs) -> LoopResult (the compiled loop, or the numpy loop)
    """

    params: object
    nd: NumericDesign
    platoon: Platoon
    run: Callable[[LoopInputs], LoopResult]
    n_steps: int
    seed: int
    link: int = 1
    hold: int = 1
    decimate: int = 100
    t_on: float = T_ON

    @property
    def t(self) -> np.ndarray:
        """(K,) sample times."""
        return np.arange(self.n_steps) * self.platoon.dt

    def inputs(self, delta_u=None, delta_y=None, d_car: int = -1, d=None) -> LoopInputs:
        """LoopInputs with zeros where not given."""
        K = self.n_steps
        return LoopInputs(K, self.link, np.zeros(K) if delta_u is None else np.asarray(delta_u, float),
                          np.zeros((K, 4)) if delta_y is None else np.asarray(delta_y, float), d_car,
                          np.zeros(K) if d is None else np.asarray(d, float), self.seed, self.hold,
                          measurement_zeta_bar(self.nd, self.params.zeta_bar), self.decimate)


@dataclass
class Scenario:
    """One scenario: the loop inputs and the attack in the design's coordinates.

    delta : (K, 1+h) Delta = [Delta u; Delta y2] as applied (for comparison with the estimates)
    delta_y1 : (K, p-h) Delta y1 as applied
    reference : the imitated world's result (stealthy only)
    """

    name: str
    description: str
    inputs: LoopInputs
    delta: np.ndarray
    delta_y1: np.ndarray
    meta: dict = field(default_factory=dict)
    reference: LoopResult | None = None
    reference_inputs: LoopInputs | None = None
    healthy: LoopResult | None = None


def attack_goal_signs(nd: NumericDesign) -> np.ndarray:
    """(1+h,) signs of eq. (attack_goal) for Delta = [Delta u; Delta y2]: Delta u maximal (+1)."""
    return np.array([1.0] + [_GOAL_Y[nd.model.outputs[j - 1]] for j in nd.ext.y2])


def eoi_gain(nd: NumericDesign) -> np.ndarray:
    """-G: the steady-state map Delta -> nu_fil (noiseless, Delta y1 = 0; erratum thm:attack_est/sign)."""
    from platoon_smo.codegen.observer import estimate_gain

    _, info = estimate_gain(nd)
    return -info["G"]


def _delta_to_y(nd: NumericDesign, delta: np.ndarray, delta_y1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Delta u (K,), Delta on the four measurements (K, 4)) from Delta (K, 1+h) and Delta y1 (K, p-h)."""
    K = delta.shape[0]
    dy = np.zeros((K, nd.p))
    for i, j in enumerate(nd.ext.y2):
        dy[:, j - 1] = delta[:, 1 + i]
    for i, j in enumerate(nd.ext.y1):
        dy[:, j - 1] = delta_y1[:, i]
    return delta[:, 0].copy(), to_measurements(nd, dy)


def _room(healthy: LoopResult, t: np.ndarray, t_on: float) -> np.ndarray:
    """min_t threshold_j - max_t |nu_fil_j| for t >= t_on, per channel (y order)."""
    sel = t >= t_on
    return np.min(healthy.threshold[sel], axis=0) - np.max(np.abs(healthy.nu_fil[sel]), axis=0)


def _equivalent_system(nd: NumericDesign):
    """(A, B, C, D) of the sliding-mode equivalent dynamics Delta y1 -> nu_fil (noiseless, Delta = 0).

    State [e1; nu_fil]; input [Delta y1; dDelta y1/dt]:
    de1/dt = A11 e1 + A12 H Delta y1; nu = -A21 e1 - A22 H Delta y1 + H dDelta y1/dt;
    dnu_fil/dt = A_nu (nu_fil - nu).
    """
    n1, p, q = nd.A11.shape[0], nd.p, nd.p - nd.h
    H = nd.H
    Cn = -nd.A21
    Dn = np.hstack([-nd.A22 @ H, H])
    A = np.zeros((n1 + p, n1 + p))
    B = np.zeros((n1 + p, 2 * q))
    A[:n1, :n1] = nd.A11
    B[:n1, :q] = nd.A12 @ H
    A[n1:, :n1] = -nd.A_nu @ Cn
    A[n1:, n1:] = nd.A_nu
    B[n1:, :] = -nd.A_nu @ Dn
    return A, B


def sine_response_peak(nd: NumericDesign, omega: float, horizon: float, dt: float = 1e-3) -> np.ndarray:
    """max_t |nu_fil_j(t)| for Delta y1 = sin(omega t) (unit amplitude, all y1 channels) from rest.

    Exact ZOH-free evaluation: the input (sin, omega cos) is itself the output of the oscillator
    dw/dt = [[0, omega], [-omega, 0]] w, so the augmented linear system is propagated with expm.
    """
    A, B = _equivalent_system(nd)
    n, q = A.shape[0], nd.p - nd.h
    W = np.array([[0.0, omega], [-omega, 0.0]])
    # w = [sin(omega t), cos(omega t)]; Delta y1 = w0 on every y1 channel, dDelta y1/dt = omega w1
    Bw = np.zeros((n, 2))
    Bw[:, 0] = B[:, :q].sum(axis=1)
    Bw[:, 1] = omega * B[:, q:].sum(axis=1)
    M = np.zeros((n + 2, n + 2))
    M[:n, :n] = A
    M[:n, n:] = Bw
    M[n:, n:] = W
    Phi = expm(M * dt)
    n1 = nd.A11.shape[0]
    steps = int(round(horizon / dt))
    blk = 256
    X = np.zeros((n + 2, blk))
    x = np.zeros(n + 2)
    x[n + 1] = 1.0  # sin(0) = 0, cos(0) = 1
    for i in range(blk):  # the first block sample by sample, then whole blocks at once
        x = Phi @ x
        X[:, i] = x
    Pb = np.linalg.matrix_power(Phi, blk)
    peak = np.zeros(nd.p)
    done = 0
    while done < steps:
        take = min(blk, steps - done)
        peak = np.maximum(peak, np.abs(X[n1:n, :take]).max(axis=1))
        done += take
        X = Pb @ X
    return peak


def _quantifiable_delta(ctx: SimContext, healthy: LoopResult) -> tuple[np.ndarray, dict]:
    nd = ctx.nd
    t = ctx.t
    mG = eoi_gain(nd)
    room = _room(healthy, t, ctx.t_on)
    signs = attack_goal_signs(nd)
    dbar = nd.Delta_bar
    meta = {"room": room, "fraction": FRACTION, "minus_G": mG, "signs": signs}
    if np.any(room <= 0):
        meta["note"] = "no room below the threshold on some channel in the healthy run: those steps are 0"
    offdiag = mG - np.diag(np.diag(mG))
    if mG.shape[0] == mG.shape[1] and not np.any(offdiag):
        g = np.abs(np.diag(mG))
        with np.errstate(divide="ignore"):
            amp = np.where(g > 0, FRACTION * np.maximum(room, 0) / np.where(g > 0, g, 1), np.inf)
        amp = np.minimum(amp, dbar)
        meta["sizing"] = "diagonal -G: |Delta_j| = min(Delta_bar_j, FRACTION room_j / |G_jj|)"
    else:
        v = np.abs(mG @ (signs * dbar))
        scale = np.min(np.where(v > 0, FRACTION * np.maximum(room, 0) / np.where(v > 0, v, 1), np.inf))
        amp = min(1.0, float(scale)) * dbar
        meta["sizing"] = "common scale c of Delta_bar: |(-G) (signs Delta_bar)|_j c <= FRACTION room_j"
    amp = np.where(np.isfinite(amp), amp, dbar)
    meta["amplitude"] = signs * amp
    delta = np.zeros((ctx.n_steps, 1 + nd.h))
    for i in range(1 + nd.h):
        delta[:, i] = step(t, ctx.t_on, signs[i] * amp[i])
    meta["steady_state_eoi"] = mG @ (signs * amp)
    return delta, meta


def build_scenario(name: str, ctx: SimContext, healthy: LoopResult | None = None) -> Scenario:
    """Construct a scenario's inputs (runs the loop where the construction needs it).

    Parameters
    ----------
    name : one of :data:`SCENARIOS`
    ctx : SimContext
    healthy : the healthy run of the same context, if already computed (reused for sizing)

    Raises
    ------
    ParameterError
        If ``name`` is unknown.
    AssumptionViolated
        For ``stealthy``/``nonstealthy`` on a design whose y1 is not the relative speed alone
        (`thm:undetectable` is stated for y1 = y~(2)).
    """
    if name not in SCENARIOS:
        raise ParameterError(f"unknown scenario {name!r}; expected one of {list(SCENARIOS) + ['all']}")
    nd, K = ctx.nd, ctx.n_steps
    q = nd.p - nd.h
    zero_delta = np.zeros((K, 1 + nd.h))
    zero_y1 = np.zeros((K, q))
    if name == "healthy":
        return Scenario(name, "no attack", ctx.inputs(), zero_delta, zero_y1, {})
    if healthy is None:
        healthy = ctx.run(ctx.inputs())
    if name == "quantifiable":
        delta, meta = _quantifiable_delta(ctx, healthy)
        du, dy = _delta_to_y(nd, delta, zero_y1)
        return Scenario(name, "steps on Delta u and the filtered outputs from t_on, Delta y~(2) = 0 (ass:noH)",
                        ctx.inputs(du, dy), delta, zero_y1, meta, healthy=healthy)
    if [nd.model.outputs[j - 1] for j in nd.ext.y1] != ["rel_speed"]:
        raise AssumptionViolated(f"the {name} scenario follows thm:undetectable, stated for y1 = y~(2) "
                                 f"(relative speed); this design has y1 = y~{list(nd.ext.y1)}")
    if name == "nonstealthy":
        return _nonstealthy_scenario(ctx, healthy, zero_delta)
    return _stealthy_scenario(ctx, healthy)


def _nonstealthy_scenario(ctx: SimContext, healthy: LoopResult, zero_delta: np.ndarray) -> Scenario:
    """The non-stealthy scenario: the quantifiable Delta(3), Delta(4) and the largest sinusoid Delta y1 the EOI has room for."""
    nd, t = ctx.nd, ctx.t
    rel = nd.model.outputs.index("rel_speed")  # per-channel vectors (Delta_y_bar) follow the model's outputs
    dq, qmeta = _quantifiable_delta(ctx, healthy)
    delta = zero_delta.copy()
    delta[:, 2:] = dq[:, 2:]  # Delta(1) = Delta(2) = 0; Delta(3), Delta(4) as in quantifiable
    used = np.abs(eoi_gain(nd) @ delta[-1])
    room = np.maximum(qmeta["room"] - used, 0.0)
    horizon = float(t[-1] - ctx.t_on) if t[-1] > ctx.t_on else 1.0
    best = None
    for om in np.logspace(-1.5, 1.0, 26):
        peak = sine_response_peak(nd, float(om), horizon)
        ok = peak > 1e-12
        amp = float(np.min(FRACTION * room[ok] / peak[ok])) if np.any(ok) else 0.0
        amp = min(amp, float(ctx.params.Delta_y_bar[rel]))
        if best is None or amp > best[1]:
            best = (float(om), amp, peak)
    om, amp, peak = best
    y1 = sinusoid(t, ctx.t_on, amp, om)
    du, dy = _delta_to_y(nd, delta, y1[:, None])
    meta = {"omega": om, "amplitude_y1": amp, "unit_peak_nu_fil": peak, "room_left": room,
            "fraction": FRACTION, "steps": qmeta["amplitude"]}
    return Scenario("nonstealthy", "sinusoidal Delta y1 on the relative speed, Delta(1) = Delta(2) = 0, "
                                   "Delta(3), Delta(4) as in quantifiable", ctx.inputs(du, dy), delta,
                    y1[:, None], meta, healthy=healthy)


def _stealthy_scenario(ctx: SimContext, healthy: LoopResult) -> Scenario:
    """The stealthy scenario of thm:undetectable: car j's data in a world where Delta y1 is a filtered ramp, less the healthy."""
    nd, K, t = ctx.nd, ctx.n_steps, ctx.t
    j = ctx.link
    tau_prev = float(ctx.platoon.tau[j - 1])
    Y, y1, y1d, y1dd = filtered_ramp(t, ctx.t_on, STEALTHY_SLOPE, STEALTHY_T)
    # the input car j-1 must apply (true tau_{j-1}; erratum thm:undetectable/sign), held over each
    # sample and taken at its midpoint so the imitated car's speed follows Delta y1 to O(dt^2)
    tm = t + 0.5 * ctx.platoon.dt
    _, _, md, mdd = filtered_ramp(tm, ctx.t_on, STEALTHY_SLOPE, STEALTHY_T)
    du_gen = tau_prev * mdd + md
    ref_inputs = ctx.inputs(d_car=j - 1, d=du_gen)
    ref = ctx.run(ref_inputs)
    # car j's data in both worlds: received input and noise-free y~ (the noise is identical)
    u_recv_ref = ref.pair[:, 0, 3] + du_gen
    u_recv_real = healthy.pair[:, 0, 3]
    delta_u = u_recv_ref - u_recv_real
    dy = np.zeros((K, 4))
    dy[:, 0] = ref.pair[:, 0, 0] - healthy.pair[:, 0, 0]  # Delta gap = p_{j-1}^ref - p_{j-1}^real
    dy[:, 1] = ref.pair[:, 0, 1] - healthy.pair[:, 0, 1]  # Delta rel_speed = v_{j-1}^ref - v_{j-1}^real
    delta = np.zeros((K, 1 + nd.h))
    delta[:, 0] = delta_u
    rows = observer_rows(nd)
    for i, ch in enumerate(nd.ext.y2):
        delta[:, 1 + i] = dy[:, rows[ch - 1]]
    gen_err = {"delta_y1_vs_filtered_ramp": float(np.max(np.abs(dy[:, 1] - y1))),
               "delta_gap_vs_integral": float(np.max(np.abs(dy[:, 0] - Y))),
               "delta_u_vs_formula_at_t": float(np.max(np.abs(delta_u - (tau_prev * y1dd + y1d))))}
    over = np.flatnonzero(np.any(np.abs(delta) > nd.Delta_bar, axis=1))
    meta = {"slope": STEALTHY_SLOPE, "filter_T": STEALTHY_T, "tau_prev_true": tau_prev,
            "construction": "difference of car j's data between the imitated world and the healthy world",
            "generator_vs_construction": gen_err,
            "exceeds_Delta_bar_from": None if over.size == 0 else float(t[over[0]])}
    meta.update(_proofs_generator_check(ctx.params, nd, t, Y, y1, y1d, y1dd, delta_u, dy))
    return Scenario("stealthy", "stealthy attack of thm:undetectable: Delta y1 a filtered ramp of positive slope",
                    ctx.inputs(delta_u, dy), delta, dy[:, 1:2].copy(), meta, reference=ref,
                    reference_inputs=ref_inputs, healthy=healthy)


def _proofs_generator_check(params, nd, t, Y, y1, y1d, y1dd, delta_u, dy) -> dict:
    """Compare the construction with platoon_smo.proofs.stealthy's generator (layer below), if it is there."""
    try:
        from platoon_smo.proofs.stealthy import stealthy_attack
    except ImportError:
        return {"proofs_stealthy": "not available; generator derived here (Delta u = tau_{i-1} y1'' + y1', "
                                   "Delta gap = int y1)"}
    gen = stealthy_attack(t, y1, y1d, y1dd, order=nd.order, h=nd.h, params=params, variant="true",
                          int_Delta_y1=Y)
    gy = np.asarray(gen["Delta_y"])
    return {"proofs_stealthy": {
        "compared": "platoon_smo.proofs.stealthy.stealthy_attack(variant='true') against the simulated construction",
        "tau_used": gen.get("tau_used"),
        "max_abs_diff_delta_u": float(np.max(np.abs(np.asarray(gen["Delta_u"]) - delta_u))),
        "max_abs_diff_delta_y": [float(np.max(np.abs(gy[c] - dy[:, c]))) for c in range(gy.shape[0])],
        "note": "differences are the O(dt) of sampling Delta u (received at t_k, applied over the sample)"}}


#: variants of the stealthy attack taken straight from a generator formula (no difference construction):
#: name -> (time constant used, sign of Delta gap = sign * int Delta y1)
GENERATOR_VARIANTS = {"generator_true": ("tau_prev", +1.0), "generator_nominal": ("tau_hat", +1.0),
                      "printed": ("tau_hat", -1.0)}


def stealthy_variant_inputs(ctx: SimContext, variant: str) -> tuple[LoopInputs, np.ndarray]:
    """The stealthy attack of a generator formula applied directly (evidence for thm:undetectable errata).

    ``generator_true``: Delta u = tau_{i-1} y1'' + y1', Delta gap = +int y1 (corrected form, true model);
    ``generator_nominal``: tau_hat in place of tau_{i-1} (what car i's model knows);
    ``printed``: statement 3 of thm:undetectable as printed, in our output convention
    (Delta u = tau_hat y1'' + y1', dDelta_(2)/dt = -Delta y1).  Delta y~(3) = Delta y~(4) = 0 in all.

    Returns (LoopInputs, Delta (K, 1+h)).
    """
    if variant not in GENERATOR_VARIANTS:
        raise ParameterError(f"unknown stealthy variant {variant!r}; expected one of {sorted(GENERATOR_VARIANTS)}")
    nd, t = ctx.nd, ctx.t
    which, sign = GENERATOR_VARIANTS[variant]
    tau = float(ctx.platoon.tau[ctx.link - 1]) if which == "tau_prev" else float(ctx.params.tau_hat)
    Y, y1, y1d, y1dd = filtered_ramp(t, ctx.t_on, STEALTHY_SLOPE, STEALTHY_T)
    du = tau * y1dd + y1d
    dy = np.zeros((ctx.n_steps, 4))
    dy[:, 0] = sign * Y
    dy[:, 1] = y1
    delta = np.zeros((ctx.n_steps, 1 + nd.h))
    delta[:, 0] = du
    rows = observer_rows(nd)
    for i, ch in enumerate(nd.ext.y2):
        delta[:, 1 + i] = dy[:, rows[ch - 1]]
    return ctx.inputs(du, dy), delta
