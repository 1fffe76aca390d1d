"""`thm:attack_est` (Theorem 2): under ass:bound .. ass:rank the EOI estimates a constant attack.

Paper symbols: A11, A21, E1, E2, F1, F2 of eq. (SMO_system); nu_fil of eq. (EOI); Delta = [Delta u;
Delta y_2]; G = A21 A11^+ F1 - F2 (the matrix of ass:rank); L_B = lim_{s->0} (sI - A11)^{-1} B
(platoon_smo.proofs.derive.final_value_operator); W_y = lim_{t->oo} A21 e^{A11 t} (free response seen by the EOI,
platoon_smo.proofs.laplace.free_output_limit).

Printed (statement and proof):  e1 -> -A11^+ (|E1| [-eta_bar, eta_bar] + F1 Delta),
nu_fil -> G Delta + (A21 A11^+ |E1| + |E2|) [-eta_bar, eta_bar],  and  G^+ nu_fil - Delta -> the eta box.
Derived (noiseless, Delta_y1 = 0, constant Delta and eta, e1(0) = 0):  de1/dt = A11 e1 - E1 eta - F1 Delta
gives e1 -> -L_F Delta - L_E eta; with the corrected lem:attack_est (nu_eq = -A21 e1 + F2 Delta + E2 eta)
nu_fil -> -G Delta + (E2 + A21 L_E) eta with G = -A21 L_F - F2, so the estimate is Delta_hat = -G^+ nu_fil
(erratum ``thm:attack_est/sign``); G^+ nu_fil, as printed, tends to -Delta.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np
import sympy as sp
from scipy.linalg import expm

from platoon_smo.common.numbers import show
from platoon_smo.designer.assumptions import pinv
from platoon_smo.designer.transform import Transformed, min_norm, selection_family

from ..derive import attack_estimate_chain, simulate_error_system
from ..laplace import free_output_limit
from ._base import Context, Evidence, erratum, fmt, num, precondition, record

__all__ = ["LABEL", "STATEMENT", "APPLIED_IN", "ERRATA", "AttackEstEvidence", "derive", "verdict", "check",
           "SIM_DELTA", "SIM_ATOL", "FREE_T", "FREE_ATOL", "survey"]

LABEL = "thm:attack_est"

STATEMENT = ("Noiseless, rho as in prop:err_bounds, ass:bound .. ass:rank: (A21 A11^+ F1 - F2)^+ nu_fil - Delta "
             "tends to (A21 A11^+ F1 - F2)^+ (A21 A11^+ |E1| + |E2|) [-eta_bar, eta_bar], so the attack is "
             "quantifiable.")

#: where the toolkit applies the result (with the corrected sign Delta_hat = -G^+ nu_fil)
APPLIED_IN = (("codegen/observer.py", "estimate_gain"), ("codegen/c/smo_api.c", "estimate"),
              ("codegen/reference.py", "estimate"), ("simulation/checks.py", "estimate_bound"),
              ("simulation/scenarios.py", "eoi_gain"))

#: the errata this claim can report
ERRATA = ("thm:attack_est/sign", "thm:attack_est/e1_final", "thm:attack_est/e1_initial")

#: constant attack [Delta u, Delta y_2 (gap, v, a)] of the numeric corroboration; mixed signs so a sign
#: slip cannot hide, small enough that |F2| Delta + |A21| e1(oo) < rho on every channel (checked)
SIM_DELTA = (1.5, 0.4, -0.3, 0.2)

#: abs. tolerance on |Delta_hat(t_end) - Delta| in the simulation: the EOI filter tail
#: e^{A_nu t_end} max|G Delta| is ~7e-4 at t_end = 8 s, A_nu = -1, plus Euler chattering O(rho dt) = 1e-3
SIM_ATOL = 5e-3

#: horizon [s] and abs. tolerance of the numeric check A21 e^{A11 T} ~ W_y (slowest decaying mode of the
#: chosen A11 is e^{-T / tau_hat} ~ 1e-236 at T = 60 s: only round-off remains)
FREE_T = 60.0
FREE_ATOL = 1e-9


def _members(d) -> list[Transformed]:
    """The selection and min_norm members of a design whose observer exists (ass:polesE holds)."""
    ok = {tuple(m.witness) for m in d.members["selection"] if m.polesE.verdict is True}
    out = []
    if ok:
        for t in selection_family(d.ext):
            if tuple(t.witness) in ok:
                out.append(t)
                if len(out) == len(ok):
                    break
    if d.members["min_norm"][0].polesE.verdict is True:
        out.append(min_norm(d.ext))
    return out


def _abs(M: sp.Matrix) -> sp.Matrix:
    return M.applyfunc(sp.Abs)


def _bounds(t: Transformed, chain: dict, vals: dict, eta_bar: sp.Matrix) -> tuple[sp.Matrix, sp.Matrix]:
    """(printed, derived) elementwise bound on |Delta_hat - Delta| at the parameter values (exact).

    printed: |G^+ (A21 A11^+ |E1| + |E2|)| eta_bar (the tight box of the printed set);
    derived: |G^+ (E2 + A21 L_E)| eta_bar (Delta_hat - Delta = -G^+ (E2 + A21 L_E) eta).
    """
    ev = lambda M: sp.Matrix(M).xreplace(vals)  # noqa: E731  exact (vals are Rationals)
    A11, A21, E1, E2 = ev(t.A11), ev(t.A21), ev(t.E1), ev(t.E2)
    Gp = pinv(ev(chain["G"]))
    printed = _abs(Gp * (A21 * pinv(A11) * _abs(E1) + _abs(E2))) * eta_bar
    derived = _abs(Gp * ev(chain["eta_gain"])) * eta_bar
    return printed, derived


def _eta_bar(ctx: Context, ext) -> sp.Matrix:
    """eta_bar = [eta~_bar; zeta_2_bar] of a design, exact (ass:bound)."""
    zb = ctx.params.exact("zeta_bar")
    return sp.Matrix([ctx.params.exact("eta_tilde_bar")] + [zb[j - 1] for j in ext.y2])


def survey(ctx: Context) -> dict:
    """Every design with an observer (selection + min_norm members with ass:polesE), exact.

    Counts the members where G (final value) equals the printed A21 A11^+ F1 - F2, where the e1 final
    value has the opposite sign of the printed -A11^+ F1 Delta (and is non-zero), and, for members with
    ass:rank, where the printed eta bound equals the derived one at the parameter values.
    """
    n = n_G = n_e1_nonzero = n_e1_flip = n_rank = n_bound = 0
    n_A11_singular = 0
    bad: list[str] = []
    for d in ctx.space.designs:
        ranked = {tuple(m.witness) for m in d.members["selection"] if m.rank.verdict is True}
        mn_rank = d.members["min_norm"][0].rank.verdict is True
        eb = _eta_bar(ctx, d.ext)
        for t in _members(d):
            c = attack_estimate_chain(t)  # raises if the final value does not exist (ass:polesF fails)
            n += 1
            n_A11_singular += int(sp.Matrix(t.A11).det() == 0)
            n_G += int(c["G_equals_printed"])
            nz = c["e1_coeff"] != sp.zeros(*c["e1_coeff"].shape)
            n_e1_nonzero += int(nz)
            n_e1_flip += int(nz and c["e1_sign_flipped"])
            if not c["G_equals_printed"]:
                bad.append(f"{list(d.order)} h={d.h} {t.family} {list(t.witness)}")
            if (t.family == "selection" and tuple(t.witness) in ranked) or (t.family == "min_norm" and mn_rank):
                n_rank += 1
                pb, db = _bounds(t, c, ctx.vals, eb)
                n_bound += int(pb == db)
    return {"members_with_observer": n, "A11_singular": n_A11_singular, "G_equals_printed": n_G,
            "G_differs": bad, "e1_coeff_nonzero": n_e1_nonzero, "e1_sign_opposite_to_printed": n_e1_flip,
            "members_with_rank": n_rank, "printed_eta_bound_equals_derived": n_bound,
            "scope": "families selection and min_norm of every (T_y, h); bounds exact at the parameter values"}


@dataclass(frozen=True, repr=False)
class AttackEstEvidence(Evidence):
    """What `thm:attack_est`'s verdict and text are computed from (chosen design exact, simulated, surveyed)."""

    NOTES = {"printed_estimate_is_minus_Delta": "G^+ nu_fil (printed estimate) tends to -Delta, exactly",
             "corrected_estimate_is_Delta": "-G^+ nu_fil (corrected estimate) tends to Delta, exactly",
             "free_response.Gpinv_W_y": "G^+ W_y: the bias of Delta_hat per unit e1(0)",
             "free_response.max_abs_err": "max |A21 expm(A11 FREE_T) - W_y| (FREE_T in free_response.t_s)",
             "simulation.Delta_hat_corrected": "-G^+ nu_fil(t_end)",
             "simulation.Delta_hat_printed": "G^+ nu_fil(t_end)",
             "simulation.max_abs_printed_plus_Delta": "max |G^+ nu_fil(t_end) + Delta|",
             "counterexample_printed_statement.lim_printed_minus_Delta": "lim G^+ nu_fil - Delta (eta = 0)"}
    DATA_MAPS = ("A11_eigenvalues",)

    q: int  #: 1 + h attacks
    order: tuple  #: y order of the chosen design
    witness: tuple  #: x1 of the selection witness
    member: object  #: its MemberResult (ass:polesE, ass:polesF, ass:rank)
    det: sp.Expr  #: det(A11)
    eig: dict  #: eigenvalues of A11 (text) -> multiplicity
    chain: dict  #: platoon_smo.proofs.derive.attack_estimate_chain
    printed_estimate: sp.Matrix  #: lim G^+ nu_fil per unit Delta (eta = 0)
    bound_printed: sp.Matrix  #: |G^+ (A21 A11^+ |E1| + |E2|)| eta_bar
    bound_derived: sp.Matrix  #: |G^+ (E2 + A21 L_E)| eta_bar
    Wy: sp.Matrix  #: lim A21 e^{A11 t}
    bias: sp.Matrix  #: G^+ W_y
    free_err: float  #: max |A21 expm(A11 FREE_T) - W_y|
    Delta: np.ndarray  #: the simulated constant attack
    reach: np.ndarray  #: |A21||e1(oo)| + |F2||Delta| against rho
    rho: np.ndarray
    sim: dict  #: simulate_error_system output
    Gn: np.ndarray  #: G at the values
    est_derived: np.ndarray  #: -G^+ nu_fil(t_end)
    est_printed: np.ndarray  #: G^+ nu_fil(t_end)
    e1_inf: np.ndarray  #: derived final value of e1
    survey: dict  #: survey(ctx)
    bounds: dict  #: {"Delta_bar", "eta_bar"}
    tc: object  #: ThresholdConstants (rho condition)

    @property
    def err_derived(self) -> float:
        """max |-G^+ nu_fil(t_end) - Delta|."""
        return float(np.max(np.abs(self.est_derived - self.Delta)))

    @property
    def err_printed(self) -> float:
        """max |G^+ nu_fil(t_end) - Delta|."""
        return float(np.max(np.abs(self.est_printed - self.Delta)))

    @property
    def err_printed_minus(self) -> float:
        """max |G^+ nu_fil(t_end) + Delta|."""
        return float(np.max(np.abs(self.est_printed + self.Delta)))

    @property
    def printed_is_minus_identity(self) -> bool:
        """G^+ nu_fil tends to -Delta exactly."""
        return self.printed_estimate == -sp.eye(self.q)

    @property
    def derived_is_identity(self) -> bool:
        """-G^+ nu_fil tends to Delta exactly."""
        return (-self.printed_estimate).applyfunc(sp.cancel) == sp.eye(self.q)

    @property
    def e1_flipped(self) -> bool:
        """The e1 final value has the opposite sign of the printed one, and is non-zero."""
        c = self.chain["e1_coeff"]
        return bool(self.chain["e1_sign_flipped"] and c != sp.zeros(*c.shape))

    def to_json(self) -> dict:
        ch, sim, Delta, pb, db = self.chain, self.sim, self.Delta, self.bound_printed, self.bound_derived
        return self.with_notes({
            "A11_det": str(self.det), "A11_eigenvalues": self.eig, "L_F": fmt(ch["L_F"]),
            "G_final_value": fmt(ch["G"]), "G_printed_A11_pinv": fmt(ch["G_printed"]),
            "G_equals_printed": ch["G_equals_printed"],
            "e1_final_coeff_of_Delta_derived": fmt(ch["e1_coeff"]),
            "e1_final_coeff_of_Delta_printed": fmt(ch["e1_coeff_printed"]),
            "e1_sign_opposite": ch["e1_sign_flipped"],
            "nu_fil_final_coeff_of_Delta_derived": fmt(ch["nu_coeff"]),
            "printed_estimate_is_minus_Delta": self.printed_is_minus_identity,
            "corrected_estimate_is_Delta": self.derived_is_identity,
            "eta_gain_derived_E2_plus_A21_L_E": fmt(ch["eta_gain"]),
            "eta_bound_printed": [str(x) for x in pb], "eta_bound_derived": [str(x) for x in db],
            "eta_bound_equal": pb == db,
            "free_response": {"W_y": fmt(self.Wy), "Gpinv_W_y": fmt(self.bias), "t_s": FREE_T,
                              "max_abs_err": num(self.free_err, 3),
                              "tolerance": FREE_ATOL, "agrees": self.free_err <= FREE_ATOL},
            "all_designs": self.survey,
            "simulation": {"Delta": num(Delta), "t_end_s": sim["t_end"], "dt_s": sim["dt"], "method": "Euler, sgn",
                           "nu_fil_end": num(sim["nu_fil"], 8), "minus_G_Delta": num(-self.Gn @ Delta, 8),
                           "Delta_hat_corrected": num(self.est_derived, 8),
                           "Delta_hat_printed": num(self.est_printed, 8),
                           "max_abs_err_corrected": num(self.err_derived, 3),
                           "max_abs_err_printed": num(self.err_printed, 3),
                           "max_abs_printed_plus_Delta": num(self.err_printed_minus, 3), "tolerance": SIM_ATOL,
                           "e1_end": num(sim["e1"], 8), "e1_final_value_derived": num(self.e1_inf, 8),
                           "max_abs_err_e1": num(float(np.max(np.abs(sim["e1"] - self.e1_inf))), 3)},
            "counterexample_printed_statement": {
                "Delta": num(Delta), "eta": 0, "lim_printed_minus_Delta": num(-2 * Delta),
                "printed_box_half_widths": [str(x) for x in pb],
                # the printed statement: lim G^+ nu_fil - Delta in the box +-pb; with eta = 0 it is -2 Delta
                "outside_box_per_component": [bool(abs(2 * Delta[k]) > float(pb[k])) for k in range(self.q)]},
        })


