"""The stealthy class of thm:undetectable against the parity residuals (attack.residual_stealth): exact, and able to fail."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from platoon_smo.attack import residual_stealth as RS
from platoon_smo.designer.params import load_params


def test_nominal_stealthy_class_is_the_graph_of_the_residual_model():
    g = RS.graph_identity(variant="nominal")
    assert g["tau_used"] == "tau_hat"
    assert g["in_graph"] is True
    assert set(g["misfit"].values()) == {"0"}
    assert g["eta_equivalent"] == "0"


def test_true_variant_is_the_graph_up_to_the_imitated_leaders_change_of_eta():
    params = load_params()
    g = RS.graph_identity(params, variant="true")
    assert g["in_graph"] is False  # tau_{i-1} != tau_hat: the residual's model does not produce these data with eta~ fixed
    assert g["misfit_is_G_times_eta_equivalent"] is True
    s = sp.Symbol("s")
    tau_hat = sp.nsimplify(params.tau_prev) * sp.nsimplify(params.r_tau)
    assert sp.simplify(sp.sympify(g["eta_equivalent"], locals={"s": s}) - (tau_hat - sp.nsimplify(params.tau_prev))
                       * s ** 2) == 0
    assert g["misfit"]["v"] == g["misfit"]["a"] == "0"


@pytest.fixture(scope="module")
def exact():
    return RS.kernel_inclusion(D=3, N=4)


def test_residuals_annihilate_the_discrete_stealthy_image_exactly(exact):
    assert exact["block_output_identity"] and exact["block_state_identity"]
    assert exact["own_channels_zero"]  # Delta v = Delta a = 0 in the data of the class
    assert exact["W_O_zero"]
    assert exact["stealthy_image_annihilated"]
    assert exact["residual_of_stealthy_image"] == "0"


def test_true_variant_leaves_exactly_the_eta_kernel_term(exact):
    assert exact["true_variant_nonzero"]
    assert exact["true_variant_is_eta_kernel"]


def test_a_moved_weight_and_a_nonstealthy_perturbation_give_a_nonzero_residual(exact):
    assert exact["control_moved_W_nonzero"]
    # (W' O) X_0: the moved residual sees the state difference at the window's start, not the inputs
    moved = sp.sympify(exact["control_moved_W"])
    assert {str(x) for x in moved.free_symbols} & {"dp", "dv", "da"}
    assert not {str(x) for x in moved.free_symbols if str(x).startswith("du")}
    assert exact["control_rel_speed_bias_nonzero"]
    assert sp.sympify(exact["control_rel_speed_bias"]) != 0


def test_smooth_ramp_derivatives_and_integral_are_consistent():
    t = np.arange(0.0, 3.0, 1e-4)
    Y, y, yd, ydd, yddd = RS.smooth_ramp(t, 1.0, 2.0, 1.5)
    assert y[0] == yd[0] == ydd[0] == 0.0
    assert y[-1] == pytest.approx(2.0)
    away = (np.abs(t - 1.0) > 3e-4) & (np.abs(t - 2.5) > 3e-4)  # y''' jumps at the start and the end of the rise
    away[:5] = away[-5:] = False
    for f, df in ((Y, y), (y, yd), (yd, ydd), (ydd, yddd)):
        num = np.gradient(f, t)
        assert np.max(np.abs(num[away] - df[away])) < 1e-3 * max(1.0, np.max(np.abs(df)))


needs_cc = pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None, reason="needs make and cc")


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    from platoon_smo.attack.resim import simulator
    from platoon_smo.designer.numeric import numeric_design

    nd = numeric_design()
    lib, summary = RS.build_residual_library(nd, tmp_path_factory.mktemp("rs") / "bundle")
    return nd, simulator(nd), lib, summary


def _run(bundle, du, dy):
    nd, sim, lib, _ = bundle
    return RS.replay(lib, sim.run(sim.inputs(du, dy)), 10.0)


@needs_cc
def test_compiled_residuals_do_not_see_a_stealthy_ramp_but_see_the_same_data_without_the_gap_integral(bundle):
    nd, sim, lib, summary = bundle
    K = int(round(20.0 / sim.dt)) + 1
    t = np.arange(K) * sim.dt
    du, dy, jerk, acc = RS.stealthy_inputs(nd, t, 10.0, 5.0, 10.0, "true")
    assert jerk <= 50.0 and acc <= summary["a_max"]
    rec = _run(bundle, du, dy)
    assert not rec["alarmed"] and rec["alarms_before_onset"] == 0
    assert rec["max_ratio"] < 0.5
    bad = dy.copy()
    bad[:, 0] = 0.0  # Delta gap = 0 instead of int Delta_y1: the data are no healthy world's
    rec_bad = _run(bundle, du, bad)
    assert rec_bad["alarmed"]
    assert rec_bad["per_residual"]["gap"]["max_ratio"] > 1.0


@needs_cc
def test_a_hidden_input_beyond_the_jerk_bound_is_seen_by_the_u_prev_residual(bundle):
    nd, sim, lib, summary = bundle
    K = int(round(20.0 / sim.dt)) + 1
    t = np.arange(K) * sim.dt
    du, dy, _, _ = RS.stealthy_inputs(nd, t, 10.0, 5.0, 10.0, "true", hidden=2000 * 50.0 * sim.dt / 2)
    rec = _run(bundle, du, dy)
    assert rec["alarmed"]
    assert rec["per_residual"]["u_prev"]["max_ratio"] > 1.0


@needs_cc
def test_the_compiled_residuals_cancel_the_discrete_stealthy_image_to_round_off(bundle):
    nd, sim, lib, summary = bundle
    pr = RS.pure_response(lib, summary, nd, size=1.0, rise=1.0)
    for name, v in pr["zoh"]["per_residual"].items():
        assert v["max_abs_r"] < 1e-9, name  # thresholds are about 1: double round-off of W O = 0 only
    assert pr["sampled nominal"]["within_bound"] and pr["sampled true"]["within_bound"]
    # the true variant is not in the residual's graph: its eta~ term is far above round-off
    assert pr["sampled true"]["per_residual"]["u_prev"]["max_abs_r"] > 1e-3


def test_residuals_command_says_not_computed_for_a_model_without_the_four_outputs(tmp_path, capsys):
    from platoon_smo.cli import main

    root = Path(__file__).resolve().parents[2]
    assert main(["residuals", "--params", str(root / "examples" / "no_accel.toml"), "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "residual_stealth.json").read_text())
    assert doc["applicable"] is False and "four outputs" in doc["reason"]
    assert "Not computed:" in (tmp_path / "residual_stealth.md").read_text()


@pytest.mark.slow
def test_residuals_command_writes_the_study_and_its_verdicts_follow_the_data(tmp_path):
    from platoon_smo.attack.residual_stealth import markdown
    from platoon_smo.cli import main

    assert main(["residuals", "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "residual_stealth.json").read_text())
    md = (tmp_path / "residual_stealth.md").read_text()
    assert doc["applicable"] and doc["kernel_inclusion"]["stealthy_image_annihilated"]
    assert "is stealthy for the residuals too" in md
    # the verdict is computed, not written: a failed step of the decision turns it into NOT established
    doc["kernel_inclusion"]["W_O_zero"] = False
    assert "**NOT established**" in markdown(doc) and "stealthy for the residuals too" not in markdown(doc)
