"""What the views draw of one trial, prepared once when the trial opens.

A :class:`TrialView` holds a capture's markers and plates rotated to gaitlab's canonical
frame (X forward, Y left, Z up; the rotation is the core's
:meth:`~gaitlab.capture.Capture.canonical_markers`), and, for every marker frame, the
index of the plate sample shown with it, so that moving the time cursor is a table
look-up (no search, no Python loop over frames).  Nothing here computes biomechanics:
the analysis results are attached as an :class:`~gaitlab_ui.analysis_overlay.AnalysisOverlay`
by whoever computed them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gaitlab.capture.model import Capture, ForcePlate, LabFrame
from gaitlab.gravity import GRAVITY_M_S2

from .analysis_overlay import AnalysisOverlay

__all__ = ["PlateView", "TrialView", "G"]

#: Standard gravity, m/s², for turning a mass into a body weight.
G = GRAVITY_M_S2


@dataclass(frozen=True, eq=False)
class PlateView:
    """One force plate in canonical axes.

    time: ``(n_samples,)`` s.  force: ``(n_samples, 3)`` N on the body (Fx forward, Fy
    left, Fz up).  cop: ``(n_samples, 3)`` m, NaN when unloaded.  corners: ``(4, 3)`` m
    (NaN for a virtual plate).  loaded: ``(n_samples,)`` bool, from
    :meth:`~gaitlab.capture.ForcePlate.loaded`.  sample_at_frame: ``(n_frames,)`` int,
    the plate sample nearest to each marker frame (-1 where the plate has no sample).
    """

    index: int
    name: str
    foot: str | None
    time: np.ndarray
    force: np.ndarray
    cop: np.ndarray
    corners: np.ndarray
    loaded: np.ndarray
    sample_at_frame: np.ndarray
    rate_hz: float
    source: ForcePlate = field(repr=False)

    @property
    def label(self) -> str:
        """``plate 1 (left)``: the name users see (the foot once, when the name says it)."""
        if not self.foot or self.foot.lower() in self.name.lower():
            return self.name
        return f"{self.name} ({self.foot})"


def _nearest_samples(frame_time: np.ndarray, plate: ForcePlate) -> np.ndarray:
    if plate.n_samples == 0:
        return np.full(frame_time.shape, -1, dtype=np.intp)
    i = np.rint((frame_time - plate.start_time_s) * plate.rate_hz).astype(np.intp)
    out = np.clip(i, 0, plate.n_samples - 1)
    out[(i < 0) | (i >= plate.n_samples)] = -1
    return out


@dataclass(frozen=True, eq=False)
class TrialView:
    """Everything the 3D view and the plots need of one trial.

    positions: ``(n_frames, n_markers, 3)`` float32, m, canonical axes, NaN = gap.
    frame_time: ``(n_frames,)`` s.  plates: in the capture's order.
    mass_kg: the subject's mass when known (for scaling arrows to body weight).
    canonical: False when the lab axes are unknown and the original axes are shown.
    """

    trial_id: int | None
    name: str
    capture: Capture = field(repr=False)
    labels: tuple[str, ...]
    positions: np.ndarray
    frame_time: np.ndarray
    rate_hz: float | None
    plates: tuple[PlateView, ...]
    mass_kg: float | None
    canonical: bool
    overlay: AnalysisOverlay | None = None

    @property
    def n_frames(self) -> int:
        return self.positions.shape[0]

    @property
    def n_markers(self) -> int:
        return self.positions.shape[1]

    @property
    def body_weight_n(self) -> float | None:
        """Body weight, N, when the mass is known."""
        return None if self.mass_kg is None else self.mass_kg * G

    @property
    def start_s(self) -> float:
        if self.n_frames:
            return float(self.frame_time[0])
        return min((float(p.time[0]) for p in self.plates if p.time.size), default=0.0)

    @property
    def end_s(self) -> float:
        if self.n_frames:
            return float(self.frame_time[-1])
        return max((float(p.time[-1]) for p in self.plates if p.time.size), default=0.0)

    def with_overlay(self, overlay: AnalysisOverlay | None) -> TrialView:
        """The same trial with analysis results attached (or removed)."""
        from dataclasses import replace

        return replace(self, overlay=overlay)

    @classmethod
    def from_capture(
        cls,
        capture: Capture,
        *,
        name: str | None = None,
        trial_id: int | None = None,
        mass_kg: float | None = None,
        overlay: AnalysisOverlay | None = None,
    ) -> TrialView:
        """Prepare ``capture`` for display (mass_kg overrides the file's own mass)."""
        lab = capture.lab_frame
        canonical = lab is not None
        if lab is None:  # show the file's axes as they are, and say so
            lab = LabFrame.from_axes("+Z", "+X", method="unknown: original axes shown")
            plates_src = capture.force_plates
        else:
            plates_src = capture.canonical_plates()
        if capture.markers is not None:
            mk = capture.canonical_markers() if canonical else capture.markers
            positions = np.ascontiguousarray(mk.positions, dtype=np.float32)
            labels = mk.labels
            frame_time = mk.time
            rate = mk.rate_hz
        else:
            positions = np.zeros((0, 0, 3), dtype=np.float32)
            labels = ()
            frame_time = np.zeros(0)
            rate = None
        plates = []
        for i, (p, orig) in enumerate(zip(plates_src, capture.force_plates, strict=True)):
            plates.append(PlateView(
                index=i,
                name=p.name,
                foot=p.foot,
                time=p.time,
                force=p.force,
                cop=p.cop,
                corners=p.corners,
                loaded=orig.loaded(lab),
                sample_at_frame=_nearest_samples(frame_time, p),
                rate_hz=p.rate_hz,
                source=orig,
            ))
        mass = mass_kg if mass_kg is not None else capture.metadata.mass_kg
        return cls(
            trial_id=trial_id,
            name=name or capture.metadata.source_path,
            capture=capture,
            labels=tuple(labels),
            positions=positions,
            frame_time=frame_time,
            rate_hz=rate,
            plates=tuple(plates),
            mass_kg=mass,
            canonical=canonical,
            overlay=overlay,
        )
