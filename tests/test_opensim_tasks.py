"""OpenSim IK task sets (gaitlab.model.opensim_tasks) weighing the OpenSim model's inverse
kinematics (``gaitlab analyze --osim MODEL --ik-tasks FILE.xml``), on subject01's scaled
gait2354 model and walk.

The task set written here is a gait2354-style one: the pelvis markers ten times as
heavy as the others (what subject01's shipped IK solution suggests, see
tests/test_opensim_ik.py::test_marker_weights), the head marker left out, the right
subtalar angle held at its default by a coordinate task.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from gaitlab.analysis.analyze import (
    AnalysisSettings,
    analyze,
    canonical_markers,
    prepare_markers,
)
from gaitlab.errors import ModelReadError, ParameterError
from gaitlab.io import read_capture
from gaitlab.io.mot_reader import read_opensim_motion
from gaitlab.jobs import run_job
from gaitlab.model.opensim_ik import pose_model
from gaitlab.model.opensim_model import read_osim
from gaitlab.model.opensim_tasks import CoordinateTask, read_ik_tasks

TASKS = """<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="40000">
  <InverseKinematicsTool name="subject01_walk1">
    <model_file>subject01_simbody.osim</model_file>
    <!--Markers and coordinates to be considered (tasks) and their weightings.-->
    <IKTaskSet name="gait2354_IK">
      <objects>
        <IKMarkerTask name="R.ASIS"><apply>true</apply><weight>10</weight></IKMarkerTask>
        <IKMarkerTask name="L.ASIS"><apply>true</apply><weight>10</weight></IKMarkerTask>
        <IKMarkerTask name="V.Sacral"><apply>true</apply><weight>10</weight></IKMarkerTask>
        <IKMarkerTask name="Sternum"><apply>true</apply><weight>1</weight></IKMarkerTask>
        <IKMarkerTask name="Top.Head"><apply>false</apply><weight>1</weight></IKMarkerTask>
        <IKCoordinateTask name="subtalar_angle_r">
          <apply>true</apply><weight>1000</weight><value_type>default_value</value_type>
        </IKCoordinateTask>
        <IKCoordinateTask name="pelvis_tilt">
          <apply>false</apply><weight>1</weight><value_type>from_file</value_type>
        </IKCoordinateTask>
      </objects>
    </IKTaskSet>
  </InverseKinematicsTool>
</OpenSimDocument>
"""


def _folder(shared_data: Path) -> Path:
    return shared_data / "opensim-gait2354"


@pytest.fixture(scope="module")
def data(shared_data):
    f = _folder(shared_data)
    model = read_osim(f / "subject01_simbody.osim")
    raw = canonical_markers(read_capture(f / "subject01_walk1.trc"))
    markers, _, _ = prepare_markers(raw, set(model.markers), 0.1, 6.0)
    return model, markers, read_opensim_motion(f / "subject01_walk1_ik.mot")


@pytest.fixture(scope="module")
def tasks_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("tasks") / "subject01_Setup_IK.xml"
    path.write_text(TASKS)
    return path


def test_reads_a_setup_file_and_a_task_set_file(tasks_file, tmp_path, data):
    """A setup file's IKTaskSet; the same tasks in a task-set file of their own, named
    by a setup's <IKTaskSet file=...>."""
    model = data[0]
    tasks = read_ik_tasks(tasks_file).check(model)
    assert tasks.markers == {"R.ASIS": 10.0, "L.ASIS": 10.0, "V.Sacral": 10.0,
                             "Sternum": 1.0, "Top.Head": 0.0}
    assert tasks.coordinates == {"subtalar_angle_r": CoordinateTask(1000.0, None)}
    assert tasks.targets(model) == {"subtalar_angle_r": (1000.0, 0.0)}
    assert len(tasks.sha256) == 64
    body = TASKS.split("<IKTaskSet")[1].split("</IKTaskSet>")[0]
    (tmp_path / "tasks.xml").write_text(f"<OpenSimDocument><IKTaskSet{body}</IKTaskSet>"
                                        "</OpenSimDocument>")
    (tmp_path / "setup.xml").write_text("<OpenSimDocument><InverseKinematicsTool>"
                                        "<IKTaskSet file='tasks.xml'/>"
                                        "</InverseKinematicsTool></OpenSimDocument>")
    other = read_ik_tasks(tmp_path / "setup.xml")
    assert other.markers == tasks.markers and other.coordinates == tasks.coordinates
    assert other.sha256 != read_ik_tasks(tmp_path / "tasks.xml").sha256  # both files
    manual = tmp_path / "manual.xml"
    manual.write_text("<IKTaskSet><objects><IKCoordinateTask name='knee_angle_l'>"
                      "<weight>5</weight><value_type>manual_value</value_type>"
                      "<value>-0.5</value></IKCoordinateTask></objects></IKTaskSet>")
    assert read_ik_tasks(manual).targets(model) == {"knee_angle_l": (5.0, -0.5)}


