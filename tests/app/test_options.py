"""platoon-smo options: the option x property table is assembled from the reports, and says which is which."""

from __future__ import annotations

import json

import pytest

from platoon_smo.common.errors import ParameterError
from platoon_smo.options import RESIDUALS_DIR, STABILISED_DIR, markdown, tradeoff

CH = ["rel_speed", "z_gap", "z_v", "z_a"]


def _axes(q, tr):
    return {n: {"visible": True, "quantifiable": n in q, "trust_relative": n in tr}
            for n in ("u_prev", "gap", "v", "a")}


def _faults(latched_legacy, latched_policy, ttc, delay):
    case = lambda name, attack, pol, leg: {"case": name, "attack": attack, "policy": pol, "legacy": leg}  # noqa: E731
    fault = {"latched_runs": 0, "time_to_clear_max": ttc}
    return {"healthy": {"legacy": {"latched": latched_legacy, "recordings": 1000},
                        "policy": {"latched": latched_policy, "recordings": 1000}},
            "cases": [case("gap_0.5s", False, fault, {"latched_runs": 3, "time_to_clear_max": None}),
                      case("step_gap", "gap", {"detection_delay_max": delay, "estimated_within_20pct": False,
                                               "meets_target": True},
                           {"detection_delay_max": None, "estimated_within_20pct": False, "meets_target": False})]}


def _attacks(speed):
    return {"classes": [{"class": "quantifiable", "harm": {"kind": "crash_speed", "closing_speed_at_crash": speed,
                                                           "crash_time": 30.0}, "resimulation": {"undetected": True}}]}


@pytest.fixture
def reports(tmp_path):
    ev = {"paper_T": {"status": dict(zip(CH, ["all time", "finite horizon only", "all time from a trusted start",
                                              "all time"])),
                      "attacks": {"rank_G": 4, "axes": _axes({"u_prev", "gap", "v", "a"}, {"gap", "v"})}},
          "option_b": {"status": dict.fromkeys(CH, "all time"),
                       "attacks": {"rank_G": 2, "axes": _axes({"u_prev", "a"}, set())}}}
    (tmp_path / "claims.json").write_text(json.dumps({"claims": [{"id": "thm:threshold-all-time", "evidence": ev}]}))
    (tmp_path / STABILISED_DIR).mkdir()
    (tmp_path / "faults.json").write_text(json.dumps(_faults(5, 0, 0.7, 0.1)))
    (tmp_path / STABILISED_DIR / "faults.json").write_text(json.dumps(_faults(0, 0, 0.3, 0.4)))
    (tmp_path / "attack_summary.json").write_text(json.dumps(_attacks(4.66)))
    (tmp_path / STABILISED_DIR / "attack_summary.json").write_text(json.dumps(_attacks(5.89)))
    (tmp_path / RESIDUALS_DIR).mkdir()
    (tmp_path / RESIDUALS_DIR / "faults.json").write_text(json.dumps(_faults(0, 0, 0.7, 0.05)))
    (tmp_path / "residual_stealth.json").write_text(json.dumps(_stealth()))
    return tmp_path


def _stealth():
    per = {"eta_gain": 1.0, "threshold_const": 1.0, "holding_budget": 0.0, "response_per_unit_step_at_lag": 1.0}
    return {"applicable": True,
            "classes": {"quantifiable": {"alarmed": True, "first_alarm_time": 10.01, "attack_onset": 10.0}},
            "residual_bundle": {"names": ["u_prev", "gap"], "per_residual": {"u_prev": {**per, "rearm_s": 1.5},
                                                                             "gap": {**per, "rearm_s": 1.0}}}}


