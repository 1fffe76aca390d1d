"""Bad input never reaches a traceback: each case, and its neighbours.

Every case asserts the contract of the README: exit status 2, one line on stderr that names the
value and what was expected, and nothing written (the output directory is not created, or is left
byte for byte as it was, with no temporaries).
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from platoon_smo.cli import main
from platoon_smo.designer.params import default_params_path

BASE = default_params_path().read_text()


def status(argv) -> int:
    """main()'s exit status, also when argparse exits (SystemExit)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


def snapshot(d: Path) -> dict:
    """Every entry under d (hidden ones too) with its bytes; None for a missing directory."""
    if not os.path.lexists(d):
        return None
    return {p.relative_to(d).as_posix(): (p.read_bytes() if p.is_file() and not p.is_symlink() else None)
            for p in sorted(d.rglob("*"))}


def assert_refused(capsys, argv, needle: str, out: Path, before=None):
    rc = status(argv)
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2, (rc, err)
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert needle in lines[0], (needle, lines[0])
    assert snapshot(out) == before, "the refused run wrote something"


def params_file(tmp_path, old: str, new: str) -> Path:
    assert old in BASE, old
    p = tmp_path / "p.toml"
    p.write_text(BASE.replace(old, new, 1))
    return p


@pytest.fixture(autouse=True)
def _build_cache(build_root, monkeypatch):
    monkeypatch.setenv("PLATOON_SMO_BUILD", str(build_root))


# --- arguments whose consequences do not fit (sizes computed before anything is allocated) -----------

@pytest.mark.parametrize("argv, needle", [
    (["codegen", "--dt", "1e-8"], "1e-08"),  # was: MemoryError after allocating 15.6 GiB
    (["codegen", "--dt", "1e-300"], "1e-300"),
    (["codegen", "--dt", "2e-6"], "example recording"),  # 1.5e6 samples: over MAX_EXAMPLE_SAMPLES
    (["codegen", "--dt", "0.5"], "0.5"),
    (["codegen", "--dt", "nan"], "nan"),
    (["codegen", "--dt", "inf"], "inf"),
    (["codegen", "--dt=-1e-3"], "-1e-3"),  # argparse reads a bare -1e-3 as an option
    (["codegen", "--horizon", "1e308"], "1e+308"),  # was: exit 0 with null constants ("JSON ... nan")
    (["codegen", "--horizon", "2e6"], "2000000.0"),
    (["codegen", "--horizon", "nan"], "nan"),
    (["codegen", "--transient", "inf"], "inf"),
    (["codegen", "--epsilon", "nan"], "nan"),
    (["simulate", "--csv-every", "nan"], "nan"),  # was: ValueError traceback
    (["simulate", "--csv-every", "inf"], "inf"),
    (["simulate", "--csv-every", "-0.05"], "-0.05"),
    (["simulate", "--csv-every", "0"], "got 0.0"),
    (["simulate", "--csv-every", "1e-9"], "1e-09"),
    (["simulate", "--csv-every", "1e9"], "1000000000.0"),
    (["simulate", "--seed", str(2 ** 64 + 1)], str(2 ** 64 + 1)),  # was: silently seed 1
    (["simulate", "--seed", str(2 ** 63)], str(2 ** 63)),
    (["simulate", "--seed", "-1"], "got -1"),
    (["simulate", "--seed", str(2 ** 63 - 2), "--healthy-seeds", "5"], "beyond 2**63 - 1"),
    (["simulate", "--healthy-seeds", "1000"], "1000"),
    (["simulate", "--t-end", "inf"], "inf"),
    (["simulate", "--t-end", "-5"], "got -5.0"),
    (["simulate", "--t-end", "1e308"], "1e+308"),
    (["simulate", "--vehicles", "1"], "got 1"),
    (["simulate", "--vehicles", "3", "--link", "0"], "got 0"),
    (["attack", "--class", "stealthy", "--threshold-fraction", "nan", "--no-resim"], "nan"),
    (["attack", "--class", "stealthy", "--window", "1e308", "--step", "1e-300", "--no-resim"], "program steps"),
    (["attack", "--class", "all", "--no-resim", "--start", "1e9"], "1e+09"),  # was: 298 GiB allocation
    (["attack", "--class", "quantifiable", "--start", "1e5"], "re-simulation"),  # 1e9 C-loop samples
    (["attack", "--class", "stealthy", "--start", "nan", "--no-resim"], "nan"),
    (["attack", "--class", "stealthy", "--window", "inf", "--no-resim"], "inf"),
    (["attack", "--class", "stealthy", "--step", "0", "--no-resim"], "0.0"),
])
def test_argument_is_refused_before_computing(tmp_path, capsys, argv, needle):
    out = tmp_path / "out"
    assert_refused(capsys, [*argv, "--out", str(out)], needle, out)


# --- the output location: checked before computing ------------------------------------------------------

