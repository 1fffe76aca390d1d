"""smo_replay validates its input: columns by name, the t step against the bundle's dt, and the reader's
limits (line length, NUL bytes, a header), each refused with one line naming the line number (exit 2).

The bundle's example recording is the healthy input; every case edits it.  dt and the column names are read
from the bundle (design.json), never written here.
"""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest

from platoon_smo.designer.numeric import numeric_design

pytestmark = pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None,
                                reason="needs make and a C compiler")


@pytest.fixture(scope="module")
def bundle(tmp_path_factory, built_bundle):
    d = tmp_path_factory.mktemp("replay")
    built_bundle(d, numeric_design(), ["smo_replay"], dt=1e-3, method="euler", example=True)
    return d


@pytest.fixture(scope="module")
def example(bundle):
    """(header names, rows as text fields, dt) of the example recording."""
    lines = (bundle / "example_input.csv").read_text().splitlines()
    rows = [ln.split(",") for ln in lines[1:801]]  # 0.8 s: past the initial window and hold
    return lines[0].split(","), rows, json.loads((bundle / "design.json").read_text())["dt"]


def _write(path, header, rows, newline="\n"):
    text = newline.join([",".join(header)] + [",".join(r) for r in rows]) + newline
    path.write_bytes(text.encode())
    return path


def _replay(bundle, path, *args):
    return subprocess.run([str(bundle / "smo_replay"), *args, str(path)], capture_output=True)


def _refused(proc, line: int, *words):
    err = proc.stderr.decode()
    assert proc.returncode == 2, (proc.returncode, err, proc.stdout.decode()[-500:])
    assert err.count("\n") == 1 and f"line {line}:" in err, err
    for w in words:
        assert w in err, err
    assert "samples:" not in proc.stdout.decode()  # nothing replayed
    return err


def test_expected_columns_come_from_the_bundle(bundle, example):
    header, _, _ = example
    y_names = json.loads((bundle / "design.json").read_text())["design"]["y_tilde"]
    assert header == ["t", "u_prev", "u", *y_names]


def test_the_example_replays(bundle, example, tmp_path):
    header, rows, _ = example
    proc = _replay(bundle, _write(tmp_path / "ok.csv", header, rows))
    assert proc.returncode == 0, proc.stderr.decode()
    assert f"samples: {len(rows)} " in proc.stdout.decode()


def test_reordered_columns_with_their_names_give_the_same_replay(bundle, example, tmp_path):
    header, rows, _ = example
    perm = [0, 1, 2, 5, 6, 3, 4]  # t,u_prev,u,v,a,gap,rel_speed: the order that gave a false z_v alarm
    same = _replay(bundle, _write(tmp_path / "a.csv", header, rows))
    moved = _replay(bundle, _write(tmp_path / "b.csv", [header[i] for i in perm], [[r[i] for i in perm] for r in rows]))
    assert moved.returncode == 0 and moved.stdout == same.stdout
    shuffled = list(np.random.default_rng(1).permutation(len(header)))
    other = _replay(bundle, _write(tmp_path / "c.csv", [header[i] for i in shuffled],
                                   [[r[i] for i in shuffled] for r in rows]))
    assert other.returncode == 0 and other.stdout == same.stdout


@pytest.mark.parametrize("old, new", [("gap", "radar_range"), ("v", "speed"), ("t", "time")])
def test_a_renamed_column_is_refused(bundle, example, tmp_path, old, new):
    header, rows, _ = example
    renamed = [new if h == old else h for h in header]
    _refused(_replay(bundle, _write(tmp_path / "r.csv", renamed, rows)), 1, f"unknown column '{new}'",
             ",".join(header))


def test_reordered_columns_without_names_are_refused(bundle, example, tmp_path):
    header, rows, _ = example
    perm = [0, 1, 2, 5, 6, 3, 4]
    data = [[r[i] for i in perm] for r in rows]
    # no header at all: the first row is data
    p = tmp_path / "noheader.csv"
    p.write_text("\n".join(",".join(r) for r in data) + "\n")
    _refused(_replay(bundle, p), 1, "no header", ",".join(header))
    # positional names
    _refused(_replay(bundle, _write(tmp_path / "cols.csv", [f"c{i}" for i in range(len(header))], data)), 1,
             "unknown column 'c0'")


def test_a_missing_header_no_longer_loses_the_first_row(bundle, example, tmp_path):
    header, rows, _ = example
    p = tmp_path / "h.csv"
    p.write_text("\n".join(",".join(r) for r in rows) + "\n")
    _refused(_replay(bundle, p), 1, "no header")


