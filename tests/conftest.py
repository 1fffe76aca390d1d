"""Shared fixtures: the enumeration is computed once per test session (it takes seconds)."""

import pytest

from platoon_smo.designer.enumerate import enumerate_designs
from platoon_smo.designer.model import cacc2, cacc2_no_accel
from platoon_smo.designer.params import load_params


@pytest.fixture(scope="session")
def params():
    """Table 1 as shipped."""
    return load_params()


@pytest.fixture(scope="session")
def space(params):
    """All 120 designs of the paper's model, cross-checked at Table 1's values."""
    return enumerate_designs(cacc2(), params, progress=False)


@pytest.fixture(scope="session")
def space_no_accel():
    """All 24 designs of car i without an acceleration sensor."""
    return enumerate_designs(cacc2_no_accel(), progress=False)


@pytest.fixture(scope="session")
def ctx(params, space):
    """platoon_smo.proofs.claims.Context on Table 1 reusing the session's design space (its general-T family and
    other caches are then computed once for all proofs tests)."""
    from platoon_smo.designer.model import model_for
    from platoon_smo.proofs.claims import Context
    from platoon_smo.proofs.numbering import paper_text

    return Context(params, model_for(params), paper_text(), design_space=space)


@pytest.fixture(scope="session")
def doc(ctx):
    """claims.json of Table 1 (platoon_smo.proofs.verify.verify_document), computed once per session."""
    from platoon_smo.proofs.verify import verify_document

    return verify_document(ctx, progress=False)


@pytest.fixture(scope="session")
def report_dir(tmp_path_factory):
    """One `platoon-smo report` (Table 1, two lanes) into a temporary directory, run once per session and
    read by the end-to-end test and the two-process verify test (tests/app/test_report_verify.py; with
    pytest-xdist's --dist loadfile they share one worker)."""
    from platoon_smo.cli import main

    out = tmp_path_factory.mktemp("report") / "r"
    assert main(["report", "--out", str(out)]) == 0
    return out
