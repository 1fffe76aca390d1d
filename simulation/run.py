"""Run scenarios end to end: build the loop, construct the attacks, simulate, check, write CSV and JSON.

Files (``DIR``):

* ``sim_<scenario>.csv``: columns ``t, gap, rel_speed`` (true values), ``attack_u, attack_gap,
  attack_rel_speed, attack_v, attack_a`` (the injected attack on the received u_{i-1} and on each of the
  loop's four measurements), ``nu_fil_<channel>``, ``threshold_<channel>``, ``alarm``,
  ``estimate_<Delta>``, then the additive ``threshold_lo_<channel>`` (the lower threshold of
  `thm:threshold`'s mirror construction; the alarm uses both), in that order (:func:`csv_columns`).
  Channels in y order (chosen design: ``rel_speed, z_gap, z_v, z_a``), estimates in the order of
  Delta = [Delta u; Delta y2] (``Delta_u, Delta_gap, Delta_v, Delta_a``): every name is
  :func:`platoon_smo.common.channels.csv_column` of the design's channel and attack names, so another
  sensor set has other (or fewer) channel columns, named the same way.  Decimated: one row every
  ``csv_every`` seconds (sample values at that instant), except ``alarm``, which is 1 if any sample since
  the previous row raised it.
* ``sim_<scenario>.json``: summary (first alarm, crash, final estimates, checks with margins, errata
  candidates), floats rounded to 12 significant digits, no timings: identical on every run.
  ``all_pass`` is three-valued (:func:`all_pass`): true when every check passes, false when one fails,
  null when none fails but some check is undecided (``pass`` null: "undecidable" estimate claims or a
  "vacuous" detection check), listed in ``undecided_checks``; a null is not a pass.
* ``sim_stealthy_reference.csv``: the imitated world of the stealthy scenario, same format.
* ``sim_<scenario>_links.csv`` (``vehicles`` > 2): every link's gap and relative speed (``gap_link<j>``,
  ``rel_speed_link<j>``) and every car's speed and acceleration (``v_car<c>``, ``a_car<c>``) at the CSV rate
  (:func:`links_csv_text`).

The JSON's ``csv.columns`` lists the columns, ``csv.column_names`` describes each (with its unit), and
``csv.renamed_from`` maps every column name of the files written before the rename (``attack_y1..4``,
``nu_fil_k``, ``threshold_k``, ``threshold_lo_k``, ``estimate_k`` with k = index + 1; ``gap_j``, ``v_c``, ...
in the links CSV) to its name now, for readers of old files.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from platoon_smo.common.channels import channel_names, csv_column, delta_names, describe_column
from platoon_smo.common.errors import ParameterError
from platoon_smo.common.io import atomic_write_text, write_json
from platoon_smo.common.numbers import REPORT_SIG, fmt, round_json
from platoon_smo.designer.numeric import NumericDesign, numeric_design
from platoon_smo.designer.params import Params, load_params

from .checks import STEALTH_ATOL, check_scenario, crash_info
from .loop import MEASUREMENTS, LoopResult, observer_rows
from .plant import build_platoon
from .scenarios import (
    GENERATOR_VARIANTS,
    SCENARIOS,
    T_ON,
    Scenario,
    SimContext,
    build_scenario,
    stealthy_variant_inputs,
)

__all__ = ["Outcome", "simulate", "all_pass", "write_csv", "csv_text", "csv_columns", "design_csv_columns",
           "column_descriptions", "renamed_from", "links_csv_text", "links_csv_columns", "links_renamed_from",
           "CSV_COLUMNS", "HEALTHY_SEEDS", "CSV_EVERY", "rounded"]

#: the plain columns of sim_<scenario>.csv (not per channel): name -> description
_PLAIN = {"t": "time [s]", "gap": "true gap p_{i-1} - p_i - L of the recorded link [m]",
          "rel_speed": "true relative speed v_{i-1} - v_i of the recorded link [m/s]",
          "alarm": "1 if the detector raised an alarm at any sample since the previous row, else 0 [1]"}


def csv_columns(outputs, y1, y2) -> tuple[list[str], list[str]]:
    """(the columns, the additive ``threshold_lo_<channel>`` that follow them) of sim_<scenario>.csv for the
    design y1, y2 (1-based indices into ``outputs``); the ``attack_*`` columns are always u and the loop's four
    measurements :data:`~platoon_smo.simulation.loop.MEASUREMENTS`.

    >>> csv_columns(["gap", "rel_speed", "v"], [2], [1, 3])[0][3:]  # doctest: +NORMALIZE_WHITESPACE
    ['attack_u', 'attack_gap', 'attack_rel_speed', 'attack_v', 'attack_a', 'nu_fil_rel_speed', 'nu_fil_z_gap',
     'nu_fil_z_v', 'threshold_rel_speed', 'threshold_z_gap', 'threshold_z_v', 'alarm', 'estimate_Delta_u',
     'estimate_Delta_gap', 'estimate_Delta_v']
    """
    chan, delta = channel_names(outputs, y1, y2), delta_names(outputs, y2)
    main = (["t", "gap", "rel_speed"] + [csv_column("attack", m) for m in ("u",) + MEASUREMENTS]
            + [csv_column("nu_fil", c) for c in chan] + [csv_column("threshold", c) for c in chan] + ["alarm"]
            + [csv_column("estimate", d) for d in delta])
    return main, [csv_column("threshold_lo", c) for c in chan]


def design_csv_columns(nd: NumericDesign) -> list[str]:
    """Every column of sim_<scenario>.csv for the design ``nd``, in file order (:func:`csv_columns`)."""
    return sum(csv_columns(nd.model.outputs, nd.ext.y1, nd.ext.y2), [])


def column_descriptions(nd: NumericDesign) -> dict[str, str]:
    """{column of sim_<scenario>.csv: what it is, with its unit} (:func:`~platoon_smo.common.channels.describe_column`)."""
    outs = list(nd.model.outputs)
    per = ([("attack", m) for m in ("u",) + MEASUREMENTS]
           + [(q, c) for q in ("nu_fil", "threshold", "threshold_lo")
              for c in channel_names(outs, nd.ext.y1, nd.ext.y2)]
           + [("estimate", d) for d in delta_names(outs, nd.ext.y2)])
    desc = dict(_PLAIN) | {csv_column(q, n): describe_column(q, n) for q, n in per}
    return {c: desc[c] for c in design_csv_columns(nd)}


def renamed_from(nd: NumericDesign) -> dict[str, str]:
    """{column name of the files written before the rename: its name now} for the design ``nd`` (the old
    names numbered the channel, attack and estimate columns by index + 1)."""
    outs = list(nd.model.outputs)
    out = {f"attack_y{j + 1}": csv_column("attack", m) for j, m in enumerate(MEASUREMENTS)}
    for k, c in enumerate(channel_names(outs, nd.ext.y1, nd.ext.y2)):
        out.update({f"{q}_{k + 1}": csv_column(q, c) for q in ("nu_fil", "threshold", "threshold_lo")})
    out.update({f"estimate_{k + 1}": csv_column("estimate", d) for k, d in enumerate(delta_names(outs, nd.ext.y2))})
    return out


#: the columns, in order, for Sec. V's chosen design of Table 1's model (order 2134, h = 3);
#: ``threshold_lo_<channel>`` follow them
CSV_COLUMNS, _EXTRA_COLUMNS = csv_columns(MEASUREMENTS, (2,), (1, 3, 4))
#: seconds between CSV rows (decimation of the dt-rate record)
CSV_EVERY = 0.05
#: number of seeds of the healthy no-false-alarm check (seed, seed + 1, ...)
HEALTHY_SEEDS = 5

#: what each scenario's printed claim is (Sec. VI), for errata candidates
_CLAIMS = {
    "healthy": "thm:threshold: the threshold bounds the healthy EOI, no false detection",
    "quantifiable": "Sec. VI-C: the attacks are correctly estimated, not detected, and cause a low-speed crash",
    "stealthy": "Sec. VI-D / thm:undetectable: the EOI is unaffected, no estimate is correct, a high-speed crash",
    "nonstealthy": "Sec. VI-E: only Delta(3), Delta(4) estimated correctly, not detected, almost no effect",
}


def rounded(obj):
    """JSON-ready copy: numpy -> lists, floats to REPORT_SIG significant digits, non-finite -> None
    (:func:`platoon_smo.common.numbers.round_json`)."""
    return round_json(obj, REPORT_SIG)


@dataclass
class Outcome:
    """One simulated scenario."""

    scenario: Scenario
    result: LoopResult
    checks: dict
    summary: dict = field(default_factory=dict)


def _rows(res: LoopResult, sc: Scenario | None, every: int) -> np.ndarray:
    K = res.gap.shape[0]
    idx = np.arange(0, K, every)
    t = idx * res.dt
    if sc is not None:
        du, dy = sc.inputs.delta_u[idx], sc.inputs.delta_y[idx]
    else:
        du, dy = np.zeros(idx.size), np.zeros((idx.size, 4))
    # alarm: any alarm in (previous row, this row]; the first row is sample 0 alone
    c = np.concatenate([[0], np.cumsum(res.alarm.astype(np.int64))])
    prev = np.concatenate([[-1], idx[:-1]])
    alarm_any = ((c[idx + 1] - c[prev + 1]) > 0).astype(float)
    cols = [t, res.gap[idx], res.rel_speed[idx], du, dy, res.nu_fil[idx], res.threshold[idx], alarm_any,
            res.estimate[idx], res.threshold_lo[idx]]
    return np.column_stack([c if c.ndim == 2 else c[:, None] for c in cols])


def csv_text(res: LoopResult, sc: Scenario | None, every: int, nd: NumericDesign) -> str:
    """The CSV of one run of the design ``nd`` (see the module docstring), REPORT_SIG significant digits.

    Raises
    ------
    ParameterError
        If the run's channels or estimates do not match the design's.
    """
    main, extra = csv_columns(nd.model.outputs, nd.ext.y1, nd.ext.y2)
    if res.nu_fil.shape[1] != len(extra) or res.estimate.shape[1] != 1 + nd.h:
        raise ParameterError(f"the run has {res.nu_fil.shape[1]} channels and {res.estimate.shape[1]} estimates, "
                             f"its design {len(extra)} and {1 + nd.h}: not a run of this design")
    rows = _rows(res, sc, every)
    buf = io.StringIO()
    buf.write(",".join(main + extra) + "\n")
    alarm_col = main.index("alarm")
    for r in rows:
        buf.write(",".join(str(int(v)) if i == alarm_col else fmt(v) for i, v in enumerate(r)) + "\n")
    return buf.getvalue()


def links_csv_columns(n: int) -> list[str]:
    """Columns of sim_<scenario>_links.csv for ``n`` vehicles: t, gap_link<j> and rel_speed_link<j> of links
    j = 1..n-1, v_car<c> and a_car<c> of cars c = 0..n-1.

    >>> links_csv_columns(2)
    ['t', 'gap_link1', 'rel_speed_link1', 'v_car0', 'v_car1', 'a_car0', 'a_car1']
    """
    return (["t"] + [csv_column(q, f"link{j}") for q in ("gap", "rel_speed") for j in range(1, n)]
            + [csv_column(q, f"car{c}") for q in ("v", "a") for c in range(n)])


def links_renamed_from(n: int) -> dict[str, str]:
    """{column name of sim_<scenario>_links.csv before the rename (gap_j, rel_speed_j, v_c, a_c): its name now}."""
    old = ([f"{q}_{j}" for q in ("gap", "rel_speed") for j in range(1, n)]
           + [f"{q}_{c}" for q in ("v", "a") for c in range(n)])
    return dict(zip(old, links_csv_columns(n)[1:]))


def links_csv_text(res: LoopResult, L: float) -> str:
    """The CSV of every link and car of a run, at the decimated rate of ``res.states`` (REPORT_SIG digits)."""
    from .figures import link_signals

    sig = link_signals(res, L)
    n = res.states.shape[1]
    rows = np.column_stack([sig["t"], sig["gap"], sig["rel_speed"], sig["v"], sig["a"]])
    return ",".join(links_csv_columns(n)) + "\n" + "".join(",".join(fmt(v) for v in r) + "\n" for r in rows)


def write_csv(path: Path, res: LoopResult, sc: Scenario | None, every: int, nd: NumericDesign) -> Path:
    """Write :func:`csv_text` atomically."""
    return atomic_write_text(path, csv_text(res, sc, every, nd))


def _link_table(res: LoopResult) -> list[dict]:
    out = []
    for j in range(res.first_alarm.size):
        fa, fc = int(res.first_alarm[j]), int(res.first_crash[j])
        out.append({"link": j + 1, "first_alarm_time": None if fa < 0 else fa * res.dt,
                    "crash_time": None if fc < 0 else fc * res.dt,
                    "crash_rel_speed": None if fc < 0 else float(res.crash_rel_speed[j]),
                    "min_gap": float(res.min_gap[j])})
    return out


def all_pass(checks: dict) -> bool | None:
    """A scenario's verdict from its checks' ``pass`` values: False if any check fails (False); else
    None if any check is undecided (null: "undecidable" or "vacuous", no evidence either way); else True.
    A null is never counted as a pass."""
    vals = [c["pass"] for c in checks.values()]
    if any(v is False for v in vals):
        return False
    if any(v is None for v in vals):
        return None
    return True


def _errata(name: str, checks: dict, csv_name: str) -> list[dict]:
    """Erratum candidates of one scenario: failed checks, undecidable checks, and the channels where the
    `thm:attack_est` bound is too large for the scenario's attack to be judged (computed from the checks)."""
    found = []
    for key, c in checks.items():
        if not (isinstance(c, dict) and "pass" in c):
            continue
        if c["pass"] is False:
            found.append({"id": f"sim:{name}/{key}", "where": _CLAIMS[name], "printed": c.get("what"),
                          "found": f"fails with margin {c.get('margin')}",
                          "evidence": f"{csv_name} and this file's checks.{key}"})
        elif c["pass"] is None:
            found.append({"id": f"sim:{name}/{key}/{c.get('status', 'undecided')}", "where": _CLAIMS[name],
                          "printed": c.get("what"),
                          "found": (f"not decidable from the simulation ({c.get('status')}): "
                                    + "; ".join(f"{d['channel']}: {d['status']}" for d in c.get("channels", [])
                                                if isinstance(d, dict) and "status" in d)),
                          "evidence": f"{csv_name} and this file's checks.{key}"})
    # channels carrying an attack on which the bound cannot tell the attack from a zero estimate
    seen = {}
    for key, c in checks.items():
        for d in (c.get("channels") or []) if isinstance(c, dict) and "decide_factor" in c else []:
            a, b = d.get("attack_min_abs"), d.get("bound")
            if a is not None and b is not None and a > 0 and not d.get("attack_exceeds_bound"):
                seen.setdefault(d["channel"], (a, b, key, c["decide_factor"]))
    if seen:
        terms = next(c["bound_terms"] for c in checks.values() if isinstance(c, dict) and "bound_terms" in c)
        absM, eta = np.asarray(terms["abs_M"], dtype=float), np.asarray(terms["eta_bar"], dtype=float)

        def _src(ch):
            j = int(ch[len("Delta("):-1]) - 1
            contrib = absM[j] * eta
            q = int(np.argmax(contrib))
            return (f"{rounded(float(contrib[q]))} of it from |M_{j + 1}{q + 1}| eta_bar({q + 1}) = "
                    f"{rounded(float(absM[j, q]))} * {rounded(float(eta[q]))}")

        parts = [f"{ch}: bound {b} ({_src(ch)}) vs min |Delta| {a} over the final window (checks.{key})"
                 for ch, (a, b, key, _) in sorted(seen.items())]
        k = next(iter(seen.values()))[3]
        found.append({"id": f"sim:{name}/attack_est_bound_resolution", "where": "thm:attack_est with Table I",
                      "printed": "thm:attack_est: |Delta_hat - Delta| <= |M| eta_bar once sliding",
                      "found": ("the thm:attack_est bound |M| eta_bar (from Table I's eta_bar = "
                                f"{terms['eta_bar']}) is not smaller than the attack by the factor {k:g} on "
                                + "; ".join(parts) + ": a zero estimate and the true attack both lie within "
                                "(or near) the bound there, so these estimates cannot be judged by the theorem"),
                      "evidence": f"{csv_name} and this file's checks (channels, bound_terms)"})
    return found


