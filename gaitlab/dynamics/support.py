"""Support phases from kinematics alone: which foot touches the ground, frame by frame.

A landmark of a foot (heel, toe, metatarsal heads...) is *on the ground* when it is low —
close to the height it has when it rests on the floor — and moves with the ground.  Over
ground the ground is at rest; on a treadmill it is the belt, and a stance foot travels
backwards at belt speed, so "foot at rest" would miss every stance.  The ground velocity
is therefore measured, not assumed: it is the median horizontal velocity of the
landmarks over the samples where they are low and not moving vertically (the stance
samples of both feet share the belt's velocity; over ground it comes out near zero).  A
landmark's speed is then taken relative to that ground velocity.

Two thresholds give hysteresis: a contact starts only where a landmark is clearly
grounded (low, slow, no vertical motion) and lasts while it stays within the looser
bounds; contacts shorter than ``min_contact_s`` and gaps shorter than ``min_gap_s`` are
chatter and removed.  The speed thresholds are fractions of the trial's own swing speed,
so walking and running (where both feet leave the ground, ``"none"``) use one rule.

Phases per frame: ``"double"``, ``"single_right"``, ``"single_left"``, ``"none"``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from gaitlab.dynamics._signal import (
    fill_nan,
    finite_median,
    finite_percentile,
    lowpass_and_derivative,
    runs,
)
from gaitlab.dynamics.body_motion import BodyMotion, FootContactPoints
from gaitlab.errors import ParameterError

__all__ = [
    "PHASES",
    "SIDES",
    "SupportParameters",
    "SupportPhases",
    "ContactEvent",
    "TimingError",
    "detect_support",
    "detect_support_from_feet",
    "phases_from_contacts",
    "contact_events",
    "contact_timing_error",
]

PHASES = ("double", "single_right", "single_left", "none")
SIDES = ("right", "left")

# Landmarks that never come near the floor (an ankle marker) are not contact points.
_NON_CONTACT_MARGIN_M = 0.05


@dataclass(frozen=True)
class SupportParameters:
    """Thresholds of the contact rule (SI units).

    height_on_m / height_off_m: height above the landmark's resting height to start /
        to keep a contact.
    speed_on_fraction / speed_off_fraction: landmark speed relative to the ground, as a
        fraction of the trial's swing speed (95th percentile of the landmark speeds), to
        start / keep a contact.
    vertical_speed_on_fraction: to start a contact the vertical speed must also be below
        this fraction of the 95th percentile of the landmarks' vertical speeds.
    min_contact_s / min_gap_s: shortest contact kept, longest gap filled.
    velocity_cutoff_hz: low-pass cutoff applied before differentiating positions.
    rest_percentile: the percentile of a landmark's height taken as its resting height.
    """

    height_on_m: float = 0.02
    height_off_m: float = 0.035
    speed_on_fraction: float = 0.15
    speed_off_fraction: float = 0.30
    vertical_speed_on_fraction: float = 0.30
    min_contact_s: float = 0.05
    min_gap_s: float = 0.04
    velocity_cutoff_hz: float = 10.0
    rest_percentile: float = 5.0
    max_fill_gap_s: float = 0.1

    def __post_init__(self) -> None:
        if not 0 < self.height_on_m <= self.height_off_m:
            raise ParameterError("height_on_m/height_off_m", (self.height_on_m,
                                 self.height_off_m), "0 < height_on_m <= height_off_m")
        if not 0 < self.speed_on_fraction <= self.speed_off_fraction:
            raise ParameterError("speed_on_fraction/speed_off_fraction",
                                 (self.speed_on_fraction, self.speed_off_fraction),
                                 "0 < speed_on_fraction <= speed_off_fraction")


@dataclass(frozen=True)
class ContactEvent:
    """A foot strike or foot off: ``time_s`` is the instant between the last frame before
    and the first frame after the change; ``frame`` the first frame of the new state.
    """

    side: str
    kind: str  # "strike" or "off"
    time_s: float
    frame: int


@dataclass(frozen=True, eq=False)
class SupportPhases:
    """Contact of each foot and support phase, per frame.

    contact: side -> ``(n,)`` bool.  landmark_contact: side -> landmark -> ``(n,)`` bool
    (the landmarks that touch the ground, for support points and polygons).
    phase: ``(n,)`` one of :data:`PHASES`.  floor_z: the floor height, m.
    ground_velocity: ``(3,)`` m/s, the velocity of the ground under the feet (the belt
    on a treadmill, ~0 over ground).  rest_height: side -> landmark -> resting height, m.
    onset_s / offset_s: side -> one time (s) per contact run (in the order of
    ``runs(contact[side])``), the instant the contact starts / ends between two frames,
    interpolated where the rule's thresholds are crossed (NaN for a run already under
    way at the first frame / still under way at the last; empty: not known).
    """

    time: np.ndarray
    rate_hz: float
    contact: dict[str, np.ndarray]
    landmark_contact: dict[str, dict[str, np.ndarray]]
    phase: np.ndarray
    floor_z: float
    ground_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rest_height: dict[str, dict[str, float]] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    onset_s: dict[str, np.ndarray] = field(default_factory=dict)
    offset_s: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return self.time.shape[0]

    @property
    def treadmill(self) -> bool:
        """True when the ground moves under the feet faster than 0.2 m/s."""
        return float(np.linalg.norm(self.ground_velocity[:2])) > 0.2

    def events(self) -> list[ContactEvent]:
        """Strikes and offs in time order; at the interpolated instants when known."""
        events = contact_events(self.contact, self.time, self.rate_hz)
        if not (self.onset_s and self.offset_s):
            return events
        refined = {}
        for side, mask in self.contact.items():
            starts, stops = runs(mask)
            on, off = self.onset_s.get(side, ()), self.offset_s.get(side, ())
            if len(on) == len(starts):
                refined.update({(side, "strike", int(f)): float(t)
                                for f, t in zip(starts, on, strict=True) if np.isfinite(t)})
            if len(off) == len(stops):
                refined.update({(side, "off", int(f)): float(t)
                                for f, t in zip(stops, off, strict=True) if np.isfinite(t)})
        out = [ContactEvent(e.side, e.kind, refined.get((e.side, e.kind, e.frame), e.time_s),
                            e.frame) for e in events]
        out.sort(key=lambda ev: ev.time_s)
        return out

    def phase_fractions(self) -> dict[str, float]:
        """Share of the frames spent in each phase."""
        n = max(self.n_frames, 1)
        return {p: float(np.count_nonzero(self.phase == p)) / n for p in PHASES}


@dataclass(frozen=True)
class TimingError:
    """Detected minus measured event times for one side and kind, ms.

    errors_ms: one value per matched measured event; missed: measured events with no
    detected event within the tolerance; unmatched: detected events with no measured one
    (e.g. a step that landed off the plates).
    """

    side: str
    kind: str
    errors_ms: np.ndarray
    missed: int
    unmatched: int

    @property
    def mean_ms(self) -> float:
        return float(np.mean(self.errors_ms)) if self.errors_ms.size else float("nan")

    @property
    def mean_abs_ms(self) -> float:
        return float(np.mean(np.abs(self.errors_ms))) if self.errors_ms.size else float("nan")

    @property
    def max_abs_ms(self) -> float:
        return float(np.max(np.abs(self.errors_ms))) if self.errors_ms.size else float("nan")


def _stacked_landmarks(feet: Mapping[str, FootContactPoints], n: int,
                       max_gap: int) -> tuple[list[tuple[str, str]], np.ndarray]:
    """The landmarks of both feet seen at least once, side by side ``(n, 3 L)`` m (NaN
    gaps of at most ``max_gap`` frames filled), and their ``(side, name)`` keys."""
    keys, cols = [], []
    for side in SIDES:
        foot = feet[side]
        for name, p in foot.points.items():
            p = np.asarray(p, dtype=float)
            if p.shape != (n, 3):
                raise ParameterError(f"feet[{foot.side}].points[{name}]", p.shape, f"({n}, 3)")
            keys.append((side, name))
            cols.append(p)
    if not cols:
        return [], np.zeros((n, 0))
    x = np.concatenate(cols, axis=1)  # a copy
    finite = np.isfinite(x)
    if n and finite.all():  # every landmark seen in every frame (the usual case)
        return keys, x
    seen = finite.reshape(n, -1, 3).all(axis=2).any(axis=0)
    keep = np.flatnonzero(seen)
    x = x.reshape(n, -1, 3)[:, keep].reshape(n, -1)
    return [keys[i] for i in keep], fill_nan(x, max_gap=max_gap)


@njit(cache=True, error_model="numpy")
def _rest_kernel(y, q):  # pragma: no cover - compiled
    """Per landmark of ``y`` ``(n, 3 L)`` (m), the ``q``-th percentile of its height
    (``np.nanpercentile``), ``(L,)`` m."""
    nl = y.shape[1] // 3
    out = np.empty(nl)
    for j in range(nl):
        out[j] = finite_percentile(y[:, 3 * j + 2].copy(), q)
    return out


@njit(cache=True, error_model="numpy")
def _ground_kernel(y, dy, cap, rest, h_on, measure, gv_in):  # pragma: no cover - compiled
    """Heights, ground-relative speeds and vertical speeds of the landmarks ``cap`` of
    ``y``/``dy`` ``(n, 3 L)`` (m, m/s), and the scales of the contact rule.

    height ``(k, n)`` m above each one's resting height ``rest``; the ground velocity
    ``(3,)`` m/s: with ``measure``, the median horizontal velocity over the samples that
    are low (below ``h_on``) and without vertical motion (< 0.3 m/s), every landmark
    together (zero without such a sample), else ``gv_in``; the horizontal speed relative
    to it ``(k, n)`` and the absolute vertical speed ``(k, n)`` m/s; the 95th
    percentiles of both over all the samples (NaN for none).  Medians and percentiles
    are numpy's (NaNs left out), the speed numpy's ``norm``.
    """
    k = cap.shape[0]
    n = y.shape[0]
    height = np.empty((k, n))
    vz = np.empty((k, n))
    rel = np.empty((k, n))
    for j in range(k):
        c = 3 * cap[j]
        for i in range(n):
            height[j, i] = y[i, c + 2] - rest[j]
            vz[j, i] = abs(dy[i, c + 2])
    gv = np.zeros(3)
    if measure:
        bx = np.empty(k * n)
        by = np.empty(k * n)
        m = 0
        for j in range(k):
            c = 3 * cap[j]
            for i in range(n):
                if height[j, i] < h_on and vz[j, i] < 0.3:
                    bx[m] = dy[i, c]
                    by[m] = dy[i, c + 1]
                    m += 1
        if m > 0:
            gv[0] = finite_median(bx[:m])
            gv[1] = finite_median(by[:m])
    else:
        gv[0] = gv_in[0]
        gv[1] = gv_in[1]
    for j in range(k):
        c = 3 * cap[j]
        for i in range(n):
            dx = dy[i, c] - gv[0]
            dyy = dy[i, c + 1] - gv[1]
            rel[j, i] = np.sqrt(dx * dx + dyy * dyy)
    swing = finite_percentile(rel.ravel(), 95.0)
    vz_scale = finite_percentile(vz.ravel(), 95.0)
    return height, rel, vz, gv, swing, vz_scale


def detect_support(
    body: BodyMotion,
    params: SupportParameters | None = None,
    ground_velocity: np.ndarray | None = None,
) -> SupportPhases:
    """Support phases of ``body`` from its feet's contact landmarks (``body.feet``)."""
    return detect_support_from_feet(body.feet, body.time, body.rate_hz, params, ground_velocity)


