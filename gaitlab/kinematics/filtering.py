"""Zero-lag low-pass filtering of trajectories (markers, centres, angles).

The filter is a Butterworth low-pass run forwards and backwards
(:func:`scipy.signal.sosfiltfilt`), so it has no phase lag and its effective order is
twice the designed one.  Default: designed order 2, i.e. a 4th-order zero-lag filter at
:data:`DEFAULT_CUTOFF_HZ` = 6 Hz, the usual choice for walking kinematics (Winter,
*Biomechanics and Motor Control of Human Movement*, 4th ed., 2009, §3.4: 6 Hz keeps
the gait signal and removes most of the marker noise; OpenSim's gait examples filter
coordinates at 6 Hz too).  The cutoff of each pass is corrected so that the *combined*
response falls to 1/sqrt(2) at the requested cutoff (Winter's correction factor 0.802
for two passes of a 2nd-order filter).

NaN gaps: every run of finite samples is filtered on its own (a gap is never bridged);
runs too short to pad are left as they are (and counted in :class:`FilterReport`).
Each run is extended at both ends by a reflection that keeps its curvature
(:func:`_edge_extension`), so that accelerations stay right up to the first and last
frames.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy import signal

from gaitlab.errors import ParameterError

__all__ = [
    "DEFAULT_CUTOFF_HZ", "DEFAULT_ORDER", "FilterReport", "lowpass", "finite_runs",
    "butterworth_sos",
]

#: Default cutoff of the low-pass filter, Hz.
DEFAULT_CUTOFF_HZ = 6.0
#: Designed order (the forward-backward pass doubles it).
DEFAULT_ORDER = 2


@dataclass(frozen=True)
class FilterReport:
    """What :func:`lowpass` did: cutoff (Hz), designed order, runs filtered / too short."""

    cutoff_hz: float
    order: int
    runs_filtered: int
    runs_too_short: int

    def describe(self) -> str:
        text = (f"zero-lag Butterworth low-pass, {2 * self.order}th order effective "
                f"(order {self.order} forwards and backwards), cutoff {self.cutoff_hz:g} Hz")
        if self.runs_too_short:
            text += f"; {self.runs_too_short} runs too short to filter were kept as measured"
        return text


def finite_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``(start, stop)`` of every run of True in a 1-D boolean array (stop exclusive)."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def _design(rate_hz: float, cutoff_hz: float, order: int) -> np.ndarray:
    if not np.isfinite(rate_hz) or rate_hz <= 0:
        raise ParameterError("rate_hz", rate_hz, "a positive sampling rate in Hz")
    if not np.isfinite(cutoff_hz) or cutoff_hz <= 0:
        raise ParameterError("cutoff_hz", cutoff_hz, "a positive cutoff frequency in Hz")
    # Two passes attenuate twice: widen the single-pass cutoff so the combined response
    # is -3 dB at cutoff_hz (Winter 2009: C = (2^(1/passes) - 1)^(1/(2 order)), 0.802 here).
    correction = (2.0 ** (1.0 / 2.0) - 1.0) ** (1.0 / (2 * order))
    wc = cutoff_hz / correction
    nyquist = rate_hz / 2.0
    if wc >= nyquist:
        raise ParameterError(
            "cutoff_hz", cutoff_hz,
            f"a cutoff below {nyquist * correction:.3g} Hz for data sampled at {rate_hz:g} Hz",
        )
    return butterworth_sos(int(order), float(wc / nyquist))


def butterworth_sos(order: int, wn: float) -> np.ndarray:
    """Low-pass Butterworth second-order sections of ``order`` at the normalised cutoff
    ``wn`` (fraction of Nyquist); a fresh copy of a cached design."""
    return _butter(int(order), float(wn)).copy()


@functools.lru_cache(maxsize=64)
def _butter(order: int, wn: float) -> np.ndarray:
    # Designing the sections costs ~3 ms and an analysis asks for the same few dozens
    # of times.
    return signal.butter(order, wn, btype="low", output="sos")


def _edge_extension(x: np.ndarray, pad: int, fit: int) -> np.ndarray:
    """``x`` (n, k) extended by ``pad`` samples at each end, keeping its acceleration.

    The usual odd extension (point reflection about the end sample,
    ``2 x_end - x_(end -/+ d)``) keeps the position and velocity at the ends but flips
    the curvature, which pulls the filtered second derivative towards zero over the
    first and last ~0.1 s -- a false acceleration of every segment, hence a false
    ground reaction, at both ends of a trial.  The reflection plus ``a d^2``, with ``a``
    the end's curvature from a quadratic fitted to its ``fit`` samples, keeps it.
    """
    n = x.shape[0]
    d = np.arange(1, pad + 1, dtype=float)[:, None]
    # second-order polynomial fit per column: the x^2 coefficient is half the curvature
    acc_start = 2.0 * _quadratic_coefficient(x[:fit])
    acc_end = 2.0 * _quadratic_coefficient(x[n - fit:])
    post = 2.0 * x[-1] - x[n - 1 - d[:, 0].astype(int)] + acc_end * d**2
    pre = (2.0 * x[0] - x[d[:, 0].astype(int)] + acc_start * d**2)[::-1]
    return np.concatenate([pre, x, post])


@functools.lru_cache(maxsize=64)
def _vander2(fit: int) -> tuple[np.ndarray, np.ndarray, float]:
    # np.polyfit's design matrix for x = 0, 1, ... fit - 1, degree 2: the Vandermonde
    # matrix with its columns scaled to unit norm, the scales and its rcond
    s = np.arange(fit, dtype=float) + 0.0
    lhs = np.vander(s, 3)
    scale = np.sqrt((lhs * lhs).sum(axis=0))
    lhs /= scale
    lhs.flags.writeable = False
    return lhs, scale, len(s) * np.finfo(float).eps


def _quadratic_coefficient(y: np.ndarray) -> np.ndarray:
    """``np.polyfit(np.arange(len(y)), y, 2)[0]`` per column of ``y`` (fit, k): the same
    least-squares solve with the same inputs, the design matrix built once per length
    (polyfit rebuilds and checks it on every call)."""
    lhs, scale, rcond = _vander2(y.shape[0])
    c = np.linalg.lstsq(lhs, np.asarray(y) + 0.0, rcond)[0]
    return c[0] / scale[0]


@functools.lru_cache(maxsize=64)
def _sos_zi(sos_bytes: bytes, n_sections: int) -> np.ndarray:
    # sosfilt_zi solves a small linear system per section (~0.1 ms); the sections are
    # the same few designs throughout an analysis
    zi = signal.sosfilt_zi(np.frombuffer(sos_bytes).reshape(n_sections, 6))
    zi.flags.writeable = False
    return zi


def _sosfiltfilt(sos: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``signal.sosfiltfilt(sos, x, axis=0, padtype=None)`` of ``x (n, k)``: scipy's own
    steps (initial conditions scaled by the first sample, forwards; scaled by the last
    output, backwards) with the initial conditions cached."""
    sos = np.ascontiguousarray(sos, dtype=float)
    if x.ndim == 2 and x.dtype == np.float64 and x.shape[0] and x.shape[1]:
        # compiled: the same two passes column by column (scipy's _sosfilt's operations)
        return _sosfiltfilt_columns(sos, _sos_zi(sos.tobytes(), sos.shape[0]),
                                    np.ascontiguousarray(x))
    zi = _sos_zi(sos.tobytes(), sos.shape[0]).reshape(sos.shape[0], 2, 1)
    y, _ = signal.sosfilt(sos, x, axis=0, zi=zi * x[0:1])
    y, _ = signal.sosfilt(sos, y[::-1], axis=0, zi=zi * y[-1:])
    return y[::-1]