def simulate(names, params: Params | None = None, out: Path | None = None, seed: int | None = None,
             vehicles: int = 2, link: int = 1, t_end: float | None = None, dt: float | None = None,
             build_root=None, csv_every: float = CSV_EVERY, nd: NumericDesign | None = None,
             healthy_seeds: int = HEALTHY_SEEDS) -> dict[str, Outcome]:
    """Simulate the named scenarios (the compiled loop), check them, and write the files into ``out``.

    Parameters
    ----------
    names : scenario names (subset of :data:`~platoon_smo.simulation.scenarios.SCENARIOS`)
    params : Params; default Table 1
    out : output directory; None writes nothing
    seed : noise seed; default ``[simulation].seed``
    vehicles : N >= 2 cars; the attack and the recorded channels are on ``link``
    link : attacked link j (car j observes car j-1), 1 <= j <= N-1
    t_end, dt : horizon and sample time; default the [simulation] table
    build_root : driver build cache (see :mod:`.driver`)
    csv_every : seconds between CSV rows
    nd : the numeric design; default the chosen design at ``params``
    healthy_seeds : seeds of the healthy check

    Raises
    ------
    ParameterError
        Unknown scenario, bad N, link, horizon or decimation.
    """
    from .driver import build_driver

    names = list(names)
    for nm in names:
        if nm not in SCENARIOS:
            raise ParameterError(f"unknown scenario {nm!r}; expected one of {list(SCENARIOS) + ['all']}")
    P = params or load_params()
    nd = nd or numeric_design(params=P)
    dt = float(P.dt if dt is None else dt)
    t_end = float(P.t_end if t_end is None else t_end)
    seed = int(P.seed if seed is None else seed)
    every = _checked_run(t_end, vehicles, link, csv_every, dt)
    platoon = build_platoon(P, vehicles, dt)
    loop = build_driver(nd, dt, P.method, build_root)
    K = int(round(t_end / dt))
    run = lambda inp: loop.run(platoon, inp)  # noqa: E731
    ctx = SimContext(P, nd, platoon, run, K, seed, link=link, decimate=every)
    t_tr = float(loop.bundle_summary["default_config"]["t_transient"])
    rows = observer_rows(nd)
    healthy = run(ctx.inputs())
    outcomes: dict[str, Outcome] = {}
    for nm in names:
        sc = build_scenario(nm, ctx, healthy)
        res = healthy if nm == "healthy" else run(sc.inputs)
        res.extra["t_on"] = ctx.t_on
        checks = check_scenario(nm, nd, res, sc.delta, t_tr, healthy=healthy, reference=sc.reference)
        if nm == "healthy":
            checks["no_false_alarm_over_seeds"] = _healthy_over_seeds(ctx, sc, healthy, t_tr, healthy_seeds)
        summary = _summary(nm, sc, res, checks, ctx, loop, dt=dt, t_end=t_end, vehicles=vehicles, csv_every=csv_every)
        if rows != tuple(range(len(MEASUREMENTS))):  # another sensor set: what the observer does not read
            summary["observer_reads"] = _observer_reads(nd, sc)
        if vehicles > 2:
            summary["links"] = _link_table(res)
            summary["links_csv"] = _links_csv_meta(nm, vehicles, csv_every)
        if nm == "stealthy":
            summary["reference_csv"] = "sim_stealthy_reference.csv"
            summary["stealth_atol"] = STEALTH_ATOL
            summary["generator_variants"] = _stealthy_variants(ctx, sc.reference)
        outcomes[nm] = Outcome(sc, res, checks, rounded(summary))
        if out is not None:
            _write_scenario(Path(out), nm, outcomes[nm], ctx, vehicles)
    return outcomes


