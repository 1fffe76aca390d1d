"""Shared fixtures: the enumeration once per test session (it takes seconds), the report once per test run, the
LAPACK perturbation harness."""

from pathlib import Path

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
def build_root(tmp_path_factory):
    """One cache of the compiled loops for the test process (simulation.driver's build cache: keyed by the bundle's
    files, the driver source, the compiler command and identity, and a library is loaded only after its sidecar
    verified it), so that a loop of the same design, dt and method is compiled once per process, not once per test
    module.  Tests of the cache itself (a planted library, a FIFO, an interrupted build) keep their own root."""
    return tmp_path_factory.getbasetemp() / "build_cache"


@pytest.fixture(scope="session", autouse=True)
def _one_build_cache(build_root):
    """$PLATOON_SMO_BUILD = :func:`build_root` for the whole session: the commands the tests run (simulate, faults,
    attack's re-simulation, report, campaign) build into it, never into the repository's build/simulation, and
    reuse what another test built.  A test that sets its own (monkeypatch.setenv) gets it back afterwards."""
    import os

    old = os.environ.get("PLATOON_SMO_BUILD")
    os.environ["PLATOON_SMO_BUILD"] = str(build_root)
    yield
    if old is None:
        os.environ.pop("PLATOON_SMO_BUILD", None)
    else:
        os.environ["PLATOON_SMO_BUILD"] = old


