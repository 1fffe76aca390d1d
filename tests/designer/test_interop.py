"""python-control interop: a design as StateSpace objects, checked against python-control itself.

python-control's ``minreal`` needs slycot (not required here), so the controllable-subspace poles are
formed from ``control.ctrb`` and an SVD, the way a user would without slycot.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from platoon_smo.common.errors import ModelError, ParameterError
from platoon_smo.designer.assumptions import pair_poles
from platoon_smo.designer.enumerate import evaluate_design
from platoon_smo.designer.interop import model_from_statespace, signal_names, to_statespace
from platoon_smo.designer.model import cacc2, parameter_values
from platoon_smo.designer.numeric import numeric_design

control = pytest.importorskip("control")

RTOL = 1e-8  # numeric cross-check tolerance (eigenvalues of small, well-scaled matrices)


def _ctrb_poles(A, B, rtol=1e-9):
    """Poles of the pair (A, B) with python-control: eig of A on the range of ctrb(A, B)."""
    W = control.ctrb(A, B)
    U, sv, _ = np.linalg.svd(W)
    r = int(np.sum(sv > rtol * max(1.0, sv[0])))
    Q = U[:, :r]
    return np.sort_complex(np.linalg.eigvals(Q.T @ A @ Q))


@pytest.fixture(scope="module")
def nd():
    return numeric_design()


def test_plant_statespace_has_named_signals_and_the_extended_matrices(nd):
    plant = to_statespace(nd, "plant")
    names = signal_names(nd, "plant")
    assert plant.nstates == nd.n == 9 and plant.noutputs == nd.p == 4
    assert list(plant.output_labels) == names["outputs"] == ["rel_speed", "z_gap", "z_v", "z_a"]
    assert list(plant.input_labels)[:2] == ["u_prev", "u"] and "Delta_u" in plant.input_labels
    # the plant's poles are those of A_e: the cars (0, 0, -1/tau_hat, 0, 0, -1/tau) and the filters (-5 x 3)
    got = np.sort(control.poles(plant).real)
    want = np.sort([0, 0, -1 / (1.1 * 0.1), 0, 0, -1 / 0.1, -5, -5, -5])
    np.testing.assert_allclose(got, want, rtol=RTOL, atol=1e-9)


def test_error_system_poles_are_A11_and_A22s(nd):
    err = to_statespace(nd, "error")
    want = np.sort_complex(np.concatenate([np.linalg.eigvals(nd.A11), np.diag(nd.A22s)]))
    np.testing.assert_allclose(np.sort_complex(control.poles(err)), want, rtol=RTOL, atol=1e-9)
    assert err.noutputs == nd.p and err.ninputs == len(signal_names(nd, "error")["inputs"])


@pytest.mark.parametrize("pair", ["E", "F"])
def test_pair_poles_agree_with_python_control(nd, pair):
    """ass:polesE / ass:polesF: the exact pair poles at Table 1 = python-control's ctrb-based poles."""
    t = nd.transformed
    vals = parameter_values(nd.model, nd.params)
    exact = pair_poles(sp.Matrix(t.A11), sp.Matrix(getattr(t, f"{pair}1")))
    got = _ctrb_poles(nd.A11, getattr(nd, f"{pair}1"))
    want = np.sort_complex(np.array([complex(sp.N(pl.xreplace(vals))) for pl in exact.poles], dtype=complex))
    np.testing.assert_allclose(got, want, rtol=RTOL, atol=1e-7)
    assert (exact.verdict is True) == bool(np.all(got.real < 0))


def test_rank_of_G_from_the_dc_gain_of_the_attack_to_eoi_system(nd):
    """thm:attack_est: nu_fil -> -G Delta; G from python-control's frequency response near s = 0."""
    from platoon_smo.codegen.observer import estimate_gain

    _, info = estimate_gain(nd)
    # nu_eq(s) = (A21 (sI - A11)^-1 F1 + F2) Delta = -G(s) Delta: evaluate at a small s
    sys = control.ss(nd.A11, nd.F1, nd.A21, nd.F2)
    G_s = -np.real(control.evalfr(sys, 1e-7))
    np.testing.assert_allclose(G_s, info["G"], rtol=1e-5, atol=1e-5)
    assert np.linalg.matrix_rank(G_s, tol=1e-6) == info["rank"] == 4


def test_unknown_kind_is_refused(nd):
    with pytest.raises(ParameterError, match="kind must be one of"):
        to_statespace(nd, "observer")


def _numeric_cacc2():
    m = cacc2()
    vals = parameter_values(m, numeric_design().params)
    f = lambda M: np.array(sp.Matrix(M).xreplace(vals), dtype=float)  # noqa: E731
    sys = control.ss(f(m.A), f(m.B), f(m.C), 0, states=list(m.states), inputs=list(m.inputs),
                     outputs=list(m.outputs), name="cacc2_numeric")
    return sys, f(m.E), f(m.F), f(m.c).reshape(-1)


def test_statespace_becomes_a_model_with_the_same_verdicts():
    """A numeric StateSpace at Table 1's values decides the chosen design like the symbolic model."""
    sys, E, F, c = _numeric_cacc2()
    m = model_from_statespace(sys, E, F, c)
    assert m.outputs == ("gap", "rel_speed", "v", "a") and m.states[0] == "p_prev"
    d_num, d_sym = evaluate_design(m, (2, 1, 3, 4), 3), evaluate_design(cacc2(), (2, 1, 3, 4), 3)
    for fam in ("selection", "min_norm"):
        assert d_num.family_verdict(fam) == d_sym.family_verdict(fam), fam


def test_statespace_with_feedthrough_or_discrete_is_refused():
    sys, E, F, c = _numeric_cacc2()
    with pytest.raises(ModelError, match="D = 0"):
        model_from_statespace(control.ss(sys.A, sys.B, sys.C, np.ones((4, 2))), E, F)
    with pytest.raises(ModelError, match="continuous time"):
        model_from_statespace(control.ss(sys.A, sys.B, sys.C, 0, dt=0.1), E, F)
    with pytest.raises(ModelError, match="rows"):
        model_from_statespace(sys, E[:3], F)
