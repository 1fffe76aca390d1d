"""Malformed input files never end in a traceback: deep nesting, wrong types, values whose consequences overflow.

Each case is a file a user could be handed (a parameter file, a campaign spec, a design.json, a manifest.json, a
report JSON) or a value in it; each ends in one line on stderr and exit status 2 (3 for ``check``: the folder is
not a consistent set), before anything is computed.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from platoon_smo.cli import main
from platoon_smo.designer.params import default_params_path

ROOT = Path(__file__).resolve().parents[2]
BASE = default_params_path().read_text()

SPEC = """
[campaign]
seed = 3
doe = "sampled"
samples = 2
t_end = 4.0

[[attack]]
class = "step"
channel = "gap"
magnitude = 1.0
onset = 2.0
"""


def one_line(capsys, argv, status: int, needle: str, warnings: bool = False) -> str:
    try:
        rc = main(argv)
    except SystemExit as exc:
        rc = exc.code
    cap = capsys.readouterr()
    err = cap.err if status != 3 else cap.out
    lines = [ln for ln in err.splitlines() if ln.strip() and not (warnings and ": warning: " in ln)]
    assert "Traceback" not in cap.err + cap.out, cap.err
    assert rc == status, (rc, cap.err, cap.out)
    assert len(lines) == 1, lines
    assert needle in lines[0], (needle, lines[0])
    return lines[0]


# --- nesting deeper than Python's recursion limit -------------------------------------------------------------

def test_a_parameter_file_nested_3000_deep(tmp_path, capsys):
    p = tmp_path / "p.toml"
    p.write_text(BASE + "\n[extra]\nx = " + "[" * 3000 + "]" * 3000 + "\n")
    line = one_line(capsys, ["enumerate", "--params", str(p), "--out", str(tmp_path / "o")], 2, "more than 64 deep")
    assert "p.toml" in line
    assert not (tmp_path / "o").exists()


def test_a_campaign_spec_nested_3000_deep(tmp_path, capsys):
    s = tmp_path / "s.toml"
    s.write_text(SPEC + "\n[sweep]\nnoise = " + "[" * 3000 + "]" * 3000 + "\n")
    one_line(capsys, ["campaign", str(s), "--out", str(tmp_path / "o")], 2, "more than 64 deep")
    assert not (tmp_path / "o").exists()


def test_a_design_file_nested_100000_deep(tmp_path, capsys):
    d = tmp_path / "d.json"
    d.write_text('{"T": ' + "[" * 100_000 + "]" * 100_000 + "}")
    one_line(capsys, ["codegen", "--design", str(d), "--out", str(tmp_path / "o")], 2, "more than 64 deep")


def test_a_manifest_nested_100000_deep(tmp_path, capsys):
    (tmp_path / "manifest.json").write_text("[" * 100_000 + "]" * 100_000)
    one_line(capsys, ["check", "--out", str(tmp_path)], 3, "more than 64 deep")


# --- manifests whose entries are of the wrong kind ---------------------------------------------------------------

def _manifest(out: Path, **over) -> None:
    doc = {"format": 1, "runs": [{"command": "enumerate", "provenance": {"design": None, "params_sha256": "0" * 64}}],
           "files": {"design_space.json": {"run": 0, "sha256": "0" * 64}}}
    doc.update(over)
    out.mkdir(exist_ok=True)
    (out / "manifest.json").write_text(json.dumps(doc))


@pytest.mark.parametrize("over, needle", [
    ({"runs": [1]}, "run 0 is 1, not a run record"),
    ({"runs": [{"command": "codegen", "provenance": {"design": "2134:3", "params_sha256": "x"}}]}, "run 0 is"),
    ({"runs": [{"command": "codegen", "provenance": "x"}]}, "run 0 is"),
    ({"files": {"/etc/passwd": {"run": 0, "sha256": "0" * 64}}}, "names files outside its folder ('/etc/passwd')"),
    ({"files": {"../secret": {"run": 0, "sha256": "0" * 64}}}, "outside its folder ('../secret')"),
    ({"files": {"a/../../x": {"run": 0, "sha256": "0" * 64}}}, "outside its folder"),
    ({"files": {"x": {"run": True, "sha256": "0" * 64}}}, "not a platoon-smo manifest"),
])
def test_check_of_a_malformed_manifest_says_so_in_one_line(tmp_path, capsys, over, needle):
    out = tmp_path / "o"
    _manifest(out, **over)
    one_line(capsys, ["check", "--out", str(out)], 3, needle)


def test_check_does_not_follow_a_symlink_out_of_the_folder(tmp_path, capsys):
    out = tmp_path / "o"
    secret = tmp_path / "secret"
    secret.write_text("not yours")
    _manifest(out, files={"design_space.json": {"run": 0, "sha256": "0" * 64}})
    (out / "design_space.json").symlink_to(secret)
    one_line(capsys, ["check", "--out", str(out)], 3, "recorded in manifest.json but missing (design_space.json)")


def test_a_command_into_a_folder_with_a_malformed_manifest_warns_once_and_runs(tmp_path, capsys):
    out = tmp_path / "o"
    _manifest(out, runs=[{"command": "codegen", "provenance": {"design": "2134:3"}}])
    assert main(["enumerate", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("warning") == 1, err
    assert "run 0 is" in err


# --- values whose consequences overflow ---------------------------------------------------------------------------

@pytest.mark.parametrize("edit, needle", [
    (("t_end = 4.0", "t_end = 4.0\ndt = 5e-324"), "[campaign].dt must be in [1e-06, 0.1] s"),  # was: OverflowError
    (("t_end = 4.0", "t_end = 4.0\ndt = 1e-9"), "got 1e-09"),  # outside the parameter file's own range
    (("t_end = 4.0", "t_end = 1e300"), "[campaign].t_end must be in"),
    (("magnitude = 1.0", "magnitude = 1e308"), "MAX_ATTACK_MAGNITUDE"),  # was: crashed in the figures
    (("magnitude = 1.0", "magnitude = -1e308"), "MAX_ATTACK_MAGNITUDE"),
])
def test_campaign_values_out_of_range_are_refused_before_anything_is_written(tmp_path, capsys, edit, needle):
    s = tmp_path / "s.toml"
    s.write_text(SPEC.replace(*edit))
    one_line(capsys, ["campaign", str(s), "--out", str(tmp_path / "o")], 2, needle)
    assert not (tmp_path / "o").exists()


def test_a_quantifiable_campaign_magnitude_of_1e308_is_refused(tmp_path, capsys):
    s = tmp_path / "s.toml"
    s.write_text(SPEC.replace('class = "step"\nchannel = "gap"\nmagnitude = 1.0', 'class = "quantifiable"\n'
                                                                               "magnitude = 1e308"))
    one_line(capsys, ["campaign", str(s), "--out", str(tmp_path / "o")], 2, "MAX_ATTACK_MAGNITUDE")


@pytest.mark.parametrize("alpha", ["1e308", "1e4", "0", "inf"])
def test_stabilised_alpha_out_of_range_is_refused(tmp_path, capsys, alpha):
    one_line(capsys, ["codegen", "--deploy", "stabilised", "--alpha", alpha, "--out", str(tmp_path / "o")], 2,
             "--alpha must be a finite number in (0, 1000] 1/s")


# --- report JSON of the wrong shape read by 'options' -------------------------------------------------------------

def _reports(tmp_path: Path) -> Path:
    out = tmp_path / "r"
    (out / "deploy_stabilised").mkdir(parents=True)
    (out / "deploy_residuals").mkdir(parents=True)
    for name in ("claims.json", "faults.json", "attack_summary.json", "deploy_stabilised/faults.json",
                 "deploy_stabilised/attack_summary.json", "deploy_residuals/faults.json", "residual_stealth.json"):
        shutil.copy(ROOT / "reports" / name, out / name)
    return out


@pytest.mark.parametrize("name, text, needle", [
    ("claims.json", "[]", "must hold a JSON object; got list"),
    ("attack_summary.json", "null", "must hold a JSON object; got NoneType"),
    ("claims.json", '{"claims": [1]}', "does not hold what 'verify' writes"),
    ("faults.json", '{"cases": {"x": 1}}', "does not hold what 'faults' writes"),
    ("deploy_stabilised/attack_summary.json", '{"classes": [{"harm": 1}]}', "does not hold what 'attack' writes"),
    ("faults.json", "[" * 100_000 + "]" * 100_000, "more than 64 deep"),
])
def test_options_with_a_malformed_report_exits_2_in_one_line(tmp_path, capsys, name, text, needle):
    out = _reports(tmp_path)
    (out / name).write_text(text)
    # (the copied reports are not recorded in a manifest here: options warns about that first)
    line = one_line(capsys, ["options", "--out", str(out)], 2, needle, warnings=True)
    assert name.split("/")[-1] in line
    assert not (out / "options.json").exists()
