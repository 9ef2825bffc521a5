"""The analysis panel's OpenSim model setting, in a real window (pytest-qt, Xvfb).

subject01_walk1 and its static trial are imported into a fresh project and the walk is
analysed by the application's runner with the subject's scaled OpenSim model: the stored
analysis names the model by content, the torque plot holds the stored file's moments in
the model's joint definitions (which differ from gaitlab's own), and reopening the trial
shows the model again.  A model gaitlab cannot read fails the analysis with a message
naming the file, in the panel, and nothing is stored.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gaitlab.database.importer import import_files
from gaitlab.database.project import Project
from gaitlab.io.mot_reader import read_opensim_motion
from gaitlab.jobs import run_job

pytestmark = pytest.mark.gui

WALK = "opensim-gait2354/subject01_walk1.trc"
STATIC = "opensim-gait2354/subject01_static.trc"
MODEL = "opensim-gait2354/subject01_simbody.osim"


@pytest.fixture
def walk_project(shared_data, tmp_path) -> Path:
    root = tmp_path / "project"
    with Project.create(root) as p:
        results = run_job(import_files(p, [shared_data / WALK, shared_data / STATIC]))
    assert all(r.ok for r in results), [r.message for r in results]
    return root


def _static(window) -> str:
    (t,) = [t for t in window.project.trials() if t.name == "subject01_static"]
    return f"trial:{t.id}"  # the panel's name of a project trial (the medial markers)


def _knee_curve(window, side: str) -> np.ndarray:
    (knee,) = [c for c in window.plots.curves
               if c.plot == "torques" and f"knee flexion {side}" in c.name]
    return np.asarray(knee.item.getData())


def test_an_analysis_in_the_models_joint_definitions(window, walk_project, shared_data,
                                                     qtbot):
    window.open_project(walk_project)
    view = window.open_trial("subject01_walk1")
    panel = window.analysis
    assert panel.osim_model.currentData() is None and panel.osim_browse.isEnabled()
    model = str(shared_data / MODEL)
    panel.set_settings(osim_model=model, static=_static(window))
    assert panel.osim_model.currentData() == model
    assert panel.osim_model.currentText() == "subject01_simbody.osim"  # the path: tooltip
    worker = window.analyse()
    qtbot.waitUntil(lambda: not worker.is_running, timeout=60_000)
    assert any("OpenSim model" in m for _f, m in panel.progress_log)
    (rec,) = window.project.analyses(view.trial_id)
    assert rec.status == "complete", panel.status.text()
    stored = rec.settings["osim_model"]
    assert stored["path"] == model and len(stored["sha256"]) == 64
    # the moments are the model's: recorded, and different from gaitlab's own knee
    record = json.loads((rec.result_dir / "model.json").read_text())["osim_model"]
    assert "knee_angle_r_moment" in record["columns"]
    ids = read_opensim_motion(rec.result_dir / "inverse_dynamics.sto")
    x, y = _knee_curve(window, "R")
    idx = np.searchsorted(x, ids.time)
    np.testing.assert_allclose(y[idx], ids["knee_angle_r_moment"])
    # the skeleton is rebuilt from the stored settings (the model named by content)
    assert window.wait_for_background(30_000)
    assert window.view.overlay.has_skeleton
    # reopened, the trial shows the settings of its latest analysis: the model's path
    window.open_project(walk_project)
    view = window.open_trial("subject01_walk1")
    panel = window.analysis
    assert panel.osim_model.currentData() == model
    # a second analysis without the model: other knee moments, both stored
    panel.set_settings(osim_model=None)
    worker = window.analyse()
    qtbot.waitUntil(lambda: not worker.is_running, timeout=60_000)
    recs = window.project.analyses(view.trial_id)
    assert len(recs) == 2
    own = next(r for r in recs if "osim_model" not in r.settings)
    own_ids = read_opensim_motion(own.result_dir / "inverse_dynamics.sto")
    diff = own_ids["knee_angle_r_moment"] - ids["knee_angle_r_moment"]
    assert float(np.sqrt(np.mean(diff ** 2))) > 1.0  # N·m: the two knee definitions


def test_an_unreadable_model_fails_in_the_panel_naming_the_file(window, walk_project,
                                                                 tmp_path, qtbot):
    bad = tmp_path / "broken.osim"
    bad.write_text("<OpenSimDocument Version='40000'><Model name='x'><BodySet>"
                   "</Model></OpenSimDocument>")
    window.open_project(walk_project)
    view = window.open_trial("subject01_walk1")
    panel = window.analysis
    panel.set_settings(osim_model=str(bad), static=_static(window))
    worker = window.analyse()
    qtbot.waitUntil(lambda: not worker.is_running, timeout=30_000)
    assert "failed" in panel.status.text() and "broken.osim" in panel.status.text()
    assert "Traceback" not in panel.status.text()
    assert window.project.analyses(view.trial_id) == []
    assert panel.run_button.isEnabled()


def test_an_ik_task_set_next_to_the_model(window, walk_project, shared_data, tmp_path,
                                          qtbot):
    """The "IK task set" row: a task set chosen with the model weighs its inverse
    kinematics; the stored analysis names it by content (its key: another analysis than
    the model's alone), and reopening the trial shows it again.  Without a model it is
    not handed over (a task set weighs nothing then)."""
    tasks = tmp_path / "subject01_Setup_IK.xml"
    tasks.write_text("<OpenSimDocument><InverseKinematicsTool><IKTaskSet><objects>"
                     + "".join(f"<IKMarkerTask name='{k}'><apply>true</apply><weight>10"
                               "</weight></IKMarkerTask>"
                               for k in ("R.ASIS", "L.ASIS", "V.Sacral"))
                     + "</objects></IKTaskSet></InverseKinematicsTool></OpenSimDocument>")
    window.open_project(walk_project)
    view = window.open_trial("subject01_walk1")
    panel = window.analysis
    assert panel.ik_tasks.currentData() is None and panel.ik_browse.isEnabled()
    panel.set_settings(ik_tasks=str(tasks))
    assert panel.settings()["ik_tasks"] is None  # no model chosen
    model = str(shared_data / MODEL)
    panel.set_settings(osim_model=model, static=_static(window))
    assert panel.settings()["ik_tasks"] == str(tasks)
    assert panel.ik_tasks.currentText() == "subject01_Setup_IK.xml"
    worker = window.analyse()
    qtbot.waitUntil(lambda: not worker.is_running, timeout=60_000)
    (rec,) = window.project.analyses(view.trial_id)
    assert rec.status == "complete", panel.status.text()
    stored = rec.settings["ik_tasks"]
    assert stored["path"] == str(tasks) and len(stored["sha256"]) == 64
    ik = json.loads((rec.result_dir / "model.json").read_text())["osim_model"][
        "inverse_kinematics"]
    assert ik["ik_tasks"]["markers"] == {"R.ASIS": 10.0, "L.ASIS": 10.0, "V.Sacral": 10.0}
    assert (rec.result_dir / "model_ik.mot").is_file()
    window.open_project(walk_project)
    window.open_trial("subject01_walk1")
    assert window.analysis.ik_tasks.currentData() == str(tasks)
    assert window.analysis.osim_model.currentData() == model
