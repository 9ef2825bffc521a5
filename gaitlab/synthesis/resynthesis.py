"""Whole-body resynthesis: an analysed trial walked again by forward dynamics in MuJoCo.

The method's section 7 ends with preliminary resyntheses of independent limbs; gaitlab
resynthesises the whole body walking on the ground and says how much help it needed.
:func:`resynthesize_motion` (in memory) and :func:`resynthesize` (a project trial to a
new ``resynthesized`` trial) are jobs yielding :class:`~gaitlab.jobs.Progress`:

1. the source's analysis: joint angles, body model, and its ground reaction (the plates
   when it has them, else gaitlab's estimate from kinematics);
2. the reference (:mod:`gaitlab.synthesis.reference`): over ground, stance feet
   re-planted, contact spheres calibrated;
3. the target character: the source scaled (``scale``) to ``target_mass_kg``
   (:func:`gaitlab.synthesis.mujoco_model.scale_character`), its MuJoCo model;
4. the feedforward: MuJoCo's inverse dynamics of the source with the floor's forces at
   the sole spheres chosen to balance the root, regularised towards its ground reaction
   (:func:`gaitlab.synthesis.whole_body.contact_feedforward`), normalised (per kg, or
   dimensionless) and multiplied back for the target;
5. the simulation (:mod:`gaitlab.synthesis.simulation`) over ``cycles`` gait cycles,
   with whole-body inverse-dynamics control (:mod:`gaitlab.synthesis.whole_body`) and no
   root assist; a run that falls is repeated with a root assist, weakest first
   (:data:`ASSIST_ESCALATION`), every run listed in the report's ``attempts``;
6. the result: the simulated motion as a capture (virtual markers at the source's marker
   positions, the contact forces as virtual plates of type 0, the joint angles in the
   metadata), and a :class:`ResynthesisReport`: tracking errors against the source,
   feedback share, root assist, contact GRF against the source's, the round trip through
   gaitlab's own inverse dynamics and GRF estimate, and gaitlab's analysis of the new
   trial.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from gaitlab.capture.model import Capture, CaptureMetadata, ForcePlate, LabFrame, Markers
from gaitlab.errors import ParameterError, PhysicsError
from gaitlab.jobs import Job, Progress
from gaitlab.json_ready import json_ready
from gaitlab.synthesis.controller import (
    ControllerSettings,
    Feedforward,
    ReferenceSamples,
    TrackingController,
    feedforward,
    sample_reference,
)
from gaitlab.synthesis.mujoco_model import (
    ContactSettings,
    MjCharacter,
    build_mujoco_model,
    scale_character,
)
from gaitlab.synthesis.normalisation import GRAVITY_M_S2, Morphology
from gaitlab.synthesis.reference import (
    GroundReactionSeries,
    ReferenceMotion,
    ReferenceSettings,
    prepare_reference,
)
from gaitlab.synthesis.simulation import SimulationResult, SimulationSettings, simulate

__all__ = [
    "ResynthesisSettings",
    "ResynthesisReport",
    "Resynthesis",
    "source_ground_reaction",
    "gait_cycle_s",
    "resynthesize_motion",
    "resynthesize",
    "default_controller",
    "momentum_plan_controller",
    "pd_controller",
    "BALANCE",
    "with_balance",
    "ASSIST_ESCALATION",
    "body_motion_of",
    "applied_torques",
    "leg_length",
]

SIDES = ("right", "left")
#: Low-pass cutoff (Hz) applied alike to simulated and source GRF before comparing them:
#: the source's GRF file is filtered, a rigid-sphere contact has impact spikes above it.
GRF_COMPARE_CUTOFF_HZ = 15.0
#: Cutoff (Hz) of the round trip's comparison of applied and recomputed torques.
ROUND_TRIP_CUTOFF_HZ = 50.0


def default_controller() -> ControllerSettings:
    """The controller gaitlab resynthesises with unless told otherwise: whole-body
    inverse dynamics with the floor balancing the root
    (:mod:`gaitlab.synthesis.whole_body`), no root assist (a run that falls is repeated
    with the weakest assist of :data:`ASSIST_ESCALATION` that keeps it up, reported).

    The gains were chosen by a random search on ``subject01_walk1`` (two cycles, three
    characters: the source, x0.9 at 55 kg and the sample's character 2), keeping the
    setting with which all three walk without any assist; the simulation is sensitive
    to them (many neighbouring settings fall), which is why a fall is retried."""
    return ControllerSettings(
        mode="whole_body", balance_interval=1, joint_frequency_hz=4.7,
        root_frequency_hz=4.0447, damping_ratio=1.0, actuator_gain=0.0,
        contact_margin_m=0.0, root_weight=1.8036, min_tracking_weight=0.4586,
        contact_weight=244.0413, force_weight=0.0, sphere_ridge=0.1305,
        swing_contact_ridge=0.1305, swing_contact_weight=1.0, contact_damping=26.963,
        release_load_fraction=0.25, separation_speed_m_s=0.0386,
        assist_stiffness=0.0, assist_damping=0.0, assist_rot_stiffness=0.0,
        assist_rot_damping=0.0)


def momentum_plan_controller() -> ControllerSettings:
    """The default controller with the opt-in momentum plan of round 4
    (``docs/findings/resynthesis.md``; :mod:`gaitlab.synthesis.momentum_mpc`): every
    5 steps (10 ms) the sole spheres' forces planned over the next 0.3 s (20 ms knots)
    for the reference's centre of mass (2 Hz) and angular momentum with the pelvis'
    orientation (1 Hz), the whole-body solve pulled towards the plan's first knot, and a
    sphere the solve leaves unloaded let go where the reference lifts it (5 mm), so that
    the foot rolls.  Meant for the centre-of-mass-holding reference (:data:`BALANCE`).

    On ``subject01_walk1`` (two cycles, no assist) it lowers the feedback share from
    0.40 to 0.32 and raises the contact GRF's r against the plates from 0.69 to 0.88 for
    the same character (x0.9 / 55 kg: 0.42 to 0.32, 0.70 to 0.86), with joints 2.8 deg
    against 1.7 (the reference's own re-planting) -- and runs at ~1.3x real time
    instead of ~22x."""
    return replace(default_controller(), mpc_horizon_s=0.3, mpc_dt_s=0.02,
                   mpc_interval=5, mpc_com_frequency_hz=2.0, mpc_angular_weight=1.0,
                   mpc_weight=0.5, mpc_ridge=0.1, mpc_orientation_hz=1.0,
                   release_unloaded=True, release_reference_m=0.005)


#: Root-assist gains (stiffness N/m per kg, damping N·s/m per kg, rotational stiffness x
#: m g l per rad, rotational damping x m g l per rad/s) tried in turn, weakest first,
#: when a whole-body resynthesis falls (the last resort, reported in ``attempts``).
ASSIST_ESCALATION = ((20.0, 5.0, 0.2, 0.02), (50.0, 10.0, 0.5, 0.05),
                     (100.0, 15.0, 1.0, 0.1), (200.0, 20.0, 2.0, 0.1),
                     (400.0, 30.0, 3.0, 0.1))


def _escalated(c: ControllerSettings, gains) -> ControllerSettings:
    ka, da, kr, dr = gains
    return replace(c, assist_stiffness=ka, assist_damping=da, assist_rot_stiffness=kr,
                   assist_rot_damping=dr)


def pd_controller() -> ControllerSettings:
    """The earlier joint-PD controller (feedforward + joint PD + root assist)."""
    return ControllerSettings(
        joint_stiffness=1.0, damping_time_s=0.05, arm_frequency_hz=4.0,
        com_stiffness=0.0, com_damping=0.0, pelvis_stiffness=0.0, pelvis_damping=0.0,
        assist_stiffness=400.0, assist_damping=8.0, assist_rot_stiffness=3.0,
        assist_rot_damping=0.1, assist_residual=True, balance_interval=4,
        early_contact_gain=0.2)


@dataclass(frozen=True)
class ResynthesisSettings:
    """Everything a resynthesis is made with (all of it is stored with the new trial).

    target_mass_kg: the target character's mass (None: the source's); scale: its size
    relative to the source (0.5-2.0); cycles: gait cycles to simulate (from the first
    frame, or ``start_s``); timestep_s: MuJoCo's step; record_rate_hz: frame rate of the
    new trial's markers (None: the source's); contact / reference / controller /
    simulation: the parts' own settings; escalate_assist: a whole-body resynthesis that
    falls is run again with a stronger root assist (:data:`ASSIST_ESCALATION`; the
    report's ``attempts`` and notes say so).
    """

    target_mass_kg: float | None = None
    scale: float = 1.0
    cycles: int = 2
    start_s: float | None = None
    timestep_s: float = 0.002
    record_rate_hz: float | None = None
    contact: ContactSettings = field(default_factory=lambda: ContactSettings(timeconst_s=0.02))
    reference: ReferenceSettings = field(default_factory=ReferenceSettings)
    controller: ControllerSettings = field(default_factory=default_controller)
    simulation: SimulationSettings = field(default_factory=SimulationSettings)
    escalate_assist: bool = True

    def validate(self) -> ResynthesisSettings:
        if self.target_mass_kg is not None and not (np.isfinite(self.target_mass_kg)
                                                    and 10 <= self.target_mass_kg <= 300):
            raise ParameterError("target mass", self.target_mass_kg,
                                 "a body mass between 10 and 300 kg")
        if not (np.isfinite(self.scale) and 0.5 <= self.scale <= 2.0):
            raise ParameterError("scale", self.scale, "a global scale between 0.5 and 2.0")
        if not (isinstance(self.cycles, int) and 1 <= self.cycles <= 20):
            raise ParameterError("cycles", self.cycles, "a whole number of gait cycles, 1-20")
        if not (np.isfinite(self.timestep_s) and 2e-4 <= self.timestep_s <= 0.004):
            raise ParameterError("timestep", self.timestep_s, "a step between 0.2 and 4 ms")
        self.contact.validate()
        self.reference.validate()
        self.controller.validate()
        self.simulation.validate()
        return self

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


#: The balance strategies a resynthesis can use, by name: the reference it tracks and the
#: controller that tracks it.  ``whole-body`` (the default): the weighted whole-body
#: solve on the re-planted source; ``momentum-plan``: the momentum plan of
#: :func:`momentum_plan_controller` on a reference holding the source's centre of mass
#: (``ReferenceSettings.com_weight`` 3), slower but with less feedback and a contact GRF
#: closer to the plates.
BALANCE: dict[str, tuple[ReferenceSettings, Callable[[], ControllerSettings]]] = {
    "whole-body": (ReferenceSettings(), default_controller),
    "momentum-plan": (ReferenceSettings(com_weight=3.0), momentum_plan_controller),
}


def with_balance(settings: ResynthesisSettings, balance: str) -> ResynthesisSettings:
    """``settings`` with the reference and controller of the named strategy
    (:data:`BALANCE`); the rest (target, cycles, contact, step) kept."""
    if balance not in BALANCE:
        raise ParameterError("balance", balance, f"one of {', '.join(BALANCE)}")
    reference, controller = BALANCE[balance]
    return replace(settings, reference=reference, controller=controller())



# --------------------------------------------------------------------------- inputs
def source_ground_reaction(result) -> tuple[dict[str, GroundReactionSeries], str, float]:
    """The source's ground reaction per foot at its frames, where it comes from, and the
    floor height (m): the plates (lab inverse dynamics) when the analysis has them, else
    gaitlab's estimate from kinematics."""
    dyn = getattr(result, "dynamics", None)
    if dyn is None:
        from gaitlab.dynamics import detect_support, estimate_grf

        body = result.body_motion()
        support = detect_support(body)
        est = estimate_grf(body, support)
        feet, source, floor = est.feet, "estimated", float(support.floor_z)
    elif dyn.lab is not None:
        feet, source, floor = dyn.lab.grf, "plates", float("nan")
        zs = [np.nanmedian(g.cop[:, 2]) for g in feet.values()
              if np.isfinite(g.cop[:, 2]).any()]
        floor = float(np.median(zs)) if zs else float(dyn.support.floor_z)
    else:
        feet, source, floor = dyn.estimate.feet, "estimated", float(dyn.support.floor_z)
    out = {}
    for s in SIDES:
        g = feet[s]
        f = np.nan_to_num(np.asarray(g.force, float))
        cop = np.asarray(g.cop, float).copy()
        fm = np.nan_to_num(np.asarray(g.free_moment, float))
        side_source = source
        if source == "plates" and _fill_off_plate_steps(dyn, s, f, cop, fm):
            side_source = "plates+estimated"
        cop[f[:, 2] <= 1.0] = np.nan
        out[s] = GroundReactionSeries(s, f, cop, fm, side_source)
    return out, source, floor


#: A foot's contact phase whose plate force never exceeds this (N) was off the plates.
OFF_PLATE_N = 20.0


def _fill_off_plate_steps(dyn, side: str, force: np.ndarray, cop: np.ndarray,
                          free_moment: np.ndarray) -> bool:
    """Fill, in place, the steps the plates did not see with gaitlab's estimate.

    A capture has plates under a few steps only: for the others the plates read zero
    while the foot stands on the floor, and a resynthesis that took that zero as the
    reference would plan a standing foot as a swinging one (the sample project's
    trials).  Each contact phase of ``side`` (kinematic support detection) whose plate
    force stays below :data:`OFF_PLATE_N` takes the estimate from kinematics; the
    steps on a plate keep their measurement.  Returns whether any step was filled."""
    support = getattr(dyn, "support", None)
    est = getattr(dyn, "estimate", None)
    if support is None or est is None or side not in support.contact:
        return False
    on = np.asarray(support.contact[side], bool)
    if on.shape[0] != force.shape[0]:
        return False
    e = est.feet[side]
    ef = np.nan_to_num(np.asarray(e.force, float))
    ecop = np.asarray(e.cop, float)
    efm = np.nan_to_num(np.asarray(e.free_moment, float))
    edges = np.diff(np.concatenate([[0], on.astype(int), [0]]))
    filled = False
    for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):
        if force[a:b, 2].max(initial=0.0) < OFF_PLATE_N:
            force[a:b] = ef[a:b]
            cop[a:b] = ecop[a:b]
            free_moment[a:b] = efm[a:b]
            filled = True
    return filled


