"""The fast exact paths of the designer against their references, value and print alike.

The enumeration's output is compared byte for byte with the committed reports by the end-to-end
test; these tests pin the pieces: every block of eq. (SMO_system) of the one-field products equals,
expression for expression (``srepr``), the block of plain DomainMatrix products in the domains sympy
constructs; one field for a group of matrices prints every entry as the field of each matrix alone;
the null-space basis and the integer determinants equal sympy's.
"""

import random
from itertools import permutations

import pytest
import sympy as sp
from sympy.polys.matrices import DomainMatrix

from platoon_smo.common.errors import ModelError
from platoon_smo.designer import assumptions, transform
from platoon_smo.designer.extended import extend
from platoon_smo.designer.model import cacc2, cacc2_no_accel
from platoon_smo.designer.transform import general_T, min_norm, selection_family

BLOCKS = ("T", "Tinv", "A11", "A12", "A21", "A22", "B1", "B2", "E1", "E2", "F1", "F2")


def _same(t, r) -> None:
    assert (t.family, t.witness) == (r.family, r.witness)
    for k in BLOCKS:
        assert sp.srepr(getattr(t, k)) == sp.srepr(getattr(r, k)), (t.ext.order, t.ext.h, t.witness, k)


def _designs(model, orders=None):
    p = model.p
    for h in range(p + 1):
        for order in (orders or permutations(range(1, p + 1))):
            yield extend(model, order, h)


CASES = [("cacc2_no_accel", None), ("cacc2", [(2, 1, 3, 4), (1, 2, 3, 4), (4, 3, 2, 1), (3, 1, 4, 2)])]


@pytest.mark.parametrize("name, orders", CASES)
def test_one_field_blocks_equal_the_reference_products(name, orders):
    model = {"cacc2": cacc2, "cacc2_no_accel": cacc2_no_accel}[name]()
    n = 0
    for ext in _designs(model, orders):
        for t in list(selection_family(ext)) + [min_norm(ext)]:
            _same(t, transform._blocks_reference(ext, t.T, t.Tinv, t.family, t.witness))
            n += 1
    assert n > 40


def test_designs_whose_y1_is_reordered_have_the_permuted_blocks_of_the_direct_computation(monkeypatch):
    """The families of a design with y1 not ascending are its twin's (y1 ascending) with rows and columns permuted;
    every member equals, expression for expression, the one computed directly for that design."""
    model = cacc2()
    exts = [extend(model, order, h) for h in (0, 1, 2) for order in [(4, 3, 2, 1), (3, 1, 4, 2), (2, 1, 4, 3)]]
    transform.clear_caches()
    via_twin = [list(selection_family(e)) + [min_norm(e)] for e in exts]
    assert all(transform._sorted_twin(e) is not None for e in exts)
    transform.clear_caches()
    monkeypatch.setattr(transform, "_sorted_twin", lambda ext: None)
    for e, members in zip(exts, via_twin):
        direct = list(selection_family(e)) + [min_norm(e)]
        assert len(direct) == len(members)
        for t, r in zip(members, direct):
            assert t.ext == r.ext
            _same(t, r)
    transform.clear_caches()


def test_general_T_blocks_equal_the_reference():
    ext = extend(cacc2(), (2, 1, 3, 4), 3)
    base = next(selection_family(ext))
    K = sp.Matrix(base.n1, ext.p, lambda i, j: sp.Rational(i - 2 * j, 7))
    t = general_T(base, K)
    _same(t, transform._blocks_reference(ext, t.T, t.Tinv, "general", ()))
    assert t.A11 == (base.A11 - K * base.A21).applyfunc(sp.cancel)


def test_a_T_with_a_float_takes_the_reference_path():
    """Floats are not exact: such a T goes to the reference products, which reject it as before (the
    float 1.0 of C_e T^-1 is not the exact 1 of [0 I])."""
    ext = extend(cacc2(), (2, 1, 3, 4), 3)
    base = next(selection_family(ext))
    K = sp.zeros(base.n1, ext.p)
    K[0, 0] = sp.Float(0.5)
    with pytest.raises(ModelError, match=r"C_e T\^-1 = \[0 I_p\]"):
        general_T(base, K)


def test_one_field_for_a_group_prints_each_entry_as_its_own_field():
    ext = extend(cacc2(), (2, 1, 3, 4), 3)
    for t in list(selection_family(ext))[:6] + [min_norm(ext)]:
        group = (t.A11, t.A21, t.E1, t.F1, t.F2)
        fast = assumptions._dms(*group)
        for M, dM in zip(group, fast):
            alone = assumptions._dms_constructed([M], list(M))[0]
            assert sp.srepr(dM.to_Matrix()) == sp.srepr(alone.to_Matrix())
        joint = assumptions._dms_constructed(list(group), [e for M in group for e in M])
        for dM, dJ in zip(fast, joint):
            assert dM.to_Matrix() == dJ.to_Matrix()


