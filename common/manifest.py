"""``manifest.json``: what each run wrote into an output directory, so that a mixed or partial set shows.

Every command that writes files records them in ``DIR/manifest.json`` after they are in place
(:class:`platoon_smo.common.outputs.StagedRun`)::

    {"format": 1,
     "runs": [{"command": "simulate", "options": {...}, "params": {"file": ..., "sha256": ...},
               "seed": 1, "design": "default", "versions": {"numpy": ..., ...}}, ...],
     "files": {"sim_healthy.csv": {"run": 0, "sha256": "..."}, ...}}

A later run of any command, ``platoon-smo check`` and ``platoon-smo report`` compare the directory
with it (:func:`check`): a file that differs from its recorded hash (changed by hand, or a run
killed while moving its files into place), a recorded file that is missing, a file the manifest
does not know, and runs of different parameter files or seeds side by side are reported.

The manifest holds package versions, which differ between machines: the golden comparison
(:mod:`platoon_smo.compare`) compares only its reproducible part (files, commands, options,
parameter hashes, seeds).

Examples
--------
>>> import tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> _ = (d / "a.txt").write_text("one")
>>> _ = update(d, {"a.txt": sha256_file(d / "a.txt")}, {"command": "demo", "seed": 1})
>>> check(d).ok
True
>>> _ = (d / "a.txt").write_text("two")
>>> check(d).problems[0].startswith("1 file differs from manifest.json (a.txt)")
True
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from .io import write_json
from .temps import TEMP_NAME

__all__ = ["MANIFEST", "FORMAT", "sha256_file", "load", "update", "check", "DirState", "ManifestError",
           "refuse_other_seed"]

#: the manifest's file name in an output directory
MANIFEST = "manifest.json"
#: version of the manifest's format
FORMAT = 1
#: largest manifest read (a report's manifest is ~10 kB)
_MAX_BYTES = 16 << 20


class ManifestError(ValueError):
    """manifest.json exists but cannot be read or is not a manifest of this format."""


def sha256_file(path: str | os.PathLike) -> str:
    """The hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def load(out: str | os.PathLike) -> dict | None:
    """The manifest of ``out``; None when there is none.

    Raises
    ------
    ManifestError
        It exists but is not a readable manifest (the message says why).
    """
    p = Path(out) / MANIFEST
    if not os.path.lexists(p):
        return None
    try:
        if not p.is_file():
            raise ManifestError(f"{MANIFEST} is not a regular file")
        if p.stat().st_size > _MAX_BYTES:
            raise ManifestError(f"{MANIFEST} is larger than {_MAX_BYTES} bytes")
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        if isinstance(exc, ManifestError):
            raise
        raise ManifestError(f"{MANIFEST} is unreadable: {exc}") from None
    ok = (isinstance(doc, dict) and doc.get("format") == FORMAT and isinstance(doc.get("runs"), list)
          and isinstance(doc.get("files"), dict)
          and all(isinstance(f, dict) and isinstance(f.get("sha256"), str) and isinstance(f.get("run"), int)
                  and 0 <= f["run"] < len(doc["runs"]) for f in doc["files"].values()))
    if not ok:
        raise ManifestError(f"{MANIFEST} is not a platoon-smo manifest of format {FORMAT}")
    return doc


def update(out: str | os.PathLike, hashes: dict[str, str], record: dict) -> dict:
    """Record that the run ``record`` wrote the files ``hashes`` (relative path -> sha256) into ``out``.

    The entries of other files are kept as they were (a file that no longer matches stays detectable);
    runs that no longer own a file are dropped.  Written atomically; returns the manifest.
    """
    try:
        doc = load(out)
    except ManifestError:
        doc = None  # unreadable: its problems were reported before the run; rewritten from this run
    runs = list(doc["runs"]) if doc else []
    files = {k: dict(v) for k, v in doc["files"].items()} if doc else {}
    runs.append(record)
    new = len(runs) - 1
    for rel, h in hashes.items():
        files[rel] = {"run": new, "sha256": h}
    used = sorted({f["run"] for f in files.values()})
    remap = {old: k for k, old in enumerate(used)}
    for f in files.values():
        f["run"] = remap[f["run"]]
    doc = {"format": FORMAT,
           "about": "files written into this directory by platoon-smo, the run that wrote each, and its "
                    "sha256; checked by every later run and by 'platoon-smo check'",
           "runs": [runs[k] for k in used], "files": dict(sorted(files.items()))}
    write_json(Path(out) / MANIFEST, doc, sig=None)
    return doc


