"""The C API does not zero smo_output before the step: the generated step must write every output entry."""

import casadi as ca
import pytest

from platoon_smo.codegen import bundle
from platoon_smo.common.errors import ModelError
from platoon_smo.designer.numeric import numeric_design


@pytest.fixture(scope="module")
def nd():
    return numeric_design()


def test_the_shipped_step_has_dense_outputs(nd):
    from platoon_smo.codegen.observer import build_functions

    step = bundle.c_functions(build_functions(nd, 1e-4, "rk4", c_form=True))["smo_gen_step"]
    assert all(step.sparsity_out(i).is_dense() for i in range(step.n_out()))


def test_a_step_with_a_sparse_output_is_refused(nd, monkeypatch):
    from platoon_smo.codegen.observer import build_functions

    funcs = build_functions(nd, 1e-4, "rk4", c_form=True)
    real = bundle.split_parametric

    def sparse_split(f):
        step, pre = real(f)
        x = [ca.SX.sym(step.name_in(i), step.sparsity_in(i)) for i in range(step.n_in())]
        outs = list(step(*x))
        outs[0] = ca.SX(ca.Sparsity.triplet(outs[0].numel(), 1, [0], [0]), outs[0][0])  # one structural nonzero
        return ca.Function(step.name(), x, outs, step.name_in(), step.name_out()), pre

    monkeypatch.setattr(bundle, "split_parametric", sparse_split)
    with pytest.raises(ModelError, match=r"sparse outputs \['s_next'\]"):
        bundle.c_functions(funcs)


def test_the_binding_default_rows_are_the_bundle_rows():
    """codegen.binding falls back to its own row count when design.json does not say: it must be the bundle's."""
    from platoon_smo.codegen import binding

    assert binding._EXP_ROWS == bundle.EXP_ROWS
