"""Runs that leave all of their outputs or none: staging, commit, private temporaries, signals.

:class:`StagedRun` gives a run a staging directory inside its output directory
(``DIR/.platoon-smo-run-<host>-<pid>-<random>/``, the same file system, so that moving is a rename).
The run writes everything there; :meth:`StagedRun.commit` checks that every output can take its
place (a file where a directory is needed is refused before anything moves), moves the files in
with signals held off, and records them in ``DIR/manifest.json`` (:mod:`.manifest`).  A run that
fails, is interrupted or returns an error status leaves ``DIR`` as it was (a directory it created is
removed again); one killed with SIGKILL leaves its staging directory, which the next run removes
(:mod:`.temps`).

:func:`private_tempdir` points :mod:`tempfile` and ``$TMPDIR`` (hence the compiler) at a directory
of this process for the length of a run, and :func:`signals_as_exceptions` turns SIGTERM and SIGHUP
into :class:`Terminated`, so that ``finally`` clauses clean up on those too.
"""

from __future__ import annotations

import os
import shutil
import signal
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path

from .errors import ParameterError
from .manifest import MANIFEST, ManifestError, load, sha256_file, update
from .temps import TEMP_NAME, reap_stale, temp_prefix
from .validate import check_targets

__all__ = ["StagedRun", "private_tempdir", "signals_as_exceptions", "signals_held", "Terminated", "final_path"]


class Terminated(BaseException):
    """SIGTERM or SIGHUP arrived (a BaseException, like KeyboardInterrupt: nothing catches it by accident)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


@contextmanager
def signals_as_exceptions():
    """Within the block, SIGTERM and SIGHUP raise :class:`Terminated` (main thread only; restored after)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def raise_terminated(signum, frame):
        raise Terminated(signum)

    old = {}
    for s in (signal.SIGTERM, getattr(signal, "SIGHUP", None)):
        if s is not None and signal.getsignal(s) is signal.SIG_DFL:
            old[s] = signal.signal(s, raise_terminated)
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


@contextmanager
def signals_held():
    """Within the block, SIGINT, SIGTERM and SIGHUP are held back and delivered after it (POSIX)."""
    sigs = {signal.SIGINT, signal.SIGTERM} | ({signal.SIGHUP} if hasattr(signal, "SIGHUP") else set())
    can = hasattr(signal, "pthread_sigmask")
    old = signal.pthread_sigmask(signal.SIG_BLOCK, sigs) if can else None
    try:
        yield
    finally:
        if can:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


@contextmanager
def private_tempdir():
    """A temporary directory of this process, used by :mod:`tempfile` and ``$TMPDIR`` within the block.

    Stale ones of dead processes in the system temporary directory are removed first; this one is
    removed at the end, whatever happens (SIGKILL aside: then the next run removes it).
    """
    base = tempfile.gettempdir()
    reap_stale(base)
    d = tempfile.mkdtemp(prefix=temp_prefix("tmp"), dir=base)
    old_dir, old_env = tempfile.tempdir, os.environ.get("TMPDIR")
    tempfile.tempdir = d
    os.environ["TMPDIR"] = d
    try:
        yield Path(d)
    finally:
        tempfile.tempdir = old_dir
        if old_env is None:
            os.environ.pop("TMPDIR", None)
        else:
            os.environ["TMPDIR"] = old_env
        shutil.rmtree(d, ignore_errors=True)


def final_path(args, path) -> Path:
    """Where ``path`` (inside a run's staging directory ``args.out``) will be after the commit.

    For messages: a command prints the final location of what it wrote, not the staging directory.
    """
    final = getattr(args, "final_out", None)
    path = Path(path)
    if final is None:
        return path
    try:
        return Path(final) / path.relative_to(args.out)
    except ValueError:
        return path


@contextmanager
def _locked(directory: Path):
    """An exclusive ``flock`` on the directory itself (no lock file is left behind); a no-op without flock."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | getattr(os, "O_CLOEXEC", 0))
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


class StagedRun:
    """Stage a run's outputs inside ``out`` and move them into place at the end, or not at all.

    Parameters
    ----------
    out : the output directory (created, with its missing parents, on entry; removed again on failure)
    name : the argument that named it, for messages

    Examples
    --------
    >>> import pathlib, tempfile
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "r"
    >>> with StagedRun(out) as run:
    ...     _ = (run.stage / "a.txt").write_text("x")
    ...     run.commit({"command": "demo"})
    ['a.txt']
    >>> sorted(p.name for p in out.iterdir())
    ['a.txt', 'manifest.json']
    """

    def __init__(self, out: str | os.PathLike, name: str = "--out"):
        self.out = Path(out)
        self.name = name
        self.stage: Path | None = None
        self.created: list[Path] = []
        self.reaped: list[str] = []
        self.committed = False

    def __enter__(self) -> StagedRun:
        try:
            missing = []
            q = self.out.absolute()
            while not os.path.lexists(q):
                missing.append(q)
                q = q.parent
            for d in reversed(missing):
                os.mkdir(d)
                self.created.append(d)
            self.reaped = reap_stale(self.out)
            self.stage = Path(tempfile.mkdtemp(prefix=temp_prefix("run"), dir=self.out))
        except OSError as exc:
            self._rollback()
            raise ParameterError(f"{self.name} {str(self.out)!r}: cannot write there: {exc.strerror or exc}") from None
        return self

    def files(self) -> list[str]:
        """The files staged so far, as sorted relative paths (temporaries of atomic writes excluded)."""
        found = []
        for root, dirs, names in os.walk(self.stage):
            dirs.sort()
            for n in names:
                if not TEMP_NAME.match(n):
                    found.append((Path(root) / n).relative_to(self.stage).as_posix())
        return sorted(found)

    def commit(self, record: dict, recheck=None) -> list[str]:
        """Move the staged files into ``out`` and record them, with ``record``, in the manifest.

        ``recheck(manifest)`` (the manifest as it is now, or None) runs under the folder's lock before
        anything moves: it raises to refuse the commit (another run committed meanwhile).  The lock is
        held until the manifest is written.

        Returns
        -------
        list of str
            The relative paths moved.

        Raises
        ------
        ParameterError
            An output cannot take its place (e.g. a directory of that name exists); nothing was moved.
        """
        if self.stage is None or self.committed:
            raise RuntimeError("commit() outside the run or twice")
        files = self.files()
        hashes = {rel: sha256_file(self.stage / rel) for rel in files}
        with signals_held(), _locked(self.out):  # one commit at a time per directory (the manifest is shared)
            check_targets(self.out, files + [MANIFEST], self.name)
            if recheck is not None:
                try:
                    current = load(self.out)
                except ManifestError:
                    current = None
                recheck(current)
            for rel in files:
                dst = self.out / rel
                dst.parent.mkdir(parents=True, exist_ok=True)
                os.replace(self.stage / rel, dst)
            update(self.out, hashes, record)
            self.committed = True
        return files

    def _rollback(self) -> None:
        for d in reversed(self.created):
            try:
                os.rmdir(d)
            except OSError:
                break
        self.created = []

    def __exit__(self, *exc) -> bool:
        if self.stage is not None:
            shutil.rmtree(self.stage, ignore_errors=True)
        if not self.committed:
            self._rollback()
        return False
