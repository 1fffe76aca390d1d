"""lem:equivalent, thm:obsdesign and Sec. V (sec:design): verdicts re-derived, helpers on textbook cases."""

import ast
import json
from itertools import combinations
from types import SimpleNamespace as NS

import numpy as np
import pytest
import sympy as sp

from platoon_smo.designer.extended import extend, permutation_matrix
from platoon_smo.designer.model import parameter_values
from platoon_smo.designer.transform import min_norm, selection_family
from platoon_smo.proofs import conditions, rank
from platoon_smo.proofs.bounds import threshold_constants
from platoon_smo.proofs.claims import lem_equivalent, sec_design, thm_obsdesign
from platoon_smo.proofs.claims._base import VERDICTS
from platoon_smo.proofs.numbering import section_number
from platoon_smo.proofs.verify import general_family_decided


@pytest.fixture(scope="module")
def results(ctx):
    """check(ctx) of the three modules, once."""
    return {m.LABEL: m.check(ctx) for m in (lem_equivalent, thm_obsdesign, sec_design)}


def _vals(params, model):
    return parameter_values(model, params)


def _subset_conditions(truth, p):
    """Test-side brute force: every S in {1..p} with (S subset y1) <=> verdict, for all (set y1, verdict)."""
    return [list(S) for k in range(p + 1) for S in combinations(range(1, p + 1), k)
            if all((set(S) <= y1) == v for y1, v in truth)]


def _f(M):
    return np.array(sp.Matrix(M), dtype=float).reshape(sp.Matrix(M).shape)


def _num_rank(M, rtol=1e-9):
    """Numeric rank: singular values above rtol * max(1, s_max) (tolerance 1e-9 relative)."""
    if M.size == 0:
        return 0
    sv = np.linalg.svd(M, compute_uv=False)
    return int(np.sum(sv > rtol * max(1.0, sv[0])))


def _num_final_value_G(A11, A21, F1, F2, rtol=1e-9):
    """Test-side final-value G = -A21 L_F - F2: L_F = -Q (Q^T A11 Q)^-1 Q^T F1 on the controllable subspace
    of (A11, F1) (orthonormal Krylov basis Q by SVD, rank tolerance 1e-9 relative); None if not Hurwitz there."""
    n1 = A11.shape[0]
    Kr = np.hstack([np.linalg.matrix_power(A11, k) @ F1 for k in range(n1)])
    U, sv, _ = np.linalg.svd(Kr)
    Q = U[:, : int(np.sum(sv > rtol * sv[0]))]
    Av = Q.T @ A11 @ Q
    if np.max(np.linalg.eigvals(Av).real) >= -1e-9:  # ass:polesF fails (margin 1e-9)
        return None
    return A21 @ Q @ np.linalg.solve(Av, Q.T @ F1) - F2


def _num_transfer_rank(ext, vals, s0=0.37 + 0.81j):
    """rank of C_e (s0 I - A_e)^-1 F_e at one complex point (= the normal rank unless s0 is a zero/pole)."""
    A, F, C = (np.array(sp.Matrix(X).xreplace(vals), dtype=float) for X in (ext.A_e, ext.F_e, ext.C_e))
    return _num_rank(C @ np.linalg.solve(s0 * np.eye(A.shape[0]) - A, F), rtol=1e-9)


# --------------------------------------------------------------------------- helpers on textbook cases
def test_inclusion_conditions_finds_the_single_required_output():
    # hand-made: the predicate is "2 in y1", so the only S with (S subset y1) <=> predicate is {2}
    ds = [NS(ext=NS(y1=y1)) for y1 in [(1, 2, 3), (2,), (1, 3), (3,), ()]]
    assert conditions.inclusion_conditions(ds, lambda d: 2 in d.ext.y1, 3) == [(2,)]


def test_inclusion_conditions_empty_when_no_subset_condition_fits():
    # "exactly one output in y1" is not of the form S subset y1
    ds = [NS(ext=NS(y1=y1)) for y1 in [(1, 2), (1,), (2,), ()]]
    assert conditions.inclusion_conditions(ds, lambda d: len(d.ext.y1) == 1, 2) == []


def test_inclusion_conditions_always_true_gives_empty_set():
    ds = [NS(ext=NS(y1=y1)) for y1 in [(1,), ()]]
    assert conditions.inclusion_conditions(ds, lambda d: True, 1) == [()]