def detect_support_from_feet(
    feet: Mapping[str, FootContactPoints],
    time: np.ndarray,
    rate_hz: float,
    params: SupportParameters | None = None,
    ground_velocity: np.ndarray | None = None,
) -> SupportPhases:
    """Support phases from the contact landmarks of the right and left feet.

    ``ground_velocity`` (``(2,)`` or ``(3,)`` m/s) overrides the measured belt velocity.
    """
    p = params or SupportParameters()
    if rate_hz <= 0:
        raise ParameterError("rate_hz", rate_hz, "a positive frame rate")
    missing = [s for s in SIDES if s not in feet]
    if missing:
        raise ParameterError("feet", sorted(feet), "contact landmarks for both feet (right, left)")
    time = np.asarray(time, dtype=float)
    n = time.shape[0]
    max_gap = int(round(p.max_fill_gap_s * rate_hz))
    keys, stacked = _stacked_landmarks(feet, n, max_gap)
    if not all(any(k[0] == s for k in keys) for s in SIDES):
        raise ParameterError("feet", "no visible landmark", "at least one landmark per foot")
    cutoff = min(p.velocity_cutoff_hz, 0.4 * rate_hz)
    # Every landmark filtered and differentiated in one call (column by column, the same
    # values as one call per landmark).
    both, dboth = lowpass_and_derivative(stacked, rate_hz, cutoff)

    # Resting heights: a landmark's low percentile, capped by the same landmark of the
    # other foot (a foot lifted the whole trial must not call its lowest point "rest").
    own: dict[str, dict[str, float]] = {s: {} for s in SIDES}
    for (s, k), h in zip(keys, _rest_kernel(both, float(p.rest_percentile)).tolist(),
                         strict=True):
        own[s][k] = h
    rest: dict[str, dict[str, float]] = {s: {} for s in SIDES}
    for s in SIDES:
        other = SIDES[1 - SIDES.index(s)]
        for k, h in own[s].items():
            rest[s][k] = min(h, own[other].get(k, h) + 0.01)
    lowest = min(min(r.values()) for r in rest.values())
    capable = {s: [k for k, h in rest[s].items() if h - lowest < _NON_CONTACT_MARGIN_M]
               for s in SIDES}
    floor_z = min(rest[s][k] - feet[s].sole_offset_m for s in SIDES for k in capable[s])

    # Heights, speeds and the ground velocity of the capable landmarks, side by side.
    # Stance samples (low, without vertical motion) give the ground's (belt) velocity:
    # their median horizontal velocity; swing passes near the floor are few.
    index = {key: i for i, key in enumerate(keys)}
    cap = np.array([index[(s, k)] for s in SIDES for k in capable[s]], dtype=np.int64)
    cap_rest = np.array([rest[s][k] for s in SIDES for k in capable[s]], dtype=float)
    gv_in = np.zeros(3)
    if ground_velocity is not None:
        g = np.asarray(ground_velocity, dtype=float).ravel()
        gv_in[: min(3, g.size)] = g[:3]
    height, rel_speed, vz_abs, gv, swing, vz_scale = _ground_kernel(
        both, dboth, cap, cap_rest, float(p.height_on_m), ground_velocity is None, gv_in)
    samples = cap.shape[0] * n
    swing_speed = float(swing) if samples else 1.0
    swing_speed = max(swing_speed, 0.5)  # a near-static trial: keep thresholds meaningful
    v_on = p.speed_on_fraction * swing_speed
    v_off = p.speed_off_fraction * swing_speed
    # Vertical speeds are smaller than horizontal ones: their own scale, so that a foot
    # still descending onto the floor (running: ~1 m/s) does not start a contact.
    vz_scale = float(vz_scale) if samples else 1.0
    vz_on = p.vertical_speed_on_fraction * max(vz_scale, 0.5)
    notes: list[str] = []
    if float(np.linalg.norm(gv[:2])) > 0.2:
        notes.append(f"moving ground (treadmill belt) at {np.linalg.norm(gv[:2]):.2f} m/s")

    min_contact = max(1, int(round(p.min_contact_s * rate_hz)))
    min_gap = max(1, int(round(p.min_gap_s * rate_hz)))
    contact: dict[str, np.ndarray] = {}
    landmark_contact: dict[str, dict[str, np.ndarray]] = {}
    onset: dict[str, np.ndarray] = {}
    offset: dict[str, np.ndarray] = {}
    row = 0
    for s in SIDES:
        rows = slice(row, row + len(capable[s]))
        row += len(capable[s])
        contact[s], landmark_contact[s], m_on, m_off = _foot_contact(
            capable[s], height[rows], rel_speed[rows], vz_abs[rows], n, p,
            (v_on, v_off, vz_on), min_contact, min_gap)
        onset[s], offset[s] = _transition_times(contact[s], m_on, m_off, time)
    return SupportPhases(
        time=time,
        rate_hz=float(rate_hz),
        contact=contact,
        landmark_contact=landmark_contact,
        phase=phases_from_contacts(contact["right"], contact["left"]),
        floor_z=float(floor_z),
        ground_velocity=gv,
        rest_height=rest,
        notes=tuple(notes),
        onset_s=onset,
        offset_s=offset,
    )