def gait_cycle_s(ref: ReferenceMotion) -> float:
    """Mean duration (s) of a gait cycle: between two heel strikes of the same foot."""
    periods = []
    for s in SIDES:
        st = ref.stance[s]
        strikes = np.flatnonzero(np.diff(st.astype(int)) == 1) + 1
        periods.extend(np.diff(ref.time[strikes]).tolist())
    if not periods:
        raise ParameterError("cycles", "gait cycle", "a trial with two heel strikes of one "
                             "foot (a whole gait cycle)")
    return float(np.mean(periods))


def leg_length(skeleton, q: np.ndarray, floor_z: float) -> float:
    """Hip centre height above the floor in the source's mean standing posture (m)."""
    rots, origins = skeleton.forward_kinematics(q[:1] * 0 + np.median(q, axis=0))
    hips = [origins[s] for s in ("thigh_r", "thigh_l")]
    return float(np.mean([h[0, 2] for h in hips]) - floor_z)


def _marker_attachments(result, capture: Capture) -> dict[str, tuple[str, np.ndarray]]:
    """Each marker's segment and its mean position in that segment's axes: the segment
    in which it moves least (the rigid-body assumption of virtual markers).

    The markers are the analysis' landmarks -- the capture's markers and those a static
    trial calibrated (medial knee and ankle markers...), under their capture labels -- so
    that the new trial can be analysed without a static trial.
    """
    cs = result.centres
    rot, org = result.segment_rotation, result.segment_origin
    n = next(iter(rot.values())).shape[0]
    out = {}
    for lm, traj in cs.landmarks.items():
        if lm.endswith("_FLAT"):
            continue
        aliases = result.markerset.landmarks.get(lm) or (lm,)
        label = cs.bound.get(lm, aliases[0] if isinstance(aliases, list | tuple) else lm)
        p = np.asarray(traj, float)[:n]
        ok = np.isfinite(p).all(axis=1)
        if ok.sum() < 3:
            continue
        best = None
        for seg in rot:
            r, o = rot[seg][:n][ok], org[seg][:n][ok]
            if not (np.isfinite(r).all() and np.isfinite(o).all()):
                continue
            loc = np.einsum("nji,nj->ni", r, p[ok] - o)
            spread = float(np.sum(np.var(loc, axis=0)))
            if best is None or spread < best[0]:
                best = (spread, seg, loc.mean(axis=0))
        if best is not None and label not in out:
            out[label] = (best[1], best[2])
    return out


