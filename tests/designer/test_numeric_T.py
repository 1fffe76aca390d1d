"""numeric_design with an explicit exact T (option (b), the stabilised T): validation, and agreement with the witness path."""

import numpy as np
import pytest
import sympy as sp

from platoon_smo.common.errors import AssumptionViolated, ModelError
from platoon_smo.designer.assumptions import observed_poles, pair_poles
from platoon_smo.designer.model import SYM, parameter_values
from platoon_smo.designer.numeric import DEPLOY_OPTIONS, numeric_design
from platoon_smo.designer.transform import general_T, selection_family

BLOCKS = ("T", "A11", "A12", "A21", "A22", "B1", "B2", "E1", "E2", "F1", "F2", "c", "c2", "D", "H", "A_f",
          "A22s", "rho", "A_nu", "Delta_bar", "eta_bar", "zeta1_bar")


@pytest.fixture(scope="module")
def paper():
    return numeric_design()


def test_default_is_the_paper_witness(paper):
    assert paper.deploy == "paper" and paper.assumptions == {}
    assert paper.T_source == "selection x1 = ['p_prev', 'a_prev', 'p', 'v', 'a']"


def test_explicit_T_equal_to_the_witness_gives_the_same_numbers(paper):
    nd = numeric_design(T=sp.Matrix(paper.transformed.T))
    assert nd.deploy == "explicit"
    for k in BLOCKS:
        assert np.array_equal(getattr(nd, k), getattr(paper, k)), k
    assert nd.assumptions["ass:polesE"] is True and nd.assumptions["ass:polesE_poles"] == ["-100/11"]


def test_explicit_T_K_T0_matches_general_T(paper):
    K = sp.zeros(5, 4)
    K[0, 1] = sp.Rational(1, 5)  # x1'(p_prev) = p_prev - z_1/5: injects the gap into the p_prev row
    t = general_T(paper.transformed, K)
    nd = numeric_design(T=t.T, deploy="stabilised", T_source="test K")
    vals = parameter_values(paper.model, paper.params)
    want = np.array(sp.Matrix(t.A11).xreplace(vals).evalf(), dtype=float)
    assert np.allclose(nd.A11, want, rtol=0, atol=1e-15)
    assert np.allclose(nd.A11, paper.A11 - np.array(K.evalf(), dtype=float) @ paper.A21, atol=1e-15)
    assert nd.deploy == "stabilised" and nd.T_source == "test K"
    # the verdicts recorded are the exact ones of the pair at the parameter values
    A11, E1 = sp.Matrix(t.A11).xreplace(vals), sp.Matrix(t.E1).xreplace(vals)
    assert nd.assumptions["ass:polesE"] == pair_poles(A11, E1).verdict
    assert nd.assumptions["ass:polesE_observed"] is observed_poles(A11, E1, sp.Matrix(t.A21).xreplace(vals)).verdict


def test_explicit_T_without_an_observer_is_refused_with_the_poles(paper):
    bad = next(t for t in selection_family(paper.ext) if t.witness == ("p_prev", "v_prev", "a_prev", "p", "a"))
    with pytest.raises(AssumptionViolated, match=r"A21 sees are \['-100/11', '0'\]"):
        numeric_design(T=bad.T)


@pytest.mark.parametrize("T, msg", [
    (sp.eye(8), r"T must be \(9, 9\).*got shape \(8, 8\)"),
    (sp.zeros(9, 9), "invertible"),
    (sp.eye(9), r"C_e T\^-1 = \[\[0, 1, 0, 0, -1"),
    ("not a matrix", "T must be"),
])
def test_bad_T_is_a_model_error_naming_the_value(T, msg):
    with pytest.raises(ModelError, match=msg):
        numeric_design(T=T)


def test_T_with_an_unknown_symbol_is_refused(paper):
    T = sp.Matrix(paper.transformed.T)
    T[0, 1] = sp.Symbol("kappa")
    with pytest.raises(ModelError, match="kappa"):
        numeric_design(T=T)


def test_T_in_the_model_symbols_is_accepted(paper):
    T = sp.Matrix(paper.transformed.T)
    T[0, 6] = -SYM.tau  # x1'(p_prev) = p_prev - tau_i z_1 (exact, = -1/10 at Table 1)
    nd = numeric_design(T=T)
    assert nd.T[0, 6] == pytest.approx(-0.1, abs=1e-15)


def test_deploy_names_are_checked(paper):
    with pytest.raises(ModelError, match="needs an explicit T"):
        numeric_design(deploy="stabilised")
    with pytest.raises(ModelError, match="deploy must be one of"):
        numeric_design(T=paper.transformed.T, deploy="bogus")
    assert DEPLOY_OPTIONS == ("paper", "explicit", "stabilised")
