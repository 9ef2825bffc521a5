"""Compiled Levenberg-Marquardt of the OpenSim model's inverse kinematics
(:func:`gaitlab.model.opensim_ik.pose_model`), one frame after another.

In numpy every iteration is a few hundred array operations over the frames of a block
(each chain joint's transform, the Jacobian's columns, ``J^T J``, the damped solve): at
~1 ms a frame most of it is call overhead and the temporaries of ``(n, 93, 21)``
Jacobians.  Here one loop over the frames runs each frame's own iterations in small
scratch arrays.  The model is handed over as flat arrays (:func:`encode` in
``opensim_ik``): per chain joint its parent body, offset frames and transform axes,
per axis its function (constant, linear or an OpenSim SimmSpline, times a multiplier's
scale), per marker its body, location and weight, per coordinate task (an OpenSim IK
task set's ``IKCoordinateTask``) its parameter, column, weight and target.

The operations are those of the numpy solver it replaced (gaitlab.model.opensim_ik
before this kernel: the chain's transform as
:func:`gaitlab.model.opensim_joints.child_pose` / ``locate_joint``, the same analytic
Jacobian, damping and acceptance rule, the same stopping step); sums are written out in
a fixed order, so the coordinates agree with it to the solver's tolerance (1e-7 rad or
m per step; at most 7e-8 apart on subject01_walk1, warm start included), not to
the last bit.

Compiled by numba on first use and cached on disk (``cache=True``); ``solve_frames.
py_func`` is the same code uncompiled (tests/test_opensim_ik.py runs it).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["solve_frames"]

_ROUNDOFF = 2e-13  # gaitlab.model.opensim_model's (OpenSim's EQUAL_WITHIN_ERROR)


@njit(cache=True, error_model="numpy")
def _function(a, v, fkind, fscale, fslope, fint, fspl, sx, sy, sb, sc, sd):
    """Value and derivative of axis ``a``'s function at ``v`` (SimmSpline's rules of
    :class:`gaitlab.model.opensim_model.SimmSpline`)."""
    kind = fkind[a]
    if kind == 0:
        return fscale[a] * fint[a], 0.0
    if kind == 1:
        return fscale[a] * (fslope[a] * v + fint[a]), fscale[a] * fslope[a]
    s0 = fspl[a, 0]
    n = fspl[a, 1]
    k = 0
    if n >= 3:
        if v <= sx[s0] or abs(v - sx[s0]) <= _ROUNDOFF:
            k = 0
        elif v >= sx[s0 + n - 1] or abs(v - sx[s0 + n - 1]) <= _ROUNDOFF:
            k = n - 1
        else:
            # searchsorted(x, v, side="left") - 1, clipped to [0, n - 2]
            k = 0
            while k + 1 < n and sx[s0 + k + 1] < v:
                k += 1
            if k > n - 2:
                k = n - 2
    i = s0 + k
    dx = v - sx[i]
    value = sy[i] + dx * (sb[i] + dx * (sc[i] + dx * sd[i]))
    slope = sb[i] + dx * (2.0 * sc[i] + 3.0 * dx * sd[i])
    return fscale[a] * value, fscale[a] * slope


@njit(cache=True, error_model="numpy")
def _turn(r, x, y, z, angle, m, out):
    """``out = r @ axis_rotation((x, y, z), angle)`` (Rodrigues, as ``axis_rotations``;
    ``m`` scratch ``(3, 3)``)."""
    c = math.cos(angle)
    s = math.sin(angle)
    m[0, 0] = c + (1.0 - c) * x * x
    m[0, 1] = -s * z + (1.0 - c) * x * y
    m[0, 2] = s * y + (1.0 - c) * x * z
    m[1, 0] = s * z + (1.0 - c) * y * x
    m[1, 1] = c + (1.0 - c) * y * y
    m[1, 2] = -s * x + (1.0 - c) * y * z
    m[2, 0] = -s * y + (1.0 - c) * z * x
    m[2, 1] = s * x + (1.0 - c) * z * y
    m[2, 2] = c + (1.0 - c) * z * z
    for i in range(3):
        for j in range(3):
            out[i, j] = r[i, 0] * m[0, j] + r[i, 1] * m[1, j] + r[i, 2] * m[2, j]


@njit(cache=True, error_model="numpy")
def _evaluate(rot, org, q, meas, seen, jparent, pr, pt, cr, ct, afirst, akind, avec,
              acoord, aconst, fkind, fscale, fslope, fint, fspl, sx, sy, sb, sc, sd,
              pcol, qjoint, mbody, mloc, sw, nzcols, nzcount, tparam, tcol, tsw, ttarget,
              want, body_r, body_o, jpoint, angular, linear, dp, work, resid, jac):
    """The weighted residual ``resid (3 m + T,)`` at the pose ``rot``, ``org``, ``q`` of
    one frame (the markers', then the coordinate tasks': ``tsw (q[tcol] - ttarget)``),
    and its cost; with ``want``, the Jacobian's non-zero columns too: ``jac (m,
    3, K)``, marker ``k``'s rows in the columns ``nzcols[k, :nzcount[k]]`` (the root's
    six, then the coordinates of the joints above its body).  ``work (6, 3, 3)``:
    scratch."""
    nj = jparent.shape[0]
    for i in range(3):
        for j in range(3):
            body_r[0, i, j] = rot[i, j]
        body_o[0, i] = org[i]
    rf = work[0]
    turned = work[1]
    tmp = work[2]
    scratch = work[3]
    p = work[4, 0]
    for jn in range(nj):
        b = jparent[jn]
        for i in range(3):
            for j in range(3):
                rf[i, j] = (body_r[b, i, 0] * pr[jn, 0, j] + body_r[b, i, 1] * pr[jn, 1, j]
                            + body_r[b, i, 2] * pr[jn, 2, j])
                turned[i, j] = rf[i, j]
            p[i] = 0.0
        if want:
            for a in range(afirst[jn], afirst[jn + 1]):
                c = acoord[a]
                if c >= 0:
                    for i in range(3):
                        angular[c, i] = 0.0
                        dp[c, i] = 0.0
        for a in range(afirst[jn], afirst[jn + 1]):
            c = acoord[a]
            if c >= 0 and fkind[a] == 1:  # (a line, most axes: written out, not called)
                v = fscale[a] * (fslope[a] * q[c] + fint[a])
                dv = fscale[a] * fslope[a]
            elif c >= 0:
                v, dv = _function(a, q[c], fkind, fscale, fslope, fint, fspl, sx, sy, sb,
                                  sc, sd)
            else:
                v, dv = aconst[a], 0.0
            if akind[a] == 0:  # rotation (body-fixed: about the axis turned so far)
                if want and c >= 0:
                    for i in range(3):
                        angular[c, i] += dv * (turned[i, 0] * avec[a, 0]
                                               + turned[i, 1] * avec[a, 1]
                                               + turned[i, 2] * avec[a, 2])
                if c >= 0 or v != 0.0:
                    _turn(turned, avec[a, 0], avec[a, 1], avec[a, 2], v, scratch, tmp)
                    for i in range(3):
                        for j in range(3):
                            turned[i, j] = tmp[i, j]
            else:  # translation, along an axis of the parent frame
                if c >= 0 or v != 0.0:
                    for i in range(3):
                        p[i] += v * avec[a, i]
                if want and c >= 0:
                    for i in range(3):
                        dp[c, i] += dv * avec[a, i]
        child = jn + 1
        for i in range(3):
            jpoint[jn, i] = (body_r[b, i, 0] * pt[jn, 0] + body_r[b, i, 1] * pt[jn, 1]
                             + body_r[b, i, 2] * pt[jn, 2] + body_o[b, i]
                             + rf[i, 0] * p[0] + rf[i, 1] * p[1] + rf[i, 2] * p[2])
            for j in range(3):
                body_r[child, i, j] = (turned[i, 0] * cr[jn, j, 0] + turned[i, 1] * cr[jn, j, 1]
                                       + turned[i, 2] * cr[jn, j, 2])
        for i in range(3):
            body_o[child, i] = jpoint[jn, i] - (body_r[child, i, 0] * ct[jn, 0]
                                                + body_r[child, i, 1] * ct[jn, 1]
                                                + body_r[child, i, 2] * ct[jn, 2])
        if want:
            for a in range(afirst[jn], afirst[jn + 1]):
                c = acoord[a]
                if c >= 0:
                    for i in range(3):
                        linear[c, i] = (rf[i, 0] * dp[c, 0] + rf[i, 1] * dp[c, 1]
                                        + rf[i, 2] * dp[c, 2])
    cost = 0.0
    x = work[5, 0]
    arm = work[5, 1]
    for k in range(mbody.shape[0]):
        b = mbody[k]
        for i in range(3):
            x[i] = (body_r[b, i, 0] * mloc[k, 0] + body_r[b, i, 1] * mloc[k, 1]
                    + body_r[b, i, 2] * mloc[k, 2] + body_o[b, i])
        w = sw[k] if seen[k] else 0.0
        for i in range(3):
            r = (x[i] - meas[k, i]) * w
            resid[3 * k + i] = r
            cost += r * r
        if not want:
            continue
        for i in range(3):
            arm[i] = x[i] - org[i]
        for col in range(3):  # (R e_col) x arm, then the shift e_col
            ex, ey, ez = rot[0, col], rot[1, col], rot[2, col]
            jac[k, 0, col] = (ey * arm[2] - ez * arm[1]) * w
            jac[k, 1, col] = (ez * arm[0] - ex * arm[2]) * w
            jac[k, 2, col] = (ex * arm[1] - ey * arm[0]) * w
            for i in range(3):
                jac[k, i, 3 + col] = w if i == col else 0.0
        for e in range(6, nzcount[k]):  # w_q x (x - p) + v_q
            c = pcol[nzcols[k, e]]
            jn = qjoint[c]
            for i in range(3):
                arm[i] = x[i] - jpoint[jn, i]
            wx, wy, wz = angular[c, 0], angular[c, 1], angular[c, 2]
            jac[k, 0, e] = (wy * arm[2] - wz * arm[1] + linear[c, 0]) * w
            jac[k, 1, e] = (wz * arm[0] - wx * arm[2] + linear[c, 1]) * w
            jac[k, 2, e] = (wx * arm[1] - wy * arm[0] + linear[c, 2]) * w
    first = 3 * mbody.shape[0]
    for t in range(tcol.shape[0]):  # (their Jacobian: tsw in column tparam, constant)
        r = (q[tcol[t]] - ttarget[t]) * tsw[t]
        resid[first + t] = r
        cost += r * r
    return cost


@njit(cache=True, error_model="numpy")
def _normal_equations(jac, resid, nzcols, nzcount, tparam, tsw, damping, a, g):
    """``a = J^T J + damping diag(J^T J + 1e-12)`` and ``g = J^T r`` from the non-zero
    columns and the coordinate tasks (see :func:`_evaluate`)."""
    npar = g.shape[0]
    for i in range(npar):
        g[i] = 0.0
        for j in range(npar):
            a[i, j] = 0.0
    for k in range(nzcols.shape[0]):
        cnt = nzcount[k]
        r0, r1, r2 = resid[3 * k], resid[3 * k + 1], resid[3 * k + 2]
        for e in range(cnt):
            ce = nzcols[k, e]
            u0, u1, u2 = jac[k, 0, e], jac[k, 1, e], jac[k, 2, e]
            g[ce] += u0 * r0 + u1 * r1 + u2 * r2
            for f in range(e, cnt):  # (the columns ascend: the upper triangle)
                a[ce, nzcols[k, f]] += u0 * jac[k, 0, f] + u1 * jac[k, 1, f] + u2 * jac[k, 2, f]
    first = 3 * nzcols.shape[0]
    for t in range(tparam.shape[0]):
        p = tparam[t]
        g[p] += tsw[t] * resid[first + t]
        a[p, p] += tsw[t] * tsw[t]
    for i in range(npar):
        for j in range(i):
            a[i, j] = a[j, i]
    for i in range(npar):
        a[i, i] += damping * (a[i, i] + 1e-12)


@njit(cache=True, error_model="numpy")
def _solve_spd(a, g, x):
    """``x = -a^-1 g`` by Cholesky (``a`` overwritten); False when ``a`` is not
    positive definite to working precision."""
    n = g.shape[0]
    for j in range(n):
        d = a[j, j]
        for k in range(j):
            d -= a[j, k] * a[j, k]
        if not d > 0.0:
            return False
        d = math.sqrt(d)
        a[j, j] = d
        for i in range(j + 1, n):
            v = a[i, j]
            for k in range(j):
                v -= a[i, k] * a[j, k]
            a[i, j] = v / d
    for i in range(n):  # L y = -g
        v = -g[i]
        for k in range(i):
            v -= a[i, k] * x[k]
        x[i] = v / a[i, i]
    for i in range(n - 1, -1, -1):  # L^T x = y
        v = x[i]
        for k in range(i + 1, n):
            v -= a[k, i] * x[k]
        x[i] = v / a[i, i]
    return True


@njit(cache=True, error_model="numpy", inline="always")
def _try_pose(rot2, org2, q2, f, rot, org, q, meas, seen, chain, scratch, cost, resids,
              jacs, cur):
    """Frame ``f`` at the candidate pose ``rot2``, ``org2``, ``q2``: its residual and
    Jacobian into the scratch slot ``1 - cur`` of ``resids (2, 3 m)``, ``jacs (2, m, 3,
    K)`` (slot ``cur``: the frame's current ones), taken when it costs less than
    ``cost`` -- the frame's pose becomes the candidate and the scratch slot the
    current one.  Returns ``(cost, cur)`` after the try: the warm start and every
    Levenberg-Marquardt step try their candidate alike.  ``chain``: the model's arrays
    of :func:`_evaluate` (``jparent`` to ``ttarget``), ``scratch`` its work arrays
    (``body_r`` to ``work``), as tuples: a call of more than 30 arguments is a call
    with ``*args`` to Python, which numba cannot inline; inlined, the helper costs
    nothing (called, ~5% of the solve)."""
    other = 1 - cur
    cost2 = _evaluate(rot2, org2, q2, meas[f], seen[f], *chain, True, *scratch,
                      resids[other], jacs[other])
    if cost2 < cost:
        rot[f] = rot2
        org[f] = org2
        q[f] = q2
        return cost2, other
    return cost, cur


@njit(cache=True, error_model="numpy")
def solve_frames(rot, org, q, meas, seen, jparent, pr, pt, cr, ct, afirst, akind, avec,
                 acoord, aconst, fkind, fscale, fslope, fint, fspl, sx, sy, sb, sc, sd,
                 qparam, pcol, qjoint, mbody, mloc, sw, nzcols, nzcount, tparam, tcol, tsw,
                 ttarget, iterations, tolerance, warm, prev_rot, prev_org, prev_q, resid_out,
                 iters_out):
    """Solve every frame in place: ``rot (n, 3, 3)``, ``org (n, 3)`` the root's pose and
    ``q (n, C)`` the chain's coordinates (the solved ones, ``qparam >= 0``, updated),
    from their start values; writes the weighted residual ``resid_out (n, 3 m + T)`` and
    the iterations taken ``iters_out (n,)``.

    Warm start: a frame starts from the previous frame's solution (its root pose and
    solved coordinates) when its cost there is lower than at its own start values; the
    first frame from ``prev_rot``, ``prev_org``, ``prev_q`` when ``warm`` (the frame
    before the block), so that blocks change nothing.

    Per frame, Levenberg-Marquardt on the parameters ``[root turn (3), root shift (3),
    solved coordinates]`` (``pcol``: each one's column of ``q``, -1 for the root's; per
    marker ``nzcols``, ``nzcount``: the parameters that move it, ascending; per
    coordinate task ``tparam`` its parameter, ``tcol`` its column of ``q``, ``tsw`` the
    square root of its weight, ``ttarget`` its target, rad or m: one more residual,
    ``tsw (q - ttarget)``):
    ``(J^T J + d diag(J^T J + 1e-12)) x = -J^T r`` (Cholesky), a step
    accepted when it lowers the cost (``d`` / 3, floored at 1e-9) else refused
    (``d`` * 4); done when the step's largest component is below ``tolerance``, or
    after ``iterations``.
    """
    n = rot.shape[0]
    nj = jparent.shape[0]
    m = mbody.shape[0]
    nq = q.shape[1]
    kmax = nzcols.shape[1]
    npar = pcol.shape[0]
    body_r = np.empty((nj + 1, 3, 3))
    body_o = np.empty((nj + 1, 3))
    jpoint = np.empty((nj, 3))
    angular = np.zeros((nq, 3))
    linear = np.zeros((nq, 3))
    dp = np.zeros((nq, 3))
    work = np.empty((6, 3, 3))
    jacs = np.zeros((2, m, 3, kmax))  # the current and the candidate's (see _try_pose)
    resids = np.empty((2, 3 * m + tcol.shape[0]))
    a = np.empty((npar, npar))
    g = np.empty(npar)
    x = np.empty(npar)
    rot2 = np.empty((3, 3))
    org2 = np.empty(3)
    q2 = np.empty(nq)
    chain = (jparent, pr, pt, cr, ct, afirst, akind, avec, acoord, aconst, fkind, fscale,
             fslope, fint, fspl, sx, sy, sb, sc, sd, pcol, qjoint, mbody, mloc, sw, nzcols,
             nzcount, tparam, tcol, tsw, ttarget)
    scratch = (body_r, body_o, jpoint, angular, linear, dp, work)
    for f in range(n):
        cur = 0
        cost = _evaluate(rot[f], org[f], q[f], meas[f], seen[f], jparent, pr, pt, cr, ct,
                         afirst, akind, avec, acoord, aconst, fkind, fscale, fslope, fint,
                         fspl, sx, sy, sb, sc, sd, pcol, qjoint, mbody, mloc, sw, nzcols,
                         nzcount, tparam, tcol, tsw, ttarget, True, body_r, body_o, jpoint,
                         angular, linear, dp, work, resids[0], jacs[0])
        if f > 0 or warm:
            for i in range(3):
                for j in range(3):
                    rot2[i, j] = rot[f - 1, i, j] if f > 0 else prev_rot[i, j]
                org2[i] = org[f - 1, i] if f > 0 else prev_org[i]
            for c in range(nq):
                if qparam[c] < 0:
                    q2[c] = q[f, c]
                else:
                    q2[c] = q[f - 1, c] if f > 0 else prev_q[c]
            cost, cur = _try_pose(rot2, org2, q2, f, rot, org, q, meas, seen, chain,
                                  scratch, cost, resids, jacs, cur)
        damping = 1e-3
        done = 0
        for it in range(iterations):
            done = it + 1
            _normal_equations(jacs[cur], resids[cur], nzcols, nzcount, tparam, tsw, damping,
                              a, g)
            if not _solve_spd(a, g, x):
                _normal_equations(jacs[cur], resids[cur], nzcols, nzcount, tparam, tsw, damping,
                              a, g)
                x[:] = -np.linalg.solve(a, g)
            # the stepped pose: the root turned by the rotation vector x[:3], shifted
            angle = math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
            if angle > 0.0:
                _turn(rot[f], x[0] / angle, x[1] / angle, x[2] / angle, angle, work[0],
                      rot2)
            else:
                rot2[:, :] = rot[f]
            for i in range(3):
                org2[i] = org[f, i] + x[3 + i]
            for c in range(nq):
                q2[c] = q[f, c] + x[qparam[c]] if qparam[c] >= 0 else q[f, c]
            was = cur
            cost, cur = _try_pose(rot2, org2, q2, f, rot, org, q, meas, seen, chain,
                                  scratch, cost, resids, jacs, cur)
            if cur != was:
                damping = max(damping / 3.0, 1e-9)
            else:
                damping = damping * 4.0
            largest = 0.0
            for i in range(npar):
                largest = max(largest, abs(x[i]))
            if largest < tolerance:
                break
        resid_out[f] = resids[cur]
        iters_out[f] = done
