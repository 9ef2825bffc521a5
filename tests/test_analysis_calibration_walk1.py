"""A subject calibrated beforehand (``settings.calibration``) against ``settings.static``.

subject01_walk1 with its static trial subject01_static and the measured ground
reactions: the analysis with a calibration made once must give exactly what the analysis
with the static trial gives -- every written file byte for byte (summary.json apart from
its timings), the same arrays -- and ``outputs="motion"`` must write the same motion and
generalized-force files, and only those.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gaitlab.analysis.analyze import AnalysisSettings, analyze
from gaitlab.analysis.calibration import calibrate
from gaitlab.errors import ParameterError
from gaitlab.io import read_capture
from gaitlab.jobs import run_job


def _paths(shared_data: Path) -> dict[str, Path]:
    d = shared_data / "opensim-gait2354"
    paths = {"walk": d / "subject01_walk1.trc", "static": d / "subject01_static.trc",
             "grf": d / "subject01_walk1_grf.mot", "xml": d / "subject01_walk1_grf.xml"}
    if not all(p.is_file() for p in paths.values()):
        pytest.skip("subject01 files not in the shared data")
    return paths


def _run(p: dict[str, Path], out: Path, **kw):
    settings = AnalysisSettings(out_dir=out, grf=p["grf"], external_loads=p["xml"],
                                plots=False, **kw)
    return run_job(analyze(p["walk"], settings))


def _summary(path: Path) -> dict:
    doc = json.loads(path.read_text())
    doc.pop("timings_s", None)
    doc.get("settings", {}).pop("out_dir", None)  # a setting of its own per run
    return doc


@pytest.fixture(scope="module")
def runs(shared_data, tmp_path_factory):
    p = _paths(shared_data)
    tmp = tmp_path_factory.mktemp("calibration")
    ref = _run(p, tmp / "static", static=p["static"])
    labels = read_capture(p["walk"]).markers.labels
    cal = calibrate(p["static"], trial_labels=labels)
    with_cal = _run(p, tmp / "calibrated", calibration=cal)
    again = _run(p, tmp / "calibrated_again", calibration=cal)
    motion = _run(p, tmp / "motion", calibration=cal, outputs="motion")
    return p, tmp, cal, ref, with_cal, again, motion


def test_calibrated_analysis_writes_the_same_files(runs):
    _, tmp, _, ref, with_cal, again, _ = runs
    assert sorted(ref.files) == sorted(with_cal.files) == sorted(again.files)
    for name in ref.files:
        a, b, c = (tmp / d / name for d in ("static", "calibrated", "calibrated_again"))
        if name == "summary.json":
            assert _summary(a) == _summary(b) == _summary(c)
        elif name == "model.json":
            # the output folder is a setting: the rest is the same record
            da, db = (json.loads(x.read_text()) for x in (a, b))
            da["settings"].pop("out_dir"), db["settings"].pop("out_dir")
            assert da == db
        else:
            assert a.read_bytes() == b.read_bytes() == c.read_bytes(), name


def test_calibrated_analysis_gives_the_same_arrays(runs):
    _, _, _, ref, with_cal, _, _ = runs
    assert ref.model["input"]["static"] == with_cal.model["input"]["static"]
    for field in ("coordinates", "velocities", "accelerations", "segment_rotation",
                  "segment_com_acceleration", "segment_angular_acceleration"):
        a, b = getattr(ref, field), getattr(with_cal, field)
        assert a.keys() == b.keys()
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=f"{field} {k}")
    np.testing.assert_array_equal(ref.angles.q, with_cal.angles.q)
    for k in ref.dynamics.generalized:
        np.testing.assert_array_equal(ref.dynamics.generalized[k],
                                      with_cal.dynamics.generalized[k])
        np.testing.assert_array_equal(ref.dynamics.generalized_measured[k],
                                      with_cal.dynamics.generalized_measured[k])
    assert [s.to_dict() for s in ref.body.segments] == \
        [s.to_dict() for s in with_cal.body.segments]


def test_motion_outputs_are_the_opensim_files_only(runs):
    _, tmp, _, ref, _, _, motion = runs
    names = {"joint_angles.mot", "inverse_dynamics.sto", "inverse_dynamics_measured.sto"}
    assert set(motion.files) == names
    assert sorted(p.name for p in (tmp / "motion").iterdir()) == sorted(names)
    for name in names:
        assert (tmp / "motion" / name).read_bytes() == (tmp / "static" / name).read_bytes()
    assert motion.other_angles is None
    assert motion.model["structure_comparison"] is None
    assert motion.summary == {}


def test_calibration_for_other_settings_is_redone(runs, tmp_path):
    p, tmp, _, ref, _, _, _ = runs
    # calibrated unfiltered, analysed with the default 6 Hz filter: calibrated again from
    # the kept static markers, so the same result as with the static trial
    cal = calibrate(p["static"], AnalysisSettings(cutoff_hz=None),
                    trial_labels=read_capture(p["walk"]).markers.labels)
    res = _run(p, tmp_path / "redone", calibration=cal)
    for name in ("joint_angles.mot", "inverse_dynamics.sto"):
        assert (tmp_path / "redone" / name).read_bytes() == \
            (tmp / "static" / name).read_bytes()
    np.testing.assert_array_equal(res.angles.q, ref.angles.q)


def test_static_and_calibration_together_are_refused(runs):
    p, _, cal, *_ = runs
    with pytest.raises(ParameterError):
        AnalysisSettings(static=p["static"], calibration=cal).validate()
    with pytest.raises(ParameterError):
        AnalysisSettings(outputs="everything").validate()


def test_motion_record_is_the_full_record_built_when_read(runs):
    _, _, cal, _, with_cal, _, motion = runs
    # outputs="motion" does not write model.json: its record is assembled when read,
    # the same as the full analysis' but for what only the report computes
    assert not isinstance(motion.model, dict)
    lazy = dict(motion.model)
    full = dict(with_cal.model)
    assert lazy.pop("structure_comparison") is None
    assert full.pop("structure_comparison") is not None
    ls, fs = lazy.pop("settings"), full.pop("settings")
    assert ls.pop("outputs") == "motion" and "outputs" not in fs
    ls.pop("out_dir"), fs.pop("out_dir")
    assert ls == fs
    assert lazy.keys() == full.keys()
    assert lazy["assumptions"] == full["assumptions"]
    assert lazy["skeleton"] == full["skeleton"] and lazy["segments"] == full["segments"]
    assert lazy["reconstruction_error_cm"] == full["reconstruction_error_cm"]
    # the subject is resolved once per calibration and set of givens
    from gaitlab.model.body_model import resolve_subject

    givens = dict(gender=None, height_m=None, mass_kg=None, file_height_m=None,
                  file_mass_kg=None)
    assert cal.subject(**givens) is cal.subject(**givens)
    assert cal.subject(**givens) == resolve_subject(cal.limb_lengths, **givens)
    assert cal.subject(**givens).stature_m == motion.body.subject.stature_m


def test_coordinate_derivatives_are_made_when_read(runs):
    from gaitlab.kinematics import derivatives

    _, _, _, ref, _, _, motion = runs
    for res in (ref, motion):
        assert not isinstance(res.velocities, dict)
        assert res.velocities.keys() == res.coordinates.keys()
        for k, x in res.coordinates.items():
            v = derivatives.derivative(np.asarray(x, float), res.rate_hz)
            np.testing.assert_array_equal(res.velocities[k], v)
            np.testing.assert_array_equal(res.accelerations[k],
                                          derivatives.derivative(v, res.rate_hz))
