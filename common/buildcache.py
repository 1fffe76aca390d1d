"""A cache of compiled libraries that loads only what it built itself.

A library in the cache lives at ``<root>/<key>/<name>.so``, where the key is a content hash of
everything that determines it (sources, flags, the compiler's identity: :func:`compiler_identity`).
After a successful build, :func:`record` writes a sidecar ``<name>.so.sha256`` holding the key and the
SHA-256 of the library.  :func:`load_verified` loads a library only when

* the sidecar exists and names the same key,
* the library's bytes hash to the recorded value (and exactly those bytes are loaded, from a private
  copy: no window to swap the file between check and load),
* the library, its sidecar and their directory belong to the current user and are not writable by
  group or others.

Anything else (a stray, planted, truncated or stale library, or a half-finished build) is not loaded:
the caller rebuilds.  The sidecar guards against accidents and against files dropped into the
cache by others; it cannot guard against someone who can write as you (they could write the sidecar
too) -- for that the ownership and permission checks refuse a cache others can write to.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import shutil
import stat
import subprocess
import tempfile
from pathlib import Path

from .errors import ModelError, ParameterError
from .io import atomic_write_text
from .limits import MAX_LIBRARY_BYTES
from .temps import temp_prefix
from .validate import read_input_file

__all__ = ["record", "load_verified", "verify", "compiler_identity", "SIDECAR_SUFFIX"]

#: suffix of the sidecar of a cached library
SIDECAR_SUFFIX = ".sha256"


def compiler_identity(cc: str) -> str:
    """The resolved path of ``cc`` and the first line of ``cc --version`` (part of the cache key)."""
    path = shutil.which(cc) or cc
    try:
        proc = subprocess.run([path, "--version"], capture_output=True, text=True, timeout=30)
        first = (proc.stdout or proc.stderr).splitlines()[:1]
    except (OSError, subprocess.SubprocessError):
        first = []
    return f"{os.path.realpath(path)} {first[0] if first else '?'}"


def _sidecar(lib: Path) -> Path:
    return lib.with_name(lib.name + SIDECAR_SUFFIX)


def record(lib: str | os.PathLike, key: str) -> None:
    """Write the sidecar of a library just built (its key and SHA-256).

    The library, the sidecar and their directory are made writable by their owner only (a umask of
    002 would otherwise leave them group-writable, which :func:`verify` refuses).
    """
    lib = Path(lib)
    h = hashlib.sha256(lib.read_bytes()).hexdigest()
    side = _sidecar(lib)
    atomic_write_text(side, json.dumps({"key": key, "sha256": h}, sort_keys=True) + "\n")
    for path, mode in ((lib, 0o755), (side, 0o644), (lib.parent, 0o755)):
        os.chmod(path, mode)


def _unsafe(st: os.stat_result, what: str) -> str | None:
    if hasattr(os, "geteuid") and st.st_uid != os.geteuid():
        return f"{what} belongs to uid {st.st_uid}, not to you"
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return f"{what} is writable by group or others"
    return None


def verify(lib: str | os.PathLike, key: str, data: bytes | None = None) -> str | None:
    """Why the cached library ``lib`` must not be loaded; None when it may.

    ``data``, when given, are the library's bytes as read for loading (they are what is hashed).
    """
    lib = Path(lib)
    side = _sidecar(lib)
    try:
        st = os.lstat(lib)
        if not stat.S_ISREG(st.st_mode):
            return f"{lib} is not a regular file"
        for path, what in ((lib.parent, "its directory"), (lib, "the library")):
            why = _unsafe(os.lstat(path), what)
            if why:
                return why
        if not side.is_file():
            return f"it has no sidecar {side.name} (not built by this cache, or the build did not finish)"
        why = _unsafe(os.lstat(side), "its sidecar")
        if why:
            return why
        meta = json.loads(read_input_file(side, "sidecar", 1 << 16, follow_symlinks=False))
        if not isinstance(meta, dict) or meta.get("key") != key:
            return f"its sidecar names another key ({meta.get('key') if isinstance(meta, dict) else meta!r})"
        if data is None:
            data = read_input_file(lib, "the cached library", MAX_LIBRARY_BYTES, follow_symlinks=False)
        if hashlib.sha256(data).hexdigest() != meta.get("sha256"):
            return "its SHA-256 differs from the one recorded after the build"
    except FileNotFoundError:
        return "it does not exist"
    except (OSError, ValueError) as exc:  # ParameterError is a ValueError: not a regular file, too large
        return f"it cannot be checked ({exc})"
    return None


def load_verified(lib: str | os.PathLike, key: str) -> tuple[ctypes.CDLL | None, str | None]:
    """Load ``lib`` if :func:`verify` accepts it: (the library, None), else (None, the reason).

    The bytes are read once; those bytes are hashed, copied to a private file of a fresh name and
    loaded from there (then the copy is removed).  So what runs is what was checked, even if the cache
    entry is replaced in between, and ``dlopen`` cannot hand back another library loaded earlier under
    the same name (it matches loaded libraries by name first).

    Raises
    ------
    ModelError
        The verified library cannot be loaded (``dlopen`` failed).
    """
    lib = Path(lib)
    if not os.path.lexists(lib):
        return None, "it does not exist"
    try:  # a regular file (not a FIFO: opened without blocking, never followed through a symlink), bounded
        data = read_input_file(lib, "the cached library", MAX_LIBRARY_BYTES, follow_symlinks=False)
    except ParameterError as exc:
        return None, str(exc).split(": ", 1)[-1]
    why = verify(lib, key, data)
    if why is not None:
        return None, why
    d = tempfile.mkdtemp(prefix=temp_prefix("lib"))  # 0700, in the run's private temporary directory
    try:
        copy = Path(d) / lib.name
        fdc = os.open(copy, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o500)
        with os.fdopen(fdc, "wb") as fh:
            fh.write(data)
        try:
            return ctypes.CDLL(str(copy)), None
        except OSError as exc:
            raise ModelError(f"cannot load the verified library {lib}: {exc}") from None
    finally:
        shutil.rmtree(d, ignore_errors=True)
