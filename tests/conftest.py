"""Shared fixtures: the enumeration once per test session (it takes seconds), the report once per test run."""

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
    """One `platoon-smo report` (Table 1, two lanes) for the whole test run, read by every test that checks the
    report's files (the end-to-end comparison with reports/, the two-process verify test, the byte-for-byte
    simulate and fault-matrix tests).  With pytest-xdist the workers share it: the first to need it runs it under a
    file lock in the run's common temporary directory, the others wait and read it.  The committed campaign
    (reports/campaign/, which `report` does not make) is copied in first, as in reports/, so that faults.md quotes
    it as the committed one does."""
    import fcntl
    import os
    import shutil
    from pathlib import Path

    from platoon_smo.cli import main

    base = tmp_path_factory.getbasetemp()
    shared = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    out = shared / "shared_report" / "r"
    out.parent.mkdir(parents=True, exist_ok=True)
    done = out.parent / "done"
    with open(out.parent / "lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        if not done.exists():
            shutil.rmtree(out, ignore_errors=True)
            campaign = Path(__file__).resolve().parents[1] / "reports" / "campaign"
            if campaign.is_dir():
                shutil.copytree(campaign, out / "campaign")
            assert main(["report", "--out", str(out)]) == 0
            done.write_text("ok\n")
    return out
