"""``analyze``: from a capture to its body model and joint-angle motion.

The job (:func:`analyze`, a generator of :class:`~gaitlab.jobs.Progress`) runs, in order:

1. the capture's markers in the canonical frame; the marker set (chosen from the labels,
   or the user's); short gaps filled by splines (:mod:`gaitlab.kinematics.gaps`); a
   zero-lag low-pass filter (:mod:`gaitlab.kinematics.filtering`, 6 Hz by default);
2. articular centres (:mod:`gaitlab.model.joint_centres`), calibrated on the static trial
   when one is given; a capture whose legs cannot be reconstructed is refused with the
   landmarks it lacks (:class:`LegsNotReconstructable`);
3. stature, mass and gender (the user's, else the file's, else estimated), the geometry
   of the segments no marker shows (they ride on their parents);
4. the skeleton and its joint angles in the requested structure (38 or 26 dofs), and the
   other structure too, to report how far the two reconstructions differ;
5. segment inertia (de Leva 1996), velocities and accelerations;
6. ``DIR/model.json`` and ``DIR/joint_angles.mot`` (OpenSim motion, degrees), written
   atomically.

Every assumption (filled gaps, riding segments, estimated stature or mass, assumed
gender, static calibration, joint widths) is listed in ``model.json["assumptions"]``.
"""

from __future__ import annotations

import time as time_module
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from gaitlab import __version__
from gaitlab.capture.model import Capture, LabFrame, Markers
from gaitlab.errors import CaptureReadError, GaitlabError, ParameterError
from gaitlab.frozen import make_frozen
from gaitlab.io.opensim_writer import atomic_batch, atomic_write_text, json_document, write_motion
from gaitlab.jobs import Job, Progress, forward
from gaitlab.kinematics import derivatives
from gaitlab.kinematics.filtering import DEFAULT_CUTOFF_HZ, FilterReport, lowpass
from gaitlab.kinematics.gaps import DEFAULT_MAX_GAP_S, GapReport, fill_gaps
from gaitlab.kinematics.joint_angles import (
    JointAngles,
    limb_difference_cm,
    reconstruct,
    supported,
)
from gaitlab.kinematics.segment_derivatives import segment_derivatives
from gaitlab.lazy import LazyMapping
from gaitlab.model import anthropometry as anth
from gaitlab.model.body_model import BodyModel, build_body_model, resolve_subject, segment_dicts
from gaitlab.model.joint_centres import CentreSet, compute_centres
from gaitlab.model.markersets import MarkerSet, choose_markerset, load_markerset
from gaitlab.model.skeleton import OPENSIM_GROUND, TOPOLOGY
from gaitlab.stacking import stack

if TYPE_CHECKING:
    from gaitlab.analysis.calibration import Calibration
    from gaitlab.analysis.dynamics_stage import DynamicsResult
    from gaitlab.analysis.model_joints import ModelJoints
    from gaitlab.model.opensim_model import OsimModel
    from gaitlab.model.opensim_tasks import IKTasks

__all__ = [
    "OPENSIM_COLUMNS",
    "OUTPUTS",
    "AnalysisSettings",
    "AnalysisResult",
    "LegsNotReconstructable",
    "analyze",
]

#: Columns of joint_angles.mot, OpenSim full-body coordinate names (and signs).
OPENSIM_COLUMNS = (
    "pelvis_tilt", "pelvis_list", "pelvis_rotation", "pelvis_tx", "pelvis_ty", "pelvis_tz",
    "hip_flexion_r", "hip_adduction_r", "hip_rotation_r", "knee_angle_r", "ankle_angle_r",
    "hip_flexion_l", "hip_adduction_l", "hip_rotation_l", "knee_angle_l", "ankle_angle_l",
    "lumbar_extension", "lumbar_bending", "lumbar_rotation",
    "arm_flex_r", "arm_add_r", "arm_rot_r", "elbow_flex_r",
    "arm_flex_l", "arm_add_l", "arm_rot_l", "elbow_flex_l",
)
#: What :attr:`AnalysisSettings.outputs` may ask for.
OUTPUTS = ("all", "motion")
#: The columns a frame needs to be written to the motion file.
_REQUIRED_COLUMNS = OPENSIM_COLUMNS[:16]

# Assumed widths (no measurement in the files), centre to marker including a 7 mm marker
# radius: knee width 10 cm, ankle width 7 cm, elbow width 7 cm (adult means).
_SHOULDER_WIDTH_PER_STATURE = 0.2  # distance between the shoulder centres / stature


class LegsNotReconstructable(GaitlabError):
    """The capture's markers cannot give both legs' articular centres."""

    def __init__(self, path: str, missing: dict[str, tuple[str, ...]], markerset: str):
        self.path = path
        self.missing = missing
        self.markerset = markerset
        parts = [f"{c} (lacking {', '.join(lm) or 'its definition'})"
                 for c, lm in missing.items()]
        super().__init__(
            f"{path}: the legs cannot be reconstructed with marker set {markerset}: "
            + "; ".join(parts)
        )


