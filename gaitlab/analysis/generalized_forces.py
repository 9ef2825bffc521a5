"""Joint loads as generalized forces: one value per OpenSim coordinate.

A joint coordinate ``q_k`` turns its child about an axis ``e_k`` (lab axes, through the
joint centre); the generalized force of ``q_k`` is the power it receives per unit of
``dq_k/dt``, i.e. ``Q_k = tau . e_k`` with ``tau`` the torque the parent exerts on the
child at the joint centre (:class:`gaitlab.dynamics.newton_euler.JointLoad`).  For a
spherical joint the three axes are those of its body-fixed Z-X-Y sequence -- the rest
frame's z, then the x axis once turned by the first angle, then the child's y axis --
so ``Q = J^T tau`` with ``J`` the joint's (non-orthogonal) angular-velocity Jacobian, the
quantity OpenSim's InverseDynamicsTool reports, and *not* the torque's component on a
lab or segment axis.  The axes are the skeleton's own DH joint axes
(:class:`gaitlab.model.skeleton.Skeleton`), so the values are consistent with the
angles written to ``joint_angles.mot``: a coordinate whose OpenSim sign is mirrored
(left adduction and rotation) has its generalized force mirrored too.

The root (the pelvis' free joint): ``pelvis_t{x,y,z}_force`` are the residual force
along OpenSim's ground axes (x forwards, y up, z right), ``pelvis_{tilt,list,rotation}_moment``
the residual moment about the pelvis origin on the root's three rotation axes.

A joint that rides (fixed in the skeleton, no coordinates) still transmits a torque: its
OpenSim coordinates read zero, and their generalized forces are the torque on the axes
those coordinates would have at zero angles (the parent's rest frame z, x, y).
"""

from __future__ import annotations

import math
import weakref

import numpy as np
from numba import njit

from gaitlab.dynamics.body_motion import float_tuple
from gaitlab.dynamics.newton_euler import JointLoads
from gaitlab.model._soa import rows_times
from gaitlab.model.skeleton import OPENSIM_GROUND, TOPOLOGY, Skeleton, kk_transform

__all__ = ["dof_axes", "generalized_forces", "ROOT_COLUMNS", "column_name"]

#: The root's generalized forces, in OpenSim's order.
ROOT_COLUMNS = ("pelvis_tilt_moment", "pelvis_list_moment", "pelvis_rotation_moment",
                "pelvis_tx_force", "pelvis_ty_force", "pelvis_tz_force")


def column_name(coordinate: str) -> str:
    """OpenSim's name of a coordinate's generalized force (``<coordinate>_moment``)."""
    if coordinate in ("pelvis_tx", "pelvis_ty", "pelvis_tz"):
        return f"{coordinate}_force"
    return f"{coordinate}_moment"


def dof_axes(skeleton: Skeleton, q: np.ndarray) -> dict[str, np.ndarray]:
    """The lab-axis direction ``(n, 3)`` of every DH joint variable of ``skeleton``.

    Revolute variables: the rotation axis; prismatic: the translation axis.  Keys are the
    skeleton's coordinate names (``hip_r.rz``, ``root.tx``...).  The DH frames are chained
    as :meth:`Skeleton.forward_kinematics` does (each frame's constant rotation from the
    skeleton's cache, then the turn about its own z by its variable); the variable of a
    frame turns about, or slides along, its own z.  One compiled loop over the frames
    (:func:`_axes_kernel`): in numpy each DH frame cost a dozen calls, ~1 ms a capture
    however short, and ~200 MB of rotations on a 10-minute one.
    """
    out, names = _axes_array(skeleton, q)
    return {name: out[k] for k, name in enumerate(names)}


