"""The OpenSim model's own inverse kinematics as outputs (``--osim MODEL``).

With a scaled OpenSim model the analysis places that model on the markers
(:mod:`gaitlab.analysis.model_joints`); a researcher then wants the model's coordinates
as OpenSim's InverseKinematicsTool writes them, to load in OpenSim or to compare with
its own IK, and the fit's marker errors as OpenSim reports them per frame (RMS and
largest marker error, and which marker):

* :func:`ik_motion`: every coordinate of the model, in the model's order, rotational
  ones in degrees and translations in m (``model_ik.mot``, ``inDegrees=yes``), the root
  joint's recovered from the placed root body
  (:func:`gaitlab.model.opensim_coordinates.model_coordinates`); frames where the model
  could not be placed (fewer than three of its root body's markers seen) left out;
* :func:`marker_error_record`: the per-frame marker errors summed up (summary.json).

joint_angles.mot stays gaitlab's own angles: the two files answer different questions
(gaitlab's marker-defined joints; the model's).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from gaitlab.analysis.model_joints import LINEAR_COORDINATES, ModelJoints
from gaitlab.model.opensim_coordinates import is_rotational, model_coordinates
from gaitlab.model.opensim_ik import ModelPose

__all__ = ["FILE", "ik_motion", "marker_error_record"]

#: The file the analysis writes the model's coordinates to.
FILE = "model_ik.mot"


def ik_motion(mj: ModelJoints, coordinates_deg: Mapping[str, np.ndarray]
              ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The frames placed ``(n,)`` bool, and the model's coordinates there, name ->
    ``(rows,)`` in the model's order (degrees; translations m).  ``coordinates_deg``:
    gaitlab's joint angles in OpenSim's names (degrees; pelvis_t* m), where the root
    joint's recovery starts."""
    start = {k: (np.asarray(v, float) if k in LINEAR_COORDINATES
                 else np.radians(np.asarray(v, float)))
             for k, v in coordinates_deg.items()}
    q = model_coordinates(mj.model, mj.pose, start)
    keep = np.isfinite(np.stack(list(q.values()))).all(axis=0) if q else np.zeros(0, bool)
    return keep, {c: (np.degrees(v[keep]) if is_rotational(mj.model, c) else v[keep])
                  for c, v in q.items()}


def _r(v: float, k: int = 5) -> float | None:
    return round(float(v), k) if np.isfinite(v) else None


def marker_error_record(pose: ModelPose, time: np.ndarray) -> dict[str, Any]:
    """The inverse kinematics' marker errors (m) over the frames, as OpenSim reports
    them per frame (RMS over the markers seen, the largest and its marker): the mean
    and largest per-frame RMS, the mean per-frame largest error, the largest of all
    (marker, time), the marker most often the frame's largest, and the five markers
    furthest from the model on average (RMS over their frames)."""
    err = pose.errors_m
    placed = np.isfinite(pose.rms_m)
    out: dict[str, Any] = {"frames": int(placed.sum()), "frames_not_placed":
                           int((~placed).sum())}
    if not placed.any():
        return out
    e = np.where(np.isfinite(err), err, -1.0)
    worst = np.argmax(e, axis=1)
    k = int(np.nanargmax(pose.max_m))
    counts = np.bincount(worst[placed], minlength=len(pose.markers))
    seen = np.isfinite(err).sum(axis=0)
    per = np.sqrt(np.nansum(err ** 2, axis=0) / np.maximum(seen, 1))
    per = np.where(seen > 0, per, np.nan)
    order = [i for i in np.argsort(-np.where(np.isfinite(per), per, -1.0)) if seen[i]][:5]
    out.update({
        "rms_m": {"mean": _r(np.nanmean(pose.rms_m)), "max": _r(np.nanmax(pose.rms_m))},
        "max_m": {"mean": _r(np.nanmean(pose.max_m)), "max": _r(pose.max_m[k]),
                  "marker": pose.markers[worst[k]], "time_s": _r(time[k], 4)},
        "most_often_largest": {"marker": pose.markers[int(np.argmax(counts))],
                               "frames": int(counts.max())},
        "worst_markers_rms_m": {pose.markers[i]: _r(per[i]) for i in order},
    })
    return out
