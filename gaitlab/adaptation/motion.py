"""The motion every adaptation reads and returns: a skeleton, its joint variables, a body.

A :class:`Motion` is a character (a :class:`~gaitlab.model.skeleton.Skeleton` and its
:class:`~gaitlab.model.body_model.BodyModel`) moving through joint variables ``q``
``(n, n_dof)`` (rad; the root's translations in m, canonical lab axes: X forward, Y left,
Z up), plus what an adaptation needs to keep the feet on the ground:

* ``ground_z``: the floor plane (m), the plane morphology changes scale about;
* ``ground_velocity`` ``(3,)`` m/s: the ground under the feet (a treadmill's belt; zero
  over ground), measured on the feet while they are flat;
* ``contact_heights``: side -> landmark -> height above the floor (m) each foot landmark
  (heel point, toe centre, ankle centre) has when it rests on the floor;
* ``markers``: virtual markers, label -> (segment, position in the segment's axes), the
  capture's markers attached to the segment they move with most rigidly, so an adapted
  motion can be exported as a C3D that ``gaitlab analyze`` reads back.

Every quantity the dynamics needs (:meth:`Motion.body_motion`) comes from the skeleton's
forward kinematics and the analysis's own segment derivatives
(:func:`gaitlab.kinematics.segment_derivatives.segment_derivatives`), so a motion built
from an analysis gives exactly the analysis's segment kinematics.  The foot landmarks are
the skeleton's (forward kinematics), not the markers' centres: an adapted motion has no
markers of its own.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any

import numpy as np

from gaitlab.capture.model import Capture, LabFrame
from gaitlab.dynamics.body_motion import BodyMotion, FootContactPoints, SegmentMotion
from gaitlab.dynamics.support import SupportParameters, SupportPhases, detect_support
from gaitlab.errors import ParameterError
from gaitlab.kinematics import derivatives
from gaitlab.kinematics.joint_angles import opensim_coordinates
from gaitlab.kinematics.segment_derivatives import segment_derivatives
from gaitlab.model.body_model import BodyModel, build_body_model
from gaitlab.model.skeleton import TOPOLOGY, Skeleton

__all__ = [
    "runs",
    "SIDES",
    "FOOT_LANDMARKS",
    "Motion",
    "foot_segment",
    "flat_foot_frames",
    "attach_markers",
]

SIDES = ("right", "left")
#: The foot landmarks an adaptation plants (heel point, toe centre, ankle centre).
FOOT_LANDMARKS = ("heel", "toe", "ankle")
#: A landmark within this height (m) of its contact height counts as resting on the floor.
FLAT_TOLERANCE_M = 0.01
#: A foot's lowest landmark further than this (m) above the lab origin plane means the
#: lab's floor is not its origin plane (see :meth:`Motion.from_analysis`).
_LAB_FLOOR_MAX_M = 0.08

_JOINT_OF = {t.child: t.name for t in TOPOLOGY}


def runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and stop (exclusive) indices of the True runs of a 1-D boolean mask."""
    m = np.asarray(mask, dtype=bool)
    if m.size == 0:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    d = np.diff(np.concatenate(([0], m.astype(np.int8), [0])))
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


def foot_segment(side: str) -> str:
    return f"foot_{side[0]}"


