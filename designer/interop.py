"""python-control interop: a design as ``control.StateSpace`` objects, and a StateSpace as a model.

python-control is an optional extra (``pip install 'platoon-smo[control]'``); slycot is not needed.
Symbols as in the paper: the extended plant of Sec. II-C is (A_e, [B_e E_e F_e], C_e) with inputs
[u_a; c_2 | eta~; zeta_2 | Delta u; Delta y_2]; the observer error system is eq. (SMO_err_dyn)::

    d/dt [e1; e2] = [[A11, 0], [A21, A22^s]] [e1; e2] - E eta + [A12; A22^{-s}] (D zeta_1 + H Delta_y1)
                    - F Delta + [0; I] nu,              e_y = e2 - D zeta_1 - H Delta_y1

with ``nu`` (the switched injection of eq. (SMO)) kept as an input, so that the linear part is exact.

Examples
--------
>>> from platoon_smo.designer.numeric import numeric_design
>>> from platoon_smo.designer.interop import to_statespace
>>> plant = to_statespace(numeric_design(), "plant")      # needs python-control
>>> plant.nstates, plant.noutputs, plant.ninputs
(9, 4, 13)
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import sympy as sp

from platoon_smo.common.errors import ModelError, ParameterError

from .model import LinearModel, parameter_values
from .numeric import NumericDesign, _f

__all__ = ["to_statespace", "signal_names", "model_from_statespace", "KINDS", "MAX_DEN"]

#: the systems :func:`to_statespace` builds
KINDS = ("plant", "error")
#: denominators allowed when a float entry of a StateSpace becomes a Rational
MAX_DEN = 10 ** 6


def _control():
    try:
        import control
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("python-control is needed for this: pip install 'platoon-smo[control]'") from exc
    return control


def signal_names(nd: NumericDesign, kind: str = "plant") -> dict[str, list[str]]:
    """State, input and output names of :func:`to_statespace` (``kind`` in :data:`KINDS`)."""
    ext, m = nd.ext, nd.model
    y_names = [m.outputs[j - 1] for j in ext.order]
    y1 = [m.outputs[j - 1] for j in ext.y1]
    y2 = [m.outputs[j - 1] for j in ext.y2]
    zs = [f"z_{nm}" for nm in y2]
    delta = ["Delta_u"] + [f"Delta_{nm}" for nm in y2]
    if kind == "plant":
        return {"states": list(m.states) + zs,
                "inputs": list(m.inputs) + [f"c2_{nm}" for nm in y2] + ["eta"] + [f"zeta_{nm}" for nm in y2]
                + delta,
                "outputs": y1 + zs}
    if kind == "error":
        return {"states": [f"e1_{k + 1}" for k in range(nd.A11.shape[0])] + [f"e2_{nm}" for nm in y_names],
                "inputs": ["eta"] + [f"zeta_{nm}" for nm in y2] + [f"zeta_{nm}" for nm in y1]
                + [f"Delta_y_{nm}" for nm in y1] + delta + [f"nu_{nm}" for nm in y_names],
                "outputs": [f"e_y_{nm}" for nm in y_names]}
    raise ParameterError(f"kind must be one of {list(KINDS)}; got {kind!r}")


def to_statespace(nd: NumericDesign, kind: str = "plant"):
    """A design's extended plant (``"plant"``) or observer error system (``"error"``) as ``control.StateSpace``.

    Parameters
    ----------
    nd : NumericDesign
        The design at its parameter values.
    kind : {"plant", "error"}
        ``"plant"``: (A_e, [B_e E_e F_e], C_e) of Sec. II-C, outputs y = [y_1; z];
        ``"error"``: eq. (SMO_err_dyn) with the injection nu as an input, outputs e_y.

    Returns
    -------
    control.StateSpace
        With named states, inputs and outputs (:func:`signal_names`).

    Raises
    ------
    ParameterError
        On an unknown ``kind``.
    ImportError
        Without python-control.
    """
    ct = _control()
    names = signal_names(nd, kind)
    if kind == "plant":
        vals = parameter_values(nd.model, nd.params)
        ev = lambda M: _f(sp.Matrix(M).xreplace(vals))  # noqa: E731
        ext = nd.ext
        A = ev(ext.A_e)
        B = np.hstack([ev(ext.B_e), ev(ext.E_e), ev(ext.F_e)])
        C = ev(ext.C_e)
    else:
        n1, p = nd.A11.shape[0], nd.p
        A = np.block([[nd.A11, np.zeros((n1, p))], [nd.A21, nd.A22s]])
        L = np.vstack([nd.A12, nd.A22 - nd.A22s])
        E = np.vstack([nd.E1, nd.E2])
        F = np.vstack([nd.F1, nd.F2])
        Nu = np.vstack([np.zeros((n1, p)), np.eye(p)])
        B = np.hstack([-E, L @ nd.D, L @ nd.H, -F, Nu])
        C = np.hstack([np.zeros((p, n1)), np.eye(p)])
        D = np.hstack([np.zeros((p, E.shape[1])), -nd.D, -nd.H, np.zeros((p, F.shape[1] + p))])
        return ct.ss(A, B, C, D, states=names["states"], inputs=names["inputs"], outputs=names["outputs"],
                     name=f"smo_error_{''.join(map(str, nd.order))}_{nd.h}")
    D = np.zeros((C.shape[0], B.shape[1]))
    return ct.ss(A, B, C, D, states=names["states"], inputs=names["inputs"], outputs=names["outputs"],
                 name=f"extended_{''.join(map(str, nd.order))}_{nd.h}")


def _rational(x: float, where: str) -> sp.Rational:
    x = float(x)
    if not np.isfinite(x):
        raise ModelError(f"{where} must be finite; got {x!r}")
    return sp.Rational(Fraction(x).limit_denominator(MAX_DEN))


def model_from_statespace(sys, E, F, c=None, name: str | None = None, description: str = "") -> LinearModel:
    """A numeric ``control.StateSpace`` (dx~/dt = A x~ + B u_a, y~ = C x~) as a designer model.

    Parameters
    ----------
    sys : control.StateSpace
        Continuous time, D = 0; its state, input and output names become the model's.
    E : (n0, q) array_like
        Uncertainty directions (eta~ of eq. (CACC_model)).
    F : (n0, r) array_like
        Attack directions of the communicated input (Delta u of eq. (full_CACC_model)).
    c : (p,) array_like, optional
        Constant output offset c~; default 0.
    name, description : str
        Default the system's name.

    Returns
    -------
    LinearModel
        Entries as Rationals (``limit_denominator(MAX_DEN)``): the assumption checks are exact for
        these values.  Register it in ``platoon_smo.designer.model.MODELS`` to use it by name.

    Raises
    ------
    ModelError
        A discrete-time system, a non-zero D, a non-finite entry or mismatched shapes.
    """
    if getattr(sys, "dt", 0) not in (0, None):
        raise ModelError(f"the StateSpace must be continuous time (dt = 0); got dt = {sys.dt!r}")
    if np.any(np.asarray(sys.D) != 0):
        raise ModelError("the StateSpace must have D = 0 (y~ = C x~ + c~); got a non-zero D")
    n0, p = sys.nstates, sys.noutputs
    E, F = np.atleast_2d(np.asarray(E, float)), np.atleast_2d(np.asarray(F, float))
    E = E.T if E.shape[0] != n0 and E.shape[1] == n0 else E
    F = F.T if F.shape[0] != n0 and F.shape[1] == n0 else F
    c = np.zeros(p) if c is None else np.asarray(c, float).reshape(-1)
    if E.shape[0] != n0 or F.shape[0] != n0 or c.shape != (p,):
        raise ModelError(f"E and F need {n0} rows and c {p} entries; got E {E.shape}, F {F.shape}, c {c.shape}")
    mat = lambda M, nm: sp.Matrix([[_rational(v, f"{nm}[{i},{j}]") for j, v in enumerate(row)]  # noqa: E731
                                   for i, row in enumerate(np.asarray(M, float))])
    states = tuple(sys.state_labels)
    inputs = tuple(sys.input_labels)
    outputs = tuple(sys.output_labels)
    return LinearModel(name or sys.name, states, inputs, outputs, mat(sys.A, "A"), mat(sys.B, "B"), mat(E, "E"),
                       mat(F, "F"), mat(sys.C, "C"), mat(c.reshape(-1, 1), "c"),
                       description or f"from control.StateSpace {sys.name!r}")
