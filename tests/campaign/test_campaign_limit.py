"""The campaign's "Information limit at these steps": read from the committed limit table, never computed; each
cell says what the limit proves (detectable, proven undetectable, not ruled in within the window, undecided)."""

from __future__ import annotations

import json

from platoon_smo.campaign import report as R
from platoon_smo.designer.params import load_params
from platoon_smo.proofs import limit as L

STEPS = [{"class": "step", "channel": "u_prev", "magnitude": 1.0, "unit": "m/s^2"},
         {"class": "step", "channel": "gap", "magnitude": 0.5, "unit": "m"},
         {"class": "step", "channel": "gap", "magnitude": 7.0, "unit": "m"},
         {"class": "healthy", "channel": None, "magnitude": 0.0}]


def _row(unc, attack, size, detectable, delay=None, exact=None, typical=None):
    return {"uncertainty": unc, "attack": attack, "size": size, "detectable": detectable,
            "guaranteed_delay_s": delay, "exact": exact, "typical_delay_s": {"median": typical}}


def _fake_table(monkeypatch, rows):
    sec = {"applicable": True, "drive": "cruise, onset at 10 s", "rows": rows}
    monkeypatch.setattr(L, "lookup_cached", lambda params, *a, **k: (sec, ""))


def test_the_committed_table_gives_the_campaign_steps_their_limit():
    lim = R.information_limit(load_params(), STEPS)
    assert lim["available"] and [(r["channel"], r["magnitude"]) for r in lim["rows"]] == [
        ("gap", 0.5), ("gap", 7.0), ("u_prev", 1.0)]
    u = lim["rows"][2]
    assert u["paper"]["detectable"] is False and u["paper"]["proven_undetectable"]  # F = -E, exact
    assert u["structured"]["detectable"] is True and u["structured"]["guaranteed_delay_s"] > 0
    assert lim["rows"][1]["paper"] is None  # 7 m is not in the limit's table


def test_cells_say_never_only_for_an_exact_argument_and_undecided_when_the_lps_disagree(monkeypatch):
    _fake_table(monkeypatch, [
        _row("paper", "u_prev", 1.0, False, exact={"detectable": False}),
        _row("structured", "u_prev", 1.0, None, typical=0.3),
        _row("paper", "gap", 0.5, False, exact=None, typical=0.0),
        _row("structured", "gap", 0.5, True, delay=0.25)])
    md = "\n".join(R._md_limit({"information_limit": R.information_limit(load_params(), STEPS)}))
    assert "| step_u_prev | 1 m/s^2 | no / undecided | never / undecided | none / 0.3 |" in md
    assert "| step_gap | 0.5 m | no / yes | not in window / 0.25 | 0 / none |" in md
    assert "| step_gap | 7 m | – / – | – / – | – / – |" in md
    assert "Drive of the limit: cruise, onset at 10 s." in md


def test_a_missing_or_foreign_table_is_named_not_computed(monkeypatch):
    from importlib import resources

    real = resources.files

    class Data:
        def __init__(self, text):
            self.text = text

        def __truediv__(self, other):
            return self

        def read_text(self):
            if self.text is None:
                raise FileNotFoundError(2, "No such file or directory")
            return self.text

    params = load_params()
    for text, why in ((None, "cannot be read (No such file or directory)"), ("[1, 2", "is not valid JSON"),
                      ("[]", "is not a limit section"), (json.dumps({"key": "x", "rows": []}), "for other parameters")):
        monkeypatch.setattr(resources, "files", lambda pkg, t=text: Data(t))
        lim = R.information_limit(params, STEPS)
        assert not lim["available"] and why in lim["reason"], lim
        assert "Not shown: the committed limit table" in "\n".join(R._md_limit({"information_limit": lim}))
    monkeypatch.setattr(resources, "files", real)


def _spec_with(name, v2v):
    sweep = {} if v2v is None else {"v2v_hz": {"values": v2v}}
    return {"spec": {"attacks": [{"name": name, "sweep": sweep}]}}


def test_a_held_v2v_stream_hides_u_prev_steps_below_j_t_over_4():
    """On held V2V messages at 10 Hz a u_prev step below 1.25 m/s^2 is judged undetectable (nothing claimed); the
    same step on u_prev at every sample, a faster stream, or another channel keeps the limit's row."""
    assert R._v2v_hidden(_spec_with("s", [10.0]), "s", "u_prev", 1.0) == 1.25
    assert R._v2v_hidden(_spec_with("s", [10.0]), "s", "u_prev", 2.0) is None
    assert R._v2v_hidden(_spec_with("s", [10.0, 20.0]), "s", "u_prev", 1.0) is None  # 20 Hz: below 0.625 only
    assert R._v2v_hidden(_spec_with("s", None), "s", "u_prev", 1.0) is None
    assert R._v2v_hidden(_spec_with("s", [0.0, 10.0]), "s", "u_prev", 1.0) is None  # some runs at every sample
    assert R._v2v_hidden(_spec_with("s", [10.0]), "s", "gap", 1.0) is None
    s = {**_spec_with("step_u_prev_v2v", [10.0]), "information_limit": {"rows": [
        {"channel": "u_prev", "magnitude": 1.0, "structured": {"detectable": True, "guaranteed_delay_s": 1.05}}]}}
    d = {"attack": "step_u_prev_v2v", "channel": "u_prev", "magnitude": 1.0, "unit": "m/s^2", "deploy": "residuals",
         "n": 10, "probability": {"k": 0, "ci95": [0.0, 0.3]}, "detected_within_target": None, "delay": None}
    row = R._target_row(s, d)
    assert row["kind"] == "undetectable" and row["met"] is None and row["v2v_hidden_up_to"] == 1.25
