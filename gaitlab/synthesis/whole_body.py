"""Whole-body inverse-dynamics tracking with contact forces that balance the root.

The pelvis of a walking model is not actuated: the only forces that can move the whole
body are gravity and the floor's reaction.  Torques computed as if an external agent held
the pelvis (the free joint's rows of the inverse dynamics left over as a *residual*)
therefore need a root assist to be followed.  Here the floor takes that role:

* **feedforward** (:func:`contact_feedforward`, the normalised torques): the inverse
  dynamics of the reference, ``tau = M qdd + h - Jc^T f``, with the sole forces ``f``
  chosen per step (:class:`ContactForceSolver`: a normal force >= 0 per sole sphere
  near the floor of a foot the source stood on, a tangential force and a free moment per
  foot) so that the free joint's six rows are met as well as the floor allows,
  regularised towards the source's measured (or estimated) ground reaction; what the
  floor cannot provide is the feedforward's *residual*, reported, never applied;
  :func:`planned_feedforward` is the alternative of the controller's own solve on the
  reference;
* **control** (:class:`WholeBodyController`), at every step on the simulated state
  (after ``mj_step1``: its kinematics, inertia ``M`` and bias forces ``h``): the desired
  acceleration ``qdd_ref + Kp e + Kd e'`` of every coordinate *including the pelvis*
  (position and orientation), then one weighted least squares over the accelerations
  and the forces of the sole spheres touching the floor: the free joint's rows of
  ``M qdd + h = Jc^T f (+ assist)`` and "touching spheres do not accelerate into or
  along the floor" (``Jc qdd + Jc' qdot = -contact_damping Jc qdot``) as heavy rows,
  the desired accelerations (rows weighted by ``sqrt(M_ii)``, the pelvis
  ``root_weight`` times more) and each foot's reference force shared evenly by its
  touching spheres (a ridge that keeps the centre of pressure off the sole's edges) as
  light ones; normal forces >= 0 by an active set, tangential forces clipped into the
  friction cone.  The motor torques are the joint rows ``M qdd + h - Jc^T f``: balance
  comes from redistributing the floor's reaction under the feet.  The part of the torque
  that differs from the normalised feedforward is the feedback.

A weak PD on the pelvis pose (the root assist) can be added as a last resort; the solve
plans with it and the simulation reports it.
"""

from __future__ import annotations

import numpy as np

from gaitlab.synthesis.mujoco_model import MjCharacter

__all__ = ["ContactForceSolver", "contact_feedforward", "planned_feedforward",
           "WholeBodyController"]

SIDES = ("right", "left")


def _skew(r: np.ndarray) -> np.ndarray:
    """Cross-product matrices ``(k, 3, 3)`` of vectors ``(k, 3)``."""
    out = np.zeros((r.shape[0], 3, 3))
    out[:, 0, 1], out[:, 0, 2] = -r[:, 2], r[:, 1]
    out[:, 1, 0], out[:, 1, 2] = r[:, 2], -r[:, 0]
    out[:, 2, 0], out[:, 2, 1] = -r[:, 1], r[:, 0]
    return out


def _as_slice(idx: np.ndarray):
    """``idx`` as a slice if it is a run of consecutive integers, else itself."""
    idx = np.asarray(idx)
    if idx.size and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
        return slice(int(idx[0]), int(idx[0]) + idx.size)
    return idx


