"""Compiled per-frame steps of the segment-frame solver (:mod:`.joint_angles`).

The solver keeps every segment's axes in one components-first array ``rot (3, 3,
segments, n)`` and every joint's rotation in ``rel (3, 3, joints, n)`` (see
:mod:`gaitlab.model._soa`); each kernel below solves a group of joints of the same rule
(a joint and its left twin) over every frame, reading their parents' axes from ``rot``
and writing their own rotations into ``rel`` and their children's axes into ``rot``.
In numpy each step took a few dozen calls on small arrays (~5 us each whatever the
size); compiled, a group costs about as much as one of those calls.  The formulas are
the numpy versions', term by term and in the same order (without ``fastmath`` numba
neither reorders floating-point sums nor fuses multiply-adds), so results agree to the
last bits.

Arguments shared by the kernels: ``rest (joints, 3, 3)`` rest rotations and
``has_rest (joints,)`` (the parent's rest frame of joint j is ``rot[parent] @ rest[j]``,
or ``rot[parent]`` itself); ``long (3, axes, n)`` long axes of segments (world, unit);
``parents``, ``children``, ``joints``, ``axes`` ``(b,)``: per joint of the group, the
indices of its parent's and child's rows of ``rot``, its row of ``rel`` and of
``rest``, and its child's long axis in ``long``; ``long_y``: the child's long axis is y
(else x).

Compiled by numba on first use and cached on disk (``cache=True``): a fresh install
compiles them once (a few seconds; ``benchmarks/bench_joint_angles.py`` prints it).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["ball_joints", "trunk_joint", "pin_joints", "fixed_joint"]

# error_model="numpy": a division by zero gives inf / NaN as in numpy (undefined frames
# stay NaN) instead of raising.
_jit = njit(cache=True, error_model="numpy")


@_jit
def _rotation_from_axis(v0, v1, v2, c):
    """``I + [v]x + [v]x^2 / (1 + c)`` as ``(1 - h |v|^2) I + h v v^T + [v]x``,
    ``h = 1 / (1 + c)``: the nine entries, row by row."""
    h = 1.0 / (1.0 + c)
    h0, h1, h2 = h * v0, h * v1, h * v2
    diag = 1.0 - (h0 * v0 + h1 * v1 + h2 * v2)
    return (h0 * v0 + diag, h0 * v1 - v2, h0 * v2 + v1,
            h1 * v0 + v2, h1 * v1 + diag, h1 * v2 - v0,
            h2 * v0 - v1, h2 * v1 + v0, h2 * v2 + diag)


@_jit
def _parent_frame(rot, rest, has_rest, parent, joint, p):
    """The joint's parent rest frame ``p (3, 3, n)``: ``rot[parent] @ rest[joint]``."""
    n = p.shape[2]
    for k in range(n):
        for i in range(3):
            for j in range(3):
                if has_rest[joint]:
                    p[i, j, k] = (rot[i, 0, parent, k] * rest[joint, 0, j]
                                  + rot[i, 1, parent, k] * rest[joint, 1, j]
                                  + rot[i, 2, parent, k] * rest[joint, 2, j])
                else:
                    p[i, j, k] = rot[i, j, parent, k]


