"""Inverse dynamics with measured ground reactions: the joint moments a gait lab computes.

The plates (:class:`~gaitlab.capture.model.ForcePlate`, already in the canonical frame,
see :meth:`Capture.canonical_plates`) are brought to the kinematics' frames:

1. each plate's wrench is taken about a fixed point of the plate (its centre), the
   force and that moment — linear, well defined even where the plate is unloaded, unlike
   the centre of pressure — are low-pass filtered (zero-phase Butterworth) below the
   kinematics' Nyquist frequency, or at the cutoff the kinematics were filtered with
   (filtering both alike avoids impact artefacts in the joint moments), then interpolated
   at the kinematics' frame times;
2. every loaded stretch of a plate is assigned to a foot: the foot the file names
   (``ForcePlate.foot``, e.g. from an OpenSim ExternalLoads file), else the foot whose
   contact landmarks lie closest to the stretch's centre of pressure;
3. each foot's reaction (the sum of its plates) is reduced to a centre of pressure and a
   free moment, and :func:`~gaitlab.dynamics.newton_euler.inverse_dynamics` solves the
   legs bottom-up from the feet and the upper body top-down: what is left at the pelvis is
   the residual force and moment that measure how consistent kinematics, body model and
   plates are.

The residuals are judged against OpenSim's guidelines for residuals (the thresholds of
the OpenSim documentation, "Simulation with OpenSim – Best Practices", residual
reduction: maximum residual force good <= 10 N, okay <= 25 N; RMS residual force good
<= 5 N, okay <= 10 N; maximum residual moment good <= 50 N·m, okay <= 75 N·m; RMS
residual moment good <= 30 N·m, okay <= 50 N·m) and the relative rule of Hicks et al.
2015 (J Biomech Eng 137:020905): residual forces under 5 % of the peak external force,
residual moments under 1 % of the centre-of-mass height times that force.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from gaitlab.capture.model import ForcePlate
from gaitlab.dynamics._signal import finite_rows, median_of_finite, resample, runs
from gaitlab.dynamics.body_motion import (
    BodyMotion,
    cross,
    float_tuple,
    nan_to_num,
    nan_to_num_scalar,
)
from gaitlab.dynamics.newton_euler import JointLoads, inverse_dynamics
from gaitlab.dynamics.support import SIDES
from gaitlab.dynamics.wrench import GroundReaction
from gaitlab.errors import ParameterError

__all__ = [
    "PlateAssignment",
    "ResidualCheck",
    "LabIDResult",
    "ResampledPlate",
    "resample_plate",
    "resample_plates",
    "plates_to_feet",
    "plate_contacts",
    "residual_checks",
    "lab_inverse_dynamics",
    "OPENSIM_RESIDUAL_GUIDELINES",
]

#: OpenSim's residual guidelines: quantity -> (good upper bound, okay upper bound).
OPENSIM_RESIDUAL_GUIDELINES = {
    "max residual force (N)": (10.0, 25.0),
    "RMS residual force (N)": (5.0, 10.0),
    "max residual moment (N·m)": (50.0, 75.0),
    "RMS residual moment (N·m)": (30.0, 50.0),
}


@dataclass(frozen=True)
class PlateAssignment:
    """One loaded stretch of a plate and the foot it was given to (None: nobody's).

    start_s / stop_s: the stretch, s; distance_m: median horizontal distance from its
    centre of pressure to the chosen foot's landmarks; by: ``"file"`` or ``"proximity"``.
    """

    plate: str
    side: str | None
    start_s: float
    stop_s: float
    distance_m: float
    by: str


@dataclass(frozen=True)
class ResidualCheck:
    """A residual judged against a guideline: verdict ``"good"``, ``"okay"`` or ``"bad"``."""

    name: str
    value: float
    good: float
    okay: float
    verdict: str
    reference: str


@dataclass(frozen=True, eq=False)
class ResampledPlate:
    """A plate at the kinematics' frames: force ``(n, 3)``, moment about ``point``, the
    loaded frames ``(n,)``, the plate surface height ``surface_z`` and its CoP."""

    name: str
    foot: str | None
    force: np.ndarray
    moment: np.ndarray
    point: np.ndarray
    loaded: np.ndarray
    surface_z: float
    cop: np.ndarray


@dataclass(frozen=True, eq=False)
class LabIDResult:
    """Joint loads from measured ground reactions and the residuals at the pelvis.

    grf: the measured reaction per foot at the kinematics' frames.  residual_*_rms and
    residual_*_max: ``(3,)`` per lab axis, N and N·m, over the frames where everything is
    known.  checks: the residuals against OpenSim's and Hicks et al.'s guidelines.
    """

    loads: JointLoads
    grf: dict[str, GroundReaction]
    plates: tuple[ResampledPlate, ...]
    assignments: tuple[PlateAssignment, ...]
    measured_contact: dict[str, np.ndarray]
    residual_force_rms: np.ndarray
    residual_moment_rms: np.ndarray
    residual_force_max: np.ndarray
    residual_moment_max: np.ndarray
    checks: tuple[ResidualCheck, ...]
    notes: tuple[str, ...]


def _plate_point(plate: ForcePlate) -> np.ndarray:
    c = np.asarray(plate.corners, float)
    if np.isfinite(c).all():
        return c.mean(axis=0)
    cop = np.asarray(plate.cop, float)
    if cop.ndim == 2 and cop.shape[1] == 3:
        # compiled: np.nanmean(cop[good], axis=0) of the finite rows (the same sums)
        mean, count = _finite_row_mean(cop)
        return mean if count else np.zeros(3)
    good = np.isfinite(cop).all(axis=1)
    return np.nanmean(cop[good], axis=0) if good.any() else np.zeros(3)


@njit(cache=True, error_model="numpy")
def _finite_row_mean(x):  # pragma: no cover - compiled
    """The mean of the rows of ``x`` ``(n, 3)`` that are finite and their count: the
    rows added one after the other, divided by the count (numpy's mean over rows)."""
    out = np.zeros(3)
    c = 0
    for t in range(x.shape[0]):
        a, b, d = x[t, 0], x[t, 1], x[t, 2]
        if not (np.isfinite(a) and np.isfinite(b) and np.isfinite(d)):
            continue
        out[0] += a  # from 0.0, as numpy's sums
        out[1] += b
        out[2] += d
        c += 1
    if c:
        out /= c
    return out, c


def _surface_z(plate: ForcePlate) -> float:
    c = np.asarray(plate.corners, float)
    if np.isfinite(c[:, 2]).all():
        return float(c[:, 2].mean())
    z = np.asarray(plate.cop, float)[:, 2]
    z = z[np.isfinite(z)]
    return median_of_finite(z) if z.size else 0.0


def resample_plate(
    plate: ForcePlate, times: np.ndarray, cutoff_hz: float | None, kinematics_rate_hz: float
) -> ResampledPlate:
    """One plate's wrench, anti-alias filtered and resampled at ``times`` (see module)."""
    both_in, point = _wrench_in(plate)
    both = resample(both_in, plate.rate_hz, plate.start_time_s, times,
                    _cutoff(cutoff_hz, kinematics_rate_hz))
    return _resampled(plate, both, point)


def resample_plates(
    plates: Sequence[ForcePlate], times: np.ndarray, cutoff_hz: float | None,
    kinematics_rate_hz: float,
) -> tuple[ResampledPlate, ...]:
    """:func:`resample_plate` of each plate, the same values.  Plates sampled alike (the
    force sets of one GRF file, the plates of one C3D file: one rate, start and length)
    are filtered and resampled as one block of columns: each column's filter and
    interpolation are its own, and the compiled filter runs a dozen columns side by
    side in about the time of six (~0.14 ms of the ~0.36 ms two plates took)."""
    plates = tuple(plates)
    if len(plates) < 2 or len({(p.rate_hz, p.start_time_s, np.shape(p.force)[0])
                               for p in plates}) != 1:
        return tuple(resample_plate(p, times, cutoff_hz, kinematics_rate_hz) for p in plates)
    ins = [_wrench_in(p) for p in plates]
    block = resample(np.concatenate([w for w, _ in ins], axis=1), plates[0].rate_hz,
                     plates[0].start_time_s, times, _cutoff(cutoff_hz, kinematics_rate_hz))
    return tuple(_resampled(p, block[:, 6 * i:6 * i + 6], point)
                 for i, (p, (_, point)) in enumerate(zip(plates, ins, strict=True)))


def _cutoff(cutoff_hz: float | None, kinematics_rate_hz: float) -> float:
    """The anti-alias cutoff, Hz: ``cutoff_hz``, at most 0.4 of the kinematics' rate."""
    nyquist_cut = 0.4 * kinematics_rate_hz
    return nyquist_cut if cutoff_hz is None else min(cutoff_hz, nyquist_cut)


def _wrench_in(plate: ForcePlate) -> tuple[np.ndarray, np.ndarray]:
    """A plate's wrench at its own samples ``(n, 6)`` (force N, moment about the plate's
    point N·m; zero where it is not loaded) and that point, m."""
    f = np.asarray(plate.force, float)
    cop = np.asarray(plate.cop, float)
    free = np.asarray(plate.free_moment, float)
    point = _plate_point(plate)
    if f.ndim == 2 and f.shape[1] == 3 and cop.shape == f.shape and free.shape == f.shape:
        both_in, _ = _plate_wrench(f, cop, free, point, float(plate.threshold_n))
    else:
        both_in, _ = _plate_wrench_numpy(f, cop, free, point, plate.threshold_n)
    return both_in, point


def _resampled(plate: ForcePlate, both: np.ndarray, point: np.ndarray) -> ResampledPlate:
    """The resampled plate from its wrench resampled at the kinematics' frames ``(k, 6)``
    (a view is fine: everything kept is a new array)."""
    if both.ndim == 2 and both.shape[1] == 6 and both.dtype == np.float64:
        # compiled: the numpy steps below, the same values
        fr, mr, on = _loaded_wrench(both, float(plate.threshold_n))
    else:
        fr, mr, on = _loaded_wrench_numpy(both, plate.threshold_n)
    z = _surface_z(plate)
    gr = GroundReaction.from_wrench("", "", nan_to_num(fr), nan_to_num(mr), point, z,
                                    min_force_n=plate.threshold_n)
    cop_k = np.where(on[:, None], gr.cop, np.nan)
    points = np.empty(fr.shape)
    points[...] = point  # np.broadcast_to(point, fr.shape).copy()
    return ResampledPlate(plate.name, plate.foot, fr, mr, points, on, z, cop_k)


def _loaded_wrench_numpy(both, threshold_n):
    """The resampled force and moment ``(k, 3)`` each where the plate is loaded (its
    vertical force finite and above the threshold), elsewhere 0 (NaN where unknown),
    and that mask (what :func:`_loaded_wrench` compiles)."""
    fr, mr = both[:, :3], both[:, 3:]
    with np.errstate(invalid="ignore"):
        on = np.isfinite(fr[:, 2]) & (fr[:, 2] > threshold_n)
    fr = np.where(on[:, None], fr, np.where(np.isfinite(fr), 0.0, np.nan))
    mr = np.where(on[:, None], mr, np.where(np.isfinite(mr), 0.0, np.nan))
    return fr, mr, on


@njit(cache=True, error_model="numpy")
def _loaded_wrench(both, threshold):  # pragma: no cover - compiled
    """:func:`_loaded_wrench_numpy` sample by sample: the same values (NaN there is
    numpy's ``np.nan``), new C-ordered arrays."""
    k = both.shape[0]
    fr = np.empty((k, 3))
    mr = np.empty((k, 3))
    on = np.empty(k, dtype=np.bool_)
    for t in range(k):
        fz = both[t, 2]
        o = np.isfinite(fz) and fz > threshold
        on[t] = o
        for i in range(3):
            a = both[t, i]
            b = both[t, 3 + i]
            fr[t, i] = a if o else (0.0 if np.isfinite(a) else np.nan)
            mr[t, i] = b if o else (0.0 if np.isfinite(b) else np.nan)
    return fr, mr, on


def _plate_wrench_numpy(f, cop, free, point, threshold_n):
    """The loaded samples and the wrench ``[force, moment about point]`` ``(n, 6)``
    that :func:`resample_plate` filters (what :func:`_plate_wrench` compiles)."""
    with np.errstate(invalid="ignore"):
        loaded = np.isfinite(cop).all(axis=1) & np.isfinite(f).all(axis=1) & (
            f[:, 2] > threshold_n)
    # Unloaded samples are plate noise: no force, no moment (the CoP is undefined there).
    f = np.where(loaded[:, None], f, 0.0)
    m = np.where(loaded[:, None], cross(np.nan_to_num(cop - point), f) + np.nan_to_num(free),
                 0.0)
    return np.concatenate([f, m], axis=1), loaded


@njit(cache=True, error_model="numpy")
def _plate_wrench(f, cop, free, point, threshold):  # pragma: no cover - compiled
    """:func:`_plate_wrench_numpy` sample by sample: the same operations, the same
    values."""
    n = f.shape[0]
    out = np.zeros((n, 6))
    loaded = np.zeros(n, dtype=np.bool_)
    for t in range(n):
        ok = f[t, 2] > threshold
        for i in range(3):
            ok = ok and np.isfinite(cop[t, i]) and np.isfinite(f[t, i])
        if not ok:
            continue  # zero force, zero moment
        loaded[t] = True
        a0 = nan_to_num_scalar(cop[t, 0] - point[0])
        a1 = nan_to_num_scalar(cop[t, 1] - point[1])
        a2 = nan_to_num_scalar(cop[t, 2] - point[2])
        b0, b1, b2 = f[t, 0], f[t, 1], f[t, 2]
        out[t, 0] = b0
        out[t, 1] = b1
        out[t, 2] = b2
        out[t, 3] = (a1 * b2 - a2 * b1) + nan_to_num_scalar(free[t, 0])
        out[t, 4] = (a2 * b0 - a0 * b2) + nan_to_num_scalar(free[t, 1])
        out[t, 5] = (a0 * b1 - a1 * b0) + nan_to_num_scalar(free[t, 2])
    return out, loaded


def _foot_distance(body: BodyMotion, side: str, cop: np.ndarray, frames: slice) -> np.ndarray:
    """Horizontal distance (m) from each CoP to the nearest landmark of a foot, over
    ``frames`` (``cop`` holds those frames only)."""
    pts = np.stack([np.asarray(p, float)[frames] for p in body.feet[side].points.values()],
                   axis=1)
    d = np.linalg.norm(pts[:, :, :2] - cop[:, None, :2], axis=2)
    with np.errstate(invalid="ignore"):
        return np.nanmin(np.where(np.isfinite(d), d, np.inf), axis=1)


def _median_foot_distance(body: BodyMotion, side: str, cop: np.ndarray, s0: int,
                          e0: int) -> float:
    """``np.nanmedian(_foot_distance(body, side, cop, slice(s0, e0)))``, compiled."""
    pts = float_tuple(body.feet[side].points.values())
    if (not pts or any(p.ndim != 2 or p.shape[1] != 3 for p in pts) or cop.ndim != 2
            or cop.shape[1] < 2):
        return float(np.nanmedian(_foot_distance(body, side, cop, slice(s0, e0))))
    return float(_median_distance_kernel(pts, np.ascontiguousarray(cop, dtype=float), s0,
                                         e0))


@njit(cache=True, error_model="numpy")
def _median_distance_kernel(pts, cop, s0, e0):  # pragma: no cover - compiled
    """Per frame ``s0 + t`` the smallest horizontal distance from ``cop[t]`` to the
    landmarks ``pts`` (each ``(n, 3)``; a non-finite distance counts as infinite), and
    the median of those: :func:`_foot_distance` and ``np.nanmedian`` (the middle value
    or the mean of the middle two), the same values."""
    m = e0 - s0
    d = np.empty(m)
    for t in range(m):
        best = np.inf
        cx, cy = cop[t, 0], cop[t, 1]
        for p in pts:
            dx = p[s0 + t, 0] - cx
            dy = p[s0 + t, 1] - cy
            v = np.sqrt(dx * dx + dy * dy)
            if np.isfinite(v) and v < best:
                best = v
        d[t] = best
    if m == 0:
        return np.nan
    s = np.sort(d)
    if m % 2 == 1:
        return s[m // 2]
    return (s[m // 2 - 1] + s[m // 2]) / 2


@njit(cache=True, error_model="numpy")
def _add_stretch(fs, ms, zs, f, m, p, surface_z, s0, e0):  # pragma: no cover - compiled
    """One plate's loaded stretch ``s0:e0`` added to a foot's sums in place (what
    :func:`plates_to_feet` did in numpy, the same operations): ``fs += f``,
    ``ms += m + cross(p, f)``, ``zs += surface_z * f[:, 2]``."""
    for t in range(s0, e0):
        c0 = p[t, 1] * f[t, 2] - p[t, 2] * f[t, 1]
        c1 = p[t, 2] * f[t, 0] - p[t, 0] * f[t, 2]
        c2 = p[t, 0] * f[t, 1] - p[t, 1] * f[t, 0]
        for i in range(3):
            fs[t, i] += f[t, i]
        ms[t, 0] += m[t, 0] + c0
        ms[t, 1] += m[t, 1] + c1
        ms[t, 2] += m[t, 2] + c2
        zs[t] += surface_z * f[t, 2]


@njit(cache=True, error_model="numpy")
def _side_wrench(force, moment, zsum):  # pragma: no cover - compiled
    """One foot's summed wrench made finite, with its surface height (what
    :func:`plates_to_feet` did in numpy, the same operations): ``nan_to_num(force)``,
    ``nan_to_num(moment)`` and ``nan_to_num(where(Fz > 0, zsum / Fz, 0))``."""
    n = force.shape[0]
    fn = np.empty((n, 3))
    mn = np.empty((n, 3))
    z = np.empty(n)
    for t in range(n):
        for i in range(3):
            fn[t, i] = nan_to_num_scalar(force[t, i])
            mn[t, i] = nan_to_num_scalar(moment[t, i])
        fz = force[t, 2]
        z[t] = nan_to_num_scalar(zsum[t] / fz) if fz > 0 else 0.0
    return fn, mn, z


@njit(cache=True, error_model="numpy")
def _side_gaps(force, f0, cop0, free0, defined):  # pragma: no cover - compiled
    """The reduced reaction's gaps (what :func:`plates_to_feet` did in numpy, the same
    values): force and CoP NaN on frames the plates do not cover (``force`` not finite),
    CoP NaN and free moment 0 on unloaded frames (no CoP and a zero force); new arrays."""
    n = force.shape[0]
    f = f0.copy()
    cop = cop0.copy()
    free = free0.copy()
    for t in range(n):
        unknown = not (np.isfinite(force[t, 0]) and np.isfinite(force[t, 1])
                       and np.isfinite(force[t, 2]))
        if unknown:
            for i in range(3):
                f[t, i] = np.nan
                cop[t, i] = np.nan
        elif not defined[t] and (abs(f[t, 0]) + abs(f[t, 1])) + abs(f[t, 2]) == 0:
            for i in range(3):
                cop[t, i] = np.nan
                free[t, i] = 0.0
    return f, cop, free


def plates_to_feet(
    body: BodyMotion,
    plates: Sequence[ForcePlate],
    cutoff_hz: float | None = None,
    max_distance_m: float = 0.25,
) -> tuple[dict[str, GroundReaction], tuple[ResampledPlate, ...], tuple[PlateAssignment, ...],
           list[str]]:
    """The measured reaction on each foot at the body's frames, and how it was assigned."""
    if not plates:
        raise ParameterError("plates", "none", "at least one force plate or GRF force set")
    times = body.time
    notes: list[str] = []
    res = resample_plates(plates, times, cutoff_hz, body.rate_hz)
    n = body.n_frames
    force = {s: np.zeros((n, 3)) for s in SIDES}
    moment = {s: np.zeros((n, 3)) for s in SIDES}  # about the lab origin
    zsum = {s: np.zeros(n) for s in SIDES}
    assignments = []
    for rp in res:
        nan = ~finite_rows(rp.force)  # ~np.isfinite(rp.force).all(axis=1)
        for s0, e0 in zip(*runs(rp.loaded), strict=True):  # loaded stretches, a few per plate
            sl = slice(s0, e0)
            t0, t1 = float(times[s0]), float(times[e0 - 1])
            if rp.foot in SIDES:
                side, by = rp.foot, "file"
                dist = _median_foot_distance(body, side, rp.cop[sl], s0, e0) \
                    if side in body.feet else float("nan")
            else:
                if not all(s in body.feet for s in SIDES):
                    raise ParameterError("body.feet", sorted(body.feet),
                                         "both feet's landmarks to assign plates by proximity")
                dists = {s: _median_foot_distance(body, s, rp.cop[sl], s0, e0)
                         for s in SIDES}
                side = min(dists, key=dists.get)
                dist, by = dists[side], "proximity"
                if not dist <= max_distance_m:
                    notes.append(f"plate {rp.name}: load from {t0:.3f} to {t1:.3f} s is "
                                 f"{dist:.2f} m from either foot; not applied")
                    assignments.append(PlateAssignment(rp.name, None, t0, t1, dist, by))
                    continue
            assignments.append(PlateAssignment(rp.name, side, t0, t1, dist, by))
            _add_stretch(force[side], moment[side], zsum[side], rp.force, rp.moment,
                         rp.point, float(rp.surface_z), s0, e0)
        for s in SIDES:  # frames the plates do not cover are unknown, not unloaded
            force[s][nan] = np.nan
            moment[s][nan] = np.nan
    grf = {}
    origin = np.zeros(3)
    for s in SIDES:
        seg = body.feet[s].segment if s in body.feet else f"foot_{s[0]}"
        fn, mn, z = _side_wrench(force[s], moment[s], zsum[s])
        gr = GroundReaction.from_wrench(s, seg, fn, mn, origin, z)
        f, cop, free = _side_gaps(force[s], gr.force, gr.cop, gr.free_moment, gr.cop_defined)
        grf[s] = GroundReaction(s, seg, f, cop, free, gr.cop_defined)
    return grf, res, tuple(assignments), notes


def plate_contacts(
    plates: Sequence[ForcePlate], assignments: Sequence[PlateAssignment]
) -> tuple[dict[str, np.ndarray], float, float]:
    """Loaded samples per foot at the plates' own rate (for contact timing errors).

    Returns side -> bool ``(m,)``, the rate and the start time.  All plates must share
    one rate and start time (as the plates of one C3D file or one GRF file do).
    """
    rates = {p.rate_hz for p in plates}
    starts = {p.start_time_s for p in plates}
    if len(rates) != 1 or len(starts) != 1:
        raise ParameterError("plates", sorted(rates), "plates sampled alike (one rate and start)")
    rate, start = rates.pop(), starts.pop()
    m = max(p.n_samples for p in plates)
    out = {s: np.zeros(m, dtype=bool) for s in SIDES}
    by_name = {p.name: p for p in plates}
    t = start + np.arange(m) / rate  # increasing: each window is one slice of it
    loaded: dict[str, np.ndarray] = {}
    # The stretch was found at the kinematics' rate: widen it by one frame each side.
    pad = 1.0 / rate + 0.05
    for a in assignments:
        if a.side is None or not (np.isfinite(a.start_s) and np.isfinite(a.stop_s)):
            continue
        if a.plate not in loaded:
            p = by_name[a.plate]
            lp = np.zeros(m, dtype=bool)
            with np.errstate(invalid="ignore"):
                lp[: p.n_samples] = p.force[:, 2] > p.threshold_n
            loaded[a.plate] = lp
        i0 = int(np.searchsorted(t, a.start_s - pad, side="left"))
        i1 = int(np.searchsorted(t, a.stop_s + pad, side="right"))
        out[a.side][i0:i1] |= loaded[a.plate][i0:i1]
    return out, rate, start


def _stats(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    good = finite_rows(x)  # np.isfinite(x).all(axis=1)
    if not good.any():
        nan = np.full(3, np.nan)
        return nan, nan, good
    y = x[good]
    return np.sqrt(np.mean(y**2, axis=0)), np.max(np.abs(y), axis=0), good


def residual_checks(
    force_rms: np.ndarray,
    force_max: np.ndarray,
    moment_rms: np.ndarray,
    moment_max: np.ndarray,
    peak_external_force_n: float,
    com_height_m: float,
) -> tuple[ResidualCheck, ...]:
    """The residuals against the guidelines (largest component of each)."""
    def verdict(v, good, okay):
        if not np.isfinite(v):
            return "n/a"
        return "good" if v <= good else ("okay" if v <= okay else "bad")

    opensim = "OpenSim documentation, Simulation with OpenSim - Best Practices (RRA)"
    values = {
        "max residual force (N)": float(np.max(force_max)),
        "RMS residual force (N)": float(np.max(force_rms)),
        "max residual moment (N·m)": float(np.max(moment_max)),
        "RMS residual moment (N·m)": float(np.max(moment_rms)),
    }
    checks = [ResidualCheck(k, v, *OPENSIM_RESIDUAL_GUIDELINES[k],
                            verdict(v, *OPENSIM_RESIDUAL_GUIDELINES[k]), opensim)
              for k, v in values.items()]
    hicks = "Hicks et al. 2015, J Biomech Eng 137:020905"
    f_lim = 0.05 * peak_external_force_n
    m_lim = 0.01 * com_height_m * peak_external_force_n
    checks.append(ResidualCheck("max residual force / 5% peak external force",
                                values["max residual force (N)"], f_lim, f_lim,
                                verdict(values["max residual force (N)"], f_lim, f_lim), hicks))
    checks.append(ResidualCheck("RMS residual moment / 1% COM height x peak external force",
                                values["RMS residual moment (N·m)"], m_lim, m_lim,
                                verdict(values["RMS residual moment (N·m)"], m_lim, m_lim),
                                hicks))
    return tuple(checks)


def lab_inverse_dynamics(
    body: BodyMotion,
    plates: Sequence[ForcePlate],
    *,
    cutoff_hz: float | None = None,
    max_distance_m: float = 0.25,
    feet: tuple | None = None,
) -> LabIDResult:
    """Standard lab inverse dynamics from measured plates (canonical frame), see module.

    ``cutoff_hz``: the low-pass cutoff for the plate signals (default 0.4 x the
    kinematics' frame rate, an anti-alias filter only; pass the kinematics' own cutoff to
    filter both alike).  feet: what :func:`plates_to_feet` returned for these plates,
    the same frames and feet and these ``cutoff_hz`` and ``max_distance_m``, when the
    caller already has it (it is not computed again).
    """
    if feet is None:
        feet = plates_to_feet(body, plates, cutoff_hz, max_distance_m)
    grf, res, assignments, notes = feet
    notes = list(notes)
    loads = inverse_dynamics(body, grf)
    f_rms, f_max, good = _stats(loads.residual_force)
    m_rms, m_max, _ = _stats(loads.residual_moment)
    total = sum(nan_to_num(grf[s].force) for s in SIDES)
    peak = float(np.max(np.linalg.norm(total, axis=1))) if total.size else 0.0
    com = body.centre_of_mass()
    com_h = float(np.nanmean(com[:, 2])) if np.isfinite(com).any() else 1.0
    if not good.all():
        notes.append(f"{int((~good).sum())} frame(s) without plate or kinematic data are "
                     "left out of the residual statistics")
    contact = {s: nan_to_num(grf[s].force[:, 2]) > 0 for s in SIDES}
    return LabIDResult(
        loads=loads,
        grf=grf,
        plates=res,
        assignments=assignments,
        measured_contact=contact,
        residual_force_rms=f_rms,
        residual_moment_rms=m_rms,
        residual_force_max=f_max,
        residual_moment_max=m_max,
        checks=residual_checks(f_rms, f_max, m_rms, m_max, peak, com_h),
        notes=tuple(notes),
    )
