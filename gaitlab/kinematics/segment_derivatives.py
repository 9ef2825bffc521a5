"""Segment kinematics for the dynamics: centres of mass and their derivatives.

From the segments' poses (rotations and origins, lab axes, one per frame) and the body
model's centres of mass, :func:`segment_derivatives` gives every segment's centre of
mass, its velocity and acceleration, and its angular velocity and acceleration, with
the accelerations low-passed again at the marker cutoff.  The analysis and the
adaptations (which move a skeleton and need the same quantities of the moved motion)
both call it, so an unchanged motion gives the analysis' numbers exactly.
"""

from __future__ import annotations

import numpy as np

from gaitlab.kinematics import derivatives
from gaitlab.kinematics.filtering import lowpass
from gaitlab.model.body_model import BodyModel
from gaitlab.stacking import stack

__all__ = ["segment_derivatives"]


#: Samples x segments handled per call by :func:`segment_derivatives` (a long capture's
#: segments go in groups, so that the temporaries stay ~20 MB).
_DERIVATIVE_BLOCK = 200_000


def segment_derivatives(body: BodyModel, rots: dict[str, np.ndarray],
                        origins: dict[str, np.ndarray], rate: float,
                        cutoff_hz: float | None) -> tuple[dict[str, np.ndarray], ...]:
    """Per segment: centre of mass (m), its velocity and acceleration (m/s, m/s²), the
    angular velocity and acceleration (rad/s, rad/s²), lab axes, ``(n, 3)`` each.

    Segments side by side: the derivatives and filters act column by column, so one
    call on several segments gives each what a call of its own would, for one call's
    overhead (the filter's is ~1 ms) instead of one per segment.
    """
    out: tuple[dict[str, np.ndarray], ...] = ({}, {}, {}, {}, {})
    segs = list(body.segments)
    if not segs:
        return out
    n = rots[segs[0].name].shape[0]
    per = max(1, _DERIVATIVE_BLOCK // max(n, 1))
    for start in range(0, len(segs), per):
        group = segs[start:start + per]
        names = [sm.name for sm in group]
        stacked = stack([rots[k] for k in names], axis=1)  # (n, k, 3, 3)
        # every segment's origin + R com_local in one product (the same three-term sums
        # as one einsum per segment)
        com = stack([origins[k] for k in names], axis=1) + np.einsum(
            "nkij,kj->nki", stacked, np.array([sm.com_local for sm in group], dtype=float))
        v, a = derivatives.velocity_acceleration(com, rate)
        w = derivatives.angular_velocity_stacked(stacked, rate)
        dw = derivatives.derivative(w, rate)
        if cutoff_hz is not None:
            # Differencing twice multiplies what the marker filter leaves above its
            # cutoff by the frequency squared (on subject01_walk1 the estimated ground
            # reaction had 3-10 times the measured power at 6-9 Hz): the accelerations
            # are low-passed again at the same cutoff.
            both = lowpass(np.concatenate([a, dw], axis=1), rate, cutoff_hz)[0]
            a, dw = both[:, :len(names)], both[:, len(names):]
        for d, arr in zip(out, (com, v, a, w, dw), strict=True):
            # segments first, one copy: each segment's (n, 3) a C-contiguous view of it
            block = np.ascontiguousarray(arr.transpose(1, 0, 2))
            for i, k in enumerate(names):
                d[k] = block[i]
    return out
