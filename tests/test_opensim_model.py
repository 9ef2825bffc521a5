"""The .osim reader on the scaled gait2354 model of subject01 (subject01_simbody.osim),
and its clear errors on broken models."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from gaitlab.analysis.analyze import AnalysisSettings
from gaitlab.errors import ModelReadError, ParameterError
from gaitlab.model.joint_centres import pelvis_frame
from gaitlab.model.opensim_model import (
    Constant,
    LinearFunction,
    MultiplierFunction,
    SimmSpline,
    read_osim,
)


@pytest.fixture(scope="module")
def osim(shared_data) -> Path:
    return shared_data / "opensim-gait2354" / "subject01_simbody.osim"


@pytest.fixture(scope="module")
def model(osim):
    return read_osim(osim)


def test_bodies_markers_joints(model):
    assert model.total_mass_kg == pytest.approx(72.6, abs=1e-6)  # the README's mass
    assert len(model.bodies) == 12 and model.bodies["torso"].mass_kg == pytest.approx(
        33.0684545650479)
    np.testing.assert_allclose(model.bodies["femur_r"].com, [0, -0.195031, 0])
    assert len(model.markers) == 39
    m = model.markers["R.Thigh.Front"]
    assert m.body == "femur_r"
    np.testing.assert_allclose(m.location, [0.107902, -0.281747, -0.00690114])
    assert set(model.body_markers("pelvis")) == {"R.ASIS", "L.ASIS", "V.Sacral"}
    assert list(model.joints) == ["ground_pelvis", "hip_r", "knee_r", "ankle_r",
                                  "subtalar_r", "mtp_r", "hip_l", "knee_l", "ankle_l",
                                  "subtalar_l", "mtp_l", "back"]
    knee = model.joint("knee_r")
    assert (knee.parent.body, knee.child.body, knee.coordinates) == (
        "femur_r", "tibia_r", ("knee_angle_r",))
    c = model.coordinates["knee_angle_r"]
    assert not c.locked and c.range == pytest.approx((-2.0943951, 0.17453293))
    with pytest.raises(ModelReadError, match="no joint 'walker_knee_r'"):
        model.joint("walker_knee_r")


def test_hip_offsets(model):
    """The hip centres: the hips' pelvis offset frames, mirror images across the pelvis'
    x-y plane, and where they sit relative to the model's own pelvis markers."""
    hips = {s: model.joint(f"hip_{s}").parent for s in "rl"}
    np.testing.assert_allclose(hips["r"].translation, [-0.0724376, -0.0677245, 0.0855522])
    np.testing.assert_allclose(hips["l"].translation, hips["r"].translation * [1, 1, -1])
    assert hips["r"].body == "pelvis" and np.all(hips["r"].orientation == 0)
    mk = model.body_markers("pelvis")
    rot, origin = pelvis_frame(mk["R.ASIS"][None], mk["L.ASIS"][None], mk["V.Sacral"][None])
    width = np.linalg.norm(mk["R.ASIS"] - mk["L.ASIS"])
    assert width == pytest.approx(0.2622, abs=1e-4)
    # in the ISB pelvis frame of these markers (the markers are not symmetric): about
    # 9.4 cm behind, 10.3 cm below the ASIS midpoint and 8.5 cm to each side
    for s, expected in (("r", [-0.0922, -0.1060, 0.0856]), ("l", [-0.0965, -0.1008, -0.0854])):
        local = rot[0].T @ (hips[s].translation - origin[0])
        np.testing.assert_allclose(local, expected, atol=1e-4)
    # the axes of the hip's three rotations, OpenSim's left side mirrored
    assert [tuple(a.axis) for a in model.joint("hip_l").axes[:3]] == [
        (0, 0, 1), (-1, 0, 0), (0, -1, 0)]
    first = model.joint("hip_r").axes[0]
    assert isinstance(first.function, LinearFunction) and first.coordinates == (
        "hip_flexion_r",)
    tr = model.joint("hip_r").axes[3].function
    assert isinstance(tr, MultiplierFunction) and isinstance(tr.function, Constant)
    assert tr.value_at(np.array([0.3])) == pytest.approx([0.0])


def _xml_points(osim: Path, joint: str, axis: str) -> tuple[np.ndarray, np.ndarray, float]:
    """A knee translation's spline points and scale, read straight from the XML."""
    root = ET.parse(osim).getroot()
    j = next(e for e in root.iter("CustomJoint") if e.get("name") == joint)
    ta = next(e for e in j.iter("TransformAxis") if e.get("name") == axis)
    x = np.array(ta.find(".//SimmSpline/x").text.split(), float)
    y = np.array(ta.find(".//SimmSpline/y").text.split(), float)
    return x, y, float(ta.find(".//scale").text)


