"""Which detector a campaign runs (platoon_smo.campaign.plugins.DETECTORS): the deploy option "paper" is the
deployed bundle (the paper's T through the fault policy smo_update), "legacy" the raw smo_step that
``platoon-smo simulate`` runs; a measurement start latches false alarms in the raw step and not in
the policy."""

import json

import numpy as np
import pytest

from platoon_smo.campaign.spec import params_fields
from platoon_smo.campaign.worker import WorkerSpec, _inputs, loop_for, measure, run_one, world_params
from platoon_smo.cli import main
from platoon_smo.designer.params import load_params

#: healthy drives (noise at its bound, a manoeuvring leader, r_tau inside its bounds) whose raw step latched
#: an alarm from a measurement start: found by running 30 sampled drives of 60 s (2 of them latched)
LATCHING = ((8, 0.86, 1.11), (18, 0.49, 1.18))


@pytest.fixture(scope="module")
def build_dir(build_root):
    return build_root


def _row(P, **kw):
    row = {"design": "2134:3", "tau": P.tau, "noise": 1.0, "vehicles": 2, "fault": "none", "class": "healthy",
           "channel": "", "magnitude": np.nan, "onset": np.nan, "knowledge": "", "leader": 0.5, "r_tau": 1.1,
           "start": "measurement", "seed": 1, "deploy": "paper"}
    row.update(kw)
    return row


@pytest.mark.parametrize("seed,leader,r_tau", LATCHING)
def test_the_policy_raises_no_latched_alarm_where_the_raw_step_did(seed, leader, r_tau, build_dir):
    P = load_params()
    ws = WorkerSpec(params_fields(P), P.dt, P.method, 60.0, 1, str(build_dir))
    row = _row(P, seed=seed, leader=leader, r_tau=r_tau)
    raw = run_one(ws, {**row, "deploy": "legacy"})[0]
    pol = run_one(ws, {**row, "deploy": "paper"})[0]
    assert raw["error"] == pol["error"] == ""
    assert raw["alarm_at_end"] and raw["min_margin"] < 0  # the raw step's latched false alarm
    assert not pol["alarm"] and pol["min_margin"] > 0
    assert pol["trust_points"] == 1 and pol["unusable"] == 0  # one start from the measurement, nothing bridged
    assert pol["armed_at"] == pytest.approx(5.0)  # the window + hold (0.65 s) ends before t_transient
    assert raw["min_gap"] == pol["min_gap"]  # the plant does not see the detector


def test_legacy_is_the_raw_loop_of_simulate_and_paper_its_policy(build_dir):
    """Outcomes of the two options equal measure() of CompiledLoop.run with either detector on the same inputs."""
    P = load_params()
    ws = WorkerSpec(params_fields(P), P.dt, P.method, 8.0, 1, str(build_dir))
    row = _row(P, start="true", seed=3)
    e = loop_for(ws, "2134:3", "legacy", P.tau)
    assert e is not loop_for(ws, "2134:3", "paper", P.tau) and e.build == loop_for(ws, "2134:3", "paper", P.tau).build
    w = world_params(e, row["r_tau"], row["noise"])
    from platoon_smo.simulation.plant import build_platoon

    pl = build_platoon(w, 2, ws.dt)
    K = ws.n_steps
    inp = _inputs(ws, np.zeros(K), np.zeros((K, 4)), 3, w.zeta_bar, row["leader"])
    raw = measure(e.loop.run(pl, inp), np.nan, e.t_transient, 1)
    res = e.loop.run(pl, inp, detector="policy")
    tr = res.policy
    pol = measure(res, np.nan, e.t_transient, 1, tr)
    a, b = run_one(ws, {**row, "deploy": "legacy"})[0], run_one(ws, {**row, "deploy": "paper"})[0]
    for k in ("min_margin", "margin_1", "margin_4", "min_gap", "alarm"):
        assert a[k] == raw[k] and b[k] == pol[k], k
    assert a["margin_1"] != b["margin_1"]  # different thresholds (the ideal ones vs the bundle's default)


def test_campaign_json_names_the_detector_of_each_deploy_option(tmp_path, build_dir):
    spec = tmp_path / "d.toml"
    spec.write_text('[campaign]\nseed = 3\ndoe = "sampled"\nsamples = 2\nt_end = 6.0\n\n'
                    '[sweep]\nnoise = 1.0\nstart = "measurement"\n\n'
                    '[[attack]]\nclass = "healthy"\n\n'
                    '[[attack]]\nname = "raw"\nclass = "healthy"\nsweep = {deploy = "legacy"}\n')
    out = tmp_path / "out"
    assert main(["campaign", str(spec), "--out", str(out), "--workers", "1", "--build-dir", str(build_dir)]) == 0
    s = json.loads((out / "campaign.json").read_text())
    assert s["detectors"]["paper"]["step"].startswith("smo_update") and s["detectors"]["paper"]["option"] == "(a)"
    assert s["detectors"]["legacy"]["step"].startswith("smo_step")
    assert {r["deploy"] for r in s["false_alarm_rate"]["by_variant"]} == {"paper", "legacy"}
    md = (out / "campaign.md").read_text()
    assert "smo_update" in md and "## Findings" in md
    raw = next(r for r in s["false_alarm_rate"]["by_variant"] if r["deploy"] == "legacy")
    assert f"the raw step latched {raw['latched']['k']} of {raw['latched']['n']}" in md
    assert s["false_alarm_rate"]["deploy"] == ["paper"]  # the pooled rate is the deployed detector's


def test_the_residual_option_alarms_the_network_attack_the_paper_option_misses(build_dir):
    """Deploy option "residuals" (option (c)) is option (a) with the parity residuals in its bundle: a 1 m/s^2
    step on the received u_{i-1} from 10 s is missed by (a) and alarmed by (c) within 2 s, and the healthy drive
    of the same world stays silent in both (the plant is the same: the detector does not act on it)."""
    P = load_params()
    ws = WorkerSpec(params_fields(P), P.dt, P.method, 16.0, 1, str(build_dir))
    attack = _row(P, **{"class": "step", "channel": "u_prev", "magnitude": 1.0, "onset": 10.0, "seed": 4})
    a, c = (run_one(ws, {**attack, "deploy": dep})[0] for dep in ("paper", "residuals"))
    assert a["error"] == c["error"] == ""
    assert not a["detected"] and c["detected"] and not c["alarm_before_onset"]
    assert 0 < c["detection_delay"] < 2.0
    assert a["min_gap"] == c["min_gap"] and a["build"] != c["build"]
    healthy = _row(P, seed=4)
    assert not any(run_one(ws, {**healthy, "deploy": dep})[0]["alarm"] for dep in ("paper", "residuals"))
