"""Reading an analysis stored in the project back into an overlay for the views.

A stored analysis (:class:`gaitlab.database.project.AnalysisRecord`) is a folder of the
files ``gaitlab analyze`` writes (:mod:`gaitlab.analysis.outputs`) and a summary:

* ``support.csv`` -- ``time_s,right_contact,left_contact,phase``;
* ``grf_estimated.mot`` -- per foot ``ground_force_<s>_v{x,y,z}`` (N) at
  ``ground_force_<s>_p{x,y,z}`` (m), in the capture's own lab axes (turned here to the
  canonical axes the views draw in, with the capture's
  :class:`~gaitlab.capture.model.LabFrame`);
* ``inverse_dynamics.sto`` / ``inverse_dynamics_measured.sto`` -- generalized forces
  ``<coordinate>_moment`` (N·m) from the estimated and from the measured GRF;
* ``joint_angles.mot`` -- the joint angles (degrees);
* the summary (``summary.json``, also kept in the index) -- the statistics tables.

Nothing is computed here: the files are read with the core's readers
(:func:`gaitlab.io.mot_reader.read_opensim_motion`) and put in the views' axes.  The
skeleton is not among the files; :func:`kinematics_settings` gives the settings with
which the core's kinematics (:func:`gaitlab.analysis.analyze.analyze`, dynamics off)
rebuild it, which the main window runs in the background.
"""

from __future__ import annotations

import csv
import json
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from gaitlab.capture.model import LabFrame
from gaitlab.database.records import AnalysisRecord
from gaitlab.errors import CaptureReadError, GaitlabError

from .analysis_overlay import AnalysisOverlay, EstimatedGrf, JointCurves, reindex
from .analysis_tables import tables_from_summary

__all__ = [
    "RESULT_FILES",
    "load_stored_analysis",
    "latest_complete",
    "kinematics_settings",
    "reindex",
    "describe",
]

#: The files a stored analysis is read from (any may be missing).
RESULT_FILES = ("support.csv", "grf_estimated.mot", "inverse_dynamics.sto",
                "inverse_dynamics_measured.sto", "joint_angles.mot", "summary.json")

_SIDES = (("right", "r"), ("left", "l"))


def latest_complete(records: list[AnalysisRecord]) -> AnalysisRecord | None:
    """The newest complete analysis of a list (``Project.analyses`` order: oldest first)."""
    done = [a for a in records if a.status == "complete"]
    return max(done, key=lambda a: (a.created_at, a.id)) if done else None


def describe(rec: AnalysisRecord) -> str:
    """One line naming a stored analysis: when, structure, split."""
    s = rec.settings
    bits = [rec.created_at.replace("T", " ")[:16]]
    if s.get("dof"):
        bits.append(f"{s['dof']} dofs")
    if s.get("distribution"):
        bits.append(str(s["distribution"]).replace("_", " "))
    return "analysis of " + ", ".join(bits)