def _transition_times(contact, m_on, m_off, time):
    """The instant each contact run starts and ends, between its two frames.

    A contact starts where a landmark meets all of the strict bounds: its margin
    ``max(h / h_on, v / v_on, vz / vz_on)`` (the lowest over the landmarks, ``m_on``)
    falls through 1; it ends where every landmark leaves the lenient bounds: ``max(h /
    h_off, v / v_off)`` (``m_off``) rises through 1.  The margin is interpolated linearly
    between the last frame before and the first frame after; where it does not cross 1
    there (a run made by filling a gap), the instant is the midpoint of the two frames.
    """
    starts, stops = runs(contact)
    n = len(contact)
    on = np.full(len(starts), np.nan)
    off = np.full(len(stops), np.nan)
    if m_on is None:
        return on, off

    def crossing(m: np.ndarray, i: int) -> float:
        """Where m crosses 1 between frames i - 1 and i (else their midpoint)."""
        a, b = m[i - 1], m[i]
        mid = 0.5 * (time[i - 1] + time[i])
        if not (np.isfinite(a) and np.isfinite(b)) or (a - 1.0) * (b - 1.0) > 0 or a == b:
            return float(mid)
        frac = (a - 1.0) / (a - b)
        return float(time[i - 1] + frac * (time[i] - time[i - 1]))

    for k, s in enumerate(starts):
        if s > 0:
            on[k] = crossing(m_on, int(s))
    for k, e in enumerate(stops):
        if e < n:
            off[k] = crossing(m_off, int(e))
    return on, off


