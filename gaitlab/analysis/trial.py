"""Analyse a trial of a project and keep the result in the project's analysis cache.

:func:`analyze_trial` is the job the desktop app and later commands run: it loads the
trial's capture from the project (its stored arrays already hold the plates, and the
force sets of a GRF file imported with it), runs :func:`gaitlab.analysis.analyze.analyze`
into a scratch folder, and stores the files and a small summary with
:meth:`Project.store_analysis`, keyed by the settings (and gaitlab's version, so that a
new version never reuses an old result).  An analysis already stored with the same key
is returned as it is, unless ``force``.
"""

from __future__ import annotations

import tempfile
import time as time_module
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from gaitlab import __version__
from gaitlab.analysis.analyze import AnalysisResult, AnalysisSettings, analyze
from gaitlab.capture.model import Capture
from gaitlab.database.project import AnalysisRecord, Project
from gaitlab.database.records import TrialRecord
from gaitlab.errors import ParameterError
from gaitlab.jobs import Job, Progress

__all__ = ["TrialAnalysis", "analysis_key", "analyze_trial"]


@dataclass(frozen=True, eq=False)
class TrialAnalysis:
    """A trial's stored analysis: the record, and the result when it was just computed.

    cached: True when the record was found in the project and nothing was computed
    (``result`` is then None: the files are in ``record.result_dir``).
    """

    record: AnalysisRecord
    result: AnalysisResult | None
    cached: bool


def analysis_key(settings: AnalysisSettings) -> dict[str, Any]:
    """The JSON settings an analysis is stored under (no output folder; the version)."""
    d = replace(settings, out_dir=None).to_dict()
    if isinstance(settings.static, Capture):
        d["static"] = {"sha256": settings.static.metadata.sha256}
    if settings.osim_model is not None and settings.dynamics:
        from gaitlab.model.opensim_model import read_osim

        # the model by content too: an edited model is another analysis
        d["osim_model"] = {"path": str(settings.osim_model),
                           "sha256": read_osim(settings.osim_model).sha256}
        if settings.ik_tasks is not None:  # the task set by content too (and its file's)
            from gaitlab.model.opensim_tasks import read_ik_tasks

            d["ik_tasks"] = {"path": str(settings.ik_tasks),
                             "sha256": read_ik_tasks(settings.ik_tasks).sha256}
    d.pop("out_dir", None)
    d["gaitlab_version"] = __version__
    return d


def _small_summary(result: AnalysisResult) -> dict[str, Any]:
    """The numbers a project listing shows (the full summary is in summary.json)."""
    s = result.summary or {}
    out: dict[str, Any] = {
        "mass_kg": s.get("mass", {}).get("kg", result.body.mass_kg),
        "mass_source": s.get("mass", {}).get("source", result.body.subject.mass_source),
        "frames": int(len(result.time)),
        "phases": (s.get("phases") or {}).get("shares"),
        "timings_s": result.timings_s,
    }
    grf = s.get("grf_vs_measured")
    if grf:
        out["grf_rmse_n_per_kg"] = {
            side: {k: v["rmse_n_per_kg"] for k, v in (c.get("components") or {}).items()}
            for side, c in grf["per_foot"].items()}
    return out


def analyze_trial(project: Project, trial: int | str | TrialRecord,
                  settings: AnalysisSettings | None = None, *, force: bool = False
                  ) -> Job[TrialAnalysis]:
    """Analyse ``trial`` of ``project`` with ``settings`` and store it (see the module).

    A generator of :class:`~gaitlab.jobs.Progress` returning a :class:`TrialAnalysis`.
    ``settings.out_dir`` is ignored (the project keeps the files); ``settings.grf`` may
    not be given (the trial's plates are the ones imported with it).
    """
    settings = settings or AnalysisSettings()
    if settings.grf is not None or settings.external_loads is not None:
        raise ParameterError("grf", str(settings.grf), "no GRF file: a project trial "
                             "holds the force sets imported with it")
    rec = project.trial(trial)
    key = analysis_key(settings)
    if not force:
        found = project.find_analysis(rec, key)
        if found is not None and found.status == "complete":
            yield Progress(1.0, "found in the project")
            return TrialAnalysis(found, None, True)
    yield Progress(0.0, f"loading {rec.name}")
    clock = time_module.perf_counter()
    capture = project.load_capture(rec)
    read_s = time_module.perf_counter() - clock
    with tempfile.TemporaryDirectory(prefix="gaitlab-analysis-") as tmp:
        job = analyze(capture, replace(settings, out_dir=Path(tmp)), read_s=read_s)
        result = None
        try:
            while True:
                step = next(job)
                yield Progress(0.02 + 0.9 * step.fraction, step.message)
        except StopIteration as stop:
            result = stop.value
        yield Progress(0.95, "storing the result in the project")
        record = project.store_analysis(rec, key, tmp, _small_summary(result))
    result = replace(result, files={name: str(record.result_dir / Path(p).name)
                                    for name, p in result.files.items()})
    yield Progress(1.0, "done")
    return TrialAnalysis(record, result, False)