def test_knee_splines(model, osim):
    """The moving knee: the tibia's origin in the femur, through the XML's points,
    with OpenSim's SimmSpline (Forsythe-Malcolm-Moler) end conditions."""
    knee = model.joint("knee_r")
    for axis, k in (("translation1", 3), ("translation2", 4)):
        x, y, scale = _xml_points(osim, "knee_r", axis)
        f = knee.axes[k].function
        assert knee.axes[k].coordinates == ("knee_angle_r",)
        assert scale == pytest.approx(1.14724) and f.scale == scale
        spline = f.function
        assert isinstance(spline, SimmSpline)
        np.testing.assert_allclose(spline.value_at(x), y, atol=1e-15)
        np.testing.assert_allclose(f.value_at(x), scale * y, atol=1e-15)
        # the end intervals' third derivative is the one of the cubic through the four
        # end points (not a natural spline: its second derivative at the ends is not 0)
        for pts, d3 in ((slice(0, 4), spline.d[0]), (slice(-4, None), spline.d[-2])):
            assert d3 == pytest.approx(np.polyfit(x[pts], y[pts], 3)[0], rel=1e-9)
        assert abs(spline.c[0]) > 1e-4
        # the derivative is the spline's own, continuous across the knots
        q = np.linspace(-2.3, 2.3, 4601)
        v, dv = spline.value_at(q), spline.derivative(q)
        np.testing.assert_allclose(np.gradient(v, q)[1:-1], dv[1:-1], atol=2e-5)
        assert np.abs(np.diff(dv)).max() < 1e-4
    # at full extension the tibia hangs 45 cm below the femur's origin; in walking's
    # range of flexion (OpenSim's knee_angle is negative in flexion) it slides forward
    # and back about 1.3 cm per radian
    p0 = [knee.axes[k].function.value_at(np.array([0.0]))[0] for k in (3, 4)]
    np.testing.assert_allclose(p0, [-0.0051624, -0.4541013], atol=1e-7)
    for k, axis in ((3, "translation1"), (4, "translation2")):  # within 1 mm of the chords
        x, y, scale = _xml_points(osim, "knee_r", axis)
        assert p0[k - 3] == pytest.approx(scale * np.interp(0.0, x, y), abs=1e-3)
    q = np.linspace(-1.2, 0.0, 121)
    slide = np.hypot(knee.axes[3].function.derivative(q), knee.axes[4].function.derivative(q))
    assert 0.008 < slide.mean() < 0.02


def _broken(osim: Path, tmp_path: Path, *edits: tuple[str, str]) -> Path:
    """A copy of the model with the first occurrence of each ``old`` made ``new``."""
    text = osim.read_text()
    for old, new in edits:
        assert old in text
        text = text.replace(old, new, 1)
    p = tmp_path / "broken.osim"
    p.write_text(text)
    return p


def test_bad_models(osim, tmp_path):
    """A broken model is a ModelReadError naming the file and the problem."""
    cases = [
        # a joint whose parent frame names a body the model does not have
        ("<socket_parent>/bodyset/femur_r</socket_parent>",
         "<socket_parent>/bodyset/femur_x</socket_parent>",
         r"joint hip_r, frame femur_r_offset: no body '/bodyset/femur_x'"),
        (("<SimmSpline>", "<GCVSpline>"), ("</SimmSpline>", "</GCVSpline>"),
         r"joint knee_r, translation1: unsupported function type GCVSpline"),
        ("<mass>8.9840382307628808</mass>", "<mass>8.98.4</mass>",
         r"body femur_r: <mass> is not a list of numbers"),
        ("<axis>0 0 1</axis>", "<axis>0 0</axis>", r"<axis> has 2 numbers, 3 expected"),
        ("<coordinates>knee_angle_r</coordinates>", "<coordinates>knee_flex</coordinates>",
         r"coordinate 'knee_flex' is not one of the joint's \(knee_angle_r\)"),
        ("</Model>", "", "not well-formed XML"),
    ]
    for *edits, problem in cases:
        if isinstance(edits[0], str):
            edits = [tuple(edits)]
        path = _broken(osim, tmp_path, *edits)
        with pytest.raises(ModelReadError) as info:
            read_osim(path)
        assert str(info.value).startswith(f"{path}: "), info.value
        assert re.search(problem, info.value.problem), (problem, info.value.problem)
    with pytest.raises(ModelReadError, match="cannot be read"):
        read_osim(tmp_path / "missing.osim")
    with pytest.raises(ParameterError, match="osim_model"):
        AnalysisSettings(osim_model=tmp_path / "missing.osim").validate()


def test_a_stored_analysis_is_keyed_by_the_model_content(osim):
    """A project keys an analysis by its settings: with a model, by the model's bytes."""
    import hashlib

    from gaitlab.analysis.trial import analysis_key

    key = analysis_key(AnalysisSettings(osim_model=osim))
    assert key["osim_model"] == {"path": str(osim),
                                 "sha256": hashlib.sha256(osim.read_bytes()).hexdigest()}
    assert read_osim(osim).sha256 == key["osim_model"]["sha256"]
    assert "osim_model" not in analysis_key(AnalysisSettings())
    assert "osim_model" not in AnalysisSettings().to_dict()  # records without unchanged


def test_broken_model_is_refused_before_the_analysis(shared_data, osim, tmp_path, capsys):
    """From the command line: one line naming the file, before any output is written."""
    from gaitlab.cli.main import main

    f = shared_data / "opensim-gait2354"
    bad = _broken(osim, tmp_path, ('<CustomJoint name="knee_l">', '<BallJoint name="knee_l">'),
                  ('</CustomJoint>\n\t\t\t\t<CustomJoint name="ankle_l">',
                   '</BallJoint>\n\t\t\t\t<CustomJoint name="ankle_l">'))
    out = tmp_path / "out"
    code = main(["analyze", str(f / "subject01_walk1.trc"), "--out", str(out), "--grf",
                 str(f / "subject01_walk1_grf.mot"), "--osim", str(bad), "--no-plots"])
    assert code != 0
    err = capsys.readouterr().err
    assert str(bad) in err and "joint knee_l: unsupported joint type BallJoint" in err
    assert not out.exists()
