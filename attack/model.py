"""The linear model the attack programs optimise over: platoon, Ploeg controller, SMO error in sliding, EOI.

Symbols (paper -> code): A11, A12, A21, A22, E1, E2, F1, F2, H, A_nu, rho, Delta = [Delta_u; Delta_y2],
Delta_y1, eta = [eta~; zeta_2], e1 = x1_hat - x1, nu_eq (equivalent output injection), nu_fil (EOI).

While the observer of eq. (SMO) slides (e_y = 0, noiseless: e2 = H Delta_y1), eq. (SMO_err_dyn) gives::

    de1/dt = A11 e1 + A12 H Delta_y1 - F1 Delta - E1 eta
    nu_eq  = H dDelta_y1/dt - A21 e1 - A22 H Delta_y1 + F2 Delta + E2 eta
    dnu_fil/dt = A_nu (nu_fil - nu_eq)                                   (eq. (EOI))

(from de2/dt = H dDelta_y1/dt and A22^s H Delta_y1 + A22^{-s} H Delta_y1 = A22 H Delta_y1).  The
sign of F2 Delta is + (erratum ``lem:attack_est/F2_sign``: `lem:attack_est` prints -F2 Delta).
The true world: car i-1 drives at constant speed (u_{i-1} = 0, true tau_{i-1}); car i applies the
controller of Sec. II-A to the *attacked* data::

    du_i/dt = -u_i/h_ref + kp e + kd de + (u_{i-1} + Delta_u)/h_ref
    e = y~a(1) - (r + h_ref y~a(3)),   de = y~a(2) - h_ref y~a(4),   y~a = C x~ + c~ + Delta_y~

and eta~ = (r_tau - 1)(u_{i-1} - a_{i-1}) with the true u_{i-1} (zeta_2 = 0: noiseless).

Every signal is linear in the state X = [x~ (6); u_i; 1; e1 (n-p); nu_fil (p); g] of one LTI system
whose input w (held constant between samples) parametrises the attack of one class through the
attack generator g (:class:`Generator`).  :func:`discretise` gives the exact zero-order-hold
discretisation (platoon_smo.common.portable.zoh: the exponential of the augmented matrix), so the programs are
exact at the samples.  Every number here is computed without BLAS or LAPACK (portable ``mm``, ``mv``,
``expm``: IEEE operations in a fixed order), so the programs' data, and with them the solvers' optimal points,
are the same on every CPU.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from platoon_smo.common.channels import channel_names, csv_column
from platoon_smo.common.errors import ModelError, ParameterError
from platoon_smo.common.portable import mm, mv, zoh
from platoon_smo.designer.numeric import NumericDesign
from platoon_smo.simulation.loop import MEASUREMENTS

__all__ = ["CLASSES", "Generator", "AttackModel", "Discrete", "generator", "build_model", "discretise",
           "ATTACK_NAMES"]

#: the attack classes of Sec. III-B (def:stealthy, def:quantifiable, def:nonstealthy)
CLASSES = ("quantifiable", "stealthy", "nonstealthy")

#: the injections on u and on the four measurements [gap, rel_speed, v, a] of the loop (the columns attack_u,
#: attack_gap, attack_rel_speed, attack_v, attack_a of ``simulate``, platoon_smo.common.channels.csv_column);
#: a measurement the model does not have is never attacked here
ATTACK_NAMES = tuple(csv_column("attack", m) for m in ("u",) + MEASUREMENTS)


#: the four measurements [gap, rel_speed, v, a] as rows over x~ = [p_prev, v_prev, a_prev, p, v, a]
_KINEMATICS = ((1, 0, 0, -1, 0, 0), (0, 1, 0, 0, -1, 0), (0, 0, 0, 0, 1, 0), (0, 0, 0, 0, 0, 1))


def _family(nd: NumericDesign) -> str:
    """The model's name without its sensor choice (``cacc2[gap,rel_speed,v]`` -> ``cacc2``)."""
    return nd.model.name.split("[", 1)[0]


@dataclass(frozen=True)
class Generator:
    """Attack generator of one class: dg/dt = Ag g + Bg w; attacks [Delta_u; Delta_y~] = Ca g + Da w.

    ``Cd, Dd`` give dDelta_y1/dt (the derivative the equivalent injection needs).
    """

    name: str
    Ag: np.ndarray  #: (ng, ng)
    Bg: np.ndarray  #: (ng, nw)
    Ca: np.ndarray  #: (1+p, ng): rows [Delta_u, Delta_y~(1..p)] (y~ order)
    Da: np.ndarray  #: (1+p, nw)
    Cd: np.ndarray  #: (p-h, ng): dDelta_y1/dt
    Dd: np.ndarray  #: (p-h, nw)
    w_names: tuple[str, ...]  #: names of the decision inputs
    g_names: tuple[str, ...]  #: names of the generator states

    @property
    def ng(self) -> int:
        """Number of generator states."""
        return self.Ag.shape[0]

    @property
    def nw(self) -> int:
        """Number of decision inputs per sample."""
        return self.Bg.shape[1]