@pytest.mark.parametrize("body, problem", [
    ("<IKCoordinateTask name='knee_angle_r'><apply>true</apply><weight>1</weight>"
     "<value_type>from_file</value_type></IKCoordinateTask>",
     "IKCoordinateTask 'knee_angle_r': value_type from_file (targets from a coordinates "
     "file) is not supported"),
    ("<IKMarkerTask name='R.Heel'><weight>heavy</weight></IKMarkerTask>",
     "IKMarkerTask 'R.Heel': <weight> 'heavy' is not a weight >= 0"),
    ("<IKMarkerTask name='R.Heel'><weight>-2</weight></IKMarkerTask>",
     "IKMarkerTask 'R.Heel': <weight> '-2' is not a weight >= 0"),
    ("<IKMarkerTask name='R.Heel'><apply>maybe</apply></IKMarkerTask>",
     "IKMarkerTask 'R.Heel': <apply> 'maybe' is not true or false"),
    ("<IKCoordinateTask name='knee_angle_r'><value_type>spline</value_type>"
     "</IKCoordinateTask>", "IKCoordinateTask 'knee_angle_r': <value_type> 'spline'"),
    ("<IKCoordinateTask name='knee_angle_r'><value_type>manual_value</value_type>"
     "<value>n/a</value></IKCoordinateTask>",
     "IKCoordinateTask 'knee_angle_r': <value> 'n/a' is not a number"),
    ("<IKJointTask name='hip_r'/>", "<IKJointTask name='hip_r'> in the IKTaskSet"),
])
def test_a_task_it_cannot_use_is_refused_naming_the_file_and_the_task(tmp_path, body,
                                                                      problem):
    path = tmp_path / "tasks.xml"
    path.write_text(f"<OpenSimDocument><IKTaskSet><objects>{body}</objects></IKTaskSet>"
                    "</OpenSimDocument>")
    with pytest.raises(ModelReadError) as info:
        read_ik_tasks(path)
    assert str(info.value).startswith(f"{path}: {problem}")


def test_a_file_that_is_no_task_set_is_refused(tmp_path, data):
    model = data[0]
    for text, problem in (("<OpenSimDocument><Model/></OpenSimDocument>",
                           "no <IKTaskSet> (an OpenSim IK setup or IK task set file"),
                          ("<IKTaskSet><objects>", "not valid XML"),
                          ("<IKTaskSet file='gone.xml'/>",
                           "<IKTaskSet file='gone.xml'>: no such file")):
        path = tmp_path / "bad.xml"
        path.write_text(text)
        with pytest.raises(ModelReadError, match="^" + re.escape(f"{path}: {problem}")):
            read_ik_tasks(path)
    # against the model: a coordinate it lacks, or its root joint's (moved freely)
    for name, problem in (("knee_flexion_r", "no such coordinate in subject01_simbody.osim"),
                          ("pelvis_list", "a coordinate of the root joint")):
        path.write_text(f"<IKTaskSet><objects><IKCoordinateTask name='{name}'><weight>1"
                        "</weight></IKCoordinateTask></objects></IKTaskSet>")
        with pytest.raises(ModelReadError, match=f"IKCoordinateTask '{name}': {problem}"):
            read_ik_tasks(path).check(model)


def test_weights_in_the_inverse_kinematics(data):
    """A heavily weighted marker comes closer (the others further); a coordinate task
    holds its coordinate at the target, one that moves no marker (the toes) goes there.
    Reached: R.Acromium 64.7 -> 2.4 mm on average at weight 100 (the trunk turned to
    it), the RMS of all 19.4 -> 29.4 mm; subtalar_angle_l within 4e-5 degrees of 0.1 rad
    at weight 1e4 (without the task up to 0.34 rad from it)."""
    model, markers, _ = data
    plain = pose_model(model, markers)
    heavy = pose_model(model, markers, weights={"R.Acromium": 100.0},
                       coordinate_tasks={"subtalar_angle_l": (1e4, 0.1),
                                         "mtp_angle_r": (1.0, -0.2)})
    k = plain.markers.index("R.Acromium")
    before, after = np.nanmean(plain.errors_m[:, k]), np.nanmean(heavy.errors_m[:, k])
    assert 0.060 < before < 0.070 and 0.001 < after < 0.004
    assert 0.027 < np.nanmean(heavy.rms_m) < 0.032 and np.nanmean(plain.rms_m) < 0.02
    assert np.abs(heavy.coordinates["subtalar_angle_l"] - 0.1).max() < 1e-5
    assert np.abs(plain.coordinates["subtalar_angle_l"] - 0.1).max() > 0.3
    np.testing.assert_array_equal(heavy.coordinates["mtp_angle_r"], -0.2)
    assert heavy.solved == plain.solved
    with pytest.raises(ParameterError, match="coordinate task"):
        pose_model(model, markers, coordinate_tasks={"pelvis_tilt": (1.0, 0.0)})
    with pytest.raises(ParameterError, match="weight of coordinate task knee_angle_r"):
        pose_model(model, markers, coordinate_tasks={"knee_angle_r": (-1.0, 0.0)})


