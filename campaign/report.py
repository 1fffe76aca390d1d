"""campaign.md and the figures of a campaign, from campaign.json alone (deterministic, no timings).

* ``fig_detection.png``: detection probability against the attack magnitude, one panel per attack,
  with its Clopper-Pearson 95 % band; the paper's single run (nominal point) marked.
* ``fig_harm.png``: per attack and magnitude, the probability of contact (gap <= 0), the smallest gap with the
  drive stopped at contact (the simulation has no collision model: the gap of a run in contact goes on below 0,
  so it is clipped at 0, which for quantiles is exact) and the closing speed at contact (box: quartiles,
  whiskers: 5 % and 95 %).
* ``fig_false_alarm.png``: false-alarm rate against the noise level (fraction of zeta_bar), 95 % bars.
"""

from __future__ import annotations

import io
from pathlib import Path

from platoon_smo.common.io import atomic_write_bytes, atomic_write_text

__all__ = ["write_report", "markdown", "findings", "FIGURES", "DETECT_P", "targets", "TARGET_SIZES",
           "TARGET_P"]

FIGURES = ("fig_detection.png", "fig_false_alarm.png", "fig_harm.png")


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, metadata={"Software": None})
    return buf.getvalue()


def _f(x, fmt="{:.3g}"):
    return "–" if x is None else fmt.format(x)


def _ci(p):
    if p is None or p.get("ci95") is None:
        return "–"
    lo, hi = p["ci95"]
    return f"{_f(p['estimate'])} [{_f(lo)}, {_f(hi)}]"


#: a step size counts as "detected" when the lower end of its 95 % interval of P(detect) reaches this
DETECT_P = 0.9


def _rate(p) -> str:
    return f"{p['k']} of {p['n']} ({_ci(p)})"


def findings(s: dict) -> list[str]:
    """What the campaign says, read from campaign.json alone (the "Findings" section of campaign.md):
    false alarms per healthy attack and detector, the raw step against the policy from the same start,
    the smallest step per channel detected with P >= DETECT_P (lower 95 % bound), and Sec. VI's classes
    over the uncertainty next to the paper's single run."""
    F = []
    far = s["false_alarm_rate"]
    det = s.get("detectors") or {}
    for r in far.get("by_variant") or []:
        d = det.get(r["deploy"], {})
        F.append(f"Healthy `{r['attack']}` (detector `{r['deploy']}`: {d.get('step', '?')}; start {r['start']}): "
                 f"false alarms {_rate(r)}, still raised at the end {_rate(r['latched'])}.")
    by = {}
    for r in far.get("by_variant") or []:
        by.setdefault((r["design"], r["fault"], r["start"]), []).append(r)
    for (design, fault, start), rs in sorted(by.items()):
        raw = [r for r in rs if r["deploy"] == "legacy"]
        pol = [r for r in rs if r["deploy"] != "legacy"]
        if raw and pol:
            F.append(f"Same start ({start}), raw step against the policy: the raw step latched "
                     + ", ".join(f"{r['latched']['k']} of {r['latched']['n']}" for r in raw)
                     + "; the policy (" + ", ".join(f"`{r['deploy']}`" for r in pol) + ") latched "
                     + ", ".join(f"{r['latched']['k']} of {r['latched']['n']}" for r in pol)
                     + " and alarmed in " + ", ".join(f"{r['k']} of {r['n']}" for r in pol) + ".")
    steps = {}
    for r in s["detection"]:
        if r["class"] == "step":
            steps.setdefault((r["channel"], r["deploy"], r["start"]), []).append(r)
    for (ch, dep, start), rs in sorted(steps.items()):
        rs = sorted(rs, key=lambda r: r["magnitude"])
        ok = [r for r in rs if r["probability"]["ci95"] and r["probability"]["ci95"][0] >= DETECT_P]
        unit = rs[0].get("unit") or ""
        sizes = ", ".join(f"{_f(r['magnitude'])}: {_f(r['probability']['estimate'])}" for r in rs)
        F.append(f"Step on `{ch}` (`{dep}`, start {start}): P(detect) per size [{unit}] {sizes}; "
                 + (f"smallest size detected with P >= {DETECT_P:g} (lower 95 % bound): {_f(ok[0]['magnitude'])} {unit}."
                    if ok else f"no size tried is detected with P >= {DETECT_P:g} (lower 95 % bound)."))
    for r in s["detection"]:
        if r["class"] in ("quantifiable", "stealthy", "nonstealthy") and r["magnitude"] == 1.0:
            nom = r.get("nominal")
            ns = "–" if nom is None else (f"{'detected' if nom['detected'] else 'undetected'}, "
                                         + (f"crash at {_f(nom['closing_speed'])} m/s" if nom["crash"] else "no crash"))
            F.append(f"Sec. VI `{r['attack']}` at the paper's size (`{r['deploy']}`, knowledge "
                     f"{r.get('knowledge') or '–'}): the paper's single run {ns}; over the uncertainty P(detect) "
                     f"{_ci(r['probability'])}, P(crash) {_ci(r['crash'])}, P(undetected crash) "
                     f"{_ci(r['undetected_crash'])} ({r['n']} runs).")
    return F