def generator(nd: NumericDesign, cls: str) -> Generator:
    """The attack parametrisation of class ``cls`` for design ``nd``.

    * ``quantifiable`` (ass:noH, Delta_y1 = 0): w = Delta = [Delta_u; Delta_y2], held between samples.
    * ``nonstealthy`` (everything): w = [Delta; dDelta_y1/dt], state g = Delta_y1 (piecewise linear).
    * ``stealthy`` (output invariance, `thm:undetectable` for the chosen design y1 = y~(2)):
      w = d^2 Delta_y1/dt^2, g = [Delta_y1, dDelta_y1/dt, Delta_gap] with
      Delta_u = tau_{i-1} d^2Delta_y1/dt^2 + dDelta_y1/dt, dDelta_gap/dt = +Delta_y1, Delta_v = Delta_a = 0.
      The attacker knows the true tau_{i-1} (errata ``thm:undetectable/tau`` and ``thm:undetectable/delta2_sign``: the printed
      statement 3 has dDelta_(2)/dt = -Delta y1 and Delta_(1) = -tau_hat Delta_y1'' - Delta_y1', which
      with our output signs (Delta = attacked - true, rel_speed = v_{i-1} - v_i) become the + forms).

    Derivation of the stealthy generator (kinematics of the imitated world): the attacker makes car i's
    data those of a healthy world in which car i-1 really applied u_a = u_{i-1} + Delta_u.  Car i's own
    states are the same in both worlds (it applies the same control to the same data), so the
    measurement differences are Delta_v = Delta_a = 0, Delta_rel = v_{i-1}^imit - v_{i-1} = Delta_y1 and
    Delta_gap = p_{i-1}^imit - p_{i-1}, whose derivative is Delta_y1; the leader's lag
    tau_{i-1} da/dt = u - a then gives Delta_u = tau_{i-1} Delta_y1'' + Delta_y1'.

    Raises
    ------
    ParameterError
        If ``cls`` is not one of :data:`CLASSES`.
    ModelError
        For ``stealthy`` on a design whose y1 is not the relative speed alone (the derivation needs it).
    """
    if cls not in CLASSES:
        raise ParameterError(f"attack class must be one of {list(CLASSES)}; got {cls!r}")
    p, h = nd.p, nd.h
    y1 = [j - 1 for j in nd.ext.y1]  # 0-based y~ channels of y1
    y2 = [j - 1 for j in nd.ext.y2]
    na = 1 + p
    if cls == "quantifiable":
        nw = 1 + h
        Da = np.zeros((na, nw))
        Da[0, 0] = 1.0
        for k, j in enumerate(y2):
            Da[1 + j, 1 + k] = 1.0
        return Generator(cls, np.zeros((0, 0)), np.zeros((0, nw)), np.zeros((na, 0)), Da,
                         np.zeros((p - h, 0)), np.zeros((p - h, nw)),
                         ("Delta_u",) + tuple(f"Delta_y{j + 1}" for j in y2), ())
    if cls == "nonstealthy":
        nw = 1 + h + (p - h)
        ng = p - h
        Bg = np.zeros((ng, nw))
        Bg[:, 1 + h:] = np.eye(p - h)
        Ca = np.zeros((na, ng))
        Da = np.zeros((na, nw))
        Da[0, 0] = 1.0
        for k, j in enumerate(y2):
            Da[1 + j, 1 + k] = 1.0
        for k, j in enumerate(y1):
            Ca[1 + j, k] = 1.0
        Dd = np.zeros((p - h, nw))
        Dd[:, 1 + h:] = np.eye(p - h)
        return Generator(cls, np.zeros((ng, ng)), Bg, Ca, Da, np.zeros((p - h, ng)), Dd,
                         ("Delta_u",) + tuple(f"Delta_y{j + 1}" for j in y2)
                         + tuple(f"dDelta_y{j + 1}/dt" for j in y1),
                         tuple(f"Delta_y{j + 1}" for j in y1))
    # stealthy
    outs = list(nd.model.outputs)
    if _family(nd) != "cacc2" or [outs[j - 1] for j in nd.ext.y1] != ["rel_speed"] or "gap" not in outs:
        raise ModelError(f"the stealthy generator is derived for model cacc2 with y1 = y~(2) (rel_speed) and the gap "
                         f"measured; got model {nd.model.name!r}, y1 = {list(nd.ext.y1)}")
    i_gap, i_rel = outs.index("gap"), outs.index("rel_speed")
    tau_prev = nd.params.tau_prev
    Ag = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])  # [Dy1, Dy1', Dgap]
    Bg = np.array([[0.0], [1.0], [0.0]])
    Ca = np.zeros((na, 3))
    Da = np.zeros((na, 1))
    Ca[0, 1] = 1.0  # Delta_u = Dy1' + tau_prev Dy1''
    Da[0, 0] = tau_prev
    Ca[1 + i_gap, 2] = 1.0  # Delta gap
    Ca[1 + i_rel, 0] = 1.0  # Delta rel_speed = Delta_y1
    Cd = np.array([[0.0, 1.0, 0.0]])
    return Generator(cls, Ag, Bg, Ca, Da, Cd, np.zeros((1, 1)), ("d2Delta_y1/dt2",),
                     ("Delta_y1", "dDelta_y1/dt", "Delta_gap"))


