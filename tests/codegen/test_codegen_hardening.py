"""The hardened C API: plausibility limits, the integer counter, validated checkpoints, zeroed
padding, the prefix (two bundles in one binary), and the fault policy's mechanics (smo_update).

Each test feeds the C through the ctypes binding or a small C program and states what the raw
use of the bundle (no limits, no validation: the legacy mode) does where that is the point
(see bench/repro_raw_bundle_failures.py).
"""

from __future__ import annotations

import ctypes as C
import shutil
import subprocess

import numpy as np
import pytest

from platoon_smo.codegen.binding import EVENTS, PHASES, Observer
from platoon_smo.codegen.bundle import LIBRARY_SOURCES, write_bundle
from platoon_smo.codegen.observer import layout
from platoon_smo.codegen.trust import physical_limits
from platoon_smo.common.errors import ParameterError, SignalError
from platoon_smo.designer.numeric import numeric_design

pytestmark = pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None,
                                reason="needs make and a C compiler")

DT = 1e-3
Y0 = np.array([7.45, 0.0, 8.0, 0.0])  # Table 1's initial measurement (gap, rel_speed, v, a)


@pytest.fixture(scope="module")
def nd():
    return numeric_design()


@pytest.fixture(scope="module")
def bundle(nd, tmp_path_factory, built_bundle):
    d = tmp_path_factory.mktemp("hard")
    built_bundle(d, nd, ["libsmo.so"], dt=DT, method="euler", example=False)
    return d


def _drive(n, seed=0):
    """A smooth healthy-looking input: constant speed, small noise (not a plant: API mechanics only)."""
    rng = np.random.default_rng(seed)
    U = np.zeros((n, 2))
    Y = np.tile(Y0, (n, 1)) + rng.uniform(-1, 1, (n, 4)) * np.array([0.15, 0.3, 0.03, 0.15]) * 0.1
    return U, Y


# ---- plausibility limits -------------------------------------------------------------------------------
@pytest.mark.parametrize("where, value", [(("u", 0), 1e3), (("u", 0), 1e50), (("u", 0), 1e300), (("u", 1), -1e3),
                                          (("y", 0), 1e3), (("y", 1), -1e300), (("y", 2), 1e50), (("y", 3), 25.0)])
def test_implausible_input_is_rejected_with_a_distinct_code_and_no_state_change(bundle, where, value):
    obs = Observer(bundle)
    obs.init(y_meas=Y0)
    before = obs.state_bytes()
    u, y = np.zeros(2), Y0.copy()
    (u if where[0] == "u" else y)[where[1]] = value
    assert obs.step_code(u, y) == -8  # SMO_ERR_IMPLAUSIBLE
    assert obs.state_bytes() == before
    # and the policy step bridges it instead
    out = obs.update(u, y)
    assert out["events"] & EVENTS["implausible"] and out["alarm"] == 0


def test_limits_are_derived_from_the_parameters(nd, bundle):
    lim = physical_limits(nd)
    cfg = Observer(bundle).default_config()
    P = nd.params
    # gap: [-L - Delta_bar - zeta_bar, 250 + Delta_bar + zeta_bar]; u: +-(10 + Delta_u_bar)
    assert cfg["y_lo"][0] == -P.L - P.Delta_y_bar[0] - P.zeta_bar[0] == lim.y_lo[0]
    assert cfg["y_hi"][0] == 250.0 + P.Delta_y_bar[0] + P.zeta_bar[0]
    assert cfg["u_hi"][0] == 10.0 + P.Delta_u_bar and cfg["u_lo"][1] == -(10.0 + P.Delta_u_bar)
    # every attack within ass:bound on top of a physical value passes
    y = np.array([250.0, 140.0, 70.0, 10.0]) + np.array(P.Delta_y_bar) + np.array(P.zeta_bar)
    assert np.all(y <= cfg["y_hi"])