def _variant(r, multi):
    return "" if not multi else f" ({r['design']}, {r['deploy']}, {r['fault']}, start {r['start']})"


def markdown(s: dict, command: str) -> str:
    """campaign.md from the campaign.json content ``s``."""
    variants = {(r["design"], r["deploy"], r["fault"], r["start"]) for r in s["detection"] + s["harm"]}
    multi = len(variants) > 1
    L = _md_header(s, command) + _md_false_alarms(s)
    L += ["", "![false alarms](fig_false_alarm.png)", "", "## Findings", "",
          "Read from the tables of this file (generated; every number is in campaign.json).", ""]
    L += [f"- {x}" for x in findings(s)]
    L += _md_detection(s, multi) + _md_limit(s) + _md_targets(s) + _md_harm(s, multi) + _md_blind_time(s)
    L += _md_reference_runs(s, multi)
    if s["runs"]["errors"]:
        L += ["", "## Runs the loop refused", ""] + [f"- `{m}`" for m in s["runs"]["error_messages"]]
    L += ["", "## Definitions", ""] + [f"- **{k}**: {v}" for k, v in sorted(s["definitions"].items())]
    L += ["", "Margin channels (y order): " + "; ".join(f"{d}: {', '.join(ch)}"
                                                       for d, ch in sorted(s["margin_channels"].items())), ""]
    return "\n".join(L)


def _md_header(s: dict, command: str) -> list[str]:
    """The title of campaign.md and its list of what was run: runs, their horizon, the detectors, the versions."""
    runs = s["runs"]
    c = s["spec"]["campaign"]
    return [f"# Campaign `{s['name']}`", "",
            f"Generated by `{command}`; spec hash `{s['spec_hash']}`. Every number comes from "
            "[campaign.json](campaign.json); the runs are in `runs.parquet` (one row per run).", "",
            f"- {runs['total']} runs: {runs['sample']} sampled ({c['doe']}, campaign seed {c['seed']}), "
            f"{runs['reference']} at the nominal point (the paper's single runs), {runs['errors']} refused by the loop.",
            f"- Each run: {c['t_end']:g} s at dt = {c['dt']:g} s ({c['method']}), the generated C observer in the loop, "
            f"attack and monitoring on link {c['link']}; the observer starts at the true state (as "
            "`platoon-smo simulate`) unless a row says start `measurement` (as the bundle's "
            "`smo_init_from_measurement`, from which the raw step latches false alarms).",
            "- Detector (deploy option): " + "; ".join(f"`{k}` = {v['option']}, {v['T']}, {v['step']}, {v['config']}"
                                                      for k, v in sorted(s.get("detectors", {}).items())) + ".",
            "- Versions: " + ", ".join(f"{k} {v}" for k, v in sorted(s["versions"].items())) + ".", ""]


def _md_blind_time(s: dict) -> list[str]:
    """The section "Blind time against V2V loss" (a spec sweeping v2v_loss only)."""
    if not s.get("blind_time"):
        return []
    L = ["", "## Blind time against V2V loss", "",
         "Sample runs by V2V loss rate and what a lost message gives the detector (the controller always holds "
         "the last message); blind fraction: share of the samples after t_transient with the monitored link's "
         "detector not armed.", "",
         "| loss rate | lost mode | runs | mean blind fraction | mean lost messages | false alarms (healthy) |",
         "|---|---|---|---|---|---|"]
    for r in s["blind_time"]:
        lab = (_f(r["v2v_loss"]) if "v2v_loss_bin" not in r
               else f"[{_f(r['v2v_loss_bin'][0])}, {_f(r['v2v_loss_bin'][1])}]")
        fa = r["false_alarms"]
        far = f"{fa['k']} of {fa['n']} ({_ci(fa)})" if fa["n"] else "–"
        L.append(f"| {lab} | {r['v2v_lost']} | {r['runs']} | {_f(r['blind_fraction'])} | "
                 f"{_f(r['lost_messages'])} | {far} |")
    return L


def _md_false_alarms(s: dict) -> list[str]:
    """The section "False alarms (healthy runs)": the pooled rate, per noise level and per healthy attack."""
    far = s["false_alarm_rate"]
    pooled_deploy = set(far.get("deploy") or [])
    pooled = [r for r in far.get("by_variant") or [] if not pooled_deploy or r["deploy"] in pooled_deploy]
    raw_runs = [r for r in far.get("by_variant") or [] if pooled_deploy and r["deploy"] not in pooled_deploy]
    L = ["## False alarms (healthy runs)", "",
         f"**{_ci(far)}** ({far['k']} of {far['n']} healthy runs"
         + (f" of the detector {', '.join('`' + d + '`' for d in far['deploy'])}" if far.get("deploy") else "")
         + " raised an alarm on the monitored link"
         + (f", pooled over {len(pooled)} healthy attacks of different conditions: read each one's "
            "rate in the table below" if len(pooled) > 1 else "")
         + (f"; the raw step's runs (`legacy`, {sum(r['n'] for r in raw_runs)}) are not pooled, see the table"
            if raw_runs else "") + "; "
         f"any link: {_ci(far['any_link'])}; still raised at the end of the run: {_ci(far['latched'])}). "
         "Smallest threshold margin over the healthy runs: "
         + (f"median {_f(far['min_margin']['q50'])}, 5 % quantile {_f(far['min_margin']['q05'])}, "
            f"minimum {_f(far['min_margin']['min'])}." if far.get("min_margin") else "–."), "",
         "| noise level (fraction of zeta_bar) | runs | alarms | rate [95 % CI] |", "|---|---|---|---|"]
    for r in far["by_noise"]:
        lab = _f(r["noise"]) if "noise_bin" not in r else f"[{_f(r['noise_bin'][0])}, {_f(r['noise_bin'][1])}]"
        L.append(f"| {lab} | {r['n']} | {r['k']} | {_ci(r)} |")
    if len(far.get("by_variant") or []) > 1:
        L += ["", "| healthy attack | variant | runs | alarms | rate [95 % CI] | latched [95 % CI] "
              "| min margin median [min] |", "|---|---|---|---|---|---|---|"]
        for r in far["by_variant"]:
            m = r.get("min_margin")
            ms = "–" if m is None else f"{_f(m['q50'])} [{_f(m['min'])}]"
            L.append(f"| {r['attack']} | {r['design']}, {r['deploy']}, {r['fault']}, start {r['start']} | {r['n']} | "
                     f"{r['k']} | {_ci(r)} | {_ci(r['latched'])} | {ms} |")
    return L


