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
import stat
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from .errors import ParameterError
from .io import write_json
from .limits import MAX_MANIFEST_BYTES
from .temps import TEMP_NAME
from .validate import parse_json, read_input_file

__all__ = ["MANIFEST", "FORMAT", "sha256_file", "load", "update", "check", "DirState", "ManifestError",
           "refuse_other_seed", "run_record", "refuse_mixed", "describe_design", "confined"]

#: the manifest's file name in an output directory
MANIFEST = "manifest.json"
#: version of the manifest's format
FORMAT = 1
#: largest manifest read (:data:`~platoon_smo.common.limits.MAX_MANIFEST_BYTES`)
_MAX_BYTES = MAX_MANIFEST_BYTES


class ManifestError(ValueError):
    """manifest.json exists but cannot be read or is not a manifest of this format."""


def sha256_file(path: str | os.PathLike) -> str:
    """The hex SHA-256 of a regular file's bytes.

    Opened without blocking and checked to be a regular file first: a FIFO or a device named in a
    manifest raises OSError instead of hanging or reading for ever.
    """
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0)
    fd = os.open(path, flags)
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise OSError(f"{os.fspath(path)!r} is not a regular file")
        h = hashlib.sha256()
        while chunk := os.read(fd, 1 << 20):
            h.update(chunk)
        return h.hexdigest()
    finally:
        os.close(fd)


def confined(rel) -> bool:
    """``rel`` is a relative path that stays inside its folder: no absolute path, no ``..``, no NUL, not empty."""
    if not isinstance(rel, str) or not rel or "\0" in rel or "\\" in rel:
        return False
    pp = PurePosixPath(rel)
    return not pp.is_absolute() and ".." not in pp.parts and pp.parts != () and str(pp) == rel.rstrip("/")


def _is_design_ref(d) -> bool:
    return d is None or (isinstance(d, dict) and isinstance(d.get("model"), str) and isinstance(d.get("h"), int)
                         and isinstance(d.get("deploy"), str) and isinstance(d.get("order"), list)
                         and all(isinstance(j, int) and not isinstance(j, bool) for j in d["order"]))


def _run_ok(r) -> bool:
    if not isinstance(r, dict):
        return False
    prov = r.get("provenance")
    if prov is not None and not (isinstance(prov, dict) and _is_design_ref(prov.get("design"))
                                 and isinstance(prov.get("params_sha256", ""), (str, type(None)))):
        return False
    return r.get("params") is None or isinstance(r["params"], dict)


def load(out: str | os.PathLike) -> dict | None:
    """The manifest of ``out``; None when there is none.

    Read as an untrusted file: a regular file of at most 16 MiB, read without blocking, nested at most
    :data:`~platoon_smo.common.limits.MAX_DATA_DEPTH` deep; every run an object (its ``provenance`` an
    object whose ``design`` is null or a design), every file a path inside ``out``.

    Raises
    ------
    ManifestError
        It exists but is not a readable manifest (the message says why).
    """
    p = Path(out) / MANIFEST
    if not os.path.lexists(p):
        return None
    try:
        data = read_input_file(p, MANIFEST, limit=_MAX_BYTES, follow_symlinks=False)  # a FIFO, a device or a
        # symlink (which could lead out of the folder) is refused unread
    except ParameterError as exc:
        raise ManifestError(f"{MANIFEST} is unreadable: {str(exc).split(': ', 1)[-1]}") from None
    try:
        doc = parse_json(data, "it")
    except ParameterError as exc:
        raise ManifestError(f"{MANIFEST} is unreadable: {exc}") from None
    ok = (isinstance(doc, dict) and doc.get("format") == FORMAT and isinstance(doc.get("runs"), list)
          and isinstance(doc.get("files"), dict)
          and all(isinstance(f, dict) and isinstance(f.get("sha256"), str) and isinstance(f.get("run"), int)
                  and not isinstance(f.get("run"), bool) and 0 <= f["run"] < len(doc["runs"])
                  for f in doc["files"].values()))
    if not ok:
        if isinstance(doc, dict) and "spec_hash" in doc:
            raise ManifestError(f"{MANIFEST} is a campaign's manifest (check it with 'platoon-smo check --out DIR')")
        raise ManifestError(f"{MANIFEST} is not a platoon-smo manifest of format {FORMAT}")
    bad = [k for k, r in enumerate(doc["runs"]) if not _run_ok(r)]
    if bad:
        raise ManifestError(f"{MANIFEST} is not a platoon-smo manifest of format {FORMAT}: run {bad[0]} is "
                            f"{json.dumps(doc['runs'][bad[0]])[:80]}, not a run record (an object with a "
                            "'provenance' object whose 'design' is null or a design)")
    outside = sorted(k for k in doc["files"] if not confined(k))
    if outside:
        raise ManifestError(f"{MANIFEST} names files outside its folder ({_names([repr(k) for k in outside])}); "
                            "a manifest records relative paths inside the folder only")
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


