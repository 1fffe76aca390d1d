"""Files of ``platoon-smo attack``: the optimal attack (CSV), its re-simulation (CSV in the format of
``simulate``), and a deterministic summary (JSON, Markdown) against the paper's hand-crafted attack.

Floats from numerics are rounded to 12 significant digits; nothing depends on the clock.
"""

from __future__ import annotations

import io

import numpy as np

from platoon_smo.common.channels import channel_names, csv_column
from platoon_smo.common.numbers import fmt, readable, show
from platoon_smo.common.numbers import rnd_floats as _r

from .envelope import envelope_json
from .model import ATTACK_NAMES
from .program import ClassResult
from .spec import SOLVERS

__all__ = ["program_csv", "program_columns", "program_renamed_from", "resim_csv", "class_summary", "markdown"]


def program_columns(nd) -> tuple[str, ...]:
    """Columns of attack_<class>.csv for the design ``nd``: t, the attacks, gap, rel_speed, then nu_fil, nu_eq
    and threshold per channel of y (:func:`platoon_smo.common.channels.csv_column`)."""
    chan = channel_names(nd.model.outputs, nd.ext.y1, nd.ext.y2)
    return (("t",) + ATTACK_NAMES + ("gap", "rel_speed")
            + tuple(csv_column(q, c) for q in ("nu_fil", "nu_eq", "threshold") for c in chan))


def _csv(header, rows: np.ndarray, ints=()) -> str:
    buf = io.StringIO()
    buf.write(",".join(header) + "\n")
    for row in rows:
        buf.write(",".join(str(int(v)) if j in ints else fmt(v) for j, v in enumerate(row)) + "\n")
    return buf.getvalue()


def program_renamed_from(nd) -> dict[str, str]:
    """{column name of attack_<class>.csv before the rename (attack_yk, nu_fil_k, nu_eq_k, threshold_k with
    k = index + 1): its name now}."""
    chan = channel_names(nd.model.outputs, nd.ext.y1, nd.ext.y2)
    out = {f"attack_y{j}": a for j, a in enumerate(ATTACK_NAMES[1:], start=1)}
    out.update({f"{q}_{k + 1}": csv_column(q, c) for q in ("nu_fil", "nu_eq", "threshold") for k, c in enumerate(chan)})
    return out


def program_csv(cr: ClassResult, sol) -> str:
    """The optimal attack at the program's samples up to the event, with the program's predictions.

    Columns (:func:`program_columns`): t, attack_u, attack_gap, attack_rel_speed, attack_v, attack_a (right
    limits, the last row the left limit), gap, rel_speed (true, predicted), nu_fil_<channel>, nu_eq_<channel>
    (y order, predicted), threshold_<channel> (the bound the program enforced: threshold_fraction x envelope).
    """
    m, spec = cr.disc.model, cr.spec
    k = sol.k
    Xs = sol.X[: k + 1]
    Ws = np.vstack([sol.W[:k], sol.W[k - 1:k]])
    t = spec.start + spec.dt * np.arange(k + 1)
    att = m.out("attack", Xs, Ws)
    cols = [t[:, None], att, m.out("gap", Xs, Ws), m.out("rel_speed", Xs, Ws), m.out("nu_fil", Xs, Ws),
            m.out("nu_eq", Xs, Ws), np.repeat((cr.threshold * spec.threshold_fraction)[None, :], k + 1, axis=0)]
    return _csv(program_columns(m.nd), np.hstack(cols))


def resim_csv(rs, nd, every: float | None = None) -> str:
    """The re-simulation of an attack on the design ``nd``, written by ``simulate``'s own writer
    (:func:`platoon_smo.simulation.run.csv_text`): same columns, decimation (one row every ``every`` s, default
    its CSV_EVERY) and number format."""
    from types import SimpleNamespace

    from platoon_smo.simulation.run import CSV_EVERY as SIM_EVERY
    from platoon_smo.simulation.run import csv_text

    dt = rs.result.dt
    n = max(1, int(round((SIM_EVERY if every is None else every) / dt)))
    return csv_text(rs.result, SimpleNamespace(inputs=rs.inputs), n, nd)


