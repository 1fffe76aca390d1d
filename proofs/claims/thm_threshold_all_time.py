"""All-time thresholds: does `thm:threshold`, with the bounds of `prop:err_bounds`, hold for all time?

Symbols: A11, A21, E1, E2, F1, F2 of eq. (SMO_system); e1 = x1_hat - x1; G the EOI final value per unit constant
attack (platoon_smo.proofs.trust.eoi_final_value_G); T_K = [[I, -K], [0, I]] T_0.

The paper states the threshold without a horizon, and the observer is started from a measurement in practice.
Checked for the chosen design: (1) the root cause the issue names (A11 has the eigenvalue 0 three times, A21
sees two of those modes), exactly, also symbolically; (2) per channel, whether a finite all-time bound on
|A21 e1| exists (platoon_smo.proofs.trust.infinite_horizon) and whether an initial error decays on it, for the
paper's T and for the stabilised T of option (b) (platoon_smo.proofs.stabilised); (3) which attack directions
are quantified only relative to a trusted start, and the T-free limits: the IC-equivalent constant attacks
(in ker G for every T that forgets initial errors) and the ramp-equivalent noise (quantifying a constant gap
attack forces an unbounded EOI under admissible noise or an initial error, for every T).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import sympy as sp

from platoon_smo.common.numbers import show
from platoon_smo.designer.assumptions import observed_poles

from ..evidence import Evidence
from ..trust import (
    _j,
    all_time_constants,
    attack_trust,
    blocks_at,
    channel_names,
    channel_status,
    eoi_final_value_G,
    ic_equivalent_attacks,
    infinite_horizon,
    printed_poles_without_trust,
    ramp_equivalent_noise,
    trust_modes,
)
from ._base import Context, erratum, fmt, precondition, record

__all__ = ["LABEL", "STATEMENT", "ERRATA", "APPLIED_IN", "check", "stabilised", "ramp_conflict", "issue_T_L", "ISSUE_POLES"]

#: the poles the issue placed the A21-observable modes of A11 + L A21 at
ISSUE_POLES = (-1.0, -1.5, -2.0, -2.5)

LABEL = "thm:threshold-all-time"


STATEMENT = ("The threshold of thm:threshold, built from the bounds of prop:err_bounds, bounds the healthy EOI for "
             "all time on every channel (the paper states no horizon), also when the observer is not started at "
             "the true state.")
ERRATA = ("ass:polesE/observable",)
#: the code that applies the result: option (b)'s T and its all-time constants, the bundle that deploys them
APPLIED_IN = (("proofs/stabilised.py", "stabilised_design"), ("proofs/trust.py", "all_time_constants"),
              ("codegen/commands.py", "deploy_record"), ("codegen/observer.py", "estimate_gain"))


def stabilised(ctx: Context, keep_undriven: bool = False):
    """platoon_smo.proofs.stabilised.stabilised_design of the chosen design, computed once per ctx."""
    return ctx.stabilised_keep_undriven if keep_undriven else ctx.stabilised


def ramp_conflict(t, vals, ramp: dict) -> list[dict]:
    """For each ramp-equivalent noise (c, r): G r of this T and whether the initial change delta0 decays in the EOI.

    Constant noise c on y1 gives the output of the initial change delta0 plus the ramp attack r t (T-free).  The
    EOI is a function of the output only, so nu_fil(noise c) = nu_fil(initial change delta0) - nu_fil(ramp r t);
    the ramp part grows like G r t.  If G r != 0 then either the initial-change part grows too (an untrusted
    start makes the EOI unbounded) or the noise alone does (no all-time bound even from a trusted start).
    The initial change decays in the EOI iff A21 (sI - A11)^-1 e1(0) has all its poles in C^- (exact).
    """
    b = blocks_at(t, vals)
    G = eoi_final_value_G(b["A11"], b["A21"], b["F1"], b["F2"])
    n1 = b["A11"].rows
    out = []
    for w in ramp["witnesses"]:
        r = sp.Matrix([sp.Rational(x) for x in w["r"]])
        d0 = sp.Matrix([sp.Rational(x) for x in w["delta0"]])
        e10 = (b["T"] * d0)[:n1, :]  # the x1 part of the initial change in this T
        decays = observed_poles(b["A11"], e10, b["A21"]).verdict is True if any(x != 0 for x in e10) else True
        Gr = None if G is None else (G * r).applyfunc(sp.cancel)
        out.append({"c": w["c"], "r": w["r"], "G_r": None if Gr is None else [str(x) for x in Gr],
                    "ramp_reaches_EOI": None if Gr is None else any(x != 0 for x in Gr),
                    "x1_part_of_initial_change": [str(x) for x in e10],
                    "initial_change_decays_in_EOI": decays,
                    "consequence": (None if Gr is None or not any(x != 0 for x in Gr) else
                                    "constant admissible noise drives the EOI without bound even from a trusted start"
                                    if decays else "an untrusted initial state drives the EOI without bound")})
    return out


def issue_T_L(ctx: Context) -> dict:
    """The issue's T_L = [I L; 0 I] T_0 re-created: the observable modes of A11 - K A21 placed at ISSUE_POLES.

    K_bar by pole placement on the observable quotient (scipy.signal.place_poles), rounded to rationals,
    K = R^+ K_bar; then the exact rank of the EOI final value G and of the printed A21 A11^+ F1 - F2.
    """
    import numpy as np
    from scipy.signal import place_poles

    from platoon_smo.designer.transform import general_T

    from ..rank import G_matrix, exact_rank
    from ..stabilised import _rat, quotient

    t = ctx.nd.transformed
    b = blocks_at(t, ctx.vals)
    q = quotient(b)
    f = lambda M: np.array(M.evalf(), dtype=float)  # noqa: E731
    Kb = place_poles(f(q["A_bar"]).T, f(q["C_bar"]).T, list(ISSUE_POLES)).gain_matrix.T
    K = (q["Rp"] * sp.Matrix(Kb.shape[0], Kb.shape[1], lambda i, j: _rat(Kb[i, j]))).applyfunc(sp.cancel)
    A11, F1 = b["A11"] - K * b["A21"], b["F1"] - K * b["F2"]
    G = eoi_final_value_G(A11, b["A21"], F1, b["F2"])
    obs = trust_modes(general_T(t, K), ctx.vals)
    return {"poles_asked": list(ISSUE_POLES), "observed_poles": [str(sp.N(x, 6)) for x in obs.observed],
            "rank_G_final_value": None if G is None else exact_rank(G),
            "rank_printed_pinv_form": exact_rank(G_matrix(A11, b["A21"], F1, b["F2"])),
            "trust_free": obs.trust_free}


def _design_facts(ctx: Context, nd, label: str, sd=None) -> dict:
    t = nd.transformed
    vals = ctx.vals
    if sd is not None:  # a StabilisedDesign carries them already
        modes, att, ih, tc, st = sd.modes, sd.attacks, sd.horizon, sd.constants, sd.status
    else:
        modes = trust_modes(t, vals)
        att = attack_trust(t, vals, modes)
        ih = infinite_horizon(nd)
        tc = all_time_constants(nd, ih)
        st = channel_status(ih, tc)
    ratio = [_j(bar / under) if under > 0 else "inf" for bar, under in zip(tc.e2dot_bar, tc.e2dot_under)]
    return {"T": label, "trust_modes": modes.to_json(), "attacks": att.to_json(),
            "channels": channel_names(t), "status": st,
            "all_time_bound_A21_e1": [_j(b.bound) for b in ih.A21e1],
            "bound_poles": {c: [str(p) for p in b.poles] for c, b in zip(ih.channels, ih.A21e1)},
            "initial_error_decays": dict(zip(ih.channels, ih.ic_decays)),
            "constants": {"w": [_j(x) for x in tc.w], "e2dot_bar": [_j(x) for x in tc.e2dot_bar],
                          "e2dot_under": [_j(x) for x in tc.e2dot_under], "ratio": ratio,
                          "t_bar_max": [_j(x) for x in tc.t_bar_max], "rho": [_j(x) for x in tc.rho],
                          "rho_condition_healthy": tc.rho_condition_healthy},
            "_objects": (modes, att, ih, tc, st)}


def _compute(ctx: Context):
    """Everything the claim is made of (one pass: the stabilised designs and bounds are shared)."""
    nd = ctx.nd
    t = nd.transformed
    vals = ctx.vals
    A11 = sp.Matrix(t.A11).xreplace(vals)
    eig = {str(k): v for k, v in A11.eigenvals().items()}
    eig_sym = {str(k): v for k, v in sp.Matrix(t.A11).eigenvals().items()}
    paper = _design_facts(ctx, nd, f"paper: selection x1 = {list(t.witness)}")
    modes_p, att_p, ih_p, tc_p, st_p = paper.pop("_objects")
    modes_sym = trust_modes(t)
    sd = stabilised(ctx)
    sd3 = stabilised(ctx, keep_undriven=True)
    stab = _design_facts(ctx, sd.nd, "option (b): " + sd.nd.T_source, sd)
    modes_b, att_b, ih_b, tc_b, st_b = stab.pop("_objects")
    keep = _design_facts(ctx, sd3.nd, "option (b'), undriven modes kept: " + sd3.nd.T_source, sd3)
    keep.pop("_objects")
    ic = ic_equivalent_attacks(t, vals)
    ramp = ramp_equivalent_noise(t, vals)
    conflict_p = ramp_conflict(t, vals, ramp)
    conflict_b = ramp_conflict(sd.nd.transformed, vals, ramp)
    printed = printed_poles_without_trust(t, vals)
    horizon_p = ctx.horizon_ok  # max_valid_horizon(nd), once per Context
    chans = channel_names(t)
    bad_p = [c for c in chans if st_p[c] != "all time"]
    bad_b = [c for c in chans if st_b[c] != "all time"]
    tr_dirs = [k for k, v in att_p.axes.items() if v["trust_relative"]]
    ic_dirs = [k for k, v in ic.axes.items() if v]
    q_b = [k for k, v in att_b.axes.items() if v["quantifiable"]]
    q_3 = [k for k, v in sd3.attacks.axes.items() if v["quantifiable"]]
    lost = [k for k, v in att_b.axes.items() if not v["visible"]]
    rank_bound = 1 + nd.h - ic.basis.cols
    keep_trusted = [c for c in chans if keep["status"][c] != "all time"]
    issue_TL = issue_T_L(ctx)
    root = _root_cause(eig, eig_sym, modes_p, modes_sym)
    refute = _rank_3_refuted(rank_bound, att_b)
    pre = _preconditions(ctx, t, sd, ih_p, ih_b)
    evidence = {
        "root_cause": root,
        "paper_T": paper, "paper_T_finite_horizon_s": _j(horizon_p),
        "option_b": stab, "option_b_keep_undriven": keep,
        "option_b_design": {"K": fmt(sd.K), "K_columns": chans, "T": fmt(sd.T), "alpha": sd.alpha,
                            "verification": sd.verification},
        "ic_equivalent_attacks_T_free": ic.to_json(),
        "rank_G_without_trust_at_most": rank_bound,
        "ramp_equivalent_noise_T_free": {k: v for k, v in ramp.items() if k != "basis_r_c"},
        "ramp_conflict_paper_T": conflict_p, "ramp_conflict_option_b": conflict_b,
        "printed_polesE_polesF_without_trust": printed,
        "issue_rank_3_refuted": {**refute, "issue_T_L_reproduced": issue_TL},
        "proofs": _proofs(ic, ic_dirs, rank_bound, conflict_p, printed),
    }
    summary = (
        f"Root cause confirmed exactly: A11 of the paper's T has eigenvalues {eig}; A21 sees two of the three zeros, "
        f"the modes {modes_p.names['left']} (symbolically {modes_sym.names['left']}), which never forget an initial "
        f"error; the gap mode also integrates the rel_speed noise. Paper's T, all time: "
        + ", ".join(f"{c}: {st_p[c]}" for c in chans)
        + f" (the finite-horizon bounds hold only < {_j(horizon_p)} s); {tr_dirs} are quantified only relative to a "
        f"trusted start. Option (b), stabilised T_K T_0 (alpha = {sd.alpha}, K verified exactly): "
        + ", ".join(f"{c}: {st_b[c]}" for c in chans)
        + f"; rank G = {att_b.rank} (quantifiable {q_b}; {lost} visible only transiently). No T does better "
        f"without trust: rank G <= {rank_bound} (constant {ic_dirs} attacks equal an initial change), and "
        "quantifying constant gap attacks forces an unbounded EOI under admissible noise or an initial error. "
        f"Keeping the undriven trust-dependent mode gives rank {sd3.attacks.rank} ({q_3}) with {keep_trusted} all "
        f"time only from a trusted start. The rank 3 once reported for a pole-placed T_L is refuted: exactly "
        f"{issue_TL['rank_G_final_value']} (the 3 is the printed A11^+ form, {issue_TL['rank_printed_pinv_form']}).")
    errata = [_polesE_erratum(ctx, printed, stab, sd)]
    return AllTimeEvidence(facts=evidence, pre=tuple(pre), paper_not_all_time=tuple(bad_p),
                           option_b_not_all_time=tuple(bad_b), summary_text=summary, errata_list=tuple(errata),
                           number=f"{ctx.number('thm:threshold')} with {ctx.number('prop:err_bounds')}, for all time")


def _root_cause(eig: dict, eig_sym: dict, modes_p, modes_sym) -> dict:
    """The root cause of the finite horizon: A11's zero eigenvalues and which of them A21 sees (paper's T)."""
    return {
        "A11_eigenvalues_at_params": eig, "A11_eigenvalues_symbolic": eig_sym,
        "observed_eigenvalues": [str(x) for x in modes_p.observed],
        "trust_dependent_eigenvalues": [str(x) for x in modes_p.trust_dependent],
        "trust_dependent_modes": modes_p.names["left"], "trust_dependent_modes_symbolic": modes_sym.names["left"],
        "unobservable_directions": modes_p.to_json()["unobservable_basis"],
        "driven_by_healthy_noise": [m for m in modes_p.names["left"] if m not in modes_p.names["undriven"]],
        "undriven": modes_p.names["undriven"],
        "issue_claim": "A11 has eigenvalues 0, 0, 0 and A21 sees two of them (the gap p_{i-1} - p_i and v_i)",
        "issue_claim_confirmed": (eig.get("0") == 3 and len(modes_p.trust_dependent) == 2
                                  and modes_p.names["left"][0] in ("-p + p_prev", "p_prev - p")),
        "precisely": "the second observed zero mode is v + tau_i a (v once the a transient has decayed); the third "
                     "zero eigenvalue (the common shift p_prev + p) is unobservable and never reaches the EOI"}


def _rank_3_refuted(rank_bound: int, att_b) -> dict:
    """Why the rank 3 once reported for a pole-placed T_L is not the rank of G."""
    return {"issue": "rank G drops from 4 to 3 for a T_L that stabilises",
            "exact_rank_G_every_trust_free_T_at_most": rank_bound, "exact_rank_G_option_b": att_b.rank,
            "why_3": "codegen.observer.estimate_gain fell back to the printed A21 A11^+ F1 - F2 when ass:polesF "
                     "fails (the unobservable zero of A11 - K A21 is excited by -K F2); that form is not the EOI's "
                     "final value (erratum ass:rank/basis); with the observed final value it is 2"}


def _preconditions(ctx: Context, t, sd, ih_p, ih_b) -> list:
    """The preconditions: ass:polesE of the paper's T, option (b)'s K and the Lyapunov certificates, all exact."""
    wit = next(m for m in ctx.chosen.members["selection"] if tuple(m.witness) == tuple(t.witness))
    return [
        precondition("polesE_paper_T", "ass:polesE (paper's T, selection witness)", wit.polesE.verdict,
                     f"x1 = {list(t.witness)}; poles of (A11, E1) = {[str(p) for p in wit.polesE.poles]}"),
        precondition("K_verified", "option (b) K verified exactly", bool(sd.verification["ok"]),
                     f"decay {sd.verification['stabilised_part_decay']}; observed ass:polesE "
                     f"{sd.verification['ass:polesE_observed']}"),
        precondition("certificates_verified", "Lyapunov certificates of the all-time bounds verified exactly "
                     "(Sylvester)", all(b.certificate is None or b.certificate.verify() for b in ih_p.A21e1 + ih_b.A21e1),
                     "platoon_smo.proofs.trust.l1_bound"),
    ]


def _proofs(ic, ic_dirs: list, rank_bound: int, conflict_p, printed: dict) -> dict:
    """The three arguments that no trust-free T does better (rank G, the gap's ramp, the printed ass:polesE)."""
    return {
        "no_trust_free_T_quantifies": (
            f"{ic_dirs}: a constant attack d in the span {ic.to_json()['basis']} gives, for all t, the output of "
            f"the initial change x0 {ic.to_json()['witnesses_x0']} (C_e x0 = 0, F_e d - A_e x0 unobservable). The "
            "EOI is a function of the output, so for a T with no trust-dependent mode (every initial error "
            "decays in the EOI) the EOI of d tends to the healthy one: G d = 0. Hence rank G <= "
            f"1 + h - {ic.basis.cols} = {rank_bound} for every such T, and {ic_dirs} are never quantifiable "
            "without a trusted initial condition."),
        "no_trust_free_T_quantifies_gap": (
            "constant noise c on y1 = rel_speed gives the output of the initial change delta0 (v_prev + c) plus "
            "the ramp attack c t on the gap sensor (T-free, exact: ramp_equivalent_noise). For any T with "
            "G e_gap != 0 (gap attacks quantifiable) the ramp part of the EOI grows like G e_gap c t; so either "
            "the initial change delta0 does not decay in the EOI (an untrusted start drives it without bound) "
            "or the admissible constant noise c = zeta1_bar drives the EOI without bound from a trusted start. "
            "Either way the channels of G e_gap have no all-time threshold without a trusted start. For the "
            f"paper's T: {conflict_p}."),
        "printed_polesE_fails_for_every_trust_free_T": (
            "for a T without trust-dependent modes the only non-Hurwitz eigenvalue of A11 - K A21 is the simple "
            "unobservable 0 (right eigenvector w = common shift); its left eigenvector l (l w != 0) must satisfy "
            "l A11 = kappa A21 and l E1 = kappa E2 (resp. F): every solution has l w = 0 "
            f"({printed['ass:polesE']['l_w'] if printed.get('applies') else 'n/a'}), so the printed ass:polesE and "
            "ass:polesF fail for every such T, although the modes A21 sees are all stable")}


def _polesE_erratum(ctx: Context, printed: dict, stab: dict, sd):
    """Erratum ass:polesE/observable: the part of (A11, E1) and (A11, F1) that A21 sees is what the bounds need."""
    return erratum(
        "ass:polesE/observable", f"ass:polesE ({ctx.number('ass:polesE')}) and ass:polesF ({ctx.number('ass:polesF')}) "
                                 "as hypotheses of prop:err_bounds, thm:threshold and thm:attack_est",
        "all poles of the pair (A11, E1) (resp. (A11, F1)) in C^-",
        "what the bounds and the estimate use is the part A21 sees: the poles of A21 (sI - A11)^-1 E1 (resp. F1) in "
        "C^- (the EOI is -A21 e1 + ...); a mode A21 does not see never enters de2/dt. The toolkit accepts an "
        "explicit T on this condition and forms G as the EOI final value -A21 (sI - A11)^-1 F1 - F2 at s = 0",
        f"chosen design: every T without trust-dependent modes violates the printed ass:polesE and ass:polesF "
        f"(the unobservable common-shift zero is excited; the left-eigenvector equations force l w = 0: "
        f"{printed.get('ass:polesE', {}).get('l_w')}), yet option (b)'s T has finite all-time bounds "
        f"{stab['all_time_bound_A21_e1']} on every channel and observed poles "
        f"{sd.verification['ass:polesE_observed_poles']}")


@dataclass(frozen=True, repr=False)
class AllTimeEvidence(Evidence):
    """What the all-time verdict and text are computed from (chosen design, Table 1; paper's T and option (b))."""

    DATA_MAPS = ("root_cause.A11_eigenvalues_at_params", "root_cause.A11_eigenvalues_symbolic",
                 "paper_T.bound_poles", "option_b.bound_poles", "option_b_keep_undriven.bound_poles",
                 "paper_T.initial_error_decays", "option_b.initial_error_decays",
                 "option_b_keep_undriven.initial_error_decays", "paper_T.status", "option_b.status",
                 "option_b_keep_undriven.status")

    facts: dict  #: the evidence object of claims.json
    pre: tuple  #: the preconditions (ass:polesE of the witness, K verified, certificates verified)
    paper_not_all_time: tuple  #: channels without an all-time threshold for the paper's T
    option_b_not_all_time: tuple  #: the same for option (b)
    summary_text: str  #: the one-paragraph summary
    errata_list: tuple  #: erratum ass:polesE/observable with its evidence
    number: str  #: compiled numbers this finding combines

    def to_json(self) -> dict:
        return self.facts


def derive(ctx: Context) -> AllTimeEvidence:
    """The facts (see the module docstring)."""
    return _compute(ctx)


def verdict(ev: AllTimeEvidence) -> str:
    """holds: every channel all time for the paper's T; coordinate-dependent: only for option (b); else fails."""
    if not ev.paper_not_all_time:
        return "holds"
    return "coordinate-dependent" if not ev.option_b_not_all_time else "fails"


def preconditions(ev: AllTimeEvidence) -> list[dict]:
    return list(ev.pre)


def summary(ev: AllTimeEvidence) -> str:
    return ev.summary_text


def errata(ev: AllTimeEvidence) -> list[dict]:
    return list(ev.errata_list)


def headline(ev: AllTimeEvidence) -> str:
    """The verdict in one line (the verdict table of claims.md)."""
    p = ", ".join(ev.paper_not_all_time) or "no channel"
    rank_b = ev.facts.get("option_b", {}).get("attacks", {}).get("rank_G")
    b = ("every channel has one" if not ev.option_b_not_all_time else
         f"{', '.join(ev.option_b_not_all_time)} still lack one")
    return (f"Paper's T: no all-time threshold on {p}; with the stabilised T_K T_0 (option (b)) {b}, "
            f"at the price of rank G = {show(rank_b)}.")


def corrected(ev: AllTimeEvidence) -> dict:
    """Option (b), the stabilised T_K T_0."""
    return {"holds": not ev.option_b_not_all_time,
            "form": "the stabilised T = T_K T_0 (option (b)): all-time thresholds on every channel"}


def check(ctx: Context):
    """The claim record and errata (platoon_smo.proofs.claims._base.record), numbered as the finding it is."""
    out, errs = record(ctx, sys.modules[__name__])
    out["number"] = derive_number(ctx)
    return out, errs


def derive_number(ctx: Context) -> str:
    """'Theorem 1 with Lemma 1, for all time': this finding has no number of its own in the paper."""
    return f"{ctx.number('thm:threshold')} with {ctx.number('prop:err_bounds')}, for all time"