@njit(cache=True, error_model="numpy")
def _sosfiltfilt_columns(sos, zi, x):  # pragma: no cover - compiled
    """:func:`_sosfiltfilt` of ``x`` ``(n, k)``: per column, the cascade of sections in
    direct form II transposed (scipy's ``_sosfilt``, the same operations in the same
    order) forwards from ``zi`` scaled by the first sample, then backwards from ``zi``
    scaled by the last output.  Returns a new ``(n, k)`` array."""
    n, k = x.shape
    ns = sos.shape[0]
    y = x.copy()
    z = np.empty((k, ns, 2))
    for rev in range(2):
        row0 = 0 if rev == 0 else n - 1
        for c in range(k):
            v0 = y[row0, c]
            for s in range(ns):
                z[c, s, 0] = zi[s, 0] * v0
                z[c, s, 1] = zi[s, 1] * v0
        # the columns side by side (their recurrences are independent)
        for step in range(n):
            i = step if rev == 0 else n - 1 - step
            for c in range(k):
                x_cur = y[i, c]
                for s in range(ns):
                    x_new = sos[s, 0] * x_cur + z[c, s, 0]
                    z[c, s, 0] = sos[s, 1] * x_cur - sos[s, 4] * x_new + z[c, s, 1]
                    z[c, s, 1] = sos[s, 2] * x_cur - sos[s, 5] * x_new
                    x_cur = x_new
                y[i, c] = x_cur
    return y


