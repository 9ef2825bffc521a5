"""Newton–Euler inverse dynamics of the segment tree (Pronost & Dumont 2007, §5.2 and §6.1).

For every segment ``l`` (mass ``m_l``, centre of mass ``G_l``, inertia ``I_l`` about
``G_l`` in lab axes, angular velocity ``w_l``):

* linear form (1): ``sum of forces on l = m_l a_Gl``;
* angular form (4): ``sum_j (O_j - G_l) x F_j/l + sum_j C_j/l = I_l w'_l + w_l x I_l w_l``,
  with ``O_j`` the joint centres, ``F_j/l`` and ``C_j/l`` the force and torque joint ``j``
  exerts on ``l``.

Gravity ``g`` (``GRAVITY``, canonical Z up) is moved to the inertial side: each segment
carries the *dynamic wrench* ``f_l = m_l (a_l - g)`` and, about a reference point ``P``,
``n_l(P) = I_l w'_l + w_l x I_l w_l + (G_l - P) x f_l``.  Summed over a set of segments,
internal joint loads cancel, so the wrench a joint transmits is the sum of the dynamic
wrenches on one side of it minus the external loads on that side.  Solving "from the free
effectors" means summing over the side of the joint that holds no unknown external load:

* :func:`inverse_dynamics` sums over the child side of every joint (the subtree), with the
  ground reactions given (estimated or measured): the legs are solved bottom-up from the
  feet, the trunk, arms and head top-down from the hands and head, and what is left at the
  root (the pelvis) is the *residual* wrench;
* :func:`method_recursion` follows the method in single support: the joints between the
  root and the support foot are solved from the other side (all the free effectors),
  which yields the support foot's reaction itself; elsewhere it sums the child side.

The whole body (equations (2) and (3)): :func:`whole_body_wrench` gives what the ground
must apply, ``F = sum m_l (a_l - g)`` and, about the centre of mass ``G``,
``dH_G/dt = sum_l [I_l w'_l + w_l x I_l w_l + (G_l - G) x m_l a_l]``.

Joint loads are reported as the force and torque the *parent* segment exerts on the
*child* segment at the joint centre, in lab axes and in either segment's axes.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
from numba import njit

from gaitlab.dynamics.body_motion import (
    BodyMotion,
    SegmentMotion,
    cross,
    float_tuple,
    rotate_t,
)
from gaitlab.dynamics.body_motion import nan_to_num_scalar as _nz
from gaitlab.dynamics.support import SupportPhases
from gaitlab.dynamics.wrench import GroundReaction
from gaitlab.frozen import make_frozen

__all__ = [
    "JointLoad",
    "JointLoads",
    "segment_wrenches",
    "whole_body_wrench",
    "angular_momentum_rate",
    "inverse_dynamics",
    "method_recursion",
]


@dataclass(frozen=True, eq=False)
class JointLoad:
    """The load the parent segment exerts on the child segment at one joint.

    centre: ``(n, 3)`` m, the joint centre.
    force / torque: ``(n, 3)`` N and N·m (torque about the joint centre), lab axes.
    parent_rotation / child_rotation: ``(n, 3, 3)``, the two segments' axes in lab axes.
    force_in_parent / torque_in_parent, force_in_child / torque_in_child: the same
        vectors written in the parent's and in the child's segment axes (computed when
        first asked for: an analysis writes only the lab-axis loads).
    """

    name: str
    parent: str
    child: str
    centre: np.ndarray
    force: np.ndarray
    torque: np.ndarray
    parent_rotation: np.ndarray
    child_rotation: np.ndarray

    @functools.cached_property
    def force_in_parent(self) -> np.ndarray:
        return _in_axes(self.parent_rotation, self.force)

    @functools.cached_property
    def torque_in_parent(self) -> np.ndarray:
        return _in_axes(self.parent_rotation, self.torque)

    @functools.cached_property
    def force_in_child(self) -> np.ndarray:
        return _in_axes(self.child_rotation, self.force)

    @functools.cached_property
    def torque_in_child(self) -> np.ndarray:
        return _in_axes(self.child_rotation, self.torque)


@dataclass(frozen=True, eq=False)
class JointLoads:
    """Every joint's load over the motion, plus the wrench left over at the root.

    joints: by joint name, parents first.
    residual_force / residual_moment: ``(n, 3)`` N and N·m, what an actuator between the
        ground and the root segment would have to apply for the motion, the ground
        reactions and the inertia to balance (zero for perfectly consistent data); the
        moment is about ``residual_point`` (the root's origin), lab axes.
    ground: the ground reactions that were applied, by side.
    """

    time: np.ndarray
    joints: dict[str, JointLoad]
    residual_force: np.ndarray
    residual_moment: np.ndarray
    residual_point: np.ndarray
    ground: dict[str, GroundReaction]

    def __getitem__(self, joint_name: str) -> JointLoad:
        return self.joints[joint_name]

    def __contains__(self, joint_name: object) -> bool:
        return joint_name in self.joints

    def by_child(self, segment: str) -> JointLoad:
        for j in self.joints.values():
            if j.child == segment:
                return j
        raise KeyError(f"no joint has {segment!r} as its child")


def _reference_point(body: BodyMotion) -> np.ndarray:
    """The per-frame moment reference: the root's origin (keeps lever arms short)."""
    return body.segments[0].joint_centre


def segment_wrenches(body: BodyMotion, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dynamic wrench of each segment: ``f`` ``(S, n, 3)`` N and ``n(P)`` ``(S, n, 3)`` N·m.

    ``f_l = m_l (a_l - g)``; ``n_l(P) = I_l w'_l + w_l x I_l w_l + (G_l - P) x f_l``, the
    moment about ``point`` ``(n, 3)``; segments in ``body.segments`` order.  The parts
    that do not depend on ``point`` are computed once per motion
    (:attr:`BodyMotion.stacked`), all segments together.
    """
    st = body.stacked
    f = st["force"]
    lever = st["com"] - np.asarray(point, dtype=float)
    return f.copy(), st["moment_com"] + cross(lever, f)


def whole_body_wrench(
    body: BodyMotion, point: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The wrench the ground must apply for the motion, equations (2)–(3).

    Returns the force ``sum m_l (a_l - g)`` ``(n, 3)`` N and its moment about ``point``
    ``(n, 3)`` N·m (about the whole-body centre of mass ``G`` when ``point`` is None,
    which is then ``dH_G/dt``, see :func:`angular_momentum_rate`).
    """
    if point is None:
        point = body.centre_of_mass()
    st = body.stacked
    point = np.broadcast_to(np.asarray(point, dtype=float), st["com"].shape[1:])
    # the sums of segment_wrenches' arrays over the segments, compiled
    return _whole_body_kernel(st["com"], st["force"], st["moment_com"], point)


@njit(cache=True, error_model="numpy")
def _whole_body_kernel(com, force, moment_com, point):  # pragma: no cover - compiled
    """``sum_l f_l`` and ``sum_l n_l(P)`` ``(n, 3)`` over the segments in order (as
    ``f.sum(axis=0)``), ``n_l(P) = moment_com_l + (G_l - P) x f_l``."""
    ns, n = com.shape[0], com.shape[1]
    f_out = np.zeros((n, 3))
    m_out = np.zeros((n, 3))
    for t in range(n):
        for s in range(ns):
            l0 = com[s, t, 0] - point[t, 0]
            l1 = com[s, t, 1] - point[t, 1]
            l2 = com[s, t, 2] - point[t, 2]
            f0, f1, f2 = force[s, t, 0], force[s, t, 1], force[s, t, 2]
            c0 = moment_com[s, t, 0] + (l1 * f2 - l2 * f1)
            c1 = moment_com[s, t, 1] + (l2 * f0 - l0 * f2)
            c2 = moment_com[s, t, 2] + (l0 * f1 - l1 * f0)
            if s == 0:
                f_out[t, 0], f_out[t, 1], f_out[t, 2] = f0, f1, f2
                m_out[t, 0], m_out[t, 1], m_out[t, 2] = c0, c1, c2
            else:
                f_out[t, 0] += f0
                f_out[t, 1] += f1
                f_out[t, 2] += f2
                m_out[t, 0] += c0
                m_out[t, 1] += c1
                m_out[t, 2] += c2
    return f_out, m_out


def angular_momentum_rate(body: BodyMotion) -> np.ndarray:
    """``dH_G/dt``, the rate of change of the angular momentum about the centre of mass.

    ``sum_l [I_l w'_l + w_l x I_l w_l + (G_l - G) x m_l a_l]`` ``(n, 3)`` N·m, the right
    side of equation (3) (gravity has no moment about ``G``).
    """
    g = body.centre_of_mass()
    st = body.stacked
    ma = np.stack([s.mass_kg * s.com_acceleration for s in body.segments])
    return (st["moment_com"] + cross(st["com"] - g, ma)).sum(axis=0)


def _as_reactions(
    grf: Mapping[str, GroundReaction] | Iterable[GroundReaction] | None,
) -> dict[str, GroundReaction]:
    if grf is None:
        return {}
    if hasattr(grf, "feet") and isinstance(grf.feet, Mapping):  # a GrfEstimate
        return dict(grf.feet)
    if isinstance(grf, Mapping):
        return dict(grf)
    return {g.side: g for g in grf}


def _in_axes(rotation: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Write lab vectors ``v`` ``(n, 3)`` in the axes whose columns are ``rotation``."""
    return rotate_t(rotation, v)


def _joint_load(body: BodyMotion, seg: SegmentMotion, force, moment_p, point) -> JointLoad:
    centre = seg.joint_centre
    torque = moment_p - cross(centre - point, force)
    parent = body.segment(seg.parent)
    return JointLoad(
        name=seg.joint_name or f"{seg.parent}-{seg.name}",
        parent=seg.parent,
        child=seg.name,
        centre=centre,
        force=force,
        torque=torque,
        parent_rotation=parent.rotation,
        child_rotation=seg.rotation,
    )


def inverse_dynamics(
    body: BodyMotion,
    grf_per_foot: Mapping[str, GroundReaction] | Iterable[GroundReaction] | None = None,
) -> JointLoads:
    """Joint forces and torques from the motion and the ground reactions on the feet.

    Each joint's load is the sum of the dynamic wrenches of the segments below it (its
    child subtree) minus the ground reactions applied there: the legs come out bottom-up
    from the feet, the upper body top-down from the free hands and head.  The wrench the
    root still needs is the residual (zero when the reactions balance the motion).
    ``grf_per_foot`` maps a side to its :class:`GroundReaction` (a
    :class:`~gaitlab.dynamics.grf_distribution.GrfEstimate` is taken as its ``feet``;
    None: no contact, as in flight).
    """
    reactions = _as_reactions(grf_per_foot)
    point = _reference_point(body)
    segs = body.segments
    index = {sg.name: i for i, sg in enumerate(segs)}
    for gr in reactions.values():
        if gr.segment not in index:
            raise KeyError(f"ground reaction {gr.side!r} acts on unknown segment {gr.segment!r}")
    st = body.stacked
    grs = list(reactions.values())
    ext = np.array([index[gr.segment] for gr in grs], dtype=np.int64)
    parent = np.array([-1 if sg.parent is None else index[sg.parent] for sg in segs],
                      dtype=np.int64)
    empty = (np.zeros((body.n_frames, 3)),)  # no reaction: one unused array of the type
    fs, ns, torque = _loads_kernel(
        st["com"], st["force"], st["moment_com"], np.ascontiguousarray(point, dtype=float),
        parent, ext, float_tuple(gr.force for gr in grs) if grs else empty,
        float_tuple(gr.cop for gr in grs) if grs else empty,
        float_tuple(gr.free_moment for gr in grs) if grs else empty,
        float_tuple(sg.joint_centre for sg in segs))
    joints = {}
    for i, seg in enumerate(segs):  # joints, not frames
        if seg.parent is None:
            continue
        # JointLoad(name=..., parent=..., ..., child_rotation=...), every field in order
        jl = make_frozen(
            JointLoad, seg.joint_name or f"{seg.parent}-{seg.name}", seg.parent, seg.name,
            seg.joint_centre, fs[i], torque[i], segs[index[seg.parent]].rotation,
            seg.rotation)
        joints[jl.name] = jl
    root = segs[0]
    return JointLoads(body.time, joints, fs[0], torque[0], root.joint_centre, reactions)


@njit(cache=True, error_model="numpy")
def _loads_kernel(com, force, moment_com, point, parent, ext, ext_force, ext_cop, ext_free,
                  centres):  # pragma: no cover - compiled
    """The subtree sums of :func:`inverse_dynamics`, per frame.

    Each segment's dynamic wrench (:func:`segment_wrenches` about ``point``) less the
    ground reactions on it (reaction ``r`` on segment ``ext[r]``: its force and its
    moment about ``point`` as :meth:`GroundReaction.moment_about`, NaNs as zero), summed
    over its subtree children first (``parent``: each segment's parent index, -1 for
    the root; parents before children).  Returns the sums ``fs``, ``ns`` ``(S, n, 3)``
    (N, N·m about ``point``) and each segment's torque about its joint centre
    ``ns - (centre - point) x fs`` ``(S, n, 3)`` N·m (the root's: the residual moment).
    The same operations in the same order as the vectorised numpy form.
    """
    nseg, n = com.shape[0], com.shape[1]
    fs = np.empty((nseg, n, 3))
    ns = np.empty((nseg, n, 3))
    torque = np.empty((nseg, n, 3))
    ef = np.zeros((nseg, 3))
    em = np.zeros((nseg, 3))
    for t in range(n):
        p0, p1, p2 = point[t, 0], point[t, 1], point[t, 2]
        for s in range(nseg):
            for i in range(3):
                ef[s, i] = 0.0
                em[s, i] = 0.0
        for r in range(ext.shape[0]):
            s = ext[r]
            fo, co, fr = ext_force[r], ext_cop[r], ext_free[r]
            f0, f1, f2 = _nz(fo[t, 0]), _nz(fo[t, 1]), _nz(fo[t, 2])
            r0, r1, r2 = _nz(co[t, 0] - p0), _nz(co[t, 1] - p1), _nz(co[t, 2] - p2)
            ef[s, 0] += f0
            ef[s, 1] += f1
            ef[s, 2] += f2
            em[s, 0] += (r1 * f2 - r2 * f1) + _nz(fr[t, 0])
            em[s, 1] += (r2 * f0 - r0 * f2) + _nz(fr[t, 1])
            em[s, 2] += (r0 * f1 - r1 * f0) + _nz(fr[t, 2])
        for s in range(nseg):
            l0, l1, l2 = com[s, t, 0] - p0, com[s, t, 1] - p1, com[s, t, 2] - p2
            f0, f1, f2 = force[s, t, 0], force[s, t, 1], force[s, t, 2]
            ns[s, t, 0] = (moment_com[s, t, 0] + (l1 * f2 - l2 * f1)) - em[s, 0]
            ns[s, t, 1] = (moment_com[s, t, 1] + (l2 * f0 - l0 * f2)) - em[s, 1]
            ns[s, t, 2] = (moment_com[s, t, 2] + (l0 * f1 - l1 * f0)) - em[s, 2]
            fs[s, t, 0] = f0 - ef[s, 0]
            fs[s, t, 1] = f1 - ef[s, 1]
            fs[s, t, 2] = f2 - ef[s, 2]
        for s in range(nseg - 1, 0, -1):  # children before parents
            q = parent[s]
            if q < 0:
                continue
            for i in range(3):
                fs[q, t, i] += fs[s, t, i]
                ns[q, t, i] += ns[s, t, i]
        for s in range(nseg):
            c = centres[s]
            d0, d1, d2 = c[t, 0] - p0, c[t, 1] - p1, c[t, 2] - p2
            g0, g1, g2 = fs[s, t, 0], fs[s, t, 1], fs[s, t, 2]
            torque[s, t, 0] = ns[s, t, 0] - (d1 * g2 - d2 * g1)
            torque[s, t, 1] = ns[s, t, 1] - (d2 * g0 - d0 * g2)
            torque[s, t, 2] = ns[s, t, 2] - (d0 * g1 - d1 * g0)
    return fs, ns, torque


def _subtree_membership(body: BodyMotion) -> np.ndarray:
    """``member[i, k]``: segment ``k`` lies in the subtree of segment ``i``."""
    names = [s.name for s in body.segments]
    member = np.eye(len(names), dtype=bool)
    for k, seg in enumerate(body.segments):
        p = seg.parent
        while p is not None:
            member[names.index(p), k] = True
            p = body.segment(p).parent
    return member


def method_recursion(
    body: BodyMotion,
    support_segment: np.ndarray | SupportPhases,
    floor_z: float | None = None,
) -> tuple[JointLoads, dict[str, GroundReaction]]:
    """The method's single-support recursion, from the free effectors to the support foot.

    ``support_segment`` ``(n,)`` holds, per frame, the name of the one segment standing
    on the ground (``""`` where none: flight, or where another solution is used); given
    :class:`SupportPhases`, the single-support frames' foot segments are taken.  Where
    a frame has a support segment, every joint between the root and that segment is
    solved from the *other* side — the sum of the dynamic wrenches of all the segments
    not below the joint, where only gravity acts — and the support segment's ground
    reaction is the wrench of the whole body; every other joint (and every joint in
    frames without support) is solved from its child side with no ground reaction.

    Returns the joint loads (residual zero by construction where supported) and the
    support reactions by the support segment's foot side (``"right"``/``"left"`` taken
    from ``body.feet``; a segment without a foot entry is keyed by its own name).
    """
    if isinstance(support_segment, SupportPhases):
        phases = support_segment
        if floor_z is None:
            floor_z = phases.floor_z
        support_segment = np.full(body.n_frames, "", dtype=object)
        for side in ("right", "left"):
            if side in body.feet:
                support_segment[phases.phase == f"single_{side}"] = body.feet[side].segment
    floor_z = 0.0 if floor_z is None else floor_z
    support_segment = np.asarray(support_segment)
    point = _reference_point(body)
    f, n = segment_wrenches(body, point)
    member = _subtree_membership(body)
    names = [s.name for s in body.segments]
    # Child side sums (subtree) and free side sums (everything else), computed apart.
    child_f = np.einsum("ik,knj->inj", member.astype(float), f)
    child_n = np.einsum("ik,knj->inj", member.astype(float), n)
    rest_f = np.einsum("ik,knj->inj", (~member).astype(float), f)
    rest_n = np.einsum("ik,knj->inj", (~member).astype(float), n)
    total_f, total_n = f.sum(axis=0), n.sum(axis=0)

    side_of = {foot.segment: side for side, foot in body.feet.items()}
    reactions: dict[str, GroundReaction] = {}
    supported_any = np.zeros((len(names), body.n_frames), dtype=bool)  # subtree holds support
    for k, name in enumerate(names):
        frames = support_segment == name
        if not frames.any():
            continue
        supported_any |= member[:, k][:, None] & frames[None, :]
        gf = np.where(frames[:, None], total_f, 0.0)
        gm = np.where(frames[:, None], total_n, 0.0)
        key = side_of.get(name, name)
        reactions[key] = GroundReaction.from_wrench(key, name, gf, gm, point, floor_z)
    joints = {}
    for i, seg in enumerate(body.segments):
        if seg.parent is None:
            continue
        s = supported_any[i][:, None]
        # The parent's action on the child equals minus the free side's action on it.
        force = np.where(s, -rest_f[i], child_f[i])
        moment = np.where(s, -rest_n[i], child_n[i])
        jl = _joint_load(body, seg, force, moment, point)
        joints[jl.name] = jl
    root = body.segments[0]
    supported = supported_any[0][:, None]
    res_f = np.where(supported, 0.0, child_f[0])
    res_n = np.where(supported, 0.0, child_n[0] - cross(root.joint_centre - point, child_f[0]))
    return JointLoads(body.time, joints, res_f, res_n, root.joint_centre, reactions), reactions
