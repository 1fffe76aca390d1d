"""Small CLI disagreements, one behaviour each: --strict on undecided checks, attack's --window/--step, bare commands."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from platoon_smo import cli
from platoon_smo.cli import main


class _Outcome:
    def __init__(self, checks):
        self.summary = {"crash": {"time": None}, "first_alarm_time": None, "checks": checks}


@pytest.mark.parametrize("checks, strict, status", [
    ({"a": {"pass": True}}, True, 0),
    ({"a": {"pass": None}}, False, 0),
    ({"a": {"pass": None}}, True, 3),   # undecided is not a pass under --strict
    ({"a": {"pass": False}}, True, 3),
    ({"a": {"pass": False}}, False, 0),
])
def test_simulate_strict_fails_on_failed_or_undecided_checks(tmp_path, monkeypatch, capsys, checks, strict, status):
    import platoon_smo.simulation.figures as figures
    import platoon_smo.simulation.run as run

    monkeypatch.setattr(run, "simulate", lambda names, **kw: {"healthy": _Outcome(checks)})
    monkeypatch.setattr(figures, "write_figures", lambda outcomes, nd, out: [])
    argv = ["simulate", "--scenario", "healthy", "--out", str(tmp_path)] + (["--strict"] if strict else [])
    assert main(argv) == status
    out = capsys.readouterr().out
    if checks["a"]["pass"] is None:
        assert "UNDECIDED: a" in out


def test_attack_window_and_step_and_their_deprecated_aliases(capsys):
    p = cli.build_parser({"attack"})
    new = p.parse_args(["attack", "--class", "stealthy", "--window", "3", "--step", "0.05"])
    assert (new.horizon, new.dt) == (3.0, 0.05)
    assert capsys.readouterr().err == ""
    old = p.parse_args(["attack", "--class", "stealthy", "--horizon", "3", "--dt", "0.05"])
    assert (old.horizon, old.dt) == (3.0, 0.05)
    err = capsys.readouterr().err
    assert "--horizon is deprecated" in err and "use --window" in err
    assert "--dt is deprecated" in err and "use --step" in err
    default = p.parse_args(["attack", "--class", "stealthy"])
    assert default.horizon > 0 and default.dt > 0


def test_attack_help_names_window_and_step_not_the_old_spellings():
    sub = cli.build_parser({"attack"})._subparsers._group_actions[0].choices["attack"]
    usage = sub.format_usage()
    assert "--window S" in usage and "--step S" in usage
    assert "--horizon" not in usage and "--dt" not in usage


def _bare(command, tmp_path, monkeypatch, force=False):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "reports").mkdir(exist_ok=True)
    (tmp_path / "reports" / "claims.md").write_text("committed\n")
    return argparse.Namespace(command=command, out=None, force=force)


@pytest.mark.parametrize("command", ["enumerate", "design", "codegen", "simulate", "faults", "attack", "verify"])
def test_a_bare_command_does_not_overwrite_committed_reports(command, tmp_path, monkeypatch):
    from platoon_smo.common.errors import ParameterError

    args = _bare(command, tmp_path, monkeypatch)
    with pytest.raises(ParameterError, match=r"no --out given and \./reports already holds results"):
        cli._resolve_out(args)
    assert (tmp_path / "reports" / "claims.md").read_text() == "committed\n"


def test_a_bare_report_or_forced_command_says_it_replaces_reports(tmp_path, monkeypatch, capsys):
    for command, force in (("report", False), ("codegen", True)):
        cli._resolve_out(_bare(command, tmp_path, monkeypatch, force))
        assert "no --out given: replacing the results in ./reports" in capsys.readouterr().err


def test_no_note_when_reports_is_empty(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    cli._resolve_out(argparse.Namespace(command="report", out=None, force=False))
    assert capsys.readouterr().err == ""
    assert not Path("reports").exists() or not any(Path("reports").iterdir())


def test_every_output_json_of_codegen_records_provenance(tmp_path):
    assert main(["codegen", "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "codegen.json").read_text())
    assert doc["provenance"]["design"] == {"model": "cacc2", "order": [2, 1, 3, 4], "h": 3, "deploy": "paper",
                                           "alpha": None, "params_sha256": doc["provenance"]["params_sha256"]}