def _out_cases(tmp_path: Path):
    f = tmp_path / "a_file"
    f.write_text("keep me")
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    os.mkfifo(tmp_path / "fifo")
    return {
        "under a file": (str(f / "sub"), "which is a regular file"),
        "an existing file": (str(f), "an existing regular file"),
        "a FIFO": (str(tmp_path / "fifo"), "an existing FIFO"),
        "in /proc": ("/proc/platoon-smo-test", "/proc"),
        "in /sys": ("/sys/platoon-smo-test", "/sys"),
        "a dangling symlink": (str(tmp_path / "dangling"), "dangling symlink"),
        "under a dangling symlink": (str(tmp_path / "dangling" / "x"), "dangling symlink"),
        "empty": ("", "got ''"),
        "blank": ("  ", "got '  '"),
        "/dev/null": ("/dev/null", "an existing character device"),
        "a name too long": (str(tmp_path / ("x" * 300)), "File name too long"),
    }


@pytest.mark.parametrize("case", ["under a file", "an existing file", "a FIFO", "in /proc", "in /sys",
                                  "a dangling symlink", "under a dangling symlink", "empty", "blank", "/dev/null",
                                  "a name too long"])
@pytest.mark.parametrize("command", [["enumerate"], ["codegen"], ["simulate", "--scenario", "healthy"],
                                     ["attack", "--class", "stealthy", "--no-resim"], ["report"]])
def test_bad_out_is_refused_before_computing(tmp_path, capsys, monkeypatch, case, command):
    monkeypatch.chdir(tmp_path)  # --out '' must not write into the working directory
    value, needle = _out_cases(tmp_path)[case]
    before = snapshot(tmp_path)
    assert_refused(capsys, [*command, "--out", value], needle, tmp_path, before)


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root writes into read-only directories")
def test_read_only_out_is_refused(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        assert_refused(capsys, ["enumerate", "--out", str(ro / "r")], "not writable", ro, {})
    finally:
        ro.chmod(stat.S_IRWXU)


@pytest.mark.parametrize("command, name, kind, needle", [
    (["enumerate"], "design_space.json", "dir", "'design_space.json' but"),  # was: wrote the .md first
    (["verify"], "claims.md", "dir", "'claims.md' but"),
    (["codegen"], "smo_bundle", "file", "directory 'smo_bundle/'"),  # was: traceback after computing
    (["codegen"], "codegen.json", "dir", "'codegen.json' but"),
    (["simulate", "--scenario", "healthy"], "sim_healthy.csv", "dir", "'sim_healthy.csv' but"),
    (["attack", "--class", "stealthy", "--no-resim"], "attack_stealthy.md", "dir", "'attack_stealthy.md' but"),
    (["report"], "fig_eoi.png", "dir", "'fig_eoi.png' but"),
    (["report"], "manifest.json", "dir", "'manifest.json' but"),
])
def test_output_name_of_the_wrong_kind_is_refused_before_computing(tmp_path, capsys, command, name, kind, needle):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("keep")
    if kind == "dir":
        (out / name).mkdir()
        (out / name / "inside").write_text("x")
    else:
        (out / name).write_text("a file")
    before = snapshot(out)
    assert_refused(capsys, [*command, "--out", str(out)], needle, out, before)


def test_build_dir_is_checked(tmp_path, capsys):
    f = tmp_path / "a_file"
    f.write_text("x")
    out = tmp_path / "out"
    assert_refused(capsys, ["simulate", "--build-dir", str(f), "--out", str(out)], "--build-dir", out)
    assert_refused(capsys, ["simulate", "--build-dir", str(f / "x"), "--out", str(out)], "which is a regular file", out)
    assert_refused(capsys, ["simulate", "--build-dir", "/proc/x", "--out", str(out)], "/proc", out)


# --- the parameter file: a regular file of bounded size, read without blocking -----------------------

def test_params_that_are_not_a_small_regular_file(tmp_path, capsys):
    out = tmp_path / "out"
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)  # was: hangs
    big = tmp_path / "big.toml"
    big.write_bytes(b"#" * ((1 << 20) + 1))
    (tmp_path / "loop1").symlink_to(tmp_path / "loop2")
    (tmp_path / "loop2").symlink_to(tmp_path / "loop1")
    cases = [("/dev/zero", "character device"),  # was: MemoryError after 42 s
             (str(tmp_path / "loop1"), "Too many levels of symbolic links"),
             (str(fifo), "FIFO"), (str(tmp_path), "a directory"), (str(big), "more than the limit 1048576"),
             (str(tmp_path / "missing.toml"), "cannot read parameter file")]
    for path, needle in cases:
        for command in (["enumerate"], ["codegen"], ["report"]):
            assert_refused(capsys, [*command, "--params", path, "--out", str(out)], needle, out)


