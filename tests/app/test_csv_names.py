"""One set of channel names in every CSV the toolkit writes: the columns are
``<quantity>_<signal>`` of platoon_smo.common.channels, never numbered, and the JSON maps the numbered names of
older files to them (``csv.renamed_from``).

Covered: ``simulate`` (healthy and one attack scenario, Table 1; the stealthy reference; ``--vehicles 3`` with its
links CSV; examples/no_accel.toml) and ``attack`` (the program CSV and the re-simulation).
CPU cost: two driver builds (~5 s each, cached in a temporary PLATOON_SMO_BUILD), a few 16 s runs, two LPs.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from platoon_smo.cli import main
from platoon_smo.common.channels import channel_names, csv_column, delta_names
from platoon_smo.common.errors import ParameterError

ROOT = Path(__file__).resolve().parents[2]
NO_ACCEL = ROOT / "examples" / "no_accel.toml"
pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")

#: a numbered column: a suffix index (nu_fil_1, attack_y1, gap_2, v_0)
NUMBERED = re.compile(r"_(y)?[0-9]+$")
#: the loop's four measurements (the attack columns are u and these, for every model)
LOOP = ("gap", "rel_speed", "v", "a")

#: Sec. V's chosen design of Table 1 (2134:3), spelled out: the reference the computed names must equal
TABLE1 = ["t", "gap", "rel_speed", "attack_u", "attack_gap", "attack_rel_speed", "attack_v", "attack_a",
          "nu_fil_rel_speed", "nu_fil_z_gap", "nu_fil_z_v", "nu_fil_z_a",
          "threshold_rel_speed", "threshold_z_gap", "threshold_z_v", "threshold_z_a", "alarm",
          "estimate_Delta_u", "estimate_Delta_gap", "estimate_Delta_v", "estimate_Delta_a",
          "threshold_lo_rel_speed", "threshold_lo_z_gap", "threshold_lo_z_v", "threshold_lo_z_a"]


#: examples/no_accel.toml's chosen design (213:2), spelled out as well
NO_ACCEL_SIM = ["t", "gap", "rel_speed", "attack_u", "attack_gap", "attack_rel_speed", "attack_v", "attack_a",
                "nu_fil_rel_speed", "nu_fil_z_gap", "nu_fil_z_v", "threshold_rel_speed", "threshold_z_gap",
                "threshold_z_v", "alarm", "estimate_Delta_u", "estimate_Delta_gap", "estimate_Delta_v",
                "threshold_lo_rel_speed", "threshold_lo_z_gap", "threshold_lo_z_v"]


def expected_sim(outputs, order, h) -> list[str]:
    """sim_<scenario>.csv's columns from the design (order, h) through platoon_smo.common.channels alone."""
    p = len(order)
    y1, y2 = list(order[:p - h]), list(order[p - h:])
    chan, delta = channel_names(outputs, y1, y2), delta_names(outputs, y2)
    return (["t", "gap", "rel_speed"] + [csv_column("attack", m) for m in ("u",) + LOOP]
            + [csv_column("nu_fil", c) for c in chan] + [csv_column("threshold", c) for c in chan] + ["alarm"]
            + [csv_column("estimate", d) for d in delta] + [csv_column("threshold_lo", c) for c in chan])


def expected_program(outputs, order, h) -> list[str]:
    """attack_<class>.csv's columns from the design."""
    p = len(order)
    chan = channel_names(outputs, list(order[:p - h]), list(order[p - h:]))
    return (["t"] + [csv_column("attack", m) for m in ("u",) + LOOP] + ["gap", "rel_speed"]
            + [csv_column(q, c) for q in ("nu_fil", "nu_eq", "threshold") for c in chan])


def _header(p: Path) -> list[str]:
    return p.read_text().split("\n", 1)[0].split(",")


def _assert_named(header: list[str], renamed: dict[str, str], what: str) -> None:
    """No numbered column; every old name maps to a column of this header, one to one."""
    numbered = [c for c in header if c != "t" and NUMBERED.search(c)]
    assert not numbered, f"{what}: numbered columns {numbered}"
    assert len(set(header)) == len(header), what
    assert set(renamed.values()) <= set(header), (what, set(renamed.values()) - set(header))
    assert len(set(renamed.values())) == len(renamed), what  # one old name for each renamed column
    assert all(NUMBERED.search(old) for old in renamed), what  # what it maps from is the numbered scheme
    assert not set(renamed) & set(header), what


@pytest.fixture(scope="module")
def build_env(build_root):
    root = build_root  # the session's cache of compiled loops
    mp = pytest.MonkeyPatch()
    mp.setenv("PLATOON_SMO_BUILD", str(root))
    yield root
    mp.undo()


@pytest.fixture(scope="module")
def table1(build_env, tmp_path_factory):
    out = tmp_path_factory.mktemp("t1")
    assert main(["simulate", "--scenario", "healthy", "--t-end", "16", "--healthy-seeds", "1",
                 "--out", str(out / "healthy")]) == 0
    assert main(["simulate", "--scenario", "stealthy", "--t-end", "16", "--healthy-seeds", "1", "--vehicles", "3",
                 "--out", str(out / "stealthy3")]) == 0
    return out


