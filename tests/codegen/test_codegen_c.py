"""The generated C (built with the bundle's Makefile) against the independent numpy reference.

Tolerance: 1e-12 relative to the magnitude of each output vector (rtol=1e-12, atol=1e-12 * max|ref|,
floor 1e-300).  Also: non-finite input leaves the state untouched,
reentrancy, the Makefile's example, and the C under -fsanitize=address,undefined.
"""

from __future__ import annotations

import math
import shutil
import subprocess

import numpy as np
import pytest
from numpy.testing import assert_allclose

from platoon_smo.codegen.binding import Observer
from platoon_smo.codegen.bundle import default_config, write_bundle
from platoon_smo.codegen.observer import layout
from platoon_smo.codegen.reference import ReferenceObserver
from platoon_smo.common.errors import ParameterError, SignalError
from platoon_smo.designer.numeric import numeric_design

pytestmark = pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None,
                                reason="needs make and a C compiler")

RTOL = 1e-12
OUT_MAP = {"t": "t", "y": "y", "e_y": "e_y", "nu": "nu", "nu_fil": "nu_fil", "thr_hi": "threshold",
           "thr_lo": "threshold_lo", "estimate": "estimate", "xhat": "xhat", "alarm": None}

#: the bundles under test: (dt, method); the default one is the chosen design at Table 1's dt
BUNDLES = {"rk4": (1e-4, "rk4"), "euler": (1e-3, "euler")}


@pytest.fixture(scope="module")
def nd():
    return numeric_design()


@pytest.fixture(scope="module")
def bundles(nd, tmp_path_factory, built_bundle):
    out = {}
    for name, (dt, method) in BUNDLES.items():
        d = tmp_path_factory.mktemp(f"bundle_{name}")
        built_bundle(d, nd, ["all"], dt=dt, method=method, example=(name == "rk4"))
        out[name] = d
    return out


def _close(c, r, what):
    c = np.asarray(c, dtype=float)
    r = np.asarray(r, dtype=float)
    scale = max(float(np.max(np.abs(r), initial=0.0)), 1e-300)
    assert_allclose(c, r, rtol=RTOL, atol=RTOL * scale, err_msg=what)


def _random_state(rng, nd, L, par, k_max=10_000):
    """A random (s, ev) with random signs, event history and thresholds inside +-rho."""
    rho = par[:L.p]
    s = rng.normal(0.0, 3.0, L.ns)
    s[L.s_slices()["nu_fil"]] = rng.uniform(-1, 1, L.p) * rho
    k = float(rng.integers(1, k_max))
    last = rng.choice([-1.0, 0.0, 1.0], L.p)
    kst = np.floor(rng.uniform(0, k, L.p))
    hi0 = rng.uniform(0.0, 1.0, L.p) * rho
    lo0 = -rng.uniform(0.0, 1.0, L.p) * rho
    hi = rng.uniform(0.0, 1.0, L.p) * rho
    lo = -rng.uniform(0.0, 1.0, L.p) * rho
    return s, np.concatenate([[k], last, kst, hi0, lo0, hi, lo])


def _compare_step(obs, ref, s, ev, u, y, par, what):
    obs.set_internal(s, ev)
    c = obs.step(u, y)
    c_s, c_ev = obs.get_internal()
    r = ref.step(s, ev, u, y, par)
    _close(c_s, r["s_next"], f"{what}: s_next")
    _close(c_ev, r["ev_next"], f"{what}: ev_next")
    for rk, ck in OUT_MAP.items():
        if ck is None:
            assert c["alarm_mask"] == sum(1 << j for j, a in enumerate(r["alarm"]) if a), what
            assert c["alarm"] == int(r["alarm"].any()), what
        else:
            _close(np.atleast_1d(c[ck]), np.atleast_1d(r[rk]), f"{what}: {rk}")
    return r