def test_G_matrix_of_double_integrator_depends_on_T():
    # double integrator (pos' = vel, vel' = attack), pos measured: x1 = vel, x2 = pos.
    # hand-derived: A11 = 0, A21 = 1, F1 = 1, F2 = 0 -> G = 1 * 0^+ * 1 - 0 = 0 (rank 0);
    # T_K with K = 1: A11 = -1, F1 = 1 -> G = 1 * (-1)^-1 * 1 = -1 (rank 1).
    G0 = rank.G_matrix(sp.Matrix([[0]]), sp.Matrix([[1]]), sp.Matrix([[1]]), sp.Matrix([[0]]))
    G1 = rank.G_matrix(sp.Matrix([[-1]]), sp.Matrix([[1]]), sp.Matrix([[1]]), sp.Matrix([[0]]))
    assert G0 == sp.Matrix([[0]])
    assert G1 == sp.Matrix([[-1]])


def test_rank_bound_of_double_integrator_is_attained():
    # hand-derived: null(C) = e2, C A e2 = 1, C F = 0 -> r_bar = rank [0, 1] = 1 (= rank G1 above)
    r, W = rank.rank_bound(sp.Matrix([[0, 1], [0, 0]]), sp.Matrix([0, 1]), sp.Matrix([[1, 0]]))
    assert r == 1
    assert W == sp.Matrix([[0, 1]])


def test_exact_rank_on_symbolic_matrix():
    a = sp.Symbol("a", positive=True)
    assert rank.exact_rank(sp.Matrix([[a, 1], [a ** 2, a]])) == 1
    assert rank.exact_rank(sp.Matrix([[a, 1], [1, a]])) == 2  # generic rank (drops at a = 1)
    assert rank.exact_rank(sp.zeros(2, 0)) == 0


def test_final_value_G_of_double_integrator_and_its_basis_invariance():
    # x1 = vel: A11 = 0 (pole at 0 from F1): no final value; with K = 1, A11 = -1: G = -1 * 1 * 1 - 0 = -1.
    # Change of basis x1 -> 3 x1: A11 -> -1, A21 -> 1/3, F1 -> 3: same G (hand-derived).
    assert rank.final_value_G(sp.Matrix([[0]]), sp.Matrix([[1]]), sp.Matrix([[1]]), sp.Matrix([[0]])) is None
    G = rank.final_value_G(sp.Matrix([[-1]]), sp.Matrix([[1]]), sp.Matrix([[1]]), sp.Matrix([[0]]))
    G3 = rank.final_value_G(sp.Matrix([[-1]]), sp.Matrix([[sp.Rational(1, 3)]]), sp.Matrix([[3]]),
                                  sp.Matrix([[0]]))
    assert G == G3 == sp.Matrix([[-1]])


def test_printed_pinv_form_depends_on_basis_textbook():
    # A11 = [[0, 1], [0, 0]] (singular), A21 = [1, 0], F1 = [0, 1]^T, F2 = 0: A11^+ = [[0, 0], [1, 0]],
    # G = A21 A11^+ F1 = [1, 0] [0, 0]^T = 0 (rank 0).  M = [[1, 0], [1, 1]]: M A11 M^-1 = [[-1, 1], [-1, 1]],
    # its pinv is [[-1, -1], [1, 1]] / 4; A21 M^-1 = [1, 0], M F1 = [0, 1]: G = -1/4 (rank 1).
    A11, A21, F1, F2 = sp.Matrix([[0, 1], [0, 0]]), sp.Matrix([[1, 0]]), sp.Matrix([0, 1]), sp.Matrix([[0]])
    M = sp.Matrix([[1, 0], [1, 1]])
    assert rank.G_matrix(A11, A21, F1, F2) == sp.Matrix([[0]])
    assert rank.G_matrix(M * A11 * M.inv(), A21 * M.inv(), M * F1, F2) == sp.Matrix([[-sp.Rational(1, 4)]])


def test_transfer_rank_textbook():
    # 1/s^2 (double integrator): rank 1; C = I, A = 0, F = I: I/s rank 2; two equal attack columns: rank 1
    A, C = sp.Matrix([[0, 1], [0, 0]]), sp.Matrix([[1, 0]])
    assert rank.transfer_rank(A, sp.Matrix([0, 1]), C) == 1
    assert rank.transfer_rank(sp.zeros(2, 2), sp.eye(2), sp.eye(2)) == 2
    assert rank.transfer_rank(sp.zeros(2, 2), sp.Matrix([[1, 1], [0, 0]]), sp.eye(2)) == 1


