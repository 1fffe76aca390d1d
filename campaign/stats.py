"""Statistics of a campaign: false-alarm rate, detection probability and harm, with exact intervals.

Proportions carry the Clopper-Pearson (exact binomial) 95 % interval, from the beta quantiles
``[B(0.025; k, n - k + 1), B(0.975; k + 1, n - k)]`` (lo = 0 for k = 0, hi = 1 for k = n), computed
with :func:`scipy.stats.beta.ppf`.  Quantiles are numpy's default (linear interpolation).  Every
float of ``campaign.json`` is rounded to :data:`DIGITS` significant digits, so round-off noise of a
different BLAS or compiler never reaches committed files.

Definitions (runs whose ``error`` is empty; reference runs are reported apart, never counted):

* false alarm: a healthy run with any alarm on the monitored link (the detector itself holds alarms
  for t < t_transient);
* detected: an attack run with an alarm at some t >= onset; the delay is counted only for runs
  without an alarm before the onset (``alarm_before_onset`` counts the others: with a latching
  detector those are detected trivially, and the table says how many there are);
* harm: the smallest true gap of the monitored link, and at a crash (gap <= 0) the closing speed
  v_i - v_{i-1}; "undetected crash": a crash without an alarm at t >= onset; ``crash_any_link`` and
  ``min_gap_any_link`` look at every link of the string (the cars behind the attacked link: the
  string is one-directional, so the platoon length changes only these).
"""

from __future__ import annotations

import numpy as np

from platoon_smo.common import channels
from platoon_smo.common.numbers import rnd, round_json

from . import plugins

__all__ = ["clopper_pearson", "proportion", "quantiles", "sig", "rounded", "aggregate", "channel_names",
           "TARGET_DELAY_S",
           "DIGITS", "QUANTILES"]

#: significant digits of every float in campaign.json
DIGITS = 6
#: the quantile levels reported
QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)


def sig(x, digits: int = DIGITS):
    """``x`` rounded to ``digits`` significant digits; None for non-finite values
    (:func:`platoon_smo.common.numbers.rnd`)."""
    return rnd(x, digits)


