"""The closed loop, sample by sample: what one run takes in and gives back, and a pure numpy loop of it.

One sample k (t_k = k dt) of a string of N cars, link j = car j observing car j-1 (j = 1..N-1):

1. y~_j = [gap, rel_speed, v_j, a_j](s_k) + zeta~_j(k) (+ Delta_y~(k) on the attacked link): the four
   measurements of the car (the Ploeg controller reads them all); the observer reads the rows
   :func:`observer_rows` of them, the model's outputs in the model's order (all four, in order, for Table 1);
   u_recv_j = u_{j-1} + d_{j-1}(k) (+ Delta_u(k) on the attacked link)            (Sec. II-B)
2. the observer of link j steps with u_a = [u_recv_j, u_j], y~_j                     (eqs. (SMO), (EOI))
3. e, de of the Ploeg controller from y~_j; every car advances by the exact ZOH step  (:mod:`.plant`)

The compiled driver (:mod:`.driver`) runs exactly this in C; :func:`run_numpy` runs it with one Python
iteration per sample (the reference for the benchmark and for cross-checks on short horizons).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from platoon_smo.common.errors import ModelError, SignalError
from platoon_smo.designer.numeric import NumericDesign

from .noise import loss_draws, noise_block
from .plant import Platoon
from .rates import LOST_MODES as _LOST_MODES

__all__ = ["LoopInputs", "LoopResult", "run_numpy", "MONITOR_FIELDS", "observer_initial_state",
           "ReferenceLinkObserver", "MEASUREMENTS", "observer_rows", "to_measurements", "measurement_zeta_bar",
           "LOST_MODES", "SampleHold"]

#: what the observer gets while a V2V message is lost: the last message held, or NaN (the controller holds)
LOST_MODES = _LOST_MODES

#: the four measurements of every follower in the loop, in the order of y_meas and delta_y
MEASUREMENTS = ("gap", "rel_speed", "v", "a")

#: full-rate arrays recorded for the monitored link
MONITOR_FIELDS = ("y_meas", "u_recv", "nu_fil", "threshold", "alarm", "estimate")


@dataclass(frozen=True)
class LoopInputs:
    """Everything a run needs besides the platoon and the observer.

    Attributes
    ----------
    n_steps : number of samples K (t_k = k dt, k = 0..K-1)
    link : attacked (and monitored) link j in 1..N-1 (car j observes car j-1)
    delta_u : (K,) injection on the received u_{j-1} of that link
    delta_y : (K, 4) injection on the four measurements of that link (:data:`MEASUREMENTS` order; a row the
        observer does not read still reaches the controller)
    d_car : car whose engine gets the additive input d (-1: none)
    d : (K,) that input (the imitated world of the stealthy scenario)
    seed, hold, zeta_bar : noise (:mod:`.noise`); zeta_bar (4,) per measurement (:func:`measurement_zeta_bar`)
    decimate : samples between rows of the decimated per-car record
    n_hold_y : (4,) samples between refreshes of each measurement (sample-and-hold, every link, from k = 0):
        the value at a refresh sample (truth + noise + attack) reaches the observer and the controller until
        the next; 1 = every sample
    n_hold_u : samples between the V2V messages u_{j-1} (every link)
    loss : probability that a message (never the first) is lost, i.i.d. and seeded (:func:`.noise.loss_draws`)
    lost : :data:`LOST_MODES`: while the last message is lost the observer gets it held ("hold") or NaN
        ("nan", the policy detector only); the controller always holds the last message received
    """

    n_steps: int
    link: int
    delta_u: np.ndarray
    delta_y: np.ndarray
    d_car: int
    d: np.ndarray
    seed: int
    hold: int
    zeta_bar: np.ndarray
    decimate: int = 100
    n_hold_y: tuple = (1, 1, 1, 1)
    n_hold_u: int = 1
    loss: float = 0.0
    lost: str = "hold"

    @property
    def rates_default(self) -> bool:
        """Every measurement and message refreshed every sample, nothing lost: the loop without rates."""
        return tuple(self.n_hold_y) == (1, 1, 1, 1) and self.n_hold_u == 1 and self.loss == 0.0

    def _validate_rates(self) -> None:
        hy = tuple(self.n_hold_y)
        if len(hy) != 4 or not all(isinstance(h, (int, np.integer)) and not isinstance(h, bool) and h >= 1
                                   for h in hy):
            raise SignalError(f"n_hold_y must be 4 integers >= 1 (samples per refresh of {list(MEASUREMENTS)}); "
                              f"got {self.n_hold_y!r}")
        if isinstance(self.n_hold_u, bool) or not isinstance(self.n_hold_u, (int, np.integer)) or self.n_hold_u < 1:
            raise SignalError(f"n_hold_u must be an integer >= 1 (samples per V2V message); got {self.n_hold_u!r}")
        if not 0.0 <= self.loss <= 1.0:
            raise SignalError(f"loss must be a probability in [0, 1]; got {self.loss!r}")
        if self.lost not in LOST_MODES:
            raise SignalError(f"lost must be one of {list(LOST_MODES)}; got {self.lost!r}")

    def validate(self, n_cars: int) -> None:
        """Raise SignalError naming the first bad field."""
        K = self.n_steps
        if K < 1:
            raise SignalError(f"n_steps must be >= 1; got {K}")
        if not 1 <= self.link <= n_cars - 1:
            raise SignalError(f"the attacked link must be in 1..{n_cars - 1}; got {self.link}")
        if not -1 <= self.d_car <= n_cars - 1:
            raise SignalError(f"d_car must be -1 or a car index in 0..{n_cars - 1}; got {self.d_car}")
        for name, shape in (("delta_u", (K,)), ("delta_y", (K, 4)), ("d", (K,))):
            a = getattr(self, name)
            if a.shape != shape:
                raise SignalError(f"{name} must have shape {shape}; got {a.shape}")
            if not np.all(np.isfinite(a)):
                bad = int(np.flatnonzero(~np.isfinite(a.reshape(K, -1)).any(axis=1))[0])
                raise SignalError(f"{name} must be finite; first non-finite value at sample {bad}")
        if self.decimate < 1:
            raise SignalError(f"decimate must be >= 1; got {self.decimate}")
        zb = np.asarray(self.zeta_bar)
        if zb.shape != (len(MEASUREMENTS),):
            raise SignalError(f"zeta_bar must have one bound per measurement {list(MEASUREMENTS)}; got shape "
                              f"{zb.shape} (measurement_zeta_bar maps a model's per-channel vector)")
        self._validate_rates()


class SampleHold:
    """The sensor rates and the V2V loss of :func:`run_numpy`, every link (sim_driver.c's sim_measure in numpy).

    :meth:`apply` takes the fresh (N-1, 4) measurements and (N-1,) received inputs of sample k and returns
    the held ones: (y the observer and the controller read, u the controller reads, u the observer reads).
    ``n_lost`` (N-1,) counts the lost messages.
    """

    def __init__(self, inputs: LoopInputs, n_links: int):
        self.inp = inputs
        self.y = np.zeros((n_links, 4))
        self.u = np.zeros(n_links)
        self.lost = np.zeros(n_links, dtype=bool)
        self.n_lost = np.zeros(n_links, dtype=np.int64)
        self.hy = np.asarray(inputs.n_hold_y, dtype=np.int64)
        n_msg = (inputs.n_steps - 1) // inputs.n_hold_u + 1
        self.draws = loss_draws(inputs.seed, 0, n_msg, n_links) if inputs.loss > 0 else None

    def apply(self, k: int, y: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The held (y, u for the controller, u for the observer) of sample k from its fresh values."""
        fresh = k % self.hy == 0
        self.y[:, fresh] = y[:, fresh]
        if k % self.inp.n_hold_u == 0:
            m = k // self.inp.n_hold_u
            self.lost[:] = False if self.draws is None or m == 0 else self.draws[m] < self.inp.loss
            self.n_lost += self.lost
            self.u[~self.lost] = u[~self.lost]
        u_obs = np.where(self.lost, np.nan, self.u) if self.inp.lost == "nan" else self.u
        return self.y.copy(), self.u.copy(), u_obs


@dataclass
class LoopResult:
    """What a run gives back.

    Full rate (K samples) for the monitored link: ``y_meas`` (K, 4) the attacked noisy measurements
    (:data:`MEASUREMENTS`), ``u_recv`` (K,), ``nu_fil`` (K, p), ``threshold`` (K, p) upper and ``threshold_lo``
    (K, p) lower thresholds (design order y = [y1; z]), ``alarm`` (K,) uint8, ``estimate`` (K, 1+h),
    ``gap``, ``rel_speed`` (K,) true values, ``pair`` (K, 2, 4) the states [p, v, a, u] of cars j-1 and j.
    Decimated (every ``decimate`` samples, from k = 0): ``states`` (M, N, 4) = [p, v, a, u] per car.
    Per link, full rate: ``first_alarm`` (N-1,) sample index or -1, ``first_crash`` (N-1,) sample index
    of the first gap <= 0 or -1, ``crash_rel_speed`` (N-1,), ``min_gap`` (N-1,).
    ``policy``: what the compiled loop's policy detector adds (armed, bridged samples, trust points).
    """

    dt: float
    decimate: int
    y_meas: np.ndarray
    u_recv: np.ndarray
    nu_fil: np.ndarray
    threshold: np.ndarray
    threshold_lo: np.ndarray
    alarm: np.ndarray
    estimate: np.ndarray
    gap: np.ndarray
    rel_speed: np.ndarray
    pair: np.ndarray
    states: np.ndarray
    first_alarm: np.ndarray
    first_crash: np.ndarray
    crash_rel_speed: np.ndarray
    min_gap: np.ndarray
    link: int = 1
    backend: str = "numpy"
    extra: dict = field(default_factory=dict)
    #: the policy detector's PolicyTrace (platoon_smo.simulation.driver), None for the raw step
    policy: object | None = None

    @property
    def t(self) -> np.ndarray:
        """(K,) sample times."""
        return np.arange(self.gap.shape[0]) * self.dt


def recording_buffers(K: int, N: int, decimate: int, p: int = 4, n_delta: int = 4) -> dict[str, np.ndarray]:
    """The arrays a run fills, keyed by the :class:`LoopResult` field they become (zeros; per-link markers -1,
    min_gap +inf).  Both backends (:func:`run_numpy`, platoon_smo.simulation.driver) record into these.
    ``p``: the observer's outputs (columns of nu_fil and the thresholds); ``n_delta`` = 1 + h (the estimate).

    Examples
    --------
    >>> b = recording_buffers(K=5, N=3, decimate=2)
    >>> b["nu_fil"].shape, b["states"].shape, b["first_alarm"].tolist(), b["min_gap"].tolist()
    ((5, 4), (3, 3, 4), [-1, -1], [inf, inf])
    """
    out = {k: np.zeros((K, p)) for k in ("nu_fil", "threshold", "threshold_lo")}
    out.update({"y_meas": np.zeros((K, 4)), "estimate": np.zeros((K, n_delta))})
    out.update({"u_recv": np.zeros(K), "alarm": np.zeros(K, dtype=np.uint8), "gap": np.zeros(K),
                "rel_speed": np.zeros(K), "pair": np.zeros((K, 2, 4)),
                "states": np.zeros(((K - 1) // decimate + 1, N, 4)),
                "first_alarm": -np.ones(N - 1, dtype=np.int64), "first_crash": -np.ones(N - 1, dtype=np.int64),
                "crash_rel_speed": np.zeros(N - 1), "min_gap": np.full(N - 1, np.inf)})
    return out


def run_numpy(platoon: Platoon, inputs: LoopInputs, make_observer) -> LoopResult:
    """The closed loop with one Python iteration per sample (numpy arrays for the N cars).

    Parameters
    ----------
    platoon : Platoon
    inputs : LoopInputs
    make_observer : callable(link j, s0 (N, 4)) -> object with ``step(u_a (2,), y (4,)) -> dict`` giving
        ``nu_fil`` (p,), ``threshold`` (p,), ``threshold_lo`` (p,), ``alarm`` (0/1), ``estimate`` (1+h,);
        ``y`` is the four measurements (the observer picks its rows); attributes ``p``, ``n_delta`` (default 4)

    Returns
    -------
    LoopResult
    """
    N = platoon.n
    inputs.validate(N)
    K, link, M = inputs.n_steps, inputs.link, inputs.decimate
    obs = [make_observer(j, platoon.s0) for j in range(1, N)]
    s = platoon.s0.copy()
    out = recording_buffers(K, N, M, getattr(obs[0], "p", 4), getattr(obs[0], "n_delta", 4))
    u_recv_rec, alarm_rec, gap_rec, rel_rec = out["u_recv"], out["alarm"], out["gap"], out["rel_speed"]
    pair, states, first_alarm, first_crash = out["pair"], out["states"], out["first_alarm"], out["first_crash"]
    crash_rel = out["crash_rel_speed"]
    w = np.zeros((N, 4))
    dvec = np.zeros(N)
    chunk = 4096
    holds = None if inputs.rates_default else SampleHold(inputs, N - 1)
    for k in range(K):
        if k % chunk == 0:
            zeta = noise_block(inputs.seed, k, min(K, k + chunk), N - 1, inputs.zeta_bar, inputs.hold)
        if k % M == 0:
            states[k // M] = s
        pair[k] = s[link - 1:link + 1]
        dvec[:] = 0.0
        if inputs.d_car >= 0:
            dvec[inputs.d_car] = inputs.d[k]
        y_true = platoon.measure(s)
        y = y_true + zeta[k % chunk]
        y[link - 1] += inputs.delta_y[k]
        u_recv = s[:-1, 3] + dvec[:-1]
        u_recv[link - 1] += inputs.delta_u[k]
        u_obs = u_recv
        if holds is not None:
            y, u_recv, u_obs = holds.apply(k, y, u_recv)
        for j in range(1, N):
            o = obs[j - 1].step(np.array([u_obs[j - 1], s[j, 3]]), y[j - 1])
            if o["alarm"] and first_alarm[j - 1] < 0:
                first_alarm[j - 1] = k
            if j == link:
                out["nu_fil"][k] = o["nu_fil"]
                out["threshold"][k] = o["threshold"]
                out["threshold_lo"][k] = o["threshold_lo"]
                out["estimate"][k] = o["estimate"]
                alarm_rec[k] = o["alarm"]
        g = y_true[:, 0]
        np.minimum(out["min_gap"], g, out=out["min_gap"])
        newc = (g <= 0) & (first_crash < 0)
        first_crash[newc] = k
        crash_rel[newc] = y_true[newc, 1]
        out["y_meas"][k] = y[link - 1]
        u_recv_rec[k] = u_obs[link - 1]
        gap_rec[k] = y_true[link - 1, 0]
        rel_rec[k] = y_true[link - 1, 1]
        e, de = platoon.controller_inputs(y)
        w[1:, 0] = e
        w[1:, 1] = de
        w[1:, 2] = u_recv
        w[:, 3] = dvec
        s = np.einsum("nij,nj->ni", platoon.Ad, s) + np.einsum("nij,nj->ni", platoon.Bd, w)
    n_lost = holds.n_lost if holds is not None else np.zeros(N - 1, dtype=np.int64)
    return LoopResult(platoon.dt, M, **out, link=link, extra={"n_lost": n_lost})


def observer_rows(nd: NumericDesign) -> tuple[int, ...]:
    """0-based rows of :data:`MEASUREMENTS` the observer of ``nd`` reads: its model's outputs, in the model's order.

    Raises
    ------
    ModelError
        If the model has an output the loop does not measure, or its physical state is not the two-car
        x~ = [p, v, a] of cars i-1 and i.

    Examples
    --------
    >>> from types import SimpleNamespace as S
    >>> observer_rows(S(model=S(outputs=("gap", "rel_speed", "v"), n0=6)))
    (0, 1, 2)
    """
    outs = tuple(nd.model.outputs)
    bad = [o for o in outs if o not in MEASUREMENTS]
    if bad or len(set(outs)) != len(outs) or getattr(nd.model, "n0", 6) != 6:
        raise ModelError(f"the closed loop measures {list(MEASUREMENTS)} of the two-car state; model "
                         f"{getattr(nd.model, 'name', '?')!r} has outputs {list(outs)}")
    return tuple(MEASUREMENTS.index(o) for o in outs)


def to_measurements(nd: NumericDesign, dy: np.ndarray) -> np.ndarray:
    """(K, 4) injection on the four measurements from (K, p) in the model's y~ order (zero on the unread rows)."""
    dy = np.asarray(dy, dtype=float)
    out = np.zeros((dy.shape[0], len(MEASUREMENTS)))
    out[:, list(observer_rows(nd))] = dy
    return out


def measurement_zeta_bar(nd: NumericDesign, zeta_bar) -> np.ndarray:
    """(4,) noise bounds of the four measurements from the model's per-channel ``zeta_bar`` (model order).

    A measurement the model does not have gets 0: the parameters give it no noise bound (for Table 1,
    the identity).
    """
    zb = np.asarray(zeta_bar, dtype=float)
    rows = list(observer_rows(nd))
    if zb.shape != (len(rows),):
        raise SignalError(f"zeta_bar must have one bound per output {list(nd.model.outputs)}; got shape {zb.shape}")
    out = np.zeros(len(MEASUREMENTS))
    out[rows] = zb
    return out


def observer_initial_state(nd: NumericDesign, platoon: Platoon, link: int) -> tuple[np.ndarray, np.ndarray]:
    """x~(0) = [p, v, a] of cars j-1 and j (true initial state) and z(0) = y2 of the noise-free y~(0)."""
    s0 = platoon.s0
    xt0 = np.concatenate([s0[link - 1, :3], s0[link, :3]])
    y0 = platoon.measure(s0)[link - 1][list(observer_rows(nd))]
    z0 = np.array([y0[j - 1] for j in nd.ext.y2], dtype=float)
    return xt0, z0


class ReferenceLinkObserver:
    """platoon_smo.codegen.reference.ReferenceObserver (the numpy observer) behind the interface of :func:`run_numpy`.

    Uses the same default runtime configuration as the generated bundle
    (:func:`platoon_smo.codegen.bundle.default_config`), so it runs the same equations as the C step.
    """

    def __init__(self, nd: NumericDesign, platoon: Platoon, link: int, method: str | None = None, cfg=None):
        from platoon_smo.codegen.bundle import default_config
        from platoon_smo.codegen.reference import ReferenceObserver

        self.ref = ReferenceObserver(nd, platoon.dt, nd.params.method if method is None else method)
        self.par = (cfg or default_config(nd, dt=platoon.dt)).par()  # same one-sample band margin as the bundle
        xt0, z0 = observer_initial_state(nd, platoon, link)
        self.s, self.ev = self.ref.init(xt0, z0, self.par)
        self.rows = list(observer_rows(nd))
        self.p, self.n_delta = nd.p, 1 + nd.h

    @classmethod
    def factory(cls, nd: NumericDesign, platoon: Platoon, method: str | None = None, cfg=None):
        """make_observer(link, s0) for :func:`run_numpy`."""
        return lambda link, s0: cls(nd, platoon, link, method, cfg)

    def step(self, u_a: np.ndarray, y: np.ndarray) -> dict:
        """One sample: the values at t_k, then the state advances."""
        r = self.ref.step(self.s, self.ev, u_a, np.asarray(y)[self.rows], self.par)
        self.s, self.ev = r["s_next"], r["ev_next"]
        return {"nu_fil": r["nu_fil"], "threshold": r["thr_hi"], "threshold_lo": r["thr_lo"],
                "alarm": int(np.any(r["alarm"])), "estimate": r["estimate"]}