def _axes_array(skeleton: Skeleton, q: np.ndarray) -> tuple[np.ndarray, tuple[str, ...]]:
    """:func:`dof_axes` as one ``(coordinates, n, 3)`` array and the coordinate names."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    constant, antecedent, coordinate, revolute, slot, names = _plan(skeleton)
    out = np.empty((len(names), q.shape[0], 3))
    _axes_kernel(constant, antecedent, coordinate, revolute, slot,
                 np.ascontiguousarray(q), out)
    return out, names


_PLANS: dict[int, tuple] = {}


def _plan(skeleton: Skeleton) -> tuple:
    """The DH chain as the kernel's arrays, built once per skeleton (held while it lives)."""
    key = id(skeleton)
    held = _PLANS.get(key)
    if held is not None and held[0]() is skeleton:
        return held[1]
    frames = skeleton.frames
    constant = np.ascontiguousarray(np.stack(_constant_rotations(skeleton)), dtype=float)
    antecedent = np.array([f.antecedent for f in frames], dtype=np.int64)
    coordinate = np.array([-1 if f.coordinate is None else f.coordinate for f in frames],
                          dtype=np.int64)
    revolute = np.array([f.coordinate is not None and f.sigma == 0 for f in frames])
    slot = np.cumsum(coordinate >= 0) - 1
    slot[coordinate < 0] = -1
    names = tuple(skeleton.coordinates[f.coordinate] for f in frames
                  if f.coordinate is not None)
    plan = (constant, antecedent, coordinate, revolute, slot, names)
    try:
        ref = weakref.ref(skeleton, lambda _, k=key: _PLANS.pop(k, None))
    except TypeError:  # not weak-referenceable: not cached
        return plan
    _PLANS[key] = (ref, plan)
    return plan


@njit(cache=True, error_model="numpy")
def _axes_kernel(constant, antecedent, coordinate, revolute, slot, q, out):  # pragma: no cover
    """Per frame of the capture: every DH frame's world rotation
    ``R = R_antecedent @ constant`` (then turned about its z by its variable when it is
    revolute); the z column of each variable's frame goes to ``out[slot]``."""
    nf = constant.shape[0]
    r = np.empty((nf, 3, 3))
    for t in range(q.shape[0]):
        for k in range(nf):
            a = antecedent[k]
            if a < 0:
                for i in range(3):
                    for j in range(3):
                        r[k, i, j] = constant[k, i, j]
            else:
                for i in range(3):
                    for j in range(3):
                        r[k, i, j] = (r[a, i, 0] * constant[k, 0, j]
                                      + r[a, i, 1] * constant[k, 1, j]
                                      + r[a, i, 2] * constant[k, 2, j])
            if revolute[k]:
                v = q[t, coordinate[k]]
                c = math.cos(v)
                s = math.sin(v)
                for i in range(3):
                    x = r[k, i, 0]
                    y = r[k, i, 1]
                    r[k, i, 0] = c * x + s * y
                    r[k, i, 1] = c * y - s * x
            if slot[k] >= 0:
                for i in range(3):
                    out[slot[k], t, i] = r[k, i, 2]


def _constant_rotations(skeleton: Skeleton) -> list[np.ndarray]:
    """Each DH frame's constant rotation (the skeleton's cached ones when it has them)."""
    parts = getattr(skeleton, "_constant_parts", None)
    if parts is not None and len(parts) == len(skeleton.frames):
        return [r0 for r0, _ in parts]
    return [kk_transform(f.gamma, f.b, f.alpha, f.d, f.theta, f.r)[:3, :3]
            for f in skeleton.frames]


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("ni,ni->n", a, b)


@njit(cache=True, error_model="numpy")
def _dots_kernel(taus, tau_index, axes, axis_index, sign):  # pragma: no cover - compiled
    """Column ``c``: ``sign[c] * (taus[tau_index[c]] . axes[axis_index[c]])`` per frame,
    ``(columns, n)`` (the sums of products in the order ``_dot``'s einsum adds them)."""
    m = tau_index.shape[0]
    n = axes.shape[1]
    out = np.empty((m, n))
    for c in range(m):
        tau = taus[tau_index[c]]
        ax = axes[axis_index[c]]
        sg = sign[c]
        for t in range(n):
            # einsum's order for three terms: (first + third) + second
            out[c, t] = sg * ((tau[t, 0] * ax[t, 0] + tau[t, 2] * ax[t, 2])
                              + tau[t, 1] * ax[t, 1])
    return out


