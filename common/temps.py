"""Temporary files and directories that name their owner, so that a later run can remove them.

A process killed with SIGKILL cannot clean up.  Every temporary this package creates is therefore
named ``.platoon-smo-<kind>-<host>-<pid>-<random>[.<what>]``; :func:`reap_stale` removes the
entries of a directory whose owner (same host) is no longer running.  Every run reaps its output
directory, the build cache it uses and the system temporary directory before it starts.

Examples
--------
>>> import os
>>> p = temp_prefix("run")
>>> p.startswith(".platoon-smo-run-") and p.endswith(f"-{os.getpid()}-")
True
>>> is_stale(p + "abc123"), is_stale("results.json")
(False, False)
"""

from __future__ import annotations

import os
import re
import shutil
import socket

__all__ = ["temp_prefix", "is_stale", "reap_stale", "owner_alive", "HOST", "TEMP_NAME"]

#: this host's name as it appears in temporary names (letters and digits only)
HOST = re.sub(r"[^A-Za-z0-9]", "", socket.gethostname())[:40] or "host"

TEMP_NAME = re.compile(r"^\.?platoon-smo-(?P<kind>[a-z]+)-(?P<host>[A-Za-z0-9]+)-(?P<pid>[0-9]+)-[A-Za-z0-9_]+(\..*)?$")


def temp_prefix(kind: str) -> str:
    """The name prefix of a temporary of ``kind`` (``run``, ``tmp``, ``build``) owned by this process."""
    return f".platoon-smo-{kind}-{HOST}-{os.getpid()}-"


def owner_alive(pid: int) -> bool:
    """Whether process ``pid`` exists on this host (a process of another user counts as alive)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OverflowError:
        return False
    return True


def is_stale(name: str) -> bool:
    """Whether ``name`` is a temporary of this package whose owner on this host has ended.

    An entry of the running process itself, or of another host, is never stale.
    """
    m = TEMP_NAME.match(name)
    if m is None or m.group("host") != HOST:
        return False
    pid = int(m.group("pid"))
    return pid != os.getpid() and not owner_alive(pid)


def reap_stale(directory: str | os.PathLike) -> list[str]:
    """Remove the stale temporaries (:func:`is_stale`) directly inside ``directory``; their names.

    Best effort: an entry that cannot be removed is left (and not listed); a missing directory is empty.
    """
    removed = []
    try:
        entries = list(os.scandir(directory))
    except OSError:
        return removed
    for e in entries:
        if not is_stale(e.name):
            continue
        try:
            if e.is_dir(follow_symlinks=False):
                shutil.rmtree(e.path)
            else:
                os.unlink(e.path)
            removed.append(e.name)
        except OSError:
            pass
    return sorted(removed)
