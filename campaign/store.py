"""The output directory of a campaign: its manifest, one parquet part file per chunk, and runs.parquet.

``DIR/manifest.json`` records the spec hash; ``DIR/spec.toml`` is a copy of the spec as given;
``DIR/parts/part-NNNNNN.parquet`` holds the runs of chunk NNNNNN (inputs and outcomes), written
atomically (temporary file + ``os.replace``) as soon as the chunk is done.  Re-running the same spec
into the same directory keeps every valid part and computes the others; a part that cannot be read,
or whose runs or spec hash do not match, is deleted and computed again.  When every chunk is there,
the parts are concatenated into ``DIR/runs.parquet`` (atomically) and then removed: a complete
runs.parquet whose spec hash and runs match stands for all chunks (a re-run computes nothing).  A
directory that holds another campaign (another spec hash), or other files, is refused.
"""

from __future__ import annotations

import io
import os
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from platoon_smo.common.errors import ParameterError
from platoon_smo.common.io import atomic_write_bytes, atomic_write_text, write_json
from platoon_smo.common.limits import MAX_MANIFEST_BYTES, MAX_RUNS_TABLE_BYTES
from platoon_smo.common.validate import check_input_file, read_json_file

__all__ = ["Store", "to_arrow", "MANIFEST", "PARTS", "RUNS", "SPEC_COPY", "OUTPUTS", "is_campaign_folder",
           "check_folder"]

MANIFEST = "manifest.json"
PARTS = "parts"
RUNS = "runs.parquet"
#: the copy of the spec as given
SPEC_COPY = "spec.toml"
#: what a complete campaign folder holds besides its manifest (the figures: campaign/report.py FIGURES)
OUTPUTS = (RUNS, SPEC_COPY, "campaign.json", "campaign.md", "fig_detection.png", "fig_false_alarm.png", "fig_harm.png")


def _read_manifest(path: Path) -> dict:
    """A campaign manifest, read as untrusted input (regular file, bounded size and nesting)."""
    m = read_json_file(path, "campaign manifest", limit=MAX_MANIFEST_BYTES)
    if not (isinstance(m, dict) and isinstance(m.get("spec_hash"), str)):
        raise ParameterError(f"campaign manifest {str(path)!r} is not an object with a 'spec_hash'")
    return m


def to_arrow(columns: dict, metadata: dict | None = None):
    """A pyarrow Table from numpy columns (object arrays become strings)."""
    import pyarrow as pa

    arrays, names = [], []
    for k, v in columns.items():
        v = np.asarray(v)
        if v.dtype == object:
            arrays.append(pa.array([str(x) for x in v], type=pa.string()))
        else:
            arrays.append(pa.array(v))
        names.append(k)
    t = pa.Table.from_arrays(arrays, names=names)
    if metadata:
        t = t.replace_schema_metadata({str(k): str(v) for k, v in metadata.items()})
    return t


def _table(p: Path, columns=None):
    """A parquet file of the campaign folder, checked to be a regular file first (a FIFO would block the read)."""
    import pyarrow.parquet as pq

    check_input_file(p, "campaign run table", MAX_RUNS_TABLE_BYTES, follow_symlinks=False)
    return pq.read_table(p, columns=columns)


def _parquet_bytes(table) -> bytes:
    import pyarrow.parquet as pq

    buf = io.BytesIO()
    pq.write_table(table, buf, compression="zstd")
    return buf.getvalue()


