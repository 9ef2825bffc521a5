"""Finding a capture's lab axes: which original axis is up, which is forward.

Labs disagree (OpenSim: Y up; most C3D labs: Z up, walking along X or Y, either sign),
and files rarely say, so the axes are detected from the data itself.  Cues, strongest
first, each recorded in :attr:`LabFrame.method`:

vertical axis
    1. marker labels: foot markers (TOE, HEE, ANK, MT...) lie below pelvis and trunk
       markers (ASI, PSI, SACR, C7, SHO, HEAD...), which gives axis *and* sign;
    2. force plates: the summed ground reaction (on the body) points up;
    3. geometry: the body's extent across markers is large and steady along the vertical
       while the body hardly travels along it; the sign from which end the swinging
       markers (the feet) are at, else from the floor-level origin (markers above 0).

direction of progression (a horizontal axis)
    * overground: the body's net displacement (median marker velocity, integrated);
    * treadmill (the body stays put while the feet step): the axis along which the feet
      swing relative to the body; its sign from the facing of the body (ASIS ahead of
      PSIS, toe ahead of heel...) or from the asymmetry of foot velocity relative to the
      body (a stance foot moves slowly backwards for most of the cycle, a swing foot fast
      forwards, so the median relative foot velocity points backwards); the belt speed
      from the stance foot's backward speed;
    * static trial: the facing of the body.

Everything is vectorised over frames and tolerant of NaN gaps.  What a file itself says
of its axes (:func:`stated_axes`: ``vertical_axis``/``progression_axis`` or C3D's
POINT:Y_SCREEN in ``metadata.extra``) is checked against the detection, not trusted
blindly (:func:`resolve_lab_frame`, :func:`with_lab_frame`).
"""

from __future__ import annotations

import functools
import math
import re
import warnings
from dataclasses import replace

import numpy as np

from gaitlab.capture import _lab_kernels as K
from gaitlab.capture.model import AXIS_NAMES, Capture, ForcePlate, LabFrame
from gaitlab.errors import ParameterError

__all__ = [
    "detect_lab_frame",
    "stated_axes",
    "resolve_lab_frame",
    "with_lab_frame",
    "label_groups",
]

#: Label stems (after a R/L/RIGHT/LEFT side prefix) of markers on the feet, on the
#: pelvis/trunk/head, and of pairs that show which way the body faces.
_KEYS = {
    "foot": ("TOE", "HEE", "HEL", "ANK", "MT", "CAL", "MAL", "LMA", "MMA", "FOOT", "MIDFOOT",
             "FT"),
    "upper": ("ASI", "PSI", "SAC", "VSAC", "PELV", "PV", "HEAD", "HED", "FHD", "BHD", "C7",
              "T10", "T8", "CLAV", "STRN", "STERN", "SHO", "ACRO", "TEMPLE", "TOP", "NECK",
              "TR"),
    "pelvis_front": ("ASI",),
    "pelvis_back": ("PSI", "SAC", "VSAC"),
    "foot_front": ("TOE", "MT"),
    "foot_back": ("HEE", "HEL", "CAL"),
    "trunk_front": ("STRN", "STERN", "CLAV"),
    "trunk_back": ("C7", "T10", "T8"),
    "head_front": ("FHD",),
    "head_back": ("BHD",),
}
_FACING_PAIRS = ("pelvis", "foot", "trunk", "head")

# Decision thresholds (SI units).
_MIN_VALID = 0.2            # markers seen in fewer frames are ignored
_STATIC_STD_M = 0.005       # a marker moving less than this is a fixed (lab) marker
_OVERGROUND_SPEED = 0.15    # net body speed, m/s, above which the body progresses
_OVERGROUND_DIST = 0.30     # ... and net travel, m
_STEPPING_STD_M = 0.04      # foot excursion relative to the body, m, above which feet step
_TRAVEL_RATIO = 0.4         # body travel / feet swing path above which it is overground
_ASYM_SPEED = 0.05          # |median relative foot velocity|, m/s, trusted for the sign
_DOMINANCE = 0.75           # share of a cue vector on its largest axis to trust it
_MAX_FRAMES = 20000         # longer captures are strided (detection needs no more)