@pytest.fixture(scope="session")
def built_bundle(tmp_path_factory):
    """``build(dest, nd, targets, **write_bundle_kwargs)``: write the C bundle of ``nd`` into ``dest`` (as
    platoon_smo.codegen.bundle.write_bundle, whose summary it returns) and run ``make -s <targets>`` there.  A
    bundle whose files are byte for byte one built before in this process is not compiled again: its build is
    kept in a cache keyed by the files' SHA-256, ``make`` runs there (adding only the targets not yet made), and
    the whole directory is copied into ``dest`` with its timestamps, so a later ``make`` in ``dest`` finds it up
    to date.  Every caller gets its own copy (tests may change their bundle)."""
    import hashlib
    import shutil
    import subprocess

    from platoon_smo.codegen.bundle import write_bundle

    root = tmp_path_factory.getbasetemp() / "bundle_cache"

    def build(dest, nd, targets=(), **kwargs):
        dest = Path(dest)
        summary = write_bundle(nd, dest, **kwargs)
        h = hashlib.sha256()
        for f in sorted(p for p in dest.rglob("*") if p.is_file()):
            h.update(f.relative_to(dest).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
        cached = root / h.hexdigest()[:20]
        if not cached.is_dir():
            shutil.copytree(dest, cached)
        proc = subprocess.run(["make", "-s", "-C", str(cached), *targets], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        shutil.rmtree(dest)
        shutil.copytree(cached, dest)  # copy2: the timestamps too
        return summary

    return build


@pytest.fixture(scope="session")
def report_dir(tmp_path_factory):
    """One `platoon-smo report` (Table 1, two lanes) for the whole test run, read by every test that checks the
    report's files (the end-to-end comparison with reports/, the two-process verify test, the byte-for-byte
    simulate and fault-matrix tests).  With pytest-xdist the workers share it: the first to need it runs it under a
    file lock in the run's common temporary directory, the others wait and read it.  The committed campaigns
    (reports/campaign*/, which `report` does not make) are copied in first, as in reports/, so that faults.md and
    options.md quote them as the committed ones do."""
    import fcntl
    import os
    import shutil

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
            from platoon_smo.report import CAMPAIGN_DIRS

            for folder in CAMPAIGN_DIRS:  # the committed campaigns (options.md reads the realistic ones)
                campaign = Path(__file__).resolve().parents[1] / "reports" / folder
                if campaign.is_dir():
                    shutil.copytree(campaign, out / folder)
            assert main(["report", "--out", str(out)]) == 0
            done.write_text("ok\n")
    return out


#: relative change of every result of a perturbed LAPACK call (a kernel's own round-off is about 1e-16)
LAPACK_PERTURBATION = 1e-13
#: the LAPACK-backed calls of numpy and scipy the perturbation harness replaces (module attribute names; also every
#: name a platoon_smo module bound to one of them)
LAPACK_NUMPY_CALLS = ("pinv", "inv", "solve", "svd", "eig", "eigvals", "eigh", "eigvalsh", "lstsq", "matrix_power",
                      "qr", "norm", "det", "cholesky")
LAPACK_SCIPY_CALLS = ("expm", "schur", "orth", "null_space", "solve", "inv", "pinv", "svd", "eig", "eigvals", "qr",
                      "solve_continuous_lyapunov", "lstsq", "lu_factor", "lu_solve", "cholesky")

#: a fresh interpreter: argv[1] = eps, argv[2], argv[3] = the calls, argv[4] = JSON list of CLI argument lists run
#: in turn by platoon_smo.cli.main (exit status 0 each) after every listed call returns results times (1 + eps)
_LAPACK_HARNESS = r'''
import functools, importlib, json, pkgutil, sys
import numpy as np
import scipy.linalg

eps = float(sys.argv[1])
numpy_calls, scipy_calls = sys.argv[2].split(","), sys.argv[3].split(",")


def bump(x):
    if isinstance(x, np.ndarray) and x.dtype.kind in "fc":
        return x * (1 + eps)
    if isinstance(x, (float, np.floating)):
        return type(x)(x * (1 + eps))
    if isinstance(x, tuple):
        items = [bump(v) for v in x]
        return type(x)(*items) if hasattr(x, "_fields") else tuple(items)
    return x


def wrap(f):
    @functools.wraps(f)
    def g(*a, **k):
        return bump(f(*a, **k))
    return g


import platoon_smo
from platoon_smo import cli

if eps:
    for m in pkgutil.walk_packages(platoon_smo.__path__, "platoon_smo."):
        try:  # every module, so that every name bound by "from scipy.linalg import ..." is found
            importlib.import_module(m.name)
        except ImportError:  # an optional extra that is not installed
            pass
    swap = {}
    for mod, names in ((np.linalg, numpy_calls), (scipy.linalg, scipy_calls)):
        for n in names:
            f = getattr(mod, n)
            swap[id(f)] = w = wrap(f)
            setattr(mod, n, w)
    for name, mod in list(sys.modules.items()):
        if name.startswith("platoon_smo"):
            for k, v in list(vars(mod).items()):
                if id(v) in swap:
                    setattr(mod, k, swap[id(v)])
# PROBE
for argv in json.loads(sys.argv[4]):
    rc = cli.main(argv)
    if rc:
        sys.exit(rc)
'''


class LapackPerturbed:
    """Runs commands of the CLI in a fresh interpreter with every LAPACK-backed call of numpy and scipy that the
    package can reach replaced by one whose floating-point results are multiplied by (1 + eps)."""

    eps = LAPACK_PERTURBATION

    def _cmd(self, code: str, eps: float, argvs: list) -> list[str]:
        import json
        import sys

        return [sys.executable, "-c", code, repr(eps), ",".join(LAPACK_NUMPY_CALLS), ",".join(LAPACK_SCIPY_CALLS),
                json.dumps([[str(a) for a in argv] for argv in argvs])]

    def run(self, argvs: list, eps: float, env: dict | None = None, timeout: float = 1800) -> None:
        """Run each argument list of ``argvs`` through platoon_smo.cli.main (environment: os.environ updated by
        ``env``); every one must exit 0."""
        import os
        import subprocess

        r = subprocess.run(self._cmd(_LAPACK_HARNESS, eps, argvs), capture_output=True, text=True, timeout=timeout,
                           env={**os.environ, **(env or {})})
        assert r.returncode == 0, r.stderr[-3000:]

    def probe(self, code: str, eps: float) -> str:
        """The standard output of Python ``code`` run in the harness after the replacement (no command)."""
        import subprocess

        r = subprocess.run(self._cmd(_LAPACK_HARNESS.replace("# PROBE", code), eps, []), capture_output=True,
                           text=True, timeout=600)
        assert r.returncode == 0, r.stderr[-2000:]
        return r.stdout


@pytest.fixture(scope="session")
def lapack_perturbed():
    """:class:`LapackPerturbed`: the harness of the tests that nothing written depends on LAPACK's last bits."""
    return LapackPerturbed()