def _harm(cr: ClassResult) -> dict:
    spec = cr.spec
    b = cr.best
    out = {"first_possible_crash_time": None if cr.first_crash_k is None else _r(spec.start + cr.first_crash_k * spec.dt),
           "min_gap_program": {"time": _r(spec.start + cr.min_gap.k * spec.dt), "gap": _r(cr.min_gap.value)}}
    if cr.crash is not None:
        out.update({"kind": "crash_speed", "crash_time": _r(spec.start + b.k * spec.dt),
                    "closing_speed_at_crash": _r(b.value),
                    # the best event sample is the last one: a longer --horizon gives a faster crash
                    "at_horizon_end": bool(b.k == spec.N)})
    else:
        out.update({"kind": "min_gap", "crash_time": None, "closing_speed_at_crash": None,
                    "min_gap": _r(b.value), "min_gap_time": _r(spec.start + b.k * spec.dt)})
    return out


def class_summary(cr: ClassResult, tc, rs=None, hand=None, resim_note: str | None = None) -> dict:
    """The summary of one class (deterministic; floats rounded to 12 significant digits)."""
    spec, nd = cr.spec, cr.disc.model.nd
    b = cr.best
    m = cr.disc.model
    att = m.out("attack", b.X[:-1], b.W)[: b.k]
    doc = {
        "class": spec.cls,
        "design": {"order": list(nd.order), "h": nd.h,  # names: platoon_smo.common.channels
                   "y_channels": channel_names(nd.model.outputs, nd.ext.y1, nd.ext.y2)},
        "program": {
            "start": _r(spec.start), "horizon": _r(spec.horizon), "dt": _r(spec.dt), "sweep": _r(spec.sweep),
            "slide_fraction": _r(spec.slide_fraction), "threshold_fraction": _r(spec.threshold_fraction),
            "clearance": _r(spec.clearance), "clearance_window": _r(spec.clearance_window),
            "decision_inputs": list(m.gen.w_names), "generator_states": list(m.gen.g_names),
            "threshold_used": _r(cr.threshold * spec.threshold_fraction),
            "solver": SOLVERS[spec.solver], "n_programs": len(cr.sweep),
            "statuses": sorted({s[2] for s in cr.sweep}),
            "event_samples": [{"objective": o, "time": _r(spec.start + k * spec.dt), "status": st, "value": _r(v)}
                              for o, k, st, v in cr.sweep],
            "verification": _round_tree(b.verification),
            "max_abs_attack": dict(zip(ATTACK_NAMES, _r(np.abs(att).max(axis=0)))),
        },
        "threshold_envelope": envelope_json(tc),
        "harm": _harm(cr),
        "csv": {"file": f"attack_{spec.cls}.csv", "columns": list(program_columns(nd)),
                "renamed_from": program_renamed_from(nd),
                "note": ("every column is named <quantity>_<signal> (platoon_smo.common.channels.csv_column); "
                         "'renamed_from' maps the numbered names of files written before the rename (attack_yk, "
                         "nu_fil_k, nu_eq_k, threshold_k, k = index + 1) to these; 'resim' (if re-simulated): "
                         "attack_<class>_resim.csv, in the columns of simulate's sim_<scenario>.csv")},
    }
    if rs is not None:
        from platoon_smo.simulation.run import design_csv_columns, renamed_from

        doc["resimulation"] = {"done": True, **_round_tree(rs.metrics), "model_error": _round_tree(rs.model_error)}
        doc["csv"]["resim"] = {"file": f"attack_{spec.cls}_resim.csv", "columns": design_csv_columns(nd),
                               "renamed_from": renamed_from(nd)}
    else:
        doc["resimulation"] = {"done": False, "reason": resim_note or "not run"}
    doc["handcrafted"] = _round_tree(hand) if hand is not None else None
    doc["comparison"] = _comparison(doc)
    return doc


