"""`prop:err_bounds` (Lemma 1): the healthy bounds on e1, e2 and de2/dt, and the condition on rho."""

from __future__ import annotations

import numpy as np
import sympy as sp

from platoon_smo.designer.assumptions import pair_poles

from ..bounds import e1_bound, max_valid_horizon, threshold_constants
from ..derive import reachability_rate
from ._base import Context, claim, erratum, fmt, num

__all__ = ["LABEL", "check", "counterexample_non_metzler", "counterexample_e2dot"]

LABEL = "prop:err_bounds"


def counterexample_non_metzler() -> dict:
    """de/dt = A e + w, A = [[-1, -1], [0, -1]], w = [0, -1] (|w| <= w_bar = [0, 1]), e(0) = 0.

    The printed upper bound -A^{-1}(I - e^{A t}) w_bar = int_0^t e^{A s} ds w_bar has first entry
    -(1 - (1 + t) e^{-t}) < 0, but e_1(t) = 1 - (1 + t) e^{-t} > 0: the printed form is not a bound.
    """
    t, u = sp.symbols("t u", positive=True)
    A = sp.Matrix([[-1, -1], [0, -1]])
    eAt = sp.exp(-u) * sp.Matrix([[1, -u], [0, 1]])
    if sp.simplify(sp.diff(eAt, u) - A * eAt) != sp.zeros(2, 2):  # pragma: no cover - identity check
        raise AssertionError("e^{A u} wrong")
    w, wbar = sp.Matrix([0, -1]), sp.Matrix([0, 1])
    e = (eAt * w).applyfunc(lambda x: sp.integrate(x, (u, 0, t)))
    printed = (-A.inv() * (sp.eye(2) - eAt.subs(u, t)) * wbar).applyfunc(sp.simplify)
    return {"A": fmt(A), "e1(t)": str(sp.simplify(e[0])), "printed_upper(t)": str(sp.simplify(printed[0])),
            "violated_at_t=1": bool(sp.N(e[0].subs(t, 1)) > sp.N(printed[0].subs(t, 1)))}


def counterexample_e2dot(ctx: Context) -> dict:
    """Chosen design, Table 1, t = 0, e1(0) = +-2 on a_{i-1}, sliding (e2 = zeta_1 on rel_speed).

    The rel_speed row of eq. (SMO_err_dyn): de2/dt = (e_aprev - e_a) - e2 + zeta_1 + nu (A22 row 0 = 0,
    A22^s = -1, A22^{-s} = +1, E2, F2 rows 0 = 0), so |de2/dt| = |2 -/+ rho|.
    """
    nd = ctx.nd
    rho = float(nd.rho[0])
    zb = float(nd.zeta1_bar[0])
    a21 = nd.A21[0]
    out = {}
    for sign in (+1, -1):
        e1 = np.zeros(nd.A11.shape[0])
        e1[1] = 2.0 * sign  # a_prev is x1[1] of the witness [p_prev, a_prev, p, v, a]
        # printed bounds at t = 0: e1_bar = e1_under = e1(0)
        A22ms = nd.A22 - nd.A22s
        noise = (abs(A22ms[0, 0]) + abs(nd.A22s[0, 0])) * zb + float(np.abs(nd.E2[0]) @ nd.eta_bar)
        printed_lower = float(np.abs(a21) @ e1) - noise + rho
        printed_upper = float(np.abs(a21) @ e1) + noise + rho
        # realisable while sliding: e2 = zeta (e_y = 0), any zeta in [-zb, zb]; nu = -rho sgn(e_y) = -+rho
        vals = []
        for nu in (rho, -rho):
            for zeta in (-zb, 0.0, zb):
                de2 = float(a21 @ e1) + nd.A22s[0, 0] * zeta + A22ms[0, 0] * zeta + nu
                vals.append(abs(de2))
        out["e1_aprev=%+d" % (2 * sign)] = {"printed_lower": num(printed_lower), "printed_upper": num(printed_upper),
                                           "realisable_min": num(min(vals)), "realisable_max": num(max(vals)),
                                           "lower_violated": bool(min(vals) < printed_lower),
                                           "upper_violated": bool(max(vals) > printed_upper)}
    return out


