"""common.progress: a bar on a terminal, a line at least every LINE_EVERY seconds on a pipe, nothing when off."""

from __future__ import annotations

import io
import time

from platoon_smo.common.progress import LINE_EVERY, Progress


class _Stream(io.StringIO):
    def __init__(self, tty: bool):
        super().__init__()
        self._tty = tty

    def isatty(self):
        return self._tty


def test_a_pipe_gets_whole_lines_with_percent_and_eta_even_without_updates():
    st = _Stream(False)
    with Progress(4, "faults", stream=st, every=0.05) as bar:
        bar.update(1, note="case gap_5s")
        time.sleep(0.18)  # one unit of work that takes a while: the timer still writes
    lines = st.getvalue().splitlines()
    assert len(lines) >= 3 and "\r" not in st.getvalue()
    assert lines[0].startswith("faults: 25 % (1/4), 0:00 elapsed, ETA ") and lines[0].endswith(", case gap_5s")
    assert lines[-1].startswith("faults: 25 % (1/4), done in ")


def test_short_work_on_a_pipe_writes_nothing():
    st = _Stream(False)
    with Progress(10, "verify", stream=st) as bar:
        bar.update(10)
    assert st.getvalue() == "" and LINE_EVERY == 10.0


def test_a_terminal_gets_the_bar_and_disabled_gets_nothing():
    st = _Stream(True)
    with Progress(10, "campaign", stream=st, eta=True, every=0.01) as bar:
        bar.update(4)
        time.sleep(0.05)
    assert "\rcampaign [############" in st.getvalue() and "ETA" in st.getvalue() and "%" not in st.getvalue()
    for tty in (True, False):
        st = _Stream(tty)
        with Progress(3, "x", stream=st, enabled=False, every=0.01) as bar:
            bar.update(1)
            time.sleep(0.05)
        assert st.getvalue() == ""
