"""The C API keeps its contract under every configuration smo_check_config accepts.

With the plausibility limits at +-INFINITY ("no limit") any finite input is legal.  smo_update then still
accepts every sample and leaves a state that smo_check_state and smo_save accept: a sample whose step (or
trust point) would leave the state bound SMO_STATE_ABS_MAX is a numeric fault, bridged like a NaN.  rho is
bounded by SMO_RHO_MAX (nu_fil, which reaches rho, is part of the state).  Every error return of every
entry point leaves the state unchanged.  All through the compiled bundle (ctypes binding).
"""

from __future__ import annotations

import ctypes as C
import re
import shutil

import numpy as np
import pytest

from platoon_smo.codegen.binding import EVENTS, PHASES, Observer
from platoon_smo.common.errors import ParameterError, SignalError
from platoon_smo.designer.numeric import numeric_design

pytestmark = pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None,
                                reason="needs make and a C compiler")

DT = 1e-3
Y0 = np.array([7.45, 0.0, 8.0, 0.0])  # Table 1's initial measurement (gap, rel_speed, v, a)
NO_LIMITS = {"u_lo": [-np.inf] * 2, "u_hi": [np.inf] * 2, "y_lo": [-np.inf] * 4, "y_hi": [np.inf] * 4}
HUGE = [1e308, -1e308, np.finfo(float).max, 1e300, -1e200, 1e20, 1e12]


@pytest.fixture(scope="module")
def bundle(tmp_path_factory, built_bundle):
    d = tmp_path_factory.mktemp("contract")
    built_bundle(d, numeric_design(), ["libsmo.so"], dt=DT, method="euler", example=False)
    return d


@pytest.fixture(scope="module")
def bounds(bundle):
    """SMO_STATE_ABS_MAX, SMO_NUFIL_RTOL of the bundle's smo_api.h, and SMO_RHO_MAX as the header defines it."""
    hdr = (bundle / "smo_api.h").read_text()
    val = {m.group(1): float(m.group(2)) for m in re.finditer(r"#define SMO_(STATE_ABS_MAX|NUFIL_RTOL) (\S+)", hdr)}
    assert "#define SMO_RHO_MAX (SMO_STATE_ABS_MAX / (1.0 + SMO_NUFIL_RTOL))" in hdr
    return val["STATE_ABS_MAX"], val["STATE_ABS_MAX"] / (1.0 + val["NUFIL_RTOL"])


def _drive(n, seed=0):
    rng = np.random.default_rng(seed)
    U = rng.normal(0.0, 0.2, (n, 2))
    Y = np.tile(Y0, (n, 1)) + rng.uniform(-1, 1, (n, 4)) * np.array([0.015, 0.03, 0.003, 0.015])
    return U, Y


def _armed(bundle, **cfg):
    obs = Observer(bundle)
    obs.init(y_meas=Y0, **cfg)
    c = obs.default_config()
    U, Y = _drive(c["n_window"] + c["n_hold"] + 200)
    obs.run_update(U, Y)
    assert obs.state().phase == PHASES["normal"]
    return obs


def _valid(obs) -> bool:
    return obs.lib.smo_check_state(obs._state) == 0


@pytest.mark.parametrize("value", HUGE)
@pytest.mark.parametrize("field", ["u_prev", "u", "gap", "rel_speed", "v", "a"])
def test_update_without_limits_accepts_a_huge_input_and_keeps_a_saveable_state(bundle, field, value):
    obs = _armed(bundle, **NO_LIMITS)
    u, y = np.zeros(2), Y0.copy()
    i = ["u_prev", "u", "gap", "rel_speed", "v", "a"].index(field)
    (u if i < 2 else y)[i % 2 if i < 2 else i - 2] = value
    out = obs.update(u, y)  # raises on any error code
    assert _valid(obs)
    obs.save()  # raises if smo_save refuses
    if out["events"] & EVENTS["unusable"]:
        assert out["events"] & EVENTS["numeric"] and out["alarm"] == 0
    # healthy samples afterwards: the policy re-arms, the state stays valid
    c = obs.default_config()
    U, Y = _drive(c["n_window"] + c["n_hold"] + 100, seed=1)
    res = obs.run_update(U, Y)
    assert _valid(obs) and res["phase"][-1] == PHASES["normal"]


@pytest.mark.parametrize("value", [1e308, 1e300])
def test_a_sample_no_trust_point_can_use_is_bridged_like_a_nan(bundle, value):
    """y = 1e300 without limits: the step and the trust point from it both leave the state bound, so the
    sample is bridged (UNUSABLE | NUMERIC) and the observer is where a NaN sample would have left it."""
    huge, nan = _armed(bundle, **NO_LIMITS), _armed(bundle, **NO_LIMITS)
    y = Y0.copy()
    y[0] = value
    out = huge.update([0.0, 0.0], y)
    y[0] = np.nan
    ref = nan.update([0.0, 0.0], y)
    assert out["events"] == EVENTS["unusable"] | EVENTS["numeric"]
    assert ref["events"] == EVENTS["unusable"] | EVENTS["nonfinite"]
    a, b = huge.state(), nan.state()
    assert (a.k, a.phase, a.gap, a.gap_soft) == (b.k, b.phase, b.gap, b.gap_soft) and a.phase == PHASES["coast"]
    for x, z in zip(huge.get_internal(), nan.get_internal()):
        assert np.array_equal(x, z)