class Store:
    """One campaign's directory (see the module docstring)."""

    def __init__(self, out: str | Path, spec_hash: str, name: str = ""):
        self.out = Path(out)
        self.hash = spec_hash
        self.name = name
        self.parts = self.out / PARTS
        self.counts: dict = {}

    def check(self) -> str:
        """"new" or "resume"; raises ParameterError (nothing written) if the directory holds anything else."""
        o = self.out
        if str(o) == "":
            raise ParameterError("--out must name a directory; got ''")
        if o.exists() and not o.is_dir():
            raise ParameterError(f"--out must be a directory; got {str(o)!r}, an existing file")
        if not o.exists():
            parent = o.resolve().parent
            while not parent.exists():
                parent = parent.parent
            if not parent.is_dir():
                raise ParameterError(f"--out {str(o)!r} cannot be created: {str(parent)!r} is not a directory")
            return "new"
        man = o / MANIFEST
        if os.path.lexists(man):
            try:
                m = _read_manifest(man)
            except ParameterError as exc:
                raise ParameterError(f"{exc}; it cannot tell which spec made the parts in {str(o)!r}: give a new "
                                     "--out or delete the directory") from None
            other = m["spec_hash"]
            if other != self.hash:
                raise ParameterError(f"{str(o)!r} holds campaign {m.get('name', '?')!r} with spec hash {other}, "
                                     f"not this spec's {self.hash}: a different spec cannot resume it; give a new "
                                     f"--out (or delete the directory)")
            return "resume"
        if any(not e.name.startswith(".") for e in o.iterdir()):
            raise ParameterError(f"--out {str(o)!r} is not empty and holds no campaign ({MANIFEST} missing): "
                                 f"give a new or empty directory, e.g. {str(o / 'campaign')!r}")
        return "new"

    def init(self, normalized: dict, spec_text: str) -> None:
        """Create the directory, write the manifest and the spec copy, remove temporary files of a killed run."""
        self.parts.mkdir(parents=True, exist_ok=True)
        for d in (self.out, self.parts):
            for f in d.glob(".*.tmp"):
                f.unlink(missing_ok=True)
        c = normalized["campaign"]
        self.counts = {"runs": c["runs"], "chunk": c["chunk"]}
        write_json(self.out / MANIFEST, {"format": 1, "spec_hash": self.hash, "name": self.name, **self.counts})
        atomic_write_text(self.out / SPEC_COPY, spec_text)

    def record_files(self) -> None:
        """Record the sha256 of every output in the manifest, once the campaign is complete ('check' compares them)."""
        from platoon_smo.common.manifest import sha256_file

        files = {n: sha256_file(self.out / n) for n in OUTPUTS if (self.out / n).is_file()}
        write_json(self.out / MANIFEST, {"format": 1, "spec_hash": self.hash, "name": self.name, **self.counts,
                                         "files": files})

    @contextmanager
    def locked(self):
        """Hold the campaign folder for this process: created if missing, locked with ``flock``; a second
        campaign into the same folder at the same time is refused (exit 2), never interleaved.

        A folder this call created is removed again if the campaign fails before writing anything into it.
        """
        import fcntl

        created, q = [], self.out.absolute()
        while not os.path.lexists(q):
            created.append(q)
            q = q.parent
        try:
            for d in reversed(created):
                os.mkdir(d)
            fd = os.open(self.out, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | getattr(os, "O_CLOEXEC", 0))
        except OSError as exc:
            self._remove_created(created)
            raise ParameterError(f"--out {str(self.out)!r}: cannot write there: {exc.strerror or exc}") from None
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise ParameterError(f"--out {str(self.out)!r}: another campaign is writing into this folder now; "
                                     "wait for it to finish (then re-run to resume or reuse it), or give another "
                                     "--out") from None
            try:
                yield self
            except BaseException:
                self._remove_created(created)
                raise
        finally:
            os.close(fd)

    @staticmethod
    def _remove_created(created) -> None:
        for d in created:  # innermost first; stops at the first that is not empty
            try:
                os.rmdir(d)
            except OSError:
                break

    def part_path(self, c: int) -> Path:
        """File of chunk ``c``."""
        return self.parts / f"part-{c:06d}.parquet"

    def _valid(self, c: int, lo: int, hi: int, plan: dict | None) -> bool:

        p = self.part_path(c)
        try:
            t = _table(p)
            meta = t.schema.metadata or {}
            runs = t.column("run").to_numpy()
            if not (meta.get(b"spec_hash", b"").decode() == self.hash and runs.shape == (hi - lo,)
                    and bool(np.array_equal(runs, np.arange(lo, hi)))):
                return False
            if plan is not None:  # the part's runs are the plan's runs (seed and attack of every row)
                return (bool(np.array_equal(t.column("seed").to_numpy(), plan["seed"][lo:hi]))
                        and t.column("attack").to_pylist() == list(plan["attack"][lo:hi]))
            return True
        except Exception:  # noqa: BLE001 - any unreadable or malformed part is recomputed
            return False

    def _complete_runs(self, n_runs: int) -> bool:
        """DIR/runs.parquet is readable, of this spec, and holds runs 0..n_runs-1 in order."""

        p = self.out / RUNS
        if not p.exists():
            return False
        try:
            t = _table(p, columns=["run"])
            meta = t.schema.metadata or {}
            runs = t.column("run").to_numpy()
        except Exception:  # noqa: BLE001 - an unreadable runs.parquet is rebuilt
            return False
        return meta.get(b"spec_hash", b"").decode() == self.hash and bool(np.array_equal(runs, np.arange(n_runs)))

    def done(self, ranges, plan: dict | None = None) -> tuple[set[int], list[int]]:
        """(chunks already done, chunks whose part was invalid and has been deleted).

        A complete runs.parquet of this spec stands for every chunk; a part must be readable, of this
        spec hash, and hold the planned runs (with ``plan``: the same seed and attack on every row)."""
        ok, bad = set(), []
        n_runs = ranges[-1][1] if ranges else 0
        if self._complete_runs(n_runs):
            return set(range(len(ranges))), bad
        if not self.parts.is_dir():
            return ok, bad
        present = {int(p.stem.split("-")[1]) for p in self.parts.glob("part-*.parquet")
                   if p.stem.split("-")[1].isdigit()}
        for c in sorted(present):
            if c < len(ranges) and self._valid(c, *ranges[c], plan):
                ok.add(c)
            else:
                self.part_path(c).unlink(missing_ok=True)
                bad.append(c)
        return ok, bad

    def write_part(self, c: int, columns: dict) -> Path:
        """Write chunk ``c`` atomically."""
        t = to_arrow(columns, {"spec_hash": self.hash, "chunk": c})
        return atomic_write_bytes(self.part_path(c), _parquet_bytes(t))

    def assemble(self, n_chunks: int, n_runs: int):
        """Concatenate the parts into DIR/runs.parquet (atomically), remove them; returns the pyarrow Table.

        If the parts are gone and DIR/runs.parquet is complete (a finished campaign), that is read instead.

        Raises
        ------
        ParameterError
            If a part is missing, or parts were computed by different builds of the compiled loop for the
            same design (the code changed between an interrupted run and its resumption).
        """
        import pyarrow as pa

        present = all(self.part_path(c).exists() for c in range(n_chunks))
        if not present and self._complete_runs(n_runs):
            self._remove_parts()
            return _table(self.out / RUNS)
        tables = []
        for c in range(n_chunks):
            p = self.part_path(c)
            if not p.exists():
                raise ParameterError(f"part {p.name} is missing; re-run the same command to compute it")
            tables.append(_table(p).replace_schema_metadata(None))
        t = pa.concat_tables(tables) if tables else None
        keys = {}
        for d, dep, tau, b in zip(t.column("design").to_pylist(), t.column("deploy").to_pylist(),
                                  t.column("tau").to_pylist(), t.column("build").to_pylist()):
            if b:
                keys.setdefault((d, dep, tau), set()).add(b)
        mixed = {k: sorted(v) for k, v in keys.items() if len(v) > 1}
        if mixed:
            raise ParameterError(f"the parts of {str(self.out)!r} were computed by different builds of the compiled "
                                 f"loop ({mixed}): the code changed since the first chunks; give a new --out")
        t = t.replace_schema_metadata({"spec_hash": self.hash, "name": self.name})
        atomic_write_bytes(self.out / RUNS, _parquet_bytes(t))
        self._remove_parts()  # runs.parquet now holds every run
        return _table(self.out / RUNS)

    def _remove_parts(self) -> None:
        if self.parts.is_dir():
            for f in self.parts.iterdir():
                f.unlink(missing_ok=True)
            self.parts.rmdir()


