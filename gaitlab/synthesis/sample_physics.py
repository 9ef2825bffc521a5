"""The sample's ground reactions and joint torques, from MuJoCo's inverse dynamics.

This is deliberately *not* gaitlab's estimator (:mod:`gaitlab.dynamics`): the character is
built as a MuJoCo model (:func:`build_model`: a free root and ball joints, the de Leva
masses, centres of mass and inertias, gravity 9.81 m/s², no contacts or constraints), the
generator's closed-form motion gives ``qpos`` and, by central differences of that exact
function over ±0.1 ms, ``qvel`` and ``qacc``; ``mujoco.mj_inverse`` then gives the
generalised force the motion needs.  Its free-joint part is the net external wrench, which
only the floor can supply: the total ground reaction.

Sharing it between the feet (the contact model, which knows the generator's timing):

* load share: 1 for the foot in single support, 0 in swing; in double support the timing
  share (a C2 smoothstep of the time since the leading foot's heel strike over the
  double-support duration, :meth:`GaitMotion.load_share`) moved towards the share that
  balances the sagittal moment with both centres of pressure where the contact model
  puts them -- fully in mid double support, not at all at its ends;
* force: each foot takes its share of the total, plus, in double support, an internal
  pair of opposite horizontal forces along the line between the feet (so the leading foot
  brakes while the trailing foot pushes), its size the least-squares value that points
  each foot's force at the centre of mass, tapered to zero at both ends of double support;
* centre of pressure and free moment: the moment balance about the lab origin (3
  equations) solved for each loaded foot's COP on the floor and vertical free moment,
  closest (weighted least squares) to the contact model's COP, which runs along the foot
  from its heel line at heel strike to its toe line at toe off.  In single support the
  balance fixes all three exactly.

The joint torques then come from ``mj_inverse`` again with those foot wrenches applied
(``mj_applyFT``): ``qfrc_inverse - J^T f_feet``; its free-joint part, the *root
residual*, is zero up to rounding and is checked.  ``mj_rnePostConstraint`` gives every
joint's force and moment (parent on child) in lab axes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gaitlab.gravity import GRAVITY_M_S2
from gaitlab.synthesis.sample_character import Character
from gaitlab.synthesis.sample_gait import ANGLE_CONVENTIONS, JOINTS, GaitMotion, euler_yxz

__all__ = [
    "GRAVITY_M_S2",
    "build_model",
    "Dynamics",
    "compute_dynamics",
    "quat_from_matrix",
    "anatomical",
]

_FD_STEP_S = 1e-4
_TORQUE_WEIGHT = 1.0e4  # (N·m per m of COP shift)^2: 1 N·m of free moment costs 1 cm


def build_model(character: Character):
    """The character as a MuJoCo model (``mujoco.MjModel``)."""
    import mujoco

    spec = mujoco.MjSpec()
    spec.modelname = f"gaitlab_sample_{character.name}"
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.option.gravity = [0.0, 0.0, -GRAVITY_M_S2]
    spec.option.disableflags |= (mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
                                 | mujoco.mjtDisableBit.mjDSBL_CONTACT)
    bodies = {}
    for seg in character.segments:
        parent = spec.worldbody if seg.parent is None else bodies[seg.parent]
        b = parent.add_body(name=seg.name, pos=seg.offset.tolist(), quat=[1.0, 0.0, 0.0, 0.0])
        b.mass = float(seg.mass_kg)
        b.ipos = seg.com.tolist()
        b.iquat = [1.0, 0.0, 0.0, 0.0]
        b.inertia = np.diag(seg.inertia).tolist()
        b.explicitinertial = True
        if seg.joint_type == "free":
            b.add_freejoint(name="root")
        elif seg.joint_type == "ball":
            b.add_joint(name=seg.joint, type=mujoco.mjtJoint.mjJNT_BALL)
        bodies[seg.name] = b
    return spec.compile()


def quat_from_matrix(r: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(n, 4)`` (w, x, y, z; w >= 0) of rotation matrices ``(n, 3, 3)``."""
    r = np.asarray(r, dtype=float)
    tr = r[:, 0, 0] + r[:, 1, 1] + r[:, 2, 2]
    q = np.empty((r.shape[0], 4))
    cand = np.stack([tr, r[:, 0, 0], r[:, 1, 1], r[:, 2, 2]], 1)
    k = np.argmax(cand, 1)
    for i in range(4):
        m = k == i
        if not m.any():
            continue
        a = r[m]
        if i == 0:
            s = np.sqrt(1.0 + tr[m]) * 2.0
            q[m] = np.stack([0.25 * s, (a[:, 2, 1] - a[:, 1, 2]) / s,
                             (a[:, 0, 2] - a[:, 2, 0]) / s, (a[:, 1, 0] - a[:, 0, 1]) / s], 1)
        elif i == 1:
            s = np.sqrt(1.0 + a[:, 0, 0] - a[:, 1, 1] - a[:, 2, 2]) * 2.0
            q[m] = np.stack([(a[:, 2, 1] - a[:, 1, 2]) / s, 0.25 * s,
                             (a[:, 0, 1] + a[:, 1, 0]) / s, (a[:, 0, 2] + a[:, 2, 0]) / s], 1)
        elif i == 2:
            s = np.sqrt(1.0 + a[:, 1, 1] - a[:, 0, 0] - a[:, 2, 2]) * 2.0
            q[m] = np.stack([(a[:, 0, 2] - a[:, 2, 0]) / s, (a[:, 0, 1] + a[:, 1, 0]) / s,
                             0.25 * s, (a[:, 1, 2] + a[:, 2, 1]) / s], 1)
        else:
            s = np.sqrt(1.0 + a[:, 2, 2] - a[:, 0, 0] - a[:, 1, 1]) * 2.0
            q[m] = np.stack([(a[:, 1, 0] - a[:, 0, 1]) / s, (a[:, 0, 2] + a[:, 2, 0]) / s,
                             (a[:, 1, 2] + a[:, 2, 1]) / s, 0.25 * s], 1)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1.0
    return q


