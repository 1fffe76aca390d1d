"""Tests of ``platoon-smo attack`` and of the re-simulation of an optimal attack in the compiled C loop."""

import json

import numpy as np
import pytest

from platoon_smo.cli import main


@pytest.fixture
def build_env(build_root, monkeypatch):
    """Build the C loop in the session's temporary cache (never in the repository)."""
    monkeypatch.setenv("PLATOON_SMO_BUILD", str(build_root))
    return build_root


@pytest.mark.parametrize("argv, match", [
    (["--class", "bogus"], "--class must be one of quantifiable, stealthy, nonstealthy, all; got 'bogus'"),
    (["--class", "stealthy", "--window", "-1"], "horizon must be a finite number > 0 s; got -1.0"),
    (["--class", "all", "--window", "2.05"], "horizon = 2.05 s must be a multiple of dt = 0.1 s"),
    (["--class", "quantifiable", "--threshold-fraction", "2"], r"threshold_fraction must be in \(0, 1\]; got 2.0"),
    (["--class", "quantifiable", "--window", "1e9"], r"1e\+10 program steps, more than 10000"),
])
def test_bad_arguments_exit_2_and_write_nothing(tmp_path, capsys, argv, match):
    out = tmp_path / "out"
    assert main(["attack", *argv, "--out", str(out), "--no-resim"]) == 2
    import re
    assert re.search(match, capsys.readouterr().err)
    assert not out.exists()


def test_missing_class_is_an_argparse_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["attack", "--out", str(tmp_path)])
    assert exc.value.code == 2
    assert "--class" in capsys.readouterr().err


def test_program_only_run_writes_deterministic_files(tmp_path):
    argv = ["attack", "--class", "quantifiable", "--window", "2", "--start", "1", "--no-resim"]
    a, b = tmp_path / "a", tmp_path / "b"
    assert main([*argv, "--out", str(a)]) == 0
    assert main([*argv, "--out", str(b)]) == 0
    names = sorted(p.name for p in a.iterdir())
    assert names == ["attack_quantifiable.csv", "attack_quantifiable.json", "attack_quantifiable.md", "manifest.json"]
    for n in names:
        assert (a / n).read_bytes() == (b / n).read_bytes(), n
    doc = json.loads((a / "attack_quantifiable.json").read_text())
    assert doc["resimulation"] == {"done": False, "reason": "skipped (--no-resim)"}
    assert doc["program"]["statuses"] == ["optimal"]
    assert doc["program"]["verification"]["passed"] is True
    header = (a / "attack_quantifiable.csv").read_text().splitlines()[0].split(",")
    assert header[:6] == ["t", "attack_u", "attack_gap", "attack_rel_speed", "attack_v", "attack_a"]
    assert header[8:12] == ["nu_fil_rel_speed", "nu_fil_z_gap", "nu_fil_z_v", "nu_fil_z_a"]
    assert doc["csv"]["columns"] == header
    # quantifiable: no attack on the relative speed (ass:noH)
    rows = np.loadtxt(a / "attack_quantifiable.csv", delimiter=",", skiprows=1)
    assert np.all(rows[:, 3] == 0.0)


def test_all_classes_in_two_processes_write_what_one_process_writes(tmp_path):
    """--jobs 2 solves the first classes in a spawned worker: every file equal, byte for byte, to --jobs 1."""
    argv = ["attack", "--class", "all", "--horizon", "2", "--start", "1", "--no-resim"]
    a, b = tmp_path / "serial", tmp_path / "parallel"
    assert main([*argv, "--jobs", "1", "--out", str(a)]) == 0
    assert main([*argv, "--jobs", "2", "--out", str(b)]) == 0
    names = sorted(p.name for p in a.iterdir())
    assert names == sorted(p.name for p in b.iterdir()) and "attack_nonstealthy.json" in names
    for n in set(names) - {"manifest.json"}:  # the manifest records the arguments, --jobs included
        assert (a / n).read_bytes() == (b / n).read_bytes(), n


