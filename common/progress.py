"""Progress of long work on stderr: a bar on a terminal, a line at least every 10 s on a pipe or in CI.

On a terminal the bar is redrawn in place at every update.  On a pipe (a CI log, ``2> file``) nothing is
written for work that ends within :data:`LINE_EVERY` seconds, so short commands stay quiet; longer work writes
one whole line every :data:`LINE_EVERY` seconds, percent done and ETA, whether or not an update came (a
background timer: one unit of work may take minutes), and a last line when it ends.
"""

from __future__ import annotations

import sys
import threading
import time

__all__ = ["Progress", "LINE_EVERY"]

#: seconds between two lines on a pipe (and before the first)
LINE_EVERY = 10.0


def _clock(s: float) -> str:
    """Seconds as m:ss or h:mm:ss."""
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m}:{sec:02d}"


def _isatty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):
        return False


class Progress:
    """``with Progress(total, "faults") as bar: bar.update(note="case gap_5s")``.

    Parameters
    ----------
    total : units of work
    label : what is working (the command), first on every line
    stream : default ``sys.stderr``
    enabled : None (default): a bar on a terminal, lines on a pipe; True: the same; False: nothing at all
    eta : add the estimated time to completion (elapsed / done x remaining) to the bar (lines always have it)
    every : seconds between lines on a pipe (:data:`LINE_EVERY`)
    """

    def __init__(self, total: int, label: str, stream=None, enabled: bool | None = None, eta: bool = False,
                 every: float = LINE_EVERY):
        self.total, self.label, self.done = max(int(total), 1), label, 0
        self.stream = stream or sys.stderr
        tty = _isatty(self.stream)
        self.mode = "off" if enabled is False else ("bar" if tty else "lines")
        self.enabled = self.mode == "bar"  # the in-place bar (kept for callers that ask)
        self.eta, self.every = eta, float(every)
        self.note = ""
        self.t0 = time.monotonic()
        self._lines = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._timer: threading.Thread | None = None

    def _eta(self, el: float) -> str:
        if 0 < self.done < self.total:
            return _clock(el * (self.total - self.done) / self.done)
        return "0:00" if self.done >= self.total else "unknown"

    def update(self, k: int = 1, note: str = "") -> None:
        """Advance by ``k`` (the bar is redrawn; on a pipe the timer writes the lines)."""
        with self._lock:
            self.done += k
            if note:
                self.note = note
        if self.mode != "bar":
            return
        frac = min(self.done / self.total, 1.0)
        bar = "#" * int(30 * frac)
        el = time.monotonic() - self.t0
        eta = f" ETA {self._eta(el)}" if self.eta else ""
        self.stream.write(f"\r{self.label} [{bar:<30}] {self.done}/{self.total} "
                          f"{el:5.1f}s{eta} {self.note[:30]:<30}")
        self.stream.flush()

    def say(self, note: str) -> None:
        """Name what is being done now without advancing (shown on the next line or redraw)."""
        with self._lock:
            self.note = note
        if self.mode == "bar":
            self.update(0)

    def line(self, final: bool = False) -> str:
        """The status as one line: percent done, units, elapsed, ETA (and the last note)."""
        el = time.monotonic() - self.t0
        with self._lock:
            done, note = self.done, self.note
        pct = 100.0 * min(done / self.total, 1.0)
        head = f"{self.label}: {pct:.0f} % ({done}/{self.total})"
        if final:
            return f"{head}, done in {_clock(el)}"
        return f"{head}, {_clock(el)} elapsed, ETA {self._eta(el)}" + (f", {note}" if note else "")

    def _write_line(self, final: bool = False) -> None:
        try:
            self.stream.write(self.line(final) + "\n")
            self.stream.flush()
        except (ValueError, OSError):  # the stream was closed under us
            self._stop.set()
        self._lines += 1

    def _tick(self) -> None:
        while not self._stop.wait(self.every):
            self._write_line()

    def __enter__(self):
        if self.mode == "lines":
            self._timer = threading.Thread(target=self._tick, name=f"progress-{self.label}", daemon=True)
            self._timer.start()
        return self

    def __exit__(self, *exc):
        if self._timer is not None:
            self._stop.set()
            self._timer.join()
            if self._lines and exc[0] is None:  # long work: say that it ended
                self._write_line(final=True)
        if self.mode == "bar":
            self.stream.write("\n")
            self.stream.flush()
        return False
