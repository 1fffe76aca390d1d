"""Figures following Fig. 1-3 of the paper, the attack scenarios side by side (PNG), and the whole platoon.

Column order as in the paper: left quantifiable, middle non-stealthy, right stealthy (columns of
scenarios that were not run are left out).  With all three the files are :data:`FIGURE_FILES`; with fewer
their names say which (:func:`figure_files`: ``fig_eoi_quantifiable.png``), so a run of one scenario never
overwrites the three-column figures.

* ``fig_estimates*.png`` (as Fig. 1): each attack Delta(j) as applied and its estimate -G^+ nu_fil.
* ``fig_eoi*.png`` (as Fig. 2): nu_fil per channel of y and the thresholds of `thm:threshold`.
* ``fig_platoon*.png`` (as Fig. 3): gap and relative speed of the attacked link, the crash marked
  (the simulation has no collision model: after a crash the cars pass through each other).
* ``fig_links_<scenario>.png`` (platoons of N > 2 vehicles): the gaps of every link and the speeds of every car.

Labels are mathtext in the paper's symbols with a unit on every axis; channels are named as everywhere else
(:mod:`platoon_smo.common.channels`).  No figure number is drawn into an image (the report numbers them).
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from platoon_smo.common.channels import channel_names, delta_names, injection_unit, math_label, unit
from platoon_smo.common.io import atomic_write_bytes

__all__ = ["write_figures", "design_text", "figure_files", "links_figure_file", "link_signals", "FIGURE_FILES", "COLUMN_ORDER"]

COLUMN_ORDER = ("quantifiable", "nonstealthy", "stealthy")
FIGURE_FILES = ("fig_estimates.png", "fig_eoi.png", "fig_platoon.png")
_TITLES = {"quantifiable": "quantifiable", "nonstealthy": "non-stealthy", "stealthy": "stealthy"}
_EVERY_S = 0.01  # plotted resolution [s]
_COL_W = 3.6  # width of one column [in]
_MIN_W = 6.0  # narrowest figure [in]: a one-column figure keeps its titles whole


def figure_files(names) -> tuple[str, ...]:
    """The three figure files for the attack scenarios among ``names``: :data:`FIGURE_FILES` when all of
    :data:`COLUMN_ORDER` are there, else names with the scenarios in them; () when there is none.

    >>> figure_files(["healthy", "quantifiable", "nonstealthy", "stealthy"])
    ('fig_estimates.png', 'fig_eoi.png', 'fig_platoon.png')
    >>> figure_files(["stealthy"])
    ('fig_estimates_stealthy.png', 'fig_eoi_stealthy.png', 'fig_platoon_stealthy.png')
    """
    cols = [nm for nm in COLUMN_ORDER if nm in names]
    if not cols:
        return ()
    if len(cols) == len(COLUMN_ORDER):
        return FIGURE_FILES
    tag = "_".join(cols)
    return tuple(f.replace(".png", f"_{tag}.png") for f in FIGURE_FILES)


def links_figure_file(name: str) -> str:
    """The all-links figure of scenario ``name`` (written for N > 2 vehicles)."""
    return f"fig_links_{name}.png"


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    return buf.getvalue()


def _platoon_text(res) -> str:
    n = res.states.shape[1] if res.states.ndim == 3 else res.first_alarm.size + 1
    return f"N = {n} vehicles, attacked link {res.link} (car {res.link} behind car {res.link - 1})"


def design_text(nd) -> str:
    """``design 2134:3, deploy paper`` of a design, for figure titles (every figure names the design it shows)."""
    return f"design {''.join(map(str, nd.order))}:{nd.h}, deploy {getattr(nd, 'deploy', 'paper')}"


def write_figures(outcomes: dict, nd, out: Path) -> list[Path]:
    """Write the three figures for the attack scenarios among ``outcomes`` (names: :func:`figure_files`) and,
    for platoons of N > 2 vehicles, the all-links figure of every scenario; returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    paths = []
    cols = [nm for nm in COLUMN_ORDER if nm in outcomes]
    files = figure_files(cols)
    with plt.rc_context({"font.size": 8, "axes.titlesize": 9, "lines.linewidth": 1.0}):
        if cols:
            # simulate's loop runs the raw smo_step with the e1(0) = 0 thresholds, the observer started at the true state
            platoon = f"{_platoon_text(outcomes[cols[0]].result)}\n{design_text(nd)} (raw smo_step)"
            paths.append(_estimates_figure(plt, outcomes, cols, nd, platoon, out / files[0]))
            paths.append(_eoi_figure(plt, outcomes, cols, nd, platoon, out / files[1]))
            paths.append(_response_figure(plt, outcomes, cols, platoon, out / files[2]))
        for nm, o in outcomes.items():
            res = o.result
            if res.states.ndim == 3 and res.states.shape[1] > 2:
                paths.append(_links_figure(plt, nm, res, float(nd.params.L), out, design_text(nd)))
    return paths


