"""Worst-case undetected attacks by convex optimisation (layer 5 of platoon-smo).

:mod:`.model` builds the linear platoon + sliding-observer error + EOI model and the attack generator of
each class; :mod:`.envelope` fixes the threshold at its healthy steady envelope (`thm:threshold`);
:mod:`.program` writes the linear programs and re-verifies their solutions; :mod:`.sparse` solves them by
HiGHS (the default), :class:`.program.AttackPrograms` by cvxpy + Clarabel (the reference path).
The names below are imported on first use, so that ``import platoon_smo.attack`` stays cheap.
"""

from __future__ import annotations

import importlib

__all__ = ["CLASSES", "build_model", "discretise", "generator", "threshold_envelope", "ProgramSpec",
           "solve_class"]

_WHERE = {"threshold_envelope": ".envelope", "CLASSES": ".model", "build_model": ".model",
          "discretise": ".model", "generator": ".model", "ProgramSpec": ".spec", "solve_class": ".program"}


def __getattr__(name: str):
    if name in _WHERE:
        return getattr(importlib.import_module(_WHERE[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
