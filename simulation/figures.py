"""Figures following Fig. 1-3 of the paper, the three attack scenarios side by side (PNG).

Column order as in the paper: left quantifiable, middle non-stealthy, right stealthy (columns of
scenarios that were not run are left out).

* ``fig_estimates.png`` (Fig. 1): each attack Delta(j) as applied and its estimate -G^+ nu_fil.
* ``fig_eoi.png`` (Fig. 2): nu_fil per channel of y and the thresholds of `thm:threshold`.
* ``fig_platoon.png`` (Fig. 3): gap and relative speed of the attacked link, the crash marked
  (the simulation has no collision model: after a crash the cars pass through each other).
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from platoon_smo.common.io import atomic_write_bytes

__all__ = ["write_figures", "FIGURE_FILES", "COLUMN_ORDER"]

COLUMN_ORDER = ("quantifiable", "nonstealthy", "stealthy")
FIGURE_FILES = ("fig_estimates.png", "fig_eoi.png", "fig_platoon.png")
_TITLES = {"quantifiable": "quantifiable", "nonstealthy": "non-stealthy", "stealthy": "stealthy"}
_EVERY_S = 0.01  # plotted resolution [s]


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    return buf.getvalue()


def write_figures(outcomes: dict, nd, out: Path) -> list[Path]:
    """Write the three figures for the attack scenarios among ``outcomes``; returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = [nm for nm in COLUMN_ORDER if nm in outcomes]
    if not cols:
        return []
    out = Path(out)
    chan = [f"y~({j})" for j in nd.order]
    names_y = {1: "gap", 2: "rel_speed", 3: "v_i", 4: "a_i"}
    ch_label = [("" if k < nd.p - nd.h else "z ") + names_y[j] for k, j in enumerate(nd.order)]
    d_label = ["Delta u [m/s^2]"] + [f"Delta y~({j}) {names_y[j]}" for j in nd.ext.y2]
    paths = []
    with plt.rc_context({"font.size": 8, "axes.titlesize": 9, "lines.linewidth": 1.0}):
        # Fig. 1: estimates
        nrow = 1 + nd.h
        fig, ax = plt.subplots(nrow, len(cols), figsize=(3.6 * len(cols), 1.7 * nrow), sharex=True, squeeze=False)
        for c, nm in enumerate(cols):
            o = outcomes[nm]
            res = o.result
            step = max(1, int(round(_EVERY_S / res.dt)))
            t = res.t[::step]
            for r in range(nrow):
                a = ax[r, c]
                a.plot(t, o.scenario.delta[::step, r], color="k", label="attack Delta")
                a.plot(t, res.estimate[::step, r], color="tab:red", alpha=0.8, label="estimate")
                a.set_ylabel(d_label[r])
                a.grid(alpha=0.3)
                if r == 0:
                    a.set_title(_TITLES[nm])
                if r == nrow - 1:
                    a.set_xlabel("t [s]")
        ax[0, 0].legend(loc="best", fontsize=7)
        fig.suptitle("Fig. 1: applied attacks and EOI-based estimates -G^+ nu_fil")
        fig.tight_layout()
        paths.append(atomic_write_bytes(out / FIGURE_FILES[0], _png(fig)))
        plt.close(fig)
        # Fig. 2: EOI and thresholds
        fig, ax = plt.subplots(nd.p, len(cols), figsize=(3.6 * len(cols), 1.7 * nd.p), sharex=True, squeeze=False)
        for c, nm in enumerate(cols):
            res = outcomes[nm].result
            step = max(1, int(round(_EVERY_S / res.dt)))
            t = res.t[::step]
            for r in range(nd.p):
                a = ax[r, c]
                a.plot(t, res.threshold[::step, r], color="tab:gray", lw=0.8, label="thresholds")
                a.plot(t, res.threshold_lo[::step, r], color="tab:gray", lw=0.8)
                a.plot(t, res.nu_fil[::step, r], color="tab:blue", label="nu_fil")
                alarm = np.flatnonzero(res.alarm)
                if alarm.size:
                    a.axvline(alarm[0] * res.dt, color="tab:red", ls="--", lw=0.8)
                hi = max(float(np.max(np.abs(res.nu_fil[res.t >= 5.0, r]), initial=0.0)) * 3,
                         float(np.min(res.threshold[res.t >= 5.0, r], initial=np.inf)) * 1.5)
                if np.isfinite(hi) and hi > 0:
                    a.set_ylim(-hi, hi)
                a.set_ylabel(f"nu_fil {chan[r]}\n{ch_label[r]}")
                a.grid(alpha=0.3)
                if r == 0:
                    a.set_title(_TITLES[nm] + ("" if not alarm.size else " (alarm)"))
                if r == nd.p - 1:
                    a.set_xlabel("t [s]")
        ax[0, 0].legend(loc="upper right", fontsize=7)
        fig.suptitle("Fig. 2: EOI nu_fil and the thresholds of thm:threshold")
        fig.tight_layout()
        paths.append(atomic_write_bytes(out / FIGURE_FILES[1], _png(fig)))
        plt.close(fig)
        # Fig. 3: platoon response
        fig, ax = plt.subplots(3, len(cols), figsize=(3.6 * len(cols), 5.4), sharex=True, squeeze=False)
        for c, nm in enumerate(cols):
            o = outcomes[nm]
            res = o.result
            step = max(1, int(round(_EVERY_S / res.dt)))
            t = res.t[::step]
            h = o.scenario.healthy
            ax[0, c].plot(t, res.gap[::step], color="k", label="gap")
            if h is not None:
                ax[0, c].plot(t, h.gap[::step], color="tab:gray", ls=":", label="healthy")
            ax[0, c].axhline(0.0, color="tab:red", lw=0.6)
            ax[0, c].set_ylabel("gap [m]")
            ax[1, c].plot(t, res.rel_speed[::step], color="k")
            ax[1, c].set_ylabel("v_{i-1} - v_i [m/s]")
            ax[2, c].plot(t, res.pair[::step, 0, 1], color="tab:blue", label="v_{i-1}")
            ax[2, c].plot(t, res.pair[::step, 1, 1], color="tab:orange", label="v_i")
            ax[2, c].set_ylabel("speed [m/s]")
            ax[2, c].set_xlabel("t [s]")
            k = int(res.first_crash[res.link - 1])
            title = _TITLES[nm]
            if k >= 0:
                title += f": crash at {k * res.dt:.1f} s, {abs(res.crash_rel_speed[res.link - 1]):.2f} m/s"
                for r in range(3):
                    ax[r, c].axvline(k * res.dt, color="tab:red", ls="--", lw=0.8)
                g = res.gap
                lo = float(np.min(g[: k + int(5.0 / res.dt)]))
                ax[0, c].set_ylim(min(lo, -1.0) * 1.1, float(np.max(g)) * 1.2 + 1)
            else:
                title += ": no crash"
            ax[0, c].set_title(title)
            for r in range(3):
                ax[r, c].grid(alpha=0.3)
        ax[0, 0].legend(loc="best", fontsize=7)
        ax[2, 0].legend(loc="best", fontsize=7)
        fig.suptitle("Fig. 3: platoon response (no collision model after a crash)")
        fig.tight_layout()
        paths.append(atomic_write_bytes(out / FIGURE_FILES[2], _png(fig)))
        plt.close(fig)
    return paths