def rounded(obj, digits: int = DIGITS):
    """JSON-ready copy with every float rounded to ``digits`` (:func:`platoon_smo.common.numbers.round_json`)."""
    return round_json(obj, digits)


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float] | None:
    """Exact (Clopper-Pearson) interval of a binomial proportion k / n; None when n = 0."""
    from scipy.stats import beta

    k, n = int(k), int(n)
    if n == 0:
        return None
    if not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n; got k = {k}, n = {n}")
    a = 1.0 - confidence
    lo = 0.0 if k == 0 else float(beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


def proportion(flags) -> dict:
    """{"estimate", "ci95", "k", "n"} of a boolean array."""
    f = np.asarray(flags, dtype=bool)
    n, k = int(f.size), int(f.sum())
    ci = clopper_pearson(k, n)
    return {"estimate": (k / n) if n else None, "ci95": list(ci) if ci else None, "k": k, "n": n}


def quantiles(x) -> dict | None:
    """{"n", "min", "q05", "q25", "q50", "q75", "q95", "max"} of the finite values of ``x``; None if none."""
    v = np.asarray(x, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return None
    q = np.quantile(v, QUANTILES)
    d = {"n": int(v.size), "min": float(v.min())}
    d.update({f"q{int(round(100 * p)):02d}": float(val) for p, val in zip(QUANTILES, q)})
    d["max"] = float(v.max())
    return d


def channel_names(design: str) -> list[str]:
    """Names of the y channels of a design ``ORDER:H`` (margin_1..4) of the loop's four measurements: y1
    plain, the filtered y2 as z_* (:func:`platoon_smo.common.channels.channel_names`)."""
    from platoon_smo.simulation.loop import MEASUREMENTS

    order_s, h_s = design.split(":")
    order, h = [int(c) for c in order_s], int(h_s)
    return channels.channel_names(MEASUREMENTS, order[:len(order) - h], order[len(order) - h:])


def _groups(cols: dict, mask: np.ndarray, keys: tuple[str, ...]):
    """(key values, index array) for each distinct combination of ``keys`` among ``mask``, in first-run order."""
    idx = np.flatnonzero(mask)
    seen: dict = {}
    for i in idx:
        k = tuple(_key(cols[c][i]) for c in keys)
        seen.setdefault(k, []).append(i)
    return [(k, np.array(v)) for k, v in seen.items()]


def _key(v):
    if isinstance(v, (float, np.floating)):
        return None if not np.isfinite(v) else float(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    return v


_GROUP = ("attack", "magnitude", "onset", "design", "deploy", "fault", "start")


def _noise_groups(noise: np.ndarray, name: str = "noise", top: float = 1.0):
    """Distinct levels of ``name`` (at most 12), else five bins of equal width on [0, top]."""
    levels = np.unique(noise)
    if levels.size <= 12:
        return [({name: float(lv)}, noise == lv) for lv in levels]
    edges = np.linspace(0.0, top, 6)
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        m = (noise >= a) & ((noise < b) if b < top else (noise <= b))
        out.append(({name: float((a + b) / 2), f"{name}_bin": [float(a), float(b)]}, m))
    return out


def sweeps_loss(spec) -> bool:
    """Some attack of the spec sweeps v2v_loss (a range or more than one value)."""
    return any(c.axes["v2v_loss"].values is None or len(c.axes["v2v_loss"].values) > 1 for c in spec.cells)


def _blind_time(cols: dict, sample: np.ndarray, healthy: np.ndarray) -> list[dict]:
    """Blind time against the V2V loss: per loss level (binned as the noise) and lost mode, the sample runs,
    their mean blind fraction and lost messages, and the false alarms of the healthy ones among them."""
    out = []
    loss = cols["v2v_loss"]
    top = float(np.max(loss[sample])) if np.any(sample) else 1.0
    for lab, m in _noise_groups(loss[sample], "v2v_loss", max(top, 1e-12)):
        ix = np.flatnonzero(sample)[m]
        for mode in sorted(set(cols["v2v_lost"][ix].tolist())):
            jx = ix[cols["v2v_lost"][ix] == mode]
            h = jx[healthy[jx]]
            rec = dict(lab)
            rec.update({"v2v_lost": mode, "runs": int(jx.size),
                        "blind_fraction": float(np.mean(cols["blind_fraction"][jx])),
                        "lost_messages": float(np.mean(cols["lost_messages"][jx])),
                        "false_alarms": proportion(cols["alarm"][h])})
            out.append(rec)
    return out


def _runs(cols: dict, spec, ok: np.ndarray) -> dict:
    """How many runs of each role and attack ran, and the errors."""
    by_class = {}
    for cell in spec.cells:
        m = cols["cell"] == cell.index
        by_class[cell.name] = {"class": cell.cls, "runs": int(np.sum(m & (cols["role"] == "sample"))),
                               "reference": int(np.sum(m & (cols["role"] == "reference"))),
                               "errors": int(np.sum(m & ~ok))}
    return {"total": int(cols["run"].size), "sample": int(np.sum(cols["role"] == "sample")),
            "reference": int(np.sum(cols["role"] == "reference")), "errors": int(np.sum(~ok)), "by_attack": by_class,
            "error_messages": sorted(set(cols["error"][~ok].tolist()))[:20]}


def _false_alarms(cols: dict, h_all: np.ndarray) -> dict:
    """The false-alarm rate of the healthy sample runs ``h_all``: pooled, by noise level and by variant."""
    n = cols["run"].size
    policy = np.array([plugins.uses_policy(d) for d in cols["deploy"]], dtype=bool) if n else np.zeros(0, bool)
    # the pooled rate is the deployed detector's: the legacy raw step's runs (a comparison) only in by_variant,
    # unless the campaign ran nothing else
    h = h_all & policy if np.any(h_all & policy) else h_all
    far = proportion(cols["alarm"][h])
    far["what"] = ("healthy sample runs with an alarm on the monitored link, Clopper-Pearson 95 % interval; "
                   "pooled over the healthy attacks (see by_variant for each, and its observer start)"
                   + ("; the deployed detectors' runs only (the legacy raw step's are in by_variant)"
                      if np.any(h_all & ~h) else ""))
    far["deploy"] = sorted(set(cols["deploy"][h].tolist()))
    far["any_link"] = proportion(cols["alarm_any_link"][h])
    far["latched"] = proportion(cols["alarm_at_end"][h])
    far["latched"]["what"] = "healthy runs whose alarm is still raised at the end of the run"
    far["alarm_fraction"] = quantiles(cols["alarm_fraction"][h][cols["alarm"][h]])
    far["first_alarm"] = quantiles(cols["first_alarm"][h])
    far["min_margin"] = quantiles(cols["min_margin"][h])
    far["by_noise"] = []
    for lab, m in _noise_groups(cols["noise"][h]):
        rec = dict(lab)
        rec.update(proportion(cols["alarm"][h][m]))
        far["by_noise"].append(rec)
    far["by_variant"] = []
    for k, ix in _groups(cols, h_all, ("attack", "design", "deploy", "fault", "start")):
        rec = dict(zip(("attack", "design", "deploy", "fault", "start"), k))
        rec.update(proportion(cols["alarm"][ix]))
        rec["latched"] = proportion(cols["alarm_at_end"][ix])
        rec["min_margin"] = quantiles(cols["min_margin"][ix])
        rec["armed_at"] = quantiles(cols["armed_at"][ix])
        rec["unusable_runs"] = int(np.sum(cols["unusable"][ix] > 0))
        far["by_variant"].append(rec)
    return far


def _reference_runs(cols: dict, ref: np.ndarray) -> tuple[list[dict], dict]:
    """The paper's single runs (nominal point), as a list and by their group key."""
    reference = []
    ref_index = {}
    for k, ix in _groups(cols, ref, _GROUP):
        i = int(ix[0])
        rec = dict(zip(_GROUP, k))
        rec.update({"class": cols["class"][i], "run": int(cols["run"][i]), "seed": int(cols["seed"][i]),
                    "alarm": bool(cols["alarm"][i]), "first_alarm": cols["first_alarm"][i],
                    "detected": bool(cols["detected"][i]), "detection_delay": cols["detection_delay"][i],
                    "crash": bool(cols["crash"][i]), "crash_time": cols["crash_time"][i],
                    "closing_speed": cols["closing_speed"][i], "min_gap": cols["min_gap"][i],
                    "min_margin": cols["min_margin"][i]})
        reference.append(rec)
        ref_index[k] = rec
    return reference, ref_index


def _before_crash(cols: dict, ix: np.ndarray, det: np.ndarray, crash: np.ndarray) -> np.ndarray:
    """Runs whose first alarm after the onset came before the crash (or that did not crash): a detection that
    still lets the car act."""
    alarm_t = cols["onset"][ix] + cols["detection_delay"][ix]
    with np.errstate(invalid="ignore"):
        return det & (~crash | (alarm_t < cols["crash_time"][ix]))


def _detection_and_harm(cols: dict, sample: np.ndarray, ref_index: dict) -> tuple[list[dict], list[dict]]:
    """Detection and harm per (attack, magnitude, onset, design, deploy, fault) of the sample runs."""
    from .spec import CHANNEL_UNITS

    detection, harm = [], []
    for k, ix in _groups(cols, sample, _GROUP):
        base = dict(zip(_GROUP, k))
        i0 = int(ix[0])
        cls, ch = cols["class"][i0], cols["channel"][i0]
        base.update({"class": cls, "channel": ch or None, "unit": CHANNEL_UNITS.get(ch) if ch else None,
                     "knowledge": cols["knowledge"][i0] or None})
        nominal = ref_index.get(tuple(k[:5]) + ("none", "true"))
        crash = cols["crash"][ix]
        det = cols["detected"][ix]
        hrec = dict(base)
        hrec.update({"n": int(ix.size), "crash": proportion(crash), "min_gap": quantiles(cols["min_gap"][ix]),
                     "closing_speed": quantiles(cols["closing_speed"][ix][crash]),
                     "min_margin": quantiles(cols["min_margin"][ix]),
                     "crash_any_link": proportion(cols["crash_any_link"][ix]),
                     "min_gap_any_link": quantiles(cols["min_gap_any_link"][ix]),
                     "vehicles": sorted({int(v) for v in cols["vehicles"][ix]}),
                     "nominal": None if nominal is None else {x: nominal[x] for x in
                                                              ("crash", "closing_speed", "min_gap")}})
        if cls != "healthy":
            hrec["undetected_crash"] = proportion(crash & ~det)
            drec = dict(base)
            drec.update({"n": int(ix.size), "probability": proportion(det),
                         "alarm_before_onset": int(np.sum(cols["alarm_before_onset"][ix])),
                         "delay": quantiles(cols["detection_delay"][ix]),
                         "crash": proportion(crash), "undetected_crash": proportion(crash & ~det),
                         "detected_before_crash": proportion(_before_crash(cols, ix, det, crash)),
                         "detected_within_target": proportion(det & (cols["detection_delay"][ix] <= TARGET_DELAY_S)),
                         "nominal": None if nominal is None else {x: nominal[x] for x in
                                                                  ("detected", "detection_delay", "crash",
                                                                   "closing_speed", "min_gap")}})
            detection.append(drec)
        harm.append(hrec)
    return detection, harm


#: campaign.json's definitions of its terms
#: the issue's delay target for the target step sizes [s] (campaign.md "Targets")
TARGET_DELAY_S = 2.0

DEFINITIONS = {
    "false_alarm": "healthy run with any alarm on the monitored link; latched: still raised at the end",
    "detected": "alarm at some t >= onset on the monitored link",
    "detection_delay": "first alarm at t >= onset minus onset [s]; only runs without an alarm before "
                       "the onset",
    "detected_before_crash": "detected, and the first alarm at t >= onset came before the crash (or no crash)",
    "detected_within_target": "detected with a delay <= TARGET_DELAY_S = 2 s",
    "crash": "true gap of the monitored link <= 0; closing_speed = v_i - v_{i-1} at that sample [m/s]",
    "min_margin": "min over t >= t_transient and the 4 channels of min(thr_hi - nu_fil, nu_fil - thr_lo)",
    "ci95": "Clopper-Pearson exact binomial interval (scipy.stats.beta)",
    "reference": "the paper's single run: params file's r_tau, tau, seed, noise at its bound, link + 1 "
                 "cars, no fault, observer started at the true state",
    "start": "true: the observer starts at the true state (as platoon-smo simulate); measurement: from "
             "the first noisy measurement, as the bundle's smo_init_from_measurement",
    "deploy": "the detector that ran (see detectors): paper = option (a), the paper's T through the "
              "bundle's fault policy smo_update (the deployed detector); stabilised = option (b), the "
              "stabilised T through the same policy; residuals = option (c), option (a) with the finite-memory "
              "parity residuals in the bundle; legacy = the raw smo_step with the e1(0) = 0 "
              "thresholds and no plausibility limits (as platoon-smo simulate)",
    "armed_at": "first sample at t >= t_transient with the monitored link's detector armed [s]: the "
                "policy holds its alarm through the trust-point window and hold after a measurement "
                "start and after a gap (legacy: t_transient); the margins of a policy run count its "
                "armed samples only",
}


def aggregate(cols: dict, spec, versions: dict, builds: list[str]) -> dict:
    """The content of campaign.json (floats not yet rounded) from the run table ``cols`` (numpy columns)."""
    ok = cols["error"] == ""
    sample = (cols["role"] == "sample") & ok
    ref = (cols["role"] == "reference") & ok
    healthy = cols["class"] == "healthy"
    runs = _runs(cols, spec, ok)
    far = _false_alarms(cols, sample & healthy)
    reference, ref_index = _reference_runs(cols, ref)
    detection, harm = _detection_and_harm(cols, sample, ref_index)
    designs = sorted(set(cols["design"].tolist()))
    detectors = {d: plugins.detector(d) for d in sorted(set(cols["deploy"].tolist()))}
    out = {"name": spec.name, "spec_hash": spec.hash, "spec": spec.normalized, "versions": versions,
           "builds": builds, "detectors": detectors, "runs": runs, "false_alarm_rate": far, "detection": detection,
           "harm": harm, "reference_runs": reference,
           "margin_channels": {d: channel_names(d) for d in designs},
           "definitions": dict(DEFINITIONS)}
    if "blind_fraction" in cols and sweeps_loss(spec):
        out["blind_time"] = _blind_time(cols, sample, healthy)
        out["definitions"]["blind_fraction"] = (
            "share of the samples at t >= t_transient with the monitored link's detector not armed (the "
            "policy's phase is not NORMAL: a lost V2V message bridged, a trust-point window or hold); legacy 0")
    return out
