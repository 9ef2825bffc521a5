"""Joint moments in a scaled OpenSim model's joint definitions (``--osim MODEL``).

gaitlab's own joints are defined by the markers (regression hip centres, knee and ankle
axes through the epicondyles and malleoli); a researcher with a scaled OpenSim model of
the subject may want the moments about that model's joints instead, as OpenSim's
InverseDynamicsTool reports them.  Here the model is placed on the markers by inverse
kinematics (:func:`gaitlab.model.opensim_ik.pose_model`, started from gaitlab's joint
angles), each of its joints located in the lab (:func:`gaitlab.model.opensim_joints.
locate_joint`), and the generalized force of every coordinate of a model joint that
matches a gaitlab joint is computed from gaitlab's load at that joint
(:func:`gaitlab.model.opensim_joints.generalized_force`): the same force and torque,
taken about the model's joint point and projected on the model's axes, plus the power
of the force on the joint point's own motion (the gait2354 knee's rolling tibia).

A model joint matches the gaitlab joint whose OpenSim coordinates include all of its
own (gait2354: hip_r and hip_flexion/adduction/rotation_r, knee_r and knee_angle_r,
ankle_r and ankle_angle_r); joints of coordinates gaitlab does not write (subtalar,
mtp) have no column to take.  The loads themselves -- segment masses and inertia, the
chain's recursion, the ground reactions -- stay gaitlab's, and so do the generalized
forces of the other coordinates.

Only the joints between the pelvis and the feet take the model's definitions
(:data:`SUPPORT_JOINTS`): the ground reaction passes through them and dominates their
load, so the moment about the model's joint is the reaction's about that joint.  Above
the pelvis the load is the segments' own weight and inertia, placed by gaitlab's
segment model relative to gaitlab's joint centre; about another point (the gait2354
back joint sits 47 mm behind gaitlab's lumbar centre) the upper body's weight would act
with a moment arm neither model has -- on subject01_walk1 the lumbar extension moment
would move 15 N·m (0.08 to 0.21 N·m/kg from OpenSim's).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from gaitlab.analysis.generalized_forces import column_name
from gaitlab.capture.model import Markers
from gaitlab.dynamics.newton_euler import JointLoads
from gaitlab.jobs import Job, Progress, forward, run_job
from gaitlab.model.opensim_ik import ModelPose, pose_model_job
from gaitlab.model.opensim_joints import JointGeometry, generalized_force, locate_joint
from gaitlab.model.opensim_model import OsimModel
from gaitlab.model.opensim_tasks import IKTasks
from gaitlab.model.skeleton import TOPOLOGY

__all__ = ["ModelJoints", "model_joints", "model_joints_job", "in_model_joints",
           "matching_joints", "model_share",
           "LINEAR_COORDINATES", "SUPPORT_JOINTS"]

#: The expected costs the progress bar shares out (CPU s, gait2354 on subject01_walk1
#: tiled to 3,020 and 15,100 frames): the inverse kinematics per frame and model marker
#: seen (157-172 us a frame for 31 markers), and the rest of an analysis with the model,
#: fixed and per frame (0.5 s, 75 us).
IK_S_PER_MARKER_FRAME = 5.5e-6
REST_S = 0.5
REST_S_PER_FRAME = 7.5e-5


def model_share(model: OsimModel, markers: Markers) -> float:
    """The share of an analysis' time the model's step is expected to take on
    ``markers`` (its inverse kinematics: frames times the model's markers the capture
    has, see :data:`IK_S_PER_MARKER_FRAME`): ~0.05 on 151 frames, ~0.6 on 15,000, so
    that the progress bar advances evenly through it."""
    n = markers.n_frames
    seen = len(set(model.markers) & set(markers.labels))
    ik = IK_S_PER_MARKER_FRAME * seen * n
    return ik / (ik + REST_S + REST_S_PER_FRAME * n)


#: gaitlab's coordinates in metres (the others are angles, degrees in its outputs).
LINEAR_COORDINATES = ("pelvis_tx", "pelvis_ty", "pelvis_tz")


def _support_joints() -> tuple[str, ...]:
    """gaitlab's joints on the way from each foot up to the pelvis (see the module)."""
    by_child = {spec.child: spec for spec in TOPOLOGY}
    out: list[str] = []
    for foot in ("foot_r", "foot_l"):
        seg = foot
        while seg in by_child:
            out.append(by_child[seg].name)
            seg = by_child[seg].parent
    return tuple(spec.name for spec in TOPOLOGY if spec.name in out)


#: The joints that take a model's definitions: hip, knee and ankle of both legs.
SUPPORT_JOINTS = _support_joints()


def matching_joints(model: OsimModel) -> dict[str, str]:
    """gaitlab joint -> the model joint whose coordinates it has (see the module)."""
    out: dict[str, str] = {}
    for spec in TOPOLOGY:
        if not spec.coordinates or spec.name not in SUPPORT_JOINTS:
            continue
        for j in model.joints.values():
            if j.coordinates and j.axes and set(j.coordinates) <= set(spec.coordinates):
                out[spec.name] = j.name
                break
    return out


