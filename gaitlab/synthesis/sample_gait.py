"""Parametric walking for the sample characters: smooth, periodic, feet that never slide.

Canonical lab axes (X forward, Y left, Z up), SI units, angles in radians unless a name
says ``_deg``.  A trial walks along +X at constant mean speed, from mid-walk to mid-walk.

How the motion is built (everything is a closed-form function of time, so its
derivatives can be taken as accurately as needed; everything is C2 in time, so the
inverse dynamics see no impulses):

1. **Normative curves.**  Hip flexion, knee flexion and ankle dorsiflexion over the gait
   cycle are Fourier series (8 harmonics) through key points of the published normal
   curves (Winter 2009, *Biomechanics and motor control of human movement*, 4th ed.,
   appendix A; Perry & Burnfield 2010, *Gait analysis*, 2nd ed.): hip +30 deg at heel
   strike to -8 deg at 55 %, knee 5 -> 18 deg (loading) -> 5 deg -> 60 deg swing peak at
   72 %, ankle 0 -> -5 -> +10 -> -15 deg.  The bent (crouched) style adds hip, knee and
   ankle flexion.  The hip's swing is scaled so that the normative leg's step matches
   the trial's (speed and step scale with the leg length: dynamic similarity).
2. **Centre of mass.**  The whole-body centre of mass is designed: forward at the mean
   speed plus a surge at twice the stride frequency (braking after heel strike,
   propulsion before the next), lateral sway towards the stance foot, vertical bob at
   twice the stride frequency (highest at mid-stance) about the highest mean the stance
   knees allow (at least ``knee_min`` of flexion).  The pelvis is placed under it by a
   fixed-point iteration on the limbs' offset (Fourier series, 30 harmonics); it takes up
   :data:`OFFSET_SHARE` of that offset's oscillation, so the ground reaction is the
   design's, smoothed.  Then the surge and sway are corrected (:data:`COP_ITERATIONS`
   Newton steps, :data:`COP_HARMONICS` harmonics) so that the centre of pressure the
   motion needs -- the inverted pendulum's, with the whole body's angular momentum about
   its centre of mass, ``p = c - (c_z F_h -/+ dL/dt) / F_z`` -- runs along the contact
   model's path, heel to toe under each foot (:meth:`GaitMotion.contact_cop`), as in
   measured walking.  Pelvis tilt, obliquity and rotation are small Fourier terms.
3. **Stance feet.**  A rigid sole rolls about its heel line (heel rocker), lies flat, then
   rolls about its toe line (toe rocker); the line it rolls about stays fixed on the
   floor, so a stance foot neither slides nor penetrates.  Each rocker's pitch is a
   monotonic septic in time, from the normative pitch at heel strike (rolling at the
   style's rate) to exactly flat at foot flat, and from flat at heel off to the style's
   toe-off pitch and roll.  Footprints are one step apart, alternately either side of
   the line of progression, toes out a few degrees, the heel where the normative leg
   puts it at heel strike.
4. **Swing feet.**  The leg follows the normative knee flexion and hip-to-ankle
   inclination plus septic joins (to the third derivative) from the stance state at toe
   off and to the stance state at the next heel strike, plus knee-flexion lifts (early,
   mid, late bumps, each found by bisection) wherever the sole would come closer to the
   floor than the clearance; the ankle's lateral position is a septic between the lanes;
   the foot's pitch is the normative one joined to the stance rolls at both ends.
5. **Legs** by analytic inverse kinematics (hip centre, ankle centre, knee in the plane of
   the foot's direction); **trunk, head and arms** by Fourier terms: trunk lean, its
   pitch at twice the stride frequency (:data:`TRUNK_PITCH`) and counter-rotation
   against the pelvis, arm swing opposite to the legs, elbows swinging -- the
   counter-balance that keeps the whole-body angular momentum about the centre of mass
   in the range of measured walking (Herr & Popovic 2008, *J Exp Biol* 211:467;
   :meth:`GaitMotion.angular_momentum`).  The erect style's timing: stance 60 % of the
   cycle at 1.35 m/s (Kirtley, Whittle & Jefferson 1985: 64.2 - 3.5 v %), heel rise at
   38 % (terminal stance, Perry & Burnfield 2010), the foot pitched 58 deg at toe off,
   close to the normative leg's, so the swing need not catch up as much.

Known limit: the foot is one rigid segment pivoting on its toe tip (no toe joint), so
its metatarsal heads rise earlier in push-off than a real forefoot's.  The dynamics stay
exactly consistent with the motion (see :mod:`gaitlab.synthesis.sample_physics`).

Joint rotations are segment-to-parent rotation matrices; the pelvis is
``Rz(rotation) Rx(obliquity) Ry(tilt)``; a joint built from angles uses
``Ry(.) Rx(.) Rz(.)`` (sagittal first).  Sign conventions of the reported angles are in
:data:`ANGLE_CONVENTIONS`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gaitlab.errors import ParameterError
from gaitlab.synthesis.sample_character import Character

__all__ = [
    "GaitStyle",
    "ERECT",
    "BENT",
    "STYLES",
    "GaitParameters",
    "trial_parameters",
    "Pose",
    "GaitMotion",
    "build_gait",
    "fourier_from_keypoints",
    "fourier_eval",
    "rot_x",
    "rot_y",
    "rot_z",
    "smoothstep5",
    "euler_yxz",
    "ANGLE_CONVENTIONS",
    "JOINTS",
]

# ------------------------------------------------------------------ normative curves
# (% of the gait cycle from heel strike, degrees); the last point repeats the first.
HIP_FLEXION = (
    (0, 30.0), (10, 27.0), (20, 19.0), (30, 10.0), (40, 1.0), (50, -6.0), (55, -8.0),
    (60, -5.0), (65, 3.0), (70, 13.0), (75, 22.0), (80, 29.0), (85, 33.0), (90, 33.5),
    (95, 32.0), (100, 30.0),
)
KNEE_FLEXION = (
    (0, 5.0), (5, 10.0), (12, 17.0), (16, 18.0), (25, 13.0), (35, 6.0), (40, 5.0),
    (45, 7.0), (50, 12.0), (55, 22.0), (62, 38.0), (68, 55.0), (72, 60.0), (76, 58.0),
    (80, 48.0), (85, 33.0), (88, 25.0), (92, 14.0), (96, 6.0), (100, 5.0),
)
ANKLE_DORSIFLEXION = (
    (0, 0.0), (5, -4.0), (8, -5.0), (15, 1.0), (30, 7.0), (45, 10.0), (50, 8.0), (55, 0.0),
    (62, -15.0), (68, -12.0), (75, -4.0), (85, 0.0), (95, 0.5), (100, 0.0),
)
N_HARMONICS = 8
#: Fractions of the swing over which the foot's pitch joins the toe-off roll and the
#: heel-strike roll.
PITCH_JOIN_TO = 0.4
PITCH_JOIN_HS = 0.35
#: Fraction of the swing over which the leg's length and inclination join the stance's.
LEG_JOIN = 0.45
#: Largest knee-flexion lift the swing may add to clear the floor, deg.
MAX_LIFT_DEG = 30.0
#: Harmonics of the pelvis-to-centre-of-mass offset, and the fixed-point iterations that
#: find it.
OFFSET_HARMONICS = 30
OFFSET_ITERATIONS = 5
#: Share of the offset's oscillation the pelvis takes up (its mean is taken up in full).
OFFSET_SHARE = 0.75
#: The trunk's pitch oscillation (twice the stride frequency): amplitude (deg) and phase
#: of its most forward lean (cycles).
TRUNK_PITCH = (2.0, 0.42)
#: Where the contact model's centre of pressure runs along the foot (:meth:`prior_cop`),
#: as fractions of the heel-to-toe distance: from this far in front of the heel line at
#: heel strike to this far towards the toe line at toe off.
COP_PATH = (0.0, 1.0)
#: Further iterations in which the centre of mass's surge and sway are corrected so that
#: the centre of pressure follows the contact model's path (see :func:`build_gait`).
COP_ITERATIONS = 4
#: Harmonics of that correction (the higher ones are left out: a smooth ground reaction).
COP_HARMONICS = 12

#: The joints whose rotations the motion gives (child segment in brackets).
JOINTS = (
    ("hip_r", "thigh_r"), ("knee_r", "shank_r"), ("ankle_r", "foot_r"),
    ("hip_l", "thigh_l"), ("knee_l", "shank_l"), ("ankle_l", "foot_l"),
    ("lumbar", "trunk"),
    ("shoulder_r", "upper_arm_r"), ("elbow_r", "forearm_r"),
    ("shoulder_l", "upper_arm_l"), ("elbow_l", "forearm_l"),
)

#: How the ``Ry Rx Rz`` angles (``euler_yxz``) of each joint read anatomically: the
#: factors turning (about y, about x, about z) into (flexion, adduction, internal
#: rotation) -- the same factors turn the child-axes joint moments into flexor,
#: adductor and internal-rotator moments.
ANGLE_CONVENTIONS: dict[str, tuple[str, tuple[float, float, float]]] = {
    "hip_r": ("flexion, adduction, internal rotation", (-1.0, 1.0, 1.0)),
    "hip_l": ("flexion, adduction, internal rotation", (-1.0, -1.0, -1.0)),
    "knee_r": ("flexion, adduction, internal rotation", (1.0, 1.0, 1.0)),
    "knee_l": ("flexion, adduction, internal rotation", (1.0, -1.0, -1.0)),
    "ankle_r": ("dorsiflexion, inversion, adduction", (-1.0, -1.0, 1.0)),
    "ankle_l": ("dorsiflexion, inversion, adduction", (-1.0, 1.0, -1.0)),
    "lumbar": ("flexion, left bending, left rotation", (1.0, -1.0, 1.0)),
    "shoulder_r": ("flexion, adduction, internal rotation", (-1.0, 1.0, 1.0)),
    "shoulder_l": ("flexion, adduction, internal rotation", (-1.0, -1.0, -1.0)),
    "elbow_r": ("flexion, -, -", (-1.0, 1.0, 1.0)),
    "elbow_l": ("flexion, -, -", (-1.0, -1.0, -1.0)),
}


def fourier_from_keypoints(points: tuple[tuple[float, float], ...],
                           n_harmonics: int = N_HARMONICS) -> np.ndarray:
    """Fourier coefficients ``[a0, a1..an, b1..bn]`` (degrees) of a periodic curve.

    The curve is the periodic cubic spline through ``points`` (per cent of the cycle,
    value), truncated to ``n_harmonics``; evaluate it with :func:`fourier_eval`.
    """
    from scipy.interpolate import CubicSpline

    x = np.array([p[0] for p in points], dtype=float) / 100.0
    y = np.array([p[1] for p in points], dtype=float)
    if x[0] != 0.0 or x[-1] != 1.0 or y[0] != y[-1]:
        raise ParameterError("points", points, "key points from 0 to 100 % with equal ends")
    m = 512
    v = CubicSpline(x, y, bc_type="periodic")(np.arange(m) / m)
    c = np.fft.rfft(v) / m
    n = n_harmonics
    return np.concatenate([[c[0].real], 2.0 * c[1:n + 1].real, -2.0 * c[1:n + 1].imag])


def fourier_eval(coef: np.ndarray, phase: np.ndarray) -> np.ndarray:
    """Value of the Fourier series ``coef`` at ``phase`` (cycles; period 1)."""
    n = (len(coef) - 1) // 2
    k = np.arange(1, n + 1)
    w = 2.0 * np.pi * np.multiply.outer(np.asarray(phase, dtype=float), k)
    return coef[0] + np.cos(w) @ coef[1:n + 1] + np.sin(w) @ coef[n + 1:]


_HIP = fourier_from_keypoints(HIP_FLEXION)
_KNEE = fourier_from_keypoints(KNEE_FLEXION)
_ANKLE = fourier_from_keypoints(ANKLE_DORSIFLEXION)


# ------------------------------------------------------------------ small helpers
def _c_s(a):
    a = np.asarray(a, dtype=float)
    return np.cos(a), np.sin(a)


def rot_x(a) -> np.ndarray:
    """Rotations about x by ``a`` (rad), ``(..., 3, 3)``."""
    c, s = _c_s(a)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1),
                     np.stack([z, s, c], -1)], -2)


def rot_y(a) -> np.ndarray:
    """Rotations about y by ``a`` (rad), ``(..., 3, 3)``."""
    c, s = _c_s(a)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1),
                     np.stack([-s, z, c], -1)], -2)


def rot_z(a) -> np.ndarray:
    """Rotations about z by ``a`` (rad), ``(..., 3, 3)``."""
    c, s = _c_s(a)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1),
                     np.stack([z, z, o], -1)], -2)


def euler_yxz(r: np.ndarray) -> np.ndarray:
    """Angles ``(about y, about x, about z)`` (rad) with ``r = Ry Rx Rz``, ``(..., 3)``."""
    ax = np.arcsin(np.clip(-r[..., 1, 2], -1.0, 1.0))
    ay = np.arctan2(r[..., 0, 2], r[..., 2, 2])
    az = np.arctan2(r[..., 1, 0], r[..., 1, 1])
    return np.stack([ay, ax, az], -1)


def smoothstep5(x) -> np.ndarray:
    """``6x^5 - 15x^4 + 10x^3`` on [0, 1] (0 below, 1 above): C2 from 0 to 1."""
    x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


_HERMITE: dict[int, np.ndarray] = {}


def _hermite_basis(m: int) -> np.ndarray:
    """Coefficients ``(2m, 2m)`` turning end conditions (value and m-1 derivatives at
    s = 0, then at s = 1) into the polynomial's coefficients of s^0 .. s^(2m-1)."""
    if m not in _HERMITE:
        n = 2 * m
        a = np.zeros((n, n))
        for j in range(m):  # d^j/ds^j at s = 0 and s = 1
            for k in range(j, n):
                c = float(np.prod(np.arange(k - j + 1, k + 1)))  # k! / (k-j)!
                a[m + j, k] = c
                if k == j:
                    a[j, k] = c
        _HERMITE[m] = np.linalg.inv(a)
    return _HERMITE[m]


