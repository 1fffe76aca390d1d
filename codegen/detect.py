"""The ``detect`` subcommand: a recorded drive through the deployed bundle, to a verdict (codegen layer).

``platoon-smo detect LOG --out DIR`` reads a car's log (CSV, or Parquet with pyarrow) with its own column
names, units and clocks (:mod:`.drive_log`), resamples every input to the bundle's dt by sample-and-hold
(a value older than its channel's timeout is missing: NaN, bridged by the fault policy), and runs the
generated C through :meth:`platoon_smo.codegen.binding.Observer.run_update` (``smo_run_update``: the
bundle's ``smo_update`` with its default configuration, as a car runs it).  The bundle is ``--bundle DIR``
(one written by ``platoon-smo codegen``, with or without ``--residuals on``), or, without it, the bundle of
``--design`` / ``--deploy`` generated for this run (``--residuals on`` adds the parity residuals to it).  It writes

* ``detect.csv``: one row every ``--csv-every`` seconds, and a last row at the last sample when the drive does
  not end on that period; every row is one sample of the grid: ``t`` (the log's clock), ``phase``, the inputs
  as resampled (SI), then ``nu_fil_<channel>``, ``threshold_<channel>``, ``threshold_lo_<channel>`` and
  ``estimate_<Delta>`` (names of :mod:`platoon_smo.common.channels`) are that sample's; ``alarm`` (1 if any
  sample after the previous row, up to and including this one, raised it), ``alarm_cause`` (the channels that
  did, joined by ``+``) and ``unusable`` (1 if such a sample was missing or implausible) are an OR over those
  samples, so a row never carries an alarm of a sample later than its t; a residual bundle adds
  ``residual_<name>`` and ``residual_threshold_<name>`` per residual (that sample's values, NaN while not armed),
  and its residual alarms are causes ``residual_<name>`` as ``smo_replay`` prints them;
* ``detect.json``: the verdict, the alarms (start, end, channels; causes: the channels and the residuals), the
  residuals (None without; per residual its bit, first alarm, armed fraction, largest |r| / threshold), the trust
  points, the unusable and unarmed fractions, the design and the bundle's ids, the column map and the resampling
  report (per input, with ``inf_cells`` and ``nan_cells``: the cells that read as inf/-inf or nan, which are no
  sample, counted apart from the empty ones; each input with any is also named in a warning line on stderr);
* ``fig_detect.png``: the drive, each channel's EOI with its thresholds, the alarms and the phases shaded; a residual
  bundle adds one panel of |r| / threshold per residual (alarm above 1).
"""

from __future__ import annotations

import argparse
import io
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING

from platoon_smo.common.errors import ParameterError

if TYPE_CHECKING:
    import numpy as np

__all__ = ["HELP", "add_arguments", "validate", "outputs", "run", "detect", "Detection", "FILES", "CSV_EVERY",
           "MERGE_S", "CHUNK", "read_drive"]

HELP = "run a recorded drive (CSV or Parquet log, any rates, units and column names) through the deployed bundle"

#: what a run writes into --out
FILES = ("detect.csv", "detect.json", "fig_detect.png")
#: default seconds between rows of detect.csv
CSV_EVERY = 0.01
#: alarm samples closer than this [s] count as one alarm episode in detect.json
MERGE_S = 0.1

_PHASE_NAMES = {0: "normal", 1: "coast", 2: "reach", 3: "window", 4: "hold", 5: "pending"}


def _pairs(what: str):
    def conv(text: str) -> tuple[str, str]:
        name, sep, value = str(text).partition("=")
        if not sep or not name.strip() or not value.strip():
            raise argparse.ArgumentTypeError(f"{what} must be NAME=VALUE; got {text!r}")
        return name.strip(), value.strip()
    return conv


