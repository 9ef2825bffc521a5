"""Compiled rigid fits of marker clusters (:mod:`gaitlab.model.joint_centres`).

Components first (``(3, markers, frames)``, see :mod:`gaitlab.model._soa`): every
cluster and frame of a block in one compiled loop (numba, cached on disk; a fresh
install compiles them once, ``benchmarks/bench_joint_angles.py`` prints how long).
numpy took a few hundred calls on small arrays for the same (~1 ms for four clusters of
73 frames).  The formulas are those of the numpy version this replaced, term by term
(without ``fastmath`` numba neither reorders floating-point sums nor fuses
multiply-adds).  A module of its own so that edits to the centre definitions do not
invalidate the compiled cache.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["rigid_fit_block", "carry"]

# error_model="numpy": a division by zero gives inf / NaN as in numpy (unseen markers,
# undefined frames) instead of raising.
_jit = njit(cache=True, error_model="numpy")

# Index of the 2 x 2 minor of columns (c0, c1), c0 < c1, among the six of a row pair.
_PAIR = np.full((4, 4), -1, dtype=np.int64)
for _k, (_c0, _c1) in enumerate(((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))):
    _PAIR[_c0, _c1] = _k


@_jit
def _minors2(a, r0, r1, out):
    """The six 2 x 2 minors of rows ``r0``, ``r1`` of the 4 x 4 ``a``, into ``out``."""
    k = 0
    for c0 in range(4):
        for c1 in range(c0 + 1, 4):
            out[k] = a[r0, c0] * a[r1, c1] - a[r0, c1] * a[r1, c0]
            k += 1


@_jit
def _horn_matrix(m, k, kk):
    """Horn's symmetric 4 x 4 matrix of ``M = m[:, :, k]`` ``(3, 3)``, into ``kk``."""
    m0, m1, m2 = m[0, 0, k], m[0, 1, k], m[0, 2, k]
    m3, m4, m5 = m[1, 0, k], m[1, 1, k], m[1, 2, k]
    m6, m7, m8 = m[2, 0, k], m[2, 1, k], m[2, 2, k]
    kk[0, 0] = m0 + m4 + m8
    kk[0, 1] = kk[1, 0] = m5 - m7
    kk[0, 2] = kk[2, 0] = m6 - m2
    kk[0, 3] = kk[3, 0] = m1 - m3
    kk[1, 1] = m0 - m4 - m8
    kk[1, 2] = kk[2, 1] = m1 + m3
    kk[1, 3] = kk[3, 1] = m6 + m2
    kk[2, 2] = -m0 + m4 - m8
    kk[2, 3] = kk[3, 2] = m5 + m7
    kk[3, 3] = -m0 - m4 + m8