@dataclass(frozen=True, eq=False)
class Dynamics:
    """The dynamics of one trial, sampled at ``time`` (s), canonical lab axes, SI units.

    total_force / total_moment: ``(n, 3)`` net external force (N) and moment about the lab
        origin (N·m) the motion needs: the total ground reaction on the body.
    foot_force / foot_cop / foot_free_moment: per foot (``right``, ``left``) ``(n, 3)``:
        ground reaction on the foot (N), centre of pressure on the floor (m, NaN while the
        foot bears no load) and free moment about it (N·m, vertical).
    load_share: per foot ``(n,)``, the contact model's share.
    com / com_acceleration: ``(n, 3)`` whole-body centre of mass (m) and its acceleration
        (m/s², central differences of the exact motion).
    joint_moment_local: joint -> ``(n, 3)`` N·m, the ball joint's torque in the child's
        axes (MuJoCo's generalised force); joint_moment / joint_force: joint -> ``(n, 3)``
        moment about the joint centre (N·m) and force (N), parent on child, lab axes
        (neck and wrists included); joint_angles: joint -> ``(n, 3)`` rad, ``Ry Rx Rz``
        angles of the joint rotation (see ``ANGLE_CONVENTIONS``).
    root_residual: ``(n, 6)`` the free joint's generalised force left once the feet's
        wrenches are applied (N, then N·m): zero up to rounding.
    cop_outside_m: per foot, the farthest the COP strays outside the sole's outline.
    friction_ratio: per foot, the largest horizontal / vertical force with >= 50 N.
    """

    time: np.ndarray
    mass_kg: float
    total_force: np.ndarray
    total_moment: np.ndarray
    foot_force: dict[str, np.ndarray]
    foot_cop: dict[str, np.ndarray]
    foot_free_moment: dict[str, np.ndarray]
    load_share: dict[str, np.ndarray]
    com: np.ndarray
    com_acceleration: np.ndarray
    joint_moment_local: dict[str, np.ndarray]
    joint_moment: dict[str, np.ndarray]
    joint_force: dict[str, np.ndarray]
    joint_angles: dict[str, np.ndarray]
    root_residual: np.ndarray
    cop_outside_m: dict[str, float] = field(default_factory=dict)
    friction_ratio: dict[str, float] = field(default_factory=dict)


