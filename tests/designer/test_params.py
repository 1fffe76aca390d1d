"""Every kind of bad parameter file fails with one clear message naming the key, the value and what is expected."""

import math
import re

import pytest

from platoon_smo.common.errors import ParameterError
from platoon_smo.designer.params import default_params_path, load_params

BASE = default_params_path().read_text()


def write(tmp_path, text):
    p = tmp_path / "p.toml"
    p.write_text(text)
    return p


def replace(old, new):
    assert old in BASE, old
    return BASE.replace(old, new, 1)


def test_table1_loads_with_paper_values(params):
    # paper, Table 1
    assert params.tau_prev == 0.1 and params.tau == 0.1 and params.L == 4.0 and params.r_tau == 1.1
    assert params.rho == (11.5, 11.0, 11.0, 11.0)
    assert params.a_fil == (-5.0,) * 4
    assert math.isclose(params.tau_hat, 0.11)
    assert params.exact("r_tau") * params.exact("tau_prev") == __import__("sympy").Rational(11, 100)


def test_params_are_frozen(params):
    with pytest.raises(Exception):
        params.tau = 1.0
    with pytest.raises(TypeError):
        params.initial["p"] = 0.0


@pytest.mark.parametrize("old, new, match", [
    ("tau = 0.1 ", "tau = -0.1 ", r"\[vehicle\]\.tau must be > 0; got -0\.1"),
    ("tau_prev = 0.1", "tau_prev = 0.0", r"\[vehicle\]\.tau_prev must be > 0; got 0\.0"),
    ("r_tau_bounds = [1.0, 1.2]", "r_tau_bounds = [1.2, 1.0]", r"r_tau_bounds must be \[lo, hi\] with 0 < lo < hi"),
    ("r_tau_bounds = [1.0, 1.2]", "r_tau_bounds = [1.2, 1.5]", r"must bracket \[vehicle\]\.r_tau = 1\.1"),
    ("r_tau_bounds = [1.0, 1.2]", "r_tau_bounds = [1.0]", r"r_tau_bounds must be \[lo, hi\]"),
    ("a_fil = [-5.0, -5.0, -5.0, -5.0]", "a_fil = [-5.0, 5.0, -5.0, -5.0]",
     r"\[observer\]\.a_fil\[1\] must be < 0 \(the diagonal gain must be negative definite\); got 5\.0"),
    ("A_nu = [-1.0, -1.0, -1.0, -1.0]", "A_nu = [1.0, 1.0, 1.0, 1.0]", r"A_nu\[0\] must be < 0"),
    ("A22s = [-1.0, -1.0, -1.0, -1.0]", "A22s = [0.0, -1.0, -1.0, -1.0]", r"A22s\[0\] must be < 0"),
    ("L = 4.0", "L = nan", r"\[vehicle\]\.L must be finite; got nan"),
    ("L = 4.0", "L = inf", r"\[vehicle\]\.L must be finite; got inf"),
    ("kp = 0.2", "kp = -inf", r"\[controller\]\.kp must be finite"),
    ("rho = [11.5, 11.0, 11.0, 11.0]", "rho = [11.5, nan, 11.0, 11.0]", r"\[observer\]\.rho\[1\] must be finite"),
    ("rho = [11.5, 11.0, 11.0, 11.0]", "rho = [11.5, 11.0, 11.0]", r"same length p"),
    ("kd = 0.7", "kd = \"fast\"", r"\[controller\]\.kd must be a number; got 'fast'"),
    ("kd = 0.7", "kd = 0.7\nki = 1.0", r"unknown key \[controller\]\.ki"),
    ("kd = 0.7", "# kd = 0.7", r"missing key \[controller\]\.kd"),
    ('model = "cacc2"', 'model = "cacc2"\nspeed = 3', r"unknown key 'speed' at top level"),
    ("seed = 1 ", "seed = 1.5 ", r"\[simulation\]\.seed must be an integer; got 1\.5"),
    ('method = "rk4"', 'method = "heun"', r"\[simulation\]\.method must be 'euler' or 'rk4'; got 'heun'"),
    ("dt = 1e-4", "dt = 0.0", r"\[simulation\]\.dt must be in \(0, 0\.1\]"),
    ("zeta_bar = [0.15, 0.3, 0.03, 0.15]", "zeta_bar = [0.15, -0.3, 0.03, 0.15]", r"zeta_bar\[1\] must be >= 0"),
])
def test_bad_value_is_named(tmp_path, old, new, match):
    with pytest.raises(ParameterError, match=match):
        load_params(write(tmp_path, replace(old, new)))


def test_missing_table(tmp_path):
    text = re.sub(r"\[controller\].*?\n\n", "", BASE, flags=re.S)
    with pytest.raises(ParameterError, match=r"missing table \[controller\]"):
        load_params(write(tmp_path, text))


def test_unreadable_toml(tmp_path):
    with pytest.raises(ParameterError, match=r"is not valid TOML"):
        load_params(write(tmp_path, "model = \n[[["))


def test_missing_file(tmp_path):
    with pytest.raises(ParameterError, match=r"cannot read parameter file"):
        load_params(tmp_path / "nope.toml")


def test_not_utf8(tmp_path):
    p = tmp_path / "p.toml"
    p.write_bytes(b"\xff\xfe model")
    with pytest.raises(ParameterError, match=r"cannot read parameter file"):
        load_params(p)


@pytest.mark.parametrize("value, match", [
    ('["gap", "gap"]', r"sensors must be a non-empty list of distinct output names"),
    ("[]", r"sensors must be a non-empty list"),
    ('"gap"', r"sensors must be a non-empty list"),
])
def test_bad_sensor_list(tmp_path, value, match):
    with pytest.raises(ParameterError, match=match):
        load_params(write(tmp_path, replace('model = "cacc2"', f'model = "cacc2"\nsensors = {value}')))


def test_unknown_sensor_is_rejected_when_the_file_is_loaded(tmp_path):
    """An unknown sensor is bad input of the parameter file (every command exits 2 before computing)."""
    with pytest.raises(ParameterError, match=r"sensors: sensors must be distinct outputs of model 'cacc2'.*'lidar'"):
        load_params(write(tmp_path, replace('model = "cacc2"', 'model = "cacc2"\nsensors = ["gap", "lidar"]')))


def test_vectors_must_have_one_entry_per_sensor(tmp_path):
    with pytest.raises(ParameterError, match=r"measures p = 2 outputs \['gap', 'v'\] but the per-channel vectors"):
        load_params(write(tmp_path, replace('model = "cacc2"', 'model = "cacc2"\nsensors = ["gap", "v"]')))