@_jit
def _horn(m, upper, use, r):
    """Rotations ``r[:, :, k]`` maximising ``trace(R^T M)`` for ``M = m[:, :, k]``
    ``(3, 3, n)``, ``M = sum a b^T`` over a cluster's markers (a -> b), in the frames
    ``use`` (indices).

    Horn's (1987) quaternion solution with the largest eigenvalue of his 4 x 4 matrix K
    found by Newton's method on its characteristic polynomial (Theobald 2005, "QCP"),
    started from above at QCP's bound ``upper`` ``(n,)`` (``(|a|^2 + |b|^2) / 2``), where
    it converges monotonically in a handful of steps (every frame takes the same steps,
    until all have converged); the quaternion is the null vector of ``K - lambda I``, the
    largest row of its cofactor matrix.  Exact for rank-2 M (three markers) as well.
    """
    nu = use.shape[0]
    kk = np.empty((4, 4))
    c0 = np.empty(nu)
    c1 = np.empty(nu)
    c2 = np.empty(nu)
    lam = np.empty(nu)
    s = np.empty(6)
    t = np.empty(6)
    for u in range(nu):
        k = use[u]
        _horn_matrix(m, k, kk)
        # characteristic polynomial l^4 + c2 l^2 + c1 l + c0 (trace(K) = 0)
        ss = 0.0
        for i in range(3):
            for j in range(3):
                ss += m[i, j, k] * m[i, j, k]
        c2[u] = -2.0 * ss
        c1[u] = -8.0 * (m[0, 0, k] * (m[1, 1, k] * m[2, 2, k] - m[1, 2, k] * m[2, 1, k])
                        - m[0, 1, k] * (m[1, 0, k] * m[2, 2, k] - m[1, 2, k] * m[2, 0, k])
                        + m[0, 2, k] * (m[1, 0, k] * m[2, 1, k] - m[1, 1, k] * m[2, 0, k]))
        _minors2(kk, 0, 1, s)
        _minors2(kk, 2, 3, t)
        # Laplace expansion along rows 0 and 1
        c0[u] = (s[0] * t[5] - s[1] * t[4] + s[2] * t[3] + s[3] * t[2] - s[4] * t[1]
                 + s[5] * t[0])
        # start above the largest root: lambda_max = s1 + s2 +- s3 <= sqrt(3) |M|_F
        lam[u] = min(math.sqrt(max(-c2[u] / 2.0, 0.0)) * math.sqrt(3.0) + 1e-30,
                     upper[k] + 1e-30)
    for it in range(60):
        done = True
        for u in range(nu):
            la = lam[u]
            lam2 = la * la
            f = ((lam2 + c2[u]) * la + c1[u]) * la + c0[u]
            df = (4.0 * lam2 + 2.0 * c2[u]) * la + c1[u]
            step = f / df if df != 0.0 else 0.0
            lam[u] = la - step
            if not abs(step) <= 1e-11 * max(abs(lam[u]), 1e-30):
                done = False
        if it >= 1 and done:
            break
    ms = np.empty(6)
    mt = np.empty(6)
    cof = np.empty((4, 4))
    for u in range(nu):
        k = use[u]
        _horn_matrix(m, k, kk)
        for i in range(4):
            kk[i, i] -= lam[u]
        _minors2(kk, 0, 1, ms)
        _minors2(kk, 2, 3, mt)
        # cofactors C[i, j]: each 3 x 3 minor expanded along its one row outside the row
        # pair whose 2 x 2 minors are shared
        best, best_norm = 0, -1.0
        for i in range(4):
            row = i ^ 1  # the row outside the pair: 1, 0, 3, 2
            mm = mt if i < 2 else ms
            norm = 0.0
            for j in range(4):
                a0 = 0 if j > 0 else 1
                a1 = a0 + 1 if a0 + 1 != j else a0 + 2
                a2 = a1 + 1 if a1 + 1 != j else a1 + 2
                det = (kk[row, a0] * mm[_PAIR[a1, a2]] - kk[row, a1] * mm[_PAIR[a0, a2]]
                       + kk[row, a2] * mm[_PAIR[a0, a1]])
                cof[i, j] = det if (i + j) % 2 == 0 else -det
                norm += cof[i, j] * cof[i, j]
            if norm > best_norm:
                best, best_norm = i, norm
        w, x, y, z = cof[best, 0], cof[best, 1], cof[best, 2], cof[best, 3]
        size = math.sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = w / size, x / size, y / size, z / size
        r[0, 0, k] = w * w + x * x - y * y - z * z
        r[0, 1, k] = 2.0 * (x * y) - 2.0 * (w * z)
        r[0, 2, k] = 2.0 * (x * z) + 2.0 * (w * y)
        r[1, 0, k] = 2.0 * (x * y) + 2.0 * (w * z)
        r[1, 1, k] = w * w - x * x + y * y - z * z
        r[1, 2, k] = 2.0 * (y * z) - 2.0 * (w * x)
        r[2, 0, k] = 2.0 * (x * z) - 2.0 * (w * y)
        r[2, 1, k] = 2.0 * (y * z) + 2.0 * (w * x)
        r[2, 2, k] = w * w - x * x - y * y + z * z




