"""Forward dynamics of a resynthesis: the MuJoCo loop, as a cancellable job.

:func:`simulate` starts from the reference's first state (pose and velocities of the
analysed motion), steps the model with the controller's torques and root assist, and
records the motion, the torques and the contact forces.  It is a generator of
:class:`~gaitlab.jobs.Progress` (one step of progress every ``progress_every_s`` of
simulated time, where a cancel flag can stop it) and returns a
:class:`SimulationResult`.

A diverging simulation stops with a :class:`~gaitlab.errors.PhysicsError` that says what
happened and when: a non-finite state, one of MuJoCo's warnings (bad ``qacc`` / ``qvel``
/ ``qpos`` / ``ctrl``, contact or constraint buffer full), or a fall -- the pelvis more
than ``max_pelvis_drop_m`` below its reference height, or the trunk tilted more than
``max_trunk_tilt_deg`` from the reference's.
"""

from __future__ import annotations

import time as time_module
from dataclasses import dataclass

import numpy as np

from gaitlab.errors import ParameterError, PhysicsError
from gaitlab.jobs import Job, Progress
from gaitlab.synthesis.controller import ReferenceSamples, TrackingController
from gaitlab.synthesis.mujoco_model import MjCharacter

__all__ = ["SimulationSettings", "SimulationResult", "simulate", "contact_wrenches"]

SIDES = ("right", "left")


@dataclass(frozen=True)
class SimulationSettings:
    """progress_every_s: simulated time between two progress reports (and cancel checks);
    max_pelvis_drop_m / max_trunk_tilt_deg: what counts as a fall."""

    progress_every_s: float = 0.05
    max_pelvis_drop_m: float = 0.25
    max_trunk_tilt_deg: float = 45.0

    def validate(self) -> SimulationSettings:
        if not (np.isfinite(self.progress_every_s) and self.progress_every_s > 0):
            raise ParameterError("progress_every_s", self.progress_every_s, "a positive time")
        if not (np.isfinite(self.max_pelvis_drop_m) and self.max_pelvis_drop_m > 0):
            raise ParameterError("max_pelvis_drop_m", self.max_pelvis_drop_m, "a positive drop")
        if not (0 < self.max_trunk_tilt_deg <= 90):
            raise ParameterError("max_trunk_tilt_deg", self.max_trunk_tilt_deg,
                                 "an angle between 0 and 90 deg")
        return self


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """What one simulation produced, one row per step after the initial state.

    time ``(n,)`` s; qpos ``(n, nq)`` / qvel ``(n, nv)`` (MuJoCo's, after each step);
    torque ``(n, nu)`` N·m the actuators' force at the start of each step; damping
    ``(n, nu)`` their velocity gain then (N·m·s/rad; ``implicitfast`` applies the force at
    the end-of-step velocity, see :func:`gaitlab.synthesis.resynthesis.applied_torques`);
    feedforward ``(n, nu)`` the normalised part; assist ``(n, 6)``: root-assist world force
    N and world torque N·m;
    contact_force / contact_moment: side -> ``(n, 3)`` the floor's force on the foot (N)
    and its moment about the lab origin (N·m); wall_s: wall-clock time of the loop.
    """

    time: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    torque: np.ndarray
    damping: np.ndarray
    feedforward: np.ndarray
    assist: np.ndarray
    contact_force: dict[str, np.ndarray]
    contact_moment: dict[str, np.ndarray]
    wall_s: float
    timestep_s: float

    @property
    def n_steps(self) -> int:
        return self.time.shape[0]

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return float(self.n_steps * self.timestep_s / max(self.wall_s, 1e-12))