def generalized_forces(
    skeleton: Skeleton,
    q: np.ndarray,
    loads: JointLoads,
    segment_rotation: dict[str, np.ndarray],
    axes: dict[str, np.ndarray] | None = None,
) -> dict[str, np.ndarray]:
    """OpenSim-named generalized forces ``name -> (n,)`` (N·m, root translations N).

    skeleton, q: the skeleton and its DH joint variables (as in
    :class:`gaitlab.kinematics.joint_angles.JointAngles`); loads: the joint loads of the
    same frames; segment_rotation: segment -> ``(n, 3, 3)`` (for riding joints' axes).
    Columns: the root's six (:data:`ROOT_COLUMNS`), then every joint coordinate the
    skeleton's structure defines, in topology order.  The axes are always those of
    ``q`` (``axes`` is not used); every torque-on-axis product is one compiled pass
    (:func:`_dots_kernel`).
    """
    ax, _ = _axes_array(skeleton, q)
    columns, tau_names, tau_index, axis_index, sign = _columns_plan(skeleton, tuple(loads.joints))
    res_f = loads.residual_force
    taus = [loads.residual_moment] + [loads.joints[j].torque for j in tau_names]
    dots = _dots_kernel(float_tuple(taus), tau_index, ax, axis_index, sign)
    ground = rows_times(res_f, OPENSIM_GROUND)  # components along OpenSim's ground x, y, z
    out: dict[str, np.ndarray] = {}
    for name, kind, arg in columns:
        if kind == "dot":
            out[name] = dots[arg]
        elif kind == "ground":
            out[name] = ground[:, arg]
        else:
            # Riding: the coordinates are zero, their axes the parent's rest frame z, x, y.
            joint_name, parent_name, rest_m, col, sg = arg
            parent = segment_rotation[parent_name]
            rest = rows_times(parent.reshape(-1, 3), rest_m).reshape(parent.shape)
            out[name] = sg * _dot(loads.joints[joint_name].torque, rest[:, :, col])
    return out


_COLUMN_PLANS: dict[tuple, tuple] = {}


def _columns_plan(skeleton: Skeleton, joint_names: tuple[str, ...]) -> tuple:
    """What :func:`generalized_forces` computes for loads with these joints, built once
    per skeleton and joint set: the columns in order, each ``(name, "dot", row of the
    kernel's output)``, ``(name, "ground", component)`` or ``(name, "riding", (joint,
    parent, rest rotation, column, sign))``; the joints whose torques are dotted (after
    the residual moment, torque 0); and the kernel's torque index, axis slot and sign
    per dot product."""
    key = (id(skeleton), joint_names)
    held = _COLUMN_PLANS.get(key)
    if held is not None and held[0]() is skeleton:
        return held[1]
    names = _plan(skeleton)[5]
    slot = {name: k for k, name in enumerate(names)}
    present = set(joint_names)
    columns: list[tuple[str, str, object]] = []
    tau_names: list[str] = []
    jobs: list[tuple[int, int, float]] = []
    for name, coord in zip(ROOT_COLUMNS[:3], ("root.rz", "root.rx", "root.ry"), strict=True):
        columns.append((name, "dot", len(jobs)))
        jobs.append((0, slot[coord], 1.0))
    for k, name in enumerate(ROOT_COLUMNS[3:]):
        columns.append((name, "ground", k))
    by_name = {j.name: j for j in skeleton.joints}
    for spec in TOPOLOGY:
        if not spec.coordinates or spec.name not in present:
            continue
        joint = by_name.get(spec.name)
        if joint is None:
            continue
        mirror = -1.0 if spec.side < 0 else 1.0
        signs = (1.0, mirror, mirror)
        count = {"ball": 3, "pin": 1}.get(spec.kind(skeleton.structure), 0)
        if joint.kind in ("ball", "pin"):
            tau_names.append(spec.name)
            for k, dh in enumerate(joint.coordinates):
                columns.append((column_name(spec.coordinates[k]), "dot", len(jobs)))
                jobs.append((len(tau_names), slot[dh], signs[k]))
        elif count:
            for k, col in zip(range(count), (2, 0, 1), strict=False):
                columns.append((column_name(spec.coordinates[k]), "riding",
                                (spec.name, spec.parent, joint.rest, col, signs[k])))
    plan = (tuple(columns), tuple(tau_names),
            np.array([j[0] for j in jobs], dtype=np.int64),
            np.array([j[1] for j in jobs], dtype=np.int64),
            np.array([j[2] for j in jobs], dtype=float))
    try:
        ref = weakref.ref(skeleton, lambda _, k=key: _COLUMN_PLANS.pop(k, None))
    except TypeError:  # not weak-referenceable: not cached
        return plan
    if len(_COLUMN_PLANS) < 256:
        _COLUMN_PLANS[key] = (ref, plan)
    return plan
