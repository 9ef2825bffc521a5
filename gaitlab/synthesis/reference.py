"""The reference motion a resynthesis tracks: over ground, feet consistent with the floor.

An analysed capture cannot be tracked as it is by a rigid-foot model on a rigid floor:

* a **treadmill** capture walks on the spot while the stance foot travels backwards with
  the belt; it is made over-ground by adding the ground velocity to the pelvis
  translation (the ground velocity is *measured*: the median velocity of the feet over
  their flattest stance frames, which also catches a slow sideways drift);
* marker-based **foot kinematics** are not those of a rigid sole on the floor: in
  ``subject01_walk1`` the stance foot floats up to 1.5 cm in mid-stance and sinks a few
  mm at heel strike, it slides 1-2 cm per stance, and its pitch wanders by a few degrees
  while the centre of pressure is still under the mid-foot.  Tracked as it is, the
  simulated foot would have to sink, float or slide, and the ground reaction would be
  the contact model's reaction to those geometric errors rather than the motion's.

So the stance feet are *re-planted* (:func:`prepare_reference`):

1. **sole**: the floor normal in the foot's axes is measured over the flattest stance
   frames (lowest angular velocity); the heel and toe **rocker pivots** are the points of
   the sole line that move least while the foot rolls about them (fitted over the
   heel-strike and push-off frames); the four contact spheres sit on the sole at those
   pivots (medial and lateral), the sole plane at the flat frames' height above the floor;
2. **stance poses**: the stance foot is flat (sole level) and pitches about the heel
   pivot (toes up) or the toe pivot (heel up), rolling, by the measured pitch -- scaled
   down to flat while the centre of pressure (when plates give it) lies under the
   mid-foot, where a rigid foot must be flat for that pressure to be possible; it sinks
   into the floor in proportion to its measured load (``penetration_m`` at body weight:
   the soft contact's own static penetration, so that the reference neither floats nor
   pushes into the floor).  Horizontally it keeps the measured foot's position and yaw
   (``fixed_footprints`` pins one pose per stance instead: the 1-2 cm a measured foot
   slides per stance then move the pelvis);
3. **swing**: the swing foot follows the measured swing, its pose blended from the
   correction at toe-off to the correction at the next heel strike, and lifted where
   needed so that it clears the floor by :attr:`ReferenceSettings.swing_clearance_m`
   except close to contact;
4. **inverse kinematics**: both legs (and, at a high cost, the pelvis translation) are
   solved frame by frame for those foot poses (damped Gauss-Newton on MuJoCo's Jacobians
   of the same model the simulation uses), and the corrections are low-passed so that
   the reference stays smooth (its accelerations feed the inverse dynamics);
   ``com_weight`` > 0 also holds the whole-body centre of mass where the source has it
   (the pelvis then moves only as much as the legs' corrections shift the mass), so
   that the reference's kinematics keep implying the source's ground reaction.

Everything is reported (:class:`ReferenceMotion.report`): the corrections against the
source in degrees and centimetres are a floor under any tracking error, and
``kinematic_grf_vertical`` says how well the kinematics of the reference and of the
source agree with their ground reaction (the vertical force ``m (a_com + g)`` they
imply against the plates', both low-passed at :data:`KINEMATIC_GRF_CUTOFF_HZ`): a
ceiling on the contact GRF correlation of any simulation that tracks the reference.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gaitlab.errors import ParameterError, check_number
from gaitlab.model.skeleton import Skeleton, rot_y, rot_z
from gaitlab.synthesis.mujoco_model import SPHERE_RADIUS_M, SoleCalibration

__all__ = [
    "ReferenceSettings",
    "GroundReactionSeries",
    "ReferenceMotion",
    "measure_ground_velocity",
    "prepare_reference",
    "over_ground",
]

SIDES = ("right", "left")
_SEG = {"right": "foot_r", "left": "foot_l"}
#: Low-pass cutoff (Hz) of the kinematic ground reaction check (the cutoff of the
#: resynthesis report's GRF comparison).
KINEMATIC_GRF_CUTOFF_HZ = 15.0


@dataclass(frozen=True)
class ReferenceSettings:
    """How the reference is made (SI units).

    replant: re-plant the stance feet (else the source kinematics, spheres placed at the
    lowest point each reaches); contact_threshold_n: vertical force above which a foot is
    in stance; penetration_m: how far the calibrated spheres sink at rest (the contact
    model's static penetration); swing_clearance_m: the least clearance of a swing foot
    away from contact; root_weight: cost of moving the pelvis relative to the legs' joint
    angles in the inverse kinematics (1 m² of pelvis shift costs as much as ``root_weight``
    rad² of joint change; root_weight_vertical the same for its height); smooth_hz:
    low-pass cutoff of the corrections; fixed_footprints: one horizontal pose per stance
    (the foot cannot slide; else it keeps the measured foot's horizontal position and yaw,
    the re-planting then only sets its height, pitch and roll); com_weight: rows of the
    inverse kinematics holding the whole-body centre of mass at the source's (per m,
    times the feet's position rows; 0: off -- the pelvis then takes up the feet's
    corrections, which on ``subject01_walk1`` drops the vertical GRF its kinematics
    imply from r 0.98 to 0.84 against the plates; on, 3: 0.98, but the default
    controller does not yet walk that reference without help; the opt-in momentum plan,
    ``ControllerSettings.mpc_horizon_s``, does: ``docs/findings/resynthesis.md``,
    round 4).
    """

    replant: bool = True
    contact_threshold_n: float = 20.0
    penetration_m: float = 0.007
    swing_clearance_m: float = 0.012
    root_weight: float = 300.0
    root_weight_vertical: float = 300.0
    smooth_hz: float = 4.0
    cop_aware: bool = True
    heel_half_width: float = 0.1
    fore_half_width: float = 0.16
    fixed_footprints: bool = False
    com_weight: float = 0.0

    def validate(self) -> ReferenceSettings:
        check_number("penetration", self.penetration_m, "between 0 and 0.02 m",
                     low=0.0, high=0.02)
        check_number("smooth_hz", self.smooth_hz, "a positive cutoff in Hz", low=0,
                     strict_low=True)
        check_number("com_weight", self.com_weight, "a non-negative weight", low=0)
        check_number("root_weight", self.root_weight, "a positive weight", low=0,
                     strict_low=True)
        return self


@dataclass(frozen=True, eq=False)
class GroundReactionSeries:
    """One foot's ground reaction at the motion's frames, canonical axes.

    force ``(n, 3)`` N on the body; cop ``(n, 3)`` m (NaN where unloaded); free_moment
    ``(n, 3)`` N·m about the cop; source: ``"plates"``, ``"estimated"`` or
    ``"plates+estimated"`` (steps off the plates filled with the estimate).
    """

    side: str
    force: np.ndarray
    cop: np.ndarray
    free_moment: np.ndarray
    source: str


@dataclass(frozen=True, eq=False)
class ReferenceMotion:
    """The motion to track and what was done to it.

    time ``(n,)`` s; q ``(n, ndof)``: the corrected skeleton coordinates, over ground;
    q_source: the source over ground, uncorrected; ground_velocity ``(3,)`` m/s (the belt,
    canonical axes; zero over ground); grf: side -> :class:`GroundReactionSeries` over
    ground; stance: side -> ``(n,)`` bool; soles: side -> :class:`SoleCalibration`;
    floor_z: m; report: numbers for the user; notes: what was assumed.
    """

    time: np.ndarray
    rate_hz: float
    q: np.ndarray
    q_source: np.ndarray
    ground_velocity: np.ndarray
    grf: dict[str, GroundReactionSeries]
    stance: dict[str, np.ndarray]
    soles: dict[str, SoleCalibration]
    floor_z: float
    report: dict = field(default_factory=dict)
    notes: tuple[str, ...] = ()


# --------------------------------------------------------------------------- helpers
def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _angular_speed(rot: np.ndarray, rate: float) -> np.ndarray:
    dr = np.gradient(rot, 1.0 / rate, axis=0)
    w = dr @ np.swapaxes(rot, 1, 2)
    return np.linalg.norm(0.5 * np.stack([w[:, 2, 1] - w[:, 1, 2], w[:, 0, 2] - w[:, 2, 0],
                                          w[:, 1, 0] - w[:, 0, 1]], 1), axis=1)


def _runs(mask: np.ndarray) -> list[np.ndarray]:
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return []
    return np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)


def _lowpass(x: np.ndarray, rate: float, cutoff: float) -> np.ndarray:
    from scipy.signal import butter, filtfilt

    if cutoff >= 0.45 * rate or x.shape[0] < 16:
        return x
    b, a = butter(2, cutoff / (0.5 * rate))
    return filtfilt(b, a, x, axis=0, padlen=min(3 * max(len(a), len(b)), x.shape[0] - 1))


def _flat_frames(stance: np.ndarray, wspeed: np.ndarray) -> np.ndarray:
    if not stance.any():
        return stance
    thr = np.percentile(wspeed[stance], 30)
    return stance & (wspeed <= thr)


def measure_ground_velocity(skeleton: Skeleton, q: np.ndarray, rate: float,
                            stance: dict[str, np.ndarray]) -> np.ndarray:
    """Velocity ``(3,)`` m/s of the ground under the feet: the median horizontal velocity
    of the foot segments over their flattest stance frames (zero vertical)."""
    rots, origins = skeleton.forward_kinematics(q)
    vs = []
    for side in SIDES:
        st = stance.get(side)
        if st is None or not st.any():
            continue
        seg = _SEG[side]
        flat = _flat_frames(st, _angular_speed(rots[seg], rate))
        v = np.gradient(origins[seg], 1.0 / rate, axis=0)
        vs.append(v[flat])
    if not vs:
        return np.zeros(3)
    v = np.median(np.concatenate(vs), axis=0)
    return np.array([v[0], v[1], 0.0])


def over_ground(skeleton: Skeleton, q: np.ndarray, time: np.ndarray,
                ground_velocity: np.ndarray) -> np.ndarray:
    """``q`` with the ground's displacement removed from the pelvis translation."""
    col = {c: i for i, c in enumerate(skeleton.coordinates)}
    out = np.array(q, float, copy=True)
    t = time - time[0]
    out[:, col["root.tx"]] -= ground_velocity[0] * t
    out[:, col["root.ty"]] -= ground_velocity[1] * t
    return out


