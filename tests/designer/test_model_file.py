"""A model in a TOML file: loaded, validated, usable through the parameter file or --model FILE."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import sympy as sp

from platoon_smo.cli import main
from platoon_smo.common.errors import ModelError
from platoon_smo.designer.enumerate import design_space
from platoon_smo.designer.model import cacc2, model_for, parameter_values
from platoon_smo.designer.model_file import load_model_file
from platoon_smo.designer.params import default_params_path, load_params, params_sha256

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
MODEL = EXAMPLES / "cacc2_model.toml"


def test_example_model_file_is_exactly_cacc2():
    m, ref = load_model_file(MODEL), cacc2()
    assert (m.states, m.inputs, m.outputs) == (ref.states, ref.inputs, ref.outputs)
    for k in ("A", "B", "E", "F", "C", "c"):
        assert (getattr(m, k) - getattr(ref, k)).applyfunc(sp.simplify) == sp.zeros(*getattr(ref, k).shape), k


def test_params_file_naming_a_model_file_gives_the_same_design_space():
    P = load_params(EXAMPLES / "table1_model_file.toml")
    m = model_for(P)
    assert m.name == "cacc2_file" and P.model == str(MODEL.resolve())
    a, b = design_space(m, P, progress=False), design_space(cacc2(), load_params(), progress=False)
    assert [(d.order, d.h) for d in a.designs] == [(d.order, d.h) for d in b.designs]
    assert [[mm.verdicts for mm in d.members["selection"]] for d in a.designs] == \
           [[mm.verdicts for mm in d.members["selection"]] for d in b.designs]
    assert (a.chosen.order, a.chosen.h) == ((2, 1, 3, 4), 3)


def test_model_option_on_the_command_line(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["codegen", "--model", str(MODEL), "--out", str(a)]) == 0
    assert main(["codegen", "--out", str(b)]) == 0
    ja, jb = (json.loads((d / "codegen.json").read_text()) for d in (a, b))
    assert ja.pop("provenance")["design"]["model"] == "cacc2_file"
    jb.pop("provenance")
    assert ja == jb  # the same bundle: the file is the built-in model
    assert (a / "smo_bundle" / "smo_generated.c").read_bytes() == (b / "smo_bundle" / "smo_generated.c").read_bytes()


def test_params_hash_covers_the_model_file_content(tmp_path):
    m = tmp_path / "m.toml"
    m.write_text(MODEL.read_text())
    p = tmp_path / "p.toml"
    p.write_text(default_params_path().read_text().replace('model = "cacc2"', 'model = "m.toml"'))
    h1 = params_sha256(load_params(p))
    m.write_text(MODEL.read_text().replace('c = ["-L", 0, 0, 0]', 'c = ["-L - 1", 0, 0, 0]'))
    assert params_sha256(load_params(p)) != h1


def _bad(tmp_path, old, new):
    f = tmp_path / "bad_model.toml"
    text = MODEL.read_text()
    assert old in text
    f.write_text(text.replace(old, new))
    return f


@pytest.mark.parametrize("old, new, match", [
    ('"-1/tau_hat", 0, 0, 0]', '"-1/tau_hatt", 0, 0, 0]', r"A\[2\]\[2\] = '-1/tau_hatt': unknown symbol 'tau_hatt'"),
    ('E = [[0], [0], ["1/tau_hat"], [0], [0], [0]]', 'E = [[0], [0], ["1/tau_hat"], [0], [0]]',
     r"E must be \(6, 1\); got shape \(5, 1\)"),
    ('c = ["-L", 0, 0, 0]', 'c = ["-L", 0, 0]', r"c must be \(4, 1\); got shape \(3, 1\)"),
    ('name = "cacc2_file"', 'name = "cacc2_file"\nD = [[0]]', r"unknown key 'D'"),
    ('inputs = ["u_prev", "u"]', 'inputs = ["u_prev", "u_prev"]', r"inputs must be a non-empty list of distinct"),
    ('c = ["-L", 0, 0, 0]', 'c = ["-L", 0, 0, 0]\n[parameters]\nk = -2.0', r"\[parameters\]\.k must be a finite number > 0"),
    ('c = ["-L", 0, 0, 0]', 'c = ["__import__(1)", 0, 0, 0]', r"unknown symbol '__import__'"),
    ('c = ["-L", 0, 0, 0]', 'c = ["-L; 1", 0, 0, 0]', r"must be a number or an arithmetic expression"),
])
def test_bad_model_file_exits_2_naming_the_problem(tmp_path, capsys, old, new, match):
    with pytest.raises(ModelError, match=match):
        load_model_file(_bad(tmp_path, old, new))
    assert main(["enumerate", "--model", str(_bad(tmp_path, old, new)), "--out", str(tmp_path / "o")]) == 2
    assert re.search(match, capsys.readouterr().err)
    assert not (tmp_path / "o" / "design_space.json").exists()


def test_model_parameters_get_their_values(tmp_path):
    f = _bad(tmp_path, 'c = ["-L", 0, 0, 0]', 'c = ["-L - s0", 0, 0, 0]\n[parameters]\ns0 = 1.5')
    m = load_model_file(f)
    vals = parameter_values(m, load_params())
    assert m.c.xreplace(vals)[0] == sp.Rational(-11, 2)  # -L - s0 = -4 - 1.5


def test_missing_model_file_exits_2(tmp_path, capsys):
    assert main(["enumerate", "--model", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "model file" in capsys.readouterr().err
