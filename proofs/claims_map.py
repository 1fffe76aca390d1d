"""The README's map of the claims: paper number | label | module | tests | errata | the code that applies it.

Generated from the registry (:data:`platoon_smo.proofs.claims.MODULES`), each claim module's ``LABEL``,
``ERRATA`` and ``APPLIED_IN``, the compiled numbers of the paper (:func:`platoon_smo.proofs.numbering.label_number`)
and the test files that import each module (read with :mod:`ast`).  It is written into README.md between
:data:`BEGIN` and :data:`END`; a test fails when the README's copy is stale.  Regenerate with::

    python -m platoon_smo.proofs.claims_map README.md
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

from .claims import modules
from .numbering import label_number, paper_text

__all__ = ["BEGIN", "END", "claims_map", "claim_tests", "readme_section", "write_readme", "main"]

#: the markers of the generated section in README.md
BEGIN, END = "<!-- claims-map -->", "<!-- /claims-map -->"

_PACKAGE = "platoon_smo.proofs.claims"


def _imported_claims(path: Path) -> set[str]:
    """Names of the claim modules a test file imports (any import form)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.ImportFrom) and node.module == _PACKAGE:
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith(_PACKAGE + "."):
            found.add(node.module.split(".")[3])
        elif isinstance(node, ast.Import):
            found |= {a.name.split(".")[3] for a in node.names if a.name.startswith(_PACKAGE + ".")}
    return found


def claim_tests(root: Path) -> dict[str, list[str]]:
    """{claim module name: [test files (relative to ``root``) that import it]}, from ``root/tests``."""
    out: dict[str, list[str]] = {}
    for f in sorted((Path(root) / "tests").rglob("test_*.py")):
        for name in _imported_claims(f):
            out.setdefault(name, []).append(f.relative_to(root).as_posix())
    return out


def claims_map(root: Path, tex: str | None = None) -> str:
    """The Markdown table of every registered claim (see the module docstring); ``root`` is the repository."""
    tex = paper_text() if tex is None else tex
    tests = claim_tests(root)
    rows = ["| paper | label | module | tests | errata | applied in |", "|---|---|---|---|---|---|"]
    for mod in modules():
        name = mod.__name__.rsplit(".", 1)[1]
        path = f"proofs/claims/{name}.py"
        test = "<br>".join(f"[{Path(t).name}]({t})" for t in tests.get(name, [])) or "none"
        errata = "<br>".join(f"`{e}`" for e in getattr(mod, "ERRATA", ())) or "none"
        applied = "<br>".join(f"[{f}]({f}) `{n}`" for f, n in getattr(mod, "APPLIED_IN", ())) or "none"
        rows.append(f"| {label_number(tex, mod.LABEL)} | `{mod.LABEL}` | [{path}]({path}) | {test} | {errata} | "
                    f"{applied} |")
    return "\n".join(rows) + "\n"


def readme_section(readme: str) -> str:
    """The text between :data:`BEGIN` and :data:`END` (without the markers' lines).

    Raises
    ------
    ValueError
        If the markers are missing or out of order.
    """
    i, j = readme.find(BEGIN + "\n"), readme.find(END)
    if i < 0 or j < i:
        raise ValueError(f"README must contain {BEGIN!r} and then {END!r}, each on its own line")
    return readme[i + len(BEGIN) + 1:j]


def write_readme(path: Path, root: Path | None = None) -> bool:
    """Replace the section of the README at ``path`` by :func:`claims_map`; True if it changed."""
    from platoon_smo.common.io import atomic_write_text

    path = Path(path)
    text = path.read_text(encoding="utf-8")
    old = readme_section(text)
    new = claims_map(Path(root) if root is not None else path.parent)
    if old == new:
        return False
    i = text.find(BEGIN + "\n") + len(BEGIN) + 1
    atomic_write_text(path, text[:i] + new + text[i + len(old):])
    return True


def main(argv: list[str] | None = None) -> int:
    """``python -m platoon_smo.proofs.claims_map README.md``: regenerate the map (exit 2 on a bad README)."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m platoon_smo.proofs.claims_map README.md", file=sys.stderr)
        return 2
    try:
        changed = write_readme(Path(argv[0]))
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{argv[0]}: claims map {'updated' if changed else 'already current'}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