def _filtfilt(sos: np.ndarray, x: np.ndarray, rate_hz: float, cutoff_hz: float,
              padlen: int) -> np.ndarray:
    """Zero-lag filter of ``x`` (n, k) with curvature-keeping edge extensions."""
    n = x.shape[0]
    pad = min(n - 1, max(padlen, int(round(1.5 * rate_hz / cutoff_hz))))
    fit = min(n, max(5, int(round(0.1 * rate_hz))))
    y = _sosfiltfilt(sos, _edge_extension(x, pad, fit))
    return y[pad:pad + n]


def lowpass(
    x: np.ndarray,
    rate_hz: float,
    cutoff_hz: float = DEFAULT_CUTOFF_HZ,
    order: int = DEFAULT_ORDER,
) -> tuple[np.ndarray, FilterReport]:
    """Low-pass filter ``x`` (frames first, any trailing shape) with zero lag.

    Returns the filtered copy and a :class:`FilterReport`.  NaN stays NaN; each finite run
    of each column is filtered separately; columns without NaN are filtered together.
    """
    sos = _design(rate_hz, cutoff_hz, order)
    x = np.asarray(x, dtype=float)
    shape = x.shape
    flat = x.reshape(shape[0], -1)
    # sosfiltfilt's default padding; a run must be longer than it to be filtered.
    padlen = 3 * (2 * len(sos) + 1)
    finite = np.isfinite(flat)
    full = finite.all(axis=0)
    runs_ok = 0
    runs_short = 0
    whole = bool(full.size) and bool(full.all()) and shape[0] > padlen
    if not whole:
        flat = flat.copy()  # filled in place below (the caller's array is not touched)
    if whole:
        # every column complete (the usual case): the block as it is, without the
        # boolean-mask copy in and out (two copies of a long capture's markers)
        flat = _filtfilt(sos, flat, rate_hz, cutoff_hz, padlen)
        runs_ok += int(full.sum())
    elif full.any() and shape[0] > padlen:
        flat[:, full] = _filtfilt(sos, flat[:, full], rate_hz, cutoff_hz, padlen)
        runs_ok += int(full.sum())
    elif full.any():
        runs_short += int(full.sum())
    # Columns with gaps: group columns sharing the same gap pattern (markers: x, y, z).
    rest = np.flatnonzero(~full)
    patterns: dict[bytes, list[int]] = {}
    for j in rest:
        patterns.setdefault(finite[:, j].tobytes(), []).append(int(j))
    for cols in patterns.values():
        for a, b in finite_runs(finite[:, cols[0]]):
            if b - a > padlen:
                flat[a:b, cols] = _filtfilt(sos, flat[a:b, cols], rate_hz, cutoff_hz, padlen)
                runs_ok += 1
            else:
                runs_short += 1
    report = FilterReport(float(cutoff_hz), int(order), runs_ok, runs_short)
    return flat.reshape(shape), report
