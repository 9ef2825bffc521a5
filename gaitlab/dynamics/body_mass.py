"""Body mass from force plates: the vertical impulse over whole gait cycles.

Over any interval, ``integral(Fz dt) = m (g T + dvz)`` with ``dvz`` the change of the
centre of mass's vertical velocity.  Between two strikes of the same foot in steady gait
``dvz`` is ~0, so the mean total vertical GRF over whole cycles divided by ``g`` is the
body mass; a window that cuts a cycle would weigh its stance and swing unequally (a bias
of up to ~20 % over a single step).  When the body's motion is given, ``dvz`` is measured
and corrected for.

That only holds when every contact of the window landed on a plate.  With kinematic
support phases this is checked: every single-support stretch of the window must stand on
a loaded plate for most of its frames (the only foot on the ground stands on a plate;
``min_coverage`` is the share of stretches that must pass), and no flight stretch may
(otherwise a plate was struck by something else).  Without kinematics, the plates must
name their feet and the window must never leave both unloaded unless flight phases are
allowed.  When a check fails, the mass cannot be measured and the estimate says why.

When the plates do not cover whole cycles (over ground, a few plates in a walkway),
:func:`body_mass_from_stances` uses Newton's second law instead: while one foot stands
on a loaded plate and the other is off the ground, the plate measures the whole body's
vertical reaction, ``Fz(t) = m (a_Gz(t) + g)``, with ``a_Gz`` the centre of mass's
vertical acceleration from the kinematics (a mass-weighted mean, so independent of the
mass itself).  The least-squares ``m`` over those frames is the body mass.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gaitlab.capture.model import ForcePlate
from gaitlab.dynamics._signal import resample, runs
from gaitlab.dynamics.body_motion import GRAVITY, BodyMotion
from gaitlab.dynamics.support import SIDES, SupportPhases, contact_events
from gaitlab.errors import ParameterError

__all__ = [
    "BodyMassEstimate",
    "body_mass_from_plates",
    "body_mass_from_stances",
    "total_vertical_force",
]


@dataclass(frozen=True)
class BodyMassEstimate:
    """The mass measured by the plates, or why it could not be.

    mass_kg: None when not measurable (``reason`` says why).  start_s / stop_s: the
    window of whole cycles used; n_cycles; side: the foot whose strikes bound it;
    mean_vertical_n: the mean total vertical force there; coverage: the fraction of the
    window's single-support stretches standing on a loaded plate (kinematics given), or
    of its samples with a loaded plate (plates alone).
    """

    mass_kg: float | None
    measurable: bool
    reason: str
    start_s: float = float("nan")
    stop_s: float = float("nan")
    n_cycles: int = 0
    side: str | None = None
    mean_vertical_n: float = float("nan")
    coverage: float = float("nan")
    vertical_velocity_correction_kg: float = 0.0


def total_vertical_force(
    plates: Sequence[ForcePlate], times: np.ndarray | None = None
) -> tuple[np.ndarray, float, float]:
    """Sum of the plates' vertical forces on a common time base.

    The base is ``times`` when given, else the fastest plate's samples.  Unloaded samples
    (below each plate's threshold) count as zero, and so do times a plate does not cover.
    Returns the force ``(m,)`` N, the rate and the start time of the base.
    """
    if not plates:
        raise ParameterError("plates", "none", "at least one force plate")
    ref = max(plates, key=lambda p: p.rate_hz)
    if times is None:
        t = ref.start_time_s + np.arange(ref.n_samples) / ref.rate_hz
        rate, start = ref.rate_hz, ref.start_time_s
    else:
        t = np.asarray(times, float)
        rate = 1.0 / float(np.median(np.diff(t))) if t.size > 1 else ref.rate_hz
        start = float(t[0]) if t.size else 0.0
    total = np.zeros(t.shape)
    for p in plates:
        fz = np.asarray(p.force[:, 2], float)
        with np.errstate(invalid="ignore"):
            fz = np.where(np.isfinite(fz) & (fz > p.threshold_n), fz, 0.0)
        own_t = p.start_time_s + np.arange(p.n_samples) / p.rate_hz
        if own_t.shape == t.shape and np.allclose(own_t, t):
            total += fz
        else:
            total += np.nan_to_num(resample(fz, p.rate_hz, p.start_time_s, t))
    return total, rate, start


def _cycle_window(events, side_filter=None, covered=None, time=None):
    """The longest span between two strikes of one foot: (k, duration, side, t0, t1).

    covered (with time): ``(n,)`` bool, the frames where every contact is measured; the
    span must lie in one run of them (otherwise the first and last strikes are used).
    Ties go to the earliest span (right foot first).
    """
    bad_t = None
    if covered is not None:
        time = np.asarray(time, float)
        covered = np.asarray(covered, bool)
        bad_t = time[~covered]
    best = None
    for side in SIDES:
        if side_filter is not None and side != side_filter:
            continue
        strikes = [e.time_s for e in events if e.side == side and e.kind == "strike"]
        if len(strikes) < 2:
            continue
        if covered is None:
            pairs = [(0, len(strikes) - 1)]
        else:
            pairs = _covered_pairs(np.asarray(strikes, float), time, covered, bad_t)
        for i, j in pairs:
            cand = (j - i, strikes[j] - strikes[i], side, strikes[i], strikes[j])
            if best is None or cand[:2] > best[:2]:
                best = cand
    return best


def _covered_pairs(s: np.ndarray, time: np.ndarray, covered: np.ndarray,
                   bad_t: np.ndarray) -> list[tuple[int, int]]:
    """For each strike ``i``, the farthest later strike ``j`` such that the frames in
    ``[s[i], s[j]]`` exist and are all covered (a longer span from ``i`` beats any
    shorter one, so these are the only candidates)."""
    if np.any(np.diff(s) < 0) or np.any(np.diff(time) < 0) or not np.isfinite(s).all():
        # not in time order: every pair, each checked on the frames
        out = []
        for i in range(len(s)):
            for j in range(i + 1, len(s)):
                inside = (time >= s[i]) & (time <= s[j])
                if inside.any() and covered[inside].all():
                    out.append((i, j))
        return out
    # the first uncovered frame at or after each strike: the span must end before it
    k = np.searchsorted(bad_t, s, side="left")
    next_bad = np.append(bad_t, np.inf)[k]
    j_max = np.searchsorted(s, next_bad, side="left") - 1
    lo = np.searchsorted(time, s, side="left")
    hi = np.searchsorted(time, s[np.maximum(j_max, 0)], side="right")
    return [(i, int(j)) for i, j in enumerate(j_max) if j > i and hi[i] > lo[i]]


def body_mass_from_plates(
    plates: Sequence[ForcePlate],
    support: SupportPhases | None = None,
    body: BodyMotion | None = None,
    *,
    allow_flight: bool = False,
    min_coverage: float = 1.0,
    covered: np.ndarray | None = None,
) -> BodyMassEstimate:
    """Body mass from the plates' vertical impulse over whole gait cycles (see module).

    plates: canonical frame (Z up).  support: kinematic support phases (cycles and the
    coverage check come from them); without them the plates' ``foot`` must be set.
    body: when given, the centre of mass's vertical velocity change over the window is
    corrected for.  covered: with ``support``, ``(n,)`` bool at its frames, True where
    every foot in contact stands on a loaded plate (e.g. from the plates assigned to the
    feet); the cycles are then chosen inside those frames, so that a double support
    whose other foot is off the plates cannot enter the window.
    """
    g = float(np.linalg.norm(GRAVITY))
    fz, rate, start = total_vertical_force(plates)
    t = start + np.arange(fz.shape[0]) / rate
    if support is not None:
        events = support.events()
        if covered is not None:
            window = _cycle_window(events, covered=np.asarray(covered, bool),
                                   time=support.time)
            if window is None:
                return BodyMassEstimate(None, False, "no whole gait cycle whose every "
                                        "contact stands on a loaded plate")
        else:
            window = _cycle_window(events)
        if window is None:
            return BodyMassEstimate(None, False, "fewer than two strikes of the same foot: "
                                    "no whole gait cycle to average over")
        k, _, side, t0, t1 = window
        inside = (support.time >= t0) & (support.time < t1)
        # Plate loading at the kinematics' frames.
        loaded_k = np.interp(support.time, t, fz, left=np.nan, right=np.nan) > min(
            p.threshold_n for p in plates)
        single = inside & ((support.phase == "single_right") | (support.phase == "single_left"))
        flight = inside & (support.phase == "none")
        # A single-support stretch stands on a plate when the plates are loaded for most
        # of it (its first and last frames may fall below a plate's threshold).
        starts, stops = runs(single)
        on = [np.mean(loaded_k[a:b]) >= 0.5 for a, b in zip(starts, stops, strict=True)]
        coverage = float(np.mean(on)) if on else float("nan")
        if t0 < t[0] or t1 > t[-1]:
            return BodyMassEstimate(None, False, "the plates do not cover the gait cycles",
                                    t0, t1, k, side, coverage=coverage)
        if not on:
            return BodyMassEstimate(None, False, "no single support in the cycles: coverage "
                                    "cannot be checked", t0, t1, k, side)
        if coverage < min_coverage:
            missed = len(on) - int(np.sum(on))
            return BodyMassEstimate(
                None, False, f"{missed} of {len(on)} single-support stretches stand on no "
                "loaded plate: some contacts land off the plates", t0, t1, k, side,
                coverage=coverage)
        fs, fe = runs(flight)
        if any(np.mean(loaded_k[a:b]) >= 0.5 for a, b in zip(fs, fe, strict=True)):
            return BodyMassEstimate(None, False, "a plate is loaded while both feet are off "
                                    "the ground: the plates measure something else", t0, t1, k,
                                    side, coverage=coverage)
    else:
        if not all(p.foot in SIDES for p in plates):
            return BodyMassEstimate(None, False, "without kinematics the plates must say which "
                                    "foot loads them to find whole cycles")
        contact = {s: total_vertical_force([p for p in plates if p.foot == s], t)[0] > 0
                   if any(p.foot == s for p in plates) else np.zeros(len(t), dtype=bool)
                   for s in SIDES}
        events = contact_events(contact, t, rate)
        window = _cycle_window(events)
        if window is None:
            return BodyMassEstimate(None, False, "fewer than two strikes of the same foot on "
                                    "the plates: no whole gait cycle to average over")
        k, _, side, t0, t1 = window
        inside = (t >= t0) & (t < t1)
        unloaded = inside & ~(contact["right"] | contact["left"])
        coverage = 1.0 - float(np.mean(unloaded[inside]))
        if unloaded.any() and not allow_flight:
            s0, e0 = runs(unloaded)
            return BodyMassEstimate(
                None, False, f"no plate is loaded for {(e0 - s0).max() / rate * 1000:.0f} ms "
                "inside the cycles: a contact landed off the plates (pass allow_flight for "
                "running)", t0, t1, k, side, coverage=coverage)
    inside = (t >= t0) & (t < t1)
    duration = float(np.count_nonzero(inside)) / rate
    impulse = float(np.sum(fz[inside])) / rate
    dvz = 0.0
    if body is not None:
        m = np.array([seg.mass_kg for seg in body.segments])
        vz = np.einsum("s,sn->n", m, np.stack([seg.com_velocity[:, 2] for seg in body.segments]))
        vz = vz / m.sum()
        v0, v1 = np.interp([t0, t1], body.time, vz)
        if np.isfinite(v0) and np.isfinite(v1):
            dvz = float(v1 - v0)
    mass = impulse / (g * duration + dvz)
    plain = impulse / (g * duration)
    return BodyMassEstimate(
        mass_kg=float(mass),
        measurable=True,
        reason=f"mean vertical force over {k} whole cycle(s) of the {side} foot",
        start_s=float(t0),
        stop_s=float(t1),
        n_cycles=int(k),
        side=side,
        mean_vertical_n=impulse / duration,
        coverage=coverage,
        vertical_velocity_correction_kg=float(mass - plain),
    )


def body_mass_from_stances(
    measured_vertical: dict[str, np.ndarray],
    on_plate: dict[str, np.ndarray],
    support: SupportPhases,
    body: BodyMotion,
    *,
    min_frames: int = 10,
    min_weight_fraction: float = 0.2,
) -> BodyMassEstimate:
    """Body mass from single-support stances on plates, by Newton's second law.

    measured_vertical: side -> ``(n,)`` N, the plates' vertical reaction on each foot at
    the body's frames (NaN where unknown); on_plate: side -> ``(n,)`` bool, the frames
    where a plate carries that foot.  Frames used: one foot in kinematic contact and on a
    loaded plate, the other off the ground.  ``m = sum(Fz (a_z + g)) / sum((a_z + g)^2)``.
    Frames whose force is below ``min_weight_fraction`` of the first estimate (a foot
    landing or leaving) are dropped and the estimate is taken again.
    """
    g = float(np.linalg.norm(GRAVITY))
    az = body.centre_of_mass_acceleration()[:, 2] + g
    fz_all, az_all, count = [], [], 0
    stances = 0
    for side in SIDES:
        other = SIDES[1 - SIDES.index(side)]
        sel = (support.contact[side] & ~support.contact[other]
               & np.asarray(on_plate[side], bool))
        fz = np.asarray(measured_vertical[side], float)
        sel &= np.isfinite(fz) & np.isfinite(az)
        stances += len(runs(sel)[0])
        fz_all.append(fz[sel])
        az_all.append(az[sel])
        count += int(sel.sum())
    if count < min_frames:
        return BodyMassEstimate(None, False, f"{count} frames of single support on a plate: "
                                f"too few (at least {min_frames}) to weigh the subject")
    f = np.concatenate(fz_all)
    a = np.concatenate(az_all)
    m = float(np.sum(f * a) / np.sum(a * a))
    keep = f > min_weight_fraction * m * g
    if keep.sum() >= min_frames:
        f, a = f[keep], a[keep]
        m = float(np.sum(f * a) / np.sum(a * a))
    spread = float(np.sqrt(np.mean((f - m * a) ** 2)) / g)
    return BodyMassEstimate(
        mass_kg=m, measurable=True,
        reason=(f"Newton's second law over {stances} single-support stance(s) on the plates "
                f"({f.size} frames; residual {spread:.1f} kg rms)"),
        n_cycles=0, mean_vertical_n=float(np.mean(f)), coverage=float("nan"))