@dataclass
class DirState:
    """What :func:`check` found in an output directory."""

    problems: list[str] = field(default_factory=list)  #: the set is partial, modified or mixed
    notes: list[str] = field(default_factory=list)  #: worth knowing, not a defect (e.g. versions)
    recorded: int = 0  #: files the manifest records

    @property
    def ok(self) -> bool:
        """No problem found."""
        return not self.problems

    def __repr__(self) -> str:
        return f"DirState(ok={self.ok}, problems={len(self.problems)}, recorded={self.recorded})"


def _names(xs: list[str], k: int = 4) -> str:
    return ", ".join(xs[:k]) + (f", ... ({len(xs) - k} more)" if len(xs) > k else "")


def _files(n: int, one: str, many: str) -> str:
    return f"{n} file {one}" if n == 1 else f"{n} files {many}"


def _run_label(r: dict) -> str:
    return str(r.get("command", "?"))


def check(out: str | os.PathLike) -> DirState:
    """Compare ``out`` with its manifest.

    Problems: a recorded file that differs or is missing; a file at the top level that no manifest
    records (written by an older version, by hand, or left by an interrupted run); runs of different
    parameter files or seeds side by side.  A directory that does not exist, or holds no files, is fine.
    """
    out = Path(out)
    st = DirState()
    if not out.is_dir():
        return st
    try:
        doc = load(out)
    except ManifestError as exc:
        st.problems.append(str(exc))
        doc = None
    recorded = set()
    if doc:
        modified, missing = [], []
        for rel, f in sorted(doc["files"].items()):
            recorded.add(rel)
            p = out / rel
            try:
                if not p.is_file():
                    missing.append(rel)
                elif sha256_file(p) != f["sha256"]:
                    modified.append(rel)
            except OSError:
                missing.append(rel)
        st.recorded = len(recorded)
        if modified:
            st.problems.append(f"{_files(len(modified), 'differs', 'differ')} from {MANIFEST} ({_names(modified)}): "
                               "changed after the run that wrote them, or a run was interrupted while moving "
                               "its files into place")
        if missing:
            st.problems.append(f"{_files(len(missing), 'is', 'are')} recorded in {MANIFEST} but missing "
                               f"({_names(missing)})")
        runs = doc["runs"]
        for key, what in (("params", "parameter files"), ("seed", "seeds")):
            groups: dict[str, list[str]] = {}
            for r in runs:
                v = r.get(key)
                if key == "params":
                    v = (v or {}).get("sha256") if isinstance(v, dict) else v
                if v is None:
                    continue
                groups.setdefault(str(v), []).append(_run_label(r))
            if len(groups) > 1:
                desc = "; ".join(f"{(k[:12] if key == 'params' else k)}: {', '.join(sorted(set(v)))}"
                                 for k, v in sorted(groups.items()))
                st.problems.append(f"mixed set: runs with different {what} side by side ({desc})")
        versions = {json.dumps(r.get("versions"), sort_keys=True) for r in runs if r.get("versions")}
        if len(versions) > 1:
            st.notes.append("the runs recorded were made with different package versions")
    try:
        top = sorted(e.name for e in os.scandir(out) if e.is_file(follow_symlinks=False)
                     and not e.name.startswith(".") and e.name != MANIFEST)
    except OSError:
        top = []
    stray = [n for n in top if n not in recorded and not TEMP_NAME.match(n)]
    if stray:
        where = f"recorded in {MANIFEST}" if doc else f"recorded: there is no {MANIFEST}"
        st.problems.append(f"{_files(len(stray), 'is', 'are')} not {where} ({_names(stray)}); written by an "
                           "older version, by hand, or by an interrupted run")
    return st


def refuse_other_seed(out: str | os.PathLike, seed, outputs, option: str = "--seed") -> None:
    """Refuse, before anything is computed, a run of noise seed ``seed`` into a directory whose files of another
    seed would stay beside its own (``outputs``: what the run rewrites; a trailing / covers a directory).

    Runs recorded without a seed, and an unreadable manifest (reported as a problem of the directory), are not
    compared.

    Raises
    ------
    ParameterError
        Naming the other run, its seed, the files that would stay and the two ways out.
    """
    from .errors import ParameterError

    try:
        doc = load(out)
    except ManifestError:
        return
    if not doc or seed is None:
        return
    mine = {o for o in outputs if not o.endswith("/")}
    dirs = [o for o in outputs if o.endswith("/")]
    for k, r in enumerate(doc["runs"]):
        other = r.get("seed")
        if other is None or str(other) == str(seed):
            continue
        kept = sorted(f for f, e in doc["files"].items() if e.get("run") == k and f not in mine
                      and not any(f.startswith(d) for d in dirs))
        if kept:
            raise ParameterError(f"--out {out} holds outputs of '{_run_label(r)}' made with seed {other} "
                                 f"({_names(kept, 3)}); this run uses seed {seed}: one directory holds one seed; "
                                 f"pass {option} {other}, or choose another --out")