@dataclass(frozen=True, eq=False)
class Motion:
    """A character moving (see the module docstring); arrays frames first, SI units.

    history: the adaptations applied so far (their parameters' dicts), oldest first;
    notes: what they decided (re-planted frames, remaining residuals...); size: the feet's
    size relative to the captured character's (the support detection's height
    thresholds scale with it, so a scaled motion keeps its contacts); cutoff_hz: the
    low-pass cutoff the analysis applied to the markers, applied again to the segment
    accelerations as :func:`gaitlab.analysis.analyze.analyze` does (None: not filtered).
    """

    time: np.ndarray
    rate_hz: float
    skeleton: Skeleton
    q: np.ndarray
    body: BodyModel
    ground_z: float
    ground_velocity: np.ndarray
    contact_heights: dict[str, dict[str, float]]
    lab_frame: LabFrame | None = None
    source: str = ""
    markers: dict[str, tuple[str, np.ndarray]] = field(default_factory=dict)
    history: tuple[dict[str, Any], ...] = ()
    notes: tuple[str, ...] = ()
    size: float = 1.0
    cutoff_hz: float | None = None

    def __post_init__(self) -> None:
        q = np.asarray(self.q, dtype=float)
        if q.ndim != 2 or q.shape[1] != self.skeleton.n_dof:
            raise ParameterError("q", q.shape, f"(frames, {self.skeleton.n_dof})")
        if q.shape[0] != len(self.time):
            raise ParameterError("q", q.shape, f"{len(self.time)} frames (the time's)")

    # ------------------------------------------------------------------ basics
    @property
    def n_frames(self) -> int:
        return int(self.q.shape[0])

    @property
    def structure(self) -> int:
        return self.skeleton.structure

    @property
    def mass_kg(self) -> float:
        return self.body.mass_kg

    @property
    def duration_s(self) -> float:
        return self.n_frames / self.rate_hz

    def column(self, name: str) -> int:
        """Index of a dof (``"knee_r.rz"``, ``"root.tz"``...) in ``q``."""
        try:
            return self.skeleton.coordinates.index(name)
        except ValueError:
            raise KeyError(f"no dof named {name!r}") from None

    def with_(self, **changes: Any) -> Motion:
        """A copy with some fields replaced (the cached kinematics are recomputed)."""
        return replace(self, **changes)

    # ------------------------------------------------------------------ kinematics
    @cached_property
    def poses(self) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """Segment rotations ``(n, 3, 3)`` and origins ``(n, 3)`` (forward kinematics)."""
        return self.skeleton.forward_kinematics(self.q)

    def foot_points(self) -> dict[str, dict[str, np.ndarray]]:
        """side -> landmark -> ``(n, 3)`` m: each foot's heel, toe and ankle (lab axes)."""
        return foot_points(self.skeleton, self.poses)

    @cached_property
    def support(self) -> SupportPhases:
        """Support phases from the feet's landmarks, relative to the motion's ground."""
        p = SupportParameters()
        if self.size != 1.0:
            p = replace(p, height_on_m=p.height_on_m * self.size,
                           height_off_m=p.height_off_m * self.size)
        return detect_support(self.body_motion(), p, ground_velocity=self.ground_velocity)

    def body_motion(self) -> BodyMotion:
        """The motion as the dynamics reads it (:class:`BodyMotion`, canonical axes)."""
        return self._body_motion

    @cached_property
    def _body_motion(self) -> BodyMotion:
        rots, origins = self.poses
        rate = self.rate_hz
        segs = self.body.segments
        # the analysis' own segment kinematics: an unchanged motion gives its numbers
        com, vel, acc, omega, domega = segment_derivatives(self.body, rots, origins, rate,
                                                           self.cutoff_hz)
        motion_segs = tuple(SegmentMotion(
            name=sm.name, parent=sm.parent, kind=sm.kind, mass_kg=sm.mass_kg,
            inertia_local=sm.inertia_local, rotation=rots[sm.name], com=com[sm.name],
            com_velocity=vel[sm.name], com_acceleration=acc[sm.name],
            angular_velocity=omega[sm.name], angular_acceleration=domega[sm.name],
            joint_name=_JOINT_OF.get(sm.name), joint_centre=origins[sm.name]) for sm in segs)
        pts = self.foot_points()
        feet = {s: FootContactPoints(s, foot_segment(s), pts[s]) for s in SIDES}
        return BodyMotion(self.time, rate, motion_segs, feet, tuple(self.notes))

    def coordinates(self) -> dict[str, np.ndarray]:
        """OpenSim-named coordinates (degrees; pelvis_t* m in OpenSim's ground axes)."""
        return opensim_coordinates(self.skeleton, self.q, None)

    def virtual_markers(self) -> dict[str, np.ndarray]:
        """label -> ``(n, 3)`` m, canonical axes: the attached markers moved by the skeleton."""
        rots, origins = self.poses
        return {lab: origins[seg] + np.einsum("nij,j->ni", rots[seg], loc)
                for lab, (seg, loc) in self.markers.items()}

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_analysis(cls, result, capture: Capture | None = None, *,
                      structure: int | None = None) -> Motion:
        """The motion of an :class:`~gaitlab.analysis.analyze.AnalysisResult`.

        capture: the analysed capture; its markers become the motion's virtual markers.
        structure: 26 or 38 to take the analysis's reconstruction in that structure (the
        analysis reconstructs both; default its requested one), its body model built on
        that skeleton for the same subject.
        Frames where the pelvis or a leg is not reconstructed are left out at the ends
        and interpolated inside (said in the notes); other undefined dofs (an arm the
        markers lose) are interpolated.

        The floor: the lab's origin plane when the feet's lowest landmarks rest less
        than 8 cm above it (every lab puts its floor there), else the landmarks' plane.
        """
        ja = result.angles
        body = result.body
        if structure is not None and structure != ja.skeleton.structure:
            if structure not in (26, 38):
                raise ParameterError("structure", structure, "26 or 38")
            ja = result.other_angles
            heel = {seg: pts["heel"] for seg, pts in ja.skeleton.end_points.items()
                    if "heel" in pts and np.isfinite(pts["heel"]).all()}
            body = build_body_model(ja.skeleton, result.body.subject, heel)
        q = np.array(ja.q, dtype=float)
        time = np.asarray(result.time, dtype=float)
        notes: list[str] = []
        q, keep, fill_notes = _fill_q(ja.skeleton, q)
        notes.extend(fill_notes)
        time = time[keep]
        markers = {}
        if capture is not None and capture.markers is not None and capture.lab_frame:
            pos = capture.canonical_markers().positions[keep]
            labels = list(capture.markers.labels)
            # Landmarks the static trial calibrated (medial knee and ankle markers that a
            # walking trial lacks) become virtual markers too, under the marker set's
            # name for them, so the virtual capture can be analysed again.
            cs, ms = result.centres, result.markerset
            extra = [lm for lm in cs.calibrated if lm in ms.landmarks and lm in cs.landmarks
                     and ms.landmarks[lm] and ms.landmarks[lm][0] not in labels]
            if extra:
                pos = np.concatenate([pos, np.stack([cs.landmarks[lm][keep] for lm in extra],
                                                    axis=1)], axis=1)
                labels += [ms.landmarks[lm][0] for lm in extra]
            rots, origins = ja.skeleton.forward_kinematics(q)
            markers = attach_markers(labels, pos, rots, origins)
        provisional = cls(time, float(result.rate_hz), ja.skeleton, q, body, 0.0,
                          np.zeros(3), {s: {} for s in SIDES},
                          capture.lab_frame if capture is not None else None,
                          result.source, markers, (), tuple(notes), 1.0,
                          getattr(result.settings, "cutoff_hz", None))
        support = detect_support(provisional.body_motion())
        pts = provisional.foot_points()
        ground_z = 0.0 if -0.01 <= support.floor_z <= _LAB_FLOOR_MAX_M else support.floor_z
        heights = _contact_heights(pts, support, ground_z)
        gv = _flat_ground_velocity(pts, support, heights, ground_z, result.rate_hz)
        if gv is None:
            gv = np.array(support.ground_velocity, dtype=float)
            notes.append("ground velocity from the support detection (no flat foot found)")
        return replace(provisional, ground_z=float(ground_z), ground_velocity=gv,
                       contact_heights=heights)


