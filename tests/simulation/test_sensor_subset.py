"""The closed loop with another sensor set: examples/no_accel.toml, y~ = [gap, rel_speed, v].

The controller reads the four measurements, the observer only its model's outputs (row selection
platoon_smo.simulation.loop.observer_rows, compiled into the driver as SIM_OBS_ROWS).  Checked here:
the rows; the compiled loop against the numpy loop for the 3-output design (atol 1e-9 as in
test_simulation.py); ``simulate --scenario all`` end to end on a short horizon; and (slow) that the
4-output path of Table 1 still writes byte for byte the committed reports/sim_*.csv.
CPU cost: two driver builds (~5 s each), ~10 s of closed loop; the slow test ~30 s.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from platoon_smo.cli import main
from platoon_smo.common.errors import ModelError
from platoon_smo.designer.numeric import numeric_design
from platoon_smo.designer.params import load_params
from platoon_smo.simulation.driver import build_driver, rows_header
from platoon_smo.simulation.loop import (
    LoopInputs,
    ReferenceLinkObserver,
    measurement_zeta_bar,
    observer_rows,
    run_numpy,
    to_measurements,
)
from platoon_smo.simulation.plant import build_platoon

ROOT = Path(__file__).resolve().parents[2]
NO_ACCEL = ROOT / "examples" / "no_accel.toml"
needs_cc = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")


@pytest.fixture(scope="module")
def na():
    from platoon_smo.codegen.design import build, choose

    P = load_params(NO_ACCEL)
    return P, build(choose(P), P).nd  # the chosen design of the model, 213:2


def test_rows_are_the_models_outputs_in_its_order(na, params):
    P, nd = na
    assert observer_rows(nd) == (0, 1, 2) and nd.p == 3 and nd.h == 2
    assert observer_rows(numeric_design(params=params)) == (0, 1, 2, 3)
    assert "#define SIM_OBS_ROWS {0, 1, 2}" in rows_header(nd)
    dy = to_measurements(nd, np.array([[1.0, 2.0, 3.0]]))
    assert dy.tolist() == [[1.0, 2.0, 3.0, 0.0]]


def test_rows_refuse_an_output_the_loop_does_not_measure():
    from types import SimpleNamespace as S

    with pytest.raises(ModelError, match=r"has outputs \['gap', 'jerk'\]"):
        observer_rows(S(model=S(outputs=("gap", "jerk"), n0=6, name="m")))


@needs_cc
def test_compiled_loop_matches_numpy_loop_for_three_outputs(na, build_root):
    P, nd = na
    loop = build_driver(nd, build_root=build_root)
    pl = build_platoon(P, 3)
    K = 3000
    t = np.arange(K) * P.dt
    dy = np.zeros((K, 4))
    dy[:, 0] = np.where(t > 0.1, 0.3, 0.0)
    dy[:, 1] = 0.2 * np.sin(3 * t)
    dy[:, 3] = 0.5  # on a_i, which this observer does not read: only the controller sees it
    zb = measurement_zeta_bar(nd, P.zeta_bar)
    assert zb.tolist() == [0.15, 0.3, 0.03, 0.0]  # no bound for a_i in no_accel.toml: noise-free
    inp = LoopInputs(K, 2, np.where(t > 0.05, 0.7, 0.0), dy, 1, 0.3 * np.sin(5 * t), 4, 1, zb, 50)
    rc = loop.run(pl, inp)
    rn = run_numpy(pl, inp, ReferenceLinkObserver.factory(nd, pl))
    assert rc.nu_fil.shape == (K, 3) and rc.estimate.shape == (K, 3) and rc.y_meas.shape == (K, 4)
    for f in ("y_meas", "u_recv", "gap", "rel_speed", "pair", "states", "min_gap",
              "nu_fil", "threshold", "threshold_lo", "estimate"):
        assert_allclose(getattr(rc, f), getattr(rn, f), rtol=0, atol=1e-9, err_msg=f)
    assert np.array_equal(rc.alarm, rn.alarm)
    # the attack on a_i changes the trajectory (the controller reads it) ...
    dy0 = dy.copy()
    dy0[:, 3] = 0.0
    r0 = loop.run(pl, LoopInputs(K, 2, inp.delta_u, dy0, 1, inp.d, 4, 1, inp.zeta_bar, 50))
    assert np.max(np.abs(r0.gap - rc.gap)) > 1e-6
    # ... and the policy loop (campaign) takes the 3-output bundle too
    rp = loop.run(pl, inp, detector="policy")
    trace = rp.policy
    assert rp.nu_fil.shape == (K, 3) and trace.armed.shape == (K,)


@pytest.mark.slow  # an end-to-end run: simulate, every scenario at full length, for the 3-sensor set
@needs_cc
def test_simulate_all_runs_for_no_accel(tmp_path):
    out = tmp_path / "o"
    assert main(["simulate", "--scenario", "all", "--params", str(NO_ACCEL), "--t-end", "16",
                 "--healthy-seeds", "1", "--out", str(out)]) == 0
    for nm in ("healthy", "quantifiable", "stealthy", "nonstealthy"):
        doc = json.loads((out / f"sim_{nm}.json").read_text())
        assert doc["design"]["order"] == [2, 1, 3] and doc["design"]["channels_y"] == ["rel_speed", "z_gap", "z_v"]
        reads = doc["observer_reads"]
        assert reads["observer_reads"] == ["gap", "rel_speed", "v"] and reads["attacked_not_read"] == []
        assert reads["noise_bound"]["a"] == 0.0 and reads["noise_bound"]["rel_speed"] == 0.3
        assert len(doc["checks"]["no_false_alarm" if nm == "healthy" else "undetected"]["channels"]) == 3
        head = (out / f"sim_{nm}.csv").read_text().splitlines()[0].split(",")
        assert head.count("attack_a") == 1 and "nu_fil_z_v" in head and "nu_fil_z_a" not in head
        assert head == doc["csv"]["columns"] and head[-3:] == ["threshold_lo_rel_speed", "threshold_lo_z_gap",
                                                               "threshold_lo_z_v"]
    assert "estimates_3_correct" in json.loads((out / "sim_nonstealthy.json").read_text())["checks"]


def _header_and_body_sha(p: Path, renamed: dict[str, str]) -> tuple[list[str], str]:
    """A CSV's header (old numbered names mapped through ``renamed``) and the SHA-256 of its rows."""
    head, body = p.read_bytes().split(b"\n", 1)
    return [renamed.get(c, c) for c in head.decode().split(",")], hashlib.sha256(body).hexdigest()