@_jit
def rigid_fit_block(local, observed, start, stop, r, t) -> None:
    """Frames ``start:stop`` of ``local``, ``observed`` ``(3, m, N)`` into ``r (3, 3, N)``,
    ``t (3, N)`` (``observed ~ r @ local + t``; see ``joint_centres.rigid_fit``): the centroids
    of the markers seen (weight 1, unseen 0), ``M = sum w a b^T`` about them, and
    :func:`_horn`; NaN in frames with fewer than three markers seen or (nearly)
    collinear ones."""
    nm = observed.shape[1]
    n = stop - start
    h = np.empty((3, 3, n))
    upper = np.empty(n)
    c_obs = np.empty((3, n))
    c_loc = np.empty((3, n))
    ok = np.zeros(n, dtype=np.bool_)
    w = np.empty(nm)
    lo = np.empty((3, nm))
    ob = np.empty((3, nm))
    for f in range(n):
        k = start + f
        cnt = 0.0
        for j in range(nm):
            seen = (math.isfinite(observed[0, j, k]) and math.isfinite(observed[1, j, k])
                    and math.isfinite(observed[2, j, k]))
            w[j] = 1.0 if seen else 0.0
            cnt += w[j]
        for i in range(3):
            so = 0.0
            sl = 0.0
            for j in range(nm):
                so += observed[i, j, k] if w[j] > 0 else 0.0
                sl += w[j] * local[i, j, k]
            c_obs[i, f] = so / cnt
            c_loc[i, f] = sl / cnt
        sum_ob2 = 0.0
        for i in range(3):
            for j in range(nm):
                lo[i, j] = local[i, j, k] - c_loc[i, f]
                ob[i, j] = (observed[i, j, k] if w[j] > 0 else 0.0) - c_obs[i, f]
                sum_ob2 += w[j] * ob[i, j] * ob[i, j]
        finite = True
        spread2 = 0.0
        tr = 0.0
        for i in range(3):
            for q in range(3):
                hs = 0.0
                ss = 0.0
                for j in range(nm):
                    hs += w[j] * lo[i, j] * ob[q, j]
                    ss += w[j] * lo[i, j] * lo[q, j]
                h[i, q, f] = hs
                finite = finite and math.isfinite(hs)
                spread2 += ss * ss
                if i == q:
                    tr += ss
        # Collinear markers leave the rotation about their line free: reject them.
        pairs = 0.5 * (tr * tr - spread2)  # ~ l_max * l_mid
        ok[f] = cnt >= 3 and finite and pairs > 1e-6 * tr * tr
        # sum of w (|a|^2 + |b|^2) / 2 bounds the largest eigenvalue from above
        upper[f] = 0.5 * (tr + sum_ob2)
    use = np.empty(n, dtype=np.int64)  # the frames to solve
    nu = 0
    for f in range(n):
        if ok[f]:
            use[nu] = f
            nu += 1
    rb = np.empty((3, 3, n))
    for i in range(3):
        for q in range(3):
            for f in range(n):
                rb[i, q, f] = np.nan
    _horn(h, upper, use[:nu], rb)
    for f in range(n):
        k = start + f
        for i in range(3):
            for q in range(3):
                r[i, q, k] = rb[i, q, f]
            if ok[f]:
                t[i, k] = c_obs[i, f] - (rb[i, 0, f] * c_loc[0, f] + rb[i, 1, f] * c_loc[1, f]
                                         + rb[i, 2, f] * c_loc[2, f])
            else:
                t[i, k] = np.nan


@_jit
def carry(r, t, start, n, pts):
    """``t + R p`` for frames ``start:start + n`` of ``r (3, 3, N)``, ``t (3, N)`` and
    points ``pts (w, 3)``: ``(w, n, 3)``."""
    out = np.empty((pts.shape[0], n, 3))
    for c in range(pts.shape[0]):
        p0, p1, p2 = pts[c, 0], pts[c, 1], pts[c, 2]
        for f in range(n):
            k = start + f
            for i in range(3):
                out[c, f, i] = t[i, k] + (r[i, 0, k] * p0 + r[i, 1, k] * p1 + r[i, 2, k] * p2)
    return out