def _foot_contact(names, height, speed, vertical_speed, n, p, thresholds, min_contact,
                  min_gap):
    """One foot's contact mask, its grounded landmarks (see the module docstring) and
    the margins of :func:`_transition_times` (``None`` without landmarks).

    names: the foot's contact landmarks; height, speed, vertical_speed: ``(k, n)`` m and
    m/s, one row each.
    """
    v_on, v_off, vz_on = thresholds
    if not names:
        return np.zeros(n, dtype=bool), {}, None, None
    c, lc, m_on, m_off = _contact_kernel(
        height, speed, vertical_speed,
        float(p.height_on_m), float(p.height_off_m), float(v_on), float(v_off),
        float(vz_on), int(min_contact), int(min_gap))
    return c, {k: lc[i] for i, k in enumerate(names)}, m_on, m_off


@njit(cache=True, error_model="numpy")
def _contact_kernel(h, v, vz, h_on, h_off, v_on, v_off, vz_on, min_contact,
                    min_gap):  # pragma: no cover - compiled
    """The contact rule on ``(k, n)`` landmark heights, speeds and vertical speeds.

    Per frame: strict (low, slow, no vertical motion) and lenient (low, slow) landmark
    tests; the foot's hysteresis (from a strict frame on while a lenient one holds),
    gaps of at most ``min_gap`` frames between contacts filled, contacts shorter than
    ``min_contact`` frames dropped; each landmark grounded where it is lenient during a
    contact (the lowest finite one where none is).  Also the strict and lenient margins
    (``max`` of the ratios to the bounds, NaN or infinite as +inf, lowest landmark).
    Comparisons with NaN are False, as in numpy, so the masks are the vectorised rule's.
    """
    k, n = h.shape
    strict = np.zeros(n, dtype=np.bool_)
    loose = np.zeros(n, dtype=np.bool_)
    lenient = np.zeros((k, n), dtype=np.bool_)
    m_on = np.full(n, np.inf)
    m_off = np.full(n, np.inf)
    for j in range(k):
        for i in range(n):
            hj, vj, zj = h[j, i], v[j, i], vz[j, i]
            if hj < h_on and vj < v_on and zj < vz_on:
                strict[i] = True
            if hj < h_off and vj < v_off:
                lenient[j, i] = True
                loose[i] = True
            a, b, c = hj / h_on, vj / v_on, zj / vz_on
            if np.isnan(a) or np.isnan(b) or np.isnan(c):
                r = np.nan
            else:
                r = max(a, b, c)
            if np.isfinite(r) and r < m_on[i]:
                m_on[i] = r
            a, b = hj / h_off, vj / v_off
            r = np.nan if (np.isnan(a) or np.isnan(b)) else max(a, b)
            if np.isfinite(r) and r < m_off[i]:
                m_off[i] = r
    # hysteresis: True from a strict frame on, for as long as (lenient or strict) holds
    c = np.zeros(n, dtype=np.bool_)
    state = False
    for i in range(n):
        if not (loose[i] or strict[i]):
            state = False
        elif strict[i]:
            state = True
        c[i] = state
    # gaps of at most min_gap frames between two contacts are filled
    i = 0
    while i < n:
        if c[i]:
            i += 1
            continue
        e = i
        while e < n and not c[e]:
            e += 1
        if i > 0 and e < n and e - i <= min_gap:
            for t in range(i, e):
                c[t] = True
        i = e
    # contacts shorter than min_contact frames are dropped
    i = 0
    while i < n:
        if not c[i]:
            i += 1
            continue
        e = i
        while e < n and c[e]:
            e += 1
        if e - i < min_contact:
            for t in range(i, e):
                c[t] = False
        i = e
    lc = np.zeros((k, n), dtype=np.bool_)
    for i in range(n):
        if not c[i]:
            continue
        grounded = False
        for j in range(k):
            if lenient[j, i]:
                lc[j, i] = True
                grounded = True
        if not grounded:
            # a filled gap: the lowest landmark (the first of equal ones) stands for it
            low = 0
            best = np.inf
            for j in range(k):
                hj = h[j, i]
                if np.isfinite(hj) and hj < best:
                    best = hj
                    low = j
            lc[low, i] = True
    return c, lc, m_on, m_off


