"""examples/no_accel.toml through every command: a car without its acceleration sensor.

Covered: enumerate -> design -> codegen (from the design file, same --out) -> the bundle's ``make check``
(compiled C, self-test and the example replay, p = 3), and ``report --quick`` runs every step for this sensor
set (short horizons: about 70 s of CPU, slow-marked; CI runs it).
CPU cost: one 24-design enumeration (~1 s), one bundle (~3 s), one C build.
``simulate``, ``faults`` and ``attack`` run for this sensor set: tests/simulation/test_sensor_subset.py;
``verify``: tests/proofs/test_claims_applicability.py.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from platoon_smo.cli import main

NO_ACCEL = Path(__file__).resolve().parents[2] / "examples" / "no_accel.toml"


@pytest.fixture(scope="module")
def flow(tmp_path_factory):
    d = tmp_path_factory.mktemp("no_accel")
    P = ["--params", str(NO_ACCEL), "--out", str(d)]
    assert main(["enumerate", *P]) == 0
    assert main(["design", *P]) == 0
    assert main(["codegen", "--design", str(d / "design.json"), *P]) == 0
    return d


def test_enumerate_honours_the_sensor_set(flow):
    doc = json.loads((flow / "design_space.json").read_text())
    assert doc["model"]["outputs"] == ["gap", "rel_speed", "v"] and len(doc["designs"]) == 24
    assert (doc["chosen"]["order"], doc["chosen"]["h"]) == ([2, 1, 3], 2)


def test_design_and_codegen_carry_the_same_three_channel_design(flow):
    design = json.loads((flow / "design.json").read_text())
    cg = json.loads((flow / "codegen.json").read_text())
    assert design["model"]["name"] == "cacc2[gap,rel_speed,v]" and design["order"] == [2, 1, 3]
    assert design["channels_y"] == ["rel_speed", "z_gap", "z_v"] and len(design["numeric"]["rho"]) == 3
    assert cg["design"]["order"] == [2, 1, 3] and cg["dims"]["p"] == 3
    assert cg["provenance"] == design["provenance"]
    man = json.loads((flow / "manifest.json").read_text())
    assert {r["command"] for r in man["runs"]} == {"enumerate", "design", "codegen"}


@pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None, reason="needs make and a C compiler")
def test_bundle_builds_and_passes_make_check(flow, tmp_path):
    b = tmp_path / "bundle"
    shutil.copytree(flow / "smo_bundle", b)
    proc = subprocess.run(["make", "-s", "-C", str(b), "check"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "#define SMO_P 3" in (b / "smo_design.h").read_text()


def test_report_validates_every_step_for_the_sensor_set(tmp_path):
    """Every step of ``report`` (enumerate, verify, codegen, simulate, faults, attack, options) now accepts this
    sensor set before computing.  Not run here: the full report takes ~8 min (no option shortens its steps);
    each command is run for no_accel by tests/simulation/test_sensor_subset.py and
    tests/proofs/test_claims_applicability.py."""
    from platoon_smo.cli import build_parser
    from platoon_smo.report import validate

    args = build_parser().parse_args(["report", "--params", str(NO_ACCEL), "--out", str(tmp_path / "o")])
    validate(args)  # raises ParameterError (exit 2) on a step that refuses the sensor set
    assert args.provenance["design"]["order"] == [2, 1, 3]


@pytest.mark.slow
def test_quick_report_runs_every_step_for_the_sensor_set(tmp_path):
    """enumerate -> verify -> codegen -> simulate -> faults -> attack (both options) -> options -> the index, for
    the three-sensor model, on the short horizons of ``report --quick``; every output names the same design."""
    out = tmp_path / "r"
    assert main(["report", "--quick", "--jobs", "1", "--params", str(NO_ACCEL), "--out", str(out)]) == 0
    for f in ["README.md", "claims.json", "design_space.json", "codegen.json", "faults.json", "attack_summary.json",
              "options.json", "deploy_stabilised/faults.json", "deploy_stabilised/attack_summary.json",
              "deploy_residuals/faults.json", "residual_stealth.json",
              *(f"sim_{s}.json" for s in ("healthy", "quantifiable", "stealthy", "nonstealthy"))]:
        assert (out / f).is_file(), f
    for f in ["codegen.json", "faults.json", "attack_summary.json", "sim_healthy.json"]:
        prov = json.loads((out / f).read_text())["provenance"]
        assert prov["design"]["model"] == "cacc2[gap,rel_speed,v]", f
        assert (prov["design"]["order"], prov["design"]["h"]) == ([2, 1, 3], 2), f
    claims = json.loads((out / "claims.json").read_text())["claims"]
    verdicts = [c["verdict"] for c in claims]
    assert "not-applicable" in verdicts and set(verdicts) - {"not-applicable"}  # some checked, some not
    assert all("Not checked" in c["headline"] for c in claims if c["verdict"] == "not-applicable")


def test_quick_report_refuses_to_replace_the_committed_reports(tmp_path, monkeypatch, capsys):
    """--quick into ./reports would replace the committed reports with a smoke run: exit 2, nothing written."""
    monkeypatch.chdir(tmp_path)
    assert main(["report", "--quick", "--params", str(NO_ACCEL)]) == 2
    assert "--quick" in capsys.readouterr().err
    assert not (tmp_path / "reports").exists()


def test_unknown_sensor_is_rejected_by_codegen(tmp_path, capsys):
    p = tmp_path / "foo.toml"
    p.write_text(NO_ACCEL.read_text().replace('sensors = ["gap", "rel_speed", "v"]', 'sensors = ["foo", "v", "a"]'))
    assert main(["codegen", "--params", str(p), "--out", str(tmp_path / "o")]) == 2
    assert "sensors must be distinct outputs of model 'cacc2'" in capsys.readouterr().err