def test_T_K_multiplies_G_of_s_by_an_invertible_factor_numerically():
    # module docstring: G_K(s) = (I + A21 (sI - A11)^-1 K)^-1 G_0(s); random real blocks, s = 0.3 + 0.7j
    rng = np.random.default_rng(3)
    n1, p, m = 3, 2, 2
    A11, A21, F1, F2, K = (rng.normal(size=sh) for sh in ((n1, n1), (p, n1), (n1, m), (p, m), (n1, p)))
    s0 = 0.3 + 0.7j
    R = lambda A: np.linalg.inv(s0 * np.eye(n1) - A)  # noqa: E731
    G0 = -A21 @ R(A11) @ F1 - F2
    GK = -A21 @ R(A11 - K @ A21) @ (F1 - K @ F2) - F2
    assert np.allclose(GK, np.linalg.solve(np.eye(p) + A21 @ R(A11) @ K, G0), rtol=1e-10, atol=1e-12)


def test_section_number_and_printed_count_parsing():
    assert section_number(r"\section{A}\label{x}\section{B}\label{y}", "y") == "Sec. II"
    assert section_number(r"\section{A}", "missing") == "?"
    p = sp.Symbol("p", positive=True, integer=True)
    c = sec_design.printed_count("giving $p+1!$ possible combinations")
    assert sp.simplify(c["expr"] - (p + 1)) == 0  # postfix factorial binds tighter than +
    c2 = sec_design.printed_count("giving $(p+1)!$ possible combinations")
    assert c2["expr"].subs(p, 4) == 120


def test_printed_design_parses_columns():
    tex = r"giving the design $h=3$, $T_y=\left[\begin{matrix}e_2&e_1&e_3&e_4\end{matrix}\right]$"
    pr = sec_design.printed_design(tex)
    assert pr["h"] == 3 and pr["columns"] == [2, 1, 3, 4]
    assert pr["T_y"] == permutation_matrix((2, 1, 3, 4))
    with pytest.raises(ValueError, match="printed design"):
        sec_design.printed_design("no design here")


# --------------------------------------------------------------------------- lem:equivalent
def test_equivalent_verdict_and_directions(results):
    c, errata = results["lem:equivalent"]
    assert c["verdict"] in VERDICTS
    assert c["verdict"] == "fails"
    ev = c["evidence"]
    assert ev["only_if_direction"] == {"selection": True, "min_norm": True, "general": True}
    assert ev["if_direction"] == {"selection": False, "min_norm": False, "general": False}
    assert ev["rank_F_e_equals_1_plus_h"] is True
    g = ev["general_family"]
    assert g["undecided"] == []
    assert g["iff_r_P_ge_1_plus_h_on_all"] is True
    assert g["iff_r_bar_ge_1_plus_h_on_all"] is False
    assert g["rank_true"] == 80 and g["rank_false_by_r_bar"] == 34 and g["rank_false_by_r_P_only"] == 6
    assert {tuple(x["y1"]) for x in g["r_bar_ge_1_plus_h_but_r_P_below"]} == {(3,)}
    assert [e["id"] for e in errata] == ["lem:equivalent/if", "ass:rank/basis"]
    assert c["number"] == "Lemma 3"


def test_equivalent_selection_condition_rederived_from_member_verdicts(results, space, ctx):
    # independent of the module: the designer's member verdicts and a brute force over subsets
    truth = [(set(d.ext.y1), any(m.rank.verdict is True for m in d.members["selection"])) for d in space.designs]
    names = list(ctx.model.outputs)
    want = [[names[j - 1] for j in S] for S in _subset_conditions(truth, ctx.model.p)]
    assert results["lem:equivalent"][0]["evidence"]["selection_family_condition"] == want
    assert want == [["rel_speed"]]


def test_equivalent_selection_condition_rederived_with_sympy_pinv(params, ctx):
    # independent of the designer's rank check: sympy's Matrix.pinv at the Table 1 values, one design per
    # (set y1, h) (the order within y1 and y2 is a relabelling); ass:rank for some selection T <=> rel_speed in y1
    vals = _vals(params, ctx.model)
    p = ctx.model.p
    truth = []
    for h in range(p):  # h = p: G has p < 1 + p rows
        for y1 in combinations(range(1, p + 1), p - h):
            order = tuple(y1) + tuple(j for j in range(1, p + 1) if j not in y1)
            ranks = []
            for t in selection_family(extend(ctx.model, order, h)):
                A11, A21, F1, F2 = (sp.Matrix(getattr(t, k)).xreplace(vals) for k in ("A11", "A21", "F1", "F2"))
                ranks.append((A21 * A11.pinv() * F1 - F2).rank() if A11.rows else F2.rank())
            truth.append((set(y1), max(ranks) == 1 + h))
    assert _subset_conditions(truth, p) == [[2]]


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


