"""The deploy bundle does not depend on the CPU's floating point.

OpenBLAS picks its kernels per CPU, so a constant computed with LAPACK or BLAS moves in its last bits from one
machine to another.  Here the bundle (the paper's T and option (b)'s stabilised T, with ``codegen.json``) is
generated twice in fresh processes: once as is, once with every LAPACK-backed call of numpy and scipy that the
package can reach replaced by one whose floating-point results are multiplied by (1 + 1e-13), a change far
larger than any kernel's (the harness: the ``lapack_perturbed`` fixture of tests/conftest.py).  Every file must
come out byte-identical: nothing that reaches the bundle may come from LAPACK.  (What ``@`` does through BLAS
cannot be patched; the README's reproducibility section says how that was checked with other OpenBLAS kernels.)
"""

from __future__ import annotations

from pathlib import Path

import pytest


def _generate(lapack_perturbed, out: Path, eps: float) -> None:
    out.mkdir()
    lapack_perturbed.run([["codegen", "--out", out / "paper"], ["codegen", "--out", out / "stabilised", "--deploy",
                                                                  "stabilised"]], eps)


def _files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def bundles(tmp_path_factory, lapack_perturbed):
    base = tmp_path_factory.mktemp("lapack")
    _generate(lapack_perturbed, base / "plain", 0.0)
    _generate(lapack_perturbed, base / "perturbed", lapack_perturbed.eps)
    return _files(base / "plain"), _files(base / "perturbed")


@pytest.mark.slow  # end-to-end runs: codegen of both deploy options in fresh interpreters, LAPACK perturbed
def test_every_file_of_both_bundles_is_byte_identical_with_lapack_perturbed(bundles):
    plain, perturbed = bundles
    assert sorted(plain) == sorted(perturbed)
    assert any(k.endswith("paper/smo_bundle/smo_generated.c") for k in plain)
    assert any(k.endswith("stabilised/smo_bundle/smo_design.h") for k in plain)
    differ = [k for k in plain if plain[k] != perturbed[k]]
    assert differ == [], f"files that depend on LAPACK's last bits: {differ}"


def test_the_perturbation_reaches_lapack(lapack_perturbed):
    """The harness really replaces the calls (a test that cannot fail would prove nothing)."""
    eps = lapack_perturbed.eps
    out = lapack_perturbed.probe("print(np.linalg.inv(np.array([[2.0]]))[0, 0], scipy.linalg.expm(np.zeros((1, 1)))[0, 0])",
                                 eps)
    inv, ex = (float(x) for x in out.split()[:2])
    assert inv == 0.5 * (1 + eps) and inv != 0.5
    assert ex == 1 + eps
