"""Evidence of the claims as data: exact text, rounded floats, and the base of the typed evidence objects.

A claim module (:mod:`platoon_smo.proofs.claims`) works in three steps: it derives a typed evidence object
(a frozen subclass of :class:`Evidence`: the computed facts, nothing else), computes the verdict from it,
and writes the prose (summary, errata) from it.  ``Evidence.to_json()`` is the ``"evidence"`` object of
claims.json: short snake_case keys (or paper labels such as ``ass:polesE``), with what a key means in
words under ``"notes"`` (keyed by the dotted path of the entry), so tests and readers index by keys,
never by sentences.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import sympy as sp

from platoon_smo.common.reprs import short_repr

__all__ = ["Evidence", "fmt", "num", "KEY", "LABEL_KEY", "bad_keys"]

#: an evidence key: a snake_case name (paper symbols keep their capitals: A11_det, G_final_value)
KEY = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
#: or a paper label (ass:polesE), as in design_space.json
LABEL_KEY = re.compile(r"^[a-z]+:[A-Za-z0-9_]+$")
#: longest key
KEY_MAX = 48


def fmt(x) -> str:
    """Deterministic string of an exact expression or matrix (entries factored)."""
    if isinstance(x, sp.MatrixBase):
        return str([[_factored(e) for e in row] for row in x.tolist()])
    return str(x)


#: expression -> str(sp.factor(expression)) (:func:`fmt`): the matrices of every design's evidence share most of
#: their entries (0, 1, the filter gains, the model's few quotients)
_FACTORED: dict = {}


def _factored(e) -> str:
    out = _FACTORED.get(e)
    if out is None:
        out = _FACTORED[e] = str(sp.factor(e))
    return out


def num(x, digits: int = 12):
    """Floats (or arrays of them) rounded to ``digits`` significant digits, as plain JSON."""
    a = np.asarray(x, dtype=float)
    if a.ndim == 0:
        return float(f"{float(a):.{digits}g}")
    return [num(v, digits) for v in a]


@dataclass(frozen=True, repr=False)
class Evidence:
    """Base of the typed evidence of one claim (subclasses: ``@dataclass(frozen=True, repr=False)``).

    ``DATA_MAPS`` names the dotted paths of dicts whose keys are data (eigenvalues, table entries as
    printed), exempt from the key rule; ``NOTES`` maps dotted paths of entries to what they mean.
    """

    DATA_MAPS: ClassVar[tuple[str, ...]] = ()
    NOTES: ClassVar[dict[str, str]] = {}

    def to_json(self) -> dict:  # pragma: no cover - every subclass defines it
        """The ``"evidence"`` object of claims.json."""
        raise NotImplementedError

    def with_notes(self, out: dict) -> dict:
        """``out`` plus ``"notes"`` (:attr:`NOTES` restricted to the paths present)."""
        notes = {k: v for k, v in self.NOTES.items() if _has_path(out, k)}
        return {**out, "notes": notes} if notes else out

    def __repr__(self) -> str:
        return short_repr(self)


def _has_path(d, path: str) -> bool:
    for part in path.split("."):
        if isinstance(d, list):
            d = d[0] if d else None
        if not isinstance(d, dict) or part not in d:
            return False
        d = d[part]
    return True


def bad_keys(evidence: dict, data_maps=()) -> list[str]:
    """Dotted paths of the keys of ``evidence`` that break the key rule (:data:`KEY`, :data:`LABEL_KEY`).

    Examples
    --------
    >>> bad_keys({"ok_key": {"ass:rank": 1, "a sentence, with commas": 2}, "eig": {"-1/tau": 1}}, ("eig",))
    ['ok_key.a sentence, with commas']
    """
    out = []

    def walk(o, path):
        if isinstance(o, list):
            for v in o:
                walk(v, path)
        elif isinstance(o, dict):
            for k, v in o.items():
                p = f"{path}.{k}" if path else k
                if path == "" and k == "notes":
                    continue
                if path not in data_maps and not ((KEY.match(k) or LABEL_KEY.match(k)) and len(k) <= KEY_MAX):
                    out.append(p)
                walk(v, p)

    walk(evidence, "")
    return out