def add_arguments(p: argparse.ArgumentParser) -> None:
    """LOG, --map, --column, --time, --time-unit, --timeout, --out-of-order, --bundle, --design/--deploy, --residuals,
    --csv-every."""
    from .design import add_design_arguments
    from .drive_log import INPUTS, TIMEOUT_PERIODS, TYPICAL_RATE

    p.add_argument("log", type=Path, metavar="LOG", help="the recorded drive: a CSV file with a header line, or "
                   "Parquet (.parquet; needs pyarrow)")
    p.add_argument("--map", type=Path, default=None, metavar="FILE",
                   help="column map (TOML): a table per input [gap], [rel_speed], [v], [a], [u_prev], [u] with "
                        "column, unit, time, timeout; at the top time (the shared time column), time_unit, "
                        "out_of_order (examples/drive_map.toml)")
    p.add_argument("--column", type=_pairs("--column"), action="append", default=[], metavar="INPUT=COL[:UNIT]",
                   help=f"the column of an input ({', '.join(INPUTS)}) and its unit (e.g. v=can_speed:km/h); "
                        "repeat; overrides --map; default the input's own name, in SI")
    p.add_argument("--time", type=str, action="append", default=[], metavar="COL|INPUT=COL",
                   help="the shared time column (default t), or the time column of one input (gap=t_radar); repeat")
    p.add_argument("--time-unit", default=None, metavar="UNIT", help="unit of the time columns: s (default), ms, us, ns")
    p.add_argument("--timeout", type=_pairs("--timeout"), action="append", default=[], metavar="INPUT=S",
                   help="a held value older than S seconds is missing; default "
                        + ", ".join(f"{n} {TIMEOUT_PERIODS / r:g}" for n, r in TYPICAL_RATE.items())
                        + f" ({TIMEOUT_PERIODS} periods of a typical rate: radar 20 Hz, CAN 100 Hz, V2V 10 Hz)")
    p.add_argument("--out-of-order", choices=("refuse", "drop"), default=None,
                   help="a time stamp older than the one before it: refuse the log (default) or drop the sample")
    p.add_argument("--bundle", type=Path, default=None, metavar="DIR",
                   help="the deploy bundle to run (a smo_bundle/ of 'platoon-smo codegen'; built with make); "
                        "default the bundle of --design/--deploy, generated for this run")
    add_design_arguments(p)
    p.add_argument("--residuals", choices=("on", "off"), default=None,
                   help="add the finite-memory parity residuals to the bundle generated for this run (as 'codegen "
                        "--residuals on'; default off); a --bundle has them when it was written with them")
    p.add_argument("--csv-every", type=float, default=CSV_EVERY, metavar="S",
                   help=f"seconds between rows of detect.csv (default {CSV_EVERY:g}); the last sample has a row too")


def outputs(args) -> list[str]:
    """What a run writes into --out."""
    return list(FILES)


def _entries(args, needed) -> tuple[dict, dict, str]:
    """The column map's entries and top-level settings from --map and the flags (flags win)."""
    from .drive_log import load_column_map

    entries, top, source = {}, {}, "defaults"
    if args.map is not None:
        entries, top = load_column_map(args.map, needed)
        source = str(args.map)
    flags = False
    for name, value in args.column:
        col, _, unit = value.partition(":")
        e = dict(entries.get(name, {}))
        e["column"] = col
        if unit:
            e["unit"] = unit
        entries[name] = e
        flags = True
    for item in args.time:
        name, sep, col = item.partition("=")
        if sep:
            entries[name.strip()] = dict(entries.get(name.strip(), {}), time=col.strip())
        else:
            top["time"] = item.strip()
        flags = True
    for name, value in args.timeout:
        try:
            s = float(value)
        except ValueError:
            raise ParameterError(f"--timeout {name}={value}: S must be a number of seconds") from None
        entries[name] = dict(entries.get(name, {}), timeout=s)
        flags = True
    if args.time_unit is not None:
        top["time_unit"] = args.time_unit
        flags = True
    if args.out_of_order is not None:
        top["out_of_order"] = args.out_of_order
    if flags:
        source = f"{source} + flags" if args.map is not None else "flags"
    return entries, top, source


def read_drive(args, needed):
    """(column map, streams) of the log: read, mapped and checked (:mod:`.drive_log`)."""
    from .drive_log import column_map, read_log, sensor_streams

    entries, top, source = _entries(args, needed)
    cmap = column_map(entries, top.get("time"), top.get("time_unit"), top.get("out_of_order"), source, needed)
    cols = read_log(args.log)
    return cmap, sensor_streams(cols, cmap, str(args.log))


def _bundle_inputs(args) -> list[str]:
    """The inputs the bundle reads: its measurements y~ in order, then u_prev and u."""
    if args.bundle is not None:
        doc = _bundle_doc(args.bundle)
        ys = list(doc["design"]["y_tilde"])
    else:
        from platoon_smo.designer.model import model_for
        from platoon_smo.designer.params import load_params

        ys = list(model_for(load_params(args.params)).outputs)
    return ys + ["u_prev", "u"]