def test_limits_can_be_configured_and_bad_ones_are_rejected(bundle):
    obs = Observer(bundle)
    obs.init(y_meas=Y0, u_hi=[np.inf, np.inf], u_lo=[-np.inf, -np.inf])
    assert obs.step_code([1e300, 0.0], Y0) == 0  # limits off: accepted (the legacy mode's behaviour)
    with pytest.raises(ParameterError, match="rejected"):
        obs.init(y_meas=Y0, y_lo=[1.0, -1, -1, -1], y_hi=[1.0, 1, 1, 1])


# ---- counter, padding ----------------------------------------------------------------------------------
def test_integer_counter_and_zeroed_padding(bundle):
    a, b = Observer(bundle), Observer(bundle)
    C.memset(a._state, 0xA5, len(a._state))
    C.memset(b._state, 0x00, len(b._state))
    a.init(y_meas=Y0)
    b.init(y_meas=Y0)
    assert a.state_bytes() == b.state_bytes()  # memcmp-equal whatever the buffer held before
    U, Y = _drive(50)
    a.run_update(U, Y)
    b.run_update(U, Y)
    assert a.state_bytes() == b.state_bytes()
    assert a.state().k == 50 and a.get_internal()[1][0] == 50.0


def test_default_config_null_is_an_error(bundle):
    obs = Observer(bundle)
    assert obs.lib.smo_default_config(None) == -1  # SMO_ERR_NULL, like the rest of the API


# ---- validated checkpoints -----------------------------------------------------------------------------
def _corrupt(obs, what):
    s, ev = obs.get_internal()
    L = obs
    p = L.p
    if what == "k=-1":
        ev[0] = -1.0
    elif what == "k=0.5":
        ev[0] = 0.5
    elif what == "k=1e300":
        ev[0] = 1e300
    elif what == "k=2^53":
        ev[0] = 2.0 ** 53
    elif what == "sign=2":
        ev[1] = 2.0
    elif what == "k_start>k":
        ev[1 + p] = ev[0] + 1
    elif what == "k_start=0.5":
        ev[1 + p] = 0.5
    elif what == "threshold>rho":
        ev[1 + 4 * p] = 1e6
    elif what == "threshold0<-rho":
        ev[1 + 3 * p] = -1e6
    elif what == "nu_fil>rho":
        s[L.h + L.nx] = 1e3
    elif what == "state=1e300":
        s[L.h] = 1e300
    return s, ev


CORRUPTIONS = ["k=-1", "k=0.5", "k=1e300", "k=2^53", "sign=2", "k_start>k", "k_start=0.5", "threshold>rho",
               "threshold0<-rho", "nu_fil>rho", "state=1e300"]


@pytest.mark.parametrize("what", CORRUPTIONS)
def test_set_internal_rejects_corrupt_vectors_and_later_steps_run(bundle, what):
    """k = -1, 0.5 or 1e300 is refused; accepted, every later step would fail (SMO_ERR_NUMERIC)."""
    obs = Observer(bundle)
    obs.init(y_meas=Y0)
    U, Y = _drive(300)
    obs.run(U[:200], Y[:200])
    before = obs.state_bytes()
    s, ev = _corrupt(obs, what)
    with pytest.raises(SignalError, match="SMO_ERR_CHECKPOINT"):
        obs.set_internal(s, ev)
    assert obs.state_bytes() == before
    obs.run(U[200:], Y[200:])  # no wedge


@pytest.mark.parametrize("what", CORRUPTIONS + ["checksum", "design_id", "version", "cfg"])
def test_restore_rejects_corrupt_checkpoints(bundle, what):
    obs = Observer(bundle)
    obs.init(y_meas=Y0)
    U, Y = _drive(300)
    obs.run_update(U[:200], Y[:200])
    ck = bytearray(obs.save())
    st = obs.State.from_buffer(ck)
    if what in CORRUPTIONS:
        s, ev = _corrupt(obs, what)
        st.s[:] = s.tolist()
        st.ev[:] = ev.tolist()
        st.k = int(min(max(ev[0], -2 ** 62), 2 ** 62)) if np.isfinite(ev[0]) else st.k
        # a checksum that matches the corruption: only the field checks can catch it
        st.checksum = _fnv(bytes(ck), C.sizeof(obs.State))
    elif what == "checksum":
        st.s[0] += 1.0
    elif what == "design_id":
        st.design_id ^= 1
    elif what == "version":
        st.version += 1
    elif what == "cfg":
        st.cfg.rho[0] = -1.0
        st.checksum = _fnv(bytes(ck), C.sizeof(obs.State))
    other = Observer(bundle)
    other.init(y_meas=Y0)
    before = other.state_bytes()
    with pytest.raises(SignalError, match="SMO_ERR_CHECKPOINT"):
        other.restore(bytes(ck))
    assert other.state_bytes() == before
    other.run_update(U[200:], Y[200:])