_SIDE = {"right": "r", "left": "l"}


def _qpos(model, motion: GaitMotion, t: np.ndarray) -> tuple[np.ndarray, object]:
    import mujoco

    pose = motion.pose(t)
    q = np.zeros((t.size, model.nq))
    for j in range(model.njnt):
        adr = model.jnt_qposadr[j]
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            q[:, adr:adr + 3] = pose.origin["pelvis"]
            q[:, adr + 3:adr + 7] = quat_from_matrix(pose.rotation["pelvis"])
        else:
            q[:, adr:adr + 4] = quat_from_matrix(pose.joint[name])
    return q, pose


def _split(motion: GaitMotion, t, force, moment, com):
    """Feet forces, COPs and free moments from the total wrench (see the module doc)."""
    n = t.size
    share = {s: motion.load_share(s, t) for s in "rl"}
    prior = {s: motion.prior_cop(s, t) for s in "rl"}
    both = (share["r"] > 0) & (share["l"] > 0)
    if both.any():
        # double support: the share moves from the timing's towards the one that balances
        # the sagittal moment with both COPs where the contact model puts them, fully in
        # mid double support, not at all at its ends (so the share stays continuous)
        fz = np.where(both, force[:, 2], 1.0)
        dx = prior["r"][:, 0] - prior["l"][:, 0]
        safe = np.where(np.abs(dx) > 1e-6, dx, 1.0)
        s_bal = np.clip((-moment[:, 1] / fz - prior["l"][:, 0]) / safe, 0.0, 1.0)
        s_t = share["r"]
        g = np.sqrt(np.clip(4.0 * s_t * (1.0 - s_t), 0.0, 1.0))
        s_r = np.where(both, s_t + g * (s_bal - s_t), s_t)
        share = {"r": s_r, "l": np.where(both, 1.0 - s_r, share["l"])}
    f = {s: share[s][:, None] * force for s in "rl"}
    if both.any():
        # the leading foot: the one whose heel struck last (its share rising)
        _, ur = motion.foot_phase("r", t)
        lead_r = ur < 0.5
        pl = np.where(lead_r[:, None], prior["r"], prior["l"])
        pt = np.where(lead_r[:, None], prior["l"], prior["r"])
        sl = np.where(lead_r, share["r"], share["l"])
        d = pl - pt
        d[:, 2] = 0.0
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        rl, rt = com - pl, com - pt
        fl0, ft0 = sl[:, None] * force, (1.0 - sl)[:, None] * force
        dl, dt = np.cross(d, rl), np.cross(d, rt)
        mu = -(np.sum(np.cross(fl0, rl) * dl, 1) - np.sum(np.cross(ft0, rt) * dt, 1)) / (
            np.sum(dl * dl, 1) + np.sum(dt * dt, 1))
        mu = np.where(both, mu * 16.0 * sl**2 * (1.0 - sl) ** 2, 0.0)
        sign_r = np.where(lead_r, 1.0, -1.0)
        f["r"] = f["r"] + (sign_r * mu)[:, None] * d
        f["l"] = f["l"] - (sign_r * mu)[:, None] * d
    # moment balance about the origin: unknowns (px, py, T) per foot
    a = np.zeros((n, 3, 6))
    z0 = np.zeros((n, 6))
    winv = np.ones((n, 6))
    for i, s in enumerate("rl"):
        fx, fy, fz = f[s][:, 0], f[s][:, 1], f[s][:, 2]
        a[:, 0, 3 * i + 1] = fz
        a[:, 1, 3 * i] = -fz
        a[:, 2, 3 * i] = fy
        a[:, 2, 3 * i + 1] = -fx
        a[:, 2, 3 * i + 2] = 1.0
        z0[:, 3 * i:3 * i + 2] = prior[s][:, :2]
        winv[:, 3 * i + 2] = _TORQUE_WEIGHT * share[s]
        loaded = share[s] > 0
        winv[~loaded, 3 * i:3 * i + 2] = 0.0
    resid = moment - np.einsum("nij,nj->ni", a, z0)
    awa = np.einsum("nij,nj,nkj->nik", a, winv, a)
    lam = np.linalg.solve(awa, resid[..., None])[..., 0]
    z = z0 + winv * np.einsum("nij,ni->nj", a, lam)
    cop, free = {}, {}
    for i, s in enumerate("rl"):
        p = np.zeros((n, 3))
        p[:, :2] = z[:, 3 * i:3 * i + 2]
        p[share[s] <= 0] = np.nan
        cop[s] = p
        tq = np.zeros((n, 3))
        tq[:, 2] = z[:, 3 * i + 2]
        free[s] = tq
        f[s][share[s] <= 0] = 0.0
    return f, cop, free, share


