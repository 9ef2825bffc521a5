"""Writing OpenSim motion files (``.mot`` / ``.sto``) and other text outputs atomically.

The layout is the one OpenSim's ``Storage`` reads (and its tools write)::

    joint_angles          <- name line
    version=1
    nRows=151
    nColumns=24           <- columns *including* time
    inDegrees=yes
    endheader
    time  pelvis_tilt  ...
    0.00000000  1.23456789 ...

Values are tab-separated; NaN is not valid in a motion file, so callers fill or drop
such rows first (:func:`write_motion` refuses them).  Files are written to a temporary
name in the destination folder, flushed, ``fsync``-ed and renamed into place, so a reader
never sees half a file (:func:`atomic_batch`: several files synced and renamed together).
:func:`json_document` writes strict, indented JSON (``json.dumps(json_ready(...))``'s
text) in one pass.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import threading
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from numba import njit

from gaitlab.errors import ParameterError

__all__ = ["atomic_write_text", "atomic_batch", "write_motion", "format_motion", "format_rows",
           "json_document"]


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` so that it appears complete or not at all.

    Inside :func:`atomic_batch` the file is written to its temporary name now and
    ``fsync``-ed and renamed into place when the batch ends.
    """
    path = Path(path)
    data = text.encode("utf-8")
    fd, tmp = _temporary(path)
    batch = getattr(_STATE, "batch", None)
    try:
        try:
            _write_all(fd, data)
            if batch is None:
                os.fsync(fd)
        except BaseException:
            os.close(fd)
            raise
        if batch is not None:
            batch.append((fd, tmp, path))  # synced, closed and renamed by the batch
            return
        os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)


_NAMES = itertools.count()
_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0) | getattr(
    os, "O_NOFOLLOW", 0) | getattr(os, "O_BINARY", 0)


def _temporary(path: Path) -> tuple[int, str]:
    """A new file beside ``path``, open for writing, and its name: hidden, unique (this
    process' id and a counter; a name taken is skipped), mode 0600 as ``mkstemp``'s.  The
    folder is made when it does not exist."""
    folder = str(path.parent)
    made = False
    while True:
        tmp = os.path.join(folder, f".{path.name}.{os.getpid()}.{next(_NAMES)}.tmp")
        try:
            return os.open(tmp, _FLAGS, 0o600), tmp
        except FileExistsError:
            continue
        except FileNotFoundError:
            if made:
                raise
            path.parent.mkdir(parents=True, exist_ok=True)
            made = True


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def _fsync_dir(folder: Path) -> None:
    try:
        dfd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


_STATE = threading.local()


@contextlib.contextmanager
def atomic_batch():
    """Write several files atomically together: inside, :func:`atomic_write_text` writes
    each to a temporary name; at the end each is ``fsync``-ed and renamed into place and
    each folder ``fsync``-ed once (one directory sync for all the files instead of one
    each).  On an error inside, the temporary files are removed and none is renamed.
    Nested batches join the outer one.
    """
    if getattr(_STATE, "batch", None) is not None:
        yield
        return
    batch: list[tuple[int, str, Path]] = []
    _STATE.batch = batch
    closed = 0
    try:
        try:
            yield
        finally:
            _STATE.batch = None
        for fd, _, _ in batch:
            try:
                os.fsync(fd)
            finally:
                closed += 1
                os.close(fd)
        for _, tmp, path in batch:
            os.replace(tmp, path)
    except BaseException:
        for fd, _, _ in batch[closed:]:
            with contextlib.suppress(OSError):
                os.close(fd)
        for _, tmp, _ in batch:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
        raise
    for folder in dict.fromkeys(path.parent for _, _, path in batch):
        _fsync_dir(folder)


