"""Every docstring example of the installed package runs (python-control's doctest habit).

The facade ``platoon_smo`` promises one runnable example per entry; the library modules' examples
(textbook cases of the rank and final-value helpers, the rounding rule) run too.
"""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import platoon_smo


def _modules():
    yield "platoon_smo"
    for info in pkgutil.walk_packages(platoon_smo.__path__, "platoon_smo."):
        yield info.name
    for sub in ("common", "designer", "proofs", "codegen", "simulation", "attack"):
        pkg = importlib.import_module(f"platoon_smo.{sub}")
        yield pkg.__name__
        for info in pkgutil.walk_packages(pkg.__path__, f"{pkg.__name__}."):
            yield info.name


MODULES = sorted(set(_modules()) - {"platoon_smo.__main__"})


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name):
    mod = importlib.import_module(name)
    res = doctest.testmod(mod, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert res.failed == 0, f"{res.failed} of {res.attempted} examples of {name} failed (run with -s to see)"


def test_the_facade_has_an_example_per_entry():
    for name in platoon_smo.__all__:
        if name.startswith("__"):
            continue
        doc = getattr(platoon_smo, name).__doc__ or ""
        assert ">>>" in doc and "Parameters" in doc and "Returns" in doc, name


def test_import_is_lazy():
    """``import platoon_smo`` and the CLI parser load none of the heavy stacks."""
    import subprocess
    import sys

    code = ("import sys, platoon_smo, platoon_smo.cli as c; c.build_parser(set()); "
            "print(sorted(m for m in ('numpy', 'sympy', 'casadi', 'cvxpy', 'scipy', 'matplotlib') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out
