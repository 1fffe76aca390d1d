"""The information limit (proofs/limit.py): LP against the closed forms, zero false alarms of the ideal detector,
monotonicity, and a wrong claim caught by a replayed healthy witness."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from platoon_smo.common.errors import ParameterError
from platoon_smo.designer.params import load_params
from platoon_smo.proofs import limit as L

P = load_params()
#: a short grid: 20 Hz, 1 s of healthy data before the onset, 3 s after
G = L.Grid(h=0.05, t_pre=1.0, t_max=3.0)
ROOT = Path(__file__).resolve().parents[2]


def test_gap_step_lp_agrees_with_the_closed_form_just_below_and_above_four_zeta_bar():
    thr = 4 * P.zeta_bar[0]  # gap: an offset is another initial state, so 4 zeta_bar (not 2)
    assert L.closed_form_measurement(P, "gap", 0.95 * thr)["detectable"] is False
    assert L.closed_form_measurement(P, "gap", 1.05 * thr)["detectable"] is True
    # at 100 Hz: between two samples a healthy gap can move by about 2 zeta_bar[rel_speed] h = 0.006 m, so the
    # sampled threshold sits that much above the continuous-time one (at 20 Hz 1.05 x would not clear it)
    g = L.Grid(h=0.01, t_pre=0.5, t_max=0.5)
    below = L.limit(P, "gap", 0.95 * thr, "paper", grid=g)
    above = L.limit(P, "gap", 1.05 * thr, "paper", grid=g)
    assert below.detectable is False and below.guaranteed_delay is None
    assert above.detectable is True and above.guaranteed_delay == 0.0  # at the first attacked sample
    assert set(below.solver) | set(above.solver) <= {"Solved"}


def test_acceleration_step_lp_agrees_with_the_closed_form_around_two_zeta_bar():
    thr = 2 * P.zeta_bar[3]  # car i's acceleration cannot hold an offset: 2 zeta_bar
    assert "a" not in L.offset_channels(P) and set(L.offset_channels(P)) == {"gap", "v"}
    for unc in L.UNCERTAINTY:
        assert L.limit(P, "a", 0.95 * thr, unc, grid=G).detectable is False
        assert L.limit(P, "a", 1.05 * thr, unc, grid=G).detectable is True


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_healthy_noise_free_trajectory_is_always_explained(seed):
    rng = np.random.default_rng(seed)
    x0 = rng.normal(size=6) * np.array([50, 10, 2, 50, 10, 2])
    u = rng.uniform(-2, 2, size=60).repeat(1)
    for unc in L.UNCERTAINTY:
        r = 1.0 if unc == "paper" else float(rng.uniform(*P.r_tau_bounds))
        dm = L.discrete_model(P, 0.05, r)
        X = L._simulate(dm, x0, u)
        ex = L.Explanation(dm, eta_bound=P.eta_tilde_bar if unc == "paper" else 0.0, eta_box=unc == "paper")
        rho, status = L.explain_margin(X, np.zeros((len(X), 4)), u, np.array(P.zeta_bar), ex)
        assert status == "Solved" and rho < 1e-6  # the ideal detector never alarms on it


def test_structured_healthy_window_is_explained_by_the_branch_and_bound():
    win = L._window(P, G, L.Drive("sine", 1.0, 10.0), "gap", 0.0, 1.17)  # a manoeuvring leader, r off-centre
    v, detail = L._decide(P, win, G.n_post, None, 2 * np.array(P.zeta_bar), "structured", 0.0, {})
    assert v is False and "witness_r_tau" in detail


def test_guaranteed_delay_is_monotone_in_the_step_size():
    g = L.Grid(h=0.05, t_pre=1.0, t_max=6.0)
    delays = [L.limit(P, "u_prev", s, "structured", grid=g).guaranteed_delay for s in (0.5, 1.0, 2.0)]
    assert all(d is not None for d in delays) and delays[0] >= delays[1] >= delays[2] > 0


def test_u_prev_step_under_the_paper_model_is_an_eta_step_and_the_structured_model_sees_it():
    size = 2 * P.eta_tilde_bar  # F = -E: at 2 eta_bar still explained
    assert L.exact_verdict(P, "u_prev", size, "paper")["detectable"] is False
    w = L.healthy_witness(P, "u_prev", size, "paper", grid=G)
    assert w["max_ratio"] <= 1 + 1e-6 and w["max_eta"] <= w["eta_bound"] + 1e-9
    assert L.limit(P, "u_prev", 1.0, "structured", grid=L.Grid(h=0.05, t_pre=1.0, t_max=4.0)).detectable is True


def test_a_wrong_claim_is_caught_gap_above_twice_its_noise_bound_is_not_detectable():
    # the common statement "a measurement step above 2 zeta_bar is detectable" is false for the gap: a healthy
    # world (another initial gap, noise jumping within its bound) produces the same data; the LP finds it and a
    # re-simulation of that world confirms it
    size = 3 * P.zeta_bar[0]
    assert size > 2 * P.zeta_bar[0]
    w = L.healthy_witness(P, "gap", size, "paper", grid=G)
    assert w["status"] == "Solved" and w["max_ratio"] <= 1 + 1e-6
    assert L.limit(P, "gap", size, "paper", grid=G).detectable is False
    # and the witness check can fail: above 4 zeta_bar no healthy world fits
    w2 = L.healthy_witness(P, "gap", 5 * P.zeta_bar[0], "paper", grid=G)
    assert w2["rho"] > 1 and w2["max_ratio"] > 1


def test_typical_delay_is_reported_per_seed():
    r = L.limit(P, "a", 1.0, "paper", grid=G, seeds=(1, 2))
    assert r.typical_delay["detected"] == 2 and r.typical_delay["median"] is not None
    assert r.typical_delay["seeds"] == [1, 2]


def test_the_table_sizes_are_the_campaigns():
    spec = tomllib.loads((ROOT / "examples" / "campaign_paper.toml").read_text())
    steps = {a["channel"]: tuple(float(x) for x in a["magnitude"]) for a in spec["attack"] if a.get("class") == "step"}
    assert steps == {k: tuple(v) for k, v in L.CAMPAIGN_SIZES.items()}


@pytest.mark.parametrize("kw, text", [({"direction": "speed"}, "attack direction"),
                                      ({"uncertainty": "none"}, "uncertainty"),
                                      ({"noise_level": 2.0}, "noise_level")])
def test_bad_input_fails_loudly(kw, text):
    args = {"direction": "gap", "size": 1.0, "uncertainty": "paper", "grid": G} | kw
    with pytest.raises(ParameterError, match=text):
        L.limit(P, **args)


def test_grid_refuses_a_window_too_long():
    with pytest.raises(ParameterError, match="samples"):
        L.Grid(h=1e-4, t_pre=2.0, t_max=10.0)


def test_the_committed_table_is_what_the_lps_give_today():
    """proofs/data/limit_table1.json is the cache verify reads: its key is Table 1's, and rows recomputed now equal
    it (a change of the LPs without ``python -m platoon_smo.proofs.limit --write-cache`` fails here)."""
    import json
    from importlib import resources

    from platoon_smo.common.numbers import REPORT_SIG, round_floats

    sec = json.loads((resources.files("platoon_smo.proofs") / "data" / L.CACHE_NAME).read_text())
    assert sec["key"] == L._cache_key(P, L.QUICK_GRID, L.SEEDS)
    assert L.information_limit_section(P) == sec  # the cache, read
    rows = {(r["uncertainty"], r["attack"], r["size"]): r for r in sec["rows"]}
    assert len(rows) == 2 * sum(len(v) for v in L.CAMPAIGN_SIZES.values())
    for unc, d, s in [("paper", "u_prev", 2.0), ("paper", "gap", 1.0), ("structured", "u_prev", 1.0),
                      ("structured", "rel_speed", 1.0)]:
        row = L.limit(P, d, s, unc, grid=L.QUICK_GRID, seeds=L.SEEDS).row()
        row["target"] = L.TARGET_SIZES.get(d) == s
        assert json.loads(json.dumps(round_floats(row, REPORT_SIG))) == rows[(unc, d, s)]
    md = "\n".join(L.limit_markdown(sec))
    assert "## Information limit" in md and md.count("| attack | size | detectable? |") == 2
    assert "None" not in md