def derive(ctx: Context) -> AttackEstEvidence:
    """Exact sign chain and eta bound on the chosen design, the free response, a simulation, a survey."""
    nd = ctx.nd
    t = nd.transformed
    ch = attack_estimate_chain(t)
    A11, A21 = sp.Matrix(t.A11), sp.Matrix(t.A21)
    q = 1 + nd.h
    Gp = pinv(ch["G"])
    pb, db = _bounds(t, ch, ctx.vals, _eta_bar(ctx, nd.ext))  # the eta bound of the statement (exact)
    # free response: W_y e1(0) stays in nu_fil (A11 has eigenvalue 0 seen by A21)
    Wy = free_output_limit(A21, A11)
    Wy_num = np.array(Wy.xreplace(ctx.vals).evalf(), dtype=float)
    # numeric corroboration: eq. (SMO_err_dyn) + eq. (EOI), noiseless, constant Delta
    Delta = np.array(SIM_DELTA[:q], dtype=float)
    e1_inf = np.array(ch["e1_coeff"].xreplace(ctx.vals).evalf(), dtype=float) @ Delta
    sim = simulate_error_system(nd, Delta)
    Gn = np.array(ch["G"].xreplace(ctx.vals).evalf(), dtype=float)
    Gpn = np.linalg.pinv(Gn)
    return AttackEstEvidence(
        q=q, order=tuple(nd.order), witness=tuple(t.witness),
        member=next(m for m in ctx.chosen.members["selection"] if tuple(m.witness) == tuple(t.witness)),
        det=sp.factor(A11.det()), eig=dict(sorted((str(k), v) for k, v in A11.eigenvals().items())), chain=ch,
        printed_estimate=(Gp * ch["nu_coeff"]).applyfunc(sp.cancel),  # Delta_hat = G^+ nu_fil -> this * Delta
        bound_printed=pb, bound_derived=db, Wy=Wy, bias=(Gp * Wy).applyfunc(sp.cancel),
        free_err=float(np.max(np.abs(nd.A21 @ expm(nd.A11 * FREE_T) - Wy_num))), Delta=Delta,
        reach=np.abs(nd.A21) @ np.abs(e1_inf) + np.abs(nd.F2) @ np.abs(Delta), rho=nd.rho, sim=sim, Gn=Gn,
        est_derived=-Gpn @ sim["nu_fil"],  # erratum thm:attack_est/sign: Delta_hat = -G^+ nu_fil
        est_printed=Gpn @ sim["nu_fil"], e1_inf=e1_inf, survey=survey(ctx),
        bounds={"Delta_bar": nd.Delta_bar, "eta_bar": nd.eta_bar}, tc=ctx.tc)


