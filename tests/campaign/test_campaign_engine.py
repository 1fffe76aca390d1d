"""The Dask engine end to end on a small campaign: the same files with 1 worker, 2 workers and through a
scheduler; resuming after an interruption; refusing another spec's directory (platoon_smo.campaign)."""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from platoon_smo.campaign import store as store_mod
from platoon_smo.campaign.engine import local_cluster, run_campaign
from platoon_smo.campaign.spec import load_spec
from platoon_smo.cli import main

SPEC = """
[campaign]
seed = 11
doe = "sampled"
samples = 3
t_end = 8.0
chunk = 4

[sweep]
r_tau = {range = [1.0, 1.2]}
noise = {range = [0.0, 1.0]}
leader = {range = [0.0, 1.0]}
vehicles = [2, 3]

[[attack]]
class = "healthy"
samples = 6

[[attack]]
class = "step"
channel = "a"
magnitude = [1.0, 4.0]
onset = 6.0

[[attack]]
class = "quantifiable"
magnitude = 2.5
onset = 6.0
"""
N_RUNS = 4 + 15  # reference: 1 + 2 + 1; samples: 6 + 2 x 3 + 3
N_CHUNKS = 5


@pytest.fixture(scope="module")
def build_dir(build_root):
    return build_root


@pytest.fixture(scope="module")
def spec_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("campaign_spec") / "small.toml"
    p.write_text(SPEC)
    return p