@pytest.mark.slow
def test_stealthy_resimulation_agrees_with_the_program(tmp_path, build_env):
    out = tmp_path / "out"
    assert main(["attack", "--class", "stealthy", "--window", "3", "--start", "6", "--out", str(out)]) == 0
    doc = json.loads((out / "attack_stealthy.json").read_text())
    rs = doc["resimulation"]
    assert rs["done"] is True
    # linear sliding model vs the C observer (sgn, dt = 1e-4, noiseless): a wrong sign or gain in the
    # model would give O(0.1..1) errors; chattering of nu leaves O(rho |A_nu| dt) = O(1e-3) ripple
    assert max(rs["model_error"]["max_abs_nu_fil_error"]) < 1e-2
    assert rs["model_error"]["max_abs_gap_error"] < 1e-2
    from platoon_smo.simulation.run import CSV_COLUMNS

    header = (out / "attack_stealthy_resim.csv").read_text().splitlines()[0].split(",")
    assert header[:len(CSV_COLUMNS)] == list(CSV_COLUMNS)
    assert doc["handcrafted"] is not None and "undetected" in doc["handcrafted"]


@pytest.mark.slow
def test_quantifiable_optimum_stays_undetected_in_the_c_loop(build_env):
    # the program leaves 10 % of the threshold envelope for noise and sampling (threshold_fraction 0.9)
    from platoon_smo.attack.envelope import threshold_envelope
    from platoon_smo.attack.program import ProgramSpec, solve_class
    from platoon_smo.attack.resim import resimulate, simulator
    from platoon_smo.designer.numeric import numeric_design
    from platoon_smo.proofs.bounds import threshold_constants

    nd = numeric_design()
    cr = solve_class(nd, ProgramSpec("quantifiable", horizon=4.0, start=6.0), threshold_envelope(threshold_constants(nd)))
    rs = resimulate(simulator(nd), cr)
    assert rs.metrics["undetected"], rs.metrics
    assert rs.metrics["threshold_margin"] > 0
    assert max(rs.model_error["max_abs_nu_fil_error"]) < 1e-2


@pytest.mark.slow
def test_handcrafted_attack_is_the_simulate_run(tmp_path, build_env):
    """The attack report's hand-crafted row is the run of ``simulate --scenario`` (one result, not two): the
    scenario sizes its steps on the healthy run's room over the simulation horizon, so a shorter run (the attack
    window) would give larger steps and an earlier crash (16.36 s vs 16.37 s with Table 1)."""
    from platoon_smo.attack.resim import handcrafted, simulator
    from platoon_smo.designer.numeric import numeric_design
    from platoon_smo.designer.params import default_params_path, load_params

    text = default_params_path().read_text()
    assert "t_end = 60.0" in text
    params = tmp_path / "short.toml"
    params.write_text(text.replace("t_end = 60.0", "t_end = 20.0"))
    out = tmp_path / "sim"
    assert main(["simulate", "--scenario", "quantifiable", "--params", str(params), "--out", str(out)]) == 0
    sim_doc = json.loads((out / "sim_quantifiable.json").read_text())
    P = load_params(params)
    nd = numeric_design(tuple(sim_doc["design"]["order"]), sim_doc["design"]["h"], P)
    sim = simulator(nd)
    hand = handcrafted(sim, "quantifiable", float(sim_doc["attack_onset"]))
    assert sim_doc["crash"] and hand["crash_time"] == sim_doc["crash"]["time"]
    assert hand["closing_speed_at_crash"] == -sim_doc["crash"]["rel_speed"]
    shorter = handcrafted(sim, "quantifiable", float(sim_doc["attack_onset"]), t_end=15.0)
    # a shorter healthy run leaves at least as much room: steps at least as large (the sizing depends on it)
    assert all(a >= b for a, b in zip(shorter["max_abs_Delta"], hand["max_abs_Delta"]))