def test_ass_rank_basis_counterexample_recomputed_numerically(results, params, ctx):
    # erratum ass:rank/basis: same T_0 and K, printed rank 3 with M = I and 4 with the recorded M (numpy pinv);
    # the final-value G (test-side numeric) does not exist at that T and, on the general T_K, has rank 3 for
    # M = I and for M (basis-invariant), and C_e (sI - A_e)^-1 F_e has rank 3 at a random s
    cxs = results["lem:equivalent"][0]["evidence"]["general_family"]["printed_form_basis_counterexamples"]
    assert [(x["y1"], x["h"]) for x in cxs] == [([3], 3)]  # one per (set y1, h): the 6 orders of y1 = [v], h = 3
    w = cxs[0]
    ext = extend(ctx.model, tuple(w["order"]), w["h"])
    vals = _vals(params, ctx.model)
    base = next(t for t in selection_family(ext) if list(t.witness) == w["base_S"])
    A11, A21, F1, F2 = (np.array(sp.Matrix(getattr(base, k)).xreplace(vals), dtype=float)
                        for k in ("A11", "A21", "F1", "F2"))
    M, K = (np.array([[float(sp.Rational(x)) for x in row] for row in ast.literal_eval(w[k])]) for k in ("M", "K"))

    def printed_rank(M):
        Mi = np.linalg.inv(M)
        G = (A21 @ Mi) @ np.linalg.pinv(M @ (A11 - K @ A21) @ Mi, rcond=1e-10) @ (M @ (F1 - K @ F2)) - F2
        return np.linalg.matrix_rank(G, tol=1e-8)  # tolerance 1e-8 on singular values

    assert printed_rank(np.eye(len(M))) == 3 and printed_rank(M) == 4 == 1 + w["h"]
    assert _num_final_value_G(A11 - K @ A21, A21, F1 - K @ F2, F2) is None
    e = ctx.general[(tuple(w["order"]), w["h"])]
    tk = next(t for t in selection_family(ext) if list(t.witness) == e["base"]["S"])
    Kk = np.array([[float(sp.Rational(x)) for x in row] for row in e["K"]])
    B11, B21, B1, B2 = (np.array(sp.Matrix(getattr(tk, k)).xreplace(vals), dtype=float)
                        for k in ("A11", "A21", "F1", "F2"))
    A_k, F_k = B11 - Kk @ B21, B1 - Kk @ B2
    G1 = _num_final_value_G(A_k, B21, F_k, B2)
    Mi = np.linalg.inv(M)
    G2 = _num_final_value_G(M @ A_k @ Mi, B21 @ Mi, M @ F_k, B2)
    assert np.allclose(G1, G2, rtol=1e-8, atol=1e-8)
    assert _num_rank(G1, rtol=1e-8) == 3
    assert _num_transfer_rank(ext, vals) == 3


def test_general_rank_verdicts_rederived_numerically(ctx, params, space):
    # general_family_decided: ass:rank False <=> rank C_e (s0 I - A_e)^-1 F_e < 1 + h (numpy, random s0), True
    # <=> the recorded witness T has a full-rank final-value G (test-side numeric, from ctx.general's K)
    dec = general_family_decided(ctx)
    assert general_family_decided(ctx) is dec  # computed once per ctx
    vals = _vals(params, ctx.model)
    counts = {True: 0, False: 0, None: 0}
    for d in space.designs:
        e = dec[(tuple(d.order), d.h)]
        req = 1 + d.h
        counts[e["ass:rank"]] += 1
        assert e["ass:rank"] is (_num_transfer_rank(d.ext, vals) >= req)
        if e["ass:rank"]:
            w = e["rank_evidence"]["witness"]
            assert w["source"] == "general_T_K"
            t = next(t for t in selection_family(d.ext) if list(t.witness) == w["base_S"])
            K = np.array([[float(sp.Rational(x)) for x in row] for row in ast.literal_eval(w["K"])])
            A11, A21, F1, F2 = (np.array(sp.Matrix(getattr(t, k)).xreplace(vals), dtype=float)
                                for k in ("A11", "A21", "F1", "F2"))
            G = _num_final_value_G(A11 - K @ A21, A21, F1 - K @ F2, F2)
            assert G is not None and _num_rank(G, rtol=1e-8) == req
            assert e["all"] is True
    assert counts == {True: 80, False: 40, None: 0}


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


