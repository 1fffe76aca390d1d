"""Worst-case undetected attacks by convex optimisation (layer 5 of platoon-smo, issue 6).

:mod:`.model` builds the linear platoon + sliding-observer error + EOI model and the attack generator of
each class; :mod:`.envelope` fixes the threshold at its healthy steady envelope (`thm:threshold`);
:mod:`.program` writes and solves the linear programs (cvxpy + Clarabel) and re-verifies them.
"""

from .envelope import threshold_envelope
from .model import CLASSES, build_model, discretise, generator
from .program import ProgramSpec, solve_class

__all__ = ["CLASSES", "build_model", "discretise", "generator", "threshold_envelope", "ProgramSpec",
           "solve_class"]