def test_each_column_reads_its_own_option(reports):
    t = tradeoff(reports)["options"]
    assert t["legacy"]["latched_healthy"] == 5 and t["a"]["latched_healthy"] == 0
    assert t["legacy"]["latched_fault_runs"] == 3 and t["a"]["latched_fault_runs"] == 0
    assert t["a"]["time_to_clear"] == {"gap_0.5s": 0.7} and t["b"]["time_to_clear"] == {"gap_0.5s": 0.3}
    assert t["a"]["detection_delay"] == {"step_gap": 0.1} and t["legacy"]["detection_delay"] == {"step_gap": None}
    assert t["a"]["estimated"] == ["u_prev", "a"] and t["a"]["estimated_only_from_a_trusted_start"] == ["gap", "v"]
    assert t["b"]["rank_G"] == 2 and t["b"]["not_estimated"] == ["gap", "v"]
    assert t["b"]["all_time_on_every_channel"] and not t["a"]["all_time_on_every_channel"]
    assert t["a"]["worst_undetected_harm"]["quantifiable"]["closing_speed_at_crash"] == 4.66
    assert t["b"]["worst_undetected_harm"]["quantifiable"]["closing_speed_at_crash"] == 5.89


def test_markdown_has_a_row_per_property_and_a_column_per_option(reports):
    md = markdown(tradeoff(reports))
    assert "| threshold on z_gap | finite horizon only | finite horizon only | all time | finite horizon only |" in md
    assert ("| latched false alarms, healthy drives (measurement start) | 5 of 1000 | 0 of 1000 | 0 of 1000 | "
            "0 of 1000 |") in md
    assert "| step_gap: detection delay [s] / estimated within 20 % | — / no | 0.1 / no | 0.4 / no | 0.05 / no |" in md


def test_option_c_reads_its_fault_matrix_and_the_residuals_replay_of_the_worst_cases(reports):
    """(c) shares (a)'s T and attack synthesis; its fault matrix is the residual bundle's, and a class whose worst
    case the residuals alarm is shown as alarmed, with (a)'s harm beside it."""
    doc = tradeoff(reports)
    c = doc["options"]["c"]
    assert c["detection_delay"] == {"step_gap": 0.05} and c["estimated"] == doc["options"]["a"]["estimated"]
    assert c["worst_undetected_harm"]["quantifiable"]["alarmed_by_residuals_at"] == 10.01
    assert c["residuals"] == ["u_prev", "gap"] and c["residual_rearm_s"] == {"u_prev": 1.5, "gap": 1.0}
    md = markdown(doc)
    assert ("| worst undetected quantifiable attack: closing speed at crash [m/s] | 4.66 | 4.66 | 5.89 | alarmed by "
            "the residuals 0.01 s after the onset (the SMO alone: 4.66) |") in md
    assert "| residual re-arm after a gap [s], longest | — | — | — | 1.5 |" in md
    assert "deploy_residuals" not in doc["options"]["a"].get("name", "")


def test_a_missing_report_names_the_file_and_the_command(reports):
    (reports / STABILISED_DIR / "faults.json").unlink()
    with pytest.raises(ParameterError, match=r"lacks 1 input of 'options': deploy_stabilised/faults.json \(run "
                                             r"'platoon-smo faults --deploy stabilised --t-end 30 --out "):
        tradeoff(reports)


def test_every_missing_report_is_named_in_one_message_with_its_command(tmp_path, capsys):
    from platoon_smo.cli import main

    (tmp_path / "claims.json").write_text("{}")
    assert main(["options", "--out", str(tmp_path)]) == 2
    err = [ln for ln in capsys.readouterr().err.strip().splitlines() if "error:" in ln]  # (a warning: unrecorded)
    assert len(err) == 1 and "lacks 6 inputs" in err[0] and "claims.json (run" not in err[0]
    for f, cmd in (("faults.json", "faults --out"), ("deploy_stabilised/faults.json", "faults --deploy stabilised"),
                   ("attack_summary.json", "attack --class all --out"),
                   ("deploy_stabilised/attack_summary.json", "attack --class all --deploy stabilised"),
                   ("deploy_residuals/faults.json", "faults --residuals on"), ("residual_stealth.json", "residuals")):
        assert f"{f} (run 'platoon-smo {cmd}" in err[0], f


