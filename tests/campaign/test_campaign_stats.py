"""Statistics of a campaign: Clopper-Pearson intervals, quantiles, rounding (platoon_smo.campaign.stats)."""

import math

import numpy as np
import pytest
from scipy.stats import binomtest

from platoon_smo.campaign.stats import channel_names, clopper_pearson, proportion, quantiles, rounded, sig


@pytest.mark.parametrize("k,n", [(0, 1), (0, 10), (3, 10), (10, 10), (1, 10000), (0, 10000), (57, 200)])
def test_clopper_pearson_matches_scipy_binomtest_exact(k, n):
    """An independent implementation: scipy's binomtest(...).proportion_ci(method='exact')."""
    lo, hi = clopper_pearson(k, n)
    ref = binomtest(k, n).proportion_ci(confidence_level=0.95, method="exact")
    assert lo == pytest.approx(ref.low, abs=1e-12) and hi == pytest.approx(ref.high, abs=1e-12)
    assert lo <= k / n <= hi


def test_clopper_pearson_closed_forms():
    """k = 0: [0, 1 - 0.025^(1/n)]; k = n: [0.025^(1/n), 1] (the rule of three's exact version)."""
    for n in (1, 7, 10000):
        assert clopper_pearson(0, n) == (0.0, pytest.approx(1 - 0.025 ** (1 / n), rel=1e-12))
        assert clopper_pearson(n, n) == (pytest.approx(0.025 ** (1 / n), rel=1e-12), 1.0)
    assert clopper_pearson(0, 0) is None
    with pytest.raises(ValueError):
        clopper_pearson(3, 2)


def test_proportion_and_quantiles():
    p = proportion([True, False, False, True])
    assert p["k"] == 2 and p["n"] == 4 and p["estimate"] == 0.5
    assert proportion([])["estimate"] is None
    q = quantiles([np.nan, 1.0, 2.0, 3.0, np.inf])
    assert q["n"] == 3 and q["min"] == 1.0 and q["q50"] == 2.0 and q["max"] == 3.0
    assert quantiles([np.nan]) is None


def test_rounding_keeps_six_significant_digits_and_drops_non_finite():
    assert sig(0.1 + 0.2) == 0.3
    assert sig(123456789.0) == 123457000.0
    assert sig(float("nan")) is None and sig(math.inf) is None
    assert rounded({"a": [np.float64(1 / 3), np.int64(2), np.bool_(True)]}) == {"a": [0.333333, 2, True]}


def test_channel_names_follow_the_design_order():
    assert channel_names("2134:3") == ["rel_speed", "z_gap", "z_v", "z_a"]
    assert channel_names("1234:0") == ["gap", "rel_speed", "v", "a"]
