"""The momentum plan's least squares, built compiled (:mod:`.momentum_mpc`).

One call per plan does what :meth:`MomentumPlanner._build` does in numpy (the contact
schedule, each knot's edge forces and moments, the centre of mass' and the angular
momentum's rows, the ridge; some hundred numpy calls on small arrays, ~10 ms): the same
matrix and right-hand side, entry for entry; where numpy sums (``tensordot``, the
knots' sums) the order differs, so they agree to 1e-12, not to the last bit.  Compiled
by numba on first use and cached on disk.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["build_plan"]


@njit(cache=True, error_model="numpy")
def build_plan(i, com, vcom, am, dam, pts, touching, steps, ref_pts, standing, foot_of,
               floor, contact_m, ref_com, ref_vcom, ref_am, ref_f, gen, ridge, dt, mass, g,
               wp, wv, wl):
    """The plan's NNLS ``amat (rows, nvar)``, ``bvec (rows,)`` (rows: per knot 1..nk the
    centre of mass' position, velocity and the angular momentum, 3 each, then per knot
    and available sphere its 3 ridge rows; columns: per knot and available sphere its
    four edges), the first knot's spheres ``(k0,)`` and its edges' total force and
    moment about the centre of mass ``(6, nvar)``.

    i: the step; com / vcom / am ``(3,)``: the simulated centre of mass (m), its velocity
    (m/s), the angular momentum (kg m²/s); dam ``(3,)``: added to the reference's; pts
    ``(s, 3)`` / touching ``(s,)``: the sphere bottoms now; steps ``(nk + 1,)``: the
    knots' steps; ref_pts ``(n, s, 3)``, standing ``(n, 2)``, ref_com / ref_vcom / ref_am
    ``(n, 3)``, ref_f ``(n, 2, 3)``: the reference; gen ``(3, 4)``: the pyramid's edges;
    g ``(3,)``: gravity; wp / wv / wl: the rows' weights.
    """
    nk = steps.shape[0] - 1
    ns = pts.shape[0]
    err = np.empty(3)
    for a in range(3):
        err[a] = com[a] - ref_com[i, a]
    on = np.zeros((nk, ns), np.bool_)
    where = np.empty((nk, ns, 3))
    cnt = np.zeros(nk, np.int64)
    for k in range(nk):
        j = steps[k]
        for s in range(ns):
            if k == 0:
                o = touching[s]
                for a in range(3):
                    where[k, s, a] = pts[s, a]
            else:
                o = (ref_pts[j, s, 2] - floor < contact_m) and standing[j, foot_of[s]]
                if touching[s] and o:  # a foot that stands now keeps its places
                    for a in range(3):
                        where[k, s, a] = pts[s, a]
                else:
                    where[k, s, 0] = ref_pts[j, s, 0] + err[0]
                    where[k, s, 1] = ref_pts[j, s, 1] + err[1]
                    where[k, s, 2] = ref_pts[j, s, 2] + 0.0
            on[k, s] = o
            if o:
                cnt[k] += 1
    nsph = 0
    for k in range(nk):
        nsph += cnt[k]
    nvar = 4 * nsph
    nrow = 9 * nk + 3 * nsph
    amat = np.zeros((nrow, nvar))
    bvec = np.zeros(nrow)
    fm0 = np.zeros((6, nvar))
    avail0 = np.zeros(cnt[0], np.int64)
    ginv = np.empty((3, 4))  # each edge's acceleration per unit of its force
    for a in range(3):
        for e in range(4):
            ginv[a, e] = gen[a, e] / mass
    col = 0
    row = 9 * nk
    for k in range(nk):
        j = steps[k]
        cb0 = ref_com[j, 0] + err[0]
        cb1 = ref_com[j, 1] + err[1]
        cb2 = ref_com[j, 2] + err[2]
        ncount = np.zeros(2, np.int64)
        for s in range(ns):
            if on[k, s]:
                ncount[foot_of[s]] += 1
        q = 0
        for s in range(ns):
            if not on[k, s]:
                continue
            if k == 0:
                avail0[q] = s
            q += 1
            f = foot_of[s]
            fx = fy = fz = 0.0
            if ncount[f] > 0 and standing[j, f]:
                fzr = ref_f[j, f, 2]
                fz = (fzr if fzr > 0.0 else 0.0) / ncount[f]
                fx = ref_f[j, f, 0] / ncount[f]
                fy = ref_f[j, f, 1] / ncount[f]
            r0 = where[k, s, 0] - cb0
            r1 = where[k, s, 1] - cb1
            r2 = where[k, s, 2] - cb2
            for e in range(4):
                c = col + e
                g0, g1, g2 = gen[0, e], gen[1, e], gen[2, e]
                m0 = r1 * g2 - r2 * g1
                m1 = r2 * g0 - r0 * g2
                m2 = r0 * g1 - r1 * g0
                if k == 0:
                    fm0[0, c], fm0[1, c], fm0[2, c] = g0, g1, g2
                    fm0[3, c], fm0[4, c], fm0[5, c] = m0, m1, m2
                # the rows of the knots after this one
                for kk in range(k + 1, nk + 1):
                    rb = 9 * (kk - 1)
                    cf = (kk - k - 0.5) * dt * dt
                    for a in range(3):
                        amat[rb + a, c] = wp * (cf * ginv[a, e])
                        amat[rb + 3 + a, c] = wv * (dt * ginv[a, e])
                    amat[rb + 6, c] = wl * (dt * m0)
                    amat[rb + 7, c] = wl * (dt * m1)
                    amat[rb + 8, c] = wl * (dt * m2)
                for a in range(3):
                    amat[row + a, c] = ridge * gen[a, e]
            bvec[row] = ridge * fx
            bvec[row + 1] = ridge * fy
            bvec[row + 2] = ridge * fz
            row += 3
            col += 4
    for kk in range(1, nk + 1):
        j = steps[kk]
        rb = 9 * (kk - 1)
        t = kk * dt
        for a in range(3):
            pb = com[a] + t * vcom[a] + 0.5 * t ** 2 * g[a]
            vb = vcom[a] + t * g[a]
            bvec[rb + a] = wp * (ref_com[j, a] - pb)
            bvec[rb + 3 + a] = wv * (ref_vcom[j, a] - vb)
            bvec[rb + 6 + a] = wl * (ref_am[j, a] + dam[a] - am[a])
    return amat, bvec, avail0, fm0