def _md_detection(s: dict, multi: bool) -> list[str]:
    """The section "Detection": P(detect), delay and crash per attack and magnitude, beside the nominal run."""
    L = ["", "## Detection", "",
         "Detected: an alarm at some t >= onset. The delay counts runs without an alarm before the onset; "
         "`pre` is the number of runs whose alarm was already raised before the onset. "
         "*Nominal*: the paper's single run at the same magnitude (D detected, – not; crash closing speed).", "",
         "| attack | magnitude | onset [s] | runs | P(detect) [95 % CI] | pre | delay median [q05, q95] s "
         "| P(crash) | P(undetected crash) | nominal |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in s["detection"]:
        unit = f" {r['unit']}" if r.get("unit") else " ×"
        d = r["delay"]
        delay = "–" if d is None else f"{_f(d['q50'])} [{_f(d['q05'])}, {_f(d['q95'])}]"
        nom = r.get("nominal")
        nom_s = "–" if nom is None else (("D" if nom["detected"] else "–")
                                         + (f", crash {_f(nom['closing_speed'])} m/s" if nom["crash"] else ""))
        L.append(f"| {r['attack']}{_variant(r, multi)} | {_f(r['magnitude'])}{unit} | {_f(r['onset'])} | {r['n']} | "
                 f"{_ci(r['probability'])} | {r['alarm_before_onset']} | {delay} | {_ci(r['crash'])} | "
                 f"{_ci(r['undetected_crash'])} | {nom_s} |")
    return L + ["", "![detection](fig_detection.png)"]


def _md_harm(s: dict, multi: bool) -> list[str]:
    """The section "Harm": the smallest gap and the closing speed at a crash per attack and magnitude."""
    L = ["", "## Harm", "",
         "Smallest true gap of the monitored link, and the closing speed v_i - v_{i-1} at a crash (gap <= 0).", "",
         "| attack | magnitude | runs | min gap median [q05, q95] m | P(crash) | closing speed median [q05, q95] m/s "
         "| P(crash on any link) [cars] | nominal min gap / closing speed |", "|---|---|---|---|---|---|---|---|"]
    for r in s["harm"]:
        g, v = r["min_gap"], r["closing_speed"]
        gs = "–" if g is None else f"{_f(g['q50'])} [{_f(g['q05'])}, {_f(g['q95'])}]"
        vs = "–" if v is None else f"{_f(v['q50'])} [{_f(v['q05'])}, {_f(v['q95'])}]"
        nom = r.get("nominal")
        ns = "–" if nom is None else f"{_f(nom['min_gap'])} / {_f(nom['closing_speed'])}"
        mag = "–" if r["magnitude"] is None else _f(r["magnitude"])
        cars = ",".join(str(v) for v in r["vehicles"])
        L.append(f"| {r['attack']}{_variant(r, multi)} | {mag} | {r['n']} | {gs} | {_ci(r['crash'])} | {vs} | "
                 f"{_ci(r['crash_any_link'])} [{cars}] | {ns} |")
    return L + ["", "![harm](fig_harm.png)"]


def _md_reference_runs(s: dict, multi: bool) -> list[str]:
    """The section "The paper's single runs (nominal point)": one row per reference run."""
    L = ["", "## The paper's single runs (nominal point)", "",
         "| attack | magnitude | onset [s] | seed | first alarm [s] | crash [s] | closing speed [m/s] | min gap [m] "
         "| min margin |", "|---|---|---|---|---|---|---|---|---|"]
    for r in s["reference_runs"]:
        mag = "–" if r["magnitude"] is None else _f(r["magnitude"])
        L.append(f"| {r['attack']}{_variant(r, multi)} | {mag} | {_f(r['onset'])} | {r['seed']} | "
                 f"{_f(r['first_alarm'])} | {_f(r['crash_time'])} | {_f(r['closing_speed'])} | {_f(r['min_gap'])} | "
                 f"{_f(r['min_margin'])} |")
    return L


def _deploy_text(s: dict, deploys) -> str:
    """``deploy paper ((a): smo_update (fault policy))`` for the deploy options named, from campaign.json's detectors."""
    det = s.get("detectors") or {}
    return ", ".join(f"deploy {d}" + (f" ({det[d].get('step')})" if d in det and det[d].get("step") else "")
                     for d in sorted(set(deploys)))


def _which(s: dict, records) -> tuple[str, bool]:
    """(the design and deploy options of ``records`` for a title, whether they differ between records)."""
    designs = sorted({str(r.get("design")) for r in records if r.get("design") is not None})
    deploys = [r["deploy"] for r in records if r.get("deploy") is not None]
    text = "design " + ", ".join(designs) if designs else "design (none recorded)"
    return f"{text}; {_deploy_text(s, deploys)}" if deploys else text, len(designs) > 1 or len(set(deploys)) > 1


def _clipped(q: dict, lo: float = 0.0) -> dict:
    """Quantiles of max(x, lo): clipping is monotone, so each quantile of the clipped sample is the clipped quantile."""
    return {k: (max(v, lo) if isinstance(v, (int, float)) and k != "n" else v) for k, v in q.items()}


def _figures(s: dict, out: Path) -> list[Path]:
    """The three figures of the campaign (FIGURES), written into ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with plt.rc_context({"font.size": 8, "axes.titlesize": 9, "lines.linewidth": 1.2, "legend.fontsize": 8}):
        return [_detection_figure(s, out), _false_alarm_figure(s, out), _harm_figure(s, out)]


def _detection_groups(s: dict) -> tuple[dict, list, dict, list]:
    """The detection records grouped by attack and variant: (groups, the sweeps, the guests of each sweep, the singles).

    An attack run at one magnitude joins the panel of a sweep of its class (stealthy_exact: stealthy), else of the
    last sweep on the same magnitude axis (unit, onset, detector); a panel of its own only without one.
    """
    groups: dict = {}
    for r in s["detection"]:
        groups.setdefault((r["attack"], r["onset"], r["design"], r["deploy"], r["fault"], r["start"]), []).append(r)
    sweeps = [k for k in groups if len({r["magnitude"] for r in groups[k]}) > 1]
    joins: dict = {}
    for k in [k for k in groups if k not in sweeps]:
        r0 = groups[k][0]
        same = [h for h in sweeps if h[1:] == k[1:] and groups[h][0].get("unit") == r0.get("unit")]
        host = next((h for h in same if groups[h][0].get("class") == r0.get("class") != "step"),
                    same[-1] if same else None)
        joins.setdefault(host, []).append(k)
    singles = joins.pop(None, [])
    return groups, sweeps, joins, singles


def _group_name(k, multi: bool) -> str:
    """The attack of a detection group, with its variant when the campaign has several."""
    return k[0] + (f" ({k[2]}, {k[3]}, {k[4]}, {k[5]})" if multi else "")


def _draw_detection(a, x, rs, xlabel, title) -> None:
    """P(detect) of the records ``rs`` at ``x`` on the axes ``a``: its 95 % band (or bars) and the paper's runs."""
    p = [r["probability"]["estimate"] for r in rs]
    lo = [r["probability"]["ci95"][0] for r in rs]
    hi = [r["probability"]["ci95"][1] for r in rs]
    if len(x) > 1 and not isinstance(x[0], str):
        a.fill_between(x, lo, hi, color="tab:blue", alpha=0.25, lw=0, label="95 % Clopper-Pearson interval")
    a.errorbar(x, p, yerr=[[pi - li for pi, li in zip(p, lo)], [hi_ - pi for pi, hi_ in zip(p, hi)]],
               fmt="o-" if not isinstance(x[0], str) else "o", color="tab:blue", ms=3, capsize=2,
               label="P(detect), its 95 % interval")
    nom = [(xi, 1.0 if r["nominal"]["detected"] else 0.0) for xi, r in zip(x, rs) if r.get("nominal")]
    if nom:
        a.plot([n[0] for n in nom], [n[1] for n in nom], "x", color="tab:red", ms=6,
               label="the paper's single run (detected 1, not 0)")
    a.set_xlabel(xlabel)
    a.set_ylabel("P(detect) [1]")
    a.set_ylim(-0.05, 1.05)
    a.set_title(title)
    a.grid(alpha=0.3)


def _sweep_panel(a, k, groups: dict, guests: list, multi: bool) -> None:
    """The panel of one magnitude sweep, with the attacks run at one magnitude that join it as green marks."""
    rs = sorted(groups[k], key=lambda r: r["magnitude"])
    unit = rs[0].get("unit") or "× paper's"
    names = "".join(f" + {_group_name(j, multi)}" for j in guests)
    _draw_detection(a, [r["magnitude"] for r in rs], rs, f"magnitude [{unit}]",
                    f"{_group_name(k, multi)}{names}, onset {k[1]:g} s")
    joined = []
    for m, j in zip("sD^v", guests):
        r = groups[j][0]
        pr = r["probability"]
        joined.append(a.errorbar([r["magnitude"]], [pr["estimate"]], yerr=[[pr["estimate"] - pr["ci95"][0]],
                      [pr["ci95"][1] - pr["estimate"]]], fmt=m, color="tab:green", ms=5, capsize=2,
                      label=f"{_group_name(j, multi)}" + (f" (knowledge {r['knowledge']})" if r.get("knowledge") else "")
                      + " (one magnitude)"))
    if joined:
        a.legend(handles=joined, loc="center left", fontsize=7)


def _singles_panel(a, singles: list, groups: dict, multi: bool) -> None:
    """The categorical panel of the attacks run at one magnitude that join no sweep."""
    rs = [groups[k][0] for k in singles]
    x = [f"{_group_name(k, multi)}\n{r['magnitude']:g} {r.get('unit') or '× paper'}" for k, r in zip(singles, rs)]
    onsets = sorted({k[1] for k in singles})
    _draw_detection(a, x, rs, "attack at its one magnitude",
                    "one magnitude each" + (f", onset {onsets[0]:g} s" if len(onsets) == 1 else ""))
    a.set_xlim(-0.6, len(x) - 0.4)


def _detection_figure(s: dict, out: Path) -> Path:
    """fig_detection.png: P(detect) against the magnitude, one panel per sweep (and one for the single magnitudes)."""
    import matplotlib.pyplot as plt

    groups, sweeps, joins, singles = _detection_groups(s)
    which, multi = _which(s, s["detection"])
    npanel = len(sweeps) + (1 if singles else 0)
    ncol = min(3, max(1, npanel))
    nrow = max(1, -(-npanel // ncol))
    fig, axs = plt.subplots(nrow, ncol, figsize=(3.6 * ncol, 2.6 * nrow + 0.8), squeeze=False)
    for a in axs.flat[npanel:]:
        a.axis("off")
    for a, k in zip(axs.flat, sweeps):
        _sweep_panel(a, k, groups, joins.get(k, []), multi)
    if singles:
        _singles_panel(axs.flat[len(sweeps)], singles, groups, multi)
    handles, labels = axs.flat[0].get_legend_handles_labels()
    if singles and not sweeps:
        handles, labels = axs.flat[len(sweeps)].get_legend_handles_labels()
    if groups:
        fig.legend(handles, labels, loc="lower center", ncol=3, frameon=False)
    fig.suptitle(f"Detection probability against attack magnitude\n{which}")
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    path = atomic_write_bytes(out / FIGURES[0], _png(fig))
    plt.close(fig)
    return path


def _false_alarm_figure(s: dict, out: Path) -> Path:
    """fig_false_alarm.png: the false-alarm rate against the noise level, with 95 % bars."""
    import matplotlib.pyplot as plt

    fig, a = plt.subplots(figsize=(5.2, 3.4))
    rs = s["false_alarm_rate"]["by_noise"]
    if rs:
        x = [r["noise"] for r in rs]
        y = [r["estimate"] for r in rs]
        lo = [r["estimate"] - r["ci95"][0] for r in rs]
        hi = [r["ci95"][1] - r["estimate"] for r in rs]
        a.errorbar(x, y, yerr=[lo, hi], fmt="o-", capsize=3, ms=4)
        for xi, r in zip(x, rs):
            a.annotate(f"n={r['n']}", (xi, r["ci95"][1]), fontsize=7, ha="center", va="bottom")
        a.set_ylim(0, 1.15 * max([r["ci95"][1] for r in rs] + [1e-3]))
    a.set_xlabel(r"noise level (fraction of $\bar\zeta$) [1]")
    a.set_ylabel("false-alarm rate per run [1]\n(point: estimate; bar: 95 % interval)")
    a.set_xlim(-0.05, 1.05)
    a.grid(alpha=0.3)
    far_which = _which(s, s["false_alarm_rate"].get("by_variant") or [])[0]
    deploys = s["false_alarm_rate"].get("deploy") or []
    a.set_title("False alarms of healthy runs (Clopper-Pearson 95 %)\n"
                + (f"{far_which.split(';')[0]}; {_deploy_text(s, deploys)}" if deploys else far_which), fontsize=8)
    fig.tight_layout()
    path = atomic_write_bytes(out / FIGURES[1], _png(fig))
    plt.close(fig)
    return path


def _contact_panel(a, ypos: list, hs: list, labels: list) -> None:
    """The harm figure's first panel: P(contact) per attack and magnitude, with its 95 % interval."""
    for y, r in zip(ypos, hs):
        c = r.get("crash")
        if c:
            a.errorbar([c["estimate"]], [y], xerr=[[c["estimate"] - c["ci95"][0]], [c["ci95"][1] - c["estimate"]]],
                       fmt="o", color="tab:red" if c["k"] else "0.4", ms=3, capsize=2)
    a.set_xlim(-0.05, 1.05)
    a.set_xlabel("P(contact), 95 % interval [1]")
    a.set_yticks(ypos, labels)
    a.grid(alpha=0.3, axis="x")


def _quantile_box_panel(a, field: str, ypos: list, hs: list, labels: list) -> None:
    """A box per attack and magnitude of ``field`` (min_gap clipped at 0, or closing_speed with its contact count)."""
    stats, pos = [], []
    for y, r in zip(ypos, hs):
        q = r[field]
        if q is None:
            continue
        q = _clipped(q) if field == "min_gap" else q
        stats.append({"label": "", "med": q["q50"], "q1": q["q25"], "q3": q["q75"],
                      "whislo": q["q05"], "whishi": q["q95"], "fliers": []})
        pos.append(y)
        if field == "closing_speed":
            a.annotate(f"{r['crash']['k']} of {r['crash']['n']} in contact", (q["q95"], y), xytext=(4, 0),
                       textcoords="offset points", va="center", fontsize=6.5)
    if stats:
        try:  # matplotlib >= 3.10; older releases spell it vert=False
            a.bxp(stats, positions=pos, orientation="horizontal", showfliers=False, widths=0.6)
        except TypeError:
            a.bxp(stats, positions=pos, vert=False, showfliers=False, widths=0.6)
    a.set_yticks(ypos, labels)
    a.grid(alpha=0.3, axis="x")


def _harm_figure(s: dict, out: Path) -> Path:
    """fig_harm.png: the crash probability, the smallest gap (drive stopped at contact) and the closing speed."""
    import matplotlib.pyplot as plt

    hs = [r for r in s["harm"] if r["min_gap"] is not None]
    hw, hmulti = _which(s, hs)
    fig, axs = plt.subplots(1, 3, figsize=(12, 0.26 * max(len(hs), 4) + 1.6), sharey=True, squeeze=False,
                            gridspec_kw={"width_ratios": [1, 1.4, 1.4]})
    vary = [f for f in ("design", "deploy") if hmulti and len({r.get(f) for r in hs}) > 1]
    labels = [f"{r['attack']}" + ("" if r["magnitude"] is None else f" {r['magnitude']:g}")
              + (f" ({', '.join(str(r.get(f)) for f in vary)})" if vary else "") + f" (n={r['n']})" for r in hs]
    ypos = list(range(1, len(hs) + 1))
    _contact_panel(axs[0, 0], ypos, hs, labels)
    for a, field in ((axs[0, 1], "min_gap"), (axs[0, 2], "closing_speed")):
        _quantile_box_panel(a, field, ypos, hs, labels)
    axs[0, 1].axvline(0.0, color="tab:red", lw=0.8)
    axs[0, 1].set_xlabel("smallest gap before contact [m]\n(the drive stops at contact: gaps below 0 clipped to 0)")
    axs[0, 2].set_xlabel("closing speed at contact $v_i - v_{i-1}$ [m/s]\n(the runs in contact only)")
    top = max([r["closing_speed"]["q95"] for r in hs if r["closing_speed"]] + [1.0])
    axs[0, 2].set_xlim(0, 1.45 * top)  # room for the "k of n in contact" notes
    axs[0, 0].set_ylim(0.3, len(hs) + 0.7)
    fig.suptitle(f"Harm per attack and magnitude (box: quartiles, whiskers: 5 % and 95 % quantiles)\n{hw}")
    fig.tight_layout()
    path = atomic_write_bytes(out / FIGURES[2], _png(fig))
    plt.close(fig)
    return path


def write_report(s: dict, out: str | Path, command: str, figures: bool = True) -> list[Path]:
    """Write DIR/campaign.md and (``figures``) the figures; returns the paths."""
    out = Path(out)
    paths = [atomic_write_text(out / "campaign.md", markdown(s, command))]
    return paths + (_figures(s, out) if figures else [])


def information_limit(params, detection: list[dict]) -> dict:
    """The information limit (:func:`platoon_smo.proofs.limit.cached_section`) at the campaign's step attacks:
    per (channel, magnitude) of a ``step_*`` row, detectable? and the guaranteed delay under the paper's and the
    structured uncertainty model.  Only the committed table is read (nothing is computed); for other parameters
    the result says so."""
    from platoon_smo.proofs.limit import lookup_cached

    sec, why = lookup_cached(params)
    if sec is None or not sec.get("applicable"):
        why = why or "the limit does not apply to this model"
        return {"available": False, "reason": f"{why}: see 'platoon-smo verify' (claims.md, Information limit)"}
    by = {(r["uncertainty"], r["attack"], float(r["size"])): r for r in sec["rows"]}
    rows = []
    for key in sorted({(d["channel"], float(d["magnitude"]), d.get("unit")) for d in detection
                       if d.get("class") == "step" and d.get("channel")}):
        ch, size, unit = key
        row = {"channel": ch, "magnitude": size, "unit": unit}
        for unc in ("paper", "structured"):
            r = by.get((unc, ch, size))
            row[unc] = None if r is None else {
                "detectable": r["detectable"], "guaranteed_delay_s": r["guaranteed_delay_s"],
                "proven_undetectable": bool((r.get("exact") or {}).get("detectable") is False),
                "typical_delay_s": (r.get("typical_delay_s") or {}).get("median")}
        rows.append(row)
    return {"available": True, "drive": sec.get("drive"), "rows": rows}


def _md_limit(s: dict) -> list[str]:
    """The section "Information limit": what any zero-false-alarm detector can see of the campaign's steps."""
    lim = s.get("information_limit")
    if not lim:
        return []
    L = ["", "## Information limit at these steps", ""]
    if not lim.get("available"):
        return L + [f"Not shown: {lim.get('reason')}."]
    drive = f" Drive of the limit: {lim['drive']}." if lim.get("drive") else ""
    L += ["What ANY detector with zero false alarms can see of each step (from `claims.md`, section Information "
          "limit): under worst-case admissible noise, detectable? and the guaranteed delay, for the paper's "
          "|eta~| <= eta_bar and for an unknown constant tau_{i-1} (structured); beside it the limit's typical delay "
          "(median over its seeds, noise uniform at the bounds). Compare with P(detect) and the delay above: a step "
          "the limit calls detectable and this campaign's detector misses is coverage the data hold. \"never\": "
          "proven undetectable in the worst case by an exact argument; \"not in window\": no healthy explanation "
          "was ruled out within the limit's grid and window; \"undecided\": the LPs disagree; \"–\": the size is "
          "not in the limit's table. A detector may still see an undetectable step statistically." + drive,
          "", "| step | magnitude | detectable? paper / structured | guaranteed delay [s] paper / structured | "
          "typical delay [s] paper / structured |", "|---|---|---|---|---|"]

    def cell(e, key):
        if e is None:
            return "–"
        if key == "detectable":
            return {True: "yes", False: "no", None: "undecided"}[e["detectable"]]
        if key == "typical":
            return "none" if e.get("typical_delay_s") is None else _f(e["typical_delay_s"])
        if e["detectable"] is None:
            return "undecided"
        if e["detectable"]:
            return _f(e["guaranteed_delay_s"])
        return "never" if e.get("proven_undetectable") else "not in window"

    for r in lim["rows"]:
        unit = f" {r['unit']}" if r.get("unit") else ""
        L.append(f"| step_{r['channel']} | {_f(r['magnitude'])}{unit} | {cell(r['paper'], 'detectable')} / "
                 f"{cell(r['structured'], 'detectable')} | {cell(r['paper'], 'delay')} / "
                 f"{cell(r['structured'], 'delay')} | {cell(r['paper'], 'typical')} / {cell(r['structured'], 'typical')} |")
    return L


#: the issue's target step sizes: a step at least this large must be alarmed within TARGET_DELAY_S with
#: P(detect) >= TARGET_P (lower end of the 95 % interval), at the Table 1 noise bounds
TARGET_SIZES = {"u_prev": 1.0, "gap": 2.0, "rel_speed": 0.5, "v": 0.5, "a": 1.0}
#: the share of runs a target needs (lower end of the Clopper-Pearson interval)
TARGET_P = 0.95
#: the resolution of the limit's delays (its data grid h): a limit of "0+" is read as one grid step
LIMIT_GRID_S = 0.05
#: healthy runs the zero-false-alarm target needs
TARGET_HEALTHY_RUNS = 10_000


def _limit_entry(s: dict, ch: str, size: float) -> dict | None:
    lim = s.get("information_limit") or {}
    for r in lim.get("rows") or []:
        if r["channel"] == ch and float(r["magnitude"]) == float(size):
            return r.get("structured")
    return None


def _v2v_hidden(s: dict, attack: str, ch: str, size: float) -> float | None:
    """J T / 4 [m/s^2] when ``attack`` is a u_prev step on held V2V messages (every run of its sweep at a
    v2v_hz > 0; T from the fastest rate) and ``size`` is below it (proofs/v2v_hold.py: no zero-false-alarm detector
    sees it); else None."""
    from fractions import Fraction

    from platoon_smo.proofs.v2v_hold import hidden_up_to

    if ch != "u_prev":
        return None
    for a in (s.get("spec") or {}).get("attacks", []):
        if a.get("name") != attack:
            continue
        ax = (a.get("sweep") or {}).get("v2v_hz") or {}
        rates = ax.get("values") or ax.get("range") or []
        if not rates or min(float(r) for r in rates) <= 0:
            return None
        up = hidden_up_to(1 / Fraction(repr(max(float(r) for r in rates))))
        return float(up) if Fraction(repr(abs(size))) < up else None
    return None


def _target_row(s: dict, d: dict) -> dict:
    """One step row judged against the targets: the limit's verdict, the delay bound, P(detect within 2 s)."""
    from .stats import TARGET_DELAY_S

    ch, size = d["channel"], float(d["magnitude"])
    lim = _limit_entry(s, ch, size)
    hidden = _v2v_hidden(s, d["attack"], ch, size)
    if hidden is not None:  # the row of the limit assumes u_prev at every sample: a V2V hold hides this size
        lim = {"detectable": False, "guaranteed_delay_s": None}
    row = {"attack": d["attack"], "channel": ch, "magnitude": size, "unit": d.get("unit"), "deploy": d["deploy"],
           "n": d["n"], "limit_detectable": None if lim is None else lim["detectable"], "v2v_hidden_up_to": hidden,
           "limit_delay_s": None if lim is None else lim["guaranteed_delay_s"],
           "p_detect": d["probability"], "p_within": d.get("detected_within_target"),
           "delay_q50": (d.get("delay") or {}).get("q50"), "delay_q95": (d.get("delay") or {}).get("q95")}
    if lim is not None and lim["detectable"] is False:
        row.update(kind="undetectable", met=None, bound_s=None)  # nothing may be claimed
        return row
    limit_bound = None if lim is None or lim["guaranteed_delay_s"] is None else 2 * max(lim["guaranteed_delay_s"],
                                                                                        LIMIT_GRID_S)
    is_target = size >= TARGET_SIZES.get(ch, float("inf"))
    bound = limit_bound
    if is_target:
        bound = TARGET_DELAY_S if limit_bound is None else min(limit_bound, TARGET_DELAY_S)
    ok_delay = bound is None or (row["delay_q95"] is not None and row["delay_q95"] <= bound)
    ok_p = not is_target or (row["p_within"] is not None and row["p_within"]["ci95"][0] >= TARGET_P)
    ok_detect = d["probability"]["ci95"][0] >= TARGET_P if is_target else d["probability"]["k"] > 0
    row.update(kind="target" if is_target else "detectable", bound_s=bound, met=bool(ok_delay and ok_p and ok_detect))
    return row


def targets(s: dict) -> dict:
    """The issue's targets judged on this campaign (campaign.json "targets"): zero false alarms over the healthy
    runs with their Clopper-Pearson bound, every step the limit calls detectable alarmed (q95 delay <= 2x the
    limit's guaranteed delay, a "0+" limit read as one grid step), the target sizes alarmed within 2 s with
    P >= 0.95 (lower CI), u_prev at 1 m/s^2 detected before the crash in >= 95 % of runs.  Rows where the limit
    proves a size undetectable claim nothing."""
    far = s["false_alarm_rate"]
    rows = [_target_row(s, d) for d in s["detection"] if d.get("class") == "step" and d.get("channel")]
    crash = [{"deploy": d["deploy"], "attack": d["attack"], "n": d["n"], "p": d.get("detected_before_crash")}
             for d in s["detection"] if d.get("class") == "step" and d.get("channel") == "u_prev"
             and float(d["magnitude"]) == TARGET_SIZES["u_prev"]]
    for c in crash:  # on held V2V the size is below J T / 4: no detector sees it, nothing is claimed
        c["v2v_hidden_up_to"] = _v2v_hidden(s, c["attack"], "u_prev", TARGET_SIZES["u_prev"])
        c["met"] = None if c["v2v_hidden_up_to"] is not None else (c["p"] is not None
                                                                   and c["p"]["estimate"] >= TARGET_P)
    return {"false_alarms": {"k": far["k"], "n": far["n"], "ci95": far["ci95"],
                             "met": far["k"] == 0 and far["n"] >= TARGET_HEALTHY_RUNS},
            "steps": rows, "u_prev_before_crash": crash}


def _md_targets(s: dict) -> list[str]:
    """The section "Targets": each target of the detection-coverage issue, measured, met or not."""
    t = s.get("targets")
    if not t:
        return []
    fa = t["false_alarms"]
    L = ["", "## Targets", "",
         f"- **Zero false alarms over >= {TARGET_HEALTHY_RUNS} healthy runs**: {fa['k']} of {fa['n']} "
         f"(95 % upper bound {_f(fa['ci95'][1])}): {'met' if fa['met'] else 'not met'}."]
    for c in t["u_prev_before_crash"]:
        p = c["p"]
        verdict = {True: "met", False: "not met", None: "nothing claimed: on held V2V messages no zero-false-alarm "
                   f"detector sees a u_prev step below J T / 4 = {_f(c.get('v2v_hidden_up_to'))} m/s^2 (claims.md, "
                   "Information limit)"}[c["met"]]
        L.append(f"- **u_prev 1 m/s^2 detected before the crash in >= 95 % of runs** (`{c['deploy']}`, "
                 f"{c['attack']}): {_ci(p) if p else '–'}: {verdict}.")
    if not t["steps"]:
        return L + ["", "No step attacks in this campaign: the detection targets are judged where its spec has them."]
    L += ["", "Steps: a size the limit (structured model) proves undetectable claims nothing; a detectable size "
          "needs an alarm (a target size: P(detect) and P(detect within 2 s) >= 0.95 at the lower end of the 95 % "
          "interval) and a q95 delay <= the bound (2x the limit's guaranteed delay, a \"0+\" limit read as one "
          f"{LIMIT_GRID_S:g} s grid step; at most 2 s for a target size).", "",
          "| step | magnitude | detector | runs | limit | bound [s] | P(detect) [95 % CI] | P(within 2 s) | "
          "delay q50 / q95 [s] | met |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in t["steps"]:
        unit = f" {r['unit']}" if r.get("unit") else ""
        lim = {True: "detectable", False: "undetectable", None: "–"}[r["limit_detectable"]]
        if r.get("v2v_hidden_up_to") is not None:
            lim = f"undetectable (V2V hold: below {_f(r['v2v_hidden_up_to'])})"
        met = {True: "yes", False: "**no**", None: "nothing claimed"}[r["met"]]
        within = "–" if r["p_within"] is None else _ci(r["p_within"])
        L.append(f"| {r['attack']} | {_f(r['magnitude'])}{unit} | {r['deploy']} | {r['n']} | {lim} | "
                 f"{_f(r['bound_s']) if r['bound_s'] is not None else '–'} | {_ci(r['p_detect'])} | {within} | "
                 f"{_f(r['delay_q50']) if r['delay_q50'] is not None else '–'} / "
                 f"{_f(r['delay_q95']) if r['delay_q95'] is not None else '–'} | {met} |")
    return L
