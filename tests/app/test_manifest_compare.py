"""The golden comparison handles manifest.json: it compares what reproduces (files, commands, options,
parameter hashes, seeds), not what depends on the machine (package versions, paths, file hashes)."""

from __future__ import annotations

import copy
import json

from platoon_smo.compare import compare_dirs, rule_for

DOC = {
    "format": 1, "about": "x",
    "files": {"design_space.json": {"run": 0, "sha256": "a" * 64}},
    "runs": [{"command": "report", "design": "default", "options": {}, "seed": 1,
              "params": {"file": "table1.toml", "path": None, "sha256": "b" * 64},
              "versions": {"numpy": "2.1.0", "python": "3.11.7"}}],
}


def _dirs(tmp_path, new_doc):
    ref, new = tmp_path / "ref", tmp_path / "new"
    for d, doc in ((ref, DOC), (new, new_doc)):
        d.mkdir()
        (d / "manifest.json").write_text(json.dumps(doc))
    return new, ref


def test_manifest_has_its_own_rule():
    assert rule_for("manifest.json") == "manifest"


def test_newer_versions_other_paths_and_hashes_reproduce(tmp_path):
    doc = copy.deepcopy(DOC)
    doc["runs"][0]["versions"] = {"numpy": "2.9.0", "python": "3.13.1", "scipy": "1.20"}
    doc["runs"][0]["params"]["path"] = "/home/someone/table1.toml"
    doc["files"]["design_space.json"]["sha256"] = "c" * 64
    assert compare_dirs(*_dirs(tmp_path, doc)) == ([], [])


def test_another_seed_option_or_file_list_does_not(tmp_path):
    for change in (lambda d: d["runs"][0].update(seed=7),
                   lambda d: d["runs"][0]["options"].update(scenario="healthy"),
                   lambda d: d["runs"][0]["params"].update(sha256="d" * 64),
                   lambda d: d["files"].update({"extra.json": {"run": 0, "sha256": "e" * 64}})):
        doc = copy.deepcopy(DOC)
        change(doc)
        sub = tmp_path / str(id(change))
        sub.mkdir()
        diffs, _ = compare_dirs(*_dirs(sub, doc))
        assert [d.path for d in diffs] == ["manifest.json"], diffs