def _fnv(b: bytes, n: int) -> int:
    """FNV-1a of smo_state without its checksum field (bytes 12..15), as smo_api.c."""
    h = 2166136261
    for i, x in enumerate(b[:n]):
        if 12 <= i < 16:
            continue
        h ^= x
        h = (h * 16777619) & 0xFFFFFFFF
    return h


def test_fnv_matches_the_c_checksum(bundle):
    obs = Observer(bundle)
    obs.init(y_meas=Y0)
    ck = obs.save()
    assert obs.State.from_buffer_copy(ck).checksum == _fnv(ck, len(ck))


def test_restore_round_trip_then_a_trust_point(bundle):
    obs = Observer(bundle)
    obs.init(y_meas=Y0)
    U, Y = _drive(400)
    obs.run_update(U[:300], Y[:300])
    ck = obs.save()
    other = Observer(bundle)
    other.restore(ck)
    assert other.state().phase == PHASES["pending"] and other.state().k == 300
    out = other.update(U[300], Y[300])
    assert out["events"] & EVENTS["trust_point"] and out["alarm"] == 0


# ---- the fault policy's mechanics -------------------------------------------------------------------------
def test_policy_holds_for_the_configured_samples_then_rearms(bundle):
    obs = Observer(bundle)
    obs.init(y_meas=Y0)
    cfg = obs.default_config()
    n = 1 + cfg["n_window"] + cfg["n_hold"]
    U, Y = _drive(n + 50)
    out = obs.run_update(U, Y)
    rearm = np.flatnonzero(out["events"] & EVENTS["rearmed"])
    assert rearm.tolist() == [n - 1]
    assert np.all(out["phase"][:n] != PHASES["normal"]) and np.all(out["phase"][n:] == PHASES["normal"])
    corr = np.flatnonzero(out["events"] & EVENTS["correction"])
    assert corr.tolist() == [cfg["n_window"]]


def test_a_gap_ends_in_a_trust_point_and_nan_fields_are_reported(bundle):
    obs = Observer(bundle)
    obs.init(y_meas=Y0)
    U, Y = _drive(3000)
    Y[1000:1100, 2] = np.nan
    U[1100:1150, 1] = np.inf  # own u_i: a lost u_{i-1} would be bridged by its prediction (test_bridge.py)
    out = obs.run_update(U, Y)
    unusable = out["events"] & EVENTS["unusable"] > 0
    assert np.flatnonzero(unusable).tolist() == list(range(1000, 1150))
    assert np.all(np.isnan(out["estimate"][unusable])) and np.all(out["phase"][unusable] == PHASES["coast"])
    tp = np.flatnonzero(out["events"] & EVENTS["trust_point"])
    assert tp.tolist() == [1150]


