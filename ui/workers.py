"""Running gaitlab's long jobs off the GUI thread (the napari pattern).

A job is a generator yielding :class:`gaitlab.jobs.Progress` and returning its result
(:mod:`gaitlab.jobs`).  :class:`JobWorker` runs it in a :class:`QThread`, relays each
step as a signal, and checks its cancel flag between two steps; on cancel the generator
is closed, so its own ``finally`` blocks undo partial work.  Errors a user can provoke
(:class:`~gaitlab.errors.GaitlabError`) arrive as one line of text, never a traceback;
any other exception is reported the same way, with its type, so a bug in a reader
cannot take the application down.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

from PySide6.QtCore import QObject, QThread, Signal, Slot

from gaitlab.errors import GaitlabError, JobCancelled
from gaitlab.jobs import Job, Progress, run_job

__all__ = ["JobWorker"]

log = logging.getLogger(__name__)


class _Runner(QObject):
    progress = Signal(float, str)
    finished = Signal(object)
    failed = Signal(str)
    cancelled = Signal()

    def __init__(self, make_job: Callable[[], Job[Any]], cancel_event: threading.Event):
        super().__init__()
        self._make_job = make_job
        self._cancel = cancel_event

    def run(self) -> None:
        try:
            job = self._make_job()
            result = run_job(job, self._on_progress, self._cancel.is_set)
        except JobCancelled:
            self.cancelled.emit()
        except GaitlabError as e:
            self.failed.emit(str(e))
        except Exception as e:  # noqa: BLE001 - reported as one line, the app goes on
            log.exception("background job failed")
            self.failed.emit(f"unexpected error: {type(e).__name__}: {e}")
        else:
            self.finished.emit(result)
        finally:
            # the thread's event loop has nothing more to do: end it now, so that a
            # JobWorker.wait() in the GUI thread (at shutdown) returns at once instead of
            # timing out (the GUI-thread slot that would quit it cannot run meanwhile)
            self.thread().quit()

    def _on_progress(self, step: Progress) -> None:
        self.progress.emit(float(step.fraction), step.message)


class JobWorker(QObject):
    """Runs ``make_job()`` (a function returning a job generator) in its own thread.

    The generator is created inside the worker thread, so even its set-up runs off the
    GUI thread.  Exactly one of :attr:`finished` (the job's return value),
    :attr:`failed` (a one-line message) or :attr:`cancelled` is emitted, then
    :attr:`done`.  Signals are delivered in the thread that owns the worker (the GUI).
    """

    #: fraction done (0..1), message
    progress = Signal(float, str)
    #: the job's result
    finished = Signal(object)
    #: one line saying what went wrong
    failed = Signal(str)
    cancelled = Signal()
    #: emitted last, whatever the outcome
    done = Signal()

    def __init__(self, make_job: Callable[[], Job[Any]], parent: QObject | None = None):
        super().__init__(parent)
        self._cancel = threading.Event()
        self._thread = QThread()
        self._runner = _Runner(make_job, self._cancel)
        self._runner.moveToThread(self._thread)
        self._thread.started.connect(self._runner.run)
        # bound slots of this object (which lives in the GUI thread): queued connections,
        # so the relays below run in the GUI thread, never in the worker's
        self._runner.progress.connect(self._on_progress)
        self._runner.finished.connect(self._on_finished)
        self._runner.failed.connect(self._on_failed)
        self._runner.cancelled.connect(self._on_cancelled)
        self._running = False

    def _end_thread(self) -> None:
        self._thread.quit()
        self._thread.wait()
        self._running = False

    @Slot(float, str)
    def _on_progress(self, fraction: float, message: str) -> None:
        self.progress.emit(fraction, message)

    @Slot(object)
    def _on_finished(self, result: object) -> None:
        self._end_thread()
        self.finished.emit(result)
        self.done.emit()

    @Slot(str)
    def _on_failed(self, message: str) -> None:
        self._end_thread()
        self.failed.emit(message)
        self.done.emit()

    @Slot()
    def _on_cancelled(self) -> None:
        self._end_thread()
        self.cancelled.emit()
        self.done.emit()

    def start(self) -> None:
        """Start the job (once)."""
        if self._running or self._thread.isFinished():
            raise RuntimeError("a JobWorker runs its job once")
        self._running = True
        self._thread.start()

    def cancel(self) -> None:
        """Ask the job to stop at its next step (it answers with :attr:`cancelled`)."""
        self._cancel.set()

    @property
    def is_running(self) -> bool:
        return self._running

    @property
    def cancel_requested(self) -> bool:
        return self._cancel.is_set()

    def wait(self, timeout_ms: int = 30_000) -> bool:
        """Block until the thread ends (for shutdown); True when it did."""
        return self._thread.wait(timeout_ms)
