"""Every coordinate of an OpenSim model at a fitted pose (what OpenSim's IK writes).

The inverse kinematics (:mod:`gaitlab.model.opensim_ik`) moves the root body freely (a
rotation and an origin in the lab) and solves the coordinates of the joints below it;
OpenSim's IK output names the root joint's own coordinates instead (gait2354's
pelvis_tilt ... pelvis_tz of ground_pelvis).  Here they are recovered from the root
body's placed pose: per frame, the root joint's coordinates whose transform puts the
root body there.  A root joint of three orthogonal rotation axes and translations,
each driven by a coordinate of its own through a linear function (gait2354's
ground_pelvis, most OpenSim models' root) is inverted in closed form: the rotation's
Tait-Bryan angles about those axes (the first and last brought to within half a turn of
``initial``), the translations by a linear solve.  Any other root joint, or a closed
form that does not reproduce the pose to 1e-9, is solved by Gauss-Newton on the pose's
difference (the rotation's rotation vector, rad, and the origin's difference, m;
finite-difference Jacobian), vectorised over frames (~90 ms per 1000 frames, the
closed form ~3 ms).  The ground sits in the markers' canonical lab axes as
:data:`gaitlab.model.skeleton.OPENSIM_GROUND` says (OpenSim's ground: x forwards, y up,
z right; origin the lab's), as everywhere the model is placed.

Coordinates in the model's units (rad, m).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from gaitlab.errors import ModelReadError
from gaitlab.model.opensim_ik import ModelPose
from gaitlab.model.opensim_joints import child_pose
from gaitlab.model.opensim_model import (
    GROUND,
    LinearFunction,
    MultiplierFunction,
    OsimJoint,
    OsimModel,
)
from gaitlab.model.skeleton import OPENSIM_GROUND

__all__ = ["model_coordinates", "is_rotational"]

_STEP = 1e-7  # finite-difference step of the Jacobian (rad, m)
_TOLERANCE = 1e-12  # largest step of a converged frame (rad, m)


def is_rotational(model: OsimModel, name: str) -> bool:
    """Whether coordinate ``name`` is an angle (it turns a rotation axis of its joint;
    OpenSim's motion type) rather than a translation (m)."""
    joint = model.joints[model.coordinates[name].joint]
    axes = [ax for ax in joint.axes if name in ax.coordinates]
    return not axes or any(ax.kind == "rotation" for ax in axes)


def _rotation_vector(m: np.ndarray) -> np.ndarray:
    """The rotation vectors ``(n, 3)`` (axis times angle, rad) of rotations ``m``."""
    v = 0.5 * np.stack([m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0],
                        m[:, 1, 0] - m[:, 0, 1]], axis=1)
    s = np.linalg.norm(v, axis=1)
    angle = np.arctan2(s, 0.5 * (np.trace(m, axis1=1, axis2=2) - 1.0))
    scale = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 1.0)
    return v * scale[:, None]


def _linear(function) -> tuple[float, float] | None:
    """(slope, intercept) of a linear axis function (times its multipliers), else None."""
    scale = 1.0
    while isinstance(function, MultiplierFunction):
        scale *= function.scale
        function = function.function
    if isinstance(function, LinearFunction) and function.slope * scale != 0.0:
        return function.slope * scale, function.intercept * scale
    return None


def _closed_form(model: OsimModel, joint: OsimJoint, rot: np.ndarray, origin: np.ndarray,
                 start: Mapping[str, np.ndarray]) -> dict[str, np.ndarray] | None:
    """The root joint inverted in closed form (see the module), None when it is not of
    that kind.  ``rot``, ``origin``: the placed frames only; ``start``: the coordinates'
    start values there."""
    driven = [ax for ax in joint.axes if ax.coordinates]
    names = [ax.coordinates[0] for ax in driven]
    lines = [_linear(ax.function) for ax in driven]
    turns = [ax for ax in driven if ax.kind == "rotation"]
    if (len(set(names)) != len(names) or set(names) != set(joint.coordinates)
            or any(v is None for v in lines) or len(turns) != 3
            or any(model.coordinates[c].locked for c in names)
            or any(ax.kind == "rotation" and ax.constant not in (None, 0.0)
                   for ax in joint.axes)):
        return None
    e = np.stack([ax.axis for ax in turns], axis=1)
    if np.abs(e.T @ e - np.eye(3)).max() > 1e-12:
        return None
    third = 1.0
    if np.linalg.det(e) < 0:  # (about -u3 by -angle: a right-handed frame)
        e = e * np.array([1.0, 1.0, -1.0])
        third = -1.0
    a = OPENSIM_GROUND @ joint.parent.rotation
    # rot = a @ turns(angles) @ child.rotation.T; in the axes' frame: rx @ ry @ rz
    m = np.einsum("ji,njk,kl->nil", a @ e, rot, joint.child.rotation @ e)
    angles = [np.arctan2(-m[:, 1, 2], m[:, 2, 2]),
              np.arcsin(np.clip(m[:, 0, 2], -1.0, 1.0)),
              third * np.arctan2(-m[:, 0, 1], m[:, 0, 0])]
    out = {}
    line = dict(zip(names, lines, strict=True))
    for k, (ax, angle) in enumerate(zip(turns, angles, strict=True)):
        c = ax.coordinates[0]
        slope, intercept = line[c]
        if k != 1:  # (the middle one's range: a half turn; the others' a whole one)
            near = slope * start[c] + intercept
            angle = angle + 2 * np.pi * np.round((near - angle) / (2 * np.pi))
        out[c] = (angle - intercept) / slope
    # origin = a @ p + (the child frame's offset): p along the translation axes
    p = (origin + np.einsum("nij,j->ni", rot, joint.child.translation)
         - OPENSIM_GROUND @ joint.parent.translation) @ a
    shifts = [ax for ax in joint.axes if ax.kind != "rotation"]
    for ax in shifts:
        if not ax.coordinates:
            p = p - ax.constant * ax.axis
    moving = [ax for ax in shifts if ax.coordinates]
    if moving:
        d = np.stack([ax.axis for ax in moving], axis=1)
        for ax in moving:
            p = p - line[ax.coordinates[0]][1] * ax.axis
        y = p @ np.linalg.pinv(d).T
        for k, ax in enumerate(moving):
            out[ax.coordinates[0]] = y[:, k] / line[ax.coordinates[0]][0]
    return out


