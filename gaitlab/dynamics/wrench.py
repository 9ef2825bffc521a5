"""The ground reaction under one foot, as a force at the centre of pressure plus a free moment.

Any wrench the floor applies to a foot with an upward force can be written as a force
``F`` applied at the centre of pressure ``c`` (a point of the floor plane) plus a free
moment ``T`` about the vertical: ``M_P = (c - P) x F + T`` about any point ``P``.  That
is how plates report it and how the estimated GRF is handed to inverse dynamics.
Canonical lab axes (Z up), SI units, frames first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from gaitlab.dynamics.body_motion import cross, nan_to_zero

__all__ = ["GroundReaction", "cop_from_wrench", "MIN_COP_FORCE_N"]

#: Below this vertical force (N) the centre of pressure is undefined (NaN).
MIN_COP_FORCE_N = 10.0


@dataclass(frozen=True, eq=False)
class GroundReaction:
    """The floor's action on one foot.

    side: ``"right"`` or ``"left"``; segment: the foot segment it acts on.
    force: ``(n, 3)`` N, on the body, lab axes (zero when the foot is off the ground).
    cop: ``(n, 3)`` m, the point the force is applied at: the centre of pressure on the
        floor plane where ``cop_defined``, else a stand-in point (the foot's support
        point) or NaN when the foot carries no force.
    free_moment: ``(n, 3)`` N·m, the moment about ``cop``: vertical where ``cop_defined``,
        the whole remainder of the wrench elsewhere (so no part of it is lost).
    cop_defined: ``(n,)`` True where ``cop`` is a genuine centre of pressure.
    """

    side: str
    segment: str
    force: np.ndarray
    cop: np.ndarray
    free_moment: np.ndarray
    cop_defined: np.ndarray

    @property
    def n_frames(self) -> int:
        return self.force.shape[0]

    @classmethod
    def zero(cls, side: str, segment: str, n: int) -> GroundReaction:
        return cls(side, segment, np.zeros((n, 3)), np.full((n, 3), np.nan), np.zeros((n, 3)),
                   np.zeros(n, dtype=bool))

    @classmethod
    def from_wrench(
        cls,
        side: str,
        segment: str,
        force: np.ndarray,
        moment: np.ndarray,
        point: np.ndarray,
        floor_z: float | np.ndarray,
        fallback_point: np.ndarray | None = None,
        min_force_n: float = MIN_COP_FORCE_N,
    ) -> GroundReaction:
        """Reduce the wrench (``force``, ``moment`` about ``point``) to a CoP and a free moment.

        Where the vertical force is below ``min_force_n`` the force is applied at
        ``fallback_point`` (``point`` when None) with the remainder as a 3-D moment.
        """
        f = np.asarray(force, float)
        m = np.asarray(moment, float)
        n = f.shape[0]
        if f.ndim != 2 or f.shape[1] != 3:
            return cls._from_wrench_numpy(side, segment, f, m, point, floor_z,
                                          fallback_point, min_force_n)
        pt = _full(point, f.shape)
        z0 = _full(floor_z, (n,))
        fb = pt if fallback_point is None else _full(fallback_point, f.shape)
        cop, free, defined = _reduce_wrench(f, _full(m, f.shape), pt, z0, fb,
                                            float(min_force_n))
        return cls(side, segment, f, cop, free, defined)

    @classmethod
    def _from_wrench_numpy(cls, side, segment, f, m, point, floor_z, fallback_point,
                           min_force_n) -> GroundReaction:
        """:meth:`from_wrench` in numpy (what :func:`_reduce_wrench` compiles)."""
        pt = np.broadcast_to(np.asarray(point, float), f.shape)
        cop, tz = cop_from_wrench(f, m, pt, floor_z, min_force_n)
        defined = np.isfinite(cop[:, 0])
        free = np.zeros_like(f)
        free[:, 2] = tz
        fb = pt if fallback_point is None else np.broadcast_to(fallback_point, f.shape)
        fb = np.where(np.isfinite(fb), fb, pt)
        cop = np.where(defined[:, None], cop, fb)
        rest = m - cross(cop - pt, f)
        free = np.where(defined[:, None], free, rest)
        return cls(side, segment, f, cop, free, defined)

    def moment_about(self, point: np.ndarray) -> np.ndarray:
        """The moment of this reaction about ``point`` ``(n, 3)`` or ``(3,)``, N·m.

        Frames without force contribute their free moment only (NaNs do not propagate).
        """
        f = nan_to_zero(self.force)
        r = nan_to_zero(self.cop - point)
        return cross(r, f) + nan_to_zero(self.free_moment)


def _full(x, shape: tuple[int, ...]) -> np.ndarray:
    """``x`` as a float array of ``shape``: itself when it has that shape, else the values
    of ``np.broadcast_to(x, shape)`` in a new array (broadcast_to's view costs ~8 us a
    call; the compiled reduction reads the same values either way)."""
    x = np.asarray(x, float)
    if x.shape == shape:
        return x
    out = np.empty(shape)
    out[...] = x
    return out


def cop_from_wrench(
    force: np.ndarray,
    moment: np.ndarray,
    point: np.ndarray,
    floor_z: float | np.ndarray,
    min_force_n: float = MIN_COP_FORCE_N,
) -> tuple[np.ndarray, np.ndarray]:
    """Centre of pressure on the plane ``z = floor_z`` and vertical free moment.

    Solves ``moment = (c - point) x force + tz * ez`` for ``c = (cx, cy, floor_z)`` and
    ``tz``: three equations, three unknowns, defined when ``Fz > min_force_n``.
    Returns ``cop`` ``(n, 3)`` m (NaN where undefined) and ``tz`` ``(n,)`` N·m (0 there).
    """
    f = np.asarray(force, float)
    m = np.asarray(moment, float)
    p = np.broadcast_to(np.asarray(point, float), f.shape)
    z0 = np.broadcast_to(np.asarray(floor_z, float), f.shape[:1])
    fz = f[:, 2]
    ok = np.isfinite(fz) & (fz > min_force_n)
    safe = np.where(ok, fz, 1.0)
    dz = z0 - p[:, 2]
    # M_x = (cy - Py) Fz - dz Fy ;  M_y = dz Fx - (cx - Px) Fz
    cy = p[:, 1] + (m[:, 0] + dz * f[:, 1]) / safe
    cx = p[:, 0] + (dz * f[:, 0] - m[:, 1]) / safe
    tz = m[:, 2] - ((cx - p[:, 0]) * f[:, 1] - (cy - p[:, 1]) * f[:, 0])
    cop = np.stack([cx, cy, np.array(z0, dtype=float)], axis=1)
    cop[~ok] = np.nan
    tz = np.where(ok, tz, 0.0)
    return cop, tz


@njit(cache=True, error_model="numpy")
def _reduce_wrench(f, m, pt, z0, fb, min_force):  # pragma: no cover - compiled
    """:meth:`GroundReaction.from_wrench` frame by frame: :func:`cop_from_wrench`'s
    centre of pressure and vertical free moment where ``Fz > min_force`` (and the CoP is
    finite), else the fallback point (``pt`` where it is not finite) and the remainder
    ``m - (cop - pt) x f`` -- the same operations in the same order as the numpy code
    (:meth:`GroundReaction._from_wrench_numpy`), so the same values."""
    n = f.shape[0]
    cop = np.empty((n, 3))
    free = np.empty((n, 3))
    defined = np.empty(n, dtype=np.bool_)
    for t in range(n):
        fz = f[t, 2]
        ok = np.isfinite(fz) and fz > min_force
        safe = fz if ok else 1.0
        dz = z0[t] - pt[t, 2]
        cy = pt[t, 1] + (m[t, 0] + dz * f[t, 1]) / safe
        cx = pt[t, 0] + (dz * f[t, 0] - m[t, 1]) / safe
        tz = m[t, 2] - ((cx - pt[t, 0]) * f[t, 1] - (cy - pt[t, 1]) * f[t, 0])
        d = ok and np.isfinite(cx)
        defined[t] = d
        if d:
            cop[t, 0] = cx
            cop[t, 1] = cy
            cop[t, 2] = z0[t]
            free[t, 0] = 0.0
            free[t, 1] = 0.0
            free[t, 2] = tz
        else:
            for i in range(3):
                b = fb[t, i]
                cop[t, i] = b if np.isfinite(b) else pt[t, i]
            r0 = cop[t, 0] - pt[t, 0]
            r1 = cop[t, 1] - pt[t, 1]
            r2 = cop[t, 2] - pt[t, 2]
            free[t, 0] = m[t, 0] - (r1 * f[t, 2] - r2 * f[t, 1])
            free[t, 1] = m[t, 1] - (r2 * f[t, 0] - r0 * f[t, 2])
            free[t, 2] = m[t, 2] - (r0 * f[t, 1] - r1 * f[t, 0])
    return cop, free, defined
