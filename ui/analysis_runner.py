"""The one place the application starts the core's analysis of a stored trial.

:func:`analysis_job` is a job (a generator of :class:`gaitlab.jobs.Progress`) that the
analysis panel runs in a worker thread.  It is the core's
``gaitlab.analysis.analyze_trial(project, trial, settings)`` -- which analyses the
trial and stores the result with :meth:`~gaitlab.database.project.Project.store_analysis`
-- when the core provides it.  A core without it is driven the way ``gaitlab analyze``
is: :func:`gaitlab.analysis.analyze.analyze` writes its files into a temporary folder,
then the folder and the analysis' summary are stored; a cancelled job stores nothing.
"""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Any

from gaitlab.database.project import Project
from gaitlab.jobs import Job

__all__ = ["analysis_job", "settings_for_core", "static_trial_id", "stored_model_path",
           "STATIC_PREFIX"]

#: How the panel names a static trial of the project: ``trial:<id>``.
STATIC_PREFIX = "trial:"


def static_trial_id(value: Any, project: Project | None = None) -> int | None:
    """The project trial a ``static`` setting names: ``trial:<id>`` (the panel's), or a
    stored analysis' ``{"sha256": ...}`` (the core's key for a capture), else None."""
    if isinstance(value, str) and value.startswith(STATIC_PREFIX):
        try:
            return int(value[len(STATIC_PREFIX):])
        except ValueError:
            return None
    if isinstance(value, dict) and project is not None and value.get("sha256"):
        for t in project.trials():
            if t.source_sha256 == value["sha256"]:
                return t.id
    return None


def stored_model_path(value: Any) -> str | None:
    """The OpenSim model file an ``osim_model`` setting names (or the IK task set an
    ``ik_tasks`` one does): a path (the panel's), or a stored analysis' ``{"path": ...,
    "sha256": ...}`` (the core's key) -- None when that file is no longer there (the
    moment columns are then gaitlab's own; the markers weigh 1)."""
    if isinstance(value, dict):
        value = value.get("path")
    if isinstance(value, str | Path) and Path(value).is_file():
        return str(value)
    return None


def settings_for_core(settings: dict[str, Any], project: Project | None = None
                      ) -> dict[str, Any]:
    """The panel's settings as ``AnalysisSettings`` keywords (auto values left out, so
    the core applies its own defaults and reports them).

    A static trial of the project (``trial:<id>``) is handed over as its capture: the
    core then keys the analysis by the capture's content, wherever the project lives.
    """
    from gaitlab.analysis.analyze import AnalysisSettings

    names = {f.name for f in fields(AnalysisSettings)}
    out = {k: v for k, v in settings.items() if k in names and v is not None}
    sid = static_trial_id(out.get("static"), project)
    if sid is not None and project is not None:
        out["static"] = project.load_capture(sid)
    if "cutoff_hz" in settings and settings["cutoff_hz"] is None:
        out["cutoff_hz"] = None  # "no filter" is a choice, not "auto"
    if "plots" in names:
        out["plots"] = False  # the application draws its own (the PNGs take seconds)
    return out


def analysis_job(project: Project, trial_id: int, settings: dict[str, Any]) -> Job[Any]:
    """Analyse ``trial_id`` with ``settings`` and store the result in ``project``."""
    from gaitlab.analysis.analyze import AnalysisSettings
    from gaitlab.analysis.trial import analyze_trial

    kw = settings_for_core(settings, project)
    return (yield from analyze_trial(project, trial_id, AnalysisSettings(**kw)))
