"""Fuzzing as a habit: the harnesses of tests/fuzz run in every pytest run, in a short deterministic form.

fuzz_replay feeds bytes to smo_replay's reader (both modes) and checks its contract (exit 0, 1 or 2; a refusal
is one line naming a line number); fuzz_restore edits a valid checkpoint and checks that smo_restore refuses it
untouched or accepts a state that smo_update keeps valid.  Both are linked with the bundle's `make sanitize`
objects (-fsanitize=address,undefined) and driven by fuzz_main.c: the committed corpus, then seeded mutations
of it (deterministic: a finding reproduces from its seed and index).

Long form, by hand: ``SMO_FUZZ_RUNS=1000000 pytest -q tests/fuzz`` (mutations per harness; default 10000), or
with clang and its runtimes (Debian: clang, libclang-rt-14-dev) libFuzzer itself:
``make -C tests/fuzz BUNDLE=DIR fuzz SECONDS=600`` (tests/fuzz/README.md).
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

from platoon_smo.codegen.bundle import write_bundle
from platoon_smo.designer.numeric import numeric_design

HERE = Path(__file__).parent
#: mutations per harness; SMO_FUZZ_RUNS raises it for a long run by hand
RUNS = int(os.environ.get("SMO_FUZZ_RUNS", "10000"))
SEED = int(os.environ.get("SMO_FUZZ_SEED", "1"))
ENV = {"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=1", "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1",
       "PATH": os.environ.get("PATH", "/usr/bin:/bin")}

pytestmark = [pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None,
                                 reason="needs make and a C compiler"),
              pytest.mark.slow]  # the harnesses are the bundle built with the address and undefined sanitizers


def _sanitizers_work(tmp: Path) -> str:
    """'' if cc builds and runs a program with -fsanitize=address,undefined, else why not."""
    (tmp / "probe.c").write_text("int main(void) { return 0; }\n")
    exe = tmp / "probe"
    proc = subprocess.run(["cc", "-fsanitize=address,undefined", str(tmp / "probe.c"), "-o", str(exe)],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        return proc.stderr.strip()[:300]
    run = subprocess.run([str(exe)], capture_output=True, text=True, env=ENV)
    return "" if run.returncode == 0 else f"a sanitized program does not run: {run.stderr.strip()[:300]}"


@pytest.fixture(scope="module")
def harnesses(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz")
    why = _sanitizers_work(d)
    if why:
        pytest.skip(f"the compiler cannot build with -fsanitize=address,undefined (make sanitize): {why}")
    write_bundle(numeric_design(), d, dt=1e-3, method="euler", example=False)  # the corpus is at dt = 0.001 s
    proc = subprocess.run(["make", "-s", "-C", str(HERE), f"BUNDLE={d}", "all"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return d / "fuzz"


def _run(exe: Path, corpus: str, cwd: Path):
    files = sorted(str(p) for p in (HERE / "corpus" / corpus).iterdir())
    proc = subprocess.run([str(exe), "--mutate", str(SEED), str(RUNS), *files], capture_output=True, text=True,
                          env=ENV | {"FUZZ_STATS": "1"}, cwd=cwd)
    assert proc.returncode == 0, (f"{exe.name} found a failure (seed {SEED}); its input is in {cwd}/fuzz-crash.bin; "
                                  f"reproduce with {exe.name} --mutate {SEED} N --write I FILE:\n"
                                  f"{proc.stdout[-1500:]}{proc.stderr[-3000:]}")
    assert "no finding" in proc.stdout
    return proc.stderr


def test_replay_reader_survives_seeded_mutations_of_the_corpus(harnesses, tmp_path):
    stats = _run(harnesses / "fuzz_replay", "replay", tmp_path)
    ok = int(stats.split("exit status 0: ")[1].split(",")[0])
    assert ok > 0, stats  # some mutated files are still read to the end: the replay itself is exercised


def test_restore_survives_seeded_edits_of_checkpoints(harnesses, tmp_path):
    stats = _run(harnesses / "fuzz_restore", "restore", tmp_path)
    accepted = int(stats.split("accepted ")[1].split(" ")[0])
    refused = int(stats.split("refused ")[1].split(",")[0])
    assert accepted > 0 and refused > 0, stats  # both sides of the validation are reached


def test_the_corpus_files_are_what_their_names_say(harnesses, tmp_path):
    """The replay corpus holds one file per refusal of the reader, and valid files it reads to the end."""
    replay = harnesses.parent / "smo_replay"
    subprocess.run(["make", "-s", "-C", str(harnesses.parent), "smo_replay"], check=True, capture_output=True)
    expect = {"valid.csv": 0, "bom.csv": 0, "reordered.csv": 0, "nan_gap.csv": 0, "crlf_blanks.csv": 0, "wrong_rate.csv": 2,
              "no_header.csv": 2, "renamed.csv": 2, "long_line.csv": 2, "nul.csv": 2, "header_only.csv": 2,
              "empty.csv": 2}
    assert sorted(p.name for p in (HERE / "corpus" / "replay").iterdir()) == sorted(expect)
    for name, code in expect.items():
        proc = subprocess.run([str(replay), str(HERE / "corpus" / "replay" / name)], capture_output=True, text=True)
        assert proc.returncode == code, (name, proc.stderr)
