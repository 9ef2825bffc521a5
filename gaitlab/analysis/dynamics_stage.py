"""The analysis' dynamics: support, ground reactions from kinematics, inverse dynamics.

From the kinematics (:class:`gaitlab.dynamics.body_motion.BodyMotion`) and, when the
capture has them, its force plates (or the force sets of a ``--grf`` file):

1. support phases from the feet's landmarks alone (never from the plates);
2. the ground reaction of each foot estimated from the motion
   (:func:`gaitlab.dynamics.estimate_grf`, the chosen split in double support), and
   the joint loads and generalized forces it gives;
3. with plates: the lab inverse dynamics from the measured reactions
   (:func:`gaitlab.dynamics.lab_inverse_dynamics`), its residuals against OpenSim's
   guidelines, the estimated ground reactions against the measured ones with the
   method's statistics, and the detected contacts' timing errors against the plates;
4. validity checks of the gait (double hump, peaks above body weight, stance and
   double-support durations for the speed).

What the comparison covers depends on what the plates see.  When every contact the
kinematics detect lands on a plate (a treadmill, or an instrumented walkway), each foot
is compared over the whole trial.  Otherwise only the stretches where one plate is
loaded by one foot are compared -- the foot matched to the plate by the proximity of its
landmarks to the centre of pressure, the frames where the other foot stands on the same
plate left out -- one comparison per loaded plate.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from gaitlab.analysis.generalized_forces import dof_axes, generalized_forces
from gaitlab.capture.model import ForcePlate
from gaitlab.dynamics import (
    BodyMotion,
    GrfEstimate,
    JointLoads,
    LabIDResult,
    SupportPhases,
    estimate_grf,
    gait_validity,
    inverse_dynamics,
    lab_inverse_dynamics,
    walking_speed,
)
from gaitlab.dynamics._signal import finite_rows, median_of_finite, runs
from gaitlab.dynamics.body_motion import nan_to_num
from gaitlab.dynamics.lab_inverse_dynamics import plate_contacts, residual_checks
from gaitlab.dynamics.support import SIDES, contact_timing_error
from gaitlab.dynamics.validity import ValidityCheck
from gaitlab.errors import ParameterError
from gaitlab.evaluation.comparisons import (
    ForceComparison,
    compare_forces,
    compare_forces_many,
)
from gaitlab.model.skeleton import Skeleton

__all__ = ["PlateStretch", "DynamicsResult", "run_dynamics", "every_contact_measured"]

# A kinematic contact counts as measured when its foot's plates are loaded for at least
# this share of its frames (its first and last frames may sit below a plate threshold).
_MEASURED_SHARE = 0.5
_LOADED_N = 20.0


@dataclass(frozen=True)
class PlateStretch:
    """One loaded stretch of one plate, by one foot, and its comparison."""

    plate: str
    side: str
    start_s: float
    stop_s: float
    distance_m: float
    comparison: ForceComparison

    def to_dict(self) -> dict[str, Any]:
        return {"plate": self.plate, "side": self.side, "start_s": round(self.start_s, 4),
                "stop_s": round(self.stop_s, 4),
                "distance_m": None if not np.isfinite(self.distance_m)
                else round(self.distance_m, 4), **self.comparison.to_dict()}


@dataclass(frozen=True, eq=False)
class DynamicsResult:
    """Everything the dynamics computed for one analysis.

    estimate: the ground reactions from kinematics; loads / generalized: the joint loads
    and OpenSim-named generalized forces they give.  lab / generalized_measured: the
    same from the measured reactions (None without plates).  comparison_mode:
    ``"every contact measured"``, ``"loaded plates"`` or None; per_foot: side ->
    comparison over the compared frames; stretches: per loaded plate.
    """

    body: BodyMotion
    support: SupportPhases
    estimate: GrfEstimate
    loads: JointLoads
    generalized: dict[str, np.ndarray]
    estimate_checks: tuple
    lab: LabIDResult | None = None
    generalized_measured: dict[str, np.ndarray] | None = None
    comparison_mode: str | None = None
    compared_frames: dict[str, np.ndarray] = field(default_factory=dict)
    per_foot: dict[str, ForceComparison] = field(default_factory=dict)
    stretches: tuple[PlateStretch, ...] = ()
    timing: dict | None = None
    validity: tuple[ValidityCheck, ...] = ()
    validity_measured: tuple[ValidityCheck, ...] = ()
    speed_m_s: float = float("nan")
    notes: tuple[str, ...] = ()

    @property
    def measured_grf(self):
        return None if self.lab is None else self.lab.grf


def every_contact_measured(support: SupportPhases, measured_force: dict[str, np.ndarray]
                           ) -> bool:
    """True when each kinematic contact of each foot stands on a loaded plate."""
    for s in SIDES:
        fz = nan_to_num(measured_force[s][:, 2])
        for a, b in zip(*runs(support.contact[s]), strict=True):
            if np.mean(fz[a:b] > _LOADED_N) < _MEASURED_SHARE:
                return False
    return True


def _inside_plate(plate: ForcePlate, points: np.ndarray) -> np.ndarray:
    """Whether floor points ``(n, 3)`` lie over the plate's top surface (corners known)."""
    return _inside(_plate_rectangle(plate), points)


