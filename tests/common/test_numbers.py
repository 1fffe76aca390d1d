"""platoon_smo.common.numbers: the one rounding of the numbers that reach reports."""

import numpy as np

from platoon_smo.common.numbers import REPORT_SIG, readable, rnd, rnd_floats, round_floats, round_json, show, show_text


def test_show_rounds_to_four_significant_digits():
    assert show(16.3737) == "16.37" and show(1.11712) == "1.117" and show(0.000592418) == "0.0005924"
    assert show(None) == "n/a" and show(float("nan")) == "nan" and show(3) == "3" and show(1e-9) == "1.000e-9"
    assert show_text("crash at 16.3557 s, 1.11712 m/s, eq. (8), Sec. V, 60.0 s") == \
        "crash at 16.36 s, 1.117 m/s, eq. (8), Sec. V, 60.0 s"
    assert readable("y1 = ['gap', 'v'], margin 7.16666666449") == "y1 = [gap, v], margin 7.167"




def _local_rounding(x):
    """The helper attack/resim.py, attack/summary.py and simulation/checks.py each had before rnd_floats."""
    if x is None:
        return None
    if isinstance(x, (list, tuple, np.ndarray)):
        return [_local_rounding(v) for v in np.asarray(x, dtype=float).tolist()]
    return rnd(x, REPORT_SIG)


def test_rnd_floats_is_the_local_helpers_it_replaced():
    values = [None, 3, -0.0, 1 / 3, np.float64(2.0000001), float("nan"), [1, 2.5, float("inf")], (0.1 + 0.2,),
              np.arange(3), np.array([[1e-9, 2 / 3], [np.nan, -1.0]]), [[1, 2], [3, 4.123456789]]]
    for v in values:
        got, want = rnd_floats(v), _local_rounding(v)
        assert repr(got) == repr(want), v  # repr: the same types too (3.0, not 3)


def test_rnd_floats_makes_floats_where_round_floats_keeps_integers():
    assert rnd_floats([1, 2]) == [1.0, 2.0] and isinstance(rnd_floats(3), float)
    assert round_floats([1, 2]) == [1, 2] and isinstance(round_floats(3), int)


def _local_json_rounding(obj, digits=REPORT_SIG):
    """The copy simulation/run.py and campaign/stats.py each had before round_json."""
    if isinstance(obj, dict):
        return {str(k): _local_json_rounding(v, digits) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_local_json_rounding(v, digits) for v in obj]
    if isinstance(obj, np.ndarray):
        return _local_json_rounding(obj.tolist(), digits)
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return rnd(obj, digits)
    return obj


def test_round_json_is_the_copies_it_replaced():
    obj = {1: np.array([1 / 3, np.inf, -0.0]), "n": np.int64(2), "b": np.bool_(True), "t": (1, 2.5, None, "x"),
           "nested": [{"q": np.float32(0.1)}, np.array(3.0), np.arange(3)], (1, 2): "key"}
    for digits in (REPORT_SIG, 3, 12):
        assert repr(round_json(obj, digits)) == repr(_local_json_rounding(obj, digits))
