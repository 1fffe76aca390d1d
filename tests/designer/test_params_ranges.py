"""Every number of a parameter file has a range with a reason (designer.params.RANGES), and the
fixed step must integrate the model's real poles stably (STABLE_STEP)."""

from __future__ import annotations

import dataclasses

import pytest

from platoon_smo.common.errors import ParameterError
from platoon_smo.designer.params import RANGES, SCHEMA, STABLE_STEP


def test_every_number_has_a_range_with_a_reason():
    for table, keys in SCHEMA.items():
        for key, kind in keys.items():
            if kind in ("float", "vector", "pair"):
                rng = RANGES.get((table, key)) or RANGES.get((table, "*"))
                assert rng is not None, f"[{table}].{key} has no range"
                lo, hi, _, why = rng
                assert lo < hi and why, (table, key)


def _cases():
    for (table, key), (lo, hi, _, _) in sorted(RANGES.items()):
        if table in ("initial", "bounds") or key in ("r_tau_bounds", "r_tau", "dt", "t_end"):
            continue  # checked below, or coupled to other keys
        yield pytest.param(key, lo, hi, id=f"{table}.{key}")


@pytest.mark.parametrize("key, lo, hi", list(_cases()))
def test_values_just_outside_the_range_are_refused(params, key, lo, hi):
    v = getattr(params, key)
    # below lo = 0 the sign checks of Params speak first (their messages are tested in test_params.py)
    for bad in [hi * 10 if hi > 0 else hi / 10] + ([lo / 10 if lo > 0 else lo * 10 - 1] if lo != 0 else []):
        new = tuple(bad for _ in v) if isinstance(v, tuple) else bad
        with pytest.raises(ParameterError, match=rf"{key}(\[0\])? must be in \["):
            dataclasses.replace(params, **{key: new})
    for good in (lo, hi):
        new = tuple(good for _ in v) if isinstance(v, tuple) else good
        try:
            dataclasses.replace(params, **{key: new})
        except ParameterError as exc:  # only the coupled checks may object to a value at the edge
            assert "must be in [" not in str(exc), exc


def test_initial_state_and_bounds_are_bounded(params):
    with pytest.raises(ParameterError, match=r"\[initial\]\.v must be in \[-1e\+06, 1e\+06\]"):
        dataclasses.replace(params, initial={**params.initial, "v": 1e7})
    with pytest.raises(ParameterError, match=r"\[bounds\]\.Delta_y_bar\[2\] must be in \[0, 1e\+06\]"):
        dataclasses.replace(params, Delta_y_bar=(10.0, 10.0, 1e9, 10.0))


@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_the_step_must_integrate_the_fastest_pole_stably(params, method):
    limit = STABLE_STEP[method]
    tau = 0.01  # pole 1/tau = 100 1/s, the fastest
    ok = dataclasses.replace(params, tau=tau, dt=0.99 * limit * tau, method=method)
    assert ok.dt < limit * tau
    with pytest.raises(ParameterError, match=rf"{method} is unstable for \|pole\| dt > {limit}"):
        dataclasses.replace(params, tau=tau, dt=1.01 * limit * tau, method=method)


@pytest.mark.parametrize("seed", [-1, 2 ** 63, 2 ** 64 + 1])
def test_seed_outside_63_bits_is_refused(params, seed):
    with pytest.raises(ParameterError, match="seed must be"):
        dataclasses.replace(params, seed=seed)