def _hermite(s, start: np.ndarray, end: np.ndarray, duration: float) -> np.ndarray:
    """Hermite polynomial on s in [0, 1] (time = s x ``duration``), unclipped.

    start / end: ``(m, d)`` value and the first m-1 time derivatives of d channels at
    each end (m = 3: quintic, m = 4: septic).  Returns ``(..., d)``.
    """
    m = start.shape[0]
    scale = duration ** np.arange(m)[:, None]
    cond = np.concatenate([start * scale, end * scale], 0)  # (2m, d)
    coef = _hermite_basis(m) @ cond
    s = np.asarray(s, dtype=float)
    powers = s[..., None] ** np.arange(2 * m)
    return powers @ coef


def _derivatives(f, x0: float, h: float) -> np.ndarray:
    """Value and first three derivatives ``(4, ...)`` of ``f`` at ``x0`` (five-point
    central differences with step ``h``)."""
    v = [np.asarray(f(x0 + k * h), dtype=float) for k in (-2, -1, 0, 1, 2)]
    return np.stack([
        v[2],
        (v[0] - 8 * v[1] + 8 * v[3] - v[4]) / (12 * h),
        (-v[0] + 16 * v[1] - 30 * v[2] + 16 * v[3] - v[4]) / (12 * h * h),
        (-v[0] + 2 * v[1] - 2 * v[3] + v[4]) / (2 * h**3),
    ])


def _lifts(s) -> np.ndarray:
    """Early, mid and late swing bumps ``(..., 3)``, each 1 at its peak (s = 0.25, 0.5,
    0.75) and flat to the second derivative at s = 0 and 1."""
    s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
    a, b = s**3, (1.0 - s) ** 3
    k = 9
    norm = 0.25**3 * 0.75**k
    return np.stack([a * (1.0 - s) ** k / norm, 64.0 * a * b, s**k * b / norm], -1)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _deg(x: float) -> float:
    return float(np.deg2rad(x))