@pytest.mark.parametrize("old, new, needle", [
    ("kp = 0.2", "kp = 1e300", "[controller].kp must be in [1e-06, 1000]"),  # was: exit 0, 29,998 NaN rows
    ("kd = 0.7", "kd = 1e300", "[controller].kd must be in"),
    ("tau = 0.1 ", "tau = 1e-300 ", "[vehicle].tau must be in [0.001, 100]"),  # was: LinAlgError
    ("tau_prev = 0.1", "tau_prev = 1e300", "[vehicle].tau_prev must be in"),
    ("dt = 1e-4", "dt = 1e-300", "[simulation].dt must be in [1e-06, 0.1]"),  # was: MemoryError
    ("dt = 1e-4", "dt = 1e-8", "got 1e-08"),
    ("t_end = 60.0", "t_end = 1e300", "[simulation].t_end must be in"),
    ("seed = 1 ", f"seed = {2 ** 64 + 1} ", f"got {2 ** 64 + 1}"),
    ("seed = 1 ", f"seed = {2 ** 63} ", "[simulation].seed must be an integer in [0, 2**63)"),
    ("p = -11.45", "p = -1e300", "[initial].p must be in"),
    ("rho = [11.5, 11.0, 11.0, 11.0]", "rho = [11.5, 1e300, 11.0, 11.0]", "[observer].rho[1] must be in"),
    ("a_fil = [-5.0, -5.0, -5.0, -5.0]", "a_fil = [-5.0, -5.0, -1e300, -5.0]", "[observer].a_fil[2] must be in"),
    ("zeta_bar = [0.15, 0.3, 0.03, 0.15]", "zeta_bar = [0.15, 0.3, 0.03, 1e300]", "[bounds].zeta_bar[3] must be in"),
    ("boundary_layer = 0.0", "boundary_layer = 1e300", "[simulation].boundary_layer must be in"),
    # every value in range, but the fixed step cannot integrate the driveline pole 1/tau = 100 /s
    ("tau = 0.1 ", "tau = 0.01 ", "too large for the pole 100 1/s of [vehicle].tau"),
])
def test_parameter_values_whose_consequences_blow_up(tmp_path, capsys, old, new, needle):
    text = params_file(tmp_path, old, new)
    if "pole 100" in needle:
        text.write_text(text.read_text().replace("dt = 1e-4", "dt = 0.05", 1))
    out = tmp_path / "out"
    for command in (["enumerate"], ["codegen"], ["simulate", "--scenario", "healthy"]):
        assert_refused(capsys, [*command, "--params", str(text), "--out", str(out)], needle, out)


def test_params_dt_made_unstable_by_the_cli(tmp_path, capsys):
    """--dt and --method override the file's step: the stability rule applies to them too."""
    p = params_file(tmp_path, "tau = 0.1 ", "tau = 0.01 ")
    out = tmp_path / "out"
    assert_refused(capsys, ["codegen", "--params", str(p), "--dt", "0.05", "--method", "euler", "--out", str(out)],
                   "euler is unstable", out)


# --- the default output directory ---------------------------------------------------------------------

def test_bare_command_does_not_overwrite_reports(tmp_path, capsys, monkeypatch):
    """Without --out, ./reports that holds results is replaced only by `report` (or with --force)."""
    monkeypatch.chdir(tmp_path)
    reports = tmp_path / "reports"
    reports.mkdir()
    (reports / "design_space.md").write_text("committed")
    before = snapshot(reports)
    for argv in (["enumerate"], ["codegen"], ["simulate"], ["attack", "--class", "all"], ["verify"]):
        assert_refused(capsys, argv, "--out DIR, or --force", reports, before)


@pytest.mark.slow
def test_bare_command_with_force_writes_reports(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "reports").mkdir()
    (tmp_path / "reports" / "old.txt").write_text("x")
    assert main(["enumerate", "--force"]) == 0
    assert (tmp_path / "reports" / "design_space.json").is_file()


def test_bare_command_writes_an_empty_or_missing_reports(tmp_path, monkeypatch):
    from platoon_smo.cli import _resolve_out, build_parser

    monkeypatch.chdir(tmp_path)
    args = build_parser({"enumerate"}).parse_args(["enumerate"])
    _resolve_out(args)  # no ./reports: allowed
    assert args.out == Path("reports")
    (tmp_path / "reports").mkdir()
    (tmp_path / "reports" / ".hidden").write_text("x")  # only hidden entries: still empty
    args = build_parser({"enumerate"}).parse_args(["enumerate"])
    _resolve_out(args)
    args = build_parser({"report"}).parse_args(["report"])
    (tmp_path / "reports" / "README.md").write_text("x")
    _resolve_out(args)  # report is the writer of reports/
    args = build_parser({"check"}).parse_args(["check"])
    _resolve_out(args)  # check writes nothing


def test_out_that_cannot_be_written_fails_before_computing_and_leaves_nothing(tmp_path, capsys, monkeypatch):
    """A read-only file system (simulated: root ignores permissions) is found when the run stages its outputs,
    before anything is computed; the directories the run created for --out are removed again."""
    import errno
    import tempfile

    from platoon_smo.common import outputs

    real = tempfile.mkdtemp

    def read_only(*a, dir=None, **kw):
        if dir is not None and Path(dir).is_relative_to(tmp_path / "new"):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS))
        return real(*a, dir=dir, **kw)

    monkeypatch.setattr(outputs.tempfile, "mkdtemp", read_only)
    assert_refused(capsys, ["enumerate", "--out", str(tmp_path / "new" / "out")], "Read-only file system",
                   tmp_path / "new")