def phases_from_contacts(right: np.ndarray, left: np.ndarray) -> np.ndarray:
    """Phase name per frame from the two contact masks."""
    right = np.asarray(right, dtype=bool)
    left = np.asarray(left, dtype=bool)
    names = np.array(["none", "single_left", "single_right", "double"])
    return names[right.astype(int) * 2 + left.astype(int)]


def contact_events(
    contact: Mapping[str, np.ndarray], time: np.ndarray, rate_hz: float
) -> list[ContactEvent]:
    """Strikes and offs of each foot, in time order.

    A contact already under way at the first frame or still under way at the last has
    no event there (the instant is not in the trial).
    """
    time = np.asarray(time, dtype=float)
    half = 0.5 / rate_hz
    events = []
    for side, mask in contact.items():
        s, e = runs(mask)
        n = len(mask)
        for i in s[s > 0]:
            events.append(ContactEvent(side, "strike", float(time[i] - half), int(i)))
        for i in e[e < n]:
            events.append(ContactEvent(side, "off", float(time[i] - half), int(i)))
    events.sort(key=lambda ev: ev.time_s)
    return events


def contact_timing_error(
    detected: SupportPhases | Mapping[str, np.ndarray],
    measured_contacts: Mapping[str, np.ndarray],
    rate: float,
    *,
    start_time_s: float | None = None,
    tolerance_s: float = 0.15,
) -> dict[tuple[str, str], TimingError]:
    """Timing errors of detected strikes and offs against measured contacts (plates).

    detected: the kinematic support phases (or side -> bool at the same frames, then
        ``rate`` and ``start_time_s`` describe them too).
    measured_contacts: side -> ``(m,)`` bool, loaded samples of the plates under that
        foot, sampled at ``rate`` Hz from ``start_time_s`` (default: the detected
        motion's first frame time, or 0).
    Each measured event is matched to the nearest detected event of the same side and
    kind within ``tolerance_s``.  Returns ``(side, kind) -> TimingError`` (ms).
    """
    if isinstance(detected, SupportPhases):
        det_events = detected.events()
        t0 = float(detected.time[0]) if detected.n_frames else 0.0
    else:
        t0 = 0.0 if start_time_s is None else float(start_time_s)
        n = len(next(iter(detected.values())))
        det_events = contact_events(detected, t0 + np.arange(n) / rate, rate)
    if start_time_s is not None:
        t0 = float(start_time_s)
    out: dict[tuple[str, str], TimingError] = {}
    for side, mask in measured_contacts.items():
        mask = np.asarray(mask, dtype=bool)
        meas = contact_events({side: mask}, t0 + np.arange(len(mask)) / rate, rate)
        for kind in ("strike", "off"):
            m_t = np.array([e.time_s for e in meas if e.kind == kind])
            d_t = np.array([e.time_s for e in det_events if e.side == side and e.kind == kind])
            errors, used = [], set()
            missed = 0
            for t in m_t:
                if d_t.size == 0:
                    missed += 1
                    continue
                j = int(np.argmin(np.abs(d_t - t)))
                if abs(d_t[j] - t) <= tolerance_s:
                    errors.append((d_t[j] - t) * 1000.0)
                    used.add(j)
                else:
                    missed += 1
            out[(side, kind)] = TimingError(side, kind, np.array(errors), missed,
                                            int(d_t.size - len(used)))
    return out