# --------------------------------------------------------------------------- report
@dataclass(frozen=True)
class ResynthesisReport:
    """The numbers a resynthesis is judged by (see :meth:`to_dict` for units)."""

    duration_s: float
    cycles: int
    source_mass_kg: float
    target_mass_kg: float
    scale: float
    joint_rmse_deg: float
    joint_rmse_vs_reference_deg: float
    joint_rmse_per_coordinate_deg: dict
    pelvis_error_cm_rms: float
    pelvis_error_cm_max: float
    feedback_share: float
    assist_force_rms_pct_bw: float
    assist_torque_rms_nm: float
    assist_torque_rms_pct_bwl: float
    grf_source: str
    grf_vertical_r: float
    grf_vertical_rmse_n_per_kg: float
    grf_horizontal_rmse_n_per_kg: float
    grf_per_foot: dict
    round_trip: dict
    grf_estimate_vs_contact: dict
    reference: dict
    realtime_factor: float
    clipped_cop_frames: int
    analysis: dict = field(default_factory=dict)
    notes: tuple = ()
    #: ``whole_body`` (inverse dynamics with contact forces) or ``pd`` (joint PD).
    controller_mode: str = "pd"
    #: RMS root force (% source body weight) the feedforward's contact forces could not
    #: provide (not applied; with ``pd``: the residual of the measured GRF).
    feedforward_root_residual_pct_bw: float = float("nan")
    #: each simulation run: its assist stiffness and when it fell (None: it did not).
    attempts: tuple = ()

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["notes"] = list(self.notes)
        return _jsonable(d)