def contact_wrenches(ch: MjCharacter, d, sphere_side: dict[int, int], f6: np.ndarray,
                     out_f: np.ndarray, out_m: np.ndarray) -> None:
    """The floor's force on each foot ``out_f (2, 3)`` and its moment about the origin
    ``out_m (2, 3)`` from ``d``'s contacts (0: right, 1: left)."""
    import mujoco

    out_f[:] = 0.0
    out_m[:] = 0.0
    for c in range(d.ncon):
        con = d.contact[c]
        g1, g2 = int(con.geom1), int(con.geom2)
        side = sphere_side.get(g2)
        sign = 1.0
        if side is None:
            side = sphere_side.get(g1)
            sign = -1.0  # the force acts on geom2; the sphere is geom1
            if side is None:
                continue
        mujoco.mj_contactForce(ch.model, d, c, f6)
        fw = sign * (con.frame.reshape(3, 3).T @ f6[:3])
        out_f[side] += fw
        out_m[side] += np.cross(con.pos, fw)


def _tilt_deg(ra: np.ndarray, rb: np.ndarray) -> float:
    """Angle (deg) between the y (up) axes of two segment rotations."""
    return float(np.degrees(np.arccos(np.clip(ra[:, 1] @ rb[:, 1], -1.0, 1.0))))


