"""Exceptions raised by gaitlab.

Every error a user can provoke is a :class:`GaitlabError`; its message names the file or
the parameter at fault and says what is wrong, so the command line and the desktop app
can show it as one line, without a traceback.
"""

from __future__ import annotations

import math
import numbers
from pathlib import Path

__all__ = [
    "GaitlabError",
    "CaptureReadError",
    "ModelReadError",
    "ParameterError",
    "check_number",
    "ProjectError",
    "DuplicateImportError",
    "JobCancelled",
    "PhysicsError",
]


class GaitlabError(Exception):
    """Base class of every error gaitlab reports to its user."""


class CaptureReadError(GaitlabError):
    """A capture file cannot be read: the message names the file and the problem."""

    def __init__(self, path: str | Path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class ModelReadError(GaitlabError):
    """A model file (an OpenSim .osim) cannot be used: the message names the file and
    the problem (a missing body, an unsupported function, a malformed number...)."""

    def __init__(self, path: str | Path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class ParameterError(GaitlabError, ValueError):
    """A parameter has a value gaitlab cannot use; the message names both."""

    def __init__(self, name: str, value: object, expected: str):
        self.name = name
        self.value = value
        self.expected = expected
        super().__init__(f"invalid {name}={value!r}: expected {expected}")


def check_number(name: str, value: object, expected: str, *, low: float | None = None,
                 high: float | None = None, strict_low: bool = False) -> None:
    """Raise ``ParameterError(name, value, expected)`` unless ``value`` is a finite real
    number with ``low <= value <= high`` (``low < value`` with ``strict_low``; a bound
    left None is not checked)."""
    try:
        ok = isinstance(value, numbers.Real) and math.isfinite(value)
    except TypeError:
        ok = False
    if ok and low is not None:
        ok = value > low if strict_low else value >= low
    if ok and high is not None:
        ok = value <= high
    if not ok:
        raise ParameterError(name, value, expected)


class ProjectError(GaitlabError):
    """A project folder or its database is missing, locked or inconsistent."""


class DuplicateImportError(ProjectError):
    """The same file (by SHA-256) is already imported in the project."""

    def __init__(self, path: str | Path, existing_trial_id: int):
        self.path = str(path)
        self.existing_trial_id = existing_trial_id
        super().__init__(
            f"{self.path}: already imported (identical content) as trial {existing_trial_id}"
        )


class JobCancelled(GaitlabError):
    """A long job was cancelled by its user between two progress steps."""


class PhysicsError(GaitlabError):
    """A physics simulation diverged (NaN, a simulator warning, or the body fell): the
    message says what happened, when (simulated time, s) and with which settings."""

    def __init__(self, problem: str, time_s: float | None = None):
        self.problem = problem
        self.time_s = time_s
        when = "" if time_s is None else f" at t = {time_s:.3f} s"
        super().__init__(f"simulation stopped{when}: {problem}")
