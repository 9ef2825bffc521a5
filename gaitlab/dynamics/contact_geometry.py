"""Where a foot can push on the floor: its support point and its support rectangle.

From the landmarks of a foot that touch the ground (see :mod:`gaitlab.dynamics.support`),
projected on the floor plane:

* the *support point* ``O`` is their centroid: the heel at heel strike, the middle of the
  foot when it is flat, the forefoot after heel off — the point the method applies a
  foot's reaction at, and the prior centre of pressure of the other distributions;
* the *support rectangle* is the smallest rectangle aligned with the foot's long axis
  (heel to forefoot) that holds them, widened to at least a foot's width, the polygon
  the centre of pressure must lie in.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from gaitlab.dynamics.body_motion import BodyMotion
from gaitlab.dynamics.support import SIDES, SupportPhases
from gaitlab.stacking import stack

__all__ = ["FootSupport", "foot_supports", "REAR_LANDMARKS"]

#: Landmark names taken as the back of the foot when finding its long axis.
REAR_LANDMARKS = ("heel", "ankle", "calcaneus")

#: Half width (m) the support rectangle has at least (a shod foot is ~9–10 cm wide).
MIN_HALF_WIDTH_M = 0.045
#: Margin (m) added around the landmarks along the foot (skin markers sit inside the sole).
MARGIN_M = 0.01


@dataclass(frozen=True, eq=False)
class FootSupport:
    """One foot's contact geometry per frame (floor plane ``z = floor_z``).

    contact: ``(n,)`` bool.  point: ``(n, 3)`` the support point (NaN off the ground).
    centre, u, v: the rectangle's centre and its unit axes (u along the foot, heel to
    toe; v across), ``(n, 3)``.  half: ``(n, 2)`` half sizes along u and v, m.
    """

    side: str
    segment: str
    contact: np.ndarray
    point: np.ndarray
    centre: np.ndarray
    u: np.ndarray
    v: np.ndarray
    half: np.ndarray
    floor_z: float

    def local(self, points: np.ndarray) -> np.ndarray:
        """Coordinates ``(n, 2)`` of floor points in the rectangle's (u, v) axes."""
        d = points - self.centre
        return stack([np.einsum("ni,ni->n", d, self.u), np.einsum("ni,ni->n", d, self.v)], 1)

    def contains(self, points: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """Whether each floor point ``(n, 3)`` lies in the rectangle (NaN: False)."""
        with np.errstate(invalid="ignore"):
            return np.all(np.abs(self.local(points)) <= self.half + tol, axis=1)

    def clip(self, points: np.ndarray) -> np.ndarray:
        """The nearest point of the rectangle to each floor point (NaN stays NaN)."""
        loc = np.clip(self.local(points), -self.half, self.half)
        out = self.centre + loc[:, :1] * self.u + loc[:, 1:] * self.v
        out[:, 2] = self.floor_z
        return out

    def vertices(self) -> np.ndarray:
        """The rectangle's four corners ``(n, 4, 3)`` (rear-medial... in u, v order)."""
        signs = np.array([[-1, -1], [-1, 1], [1, 1], [1, -1]], dtype=float)
        du = self.half[:, None, 0:1] * signs[None, :, 0:1] * self.u[:, None, :]
        dv = self.half[:, None, 1:2] * signs[None, :, 1:2] * self.v[:, None, :]
        return self.centre[:, None, :] + du + dv


def foot_supports(body: BodyMotion, support: SupportPhases) -> dict[str, FootSupport]:
    """The support point and rectangle of each foot, per frame."""
    n = body.n_frames
    z0 = support.floor_z
    out = {}
    for side in SIDES:
        foot = body.feet[side]
        contact = support.contact[side]
        lc = support.landmark_contact.get(side) or {}
        if not lc:  # phases built without landmark detail: every landmark stands in
            lc = {k: contact for k in foot.points}
        names = [k for k in lc if k in foot.points]
        rear = [k for k in foot.points if k.lower() in REAR_LANDMARKS]
        front = [k for k in foot.points if k.lower() not in REAR_LANDMARKS]
        if rear and front:
            # the rear landmarks first, then the front ones (the long axis' two means)
            axis_pts = stack([np.asarray(foot.points[k], float) for k in rear + front])
        else:
            axis_pts = np.zeros((0, n, 3))
        if names:
            pts = stack([np.asarray(foot.points[k], float) for k in names])  # (k, n, 3)
            on = stack([np.asarray(lc[k], dtype=bool) for k in names])
        else:
            pts = np.zeros((0, n, 3))
            on = np.zeros((0, n), dtype=bool)
        point, centre, u, v, half, has = _support_kernel(
            axis_pts, len(rear) if front else 0, pts, on,
            np.asarray(contact, dtype=bool), float(z0), MIN_HALF_WIDTH_M, MARGIN_M)
        out[side] = FootSupport(side, foot.segment, has, point, centre, u, v, half, z0)
    return out


@njit(cache=True, error_model="numpy")
def _support_kernel(axis_pts, n_rear, pts, lc, contact, z0, min_half_width,
                    margin):  # pragma: no cover - compiled
    """Per frame: the long axis ``u`` (the mean of the front landmarks minus the mean of
    the rear ones, ``axis_pts[:n_rear]``, in the floor plane; x where unknown), ``v =
    z x u``, and over the grounded finite landmarks on the floor: the support point
    (their centroid), the support rectangle's centre and half sizes in (u, v).

    The same operations in the same order as the vectorised numpy form (``np.nanmean``,
    ``np.linalg.norm``, :func:`cross`, sums from zero over the landmarks in order), so
    the values are the same.
    """
    n = contact.shape[0]
    m = axis_pts.shape[0]
    k = pts.shape[0]
    point = np.full((n, 3), np.nan)
    centre = np.full((n, 3), np.nan)
    u = np.zeros((n, 3))
    v = np.zeros((n, 3))
    half = np.full((n, 2), np.nan)
    has = np.zeros(n, dtype=np.bool_)
    d = np.zeros(3)
    for t in range(n):
        u[t, 0] = 1.0
        if m > 0 and n_rear > 0 and n_rear < m:
            for i in range(2):
                tot_r = 0.0
                cnt_r = 0
                for j in range(n_rear):
                    x = axis_pts[j, t, i]
                    if not np.isnan(x):
                        tot_r += x
                        cnt_r += 1
                tot_f = 0.0
                cnt_f = 0
                for j in range(n_rear, m):
                    x = axis_pts[j, t, i]
                    if not np.isnan(x):
                        tot_f += x
                        cnt_f += 1
                # a mean of no landmark is NaN (np.nanmean's 0 / 0)
                mean_f = tot_f / cnt_f if cnt_f > 0 else np.nan
                mean_r = tot_r / cnt_r if cnt_r > 0 else np.nan
                d[i] = mean_f - mean_r
            norm = np.sqrt(d[0] * d[0] + d[1] * d[1] + 0.0)
            if np.isfinite(norm) and norm > 1e-6:
                u[t, 0] = d[0] / norm
                u[t, 1] = d[1] / norm
                u[t, 2] = 0.0 / norm
        u0, u1, u2 = u[t, 0], u[t, 1], u[t, 2]
        v0 = 0.0 * u2 - 1.0 * u1
        v1 = 1.0 * u0 - 0.0 * u2
        v2 = 0.0 * u1 - 0.0 * u0
        v[t, 0] = v0
        v[t, 1] = v1
        v[t, 2] = v2
        cnt = 0.0
        sx = 0.0
        sy = 0.0
        sz = 0.0
        umin = 1e9
        umax = -1e9
        vmin = 1e9
        vmax = -1e9
        for j in range(k):
            x, y, z = pts[j, t, 0], pts[j, t, 1], pts[j, t, 2]
            if not (lc[j, t] and np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
                continue
            cnt += 1.0
            sx += x
            sy += y
            sz += z0
            pu = 0.0 + x * u0 + y * u1 + z0 * u2  # from zero, as einsum sums
            pv = 0.0 + x * v0 + y * v1 + z0 * v2
            umin = min(umin, pu)
            umax = max(umax, pu)
            vmin = min(vmin, pv)
            vmax = max(vmax, pv)
        if not (contact[t] and cnt > 0):
            continue
        has[t] = True
        point[t, 0] = sx / cnt
        point[t, 1] = sy / cnt
        point[t, 2] = sz / cnt
        uc, vc = 0.5 * (umin + umax), 0.5 * (vmin + vmax)
        half[t, 0] = 0.5 * (umax - umin) + margin
        half[t, 1] = max(min_half_width, 0.5 * (vmax - vmin) + margin)
        centre[t, 0] = uc * u0 + vc * v0
        centre[t, 1] = uc * u1 + vc * v1
        centre[t, 2] = z0
    return point, centre, u, v, half, has
