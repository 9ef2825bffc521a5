"""Feedforward torques and the tracking controller of a resynthesis.

**Feedforward** (:func:`feedforward`): MuJoCo's own inverse dynamics of the reference
motion (``mj_inverse``, contacts off) given the reference contact forces -- the source's
measured ground reaction, or gaitlab's estimate without plates -- applied at their
centre of pressure (clipped into the contact spheres' support rectangle, where a rigid
foot can push).  The actuated part is the joint torque the motion needs; the free-joint
part is the *residual*: what the kinematics and the ground reaction fail to balance (the
quantity OpenSim's residual actuators absorb).  Both are normalised
(:mod:`gaitlab.synthesis.normalisation`) so that they can drive another character:
torques and residual times the target's mass (``mass``), or times its weight and leg
length (``dimensionless``).

**Controller** (:class:`TrackingController`), at every step ``h``::

    tau = tau_ff(t)                                  normalised torques x target mass
        + kp (q_ref - q) + kv (qdot_ref - qdot)      joint PD, inside the actuators
        + tau_balance                                stance legs, every few steps
    root assist (pelvis) = residual_ff + PD(pelvis pose)   only if enabled, reported

* the joint PD is part of each actuator (``force = ctrl - kp q - kv qdot``) so that the
  ``implicitfast`` integrator treats its damping implicitly -- stable at a 1-2 ms step
  with stiff gains; leg and trunk gains are ``joint_stiffness x m g l`` (per radian),
  arm gains from the arm's own inertia (a natural frequency);
* balance: a virtual force on the whole-body centre of mass (PD on its position and
  velocity against the reference's) and a virtual torque on the pelvis (PD on its
  orientation), realised by the stance legs: the leg torques that, with the foot fixed
  on the ground, act on the pelvis as that wrench would
  (``tau_leg = -J_leg^T J_root^-T W``, shared between the feet by their reference load);
  no external force;
* the root assist is a force and torque on the pelvis (like OpenSim's residual
  actuators): the normalised residual of the source and a PD on the pelvis pose.  It is
  off unless its gains are set and is always reported (RMS force and torque, % of body
  weight and of body weight x leg length).

The share of the torque that came from feedback is
``sum |tau - tau_ff| / (sum |tau_ff| + sum |tau - tau_ff|)`` over every actuated
coordinate and step.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from gaitlab.errors import ParameterError, check_number
from gaitlab.model.skeleton import OPENSIM_GROUND, from_euler_zxy
from gaitlab.synthesis.mujoco_model import MjCharacter
from gaitlab.synthesis.normalisation import Morphology, denormalise, normalise
from gaitlab.synthesis.reference import ReferenceMotion

__all__ = [
    "ReferenceSamples",
    "sample_reference",
    "Feedforward",
    "feedforward",
    "ControllerSettings",
    "TrackingController",
]

SIDES = ("right", "left")


# --------------------------------------------------------------------------- reference
@dataclass(frozen=True, eq=False)
class ReferenceSamples:
    """The reference at the simulation's steps: time ``(n,)``, MuJoCo ``qpos (n, nq)``,
    ``qvel``/``qacc (n, nv)``, and per foot the reference ground reaction force ``(n, 3)``,
    centre of pressure ``(n, 3)`` and vertical free moment ``(n,)``; qpos_source: the
    uncorrected source over ground (for tracking errors against the source)."""

    time: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    qacc: np.ndarray
    qpos_source: np.ndarray
    grf_force: dict[str, np.ndarray]
    grf_cop: dict[str, np.ndarray]
    grf_free_moment: dict[str, np.ndarray]

    @property
    def n(self) -> int:
        return self.time.shape[0]


def _states(ch: MjCharacter, spline: CubicSpline, t: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    col = {c: i for i, c in enumerate(ch.skeleton.coordinates)}
    n, nv = t.size, ch.model.nv
    q, qd, qdd = spline(t), spline(t, 1), spline(t, 2)
    qpos = ch.qpos_from_q(q)
    qvel = np.zeros((n, nv))
    qacc = np.zeros((n, nv))
    cols = ch.skeleton_columns()
    qvel[:, ch.dof_index] = qd[:, cols]
    qacc[:, ch.dof_index] = qdd[:, cols]
    rd = ch.root_dof
    tr = [col["root.tx"], col["root.ty"], col["root.tz"]]
    qvel[:, rd.start:rd.start + 3] = qd[:, tr]
    qacc[:, rd.start:rd.start + 3] = qdd[:, tr]
    ang = [col["root.rz"], col["root.rx"], col["root.ry"]]

    def omega_local(tt: np.ndarray) -> np.ndarray:
        # the free joint's angular velocity is in the pelvis' own axes: R^T dR/dt
        e = 1e-5
        rm = OPENSIM_GROUND @ from_euler_zxy(spline(tt - e)[:, ang])
        rp = OPENSIM_GROUND @ from_euler_zxy(spline(tt + e)[:, ang])
        r0 = OPENSIM_GROUND @ from_euler_zxy(spline(tt)[:, ang])
        w = np.swapaxes(r0, 1, 2) @ (rp - rm) / (2 * e)
        return 0.5 * np.stack([w[:, 2, 1] - w[:, 1, 2], w[:, 0, 2] - w[:, 2, 0],
                               w[:, 1, 0] - w[:, 0, 1]], axis=1)

    qvel[:, rd.start + 3:rd.stop] = omega_local(t)
    e2 = 1e-4
    qacc[:, rd.start + 3:rd.stop] = (omega_local(t + e2) - omega_local(t - e2)) / (2 * e2)
    return qpos, qvel, qacc


def sample_reference(ch: MjCharacter, ref: ReferenceMotion, t0: float, duration: float,
                     root_scale: float = 1.0) -> ReferenceSamples:
    """The reference at the model's steps over ``[t0, t0 + duration]`` (one step more).

    root_scale: another character's size relative to the source: the pelvis translation
    and the centres of pressure are scaled about the lab origin horizontally and about the
    floor vertically (its stride and height follow its leg length).
    """
    h = float(ch.model.opt.timestep)
    n = int(round(duration / h)) + 2
    t = t0 + np.arange(n) * h
    if t[-1] > ref.time[-1] + 1e-9:
        raise ParameterError("duration", duration,
                             f"at most {ref.time[-1] - t0:.3f} s from {t0:.3f} s (the trial)")
    col = {c: i for i, c in enumerate(ch.skeleton.coordinates)}
    q, qs = ref.q.copy(), ref.q_source.copy()
    if root_scale != 1.0:
        for arr in (q, qs):
            for c in ("root.tx", "root.ty"):
                arr[:, col[c]] = root_scale * arr[:, col[c]]
            arr[:, col["root.tz"]] = ref.floor_z + root_scale * (arr[:, col["root.tz"]]
                                                                  - ref.floor_z)
    qpos, qvel, qacc = _states(ch, CubicSpline(ref.time, q, axis=0), t)
    qpos_src = ch.qpos_from_q(CubicSpline(ref.time, qs, axis=0)(t))
    force, cop, free = {}, {}, {}
    for s in SIDES:
        g = ref.grf[s]
        force[s] = np.stack([np.interp(t, ref.time, np.nan_to_num(g.force[:, i]))
                             for i in range(3)], axis=1)
        ok = np.isfinite(g.cop).all(axis=1)
        c = np.zeros((n, 3))
        if ok.any():
            c = np.stack([np.interp(t, ref.time[ok], g.cop[ok, i]) for i in range(3)],
                         axis=1)
        c[:, :2] *= root_scale
        cop[s] = c
        free[s] = np.interp(t, ref.time, np.nan_to_num(g.free_moment[:, 2]))
    return ReferenceSamples(t, qpos, qvel, qacc, qpos_src, force, cop, free)


# --------------------------------------------------------------------------- feedforward
@dataclass(frozen=True, eq=False)
class Feedforward:
    """Torques ``(n, nu)`` N·m (actuator order), residual ``(n, 6)`` (free-joint
    generalized force: world force N, then torque N·m in the pelvis axes), the source
    morphology they came from and how many frames had their centre of pressure clipped."""

    torque: np.ndarray
    residual: np.ndarray
    morphology: Morphology
    clipped_frames: int

    def normalised(self, mode: str) -> tuple[np.ndarray, np.ndarray]:
        return (normalise(self.torque, mode, "torque", self.morphology),
                np.concatenate([normalise(self.residual[:, :3], mode, "force",
                                          self.morphology),
                                normalise(self.residual[:, 3:], mode, "torque",
                                          self.morphology)], axis=1))

    def for_character(self, mode: str, target: Morphology) -> Feedforward:
        """The normalised torques and residual times the target's mass (or weight x leg)."""
        tn, rn = self.normalised(mode)
        res = np.concatenate([denormalise(rn[:, :3], mode, "force", target),
                              denormalise(rn[:, 3:], mode, "torque", target)], axis=1)
        return Feedforward(denormalise(tn, mode, "torque", target), res, target,
                           self.clipped_frames)