def _root_coordinates(model: OsimModel, joint: OsimJoint, rot: np.ndarray,
                      origin: np.ndarray, initial: Mapping[str, np.ndarray],
                      iterations: int) -> dict[str, np.ndarray]:
    """The root ``joint``'s coordinates putting its child at ``rot``, ``origin``."""
    n = rot.shape[0]
    good = np.isfinite(rot).all(axis=(1, 2)) & np.isfinite(origin).all(axis=1)
    k = int(good.sum())
    ground = np.repeat(OPENSIM_GROUND[None], k, axis=0)
    zero = np.zeros((k, 3))
    target_t = np.transpose(rot[good], (0, 2, 1))
    target_o = origin[good]
    q: dict[str, np.ndarray] = {}
    for c in joint.coordinates:
        v = initial.get(c)
        v = (np.full(n, model.coordinates[c].default) if v is None
             else np.asarray(v, float))
        v = np.where(np.isfinite(v), v, model.coordinates[c].default)[good]
        q[c] = v.copy()
    free = [c for c in joint.coordinates if not model.coordinates[c].locked]

    def residual(values):
        r, o = child_pose(joint, ground, zero, values)
        return np.concatenate([_rotation_vector(target_t @ r), o - target_o], axis=1)

    closed = _closed_form(model, joint, rot[good], target_o, q) if k else None
    if closed is not None:
        if np.abs(residual(closed)).max() <= 1e-9:
            iterations = 0  # (exact: nothing left to iterate)
        q = closed
    for _ in range(iterations if free and k else 0):
        r0 = residual(q)
        jac = np.empty((k, 6, len(free)))
        for i, c in enumerate(free):
            jac[:, :, i] = (residual({**q, c: q[c] + _STEP}) - r0) / _STEP
        jtj = np.einsum("nri,nrj->nij", jac, jac) + 1e-12 * np.eye(len(free))
        step = np.linalg.solve(jtj, -np.einsum("nri,nr->ni", jac, r0)[:, :, None])[:, :, 0]
        for i, c in enumerate(free):
            q[c] = q[c] + step[:, i]
        if np.abs(step).max() < _TOLERANCE:
            break
    out = {}
    for c in joint.coordinates:
        v = np.full(n, np.nan)
        v[good] = q[c]
        out[c] = v
    return out


def model_coordinates(model: OsimModel, pose: ModelPose,
                      initial: Mapping[str, np.ndarray] | None = None, *,
                      iterations: int = 30) -> dict[str, np.ndarray]:
    """Every coordinate of ``model`` at ``pose``, in the model's order, ``(n,)`` each
    (rad, m; NaN where the root is not placed): the root joint's recovered from the
    root body's pose (see the module; started from ``initial``, coordinate -> ``(n,)``,
    else the defaults), the others the pose's (those it does not move: their
    defaults)."""
    roots = [j for j in model.joints.values()
             if j.parent.body == GROUND and j.child.body == pose.root]
    if len(roots) != 1:
        raise ModelReadError(model.path, f"no single joint between the ground and the "
                             f"root body {pose.root}")
    body = pose.bodies[pose.root]
    root = _root_coordinates(model, roots[0], body.rotation, body.origin, initial or {},
                             iterations)
    n = body.rotation.shape[0]
    bad = ~np.isfinite(body.rotation).all(axis=(1, 2))
    out = {}
    for c, coord in model.coordinates.items():
        if c in root:
            out[c] = root[c]
        elif c in pose.coordinates:
            out[c] = np.asarray(pose.coordinates[c], float)
        else:
            out[c] = np.where(bad, np.nan, np.full(n, coord.default))
    return out