def _checked_run(t_end: float, vehicles, link, csv_every: float, dt: float) -> int:
    """The samples between CSV rows, after checking the horizon, the platoon size, the link and the decimation."""
    if not (np.isfinite(t_end) and t_end > T_ON + 5.0):
        raise ParameterError(f"t_end must exceed the attack onset {T_ON:g} s by at least 5 s; got {t_end!r}")
    if isinstance(vehicles, bool) or not isinstance(vehicles, (int, np.integer)) or vehicles < 2:
        raise ParameterError(f"--vehicles must be an integer >= 2; got {vehicles!r}")
    if isinstance(link, bool) or not isinstance(link, (int, np.integer)) or not 1 <= link <= vehicles - 1:
        raise ParameterError(f"--link must be in 1..{vehicles - 1} for {vehicles} vehicles; got {link!r}")
    every = int(round(csv_every / dt))
    if every < 1 or abs(every * dt - csv_every) > 1e-9 * csv_every:
        raise ParameterError(f"csv_every must be a positive multiple of dt = {dt:g} s; got {csv_every!r}")
    return every


def _healthy_over_seeds(ctx: SimContext, sc: Scenario, healthy: LoopResult, t_tr: float, healthy_seeds: int) -> dict:
    """The check no_false_alarm_over_seeds: no_false_alarm of the healthy run for ``healthy_seeds`` seeds."""
    seed = ctx.seed
    per_seed = []
    for s in range(seed, seed + healthy_seeds):
        r = healthy if s == seed else ctx.run(replace_seed(ctx.inputs(), s))
        c = check_scenario("healthy", ctx.nd, r, sc.delta, t_tr)["no_false_alarm"]
        per_seed.append({"seed": s, "pass": c["pass"], "margin": c["margin"],
                         "margin_per_channel": c["margin_per_channel"],
                         "vacuous_channels": c["vacuous_channels"],
                         "first_alarm_time": c["first_alarm_time"]})
    margins = [p["margin"] for p in per_seed if p["margin"] is not None]
    return {"pass": all_pass({p["seed"]: p for p in per_seed}),
            "margin": min(margins) if margins else None,
            "seeds": per_seed, "what": f"no_false_alarm for seeds {seed}..{seed + healthy_seeds - 1}"}


