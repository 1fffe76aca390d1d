"""Tests of lem:undetectable and thm:undetectable (platoon_smo.proofs.claims.lem_undetectable, .thm_undetectable) and of the
stealthy-class and Laplace machinery they use (platoon_smo.proofs.stealthy, platoon_smo.proofs.laplace)."""

from itertools import permutations

import pytest
import sympy as sp

from platoon_smo.designer.enumerate import DesignSpace, choose_design, evaluate_design
from platoon_smo.designer.extended import extend
from platoon_smo.designer.model import SYM, LinearModel, cacc2, cacc2_printed, filter_gain, parameter_values
from platoon_smo.designer.params import load_params
from platoon_smo.proofs import stealthy as S
from platoon_smo.proofs.claims import lem_undetectable as L
from platoon_smo.proofs.claims import thm_undetectable as U
from platoon_smo.proofs.claims._base import Context
from platoon_smo.proofs.laplace import inverse_laplace, t
from platoon_smo.proofs.numbering import paper_text
from platoon_smo.proofs.stealthy import s, stealthy_class, stealthy_classes

CHOSEN = ((2, 1, 3, 4), 3)
#: a handful of designs, one per h, plus the chosen one and two that fail ass:polesE in both families
SMALL = [((2, 1, 3, 4), 3), ((1, 2, 3, 4), 0), ((2, 1, 3, 4), 1), ((1, 2, 3, 4), 2), ((1, 4, 2, 3), 3),
         ((1, 2, 3, 4), 4), ((3, 1, 2, 4), 3)]


@pytest.fixture(scope="module")
def ctx():
    """A Context on Table 1 with a small design space (the full enumeration is not needed here) and a
    stand-in for ctx.general built from the selection / min_norm families only."""
    P = load_params()
    m = cacc2()
    vals = parameter_values(m, P)
    designs = [evaluate_design(m, o, h, vals) for o, h in SMALL]
    space = DesignSpace(m, designs, chosen=choose_design(designs))
    general = {(tuple(d.order), d.h): {a: any(d.family_verdict(f)[a] for f in ("selection", "min_norm"))
                                       for a in ("all", "ass:polesE")}
               for d in designs}
    return Context(P, m, paper_text(), design_space=space, general_family=general)


@pytest.fixture(scope="module")
def theorem(ctx):
    return U.check(ctx)


def _double_integrator() -> LinearModel:
    """Textbook 2-state plant: p' = v, v' = u - Delta u (F = -B), outputs y~ = [p, v]."""
    A = sp.Matrix([[0, 1], [0, 0]])
    B = sp.Matrix([0, 1])
    return LinearModel("dint", ("p", "v"), ("u",), ("p", "v"), A, B, B, -B, sp.eye(2), sp.zeros(2, 1))


# ---------------------------------------------------------------- machinery on textbook cases

def test_inverse_laplace_textbook_pairs():
    # standard table: 1/(s(s+1)) <-> 1 - e^-t; 1/(s+2)^2 <-> t e^-2t; 2/s^3 <-> t^2
    assert sp.simplify(inverse_laplace(1 / (s * (s + 1))) - (1 - sp.exp(-t))) == 0
    assert sp.simplify(inverse_laplace(1 / (s + 2) ** 2) - t * sp.exp(-2 * t)) == 0
    assert sp.simplify(inverse_laplace(2 / s ** 3) - t ** 2) == 0
    with pytest.raises(ValueError, match="strictly proper"):
        inverse_laplace(s / (s + 1))


def test_double_integrator_stealthy_class_by_hand():
    # hand-derived: dv = -Delta_u/s, dp = -Delta_u/s^2; y1 = v: Delta_u = s Delta_v; filtered p: Delta_p = Delta_v/s
    m = _double_integrator()
    cls = stealthy_class(extend(m, (2, 1), 1))
    assert (cls.M - sp.Matrix([s, 1 / s])).applyfunc(sp.cancel) == sp.zeros(2, 1)
    assert cls.rank == 2 and cls.kernel.cols == 0 and cls.compat.rows == 0
    g = S.physical_generator(cls)
    assert len(g) == 1 and g[0]["free"] == "Delta_y~(2):v"
    assert {k: sp.cancel(v) for k, v in g[0]["channels"].items()} == {"Delta_u": s, "p": 1 / s, "v": 1}
    assert "Delta_u = w'" in S.describe(cls) and "p = int w [y2]" in S.describe(cls)
    # h = 0 (both outputs in y1): one compatibility condition Delta_p = Delta_v / s; h = 2: a kernel
    both = stealthy_class(extend(m, (1, 2), 0))
    assert both.compat.rows == 1
    full = stealthy_class(extend(m, (1, 2), 2))
    assert full.kernel.cols == 1
    assert S.same_class(S.physical_generator(both)[0], g[0]) and S.same_class(S.physical_generator(full)[0], g[0])