# --------------------------------------------------------------------------- helpers
def foot_points(skeleton: Skeleton, poses) -> dict[str, dict[str, np.ndarray]]:
    """Heel, toe and ankle of each foot from segment poses (see :meth:`Motion.foot_points`)."""
    rots, origins = poses
    out: dict[str, dict[str, np.ndarray]] = {}
    for side in SIDES:
        seg = foot_segment(side)
        own = skeleton.end_points.get(seg, {})
        pts = {"ankle": origins[seg]}
        for name, key in (("heel", "heel"), ("toe", f"toe_{side[0]}")):
            if key in own and np.isfinite(own[key]).all():
                pts[name] = origins[seg] + np.einsum("nij,j->ni", rots[seg], own[key])
        out[side] = pts
    return out


def _fill_q(skeleton: Skeleton, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Crop frames without pelvis and legs at the ends, interpolate every gap inside."""
    notes: list[str] = []
    n = q.shape[0]
    legs = [i for i, c in enumerate(skeleton.coordinates)
            if c.startswith(("root.", "hip_", "knee_", "ankle_"))]
    ok = np.isfinite(q[:, legs]).all(axis=1)
    if not ok.any():
        raise ParameterError("motion", "no frame with the pelvis and both legs",
                             "a motion whose legs are reconstructed")
    first, last = int(np.argmax(ok)), int(n - np.argmax(ok[::-1]))
    keep = np.zeros(n, dtype=bool)
    keep[first:last] = True
    if first > 0 or last < n:
        notes.append(f"frames {first}-{last - 1} kept of 0-{n - 1} (pelvis and legs "
                     "reconstructed there)")
    q = q[keep].copy()
    idx = np.arange(q.shape[0])
    for j, name in enumerate(skeleton.coordinates):
        bad = ~np.isfinite(q[:, j])
        if bad.any():
            good = ~bad
            q[bad, j] = np.interp(idx[bad], idx[good], q[good, j]) if good.any() else 0.0
            notes.append(f"{name}: {int(bad.sum())} undefined frames interpolated")
    return q, keep, notes


def _contact_heights(pts, support: SupportPhases, ground_z: float) -> dict[str, dict[str, float]]:
    """Each landmark's resting height above the floor: 5th percentile over its foot's
    contact frames (the same rule the support detection uses over the whole trial)."""
    out: dict[str, dict[str, float]] = {}
    for side in SIDES:
        c = support.contact[side]
        out[side] = {}
        for k, p in pts[side].items():
            z = p[c, 2] if c.any() else p[:, 2]
            z = z[np.isfinite(z)]
            if z.size:
                out[side][k] = float(np.percentile(z, 5.0) - ground_z)
    return out


def flat_foot_frames(pts: dict[str, np.ndarray], contact: np.ndarray,
                     heights: dict[str, float], ground_z: float,
                     tolerance_m: float = FLAT_TOLERANCE_M) -> np.ndarray:
    """Frames where a foot is flat: in contact with its heel (the ankle when the marker set
    shows no heel) and toe within ``tolerance_m`` of their contact heights."""
    flat = np.asarray(contact, dtype=bool).copy()
    rear = "heel" if "heel" in pts and "heel" in heights else "ankle"
    for k in (rear, "toe"):
        if k not in pts or k not in heights:
            return np.zeros_like(flat)
        with np.errstate(invalid="ignore"):
            flat &= pts[k][:, 2] - ground_z - heights[k] < tolerance_m
    return flat


def _flat_ground_velocity(pts, support, heights, ground_z, rate) -> np.ndarray | None:
    """The ground's horizontal velocity: the median velocity of the flat feet's ankles."""
    vs = []
    for side in SIDES:
        flat = flat_foot_frames(pts[side], support.contact[side], heights[side], ground_z)
        if flat.sum() < 3:
            continue
        v = derivatives.derivative(pts[side]["ankle"], rate)
        for a, b in zip(*runs(flat), strict=True):
            if b - a >= 3:
                vs.append(v[a:b, :2])
    if not vs:
        return None
    gv = np.zeros(3)
    gv[:2] = np.median(np.concatenate(vs), axis=0)
    return gv


def attach_markers(labels, positions: np.ndarray, rots: dict[str, np.ndarray],
                   origins: dict[str, np.ndarray], min_seen: float = 0.5
                   ) -> dict[str, tuple[str, np.ndarray]]:
    """Attach each marker to the segment it moves with most rigidly.

    positions ``(n, M, 3)`` canonical; for every marker seen in at least ``min_seen`` of
    the frames and every segment, its coordinates in the segment's axes; the segment with
    the smallest mean deviation from their mean wins.  Returns label -> (segment, mean
    local position ``(3,)`` m).
    """
    out: dict[str, tuple[str, np.ndarray]] = {}
    segs = list(rots)
    r = np.stack([rots[s] for s in segs])  # (S, n, 3, 3)
    o = np.stack([origins[s] for s in segs])  # (S, n, 3)
    for m, label in enumerate(labels):
        p = positions[:, m, :]
        seen = np.isfinite(p).all(axis=1)
        if seen.mean() < min_seen or seen.sum() < 3:
            continue
        loc = np.einsum("snji,snj->sni", r[:, seen], p[seen][None] - o[:, seen])
        mean = loc.mean(axis=1)
        spread = np.linalg.norm(loc - mean[:, None], axis=2).mean(axis=1)
        best = int(np.argmin(spread))
        out[str(label)] = (segs[best], mean[best])
    return out
