"""One module per formal claim of the paper, in the order the paper states them.

Each module exposes ``LABEL`` (the LaTeX label) and ``check(ctx) -> (claim, errata)``, where
``claim`` is built by :func:`platoon_smo.proofs.claims._base.claim` and ``errata`` is a list built by
:func:`platoon_smo.proofs.claims._base.erratum`.  :func:`check_all` runs them all.
"""

from __future__ import annotations

import importlib

from platoon_smo.common.progress import Progress

from ._base import VERDICTS, Context

__all__ = ["MODULES", "check_all", "Context", "VERDICTS"]

#: claim modules, in the order of the paper; each module's name is its LABEL with ':' -> '_'
#: (adding a claim is one line here)
MODULES: tuple[str, ...] = (
    "prop_err_bounds",    # Lemma 1
    "thm_threshold",      # Theorem 1
    "lem_attack_est",     # Lemma 2
    "lem_equivalent",     # Lemma 3
    "thm_attack_est",     # Theorem 2
    "thm_obsdesign",      # Theorem 3
    "sec_design",         # Sec. V: the chosen design
    "lem_undetectable",   # Lemma 4
    "thm_undetectable",   # Theorem 4
    "tab_param",          # Table I
)


def check_all(ctx: Context, progress: bool | None = None) -> tuple[list[dict], list[dict]]:
    """Run every claim module; returns (claims, errata), errata sorted by id.

    Raises
    ------
    ValueError
        If two modules report the same erratum id with different content, or a verdict is unknown.
    """
    claims, errata = [], {}
    with Progress(len(MODULES), "verify", enabled=progress) as bar:
        for name in MODULES:
            mod = importlib.import_module(f"{__name__}.{name}")
            c, errs = mod.check(ctx)
            if c["verdict"] not in VERDICTS:
                raise ValueError(f"{name}: verdict {c['verdict']!r} not in {VERDICTS}")
            claims.append(c)
            for e in errs:
                old = errata.get(e["id"])
                if old is not None and old != e:
                    raise ValueError(f"erratum {e['id']!r} reported twice with different content")
                errata[e["id"]] = e
            bar.update(note=c["id"])
    return claims, [errata[k] for k in sorted(errata)]