@_jit
def _swing(p, long, axis, long_y, swing, ps, cum, undefined):
    """The swing of a spherical joint, ``p @ swing`` and the twist its child accumulates.

    ``swing (3, 3, n)``: the smallest rotation from the constant long axis onto ``d``,
    the child's long axis ``long[:, axis]`` in the rest frame ``p``; ``ps = p @ swing``;
    ``cum (n,)``: the twist of the minimal rotation between consecutive frames,
    accumulated from 0 (NaN increments hold it); ``undefined (n,)``: ``d`` not finite.
    """
    n = p.shape[2]
    d = np.empty((3, n))
    for k in range(n):
        w0, w1, w2 = long[0, axis, k], long[1, axis, k], long[2, axis, k]
        for j in range(3):
            d[j, k] = p[0, j, k] * w0 + p[1, j, k] * w1 + p[2, j, k] * w2
        d0, d1, d2 = d[0, k], d[1, k], d[2, k]
        undefined[k] = not (math.isfinite(d0) and math.isfinite(d1) and math.isfinite(d2))
        # e x d for e = y or x
        if long_y:
            s = _rotation_from_axis(d2, 0.0, -d0, d1)
        else:
            s = _rotation_from_axis(0.0, -d2, d1, d0)
        for i in range(3):
            for j in range(3):
                swing[i, j, k] = s[3 * i + j]
        for i in range(3):
            for j in range(3):
                ps[i, j, k] = p[i, 0, k] * s[j] + p[i, 1, k] * s[3 + j] + p[i, 2, k] * s[6 + j]
    # twist about the long axis of swing[k+1]^T minrot(d[k], d[k+1]) swing[k]
    col = 2 if long_y else 1
    if n:
        cum[0] = 0.0
    for k in range(n - 1):
        a0, a1, a2 = d[0, k], d[1, k], d[2, k]
        e0, e1, e2 = d[0, k + 1], d[1, k + 1], d[2, k + 1]
        m = _rotation_from_axis(a1 * e2 - a2 * e1, a2 * e0 - a0 * e2, a0 * e1 - a1 * e0,
                                a0 * e0 + a1 * e1 + a2 * e2)
        c0, c1, c2 = swing[0, col, k], swing[1, col, k], swing[2, col, k]
        u0 = m[0] * c0 + m[1] * c1 + m[2] * c2
        u1 = m[3] * c0 + m[4] * c1 + m[5] * c2
        u2 = m[6] * c0 + m[7] * c1 + m[8] * c2
        k1 = k + 1
        dx = swing[0, 0, k1] * u0 + swing[1, 0, k1] * u1 + swing[2, 0, k1] * u2
        dy = swing[0, 1, k1] * u0 + swing[1, 1, k1] * u1 + swing[2, 1, k1] * u2
        dz = swing[0, 2, k1] * u0 + swing[1, 2, k1] * u1 + swing[2, 2, k1] * u2
        delta = math.atan2(dx, dz) if long_y else math.atan2(dz, dy)
        cum[k1] = cum[k] + (delta if math.isfinite(delta) else 0.0)


@_jit
def _z_twist(z0, z1, z2, long_y):
    """Twist angle that brings the local z axis onto ``z`` (swung frame)."""
    return math.atan2(z0, z2) if long_y else math.atan2(-z1, z2)


@_jit
def _pin_plane(long, axis, next_axis, ps, cum, long_y, min_sin, psi):
    """Rule 2: the twist that puts the next pin's axis at right angles to the plane of
    the limb vectors ``long[:, axis]`` and ``long[:, next_axis]``, into ``psi (n,)``, in
    the frames where the sine of their angle exceeds ``min_sin``; elsewhere the nearest
    earlier such frame carried by the minimal rotation (before the first, the first
    carried backwards).  Returns the fraction of such frames (0: ``psi`` untouched)."""
    n = ps.shape[2]
    psi_pin = np.empty(n)
    reliable = np.empty(n, dtype=np.bool_)
    first = -1
    count = 0
    for k in range(n):
        a0, a1, a2 = long[0, axis, k], long[1, axis, k], long[2, axis, k]
        e0, e1, e2 = long[0, next_axis, k], long[1, next_axis, k], long[2, next_axis, k]
        x0, x1, x2 = a1 * e2 - a2 * e1, a2 * e0 - a0 * e2, a0 * e1 - a1 * e0
        sin_a = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        z0, z1, z2 = x0 / sin_a, x1 / sin_a, x2 / sin_a
        # keep the pin axis on the side of the zero-twist z (right), so that a
        # hyperextended limb does not flip the segment
        if z0 * ps[0, 2, k] + z1 * ps[1, 2, k] + z2 * ps[2, 2, k] < 0:
            z0, z1, z2 = -z0, -z1, -z2
        q0 = ps[0, 0, k] * z0 + ps[1, 0, k] * z1 + ps[2, 0, k] * z2
        q1 = ps[0, 1, k] * z0 + ps[1, 1, k] * z1 + ps[2, 1, k] * z2
        q2 = ps[0, 2, k] * z0 + ps[1, 2, k] * z1 + ps[2, 2, k] * z2
        t = _z_twist(q0, q1, q2, long_y)
        psi_pin[k] = t
        reliable[k] = sin_a > min_sin and math.isfinite(t)
        if reliable[k]:
            count += 1
            if first < 0:
                first = k
    if first < 0:
        return 0.0
    last = first
    for k in range(n):
        if reliable[k]:
            psi[k] = psi_pin[k]
            last = k
        else:
            psi[k] = psi_pin[last] + cum[k] - cum[last]
    return count / n