@dataclass(frozen=True, eq=False)
class _Sole:
    S: np.ndarray      # sole frame (columns: forward, left, normal) in foot axes
    origin: np.ndarray  # sole origin (heel projected on the sole plane), foot axes
    a_heel: float
    a_toe: float
    sole_coords: np.ndarray  # (4, 3) sphere centres in sole coordinates


def _fit_pivot(o, R, sole_origin, S, sel, lo, hi, radius) -> float | None:
    groups = [g for g in _runs(sel) if len(g) > 1]
    if not groups:
        return None
    best = None
    for a in np.linspace(lo, hi, 71):
        p = sole_origin + S @ np.array([a, 0.0, radius])
        pw = o + np.einsum("nij,j->ni", R, p)
        v = sum(float(((pw[g] - pw[g].mean(0)) ** 2).sum()) for g in groups)
        if best is None or v < best[0]:
            best = (v, a)
    return best[1]


def _sole(skeleton: Skeleton, side: str, R, o, stance, flat, floor_z, settings, radius
          ) -> _Sole:
    seg = _SEG[side]
    pts = skeleton.end_points.get(seg, {})
    toe = pts.get(f"toe_{seg[-1]}")
    heel = pts.get("heel")
    if toe is None or not np.isfinite(toe).all():
        raise ParameterError("foot", seg, "a foot with a toe centre (markers on the toes)")
    if heel is None or not np.isfinite(heel).all():
        heel = np.array([-0.25 * float(np.linalg.norm(toe)), 0.0, 0.0])
    n = np.einsum("nji,j->ni", R[flat], np.array([0.0, 0.0, 1.0])).mean(0)
    n /= np.linalg.norm(n)
    u = toe - heel
    u = u - (u @ n) * n
    length = float(np.linalg.norm(u))
    u /= length
    S = np.stack([u, np.cross(n, u), n], axis=1)
    height = float(np.median(o[flat, 2] - floor_z))
    origin = heel - (heel @ n + height) * n
    a_toe0 = float((toe - origin) @ u)
    theta = np.arcsin(np.clip((R @ S)[:, 2, 0], -1.0, 1.0))
    a_toe = _fit_pivot(o, R, origin, S, stance & (theta < np.radians(-3)), a_toe0 - 0.05,
                       a_toe0 + 0.10, radius)
    a_heel = _fit_pivot(o, R, origin, S, stance & (theta > np.radians(3)), -0.03, 0.08,
                        radius)
    a_toe = a_toe0 if a_toe is None else a_toe
    a_heel = radius if a_heel is None else a_heel
    hw, fw = settings.heel_half_width * length, settings.fore_half_width * length
    med = 1.0 if side == "right" else -1.0  # medial: +left for the right foot
    sc = np.array([[a_heel, med * hw, radius], [a_heel, -med * hw, radius],
                   [a_toe, med * fw, radius], [a_toe, -med * fw, radius]])
    return _Sole(S, origin, a_heel, a_toe, sc)