def test_a_huge_input_on_u_is_a_trust_point_or_a_bridge_never_an_error(bundle):
    """u_prev = 1e300: the step leaves the bound, a trust point from y (usable) is tried, the step fails
    again, and the sample is bridged; the state before it is kept."""
    obs = _armed(bundle, **NO_LIMITS)
    s0, ev0 = obs.get_internal()
    out = obs.update([1e300, 0.0], Y0)
    assert out["events"] & EVENTS["unusable"] and out["events"] & EVENTS["numeric"]
    assert not out["events"] & EVENTS["trust_point"]
    s1, _ = obs.get_internal()
    assert np.array_equal(s0, s1) or obs.default_config()["n_short"] > 0  # not coasted unless n_short > 0
    assert _valid(obs)


def test_rho_beyond_the_state_bound_is_refused_and_rho_at_it_keeps_the_state_saveable(bundle, bounds):
    abs_max, rho_max = bounds
    obs = Observer(bundle)
    for rho in (np.nextafter(rho_max, np.inf), 1e12, np.inf, np.nan):
        with pytest.raises(ParameterError, match="rejected"):
            obs.init(y_meas=Y0, rho=[rho] * 4)
    obs.init(y_meas=Y0, rho=[rho_max] * 4, **NO_LIMITS)
    U, Y = _drive(10_000, seed=3)
    Y[5000:, 2] += 3.0  # an attack on v: nu_fil leaves 0
    for k in range(0, 10_000, 1000):
        obs.run_update(U[k:k + 1000], Y[k:k + 1000])
        assert _valid(obs), f"state invalid after {k + 1000} samples"
    obs.save()
    s, _ = obs.get_internal()
    assert np.all(np.abs(s) <= abs_max)


def _state_after_error(obs, call) -> tuple[int, bool]:
    before = obs.state_bytes()
    rc = call()
    return rc, obs.state_bytes() == before


def test_every_error_return_leaves_the_state_unchanged(bundle):
    obs = _armed(bundle, **NO_LIMITS)
    lib, st = obs.lib, obs._state
    dp = C.POINTER(C.c_double)

    def arr(x):
        a = np.ascontiguousarray(x, dtype=float)
        return a, a.ctypes.data_as(dp)

    (_u, up), (_y, yp) = arr([0.0, 0.0]), arr(Y0)  # the arrays stay referenced while their pointers are used
    out = obs.Output()
    cfg = obs._cfg_struct(NO_LIMITS)
    cases = {
        "update NULL u": (lambda: lib.smo_update(st, None, yp, C.byref(out)), -1),
        "update NULL y": (lambda: lib.smo_update(st, up, None, C.byref(out)), -1),
        "step NULL y": (lambda: lib.smo_step(st, up, None, C.byref(out)), -1),
        "resync NULL": (lambda: lib.smo_resync(st, None), -1),
    }
    for what, (call, code) in cases.items():
        rc, same = _state_after_error(obs, call)
        assert rc == code and same, what
    for val, code in ((np.nan, -2), (1e300, -5)):  # no limits: 1e300 is a numeric fault, NaN non-finite
        yb, ybp = arr(np.where(np.arange(4) == 0, val, Y0))
        calls = [("resync", lambda: lib.smo_resync(st, ybp)),
                 ("init_from_measurement", lambda: lib.smo_init_from_measurement(st, C.byref(cfg), ybp))]
        if code == -2:
            calls.append(("step", lambda: lib.smo_step(st, up, ybp, C.byref(out))))
        for what, call in calls:
            rc, same = _state_after_error(obs, call)
            assert rc == code and same, f"{what} with y[0] = {val}"
    xt, xtp = arr(np.full(obs.dims[3], 1e300))  # a trusted initial state beyond the bound
    z0, z0p = arr(np.zeros(obs.dims[1]))
    rc, same = _state_after_error(obs, lambda: lib.smo_init(st, C.byref(cfg), xtp, z0p))
    assert rc == -5 and same
    # the counter exhausted: smo_update and smo_step refuse with SMO_ERR_ARG
    s, ev = obs.get_internal()
    ev[0] = 2.0 ** 53 - 1
    ev[1 + obs.p:1 + 2 * obs.p] = 0.0
    obs.set_internal(s, ev)
    for what, call in (("update", lambda: lib.smo_update(st, up, yp, C.byref(out))),
                       ("step", lambda: lib.smo_step(st, up, yp, C.byref(out)))):
        rc, same = _state_after_error(obs, call)
        assert rc == -7 and same, what
    # an uninitialised state
    blank = (C.c_char * len(obs._state))()
    rc = lib.smo_update(blank, up, yp, C.byref(out))
    assert rc == -9 and bytes(blank) == bytes(len(obs._state))
    with pytest.raises(SignalError):
        obs.step([0.0, 0.0], [np.nan, 0, 0, 0])


