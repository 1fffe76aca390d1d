"""sim_driver.c draws each noise value from the hold block k / hold, computed once per sample: the measured
y~ is the true output plus platoon_smo.simulation.noise's value, bit for bit, for any hold and link."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from platoon_smo.designer.numeric import numeric_design
from platoon_smo.simulation.driver import build_driver
from platoon_smo.simulation.loop import LoopInputs
from platoon_smo.simulation.noise import noise_block
from platoon_smo.simulation.plant import build_platoon

ZB = np.array([0.15, 0.3, 0.03, 0.15])


@pytest.fixture(scope="module")
def loop(params, build_root):
    """The compiled loop of Table 1's design, generated and loaded once for the parametrisations below."""
    return build_driver(numeric_design(params=params), build_root=build_root)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
@pytest.mark.parametrize("n, link, hold", [(2, 1, 1), (2, 1, 3), (4, 2, 7), (4, 3, 10)])
def test_compiled_noise_is_the_numpy_noise_bit_for_bit(params, loop, n, link, hold):
    pl = build_platoon(params, n)
    K = 400
    inp = LoopInputs(K, link, np.zeros(K), np.zeros((K, 4)), -1, np.zeros(K), 11, hold, ZB, 10)
    r = loop.run(pl, inp)
    s = r.pair  # (K, 2, 4): car link-1 and car link at t_k, before the update
    # the same double operations as sim_driver.c: y = [gap, rel, v, a] then y += noise
    y_true = np.column_stack([s[:, 0, 0] - s[:, 1, 0] - pl.L, s[:, 0, 1] - s[:, 1, 1], s[:, 1, 1], s[:, 1, 2]])
    z = noise_block(11, 0, K, n - 1, ZB, hold=hold)[:, link - 1]
    assert np.array_equal(r.y_meas, y_true + z)
