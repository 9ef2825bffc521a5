"""One background job at a time, kept in step with a progress bar and a Cancel button.

The analysis panel, the study dialog and the resynthesis dialog each run a core job
(a generator yielding :class:`~gaitlab.jobs.Progress`) in a
:class:`~gaitlab_ui.workers.JobWorker` and show it the same way: the bar follows the
job's fraction, Cancel is enabled exactly while the job runs and can still stop, and the
steps are recorded in order.  :class:`JobControls` is that wiring, once; what each
surface says about its job (status texts, result tables) stays with it, connected to
the signals relayed here.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from PySide6.QtCore import QObject, Signal
from PySide6.QtWidgets import QProgressBar, QPushButton

from gaitlab.jobs import Job

from .workers import JobWorker

__all__ = ["JobControls", "ShowsJob", "BAR_STEPS"]

#: The bar's range is 0..BAR_STEPS (fractions in thousandths).
BAR_STEPS = 1000


class JobControls(QObject):
    """Runs one job at a time and keeps ``bar`` and ``cancel_button`` in step with it.

    bar: set to ``0..BAR_STEPS``; it shows the last fraction reported, full when the
    job finishes, empty when it is cancelled.  cancel_button: enabled while a job runs
    (the owner connects its ``clicked`` to its own cancel, which calls :meth:`cancel`).
    ``worker`` is the last run's :class:`JobWorker`, kept after it ends so that a caller
    can wait on its thread; ``progress_log`` the ``(fraction, message)`` steps of the
    last run.  The signals relay the worker's, after the bar and button are updated;
    :attr:`done` comes last, whatever the outcome.
    """

    progress = Signal(float, str)
    finished = Signal(object)
    failed = Signal(str)
    cancelled = Signal()
    done = Signal()

    def __init__(self, bar: QProgressBar, cancel_button: QPushButton,
                 parent: QObject | None = None):
        super().__init__(parent)
        self.bar, self.cancel_button = bar, cancel_button
        self.worker: JobWorker | None = None
        self.progress_log: list[tuple[float, str]] = []
        bar.setRange(0, BAR_STEPS)
        bar.setValue(0)
        cancel_button.setEnabled(False)

    @property
    def is_running(self) -> bool:
        return self.worker is not None and self.worker.is_running

    def start(self, make_job: Callable[[], Job[Any]]) -> JobWorker:
        """Run ``make_job()`` in the background; the worker is parented to this object's
        parent (the surface that shows it)."""
        if self.is_running:
            raise RuntimeError("a job is already running here")
        worker = JobWorker(make_job, self.parent())
        worker.progress.connect(self._on_progress)
        worker.finished.connect(self._on_finished)
        worker.failed.connect(self.failed)
        worker.cancelled.connect(self._on_cancelled)
        worker.done.connect(self._on_done)
        self.worker = worker
        self.progress_log = []
        self.bar.setValue(0)
        self.cancel_button.setEnabled(True)
        worker.start()
        return worker

    def cancel(self) -> bool:
        """Ask the running job to stop at its next step; False when none runs."""
        if not self.is_running:
            return False
        self.worker.cancel()
        self.cancel_button.setEnabled(False)
        return True

    def shutdown(self) -> None:
        """Cancel a running job and wait for its thread (its surface is closing)."""
        if self.is_running:
            self.worker.cancel()
            self.worker.wait()

    def _on_progress(self, fraction: float, message: str) -> None:
        self.progress_log.append((fraction, message))
        self.bar.setValue(int(round(BAR_STEPS * min(max(fraction, 0.0), 1.0))))
        self.progress.emit(fraction, message)

    def _on_finished(self, result: object) -> None:
        self.bar.setValue(BAR_STEPS)
        self.finished.emit(result)

    def _on_cancelled(self) -> None:
        self.bar.setValue(0)
        self.cancelled.emit()

    def _on_done(self) -> None:
        self.cancel_button.setEnabled(False)
        self.done.emit()


class ShowsJob:
    """For a widget whose :class:`JobControls` is ``self.job``: its state, read through."""

    job: JobControls

    @property
    def is_running(self) -> bool:
        return self.job.is_running

    @property
    def worker(self) -> JobWorker | None:
        """The last run's worker (kept after it ends)."""
        return self.job.worker

    @property
    def progress_log(self) -> list[tuple[float, str]]:
        """The last run's ``(fraction, message)`` steps, in order."""
        return self.job.progress_log