@pytest.mark.parametrize("name", sorted(BUNDLES))
@pytest.mark.parametrize("mode, eps", [("once", 0.0), ("printed", 0.0), ("once", 0.05)])
def test_c_step_matches_reference_on_random_states(nd, bundles, name, mode, eps):
    dt, method = BUNDLES[name]
    obs = Observer(bundles[name])
    ref = ReferenceObserver(nd, dt, method)
    L = layout(nd)
    obs.init(xtilde0=np.zeros(L.n_tilde), z0=np.zeros(L.h), threshold_mode=mode, epsilon=eps, t_transient=0.0)
    par = obs.par()
    rng = np.random.default_rng(20261212)
    n_events = 0
    for i in range(150):
        s, ev = _random_state(rng, nd, L, par)
        u = rng.normal(0.0, 2.0, 2)
        y = rng.normal(0.0, 3.0, L.p)
        r = _compare_step(obs, ref, s, ev, u, y, par, f"{name}/{mode}/eps={eps} sample {i}")
        n_events += int(np.sum(r["ev_next"][L.ev_slices()["k_start"]] == ev[0]))
    assert n_events > 50  # the random states do exercise the event logic (sign changes)


@pytest.mark.parametrize("name", sorted(BUNDLES))
def test_c_step_at_e_zero(nd, bundles, name):
    """e_y = 0 exactly on some channels: nu = 0 there (sgn(0) = 0) and no event is recorded."""
    dt, method = BUNDLES[name]
    obs = Observer(bundles[name])
    ref = ReferenceObserver(nd, dt, method)
    L = layout(nd)
    obs.init(xtilde0=np.zeros(L.n_tilde), z0=np.zeros(L.h), t_transient=0.0)
    par = obs.par()
    rng = np.random.default_rng(7)
    order = [j - 1 for j in nd.order]
    for i in range(40):
        s, ev = _random_state(rng, nd, L, par)
        zero = rng.random(L.p) < 0.5
        zero[i % L.p] = True
        xh2 = s[L.s_slices()["xhat"]][L.n - L.p:]
        y = rng.normal(0.0, 3.0, L.p)
        y_ord = y[order].copy()
        for j in range(L.p):
            if zero[j]:
                if j < L.p - L.h:
                    y_ord[j] = xh2[j] + nd.c[j]  # y1 channel: measured y1 equal to yhat
                else:
                    s[j - (L.p - L.h)] = xh2[j] + nd.c[j]  # z channel: filter state equal to yhat
        y[order] = y_ord
        r = _compare_step(obs, ref, s, ev, rng.normal(0, 1, 2), y, par, f"e=0 sample {i}")
        assert np.all(r["e_y"][zero] == 0.0) and np.all(r["nu"][zero] == 0.0)
        es = L.ev_slices()
        assert np.array_equal(r["ev_next"][es["last_sign"]][zero], ev[es["last_sign"]][zero])


def _example(bundles):
    rows = np.loadtxt(bundles["rk4"] / "example_input.csv", delimiter=",", skiprows=1)
    return rows[:, 1:3], rows[:, 3:]


def test_c_trajectory_across_sign_changes_matches_reference(nd, bundles):
    """Step by step along the C trajectory of the example recording (healthy, then attacked)."""
    U, Y = _example(bundles)
    obs = Observer(bundles["rk4"])
    ref = ReferenceObserver(nd, *BUNDLES["rk4"])
    obs.init(y_meas=Y[0], t_transient=0.5)
    par = obs.par()
    flips = 0
    picks = list(range(0, 1500)) + list(range(15000, 15500))  # start (reaching, sliding) and the attack onset
    prev_sign = None
    for k in range(max(picks) + 1):
        s, ev = obs.get_internal()
        if k in picks:
            r = _compare_step(obs, ref, s, ev, U[k], Y[k], par, f"example sample {k}")
            sg = np.sign(r["nu"])
            if prev_sign is not None:
                flips += int(np.sum((sg != prev_sign) & (sg != 0) & (prev_sign != 0)))
            prev_sign = sg
        else:
            obs.step(U[k], Y[k])
            prev_sign = None
    assert flips > 100  # sliding: nu changes sign often


