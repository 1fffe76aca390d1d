"""Short reprs for big result objects: a few named fields, every value summarised in a few characters.

``repr(NumericDesign)`` printed every matrix in full (13,623 characters); a result object's repr now
names the object by what identifies it (design, family, witness) and summarises the rest by size.
"""

from __future__ import annotations

from dataclasses import fields, is_dataclass

__all__ = ["brief", "short_repr"]

#: longest text of one value before it is summarised
WIDTH = 40


def brief(value, width: int = WIDTH) -> str:
    """A short text of one value: scalars as they are, matrices by shape, containers by length.

    Examples
    --------
    >>> import numpy as np
    >>> brief(3), brief(None), brief(0.1 + 0.2), brief((2, 1, 3, 4)), brief(np.zeros((5, 5))), brief([1] * 30)
    ('3', 'None', '0.3', '(2, 1, 3, 4)', '<ndarray 5x5>', '<list of 30>')
    """
    if value is None or isinstance(value, (bool, int)):
        return repr(value)
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, str):
        return repr(value) if len(value) <= width else repr(value[: width - 3] + "...")
    shape = getattr(value, "shape", None)
    if isinstance(shape, tuple):
        return f"<{type(value).__name__} {'x'.join(str(n) for n in shape)}>"
    if isinstance(value, (list, tuple, dict, set, frozenset)):
        text = repr(value)
        return text if len(text) <= width else f"<{type(value).__name__} of {len(value)}>"
    text = repr(value)
    return text if len(text) <= width else f"<{type(value).__name__}>"


def short_repr(obj, names: tuple[str, ...] | None = None, most: int = 8) -> str:
    """``Type(a=..., b=...)`` with the fields ``names`` (default: the dataclass fields), each :func:`brief`.

    At most ``most`` fields are shown; the rest are counted.

    Examples
    --------
    >>> from dataclasses import dataclass
    >>> @dataclass
    ... class R:
    ...     order: tuple
    ...     big: list
    >>> short_repr(R((2, 1, 3, 4), list(range(100))))
    'R(order=(2, 1, 3, 4), big=<list of 100>)'
    """
    if names is None:
        names = tuple(f.name for f in fields(obj)) if is_dataclass(obj) else ()
    shown = [f"{n}={brief(getattr(obj, n))}" for n in names[:most]]
    if len(names) > most:
        shown.append(f"+{len(names) - most} more")
    return f"{type(obj).__name__}({', '.join(shown)})"