@pytest.mark.slow
@needs_cc
def test_table1_simulate_is_byte_identical_to_the_committed_csv(report_dir):
    """The 4-output path: the full Table 1 run (60 s, 4 scenarios, the report's simulate step, shared with the
    end-to-end test) writes the committed reports/sim_*.csv: every row byte for byte, and the header the committed
    one (if the committed files predate the column rename, its numbered names mapped through the JSON's
    csv.renamed_from)."""
    out = report_dir
    names = sorted(p.name for p in (ROOT / "reports").glob("sim_*.csv"))
    assert len(names) == 5
    renamed = json.loads((out / "sim_healthy.json").read_text())["csv"]["renamed_from"]
    assert {n: _header_and_body_sha(out / n, {}) for n in names} == {
        n: _header_and_body_sha(ROOT / "reports" / n, renamed) for n in names}


@needs_cc
def test_faults_runs_for_no_accel(tmp_path):
    """The fault matrix on the 3-output detector: a case on a_i (not read) reaches the controller alone."""
    out = tmp_path / "f"
    assert main(["faults", "--params", str(NO_ACCEL), "--seeds", "1", "--healthy", "1", "--healthy-t-end", "2",
                 "--cases", "healthy,attack_v,attack_a,spike_a_1000,gap_0.5s", "--no-figures",
                 "--out", str(out)]) == 0
    doc = json.loads((out / "faults.json").read_text())
    assert doc["design"]["order"] == [2, 1, 3] and doc["observer_reads"]["detector_reads"] == ["gap", "rel_speed", "v"]
    rows = {r["case"]: r for r in doc["cases"]}
    assert len(rows["healthy"]["policy"]["max_ratio"]) == 3
    a = rows["attack_a"]["policy"]
    assert a["estimate"] is None and "not an output of model" in a["why_not_estimated"]
    assert a["detection_delay_max"] is None  # the detector cannot see it
    v = rows["attack_v"]["policy"]  # v is a filtered output of 213:2: estimated (Delta_v)
    assert v["estimated_within_20pct"] is True
    assert rows["spike_a_1000"]["policy"]["alarm_samples_max"] == 0


