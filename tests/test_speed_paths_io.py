"""The compiled readers and writer of number tables against what they stand for and
their own Python source (``kernel.py_func``): the decimal-table parsers (correctly
rounded values, as ``float()``'s; refusals left to the callers' thorough paths), the
``"%.8f"`` row writer, and the atomic writes (complete files, no temporary left)."""

from __future__ import annotations

import os
import re

import numpy as np
import pytest

import gaitlab.io._decimals as D
import gaitlab.io.opensim_writer as W

_ODD = ["0", "-0", "+1", "1.", ".5", "-.5", ".", "+", "-", "nan", "NaN", "nAn", "na", "n",
        "1e5", "123456789012345", "1234567890123456", "999999999999999", "9007199254740993",
        "0.0000000000000000000001", "0.00000000000000000000001", "000000000000000000012",
        "1.5.2", "1x", "x", "", " ", "\r", "12\r", " 7 ", "3 4"]


def _same(a, b):
    return (a is None and b is None) or (
        a is not None and b is not None and a.shape == b.shape
        and np.array_equal(a, b, equal_nan=True)
        and np.array_equal(np.signbit(a), np.signbit(b)))


def _body(rng, n_rows, n_cols, rate, sep):
    lines = []
    for _ in range(n_rows):
        k = n_cols if rng.random() > 0.15 else int(rng.integers(0, n_cols + 3))
        cells = [_ODD[i] if rng.random() < rate else f"{rng.normal(0, 300):.{rng.integers(0, 9)}f}"
                 for i in rng.integers(0, len(_ODD), k)]
        line = (sep if sep else str(rng.choice([" ", "  ", "\t", " \t"]))).join(cells)
        if rng.random() < 0.1:
            line += str(rng.choice(["\t", "\t\t", "\r", "\r\r", " \r", "\r ", " ", "\t \t"]))
        lines.append(line)
        if rng.random() < 0.05:
            lines.append(str(rng.choice(["", " ", "\r", "\t", " \t ", "\r\t"])))
    return "\n".join(lines) + ("\n" if rng.random() < 0.5 else "")


def _run(kernel, body, n_cols, *flags):
    raw = np.frombuffer(body.encode("ascii"), dtype=np.uint8)
    out = np.full((raw.size + 2, n_cols), 7.0)
    used = kernel(raw, n_cols, *flags, D._POW10, out)
    return None if used < 0 else out[:used]


@pytest.mark.parametrize("rate", [0.0, 0.05, 0.3])
def test_decimal_parsers_equal_their_source_and_loadtxt(rate):
    rng = np.random.default_rng(int(rate * 100))
    for _ in range(300):
        n_cols = int(rng.integers(1, 5))
        for tabs in (False, True):
            body = _body(rng, int(rng.integers(0, 5)), n_cols, rate, "\t" if tabs else "")
            got = _run(D._scan, body, n_cols, tabs)
            assert _same(got, _run(D._scan.py_func, body, n_cols, tabs)), body
            if got is not None:  # every cell read, each correctly rounded (as float())
                want = [float(c) for c in re.findall(r"[^ \r\t\n]+", body)]
                assert _same(got.ravel(), np.array(want, dtype=float)), body
        body = _body(rng, int(rng.integers(0, 5)), n_cols, rate, "\t")
        got = _run(D._scan_tabbed, body, n_cols)
        assert _same(got, _run(D._scan_tabbed.py_func, body, n_cols)), body


def test_decimal_parsers_refuse_what_they_cannot_read_exactly():
    for cell in ("1e5", "1234567890123456", "9007199254740993", "0.00000000000000000000001",
                 "1.5.2", "1x", "x", ".", "-", "na"):
        assert D.parse_decimal_table(f"1 {cell}\n", 2) is None, cell
        assert D.parse_tabbed_with_blanks(f"1\t{cell}\n", 2) is None, cell
    assert D.parse_decimal_table("1\t\t2\n", 2, tabs=True) is None  # an empty cell
    assert D.parse_decimal_table("1 2\t3\n", 2, tabs=True) is None  # two in one cell
    got = D.parse_tabbed_with_blanks("1\t \t-0\t\t\r\n\n \t\n2\tnan\t.5\n", 3)
    assert _same(got, np.array([[1.0, np.nan, -0.0], [2.0, np.nan, 0.5]]))


def test_row_writer_writes_what_percent_formatting_writes(monkeypatch):
    rng = np.random.default_rng(5)
    x = np.concatenate([rng.normal(0, 50, (200, 7)), rng.normal(0, 1e6, (200, 7)),
                        rng.normal(0, 1e-6, (200, 7)),
                        np.array([[0.0, -0.0, 1 / 512, -1 / 512, 0.5e-8, 1.5e-8,
                                   9999999999.99999]] * 20)])
    want = "".join("\t".join(f"{v:.8f}" for v in row) + "\n" for row in x.tolist())
    assert W.format_rows(x) == want
    monkeypatch.setattr(W, "_render_fixed8", W._render_fixed8.py_func)
    monkeypatch.setattr(W, "_in_units", W._in_units.py_func)
    assert W.format_rows(x[::7]) == "".join(want.splitlines(keepends=True)[::7])