@_jit
def _fitted(right, row, long, axis, ps, cum, long_y):
    """Rule 3's offset fitted to the medio-lateral markers (their right-pointing vectors
    ``right[:, row]``): the circular mean over the frames of their twist less the
    accumulated one.  Returns (offset, 2 every frame used, 1 some, 0 none)."""
    n = ps.shape[2]
    s_sum = 0.0
    c_sum = 0.0
    count = 0
    for k in range(n):
        w0, w1, w2 = long[0, axis, k], long[1, axis, k], long[2, axis, k]
        r0, r1, r2 = right[0, row, k], right[1, row, k], right[2, row, k]
        along = r0 * w0 + r1 * w1 + r2 * w2
        p0, p1, p2 = r0 - along * w0, r1 - along * w1, r2 - along * w2
        norm = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
        u0, u1, u2 = p0 / norm, p1 / norm, p2 / norm
        q0 = ps[0, 0, k] * u0 + ps[1, 0, k] * u1 + ps[2, 0, k] * u2
        q1 = ps[0, 1, k] * u0 + ps[1, 1, k] * u1 + ps[2, 1, k] * u2
        q2 = ps[0, 2, k] * u0 + ps[1, 2, k] * u1 + ps[2, 2, k] * u2
        diff = _z_twist(q0, q1, q2, long_y) - cum[k]
        if math.isfinite(diff):
            s_sum += math.sin(diff)
            c_sum += math.cos(diff)
            count += 1
    if count == 0:
        return 0.0, 0
    return math.atan2(s_sum / count, c_sum / count), 2 if count == n else 1


@_jit
def _compose(p, swing, psi, long_y, rel, joint, rot, child):
    """``rel[joint] = swing @ twist(psi)`` (about the long axis), ``rot[child] = p @ it``."""
    n = p.shape[2]
    for k in range(n):
        c, s = math.cos(psi[k]), math.sin(psi[k])
        for i in range(3):
            s0, s1, s2 = swing[i, 0, k], swing[i, 1, k], swing[i, 2, k]
            if long_y:
                rel[i, 0, joint, k] = s0 * c - s2 * s
                rel[i, 1, joint, k] = s1
                rel[i, 2, joint, k] = s0 * s + s2 * c
            else:
                rel[i, 0, joint, k] = s0
                rel[i, 1, joint, k] = s1 * c + s2 * s
                rel[i, 2, joint, k] = s2 * c - s1 * s
        _child_frame(p, rel, joint, rot, child, k)


@_jit
def _child_frame(p, rel, joint, rot, child, k):
    for i in range(3):
        for j in range(3):
            rot[i, j, child, k] = (p[i, 0, k] * rel[0, j, joint, k]
                                   + p[i, 1, k] * rel[1, j, joint, k]
                                   + p[i, 2, k] * rel[2, j, joint, k])