def test_options_on_its_own_reads_the_final_folder_and_names_it(reports, capsys):
    """A run of its own stages only what it writes: it reads the reports in --out itself (not the empty staging
    directory) and names --out, not the staging directory, in its message."""
    from platoon_smo.cli import main

    assert main(["options", "--out", str(reports)]) == 0
    said = capsys.readouterr().out
    assert f"options: wrote {reports / 'options.json'} and options.md" in said and ".platoon-smo-run-" not in said
    assert json.loads((reports / "options.json").read_text()) == tradeoff(reports)


def _limit_row(attack, size, unc, detectable, delay, typical):
    return {"attack": attack, "size": size, "unit": "m/s^2", "uncertainty": unc, "detectable": detectable,
            "guaranteed_delay_s": delay, "typical_delay_s": {"median": typical}}


def test_the_information_limit_stands_beside_the_options(reports):
    claims = json.loads((reports / "claims.json").read_text())
    claims["information_limit"] = {"applicable": True, "rows": [
        _limit_row("u_prev", 1.0, "paper", False, None, None),
        _limit_row("u_prev", 1.0, "structured", True, 1.05, 0.3),
        _limit_row("a", 0.1, "structured", False, None, None)]}
    (reports / "claims.json").write_text(json.dumps(claims))
    doc = tradeoff(reports)
    assert doc["information_limit"] == [
        {"attack": "a", "size": 0.1, "unit": "m/s^2",
         "structured": {"detectable": False, "guaranteed_delay_s": None, "typical_delay_s": None}},
        {"attack": "u_prev", "size": 1.0, "unit": "m/s^2",
         "paper": {"detectable": False, "guaranteed_delay_s": None, "typical_delay_s": None},
         "structured": {"detectable": True, "guaranteed_delay_s": 1.05, "typical_delay_s": 0.3}}]
    md = markdown(doc)
    assert "| u_prev | 1 m/s^2 | no / yes | never / 1.05 | 0.3 |" in md
    assert "| a | 0.1 m/s^2 | — / no | — / never | not detected |" in md


def test_no_limit_section_without_a_computed_limit(reports):
    assert tradeoff(reports)["information_limit"] is None
    assert "information limit" not in markdown(tradeoff(reports))


def test_the_default_is_the_option_the_table_shows_best(reports):
    """No latched false alarm first, then the fewest false alarms over the realistic-input campaigns (an option not
    measured there ranks last), then the most attack cases meeting their target, ties to the earlier option; the
    rule's text carries the numbers it chose by."""
    doc = tradeoff(reports)
    assert doc["default"] == "a"  # (a), (b), (c) tie in the fixture: the earliest
    fc = json.loads((reports / RESIDUALS_DIR / "faults.json").read_text())
    fc["cases"].append({"case": "step_u_prev", "attack": "u_prev", "legacy": {},
                        "policy": {"detection_delay_max": 1.2, "estimated_within_20pct": True, "meets_target": True}})
    (reports / RESIDUALS_DIR / "faults.json").write_text(json.dumps(fc))
    doc = tradeoff(reports)
    assert doc["default"] == "c" and "(c) 0 latched false alarms, not measured on realistic inputs, 2 of 2" in \
        doc["default_rule"]
    for folder, k in (("campaign_realistic", 13), ("campaign_residuals", 210)):  # measured: (c) alarms more often
        (reports / folder).mkdir()
        (reports / folder / "campaign.json").write_text(json.dumps(
            {"false_alarm_rate": {"k": k, "n": 10500, "ci95": [0.0, 0.03]}}))
    doc = tradeoff(reports)
    assert doc["default"] == "a" and "(a) 0 latched false alarms, 13 of 10500 realistic healthy runs" in \
        doc["default_rule"]
    assert "| false alarms under realistic inputs (campaign) | — | 13 of 10500 (`campaign_realistic/`) | — |" in \
        markdown(doc)
    fc["healthy"]["policy"]["latched"] = 1  # a latched false alarm disqualifies (c) whatever else
    (reports / RESIDUALS_DIR / "faults.json").write_text(json.dumps(fc))
    assert tradeoff(reports)["default"] == "a"
