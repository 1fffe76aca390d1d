"""`lem:attack_est` (Lemma 2): the limit of the EOI in sliding mode.

Symbols: A21, A22, E2, F2, H of eq. (SMO_system); nu_eq the equivalent injection (nu in ideal sliding,
e_y = 0, de_y/dt = 0), nu_fil of eq. (EOI).  Derived (:func:`platoon_smo.proofs.derive.equivalent_injection`):
nu_eq = -A21 e1 + F2 Delta + H dDelta_y1/dt - A22 H Delta_y1 + E2 eta; the printed -F2 Delta has the wrong
sign (erratum ``lem:attack_est/F2_sign``).  A noiseless Euler simulation of eq. (SMO_err_dyn) + (EOI) with
a constant attack corroborates the derived limit.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np
import sympy as sp

from platoon_smo.common.numbers import show

from ..derive import equivalent_injection, lyapunov_rate, simulate_error_system
from ._base import Context, Evidence, erratum, num, precondition, record

__all__ = ["LABEL", "STATEMENT", "APPLIED_IN", "ERRATA", "SIM_DELTA", "AttackEstLemmaEvidence", "derive",
           "verdict", "check"]

LABEL = "lem:attack_est"

STATEMENT = ("Noiseless, with rho large enough to dominate every term of de_y/dt, the observer slides (e_y -> 0) "
             "and the filtered EOI tends to the equivalent injection -A21 e1 - F2 Delta + H dDelta_y1/dt - "
             "A22 H Delta_y1 up to |E2| eta_bar.")

#: where the toolkit applies the result (file, and the name in it), with the corrected sign of F2 Delta
APPLIED_IN = (("attack/model.py", "build_model"), ("simulation/scenarios.py", "sine_response_peak"))

#: the errata this claim can report
ERRATA = ("lem:attack_est/F2_sign",)

#: constant attack of the numeric corroboration [Delta u, Delta y2...] (|F2| Delta < rho)
SIM_DELTA = (2.0, 0.5, 0.5, 0.5)


@dataclass(frozen=True, repr=False)
class AttackEstLemmaEvidence(Evidence):
    """What `lem:attack_est`'s verdict and text are computed from (chosen design, Table 1)."""

    nu_eq: sp.Matrix  #: derived equivalent injection
    printed: sp.Matrix  #: printed limit without the eta term
    derived_minus_printed: sp.Matrix  #: nu_eq - E2 eta - printed (2 F2 Delta when the sign slips)
    matches_corrected: bool
    independent_of_A22s: bool
    lyapunov_agrees: bool  #: the proof's Lyapunov line agrees with eq. (SMO_err_dyn)
    p: int
    Delta: np.ndarray  #: the simulated constant attack
    sim: dict  #: platoon_smo.proofs.derive.simulate_error_system output
    derived_limit: np.ndarray  #: -A21 e1(t_end) + F2 Delta
    printed_limit: np.ndarray  #: -A21 e1(t_end) - F2 Delta
    err_derived: float  #: max |nu_fil(t_end) - derived_limit|
    err_printed: float
    rho_margin: np.ndarray  #: rho - (|A21| e1_tilde + |E2| eta_bar + |F2| Delta_bar)

    @property
    def sign_slip(self) -> bool:
        """The derived limit differs from the printed one."""
        return self.derived_minus_printed != sp.zeros(self.p, 1)

    def to_json(self) -> dict:
        return {
            "nu_eq_derived": str(list(self.nu_eq)),
            "nu_eq_printed_without_eta": str(list(self.printed)),
            "derived_minus_printed_minus_E2_eta": str(list(self.derived_minus_printed)),
            "derived_equals_corrected_form": self.matches_corrected,
            "independent_of_A22s": self.independent_of_A22s,
            "proof_lyapunov_line_agrees_with_SMO_err_dyn": self.lyapunov_agrees,
            "simulation": {"Delta": num(self.Delta), "t_end_s": self.sim["t_end"], "dt_s": self.sim["dt"],
                           "method": "Euler, sgn", "nu_fil_end": num(self.sim["nu_fil"]),
                           "derived_limit": num(self.derived_limit), "printed_limit": num(self.printed_limit),
                           "max_abs_err_derived": num(self.err_derived),
                           "max_abs_err_printed": num(self.err_printed)},
        }