def feedforward(ch: MjCharacter, samples: ReferenceSamples, morphology: Morphology,
                contact_threshold_n: float = 20.0) -> Feedforward:
    """Inverse dynamics of ``samples`` on ``ch`` given the reference contact forces."""
    import mujoco

    m = ch.model
    d = mujoco.MjData(m)
    saved = int(m.opt.disableflags)
    m.opt.disableflags = saved | int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    n, nv = samples.n, m.nv
    torque = np.zeros((n, m.nu))
    residual = np.zeros((n, 6))
    rd = ch.root_dof
    clipped = 0
    g = np.zeros(nv)
    feet = {s: ch.body_id(f"foot_{s[0]}") for s in SIDES}
    sph = {s: ch.sphere_ids(s) for s in SIDES}
    try:
        for k in range(n):  # one inverse-dynamics call per step (MuJoCo, C)
            d.qpos[:] = samples.qpos[k]
            d.qvel[:] = samples.qvel[k]
            d.qacc[:] = samples.qacc[k]
            mujoco.mj_inverse(m, d)
            g[:] = 0.0
            for s in SIDES:
                f = samples.grf_force[s][k]
                if f[2] <= contact_threshold_n:
                    continue
                bid = feet[s]
                rot = d.xmat[bid].reshape(3, 3)
                o = d.xpos[bid]
                lo = (d.geom_xpos[sph[s]] - o) @ rot
                c = (samples.grf_cop[s][k] - o) @ rot
                c2 = c.copy()
                c2[0] = np.clip(c[0], lo[:, 0].min(), lo[:, 0].max())
                c2[2] = np.clip(c[2], lo[:, 2].min(), lo[:, 2].max())
                if np.abs(c2 - c).max() > 1e-3:
                    clipped += 1
                p = o + rot @ c2
                p[2] = samples.grf_cop[s][k][2]
                mujoco.mj_applyFT(m, d, f, np.array([0.0, 0.0, samples.grf_free_moment[s][k]]),
                                  p, bid, g)
            gen = d.qfrc_inverse - g
            torque[k] = gen[ch.dof_index]
            residual[k] = gen[rd]
    finally:
        m.opt.disableflags = saved
    return Feedforward(torque, residual, morphology, clipped)


