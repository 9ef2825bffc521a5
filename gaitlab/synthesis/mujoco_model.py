"""A MuJoCo model of gaitlab's biomechanical model, built with :class:`mujoco.MjSpec`.

The model mirrors the analysed subject one to one, so that a coordinate means the same
thing in gaitlab and in MuJoCo:

* **bodies**: one per skeleton segment, parents first; a body's frame is the segment's
  axes (x forwards, y up, z right) with its origin at the proximal joint centre; its
  mass, centre of mass and full inertia tensor are the segment's
  (:class:`~gaitlab.model.body_model.SegmentModel`, de Leva 1996);
* **root**: a free joint on the pelvis (position of the pelvis origin in canonical lab
  axes X forward, Y left, Z up; orientation as a quaternion);
* **joints** of the chosen structure: each spherical joint of the skeleton (hips,
  lumbar, shoulders; knees, ankles and elbows in the 38-dof structure) is three hinges
  about z, x then y of its rest frame -- exactly the skeleton's Z-X-Y sequence, so the
  hinge angles *are* gaitlab's joint coordinates (``hip_r.rz`` ...); a pin (the 26-dof
  knees, ankles, elbows) is one hinge about z; fixed and riding segments are welded.
  Three hinges rather than ``mjJNT_BALL``: their angles are the coordinates the
  analysis reports and tracks, one motor per coordinate acts on them directly, and
  walking never comes near the gimbal lock (adduction +-90 deg);
* **actuators**: one per hinge, a general actuator ``force = ctrl - kp q - kv qdot``
  (gain 1, bias ``(0, -kp, -kv)``): a motor whose joint PD is part of the actuator, so
  that MuJoCo's ``implicitfast`` integrator treats its damping implicitly (stable at a
  1 ms step with stiff gains); ``ctrl`` carries the feedforward torque plus
  ``kp q_ref + kv qdot_ref`` (:mod:`gaitlab.synthesis.controller`);
* **floor**: a plane at the capture's floor height; **feet**: four spheres of
  :data:`SPHERE_RADIUS_M` per foot (heel and forefoot, medial and lateral) on a sole
  calibrated from the motion -- by :func:`gaitlab.synthesis.reference.prepare_reference`
  (sole plane and rocker pivots from the stance frames), or by the simpler
  :func:`calibrate_soles` (each sphere's lowest point on the floor) -- a prototype found
  box feet chatter while spheres give a credible ground reaction.  Nothing else
  collides (no self-collision).

References to every element are kept (``MjCharacter.bodies``, ``.hinges``,
``.actuators``, ``.spheres``; dm_control style) and bound to the compiled model with
``model.bind``; nothing is looked up by name.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from gaitlab.errors import ParameterError, check_number
from gaitlab.gravity import GRAVITY_M_S2
from gaitlab.model.body_model import BodyModel, SegmentModel, Subject
from gaitlab.model.skeleton import (
    OPENSIM_GROUND,
    Skeleton,
    SkeletonJoint,
    euler_zxy,
    from_euler_zxy,
)

__all__ = [
    "SPHERE_RADIUS_M",
    "GRAVITY_M_S2",
    "ContactSettings",
    "SoleCalibration",
    "MjCharacter",
    "scale_character",
    "calibrate_soles",
    "build_mujoco_model",
    "quat_from_matrix",
    "matrix_from_quat",
]

#: Radius of the contact spheres under each foot, m.
SPHERE_RADIUS_M = 0.02

# Foot width at the heel and at the metatarsal heads as fractions of the heel-to-toe
# length (adult means: 26 cm foot, 6.5 cm heel, 10 cm forefoot; the spheres sit inside
# the outline by their radius).
_HEEL_HALF_WIDTH = 0.1
_FORE_HALF_WIDTH = 0.16

_AXES = {"rz": (0.0, 0.0, 1.0), "rx": (1.0, 0.0, 0.0), "ry": (0.0, 1.0, 0.0)}


@dataclass(frozen=True)
class ContactSettings:
    """Foot-floor contact: friction coefficient (sliding), MuJoCo ``solref`` time
    constant (s) and damping ratio, sphere radius (m)."""

    friction: float = 1.0
    timeconst_s: float = 0.01
    dampratio: float = 1.0
    radius_m: float = SPHERE_RADIUS_M

    def validate(self) -> ContactSettings:
        check_number("friction", self.friction, "a coefficient between 0.1 and 3",
                     low=0.1, high=3.0)
        check_number("contact timeconst", self.timeconst_s,
                     "a time constant between 0.001 and 0.1 s", low=0.001, high=0.1)
        check_number("contact dampratio", self.dampratio, "between 0.1 and 5",
                     low=0.1, high=5.0)
        check_number("sphere radius", self.radius_m, "between 0.005 and 0.05 m",
                     low=0.005, high=0.05)
        return self


@dataclass(frozen=True, eq=False)
class SoleCalibration:
    """The contact spheres of one foot.

    centres: ``(4, 3)`` m in the foot's axes (heel medial/lateral, metatarsal heads
    medial/lateral); radius_m; clearance_m: per sphere, the lowest its bottom comes above
    the floor in the reference motion (the calibration makes it ``-penetration_m``:
    touching, never sinking deeper); how: the rule, for the report.
    """

    side: str
    segment: str
    centres: np.ndarray
    radius_m: float
    clearance_m: np.ndarray
    how: str

    def to_dict(self) -> dict:
        return {"side": self.side, "segment": self.segment,
                "centres_m": np.round(self.centres, 5).tolist(), "radius_m": self.radius_m,
                "clearance_mm": np.round(self.clearance_m * 1000, 2).tolist(),
                "how": self.how}


def quat_from_matrix(r: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` (w, x, y, z; w >= 0) of rotations ``(..., 3, 3)``."""
    r = np.asarray(r, dtype=float)
    shape = r.shape[:-2]
    r = r.reshape(-1, 3, 3)
    # Shepperd's method: take the largest of the four squared components.
    t = np.stack([1 + r[:, 0, 0] + r[:, 1, 1] + r[:, 2, 2],
                  1 + r[:, 0, 0] - r[:, 1, 1] - r[:, 2, 2],
                  1 - r[:, 0, 0] + r[:, 1, 1] - r[:, 2, 2],
                  1 - r[:, 0, 0] - r[:, 1, 1] + r[:, 2, 2]], axis=1)
    k = np.argmax(t, axis=1)
    q = np.empty((r.shape[0], 4))
    s = np.sqrt(np.maximum(t[np.arange(len(k)), k], 1e-300)) * 2.0
    a = r
    cand = [
        np.stack([0.25 * s, (a[:, 2, 1] - a[:, 1, 2]) / s, (a[:, 0, 2] - a[:, 2, 0]) / s,
                  (a[:, 1, 0] - a[:, 0, 1]) / s], 1),
        np.stack([(a[:, 2, 1] - a[:, 1, 2]) / s, 0.25 * s, (a[:, 0, 1] + a[:, 1, 0]) / s,
                  (a[:, 0, 2] + a[:, 2, 0]) / s], 1),
        np.stack([(a[:, 0, 2] - a[:, 2, 0]) / s, (a[:, 0, 1] + a[:, 1, 0]) / s, 0.25 * s,
                  (a[:, 1, 2] + a[:, 2, 1]) / s], 1),
        np.stack([(a[:, 1, 0] - a[:, 0, 1]) / s, (a[:, 0, 2] + a[:, 2, 0]) / s,
                  (a[:, 1, 2] + a[:, 2, 1]) / s, 0.25 * s], 1),
    ]
    for i in range(4):
        m = k == i
        q[m] = cand[i][m]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1.0
    return q.reshape(shape + (4,))


