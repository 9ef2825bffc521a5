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

__all__ = ["plan", "plan_prior", "desired", "control_step", "pack_control", "rotation_error"]


@njit(cache=True, error_model="numpy")
def _cholesky_solve(k, b):
    """Solve ``k x = b`` in place (``x`` into ``b``) for a symmetric positive definite
    ``k`` of which the lower triangle is read (and overwritten by its factor)."""
    n = k.shape[0]
    for j in range(n):
        s = k[j, j]
        for c in range(j):
            s -= k[j, c] * k[j, c]
        s = np.sqrt(s) if s > 0.0 else 1e-300
        k[j, j] = s
        for i in range(j + 1, n):
            t = k[i, j]
            for c in range(j):
                t -= k[i, c] * k[j, c]
            k[i, j] = t / s
    for i in range(n):  # L y = b
        t = b[i]
        for c in range(i):
            t -= k[i, c] * b[c]
        b[i] = t / k[i, i]
    for i in range(n - 1, -1, -1):  # L^T x = y
        t = b[i]
        for c in range(i + 1, n):
            t -= k[c, i] * b[c]
        b[i] = t / k[i, i]


@njit(cache=True, error_model="numpy")
def _drop_column(k0, cm, winv, j):
    """Fix unknown ``j`` at its prior: its weight ``winv[j]`` to 0 and its term out of
    the dual matrix's lower triangle ``k0``."""
    w = winv[j]
    if w != 0.0:
        nc = k0.shape[0]
        for a in range(nc):
            ca = w * cm[a, j]
            if ca != 0.0:
                for b in range(a + 1):
                    k0[a, b] -= ca * cm[b, j]
    winv[j] = 0.0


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
    and swing ridges, separation speed, force cap, friction.  (:func:`plan_prior` with
    no per-sphere prior and no release.)
    """
    ns = pts.shape[0]
    return plan_prior(full, h, qvel, pts, touching, foot_of, jp, jr, jpd, jrd, origin,
                      jacdot, standing, unloading, wt, qdd_des, ref_f, assist, prm,
                      np.zeros((ns, 3)), np.zeros(ns), np.zeros(ns), np.zeros(3))


@njit(cache=True, error_model="numpy")
def plan_prior(full, h, qvel, pts, touching, foot_of, jp, jr, jpd, jrd, origin, jacdot,
               standing, unloading, wt, qdd_des, ref_f, assist, prm, prior, prior_w,
               ref_z, rel):
    """:func:`plan` with, per sphere, a force prior ``prior (s, 3)`` (N) held with
    weight ``prior_w (s,)`` (per N; 0: the foot's reference force shared evenly, as in
    :func:`plan`) — the momentum plan's first knot — and the release of
    ``ControllerSettings.release_unloaded``: ``rel = (on, release_reference_m, floor)``
    with ``ref_z (s,)`` the reference's sphere heights (m): a touching sphere the
    active set gives no force loses its contact rows (their weight 1e-6) unless
    ``release_reference_m > 0`` and the reference holds it within that of the floor,
    and is held again if it would then accelerate into the floor, as
    :meth:`WholeBodyController._solve` does.  With no prior and no release the
    arithmetic is :func:`plan`'s, operation for operation.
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
    for j in range(na):
        pw = prior_w[act[j]]
        if pw > 0.0:
            for a in range(3):
                x0[nv + 3 * j + a] = prior[act[j], a]
                winv[nv + 3 * j + a] = 1.0 / (pw * pw)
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
    row0 = np.full(na, -1, np.int64)  # each sphere's first contact row (-1: none)
    for j in range(na):
        st = standing[foot_of[act[j]]]
        if not st and wsw <= 0:
            continue
        wgt = wc if st else wc * wsw
        row0[j] = r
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
    # the dual system (C W^-2 C^T + S^-2) lam = c - C x0, symmetric positive definite:
    # explicit loops and a Cholesky factorisation (at these sizes, BLAS and LAPACK calls
    # cost more in their overhead than in their arithmetic); built once, then updated
    # by the columns whose weight the active set changes
    # a contact row is non-zero only on its foot's chain of dofs: its products run over
    # those columns alone
    chain = np.zeros((2, nv), np.int64)
    nchain = np.zeros(2, np.int64)
    for f in range(2):
        for j in range(nv):
            nz = False
            for a in range(3):
                if jp[f, a, j] != 0.0 or jr[f, a, j] != 0.0:
                    nz = True
            if nz:
                chain[f, nchain[f]] = j
                nchain[f] += 1
    rowfoot = np.full(nc, -1, np.int64)
    r = 6
    for j in range(na):
        if standing[foot_of[act[j]]] or wsw > 0:
            for _a in range(3):
                rowfoot[r] = foot_of[act[j]]
                r += 1
    k0 = np.empty((nc, nc))
    for a in range(nc):
        fa = rowfoot[a]
        for b in range(a + 1):
            sab = 0.0
            if fa < 0:
                for j in range(nx):
                    sab += cm[a, j] * winv[j] * cm[b, j]
            else:
                for c in range(nchain[fa]):
                    j = chain[fa, c]
                    sab += cm[a, j] * winv[j] * cm[b, j]
            k0[a, b] = sab
        k0[a, a] += sinv[a]
    kk = np.empty((nc, nc))
    lam = np.empty(nc)
    release = rel[0] != 0.0 and na > 0
    rel_ref, floor = rel[1], rel[2]
    sadd = np.zeros(nc)  # the released rows' added inverse squared weight
    released = np.zeros(na, np.bool_)
    held = np.zeros(na, np.bool_)
    nit = 3 * na + 1 if release else 2 * na + 1
    for _ in range(nit):  # active set: drop spheres that would pull, cap pushes
        for a in range(nc):
            for b in range(a + 1):
                kk[a, b] = k0[a, b]
            kk[a, a] += sadd[a]
            sa = cv[a]
            for j in range(nx):
                sa -= cm[a, j] * x0[j]
            lam[a] = sa
        _cholesky_solve(kk, lam)
        for j in range(nx):
            sj = 0.0
            for a in range(nc):
                sj += cm[a, j] * lam[a]
            x[j] = x0[j] + winv[j] * sj
        changed = False
        if release:
            for j in range(na):
                if not released[j]:
                    continue
                # a released sphere that would then accelerate into the floor (beyond
                # the contact rows' damping) is held again
                az = jdv_all[act[j], 2]
                vc = 0.0
                for q in range(nv):
                    az += jc[3 * j + 2, q] * x[q]
                    vc += jc[3 * j + 2, q] * qvel[q]
                az += kd * vc
                if az < -1e-6:
                    released[j] = False
                    held[j] = True
                    if row0[j] >= 0:
                        for a in range(3):
                            sadd[row0[j] + a] = 0.0
                    changed = True
        for j in range(na):
            iz = nv + 3 * j + 2
            if winv[iz] > 0:
                if x[iz] < -1e-9:
                    for a in range(3):
                        _drop_column(k0, cm, winv, nv + 3 * j + a)
                        x0[nv + 3 * j + a] = 0.0
                    changed = True
                    if release and not held[j] and (
                            rel_ref <= 0.0 or ref_z[act[j]] - floor > rel_ref):
                        # no force on it: not held still (its foot may roll)
                        released[j] = True
                        if row0[j] >= 0:
                            for a in range(3):
                                sadd[row0[j] + a] = 1e12 - sinv[row0[j] + a]
                elif x[iz] > cap:
                    _drop_column(k0, cm, winv, iz)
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
    gen = np.empty(nv)
    for a in range(nv):
        sa = h[a]
        for j in range(nv):
            sa += full[a, j] * qdd[j]
        gen[a] = sa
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


