"""platoon_smo.proofs.verify (claims.json/md), the verify subcommand, and `platoon-smo report` end to end."""

import json
import re
from pathlib import Path

import pytest

from platoon_smo.cli import COMMANDS, main
from platoon_smo.compare import compare_dirs
from platoon_smo.designer.params import default_params_path
from platoon_smo.proofs.claims import MODULES, VERDICTS
from platoon_smo.proofs.claims._base import HEADLINE_MAX, VERDICT_MEANING
from platoon_smo.proofs.numbering import numbering
from platoon_smo.proofs.verify import anchor, claims_markdown

REPORTS = Path(__file__).resolve().parents[2] / "reports"

#: every claim of the paper the proofs layer checks, by label
LABELS = {"prop:err_bounds", "thm:threshold", "lem:attack_est", "lem:equivalent", "thm:attack_est",
          "thm:obsdesign", "lem:undetectable", "thm:undetectable", "sec:design", "tab:param",
          "thm:threshold-all-time"}  # the all-time thresholds (proofs/claims/thm_threshold_all_time.py)


def test_numbering_counts_each_environment_separately():
    tex = (r"\begin{lemma}\label{l1}\end{lemma}\begin{theorem}\label{t1}\end{theorem}"
           r"\begin{equation}\label{e1}x\end{equation}\begin{lemma}\label{l2}\end{lemma}"
           r"% \begin{lemma}\label{commented}\end{lemma}"
           "\n" r"\begin{table}\caption{x}\label{tab}\end{table}")
    assert numbering(tex) == {"l1": "Lemma 1", "t1": "Theorem 1", "e1": "eq. (1)", "l2": "Lemma 2",
                              "tab": "Table I"}


def test_every_claim_is_checked_once_with_a_known_verdict(doc):
    ids = [c["id"] for c in doc["claims"]]
    assert sorted(ids) == sorted(LABELS) and len(ids) == len(MODULES)
    for c in doc["claims"]:
        assert c["verdict"] in VERDICTS
        assert c["number"] != "?", c["id"]
        assert c["summary"] and c["statement"] and isinstance(c["evidence"], dict) and c["evidence"]
        for p in c["preconditions"]:
            assert set(p) >= {"name", "holds", "detail"}


def test_compiled_numbers_match_the_paper(doc):
    num = {c["id"]: c["number"] for c in doc["claims"]}
    assert num["prop:err_bounds"] == "Lemma 1" and num["thm:threshold"] == "Theorem 1"
    assert num["lem:equivalent"] == "Lemma 3" and num["thm:obsdesign"] == "Theorem 3"
    assert num["tab:param"] == "Table I"


def test_errata_are_complete_records_with_unique_ids(doc):
    ids = [e["id"] for e in doc["errata"]]
    assert ids == sorted(set(ids))
    for e in doc["errata"]:
        for k in ("where", "printed", "correct", "evidence"):
            assert isinstance(e[k], str) and e[k].strip(), (e["id"], k)


def test_every_erratum_the_code_relies_on_is_reported(doc):
    """The layers above cite errata by id; each must exist in claims.json."""
    from platoon_smo.codegen.bundle import ERRATA
    from platoon_smo.proofs.bounds import ERRATA_IDS

    ids = {e["id"] for e in doc["errata"]}
    missing = (set(ERRATA) | set(ERRATA_IDS)) - ids
    assert not missing, missing


def test_errata_cited_in_code_comments_exist(doc):
    ids = {e["id"] for e in doc["errata"]}
    root = Path(__file__).resolve().parents[2]
    cited = set()
    for pkg in ("designer", "proofs", "codegen"):
        for f in (root / pkg).rglob("*.py"):
            cited |= set(re.findall(r"erratum[^`\n]*?``([a-z]+:[A-Za-z0-9_]+/[A-Za-z0-9_]+)``", f.read_text()))
    assert cited, "the code cites no erratum: the pattern is broken"
    assert not (cited - ids), sorted(cited - ids)


def test_stealthy_classes_cover_every_design_whose_observer_exists(doc, ctx):
    st = doc["stealthy"]
    exists = sorted((d.h, list(d.order)) for d in ctx.space.designs
                    if ctx.general[(tuple(d.order), d.h)]["ass:polesE"] is True)
    assert [(d["h"], d["order"]) for d in st] == exists
    keys = [(d["h"], d["order"]) for d in st]
    assert keys == sorted(keys) and len(set(map(str, keys))) == len(keys)
    assert ([2, 1, 3, 4], 3) in [(d["order"], d["h"]) for d in st]


def test_claims_markdown_has_a_section_per_claim_and_the_errata_table(doc):
    md = claims_markdown(doc)
    for c in doc["claims"]:  # headed by compiled number and label, reachable from the verdict table
        assert f"## {c['number']}: `{c['id']}`" in md
        assert f'<a id="{anchor(c["id"])}"></a>' in md and f"](#{anchor(c['id'])})" in md
    assert "## thm" not in md and "## prop" not in md  # no mangled labels as headings
    assert "## Errata" in md and md.count("\n| `") >= len(doc["errata"])
    assert claims_markdown(doc) == md