def test_atomic_writes_leave_complete_files_only(tmp_path):
    W.atomic_write_text(tmp_path / "new" / "a.txt", "one\n")  # the folder is made
    assert (tmp_path / "new" / "a.txt").read_text() == "one\n"
    with W.atomic_batch():
        W.atomic_write_text(tmp_path / "b.txt", "two")
        W.atomic_write_text(tmp_path / "new" / "a.txt", "three")
        assert not (tmp_path / "b.txt").exists()  # renamed when the batch ends
    assert (tmp_path / "b.txt").read_text() == "two"
    assert (tmp_path / "new" / "a.txt").read_text() == "three"
    assert oct((tmp_path / "b.txt").stat().st_mode & 0o777) == oct(0o600)
    with pytest.raises(RuntimeError), W.atomic_batch():
        W.atomic_write_text(tmp_path / "c.txt", "four")
        raise RuntimeError
    assert not (tmp_path / "c.txt").exists()
    with pytest.raises(UnicodeEncodeError):
        W.atomic_write_text(tmp_path / "d.txt", "\ud800")
    assert sorted(os.listdir(tmp_path)) == ["b.txt", "new"]
    assert os.listdir(tmp_path / "new") == ["a.txt"]


def test_clean_labels_unique_and_repeated():
    from gaitlab.io.labels import clean_labels

    assert clean_labels(["S:A", " B ", ""]) == (("A", "B", "POINT3"), [])
    labels, warns = clean_labels(["S:A", " B ", "", "A", "POINT3", "A"])
    assert labels == ("A", "B", "POINT3", "A#2", "POINT3#2", "A#3")
    assert len(warns) == 2 and "'A' appears 3 times" in warns[0]
    assert clean_labels([]) == ((), [])


def test_marker_block_equals_numpy():
    """The TRC reader's markers from its table (compiled) against the numpy steps it
    replaces, and against its own source: scaled, a sample with a gap blanked whole."""
    rng = np.random.default_rng(11)
    for trial in range(30):
        n, m = int(rng.integers(0, 40)), int(rng.integers(1, 12))
        data = rng.normal(size=(n, 2 + 3 * m)) * 1000
        data[rng.random(data.shape) < 0.1] = np.nan
        if trial % 3 == 0:
            data[rng.random(data.shape) < 0.05] = np.inf
        data[rng.random(data.shape) < 0.05] = -0.0
        scale = (1e-3, 1e-2, 1.0)[trial % 3]
        want = data[:, 2:].reshape(n, m, 3) * scale
        want[~np.all(np.isfinite(want), axis=2)] = np.nan
        for f in (D.marker_block, D.marker_block.py_func):
            assert _same(f(data, 2, m, scale), want)


def _time_steps_numpy(time):
    if not np.all(np.isfinite(time)):
        return 1, 0, None
    steps = np.diff(time)
    if np.any(steps <= 0):
        return 2, int(np.flatnonzero(steps <= 0)[0]), None
    dt = (time[-1] - time[0]) / (time.size - 1)
    return (3 if np.max(np.abs(steps - dt)) > 0.5 * dt else 0), 0, dt


def test_time_column_checks_equal_numpy():
    """The GRF reader's time-column checks (compiled) against the numpy steps they
    replace and against their own source: rounded, jittered, stalling, reversed,
    uneven and non-finite columns."""
    import gaitlab.io.mot_reader as M

    rng = np.random.default_rng(12)
    seen = set()
    for trial in range(60):
        n = int(rng.integers(2, 400))
        t = np.round(rng.uniform(-1, 1) + np.arange(n) / rng.choice([100.0, 600.0, 1000.0]),
                     int(rng.integers(3, 8)))
        kind = trial % 5
        if kind == 1:
            t[int(rng.integers(0, n))] = rng.choice([np.nan, np.inf])
        elif kind == 2 and n > 2:
            t[int(rng.integers(1, n))] = t[0] - 1.0
        elif kind == 3 and n > 3:
            t[n // 2:] += 5 * (t[1] - t[0])
        want = _time_steps_numpy(t)
        for f in (M._time_steps, M._time_steps.py_func):
            got = f(t)
            assert got[:2] == want[:2]
            if want[2] is not None:
                assert got[2] == want[2]
        seen.add(want[0])
    assert seen == {0, 1, 2, 3}


def test_grf_columns_equal_numpy():
    """The GRF reader's gather of a force set's columns (compiled) against numpy's
    ``data[:, idx] * scale`` and ``.copy()``, and against its own source."""
    import gaitlab.io.mot_reader as M

    rng = np.random.default_rng(13)
    data = rng.normal(size=(50, 19)) * 100
    data[rng.random(data.shape) < 0.1] = np.nan
    data[rng.random(data.shape) < 0.05] = -0.0
    for idx in ([1, 2, 3], [13, 14, 15], [18, 0, 7]):
        ii = np.asarray(idx, dtype=np.int64)
        want = data[:, idx].copy()
        for f in (M._columns, M._columns.py_func):
            got = f(data, ii)
            assert _same(got, want) and got.strides == want.strides
        for scale in (1.0, 1e-3, 1e-2):
            want = data[:, idx] * scale
            for f in (M._scaled_columns, M._scaled_columns.py_func):
                got = f(data, ii, scale)  # the same values, and the same layout
                assert _same(got, want) and got.strides == want.strides