@dataclass(frozen=True)
class AttackModel:
    """Continuous-time LTI dX/dt = A X + B w with named linear outputs Y = C X + D w.

    ``outputs[name] = (C, D)``; names: ``gap``, ``rel_speed`` (true), ``attack`` (1+4 rows: Delta_u and the
    four measurements [gap, rel_speed, v, a]; zero on a measurement outside the model),
    ``Delta`` (1+h, design order), ``nu_eq`` (p), ``nu_fil`` (p), ``u`` (car i's control).
    """

    nd: NumericDesign
    gen: Generator
    A: np.ndarray
    B: np.ndarray
    outputs: dict
    state_names: tuple[str, ...]
    X0: np.ndarray  #: Table 1 initial state, observer converged (e1 = 0, nu_fil = 0), no attack

    @property
    def nx(self) -> int:
        """Number of states."""
        return self.A.shape[0]

    @property
    def nw(self) -> int:
        """Number of decision inputs per sample."""
        return self.B.shape[1]

    def out(self, name: str, X: np.ndarray, W: np.ndarray) -> np.ndarray:
        """Output ``name`` at rows of X (k, nx) with inputs W (k, nw)."""
        C, D = self.outputs[name]
        return mm(X, C.T) + mm(W, D.T)


@dataclass(frozen=True)
class _Layout:
    """Where each part of X = [x~ (6); u_i; 1; e1 (n-p); nu_fil (p); g] starts."""

    n1: int  #: n - p, the length of e1
    p: int  #: the number of channels of y
    ng: int  #: the generator's states
    nw: int  #: the decision inputs
    i_x: int = 0
    i_u: int = 6
    i_one: int = 7
    i_e1: int = 8

    @property
    def i_nu(self) -> int:
        """First index of nu_fil."""
        return self.i_e1 + self.n1

    @property
    def i_g(self) -> int:
        """First index of the generator's states g."""
        return self.i_nu + self.p

    @property
    def nx(self) -> int:
        """Number of states."""
        return self.i_g + self.ng


@dataclass(frozen=True)
class _Maps:
    """The linear maps on [X; w] the blocks of the model are made of (rows over X, then over w)."""

    Csym: np.ndarray  #: (4, 6) the four measurements [gap, rel_speed, v, a] over x~
    ctil: np.ndarray  #: (4,) their constant c~
    Ca: np.ndarray  #: (1+4, nx) attacks [Delta_u; the four measurements]
    Da: np.ndarray  #: (1+4, nw)
    Cy: np.ndarray  #: (4, nx) the attacked measurements y~a = C x~ + c~ + Delta_y~
    Dy: np.ndarray  #: (4, nw)


def _maps(nd: NumericDesign, gen: Generator, rows, lay: _Layout) -> _Maps:
    """The measurements the controller reads (the model's rows, the kinematics for the others) and the attack maps
    moved onto the four measurements."""
    from platoon_smo.simulation.loop import MEASUREMENTS

    if nd.model.C.free_symbols != set():  # pragma: no cover - cacc2's C is numeric
        raise ModelError("C must be numeric")
    Cmod = np.array(nd.model.C.subs({}).evalf(), dtype=float)
    Csym = np.array(_KINEMATICS, dtype=float)
    Csym[list(rows)] = Cmod
    ctil = np.array([-nd.params.L, 0.0, 0.0, 0.0])
    nx, nw, na = lay.nx, lay.nw, 1 + len(MEASUREMENTS)
    Cm = np.zeros((1 + nd.p, nx))  # rows Delta_u, then the model's outputs (y~ order)
    Cm[:, lay.i_g:] = gen.Ca
    Ca, Da = np.zeros((na, nx)), np.zeros((na, nw))
    Ca[[0, *(1 + r for r in rows)]] = Cm
    Da[[0, *(1 + r for r in rows)]] = gen.Da
    Cy = np.zeros((len(MEASUREMENTS), nx))
    Cy[:, lay.i_x:lay.i_x + 6] = Csym
    Cy[:, lay.i_one] = ctil
    Cy += Ca[1:]
    return _Maps(Csym, ctil, Ca, Da, Cy, Da[1:])


