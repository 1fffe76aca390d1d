"""No hand-written function is longer than MAX_LINES lines: every tracked .py file, and the C of the bundle,
the simulation and the fuzzers.

A Python function's length runs from its ``def`` line to its last line (by ast, docstring included,
decorators not); a C function's from the line of its name to its closing brace.  Generated code (the bundle's
``smo_generated.c``, the committed reports/) is not scanned.  A function too long is split into named helpers;
a long data table moves to a module-level constant.
"""

import ast
import functools
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

#: the longest function allowed, in lines
MAX_LINES = 80

#: the hand-written C: the bundle's API, the simulation's drivers, the fuzzers
C_GLOBS = ("codegen/c/*.c", "simulation/*.c", "tests/fuzz/*.c")

#: C files written by a generator (the bundle's CasADi code), never scanned
GENERATED_C = {"smo_generated.c"}

#: (file, function) still being split by their owner; empty this set as they are cleared
PENDING_SPLIT: set[tuple[str, str]] = set()


def long_python_functions(source: str, max_lines: int = MAX_LINES) -> list[tuple[str, int, int]]:
    """(qualified name, line of its def, length) of every function or method of ``source`` over ``max_lines``."""
    out = []

    def visit(node, prefix):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                name = f"{prefix}{child.name}"
                if not isinstance(child, ast.ClassDef):
                    length = child.end_lineno - child.lineno + 1
                    if length > max_lines:
                        out.append((name, child.lineno, length))
                visit(child, f"{name}.")
            else:
                visit(child, prefix)

    visit(ast.parse(source), "")
    return out


def _blank_c(source: str) -> str:
    """``source`` with comments, string and character literals and preprocessor lines blanked (newlines kept)."""
    blank = lambda m: re.sub(r"[^\n]", " ", m.group(0))  # noqa: E731
    token = re.compile(r'//[^\n]*|/\*.*?\*/|"(?:\\.|[^"\\\n])*"|\'(?:\\.|[^\'\\\n])*\'|^[ \t]*#(?:\\\n|[^\n])*',
                       re.DOTALL | re.MULTILINE)
    return token.sub(blank, source)


def long_c_functions(source: str, max_lines: int = MAX_LINES) -> list[tuple[str, int, int]]:
    """(name, line of its name, length) of every C function definition of ``source`` over ``max_lines``.

    A definition is a brace at file level right after a closing parenthesis; its name is the identifier before
    the matching opening one.  Braces of structs, enums and initialisers at file level follow no parenthesis.
    """
    code = _blank_c(source)
    out, depth, start = [], 0, None
    for i, ch in enumerate(code):
        if ch == "{":
            if depth == 0:
                start = _c_function_start(code, i)
            depth += 1
        elif ch == "}":
            depth -= 1
            if depth == 0 and start is not None:
                name, line = start
                length = code.count("\n", 0, i) + 1 - line + 1
                if length > max_lines:
                    out.append((name, line, length))
                start = None
    return out


def _c_function_start(code: str, brace: int) -> tuple[str, int] | None:
    """(name, line) of the function whose body opens at ``brace``, or None when the brace opens no function."""
    before = code[:brace].rstrip()
    if not before.endswith(")"):
        return None
    k, depth = len(before) - 1, 0
    while k >= 0:
        depth += {")": 1, "(": -1}.get(before[k], 0)
        if depth == 0:
            break
        k -= 1
    m = re.search(r"([A-Za-z_]\w*)\s*$", before[:k])
    return None if m is None else (m.group(1), before.count("\n", 0, m.start(1)) + 1)


def _tracked(*patterns: str) -> list[str]:
    """The tracked files matching ``patterns``, relative to the repository root (skips without git)."""
    git = shutil.which("git")
    if not git or not (ROOT / ".git").exists():
        pytest.skip("git or the checkout's .git is missing: the tracked files cannot be listed")
    r = subprocess.run([git, "ls-files", "-z", "--", *patterns], capture_output=True, cwd=ROOT)
    if r.returncode != 0:
        pytest.skip(f"git ls-files failed: {r.stderr.decode(errors='replace').strip()}")
    return sorted(p for p in r.stdout.decode().split("\0") if p and (ROOT / p).is_file())


