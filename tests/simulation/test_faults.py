"""The fault-injection matrix on SHORT recordings: every case of the matrix, policy vs legacy.

The same C driver as ``platoon-smo faults`` (simulation/fault_driver.c), at Table 1's dt, with the faults a
little after the initial trust point (the matrix puts them at 10 s).  The legacy rows are the failures
of the raw use of the bundle (no fault policy) that the policy removes: those assertions fail without it.
"""

from __future__ import annotations

import shutil
from dataclasses import replace

import numpy as np
import pytest

from platoon_smo.designer.numeric import numeric_design
from platoon_smo.simulation.faults import Case, build_rig, default_cases

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None,
                                reason="needs a C compiler")

T0 = 1.5  # fault instant [s] (after the initial trust point's 0.65 s)
T0_LEGACY = 6.0  # the legacy detector's alarm starts after its t_transient = 5 s
AFTER = 2.5  # seconds recorded after the fault ends
SEED = 3


@pytest.fixture(scope="module")
def rig(build_root):
    return build_rig(numeric_design(), build_root=build_root)


def _short(c: Case) -> Case:
    if not c.attack:
        return replace(c, t0=T0)
    return replace(c, t0=2.0, t_attack=None if c.t_attack is None else 3.0)


FAULTS = [c for c in default_cases() if c.group not in ("healthy", "step attack")]
ATTACKS = [c for c in default_cases() if c.group == "step attack"]


def _t_end(c: Case) -> float:
    return c.t_end_fault + AFTER


@pytest.mark.parametrize("case", FAULTS, ids=lambda c: c.name)
def test_policy_recovers_from_every_fault(rig, case):
    """0 latched alarms; re-armed exactly the proven hold after a trust point; inside the thresholds after."""
    c = _short(case)
    r, _ = rig.run(c, "policy", SEED, _t_end(c))
    assert not r.latched
    bound = rig.policy["hold_after_trust_point_s"]
    if c.kind == "freeze" and c.n_stuck < 0:
        # a held sensor value is a legal sample: the detector flags the inconsistency while it lasts
        # (a fault, not a false alarm) and clears after it
        assert r.time_to_clear is not None and r.time_to_clear < AFTER - 1.0
    else:
        assert r.alarm_samples == 0
        assert r.time_to_clear == pytest.approx(bound, abs=1e-9)  # the proven bound, measured
        assert max(r.max_ratio) < 1.0
        assert r.trust_points == 2  # the start, and the fault


#: what the raw use of the bundle before the fault policy (the legacy mode) does on the same recording
LEGACY_FAILS = {"gap_0.5s": "latched", "gap_5s": "latched", "nan_v_0.5s": "latched",
                "spike_u_prev_1e+50": "latched", "spike_u_prev_1e+300": "latched", "spike_v_1e+300": "latched",
                "restore_stale_2s": "latched", "restore_corrupt": "wedged"}


@pytest.mark.parametrize("name", sorted(LEGACY_FAILS))
def test_legacy_fails_where_the_policy_does_not(rig, name):
    c = replace(next(x for x in FAULTS if x.name == name), t0=T0_LEGACY)
    old, _ = rig.run(c, "legacy", SEED, _t_end(c))
    new, _ = rig.run(c, "policy", SEED, _t_end(c))
    if LEGACY_FAILS[name] == "latched":
        assert old.latched and not new.latched
    else:
        assert old.refused_steps > 0.5 * (_t_end(c) - c.t0) / rig.dt  # every later step refused
        assert new.refused_steps == 0 and new.restore_rc == -9 and not new.latched


def test_measurement_start_latches_without_the_policy(rig):
    """Seed 8: |e_v(0) + tau e_a(0)| = 0.0381 > threshold_v / 5 (bench/repro_raw_bundle_failures.py): the raw detector
    with the e1(0) = 0 thresholds latches on z_v; the policy does not alarm at all."""
    c = Case("healthy", "healthy")
    old, _ = rig.run(c, "legacy", 8, 7.0)
    new, _ = rig.run(c, "policy", 8, 7.0)
    assert old.latched and old.max_ratio[2] > 1.0
    assert new.alarm_samples == 0 and max(new.max_ratio) < 1.0


@pytest.mark.slow  # a small false-alarm count: the statistic is the campaign's (12 000 healthy runs)
def test_healthy_short_drives_have_no_alarm(rig):
    rows = [rig.run(Case("healthy", "healthy"), "policy", s, 3.0)[0] for s in range(20)]
    assert sum(r.alarm_samples for r in rows) == 0
    assert max(max(r.max_ratio) for r in rows) < 1.0


