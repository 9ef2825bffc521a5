"""Compiled forward kinematics of a skeleton's DH chain (:meth:`Skeleton.forward_kinematics`).

In numpy each DH frame costs a few array operations over every sample (a BLAS product
``(n, 3) @ (3, 3)`` for the rotation, one for the offset, the column rotation by the
joint variable), ~40 frames per skeleton: ~1.5 ms for a 73-frame trial in call
overheads, and at 60,000 samples the intermediate ``(n, 3, 3)`` arrays of every frame
(~170 MB).  Here one loop over the samples chains the frames in a small scratch array
and writes only the segments' axes and origins.  The operations are numpy's, in the same
order (``R_ante @ R0``, ``p_ante + R_ante @ p0``, then ``c x + s y`` / ``c y - s x`` for a
revolute frame, ``p + q z`` for a prismatic one, then ``R @ C`` for the segment); the
sums are written out left to right where BLAS may group or fuse them, so results agree
with the numpy version to the last bits or nearly (differences of an ulp or so).

Compiled by numba on first use and cached on disk (``cache=True``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["constant_parts", "segment_poses"]


@njit(cache=True, error_model="numpy")
def segment_poses(q: np.ndarray, antecedent: np.ndarray, sigma: np.ndarray,
                  coordinate: np.ndarray, r0: np.ndarray, p0: np.ndarray,
                  seg_frame: np.ndarray, seg_offset: np.ndarray,
                  out_rot: np.ndarray, out_pos: np.ndarray) -> None:
    """World axes and origins of the segments for every sample.

    q ``(n, ndof)`` joint variables (rad; prismatic m); per DH frame ``(F,)``: its
    antecedent (-1: the lab, antecedents before their frames), sigma (0 revolute, 1
    prismatic, 2 fixed), coordinate (column of ``q``, -1 when fixed), ``r0 (F, 3, 3)``
    and ``p0 (F, 3)`` m its constant rotation and offset; per segment ``(S,)``: its DH
    frame and constant axes ``seg_offset (S, 3, 3)``.  Writes ``out_rot (S, n, 3, 3)``
    (segment axes as columns, lab axes) and ``out_pos (S, n, 3)`` m.
    """
    n = q.shape[0]
    nf = antecedent.shape[0]
    ns = seg_frame.shape[0]
    rw = np.empty((nf, 3, 3))
    pw = np.empty((nf, 3))
    for t in range(n):
        for k in range(nf):
            a = antecedent[k]
            if a < 0:
                for i in range(3):
                    for j in range(3):
                        rw[k, i, j] = r0[k, i, j]
                    pw[k, i] = p0[k, i]
            else:
                for i in range(3):
                    for j in range(3):
                        rw[k, i, j] = (rw[a, i, 0] * r0[k, 0, j] + rw[a, i, 1] * r0[k, 1, j]
                                       + rw[a, i, 2] * r0[k, 2, j])
                    pw[k, i] = pw[a, i] + (rw[a, i, 0] * p0[k, 0] + rw[a, i, 1] * p0[k, 1]
                                           + rw[a, i, 2] * p0[k, 2])
            c = coordinate[k]
            if c >= 0:
                v = q[t, c]
                if sigma[k] == 0:
                    cs = math.cos(v)
                    sn = math.sin(v)
                    for i in range(3):
                        x = rw[k, i, 0]
                        y = rw[k, i, 1]
                        rw[k, i, 0] = cs * x + sn * y
                        rw[k, i, 1] = cs * y - sn * x
                elif sigma[k] == 1:
                    for i in range(3):
                        pw[k, i] = pw[k, i] + v * rw[k, i, 2]
        for s in range(ns):
            k = seg_frame[s]
            for i in range(3):
                for j in range(3):
                    out_rot[s, t, i, j] = (rw[k, i, 0] * seg_offset[s, 0, j]
                                           + rw[k, i, 1] * seg_offset[s, 1, j]
                                           + rw[k, i, 2] * seg_offset[s, 2, j])
                out_pos[s, t, i] = pw[k, i]


@njit(cache=True, error_model="numpy")
def constant_parts(params: np.ndarray, rot: np.ndarray, off: np.ndarray
                   ) -> None:  # pragma: no cover - compiled
    """Every DH frame's constant rotation ``rot[k]`` ``(3, 3)`` and offset ``off[k]``
    ``(3,)`` (m) from its parameters ``params[k] = (gamma, b, alpha, d, theta, r)``
    (rad, m): :func:`gaitlab.model.skeleton._kk_constant_floats` frame by frame, the
    same operations in the same order (so the same values, signed zeros included).
    Written into ``rot`` ``(k, 3, 3)`` and ``off`` ``(k, 3)``."""
    for k in range(params.shape[0]):
        gamma, b, alpha = params[k, 0], params[k, 1], params[k, 2]
        d, theta, r = params[k, 3], params[k, 4], params[k, 5]
        cg, sg = math.cos(gamma), math.sin(gamma)
        ca, sa = math.cos(alpha), math.sin(alpha)
        ct, st = math.cos(theta), math.sin(theta)
        # Rz(gamma) Rx(alpha): its columns a0, a1, a2
        a0x, a0y, a0z = cg, sg, 0.0
        a1x, a1y, a1z = -sg * ca, cg * ca, sa
        a2x, a2y, a2z = sg * sa, -cg * sa, ca
        rot[k, 0, 0] = a0x * ct + a1x * st
        rot[k, 0, 1] = a1x * ct - a0x * st
        rot[k, 0, 2] = a2x
        rot[k, 1, 0] = a0y * ct + a1y * st
        rot[k, 1, 1] = a1y * ct - a0y * st
        rot[k, 1, 2] = a2y
        rot[k, 2, 0] = a0z * ct + a1z * st
        rot[k, 2, 1] = a1z * ct - a0z * st
        rot[k, 2, 2] = a2z
        off[k, 0] = d * cg + r * a2x
        off[k, 1] = d * sg + r * a2y
        off[k, 2] = b + r * a2z
