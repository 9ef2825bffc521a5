"""Velocities and accelerations, linear and angular, of filtered trajectories.

Derivatives are second-order central differences (:func:`numpy.gradient`, one-sided at
the ends) of a signal that has been low-pass filtered first
(:mod:`gaitlab.kinematics.filtering`): differencing amplifies noise by the frequency, so
filtering must come first.  NaN propagates: a sample next to a gap has no derivative.

Angular velocity of a rotating frame ``R(t)`` (columns = segment axes in lab axes):
``[omega]x = dR/dt R^T`` (lab axes), the skew part taken to cancel the numerical error;
angular acceleration is the derivative of that omega.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "derivative",
    "velocity_acceleration",
    "angular_velocity",
    "angular_velocity_stacked",
    "angular_acceleration",
]


def derivative(x: np.ndarray, rate_hz: float) -> np.ndarray:
    """d/dt of ``x`` (frames first), units of x per second; NaN where a neighbour is NaN."""
    x = np.asarray(x, dtype=float)
    if x.shape[0] < 2:
        return np.full_like(x, np.nan)
    # np.gradient(x, 1.0 / rate_hz, axis=0), its operations for a uniform spacing (the
    # central differences over twice the spacing, one-sided ones at the ends) without
    # its argument handling (~15 us a call)
    dx = 1.0 / rate_hz
    out = np.empty_like(x)
    out[1:-1] = (x[2:] - x[:-2]) / (2.0 * dx)
    out[0] = (x[1] - x[0]) / dx
    out[-1] = (x[-1] - x[-2]) / dx
    return out


def velocity_acceleration(x: np.ndarray, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """First and second time derivatives of ``x`` (e.g. positions in m: m/s and m/s²)."""
    v = derivative(x, rate_hz)
    return v, derivative(v, rate_hz)


def angular_velocity(rotation: np.ndarray, rate_hz: float) -> np.ndarray:
    """Angular velocity ``(n, 3)`` rad/s in lab axes of rotations ``(n, 3, 3)``."""
    r = np.asarray(rotation, dtype=float)
    dr = derivative(r, rate_hz)
    w = dr @ np.swapaxes(r, 1, 2)
    w = 0.5 * (w - np.swapaxes(w, 1, 2))
    return np.stack([w[:, 2, 1], w[:, 0, 2], w[:, 1, 0]], axis=-1)


def angular_velocity_stacked(rotation: np.ndarray, rate_hz: float) -> np.ndarray:
    """:func:`angular_velocity` of rotations ``(n, k, 3, 3)`` (k frames side by side):
    ``(n, k, 3)`` rad/s in lab axes.

    Only the three pairs of entries of ``dR/dt R^T`` that the skew part needs, each a
    three-term sum over whole arrays, instead of every 3 x 3 product (a stacked matmul
    of ~10^6 small matrices, 2x slower); the same formula, the sums grouped as written
    (agrees with :func:`angular_velocity` to an ulp or so).
    """
    r = np.asarray(rotation, dtype=float)
    if r.ndim == 4 and r.shape[2:] == (3, 3) and r.shape[0] >= 2:
        # compiled: the same differences, products and sums, frame by frame (~40
        # operations on strided (n, k) views in numpy, ~3 us each)
        out = np.empty(r.shape[:2] + (3,))
        _angular_velocity_kernel(r, 1.0 / rate_hz, out)
        return out
    return _angular_velocity_stacked_numpy(r, rate_hz)


def _angular_velocity_stacked_numpy(r: np.ndarray, rate_hz: float) -> np.ndarray:
    """:func:`angular_velocity_stacked` in numpy (what its kernel compiles)."""
    dr = derivative(r, rate_hz)

    def entry(i: int, j: int) -> np.ndarray:  # (dR R^T)[i, j] = sum_k dR[i, k] R[j, k]
        return (dr[..., i, 0] * r[..., j, 0] + dr[..., i, 1] * r[..., j, 1]
                + dr[..., i, 2] * r[..., j, 2])

    return np.stack([0.5 * (entry(2, 1) - entry(1, 2)), 0.5 * (entry(0, 2) - entry(2, 0)),
                     0.5 * (entry(1, 0) - entry(0, 1))], axis=-1)


@njit(cache=True, error_model="numpy")
def _angular_velocity_kernel(r, dx, out):  # pragma: no cover - compiled
    """:func:`_angular_velocity_stacked_numpy` of ``r`` ``(n, k, 3, 3)`` (``n >= 2``)
    into ``out`` ``(n, k, 3)``, ``dx = 1 / rate`` (s): per frame and rotation,
    :func:`derivative`'s difference of each entry (central over ``2 dx``, one-sided at
    the ends), the three pairs of entries of ``dR R^T`` (three products added left to
    right) and half their differences -- the numpy version's operations in its order."""
    n, k = r.shape[0], r.shape[1]
    two_dx = 2.0 * dx
    dr = np.empty((3, 3))
    for t in range(n):
        for s in range(k):
            for i in range(3):
                for j in range(3):
                    if t == 0:
                        dr[i, j] = (r[1, s, i, j] - r[0, s, i, j]) / dx
                    elif t == n - 1:
                        dr[i, j] = (r[n - 1, s, i, j] - r[n - 2, s, i, j]) / dx
                    else:
                        dr[i, j] = (r[t + 1, s, i, j] - r[t - 1, s, i, j]) / two_dx
            e21 = dr[2, 0] * r[t, s, 1, 0] + dr[2, 1] * r[t, s, 1, 1] + dr[2, 2] * r[t, s, 1, 2]
            e12 = dr[1, 0] * r[t, s, 2, 0] + dr[1, 1] * r[t, s, 2, 1] + dr[1, 2] * r[t, s, 2, 2]
            e02 = dr[0, 0] * r[t, s, 2, 0] + dr[0, 1] * r[t, s, 2, 1] + dr[0, 2] * r[t, s, 2, 2]
            e20 = dr[2, 0] * r[t, s, 0, 0] + dr[2, 1] * r[t, s, 0, 1] + dr[2, 2] * r[t, s, 0, 2]
            e10 = dr[1, 0] * r[t, s, 0, 0] + dr[1, 1] * r[t, s, 0, 1] + dr[1, 2] * r[t, s, 0, 2]
            e01 = dr[0, 0] * r[t, s, 1, 0] + dr[0, 1] * r[t, s, 1, 1] + dr[0, 2] * r[t, s, 1, 2]
            out[t, s, 0] = 0.5 * (e21 - e12)
            out[t, s, 1] = 0.5 * (e02 - e20)
            out[t, s, 2] = 0.5 * (e10 - e01)


def angular_acceleration(rotation: np.ndarray, rate_hz: float) -> np.ndarray:
    """Angular acceleration ``(n, 3)`` rad/s² in lab axes of rotations ``(n, 3, 3)``."""
    return derivative(angular_velocity(rotation, rate_hz), rate_hz)