@pytest.mark.parametrize("gap, soft", [(30, True), (50, True), (51, False)])
def test_short_gaps_coast_and_long_gaps_are_trust_points(bundle, gap, soft):
    """With n_short = 50 (configurable; Table 1's bound gives 0): a gap of <= 50 samples is coasted and ends
    in the reaching hold and the window without a re-initialisation; one more sample is a trust point."""
    obs = Observer(bundle)
    obs.init(y_meas=Y0, n_short=50, n_reach=10)
    cfg = obs.default_config()
    n0 = 1 + cfg["n_window"] + cfg["n_hold"] + 20  # armed by then
    U, Y = _drive(n0 + gap + 200 + cfg["n_window"] + cfg["n_hold"])
    Y[n0:n0 + gap] = np.nan
    out = obs.run_update(U, Y)
    end = n0 + gap
    tp = np.flatnonzero(out["events"] & EVENTS["trust_point"]).tolist()
    if soft:
        assert tp == []
        assert np.all(out["phase"][end:end + 10] == PHASES["reach"])
        assert out["phase"][end + 10] == PHASES["window"]
        corr = np.flatnonzero(out["events"] & EVENTS["correction"])
        assert corr[-1] == end + 10 + cfg["n_window"] - 1
    else:
        assert tp == [end]
    rearm = np.flatnonzero(out["events"] & EVENTS["rearmed"])
    assert rearm[-1] > end and np.all(out["alarm"] == 0)


def test_stuck_sensor_detection_turns_a_freeze_into_a_gap(bundle):
    obs = Observer(bundle)
    obs.init(y_meas=Y0, n_stuck=5)
    U, Y = _drive(2000)
    Y[1000:1300, 2] = Y[1000, 2]  # v frozen for 300 samples
    out = obs.run_update(U, Y)
    stuck = np.flatnonzero(out["events"] & EVENTS["stuck"])
    assert stuck[0] == 1005 and stuck[-1] == 1299 and len(stuck) == 295  # the 6th equal sample on
    assert np.flatnonzero(out["events"] & EVENTS["trust_point"]).tolist() == [1300]  # the gap ends in one
    obs.init(y_meas=Y0)  # default: off
    assert not np.any(obs.run_update(U, Y)["events"] & EVENTS["stuck"])


def test_numeric_fault_in_memory_is_repaired_by_a_trust_point(bundle):
    obs = Observer(bundle)
    obs.init(y_meas=Y0)
    U, Y = _drive(2000)
    obs.run_update(U[:1000], Y[:1000])
    st = obs.State.from_buffer(obs._state)
    st.s[3] = float("nan")  # memory corruption that bypasses the validated entry points
    assert obs.step_code(U[1000], Y[1000]) == -5  # the raw step refuses (state untouched)
    out = obs.update(U[1000], Y[1000])
    assert out["events"] & EVENTS["numeric"] and out["events"] & EVENTS["trust_point"]
    obs.run_update(U[1001:], Y[1001:])
    assert obs.lib.smo_check_state(obs._state) == 0


def test_policy_never_fails_on_garbage_and_keeps_a_valid_state(bundle):
    """Random NaN, Inf, 1e300 and plausible samples in any order: every sample accepted, state valid."""
    obs = Observer(bundle)
    obs.init(y_meas=Y0)
    rng = np.random.default_rng(7)
    U, Y = _drive(20_000, seed=1)
    bad = rng.random((20_000, 6)) < 0.01
    vals = rng.choice([np.nan, np.inf, -np.inf, 1e300, -1e50, 1e3], size=(20_000, 6))
    U = np.where(bad[:, :2], vals[:, :2], U)
    Y = np.where(bad[:, 2:], vals[:, 2:], Y)
    out = obs.run_update(U, Y)
    assert len(out["t"]) == 20_000
    assert obs.lib.smo_check_state(obs._state) == 0
    usable = ~(bad.any(axis=1))
    assert np.all(np.isfinite(out["nu_fil"][usable]))


# ---- prefix: two bundles in one binary ------------------------------------------------------------------
_WRAP = r"""
#include <stdio.h>
#include "smo_api.h"
int run_@N@(double *nu_fil0) {
    smo_config cfg; smo_state st; smo_output o;
    double y[SMO_P] = {7.45, 0.0, 8.0, 0.0}, u[SMO_NU] = {0.0, 0.0};
    int k, rc = smo_default_config(&cfg);
    if (rc == SMO_OK) rc = smo_init_from_measurement(&st, &cfg, y);
    for (k = 0; rc == SMO_OK && k < 100; ++k) rc = smo_update(&st, u, y, &o);
    *nu_fil0 = o.nu_fil[0];
    return rc == SMO_OK ? SMO_P * 100 + SMO_H : rc;
}
"""
_MAIN = r"""
#include <stdio.h>
int run_a(double *), run_b(double *);
int main(void) { double x, y; int a = run_a(&x), b = run_b(&y); printf("%d %d\n", a, b); return 0; }
"""


