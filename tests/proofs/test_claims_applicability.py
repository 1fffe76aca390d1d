"""verify for another sensor set: claims stated for the paper's y~ = [gap, rel_speed, v, a] alone are
"not-applicable" with their reason, the others are checked for the model.  examples/no_accel.toml
(y~ = [gap, rel_speed, v]).  CPU cost: one verify of the 24-design space (~15 s)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from platoon_smo.cli import main
from platoon_smo.proofs.claims import MODULES, modules
from platoon_smo.proofs.claims._base import PAPER_OUTPUTS, VERDICT_MEANING, claim

NO_ACCEL = Path(__file__).resolve().parents[2] / "examples" / "no_accel.toml"
#: the claims stated for the paper's 4-output model and its Table I
PAPER_ONLY = {"sec:design", "thm:undetectable", "tab:param"}


def test_the_paper_only_claims_declare_their_reason():
    only = {m.LABEL for m in modules() if getattr(m, "PAPER_MODEL_ONLY", None)}
    assert only == PAPER_ONLY
    from platoon_smo.proofs.commands import PAPER_OUTPUTS as CLI_OUTPUTS

    assert "not-applicable" in VERDICT_MEANING and PAPER_OUTPUTS == CLI_OUTPUTS == ("gap", "rel_speed", "v", "a")


@pytest.fixture(scope="module")
def doc(tmp_path_factory):
    out = tmp_path_factory.mktemp("verify_no_accel")
    assert main(["verify", "--params", str(NO_ACCEL), "--jobs", "2", "--out", str(out)]) == 0
    return json.loads((out / "claims.json").read_text()), (out / "claims.md").read_text()


@pytest.mark.slow  # an end-to-end run: verify of the 3-sensor set
def test_verify_reports_paper_only_claims_as_not_applicable(doc):
    d, md = doc
    assert d["model"] == "cacc2[gap,rel_speed,v]" and len(d["claims"]) == len(MODULES)
    by = {c["id"]: c for c in d["claims"]}
    for lab in PAPER_ONLY:
        c = by[lab]
        assert c["verdict"] == "not-applicable" and c["corrected"] is None, lab
        assert c["evidence"]["outputs"] == ["gap", "rel_speed", "v"] and c["evidence"]["reason"], lab
        assert c["summary"].startswith("Not checked: model 'cacc2[gap,rel_speed,v]' measures"), lab
    # the others are checked for this model: a real verdict (not "not-applicable") with evidence of their own
    for lab, c in by.items():
        if lab not in PAPER_ONLY:
            assert c["verdict"] in ("holds", "holds-with-conditions", "coordinate-dependent", "fails"), lab
    assert "| **not-applicable** |" in md and "Not checked for cacc2[gap,rel_speed,v]" in md


def test_not_applicable_needs_no_corrected_form_but_others_still_do():
    from types import SimpleNamespace as S

    ctx = S(number=lambda label: "1")
    c = claim(ctx, "x:y", "not-applicable", "s", "sum", {}, [], "head")
    assert c["verdict"] == "not-applicable"
    with pytest.raises(ValueError, match="needs corrected"):
        claim(ctx, "x:y", "fails", "s", "sum", {}, [], "head")
