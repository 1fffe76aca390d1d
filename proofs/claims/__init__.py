"""One module per formal claim of the paper, in the order the paper states them.

A claim module is named by its label (``lem_equivalent`` for ``lem:equivalent``) and exposes

* ``LABEL`` (the LaTeX label) and ``check(ctx) -> (claim, errata)``, where ``claim`` is built by
  :func:`platoon_smo.proofs.claims._base.claim` and ``errata`` is a list built by
  :func:`platoon_smo.proofs.claims._base.erratum`;
* ``STATEMENT`` (the claim in our words) and ``ERRATA``: the ids of the errata it can report
  (:func:`check_all` refuses any other);
* ``APPLIED_IN``: (file, name) pairs of the code that applies the result (the README's claims map,
  :mod:`platoon_smo.proofs.claims_map`).

``check`` derives a typed evidence object first (``derive(ctx)``, a subclass of
:class:`platoon_smo.proofs.evidence.Evidence`), then the verdict and the text from it.
:func:`check_all` runs them all.  Adding a claim is a new module and one line in :data:`MODULES` (then
``python -m platoon_smo.proofs.claims_map README.md`` refreshes the README's map).
"""

from __future__ import annotations

import importlib

from platoon_smo.common.progress import Progress

from ._base import VERDICTS, Context, applies, not_applicable

__all__ = ["MODULES", "modules", "check_all", "check_modules", "Context", "VERDICTS"]

#: claim modules, in the order of the paper; each module's name is its LABEL with ':' -> '_'
#: (adding a claim is one line here)
MODULES: tuple[str, ...] = (
    "prop_err_bounds",    # Lemma 1
    "thm_threshold",      # Theorem 1
    "thm_threshold_all_time",  # thm:threshold with prop:err_bounds for all time (trust points, option (b))
    "lem_attack_est",     # Lemma 2
    "lem_equivalent",     # Lemma 3
    "thm_attack_est",     # Theorem 2
    "thm_obsdesign",      # Theorem 3
    "sec_design",         # Sec. V: the chosen design
    "lem_undetectable",   # Lemma 4
    "thm_undetectable",   # Theorem 4
    "tab_param",          # Table I
)


def modules() -> list:
    """The claim modules of :data:`MODULES`, imported, in the order of the paper."""
    return [importlib.import_module(f"{__name__}.{name}") for name in MODULES]


def check_modules(ctx: Context, names) -> dict[str, tuple[dict, list[dict]]]:
    """{name: check(ctx)} for the named claim modules (the worker of a two-process verify)."""
    return {name: _check(ctx, importlib.import_module(f"{__name__}.{name}")) for name in names}


def _check(ctx: Context, mod) -> tuple[dict, list[dict]]:
    """``mod.check(ctx)``, or the "not-applicable" record of a claim stated for the paper's model alone."""
    return mod.check(ctx) if applies(ctx, mod) else not_applicable(ctx, mod)


def check_all(ctx: Context, progress: bool | None = None, done: dict | None = None) -> tuple[list[dict], list[dict]]:
    """Run every claim module; returns (claims, errata), errata sorted by id.

    ``done`` maps module names to their ``check(ctx)`` result computed elsewhere (another process on
    the same parameters); those modules are not run again, and their results are checked like the others.

    Raises
    ------
    ValueError
        If two modules report the same erratum id with different content, a verdict is unknown, or a
        module reports an erratum it does not declare in its ``ERRATA``.
    """
    claims, errata = [], {}
    done = done or {}
    with Progress(len(MODULES), "verify", enabled=progress) as bar:
        for mod in modules():
            name = mod.__name__.rsplit(".", 1)[1]
            c, errs = done[name] if name in done else _check(ctx, mod)
            if c["verdict"] not in VERDICTS:
                raise ValueError(f"{name}: verdict {c['verdict']!r} not in {VERDICTS}")
            declared = getattr(mod, "ERRATA", None)  # a module without ERRATA is flagged by the registry test
            undeclared = sorted({e["id"] for e in errs} - set(declared or ()))
            if declared is not None and undeclared:
                raise ValueError(f"{name} reports errata {undeclared} that its ERRATA does not declare")
            claims.append(c)
            for e in errs:
                old = errata.get(e["id"])
                if old is not None and old != e:
                    raise ValueError(f"erratum {e['id']!r} reported twice with different content")
                errata[e["id"]] = e
            bar.update(note=c["id"])
    return claims, [errata[k] for k in sorted(errata)]