def test_double_integrator_substitution_and_a_wrong_generator():
    m = _double_integrator()
    ext = extend(m, (2, 1), 1)
    vals = {filter_gain(1): sp.Integer(3)}
    W = 1 / s ** 3  # w = t^2/2: w(0) = 0
    ok = S.substitution_check(ext, sp.Matrix([s, 1 / s]) * W, sp.Matrix([W]), vals)
    assert ok["dx0_zero"] and ok["ode_holds"] and ok["invariant"]
    bad = S.substitution_check(ext, sp.Matrix([2 * s, 1 / s]) * W, sp.Matrix([W]), vals)
    assert bad["ode_holds"] and not bad["invariant"]


def test_operator_rendering():
    tau = SYM.tau_prev
    assert S._op(s * (tau * s + 1)) == "tau_prev*w'' + w'"
    assert S._op(1 / s) == "int w"
    assert S._op(sp.Integer(0)) == "0"
    assert S._op(1 / (s + 1)).startswith("[")


# ---------------------------------------------------------------- lem:undetectable

@pytest.mark.parametrize("plant", ["nominal", "true"])
def test_lemma_output_difference_is_noise_free_symbolically(plant):
    r = L.output_difference(extend(cacc2(), *CHOSEN), plant)
    assert r["equal"] and r["noise_free"] and r["proof_form"]
    assert not (r["difference"].free_symbols & {sp.Symbol("Z1_1"), sp.Symbol("Eta1"), sp.Symbol("Eta2")})


def test_lemma_verdict(ctx):
    c, errata = L.check(ctx)
    assert c["verdict"] == "holds" and c["number"] == "Lemma 4" and errata == []
    assert all(not v["failing"] for v in c["evidence"]["per_plant"].values())


# ---------------------------------------------------------------- thm:undetectable

def test_theorem_items(theorem):
    c, errata = theorem
    ev = c["evidence"]
    assert c["verdict"] == "fails" and c["number"] == "Theorem 4"
    assert ev["delta2_sign_flipped"]
    assert ev["other_items_agree"]
    assert ev["class_unique"] and ev["rank_G"] == 4
    assert ev["proof_second_derivative_agrees"]
    assert ev["designs_with_this_class"] == "7 of 7"
    ids = {e["id"] for e in errata}
    assert {"thm:undetectable/delta2_sign", "thm:undetectable/tau", "thm:undetectable/initial_conditions",
            "ssec:extended_sys/calH", "thm:undetectable/eoi_equivalence", "thm:undetectable/proof_rows"} <= ids


def test_chosen_design_substitution(theorem, ctx):
    sub = theorem[0]["evidence"]["substitution"]
    assert all(sub["true_in_true"].values())
    assert all(sub["nominal_in_nominal"].values())
    assert not sub["nominal_in_true"]["invariant"]
    assert not sub["printed_in_nominal"]["invariant"]


def test_substitution_on_a_second_design(ctx):
    # y1 = gap, h = 3 (not the chosen design): the free signal is w = Delta gap, Delta u = tau w''' + w''
    ext = extend(cacc2(), (1, 4, 2, 3), 3)
    g = S.physical_generator(stealthy_class(ext, "true"))
    assert len(g) == 1 and g[0]["free"] == "Delta_y~(1):gap"
    assert sp.cancel(g[0]["channels"]["Delta_u"] - s ** 2 * (SYM.tau_prev * s + 1)) == 0
    W = 1 / s ** 5  # w = t^4/24: w, w', w'' vanish at 0
    r = S.substitution_check(ext, g[0]["Delta"] * W, g[0]["Delta_y1"] * W, ctx.vals, "true")
    assert r["dx0_zero"] and r["ode_holds"] and r["invariant"]
    # the same generator is not stealthy for the nominal plant (tau_hat != tau_{i-1} at Table 1)
    assert not S.substitution_check(ext, g[0]["Delta"] * W, g[0]["Delta_y1"] * W, ctx.vals, "nominal")["invariant"]


