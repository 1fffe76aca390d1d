"""Sensor rates and V2V loss as campaign axes: validation (exit 2, one line), the defaults leave a spec's hash and
run table as they were, and a tiny campaign sweeping v2v_loss writes the blind-time table."""

import json
import os

import numpy as np
import pyarrow.parquet as pq
import pytest

from platoon_smo.campaign.spec import INPUT_COLUMNS, RATE_AXES, load_spec, plan
from platoon_smo.cli import main

BASE = """
[campaign]
seed = 5
doe = "grid"
seeds = 1
t_end = 6.0

[sweep]
{sweep}

[[attack]]
class = "healthy"
"""


def _spec(tmp_path, sweep, name="s.toml"):
    p = tmp_path / name
    p.write_text(BASE.format(sweep=sweep))
    return p


def test_default_rates_keep_the_hash_and_the_run_table(tmp_path):
    a = load_spec(_spec(tmp_path, "noise = 1.0", "a.toml"))
    b = load_spec(_spec(tmp_path, 'noise = 1.0\nradar_hz = 0.0\nv2v_loss = 0.0\nv2v_lost = "hold"', "b.toml"))
    assert a.hash == b.hash and tuple(plan(a)) == INPUT_COLUMNS
    c = load_spec(_spec(tmp_path, "noise = 1.0\nradar_hz = 20.0", "c.toml"))
    assert c.hash != a.hash and tuple(plan(c)) == INPUT_COLUMNS + RATE_AXES


@pytest.mark.parametrize("sweep, needle", [
    ("radar_hz = 30.0", "[sweep].radar_hz = 30 Hz is not an integer number of samples"),
    ("can_hz = 20000.0", "faster than the loop's sample rate"),
    ("v2v_hz = [10.0, 0.5]", "[sweep].v2v_hz[1] must be 0 (every sample) or at least 1 Hz"),
    ("v2v_loss = 1.5", "[sweep].v2v_loss[0] is the probability"),
    ('v2v_lost = "drop"', "[sweep].v2v_lost[0] must be one of ['hold', 'nan']"),
    ('v2v_lost = "nan"\ndeploy = "legacy"', "deploy ['legacy'] runs the raw smo_step"),
    ("radar_hz = {range = [10.0, 20.0], levels = 2}",
     "only ['r_tau', 'noise', 'leader', 'noise_shape_fraction', 'v2v_loss'] take a range"),
])
def test_bad_rates_exit_2_with_one_line(tmp_path, capsys, sweep, needle):
    out = tmp_path / "out"
    assert main(["campaign", str(_spec(tmp_path, sweep)), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1 and not out.exists()


def test_a_campaign_sweeping_the_loss_tabulates_the_blind_time(tmp_path):
    sweep = ('radar_hz = 20.0\ncan_hz = 100.0\nv2v_hz = 10.0\nv2v_loss = [0.0, 0.3]\n'
             'v2v_lost = ["hold", "nan"]')
    out = tmp_path / "out"
    assert main(["campaign", str(_spec(tmp_path, sweep)), "--out", str(out), "--workers", "1",
                 "--build-dir", os.environ["PLATOON_SMO_BUILD"]]) == 0
    s = json.loads((out / "campaign.json").read_text())
    assert s["runs"]["errors"] == 0
    rows = {(r["v2v_loss"], r["v2v_lost"]): r for r in s["blind_time"]}
    assert set(rows) == {(0.0, "hold"), (0.0, "nan"), (0.3, "hold"), (0.3, "nan")}
    assert all(r["runs"] == 1 and 0.0 <= r["blind_fraction"] <= 1.0 for r in rows.values())
    assert rows[(0.0, "hold")]["lost_messages"] == 0 and rows[(0.3, "nan")]["lost_messages"] > 0
    t = pq.read_table(out / "runs.parquet")
    assert {"blind_fraction", "lost_messages", *RATE_AXES} <= set(t.column_names)
    md = (out / "campaign.md").read_text()
    assert "## Blind time against V2V loss" in md and "| 0.3 | nan | 1 |" in md
    lost = t.column("lost_messages").to_numpy()
    assert np.all(lost[t.column("v2v_loss").to_numpy() == 0.0] == 0)
