"""The claim registry (platoon_smo.proofs.claims), the evidence key rule and the README's claims map."""

import re
from pathlib import Path

import pytest

from platoon_smo.proofs.claims import MODULES, check_all, modules
from platoon_smo.proofs.claims_map import claims_map, readme_section, write_readme
from platoon_smo.proofs.evidence import bad_keys

ROOT = Path(__file__).resolve().parents[2]
CLAIMS_DIR = ROOT / "proofs" / "claims"


@pytest.mark.parametrize("mod", modules(), ids=MODULES)
def test_module_name_is_its_label(mod):
    # ":" -> "_"; our own findings (no paper label) also spell "-" as "_" (thm:threshold-all-time)
    assert mod.__name__.rsplit(".", 1)[1] == mod.LABEL.replace(":", "_").replace("-", "_")


def test_every_claim_module_is_registered_once():
    files = sorted(f.stem for f in CLAIMS_DIR.glob("*.py") if not f.stem.startswith("_"))
    assert sorted(MODULES) == files and len(set(MODULES)) == len(MODULES)


@pytest.mark.parametrize("mod", modules(), ids=MODULES)
def test_module_declares_statement_errata_and_applications(mod):
    assert isinstance(mod.STATEMENT, str) and mod.STATEMENT
    assert isinstance(mod.ERRATA, tuple) and len(set(mod.ERRATA)) == len(mod.ERRATA)
    for eid in mod.ERRATA:
        assert re.fullmatch(r"[a-z]+:[A-Za-z0-9_]+/[A-Za-z0-9_]+", eid), eid
    assert mod.APPLIED_IN, f"{mod.LABEL}: name the code that applies the result"
    for path, name in mod.APPLIED_IN:
        f = ROOT / path
        assert f.is_file(), f"{mod.LABEL}: APPLIED_IN names a missing file {path}"
        assert re.search(rf"(?<![\w-]){re.escape(name)}(?!\w)", f.read_text(encoding="utf-8")), \
            f"{mod.LABEL}: {name!r} does not occur in {path}"


def test_declared_errata_are_exactly_the_reported_ones(doc):
    # check_all refuses an undeclared erratum; declared sets are disjoint, so their union equal to the
    # reported ids means every module reports what it declares (on Table 1)
    declared = [e for m in modules() for e in m.ERRATA]
    assert len(declared) == len(set(declared))
    assert set(declared) == {e["id"] for e in doc["errata"]}


def test_check_all_refuses_an_undeclared_erratum(ctx, monkeypatch):
    from platoon_smo.proofs.claims._base import erratum

    L = next(m for m in modules() if m.LABEL == "lem:undetectable")
    real = L.check
    monkeypatch.setattr(L, "check", lambda c: (real(c)[0], [erratum("lem:undetectable/x", "w", "p", "c", "e")]))
    monkeypatch.setattr("platoon_smo.proofs.claims.MODULES", ("lem_undetectable",))
    with pytest.raises(ValueError, match="does not declare"):
        check_all(ctx, progress=False)


def test_evidence_keys_are_short_names_and_notes_name_entries(doc):
    by_label = {m.LABEL: m for m in modules()}
    for c in doc["claims"]:
        ev_cls = next(v for k, v in vars(by_label[c["id"]]).items() if k.endswith("Evidence") and k != "Evidence")
        assert bad_keys(c["evidence"], ev_cls.DATA_MAPS) == [], c["id"]
        for path, text in c["evidence"].get("notes", {}).items():
            assert bad_keys({p: 0 for p in path.split(".")}) == [] and text, (c["id"], path)
        for p in c["preconditions"]:
            assert re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", p["key"]), (c["id"], p["key"])
        assert len({p["key"] for p in c["preconditions"]}) == len(c["preconditions"]), c["id"]


def test_bad_keys_catches_a_sentence_key():
    assert bad_keys({"x": {"1 => 3 (class unique)": True}}) == ["x.1 => 3 (class unique)"]
    assert bad_keys({"ass:polesE": True, "A11_det": "0"}) == []


@pytest.mark.parametrize("name", ["lem_undetectable", "thm_threshold"])
def test_evidence_repr_is_short(ctx, name):
    mod = next(m for m in modules() if m.__name__.endswith(name))
    ev = mod.derive(ctx)
    r = repr(ev)
    assert len(r) < 400 and r.startswith(type(ev).__name__ + "("), r


def test_readme_claims_map_is_current():
    """Regenerate with: python -m platoon_smo.proofs.claims_map README.md"""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert readme_section(readme) == claims_map(ROOT), "README claims map is stale: run the command in the docstring"


def test_claims_map_rows_follow_the_registry():
    table = claims_map(ROOT).splitlines()[2:]
    assert [re.search(r"`([a-z]+:[A-Za-z0-9_-]+)`", row).group(1) for row in table] == [m.LABEL for m in modules()]
    assert table[0].startswith("| Lemma 1 | `prop:err_bounds` |")
    assert next(r for r in table if "`sec:design`" in r).startswith("| Sec. V |")


def test_write_readme_replaces_only_the_section(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text("# x\n\n<!-- claims-map -->\nold\n<!-- /claims-map -->\ntail\n")
    assert write_readme(readme, ROOT) is True
    text = readme.read_text()
    assert text.startswith("# x\n\n<!-- claims-map -->\n| paper |") and text.endswith("<!-- /claims-map -->\ntail\n")
    assert write_readme(readme, ROOT) is False
    readme.write_text("no markers\n")
    with pytest.raises(ValueError, match="claims-map"):
        write_readme(readme, ROOT)


def test_context_repr_is_short_and_says_what_is_computed(ctx):
    assert ctx.space is not None
    r = repr(ctx)
    assert len(r) < 200 and r.startswith("Context(model='cacc2', params=") and "'space'" in r, r
