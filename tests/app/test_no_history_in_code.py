"""Code describes itself as it is: no tracked .py, .c or .h file refers to a tracker number.

A reference is the word issue (or issues, any case) followed by a number, with or without a space, a
hyphen, an underscore or a hash sign between them.  The history behind a change belongs in CHANGELOG.md.
"""

import re
import shutil
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

#: an issue-number reference, e.g. the word followed by " 9", "-9", "_9", "9" or " #9"
REFERENCE = re.compile(r"\bissues?[ _-]?#?[0-9]", re.IGNORECASE)

#: files whose references are still being rewritten by their owner; empty this set as they are cleared
PENDING_REWRITE: set[str] = set()

#: folders never scanned when the tree is not a git checkout (generated or installed files)
_UNTRACKED = {".git", "build", "dist", ".venv", "venv", "__pycache__", ".pytest_cache", ".ruff_cache"}


def _source_files() -> list[str]:
    """The tracked .py/.c/.h files, relative to the repository root (every such file outside build folders
    when git or the checkout is missing)."""
    git = shutil.which("git")
    if git and (ROOT / ".git").exists():
        r = subprocess.run([git, "ls-files", "-z", "--", "*.py", "*.c", "*.h"], capture_output=True, cwd=ROOT)
        if r.returncode == 0:
            return sorted(p for p in r.stdout.decode().split("\0") if p)
    return sorted(str(p.relative_to(ROOT)) for p in ROOT.rglob("*") if p.suffix in {".py", ".c", ".h"}
                  and p.is_file() and not _UNTRACKED & set(p.relative_to(ROOT).parts))


def _hits(files: list[str]) -> list[str]:
    out = []
    for rel in files:
        path = ROOT / rel
        if not path.is_file():  # deleted in the work tree, not yet in the index
            continue
        for n, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            if REFERENCE.search(line):
                out.append(f"{rel}:{n}: {line.strip()}")
    return out


def test_the_reference_pattern_matches_every_spelling_and_nothing_else():
    w = "issue"  # spelled out here, the literals would be hits of the scan below
    spelled = [f"({w} 9)", f"{w.title()} 11's", f"pre-{w}-9", f"{w}s 9 and 11", f"{w}_13", f"{w}9", f"{w} #12"]
    assert all(REFERENCE.search(s) for s in spelled)
    assert not any(REFERENCE.search(s) for s in ["the issue's T_L", "issue_T_L", "ISSUE_POLES", f"t{w} 3"])


def test_no_source_file_refers_to_an_issue_number():
    files = _source_files()
    assert len(files) > 50, f"found only {len(files)} source files under {ROOT}"
    hits = _hits([f for f in files if f not in PENDING_REWRITE])
    assert not hits, ("describe the code as it is and put the history in CHANGELOG.md; issue-number references:\n"
                      + "\n".join(hits))


def test_the_pending_files_exist():
    """Every entry of PENDING_REWRITE names a file, so a renamed or removed file cannot hide in the set."""
    assert all((ROOT / f).is_file() for f in PENDING_REWRITE), sorted(f for f in PENDING_REWRITE if not (ROOT / f).is_file())
