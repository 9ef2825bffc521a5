"""A short-horizon plan of the whole body's momentum through the sole spheres' forces.

Used by :class:`~gaitlab.synthesis.whole_body.WholeBodyController` when
``ControllerSettings.mpc_horizon_s > 0`` (opt-in; measured in
``docs/findings/resynthesis.md``, round 4).  Every ``mpc_interval`` steps, on the
simulated state, the forces of the sole spheres over the next ``mpc_horizon_s`` (knots
``mpc_dt_s`` apart, each force constant over its knot) are chosen so that

* the centre of mass follows the reference's (position and velocity at every knot,
  rows of ``m w^2`` per m and ``m w`` per m/s, ``w = 2 pi mpc_com_frequency_hz``),
* the angular momentum about it follows the reference's (rows of
  ``mpc_angular_weight / dt`` per kg m²/s, i.e. N·m of rate per N of force error),
* each sphere's force stays near its foot's reference force shared evenly (a ridge of
  ``mpc_ridge`` per N),

with the contact schedule taken from the reference: at the first knot the spheres that
touch the floor now, later the spheres the reference holds within ``mpc_contact_m`` of the
floor while its foot is loaded (at the reference's positions moved with the centre of mass'
horizontal error: the foot lands where the legs' tracking puts it relative to the pelvis),
so that the landing foot is planned to take its load as the plates show.  Each sphere's
force is a non-negative combination of the four edges of its friction pyramid (pushing
only, within friction; per foot the centre of pressure then stays inside its spheres), so
the plan is a non-negative least squares (``scipy.optimize.nnls``).  The centre of mass
about which the forces' moments are taken is the reference's moved by the present error
(the moment is then linear in the forces).

With ``mpc_orientation_hz`` the angular momentum aimed at is the reference's plus the
pelvis' orientation error times ``2 pi mpc_orientation_hz`` times the body's centroidal
inertia (:func:`centroidal_inertia`), so that the whole body does not drift in
orientation.

The first knot's forces are the plan the whole-body solve is pulled towards (the prior of
its sphere forces, ``mpc_weight`` per N): the posture is still solved together with the
forces, so the pelvis is not tracked twice (``mpc_wrench_weight`` also holds their total
wrench about the centre of mass at the plan's).  With ``compiled`` the least squares is
built by :func:`._mpc_kernel.build_plan` (~0.1 ms; the numpy build :meth:`_build` gives the
same matrix to 1e-12) and the whole-body solve is the compiled one; the NNLS itself
(``scipy.optimize.nnls``, ~7.5 ms for ~250 unknowns) then takes ~80 % of the simulation,
which runs at about real time with 20 ms knots: it is an experiment, not the default
(``docs/findings/resynthesis.md``, round 4).
"""

from __future__ import annotations

import numpy as np

__all__ = ["MomentumPlanner", "centroidal_inertia", "centroidal_reference"]


def centroidal_inertia(m, d, com: np.ndarray) -> np.ndarray:
    """The whole body's rotational inertia ``(3, 3)`` (kg m²) about ``com`` in ``d``."""
    r = d.xipos[1:] - com
    rot = d.ximat[1:].reshape(-1, 3, 3)
    mass = m.body_mass[1:]
    own = np.einsum("bij,bj,bkj->ik", rot, m.body_inertia[1:], rot)
    rr = np.einsum("b,bi,bj->ij", mass, r, r)
    return own + np.trace(rr) * np.eye(3) - rr


def centroidal_reference(ch, samples) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                               np.ndarray]:
    """The reference's centre of mass ``(n, 3)`` (m), its velocity (m/s), its angular
    momentum about the centre of mass ``(n, 3)`` (kg m²/s) and its sole spheres' lowest
    points ``(n, k, 3)`` (m), from the reference's ``qpos``/``qvel``."""
    import mujoco

    m = ch.model
    d = mujoco.MjData(m)
    rb = int(m.body_rootid[ch.body_id("pelvis")])
    sids = np.concatenate([ch.sphere_ids(s) for s in ("right", "left")])
    rad = m.geom_size[sids, 0]
    n = samples.n
    com, vcom, am = (np.zeros((n, 3)) for _ in range(3))
    pts = np.zeros((n, sids.size, 3))
    for k in range(n):  # once per resynthesis
        d.qpos[:] = samples.qpos[k]
        d.qvel[:] = samples.qvel[k]
        mujoco.mj_forward(m, d)
        mujoco.mj_subtreeVel(m, d)
        com[k] = d.subtree_com[rb]
        vcom[k] = d.subtree_linvel[rb]
        am[k] = d.subtree_angmom[rb]
        pts[k] = d.geom_xpos[sids]
        pts[k, :, 2] -= rad
    return com, vcom, am, pts