@pytest.mark.parametrize("case", ATTACKS, ids=lambda c: c.name)
def test_step_attacks_meet_the_target_or_say_why(rig, case):
    """Detected within 2 s, or estimated within 20 % (quantifiable classes), or the reason it cannot be."""
    from platoon_smo.simulation.faults import _summarise

    c = _short(case)
    res = [rig.run(c, "policy", SEED, c.t_end_fault + 8.0)[0]]
    d = _summarise(rig.nd, c, res)
    if c.name == "attack_gap_at_restart":  # the stated blind spot
        assert not d["meets_target"] and "trust point" in d["why_not_estimated"]
        return
    if c.attack == "rel_speed":
        # the paper's T: Delta y1 is neither estimated (ass:noH) nor seen by a finite threshold (z_gap)
        assert not d["meets_target"] and "y1" in d["why_not_estimated"]
    else:
        assert d["meets_target"], d
    if c.attack in ("v", "a"):
        assert d["detected_within_2s"]
    if c.attack in ("gap", "u_prev"):
        assert d["estimated_within_20pct"]


def test_an_attack_present_at_a_trust_point_is_absorbed(rig):
    """The policy's stated blind spot: a constant gap-sensor bias present when the observer re-initialises
    is corrected away by the window (a dead-reckoned mode), so its estimate reads ~0 afterwards."""
    c = Case("gap_bias_then_restart", "doc", "restart", t0=3.0, attack="gap", amplitude=2.0)
    # the attack starts at t0 = 3 s, the restart happens at the same instant: the bias is there at the trust point
    r, _ = rig.run(c, "policy", SEED, 9.0)
    idx = 1  # Delta = [Delta u; Delta gap; Delta v; Delta a]
    assert abs(r.estimate[idx]) < 0.2 * 2.0


def test_cli_faults_writes_the_files(tmp_path, capsys, build_root):
    from platoon_smo.cli import main

    rc = main(["faults", "--out", str(tmp_path), "--healthy", "2", "--healthy-t-end", "2", "--seeds", "1",
               "--t-end", "13", "--cases", "healthy,gap_0.5s,spike_u_prev_1e+300", "--build-dir",
               str(build_root)])
    assert rc == 0
    for f in ("faults.json", "faults.md", "fig_fault_alarm.png", "fig_fault_clear.png"):
        assert (tmp_path / f).is_file()
    import json

    res = json.loads((tmp_path / "faults.json").read_text())
    assert res["targets"]["zero_latched_false_alarms_policy"] is True
    assert {r["case"] for r in res["cases"]} == {"healthy", "gap_0.5s", "spike_u_prev_1e+300"}
    gap = next(r for r in res["cases"] if r["case"] == "gap_0.5s")
    assert gap["legacy"]["latched_runs"] == 1 and gap["policy"]["latched_runs"] == 0
    said = capsys.readouterr().out  # the final --out, not the staging directory the files were written in
    assert f"wrote {tmp_path}/faults.json, faults.md" in said and ".platoon-smo-run-" not in said


def test_cli_faults_rejects_unknown_cases(tmp_path, capsys):
    from platoon_smo.cli import main

    assert main(["faults", "--out", str(tmp_path), "--cases", "nope"]) == 2
    assert "unknown --cases" in capsys.readouterr().err


def test_matrix_is_deterministic(rig):
    c = _short(next(x for x in FAULTS if x.name == "gap_0.5s"))
    a, _ = rig.run(c, "policy", SEED, _t_end(c))
    b, _ = rig.run(c, "policy", SEED, _t_end(c))
    assert a.as_dict() == b.as_dict()
    assert np.isfinite(a.estimate).all()


def test_shared_first_samples_give_the_full_recordings(rig):
    """run_shared (the matrix's path: the samples before a fault from a snapshot of a recording that acts alike
    until then, fd_prefix / fd_resume) gives every case of the matrix exactly what a whole fd_run gives."""
    from platoon_smo.common.errors import SignalError
    from platoon_smo.simulation.faults import _split_sample

    cases = [_short(c) for c in default_cases()]
    split = [c for c in cases if _split_sample(c, rig.dt, int(round(_t_end(c) / rig.dt))) >= 1000]
    assert len(split) > len(cases) // 2  # most cases start from a snapshot
    for c in cases:
        for mode in ("legacy", "policy"):
            try:
                whole, _ = rig.run(c, mode, SEED, _t_end(c))
            except SignalError as exc:  # the legacy restore of a checkpoint never saved (shortened case)
                with pytest.raises(SignalError, match=str(exc).split(" on case")[0]):
                    rig.run_shared(c, mode, SEED, _t_end(c))
                continue
            assert rig.run_shared(c, mode, SEED, _t_end(c)).as_dict() == whole.as_dict(), (c.name, mode)
            assert rig.run_shared(c, mode, SEED, _t_end(c)).as_dict() == whole.as_dict(), (c.name, mode)  # kept
