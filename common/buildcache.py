"""A cache of compiled libraries that loads only what it built itself.

A library in the cache lives at ``<root>/<key>/<name>.so``, where the key is a content hash of
everything that determines it (sources, flags, the compiler's identity: :func:`compiler_identity`).
After a successful build, :func:`record` writes a sidecar ``<name>.so.sha256`` holding the key and the
SHA-256 of the library.  :func:`load_verified` loads a library only when

* the sidecar exists and names the same key,
* the library's bytes, read through the very file descriptor that is then passed to ``dlopen``
  (``/proc/self/fd/N``: no window to swap the file between check and load), hash to the recorded value,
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
from pathlib import Path

from .errors import ModelError
from .io import atomic_write_text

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


def verify(lib: str | os.PathLike, key: str, fd: int | None = None) -> str | None:
    """Why the cached library ``lib`` must not be loaded; None when it may.

    ``fd``, when given, is an open descriptor of ``lib`` whose bytes are hashed (the same file is loaded).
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
        meta = json.loads(side.read_text())
        if not isinstance(meta, dict) or meta.get("key") != key:
            return f"its sidecar names another key ({meta.get('key') if isinstance(meta, dict) else meta!r})"
        h = hashlib.sha256()
        if fd is None:
            h.update(lib.read_bytes())
        else:
            os.lseek(fd, 0, os.SEEK_SET)
            for chunk in iter(lambda: os.read(fd, 1 << 20), b""):
                h.update(chunk)
        if h.hexdigest() != meta.get("sha256"):
            return "its SHA-256 differs from the one recorded after the build"
    except FileNotFoundError:
        return "it does not exist"
    except (OSError, ValueError) as exc:
        return f"it cannot be checked ({exc})"
    return None


def load_verified(lib: str | os.PathLike, key: str) -> tuple[ctypes.CDLL | None, str | None]:
    """Load ``lib`` if :func:`verify` accepts it: (the library, None), else (None, the reason).

    Raises
    ------
    ModelError
        The verified library cannot be loaded (``dlopen`` failed).
    """
    lib = Path(lib)
    if not os.path.lexists(lib):
        return None, "it does not exist"
    try:
        fd = os.open(lib, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NOFOLLOW", 0))
    except OSError as exc:
        return None, f"it cannot be opened ({exc.strerror or exc})"
    try:
        why = verify(lib, key, fd)
        if why is not None:
            return None, why
        via = f"/proc/self/fd/{fd}"
        target = via if os.path.exists(via) else str(lib)
        try:
            return ctypes.CDLL(target), None
        except OSError as exc:
            raise ModelError(f"cannot load the verified library {lib}: {exc}") from None
    finally:
        os.close(fd)