def _jsonable(obj: Any) -> Any:
    """The report's JSON: :func:`~gaitlab.json_ready.json_ready`, six decimals."""
    return json_ready(obj, digits=6)


def _lowpass(x: np.ndarray, rate: float, cutoff: float) -> np.ndarray:
    from scipy.signal import butter, filtfilt

    if x.shape[0] < 20 or cutoff >= 0.45 * rate:
        return x
    b, a = butter(4, cutoff / (0.5 * rate))
    return filtfilt(b, a, x, axis=0)


def _r(x: np.ndarray, y: np.ndarray) -> float:
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3 or np.std(x[ok]) == 0 or np.std(y[ok]) == 0:
        return float("nan")
    return float(np.corrcoef(x[ok], y[ok])[0, 1])


def _rmse(x: np.ndarray, y: np.ndarray) -> float:
    d = np.asarray(x) - np.asarray(y)
    d = d[np.isfinite(d)]
    return float(np.sqrt(np.mean(d ** 2))) if d.size else float("nan")


# --------------------------------------------------------------------------- result
@dataclass(frozen=True, eq=False)
class Resynthesis:
    """A finished resynthesis: the simulation, its capture and report, and what made it."""

    settings: ResynthesisSettings
    character: MjCharacter
    reference: ReferenceMotion
    samples: ReferenceSamples
    feedforward: Feedforward
    simulation: SimulationResult
    capture: Capture
    report: ResynthesisReport
    q: np.ndarray

    def parameters(self, parent_name: str | None = None) -> dict[str, Any]:
        """Everything needed to redo it: settings, target morphology, source."""
        body = self.character.body
        return _jsonable({
            "method": "resynthesis",
            "parent": parent_name,
            "target": {"mass_kg": body.mass_kg, "scale": self.settings.scale,
                       "stature_m": body.subject.stature_m,
                       "structure": self.character.skeleton.structure},
            "settings": self.settings.to_dict(),
        })


def body_motion_of(ch: MjCharacter, q: np.ndarray, rate: float, t0: float = 0.0):
    """gaitlab's :class:`~gaitlab.dynamics.body_motion.BodyMotion` of skeleton coordinates
    ``q (n, ndof)`` sampled at ``rate``: segment kinematics by the skeleton's forward
    kinematics and gaitlab's own derivatives (:mod:`gaitlab.kinematics.derivatives`), the
    feet's heel, toe and ankle points as contact landmarks."""
    from gaitlab.dynamics.body_motion import BodyMotion, FootContactPoints, SegmentMotion
    from gaitlab.kinematics import derivatives
    from gaitlab.model.skeleton import TOPOLOGY

    skel, body = ch.skeleton, ch.body
    rots, origins = skel.forward_kinematics(q)
    segs = []
    for sm in body.segments:
        c = origins[sm.name] + np.einsum("nij,j->ni", rots[sm.name], sm.com_local)
        v, a = derivatives.velocity_acceleration(c, rate)
        w = derivatives.angular_velocity(rots[sm.name], rate)
        j = next((t for t in TOPOLOGY if t.child == sm.name), None)
        segs.append(SegmentMotion(
            name=sm.name, parent=sm.parent, kind=sm.kind, mass_kg=sm.mass_kg,
            inertia_local=sm.inertia_local, rotation=rots[sm.name], com=c, com_velocity=v,
            com_acceleration=a, angular_velocity=w,
            angular_acceleration=derivatives.derivative(w, rate),
            joint_name=j.name if j else None, joint_centre=origins[sm.name]))
    feet = {}
    for side in SIDES:
        seg = f"foot_{side[0]}"
        pts = {"ankle": origins[seg]}
        for key, local in skel.end_points.get(seg, {}).items():
            name = "toe" if key.startswith("toe") else key
            if name in ("toe", "heel"):
                pts[name] = origins[seg] + np.einsum("nij,j->ni", rots[seg], local)
        feet[side] = FootContactPoints(side, seg, pts)
    time = t0 + np.arange(q.shape[0]) / rate
    return BodyMotion(time, rate, tuple(segs), feet, ("resynthesised motion",))


def applied_torques(ch: MjCharacter, sim: SimulationResult) -> np.ndarray:
    """The torques each step applied ``(n, nu)``: the actuator force with its damping at
    the end-of-step velocity (what ``implicitfast`` integrates), N·m."""
    qv = sim.qvel[:, ch.dof_index]
    dv = np.diff(qv, axis=0, prepend=qv[:1])
    return sim.torque - sim.damping * dv


