"""Small signal helpers shared by the dynamics modules: runs of booleans, gap filling,
zero-phase low-pass filtering and resampling.  Frames first, vectorised over frames.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.signal import sosfilt_zi, sosfiltfilt

from gaitlab.kinematics.filtering import butterworth_sos

try:  # the compiled cascade scipy's sosfilt runs (its Python wrapper costs ~0.1 ms a call)
    from scipy.signal._sosfilt import _sosfilt
except ImportError:  # pragma: no cover - another scipy layout: the public function
    _sosfilt = None

__all__ = [
    "runs",
    "mask_from_runs",
    "remove_short_runs",
    "fill_short_gaps",
    "hysteresis",
    "fill_nan",
    "lowpass",
    "derivative",
    "lowpass_and_derivative",
    "resample",
    "nanpercentile",
    "nanmedian_columns",
    "finite_percentile",
    "finite_median",
    "median_of_finite",
    "finite_rows",
]


def runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and stop (exclusive) frame indices of the True runs of a 1-D boolean mask."""
    m = np.asarray(mask, dtype=bool)
    if m.size == 0:
        empty = np.zeros(0, dtype=int)
        return empty, empty
    d = np.diff(np.concatenate(([0], m.astype(np.int8), [0])))
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


def mask_from_runs(n: int, starts: np.ndarray, stops: np.ndarray) -> np.ndarray:
    """The boolean mask of length ``n`` that is True on ``[start, stop)`` runs."""
    d = np.zeros(n + 1, dtype=int)
    np.add.at(d, np.asarray(starts, dtype=int), 1)
    np.add.at(d, np.asarray(stops, dtype=int), -1)
    return np.cumsum(d[:-1]) > 0


def remove_short_runs(mask: np.ndarray, min_len: int) -> np.ndarray:
    """Drop the True runs shorter than ``min_len`` frames."""
    s, e = runs(mask)
    keep = (e - s) >= min_len
    return mask_from_runs(len(mask), s[keep], e[keep])


def fill_short_gaps(mask: np.ndarray, max_len: int) -> np.ndarray:
    """Fill the False runs of at most ``max_len`` frames lying between two True runs."""
    m = np.asarray(mask, dtype=bool)
    s, e = runs(~m)
    inner = (s > 0) & (e < len(m)) & ((e - s) <= max_len)
    return m | mask_from_runs(len(m), s[inner], e[inner])


def hysteresis(strict: np.ndarray, lenient: np.ndarray) -> np.ndarray:
    """Two-threshold (Schmitt trigger) rule: True from a ``strict`` frame on, for as long
    as ``lenient`` holds.

    Each run of ``lenient | strict`` that holds a strict frame becomes True from its first
    strict frame to its end; runs without a strict frame are dropped.
    """
    strict = np.asarray(strict, dtype=bool)
    lenient = np.asarray(lenient, dtype=bool) | strict
    s, e = runs(lenient)
    if s.size == 0:
        return lenient
    strict_idx = np.flatnonzero(strict)
    if strict_idx.size == 0:
        return np.zeros(len(lenient), dtype=bool)
    pos = np.searchsorted(strict_idx, s)  # the first strict frame at or after each start
    found = pos < strict_idx.size
    first = np.full(s.shape, len(lenient))
    first[found] = strict_idx[pos[found]]
    keep = first < e
    return mask_from_runs(len(lenient), first[keep], e[keep])


def fill_nan(x: np.ndarray, max_gap: int | None = None) -> np.ndarray:
    """Linearly interpolate NaN gaps along axis 0 (edges held), column by column.

    Gaps longer than ``max_gap`` frames stay NaN.  A column without any finite value
    stays NaN.
    """
    x = np.array(x, dtype=float, copy=True)
    if np.isfinite(x).all():  # nothing to fill (the usual case): the copy as it is
        return x
    flat = x.reshape(x.shape[0], -1)
    idx = np.arange(flat.shape[0])
    for j in range(flat.shape[1]):  # columns, not frames
        col = flat[:, j]
        bad = ~np.isfinite(col)
        if not bad.any() or bad.all():
            continue
        filled = np.interp(idx, idx[~bad], col[~bad])
        if max_gap is not None:
            s, e = runs(bad)
            long = (e - s) > max_gap
            keep_nan = mask_from_runs(len(col), s[long], e[long])
            filled[keep_nan] = np.nan
        flat[:, j] = filled
    return flat.reshape(x.shape)


