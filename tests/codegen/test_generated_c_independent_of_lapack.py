"""The deploy bundle does not depend on the CPU's floating point.

OpenBLAS picks its kernels per CPU, so a constant computed with LAPACK or BLAS moves in its last bits from one
machine to another.  Here the bundle (the paper's T and option (b)'s stabilised T, with ``codegen.json``) is
generated twice in fresh processes: once as is, once with every LAPACK-backed call of numpy and scipy that the
package can reach replaced by one whose floating-point results are multiplied by (1 + PERTURBATION), a change far
larger than any kernel's.  Every file must come out byte-identical: nothing that reaches the bundle may come from
LAPACK.  (What ``@`` does through BLAS cannot be patched; the README's reproducibility section says how that was
checked with other OpenBLAS kernels.)
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

#: relative change of every result of a perturbed LAPACK call (a kernel's own round-off is about 1e-16)
PERTURBATION = 1e-13

#: the calls replaced (module attribute names; also every name a platoon_smo module bound to one of them)
NUMPY_CALLS = ("pinv", "inv", "solve", "svd", "eig", "eigvals", "eigh", "eigvalsh", "lstsq", "matrix_power", "qr",
               "norm", "det", "cholesky")
SCIPY_CALLS = ("expm", "schur", "orth", "null_space", "solve", "inv", "pinv", "svd", "eig", "eigvals", "qr",
               "solve_continuous_lyapunov", "lstsq", "lu_factor", "lu_solve", "cholesky")

_HARNESS = r'''
import functools, importlib, pkgutil, sys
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
for out, extra in ((sys.argv[4], []), (sys.argv[5], ["--deploy", "stabilised"])):
    rc = cli.main(["codegen", "--out", out, *extra])
    if rc:
        sys.exit(rc)
'''


def _generate(out: Path, eps: float) -> None:
    out.mkdir()
    r = subprocess.run([sys.executable, "-c", _HARNESS, repr(eps), ",".join(NUMPY_CALLS), ",".join(SCIPY_CALLS),
                        str(out / "paper"), str(out / "stabilised")], capture_output=True, text=True, timeout=1800)
    assert r.returncode == 0, r.stderr[-3000:]


def _files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def bundles(tmp_path_factory):
    base = tmp_path_factory.mktemp("lapack")
    _generate(base / "plain", 0.0)
    _generate(base / "perturbed", PERTURBATION)
    return _files(base / "plain"), _files(base / "perturbed")


def test_every_file_of_both_bundles_is_byte_identical_with_lapack_perturbed(bundles):
    plain, perturbed = bundles
    assert sorted(plain) == sorted(perturbed)
    assert any(k.endswith("paper/smo_bundle/smo_generated.c") for k in plain)
    assert any(k.endswith("stabilised/smo_bundle/smo_design.h") for k in plain)
    differ = [k for k in plain if plain[k] != perturbed[k]]
    assert differ == [], f"files that depend on LAPACK's last bits: {differ}"


def test_the_perturbation_reaches_lapack():
    """The harness really replaces the calls (a test that cannot fail would prove nothing)."""
    code = _HARNESS.split("for out, extra")[0] + (
        "print(np.linalg.inv(np.array([[2.0]]))[0, 0], scipy.linalg.expm(np.zeros((1, 1)))[0, 0])\n")
    r = subprocess.run([sys.executable, "-c", code, repr(PERTURBATION), ",".join(NUMPY_CALLS), ",".join(SCIPY_CALLS)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    inv, ex = (float(x) for x in r.stdout.split()[:2])
    assert inv == 0.5 * (1 + PERTURBATION) and inv != 0.5
    assert ex == 1 + PERTURBATION
