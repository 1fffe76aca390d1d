"""Sec. VI end to end: the four scenarios at Table 1 (dt = 1e-4 s, 60 s), checked against the paper.

Each check is computed by platoon_smo.simulation.checks from the simulated signals (margins in the JSON);
a failure here is a finding about the paper (or a bug), never a tolerance to widen.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from platoon_smo.cli import main
from platoon_smo.simulation.run import CSV_COLUMNS, simulate
from platoon_smo.simulation.scenarios import SCENARIOS

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")

_EXPECTED_CHECKS = {
    "healthy": {"no_false_alarm", "no_false_alarm_over_seeds"},
    "quantifiable": {"undetected", "estimates_converge", "crash_low_speed"},
    "stealthy": {"undetected", "nu_fil_equals_reference", "estimates_miss_attack", "crash_high_speed"},
    "nonstealthy": {"undetected", "estimates_3_4_correct", "estimates_1_2_wrong", "little_effect"},
}


@pytest.fixture(scope="module")
def build(build_root):
    return build_root


@pytest.fixture(scope="module")
def full(tmp_path_factory, build):
    out = tmp_path_factory.mktemp("sim_all")
    return out, simulate(list(SCENARIOS), out=out, build_root=build)


#: checks that Table 1's attack sizes leave undecided (|Delta| within 2x the thm:attack_est bound)
_UNDECIDED = {"nonstealthy": {"estimates_3_4_correct"}}


@pytest.mark.slow
@pytest.mark.parametrize("name", SCENARIOS)
def test_scenario_checks_pass(full, name):
    _, outcomes = full
    checks = outcomes[name].summary["checks"]
    assert set(checks) == _EXPECTED_CHECKS[name]
    failed = {k: (c["margin"], c["what"]) for k, c in checks.items() if c["pass"] is False}
    assert not failed, failed
    # undecidable (pass = null): the thm:attack_est bound cannot separate these attacks from zero (Table 1)
    undecided = {k for k, c in checks.items() if c["pass"] is None}
    assert undecided == _UNDECIDED.get(name, set()), undecided
    assert outcomes[name].summary["all_pass"] is (None if undecided else True)


@pytest.mark.slow
def test_stealthy_data_equal_imitated_world(full):
    _, o = full
    sc, res = o["stealthy"].scenario, o["stealthy"].result
    ref = sc.reference
    # car i's data: the received input exactly, the measurements to the rounding of 100 m positions
    assert np.max(np.abs(res.u_recv - ref.u_recv)) <= 1e-12
    assert np.max(np.abs(res.y_meas - ref.y_meas)) <= 1e-9
    # the imitated world does not crash, the real one does
    assert ref.first_crash[0] < 0 and res.first_crash[0] > 0
    # construction against platoon_smo.proofs.stealthy's generator: Delta u differs by the half-sample offset of the
    # held input (|d/dt Delta u| dt / 2 <= 1 m/s^3 * 0.5e-4 s), Delta gap by the O(dt^2) midpoint error
    cmp_ = o["stealthy"].summary["attack"]["proofs_stealthy"]
    assert cmp_["max_abs_diff_delta_u"] <= 5e-5
    assert max(cmp_["max_abs_diff_delta_y"]) <= 1e-6


@pytest.mark.slow
def test_quantifiable_attack_signs_follow_attack_goal(full):
    _, o = full
    amp = np.array(o["quantifiable"].summary["attack"]["amplitude"])
    # eq. (attack_goal): Delta u, Delta gap > 0; Delta v, Delta a < 0; Delta y~(2) = 0 (ass:noH)
    assert amp[0] > 0 and amp[1] > 0 and amp[2] < 0 and amp[3] < 0
    assert not o["quantifiable"].scenario.inputs.delta_y[:, 1].any()


@pytest.mark.slow
def test_files_and_csv_columns(full):
    out, _ = full
    for name in SCENARIOS:
        head = (out / f"sim_{name}.csv").read_text().splitlines()[0].split(",")
        assert head[:len(CSV_COLUMNS)] == CSV_COLUMNS
        doc = json.loads((out / f"sim_{name}.json").read_text())
        assert doc["csv"]["columns"] == head and sorted(doc["csv"]["column_names"]) == sorted(head)
        assert {"first_alarm_time", "crash", "final_estimates", "checks"} <= set(doc)
    assert (out / "sim_stealthy_reference.csv").exists()
    total = sum(p.stat().st_size for p in out.iterdir())
    assert total < 3_000_000  # committed reports stay small (decimated CSV)


@pytest.mark.slow
def test_json_is_deterministic(tmp_path, build):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        simulate(["quantifiable"], out=d, build_root=build, t_end=16.0, healthy_seeds=1)
    for f in ("sim_quantifiable.json", "sim_quantifiable.csv"):
        assert (a / f).read_bytes() == (b / f).read_bytes()


@pytest.mark.slow
def test_string_of_vehicles_attack_on_one_link(tmp_path, build):
    o = simulate(["quantifiable"], out=tmp_path, build_root=build, t_end=16.0, vehicles=4, link=2,
                 healthy_seeds=1)
    links = o["quantifiable"].summary["links"]
    assert [d["link"] for d in links] == [1, 2, 3]
    assert all(d["first_alarm_time"] is None for d in links)
    res = o["quantifiable"].result
    assert res.states.shape[1] == 4


@pytest.mark.parametrize("argv, match", [
    (["--vehicles", "1"], "--vehicles must be an integer >= 2"),
    (["--vehicles", "3", "--link", "3"], "--link must be in 1..2"),
    (["--t-end", "12"], "t_end must exceed the attack onset"),
    (["--csv-every", "0.00015"], "csv_every must be a positive multiple of dt"),
    (["--vehicles", "2000"], "--vehicles must be <= 1024"),
    (["--t-end", "1e9"], "samples, more than the 2e+07"),
    (["--t-end", "nan"], "--t-end must be a finite number of seconds; got nan"),
])
def test_cli_rejects_bad_arguments(tmp_path, capsys, argv, match):
    assert main(["simulate", "--scenario", "healthy", "--out", str(tmp_path), *argv]) == 2
    assert match in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_cli_rejects_unknown_scenario(tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--scenario", "bogus", "--out", str(tmp_path)])
    assert exc.value.code == 2


@pytest.mark.slow
def test_cli_writes_files(tmp_path, build, capsys):
    rc = main(["simulate", "--scenario", "quantifiable", "--t-end", "16", "--healthy-seeds", "1",
               "--out", str(tmp_path), "--build-dir", str(build)])
    assert rc == 0
    assert "quantifiable: no alarm" in capsys.readouterr().out
    names = {p.name for p in tmp_path.iterdir()}
    # one scenario: its own figure names, never the three-column fig_eoi.png of `simulate --scenario all`
    assert names >= {"sim_quantifiable.csv", "sim_quantifiable.json", "fig_estimates_quantifiable.png",
                     "fig_eoi_quantifiable.png", "fig_platoon_quantifiable.png"}
    assert not names & {"fig_estimates.png", "fig_eoi.png", "fig_platoon.png"}
    assert not any(n.endswith("_links.csv") for n in names)  # two vehicles: the scenario CSV is the one link


@pytest.mark.slow
def test_vehicles_n_writes_every_link(tmp_path, build, capsys):
    rc = main(["simulate", "--scenario", "quantifiable", "--t-end", "16", "--healthy-seeds", "1", "--vehicles", "4",
               "--link", "2", "--out", str(tmp_path), "--build-dir", str(build)])
    assert rc == 0
    names = {p.name for p in tmp_path.iterdir()}
    assert {"sim_quantifiable_links.csv", "fig_links_quantifiable.png"} <= names
    lines = (tmp_path / "sim_quantifiable_links.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header == (["t", "gap_link1", "gap_link2", "gap_link3", "rel_speed_link1", "rel_speed_link2",
                       "rel_speed_link3"] + [f"v_car{c}" for c in range(4)] + [f"a_car{c}" for c in range(4)])
    rows = np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])
    doc = json.loads((tmp_path / "sim_quantifiable.json").read_text())
    assert doc["links_csv"]["columns"] == header and len(doc["links"]) == 3
    # the attacked link of the links CSV is the link of the scenario CSV (same run, same rows)
    sim = np.loadtxt(tmp_path / "sim_quantifiable.csv", delimiter=",", skiprows=1)
    assert rows.shape[0] == sim.shape[0] and np.allclose(rows[:, 2], sim[:, 1], rtol=1e-5, atol=1e-5)
    # rel_speed_j = v_(j-1) - v_j, and the unattacked links' gaps stay positive
    assert np.allclose(rows[:, 5], rows[:, 8] - rows[:, 9], atol=1e-4)
    assert rows[:, 1].min() > 0 and rows[:, 3].min() > 0


@pytest.mark.slow
def test_printed_stealthy_form_is_not_stealthy(full):
    # erratum thm:undetectable/delta2_sign: with dDelta_(2)/dt = -Delta y1 (printed) the z_gap EOI leaves
    # the imitated world's by ~rho (it saturates), with +Delta y1 it stays within the O(dt) sampling
    # difference of the generator (2.3e-3 measured; tolerance 1e-2, far below rho = 11.5)
    _, o = full
    v = o["stealthy"].summary["generator_variants"]
    assert max(v["generator_true"]["max_abs_diff_nu_fil"]) < 1e-2
    assert v["printed"]["max_abs_diff_nu_fil"][1] > 10.0
    assert max(v["printed"]["max_abs_diff_y_meas"]) > 100.0