@pytest.mark.parametrize("model", [cacc2(), cacc2_no_accel()], ids=["cacc2", "cacc2_no_accel"])
def test_nullspace_basis_is_sympys(model):
    for ext in _designs(model):
        got = transform._nullspace(transform._dm_exact(ext.C_e)).to_Matrix()
        want = sp.Matrix(ext.C_e).nullspace()
        assert got == (sp.Matrix.hstack(*want) if want else sp.zeros(ext.n, 0))


def test_bareiss_determinant_is_exact():
    rng = random.Random(13)
    for _ in range(300):
        n = rng.randint(1, 6)
        rows = [[rng.randint(-3, 3) for _ in range(n)] for _ in range(n)]
        if rng.random() < 0.3:  # singular on purpose: a repeated row
            rows[-1] = list(rows[0])
        assert transform._bareiss_det([r[:] for r in rows]) == sp.Matrix(rows).det()


def test_generic_rank_matches_sympy_rank():
    a, b = sp.symbols("a b", positive=True)
    for M in (sp.Matrix([[a, 1], [a**2, a]]), sp.Matrix([[a, b], [1, 1 / a]]), sp.zeros(2, 3), sp.eye(3)):
        assert assumptions.generic_rank(M) == M.rank(simplify=True)


def test_numeric_blocks_memoised_by_entry_equal_matrix_evalf():
    """enumerate._num (entries memoised by (entry, values)) equals np.array(M.xreplace(vals).evalf(), float)
    bit for bit; other parameter values give other numbers (the memo is keyed by content)."""
    import numpy as np

    from platoon_smo.designer import enumerate as en
    from platoon_smo.designer.model import parameter_values
    from platoon_smo.designer.params import load_params

    model = cacc2()
    vals = parameter_values(model, load_params())
    other = {k: v * 2 for k, v in vals.items()}
    n = 0
    for ext in _designs(model, [(2, 1, 3, 4), (4, 3, 2, 1)]):
        for t in list(selection_family(ext))[:2] + [min_norm(ext)]:
            for M in (t.A11, t.E1, t.A21, t.F1, t.F2):
                want = np.array(M.xreplace(vals).evalf(), dtype=float).reshape(M.shape)
                got = en._num(M, vals)
                assert got.shape == want.shape and got.tobytes() == want.tobytes()
                want2 = np.array(M.xreplace(other).evalf(), dtype=float).reshape(M.shape)
                assert en._num(M, other).tobytes() == want2.tobytes()
                n += M.rows * M.cols
    assert n > 100
    sym = sorted(vals, key=str)[0]
    M = sp.ImmutableMatrix([[sym]])
    assert en._num(M, vals)[0, 0] != en._num(M, other)[0, 0]


def test_controllable_subspace_memoised_by_content():
    """assumptions.controllable_subspace is computed once per content of (A, B): the same basis and factors as
    the Krylov route, a fresh matrix on every call (editing it does not leak), another B another subspace."""
    a = sp.Symbol("a", positive=True)
    A = sp.Matrix([[-a, 1, 0], [0, -1, 0], [0, 0, 2]])
    for B, dim in ((sp.Matrix([0, 1, 0]), 2), (sp.Matrix([0, 0, 1]), 1), (sp.Matrix([[1, 0], [0, 0], [0, 1]]), 2)):
        dQ, factors = assumptions._controllable_dm(*assumptions._dms(A, B))
        Q, f = assumptions.controllable_subspace(A, B)
        assert Q == dQ.to_Matrix() and f == factors and Q.cols == dim
        Q[0, 0] = 12345
        f.append("x")
        Q2, f2 = assumptions.controllable_subspace(sp.ImmutableMatrix(A), B)
        assert Q2 == dQ.to_Matrix() and f2 == factors
    assert assumptions.controllable_subspace(A, sp.Matrix([0, 1, 0]))[0] != \
        assumptions.controllable_subspace(A, sp.Matrix([0, 0, 1]))[0]


def test_text_memoised_by_expression():
    """assumptions.text is str() memoised by expression: the same characters as str, other expressions other text."""
    a, b = sp.symbols("a b", positive=True)
    exprs = [-a / (a + b), -1 / a, sp.Integer(-3), (a - b) / 2, -a / (a + b)]
    for e in exprs:
        assert assumptions.text(e) == str(e)
    assert assumptions.text(-a / (a + b)) != assumptions.text(-b / (a + b))


@pytest.mark.parametrize("model", [cacc2(), cacc2_no_accel()], ids=lambda m: m.name)
def test_extended_system_assembled_from_entries_equals_the_matrix_algebra(model):
    """extended._extend (rows picked and scaled from the model's entries) against _extend_reference
    (T_y C, sp.diag, -A_f C_2) on every design: equal matrices, the same expressions (srepr) and the
    same internal domain (an all-zero c of the reference is EXRAW, not ZZ)."""
    from dataclasses import fields

    from platoon_smo.designer.extended import _extend, _extend_reference

    for h in range(model.p + 1):
        for order in permutations(range(1, model.p + 1)):
            fast, ref = _extend(model, order, h), _extend_reference(model, order, h)
            for f in fields(fast):
                a, b = getattr(fast, f.name), getattr(ref, f.name)
                if isinstance(b, sp.MatrixBase):
                    assert type(a) is type(b) and a.shape == b.shape and a == b, (order, h, f.name)
                    assert [sp.srepr(e) for e in a] == [sp.srepr(e) for e in b], (order, h, f.name)
                    assert a._rep.domain == b._rep.domain, (order, h, f.name)
                else:
                    assert a == b, (order, h, f.name)


