"""Long work as generators of progress.

A *job* is a generator that yields :class:`Progress` between units of work and returns
its result (``return value`` inside the generator).  The command line drives it with a
progress bar, the desktop app with a worker thread whose cancel flag is checked between
two yields (the napari pattern).  Nothing here knows about Qt.
"""

from __future__ import annotations

from collections.abc import Callable, Generator
from dataclasses import dataclass
from typing import TypeVar

from gaitlab.errors import JobCancelled

__all__ = ["Progress", "Job", "run_job", "forward"]

T = TypeVar("T")


@dataclass(frozen=True)
class Progress:
    """One step of a long job: ``fraction`` of the work done (0..1) and what it is doing."""

    fraction: float
    message: str = ""


Job = Generator[Progress, None, T]


def run_job(
    job: Job[T],
    on_progress: Callable[[Progress], None] | None = None,
    is_cancelled: Callable[[], bool] | None = None,
) -> T:
    """Run ``job`` to completion and return its result.

    ``on_progress`` receives every yielded :class:`Progress`; ``is_cancelled`` is asked
    between two steps and, when it answers True, the generator is closed (so its
    ``finally`` blocks roll back partial work) and :class:`JobCancelled` is raised.
    """
    try:
        while True:
            if is_cancelled is not None and is_cancelled():
                job.close()
                raise JobCancelled("cancelled by the user")
            step = next(job)
            if on_progress is not None:
                on_progress(step)
    except StopIteration as stop:
        return stop.value


def forward(job: Job[T], lo: float, hi: float) -> Job[T]:
    """Run ``job`` inside another one (``result = yield from forward(job, lo, hi)``):
    its steps passed on with their fractions mapped onto ``[lo, hi]``; returns its
    result."""
    while True:
        try:
            step = next(job)
        except StopIteration as stop:
            return stop.value
        yield Progress(lo + (hi - lo) * step.fraction, step.message)