def _round_tree(x):
    if isinstance(x, dict):
        return {str(k): _round_tree(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_round_tree(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return _r(x)
    return x


def _comparison(doc: dict) -> dict:
    rs, hand = doc["resimulation"], doc["handcrafted"]
    row = lambda d: None if not d or d.get("done") is False else {  # noqa: E731
        "undetected": d.get("undetected"), "crash_time": d.get("crash_time"),
        "closing_speed_at_crash": d.get("closing_speed_at_crash"), "min_gap": d.get("min_gap"),
        "threshold_margin": d.get("threshold_margin")}
    return {"optimal_program": {"crash_time": doc["harm"].get("crash_time"),
                                "closing_speed_at_crash": doc["harm"].get("closing_speed_at_crash"),
                                "min_gap": doc["harm"].get("min_gap"),
                                "threshold_margin": _r(min(doc["program"]["verification"]["envelope_margin_min"]))},
            "optimal_resimulated": row(rs), "handcrafted": row(hand)}


def _fmt(v, unit=""):
    """A number of the markdown report (platoon_smo.common.numbers.show: 4 significant digits, no None)."""
    return "—" if v is None else show(v) + unit


def markdown(docs: list[dict]) -> str:
    """One Markdown report for the classes in ``docs``."""
    lines = ["# Worst-case undetected attacks", "",
             "Each attack maximises the harm while the EOI stays below the healthy threshold envelope of "
             "`thm:threshold` (times the threshold fraction), with |Delta| <= Delta_bar and the observer sliding. "
             "Harm is the closing speed v_i - v_{i-1} at the first contact (gap <= 0) when a crash is possible "
             "within the horizon, else the minimum gap. `resimulated` is the same attack in the compiled loop "
             "(generated C observer, noise, event-based threshold); `hand-crafted` is the paper's attack of "
             "the class (Sec. VI) as `simulate --scenario CLASS` runs it: the same run as sim_CLASS.json, "
             "hence the same numbers (its steps are sized on the room the healthy run over the whole "
             "simulation horizon leaves below the thresholds, so it is not re-sized on the attack window). "
             "Margin = min over the run of the distance of nu_fil to the nearer threshold (positive: "
             "undetected with that much room).", ""]
    for d in docs:
        c = d["comparison"]
        lines += [f"## {d['class']}", "",
                  f"Program: {d['program']['n_programs']} LPs, statuses {show(d['program']['statuses'])}, "
                  f"window {show(d['program']['start'])} s + {show(d['program']['horizon'])} s at dt = "
                  f"{show(d['program']['dt'])} s; threshold used {show(d['program']['threshold_used'])}.", "",
                  *([f"The worst crash found is at the end of the window (event sample = horizon): the harm grows "
                     f"with `--horizon`, so {_fmt(d['harm']['closing_speed_at_crash'])} m/s is a lower bound for longer "
                     "attacks.", ""] if d["harm"].get("at_horizon_end") else []),
                  "| attack | undetected | crash time [s] | closing speed [m/s] | min gap [m] | threshold margin |",
                  "|---|---|---|---|---|---|"]
        op = c["optimal_program"]
        lines.append(f"| optimal (program; margin to the envelope) | yes (by construction) | {_fmt(op['crash_time'])} | "
                     f"{_fmt(op['closing_speed_at_crash'])} | {_fmt(op['min_gap'])} | {_fmt(op['threshold_margin'])} |")
        for name, key in (("optimal (re-simulated)", "optimal_resimulated"), ("hand-crafted (paper)", "handcrafted")):
            r = c[key]
            if r is None:
                lines.append(f"| {name} | not run | | | | |")
            else:
                lines.append(f"| {name} | {_fmt(r['undetected'])} | {_fmt(r['crash_time'])} | "
                             f"{_fmt(r['closing_speed_at_crash'])} | {_fmt(r['min_gap'])} | {_fmt(r['threshold_margin'])} |")
        if d["resimulation"].get("done") is False:
            lines += ["", f"Re-simulation not done: {d['resimulation']['reason']}"]
        else:
            me = d["resimulation"]["model_error"]
            lines += ["", f"Program vs noiseless compiled loop: max |nu_fil error| per channel "
                          f"{show(me['max_abs_nu_fil_error'])}, max |gap error| {show(me['max_abs_gap_error'])} m."]
        h = d.get("handcrafted")
        if h and h.get("exceeds_Delta_bar"):
            lines += ["", f"The hand-crafted attack exceeds Delta_bar before the crash (max |Delta| = "
                          f"{show(h['max_abs_Delta'])} until {show(h.get('max_abs_Delta_until_time'))} s, `ass:bound`); "
                          "the optimal one respects it."]
        lines.append("")
    return readable("\n".join(lines))  # 4 significant digits, no Python reprs