# ------------------------------------------------------------------ styles, parameters
@dataclass(frozen=True)
class GaitStyle:
    """A way of walking; angles in degrees, phases as fractions of the gait cycle.

    duty: stance fraction (toe off); foot_flat / heel_off: phases at which the foot
    becomes flat and its heel rises.  heel_strike_rate (deg/s): how fast the foot rolls
    onto the floor as the heel strikes; toe_off_pitch (deg) and toe_off_rate (deg/s): the
    foot's pitch and roll rate as the toe leaves it (negative: toe down).
    hip/knee/ankle_offset: added to the normative curves (knee and ankle offsets in full
    in stance, a quarter of them in swing).  pelvis_tilt (mean, anterior positive) and
    the amplitudes of its tilt, obliquity and rotation; trunk_lean: forward lean of the
    trunk in the lab; trunk_counter: trunk rotation / pelvis rotation (negative:
    opposite).  arm_swing / arm_flexion / arm_abduction / elbow_flexion / elbow_swing:
    shoulder and elbow terms.  The centre of mass: surge (m) forward oscillation at twice
    the stride frequency, surge_phase its phase; bob (m) vertical oscillation at twice
    the stride frequency, highest at bob_phase (mid-stance); sway (m) lateral.  toe_out;
    step_width (fraction of stature); clearance (m): least sole clearance at mid-swing;
    knee_min: least stance knee flexion (deg); froude_speed: speed / sqrt(g x leg length)
    and step_ratio: step length / leg length (leg length: standing hip height), which
    scale the walk to the character's legs (dynamic similarity); foot_shift: footprints
    moved forwards from where the normative leg puts them, per metre of leg length
    (brings the centre of pressure back under the foot in late stance).
    """

    name: str
    duty: float
    foot_flat: float
    heel_off: float
    heel_strike_rate: float
    toe_off_pitch: float
    toe_off_rate: float
    hip_offset: float
    knee_offset: float
    ankle_offset: float
    pelvis_tilt: float
    tilt_amplitude: float
    obliquity: float
    rotation: float
    trunk_lean: float
    trunk_counter: float
    arm_swing: float
    arm_flexion: float
    arm_abduction: float
    elbow_flexion: float
    elbow_swing: float
    surge: float
    surge_phase: float
    bob: float
    bob_phase: float
    sway: float
    toe_out: float
    step_width: float
    clearance: float
    knee_min: float
    froude_speed: float
    step_ratio: float
    foot_shift: float = 0.0
    description: str = ""


ERECT = GaitStyle(
    name="erect", duty=0.60, foot_flat=0.08, heel_off=0.38, heel_strike_rate=-350.0,
    toe_off_pitch=-58.0, toe_off_rate=-500.0, hip_offset=0.0, knee_offset=0.0,
    ankle_offset=0.0, pelvis_tilt=10.0, tilt_amplitude=1.5, obliquity=4.0, rotation=4.0,
    trunk_lean=3.0, trunk_counter=-2.0, arm_swing=20.0, arm_flexion=4.0, arm_abduction=7.0,
    elbow_flexion=20.0, elbow_swing=10.0, surge=0.012, surge_phase=0.02, bob=0.017,
    bob_phase=0.27, sway=0.022,
    toe_out=6.0, step_width=0.06, clearance=0.012, knee_min=8.0, froude_speed=0.44,
    step_ratio=0.72,
    description="normal upright walking",
)

BENT = GaitStyle(
    name="bent", duty=0.65, foot_flat=0.10, heel_off=0.32, heel_strike_rate=-150.0,
    toe_off_pitch=-40.0, toe_off_rate=-200.0, hip_offset=14.0, knee_offset=24.0,
    ankle_offset=18.0, pelvis_tilt=18.0, tilt_amplitude=1.5, obliquity=3.0, rotation=3.5,
    trunk_lean=24.0, trunk_counter=-1.4, arm_swing=10.0, arm_flexion=8.0,
    arm_abduction=9.0, elbow_flexion=35.0, elbow_swing=8.0, surge=0.008, surge_phase=0.02,
    bob=0.012, bob_phase=0.30, sway=0.026, toe_out=8.0, step_width=0.07, clearance=0.012,
    knee_min=24.0, froude_speed=0.31, step_ratio=0.60, foot_shift=0.085,
    description="crouched walking: hips and knees flexed, trunk leaning forward",
)

STYLES = {s.name: s for s in (ERECT, BENT)}


@dataclass(frozen=True)
class GaitParameters:
    """One trial's walking: the style, its speed and period, and where it starts.

    speed_m_s: mean forward speed; period_s: gait-cycle duration (two steps);
    step_width_m: lateral distance between the two footprint lines; start_phase: the
    right leg's phase (cycles) at t = 0; x_start_m: centre-of-mass X at t = 0;
    foot_shift_m: footprints moved forwards from where the normative leg puts them;
    scales: per-trial multipliers of the style's amplitudes (seeded variation);
    seed: the seed that drew them (None: the style's nominal walk).
    """

    style: GaitStyle
    speed_m_s: float
    period_s: float
    step_width_m: float
    start_phase: float
    x_start_m: float
    foot_shift_m: float = 0.0
    scales: dict[str, float] = field(default_factory=dict)
    seed: int | None = None

    @property
    def stride_m(self) -> float:
        return self.speed_m_s * self.period_s

    def to_dict(self) -> dict[str, Any]:
        st = {k: getattr(self.style, k) for k in self.style.__dataclass_fields__}
        return {
            "style": st, "speed_m_s": self.speed_m_s, "period_s": self.period_s,
            "stride_m": self.stride_m, "step_width_m": self.step_width_m,
            "start_phase": self.start_phase, "x_start_m": self.x_start_m,
            "foot_shift_m": self.foot_shift_m, "scales": dict(self.scales), "seed": self.seed,
        }


def trial_parameters(style: GaitStyle, character: Character, seed: int | None = None,
                     start_phase: float = 0.3, x_start_m: float = 0.3) -> GaitParameters:
    """The parameters of one trial of ``style`` for ``character``.

    Speed and step length scale with the leg (hip height when standing, L): speed
    ``froude_speed x sqrt(g L)``, step ``step_ratio x L``.  With a ``seed`` (NumPy's
    PCG64, the same on every platform) speed, cadence, step width and the style's
    amplitudes vary by a few per cent, so two trials differ slightly.
    """
    leg = character.dimensions["hip_height"]
    speed = style.froude_speed * np.sqrt(9.81 * leg)
    step = style.step_ratio * leg
    period = 2.0 * step / speed
    width = style.step_width * character.stature_m
    scales = {"arm_swing": 1.0, "surge": 1.0, "bob": 1.0, "sway": 1.0, "trunk_lean": 1.0,
              "obliquity": 1.0, "rotation": 1.0}
    if seed is not None:
        rng = np.random.default_rng(seed)
        e = np.clip(rng.standard_normal(3 + len(scales)), -2.0, 2.0)
        speed *= 1.0 + 0.025 * e[0]
        period *= 1.0 + 0.015 * e[1]
        width *= 1.0 + 0.06 * e[2]
        for i, k in enumerate(sorted(scales)):
            scales[k] = float(1.0 + 0.06 * e[3 + i])
    return GaitParameters(style=style, speed_m_s=float(speed), period_s=float(period),
                          step_width_m=float(width), start_phase=float(start_phase),
                          x_start_m=float(x_start_m), foot_shift_m=float(style.foot_shift * leg),
                          scales=scales, seed=seed)


# ------------------------------------------------------------------ the motion
@dataclass(frozen=True, eq=False)
class Pose:
    """Every segment's pose at ``time`` (s): ``rotation[seg]`` ``(n, 3, 3)`` (columns:
    segment axes in lab axes), ``origin[seg]`` ``(n, 3)`` m, and ``joint[name]`` the
    child-to-parent rotation ``(n, 3, 3)`` of each joint of :data:`JOINTS`."""

    time: np.ndarray
    rotation: dict[str, np.ndarray]
    origin: dict[str, np.ndarray]
    joint: dict[str, np.ndarray]

    def point(self, segment: str, local: np.ndarray) -> np.ndarray:
        """A point fixed in ``segment`` (``(3,)`` or ``(m, 3)`` local) in lab axes."""
        local = np.asarray(local, dtype=float)
        r, o = self.rotation[segment], self.origin[segment]
        if local.ndim == 1:
            return o + r @ local
        return o[:, None, :] + np.einsum("nij,mj->nmi", r, local)


