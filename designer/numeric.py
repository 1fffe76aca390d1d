"""The numeric instance of one design at given parameters: what the observer, codegen and simulator use.

:func:`numeric_design` takes a design (order, h), picks the T of the requested
family that satisfies all three assumptions (the witness; `ass:polesE` at least
is required for the observer to exist), and evaluates every block of eq.
(SMO_system) plus the observer gains of eq. (SMO) and (EOI) at the parameter values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp

from .enumerate import evaluate_member
from platoon_smo.common.errors import AssumptionViolated
from .extended import ExtendedSystem, HasDesign, extend
from .model import LinearModel, model_for, parameter_values
from .params import Params
from .transform import Transformed, min_norm, selection_family

__all__ = ["NumericDesign", "numeric_design", "CHOSEN"]

#: the detector design of Sec. V, as derived by platoon_smo.designer.enumerate.choose_design (tested)
CHOSEN = ((2, 1, 3, 4), 3)


def _f(M) -> np.ndarray:
    M = sp.Matrix(M)
    return np.array(M.evalf(), dtype=float).reshape(M.shape)


@dataclass(frozen=True, repr=False)
class NumericDesign(HasDesign):
    """Every matrix of eqs. (SMO_system), (SMO), (EOI) as float arrays, plus the exact sources.

    Channel vectors (rho, A22s, A_nu) are in the order of y = [y_1; z] (i.e. T_y y~).
    """

    model: LinearModel
    params: Params
    ext: ExtendedSystem
    transformed: Transformed  #: the exact blocks for the witness T
    T: np.ndarray  #: x_T = T x, x = [x~; z]
    A11: np.ndarray  #: (n-p, n-p)
    A12: np.ndarray
    A21: np.ndarray
    A22: np.ndarray
    B1: np.ndarray  #: input u = [u_a; c_2]
    B2: np.ndarray
    E1: np.ndarray  #: uncertainty eta = [eta~; zeta_2]
    E2: np.ndarray
    F1: np.ndarray  #: attack Delta = [Delta u; Delta y_2]
    F2: np.ndarray
    c: np.ndarray  #: (p,) output offset [c_1; 0]
    c2: np.ndarray  #: (h,) offset of the filtered outputs (part of the known input u)
    D: np.ndarray  #: (p, p-h)
    H: np.ndarray  #: (p, p-h)
    A_f: np.ndarray  #: (h, h) filter gain of z
    A22s: np.ndarray  #: (p, p) diagonal A_22^s < 0
    rho: np.ndarray  #: (p,) sliding gain, diag(rho) > 0
    A_nu: np.ndarray  #: (p, p) diagonal EOI filter gain < 0
    Delta_bar: np.ndarray  #: (1+h,) bound on Delta = [Delta u; Delta y_2]
    eta_bar: np.ndarray  #: (1+h,) bound on eta = [eta~; zeta_2]
    zeta1_bar: np.ndarray  #: (p-h,) bound on zeta_1

    @property
    def A22_minus_s(self) -> np.ndarray:
        """A_22^{-s} = A_22 - A_22^s (eq. (SMO))."""
        return self.A22 - self.A22s

    def __repr__(self) -> str:
        t = self.transformed
        return (f"NumericDesign(order={self.order}, h={self.h}, family={t.family!r}, witness={t.witness}, "
                f"n={self.n}, p={self.p}, params={getattr(self.params, 'source', '?')!r})")


def numeric_design(order=CHOSEN[0], h: int = CHOSEN[1], params: Params | None = None,
                   model: LinearModel | None = None, family: str = "selection",
                   witness: tuple[str, ...] | None = None, require_all: bool = False) -> NumericDesign:
    """Evaluate a design at the parameter values.

    Parameters
    ----------
    order, h : the design (T_y, h); default the chosen design of Sec. V.
    params : Params; default Table 1.
    model : LinearModel; default the one the parameter file names.
    family : "selection" or "min_norm".
    witness : the coordinates S of x1 (selection family); default the first member
        satisfying all three assumptions, else the first satisfying `ass:polesE`.
    require_all : raise unless `ass:polesF` and `ass:rank` hold too.

    Raises
    ------
    AssumptionViolated
        If no member of the family satisfies `ass:polesE` (the observer does not exist).
    """
    from .params import load_params

    params = params or load_params()
    model = model or model_for(params)
    ext = extend(model, order, h)
    members = list(selection_family(ext)) if family == "selection" else [min_norm(ext)]
    results = [(t, evaluate_member(t)) for t in members]
    if witness is not None:
        results = [(t, r) for t, r in results if tuple(t.witness) == tuple(witness)]
        if not results:
            raise AssumptionViolated(f"{list(witness)} is not a member of the {family} family of design "
                                     f"{list(ext.order)}, h={h}")
    pick = next(((t, r) for t, r in results if r.all_hold), None)
    if pick is None and not require_all:
        pick = next(((t, r) for t, r in results if r.polesE.verdict is True), None)
    if pick is None:
        worst = {tuple(t.witness): [str(p) for p in r.polesE.poles] for t, r in results}
        need = "ass:polesE, ass:polesF and ass:rank" if require_all else "ass:polesE"
        raise AssumptionViolated(f"design {list(ext.order)}, h={h}: no T of the {family} family satisfies "
                                 f"{need}; poles of (A11, E1) per member: {worst}")
    t, _ = pick
    vals = parameter_values(model, params)
    ev = lambda M: _f(sp.Matrix(M).subs(vals))  # noqa: E731
    p, hh = ext.p, ext.h
    idx = [j - 1 for j in ext.order]
    y2idx = [j - 1 for j in ext.y2]
    y1idx = [j - 1 for j in ext.y1]
    c2 = ev((ext.T_y * model.c)[p - hh:, :]).reshape(-1)
    return NumericDesign(
        model, params, ext, t, ev(t.T), ev(t.A11), ev(t.A12), ev(t.A21), ev(t.A22), ev(t.B1), ev(t.B2),
        ev(t.E1), ev(t.E2), ev(t.F1), ev(t.F2), ev(ext.c).reshape(-1), c2, ev(ext.D), ev(ext.H),
        ev(ext.A_f) if hh else np.zeros((0, 0)),
        np.diag([params.A22s[k] for k in idx]), np.array([params.rho[k] for k in idx]),
        np.diag([params.A_nu[k] for k in idx]),
        np.array([params.Delta_u_bar] + [params.Delta_y_bar[k] for k in y2idx]),
        np.array([params.eta_tilde_bar] + [params.zeta_bar[k] for k in y2idx]),
        np.array([params.zeta_bar[k] for k in y1idx]))
