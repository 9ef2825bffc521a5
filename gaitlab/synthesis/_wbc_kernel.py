"""The whole-body controller's contact solve, compiled (:mod:`.whole_body`).

One call per control step does what :meth:`WholeBodyController._solve` does in numpy
(about a hundred calls on small arrays, ~1 ms): the point Jacobians of the touching
sole spheres from their foot's Jacobians, the release of spheres leaving the floor, the
weighted least squares in its dual form with the active set on the normal forces, the
friction cone and the joint torques.  Compiled by numba on first use and cached on disk.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["plan"]


@njit(cache=True, error_model="numpy")
def plan(full, h, qvel, pts, touching, foot_of, jp, jr, jpd, jrd, origin, jacdot,
         standing, unloading, wt, qdd_des, ref_f, assist, prm):
    """Returns ``gen (nv,)`` (``M qdd + h - Jc^T f``), the force per foot ``(2, 3)`` and
    ``qdd (nv,)``.

    full ``(nv, nv)`` inertia; h ``(nv,)`` bias forces; pts ``(s, 3)`` sphere bottoms;
    touching ``(s,)`` bool; foot_of ``(s,)``; jp/jr/jpd/jrd ``(2, 3, nv)`` the feet's
    Jacobians and their derivatives at ``origin (2, 3)``; standing / unloading ``(2,)``;
    wt ``(nv,)`` tracking weights; ref_f ``(2, 3)``; assist ``(6,)`` root assist (root
    dofs first); prm: dynamics, contact, swing-contact weights, contact damping, sphere
    and swing ridges, separation speed, force cap, friction.
    """
    nv = full.shape[0]
    wdyn, wc, wsw, kd = prm[0], prm[1], prm[2], prm[3]
    ridge, ridge_sw, sep, cap, mu = prm[4], prm[5], prm[6], prm[7], prm[8]
    ns = pts.shape[0]
    # touching spheres: point Jacobians from the foot's (J = Jp - [r]x Jr), released ones
    jc_all = np.zeros((ns, 3, nv))
    jdv_all = np.zeros((ns, 3))
    keep = np.zeros(ns, np.bool_)
    w = np.zeros((2, 3))
    wd = np.zeros((2, 3))
    jpv = np.zeros((2, 3))
    for f in range(2):
        for a in range(3):
            s1 = 0.0
            s2 = 0.0
            s3 = 0.0
            for j in range(nv):
                s1 += jr[f, a, j] * qvel[j]
                s2 += jrd[f, a, j] * qvel[j]
                s3 += jpd[f, a, j] * qvel[j]
            w[f, a] = s1
            wd[f, a] = s2
            jpv[f, a] = s3
    na = 0
    for g in range(ns):
        if not touching[g]:
            continue
        f = foot_of[g]
        r0 = pts[g, 0] - origin[f, 0]
        r1 = pts[g, 1] - origin[f, 1]
        r2 = pts[g, 2] - origin[f, 2]
        for j in range(nv):
            a0, a1, a2 = jr[f, 0, j], jr[f, 1, j], jr[f, 2, j]
            jc_all[g, 0, j] = jp[f, 0, j] - (r1 * a2 - r2 * a1)
            jc_all[g, 1, j] = jp[f, 1, j] - (r2 * a0 - r0 * a2)
            jc_all[g, 2, j] = jp[f, 2, j] - (r0 * a1 - r1 * a0)
        vz = 0.0
        for j in range(nv):
            vz += jc_all[g, 2, j] * qvel[j]
        if unloading[f] and sep > 0 and vz >= sep:
            continue  # leaving the floor while its foot unloads: let go
        keep[g] = True
        na += 1
        if jacdot:
            w0, w1, w2 = w[f, 0], w[f, 1], w[f, 2]
            # rdot = w x r; Jdot qdot = Jpd qdot - rdot x w - r x (Jrd qdot)
            d0 = w1 * r2 - w2 * r1
            d1 = w2 * r0 - w0 * r2
            d2 = w0 * r1 - w1 * r0
            e0, e1, e2 = wd[f, 0], wd[f, 1], wd[f, 2]
            jdv_all[g, 0] = jpv[f, 0] - (d1 * w2 - d2 * w1) - (r1 * e2 - r2 * e1)
            jdv_all[g, 1] = jpv[f, 1] - (d2 * w0 - d0 * w2) - (r2 * e0 - r0 * e2)
            jdv_all[g, 2] = jpv[f, 2] - (d0 * w1 - d1 * w0) - (r0 * e1 - r1 * e0)
    act = np.zeros(na, np.int64)
    k = 0
    for g in range(ns):
        if keep[g]:
            act[k] = g
            k += 1
    nx = nv + 3 * na
    jc = np.zeros((3 * na, nv))
    for j in range(na):
        for a in range(3):
            jc[3 * j + a] = jc_all[act[j], a]
    # unknowns' priors and inverse squared weights
    x0 = np.zeros(nx)
    winv = np.zeros(nx)
    for j in range(nv):
        x0[j] = qdd_des[j]
        winv[j] = 1.0 / (wt[j] * wt[j])
    for f in range(2):
        cnt = 0
        for j in range(na):
            if foot_of[act[j]] == f:
                cnt += 1
        if cnt == 0:
            continue
        wr = ridge if standing[f] else ridge_sw
        if wr < 1e-6:
            wr = 1e-6
        for j in range(na):
            if foot_of[act[j]] == f:
                for a in range(3):
                    x0[nv + 3 * j + a] = ref_f[f, a] / cnt
                    winv[nv + 3 * j + a] = 1.0 / (wr * wr)
    # constraints: root dynamics (6), contact accelerations (3 per touching sphere)
    nc = 6
    for j in range(na):
        if standing[foot_of[act[j]]] or wsw > 0:
            nc += 3
    cm = np.zeros((nc, nx))
    cv = np.zeros(nc)
    sinv = np.zeros(nc)
    for i in range(6):
        for j in range(nv):
            cm[i, j] = full[i, j]
        for j in range(3 * na):
            cm[i, nv + j] = -jc[j, i]
        cv[i] = assist[i] - h[i]
        sinv[i] = 1.0 / (wdyn * wdyn)
    r = 6
    for j in range(na):
        st = standing[foot_of[act[j]]]
        if not st and wsw <= 0:
            continue
        wgt = wc if st else wc * wsw
        for a in range(3):
            vc = 0.0
            for q in range(nv):
                v = jc[3 * j + a, q]
                cm[r, q] = v
                vc += v * qvel[q]
            cv[r] = -(kd * vc + jdv_all[act[j], a])
            sinv[r] = 1.0 / (wgt * wgt)
            r += 1
    x = x0.copy()
    for _ in range(2 * na + 1):  # active set: drop spheres that would pull, cap pushes
        cw = cm * winv
        kk = cw @ cm.T
        for i in range(nc):
            kk[i, i] += sinv[i]
        lam = np.linalg.solve(kk, cv - cm @ x0)
        x = x0 + cw.T @ lam
        changed = False
        for j in range(na):
            iz = nv + 3 * j + 2
            if winv[iz] > 0:
                if x[iz] < -1e-9:
                    for a in range(3):
                        winv[nv + 3 * j + a] = 0.0
                        x0[nv + 3 * j + a] = 0.0
                    changed = True
                elif x[iz] > cap:
                    winv[iz] = 0.0
                    x0[iz] = cap
                    changed = True
        if not changed:
            break
    fc = np.zeros((na, 3))
    force = np.zeros((2, 3))
    for j in range(na):
        fx, fy, fz = x[nv + 3 * j], x[nv + 3 * j + 1], x[nv + 3 * j + 2]
        if fz < 0.0:
            fz = 0.0
        tn = np.hypot(fx, fy)
        lim = mu * fz
        if tn > lim:
            sc = lim / max(tn, 1e-12)
            fx *= sc
            fy *= sc
        fc[j, 0], fc[j, 1], fc[j, 2] = fx, fy, fz
        f = foot_of[act[j]]
        force[f, 0] += fx
        force[f, 1] += fy
        force[f, 2] += fz
    qdd = x[:nv].copy()
    gen = full @ qdd + h
    for j in range(na):
        for a in range(3):
            v = fc[j, a]
            for q in range(nv):
                gen[q] -= jc[3 * j + a, q] * v
    return gen, force, qdd


@njit(cache=True, error_model="numpy")
def desired(e, assist, qacc_ref, q, v, q0, d0, qj_ref, vj_ref, kpj, kdj, s0, r0, rp_ref,
            rv_ref, kp_lin, kd_lin, kp_ang, kd_ang, rot, rw_ref, ev, assist_gains,
            with_assist):
    """The desired acceleration ``e (nv,)`` (reference + PD, pelvis included) and the
    root assist ``assist (6,)`` (world force, pelvis-axes torque), in place.

    q0 / d0: first hinge address in qpos / qvel (hinges consecutive); s0 / r0: the free
    joint's qpos / qvel address; rot: pelvis rotation; ev: rotation vector from the
    pelvis to its reference (world); rw_ref: reference angular velocity (world).
    """
    nh = qj_ref.shape[0]
    for j in range(e.shape[0]):
        e[j] = qacc_ref[j]
    for j in range(nh):
        e[d0 + j] += kpj[j] * (qj_ref[j] - q[q0 + j]) + kdj[j] * (vj_ref[j] - v[d0 + j])
    for a in range(3):
        e[r0 + a] += kp_lin * (rp_ref[a] - q[s0 + a]) + kd_lin * (rv_ref[a] - v[r0 + a])
    # angular velocity error in the world: reference - rot @ local
    werr = np.zeros(3)
    for a in range(3):
        s = 0.0
        for b in range(3):
            s += rot[a, b] * v[r0 + 3 + b]
        werr[a] = rw_ref[a] - s
    for a in range(3):
        s = 0.0
        for b in range(3):
            s += rot[b, a] * (kp_ang * ev[b] + kd_ang * werr[b])
        e[r0 + 3 + a] += s
    if with_assist:
        ka, da, kr, dr = assist_gains[0], assist_gains[1], assist_gains[2], assist_gains[3]
        for a in range(3):
            assist[a] = ka * (rp_ref[a] - q[s0 + a]) + da * (rv_ref[a] - v[r0 + a])
        for a in range(3):
            s = 0.0
            for b in range(3):
                s += rot[b, a] * (kr * ev[b] + dr * werr[b])
            assist[3 + a] = s