def _summary(nm: str, sc: Scenario, res: LoopResult, checks: dict, ctx: SimContext, loop, *, dt: float,
             t_end: float, vehicles, csv_every: float) -> dict:
    """sim_<scenario>.json before rounding: the run, its first alarm, crash, estimates, checks and CSV columns."""
    nd, P = ctx.nd, ctx.params
    csv_name = f"sim_{nm}.csv"
    fa = int(res.first_alarm[ctx.link - 1])
    return {
        "scenario": nm, "description": sc.description,
        "design": {"order": list(nd.order), "h": nd.h,  # names: platoon_smo.common.channels
                   "channels_y": channel_names(nd.model.outputs, nd.ext.y1, nd.ext.y2),
                   "delta": delta_names(nd.model.outputs, nd.ext.y2)},
        "params": P.source, "dt": dt, "t_end": t_end, "method": P.method, "seed": ctx.seed,
        "vehicles": vehicles, "link": ctx.link, "attack_onset": ctx.t_on,
        "observer_config": loop.observer_config,
        "first_alarm_time": None if fa < 0 else fa * dt,
        "crash": crash_info(res),
        "final_estimates": res.estimate[-1], "final_attack": sc.delta[-1],
        "attack": sc.meta, "checks": checks,
        "all_pass": all_pass(checks),
        "undecided_checks": sorted(k for k, c in checks.items() if c["pass"] is None),
        "errata_candidates": _errata(nm, checks, csv_name),
        "csv": {"file": csv_name, "every_s": csv_every, "rows": len(range(0, ctx.n_steps, ctx.decimate)),
                "columns": design_csv_columns(nd),
                "note": (f"decimated from dt = {dt:g} s to one row every {csv_every:g} s (sample values); "
                         "alarm = 1 if any sample since the previous row raised it; threshold_<channel> is "
                         "the upper, threshold_lo_<channel> the lower threshold; every column is named "
                         "<quantity>_<signal> by platoon_smo.common.channels.csv_column, 'column_names' "
                         "describes each with its unit; 'renamed_from' maps the numbered names of files "
                         "written before the rename (attack_yk, nu_fil_k, threshold_k, threshold_lo_k, "
                         "estimate_k, k = index + 1) to these"),
                "column_names": column_descriptions(nd), "renamed_from": renamed_from(nd)},
        "backend": res.backend,
    }


