"""A minimal progress bar: drawn on a terminal (stderr), silent on a pipe or in CI."""

from __future__ import annotations

import sys
import time

__all__ = ["Progress"]


def _clock(s: float) -> str:
    """Seconds as m:ss or h:mm:ss."""
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m}:{sec:02d}"


class Progress:
    """``with Progress(total, "enumerate") as bar: bar.update()``; quiet unless stderr is a TTY.

    ``eta=True`` adds the estimated time to completion (elapsed / done x remaining).
    """

    def __init__(self, total: int, label: str, stream=None, enabled: bool | None = None, eta: bool = False):
        self.total, self.label, self.done = max(total, 1), label, 0
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.eta = eta
        self.t0 = time.monotonic()

    def update(self, k: int = 1, note: str = "") -> None:
        """Advance by ``k`` and redraw."""
        self.done += k
        if not self.enabled:
            return
        frac = min(self.done / self.total, 1.0)
        bar = "#" * int(30 * frac)
        el = time.monotonic() - self.t0
        eta = ""
        if self.eta:
            left = el * (self.total - self.done) / self.done if 0 < self.done < self.total else 0.0
            eta = f" ETA {_clock(left)}"
        self.stream.write(f"\r{self.label} [{bar:<30}] {self.done}/{self.total} "
                          f"{el:5.1f}s{eta} {note[:30]:<30}")
        self.stream.flush()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()
        return False