def _run(shared_data, out: Path, tasks: Path | None):
    f = _folder(shared_data)
    return run_job(analyze(f / "subject01_walk1.trc", AnalysisSettings(
        out_dir=out, static=f / "subject01_static.trc", plots=False,
        osim_model=f / "subject01_simbody.osim", ik_tasks=tasks)))


def test_the_analysis_with_a_task_set(shared_data, tasks_file, tmp_path, data):
    """``analyze`` with ``ik_tasks``: the model's IK comes to OpenSim's (pelvis tilt 7.7
    -> 0.46 degrees RMS, hip flexion 8.8 / 8.5 -> 0.74 / 0.63, knee 1.95 / 1.50 -> 0.99 /
    1.36, lumbar extension 9.3 -> 0.55), the model's joint moments change with it;
    gaitlab's own angles (joint_angles.mot) do not.  The record names the task set by
    content, and so does the key the project stores the analysis under."""
    from gaitlab.analysis.trial import analysis_key

    ref = data[2]
    plain = _run(shared_data, tmp_path / "plain", None)
    weighed = _run(shared_data, tmp_path / "tasks", tasks_file)

    def rms(out, c):
        got = read_opensim_motion(out / "model_ik.mot")
        w = (got.time >= 0.4 - 1e-9) & (got.time <= 1.6 + 1e-9)
        d = got[c][w] - np.interp(got.time[w], ref.time, ref[c])
        return float(np.sqrt(np.mean(d ** 2)))

    for c, lo, hi in (("pelvis_tilt", 0.3, 0.7), ("hip_flexion_r", 0.5, 1.0),
                      ("hip_flexion_l", 0.4, 0.9), ("knee_angle_r", 0.7, 1.3),
                      ("lumbar_extension", 0.3, 0.8)):
        assert lo < rms(tmp_path / "tasks", c) < hi, c
        assert rms(tmp_path / "plain", c) > 1.5 * hi, c
    sub = read_opensim_motion(tmp_path / "tasks" / "model_ik.mot")["subtalar_angle_r"]
    assert np.abs(sub).max() < 0.3  # held at its default, 0 (degrees here)
    assert ((tmp_path / "plain" / "joint_angles.mot").read_bytes()
            == (tmp_path / "tasks" / "joint_angles.mot").read_bytes())
    a = read_opensim_motion(tmp_path / "plain" / "inverse_dynamics.sto")
    b = read_opensim_motion(tmp_path / "tasks" / "inverse_dynamics.sto")
    assert not np.allclose(a["hip_flexion_r_moment"], b["hip_flexion_r_moment"], atol=0.5)
    np.testing.assert_array_equal(a["lumbar_extension_moment"], b["lumbar_extension_moment"])
    record = weighed.model["osim_model"]["inverse_kinematics"]
    assert record["ik_tasks"]["path"] == str(tasks_file)
    assert record["ik_tasks"]["markers"]["R.ASIS"] == 10.0
    assert "Top.Head" not in record["markers"] and len(record["markers"]) == 30
    assert "ik_tasks" not in plain.model["osim_model"]["inverse_kinematics"]
    assert "ik_tasks" not in plain.model["settings"]
    summary = json.loads((tmp_path / "tasks" / "summary.json").read_text())
    assert summary["osim_model"] == weighed.model["osim_model"]
    assert any("weighed by the IK task set subject01_Setup_IK.xml: 3 marker weights "
               "other than 1, 1 markers left out, 1 coordinate tasks" in n
               for n in weighed.model["assumptions"])
    key = analysis_key(weighed.settings)
    assert key["ik_tasks"] == {"path": str(tasks_file),
                               "sha256": read_ik_tasks(tasks_file).sha256}
    assert "ik_tasks" not in analysis_key(plain.settings)
    with pytest.raises(ParameterError, match="ik_tasks"):
        AnalysisSettings(ik_tasks=tasks_file).validate()  # without a model
