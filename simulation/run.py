"""Run scenarios end to end: build the loop, construct the attacks, simulate, check, write CSV and JSON.

Files (``DIR``):

* ``sim_<scenario>.csv``: columns ``t, gap, rel_speed, attack_u, attack_y1..attack_y4, nu_fil_1..4,
  threshold_1..4, alarm, estimate_1..4`` (the issue's list, in that order), followed by the additive
  ``threshold_lo_1..4`` (the lower threshold of `thm:threshold`'s mirror construction; the alarm uses
  both).  nu_fil, thresholds in y order (chosen design: rel_speed, z_gap, z_v, z_a), estimates in the
  order of Delta = [Delta u; Delta y2].  Decimated: one row every ``csv_every`` seconds (sample values
  at that instant), except ``alarm``, which is 1 if any sample since the previous row raised it.
* ``sim_<scenario>.json``: summary (first alarm, crash, final estimates, checks with margins, errata
  candidates), floats rounded to 12 significant digits, no timings: identical on every run.
  ``all_pass`` is three-valued (:func:`all_pass`): true when every check passes, false when one fails,
  null when none fails but some check is undecided (``pass`` null: "undecidable" estimate claims or a
  "vacuous" detection check), listed in ``undecided_checks``; a null is not a pass.
* ``sim_stealthy_reference.csv``: the imitated world of the stealthy scenario, same format.
* ``sim_<scenario>_links.csv`` (``vehicles`` > 2): every link's gap and relative speed and every car's speed
  and acceleration at the CSV rate (:func:`links_csv_text`).

Channels are named by :mod:`platoon_smo.common.channels` in the JSON; the numbered CSV columns (the issue's
list) carry the suffix index + 1, and the JSON's ``csv.column_names`` names each.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from platoon_smo.common.channels import channel_names, delta_names
from platoon_smo.common.errors import ParameterError
from platoon_smo.common.io import atomic_write_text, write_json
from platoon_smo.common.numbers import REPORT_SIG, fmt, rnd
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

__all__ = ["Outcome", "simulate", "all_pass", "write_csv", "csv_text", "links_csv_text", "links_csv_columns",
           "CSV_COLUMNS", "HEALTHY_SEEDS",
           "CSV_EVERY", "rounded"]



def csv_columns(p: int = 4, n_delta: int = 4) -> tuple[list[str], list[str]]:
    """(the issue's columns, the additive ``threshold_lo_*``) for an observer of p outputs and 1+h = n_delta
    estimates; ``attack_y1..4`` are always the four measurements [gap, rel_speed, v, a] of the loop."""
    main = (["t", "gap", "rel_speed", "attack_u"] + [f"attack_y{c}" for c in range(1, 5)]
            + [f"nu_fil_{c}" for c in range(1, p + 1)] + [f"threshold_{c}" for c in range(1, p + 1)] + ["alarm"]
            + [f"estimate_{c}" for c in range(1, n_delta + 1)])
    return main, [f"threshold_lo_{c}" for c in range(1, p + 1)]


#: the issue's columns, in order, for the paper's y~ (p = 4, h = 3); ``threshold_lo_1..4`` follow them
CSV_COLUMNS, _EXTRA_COLUMNS = csv_columns()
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
    """JSON-ready copy: numpy -> lists, floats to 12 significant digits, non-finite -> None."""
    if isinstance(obj, dict):
        return {str(k): rounded(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [rounded(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return rounded(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return rnd(obj, REPORT_SIG)
    return obj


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


def csv_text(res: LoopResult, sc: Scenario | None, every: int) -> str:
    """The CSV of one run (see the module docstring), REPORT_SIG significant digits."""
    rows = _rows(res, sc, every)
    main, extra = csv_columns(res.nu_fil.shape[1], res.estimate.shape[1])
    buf = io.StringIO()
    buf.write(",".join(main + extra) + "\n")
    alarm_col = main.index("alarm")
    for r in rows:
        buf.write(",".join(str(int(v)) if i == alarm_col else fmt(v) for i, v in enumerate(r)) + "\n")
    return buf.getvalue()


def _column_names(nd: NumericDesign) -> dict[str, str]:
    """{numbered CSV column: the name of its signal} (measurements, channels and attacks by name)."""
    outs = list(nd.model.outputs)
    chan = channel_names(outs, nd.ext.y1, nd.ext.y2)
    out = {f"attack_y{j + 1}": f"attack on {o}" for j, o in enumerate(MEASUREMENTS)}  # the loop's four
    for k, c in enumerate(chan):
        out.update({f"nu_fil_{k + 1}": f"nu_fil {c}", f"threshold_{k + 1}": f"threshold {c}",
                    f"threshold_lo_{k + 1}": f"threshold_lo {c}"})
    out.update({f"estimate_{k + 1}": f"estimate {d}" for k, d in enumerate(delta_names(outs, nd.ext.y2))})
    return out


def links_csv_columns(n: int) -> list[str]:
    """Columns of sim_<scenario>_links.csv for ``n`` vehicles: t, gap_j and rel_speed_j of links j = 1..n-1,
    v_c and a_c of cars c = 0..n-1."""
    return (["t"] + [f"gap_{j}" for j in range(1, n)] + [f"rel_speed_{j}" for j in range(1, n)]
            + [f"v_{c}" for c in range(n)] + [f"a_{c}" for c in range(n)])


def links_csv_text(res: LoopResult, L: float) -> str:
    """The CSV of every link and car of a run, at the decimated rate of ``res.states`` (REPORT_SIG digits)."""
    from .figures import link_signals

    sig = link_signals(res, L)
    n = res.states.shape[1]
    rows = np.column_stack([sig["t"], sig["gap"], sig["rel_speed"], sig["v"], sig["a"]])
    return ",".join(links_csv_columns(n)) + "\n" + "".join(",".join(fmt(v) for v in r) + "\n" for r in rows)


def write_csv(path: Path, res: LoopResult, sc: Scenario | None, every: int) -> Path:
    """Write :func:`csv_text` atomically."""
    return atomic_write_text(path, csv_text(res, sc, every))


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
    if not (np.isfinite(t_end) and t_end > T_ON + 5.0):
        raise ParameterError(f"t_end must exceed the attack onset {T_ON:g} s by at least 5 s; got {t_end!r}")
    if isinstance(vehicles, bool) or not isinstance(vehicles, (int, np.integer)) or vehicles < 2:
        raise ParameterError(f"--vehicles must be an integer >= 2; got {vehicles!r}")
    if isinstance(link, bool) or not isinstance(link, (int, np.integer)) or not 1 <= link <= vehicles - 1:
        raise ParameterError(f"--link must be in 1..{vehicles - 1} for {vehicles} vehicles; got {link!r}")
    every = int(round(csv_every / dt))
    if every < 1 or abs(every * dt - csv_every) > 1e-9 * csv_every:
        raise ParameterError(f"csv_every must be a positive multiple of dt = {dt:g} s; got {csv_every!r}")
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
            per_seed = []
            for s in range(seed, seed + healthy_seeds):
                r = healthy if s == seed else run(replace_seed(ctx.inputs(), s))
                c = check_scenario("healthy", nd, r, sc.delta, t_tr)["no_false_alarm"]
                per_seed.append({"seed": s, "pass": c["pass"], "margin": c["margin"],
                                 "margin_per_channel": c["margin_per_channel"],
                                 "vacuous_channels": c["vacuous_channels"],
                                 "first_alarm_time": c["first_alarm_time"]})
            margins = [p["margin"] for p in per_seed if p["margin"] is not None]
            checks["no_false_alarm_over_seeds"] = {
                "pass": all_pass({p["seed"]: p for p in per_seed}),
                "margin": min(margins) if margins else None,
                "seeds": per_seed, "what": f"no_false_alarm for seeds {seed}..{seed + healthy_seeds - 1}"}
        csv_name = f"sim_{nm}.csv"
        fa = int(res.first_alarm[link - 1])
        summary = {
            "scenario": nm, "description": sc.description,
            "design": {"order": list(nd.order), "h": nd.h,  # names: platoon_smo.common.channels
                       "channels_y": channel_names(nd.model.outputs, nd.ext.y1, nd.ext.y2),
                       "delta": delta_names(nd.model.outputs, nd.ext.y2)},
            "params": P.source, "dt": dt, "t_end": t_end, "method": P.method, "seed": seed,
            "vehicles": vehicles, "link": link, "attack_onset": ctx.t_on,
            "observer_config": loop.observer_config,
            "first_alarm_time": None if fa < 0 else fa * dt,
            "crash": crash_info(res),
            "final_estimates": res.estimate[-1], "final_attack": sc.delta[-1],
            "attack": sc.meta, "checks": checks,
            "all_pass": all_pass(checks),
            "undecided_checks": sorted(k for k, c in checks.items() if c["pass"] is None),
            "errata_candidates": _errata(nm, checks, csv_name),
            "csv": {"file": csv_name, "every_s": csv_every, "rows": len(range(0, K, every)),
                    "columns": sum(csv_columns(nd.p, 1 + nd.h), []),
                    "note": (f"decimated from dt = {dt:g} s to one row every {csv_every:g} s (sample values); "
                             "alarm = 1 if any sample since the previous row raised it; threshold_k is the "
                             "upper, threshold_lo_k the lower threshold; the suffix k of nu_fil_k, threshold_k, "
                             "threshold_lo_k, estimate_k and attack_yk is 1 + the index: 'column_names' "
                             "gives each its name (platoon_smo.common.channels)"),
                    "column_names": _column_names(nd)},
            "backend": res.backend,
        }
        if rows != tuple(range(len(MEASUREMENTS))):  # another sensor set: what the observer does not read
            summary["observer_reads"] = _observer_reads(nd, sc)
        if vehicles > 2:
            summary["links"] = _link_table(res)
            summary["links_csv"] = {"file": f"sim_{nm}_links.csv", "every_s": csv_every,
                                    "columns": links_csv_columns(vehicles),
                                    "note": "every link j = 1..N-1 (car j follows car j-1; gap_j [m], "
                                            "rel_speed_j = v_(j-1) - v_j [m/s], true values) and every car "
                                            "c = 0..N-1 (v_c [m/s], a_c [m/s^2]); car 0 leads"}
        if nm == "stealthy":
            summary["reference_csv"] = "sim_stealthy_reference.csv"
            summary["stealth_atol"] = STEALTH_ATOL
            summary["generator_variants"] = _stealthy_variants(ctx, sc.reference)
        outcomes[nm] = Outcome(sc, res, checks, rounded(summary))
        if out is not None:
            out = Path(out)
            write_csv(out / csv_name, res, sc, every)
            if vehicles > 2:
                atomic_write_text(out / f"sim_{nm}_links.csv", links_csv_text(res, float(P.L)))
            if nm == "stealthy":
                write_csv(out / "sim_stealthy_reference.csv", sc.reference, None, every)
            write_json(out / f"sim_{nm}.json", outcomes[nm].summary)
    return outcomes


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