@dataclass(frozen=True)
class AnalysisSettings:
    """What :func:`analyze` is asked to do.

    out_dir: folder for model.json and joint_angles.mot (None: write nothing).
    mass_kg, height_m: the subject's (None: the file's, else estimated); gender:
    ``male`` / ``female`` (None: male, said in the report).  markerset: a built-in set's
    name or a TOML file (None: chosen from the labels).  static: a static standing trial
    (path or capture) of the same subject and marker set.  dof: 38 or 26.  cutoff_hz:
    low-pass cutoff of the marker trajectories (None: no filtering).  max_gap_s: longest
    gap filled.  grf: a ground-reaction file (OpenSim .mot) whose force sets join the
    capture's plates when :func:`analyze` reads the capture itself; external_loads: the
    OpenSim ExternalLoads XML saying which set loads which foot (without it, feet are
    assigned by centre-of-pressure proximity).  distribution: the double-support split
    of the estimated GRF (``method``, ``smooth_transition``, ``constrained``).
    dynamics: run the dynamics (support, GRF, inverse dynamics); plate_cutoff_hz:
    low-pass cutoff of the measured reactions (None: as measured, anti-aliased only);
    plots: write the PNG plots.
    calibration: the subject already calibrated on its static trial
    (:func:`gaitlab.analysis.calibration.calibrate`), instead of ``static``: the same
    results without reading and calibrating the static trial again for every trial.
    outputs: ``"all"`` (model.json, summary.json, joint_angles.mot and every dynamics
    file) or ``"motion"``: only what OpenSim's inverse kinematics and dynamics tools
    write -- joint_angles.mot, the inverse_dynamics*.sto files (and with
    ``osim_model`` model_ik.mot) -- with nothing
    computed for the report alone (the other structure's comparison, the estimate's
    checks and comparisons against the plates, summary.json); the result's ``model``
    then has no structure comparison (and is assembled when first read) and
    ``other_angles`` is None.
    osim_model: a scaled OpenSim model (.osim) of the subject: the generalized forces of
    its hip, knee and ankle joints are then taken in the model's joint
    definitions -- the model placed on the markers by inverse kinematics,
    gaitlab's joint loads taken about its joint points and on its axes
    (:mod:`gaitlab.analysis.model_joints`), whose coordinates are written to
    model_ik.mot as OpenSim's IK writes them (:mod:`gaitlab.analysis.model_ik`); None:
    gaitlab's own joints.  Only the dynamics use it (without them it is not read).
    ik_tasks: an OpenSim IK setup or IK task-set file (.xml) whose marker and
    coordinate tasks weigh that inverse kinematics (:mod:`gaitlab.model.opensim_tasks`;
    needs ``osim_model``); None: every model marker weighs 1, no coordinate task.
    """

    out_dir: str | Path | None = None
    mass_kg: float | None = None
    height_m: float | None = None
    gender: str | None = None
    markerset: str | None = None
    static: str | Path | Capture | None = None
    dof: int = 38
    cutoff_hz: float | None = DEFAULT_CUTOFF_HZ
    max_gap_s: float = DEFAULT_MAX_GAP_S
    grf: str | Path | None = None
    external_loads: str | Path | None = None
    distribution: str = "smooth_transition"
    dynamics: bool = True
    plate_cutoff_hz: float | None = None
    plots: bool = True
    calibration: Calibration | None = None
    outputs: str = "all"
    osim_model: str | Path | None = None
    ik_tasks: str | Path | None = None

    def validate(self) -> AnalysisSettings:
        """Raise :class:`ParameterError` naming the first unusable setting."""
        if self.mass_kg is not None and not (np.isfinite(self.mass_kg) and
                                             10.0 <= self.mass_kg <= 300.0):
            raise ParameterError("mass", self.mass_kg, "a body mass between 10 and 300 kg")
        if self.height_m is not None and not (np.isfinite(self.height_m) and
                                              0.5 <= self.height_m <= 2.6):
            raise ParameterError("height", self.height_m, "a stature between 0.5 and 2.6 m")
        if self.gender is not None and self.gender not in anth.GENDERS:
            raise ParameterError("gender", self.gender, "male or female")
        if self.dof not in (38, 26):
            raise ParameterError("dof", self.dof, "38 or 26")
        if self.cutoff_hz is not None and not (np.isfinite(self.cutoff_hz) and
                                               self.cutoff_hz > 0):
            raise ParameterError("cutoff", self.cutoff_hz, "a positive frequency in Hz")
        if not (np.isfinite(self.max_gap_s) and self.max_gap_s >= 0):
            raise ParameterError("max_gap_s", self.max_gap_s, "a non-negative duration in s")
        if self.static is not None and self.calibration is not None:
            raise ParameterError("calibration", self.calibration.source,
                                 "either a static trial or its calibration, not both")
        if self.outputs not in OUTPUTS:
            raise ParameterError("outputs", self.outputs, " or ".join(OUTPUTS))
        if isinstance(self.static, str | Path) and not Path(self.static).is_file():
            raise ParameterError("static", str(self.static), "an existing static-trial file")
        if self.grf is not None and not Path(self.grf).is_file():
            raise ParameterError("grf", str(self.grf), "an existing ground-reaction file")
        if self.external_loads is not None:
            if self.grf is None:
                raise ParameterError("external_loads", str(self.external_loads),
                                     "a --grf file for the ExternalLoads to describe")
            if not Path(self.external_loads).is_file():
                raise ParameterError("external_loads", str(self.external_loads),
                                     "an existing OpenSim ExternalLoads XML file")
        from gaitlab.dynamics import STRATEGIES

        if self.distribution not in STRATEGIES:
            raise ParameterError("distribution", self.distribution, " or ".join(STRATEGIES))
        if self.plate_cutoff_hz is not None and not (np.isfinite(self.plate_cutoff_hz) and
                                                     self.plate_cutoff_hz > 0):
            raise ParameterError("plate_cutoff_hz", self.plate_cutoff_hz,
                                 "a positive frequency in Hz")
        if self.osim_model is not None and not Path(self.osim_model).is_file():
            raise ParameterError("osim_model", str(self.osim_model),
                                 "an existing OpenSim model file (.osim)")
        if self.ik_tasks is not None:
            if self.osim_model is None:
                raise ParameterError("ik_tasks", str(self.ik_tasks),
                                     "an OpenSim model (osim_model) for the task set to weigh")
            if not Path(self.ik_tasks).is_file():
                raise ParameterError("ik_tasks", str(self.ik_tasks),
                                     "an existing OpenSim IK setup or task set file (.xml)")
        return self

    def to_dict(self) -> dict[str, Any]:
        """The settings as model.json records them: a calibration as its static trial's
        path (the same record as with ``static``), ``outputs`` only when not all."""
        # (the fields are plain values: asdict's recursive deep copy is not needed)
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["static"] = d["calibration"] = None
        if isinstance(self.static, Capture):
            d["static"] = self.static.metadata.source_path
        elif self.static is not None:
            d["static"] = self.static
        elif self.calibration is not None:
            d["static"] = self.calibration.source
        if self.outputs == "all":
            del d["outputs"]
        if self.osim_model is None:
            del d["osim_model"]  # (the records of analyses without a model unchanged)
        if self.ik_tasks is None:
            del d["ik_tasks"]
        del d["calibration"]
        return {k: (str(v) if isinstance(v, Path) else v) for k, v in d.items()}


