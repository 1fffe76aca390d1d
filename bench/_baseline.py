"""The code of another git revision, importable as ``platoon_smo`` beside the working tree's.

The benches time a new path beside the old one in one run: :func:`materialise`
exports a revision (``git archive``) and lays its folders out as the ``platoon_smo`` package,
following ``[tool.setuptools.package-dir]`` of that revision's pyproject.toml;
:func:`run_python` runs a snippet with either tree first on ``sys.path``.  Nothing is installed.
"""

from __future__ import annotations

import io
import os
import shutil
import subprocess
import sys
import tarfile
import tomllib
from pathlib import Path

__all__ = ["ROOT", "materialise", "rev_of", "run_python", "tree_env"]

ROOT = Path(__file__).resolve().parents[1]


def rev_of(rev: str) -> str:
    """The full commit id of ``rev`` in this repository."""
    return subprocess.run(["git", "rev-parse", "--verify", f"{rev}^{{commit}}"], cwd=ROOT, check=True,
                          capture_output=True, text=True).stdout.strip()


def _layout(src: Path, dest: Path) -> None:
    """Copy the folders of an exported tree ``src`` to ``dest`` as the import tree of its package-dir."""
    cfg = tomllib.loads((src / "pyproject.toml").read_text())
    pkg_dir = cfg["tool"]["setuptools"]["package-dir"]
    for pkg, folder in sorted(pkg_dir.items(), key=lambda kv: kv[0].count(".")):
        shutil.copytree(src / folder, dest.joinpath(*pkg.split(".")), dirs_exist_ok=True)


def materialise(rev: str, cache: Path) -> Path:
    """The directory to put first on sys.path to import revision ``rev`` as ``platoon_smo`` (cached)."""
    commit = rev_of(rev)
    dest = cache / commit[:12]
    if (dest / "platoon_smo" / "__init__.py").is_file():
        return dest
    tar = subprocess.run(["git", "archive", "--format=tar", commit], cwd=ROOT, check=True,
                         capture_output=True).stdout
    src = cache / f"{commit[:12]}.src"
    shutil.rmtree(src, ignore_errors=True)
    with tarfile.open(fileobj=io.BytesIO(tar)) as tf:
        tf.extractall(src, filter="data")
    tmp = cache / f"{commit[:12]}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    _layout(src, tmp)
    shutil.rmtree(dest, ignore_errors=True)
    tmp.rename(dest)
    return dest


def tree_env(path: Path | None) -> dict[str, str]:
    """The environment that imports ``platoon_smo`` from ``path`` (None: as installed)."""
    env = dict(os.environ)
    if path is not None:
        env["PYTHONPATH"] = str(path) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def run_python(code: str, path: Path | None, cwd: Path | None = None) -> str:
    """Run ``code`` in a fresh interpreter importing ``platoon_smo`` from ``path``; returns its stdout."""
    res = subprocess.run([sys.executable, "-c", code], env=tree_env(path), cwd=cwd, capture_output=True,
                         text=True)
    if res.returncode != 0:
        raise RuntimeError(f"benchmark snippet failed ({res.returncode}):\n{res.stderr[-2000:]}")
    return res.stdout
