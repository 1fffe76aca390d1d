"""Interrupted runs: SIGINT and SIGTERM exit with one line, SIGKILL leaves nothing the next
run does not remove, a run's outputs move into place together or not at all, and a partial or mixed
set of outputs is detected by the manifest (a later command warns, ``platoon-smo check`` exits 3)."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from platoon_smo.cli import main
from platoon_smo.common import outputs
from platoon_smo.common.manifest import MANIFEST, check
from platoon_smo.common.outputs import StagedRun
from platoon_smo.designer.params import default_params_path


def _env(tmp_path: Path) -> dict:
    sys_tmp = tmp_path / "sys_tmp"
    sys_tmp.mkdir(exist_ok=True)
    return dict(os.environ, TMPDIR=str(sys_tmp), PLATOON_SMO_BUILD=str(tmp_path / "build"))


def _ours(d: Path) -> list[str]:
    return sorted(n for n in os.listdir(d) if "platoon-smo" in n) if d.is_dir() else []


def _sigint_default() -> None:
    """In the child before exec: SIGINT back to its default action.  A test runner started in the background
    by a non-interactive shell (``cmd &``) ignores SIGINT, every child inherits that, and a Python that starts
    with SIGINT ignored keeps ignoring it, as it should: ``nohup platoon-smo report &`` means it.  The tests
    below are about a report that receives SIGINT, so they start it as a terminal would."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start_report(tmp_path: Path, out: Path, wait_for_file: bool):
    """`platoon-smo report --out out` in a subprocess, returned once it computes inside its staging dir."""
    p = subprocess.Popen([sys.executable, "-m", "platoon_smo.cli", "report", "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(tmp_path),
                         preexec_fn=_sigint_default)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and p.poll() is None:
        stages = [out / n for n in _ours(out) if n.startswith(".platoon-smo-run-")] if out.is_dir() else []
        if stages and (not wait_for_file or any(f.is_file() for f in stages[0].iterdir())):
            return p
        time.sleep(0.1)
    p.kill()
    pytest.fail(f"report did not start computing in time: {p.communicate(timeout=60)}")


#: the manifest's hash of the shipped Table 1
TABLE1 = hashlib.sha256(default_params_path().read_bytes()).hexdigest()


def _previous_run(out: Path, seed: int = 1) -> dict:
    """A directory holding a complete earlier run (two files, recorded in the manifest)."""
    with StagedRun(out) as run:
        (run.stage / "sim_healthy.csv").write_text(f"t,gap\n0,{seed}\n")
        (run.stage / "sim_healthy.json").write_text(json.dumps({"seed": seed}))
        run.commit({"command": "simulate", "seed": seed, "params": {"sha256": TABLE1}})
    return {p.name: p.read_bytes() for p in out.iterdir()}


@pytest.mark.parametrize("sig, code, word", [(signal.SIGINT, 130, "SIGINT"), (signal.SIGTERM, 143, "signal 15")])
def test_signal_exits_with_one_line_and_writes_nothing(tmp_path, sig, code, word):
    out = tmp_path / "reports"
    before = _previous_run(out)
    p = _start_report(tmp_path, out, wait_for_file=False)
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    assert p.returncode == code, err
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith(("[", "      done"))]
    assert "Traceback" not in err
    assert lines == [f"platoon-smo report: interrupted: stopped by {word}; nothing of this run was written"], err
    assert {q.name: q.read_bytes() for q in out.iterdir()} == before  # the earlier run, as it was
    assert check(out).ok
    assert _ours(tmp_path / "sys_tmp") == []


def test_sigint_removes_the_directory_it_created(tmp_path):
    out = tmp_path / "new" / "reports"
    p = _start_report(tmp_path, out, wait_for_file=False)
    p.send_signal(signal.SIGINT)
    p.communicate(timeout=120)
    assert p.returncode == 130
    assert not (tmp_path / "new").exists()