_SIDES = {"r": (0.0, -1.0), "l": (0.5, 1.0)}  # phase offset, lateral sign


class GaitMotion:
    """A character walking with :class:`GaitParameters`; built by :func:`build_gait`.

    :meth:`pose` evaluates every segment at any times (vectorised); :meth:`markers` the
    virtual markers; :meth:`stances` the contact timing of each foot.
    """

    def __init__(self, character: Character, params: GaitParameters):
        self.character = character
        self.params = params
        st = params.style
        sc = params.scales
        self.T = params.period_s
        self.v = params.speed_m_s
        self.S = params.stride_m
        seg = {s.name: s for s in character.segments}
        self.seg = seg
        self.lt = character.dimensions["thigh"]
        self.ls = character.dimensions["shank"]
        self.hip_local = {s: seg[f"thigh_{s}"].offset for s in "rl"}
        self.foot = character.foot
        self.q_heel = np.array([self.foot.heel_x, 0.0, self.foot.sole_z])
        self.q_toe = np.array([self.foot.toe_x, 0.0, self.foot.sole_z])
        self.ankle_height = -self.foot.sole_z
        self.yaw = {"r": -_deg(st.toe_out), "l": _deg(st.toe_out)}
        self.lane = {"r": -params.step_width_m / 2.0, "l": params.step_width_m / 2.0}
        self.amp = {
            "tilt": _deg(st.pelvis_tilt), "tilt_amp": _deg(st.tilt_amplitude),
            "obliquity": _deg(st.obliquity) * sc.get("obliquity", 1.0),
            "rotation": _deg(st.rotation) * sc.get("rotation", 1.0),
            "trunk_lean": _deg(st.trunk_lean) * sc.get("trunk_lean", 1.0),
            "arm_swing": _deg(st.arm_swing) * sc.get("arm_swing", 1.0),
            "surge": st.surge * sc.get("surge", 1.0),
            "bob": st.bob * sc.get("bob", 1.0),
            "sway": st.sway * sc.get("sway", 1.0),
        }
        # set by build_gait from the normative leg
        self.hip_scale = 1.0
        self.rocker_fix: dict[str, np.ndarray] = {}
        self.knee_min = _deg(st.knee_min)  # least stance knee flexion
        # filled by build_gait, in this order
        self.footprint_x0: dict[str, float] = {}
        self.z_mean = 0.0
        self.offset_coef = np.zeros((3, 2 * OFFSET_HARMONICS + 1))
        # the centre of mass's periodic forward and lateral motion (Fourier series):
        # the style's surge and sway, corrected by build_gait
        ph = np.arange(720) / 720.0
        self.com_coef = _fourier_fit(np.stack([
            self.amp["surge"] * np.sin(4.0 * np.pi * (ph - st.surge_phase)),
            -self.amp["sway"] * np.sin(2.0 * np.pi * (ph - 0.03))], -1))
        self.swing_fix: dict[str, dict[str, np.ndarray]] = {}
        self.notes: list[str] = []

    # -------------------------------------------------------------- time and phase
    def phase(self, t) -> np.ndarray:
        """The right leg's gait phase (cycles) at ``t`` (s)."""
        return np.asarray(t, dtype=float) / self.T + self.params.start_phase

    def foot_phase(self, side: str, t) -> tuple[np.ndarray, np.ndarray]:
        """(cycle index k, phase u in [0, 1)) of ``side``'s own cycle (heel strike at 0)."""
        p = self.phase(t) - _SIDES[side][0]
        k = np.floor(p)
        return k.astype(int), p - k

    def time_of(self, side: str, k, u) -> np.ndarray:
        """The time (s) of phase ``u`` of cycle ``k`` of ``side``."""
        return (np.asarray(k, dtype=float) + u + _SIDES[side][0]
                - self.params.start_phase) * self.T

    # -------------------------------------------------------------- normative curves
    def _stance_weight(self, u) -> np.ndarray:
        """1 in stance, 1/4 in swing, smooth: how much of the bent style's knee offset."""
        return 0.625 + 0.375 * np.cos(2.0 * np.pi * (np.asarray(u) - 0.28))

    def hip_curve(self, u) -> np.ndarray:
        """Hip flexion (rad): the normative curve, its swing about the mean scaled by
        :attr:`hip_scale` (fitted to the trial's step length), plus the style's offset."""
        h = fourier_eval(_HIP, u)
        return np.deg2rad(_HIP[0] + self.hip_scale * (h - _HIP[0])
                          + self.params.style.hip_offset)

    def knee_curve(self, u) -> np.ndarray:
        st = self.params.style
        w = self._stance_weight(u) if st.knee_offset else 0.0
        return np.deg2rad(fourier_eval(_KNEE, u) + st.knee_offset * w)

    def ankle_curve(self, u) -> np.ndarray:
        st = self.params.style
        w = self._stance_weight(u) if st.ankle_offset else 0.0
        return np.deg2rad(fourier_eval(_ANKLE, u) + st.ankle_offset * w)

    # -------------------------------------------------------------- pelvis
    def pelvis_angles(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(tilt, obliquity, rotation) in rad at ``t``."""
        ph = self.phase(t)
        a = self.amp
        tilt = a["tilt"] + a["tilt_amp"] * np.cos(4.0 * np.pi * (ph - 0.45))
        obl = -a["obliquity"] * np.sin(2.0 * np.pi * (ph + 0.05))
        rot = a["rotation"] * np.cos(2.0 * np.pi * ph)
        return tilt, obl, rot

    def pelvis_rotation(self, t) -> np.ndarray:
        tilt, obl, rot = self.pelvis_angles(t)
        return rot_z(rot) @ rot_x(obl) @ rot_y(tilt)

    def com_design(self, t) -> np.ndarray:
        """The designed whole-body centre of mass ``(n, 3)`` m: forward at the mean speed
        plus the surge, sideways the sway (periodic Fourier series, :attr:`com_coef`:
        first the style's sinusoids -- surge at twice the stride frequency, braking after
        heel strike, push-off before the next; sway towards the stance foot -- then
        corrected by :func:`build_gait` so that the centre of pressure the motion needs
        runs along the contact model's path), and the bob (twice the stride frequency,
        highest at mid-stance) about the highest mean height the stance legs allow."""
        t = np.asarray(t, dtype=float)
        ph = self.phase(t)
        st = self.params.style
        a = self.amp
        x = self.params.x_start_m + self.v * t + fourier_eval(self.com_coef[0], ph)
        y = fourier_eval(self.com_coef[1], ph)
        z = self.z_mean + a["bob"] * np.cos(4.0 * np.pi * (ph - st.bob_phase))
        return np.stack([x, y, z], -1)

    def pelvis_origin(self, t) -> np.ndarray:
        """Pelvis origin ``(n, 3)`` m: the designed centre of mass minus the offset of the
        centre of mass from the pelvis origin (periodic, Fourier series found by
        :func:`build_gait`)."""
        return self.com_design(t) - _offset(self, t)

    def hip_centre(self, side: str, t, rp=None, origin=None) -> np.ndarray:
        rp = self.pelvis_rotation(t) if rp is None else rp
        origin = self.pelvis_origin(t) if origin is None else origin
        return origin + rp @ self.hip_local[side]

    # -------------------------------------------------------------- stance foot
    def foot_rotation(self, side: str, pitch) -> np.ndarray:
        """The foot's rotation: toes out by the style's angle, pitched by ``pitch`` (toe up
        positive), never rolled."""
        return rot_z(np.full_like(np.asarray(pitch, dtype=float), self.yaw[side])) @ rot_y(
            -np.asarray(pitch, dtype=float))

    def footprint(self, side: str, k) -> np.ndarray:
        """Ankle centre of the flat foot of stance ``k``, ``(n, 3)``."""
        k = np.asarray(k, dtype=float)
        x = self.footprint_x0[side] + k * self.S
        return np.stack([x, np.full_like(x, self.lane[side]),
                         np.full_like(x, self.ankle_height)], -1)

    def normative_pitch(self, u) -> np.ndarray:
        """The normative leg's foot pitch (rad, toe up positive) at phase ``u``: thigh
        angle minus knee flexion plus ankle dorsiflexion (the same for both feet)."""
        u = np.asarray(u, dtype=float)
        t = self.time_of("r", 0, u)
        tilt, _, _ = self.pelvis_angles(t)
        return self.hip_curve(u) - tilt - self.knee_curve(u) + self.ankle_curve(u)

    def stance_pitch(self, u, piece: str) -> np.ndarray:
        """Foot pitch (rad) in stance at phase ``u`` by one of its pieces (unclipped).

        Each rocker is a septic in time, monotonic: the heel rocker from the normative
        pitch at heel strike, rolling steadily at the style's heel-strike rate, to exactly
        flat (to the third derivative) at foot flat; the toe rocker from flat at heel off
        to the style's toe-off pitch and steady roll rate.
        """
        st = self.params.style
        u = np.asarray(u, dtype=float)
        if piece == "flat":
            return np.zeros_like(u)
        fix = self.rocker_fix[piece]
        zero = np.zeros_like(fix)
        if piece == "heel":
            return _hermite(u / st.foot_flat, fix, zero, st.foot_flat)[..., 0]
        span = st.duty - st.heel_off
        return _hermite((u - st.heel_off) / span, zero, fix, span)[..., 0]

    def stance_pose(self, side: str, k, u, piece: str) -> tuple[np.ndarray, np.ndarray]:
        """(foot rotation, ankle centre) in stance ``k`` at phase ``u`` by ``piece``."""
        theta = self.stance_pitch(u, piece)
        r = self.foot_rotation(side, theta)
        a0 = self.footprint(side, k)
        if piece == "flat":
            return r, a0
        q = self.q_heel if piece == "heel" else self.q_toe
        flat = rot_z(self.yaw[side]) @ q
        return r, a0 + flat - r @ q

    # -------------------------------------------------------------- swing foot
    def normative_ankle(self, side: str, t, u) -> np.ndarray:
        """Ankle centre ``(n, 3)`` of the normative leg (hip, knee curves) hung from the
        moving hip, in the sagittal plane: where the footprints are put."""
        tilt, _, _ = self.pelvis_angles(t)
        th = self.hip_curve(u) - tilt
        sh = th - self.knee_curve(u)
        hip = self.hip_centre(side, t)
        fx = self.lt * np.sin(th) + self.ls * np.sin(sh)
        fz = -(self.lt * np.cos(th) + self.ls * np.cos(sh))
        return np.stack([hip[..., 0] + fx, np.full_like(fx, self.lane[side]),
                         hip[..., 2] + fz], -1)

    def leg_state(self, side: str, t, ankle: np.ndarray) -> np.ndarray:
        """(knee flexion, leg inclination, ankle y) ``(n, 3)`` of an ankle position: the
        knee angle the hip-ankle distance needs and the hip-to-ankle line's forward angle
        from the vertical in the sagittal plane (rad), the ankle's lateral position (m)."""
        hip = self.hip_centre(side, t)
        d = ankle - hip
        return np.stack([self.knee_angle(side, hip, ankle),
                         np.arctan2(d[..., 0], -d[..., 2]), ankle[..., 1]], -1)

    def leg_length(self, knee) -> np.ndarray:
        """Hip-ankle distance (m) at knee flexion ``knee`` (rad)."""
        lt, ls = self.lt, self.ls
        return np.sqrt(lt * lt + ls * ls + 2 * lt * ls * np.cos(knee))

    def normative_leg(self, t, u) -> np.ndarray:
        """(knee flexion, leg inclination) ``(n, 2)`` of the normative leg at ``t``."""
        tilt, _, _ = self.pelvis_angles(t)
        th = self.hip_curve(u) - tilt
        knee = self.knee_curve(u)
        sh = th - knee
        fx = self.lt * np.sin(th) + self.ls * np.sin(sh)
        fz = -(self.lt * np.cos(th) + self.ls * np.cos(sh))
        return np.stack([knee, np.arctan2(fx, -fz)], -1)

    def _swing_states(self, side: str) -> dict[str, np.ndarray]:
        """Value and first three time derivatives of what the swing must join at toe off
        (cycle 0) and at the next heel strike: (knee flexion, inclination, ankle y) of the
        stance model minus the normative leg's (y: itself), ``(4, 3)``, and the stance
        pitch minus the normative pitch at heel strike, ``(4, 1)``."""
        st = self.params.style
        out = {}
        for name, u_end, k_stance, piece in (("to", st.duty, 0, "toe"), ("hs", 1.0, 1, "heel")):
            t_end = float(self.time_of(side, 0, u_end))

            def gap(tt, k_stance=k_stance, piece=piece):
                tt = np.atleast_1d(tt)
                u = self.phase(tt) - _SIDES[side][0]
                _, a = self.stance_pose(side, np.full(u.shape, k_stance), u - k_stance, piece)
                v = self.leg_state(side, tt, a)
                v[:, :2] -= self.normative_leg(tt, u)
                return v[0]

            out[name] = _derivatives(gap, t_end, 2e-4 * self.T)
        for name, u_end, k_stance, piece in (("pitch_to", st.duty, 0, "toe"),
                                             ("pitch_hs", 1.0, 1, "heel")):
            t_end = float(self.time_of(side, 0, u_end))

            def pitch_gap(tt, k_stance=k_stance, piece=piece):
                u = self.phase(np.atleast_1d(tt)) - _SIDES[side][0]
                return (self.stance_pitch(u - k_stance, piece)[0]
                        - self.normative_pitch(u)[0])

            out[name] = _derivatives(pitch_gap, t_end, 2e-4 * self.T)[:, None]
        return out

    def swing_pose(self, side: str, t, u) -> tuple[np.ndarray, np.ndarray]:
        """(foot rotation, ankle centre) in swing at times ``t`` (phase ``u``).

        The leg moves as the normative one (knee flexion and hip-to-ankle inclination)
        plus septic joins from the stance model's state at toe off and to
        its state at the next heel strike (to the third derivative, each over
        :data:`LEG_JOIN` of the swing), plus knee-flexion lifts
        (early, mid, late swing bumps, flat to the second derivative at both ends) where
        the sole would not clear the floor; the ankle's lateral position is a septic
        Hermite between the footprints' lanes.  The foot's pitch is the normative one,
        joined to the toe-off roll over the first :data:`PITCH_JOIN_TO` of the swing and to
        the heel-strike roll over the last :data:`PITCH_JOIN_HS` (septic joins).
        """
        return self._swing_ankle(self._swing_parts(side, t, u), self.swing_fix[side]["lift"])

    def _swing_parts(self, side: str, t, u) -> dict[str, np.ndarray]:
        """Everything of the swing pose but the lifts (see :meth:`swing_pose`)."""
        st = self.params.style
        fix = self.swing_fix[side]
        duration = (1.0 - st.duty) * self.T
        s = (np.asarray(u, dtype=float) - st.duty) / (1.0 - st.duty)
        y = _hermite(s, fix["to"][:, 2:], fix["hs"][:, 2:], duration)[..., 0]
        zero = np.zeros_like(fix["to"][:, :2])
        x0 = np.minimum(s / LEG_JOIN, 1.0)
        x1 = np.maximum((s - (1.0 - LEG_JOIN)) / LEG_JOIN, 0.0)
        c = (_hermite(x0, fix["to"][:, :2], zero, LEG_JOIN * duration)
             + _hermite(x1, zero, fix["hs"][:, :2], LEG_JOIN * duration))
        leg = self.normative_leg(t, u)
        zero = np.zeros_like(fix["pitch_to"])
        x0 = np.minimum(s / PITCH_JOIN_TO, 1.0)
        x1 = np.maximum((s - (1.0 - PITCH_JOIN_HS)) / PITCH_JOIN_HS, 0.0)
        join = (_hermite(x0, fix["pitch_to"], zero, PITCH_JOIN_TO * duration)
                + _hermite(x1, zero, fix["pitch_hs"], PITCH_JOIN_HS * duration))
        return {"knee": leg[..., 0] + c[..., 0], "incl": leg[..., 1] + c[..., 1], "y": y,
                "hip": self.hip_centre(side, t), "lifts": _lifts(s),
                "rot": self.foot_rotation(side, self.normative_pitch(u) + join[..., 0])}

    def _swing_ankle(self, parts: dict[str, np.ndarray], lift: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
        """(foot rotation, ankle centre) of the swing from its parts and the lifts (rad)."""
        knee = parts["knee"] + parts["lifts"] @ lift
        d = self.leg_length(knee)
        hip, y, incl = parts["hip"], parts["y"], parts["incl"]
        dy = y - hip[..., 1]
        r = np.sqrt(d * d - dy * dy)
        ankle = np.stack([hip[..., 0] + r * np.sin(incl), y,
                          hip[..., 2] - r * np.cos(incl)], -1)
        return parts["rot"], ankle

    # -------------------------------------------------------------- whole foot
    def foot_pose(self, side: str, t) -> tuple[np.ndarray, np.ndarray]:
        """(rotation ``(n, 3, 3)``, ankle centre ``(n, 3)``) of ``side``'s foot at ``t``."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        st = self.params.style
        k, u = self.foot_phase(side, t)
        rot = np.empty((t.size, 3, 3))
        ank = np.empty((t.size, 3))
        pieces = (("heel", u < st.foot_flat), ("flat", (u >= st.foot_flat) & (u < st.heel_off)),
                  ("toe", (u >= st.heel_off) & (u < st.duty)))
        for piece, m in pieces:
            if m.any():
                rot[m], ank[m] = self.stance_pose(side, k[m], u[m], piece)
        m = u >= st.duty
        if m.any():
            rot[m], ank[m] = self.swing_pose(side, t[m], u[m])
        return rot, ank

    # -------------------------------------------------------------- legs (IK)
    def leg(self, side: str, hip: np.ndarray, ankle: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(thigh rotation, shank rotation, knee centre) from hip and ankle centres.

        The knee lies in the plane through the hip-ankle line and the foot's direction,
        in front of it.  Raises :class:`ValueError` when the leg cannot reach.
        """
        d_vec = ankle - hip
        d = np.linalg.norm(d_vec, axis=-1)
        lt, ls = self.lt, self.ls
        if not np.all(np.isfinite(d)) or np.any(d > lt + ls) or np.any(d < abs(lt - ls)):
            raise ValueError(f"leg {side}: hip-ankle distance {d.min():.3f}-{d.max():.3f} m "
                             f"out of reach ({lt + ls:.3f} m)")
        u = d_vec / d[:, None]
        fwd = np.array([np.cos(self.yaw[side]), np.sin(self.yaw[side]), 0.0])
        w = _unit(fwd - (u @ fwd)[:, None] * u)
        cos_a = (lt * lt + d * d - ls * ls) / (2.0 * lt * d)
        alpha = np.arccos(np.clip(cos_a, -1.0, 1.0))
        knee = hip + lt * (np.cos(alpha)[:, None] * u + np.sin(alpha)[:, None] * w)
        y = _unit(np.cross(w, u))
        zt = (hip - knee) / lt
        zs = (knee - ankle) / ls
        rt = np.stack([np.cross(y, zt), y, zt], -1)
        rs = np.stack([np.cross(y, zs), y, zs], -1)
        return rt, rs, knee

    def knee_angle(self, side: str, hip: np.ndarray, ankle: np.ndarray) -> np.ndarray:
        """Knee flexion (rad) the leg needs between ``hip`` and ``ankle``."""
        d = np.linalg.norm(ankle - hip, axis=-1)
        lt, ls = self.lt, self.ls
        c = (d * d - lt * lt - ls * ls) / (2.0 * lt * ls)
        return np.arccos(np.clip(c, -1.0, 1.0))

    # -------------------------------------------------------------- everything
    def pose(self, t) -> Pose:
        """Every segment's pose at ``t`` (s, scalar or array)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        seg = self.seg
        ph = self.phase(t)
        st = self.params.style
        a = self.amp
        rot: dict[str, np.ndarray] = {}
        org: dict[str, np.ndarray] = {}
        joint: dict[str, np.ndarray] = {}
        rp = self.pelvis_rotation(t)
        po = self.pelvis_origin(t)
        rot["pelvis"], org["pelvis"] = rp, po
        for s in "rl":
            hip = self.hip_centre(s, t, rp, po)
            rf, ankle = self.foot_pose(s, t)
            rt, rs, knee = self.leg(s, hip, ankle)
            rot[f"thigh_{s}"], org[f"thigh_{s}"] = rt, hip
            rot[f"shank_{s}"], org[f"shank_{s}"] = rs, knee
            rot[f"foot_{s}"], org[f"foot_{s}"] = rf, ankle
        # trunk: lean in the lab, counter-rotating, kept upright sideways
        tilt, obl, prot = self.pelvis_angles(t)
        lean = a["trunk_lean"] + _deg(TRUNK_PITCH[0]) * np.cos(4.0 * np.pi * (ph - TRUNK_PITCH[1]))
        r_lumbar = rot_y(lean - tilt) @ rot_x(-0.8 * obl) @ rot_z(st.trunk_counter * prot)
        rot["trunk"] = rp @ r_lumbar
        org["trunk"] = po + rp @ seg["trunk"].offset
        rot["head"] = rot["trunk"]
        org["head"] = org["trunk"] + rot["trunk"] @ seg["head"].offset
        for s, lag, sign in (("r", 0.0, -1.0), ("l", 0.5, 1.0)):
            flex = _deg(st.arm_flexion) + a["arm_swing"] * np.cos(2 * np.pi * (ph - lag - 0.55))
            elbow = _deg(st.elbow_flexion) + _deg(st.elbow_swing) * np.cos(
                2 * np.pi * (ph - lag - 0.6))
            r_sh = rot_y(-flex) @ rot_x(sign * -_deg(st.arm_abduction))
            rot[f"upper_arm_{s}"] = rot["trunk"] @ r_sh
            org[f"upper_arm_{s}"] = org["trunk"] + rot["trunk"] @ seg[f"upper_arm_{s}"].offset
            rot[f"forearm_{s}"] = rot[f"upper_arm_{s}"] @ rot_y(-elbow)
            org[f"forearm_{s}"] = org[f"upper_arm_{s}"] + rot[f"upper_arm_{s}"] @ seg[
                f"forearm_{s}"].offset
            rot[f"hand_{s}"] = rot[f"forearm_{s}"]
            org[f"hand_{s}"] = org[f"forearm_{s}"] + rot[f"forearm_{s}"] @ seg[
                f"hand_{s}"].offset
        for name, child in JOINTS:
            parent = seg[child].parent
            joint[name] = np.swapaxes(rot[parent], -1, -2) @ rot[child]
        return Pose(time=t, rotation=rot, origin=org, joint=joint)

    def angular_momentum(self, t, h: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
        """(whole-body centre of mass ``(n, 3)`` m, angular momentum about it ``(n, 3)``
        kg·m²/s) at ``t``: every segment's ``m (r - c) x (v - v_c) + I w`` (velocities by
        central differences over ``h`` s; inertias as the physics uses them, the
        diagonal in the segment's axes)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        poses = [self.pose(t + k * h) for k in (-1, 0, 1)]
        segs = self.character.segments
        mass = np.array([sg.mass_kg for sg in segs])
        pts = [np.stack([p.point(sg.name, sg.com) for sg in segs]) for p in poses]
        com = np.einsum("s,sni->ni", mass, pts[1]) / mass.sum()
        vel = (pts[2] - pts[0]) / (2.0 * h)
        v_c = np.einsum("s,sni->ni", mass, vel) / mass.sum()
        out = np.einsum("s,sni->ni", mass, np.cross(pts[1] - com, vel - v_c))
        for sg in segs:
            r0, r, r1 = (p.rotation[sg.name] for p in poses)
            w = (r1 - r0) / (2.0 * h) @ np.swapaxes(r, -1, -2)
            omega = 0.5 * np.stack([w[:, 2, 1] - w[:, 1, 2], w[:, 0, 2] - w[:, 2, 0],
                                    w[:, 1, 0] - w[:, 0, 1]], -1)
            inertia = np.diag(np.asarray(sg.inertia, dtype=float))
            local = np.einsum("nji,nj->ni", r, omega) * inertia
            out += np.einsum("nij,nj->ni", r, local)
        return com, out

    def contact_cop(self, t) -> np.ndarray:
        """The contact model's whole-body centre of pressure ``(n, 2)`` m (x, y): the feet's
        :meth:`prior_cop` weighted by their :meth:`load_share`."""
        out = 0.0
        for s in "rl":
            w = self.load_share(s, t)
            out = out + w[:, None] * np.nan_to_num(self.prior_cop(s, t)[:, :2])
        return out

    def markers(self, pose: Pose) -> np.ndarray:
        """Virtual markers ``(n, n_markers, 3)`` m in :data:`MARKER_LABELS` order."""
        out = np.empty((pose.time.size, len(self.character.markers), 3))
        for i, mk in enumerate(self.character.markers):
            out[:, i] = pose.point(mk.segment, np.array(mk.local))
        return out

    def stances(self, side: str, t0: float, t1: float) -> list[dict[str, float]]:
        """The stances of ``side`` that overlap [t0, t1]: times (s) of heel strike, foot
        flat, heel off and toe off, and the cycle index."""
        st = self.params.style
        k0 = int(np.floor(self.phase(t0) - _SIDES[side][0])) - 1
        k1 = int(np.floor(self.phase(t1) - _SIDES[side][0])) + 1
        out = []
        for k in range(k0, k1 + 1):
            ev = {"cycle": k}
            for key, u in (("heel_strike", 0.0), ("foot_flat", st.foot_flat),
                           ("heel_off", st.heel_off), ("toe_off", st.duty)):
                ev[key] = float(self.time_of(side, k, u))
            if ev["toe_off"] >= t0 and ev["heel_strike"] <= t1:
                out.append(ev)
        return out

    def load_share(self, side: str, t) -> np.ndarray:
        """The share of the body's weight on ``side``'s foot by the contact model's timing:
        1 in its single support, 0 in its swing, and in double support a C2 smoothstep of
        the time since the leading foot's heel strike over the double-support duration."""
        st = self.params.style
        k, u = self.foot_phase(side, t)
        ds = st.duty - 0.5
        out = np.zeros_like(u)
        out[(u >= ds) & (u <= 0.5)] = 1.0
        lead = u < ds
        out[lead] = smoothstep5(u[lead] / ds)
        trail = (u > 0.5) & (u < st.duty)
        out[trail] = 1.0 - smoothstep5((u[trail] - 0.5) / ds)
        return out


    def prior_cop(self, side: str, t) -> np.ndarray:
        """The contact model's centre of pressure under ``side``'s foot ``(n, 3)`` m: along
        the footprint's centre line from the heel line at heel strike to the toe line at
        toe off, quickest at both ends, slowest at mid-stance (the measured shape)."""
        st = self.params.style
        k, u = self.foot_phase(side, t)
        f = self.foot
        x = np.clip(u / st.duty, 0.0, 1.0)
        g = x + 0.5 * np.sin(2.0 * np.pi * x) / (2.0 * np.pi)
        lo, hi = COP_PATH
        lx = f.heel_x + (f.toe_x - f.heel_x) * (lo + (hi - lo) * g)
        local = np.stack([lx, np.zeros_like(lx), np.full_like(lx, f.sole_z)], -1)
        p = self.footprint(side, k) + local @ rot_z(self.yaw[side]).T
        p[..., 2] = 0.0
        return p


# ------------------------------------------------------------------ building
def build_gait(character: Character, params: GaitParameters) -> GaitMotion:
    """Build the walk: footprints, pelvis height, swing corrections (see the module doc)."""
    mo = GaitMotion(character, params)
    st = params.style
    # 0. the normative leg's step: the hip swing that gives the stride's step length;
    #    the rockers' corrections (normative pitch, slope and curvature at foot flat
    #    and heel off, per unit phase)
    mo.hip_scale = _fit_hip_scale(mo)
    # rockers: at the rolling end the pitch v and roll w (per unit phase); the heel
    # rocker rolls steadily there (monotonic while n = |w| span / |v| <= 2), the toe
    # rocker ends as the power law v (u / span)^n through them (accelerating roll)
    for key, v, rate, span in (
            ("heel", float(mo.normative_pitch(0.0)), st.heel_strike_rate, st.foot_flat),
            ("toe", _deg(st.toe_off_pitch), st.toe_off_rate, st.duty - st.heel_off)):
        w = _deg(rate) * mo.T
        n = abs(w) * span / abs(v)
        if key == "heel":
            if n > 2.05:
                raise ParameterError("heel_strike_rate", rate,
                                     f"at most {2.0 * abs(v) / span / mo.T * 180 / np.pi:.0f} "
                                     "deg/s in magnitude for this style (a monotonic rocker)")
            mo.rocker_fix[key] = np.array([[v], [w], [0.0], [0.0]])
        else:
            mo.rocker_fix[key] = np.array([[v], [w], [n * (n - 1) * v / span**2],
                                           [n * (n - 1) * (n - 2) * v / span**3]])
    for key, lo, hi in (("heel", 0.0, st.foot_flat), ("toe", st.heel_off, st.duty)):
        pitch = mo.stance_pitch(np.linspace(lo, hi, 201), key)
        bad = pitch < -1e-9 if key == "heel" else pitch > 1e-9
        if bad.any():
            raise ValueError(f"the {key} rocker's pitch changes sign; adjust the style's "
                             "foot_flat / heel_off")
    mo.notes.append(
        f"normative leg: hip swing x{mo.hip_scale:.3f} for a {params.stride_m / 2:.3f} m step; "
        f"foot pitch {np.rad2deg(mo.normative_pitch(0.0)):.1f} deg at heel strike, "
        f"{np.rad2deg(mo.normative_pitch(st.duty)):.1f} deg at toe off")
    # 1-3 with the pelvis placed so that the centre of mass follows its design: a fixed
    # point (the limbs' offset depends on where the pelvis is), a few iterations
    change = np.inf
    m = 720
    ph = np.arange(m) / m
    t = (ph - params.start_phase) * mo.T
    masses = np.array([seg.mass_kg for seg in character.segments])
    cop_error = np.inf
    for it in range(OFFSET_ITERATIONS + COP_ITERATIONS):
        notes = list(mo.notes)
        _place_feet_pelvis_swing(mo)
        pose = mo.pose(t)
        com = sum(mk * pose.point(seg.name, seg.com) for mk, seg in
                  zip(masses, character.segments, strict=True)) / masses.sum()
        coef = _fourier_fit(com - pose.origin["pelvis"])
        coef[:, 1:] *= OFFSET_SHARE
        change = float(np.max(np.abs(coef - mo.offset_coef)))
        mo.offset_coef = coef
        mo.notes = notes
        if it >= OFFSET_ITERATIONS - 2:
            # the centre of mass's surge and sway moved so that the centre of pressure
            # the motion needs (the inverted pendulum with the body's angular momentum)
            # runs along the contact model's path
            cop_error = _correct_com(mo, t)
    _place_feet_pelvis_swing(mo)
    mo.notes.append(f"pelvis: placed so the centre of mass follows its design; last "
                    f"offset change {change * 1000:.3f} mm; centre of pressure "
                    f"{cop_error * 1000:.1f} mm RMS off the contact model's path")
    return mo


def _correct_com(mo: GaitMotion, t: np.ndarray) -> float:
    """Correct ``mo.com_coef`` (forward and lateral) so that the centre of pressure the
    motion needs -- ``p = c - (c_z F_h -/+ dL/dt) / F_z`` with ``F = M (c'' + g)`` and the
    angular momentum ``L`` about the centre of mass ``c`` -- follows the contact model's
    (:meth:`GaitMotion.contact_cop`); one Newton step of the periodic linear problem
    ``dx - w dx'' = error`` (``w = c_z / (g + c_z'')``), the harmonics of
    :data:`OFFSET_HARMONICS`.  Returns the RMS error (m) before the step."""
    from gaitlab.gravity import GRAVITY_M_S2

    m = t.size
    com, ang = mo.angular_momentum(t)
    n = OFFSET_HARMONICS
    k = np.arange(1, n + 1)
    omega = 2.0 * np.pi * k / mo.T
    ph = np.arange(m) / m
    arg = 2.0 * np.pi * np.multiply.outer(ph, k)
    basis = np.concatenate([np.cos(arg), np.sin(arg)], 1)  # (m, 2n)
    w2 = np.concatenate([omega, omega]) ** 2

    def periodic(v):  # Fourier coefficients (2n+1,) of one channel over the cycle
        c = np.fft.rfft(v) / m
        return np.concatenate([[c[0].real], 2.0 * c[1:n + 1].real, -2.0 * c[1:n + 1].imag])

    def deriv(v, order):  # order-th time derivative of a periodic channel
        c = periodic(v)
        a, b = c[1:n + 1], c[n + 1:]
        for _ in range(order):
            a, b = omega * b, -omega * a
        return np.cos(arg) @ a + np.sin(arg) @ b

    trend = com[:, 0] - mo.v * t
    acc = np.stack([deriv(trend, 2), deriv(com[:, 1], 2), deriv(com[:, 2], 2)], -1)
    fz = acc[:, 2] + GRAVITY_M_S2  # per kg
    ldot = np.stack([deriv(ang[:, 0], 1), deriv(ang[:, 1], 1)], -1) / sum(
        sg.mass_kg for sg in mo.character.segments)
    p = np.stack([com[:, 0] - (com[:, 2] * acc[:, 0] + ldot[:, 1]) / fz,
                  com[:, 1] - (com[:, 2] * acc[:, 1] - ldot[:, 0]) / fz], -1)
    err = mo.contact_cop(t) - p
    err -= err.mean(0)
    wz = com[:, 2] / fz
    a = basis + wz[:, None] * basis * w2  # d - w d'' for each basis function
    keep = np.concatenate([k <= COP_HARMONICS, k <= COP_HARMONICS])
    for ch in range(2):
        sol = np.linalg.lstsq(a[:, keep], err[:, ch], rcond=None)[0]
        mo.com_coef[ch, 1:][keep] += sol
    return float(np.sqrt(np.mean(np.sum(err**2, 1))))


def _offset(mo: GaitMotion, t) -> np.ndarray:
    """The pelvis's offset from the designed centre of mass at ``t``, ``(n, 3)`` m."""
    ph = mo.phase(t)
    return np.stack([fourier_eval(c, ph) for c in mo.offset_coef], -1)


def _fourier_fit(samples: np.ndarray) -> np.ndarray:
    """Fourier coefficients ``(channels, 2N+1)`` of one cycle of uniform samples ``(m, c)``."""
    m = samples.shape[0]
    c = np.fft.rfft(samples, axis=0) / m
    n = OFFSET_HARMONICS
    return np.concatenate([c[:1].real, 2.0 * c[1:n + 1].real, -2.0 * c[1:n + 1].imag]).T


def _place_feet_pelvis_swing(mo: GaitMotion) -> None:
    """Footprints, the mean height and the swing of ``mo`` (steps 1-3 of the build)."""
    params, character, st = mo.params, mo.character, mo.params.style
    lt, ls = mo.lt, mo.ls
    # 1. footprints: the heel at heel strike where the normative leg puts it
    for s in "rl":
        t_hs = float(mo.time_of(s, 0, 0.0))
        ankle = mo.normative_ankle(s, np.array([t_hs]), np.array([0.0]))
        r = mo.foot_rotation(s, mo.normative_pitch(0.0))
        heel = ankle[0] + r @ mo.q_heel
        flat = heel - rot_z(mo.yaw[s]) @ mo.q_heel
        mo.footprint_x0[s] = float(flat[0]) + params.foot_shift_m
    # 2. pelvis height: the highest mean at which every stance knee keeps knee_min
    m = 720
    ph = np.arange(m) / m
    t = (ph - params.start_phase) * mo.T
    mo.z_mean = 0.0
    rp = mo.pelvis_rotation(t)
    po = mo.pelvis_origin(t)  # with z_mean = 0
    d_max = np.sqrt(lt * lt + ls * ls + 2 * lt * ls * np.cos(mo.knee_min))
    z_mean = np.inf
    for s in "rl":
        on = mo.load_share(s, t) > 0
        _, ankle = mo.foot_pose(s, t[on])
        hip = mo.hip_centre(s, t[on], rp[on], po[on])
        dxy2 = np.sum((hip[:, :2] - ankle[:, :2]) ** 2, -1)
        z_mean = min(z_mean, float(np.min(ankle[:, 2] + np.sqrt(d_max * d_max - dxy2)
                                          - hip[:, 2])))
    mo.z_mean = z_mean
    mo.notes.append(f"pelvis height: mean {z_mean:.3f} m (stance knees >= "
                    f"{np.rad2deg(mo.knee_min):.0f} deg), bob +-{mo.amp['bob'] * 1000:.0f} mm")
    # 3. the swing: its ends, then the knee-flexion lifts the sole's clearance needs
    #    (early, late, then mid swing; each found by bisection)
    corners = character.foot.sole_corners()
    uu = st.duty + (1.0 - st.duty) * (np.arange(1, 300) / 300.0)
    ss = (uu - st.duty) / (1.0 - st.duty)
    lifts = _lifts(ss)
    target = st.clearance * lifts[:, 1]
    for s in "rl":
        sv = mo._swing_states(s)
        fix = {"to": sv["to"], "hs": sv["hs"], "pitch_to": sv["pitch_to"],
               "pitch_hs": sv["pitch_hs"], "lift": np.zeros(3)}
        mo.swing_fix[s] = fix
        parts = mo._swing_parts(s, mo.time_of(s, 0, uu), uu)

        def shortfall(fix=fix, parts=parts) -> np.ndarray:
            r, a = mo._swing_ankle(parts, fix["lift"])
            zc = np.min(a[:, None, 2] + np.einsum("nij,mj->nmi", r, corners)[..., 2], axis=1)
            return target - zc

        own = np.argmax(lifts, axis=1)  # where each bump dominates
        for _ in range(2):
            for k in (1, 0, 2):
                where = (own == k) & (lifts[:, k] > 0.2)
                if np.max(shortfall()[where]) <= 0:
                    continue
                lo, hi = fix["lift"][k], fix["lift"][k] + _deg(MAX_LIFT_DEG)
                fix["lift"][k] = hi
                if not np.max(shortfall()[where]) <= 0:
                    raise ValueError(
                        f"swing {s}: the sole cannot clear the floor with {MAX_LIFT_DEG:.0f} deg "
                        "more knee flexion; this style does not fit this character's legs")
                for _ in range(32):
                    fix["lift"][k] = 0.5 * (lo + hi)
                    lo, hi = (fix["lift"][k], hi) if np.max(shortfall()[where]) > 0 else (
                        lo, fix["lift"][k])
                fix["lift"][k] = hi
        short = shortfall()
        lift = np.rad2deg(fix["lift"])
        mo.notes.append(
            f"swing {s}: knee lifts {lift[0]:.1f} / {lift[1]:.1f} / {lift[2]:.1f} deg (early / "
            f"mid / late); lowest sole point {-(short - target).max() * 1000:.1f} mm above "
            f"the floor, clearance shortfall {max(0.0, short.max()) * 1000:.1f} mm")


def _fit_hip_scale(mo: GaitMotion) -> float:
    """The hip-swing scale at which the normative leg's heel (at heel strike) and the
    other leg's toe (at the same instant, half a cycle on) lie as far apart as the
    footprints of the stance model: the step length minus the rocker lines' distance."""
    f = mo.foot
    want = mo.S / 2.0 - (f.toe_x - f.heel_x)

    def gap(scale: float) -> float:
        mo.hip_scale = scale
        pts = []
        for u, q in ((0.0, mo.q_heel), (0.5, mo.q_toe)):
            t = mo.time_of("r", 0, np.array([u]))
            ankle = mo.normative_ankle("r", t, np.array([u]))
            pitch = mo.normative_pitch(np.array([u]))
            hip = mo.hip_centre("r", t)
            pts.append(ankle[0, 0] - hip[0, 0] + (rot_y(-pitch[0]) @ q)[0])
        return pts[0] - pts[1] - want

    lo, hi = 0.5, 2.0
    if gap(lo) > 0 or gap(hi) < 0:
        raise ValueError(f"no hip swing gives a {mo.S / 2:.3f} m step for this leg")
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if gap(mid) < 0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)

