"""Design and model files are untrusted: an expression in them is parsed, never run, and every size is bounded.

Each payload must end in exit status 2 with one line naming the file and the field, quickly, and must have run
nothing: the file a shell payload would create does not exist afterwards.
"""

from __future__ import annotations

import json
import shutil
import signal
from contextlib import contextmanager
from pathlib import Path

import pytest

from platoon_smo.cli import main
from platoon_smo.codegen.design import DESIGN_FILE

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
#: a command that refuses its input takes seconds at most (it loads the parameters first)
DEADLINE = 60


@contextmanager
def deadline(seconds: int = DEADLINE):
    def boom(signum, frame):
        raise TimeoutError(f"the command ran longer than {seconds} s (it should refuse the input at once)")
    old = signal.signal(signal.SIGALRM, boom)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def refused(capsys, argv, needle: str) -> str:
    with deadline():
        try:
            rc = main(argv)
        except SystemExit as exc:
            rc = exc.code
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2, (rc, err)
    assert len(lines) == 1 and "Traceback" not in err, err
    assert needle in lines[0], (needle, lines[0])
    return lines[0]


@pytest.fixture(scope="module")
def design_doc(tmp_path_factory):
    d = tmp_path_factory.mktemp("design")
    assert main(["design", "--out", str(d)]) == 0
    return json.loads((d / DESIGN_FILE).read_text())


def _write_design(tmp_path: Path, doc: dict, entry: str) -> Path:
    doc = json.loads(json.dumps(doc))
    doc["T"][0][1] = entry
    f = tmp_path / "d.json"
    f.write_text(json.dumps(doc))
    return f


SHELL = "__import__('os').system('id > pwned.txt')*0+1"


@pytest.mark.parametrize("command", [["codegen"], ["simulate", "--scenario", "healthy"], ["design"]])
def test_a_shell_payload_in_a_design_file_runs_nothing(design_doc, tmp_path, capsys, monkeypatch, command):
    monkeypatch.chdir(tmp_path)
    f = _write_design(tmp_path, design_doc, SHELL)
    line = refused(capsys, [*command, "--design", str(f), "--out", str(tmp_path / "o")], "key 'T[0][1]': expected")
    assert "d.json" in line and "'__import__'" in line
    assert not (tmp_path / "pwned.txt").exists(), "the payload ran"
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("entry, needle", [
    ("9**9**9**9", "at most 64"),
    ("(1)" + "**2" * 100, "nested too deeply"),
    ("(" * 100_000 + "1" + ")" * 100_000, "at most 4096 characters"),
    ("().__class__.__base__.__subclasses__()", "got ')'"),
    ("(lambda: 0)()", "got 'lambda'"),
    ("T[0]", "got 'T'"),
    ("open('x')", "got 'open'"),
])
def test_design_file_entries_outside_the_grammar_are_refused_quickly(design_doc, tmp_path, capsys, entry, needle):
    f = _write_design(tmp_path, design_doc, entry)
    refused(capsys, ["codegen", "--design", str(f), "--out", str(tmp_path / "o")], needle)


def _model_params(tmp_path: Path, old: str, new: str) -> Path:
    for name in ("table1_model_file.toml", "cacc2_model.toml"):
        shutil.copy(EXAMPLES / name, tmp_path / name)
    m = tmp_path / "cacc2_model.toml"
    text = m.read_text()
    assert old in text, old
    m.write_text(text.replace(old, new, 1))
    return tmp_path / "table1_model_file.toml"


@pytest.mark.parametrize("new, needle", [
    ('"9^9^9^9"', "at most 64"),  # was: hangs
    ('"9**9**9**9"', "at most 64"),
    ('"(r_tau*tau_prev)^100"', "at most 64"),
    ('"1e9999999"', "decimal exponent"),
    ('"r_tau(1)"', "calls are not part of the grammar"),
    ('"-" * 0 + "1"', "not valid TOML"),
])
def test_model_file_entries_outside_the_grammar_are_refused_quickly(tmp_path, capsys, new, needle):
    params = _model_params(tmp_path, '"-1/tau_hat"', new)
    line = refused(capsys, ["enumerate", "--params", str(params), "--out", str(tmp_path / "o")], needle)
    assert "cacc2_model.toml" in line


def test_a_shell_payload_in_a_model_file_runs_nothing(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    params = _model_params(tmp_path, '"-1/tau_hat"', json.dumps(SHELL))
    refused(capsys, ["enumerate", "--params", str(params), "--out", str(tmp_path / "o")], "A[2][2]")
    assert not (tmp_path / "pwned.txt").exists(), "the payload ran"