def verdict(ev: AttackEstEvidence) -> str:
    """'holds-with-conditions' if the printed estimate tends to Delta (exactly and simulated), else 'fails'."""
    printed_holds = ev.printed_estimate == sp.eye(ev.q) and ev.err_printed <= SIM_ATOL
    return "holds-with-conditions" if printed_holds else "fails"


def preconditions(ev: AttackEstEvidence) -> list[dict]:
    """The hypotheses of the theorem, and the ones it needs without stating them."""
    ch, w, b, tc = ev.chain, ev.member, ev.bounds, ev.tc
    sim_ok = bool(np.all(ev.rho > ev.reach))
    return [
        precondition("ass_bound", "ass:bound", bool(all(np.all(np.isfinite(x)) and np.all(x >= 0) for x in b.values())),
                     f"finite non-negative Delta_bar = {num(b['Delta_bar'])}, eta_bar = {num(b['eta_bar'])}"),
        precondition("ass_polesE", "ass:polesE (chosen design, selection witness)", w.polesE.verdict,
                     f"x1 = {list(ev.witness)}; poles {[str(p) for p in w.polesE.poles]}"),
        precondition("ass_noH", "ass:noH (Delta_y1 = 0)", None,
                     "a restriction on the attack; the simulation takes Delta_y1 = 0"),
        precondition("ass_polesF", "ass:polesF (chosen design)", w.polesF.verdict,
                     f"poles {[str(p) for p in w.polesF.poles]}; L_F = {fmt(ch['L_F'])}"),
        precondition("ass_rank", "ass:rank (chosen design)", w.rank.verdict,
                     f"G = {fmt(ch['G'])}; rank {w.rank.rank} (1 + h = {ev.q})"),
        precondition("A11_invertible", "A11 invertible (the proof writes A11^+ for the final value)", ev.det != 0,
                     f"det(A11) = {ev.det}; A21 A11^+ F1 - F2 nevertheless equals the final-value G: "
                     f"{ch['G_equals_printed']}"),
        precondition("rho_condition", "rho as in prop:err_bounds (with |F2| Delta_bar), Table 1",
                     tc.rho_condition["holds"],
                     f"margins {tc.rho_condition['margin']} (y order {list(ev.order)}); the simulation uses a "
                     f"smaller constant attack: |A21||e1(oo)| + |F2||Delta| = {num(ev.reach)} < rho = "
                     f"{num(ev.rho)}: {sim_ok}"),
        precondition("e1_initial_in_ker_W_y",
                     "e1(0) in ker W_y (not stated; needed because A21 sees the integrators of A11)", None,
                     f"W_y = lim A21 e^(A11 t) = {fmt(ev.Wy)}; otherwise Delta_hat keeps the bias "
                     f"G^+ W_y e1(0), G^+ W_y = {fmt(ev.bias)}"),
        precondition("constant_inputs", "Delta and eta constant (final value theorem)", None,
                     "the statement says nothing about it; the simulation uses constant Delta, eta = 0"),
    ]


