"""An OpenSim model's joints located in the lab, frame by frame, from the markers.

A scaled OpenSim model (:mod:`gaitlab.model.opensim_model`) says where each joint sits
on its parent body and how the child moves about it: its CustomJoint's rotation axes
and the translations its coordinates drive (the gait2354 knee's tibia slides 1.3 cm
per radian of flexion).  To take those joint definitions for measured motion, the
joint's parent body is placed in the lab -- by the model's inverse kinematics
(:func:`gaitlab.model.opensim_ik.pose_model`, the bodies held together by the joints),
or alone by the least-squares rigid fit of its own markers to the same-named measured
ones (:func:`fit_bodies`, Horn's fit of
:func:`gaitlab.model.joint_centres.rigid_fit_many`; three markers seen at least) --
and the joint's spatial transform is evaluated there at the coordinates' values.

For every coordinate ``q`` of a joint this gives, per frame and in lab axes, the
angular velocity of the child relative to the parent per unit ``dq/dt`` (the rotation
axes it drives, scaled by their functions' derivatives) and the velocity of the joint
point -- the child frame's origin -- relative to the parent per unit ``dq/dt``
(``dp/dq`` of the translations, in the parent frame): the two columns of the joint's
Jacobian that turn a joint wrench into the generalized force of ``q``
(:func:`generalized_force`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from gaitlab.capture.model import Markers
from gaitlab.model.joint_centres import rigid_fit_many
from gaitlab.model.opensim_model import OsimJoint, OsimModel, axis_rotation

__all__ = ["BodyPose", "JointGeometry", "fit_bodies", "axis_rotations", "child_pose",
           "locate_joint", "generalized_force"]

#: Fewest model markers seen on a body for its rigid fit.
MIN_MARKERS = 3


@dataclass(frozen=True, eq=False)
class BodyPose:
    """A model body in the lab: ``lab = rotation @ local + origin`` per frame.

    rotation ``(n, 3, 3)`` (columns: the body's x, y, z in lab axes), origin ``(n, 3)`` m;
    NaN where fewer than three of its markers are seen.  markers: the markers fitted;
    rms_m ``(n,)``: their root-mean-square distance to the fitted model markers, m.
    """

    body: str
    rotation: np.ndarray
    origin: np.ndarray
    markers: tuple[str, ...]
    rms_m: np.ndarray


@dataclass(frozen=True, eq=False)
class JointGeometry:
    """One model joint located in the lab (see the module).

    point ``(n, 3)`` m: the joint point, the child frame's origin; angular / linear:
    coordinate -> ``(n, 3)``, the child's angular velocity (rad/s per unit dq/dt) and the
    joint point's velocity (m/s per unit dq/dt) relative to the parent, lab axes; child:
    the child body's pose the transform gives at these coordinates.
    """

    joint: str
    parent_body: str
    point: np.ndarray
    angular: dict[str, np.ndarray]
    linear: dict[str, np.ndarray]
    child: BodyPose | None = None


def fit_bodies(model: OsimModel, markers: Markers, bodies: tuple[str, ...] | list[str]
               ) -> dict[str, BodyPose]:
    """The bodies of ``model`` that can be placed on ``markers`` (positions in m, any
    lab axes), by one rigid fit each of the model's markers (body axes) on the measured
    ones of the same label; a body with fewer than :data:`MIN_MARKERS` labels in common
    is left out of the result."""
    jobs = []
    for body in dict.fromkeys(bodies):
        local = {k: v for k, v in model.body_markers(body).items() if k in markers.labels}
        if len(local) < MIN_MARKERS:
            continue
        names = tuple(local)
        obs = markers.positions[:, [markers.index(k) for k in names], :]
        jobs.append((body, names, np.stack([local[k] for k in names]), obs))
    fits = rigid_fit_many([(loc, obs) for _, _, loc, obs in jobs])
    out: dict[str, BodyPose] = {}
    for (body, names, loc, obs), (r, t) in zip(jobs, fits, strict=True):
        fitted = np.einsum("nij,mj->nmi", r, loc) + t[:, None, :]
        d2 = np.sum((fitted - obs) ** 2, axis=2)
        seen = np.isfinite(d2)
        count = seen.sum(axis=1)
        rms = np.sqrt(np.where(seen, d2, 0.0).sum(axis=1) / np.maximum(count, 1))
        rms[count == 0] = np.nan  # (unfitted frames)
        out[body] = BodyPose(body, r, t, names, rms)
    return out


def axis_rotations(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotations ``(n, 3, 3)`` by ``angle (n,)`` rad about the unit ``axis`` (Rodrigues)."""
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    c, s = np.cos(angle)[:, None, None], np.sin(angle)[:, None, None]
    return c * np.eye(3) + s * k + (1.0 - c) * np.outer(axis, axis)


def _axis_value(ax, q: Mapping[str, np.ndarray], n: int) -> np.ndarray:
    """A transform axis' function at the coordinates, ``(n,)``."""
    if ax.coordinates:
        return np.asarray(ax.function.value_at(q[ax.coordinates[0]]), dtype=float)
    return np.full(n, ax.constant)


def child_pose(joint: OsimJoint, parent_rotation: np.ndarray, parent_origin: np.ndarray,
               q: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The child body's rotation ``(n, 3, 3)`` and origin ``(n, 3)`` the joint's
    transform gives on a parent body at ``parent_rotation``, ``parent_origin`` (see
    :func:`locate_joint`); only the pose, for the inverse kinematics' many evaluations
    (constant axes turned or moved once, not per frame)."""
    r_f = parent_rotation @ joint.parent.rotation
    turned = r_f
    p = np.zeros(3)
    for ax in joint.axes:
        value = ax.constant
        if ax.kind == "rotation":
            if value is None:
                turned = turned @ axis_rotations(ax.axis, ax.function.value_at(
                    q[ax.coordinates[0]]))
            elif value != 0.0:
                turned = turned @ axis_rotation(ax.axis, value)
        else:
            if value is None:
                p = p + ax.function.value_at(q[ax.coordinates[0]])[:, None] * ax.axis
            elif value != 0.0:
                p = p + value * ax.axis
    point = parent_rotation @ joint.parent.translation + parent_origin
    point = point + (r_f @ p if p.ndim == 1 else (r_f @ p[:, :, None])[:, :, 0])
    r_child = turned @ joint.child.rotation.T
    return r_child, point - r_child @ joint.child.translation


def locate_joint(joint: OsimJoint, parent: BodyPose, q: Mapping[str, np.ndarray]
                 ) -> JointGeometry:
    """The geometry of a CustomJoint (see the module) on its fitted parent body.

    q: coordinate -> ``(n,)`` value (rad, or m for a translation coordinate), every
    coordinate the joint's transform uses.  The parent frame ``F`` is the parent offset
    frame on the fitted body; the rotations are body-fixed, applied in order (each axis
    in the frame the rotations before it turned), the translations are along axes of
    ``F`` -- OpenSim's CustomJoint, whose child frame origin is
    ``O_F + R_F sum_k f_k(q) t_k``.
    """
    if parent.body != joint.parent.body:
        raise ValueError(f"joint {joint.name}: parent pose of {parent.body}, "
                         f"expected {joint.parent.body}")
    n = parent.rotation.shape[0]
    r_f = parent.rotation @ joint.parent.rotation
    o_f = np.einsum("nij,j->ni", parent.rotation, joint.parent.translation) + parent.origin
    angular = {c: np.zeros((n, 3)) for c in joint.coordinates}
    dp = {c: np.zeros((n, 3)) for c in joint.coordinates}
    p = np.zeros((n, 3))  # translation in F
    turned = r_f
    for ax in joint.axes:
        value = _axis_value(ax, q, n)
        if ax.kind == "rotation":
            lab_axis = turned @ ax.axis
            for c in ax.coordinates:
                angular[c] += ax.function.derivative(q[c])[:, None] * lab_axis
            turned = turned @ axis_rotations(ax.axis, value)
        else:
            p += value[:, None] * ax.axis
            for c in ax.coordinates:
                dp[c] += ax.function.derivative(q[c])[:, None] * ax.axis
    point = o_f + np.einsum("nij,nj->ni", r_f, p)
    linear = {c: np.einsum("nij,nj->ni", r_f, v) for c, v in dp.items()}
    # the child body: its offset frame is the turned frame at the joint point
    r_child = turned @ joint.child.rotation.T
    origin = point - np.einsum("nij,j->ni", r_child, joint.child.translation)
    child = BodyPose(joint.child.body, r_child, origin, (), np.full(n, np.nan))
    return JointGeometry(joint.name, parent.body, point, angular, linear, child)


def generalized_force(geometry: JointGeometry, coordinate: str, centre: np.ndarray,
                      force: np.ndarray, torque: np.ndarray) -> np.ndarray:
    """The generalized force ``(n,)`` (N·m, or N for a translation coordinate) of one
    coordinate of a located joint, for the wrench the parent exerts on the child:
    ``force`` (N) and ``torque`` (N·m) about ``centre`` (m), ``(n, 3)`` lab axes.

    The power the wrench gives the child per unit ``dq/dt``: its torque about the joint
    point on the angular column plus its force on the joint point's velocity column,
    ``Q = (tau + (c - p) x F) . w_q + F . v_q``.
    """
    torque_p = torque + np.cross(centre - geometry.point, force)
    return (np.einsum("ni,ni->n", torque_p, geometry.angular[coordinate])
            + np.einsum("ni,ni->n", force, geometry.linear[coordinate]))