@dataclass(frozen=True, eq=False)
class AnalysisResult:
    """Everything :func:`analyze` computed.

    coordinates: OpenSim-named joint coordinates, ``name -> (n,)`` (degrees; pelvis_t* m);
    velocities / accelerations: their first and second time derivatives (deg/s, deg/s²;
    m/s, m/s²; read-only mappings computed when first read); segment_*: per segment,
    canonical lab axes, from the skeleton's forward kinematics: ``rotation (n, 3, 3)``,
    ``com (n, 3)`` m, linear and angular velocity and acceleration ``(n, 3)``.  model:
    the content of model.json (with ``outputs="motion"``, which does not write it, a
    read-only mapping built when first read); files: what was written.
    """

    source: str
    time: np.ndarray
    rate_hz: float
    settings: AnalysisSettings
    markerset: MarkerSet
    centres: CentreSet
    angles: JointAngles
    other_angles: JointAngles | None
    body: BodyModel
    gaps: GapReport
    filter: FilterReport | None
    coordinates: dict[str, np.ndarray]
    velocities: Mapping[str, np.ndarray]
    accelerations: Mapping[str, np.ndarray]
    segment_rotation: dict[str, np.ndarray]
    segment_origin: dict[str, np.ndarray]
    segment_com: dict[str, np.ndarray]
    segment_com_velocity: dict[str, np.ndarray]
    segment_com_acceleration: dict[str, np.ndarray]
    segment_angular_velocity: dict[str, np.ndarray]
    segment_angular_acceleration: dict[str, np.ndarray]
    assumptions: tuple[str, ...]
    model: Mapping[str, Any]
    files: dict[str, str] = field(default_factory=dict)
    dynamics: Any = None
    summary: dict[str, Any] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict)
    keep: np.ndarray | None = None
    lab_frame: LabFrame | None = None
    foot_tips: dict[str, np.ndarray] = field(default_factory=dict)

    def body_motion(self):
        """The motion as :class:`gaitlab.dynamics.body_motion.BodyMotion` (dynamics input)."""
        return _body_motion(self.body, self.time, self.rate_hz, self.centres,
                            self.segment_rotation, self.segment_origin, self.segment_com,
                            self.segment_com_velocity, self.segment_com_acceleration,
                            self.segment_angular_velocity, self.segment_angular_acceleration,
                            self.assumptions, self.foot_tips)


#: Segment -> the joint joining it to its parent (TOPOLOGY has one per child segment).
_JOINT_OF = {t.child: t.name for t in TOPOLOGY}


def _body_motion(body: BodyModel, time, rate, centres: CentreSet, rots, origins, com, vel,
                 acc, omega, domega, notes=(), tips=None):
    from gaitlab.dynamics.body_motion import BodyMotion, FootContactPoints, SegmentMotion

    segs = []
    for sm in body.segments:
        # SegmentMotion(name=..., parent=..., ..., joint_centre=...), every field in order
        k = sm.name
        segs.append(make_frozen(
            SegmentMotion, k, sm.parent, sm.kind, sm.mass_kg, sm.inertia_local, rots[k],
            com[k], vel[k], acc[k], omega[k], domega[k], _JOINT_OF.get(k), origins[k]))
    feet = {}
    for side in ("r", "l"):
        pts = {}
        for key, name in (("ankle", f"ankle_{side}"), ("toe", f"toe_{side}")):
            if name in centres.centres:
                pts[key] = centres.centres[name]
        heel = centres.long_origins.get(f"foot_{side}")
        if heel is not None:
            pts["heel"] = heel
        if tips and side in tips:
            pts["tip"] = tips[side]
        feet["right" if side == "r" else "left"] = FootContactPoints(
            "right" if side == "r" else "left", f"foot_{side}", pts)
    return BodyMotion(time, rate, tuple(segs), feet, tuple(notes))


# --------------------------------------------------------------------------- helpers
def canonical_markers(capture: Capture) -> Markers:
    """The capture's markers in canonical axes; unknown lab axes are a
    :class:`CaptureReadError` naming the file."""
    try:
        return capture.canonical_markers()
    except ValueError as exc:
        raise CaptureReadError(capture.metadata.source_path, str(exc).split(": ", 1)[-1]) \
            from None