@pytest.fixture(scope="module")
def one_worker(spec_path, build_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("w1") / "out"
    assert main(["campaign", str(spec_path), "--out", str(out), "--workers", "1", "--build-dir", str(build_dir)]) == 0
    return out


def _files(out):
    return (out / "campaign.json").read_bytes(), pq.read_table(out / "runs.parquet")


def _same(a, b) -> bool:
    """Two run tables hold the same rows (NaN equal to NaN, which pyarrow's Table.equals does not grant)."""
    if a.schema != b.schema or a.num_rows != b.num_rows:
        return False
    for k in a.column_names:
        x, y = a.column(k).to_numpy(zero_copy_only=False), b.column(k).to_numpy(zero_copy_only=False)
        if not np.array_equal(x, y, equal_nan=x.dtype.kind == "f"):
            return False
    return True


def test_outputs_of_a_small_campaign(one_worker):
    s = json.loads((one_worker / "campaign.json").read_text())
    assert s["runs"]["total"] == N_RUNS and s["runs"]["reference"] == 4 and s["runs"]["errors"] == 0
    assert not (one_worker / "parts").exists()  # complete: runs.parquet holds every run, the parts are gone
    t = pq.read_table(one_worker / "runs.parquet")
    assert t.num_rows == N_RUNS and t.column("run").to_pylist() == list(range(N_RUNS))
    for col in ("first_alarm", "detection_delay", "crash", "min_gap", "closing_speed", "min_margin"):
        assert col in t.column_names
    far = s["false_alarm_rate"]
    assert far["n"] == 6 and 0 <= far["ci95"][0] <= far["estimate"] <= far["ci95"][1] <= 1
    det = {(r["attack"], r["magnitude"]): r for r in s["detection"]}
    assert set(det) == {("step_a", 1.0), ("step_a", 4.0), ("quantifiable", 2.5)}
    # a 4 m/s^2 step on the acceleration sensor is far outside the z_a band: every run detects it, after the onset
    big = det[("step_a", 4.0)]
    assert big["probability"]["k"] == big["n"] == 3 and big["alarm_before_onset"] == 0
    assert big["delay"]["min"] > 0 and big["delay"]["max"] < 2.0
    assert {r["attack"] for r in s["reference_runs"]} == {"healthy", "step_a", "quantifiable"}
    assert s["spec_hash"] and s["versions"]["dask"] and s["spec"]["campaign"]["runs"] == N_RUNS
    for f in ("campaign.md", "fig_detection.png", "fig_harm.png", "fig_false_alarm.png", "spec.toml", "manifest.json"):
        assert (one_worker / f).stat().st_size > 0, f
    assert "Clopper-Pearson" in (one_worker / "campaign.md").read_text()


def test_same_results_with_two_workers_and_through_a_scheduler(one_worker, spec_path, build_dir, tmp_path):
    ref_json, ref_table = _files(one_worker)
    out2 = tmp_path / "w2"
    assert main(["campaign", str(spec_path), "--out", str(out2), "--workers", "2", "--build-dir", str(build_dir)]) == 0
    cluster = local_cluster(1, tcp=True)  # a scheduler and a worker on 127.0.0.1, reached by address
    try:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        out3 = tmp_path / "sched"
        assert main(["campaign", str(spec_path), "--out", str(out3), "--scheduler", cluster.scheduler_address,
                     "--build-dir", str(build_dir)]) == 0
    finally:
        cluster.close()
    for out in (out2, out3):
        js, table = _files(out)
        assert js == ref_json
        assert _same(table, ref_table)
        assert (out / "campaign.md").read_bytes() == (one_worker / "campaign.md").read_bytes()


def test_interrupted_campaign_resumes_to_the_same_result(one_worker, spec_path, build_dir, tmp_path, monkeypatch):
    ref_json, ref_table = _files(one_worker)
    spec = load_spec(spec_path)
    out = tmp_path / "out"
    real = store_mod.Store.write_part
    written = []

    def write_then_die(self, c, columns):
        if len(written) == 2:
            raise KeyboardInterrupt  # the campaign is killed after two chunks
        written.append(c)
        return real(self, c, columns)

    monkeypatch.setattr(store_mod.Store, "write_part", write_then_die)
    with pytest.raises(KeyboardInterrupt):
        run_campaign(spec, out, spec_path.read_text(), workers=1, build_dir=build_dir, progress=False, figures=False)
    monkeypatch.setattr(store_mod.Store, "write_part", real)
    assert sorted(int(p.stem[-6:]) for p in (out / "parts").glob("part-*.parquet")) == sorted(written)
    assert not (out / "campaign.json").exists()
    # a corrupt part (a truncated file) is found invalid and computed again
    bad = out / "parts" / f"part-{written[0]:06d}.parquet"
    bad.write_bytes(bad.read_bytes()[:100])
    (out / "parts" / ".part-000004.parquet.x.tmp").write_bytes(b"left by a SIGKILL")
    res = run_campaign(spec, out, spec_path.read_text(), workers=2, build_dir=build_dir, progress=False,
                       figures=False)
    assert (res.reused, res.invalid, res.computed) == (1, 1, N_CHUNKS - 1)
    js, table = _files(out)
    assert js == ref_json and _same(table, ref_table)
    assert not list((out / "parts").glob(".*.tmp"))
    # nothing left to do: a second re-run computes nothing and writes the same files
    res = run_campaign(spec, out, spec_path.read_text(), workers=1, build_dir=build_dir, progress=False,
                       figures=False)
    assert res.computed == 0 and res.reused == N_CHUNKS and _files(out)[0] == ref_json
    # a corrupt runs.parquet (and no parts left) is no evidence of anything: everything is computed again
    runs = out / "runs.parquet"
    runs.write_bytes(runs.read_bytes()[:-64])
    res = run_campaign(spec, out, spec_path.read_text(), workers=2, build_dir=build_dir, progress=False,
                       figures=False)
    assert res.computed == N_CHUNKS and _files(out)[0] == ref_json


def test_another_spec_in_the_same_directory_is_refused(one_worker, spec_path, build_dir, tmp_path, capsys):
    other = tmp_path / "other.toml"
    other.write_text(SPEC.replace("seed = 11", "seed = 12"))
    before = {p: p.read_bytes() for p in one_worker.rglob("*") if p.is_file()}
    assert main(["campaign", str(other), "--out", str(one_worker), "--build-dir", str(build_dir)]) == 2
    assert "spec hash" in capsys.readouterr().err
    assert {p: p.read_bytes() for p in one_worker.rglob("*") if p.is_file()} == before
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "sim_healthy.json").write_text("{}")
    assert main(["campaign", str(spec_path), "--out", str(foreign)]) == 2
    assert "holds no campaign" in capsys.readouterr().err
    assert sorted(p.name for p in foreign.iterdir()) == ["sim_healthy.json"]


def test_an_unreachable_scheduler_exits_2_and_writes_nothing(spec_path, tmp_path, capsys, monkeypatch):
    from platoon_smo.campaign import engine

    monkeypatch.setattr(engine, "CONNECT_TIMEOUT", "1s")
    out = tmp_path / "out"
    assert main(["campaign", str(spec_path), "--out", str(out), "--scheduler", "tcp://127.0.0.1:9"]) == 2
    assert "--scheduler" in capsys.readouterr().err and not out.exists()