@functools.lru_cache(maxsize=1)
def _python_hits() -> tuple[tuple[str, str, int, int], ...]:
    """(file, function, line, length) of every tracked Python function over MAX_LINES."""
    return tuple((rel, name, line, n) for rel in _tracked("*.py")
                 for name, line, n in long_python_functions((ROOT / rel).read_text(encoding="utf-8")))


def _report(hits) -> str:
    """One line per function too long."""
    return "\n".join(f"{rel}:{line}: {name} is {n} lines (at most {MAX_LINES})" for rel, name, line, n in hits)


_LONG_BODY = "".join(f"    x{k} = {k}\n" for k in range(MAX_LINES))


def test_the_python_checker_finds_a_function_one_line_too_long_and_passes_one_at_the_limit():
    at_limit = "def short():\n" + _LONG_BODY[: _LONG_BODY.rindex("    x")]  # def + MAX_LINES - 1 body lines
    too_long = "class K:\n    def long(self):\n" + "".join("    " + ln + "\n" for ln in _LONG_BODY.splitlines())
    nested = "def outer():\n    def inner():\n" + "".join("    " + ln + "\n" for ln in _LONG_BODY.splitlines())
    assert long_python_functions(at_limit) == []
    assert long_python_functions(too_long) == [("K.long", 2, MAX_LINES + 1)]
    assert long_python_functions(nested) == [("outer", 1, MAX_LINES + 2), ("outer.inner", 2, MAX_LINES + 1)]
    assert long_python_functions("async def a():\n" + _LONG_BODY) == [("a", 1, MAX_LINES + 1)]


def test_the_c_checker_counts_function_bodies_and_ignores_braces_in_comments_strings_and_tables():
    body = "".join(f"    x += {k};\n" for k in range(MAX_LINES - 1))
    source = ("#include <stdio.h>\n#define BLOCK { 1, 2 }\n"
              "static const int table[] = {\n" + "".join("    1,\n" for _ in range(100)) + "};\n"
              "typedef struct {\n" + "".join(f"    int f{k};\n" for k in range(100)) + "} big;\n"
              "/* { an open brace in a comment */\n"
              "static int\nlong_one(int a,\n         int b) {\n    const char *s = \"}\"; char c = '{';\n"
              + body + "}\n"
              "int short_one(void) { return 0; }\n")
    assert long_c_functions(source) == [("long_one", 209, MAX_LINES + 3)]
    assert long_c_functions(source, MAX_LINES + 3) == []
    assert long_c_functions("int f(void)\n{\n" + body + "}\n") == [("f", 1, MAX_LINES + 2)]


def test_the_c_scan_finds_the_functions_of_a_tracked_file():
    """The scan of the real C is not vacuous: it sees smo_api.c's functions (a few tens of lines at least)."""
    source = (ROOT / "codegen/c/smo_api.c").read_text(encoding="utf-8")
    assert len(long_c_functions(source, 20)) >= 3


def test_no_python_function_is_longer_than_max_lines():
    hits = [h for h in _python_hits() if (h[0], h[1]) not in PENDING_SPLIT]
    assert not hits, "split these functions into named helpers (a long table: a module constant):\n" + _report(hits)


def test_the_pending_functions_are_still_too_long():
    """Every entry of PENDING_SPLIT is a function over MAX_LINES: once split, it leaves the set."""
    long_ones = {(h[0], h[1]) for h in _python_hits()}
    assert PENDING_SPLIT <= long_ones, f"remove from PENDING_SPLIT: {sorted(PENDING_SPLIT - long_ones)}"


def test_no_hand_written_c_function_is_longer_than_max_lines():
    files = [f for f in _tracked(*C_GLOBS) if Path(f).name not in GENERATED_C]
    assert len(files) >= 8, f"found only {files}"
    hits = [(rel, name, line, n) for rel in files
            for name, line, n in long_c_functions((ROOT / rel).read_text(encoding="utf-8"))]
    assert not hits, "split these C functions into static helpers:\n" + _report(hits)