def prepare_markers(markers: Markers, labels: set[str], max_gap_s: float,
                    cutoff_hz: float | None
                    ) -> tuple[Markers, GapReport, FilterReport | None]:
    """Gaps of the markers named in ``labels`` up to ``max_gap_s`` (s) filled, then the
    markers low-passed at ``cutoff_hz`` (Hz; None: not filtered)."""
    used = tuple(lab for lab in markers.labels if lab in labels)
    filled, report = fill_gaps(markers, max_gap_s, used)
    frep = None
    if cutoff_hz is not None:
        pos, frep = lowpass(filled.positions, filled.rate_hz, cutoff_hz)
        filled = replace(filled, positions=pos)
    return filled, report, frep


def _prepare(markers: Markers, labels: set[str], settings: AnalysisSettings
             ) -> tuple[Markers, GapReport, FilterReport | None]:
    return prepare_markers(markers, labels, settings.max_gap_s, settings.cutoff_hz)


def _load_static(settings: AnalysisSettings) -> Capture | None:
    if settings.static is None:
        return None
    if isinstance(settings.static, Capture):
        return settings.static
    from gaitlab.io import read_capture

    return read_capture(settings.static)


def _limb_lengths(cs: CentreSet) -> dict[str, float]:
    from gaitlab.analysis.calibration import limb_lengths

    return limb_lengths(cs)


def _riding_geometry(subject, cs: CentreSet) -> dict[str, tuple]:
    """Neutral standing geometry, from the stature, for segments no marker shows."""
    g, h = subject.gender, subject.stature_m

    def ref(kind: str) -> float:
        return anth.reference_length_m(kind, g) / anth.reference_stature_m(g) * h

    lt = ref("upper_trunk") + ref("middle_trunk")
    ws = _SHOULDER_WIDTH_PER_STATURE * h
    lua, lfa, lha, lhe = ref("upper_arm"), ref("forearm"), ref("hand"), ref("head_cervicale")
    eye = np.eye(3)
    pw = cs.pelvis_width_m if np.isfinite(cs.pelvis_width_m) else 0.25
    geo = {
        # Dumas et al. (2007) lumbar centre, as in the marker sets
        "lumbar": (np.array([-0.340, 0.049, 0.0]) * pw, eye,
                   {"neck": np.array([0.0, lt, 0.0]),
                    "shoulder_r": np.array([0.0, lt, ws / 2]),
                    "shoulder_l": np.array([0.0, lt, -ws / 2])}),
        "neck": (np.array([0.0, lt, 0.0]), eye, {"head_top": np.array([0.0, lhe, 0.0])}),
    }
    for s, sign in (("r", 1.0), ("l", -1.0)):
        geo[f"shoulder_{s}"] = (np.array([0.0, lt, sign * ws / 2]), eye,
                                {f"elbow_{s}": np.array([0.0, -lua, 0.0])})
        geo[f"elbow_{s}"] = (np.array([0.0, -lua, 0.0]), eye,
                             {f"wrist_{s}": np.array([0.0, -lfa, 0.0])})
        geo[f"wrist_{s}"] = (np.array([0.0, -lfa, 0.0]), eye,
                             {f"hand_end_{s}": np.array([0.0, -lha, 0.0])})
    return geo


def _mot_columns(ja: JointAngles, structure: int) -> list[str]:
    cols = list(OPENSIM_COLUMNS)
    if structure == 38:
        for spec in TOPOLOGY:
            if spec.name in ("knee_r", "knee_l", "ankle_r", "ankle_l", "elbow_r", "elbow_l"):
                cols.extend(spec.coordinates[1:])
    return cols


def _mot_table(result_coords: dict[str, np.ndarray], columns: list[str], n: int
               ) -> tuple[np.ndarray, dict[str, np.ndarray], list[str]]:
    """Rows with the pelvis and both legs defined; other gaps interpolated (and said)."""
    notes: list[str] = []
    table = {c: np.asarray(result_coords.get(c, np.zeros(n)), float) for c in columns}
    # the columns as the rows of one block: one finiteness test for all of them
    block = np.array(list(table.values())).reshape(len(columns), n)
    finite = np.isfinite(block)
    row = {c: i for i, c in enumerate(columns)}
    keep = np.ones(n, bool)
    for c in _REQUIRED_COLUMNS:
        keep &= finite[row[c]]
    if not keep.all():
        notes.append(f"joint_angles.mot: {int((~keep).sum())} of {n} frames left out "
                     "(pelvis or legs not reconstructed there)")
    out = dict(zip(columns, block[:, keep], strict=True))
    for i in np.flatnonzero((keep & ~finite).any(axis=1)):
        c = columns[i]
        v = table[c]
        bad = keep & ~finite[i]
        if bad.any():
            ok = keep & np.isfinite(v)
            idx = np.arange(n)
            if ok.any():
                v = v.copy()
                v[bad] = np.interp(idx[bad], idx[ok], v[ok])
                notes.append(f"joint_angles.mot: {c} interpolated over {int(bad.sum())} "
                             "frames where it is undefined")
            else:
                v = np.zeros(n)
                notes.append(f"joint_angles.mot: {c} undefined throughout, written as 0")
            out[c] = v[keep]
    return keep, out, notes