def test_obsdesign_general_polesE_count_rederived_numerically(results, ctx, params, space):
    # independent of the module: ctx.general's T_K, poles of (A11 - K A21, E1 - K E2) by numpy (controllable
    # subspace from an SVD of the Krylov matrix, rank tolerance 1e-9 relative; real parts < -1e-9)
    vals = _vals(params, ctx.model)
    n_ok = 0
    for d in space.designs:
        e = ctx.general[(tuple(d.order), d.h)]
        if e.get("K") is None:
            continue
        base = (min_norm(d.ext) if e["base"]["family"] == "min_norm" else
                next(t for t in selection_family(d.ext) if list(t.witness) == e["base"]["S"]))
        K = np.array([[float(sp.Rational(x)) for x in row] for row in e["K"]])
        A11, A21, E1, E2 = (np.array(sp.Matrix(getattr(base, k)).xreplace(vals), dtype=float)
                            for k in ("A11", "A21", "E1", "E2"))
        A, B = A11 - K @ A21, E1 - K @ E2
        Kr = np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(A.shape[0])])
        U, sv, _ = np.linalg.svd(Kr)
        Q = U[:, : int(np.sum(sv > 1e-9 * sv[0]))]
        n_ok += bool(np.all(np.linalg.eigvals(Q.T @ A @ Q).real < -1e-9))
    count = results["thm:obsdesign"][0]["evidence"]["per_family"]["general"]["count_polesE"]
    assert count == n_ok == len(space.designs)


def test_obsdesign_threshold_precondition_is_computed(results, ctx):
    # prop:err_bounds: the healthy bounds hold on 7 s, not on 7.5 s nor on t_end (platoon_smo.proofs.bounds directly)
    pre = {p["key"]: p for p in results["thm:obsdesign"][0]["preconditions"]}
    thr = pre["threshold_exists"]
    assert threshold_constants(ctx.nd, 7.0).valid and not threshold_constants(ctx.nd, 7.5).valid
    assert thr["holds"] is threshold_constants(ctx.nd).valid is False
    ev = results["thm:obsdesign"][0]["evidence"]["threshold_given_polesE"]
    assert 7.0 < ev["valid_for_horizons_below_s"] < 7.5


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


def test_rederive_choice_rule_on_hand_made_designs():
    # admissible = some member with three True verdicts (None is not True); largest h, then smallest order
    def m(e, f, r):
        return NS(polesE=NS(verdict=e), polesF=NS(verdict=f), rank=NS(verdict=r))

    def d(order, h, sel, mn=()):
        return NS(order=order, h=h, members={"selection": list(sel), "min_norm": list(mn)})

    ds = [d((1, 2), 0, [m(True, True, True)]), d((2, 1), 1, [m(True, True, True)]),
          d((1, 2), 1, [m(True, None, True)], [m(True, True, True)]), d((1, 2), 2, [m(True, True, None)])]
    got = sec_design.rederive_choice(ds)
    assert (got.order, got.h) == ((1, 2), 1)
    assert sec_design.rederive_choice([d((1, 2), 0, [m(False, True, True)])]) is None


def test_design_rederived_choice_agrees_with_designer(space, results):
    from platoon_smo.designer.enumerate import choose_design

    ev = results["sec:design"][0]["evidence"]
    c = choose_design(space.designs)
    assert ev["rederived"]["order"] == list(c.order) and ev["rederived"]["h"] == c.h
    assert ev["rederived_equals_ctx_chosen"] is True


def test_design_no_admissible_design_with_h_equal_p(space):
    # independent: with h = p the matrix of ass:rank has p < 1 + p rows, no member satisfies all three
    assert not any(m.all_hold for d in space.designs if d.h == 4 for ms in d.members.values() for m in ms)


def test_claims_are_deterministic_json(ctx, results):
    for m in (lem_equivalent, thm_obsdesign, sec_design):
        again = m.check(ctx)
        assert json.dumps(again, sort_keys=True) == json.dumps(results[m.LABEL], sort_keys=True)
