"""`codegen --deploy stabilised` (option (b)): the bundle of the stabilised T builds, its C agrees with
the numpy reference, its record is exact, its default thresholds are the all-time ones; the paper's bundle is
unchanged.  Tolerance as tests/codegen/test_codegen_c.py: 1e-12 relative to the magnitude of each output."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest
import sympy as sp
from numpy.testing import assert_allclose

from platoon_smo.cli import main
from platoon_smo.codegen.binding import Observer
from platoon_smo.codegen.bundle import default_config, write_bundle
from platoon_smo.codegen.observer import estimate_gain, layout
from platoon_smo.codegen.reference import ReferenceObserver
from platoon_smo.designer.assumptions import pinv
from platoon_smo.designer.numeric import numeric_design
from platoon_smo.proofs.stabilised import stabilised_design

pytestmark = pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None,
                                reason="needs make and a C compiler")

RTOL = 1e-12
DT, METHOD = 1e-3, "rk4"
OUT_MAP = {"t": "t", "y": "y", "e_y": "e_y", "nu": "nu", "nu_fil": "nu_fil", "thr_hi": "threshold",
           "thr_lo": "threshold_lo", "estimate": "estimate", "xhat": "xhat"}


@pytest.fixture(scope="module")
def sd():
    return stabilised_design()


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    d = tmp_path_factory.mktemp("stab")
    assert main(["codegen", "--deploy", "stabilised", "--dt", str(DT), "--method", METHOD, "--out", str(d)]) == 0
    proc = subprocess.run(["make", "-s", "-C", str(d / "smo_bundle")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return d


def _close(c, r, what):
    c, r = np.asarray(c, dtype=float), np.asarray(r, dtype=float)
    scale = max(float(np.max(np.abs(r), initial=0.0)), 1e-300)
    assert_allclose(c, r, rtol=RTOL, atol=RTOL * scale, err_msg=what)


def test_c_step_matches_reference_on_random_states(sd, out):
    nd = sd.nd
    obs = Observer(out / "smo_bundle")
    ref = ReferenceObserver(nd, DT, METHOD)
    L = layout(nd)
    obs.init(xtilde0=np.zeros(L.n_tilde), z0=np.zeros(L.h), t_transient=0.0)
    par = obs.par()
    rho = par[:L.p]
    rng = np.random.default_rng(909)
    for i in range(120):
        s = rng.normal(0.0, 3.0, L.ns)
        s[L.s_slices()["nu_fil"]] = rng.uniform(-1, 1, L.p) * rho
        k = float(rng.integers(1, 10_000))
        ev = np.concatenate([[k], rng.choice([-1.0, 0.0, 1.0], L.p), np.floor(rng.uniform(0, k, L.p)),
                             rng.uniform(0, 1, L.p) * rho, -rng.uniform(0, 1, L.p) * rho,
                             rng.uniform(0, 1, L.p) * rho, -rng.uniform(0, 1, L.p) * rho])
        u, y = rng.normal(0.0, 2.0, 2), rng.normal(0.0, 3.0, L.p)
        obs.set_internal(s, ev)
        c = obs.step(u, y)
        c_s, c_ev = obs.get_internal()
        r = ref.step(s, ev, u, y, par)
        _close(c_s, r["s_next"], f"sample {i}: s_next")
        _close(c_ev, r["ev_next"], f"sample {i}: ev_next")
        for rk, ck in OUT_MAP.items():
            _close(np.atleast_1d(c[ck]), np.atleast_1d(r[rk]), f"sample {i}: {rk}")
        assert c["alarm_mask"] == sum(1 << j for j, a in enumerate(r["alarm"]) if a)


def test_c_run_from_measurement_matches_reference_run(sd, out):
    nd = sd.nd
    rows = np.loadtxt(out / "smo_bundle" / "example_input.csv", delimiter=",", skiprows=1)
    U, Y = rows[:, 1:3], rows[:, 3:]
    obs = Observer(out / "smo_bundle")
    obs.init(y_meas=Y[0], t_transient=0.1)
    par = obs.par()
    ref = ReferenceObserver(nd, DT, METHOD)
    xt, z = ref.guess(Y[0])
    rs0, rev0 = ref.init(xt, z, par)
    _close(obs.get_internal()[0], rs0, "init s")
    c = obs.run(U, Y)
    r = ref.run(rs0, rev0, U, Y, par)
    for rk, ck in OUT_MAP.items():
        _close(c[ck], r[rk], f"run: {rk}")


def test_estimate_gain_is_the_exact_minus_pinv_G(sd):
    gain, info = estimate_gain(sd.nd)
    exact = -np.array(pinv(sd.attacks.G).evalf(), dtype=float)
    assert info["rank"] == sd.attacks.rank == 2
    assert info["G_source"].startswith("final_value (part A21 sees")
    assert_allclose(gain, exact, rtol=0, atol=1e-12)
    # the gap and v columns of G are exactly zero: the estimate never reports a constant gap or v attack
    names = sd.attacks.names
    assert np.all(gain[[names.index("gap"), names.index("v")], :] == pytest.approx(0.0, abs=1e-12))


def test_record_is_exact_and_reproduces_the_design(sd, out):
    d = json.loads((out / "smo_bundle" / "design.json").read_text())
    summ = json.loads((out / "codegen.json").read_text())
    assert summ["deploy"] == d["deploy"]
    rec = d["deploy"]
    assert rec["option"] == "stabilised" and rec["trust_free"] is True and rec["rank_G"] == 2
    T = sp.Matrix([[sp.Rational(x) for x in row] for row in rec["T"]])
    K = sp.Matrix([[sp.Rational(x) for x in row] for row in rec["K"]])
    assert T == sd.T and K == sd.K
    nd2 = numeric_design(T=T)  # the recorded T is admissible and gives the same blocks
    for k in ("A11", "A12", "A21", "A22", "E1", "F1"):
        assert np.array_equal(getattr(nd2, k), getattr(sd.nd, k)), k
    assert rec["verification"]["ok"] is True and rec["verification"]["stabilised_part_decay"]["holds"] is True
    assert set(rec["status"].values()) == {"all time"}
    assert d["threshold_constants"]["horizon"] == "inf"
    assert "Deployment option: stabilised" in (out / "smo_bundle" / "smo_design.h").read_text()
    assert "## Deployment option: stabilised" in (out / "smo_bundle" / "README.md").read_text()


def test_default_config_is_the_all_time_one(sd, out):
    cfg = Observer(out / "smo_bundle").default_config()
    ref = default_config(sd.nd, constants=sd.constants, dt=DT)
    assert_allclose(cfg["ratio"], ref.ratio, rtol=0, atol=0)
    assert_allclose(cfg["t_bar"], ref.t_bar, rtol=0, atol=0)
    assert np.all(np.isfinite(cfg["ratio"])), cfg["ratio"]  # every channel non-vacuous for all time
    paper = default_config(numeric_design(), dt=DT)
    assert not np.all(np.isfinite(paper.ratio))  # the paper's 60 s bundle has a vacuous channel (z_gap)


def test_paper_bundle_has_no_deploy_record(tmp_path):
    assert main(["codegen", "--dt", str(DT), "--method", METHOD, "--out", str(tmp_path)]) == 0
    d = json.loads((tmp_path / "smo_bundle" / "design.json").read_text())
    assert "deploy" not in d
    direct = write_bundle(numeric_design(), tmp_path / "direct", dt=DT, method=METHOD)
    assert direct["files"] == json.loads((tmp_path / "codegen.json").read_text())["files"]
    assert "Deployment option" not in (tmp_path / "smo_bundle" / "smo_design.h").read_text()


@pytest.mark.parametrize("argv, msg", [
    (["--alpha", "2"], "applies only to --deploy stabilised"),
    (["--deploy", "stabilised", "--horizon", "10"], "applies only to --deploy paper"),
])
def test_cli_option_conflicts_exit_2(tmp_path, capsys, argv, msg):
    assert main(["codegen", *argv, "--out", str(tmp_path / "x")]) == 2
    assert msg in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("bad", ["0", "-1", "nan", "x"])
def test_bad_alpha_exits_2(tmp_path, bad):
    with pytest.raises(SystemExit) as e:
        main(["codegen", "--deploy", "stabilised", "--alpha", bad, "--out", str(tmp_path)])
    assert e.value.code == 2