class ContactForceSolver:
    """Floor forces under the feet that produce a required root wrench (module doc).

    ch: the model; friction: usable friction coefficient; margin_m: a sphere whose bottom
    is less than this above the floor can push; moment_arm_m: weight of the torque rows
    (1 N·m of torque error counts as much as ``1 / moment_arm_m`` N of force error);
    ridge: weight of the pull towards the reference forces (per N).
    """

    def __init__(self, ch: MjCharacter, friction: float = 0.8, margin_m: float = 0.004,
                 moment_arm_m: float = 0.1, ridge: float = 0.05):
        self.ch = ch
        self.mu = float(friction)
        self.margin = float(margin_m)
        self.w_m = 1.0 / float(moment_arm_m)
        self.ridge = float(ridge)
        self.sids = np.concatenate([ch.sphere_ids(s) for s in SIDES])
        self.foot_of = np.repeat([0, 1], [len(ch.sphere_ids(s)) for s in SIDES])
        self.radius = np.array([float(ch.model.geom_size[g, 0]) for g in self.sids])
        self.floor = float(ch.floor_z)
        self.feet = np.array([ch.body_id(f"foot_{s[0]}") for s in SIDES])
        self.pelvis = ch.body_id("pelvis")
        self._qc = np.zeros(ch.model.nv)

    def solve(self, pts: np.ndarray, x: np.ndarray, wrench: np.ndarray,
              ref_force: np.ndarray, ref_mz: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Forces for the sphere bottom points ``pts (8, 3)`` (world) and the required
        root wrench ``wrench (6,)`` (world force, world torque about ``x``, the pelvis
        origin); ``ref_force (2, 3)`` / ``ref_mz (2,)``: the reference per foot.

        Returns per foot its force ``(2, 3)``, its application point ``(2, 3)`` and its
        torque about that point ``(2, 3)``, and the unmet root wrench ``(6,)``.
        """
        active = pts[:, 2] - self.floor < self.margin
        force = np.zeros((2, 3))
        point = np.zeros((2, 3))
        torque = np.zeros((2, 3))
        feet = [f for f in (0, 1) if active[self.foot_of == f].any()]
        if not feet or wrench[2] <= 0.0:
            return force, point, torque, wrench.copy()
        idx = np.flatnonzero(active)
        na = idx.size
        nf = len(feet)
        nvar = na + 3 * nf
        a = np.zeros((6, nvar))
        r = pts[idx] - x
        a[2, :na] = 1.0
        a[3, :na] = r[:, 1]
        a[4, :na] = -r[:, 0]
        xref = np.zeros(nvar)
        for j, f in enumerate(feet):
            mine = self.foot_of[idx] == f
            c = pts[idx[mine]].mean(axis=0)
            point[f] = c
            rc = c - x
            k = na + 3 * j
            a[0, k], a[4, k], a[5, k] = 1.0, rc[2], -rc[1]
            a[1, k + 1], a[3, k + 1], a[5, k + 1] = 1.0, -rc[2], rc[0]
            a[5, k + 2] = 1.0
            fz = max(float(ref_force[f, 2]), 0.0)
            xref[:na][mine] = fz / mine.sum()
            xref[k:k + 2] = ref_force[f, :2]
            xref[k + 2] = ref_mz[f]
        w = np.array([1.0, 1.0, 1.0, self.w_m, self.w_m, self.w_m])
        aw = a * w[:, None]
        bw = wrench * w
        hess = aw.T @ aw
        grad = aw.T @ bw + self.ridge ** 2 * xref
        hess[np.diag_indices(nvar)] += self.ridge ** 2
        keep = np.ones(nvar, bool)
        sol = np.zeros(nvar)
        for _ in range(na):  # active set on the normal forces (>= 0)
            kk = np.flatnonzero(keep)
            sol[:] = 0.0
            sol[kk] = np.linalg.solve(hess[np.ix_(kk, kk)], grad[kk])
            neg = np.flatnonzero(sol[:na] < 0.0)
            if neg.size == 0:
                break
            keep[neg] = False
        sol[:na] = np.maximum(sol[:na], 0.0)
        for j, f in enumerate(feet):
            mine = self.foot_of[idx] == f
            nsum = float(sol[:na][mine].sum())
            k = na + 3 * j
            t = sol[k:k + 2]
            lim = self.mu * nsum
            tn = float(np.hypot(t[0], t[1]))
            if tn > lim:
                t *= lim / tn
            force[f] = (t[0], t[1], nsum)
            p = pts[idx[mine]]
            mom = np.cross(p - point[f], np.stack([np.zeros(mine.sum()),
                                                   np.zeros(mine.sum()),
                                                   sol[:na][mine]], axis=1)).sum(axis=0)
            mom[2] += sol[k + 2]
            torque[f] = mom
        unmet = wrench - a @ sol
        return force, point, torque, unmet

    def generalized(self, d, force: np.ndarray, point: np.ndarray, torque: np.ndarray
                    ) -> np.ndarray:
        """``Jc^T f``: the feet's forces as generalized forces ``(nv,)`` at ``d``."""
        import mujoco

        qc = self._qc
        qc[:] = 0.0
        for f in (0, 1):
            if force[f, 2] > 0.0:
                mujoco.mj_applyFT(self.ch.model, d, force[f], torque[f], point[f],
                                  int(self.feet[f]), qc)
        return qc

    def bottoms(self, d) -> np.ndarray:
        """The spheres' lowest points ``(8, 3)`` in ``d``'s kinematics."""
        p = d.geom_xpos[self.sids].copy()
        p[:, 2] -= self.radius
        return p

    def root_wrench(self, d, gen_root: np.ndarray) -> np.ndarray:
        """The free joint's generalized force (world force, pelvis-axes torque) as a world
        force and world torque about the pelvis origin."""
        rot = d.xmat[self.pelvis].reshape(3, 3)
        return np.concatenate([gen_root[:3], rot @ gen_root[3:]])


def contact_feedforward(ch: MjCharacter, samples, morphology, solver: ContactForceSolver
                        | None = None, contact_threshold_n: float = 20.0):
    """Inverse dynamics of ``samples`` with the floor balancing the root (module doc).

    Returns a :class:`~gaitlab.synthesis.controller.Feedforward` whose residual is the
    root wrench the floor could not provide (``(n, 6)``: world force, pelvis-axes torque)
    and the contact forces it used per foot ``(n, 2, 3)`` (N).
    """
    import mujoco

    from gaitlab.synthesis.controller import Feedforward

    solver = solver or ContactForceSolver(ch)
    m = ch.model
    d = mujoco.MjData(m)
    saved = int(m.opt.disableflags)
    m.opt.disableflags = saved | int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    n = samples.n
    torque = np.zeros((n, m.nu))
    residual = np.zeros((n, 6))
    forces = np.zeros((n, 2, 3))
    rd = ch.root_dof
    ref_f = np.stack([samples.grf_force[s] for s in SIDES], axis=1)
    ref_mz = np.stack([samples.grf_free_moment[s] for s in SIDES], axis=1)
    loaded = ref_f[:, :, 2] > contact_threshold_n
    try:
        for k in range(n):  # one inverse dynamics and one small solve per step
            d.qpos[:] = samples.qpos[k]
            d.qvel[:] = samples.qvel[k]
            d.qacc[:] = samples.qacc[k]
            mujoco.mj_inverse(m, d)
            gen = d.qfrc_inverse.copy()
            pts = solver.bottoms(d)
            # only the feet the source stood on can push in the reference
            for f in (0, 1):
                if not loaded[k, f]:
                    pts[solver.foot_of == f, 2] += 1.0
            wrench = solver.root_wrench(d, gen[rd])
            force, point, tq, _ = solver.solve(pts, d.xpos[solver.pelvis], wrench,
                                               ref_f[k], ref_mz[k])
            gen -= solver.generalized(d, force, point, tq)
            torque[k] = gen[ch.dof_index]
            residual[k] = gen[rd]
            forces[k] = force
    finally:
        m.opt.disableflags = saved
    ff = Feedforward(torque, residual, morphology, 0)
    return ff, forces


class WholeBodyController:
    """Inverse-dynamics tracking with contact forces balancing the root (module doc).

    The same interface as :class:`~gaitlab.synthesis.controller.TrackingController`:
    :meth:`update` at every ``settings.balance_interval`` steps (on the state after
    ``mj_step1``: current kinematics, inertia and bias forces), :meth:`ctrl` at every step.
    Gains (``settings``): ``joint_frequency_hz`` / ``root_frequency_hz`` natural
    frequencies of the desired-acceleration PD (critically damped by ``damping_ratio``);
    ``actuator_gain``: share of that PD also built into the actuators (diagonal, so that
    ``implicitfast`` damps it implicitly between control updates).
    """

    def __init__(self, ch: MjCharacter, samples, ff, settings, mass_kg: float,
                 leg_length_m: float, ref_force_scale: float = 1.0):
        import mujoco

        self.ch, self.samples, self.ff = ch, samples, ff
        self.settings = settings.validate()
        self.mass = float(mass_kg)
        self.leg = float(leg_length_m)
        st = self.settings
        m = ch.model
        self.solver = ContactForceSolver(ch, friction=st.contact_friction,
                                         margin_m=st.contact_margin_m,
                                         moment_arm_m=st.moment_arm_m, ridge=st.grf_ridge)
        nv = m.nv
        wj = 2 * np.pi * st.joint_frequency_hz
        wr = 2 * np.pi * st.root_frequency_hz
        z = st.damping_ratio
        self.kp = np.full(nv, wj * wj)
        self.kd = np.full(nv, 2 * z * wj)
        rd = ch.root_dof
        self.kp[rd] = wr * wr
        self.kd[rd] = 2 * z * wr
        d0 = mujoco.MjData(m)
        d0.qpos[:] = samples.qpos[0]
        mujoco.mj_forward(m, d0)
        full = np.zeros((nv, nv))
        mujoco.mj_fullM(m, d0, full)
        diag = np.diag(full)[ch.dof_index]
        self.kp_act = st.actuator_gain * diag * self.kp[ch.dof_index]
        self.kv_act = st.actuator_gain * diag * self.kd[ch.dof_index]
        m.actuator_biasprm[:, 1] = -self.kp_act
        m.actuator_biasprm[:, 2] = -self.kv_act
        self.h = float(m.opt.timestep)
        smp = samples
        self._qj = smp.qpos[:, ch.qpos_index]
        self._vj = smp.qvel[:, ch.dof_index]
        self._rp = smp.qpos[:, ch.root_qpos.start:ch.root_qpos.start + 3]
        from gaitlab.synthesis.mujoco_model import matrix_from_quat

        self._rrot = matrix_from_quat(smp.qpos[:, ch.root_qpos.start + 3:ch.root_qpos.stop])
        self._rv = smp.qvel[:, rd.start:rd.start + 3]
        self._rw = np.einsum("nij,nj->ni", self._rrot, smp.qvel[:, rd.start + 3:rd.stop])
        self._ref_f = np.stack([smp.grf_force[s] for s in SIDES], axis=1) * ref_force_scale
        self._ref_mz = np.stack([smp.grf_free_moment[s] for s in SIDES],
                                axis=1) * ref_force_scale
        self.balance = np.zeros(m.nu)
        self.assist = np.zeros(6)
        self.gain = np.ones(m.nu)
        self._c0 = np.zeros(m.nu)
        self._c1 = np.zeros(m.nu)
        self._k0 = 0
        self._qdd = np.zeros(nv)
        self._qe = np.zeros(4)
        self._ev = np.zeros(3)
        self._full = np.zeros((nv, nv))
        self._jp = np.zeros((3, nv))
        self._jr = np.zeros((3, nv))
        self._jpd = np.zeros((3, nv))
        self._jrd = np.zeros((3, nv))
        # tracking rows weighted by the square root of each coordinate's inertia (the
        # cost of an acceleration error is then about its torque), the pelvis more
        wt = np.maximum(np.sqrt(np.maximum(np.diag(full), 0.0)), st.min_tracking_weight)
        wt[rd] *= st.root_weight
        self._wt = wt
        self._legs = []
        for s in SIDES:
            cols = [i for i, c in enumerate(ch.coordinates)
                    if c.split(".")[0] in (f"hip_{s[0]}", f"knee_{s[0]}", f"ankle_{s[0]}")]
            self._legs.append(ch.dof_index[cols])
        mgl = self.mass * 9.81 * self.leg
        self._as = (st.assist_stiffness * self.mass, st.assist_damping * self.mass,
                    st.assist_rot_stiffness * mgl, st.assist_rot_damping * mgl)
        self._assist_on = any(self._as)
        self._release_n = st.release_load_fraction * self.mass * 9.81
        self._stance_n = 20.0 * ref_force_scale
        self._cap_n = st.sphere_force_cap_bw * self.mass * 9.81
        self._ref_cop = np.stack([smp.grf_cop[s] for s in SIDES], axis=1)
        self._mpc = None
        if st.mpc_horizon_s > 0:
            from gaitlab.synthesis.momentum_mpc import MomentumPlanner

            self._root_body = int(m.body_rootid[self.solver.pelvis])
            self._mpc = MomentumPlanner(
                ch, smp, st, float(m.body_subtreemass[self._root_body]), self._ref_f,
                self._ref_f[:, :, 2] > self._stance_n, self.solver.foot_of,
                self.solver.floor, st.contact_friction)
        # the compiled solve covers the default options (root dofs first)
        # (the momentum plan's prior and the release included; not its wrench rows)
        self._compiled = (st.compiled and rd.start == 0 and st.landing_weight == 0
                          and st.torque_weight == 0 and st.mpc_wrench_weight == 0
                          and st.force_weight == 0 and not st.cop_prior
                          and st.stance_leg_weight == 1.0)
        ns = self.solver.sids.size
        self._prior = np.zeros((ns, 3))
        self._prior_w = np.zeros(ns)
        self._rel = np.array([float(st.release_unloaded), st.release_reference_m,
                              self.solver.floor], float)
        self._plain = self._mpc is None and not st.release_unloaded
        self._fjp, self._fjr, self._fjpd, self._fjrd = (np.zeros((2, 3, nv))
                                                        for _ in range(4))
        self._feet_ids = [int(b) for b in self.solver.feet]
        self._jacdot = bool(st.contact_jacdot)
        self._prm = np.array([st.dynamics_weight, st.contact_weight,
                              st.swing_contact_weight, st.contact_damping, st.sphere_ridge,
                              st.swing_contact_ridge, st.separation_speed_m_s,
                              st.sphere_force_cap_bw * self.mass * 9.81,
                              st.contact_friction], float)
        self._ref_z = np.zeros((smp.n, self.solver.sids.size))
        if st.landing_weight > 0 or st.release_reference_m > 0:
            # the landing rows' targets, the release's reference heights (else unused)
            dr = mujoco.MjData(m)
            for k in range(smp.n):  # the reference's sphere heights, once
                dr.qpos[:] = smp.qpos[k]
                mujoco.mj_kinematics(m, dr)
                self._ref_z[k] = dr.geom_xpos[self.solver.sids, 2] - self.solver.radius
        self._ref_vz = np.gradient(self._ref_z, self.h, axis=0)
        # toe-off: the reference foot carries little and less and less (not heel strike)
        fz = self._ref_f[:, :, 2]
        ahead = np.vstack([fz[min(10, fz.shape[0] - 1):], np.repeat(fz[-1:], min(10, fz.shape[
            0] - 1), axis=0)])
        self._unloading = (fz < self._release_n) & (ahead < fz)
        self._unloading_used = (self._unloading if st.release_load_fraction > 0
                                else np.ones_like(self._unloading))
        self._standing = fz > self._stance_n
        self.planned = np.zeros((smp.n, 2, 3))
        self.updated = np.zeros(smp.n, bool)
        # hinge addresses as slices when contiguous (cheaper than fancy indexing)
        self._qi = _as_slice(ch.qpos_index)
        self._di = _as_slice(ch.dof_index)
        self._kpj = self.kp[ch.dof_index]
        self._kdj = self.kd[ch.dof_index]
        self._act_pd = bool(st.actuator_gain > 0)
        self._as_arr = np.array(self._as, float)
        self._compiled_update = (self._compiled and not self._act_pd
                                 and isinstance(self._qi, slice)
                                 and isinstance(self._di, slice))
        if self._compiled:
            # load (or compile) the kernel now, not inside the timed physics loop (no
            # plan made: the first one is the simulation's)
            mujoco.mj_fullM(m, d0, self._full)
            self._solve_compiled(d0, smp.qacc[0], 0, self.solver.bottoms(d0), False)
        if self._compiled_update:
            from gaitlab.synthesis._wbc_kernel import desired

            desired(np.zeros(nv), np.zeros(6), smp.qacc[0], d0.qpos, d0.qvel,
                    self._qi.start, self._di.start, self._qj[0], self._vj[0], self._kpj,
                    self._kdj, ch.root_qpos.start, rd.start, self._rp[0], self._rv[0],
                    self.kp[0], self.kd[0], self.kp[3], self.kd[3],
                    d0.xmat[self.solver.pelvis].reshape(3, 3), self._rw[0], np.zeros(3),
                    self._as_arr, self._assist_on)

    def bind(self, d):
        """A per-step function ``step(i)`` for the simulation's ``d`` when the whole
        update fits the compiled kernel (:func:`._wbc_kernel.control_step`), else None.

        ``step(i)`` (after ``mj_step1``) does what :meth:`update` then :meth:`ctrl` do
        and writes the torques into ``d.ctrl``: MuJoCo's arrays are bound once as views
        (their memory does not move), the reference tables are indexed inside the
        kernel (its inputs packed into a few arrays, :func:`._wbc_kernel.pack_control`),
        the feet's Jacobians made in it from ``cdof``; Python makes four calls per step
        (``mj_fullM``, two ``mj_jacDot``, the kernel) instead of some forty.
        """
        import mujoco

        if not self._compiled_update or not self._plain:
            return None
        from gaitlab.synthesis._wbc_kernel import control_step, pack_control

        ch, m, sol = self.ch, self.ch.model, self.solver
        rd = ch.root_dof
        feet = [int(b) for b in sol.feet]
        chains = []
        for b in feet:  # each foot's dofs and their ancestors', as mj_jac walks them
            while m.body_dofnum[b] == 0 and b > 0:
                b = int(m.body_parentid[b])
            chain, da = [], int(m.body_dofadr[b] + m.body_dofnum[b] - 1)
            while da >= 0:
                chain.append(da)
                da = int(m.dof_parentid[da])
            chains.append(np.array(chain, np.int64))
        nh = self._di.stop - self._di.start
        adr = [self._qi.start, self._di.start, ch.root_qpos.start, rd.start, nh,
               int(m.body_rootid[feet[0]])]
        reft, refb, ints, fl = pack_control(
            self.samples.qacc, self._qj, self._vj, self._rp, self._rv, self._rrot,
            self._rw, self._ref_f, self._standing, self._unloading_used, adr,
            sol.sids, sol.foot_of, feet, chains, self._jacdot, self._assist_on,
            self._kpj, self._kdj, self._wt, sol.radius,
            [self.kp[0], self.kd[0], self.kp[3], self.kd[3]], self._as_arr, sol.floor,
            sol.margin, self._prm)
        jac = np.zeros((4, 2, 3, m.nv))
        full, h, q, v, ctrl = self._full, d.qfrc_bias, d.qpos, d.qvel, d.ctrl
        xpos, geom_xpos, xmat_pelvis = d.xpos, d.geom_xpos, d.xmat[sol.pelvis]
        cdof, subtree_com = d.cdof, d.subtree_com
        planned, updated, assist = self.planned, self.updated, self.assist
        jacdot = self._jacdot
        full_m, jacdot_f = mujoco.mj_fullM, mujoco.mj_jacDot
        jpd0, jrd0, jpd1, jrd1 = jac[2, 0], jac[3, 0], jac[2, 1], jac[3, 1]
        f0, f1 = feet
        o0, o1 = xpos[f0], xpos[f1]

        def step(i: int) -> None:
            full_m(m, d, full)
            if jacdot:
                jacdot_f(m, d, jpd0, jrd0, o0, f0)
                jacdot_f(m, d, jpd1, jrd1, o1, f1)
            control_step(i, ctrl, planned, assist, full, h, q, v, xmat_pelvis, geom_xpos,
                         xpos, cdof, subtree_com, jac, reft, refb, ints, fl)
            updated[i] = True

        # load (or compile) the kernel now, not inside the timed physics loop
        control_step(0, ctrl.copy(), planned.copy(), assist.copy(), full, h, q, v,
                     xmat_pelvis, geom_xpos, xpos, cdof, subtree_com, jac, reft, refb, ints,
                     fl)
        return step

    def update(self, i: int, d, in_contact=None) -> None:
        """The torques for step ``i`` from the state in ``d`` (after ``mj_step1``)."""
        import mujoco

        ch = self.ch
        rd = ch.root_dof
        qi, di = self._qi, self._di
        s0 = ch.root_qpos.start
        e = self._qdd
        q = d.qpos
        v = d.qvel
        if self._compiled_update:
            from gaitlab.synthesis._wbc_kernel import desired

            rot = d.xmat[self.solver.pelvis].reshape(3, 3)
            mujoco.mju_mat2Quat(self._qe, (self._rrot[i] @ rot.T).ravel())
            mujoco.mju_quat2Vel(self._ev, self._qe, 1.0)
            desired(e, self.assist, self.samples.qacc[i], q, v, qi.start, di.start,
                    self._qj[i], self._vj[i], self._kpj, self._kdj, s0, rd.start,
                    self._rp[i], self._rv[i], self.kp[0], self.kd[0], self.kp[3],
                    self.kd[3], rot, self._rw[i], self._ev, self._as_arr, self._assist_on)
            tau, force = self._solve(d, e, i)
            self.planned[i] = force
            self.updated[i] = True
            self._c0 = tau
            self._k0 = i
            return
        e[:] = self.samples.qacc[i]
        e[di] += self._kpj * (self._qj[i] - q[qi]) + self._kdj * (self._vj[i] - v[di])
        e[rd.start:rd.start + 3] += (self.kp[0] * (self._rp[i] - q[s0:s0 + 3])
                                     + self.kd[0] * (self._rv[i] - v[rd.start:rd.start + 3]))
        rot = d.xmat[self.solver.pelvis].reshape(3, 3)
        mujoco.mju_mat2Quat(self._qe, (self._rrot[i] @ rot.T).ravel())
        mujoco.mju_quat2Vel(self._ev, self._qe, 1.0)
        w_err = self._rw[i] - rot @ v[rd.start + 3:rd.stop]
        e[rd.start + 3:rd.stop] += rot.T @ (self.kp[3] * self._ev + self.kd[3] * w_err)
        if self._assist_on:
            self._root_assist(i, d, rot, w_err)
        tau, force = self._solve(d, e, i)
        self.planned[i] = force
        self.updated[i] = True
        # the actuators' own PD holds the state predicted until the next update
        if self._act_pd:
            self._c0 = tau + self.kp_act * q[qi] + self.kv_act * v[di]
            self._c1 = self.kp_act * v[di] * self.h
        else:
            self._c0 = tau
        self._k0 = i

    def _foot_jacobians(self, d, pts: np.ndarray, spheres: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
        """Point Jacobians ``(k, 3, nv)`` of ``spheres`` at ``pts`` and ``Jdot qdot``
        ``(k, 3)``: two MuJoCo calls per foot (at its origin), moved to each point."""
        import mujoco

        m = self.ch.model
        sol = self.solver
        k = spheres.size
        jac = np.zeros((k, 3, m.nv))
        jdv = np.zeros((k, 3))
        qv = d.qvel
        for f in (0, 1):
            mine = np.flatnonzero(sol.foot_of[spheres] == f)
            if mine.size == 0:
                continue
            body = int(sol.feet[f])
            o = d.xpos[body]
            jp, jr = self._jp, self._jr
            mujoco.mj_jac(m, d, jp, jr, o, body)
            r = pts[spheres[mine]] - o
            sk = _skew(r)
            jac[mine] = jp[None] - sk @ jr[None]
            if self.settings.contact_jacdot:
                w = jr @ qv
                jpd, jrd = self._jpd, self._jrd
                mujoco.mj_jacDot(m, d, jpd, jrd, o, body)
                rdot = np.cross(w, r)
                jdv[mine] = (jpd @ qv)[None] - np.cross(rdot, w) - np.einsum(
                    "kij,j->ki", sk, jrd @ qv)
        return jac, jdv

    def _solve_compiled(self, d, qdd_des: np.ndarray, i: int, pts: np.ndarray,
                        with_plan: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_solve` by the compiled kernel (:func:`._wbc_kernel.plan`, or
        :func:`._wbc_kernel.plan_prior` with the momentum plan's prior or the release):
        the same least squares, for the default options (no landing rows, foot totals,
        centre of pressure prior, stance-leg weights or the plan's wrench rows)."""
        import mujoco

        from gaitlab.synthesis._wbc_kernel import plan, plan_prior

        m = self.ch.model
        sol = self.solver
        touching = pts[:, 2] - sol.floor < sol.margin
        xpos = d.xpos
        for f in (0, 1):  # both feet (a foot off the floor is not used by the kernel)
            body = self._feet_ids[f]
            mujoco.mj_jac(m, d, self._fjp[f], self._fjr[f], xpos[body], body)
            if self._jacdot:
                mujoco.mj_jacDot(m, d, self._fjpd[f], self._fjrd[f], xpos[body], body)
        if self._plain:
            gen, force, qdd = plan(self._full, d.qfrc_bias, d.qvel, pts, touching,
                                   sol.foot_of, self._fjp, self._fjr, self._fjpd,
                                   self._fjrd, xpos[sol.feet], self._jacdot,
                                   self._standing[i], self._unloading_used[i], self._wt,
                                   qdd_des, self._ref_f[i], self.assist, self._prm)
        else:
            mpc = self._mpc
            if mpc is not None and with_plan:
                self._replan(d, i, pts)
                self._prior[:] = mpc.plan_force
                self._prior_w[:] = np.where(mpc.plan_on,
                                            max(self.settings.mpc_weight, 1e-6), 0.0)
            self.last_kernel_args = (
                self._full, d.qfrc_bias, d.qvel, pts, touching, sol.foot_of, self._fjp,
                self._fjr, self._fjpd, self._fjrd, xpos[sol.feet], self._jacdot,
                self._standing[i], self._unloading_used[i], self._wt, qdd_des,
                self._ref_f[i], self.assist, self._prm, self._prior, self._prior_w,
                self._ref_z[i], self._rel)
            gen, force, qdd = plan_prior(*self.last_kernel_args)
        self.last_qdd = qdd
        return gen[self._di], force

    def _solve(self, d, qdd_des: np.ndarray, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Accelerations and contact forces by weighted least squares (module doc):
        root dynamics and contact-point accelerations (heavy rows), tracking of
        ``qdd_des`` (inertia-weighted) and a pull of the contact forces towards the
        reference; normal forces >= 0 (and <= a cap) by an active set, tangential ones
        clipped into the friction cone.  The least squares ``|W (x - x0)|^2 + sum
        s^2 |C x - c|^2`` over ``x = (qdd, f)`` is solved in its small dual form
        ``x = x0 + W^-2 C^T (S^-2 + C W^-2 C^T)^-1 (c - C x0)`` (one row per constraint,
        not per unknown).  Returns the joint torques and the force per foot ``(2, 3)``."""
        import mujoco

        ch, m = self.ch, self.ch.model
        nv = m.nv
        rd = ch.root_dof
        st = self.settings
        full = self._full
        mujoco.mj_fullM(m, d, full)
        h = d.qfrc_bias
        sol = self.solver
        pts = sol.bottoms(d)
        if self._compiled:
            return self._solve_compiled(d, qdd_des, i, pts)
        act = np.flatnonzero(pts[:, 2] - sol.floor < sol.margin)
        standing = self._ref_f[i, :, 2] > self._stance_n
        land = np.zeros(0, int)
        if st.landing_weight > 0:
            land = np.flatnonzero(standing[sol.foot_of] & (self._ref_z[i] - sol.floor < 0.002)
                                  & ~(pts[:, 2] - sol.floor < sol.margin))
        jac_all, jdv_all = self._foot_jacobians(d, pts, np.concatenate([act, land]))
        jc3, jdv3 = jac_all[:act.size], jdv_all[:act.size]
        if act.size and st.separation_speed_m_s > 0:
            # a sphere leaving the floor while its foot unloads (toe-off) is let go:
            # holding it would take a large force on a light foot
            unloading = (self._unloading[i] if st.release_load_fraction > 0
                         else np.ones(2, bool))
            vz = jc3[:, 2] @ d.qvel
            stay = ~(unloading[sol.foot_of[act]] & (vz >= st.separation_speed_m_s))
            act, jc3, jdv3 = act[stay], jc3[stay], jdv3[stay]
        na = act.size
        nx = nv + 3 * na
        jc = jc3.reshape(3 * na, nv)
        foot = sol.foot_of[act]
        # unknowns: their prior x0 and inverse squared weight
        x0 = np.empty(nx)
        wt = self._wt.copy()
        if st.stance_leg_weight != 1.0:
            for f in (0, 1):
                if (foot == f).any():
                    # a standing leg follows the pelvis and the foot, not its own angles
                    wt[self._legs[f]] *= st.stance_leg_weight
        winv = np.empty(nx)
        winv[:nv] = 1.0 / wt ** 2
        x0[:nv] = qdd_des
        for f in (0, 1):
            mine = np.flatnonzero(foot == f)
            if mine.size == 0:
                continue
            # the foot's reference force shared evenly: keeps the centre of pressure
            # inside the sole, away from an edge the foot would roll over; a foot that
            # touches while the reference swings it is held to little load
            w = max(st.sphere_ridge if standing[f] else st.swing_contact_ridge, 1e-6)
            share = np.full(mine.size, 1.0 / mine.size)
            if st.cop_prior and standing[f] and mine.size > 1:
                # nearer the reference's centre of pressure (blended with the even
                # share: a prior at the sole's edge would roll the foot over it)
                dist2 = np.sum((pts[act[mine], :2] - self._ref_cop[i, f, :2]) ** 2, axis=1)
                wi = 1.0 / (dist2 + st.cop_prior_softening_m ** 2)
                share = (1 - st.cop_prior_blend) * share + st.cop_prior_blend * wi / wi.sum()
            idx = nv + 3 * mine[:, None] + np.arange(3)
            x0[idx] = share[:, None] * self._ref_f[i, f]
            winv[idx] = 1.0 / w ** 2
        if self._mpc is not None and na:
            self._momentum_prior(d, i, pts, act, x0, winv)
        # constraints (soft): root dynamics, contact accelerations, foot totals, landing
        blocks_c, blocks_d, blocks_s = [], [], []
        cd = np.zeros((6, nx))
        cd[:, :nv] = full[rd]
        cd[:, nv:] = -jc[:, rd].T
        blocks_c.append(cd)
        blocks_d.append(self.assist - h[rd])
        blocks_s.append(np.full(6, st.dynamics_weight))
        rows_of = np.full((na, 3), -1)  # each sphere's contact rows (-1: none)
        if na:
            # a foot that touches while the reference swings it is not stopped dead
            # (that would take an impulse from the whole body): its rows are weak
            wcs = np.repeat(np.where(standing[foot], st.contact_weight,
                                     st.contact_weight * st.swing_contact_weight), 3)
            on = wcs > 0
            if on.any():
                cc = np.zeros((int(on.sum()), nx))
                cc[:, :nv] = jc[on]
                blocks_c.append(cc)
                blocks_d.append(-(st.contact_damping * (jc[on] @ d.qvel)
                                  + jdv3.reshape(-1)[on]))
                blocks_s.append(wcs[on])
                rows_of.reshape(-1)[on] = 6 + np.arange(int(on.sum()))
            if st.force_weight > 0:
                cf = np.zeros((6, nx))
                for f in (0, 1):
                    mine = np.flatnonzero(foot == f)
                    for c in range(3):
                        cf[3 * f + c, nv + 3 * mine + c] = 1.0
                blocks_c.append(cf)
                blocks_d.append(self._ref_f[i].reshape(-1))
                blocks_s.append(np.full(6, st.force_weight))
        if self._mpc is not None and na and st.mpc_wrench_weight > 0:
            # the touching spheres' total force and moment about the centre of mass at
            # the plan's: the posture is solved with the momentum's rate held
            cw_ = np.zeros((6, nx))
            r = pts[act] - self._mpc.plan_com
            for c in range(3):
                cw_[c, nv + c::3] = 1.0
            sk = _skew(r)  # moment r x f = skew(r) f, per sphere
            for j in range(na):
                cw_[3:, nv + 3 * j:nv + 3 * j + 3] = sk[j] / 0.1
            blocks_c.append(cw_)
            pw = self._mpc.plan_wrench.copy()
            pw[3:] /= 0.1
            blocks_d.append(pw)
            blocks_s.append(np.full(6, st.mpc_wrench_weight))
        if st.torque_weight > 0 and self.ff is not None:
            # the motor torques pulled towards the normalised feedforward: the
            # feedback is what the tracking and the balance need beyond it
            di = ch.dof_index
            ct = np.zeros((di.size, nx))
            ct[:, :nv] = full[di]
            if na:
                ct[:, nv:] = -jc[:, di].T
            blocks_c.append(ct)
            blocks_d.append(self.ff.torque[i] - h[di])
            blocks_s.append(np.full(di.size, st.torque_weight))
        if land.size:
            jl = jac_all[len(jac_all) - land.size:, 2]
            wl = 2 * np.pi * st.landing_frequency_hz
            vzl = jl @ d.qvel
            cl = np.zeros((land.size, nx))
            cl[:, :nv] = jl
            blocks_c.append(cl)
            blocks_d.append(wl * wl * (self._ref_z[i, land] - pts[land, 2])
                            + 2 * wl * (self._ref_vz[i, land] - vzl))
            blocks_s.append(np.full(land.size, st.landing_weight))
        cmat = np.vstack(blocks_c)
        cvec = np.concatenate(blocks_d)
        sinv = 1.0 / np.concatenate(blocks_s) ** 2
        cap = self._cap_n
        x = x0
        release = bool(st.release_unloaded and na)
        released = np.zeros(na, bool)
        held = np.zeros(na, bool)
        for _ in range(3 * na + 1):  # active set: drop spheres that would pull, cap pushes
            cw = cmat * winv
            k = cw @ cmat.T
            k[np.diag_indices_from(k)] += sinv
            x = x0 + cw.T @ np.linalg.solve(k, cvec - cmat @ x0)
            fz = x[nv + 2::3]
            free = winv[nv + 2::3] > 0
            neg = np.flatnonzero((fz < -1e-9) & free)
            big = np.flatnonzero((fz > cap) & free)
            back = np.zeros(0, int)
            if release and released.any():
                # a released sphere that would then accelerate into the floor (beyond
                # the contact rows' damping) is held again
                az = (jc[2::3] @ x[:nv] + jdv3[:, 2]
                      + st.contact_damping * (jc[2::3] @ d.qvel))
                back = np.flatnonzero(released & (az < -1e-6))
            if neg.size == 0 and big.size == 0 and back.size == 0:
                break
            for j in back:
                released[j], held[j] = False, True
                rows = rows_of[j][rows_of[j] >= 0]
                sinv[rows] = 1.0 / wcs[3 * j] ** 2
            for j in neg:
                winv[nv + 3 * j:nv + 3 * j + 3] = 0.0
                x0[nv + 3 * j:nv + 3 * j + 3] = 0.0
                if release and not held[j] and (
                        st.release_reference_m <= 0
                        or self._ref_z[i, act[j]] - sol.floor > st.release_reference_m):
                    # no force on it: not held still (its foot may roll; with
                    # release_reference_m only where the reference lifts it too)
                    released[j] = True
                    sinv[rows_of[j][rows_of[j] >= 0]] = 1e12
            for j in big:
                winv[nv + 3 * j + 2] = 0.0
                x0[nv + 3 * j + 2] = cap
        fc = x[nv:].reshape(-1, 3).copy()
        fc[:, 2] = np.maximum(fc[:, 2], 0.0)
        tn = np.hypot(fc[:, 0], fc[:, 1])
        lim = sol.mu * fc[:, 2]
        over = tn > lim
        if over.any():
            fc[over, :2] *= (lim[over] / np.maximum(tn[over], 1e-12))[:, None]
        qdd = x[:nv]
        self.last_qdd = qdd
        gen = full @ qdd + h
        force = np.zeros((2, 3))
        if na:
            gen -= jc.T @ fc.ravel()
            for f in (0, 1):
                force[f] = fc[foot == f].sum(axis=0)
        return gen[ch.dof_index], force

    def _momentum_prior(self, d, i: int, pts: np.ndarray, act: np.ndarray,
                        x0: np.ndarray, winv: np.ndarray) -> None:
        """The touching spheres' force prior from the momentum plan
        (:mod:`.momentum_mpc`), re-planned every ``mpc_interval`` steps: ``x0`` and
        ``winv`` (the solve's prior and inverse squared weights) changed in place."""

        mpc = self._mpc
        nv = self.ch.model.nv
        self._replan(d, i, pts)
        planned = mpc.plan_on[act]
        idx = nv + 3 * np.flatnonzero(planned)[:, None] + np.arange(3)
        x0[idx] = mpc.plan_force[act[planned]]
        winv[idx] = 1.0 / max(self.settings.mpc_weight, 1e-6) ** 2

    def _replan(self, d, i: int, pts: np.ndarray) -> None:
        """A new momentum plan on the simulated state if ``mpc_interval`` steps have
        passed since the last (or the simulation went back)."""
        import mujoco

        mpc = self._mpc
        if i - mpc.last_step >= self.settings.mpc_interval or i < mpc.last_step:
            mujoco.mj_subtreeVel(self.ch.model, d)
            rb = self._root_body
            com = d.subtree_com[rb].copy()
            corr = None
            if self.settings.mpc_orientation_hz > 0:
                from gaitlab.synthesis.momentum_mpc import centroidal_inertia

                # self._ev: the pelvis' orientation error (world), set by update()
                corr = (2 * np.pi * self.settings.mpc_orientation_hz
                        * centroidal_inertia(self.ch.model, d, com) @ self._ev)
            mpc.solve(i, com, d.subtree_linvel[rb].copy(), d.subtree_angmom[rb].copy(),
                      pts, pts[:, 2] - self.solver.floor < self.solver.margin, corr)

    def _root_assist(self, i: int, d, rot: np.ndarray, w_err: np.ndarray) -> None:
        """A weak PD on the pelvis pose (last resort, reported): world force, torque in the
        pelvis axes; the contact solve plans with it."""
        ka, da, kr, dr = self._as
        rd = self.ch.root_dof
        s0 = self.ch.root_qpos.start
        self.assist[:3] = (ka * (self._rp[i] - d.qpos[s0:s0 + 3])
                           + da * (self._rv[i] - d.qvel[rd.start:rd.start + 3]))
        self.assist[3:] = rot.T @ (kr * self._ev + dr * w_err)

    def ctrl(self, i: int) -> np.ndarray:
        """The actuators' ``ctrl`` for step ``i``."""
        if i == self._k0:
            return self._c0
        return self._c0 + (i - self._k0) * self._c1


def planned_feedforward(ch: MjCharacter, samples, morphology, settings,
                        mass_kg: float, leg_length_m: float):
    """The normalised torques as the controller's own contact solve on the reference.

    At every step of the reference (its state, its acceleration as the desired one, no
    feedback, no assist) the same least squares as :class:`WholeBodyController` chooses
    the sole forces; where the floor cannot balance the root the pelvis' acceleration is
    changed slightly rather than pushed by an assist.  Returns a
    :class:`~gaitlab.synthesis.controller.Feedforward` (torque of the contact-consistent
    motion; residual: the root wrench that following the reference *exactly* would have
    needed beyond the floor's forces) and the planned force per foot ``(n, 2, 3)``.
    """
    from dataclasses import replace

    import mujoco

    from gaitlab.synthesis.controller import Feedforward

    st = replace(settings, assist_stiffness=0.0, assist_damping=0.0,
                 assist_rot_stiffness=0.0, assist_rot_damping=0.0, assist_residual=False)
    ctl = WholeBodyController(ch, samples, None, st, mass_kg, leg_length_m)
    m = ch.model
    d = mujoco.MjData(m)
    n = samples.n
    rd = ch.root_dof
    torque = np.zeros((n, m.nu))
    residual = np.zeros((n, 6))
    forces = np.zeros((n, 2, 3))
    for k in range(n):  # one forward pass and one small solve per step
        d.qpos[:] = samples.qpos[k]
        d.qvel[:] = samples.qvel[k]
        mujoco.mj_forward(m, d)
        tau, force = ctl._solve(d, samples.qacc[k], k)
        torque[k] = tau
        forces[k] = force
        # the root's shortfall: what the reference acceleration needs beyond the plan
        residual[k] = (ctl._full @ (samples.qacc[k] - ctl.last_qdd))[rd]
    return Feedforward(torque, residual, morphology, 0), forces