# ------------------------------------------------------------------ 'platoon-smo check' of a campaign folder

def is_campaign_folder(out: str | Path) -> bool:
    """``out/manifest.json`` is a campaign's (it names a spec hash), not a staged run's."""
    try:
        _read_manifest(Path(out) / MANIFEST)
        return True
    except ParameterError:
        return False


def _have_pyarrow() -> bool:
    import importlib.util

    return importlib.util.find_spec("pyarrow") is not None


def check_folder(out: str | Path):
    """What ``platoon-smo check`` finds in a campaign folder (a :class:`~platoon_smo.common.manifest.DirState`).

    Problems: an unreadable manifest; a campaign not finished (``parts/`` left, ``runs.parquet`` missing or
    not holding the manifest's runs of its spec hash); ``campaign.json`` of another spec or run count; an
    output missing, or changed since the campaign recorded its sha256; a file the campaign does not write.
    A manifest without file hashes (written by an older version) is checked for all but the hashes (noted).
    """
    from platoon_smo.common.manifest import DirState, sha256_file
    from platoon_smo.common.temps import TEMP_NAME

    o = Path(out)
    st = DirState()
    try:
        m = _read_manifest(o / MANIFEST)
    except ParameterError as exc:
        st.problems.append(str(exc))
        return st
    runs, h = m.get("runs"), m["spec_hash"]
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 0:
        st.problems.append(f"{MANIFEST}: 'runs' must be the campaign's number of runs; got {runs!r}")
        return st
    store = Store(o, h, str(m.get("name", "")))
    if (o / RUNS).exists() and not _have_pyarrow():
        hashed = isinstance(m.get("files"), dict) and RUNS in m["files"]
        st.notes.append(f"{RUNS} was not read (reading it needs pyarrow: pip install 'platoon-smo[campaign]'); "
                        + ("its bytes are checked against the manifest's sha256" if hashed else
                           "and the manifest records no sha256 of it: its contents are not checked"))
    elif not store._complete_runs(runs):
        if store.parts.is_dir():
            n = sum(1 for p in store.parts.glob("part-*.parquet"))
            st.problems.append(f"the campaign is not finished: {n} chunk files in {PARTS}/ and no complete {RUNS}; "
                               f"re-run the same 'platoon-smo campaign SPEC --out {o}' to compute the rest")
        elif (o / RUNS).exists():
            st.problems.append(f"{RUNS} does not hold runs 0..{runs - 1} of spec hash {h}")
        else:
            st.problems.append(f"{RUNS} is missing")
    try:
        summary = read_json_file(o / "campaign.json", "campaign.json", limit=MAX_MANIFEST_BYTES)
        r = summary.get("runs") if isinstance(summary, dict) else None
        total = r.get("total") if isinstance(r, dict) else None
        if not isinstance(summary, dict) or summary.get("spec_hash") != h or total != runs:
            st.problems.append(f"campaign.json is not the summary of this campaign (spec hash {h}, {runs} runs)")
    except ParameterError as exc:
        if (o / "campaign.json").exists() or not st.problems:
            st.problems.append(str(exc))
    files = m.get("files")
    present = [n for n in OUTPUTS if os.path.lexists(o / n)]
    expected = [n for n in OUTPUTS if n in files] if isinstance(files, dict) else list(OUTPUTS)
    missing = [n for n in expected if n not in present and n != RUNS]
    if missing and not st.problems:
        st.problems.append(f"{len(missing)} of the campaign's outputs missing ({', '.join(missing)})")
    if isinstance(files, dict):
        changed = []
        for n, want in sorted(files.items()):
            if n not in OUTPUTS:
                st.problems.append(f"{MANIFEST} records {n!r}, which a campaign does not write")
                continue
            try:
                if not (o / n).is_file() or (o / n).is_symlink() or sha256_file(o / n) != want:
                    changed.append(n)
            except OSError:
                changed.append(n)
        if changed:
            st.problems.append(f"{len(changed)} file(s) differ from {MANIFEST} ({', '.join(changed)}): changed after "
                               "the campaign wrote them")
        st.recorded = len(files)
    elif not st.problems:
        st.notes.append(f"{MANIFEST} records no file hashes (a campaign of an older version): the outputs are "
                        "complete, their contents are not compared")
        st.recorded = len(present)
    known = set(OUTPUTS) | {MANIFEST, PARTS}
    stray = sorted(e.name for e in os.scandir(o) if not e.name.startswith(".") and e.name not in known
                   and not TEMP_NAME.match(e.name))
    if stray:
        st.problems.append(f"{len(stray)} file(s) a campaign does not write ({', '.join(stray[:4])})")
    return st