def derive(ctx: Context) -> AttackEstLemmaEvidence:
    """The facts: the equivalent injection derived exactly, the proof's Lyapunov line, a simulated limit."""
    nd = ctx.nd
    t = nd.transformed
    ei = equivalent_injection(t)
    Delta = np.array(SIM_DELTA[: 1 + nd.h])
    sim = simulate_error_system(nd, Delta)
    derived = -nd.A21 @ sim["e1"] + nd.F2 @ Delta
    printed = -nd.A21 @ sim["e1"] - nd.F2 @ Delta
    rhs_attack = np.abs(nd.A21) @ ctx.tc.e1_tilde + np.abs(nd.E2) @ nd.eta_bar + np.abs(nd.F2) @ nd.Delta_bar
    return AttackEstLemmaEvidence(
        nu_eq=ei["nu_eq"], printed=ei["printed"], derived_minus_printed=ei["derived_minus_printed"],
        matches_corrected=ei["matches_corrected"], independent_of_A22s=ei["independent_of_A22s"],
        lyapunov_agrees=lyapunov_rate(t)["agree"], p=nd.p, Delta=Delta, sim=sim, derived_limit=derived,
        printed_limit=printed, err_derived=float(np.max(np.abs(sim["nu_fil"] - derived))),
        err_printed=float(np.max(np.abs(sim["nu_fil"] - printed))), rho_margin=nd.rho - rhs_attack)


def verdict(ev: AttackEstLemmaEvidence) -> str:
    """'fails' when the derived limit differs from the printed one, else 'holds-with-conditions' (e1 converges)."""
    return "fails" if ev.sign_slip else "holds-with-conditions"


def preconditions(ev: AttackEstLemmaEvidence) -> list[dict]:
    """The hypotheses of the lemma, checked on Table 1."""
    return [
        precondition("rho_condition", "rho > |A21| e1_tilde + |E2| eta_bar + |F2| Delta_bar (+ Delta_y1 terms), "
                     "Table 1", bool(np.all(ev.rho_margin > 0)),
                     f"margins {num(ev.rho_margin)} (without the Delta_y1 terms)"),
        precondition("e1_converges", "e1 converges (the limit in the statement depends on e1(t))", None,
                     "needs ass:polesE/ass:polesF and constant inputs; see thm:attack_est"),
    ]


def summary(ev: AttackEstLemmaEvidence) -> str:
    """The verdict in two sentences."""
    return ("Solving the e2 row of eq. (SMO_err_dyn) with e_y = 0, de_y/dt = 0 gives "
            "nu_eq = -A21 e1 + F2 Delta + H dDelta_y1/dt - A22 H Delta_y1 + E2 eta: the printed -F2 Delta has "
            "the wrong sign (the proof's own Lyapunov line is right). A simulation of the error system with a "
            f"constant attack converges to the derived value (error {num(ev.err_derived, 3)}), not the printed one "
            f"(error {num(ev.err_printed, 3)}). With Table 1 the lemma's rho condition fails on the z channels.")


def errata(ev: AttackEstLemmaEvidence) -> list[dict]:
    """Erratum ``lem:attack_est/F2_sign``."""
    return [erratum(
        "lem:attack_est/F2_sign", "lem:attack_est (Lemma 2) and its proof",
        "lim nu_fil in -A21 e1 - F2 Delta + H dDelta_y1/dt - A22 H Delta_y1 + |E2| [-eta_bar, eta_bar]",
        "lim nu_fil in -A21 e1 + F2 Delta + H dDelta_y1/dt - A22 H Delta_y1 + |E2| [-eta_bar, eta_bar]",
        f"sympy solve of eq. (SMO_err_dyn) in sliding: derived - printed = {list(ev.derived_minus_printed)} "
        f"(= 2 F2 Delta); simulation nu_fil(8 s) = {num(ev.sim['nu_fil'], 6)} vs derived {num(ev.derived_limit, 6)}")]


def headline(ev: AttackEstLemmaEvidence) -> str:
    """The verdict in one line (the verdict table of claims.md)."""
    if ev.sign_slip:
        return (f"The printed -F2 Delta has the wrong sign: a simulation converges to +F2 Delta (error "
                f"{show(ev.err_derived)}), not to the printed limit (error {show(ev.err_printed)}).")
    return "The printed equivalent injection is the derived one, once e1 converges."


def corrected(ev: AttackEstLemmaEvidence) -> dict:
    """nu_eq with +F2 Delta, checked against the simulated limit."""
    return {"holds": bool(ev.err_derived < 0.01 * max(1.0, ev.err_printed)),
            "form": "nu_eq = -A21 e1 + F2 Delta + H dDelta_y1/dt - A22 H Delta_y1 + E2 eta (simulated limit "
                    f"error {show(ev.err_derived)})"}


def check(ctx: Context):
    """The claim record of `lem:attack_est` and its errata: :func:`derive`, then everything else from the evidence."""
    return record(ctx, sys.modules[__name__])
