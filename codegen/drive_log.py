"""A recorded drive as the bundle's input: read the log, map its columns, convert units, resample at dt.

A car's log has its own column names and units, and each sensor its own clock and rate: the radar
(gap, rel_speed) at ~20 Hz, the CAN bus (v, a, u) at ~100 Hz, the V2V messages (u_prev) at ~10 Hz with
lost packets.  The bundle wants one sample of every input every dt (``smo_update``, 10 kHz for Table 1).
This module

1. reads a CSV (or, with pyarrow, Parquet) log (:func:`read_log`) and maps its columns to the bundle's
   inputs by a :class:`ColumnMap` (flags or a small TOML, :func:`load_column_map`), converting each to SI
   (:data:`UNITS`: km/h, cm, g, ms, ...; an unknown unit is refused);
2. checks each sensor's time stamps (:func:`sensor_streams`): time that runs backwards is refused (or,
   with ``out_of_order = "drop"``, an older stamp than the last one kept is dropped, as a receiver drops a
   late message), duplicated stamps keep the last row, jitter and dropouts are measured;
3. resamples each channel to the grid t_k = t_0 + k dt by sample-and-hold (:func:`resample`), tracking the
   age of the value held: a value older than its channel's timeout is *missing* and is passed as NaN, which
   is how the bundle's README says to pass a missing value (``smo_update`` bridges it by its fault policy).

The default timeouts are :data:`TIMEOUT_PERIODS` periods of each sensor's typical rate (:data:`TYPICAL_RATE`).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from platoon_smo.common.errors import ParameterError

__all__ = ["INPUTS", "KIND", "UNITS", "TYPICAL_RATE", "TIMEOUT_PERIODS", "JITTER_FLAG", "MAX_LOG_BYTES",
           "ChannelSpec", "ColumnMap", "load_column_map", "column_map", "read_log", "LogColumns", "Stream",
           "sensor_streams",
           "Resampled", "resample", "parse_unit"]

#: the bundle's inputs a log may carry: the measurements y~ of the two-car model and u_a = [u_prev, u]
INPUTS = ("gap", "rel_speed", "v", "a", "u_prev", "u")
#: physical kind of each input (and of the time columns)
KIND = {"gap": "length", "rel_speed": "speed", "v": "speed", "a": "acceleration", "u_prev": "acceleration",
        "u": "acceleration", "time": "time"}
#: accepted units per kind and their factor to SI (m, m/s, m/s^2, s); g is the standard gravity 9.80665 m/s^2
UNITS = {
    "length": {"m": 1.0, "cm": 0.01, "mm": 0.001, "km": 1000.0, "ft": 0.3048},
    "speed": {"m/s": 1.0, "km/h": 1 / 3.6, "kph": 1 / 3.6, "cm/s": 0.01, "mph": 0.44704, "ft/s": 0.3048},
    "acceleration": {"m/s^2": 1.0, "m/s2": 1.0, "g": 9.80665, "cm/s^2": 0.01, "ft/s^2": 0.3048},
    "time": {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9},
}
#: typical rate [Hz] of each input's source in a car: radar 20 Hz, CAN 100 Hz, V2V (ETSI CAM / CACC) 10 Hz
TYPICAL_RATE = {"gap": 20.0, "rel_speed": 20.0, "v": 100.0, "a": 100.0, "u": 100.0, "u_prev": 10.0}
#: default timeout of a channel: this many periods of its typical rate (two lost messages in a row are bridged)
TIMEOUT_PERIODS = 3
#: jitter is flagged when the rms deviation of a sensor's regular intervals exceeds this fraction of its period
JITTER_FLAG = 0.1
#: largest log read (a 1 h drive of 6 channels at 100 Hz as CSV is ~40 MB)
MAX_LOG_BYTES = 512 << 20
#: how an out-of-order stamp is handled: refused (exit 2), or the sample dropped
OUT_OF_ORDER = ("refuse", "drop")


def parse_unit(unit: str, kind: str, what: str) -> float:
    """The factor to SI of ``unit`` for a quantity of ``kind``.

    Raises
    ------
    ParameterError
        The unit is not one of :data:`UNITS` for that kind (the message lists them).

    >>> parse_unit("km/h", "speed", "v")
    0.2777777777777778
    """
    table = UNITS[kind]
    u = str(unit).strip()
    if u not in table:
        article = "an" if kind[0] in "aeiou" else "a"
        raise ParameterError(f"{what}: unknown unit {unit!r} for {article} {kind}; expected one of {list(table)}")
    return table[u]


@dataclass(frozen=True)
class ChannelSpec:
    """Where one input of the bundle is in the log."""

    name: str  #: the input (:data:`INPUTS`)
    column: str  #: its column in the log
    unit: str  #: the column's unit (:data:`UNITS`)
    time: str  #: the column of its time stamps
    timeout: float  #: a held value older than this [s] is missing

    @property
    def factor(self) -> float:
        """Factor of the column's unit to SI."""
        return UNITS[KIND[self.name]][self.unit]