def summary(ev: AttackEstEvidence) -> str:
    """The sign slip, its correction, and the conditions, in words."""
    sv = ev.survey
    return (f"As printed the estimate has the wrong sign: G^+ nu_fil tends to -Delta (exact on the chosen design; "
            f"simulation with constant Delta = {num(ev.Delta)}: |G^+ nu_fil + Delta| = {num(ev.err_printed_minus, 2)}, "
            f"|G^+ nu_fil - Delta| = {num(ev.err_printed, 3)}). Two sign slips (lem:attack_est's -F2 Delta and the "
            f"proof's e1 -> -A11^+ F1 Delta; the final value is +A11^+ F1 Delta) leave G = A21 A11^+ F1 - F2 "
            f"right but flip nu_fil -> -G Delta; the correct estimate -G^+ nu_fil recovers Delta "
            f"(error {num(ev.err_derived, 2)} <= {SIM_ATOL}). A11 is singular (det {ev.det}) yet the A11^+ form "
            f"equals the final-value G on all {sv['members_with_observer']} observer members, and the eta bound "
            f"equals the derived one on all {sv['members_with_rank']} members with ass:rank. Needs e1(0) in ker W_y "
            f"(A21 sees the integrators p_(i-1) - p and v of A11, a constant initial error biases Delta_hat) and, "
            f"with Table 1, the rho condition with |F2| Delta_bar fails on the z channels.")