@njit(cache=True, error_model="numpy")
def rotation_error(rref, rot, ev):
    """The rotation vector ``ev (3,)`` (world, rad) from ``rot`` to ``rref`` (both
    ``(3, 3)``), in place: ``mju_quat2Vel(mju_mat2Quat(rref @ rot.T), 1)``, as MuJoCo."""
    m = np.empty(9)
    for a in range(3):
        for b in range(3):
            s = 0.0
            for c in range(3):
                s += rref[a, c] * rot[b, c]
            m[3 * a + b] = s
    q0 = q1 = q2 = q3 = 0.0
    if m[0] + m[4] + m[8] > 0:
        q0 = 0.5 * np.sqrt(1 + m[0] + m[4] + m[8])
        q1 = 0.25 * (m[7] - m[5]) / q0
        q2 = 0.25 * (m[2] - m[6]) / q0
        q3 = 0.25 * (m[3] - m[1]) / q0
    elif m[0] > m[4] and m[0] > m[8]:
        q1 = 0.5 * np.sqrt(1 + m[0] - m[4] - m[8])
        q0 = 0.25 * (m[7] - m[5]) / q1
        q2 = 0.25 * (m[1] + m[3]) / q1
        q3 = 0.25 * (m[2] + m[6]) / q1
    elif m[4] > m[8]:
        q2 = 0.5 * np.sqrt(1 - m[0] + m[4] - m[8])
        q0 = 0.25 * (m[2] - m[6]) / q2
        q1 = 0.25 * (m[1] + m[3]) / q2
        q3 = 0.25 * (m[5] + m[7]) / q2
    else:
        q3 = 0.5 * np.sqrt(1 - m[0] - m[4] + m[8])
        q0 = 0.25 * (m[3] - m[1]) / q3
        q1 = 0.25 * (m[2] + m[6]) / q3
        q2 = 0.25 * (m[5] + m[7]) / q3
    nq = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    if nq > 1e-15:
        q0, q1, q2, q3 = q0 / nq, q1 / nq, q2 / nq, q3 / nq
    sa = np.sqrt(q1 * q1 + q2 * q2 + q3 * q3)
    if sa < 1e-15:
        ev[0] = ev[1] = ev[2] = 0.0
        return
    ang = 2 * np.arctan2(sa, q0)
    if ang > np.pi:
        ang -= 2 * np.pi
    ev[0], ev[1], ev[2] = q1 / sa * ang, q2 / sa * ang, q3 / sa * ang


