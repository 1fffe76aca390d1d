"""`lem:undetectable` (Lemma 4): stealthiness does not depend on the measurement noise zeta_{i,1}.

Statement: for system (SMO_system), "the attack is stealthy when zeta_{i,1} = 0" <=> "the attack is stealthy
when zeta_{i,1} != 0"; the proof reduces both to x2(Delta) + H Delta_y1 = x2(0).

Derivation (:func:`output_difference`).  In the Laplace domain the output of the extended system is
Y = C_e (sI - A)^{-1} (x(0) + B_e U + E_e Eta + F_e Delta) + c/s + D Z1 + H Delta_Y1, with U the known input
[u_a; c2], Eta = [eta~; zeta_{i,2}] and Z1 = zeta_{i,1} as free symbols.  The difference between the attacked
world and the imitated healthy one (same x(0), U, Eta, Z1: the reading of `def:stealthy`) is computed
exactly with the noise present and with the noise set to zero; the lemma holds iff both are the same
expression and neither contains Z1 (or Eta, U, x(0)).  x2 = C_e x for every admissible T, so the check
on the extended system is the check on eq. (SMO_system) for every T.  It is done for the nominal model
(tau_hat, eta an exogenous input) and the true plant (tau_{i-1}): symbolically for the chosen design,
and exactly at the parameter values for one design per h (all 120 would take 15-25 s).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import sympy as sp
from sympy.polys.constructor import construct_domain

from platoon_smo.designer.extended import ExtendedSystem

from ..laplace import resolvent, s
from ..stealthy import plant_matrices
from ._base import Context, Evidence, precondition, record

__all__ = ["LABEL", "STATEMENT", "APPLIED_IN", "ERRATA", "UndetectableLemmaEvidence", "derive", "verdict", "check",
           "output_difference"]

LABEL = "lem:undetectable"

STATEMENT = ("For system (SMO_system): an attack is stealthy when zeta_{i,1} = 0 iff it is stealthy when "
             "zeta_{i,1} != 0.")

#: where the toolkit applies the result: stealthy attacks are derived noise-free for every design
APPLIED_IN = (("proofs/stealthy.py", "stealthy_class"),)

#: the errata this claim can report
ERRATA = ()


def _vec(name: str, k: int) -> sp.Matrix:
    return sp.Matrix(sp.symbols(f"{name}1:{k + 1}")) if k else sp.zeros(0, 1)


def _vanishes(e: sp.Expr) -> bool:
    """``sp.cancel(e) == 0`` for a rational function with rational coefficients, decided in its field (the element is
    0 there iff its numerator is the zero polynomial), without cancel's expression rewriting; anything else by cancel."""
    K, (v,) = construct_domain([e], field=True)
    if K.is_QQ or K.is_ZZ or (K.is_FractionField and (K.domain.is_ZZ or K.domain.is_QQ)):
        return not v
    return sp.cancel(e) == 0


def output_difference(ext: ExtendedSystem, plant: str = "nominal", vals: dict | None = None) -> dict:
    """Y(Delta, Delta_y1) - Y(0, 0) with and without noise, exactly (see the module docstring).

    Returns
    -------
    dict
        "difference" (the noisy one, (p, 1) Matrix), "equal" (noisy == noiseless difference),
        "noise_free" (no Z1, Eta, U or x(0) symbol in it), "proof_form" (difference equals
        x2(Delta) - x2(0) + H Delta_Y1 with x2 = C_e x, the proof's condition), "plant".
        With ``vals`` the model's parameters are replaced by their exact values first (faster; the check is
        then exact at those values), else the check is symbolic in every parameter.
    """
    A, F = plant_matrices(ext, plant)
    sub = (lambda M: sp.Matrix(M).xreplace(vals)) if vals else sp.Matrix  # noqa: E731
    A, F = sub(A), sub(F)
    n, p, h = ext.n, ext.p, ext.h
    x0, U, Eta = _vec("x0_", n), _vec("U", ext.B_e.cols), _vec("Eta", ext.E_e.cols)
    Z1, Dl, DY = _vec("Z1_", p - h), _vec("Dl", 1 + h), _vec("DY1_", p - h)
    CR = sp.Matrix(ext.C_e) * resolvent(A)
    B, E, D, H, c = (sub(M) for M in (ext.B_e, ext.E_e, ext.D, ext.H, ext.c))

    def Y(delta, dy1, z1, eta):
        out = CR * (x0 + B * U + E * eta + F * delta) + c / s
        if p - h:
            out += D * z1 + H * dy1
        return out

    zD, zY, zZ, zE = sp.zeros(1 + h, 1), sp.zeros(p - h, 1), sp.zeros(p - h, 1), sp.zeros(Eta.rows, 1)
    noisy = Y(Dl, DY, Z1, Eta) - Y(zD, zY, Z1, Eta)
    clean = Y(Dl, DY, zZ, zE) - Y(zD, zY, zZ, zE)
    noise_syms = list(Z1) + list(Eta) + list(U) + list(x0)
    x2diff = CR * F * Dl  # x2(Delta) - x2(0) = C_e (x(Delta) - x(0))
    proof = x2diff + (H * DY if p - h else sp.zeros(p, 1))

    def is_zero(M: sp.Matrix) -> bool:
        """Every entry, a rational function of s, the parameters and the symbols, cancels to 0 (cancel is a complete
        zero test of rational functions; for M linear in the symbols it is the test that its constant part and every
        coefficient vanish)."""
        return all(_vanishes(e) for e in M)

    difference = noisy.applyfunc(sp.cancel)
    # the reduced form p/q (coprime p, q) of a rational function holds a symbol iff the function depends on it
    noise = set(noise_syms)
    return {"plant": plant, "difference": difference,
            "equal": is_zero(noisy - clean),
            "noise_free": not any(e.free_symbols & noise for e in difference),
            "proof_form": is_zero(noisy - proof)}