def _round_trip(ch: MjCharacter, sim: SimulationResult, q: np.ndarray, rate: float
                ) -> tuple[dict, dict]:
    """gaitlab's inverse dynamics and GRF estimate of the simulated motion.

    Step ``k`` starts from the state recorded after step ``k - 1``: its torques and
    contact forces belong to that frame (``q[k - 1]``).
    """
    from gaitlab.analysis.generalized_forces import dof_axes
    from gaitlab.dynamics import detect_support, estimate_grf, inverse_dynamics
    from gaitlab.dynamics.wrench import GroundReaction

    qf = q[:-1]
    applied = applied_torques(ch, sim)[1:]
    bm = body_motion_of(ch, qf, rate, float(sim.time[0]))
    grf = {}
    for s in SIDES:
        grf[s] = GroundReaction.from_wrench(s, f"foot_{s[0]}", sim.contact_force[s][1:],
                                            sim.contact_moment[s][1:], np.zeros(3),
                                            ch.floor_z)
    loads = inverse_dynamics(bm, grf)
    axes = dof_axes(ch.skeleton, qf)
    gen = np.zeros_like(applied)
    for k, c in enumerate(ch.coordinates):
        gen[:, k] = np.einsum("ni,ni->n", loads.joints[c.split(".")[0]].torque, axes[c])
    inner = slice(5, qf.shape[0] - 5)  # the ends have one-sided differences
    err = gen[inner] - applied[inner]
    rms_applied = float(np.sqrt(np.mean(applied[inner] ** 2)))
    assist = sim.assist[1:]
    # the same comparison within the motion's bandwidth: both low-passed alike (the
    # per-step jitter of a 1-2 ms integration is not what a 5-point derivative sees)
    a_f = _lowpass(applied, rate, ROUND_TRIP_CUTOFF_HZ)[inner]
    g_f = _lowpass(gen, rate, ROUND_TRIP_CUTOFF_HZ)[inner]
    rt = {
        "torque_error_pct_of_rms": 100 * float(np.sqrt(np.mean(err ** 2))) / rms_applied,
        "torque_error_pct_of_rms_filtered": 100 * float(np.sqrt(np.mean((g_f - a_f) ** 2)))
        / float(np.sqrt(np.mean(a_f ** 2))),
        "filter_hz": ROUND_TRIP_CUTOFF_HZ,
        "torque_r": _r(gen[inner].ravel(), applied[inner].ravel()),
        "residual_force_rms_n": float(np.sqrt(np.mean(np.sum(
            loads.residual_force[inner] ** 2, axis=1)))),
        "assist_force_rms_n": float(np.sqrt(np.mean(np.sum(assist[inner, :3] ** 2,
                                                           axis=1)))),
        "residual_vs_assist_force_rmse_n": _rmse(loads.residual_force[inner],
                                                 assist[inner, :3]),
        "residual_vs_assist_force_rmse_n_filtered": _rmse(
            _lowpass(loads.residual_force, rate, ROUND_TRIP_CUTOFF_HZ)[inner],
            _lowpass(assist[:, :3], rate, ROUND_TRIP_CUTOFF_HZ)[inner]),
    }
    support = detect_support(bm)
    est = estimate_grf(bm, support)
    mass = ch.body.mass_kg
    tot_c = sum(grf[s].force for s in SIDES)
    tot_e = sum(np.nan_to_num(est.feet[s].force) for s in SIDES)
    fz_c = _lowpass(tot_c[:, 2], rate, GRF_COMPARE_CUTOFF_HZ)[inner]
    fz_e = _lowpass(tot_e[:, 2], rate, GRF_COMPARE_CUTOFF_HZ)[inner]
    per_foot = {}
    for s in SIDES:
        a = _lowpass(np.nan_to_num(est.feet[s].force[:, 2]), rate, GRF_COMPARE_CUTOFF_HZ)
        b = _lowpass(grf[s].force[:, 2], rate, GRF_COMPARE_CUTOFF_HZ)
        per_foot[s] = {"vertical_r": _r(a[inner], b[inner]),
                       "vertical_rmse_n_per_kg": _rmse(a[inner], b[inner]) / mass}
    # the estimate is the external force the motion needs: contact plus any root assist
    fz_ca = _lowpass(tot_c[:, 2] + sim.assist[1:, 2], rate, GRF_COMPARE_CUTOFF_HZ)[inner]
    ge = {"total_vertical_r": _r(fz_e, fz_c),
          "total_vertical_rmse_n_per_kg": _rmse(fz_e, fz_c) / mass,
          "total_vertical_r_vs_contact_plus_assist": _r(fz_e, fz_ca),
          "total_vertical_rmse_vs_contact_plus_assist_n_per_kg": _rmse(fz_e, fz_ca) / mass,
          "per_foot": per_foot, "strategy": est.strategy,
          "support_detected_fraction": {s: float(support.contact[s].mean()) for s in SIDES}}
    return rt, ge