def _links_csv_meta(nm: str, vehicles: int, csv_every: float) -> dict:
    """The summary's ``links_csv`` entry: the file of every link and car of a platoon of more than two cars."""
    return {"file": f"sim_{nm}_links.csv", "every_s": csv_every,
            "columns": links_csv_columns(vehicles),
            "note": "every link j = 1..N-1 (car j follows car j-1; gap_link<j> [m], "
                    "rel_speed_link<j> = v_(j-1) - v_j [m/s], true values) and every car "
                    "c = 0..N-1 (v_car<c> [m/s], a_car<c> [m/s^2]); car 0 leads; "
                    "'renamed_from' maps the names of files written before the rename "
                    "(gap_j, rel_speed_j, v_c, a_c) to these",
            "renamed_from": links_renamed_from(vehicles)}


def _write_scenario(out: Path, nm: str, o: Outcome, ctx: SimContext, vehicles) -> None:
    """The files of one scenario in ``out``: its CSV (and links CSV, stealthy reference) and its JSON."""
    every, nd = ctx.decimate, ctx.nd
    write_csv(out / f"sim_{nm}.csv", o.result, o.scenario, every, nd)
    if vehicles > 2:
        atomic_write_text(out / f"sim_{nm}_links.csv", links_csv_text(o.result, float(ctx.params.L)))
    if nm == "stealthy":
        write_csv(out / "sim_stealthy_reference.csv", o.scenario.reference, None, every, nd)
    write_json(out / f"sim_{nm}.json", o.summary)