@dataclass(frozen=True, repr=False)
class UndetectableLemmaEvidence(Evidence):
    """What `lem:undetectable`'s verdict and text are computed from."""

    per_plant: dict  #: {"nominal"|"true": {"designs", "failing", "scope"}}: one design per h, exact at the values
    chosen: dict  #: {"nominal"|"true": output_difference(...)} of the chosen design, symbolic

    @property
    def holds(self) -> bool:
        """Both statements reduce to the same noise-free condition on every design checked."""
        chosen_ok = all(r["equal"] and r["noise_free"] and r["proof_form"] for r in self.chosen.values())
        return chosen_ok and all(not v["failing"] for v in self.per_plant.values())

    def to_json(self) -> dict:
        return {
            "method": "exact Laplace-domain outputs with symbolic x(0), U, Eta = [eta~; zeta_2], Z1 = zeta_1",
            "per_plant": self.per_plant,
            "chosen_design_symbolic": {pl: {k: r[k] for k in ("equal", "noise_free", "proof_form")}
                                       for pl, r in self.chosen.items()},
            "chosen_design_difference": [str(sp.factor(x)) for x in self.chosen["nominal"]["difference"]],
            "also_independent_of": "zeta_{i,2} (through the filter), eta, u_a and x(0)",
        }


def derive(ctx: Context) -> UndetectableLemmaEvidence:
    """Output differences with and without noise: one design per h at the values, the chosen one symbolically."""
    per_plant = {}
    # one design per h (the first order; every y1/y2 split size) exactly at the parameter values, and the
    # chosen design symbolically: the check is structural (linearity), ~0.2 s per design and plant
    reps = [min((d for d in ctx.space.designs if d.h == h), key=lambda d: tuple(d.order))
            for h in sorted({d.h for d in ctx.space.designs})]
    for plant in ("nominal", "true"):
        bad = []
        for d in reps:
            r = output_difference(d.ext, plant, ctx.vals)
            if not (r["equal"] and r["noise_free"] and r["proof_form"]):
                bad.append({"order": list(d.order), "h": d.h, "equal": r["equal"], "noise_free": r["noise_free"],
                            "proof_form": r["proof_form"]})
        per_plant[plant] = {"designs": [[list(d.order), d.h] for d in reps], "failing": bad,
                            "scope": "exact at the parameter values"}
    chosen = {pl: output_difference(ctx.chosen.ext, pl) for pl in ("nominal", "true")}  # symbolic
    return UndetectableLemmaEvidence(per_plant, chosen)


def verdict(ev: UndetectableLemmaEvidence) -> str:
    """'holds' when every difference is noise-free and the same with and without noise, else 'fails'."""
    return "holds" if ev.holds else "fails"


def preconditions(ev: UndetectableLemmaEvidence) -> list[dict]:
    """The reading of def:stealthy the lemma needs."""
    return [precondition(
        "shared_realisation", "both worlds share the noise realisation, x(0), the known input u_a and eta "
        "(def:stealthy)", True,
        "implicit in def:stealthy's y_{i,a}(Delta, t) = y_{i,a}(0, t); with independent noise no "
        "attack could be stealthy. In the true plant eta~ is not an input (tau_{i-1} is used)")]


def summary(ev: UndetectableLemmaEvidence) -> str:
    """The verdict in one sentence."""
    if not ev.holds:
        return "The output difference depends on the noise for some design: see evidence."
    return ("For one design per h (exact at the parameter values) and the chosen one (symbolically), and "
            "both the nominal model and the true plant, the output difference between "
            "the attacked and the imitated healthy world is C_e (sI - A)^{-1} F_e Delta + H Delta_Y1, the same "
            "expression with and without zeta_{i,1} (and zeta_{i,2}, eta): the two statements are equivalent, "
            "as the proof says (linearity, noise entering additively and identically in both worlds).")


def headline(ev: UndetectableLemmaEvidence) -> str:
    """The verdict in one line (the verdict table of claims.md)."""
    if not ev.holds:
        return "The output difference depends on the noise for some design."
    return "The two forms of def:stealthy are equivalent: the output difference is free of noise on every design checked."


def corrected(ev: UndetectableLemmaEvidence) -> dict:
    """No corrected form is derived."""
    return {"holds": None, "form": "none derived"}


def check(ctx: Context):
    """The claim record of `lem:undetectable` and its errata: :func:`derive`, then everything else from the evidence."""
    return record(ctx, sys.modules[__name__])