def test_worker_class_uses_the_given_choice_without_enumerating(monkeypatch):
    """The class of the --jobs 2 worker is built from the main process's DesignChoice: the design space (120
    designs, exact) is not enumerated a second time, and the texts equal those of the main process."""
    from platoon_smo.attack import commands
    from platoon_smo.attack.envelope import threshold_envelope
    from platoon_smo.attack.program import ProgramSpec
    from platoon_smo.codegen.design import build, choose
    from platoon_smo.designer import enumerate as en
    from platoon_smo.designer.params import load_params

    params = load_params(None)
    choice = choose(params)
    b = build(choice, params)
    spec = ProgramSpec("nonstealthy", horizon=2.0, start=1.0)
    here = commands._class_texts(b.nd, choice, spec, threshold_envelope(b.constants), b.constants, None, "n",
                                 lambda s: None)

    def refuse(*a, **k):
        raise AssertionError("the worker enumerated the design space")

    monkeypatch.setattr(en, "design_space", refuse)
    monkeypatch.setattr(en, "enumerate_designs", refuse)
    there = commands._class_remote(None, None, choice, [spec], False, False, "n", None)
    assert len(there) == 1 and there[0][1] == here[1] and there[0][0] == here[0]


def test_a_bad_design_stops_the_worker_started_by_validate(tmp_path, capsys):
    """validate starts the --jobs 2 worker before choosing the design; a design it refuses stops it (exit 2)."""
    from platoon_smo.attack import commands

    out = tmp_path / "out"
    assert main(["attack", "--class", "all", "--window", "2", "--start", "1", "--no-resim", "--jobs", "2",
                 "--design", "1134:3", "--out", str(out)]) == 2
    assert "ORDER must be a permutation" in capsys.readouterr().err
    assert commands._POOLS == {} and not out.exists()


def test_parser_and_checks_do_not_import_the_solver_stack(tmp_path):
    """The attack command's parser and validate import neither cvxpy nor the simulation stack: with --jobs 2
    the worker imports cvxpy while this process chooses the design, and bad input fails without it."""
    import subprocess
    import sys

    code = ("import sys\nfrom platoon_smo.cli import build_parser\nfrom platoon_smo.attack import commands\n"
            f"a = build_parser().parse_args(['attack', '--class', 'all', '--jobs', '1', '--out', {str(tmp_path)!r}])\n"
            "commands.validate(a)\n"
            "print(sorted(m for m in ('cvxpy', 'clarabel', 'platoon_smo.attack.program', 'platoon_smo.attack.resim')"
            " if m in sys.modules))\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip() == "[]"


def test_a_worker_left_by_a_run_never_run_is_not_taken_by_another():
    """A run validated but never run (the CLI refused its --out) leaves its worker; a later run whose args
    happen to have the same id() gets a worker of its own, and the old one is shut down."""
    import argparse

    from platoon_smo.attack import commands

    a = argparse.Namespace(jobs=2, attack_class="all", no_resim=True)
    first = commands._start_worker(a)
    assert commands._start_worker(a) is first  # idempotent for one run (validate, then run)
    b = argparse.Namespace(jobs=2, attack_class="all", no_resim=True)
    import weakref

    commands._POOLS[id(b)] = (weakref.ref(a), first)  # as if b had a's id
    try:
        second = commands._start_worker(b)
        assert second is not first and commands._POOLS[id(b)][1] is second
        assert commands._start_worker(argparse.Namespace(jobs=1, attack_class="all", no_resim=True)) is None
        assert commands._start_worker(argparse.Namespace(jobs=2, attack_class="stealthy", no_resim=True)) is None
    finally:
        commands._stop_worker(a)
        commands._stop_worker(b)
        first.shutdown()
    assert commands._POOLS == {}


def test_abort_ends_the_worker_without_waiting_for_its_task():
    """A signal or a failure in the main process ends the --jobs 2 worker at once: its task (here a 30 s sleep,
    in the run the classes it solves) does not complete, and the worker process is gone."""
    import multiprocessing as mp
    import time
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    from platoon_smo.attack import commands

    pool = ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn"))
    fut = pool.submit(time.sleep, 30)
    while not fut.running():
        time.sleep(0.05)
    procs = list(pool._processes.values())
    commands._abort(pool)
    assert fut.done() and isinstance(fut.exception(timeout=0), BrokenProcessPool)
    assert procs and not any(p.is_alive() for p in procs)
