"""Creating a derived trial in the background: the adaptation dialogs' OK.

:func:`derived_trial_job` is the core's
:func:`~gaitlab.adaptation.derive.create_derived_trial` (analyse the parent, adapt,
store the derived trial with its parents and parameters, analyse its dynamics and
validity and store that analysis), followed by the parent's physical validity on the
same checks (:func:`~gaitlab.adaptation.dynamics.analyse_motion` of the parent's own
motion, ~0.2 s), so that the compare view can show both trials' verdicts side by side.

:class:`AdaptationRunner` runs it in a :class:`~gaitlab_ui.workers.JobWorker` with a
progress dialog whose Cancel stops the job between two steps.  The core stores the trial
and its analysis in one step after its last cancellable one; the job below never offers
a cancel point after that step, so a cancelled job has stored nothing and a finished one
has stored everything.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

from PySide6.QtCore import QObject, Signal
from PySide6.QtWidgets import QProgressDialog, QWidget

from gaitlab.database.project import Project
from gaitlab.jobs import Job, Progress

from .adaptation_dialogs import AdaptationRequest, finish_worker
from .workers import JobWorker

__all__ = ["DerivedResult", "derived_trial_job", "AdaptationRunner"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class DerivedResult:
    """What the job made: the core's :class:`~gaitlab.adaptation.derive.DerivedTrial`,
    the parent's id and its physical validity (``MotionValidity.to_dict()``, or None
    when it could not be computed)."""

    derived: Any
    parent_id: int
    parent_validity: dict[str, Any] | None

    @property
    def trial_id(self) -> int:
        return int(self.derived.record.id)

    @property
    def validity(self) -> dict[str, Any]:
        return self.derived.dynamics.validity.to_dict()


def derived_trial_job(project: Project, request: AdaptationRequest) -> Job[DerivedResult]:
    """Create, store and analyse the derived trial ``request`` asks for (a job)."""
    from gaitlab.adaptation.derive import create_derived_trial, motion_of_trial
    from gaitlab.adaptation.dynamics import analyse_motion

    inner = create_derived_trial(project, request.trial_id,
                                 retargeting=request.retargeting,
                                 interpolation=request.interpolation, name=request.name)
    try:
        step = next(inner)
        while True:
            if step.fraction < 1.0:  # the core's "done" comes after its store: no
                yield Progress(0.9 * step.fraction, step.message)  # cancel point there
            step = next(inner)
    except StopIteration as stop:
        made = stop.value
    finally:
        inner.close()
    parent_validity = None
    try:
        # the parent on the same physical checks (not stored: computed from its motion)
        parent = motion_of_trial(project, request.trial_id)
        parent_validity = analyse_motion(parent).validity.to_dict()
    except Exception:  # noqa: BLE001 - the trial is made; only the side-by-side is missing
        log.exception("validity of the parent not computed")
    return DerivedResult(made, int(request.trial_id), parent_validity)


class AdaptationRunner(QObject):
    """Runs one :class:`AdaptationRequest` in the background with a progress dialog.

    Emits exactly one of :attr:`finished` (a :class:`DerivedResult`), :attr:`failed`
    (one line) or :attr:`cancelled`, then :attr:`done`.
    """

    finished = Signal(object)
    failed = Signal(str)
    cancelled = Signal()
    done = Signal()

    def __init__(self, project: Project, request: AdaptationRequest,
                 parent: QWidget | None = None):
        super().__init__(parent)
        self.project, self.request = project, request
        #: every (fraction, message) the job reported, in order
        self.progress_log: list[tuple[float, str]] = []
        self.result: DerivedResult | None = None
        self.error: str | None = None
        self.worker = JobWorker(lambda: derived_trial_job(project, request), self)
        name = project.trial(request.trial_id).name
        self.dialog = QProgressDialog(f"Creating an adapted trial of {name}…", "Cancel",
                                      0, 1000, parent)
        self.dialog.setWindowTitle("Adaptation")
        self.dialog.setMinimumDuration(300)
        self.dialog.setAutoClose(False)
        self.dialog.setAutoReset(False)
        self.dialog.canceled.connect(self.cancel)
        self.worker.progress.connect(self._on_progress)
        self.worker.finished.connect(self._on_finished)
        self.worker.failed.connect(self._on_failed)
        self.worker.cancelled.connect(self.cancelled)
        self.worker.done.connect(self._on_done)

    def start(self) -> None:
        self.worker.start()

    def cancel(self) -> None:
        """Stop at the next step (nothing is stored then)."""
        self.worker.cancel()

    @property
    def is_running(self) -> bool:
        return self.worker.is_running

    def stop(self) -> None:
        """Cancel and let the job end (for shutdown)."""
        finish_worker(self.worker)

    def _on_progress(self, fraction: float, message: str) -> None:
        self.progress_log.append((fraction, message))
        self.dialog.setValue(int(1000 * fraction))
        if message:
            self.dialog.setLabelText(message)

    def _on_finished(self, result) -> None:
        self.result = result
        self.finished.emit(result)

    def _on_failed(self, message: str) -> None:
        self.error = message
        self.failed.emit(message)

    def _on_done(self) -> None:
        try:
            self.dialog.close()
        finally:
            self.done.emit()