def _bundle_doc(d: Path) -> dict:
    f = Path(d) / "design.json"
    if not (Path(d) / "Makefile").is_file() or not f.is_file():
        raise ParameterError(f"--bundle {str(d)!r} is not a deploy bundle (no Makefile and design.json); write one "
                             "with 'platoon-smo codegen --out DIR' and pass DIR/smo_bundle")
    try:
        doc = json.loads(f.read_text(encoding="utf-8"))
        doc["design"]["y_tilde"], doc["design"]["channels"], doc["dt"]  # noqa: B018
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ParameterError(f"--bundle {str(d)!r}: its design.json is unreadable or incomplete ({exc})") from None
    return doc


def validate(args) -> None:
    """Check the log, the column map, the bundle and the design before anything is computed.

    Raises
    ------
    ParameterError
        A missing column, an unknown unit, time that runs backwards, a bundle that is not one, a bad design.
    """
    from platoon_smo.designer.params import load_params

    from .design import choose_from_args, provenance

    if not (math.isfinite(args.csv_every) and args.csv_every > 0):
        raise ParameterError(f"--csv-every must be a finite number of seconds > 0; got {args.csv_every!r}")
    if args.bundle is not None and any(getattr(args, k, None) is not None
                                       for k in ("design", "deploy", "alpha", "residuals")):
        raise ParameterError("--bundle runs the bundle as it was generated (with its residuals if it was written with "
                             "'codegen --residuals on'); leave out --design, --deploy, --alpha and --residuals")
    needed = _bundle_inputs(args)
    read_drive(args, needed)
    if args.bundle is None:
        args.provenance = provenance(choose_from_args(args, load_params(args.params)))


class Detection:
    """The outcome of one drive: the resampled inputs, the bundle's outputs, the summary."""

    def __init__(self, resampled, out: dict, k0: int, channels, deltas, summary: dict, residuals=()):
        self.resampled, self.out, self.k0 = resampled, out, k0
        self.channels, self.deltas, self.summary = list(channels), list(deltas), summary
        #: the bundle's residuals in alarm_mask bit order (RESIDUAL_SHIFT + r); () without
        self.residuals = list(residuals)

    @property
    def causes(self) -> list[str]:
        """The name of every alarm_mask bit that can be set, by bit: the channels, then ``residual_<name>``."""
        return causes(self.channels, self.residuals)

    @property
    def t(self) -> np.ndarray:
        """(n,) times of the bundle's samples in the log's clock [s]."""
        return self.resampled.t[self.k0:]

    def __repr__(self) -> str:
        s = self.summary
        return f"Detection({s['verdict']!r}, alarms={len(s['alarms'])}, samples={s['samples']})"


def causes(channels, residuals=()) -> list[str]:
    """Name of each alarm_mask bit as ``smo_replay`` prints it: channel j for bit j, ``residual_<name>`` for bit
    RESIDUAL_SHIFT + r (so [channels..., residual names...], bits given by :func:`_cause_bits`)."""
    return list(channels) + [f"residual_{n}" for n in residuals]


def _cause_bits(channels, residuals=()) -> list[int]:
    from .binding import RESIDUAL_SHIFT

    return list(range(len(channels))) + [RESIDUAL_SHIFT + r for r in range(len(residuals))]


def _named(mask: int, channels, residuals=()) -> list[str]:
    """The causes whose alarm_mask bit is set in ``mask``."""
    return [c for c, b in zip(causes(channels, residuals), _cause_bits(channels, residuals)) if mask >> b & 1]


def _episodes(t: np.ndarray, alarm: np.ndarray, mask: np.ndarray, channels, dt: float, residuals=()) -> list[dict]:
    import numpy as np

    on = np.flatnonzero(alarm)
    if on.size == 0:
        return []
    gap = int(round(MERGE_S / dt))
    cuts = np.flatnonzero(np.diff(on) > gap)
    starts, ends = np.r_[on[0], on[cuts + 1]], np.r_[on[cuts], on[-1]]
    eps = []
    for a, b in zip(starts, ends):
        m = int(np.bitwise_or.reduce(mask[a:b + 1]))
        eps.append({"start_s": float(t[a]), "end_s": float(t[b] + dt), "duration_s": float((b - a + 1) * dt),
                    "alarm_samples": int(alarm[a:b + 1].sum()),
                    "channels": [c for j, c in enumerate(channels) if m >> j & 1],
                    "causes": _named(m, channels, residuals),
                    "latched_to_end": bool(b == len(t) - 1)})
    return eps