def _read_support(path: Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return np.zeros(0), {}
    try:
        t = np.array([float(r["time_s"]) for r in rows])
        contact = {side: np.array([r[f"{side}_contact"].strip() in ("1", "true", "True")
                                   for r in rows]) for side, _s in _SIDES}
    except (KeyError, ValueError) as e:
        raise CaptureReadError(str(path), f"not a support table ({e})") from None
    return t, contact


def _read_table(path: Path):
    # imported on first use: the reader's compiled parser loads numba (~0.35 s), which
    # the window's start-up need not wait for
    from gaitlab.io.mot_reader import read_opensim_motion

    return read_opensim_motion(path)


def _joint_curves(path: Path, title: str, unit: str, suffix: str) -> tuple[
        np.ndarray, JointCurves]:
    table = _read_table(path)
    values: dict[str, np.ndarray] = {}
    for c in table.columns:
        if c == "time" or not c.endswith(suffix):
            continue
        coord = c[: len(c) - len(suffix)] if suffix else c
        if coord.startswith("pelvis_"):
            continue  # the root's residuals and the pelvis pose: not a joint
        values[coord] = np.asarray(table[c], dtype=float)
    return np.asarray(table.time, dtype=float), JointCurves(title, unit, values)


def _estimated_grf(path: Path, lab: LabFrame) -> tuple[np.ndarray, tuple[EstimatedGrf, ...]]:
    table = _read_table(path)
    out = []
    for side, s in _SIDES:
        try:
            f = np.column_stack([table[f"ground_force_{s}_v{a}"] for a in "xyz"])
            p = np.column_stack([table[f"ground_force_{s}_p{a}"] for a in "xyz"])
        except KeyError:
            continue
        f, p = lab.to_canonical(f), lab.to_canonical(p)
        off = ~(np.abs(f).sum(axis=1) > 0)  # the file holds the point of an unloaded foot
        p[off] = np.nan
        out.append(EstimatedGrf(side, f, p))
    return np.asarray(table.time, dtype=float), tuple(out)


def _summary(rec: AnalysisRecord) -> dict[str, Any]:
    """The analysis' full summary (``summary.json``), else the index's short one."""
    if rec.result_dir is not None and (rec.result_dir / "summary.json").is_file():
        try:
            return json.loads((rec.result_dir / "summary.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            pass
    return dict(rec.summary or {})


def load_stored_analysis(rec: AnalysisRecord, lab: LabFrame | None) -> AnalysisOverlay:
    """The overlay of a stored analysis: its curves, support, estimated GRF and tables.

    The time base is that of the result files (the frames the analysis kept).  Raises
    :class:`~gaitlab.errors.GaitlabError` when the result folder is gone or a file is
    unreadable.
    """
    folder = rec.result_dir
    summary = _summary(rec)
    tables = tables_from_summary(summary)
    if folder is None or not folder.is_dir():
        if rec.result_dir is not None:
            raise GaitlabError(f"analysis {rec.id}: its result folder {folder} is missing")
        return AnalysisOverlay(time=np.zeros(0), tables=tables, description=describe(rec))

    def has(name: str) -> bool:
        return (folder / name).is_file()

    time: np.ndarray | None = None
    parts: dict[str, Any] = {}
    grids: list[tuple[str, np.ndarray]] = []
    if has("joint_angles.mot"):
        t, parts["angles"] = _joint_curves(folder / "joint_angles.mot", "Joint angles",
                                           "deg", "")
        grids.append(("angles", t))
    if has("inverse_dynamics.sto"):
        t, parts["torques"] = _joint_curves(folder / "inverse_dynamics.sto",
                                            "Joint torques", "N·m", "_moment")
        grids.append(("torques", t))
    if has("inverse_dynamics_measured.sto"):
        t, parts["torques_measured"] = _joint_curves(
            folder / "inverse_dynamics_measured.sto", "Joint torques", "N·m", "_moment")
        grids.append(("torques_measured", t))
    if has("grf_estimated.mot") and lab is not None:
        t, parts["estimated_grf"] = _estimated_grf(folder / "grf_estimated.mot", lab)
        grids.append(("estimated_grf", t))
    if has("support.csv"):
        t, parts["support"] = _read_support(folder / "support.csv")
        grids.append(("support", t))
    if grids:
        time = max((g for _k, g in grids), key=lambda g: g.size)
    else:
        time = np.zeros(0)
    # every part on the one time base (they share it when the analysis wrote them)
    for key, t in grids:
        if t.shape == time.shape and np.array_equal(t, time):
            continue
        part = parts[key]
        if isinstance(part, JointCurves):
            parts[key] = replace(part, values={c: reindex(v, t, time)
                                               for c, v in part.values.items()})
        elif key == "estimated_grf":
            parts[key] = tuple(EstimatedGrf(e.foot, reindex(e.force, t, time),
                                            reindex(e.cop, t, time)) for e in part)
        elif key == "support":
            parts[key] = {s: reindex(v, t, time, False) for s, v in part.items()}
    mass = None
    m = summary.get("mass") if isinstance(summary, dict) else None
    if isinstance(m, dict):
        mass = m.get("kg", m.get("mass_kg", m.get("value")))
    elif isinstance(m, int | float):
        mass = m
    return AnalysisOverlay(time=time, tables=tables, description=describe(rec),
                           mass_kg=float(mass) if isinstance(mass, int | float) else None,
                           **parts)


def kinematics_settings(rec: AnalysisRecord, project=None):
    """The :class:`~gaitlab.analysis.analyze.AnalysisSettings` that rebuild the skeleton
    of a stored analysis: its own settings with the dynamics, plots and output off.

    A static trial the analysis names by content (``{"sha256": ...}``) is found among
    ``project``'s trials; one that cannot be found is left out.
    """
    from gaitlab.analysis.analyze import AnalysisSettings

    from .analysis_runner import static_trial_id, stored_model_path

    names = {f.name for f in fields(AnalysisSettings)}
    kw = {k: v for k, v in rec.settings.items() if k in names}
    if isinstance(kw.get("static"), dict):
        sid = static_trial_id(kw["static"], project)
        kw["static"] = project.load_capture(sid) if sid is not None else None
    kw.update(out_dir=None)
    for k, v in (("dynamics", False), ("plots", False)):
        if k in names:
            kw[k] = v
    for k in ("static", "grf", "external_loads"):
        # a file that has moved since: the skeleton is rebuilt without it
        if isinstance(kw.get(k), str) and not Path(kw[k]).is_file():
            kw[k] = None
    for k in ("osim_model", "ik_tasks"):  # by content ({"path", "sha256"}): the path
        if k in kw:
            kw[k] = stored_model_path(kw[k])
    if kw.get("ik_tasks") and not kw.get("osim_model"):
        kw["ik_tasks"] = None
    if kw.get("external_loads") and not kw.get("grf"):
        kw["external_loads"] = None
    return AnalysisSettings(**kw)