def lowpass(x: np.ndarray, rate_hz: float, cutoff_hz: float, order: int = 4) -> np.ndarray:
    """Zero-phase Butterworth low-pass along axis 0 (``order`` is the single-pass order).

    NaN samples are interpolated for the filter and put back afterwards.  The signal is
    returned unchanged when the cutoff is at or above Nyquist or it is too short.
    """
    x = np.asarray(x, dtype=float)
    if cutoff_hz >= 0.5 * rate_hz or x.shape[0] < 3 * (order + 1) * 2:
        return x.copy()
    sos = butterworth_sos(order, cutoff_hz / (0.5 * rate_hz))
    bad = ~np.isfinite(x)
    if bad.any():
        xf = fill_nan(x)
        xf = np.where(~np.isfinite(xf), 0.0, xf)
    else:
        xf = x  # (every sample finite: nothing to fill or zero)
    edge = min(x.shape[0] - 1, 3 * 6 * order)
    if edge >= 1 and x.size:
        # compiled: _filtfilt_odd's steps on the columns side by side (the same values)
        shape = x.shape
        y = _filtfilt_columns(sos, _zi_for(sos),
                              np.ascontiguousarray(xf.reshape(shape[0], -1)), edge)
        y = y.reshape(shape)
    else:
        y = _filtfilt_odd(sos, xf, edge)
    y[bad] = np.nan
    return y


def _filtfilt_odd(sos: np.ndarray, x: np.ndarray, edge: int) -> np.ndarray:
    """``sosfiltfilt(sos, x, axis=0, padtype="odd", padlen=edge)``, the same values.

    The same steps as scipy's (odd extension, the steady-state initial conditions scaled
    by the first sample, forwards, then backwards from the last output), with the
    initial conditions cached and the signal's columns filtered as one C-ordered block.
    """
    if _sosfilt is None or edge < 1:
        return sosfiltfilt(sos, x, axis=0, padtype="odd", padlen=edge)
    shape = x.shape
    flat = x.reshape(shape[0], -1)
    zi = _zi_for(sos)
    ext = np.concatenate((2 * flat[0:1] - flat[edge:0:-1], flat,
                          2 * flat[-1:] - flat[-2:-(edge + 2):-1]), axis=0)
    work = np.array(ext.T, dtype=float, order="C")  # (columns, samples), filtered in place
    _sosfilt(sos, work, np.ascontiguousarray(zi[None] * work[:, 0, None, None]))
    back = np.array(work[:, ::-1], order="C")
    _sosfilt(sos, back, np.ascontiguousarray(zi[None] * back[:, 0, None, None]))
    return back[:, ::-1][:, edge:-edge].T.reshape(shape)


