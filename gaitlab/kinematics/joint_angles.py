"""Joint angles on the skeleton, as the method describes (Pronost & Dumont 2007, §5.1).

For every frame at once (compiled loops over the frames, :mod:`._kernels`; no per-frame
Python loop):

* the **root** (pelvis) takes the anatomical pelvis frame (ASIS and sacrum, ISB);
* a **pin** joint's angle is the angle between the parent's and the child's limb vectors
  (``arccos`` of the dot product of the normalised vectors) measured about the pin axis,
  added to the rest value: it is computed as ``atan2`` of the child's limb vector in the
  parent's rest frame, which is that ``arccos`` with its sign (flexion or extension)
  whenever the vector lies in the pin's plane, and stays defined when it does not;
* a **spherical** joint's rotation points the child's long axis at its distal centre; the
  rotation about that axis (which the centres leave free) is chosen as the method says:
  - when the next joint is a pin: the rotation that puts the pin's axis at right angles
    to the plane of the two limb vectors, so the pin reaches the next centre exactly
    (frames where that plane is undefined -- the limb nearly straight, under
    :data:`PIN_PLANE_MIN_DEG` -- take the minimal rotation from their reliable
    neighbours);
  - otherwise: the minimal rotation relative to the previous frame (parallel transport of
    the child's axes along the path of its long axis, in the parent's frame); the one
    constant this leaves free is set from the segment's medio-lateral markers when the
    marker set has them (the least-squares offset over the trial), else to zero twist;
  - a segment with two or more child centres (the trunk: neck and shoulders) takes the
    rotation that best fits all of them (least squares);
* with a static trial, its posture is the **rest posture** of the knees, ankles and
  elbows (their angles are zero in quiet standing, as labs calibrate them); without one,
  the rest posture is anatomical (straight limb, foot's long axis at right angles to the
  shank).

Angles follow OpenSim's full-body conventions (body axes x forwards, y up, z right;
Z-X-Y body-fixed sequences; knee negative in flexion, ankle positive in dorsiflexion; left
adduction and rotation mirrored).  The reconstruction error of each limb is the distance
between its distal centre as the skeleton's forward kinematics places it and as the
markers give it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from gaitlab.frozen import make_frozen
from gaitlab.kinematics import _kernels
from gaitlab.lazy import LazyMapping
from gaitlab.model import _soa as soa
from gaitlab.model.joint_centres import CentreSet
from gaitlab.model.skeleton import (
    OPENSIM_GROUND,
    TOPOLOGY,
    JointSpec,
    Skeleton,
    SkeletonJoint,
    build_skeleton,
    euler_zxy,
    rot_z,
)
from gaitlab.stacking import stack

__all__ = [
    "PIN_PLANE_MIN_DEG",
    "PIN_CAPABLE",
    "SegmentFrames",
    "JointAngles",
    "solve_frames",
    "rest_posture",
    "reconstruct",
    "joint_variables",
    "opensim_coordinates",
    "supported",
    "geometry",
    "LIMB_ENDS",
    "mean_rotation",
    "limb_difference_cm",
]

#: Below this angle between two limb vectors (deg) their plane is too ill-defined to set
#: the rotation of the proximal spherical joint.
PIN_PLANE_MIN_DEG = 10.0

#: The joints that are pins in the 26-dof structure.
PIN_CAPABLE = ("knee_r", "knee_l", "ankle_r", "ankle_l", "elbow_r", "elbow_l")

#: The joints whose rest posture is the static trial's: knees and elbows are straight in
#: quiet standing.  (The ankle keeps its anatomical zero -- sole at right angles to the
#: shank -- with the sole's direction calibrated flat on the floor in the static trial, so
#: the standing dorsiflexion is kept.)
STATIC_REST = ("knee_r", "knee_l", "elbow_r", "elbow_l")


def _mt(a: np.ndarray) -> np.ndarray:
    return np.swapaxes(a, -1, -2)


# The solver works components first (vectors (3, ...), matrices (3, 3, ...): see
# gaitlab.model._soa), each joint and its left twin in one compiled call (._kernels).
# The numpy form of the minimal rotation below is kept for the package's users and the
# tests (it is the formula the kernels compile).

# [v]x (9 entries) as a linear map of v, and the identity's entries.
_SKEW9 = np.zeros((9, 3))
_SKEW9[1, 2], _SKEW9[2, 1], _SKEW9[3, 2] = -1.0, 1.0, 1.0
_SKEW9[5, 0], _SKEW9[6, 1], _SKEW9[7, 0] = -1.0, -1.0, 1.0
_EYE9 = np.eye(3).reshape(9, 1)


def _s_rotation_from_axis(v: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``I + [v]x + [v]x^2 / (1 + c)`` for ``v (3, ...)``, ``c (...)``, as
    ``(1 - h |v|^2) I + h v v^T + [v]x`` with ``h = 1 / (1 + c)``: ``(3, 3, ...)``."""
    rest = v.shape[1:]
    h = 1.0 / (1.0 + c)
    hv = h * v
    flat = v.reshape(3, -1)
    diag = (1.0 - (hv * v).sum(axis=0)).reshape(1, -1)
    r = (hv[:, None] * v[None, :]).reshape(9, -1) + _EYE9 * diag + soa.times_columns(_SKEW9, flat)
    return r.reshape((3, 3) + rest)


