"""lem:equivalent, thm:obsdesign and Sec. V (sec:design): verdicts re-derived, helpers on textbook cases."""

import json
from types import SimpleNamespace as NS

import numpy as np
import pytest
import sympy as sp

from designer.extended import extend, permutation_matrix
from designer.model import model_for, parameter_values
from designer.transform import min_norm, selection_family
from proofs.claims import design, equivalent, obsdesign
from proofs.claims._base import VERDICTS, Context
from proofs.numbering import paper_text


@pytest.fixture(scope="module")
def ctx(params, space):
    """Context on the session's cached design space (Table 1)."""
    c = Context(params, model_for(params), paper_text())
    c.__dict__["space"] = space
    return c


@pytest.fixture(scope="module")
def results(ctx):
    """check(ctx) of the three modules, once."""
    return {m.LABEL: m.check(ctx) for m in (equivalent, obsdesign, design)}


def _vals(params, model):
    return parameter_values(model, params)


# --------------------------------------------------------------------------- helpers on textbook cases
def test_inclusion_conditions_finds_the_single_required_output():
    # hand-made: the predicate is "2 in y1", so the only S with (S subset y1) <=> predicate is {2}
    ds = [NS(ext=NS(y1=y1)) for y1 in [(1, 2, 3), (2,), (1, 3), (3,), ()]]
    assert obsdesign.inclusion_conditions(ds, lambda d: 2 in d.ext.y1, 3) == [(2,)]


def test_inclusion_conditions_empty_when_no_subset_condition_fits():
    # "exactly one output in y1" is not of the form S subset y1
    ds = [NS(ext=NS(y1=y1)) for y1 in [(1, 2), (1,), (2,), ()]]
    assert obsdesign.inclusion_conditions(ds, lambda d: len(d.ext.y1) == 1, 2) == []


def test_inclusion_conditions_always_true_gives_empty_set():
    ds = [NS(ext=NS(y1=y1)) for y1 in [(1,), ()]]
    assert obsdesign.inclusion_conditions(ds, lambda d: True, 1) == [()]


def test_G_matrix_of_double_integrator_depends_on_T():
    # double integrator (pos' = vel, vel' = attack), pos measured: x1 = vel, x2 = pos.
    # hand-derived: A11 = 0, A21 = 1, F1 = 1, F2 = 0 -> G = 1 * 0^+ * 1 - 0 = 0 (rank 0);
    # T_K with K = 1: A11 = -1, F1 = 1 -> G = 1 * (-1)^-1 * 1 = -1 (rank 1).
    G0 = equivalent.G_matrix(sp.Matrix([[0]]), sp.Matrix([[1]]), sp.Matrix([[1]]), sp.Matrix([[0]]))
    G1 = equivalent.G_matrix(sp.Matrix([[-1]]), sp.Matrix([[1]]), sp.Matrix([[1]]), sp.Matrix([[0]]))
    assert G0 == sp.Matrix([[0]])
    assert G1 == sp.Matrix([[-1]])


def test_rank_bound_of_double_integrator_is_attained():
    # hand-derived: null(C) = e2, C A e2 = 1, C F = 0 -> r_bar = rank [0, 1] = 1 (= rank G1 above)
    r, W = equivalent.rank_bound(sp.Matrix([[0, 1], [0, 0]]), sp.Matrix([0, 1]), sp.Matrix([[1, 0]]))
    assert r == 1
    assert W == sp.Matrix([[0, 1]])


def test_exact_rank_on_symbolic_matrix():
    a = sp.Symbol("a", positive=True)
    assert equivalent.exact_rank(sp.Matrix([[a, 1], [a ** 2, a]])) == 1
    assert equivalent.exact_rank(sp.Matrix([[a, 1], [1, a]])) == 2  # generic rank (drops at a = 1)
    assert equivalent.exact_rank(sp.zeros(2, 0)) == 0


def test_section_number_and_printed_count_parsing():
    assert design.section_number(r"\section{A}\label{x}\section{B}\label{y}", "y") == "Sec. II"
    assert design.section_number(r"\section{A}", "missing") == "?"
    p = sp.Symbol("p", positive=True, integer=True)
    c = design.printed_count("giving $p+1!$ possible combinations")
    assert sp.simplify(c["expr"] - (p + 1)) == 0  # postfix factorial binds tighter than +
    c2 = design.printed_count("giving $(p+1)!$ possible combinations")
    assert c2["expr"].subs(p, 4) == 120