def lowpass_and_derivative(x: np.ndarray, rate_hz: float, cutoff_hz: float,
                           order: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """``y = lowpass(x, rate_hz, cutoff_hz, order)`` and ``derivative(y, rate_hz)`` of an
    ``(n, k)`` array (m -> m and m/s for positions), the same values.

    A finite signal long enough to filter is filtered and differentiated in one compiled
    pass (:func:`_filtfilt_gradient`: scipy's cascade, padding and initial conditions,
    numpy's central differences); anything else takes the two functions.
    """
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    if (x.ndim != 2 or cutoff_hz >= 0.5 * rate_hz or n < 3 * (order + 1) * 2
            or not np.isfinite(x).all()):
        y = lowpass(x, rate_hz, cutoff_hz, order)
        return y, derivative(y, rate_hz)
    sos = butterworth_sos(order, cutoff_hz / (0.5 * rate_hz))
    edge = min(n - 1, 3 * 6 * order)
    return _filtfilt_gradient(sos, _zi_for(sos), np.ascontiguousarray(x), edge,
                              1.0 / rate_hz)


@njit(cache=True, error_model="numpy")
def _sosfilt_columns(sos, x, zi):  # pragma: no cover - compiled
    """scipy's ``_sosfilt`` on every column of ``x`` ``(m, k)`` in place (``zi``
    ``(k, sections, 2)``, in place too): the cascade of sections in direct form II
    transposed, the same operations in the same order per column.  The columns are
    the inner loop: their recurrences are independent, so they overlap in the CPU."""
    ns = sos.shape[0]
    m, k = x.shape
    if ns == 2:
        # the usual 4th-order design: its coefficients and states in locals, not re-read
        # from memory at every step (the same operations)
        b00, b01, b02, a04, a05 = sos[0, 0], sos[0, 1], sos[0, 2], sos[0, 4], sos[0, 5]
        b10, b11, b12, a14, a15 = sos[1, 0], sos[1, 1], sos[1, 2], sos[1, 4], sos[1, 5]
        z00 = zi[:, 0, 0].copy()
        z01 = zi[:, 0, 1].copy()
        z10 = zi[:, 1, 0].copy()
        z11 = zi[:, 1, 1].copy()
        for i in range(m):
            for c in range(k):
                x_cur = x[i, c]
                x_new = b00 * x_cur + z00[c]
                z00[c] = b01 * x_cur - a04 * x_new + z01[c]
                z01[c] = b02 * x_cur - a05 * x_new
                x_cur = x_new
                x_new = b10 * x_cur + z10[c]
                z10[c] = b11 * x_cur - a14 * x_new + z11[c]
                z11[c] = b12 * x_cur - a15 * x_new
                x[i, c] = x_new
        zi[:, 0, 0] = z00
        zi[:, 0, 1] = z01
        zi[:, 1, 0] = z10
        zi[:, 1, 1] = z11
        return
    for i in range(m):
        for c in range(k):
            x_cur = x[i, c]
            for s in range(ns):
                x_new = sos[s, 0] * x_cur + zi[c, s, 0]
                zi[c, s, 0] = sos[s, 1] * x_cur - sos[s, 4] * x_new + zi[c, s, 1]
                zi[c, s, 1] = sos[s, 2] * x_cur - sos[s, 5] * x_new
                x_cur = x_new
            x[i, c] = x_cur


@njit(cache=True, error_model="numpy")
def _filtfilt_columns(sos, zi, x, edge):  # pragma: no cover - compiled
    """Per column of ``x`` ``(n, k)``: :func:`_filtfilt_odd` (odd extension by ``edge``
    samples, forwards and backwards from the steady state scaled by the end sample)."""
    n, k = x.shape
    m = n + 2 * edge
    ns = zi.shape[0]
    work = np.empty((m, k))
    for j in range(edge):
        for c in range(k):
            work[j, c] = 2 * x[0, c] - x[edge - j, c]
            work[edge + n + j, c] = 2 * x[n - 1, c] - x[n - 2 - j, c]
    work[edge:edge + n] = x
    z = np.empty((k, ns, 2))
    for _ in range(2):  # forwards, then backwards over the reversed output
        for c in range(k):
            v0 = work[0, c]
            for s in range(ns):
                z[c, s, 0] = zi[s, 0] * v0
                z[c, s, 1] = zi[s, 1] * v0
        _sosfilt_columns(sos, work, z)
        work = work[::-1].copy()
    return work[edge:edge + n].copy()


@njit(cache=True, error_model="numpy")
def _filtfilt_gradient(sos, zi, x, edge, dt):  # pragma: no cover - compiled
    """Per column of ``x`` ``(n, k)``: :func:`_filtfilt_columns`, then ``np.gradient``
    with spacing ``dt`` s.  Returns both ``(n, k)``."""
    y = _filtfilt_columns(sos, zi, x, edge)
    n, k = y.shape
    dy = np.zeros((n, k))
    if n >= 2:
        for c in range(k):
            dy[0, c] = (y[1, c] - y[0, c]) / dt
            dy[n - 1, c] = (y[n - 1, c] - y[n - 2, c]) / dt
        for i in range(1, n - 1):
            for c in range(k):
                dy[i, c] = (y[i + 1, c] - y[i - 1, c]) / (2.0 * dt)
    return y, dy


def _zi_for(sos: np.ndarray) -> np.ndarray:
    """``sosfilt_zi(sos)``, cached by the design's bytes (it solves a linear system per
    section, ~0.5 ms, and the dynamics ask for the same few designs)."""
    key = sos.tobytes()
    zi = _ZI.get(key)
    if zi is None:
        zi = sosfilt_zi(sos)
        if len(_ZI) < 64:
            _ZI[key] = zi
    return zi


_ZI: dict[bytes, np.ndarray] = {}


def derivative(x: np.ndarray, rate_hz: float) -> np.ndarray:
    """First time derivative along axis 0 by central differences (one-sided at the ends)."""
    x = np.asarray(x, dtype=float)
    if x.shape[0] < 2:
        return np.zeros_like(x)
    return np.gradient(x, 1.0 / rate_hz, axis=0)


def resample(
    values: np.ndarray,
    rate_hz: float,
    start_time_s: float,
    times: np.ndarray,
    cutoff_hz: float | None = None,
) -> np.ndarray:
    """Resample ``values`` ``(n, ...)`` sampled at ``rate_hz`` onto ``times`` (s).

    The signal is first low-pass filtered (zero phase) at ``cutoff_hz`` so that nothing
    above the new Nyquist frequency aliases into it, then linearly interpolated (which is
    accurate once the signal is band-limited well below the source rate).  Times outside
    the source span are NaN.
    """
    v = np.asarray(values, dtype=float)
    if cutoff_hz is not None:
        v = lowpass(v, rate_hz, cutoff_hz)
    src_t = start_time_s + np.arange(v.shape[0]) / rate_hz
    times = np.asarray(times, dtype=float)
    # Rounding of the two time bases must not push an end sample outside the span.
    tol = 1e-6 / rate_hz
    outside = (times < src_t[0] - tol) | (times > src_t[-1] + tol)
    tq = np.clip(times, src_t[0], src_t[-1])
    flat = v.reshape(v.shape[0], -1)
    if flat.shape[0] >= 2 and np.all(np.diff(src_t) > 0):
        # compiled: np.interp of every column at once (numpy's own rule, the same values)
        out = _interp_columns(np.ascontiguousarray(tq), src_t, np.ascontiguousarray(flat))
    else:
        out = np.empty((len(times), flat.shape[1]))
        for j in range(flat.shape[1]):  # columns, not frames
            out[:, j] = np.interp(tq, src_t, flat[:, j])
    out[outside] = np.nan
    return out.reshape((len(times),) + v.shape[1:])


@njit(cache=True, error_model="numpy")
def _interp_columns(x, xp, fp):  # pragma: no cover - compiled
    """``np.interp(x, xp, fp[:, c])`` for every column ``c`` of ``fp`` ``(m, k)``
    (``xp`` strictly increasing, ``m >= 2``): numpy's rule (``arr_interp``) -- the
    interval ``xp[j] <= x < xp[j + 1]``, ``fp[j]`` at a sample time and at the last one,
    the end values outside, else ``slope * (x - xp[j]) + fp[j]`` with ``slope = (fp[j +
    1] - fp[j]) / (xp[j + 1] - xp[j])`` (and numpy's fallbacks where that is NaN)."""
    n, m, k = x.shape[0], xp.shape[0], fp.shape[1]
    out = np.empty((n, k))
    for i in range(n):
        xv = x[i]
        if np.isnan(xv):
            for c in range(k):
                out[i, c] = xv
            continue
        if xv < xp[0]:
            for c in range(k):
                out[i, c] = fp[0, c]
            continue
        if xv >= xp[m - 1]:
            for c in range(k):
                out[i, c] = fp[m - 1, c]
            continue
        lo, hi = 0, m - 1  # xp[lo] <= xv < xp[hi]
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if xp[mid] <= xv:
                lo = mid
            else:
                hi = mid
        j = lo
        if xp[j] == xv:
            for c in range(k):
                out[i, c] = fp[j, c]
            continue
        for c in range(k):
            slope = (fp[j + 1, c] - fp[j, c]) / (xp[j + 1] - xp[j])
            r = slope * (xv - xp[j]) + fp[j, c]
            if np.isnan(r):
                r = slope * (xv - xp[j + 1]) + fp[j + 1, c]
                if np.isnan(r) and fp[j, c] == fp[j + 1, c]:
                    r = fp[j, c]
            out[i, c] = r
    return out


def nanpercentile(x: np.ndarray, q: float) -> float:
    """``np.nanpercentile(x, q)`` of a 1-D array, the same value (NaN when all NaN).

    ``np.nanpercentile`` removes the NaNs and takes ``np.percentile`` of the rest, through
    a generic reduction that costs ~0.1 ms a call; this does the same two steps.
    """
    x = np.asarray(x, dtype=float).ravel()
    nan = np.isnan(x)
    if nan.any():
        x = x[~nan]
    n = x.size
    if n == 0:
        return float("nan")
    # numpy's "linear" method: the virtual index (n - 1) q, its two neighbours'
    # values by partition, and numpy's own interpolation formula (_lerp).
    virtual = (n - 1) * (float(q) / 100)
    below = float(np.floor(virtual))
    if not 0.0 <= virtual < n - 1:
        return float(np.percentile(x, q))
    k = int(below)
    part = np.partition(x, (k, k + 1))
    a, b = float(part[k]), float(part[k + 1])
    t = virtual - below
    diff = b - a
    return b - diff * (1 - t) if t >= 0.5 else a + diff * t


def nanmedian_columns(x: np.ndarray) -> np.ndarray:
    """``np.nanmedian(x, axis=0)`` of an ``(n, k)`` array, the same values (NaN for a
    column without a finite value), one ``np.median`` per column."""
    x = np.asarray(x, dtype=float)
    out = np.full(x.shape[1], np.nan)
    nan = np.isnan(x)
    for j in range(x.shape[1]):  # columns, not frames
        col = x[:, j] if not nan[:, j].any() else x[~nan[:, j], j]
        if col.size:
            out[j] = np.median(col)
    return out


@njit(cache=True, error_model="numpy")
def _select(v, lo, hi, k):  # pragma: no cover - compiled
    """Reorder ``v[lo:hi]`` in place so that ``v[k]`` holds the value it would have
    sorted, no smaller value after it and no larger before it (quickselect, median of
    three pivots; the selected value is the same whatever the method)."""
    hi -= 1
    while hi > lo:
        mid = (lo + hi) // 2
        # median of three into v[mid]
        if v[mid] < v[lo]:
            v[mid], v[lo] = v[lo], v[mid]
        if v[hi] < v[lo]:
            v[hi], v[lo] = v[lo], v[hi]
        if v[hi] < v[mid]:
            v[hi], v[mid] = v[mid], v[hi]
        pivot = v[mid]
        i, j = lo, hi
        while i <= j:
            while v[i] < pivot:
                i += 1
            while v[j] > pivot:
                j -= 1
            if i <= j:
                v[i], v[j] = v[j], v[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            return


@njit(cache=True, error_model="numpy")
def finite_percentile(v, q):  # pragma: no cover - compiled
    """``np.nanpercentile(v, q)`` (``q`` in %) of a 1-D float array, the same value:
    numpy's "linear" virtual index ``(n - 1) q / 100`` over the ``n`` values that are
    not NaN and its interpolation formula (``_lerp``); NaN when every value is."""
    w = v[~np.isnan(v)]
    n = w.shape[0]
    if n == 0:
        return np.nan
    virtual = (n - 1) * (q / 100)
    below = np.floor(virtual)
    k = min(max(int(below), 0), n - 1)
    _select(w, 0, n, k)
    a = w[k]
    if k + 1 >= n:
        return a
    b = w[k + 1:].min()
    t = virtual - below
    diff = b - a
    return b - diff * (1 - t) if t >= 0.5 else a + diff * t


@njit(cache=True, error_model="numpy")
def finite_median(v):  # pragma: no cover - compiled
    """``np.nanmedian(v)`` of a 1-D float array, the same value (the mean of the two
    middle values for an even count, as ``np.median``); NaN when every value is NaN."""
    w = v[~np.isnan(v)]
    n = w.shape[0]
    if n == 0:
        return np.nan
    k = (n - 1) // 2
    _select(w, 0, n, k)
    if n % 2 == 1:
        return w[k]
    return (w[k] + w[k + 1:].min()) / 2.0


def median_of_finite(a: np.ndarray) -> float:
    """``float(np.median(a))`` of a non-empty 1-D array of finite values, the same value by
    numpy's own steps -- the partition at the middle, then ``mean`` of the middle one or
    two (signs of zero included) -- without its NaN check and bookkeeping (~30 us)."""
    k = a.shape[0]
    h = k // 2
    if k % 2:
        return float(np.partition(a, h)[h:h + 1].mean())
    return float(np.partition(a, (h - 1, h))[h - 1:h + 1].mean())


def finite_rows(x: np.ndarray) -> np.ndarray:
    """``np.isfinite(x).all(axis=1)`` of an ``(n, 3)`` array, the same mask, from its three
    columns (numpy's reduction along a row of three is the slower way)."""
    return np.isfinite(x[:, 0]) & np.isfinite(x[:, 1]) & np.isfinite(x[:, 2])
