"""Interpolation of the gait: step length, erect percentile, velocity, blends (section 6.3).

Each is a pure function of a :class:`~gaitlab.adaptation.motion.Motion` (two for a
blend) and its parameters; neutral parameters return the motion itself.

**Step length** (factor ``f``, cadence kept).  Positions along the direction of
progression (canonical X) -- the root's and every foot target's -- scale by ``f`` about
the pelvis's first position, and the ground under the feet moves ``f`` times faster: in
the ground's frame each stance foot still rests where it landed, one ``f`` times longer
step from the last.  The legs reach the new footholds by inverse kinematics (the root may
lower where a leg would otherwise have to stretch beyond its length).

**Erect percentile** ``P``.  The motion is expressed relative to the character's rest
posture (its joint angles are zero standing quietly) and that rest posture is replaced by
another: ``P = 1`` is the rest posture itself; ``P < 1`` a bent one -- the pelvis tilted
forward, hips, knees and ankles flexed and the trunk leaning forward, by
``(1 - P) / 0.2`` times :data:`BENT_POSTURE_DEG` (so ``P = 0.8`` is the crouched style of
the sample project's bent trials: pelvis 8 deg, hips 14 deg, knees 24 deg, ankles 18 deg,
trunk 21 deg forward in all); ``P > 1`` the opposite offsets, a posture more erect than
standing (hips and knees extended beyond it, ankles plantarflexed, trunk leaning back).
The offsets are added to every frame, so the whole gait changes style.  Above 1 a stance
knee cannot straighten beyond straight: to keep its footholds the stance leg flexes its
knee instead, the style shows in the trunk, the pelvis and the swing leg, and the gait
is an awkward one -- which is what the method reports as "erect above 1 disturbs the
GRF" (docs/findings/adaptation.md).  The pelvis then
moves by the stance feet's mean displacement (forwards and up) so that they stay on
their footholds, and the legs are re-planted by inverse kinematics.

**Velocity** (factor ``v``).  The motion is played ``v`` times faster (resampled at the
same frame rate by cubic splines of every dof): cadence times ``v``, step length kept,
the ground (a treadmill's belt) ``v`` times faster.  The played motion's stance feet are
then re-planted on that ground (``plant="lock"``): a capture's own drift relative to the
belt (walk1: 1.05 cm per stance) would otherwise stay, time-warped.

**Feet and pelvis** (step length, erect, velocity).  The stance-foot targets are lifted
where they would sink more than 2 mm and the inverse kinematics holds every stance heel
and toe above that level too, solved to convergence
(:func:`~gaitlab.adaptation.foot_planting.plant_above_floor`): where a foothold is out of
the adapted legs' reach (the crouch's lowered pelvis at heel strike) the pelvis height
and the legs share the lift, instead of the foot sinking.

**Blend** of two motions registered on their gait cycles: the strikes of one foot mark
the cycles' starts; both motions are resampled on the phase (cycle count and fraction),
their dofs and their ground-relative root paths mixed with the weight, the cycle
duration and the ground's velocity too; the first motion's character carries the
result, whose feet are re-planted.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

from gaitlab.adaptation.foot_planting import (
    plant_above_floor,
    plant_feet,
    transformed_targets,
)
from gaitlab.adaptation.motion import FOOT_LANDMARKS, SIDES, Motion
from gaitlab.adaptation.parameters import BlendParameters, InterpolationParameters
from gaitlab.adaptation.retargeting import change_structure
from gaitlab.errors import ParameterError

__all__ = [
    "BENT_POSTURE_DEG",
    "interpolate",
    "change_step_length",
    "change_erect",
    "change_velocity",
    "blend",
    "gait_phase",
    "posture_offsets",
]

#: The bent style at ``P = 0.8``, degrees, as offsets of the dofs (DH signs: a positive
#: ``rz`` turns a segment's y axis backwards, i.e. hip flexion, knee extension, ankle
#: dorsiflexion, pelvis posterior tilt, trunk extension).  Pelvis 8 deg forward, hips
#: 14 deg flexed, knees 24 deg flexed, ankles 18 deg dorsiflexed (the foot stays flat:
#: -8 + 14 - 24 + 18 = 0) and the trunk 13 deg flexed on the pelvis (21 deg forward).
BENT_POSTURE_DEG = {
    "root.rz": -8.0,
    "hip_r.rz": 14.0, "hip_l.rz": 14.0,
    "knee_r.rz": -24.0, "knee_l.rz": -24.0,
    "ankle_r.rz": 18.0, "ankle_l.rz": 18.0,
    "lumbar.rz": -13.0,
}


def interpolate(motion: Motion, params: InterpolationParameters) -> Motion:
    """Step length, then erect percentile, then velocity (see the module docstring)."""
    if params.is_neutral:
        return motion
    out = motion
    if params.step_length != 1.0:
        out = change_step_length(out, params.step_length, params.plant)
    if params.erect != 1.0:
        out = change_erect(out, params.erect, params.plant)
    if params.velocity != 1.0:
        out = change_velocity(out, params.velocity, params.plant)
    return out.with_(history=motion.history + (params.to_dict(),))


# --------------------------------------------------------------------------- step length
def change_step_length(motion: Motion, factor: float, plant: str = "lock") -> Motion:
    """Strides ``factor`` times longer at the same cadence (see the module docstring)."""
    if factor == 1.0:
        return motion
    q = np.array(motion.q, dtype=float)
    ix = motion.column("root.tx")
    x0 = float(q[0, ix])

    def transform(p: np.ndarray) -> np.ndarray:
        p = np.array(p, dtype=float)
        p[..., 0] = x0 + factor * (p[..., 0] - x0)
        return p

    q[:, ix] = x0 + factor * (q[:, ix] - x0)
    gv = np.asarray(motion.ground_velocity, float) * factor
    moved = motion.with_(q=q, ground_velocity=gv,
                         notes=motion.notes + (f"step length x{factor:g}",))
    everywhere = {s: np.ones(motion.n_frames, dtype=bool) for s in SIDES}
    targets = transformed_targets(motion, transform, motion.contact_heights, gv,
                                  motion.ground_z, mode="preserve", contact=everywhere,
                                  lift=True)
    if plant == "lock":
        # the drift is removed only where the original foot was on the ground
        locked = transformed_targets(motion, transform, motion.contact_heights, gv,
                                     motion.ground_z, mode="lock", lift=True)
        for s in SIDES:
            on = motion.support.contact[s]
            for k in targets.points[s]:
                targets.points[s][k][on] = locked.points[s][k][on]
    planted, _ = plant_above_floor(moved, targets)
    return planted


# --------------------------------------------------------------------------- erect
def posture_offsets(motion: Motion, erect: float) -> np.ndarray:
    """The dof offsets ``(n_dof,)`` rad of the erect percentile ``erect``."""
    off = np.zeros(motion.skeleton.n_dof)
    k = (1.0 - erect) / 0.2
    for name, deg in BENT_POSTURE_DEG.items():
        if name in motion.skeleton.coordinates:
            off[motion.column(name)] = np.radians(deg) * k
    return off


def change_erect(motion: Motion, erect: float, plant: str = "lock") -> Motion:
    """The gait in the style of another rest posture (see the module docstring)."""
    if erect == 1.0:
        return motion
    q = np.array(motion.q, dtype=float) + posture_offsets(motion, erect)[None]
    styled = motion.with_(q=q)
    # The pelvis moves so that the stance feet keep their footholds: the mean
    # displacement of the stance feet, forwards and up (a constant shift; sideways and
    # frame by frame the legs adjust, a per-frame shift would jump from foot to foot).
    before, after = motion.foot_points(), styled.foot_points()
    contact = motion.support.contact
    num = np.zeros(3)
    den = 0.0
    for s in SIDES:
        c = contact[s]
        if not c.any():
            continue
        d = np.mean([before[s][k][c] - after[s][k][c] for k in FOOT_LANDMARKS
                     if k in before[s]], axis=0)
        num += d.sum(axis=0)
        den += c.sum()
    shift = num / den if den else np.zeros(3)
    shift[1] = 0.0
    cols = [motion.column(c) for c in ("root.tx", "root.ty", "root.tz")]
    q[:, cols] += shift[None]
    styled = motion.with_(q=q, notes=motion.notes + (
        f"erect percentile {erect:g}: rest posture offsets x{(1 - erect) / 0.2:.3g} of the "
        "bent style; pelvis moved to keep the stance footholds",))
    targets = transformed_targets(motion, lambda p: np.asarray(p, float),
                                  motion.contact_heights, motion.ground_velocity,
                                  motion.ground_z, mode=plant, lift=True)
    start = np.array(q)
    legs = [i for i, c in enumerate(motion.skeleton.coordinates)
            if c.startswith(("hip_", "knee_", "ankle_"))]
    start[:, legs] = motion.q[:, legs]
    planted, _ = plant_above_floor(styled, targets, start=start)
    return planted


# --------------------------------------------------------------------------- velocity
def _spline_resample(time: np.ndarray, values: np.ndarray, new_time: np.ndarray,
                     angular: np.ndarray) -> np.ndarray:
    v = np.array(values, dtype=float)
    v[:, angular] = np.unwrap(v[:, angular], axis=0)
    return CubicSpline(time, v, axis=0)(new_time)


def _angular_columns(motion: Motion) -> np.ndarray:
    return np.array([not c.startswith(("root.tx", "root.ty", "root.tz"))
                     for c in motion.skeleton.coordinates])


def change_velocity(motion: Motion, factor: float, plant: str = "lock") -> Motion:
    """The motion played ``factor`` times faster at the same frame rate.

    plant: ``"lock"`` re-plants the stance feet of the played motion (their drift
    relative to the faster or slower ground removed while flat, lifted where they would
    sink, the pelvis height shared out with the legs); ``"preserve"`` leaves the time
    warp as it is.
    """
    if factor == 1.0:
        return motion
    t0 = float(motion.time[0])
    span = float(motion.time[-1] - t0)
    n_new = int(np.floor(span / factor * motion.rate_hz + 1e-9)) + 1
    new_time = t0 + np.arange(n_new) / motion.rate_hz
    source_time = t0 + (new_time - t0) * factor
    q = _spline_resample(motion.time, motion.q, source_time, _angular_columns(motion))
    played = motion.with_(time=new_time, q=q,
                          ground_velocity=np.asarray(motion.ground_velocity, float) * factor,
                          notes=motion.notes + (f"velocity x{factor:g}: played {factor:g} "
                                                "times faster, strides kept",))
    if plant != "lock":
        return played
    # the played motion's own feet, drift relative to its ground removed and lifted
    targets = transformed_targets(played, lambda p: np.asarray(p, float),
                                  played.contact_heights, played.ground_velocity,
                                  played.ground_z, mode="lock", lift=True)
    planted, _ = plant_above_floor(played, targets)
    return planted


# --------------------------------------------------------------------------- blend
def gait_phase(motion: Motion, side: str = "right") -> tuple[np.ndarray, np.ndarray]:
    """The frames of complete gait cycles and their phase (cycles since the first strike).

    Returns ``frames`` (indices) and ``phase`` (float, 0 at the first strike of ``side``,
    1 at the next...).  ParameterError when the motion has no complete cycle.
    """
    strikes = [e.frame for e in motion.support.events()
               if e.side == side and e.kind == "strike"]
    if len(strikes) < 2:
        raise ParameterError("motion", f"{len(strikes)} {side} foot strike(s)",
                             "a motion with at least one complete gait cycle")
    frames = np.arange(strikes[0], strikes[-1] + 1)
    phase = np.interp(frames, strikes, np.arange(len(strikes), dtype=float))
    return frames, phase


def blend(first: Motion, second: Motion, params: BlendParameters) -> Motion:
    """The two motions mixed with ``params.weight`` of the second, cycle by cycle."""
    if params.is_neutral:
        return first
    w = params.weight
    if second.structure != first.structure:
        skel2, q2 = change_structure(second.skeleton, second.q, first.structure)
        second = second.with_(skeleton=skel2, q=q2)
    if second.skeleton.coordinates != first.skeleton.coordinates:
        raise ParameterError("second motion", "other dofs", "the same dofs as the first")
    fa, pa = gait_phase(first, params.side)
    fb, pb = gait_phase(second, params.side)
    cycles = int(min(pa[-1], pb[-1]))
    dur_a = (first.time[fa[-1]] - first.time[fa[0]]) / pa[-1]
    dur_b = (second.time[fb[-1]] - second.time[fb[0]]) / pb[-1]
    period = (1 - w) * dur_a + w * dur_b
    rate = first.rate_hz
    n_new = int(np.floor(cycles * period * rate + 1e-9)) + 1
    t_new = np.arange(n_new) / rate
    phase = t_new / period
    ang = _angular_columns(first)

    def on_phase(m: Motion, frames, ph):
        q = np.array(m.q[frames], dtype=float)
        t = m.time[frames] - m.time[frames[0]]
        cols = [m.column(c) for c in ("root.tx", "root.ty", "root.tz")]
        # ground-relative root path from its first strike, height above the floor
        q[:, cols[:2]] -= np.asarray(m.ground_velocity)[:2] * t[:, None]
        q[:, cols[:2]] -= q[0, cols[:2]]
        q[:, cols[2]] -= m.ground_z
        return _spline_resample(ph, q, phase, ang), cols

    qa, cols = on_phase(first, fa, pa)
    qb, _ = on_phase(second, fb, pb)
    qa_u, qb_u = qa.copy(), qb.copy()
    # angles mixed on the shorter way round
    diff = np.where(ang[None], (qb_u - qa_u + np.pi) % (2 * np.pi) - np.pi, qb_u - qa_u)
    q = qa_u + w * diff
    gv = (1 - w) * np.asarray(first.ground_velocity) + w * np.asarray(second.ground_velocity)
    q[:, cols[:2]] += first.q[fa[0], cols[:2]] + gv[:2] * t_new[:, None]
    q[:, cols[2]] += first.ground_z
    mixed = first.with_(
        time=first.time[fa[0]] + t_new, q=q, ground_velocity=gv,
        history=first.history + (params.to_dict(),),
        notes=first.notes + (f"blend: {1 - w:g} x {first.source or 'first'} + {w:g} x "
                             f"{second.source or 'second'}, {cycles} gait cycle(s) "
                             f"registered on the {params.side} foot strikes",))
    targets = transformed_targets(mixed, lambda p: np.asarray(p, float),
                                  mixed.contact_heights, gv, mixed.ground_z,
                                  mode=params.plant, lift=True)
    planted, _ = plant_feet(mixed, targets)
    return planted