def test_the_raw_step_has_no_state_bound_and_the_policy_step_has(bundle):
    """smo_step is the paper's detector as it is: a finite result is committed even beyond SMO_STATE_ABS_MAX
    (documented; the fault study's legacy mode relies on it), while smo_update bridges the same sample."""
    raw, pol = _armed(bundle, **NO_LIMITS), _armed(bundle, **NO_LIMITS)
    assert raw.step_code([1e300, 0.0], Y0) == 0 and not _valid(raw)
    out = pol.update([1e300, 0.0], Y0)
    assert out["events"] & EVENTS["numeric"] and _valid(pol)


def _random_config(rng, default):
    cfg = {"rho": list(10.0 ** rng.uniform(-3, 8, 4)),
           "ratio": [float(rng.choice([1.0, 1.5, 40.0, np.inf])) for _ in range(4)],
           "t_bar": [float(rng.choice([0.0, 1e-3, 2.0, np.inf])) for _ in range(4)],
           "epsilon": float(rng.choice([0.0, 1e-3, 1.0, 1e300])),
           "threshold_mode": str(rng.choice(["once", "printed"])),
           "n_window": int(rng.integers(0, 40)), "n_hold": int(rng.integers(0, 40)),
           "n_short": int(rng.integers(0, 20)), "n_reach": int(rng.integers(0, 10)),
           "n_stuck": int(rng.choice([0, 3]))}
    cfg.update(NO_LIMITS)
    return cfg


def test_random_legal_configurations_and_hostile_inputs_keep_the_contract(bundle):
    """Seeded: 12 configurations smo_check_config accepts, 600 samples each of healthy values mixed with
    NaN, +-Inf, huge, tiny and denormal ones.  Every sample is accepted and the state stays valid."""
    rng = np.random.default_rng(20)
    hostile = np.array([np.nan, np.inf, -np.inf, 1e308, -1e308, 1e300, 1e15, -1e9, 5e-324, 0.0, 1e6])
    default = Observer(bundle).default_config()
    for case in range(12):
        obs = Observer(bundle)
        obs.init(y_meas=Y0, **_random_config(rng, default))
        U, Y = _drive(600, seed=case)
        bad = rng.random((600, 6)) < 0.05
        vals = rng.choice(hostile, size=(600, 6))
        U = np.where(bad[:, :2], vals[:, :2], U)
        Y = np.where(bad[:, 2:], vals[:, 2:], Y)
        for k in range(600):
            obs.update(U[k], Y[k])
            assert _valid(obs), f"configuration {case}: state invalid after sample {k} (u={U[k]}, y={Y[k]})"
        obs.save()


@pytest.mark.parametrize("k_new", [0, 3, 49])
def test_set_internal_lowering_the_counter_keeps_a_valid_state(bundle, k_new):
    """50 samples of a constant y~ count 50 equal samples per channel (stuck detection); smo_set_internal with a
    lower counter clamps that count with the other counter-bound fields, so smo_check_state and smo_save accept
    the state, and the observer runs on."""
    obs = Observer(bundle)
    obs.init(y_meas=Y0)
    for _ in range(50):
        obs.update([0.0, 0.0], Y0)
    assert min(obs.state().n_same) == 50
    s, ev = obs.get_internal()
    ev[0] = float(k_new)
    ev[1 + obs.p:1 + 2 * obs.p] = 0.0  # the event starts within [0, k]
    obs.set_internal(s, ev)
    assert obs.state().k == k_new and _valid(obs)
    obs.save()
    obs.update([0.0, 0.0], Y0)
    assert _valid(obs)


def test_a_window_whose_residual_sum_would_leave_the_bound_restarts_from_the_sample(bundle):
    """Without limits, a trust-point window fed a = 5e8 (half the state bound): the window's residual sum
    would leave the bound.  Each time, that is a numeric fault and a trust point from the sample (never a
    residual silently left out of the window's mean, never a correction reported that was not applied).
    While the input stays that far from the model the window restarts; once it is plausible again, the
    window ends and the detector re-arms."""
    obs = Observer(bundle)
    obs.init(y_meas=Y0, **NO_LIMITS)
    c = obs.default_config()
    n_bad = 300
    U, Y = _drive(n_bad + c["n_window"] + c["n_hold"] + 200, seed=4)
    Y[:n_bad, 3] += 5e8
    res = obs.run_update(U, Y)
    ph, ev = res["phase"], res["events"]
    numeric = (ev & EVENTS["numeric"]) != 0
    assert numeric[:n_bad].sum() >= 2 and np.all(ev[numeric] & EVENTS["trust_point"])
    assert not np.any(ev[:n_bad] & EVENTS["correction"]) and np.all(ph[:n_bad] == PHASES["window"])
    assert ph[-1] == PHASES["normal"] and np.any(ev[n_bad:] & EVENTS["correction"])
    assert _valid(obs)
    obs.save()
