"""A compiled parser for tables of plain decimal numbers (the data rows of .mot, .sto
and .trc files), giving exactly the values ``np.loadtxt`` gives, several times faster.

A cell is ``[+-]digits[.digits]`` with at most 15 significant digits and at most 22
decimals, or ``nan``: the decimal ``m / 10**k`` with ``m < 2**53`` and ``k <= 22`` is one
correctly rounded division of two exact doubles, which is the correctly rounded
conversion ``np.loadtxt`` performs.  Anything else (exponents, longer numbers, other
text, ragged rows) makes :func:`parse_decimal_table` return None, and the caller falls
back on ``np.loadtxt`` (and its error messages).  Compiled by numba, cached on disk.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["parse_decimal_table", "parse_tabbed_with_blanks", "marker_block"]

# 10**k, exact in binary for k <= 22.
_POW10 = np.array([10.0 ** k for k in range(23)])


def parse_decimal_table(body: str, n_cols: int, tabs: bool = False) -> np.ndarray | None:
    """The rows of ``body`` as ``(n, n_cols)`` floats, or None (see the module).

    tabs: cells are separated by single tabs (``np.loadtxt(delimiter="\\t")``: spaces
    around a cell are allowed, an empty cell is not); otherwise by runs of whitespace
    (``delimiter=None``).  Blank lines are skipped; every other line must hold
    ``n_cols`` cells.
    """
    try:
        raw = np.frombuffer(body.encode("ascii"), dtype=np.uint8)
    except UnicodeEncodeError:
        return None
    # the lines' count bounds the rows (np.count_nonzero: ~5x faster than str.count)
    out = np.empty((int(np.count_nonzero(raw == 10)) + 1, n_cols))
    used = _scan(raw, n_cols, tabs, _POW10, out)
    if used < 0:
        return None
    return out[:used]


@njit(cache=True)
def _scan(raw, n_cols, tabs, pow10, out):  # pragma: no cover - compiled
    """Fill ``out`` row by row; returns the rows filled, or -1 (not such a table).

    One pass over the bytes (a newline ends a row wherever it comes); a cell's digits
    accumulate in one loop per part, and more than 15 significant digits is its value
    reaching 10**15 (its leading zeros add nothing to it).
    """
    n = raw.size
    big = 10 ** 15  # 16 significant digits (and so anything from 2**53 on)
    row = 0
    col = 0
    j = 0
    while True:
        while j < n and (raw[j] == 32 or raw[j] == 13 or (not tabs and raw[j] == 9)):
            j += 1
        if j >= n or raw[j] == 10:  # the row's end
            if col != 0:
                if col != n_cols:
                    return -1
                row += 1
                col = 0
            if j >= n:
                break
            j += 1
            continue
        if col >= n_cols:
            return -1
        c = raw[j]
        if c == 110 or c == 78:  # nan
            if j + 3 > n or (raw[j + 1] != 97 and raw[j + 1] != 65) or (
                    raw[j + 2] != 110 and raw[j + 2] != 78):
                return -1
            j += 3
            v = np.nan
        else:
            negative = False
            if c == 45 or c == 43:
                negative = c == 45
                j += 1
            m = 0
            start = j
            while j < n:
                d = np.int64(raw[j]) - 48  # not uint8 arithmetic uncompiled
                if d < 0 or d > 9:
                    break
                m = m * 10 + d
                if m >= big:
                    return -1
                j += 1
            digits = j - start
            decimals = 0
            if j < n and raw[j] == 46:
                j += 1
                start = j
                while j < n:
                    d = np.int64(raw[j]) - 48
                    if d < 0 or d > 9:
                        break
                    m = m * 10 + d
                    if m >= big:
                        return -1
                    j += 1
                decimals = j - start
                digits += decimals
            if digits == 0 or decimals > 22:
                return -1
            v = m / pow10[decimals]
            if negative:
                v = -v
        # after a cell: a separator or the row's end, then (tabs) one tab before the
        # next cell
        if j < n and raw[j] != 32 and raw[j] != 13 and raw[j] != 9 and raw[j] != 10:
            return -1
        while j < n and (raw[j] == 32 or raw[j] == 13):
            j += 1
        if j < n and raw[j] == 9:
            j += 1
            if tabs:
                k = j
                while k < n and (raw[k] == 32 or raw[k] == 13):
                    k += 1
                if k >= n or raw[k] == 10 or raw[k] == 9:
                    return -1  # an empty cell
        elif tabs and j < n and raw[j] != 10:
            return -1  # two numbers in one cell
        out[row, col] = v
        col += 1
    return row


@njit(cache=True, inline="always")
def _decimal(raw, j, end, pow10):  # pragma: no cover - compiled
    """The number starting at ``raw[j]`` (a plain decimal or ``nan``, the cells
    :func:`_scan` reads, by the same rules) and the index after it (its first byte that
    is not part of it), or ``(nan, -1)`` when it is not one."""
    big = 10 ** 15
    c = raw[j]
    if c == 110 or c == 78:  # nan
        if j + 3 > end or (raw[j + 1] != 97 and raw[j + 1] != 65) or (
                raw[j + 2] != 110 and raw[j + 2] != 78):
            return np.nan, -1
        return np.nan, j + 3
    negative = False
    if c == 45 or c == 43:
        negative = c == 45
        j += 1
    m = 0
    start = j
    while j < end:
        d = np.int64(raw[j]) - 48  # not uint8 arithmetic when run uncompiled
        if d < 0 or d > 9:
            break
        m = m * 10 + d
        if m >= big:
            return np.nan, -1
        j += 1
    digits = j - start
    decimals = 0
    if j < end and raw[j] == 46:
        j += 1
        start = j
        while j < end:
            d = np.int64(raw[j]) - 48
            if d < 0 or d > 9:
                break
            m = m * 10 + d
            if m >= big:
                return np.nan, -1
            j += 1
        decimals = j - start
        digits += decimals
    if digits == 0 or decimals > 22:
        return np.nan, -1
    v = m / pow10[decimals]
    if negative:
        v = -v
    return v, j


def parse_tabbed_with_blanks(body: str, n_cols: int) -> np.ndarray | None:
    """The rows of a tab-separated ``body`` as ``(n, n_cols)`` floats, or None.

    The TRC layout: a cell holding nothing (or only spaces) is a missing sample, NaN;
    a row may end with more tabs than ``n_cols`` cells when the extra cells are blank;
    carriage returns may end a line; lines holding only spaces and tabs are skipped.
    Cells are plain decimals or ``nan`` as for :func:`parse_decimal_table`.  Anything
    else (fewer cells, other text, exponents) gives None, for the caller's thorough
    path and its error messages.
    """
    try:
        raw = np.frombuffer(body.encode("ascii"), dtype=np.uint8)
    except UnicodeEncodeError:
        return None
    out = np.empty((int(np.count_nonzero(raw == 10)) + 1, n_cols))
    used = _scan_tabbed(raw, n_cols, _POW10, out)
    if used < 0:
        return None
    return out[:used]


@njit(cache=True)
def _scan_tabbed(raw, n_cols, pow10, out):  # pragma: no cover - compiled
    """Fill ``out`` row by row (see :func:`parse_tabbed_with_blanks`); returns the rows
    filled, or -1.  A cell's number is read where its spaces end, and only spaces may
    follow it before the next tab or the line's end."""
    n = raw.size
    row = 0
    i = 0
    while i < n:
        end = i
        while end < n and raw[end] != 10:
            end += 1
        nxt = end + 1
        while end > i and raw[end - 1] == 13:  # the line's trailing carriage returns
            end -= 1
        blank = True
        for k in range(i, end):
            if raw[k] != 32 and raw[k] != 9:
                blank = False
                break
        if not blank:
            col = 0
            j = i
            while True:
                while j < end and raw[j] == 32:
                    j += 1
                if j >= end or raw[j] == 9:
                    v = np.nan  # a blank cell
                else:
                    if col >= n_cols:
                        return -1  # a filled cell beyond the row's columns
                    v, j = _decimal(raw, j, end, pow10)
                    if j < 0:
                        return -1
                    while j < end and raw[j] == 32:
                        j += 1
                    if j < end and raw[j] != 9:
                        return -1
                if col < n_cols:
                    out[row, col] = v
                col += 1
                if j >= end:
                    break
                j += 1  # the tab
            if col < n_cols:
                return -1
            row += 1
        i = nxt
    return row


@njit(cache=True, error_model="numpy")
def marker_block(data, first, n_markers, scale):  # pragma: no cover - compiled
    """``p = data[:, first:].reshape(n, n_markers, 3) * scale`` with every sample that
    has a non-finite coordinate made NaN as a whole (``p[~np.all(np.isfinite(p),
    axis=2)] = nan``): the same products, in one pass (numpy's reduction along an axis
    of three and the masked assignment took ~0.1 ms for 73 frames of 41 markers)."""
    n = data.shape[0]
    out = np.empty((n, n_markers, 3))
    for t in range(n):
        for j in range(n_markers):
            c = first + 3 * j
            a = data[t, c] * scale
            b = data[t, c + 1] * scale
            d = data[t, c + 2] * scale
            if np.isfinite(a) and np.isfinite(b) and np.isfinite(d):
                out[t, j, 0] = a
                out[t, j, 1] = b
                out[t, j, 2] = d
            else:
                out[t, j, 0] = np.nan
                out[t, j, 1] = np.nan
                out[t, j, 2] = np.nan
    return out