def matrix_from_quat(q: np.ndarray) -> np.ndarray:
    """Rotations ``(..., 3, 3)`` of unit quaternions ``(..., 4)`` (w, x, y, z)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r = np.empty(q.shape[:-1] + (3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - w * z)
    r[..., 0, 2] = 2 * (x * z + w * y)
    r[..., 1, 0] = 2 * (x * y + w * z)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - w * x)
    r[..., 2, 0] = 2 * (x * z - w * y)
    r[..., 2, 1] = 2 * (y * z + w * x)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


# --------------------------------------------------------------------------- character
def scale_character(skeleton: Skeleton, body: BodyModel, scale: float, mass_kg: float
                    ) -> tuple[Skeleton, BodyModel]:
    """Another character: every length times ``scale``, the body mass ``mass_kg``.

    Segment masses keep their fractions of the body mass (de Leva's fractions do not
    depend on the size); inertias scale as mass x length²; joint angles keep their
    meaning, so a motion's coordinates drive the new character unchanged (its root
    translations are scaled by the caller).
    """
    if not (np.isfinite(scale) and 0.5 <= scale <= 2.0):
        raise ParameterError("scale", scale, "a global scale between 0.5 and 2.0")
    if not (np.isfinite(mass_kg) and 10.0 <= mass_kg <= 300.0):
        raise ParameterError("target mass", mass_kg, "a body mass between 10 and 300 kg")
    k_m = mass_kg / body.mass_kg
    joints = tuple(replace(j, offset=np.asarray(j.offset) * scale) for j in skeleton.joints)
    pts = {seg: {n: np.asarray(p) * scale for n, p in d.items()}
           for seg, d in skeleton.end_points.items()}
    lengths = {k: v * scale for k, v in skeleton.lengths.items()}
    from gaitlab.model.skeleton import build_skeleton

    skel = build_skeleton(skeleton.structure, list(joints), pts, lengths,
                          skeleton.geometry_source + f", scaled x{scale:g}",
                          skeleton.notes)
    segs = tuple(replace(s, length_m=s.length_m * scale, mass_kg=s.mass_kg * k_m,
                         com_local=np.asarray(s.com_local) * scale,
                         inertia_local=np.asarray(s.inertia_local) * k_m * scale ** 2)
                 for s in body.segments)
    sub = body.subject
    subject = Subject(sub.stature_m * scale, f"scaled x{scale:g} from the source",
                      float(mass_kg), "target character", sub.gender, sub.gender_source)
    notes = body.notes + (f"character scaled x{scale:g} to {mass_kg:g} kg: masses keep "
                          "their fractions, inertias scale as mass x length²",)
    return skel, BodyModel(segs, subject, notes)


# --------------------------------------------------------------------------- soles
def _foot_outline(skeleton: Skeleton, side: str, radius: float) -> np.ndarray:
    """Sphere centres (4, 3) in foot axes at height 0: heel and forefoot, medial/lateral."""
    seg = f"foot_{side}"
    pts = skeleton.end_points.get(seg, {})
    toe = pts.get(f"toe_{side}")
    heel = pts.get("heel")
    if toe is None or not np.isfinite(toe).all():
        raise ParameterError("foot", seg, "a foot with a toe centre (markers on the toes)")
    if heel is None or not np.isfinite(heel).all():
        heel = np.array([-0.25 * np.linalg.norm(toe), 0.0, 0.0])
    length = float(np.hypot(toe[0] - heel[0], toe[2] - heel[2]))
    u = np.array([toe[0] - heel[0], 0.0, toe[2] - heel[2]]) / length
    lat = np.array([-u[2], 0.0, u[0]])  # +z (right) side of the long axis
    back = np.array([heel[0], 0.0, heel[2]]) + radius * u
    front = np.array([toe[0], 0.0, toe[2]]) - radius * u
    hw, fw = _HEEL_HALF_WIDTH * length, _FORE_HALF_WIDTH * length
    # medial is towards the body's midline: -z for the right foot, +z for the left
    sgn = 1.0 if side == "r" else -1.0
    return np.stack([back - sgn * hw * lat, back + sgn * hw * lat,
                     front - sgn * fw * lat, front + sgn * fw * lat])


def calibrate_soles(
    skeleton: Skeleton,
    q: np.ndarray,
    floor_z: float,
    radius_m: float = SPHERE_RADIUS_M,
    penetration_m: float = 0.0,
) -> dict[str, SoleCalibration]:
    """Place each foot's four spheres on a sole plane fitted to the motion ``q (n, ndof)``.

    The outline (heel and metatarsal heads, medial and lateral) comes from the foot's heel
    and toe points; the height of each sphere in the foot's axes is chosen so that, over
    the whole motion, its lowest point comes ``penetration_m`` below the floor
    ``floor_z``: the reference motion touches the floor with every sphere and never sinks
    deeper (a sole placed by hand would either float, or sink and make the simulation
    push the body up; one plane for all four would leave the medial spheres of a foot
    that lands inverted in the air).
    """
    rots, origins = skeleton.forward_kinematics(q)
    out: dict[str, SoleCalibration] = {}
    for side, name in (("r", "right"), ("l", "left")):
        seg = f"foot_{side}"
        base = _foot_outline(skeleton, side, radius_m)
        r, o = rots[seg], origins[seg]
        ok = np.isfinite(r).all(axis=(1, 2)) & np.isfinite(o).all(axis=1)
        r, o = r[ok], o[ok]
        centres = base.copy()
        target = floor_z + radius_m - penetration_m
        for k in range(4):
            # z(h) = o_z + R[2] . (c + h e_y): linear and increasing in the height h
            a = o[:, 2] + r[:, 2, :] @ base[k]
            b = r[:, 2, 1]
            lo, hi = -0.3, 0.3
            for _ in range(60):  # bisection on min_n z(h) = target
                mid = 0.5 * (lo + hi)
                if np.min(a + b * mid) > target:
                    hi = mid
                else:
                    lo = mid
            centres[k, 1] = 0.5 * (lo + hi)
        zc = o[:, None, 2] + np.einsum("nj,kj->nk", r[:, 2, :], centres)
        clearance = zc.min(axis=0) - radius_m - floor_z
        out[name] = SoleCalibration(
            name, seg, centres, radius_m, clearance,
            f"each sphere lowered until its lowest point over the motion is "
            f"{penetration_m * 1000:.1f} mm below the floor at z = {floor_z:.4f} m")
    return out


# --------------------------------------------------------------------------- model
@dataclass(eq=False)
class MjCharacter:
    """The compiled model and the spec elements it was made of.

    spec / model: the :class:`mujoco.MjSpec` and its :class:`mujoco.MjModel`;
    bodies: segment -> body; root: the free joint; hinges: gaitlab coordinate (``hip_r.rz``)
    -> hinge joint; actuators: coordinate -> actuator; spheres: side -> its four geoms;
    floor: the plane.  coordinates: the actuated coordinates in model order;
    qpos_index / dof_index: their addresses in ``qpos`` / ``qvel``; kp / kv: the gains
    built into the actuators (N·m/rad, N·m·s/rad).
    """

    spec: object
    model: object
    skeleton: Skeleton
    body: BodyModel
    soles: dict[str, SoleCalibration]
    floor_z: float
    bodies: dict[str, object]
    root: object
    hinges: dict[str, object]
    actuators: dict[str, object]
    spheres: dict[str, tuple[object, ...]]
    floor: object
    coordinates: tuple[str, ...]
    qpos_index: np.ndarray
    dof_index: np.ndarray
    kp: np.ndarray
    kv: np.ndarray
    contact: ContactSettings = field(default_factory=ContactSettings)

    @property
    def mass_kg(self) -> float:
        return float(np.sum(self.model.body_mass))

    def __post_init__(self) -> None:
        # bound once: looking them up through model.bind costs tens of microseconds
        q0 = int(self.model.bind(self.root).qposadr[0])
        v0 = int(self.model.bind(self.root).dofadr[0])
        self._root_qpos = slice(q0, q0 + 7)
        self._root_dof = slice(v0, v0 + 6)

    @property
    def root_qpos(self) -> slice:
        """The free joint's 7 entries of ``qpos`` (position, quaternion)."""
        return self._root_qpos

    @property
    def root_dof(self) -> slice:
        """The free joint's 6 entries of ``qvel`` (world linear, local angular)."""
        return self._root_dof

    def body_id(self, segment: str) -> int:
        return int(self.bodies[segment].id)

    def sphere_ids(self, side: str) -> np.ndarray:
        return np.array([g.id for g in self.spheres[side]], dtype=int)

    def skeleton_columns(self) -> np.ndarray:
        """Column of each actuated coordinate in the skeleton's ``q`` vector."""
        col = {c: i for i, c in enumerate(self.skeleton.coordinates)}
        return np.array([col[c] for c in self.coordinates], dtype=int)

    def qpos_from_q(self, q: np.ndarray) -> np.ndarray:
        """MuJoCo ``qpos (n, nq)`` of skeleton coordinates ``q (n, ndof)`` (rad, m)."""
        q = np.atleast_2d(np.asarray(q, float))
        col = {c: i for i, c in enumerate(self.skeleton.coordinates)}
        out = np.zeros((q.shape[0], self.model.nq))
        rs = self.root_qpos
        out[:, rs.start:rs.start + 3] = q[:, [col["root.tx"], col["root.ty"], col["root.tz"]]]
        rot = OPENSIM_GROUND @ from_euler_zxy(
            q[:, [col["root.rz"], col["root.rx"], col["root.ry"]]])
        out[:, rs.start + 3:rs.stop] = quat_from_matrix(rot)
        out[:, self.qpos_index] = q[:, self.skeleton_columns()]
        return out

    def q_from_qpos(self, qpos: np.ndarray) -> np.ndarray:
        """Skeleton coordinates ``q (n, ndof)`` of MuJoCo ``qpos (n, nq)``."""
        qpos = np.atleast_2d(np.asarray(qpos, float))
        col = {c: i for i, c in enumerate(self.skeleton.coordinates)}
        q = np.zeros((qpos.shape[0], self.skeleton.n_dof))
        rs = self.root_qpos
        q[:, [col["root.tx"], col["root.ty"], col["root.tz"]]] = qpos[:, rs.start:rs.start + 3]
        rot = OPENSIM_GROUND.T @ matrix_from_quat(qpos[:, rs.start + 3:rs.stop])
        q[:, [col["root.rz"], col["root.rx"], col["root.ry"]]] = euler_zxy(rot)
        q[:, self.skeleton_columns()] = qpos[:, self.qpos_index]
        return q


