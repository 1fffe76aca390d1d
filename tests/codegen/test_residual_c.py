"""The residual bundle (``write_bundle(residuals=True)``): builds clean, alarms by name, follows the fault policy.

One bundle is generated per module (the LPs take a few seconds); the default bundle has no residual file.
"""

from __future__ import annotations

import ctypes as C
import shutil
import subprocess

import numpy as np
import pytest

from platoon_smo.codegen.bundle import write_bundle
from platoon_smo.designer.numeric import numeric_design

pytestmark = pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None, reason="needs make and cc")

SMO_ERR_CHECKPOINT = -9


@pytest.fixture(scope="module")
def bundle(tmp_path_factory, built_bundle):
    d = tmp_path_factory.mktemp("res") / "smo_bundle"
    summary = built_bundle(d, numeric_design(), ["libsmo.so", "smo_replay"], residuals=True)
    return d, summary


class _Lib:
    def __init__(self, d, names):
        self.lib = lib = C.CDLL(str(d / "libsmo.so"))
        dims = (C.c_int * 10)()
        lib.smo_dims(dims)
        P, NX, ND = dims[0], dims[2], dims[4]
        dbl, i32, i64 = C.c_double, C.c_int, C.c_int64
        n = len(names)
        self.Output = type("Output", (C.Structure,), {"_fields_": [
            ("t", dbl), ("y", dbl * P), ("e_y", dbl * P), ("nu", dbl * P), ("nu_fil", dbl * P),
            ("threshold", dbl * P), ("threshold_lo", dbl * P), ("estimate", dbl * ND), ("xhat", dbl * NX),
            ("k", i64), ("alarm", i32), ("alarm_mask", i32), ("alarm_raw", i32), ("alarm_mask_raw", i32),
            ("phase", i32), ("events", i32), ("residual_armed", i32), ("residual_pad", i32),
            ("residual", dbl * n), ("residual_threshold", dbl * n)]})
        lib.smo_sizeof_output.restype = C.c_size_t
        lib.smo_sizeof_state.restype = C.c_size_t
        lib.smo_sizeof_config.restype = C.c_size_t
        assert lib.smo_sizeof_output() == C.sizeof(self.Output)
        vp = C.c_void_p
        lib.smo_update.argtypes = [vp, vp, vp, vp]
        lib.smo_init_from_measurement.argtypes = [vp, vp, vp]
        self.cfg = C.create_string_buffer(lib.smo_sizeof_config())
        lib.smo_default_config(self.cfg)
        self.st = C.create_string_buffer(lib.smo_sizeof_state())

    def start(self, y0):
        assert self.lib.smo_init_from_measurement(self.st, self.cfg, np.ascontiguousarray(y0).ctypes.data) == 0

    def step(self, u, y):
        o = self.Output()
        rc = self.lib.smo_update(self.st, np.ascontiguousarray(u, dtype=float).ctypes.data,
                                 np.ascontiguousarray(y, dtype=float).ctypes.data, C.addressof(o))
        assert rc == 0
        return o


def _example(d):
    data = np.loadtxt(d / "example_input.csv", delimiter=",", skiprows=1)
    return data[:, 1:3], data[:, 3:7]


def test_default_bundle_has_no_residual_files(tmp_path):
    write_bundle(numeric_design(), tmp_path / "b")
    assert not list((tmp_path / "b").glob("smo_residual*"))
    assert b"SMO_RESIDUALS" not in (tmp_path / "b" / "smo_design.h").read_bytes()


