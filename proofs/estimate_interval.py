"""Certified intervals of the attack estimate Delta_hat = -G^+ nu_fil.

Symbols (paper -> code): A11, A12, A21, A22, A22^s, E1, E2, F1, F2, D of eq. (SMO_system) for the deployed T;
A_nu of eq. (EOI); G = -A21 (sI - A11)^-1 F1 - F2 at s = 0 (platoon_smo.proofs.trust.eoi_final_value_G),
K_est = -G^+ (the gain codegen/observer.py estimate_gain puts in the C); zeta_1 the y1 noise, eta = [eta~; zeta_2]
(bounds zeta1_bar, eta_bar of the design, ass:bound); W_y = lim A21 e^{A11 t} (trust modes).

The error system the code implements.  The observer (codegen/observer.py) integrates eq. (SMO) and eq. (EOI) with
e_y = x2_hat + c - y.  Subtracting eq. (SMO_system) (e = x_hat - x) gives, for ANY nu and any e_y,

    de1/dt = A11 e1 + A12 D zeta_1 - E1 eta - F1 Delta          (-A12 e_y cancels A12 (e2 - D zeta_1))
    nu     = de2/dt - A21 e1 - A22 D zeta_1 - A22^s e_y + E2 eta + F2 Delta,    e2 = D zeta_1 + e_y.

With q = nu_fil + A_nu e2 the derivative de2/dt drops out of eq. (EOI).  For a constant Delta, shift by its steady
state (eps1 = e1 + L_F Delta, nu~ = nu_fil + G Delta, A11 L_F = -F1 where ass:polesF holds); then Delta drops out:

    d eps1/dt = A11 eps1 + A12 D zeta_1 - E1 eta
    d q~/dt   = A_nu q~ + A_nu A21 eps1 + A_nu (A22 - A_nu) D zeta_1 - A_nu E2 eta + A_nu (A22^s - A_nu) e_y
    nu~       = q~ - A_nu D zeta_1 - A_nu e_y,      Delta_hat - Delta = K_est nu~ - (I - G^+ G) Delta.

In the sliding mode e_y = 0 (the discrete step chatters inside |e_y| <= 2 rho dt: an extra bounded input whose
gain is reported per unit, :attr:`ComponentInterval.e_y_gain`).  No differentiability of the noise is needed.

Per component k of Delta_hat, three parts:

* forced by the noise (any signals |zeta_1| <= zeta1_bar, |eta| <= eta_bar): the impulse response h_k of
  (A_err, B_err, C_err, D_err) from [zeta_1; eta] to K_est,k nu~.  If its minimal realisation is Hurwitz,
  sup_t |.| <= |D_err,k| d_bar + int_0^oo |h_k| d_bar =: B_k for ALL time, and B_k is the smallest such constant (a
  signal w(t - s) = d_bar sgn h_k(s) attains it in the limit); the integral is bounded rigorously by
  platoon_smo.proofs.trust.l1_bound (grid quadrature with a Taylor remainder, exact Lyapunov tail).  If the
  realisation has a simple pole at 0 and is otherwise Hurwitz, h_k = h_inf + h_s with h_s decaying and
  |.| <= c0 + c1 (t - t0): c1 = |h_inf| d_bar exactly (attained by a constant bias of sign sgn h_inf), c0 = the L1
  bound of h_s plus the direct term.  Anything else: no bound of either form.
* the state at the last trust point t0 (the window correction of codegen/trust.py leaves a box on e1): its part on
  the stable modes decays; its part on trust modes stays as the constant bias [G^+ W_y eps1(t0)]_k
  (:attr:`ComponentInterval.trust_bias_row`; zero row: the component forgets its start).  A constant attack on a
  trust mode present at the trust point is absorbed there (reads 0 afterwards): such a component is estimated only
  for attacks that begin after a trusted start (platoon_smo.proofs.trust.attack_trust).
* the attack directions G does not see: -(I - G^+ G) Delta (zero row: estimated).

Everything except the L1 integrals is exact (sympy Rationals at the parameter values).
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from platoon_smo.designer.assumptions import is_hurwitz_poly, pinv, s
from platoon_smo.designer.model import parameter_values
from platoon_smo.designer.numeric import NumericDesign

from .laplace import free_output_limit
from .trust import (
    _cancel,
    _exact_vec,
    _j,
    attack_names,
    attack_trust,
    blocks_at,
    channel_names,
    eoi_final_value_G,
    l1_bound,
    minimal_realisation,
)

__all__ = ["ErrorSystem", "error_system", "ComponentInterval", "component_bound", "estimate_intervals",
           "interval_summary", "KINDS"]

#: what an interval can be: constant for all time, growing linearly since the last trust point, neither
KINDS = ("all time", "grows linearly", "unbounded")


@dataclass(frozen=True)
class ErrorSystem:
    """x = [eps1; q~], dx/dt = A x + Bw w + Be e_y, Delta_hat - Delta = C x + Dw w + De e_y (exact, Delta shifted out).

    w = [zeta_1; eta] with bounds ``w_bar``; rows of C, Dw, De are the components of Delta_hat."""

    A: sp.Matrix
    Bw: sp.Matrix
    Be: sp.Matrix
    C: sp.Matrix
    Dw: sp.Matrix
    De: sp.Matrix
    w_bar: list  #: exact bounds of w
    K_est: sp.Matrix  #: -G^+
    G: sp.Matrix
    W_y: sp.Matrix | None  #: lim A21 e^{A11 t} (None: no limit)
    names: list  #: components of Delta
    inputs: list  #: names of w


def _blocks(nd: NumericDesign) -> tuple[dict, dict]:
    vals = parameter_values(nd.model, nd.params)
    b = blocks_at(nd.transformed, vals)
    b["A22s"] = sp.diag(*_exact_vec([nd.A22s[i, i] for i in range(nd.p)]))
    b["A_nu"] = sp.diag(*_exact_vec([nd.A_nu[i, i] for i in range(nd.p)]))
    return b, vals


def error_system(nd: NumericDesign) -> ErrorSystem:
    """The error system of the module docstring for one numeric design (exact at its parameter values)."""
    b, _ = _blocks(nd)
    A11, A12, A21, A22, E1, E2, D = (b[k] for k in ("A11", "A12", "A21", "A22", "E1", "E2", "D"))
    An, As = b["A_nu"], b["A22s"]
    G = eoi_final_value_G(A11, A21, b["F1"], b["F2"])
    if G is None:
        raise ValueError("G has no final value (A21 sees a mode F1 excites that is not stable): no estimate")
    K = -pinv(G)
    n1, p = A11.rows, A21.rows
    A = sp.Matrix(sp.BlockMatrix([[A11, sp.zeros(n1, p)], [An * A21, An]]))
    Bw = sp.Matrix(sp.BlockMatrix([[A12 * D, -E1], [An * (A22 - An) * D, -An * E2]]))
    Be = sp.Matrix.vstack(sp.zeros(n1, p), An * (As - An))
    C = K * sp.Matrix.hstack(sp.zeros(p, n1), sp.eye(p))
    Dw = K * sp.Matrix.hstack(-An * D, sp.zeros(p, E2.cols))
    De = -K * An
    try:
        Wy = free_output_limit(A21, A11)
    except Exception:  # noqa: BLE001 - AssumptionViolated: no limit (a growing free response)
        Wy = None
    ext = nd.transformed.ext
    outs = ext.model.outputs
    inputs = [f"zeta_{outs[j - 1]}" for j in ext.y1] + ["eta~"] + [f"zeta_{outs[j - 1]}" for j in ext.y2]
    w_bar = _exact_vec(nd.zeta1_bar) + _exact_vec(nd.eta_bar)
    return ErrorSystem(*(_cancel(M) for M in (A, Bw, Be, C, Dw, De)), w_bar, _cancel(K), G, Wy,
                       attack_names(nd.transformed), inputs)


def _zero_split(Am: sp.Matrix) -> sp.Matrix | None:
    """The spectral projector on the eigenvalue 0 of Am when 0 is simple and every other eigenvalue is in C^-."""
    cp = sp.Poly(Am.charpoly(s).as_expr(), s)
    if cp.eval(0) == 0 and sp.Poly(cp.as_expr() / s, s).eval(0) != 0:
        rest = sp.cancel(cp.as_expr() / s)
        if is_hurwitz_poly(rest)[0] is True:
            r = Am.nullspace()[0]
            left = Am.T.nullspace()[0]
            return _cancel(r * left.T / (left.T * r)[0, 0])
    return None


def _abs_dot(row: sp.Matrix, bar: list) -> sp.Expr:
    return sum((abs(row[i]) * bar[i] for i in range(len(bar))), sp.Integer(0))


def component_bound(A: sp.Matrix, B: sp.Matrix, c: sp.Matrix, d: sp.Matrix, bar: list) -> dict:
    """sup |y(t)| for y = c x + d w, dx/dt = A x + B w, x(0) = 0, |w_i| <= bar_i: all time, or c0 + c1 t, or none.

    Returns kind (:data:`KINDS`), bound (all time; float, rigorous upper bound), c0, c1 (float; c1 exact as text
    too), direct = |d| bar (exact), per_input (L1 per unit input), poles of the minimal realisation.
    """
    direct = _abs_dot(d, bar)
    Am, Bm, cm = minimal_realisation(A, B, c)
    out = {"direct": direct, "dim": Am.rows}
    if Am.rows == 0 or is_hurwitz_poly(sp.factor(Am.charpoly(s).as_expr()))[0] is True:
        cb = l1_bound(A, B, c, bar)
        return {**out, "kind": KINDS[0], "bound": cb.bound + float(direct), "c0": cb.bound + float(direct),
                "c1": 0.0, "c1_exact": "0", "per_input": cb.per_input, "l1": cb}
    P0 = _zero_split(Am)
    if P0 is None:
        return {**out, "kind": KINDS[2], "bound": float("inf"), "c0": float("inf"), "c1": float("inf"),
                "c1_exact": "oo", "per_input": None, "l1": None}
    h_inf = _cancel(cm * P0 * Bm)
    c1 = _abs_dot(h_inf, bar)
    cb = l1_bound(Am, _cancel((sp.eye(Am.rows) - P0) * Bm), cm, bar)
    return {**out, "kind": KINDS[1], "bound": float("inf"), "c0": cb.bound + float(direct), "c1": float(c1),
            "c1_exact": str(c1), "h_inf": [str(x) for x in h_inf], "per_input": cb.per_input, "l1": cb}


@dataclass(frozen=True)
class ComponentInterval:
    """The certified interval of one component of Delta_hat (module docstring)."""

    name: str
    kind: str  #: one of KINDS, for the noise-forced part
    bound: float  #: all time: sup |Delta_hat_k - Delta_k| from the noise (inf otherwise)
    c0: float  #: grows linearly: |.| <= c0 + c1 (t - t0)
    c1: float
    c1_exact: str
    direct: str  #: exact part of bound from the direct feedthrough (|K_est A_nu D| zeta1_bar)
    per_input: list | None  #: L1 of the strictly proper part per unit of each input of w
    e_y_gain: float  #: sup |.| per unit of max |e_y| (sampled chattering, all time)
    trust_bias_row: list  #: row k of G^+ W_y: the constant bias per unit of eps1 at the last trust point
    unestimated_row: list  #: row k of I - G^+ G: the part of Delta this component does not see
    estimated: str  #: "estimated", "estimated only from a trusted start" or "not estimated"
    duplicates_channel: str | None  #: Delta_hat_k is a multiple of nu_fil of this channel alone (else None)

    @property
    def forgets_start(self) -> bool:
        """No constant bias from the error at the trust point."""
        return all(sp.sympify(x) == 0 for x in self.trust_bias_row)

    @property
    def alarm_certified(self) -> bool:
        """|Delta_hat_k| > bound => attack, with no false alarm under admissible noise, for all time after any start."""
        return self.kind == KINDS[0] and self.forgets_start and self.estimated == "estimated"

    def to_json(self) -> dict:
        return {"kind": self.kind, "bound": _j(self.bound), "c0": _j(self.c0), "c1_per_s": _j(self.c1),
                "c1_exact": self.c1_exact, "direct_term": self.direct,
                "per_input_L1": None if self.per_input is None else [_j(x) for x in self.per_input],
                "e_y_gain_per_unit": _j(self.e_y_gain), "trust_bias_row": self.trust_bias_row,
                "unestimated_row": self.unestimated_row, "estimated": self.estimated,
                "duplicates_channel": self.duplicates_channel, "alarm_certified": self.alarm_certified}


def _estimated(att, name: str) -> str:
    ax = att.axes[name]
    if not ax["quantifiable"]:
        return "not estimated"
    return "estimated only from a trusted start" if ax["trust_relative"] else "estimated"


def _duplicate(K: sp.Matrix, k: int, chans: list) -> str | None:
    nz = [j for j in range(K.cols) if K[k, j] != 0]
    return chans[nz[0]] if len(nz) == 1 else None


def estimate_intervals(nd: NumericDesign) -> list[ComponentInterval]:
    """One :class:`ComponentInterval` per component of Delta_hat of the design (exact where possible)."""
    es = error_system(nd)
    vals = parameter_values(nd.model, nd.params)
    att = attack_trust(nd.transformed, vals)
    chans = channel_names(nd.transformed)
    GpG = _cancel(pinv(es.G) * es.G)
    bias = _cancel(pinv(es.G) * es.W_y) if es.W_y is not None else None
    out = []
    for k, name in enumerate(es.names):
        fb = component_bound(es.A, es.Bw, es.C[k, :], es.Dw[k, :], es.w_bar)
        ey = component_bound(es.A, es.Be, es.C[k, :], es.De[k, :], [sp.Integer(1)] * es.Be.cols)
        out.append(ComponentInterval(
            name, fb["kind"], fb["bound"], fb["c0"], fb["c1"], fb["c1_exact"], str(fb["direct"]), fb["per_input"],
            ey["bound"], [str(x) for x in bias.row(k)] if bias is not None else ["unbounded"],
            [str(x) for x in (sp.eye(GpG.rows) - GpG).row(k)], _estimated(att, name), _duplicate(es.K_est, k, chans)))
    return out


def interval_summary(nd: NumericDesign, e_y_bar: list | None = None) -> dict:
    """design.json's ``estimate_interval``: per component the interval and the alarm decision, plus the conditions.

    ``e_y_bar``: bound on |e_y| per channel of the implementation (2 rho dt for the sampled sgn step; None: 0, the
    ideal sliding mode); its contribution max(e_y_bar) * e_y_gain is added to the all-time bound (``bound_total``).
    """
    ivs = estimate_intervals(nd)
    ey = max((float(x) for x in e_y_bar), default=0.0) if e_y_bar is not None else 0.0
    comps = {}
    for iv in ivs:
        d = iv.to_json()
        d["bound_total"] = _j(iv.bound + ey * iv.e_y_gain) if iv.kind == KINDS[0] else "inf"
        d["c0_total"] = _j(iv.c0 + ey * iv.e_y_gain)
        comps[iv.name] = d
    return {"components": comps, "e_y_bar": _j(ey), "method": __name__,
            "conditions": "constant attack Delta (since before the last trust point, or since t0); admissible noise "
                          "|zeta_1| <= zeta1_bar, |eta| <= eta_bar (any signals); the SMO in its sliding mode "
                          "(|e_y| <= e_y_bar); bound = sup over all t of the noise-forced part; add the transient of "
                          "the state at the last trust point (decays on stable modes) and, where trust_bias_row != 0, "
                          "the constant bias G^+ W_y eps1(t0); where unestimated_row != 0, -(I - G^+ G) Delta",
            "alarm_certified": [iv.name for iv in ivs if iv.alarm_certified]}