def test_missing_and_duplicated_columns_are_refused(bundle, example, tmp_path):
    header, rows, _ = example
    _refused(_replay(bundle, _write(tmp_path / "m.csv", header[:-1], [r[:-1] for r in rows])), 1,
             f"no column '{header[-1]}'")
    dup = header[:-1] + [header[1]]
    _refused(_replay(bundle, _write(tmp_path / "d.csv", dup, rows)), 1, f"column '{header[1]}' appears twice")


@pytest.mark.parametrize("factor", [100.0, 10.0, 0.5, 1.02])
def test_a_file_at_another_rate_is_refused_naming_detect(bundle, example, tmp_path, factor):
    """A 100 Hz file fed to a faster bundle was read as a short drive; now the second row's t step is refused."""
    header, rows, dt = example
    resampled = [[repr(k * dt * factor)] + r[1:] for k, r in enumerate(rows)]
    err = _refused(_replay(bundle, _write(tmp_path / "rate.csv", header, resampled)), 3, "platoon-smo detect",
                   f"dt = {dt:g} s", "1 %")
    assert f"{dt * factor:.9g}"[:5] in err


def test_a_step_within_the_stated_tolerance_is_accepted(bundle, example, tmp_path):
    header, rows, dt = example
    jitter = np.random.default_rng(2).uniform(-0.0045, 0.0045, len(rows)) * dt  # each stamp off by < 0.45 % of dt,
    jitter[0] = 0.0  # so each step is within 0.9 % of dt
    t = np.arange(len(rows)) * dt + jitter
    shifted = [[repr(float(t[k]) + 5.0)] + r[1:] for k, r in enumerate(rows)]  # and t need not start at 0
    proc = _replay(bundle, _write(tmp_path / "j.csv", header, shifted))
    assert proc.returncode == 0, proc.stderr.decode()
    assert "t=5.0" in proc.stdout.decode()  # events are reported at the file's t


@pytest.mark.parametrize("factor, line", [(1.0099, 4), (1.0006, 19), (0.9994, 19)])
def test_a_log_whose_steps_pass_but_whose_times_drift_is_refused_naming_detect(bundle, example, tmp_path, factor,
                                                                                line):
    """Every step of 1.0099 dt is within 1 % of dt, but 2000 such rows span 0.2019 s while the observer runs
    0.2 s.  The k-th row after the first must be within the same 1 % of dt of t_first + k dt: the first row past
    it (k = 2 at 1.0099 dt; k = 17 at 1.0006 dt, 0.0102 dt off) is refused."""
    header, rows, dt = example
    drifting = [[repr(5.0 + k * dt * factor)] + r[1:] for k, r in enumerate(rows)]
    err = _refused(_replay(bundle, _write(tmp_path / "drift.csv", header, drifting)), line, "platoon-smo detect",
                   f"+ {line - 2} dt", f"dt = {dt:g} s", "1 %")
    assert "steps by" not in err  # each step is within the tolerance: the drift is what is refused


@pytest.mark.parametrize("edit, line", [("drop", 401), ("repeat", 401), ("swap", 401), ("nan_t", 401)])
def test_missing_repeated_or_unordered_rows_are_refused(bundle, example, tmp_path, edit, line):
    header, rows, _ = example
    rows = [list(r) for r in rows]
    k = line - 2  # row index of file line `line`
    if edit == "drop":
        del rows[k]
    elif edit == "repeat":
        rows.insert(k, list(rows[k - 1]))
    elif edit == "swap":
        rows[k - 1], rows[k] = rows[k], rows[k - 1]
        line -= 1
    else:
        rows[k][0] = "nan"
    _refused(_replay(bundle, _write(tmp_path / "e.csv", header, rows)), line)


def test_a_long_line_is_refused_instead_of_split_into_two_samples(bundle, example, tmp_path):
    header, rows, _ = example
    text = [",".join(header)] + [",".join(r) for r in rows]
    fits = text[10] + " " * (4095 - len(text[10]))  # 4095 bytes and the newline: the longest line accepted
    p = tmp_path / "fits.csv"
    p.write_text("\n".join(text[:10] + [fits] + text[11:]) + "\n")
    assert _replay(bundle, p).returncode == 0
    long = text[10] + " " * (4096 - len(text[10]))
    p.write_text("\n".join(text[:10] + [long] + text[11:]) + "\n")
    _refused(_replay(bundle, p), 11, "longer than 4095 bytes")
    # the case that split: a row, 4000 blanks, and a second row's fields on the same line
    p.write_text("\n".join(text[:10] + [text[10] + " " * 4000 + "," + text[11]] + text[12:]) + "\n")
    _refused(_replay(bundle, p), 11, "longer than")