#: samples per call of run_update (the outputs of one call are ~330 B per sample; only the fields detect uses are
#: kept, ~140 B per sample for the chosen design)
CHUNK = 200_000
_KEPT = ("alarm", "alarm_mask", "phase", "events", "nu_fil", "threshold", "threshold_lo", "estimate")
#: ... and of a residual bundle (binding.RESIDUAL_FIELDS)
_RES_KEPT = ("residual", "residual_threshold", "residual_armed")


#: the observer's configuration in detect.json; with a held V2V stream the note after it
CONFIG_NOTE = "the bundle's default (smo_default_config)"
HELD_NOTE = (", with cfg.n_age = cfg.n_bridge: u_prev comes as V2V messages held between them (the bundle README, "
             "\"Held V2V messages\")")


def held_v2v(report: dict, dt: float) -> bool:
    """u_prev arrives slower than the bundle's dt (its median rate in the resampling report below 1 / (2 dt)): the
    resampled stream holds each message, so the residuals' input-holding bound must cover it (cfg.n_age)."""
    rate = ((report.get("inputs") or {}).get("u_prev") or {}).get("rate_hz")
    return rate is not None and rate < 0.5 / dt


def _start(observer, Y, usable, config: dict) -> int | None:
    """Start the observer at the first fresh and plausible sample, however late in the log, that the C accepts
    (``init(y_meas=...)`` with ``config``); its index, or None when there is none."""
    import numpy as np

    from platoon_smo.common.errors import SignalError

    for k in np.flatnonzero(usable):
        try:
            observer.init(y_meas=Y[k], **config)
        except SignalError:
            continue  # refused by the C after all: wait, as smo_replay does
        return int(k)
    return None