def _width(cols) -> float:
    """The width of a figure with one column per scenario [in]."""
    return max(_COL_W * len(cols), _MIN_W)


def _estimates_figure(plt, outcomes: dict, cols: list, nd, platoon: str, path: Path) -> Path:
    """As Fig. 1: each applied attack Delta and its estimate -G^+ nu_fil, one row per entry of Delta."""
    dnames = delta_names(list(nd.model.outputs), nd.ext.y2)
    nrow = 1 + nd.h
    fig, ax = plt.subplots(nrow, len(cols), figsize=(_width(cols), 1.7 * nrow), sharex=True, squeeze=False)
    for c, nm in enumerate(cols):
        o = outcomes[nm]
        res = o.result
        step = max(1, int(round(_EVERY_S / res.dt)))
        t = res.t[::step]
        for r in range(nrow):
            a = ax[r, c]
            a.plot(t, o.scenario.delta[::step, r], color="k", label=r"attack $\Delta$")
            a.plot(t, res.estimate[::step, r], color="tab:red", alpha=0.8,
                   label=r"estimate $-G^{+}\nu_{\mathrm{fil}}$")
            a.set_ylabel(f"{math_label(dnames[r])} [{unit(dnames[r], math=True)}]")
            a.grid(alpha=0.3)
            if r == 0:
                a.set_title(_TITLES[nm])
            if r == nrow - 1:
                a.set_xlabel("$t$ [s]")
    ax[0, 0].legend(loc="best", fontsize=7)
    fig.suptitle(f"Applied attacks and their estimates\n{platoon}")
    fig.tight_layout()
    written = atomic_write_bytes(path, _png(fig))
    plt.close(fig)
    return written


def _eoi_figure(plt, outcomes: dict, cols: list, nd, platoon: str, path: Path) -> Path:
    """As Fig. 2: the EOI nu_fil and the thresholds of Theorem 1, one row per channel of y, the first alarm marked."""
    chan = channel_names(list(nd.model.outputs), nd.ext.y1, nd.ext.y2)
    fig, ax = plt.subplots(nd.p, len(cols), figsize=(_width(cols), 1.7 * nd.p), sharex=True, squeeze=False)
    for c, nm in enumerate(cols):
        res = outcomes[nm].result
        step = max(1, int(round(_EVERY_S / res.dt)))
        t = res.t[::step]
        for r in range(nd.p):
            a = ax[r, c]
            a.plot(t, res.threshold[::step, r], color="tab:gray", lw=0.8, label="thresholds")
            a.plot(t, res.threshold_lo[::step, r], color="tab:gray", lw=0.8)
            a.plot(t, res.nu_fil[::step, r], color="tab:blue", label=r"$\nu_{\mathrm{fil}}$")
            alarm = np.flatnonzero(res.alarm)
            if alarm.size:
                a.axvline(alarm[0] * res.dt, color="tab:red", ls="--", lw=0.8, label="first alarm")
            hi = max(float(np.max(np.abs(res.nu_fil[res.t >= 5.0, r]), initial=0.0)) * 3,
                     float(np.min(res.threshold[res.t >= 5.0, r], initial=np.inf)) * 1.5)
            if np.isfinite(hi) and hi > 0:
                a.set_ylim(-hi, hi)
            a.set_ylabel(f"$\\nu_{{\\mathrm{{fil}}}}$, {math_label(chan[r])}\n[{injection_unit(chan[r], math=True)}]")
            a.grid(alpha=0.3)
            if r == 0:
                a.set_title(_TITLES[nm] + ("" if not alarm.size else " (alarm)"))
                a.legend(loc="upper right", fontsize=7)
            if r == nd.p - 1:
                a.set_xlabel("$t$ [s]")
    fig.suptitle(f"EOI and the thresholds of Theorem 1 per channel\n{platoon}")
    fig.tight_layout()
    written = atomic_write_bytes(path, _png(fig))
    plt.close(fig)
    return written