@njit(cache=True, error_model="numpy")
def point_jacobian(cdof, subtree_com, point, root, chain, jp, jr):
    """``mj_jac`` for ``point (3,)`` on a body whose dofs (and their ancestors') are
    ``chain``, from MuJoCo's ``cdof (nv, 6)`` (axes about the tree's centre of mass
    ``subtree_com[root]``); only the chain's columns of ``jp`` / ``jr`` are written."""
    o0 = point[0] - subtree_com[root, 0]
    o1 = point[1] - subtree_com[root, 1]
    o2 = point[2] - subtree_com[root, 2]
    for c in range(chain.shape[0]):
        j = chain[c]
        a0, a1, a2 = cdof[j, 0], cdof[j, 1], cdof[j, 2]
        jr[0, j], jr[1, j], jr[2, j] = a0, a1, a2
        jp[0, j] = cdof[j, 3] + a1 * o2 - a2 * o1
        jp[1, j] = cdof[j, 4] + a2 * o0 - a0 * o2
        jp[2, j] = cdof[j, 5] + a0 * o1 - a1 * o0


def pack_control(qacc, qj, vj, rp, rv, rrot, rw, ref_f, standing, unloading, adr,
                 sids, foot_of, feet, chains, jacdot, with_assist, kpj, kdj, wt, radius,
                 rootg, assist_gains, floor, margin, prm):
    """The per-run inputs of :func:`control_step` packed into four arrays (a compiled
    call's cost grows with its number of array arguments): the reference as one float
    row per step ``reft`` (qacc, hinge angles and speeds, pelvis position, velocity,
    rotation, angular velocity, force per foot) and one bool row ``refb`` (standing,
    unloading per foot); the integers ``ints`` (addresses [q0, d0, s0, r0, nh, root
    body], the sphere count, the feet's bodies, the flags, the chains' lengths, then the
    sphere geoms, their feet and the chains) and the constants ``fl`` (joint kp, kd,
    tracking weights, sphere radii, root gains, assist gains, floor, margin, plan's
    prm)."""
    n = qacc.shape[0]
    reft = np.ascontiguousarray(np.hstack([
        qacc, qj, vj, rp, rv, rrot.reshape(n, 9), rw, ref_f.reshape(n, 6)]), dtype=float)
    refb = np.ascontiguousarray(np.hstack([standing, unloading]), dtype=np.bool_)
    ints = np.concatenate([np.asarray(adr, np.int64),
                           [len(sids), feet[0], feet[1], int(jacdot), int(with_assist),
                            len(chains[0]), len(chains[1])],
                           sids, foot_of, chains[0], chains[1]]).astype(np.int64)
    fl = np.concatenate([kpj, kdj, wt, radius, rootg, assist_gains, [floor, margin],
                         prm]).astype(float)
    return reft, refb, ints, fl


