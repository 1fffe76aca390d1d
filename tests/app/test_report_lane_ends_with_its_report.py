"""A report's second lane never outlives the report: it ends at once when its parent is already gone by the
time it arms its death signal (a report killed while the lane was still starting)."""

import multiprocessing as mp
import os
import sys

import pytest

from platoon_smo.report import _die_with_parent

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux")


def _child(parent):
    _die_with_parent(parent)
    sys.exit(0)  # reached only while `parent` is still this process's parent


def test_a_lane_whose_report_is_gone_ends_before_it_computes():
    ctx = mp.get_context("spawn")
    p = ctx.Process(target=_child, args=(os.getpid() + 10**6,))  # not its parent: as if the report had died
    p.start()
    p.join(60)
    assert p.exitcode == 128 + 9


def test_a_lane_whose_report_lives_goes_on():
    ctx = mp.get_context("spawn")
    p = ctx.Process(target=_child, args=(os.getpid(),))
    p.start()
    p.join(60)
    assert p.exitcode == 0