def _response_column(ax, c: int, nm: str, o) -> None:
    """Column ``c`` of Fig. 3: the gap d_i (and the healthy run's), v_{i-1} - v_i and both speeds, a crash marked."""
    res = o.result
    step = max(1, int(round(_EVERY_S / res.dt)))
    t = res.t[::step]
    h = o.scenario.healthy
    ax[0, c].plot(t, res.gap[::step], color="k", label="gap $d_i$")
    if h is not None:
        ax[0, c].plot(t, h.gap[::step], color="tab:gray", ls=":", label="healthy run")
    ax[0, c].axhline(0.0, color="tab:red", lw=0.6, label="$d_i = 0$ (contact)")
    ax[0, c].set_ylabel("$d_i$ [m]")
    ax[1, c].plot(t, res.rel_speed[::step], color="k", label="$v_{i-1} - v_i$")
    ax[1, c].axhline(0.0, color="tab:gray", lw=0.6, label="zero")
    ax[1, c].set_ylabel("$v_{i-1} - v_i$ [m/s]")
    ax[2, c].plot(t, res.pair[::step, 0, 1], color="tab:blue", label="$v_{i-1}$")
    ax[2, c].plot(t, res.pair[::step, 1, 1], color="tab:orange", label="$v_i$")
    ax[2, c].set_ylabel("speed [m/s]")
    ax[2, c].set_xlabel("$t$ [s]")
    k = int(res.first_crash[res.link - 1])
    title = _TITLES[nm]
    if k >= 0:
        title += f": crash at {k * res.dt:.1f} s, {abs(res.crash_rel_speed[res.link - 1]):.2f} m/s"
        for r in range(3):
            ax[r, c].axvline(k * res.dt, color="tab:red", ls="--", lw=0.8, label="crash")
        g = res.gap
        lo = float(np.min(g[: k + int(5.0 / res.dt)]))
        ax[0, c].set_ylim(min(lo, -1.0) * 1.1, float(np.max(g)) * 1.2 + 1)
    else:
        title += ": no crash"
    ax[0, c].set_title(title)
    for r in range(3):
        ax[r, c].grid(alpha=0.3)
        if c == 0:
            ax[r, c].legend(loc="best", fontsize=7)


def _response_figure(plt, outcomes: dict, cols: list, platoon: str, path: Path) -> Path:
    """As Fig. 3: the platoon's response to each scenario (no collision model after a crash)."""
    fig, ax = plt.subplots(3, len(cols), figsize=(_width(cols), 5.4), sharex=True, squeeze=False)
    for c, nm in enumerate(cols):
        _response_column(ax, c, nm, outcomes[nm])
    fig.suptitle(f"Platoon response (no collision model after a crash)\n{platoon}")
    fig.tight_layout()
    written = atomic_write_bytes(path, _png(fig))
    plt.close(fig)
    return written


def link_signals(res, L: float) -> dict[str, np.ndarray]:
    """Decimated signals of every link and car from ``res.states`` (M, N, 4) = [p, v, a, u]:
    ``t`` (M,), ``gap`` and ``rel_speed`` (M, N-1) of links 1..N-1, ``v`` and ``a`` (M, N) of cars 0..N-1."""
    s = res.states
    t = np.arange(s.shape[0]) * res.decimate * res.dt
    return {"t": t, "gap": s[:, :-1, 0] - s[:, 1:, 0] - L, "rel_speed": s[:, :-1, 1] - s[:, 1:, 1],
            "v": s[:, :, 1], "a": s[:, :, 2]}


def _links_figure(plt, nm: str, res, L: float, out: Path, design: str = "") -> Path:
    sig = link_signals(res, L)
    t, n = sig["t"], res.states.shape[1]
    fig, ax = plt.subplots(2, 1, figsize=(_MIN_W + 1.0, 5.0), sharex=True, squeeze=False)
    cmap = plt.get_cmap("viridis")
    for j in range(n - 1):
        ax[0, 0].plot(t, sig["gap"][:, j], color=cmap(j / max(n - 2, 1)), lw=1.6 if j + 1 == res.link else 0.9,
                      label=f"link {j + 1}" + (" (attacked)" if j + 1 == res.link else ""))
        k = int(res.first_crash[j])
        if k >= 0:
            ax[0, 0].axvline(k * res.dt, color="tab:red", ls="--", lw=0.8,
                             label="crash" if not any(int(x) >= 0 for x in res.first_crash[:j]) else None)
    ax[0, 0].axhline(0.0, color="tab:red", lw=0.6, label="gap = 0 (contact)")
    ax[0, 0].set_ylabel("gap $d_j$ [m]")
    for c in range(n):
        ax[1, 0].plot(t, sig["v"][:, c], color=cmap(c / max(n - 1, 1)), label=f"car {c}" + (" (leader)" if c == 0 else ""))
    ax[1, 0].set_ylabel("speed $v_j$ [m/s]")
    ax[1, 0].set_xlabel("$t$ [s]")
    for a in ax[:, 0]:
        a.grid(alpha=0.3)
        a.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=7)
    fig.suptitle(f"{_TITLES.get(nm, nm)}: every link of the platoon\n{_platoon_text(res)}"
                 + (f"\n{design}" if design else ""))
    fig.tight_layout()
    path = atomic_write_bytes(out / links_figure_file(nm), _png(fig))
    plt.close(fig)
    return path