@njit(cache=True, error_model="numpy")
def control_step(i, ctrl, planned, assist, full, h, q, v, xmat_pelvis, geom_xpos, xpos,
                 cdof, subtree_com, jac, reft, refb, ints, fl):
    """One control update (:func:`desired` then :func:`plan`) for step ``i``, the motor
    torques written into ``ctrl (nu,)``, the planned force per foot into ``planned[i]``
    and the root assist into ``assist (6,)``; one call per step instead of a dozen
    Python-level ones.

    MuJoCo's arrays (views, read in place): full ``(nv, nv)``, h = qfrc_bias, q / v =
    qpos / qvel, xmat_pelvis ``(9,)``, geom_xpos, xpos, cdof, subtree_com; jac
    ``(4, 2, 3, nv)`` the feet's jacp, jacr (made here from ``cdof``), jacp-dot and
    jacr-dot (read: ``mj_jacDot``'s) at their origins.  reft / refb / ints / fl: the
    packed inputs of :func:`pack_control`.
    """
    nv = full.shape[0]
    q0, d0, s0, r0, nh, root = ints[0], ints[1], ints[2], ints[3], ints[4], ints[5]
    ns, fb0, fb1 = ints[6], ints[7], ints[8]
    jacdot, with_assist = ints[9] != 0, ints[10] != 0
    nc0, nc1 = ints[11], ints[12]
    o = 13
    sids = ints[o:o + ns]
    foot_of = ints[o + ns:o + 2 * ns]
    chain0 = ints[o + 2 * ns:o + 2 * ns + nc0]
    chain1 = ints[o + 2 * ns + nc0:o + 2 * ns + nc0 + nc1]
    kpj, kdj = fl[0:nh], fl[nh:2 * nh]
    o = 2 * nh
    wt = fl[o:o + nv]
    radius = fl[o + nv:o + nv + ns]
    o += nv + ns
    rootg, asg = fl[o:o + 4], fl[o + 4:o + 8]
    floor, margin = fl[o + 8], fl[o + 9]
    prm = fl[o + 10:o + 19]
    row = reft[i]
    qacc = row[0:nv]
    qj, vj = row[nv:nv + nh], row[nv + nh:nv + 2 * nh]
    o = nv + 2 * nh
    rp, rv = row[o:o + 3], row[o + 3:o + 6]
    rrot = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            rrot[a, b] = row[o + 6 + 3 * a + b]
    rw = row[o + 15:o + 18]
    ref_f = np.empty((2, 3))
    for f in range(2):
        for a in range(3):
            ref_f[f, a] = row[o + 18 + 3 * f + a]
    standing, unloading = refb[i, 0:2], refb[i, 2:4]
    rot = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            rot[a, b] = xmat_pelvis[3 * a + b]
    ev = np.empty(3)
    rotation_error(rrot, rot, ev)
    e = np.empty(nv)
    desired(e, assist, qacc, q, v, q0, d0, qj, vj, kpj, kdj, s0, r0, rp, rv, rootg[0],
            rootg[1], rootg[2], rootg[3], rot, rw, ev, asg, with_assist)
    pts = np.empty((ns, 3))
    touching = np.empty(ns, np.bool_)
    for g in range(ns):
        for a in range(3):
            pts[g, a] = geom_xpos[sids[g], a]
        pts[g, 2] -= radius[g]
        touching[g] = pts[g, 2] - floor < margin
    origin = np.empty((2, 3))
    for a in range(3):
        origin[0, a] = xpos[fb0, a]
        origin[1, a] = xpos[fb1, a]
    point_jacobian(cdof, subtree_com, origin[0], root, chain0, jac[0, 0], jac[1, 0])
    point_jacobian(cdof, subtree_com, origin[1], root, chain1, jac[0, 1], jac[1, 1])
    gen, force, _ = plan(full, h, v, pts, touching, foot_of, jac[0], jac[1], jac[2],
                         jac[3], origin, jacdot, standing, unloading, wt, e, ref_f, assist,
                         prm)
    for j in range(nh):
        ctrl[j] = gen[d0 + j]
    for f in range(2):
        for a in range(3):
            planned[i, f, a] = force[f, a]
