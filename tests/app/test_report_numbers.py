"""Every markdown writer shows numbers to 4 significant digits, with no None cells or Python list reprs
(platoon_smo.common.numbers.show / readable; full precision stays in the JSON)."""

import json
import re
from pathlib import Path

import pytest

from platoon_smo.common.numbers import TEXT_SIG

REPORTS = Path(__file__).resolve().parents[2] / "reports"


def _long_numbers(md: str) -> list[str]:
    nums = re.findall(r"(?<![\w.])-?\d+\.\d+(?:e-?\d+)?(?![\w.]*\d)", md)
    return [x for x in nums if len(x.lstrip("-").split("e")[0].replace(".", "").lstrip("0")) > TEXT_SIG]


def _clean(md: str) -> None:
    assert not _long_numbers(md), _long_numbers(md)[:5]
    assert "None" not in md and "['" not in md


@pytest.mark.skipif(not (REPORTS / "attack_summary.json").is_file(), reason="no committed attack summary")
def test_attack_markdown_is_readable():
    from platoon_smo.attack.summary import markdown

    md = markdown(json.loads((REPORTS / "attack_summary.json").read_text())["classes"])
    _clean(md)
    assert "(issue" not in md and "hand-crafted (paper)" in md and "sim_CLASS.json" in md


@pytest.mark.skipif(not (REPORTS / "options.json").is_file(), reason="no committed options")
def test_options_markdown_is_readable():
    from platoon_smo.options import markdown

    md = markdown(json.loads((REPORTS / "options.json").read_text()))
    _clean(md)
    assert md.splitlines()[0] == "# Deployment options of the chosen design"


@pytest.mark.skipif(not (REPORTS / "faults.json").is_file(), reason="no committed fault matrix")
def test_faults_markdown_is_readable():
    from platoon_smo.simulation.faults import _markdown

    md = _markdown(json.loads((REPORTS / "faults.json").read_text()))
    _clean(md)
    assert "(issue" not in md and "before issue" not in md
