"""platoon_smo.common.numbers: the one rounding of the numbers that reach reports."""

import numpy as np

from platoon_smo.common.numbers import REPORT_SIG, readable, rnd_floats, round_floats, round_json, show, show_text


def test_show_rounds_to_four_significant_digits():
    assert show(16.3737) == "16.37" and show(1.11712) == "1.117" and show(0.000592418) == "0.0005924"
    assert show(None) == "n/a" and show(float("nan")) == "nan" and show(3) == "3" and show(1e-9) == "1.000e-9"
    assert show_text("crash at 16.3557 s, 1.11712 m/s, eq. (8), Sec. V, 60.0 s") == \
        "crash at 16.36 s, 1.117 m/s, eq. (8), Sec. V, 60.0 s"
    assert readable("y1 = ['gap', 'v'], margin 7.16666666449") == "y1 = [gap, v], margin 7.167"




def test_rnd_floats_gives_floats_rounded_to_report_sig_and_none_for_non_finite():
    """The rounding of numerical results in the attack, resim and check JSON (these values were the local
    helpers' outputs when they were replaced)."""
    values = [None, 3, -0.0, 1 / 3, np.float64(2.0000001), float("nan"), [1, 2.5, float("inf")], (0.1 + 0.2,),
              np.arange(3), np.array([[1e-9, 2 / 3], [np.nan, -1.0]]), [[1, 2], [3, 4.123456789]]]
    want = [None, 3.0, 0.0, 0.333333, 2.0, None, [1.0, 2.5, None], [0.3], [0.0, 1.0, 2.0],
            [[1e-09, 0.666667], [None, -1.0]], [[1.0, 2.0], [3.0, 4.12346]]]
    for v, w in zip(values, want):
        assert repr(rnd_floats(v)) == repr(w), v  # repr: the same types too (3.0, not 3)


def test_rnd_floats_makes_floats_where_round_floats_keeps_integers():
    assert rnd_floats([1, 2]) == [1.0, 2.0] and isinstance(rnd_floats(3), float)
    assert round_floats([1, 2]) == [1, 2] and isinstance(round_floats(3), int)


def test_round_json_makes_keys_strings_and_numpy_scalars_python_ones():
    """The JSON rounding of simulate, faults and the campaign (these values were the copies' outputs when
    round_json replaced them)."""
    obj = {1: np.array([1 / 3, np.inf, -0.0]), "n": np.int64(2), "b": np.bool_(True), "t": (1, 2.5, None, "x"),
           "nested": [{"q": np.float32(0.1)}, np.array(3.0), np.arange(3)], (1, 2): "key"}
    want = {"1": [0.333333, None, 0.0], "n": 2, "b": True, "t": [1, 2.5, None, "x"],
            "nested": [{"q": 0.1}, 3.0, [0, 1, 2]], "(1, 2)": "key"}
    got = round_json(obj)
    assert repr(got) == repr(want)
    assert type(got["n"]) is int and type(got["b"]) is bool
    assert round_json(obj, 3)["1"] == [0.333, None, 0.0] and round_json({"x": 1 / 3}, REPORT_SIG) == {"x": 0.333333}