def test_sigkill_leaves_only_temporaries_that_the_next_run_removes(tmp_path):
    """`report` killed while it computes: the old set stays complete (was: 23 of 40 files, no index);
    its staging and temporary directories go with the next run."""
    out = tmp_path / "reports"
    before = _previous_run(out)
    p = _start_report(tmp_path, out, wait_for_file=True)
    p.kill()
    p.communicate(timeout=60)
    visible = {q.name: q.read_bytes() for q in out.iterdir() if not q.name.startswith(".")}
    assert visible == before
    assert [n for n in _ours(out) if n.startswith(".platoon-smo-run-")], "the kill left no staging dir to test"
    assert _ours(tmp_path / "sys_tmp"), "the kill left no temporary dir to test"
    r = subprocess.run([sys.executable, "-m", "platoon_smo.cli", "enumerate", "--out", str(out)],
                       capture_output=True, text=True, env=_env(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "removed 1 temporary of runs that were killed" in r.stderr
    assert [n for n in os.listdir(out) if n.startswith(".")] == []
    assert _ours(tmp_path / "sys_tmp") == []
    assert check(out).ok


def test_atomic_write_temporaries_of_a_dead_process_are_reaped(tmp_path):
    from platoon_smo.common.temps import HOST, reap_stale

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".platoon-smo-tmp-{HOST}-{dead.pid}-abc123.design_space.json.tmp"
    stale.write_text("half")
    alive = tmp_path / f".platoon-smo-tmp-{HOST}-{os.getpid()}-abc123.x.tmp"
    alive.write_text("mine")
    other_host = tmp_path / f".platoon-smo-tmp-otherhost{HOST}-{dead.pid}-abc123.x.tmp"
    other_host.write_text("theirs")
    user = tmp_path / ".design_space.json.abc.tmp"
    user.write_text("not ours")
    assert reap_stale(tmp_path) == [stale.name]
    assert alive.exists() and other_host.exists() and user.exists()


class _Killed(BaseException):
    """Stands for SIGKILL in the middle of moving files into place."""


def test_a_run_killed_while_moving_its_files_is_detected(tmp_path, monkeypatch, capsys):
    """`simulate --seed 7` dying between two renames in a folder of a seed-1 run: the mix is reported."""
    out = tmp_path / "out"
    _previous_run(out, seed=1)
    real = os.replace
    calls = []

    def replace_then_die(src, dst):
        if calls:
            raise _Killed()
        calls.append(dst)
        real(src, dst)

    monkeypatch.setattr(outputs.os, "replace", replace_then_die)
    with pytest.raises(_Killed), StagedRun(out) as run:
        (run.stage / "sim_healthy.csv").write_text("t,gap\n0,7\n")
        (run.stage / "sim_healthy.json").write_text(json.dumps({"seed": 7}))
        run.commit({"command": "simulate", "seed": 7, "params": {"sha256": TABLE1}})
    monkeypatch.setattr(outputs.os, "replace", real)
    st = check(out)
    assert not st.ok
    assert st.problems[0].startswith("1 file differs from manifest.json (sim_healthy.csv)"), st.problems
    assert main(["check", "--out", str(out)]) == 3
    assert "sim_healthy.csv" in capsys.readouterr().out


def test_runs_of_different_seeds_side_by_side_are_a_mixed_set(tmp_path, capsys):
    out = tmp_path / "out"
    _previous_run(out, seed=1)
    with StagedRun(out) as run:
        (run.stage / "sim_quantifiable.json").write_text("{}")
        run.commit({"command": "simulate", "seed": 7, "params": {"sha256": TABLE1}})
    st = check(out)
    assert st.problems == ["mixed set: runs with different seeds side by side (1: simulate; 7: simulate)"]
    assert main(["check", "--out", str(out)]) == 3
    assert "mixed set" in capsys.readouterr().out


def test_rerunning_replaces_the_run_and_keeps_the_set_consistent(tmp_path):
    out = tmp_path / "out"
    _previous_run(out, seed=1)
    _previous_run(out, seed=7)  # the same files again, another seed: the old run owns nothing any more
    doc = json.loads((out / MANIFEST).read_text())
    assert [r["seed"] for r in doc["runs"]] == [7]
    assert check(out).ok


def test_files_the_manifest_does_not_know_and_missing_files_are_reported(tmp_path):
    out = tmp_path / "out"
    _previous_run(out)
    (out / "sim_stealthy.json").write_text("{}")  # e.g. from an older version of the tool
    (out / "sim_healthy.csv").unlink()
    probs = check(out).problems
    assert any("recorded in manifest.json but missing (sim_healthy.csv)" in p for p in probs), probs
    assert any("not recorded in manifest.json (sim_stealthy.json)" in p for p in probs), probs
    (out / MANIFEST).write_text("{not json")
    assert check(out).problems[0].startswith("manifest.json is unreadable")


def test_a_later_command_warns_about_an_inconsistent_directory(tmp_path, capsys):
    out = tmp_path / "out"
    _previous_run(out)
    (out / "sim_healthy.json").write_text("edited by hand")
    assert main(["attack", "--class", "quantifiable", "--window", "1", "--start", "1", "--no-resim",
                 "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "warning:" in err and "1 file differs from manifest.json (sim_healthy.json)" in err
    doc = json.loads((out / MANIFEST).read_text())
    assert {"attack_quantifiable.json", "sim_healthy.json"} <= set(doc["files"])  # the old entry is kept
    assert not check(out).ok  # ... so the edited file stays detectable


def test_a_run_that_fails_after_writing_moves_nothing(tmp_path, monkeypatch):
    """A command that fails half-way (here: report after its first step) leaves --out as it was."""
    from platoon_smo import report
    from platoon_smo.common.errors import SolverFailed

    out = tmp_path / "out"
    before = _previous_run(out)

    def fail(args):
        raise SolverFailed("stand-in for a failure in the second step")

    import platoon_smo.proofs.commands as verify_cmd

    monkeypatch.setattr(verify_cmd, "run", fail)
    monkeypatch.setattr(report, "STEPS", [("enumerate", []), ("verify", [])])
    monkeypatch.setattr(report, "AFTER", ())
    assert main(["report", "--out", str(out), "--jobs", "1"]) == 1  # in this process: the stand-in applies
    assert {q.name: q.read_bytes() for q in out.iterdir()} == before  # no design_space.*, no index