def _platoon(nd: NumericDesign, maps: _Maps, lay: _Layout, A: np.ndarray, B: np.ndarray) -> None:
    """Fill in the leader (constant speed, u_{i-1} = 0, true tau_{i-1}), the follower and the Ploeg controller on
    the attacked data (u_received = 0 + Delta_u)."""
    P = nd.params
    tp, t, hr, i_u = P.tau_prev, P.tau, P.h_ref, lay.i_u
    A[0, 1] = 1.0
    A[1, 2] = 1.0
    A[2, 2] = -1.0 / tp
    A[3, 4] = 1.0
    A[4, 5] = 1.0
    A[5, 5] = -1.0 / t
    A[5, i_u] = 1.0 / t
    Cy, Dy = maps.Cy, maps.Dy
    e_row = Cy[0] - P.h_ref * Cy[2]
    e_row[lay.i_one] -= P.r
    e_D = Dy[0] - hr * Dy[2]
    de_row = Cy[1] - hr * Cy[3]
    de_D = Dy[1] - hr * Dy[3]
    A[i_u] += P.kp * e_row + P.kd * de_row + maps.Ca[0] / hr
    A[i_u, i_u] += -1.0 / hr
    B[i_u] += P.kp * e_D + P.kd * de_D + maps.Da[0] / hr


