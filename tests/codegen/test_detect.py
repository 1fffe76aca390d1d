"""platoon-smo detect: a car's log (own names, units, rates, lost packets) through the deployed bundle."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from platoon_smo.cli import main
from platoon_smo.codegen.drive_log import (
    TIMEOUT_PERIODS,
    TYPICAL_RATE,
    ChannelSpec,
    ColumnMap,
    Stream,
    column_map,
    parse_unit,
    resample,
    sensor_streams,
)
from platoon_smo.common.errors import ParameterError

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
LOG, MAP = EXAMPLES / "drive_log.csv", EXAMPLES / "drive_map.toml"


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    """Option (a)'s bundle (the SMO and its fault policy; the default bundle adds the residuals: res_bundle)."""
    d = tmp_path_factory.mktemp("bundle")
    assert main(["codegen", "--residuals", "off", "--out", str(d)]) == 0
    return d / "smo_bundle"


def _detect(out: Path, log: Path, bundle: Path, *extra) -> dict:
    assert main(["detect", str(log), "--bundle", str(bundle), "--out", str(out), *extra]) == 0
    return json.loads((out / "detect.json").read_text())


def _with_attack(src: Path, dst: Path, t_on_ms: float, add_g: float) -> Path:
    """The example log with add_g [g] on the acceleration sensor from t_on_ms."""
    with src.open(newline="") as f:
        rows = list(csv.reader(f))
    ta, a = rows[0].index("t_can_ms"), rows[0].index("long_accel_g")
    for r in rows[1:]:
        if r[a] and float(r[ta]) >= t_on_ms:
            r[a] = f"{float(r[a]) + add_g:.4f}"
    with dst.open("w", newline="") as f:
        csv.writer(f).writerows(rows)
    return dst


@pytest.fixture(scope="module")
def healthy(tmp_path_factory, bundle):
    out = tmp_path_factory.mktemp("healthy")
    return out, _detect(out, LOG, bundle, "--map", str(MAP))


