"""The campaign spec: validation (every bad key or value names itself, CLI exit 2, nothing written),
the run plan, and the seeds (platoon_smo.campaign.spec)."""

from pathlib import Path

import numpy as np
import pytest

from platoon_smo.campaign.spec import chunk_ranges, derive_seeds, load_spec, parse_spec, plan
from platoon_smo.cli import main
from platoon_smo.common.errors import ParameterError

GOOD = """
[campaign]
seed = 3
doe = "sampled"
samples = 4
t_end = 8.0

[sweep]
r_tau = {range = [1.0, 1.2]}
noise = {range = [0.0, 1.0]}
vehicles = [2, 3]

[[attack]]
class = "healthy"

[[attack]]
class = "step"
channel = "gap"
magnitude = [1.0, 2.0]
onset = 6.0
"""


def _spec(text, tmp_path, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_good_spec_plans_reference_runs_then_samples(tmp_path):
    s = load_spec(_spec(GOOD, tmp_path))
    t = plan(s)
    # reference: healthy 1 + step 2 magnitudes; samples: 4 + 2 x 4
    assert t["run"].size == 3 + 4 + 8 == s.normalized["campaign"]["runs"]
    ref = t["role"] == "reference"
    assert ref.tolist() == [True] * 3 + [False] * 12
    assert np.all(t["seed"][ref] == s.params.seed)  # the paper's single runs keep the params file's seed
    assert np.all(t["r_tau"][ref] == s.params.r_tau) and np.all(t["noise"][ref] == 1.0)
    smp = ~ref
    lo, hi = s.params.r_tau_bounds
    assert np.all((t["r_tau"][smp] >= lo) & (t["r_tau"][smp] <= hi))
    assert np.all((t["noise"][smp] >= 0) & (t["noise"][smp] <= 1))
    assert set(t["vehicles"][smp].tolist()) <= {2, 3}
    assert np.array_equal(t["seed"][smp], derive_seeds(3, t["run"][smp]))
    assert len(set(t["seed"][smp].tolist())) == smp.sum()
    # the same spec plans the same table; the hash ignores comments and layout
    t2 = plan(load_spec(_spec("# a comment\n" + GOOD.replace("seed = 3", "seed=3"), tmp_path, "b.toml")))
    for k in t:
        assert np.array_equal(t[k], t2[k], equal_nan=t[k].dtype.kind == "f"), k
    assert load_spec(tmp_path / "b.toml").hash == s.hash
    assert load_spec(_spec(GOOD.replace("seed = 3", "seed = 4"), tmp_path, "c.toml")).hash != s.hash


def test_grid_is_the_cartesian_product_times_seeds(tmp_path):
    text = GOOD.replace('doe = "sampled"\nsamples = 4', 'doe = "grid"\nseeds = 2').replace(
        "r_tau = {range = [1.0, 1.2]}", "r_tau = {range = [1.0, 1.2], levels = 3}").replace(
        "noise = {range = [0.0, 1.0]}", "noise = [0.5, 1.0]")
    s = load_spec(_spec(text, tmp_path))
    t = plan(s)
    per_point = 3 * 2 * 2 * 2  # r_tau levels x noise x vehicles x seeds
    assert t["run"].size == 3 + per_point * (1 + 2)
    h = (t["role"] == "sample") & (t["class"] == "healthy")
    assert sorted(set(t["r_tau"][h].tolist())) == [1.0, 1.1, 1.2]


def test_seeds_depend_on_campaign_seed_and_index_only():
    a = derive_seeds(5, np.arange(1000))
    assert np.array_equal(a[100:200], derive_seeds(5, np.arange(100, 200)))
    assert np.all(a >= 0) and len(set(a.tolist())) == 1000
    assert not np.array_equal(a, derive_seeds(6, np.arange(1000)))


def test_chunk_ranges_cover_every_run_once():
    r = chunk_ranges(10, 4)
    assert r == [(0, 4), (4, 8), (8, 10)]
    assert chunk_ranges(0, 4) == []


BAD = [
    ("unknown top-level key", GOOD + "\n[extra]\nx = 1\n", "unknown key 'extra'"),
    ("missing seed", GOOD.replace("seed = 3\n", ""), "[campaign].seed"),
    ("negative seed", GOOD.replace("seed = 3", "seed = -1"), "[campaign].seed"),
    ("unknown doe", GOOD.replace('doe = "sampled"', 'doe = "lhs"'), "[campaign].doe"),
    ("unknown campaign key", GOOD.replace("t_end = 8.0", "t_end = 8.0\nhorizon = 3"), "[campaign].horizon"),
    ("r_tau outside its bounds", GOOD.replace("[1.0, 1.2]}", "[0.9, 1.2]}"), "r_tau_bounds"),
    ("noise above its bound", GOOD.replace("noise = {range = [0.0, 1.0]}", "noise = 1.5"), "[sweep].noise"),
    ("levels in a sampled design", GOOD.replace("[1.0, 1.2]}", "[1.0, 1.2], levels = 3}"), "levels"),
    ("range in a grid without levels", GOOD.replace('doe = "sampled"\nsamples = 4', 'doe = "grid"\nseeds = 2'),
     "levels"),
    ("tau as a range", GOOD.replace("vehicles = [2, 3]", "vehicles = [2, 3]\ntau = {range = [0.05, 0.2]}"),
     "[sweep].tau"),
    ("negative tau", GOOD.replace("vehicles = [2, 3]", "vehicles = [2, 3]\ntau = -0.1"), "[sweep].tau"),
    ("one vehicle", GOOD.replace("vehicles = [2, 3]", "vehicles = [1, 2]"), "[sweep].vehicles[0]"),
    ("unknown axis", GOOD.replace("vehicles = [2, 3]", "vehicles = [2, 3]\nwind = 3"), "[sweep].wind"),
    ("zero step", GOOD.replace("magnitude = [1.0, 2.0]", "magnitude = [0.0, 2.0]"), "attack[1].magnitude[0]"),
    ("onset after the horizon", GOOD.replace("onset = 6.0", "onset = 8.0"), "attack[1].onset"),
    ("unknown class", GOOD.replace('class = "step"', 'class = "replay"'), "attack[1].class"),
    ("unknown channel", GOOD.replace('channel = "gap"', 'channel = "yaw"'), "attack[1].channel"),
    ("magnitude on healthy", GOOD.replace('class = "healthy"', 'class = "healthy"\nmagnitude = 1.0'),
     "attack[0].magnitude"),
    ("no attack", GOOD.split("[[attack]]")[0], "[[attack]]"),
    ("duplicate names", GOOD + '\n[[attack]]\nclass = "healthy"\n', "two attacks are named 'healthy'"),
    ("negative Sec. VI scale", GOOD + '\n[[attack]]\nclass = "quantifiable"\nmagnitude = -1.0\n',
     "attack[2].magnitude"),
    ("knowledge on a step", GOOD.replace('channel = "gap"', 'channel = "gap"\nknowledge = "exact"'),
     "attack[1].knowledge"),
    ("deploy option whose module is missing", GOOD.replace("vehicles = [2, 3]", 'vehicles = [2, 3]\ndeploy = '
                                                           '["paper", "tuned"]'), "deployed_design"),
    ("fault whose module is missing", GOOD.replace("vehicles = [2, 3]", 'vehicles = [2, 3]\nfault = ["nan_0.5s"]'),
     "run_with_fault"),
    ("bad design", GOOD.replace("vehicles = [2, 3]", 'vehicles = [2, 3]\ndesign = ["2234:3"]'), "permutation"),
    ("leader beyond ass:bound", GOOD.replace("vehicles = [2, 3]", "vehicles = [2, 3]\nleader = 500.0"),
     "eta_tilde_bar"),
    ("t_end too long", GOOD.replace("t_end = 8.0", "t_end = 5000.0"), "[campaign].t_end"),
    ("samples in a grid", GOOD.replace('doe = "sampled"', 'doe = "grid"'), "[campaign].samples"),
    ("not TOML", "[campaign\nseed = 1", "not valid TOML"),
]


@pytest.mark.parametrize("label,text,needle", BAD, ids=[b[0] for b in BAD])
def test_bad_spec_names_the_key_exits_2_and_writes_nothing(label, text, needle, tmp_path, capsys):
    p = _spec(text, tmp_path)
    with pytest.raises(ParameterError) as exc:
        load_spec(p)
    assert needle in str(exc.value), str(exc.value)
    out = tmp_path / "out"
    assert main(["campaign", str(p), "--out", str(out)]) == 2
    assert needle in capsys.readouterr().err
    assert not out.exists()


def test_a_design_without_observer_is_refused_before_anything_is_written(tmp_path, capsys):
    """thm:obsdesign: y1 must hold the relative speed (selection T); 1234:3 has y1 = [gap]."""
    p = _spec(GOOD.replace("vehicles = [2, 3]", 'vehicles = [2, 3]\ndesign = ["1234:3"]'), tmp_path)
    out = tmp_path / "out"
    assert main(["campaign", str(p), "--out", str(out)]) == 2
    assert "1234:3" in capsys.readouterr().err and not out.exists()


def test_params_given_twice_is_refused(tmp_path):
    text = GOOD.replace("t_end = 8.0", 't_end = 8.0\nparams = "p.toml"')
    with pytest.raises(ParameterError, match="not both"):
        parse_spec(__import__("tomllib").loads(text), "s.toml", tmp_path, params_path=Path("x.toml"))


def test_workers_and_scheduler_together_are_refused(tmp_path, capsys):
    p = _spec(GOOD, tmp_path)
    out = tmp_path / "out"
    assert main(["campaign", str(p), "--out", str(out), "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert "--workers" in capsys.readouterr().err and not out.exists()


class _Stream:
    def __init__(self, tty):
        self.tty, self.text = tty, ""

    def isatty(self):
        return self.tty

    def write(self, s):
        self.text += s

    def flush(self):
        pass


def test_progress_bar_has_an_eta_on_a_terminal_and_is_quiet_on_a_pipe():
    from platoon_smo.common.progress import Progress

    for tty in (True, False):
        st = _Stream(tty)
        with Progress(10, "campaign", stream=st, eta=True) as bar:
            bar.update(4)
            bar.update(6)
        assert ("ETA" in st.text and "10/10" in st.text) if tty else st.text == ""


@pytest.mark.parametrize("left, said", [
    ({}, "nothing was written"),
    ({"manifest.json": "{}"}, "no chunk was finished; re-run the same command"),
    ({"manifest.json": "{}", "parts/part-000000.parquet": "x"}, "the chunks already in"),
    ({"manifest.json": "{}", "runs.parquet": "x"}, "every run is in"),  # merged: parts/ is gone
])
def test_ctrl_c_exits_130_and_says_what_is_kept(tmp_path, monkeypatch, capsys, left, said):
    from platoon_smo.campaign import engine

    out = tmp_path / "out"

    def interrupted(*a, **k):
        for name, text in left.items():
            (out / name).parent.mkdir(parents=True, exist_ok=True)
            (out / name).write_text(text)
        raise KeyboardInterrupt

    monkeypatch.setattr(engine, "run_campaign", interrupted)
    assert main(["campaign", str(_spec(GOOD, tmp_path)), "--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert said in err and ("parts" in err) == ("parts/part-000000.parquet" in left), err
