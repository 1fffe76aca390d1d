"""Rounding of the numbers that reach reports: one place, one rule.

Two precisions:

* :data:`EXACT_SIG` (12 significant digits) for values that come from the exact design and are rounded
  once (generated constants, bounds derived from Rationals): they are the same on every machine.
* :data:`REPORT_SIG` (6 significant digits) for numerical results (closed-loop simulations, LP optima,
  round-off residuals): their trailing digits move with the numpy / LAPACK / solver build, and
  digits beyond these are noise that must not reach committed files.

Rounding cannot make every numerical result byte-identical across builds (a value can sit on a
rounding boundary, and a degenerate LP can have many optimal points), so the golden tests compare
numerical reports with the tolerance :data:`REPORT_RTOL` and only exact reports byte for byte.
"""

from __future__ import annotations

import math

__all__ = ["EXACT_SIG", "REPORT_SIG", "REPORT_RTOL", "rnd", "round_floats", "fmt"]

#: significant digits of values derived from the exact design
EXACT_SIG = 12
#: significant digits of numerical results in committed reports
REPORT_SIG = 6
#: relative tolerance at which two builds' numerical reports are called the same (golden tests)
REPORT_RTOL = 1e-4


def rnd(x, sig: int = EXACT_SIG) -> float | None:
    """``x`` rounded to ``sig`` significant digits as a float; None for NaN/inf; -0.0 becomes 0.0.

    >>> rnd(0.1 + 0.2), rnd(1 / 3, 3), rnd(float("nan")), rnd(-0.0)
    (0.3, 0.333, None, 0.0)
    """
    x = float(x)
    if not math.isfinite(x):
        return None
    return float(f"{x:.{sig}g}") + 0.0


def round_floats(obj, sig: int = REPORT_SIG):
    """A copy of a JSON-able object with every float rounded by :func:`rnd` (NaN/inf -> None).

    >>> round_floats({"a": [1.23456789, 2], "b": (float("inf"),)}, 3)
    {'a': [1.23, 2], 'b': [None]}
    """
    if isinstance(obj, bool) or obj is None or isinstance(obj, (int, str)):
        return obj
    if isinstance(obj, float):
        return rnd(obj, sig)
    if isinstance(obj, dict):
        return {k: round_floats(v, sig) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [round_floats(v, sig) for v in obj]
    if hasattr(obj, "item") and callable(obj.item):  # numpy scalar
        return round_floats(obj.item(), sig)
    if hasattr(obj, "tolist"):  # numpy array
        return round_floats(obj.tolist(), sig)
    return obj


def fmt(x, sig: int = REPORT_SIG) -> str:
    """Text of a CSV field: ``sig`` significant digits, ``nan`` for non-finite values, no ``-0``.

    >>> fmt(1 / 3), fmt(-0.0), fmt(float("nan"))
    ('0.333333', '0', 'nan')
    """
    x = float(x)
    if not math.isfinite(x):
        return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")
    return f"{x + 0.0:.{sig}g}"
