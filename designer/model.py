"""The linear model the designer works on, and the paper's CACC instances.

A :class:`LinearModel` is any system of the shape of eq. (full_CACC_model)::

    dx~/dt = A x~ + B u_a + E eta~ + F Delta_u
    y~     = C x~ + c~ + Delta_y~ + zeta~

given as sympy matrices over positive symbols.  The paper's two-car model seen
from car i (eqs. (car_model), (CACC_model), (full_CACC_model)) is the default
instance ``cacc2``; :data:`MODELS` maps the names a parameter file may choose.

Output sign convention
----------------------
eq. (car_model) prints y~(1) = p_i - p_{i-1} - L_i and y~(2) = v_i - v_{i-1}.
With Table 1's initial positions (p_{i-1}(0) = 0, p_i(0) = -11.45 m) that gap
would start at -15.45 m, i.e. already "crashed" by the paper's own crash
condition y~(1) <= 0 (Sec. VI-B).  We use the physically consistent signs
y~(1) = p_{i-1} - p_i - L_i (positive while car i is behind) and
y~(2) = v_{i-1} - v_i (its derivative), which also makes eq. (attack_goal)
("maximal" Delta y~(1), Delta y~(2) signal that car i-1 is far away or moving
away) and the Ploeg controller's e_i = y~(1) - (r + h_ref y~(3)) consistent.
The printed signs are kept as model ``cacc2_printed``; every assumption verdict is
the same for both (tested).  Erratum ``eq:car_model`` in reports/claims.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import sympy as sp

from platoon_smo.common.errors import ModelError

from ._matrix import as_matrix

__all__ = ["LinearModel", "Symbols", "SYM", "MODELS", "get_model", "cacc2", "cacc2_printed", "filter_gain",
           "parameter_values", "select_outputs", "model_for",
           "cacc2_no_accel"]


@dataclass(frozen=True)
class Symbols:
    """The positive symbols of the CACC model (ass:sys_uncertainty)."""

    tau_prev: sp.Symbol  #: tau_{i-1}, the true engine time constant of car i-1
    tau: sp.Symbol  #: tau_i, car i's own (known) engine time constant
    r_tau: sp.Symbol  #: r_tau, tau_hat_{i-1} = r_tau * tau_{i-1}
    L: sp.Symbol  #: L_i, length of car i

    @property
    def tau_hat(self) -> sp.Expr:
        """tau_hat_{i-1} = r_tau * tau_{i-1}, the estimate car i uses (ass:sys_uncertainty)."""
        return self.r_tau * self.tau_prev


SYM = Symbols(*sp.symbols("tau_prev tau_i r_tau L", positive=True))


def filter_gain(channel: int) -> sp.Symbol:
    """f_j > 0: A_f = -diag(f_j) for the filtered channels j of y~ (1-based), Sec. II-C."""
    return sp.Symbol(f"f_{channel}", positive=True)


@dataclass(frozen=True)
class LinearModel:
    """A linear model of the shape of eq. (full_CACC_model).

    Attributes
    ----------
    A : (n0, n0) sympy.Matrix     -- A-hat, the model car i knows
    B : (n0, m) sympy.Matrix      -- B-hat, known inputs u_a
    E : (n0, q) sympy.Matrix      -- uncertainty directions (eta~)
    F : (n0, r) sympy.Matrix      -- attack directions on the communicated input (Delta u)
    C : (p, n0) sympy.Matrix      -- measurement matrix
    c : (p, 1) sympy.Matrix       -- constant output offset c~
    """

    name: str
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    A: sp.ImmutableMatrix
    B: sp.ImmutableMatrix
    E: sp.ImmutableMatrix
    F: sp.ImmutableMatrix
    C: sp.ImmutableMatrix
    c: sp.ImmutableMatrix
    description: str = ""
    #: values of the model's own named parameters (a model file's [parameters]), as (Symbol, Rational) pairs
    values: tuple = ()

    def __post_init__(self):
        n0, p = len(self.states), len(self.outputs)
        object.__setattr__(self, "A", as_matrix("A", self.A, n0, n0))
        object.__setattr__(self, "B", as_matrix("B", self.B, n0, len(self.inputs)))
        object.__setattr__(self, "E", as_matrix("E", self.E, n0))
        object.__setattr__(self, "F", as_matrix("F", self.F, n0))
        object.__setattr__(self, "C", as_matrix("C", self.C, p, n0))
        object.__setattr__(self, "c", as_matrix("c", self.c, p, 1))
        for name in ("A", "B", "E", "F", "C", "c"):
            for s in getattr(self, name).free_symbols:
                if not s.is_positive:
                    raise ModelError(f"model {self.name!r}: symbol {s} in {name} must be declared positive=True")
        if p < 1:
            raise ModelError(f"model {self.name!r} needs at least one output; got p = {p}")

    @property
    def n0(self) -> int:
        """Dimension of x~."""
        return len(self.states)

    @property
    def p(self) -> int:
        """Number of outputs of y~."""
        return len(self.outputs)

    @property
    def symbols(self) -> set[sp.Symbol]:
        """All free symbols of the model."""
        out: set[sp.Symbol] = set()
        for name in ("A", "B", "E", "F", "C", "c"):
            out |= getattr(self, name).free_symbols
        return out


def _car(tau) -> tuple[sp.Matrix, sp.Matrix]:
    """A_i, B_i of eq. (car_model): a third-order integrator chain with engine lag tau."""
    A = sp.Matrix([[0, 1, 0], [0, 0, 1], [0, 0, -1 / tau]])
    B = sp.Matrix([0, 0, 1 / tau])
    return A, B


def _cacc2_parts():
    th = SYM.tau_hat
    A_prev, B_prev = _car(th)
    A_i, B_i = _car(SYM.tau)
    A = sp.diag(A_prev, A_i)
    B = sp.diag(B_prev, B_i)
    E = sp.Matrix([0, 0, 1 / th, 0, 0, 0])  # eq. (CACC_model)
    F = -E  # eq. (full_CACC_model): F = -B_hat_{i-1}
    return A, B, E, F


_STATES = ("p_prev", "v_prev", "a_prev", "p", "v", "a")
_INPUTS = ("u_prev", "u")


def cacc2() -> LinearModel:
    """Two-car CACC model of eq. (full_CACC_model), physically consistent output signs."""
    A, B, E, F = _cacc2_parts()
    C = sp.Matrix([[1, 0, 0, -1, 0, 0],    # gap = p_{i-1} - p_i - L_i
                   [0, 1, 0, 0, -1, 0],    # rel_speed = v_{i-1} - v_i
                   [0, 0, 0, 0, 1, 0],     # v_i
                   [0, 0, 0, 0, 0, 1]])    # a_i
    c = sp.Matrix([-SYM.L, 0, 0, 0])
    return LinearModel("cacc2", _STATES, _INPUTS, ("gap", "rel_speed", "v", "a"), A, B, E, F, C, c,
                       "two-car CACC seen from car i; y~ = [gap, v_{i-1}-v_i, v_i, a_i]")


def cacc2_printed() -> LinearModel:
    """The same model with the output signs exactly as printed in eq. (car_model)."""
    A, B, E, F = _cacc2_parts()
    C = sp.Matrix([[-1, 0, 0, 1, 0, 0], [0, -1, 0, 0, 1, 0], [0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, 1]])
    c = sp.Matrix([-SYM.L, 0, 0, 0])
    return LinearModel("cacc2_printed", _STATES, _INPUTS, ("gap", "rel_speed", "v", "a"), A, B, E, F, C, c,
                       "eq. (car_model) as printed: y~(1) = p_i - p_{i-1} - L, y~(2) = v_i - v_{i-1}")


def cacc2_no_accel() -> LinearModel:
    """Car i without an acceleration sensor: y~ = [gap, rel_speed, v_i], p = 3 (24 designs)."""
    full = cacc2()
    return LinearModel("cacc2_no_accel", _STATES, _INPUTS, full.outputs[:3], full.A, full.B, full.E,
                       full.F, full.C[:3, :], full.c[:3, :], "cacc2 without the a_i sensor")


#: model names a parameter file may choose with ``model = "..."``.
MODELS: dict[str, Callable[[], LinearModel]] = {
    "cacc2": cacc2,
    "cacc2_printed": cacc2_printed,
    "cacc2_no_accel": cacc2_no_accel,
}


def select_outputs(model: LinearModel, sensors) -> LinearModel:
    """The same model with only the named outputs, in the given order (a different sensor set).

    Raises
    ------
    ModelError
        If a name is not an output of ``model`` or is repeated.
    """
    sensors = tuple(sensors)
    unknown = [s for s in sensors if s not in model.outputs]
    if unknown or not sensors or len(set(sensors)) != len(sensors):
        raise ModelError(f"sensors must be distinct outputs of model {model.name!r} "
                         f"{list(model.outputs)}; got {list(sensors)}")
    rows = [model.outputs.index(s) for s in sensors]
    return LinearModel(f"{model.name}[{','.join(sensors)}]", model.states, model.inputs, sensors,
                       model.A, model.B, model.E, model.F, model.C.extract(rows, list(range(model.n0))),
                       model.c.extract(rows, [0]), f"{model.description}; sensors {list(sensors)}", model.values)


def get_model(name: str, sensors=None) -> LinearModel:
    """Look a model up by name, or load a model file (``*.toml``, :mod:`.model_file`), optionally keeping only
    some of its outputs, with a clear error."""
    from .model_file import is_model_file, load_model_file

    if is_model_file(name):
        model = load_model_file(name)
    else:
        try:
            model = MODELS[name]()
        except KeyError:
            raise ModelError(f"unknown model {name!r}; expected one of {sorted(MODELS)} or a model file "
                             "(*.toml)") from None
    return model if sensors is None else select_outputs(model, sensors)


def model_for(params) -> LinearModel:
    """The model a parameter file chooses: ``model = NAME`` or a model file, and the optional ``sensors = [...]``."""
    return get_model(params.model, params.sensors)


def parameter_values(model: LinearModel, params) -> dict[sp.Symbol, sp.Rational]:
    """Exact values of the model's symbols (and every filter gain f_j) at the given Params.

    Floats of the TOML file become Rationals through their decimal text (0.1 -> 1/10).
    """
    if params.p != model.p:
        from platoon_smo.common.errors import ParameterError
        raise ParameterError(f"model {model.name!r} has p = {model.p} outputs but the per-channel vectors "
                             f"of the parameter file have length {params.p}")
    vals = {SYM.tau_prev: params.exact("tau_prev"), SYM.tau: params.exact("tau"),
            SYM.r_tau: params.exact("r_tau"), SYM.L: params.exact("L")}
    for j, a in enumerate(params.exact("a_fil"), start=1):
        vals[filter_gain(j)] = -a
    vals.update(dict(model.values))  # a model file's own [parameters]
    return vals