def detect(streams: dict, observer, channels, deltas, inputs, chunk: int = CHUNK) -> Detection:
    """Resample the streams at the observer's dt and run them through ``observer.run_update``.

    The observer starts (``init(y_meas=...)``, a trust point) at the first grid sample where every input is
    fresh and inside the bundle's plausibility ranges (u_i and u_{i-1} too), as ``smo_replay`` does, and that
    sample is its first update: the initial state comes from its y~ alone, its u_a is that update's input (never
    part of the initial state), and an unusable u_a later goes to ``smo_update``'s fault policy (bridged).
    The recording goes to the C loop ``chunk`` samples at a time (the state carries over: the outputs are
    those of one call).

    Raises
    ------
    ParameterError
        No grid sample has every input fresh and plausible (the timeouts are too short for the log's rates,
        or an input never reports).
    """
    import numpy as np

    from .binding import EVENTS, PHASES, run_update_fields
    from .drive_log import resample

    R = resample(streams, observer.dt)
    ys, us = [n for n in inputs if n not in ("u_prev", "u")], ["u_prev", "u"]
    Y = np.column_stack([R.values[n] for n in ys])
    U = np.column_stack([R.values[n] for n in us])
    cfg = observer.default_config()  # the plausibility ranges smo_update applies (NaN compares False: refused)
    with np.errstate(invalid="ignore"):
        usable = (((Y >= cfg["y_lo"]) & (Y <= cfg["y_hi"])).all(axis=1)
                  & ((U >= cfg["u_lo"]) & (U <= cfg["u_hi"])).all(axis=1))
    held = held_v2v(R.report, observer.dt)
    over = {"n_age": int(cfg["n_bridge"])} if held else {}  # a held V2V stream: every held u_prev in the bound
    k0 = _start(observer, Y, usable, over)
    if k0 is None:
        stale = {n: round(r["stale_fraction"], 3) for n, r in R.report["inputs"].items()}
        raise ParameterError(f"no sample of the log has every input fresh and plausible (stale fraction per input: "
                             f"{stale}); check the units, or raise the --timeout of the stale inputs")
    rnames = list(getattr(observer, "residual_names", ()))
    out = run_update_fields(observer, U[k0:], Y[k0:], chunk, _KEPT + (_RES_KEPT if rnames else ()))
    t = R.t[k0:]
    dt = observer.dt
    alarm = out["alarm"].astype(bool)
    events = out["events"].astype(int)
    phase = out["phase"].astype(int)
    eps = _episodes(t, alarm, out["alarm_mask"].astype(int), channels, dt, rnames)
    unusable = (events & EVENTS["unusable"]) != 0
    bridged = (events & EVENTS["bridged"]) != 0  # a lost u_prev predicted by the last message (cfg.n_bridge)
    tp = np.flatnonzero((events & EVENTS["trust_point"]) != 0)
    trust = [{"t_s": float(t[0]), "why": "start (smo_init_from_measurement)"}] + [
        {"t_s": float(t[k]), "why": "the end of a long gap" if k > 0 and unusable[k - 1]
         else "numeric fault" if events[k] & EVENTS["numeric"] else "requested or restored"} for k in tp if k > 0]
    armed = phase == PHASES["normal"]
    n = len(t)
    if eps:
        verdict = "alarm" + (" (latched to the end of the log)" if eps[-1]["latched_to_end"] else "")
    else:
        verdict = "no alarm"
    summary = {
        "verdict": verdict, "samples": n, "dt": dt, "start_s": float(t[0]), "end_s": float(t[-1] + dt),
        "duration_s": float(n * dt), "first_alarm_s": eps[0]["start_s"] if eps else None,
        "alarms": eps, "alarm_fraction": float(alarm.mean()), "merge_s": MERGE_S,
        "trust_points": trust,
        "unusable_fraction": float(unusable.mean()), "bridged_fraction": float(bridged.mean()),
        "configuration": CONFIG_NOTE + (HELD_NOTE if held else ""),
        "armed_fraction": float(armed.mean()),
        "phase_fractions": {nm: float((phase == v).mean()) for nm, v in PHASES.items()},
        "final_estimates": {d: float(out["estimate"][-1, j]) for j, d in enumerate(deltas)},
        "residuals": _residual_summary(t, out, rnames) if rnames else None,
        "resampling": dict(R.report, started_at_s=float(t[0]),
                           note="sample-and-hold at the bundle's dt; a held value older than its input's timeout "
                                "is missing (NaN: the fault policy bridges it); the observer starts at the first "
                                "sample where every input is fresh and plausible"),
    }
    return Detection(R, out, k0, channels, deltas, summary, rnames)


def _residual_summary(t: np.ndarray, out: dict, names) -> dict:
    """Per residual: its cause name and alarm_mask bit, its first alarm, armed fraction and largest |r| / threshold."""
    import numpy as np

    from .binding import RESIDUAL_SHIFT

    mask, armed = out["alarm_mask"].astype(np.int64), out["residual_armed"].astype(np.int64)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.abs(out["residual"]) / out["residual_threshold"]  # NaN while not armed
    per = {}
    for r, name in enumerate(names):
        on = np.flatnonzero(mask >> (RESIDUAL_SHIFT + r) & 1)
        ok = np.isfinite(ratio[:, r])
        per[name] = {"cause": f"residual_{name}", "bit": RESIDUAL_SHIFT + r,
                     "first_alarm_s": float(t[on[0]]) if on.size else None, "alarm_samples": int(on.size),
                     "armed_fraction": float((armed >> r & 1).mean()),
                     "max_ratio": float(ratio[ok, r].max()) if ok.any() else None}
    return {"names": list(names), "note": "residual r alarms on alarm_mask bit 16 + r while |r| > its threshold at "
            "its last block end (smo_update); ratio = |r| / threshold, NaN while not armed", "per_residual": per}