def simulate(ch: MjCharacter, controller: TrackingController, samples: ReferenceSamples,
             settings: SimulationSettings | None = None) -> Job[SimulationResult]:
    """Run the forward simulation of ``samples`` (see the module doc)."""
    import mujoco

    settings = (settings or SimulationSettings()).validate()
    m = ch.model
    d = mujoco.MjData(m)
    d.qpos[:] = samples.qpos[0]
    d.qvel[:] = samples.qvel[0]
    mujoco.mj_forward(m, d)
    n = samples.n - 1
    h = float(m.opt.timestep)
    qpos = np.zeros((n, m.nq))
    qvel = np.zeros((n, m.nv))
    torque = np.zeros((n, m.nu))
    damping = np.zeros((n, m.nu))
    assist = np.zeros((n, 6))
    ext = np.zeros((n, 2, 6))
    com = np.zeros((n, 3))
    feet = np.array([ch.body_id("foot_r"), ch.body_id("foot_l")])
    tree = int(m.body_rootid[feet[0]])
    trunk = ch.body_id("trunk")
    dref = mujoco.MjData(m)
    rd = ch.root_dof
    interval = controller.settings.balance_interval
    chunk = max(1, int(round(settings.progress_every_s / h)))
    warn_ids = [int(w) for w in (mujoco.mjtWarning.mjWARN_BADQACC,
                                 mujoco.mjtWarning.mjWARN_BADQVEL,
                                 mujoco.mjtWarning.mjWARN_BADQPOS,
                                 mujoco.mjtWarning.mjWARN_BADCTRL,
                                 mujoco.mjtWarning.mjWARN_CONTACTFULL,
                                 mujoco.mjtWarning.mjWARN_CNSTRFULL)]
    warn_names = {int(v): k for k, v in mujoco.mjtWarning.__members__.items()}
    step1, step2 = mujoco.mj_step1, mujoco.mj_step2
    post = mujoco.mj_rnePostConstraint
    contact = {"right": False, "left": False}
    # MuJoCo's arrays bound once as views (their memory does not move): an attribute
    # access makes a new array object each time, a cost per step that adds up
    d_qpos, d_qvel, d_force, d_ctrl = d.qpos, d.qvel, d.actuator_force, d.ctrl
    d_applied_root = d.qfrc_applied[rd]
    ext_r, ext_l = d.cfrc_ext[int(feet[0])], d.cfrc_ext[int(feet[1])]
    d_com = d.subtree_com[tree]
    c_assist = controller.assist
    assist_on = bool(getattr(controller, "_assist_on", True))  # else it stays zero
    # the actuators' velocity gains are set when the controller is made, not per step
    damping[:] = m.actuator_biasprm[:, 2]
    fast = controller.bind(d) if interval == 1 and hasattr(controller, "bind") else None
    wall = 0.0
    yield Progress(0.0, "simulating")
    i = 0
    while i < n:
        stop = min(n, i + chunk)
        clock = time_module.perf_counter()
        if fast is not None:
            for k in range(i, stop):  # the physics loop, the compiled controller
                step1(m, d)
                fast(k)
                if assist_on:
                    d_applied_root[:] = c_assist
                step2(m, d)
                post(m, d)
                qpos[k] = d_qpos
                qvel[k] = d_qvel
                torque[k] = d_force
                ext[k, 0] = ext_r
                ext[k, 1] = ext_l
                com[k] = d_com
                assist[k] = c_assist
        for k in range(i, stop) if fast is None else ():  # the physics loop, in Python
            # step1: kinematics, inertia, bias forces and contacts of the current state
            step1(m, d)
            if k % interval == 0:
                if k:
                    contact["right"] = ext[k - 1, 0, 5] > 20.0
                    contact["left"] = ext[k - 1, 1, 5] > 20.0
                controller.update(k, d, contact)
            d_ctrl[:] = controller.ctrl(k)
            d.qfrc_applied[rd] = controller.assist
            step2(m, d)
            # contact wrenches of the step (its starting state's contacts): one call
            post(m, d)
            qpos[k] = d.qpos
            qvel[k] = d.qvel
            torque[k] = d.actuator_force
            ext[k] = d.cfrc_ext[feet]
            com[k] = d.subtree_com[tree]
            assist[k] = controller.assist
        wall += time_module.perf_counter() - clock
        t_now = float(samples.time[stop])
        for w in warn_ids:
            if d.warning[w].number > 0:
                raise PhysicsError(f"MuJoCo warning {warn_names.get(w, w)} "
                                   "(the simulation diverged)", t_now)
        if not (np.isfinite(qpos[i:stop]).all() and np.isfinite(torque[i:stop]).all()):
            bad = i + int(np.argmax(~np.isfinite(qpos[i:stop]).all(axis=1)))
            raise PhysicsError("the state became non-finite (NaN or infinite)",
                               float(samples.time[bad + 1]))
        drop = samples.qpos[i + 1:stop + 1, rd.start + 2] - qpos[i:stop, rd.start + 2]
        if drop.max() > settings.max_pelvis_drop_m:
            k = i + int(np.argmax(drop))
            raise PhysicsError(f"the character fell: pelvis {drop.max() * 100:.0f} cm below "
                               "its reference height", float(samples.time[k + 1]))
        dref.qpos[:] = samples.qpos[stop]
        mujoco.mj_kinematics(m, dref)
        tilt = _tilt_deg(d.xmat[trunk].reshape(3, 3), dref.xmat[trunk].reshape(3, 3))
        if tilt > settings.max_trunk_tilt_deg:
            raise PhysicsError(f"the character fell: trunk tilted {tilt:.0f} deg from the "
                               "reference", t_now)
        i = stop
        yield Progress(i / n, f"simulated {t_now - samples.time[0]:.2f} s")
    # the assist torque is in the pelvis axes of each step's starting state: to world
    from gaitlab.synthesis.mujoco_model import matrix_from_quat

    rs = ch.root_qpos
    start = np.vstack([samples.qpos[:1], qpos[:-1]])[:, rs.start + 3:rs.stop]
    assist[:, 3:] = np.einsum("nij,nj->ni", matrix_from_quat(start), assist[:, 3:])
    # cfrc_ext is [torque about the tree's centre of mass, force]: to the lab origin
    force = ext[:, :, 3:]
    moment = ext[:, :, :3] + np.cross(com[:, None, :], force)
    cf = force
    cm = moment
    return SimulationResult(
        time=samples.time[1:n + 1].copy(), qpos=qpos, qvel=qvel, torque=torque,
        damping=-damping,
        feedforward=controller.ff.torque[:n].copy(), assist=assist,
        contact_force={s: cf[:, k] for k, s in enumerate(SIDES)},
        contact_moment={s: cm[:, k] for k, s in enumerate(SIDES)},
        wall_s=wall, timestep_s=h)