def test_table1_columns_computed_from_channels_are_the_spelled_out_list():
    assert expected_sim(LOOP, (2, 1, 3, 4), 3) == TABLE1
    from platoon_smo.simulation.run import CSV_COLUMNS

    assert CSV_COLUMNS + TABLE1[-4:] == TABLE1


@pytest.mark.parametrize("run, files", [("healthy", ["sim_healthy.csv"]),
                                        ("stealthy3", ["sim_stealthy.csv", "sim_stealthy_reference.csv"])])
def test_simulate_csv_headers_are_the_channel_names(table1, run, files):
    nm = files[0][len("sim_"):-len(".csv")]
    doc = json.loads((table1 / run / f"sim_{nm}.json").read_text())
    for f in files:
        head = _header(table1 / run / f)
        assert head == TABLE1, f
        _assert_named(head, doc["csv"]["renamed_from"], f)
    csv = doc["csv"]
    assert csv["columns"] == TABLE1 and sorted(csv["column_names"]) == sorted(TABLE1)  # JSON keys are sorted
    assert csv["column_names"]["nu_fil_z_gap"].endswith("[m/s]") and csv["column_names"]["attack_a"].endswith(
        "[m/s^2]") and csv["column_names"]["threshold_lo_z_a"].endswith("[m/s^3]")
    # the old numbered names, each to its new one
    ren = csv["renamed_from"]
    assert ren["attack_y1"] == "attack_gap" and ren["nu_fil_1"] == "nu_fil_rel_speed"
    assert ren["threshold_lo_4"] == "threshold_lo_z_a" and ren["estimate_1"] == "estimate_Delta_u"
    assert len(ren) == 4 + 3 * 4 + 4


def test_links_csv_of_three_vehicles_is_named_by_link_and_car(table1):
    doc = json.loads((table1 / "stealthy3" / "sim_stealthy.json").read_text())
    head = _header(table1 / "stealthy3" / "sim_stealthy_links.csv")
    assert head == ["t", "gap_link1", "gap_link2", "rel_speed_link1", "rel_speed_link2",
                    "v_car0", "v_car1", "v_car2", "a_car0", "a_car1", "a_car2"]
    assert doc["links_csv"]["columns"] == head
    ren = doc["links_csv"]["renamed_from"]
    _assert_named(head, ren, "links")
    assert ren == {"gap_1": "gap_link1", "gap_2": "gap_link2", "rel_speed_1": "rel_speed_link1",
                   "rel_speed_2": "rel_speed_link2", "v_0": "v_car0", "v_1": "v_car1", "v_2": "v_car2",
                   "a_0": "a_car0", "a_1": "a_car1", "a_2": "a_car2"}


def test_no_accel_has_its_own_channel_columns(build_env, tmp_path):
    out = tmp_path / "na"
    assert main(["simulate", "--scenario", "healthy", "--params", str(NO_ACCEL), "--t-end", "16",
                 "--healthy-seeds", "1", "--out", str(out)]) == 0
    doc = json.loads((out / "sim_healthy.json").read_text())
    assert doc["design"]["order"] == [2, 1, 3] and doc["design"]["h"] == 2
    head = _header(out / "sim_healthy.csv")
    assert head == expected_sim(("gap", "rel_speed", "v"), (2, 1, 3), 2) == doc["csv"]["columns"] == NO_ACCEL_SIM
    assert "nu_fil_z_v" in head and "nu_fil_z_a" not in head and "attack_a" in head  # the loop's a, not read
    _assert_named(head, doc["csv"]["renamed_from"], "no_accel")
    assert "nu_fil_4" not in doc["csv"]["renamed_from"] and doc["csv"]["renamed_from"]["estimate_3"] == "estimate_Delta_v"


@pytest.mark.parametrize("params, order, h, outputs", [(None, (2, 1, 3, 4), 3, LOOP),
                                                       (NO_ACCEL, (2, 1, 3), 2, ("gap", "rel_speed", "v"))])
def test_attack_csv_headers_are_the_channel_names(build_env, tmp_path, params, order, h, outputs):
    out = tmp_path / "a"
    argv = ["attack", "--class", "quantifiable", "--window", "2", "--start", "6", "--out", str(out)]
    assert main(argv + ([] if params is None else ["--params", str(params)])) == 0
    doc = json.loads((out / "attack_quantifiable.json").read_text())
    head = _header(out / "attack_quantifiable.csv")
    assert head == expected_program(outputs, order, h) == doc["csv"]["columns"]
    _assert_named(head, doc["csv"]["renamed_from"], "attack")
    assert doc["csv"]["renamed_from"]["nu_eq_2"] == "nu_eq_z_gap"
    assert set(doc["program"]["max_abs_attack"]) == {"attack_u", "attack_gap", "attack_rel_speed", "attack_v",
                                                     "attack_a"}
    resim = _header(out / "attack_quantifiable_resim.csv")  # simulate's writer, simulate's columns
    assert resim == expected_sim(outputs, order, h)
    assert doc["csv"]["resim"]["columns"] == resim
    _assert_named(resim, doc["csv"]["resim"]["renamed_from"], "resim")


@pytest.mark.parametrize("name", ["1", "y3", "", "4"])
def test_csv_column_refuses_a_number_for_a_name(name):
    with pytest.raises(ParameterError, match="not numbered"):
        csv_column("nu_fil", name)
