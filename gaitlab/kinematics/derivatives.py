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
    dr = derivative(r, rate_hz)

    def entry(i: int, j: int) -> np.ndarray:  # (dR R^T)[i, j] = sum_k dR[i, k] R[j, k]
        return (dr[..., i, 0] * r[..., j, 0] + dr[..., i, 1] * r[..., j, 1]
                + dr[..., i, 2] * r[..., j, 2])

    return np.stack([0.5 * (entry(2, 1) - entry(1, 2)), 0.5 * (entry(0, 2) - entry(2, 0)),
                     0.5 * (entry(1, 0) - entry(0, 1))], axis=-1)


def angular_acceleration(rotation: np.ndarray, rate_hz: float) -> np.ndarray:
    """Angular acceleration ``(n, 3)`` rad/s² in lab axes of rotations ``(n, 3, 3)``."""
    return derivative(angular_velocity(rotation, rate_hz), rate_hz)
