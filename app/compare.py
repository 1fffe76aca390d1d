"""Compare a regenerated report directory with a reference one, checking what is reproducible only.

What reproduces on another machine, and how it is compared (:data:`RULES`, first match wins):

* ``bytes`` -- exact results (the design space, the deploy bundle's templates): byte for byte.
* ``casadi`` -- the generated C and the records that hash it: byte for byte when the same CasADi
  version generated both (the first line of ``smo_generated.c`` names it); another CasADi version
  prints the same expressions differently, so they are then skipped with that reason.
* ``numbers`` -- numerical results (closed-loop simulations, claims evidence): the same text with
  every number within ``rtol`` (:data:`platoon_smo.common.numbers.REPORT_RTOL`) or ``atol``.
* ``attack`` -- LP results: the optimal *value* is unique but the optimal *point* is not (the programs
  are degenerate), so the objective, the verdicts and every hand-crafted attack are compared as
  ``numbers``, and the keys that describe the particular optimal point (:data:`ATTACK_POINT_KEYS`)
  are not compared.
* ``shape`` -- the optimal attack signals themselves (CSV): the same header and number of rows.
* ``masked`` -- Markdown renderings of the JSON: the same text with the numbers masked (the numbers
  are checked in the JSON they render).
* ``manifest`` -- ``manifest.json`` (:mod:`platoon_smo.common.manifest`): the files listed, the
  commands, their options, parameter hashes and seeds are compared; the package versions, the
  parameter file's path and the files' hashes (each file is compared by its own rule) are not
  (:data:`MANIFEST_MACHINE_KEYS`).
* ``skip`` -- PNG figures: their bytes depend on the matplotlib and freetype builds; parquet tables:
  their bytes carry the writer's version (the campaign's table is summarised in its campaign.json).

Folders that ``platoon-smo report`` does not write (:data:`EXTERNAL`) are compared only when the new run
has them: ``campaign/`` is made by ``platoon-smo campaign examples/campaign_paper.toml --out
reports/campaign`` (tens of minutes; its determinism is checked by tests/campaign), so a new run
without it is no difference, and the index's section that quotes it (``## Campaign``) is left out of
the comparison of ``README.md`` on both sides.  Any other missing or changed file still is.

Examples
--------
>>> close_text("t = 1.000001 s, ok", "t = 1.0 s, ok")
True
>>> close_text("t = 1.1 s", "t = 1.0 s")
False
"""

from __future__ import annotations

import fnmatch
import json
import re
from dataclasses import dataclass
from pathlib import Path

from platoon_smo.common.numbers import REPORT_RTOL

__all__ = ["RULES", "EXTERNAL", "ATTACK_POINT_KEYS", "MANIFEST_MACHINE_KEYS", "ATOL", "Difference", "compare_dirs",
           "close_text", "rule_for"]

#: absolute floor of the numeric comparison: residuals below it are round-off or solver tolerance
ATOL = 1e-9

#: file pattern (relative path) -> mode; first match wins
RULES: list[tuple[str, str]] = [
    ("*.png", "skip"),
    ("*.parquet", "skip"),
    ("manifest.json", "manifest"),
    ("smo_bundle/smo_generated.*", "casadi"),
    ("smo_bundle/design.json", "casadi"),
    ("smo_bundle/smo_design.h", "casadi"),  # SMO_DESIGN_ID is the CRC-32 of smo_generated.c
    ("codegen.json", "casadi"),
    ("design_space.json", "bytes"),
    ("design_space.md", "bytes"),
    ("smo_bundle/*", "bytes"),
    ("attack_*_resim.csv", "shape"),
    ("*/attack_*_resim.csv", "shape"),
    ("attack_*.csv", "shape"),
    ("*/attack_*.csv", "shape"),
    ("attack_*.json", "attack"),
    ("*/attack_*.json", "attack"),  # another deployment's (deploy_stabilised/): LP results all the same
    ("*.md", "masked"),
    ("*", "numbers"),
]

