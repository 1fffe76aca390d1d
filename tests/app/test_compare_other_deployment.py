"""The comparison rules treat another deployment's files (deploy_stabilised/) as the paper's.

Its attack files are LP results like option (a)'s: the objective and the verdicts reproduce, the optimal point
need not; smo_design.h carries the CRC-32 of the generated C, so it follows the CasADi version as that does.
"""

from __future__ import annotations

import json

from platoon_smo.compare import compare_dirs, rule_for


def test_rules_of_the_stabilised_deployment_are_those_of_the_paper():
    for name, mode in (("attack_stealthy.json", "attack"), ("attack_summary.json", "attack"),
                       ("attack_stealthy.csv", "shape"), ("attack_stealthy_resim.csv", "shape"),
                       ("faults.json", "numbers")):
        assert rule_for(name) == mode
        assert rule_for(f"deploy_stabilised/{name}") == mode
    assert rule_for("smo_bundle/smo_design.h") == rule_for("smo_bundle/smo_generated.c") == "casadi"


def _write(d, doc):
    (d / "deploy_stabilised").mkdir(parents=True)
    (d / "deploy_stabilised" / "attack_stealthy.json").write_text(json.dumps(doc))


def test_another_optimal_point_of_the_stabilised_lp_is_no_difference_but_another_optimum_is(tmp_path):
    ref = {"program": {"objective": 2.0, "max_abs_attack": 1.0, "feasible": True}}
    _write(tmp_path / "ref", ref)
    _write(tmp_path / "point", {"program": {"objective": 2.0 * (1 + 1e-6), "max_abs_attack": 7.0, "feasible": True}})
    _write(tmp_path / "value", {"program": {"objective": 2.5, "max_abs_attack": 1.0, "feasible": True}})
    assert compare_dirs(tmp_path / "point", tmp_path / "ref")[0] == []
    diffs, _ = compare_dirs(tmp_path / "value", tmp_path / "ref")
    assert [d.path for d in diffs] == ["deploy_stabilised/attack_stealthy.json"]
    assert "objective" in diffs[0].detail