def format_motion(
    time: np.ndarray,
    columns: Mapping[str, np.ndarray],
    *,
    name: str = "motion",
    in_degrees: bool = True,
    comments: Sequence[str] = (),
) -> str:
    """The text of a motion file with ``time`` (s) and ``columns`` (name -> ``(n,)``)."""
    t = np.asarray(time, dtype=float)
    n = t.shape[0]
    names = list(columns)
    data = np.empty((n, len(names) + 1))
    data[:, 0] = t
    try:  # the columns as one block (one conversion for all of them)
        block = np.array(list(columns.values()), dtype=float) if names else None
    except (ValueError, TypeError):
        block = None
    if block is not None and block.shape == (len(names), n):
        data[:, 1:] = block.T
    else:
        for k, c in enumerate(names):
            v = np.asarray(columns[c], dtype=float)
            if v.shape != (n,):
                raise ParameterError(f"column {c}", v.shape, f"{n} values, one per time")
            data[:, k + 1] = v
    if not np.isfinite(data).all():
        bad = [c for k, c in enumerate(["time", *names]) if not np.isfinite(data[:, k]).all()]
        raise ParameterError("columns", bad, "finite values (NaN cannot be stored in a .mot)")
    if n > 1 and np.any(np.diff(t) <= 0):
        raise ParameterError("time", "not increasing", "strictly increasing times")
    if " ".join(names).split() != names:  # (str.split splits where str.isspace is true)
        for c in names:
            if not c or any(map(str.isspace, c)):
                raise ParameterError("column name", c, "a name without spaces")
    head = [name, "version=1", f"nRows={n}", f"nColumns={len(names) + 1}",
            f"inDegrees={'yes' if in_degrees else 'no'}"]
    head += [line for line in comments if line.strip() and "=" not in line.split()[0]]
    head.append("endheader")
    return "\n".join(head) + "\n" + "\t".join(["time", *names]) + "\n" + format_rows(data)


def format_rows(data: np.ndarray) -> str:
    """``data`` ``(n, m)`` (finite) as text: each value ``"%.8f"``, tab-separated, one
    line per row, every line ending in a newline.

    The same characters as ``"%.8f" % value`` for each value, written by a compiled loop
    (formatting each of a long capture's millions of numbers in Python took most of its
    writing time): the value in units of 1e-8 rounded to an integer, then its digits.
    The product ``|x| * 1e8`` errs by at most half an ulp, so the rounding is exact
    unless its fraction lies within that of one half; those values (ties such as 1/512,
    or near-ties) take their digits from Python's formatting, which rounds the exact
    binary value half-even.  Values of 1e10 or more go to Python's formatting whole.
    """
    x = np.ascontiguousarray(data, dtype=float)
    if x.ndim != 2 or x.shape[1] == 0:
        raise ParameterError("data", x.shape, "an (n, m) table with m >= 1")
    if x.shape[0] == 0:
        return ""
    if not (np.abs(x) < 1e10).all():  # beyond int64 at 8 decimals
        row = "\t".join(["%.8f"] * x.shape[1]) + "\n"
        return "".join(row % tuple(r) for r in x.tolist())
    units = np.empty(x.size, dtype=np.int64)
    near = np.empty(x.size, dtype=np.bool_)
    _in_units(x.ravel(), units, near)
    for k in np.flatnonzero(near):
        units[k] = int(f"{abs(x.flat[k]):.8f}".replace(".", ""))
    buf = np.empty(x.size * 21, dtype=np.uint8)  # sign, 10 digits, '.', 8, separator
    used = _render_fixed8(x, units, buf, _PAIRS)
    return buf[:used].tobytes().decode("ascii")


@njit(cache=True)
def _in_units(flat, units, near):  # pragma: no cover - compiled
    """``round(|x| * 1e8)`` per value, and whether that rounding is too close to call."""
    for i in range(flat.size):
        scaled = abs(flat[i]) * 1e8
        fl = math.floor(scaled)
        fr = scaled - fl
        v = np.int64(fl)
        if fr > 0.5:
            v += 1
        units[i] = v
        near[i] = abs(fr - 0.5) <= scaled * 1e-15


#: "00", "01", ... "99" as ASCII, one row per pair of digits (the kernel below writes
#: the eight decimals two at a time).
_PAIRS = np.frombuffer("".join(f"{k:02d}" for k in range(100)).encode("ascii"),
                       dtype=np.uint8).reshape(100, 2).copy()