def _virtual_capture(source: Capture, result, ch: MjCharacter, sim: SimulationResult,
                     q: np.ndarray, rate_out: float, scale: float, settings, ref
                     ) -> Capture:
    """The simulated motion as a capture in the source's lab axes (virtual markers and
    plates of type 0), its joint angles in the metadata."""
    from gaitlab.kinematics.joint_angles import opensim_coordinates

    lab = source.lab_frame
    h = sim.timestep_s
    step = max(1, int(round(1.0 / (rate_out * h))))
    idx = np.arange(step - 1, sim.n_steps, step)
    qs = q[idx]
    rots, origins = ch.skeleton.forward_kinematics(qs)
    attach = _marker_attachments(result, source)
    labels = tuple(attach)
    pos = np.full((idx.size, len(labels), 3), np.nan)
    for j, lab_name in enumerate(labels):
        seg, loc = attach[lab_name]
        pos[:, j] = origins[seg] + np.einsum("nij,j->ni", rots[seg], loc * scale)
    markers = Markers(lab.to_original(pos), labels, labels, 1.0 / (step * h),
                      float(sim.time[idx[0]]))
    plates = []
    prate = 1.0 / h
    for s in SIDES:
        f = sim.contact_force[s]
        mo = sim.contact_moment[s]
        with np.errstate(invalid="ignore", divide="ignore"):
            from gaitlab.dynamics.wrench import cop_from_wrench

            cop, tz = cop_from_wrench(f, mo, np.zeros(3), ch.floor_z, 1.0)
        free = np.zeros_like(f)
        free[:, 2] = tz
        plates.append(ForcePlate(
            name=f"virtual_{s}", plate_type=0, force=lab.to_original(f),
            free_moment=lab.to_original(free), cop=lab.to_original(cop), rate_hz=prate,
            start_time_s=float(sim.time[0]), foot=s))
    coords = opensim_coordinates(ch.skeleton, qs, None)
    cols = tuple(coords)
    meta = CaptureMetadata(
        source_path=f"resynthesis of {source.metadata.source_path}", sha256="",
        file_format="gaitlab-resynthesis", subject=source.metadata.subject,
        mass_kg=ch.body.mass_kg, height_m=ch.body.subject.stature_m, synthetic=True,
        extra={
            "synthetic": "MuJoCo forward-dynamics resynthesis by gaitlab (virtual markers "
                         "and contact forces); not a measurement",
            "joint_angles": {"columns": cols, "time": sim.time[idx].copy(),
                             "values_deg": np.stack([coords[c] for c in cols], axis=1)},
            "root_assist": {"time": sim.time.copy(), "force_n": sim.assist[:, :3].copy(),
                            "torque_nm": sim.assist[:, 3:].copy()},
        })
    new_lab = LabFrame(lab.vertical_axis, lab.progression_axis, lab.rotation, treadmill=False,
                       belt_speed_m_s=None,
                       method="the source's axes (resynthesised over ground)")
    return Capture(metadata=meta, markers=markers, force_plates=tuple(plates),
                   lab_frame=new_lab,
                   warnings=("synthetic: simulated by gaitlab's resynthesis",))


