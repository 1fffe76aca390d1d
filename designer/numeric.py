"""The numeric instance of one design at given parameters: what the observer, codegen and simulator use.

:func:`numeric_design` takes a design (order, h), picks the T of the requested
family that satisfies all three assumptions (the witness; `ass:polesE` at least
is required for the observer to exist), and evaluates every block of eq.
(SMO_system) plus the observer gains of eq. (SMO) and (EOI) at the parameter values.

An explicit exact ``T`` (any admissible T, e.g. T = T_K T_0 of the general family) replaces the
witness: it is validated (shape, invertible, C_e T^-1 = [0 I_p]) and the observer must exist for it
in the sense the sliding channels need (the modes of (A11, E1) that A21 sees are in C^-; erratum
``ass:polesE/observable``); the printed `ass:polesE` is recorded in ``NumericDesign.assumptions``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import sympy as sp

from platoon_smo.common.errors import AssumptionViolated, ModelError

from .assumptions import observed_poles, pair_poles
from .enumerate import evaluate_member
from .extended import ExtendedSystem, HasDesign, extend
from .model import LinearModel, model_for, parameter_values
from .params import Params
from .transform import Transformed, min_norm, selection_family, transform

__all__ = ["NumericDesign", "numeric_design", "CHOSEN", "DEPLOY_OPTIONS"]

#: what ``NumericDesign.deploy`` may say: the paper's witness T, an explicit T handed in, the
#: stabilised T = T_K T_0 of platoon_smo.proofs.stabilised (option (b))
DEPLOY_OPTIONS = ("paper", "explicit", "stabilised")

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
    deploy: str = "paper"  #: which T: one of DEPLOY_OPTIONS ("paper" = the family's witness)
    T_source: str = ""  #: how T was obtained, e.g. "selection x1 = [...]" or "T_K T_0, K = [[...]]"
    assumptions: dict = field(default_factory=dict)  #: explicit T only: exact verdicts at the parameter values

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
                   witness: tuple[str, ...] | None = None, require_all: bool = False,
                   T: sp.MatrixBase | None = None, deploy: str | None = None,
                   T_source: str = "") -> NumericDesign:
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
    T : (n, n) sympy Matrix, optional
        An explicit exact T with C_e T^-1 = [0 I_p] (rational entries or expressions in the model's
        symbols); replaces ``family`` and ``witness``.  Default None: the family's witness, unchanged.
    deploy : one of DEPLOY_OPTIONS; default "paper" without T, "explicit" with T.
    T_source : free text recorded in the result (how T was obtained).

    Raises
    ------
    AssumptionViolated
        If no member of the family satisfies `ass:polesE` (the observer does not exist); with an
        explicit T, if a pole of (A11, E1) that A21 sees is not in C^- (poles listed).
    ModelError
        An explicit T of the wrong shape, singular, or with C_e T^-1 != [0 I_p] (the product is shown).
    """
    from .params import load_params

    params = params or load_params()
    model = model or model_for(params)
    ext = extend(model, order, h)
    if T is not None:
        return _explicit(ext, model, params, T, deploy or "explicit", T_source)
    if deploy not in (None, "paper"):
        raise ModelError(f"deploy={deploy!r} needs an explicit T; without T the design is the paper's witness")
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
    return _evaluate(ext, model, params, t)


def _explicit(ext: ExtendedSystem, model: LinearModel, params: Params, T, deploy: str,
              T_source: str) -> NumericDesign:
    """Validate an explicit T and evaluate it (erratum ``ass:polesE/observable``)."""
    if deploy not in DEPLOY_OPTIONS:
        raise ModelError(f"deploy must be one of {list(DEPLOY_OPTIONS)}; got {deploy!r}")
    try:
        T = sp.Matrix(T)
    except Exception as exc:  # sympy raises a zoo of types here
        raise ModelError(f"T must be a matrix; got {type(T).__name__}: {exc}") from exc
    if T.shape != (ext.n, ext.n):
        raise ModelError(f"T must be ({ext.n}, {ext.n}) for design {list(ext.order)}, h={ext.h}; got shape {T.shape}")
    vals = parameter_values(model, params)
    if any(not sp.sympify(x).xreplace(vals).is_number for x in T):
        raise ModelError(f"T must be exact in the model's symbols; free symbols left at the parameter values: "
                         f"{sorted({str(y) for x in T for y in sp.sympify(x).xreplace(vals).free_symbols})}")
    t = transform(ext, T, family="general")  # ModelError: singular, or C_e T^-1 != [0 I_p] (shown)
    at = lambda M: sp.Matrix(M).xreplace(vals)  # noqa: E731
    A11, E1, F1, A21 = at(t.A11), at(t.E1), at(t.F1), at(t.A21)
    pe, pf = pair_poles(A11, E1), pair_poles(A11, F1)
    seen = observed_poles(A11, E1, A21)
    if seen.verdict is not True:
        raise AssumptionViolated(
            f"T does not give an observer for design {list(ext.order)}, h={ext.h}: the poles of (A11, E1) that "
            f"A21 sees are {[str(x) for x in seen.poles]} at the parameter values (all must be in C^-); "
            f"eigenvalues of A11: {[str(x) for x in A11.eigenvals(multiple=True)]}")
    facts = {"ass:polesE": pe.verdict, "ass:polesE_poles": [str(x) for x in pe.poles],
             "ass:polesE_observed": seen.verdict, "ass:polesE_observed_poles": [str(x) for x in seen.poles],
             "ass:polesF": pf.verdict, "ass:polesF_poles": [str(x) for x in pf.poles],
             "scope": f"exact at the parameter values of {getattr(params, 'source', 'params')}"}
    return _evaluate(ext, model, params, t, deploy, T_source or "explicit T", facts)


def _evaluate(ext: ExtendedSystem, model: LinearModel, params: Params, t: Transformed, deploy: str = "paper",
              T_source: str | None = None, facts: dict | None = None) -> NumericDesign:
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
        np.array([params.zeta_bar[k] for k in y1idx]),
        deploy, T_source if T_source is not None else f"{t.family} x1 = {list(t.witness)}", facts or {})