def _s_min_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vectors ``a`` onto ``b`` ``(3, ...)``."""
    return _s_rotation_from_axis(soa.cross(a, b), soa.dot(a, b))


def _min_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vectors ``a`` onto ``b`` (broadcast), ``(..., 3, 3)``.

    ``R = I + [v]x + [v]x^2 / (1 + c)`` with ``v = a x b``, ``c = a . b`` (undefined for
    opposite vectors).
    """
    a, b = np.broadcast_arrays(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    return soa.frames_matrices(_s_min_rotation(soa.vectors(a), soa.vectors(b)))


def mean_rotation(r: np.ndarray) -> np.ndarray:
    """Chordal mean of rotations ``(n, 3, 3)`` (NaN frames ignored), ``(3, 3)``."""
    ok = np.isfinite(r).all(axis=(1, 2))
    if not ok.any():
        return np.eye(3)
    m = r[ok].mean(axis=0)
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


@dataclass(frozen=True, eq=False)
class SegmentFrames:
    """Segment axes and origins solved for every frame (canonical lab axes).

    rotation: segment -> ``(n, 3, 3)`` (columns x, y, z); origin: segment -> ``(n, 3)``;
    relative: joint -> ``(n, 3, 3)`` the child in its parent's rest frame (the joint's
    own rotation); pin: joint -> ``(n,)`` rad, the pin angle; axial: joint -> how its
    rotation about the long axis was chosen (for the report).
    """

    structure: int
    rotation: dict[str, np.ndarray]
    origin: dict[str, np.ndarray]
    relative: dict[str, np.ndarray]
    pin: dict[str, np.ndarray]
    axial: dict[str, str]
    kinds: dict[str, str]
    riding: dict[str, str]


_CHILDREN: dict[str, list[JointSpec]] = {}
for _spec in TOPOLOGY:
    _CHILDREN.setdefault(_spec.parent, []).append(_spec)
_SPEC_OF = {j.child: j for j in TOPOLOGY}
# Each right joint's left twin (solved together: the same rules on the other side).
_MIRROR = {j.name: next(k for k in TOPOLOGY if k.name == j.name[:-2] + "_l")
           for j in TOPOLOGY if j.name.endswith("_r")}


def _children(seg: str) -> list[JointSpec]:
    return _CHILDREN.get(seg, [])


def _has_long_dir(spec: JointSpec, cs: CentreSet) -> bool:
    """Whether the child's long axis is defined (see :meth:`_Soa.long_dir`)."""
    if spec.centre not in cs.centres:
        return False
    if spec.long == "x" and spec.child in cs.long_refs:
        return True
    return bool(spec.distal) and spec.distal in cs.centres


def supported(cs: CentreSet) -> dict[str, str]:
    """Segment -> why it rides on its parent, for every segment the markers cannot solve."""
    riding: dict[str, str] = {}
    for spec in TOPOLOGY:
        if spec.parent in riding:
            riding[spec.child] = f"its parent {spec.parent} rides"
            continue
        if spec.kind38 == "fixed":
            riding[spec.child] = "fixed joint in the structure (no markers for its own dofs)"
            continue
        if not _has_long_dir(spec, cs):
            lack = [p for p in (spec.centre, spec.distal) if p and p not in cs.centres]
            why = []
            for p in lack:
                lm = cs.missing.get(p)
                why.append(f"{p} (lacking {', '.join(lm)})" if lm else p)
            riding[spec.child] = "no " + "; no ".join(why) if why else "no long axis"
    return riding


def solve_frames(
    cs: CentreSet,
    structure: int,
    rest: dict[str, np.ndarray] | None = None,
    child_offsets: dict[str, dict[str, np.ndarray]] | None = None,
    only: tuple[str, ...] | None = None,
) -> SegmentFrames:
    """Segment axes of every frame, joint by joint from the pelvis down (see module doc).

    rest: joint -> rest rotation (default identity); child_offsets: segment -> point ->
    ``(3,)`` offsets of its child centres in its axes, used by segments with several child
    centres (the trunk); without them the anatomical frame is used.  only: solve these
    joints and the joints above them, no others (their dictionaries hold only those).
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        return _solve_frames(cs, structure, rest or {}, child_offsets, only)


def _rule(spec: JointSpec, cs: CentreSet, structure: int, riding: dict[str, str],
          child_offsets: dict[str, dict[str, np.ndarray]] | None) -> tuple:
    """How a solved joint is solved: ``("pin",)`` or ``("ball", rule, data)`` where rule 1
    fits several child centres (data: their names), rule 2 follows a pin (data: that
    pin's joint), rule 3 is the minimal rotation between frames (see :mod:`._kernels`)."""
    if spec.kind(structure) == "pin":
        return ("pin",)
    kids = [k for k in _children(spec.child) if k.child not in riding or k.kind38 == "fixed"]
    kid_centres = [k.centre for k in kids if k.centre in cs.centres]
    if spec.distal and spec.distal in cs.centres and spec.distal not in kid_centres:
        kid_centres.append(spec.distal)
    offsets = (child_offsets or {}).get(spec.child)
    if offsets is not None and len([c for c in kid_centres if c in offsets]) >= 2:
        return ("ball", 1, tuple(c for c in kid_centres if c in offsets))
    nxt = [k for k in kids if k.kind(structure) == "pin" and k.child not in riding]
    if nxt:
        return ("ball", 2, nxt[0])
    return ("ball", 3, None)


class _Soa:
    """Components-first copies of a centre set's arrays, each made once, on demand: the
    centres ``(3, centres, n)``, the segments' long axes ``(3, axes, n)`` and their
    medio-lateral references ``(3, refs, n)``, with each one's row."""

    def __init__(self, cs: CentreSet):
        self.cs = cs
        self._centres: np.ndarray | None = None
        self._col: dict[str, int] = {}
        self._long: np.ndarray | None = None
        self.long_row: dict[str, int] = {}  # joint -> its child's long axis
        self._right: np.ndarray | None = None
        self.right_row: dict[str, int] = {}  # segment -> its medio-lateral reference

    def centre(self, name: str) -> np.ndarray:
        if self._centres is None:  # every centre converted in one copy
            names = list(self.cs.centres)
            self._centres = soa.vectors(stack([self.cs.centres[k] for k in names]))
            self._col = {k: i for i, k in enumerate(names)}
        return self._centres[:, self._col[name]]

    @property
    def long(self) -> np.ndarray:
        """World direction of each child's long axis (unit; row: :attr:`long_row`): y
        from the distal to the proximal centre (to the distal one for the trunk and
        head); the foot's x along its heel-to-toe reference, else from the ankle to the
        toe."""
        if self._long is None:
            cs = self.cs
            self.centre(next(iter(cs.centres)))
            tail, head, names, refs = [], [], [], []
            for spec in TOPOLOGY:
                if spec.centre not in cs.centres:
                    continue
                if spec.long == "x" and spec.child in cs.long_refs:
                    refs.append(spec)
                elif spec.distal and spec.distal in cs.centres:
                    c, e = self._col[spec.centre], self._col[spec.distal]
                    toward = spec.long == "x" or spec.y_toward == "distal"
                    tail.append(c if toward else e)
                    head.append(e if toward else c)
                    names.append(spec.name)
            block = self._centres
            diff = block[:, head] - block[:, tail]
            if refs:
                diff = np.concatenate([diff, soa.vectors(stack(
                    [cs.long_refs[s.child] for s in refs]))], axis=1)
            self._long = soa.unit(diff)
            self.long_row = {k: i for i, k in enumerate(names + [s.name for s in refs])}
        return self._long

    @property
    def right(self) -> np.ndarray:
        """The segments' medio-lateral references (``cs.right_refs``, not normalised;
        row: :attr:`right_row`)."""
        if self._right is None:
            segs = list(self.cs.right_refs)
            self._right = (soa.vectors(stack([self.cs.right_refs[s] for s in segs]))
                           if segs else np.zeros((3, 0, self.cs.n_frames)))
            self.right_row = {s: i for i, s in enumerate(segs)}
        return self._right


def _needed(only: tuple[str, ...] | None) -> set[str] | None:
    """The joints to solve for ``only``: those and every joint above them."""
    if only is None:
        return None
    needed: set[str] = set()
    for name in only:
        spec = next((j for j in TOPOLOGY if j.name == name), None)
        while spec is not None:
            needed.add(spec.name)
            spec = _SPEC_OF.get(spec.parent)
    return needed


#: Rows of the solver's arrays: segments (pelvis first) and joints, in the topology's order.
_SEG_ROW = {"pelvis": 0, **{j.child: i + 1 for i, j in enumerate(TOPOLOGY)}}
_JOINT_ROW = {j.name: i for i, j in enumerate(TOPOLOGY)}


def _solve_frames(cs: CentreSet, structure: int, rest: dict[str, np.ndarray],
                  child_offsets: dict[str, dict[str, np.ndarray]] | None,
                  only: tuple[str, ...] | None = None) -> SegmentFrames:
    n = cs.n_frames
    riding = supported(cs)
    needed = _needed(only)
    data = _Soa(cs)
    # every segment's axes and joint's rotation, components first (see ._kernels)
    rot = np.empty((3, 3, len(_SEG_ROW), n))
    rot[:, :, 0] = soa.matrices(cs.pelvis_rotation)
    rel = np.empty((3, 3, len(TOPOLOGY), n))
    rests = np.empty((len(TOPOLOGY), 3, 3))
    has_rest = np.zeros(len(TOPOLOGY), dtype=bool)
    for name, r in rest.items():
        if name in _JOINT_ROW:
            rests[_JOINT_ROW[name]], has_rest[_JOINT_ROW[name]] = r, True
    arrays = (rot, rel, rests, has_rest)
    org: dict[str, np.ndarray] = {"pelvis": cs.pelvis_origin}
    pin: dict[str, np.ndarray] = {}
    axial: dict[str, str] = {}
    kinds: dict[str, str] = {}
    rules = {spec.name: _rule(spec, cs, structure, riding, child_offsets)
             for spec in TOPOLOGY if spec.child not in riding}
    done: set[str] = set() if needed is None else {j.name for j in TOPOLOGY} - needed
    for spec in TOPOLOGY:
        if spec.name in done:
            continue
        done.add(spec.name)
        if spec.child in riding:
            kinds[spec.name] = "fixed"
            _kernels.fixed_joint(rot, rests, has_rest, _SEG_ROW[spec.parent],
                                 _SEG_ROW[spec.child], _JOINT_ROW[spec.name])
            org[spec.child] = (cs.centres[spec.centre] if spec.centre in cs.centres
                               else np.full((n, 3), np.nan))
            continue
        group = [spec]
        mate = _MIRROR.get(spec.name)
        # Both sides at once when the left twin can be solved now by the same rule.
        if (mate is not None and mate.name not in done and mate.child not in riding
                and mate.parent in org and rules[mate.name][:2] == rules[spec.name][:2]
                and rules[spec.name][1:2] != (1,)):
            group.append(mate)
            done.add(mate.name)
        _solve_group(group, data, structure, rules, child_offsets, arrays, org, pin,
                     axial, kinds)
    # frames-first dictionaries in the topology's order, whichever order they were solved;
    # the rotations converted in one copy each (each entry a contiguous (n, 3, 3) block)
    solved = [j for j in TOPOLOGY if j.name in kinds]
    segs = ("pelvis", *(j.child for j in solved))
    rot_f = np.moveaxis(rot, (0, 1), (-2, -1)).copy()
    moving = [j.name for j in solved if kinds[j.name] != "fixed"]
    rel_f = np.moveaxis(rel, (0, 1), (-2, -1)).copy() if moving else None
    eye = np.broadcast_to(np.eye(3), (n, 3, 3))
    return SegmentFrames(
        structure,
        {k: rot_f[_SEG_ROW[k]] for k in segs},
        {k: org[k] for k in segs},
        {j.name: rel_f[_JOINT_ROW[j.name]] if kinds[j.name] != "fixed" else eye.copy()
         for j in solved},
        {j.name: pin[j.name] for j in solved if j.name in pin},
        {j.name: axial[j.name] for j in solved if j.name in axial},
        {j.name: kinds[j.name] for j in solved},
        riding,
    )


def _solve_group(group, data, structure, rules, child_offsets, arrays, org, pin, axial,
                 kinds) -> None:
    """Solve joints that share their rule (a joint and its left twin) in one compiled
    call (see :mod:`._kernels`), into ``arrays`` (rot, rel, rests, has_rest)."""
    spec0 = group[0]
    kind = spec0.kind(structure)
    long_y = spec0.long == "y"
    for spec in group:
        kinds[spec.name] = kind
        org[spec.child] = data.cs.centres[spec.centre]
    long = data.long
    parents = np.array([_SEG_ROW[s.parent] for s in group])
    children = np.array([_SEG_ROW[s.child] for s in group])
    joints = np.array([_JOINT_ROW[s.name] for s in group])
    axes = np.array([data.long_row[s.name] for s in group])
    rule = rules[spec0.name]
    if kind == "pin":
        q = _kernels.pin_joints(*arrays, long, parents, children, joints, axes, long_y)
        for b, spec in enumerate(group):
            pin[spec.name] = q[b]
            axial[spec.name] = "pin"
    elif rule[1] == 1:
        # 1. several child centres: least-squares fit of all of them (the trunk)
        names = rule[2]
        origin = data.centre(spec0.centre)
        rel_c = stack([data.centre(c) - origin for c in names], axis=1)  # (3, k, n)
        offsets = np.array([child_offsets[spec0.child][c] for c in names], dtype=float)
        _kernels.trunk_joint(*arrays, long, parents[0], children[0], joints[0], axes[0],
                             rel_c, offsets, long_y)
        axial[spec0.name] = "least-squares fit of its child centres " + ", ".join(names)
    else:
        # 2. a pin follows: its axis at right angles to the plane of the limb vectors;
        # 3. (or) the minimal rotation between frames, offset from the markers if any
        pin_next = rule[1] == 2
        nexts = [rules[s.name][2] for s in group] if pin_next else []
        next_axes = np.array([data.long_row[k.name] for k in nexts] if pin_next else axes)
        right = data.right
        right_rows = np.array([data.right_row.get(s.child, -1) for s in group])
        reliable, fitted = _kernels.ball_joints(
            *arrays, long, right, parents, children, joints, axes, next_axes, right_rows,
            long_y, pin_next, float(np.sin(np.radians(PIN_PLANE_MIN_DEG))))
        for b, spec in enumerate(group):
            if reliable[b]:
                k = nexts[b]
                how = (f"pin {k.name} reaches {k.distal}: its axis normal to the plane of "
                       f"the limb vectors in {100 * reliable[b]:.0f} % of frames, minimal "
                       "rotation between")
            elif fitted[b]:
                how = ("minimal rotation relative to the previous frame, offset fitted to "
                       "the medio-lateral markers")
            else:
                how = "minimal rotation relative to the previous frame, zero initial twist"
            axial[spec.name] = how


def rest_posture(static_frames: SegmentFrames) -> dict[str, np.ndarray]:
    """Rest rotations of :data:`STATIC_REST` joints: their mean posture in the static trial."""
    rest: dict[str, np.ndarray] = {}
    for name in STATIC_REST:
        if static_frames.kinds.get(name) in ("pin", "ball"):
            rel = static_frames.relative[name]
            if static_frames.kinds[name] == "pin":
                q = static_frames.pin[name]
                q = q[np.isfinite(q)]
                if q.size:
                    rest[name] = rot_z(float(np.arctan2(np.sin(q).mean(), np.cos(q).mean())))
            else:
                rest[name] = mean_rotation(rel)
    return rest


# --------------------------------------------------------------------------- result
@dataclass(frozen=True, eq=False)
class JointAngles:
    """Joint angles of one trial on its skeleton.

    q: ``(n, n_dof)`` DH joint variables (rad; the root's translations in m, canonical
    axes), in the order of ``skeleton.coordinates``; frames: the solved segment axes;
    coordinates: OpenSim-named values, ``name -> (n,)`` in degrees (pelvis_t*: m, in the
    OpenSim ground = canonical forwards, up, right); error_m: limb -> ``(n,)`` distance
    between the skeleton's and the markers' distal centre, m.  rest / child_offsets: what
    :func:`solve_frames` needs to solve further frames of the same subject (per-frame
    work only: ``solve_frames(cs, structure, ja.rest, ja.child_offsets)`` then
    :func:`joint_variables`).  pose: ``skeleton.forward_kinematics(q)``, the segments'
    rotations and origins (m) the reconstruction error was measured with.  fk_points:
    the skeleton's points at ``pose``, ``name -> (n, 3)`` m; :func:`reconstruct` gives
    it and ``error_m`` as mappings computed when first read.
    """

    time: np.ndarray
    skeleton: Skeleton
    q: np.ndarray
    frames: SegmentFrames
    coordinates: dict[str, np.ndarray]
    error_m: Mapping[str, np.ndarray]
    fk_points: Mapping[str, np.ndarray]
    notes: tuple[str, ...] = field(default_factory=tuple)
    rest: dict[str, np.ndarray] = field(default_factory=dict)
    child_offsets: dict[str, dict[str, np.ndarray]] | None = None
    pose: tuple[dict[str, np.ndarray], dict[str, np.ndarray]] | None = None

    def error_cm(self) -> dict[str, float]:
        """Mean reconstruction error per limb, cm (frames where it is defined)."""
        keys, e = self._errors()
        return dict(zip(keys, (float(v) for v in np.nanmean(e, axis=1) * 100.0),
                        strict=True)) if keys else {}

    def error_max_cm(self) -> dict[str, float]:
        """Largest reconstruction error per limb, cm."""
        keys, e = self._errors()
        return dict(zip(keys, (float(v) for v in np.nanmax(e, axis=1) * 100.0),
                        strict=True)) if keys else {}

    def _errors(self) -> tuple[list[str], np.ndarray]:
        # the limbs defined somewhere, stacked: each row reduced as its own array would
        # be (a mean or a maximum per limb, one call for all)
        items = list(self.error_m.items())
        try:
            block = stack([v for _, v in items]) if items else None
        except ValueError:  # of unequal lengths
            block = None
        if block is None or block.ndim != 2:
            keys = [k for k, v in items if np.isfinite(v).any()]
            if not keys:
                return [], np.empty((0, 0))
            return keys, stack([self.error_m[k] for k in keys])
        seen = np.isfinite(block).any(axis=1)
        keys = [k for (k, _), s in zip(items, seen, strict=True) if s]
        if not keys:
            return [], np.empty((0, 0))
        return keys, block[seen]


#: Segments whose geometry a static trial gives (the others keep the motion's).
_LEG_GEOMETRY = ("pelvis", "thigh_r", "shank_r", "foot_r", "thigh_l", "shank_l", "foot_l")
#: Joint -> its parent segment.
_PARENT = {spec.name: spec.parent for spec in TOPOLOGY}

#: Limb -> the centre at its distal end whose reconstruction error is reported.
LIMB_ENDS = {
    "thigh_r": "knee_r", "shank_r": "ankle_r", "foot_r": "toe_r",
    "thigh_l": "knee_l", "shank_l": "ankle_l", "foot_l": "toe_l",
    "trunk": "neck", "upper_arm_r": "elbow_r", "forearm_r": "wrist_r",
    "upper_arm_l": "elbow_l", "forearm_l": "wrist_l", "head": "head_top",
}


def _local_mean(rot: np.ndarray, origin: np.ndarray, point: np.ndarray) -> np.ndarray:
    v = np.einsum("nji,nj->ni", rot, point - origin)
    ok = np.isfinite(v).all(axis=1)
    return v[ok].mean(axis=0) if ok.any() else np.full(3, np.nan)


def _segment_points(frames: SegmentFrames, cs: CentreSet, seg: str) -> dict[str, np.ndarray]:
    """``geometry(frames, cs)[1][seg]`` for one segment (frames need only reach it)."""
    points: dict[str, np.ndarray] = {}
    if seg not in frames.rotation:
        return points
    rot, org = frames.rotation[seg], frames.origin[seg]
    with np.errstate(invalid="ignore"):
        for spec in TOPOLOGY:
            if spec.parent == seg and spec.centre in cs.centres:
                points[spec.centre] = _local_mean(rot, org, cs.centres[spec.centre])
            if (spec.child == seg and spec.distal and spec.distal in cs.centres
                    and spec.centre in cs.centres):
                points[spec.distal] = _local_mean(rot, org, cs.centres[spec.distal])
        if seg in cs.long_origins:
            points["heel"] = _local_mean(rot, org, cs.long_origins[seg])
    return points


def _local_means(rot: np.ndarray, origin: np.ndarray, points: list[np.ndarray]
                 ) -> list[np.ndarray]:
    """:func:`_local_mean` of several points ``(n, 3)`` in one segment's axes.

    Short trials: one product for all the points; where every frame of every point is
    defined (the usual case) one mean over the frames, which adds the frames in the same
    order as a point's own mean (a reduction across rows), else each point's own.
    """
    if rot.ndim == 3 and rot.shape[1:] == (3, 3) and origin.ndim == 2:
        # compiled: the same products, sums and divisions as below
        out = _kernels.local_means(rot, origin, stack(points))
        return list(out)
    if len(points) == 1 or rot.shape[0] * len(points) > 20_000:
        # long trials: the stacked product's broadcasting costs more than the calls
        return [_local_mean(rot, origin, p) for p in points]
    v = np.einsum("nji,nkj->nki", rot, stack(points, axis=1) - origin[:, None, :])
    ok = np.isfinite(v).all(axis=2)
    if ok.all():
        return list(v.mean(axis=0))
    return [v[ok[:, k], k].mean(axis=0) if ok[:, k].any() else np.full(3, np.nan)
            for k in range(len(points))]


def geometry(frames: SegmentFrames, cs: CentreSet,
             known: StaticGeometry | None = None) -> tuple[
        dict[str, np.ndarray], dict[str, dict[str, np.ndarray]], dict[str, float]]:
    """Joint offsets in parent axes, segment points in own axes, lengths: frame means.

    known: a static geometry whose pelvis and legs replace the motion's (as
    :func:`reconstruct` takes them): its offsets, points and lengths of those segments
    are taken from it, in their places, instead of averaged over the motion (each mean
    is its own point's, so the others are the same).
    """
    taken = _LegGeometry(known)
    offsets: dict[str, np.ndarray] = {}
    points: dict[str, dict[str, np.ndarray]] = {s: {} for s in frames.rotation}
    lengths: dict[str, float] = {}
    # segment -> the points to average in its axes: (offset joint or None, name, point,
    # whether ``known`` gives it)
    wanted: dict[str, list[tuple[str | None, str, np.ndarray, bool]]] = {}
    spans: list[tuple[str, str, str]] = []  # (segment, distal centre, proximal centre)
    with np.errstate(invalid="ignore"):
        for spec in TOPOLOGY:
            if spec.centre in cs.centres:
                wanted.setdefault(spec.parent, []).append(
                    (spec.name, spec.centre, cs.centres[spec.centre],
                     taken.point(spec.parent, spec.centre) and taken.offset(spec.name)))
            if spec.distal and spec.distal in cs.centres and spec.centre in cs.centres:
                wanted.setdefault(spec.child, []).append(
                    (None, spec.distal, cs.centres[spec.distal],
                     taken.point(spec.child, spec.distal)))
                spans.append((spec.child, spec.distal, spec.centre))
        measured = [sp for sp in spans if not taken.length(sp[0])]
        means = iter(())
        if measured:
            # every segment's mean length in one norm and one mean (each row of the
            # stack reduced as its own array would be)
            d = stack([cs.centres[a] - cs.centres[b] for _, a, b in measured])
            means = iter(np.nanmean(np.linalg.norm(d, axis=2), axis=1))
        for child, _, _ in spans:
            lengths[child] = known.lengths[child] if taken.length(child) else float(
                next(means))
        for seg, start in cs.long_origins.items():
            if seg in frames.rotation:
                wanted.setdefault(seg, []).append((None, "heel", start,
                                                   taken.point(seg, "heel")))
        for seg, jobs in wanted.items():
            todo = [p for _, _, p, given in jobs if not given]
            means = iter(_local_means(frames.rotation[seg], frames.origin[seg], todo)
                         if todo else ())
            for joint, name, _, given in jobs:
                loc = known.points[seg][name] if given else next(means)
                if joint is not None:
                    offsets[joint] = known.offsets[joint] if given else loc
                points[seg][name] = loc
    return offsets, points, lengths


class _LegGeometry:
    """Which of the pelvis' and legs' means :func:`reconstruct` takes from a static
    geometry (``known``; None: none)."""

    def __init__(self, known: StaticGeometry | None):
        self.known = known

    def point(self, seg: str, name: str) -> bool:
        k = self.known
        return k is not None and seg in _LEG_GEOMETRY and name in k.points.get(seg, {})

    def offset(self, joint: str) -> bool:
        k = self.known
        return k is not None and joint in k.offsets and _PARENT[joint] in _LEG_GEOMETRY

    def length(self, seg: str) -> bool:
        k = self.known
        return k is not None and seg in _LEG_GEOMETRY and seg in k.lengths


@dataclass(frozen=True, eq=False)
class StaticGeometry:
    """What :func:`reconstruct` takes from a static trial, for one structure.

    rest: rest rotations of :data:`STATIC_REST` joints (static posture); static_rest:
    those plus the static feet's ankle rest (the sole at right angles to the shank);
    trunk_offsets: the trunk's child centres in its axes (m); frames: the static trial's
    solved segment frames; offsets / points / lengths: its mean geometry (m, as
    :func:`geometry` returns).  Depends on the static trial and the structure only, so a
    subject calibrated once serves every trial (:func:`static_geometry`).
    """

    structure: int
    rest: dict[str, np.ndarray]
    static_rest: dict[str, np.ndarray]
    trunk_offsets: dict[str, dict[str, np.ndarray]]
    frames: SegmentFrames
    offsets: dict[str, np.ndarray]
    points: dict[str, dict[str, np.ndarray]]
    lengths: dict[str, float]


def static_geometry(static: CentreSet, structure: int = 38) -> StaticGeometry:
    """The static trial's rest posture and geometry for ``structure`` (38 or 26)."""
    if structure not in (38, 26):
        raise ValueError("structure must be 38 or 26")
    rest = rest_posture(solve_frames(static, structure, only=STATIC_REST))
    static_rest = dict(rest)
    for side in ("r", "l"):
        sb = static.foot_pitch.get(f"foot_{side}", (0.0, ""))[0]
        static_rest[f"ankle_{side}"] = rot_z(-sb)
    # the trunk's child centres in its anatomical frame (no offsets yet): the lumbar only
    first = solve_frames(static, structure, static_rest, only=("lumbar",))
    trunk_offsets = {"trunk": _segment_points(first, static, "trunk")}
    frames = solve_frames(static, structure, static_rest, trunk_offsets)
    offsets, points, lengths = geometry(frames, static)
    return StaticGeometry(structure, rest, static_rest, trunk_offsets, frames, offsets,
                          points, lengths)


def reconstruct(
    cs: CentreSet,
    structure: int = 38,
    static: CentreSet | StaticGeometry | None = None,
    riding_geometry: dict[str, tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]]
    | None = None,
    time: np.ndarray | None = None,
) -> JointAngles:
    """Solve the joint angles of a trial and build its skeleton (see module doc).

    static: the static trial's centres (same marker set), or their
    :func:`static_geometry` for this structure (computed once for many trials: the same
    result): its posture gives the rest rotations of knees, ankles and elbows and its
    mean geometry the translation parameters; otherwise they are averaged over the motion.
    riding_geometry: joint -> (offset in parent axes, rest rotation, points of the child in
    its axes) for segments that may ride (their geometry cannot come from markers; the
    analysis estimates it from the stature); measured values are kept when they exist.
    """
    if structure not in (38, 26):
        raise ValueError("structure must be 38 or 26")
    if isinstance(static, CentreSet):
        static = static_geometry(static, structure)
    elif static is not None and static.structure != structure:
        raise ValueError(f"static geometry of the {static.structure}-dof structure given "
                         f"for {structure}")
    notes: list[str] = []
    rest: dict[str, np.ndarray] = {}
    trunk_offsets = None
    if static is not None:
        rest = dict(static.rest)
        notes.append("rest posture of " + ", ".join(sorted(rest))
                     + " from the static trial (angles zero in quiet standing)")
    # The ankle's rest value: the sole, not the foot's long reference, is at right angles
    # to the shank at 0 deg (see CentreSet.foot_pitch).
    for side in ("r", "l"):
        beta = cs.foot_pitch.get(f"foot_{side}", (0.0, ""))[0]
        if beta:
            rest[f"ankle_{side}"] = rot_z(-beta)
    if static is not None:
        trunk_offsets = static.trunk_offsets
    else:
        # the trunk's child centres in its anatomical frame (no offsets yet): the lumbar
        first = solve_frames(cs, structure, rest, only=("lumbar",))
        trunk_offsets = {"trunk": _segment_points(first, cs, "trunk")}
    frames = solve_frames(cs, structure, rest, trunk_offsets)
    offsets, points, lengths = geometry(frames, cs, static)
    geo_source = "averaged over the motion"
    if static is not None:
        # Pelvis and legs from the static trial; trunk, head and arms keep the motion's
        # geometry (static trials often hold the arms abducted, which lifts the acromion
        # markers and the shoulder centres built on them).
        s_off, s_pts, s_len = static.offsets, static.points, static.lengths
        for spec in TOPOLOGY:
            if spec.parent in _LEG_GEOMETRY and spec.name in s_off:
                offsets[spec.name] = s_off[spec.name]
        for seg in _LEG_GEOMETRY:
            points[seg] = {**points.get(seg, {}), **s_pts.get(seg, {})}
        lengths.update({k: v for k, v in s_len.items() if k in _LEG_GEOMETRY})
        geo_source = ("pelvis and legs from the static trial, trunk, head and arms "
                      "averaged over the motion")

    # Skeleton joints
    joints: list[SkeletonJoint] = [SkeletonJoint(
        None, "ground_pelvis", None, "pelvis", "free", np.zeros(3), np.eye(3),
        ("root.rz", "root.rx", "root.ry", "root.tx", "root.ty", "root.tz"))]
    riding_geometry = riding_geometry or {}
    for spec in TOPOLOGY:
        kind = frames.kinds[spec.name]
        ride = spec.child in frames.riding
        r_rest = rest.get(spec.name)
        if r_rest is None:
            r_rest = np.eye(3)
        off = offsets.get(spec.name)
        if spec.name in riding_geometry:
            g_off, g_rest, g_pts = riding_geometry[spec.name]
            if off is None or not _all_finite(off):
                off = g_off
            if ride:
                r_rest = g_rest
            own = points.setdefault(spec.child, {})
            for k, v in g_pts.items():
                if k not in own or not _all_finite(own[k]):
                    own[k] = np.asarray(v, dtype=float)
        if off is None or not _all_finite(off):
            off = np.zeros(3)
        if kind == "pin":
            coords = (f"{spec.name}.rz",)
        elif kind == "ball":
            coords = (f"{spec.name}.rz", f"{spec.name}.rx", f"{spec.name}.ry")
        else:
            coords = ()
        reason = frames.riding.get(spec.child, "") if ride else ""
        joints.append(make_frozen(SkeletonJoint, spec, spec.name, spec.parent, spec.child,
                                  kind, off, r_rest, coords, ride and spec.kind38 != "fixed",
                                  reason))
    for j in joints:
        if j.riding:
            notes.append(f"{j.child} rides rigidly on {j.parent}: {j.reason}")
    skel = build_skeleton(structure, joints, points, lengths, geo_source, notes)

    n = cs.n_frames
    q = joint_variables(skel, frames, cs)

    # Reconstruction error: forward kinematics against the measured centres.  The
    # skeleton's points and the errors are made when first read (~0.35 ms: an analysis
    # that writes no report and draws nothing never reads them).
    pose = skel.forward_kinematics(q)
    fk = LazyMapping(lambda: skel.points_of_pose(*pose))
    err = LazyMapping(lambda: _reconstruction_errors(fk, cs, frames))

    coords = opensim_coordinates(skel, q, frames)
    t = time if time is not None else np.arange(n) / cs.rate_hz
    for spec in TOPOLOGY:
        if spec.name in frames.axial and frames.kinds[spec.name] == "ball":
            notes.append(f"{spec.name}: {frames.axial[spec.name]}")
    return JointAngles(t, skel, q, frames, coords, err, fk, tuple(notes), rest,
                       trunk_offsets, pose)


def _all_finite(v: np.ndarray) -> bool:
    """``np.isfinite(v).all()``; of a 1-D array (a point, an offset) by its few values
    (numpy's two calls cost ~2 us on three numbers)."""
    if isinstance(v, np.ndarray) and v.ndim == 1 and v.size <= 8:
        return all(map(math.isfinite, v.tolist()))
    return bool(np.isfinite(v).all())


def _reconstruction_errors(fk: Mapping[str, np.ndarray], cs: CentreSet,
                           frames: SegmentFrames) -> dict[str, np.ndarray]:
    """Limb -> ``(n,)`` distance (m) between the skeleton's distal centre ``fk`` and the
    measured one, for the limbs that do not ride (and the head)."""
    err: dict[str, np.ndarray] = {}
    for limb, end in LIMB_ENDS.items():
        if limb in frames.riding and limb != "head":
            continue
        if end in fk and end in cs.centres:
            a, b = fk[end], cs.centres[end]
            if a.shape == b.shape and a.ndim == 2 and a.shape[1] == 3:
                # np.linalg.norm(a - b, axis=1), compiled
                err[limb] = _kernels.distances(np.asarray(a, float), np.asarray(b, float))
            else:
                err[limb] = np.linalg.norm(a - b, axis=1)
    return err


def joint_variables(skel: Skeleton, frames: SegmentFrames, cs: CentreSet) -> np.ndarray:
    """The DH joint variables ``(n, n_dof)`` of solved segment frames (rad; root in m)."""
    n = cs.n_frames
    q = np.full((n, skel.n_dof), np.nan)
    col = {c: i for i, c in enumerate(skel.coordinates)}
    q[:, [col["root.tx"], col["root.ty"], col["root.tz"]]] = cs.pelvis_origin
    pins = [j for j in skel.joints[1:] if j.kind == "pin"]
    if pins:
        q[:, [col[j.coordinates[0]] for j in pins]] = stack(
            [frames.pin[j.name] for j in pins], axis=1)
    # the root's and every spherical joint's Z-X-Y angles in one pass
    balls = [j for j in skel.joints[1:] if j.kind == "ball"]
    root = _mt(OPENSIM_GROUND)[None] @ cs.pelvis_rotation
    e = euler_zxy(stack([root] + [frames.relative[j.name] for j in balls], axis=1))
    cols = [col[c] for c in ("root.rz", "root.rx", "root.ry")] + [
        col[c] for j in balls for c in j.coordinates[:3]]
    q[:, cols] = e.reshape(n, -1)
    return q


def opensim_coordinates(skel: Skeleton, q: np.ndarray, frames: SegmentFrames
                        ) -> dict[str, np.ndarray]:
    """OpenSim-named coordinates (degrees; pelvis_t* in m, OpenSim ground axes)."""
    col = {c: i for i, c in enumerate(skel.coordinates)}
    out: dict[str, np.ndarray] = {}
    deg = np.degrees(np.ascontiguousarray(q.T))  # one row per coordinate
    out["pelvis_tilt"] = deg[col["root.rz"]]
    out["pelvis_list"] = deg[col["root.rx"]]
    out["pelvis_rotation"] = deg[col["root.ry"]]
    tr = q[:, [col["root.tx"], col["root.ty"], col["root.tz"]]] @ OPENSIM_GROUND
    out["pelvis_tx"], out["pelvis_ty"], out["pelvis_tz"] = tr.T
    for j in skel.joints[1:]:
        spec = j.spec
        if spec is None or not spec.coordinates:
            continue
        if j.kind == "pin":
            out[spec.coordinates[0]] = deg[col[j.coordinates[0]]]
        elif j.kind == "ball":
            # left adduction and rotation mirrored
            out[spec.coordinates[0]] = deg[col[j.coordinates[0]]]
            for name, c in zip(spec.coordinates[1:3], j.coordinates[1:3], strict=True):
                out[name] = -deg[col[c]] if spec.side < 0 else deg[col[c]]
        else:
            # a riding joint keeps its rest posture: its angles are zero
            count = {"ball": 3, "pin": 1}.get(spec.kind(skel.structure), 0)
            for name in spec.coordinates[:count]:
                out[name] = np.zeros(q.shape[0])
    return out


def limb_difference_cm(a: JointAngles, b: JointAngles) -> dict[str, float]:
    """Mean distance (cm) between two reconstructions' distal centres, per limb."""
    out: dict[str, float] = {}
    for limb, end in LIMB_ENDS.items():
        if end in a.fk_points and end in b.fk_points and limb in a.error_m and limb in b.error_m:
            dist = np.linalg.norm(a.fk_points[end] - b.fk_points[end], axis=1)
            if np.isfinite(dist).any():
                out[limb] = float(np.nanmean(dist) * 100.0)
    return out