# --------------------------------------------------------------------------- the job
def resynthesize_motion(result, capture: Capture, settings: ResynthesisSettings | None = None,
                        *, analyse_result: bool = True) -> Job[Resynthesis]:
    """Resynthesise an analysed motion (``result`` of :func:`gaitlab.analysis.analyze`
    on ``capture``) in memory; see the module doc."""
    settings = (settings or ResynthesisSettings()).validate()
    yield Progress(0.0, "reference")
    skel0, body0 = result.angles.skeleton, result.body
    grf, grf_source, floor_z = source_ground_reaction(result)
    ref = prepare_reference(skel0, body0, result.angles.q, result.time, grf, floor_z,
                            settings=settings.reference, radius_m=settings.contact.radius_m)
    cycle = gait_cycle_s(ref)
    t0 = float(ref.time[0] if settings.start_s is None else settings.start_s)
    duration = settings.cycles * cycle
    if t0 + duration > ref.time[-1] + 1e-9:
        fit = int((ref.time[-1] - t0) // cycle)
        raise ParameterError("cycles", settings.cycles,
                             f"at most {fit} gait cycle(s) of {cycle:.3f} s from "
                             f"{t0:.2f} s (the trial ends at {ref.time[-1]:.2f} s)")
    yield Progress(0.05, "characters")
    source_leg = leg_length(skel0, ref.q, floor_z)
    src_morph = Morphology(body0.mass_kg, source_leg)
    target_mass = body0.mass_kg if settings.target_mass_kg is None else \
        float(settings.target_mass_kg)
    src = build_mujoco_model(skel0, body0, ref.soles, floor_z, contact=settings.contact,
                             timestep_s=settings.timestep_s)
    s = settings.scale
    if s != 1.0 or target_mass != body0.mass_kg:
        skel, body = scale_character(skel0, body0, s, target_mass)
        soles = {k: replace(v, centres=v.centres * s) for k, v in ref.soles.items()}
    else:
        skel, body, soles = skel0, body0, ref.soles
    tgt = src if skel is skel0 else build_mujoco_model(
        skel, body, soles, floor_z, contact=settings.contact, timestep_s=settings.timestep_s)
    tgt_morph = Morphology(target_mass, source_leg * s)
    yield Progress(0.1, "feedforward (MuJoCo inverse dynamics)")
    src_samples = sample_reference(src, ref, t0, duration)
    whole_body = settings.controller.mode == "whole_body"
    if whole_body:
        from gaitlab.synthesis.whole_body import (
            ContactForceSolver,
            WholeBodyController,
            contact_feedforward,
            planned_feedforward,
        )

        c = settings.controller
        if c.feedforward == "planned":
            ff_src, _ = planned_feedforward(src, src_samples, src_morph, c, body0.mass_kg,
                                            source_leg)
        else:
            ff_src, _ = contact_feedforward(
                src, src_samples, src_morph,
                ContactForceSolver(src, friction=c.contact_friction, ridge=c.grf_ridge),
                settings.reference.contact_threshold_n)
    else:
        ff_src = feedforward(src, src_samples, src_morph,
                             settings.reference.contact_threshold_n)
    ff = ff_src.for_character(settings.controller.normalise, tgt_morph)
    samples = src_samples if tgt is src else sample_reference(tgt, ref, t0, duration,
                                                              root_scale=s)
    # a whole-body resynthesis that falls is retried with a stronger root assist (the
    # last resort, reported); a joint-PD one is run once with its own settings
    tries = [settings.controller]
    if whole_body and settings.escalate_assist:
        tries += [_escalated(settings.controller, g) for g in ASSIST_ESCALATION
                  if g[0] > settings.controller.assist_stiffness]
    attempts: list[dict] = []
    sim = None
    for k, ctl_settings in enumerate(tries):
        if whole_body:
            controller = WholeBodyController(tgt, samples, ff, ctl_settings, target_mass,
                                             tgt_morph.leg_length_m,
                                             ref_force_scale=target_mass / body0.mass_kg)
        else:
            controller = TrackingController(tgt, samples, ff, ctl_settings, target_mass,
                                            tgt_morph.leg_length_m)
        job = simulate(tgt, controller, samples, settings.simulation)
        lo, span = 0.15 + 0.6 * k / len(tries), 0.6 / len(tries)
        try:
            while True:
                try:
                    p = next(job)
                except StopIteration as stop:
                    sim = stop.value
                    break
                yield Progress(lo + span * p.fraction, p.message)
        except PhysicsError as exc:
            attempts.append({"assist_stiffness": ctl_settings.assist_stiffness,
                             "fell_at_s": exc.time_s, "problem": str(exc)})
            if k == len(tries) - 1:
                raise
            continue
        attempts.append({"assist_stiffness": ctl_settings.assist_stiffness,
                         "fell_at_s": None})
        break
    settings = replace(settings, controller=ctl_settings)
    yield Progress(0.76, "report")
    q = tgt.q_from_qpos(sim.qpos)
    report_kwargs = _tracking(tgt, samples, sim, ff, grf, ref, result, body, t0, s)
    rate = 1.0 / sim.timestep_s
    rt, ge = _round_trip(tgt, sim, q, rate)
    rate_out = settings.record_rate_hz or result.rate_hz
    cap = _virtual_capture(capture, result, tgt, sim, q, rate_out, s, settings, ref)
    analysis_summary: dict = {}
    notes = list(ref.notes)
    filled = [s_ for s_ in SIDES if grf[s_].source == "plates+estimated"]
    if filled:
        notes.append("steps off the force plates (" + ", ".join(filled) + " foot) took "
                     "gaitlab's GRF estimate from kinematics as their reference (and in "
                     "the GRF comparison)")
    if settings.controller.uses_assist:
        notes.append("a root assist acted on the pelvis (see assist_* numbers)")
    if len(attempts) > 1:
        fell = ", ".join(f"at {a['fell_at_s']:.2f} s" for a in attempts[:-1])
        notes.append(f"the simulation fell {len(attempts) - 1} time(s) ({fell}) "
                     "and was run again with a stronger root assist (assist_stiffness "
                     f"{settings.controller.assist_stiffness:g} N/m/kg)")
    if analyse_result:
        yield Progress(0.85, "gaitlab's analysis of the new trial")
        analysis_summary = _analyse_new(cap, result)
    bw_src = body0.mass_kg * GRAVITY_M_S2
    ff_res = float(np.sqrt(np.mean(np.sum(ff_src.residual[:, :3] ** 2, axis=1))))
    if whole_body:
        notes.append("feedforward: inverse dynamics with the floor balancing the root "
                     f"(contact forces solved per step); the floor could not provide "
                     f"{100 * ff_res / bw_src:.1f} %BW RMS of the reference's root force")
    report = ResynthesisReport(
        controller_mode=settings.controller.mode,
        feedforward_root_residual_pct_bw=100 * ff_res / bw_src,
        duration_s=duration, cycles=settings.cycles, source_mass_kg=body0.mass_kg,
        target_mass_kg=target_mass, scale=s, grf_source=grf_source, round_trip=rt,
        grf_estimate_vs_contact=ge, reference=ref.report,
        realtime_factor=sim.realtime_factor, clipped_cop_frames=ff_src.clipped_frames,
        analysis=analysis_summary, notes=tuple(notes), attempts=tuple(attempts),
        **report_kwargs)
    yield Progress(1.0, "done")
    return Resynthesis(settings, tgt, ref, samples, ff, sim, cap, report, q)


def _tracking(ch, samples: ReferenceSamples, sim: SimulationResult, ff: Feedforward, grf,
              ref: ReferenceMotion, result, body, t0: float, scale: float) -> dict:
    n = sim.n_steps
    qidx = ch.qpos_index
    src = samples.qpos_source[1:n + 1]
    refq = samples.qpos[1:n + 1]
    err = np.degrees(sim.qpos[:, qidx] - src[:, qidx])
    err_ref = np.degrees(sim.qpos[:, qidx] - refq[:, qidx])
    rd = ch.root_qpos
    perr = 100 * np.linalg.norm(sim.qpos[:, rd.start:rd.start + 3]
                                - src[:, rd.start:rd.start + 3], axis=1)
    fb = sim.torque - sim.feedforward
    share = float(np.abs(fb).sum() / (np.abs(sim.feedforward).sum() + np.abs(fb).sum()))
    mass = body.mass_kg
    bw = mass * GRAVITY_M_S2
    leg = leg_length(ch.skeleton, ch.q_from_qpos(samples.qpos), ch.floor_z)
    a_f = float(np.sqrt(np.mean(np.sum(sim.assist[:, :3] ** 2, axis=1))))
    a_t = float(np.sqrt(np.mean(np.sum(sim.assist[:, 3:] ** 2, axis=1))))
    # contact GRF against the source's, at the source's frames, both low-passed alike
    rate = 1.0 / sim.timestep_s
    frames = (ref.time >= sim.time[0] + 0.02) & (ref.time <= sim.time[-1] - 0.02)
    per_foot = {}
    fz_sim_tot = np.zeros(frames.sum())
    fz_src_tot = np.zeros(frames.sum())
    h_sim, h_src = [], []
    ratio = body.mass_kg / ref_mass(grf, result)
    for s in SIDES:
        fs = _lowpass(sim.contact_force[s], rate, GRF_COMPARE_CUTOFF_HZ)
        sim_at = np.stack([np.interp(ref.time[frames], sim.time, fs[:, i]) for i in range(3)],
                          axis=1)
        src_f = _lowpass(np.nan_to_num(ref.grf[s].force), ref.rate_hz,
                         GRF_COMPARE_CUTOFF_HZ)[frames] * ratio
        per_foot[s] = {"vertical_r": _r(sim_at[:, 2], src_f[:, 2]),
                       "vertical_rmse_n_per_kg": _rmse(sim_at[:, 2], src_f[:, 2]) / mass,
                       "ap_rmse_n_per_kg": _rmse(sim_at[:, 0], src_f[:, 0]) / mass,
                       "ml_rmse_n_per_kg": _rmse(sim_at[:, 1], src_f[:, 1]) / mass}
        fz_sim_tot += sim_at[:, 2]
        fz_src_tot += src_f[:, 2]
        h_sim.append(sim_at[:, :2])
        h_src.append(src_f[:, :2])
    per_coord = {c: float(np.sqrt(np.mean(err[:, k] ** 2))) for k, c in
                 enumerate(ch.coordinates) if c.endswith(".rz")}
    return dict(
        joint_rmse_deg=float(np.sqrt(np.mean(err ** 2))),
        joint_rmse_vs_reference_deg=float(np.sqrt(np.mean(err_ref ** 2))),
        joint_rmse_per_coordinate_deg=per_coord,
        pelvis_error_cm_rms=float(np.sqrt(np.mean(perr ** 2))),
        pelvis_error_cm_max=float(perr.max()),
        feedback_share=share,
        assist_force_rms_pct_bw=100 * a_f / bw,
        assist_torque_rms_nm=a_t,
        assist_torque_rms_pct_bwl=100 * a_t / (bw * leg),
        grf_vertical_r=_r(fz_sim_tot, fz_src_tot),
        grf_vertical_rmse_n_per_kg=_rmse(fz_sim_tot, fz_src_tot) / mass,
        grf_horizontal_rmse_n_per_kg=_rmse(np.concatenate(h_sim), np.concatenate(h_src))
        / mass,
        grf_per_foot=per_foot,
    )


def ref_mass(grf, result) -> float:
    """The source's mass (kg): the GRF to compare with scale with the target's mass."""
    return float(result.body.mass_kg)


def _analyse_new(cap: Capture, source_result) -> dict:
    from gaitlab.analysis.analyze import AnalysisSettings, analyze
    from gaitlab.jobs import run_job

    st = AnalysisSettings(mass_kg=cap.metadata.mass_kg, height_m=cap.metadata.height_m,
                          gender=source_result.body.subject.gender, dof=source_result.angles
                          .skeleton.structure, markerset=source_result.markerset.name,
                          plots=False)
    try:
        res = run_job(analyze(cap, st))
    except Exception as exc:  # the report says why rather than losing the resynthesis
        return {"error": f"{type(exc).__name__}: {exc}"}
    out: dict[str, Any] = {"reconstruction_error_cm": res.model.get("reconstruction_error_cm"),
                           "frames": int(res.time.size)}
    summary = getattr(res, "summary", None) or {}
    for key in ("mass", "phases", "grf_vs_measured", "validity", "residuals"):
        if key in summary:
            out[key] = summary[key]
    return _jsonable(out)


def resynthesize(project, trial, settings: ResynthesisSettings | None = None, *,
                 analysis_settings=None, name: str | None = None) -> Job:
    """Resynthesise a project trial into a new trial of kind ``resynthesized``.

    analysis_settings: how to analyse the source (:class:`AnalysisSettings`; its mass
    defaults to the trial subject's).  Returns ``(TrialRecord, Resynthesis)``.
    """
    from gaitlab.analysis.analyze import AnalysisSettings, analyze

    settings = (settings or ResynthesisSettings()).validate()
    rec = project.trial(trial)
    capture = project.load_capture(rec)
    if analysis_settings is None:
        mass = None
        if rec.subject_id is not None:
            mass = project.subject(rec.subject_id).mass_kg
        analysis_settings = AnalysisSettings(mass_kg=mass, plots=False)
    analysis_settings = replace(analysis_settings, out_dir=None, plots=False)
    yield Progress(0.0, f"analysing {rec.name}")
    job = analyze(capture, analysis_settings)
    while True:
        try:
            p = next(job)
        except StopIteration as stop:
            result = stop.value
            break
        yield Progress(0.15 * p.fraction, p.message)
    job = resynthesize_motion(result, capture, settings)
    while True:
        try:
            p = next(job)
        except StopIteration as stop:
            resyn = stop.value
            break
        yield Progress(0.15 + 0.8 * p.fraction, p.message)
    yield Progress(0.96, "storing")
    base = name or f"{rec.name}-resynth"
    new_name = project.unique_trial_name(base)
    params = resyn.parameters(rec.name)
    params["source_analysis"] = _jsonable(analysis_settings.to_dict())
    new = project.add_derived_trial(new_name, "resynthesized", [rec.id], params,
                                    resyn.capture)
    report = resyn.report.to_dict()
    project.store_analysis(new, {"kind": "resynthesis-report"},
                           {"report.json": (json.dumps(report, indent=1) + "\n").encode()},
                           _summary(report))
    yield Progress(1.0, "done")
    return new, resyn


def _summary(report: dict) -> dict:
    keys = ("joint_rmse_deg", "pelvis_error_cm_rms", "feedback_share",
            "assist_force_rms_pct_bw", "assist_torque_rms_pct_bwl", "grf_vertical_r",
            "target_mass_kg", "scale", "cycles", "realtime_factor")
    return {k: report.get(k) for k in keys}