def _quiet(fn, *args, **kwargs):
    """Run a nan-reduction without the all-NaN-slice warnings (NaN result is expected)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return fn(*args, **kwargs)


def _nanmedian(a: np.ndarray, axis: int) -> np.ndarray:
    """``np.nanmedian(a, axis=axis)``, the same values (NaN where nothing is finite).

    Along an axis shorter than 600 numpy goes through masked arrays (~1 ms a call);
    this sorts once (NaN last) and takes the middle of the finite values as numpy
    does: the middle one, or the mean of the middle two.
    """
    a = np.asarray(a, dtype=float)
    if a.ndim < 2 or a.shape[axis] >= 600:
        return _quiet(np.nanmedian, a, axis=axis)
    axis = axis % a.ndim
    # sorted along ``axis`` where it is (a C-ordered copy: no moved axis to copy back),
    # its lanes seen as (before, n, after)
    s = np.sort(a, axis=axis)
    lanes = s.reshape(_prod(a.shape[:axis]), a.shape[axis], _prod(a.shape[axis + 1:]))
    out = K.median_middle(lanes).reshape(a.shape[:axis] + a.shape[axis + 1:])
    return out[()] if out.ndim == 0 else out


def _prod(shape: tuple[int, ...]) -> int:
    out = 1
    for d in shape:
        out *= d
    return out


def _median_of(a: np.ndarray) -> float:
    """``np.nanmedian(a)`` of a non-empty array, the same value (of an array without NaN,
    ``np.median(a)``): the middle of its sorted finite values, as :func:`_nanmedian`."""
    return float(K.median_lanes(np.sort(a, axis=None)[None])[0])


def _nanmedian_numpy(a: np.ndarray, axis: int) -> np.ndarray:
    """What :func:`_nanmedian` computes, in numpy (the compiled kernel's reference)."""
    a = np.asarray(a, dtype=float)
    s = np.sort(np.moveaxis(a, axis, -1), axis=-1)
    count = s.shape[-1] - np.count_nonzero(np.isnan(s), axis=-1)
    lo = np.take_along_axis(s, np.maximum((count - 1) // 2, 0)[..., None], axis=-1)[..., 0]
    hi = np.take_along_axis(s, (count // 2).clip(max=s.shape[-1] - 1)[..., None],
                            axis=-1)[..., 0]
    with np.errstate(invalid="ignore"):
        # + 0.0: numpy's median is a mean (a sum from 0.0), which turns -0.0 into 0.0
        out = np.where(count % 2 == 1, lo, (lo + hi) / 2) + 0.0
    out = np.where(count == 0, np.nan, out)
    return out[()] if out.ndim == 0 else out


def _nanpercentile(a: np.ndarray, q: float) -> np.ndarray:
    """``np.nanpercentile(a, q, axis=0)`` of an ``(n, k)`` array, the same values.

    numpy takes each column's percentile of its finite values one column at a time
    (``apply_along_axis``, ~0.1 ms a column); this sorts the columns together (NaN
    last) and applies numpy's own "linear" rule to each: the virtual index
    ``(count - 1) q / 100``, the two order statistics around it and numpy's
    interpolation (``_lerp``: ``a + (b - a) t``, or ``b - (b - a)(1 - t)`` for
    ``t >= 0.5``).  Columns with fewer than two finite values take numpy's path.
    """
    return _nanpercentiles(a, (q,))[0]


def _nanpercentiles(a: np.ndarray, qs: tuple[float, ...]) -> list[np.ndarray]:
    """:func:`_nanpercentile` of ``a`` at each of ``qs``, from one sort."""
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[0] < 2 or a.shape[1] == 0:
        return [_quiet(np.nanpercentile, a, q, axis=0) for q in qs]
    srt = np.sort(a, axis=0)
    outs = []
    for q in qs:
        out, count = K.percentile_columns(srt, float(q))
        for j in np.flatnonzero(count < 2):
            out[j] = _quiet(np.nanpercentile, a[:, j], q)
        outs.append(out)
    return outs


def _signed(axis: int, sign: float) -> str:
    return ("+" if sign >= 0 else "-") + AXIS_NAMES[axis]


def _dominant(vec: np.ndarray) -> tuple[int, float, float]:
    """(axis, sign, share) of a vector's largest component; share = |v_axis| / |v|."""
    norm = float(np.linalg.norm(vec))
    if not np.isfinite(norm) or norm == 0.0:
        return 0, 1.0, 0.0
    axis = int(np.argmax(np.abs(vec)))
    return axis, float(np.sign(vec[axis])), abs(float(vec[axis])) / norm


# --------------------------------------------------------------------------- labels
def _tokens(label: str) -> list[str]:
    out = []
    for tok in re.split(r"[^A-Z0-9]+", label.upper()):
        if not tok:
            continue
        out.append(tok)
        for side in ("RIGHT", "LEFT", "R", "L"):
            if tok.startswith(side) and len(tok) > len(side):
                out.append(tok[len(side):])
    return out


def label_groups(labels: tuple[str, ...] | list[str]) -> dict[str, list[int]]:
    """Indices of the markers in each anatomical group (``foot``, ``upper``,
    ``pelvis_front``...), recognised from label stems such as ``RTOE``, ``R.Heel``,
    ``LASI``, ``V.Sacral``; a label matching both ``foot`` and ``upper`` is in neither."""
    # Every trial of a session has the same labels: their tokenising (~1 ms for 40
    # labels) is done once per label list.
    return {g: list(idx) for g, idx in _label_groups(tuple(labels)).items()}


@functools.lru_cache(maxsize=64)
def _label_groups(labels: tuple[str, ...]) -> dict[str, tuple[int, ...]]:
    groups: dict[str, list[int]] = {g: [] for g in _KEYS}
    for i, label in enumerate(labels):
        toks = _tokens(label)
        hits = {g for g, keys in _KEYS.items() if any(t.startswith(keys) for t in toks)}
        if "foot" in hits and "upper" in hits:
            continue
        for g in hits:
            groups[g].append(i)
    return {g: tuple(idx) for g, idx in groups.items()}


def _group_mean(pos: np.ndarray, idx: list[int]) -> np.ndarray:
    """Per-frame mean of a marker group, ``(n_frames, 3)``, NaN where none is seen."""
    if not idx:
        return np.full((pos.shape[0], 3), np.nan)
    # np.nanmean(pos[:, idx, :], axis=1), compiled (the same sums)
    return K.group_mean(pos, np.asarray(idx, dtype=np.int64))


def _median_offset(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Median over frames of ``a - b`` (frames where both are seen)."""
    return _nanmedian(a - b, axis=0)


def _median_group_offset(pos: np.ndarray, front: list[int], back: list[int]) -> np.ndarray:
    """``_median_offset(_group_mean(pos, front), _group_mean(pos, back))``: the median
    over frames of the offset between two marker groups' means, in one compiled pass."""
    if not front or not back or pos.shape[0] == 0:
        return _median_offset(_group_mean(pos, front), _group_mean(pos, back))
    return K.median_group_offset(pos, np.asarray(front, dtype=np.int64),
                                 np.asarray(back, dtype=np.int64))


# --------------------------------------------------------------------------- plates
def _plate_up_vector(plates: tuple[ForcePlate, ...]) -> np.ndarray | None:
    """Summed impulse of the loaded samples of all plates, N·s (reaction on the body)."""
    total = np.zeros(3)
    for p in plates:
        f = np.asarray(p.force, dtype=float)
        if f.ndim == 2 and f.shape[1] == 3:
            # f[loaded].sum(axis=0), compiled (the same sum)
            s, any_loaded = K.loaded_sum(f, float(p.threshold_n))
            if any_loaded:
                total += s / p.rate_hz
            continue
        loaded = np.linalg.norm(f, axis=1) > p.threshold_n
        loaded &= np.all(np.isfinite(f), axis=1)
        if loaded.any():
            total += f[loaded].sum(axis=0) / p.rate_hz
    return total if np.linalg.norm(total) > 0 else None


def _cop_travel(plates: tuple[ForcePlate, ...], up_axis: int) -> tuple[np.ndarray, float, int]:
    """Summed COP travel (first to last fifth of each contact), m, the mean |travel| per
    contact and the number of contacts of at least 0.2 s."""
    total = np.zeros(3)
    lengths = []
    for p in plates:
        loaded = (p.force[:, up_axis] * np.sign(np.nanmedian(p.force[:, up_axis]) or 1.0)
                  > p.threshold_n) & np.all(np.isfinite(p.cop), axis=1)
        edges = np.flatnonzero(np.diff(np.concatenate([[0], loaded.astype(np.int8), [0]])))
        for start, stop in zip(edges[::2], edges[1::2], strict=True):
            n = stop - start
            if n < 0.2 * p.rate_hz:
                continue
            k = max(1, n // 5)
            d = (np.nanmean(p.cop[stop - k:stop], axis=0)
                 - np.nanmean(p.cop[start:start + k], axis=0))
            d[up_axis] = 0.0
            total += d
            lengths.append(float(np.linalg.norm(d)))
    return total, (float(np.mean(lengths)) if lengths else 0.0), len(lengths)


# --------------------------------------------------------------------------- markers
def _moving_mean(a: np.ndarray, window: int) -> np.ndarray:
    """Centred moving mean along axis 0 over ``window`` samples, ignoring NaN (NaN where
    the sample itself is missing)."""
    n = a.shape[0]
    finite = np.isfinite(a)
    zero = np.zeros((1,) + a.shape[1:])
    cs = np.concatenate([zero, np.cumsum(np.where(finite, a, 0.0), axis=0)])
    cn = np.concatenate([zero, np.cumsum(finite, axis=0)])
    lo = np.clip(np.arange(n) - window // 2, 0, n)
    hi = np.clip(np.arange(n) + window // 2 + 1, 0, n)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = (cs[hi] - cs[lo]) / (cn[hi] - cn[lo])
    mean[~finite] = np.nan
    return mean


class _Motion:
    """Marker-derived quantities shared by the cues (computed once)."""

    def __init__(self, positions: np.ndarray, rate_hz: float):
        positions = np.asarray(positions)
        stride = max(1, int(np.ceil(positions.shape[0] / _MAX_FRAMES)))
        # Strided first: the gap marking below is per sample, so it need not see the rest.
        pos = np.array(positions[::stride], dtype=float)
        # An exact (0, 0, 0) sample is a gap some writers use instead of NaN.
        # (and so is any non-finite one): compiled, in place
        K.mark_gaps(pos)
        self.dt = stride / rate_hz
        # np.mean(np.isfinite(pos[..., 0]), axis=0), compiled
        valid = K.finite_fraction(pos[..., 0]) if pos.shape[0] else np.zeros(0)
        keep = valid >= _MIN_VALID
        if not keep.any():
            keep = valid > 0
        self.use = keep
        if not keep.any():
            return  # nothing seen: the caller falls back on the plates
        # np.nanmax(np.nan_to_num(np.nanstd(pos, axis=0), nan=0.0), axis=1), compiled
        std = K.marker_std_max(pos)
        moving = keep & (std > _STATIC_STD_M)
        # Fixed lab markers would pull the body velocity to zero: drop them when the body
        # moves (in a static trial every marker sways by millimetres: keep them all).
        # (np.median of finite values: _median_of)
        body_moves = keep.any() and _median_of(std[keep]) > 4 * _STATIC_STD_M
        self.use = moving if body_moves and moving.sum() >= 3 else keep
        self.pos = pos
        self.n_frames = pos.shape[0]
        self.duration = max(self.n_frames - 1, 0) * self.dt
        # Swing: each marker's sd about its own ~2 s moving mean, (m, 3).  Feet and hands
        # swing by decimetres, the trunk and pelvis by centimetres, whatever the travel.
        window = max(3, min(self.n_frames, int(round(2.0 / self.dt))))
        # np.nan_to_num(np.sqrt(np.nanmean((pos - _moving_mean(pos, window))**2, axis=0))),
        # compiled
        self.swing = K.swing(pos, window)
        if self.n_frames >= 2:
            # The body's velocity: median over its calmer half (the trunk and pelvis, not
            # the stepping legs, whose median would bias it), integrated to a displacement.
            amp = np.linalg.norm(self.swing, axis=1)
            idx = np.flatnonzero(self.use)
            calm = idx[amp[idx] <= _median_of(amp[idx])] if idx.size >= 6 else idx
            self.calm = calm
            # np.diff(pos[:, calm, :], axis=0) / dt, its median over the markers (sorted
            # by numpy, the middle picked), np.nan_to_num, and the displacement
            # np.vstack([zeros, np.cumsum(body_vel * dt, axis=0)]): compiled
            vel = K.marker_velocity(pos, np.asarray(calm, dtype=np.int64), self.dt)
            self.body_vel, self.body = K.body_path(np.sort(vel, axis=1), self.dt)
        else:
            self.body_vel = np.zeros((0, 3))
            self.body = np.zeros((self.n_frames, 3))
        self.net = self.body[-1] - self.body[0] if self.n_frames else np.zeros(3)
        spread = K.spread(pos, self.use)  # nanmax - nanmin of ``used`` over its markers
        self.spread_p10 = K.nan_to_num(_nanpercentile(spread, 10))  # np.nan_to_num
        # (the body's path is finite: numpy's percentile, without its ~0.1 ms a call)
        hi, lo = _nanpercentiles(self.body, (98, 2))
        self.travel = hi - lo
        self._heights: dict[int, np.ndarray] = {}

    def heights(self, axis: int) -> np.ndarray:
        """Per-marker median coordinate along one original axis, ``(m,)``, m: the
        column ``axis`` of ``np.nanmedian(pos, axis=0)``.  Made when first asked for:
        the cues read one axis (the vertical candidate), not three."""
        h = self._heights.get(axis)
        if h is None:
            h = self._heights[axis] = _nanmedian(self.pos[:, :, axis], axis=0)
        return h

    def relative(self, idx: np.ndarray) -> np.ndarray:
        """Positions of markers ``idx`` relative to the body's displacement."""
        return self.pos[:, idx, :] - self.body[:, None, :]

    def relative_path(self, idx: np.ndarray, horiz: list[int]) -> float:
        """Median over markers ``idx`` of their horizontal path relative to the body, m,
        sampled at ~10 Hz (so that marker jitter adds nothing) and scaled up for gaps."""
        k = max(1, int(round(0.1 / self.dt)))
        if len(horiz) == 2 and self.pos.dtype == np.float64:
            # compiled: the steps below and their median in one pass (the same values)
            path = K.relative_path(self.pos, np.asarray(idx, dtype=np.int64), self.body, k,
                                   int(horiz[0]), int(horiz[1]))
            return 0.0 if path == -1.0 else float(path)
        rel = self.relative(idx)[::k][..., horiz]
        if rel.shape[0] < 2:
            return 0.0
        step = np.linalg.norm(np.diff(rel, axis=0), axis=2)  # (n-1, markers)
        seen = np.isfinite(step)
        # np.nanmean(step, axis=0), compiled
        per_marker = np.where(seen.any(axis=0), K.column_nanmean(step), np.nan)
        path = per_marker * step.shape[0]
        return _median_of(path) if np.isfinite(path).any() else 0.0

    def relative_velocity(self, idx: np.ndarray) -> np.ndarray:
        if self.n_frames < 2:
            return np.zeros((0, len(idx), 3))
        return np.diff(self.pos[:, idx, :], axis=0) / self.dt - self.body_vel[:, None, :]

    def lab_velocity(self, idx: np.ndarray) -> np.ndarray:
        if self.n_frames < 2:
            return np.zeros((0, len(idx), 3))
        return np.diff(self.pos[:, idx, :], axis=0) / self.dt


def _correlation(x: np.ndarray, y: np.ndarray) -> float:
    """``np.corrcoef(x, y)[0, 1]`` of two 1-D float arrays of the same length (n >= 2),
    the same value: numpy's own steps (``np.cov``: the rows centred on their means, their
    products by ``np.dot``, divided by n - 1; then each divided by the two standard
    deviations and clipped to [-1, 1]) without ``cov``'s and ``average``'s argument
    handling (~70 us of the ~90 us a call took)."""
    rows = np.empty((2, x.shape[0]))
    rows[0] = x
    rows[1] = y
    rows -= rows.mean(axis=1)[:, None]
    c = np.dot(rows, rows.T.conj())
    inv = float(np.true_divide(1, x.shape[0] - 1))
    # the three entries the result takes, scaled, divided and clipped as floats (the
    # same IEEE operations); a zero deviation takes numpy's path (its inf and NaN)
    c00, c01, c11 = float(c[0, 0]) * inv, float(c[0, 1]) * inv, float(c[1, 1]) * inv
    sd0, sd1 = math.sqrt(c00), math.sqrt(c11)
    if sd0 == 0.0 or sd1 == 0.0:
        c *= inv
        sd = np.sqrt(np.diag(c))
        c /= sd[:, None]
        c /= sd[None, :]
        np.clip(c, -1, 1, out=c)
        return float(c[0, 1])
    r = c01 / sd0 / sd1
    return min(max(r, -1.0), 1.0)  # np.clip: NaN stays NaN, -0.0 stays -0.0


def _geometric_vertical(motion: _Motion) -> tuple[int, float, str]:
    """Vertical axis from geometry: large steady extent, little travel; and its sign."""
    score = motion.spread_p10 - motion.travel
    axis = int(np.argmax(score))
    idx = np.flatnonzero(motion.use)
    horiz = [a for a in range(3) if a != axis]
    h = motion.heights(axis)[idx]
    amp = np.linalg.norm(motion.swing[idx][:, horiz], axis=1)
    ok = np.isfinite(h) & np.isfinite(amp)
    # Only stepping feet swing by decimetres (a standing body sways most at the top).
    if ok.sum() >= 4 and amp[ok].max() > 0.08 and np.ptp(h[ok]) > 0:
        corr = _correlation(amp[ok], h[ok])
        if abs(corr) >= 0.3:
            # The markers that swing most relative to the body are the feet: at the bottom.
            return axis, -np.sign(corr), (
                f"geometry (largest steady marker extent {motion.spread_p10[axis]:.2f} m; "
                f"swinging markers at the {'low' if corr < 0 else 'high'} end, r={corr:+.2f})"
            )
    median_h = _median_of(h) if np.isfinite(h).any() else 0.0  # np.nanmedian(h)
    if abs(median_h) > 0.2 * max(motion.spread_p10[axis], 1e-6):
        return axis, np.sign(median_h), (
            f"geometry (largest steady marker extent {motion.spread_p10[axis]:.2f} m; "
            "markers on the positive side of a floor-level origin)"
        )
    return axis, 1.0, "geometry (sign guessed: no cue)"


def _feet(motion: _Motion, groups: dict[str, list[int]], up: np.ndarray) -> np.ndarray:
    """Indices of foot markers: by label, else the lowest fifth of the body's height."""
    foot = [i for i in groups["foot"] if motion.use[i]]
    if foot:
        return np.array(foot)
    idx = np.flatnonzero(motion.use)
    # (motion.heights along every axis) @ up: the one axis up is along, signed (the
    # same values; a zero's sign aside, which neither the extremes nor the order see)
    up_axis = int(np.argmax(np.abs(up)))
    h = motion.heights(up_axis)[idx] * up[up_axis]
    ok = np.isfinite(h)
    if not ok.any():
        return idx
    idx, h = idx[ok], h[ok]
    low = idx[h <= h.min() + 0.15 * (h.max() - h.min())]
    return low if low.size >= 2 else idx[np.argsort(h)[:2]]


def _facing(motion: _Motion, groups: dict[str, list[int]], horiz: list[int]) -> tuple[
        np.ndarray | None, str]:
    """Sum of unit front-minus-back vectors (ASIS-PSIS, toe-heel...) in the horizontal
    plane, or None when no pair is labelled."""
    total = np.zeros(3)
    used = []
    for name in _FACING_PAIRS:
        front, back = groups[f"{name}_front"], groups[f"{name}_back"]
        if not front or not back:
            continue
        d = _median_group_offset(motion.pos, front, back)
        if not np.all(np.isfinite(d)):
            continue
        h = np.zeros(3)
        h[horiz] = d[horiz]
        n = np.linalg.norm(h)
        if n > 0.02:
            total += h / n
            used.append(name)
    if not used:
        return None, ""
    return total, "+".join(used)


# --------------------------------------------------------------------------- detection
def _vertical(capture: Capture, motion: _Motion | None,
              groups: dict[str, list[int]]) -> tuple[int, float, list[str]]:
    notes: list[str] = []
    cues: list[tuple[str, int, float, str]] = []
    if motion is not None and groups["foot"] and groups["upper"]:
        up_vec = _median_group_offset(motion.pos, groups["upper"], groups["foot"])
        if np.all(np.isfinite(up_vec)) and np.linalg.norm(up_vec) > 0.2:
            axis, sign, share = _dominant(up_vec)
            if share >= _DOMINANCE:
                cues.append(("labels", axis, sign,
                             f"labels ({len(groups['upper'])} pelvis/trunk markers "
                             f"{np.linalg.norm(up_vec):.2f} m above {len(groups['foot'])} foot "
                             "markers)"))
    plate_vec = _plate_up_vector(capture.force_plates) if capture.force_plates else None
    if plate_vec is not None:
        axis, sign, share = _dominant(plate_vec)
        if share >= _DOMINANCE:
            cues.append(("plates", axis, sign,
                         f"force plates (summed reaction {share:.0%} along one axis)"))
    if motion is not None and motion.n_frames and motion.use.any():
        axis, sign, text = _geometric_vertical(motion)
        cues.append(("geometry", axis, sign, text))
    if not cues:
        raise ParameterError("capture", capture.metadata.source_path,
                             "markers or loaded force plates to find the lab axes from")
    name, axis, sign, text = cues[0]
    notes.append(f"up {_signed(axis, sign)} from {text}")
    for other, a, s, _ in cues[1:]:
        agree = a == axis and s == sign
        if other == "geometry" and name != "geometry" and not agree:
            continue  # the weakest cue is only worth reporting when it agrees
        notes.append(f"{other} {'agree' if agree else 'DISAGREE: ' + _signed(a, s)}")
    return axis, sign, notes


def _progression_from_plates(capture: Capture, up_axis: int) -> tuple[
        int, float, bool, list[str]] | None:
    travel, per_contact, n = _cop_travel(capture.force_plates, up_axis)
    if n == 0:
        return None
    axis, sign, _ = _dominant(travel)
    # Heel-to-toe roll moves the COP ~0.2 m forward per step; on a treadmill the belt
    # carries it much further backwards.
    treadmill = per_contact > 0.4
    if treadmill:
        sign = -sign
    return axis, sign, treadmill, [
        f"forward {_signed(axis, sign)} from COP travel over {n} contacts "
        f"({per_contact:.2f} m each: "
        + ("treadmill, the belt carries it back)" if treadmill else "heel to toe)")
    ]


def _belt_speed(motion: _Motion, feet: np.ndarray, up: np.ndarray,
                forward: np.ndarray) -> float | None:
    """Backward speed of the feet while in stance (low and not rising), m/s."""
    if motion.pos.dtype == np.float64 and motion.n_frames >= 3 and feet.size:
        # compiled: the steps below (the same values) but the percentiles
        f = np.asarray(feet, dtype=np.int64)
        up_c, fwd_c = np.ascontiguousarray(up, dtype=float), np.ascontiguousarray(
            forward, dtype=float)
        h = K.feet_heights(motion.pos, f, up_c)
        lo, hi = _nanpercentiles(h, (5, 95))
        med, count = K.stance_speed(motion.pos, f, float(motion.dt), up_c, fwd_c, h,
                                    np.ascontiguousarray(lo, dtype=float),
                                    np.ascontiguousarray(hi, dtype=float))
        return -float(med) if count >= 5 else None
    vel = motion.lab_velocity(feet)
    if vel.shape[0] == 0:
        return None
    h = motion.pos[:-1, feet, :] @ up
    lo, hi = _nanpercentiles(h, (5, 95))
    stance = (h <= lo + 0.25 * (hi - lo)) & (np.abs(vel @ up) < 0.25)
    v = (vel @ forward)[stance]
    v = v[np.isfinite(v)]
    return -_median_of(v) if v.size >= 5 else None  # -np.median(v)


def _treadmill_direction(motion: _Motion, feet: np.ndarray, axis: int,
                         facing: np.ndarray | None, facing_text: str,
                         notes: list[str]) -> float:
    """Sign of the walking direction along ``axis`` for a body that stays put."""
    if motion.n_frames >= 2:
        # compiled: motion.relative_velocity(feet)[..., axis], that axis alone
        rel_v = K.relative_velocity_along(motion.pos, np.asarray(feet, dtype=np.int64),
                                          float(motion.dt), motion.body_vel, int(axis))
    else:
        rel_v = motion.relative_velocity(feet)[..., axis]
    med_v = _median_of(rel_v) if rel_v.size else np.nan  # np.nanmedian(rel_v)
    # A stance foot drifts back slowly for ~60 % of the cycle, a swing foot flies forward:
    # the median foot velocity relative to the body points backwards.
    asym = -np.sign(med_v) if np.isfinite(med_v) and abs(med_v) >= _ASYM_SPEED else 0.0
    face = 0.0
    if facing is not None and abs(facing[axis]) >= 0.5 * np.linalg.norm(facing):
        face = float(np.sign(facing[axis]))
    if face:
        notes.append(f"forward {_signed(axis, face)} from the facing ({facing_text})")
        if asym:
            notes.append("foot-velocity asymmetry " + ("agrees" if asym == face else "DISAGREES"))
        return face
    if asym:
        notes.append(f"forward {_signed(axis, asym)} from the foot-velocity asymmetry (stance "
                     f"foot {med_v:+.2f} m/s relative to the body)")
        return float(asym)
    notes.append(f"forward {_signed(axis, 1.0)} guessed (no facing or asymmetry cue)")
    return 1.0


def _progression_from_markers(
    capture: Capture, motion: _Motion, groups: dict[str, list[int]], up_axis: int,
    up: np.ndarray, notes: list[str],
) -> tuple[int, float, bool, float | None]:
    """(axis, sign, treadmill, belt speed) of the direction of progression."""
    horiz = [a for a in range(3) if a != up_axis]
    net_h = motion.net.copy()
    net_h[up_axis] = 0.0
    travel = float(np.linalg.norm(net_h))
    speed = travel / motion.duration if motion.duration > 0 else 0.0
    feet = _feet(motion, groups, up)
    excursion = _nanmedian(motion.swing[feet], axis=0)  # np.median: swing is finite
    excursion[up_axis] = 0.0
    facing, facing_text = _facing(motion, groups, horiz)
    stepping = excursion.max() >= _STEPPING_STD_M
    # Overground the body travels as far as its feet swing back and forth relative to it
    # (ratio ~1); on a treadmill it stays put (ratio ~0).
    feet_path = motion.relative_path(feet, horiz) if stepping else 0.0
    ratio = travel / (0.5 * feet_path) if feet_path > 0 else np.inf
    if stepping:
        overground = travel >= _OVERGROUND_DIST and ratio >= _TRAVEL_RATIO
    else:
        overground = travel >= _OVERGROUND_DIST and speed >= _OVERGROUND_SPEED

    if overground:
        axis, sign, share = _dominant(net_h)
        notes.append(
            f"forward {_signed(axis, sign)} from the body's travel ({travel:.2f} m at "
            f"{speed:.2f} m/s"
            + (f", {ratio:.2f} of the feet's swing" if np.isfinite(ratio) else "")
            + (f", {np.degrees(np.arccos(min(share, 1.0))):.0f} deg off the axis)"
               if share < 0.985 else ")")
        )
        if facing is not None and abs(facing[axis]) >= 0.5 * np.linalg.norm(facing):
            agree = np.sign(facing[axis]) == sign
            notes.append(f"facing ({facing_text}) "
                         + ("agrees" if agree else "DISAGREES (walking backwards?)"))
        return axis, sign, False, None
    if stepping:
        axis = int(np.argmax(excursion))
        notes.append(
            f"treadmill: body travels {travel:.2f} m, {ratio:.2f} of the feet's swing "
            f"({excursion[axis]:.2f} m sd along {AXIS_NAMES[axis]})"
        )
        sign = _treadmill_direction(motion, feet, axis, facing, facing_text, notes)
        fwd = np.zeros(3)
        fwd[axis] = sign
        belt = _belt_speed(motion, feet, up, fwd)
        if belt is not None:
            notes.append(f"belt {belt:.2f} m/s from the stance feet")
        return axis, sign, True, belt
    if facing is not None and max(abs(facing[a]) for a in horiz) > 0:
        axis, sign, _ = _dominant(facing)
        notes.append(f"static trial: forward {_signed(axis, sign)} from the facing "
                     f"({facing_text})")
        return axis, sign, False, None
    res = _progression_from_plates(capture, up_axis) if capture.force_plates else None
    if res is not None:
        axis, sign, treadmill, more = res
        notes += more
        return axis, sign, treadmill, None
    # A standing body is wider than it is deep.
    axis = min(horiz, key=lambda a: motion.spread_p10[a])
    notes.append(f"static trial: forward {_signed(axis, 1.0)} guessed (narrowest horizontal "
                 "extent, sign unknown)")
    return axis, 1.0, False, None


def detect_lab_frame(capture: Capture) -> LabFrame:
    """Detect the vertical axis, the direction of progression and a treadmill.

    Uses the markers (labels when recognisable, else geometry and motion) and the force
    plates; :attr:`LabFrame.method` says which cues decided and which agreed.  Raises
    ParameterError for a capture with neither markers nor loaded plates.
    """
    markers = capture.markers
    motion = None
    groups: dict[str, list[int]] = {g: [] for g in _KEYS}
    if markers is not None and markers.n_markers and markers.n_frames:
        motion = _Motion(markers.positions, markers.rate_hz)
        if motion.use.any():
            groups = {g: [i for i in idx if motion.use[i]]
                      for g, idx in label_groups(markers.labels).items()}
        else:
            motion = None
    up_axis, up_sign, notes = _vertical(capture, motion, groups)
    up = np.zeros(3)
    up[up_axis] = up_sign
    treadmill, belt = False, None
    if motion is not None:
        axis, sign, treadmill, belt = _progression_from_markers(
            capture, motion, groups, up_axis, up, notes)
    else:
        res = _progression_from_plates(capture, up_axis)
        if res is None:
            axis, sign = (up_axis + 1) % 3, 1.0
            notes.append(f"forward {_signed(axis, sign)} guessed (no markers, no contacts)")
        else:
            axis, sign, treadmill, more = res
            notes += more
    return LabFrame.from_axes(
        _signed(up_axis, up_sign), _signed(axis, sign), treadmill=treadmill,
        belt_speed_m_s=belt, method="; ".join(notes),
    )


# --------------------------------------------------------------------------- stated axes
_AXIS_RE = re.compile(r"^\s*([+-]?)\s*([XYZ])\s*$", re.IGNORECASE)


def _parse_axis(value: object) -> str | None:
    if isinstance(value, (list, tuple)) and value:
        value = value[0]
    if not isinstance(value, str):
        return None
    m = _AXIS_RE.match(value)
    return None if m is None else (m.group(1) or "+") + m.group(2).upper()


def stated_axes(capture: Capture) -> tuple[str | None, str | None, str]:
    """The vertical and progression axes the file itself states, and where.

    Looks in ``capture.metadata.extra`` for ``vertical_axis`` / ``progression_axis``
    (written by readers of formats that fix them) and for C3D's ``POINT:Y_SCREEN`` (the
    axis drawn upwards on screen, a hint of the vertical), as ``"POINT:Y_SCREEN"``,
    ``"y_screen"`` or under ``extra["parameters"]["POINT"]["Y_SCREEN"]``.  X_SCREEN
    says nothing of the walking direction and is not used.
    """
    extra = capture.metadata.extra or {}
    vertical = _parse_axis(extra.get("vertical_axis"))
    progression = _parse_axis(extra.get("progression_axis"))
    source = "file" if vertical or progression else ""
    if vertical is None:
        point = ((extra.get("parameters") or {}).get("POINT") or {})
        for key, where in ((extra.get("POINT:Y_SCREEN"), "POINT:Y_SCREEN"),
                           (extra.get("y_screen"), "POINT:Y_SCREEN"),
                           (point.get("Y_SCREEN"), "POINT:Y_SCREEN")):
            if isinstance(key, dict):
                key = key.get("value")
            vertical = _parse_axis(key)
            if vertical:
                source = where
                break
    return vertical, progression, source


def resolve_lab_frame(capture: Capture, trust_stated: bool = False) -> tuple[LabFrame, list[str]]:
    """The capture's lab frame and warnings: detected, checked against what the file
    states.  With ``trust_stated`` and both axes stated, the file's axes are used as is."""
    vertical, progression, source = stated_axes(capture)
    if trust_stated and vertical and progression:
        return LabFrame.from_axes(vertical, progression, method=f"stated by the {source}"), []
    frame = detect_lab_frame(capture)
    warns = []
    checks = [("vertical", vertical, frame.vertical_axis),
              ("progression", progression, frame.progression_axis)]
    for what, stated, found in checks:
        if stated is None:
            continue
        if stated == found:
            note = f"{source} states {what} {stated}: agrees"
            frame = replace(frame, method=f"{frame.method}; {note}")
        else:
            msg = (f"the {source} states {what} axis {stated} but the data show {found}; "
                   f"kept {found}")
            warns.append(msg)
            frame = replace(frame, method=f"{frame.method}; {msg}")
    return frame, warns


def with_lab_frame(capture: Capture, redetect: bool = False,
                   trust_stated: bool = False) -> Capture:
    """The capture with its ``lab_frame`` filled (kept when already known, unless
    ``redetect``) and any disagreement with the file's stated axes added to warnings."""
    if capture.lab_frame is not None and not redetect:
        return capture
    frame, warns = resolve_lab_frame(capture, trust_stated=trust_stated)
    return replace(capture, lab_frame=frame, warnings=capture.warnings + tuple(warns))