def _cop_outside(motion: GaitMotion, side: str, t, cop) -> float:
    """Largest distance (m) of the COP outside the flat footprint's sole outline."""
    from gaitlab.synthesis.sample_gait import rot_z

    ok = np.isfinite(cop[:, 0])
    if not ok.any():
        return 0.0
    k, _ = motion.foot_phase(side, t[ok])
    fp = motion.footprint(side, k)
    local = (cop[ok] - fp) @ rot_z(motion.yaw[side])  # into the footprint's axes
    f = motion.foot
    x, y = local[:, 0], np.abs(local[:, 1])
    frac = np.clip((x - f.heel_x) / (f.toe_x - f.heel_x), 0.0, 1.0)
    half = f.heel_half_width + (f.toe_half_width - f.heel_half_width) * frac
    dx = np.maximum(np.maximum(f.heel_x - x, x - f.toe_x), 0.0)
    dy = np.maximum(y - half, 0.0)
    return float(np.max(np.hypot(dx, dy)))


def _whole_com(motion: GaitMotion, pose) -> np.ndarray:
    """Whole-body centre of mass ``(n, 3)`` m of a generator pose."""
    segs = motion.character.segments
    m = np.array([sg.mass_kg for sg in segs])
    c = np.stack([pose.point(sg.name, sg.com) for sg in segs])
    return np.einsum("s,sni->ni", m, c) / m.sum()