def test_printed_design_parses_columns():
    tex = r"giving the design $h=3$, $T_y=\left[\begin{matrix}e_2&e_1&e_3&e_4\end{matrix}\right]$"
    pr = design.printed_design(tex)
    assert pr["h"] == 3 and pr["columns"] == [2, 1, 3, 4]
    assert pr["T_y"] == permutation_matrix((2, 1, 3, 4))
    with pytest.raises(ValueError, match="printed design"):
        design.printed_design("no design here")


# --------------------------------------------------------------------------- lem:equivalent
def test_equivalent_verdict_and_directions(results):
    c, errata = results["lem:equivalent"]
    assert c["verdict"] in VERDICTS
    assert c["verdict"] == "fails"
    ev = c["evidence"]
    assert ev["only_if_direction"] == {"selection": True, "min_norm": True, "general": True}
    assert ev["if_direction"] == {"selection": False, "min_norm": False, "general": False}
    assert ev["rank_F_e_equals_1+h_for_all"] is True
    assert ev["general_family"]["undecided"] == []
    assert ev["general_family"]["iff_r_bar_ge_1+h_verified_on_all_designs"] is True
    assert ev["selection_family_condition"] == [["rel_speed"]]
    assert [e["id"] for e in errata] == ["lem:equivalent/if"]
    assert c["number"] == "Lemma 3"


def test_equivalent_selection_counterexample_rank_recomputed_with_sympy_pinv(params, ctx):
    # y1 = [gap, v, a], h = 1 (p = 4 >= 2): every selection T gives rank(A21 A11^+ F1 - F2) = 1 < 2.
    # Independent of the module: sympy's own Matrix.pinv at the Table 1 values.
    ext = extend(ctx.model, (1, 3, 4, 2), 1)
    vals = _vals(params, ctx.model)
    ranks = set()
    for t in selection_family(ext):
        A11, A21, F1, F2 = (sp.Matrix(getattr(t, k)).xreplace(vals) for k in ("A11", "A21", "F1", "F2"))
        ranks.add((A21 * A11.pinv() * F1 - F2).rank())
    assert ranks == {1}


def test_equivalent_bound_counterexample_holds_for_random_T_numerically(params, ctx):
    # y1 = [v, a], h = 2: r_bar = 2 < 3, so no T reaches rank 3; sample T = [[M, -M K], [0, I]] T_0 in floats.
    ext = extend(ctx.model, (3, 4, 1, 2), 2)
    vals = _vals(params, ctx.model)
    t0 = next(selection_family(ext))
    A11, A21, F1, F2 = (np.array(sp.Matrix(getattr(t0, k)).xreplace(vals), dtype=float)
                        for k in ("A11", "A21", "F1", "F2"))
    rng = np.random.default_rng(7)
    for _ in range(20):
        M = rng.normal(size=A11.shape)
        K = rng.normal(size=(A11.shape[0], A21.shape[0]))
        Mi = np.linalg.inv(M)
        G = (A21 @ Mi) @ np.linalg.pinv(M @ (A11 - K @ A21) @ Mi, rcond=1e-10) @ (M @ (F1 - K @ F2)) - F2
        assert np.linalg.matrix_rank(G, tol=1e-8) <= 2  # tolerance 1e-8 on singular values


def test_equivalent_search_witness_rank_recomputed_numerically(results, params, ctx):
    # the (M, K) witness of y1 = [v], h = 3 reaches rank 4: recompute with numpy's pinv
    ev = results["lem:equivalent"][0]["evidence"]["general_family"]["search_witnesses"]
    assert ev, "the y1 = [v], h = 3 designs need the (M, K) search"
    w = ev[0]
    ext = extend(ctx.model, tuple(w["order"]), w["h"])
    vals = _vals(params, ctx.model)
    base = next(t for t in selection_family(ext) if list(t.witness) == w["base_S"])
    A11, A21, F1, F2 = (np.array(sp.Matrix(getattr(base, k)).xreplace(vals), dtype=float)
                        for k in ("A11", "A21", "F1", "F2"))
    M, K = (np.array([[float(sp.Rational(x)) for x in row] for row in json.loads(w[k].replace("'", '"'))])
            for k in ("M", "K"))
    Mi = np.linalg.inv(M)
    G = (A21 @ Mi) @ np.linalg.pinv(M @ (A11 - K @ A21) @ Mi, rcond=1e-10) @ (M @ (F1 - K @ F2)) - F2
    assert np.linalg.matrix_rank(G, tol=1e-8) == 1 + w["h"]