@njit(cache=True)
def _render_fixed8(x, units, buf, pairs):  # pragma: no cover - compiled
    """The text of the rows into ``buf``; returns the number of bytes written.

    Unsigned arithmetic (``units`` are non-negative: numba's signed floor division is
    several times slower) and the decimals as four pairs from ``pairs``.
    """
    n, m = x.shape
    pos = 0
    digits = np.empty(20, dtype=np.uint8)
    e8 = np.uint64(100000000)
    e4 = np.uint64(10000)
    e2 = np.uint64(100)
    ten = np.uint64(10)
    for i in range(n):
        for j in range(m):
            v = np.uint64(units[i * m + j])
            whole = v // e8
            frac = v - whole * e8
            if math.copysign(1.0, x[i, j]) < 0:  # '-' also for -0.0 and tiny negatives
                buf[pos] = 45
                pos += 1
            if whole < ten:
                buf[pos] = np.uint8(48 + whole)
                pos += 1
            else:
                nd = 0
                while whole != 0:
                    q = whole // ten
                    digits[nd] = np.uint8(48 + (whole - q * ten))
                    nd += 1
                    whole = q
                for t in range(nd - 1, -1, -1):
                    buf[pos] = digits[t]
                    pos += 1
            buf[pos] = 46  # '.'
            hi = frac // e4
            lo = frac - hi * e4
            a = hi // e2
            b = hi - a * e2
            c = lo // e2
            d = lo - c * e2
            buf[pos + 1] = pairs[a, 0]
            buf[pos + 2] = pairs[a, 1]
            buf[pos + 3] = pairs[b, 0]
            buf[pos + 4] = pairs[b, 1]
            buf[pos + 5] = pairs[c, 0]
            buf[pos + 6] = pairs[c, 1]
            buf[pos + 7] = pairs[d, 0]
            buf[pos + 8] = pairs[d, 1]
            pos += 9
            buf[pos] = 9 if j < m - 1 else 10  # tab, newline
            pos += 1
    return pos


def write_motion(
    path: str | Path,
    time: np.ndarray,
    columns: Mapping[str, np.ndarray],
    *,
    name: str | None = None,
    in_degrees: bool = True,
    comments: Sequence[str] = (),
) -> Path:
    """Write an OpenSim motion file atomically; returns its path.

    comments: free text lines for the header (OpenSim ignores them; lines of the form
    ``key=value`` are reserved for the header's own fields and are dropped).
    """
    path = Path(path)
    text = format_motion(time, columns, name=name or path.stem, in_degrees=in_degrees,
                         comments=comments)
    atomic_write_text(path, text)
    return path


_encode_str = json.encoder.encode_basestring_ascii  # json.dumps' own (C) string encoder


class _NotPlain(Exception):
    pass


def json_document(obj, indent: int = 1) -> str:
    """``json.dumps(json_ready(obj), indent=indent, allow_nan=False)``, the same text, in
    one pass (see :func:`gaitlab.json_ready.json_ready`: arrays to lists, numpy scalars
    to numbers, NaN and infinities to null, paths to text, keys to ``str``)."""
    parts: list[str] = []
    try:
        _ready_parts(obj, parts, 0, " " * indent)
    except _NotPlain:
        from gaitlab.json_ready import json_ready

        return json.dumps(json_ready(obj), indent=indent, allow_nan=False)
    return "".join(parts)


def _ready_parts(o, out: list[str], level: int, step: str) -> None:
    # The branches in json_ready's order (bool before int, numpy types with Python's).
    if isinstance(o, dict):
        if not o:
            out.append("{}")
            return
        inner = "\n" + step * (level + 1)
        first = True
        for k, v in o.items():
            out.append(("{" if first else ",") + inner)
            first = False
            out.append(_encode_str(str(k)))
            out.append(": ")
            # Plain floats (most leaves) written here: a call each costs more than this.
            if type(v) is float:
                out.append(float.__repr__(v) if math.isfinite(v) else "null")
            else:
                _ready_parts(v, out, level + 1, step)
        out.append("\n" + step * level + "}")
    elif isinstance(o, list | tuple):
        if not o:
            out.append("[]")
            return
        inner = "\n" + step * (level + 1)
        first = True
        for v in o:
            out.append(("[" if first else ",") + inner)
            first = False
            if type(v) is float:
                out.append(float.__repr__(v) if math.isfinite(v) else "null")
            else:
                _ready_parts(v, out, level + 1, step)
        out.append("\n" + step * level + "]")
    elif isinstance(o, np.ndarray):
        _ready_parts(o.tolist(), out, level, step)
    elif isinstance(o, bool | np.bool_):
        out.append("true" if o else "false")
    elif isinstance(o, int | np.integer):
        out.append(int.__repr__(int(o)))
    elif isinstance(o, float | np.floating):
        v = float(o)
        out.append(float.__repr__(v) if math.isfinite(v) else "null")
    elif isinstance(o, str):
        out.append(_encode_str(o))
    elif isinstance(o, Path):
        out.append(_encode_str(str(o)))
    elif o is None:
        out.append("null")
    else:
        raise _NotPlain