def _csv(det: Detection, every_s: float, inputs) -> str:
    import numpy as np

    from platoon_smo.common.channels import csv_column
    from platoon_smo.common.numbers import fmt

    out, t = det.out, det.t
    dt = det.summary["dt"]
    every = max(1, int(round(every_s / dt)))
    n = len(t)
    rows = np.arange(0, n, every)
    if rows[-1] != n - 1:  # the samples after the last full period are a row of their own, at the last sample
        rows = np.r_[rows, n - 1]
    # the OR of alarm, its mask and unusable over the samples since the previous row (the row's own included):
    # sample i goes to the first row at or after it, never to a row before its t
    seg = np.searchsorted(rows, np.arange(n), side="left")
    alarm = np.zeros(len(rows), dtype=bool)
    mask = np.zeros(len(rows), dtype=np.int64)
    unus = np.zeros(len(rows), dtype=bool)
    np.logical_or.at(alarm, seg, out["alarm"].astype(bool))
    np.bitwise_or.at(mask, seg, out["alarm_mask"].astype(np.int64))
    np.logical_or.at(unus, seg, (out["events"].astype(int) & 1) != 0)
    chans, deltas, res = det.channels, det.deltas, det.residuals
    head = (["t", "phase", "alarm", "alarm_cause", "unusable"] + list(inputs)
            + [csv_column("nu_fil", c) for c in chans] + [csv_column("threshold", c) for c in chans]
            + [csv_column("threshold_lo", c) for c in chans] + [csv_column("estimate", d) for d in deltas]
            + [f"residual_{r}" for r in res] + [f"residual_threshold_{r}" for r in res])
    vals = [det.resampled.values[nm][det.k0:] for nm in inputs]
    buf = io.StringIO()
    buf.write(",".join(head) + "\n")
    for i, k in enumerate(rows):
        cause = "+".join(_named(int(mask[i]), chans, res))
        num = ([v[k] for v in vals] + list(out["nu_fil"][k]) + list(out["threshold"][k])
               + list(out["threshold_lo"][k]) + list(out["estimate"][k]))
        if res:
            num += list(out["residual"][k]) + list(out["residual_threshold"][k])
        buf.write(",".join([fmt(t[k]), _PHASE_NAMES.get(int(out["phase"][k]), "?"), str(int(alarm[i])), cause,
                            str(int(unus[i]))] + ["nan" if not np.isfinite(x) else fmt(x) for x in num]) + "\n")
    return buf.getvalue()


def _spans(t: np.ndarray, flag: np.ndarray, dt: float):
    """(start, end) of the runs of True in flag."""
    import numpy as np

    f = np.r_[False, flag, False].astype(np.int8)
    d = np.diff(f)
    a, b = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    return [(t[i], t[j - 1] + dt) for i, j in zip(a, b)]


def figure(det: Detection, title: str) -> bytes:
    """PNG of the drive: gap and speeds, each channel's EOI with its thresholds; alarms and phases shaded."""
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    from platoon_smo.common.channels import injection_unit, math_label, unit

    from .binding import PHASES

    t, out, dt = det.t, det.out, det.summary["dt"]
    step = max(1, int(round(0.005 / dt)))  # plotted every 5 ms
    idx = np.arange(0, len(t), step)
    n_ax = len(det.channels) + 1 + bool(det.residuals)
    fig, axes = plt.subplots(n_ax, 1, figsize=(9, 1.9 * n_ax + 0.6), sharex=True)
    unarmed = _spans(t, out["phase"].astype(int) != PHASES["normal"], dt)
    missing = _spans(t, (out["events"].astype(int) & 1) != 0, dt)
    alarms = _spans(t, out["alarm"].astype(bool), dt)
    for ax in axes:
        for a, b in unarmed:
            ax.axvspan(a, b, color="0.85", lw=0, zorder=0)
        for a, b in missing:
            ax.axvspan(a, b, color="tab:orange", alpha=0.35, lw=0, zorder=0)
        for a, b in alarms:
            ax.axvspan(a, b, color="tab:red", alpha=0.25, lw=0, zorder=0)
    vals = det.resampled.values
    ax = axes[0]
    if "gap" in vals:
        ax.plot(t[idx], vals["gap"][det.k0:][idx], color="tab:blue", lw=1, label=f"gap {math_label('gap')}")
        ax.set_ylabel(f"gap [{unit('gap')}]")
    ax2 = ax.twinx()
    for nm, col in (("v", "tab:green"), ("rel_speed", "tab:orange")):
        if nm in vals:
            ax2.plot(t[idx], vals[nm][det.k0:][idx], color=col, lw=1, label=f"{nm} {math_label(nm)}")
    ax2.set_ylabel("speed [m/s]")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.margins(y=0.3)
    ax2.margins(y=0.3)
    ax.legend(h1 + h2, l1 + l2, loc="upper left", fontsize=8, ncol=3)
    ax.set_title("the inputs as held at the bundle's dt (a missing input breaks its line); below, each channel's EOI\n"
                 r"$\nu_{fil}$ and thresholds (they restart at $\pm\rho$ after a trust point: clipped)", fontsize=8)
    for j, c in enumerate(det.channels):
        ax = axes[j + 1]
        ax.plot(t[idx], out["nu_fil"][idx, j], color="k", lw=0.8, label=r"$\nu_{fil}$")
        ax.plot(t[idx], out["threshold"][idx, j], color="tab:purple", lw=0.8, ls="--", label="thresholds")
        ax.plot(t[idx], out["threshold_lo"][idx, j], color="tab:purple", lw=0.8, ls="--")
        ax.set_ylabel(f"{math_label(c)}\n[{injection_unit(c, math=True)}]")
        armed = out["phase"].astype(int) == PHASES["normal"]
        if armed.any():  # the armed part's scale: 3x the median threshold, or nu_fil when it goes further
            thr = np.r_[np.abs(out["threshold"][armed, j]), np.abs(out["threshold_lo"][armed, j])]
            lim = max(3 * float(np.nanmedian(thr)), float(np.nanmax(np.abs(out["nu_fil"][armed, j]))))
            ax.set_ylim(-1.1 * lim, 1.1 * lim)
        if j == 0:
            handles = ax.get_legend_handles_labels()[0] + [
                Patch(color="0.85", label="not armed (trust point's window, hold)"),
                Patch(color="tab:orange", alpha=0.35, label="input missing (coast)"),
                Patch(color="tab:red", alpha=0.25, label="alarm")]
    if det.residuals:
        _residual_panel(axes[-1], t[idx], det.out, idx, det.residuals)
    axes[-1].set_xlabel("t [s] (the log's clock)")
    fig.legend(handles=handles, loc="lower center", fontsize=8, ncol=5, frameon=False)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0.025, 1, 1))
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()


