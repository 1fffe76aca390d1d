"""The console script end to end: outputs, determinism, and exit status 2 on bad input."""

import json
import subprocess
import sys

import pytest

from platoon_smo.cli import main
from platoon_smo.designer.params import default_params_path


def run(*args):
    return subprocess.run([sys.executable, "-m", "platoon_smo.cli", *args], capture_output=True, text=True)


@pytest.mark.slow
def test_enumerate_end_to_end_is_deterministic(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["enumerate", "--out", str(a)]) == 0
    assert main(["enumerate", "--out", str(b)]) == 0
    ja, jb = (a / "design_space.json").read_bytes(), (b / "design_space.json").read_bytes()
    assert ja == jb
    doc = json.loads(ja)
    assert len(doc["designs"]) == 120 and doc["chosen"]["order"] == [2, 1, 3, 4] and doc["chosen"]["h"] == 3
    assert (a / "design_space.md").read_text().startswith("# Design space")
    assert not list(a.glob(".*.tmp"))  # atomic writes leave no temporaries


def test_bad_params_exit_2_and_write_nothing(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(default_params_path().read_text().replace("tau = 0.1 ", "tau = -1.0 "))
    out = tmp_path / "out"
    r = run("enumerate", "--params", str(bad), "--out", str(out))
    assert r.returncode == 2
    assert "[vehicle].tau must be > 0; got -1.0" in r.stderr
    assert not out.exists()


def test_missing_params_file_exit_2(tmp_path):
    r = run("enumerate", "--params", str(tmp_path / "none.toml"), "--out", str(tmp_path))
    assert r.returncode == 2 and "cannot read parameter file" in r.stderr


def test_unknown_subcommand_exit_2():
    r = run("frobnicate")
    assert r.returncode == 2 and "invalid choice" in r.stderr


def test_help_lists_enumerate():
    r = run("--help")
    assert r.returncode == 0 and "enumerate" in r.stdout


def test_every_data_file_of_the_packages_ships_in_the_wheel():
    """A file the code reads at run time (C templates, the driver, Table 1, the paper) must be package data."""
    import fnmatch
    import tomllib
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    setup = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
    data, dirs = setup["package-data"], setup["package-dir"]
    missing = []
    for pkg, folder in dirs.items():
        for f in (root / folder).rglob("*"):
            if f.is_dir() or f.suffix in (".py", ".pyc") or "__pycache__" in f.parts:
                continue
            rel = f.relative_to(root / folder).as_posix()
            owner = next((q for q, d in dirs.items() if q != pkg and q.startswith(pkg + ".")
                          and f.is_relative_to(root / d)), None)
            if owner is None and not any(fnmatch.fnmatch(rel, g) for g in data.get(pkg, [])):
                missing.append(f"{folder}/{rel}")
    assert not missing, f"not in [tool.setuptools.package-data]: {missing}"


def test_out_that_is_a_file_exits_2(tmp_path, capsys):
    f = tmp_path / "a_file"
    f.write_text("keep me")
    assert main(["codegen", "--out", str(f)]) == 2
    assert "--out must be a directory" in capsys.readouterr().err
    assert f.read_text() == "keep me"
