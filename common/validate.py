"""Validation of everything a run is given, before it computes: numbers, seeds, sizes, paths, files.

One module, so that every command refuses bad input the same way: a
:class:`~platoon_smo.common.errors.ParameterError` whose message names the argument, the value and
what was expected (the CLI turns it into one line and exit status 2, and writes nothing).

* numbers: :func:`number`, :func:`integer`, :func:`seed` (finite, in range, integral);
* sizes: :func:`within_limit` (a sample count or step count against :mod:`.limits`, checked before
  anything is allocated);
* paths: :func:`output_dir` (``--out``, ``--build-dir``: not empty, not under a file, not a kernel
  pseudo-filesystem, not a dangling symlink, not an existing non-directory, writable) and
  :func:`check_targets` (an output name that exists as the wrong kind of entry);
* files: :func:`read_input_file` (a regular file of bounded size, opened without blocking: a FIFO or
  ``/dev/zero`` is refused unread), :func:`read_json_file` and :func:`read_toml_file` (the same, parsed,
  nested at most :data:`~platoon_smo.common.limits.MAX_DATA_DEPTH` deep: never a RecursionError);
* argparse: :func:`argtype` wraps any of these as an argparse ``type=``.

Examples
--------
>>> number("0.5", "--dt", lo=0, hi=0.1, lo_open=True, unit="s")
Traceback (most recent call last):
...
platoon_smo.common.errors.ParameterError: --dt must be a finite number in (0, 0.1] s; got '0.5'
>>> seed(2 ** 64 + 1, "--seed")
Traceback (most recent call last):
...
platoon_smo.common.errors.ParameterError: --seed must be an integer in [0, 2**63); got 18446744073709551617
>>> integer("7", "--link", lo=1)
7
"""

from __future__ import annotations

import argparse
import json
import math
import os
import stat
from pathlib import Path

from .errors import ParameterError
from .limits import MAX_DATA_DEPTH, MAX_PARAMS_BYTES, MAX_SEED

__all__ = ["number", "integer", "seed", "within_limit", "output_dir", "out_path", "check_targets",
           "read_input_file", "check_input_file", "argtype", "parse_json", "parse_toml", "read_json_file",
           "read_toml_file", "data_depth", "human_bytes", "PSEUDO_FS"]

#: directories under which nothing is written: kernel interfaces, not storage
PSEUDO_FS = ("/proc", "/sys", "/dev")
#: ... except these, which are ordinary (tmpfs) storage
_PSEUDO_OK = ("/dev/shm",)


def _shown(value) -> str:
    return repr(value) if isinstance(value, str) else f"{value!r}"


def _range_text(lo, hi, lo_open: bool, hi_open: bool, unit: str) -> str:
    u = f" {unit}" if unit else ""
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}{u}"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {lo:g}{u}"
    if hi is not None:
        return f"{'<' if hi_open else '<='} {hi:g}{u}"
    return ""


def _prefix(name: str | None) -> str:
    return f"{name} " if name else ""


def number(value, name: str | None = None, lo: float | None = None, hi: float | None = None, *,
           lo_open: bool = False, hi_open: bool = False, unit: str = "", why: str = "") -> float:
    """``value`` (a number or its text) as a finite float in the given range.

    Parameters
    ----------
    value : int, float or str
    name : what the value is, for the message (``--dt``, ``[simulation].dt``)
    lo, hi : bounds (None: unbounded); ``lo_open``/``hi_open`` exclude them
    unit : unit shown in the message
    why : reason for the range, appended to the message

    Raises
    ------
    ParameterError
        Not a number, NaN or infinite, or outside the range; names ``name``, the value and the range.
    """
    rng = _range_text(lo, hi, lo_open, hi_open, unit)
    expected = f"must be a finite number{(' ' + rng) if rng else ''}"
    tail = f" ({why})" if why else ""
    if isinstance(value, bool):
        raise ParameterError(f"{_prefix(name)}{expected}; got {value!r}{tail}")
    try:
        v = float(value.strip()) if isinstance(value, str) else float(value)
    except (TypeError, ValueError, OverflowError):
        raise ParameterError(f"{_prefix(name)}{expected}; got {_shown(value)}{tail}") from None
    ok = math.isfinite(v)
    if ok and lo is not None:
        ok = v > lo if lo_open else v >= lo
    if ok and hi is not None:
        ok = v < hi if hi_open else v <= hi
    if not ok:
        raise ParameterError(f"{_prefix(name)}{expected}; got {_shown(value)}{tail}")
    return v


