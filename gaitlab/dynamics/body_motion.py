"""The input of the dynamics: a rigid-segment body in motion, canonical frame, SI units.

Kinematics produces a :class:`BodyMotion`; inverse dynamics, support detection and the
GRF estimate consume it.  Axes: canonical lab frame (X forward, Y left, Z up), so gravity
is ``(0, 0, -g)``.  Arrays are frames first.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from gaitlab.gravity import GRAVITY

__all__ = ["GRAVITY", "SegmentMotion", "FootContactPoints", "BodyMotion", "cross", "rotate",
           "rotate_t", "nan_to_zero", "nan_to_num"]

def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of vectors on the last axis (``(..., 3)``, broadcast), the same values.

    ``np.cross`` moves axes and checks shapes on every call (~50-100 us on small
    arrays); this is the same products and differences, component by component.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    np.subtract(a1 * b2, a2 * b1, out=out[..., 0])
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2])
    return out


def float_tuple(arrays) -> tuple[np.ndarray, ...]:
    """``arrays`` as a tuple of writeable C-contiguous float64 arrays (each one as it is
    when it already is one, else a copy), so that a compiled kernel sees one type for
    them all and takes them without stacking (a stack copies every array, ~20-60 us)."""
    t = tuple(arrays)
    for a in t:
        if type(a) is not np.ndarray or a.dtype != _F8:
            break
        flags = a.flags
        if not (flags.c_contiguous and flags.writeable):
            break
    else:
        return t
    return tuple(np.array(x, dtype=float, order="C") for x in t)


_F8 = np.dtype(np.float64)


@njit(cache=True, error_model="numpy")
def _segment_dynamics(mass, inertia, gravity, coms, accs, rots, ws,
                      dws):  # pragma: no cover - compiled
    """Per segment ``s`` (tuples of its ``(n, 3)`` / ``(n, 3, 3)`` arrays) and frame: the
    centre of mass ``(S, n, 3)``, ``m (a - g)`` and ``I w' + w x I w`` with ``I = R
    I_local R^T`` computed as ``R (I_local (R^T v))`` -- the same sums of products, in
    the same order, as :func:`rotate`, :func:`rotate_t` and :func:`cross` -- and the
    mass-weighted sum of the centres of mass over the segments in order (``(n, 3)``,
    to be divided by the total mass)."""
    ns = len(coms)
    n = coms[0].shape[0]
    com = np.empty((ns, n, 3))
    force = np.empty((ns, n, 3))
    moment = np.empty((ns, n, 3))
    weighted = np.zeros((n, 3))
    res = np.empty((2, 3))
    for s in range(ns):
        c, acc, rot, w, dw = coms[s], accs[s], rots[s], ws[s], dws[s]
        il = inertia[s]
        m = mass[s]
        for t in range(n):
            for i in range(3):
                com[s, t, i] = c[t, i]
                force[s, t, i] = m * (acc[t, i] - gravity[i])
                weighted[t, i] += m * c[t, i]
            r = rot[t]
            for k in range(2):
                v = w[t] if k == 0 else dw[t]
                l0 = r[0, 0] * v[0] + r[1, 0] * v[1] + r[2, 0] * v[2]
                l1 = r[0, 1] * v[0] + r[1, 1] * v[1] + r[2, 1] * v[2]
                l2 = r[0, 2] * v[0] + r[1, 2] * v[1] + r[2, 2] * v[2]
                m0 = il[0, 0] * l0 + il[0, 1] * l1 + il[0, 2] * l2
                m1 = il[1, 0] * l0 + il[1, 1] * l1 + il[1, 2] * l2
                m2 = il[2, 0] * l0 + il[2, 1] * l1 + il[2, 2] * l2
                for i in range(3):
                    res[k, i] = r[i, 0] * m0 + r[i, 1] * m1 + r[i, 2] * m2
            a = w[t]
            moment[s, t, 0] = res[1, 0] + (a[1] * res[0, 2] - a[2] * res[0, 1])
            moment[s, t, 1] = res[1, 1] + (a[2] * res[0, 0] - a[0] * res[0, 2])
            moment[s, t, 2] = res[1, 2] + (a[0] * res[0, 1] - a[1] * res[0, 0])
    return com, force, moment, weighted


_BIG = float(np.finfo(float).max)


@njit(cache=True, error_model="numpy")
def nan_to_num_scalar(x):  # pragma: no cover - compiled
    """``np.nan_to_num`` of one float, for the kernels: NaN to 0, infinities to the
    largest floats."""
    if np.isnan(x):
        return 0.0
    if np.isinf(x):
        return _BIG if x > 0 else -_BIG
    return x


@njit(cache=True, error_model="numpy")
def _nan_to_num_flat(x):  # pragma: no cover - compiled
    """:func:`nan_to_num_scalar` of each value of a 1-D array, a new array."""
    out = np.empty(x.size)
    for i in range(x.size):
        out[i] = nan_to_num_scalar(x[i])
    return out


def nan_to_num(x: np.ndarray) -> np.ndarray:
    """``np.nan_to_num(x)`` of a float64 array (a new array: NaN to 0, infinities to the
    largest floats), the same values in one compiled pass (numpy's costs ~20 us a call)."""
    x = np.asarray(x, dtype=float)
    return _nan_to_num_flat(x.ravel()).reshape(x.shape)


def nan_to_zero(x: np.ndarray) -> np.ndarray:
    """``np.nan_to_num(x)`` (a float copy, NaN -> 0), the same values; its general path
    (infinities to the largest floats) only when ``x`` holds an infinity."""
    x = np.asarray(x, dtype=float)
    nan = np.isnan(x)
    y = np.where(nan, 0.0, x)
    if np.isinf(y).any():
        return np.nan_to_num(x)
    return y


def rotate(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``r @ v`` for matrices ``(..., 3, 3)`` and vectors ``(..., 3)`` (broadcast), as
    sums of products of components (a stack of small ``matmul`` or ``einsum`` products
    costs far more per vector)."""
    v0, v1, v2 = v[..., 0], v[..., 1], v[..., 2]
    out = np.empty(np.broadcast_shapes(r.shape[:-1], v.shape))
    for i in range(3):
        out[..., i] = r[..., i, 0] * v0 + r[..., i, 1] * v1 + r[..., i, 2] * v2
    return out


def rotate_t(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``r^T @ v`` (a lab vector in the axes of the columns of ``r``), as :func:`rotate`."""
    v0, v1, v2 = v[..., 0], v[..., 1], v[..., 2]
    out = np.empty(np.broadcast_shapes(r.shape[:-1], v.shape))
    for i in range(3):
        out[..., i] = r[..., 0, i] * v0 + r[..., 1, i] * v1 + r[..., 2, i] * v2
    return out


@dataclass(frozen=True, eq=False)
class SegmentMotion:
    """One rigid segment of the body and its motion.

    name: segment name (``pelvis``, ``thigh_r``, ``shank_l``, ``foot_r``, ``trunk``...).
    parent: the parent segment's name (None for the root, the pelvis).
    kind: the de Leva limb it stands for (``thigh``, ``shank``, ``foot``, ``trunk``...).
    mass_kg; inertia_local: ``(3, 3)`` kg·m² about the centre of mass, segment axes.
    rotation: ``(n, 3, 3)``: columns are the segment axes written in lab axes, so a
        vector ``v_local`` is ``rotation @ v_local`` in the lab.
    com, com_velocity, com_acceleration: ``(n, 3)`` m, m/s, m/s².
    angular_velocity, angular_acceleration: ``(n, 3)`` rad/s, rad/s², lab axes.
    joint_name: the joint joining the segment to its parent (None for the root).
    joint_centre: ``(n, 3)`` m, that joint's centre (the root's is the pelvis origin).
    """

    name: str
    parent: str | None
    kind: str
    mass_kg: float
    inertia_local: np.ndarray
    rotation: np.ndarray
    com: np.ndarray
    com_velocity: np.ndarray
    com_acceleration: np.ndarray
    angular_velocity: np.ndarray
    angular_acceleration: np.ndarray
    joint_name: str | None
    joint_centre: np.ndarray

    @property
    def n_frames(self) -> int:
        return self.com.shape[0]

    def inertia_world(self) -> np.ndarray:
        """Inertia about the centre of mass in lab axes, ``(n, 3, 3)`` kg·m²."""
        r = self.rotation
        return r @ self.inertia_local @ np.swapaxes(r, 1, 2)


@dataclass(frozen=True, eq=False)
class FootContactPoints:
    """Landmarks of one foot that can touch the ground, ``(n, 3)`` m each.

    ``points`` maps a landmark name (``heel``, ``toe``, ``met1``, ``met5``, ``ankle``) to
    its trajectory; ``sole_offset_m`` is how far the sole lies below those landmarks (a
    marker sits on the skin, ~1–2 cm above the ground at contact).
    """

    side: str
    segment: str
    points: dict[str, np.ndarray]
    sole_offset_m: float = 0.0


@dataclass(frozen=True, eq=False)
class BodyMotion:
    """Every segment of the body over ``n`` frames at ``rate_hz``.

    segments are ordered parents first (the root, then its children...).
    feet: the contact landmarks of the right and left feet.
    notes: assumptions made while building the motion (riding segments...).
    """

    time: np.ndarray
    rate_hz: float
    segments: tuple[SegmentMotion, ...]
    feet: dict[str, FootContactPoints] = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    @property
    def n_frames(self) -> int:
        return self.time.shape[0]

    @property
    def total_mass_kg(self) -> float:
        return float(sum(s.mass_kg for s in self.segments))

    def segment(self, name: str) -> SegmentMotion:
        for s in self.segments:
            if s.name == name:
                return s
        raise KeyError(f"no segment named {name!r}")

    def children(self, name: str) -> list[SegmentMotion]:
        return [s for s in self.segments if s.parent == name]

    def centre_of_mass(self) -> np.ndarray:
        """Whole-body centre of mass, ``(n, 3)`` m."""
        return self._centre_of_mass.copy()

    @functools.cached_property
    def _centre_of_mass(self) -> np.ndarray:
        return self._dynamics[4]

    @functools.cached_property
    def stacked(self) -> dict[str, np.ndarray]:
        """Per-segment arrays stacked segments first, in ``segments`` order (computed once
        per motion; read-only): ``mass (S,)``, ``com (S, n, 3)`` m, and the point-free
        part of each segment's dynamic wrench (see :mod:`gaitlab.dynamics.newton_euler`):
        ``force`` ``m (a - g)`` N and ``moment_com`` ``I w' + w x I w`` N·m about its own
        centre of mass, ``(S, n, 3)``.
        """
        mass, com, force, moment, _ = self._dynamics
        out = {"mass": mass, "com": com, "force": force, "moment_com": moment}
        for v in out.values():
            v.setflags(write=False)
        return out

    @functools.cached_property
    def _dynamics(self) -> tuple[np.ndarray, ...]:
        """Masses, the stacked arrays of :attr:`stacked` and the whole-body centre of mass
        ``(n, 3)`` m, all from one compiled pass over the segments
        (:func:`_segment_dynamics`)."""
        segs = self.segments
        mass = np.array([s.mass_kg for s in segs], dtype=float)
        inertia = np.ascontiguousarray(np.array([s.inertia_local for s in segs], dtype=float))
        com, force, moment, weighted = _segment_dynamics(
            mass, inertia, GRAVITY,
            float_tuple(s.com for s in segs), float_tuple(s.com_acceleration for s in segs),
            float_tuple(s.rotation for s in segs), float_tuple(s.angular_velocity for s in segs),
            float_tuple(s.angular_acceleration for s in segs))
        return mass, com, force, moment, weighted / mass.sum()

    def centre_of_mass_acceleration(self) -> np.ndarray:
        """Whole-body centre-of-mass acceleration, ``(n, 3)`` m/s²."""
        m = np.array([s.mass_kg for s in self.segments])
        a = np.stack([s.com_acceleration for s in self.segments])
        return np.einsum("s,sni->ni", m, a) / m.sum()