def test_claims_markdown_opens_with_a_short_verdict_table(doc):
    md = claims_markdown(doc)
    top = md.split("\n## ")[1]  # the first section: the verdict table and the vocabulary
    assert top.startswith("Verdicts")
    rows = [ln for ln in top.splitlines() if ln.startswith("| [")]
    assert len(rows) == len(doc["claims"])
    for c in doc["claims"]:
        assert 0 < len(c["headline"]) <= HEADLINE_MAX, c["id"]
        assert c["verdict"] == "holds" or set(c["corrected"]) == {"holds", "form"}, c["id"]
    for v, meaning in VERDICT_MEANING.items():  # the vocabulary, defined once, rendered once
        assert md.count(f"\n| **{v}** | ") == 1 and meaning.split(" (")[0][:40] in md


def test_claims_markdown_has_no_python_reprs_none_cells_or_long_numbers(doc):
    md = claims_markdown(doc)
    assert "None" not in md.replace("none derived", "")
    assert "['" not in md and "{'" not in md  # no Python list/dict reprs
    decimals = re.findall(r"(?<![\w.])-?\d+\.\d+(?![\w.]*\d)", md)
    long_numbers = [x for x in decimals if len(x.lstrip("-").replace(".", "").lstrip("0")) > 4]
    assert decimals and not long_numbers, long_numbers[:5]  # 4 significant digits at most


def test_fails_is_false_as_printed_even_with_a_corrected_form(doc):
    """The vocabulary: a verdict judges the printed statement; a corrected form that holds does not lift it."""
    for c in doc["claims"]:
        if c["verdict"] == "holds-with-conditions":  # nothing printed is changed: no printed counterexample
            assert not any(c["evidence"].get("printed_statement_violations", {}).values()), c["id"]
    th = next(c for c in doc["claims"] if c["id"] == "thm:threshold")
    assert th["verdict"] == "fails" and th["corrected"]["holds"] is True
    ae = next(c for c in doc["claims"] if c["id"] == "thm:attack_est")
    assert ae["verdict"] == "fails" and ae["corrected"]["holds"] is True