def _residual_panel(ax, t: np.ndarray, out: dict, idx: np.ndarray, names) -> None:
    """|r| / threshold of each residual (gaps while not armed) and the alarm level 1."""
    import numpy as np

    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.abs(out["residual"][idx]) / out["residual_threshold"][idx]
    for r, name in enumerate(names):
        ax.plot(t, ratio[:, r], lw=0.6, label=f"residual_{name}")
    ax.axhline(1.0, color="tab:red", lw=1, ls="--", label="threshold (alarm above 1)")
    top = float(np.nanmax(ratio)) if np.isfinite(ratio).any() else 1.0
    ax.set_ylim(0.0, max(1.6, 1.1 * top))
    ax.set_ylabel("parity residuals\n|r| / threshold")
    ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), fontsize=7, ncol=min(len(names) + 1, 6), frameon=False,
              borderaxespad=0.1)


def _bundle_for_run(args, params, tmp: Path) -> tuple[Path, dict, str]:
    """(bundle directory, its design.json, the deploy option): --bundle, or the design's bundle written to tmp."""
    if args.bundle is not None:
        doc = _bundle_doc(args.bundle)
        return Path(args.bundle), doc, (doc.get("deploy") or {}).get("option", "paper")
    from .bundle import write_bundle
    from .design import build, choose_from_args

    choice = choose_from_args(args, params)
    b = build(choice, params)
    constants = b.constants if choice.deploy == "stabilised" else None
    residuals = getattr(args, "residuals", None) == "on"  # default off
    doc = write_bundle(b.nd, tmp, constants=constants, deploy=b.record, residuals=residuals)
    return tmp, doc, choice.deploy


def _warn_streams(streams: dict, err) -> None:
    """One warning line on err per input whose timeout is below its interval, and per input with non-finite
    cells (inf, -inf, nan: not samples, the value before them is held up to the timeout)."""
    for name, s in streams.items():
        r = s.report
        if r["timeout_below_interval"]:
            print(f"detect: warning: {name} ({r['column']!r}) comes every {r['median_interval_s']:.3g} s, longer than "
                  f"its timeout {r['timeout_s']:.3g} s: most of its samples count as missing; pass --timeout "
                  f"{name}=S", file=err)
        n_inf, n_nan = r["inf_cells"], r["nan_cells"]
        if n_inf or n_nan:
            first = r["first_nonfinite_s"]
            print(f"detect: warning: {name} ({r['column']!r}) has {n_inf + n_nan} non-finite cell(s) (inf or -inf: "
                  f"{n_inf}, nan: {n_nan}" + (f"; the first at t = {first:.6g} s" if first is not None else "")
                  + f"): none is a sample, the value before each is held up to its timeout {r['timeout_s']:.3g} s; "
                  f"counted in detect.json resampling.inputs.{name}.inf_cells/nan_cells", file=err)


