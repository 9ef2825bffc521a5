"""Filling short gaps of marker trajectories, and saying so.

A marker unseen for a few frames is interpolated by a cubic spline through all of its
seen samples (:class:`scipy.interpolate.CubicSpline`, per coordinate), the usual practice
of motion-capture software for gaps shorter than about 0.1 s, over which a limb moves
smoothly.  Longer gaps, and gaps at the very start or end of the trial (which would need
extrapolation), stay NaN.  Every gap is listed in the :class:`GapReport`, filled or not,
so the analysis report can show what was invented.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.interpolate import CubicSpline

from gaitlab.capture.model import Markers
from gaitlab.errors import ParameterError
from gaitlab.kinematics.filtering import finite_runs

__all__ = ["DEFAULT_MAX_GAP_S", "Gap", "GapReport", "fill_gaps"]

#: Longest gap filled by default, s.
DEFAULT_MAX_GAP_S = 0.1


@dataclass(frozen=True)
class Gap:
    """One run of missing samples of one marker: frames ``start`` to ``stop`` (exclusive).

    filled: True when interpolated; reason says why not otherwise.
    """

    label: str
    start: int
    stop: int
    start_s: float
    duration_s: float
    filled: bool
    reason: str = ""

    def to_dict(self) -> dict:
        return {"marker": self.label, "first_frame": self.start, "last_frame": self.stop - 1,
                "start_s": round(self.start_s, 6), "duration_s": round(self.duration_s, 6),
                "filled": self.filled, "reason": self.reason}


@dataclass(frozen=True)
class GapReport:
    """All gaps of the markers examined, and the longest gap filled (s)."""

    gaps: tuple[Gap, ...]
    max_gap_s: float
    never_seen: tuple[str, ...] = ()

    @property
    def filled(self) -> tuple[Gap, ...]:
        return tuple(g for g in self.gaps if g.filled)

    @property
    def unfilled(self) -> tuple[Gap, ...]:
        return tuple(g for g in self.gaps if not g.filled)

    def summary(self) -> list[str]:
        """One line per marker with gaps, for reports."""
        lines = []
        by_label: dict[str, list[Gap]] = {}
        for g in self.gaps:
            by_label.setdefault(g.label, []).append(g)
        for label, gaps in by_label.items():
            nf = [g for g in gaps if g.filled]
            nu = [g for g in gaps if not g.filled]
            parts = []
            if nf:
                parts.append(f"{len(nf)} gap(s) filled by cubic spline "
                             f"({sum(g.stop - g.start for g in nf)} frames)")
            if nu:
                parts.append(f"{len(nu)} gap(s) left empty ({sum(g.stop - g.start for g in nu)} "
                             f"frames: {'; '.join(sorted({g.reason for g in nu}))})")
            lines.append(f"{label}: " + ", ".join(parts))
        if self.never_seen:
            lines.append("never seen: " + ", ".join(self.never_seen))
        return lines


def fill_gaps(
    markers: Markers,
    max_gap_s: float = DEFAULT_MAX_GAP_S,
    labels: tuple[str, ...] | list[str] | None = None,
) -> tuple[Markers, GapReport]:
    """Fill the gaps of ``markers`` no longer than ``max_gap_s`` (s) by cubic splines.

    labels: only these markers (default: all).  Returns new :class:`Markers` (the input is
    not modified) and the report of every gap found.
    """
    if not np.isfinite(max_gap_s) or max_gap_s < 0:
        raise ParameterError("max_gap_s", max_gap_s, "a non-negative duration in seconds")
    pos = markers.positions.copy()
    n = markers.n_frames
    rate = markers.rate_hz
    max_frames = int(np.floor(max_gap_s * rate + 1e-9))
    t = np.arange(n, dtype=float)
    gaps: list[Gap] = []
    never: list[str] = []
    wanted = markers.labels if labels is None else tuple(labels)
    # which samples each marker has, for all markers in one pass (a marker met again
    # after its gaps were filled is looked at afresh)
    seen_all = np.all(np.isfinite(pos), axis=2)
    # each marker's count of seen samples, for all markers in one pass: "never seen" and
    # "always seen" (the usual case) without two reductions per marker
    counts = np.count_nonzero(seen_all, axis=0).tolist()
    looked: set[int] = set()
    for label in wanted:
        j = markers.index(label)
        if j not in looked:
            looked.add(j)
            count = counts[j]
            if count == 0:  # not seen.any()
                never.append(label)
                continue
            if count == n:  # seen.all()
                continue
            seen = seen_all[:, j]
        else:
            seen = np.all(np.isfinite(pos[:, j, :]), axis=1)
            if not seen.any():
                never.append(label)
                continue
            if seen.all():
                continue
        fill_idx: list[np.ndarray] = []
        for a, b in finite_runs(~seen):
            length = b - a
            edge = a == 0 or b == n
            ok = (not edge) and length <= max_frames
            if edge:
                reason = "at the start of the trial" if a == 0 else "at the end of the trial"
            elif not ok:
                reason = f"longer than {max_gap_s:g} s"
            else:
                reason = ""
            gaps.append(Gap(label, a, b, markers.start_time_s + a / rate, length / rate, ok,
                            reason))
            if ok:
                fill_idx.append(np.arange(a, b))
        if fill_idx and seen.sum() >= 4:
            idx = np.concatenate(fill_idx)
            spline = CubicSpline(t[seen], pos[seen, j, :], axis=0)
            pos[idx, j, :] = spline(t[idx])
        elif fill_idx:
            # Too few samples for a spline: keep the gaps (and say so).
            gaps = [replace(g, filled=False, reason="too few samples to interpolate")
                    if g.label == label and g.filled else g for g in gaps]
    return replace(markers, positions=pos), GapReport(tuple(gaps), float(max_gap_s),
                                                      tuple(never))