def _add_segment(parent, seg: SegmentModel, joint: SkeletonJoint):
    if joint.kind == "free":
        pos, quat = [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]
    else:
        pos = np.asarray(joint.offset, float).tolist()
        quat = quat_from_matrix(np.asarray(joint.rest, float)).tolist()
    b = parent.add_body(name=seg.name, pos=pos, quat=quat)
    inertia = np.asarray(seg.inertia_local, float)
    inertia = 0.5 * (inertia + inertia.T)
    b.mass = float(seg.mass_kg)
    b.ipos = np.asarray(seg.com_local, float).tolist()
    b.fullinertia = [inertia[0, 0], inertia[1, 1], inertia[2, 2],
                     inertia[0, 1], inertia[0, 2], inertia[1, 2]]
    b.explicitinertial = True
    return b


def build_mujoco_model(
    skeleton: Skeleton,
    body: BodyModel,
    soles: dict[str, SoleCalibration],
    floor_z: float,
    *,
    kp: dict[str, float] | None = None,
    kv: dict[str, float] | None = None,
    timestep_s: float = 0.001,
    contact: ContactSettings | None = None,
    armature: float = 0.0,
) -> MjCharacter:
    """Compile the MuJoCo model of ``skeleton`` + ``body`` (see the module doc).

    kp / kv: joint PD gains per coordinate (N·m/rad, N·m·s/rad) built into the actuators
    (default 0: pure motors); timestep_s: the integration step (``implicitfast``).
    """
    import mujoco

    contact = (contact or ContactSettings()).validate()
    if not (np.isfinite(timestep_s) and 1e-4 <= timestep_s <= 0.005):
        raise ParameterError("timestep", timestep_s, "a step between 0.1 and 5 ms")
    kp = kp or {}
    kv = kv or {}
    spec = mujoco.MjSpec()
    spec.modelname = "gaitlab_resynthesis"
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.option.timestep = float(timestep_s)
    spec.option.gravity = [0.0, 0.0, -GRAVITY_M_S2]
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    floor = spec.worldbody.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[50.0, 50.0, 0.1],
        pos=[0.0, 0.0, float(floor_z)], contype=1, conaffinity=2,
        friction=[contact.friction, 0.005, 0.0001])
    seg_of = {s.name: s for s in body.segments}
    bodies: dict[str, object] = {}
    hinges: dict[str, object] = {}
    root = None
    for j in skeleton.joints:
        parent = spec.worldbody if j.parent is None else bodies[j.parent]
        b = _add_segment(parent, seg_of[j.child], j)
        bodies[j.child] = b
        if j.kind == "free":
            root = b.add_freejoint(name="root")
        elif j.kind in ("ball", "pin"):
            for coord in j.coordinates:
                axis = _AXES[coord.rsplit(".", 1)[1]]
                hinges[coord] = b.add_joint(name=coord, type=mujoco.mjtJoint.mjJNT_HINGE,
                                            axis=list(axis), armature=float(armature))
    spheres: dict[str, tuple] = {}
    for side, cal in soles.items():
        geoms = []
        for k, c in enumerate(cal.centres):
            geoms.append(bodies[cal.segment].add_geom(
                name=f"sole_{side}_{k}", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                size=[cal.radius_m, 0.0, 0.0], pos=np.asarray(c, float).tolist(),
                contype=2, conaffinity=1, condim=3,
                friction=[contact.friction, 0.005, 0.0001],
                solref=[contact.timeconst_s, contact.dampratio], mass=0.0))
        spheres[side] = tuple(geoms)
    actuators: dict[str, object] = {}
    coords = tuple(hinges)
    kp_arr = np.array([float(kp.get(c, 0.0)) for c in coords])
    kv_arr = np.array([float(kv.get(c, 0.0)) for c in coords])
    for c, p, v in zip(coords, kp_arr, kv_arr, strict=True):
        a = spec.add_actuator(name=f"motor_{c}", target=c,
                              trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        a.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        gain = np.zeros(10)
        gain[0] = 1.0
        bias = np.zeros(10)
        bias[1], bias[2] = -p, -v
        a.gainprm = gain.tolist()
        a.biasprm = bias.tolist()
        a.ctrllimited = False
        actuators[c] = a
    model = spec.compile()
    qadr = np.array([model.bind(hinges[c]).qposadr[0] for c in coords], dtype=int)
    dadr = np.array([model.bind(hinges[c]).dofadr[0] for c in coords], dtype=int)
    return MjCharacter(spec, model, skeleton, body, soles, float(floor_z), bodies, root,
                       hinges, actuators, spheres, floor, coords, qadr, dadr, kp_arr,
                       kv_arr, contact)
