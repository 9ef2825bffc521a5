"""Compiled reductions of the lab-axes detection (:mod:`gaitlab.capture.lab_frame`).

Each kernel gives exactly the values of the numpy reduction it replaces -- the same
operations in the same order: numpy sums along a non-innermost axis one element after
the other, from 0.0 (no pairwise summation there; 0.0 + -0.0 is 0.0), and medians and
percentiles are picked from numpy's own sort (NaN last; numba's sort is several times
slower on short rows) -- without numpy's per-call overhead (a nan-reduction costs
50-150 us on a 73-frame capture, most of it argument handling and warning filters).
Compiled by numba, cached on disk; ``kernel.py_func`` is the same code uncompiled
(tests/test_speed_paths_lab.py compares both with numpy).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["median_lanes", "percentile_columns", "group_mean", "marker_std_max", "median_middle",
           "nan_to_num", "column_nanmean", "finite_fraction", "median_group_offset",
           "relative_path", "feet_heights", "stance_speed", "marker_velocity", "body_path",
           "relative_velocity_along"]

_BIG = float(np.finfo(float).max)


@njit(cache=True, error_model="numpy", inline="always")
def _middle(lo, hi, c):  # pragma: no cover - compiled
    """The median of ``c`` sorted finite values from their two middle ones (``lo`` at
    ``(c - 1) // 2``, ``hi`` at ``c // 2``), as numpy's median gives it (``+ 0.0``: no
    negative zero)."""
    if c % 2 == 1:
        return lo + 0.0
    return (lo + hi) / 2 + 0.0


@njit(cache=True, error_model="numpy", inline="always")
def _num(v):  # pragma: no cover - compiled
    """``np.nan_to_num`` of one float: NaN 0.0, +-inf the largest finite float of that
    sign."""
    if np.isnan(v):
        return 0.0
    if v == np.inf:
        return _BIG
    if v == -np.inf:
        return -_BIG
    return v


@njit(cache=True, error_model="numpy")
def median_lanes(s):  # pragma: no cover - compiled
    """``np.nanmedian(a, axis=1)`` of a 2-D array from its rows sorted (``np.sort(a,
    axis=1)``, NaN last): per row the middle finite value, or the mean of the middle
    two (``+ 0.0``, as numpy's mean turns -0.0 into 0.0); NaN for a row without one."""
    rows, n = s.shape
    out = np.empty(rows)
    for r in range(rows):
        c = n
        while c > 0 and np.isnan(s[r, c - 1]):
            c -= 1
        if c == 0:
            out[r] = np.nan
            continue
        out[r] = _middle(s[r, (c - 1) // 2], s[r, c // 2], c)
    return out


@njit(cache=True, error_model="numpy")
def percentile_columns(srt, q):  # pragma: no cover - compiled
    """``np.nanpercentile(a, q, axis=0)`` of an ``(n, k)`` array (n >= 2) from its
    columns sorted (``np.sort(a, axis=0)``, NaN last): numpy's "linear" rule on each
    column's finite values (see ``lab_frame._nanpercentile``); returns the values and
    each column's count of finite values (columns with fewer than two are left to numpy
    by the caller)."""
    n, k = srt.shape
    out = np.empty(k)
    counts = np.empty(k, dtype=np.int64)
    frac = q / 100
    for j in range(k):
        c = n
        while c > 0 and np.isnan(srt[c - 1, j]):
            c -= 1
        counts[j] = c
        if c < 2:
            out[j] = np.nan
            continue
        virtual = (c - 1) * frac
        lo_i = int(np.floor(virtual))
        if lo_i < 0:
            lo_i = 0
        if lo_i > n - 2:
            lo_i = n - 2
        lo = srt[lo_i, j]
        hi = srt[lo_i + 1, j]
        t = virtual - lo_i
        diff = hi - lo
        if t >= 0.5:
            out[j] = hi - diff * (1 - t)
        else:
            out[j] = lo + diff * t
    return out, counts


@njit(cache=True, error_model="numpy")
def group_mean(pos, idx):  # pragma: no cover - compiled
    """``np.nanmean(pos[:, idx, :], axis=1)`` of ``pos`` ``(n, m, 3)``: per frame the
    sum (NaN counted as 0, from the first marker on) over the group's finite values
    divided by their count; NaN where none is finite."""
    n = pos.shape[0]
    k = idx.size
    out = np.empty((n, 3))
    for t in range(n):
        for i in range(3):
            s = 0.0
            c = 0
            for j in range(k):
                v = pos[t, idx[j], i]
                if np.isnan(v):
                    v = 0.0
                else:
                    c += 1
                s += v
            out[t, i] = s / c if c > 0 else np.nan
    return out


@njit(cache=True, error_model="numpy")
def marker_std_max(pos):  # pragma: no cover - compiled
    """``np.nanmax(np.nan_to_num(np.nanstd(pos, axis=0), nan=0.0), axis=1)`` of ``pos``
    ``(n, m, 3)``: numpy's two-pass variance (mean of the finite values, then the sum of
    squared deviations divided by their count), summed frame after frame."""
    n, m = pos.shape[0], pos.shape[1]
    out = np.zeros(m)
    for j in range(m):
        best = 0.0
        for i in range(3):
            s = 0.0
            c = 0
            for t in range(n):
                v = pos[t, j, i]
                if np.isnan(v):
                    v = 0.0
                else:
                    c += 1
                s += v
            if c == 0:
                sd = 0.0  # NaN, then nan_to_num
            else:
                avg = s / c
                acc = 0.0
                for t in range(n):
                    v = pos[t, j, i]
                    d = 0.0 if np.isnan(v) else v - avg
                    sq = d * d
                    acc += sq
                sd = np.sqrt(acc / c)
                if np.isinf(sd):
                    sd = _BIG  # nan_to_num
            if i == 0 or sd > best:
                best = sd
        out[j] = best
    return out


@njit(cache=True, error_model="numpy")
def mark_gaps(pos):  # pragma: no cover - compiled
    """In place: a sample ``pos[t, j]`` that is exactly (0, 0, 0) or not finite becomes
    NaN (``pos[np.all(pos == 0.0, axis=2)] = nan; pos[~np.all(np.isfinite(pos),
    axis=2)] = nan``)."""
    n, m = pos.shape[0], pos.shape[1]
    for t in range(n):
        for j in range(m):
            a, b, c = pos[t, j, 0], pos[t, j, 1], pos[t, j, 2]
            if (a == 0.0 and b == 0.0 and c == 0.0) or not (
                    np.isfinite(a) and np.isfinite(b) and np.isfinite(c)):
                pos[t, j, 0] = np.nan
                pos[t, j, 1] = np.nan
                pos[t, j, 2] = np.nan


@njit(cache=True, error_model="numpy")
def swing(pos, window):  # pragma: no cover - compiled
    """``np.nan_to_num(np.sqrt(np.nanmean((pos - _moving_mean(pos, window))**2,
    axis=0)))`` of ``pos`` ``(n, m, 3)``: the centred moving mean from the running sums
    of the finite samples (numpy's cumsum, a zero prepended), each sample's residual
    squared, their mean over the frames (summed frame after frame), its root."""
    n, m = pos.shape[0], pos.shape[1]
    out = np.empty((m, 3))
    cs = np.zeros(n + 1)
    cn = np.zeros(n + 1, dtype=np.int64)
    half = window // 2
    for j in range(m):
        for i in range(3):
            for t in range(n):
                v = pos[t, j, i]
                fin = np.isfinite(v)
                x = v if fin else 0.0
                cs[t + 1] = x if t == 0 else cs[t] + x
                cn[t + 1] = cn[t] + (1 if fin else 0)
            s = 0.0
            c = 0
            for t in range(n):
                v = pos[t, j, i]
                lo = t - half
                if lo < 0:
                    lo = 0
                hi = t + half + 1
                if hi > n:
                    hi = n
                if np.isfinite(v):
                    mean = (cs[hi] - cs[lo]) / (cn[hi] - cn[lo])
                    r = v - mean
                else:
                    r = np.nan
                sq = r * r
                if np.isnan(sq):
                    sq = 0.0
                else:
                    c += 1
                s += sq
            if c == 0:
                out[j, i] = 0.0
            else:
                w = np.sqrt(s / c)
                if np.isinf(w):
                    w = _BIG
                out[j, i] = w
    return out


@njit(cache=True, error_model="numpy")
def spread(pos, use):  # pragma: no cover - compiled
    """``np.nanmax(used, axis=1) - np.nanmin(used, axis=1)`` for ``used = pos[:, use,
    :]``: per frame and axis the extent of the finite samples (NaN when none)."""
    n, m = pos.shape[0], pos.shape[1]
    out = np.empty((n, 3))
    for t in range(n):
        for i in range(3):
            hi = np.nan
            lo = np.nan
            for j in range(m):
                if not use[j]:
                    continue
                v = pos[t, j, i]
                if np.isnan(v):
                    continue
                if np.isnan(hi) or v > hi:
                    hi = v
                if np.isnan(lo) or v < lo:
                    lo = v
            out[t, i] = hi - lo
    return out


@njit(cache=True, error_model="numpy")
def loaded_sum(f, threshold):  # pragma: no cover - compiled
    """``f[loaded].sum(axis=0)`` of the samples ``f`` ``(n, 3)`` whose norm exceeds
    ``threshold`` and that are finite (the norm as numpy's: the squares added in
    order), and whether any is; the sum frame after frame."""
    out = np.zeros(3)
    seen = False
    for t in range(f.shape[0]):
        a, b, c = f[t, 0], f[t, 1], f[t, 2]
        if not (np.sqrt(a * a + b * b + c * c) > threshold):
            continue
        if not (np.isfinite(a) and np.isfinite(b) and np.isfinite(c)):
            continue
        out[0] += a
        out[1] += b
        out[2] += c
        seen = True
    return out, seen



@njit(cache=True, error_model="numpy")
def median_middle(s):  # pragma: no cover - compiled
    """``np.nanmedian(a, axis=1)`` of a 3-D array ``(p, n, q)`` from it sorted along
    that axis (``np.sort(a, axis=1)``, NaN last): :func:`median_lanes` on each lane
    ``s[i, :, j]`` -- the middle finite value, or the mean of the middle two (``+
    0.0``); NaN for a lane without one.  ``(p, q)`` out."""
    p, n, q = s.shape
    out = np.empty((p, q))
    for i in range(p):
        for j in range(q):
            c = n
            while c > 0 and np.isnan(s[i, c - 1, j]):
                c -= 1
            if c == 0:
                out[i, j] = np.nan
                continue
            out[i, j] = _middle(s[i, (c - 1) // 2, j], s[i, c // 2, j], c)
    return out


@njit(cache=True, error_model="numpy")
def nan_to_num(a):  # pragma: no cover - compiled
    """``np.nan_to_num(a)`` of a 1-D float array: NaN 0.0, +-inf the largest finite
    float of that sign, a new array."""
    out = np.empty(a.size)
    for i in range(a.size):
        out[i] = _num(a[i])
    return out


@njit(cache=True, error_model="numpy")
def column_nanmean(a):  # pragma: no cover - compiled
    """``np.nanmean(a, axis=0)`` of a 2-D array: per column the sum (NaN counted as 0,
    from 0.0, row after row) of its non-NaN values divided by their count; NaN for a
    column without one."""
    n, k = a.shape
    out = np.empty(k)
    for j in range(k):
        s = 0.0
        c = 0
        for t in range(n):
            v = a[t, j]
            if np.isnan(v):
                v = 0.0
            else:
                c += 1
            s += v
        out[j] = s / c if c > 0 else np.nan
    return out


@njit(cache=True, error_model="numpy")
def finite_fraction(a):  # pragma: no cover - compiled
    """``np.mean(np.isfinite(a), axis=0)`` of a 2-D array: each column's count of finite
    values divided by the number of rows."""
    n, k = a.shape
    out = np.empty(k)
    for j in range(k):
        c = 0
        for t in range(n):
            if np.isfinite(a[t, j]):
                c += 1
        out[j] = c / n
    return out


@njit(cache=True, error_model="numpy")
def median_group_offset(pos, ia, ib):  # pragma: no cover - compiled
    """``np.nanmedian(group_mean(pos, ia) - group_mean(pos, ib), axis=0)``: per frame
    the two groups' means (:func:`group_mean`'s sums), their difference, and per axis
    the median of the non-NaN differences over the frames (:func:`median_lanes`' rule
    on them sorted); NaN for an axis without one."""
    a = group_mean(pos, ia)
    b = group_mean(pos, ib)
    n = a.shape[0]
    out = np.empty(3)
    buf = np.empty(n)
    for i in range(3):
        c = 0
        for t in range(n):
            v = a[t, i] - b[t, i]
            if not np.isnan(v):
                buf[c] = v
                c += 1
        if c == 0:
            out[i] = np.nan
            continue
        s = np.sort(buf[:c])
        out[i] = _middle(s[(c - 1) // 2], s[c // 2], c)
    return out


@njit(cache=True, error_model="numpy")
def relative_path(pos, idx, body, k, h0, h1):  # pragma: no cover - compiled
    """``_Motion.relative_path``'s number: the markers ``idx`` of ``pos`` ``(n, m, 3)``
    relative to ``body`` ``(n, 3)``, every ``k``-th frame, on the horizontal axes ``h0``,
    ``h1``; per marker the steps' lengths (numpy's norm: the two squares added in
    order), their mean over the steps that are not NaN (:func:`column_nanmean`'s sums;
    NaN for a marker without a finite one) times the number of steps; and the median
    of the markers' paths that are not NaN (:func:`median_lanes`' rule), or 0.0 when
    none is finite.  -1.0 when fewer than two frames are sampled (the caller's 0.0)."""
    rows = (pos.shape[0] + k - 1) // k
    if rows < 2:
        return -1.0
    steps = rows - 1
    mk = idx.size
    path = np.empty(mk)
    any_finite = False
    for j in range(mk):
        s = 0.0
        c = 0
        seen = False
        for r in range(steps):
            t0 = r * k
            t1 = t0 + k
            a0 = (pos[t1, idx[j], h0] - body[t1, h0]) - (pos[t0, idx[j], h0] - body[t0, h0])
            a1 = (pos[t1, idx[j], h1] - body[t1, h1]) - (pos[t0, idx[j], h1] - body[t0, h1])
            v = np.sqrt(a0 * a0 + a1 * a1)
            if np.isfinite(v):
                seen = True
            if np.isnan(v):
                v = 0.0
            else:
                c += 1
            s += v
        if seen:
            p = (s / c) * steps
        else:
            p = np.nan
        path[j] = p
        if np.isfinite(p):
            any_finite = True
    if not any_finite:
        return 0.0
    buf = np.empty(mk)
    c = 0
    for j in range(mk):
        if not np.isnan(path[j]):
            buf[c] = path[j]
            c += 1
    srt = np.sort(buf[:c])
    lo = srt[(c - 1) // 2]
    hi = srt[c // 2]
    if c % 2 == 1:
        return lo + 0.0
    return (lo + hi) / 2 + 0.0


@njit(cache=True, error_model="numpy")
def feet_heights(pos, feet, up):  # pragma: no cover - compiled
    """``pos[:-1, feet, :] @ up`` of ``pos`` ``(n, m, 3)`` and a unit axis vector ``up``
    (one +-1, two zeros): per frame but the last and foot marker the three products
    added in order; each product is exact (a coordinate times 0 or +-1), so this is the
    product's value (its zero's sign aside, which no comparison sees)."""
    n = pos.shape[0] - 1
    out = np.empty((max(n, 0), feet.size))
    for t in range(n):
        for j in range(feet.size):
            p = pos[t, feet[j]]
            out[t, j] = p[0] * up[0] + p[1] * up[1] + p[2] * up[2]
    return out


@njit(cache=True, error_model="numpy")
def stance_speed(pos, feet, dt, up, forward, h, lo, hi):  # pragma: no cover - compiled
    """:func:`lab_frame._belt_speed`'s median: the feet's lab velocity ``np.diff(pos[:,
    feet, :], axis=0) / dt``; the samples in stance (height ``h`` at most ``lo + 0.25
    (hi - lo)`` of their marker's, vertical speed ``|vel @ up|`` below 0.25 m/s) whose
    forward velocity ``vel @ forward`` is finite; their median (:func:`median_lanes`'
    rule) and count.  The products with the unit vectors as in :func:`feet_heights`."""
    n = pos.shape[0] - 1
    buf = np.empty(max(n, 0) * feet.size)
    c = 0
    for t in range(n):
        for j in range(feet.size):
            a = pos[t, feet[j]]
            b = pos[t + 1, feet[j]]
            v0 = (b[0] - a[0]) / dt
            v1 = (b[1] - a[1]) / dt
            v2 = (b[2] - a[2]) / dt
            vu = v0 * up[0] + v1 * up[1] + v2 * up[2]
            if not (h[t, j] <= lo[j] + 0.25 * (hi[j] - lo[j]) and np.abs(vu) < 0.25):
                continue
            vf = v0 * forward[0] + v1 * forward[1] + v2 * forward[2]
            if np.isfinite(vf):
                buf[c] = vf
                c += 1
    if c == 0:
        return np.nan, 0
    srt = np.sort(buf[:c])
    lo_v = srt[(c - 1) // 2]
    hi_v = srt[c // 2]
    if c % 2 == 1:
        return lo_v + 0.0, c
    return (lo_v + hi_v) / 2 + 0.0, c


@njit(cache=True, error_model="numpy")
def marker_velocity(pos, idx, dt):  # pragma: no cover - compiled
    """``np.diff(pos[:, idx, :], axis=0) / dt`` of ``pos`` ``(n, m, 3)``: ``(n - 1,
    len(idx), 3)``, each the difference of two samples divided by ``dt``."""
    n = pos.shape[0] - 1
    out = np.empty((max(n, 0), idx.size, 3))
    for t in range(n):
        for j in range(idx.size):
            for i in range(3):
                out[t, j, i] = (pos[t + 1, idx[j], i] - pos[t, idx[j], i]) / dt
    return out


@njit(cache=True, error_model="numpy")
def body_path(s, dt):  # pragma: no cover - compiled
    """The body's velocity and displacement from the markers' velocities ``(n, k, 3)``
    sorted along the markers (``np.sort(vel, axis=1)``, NaN last): per frame and axis
    the median (:func:`median_middle`), NaN made 0 and infinities the largest floats
    (:func:`nan_to_num`), ``(n, 3)``; and ``np.vstack([zeros, np.cumsum(velocity * dt,
    axis=0)])``, ``(n + 1, 3)``: the first sum its first term, each next one the one
    before plus the next term, as numpy's cumulative sum."""
    vel = median_middle(s)
    n = vel.shape[0]
    for t in range(n):
        for i in range(3):
            vel[t, i] = _num(vel[t, i])
    body = np.zeros((n + 1, 3))
    for t in range(n):
        for i in range(3):
            step = vel[t, i] * dt
            body[t + 1, i] = step if t == 0 else body[t, i] + step
    return vel, body


@njit(cache=True, error_model="numpy")
def relative_velocity_along(pos, idx, dt, body_vel, axis):  # pragma: no cover - compiled
    """``(np.diff(pos[:, idx, :], axis=0) / dt - body_vel[:, None, :])[..., axis]``: the
    velocity of markers ``idx`` relative to the body's along one axis, m/s, ``(n - 1,
    len(idx))``; each value the same difference, quotient and difference."""
    n = pos.shape[0] - 1
    out = np.empty((max(n, 0), idx.size))
    for t in range(n):
        for j in range(idx.size):
            out[t, j] = (pos[t + 1, idx[j], axis] - pos[t, idx[j], axis]) / dt \
                - body_vel[t, axis]
    return out