@pytest.mark.slow
@needs_cc
def test_table1_faults_is_byte_identical_to_the_committed_report(report_dir):
    """The 4-output path of ``faults``: the report's fault matrix (shared with the end-to-end test) has the
    committed faults.json's cases, every number of every case identical."""
    committed = json.loads((ROOT / "reports" / "faults.json").read_text())
    mine = json.loads((report_dir / "faults.json").read_text())
    assert mine["cases"] == committed["cases"]


def test_attack_model_moves_the_design_channels_onto_the_four_measurements(na, params):
    """attack/model.py for 213:2: the 'attack' output has rows [Delta_u, gap, rel_speed, v, a], a never attacked;
    for Table 1 the rows are the model's own (the 4-output model is the identity case)."""
    from platoon_smo.attack.model import build_model
    from platoon_smo.attack.program import attack_bounds

    P, nd = na
    for cls in ("quantifiable", "stealthy", "nonstealthy"):
        m = build_model(nd, cls)
        Ca, Da = m.outputs["attack"]
        assert Ca.shape[0] == 5 and not np.any(Ca[4]) and not np.any(Da[4]), cls
        assert m.outputs["nu_fil"][0].shape[0] == 3
    assert attack_bounds(nd).tolist() == [10.0, 10.0, 10.0, 10.0, 0.0]
    assert attack_bounds(numeric_design(params=params)).tolist() == [10.0, *params.Delta_y_bar]


@pytest.mark.slow  # an end-to-end run: attack with its re-simulations in the C loop, for the 3-sensor set
@needs_cc
def test_attack_all_classes_for_no_accel_agree_with_the_compiled_loop(tmp_path):
    """The LPs of the three classes on the 3-output design, re-simulated in the compiled loop: the program's
    nu_fil and gap at its samples against the noiseless C run within 1e-2 (the bound of tests/attack)."""
    out = tmp_path / "a"
    assert main(["attack", "--class", "all", "--window", "5", "--params", str(NO_ACCEL), "--out", str(out)]) == 0
    for cls in ("quantifiable", "stealthy", "nonstealthy"):
        doc = json.loads((out / f"attack_{cls}.json").read_text())
        assert doc["design"]["order"] == [2, 1, 3], cls
        me = doc["resimulation"]["model_error"]
        assert len(me["max_abs_nu_fil_error"]) == 3 and max(me["max_abs_nu_fil_error"]) < 1e-2, cls
        assert me["max_abs_gap_error"] < 1e-2, cls
        head = (out / f"attack_{cls}.csv").read_text().splitlines()[0].split(",")
        assert head[:6] == ["t", "attack_u", "attack_gap", "attack_rel_speed", "attack_v", "attack_a"]
        col = [float(r.split(",")[5]) for r in (out / f"attack_{cls}.csv").read_text().splitlines()[1:]]
        assert max(map(abs, col)) == 0.0, cls  # a_i: not an output of the model, not attacked by these programs