def _two_bundles(tmp_path, prefix_a, prefix_b, nd_b):
    nd_a = numeric_design()
    da, db = tmp_path / "a", tmp_path / "b"
    write_bundle(nd_a, da, dt=DT, method="euler", example=False, prefix=prefix_a)
    write_bundle(nd_b, db, dt=DT, method="euler", example=False, prefix=prefix_b)
    cc = ["cc", "-std=c99", "-O1", "-Wall", "-Wextra", "-Werror"]
    objs = []
    for tag, d in (("a", da), ("b", db)):
        (tmp_path / f"wrap_{tag}.c").write_text(_WRAP.replace("@N@", tag))
        srcs = [(d / s, ["-Wno-unused-parameter"] if s == "smo_generated.c" else []) for s in LIBRARY_SOURCES]
        for src, extra in (*srcs, (tmp_path / f"wrap_{tag}.c", [])):
            o = tmp_path / f"{tag}_{src.stem}.o"
            proc = subprocess.run(cc + extra + ["-I", str(d), "-c", str(src), "-o", str(o)], capture_output=True,
                                  text=True)
            assert proc.returncode == 0, proc.stderr
            objs.append(str(o))
    (tmp_path / "main.c").write_text(_MAIN)
    exe = tmp_path / "two"
    return subprocess.run(cc + [str(tmp_path / "main.c"), *objs, "-lm", "-o", str(exe)], capture_output=True,
                          text=True), exe


def test_two_bundles_with_their_own_prefix_link_into_one_binary(tmp_path):
    nd_b = numeric_design((2, 3, 1, 4), 2)
    proc, exe = _two_bundles(tmp_path, "cacc_a_", "cacc_b_", nd_b)
    assert proc.returncode == 0, proc.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True)
    assert run.returncode == 0 and run.stdout.split() == ["403", "402"]  # P*100+H of each design


def test_two_bundles_with_the_same_prefix_do_not_link(tmp_path):
    """The case the prefix exists for: the default prefix twice gives duplicate symbols."""
    proc, _ = _two_bundles(tmp_path, "smo_", "smo_", numeric_design((2, 3, 1, 4), 2))
    assert proc.returncode != 0 and "multiple definition" in proc.stderr


def test_binding_finds_the_prefix(tmp_path, nd):
    write_bundle(nd, tmp_path, dt=DT, method="euler", example=False, prefix="carx_")
    obs = Observer(tmp_path)
    assert obs.prefix == "carx_" and hasattr(obs.cdll, "carx_update") and not hasattr(obs.cdll, "smo_update")
    obs.init(y_meas=Y0)
    assert obs.update([0.0, 0.0], Y0)["k"] == 0


@pytest.mark.parametrize("bad", ["", "smo", "1abc_", "a-b_", "x" * 40 + "_"])
def test_bad_prefix_is_rejected(nd, tmp_path, bad):
    with pytest.raises(ParameterError, match="prefix"):
        write_bundle(nd, tmp_path, dt=DT, method="euler", example=False, prefix=bad)


def test_generated_output_macros_replace_positions(bundle):
    """smo_api.c binds the step's results by the generated SMO_OUT_* names, not res[2]..res[11]."""
    api = (bundle / "smo_api.c").read_text()
    hdr = (bundle / "smo_design.h").read_text()
    assert "res[2]" not in api and "wk.res[SMO_OUT_NU_FIL]" in api
    from platoon_smo.codegen.observer import STEP_OUTPUTS

    for i, name in enumerate(STEP_OUTPUTS):
        assert f"#define SMO_OUT_{name.upper()} {i}" in hdr
    assert layout(numeric_design()).ns > 0
