"""The files of ``platoon-smo attack`` do not depend on the CPU's floating point.

The attack programs are degenerate LPs: a last-bit change of their data (the ZOH discretisation, the model's
products, the healthy run) can move the optimal point the solver returns, and with it every written digit.  Here
``attack --class all`` on a short window runs in fresh processes, and every file, the manifest included, must come
out byte-identical:

* without the re-simulation, once as is and once with every LAPACK-backed call of numpy and scipy that the package
  can reach returning results times (1 + 1e-13) (the ``lapack_perturbed`` fixture of tests/conftest.py) *and*
  another OpenBLAS kernel for what ``@`` does through BLAS (``OPENBLAS_CORETYPE=Nehalem``: no FMA, other blockings
  than a newer CPU's kernel; ignored by a numpy without OpenBLAS);
* with the re-simulation in the compiled loop, once as is and once under the other OpenBLAS kernel.  LAPACK is
  not perturbed here: the loop's plant is the simulation layer's (``simulation.plant.zoh``, scipy's expm), and
  the hand-crafted attacks are sized there (``simulation.scenarios``, numpy.linalg); the sliding mode turns a
  1e-13 change of those into changes in the fourth digit of the re-simulated margins.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

#: a short attack window [s] (the report's is 20 s): every class still crashes within it
WINDOW = "4"
#: the OpenBLAS kernel of the second run
CORETYPE = "Nehalem"


def _files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _runs(tmp_path_factory, lapack_perturbed, deploy: str, resim: bool) -> tuple[dict, dict]:
    """The files of the plain run and of the other one (other kernel; LAPACK perturbed without the re-simulation)."""
    base = tmp_path_factory.mktemp(f"attack_lapack_{deploy}")
    env = {"PLATOON_SMO_BUILD": os.environ["PLATOON_SMO_BUILD"]}  # the session's C loops (tests/conftest.py)
    argv = ["attack", "--class", "all", "--window", WINDOW, "--jobs", "1", "--deploy", deploy]
    argv += [] if resim else ["--no-resim"]
    lapack_perturbed.run([argv + ["--out", base / "plain"]], 0.0, env=env)
    lapack_perturbed.run([argv + ["--out", base / "other"]], 0.0 if resim else lapack_perturbed.eps,
                         env={**env, "OPENBLAS_CORETYPE": CORETYPE})
    return _files(base / "plain"), _files(base / "other")


def _check(plain: dict, other: dict, resim: bool) -> None:
    assert sorted(plain) == sorted(other)
    for cls in ("quantifiable", "stealthy", "nonstealthy"):  # every class solved (and re-simulated)
        assert {f"attack_{cls}.json", f"attack_{cls}.csv"} <= set(plain)
        assert (f"attack_{cls}_resim.csv" in plain) == resim
    assert {"attack_summary.json", "attack_summary.md", "manifest.json"} <= set(plain)
    differ = [k for k in plain if plain[k] != other[k]]
    assert differ == [], f"files that depend on LAPACK's or BLAS's last bits: {differ}"


@pytest.mark.parametrize("deploy", ["paper", pytest.param("stabilised", marks=pytest.mark.slow)])
def test_attack_files_are_byte_identical_with_lapack_perturbed_and_another_blas_kernel(
        tmp_path_factory, lapack_perturbed, deploy):
    _check(*_runs(tmp_path_factory, lapack_perturbed, deploy, resim=False), resim=False)


@pytest.mark.slow  # the compiled loop: the build, and the hand-crafted attacks over the whole simulation horizon
@pytest.mark.parametrize("deploy", ["paper", "stabilised"])
def test_resimulated_attack_files_are_byte_identical_under_another_blas_kernel(tmp_path_factory, lapack_perturbed,
                                                                               deploy):
    _check(*_runs(tmp_path_factory, lapack_perturbed, deploy, resim=True), resim=True)