def errata(ev: AttackEstEvidence) -> list[dict]:
    """The sign of the estimate, the sign of e1's final value, and the free response."""
    ch, sv, out = ev.chain, ev.survey, []
    if ev.printed_is_minus_identity:
        out.append(erratum(
            "thm:attack_est/sign", "thm:attack_est (Theorem 2), statement and proof",
            "lim nu_fil in (A21 A11^+ F1 - F2) Delta + ...; lim (A21 A11^+ F1 - F2)^+ nu_fil - Delta in "
            "(A21 A11^+ F1 - F2)^+ (A21 A11^+ |E1| + |E2|) [-eta_bar, eta_bar]",
            "with G = A21 A11^+ F1 - F2: lim nu_fil = -G Delta + (E2 + A21 L_E) eta, so Delta_hat = -G^+ nu_fil "
            "and lim (-G^+ nu_fil) - Delta = -G^+ (E2 + A21 L_E) eta in |G^+ (E2 + A21 L_E)| [-eta_bar, eta_bar]",
            f"exact on the chosen design: G^+ nu_fil(oo) = {fmt(ev.printed_estimate)} Delta; Euler simulation of "
            f"eq. (SMO_err_dyn) + (EOI), Delta = {num(ev.Delta)}: G^+ nu_fil(8 s) = {num(ev.est_printed, 5)}, "
            f"-G^+ nu_fil(8 s) = {num(ev.est_derived, 5)}"))
    if ev.e1_flipped:
        out.append(erratum(
            "thm:attack_est/e1_final", "proof of thm:attack_est (Theorem 2), final value of e1",
            "lim e1 in -A11^+ (|E1| [-eta_bar, eta_bar] + F1 Delta)",
            "de1/dt = A11 e1 - E1 eta - F1 Delta gives lim e1 = -L_F Delta - L_E eta, L_B = lim_{s->0} "
            "(sI - A11)^{-1} B; here -L_F = +A11^+ F1 (sign opposite to the printed one)",
            f"chosen design: derived coefficient of Delta {fmt(ch['e1_coeff'])}, printed "
            f"{fmt(ch['e1_coeff_printed'])}; opposite and non-zero on {sv['e1_sign_opposite_to_printed']} of "
            f"{sv['members_with_observer']} observer members; simulated e1(8 s) = {num(ev.sim['e1'], 5)}"))
    if ev.Wy != sp.zeros(*ev.Wy.shape):
        out.append(erratum(
            "thm:attack_est/e1_initial", "proof of thm:attack_est (Theorem 2), final value theorem",
            "if and only if ass:polesE and ass:polesF hold, the final value theorem applies to e1 "
            "(no condition on e1(0))",
            "A11 is singular; the free response A21 e^{A11 t} e1(0) -> W_y e1(0) != 0 stays in nu_fil, so "
            "lim Delta_hat = Delta + G^+ W_y e1(0) + (eta term): needs e1(0) in ker W_y",
            f"W_y = lim_{{s->0}} s A21 (sI - A11)^{{-1}} = {fmt(ev.Wy)}, G^+ W_y = {fmt(ev.bias)}; numerically "
            f"max |A21 expm(A11 {FREE_T:g} s) - W_y| = {num(ev.free_err, 3)}"))
    return out


def headline(ev: AttackEstEvidence) -> str:
    """The verdict in one line (the verdict table of claims.md)."""
    if verdict(ev) == "fails":
        return (f"As printed G^+ nu_fil tends to -Delta (simulated error {show(ev.err_printed)}); the corrected "
                f"estimate -G^+ nu_fil recovers Delta (error {show(ev.err_derived)}).")
    return "G^+ nu_fil tends to Delta under the conditions listed."


def corrected(ev: AttackEstEvidence) -> dict:
    """The estimate -G^+ nu_fil, checked in simulation against SIM_ATOL."""
    return {"holds": bool(ev.err_derived <= SIM_ATOL),
            "form": f"Delta_hat = -G^+ nu_fil (simulated error {show(ev.err_derived)} <= {show(SIM_ATOL)}); needs "
                    "e1(0) in ker W_y"}


def check(ctx: Context):
    """The claim record of `thm:attack_est` and its errata: :func:`derive`, then everything else from the evidence."""
    return record(ctx, sys.modules[__name__])
