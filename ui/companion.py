"""Two trials in the 3D view: the open trial's skeleton and a compared trial's with it.

:func:`show_with_companion` opens a trial (unless it is open) and draws a second trial's
skeleton with it (:meth:`~gaitlab_ui.scene_view.SceneView.set_companion`), e.g. the
source of a resynthesis beside its result.  The skeletons are the core's kinematics
(:func:`gaitlab.analysis.analyze.analyze`, dynamics off) of each trial's capture, run in
the background (:class:`~gaitlab_ui.workers.JobWorker`); the open trial's is computed
only when it has none yet.  Nothing is stored.

:func:`follow_comparisons` makes the 3D view follow the compare view: when it compares
two trials and one of them is open, the other one's skeleton is drawn with it.
"""

from __future__ import annotations

import logging
from dataclasses import fields
from typing import Any

from gaitlab.database.project import Project, TrialRecord
from gaitlab.jobs import Job, Progress

from .analysis_overlay import overlay_from_results
from .stored_analysis import kinematics_settings, latest_complete

__all__ = ["skeleton_settings", "skeletons_job", "show_with_companion",
           "follow_comparisons"]

log = logging.getLogger(__name__)


def skeleton_settings(project: Project, rec: TrialRecord, capture) -> Any:
    """The :class:`~gaitlab.analysis.analyze.AnalysisSettings` that reconstruct the
    skeleton of ``rec`` (kinematics only): its stored analysis' own settings when it has
    a kinematic one, else the subject's mass, stature and gender -- a derived trial's
    capture gives its own (a resynthesis' target character is not its subject)."""
    from gaitlab.analysis.analyze import AnalysisSettings

    stored = latest_complete(project.analyses(rec.id))
    if stored is not None and "dof" in stored.settings:
        return kinematics_settings(stored, project)
    kw: dict[str, Any] = {}
    if rec.subject_id is not None:
        sub = project.subject(rec.subject_id)
        kw = {"mass_kg": sub.mass_kg, "height_m": sub.height_m,
              "gender": sub.gender if sub.gender in ("male", "female") else None}
    meta = capture.metadata
    if rec.is_derived:
        if meta.mass_kg:
            kw["mass_kg"] = meta.mass_kg
        if meta.height_m:
            kw["height_m"] = meta.height_m
    names = {f.name for f in fields(AnalysisSettings)}
    kw.update({k: False for k in ("dynamics", "plots") if k in names})
    return AnalysisSettings(**{k: v for k, v in kw.items() if k in names and v is not None})


def skeletons_job(project: Project, items: list[tuple[TrialRecord, Any]]) -> Job[list]:
    """The kinematic results of each ``(record, capture)`` in order (a job)."""
    from gaitlab.analysis.analyze import analyze

    out = []
    n = max(len(items), 1)
    for k, (rec, capture) in enumerate(items):
        yield Progress(k / n, f"skeleton of {rec.name}")
        job = analyze(capture, skeleton_settings(project, rec, capture))
        while True:
            try:
                p = next(job)
            except StopIteration as stop:
                out.append(stop.value)
                break
            yield Progress((k + p.fraction) / n, p.message)
    yield Progress(1.0, "done")
    return out


def show_with_companion(window, trial_id: int, companion_id: int):
    """Show ``trial_id`` in ``window``'s views with ``companion_id``'s skeleton drawn
    beside its own in the 3D view; returns the background worker (or None).

    The skeletons arrive when the worker ends; a trial opened meanwhile keeps its view.
    Errors are shown in the status bar (this runs from slots).
    """
    from .workers import JobWorker

    project = window.project
    if project is None:
        return None
    if window.trial is None or window.trial.id != trial_id:
        window.open_trial(int(trial_id))
    window._companion_pair = (int(trial_id), int(companion_id))  # noqa: SLF001
    other = project.trial(int(companion_id))
    items = [(other, project.load_capture(other))]
    view = window.view
    own = view.overlay is None or not view.overlay.has_skeleton
    if own:
        items.insert(0, (window.trial, view.capture))
    previous = getattr(window, "_companion_worker", None)
    if previous is not None and previous.is_running:
        previous.cancel()
    worker = JobWorker(lambda: skeletons_job(project, items), window)

    def finished(results: list) -> None:
        try:
            if getattr(window, "_companion_worker", None) is not worker:
                return  # a newer pair was asked for meanwhile
            if window.view is None or window.trial is None or window.trial.id != trial_id:
                return  # another trial was opened meanwhile
            if own:
                ov = window.view.overlay
                if ov is None or not ov.has_skeleton:  # it may have arrived meanwhile
                    kin = overlay_from_results(results[0])
                    window.set_overlay(ov.merged(kin) if ov is not None else kin,
                                       plots=ov is None or ov.angles is None)
            window.scene.set_companion(overlay_from_results(results[-1]), other.name)
            window.show_message(f"3D view: {window.trial.name} with {other.name}'s "
                                "skeleton (blue)")
        except Exception as e:  # noqa: BLE001 - a slot: report, never raise into Qt
            log.exception("could not draw the compared skeleton")
            window.show_message(f"compared skeleton not shown: {e}")

    worker.finished.connect(finished)
    worker.failed.connect(lambda msg: window.show_message(f"compared skeleton not shown: "
                                                          f"{msg}"))
    worker.done.connect(lambda: setattr(window, "_companion_worker", None)
                        if getattr(window, "_companion_worker", None) is worker else None)
    window._companion_worker = worker  # noqa: SLF001 - the window waits for it on close
    worker.start()
    return worker


def follow_comparisons(window) -> None:
    """Draw the compared trial's skeleton in ``window``'s 3D view whenever its compare
    view compares exactly two trials and one of them is the open trial (the open trial
    stays; a comparison that no longer holds both removes it)."""
    import weakref

    from PySide6.QtCore import QTimer

    ref = weakref.ref(window)  # the connection must not keep the window alive
    pending = [False]

    def sync() -> None:
        pending[0] = False
        w = ref()
        if w is None:
            return
        try:
            _sync(w)
        except Exception as e:  # noqa: BLE001 - a slot: report, never raise into Qt
            log.exception("could not follow the comparison")
            w.show_message(f"compared skeleton not shown: {e}")

    def schedule(*_args) -> None:
        w = ref()
        if w is not None and not pending[0]:  # one update per burst of check changes
            pending[0] = True
            QTimer.singleShot(0, w, sync)  # dropped if the window goes first

    window.compare.trial_list.itemChanged.connect(schedule)


def _sync(w) -> None:
    if w.project is None or w.trial is None or w.view is None:
        return
    ids = w.compare.checked_ids()
    shown = getattr(w, "_companion_pair", None)
    idle = w.scene.companion is None and getattr(w, "_companion_worker", None) is None
    if shown is not None and (shown[0] != w.trial.id or idle):
        shown = w._companion_pair = None  # noqa: SLF001 - another trial was opened
    if len(ids) == 2 and w.trial.id in ids:
        other = ids[1] if ids[0] == w.trial.id else ids[0]
        if shown != (w.trial.id, other):
            show_with_companion(w, w.trial.id, other)
    elif shown is not None and not set(shown) <= set(ids):  # no longer compared
        w.scene.set_companion(None)
        w._companion_pair = None  # noqa: SLF001
