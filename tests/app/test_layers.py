"""The one-way data flow: a module imports its own layer and the ones below, never the ones above.

common (0) -> designer (1) -> proofs (2) -> codegen (3) -> simulation (4) -> attack (5) -> campaign (6)
-> the top (7: the facade ``platoon_smo``, the CLI and ``report``).  Imports are read from the source with
:mod:`ast`, including the ones inside functions (lazy imports count the same).
"""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SETUP = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]

#: subpackage -> layer; anything else under platoon_smo is the top layer
LAYERS = {"common": 0, "designer": 1, "proofs": 2, "codegen": 3, "simulation": 4, "attack": 5, "campaign": 6}
TOP = 7
#: the generic names the installed package must never claim
BARE = {"designer", "proofs", "codegen", "simulation", "attack", "campaign", "common", "app"}


def layer_of(module: str) -> int | None:
    """The layer of a dotted module name inside platoon_smo; None outside the package."""
    parts = module.split(".")
    if parts[0] != "platoon_smo":
        return None
    return LAYERS.get(parts[1], TOP) if len(parts) > 1 else TOP


def _sources():
    for pkg, folder in SETUP["package-dir"].items():
        base = ROOT / folder
        for f in sorted(base.glob("*.py")):
            name = pkg if f.stem == "__init__" else f"{pkg}.{f.stem}"
            yield name, f


def _imports(module: str, path: Path):
    """(imported module, line) for every import statement, relative ones resolved."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module if path.stem == "__init__" else module.rsplit(".", 1)[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            yield target, node.lineno
            if node.module is None or node.level == 0:  # "from pkg import submodule"
                for a in node.names:
                    yield f"{target}.{a.name}", node.lineno


SOURCES = list(_sources())


def test_every_layer_folder_is_mapped():
    mapped = set(SETUP["package-dir"])
    for sub in LAYERS:
        assert f"platoon_smo.{sub}" in mapped, sub
    assert set(SETUP["packages"]) == mapped


@pytest.mark.parametrize("module,path", SOURCES, ids=[m for m, _ in SOURCES])
def test_no_upward_import(module, path):
    own = layer_of(module)
    bad = []
    for target, line in _imports(module, path):
        top = target.split(".")[0]
        if top in BARE:
            bad.append(f"{path.name}:{line} imports the bare name {target!r} (use platoon_smo.{target})")
            continue
        lt = layer_of(target)
        if lt is not None and lt > own and not (module == "platoon_smo" and lt == TOP):
            bad.append(f"{path.name}:{line}: layer {own} ({module}) imports layer {lt} ({target})")
    assert not bad, "\n".join(bad)


def test_common_imports_no_other_layer():
    """common is below every layer: none of its modules imports designer, ..., the CLI (lazily or not)."""
    common = [(m, p) for m, p in SOURCES if layer_of(m) == 0]
    assert len(common) >= 10
    up = [(m, t) for m, p in common for t, _ in _imports(m, p) if (layer_of(t) or 0) > 0]
    assert not up, up


def test_layer_of_examples():
    assert layer_of("platoon_smo.common.errors") == 0
    assert layer_of("platoon_smo.attack.program") == 5
    assert layer_of("platoon_smo.cli") == TOP
    assert layer_of("numpy") is None


def test_the_checker_catches_an_upward_import(tmp_path):
    """The test can fail: a designer module that imports the simulation layer is reported."""
    f = tmp_path / "bad.py"
    f.write_text("def g():\n    from platoon_smo.simulation.run import simulate\n")
    found = [(t, layer_of(t)) for t, _ in _imports("platoon_smo.designer.bad", f)]
    assert ("platoon_smo.simulation.run", 4) in found


def test_tests_mirror_the_layout():
    """tests/<layer>/ for each layer folder, and no test file left at the top of tests/."""
    tests = ROOT / "tests"
    for sub in LAYERS:
        assert (tests / sub).is_dir(), sub
    assert not sorted(p.name for p in tests.glob("test_*.py"))