@_jit
def ball_joints(rot, rel, rest, has_rest, long, right, parents, children, joints, axes,
                next_axes, right_rows, long_y, pin_next, min_sin):
    """Spherical joints whose twist follows a pin or the minimal rotation (rules 2 and 3
    of :func:`gaitlab.kinematics.joint_angles.solve_frames`).

    pin_next: a pin follows, whose child's long axis is ``long[:, next_axes[b]]``: the
    twist puts the pin's axis at right angles to the plane of the two limb vectors where
    the sine of their angle exceeds ``min_sin``, and carries it by the minimal rotation
    between frames elsewhere.  Otherwise (or where that plane is never reliable) the
    twist is the minimal rotation between frames, from an offset fitted to the
    medio-lateral markers' vectors ``right[:, right_rows[b]]`` where that row is not
    negative, else from zero.  Returns ``reliable (b,)`` (the fraction of reliable
    frames with rule 2, else 0) and ``fitted (b,)`` (2 offset fitted on every frame, 1
    on some, 0 not).
    """
    nb, n = parents.shape[0], rot.shape[3]
    p = np.empty((3, 3, n))
    swing = np.empty((3, 3, n))
    ps = np.empty((3, 3, n))
    cum = np.empty(n)
    undefined = np.empty(n, dtype=np.bool_)
    psi = np.empty(n)
    reliable = np.zeros(nb)
    fitted = np.zeros(nb, dtype=np.int64)
    for b in range(nb):
        _parent_frame(rot, rest, has_rest, parents[b], joints[b], p)
        _swing(p, long, axes[b], long_y, swing, ps, cum, undefined)
        if pin_next:
            reliable[b] = _pin_plane(long, axes[b], next_axes[b], ps, cum, long_y, min_sin,
                                     psi)
        if reliable[b] == 0.0:
            psi0 = 0.0
            if right_rows[b] >= 0:
                psi0, fitted[b] = _fitted(right, right_rows[b], long, axes[b], ps, cum,
                                          long_y)
            for k in range(n):
                psi[k] = psi0 + cum[k]
        for k in range(n):
            if undefined[k]:
                psi[k] = np.nan
        _compose(p, swing, psi, long_y, rel, joints[b], rot, children[b])
    return reliable, fitted


@_jit
def trunk_joint(rot, rel, rest, has_rest, long, parent, child, joint, axis, rel_c,
                offsets, long_y):
    """A spherical joint whose twist best fits several child centres (rule 1, the
    trunk): about the long axis of the swung frame, least squares of the centres
    ``rel_c (3, k, n)`` (relative to the segment's origin, world) against their
    ``offsets (k, 3)`` in the segment's axes; frames where a centre is missing use the
    others."""
    nk, n = rel_c.shape[1], rel_c.shape[2]
    p = np.empty((3, 3, n))
    swing = np.empty((3, 3, n))
    ps = np.empty((3, 3, n))
    cum = np.empty(n)
    undefined = np.empty(n, dtype=np.bool_)
    psi = np.empty(n)
    _parent_frame(rot, rest, has_rest, parent, joint, p)
    _swing(p, long, axis, long_y, swing, ps, cum, undefined)
    for k in range(n):
        num = 0.0
        den = 0.0
        for c in range(nk):
            x0, x1, x2 = rel_c[0, c, k], rel_c[1, c, k], rel_c[2, c, k]
            # swing^T p^T (c - origin)
            t0 = p[0, 0, k] * x0 + p[1, 0, k] * x1 + p[2, 0, k] * x2
            t1 = p[0, 1, k] * x0 + p[1, 1, k] * x1 + p[2, 1, k] * x2
            t2 = p[0, 2, k] * x0 + p[1, 2, k] * x1 + p[2, 2, k] * x2
            v0 = swing[0, 0, k] * t0 + swing[1, 0, k] * t1 + swing[2, 0, k] * t2
            v1 = swing[0, 1, k] * t0 + swing[1, 1, k] * t1 + swing[2, 1, k] * t2
            v2 = swing[0, 2, k] * t0 + swing[1, 2, k] * t1 + swing[2, 2, k] * t2
            o0, o1, o2 = offsets[c, 0], offsets[c, 1], offsets[c, 2]
            if long_y:
                a = o2 * v0 - o0 * v2
                e = o0 * v0 + o2 * v2
            else:
                a = o1 * v2 - o2 * v1
                e = o1 * v1 + o2 * v2
            num += _finite(a)
            den += _finite(e)
        psi[k] = np.nan if undefined[k] else math.atan2(num, den)
    _compose(p, swing, psi, long_y, rel, joint, rot, child)


@_jit
def _finite(x):
    """``np.nan_to_num`` of one value."""
    if math.isnan(x):
        return 0.0
    if math.isinf(x):
        return 1.7976931348623157e308 if x > 0 else -1.7976931348623157e308
    return x