def _coordinate_derivatives(coords: dict[str, np.ndarray], rate: float
                            ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """First and second time derivatives of every coordinate (per s, per s²), all
    coordinates in one difference per order (column by column, as one call each)."""
    if not coords:
        return {}, {}
    keys = list(coords)
    x = stack([np.asarray(coords[k], dtype=float) for k in keys], axis=1)
    v = derivatives.derivative(x, rate)
    a = derivatives.derivative(v, rate)
    return ({k: np.ascontiguousarray(v[:, i]) for i, k in enumerate(keys)},
            {k: np.ascontiguousarray(a[:, i]) for i, k in enumerate(keys)})


def _lazy_coordinate_derivatives(coords: dict[str, np.ndarray], rate: float
                                 ) -> tuple[LazyMapping, LazyMapping]:
    """:func:`_coordinate_derivatives` as two mappings made (together) when either is
    first read, of the coordinates ``coords`` holds now."""
    coords = dict(coords)  # (a caller's later change of the dict changes nothing here)
    both: list[tuple[dict[str, np.ndarray], dict[str, np.ndarray]]] = []

    def part(i: int) -> dict[str, np.ndarray]:
        if not both:
            both.append(_coordinate_derivatives(coords, rate))
        return both[0][i]

    return LazyMapping(lambda: part(0)), LazyMapping(lambda: part(1))


def _round(d: dict[str, float], k: int = 3) -> dict[str, float]:
    return {key: round(float(v), k) for key, v in d.items()}


def _steps(share: float | None):
    """The analysis' progress fractions with the OpenSim model's step (0.8 to 0.85 of
    the steps written in :func:`analyze`) taking ``share`` of the bar, the steps before
    and after it their own proportions of the rest; None: the fractions as written."""
    if share is None:
        return lambda x: x
    k = (1.0 - share) / 0.95

    def at(x: float) -> float:
        if x <= 0.8:
            return x * k
        return min(1.0, 0.8 * k + share + (x - 0.85) * k)

    return at


def _tasks_note(tasks: IKTasks | None) -> str:
    """The IK task set in the model's assumption line ("" without one)."""
    if tasks is None:
        return ""
    heavy = sum(1 for w in tasks.markers.values() if w not in (0.0, 1.0))
    out = sum(1 for w in tasks.markers.values() if w == 0.0)
    return (f"; weighed by the IK task set {Path(tasks.path).name}: {heavy} marker "
            f"weights other than 1, {out} markers left out, {len(tasks.coordinates)} "
            "coordinate tasks")


def _in_model_joints(model: OsimModel, prepared: Markers, coords: dict[str, np.ndarray],
                     dyn: DynamicsResult, lo: float, hi: float,
                     tasks: IKTasks | None = None
                     ) -> Job[tuple[DynamicsResult, dict[str, Any], str, ModelJoints]]:
    """The dynamics with the generalized forces in the OpenSim ``model``'s joint
    definitions, the record of it (model.json, summary.json), its assumption line and
    the placed model (:class:`~gaitlab.analysis.model_joints.ModelJoints`).
    ``prepared``: the analysis' markers, the model's among them gap-filled and filtered
    with the analysis' own; ``tasks``: the IK task set weighing the inverse kinematics.
    A job: the inverse kinematics' progress mapped onto ``[lo, hi]``."""
    from gaitlab.analysis.model_joints import in_model_joints, model_joints_job

    mj = yield from forward(model_joints_job(model, prepared, coords, tasks), lo, hi)
    gen = in_model_joints(mj, dyn.loads, dyn.generalized)
    gen_m = (None if dyn.generalized_measured is None
             else in_model_joints(mj, dyn.lab.loads, dyn.generalized_measured))
    record = mj.to_dict()
    ik = record["inverse_kinematics"]
    note = (f"joint moments of {', '.join(mj.joints) or 'no joint'} in the joint "
            f"definitions of {Path(model.path).name} ({', '.join(mj.columns)}): the model "
            f"placed on {len(mj.pose.markers)} markers by inverse kinematics (RMS "
            f"{ik['marker_rms_mm']} mm{_tasks_note(tasks)}), gaitlab's joint loads taken "
            "about its joints")
    return replace(dyn, generalized=gen, generalized_measured=gen_m), record, note, mj


# --------------------------------------------------------------------------- the job
def analyze(capture: Capture | str | Path, settings: AnalysisSettings | None = None, *,
            read_s: float | None = None) -> Job[AnalysisResult]:
    """Build the body model, the joint-angle motion and its dynamics (see module doc).

    capture: a :class:`Capture`, or the path of a capture file, then read here (with
    ``settings.grf`` and ``settings.external_loads``) and its reading timed; read_s: how
    long the caller took to read a given capture (for ``timings_s``).
    A generator: yields :class:`~gaitlab.jobs.Progress`, returns an
    :class:`AnalysisResult`.  Raises :class:`ParameterError` for unusable settings,
    :class:`LegsNotReconstructable` when the legs' centres cannot be built,
    :class:`~gaitlab.errors.ModelReadError` for an ``osim_model`` it cannot use (before
    any work).
    """
    settings = (settings or AnalysisSettings()).validate()
    timings: dict[str, float] = {}
    osim = tasks = None
    if settings.osim_model is not None and settings.dynamics:
        from gaitlab.model.opensim_model import read_osim

        osim = read_osim(settings.osim_model)  # a broken model refused before the work
        if settings.ik_tasks is not None:  # and a task set it cannot take
            from gaitlab.model.opensim_tasks import read_ik_tasks

            tasks = read_ik_tasks(settings.ik_tasks).check(osim)
    clock = time_module.perf_counter()
    if isinstance(capture, str | Path):
        yield Progress(0.0, "reading")
        from gaitlab.io import read_capture

        capture = read_capture(capture, grf=settings.grf,
                               external_loads=settings.external_loads)
        timings["read"] = time_module.perf_counter() - clock
    else:
        timings["read"] = float(read_s) if read_s is not None else 0.0
    source = capture.metadata.source_path
    if osim is not None:
        from gaitlab.analysis.model_joints import model_share
    at = _steps(None if osim is None else model_share(osim, capture.markers))
    yield Progress(at(0.02), "markers")
    clock = time_module.perf_counter()
    markers = canonical_markers(capture)
    if osim is not None:  # a capture that cannot place the model: refused before the work
        from gaitlab.model.opensim_ik import check_markers

        check_markers(osim, markers.labels, Path(str(source)).name if source else None)
    cal = settings.calibration
    static_cap = _load_static(settings)
    static_markers = canonical_markers(static_cap) if static_cap is not None else None
    if cal is not None:
        static_markers = cal.markers
    assumptions: list[str] = []

    # Marker set
    extra = static_markers.labels if static_markers is not None else ()
    if settings.markerset:
        ms = load_markerset(settings.markerset)
        how = "given by the user"
        score = ms.score(list(markers.labels) + list(extra))
    else:
        match = choose_markerset(markers.labels, extra)
        ms, how, score = match.markerset, match.how, match.score
    labels_used = set(ms.bind(markers.labels).values())
    t_model = time_module.perf_counter() - clock

    yield Progress(at(0.06), "gaps and filtering")
    clock = time_module.perf_counter()
    if osim is None:
        markers, gaps, frep = _prepare(markers, labels_used, settings)
    else:  # the model's markers filled in the same pass (the report: the marker set's)
        markers, gaps, frep = _prepare(markers, labels_used | set(osim.markers), settings)
        gaps = replace(gaps, gaps=tuple(g for g in gaps.gaps if g.label in labels_used),
                       never_seen=tuple(k for k in gaps.never_seen if k in labels_used))
    for g in gaps.filled:
        assumptions.append(f"gap filled by cubic spline: {g.label} frames {g.start}-"
                           f"{g.stop - 1} ({g.duration_s * 1000:.0f} ms)")
    for g in gaps.unfilled:
        assumptions.append(f"gap left empty: {g.label} frames {g.start}-{g.stop - 1} "
                           f"({g.duration_s:.2f} s, {g.reason})")
    for lab in gaps.never_seen:
        assumptions.append(f"marker {lab} is never seen in the capture")
    # Contact landmarks of the feet are the heel, ankle and toe centres.  (The toe-tip
    # marker was tried as a further one: on subject01_walk1 it delays the detected toe
    # offs by 5-10 ms and worsens the vertical split, so it is not used.)
    tips: dict[str, np.ndarray] = {}
    t_kin = time_module.perf_counter() - clock

    yield Progress(at(0.15), "articular centres")
    clock = time_module.perf_counter()
    static_cs = None
    if static_markers is not None:
        from gaitlab.analysis.calibration import calibration_for

        if cal is None or not cal.fits(ms, settings.max_gap_s, settings.cutoff_hz):
            # Calibrated here: on the static trial read above, or again on the given
            # calibration's markers when it was made for another marker set or settings.
            meta_s = static_cap.metadata if static_cap is not None else None
            cal = calibration_for(
                static_markers, meta_s.source_path if meta_s else cal.source,
                meta_s.sha256 if meta_s else cal.sha256, ms, settings.max_gap_s,
                settings.cutoff_hz)
        static_cs = cal.centres
    cs = compute_centres(ms, markers, reference=static_cs)
    missing = cs.missing_leg_landmarks()
    if missing:
        raise LegsNotReconstructable(source, missing, ms.name)
    # every centre's share of defined frames in one pass (exact: counts of 0s and 1s)
    names_c = list(cs.centres)
    shares = (np.isfinite(stack([cs.centres[k] for k in names_c])).all(axis=2).mean(axis=1)
              if names_c else np.zeros(0))
    for name, frac in zip(names_c, (float(v) for v in shares), strict=True):
        if frac < 1.0:
            assumptions.append(f"centre {name} undefined in {100 * (1 - frac):.0f} % of "
                               "frames (its landmarks are missing there)")
    assumptions.extend(cs.notes)
    for seg, why in supported(cs).items():
        if "fixed joint" not in why:
            assumptions.append(f"{seg} rides rigidly on its parent: {why}")

    yield Progress(at(0.25), "subject")
    subject_notes_at = len(assumptions)
    meta = capture.metadata
    givens = dict(gender=settings.gender, height_m=settings.height_m,
                  mass_kg=settings.mass_kg, file_height_m=meta.height_m,
                  file_mass_kg=meta.mass_kg)
    subject = (cal.subject(**givens) if cal is not None  # resolved once per calibration
               else resolve_subject(_limb_lengths(cs), **givens))
    riding = _riding_geometry(subject, cs)
    t_model += time_module.perf_counter() - clock

    yield Progress(at(0.3), f"joint angles ({settings.dof} dofs)")
    clock = time_module.perf_counter()
    time = markers.time
    ja = reconstruct(cs, settings.dof, static=cal.geometry(settings.dof) if cal else None,
                     riding_geometry=riding, time=time)
    other = 26 if settings.dof == 38 else 38
    report = settings.outputs == "all"
    ja_other = None
    diff: dict[str, float] = {}
    if report:
        yield Progress(at(0.4), f"joint angles ({other} dofs, for comparison)")
        ja_other = reconstruct(cs, other, static=cal.geometry(other) if cal else None,
                               riding_geometry=riding, time=time)
        diff = limb_difference_cm(ja, ja_other)

    yield Progress(at(0.5), "segment inertia and derivatives")
    rots, origins = ja.pose if ja.pose is not None else ja.skeleton.forward_kinematics(ja.q)
    rate = markers.rate_hz
    heel_local = {seg: pts["heel"] for seg, pts in ja.skeleton.end_points.items()
                  if "heel" in pts and np.isfinite(pts["heel"]).all()}
    t_kin += time_module.perf_counter() - clock
    clock = time_module.perf_counter()
    body = build_body_model(ja.skeleton, subject, heel_local)
    t_model += time_module.perf_counter() - clock
    clock = time_module.perf_counter()
    seg_com, seg_v, seg_a, seg_w, seg_dw = segment_derivatives(
        body, rots, origins, rate, settings.cutoff_hz)
    coords = dict(ja.coordinates)
    # the coordinates' derivatives are the result's alone (no file holds them): made
    # when first read
    vel, acc = _lazy_coordinate_derivatives(coords, rate)
    t_kin += time_module.perf_counter() - clock

    # Dynamics: support from the kinematics, the plates' mass, GRF and inverse dynamics.
    dyn = None
    model_use = None
    plate_mass = None
    t_dyn = 0.0
    lab = capture.lab_frame
    if settings.dynamics:
        yield Progress(at(0.6), "support phases and body mass")
        clock = time_module.perf_counter()
        from gaitlab.analysis.dynamics_stage import run_dynamics
        from gaitlab.analysis.mass import mass_from_plates
        from gaitlab.dynamics import detect_support

        def motion(b: BodyModel):
            com_ = {}
            for sm in b.segments:
                com_[sm.name] = seg_com[sm.name]
            return _body_motion(b, time, rate, cs, rots, origins, com_, seg_v, seg_a,
                                seg_w, seg_dw, assumptions, tips)

        plates = capture.canonical_plates() if capture.force_plates else ()
        bm = motion(body)
        support = detect_support(bm)
        # The measured reactions on the feet, for the plates' mass and the lab inverse
        # dynamics alike (they depend on the frames and the feet, not on the masses).
        measured_feet = None
        if plates:
            from gaitlab.dynamics.lab_inverse_dynamics import plates_to_feet

            try:
                measured_feet = plates_to_feet(bm, plates)
            except ParameterError:
                measured_feet = None  # said by the mass attempts and the lab dynamics
        if settings.mass_kg is None and plates:
            plate_mass = mass_from_plates(bm, support, plates, measured_feet)
            if plate_mass.mass_kg is not None:
                reason = plate_mass.estimate.reason
                was = subject
                subject = replace(
                    subject, mass_kg=float(plate_mass.mass_kg),
                    mass_source=f"plates: {reason}",
                    notes=tuple(n for n in subject.notes if not n.startswith("mass estimated")))
                assumptions.append(f"mass measured by the plates: {subject.mass_kg:.1f} kg "
                                   f"({reason})")
                if was.mass_source == "file":
                    assumptions.append(f"the file's mass {was.mass_kg:.1f} kg is not used: "
                                       "the plates measure the subject")
                body = build_body_model(ja.skeleton, subject, heel_local)
                bm = motion(body)
        yield Progress(at(0.7), "ground reactions and inverse dynamics")
        dyn = run_dynamics(bm, support, ja.skeleton, ja.q, rots, plates,
                           distribution=settings.distribution,
                           plate_cutoff_hz=settings.plate_cutoff_hz,
                           measured_feet=(measured_feet if settings.plate_cutoff_hz is None
                                          else None), report=report)
        if osim is not None:
            yield Progress(at(0.8), "the OpenSim model's joints")
            model_use = yield from _in_model_joints(osim, markers, coords,
                                                    dyn, at(0.8), at(0.85), tasks)
            dyn = model_use[0]
            assumptions.append(model_use[2])
        t_dyn = time_module.perf_counter() - clock
    assumptions[subject_notes_at:subject_notes_at] = list(subject.notes)
    timings["model"] = t_model
    timings["kinematics"] = t_kin
    timings["dynamics"] = t_dyn

    # OpenSim's ground: x forwards, y up, z right (for a Y-up, X-forward lab such as the
    # OpenSim examples' this is the file's own axes).
    ground_in_original = lab.to_original(OPENSIM_GROUND.T)  # rows: ground axes, file axes
    columns = _mot_columns(ja, settings.dof)
    keep, table, mot_notes = _mot_table(coords, columns, len(time))
    assumptions.extend(mot_notes)
    assumptions.extend(n for n in body.notes if n not in assumptions)

    def record() -> dict[str, Any]:
        """model.json's record (read when it is built: every value it takes is final)."""
        err = ja.error_cm()
        err_max = ja.error_max_cm()
        leg_diff = [v for k, v in diff.items()
                    if k.split("_")[0] in ("thigh", "shank", "foot")]
        doc: dict[str, Any] = {
            "gaitlab_version": __version__,
            "input": {
                "path": source, "sha256": meta.sha256, "format": meta.file_format,
                "frames": int(len(time)), "rate_hz": rate,
                "lab_frame": {"vertical": lab.vertical_axis, "progression": lab.progression_axis,
                              "treadmill": lab.treadmill, "method": lab.method},
                "static": (cal.source if cal is not None else None),
                "grf": (None if settings.grf is None else str(settings.grf)),
            },
            "settings": settings.to_dict(),
            "markerset": {**ms.to_dict(), "how_chosen": how, "score": round(score, 3),
                          "bound": ms.bind(capture.markers.labels)},
            "centres": dict(cs.methods),
            "missing_centres": {k: list(v) for k, v in cs.missing.items()},
            "calibrated_landmarks": dict(cs.calibrated),
            "subject": subject.to_dict(),
            "total_segment_mass_kg": round(body.total_segment_mass_kg, 4),
            "segments": segment_dicts(body.segments),
            "skeleton": ja.skeleton.to_dict(),
            "axial_rotation": {k: v for k, v in ja.frames.axial.items()},
            "reconstruction_error_cm": _round(err),
            "reconstruction_error_max_cm": _round(err_max),
            "structure_comparison": None if ja_other is None else {
                "structures": [settings.dof, other],
                "per_limb_difference_cm": _round(diff),
                "mean_difference_cm": round(float(np.mean(list(diff.values()))), 3)
                if diff else None,
                "mean_leg_difference_cm": round(float(np.mean(leg_diff)), 3) if leg_diff
                else None,
                "other_reconstruction_error_cm": _round(ja_other.error_cm()),
            },
            "filter": (None if frep is None else {"description": frep.describe(),
                                                   "cutoff_hz": frep.cutoff_hz,
                                                   "order": frep.order}),
            "gaps": [g.to_dict() for g in gaps.gaps],
            "assumptions": assumptions,
            "notes": list(ja.notes),
            "motion_file": {
                "file": "joint_angles.mot", "in_degrees": True, "columns": columns,
                "rows": int(keep.sum()), "frames_left_out": int((~keep).sum()),
                "ground": "OpenSim ground: x forwards, y up, z right; origin the lab's",
                "ground_axes_in_file_axes": np.round(ground_in_original, 6).tolist(),
            },
        }
        if model_use is not None:
            doc["osim_model"] = model_use[1]
        return doc

    # outputs="motion" does not write model.json: its record (~0.7 ms: the skeleton's
    # and segments' dictionaries, the reconstruction errors) is built only when read
    model: Mapping[str, Any] = record() if report else LazyMapping(record)
    files: dict[str, str] = {}
    summary: dict[str, Any] = {}
    if settings.out_dir is not None:
        yield Progress(at(0.85), "writing")
        clock = time_module.perf_counter()
        out = Path(settings.out_dir)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ParameterError("out", str(out), f"a writable folder ({exc.strerror})") \
                from None
        # The files are synced and renamed into place together (one folder sync).
        with atomic_batch():
            mot = write_motion(
                out / "joint_angles.mot", time[keep], table, name="joint_angles",
                comments=[f"gaitlab {__version__} joint angles of {Path(source).name}",
                          f"structure {settings.dof} dofs, marker set {ms.name}",
                          "Units are S.I. units (second, meters, Newtons, ...)",
                          "Angles are in degrees."])
            files["joint_angles.mot"] = str(mot)
            if model_use is not None:  # the model's own coordinates, as OpenSim's IK
                from gaitlab.analysis.model_ik import FILE, ik_motion

                placed, ik_table = ik_motion(model_use[3], coords)
                files[FILE] = str(write_motion(
                    out / FILE, time[placed], ik_table, name="Coordinates",
                    comments=[f"gaitlab {__version__} inverse kinematics of "
                              f"{Path(model_use[3].model.path).name} on "
                              f"{Path(source).name}",
                              "Units are S.I. units (second, meters, Newtons, ...)",
                              "Angles are in degrees."]))
            if report:
                atomic_write_text(out / "model.json", json_document(model) + "\n")
                files["model.json"] = str(out / "model.json")
            if dyn is not None:
                from gaitlab.analysis.report import write_dynamics_files

                files.update(write_dynamics_files(out, dyn, time, keep, lab, columns, source,
                                                  settings, assumptions,
                                                  generalized_only=not report))
        timings["write"] = time_module.perf_counter() - clock
    if dyn is not None and report:
        from gaitlab.analysis.report import dynamics_summary

        summary = dynamics_summary(dyn, subject, plate_mass, settings, source, timings,
                                   keep, files)
        if model_use is not None:
            from gaitlab.analysis.model_ik import marker_error_record

            summary["osim_model"] = model_use[1]
            summary["model_ik"] = {"file": "model_ik.mot" if settings.out_dir is not None
                                   else None,
                                   "marker_error": marker_error_record(model_use[3].pose,
                                                                       time)}
        if settings.out_dir is not None:
            summary["files"] = sorted(set(summary["files"]) | {"summary.json"})
            atomic_write_text(Path(settings.out_dir) / "summary.json",
                              json_document(summary) + "\n")
            files["summary.json"] = str(Path(settings.out_dir) / "summary.json")
    yield Progress(1.0, "done")
    return AnalysisResult(
        source=source, time=time, rate_hz=rate, settings=settings, markerset=ms,
        centres=cs, angles=ja, other_angles=ja_other, body=body, gaps=gaps, filter=frep,
        coordinates=coords, velocities=vel, accelerations=acc, segment_rotation=rots,
        segment_origin=origins, segment_com=seg_com, segment_com_velocity=seg_v,
        segment_com_acceleration=seg_a, segment_angular_velocity=seg_w,
        segment_angular_acceleration=seg_dw, assumptions=tuple(assumptions), model=model,
        files=files, dynamics=dyn, summary=summary, timings_s=timings, keep=keep,
        lab_frame=lab, foot_tips=tips)