def _observer_reads(nd: NumericDesign, sc: Scenario) -> dict:
    """Which of the four measurements the observer reads, and the attacked ones it does not (the controller
    still does)."""
    rows = observer_rows(nd)
    hit = [MEASUREMENTS[c] for c in range(len(MEASUREMENTS)) if np.any(sc.inputs.delta_y[:, c] != 0)]
    unread = [m for m in hit if MEASUREMENTS.index(m) not in rows]
    zb = sc.inputs.zeta_bar
    return {"measurements": list(MEASUREMENTS), "observer_reads": [MEASUREMENTS[r] for r in rows],
            "noise_bound": {m: float(zb[c]) for c, m in enumerate(MEASUREMENTS)},
            "noise_note": "a measurement outside the model has no zeta_bar in the parameters: noise-free (0)",
            "attacked_measurements": hit, "attacked_not_read": unread,
            "note": ("the controller reads all four measurements; the observer only its model's outputs"
                     + (f": the attack on {unread} reaches the controller but not the detector" if unread
                        else "; this scenario attacks no measurement the observer does not read"))}


def _stealthy_variants(ctx: SimContext, ref: LoopResult) -> dict:
    """The stealthy attack straight from the generator formulas (no difference construction), against the
    imitated world: evidence for the errata ``thm:undetectable/delta2_sign`` and ``thm:undetectable/tau``."""
    out = {}
    for v in GENERATOR_VARIANTS:
        inp, _ = stealthy_variant_inputs(ctx, v)
        r = ctx.run(inp)
        j = ctx.link - 1
        fa, fc = int(r.first_alarm[j]), int(r.first_crash[j])
        out[v] = {"max_abs_diff_nu_fil": np.max(np.abs(r.nu_fil - ref.nu_fil), axis=0),
                  "max_abs_diff_y_meas": np.max(np.abs(r.y_meas - ref.y_meas), axis=0),
                  "max_abs_diff_u_recv": float(np.max(np.abs(r.u_recv - ref.u_recv))),
                  "min_margin_to_thresholds": np.minimum((r.threshold - r.nu_fil).min(axis=0),
                                                         (r.nu_fil - r.threshold_lo).min(axis=0)),
                  "first_alarm_time": None if fa < 0 else fa * r.dt,
                  "crash_time": None if fc < 0 else fc * r.dt,
                  "crash_rel_speed": None if fc < 0 else float(r.crash_rel_speed[j])}
    out["note"] = ("generator_true: Delta u = tau_{i-1} y1'' + y1' sampled at t_k, Delta gap = +int y1; "
                   "generator_nominal: tau_hat instead; printed: thm:undetectable statement 3 as printed "
                   "(tau_hat, dDelta_(2)/dt = -Delta y1) in our output convention.  Differences are against "
                   "the imitated world (sim_stealthy_reference.csv).")
    return out


def replace_seed(inputs, seed: int):
    """The same loop inputs with another noise seed."""
    from dataclasses import replace

    return replace(inputs, seed=int(seed))