def compute_dynamics(model, motion: GaitMotion, t: np.ndarray) -> Dynamics:
    """Ground reactions, joint torques and loads of ``motion`` at times ``t`` (s)."""
    import mujoco

    t = np.asarray(t, dtype=float)
    n = t.size
    h = _FD_STEP_S
    q0, pose = _qpos(model, motion, t)
    qm, pose_m = _qpos(model, motion, t - h)
    qp, pose_p = _qpos(model, motion, t + h)
    d = mujoco.MjData(model)
    nv, nb = model.nv, model.nbody
    qvel = np.empty((n, nv))
    qacc = np.empty((n, nv))
    a_ = np.empty(nv)
    b_ = np.empty(nv)
    for i in range(n):
        mujoco.mj_differentiatePos(model, a_, h, qm[i], q0[i])
        mujoco.mj_differentiatePos(model, b_, h, q0[i], qp[i])
        qvel[i] = 0.5 * (a_ + b_)
        qacc[i] = (b_ - a_) / h
    # pass 1: the generalised force the motion needs (its free-joint part: the wrench)
    qfrc = np.empty((n, nv))
    xpos = np.empty((n, nb, 3))
    xmat = np.empty((n, nb, 9))
    xipos = np.empty((n, nb, 3))
    for i in range(n):
        d.qpos[:] = q0[i]
        d.qvel[:] = qvel[i]
        d.qacc[:] = qacc[i]
        mujoco.mj_inverse(model, d)
        qfrc[i] = d.qfrc_inverse
        xpos[i] = d.xpos
        xmat[i] = d.xmat
        xipos[i] = d.xipos
    root = 1  # the pelvis body
    force = qfrc[:, 0:3].copy()
    moment = np.einsum("nij,nj->ni", xmat[:, root].reshape(n, 3, 3), qfrc[:, 3:6]) + np.cross(
        xpos[:, root], force)
    # the generator's own centre of mass and its acceleration (central differences)
    g_com = _whole_com(motion, pose)
    com_acc = (_whole_com(motion, pose_p) - 2.0 * g_com + _whole_com(motion, pose_m)) / h**2
    feet_f, feet_cop, feet_free, share = _split(motion, t, force, moment, g_com)

    # pass 2: joint torques with the feet's wrenches applied; joint loads
    foot_body = {s: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"foot_{s}") for s in "rl"}
    joint_id = {name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
                for name, _ in JOINTS}
    body_of = {name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, child)
               for name, child in JOINTS}
    for name, child in {"neck": "head", "wrist_r": "hand_r", "wrist_l": "hand_l"}.items():
        body_of[name] = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, child)
    # each foot's wrench as MuJoCo applies it: force at the body's centre of mass, torque
    xfrc = {}
    for s in "rl":
        b = foot_body[s]
        loaded = share[s] > 0
        arm = np.where(loaded[:, None], feet_cop[s] - xipos[:, b], 0.0)
        xfrc[s] = np.concatenate([feet_f[s], feet_free[s] + np.cross(arm, feet_f[s])], 1)
    tau = np.empty((n, nv))
    cfrc = np.empty((n, nb, 6))
    sub_com = np.empty((n, 3))
    qext = np.zeros(nv)
    for i in range(n):
        d.qpos[:] = q0[i]
        d.qvel[:] = qvel[i]
        d.qacc[:] = qacc[i]
        mujoco.mj_inverse(model, d)
        qext[:] = 0.0
        d.xfrc_applied[:] = 0.0
        for s in "rl":
            if share[s][i] <= 0:
                continue
            b = foot_body[s]
            mujoco.mj_applyFT(model, d, feet_f[s][i], feet_free[s][i], feet_cop[s][i], b, qext)
            d.xfrc_applied[b] = xfrc[s][i]
        tau[i] = d.qfrc_inverse - qext
        mujoco.mj_rnePostConstraint(model, d)
        cfrc[i] = d.cfrc_int
        sub_com[i] = d.subtree_com[root]
    residual = tau[:, :6].copy()
    moment_local = {name: tau[:, model.jnt_dofadr[jid]:model.jnt_dofadr[jid] + 3]
                    for name, jid in joint_id.items()}
    # cfrc_int: [torque, force] of the parent on the body's subtree, about the subtree
    # centre of mass of the tree (world orientation); moved to the body's joint centre
    jforce = {name: cfrc[:, b, 3:].copy() for name, b in body_of.items()}
    jmoment = {name: cfrc[:, b, :3] + np.cross(sub_com - xpos[:, b], cfrc[:, b, 3:])
               for name, b in body_of.items()}
    angles = {name: euler_yxz(pose.joint[name]) for name, _ in JOINTS}
    feet = {"right": "r", "left": "l"}
    outside = {side: _cop_outside(motion, s, t, feet_cop[s]) for side, s in feet.items()}
    friction = {}
    for side, s in feet.items():
        fz = feet_f[s][:, 2]
        m = fz > 50.0
        friction[side] = float(np.max(np.hypot(feet_f[s][m, 0], feet_f[s][m, 1]) / fz[m])) \
            if m.any() else 0.0
    return Dynamics(
        time=t, mass_kg=float(np.sum(model.body_mass)), total_force=force, total_moment=moment,
        foot_force={side: feet_f[s] for side, s in feet.items()},
        foot_cop={side: feet_cop[s] for side, s in feet.items()},
        foot_free_moment={side: feet_free[s] for side, s in feet.items()},
        load_share={side: share[s] for side, s in feet.items()},
        com=g_com, com_acceleration=com_acc, joint_moment_local=moment_local,
        joint_moment=jmoment, joint_force=jforce, joint_angles=angles,
        root_residual=residual, cop_outside_m=outside, friction_ratio=friction,
    )


def anatomical(name: str, values: np.ndarray, kind: str = "angles") -> np.ndarray:
    """``(n, 3)`` joint angles (``euler_yxz``: about y, x, z) or child-axes joint moments
    (about x, y, z) of ``name`` as (flexion, adduction, internal rotation), in the
    anatomical signs of :data:`ANGLE_CONVENTIONS` (moments: flexor, adductor, internal
    rotator positive)."""
    v = np.asarray(values, dtype=float)
    if kind == "moments":
        v = v[..., [1, 0, 2]]
    elif kind != "angles":
        raise ValueError(f"kind must be 'angles' or 'moments', got {kind!r}")
    return v * np.asarray(ANGLE_CONVENTIONS[name][1])
