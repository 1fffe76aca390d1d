"""platoon_smo.compare.EXTERNAL: reports/campaign/ is made by `platoon-smo campaign`, not by `platoon-smo report`;
a regenerated report without it is no difference, and any other change still is."""

import json
import shutil
from pathlib import Path

from platoon_smo.compare import EXTERNAL, compare_dirs

REPORTS = Path(__file__).resolve().parents[2] / "reports"
INDEX = "# platoon-smo reports\n\nintro 1 2 3\n\n## Simulations\n\n- t = 1.5 s\n\n{campaign}## Findings\n\n- x\n"
CAMPAIGN = "## Campaign `campaign/`: the paper's detector at scale\n\n- 15787 runs: 0 of 10000 [0, 0.0003]\n\n"


def _dirs(tmp_path):
    ref, new = tmp_path / "ref", tmp_path / "new"
    ref.mkdir()
    shutil.copy(REPORTS / "sim_healthy.json", ref / "sim_healthy.json")
    (ref / "campaign").mkdir()
    (ref / "campaign" / "campaign.json").write_text(json.dumps({"runs": {"total": 15787}, "rate": 0.25}))
    (ref / "campaign" / "runs.parquet").write_bytes(b"PAR1...PAR1")
    (ref / "README.md").write_text(INDEX.format(campaign=CAMPAIGN))
    new.mkdir()
    shutil.copy(REPORTS / "sim_healthy.json", new / "sim_healthy.json")
    (new / "README.md").write_text(INDEX.format(campaign=""))  # report's index without a campaign to quote
    return ref, new


def test_a_missing_campaign_is_no_difference(tmp_path):
    ref, new = _dirs(tmp_path)
    assert "campaign" in EXTERNAL
    diffs, skipped = compare_dirs(new, ref)
    assert diffs == []
    assert any(s.startswith("campaign/: external") and "platoon-smo campaign" in s for s in skipped), skipped


def test_a_changed_file_elsewhere_still_is(tmp_path):
    ref, new = _dirs(tmp_path)
    doc = json.loads((new / "sim_healthy.json").read_text())
    doc["checks"] = {k: {**v, "margin": (v.get("margin") or 0) * 1.01 + 1e-3} for k, v in doc["checks"].items()}
    (new / "sim_healthy.json").write_text(json.dumps(doc))
    (new / "README.md").write_text(INDEX.format(campaign="").replace("## Findings", "## Other findings"))
    diffs, _ = compare_dirs(new, ref)
    assert {d.path for d in diffs} == {"sim_healthy.json", "README.md"}, diffs


def test_a_campaign_in_the_new_run_is_compared(tmp_path):
    ref, new = _dirs(tmp_path)
    shutil.copytree(ref / "campaign", new / "campaign")
    (new / "README.md").write_text(INDEX.format(campaign=CAMPAIGN))
    assert compare_dirs(new, ref)[0] == []
    (new / "campaign" / "campaign.json").write_text(json.dumps({"runs": {"total": 15787}, "rate": 0.3}))
    (new / "README.md").write_text(INDEX.format(campaign=""))  # present: the index must quote it
    diffs, skipped = compare_dirs(new, ref)
    assert {d.path for d in diffs} == {"campaign/campaign.json", "README.md"}, diffs
    assert any(s.startswith("campaign/runs.parquet: parquet") for s in skipped), skipped
