"""Atomic, deterministic writing of reports (JSON, Markdown, CSV, PNG)."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from .numbers import REPORT_SIG, round_floats
from .temps import temp_prefix

__all__ = ["atomic_write_text", "atomic_write_bytes", "write_json", "dumps_json", "stamp_json"]


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file and ``os.replace``.

    A reader never sees a half-written file: either the old content or the new.  The temporary is
    named after this process (:func:`platoon_smo.common.temps.temp_prefix`), so that one left by a
    killed process is removed by the next run (:func:`platoon_smo.common.temps.reap_stale`).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=temp_prefix("tmp"), suffix=f".{path.name}.tmp", dir=path.parent)
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write UTF-8 ``text`` atomically (see :func:`atomic_write_bytes`)."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def dumps_json(obj, sig: int | None = REPORT_SIG) -> str:
    """Serialise ``obj`` the same way on every run: sorted keys, fixed indent, no NaN.

    Floats are rounded to ``sig`` significant digits (:mod:`platoon_smo.common.numbers`; default
    :data:`REPORT_SIG`, pass ``EXACT_SIG`` for values from the exact design, None for no rounding).
    """
    if sig is not None:
        obj = round_floats(obj, sig)
    return json.dumps(obj, indent=1, sort_keys=True, allow_nan=False) + "\n"


def write_json(path: str | os.PathLike, obj, sig: int | None = REPORT_SIG) -> Path:
    """Write ``obj`` as deterministic JSON (see :func:`dumps_json`), atomically."""
    return atomic_write_text(path, dumps_json(obj, sig))


def stamp_json(paths, provenance: dict, key: str = "provenance") -> None:
    """Add ``{key: provenance}`` to each JSON object file of ``paths`` that exists (rewritten atomically).

    The values already in the file are written back unrounded (they were rounded when first written).
    """
    from .limits import MAX_REPORT_JSON_BYTES
    from .validate import read_json_file

    for p in paths:
        p = Path(p)
        if not p.is_file():
            continue
        doc = read_json_file(p, "output", limit=MAX_REPORT_JSON_BYTES)
        if isinstance(doc, dict):
            doc[key] = provenance
            write_json(p, doc, sig=None)
