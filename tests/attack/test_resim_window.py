"""A re-simulation that ends before the detector is judged is refused with a clear error, not a traceback."""

from types import SimpleNamespace

import numpy as np
import pytest

from platoon_smo.attack.resim import loop_metrics
from platoon_smo.common.errors import SignalError


def _run(n=31, dt=0.1, crash=-1, alarm=-1):
    p = 4
    return SimpleNamespace(t=np.arange(n) * dt, dt=dt, first_crash=np.array([crash]), first_alarm=np.array([alarm]),
                           crash_rel_speed=np.array([-1.0]), threshold=np.ones((n, p)), threshold_lo=-np.ones((n, p)),
                           nu_fil=np.zeros((n, p)), gap=np.full(n, 5.0))


@pytest.mark.parametrize("kw, word", [({}, "ends at 3 s"), ({"n": 100, "crash": 20}, "crashes at 2 s")])
def test_a_run_that_stops_before_the_detector_is_judged_names_both_times(kw, word):
    with pytest.raises(SignalError, match=word + r".*max\(start, t_transient\) = 5 s"):
        loop_metrics(_run(**kw), t_from=1.0, t_transient=5.0)


def test_a_run_past_the_transient_is_judged_on_the_samples_after_it():
    m = loop_metrics(_run(n=100), t_from=1.0, t_transient=5.0)
    assert m["undetected"] and m["from_time"] == 5.0 and m["threshold_margin"] == 1.0
