"""A subject calibrated once on a static trial, for the analysis of many of its trials.

:func:`gaitlab.analysis.analyze.analyze` with ``settings.static`` reads the static
trial and calibrates the subject on it for every trial it analyses: the static markers'
gaps and filter, their articular centres and clusters (which rebuild the landmarks a
motion lacks), the limb lengths behind the stature, and per structure the rest posture
and the pelvis' and legs' geometry.  None of that depends on the trial, so a lab that
analyses many trials of one subject does it once (:func:`calibrate`) and passes the
:class:`Calibration` as ``settings.calibration``: the analysis gives exactly what it
gives with ``settings.static`` (the same computations, done beforehand).

A calibration is bound to the marker set and the preparation settings (gap length,
cutoff) it was computed with.  When a trial's analysis would choose another marker set
(its labels differ) or its settings differ, the analysis calibrates again from the
static markers the calibration keeps, so the result never depends on which trial the
calibration was made with.

A scaled OpenSim model (``settings.osim_model``) takes no part in a calibration: it is
placed on each trial's own markers after the inverse dynamics, so one calibration
serves the analyses with any model or none.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gaitlab.capture.model import Capture, Markers
from gaitlab.kinematics.joint_angles import StaticGeometry, static_geometry
from gaitlab.model.body_model import Subject, resolve_subject
from gaitlab.model.joint_centres import CentreSet, compute_centres
from gaitlab.model.markersets import MarkerSet, choose_markerset, load_markerset
from gaitlab.model.skeleton import TOPOLOGY

if TYPE_CHECKING:
    from gaitlab.analysis.analyze import AnalysisSettings

__all__ = ["Calibration", "calibrate", "calibration_for"]


@dataclass(frozen=True, eq=False)
class Calibration:
    """The subject as calibrated on its static trial (see the module).

    source: the static trial's path; sha256: the hash of its bytes; markers: its
    markers in canonical lab axes, as read (before gap filling and filtering);
    markerset: the marker set it was calibrated with; max_gap_s (s) / cutoff_hz (Hz, or
    None: unfiltered): the preparation of its markers; centres: its articular centres
    (``compute_centres(..., static=True)``); limb_lengths: segment -> median length, m
    (what the stature is estimated from).  :meth:`geometry` gives the rest posture and
    geometry per structure (38 or 26 dofs), computed on first use and kept, and
    :meth:`subject` the subject resolved from those lengths, kept per set of givens.
    """

    source: str
    sha256: str
    markers: Markers
    markerset: MarkerSet
    max_gap_s: float
    cutoff_hz: float | None
    centres: CentreSet
    limb_lengths: dict[str, float]
    _geometry: dict[int, StaticGeometry] = field(default_factory=dict, repr=False)
    _subjects: dict[tuple, Subject] = field(default_factory=dict, repr=False)

    def geometry(self, structure: int) -> StaticGeometry:
        """The static rest posture and geometry for ``structure`` (38 or 26)."""
        geo = self._geometry.get(structure)
        if geo is None:
            geo = static_geometry(self.centres, structure)
            self._geometry[structure] = geo
        return geo

    def subject(self, *, gender: str | None, height_m: float | None,
                mass_kg: float | None, file_height_m: float | None,
                file_mass_kg: float | None) -> Subject:
        """:func:`~gaitlab.model.body_model.resolve_subject` of this calibration's limb
        lengths and these givens (gender, stature m, mass kg: the user's and the file's),
        resolved once per set of givens (the stature estimate depends on nothing else).
        The givens an analysis passes are validated values (a stature of 0.5-2.6 m, a
        mass of 10-300 kg; the file's used only when non-zero), so equal keys give
        equal subjects."""
        key = (gender, height_m, mass_kg, file_height_m, file_mass_kg)
        subject = self._subjects.get(key)
        if subject is None:
            subject = resolve_subject(self.limb_lengths, gender=gender, height_m=height_m,
                                      mass_kg=mass_kg, file_height_m=file_height_m,
                                      file_mass_kg=file_mass_kg)
            self._subjects[key] = subject
        return subject

    def fits(self, markerset: MarkerSet, max_gap_s: float, cutoff_hz: float | None) -> bool:
        """Whether this calibration is the one an analysis with these would compute."""
        return (self.max_gap_s == max_gap_s and self.cutoff_hz == cutoff_hz
                and (self.markerset is markerset or self.markerset == markerset))


def limb_lengths(cs: CentreSet) -> dict[str, float]:
    """Segment -> median distance between its proximal and distal centres, m."""
    out: dict[str, float] = {}
    for spec in TOPOLOGY:
        if spec.distal and spec.centre in cs.centres and spec.distal in cs.centres:
            d = np.linalg.norm(cs.centres[spec.distal] - cs.centres[spec.centre], axis=1)
            if np.isfinite(d).any():
                out[spec.child] = float(np.nanmedian(d))
    return out


def calibration_for(markers: Markers, source: str, sha256: str, markerset: MarkerSet,
                    max_gap_s: float, cutoff_hz: float | None,
                    structures: tuple[int, ...] = ()) -> Calibration:
    """Calibrate on static ``markers`` (canonical axes) with ``markerset``; the static
    geometry of ``structures`` is computed now, the others on first use."""
    from gaitlab.analysis.analyze import prepare_markers

    used = set(markerset.bind(markers.labels).values())
    prepared, _, _ = prepare_markers(markers, used, max_gap_s, cutoff_hz)
    cs = compute_centres(markerset, prepared, static=True)
    cal = Calibration(source, sha256, markers, markerset, max_gap_s, cutoff_hz, cs,
                      limb_lengths(cs))
    for s in structures:
        cal.geometry(s)
    return cal


def calibrate(static: str | Path | Capture, settings: AnalysisSettings | None = None, *,
              trial_labels: tuple[str, ...] | list[str] = ()) -> Calibration:
    """Calibrate the subject on its static trial, for ``settings.calibration``.

    static: the static trial (path or capture); settings: the analysis settings the
    trials will use (their ``markerset``, ``max_gap_s``, ``cutoff_hz`` and ``dof``
    matter; default :class:`AnalysisSettings`); trial_labels: the trials' marker labels,
    when the marker set is chosen from the labels (as the analysis chooses it: from the
    trial's and the static trial's labels).  A calibration that does not fit a trial is
    redone by the analysis (see the module), so these only decide whether it is reused.
    """
    from gaitlab.analysis.analyze import AnalysisSettings

    settings = settings or AnalysisSettings()
    if isinstance(static, Capture):
        capture = static
    else:
        from gaitlab.io import read_capture

        capture = read_capture(static)
    from gaitlab.analysis.analyze import canonical_markers

    markers = canonical_markers(capture)
    if settings.markerset:
        ms = load_markerset(settings.markerset)
    else:
        ms = choose_markerset(tuple(trial_labels) or markers.labels, markers.labels).markerset
    other = 26 if settings.dof == 38 else 38
    return calibration_for(markers, capture.metadata.source_path, capture.metadata.sha256,
                           ms, settings.max_gap_s, settings.cutoff_hz,
                           (settings.dof, other))