@dataclass(frozen=True)
class ColumnMap:
    """Which column of the log is which input, in which unit, stamped by which time column."""

    channels: dict[str, ChannelSpec]
    time_unit: str = "s"
    out_of_order: str = "refuse"
    source: str = "defaults"  #: where the map came from (a TOML file, flags, defaults)

    def to_json(self) -> dict:
        """The map as written into detect.json."""
        return {"source": self.source, "time_unit": self.time_unit, "out_of_order": self.out_of_order,
                "channels": {n: {"column": c.column, "unit": c.unit, "time": c.time, "timeout_s": c.timeout}
                             for n, c in self.channels.items()}}


_KEYS = {"column", "unit", "time", "timeout"}
_TOP = {"time", "time_unit", "out_of_order"}


def _number(v, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        raise ParameterError(f"{what} must be a finite number of seconds > 0; got {v!r}")
    return float(v)


def column_map(entries: dict | None = None, time=None, time_unit: str | None = None,
               out_of_order: str | None = None, source: str = "defaults", needed=INPUTS) -> ColumnMap:
    """Build and check a :class:`ColumnMap`.

    Parameters
    ----------
    entries : {input: {"column", "unit", "time", "timeout"}} (every key optional: the column defaults to the
        input's name, the unit to SI, the time to the shared time column, the timeout to
        :data:`TIMEOUT_PERIODS` periods of :data:`TYPICAL_RATE`)
    time : the shared time column (default ``"t"``)
    time_unit : unit of every time column (default s)
    out_of_order : "refuse" (default) or "drop"
    needed : the inputs the bundle takes (others in ``entries`` are refused)

    Raises
    ------
    ParameterError
        An unknown input or key, an unknown unit, a timeout that is not a positive number.
    """
    entries = dict(entries or {})
    for name in entries:
        if name not in INPUTS:
            raise ParameterError(f"column map: unknown input {name!r}; expected some of {list(INPUTS)}")
        if name not in needed:
            raise ParameterError(f"column map: input {name!r} is not read by this bundle (it takes "
                                 f"{list(needed)}); leave it out")
    shared = "t" if time is None else str(time)
    tu = "s" if time_unit is None else str(time_unit)
    parse_unit(tu, "time", "time_unit")
    ooo = "refuse" if out_of_order is None else str(out_of_order)
    if ooo not in OUT_OF_ORDER:
        raise ParameterError(f"out_of_order must be one of {list(OUT_OF_ORDER)}; got {out_of_order!r}")
    chans = {}
    for name in needed:
        e = entries.get(name, {})
        bad = set(e) - _KEYS
        if bad:
            raise ParameterError(f"column map: unknown key {sorted(bad)[0]!r} for {name}; expected some of "
                                 f"{sorted(_KEYS)}")
        si = next(iter(UNITS[KIND[name]]))
        unit = str(e.get("unit", si))
        parse_unit(unit, KIND[name], f"{name} (column {e.get('column', name)!r})")
        timeout = (_number(e["timeout"], f"timeout of {name}") if e.get("timeout") is not None
                   else TIMEOUT_PERIODS / TYPICAL_RATE[name])
        chans[name] = ChannelSpec(name, str(e.get("column", name)), unit, str(e.get("time") or shared), timeout)
    return ColumnMap(chans, tu, ooo, source)


def load_column_map(path, needed=INPUTS) -> tuple[dict, dict]:
    """(entries, top-level settings) of a column-map TOML, checked for unknown keys.

    The file has one table per input and, optionally, the shared ``time`` column, ``time_unit`` and
    ``out_of_order`` at the top::

        time_unit = "ms"
        [gap]
        column = "radar_range"
        unit = "cm"
        time = "t_radar"

    Raises
    ------
    ParameterError
        An unreadable or malformed file, an unknown key or input.
    """
    from platoon_smo.common.validate import read_toml_file

    doc = read_toml_file(path, "column map")  # bounded size and nesting, one-line errors
    entries, top = {}, {}
    for k, v in doc.items():
        if isinstance(v, dict):
            entries[k] = v
        elif k in _TOP:
            top[k] = v
        else:
            raise ParameterError(f"column map {str(path)!r}: unknown key {k!r}; expected a table per input "
                                 f"({list(INPUTS)}) or one of {sorted(_TOP)}")
    return entries, top


class LogColumns(dict):
    """The columns of a log by name (float arrays; None for a non-numeric Parquet column), and which cells read
    as NaN from a value: ``nan_cells[column]`` marks the ``nan`` cells of a CSV and the NaN values of Parquet
    (a bool array, for the columns that have any), apart from the empty cells and Parquet nulls, which are
    NaN too but hold no value (an absent sample)."""

    def __init__(self, cols: dict, nan_cells: dict | None = None):
        super().__init__(cols)
        self.nan_cells = dict(nan_cells or {})


def read_log(path) -> LogColumns:
    """The columns of a CSV or Parquet log as float arrays (an empty cell, a null or ``nan``: NaN, no sample;
    ``inf``/``-inf`` as float() reads them).  Which NaN came from a ``nan`` cell is kept apart
    (:class:`LogColumns`), so that :func:`sensor_streams` counts the non-finite cells separately from the
    absent ones.

    Raises
    ------
    ParameterError
        An unreadable file, a CSV without a header or with a non-numeric cell (named by row and column),
        a Parquet file without pyarrow installed.
    """
    from platoon_smo.common.validate import read_input_file

    p = Path(path)
    if p.suffix.lower() in (".parquet", ".pq"):
        return _read_parquet(p)
    data = read_input_file(p, "log", MAX_LOG_BYTES)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ParameterError(f"log {str(p)!r} is not UTF-8 text (a CSV with a header line): {exc}") from None
    reader = csv.reader(io.StringIO(text))
    try:
        return _csv_columns(p, reader)
    except csv.Error as exc:  # a field over csv.field_size_limit(), an unterminated quote: named by line
        raise ParameterError(f"log {str(p)!r} line {reader.line_num}: not a CSV this reader takes ({exc})") from None


def _cell_number(cell: str) -> float:
    """A CSV cell as a float: a decimal or ``nan``/``inf`` as float() reads them, but no ``1_0`` (float() takes
    Python's digit separators, a log does not mean them)."""
    if "_" in cell:
        raise ValueError(cell)
    return float(cell)


def _csv_columns(p: Path, rows) -> dict[str, np.ndarray]:
    """The header and the numeric columns of a CSV reader (see :func:`read_log`)."""
    header = next(rows, None)
    if not header or not any(h.strip() for h in header):
        raise ParameterError(f"log {str(p)!r} is empty: expected a header line naming the columns")
    names = [h.strip() for h in header]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ParameterError(f"log {str(p)!r}: the header names column {dup[0]!r} twice")
    cols: list[list[float]] = [[] for _ in names]
    nan_at: list[list[int]] = [[] for _ in names]  # per column, the rows of its cells that read as nan
    for i, row in enumerate(rows, start=2):
        if not row:
            continue
        if len(row) != len(names):
            raise ParameterError(f"log {str(p)!r} line {i}: {len(row)} fields, the header has {len(names)}")
        for j, cell in enumerate(row):
            c = cell.strip()
            if c == "":
                cols[j].append(math.nan)
                continue
            try:
                x = _cell_number(c)
            except ValueError:
                raise ParameterError(f"log {str(p)!r} line {i}, column {names[j]!r}: {cell!r} is not a number "
                                     "(an empty cell or nan marks a missing value)") from None
            if x != x:
                nan_at[j].append(len(cols[j]))
            cols[j].append(x)
    if not cols[0]:
        raise ParameterError(f"log {str(p)!r} has a header but no data rows")
    marks = {}
    for n, at, c in zip(names, nan_at, cols):
        if at:
            marks[n] = np.zeros(len(c), dtype=bool)
            marks[n][at] = True
    return LogColumns({n: np.asarray(c, dtype=float) for n, c in zip(names, cols)}, marks)


def _read_parquet(p: Path) -> LogColumns:
    try:
        import pyarrow.compute as pc
        import pyarrow.parquet as pq
    except ImportError:
        raise ParameterError(f"reading the Parquet log {str(p)!r} needs pyarrow: pip install "
                             "'platoon-smo[campaign]' (or give the log as CSV)") from None
    from platoon_smo.common.validate import check_input_file

    check_input_file(p, "log", MAX_LOG_BYTES)
    try:
        table = pq.read_table(p)
    except Exception as exc:  # pyarrow raises its own ArrowInvalid, OSError, ...
        raise ParameterError(f"cannot read the Parquet log {str(p)!r}: {exc}") from None
    out, marks = {}, {}
    for name in table.column_names:
        try:
            out[name] = np.asarray(table.column(name).to_numpy(zero_copy_only=False), dtype=float)
        except (TypeError, ValueError):
            out[name] = None  # not numeric: refused only if the map uses it
            continue
        nan = np.isnan(out[name]) & ~np.asarray(pc.is_null(table.column(name)), dtype=bool)  # NaN, not null
        if nan.any():
            marks[name] = nan
    if table.num_rows == 0:
        raise ParameterError(f"the Parquet log {str(p)!r} has no rows")
    return LogColumns(out, marks)


@dataclass
class Stream:
    """One input's samples as its sensor stamped them (SI units), and what its clock did."""

    name: str
    t: np.ndarray  #: stamps [s], strictly increasing
    x: np.ndarray  #: values (SI)
    report: dict = field(default_factory=dict)


def _column(cols: dict, name: str, what: str, log: str) -> np.ndarray:
    if name not in cols:
        shown = ", ".join(list(cols)[:12]) + (", ..." if len(cols) > 12 else "")
        raise ParameterError(f"log {log!r} has no column {name!r} ({what}); its columns: {shown}; map it with "
                             "--column INPUT=COL[:UNIT], --time, or --map FILE")
    a = cols[name]
    if a is None:
        raise ParameterError(f"log {log!r}: column {name!r} ({what}) is not numeric")
    return a


def _nonfinite(cols, spec: ChannelSpec, x: np.ndarray, t: np.ndarray) -> dict:
    """The non-finite cells of one input's value column (x in SI, t its stamps in s): ``inf_cells`` (inf or
    -inf as read, or beyond the float range once in SI), ``nan_cells`` (``nan`` cells, :class:`LogColumns`) and
    the stamp of the first of them, ``first_nonfinite_s`` (None without one, or when none has a finite stamp)."""
    nan = getattr(cols, "nan_cells", {}).get(spec.column)
    nan = np.zeros(x.shape, dtype=bool) if nan is None else nan
    inf = np.isinf(x)
    bad = np.flatnonzero(inf | nan)
    bad = bad[np.isfinite(t[bad])]
    return {"inf_cells": int(inf.sum()), "nan_cells": int(nan.sum()),
            "first_nonfinite_s": float(t[bad[0]]) if bad.size else None}


def sensor_streams(cols: dict[str, np.ndarray], cmap: ColumnMap, log: str = "log") -> dict[str, Stream]:
    """Each mapped input as a :class:`Stream`: its rows with a value, stamps checked, values in SI.

    A row whose value cell is empty (NaN) carries no sample of that input; nor does a non-finite cell (``nan``,
    ``inf``, ``-inf``, or a value beyond the float range in SI), which is counted apart (``inf_cells``,
    ``nan_cells``, ``first_nonfinite_s``: :func:`_nonfinite`): the value held before it stays until its
    timeout, as for an absent sample, but the report says the sensor sent an unusable value.  Stamps that go backwards are
    refused (``out_of_order = "refuse"``), or the samples older than the last one kept are dropped
    (``"drop"``); a repeated stamp keeps the last row.  ``report`` holds, per input: samples, the median
    interval and rate, the rms and largest jitter of the regular intervals (within 1.5 periods), whether
    the jitter is flagged (:data:`JITTER_FLAG`), dropouts (intervals beyond 1.5 periods, and the samples
    they lost), out-of-order and duplicated stamps, and the non-finite cells.

    Raises
    ------
    ParameterError
        A missing column, a stamp that is not finite where a value is, time that runs backwards (refused),
        an input with fewer than two samples.
    """
    tf = UNITS["time"][cmap.time_unit]
    out = {}
    for name, spec in cmap.channels.items():
        with np.errstate(over="ignore"):  # a value beyond the float range in SI is inf: counted by _nonfinite
            x = _column(cols, spec.column, f"the column of {name}", log) * spec.factor
            t = _column(cols, spec.time, f"the time column of {name}", log) * tf
        cells = _nonfinite(cols, spec, x, t)
        has = np.isfinite(x)
        rows = np.flatnonzero(has)
        bad = rows[~np.isfinite(t[rows])]
        if bad.size:
            raise ParameterError(f"log {log!r} line {int(bad[0]) + 2}: {name} ({spec.column!r}) has a value but its "
                                 f"time stamp {spec.time!r} is empty or not finite")
        ts, xs = t[rows], x[rows]
        back = np.flatnonzero(np.diff(ts) < 0)
        n_dropped = 0
        if back.size:
            k = int(back[0]) + 1
            if cmap.out_of_order == "refuse":
                raise ParameterError(
                    f"log {log!r} line {int(rows[k]) + 2}: time {spec.time!r} of {name} runs backwards "
                    f"({ts[k - 1]:.6g} s, then {ts[k]:.6g} s); sort the log by time, or pass --out-of-order drop "
                    "to drop samples older than the last one kept (as a receiver drops a late message)")
            keep = ts >= np.maximum.accumulate(ts)
            n_dropped = int((~keep).sum())
            ts, xs = ts[keep], xs[keep]
        dup = np.flatnonzero(np.diff(ts) == 0)
        if dup.size:
            last = np.ones(ts.size, dtype=bool)
            last[dup] = False  # of equal stamps the last row wins
            ts, xs = ts[last], xs[last]
        if ts.size < 2:
            raise ParameterError(f"log {log!r}: {name} ({spec.column!r}) has {ts.size} sample(s) with a value; "
                                 "at least 2 are needed")
        d = np.diff(ts)
        med = float(np.median(d))
        regular = d[d <= 1.5 * med]
        dev = regular - med
        rms = float(np.sqrt(np.mean(dev ** 2))) if regular.size else 0.0
        long_ = d[d > 1.5 * med]
        lost = int(np.sum(np.maximum(np.round(long_ / med) - 1, 1))) if long_.size else 0
        out[name] = Stream(name, ts, xs, {
            "column": spec.column, "unit": spec.unit, "time": spec.time, "samples": int(ts.size),
            "first_s": float(ts[0]), "last_s": float(ts[-1]), "median_interval_s": med,
            "rate_hz": 1.0 / med if med > 0 else None, "jitter_rms_s": rms,
            "jitter_max_s": float(np.max(np.abs(dev))) if regular.size else 0.0,
            "jitter_flagged": bool(med > 0 and rms > JITTER_FLAG * med),
            "dropouts": int(long_.size), "lost_samples_estimated": lost,
            "longest_interval_s": float(d.max()), "out_of_order_dropped": n_dropped,
            "duplicated_stamps": int(dup.size), "timeout_s": spec.timeout,
            "timeout_below_interval": bool(spec.timeout < med), **cells})
    return out


@dataclass
class Resampled:
    """Every input on the grid t_k = t0 + k dt, with the age of each held value."""

    t: np.ndarray  #: (K,) grid [s], in the log's clock
    values: dict[str, np.ndarray]  #: input -> (K,) value held (NaN: missing)
    age: dict[str, np.ndarray]  #: input -> (K,) age of the held value [s] (inf before its first sample)
    report: dict  #: the resampling report (per input: streams' report + stale fraction)


def resample(streams: dict[str, Stream], dt: float, t0: float | None = None, t1: float | None = None) -> Resampled:
    """Sample-and-hold every stream on the grid t_k = t0 + k dt, t0 <= t_k <= t1.

    The value at t_k is the last sample stamped at or before t_k (1e-9 dt of slack for the round-off of the
    grid); it is missing (NaN) when no sample came yet or the last one is older than the input's timeout.
    t0 defaults to the first instant every input has reported, t1 to the last stamp of any input.
    """
    from platoon_smo.common.limits import MAX_SAMPLES
    from platoon_smo.common.validate import within_limit

    first = max(s.t[0] for s in streams.values())
    t0 = first if t0 is None else float(t0)
    t1 = max(s.t[-1] for s in streams.values()) if t1 is None else float(t1)
    n = math.floor((t1 - t0) / dt + 1e-9) + 1
    within_limit(n, MAX_SAMPLES, f"the log's {t1 - t0:.6g} s at the bundle's dt = {dt:g} s (samples)",
                 "cut the log, or use a bundle of a larger dt (platoon-smo codegen --dt)", bytes_each=250)
    t = t0 + np.arange(max(n, 0)) * dt
    values, age, rep = {}, {}, {}
    for name, s in streams.items():
        idx = np.searchsorted(s.t, t + 1e-9 * dt, side="right") - 1
        seen = idx >= 0
        a = np.full(t.shape, np.inf)
        a[seen] = t[seen] - s.t[idx[seen]]
        timeout = s.report["timeout_s"]
        ok = a <= timeout
        v = np.full(t.shape, np.nan)
        v[ok] = s.x[idx[ok]]
        values[name], age[name] = v, a
        fin = a[np.isfinite(a)]
        rep[name] = dict(s.report, stale_fraction=float(1.0 - ok.mean()) if t.size else 0.0,
                         max_age_s=float(fin.max()) if fin.size else None)
    report = {"dt": dt, "t0_s": t0, "t1_s": t1, "samples": int(t.size),
              "waited_for_first_s": float(first - min(s.t[0] for s in streams.values())), "inputs": rep}
    return Resampled(t, values, age, report)