def test_reference_run_is_the_papers_single_run(one_worker, build_dir):
    """The quantifiable reference row equals Sec. VI's construction run directly through the simulation layer,
    with the deploy option "paper"'s detector: the bundle's fault policy (CompiledLoop.run with
    detector="policy"), started at the true state."""
    from platoon_smo.designer.numeric import numeric_design
    from platoon_smo.designer.params import load_params
    from platoon_smo.simulation.driver import build_driver
    from platoon_smo.simulation.plant import build_platoon
    from platoon_smo.simulation.scenarios import SimContext, build_scenario

    P = load_params()
    nd = numeric_design(params=P)
    loop = build_driver(nd, build_root=build_dir)
    pl = build_platoon(P, 2)
    ctx = SimContext(P, nd, pl, lambda i: loop.run(pl, i), 80000, P.seed, t_on=6.0)
    sc = build_scenario("quantifiable", ctx)
    import dataclasses

    res = loop.run(pl, dataclasses.replace(sc.inputs, delta_u=2.5 * sc.inputs.delta_u,
                                           delta_y=2.5 * sc.inputs.delta_y), detector="policy")
    t = pq.read_table(one_worker / "runs.parquet").to_pydict()
    i = next(i for i in range(N_RUNS) if t["role"][i] == "reference" and t["attack"][i] == "quantifiable")
    al = np.flatnonzero(res.alarm)
    assert t["first_alarm"][i] == (al[0] * 1e-4 if al.size else None) or (not al.size and np.isnan(t["first_alarm"][i]))
    assert t["min_gap"][i] == float(res.min_gap[0])
    assert t["crash"][i] == bool(res.first_crash[0] >= 0)


def test_r_tau_has_no_effect_while_the_leader_cruises(build_dir):
    """eta~ = (r_tau - 1)(u_{i-1} - a_{i-1}) = 0 at the paper's constant speed: r_tau changes nothing;
    with a manoeuvring leader (the `leader` axis) it does."""
    from platoon_smo.campaign.spec import params_fields
    from platoon_smo.campaign.worker import WorkerSpec, run_one
    from platoon_smo.designer.params import load_params

    P = load_params()
    ws = WorkerSpec(params_fields(P), P.dt, P.method, 8.0, 1, str(build_dir))
    row = {"design": "2134:3", "deploy": "paper", "tau": P.tau, "noise": 1.0, "vehicles": 2, "fault": "none",
           "class": "healthy", "channel": "", "magnitude": np.nan, "onset": np.nan, "knowledge": "", "seed": 9,
           "start": "true"}
    o = {(lead, r): run_one(ws, {**row, "leader": lead, "r_tau": r})[0] for lead in (0.0, 1.0) for r in (1.0, 1.2)}
    floats = [k for k, v in o[(0.0, 1.0)].items() if isinstance(v, float) and np.isfinite(v)]
    assert all(o[(0.0, 1.0)][k] == o[(0.0, 1.2)][k] for k in floats)
    differ = [k for k in floats if o[(1.0, 1.0)][k] != o[(1.0, 1.2)][k]]
    assert "margin_1" in differ, differ


def test_the_reports_index_quotes_a_campaign_in_its_folder(one_worker, tmp_path):
    import shutil

    from platoon_smo.report import index_markdown

    assert "## Campaign" not in index_markdown(tmp_path)
    shutil.copytree(one_worker, tmp_path / "campaign")
    md = index_markdown(tmp_path)
    far = json.loads((one_worker / "campaign.json").read_text())["false_alarm_rate"]
    assert "## Campaign" in md and f"{far['k']} of {far['n']} runs" in md and "campaign/campaign.md" in md


def test_a_staged_report_quotes_the_campaign_of_its_final_folder(one_worker, tmp_path):
    """`report` writes its index inside a staging directory; the campaign it quotes is in the final --out
    (a report run once had an index without the campaign that sat beside it)."""
    import shutil

    from platoon_smo.report import index_markdown

    final, staging = tmp_path / "reports", tmp_path / "reports" / ".platoon-smo-run-x"
    staging.mkdir(parents=True)
    shutil.copytree(one_worker, final / "campaign")
    assert "## Campaign" not in index_markdown(staging)
    md = index_markdown(staging, final)
    assert "## Campaign" in md and "--out DIR/campaign` (DIR: the folder of this index)" in md


