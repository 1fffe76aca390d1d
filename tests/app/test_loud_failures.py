"""Quiet failures made loud: failed checks on stderr, --version, mixtures and short recordings refused up front."""

from __future__ import annotations

import json
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest

from platoon_smo.cli import main
from platoon_smo.designer.params import default_params_path


def test_version_is_the_installed_distributions_and_exits_0():
    proc = subprocess.run([sys.executable, "-m", "platoon_smo", "--version"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"platoon-smo {metadata.version('platoon-smo')}"


def _said(capsys) -> list[str]:
    """stderr's lines but the progress lines (on a pipe, work beyond 10 s writes 'simulate: NN % ...')."""
    return [ln for ln in capsys.readouterr().err.strip().splitlines() if not ln.startswith("simulate: ")]


@pytest.fixture(scope="module")
def coarse(tmp_path_factory):
    """Table 1 at dt = 0.01 s and t_end = 16 s: the quantifiable scenario's estimates do not converge."""
    d = tmp_path_factory.mktemp("coarse")
    text = default_params_path().read_text()
    text = text.replace("dt = 1e-4 ", "dt = 0.01 ").replace("t_end = 60.0 ", "t_end = 16.0 ")
    assert "dt = 0.01 " in text and "t_end = 16.0 " in text
    (d / "params.toml").write_text(text)
    return d


@pytest.mark.slow
def test_a_failed_check_is_one_line_on_stderr_and_strict_exits_3(coarse, capsys):
    out = coarse / "out"
    args = ["simulate", "--params", str(coarse / "params.toml"), "--scenario", "quantifiable", "--healthy-seeds", "1",
            "--out", str(out)]
    assert main(args + ["--strict"]) == 3
    err = _said(capsys)
    failed = [k for k, c in json.loads((out / "sim_quantifiable.json").read_text())["checks"].items()
              if c["pass"] is False]
    assert "estimates_converge" in failed
    assert len(err) == 1 and err[0].startswith("platoon-smo simulate: warning: ")
    assert all(f"quantifiable: {k}" in err[0] for k in failed) and "exit status 3 (--strict)" in err[0]
    # without --strict: the same line, exit status 0 (a failed check is a finding; the outputs are complete)
    assert main(args) == 0
    err = _said(capsys)
    assert len(err) == 1 and "(--strict makes it 3)" in err[0]
    # another seed beside these files is refused before any work, naming the seed to pass (a run that rewrites
    # every file of the other seed replaces it: no mixture)
    other = ["simulate", "--params", str(coarse / "params.toml"), "--scenario", "healthy", "--healthy-seeds", "1",
             "--out", str(out), "--seed", "7"]
    assert main(other) == 2
    err = _said(capsys)
    assert len(err) == 1 and "made with seed 1" in err[0] and "this run uses seed 7" in err[0]
    assert "pass --seed 1, or choose another --out" in err[0]


def test_faults_too_short_for_a_case_is_refused_before_any_work_with_the_fix(tmp_path, capsys, monkeypatch):
    from platoon_smo.simulation import faults

    def no_work(*a, **kw):
        raise AssertionError("the fault driver was built before the length check")

    monkeypatch.setattr(faults, "build_rig", no_work)
    rc = main(["faults", "--t-end", "12", "--cases", "nan_v_5s", "--out", str(tmp_path / "f")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    # nan_v_5s: NaN from 10 s for 5 s, + 1 s latch check + the 0.65 s hold of option (a) = 16.65 s
    assert "--t-end 12 s is too short for 1 fault case(s) (nan_v_5s)" in err[0] and "pass --t-end 16.7" in err[0]
    assert not (tmp_path / "f").exists() or not any((tmp_path / "f").iterdir())


def test_run_from_a_directory_holding_nothing_is_fine_for_the_seed_check(tmp_path):
    from platoon_smo.common.manifest import refuse_other_seed

    refuse_other_seed(tmp_path, 7, ["sim_healthy.json"])  # no manifest: nothing to mix with
    assert not any(Path(tmp_path).iterdir())
