"""`lem:attack_est` (Lemma 2): the limit of the EOI in sliding mode."""

from __future__ import annotations

import numpy as np
import sympy as sp

from ..derive import equivalent_injection, lyapunov_rate, simulate_error_system
from ._base import Context, claim, erratum, num

__all__ = ["LABEL", "check", "SIM_DELTA"]

LABEL = "lem:attack_est"

#: constant attack of the numeric corroboration [Delta u, Delta y2...] (|F2| Delta < rho)
SIM_DELTA = (2.0, 0.5, 0.5, 0.5)


def check(ctx: Context):
    nd = ctx.nd
    t = nd.transformed
    ei = equivalent_injection(t)
    ly = lyapunov_rate(t)
    Delta = np.array(SIM_DELTA[: 1 + nd.h])
    sim = simulate_error_system(nd, Delta)
    e1 = sim["e1"]
    derived = -nd.A21 @ e1 + nd.F2 @ Delta
    printed = -nd.A21 @ e1 - nd.F2 @ Delta
    err_d = float(np.max(np.abs(sim["nu_fil"] - derived)))
    err_p = float(np.max(np.abs(sim["nu_fil"] - printed)))
    rhs_attack = (np.abs(nd.A21) @ ctx.tc.e1_tilde + np.abs(nd.E2) @ nd.eta_bar + np.abs(nd.F2) @ nd.Delta_bar)
    pre = [
        {"name": "rho > |A21| e1_tilde + |E2| eta_bar + |F2| Delta_bar (+ Delta_y1 terms), Table 1", "holds":
            bool(np.all(nd.rho > rhs_attack)),
         "detail": f"margins {num(nd.rho - rhs_attack)} (without the Delta_y1 terms)"},
        {"name": "e1 converges (the limit in the statement depends on e1(t))", "holds": None,
         "detail": "needs ass:polesE/ass:polesF and constant inputs; see thm:attack_est"},
    ]
    evidence = {
        "nu_eq_derived": str(list(ei["nu_eq"])),
        "nu_eq_printed_without_eta": str(list(ei["printed"])),
        "derived_minus_printed_minus_E2_eta": str(list(ei["derived_minus_printed"])),
        "derived_equals_corrected_form": ei["matches_corrected"],
        "independent_of_A22s": ei["independent_of_A22s"],
        "proof_lyapunov_line_agrees_with_SMO_err_dyn": ly["agree"],
        "simulation": {"Delta": num(Delta), "t_end_s": sim["t_end"], "dt_s": sim["dt"], "method": "Euler, sgn",
                       "nu_fil_end": num(sim["nu_fil"]), "derived_limit": num(derived), "printed_limit": num(printed),
                       "max_abs_err_derived": num(err_d), "max_abs_err_printed": num(err_p)},
    }
    verdict = "fails" if not (ei["derived_minus_printed"] == sp.zeros(nd.p, 1)) else "holds-with-conditions"
    summary = ("Solving the e2 row of eq. (SMO_err_dyn) with e_y = 0, de_y/dt = 0 gives "
               "nu_eq = -A21 e1 + F2 Delta + H dDelta_y1/dt - A22 H Delta_y1 + E2 eta: the printed -F2 Delta has "
               "the wrong sign (the proof's own Lyapunov line is right). A simulation of the error system with a "
               f"constant attack converges to the derived value (error {num(err_d, 3)}), not the printed one "
               f"(error {num(err_p, 3)}). With Table 1 the lemma's rho condition fails on the z channels.")
    errata = [erratum(
        "lem:attack_est/F2_sign", "lem:attack_est (Lemma 2) and its proof",
        "lim nu_fil in -A21 e1 - F2 Delta + H dDelta_y1/dt - A22 H Delta_y1 + |E2| [-eta_bar, eta_bar]",
        "lim nu_fil in -A21 e1 + F2 Delta + H dDelta_y1/dt - A22 H Delta_y1 + |E2| [-eta_bar, eta_bar]",
        f"sympy solve of eq. (SMO_err_dyn) in sliding: derived - printed = {list(ei['derived_minus_printed'])} "
        f"(= 2 F2 Delta); simulation nu_fil(8 s) = {num(sim['nu_fil'], 6)} vs derived {num(derived, 6)}")]
    stmt = ("Noiseless, with rho large enough to dominate every term of de_y/dt, the observer slides (e_y -> 0) "
            "and the filtered EOI tends to the equivalent injection -A21 e1 - F2 Delta + H dDelta_y1/dt - "
            "A22 H Delta_y1 up to |E2| eta_bar.")
    return claim(ctx, LABEL, verdict, stmt, summary, evidence, pre), errata