def test_c_run_matches_reference_run(nd, bundles):
    """Free-running: the batch loop in C and the reference loop from the same initial state."""
    U, Y = _example(bundles)
    n = 3000
    obs = Observer(bundles["rk4"])
    obs.init(y_meas=Y[0], t_transient=0.1)
    par = obs.par()
    s0, ev0 = obs.get_internal()
    ref = ReferenceObserver(nd, *BUNDLES["rk4"])
    xt, z = ref.guess(Y[0])
    rs0, rev0 = ref.init(xt, z, par)
    _close(s0, rs0, "init s")
    _close(ev0, rev0, "init ev")
    c = obs.run(U[:n], Y[:n])
    r = ref.run(rs0, rev0, U[:n], Y[:n], par)
    for rk, ck in OUT_MAP.items():
        if ck is not None:
            _close(c[ck], r[rk], f"run: {rk}")
    assert_allclose(c["alarm"], r["alarm"].any(axis=1).astype(int), rtol=0, atol=0)


@pytest.mark.parametrize("where", ["u_a", "y_meas"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_nonfinite_input_returns_error_and_leaves_state_untouched(bundles, where, bad):
    U, Y = _example(bundles)
    obs = Observer(bundles["rk4"])
    obs.init(y_meas=Y[0])
    obs.run(U[:10], Y[:10])
    for j in range(2 if where == "u_a" else Y.shape[1]):
        before = obs.state_bytes()
        u, y = U[10].copy(), Y[10].copy()
        (u if where == "u_a" else y)[j] = bad
        assert obs.step_code(u, y) == -2  # SMO_ERR_NONFINITE
        assert obs.state_bytes() == before
        with pytest.raises(SignalError, match="SMO_ERR_NONFINITE"):
            obs.step(u, y)
        assert obs.state_bytes() == before
    # and the observer carries on with the next good sample exactly as if nothing happened
    twin = Observer(bundles["rk4"])
    twin.init(y_meas=Y[0])
    twin.run(U[:10], Y[:10])
    a, b = obs.step(U[10], Y[10]), twin.step(U[10], Y[10])
    assert_allclose(a["nu_fil"], b["nu_fil"], rtol=0, atol=0)


def test_run_stops_at_bad_sample_naming_it(bundles):
    U, Y = _example(bundles)
    obs = Observer(bundles["rk4"])
    obs.init(y_meas=Y[0])
    Y2 = Y[:20].copy()
    Y2[13, 2] = math.nan
    with pytest.raises(SignalError, match="sample 13 of 20"):
        obs.run(U[:20], Y2)


def test_observers_are_independent(bundles):
    """Two observers of one library interleaved give the same as each alone (no global state)."""
    U, Y = _example(bundles)
    a, b, solo = (Observer(bundles["rk4"]) for _ in range(3))
    a.init(y_meas=Y[0])
    b.init(y_meas=Y[5] + 0.1)
    solo.init(y_meas=Y[0])
    for k in range(200):
        ra = a.step(U[k], Y[k])
        b.step(U[k + 5], Y[k + 5] + 0.1)
    rs = solo.run(U[:200], Y[:200])
    assert_allclose(ra["nu_fil"], rs["nu_fil"][-1], rtol=0, atol=0)


@pytest.mark.parametrize("kw, match", [({"rho": [1, -1, 1, 1]}, "rejected"), ({"ratio": [0.5, 1, 1, 1]}, "rejected"),
                                       ({"t_transient": math.nan}, "rejected"), ({"bogus": 1}, "unknown")])
def test_bad_config_is_rejected(bundles, kw, match):
    obs = Observer(bundles["rk4"])
    with pytest.raises(ParameterError, match=match):
        obs.init(xtilde0=np.zeros(6), z0=np.zeros(3), **kw)


def test_default_config_compiled_in(nd, bundles):
    """The compiled default thresholds are those of the trust-point policy (the deployed observer starts from
    a measurement); design.json keeps the e1(0) = 0 ones as ``ideal_config`` (what the simulation uses)."""
    import json

    from platoon_smo.codegen.trust import physical_limits, trust_policy

    dt = BUNDLES["rk4"][0]
    cfg = Observer(bundles["rk4"]).default_config()
    pol = trust_policy(nd, dt)
    ref = default_config(nd, dt=dt, constants=pol.constants)
    ideal = default_config(nd, dt=dt)
    assert_allclose(cfg["ratio"], ref.ratio, rtol=0, atol=0)
    assert_allclose(cfg["t_bar"], ref.t_bar, rtol=0, atol=0)
    assert_allclose(cfg["rho"], nd.rho, rtol=0, atol=0)
    assert cfg["threshold_mode"] == "once" and cfg["t_transient"] == ref.t_transient
    lim = physical_limits(nd)
    for key in ("u_lo", "u_hi", "y_lo", "y_hi"):
        assert_allclose(cfg[key], getattr(lim, key), rtol=0, atol=0)
    assert (cfg["n_window"], cfg["n_hold"], cfg["n_short"], cfg["n_reach"]) == \
        (pol.n_window, pol.n_hold, pol.n_short, pol.n_reach)
    summary = json.loads((bundles["rk4"] / "design.json").read_text())
    assert_allclose(summary["ideal_config"]["ratio"][:1] + summary["ideal_config"]["ratio"][2:],
                    np.delete(ideal.ratio, 1), rtol=1e-11)
    # the trust-point thresholds are wider where the initial error of a dead-reckoned mode shows (z_v)
    assert ref.ratio[2] > ideal.ratio[2]


def test_threshold_update_by_hand(nd, bundles):
    """One event, formulas of thm:threshold evaluated by hand in the test (a third implementation)."""
    obs = Observer(bundles["euler"])
    dt = BUNDLES["euler"][0]
    L = layout(nd)
    obs.init(xtilde0=np.zeros(L.n_tilde), z0=np.zeros(L.h), t_transient=0.0, threshold_mode="once")
    par = obs.par()
    rho, ratio, t_bar = par[:4], par[4:8], par[8:12]
    s = np.zeros(L.ns)
    k, kst = 500.0, 480.0
    ev = np.concatenate([[k], [-1, 1, 1, 1], [kst] * 4, [3.0] * 4, [-3.0] * 4, [4.0] * 4, [-4.0] * 4])
    # e_y(1) = xhat2(1) - y1 < 0 -> nu(1) = +rho: channel 0 turns positive after 20 negative samples;
    # channels 1..3 have e_y = xhat2 - z > 0 -> nu < 0: they turn negative after 20 positive samples
    s[:L.h] = -1.0  # z = -1 -> e_y = +1 on the z channels
    y = np.zeros(L.p)
    y[nd.order[0] - 1] = 1.0  # y1 = 1 -> e_y(0) = -1
    obs.set_internal(s, ev)
    out = obs.step([0.0, 0.0], y)
    a = -1.0  # A_nu = -I (Table 1, sign corrected)
    d = (k - kst) * dt
    j = 0
    tw, tt = ratio[j] * d, (1 + ratio[j]) * d
    hi0 = math.exp(a * tt) * 3.0 + (1 - 2 * math.exp(a * tw) + math.exp(a * tt)) * rho[j]
    hi = math.exp(a * t_bar[j]) * hi0 + (1 - math.exp(a * t_bar[j])) * rho[j]
    assert math.isclose(out["threshold"][0], hi, rel_tol=1e-13)
    assert out["threshold_lo"][0] == -4.0
    for j in (1, 2, 3):
        assert out["threshold"][j] == 4.0
        if math.isinf(ratio[j]):
            assert out["threshold_lo"][j] == -rho[j]  # no sliding guarantee: vacuous
        else:
            tw, tt = ratio[j] * d, (1 + ratio[j]) * d
            lo0 = math.exp(a * tt) * -3.0 - (1 - 2 * math.exp(a * tw) + math.exp(a * tt)) * rho[j]
            lo = math.exp(a * t_bar[j]) * lo0 - (1 - math.exp(a * t_bar[j])) * rho[j]
            assert math.isclose(out["threshold_lo"][j], lo, rel_tol=1e-13)


def test_bundle_is_deterministic(nd, tmp_path):
    a = write_bundle(nd, tmp_path / "a", dt=1e-3, method="euler", example=False)
    b = write_bundle(nd, tmp_path / "b", dt=1e-3, method="euler", example=False)
    assert a["files"] == b["files"]


def test_makefile_example_runs_and_reports_the_attack(bundles):
    """`make check` (what CI runs): the example replays the recording and flags the attack on a."""
    proc = subprocess.run(["make", "-s", "-C", str(bundles["rk4"]), "check"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    alarms = [ln for ln in lines if "ALARM" in ln]
    assert alarms and "z_a" in alarms[0]
    t_first = float(alarms[0].split()[0].split("=")[1])
    assert 1.5 <= t_first < 3.0  # attack from 1.5 s (bundle._EXAMPLE), none before
    assert (bundles["rk4"] / "libsmo.a").is_file() and (bundles["rk4"] / "libsmo.so").is_file()


@pytest.mark.slow
def test_c_clean_under_address_and_undefined_sanitizers(bundles, tmp_path):
    d = bundles["rk4"]
    rows = np.loadtxt(d / "example_input.csv", delimiter=",", skiprows=1)[:4000]
    text = (d / "example_input.csv").read_text().splitlines()[0] + "\n"
    body = [",".join(f"{v:.10g}" for v in r) for r in rows]
    body[100] = body[100].rsplit(",", 1)[0] + ",nan"  # non-finite samples: bridged by the policy
    body[200] = body[200].rsplit(",", 1)[0] + ",inf"
    body[300] = body[300].split(",", 1)[0] + ",1e300," + body[300].split(",", 2)[2]  # implausible u_prev
    csv = tmp_path / "with_bad_rows.csv"
    csv.write_text(text + "\n".join(body) + "\n")
    env_ok = subprocess.run(["make", "-s", "-C", str(d), "smo_replay_san"], capture_output=True, text=True)
    if env_ok.returncode != 0 and "asan" in env_ok.stderr.lower():
        pytest.skip(f"sanitizer runtime unavailable: {env_ok.stderr[:200]}")
    assert env_ok.returncode == 0, env_ok.stderr
    for args in (["make", "-s", "-C", str(d), "sanitize"], [str(d / "smo_replay_san"), "--raw", str(csv), "0.1"],
                 [str(d / "smo_replay_san"), str(csv)]):
        proc = subprocess.run(args, capture_output=True, text=True,
                              env={"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=1",
                                   "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1", "PATH": "/usr/bin:/bin"})
        assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
        assert "runtime error" not in proc.stderr and "AddressSanitizer" not in proc.stderr
        if "--raw" in args:
            assert proc.stdout.count("sample skipped") == 3
    assert "unusable samples: 3;" in proc.stdout and proc.stdout.count("trust point:") == 3


def test_selftest_program_passes(bundles):
    proc = subprocess.run(["make", "-s", "-C", str(bundles["rk4"]), "selftest"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "smo_selftest: passed (0 failures)" in proc.stdout


@pytest.mark.parametrize("design", ["2134:0", "2314:2"])
def test_other_designs_match_reference(design, tmp_path):
    """Any design for which the observer exists generates, builds and agrees with the reference."""
    from platoon_smo.codegen.commands import parse_design

    order, h = parse_design(design, 4)
    ndx = numeric_design(order, h)
    write_bundle(ndx, tmp_path, dt=1e-3, method="rk4", example=False)
    proc = subprocess.run(["make", "-s", "-C", str(tmp_path), "libsmo.so", "selftest"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    obs = Observer(tmp_path)
    ref = ReferenceObserver(ndx, 1e-3, "rk4")
    L = layout(ndx)
    assert obs.dims[:3] == (L.p, L.h, L.n)
    obs.init(xtilde0=np.zeros(L.n_tilde), z0=np.zeros(L.h), t_transient=0.0)
    par = obs.par()
    rng = np.random.default_rng(3)
    for i in range(60):
        s, ev = _random_state(rng, ndx, L, par)
        _compare_step(obs, ref, s, ev, rng.normal(0, 2, 2), rng.normal(0, 3, L.p), par, f"{design} sample {i}")