def _plate_rectangle(plate: ForcePlate):
    """The plate's top rectangle ``(centre, unit u, unit v, |u|, |v|)``, None when its
    corners are unknown or degenerate."""
    c = np.asarray(plate.corners, float)
    if not np.isfinite(c).all():
        return None
    centre = c.mean(axis=0)
    u = c[1] - c[0]
    v = c[3] - c[0]
    lu, lv = np.linalg.norm(u), np.linalg.norm(v)
    if lu < 1e-6 or lv < 1e-6:
        return None
    return centre, u / lu, v / lv, lu, lv


def _inside(rect, points: np.ndarray) -> np.ndarray:
    if rect is None:
        return np.zeros(points.shape[0], dtype=bool)
    centre, uu, vv, lu, lv = rect
    d = points - centre
    with np.errstate(invalid="ignore"):
        a = np.abs(d @ uu) <= 0.5 * lu
        b = np.abs(d @ vv) <= 0.5 * lv
    return a & b


def _stretches(body: BodyMotion, support: SupportPhases, estimate: GrfEstimate,
               lab: LabIDResult, plates: Sequence[ForcePlate], mass: float
               ) -> tuple[tuple[PlateStretch, ...], dict[str, np.ndarray]]:
    """One comparison per loaded plate stretch given to one foot (see the module)."""
    n = body.n_frames
    t = body.time
    by_name = {p.name: p for p in plates}
    rp = {r.name: r for r in lab.plates}
    todo, frames = [], {s: np.zeros(n, dtype=bool) for s in SIDES}
    force = {s: estimate.force(s) for s in SIDES}
    rects = {name: _plate_rectangle(p) for name, p in by_name.items()}
    # Each stretch is compared on the frames of its time span only (a long capture has
    # hundreds of stretches: masks over the whole capture would make this quadratic).
    # Times out of order fall back to the whole capture.
    ordered = bool(np.all(np.diff(t) >= 0))
    for a in lab.assignments:
        if a.side is None or a.plate not in rp:
            continue
        res = rp[a.plate]
        if ordered:
            i0 = int(np.searchsorted(t, a.start_s - 1e-9, side="left"))
            i1 = int(np.searchsorted(t, a.stop_s + 1e-9, side="right"))
        else:
            i0, i1 = 0, n
        span = slice(i0, i1)
        ts = t[span]
        sel = (ts >= a.start_s - 1e-9) & (ts <= a.stop_s + 1e-9) & res.loaded[span]
        other = "left" if a.side == "right" else "right"
        pt = estimate.supports[other].point[span]
        both = support.contact[other][span] & _inside(rects[a.plate], pt)
        sel &= ~both
        if sel.sum() < 3:
            continue
        todo.append((a, (force[a.side][span], res.force[span], sel, a.side,
                         f"plate {a.plate}, loaded by the {a.side} foot")))
        frames[a.side][span] |= sel
    # All stretches compared in one batch (one call each cost ~0.7 ms: 0.7 s on 10 min).
    cmps = compare_forces_many([item for _, item in todo], body.rate_hz, mass)
    out = [PlateStretch(a.plate, a.side, a.start_s, a.stop_s, a.distance_m, c)
           for (a, _), c in zip(todo, cmps, strict=True)]
    return tuple(out), frames


def _plate_floor(plates: Sequence[ForcePlate]) -> float | None:
    """The plates' surface height (canonical z), the median of their loaded CoPs."""
    zs = []
    for p in plates:
        cop = np.asarray(p.cop, float)
        if cop.ndim == 2 and cop.shape[1] == 3:
            z = cop[:, 2][finite_rows(cop)]
        else:
            z = cop[np.isfinite(cop).all(axis=1), 2]
        if z.size:
            zs.append(z)
        elif np.isfinite(np.asarray(p.corners, float)).all():
            zs.append(np.asarray(p.corners, float)[:, 2])
    if not zs:
        return None
    z = np.concatenate(zs)
    # np.median's value (every z finite here), by its own steps without its NaN check
    return median_of_finite(z) if z.ndim == 1 else float(np.median(z))


def _estimate_checks(loads: JointLoads, estimate: GrfEstimate, body: BodyMotion) -> tuple:
    """The residuals the estimate leaves (its unexplained wrench) against the guidelines."""
    f = loads.residual_force
    m = loads.residual_moment
    good = np.isfinite(f).all(axis=1) & np.isfinite(m).all(axis=1)
    if not good.any():
        return ()
    total = sum(nan_to_num(estimate.force(s)) for s in SIDES)
    peak = float(np.max(np.linalg.norm(total, axis=1)))
    com = body.centre_of_mass()
    com_h = float(np.nanmean(com[:, 2]) - estimate.support.floor_z)
    fr, mr = f[good], m[good]
    return residual_checks(np.sqrt(np.mean(fr**2, axis=0)), np.abs(fr).max(axis=0),
                           np.sqrt(np.mean(mr**2, axis=0)), np.abs(mr).max(axis=0),
                           peak, com_h)