class MomentumPlanner:
    """The momentum plan (module doc) for one simulation.

    ch / samples: the model and its reference; settings: the controller's; mass: the
    model's total mass (kg); ref_force ``(n, 2, 3)``: the reference force per foot (N);
    standing ``(n, 2)``: the reference foot is loaded; foot_of ``(k,)``: each sphere's
    foot; floor (m); friction: usable friction coefficient.  ``solves`` counts the plans
    made, ``last_step`` is the step of the latest.
    """

    def __init__(self, ch, samples, settings, mass: float, ref_force: np.ndarray,
                 standing: np.ndarray, foot_of: np.ndarray, floor: float, friction: float):
        st = settings
        self.h = float(ch.model.opt.timestep)
        self.mass = float(mass)
        self.g = np.array(ch.model.opt.gravity, float)
        self.ref_f = ref_force
        self.standing = standing
        self.foot_of = np.asarray(foot_of)
        self.floor = float(floor)
        self.com, self.vcom, self.am, self.pts = centroidal_reference(ch, samples)
        self.n = samples.n
        self.kstep = max(1, int(round(st.mpc_dt_s / self.h)))
        self.dt = self.kstep * self.h
        self.nk = max(1, int(round(st.mpc_horizon_s / self.dt)))
        w = 2 * np.pi * st.mpc_com_frequency_hz
        self.wp = self.mass * w * w
        self.wv = self.mass * w
        self.wl = st.mpc_angular_weight / self.dt
        self.ridge = st.mpc_ridge
        self.contact_m = st.mpc_contact_m
        mu = friction / np.sqrt(2.0)  # the pyramid inscribed in the friction cone
        self.gen = np.array([[mu, 0, 1], [-mu, 0, 1], [0, mu, 1], [0, -mu, 1]], float).T
        self.plan_force = np.zeros((self.foot_of.size, 3))
        self.plan_on = np.zeros(self.foot_of.size, bool)
        self.solves = 0
        self.last_step = -(10 ** 9)  # the step of the last plan
        self.compiled = bool(st.compiled)

    def solve(self, i: int, com: np.ndarray, vcom: np.ndarray, am: np.ndarray,
              pts: np.ndarray, touching: np.ndarray, am_correction: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
        """The plan from step ``i``'s simulated centre of mass ``com``/``vcom``, angular
        momentum ``am`` about it, sphere bottoms ``pts (k, 3)`` and ``touching (k,)``;
        ``am_correction (3,)``: added to the reference's angular momentum at every knot
        (the orientation's feedback, kg m²/s).

        Returns the first knot's force per sphere ``(k, 3)`` (N) and which spheres carry
        one ``(k,)`` (also kept as ``plan_force`` / ``plan_on``)."""
        from scipy.optimize import nnls

        steps = np.minimum(i + self.kstep * np.arange(self.nk + 1), self.n - 1)
        dam = np.zeros(3) if am_correction is None else np.asarray(am_correction, float)
        if self.compiled:
            from gaitlab.synthesis._mpc_kernel import build_plan

            amat, bvec, a0, fm0 = build_plan(
                i, com, vcom, am, dam, pts, touching, steps, self.pts, self.standing,
                self.foot_of, self.floor, self.contact_m, self.com, self.vcom, self.am,
                self.ref_f, self.gen, self.ridge, self.dt, self.mass, self.g, self.wp,
                self.wv, self.wl)
        else:
            amat, bvec, a0, fm0 = self._build(i, steps, com, vcom, am, dam, pts, touching)
        nvar = amat.shape[1]
        if nvar == 0:
            self.plan_force[:] = 0.0
            self.plan_on[:] = False
            return self.plan_force, self.plan_on
        x, _ = nnls(amat, bvec, maxiter=10 * nvar)
        self.solves += 1
        self.last_step = i
        self.plan_force[:] = 0.0
        self.plan_on[:] = False
        for s, sph in enumerate(a0):
            self.plan_force[sph] = self.gen @ x[4 * s:4 * s + 4]
        self.plan_on[a0] = True
        # the first knot's total force and moment about the centre of mass
        self.plan_wrench = fm0 @ x
        self.plan_com = com
        return self.plan_force, self.plan_on

    def _build(self, i: int, steps: np.ndarray, com: np.ndarray, vcom: np.ndarray,
               am: np.ndarray, dam: np.ndarray, pts: np.ndarray, touching: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The plan's NNLS in numpy (what :func:`._mpc_kernel.build_plan` compiles):
        ``amat``, ``bvec``, the first knot's spheres and its edges' total force and
        moment about the centre of mass ``(6, nvar)``."""
        nk = self.nk
        err = com - self.com[i]
        shift = np.array([err[0], err[1], 0.0])
        # which spheres can push at each knot, and where
        avail, where = [], []
        for k in range(nk):
            j = steps[k]
            if k == 0:
                on = touching.copy()
                p = pts
            else:
                near = self.pts[j, :, 2] - self.floor < self.contact_m
                on = near & self.standing[j, self.foot_of]
                # a foot that stands now and still does keeps its present spheres' places
                p = self.pts[j] + shift
                keep = touching & on
                p = np.where(keep[:, None], pts, p)
            avail.append(np.flatnonzero(on))
            where.append(p)
        nvar = 4 * sum(a.size for a in avail)
        # per knot: total force (3, nvar) and moment about the predicted centre of mass
        fmat = np.zeros((nk, 3, nvar))
        mmat = np.zeros((nk, 3, nvar))
        rid_a, rid_b = [], []
        col = 0
        for k in range(nk):
            a = avail[k]
            if a.size == 0:
                continue
            j = steps[k]
            cbar = self.com[j] + err
            r = where[k][a] - cbar
            fz_ref = np.zeros(a.size)
            fxy_ref = np.zeros((a.size, 2))
            for f in (0, 1):
                mine = self.foot_of[a] == f
                if mine.any() and self.standing[j, f]:
                    fz_ref[mine] = max(self.ref_f[j, f, 2], 0.0) / mine.sum()
                    fxy_ref[mine] = self.ref_f[j, f, :2] / mine.sum()
            ns = a.size
            cols = col + np.arange(4 * ns)
            # each sphere's four edges: their forces and moments r x g about cbar
            gens = np.tile(self.gen, ns)  # (3, 4 ns)
            rr = np.repeat(r, 4, axis=0)  # (4 ns, 3)
            fmat[k][:, cols] = gens
            mmat[k][:, cols] = np.cross(rr, gens.T).T
            blk = np.zeros((3 * ns, nvar))
            rows = np.repeat(np.arange(ns) * 3, 4)[None, :] + np.arange(3)[:, None]
            blk[rows, cols[None, :]] = self.ridge * gens
            rid_a.append(blk)
            rid_b.append(self.ridge * np.column_stack([fxy_ref, fz_ref]).ravel())
            col += 4 * ns
        # the centre of mass and the momentum at knots 1..nk
        dt, m = self.dt, self.mass
        rows_a, rows_b = [], []
        acc = fmat / m  # (nk, 3, nvar): each knot's acceleration from the forces
        for k in range(1, nk + 1):
            j = steps[k]
            va = dt * acc[:k].sum(axis=0)
            vb = vcom + k * dt * self.g
            coef = (k - np.arange(k) - 0.5) * dt * dt
            pa = np.tensordot(coef, acc[:k], axes=1)
            pb = com + k * dt * vcom + 0.5 * (k * dt) ** 2 * self.g
            la = dt * mmat[:k].sum(axis=0)
            rows_a += [self.wp * pa, self.wv * va, self.wl * la]
            rows_b += [self.wp * (self.com[j] - pb), self.wv * (self.vcom[j] - vb),
                       self.wl * (self.am[j] + dam - am)]
        amat = np.vstack(rows_a + rid_a) if nvar else np.zeros((9 * nk, 0))
        bvec = np.concatenate(rows_b + rid_b)
        return amat, bvec, avail[0], np.vstack([fmat[0], mmat[0]])