# --------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class ControllerSettings:
    """Every gain of the controller (see the module doc); stiffness values are per
    ``m g l`` (N·m/rad), per kg (N/m/kg) or natural frequencies (Hz).

    joint_stiffness: leg and trunk PD, x m g l per rad; damping_time_s: kv = kp x this;
    arm_frequency_hz: arms' PD natural frequency on their own inertia; com_stiffness /
    com_damping: virtual force on the centre of mass, per kg (1/s², 1/s);
    pelvis_stiffness / pelvis_damping: virtual torque on the pelvis, x m g l per rad (and
    per rad/s); assist_stiffness / assist_damping: root-assist force, per kg (1/s², 1/s);
    assist_rot_stiffness / assist_rot_damping: root-assist torque, x m g l per rad (per
    rad/s); assist_residual: add the source's normalised residual to the assist;
    early_contact_gain: factor on a leg's PD gains while its foot touches the floor
    although the reference is still in swing (1: no change; small: the leg yields instead
    of driving the foot into the floor);
    balance_interval: steps between two balance updates; normalise: ``mass`` (the
    method's) or ``dimensionless`` (Hof 1996) for the feedforward.

    mode: ``pd`` (this module's :class:`TrackingController`) or ``whole_body``
    (:class:`gaitlab.synthesis.whole_body.WholeBodyController`: inverse dynamics with
    the floor balancing the root).  Its settings: joint_frequency_hz / root_frequency_hz
    / damping_ratio: the desired-acceleration PD (Hz, critically damped at 1);
    actuator_gain: share of that PD also inside the actuators (0: none);
    contact_friction: usable friction; contact_margin_m: a sphere this close to the
    floor can push (0: touching only); moment_arm_m / grf_ridge: the feedforward's
    contact solve; dynamics_weight (per N), contact_weight (per m/s²), root_weight,
    min_tracking_weight, stance_leg_weight, sphere_ridge / swing_contact_ridge (per N,
    towards each foot's reference force shared evenly), force_weight (per foot total),
    contact_damping (1/s), contact_jacdot: the least squares' rows;
    separation_speed_m_s / release_load_fraction: a touching sphere rising faster is
    let go (only while its foot unloads below that fraction of body weight, if > 0);
    swing_contact_weight: factor on the contact rows of a foot the reference swings;
    sphere_force_cap_bw: largest normal force per sphere; landing_weight /
    landing_frequency_hz: rows driving a reference-stance sphere onto the floor;
    cop_prior / cop_prior_blend / cop_prior_softening_m: share the reference force by
    the reference centre of pressure; feedforward: ``measured_grf``
    (:func:`~gaitlab.synthesis.whole_body.contact_feedforward`) or ``planned``
    (:func:`~gaitlab.synthesis.whole_body.planned_feedforward`); compiled: use the
    compiled solve when the options allow.

    Momentum plan (opt-in, the numpy solve; :mod:`gaitlab.synthesis.momentum_mpc`):
    mpc_horizon_s > 0 plans the sole spheres' forces over that horizon (knots
    mpc_dt_s apart, re-planned every mpc_interval steps) for the reference's centre of
    mass (mpc_com_frequency_hz) and angular momentum (mpc_angular_weight), near the
    reference forces (mpc_ridge per N), with the reference's contact schedule (spheres
    within mpc_contact_m of the floor); the whole-body solve's sphere forces are then
    pulled towards the plan's first knot with mpc_weight per N;
    mpc_orientation_hz > 0 adds the pelvis' orientation error times that rate (2 pi f)
    times the body's centroidal inertia to the planned angular momentum;
    mpc_wrench_weight > 0 adds rows (per N; moments per 0.1 m) holding the touching
    spheres' total force and moment about the centre of mass at the plan's.
    release_unloaded (round 3, ``experiments/prioritised-balance``): a touching sphere
    to which the solve gives no force is not held still (its foot may roll about the
    loaded ones) unless it would then move into the floor; release_reference_m > 0:
    only where the reference holds that sphere higher than this above the floor.
    """

    joint_stiffness: float = 1.0
    damping_time_s: float = 0.05
    arm_frequency_hz: float = 4.0
    com_stiffness: float = 0.0
    com_damping: float = 0.0
    pelvis_stiffness: float = 0.0
    pelvis_damping: float = 0.0
    assist_stiffness: float = 0.0
    assist_damping: float = 0.0
    assist_rot_stiffness: float = 0.0
    assist_rot_damping: float = 0.0
    assist_residual: bool = False
    balance_interval: int = 4
    normalise: str = "mass"
    early_contact_gain: float = 1.0
    mode: str = "pd"
    joint_frequency_hz: float = 6.0
    root_frequency_hz: float = 1.5
    damping_ratio: float = 1.0
    actuator_gain: float = 1.0
    contact_friction: float = 0.8
    contact_margin_m: float = 0.0
    moment_arm_m: float = 0.1
    grf_ridge: float = 0.05
    dynamics_weight: float = 10.0
    contact_weight: float = 100.0
    contact_damping: float = 50.0
    force_weight: float = 0.0
    root_weight: float = 3.0
    min_tracking_weight: float = 1.0
    stance_leg_weight: float = 1.0
    contact_jacdot: bool = True
    separation_speed_m_s: float = 0.02
    sphere_ridge: float = 0.1
    release_load_fraction: float = 0.0
    swing_contact_ridge: float = 0.1
    swing_contact_weight: float = 1.0
    sphere_force_cap_bw: float = 100.0
    landing_weight: float = 0.0
    cop_prior: bool = False
    cop_prior_blend: float = 0.5
    cop_prior_softening_m: float = 0.05
    feedforward: str = "measured_grf"
    compiled: bool = True
    torque_weight: float = 0.0
    landing_frequency_hz: float = 5.0
    mpc_horizon_s: float = 0.0
    mpc_dt_s: float = 0.04
    mpc_interval: int = 10
    mpc_com_frequency_hz: float = 1.5
    mpc_angular_weight: float = 1.0
    mpc_ridge: float = 0.05
    mpc_contact_m: float = 0.004
    mpc_weight: float = 1.0
    mpc_orientation_hz: float = 0.0
    mpc_wrench_weight: float = 0.0
    release_unloaded: bool = False
    release_reference_m: float = 0.0

    def validate(self) -> ControllerSettings:
        for name in ("joint_stiffness", "damping_time_s", "arm_frequency_hz",
                     "com_stiffness", "com_damping", "pelvis_stiffness", "pelvis_damping",
                     "assist_stiffness", "assist_damping", "assist_rot_stiffness",
                     "assist_rot_damping"):
            check_number(name, getattr(self, name), "a finite non-negative number", low=0)
        if self.joint_stiffness <= 0:
            raise ParameterError("joint_stiffness", self.joint_stiffness, "a positive gain")
        if not (isinstance(self.balance_interval, int) and 1 <= self.balance_interval <= 50):
            raise ParameterError("balance_interval", self.balance_interval,
                                 "a whole number of steps between 1 and 50")
        if not (np.isfinite(self.early_contact_gain) and 0 < self.early_contact_gain <= 1):
            raise ParameterError("early_contact_gain", self.early_contact_gain,
                                 "a factor in (0, 1]")
        if self.normalise not in ("mass", "dimensionless"):
            raise ParameterError("normalise", self.normalise, "mass or dimensionless")
        if self.feedforward not in ("planned", "measured_grf"):
            raise ParameterError("feedforward", self.feedforward, "planned or measured_grf")
        if self.mode not in ("pd", "whole_body"):
            raise ParameterError("controller mode", self.mode, "pd or whole_body")
        for name in ("joint_frequency_hz", "root_frequency_hz", "damping_ratio",
                     "contact_friction", "moment_arm_m"):
            check_number(name, getattr(self, name), "a finite positive number", low=0,
                         strict_low=True)
        for name in ("actuator_gain", "contact_margin_m", "grf_ridge", "dynamics_weight",
                     "contact_weight", "contact_damping", "force_weight", "root_weight",
                     "min_tracking_weight", "stance_leg_weight", "sphere_ridge",
                     "release_load_fraction", "swing_contact_ridge",
                     "swing_contact_weight", "sphere_force_cap_bw", "landing_weight",
                     "landing_frequency_hz", "mpc_horizon_s", "mpc_com_frequency_hz",
                     "mpc_angular_weight", "mpc_ridge", "mpc_contact_m", "mpc_weight",
                     "mpc_orientation_hz", "mpc_wrench_weight", "release_reference_m"):
            check_number(name, getattr(self, name), "a finite non-negative number", low=0)
        check_number("mpc_dt_s", self.mpc_dt_s, "a knot spacing between 1 ms and 0.2 s",
                     low=0.001, high=0.2)
        if not (isinstance(self.mpc_interval, int) and 1 <= self.mpc_interval <= 100):
            raise ParameterError("mpc_interval", self.mpc_interval,
                                 "a whole number of steps between 1 and 100")
        return self

    @property
    def uses_assist(self) -> bool:
        return bool(self.assist_stiffness or self.assist_damping or self.assist_rot_stiffness
                    or self.assist_rot_damping or self.assist_residual)

    def to_dict(self) -> dict:
        return asdict(self)


