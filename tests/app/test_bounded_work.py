"""Every count, size and time of a command is bounded by a named limit, and no input file can block a read.

A FIFO without a writer in place of an input (a report JSON, a manifest, a recorded file, the cached compiled
loop) would hang a plain ``open``: each is refused (or, for the cache, rebuilt) at once.
"""

from __future__ import annotations

import os
import signal
from contextlib import contextmanager
from pathlib import Path

import pytest

from platoon_smo.cli import main

#: a refusal takes seconds (the parameters are loaded first); a hang fails the test instead of the suite
DEADLINE = 120


@contextmanager
def deadline(seconds: int = DEADLINE):
    def boom(signum, frame):
        raise TimeoutError(f"still running after {seconds} s: a read blocked or the work was not bounded")
    old = signal.signal(signal.SIGALRM, boom)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def refused(capsys, argv, needle: str, status: int = 2) -> str:
    with deadline():
        try:
            rc = main(argv)
        except SystemExit as exc:
            rc = exc.code
    cap = capsys.readouterr()
    text = cap.out if status == 3 else cap.err
    lines = [ln for ln in text.splitlines() if ln.strip() and ": warning: " not in ln]
    assert rc == status and "Traceback" not in cap.err, (rc, cap.err)
    assert len(lines) == 1 and needle in lines[0], (needle, lines)
    return lines[0]


@pytest.mark.parametrize("argv, needle", [
    (["--healthy", "1000000000"], "more than the limit 1e+05; the limit MAX_FAULT_HEALTHY"),
    (["--cases", ",,,"], "--cases must name at least one case"),  # was: ran the whole matrix
    (["--cases", ""], "--cases must name at least one case"),
    (["--cases", "gap_1s,nope"], "unknown --cases ['nope']"),
    (["--seeds", "100000"], "MAX_FAULT_SEEDS"),
    (["--t-end", "1e308"], "the samples of one recording is inf"),
    (["--healthy-t-end", "1e9"], "the samples of one recording"),
    (["--healthy", "100000", "--healthy-t-end", "100"], "the limit MAX_FAULT_SAMPLES"),
])
def test_fault_matrix_work_is_bounded_before_anything_is_built(tmp_path, capsys, argv, needle):
    refused(capsys, ["faults", *argv, "--out", str(tmp_path / "o")], needle)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("argv, needle", [
    (["--epsilon", "1e308"], "--epsilon must be a finite number in [0, 1000]"),
    (["--transient", "1e308"], "--transient must be a finite number in [0, 1e+06]"),
    (["--deploy", "stabilised", "--alpha", "1e308"], "MAX_ALPHA"),
])
def test_codegen_values_are_bounded(tmp_path, capsys, argv, needle):
    refused(capsys, ["codegen", *argv, "--out", str(tmp_path / "o")], needle)


def test_a_fifo_in_place_of_claims_json_is_refused_unread(tmp_path, capsys):
    out = tmp_path / "r"
    out.mkdir()
    os.mkfifo(out / "claims.json")
    line = refused(capsys, ["options", "--out", str(out)], "it is a FIFO, not a regular file")
    assert "claims.json" in line


def test_a_fifo_in_place_of_the_manifest_is_reported_unread(tmp_path, capsys):
    os.mkfifo(tmp_path / "manifest.json")
    refused(capsys, ["check", "--out", str(tmp_path)], "manifest.json is unreadable: it is a FIFO", status=3)


def test_a_recorded_file_that_became_a_fifo_is_reported_unread(tmp_path, capsys):
    import json

    (tmp_path / "manifest.json").write_text(json.dumps({
        "format": 1, "runs": [{"command": "enumerate"}], "files": {"design_space.json": {"run": 0, "sha256": "0"}}}))
    os.mkfifo(tmp_path / "design_space.json")
    refused(capsys, ["check", "--out", str(tmp_path)], "missing (design_space.json)", status=3)


def test_a_fifo_in_place_of_a_cached_library_is_not_opened(tmp_path):
    from platoon_smo.common.buildcache import load_verified

    lib = tmp_path / "libsimloop.so"
    os.mkfifo(lib)
    with deadline(10):
        got, why = load_verified(lib, "key")
    assert got is None and "FIFO" in why, why


def test_a_fifo_in_place_of_the_cached_loop_is_rebuilt(tmp_path, capsys):
    """The compiled loop of simulate: a FIFO put where the cache keeps it is replaced by a fresh build."""
    build = tmp_path / "build"
    argv = ["simulate", "--scenario", "healthy", "--t-end", "16", "--build-dir", str(build)]
    with deadline(600):
        assert main([*argv, "--out", str(tmp_path / "a")]) == 0
    libs = [p for p in build.rglob("*.so") if p.is_file()]
    assert libs, sorted(build.rglob("*"))
    for p in libs:
        side = [q for q in p.parent.iterdir() if q.name.startswith(p.name) and q != p]
        p.unlink()
        os.mkfifo(p)
        assert side  # the sidecar stays: only the library was replaced
    capsys.readouterr()
    with deadline(600):
        assert main([*argv, "--out", str(tmp_path / "b")]) == 0
    assert all(Path(p).is_file() for p in libs)  # rebuilt in place
    assert (tmp_path / "a" / "sim_healthy.json").read_bytes() == (tmp_path / "b" / "sim_healthy.json").read_bytes()