def run(args) -> int:
    """Write detect.csv, detect.json and fig_detect.png into --out; print the verdict in one line."""
    import hashlib
    import sys
    import tempfile

    from platoon_smo.common.io import atomic_write_bytes, atomic_write_text, write_json
    from platoon_smo.common.outputs import final_path
    from platoon_smo.designer.params import load_params

    from .binding import LayoutMismatch, Observer

    params = load_params(args.params)
    needed = _bundle_inputs(args)
    cmap, streams = read_drive(args, needed)
    _warn_streams(streams, sys.stderr)
    with tempfile.TemporaryDirectory(prefix="detect-bundle-") as tmp:
        bdir, doc, deploy = _bundle_for_run(args, params, Path(tmp))
        try:
            obs = Observer(bdir)
        except LayoutMismatch as exc:  # headers, design.json and library of the bundle disagree: bad input
            raise ParameterError(f"bundle {str(bdir)!r}: {exc}") from None
        channels = list(doc["design"]["channels"])
        deltas = ["Delta_u"] + ["Delta_" + c[2:] for c in channels if c.startswith("z_")]
        det = detect(streams, obs, channels, deltas, needed)
        if list(obs.residual_names) != [r["name"] for r in (doc.get("residuals") or {}).get("residuals", [])]:
            raise ParameterError(f"the bundle's library has the residuals {list(obs.residual_names)} but its "
                                 f"design.json records {doc.get('residuals')!r}; expected the same (rebuild it)")
        gen_sha = hashlib.sha256((bdir / "smo_generated.c").read_bytes()).hexdigest()
    label = "".join(map(str, doc["design"]["order"])) + f":{doc['design']['h']}"
    s = det.summary
    s.update({
        "log": str(args.log), "column_map": cmap.to_json(),
        "design": {"order": doc["design"]["order"], "h": doc["design"]["h"], "label": label, "deploy": deploy,
                   "channels": channels, "y_tilde": doc["design"]["y_tilde"], "estimates": deltas},
        "bundle": {"source": str(args.bundle) if args.bundle is not None else "generated for this run",
                   "design_id": doc.get("design_id"), "smo_generated_c_sha256": gen_sha, "dt": doc.get("dt"),
                   "method": doc.get("method"), "thresholds": doc.get("thresholds"),
                   "configuration": s.pop("configuration"),
                   "residuals": list(det.residuals)},
        "csv": {"file": "detect.csv", "every_s": args.csv_every},
        "figure": "fig_detect.png",
    })
    if getattr(args, "provenance", None) is not None:
        s["provenance"] = args.provenance
    atomic_write_text(args.out / "detect.csv", _csv(det, args.csv_every, needed))
    write_json(args.out / "detect.json", s)
    title = (f"platoon-smo detect {Path(args.log).name}: {s['verdict']}\ndesign {label}, deploy {deploy}, bundle "
             f"{doc.get('design_id')}, dt = {doc.get('dt')} s")
    atomic_write_bytes(args.out / "fig_detect.png", figure(det, title))
    first = s["alarms"][0] if s["alarms"] else None
    flagged = [n for n, r in s["resampling"]["inputs"].items() if r["jitter_flagged"]]
    print(f"detect: {Path(args.log).name}: {s['verdict']}"
          + (f", {len(s['alarms'])} alarm(s), the first at {first['start_s']:.3f} s on {'+'.join(first['causes'])}"
             if first else "")
          + f"; armed {100 * s['armed_fraction']:.1f} % of {s['duration_s']:.1f} s, unusable "
          f"{100 * s['unusable_fraction']:.2f} %, u_prev bridged {100 * s['bridged_fraction']:.2f} %, "
          f"{len(s['trust_points'])} trust point(s)"
          + (f"; jitter flagged on {', '.join(flagged)}" if flagged else "")
          + f"; design {label} ({deploy}); wrote {final_path(args, args.out)}/"
          + "{detect.csv,detect.json,fig_detect.png}")
    return 0
