"""The campaign's profile axes (leader_profile, noise_shape, noise_channel, noise_shape_fraction): defaults plan,
hash and run as before; bad values refused in one line; a shaped, braking run runs."""

import math

import numpy as np
import pytest

from platoon_smo.campaign.spec import PROFILE_AXES, PROFILE_DEFAULTS, load_spec, parse_spec, plan
from platoon_smo.common.errors import ParameterError


def _raw(**sweep):
    return {"campaign": {"seed": 1, "doe": "sampled", "samples": 3, "t_end": 20.0},
            "sweep": sweep, "attack": [{"class": "healthy"}]}


def test_defaults_keep_the_committed_campaign_hash_and_plan():
    spec = load_spec("reports/campaign/spec.toml")
    assert spec.hash == "d877974c71747e99"  # reports/campaign/manifest.json's
    t = plan(spec)
    assert not set(PROFILE_DEFAULTS) & set(t)  # the run table keeps its columns (runs.parquet stays readable)
    assert all(k not in c["sweep"] for c in spec.normalized["attacks"] for k in PROFILE_AXES)


def test_profile_axes_plan_and_hash():
    s = parse_spec(_raw(leader_profile=["city", "hard_brake"], noise_shape="sine",
                        noise_shape_fraction={"range": [0.2, 0.9]}))
    t = plan(s)
    assert set(t["leader_profile"][1:].tolist()) == {"city", "hard_brake"}
    assert np.all((t["noise_shape_fraction"][1:] >= 0.2) & (t["noise_shape_fraction"][1:] <= 0.9))
    assert t["leader_profile"][0] == "sine"  # the reference run is the paper's
    assert s.hash != parse_spec(_raw()).hash


@pytest.mark.parametrize("sweep,match", [
    ({"noise_shape": "pink"}, r"\[sweep\]\.noise_shape\[0\] must be one of"),
    ({"noise_channel": "speed"}, r"noise_channel\[0\] must be one of"),
    ({"noise_shape_fraction": 1.5}, r"noise_shape_fraction\[0\] .* \[0, 1\]; got 1.5"),
    ({"leader_profile": "autobahn"}, r"leader_profile\[0\] must be one of"),
    ({"leader_profile": "city", "leader": 0.5}, r"leader_profile = 'city': the leader amplitude 0.5"),
    ({"leader_profile": "hard_brake"}, None),
])
def test_bad_profile_values_refused_in_one_line(sweep, match):
    if match is None:  # a hard brake needs 15 s: fine at 20 s, refused at 12 s
        parse_spec(_raw(**sweep))
        raw = _raw(**sweep)
        raw["campaign"]["t_end"] = 12.0
        match = r"hard brake needs a drive of at least 15 s"
    else:
        raw = _raw(**sweep)
    with pytest.raises(ParameterError, match=match) as e:
        parse_spec(raw)
    assert "\n" not in str(e.value)


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    from platoon_smo.campaign.spec import params_fields
    from platoon_smo.campaign.worker import WorkerSpec
    from platoon_smo.designer.params import load_params

    P = load_params()
    return P, WorkerSpec(params_fields(P), P.dt, P.method, 16.0, 1, str(tmp_path_factory.mktemp("prof_build")))


def _row(P, **kw):
    return {"design": "2134:3", "tau": P.tau, "noise": 1.0, "vehicles": 2, "fault": "none", "class": "healthy",
            "channel": "", "magnitude": math.nan, "onset": math.nan, "knowledge": "", "leader": 0.5, "r_tau": 1.1,
            "start": "true", "seed": 4, "deploy": "paper", **kw}


def test_default_profile_axes_run_bit_for_bit_as_before(ws):
    from platoon_smo.campaign.worker import run_one

    P, w = ws
    old = run_one(w, _row(P))[0]  # a row of the old run table: no profile columns
    new = run_one(w, _row(P, **PROFILE_DEFAULTS))[0]
    assert old.keys() == new.keys()
    for k in old:
        assert old[k] == new[k] or (isinstance(old[k], float) and math.isnan(old[k]) and math.isnan(new[k])), k


def test_a_braking_shaped_run_stays_silent(ws):
    from platoon_smo.campaign.worker import run_one

    P, w = ws
    o = run_one(w, _row(P, leader=0.0, leader_profile="hard_brake", noise_shape="sine", noise_channel="gap"))[0]
    assert o["error"] == "" and not o["alarm"] and not o["crash"] and o["min_margin"] > 0


@pytest.mark.slow
def test_a_twenty_minute_city_drive_runs(ws):
    """'For all time': 1200 s of the WLTC city phases (stops included, repeated after 1022 s) with mixed noise
    at Table 1's dt (12 M samples: ~25 s and ~4.1 GB peak on the reference machine, the full-rate records)."""
    from platoon_smo.campaign.worker import WorkerSpec, run_one

    P, w = ws
    long = WorkerSpec(w.params, w.dt, w.method, 1200.0, 1, w.build_dir)
    o = run_one(long, _row(P, seed=5, leader=0.0, leader_profile="city", noise_shape="mixed"))[0]
    assert o["error"] == "" and not o["alarm"] and not o["crash"] and o["min_gap"] > 0.5
