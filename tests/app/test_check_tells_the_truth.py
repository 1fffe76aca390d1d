"""``check`` and concurrent runs tell the truth: designs are compared like parameters and seeds, a run that
committed meanwhile is seen at commit time, and the committed campaign folder passes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from platoon_smo.cli import main

ROOT = Path(__file__).resolve().parents[2]


def _ref(order, h, deploy="paper"):
    return {"model": "cacc2", "order": order, "h": h, "deploy": deploy, "alpha": None, "params_sha256": "a" * 64}


def test_check_reports_runs_of_two_designs_side_by_side(tmp_path, capsys):
    (tmp_path / "codegen.json").write_text("{}")
    (tmp_path / "sim_healthy.json").write_text("{}")
    from platoon_smo.common.manifest import sha256_file

    h = sha256_file(tmp_path / "codegen.json")
    prov = lambda d: {"design": d, "params_sha256": "a" * 64}  # noqa: E731
    (tmp_path / "manifest.json").write_text(json.dumps({
        "format": 1,
        "runs": [{"command": "codegen", "provenance": prov(_ref([2, 3, 1, 4], 2))},
                 {"command": "simulate", "provenance": prov(_ref([2, 1, 3, 4], 3))}],
        "files": {"codegen.json": {"run": 0, "sha256": h}, "sim_healthy.json": {"run": 1, "sha256": h}}}))
    assert main(["check", "--out", str(tmp_path)]) == 3
    out = capsys.readouterr().out
    assert "runs with different designs side by side" in out
    assert "design 2314:2 of model cacc2: codegen" in out and "design 2134:3 of model cacc2: simulate" in out


def test_a_run_of_another_design_that_committed_meanwhile_is_refused_at_commit(tmp_path, capsys, monkeypatch):
    """Two commands into one --out at once: the later commit sees the earlier one (under the folder's lock)."""
    from platoon_smo.codegen import design as design_cmd

    out = tmp_path / "D"
    real_run = design_cmd.run
    ran = []

    def run_while_another_commits(args):
        if not ran:  # the other command starts after this one's checks and commits first
            ran.append(1)
            assert main(["design", "--design", "2314:2", "--out", str(out)]) == 0
        return real_run(args)

    monkeypatch.setattr(design_cmd, "run", run_while_another_commits)
    monkeypatch.setattr(design_cmd, "outputs", lambda args: ["design_other.json"])  # writes other files
    assert main(["design", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "holds outputs of 'design' for design 2314:2" in err and "this run is for design 2134:3" in err
    assert main(["check", "--out", str(out)]) == 0  # the folder holds the first design only


def test_the_committed_campaign_folder_passes_check(capsys):
    assert main(["check", "--out", str(ROOT / "reports" / "campaign")]) == 0
    out = capsys.readouterr().out
    assert "complete campaign" in out and "differ" not in out


def test_check_of_a_campaign_without_pyarrow_says_so_and_still_checks_the_hashes(tmp_path, capsys, monkeypatch):
    """Without pyarrow (the main install has no [campaign] extra) check cannot read runs.parquet: it says so in
    a note instead of claiming the file does not hold the runs, and the manifest's sha256 still catches an edit."""
    import shutil

    from platoon_smo.campaign import store

    monkeypatch.setattr(store, "_have_pyarrow", lambda: False)
    camp = tmp_path / "campaign"
    shutil.copytree(ROOT / "reports" / "campaign", camp)
    assert main(["check", "--out", str(camp)]) == 0
    out = capsys.readouterr().out
    assert "runs.parquet was not read (reading it needs pyarrow" in out and "does not hold runs" not in out
    with open(camp / "runs.parquet", "r+b") as f:
        f.seek(100)
        b = f.read(1)
        f.seek(100)
        f.write(bytes([b[0] ^ 1]))
    assert main(["check", "--out", str(camp)]) == 3
    assert "runs.parquet" in capsys.readouterr().out


def test_the_console_script_exits_130_on_a_second_ctrl_c_and_ignores_one_during_shutdown(monkeypatch):
    """A second SIGINT while the first one's message is printed, or during Python's shutdown (Dask's exit
    handlers), made a campaign exit -2 or print a traceback: as the console script, main() returns 130 and
    leaves SIGINT ignored for the rest of the process."""
    import signal

    from platoon_smo import cli

    def interrupted_twice(argv):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise KeyboardInterrupt from None  # the second Ctrl-C, inside the first one's handler

    monkeypatch.setattr(cli, "_main", interrupted_twice)
    old = signal.getsignal(signal.SIGINT)
    try:
        assert cli.main() == 130
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, old)
    with pytest.raises(KeyboardInterrupt):  # called with arguments (tests, other programs): nothing is swallowed
        cli.main(["check"])
    assert signal.getsignal(signal.SIGINT) is old


def test_a_symlinked_manifest_is_not_followed_out_of_the_folder(tmp_path, capsys):
    """check reads only files inside DIR: a manifest.json that is a symlink (to a valid manifest elsewhere) is
    refused unread, not checked against the folder it points to."""
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "codegen.json").write_text("{}")
    from platoon_smo.common.manifest import sha256_file

    (elsewhere / "manifest.json").write_text(json.dumps({
        "format": 1, "runs": [{"command": "codegen", "provenance": {"params_sha256": "a" * 64}}],
        "files": {"codegen.json": {"run": 0, "sha256": sha256_file(elsewhere / "codegen.json")}}}))
    d = tmp_path / "d"
    d.mkdir()
    (d / "codegen.json").write_text("{}")
    (d / "manifest.json").symlink_to(elsewhere / "manifest.json")
    rc = main(["check", "--out", str(d)])
    out = capsys.readouterr()
    assert rc != 0 and "manifest.json" in (out.out + out.err)