def test_A11_singular_for_chosen_design(ctx):
    # the common shift of p_prev and p is unobservable: A11 is singular for the selection witness too
    t = next(t for t in selection_family(ctx.chosen.ext) if t.witness == ("p_prev", "a_prev", "p", "v", "a"))
    assert sp.Matrix(t.A11).det() == 0


# --------------------------------------------------------------------------- thm:obsdesign
def test_obsdesign_verdict_and_family_conditions(results, space):
    c, errata = results["thm:obsdesign"]
    assert c["verdict"] == "coordinate-dependent"
    per = c["evidence"]["per_family"]
    assert per["selection"]["holds"] is True
    assert per["min_norm"]["holds"] is False and per["general"]["holds"] is False
    assert per["selection"]["condition"] == [["rel_speed"]]
    assert per["min_norm"]["condition"] == [["rel_speed", "v"]]
    assert per["general"]["count_polesE"] == len(space.designs)
    assert c["evidence"]["general_witnesses_reverified_all_hold"] is True
    assert [e["id"] for e in errata] == ["thm:obsdesign/T"]
    assert c["number"] == "Theorem 3"


def test_obsdesign_selection_condition_directly_from_space(space):
    # independent of the module: selection polesE <=> rel_speed (2) in y1, on every design
    assert all(d.family_verdict("selection")["ass:polesE"] == (2 in d.ext.y1) for d in space.designs)


def test_obsdesign_chosen_min_norm_has_pole_at_zero_numerically(params, ctx):
    # min_norm T of [2, 1, 3, 4], h = 3: eigenvalues of A11 on the controllable subspace of (A11, E1)
    t = min_norm(extend(ctx.model, (2, 1, 3, 4), 3))
    vals = _vals(params, ctx.model)
    A = np.array(sp.Matrix(t.A11).xreplace(vals), dtype=float)
    B = np.array(sp.Matrix(t.E1).xreplace(vals), dtype=float)
    Kr = np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(A.shape[0])])
    U, sv, _ = np.linalg.svd(Kr)
    Q = U[:, : int(np.sum(sv > 1e-9 * sv[0]))]  # rank tolerance 1e-9 relative
    coeffs = np.poly(Q.T @ A @ Q)  # charpoly, not eigenvalues: the zero pole is a Jordan block (eps**(1/2) shifts)
    assert abs(coeffs[-1]) < 1e-9 * np.max(np.abs(coeffs))  # constant term 0: a pole at 0, not in C^-


# --------------------------------------------------------------------------- sec:design
def test_design_verdict_and_chosen(results, space):
    c, errata = results["sec:design"]
    assert c["number"] == "Sec. V"
    assert c["verdict"] == "coordinate-dependent"
    ev = c["evidence"]
    assert ev["printed_equals_rederived"] is True and ev["rederived"]["order"] == [2, 1, 3, 4]
    assert ev["chosen"]["selection"]["rank_G"] == 4
    assert ev["chosen"]["min_norm"]["ass:polesE"] is False
    assert ev["largest_class"]["h_best"] == 3
    assert {e["id"] for e in errata} == {"sec:design/count", "sec:design/T"}
    cnt = ev["design_count"]
    assert cnt["printed_value_at_p"] == 5 and cnt["enumerated"] == len(space.designs) == 5 * 24


def test_design_no_admissible_design_with_h_equal_p(space):
    # independent: with h = p the matrix of ass:rank has p < 1 + p rows, no member satisfies all three
    assert not any(m.all_hold for d in space.designs if d.h == 4 for ms in d.members.values() for m in ms)


def test_claims_are_deterministic_json(ctx, results):
    for m in (equivalent, obsdesign, design):
        again = m.check(ctx)
        assert json.dumps(again, sort_keys=True) == json.dumps(results[m.LABEL], sort_keys=True)
