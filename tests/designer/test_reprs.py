"""Short reprs of the big result objects (at most MAX_REPR characters, no matrices)."""

import pytest

from platoon_smo.designer.numeric import numeric_design

#: longest acceptable repr (characters): a line of a traceback or a REPL answer
MAX_REPR = 200


@pytest.fixture(scope="module")
def nd(params):
    return numeric_design((2, 1, 3, 4), 3, params)


def test_numeric_design_repr_names_the_design_not_the_matrices(nd):
    r = repr(nd)
    assert len(r) <= MAX_REPR, r
    assert r.startswith("NumericDesign(order=(2, 1, 3, 4), h=3, family='selection'") and "array" not in r


@pytest.mark.parametrize("attr", ["ext", "transformed"])
def test_parts_of_a_design_have_short_reprs(nd, attr):
    r = repr(getattr(nd, attr))
    assert len(r) <= MAX_REPR and "order=(2, 1, 3, 4), h=3" in r and "Matrix" not in r, r


def test_design_space_and_design_result_reprs(space):
    r = repr(space)
    assert len(r) <= MAX_REPR and "designs=120" in r and "chosen=((2, 1, 3, 4), 3)" in r, r
    d = space.get((2, 1, 3, 4), 3)
    assert len(repr(d)) <= MAX_REPR and "all_three={'selection': True, 'min_norm': False}" in repr(d), repr(d)
    m = d.members["selection"][0]
    assert len(repr(m)) <= MAX_REPR and repr(m).startswith("MemberResult(family='selection'"), repr(m)


def test_order_h_n_p_come_from_the_extended_system(nd, space):
    d = space.get((2, 1, 3, 4), 3)
    for obj in (nd, d):
        assert (obj.order, obj.h, obj.n, obj.p) == (obj.ext.order, obj.ext.h, obj.ext.n, obj.ext.p) == \
            ((2, 1, 3, 4), 3, 9, 4)
