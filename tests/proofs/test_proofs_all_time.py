"""The claim thm:threshold-all-time: verdict from its facts, root cause, T-free proofs, erratum."""

from __future__ import annotations

import pytest

from platoon_smo.proofs.claims import MODULES
from platoon_smo.proofs.claims import thm_threshold_all_time as all_time


@pytest.fixture(scope="module")
def checked(ctx):
    return all_time.check(ctx)


def test_registered_after_thm_threshold():
    assert MODULES.index("thm_threshold_all_time") == MODULES.index("thm_threshold") + 1


def test_verdict_and_root_cause(checked):
    c, errata = checked
    assert c["id"] == "thm:threshold-all-time" and c["number"] == "Theorem 1 with Lemma 1, for all time"
    assert c["verdict"] == "coordinate-dependent"
    rc = c["evidence"]["root_cause"]
    assert rc["A11_eigenvalues_at_params"]["0"] == 3 and rc["issue_claim_confirmed"] is True
    assert rc["trust_dependent_modes"] == ["-p + p_prev", "a/10 + v"]
    assert rc["driven_by_healthy_noise"] == ["-p + p_prev"]
    ev = c["evidence"]
    assert ev["paper_T"]["status"]["z_gap"] == "finite horizon only"
    assert ev["paper_T"]["status"]["z_v"] == "all time from a trusted start"
    assert set(ev["option_b"]["status"].values()) == {"all time"}
    assert ev["option_b"]["attacks"]["rank_G"] == 2 == ev["rank_G_without_trust_at_most"]
    assert ev["issue_rank_3_refuted"]["issue_T_L_reproduced"]["rank_G_final_value"] == 2
    assert ev["issue_rank_3_refuted"]["issue_T_L_reproduced"]["rank_printed_pinv_form"] == 3
    assert [e["id"] for e in errata] == ["ass:polesE/observable"]


def test_ramp_conflict_on_the_paper_T_only(checked):
    ev = checked[0]["evidence"]
    (p,) = ev["ramp_conflict_paper_T"]
    assert p["ramp_reaches_EOI"] is True and p["initial_change_decays_in_EOI"] is True
    assert "even from a trusted start" in p["consequence"]
    (b,) = ev["ramp_conflict_option_b"]
    assert b["ramp_reaches_EOI"] is False and b["consequence"] is None


@pytest.mark.parametrize("paper_status, want", [("all time", "holds"), (None, "coordinate-dependent")])
def test_verdict_follows_the_paper_statuses(ctx, monkeypatch, paper_status, want):
    """Only the statuses decide: all channels all time on the paper's T would make it 'holds'."""
    if paper_status is not None:
        monkeypatch.setattr(all_time, "channel_status", lambda ih, tc: {c: paper_status for c in ih.channels})
    c, _ = all_time.check(ctx)
    assert c["verdict"] == want


def test_verdict_fails_when_option_b_also_fails(ctx):
    sd = all_time.stabilised(ctx)  # cached on ctx: a frozen dataclass, its status swapped for the test
    original = sd.status
    object.__setattr__(sd, "status", {**original, "z_gap": "vacuous"})
    try:
        c, _ = all_time.check(ctx)
    finally:
        object.__setattr__(sd, "status", original)
    assert c["verdict"] == "fails"