_QE = np.zeros(4)


def _rotvec(ra: np.ndarray, rb: np.ndarray) -> np.ndarray:
    """Rotation vector (world) taking ``rb`` to ``ra``: ``ra = exp([v]) rb``."""
    import mujoco

    mujoco.mju_mat2Quat(_QE, (ra @ rb.T).ravel())
    v = np.zeros(3)
    mujoco.mju_quat2Vel(v, _QE, 1.0)
    return v


# --------------------------------------------------------------------------- controller
class TrackingController:
    """The controller of one simulation (see the module doc).

    ch: the model (its actuator gains are set here); samples: the reference at the
    model's steps; ff: the feedforward for this character; settings; load_share: side ->
    ``(n,)`` the reference's share of the vertical load per foot.
    """

    def __init__(self, ch: MjCharacter, samples: ReferenceSamples, ff: Feedforward,
                 settings: ControllerSettings, mass_kg: float, leg_length_m: float):
        import mujoco

        self.ch, self.samples, self.ff = ch, samples, ff
        self.settings = settings.validate()
        self.mass = float(mass_kg)
        self.leg = float(leg_length_m)
        m = ch.model
        mgl = self.mass * 9.81 * self.leg
        d0 = mujoco.MjData(m)
        d0.qpos[:] = samples.qpos[0]
        mujoco.mj_forward(m, d0)
        full = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d0, full)
        inertia = np.diag(full)[ch.dof_index]
        w_arm = 2 * np.pi * settings.arm_frequency_hz
        kp = np.empty(m.nu)
        for i, c in enumerate(ch.coordinates):
            joint = c.split(".")[0].split("_")[0]
            if joint in ("hip", "knee", "ankle", "lumbar"):
                kp[i] = settings.joint_stiffness * mgl
            else:
                kp[i] = max(0.05 * settings.joint_stiffness * mgl, inertia[i] * w_arm ** 2)
        kv = kp * settings.damping_time_s
        m.actuator_biasprm[:, 1] = -kp
        m.actuator_biasprm[:, 2] = -kv
        self.kp, self.kv = kp, kv
        self.gain = np.ones(m.nu)
        self._bias = m.actuator_biasprm
        self._qref = samples.qpos[:, ch.qpos_index]
        self._vref = samples.qvel[:, ch.dof_index]
        # the PD part of ctrl is known in advance: one table (times the legs' gain factor)
        self.pd = kp * self._qref + kv * self._vref
        self.table = ff.torque + self.pd
        self._soft = False
        fz = {s: np.maximum(samples.grf_force[s][:, 2], 0.0) for s in SIDES}
        tot = np.maximum(fz["right"] + fz["left"], 1.0)
        self.load_share = {s: fz[s] / tot for s in SIDES}
        self.balance = np.zeros(m.nu)
        self.assist = np.zeros(6)
        self._ref = mujoco.MjData(m)
        self._jp = np.zeros((3, m.nv))
        self._jr = np.zeros((3, m.nv))
        self._wr = np.zeros(m.nv)
        self._pelvis = ch.body_id("pelvis")
        self._feet = {s: ch.body_id(f"foot_{s[0]}") for s in SIDES}
        self._leg = {}
        for s in SIDES:
            cols = [i for i, c in enumerate(ch.coordinates)
                    if c.split(".")[0] in (f"hip_{s[0]}", f"knee_{s[0]}", f"ankle_{s[0]}")]
            self._leg[s] = (np.array(cols), ch.dof_index[cols])
        st = self.settings
        self._com = (st.com_stiffness * self.mass, st.com_damping * self.mass)
        self._pel = (st.pelvis_stiffness * mgl, st.pelvis_damping * mgl)
        self._as = (st.assist_stiffness * self.mass, st.assist_damping * self.mass,
                    st.assist_rot_stiffness * mgl, st.assist_rot_damping * mgl)
        self._balance_on = any(self._com) or any(self._pel)
        self._assist_pd = any(self._as)
        self._need_ref = self._balance_on or self._assist_pd
        if self._need_ref:
            self._reference_frames()

    def _reference_frames(self) -> None:
        """The reference's pelvis rotation and whole-body centre of mass (and its velocity)
        at every step, once (the balance and the assist compare the state with them)."""
        import mujoco

        m, smp = self.ch.model, self.samples
        n = smp.n
        self._ref_rot = np.zeros((n, 3, 3))
        self._ref_com = np.zeros((n, 3))
        self._ref_comv = np.zeros((n, 3))
        dr = self._ref
        pb = self._pelvis
        for k in range(n):  # once per run, before the physics loop
            dr.qpos[:] = smp.qpos[k]
            dr.qvel[:] = smp.qvel[k]
            mujoco.mj_kinematics(m, dr)
            mujoco.mj_comPos(m, dr)
            self._ref_rot[k] = dr.xmat[pb].reshape(3, 3)
            self._ref_com[k] = dr.subtree_com[pb]
            if self._balance_on:
                mujoco.mj_subtreeVel(m, dr)
                self._ref_comv[k] = dr.subtree_linvel[pb]

    # ------------------------------------------------------------------ per step
    def update(self, i: int, d, in_contact: dict[str, bool] | None = None) -> None:
        """Recompute the balance torques and the root assist from the state in ``d`` (its
        kinematics as ``mj_step`` left them) for reference step ``i``; ``in_contact``:
        which feet touch the floor (for :attr:`ControllerSettings.early_contact_gain`)."""
        import mujoco

        m, ch, smp = self.ch.model, self.ch, self.samples
        pb, rd = self._pelvis, ch.root_dof
        if in_contact is not None:
            self.contact_gains(i, in_contact)
        need_ref = self._need_ref
        if need_ref:
            rot, rot_ref = d.xmat[pb].reshape(3, 3), self._ref_rot[i]
            e_rot = _rotvec(rot_ref, rot)
            e_w = rot_ref @ smp.qvel[i, rd.start + 3:rd.stop] - rot @ d.qvel[rd.start + 3:rd.stop]
        if self._balance_on:
            self.balance[:] = 0.0
            mujoco.mj_subtreeVel(m, d)
            kc, dc = self._com
            force = kc * (self._ref_com[i] - d.subtree_com[pb]) + dc * (
                self._ref_comv[i] - d.subtree_linvel[pb])
            kr, dw = self._pel
            torque = kr * e_rot + dw * e_w
            self._wr[:] = 0.0
            mujoco.mj_applyFT(m, d, force, torque, d.subtree_com[pb], pb, self._wr)
            w_root = self._wr[rd]
            for s in SIDES:
                a = self.load_share[s][i]
                if a < 0.01:
                    continue
                mujoco.mj_jacBody(m, d, self._jp, self._jr, self._feet[s])
                jac = np.vstack([self._jp, self._jr])
                cols, dofs = self._leg[s]
                wf = np.linalg.solve(jac[:, rd].T, a * w_root)
                self.balance[cols] -= jac[:, dofs].T @ wf
        if need_ref or self.settings.assist_residual:
            ka, da, kar, dar = self._as
            gen = self.ff.residual[i].copy() if self.settings.assist_residual else np.zeros(6)
            if self._assist_pd:
                gen[:3] += ka * (smp.qpos[i, rd.start:rd.start + 3] - d.qpos[rd.start:rd.start + 3])
                gen[:3] += da * (smp.qvel[i, rd.start:rd.start + 3] - d.qvel[rd.start:rd.start + 3])
                gen[3:] += rot.T @ (kar * e_rot + dar * e_w)
            self.assist[:] = gen

    def contact_gains(self, i: int, in_contact: dict[str, bool]) -> None:
        """Soften a leg whose foot touches the floor before the reference's stance."""
        g = self.settings.early_contact_gain
        if g >= 1.0:
            return
        changed = False
        for s in SIDES:
            cols, _ = self._leg[s]
            want = g if (in_contact[s] and self.load_share[s][i] <= 0.0) else 1.0
            if self.gain[cols[0]] != want:
                self.gain[cols] = want
                changed = True
        if changed:
            self._bias[:, 1] = -self.kp * self.gain
            self._bias[:, 2] = -self.kv * self.gain
            self._soft = bool((self.gain < 1.0).any())

    def ctrl(self, i: int) -> np.ndarray:
        """The actuators' ``ctrl`` for step ``i`` (feedforward + the PD's reference part +
        balance)."""
        out = self.ff.torque[i] + self.gain * self.pd[i] if self._soft else self.table[i]
        return out + self.balance if self._balance_on else out