def integer(value, name: str | None = None, lo: int | None = None, hi: int | None = None, *,
            hi_open: bool = False, why: str = "", hi_text: str | None = None) -> int:
    """``value`` (an int or its decimal text; not a float, not a bool) as an int in [lo, hi].

    Raises
    ------
    ParameterError
        Not an integer or outside the range (the message names the value).
    """
    if lo is not None and hi is not None:
        rng = f" in [{lo}, {hi_text or hi}{')' if hi_open else ']'}"
    elif lo is not None:
        rng = f" >= {lo}"
    elif hi is not None:
        rng = f" {'<' if hi_open else '<='} {hi_text or hi}"
    else:
        rng = ""
    tail = f" ({why})" if why else ""
    msg = f"{_prefix(name)}must be an integer{rng}; got {_shown(value)}{tail}"
    if isinstance(value, bool):
        raise ParameterError(msg)
    if isinstance(value, int):
        v = value
    elif isinstance(value, str):
        s = value.strip()
        if not s or not (s.lstrip("+-").isdigit() and s.isascii()):
            raise ParameterError(msg)
        v = int(s)
    elif hasattr(value, "__index__"):  # numpy integers
        v = int(value.__index__())
    else:
        raise ParameterError(msg)
    if (lo is not None and v < lo) or (hi is not None and (v >= hi if hi_open else v > hi)):
        raise ParameterError(msg)
    return v


def seed(value, name: str | None = "seed") -> int:
    """A noise seed: an integer in [0, 2**63) (:data:`~platoon_smo.common.limits.MAX_SEED`).

    A larger seed is refused, never reduced: 2**64 + 1 must not silently be seed 1.
    """
    return integer(value, name, 0, MAX_SEED, hi_open=True, hi_text="2**63")


def human_bytes(n: float) -> str:
    """``n`` bytes as text with a binary prefix.

    >>> human_bytes(16.8e9), human_bytes(512)
    ('15.6 GiB', '512 B')
    """
    for unit, k in (("TiB", 2 ** 40), ("GiB", 2 ** 30), ("MiB", 2 ** 20), ("KiB", 2 ** 10)):
        if n >= k:
            return f"{n / k:.3g} {unit}"
    return f"{n:.0f} B"


def within_limit(count: float, limit: float, what: str, hint: str = "", bytes_each: float | None = None) -> None:
    """Refuse ``count`` > ``limit`` before allocating it.

    Parameters
    ----------
    count : the size a run would need (samples, steps, rows); computed from the arguments
    limit : the documented limit (:mod:`platoon_smo.common.limits`)
    what : names the value and the quantity, e.g. ``"--dt 1e-08 s: the example recording (3 s / dt)"``
    hint : how to get within the limit
    bytes_each : memory per unit, to show the total

    Raises
    ------
    ParameterError
        ``count`` is larger than ``limit`` (or not a finite number).
    """
    if isinstance(count, float) and not math.isfinite(count) or not count <= limit:
        mem = f" (~{human_bytes(count * bytes_each)})" if bytes_each and math.isfinite(count) else ""
        raise ParameterError(f"{what} is {count:.3g}{mem}, more than the limit {limit:.3g}"
                             + (f"; {hint}" if hint else ""))


def out_path(text: str, name: str = "--out") -> Path:
    """The text of an output directory argument as a Path; '' (which Path would read as '.') is refused."""
    if not isinstance(text, (str, os.PathLike)) or not str(text).strip():
        raise ParameterError(f"{name} must name a directory; got {str(text)!r} "
                             "(an empty path would write into the working directory)")
    if "\0" in str(text):
        raise ParameterError(f"{name} must not contain a NUL character; got {str(text)!r}")
    return Path(text)


def _kind(mode: int) -> str:
    for test, word in ((stat.S_ISDIR, "directory"), (stat.S_ISREG, "regular file"), (stat.S_ISFIFO, "FIFO"),
                       (stat.S_ISCHR, "character device"), (stat.S_ISBLK, "block device"),
                       (stat.S_ISSOCK, "socket"), (stat.S_ISLNK, "symlink")):
        if test(mode):
            return word
    return "special file"


def _under_pseudo(real: str) -> str | None:
    if any(real == ok or real.startswith(ok + "/") for ok in _PSEUDO_OK):
        return None
    return next((p for p in PSEUDO_FS if real == p or real.startswith(p + "/")), None)