def test_measurement_start_is_the_bundles_guess_from_the_first_sample(build_dir):
    """start = "measurement": x~(0) = C~^+ (y~(0) - c~) reproduces the first (noisy) measurement; the run differs
    from the true-state start only through that start."""
    from platoon_smo.campaign.spec import params_fields
    from platoon_smo.campaign.worker import WorkerSpec, _inputs, loop_for, measurement_start, run_one, world_params
    from platoon_smo.designer.numeric import _f
    from platoon_smo.designer.params import load_params
    from platoon_smo.simulation.noise import noise_block
    from platoon_smo.simulation.plant import build_platoon

    P = load_params()
    ws = WorkerSpec(params_fields(P), P.dt, P.method, 8.0, 1, str(build_dir))
    e = loop_for(ws, "2134:3", "paper", P.tau)
    w = world_params(e, P.r_tau, 1.0)
    pl = build_platoon(w, 3, ws.dt)
    K = ws.n_steps
    inp = _inputs(ws, np.zeros(K), np.zeros((K, 4)), 4, w.zeta_bar)
    xt0, z0 = measurement_start(e, pl, inp)
    y0 = pl.measure(pl.s0) + noise_block(4, 0, 1, 2, w.zeta_bar)[0]
    C = _f(e.nd.model.C)
    c = np.array([-P.L, 0.0, 0.0, 0.0])
    assert np.allclose(xt0 @ C.T + c, y0, atol=1e-12)  # C~ has full row rank: the guess reproduces y~(0)
    assert np.allclose(z0, y0[:, [j - 1 for j in e.nd.ext.y2]], atol=0)
    row = {"design": "2134:3", "deploy": "paper", "tau": P.tau, "noise": 1.0, "vehicles": 2, "fault": "none",
           "class": "healthy", "channel": "", "magnitude": np.nan, "onset": np.nan, "knowledge": "", "seed": 9,
           "leader": 0.5, "r_tau": 1.1}
    a, _ = run_one(ws, {**row, "start": "true"})
    b, _ = run_one(ws, {**row, "start": "measurement"})
    assert a["min_gap"] == b["min_gap"]  # the plant does not see the observer's start ...
    assert a["margin_1"] != b["margin_1"]  # ... the EOI does


def _copy(src, dst):
    import shutil

    shutil.copytree(src, dst)
    return dst


def test_check_passes_on_a_complete_campaign_and_names_what_changed(one_worker, tmp_path, capsys):
    out = _copy(one_worker, tmp_path / "c")
    assert main(["check", "--out", str(out)]) == 0
    assert "a complete campaign, all as recorded" in capsys.readouterr().out
    (out / "campaign.md").write_text("edited")
    assert main(["check", "--out", str(out)]) == 3
    printed = capsys.readouterr().out.strip().splitlines()
    assert len(printed) == 1 and "differ from manifest.json (campaign.md)" in printed[0], printed
    (out / "notes.txt").write_text("by hand")
    assert main(["check", "--out", str(out)]) == 3
    assert "a campaign does not write (notes.txt)" in capsys.readouterr().out


def test_check_of_an_unfinished_campaign_says_how_to_finish_it(one_worker, tmp_path, capsys):
    out = _copy(one_worker, tmp_path / "c")
    (out / "runs.parquet").unlink()
    (out / "parts").mkdir()
    (out / "parts" / "part-000000.parquet").write_bytes(b"x")
    assert main(["check", "--out", str(out)]) == 3
    assert "not finished: 1 chunk files in parts/" in capsys.readouterr().out


def test_a_second_campaign_into_a_folder_being_written_is_refused(one_worker, spec_path, build_dir, tmp_path, capsys):
    out = _copy(one_worker, tmp_path / "c")
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    with store_mod.Store(out, "x").locked():  # another campaign holds the folder (flock: any open file description)
        assert main(["campaign", str(spec_path), "--out", str(out), "--build-dir", str(build_dir)]) == 2
    assert "another campaign is writing into this folder now" in capsys.readouterr().err
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    fresh = tmp_path / "new" / "campaign"
    with store_mod.Store(tmp_path / "other", "x").locked():
        pass
    with pytest.raises(Exception):  # noqa: B017 - a failure before anything is written removes the folder it made
        with store_mod.Store(fresh, "x").locked():
            raise RuntimeError("prepare failed")
    assert not (tmp_path / "new").exists()


def test_signals_during_the_clusters_shutdown_are_delivered_after_it():
    import os
    import signal

    from platoon_smo.campaign.engine import _signals_deferred

    reached = []
    with pytest.raises(KeyboardInterrupt):
        with _signals_deferred():
            os.kill(os.getpid(), signal.SIGINT)  # inside: held back
            reached.append("the rest of the shutdown ran")
    assert reached == ["the rest of the shutdown ran"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