def check(ctx: Context):
    nd, tc = ctx.nd, ctx.tc
    t = nd.transformed
    A11 = sp.Matrix(t.A11)
    det = sp.factor(A11.det())
    eig = {str(k): v for k, v in A11.eigenvals().items()}
    # Does the healthy e1 grow without limit?  Exactly: the noise enters de1/dt through [A12 D, E1]; a pole
    # of that pair off the open left half-plane lets a constant admissible noise drive e1 to infinity, so
    # every bound grows.  The corrected bound's slope between 20 s and 40 s is recorded as illustration.
    drive = sp.Matrix.hstack(sp.Matrix(t.A12) * sp.Matrix(t.ext.D), sp.Matrix(t.E1))
    noise_poles = pair_poles(A11, drive)
    unbounded = noise_poles.verdict is False
    b20, b40 = e1_bound(nd, 20.0), e1_bound(nd, 40.0)
    slope = (b40 - b20) / 20.0
    grow = float(slope.max())
    wit = next(m for m in ctx.chosen.members["selection"] if tuple(m.witness) == tuple(t.witness))
    cx1 = counterexample_non_metzler()
    rr = reachability_rate(t)
    cx2 = counterexample_e2dot(ctx)
    horizon_ok = max_valid_horizon(nd)
    tc_ok = threshold_constants(nd, horizon=min(1.0, horizon_ok / 2))
    pre = [
        {"name": "ass:bound", "holds": bool(all(np.all(np.isfinite(b)) and np.all(b >= 0)
                                                for b in (nd.Delta_bar, nd.eta_bar, nd.zeta1_bar))),
         "detail": f"finite non-negative bounds Delta_bar = {num(nd.Delta_bar)}, eta_bar = {num(nd.eta_bar)}, "
                   f"zeta1_bar = {num(nd.zeta1_bar)}"},
        {"name": "ass:polesE (chosen design, selection witness)", "holds": wit.polesE.verdict,
         "detail": f"x1 = {list(t.witness)}; poles of (A11, E1) = {[str(p) for p in wit.polesE.poles]}"},
        {"name": "A11 invertible (the printed bound inverts it)", "holds": det != 0,
         "detail": f"det(A11) = {det}; eigenvalues {eig}"},
        {"name": "rho condition with |F2| Delta_bar (printed)", "holds": tc.rho_condition["holds"],
         "detail": f"margins per channel {tc.rho_condition['margin']} (y order {list(nd.order)})"},
        {"name": f"rho condition healthy over the horizon {tc.horizon} s", "holds": tc.rho_condition_healthy["holds"],
         "detail": f"margins {tc.rho_condition_healthy['margin']}; holds for horizons < {num(horizon_ok)} s"},
    ]
    evidence = {
        "A11_det": str(det), "A11_eigenvalues": eig,
        "e1_bound_growth": {"x1": [str(w) for w in t.witness],
                            "poles_of_(A11, [A12 D, E1])": [str(p) for p in noise_poles.poles],
                            "all_in_open_LHP": noise_poles.verdict,
                            "e1_tilde_20s": num(b20), "e1_tilde_40s": num(b40), "slope_per_s_20_40": num(slope),
                            "consequence": (f"a constant admissible noise drives e1 without limit; the bound grows "
                                            f"by up to {num(grow)} per s on {t.witness[int(np.argmax(slope))]}"
                                            if unbounded else "bounded")},
        "corrected_e1_bound": "|e1(t)| <= |e^{A11 t}| |e1(0)| + int_0^t |e^{A11 s}| ds (|A12 D| zeta1_bar + |E1| eta_bar)",
        "corrected_e2dot": "rho - w <= |de2/dt| <= rho + w, w = |A21| e1_tilde + |A22^s| e2_bar0 + |A22^{-s} D| zeta1_bar "
                           "+ |E2| eta_bar",
        "chosen_design_at_horizon": {"horizon_s": tc.horizon, "e1_tilde": num(tc.e1_tilde), "w": num(tc.w),
                                     "e2dot_bar": num(tc.e2dot_bar), "e2dot_under": num(tc.e2dot_under),
                                     "e2_bar0": num(tc.e2_bar0)},
        "chosen_design_valid_horizon_s": num(horizon_ok),
        "chosen_design_at_short_horizon": {"horizon_s": tc_ok.horizon, "e2dot_under": num(tc_ok.e2dot_under),
                                           "rho_condition_healthy": tc_ok.rho_condition_healthy},
        "counterexample_printed_e1_bound_non_metzler": cx1,
        "counterexample_printed_e2dot_bounds": cx2,
        "zeta_dot_term": {"derived_de_y": str(list(rr["de_y"])), "matches_expected_form": rr["agree"],
                          "contains_dzeta": rr["has_dzeta"],
                          "note": "the reachability condition also needs rho > ... + |D| zeta1_dot_bar, absent "
                                  "from the paper (like the paper, platoon_smo.proofs.bounds takes dzeta_1/dt = 0)"},
    }
    violated = {
        "A11 singular (the printed bound inverts A11)": det == 0,
        "e1 bound grows without limit (zero eigenvalue of A11 driven by noise)": unbounded,
        "printed e1 bound violated for a non-Metzler A11": bool(cx1["violated_at_t=1"]),
        "printed lower |de2/dt| bound violated": any(v["lower_violated"] for v in cx2.values()),
        "printed upper |de2/dt| bound violated": any(v["upper_violated"] for v in cx2.values()),
    }
    failures = [k for k, v in violated.items() if v]
    evidence["printed_statement_violations"] = violated
    if failures:
        verdict = "fails"
    elif not (tc.rho_condition_healthy["holds"] and all(p["holds"] is not False for p in pre[:2])):
        verdict = "holds-with-conditions"
    else:
        verdict = "holds"
    summary = (("As printed the bounds fail: " + "; ".join(failures) + ". " if failures else
                "The printed bounds hold at the chosen design. ")
               + "Corrected forms (platoon_smo.proofs.bounds) hold on a finite horizon; with Table 1 the "
               f"healthy rho condition holds only for horizons < {num(horizon_ok)} s"
               + ("" if tc.rho_condition["holds"] else
                  " and the printed one (with |F2| Delta_bar) fails on the channels with margins "
                  f"{[m for m in num(tc.rho_condition['margin']) if m < 0]}") + ".")
    errata = [
        erratum("prop:err_bounds/e1_bound", "prop:err_bounds (Lemma 1), e1 bounds",
                "e1_bar = e^{A11 t} e1(0) - A11^{-1}(I - e^{A11 t})(|A12| zeta1_bar + |E1| eta_bar), "
                "e1_under with +",
                "|e1(t)| <= |e^{A11 t}| |e1(0)| + int_0^t |e^{A11 s}| ds (|A12 D| zeta1_bar + |E1| eta_bar), "
                "on a finite horizon",
                f"A11 of the chosen design is singular (det = {det}, eigenvalues {eig}); for non-Metzler A11 "
                f"the printed form is not a bound: {cx1}"),
        erratum("prop:err_bounds/e2dot_lower", "prop:err_bounds (Lemma 1), lower bound on |de2/dt|",
                "|A21| e1_under - (|A22^{-s}| + |A22^s|) zeta1_bar - |E2| eta_bar + rho",
                "rho - |A21| e1_tilde - |A22^s| e2_bar0 - |A22^{-s} D| zeta1_bar - |E2| eta_bar",
                f"chosen design, e1(0) = +2 on a_(i-1): printed lower bound "
                f"{cx2['e1_aprev=+2']['printed_lower']} > realisable |de2/dt| = {cx2['e1_aprev=+2']['realisable_min']}"),
        erratum("prop:err_bounds/e2dot_upper", "prop:err_bounds (Lemma 1), upper bound on |de2/dt|",
                "|A21| e1_bar + ... (signed upper bound e1_bar)",
                "|A21| e1_tilde + ... with e1_tilde >= |e1|",
                f"chosen design, e1(0) = -2 on a_(i-1): printed upper bound "
                f"{cx2['e1_aprev=-2']['printed_upper']} < realisable {cx2['e1_aprev=-2']['realisable_max']}"),
        erratum("prop:err_bounds/dims", "prop:err_bounds (Lemma 1) and lem:attack_est, rho condition",
                "|A12| zeta1_bar, |A22| zeta1_bar (A12 is (n-p) x p, A22 p x p, zeta1_bar has p-h entries)",
                "|A12 D| zeta1_bar, |A22 D| zeta1_bar (zeta_1 enters through D)",
                "dimensions of eq. (SMO_system): y = x2 + c + D zeta_1 + H Delta_y1"),
        erratum("prop:err_bounds/zeta_dot", "prop:err_bounds (Lemma 1), rho condition",
                "rho > |A21| e1_tilde + |A22| zeta1_bar + |E2| eta_bar + |F2| Delta_bar",
                "rho > |A21| e1_tilde + |A22 D| zeta1_bar + |E2| eta_bar + |F2| Delta_bar + |D| zeta1_dot_bar",
                "de_y/dt = A21 e1 + A22^s e_y + A22 D zeta_1 - E2 eta - F2 Delta + nu - D dzeta_1/dt "
                "(derived from eq. (SMO_err_dyn) with e2 = e_y + D zeta_1)"),
    ]
    stmt = ("Under ass:bound and ass:polesE and a lower bound on rho, the healthy observer errors satisfy "
            "explicit bounds on e1 (through A11^-1), |e2| <= zeta1_bar, and upper/lower bounds on |de2/dt| "
            "while sliding, with sgn(de2/dt) = -sgn(e_y).")
    return claim(ctx, LABEL, verdict, stmt, summary, evidence, pre), errata