def _stance_targets(side, sole: _Sole, R, o, stance, flat, wspeed, floor_z, radius, pen,
                    cop, fz, rate, cop_aware, weight_n, fixed: bool) -> np.ndarray:
    """Foot poses ``(n, 4, 4)`` (NaN outside stance) on the footprints, rolling."""
    n = R.shape[0]
    S, Os = sole.S, sole.origin
    RS = R @ S
    theta = np.arcsin(np.clip(RS[:, 2, 0], -1.0, 1.0))
    psi = np.arctan2(RS[:, 1, 0], RS[:, 0, 0])
    osw = o + np.einsum("nij,j->ni", R, Os)
    scale = np.ones(n)
    if cop_aware and cop is not None:
        ok = (fz > 50) & np.isfinite(cop).all(axis=1)
        if ok.sum() > 3:
            a = np.einsum("nij,ni->nj", RS, np.nan_to_num(cop) - osw)[:, 0]
            frac = (a - sole.a_heel) / (sole.a_toe - sole.a_heel)
            frac = np.interp(np.arange(n), np.flatnonzero(ok), frac[ok])
            frac = _lowpass(frac, rate, 6.0)
            heel = _smoothstep((0.3 - frac) / 0.2)
            toe = _smoothstep((frac - 0.7) / 0.2)
            scale = np.where(theta > 0, heel, toe)
            scale = np.where(fz > 50, scale, 1.0)
    out = np.full((n, 4, 4), np.nan)
    for g in _runs(stance):
        fl = g[flat[g]]
        if fl.size == 0:
            fl = g[np.argsort(wspeed[g])[: max(1, g.size // 4)]]
        yaw = float(np.arctan2(np.median(np.sin(psi[fl])), np.median(np.cos(psi[fl]))))
        rz = rot_z(yaw)
        o_fp = np.median(osw[fl], axis=0)
        for k in g:
            # a soft contact sinks in proportion to its load: full penetration at body weight
            o_fp[2] = floor_z - pen * float(np.clip(fz[k] / weight_n, 0.0, 1.5))
            th = float(theta[k] * scale[k])
            a = sole.a_heel if th >= 0 else sole.a_toe
            piv = np.array([a, 0.0, radius])
            if not fixed:
                rz = rot_z(float(psi[k]))
                # the measured pivot's horizontal position (the foot may slide as measured)
                rk_meas = R[k] @ S
                meas_piv = osw[k] + rk_meas @ piv
                o_fp[:2] = (meas_piv - rz @ piv - rz @ np.array([-radius * th, 0.0, 0.0]))[:2]
            rk = rz @ rot_y(-th) @ S.T
            piv_world = o_fp + rz @ piv + rz @ np.array([-radius * th, 0.0, 0.0])
            out[k, :3, :3] = rk
            out[k, :3, 3] = piv_world - rk @ (Os + S @ piv)
            out[k, 3, 3] = 1.0
    return out


def _swing_targets(T_st, R, o, stance, sole: _Sole, floor_z, radius, clearance, rate):
    """Complete ``T_st`` over swing: measured pose + blended correction, lifted."""
    from gaitlab.synthesis.mujoco_model import matrix_from_quat, quat_from_matrix

    n = R.shape[0]
    T = T_st.copy()
    meas = np.zeros((n, 4, 4))
    meas[:, :3, :3], meas[:, :3, 3], meas[:, 3, 3] = R, o, 1.0
    # correction in world: dR = T R^T (as a rotation vector), dp = p_T - p
    have = np.isfinite(T_st[:, 0, 0])
    if not have.any():
        return meas
    qd = np.zeros((n, 4))
    dp = np.zeros((n, 3))
    qd[have] = quat_from_matrix(T_st[have, :3, :3] @ np.swapaxes(R[have], 1, 2))
    dp[have] = T_st[have, :3, 3] - o[have]
    idx = np.arange(n)
    gaps = _runs(~have)
    for g in gaps:
        a, b = g[0] - 1, g[-1] + 1
        left = a if a >= 0 else (b if b < n else None)
        right = b if b < n else left
        ql, qr = qd[left], qd[right]
        if ql @ qr < 0:
            qr = -qr
        # the correction fades out after toe-off and in before heel strike: mid-swing
        # follows the measured swing (a correction carried across the whole swing would
        # bend the swing leg for nothing)
        span = max(b - a, 1)
        tau = (idx[g] - a) / span
        wl = (1.0 - _smoothstep(tau / 0.35)) if a >= 0 else np.zeros(g.size)
        wr = _smoothstep((tau - 0.65) / 0.35) if b < n else np.zeros(g.size)
        if a < 0 and b < n:
            wr = np.ones(g.size)
        if b >= n and a >= 0:
            wl = np.ones(g.size)
        ident = np.array([1.0, 0.0, 0.0, 0.0])
        qg = wl[:, None] * ql + wr[:, None] * qr + (1 - wl - wr)[:, None] * ident
        qd[g] = qg / np.linalg.norm(qg, axis=1, keepdims=True)
        dp[g] = wl[:, None] * dp[left] + wr[:, None] * dp[right]
        # time to the nearest contact (s) sets how much clearance is demanded
        tc = np.minimum(idx[g] - a if a >= 0 else np.inf, b - idx[g] if b < n else np.inf)
        need = clearance * _smoothstep((tc / rate) / 0.03)
        rot = matrix_from_quat(qd[g]) @ R[g]
        pos = o[g] + dp[g]
        centres = pos[:, None, :] + np.einsum("nij,kj->nki", rot,
                                              sole.origin + sole.sole_coords @ sole.S.T)
        low = centres[:, :, 2].min(axis=1) - radius - floor_z
        lift = np.maximum(0.0, need - low)
        pos[:, 2] += lift
        T[g, :3, :3], T[g, :3, 3], T[g, 3, :] = rot, pos, (0.0, 0.0, 0.0, 1.0)
    return T


def _com(ch, qpos: np.ndarray) -> np.ndarray:
    """The whole-body centre of mass ``(n, 3)`` of MuJoCo poses ``qpos (n, nq)``."""
    import mujoco

    d = mujoco.MjData(ch.model)
    pelvis = ch.body_id("pelvis")
    out = np.zeros((qpos.shape[0], 3))
    for k in range(qpos.shape[0]):
        d.qpos[:] = qpos[k]
        mujoco.mj_kinematics(ch.model, d)
        mujoco.mj_comPos(ch.model, d)
        out[k] = d.subtree_com[pelvis]
    return out


def kinematic_vertical_force(ch, q: np.ndarray, time: np.ndarray) -> np.ndarray:
    """The total vertical external force ``(n,)`` N that skeleton coordinates ``q (n,
    ndof)`` at ``time`` need: the free joint's vertical row of MuJoCo's inverse dynamics
    (contacts off), derivatives of a cubic spline through ``q``."""
    import mujoco
    from scipy.interpolate import CubicSpline

    from gaitlab.synthesis.controller import _states

    m = ch.model
    qpos, qvel, qacc = _states(ch, CubicSpline(time, q, axis=0), time)
    d = mujoco.MjData(m)
    saved = int(m.opt.disableflags)
    m.opt.disableflags = saved | int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    z = ch.root_dof.start + 2
    out = np.zeros(time.size)
    try:
        for k in range(time.size):
            d.qpos[:], d.qvel[:], d.qacc[:] = qpos[k], qvel[k], qacc[k]
            mujoco.mj_inverse(m, d)
            out[k] = d.qfrc_inverse[z]
    finally:
        m.opt.disableflags = saved
    return out


def _kinematic_grf_check(ch, motions: dict[str, np.ndarray], time: np.ndarray,
                         grf: dict[str, GroundReactionSeries], mass_kg: float) -> dict:
    """Per motion, the correlation and RMSE (N/kg) of the vertical force its kinematics
    need against the ground reaction's, both low-passed alike (the ends left out)."""
    from scipy.signal import butter, filtfilt

    rate = float(1.0 / np.median(np.diff(time)))
    measured = sum(np.nan_to_num(grf[s].force[:, 2]) for s in SIDES)

    def smooth(x):
        if KINEMATIC_GRF_CUTOFF_HZ >= 0.45 * rate or x.size < 30:
            return x
        b, a = butter(4, KINEMATIC_GRF_CUTOFF_HZ / (0.5 * rate))
        return filtfilt(b, a, x)

    inner = slice(5, max(time.size - 5, 6))
    y = smooth(measured)[inner]
    out = {}
    for name, q in motions.items():
        x = smooth(kinematic_vertical_force(ch, q, time))[inner]
        ok = np.isfinite(x) & np.isfinite(y)
        r = (float(np.corrcoef(x[ok], y[ok])[0, 1])
             if ok.sum() > 3 and np.std(x[ok]) > 0 and np.std(y[ok]) > 0 else float("nan"))
        out[name] = {"r": round(r, 4), "rmse_n_per_kg": round(
            float(np.sqrt(np.mean((x[ok] - y[ok]) ** 2))) / mass_kg, 4)}
    return out


def _ik(model_char, qpos: np.ndarray, targets: dict[str, np.ndarray], weight_stance,
        root_weight: float, root_weight_vertical: float, minor_weight: float = 3.0,
        rot_weight: float = 0.3, iterations: int = 12, com_weight: float = 0.0
        ) -> tuple[np.ndarray, np.ndarray]:
    """Legs + pelvis translation meeting the feet's target poses, frame by frame.

    com_weight > 0: rows holding the whole-body centre of mass where ``qpos`` has it,
    ``com_weight`` times as heavy as the feet's position rows."""
    import mujoco

    ch = model_char
    m = ch.model
    d = mujoco.MjData(m)
    legs = []
    for side in SIDES:
        s = side[0]
        legs += [i for i, c in enumerate(ch.coordinates)
                 if c.split(".")[0] in (f"hip_{s}", f"knee_{s}", f"ankle_{s}")]
    rq = ch.root_qpos.start
    rv = ch.root_dof.start
    qa = np.concatenate([[rq, rq + 1, rq + 2], ch.qpos_index[legs]])
    va = np.concatenate([[rv, rv + 1, rv + 2], ch.dof_index[legs]])
    wts = np.array([root_weight] * 2 + [root_weight_vertical]
                   + [1.0 if ch.coordinates[i].endswith(".rz")
                                        else minor_weight for i in legs])
    jp = np.zeros((3, m.nv))
    jr = np.zeros((3, m.nv))
    out = qpos.copy()
    residual = np.zeros(qpos.shape[0])
    feet = {side: ch.body_id(_SEG[side]) for side in SIDES}
    qe = np.zeros(4)
    er = np.zeros(3)
    pelvis = ch.body_id("pelvis")
    jc = np.zeros((3, m.nv))
    com = _com(ch, qpos) if com_weight > 0 else None
    for k in range(qpos.shape[0]):
        d.qpos[:] = qpos[k]
        x0 = qpos[k, qa].copy()
        err = 0.0
        for _ in range(iterations):
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            rows_e, rows_j = [], []
            if com is not None:
                mujoco.mj_jacSubtreeCom(m, d, jc, pelvis)
                rows_e.append(com_weight * (com[k] - d.subtree_com[pelvis]))
                rows_j.append(com_weight * jc[:, va])
            for side in SIDES:
                T = targets[side][k]
                w = weight_stance[side][k]
                rot = d.xmat[feet[side]].reshape(3, 3)
                mujoco.mju_mat2Quat(qe, (T[:3, :3] @ rot.T).ravel())
                mujoco.mju_quat2Vel(er, qe, 1.0)
                mujoco.mj_jacBody(m, d, jp, jr, feet[side])
                rows_e.append(w * np.concatenate([T[:3, 3] - d.xpos[feet[side]],
                                                  rot_weight * er]))
                rows_j.append(w * np.vstack([jp[:, va], rot_weight * jr[:, va]]))
            e = np.concatenate(rows_e)
            J = np.vstack(rows_j)
            x = d.qpos[qa]
            # Levenberg-Marquardt step on |e|^2 * 1e4 + |x - x0|^2_w, damped so that an
            # unreachable target (a straight leg) does not throw the solution about
            H = 1e4 * (J.T @ J) + np.diag(wts) + 1e-2 * np.eye(len(qa))
            g = 1e4 * (J.T @ e) - wts * (x - x0)
            dx = np.linalg.solve(H, g)
            dx = np.clip(dx, -0.05, 0.05)
            d.qpos[qa] += dx
            err = float(np.abs(e).max())
            if np.abs(dx).max() < 1e-9:
                break
        out[k, qa] = d.qpos[qa]
        residual[k] = err
    return out, residual


# --------------------------------------------------------------------------- main
def prepare_reference(
    skeleton: Skeleton,
    body,
    q: np.ndarray,
    time: np.ndarray,
    grf: dict[str, GroundReactionSeries],
    floor_z: float,
    ground_velocity: np.ndarray | None = None,
    settings: ReferenceSettings | None = None,
    radius_m: float = SPHERE_RADIUS_M,
) -> ReferenceMotion:
    """The over-ground, contact-consistent reference of an analysed motion (module doc).

    skeleton / body / q ``(n, ndof)`` / time: the analysis (its own lab positions);
    grf: the source's ground reaction per foot at the same frames (measured or
    estimated); floor_z: the floor height; ground_velocity: the belt's velocity (None:
    measured from the stance feet, which is ~0 over ground).
    """
    from gaitlab.synthesis.mujoco_model import build_mujoco_model

    settings = (settings or ReferenceSettings()).validate()
    q = np.asarray(q, float)
    n = q.shape[0]
    rate = float(1.0 / np.median(np.diff(time)))
    stance = {s: np.nan_to_num(grf[s].force[:, 2]) > settings.contact_threshold_n
              for s in SIDES}
    notes: list[str] = []
    if ground_velocity is None:
        ground_velocity = measure_ground_velocity(skeleton, q, rate, stance)
    ground_velocity = np.asarray(ground_velocity, float)
    q_og = over_ground(skeleton, q, time, ground_velocity)
    shift = np.zeros((n, 3))
    shift[:, :2] = -np.outer(time - time[0], ground_velocity[:2])
    grf_og = {}
    for s in SIDES:
        g = grf[s]
        grf_og[s] = GroundReactionSeries(s, g.force, g.cop + shift, g.free_moment, g.source)
    if float(np.linalg.norm(ground_velocity[:2])) > 0.05:
        notes.append(f"treadmill made over ground: ground velocity "
                     f"({ground_velocity[0]:.3f}, {ground_velocity[1]:.3f}) m/s measured "
                     "from the flattest stance frames, added to the pelvis translation")
    rots, origins = skeleton.forward_kinematics(q_og)
    weight = float(body.mass_kg) * 9.81
    soles: dict[str, SoleCalibration] = {}
    sole_geo: dict[str, _Sole] = {}
    targets: dict[str, np.ndarray] = {}
    for side in SIDES:
        seg = _SEG[side]
        R, o = rots[seg], origins[seg]
        st = stance[side]
        if not st.any():
            raise ParameterError("ground reaction", side,
                                 "a foot in contact with the ground at least once")
        wsp = _angular_speed(R, rate)
        flat = _flat_frames(st, wsp)
        sg = _sole(skeleton, side, R, o, st, flat, floor_z, settings, radius_m)
        sole_geo[side] = sg
        centres = sg.origin + sg.sole_coords @ sg.S.T
        if not settings.replant:
            # per sphere: lowest point over the motion = -penetration
            target = floor_z + radius_m - settings.penetration_m
            for k in range(4):
                a = o[:, 2] + R[:, 2, :] @ centres[k]
                b = R[:, 2, :] @ sg.S[:, 2]
                h = (target - a) / np.where(np.abs(b) > 1e-6, b, 1e-6)
                centres[k] = centres[k] + float(np.max(h[b > 0.5])) * sg.S[:, 2]
        soles[side] = SoleCalibration(
            side, seg, centres, radius_m, np.zeros(4),
            f"sole normal from {int(flat.sum())} flat stance frames; heel pivot "
            f"{sg.a_heel * 100:.1f} cm and toe pivot {sg.a_toe * 100:.1f} cm along the sole "
            + ("; stance feet re-planted" if settings.replant else
               "; each sphere's lowest point over the motion "
               f"{settings.penetration_m * 1000:.1f} mm below the floor"))
        if settings.replant:
            cop = grf_og[side].cop if grf_og[side].source == "plates" else None
            T = _stance_targets(side, sg, R, o, st, flat, wsp, floor_z, radius_m,
                                settings.penetration_m, cop,
                                np.nan_to_num(grf_og[side].force[:, 2]), rate,
                                settings.cop_aware, weight, settings.fixed_footprints)
            targets[side] = _swing_targets(T, R, o, st, sg, floor_z, radius_m,
                                           settings.swing_clearance_m, rate)
    report: dict = {"ground_velocity_m_s": np.round(ground_velocity, 4).tolist(),
                    "stance_fraction": {s: round(float(stance[s].mean()), 3) for s in SIDES}}
    q_ref = q_og
    if settings.replant:
        ch = build_mujoco_model(skeleton, body, soles, floor_z)
        qpos = ch.qpos_from_q(q_og)
        weight = {s: np.ones(n) for s in SIDES}
        sol, resid = _ik(ch, qpos, targets, weight, settings.root_weight,
                         settings.root_weight_vertical, com_weight=settings.com_weight)
        corr = ch.q_from_qpos(sol) - q_og
        corr = _lowpass(corr, rate, settings.smooth_hz)
        q_ref = q_og + corr
        col = {c: i for i, c in enumerate(skeleton.coordinates)}
        jcols = [i for i, c in enumerate(skeleton.coordinates) if not c.startswith("root.")]
        tcols = [col["root.tx"], col["root.ty"], col["root.tz"]]
        report.update({
            "ik_residual_mm_max": round(float(resid.max() * 1000), 3),
            "joint_correction_deg_rms": round(float(np.degrees(
                np.sqrt(np.mean(corr[:, jcols] ** 2)))), 3),
            "joint_correction_deg_max": round(float(np.degrees(np.abs(corr[:, jcols]).max())),
                                              2),
            "pelvis_correction_cm_rms": round(float(100 * np.sqrt(np.mean(
                np.sum(corr[:, tcols] ** 2, axis=1)))), 3),
            "pelvis_correction_cm_max": round(float(100 * np.linalg.norm(corr[:, tcols],
                                                                         axis=1).max()), 2),
        })
        notes.append("stance feet re-planted on footprints (rigid sole rolling about its "
                     "heel and toe pivots); joint corrections "
                     f"{report['joint_correction_deg_rms']:.2f} deg RMS, pelvis "
                     f"{report['pelvis_correction_cm_rms']:.2f} cm RMS")
    else:
        ch = build_mujoco_model(skeleton, body, soles, floor_z)
    # the vertical force the kinematics need against the ground reaction: what a
    # simulation tracking the reference can reach in its GRF comparison
    report["kinematic_grf_vertical"] = _kinematic_grf_check(
        ch, {"reference": q_ref, "source": q_og}, np.asarray(time, float), grf_og,
        float(body.mass_kg))
    return ReferenceMotion(time=np.asarray(time, float), rate_hz=rate, q=q_ref, q_source=q_og,
                           ground_velocity=ground_velocity, grf=grf_og, stance=stance,
                           soles=soles, floor_z=float(floor_z), report=report,
                           notes=tuple(notes))