def output_dir(value, name: str = "--out") -> Path:
    """Check that ``value`` can be the output directory of a run, without creating anything.

    It must be non-empty; an existing directory, or a path whose nearest existing ancestor is a
    directory (then it is created); not under /proc, /sys or /dev (except /dev/shm); not a
    dangling symlink; writable.

    Raises
    ------
    ParameterError
        Naming the path and what is wrong with it.
    """
    p = out_path(value, name)
    s = str(value)
    try:
        if p.is_symlink() and not p.exists():
            raise ParameterError(f"{name} {s!r} is a dangling symlink (to {os.readlink(p)!r})")
        if p.exists():
            st = p.stat()
            if not stat.S_ISDIR(st.st_mode):
                raise ParameterError(f"{name} must be a directory; got {s!r}, an existing {_kind(st.st_mode)}")
            target = p
        else:
            target = None
            for anc in p.absolute().parents:
                if os.path.lexists(anc):
                    if anc.is_symlink() and not anc.exists():
                        raise ParameterError(f"{name} {s!r} is under {str(anc)!r}, a dangling symlink")
                    if not anc.is_dir():
                        raise ParameterError(f"{name} {s!r} is under {str(anc)!r}, which is a "
                                             f"{_kind(anc.stat().st_mode)}, not a directory")
                    target = anc
                    break
            if target is None:  # pragma: no cover - '/' always exists
                raise ParameterError(f"{name} {s!r}: no existing ancestor")
    except OSError as exc:
        raise ParameterError(f"{name} {s!r} cannot be inspected: {exc.strerror or exc}") from None
    real = os.path.realpath(target)
    pseudo = _under_pseudo(real)
    if pseudo is None and not p.exists():
        pseudo = _under_pseudo(os.path.realpath(p.absolute()))
    if pseudo is not None:
        raise ParameterError(f"{name} {s!r} is under {pseudo}, a kernel pseudo-filesystem, not storage")
    if not os.access(target, os.W_OK | os.X_OK):
        what = "is" if target == p else f"would be created in {str(target)!r}, which is"
        raise ParameterError(f"{name} {s!r} {what} not writable")
    return p


def check_targets(out: Path, names, name: str = "--out") -> None:
    """Refuse when an output of the run exists in ``out`` as the wrong kind of entry.

    Parameters
    ----------
    out : the output directory
    names : relative paths the run writes; a trailing ``/`` marks a directory

    Raises
    ------
    ParameterError
        A file output that exists as a directory (or a special file), a directory output that exists
        as a file, or an output under a path component that is not a directory.
    """
    for rel in names:
        is_dir = rel.endswith("/")
        parts = Path(rel.rstrip("/")).parts
        q = Path(out)
        for k, part in enumerate(parts):
            q = q / part
            last = k == len(parts) - 1
            try:
                st = os.lstat(q)
            except FileNotFoundError:
                break
            except OSError as exc:
                raise ParameterError(f"{name}: cannot inspect {str(q)!r}: {exc.strerror}") from None
            if stat.S_ISLNK(st.st_mode):
                if not last or is_dir:  # writes through it would land outside --out
                    raise ParameterError(f"{name}: {str(q)!r} is a symlink where the run writes into a directory; "
                                         "move it away or choose another --out")
                continue  # a file output replaces the link itself
            mode_dir = stat.S_ISDIR(st.st_mode)
            if (not last or is_dir) and not mode_dir:
                raise ParameterError(f"{name}: the run writes the directory {rel.rstrip('/') + '/'!r} but "
                                     f"{str(q)!r} is an existing {_kind(st.st_mode)}; move it away or choose "
                                     "another --out")
            if last and not is_dir and not stat.S_ISREG(st.st_mode):
                raise ParameterError(f"{name}: the run writes the file {rel!r} but {str(q)!r} is an existing "
                                     f"{_kind(st.st_mode)}; move it away or choose another --out")


def check_input_file(path, what: str = "parameter file", limit: int = MAX_PARAMS_BYTES, *,
                     follow_symlinks: bool = True) -> Path:
    """Check (stat only, nothing is opened) that ``path`` is a regular file of at most ``limit`` bytes.

    ``follow_symlinks=False``: a symlink itself is refused (``lstat``).

    Raises
    ------
    ParameterError
        ``cannot read <what> 'PATH': ...`` naming why (missing, a FIFO, a device, too large).
    """
    p = Path(path)
    try:
        st = os.stat(p) if follow_symlinks else os.lstat(p)
    except OSError as exc:
        raise ParameterError(f"cannot read {what} {str(p)!r}: {exc.strerror or exc}") from None
    _check_stat(p, st, what, limit)
    return p


def _check_stat(p: Path, st: os.stat_result, what: str, limit: int) -> None:
    if not stat.S_ISREG(st.st_mode):
        raise ParameterError(f"cannot read {what} {str(p)!r}: it is a {_kind(st.st_mode)}, not a regular file")
    if st.st_size > limit:
        raise ParameterError(f"cannot read {what} {str(p)!r}: it has {st.st_size} bytes ({human_bytes(st.st_size)}), "
                             f"more than the limit {limit} ({human_bytes(limit)})")