def test_nominal_generator_not_stealthy_in_true_plant():
    ext = extend(cacc2(), *CHOSEN)
    nom = stealthy_class(ext, "nominal")
    res = S.output_residual(ext, nom.M, sp.Matrix([1]), "true")
    tp, r = SYM.tau_prev, SYM.r_tau
    # hand-derived: rel_speed residual 1 - (tau_hat s + 1)/(tau s + 1) = -(r_tau - 1) tau s / (tau s + 1)
    assert sp.cancel(res[0] + (r - 1) * tp * s / (tp * s + 1)) == 0
    assert res[1] != 0 and res[2] == 0 and res[3] == 0
    assert res.subs(r, 1).applyfunc(sp.cancel) == sp.zeros(4, 1)


def test_printed_statement_residual_on_z_gap():
    D, Y = U.printed_generator("printed")
    res = S.output_residual(extend(cacc2_printed(), *CHOSEN), D, Y, "nominal")
    f1 = filter_gain(1)
    # Delta_(2) printed -1/s vs derived +1/s: the filtered gap sees -2/s through f1/(s + f1)
    assert sp.cancel(res[1] + 2 * f1 / (s * (s + f1))) == 0 and res[0] == 0 and res[2] == res[3] == 0


def test_step_violates_missing_initial_conditions(theorem):
    ic = theorem[0]["evidence"]["step_without_initial_conditions"]
    assert not ic["invariant"] and ic["residual_t"][0] == "1"


def test_explicit_proof_rows_signs():
    rows = U.explicit_proof_rows()["rows"]
    assert rows["dDelta_2"]["agree"]
    assert not rows["dDelta_3"]["agree"] and not rows["dDelta_4"]["agree"]
    assert not rows["ddDelta_y1"]["agree"]
    assert all(v["agree_at_dx15_zero"] for v in rows.values())


def test_reaching_counterexample_to_statement_2(ctx):
    r = U.reaching_counterexample(ctx)
    assert r["found"] and r["de_T1_zero"] and r["de_solves_ode"]
    assert r["signs_equal"] and r["no_early_sliding"]
    assert r["max_abs_Delta_y1_sampled"] > 0


# ---------------------------------------------------------------- every design

def test_class_depends_only_on_the_plant():
    # the generator of every design spans one line in the (Delta_u, Delta y~) coordinates: the imitated world
    m = cacc2()
    ref = S.physical_generator(stealthy_class(extend(m, *CHOSEN)))[0]
    for h in range(5):
        for order in permutations(range(1, 5)):
            g = S.physical_generator(stealthy_class(extend(m, order, h)))
            assert len(g) == 1 and S.same_class(g[0], ref), (order, h)


def test_stealthy_classes_entries(ctx):
    out = stealthy_classes(ctx.space, ctx.general)
    # every design whose observer exists (ass:polesE for some T)
    keep = [(list(d.order), d.h) for d in ctx.space.designs if ctx.general[(tuple(d.order), d.h)]["ass:polesE"]]
    assert sorted(keep, key=lambda x: (x[1], x[0])) == [(e["order"], e["h"]) for e in out]
    assert all(e["quantified"] == ctx.general[(tuple(e["order"]), e["h"])]["all"] for e in out)
    assert all(e["same_class_as_theorem_design"] for e in out)
    assert all(e["variant"] == "true" for e in out)
    chosen = next(e for e in out if (e["order"], e["h"]) == ([2, 1, 3, 4], 3))
    assert chosen["rank_G"] == 4 and chosen["free"] == ["Delta_y~(2):rel_speed"]
    assert "Delta_u = tau_prev*w'' + w'" in chosen["description"] and "gap = int w [y2]" in chosen["description"]
    assert out == stealthy_classes(ctx.space, ctx.general)  # deterministic
    only_chosen = {k: {"all": k == CHOSEN, "ass:polesE": k == CHOSEN} for k in ctx.general}
    assert [(e["order"], e["h"]) for e in stealthy_classes(ctx.space, only_chosen)] == [([2, 1, 3, 4], 3)]