def test_a_nul_byte_is_refused_instead_of_truncating_the_line(bundle, example, tmp_path):
    header, rows, _ = example
    text = [",".join(header)] + [",".join(r) for r in rows]
    raw = "\n".join(text).encode() + b"\n"
    i = raw.index(text[20].encode()) + len(text[20].split(",")[0]) + 3
    p = tmp_path / "nul.csv"
    p.write_bytes(raw[:i] + b"\0" + raw[i:])
    _refused(_replay(bundle, p), 21, "NUL byte")


def test_crlf_line_endings_and_blanks_around_fields_are_accepted(bundle, example, tmp_path):
    header, rows, _ = example
    same = _replay(bundle, _write(tmp_path / "a.csv", header, rows))
    crlf = _replay(bundle, _write(tmp_path / "b.csv", [f" {h} " for h in header], [[f" {x}" for x in r] for r in rows],
                                  newline="\r\n"))
    assert crlf.returncode == 0 and crlf.stdout == same.stdout


def test_a_utf8_byte_order_mark_before_the_header_is_ignored(bundle, example, tmp_path):
    header, rows, _ = example
    same = _replay(bundle, _write(tmp_path / "a.csv", header, rows))
    p = _write(tmp_path / "bom.csv", header, rows)
    p.write_bytes(b"\xef\xbb\xbf" + p.read_bytes())
    bom = _replay(bundle, p)
    assert bom.returncode == 0 and bom.stdout == same.stdout


def test_an_empty_file_and_a_header_alone_are_refused(bundle, example, tmp_path):
    header, _, _ = example
    p = tmp_path / "empty.csv"
    p.write_text("")
    proc = _replay(bundle, p)
    assert proc.returncode == 2 and "empty" in proc.stderr.decode()
    p.write_text(",".join(header) + "\n")
    proc = _replay(bundle, p)
    assert proc.returncode == 2 and "no usable data rows" in proc.stderr.decode()


def _u_limits(bundle):
    cfg = json.loads((bundle / "design.json").read_text())["default_config"]
    return cfg["u_lo"], cfg["u_hi"]


@pytest.mark.parametrize("raw", [False, True])
def test_the_replay_starts_at_the_first_row_whose_inputs_u_are_usable_too(bundle, example, tmp_path, raw):
    """Rows whose y~ is plausible but whose u_a is NaN or outside the bundle's u limits are not a start: the
    observer starts at the first row that smo_update would use (u_a and y~ usable), so the replay from there is
    that of the file without those rows, and no trust point is reported at a row the policy rejects."""
    header, rows, dt = example
    lo, hi = _u_limits(bundle)
    rows = [list(r) for r in rows]
    rows[0][1] = "nan"                 # u_prev missing
    rows[1][2] = repr(hi[1] * 2 + 1)   # u beyond u_hi
    rows[2][1] = repr(lo[0] * 2 - 1)   # u_prev below u_lo
    extra = ["--raw"] if raw else []
    bad = _replay(bundle, _write(tmp_path / "bad_u.csv", header, rows), *extra)
    cut = _replay(bundle, _write(tmp_path / "cut.csv", header, rows[3:]), *extra)
    out, ref = bad.stdout.decode(), cut.stdout.decode()
    assert bad.returncode == 0 and cut.returncode == 0, bad.stderr.decode() + cut.stderr.decode()
    events = [ln for ln in out.splitlines() if ln.startswith(("t=", "final estimate"))]
    assert events == [ln for ln in ref.splitlines() if ln.startswith(("t=", "final estimate"))]
    assert f"samples: {len(rows) - 3} " in out and "unusable samples: 3;" in out and "trust points: 1;" in out
    if not raw:
        assert events[0] == f"t={float(rows[3][0]):.6f}  trust point (start)", events[:3]


def test_a_lost_u_prev_after_the_start_is_predicted(bundle, example, tmp_path):
    """After the start a NaN u_prev is a lost message: predicted by the last one (cfg.n_bridge), no gap."""
    header, rows, _ = example
    rows = [list(r) for r in rows]
    rows[10][1] = "nan"
    out = _replay(bundle, _write(tmp_path / "lost.csv", header, rows)).stdout.decode()
    assert "gap of" not in out and "unusable samples: 0;" in out and "bridged u_prev samples: 1;" in out


def test_an_unusable_u_after_the_start_goes_to_the_fault_policy(bundle, example, tmp_path):
    """After the start a NaN own u is a sample smo_update bridges: a gap of one sample, then a trust point."""
    header, rows, _ = example
    rows = [list(r) for r in rows]
    rows[10][2] = "nan"
    out = _replay(bundle, _write(tmp_path / "later.csv", header, rows)).stdout.decode()
    assert f"t={float(rows[11][0]):.6f}  gap of 1 unusable sample ended" in out
    assert f"t={float(rows[11][0]):.6f}  trust point: re-initialised from this sample" in out
    assert f"samples: {len(rows)} " in out and "unusable samples: 1;" in out and "trust points: 2;" in out