#: folders of the reference that ``platoon-smo report`` does not write: folder -> (what makes it, the heading of
#: the index section that quotes it); compared only if the new run has them
EXTERNAL: dict[str, tuple[str, str]] = {
    "campaign": ("made by `platoon-smo campaign examples/campaign_paper.toml --out reports/campaign`, not by "
                 "`platoon-smo report`; its determinism is checked by tests/campaign", "## Campaign `campaign/`"),
    **{d: (f"made by `platoon-smo campaign examples/{spec}.toml --out reports/{d}`, not by `platoon-smo report`",
           f"## Campaign `{d}/`")
       for d, spec in (("campaign_realistic", "campaign_realistic"), ("campaign_residuals", "campaign_residuals"),
                       ("campaign_long", "campaign_long"))},
}

_SKIP_REASONS = {".png": "PNG bytes depend on the matplotlib/freetype build",
                 ".parquet": "parquet bytes carry the writer's version (the table is summarised in campaign.json)"}

#: JSON keys (dotted, ``*`` matches one level) that describe the LP's particular optimal point
ATTACK_POINT_KEYS = (
    "*program.max_abs_attack*", "*program.verification.max_excess*", "*program.verification.*margin_min*",
    "*resimulation.model_error*", "*resimulation.max_abs_nu_fil*", "*resimulation*threshold_margin*",
    "*resimulation.noiseless.max_abs_nu_fil*", "*resimulation.noiseless.threshold*",
    "*optimal_resimulated.threshold_margin*",
)

#: keys of manifest.json that depend on the machine, not on the results
MANIFEST_MACHINE_KEYS = ("runs*.versions.*", "runs*.params.path", "files.*.sha256")

_NUM = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


@dataclass(frozen=True)
class Difference:
    """One file that differs from the reference in what is reproducible."""

    path: str  #: relative path
    mode: str  #: the rule that compared it
    detail: str  #: what differs

    def __str__(self) -> str:
        return f"{self.path} ({self.mode}): {self.detail}"


def rule_for(rel: str) -> str:
    """The comparison mode of a relative path (:data:`RULES`)."""
    return next(mode for pat, mode in RULES if fnmatch.fnmatch(rel, pat))


def _close(a: float, b: float, rtol: float, atol: float) -> bool:
    return abs(a - b) <= atol + rtol * max(abs(a), abs(b))


def close_text(a: str, b: str, rtol: float = REPORT_RTOL, atol: float = ATOL, mask: bool = False) -> bool:
    """The same text up to its numbers, which agree within rtol/atol (or are masked)."""
    ta, tb = _NUM.split(a), _NUM.split(b)
    if ta != tb:
        return False
    if mask:
        return len(_NUM.findall(a)) == len(_NUM.findall(b))
    na, nb = _NUM.findall(a), _NUM.findall(b)
    return len(na) == len(nb) and all(x == y or _close(float(x), float(y), rtol, atol) for x, y in zip(na, nb))


def _flat(obj, prefix=""):
    if isinstance(obj, dict):
        for k in sorted(obj):
            yield from _flat(obj[k], f"{prefix}.{k}" if prefix else k)
    elif isinstance(obj, list):
        yield f"{prefix}#len", len(obj)
        for i, v in enumerate(obj):
            yield from _flat(v, f"{prefix}[{i}]")
    else:
        yield prefix, obj


def _json_diff(a, b, ignore=(), rtol=REPORT_RTOL, atol=ATOL) -> str | None:
    fa, fb = dict(_flat(a)), dict(_flat(b))
    keys = sorted(set(fa) | set(fb))
    for k in keys:
        if any(fnmatch.fnmatch(k, pat) for pat in ignore):
            continue
        if k not in fa or k not in fb:
            return f"key {k!r} only in {'the reference' if k in fb else 'the new run'}"
        x, y = fa[k], fb[k]
        if isinstance(x, float) and isinstance(y, (int, float)) and not isinstance(y, bool) \
                or isinstance(y, float) and isinstance(x, (int, float)) and not isinstance(x, bool):
            if not _close(float(x), float(y), rtol, atol):
                return f"{k}: {x!r} vs reference {y!r} (rtol {rtol:g}, atol {atol:g})"
        elif isinstance(x, str) and isinstance(y, str):
            if not close_text(x, y, rtol, atol):
                return f"{k}: {x[:80]!r} vs reference {y[:80]!r}"
        elif x != y:
            return f"{k}: {x!r} vs reference {y!r}"
    return None


