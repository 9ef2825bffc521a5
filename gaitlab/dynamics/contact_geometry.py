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

import warnings
from dataclasses import dataclass

import numpy as np

from gaitlab.dynamics.body_motion import BodyMotion, FootContactPoints, cross, nan_to_zero
from gaitlab.dynamics.support import SIDES, SupportPhases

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
        return np.stack([np.einsum("ni,ni->n", d, self.u), np.einsum("ni,ni->n", d, self.v)], 1)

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


def _long_axis(foot: FootContactPoints, n: int) -> np.ndarray:
    rear = [np.asarray(p) for k, p in foot.points.items() if k.lower() in REAR_LANDMARKS]
    front = [np.asarray(p) for k, p in foot.points.items() if k.lower() not in REAR_LANDMARKS]
    axis = np.tile([1.0, 0.0, 0.0], (n, 1))
    if rear and front:
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # frames with no landmark
            d = np.nanmean(np.stack(front), axis=0) - np.nanmean(np.stack(rear), axis=0)
        d[:, 2] = 0.0
        norm = np.linalg.norm(d, axis=1)
        ok = np.isfinite(norm) & (norm > 1e-6)
        axis[ok] = d[ok] / norm[ok, None]
    return axis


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
        u = _long_axis(foot, n)
        v = cross(np.array([0.0, 0.0, 1.0]), u)
        if names:
            pts = np.stack([np.asarray(foot.points[k], float) for k in names], axis=1)  # (n,k,3)
            on = np.stack([lc[k] for k in names], axis=1) & np.isfinite(pts).all(axis=2)
        else:
            pts = np.zeros((n, 0, 3))
            on = np.zeros((n, 0), dtype=bool)
        pts = pts.copy()
        pts[..., 2] = z0
        w = on.astype(float)
        cnt = w.sum(axis=1)
        has = contact & (cnt > 0)
        pts0 = nan_to_zero(pts)
        with np.errstate(invalid="ignore", divide="ignore"):
            point = np.einsum("nk,nki->ni", w, pts0) / cnt[:, None]
        point[~has] = np.nan
        # Rectangle bounds in the foot's (u, v) axes over the grounded landmarks.
        pu = np.einsum("nki,ni->nk", pts0, u)
        pv = np.einsum("nki,ni->nk", pts0, v)
        big = 1e9
        umin = np.min(np.where(on, pu, big), axis=1)
        umax = np.max(np.where(on, pu, -big), axis=1)
        vmin = np.min(np.where(on, pv, big), axis=1)
        vmax = np.max(np.where(on, pv, -big), axis=1)
        uc, vc = 0.5 * (umin + umax), 0.5 * (vmin + vmax)
        half = np.stack([0.5 * (umax - umin) + MARGIN_M,
                         np.maximum(MIN_HALF_WIDTH_M, 0.5 * (vmax - vmin) + MARGIN_M)], axis=1)
        centre = uc[:, None] * u + vc[:, None] * v
        centre[:, 2] = z0
        centre[~has] = np.nan
        half[~has] = np.nan
        out[side] = FootSupport(side, foot.segment, has, point, centre, u, v, half, z0)
    return out