def test_selections_cached_by_the_content_of_C_e():
    """transform._selections is keyed by C_e's content: equal content (fresh objects, designs that differ
    only in the order of y2) gives the same selections; another C_e gives its own; every entry is exact
    (CJ^-1 CJ = I over QQ)."""
    transform.clear_caches()
    m = cacc2()
    a, b = extend(m, (2, 1, 3, 4), 3), extend(m, (2, 4, 3, 1), 3)  # same y1 = (2,), y2 reordered
    assert a.C_e == b.C_e and a.C_e is not b.C_e
    sa = transform._selections(a.C_e)
    sb = transform._selections(sp.ImmutableMatrix(b.C_e.tolist()))
    assert sa == sb and transform._selections.cache_info().hits == 1
    c = extend(m, (1, 2, 3, 4), 3)  # y1 = (1,): another C_e
    sc = transform._selections(c.C_e)
    assert c.C_e != a.C_e and sc != sa
    other = sp.ImmutableMatrix([[2 * e for e in r] for r in a.C_e.tolist()])
    s2 = transform._selections(other)  # scaled C_e: same admissible sets, inverses halved
    assert [x[:2] for x in s2] == [x[:2] for x in sa] and s2 != sa
    dC = transform._dm_exact(a.C_e)
    for idx, rest, CJi, lower in sa:
        inv = DomainMatrix(dict(CJi), (a.p, a.p), dC.domain)
        assert inv * dC.extract(list(range(a.p)), list(rest)) == DomainMatrix.eye(a.p, dC.domain)
    # the members of the two designs are built from fresh copies: each equals the reference
    for ext in (a, b):
        for t in selection_family(ext):
            _same(t, transform._blocks_reference(ext, t.T, t.Tinv, t.family, t.witness))



def test_split_denominators_memoised_by_value():
    """transform._split memoises lcm(d, q) and d / q by the pair of polynomials: for matrices with
    other denominators (another content) the result is still N / d = M entry by entry with d the lcm,
    and a repeated call gives equal, freshly built matrices."""
    transform.clear_caches()
    m = cacc2()
    K = transform._field(m)
    syms = {str(g): g for g in K.symbols}
    tau, r = syms["tau_i"], syms["r_tau"]
    cases = [sp.Matrix([[1 / tau, 1], [2 / (tau * r), 0]]), sp.Matrix([[1 / r, 3 / tau], [0, 1 / (r + tau)]]),
             sp.Matrix([[1 / tau, 1], [2 / (tau * r), 0]])]
    out = []
    for M in cases:
        dM = transform._to_K(M, K)
        N, d = transform._split(dM, K)
        ring = K.field.ring
        lcm = ring.one
        for v in dM.to_sdm().values():
            for e in v.values():
                lcm = lcm.lcm(e.denom)
        assert d == lcm
        back = DomainMatrix({i: {j: K.field.new(v, d) for j, v in row.items()} for i, row in N.to_sdm().items()},
                            N.shape, K)
        assert back.to_Matrix() == M.applyfunc(sp.cancel)
        out.append((N, d))
    assert out[0][0] == out[2][0] and out[0][0] is not out[2][0] and out[0][1] == out[2][1]
    assert out[1][1] != out[0][1]


@pytest.mark.parametrize("model", [cacc2(), cacc2_no_accel()], ids=lambda m: m.name)
def test_restriction_to_the_controllable_subspace_equals_the_least_squares_form(model):
    """assumptions._restriction (Ac = Q_R^-1 (A Q)_R on independent rows R of Q) equals
    (Q^T Q)^-1 Q^T A Q element for element, for every pair (A11, E1) and (A11, F1) of every member."""
    pairs = {}
    for ext in _designs(model):
        for t in list(selection_family(ext)) + [min_norm(ext)]:
            for B in (t.E1, t.F1):
                pairs[(t.A11, B)] = None
    checked = 0
    for A, B in pairs:
        if A.rows == 0 or B.cols == 0:
            continue
        dA, dB = assumptions._dms(A, B)
        dQ, _ = assumptions._controllable_dm(dA, dB)
        if dQ.shape[1] == 0:
            continue
        fast, ref = assumptions._restriction(dA, dQ), assumptions._restriction_reference(dA, dQ)
        assert fast.domain == ref.domain and fast.shape == ref.shape
        for u_row, v_row in zip(fast.to_list(), ref.to_list()):
            for u, v in zip(u_row, v_row):
                assert (u.numer, u.denom) == (v.numer, v.denom)
        checked += 1
    assert checked > 5