def test_residual_bundle_builds_werror_clean_and_sanitize_clean(bundle):
    d, summary = bundle
    assert [r["name"] for r in summary["residuals"]["residuals"]] == ["u_prev", "gap", "rel_speed", "v", "a"]
    assert all(r["lp_status"] == "optimal" for r in summary["residuals"]["residuals"])
    proc = subprocess.run(["make", "-s", "-C", str(d), "sanitize"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "smo_selftest: passed (0 failures)" in proc.stdout


def test_replay_names_the_residual_that_alarms_and_none_before_the_attack(bundle):
    d, _ = bundle
    proc = subprocess.run([str(d / "smo_replay"), str(d / "example_input.csv")], capture_output=True, text=True)
    alarms = [ln for ln in proc.stdout.splitlines() if "ALARM" in ln]
    assert alarms, proc.stdout
    t_first = float(alarms[0].split()[0].removeprefix("t="))
    assert 1.5 <= t_first <= 1.52  # the example's +2 m/s^2 on a from 1.5 s: the first block end after it
    assert "residual_a" in alarms[0] and "|r_4|=" in alarms[0]


def test_a_nan_leaves_the_window_and_each_residual_rearms_after_its_window(bundle):
    d, summary = bundle
    names = [r["name"] for r in summary["residuals"]["residuals"]]
    lens = [r["window_blocks"] for r in summary["residuals"]["residuals"]]
    D = summary["residuals"]["block_samples"]
    lib = _Lib(d, names)
    u, y = _example(d)
    k_attack = 15000  # the example is healthy before 1.5 s
    lib.start(y[0])
    k_nan = 3 * D + 17
    armed_at = {}
    for k in range(len(u)):
        yk = y[k].copy()
        if k == k_nan:
            yk[1] = np.nan
        o = lib.step(u[k], yk)
        assert k >= k_attack or o.alarm_mask >> 16 == 0, f"residual alarm on healthy data at sample {k}"
        if k == k_nan:
            assert o.residual_armed == 0
            assert np.isnan(o.residual[0])
        for r in range(len(names)):
            if k > k_nan and (o.residual_armed >> r) & 1 and r not in armed_at:
                armed_at[r] = k
    for r, n in enumerate(lens):
        # blocks restart at the first usable sample after the NaN; armed at the end of the n-th block
        assert armed_at[r] == k_nan + n * D, (names[r], armed_at.get(r))


def test_restore_rearms_the_residuals_and_a_corrupt_residual_state_is_refused(bundle):
    d, summary = bundle
    names = [r["name"] for r in summary["residuals"]["residuals"]]
    lib = _Lib(d, names)
    u, y = _example(d)
    lib.start(y[0])
    for k in range(4000):
        o = lib.step(u[k], y[k])
    assert o.residual_armed != 0  # the short windows are full after 0.4 s
    ckpt = C.create_string_buffer(len(lib.st))
    assert lib.lib.smo_save(lib.st, ckpt) == 0
    assert lib.lib.smo_restore(lib.st, ckpt) == 0
    o = lib.step(u[4000], y[4000])
    assert o.residual_armed == 0  # the residuals' window was cleared by the restore
    # a live state whose residual block counter is out of range fails smo_check_state (and so smo_save)
    from platoon_smo.codegen.binding import Observer

    assert lib.lib.smo_check_state(lib.st) == 0
    raw = bytearray(lib.st.raw)
    off = Observer(d).State.res.offset  # smo_state.res (the binding's mirror, checked against C's sizeof); n_in_block first
    raw[off:off + 8] = (10 ** 6).to_bytes(8, "little")
    bad = C.create_string_buffer(bytes(raw), len(raw))
    assert lib.lib.smo_check_state(bad) == SMO_ERR_CHECKPOINT
    assert lib.lib.smo_save(bad, ckpt) == SMO_ERR_CHECKPOINT


@pytest.mark.parametrize("aging", [False, True])
def test_threshold_in_c_is_the_designed_one_for_a_cruising_leader(bundle, aging):
    """u_prev constant: every block's |eta~| bound is delta_bar (2 jump + e^{-h Ts / tau_max} (jump + a_max)), h the
    blocks of memory; once the memory is full the C threshold equals threshold_const + eta_gain * that bound.
    With the residuals' hold bound on (cfg.n_age = n_bridge; the default n_age = 0 takes every u_prev as fresh) a
    constant u_prev reads as held: its age is n_age, each block adds jump n_age and the u_prev range widened by
    jump n_age caps the |eta~| bound at eta_bar."""
    from platoon_smo.codegen.binding import Observer

    d, summary = bundle
    res = summary["residuals"]
    u, y = _example(d)
    u = u.copy()
    u[:, 0] = 0.0  # the leader cruises (the example's other inputs and measurements are kept)
    obs = Observer(d)
    nb = obs.default_config()["n_bridge"] if aging else 0
    obs.init(y_meas=y[0], n_age=nb)
    out = obs.run_update(np.vstack([u, u]), np.vstack([y, y]))  # 6 s: every window and the 1 s memory are full
    n_mem = round(res["t_mem"] / res["Ts"])
    jump = res["jump"][0]
    tail = np.exp(-(n_mem - 1) * res["Ts"] / res["tau_max"])
    eta = res["delta_bar"] * (2 * jump * nb + 2 * jump + tail * (jump * nb + jump + res["a_max"]))
    eta = min(eta, res["eta_bar"]) + jump * nb
    for r, x in enumerate(res["residuals"]):
        assert out["residual_threshold"][-1, r] == pytest.approx(x["threshold_const"] + x["eta_gain"] * eta, rel=1e-9)


# a C driver of the residual bundle through its headers (the configuration without limits, the raw step with a
# dirty stack); prints key=value lines
_DRIVER = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "smo_api.h"
static smo_config cfg;
static smo_state st, ck;
static smo_output o;
static const double Y0[SMO_P] = {7.45, 0.0, 8.0, 0.0};
static int argc_seen;
__attribute__((noinline)) static unsigned char dirty(void) {
    volatile unsigned char buf[1 << 16];
    int i;
    for (i = 0; i < (1 << 16); ++i) buf[i] = 0x41;
    return buf[argc_seen];
}
static void no_limits(void) {
    int j;
    for (j = 0; j < SMO_NU; ++j) cfg.u_lo[j] = -INFINITY, cfg.u_hi[j] = INFINITY;
    for (j = 0; j < SMO_P; ++j) cfg.y_lo[j] = -INFINITY, cfg.y_hi[j] = INFINITY;
}
static int all_nan(const double *x) {
    int j, ok = 1;
    for (j = 0; j < SMO_RES_N; ++j) ok &= isnan(x[j]) != 0;
    return ok;
}
int main(int argc, char **argv) {
    const int all = (1 << SMO_RES_N) - 1;
    double u[SMO_NU] = {0.0, 0.0}, y[SMO_P];
    long k, n_bad = 0, rearmed = -1, sat_alarm = 0, sat_quiet = 0;
    int j;
    argc_seen = argc - 1;
    smo_default_config(&cfg);
    if (strcmp(argv[1], "raw") == 0) { /* the raw step's output on a dirty stack */
        smo_init_from_measurement(&st, &cfg, Y0);
        memset(&o, 0x41, sizeof o);
        if (dirty() != 0x41) return 1;
        printf("rc=%d\n", smo_step(&st, u, Y0, &o));
        printf("armed=%d pad=%d nan=%d\n", o.residual_armed, o.residual_pad,
               all_nan(o.residual) && all_nan(o.residual_threshold));
        return 0;
    }
    if (strcmp(argv[1], "raw_in_window") == 0) { /* armed residuals, one raw step, one policy step */
        smo_init_from_measurement(&st, &cfg, Y0);
        for (k = 0; k < 3 * SMO_RES_NMAX * SMO_RES_D && o.residual_armed != all; ++k) smo_update(&st, u, Y0, &o);
        printf("armed_before=%d\n", o.residual_armed == all);
        smo_step(&st, u, Y0, &o);
        smo_update(&st, u, Y0, &o);
        printf("armed_after=%d\n", o.residual_armed);
        return 0;
    }
    /* "wide CH VALUE K0 N K_END": no limits; field CH (0..P-1: y~, P..P+NU-1: u_a) is VALUE for K0 <= k < K0+N
     * (CH = -1: the reviewer's case, y~[0] = 5e7 with u_a alternating 0 and +-1e7) */
    {
        const int ch = atoi(argv[2]);
        const double value = atof(argv[3]);
        const long k0 = atol(argv[4]), n = atol(argv[5]), k_end = atol(argv[6]);
        no_limits();
        smo_init_from_measurement(&st, &cfg, Y0);
        for (k = 0; k < k_end; ++k) {
            const int on = k >= k0 && k < k0 + n;
            memcpy(y, Y0, sizeof y);
            u[0] = u[1] = 0.0;
            if (on && ch < 0) {
                y[0] = value;
                if (k % 2) u[0] = 1e7, u[1] = -1e7;
            } else if (on) {
                if (ch < SMO_P) y[ch] = value;
                else u[ch - SMO_P] = value;
            }
            if (smo_update(&st, u, y, &o) != SMO_OK || smo_check_state(&st) != SMO_OK) ++n_bad;
            if (k >= k0 + n && rearmed < 0 && o.residual_armed == all) rearmed = k;
            for (j = 0; j < SMO_RES_N; ++j) {
                /* saturated at the residuals' bound SMO_RES_ABS_MAX = SMO_STATE_ABS_MAX */
                if (((o.residual_armed >> j) & 1) && fabs(o.residual[j]) == SMO_STATE_ABS_MAX) {
                    if (o.alarm_mask & SMO_ALARM_RES(j)) ++sat_alarm;
                    else if (o.residual_threshold[j] < SMO_STATE_ABS_MAX) ++sat_quiet; /* a threshold within the
                        bound below a residual beyond it: must alarm (a threshold beyond it may exceed the residual:
                        a constant y~ reads as held, and u_i = 1e9 bounds |da_i/dt| by ~1e10) */
                }
            }
        }
        printf("bad=%ld save=%d rearmed=%ld sat_alarm=%ld sat_quiet=%ld\n", n_bad, smo_save(&st, &ck), rearmed,
               sat_alarm, sat_quiet);
    }
    return 0;
}
"""


@pytest.fixture(scope="module")
def driver(bundle, tmp_path_factory):
    d, _ = bundle
    subprocess.run(["make", "-s", "-C", str(d), "libsmo.a"], check=True, capture_output=True)
    tmp = tmp_path_factory.mktemp("res_driver")
    (tmp / "driver.c").write_text(_DRIVER)
    exe = tmp / "driver"
    proc = subprocess.run(["cc", "-std=c99", "-O1", "-Wall", "-Wextra", "-Werror", "-I", str(d), str(tmp / "driver.c"),
                           str(d / "libsmo.a"), "-lm", "-o", str(exe)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr

    def run(*args):
        out = subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True, check=True).stdout
        return {k: float(v) for k, v in (kv.split("=") for kv in out.split())}

    return run


def test_the_raw_step_reports_no_residuals_instead_of_stack_bytes(driver):
    """smo_step runs no residuals: its output says not armed (0) with NaN values, whatever was on the stack."""
    got = driver("raw")
    assert got == {"rc": 0, "armed": 0, "pad": 0, "nan": 1}


def test_a_raw_step_empties_the_residuals_window(driver):
    """A sample the residuals do not see breaks their blocks: after smo_step the next smo_update is not armed."""
    got = driver("raw_in_window")
    assert got == {"armed_before": 1, "armed_after": 0}


def _rearm_samples(summary):
    res = summary["residuals"]
    return max(r["window_blocks"] for r in res["residuals"]) * res["block_samples"]


@pytest.mark.parametrize("ch, value, n", [(-1, 5e7, 150), (0, 5e7, 150), (2, -3e8, 40), (0, 2e9, 1)])
def test_huge_measurements_without_limits_keep_the_state_valid_and_the_residuals_rearm(bundle, driver, ch, value, n):
    """No plausibility limits: y~ = 5e7 summed over a block of 100 samples leaves the state bound.  The contract
    of smo_api.h holds (state valid after every smo_update, saveable): such a sample empties the residuals' window
    and each residual re-arms after its window once the samples are plausible again."""
    _, summary = bundle
    k0 = 1000
    window = _rearm_samples(summary)
    got = driver("wide", ch, value, k0, n, k0 + n + window + 2 * summary["residuals"]["block_samples"])
    assert got["bad"] == 0 and got["save"] == 0, got
    assert 0 <= got["rearmed"] - (k0 + n) <= window + summary["residuals"]["block_samples"], got


def test_a_residual_beyond_the_bound_is_reported_saturated_and_still_alarms(bundle, driver):
    """u_i = 1e9 for 1000 samples (the SMO accepts it): residuals beyond SMO_RES_ABS_MAX are stored at +-1e9, the
    state stays valid, and their alarm bits compare the exact values (a residual beyond the bound alarms whenever its
    threshold is within it)."""
    _, summary = bundle
    got = driver("wide", 5, 1e9, 25_000, 1000, 40_000)
    assert got["bad"] == 0 and got["save"] == 0, got
    assert got["sat_alarm"] > 0 and got["sat_quiet"] == 0, got