def _regular_inside(out: Path, rel: str) -> bool:
    """``out/rel`` is a regular file reached without a symlink (check never reads outside the folder)."""
    q = out
    for part in PurePosixPath(rel).parts:
        q = q / part
        st = os.lstat(q)
        if stat.S_ISLNK(st.st_mode):
            return False
    return stat.S_ISREG(st.st_mode)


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
            try:
                if not _regular_inside(out, rel):
                    missing.append(rel)
                elif sha256_file(out / rel) != f["sha256"]:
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
        for key, what in (("params", "parameter files"), ("seed", "seeds"), ("design", "designs")):
            groups: dict[str, list[str]] = {}
            for r in runs:
                v = r.get(key)
                if key == "params":
                    v = (v or {}).get("sha256") if isinstance(v, dict) else v
                if key == "design":  # the resolved design of the run (null: a command that has none)
                    d = (r.get("provenance") or {}).get("design")
                    v = None if d is None else describe_design(d)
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


# ------------------------------------------------------------------ the record of a run, and the mixing rule

#: distributions whose versions a manifest records
VERSIONED = ("platoon-smo", "numpy", "scipy", "sympy", "casadi", "cvxpy", "clarabel", "matplotlib")
#: the parsed arguments that are not options of the run (paths of this machine, internal state)
_NOT_OPTIONS = {"func", "out", "final_out", "command", "params", "force", "committed", "provenance"}


def _jsonable(v):
    if isinstance(v, Path):
        return str(v)
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    return str(v)


def run_record(args, params_file: str | os.PathLike, seeded: bool) -> dict:
    """The manifest's record of a run: command, options, parameter file hash, seed, design, versions.

    Parameters
    ----------
    args : the parsed command line (``command``, ``params``, the command's options, ``provenance``)
    params_file : the parameter file the run read (``args.params`` or the shipped Table 1)
    seeded : the run's outputs depend on the noise seed (then ``seed`` is recorded: ``--seed`` or the file's)
    """
    import platform
    from importlib import metadata

    from .validate import parse_toml

    options = {k: _jsonable(v) for k, v in sorted(vars(args).items()) if k not in _NOT_OPTIONS}
    pfile = Path(params_file)
    data = read_input_file(pfile, "parameter file")
    rec = {"command": args.command, "options": options,
           "params": {"file": pfile.name, "path": None if args.params is None else str(args.params),
                      "sha256": hashlib.sha256(data).hexdigest()},
           "design": getattr(args, "design", None) or "default"}
    if getattr(args, "provenance", None) is not None:  # the resolved design and canonical params hash
        rec["provenance"] = args.provenance
    if seeded:
        s = getattr(args, "seed", None)
        if s is None:
            s = parse_toml(data.decode("utf-8"), "parameter file").get("simulation", {}).get("seed")
        rec["seed"] = s
    versions = {"python": platform.python_version()}
    for dist in VERSIONED:
        try:
            versions[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[dist] = None
    rec["versions"] = versions
    return rec


def describe_design(d) -> str:
    """``design 2134:3 of model cacc2`` (with the deploy option when it is not the paper's) for a design ref."""
    if not d:
        return "no design"
    return (f"design {''.join(map(str, d['order']))}:{d['h']}" + ("" if d["deploy"] == "paper" else f" ({d['deploy']})")
            + f" of model {d['model']}")


def refuse_mixed(out: Path, prov: dict | None, outputs: list[str], doc: dict | None = None) -> None:
    """Refuse a run whose design or parameters differ from those of a run whose files stay in ``out``.

    ``prov`` is the run's provenance ({"design": ref or None, "params_sha256"}); a recorded run whose every
    file this run rewrites (``outputs``; a trailing / covers a directory) is replaced, not mixed.  Runs recorded
    without a provenance (older versions) are not compared.  ``doc``: the manifest already loaded (default:
    read from ``out``).  Called before a run computes, and again under the folder's lock just before its
    files move into place (:meth:`platoon_smo.common.outputs.StagedRun.commit`): two runs started at once
    are compared too.

    Raises
    ------
    ParameterError
        Naming the other run, its design or parameters, and the files that would stay.
    """
    if prov is None:
        return
    if doc is None:
        try:
            doc = load(out)
        except ManifestError:
            return  # reported as a problem of the directory before the run
    if not doc:
        return
    mine = [o for o in outputs if not o.endswith("/")]
    dirs = [o for o in outputs if o.endswith("/")]
    for k, r in enumerate(doc["runs"]):
        other = r.get("provenance")
        if not isinstance(other, dict):
            continue
        kept = sorted(f for f, e in doc["files"].items() if e["run"] == k and f not in mine
                      and not any(f.startswith(d) for d in dirs))
        if not kept:
            continue
        shown = ", ".join(kept[:3]) + (", ..." if len(kept) > 3 else "")
        if other.get("params_sha256") != prov.get("params_sha256"):
            raise ParameterError(f"--out {out} holds outputs of '{r.get('command')}' made with other parameters "
                                 f"(sha256 {str(other.get('params_sha256'))[:12]}..., here "
                                 f"{str(prov.get('params_sha256'))[:12]}...: {shown}); one directory holds one "
                                 "parameter set: choose another --out")
        a, b = other.get("design"), prov.get("design")
        if a is not None and b is not None and a != b:
            raise ParameterError(f"--out {out} holds outputs of '{r.get('command')}' for {describe_design(a)} "
                                 f"({shown}); this run is for {describe_design(b)}: one directory holds one design; "
                                 f"pass --design {''.join(map(str, a['order']))}:{a['h']}"
                                 + ("" if a["deploy"] == "paper" else f" --deploy {a['deploy']}")
                                 + " (or the design.json of that run), or choose another --out")
