"""Rounding of the numbers that reach reports: one place, one rule.

Two precisions:

* :data:`EXACT_SIG` (12 significant digits) for values that come from the exact design and are rounded
  once (generated constants, bounds derived from Rationals): they are the same on every machine.
* :data:`REPORT_SIG` (6 significant digits) for numerical results (closed-loop simulations, LP optima,
  round-off residuals): their trailing digits move with the numpy / LAPACK / solver build, and
  digits beyond these are noise that must not reach committed files.

A third, :data:`TEXT_SIG` (4 significant digits), is for what a person reads: every number in the prose and
tables of a generated markdown file goes through :func:`show` (full precision stays in the JSON).

Rounding cannot make every numerical result byte-identical across builds (a value can sit on a
rounding boundary, and a degenerate LP can have many optimal points), so the golden tests compare
numerical reports with the tolerance :data:`REPORT_RTOL` and only exact reports byte for byte.
"""

from __future__ import annotations

import math
import re

__all__ = ["EXACT_SIG", "REPORT_SIG", "TEXT_SIG", "REPORT_RTOL", "MISSING", "rnd", "rnd_floats", "round_floats", "round_json",
           "fmt", "show", "show_text", "readable"]

#: significant digits of values derived from the exact design
EXACT_SIG = 12
#: significant digits of numerical results in committed reports
REPORT_SIG = 6
#: significant digits of numbers in generated markdown (prose and tables)
TEXT_SIG = 4
#: what a markdown cell shows for a missing value (never ``None``)
MISSING = "n/a"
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


def rnd_floats(x, sig: int = REPORT_SIG):
    """``x`` (a number, a nested sequence or an array of numbers) as floats rounded by :func:`rnd`, lists for
    sequences; None stays None.  Unlike :func:`round_floats`, integers become floats (a numerical result).

    >>> rnd_floats(1 / 3), rnd_floats([1, 2.0000001, float("inf")]), rnd_floats(None)
    (0.333333, [1.0, 2.0, None], None)
    """
    if x is None:
        return None
    if isinstance(x, (list, tuple)) or hasattr(x, "tolist") and getattr(x, "ndim", 0) > 0:
        import numpy as np

        return [rnd_floats(v, sig) for v in np.asarray(x, dtype=float).tolist()]
    return rnd(x, sig)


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


def round_json(obj, sig: int = REPORT_SIG):
    """A JSON-ready copy: dict keys as strings, sequences and arrays as lists, numpy booleans and integers as
    Python ones, floats by :func:`rnd` (non-finite -> None); anything else kept.  (:func:`round_floats` keeps
    the keys as they are.)

    >>> import numpy as np
    >>> round_json({1: np.array([1 / 3, np.inf]), "n": np.int64(2), "b": np.bool_(True)})
    {'1': [0.333333, None], 'n': 2, 'b': True}
    """
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): round_json(v, sig) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [round_json(v, sig) for v in obj]
    if isinstance(obj, np.ndarray):
        return round_json(obj.tolist(), sig)
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return rnd(obj, sig)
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


def show(x, sig: int = TEXT_SIG) -> str:
    """Text of a value for a markdown report: floats to ``sig`` significant digits, containers element-wise.

    ``None`` becomes :data:`MISSING`, booleans "yes"/"no", NaN "nan", strings are kept; no exponent between
    1e-4 and 1e6 and no ``-0``.

    >>> show(16.37372), show(0.000588), show([1.5, 2, None]), show(True), show(-0.0), show(123456.7)
    ('16.37', '0.000588', '[1.5, 2, n/a]', 'yes', '0', '123500')
    """
    if x is None:
        return MISSING
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, str):
        return x
    if isinstance(x, int):
        return str(x)
    if isinstance(x, dict):
        return "{" + ", ".join(f"{k}: {show(v, sig)}" for k, v in x.items()) + "}"
    if isinstance(x, (list, tuple)):
        return "[" + ", ".join(show(v, sig) for v in x) + "]"
    if hasattr(x, "tolist"):  # numpy scalar or array
        return show(x.tolist(), sig)
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    if not math.isfinite(v):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    v = float(f"{v:.{sig}g}") + 0.0
    if v == 0:
        return "0"
    if 1e-4 <= abs(v) < 1e6:
        out = f"{v:.{max(sig - 1 - math.floor(math.log10(abs(v))), 0)}f}"
        return out.rstrip("0").rstrip(".") if "." in out else out
    return f"{v:.{sig - 1}e}".replace("e+0", "e").replace("e-0", "e-").replace("e+", "e")


_FLOAT_IN_TEXT = re.compile(r"(?<![\w.])-?\d+\.\d+(?:[eE][-+]?\d+)?(?![\w.]*\d)")


def show_text(text: str, sig: int = TEXT_SIG) -> str:
    """``text`` with every decimal number of more than ``sig`` significant digits rounded by :func:`show` (prose
    written with full-precision numbers, such as the claim summaries, made readable; integers are kept).

    >>> show_text("horizons < 7.16666666449 s; margins [-129.25, 0.000588235, 2.5], 60.0 s, v1.2.3")
    'horizons < 7.167 s; margins [-129.2, 0.0005882, 2.5], 60.0 s, v1.2.3'
    """
    def sub(m):
        t = m.group(0)
        digits = t.lstrip("-").split("e")[0].split("E")[0].replace(".", "").lstrip("0")
        return show(float(t), sig) if len(digits) > sig else t
    return _FLOAT_IN_TEXT.sub(sub, text)


#: a Python list or dict of quoted strings inside a text: ['a', 'b'] or {'-10': 1}
_QUOTED_LIST = re.compile(r"[\[{](?:(?:'[^'\[\]{}]*'|[^,'\[\]{}]+)(?:: [^,\]}]+)?(?:, )?)+[\]}]")
#: one quoted item of such a list
_QUOTED_ITEM = re.compile(r"(?<=[\[{ ])'([^'\[\]{}]*)'(?=[,\]}:])")


def readable(text) -> str:
    """Prose for a markdown report: numbers to 4 significant digits (:func:`show_text`) and
    Python list reprs unquoted (``['gap', 'v']`` -> ``[gap, v]``).

    >>> readable("modes ['-p + p_prev', 'a/10 + v'], eigenvalues {'-10': 1, '0': 3}, t < 7.16666666449 s")
    'modes [-p + p_prev, a/10 + v], eigenvalues {-10: 1, 0: 3}, t < 7.167 s'
    >>> readable("Delta_bar <= ['any', 'none', 0.217, 0.205]; Delta u = tau Delta_y1'' + Delta_y1'")
    "Delta_bar <= [any, none, 0.217, 0.205]; Delta u = tau Delta_y1'' + Delta_y1'"
    """
    if not isinstance(text, str):
        return show(text)
    text = _QUOTED_LIST.sub(lambda m: _QUOTED_ITEM.sub(r"\1", m.group(0)), text)
    return show_text(text)