def test_verify_bad_params_exit_2_and_write_nothing(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(default_params_path().read_text().replace("tau = 0.1 ", "tau = nan "))
    out = tmp_path / "out"
    assert main(["verify", "--params", str(bad), "--out", str(out)]) == 2
    assert not out.exists()


def test_report_refuses_to_run_without_every_layer(tmp_path, monkeypatch, capsys):
    monkeypatch.delitem(COMMANDS, "attack")
    assert main(["report", "--out", str(tmp_path / "r")]) == 2
    assert "attack" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


@pytest.mark.slow
def test_report_end_to_end(report_dir):
    """`platoon-smo report` writes every report; the exact ones match the committed reports/."""
    out = report_dir
    for name in ("design_space.json", "claims.json", "codegen.json", "attack_summary.json", "README.md",
                 "fig_estimates.png", "fig_eoi.png", "fig_platoon.png", "sim_stealthy_reference.csv"):
        assert (out / name).is_file(), name
    for s in ("healthy", "quantifiable", "stealthy", "nonstealthy"):
        sim = json.loads((out / f"sim_{s}.json").read_text())
        assert sim["all_pass"] is not False, (s, {k: v["pass"] for k, v in sim["checks"].items()})
    index = (out / "README.md").read_text()
    for f in out.iterdir():
        if f.is_file() and f.name != "README.md":
            assert f"]({f.name})" in index, f.name
    # what reproduces must be what is committed (regenerate reports/ when it changes): exact reports
    # byte for byte, numerical ones within REPORT_RTOL, LP optima by value (platoon_smo.compare.RULES)
    diffs, skipped = compare_dirs(out, REPORTS)
    assert not diffs, "reports/ is stale or does not reproduce:\n" + "\n".join(map(str, diffs))
    new, old = json.loads((out / "claims.json").read_text()), json.loads((REPORTS / "claims.json").read_text())
    assert [(c["id"], c["verdict"]) for c in new["claims"]] == [(c["id"], c["verdict"]) for c in old["claims"]]
    assert [e["id"] for e in new["errata"]] == [e["id"] for e in old["errata"]]


def test_compare_dirs_catches_a_changed_number(tmp_path):
    """The golden comparison can fail: a verdict, a simulated number and an exact byte are each caught."""
    import shutil

    ref = tmp_path / "ref"
    ref.mkdir()
    for name in ("design_space.md", "sim_healthy.json"):
        shutil.copy(REPORTS / name, ref / name)
    new = tmp_path / "new"
    shutil.copytree(ref, new)
    assert compare_dirs(new, ref) == ([], [])
    doc = json.loads((new / "sim_healthy.json").read_text())
    doc["checks"] = {k: {**v, "margin": (v.get("margin") or 0) * 1.01 + 1e-3} for k, v in doc["checks"].items()}
    (new / "sim_healthy.json").write_text(json.dumps(doc))
    (new / "design_space.md").write_text((ref / "design_space.md").read_text() + " ")
    diffs, _ = compare_dirs(new, ref)
    assert {d.path for d in diffs} == {"sim_healthy.json", "design_space.md"}, diffs


def test_report_lanes_cover_every_step_once_in_data_flow_order():
    from platoon_smo.report import AFTER, LANES, STEPS, step_id

    flat = [i for lane in LANES for i in lane] + list(AFTER)
    assert sorted(flat) == list(range(len(STEPS)))
    assert all(list(lane) == sorted(lane) for lane in LANES)
    names = [[STEPS[i][0] for i in lane] for lane in LANES]
    assert names == [["enumerate", "verify", "simulate", "faults", "attack"],
                     ["codegen", "faults", "faults", "attack", "residuals"]]
    # option (b)'s two steps in the lane without option (a)'s, in their own folder; option (c)'s fault matrix in the
    # lane of the residuals' study (one process: the residual design is made once)
    assert all("--deploy" in STEPS[i][1] for i in LANES[0][3:])
    assert not any("--deploy" in STEPS[i][1] for i in LANES[1])
    assert [step_id(*STEPS[i]) for i in LANES[1]].index("faults:residuals") < names[1].index("residuals")
    assert [STEPS[i][0] for i in AFTER] == ["options"]  # it reads both lanes' reports


def test_report_two_lanes_write_what_the_serial_order_writes(tmp_path, capsys):
    """The parallel driver on two light steps: same files, byte for byte, and the steps' stdout in step order."""
    from platoon_smo.report import _parallel, _serial

    steps = [("codegen", []), ("enumerate", [])]
    a, b = tmp_path / "serial", tmp_path / "parallel"
    assert _serial(steps, a, None) == 0
    serial_out = capsys.readouterr().out
    assert _parallel(steps, ((1,), (0,)), b, None) == 0
    par_out = capsys.readouterr().out
    assert serial_out.index("codegen:") < serial_out.index("120 designs")
    assert par_out.index("codegen:") < par_out.index("120 designs")  # step order, not finishing order
    diffs, _ = compare_dirs(b, a)
    assert not diffs, diffs
    files = sorted(p.relative_to(a).as_posix() for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b).as_posix() for p in b.rglob("*") if p.is_file())
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f


def test_report_steps_name_the_final_folder_not_the_staging_directory(tmp_path, capfd):
    """The report runs its steps in a staging directory inside the final --out: every line a step prints (its
    argv, its 'wrote ...', in either lane) names the final folder."""
    from platoon_smo.report import _parallel

    final = tmp_path / "final"
    stage = final / ".platoon-smo-run-x"
    stage.mkdir(parents=True)
    assert _parallel([("codegen", []), ("enumerate", [])], ((1,), (0,)), stage, None, final) == 0
    said = capfd.readouterr()  # the child lane writes to the file descriptors
    assert (stage / "codegen.json").is_file() and (stage / "design_space.json").is_file()
    assert ".platoon-smo-run-x" not in said.out + said.err, said
    assert f"codegen --out {final}" in said.err and f"enumerate --out {final}" in said.err
    assert f"wrote {final}/smo_bundle" in said.out and f"wrote {final / 'design_space.json'}" in said.out


def test_report_failing_lane_step_raises_its_error(tmp_path):
    """A step that refuses its arguments in the child lane: the parent re-raises its error (the CLI maps it to 2)."""
    from platoon_smo.common.errors import ParameterError
    from platoon_smo.report import _parallel

    steps = [("enumerate", []), ("attack", ["--class", "bogus"])]
    with pytest.raises(ParameterError, match="--class must be one of"):
        _parallel(steps, ((0,), (1,)), tmp_path / "r", None)


@pytest.mark.slow
def test_verify_in_two_processes_writes_what_one_process_writes(report_dir, tmp_path):
    """`verify --jobs 2` (proofs.verify.SIDE_MODULES in a spawned worker) against `verify --jobs 1` (the report's
    verify: app.report.STEPS runs it with --jobs 1 beside the other lane): claims and design space byte for byte."""
    from platoon_smo.report import STEPS

    assert ("verify", ["--jobs", "1"]) in STEPS  # so report_dir holds the one-process result
    one = report_dir
    two = tmp_path / "v2"
    assert main(["verify", "--jobs", "2", "--out", str(two)]) == 0
    for f in ("claims.json", "claims.md", "design_space.json", "design_space.md"):
        assert (two / f).read_bytes() == (one / f).read_bytes(), f