@_jit
def pin_joints(rot, rel, rest, has_rest, long, parents, children, joints, axes, long_y):
    """Pin joints about z: the angle ``q (b, n)`` of the child's long axis in the rest
    frame, the joint's rotation about z by it, and the child's axes."""
    nb, n = parents.shape[0], rot.shape[3]
    p = np.empty((3, 3, n))
    q = np.empty((nb, n))
    for b in range(nb):
        _parent_frame(rot, rest, has_rest, parents[b], joints[b], p)
        jt, ax = joints[b], axes[b]
        for k in range(n):
            w0, w1, w2 = long[0, ax, k], long[1, ax, k], long[2, ax, k]
            d0 = p[0, 0, k] * w0 + p[1, 0, k] * w1 + p[2, 0, k] * w2
            d1 = p[0, 1, k] * w0 + p[1, 1, k] * w1 + p[2, 1, k] * w2
            a = math.atan2(-d0, d1) if long_y else math.atan2(d1, d0)
            q[b, k] = a
            c, s = math.cos(a), math.sin(a)
            rel[0, 0, jt, k], rel[0, 1, jt, k], rel[0, 2, jt, k] = c, -s, 0.0
            rel[1, 0, jt, k], rel[1, 1, jt, k], rel[1, 2, jt, k] = s, c, 0.0
            rel[2, 0, jt, k], rel[2, 1, jt, k], rel[2, 2, jt, k] = 0.0, 0.0, 1.0
            _child_frame(p, rel, jt, rot, children[b], k)
    return q


@_jit
def fixed_joint(rot, rest, has_rest, parent, child, joint):
    """A riding segment: its axes are its parent's rest frame."""
    n = rot.shape[3]
    p = np.empty((3, 3, n))
    _parent_frame(rot, rest, has_rest, parent, joint, p)
    for i in range(3):
        for j in range(3):
            for k in range(n):
                rot[i, j, child, k] = p[i, j, k]


@njit(cache=True, error_model="numpy")
def local_means(rot, origin, points):  # pragma: no cover - compiled
    """Per point ``k`` of ``points`` ``(k, n, 3)``: the mean over the frames where it is
    finite of ``v = rot^T (point - origin)`` (``rot (n, 3, 3)``, ``origin (n, 3)``),
    NaN where it never is -- ``joint_angles._local_mean``: einsum's sum of the three
    products in order, then the frames added one after the other and divided by their
    count, as numpy's mean over rows does."""
    kk, n = points.shape[0], points.shape[1]
    out = np.empty((kk, 3))
    for k in range(kk):
        s0 = s1 = s2 = 0.0
        c = 0
        for t in range(n):
            d0 = points[k, t, 0] - origin[t, 0]
            d1 = points[k, t, 1] - origin[t, 1]
            d2 = points[k, t, 2] - origin[t, 2]
            v0 = rot[t, 0, 0] * d0 + rot[t, 1, 0] * d1 + rot[t, 2, 0] * d2
            v1 = rot[t, 0, 1] * d0 + rot[t, 1, 1] * d1 + rot[t, 2, 1] * d2
            v2 = rot[t, 0, 2] * d0 + rot[t, 1, 2] * d1 + rot[t, 2, 2] * d2
            if not (np.isfinite(v0) and np.isfinite(v1) and np.isfinite(v2)):
                continue
            s0 += v0  # from 0.0, as numpy's sums
            s1 += v1
            s2 += v2
            c += 1
        if c == 0:
            out[k, 0] = out[k, 1] = out[k, 2] = np.nan
        else:
            out[k, 0] = s0 / c
            out[k, 1] = s1 / c
            out[k, 2] = s2 / c
    return out


@njit(cache=True, error_model="numpy")
def distances(a, b):  # pragma: no cover - compiled
    """``np.linalg.norm(a - b, axis=1)`` of two ``(n, 3)`` arrays: per row the root of
    the squared differences added in order (``(d0² + d1²) + d2²``, numpy's reduction
    of a row of three)."""
    n = a.shape[0]
    out = np.empty(n)
    for t in range(n):
        d0 = a[t, 0] - b[t, 0]
        d1 = a[t, 1] - b[t, 1]
        d2 = a[t, 2] - b[t, 2]
        out[t] = np.sqrt((d0 * d0 + d1 * d1) + d2 * d2)
    return out