def _casadi_version_of(path: Path) -> str | None:
    m = re.search(r"generated by CasADi ([0-9][0-9.]*[0-9])", path.read_text(errors="replace")[:200])
    return m.group(1) if m else None


def _without_section(text: str, heading: str) -> str:
    """``text`` without the Markdown section that starts with the line ``heading...`` (up to the next ``## ``)."""
    out, skip = [], False
    for line in text.splitlines(keepends=True):
        if line.startswith("## "):
            skip = line.startswith(heading)
        if not skip:
            out.append(line)
    return "".join(out)


def compare_dirs(new: str | Path, ref: str | Path, rtol: float = REPORT_RTOL,
                 atol: float = ATOL) -> tuple[list[Difference], list[str]]:
    """Compare every file of ``ref`` with its namesake in ``new`` (:data:`RULES`).

    Returns
    -------
    differences : list of Difference
        Empty when ``new`` reproduces ``ref``.
    skipped : list of str
        What was not compared, with the reason.
    """
    new, ref = Path(new), Path(ref)
    diffs: list[Difference] = []
    skipped: list[str] = []
    gen, gen_new = ref / "smo_bundle" / "smo_generated.c", new / "smo_bundle" / "smo_generated.c"
    ref_casadi = _casadi_version_of(gen) if gen.is_file() else None
    here_casadi = _casadi_version_of(gen_new) if gen_new.is_file() else None
    absent = {d: why for d, why in EXTERNAL.items() if (ref / d).is_dir() and not (new / d).exists()}
    for d, (why, _) in sorted(absent.items()):
        skipped.append(f"{d}/: external, not in the new run ({why})")
    for f in sorted(p for p in ref.rglob("*") if p.is_file()):
        rel = f.relative_to(ref).as_posix()
        if any(part.startswith(".") for part in Path(rel).parts) or Path(rel).parts[0] in absent:
            continue
        mode = rule_for(rel)
        g = new / rel
        if mode == "skip":
            skipped.append(f"{rel}: {_SKIP_REASONS.get(Path(rel).suffix, 'not compared')}")
            continue
        if not g.is_file():
            diffs.append(Difference(rel, mode, "missing in the new run"))
            continue
        if mode == "casadi":
            if ref_casadi != here_casadi:
                skipped.append(f"{rel}: the reference was generated by CasADi {ref_casadi}, the new run by "
                               f"{here_casadi}")
                continue
            mode = "bytes"
        a, b = g.read_bytes(), f.read_bytes()
        if mode == "bytes":
            if a != b:
                diffs.append(Difference(rel, mode, "bytes differ"))
            continue
        ta, tb = a.decode(errors="replace"), b.decode(errors="replace")
        if mode == "shape":
            la, lb = ta.splitlines(), tb.splitlines()
            if la[:1] != lb[:1] or len(la) != len(lb):
                diffs.append(Difference(rel, mode, f"header or row count differs ({len(la)} vs {len(lb)} lines)"))
        elif mode == "masked":
            if rel == "README.md":  # the index: without the sections quoting an absent external folder
                for _, heading in absent.values():
                    ta, tb = _without_section(ta, heading), _without_section(tb, heading)
            if not close_text(ta, tb, mask=True):
                diffs.append(Difference(rel, mode, "text differs beyond its numbers"))
        elif rel.endswith(".json"):
            ignore = {"attack": ATTACK_POINT_KEYS, "manifest": MANIFEST_MACHINE_KEYS}.get(mode, ())
            d = _json_diff(json.loads(ta), json.loads(tb), ignore, rtol, atol)
            if d:
                diffs.append(Difference(rel, mode, d))
        elif not close_text(ta, tb, rtol, atol):
            diffs.append(Difference(rel, mode, "text or numbers differ"))
    for g in sorted(p for p in new.rglob("*") if p.is_file()):
        rel = g.relative_to(new).as_posix()
        if not (ref / rel).exists() and not any(part.startswith(".") for part in Path(rel).parts):
            diffs.append(Difference(rel, rule_for(rel), "not in the reference"))
    return diffs, skipped
