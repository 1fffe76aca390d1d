"""design.json: one writer, one validating loader, --design FILE in every command, no mixed --out."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from platoon_smo.cli import main
from platoon_smo.codegen.design import DESIGN_FILE, build, choose, design_document, load_design_file
from platoon_smo.common.errors import AssumptionViolated, ParameterError
from platoon_smo.designer.params import default_params_path, load_params, params_sha256

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture(scope="module")
def design_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("design")
    assert main(["design", "--out", str(d)]) == 0
    return d


def test_design_file_holds_the_chosen_design_exactly(design_dir):
    doc = json.loads((design_dir / DESIGN_FILE).read_text())
    assert doc["model"]["name"] == "cacc2" and doc["order"] == [2, 1, 3, 4] and doc["h"] == 3
    assert doc["deploy"] == "paper" and doc["alpha"] is None and doc["K"] is None
    assert doc["params"]["sha256"] == params_sha256(load_params())
    # the exact T is the witness of the selection family, C_e T^-1 = [0 I_p] (rows of T: S, then C_e)
    assert doc["witness"] == ["p_prev", "a_prev", "p", "v", "a"]
    assert doc["T"][5] == ["0", "1", "0", "0", "-1", "0", "0", "0", "0"]  # y~(2) = v_prev - v first in y
    nd = build(choose(load_params()), load_params()).nd
    for k in ("A11", "A12", "A21", "A22", "E1", "E2", "F1", "F2"):
        np.testing.assert_allclose(np.array(doc["numeric"][k], dtype=float).reshape(getattr(nd, k).shape),
                                   getattr(nd, k), rtol=1e-14, atol=0)  # 15 significant digits are written
    G = nd.A21 @ np.linalg.pinv(nd.A11) @ nd.F1 - nd.F2
    np.testing.assert_allclose(np.array(doc["numeric"]["G"]), G, rtol=1e-14, atol=1e-15)
    assert np.linalg.matrix_rank(G) == 1 + doc["h"]  # ass:rank holds for the chosen design
    assert doc["numeric"]["rho"] == [11.0, 11.5, 11.0, 11.0]  # rho in y order (rel_speed, gap, v, a)
    assert len(doc["threshold_constants"]["t_bar"]) == 4


def test_design_file_roundtrip_and_codegen_from_it_equals_order_h(design_dir, tmp_path):
    doc = load_design_file(design_dir / DESIGN_FILE)
    assert doc["order"] == [2, 1, 3, 4]
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["codegen", "--design", str(design_dir / DESIGN_FILE), "--out", str(a)]) == 0
    assert main(["codegen", "--design", "2134:3", "--out", str(b)]) == 0
    ja, jb = (json.loads((d / "codegen.json").read_text()) for d in (a, b))
    assert ja == jb and ja["provenance"]["design"]["order"] == [2, 1, 3, 4]
    assert ja["provenance"]["params_sha256"] == doc["params"]["sha256"]
    man = json.loads((a / "manifest.json").read_text())
    assert man["runs"][0]["provenance"] == ja["provenance"]


@pytest.mark.parametrize("edit, key", [
    (lambda d: d.pop("T"), "missing key 'T'"),
    (lambda d: d.update(order=[1, 1, 3, 4]), "key 'order' must be a permutation"),
    (lambda d: d.update(h=-1), "key 'h' must be an integer >= 0"),
    (lambda d: d.update(deploy="magic"), "key 'deploy' must be one of"),
    (lambda d: d.update(format=99), "key 'format' must be 1"),
    (lambda d: d["params"].update(sha256="xyz"), "key 'params' must be"),
    (lambda d: d["T"][0].__setitem__(0, "1 +* 2"), r"key 'T\[0\]\[0\]': expected"),
    (lambda d: d.update(order=[2, 1, 3]), "key 'order' has 3 entries for a model with 4 outputs"),
])
def test_bad_design_file_exits_2_naming_the_key(design_dir, tmp_path, capsys, edit, key):
    doc = json.loads((design_dir / DESIGN_FILE).read_text())
    edit(doc)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    assert main(["codegen", "--design", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "design file" in err
    import re
    assert re.search(key, err), err
    assert not (tmp_path / "o" / "codegen.json").exists()


def test_design_file_that_is_not_json_exits_2(tmp_path, capsys):
    bad = tmp_path / "d.json"
    bad.write_text("{not json")
    assert main(["simulate", "--design", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "is not JSON" in capsys.readouterr().err


def test_design_file_of_other_parameters_is_refused(design_dir, tmp_path, capsys):
    text = default_params_path().read_text().replace("kp = 0.2 ", "kp = 0.25 ")
    p = tmp_path / "p.toml"
    p.write_text(text)
    assert main(["codegen", "--params", str(p), "--design", str(design_dir / DESIGN_FILE),
                 "--out", str(tmp_path / "o")]) == 2
    assert "made with other parameters" in capsys.readouterr().err


def test_params_hash_is_canonical(tmp_path):
    text = default_params_path().read_text()
    p = tmp_path / "other_name.toml"
    p.write_text("# a comment\n" + text.replace("kp = 0.2 ", "kp = 0.20 "))
    assert params_sha256(load_params(p)) == params_sha256(load_params())
    p.write_text(text.replace("kp = 0.2 ", "kp = 0.21 "))
    assert params_sha256(load_params(p)) != params_sha256(load_params())


def test_deploy_contradicting_the_file_is_refused(design_dir):
    with pytest.raises(ParameterError, match="--deploy stabilised contradicts --design"):
        choose(load_params(), str(design_dir / DESIGN_FILE), deploy="stabilised")


def test_file_T_must_equal_the_recomputed_one(design_dir, tmp_path):
    doc = json.loads((design_dir / DESIGN_FILE).read_text())
    doc["T"][0][0] = "2"
    f = tmp_path / "d.json"
    f.write_text(json.dumps(doc))
    P = load_params()
    with pytest.raises(ParameterError, match="the file's exact T differs from the T recomputed"):
        build(choose(P, str(f)), P)


def test_mixing_designs_in_one_out_is_refused(tmp_path, capsys):
    """Two commands into one --out: codegen --design 2314:2 --out D && simulate --scenario healthy --out D."""
    d = tmp_path / "D"
    assert main(["codegen", "--design", "2314:2", "--out", str(d)]) == 0
    capsys.readouterr()
    assert main(["simulate", "--scenario", "healthy", "--out", str(d)]) == 2
    err = capsys.readouterr().err
    assert "holds outputs of 'codegen' for design 2314:2" in err and "this run is for design 2134:3" in err
    assert "pass --design 2314:2" in err
    assert not (d / "sim_healthy.json").exists()
    # the same command with another design replaces its own files: not a mix
    assert main(["codegen", "--design", "2134:3", "--out", str(d)]) == 0


def test_mixing_parameters_in_one_out_is_refused(tmp_path, capsys):
    d = tmp_path / "D"
    assert main(["enumerate", "--out", str(d)]) == 0
    capsys.readouterr()
    assert main(["codegen", "--params", str(EXAMPLES / "no_accel.toml"), "--out", str(d)]) == 2
    assert "made with other parameters" in capsys.readouterr().err


def test_inadmissible_order_h_names_admissible_designs(tmp_path, capsys):
    assert main(["codegen", "--design", "1234:4", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "design 1234:4 of model 'cacc2' has no observer" in err
    assert "the chosen design is 2134:3" in err and "admissible designs, e.g. 2134:3" in err


def test_stabilised_design_file_records_K(tmp_path):
    P = load_params()
    b = build(choose(P, "2134:3", deploy="stabilised"), P)
    doc = design_document(b, P)
    assert doc["deploy"] == "stabilised" and doc["K"] == b.record["K"] and doc["T"] == b.record["T"]
    f = tmp_path / "s.json"
    f.write_text(json.dumps(doc))
    c = choose(P, str(f))
    assert c.deploy == "stabilised" and c.order == (2, 1, 3, 4)
    assert np.array_equal(build(c, P).nd.T, b.nd.T)


def test_no_admissible_design_names_the_measurement_to_add(tmp_path, capsys):
    text = (EXAMPLES / "no_accel.toml").read_text().replace('sensors = ["gap", "rel_speed", "v"]',
                                                            'sensors = ["gap", "v", "a"]')
    p = tmp_path / "no_rel.toml"
    p.write_text(text)
    assert main(["enumerate", "--params", str(p), "--out", str(tmp_path / "e")]) == 0
    out = capsys.readouterr().out
    assert "chosen: none" in out and "add the measurement 'rel_speed'" in out
    doc = json.loads((tmp_path / "e" / "design_space.json").read_text())
    assert "add the measurement 'rel_speed'" in doc["no_design"]
    with pytest.raises(AssumptionViolated, match="add the measurement 'rel_speed'"):
        choose(load_params(p))


def test_report_passes_its_design_and_model_to_the_steps_that_take_them(design_dir):
    import argparse

    from platoon_smo.report import DESIGNED, STEPS, _with_design

    args = argparse.Namespace(params=None, design=str(design_dir / DESIGN_FILE), deploy=None, alpha=None,
                              model=None)
    steps = _with_design(args)
    assert [n for n, _ in steps] == [n for n, _ in STEPS]
    for (n, extra), (_, old) in zip(steps, STEPS):
        assert extra == old + (["--design", "2,1,3,4:3"] if n in DESIGNED else [])
    args.design, args.model = None, EXAMPLES / "cacc2_model.toml"
    assert all(extra[-2:] == ["--model", str(args.model.resolve())] for _, extra in _with_design(args))