def test_example_log_goes_to_a_verdict_and_a_figure(healthy):
    out, doc = healthy
    assert doc["verdict"] == "no alarm" and doc["alarms"] == [] and doc["first_alarm_s"] is None
    png = (out / "fig_detect.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    assert doc["design"]["label"] == "2134:3" and doc["design"]["deploy"] == "paper"
    assert doc["bundle"]["design_id"].startswith("0x") and len(doc["bundle"]["smo_generated_c_sha256"]) == 64
    head = (out / "detect.csv").read_text().splitlines()[0].split(",")
    assert head[:5] == ["t", "phase", "alarm", "alarm_cause", "unusable"]
    assert {"nu_fil_z_a", "threshold_z_a", "threshold_lo_z_a", "estimate_Delta_u", "gap", "u_prev"} <= set(head)


def test_example_log_rates_units_and_lost_packets_are_reported(healthy):
    _, doc = healthy
    rep = doc["resampling"]["inputs"]
    # examples/make_drive_log.py: radar 20 Hz, CAN 100 Hz, V2V 10 Hz, stamps jittered by +-1 ms
    for name, rate in (("gap", 20), ("rel_speed", 20), ("v", 100), ("a", 100), ("u", 100), ("u_prev", 10)):
        assert rep[name]["rate_hz"] == pytest.approx(rate, rel=0.01), name
        assert 0 < rep[name]["jitter_max_s"] <= 0.002 + 1e-9 and not rep[name]["jitter_flagged"]
    # 5 % of the V2V messages lost and a burst of 5 at 21.0 s (0.6 s without u_prev, timeout 0.3 s)
    assert rep["u_prev"]["dropouts"] >= 5 and rep["u_prev"]["longest_interval_s"] == pytest.approx(0.6, abs=0.003)
    assert rep["u_prev"]["stale_fraction"] == pytest.approx(0.3 / 30, rel=0.05)
    assert rep["gap"]["dropouts"] == 0 and rep["v"]["stale_fraction"] == 0
    # the missing u_prev goes to the fault policy: its 0.3 s after the timeout are within the bridge (0.5 s), so
    # they are predicted by the last message (bridged), not unusable, and no trust point follows the start
    assert doc["bridged_fraction"] == pytest.approx(0.3 / 30, rel=0.05) and doc["unusable_fraction"] == 0
    assert doc["trust_points"][0]["why"].startswith("start") and len(doc["trust_points"]) == 1
    # the values are in SI after conversion (cm, km/h, g): the gap starts near r + h_ref v = 7.1 m
    first = (healthy[0] / "detect.csv").read_text().splitlines()[1].split(",")
    cols = (healthy[0] / "detect.csv").read_text().splitlines()[0].split(",")
    assert 6.5 < float(first[cols.index("gap")]) < 8.0 and 7.5 < float(first[cols.index("v")]) < 8.5


def test_attack_on_the_acceleration_sensor_is_alarmed(tmp_path, bundle):
    log = _with_attack(LOG, tmp_path / "attacked.csv", 15000.0, 0.2)  # +0.2 g = +1.96 m/s^2 from 15 s
    doc = _detect(tmp_path / "out", log, bundle, "--map", str(MAP))
    assert doc["verdict"].startswith("alarm")
    first = doc["alarms"][0]
    assert 15.0 <= first["start_s"] < 16.0 and "z_a" in first["channels"]


def test_flags_give_the_same_verdict_as_the_map(tmp_path, bundle, healthy):
    args = ["--column", "gap=radar_range_cm:cm", "--column", "rel_speed=radar_rate_kph:km/h",
            "--column", "v=veh_speed_kph:km/h", "--column", "a=long_accel_g:g", "--column", "u=accel_cmd",
            "--column", "u_prev=v2v_accel_cmd", "--time", "gap=t_radar_ms", "--time", "rel_speed=t_radar_ms",
            "--time", "v=t_can_ms", "--time", "a=t_can_ms", "--time", "u=t_can_ms", "--time", "u_prev=t_v2v_ms",
            "--time-unit", "ms"]
    doc = _detect(tmp_path, LOG, bundle, *args)
    ref = healthy[1]
    assert doc["column_map"]["source"] == "flags"
    for k in ("verdict", "alarms", "trust_points", "unusable_fraction", "armed_fraction", "final_estimates"):
        assert doc[k] == ref[k], k


def test_parquet_log_gives_the_same_result_as_csv(tmp_path, bundle, healthy):
    pa = pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    with LOG.open(newline="") as f:
        rows = list(csv.reader(f))
    cols = {h: [float(r[j]) if r[j] else None for r in rows[1:]] for j, h in enumerate(rows[0])}
    pq.write_table(pa.table(cols), tmp_path / "drive.parquet")
    doc = _detect(tmp_path / "out", tmp_path / "drive.parquet", bundle, "--map", str(MAP))
    for k in ("verdict", "trust_points", "unusable_fraction", "final_estimates"):
        assert doc[k] == healthy[1][k], k


def test_parquet_without_pyarrow_names_the_extra(tmp_path, monkeypatch, capsys, bundle):
    import builtins

    real = builtins.__import__

    def no_pyarrow(name, *a, **kw):
        if name.startswith("pyarrow"):
            raise ImportError(name)
        return real(name, *a, **kw)

    monkeypatch.setattr(builtins, "__import__", no_pyarrow)
    (tmp_path / "drive.parquet").write_bytes(b"PAR1")
    rc = main(["detect", str(tmp_path / "drive.parquet"), "--bundle", str(bundle), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "pip install 'platoon-smo[campaign]'" in err[0]


def _reordered(src: Path, dst: Path) -> Path:
    lines = src.read_text().splitlines()
    lines[100], lines[101] = lines[101], lines[100]  # two CAN messages swapped: its clock runs backwards
    dst.write_text("\n".join(lines) + "\n")
    return dst


@pytest.mark.parametrize("case,expect", [
    ("missing column", "has no column 'radar_range_cm' (the column of gap)"),
    ("unknown unit", "unknown unit 'furlong/fortnight' for a speed"),
    ("time runs backwards", "runs backwards"),
])
def test_bad_log_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, bundle, case, expect):
    log, cmap = LOG, MAP
    if case == "missing column":
        log = tmp_path / "log.csv"
        log.write_text(LOG.read_text().replace("radar_range_cm", "radar_dist", 1))
    elif case == "unknown unit":
        cmap = tmp_path / "map.toml"
        cmap.write_text(MAP.read_text().replace('"km/h"', '"furlong/fortnight"', 1))
    else:
        log = _reordered(LOG, tmp_path / "log.csv")
    out = tmp_path / "out"
    rc = main(["detect", str(log), "--map", str(cmap), "--bundle", str(bundle), "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and expect in err[0], err
    assert not out.exists() or not any(out.iterdir())


def test_out_of_order_drop_keeps_the_newest_sample(tmp_path, bundle):
    doc = _detect(tmp_path, _reordered(LOG, tmp_path / "log.csv"), bundle, "--map", str(MAP), "--out-of-order", "drop")
    assert doc["resampling"]["inputs"]["v"]["out_of_order_dropped"] == 1


# -- the resampling itself, on small hand-made streams --------------------------------------------------------

def test_units_convert_to_si_and_unknown_ones_are_refused():
    assert parse_unit("km/h", "speed", "v") == pytest.approx(1 / 3.6)
    assert parse_unit("g", "acceleration", "a") == 9.80665  # standard gravity
    assert parse_unit("cm", "length", "gap") == 0.01 and parse_unit("ms", "time", "t") == 1e-3
    with pytest.raises(ParameterError, match="unknown unit 'km/h' for an acceleration"):
        parse_unit("km/h", "acceleration", "a")


def test_default_timeouts_are_three_periods_of_the_typical_rates():
    m = column_map()
    for name, ch in m.channels.items():
        assert ch.timeout == pytest.approx(TIMEOUT_PERIODS / TYPICAL_RATE[name])
    assert m.channels["u_prev"].timeout == pytest.approx(0.3) and m.channels["v"].timeout == pytest.approx(0.03)


def test_sample_and_hold_tracks_age_and_a_stale_value_is_missing():
    s = Stream("u_prev", np.array([0.0, 0.1, 0.2, 0.7]), np.array([1.0, 2.0, 3.0, 4.0]), {"timeout_s": 0.27})
    r = resample({"u_prev": s}, 0.05)
    v, age = r.values["u_prev"], r.age["u_prev"]
    np.testing.assert_allclose(r.t, np.arange(15) * 0.05, atol=1e-12)
    # held: 1 on [0, 0.1), 2 on [0.1, 0.2), 3 from 0.2 until older than 0.27 s (t > 0.47), then missing; 4 from 0.7
    expect = [1, 1, 2, 2, 3, 3, 3, 3, 3, 3, np.nan, np.nan, np.nan, np.nan, 4]
    np.testing.assert_array_equal(v, np.array(expect, dtype=float))
    np.testing.assert_allclose(age[:5], [0, 0.05, 0, 0.05, 0], atol=1e-12)
    assert r.report["inputs"]["u_prev"]["stale_fraction"] == pytest.approx(4 / 15)


def test_duplicated_stamps_keep_the_last_row_and_jitter_is_flagged():
    t = np.array([0.0, 0.1, 0.1, 0.2, 0.33, 0.4, 0.47, 0.6])
    x = np.arange(t.size, dtype=float)
    cmap = ColumnMap({"v": ChannelSpec("v", "x", "m/s", "t", 1.0)})
    st = sensor_streams({"t": t, "x": x}, cmap)["v"]
    assert st.report["duplicated_stamps"] == 1
    np.testing.assert_array_equal(st.x, [0, 2, 3, 4, 5, 6, 7])  # the second row stamped 0.1 wins
    assert st.report["jitter_flagged"]  # intervals 0.1, 0.1, 0.13, 0.07, 0.07, 0.13: rms 0.026 s > 10 % of 0.1 s


def test_a_value_without_a_time_stamp_is_refused():
    cmap = ColumnMap({"v": ChannelSpec("v", "x", "m/s", "t", 1.0)})
    with pytest.raises(ParameterError, match="has a value but its time stamp 't' is empty"):
        sensor_streams({"t": np.array([0.0, np.nan, 0.2]), "x": np.array([1.0, 2.0, 3.0])}, cmap)


def test_one_shared_time_column_gives_the_same_result_as_one_per_sensor(tmp_path, bundle, healthy):
    """The example log rewritten with one time column t_ms (each row stamped by its own message's time)."""
    with LOG.open(newline="") as f:
        rows = list(csv.reader(f))
    head = rows[0]
    times = [j for j, h in enumerate(head) if h.startswith("t_")]
    keep = [j for j in range(len(head)) if j not in times]
    out_rows = [["t_ms"] + [head[j] for j in keep]]
    for r in rows[1:]:
        out_rows.append([next(r[j] for j in times if r[j])] + [r[j] for j in keep])
    with (tmp_path / "shared.csv").open("w", newline="") as f:
        csv.writer(f).writerows(out_rows)
    cmap = "\n".join(ln for ln in MAP.read_text().splitlines() if not ln.startswith("time = "))
    (tmp_path / "map.toml").write_text('time = "t_ms"\n' + cmap + "\n")
    doc = _detect(tmp_path / "out", tmp_path / "shared.csv", bundle, "--map", str(tmp_path / "map.toml"))
    assert {c["time"] for c in doc["column_map"]["channels"].values()} == {"t_ms"}
    for k in ("verdict", "trust_points", "unusable_fraction", "final_estimates"):
        assert doc[k] == healthy[1][k], k


def test_the_recording_in_chunks_gives_the_outputs_of_one_call(bundle):
    """run_update over consecutive slices carries the state: the same outputs bit for bit as one call."""
    from argparse import Namespace

    from platoon_smo.codegen.binding import Observer
    from platoon_smo.codegen.detect import detect as run_detect
    from platoon_smo.codegen.detect import read_drive

    inputs = ["gap", "rel_speed", "v", "a", "u_prev", "u"]
    args = Namespace(map=MAP, column=[], time=[], timeout=[], time_unit=None, out_of_order=None, log=LOG)
    _, streams = read_drive(args, inputs)
    chans, deltas = ["rel_speed", "z_gap", "z_v", "z_a"], ["Delta_u", "Delta_gap", "Delta_v", "Delta_a"]
    one = run_detect(streams, Observer(bundle), chans, deltas, inputs, chunk=10 ** 9)
    many = run_detect(streams, Observer(bundle), chans, deltas, inputs, chunk=7919)
    for f, a in one.out.items():
        np.testing.assert_array_equal(many.out[f], a, err_msg=f)
    assert one.summary == many.summary


def test_the_observer_starts_at_the_first_plausible_sample_however_late(tmp_path, bundle, healthy):
    """A log that opens with 1.2 s of an implausible range (300 m, beyond the bundle's y_hi) starts the observer
    at the first plausible sample, as smo_replay does, instead of giving up after the first second."""
    with LOG.open(newline="") as f:
        rows = list(csv.reader(f))
    tr, g = rows[0].index("t_radar_ms"), rows[0].index("radar_range_cm")
    for r in rows[1:]:
        if r[g] and float(r[tr]) < 1200.0:
            r[g] = "30000"
    far = tmp_path / "far_start.csv"
    with far.open("w", newline="") as f:
        csv.writer(f).writerows(rows)
    doc = _detect(tmp_path / "out", far, bundle, "--map", str(MAP))
    assert 1.2 <= doc["trust_points"][0]["t_s"] < 1.3, doc["trust_points"][0]


@pytest.mark.parametrize("kind", ["deep", "bigint", "bigfield", "underscore"])
def test_hostile_map_or_log_is_refused_in_one_line(tmp_path, capsys, bundle, kind):
    log, extra = LOG, ["--map", str(MAP)]
    if kind == "deep":
        (tmp_path / "m.toml").write_text("time = " + "[" * 5000 + "]" * 5000 + "\n")
        extra, needle = ["--map", str(tmp_path / "m.toml")], "deep"
    elif kind == "bigint":
        (tmp_path / "m.toml").write_text("time = " + "9" * 5000 + "\n")
        extra, needle = ["--map", str(tmp_path / "m.toml")], "not valid TOML"
    elif kind == "bigfield":
        log = tmp_path / "big.csv"
        log.write_text(LOG.read_text().replace("\n", "\n" + '"' + "1" * 200_000 + '"' + ",,,,,,,,\n", 1))
        needle = "line 2: not a CSV"
    else:
        log = tmp_path / "u.csv"
        lines = LOG.read_text().splitlines()
        lines[1] = lines[1].replace("749", "7_49", 1)
        log.write_text("\n".join(lines) + "\n")
        needle = "'7_49' is not a number"
    rc = main(["detect", str(log), "--bundle", str(bundle), "--out", str(tmp_path / "o"), *extra])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and needle in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "o" / "detect.json").exists()


@pytest.fixture(scope="module")
def res_bundle(tmp_path_factory):
    """A bundle of 'codegen --residuals on' (option (c)), as a car would deploy it."""
    d = tmp_path_factory.mktemp("res_bundle")
    assert main(["codegen", "--residuals", "on", "--out", str(d)]) == 0
    return d / "smo_bundle"


def _with_u_prev_step(src: Path, dst: Path, t_on_ms: float, add: float) -> Path:
    """The example log with add [m/s^2] on the received u_{i-1} (V2V) from t_on_ms."""
    with src.open(newline="") as f:
        rows = list(csv.reader(f))
    tv, u = rows[0].index("t_v2v_ms"), rows[0].index("v2v_accel_cmd")
    for r in rows[1:]:
        if r[u] and float(r[tv]) >= t_on_ms:
            r[u] = f"{float(r[u]) + add:.4f}"
    with dst.open("w", newline="") as f:
        csv.writer(f).writerows(rows)
    return dst


def test_residuals_on_the_healthy_drive_raise_no_alarm_and_keep_the_smo_s_outputs(tmp_path, healthy):
    """detect --residuals on (its own bundle with the residuals): no alarm on the example; the SMO's keys are those
    of the bundle without residuals (the residuals add bits, never change the SMO's), and the residual columns and
    keys are added."""
    out = tmp_path / "out"
    assert main(["detect", str(LOG), "--map", str(MAP), "--residuals", "on", "--out", str(out)]) == 0
    doc = json.loads((out / "detect.json").read_text())
    ref_out, ref = healthy
    assert doc["verdict"] == "no alarm" and doc["alarms"] == []
    for k in ("trust_points", "unusable_fraction", "armed_fraction", "final_estimates", "phase_fractions"):
        assert doc[k] == ref[k], k
    names = doc["residuals"]["names"]
    assert names == doc["bundle"]["residuals"] and "u_prev" in names and ref["residuals"] is None
    for name, r in doc["residuals"]["per_residual"].items():
        assert r["first_alarm_s"] is None and r["alarm_samples"] == 0 and r["max_ratio"] <= 1.0, (name, r)
        assert r["armed_fraction"] > 0.5 and r["cause"] == f"residual_{name}"
    head = (out / "detect.csv").read_text().splitlines()[0].split(",")
    ref_head = (ref_out / "detect.csv").read_text().splitlines()[0].split(",")
    assert head == ref_head + [f"residual_{n}" for n in names] + [f"residual_threshold_{n}" for n in names]
    rows = list(csv.DictReader((out / "detect.csv").read_text().splitlines()))
    armed = [r for r in rows if r["residual_u_prev"] != "nan"]
    assert armed and all(abs(float(r["residual_u_prev"])) <= float(r["residual_threshold_u_prev"]) for r in armed)
    # the figure has one panel more (|r| / threshold): taller by one panel's 1.9 in at 110 dpi
    height = [int.from_bytes((d / "fig_detect.png").read_bytes()[20:24], "big") for d in (out, ref_out)]
    assert height[0] - height[1] == pytest.approx(1.9 * 110, abs=2), height


def test_a_step_on_u_prev_raises_the_u_prev_residual_by_name(tmp_path, res_bundle):
    """+6 m/s^2 on the received u_{i-1} from 15 s: the example's V2V comes at 10 Hz, so detect covers the held messages
    (cfg.n_age = cfg.n_bridge, said in detect.json), at the price of the u_prev residual's small steps (below J T / 4
    = 1.25 m/s^2 no detector sees one; +2 m/s^2 stays under its threshold on held messages); the u_prev residual
    alarms within its design lag (70 blocks of 10 ms) and names itself as smo_replay does."""
    log = _with_u_prev_step(LOG, tmp_path / "u_prev.csv", 15000.0, 6.0)
    doc = _detect(tmp_path / "out", log, res_bundle, "--map", str(MAP))
    assert "cfg.n_age = cfg.n_bridge" in doc["bundle"]["configuration"]
    assert doc["verdict"].startswith("alarm")
    first = doc["alarms"][0]
    assert 15.0 <= first["start_s"] <= 15.0 + 0.7 + 0.1, first  # the V2V messages come every 0.1 s
    assert "residual_u_prev" in first["causes"] and set(first["channels"]) <= set(first["causes"])
    per = doc["residuals"]["per_residual"]["u_prev"]
    assert first["start_s"] <= per["first_alarm_s"] <= first["end_s"] and per["max_ratio"] > 1.0
    rows = list(csv.DictReader((tmp_path / "out" / "detect.csv").read_text().splitlines()))
    assert all(r["alarm"] == "0" for r in rows if float(r["t"]) < 15.0)
    named = [r for r in rows if "residual_u_prev" in r["alarm_cause"].split("+")]
    assert named and float(named[0]["t"]) == pytest.approx(per["first_alarm_s"], abs=0.011)
    k = next(i for i, r in enumerate(rows) if r is named[0])
    assert abs(float(rows[k]["residual_u_prev"])) > float(rows[k]["residual_threshold_u_prev"])


def test_residuals_flag_with_a_bundle_is_refused_in_one_line(tmp_path, capsys, res_bundle):
    rc = main(["detect", str(LOG), "--map", str(MAP), "--bundle", str(res_bundle), "--residuals", "on",
               "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "--residuals" in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "o" / "detect.json").exists()


def test_a_bundle_whose_design_json_claims_residuals_its_library_lacks_is_refused(tmp_path, capsys, bundle):
    res = tmp_path / "res"
    shutil.copytree(bundle, res)
    doc = json.loads((res / "design.json").read_text())
    doc["residuals"] = {"residuals": [{"name": "u_prev"}]}  # what codegen --residuals on records
    (res / "design.json").write_text(json.dumps(doc))
    rc = main(["detect", str(LOG), "--map", str(MAP), "--bundle", str(res), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "'u_prev'" in err and "residuals" in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "o" / "detect.json").exists()


def _synthetic(n: int, dt: float, alarm_at=(), unusable_at=()):
    """A Detection of n samples (two channels, one input) whose alarms and unusable samples are placed by hand."""
    from platoon_smo.codegen.detect import Detection
    from platoon_smo.codegen.drive_log import Resampled

    t = 5.0 + np.arange(n) * dt
    out = {"alarm": np.zeros(n, dtype=np.int32), "alarm_mask": np.zeros(n, dtype=np.int32),
           "events": np.zeros(n, dtype=np.int32), "phase": np.zeros(n, dtype=np.int32),
           "nu_fil": np.arange(2 * n, dtype=float).reshape(n, 2), "threshold": np.ones((n, 2)),
           "threshold_lo": -np.ones((n, 2)), "estimate": np.zeros((n, 1))}
    for k in alarm_at:
        out["alarm"][k], out["alarm_mask"][k] = 1, 0b10
    for k in unusable_at:
        out["events"][k] |= 1
    res = Resampled(t, {"v": np.arange(n, dtype=float)}, {"v": np.zeros(n)}, {})
    return Detection(res, out, 0, ["c0", "c1"], ["Delta_u"], {"dt": dt})


@pytest.mark.parametrize("n", [25, 21, 30, 31])
def test_every_row_of_detect_csv_is_a_sample_and_the_last_sample_has_its_own_row(n):
    """Rows every 10 samples; the samples after the last full period (21..n-1) are a row of their own, at the
    last sample, not folded into the row before them (whose t precedes the alarm it would carry)."""
    from platoon_smo.codegen.detect import _csv

    dt = 1e-3
    det = _synthetic(n, dt, alarm_at=[n - 1], unusable_at=[n - 2])
    rows = list(csv.DictReader(_csv(det, 10 * dt, ["v"]).splitlines()))
    ks = [int(r["v"]) for r in rows]  # the input v is the sample's index: which sample each row shows
    assert ks == sorted(set(list(range(0, n, 10)) + [n - 1])), ks
    for r, k in zip(rows, ks):
        assert float(r["t"]) == pytest.approx(5.0 + k * dt, abs=1e-12) and float(r["nu_fil_c0"]) == 2 * k
    # the alarm of the last sample is in the last row, at its t, and in no earlier row
    assert [r["alarm"] for r in rows] == ["0"] * (len(rows) - 1) + ["1"] and rows[-1]["alarm_cause"] == "c1"
    # the unusable sample n-2 is in the row that covers it: the last row, or the one at n-2 when that is a row
    covers = next(i for i, k in enumerate(ks) if k >= n - 2)
    assert [i for i, r in enumerate(rows) if r["unusable"] == "1"] == [covers]


def _cells_log(tmp_path, cells):
    """A shared-clock CSV log of the six inputs at 100 Hz for 1 s, with v's cells at rows 10, 11, ... replaced."""
    lines = ["t,gap,rel_speed,v,a,u_prev,u"]
    for k in range(100):
        v = cells[k - 10] if 10 <= k < 10 + len(cells) else "20.0"
        lines.append(f"{k / 100:.2f},10.0,0.0,{v},0.0,0.0,0.0")
    p = tmp_path / "cells.csv"
    p.write_text("\n".join(lines) + "\n")
    return p


def test_non_finite_cells_are_counted_apart_from_absent_ones(tmp_path):
    """inf, -inf and a value whose SI conversion overflows are counted as inf cells, nan as nan cells; an empty
    cell is an absent sample and counted as neither; none of them is a sample."""
    from platoon_smo.codegen.drive_log import read_log

    p = _cells_log(tmp_path, ["inf", "-inf", "nan", "", "NaN", "1e308", "-Infinity"])
    cmap = column_map({"v": {"unit": "km/h"}, "gap": {"unit": "km"}})
    s = sensor_streams(read_log(p), cmap, str(p))
    r = s["v"].report
    assert (r["inf_cells"], r["nan_cells"], r["samples"]) == (3, 2, 94), r  # 1e308 km/h is finite in SI
    assert r["first_nonfinite_s"] == pytest.approx(0.10)
    assert (s["gap"].report["inf_cells"], s["gap"].report["nan_cells"], s["gap"].report["first_nonfinite_s"]) \
        == (0, 0, None)
    big = _cells_log(tmp_path, ["1e306"])  # 1e306 km is 1e309 m: overflows to inf in SI
    s = sensor_streams(read_log(big), column_map({"gap": {"unit": "km", "column": "v"}}, needed=["gap"]), str(big))
    assert (s["gap"].report["inf_cells"], s["gap"].report["samples"]) == (1, 99)


def test_non_finite_cells_of_a_parquet_log_are_counted_and_nulls_are_absent(tmp_path):
    pa = pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    from platoon_smo.codegen.drive_log import read_log

    n = 50
    v = [20.0] * n
    v[3], v[4], v[5], v[6] = float("inf"), float("nan"), None, float("-inf")
    cols = {"t": [k / 100 for k in range(n)], "v": v}
    pq.write_table(pa.table(cols), tmp_path / "log.parquet")
    s = sensor_streams(read_log(tmp_path / "log.parquet"), column_map(needed=["v"]), "log.parquet")
    r = s["v"].report
    assert (r["inf_cells"], r["nan_cells"], r["samples"]) == (2, 1, n - 4), r


def test_detect_reports_non_finite_cells_in_json_and_warns_on_stderr(tmp_path, capsys, bundle):
    """The example log with inf in 3 radar cells and nan in 2: detect.json counts them per input and one warning
    line names the input, its column and the counts; the other inputs report zero."""
    with LOG.open(newline="") as f:
        rows = list(csv.reader(f))
    g = rows[0].index("radar_range_cm")
    filled = [i for i, r in enumerate(rows) if i > 0 and r[g]]
    for i, cell in zip(filled[100:105], ["inf", "-inf", "inf", "nan", "nan"]):
        rows[i][g] = cell
    log = tmp_path / "inf.csv"
    with log.open("w", newline="") as f:
        csv.writer(f).writerows(rows)
    capsys.readouterr()
    doc = _detect(tmp_path / "out", log, bundle, "--map", str(MAP))
    err = capsys.readouterr().err
    inputs = doc["resampling"]["inputs"]
    assert (inputs["gap"]["inf_cells"], inputs["gap"]["nan_cells"]) == (3, 2), inputs["gap"]
    assert all(r["inf_cells"] == 0 and r["nan_cells"] == 0 for n, r in inputs.items() if n != "gap")
    warn = [ln for ln in err.splitlines() if "non-finite" in ln]
    assert len(warn) == 1 and "gap ('radar_range_cm')" in warn[0] and "inf or -inf: 3" in warn[0] \
        and "nan: 2" in warn[0], err
    assert "stale_fraction" in inputs["gap"] and "dropouts" in inputs["gap"]  # the existing keys stay


def test_the_observer_does_not_start_on_a_sample_whose_u_is_implausible(tmp_path, bundle):
    """As smo_replay: the start needs u_prev and u usable too (smo_init_from_measurement reads y~ alone, so a start
    on such a sample would be bridged at once); a V2V u_prev beyond the bundle's u_hi for the first 1.2 s moves
    the start past it."""
    hi = json.loads((bundle / "design.json").read_text())["default_config"]["u_hi"][0]
    with LOG.open(newline="") as f:
        rows = list(csv.reader(f))
    tv, u = rows[0].index("t_v2v_ms"), rows[0].index("v2v_accel_cmd")
    for r in rows[1:]:
        if r[u] and float(r[tv]) < 1200.0:
            r[u] = repr(2 * hi + 1)
    bad = tmp_path / "bad_u.csv"
    with bad.open("w", newline="") as f:
        csv.writer(f).writerows(rows)
    doc = _detect(tmp_path / "out", bad, bundle, "--map", str(MAP))
    assert 1.2 <= doc["trust_points"][0]["t_s"] < 1.3, doc["trust_points"][0]


def test_a_timeout_longer_than_the_v2v_burst_bridges_it_without_a_trust_point(tmp_path, bundle):
    """--timeout u_prev=1.0: the 0.6 s V2V burst of the example stays within u_prev's timeout, so the held value
    is fresh throughout and the only trust point is the start (with the default 0.3 s the burst ends in one)."""
    doc = _detect(tmp_path / "o", LOG, bundle, "--map", str(MAP), "--timeout", "u_prev=1.0")
    assert [p["why"].split()[0] for p in doc["trust_points"]] == ["start"], doc["trust_points"]
    m = column_map({"u_prev": {"timeout": 1.0}, "v": {"timeout": 0.05}})
    assert m.channels["u_prev"].timeout == 1.0 and m.channels["v"].timeout == pytest.approx(0.05)
    for bad in (0, -1.0, float("nan"), True, "0.05"):
        with pytest.raises(ParameterError, match="timeout of u_prev"):
            column_map({"u_prev": {"timeout": bad}})