def _observer(nd: NumericDesign, gen: Generator, rows, maps: _Maps, lay: _Layout, A: np.ndarray, B: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Fill in the sliding error e1 and the EOI nu_fil (eqs. (SMO_err_dyn), (EOI)); return (CD, DD, Ceq, Deq), the
    maps of Delta = [Delta_u; Delta_y2] and of nu_eq.  Every product is :func:`~platoon_smo.common.portable.mm`'s
    (no BLAS: the same bits on every CPU)."""
    p, h, nx, nw = nd.p, nd.h, lay.nx, lay.nw
    i_e1, i_nu, i_g = lay.i_e1, lay.i_nu, lay.i_g
    Ca, Da = maps.Ca, maps.Da
    y1 = [j - 1 for j in nd.ext.y1]
    y2 = [j - 1 for j in nd.ext.y2]
    CD = np.vstack([Ca[0]] + [Ca[1 + rows[j]] for j in y2])
    DD = np.vstack([Da[0]] + [Da[1 + rows[j]] for j in y2])
    Cy1 = np.vstack([Ca[1 + rows[j]] for j in y1]) if y1 else np.zeros((0, nx))
    Dy1 = np.vstack([Da[1 + rows[j]] for j in y1]) if y1 else np.zeros((0, nw))
    Cdy1 = np.zeros((p - h, nx))
    Cdy1[:, i_g:] = gen.Cd
    Ddy1 = gen.Dd
    Ceta = np.zeros((1 + h, nx))
    Ceta[0, 2] = -(nd.params.r_tau - 1.0)  # eta~ = (r_tau - 1)(u_{i-1} - a_{i-1}), u_{i-1} = 0
    A12H, A22H = mm(nd.A12, nd.H), mm(nd.A22, nd.H)
    A[i_e1:i_nu, i_e1:i_nu] += nd.A11
    A[i_e1:i_nu] += mm(A12H, Cy1) - mm(nd.F1, CD) - mm(nd.E1, Ceta)
    B[i_e1:i_nu] += mm(A12H, Dy1) - mm(nd.F1, DD)
    Ceq = mm(nd.H, Cdy1) - mm(A22H, Cy1) + mm(nd.F2, CD) + mm(nd.E2, Ceta)
    Ceq[:, i_e1:i_nu] -= nd.A21
    Deq = mm(nd.H, Ddy1) - mm(A22H, Dy1) + mm(nd.F2, DD)
    Anu = nd.A_nu
    A[i_nu:i_g] += -mm(Anu, Ceq)
    A[i_nu:i_g, i_nu:i_g] += Anu
    B[i_nu:i_g] += -mm(Anu, Deq)
    return CD, DD, Ceq, Deq


def build_model(nd: NumericDesign, cls: str) -> AttackModel:
    """Assemble the platoon + controller + sliding-observer error + EOI + attack generator of ``cls``.

    Raises
    ------
    ParameterError, ModelError
        From :func:`generator`; ModelError also if the model is not the two-car cacc2 family.
    """
    from platoon_smo.simulation.loop import MEASUREMENTS, observer_rows

    if _family(nd) not in ("cacc2", "cacc2_printed") or nd.model.n0 != 6:
        raise ModelError(f"the attack programs need the two-car model (outputs among {list(MEASUREMENTS)}); "
                         f"got model {nd.model.name!r}")
    rows = observer_rows(nd)  # ModelError: an output the loop does not measure
    gen = generator(nd, cls)
    p = nd.p
    lay = _Layout(nd.A11.shape[0], p, gen.ng, gen.nw)
    nx, nw, n1 = lay.nx, lay.nw, lay.n1
    maps = _maps(nd, gen, rows, lay)
    A, B = np.zeros((nx, nx)), np.zeros((nx, nw))
    _platoon(nd, maps, lay, A, B)
    CD, DD, Ceq, Deq = _observer(nd, gen, rows, maps, lay, A, B)
    A[lay.i_g:, lay.i_g:] = gen.Ag
    B[lay.i_g:] = gen.Bg
    Cnu = np.zeros((p, nx))
    Cnu[:, lay.i_nu:lay.i_g] = np.eye(p)
    gap_C = np.zeros((1, nx))
    gap_C[0, :6] = maps.Csym[0]
    gap_C[0, lay.i_one] = maps.ctil[0]
    rel_C = np.zeros((1, nx))
    rel_C[0, :6] = maps.Csym[1]
    u_C = np.zeros((1, nx))
    u_C[0, lay.i_u] = 1.0
    z = lambda m: np.zeros((m, nw))  # noqa: E731
    outputs = {"gap": (gap_C, z(1)), "rel_speed": (rel_C, z(1)), "attack": (maps.Ca, maps.Da), "Delta": (CD, DD),
               "nu_eq": (Ceq, Deq), "nu_fil": (Cnu, z(p)), "u": (u_C, z(1)),
               "e1": (np.eye(nx)[lay.i_e1:lay.i_nu], z(n1))}
    names = (("p_prev", "v_prev", "a_prev", "p", "v", "a", "u", "one") + tuple(f"e1_{k + 1}" for k in range(n1))
             + tuple(csv_column("nu_fil", c) for c in channel_names(nd.model.outputs, nd.ext.y1, nd.ext.y2))
             + gen.g_names)
    X0 = np.zeros(nx)
    ini = nd.params.initial
    X0[:6] = [ini["p_prev"], ini["v_prev"], ini["a_prev"], ini["p"], ini["v"], ini["a"]]
    X0[lay.i_one] = 1.0
    return AttackModel(nd, gen, A, B, outputs, names, X0)


@dataclass(frozen=True)
class Discrete:
    """Exact ZOH discretisation X_{k+1} = Ad X_k + Bd w_k at step ``dt``."""

    model: AttackModel
    dt: float
    Ad: np.ndarray
    Bd: np.ndarray

    def simulate(self, X0: np.ndarray, W: np.ndarray) -> np.ndarray:
        """States at samples 0..N for inputs W (N, nw), X_{k+1} = [Ad Bd] [X_k; w_k] by
        :func:`~platoon_smo.common.portable.mv` (a fixed order of IEEE operations: the same bits on every CPU)."""
        nx = self.model.nx
        AB = np.ascontiguousarray(np.hstack([self.Ad, self.Bd]))
        Z = np.empty(nx + W.shape[1])
        X = np.empty((W.shape[0] + 1, nx))
        X[0] = X0
        for k in range(W.shape[0]):
            Z[:nx], Z[nx:] = X[k], W[k]
            X[k + 1] = mv(AB, Z)
        return X


def discretise(model: AttackModel, dt: float) -> Discrete:
    """Exact ZOH discretisation of ``model`` at step ``dt`` [s].

    Raises
    ------
    ParameterError
        If ``dt`` is not finite and > 0.
    """
    if not (np.isfinite(dt) and dt > 0):
        raise ParameterError(f"program step dt must be finite and > 0 s; got {dt!r}")
    Ad, Bd = zoh(model.A, model.B, dt)  # BLAS-free: the same bits on every CPU
    return Discrete(model, float(dt), Ad, Bd)
