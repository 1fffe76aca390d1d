"""The extended system of Sec. II-C, including the edge cases h = 0 (no filter) and h = p (no y1)."""

import pytest
import sympy as sp

from platoon_smo.common.errors import ModelError
from platoon_smo.designer.extended import extend, permutation_matrix
from platoon_smo.designer.model import cacc2, filter_gain
from platoon_smo.designer.transform import general_T, min_norm, selection_family, transform


def test_permutation_matrix_rows():
    T = permutation_matrix((2, 1, 3, 4))
    y = sp.Matrix(sp.symbols("y1:5"))
    assert list(T * y) == [y[1], y[0], y[2], y[3]]


def test_chosen_design_blocks_match_section_IIC():
    ext = extend(cacc2(), (2, 1, 3, 4), 3)
    m = ext.model
    f1, f3, f4 = (filter_gain(j) for j in (1, 3, 4))
    Af = -sp.diag(f1, f3, f4)
    assert ext.A_f == Af
    C2 = m.C.extract([0, 2, 3], list(range(6)))
    assert ext.A_e == sp.Matrix(sp.BlockMatrix([[m.A, sp.zeros(6, 3)], [-Af * C2, Af]]))
    assert ext.F_e == sp.diag(m.F, -Af) and ext.E_e == sp.diag(m.E, -Af) and ext.B_e == sp.diag(m.B, -Af)
    assert ext.C_e == sp.diag(m.C[1, :], sp.eye(3))
    assert ext.D == ext.H == sp.Matrix([1, 0, 0, 0])
    assert ext.y1 == (2,) and ext.y2 == (1, 3, 4) and ext.n == 9


def test_h0_has_no_filter():
    ext = extend(cacc2(), (1, 2, 3, 4), 0)
    assert ext.n == 6 and ext.A_e == ext.model.A and ext.F_e == ext.model.F
    assert ext.C_e == ext.model.C and ext.D == sp.eye(4)
    members = list(selection_family(ext))
    assert members and all(t.A11.shape == (2, 2) for t in members)


def test_h4_has_no_y1():
    ext = extend(cacc2(), (1, 2, 3, 4), 4)
    assert ext.y1 == () and ext.n == 10 and ext.D.shape == (4, 0)
    assert ext.C_e == sp.Matrix.hstack(sp.zeros(4, 6), sp.eye(4))
    (only,) = list(selection_family(ext))  # x1 must be all of x~
    assert only.witness == ext.model.states
    assert only.A11 == ext.model.A


@pytest.mark.parametrize("order, h", [((2, 1, 3, 4), 3), ((1, 2, 3, 4), 0), ((4, 3, 2, 1), 2), ((3, 1, 2, 4), 4)])
def test_every_T_satisfies_Ce_Tinv_eq_0_I(order, h):
    ext = extend(cacc2(), order, h)
    n1 = ext.n - ext.p
    for t in list(selection_family(ext)) + [min_norm(ext)]:
        assert ext.C_e * t.Tinv == sp.Matrix.hstack(sp.zeros(ext.p, n1), sp.eye(ext.p))
        assert t.T * t.Tinv == sp.eye(ext.n)
        # E2 = C_e E_e and F2 = C_e F_e whatever the T (x2 = C_e x)
        assert t.E2 == ext.C_e * ext.E_e and t.F2 == ext.C_e * ext.F_e


def test_general_T_moves_A11_by_K_A21():
    ext = extend(cacc2(), (2, 1, 3, 4), 3)
    base = next(selection_family(ext))
    K = sp.Matrix(5, 4, lambda i, j: sp.Rational(i + 1, j + 2))
    tk = general_T(base, K)
    assert (tk.A11 - (base.A11 - K * base.A21)).applyfunc(sp.simplify) == sp.zeros(5, 5)
    assert (tk.E1 - (base.E1 - K * base.E2)).applyfunc(sp.simplify) == sp.zeros(5, 4)


@pytest.mark.parametrize("order, h, match", [
    ((1, 2, 3), 1, r"order must be a permutation of 1\.\.4"),
    ((1, 1, 3, 4), 1, r"order must be a permutation"),
    ((1, 2, 3, 4), 5, r"h must be in 0\.\.4; got 5"),
])
def test_bad_design_rejected(order, h, match):
    with pytest.raises(ModelError, match=match):
        extend(cacc2(), order, h)


def test_transform_rejects_inadmissible_T():
    ext = extend(cacc2(), (2, 1, 3, 4), 3)
    with pytest.raises(ModelError, match=r"C_e T\^-1 = \[0 I_p\]"):
        transform(ext, sp.eye(9))
    with pytest.raises(ModelError, match=r"T must be \(9, 9\)"):
        transform(ext, sp.eye(8))
