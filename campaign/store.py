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
import json
from pathlib import Path

import numpy as np

from platoon_smo.common.errors import ParameterError
from platoon_smo.common.io import atomic_write_bytes, atomic_write_text, write_json

__all__ = ["Store", "to_arrow", "MANIFEST", "PARTS", "RUNS"]

MANIFEST = "manifest.json"
PARTS = "parts"
RUNS = "runs.parquet"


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
        if man.exists():
            try:
                m = json.loads(man.read_text())
                other = m["spec_hash"]
            except (OSError, ValueError, KeyError, TypeError) as exc:
                raise ParameterError(f"{str(man)!r} is unreadable ({exc}); it cannot tell which spec made the "
                                     f"parts in {str(o)!r}: give a new --out or delete the directory") from None
            if other != self.hash:
                raise ParameterError(f"{str(o)!r} holds campaign {m.get('name', '?')!r} with spec hash {other}, "
                                     f"not this spec's {self.hash}: a different spec cannot resume it; give a new "
                                     f"--out (or delete the directory)")
            return "resume"
        if any(o.iterdir()):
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
        write_json(self.out / MANIFEST, {"format": 1, "spec_hash": self.hash, "name": self.name,
                                         "runs": c["runs"], "chunk": c["chunk"]})
        atomic_write_text(self.out / "spec.toml", spec_text)

    def part_path(self, c: int) -> Path:
        """File of chunk ``c``."""
        return self.parts / f"part-{c:06d}.parquet"

    def _valid(self, c: int, lo: int, hi: int, plan: dict | None) -> bool:
        import pyarrow.parquet as pq

        p = self.part_path(c)
        try:
            t = pq.read_table(p)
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
        import pyarrow.parquet as pq

        p = self.out / RUNS
        if not p.exists():
            return False
        try:
            t = pq.read_table(p, columns=["run"])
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
        import pyarrow.parquet as pq

        present = all(self.part_path(c).exists() for c in range(n_chunks))
        if not present and self._complete_runs(n_runs):
            self._remove_parts()
            return pq.read_table(self.out / RUNS)
        tables = []
        for c in range(n_chunks):
            p = self.part_path(c)
            if not p.exists():
                raise ParameterError(f"part {p.name} is missing; re-run the same command to compute it")
            tables.append(pq.read_table(p).replace_schema_metadata(None))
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
        return pq.read_table(self.out / RUNS)

    def _remove_parts(self) -> None:
        if self.parts.is_dir():
            for f in self.parts.iterdir():
                f.unlink(missing_ok=True)
            self.parts.rmdir()