def run_dynamics(
    body: BodyMotion,
    support: SupportPhases,
    skeleton: Skeleton,
    q: np.ndarray,
    segment_rotation: dict[str, np.ndarray],
    plates: Sequence[ForcePlate] = (),
    *,
    distribution="smooth_transition",
    plate_cutoff_hz: float | None = None,
    measured_feet: tuple | None = None,
    report: bool = True,
) -> DynamicsResult:
    """The dynamics of one analysed motion (see the module).

    plates: canonical frame (:meth:`Capture.canonical_plates`), possibly empty.
    plate_cutoff_hz: low-pass cutoff of the measured reactions (None: only an anti-alias
    filter at 0.4 x the frame rate, i.e. the reactions as measured).  measured_feet:
    ``plates_to_feet(body, plates, plate_cutoff_hz)`` when the caller computed it already
    (the body mass from the plates needs it too).  report: also the checks and
    comparisons the report holds (the estimate's residuals, gait validity, the estimate
    against the measured reactions, contact timing); without, the loads and generalized
    forces only (the other fields keep their defaults).
    """
    mass = body.total_mass_kg
    notes: list[str] = []
    floor = _plate_floor(plates)
    if floor is not None:
        # The plates are set in the floor: their surface is the floor the feet stand on
        # (the markers only give the landmarks' resting heights, a marker's height above
        # the sole higher).  Support itself still comes from the markers alone.
        notes.append(f"floor height from the plates' surface: {floor:.4f} m (the markers' "
                     f"resting heights put it at {support.floor_z:.4f} m)")
        support = replace(support, floor_z=floor)
    estimate = estimate_grf(body, support, distribution)
    loads = inverse_dynamics(body, estimate)
    axes = dof_axes(skeleton, q)  # the same for both loads
    gen = generalized_forces(skeleton, q, loads, segment_rotation, axes)
    if not report:
        lab = (lab_inverse_dynamics(body, plates, cutoff_hz=plate_cutoff_hz,
                                    feet=measured_feet) if plates else None)
        if lab is not None:
            notes.extend(lab.notes)
        return DynamicsResult(
            body=body, support=support, estimate=estimate, loads=loads, generalized=gen,
            estimate_checks=(), lab=lab,
            generalized_measured=(None if lab is None else generalized_forces(
                skeleton, q, lab.loads, segment_rotation, axes)),
            notes=tuple(notes))
    speed = walking_speed(body, support)
    validity = tuple(gait_validity(support, {s: estimate.force(s)[:, 2] for s in SIDES},
                                   mass, speed))
    kwargs: dict[str, Any] = dict(
        body=body, support=support, estimate=estimate, loads=loads, generalized=gen,
        estimate_checks=_estimate_checks(loads, estimate, body), validity=validity,
        speed_m_s=speed)
    if not plates:
        return DynamicsResult(**kwargs, notes=tuple(notes))
    lab = lab_inverse_dynamics(body, plates, cutoff_hz=plate_cutoff_hz, feet=measured_feet)
    notes.extend(lab.notes)
    gen_m = generalized_forces(skeleton, q, lab.loads, segment_rotation, axes)
    measured = {s: lab.grf[s].force for s in SIDES}
    frames: dict[str, np.ndarray]
    per_foot: dict[str, ForceComparison] = {}
    stretches: tuple[PlateStretch, ...] = ()
    if every_contact_measured(support, measured):
        mode = "every contact measured"
        frames = {s: np.isfinite(measured[s]).all(axis=1) for s in SIDES}
        for s in SIDES:
            per_foot[s] = compare_forces(estimate.force(s), measured[s], frames[s],
                                         body.rate_hz, mass, side=s,
                                         what=f"{s} foot over the whole trial")
        validity_m = tuple(gait_validity(support, {s: measured[s][:, 2] for s in SIDES},
                                         mass, speed))
    else:
        mode = "loaded plates"
        stretches, frames = _stretches(body, support, estimate, lab, plates, mass)
        for s in SIDES:
            if frames[s].any():
                per_foot[s] = compare_forces(estimate.force(s), measured[s], frames[s],
                                             body.rate_hz, mass, side=s,
                                             what=f"{s} foot, where one plate carries it")
        validity_m = ()
        notes.append("some contacts land off the plates: the estimate is compared where "
                     "one plate is loaded by one foot only")
    timing = None
    try:
        contacts, rate, start = plate_contacts(plates, lab.assignments)
        timing = contact_timing_error(support, contacts, rate, start_time_s=start)
    except ParameterError as exc:  # plates sampled differently: no common time base
        notes.append(f"contact timing not compared: {exc}")
    return DynamicsResult(**kwargs, lab=lab, generalized_measured=gen_m,
                          comparison_mode=mode, compared_frames=frames, per_foot=per_foot,
                          stretches=stretches, timing=timing, validity_measured=validity_m,
                          notes=tuple(notes))