@dataclass(frozen=True, eq=False)
class ModelJoints:
    """The model placed on one motion and its matching joints located in the lab.

    joints: gaitlab joint -> model joint; geometry: gaitlab joint -> its model joint's
    :class:`~gaitlab.model.opensim_joints.JointGeometry`; pose: the inverse kinematics;
    tasks: the OpenSim IK task set that weighed it (None: every marker weighing 1).
    """

    model: OsimModel
    pose: ModelPose
    joints: dict[str, str]
    geometry: dict[str, JointGeometry]
    tasks: IKTasks | None = None

    @property
    def columns(self) -> tuple[str, ...]:
        """The generalized-force columns taken in the model's joint definitions."""
        return tuple(column_name(c) for g in self.joints.values()
                     for c in self.model.joint(g).coordinates)

    def to_dict(self) -> dict[str, Any]:
        """What model.json and summary.json record of the model and its use."""
        rms = self.pose.rms_m
        out = {
            "path": self.model.path,
            "sha256": self.model.sha256,
            "name": self.model.name,
            "mass_kg": round(self.model.total_mass_kg, 4),
            "joints": dict(self.joints),
            "columns": list(self.columns),
            "inverse_kinematics": {
                "markers": list(self.pose.markers),
                "coordinates_solved": list(self.pose.solved),
                "marker_rms_mm": None if not np.isfinite(rms).any()
                else round(float(np.nanmean(rms)) * 1000, 2),
                "marker_max_mm": None if not np.isfinite(self.pose.max_m).any()
                else round(float(np.nanmax(self.pose.max_m)) * 1000, 2),
            },
        }
        if self.tasks is not None:  # (the records without a task set unchanged)
            out["inverse_kinematics"]["ik_tasks"] = {
                **self.tasks.to_dict(),
                "markers_not_in_model": [k for k in self.tasks.markers
                                         if k not in self.model.markers]}
        return out


def model_joints(model: OsimModel, markers: Markers,
                 coordinates_deg: Mapping[str, np.ndarray],
                 tasks: IKTasks | None = None) -> ModelJoints:
    """Place ``model`` on ``markers`` (canonical lab axes, m, gaps filled and filtered as
    the analysis' own) and locate its joints that match gaitlab's; ``coordinates_deg``:
    gaitlab's joint angles in OpenSim's names (degrees), the inverse kinematics' start;
    ``tasks``: an OpenSim IK task set weighing its markers and coordinates
    (:mod:`gaitlab.model.opensim_tasks`; None: every marker weighs 1).
    :func:`model_joints_job` is the same as a job."""
    return run_job(model_joints_job(model, markers, coordinates_deg, tasks))


def model_joints_job(model: OsimModel, markers: Markers,
                     coordinates_deg: Mapping[str, np.ndarray],
                     tasks: IKTasks | None = None) -> Job[ModelJoints]:
    """:func:`model_joints` as a job: the inverse kinematics' progress, block by block
    (:func:`gaitlab.model.opensim_ik.pose_model_job`, the first 90%), then one step per
    joint located (~0.1 s each on 60,000 frames); returns the :class:`ModelJoints`."""
    start = {k: (np.asarray(v, float) if k in LINEAR_COORDINATES
                 else np.radians(np.asarray(v, float)))
             for k, v in coordinates_deg.items()}
    weights = None if tasks is None else tasks.markers
    targets = None if tasks is None else tasks.check(model).targets(model)
    pose = yield from forward(pose_model_job(model, markers, start, weights=weights,
                                             coordinate_tasks=targets), 0.0, 0.9)
    joints = {}
    geometry = {}
    matching = matching_joints(model)
    for k, (ours, theirs) in enumerate(matching.items()):
        j = model.joint(theirs)
        parent = pose.bodies.get(j.parent.body)
        if parent is None:
            continue  # its parent is not below the placed root
        joints[ours] = theirs
        geometry[ours] = locate_joint(j, parent, pose.coordinates)
        yield Progress(0.9 + 0.1 * (k + 1) / len(matching), f"the model's {theirs} located")
    return ModelJoints(model, pose, joints, geometry, tasks)


def in_model_joints(mj: ModelJoints, loads: JointLoads,
                    generalized: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``generalized`` (gaitlab's generalized forces of ``loads``) with the columns of
    the model's matching joints recomputed in the model's definitions (see the module);
    the other columns are the same arrays."""
    out = dict(generalized)
    for ours, geo in mj.geometry.items():
        load = loads.joints.get(ours)
        if load is None:
            continue
        for c in mj.model.joint(mj.joints[ours]).coordinates:
            name = column_name(c)
            if name in out:
                out[name] = generalized_force(geo, c, load.centre, load.force, load.torque)
    return out
