"""The skeleton: a tree of segments in modified Denavit-Hartenberg (Khalil-Kleinfinger) form.

Topology (:data:`TOPOLOGY`): the pelvis is the root (free: three prismatic then three
revolute dofs); hips, lumbar and shoulders are spherical; knees, ankles and elbows are
spherical in the ``38`` structure and pins in the ``26`` structure (the two structures of
Pronost & Dumont 2007); the neck (head on trunk) and wrists (hands on forearms) are fixed.
A segment whose centres the marker set cannot give *rides* rigidly on its parent (fixed
joint, in a neutral posture) and the model says so.  The dof count of a full-body
instance is 39 / 27 (the lumbar joint has three); names follow the paper.

Segment axes (every segment, both sides), written ``A`` (columns in canonical lab axes):
x forwards, y up (from the distal to the proximal centre for the limbs and the trunk), z to
the subject's right -- OpenSim's body axes.  The foot's long axis is x (heel to toe).

A spherical joint is three revolute DH joints about z, then x, then y of its rest frame
(OpenSim's body-fixed Z-X-Y sequence: flexion, adduction, rotation); a pin is one revolute
about z.  Each DH frame ``k`` follows its antecedent ``a(k)`` by

    T = Rot(z, gamma) Trans(z, b) Rot(x, alpha) Trans(x, d) Rot(z, theta) Trans(z, r)

(Khalil & Kleinfinger 1986, the tree form of modified DH); ``sigma`` = 0 revolute
(``theta`` = theta0 + q), 1 prismatic (``r`` = r0 + q), 2 fixed.  Translation parameters
come from the segment geometry averaged over the motion or over the static trial;
rotation parameters from the structure (and the rest rotations of the static trial).
:meth:`Skeleton.forward_kinematics` is vectorised over frames.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from gaitlab.frozen import make_frozen
from gaitlab.model import _soa as soa
from gaitlab.stacking import stack

__all__ = [
    "STRUCTURES",
    "JointSpec",
    "TOPOLOGY",
    "SEGMENT_KINDS",
    "rot_x",
    "rot_y",
    "rot_z",
    "euler_zxy",
    "from_euler_zxy",
    "kk_transform",
    "kk_from_transform",
    "DHFrame",
    "SkeletonJoint",
    "Skeleton",
    "build_skeleton",
    "OPENSIM_GROUND",
]

STRUCTURES = (38, 26)

#: OpenSim's ground axes (x forwards, y up, z right) as columns in canonical axes.
OPENSIM_GROUND = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class JointSpec:
    """One joint of the topology.

    centre: the articular centre it sits on; distal: the child segment's far centre (None
    for the hands, whose end no marker shows); kind38 / kind26: ``ball``, ``pin`` or
    ``fixed``; coordinates: output names of its dofs (flexion, adduction, rotation);
    side: +1 right, -1 left, 0 middle (left adduction and rotation change sign, as in
    OpenSim); long: the child's long axis (``y``, or ``x`` for the foot); y_toward: which
    centre the child's y axis points at (``proximal`` for the hanging limbs, ``distal``
    for the trunk and head, whose far centre is above).
    """

    name: str
    parent: str
    child: str
    centre: str
    distal: str | None
    kind38: str
    kind26: str
    coordinates: tuple[str, ...]
    side: int
    long: str = "y"
    y_toward: str = "proximal"

    def kind(self, structure: int) -> str:
        return self.kind38 if structure == 38 else self.kind26


def _leg(s: str, sign: int) -> tuple[JointSpec, ...]:
    return (
        JointSpec(f"hip_{s}", "pelvis", f"thigh_{s}", f"hip_{s}", f"knee_{s}", "ball", "ball",
                  (f"hip_flexion_{s}", f"hip_adduction_{s}", f"hip_rotation_{s}"), sign),
        JointSpec(f"knee_{s}", f"thigh_{s}", f"shank_{s}", f"knee_{s}", f"ankle_{s}", "ball",
                  "pin", (f"knee_angle_{s}", f"knee_adduction_{s}", f"knee_rotation_{s}"), sign),
        JointSpec(f"ankle_{s}", f"shank_{s}", f"foot_{s}", f"ankle_{s}", f"toe_{s}", "ball",
                  "pin", (f"ankle_angle_{s}", f"ankle_inversion_{s}", f"ankle_adduction_{s}"),
                  sign, long="x"),
    )


def _arm(s: str, sign: int) -> tuple[JointSpec, ...]:
    return (
        JointSpec(f"shoulder_{s}", "trunk", f"upper_arm_{s}", f"shoulder_{s}", f"elbow_{s}",
                  "ball", "ball", (f"arm_flex_{s}", f"arm_add_{s}", f"arm_rot_{s}"), sign),
        JointSpec(f"elbow_{s}", f"upper_arm_{s}", f"forearm_{s}", f"elbow_{s}", f"wrist_{s}",
                  "ball", "pin",
                  (f"elbow_flex_{s}", f"elbow_adduction_{s}", f"elbow_rotation_{s}"), sign),
        JointSpec(f"wrist_{s}", f"forearm_{s}", f"hand_{s}", f"wrist_{s}", None, "fixed",
                  "fixed", (), sign),
    )


#: Every joint, parents before children.
TOPOLOGY: tuple[JointSpec, ...] = (
    *_leg("r", 1), *_leg("l", -1),
    JointSpec("lumbar", "pelvis", "trunk", "lumbar", "neck", "ball", "ball",
              ("lumbar_extension", "lumbar_bending", "lumbar_rotation"), 0,
              y_toward="distal"),
    JointSpec("neck", "trunk", "head", "neck", "head_top", "fixed", "fixed", (), 0,
              y_toward="distal"),
    *_arm("r", 1), *_arm("l", -1),
)

#: de Leva (1996) kind of each segment (gaitlab.model.anthropometry).
SEGMENT_KINDS = {
    "pelvis": "lower_trunk", "trunk": "trunk", "head": "head_cervicale",
    "thigh_r": "thigh", "thigh_l": "thigh", "shank_r": "shank_ankle_centre",
    "shank_l": "shank_ankle_centre", "foot_r": "foot", "foot_l": "foot",
    "upper_arm_r": "upper_arm", "upper_arm_l": "upper_arm", "forearm_r": "forearm",
    "forearm_l": "forearm", "hand_r": "hand", "hand_l": "hand",
}


# --------------------------------------------------------------------------- rotations
def _c_s(q):
    q = np.asarray(q, dtype=float)
    return np.cos(q), np.sin(q), q.shape


def rot_x(q) -> np.ndarray:
    """Rotation about x by ``q`` rad (any shape) -> ``(..., 3, 3)``."""
    c, s, sh = _c_s(q)
    r = np.zeros(sh + (3, 3))
    r[..., 0, 0] = 1.0
    r[..., 1, 1], r[..., 1, 2], r[..., 2, 1], r[..., 2, 2] = c, -s, s, c
    return r


def rot_y(q) -> np.ndarray:
    """Rotation about y by ``q`` rad -> ``(..., 3, 3)``."""
    c, s, sh = _c_s(q)
    r = np.zeros(sh + (3, 3))
    r[..., 1, 1] = 1.0
    r[..., 0, 0], r[..., 0, 2], r[..., 2, 0], r[..., 2, 2] = c, s, -s, c
    return r


def rot_z(q) -> np.ndarray:
    """Rotation about z by ``q`` rad -> ``(..., 3, 3)``."""
    c, s, sh = _c_s(q)
    r = np.zeros(sh + (3, 3))
    r[..., 2, 2] = 1.0
    r[..., 0, 0], r[..., 0, 1], r[..., 1, 0], r[..., 1, 1] = c, -s, s, c
    return r


def euler_zxy(r: np.ndarray) -> np.ndarray:
    """Angles ``(..., 3)`` rad (about z, x, y) with ``r = Rz(a) Rx(b) Ry(c)``."""
    b = np.arcsin(np.clip(r[..., 2, 1], -1.0, 1.0))
    a = np.arctan2(-r[..., 0, 1], r[..., 1, 1])
    c = np.arctan2(-r[..., 2, 0], r[..., 2, 2])
    return stack([a, b, c], axis=a.ndim)  # np.stack(..., axis=-1)


def from_euler_zxy(q: np.ndarray) -> np.ndarray:
    """``Rz(q0) Rx(q1) Ry(q2)`` for ``q`` ``(..., 3)`` rad."""
    q = np.asarray(q, dtype=float)
    return rot_z(q[..., 0]) @ rot_x(q[..., 1]) @ rot_y(q[..., 2])


def _homog(r: np.ndarray, p: np.ndarray) -> np.ndarray:
    t = np.zeros(np.broadcast_shapes(r.shape[:-2], p.shape[:-1]) + (4, 4))
    t[..., :3, :3] = r
    t[..., :3, 3] = p
    t[..., 3, 3] = 1.0
    return t


def kk_transform(gamma, b, alpha, d, theta, r) -> np.ndarray:
    """Khalil-Kleinfinger transform ``(..., 4, 4)``; every argument broadcasts."""
    gamma, b, alpha, d, theta, r = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (gamma, b, alpha, d, theta, r)))
    rg = rot_z(gamma)
    ra = rg @ rot_x(alpha)
    rot = ra @ rot_z(theta)
    ez = np.zeros(gamma.shape + (3,))
    ez[..., 2] = 1.0
    ex = np.zeros(gamma.shape + (3,))
    ex[..., 0] = 1.0
    p = (b[..., None] * ez + d[..., None] * np.einsum("...ij,...j->...i", rg, ex)
         + r[..., None] * np.einsum("...ij,...j->...i", ra, ez))
    return _homog(rot, p)


def kk_constant(gamma: float, b: float, alpha: float, d: float, theta: float, r: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """The rotation ``(3, 3)`` and offset ``(3,)`` (m) of one Khalil-Kleinfinger transform
    of scalar parameters (rad, m): :func:`kk_transform` written out for one frame.

    ``Rz(gamma) Rx(alpha) Rz(theta)`` and ``b z + d Rz(gamma) x + r Rz(gamma) Rx(alpha) z``
    from six sines and cosines: a skeleton has ~40 frames, and numpy's array machinery
    costs ~70 us per frame on 3 x 3 matrices where this costs ~3 us.
    """
    rot, p = _kk_constant_floats(gamma, b, alpha, d, theta, r)
    return np.array(rot), np.array(p)


def _kk_constant_floats(gamma: float, b: float, alpha: float, d: float, theta: float,
                        r: float) -> tuple[list[list[float]], list[float]]:
    """:func:`kk_constant` as Python floats (rows of the rotation, the offset): the
    arrays of many frames are then made in one call each."""
    cg, sg = math.cos(gamma), math.sin(gamma)
    ca, sa = math.cos(alpha), math.sin(alpha)
    ct, st = math.cos(theta), math.sin(theta)
    # Rz(gamma) Rx(alpha): its columns a0, a1, a2
    a0 = (cg, sg, 0.0)
    a1 = (-sg * ca, cg * ca, sa)
    a2 = (sg * sa, -cg * sa, ca)
    rot = [[a0[i] * ct + a1[i] * st, a1[i] * ct - a0[i] * st, a2[i]] for i in range(3)]
    p = [d * cg + r * a2[0], d * sg + r * a2[1], b + r * a2[2]]
    return rot, p


def kk_from_rotation(rmat: np.ndarray, p: np.ndarray
                     ) -> tuple[float, float, float, float, float, float]:
    """The parameters ``(gamma, b, alpha, d, theta, r)`` (rad, m) of one constant
    transform given as its rotation ``(3, 3)`` and offset ``(3,)`` (m).

    ``b, d, r`` solve ``p = b z + d a0 + r a2`` in closed form (``a0 = Rz(gamma) x`` is
    horizontal and unit, ``a2 = Rz(gamma) Rx(alpha) z``): ``d = p . a0``, ``r`` from the
    horizontal part at right angles to ``a0``, ``b`` the rest of the vertical part.
    """
    if isinstance(rmat, np.ndarray):
        rmat = rmat.tolist()  # the same values as Python floats (indexing arrays is slow)
    if isinstance(p, np.ndarray):
        p = p.tolist()
    r22 = min(max(float(rmat[2][2]), -1.0), 1.0)
    alpha = math.acos(r22)
    p0, p1, p2 = float(p[0]), float(p[1]), float(p[2])
    sa = math.sin(alpha)
    if abs(sa) > 1e-9:
        gamma = math.atan2(float(rmat[0][2]), -float(rmat[1][2]))
        theta = math.atan2(float(rmat[2][0]), float(rmat[2][1]))
        cg, sg = math.cos(gamma), math.sin(gamma)
        d = p0 * cg + p1 * sg
        r = (p0 * sg - p1 * cg) / sa
        b = p2 - r * math.cos(alpha)
        return gamma, b, alpha, d, theta, r
    # z axes parallel: gamma turns x towards the offset, theta takes the rest.
    alpha = 0.0 if rmat[2][2] > 0 else math.pi
    horiz = math.hypot(p0, p1)
    gamma = math.atan2(p1, p0) if horiz > 1e-12 else 0.0
    cg, sg = math.cos(gamma), math.sin(gamma)
    ca, sa = math.cos(alpha), math.sin(alpha)
    # m = Rx(alpha)^T Rz(gamma)^T rmat: its first column's x and y
    r00, r10, r20 = float(rmat[0][0]), float(rmat[1][0]), float(rmat[2][0])
    m00 = cg * r00 + sg * r10
    m10 = -ca * sg * r00 + ca * cg * r10 + sa * r20
    return gamma, p2, alpha, horiz, math.atan2(m10, m00), 0.0


def kk_from_transform(t: np.ndarray) -> tuple[float, float, float, float, float, float]:
    """The parameters ``(gamma, b, alpha, d, theta, r)`` of one constant transform ``(4, 4)``."""
    t = np.asarray(t, dtype=float)
    return kk_from_rotation(t[:3, :3], t[:3, 3])


# Constant rotations taking z onto x and onto y: Rx(q) = P_X Rz(q) P_X^T, etc.
_P_X = rot_y(np.pi / 2)
_P_Y = rot_x(-np.pi / 2)


# --------------------------------------------------------------------------- skeleton
@dataclass(frozen=True)
class DHFrame:
    """One Khalil-Kleinfinger frame: antecedent index (-1: the lab), sigma, parameters.

    coordinate: the index in the dof vector of its joint variable (None when fixed);
    joint: the joint it belongs to; segment: set on a joint's last frame, the segment
    whose axes are ``F @ C`` with ``C`` the constant :attr:`segment_offset`.
    """

    index: int
    antecedent: int
    sigma: int
    gamma: float
    b: float
    alpha: float
    d: float
    theta: float
    r: float
    coordinate: int | None
    joint: str
    segment: str | None = None
    segment_offset: np.ndarray | None = None

    def to_dict(self) -> dict:
        return {"frame": self.index, "antecedent": self.antecedent, "sigma": self.sigma,
                "gamma": self.gamma, "b": self.b, "alpha": self.alpha, "d": self.d,
                "theta": self.theta, "r": self.r, "joint": self.joint,
                "segment": self.segment}


@dataclass(frozen=True, eq=False)
class SkeletonJoint:
    """A joint as built for one capture.

    kind: ``free`` (root), ``ball``, ``pin`` or ``fixed``; riding: True when the marker set
    cannot support the child segment, which then rides rigidly on its parent.
    offset: ``(3,)`` m, the joint centre in the parent's segment axes (averaged);
    rest: ``(3, 3)`` rest rotation of the child in the parent's axes (identity, or the
    static trial's posture for knees, ankles and elbows); coordinates: dof names.
    """

    spec: JointSpec | None
    name: str
    parent: str | None
    child: str
    kind: str
    offset: np.ndarray
    rest: np.ndarray
    coordinates: tuple[str, ...]
    riding: bool = False
    reason: str = ""


@dataclass(frozen=True, eq=False)
class Skeleton:
    """The skeleton of one capture in one structure (38 or 26).

    joints: root first, parents before children; frames: the DH frames in the same order;
    coordinates: the dof names (order of the ``q`` vector); end_points: segment ->
    name -> ``(3,)`` m, points of each segment (distal centre, COM...) in its axes;
    lengths: segment -> m; notes: riding segments and other structural decisions.
    """

    structure: int
    joints: tuple[SkeletonJoint, ...]
    frames: tuple[DHFrame, ...]
    coordinates: tuple[str, ...]
    end_points: dict[str, dict[str, np.ndarray]]
    lengths: dict[str, float]
    geometry_source: str
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def n_dof(self) -> int:
        return len(self.coordinates)

    @property
    def segments(self) -> tuple[str, ...]:
        return tuple(j.child for j in self.joints)

    def joint(self, name: str) -> SkeletonJoint:
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(f"no joint named {name!r}")

    def riding(self) -> tuple[str, ...]:
        return tuple(j.child for j in self.joints if j.riding)

    @functools.cached_property
    def _constant_parts(self) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
        """Each DH frame's constant rotation and offset (computed once per skeleton):
        :func:`kk_constant` of every frame, the rotations and offsets made as one block
        each (``(frames, 3, 3)``, ``(frames, 3)``) of which these are the rows."""
        if not self.frames:
            return ()
        rots, offs = self._constant_blocks
        return tuple(zip(rots, offs, strict=True))

    @functools.cached_property
    def _constant_blocks(self) -> tuple[np.ndarray, np.ndarray]:
        """:attr:`_constant_parts` as two blocks, ``(frames, 3, 3)`` and ``(frames, 3)``:
        :func:`_kk_constant_floats` of every frame, compiled (~5 us a frame in Python,
        ~40 frames a skeleton; the same values)."""
        from gaitlab.model._fk_kernel import constant_parts

        # one flat list of the parameters (a nested list costs numpy ~10x more to read)
        params = np.array([v for f in self.frames
                           for v in (f.gamma, f.b, f.alpha, f.d, f.theta, f.r)],
                          dtype=float).reshape(-1, 6)
        rot = np.empty((params.shape[0], 3, 3))
        off = np.empty((params.shape[0], 3))
        constant_parts(params, rot, off)
        return rot, off

    def forward_kinematics(self, q: np.ndarray) -> tuple[dict[str, np.ndarray],
                                                         dict[str, np.ndarray]]:
        """Segment rotations ``(n, 3, 3)`` and origins ``(n, 3)`` for dof values ``q (n, ndof)``.

        Angles in rad, translations in m, canonical lab axes; the origin of a segment is
        its proximal joint centre (the pelvis: midway between the ASIS).  Each frame is
        ``T = T_antecedent @ KK(gamma, b, alpha, d, theta0, r0) @ Rz(q)`` (revolute) or
        ``@ Tz(q)`` (prismatic): the constant part is computed once, the variable part is
        a column rotation; the chain runs compiled, sample by sample
        (:mod:`gaitlab.model._fk_kernel`).  The segments' arrays are views into one block.
        """
        from gaitlab.model._fk_kernel import segment_poses

        q = np.ascontiguousarray(np.atleast_2d(np.asarray(q, dtype=float)))
        n = q.shape[0]
        ante, sigma, coord, r0, p0, seg_frame, seg_off, names = self._fk_arrays
        out_rot = np.empty((len(names), n, 3, 3))
        out_pos = np.empty((len(names), n, 3))
        segment_poses(q, ante, sigma, coord, r0, p0, seg_frame, seg_off, out_rot, out_pos)
        return ({k: out_rot[i] for i, k in enumerate(names)},
                {k: out_pos[i] for i, k in enumerate(names)})

    @functools.cached_property
    def _fk_arrays(self) -> tuple:
        """The DH chain packed for :func:`gaitlab.model._fk_kernel.segment_poses`."""
        ante = np.array([f.antecedent for f in self.frames], dtype=np.int64)
        sigma = np.array([f.sigma for f in self.frames], dtype=np.int64)
        coord = np.array([-1 if f.coordinate is None else f.coordinate for f in self.frames],
                         dtype=np.int64)
        r0, p0 = self._constant_blocks
        segs = [f for f in self.frames if f.segment is not None]
        seg_frame = np.array([f.index for f in segs], dtype=np.int64)
        seg_off = np.array([f.segment_offset for f in segs], dtype=float).reshape(-1, 3, 3)
        return ante, sigma, coord, r0, p0, seg_frame, seg_off, tuple(f.segment for f in segs)

    def forward_kinematics_numpy(self, q: np.ndarray) -> tuple[dict[str, np.ndarray],
                                                                dict[str, np.ndarray]]:
        """:meth:`forward_kinematics` by numpy array operations, one DH frame at a time
        (the reference the compiled chain is checked against)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        n = q.shape[0]
        rot_w, pos_w = self.frame_transforms(q)
        rots: dict[str, np.ndarray] = {}
        origins: dict[str, np.ndarray] = {}
        for f in self.frames:
            if f.segment is not None:
                rots[f.segment] = soa.rows_times(rot_w[f.index].reshape(-1, 3),
                                                 f.segment_offset).reshape(n, 3, 3)
                origins[f.segment] = pos_w[f.index]
        return rots, origins

    def frame_transforms(
        self, q: np.ndarray, frames: Sequence[int] | None = None
    ) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
        """World rotation ``(n, 3, 3)`` and origin ``(n, 3)`` of DH frames, by index.

        ``frames``: the frames wanted, antecedents first and each one's antecedents
        included (e.g. the chain from the root to a foot); default every frame.
        """
        n = q.shape[0]
        rot_w: dict[int, np.ndarray] = {}
        pos_w: dict[int, np.ndarray] = {}
        for k in range(len(self.frames)) if frames is None else frames:
            f = self.frames[k]
            r0, p0 = self._constant_parts[k]
            if f.antecedent < 0:
                r = np.broadcast_to(r0, (n, 3, 3)).copy()
                p = np.broadcast_to(p0, (n, 3)).copy()
            else:
                ra, pa = rot_w[f.antecedent], pos_w[f.antecedent]
                # (n, 3, 3) @ constant: one matrix product over the stacked rows
                r = soa.rows_times(ra.reshape(-1, 3), r0).reshape(n, 3, 3)
                p = pa + soa.rows_times(ra.reshape(-1, 3), p0).reshape(n, 3)
            if f.coordinate is not None:
                v = q[:, f.coordinate]
                if f.sigma == 0:
                    c, s_ = np.cos(v)[:, None], np.sin(v)[:, None]
                    # Both new columns from the old ones before either is written
                    # (the same products, without copying the columns first).
                    x, y = r[:, :, 0], r[:, :, 1]
                    col0 = c * x + s_ * y
                    r[:, :, 1] = c * y - s_ * x
                    r[:, :, 0] = col0
                elif f.sigma == 1:
                    p = p + v[:, None] * r[:, :, 2]
            rot_w[k], pos_w[k] = r, p
        return rot_w, pos_w

    def points(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Every segment's named points in lab axes, ``name -> (n, 3)``."""
        return self.points_of_pose(*self.forward_kinematics(q))

    def points_of_pose(self, rots: dict[str, np.ndarray], origins: dict[str, np.ndarray]
                       ) -> dict[str, np.ndarray]:
        """:meth:`points` from the segments' rotations and origins (m) already computed
        by :meth:`forward_kinematics`."""
        out: dict[str, np.ndarray] = {}
        for seg, pts in self.end_points.items():
            for name, loc in pts.items():
                out[name] = origins[seg] + np.einsum("nij,j->ni", rots[seg], loc)
        return out

    def to_dict(self) -> dict:
        # every joint's offset and rest rotation rounded in one call each (np.round
        # acts element by element: the same values as one call per joint)
        f8 = np.dtype(np.float64)
        shapes_ok = all(isinstance(j.offset, np.ndarray) and j.offset.shape == (3,)
                        and j.offset.dtype == f8 and isinstance(j.rest, np.ndarray)
                        and j.rest.shape == (3, 3) and j.rest.dtype == f8
                        for j in self.joints)
        if shapes_ok and self.joints:
            offsets = np.round(np.array([j.offset for j in self.joints], dtype=float),
                               6).tolist()
            rests = np.round(np.array([j.rest for j in self.joints], dtype=float),
                             6).tolist()
        else:
            offsets = [np.round(j.offset, 6).tolist() for j in self.joints]
            rests = [np.round(j.rest, 6).tolist() for j in self.joints]
        return {
            "structure": self.structure,
            "n_dof": self.n_dof,
            "coordinates": list(self.coordinates),
            "geometry_source": self.geometry_source,
            "joints": [
                {"name": j.name, "parent": j.parent, "child": j.child, "kind": j.kind,
                 "riding": j.riding, "reason": j.reason,
                 "offset_m": off, "rest_rotation": rest,
                 "coordinates": list(j.coordinates)}
                for j, off, rest in zip(self.joints, offsets, rests, strict=True)
            ],
            "dh_frames": [f.to_dict() for f in self.frames],
            "notes": list(self.notes),
        }


#: :func:`kk_from_rotation` of the constant steps of :func:`build_skeleton` (rotation
#: and offset as rigid transforms without the 4 x 4): z onto x, x onto y, the root's
#: last prismatic axis back to z, and OpenSim's ground.
_CONSTANT_STEPS = tuple(kk_from_rotation(r, np.zeros(3)) for r in (
    _P_X, _P_X.T @ _P_Y, _P_Y.T, OPENSIM_GROUND))


def build_skeleton(
    structure: int,
    joints: list[SkeletonJoint],
    end_points: dict[str, dict[str, np.ndarray]],
    lengths: dict[str, float],
    geometry_source: str,
    notes: list[str] | tuple[str, ...] = (),
) -> Skeleton:
    """Turn joints (root first; offsets in parent axes, rest rotations) into DH frames.

    Root: prismatic along the lab x, y, z, then revolute about OpenSim's ground z, x, y.
    Ball: revolute about the rest frame's z, x', y''; pin: about z; fixed: one sigma=2
    frame.  The constant part of each step (offset, rest rotation, axis permutation) is
    converted to (gamma, b, alpha, d, theta0, r0) with :func:`kk_from_transform`.
    """
    frames: list[DHFrame] = []
    coords: list[str] = []
    last: dict[str, tuple[int, np.ndarray]] = {}  # segment -> (frame index, offset C)

    def add(ante: int, pre: tuple[np.ndarray, np.ndarray] | tuple[float, ...], sigma: int,
            joint: str, coord: str | None, segment: str | None = None,
            seg_off: np.ndarray | None = None) -> int:
        # pre: the step's (rotation, offset), or its parameters already (the constant steps)
        g, b, a, d, th, r = pre if len(pre) == 6 else kk_from_rotation(*pre)
        ci = None
        if coord is not None:
            ci = len(coords)
            coords.append(coord)
        frames.append(make_frozen(DHFrame, len(frames), ante, sigma, g, b, a, d, th, r, ci,
                                  joint, segment, seg_off))
        return len(frames) - 1

    eye = np.eye(3)
    # the parameters of the constant steps (z onto x, x onto y, ...), computed once
    z_to_x, x_to_y, y_to_z, ground = _CONSTANT_STEPS
    for j in joints:
        if j.kind == "free":
            names = j.coordinates
            k = add(-1, z_to_x, 1, j.name, names[3])
            k = add(k, x_to_y, 1, j.name, names[4])
            k = add(k, y_to_z, 1, j.name, names[5])
            k = add(k, ground, 0, j.name, names[0])
            k = add(k, z_to_x, 0, j.name, names[1])
            k = add(k, x_to_y, 0, j.name, names[2], j.child, _P_Y.T)
            last[j.child] = (k, _P_Y.T)
            continue
        ante, c_parent = last[j.parent]
        # The joint's rest frame seen from the parent's last DH frame F (A_parent = F C):
        # the offset C o, then C's rotation followed by the rest rotation.
        base = (c_parent @ j.rest, c_parent @ j.offset)
        if j.kind == "fixed":
            k = add(ante, base, 2, j.name, None, j.child, eye)
            last[j.child] = (k, eye)
        elif j.kind == "pin":
            k = add(ante, base, 0, j.name, j.coordinates[0], j.child, eye)
            last[j.child] = (k, eye)
        else:  # ball
            k = add(ante, base, 0, j.name, j.coordinates[0])
            k = add(k, z_to_x, 0, j.name, j.coordinates[1])
            k = add(k, x_to_y, 0, j.name, j.coordinates[2], j.child, _P_Y.T)
            last[j.child] = (k, _P_Y.T)
    return Skeleton(structure, tuple(joints), tuple(frames), tuple(coords), end_points,
                    lengths, geometry_source, tuple(notes))
