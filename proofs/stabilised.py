"""Option (b) of the all-time threshold analysis: a stabilised T = T_K T_0 whose trust-dependent modes forget initial errors.

Symbols: T_0 the paper's witness T of a design (selection family); T_K = [[I, -K], [0, I]] T_0, so
A11 -> A11 - K A21, E1 -> E1 - K E2, F1 -> F1 - K F2 (platoon_smo.designer.transform.general_T); O the
observability matrix of (A11, A21), R a basis of its row space (the observable quotient x1 -> R x1),
A_bar = R A11 R^+, C_bar = A21 R^+ (so R (A11 - K A21) = (A_bar - K_bar C_bar) R with K_bar = R K).

Construction.  Output injection cannot move the unobservable modes of (A11, A21) (for the CACC model the
common shift of p_{i-1} and p_i, eigenvalue 0 for every T), and they never reach the EOI.  On the observable
quotient K_bar is found by the LMI of platoon_smo.proofs.general_T.lmi_injection (cvxpy + Clarabel, status
checked against its accepted set) for A_bar - K_bar C_bar + alpha I Hurwitz, minimising ||Y||_F + tr P (small
gains: small noise injection K E2, so small bound constants); K = R^+ K_bar (no component along the
unobservable directions).  With ``keep_undriven`` the trust-dependent modes that the healthy drive never
excites are kept (their functionals M satisfy M K_bar = 0): they need a trusted start but keep their attack
directions quantifiable.  K is rounded to rationals and everything is re-verified exactly
(:func:`verify_K`): the decay rate of the stabilised part (Routh on the shifted characteristic polynomial),
the printed and the observed `ass:polesE` / `ass:polesF`, and the basis-invariant EOI final value G
(platoon_smo.proofs.trust.eoi_final_value_G) with its rank.  The all-time bound constants come from
platoon_smo.proofs.trust.infinite_horizon.

Trade-off (exact, T-free): a constant attack in the span of platoon_smo.proofs.trust.ic_equivalent_attacks
produces the output of an initial change, so every T without trust-dependent modes has it in ker G:
rank G <= 1 + h - dim(IC-equivalent attacks).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np
import sympy as sp

from platoon_smo.common.channels import channel_names
from platoon_smo.common.errors import SolverFailed
from platoon_smo.designer.assumptions import is_hurwitz_poly, observed_poles, pair_poles, s
from platoon_smo.designer.model import parameter_values
from platoon_smo.designer.numeric import CHOSEN, NumericDesign, numeric_design
from platoon_smo.designer.params import Params, load_params
from platoon_smo.designer.transform import Transformed, general_T

from .bounds import ThresholdConstants
from .general_T import lmi_injection
from .trust import (
    AttackTrust,
    InfiniteHorizon,
    LyapunovCertificate,
    TrustModes,
    _cancel,
    _mtxt,
    _nullspace,
    _rowbasis,
    _txt,
    all_time_constants,
    attack_trust,
    blocks_at,
    channel_status,
    infinite_horizon,
    lyapunov_certificate,
    trust_modes,
)

__all__ = ["StabilisedDesign", "stabilised_design", "verify_K", "quotient", "ALPHA", "MAX_DEN"]

#: default decay rate [1/s] of the stabilised modes (A_bar - K_bar C_bar + alpha I Hurwitz in the LMI)
ALPHA = 1.0
#: denominators of the rounded entries of K_bar
MAX_DEN = 10 ** 4


def _rat(x: float) -> sp.Rational:
    return sp.Rational(Fraction(float(x)).limit_denominator(MAX_DEN))


def _f(M: sp.Matrix) -> np.ndarray:
    return np.array(sp.Matrix(M).evalf(), dtype=float).reshape(M.shape)


def quotient(b: dict) -> dict:
    """The observable quotient of (A11, A21): R, R^+, A_bar = R A11 R^+, C_bar = A21 R^+ (exact, re-checked)."""
    A11, A21 = b["A11"], b["A21"]
    n1 = A11.rows
    Ob = _cancel(sp.Matrix.vstack(*[A21 * A11 ** k for k in range(n1)]))
    R = _rowbasis(Ob)
    Rp = R.T * (R * R.T).inv()
    Ab, Cb = _cancel(R * A11 * Rp), _cancel(A21 * Rp)
    if _cancel(R * A11 - Ab * R) != sp.zeros(*R.shape) or _cancel(A21 - Cb * R) != sp.zeros(*A21.shape):
        raise SolverFailed("observable quotient failed its exact check")  # pragma: no cover
    return {"R": R, "Rp": Rp, "A_bar": Ab, "C_bar": Cb}


def _shifted_hurwitz(A: sp.Matrix, alpha: sp.Rational) -> bool:
    """Every eigenvalue of A has Re < -alpha (Routh on det(sI - A) at s - alpha), exact."""
    if A.rows == 0:
        return True
    cp = sp.expand(A.charpoly(s).as_expr().subs(s, s - alpha))
    return is_hurwitz_poly(cp)[0] is True


def verify_K(base: Transformed, K: sp.Matrix, vals: dict, alpha: float, kept: sp.Matrix | None = None) -> dict:
    """Exact verification of a rational K for T_K T_0 (at ``vals``): what holds, and ``ok``.

    ``ok`` requires: every eigenvalue of A11 - K A21 on the observable part of (A11, A21), except those of the
    kept functionals ``kept`` (rows on x1, left-invariant), has Re < -alpha/2; the kept functionals stay
    left-invariant (kept K = 0 on them) with the drive [A12 D, E1 - K E2] not exciting them; and the modes of
    (A11 - K A21, E1 - K E2) that A21 sees are in C^- (the observer exists, erratum ``ass:polesE/observable``).
    The printed `ass:polesE` / `ass:polesF` and the EOI final value G are recorded, not required.
    """
    b = blocks_at(base, vals)
    K = sp.Matrix(K)
    n1, p = b["A11"].rows, b["A21"].rows
    out = {"K_shape_ok": K.shape == (n1, p)}
    if not out["K_shape_ok"]:
        out["ok"] = False
        out["reason"] = f"K must be ({n1}, {p}); got {K.shape}"
        return out
    A11K = _cancel(b["A11"] - K * b["A21"])
    E1K, F1K = _cancel(b["E1"] - K * b["E2"]), _cancel(b["F1"] - K * b["F2"])
    q = quotient(b)
    R, Rp = q["R"], q["Rp"]
    AbK = _cancel(q["A_bar"] - R * K * q["C_bar"])
    half = sp.Rational(alpha).limit_denominator(MAX_DEN) / 2
    kept = sp.zeros(0, n1) if kept is None else sp.Matrix(kept)
    if kept.rows:
        Mb = _cancel(kept * Rp)  # kept functionals on the quotient
        Nm = _nullspace(Mb)
        inv_kept = _cancel(Mb * AbK) == _cancel(Mb * q["A_bar"]) and _cancel(Mb * R * K) == sp.zeros(kept.rows, p)
        Ahat = _cancel((Nm.T * Nm).inv() * Nm.T * AbK * Nm)
        if _cancel(AbK * Nm - Nm * Ahat) != sp.zeros(*Nm.shape):
            inv_kept = False
        drive = sp.Matrix.hstack(b["A12"] * b["D"], E1K)
        kept_undriven = _cancel(kept * drive) == sp.zeros(kept.rows, drive.cols)
    else:
        Ahat, inv_kept, kept_undriven = AbK, True, True
    decay = _shifted_hurwitz(Ahat, half)
    pe, pf = pair_poles(A11K, E1K), pair_poles(A11K, F1K)
    oe, of = observed_poles(A11K, E1K, b["A21"]), observed_poles(A11K, F1K, b["A21"])
    obs = pair_poles(A11K.T, b["A21"].T)
    out.update({
        "observable_poles": [_txt(x) for x in obs.poles],
        "stabilised_part_decay": {"alpha_required": str(half), "holds": decay,
                                  "eigenvalues": [_txt(x) for x in Ahat.eigenvals(multiple=True)]
                                  if Ahat.rows <= 4 else "see observable_poles"},
        "kept_left_invariant": inv_kept, "kept_undriven": kept_undriven, "kept": _mtxt(kept),
        "ass:polesE": pe.verdict, "ass:polesE_poles": [_txt(x) for x in pe.poles],
        "ass:polesF": pf.verdict, "ass:polesF_poles": [_txt(x) for x in pf.poles],
        "ass:polesE_observed": oe.verdict, "ass:polesE_observed_poles": [_txt(x) for x in oe.poles],
        "ass:polesF_observed": of.verdict, "ass:polesF_observed_poles": [_txt(x) for x in of.poles],
        "scope": "exact at the parameter values"})
    out["ok"] = bool(decay and inv_kept and kept_undriven and oe.verdict is True)
    if not out["ok"]:
        out["reason"] = ", ".join(k for k, v in (("decay", decay), ("kept invariant", inv_kept),
                                                  ("kept undriven", kept_undriven),
                                                  ("observed ass:polesE", oe.verdict is True)) if not v)
    return out


@dataclass(frozen=True)
class StabilisedDesign:
    """The stabilised T = T_K T_0 of one design, with its exact verification and all-time bound constants."""

    order: tuple[int, ...]
    h: int
    alpha: float  #: decay rate asked of the LMI [1/s]; verified exactly at alpha / 2 after rounding
    keep_undriven: bool  #: trust-dependent modes the healthy drive never excites are kept (not stabilised)
    base: Transformed  #: T_0, the paper's witness T
    K: sp.Matrix  #: (n-p, p) rational gain of T_K (rows: x1 of T_0, columns: y = [y1; z])
    T: sp.Matrix  #: exact T = T_K T_0
    nd: NumericDesign  #: numeric_design(..., T=T, deploy="stabilised")
    modes: TrustModes  #: trust-dependent modes of the new T (empty unless keep_undriven)
    attacks: AttackTrust  #: G, rank and quantifiable / trust-relative directions of the new T
    horizon: InfiniteHorizon  #: all-time bounds of prop:err_bounds
    constants: ThresholdConstants  #: all-time constants of thm:threshold (horizon = inf)
    status: dict  #: channel -> status (platoon_smo.proofs.trust.channel_status)
    verification: dict  #: :func:`verify_K` facts (exact)
    ic_certificate: LyapunovCertificate | None = None  #: on the observable quotient (trust-free designs)
    R: sp.Matrix = field(default_factory=lambda: sp.zeros(0, 0))  #: quotient map x1 -> R x1
    C_bar: sp.Matrix = field(default_factory=lambda: sp.zeros(0, 0))  #: A21 = C_bar R
    lmi: dict = field(default_factory=dict)  #: solver facts

    def __repr__(self) -> str:
        return (f"StabilisedDesign({''.join(map(str, self.order))}:{self.h}, alpha={self.alpha}, "
                f"rank_G={self.attacks.rank}, status={self.status})")

    def recovery_time(self, e1_0_bound, margin) -> np.ndarray:
        """Per channel, a time after which an initial error |e1(0)| <= e1_0_bound (elementwise, on x1 of the
        new T) contributes less than ``margin`` to |A21 e1| (certified: |A21_j e^{A11 t} e1(0)| <=
        ||C_bar_j||_{P^-1} sqrt(lambda_max(P)) || |R| e1_0_bound ||_2 e^{-alpha_c t}); inf without a certificate."""
        e0 = np.asarray(e1_0_bound, dtype=float).reshape(-1)
        mg = np.broadcast_to(np.asarray(margin, dtype=float), (self.nd.p,))
        if self.ic_certificate is None:
            return np.full(self.nd.p, np.inf)
        c = self.ic_certificate
        P, a = _f(c.P), float(c.alpha)
        Pi = np.linalg.inv(P)
        Cbar = _f(self.C_bar)
        xi = np.linalg.norm(np.abs(_f(self.R)) @ e0) * math.sqrt(float(np.max(np.linalg.eigvalsh(P))))
        kap = np.sqrt(np.einsum("ij,jk,ik->i", Cbar, Pi, Cbar))
        with np.errstate(divide="ignore"):
            t = np.log(np.maximum(kap * xi / mg, 1.0)) / a
        return t

    def to_json(self) -> dict:
        """Exact T, K and the facts (JSON)."""
        chan = channel_names(self.nd.model.outputs, self.nd.ext.y1, self.nd.ext.y2)
        return {"order": list(self.order), "h": self.h, "alpha": self.alpha, "keep_undriven": self.keep_undriven,
                "T_0": {"family": self.base.family, "x1": list(self.base.witness)},
                "K": _mtxt(self.K), "K_columns": chan, "T": _mtxt(self.T),
                "verification": self.verification, "trust_modes": self.modes.to_json(),
                "attacks": self.attacks.to_json(), "all_time_bounds": self.horizon.to_json(),
                "status": self.status, "lmi": self.lmi,
                "ic_certificate": None if self.ic_certificate is None else {
                    "alpha": str(self.ic_certificate.alpha), "verified_exactly": self.ic_certificate.verify()}}


def stabilised_design(order=CHOSEN[0], h: int = CHOSEN[1], params: Params | None = None, alpha: float = ALPHA,
                      keep_undriven: bool = False) -> StabilisedDesign:
    """Option (b): T = T_K T_0 with K from an LMI, verified exactly, with all-time bound constants.

    Parameters
    ----------
    order, h : the design; default the chosen design of Sec. V.
    params : Params; default Table 1.
    alpha : decay rate [1/s] of the stabilised modes asked of the LMI (> 0).
    keep_undriven : keep the trust-dependent modes the healthy noise never excites (they then need a trusted
        start, but keep their attack directions quantifiable); default False: no trust-dependent mode left.

    Raises
    ------
    SolverFailed
        LMI status outside the accepted set, or the rounded K fails :func:`verify_K`.
    """
    if not (isinstance(alpha, (int, float)) and math.isfinite(alpha) and alpha > 0):
        from platoon_smo.common.errors import ParameterError
        raise ParameterError(f"alpha must be a finite number > 0 [1/s]; got {alpha!r}")
    params = params or load_params()
    nd0 = numeric_design(order, h, params)
    base = nd0.transformed
    vals = parameter_values(nd0.model, params)
    b = blocks_at(base, vals)
    q = quotient(b)
    Ab, Cb = q["A_bar"], q["C_bar"]
    kept = trust_modes(base, vals).undriven_left if keep_undriven else sp.zeros(0, b["A11"].rows)
    Mb = _cancel(kept * q["Rp"])
    Nm = _nullspace(Mb) if kept.rows else sp.eye(Ab.rows)
    Nmp = (Nm.T * Nm).inv() * Nm.T
    As, Cs = _cancel(Nmp * Ab * Nm), _cancel(Cb * Nm)
    Zn = lmi_injection(_f(As), _f(Cs), alpha)  # status checked against general_T.ACCEPTED, re-verified
    Z = sp.Matrix(Zn.shape[0], Zn.shape[1], lambda i, j: _rat(Zn[i, j]))
    K = _cancel(q["Rp"] * Nm * Z)
    ver = verify_K(base, K, vals, alpha, kept)
    if not ver["ok"]:
        raise SolverFailed(f"rounded K fails the exact verification ({ver.get('reason')}): {ver}")
    t = general_T(base, K)
    src = f"T_K T_0, T_0 = {base.family} x1 = {list(base.witness)}, K = {_mtxt(K)}"
    nd = numeric_design(order, h, params, T=t.T, deploy="stabilised", T_source=src)
    modes = trust_modes(nd.transformed, vals)
    attacks = attack_trust(nd.transformed, vals, modes)
    ih = infinite_horizon(nd)
    tc = all_time_constants(nd, ih)
    status = channel_status(ih, tc)
    cert, qn = None, quotient(blocks_at(nd.transformed, vals))
    if modes.trust_free:
        cert = lyapunov_certificate(qn["A_bar"])
    nd_ic = attacks.ic_equivalent.basis.cols
    ver["rank_G"] = attacks.rank
    ver["rank_G_bound_without_trust"] = 1 + h - nd_ic
    ver["G_final_value_exists"] = attacks.G is not None
    lmi = {"solver": "CLARABEL", "objective": "min ||Y||_F + tr P", "alpha": alpha, "Z_float": Zn.tolist(),
           "max_den": MAX_DEN}
    return StabilisedDesign(tuple(order), h, float(alpha), keep_undriven, base, K, sp.Matrix(t.T), nd, modes,
                            attacks, ih, tc, status, ver, cert, qn["R"], qn["C_bar"], lmi)
