"""Conditions of the form "S is a subset of y1", re-derived from the design space.

`thm:obsdesign` says an assumption holds iff y~(2) is in y1, `lem:equivalent` that ass:rank holds iff
p >= 1 + h.  :func:`inclusion_conditions` finds, for a verdict over all designs, every set S of outputs
with "verdict <=> S is a subset of y1"; :func:`condition_text` writes them as the claims print them.
"""

from __future__ import annotations

from itertools import combinations

__all__ = ["inclusion_conditions", "condition_text", "output_names"]


def output_names(model) -> list[str]:
    """Names of y~ in the model's order (1-based index j is names[j - 1])."""
    return list(model.outputs)


def inclusion_conditions(designs, predicate, p: int) -> list[tuple[int, ...]]:
    """Every S subset of {1..p} with: predicate(d) <=> S is a subset of set(d.ext.y1), for all ``designs``.

    Returns the matching subsets, smallest first (empty list: no condition of this form).

    Examples
    --------
    >>> from types import SimpleNamespace as NS
    >>> ds = [NS(ext=NS(y1=y1)) for y1 in [(1, 2), (2,), (1,), ()]]
    >>> inclusion_conditions(ds, lambda d: 2 in d.ext.y1, 2)
    [(2,)]
    """
    truth = [(set(d.ext.y1), bool(predicate(d))) for d in designs]
    out = []
    for k in range(p + 1):
        for S in combinations(range(1, p + 1), k):
            if all((set(S) <= y1) == v for y1, v in truth):
                out.append(S)
    return out


def condition_text(conds: list[tuple[int, ...]], names: list[str]) -> str:
    """'{rel_speed} in y1' from :func:`inclusion_conditions`; 'always' for the empty set, 'no condition' for none.

    Examples
    --------
    >>> condition_text([(2,)], ["gap", "rel_speed"]), condition_text([()], ["gap"]), condition_text([], ["gap"])
    ('{rel_speed} in y1', 'always', 'no condition of the form S in y1')
    """
    if not conds:
        return "no condition of the form S in y1"
    return " or ".join("always" if not S else "{" + ", ".join(names[j - 1] for j in S) + "} in y1" for S in conds)