def read_input_file(path, what: str = "parameter file", limit: int = MAX_PARAMS_BYTES, *,
                    follow_symlinks: bool = True) -> bytes:
    """The bytes of a small input file, read without blocking and without reading past ``limit``.

    The file is checked with ``stat`` before it is opened (a device is never opened), opened with
    ``O_NONBLOCK`` (a FIFO without a writer does not hang), checked again with ``fstat`` (the entry
    cannot be swapped in between), and read up to ``limit + 1`` bytes.  ``follow_symlinks=False``: a
    symlink is refused (``lstat``, ``O_NOFOLLOW``).

    Raises
    ------
    ParameterError
        Missing, unreadable, not a regular file, or larger than ``limit``.
    """
    p = check_input_file(path, what, limit, follow_symlinks=follow_symlinks)
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0)
    if not follow_symlinks:
        flags |= getattr(os, "O_NOFOLLOW", 0)
    try:
        fd = os.open(p, flags)
    except OSError as exc:
        raise ParameterError(f"cannot read {what} {str(p)!r}: {exc.strerror or exc}") from None
    try:
        _check_stat(p, os.fstat(fd), what, limit)
        chunks, n = [], 0
        while n <= limit:
            b = os.read(fd, min(65536, limit + 1 - n))
            if not b:
                break
            chunks.append(b)
            n += len(b)
    except OSError as exc:
        raise ParameterError(f"cannot read {what} {str(p)!r}: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    if n > limit:
        raise ParameterError(f"cannot read {what} {str(p)!r}: it grew beyond the limit {limit} bytes while read")
    return b"".join(chunks)


def data_depth(obj, limit: int = MAX_DATA_DEPTH) -> int:
    """How deep lists and dicts nest in ``obj`` (a scalar: 0), counted without recursion; stops past ``limit``."""
    deepest, stack = 0, [(obj, 1)]
    while stack:
        x, d = stack.pop()
        if isinstance(x, (list, tuple, dict)):
            deepest = max(deepest, d)
            if d > limit:
                return d
            stack.extend((v, d + 1) for v in (x.values() if isinstance(x, dict) else x))
    return deepest


def _check_depth(doc, what: str):
    if data_depth(doc) > MAX_DATA_DEPTH:
        raise ParameterError(f"{what} nests arrays or tables more than {MAX_DATA_DEPTH} deep (the limit "
                             "MAX_DATA_DEPTH); a file of platoon-smo nests a few levels")
    return doc


def parse_json(data: bytes | str, what: str):
    """``data`` as JSON; ``what`` names the file for the message (e.g. ``"design file 'd.json'"``).

    Raises
    ------
    ParameterError
        Not UTF-8, not JSON, or nested more than :data:`~platoon_smo.common.limits.MAX_DATA_DEPTH` deep
        (``[[[...]]]`` 100 000 deep is refused, never a RecursionError).
    """
    try:
        text = data.decode("utf-8") if isinstance(data, bytes) else data
        doc = json.loads(text)
    except RecursionError:
        raise ParameterError(f"{what} nests arrays or objects more than {MAX_DATA_DEPTH} deep (the limit "
                             "MAX_DATA_DEPTH)") from None
    except UnicodeDecodeError as exc:
        raise ParameterError(f"{what} is not UTF-8 text: {exc}") from None
    except ValueError as exc:
        raise ParameterError(f"{what} is not JSON: {exc}") from None
    return _check_depth(doc, what)


def parse_toml(text: str, what: str) -> dict:
    """``text`` as TOML, like :func:`parse_json` (nesting bounded, never a RecursionError)."""
    import tomllib

    try:
        return _check_depth(tomllib.loads(text), what)
    except RecursionError:
        raise ParameterError(f"{what} nests arrays or tables more than {MAX_DATA_DEPTH} deep (the limit "
                             "MAX_DATA_DEPTH)") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{what} is not valid TOML: {exc}") from None
    except ValueError as exc:  # an integer of more digits than Python converts
        raise ParameterError(f"{what} is not valid TOML: {exc}") from None


def read_json_file(path, what: str, limit: int = MAX_PARAMS_BYTES):
    """:func:`read_input_file` then :func:`parse_json`: a regular file, read without blocking, bounded in size and depth."""
    p = Path(path)
    return parse_json(read_input_file(p, what, limit), f"{what} {str(p)!r}")


def read_toml_file(path, what: str, limit: int = MAX_PARAMS_BYTES) -> dict:
    """:func:`read_input_file` then :func:`parse_toml`."""
    p = Path(path)
    data = read_input_file(p, what, limit)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ParameterError(f"cannot read {what} {str(p)!r}: {exc}") from None
    return parse_toml(text, f"{what} {str(p)!r}")


def argtype(fn, name: str, **kw):
    """``fn(text, name, **kw)`` as an argparse ``type=``: a ParameterError becomes argparse's error.

    >>> t = argtype(number, "--dt", lo=0, lo_open=True)
    >>> t("0.1")
    0.1
    """
    def conv(text):
        try:
            return fn(text, name, **kw)
        except ParameterError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    conv.__name__ = getattr(fn, "__name__", "value")
    return conv
