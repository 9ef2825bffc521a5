"""An OpenSim model placed on markers (gaitlab.model.opensim_ik) and its joints located
in the lab (gaitlab.model.opensim_joints), on subject01's scaled gait2354 model."""

from __future__ import annotations

import numpy as np
import pytest

from gaitlab.analysis.analyze import canonical_markers, prepare_markers
from gaitlab.capture.model import Markers
from gaitlab.errors import ModelReadError, ParameterError
from gaitlab.io import read_capture
from gaitlab.io.mot_reader import read_opensim_motion
from gaitlab.model.opensim_ik import pose_model
from gaitlab.model.opensim_joints import (
    BodyPose,
    child_pose,
    fit_bodies,
    generalized_force,
    locate_joint,
)
from gaitlab.model.opensim_model import read_osim
from gaitlab.model.skeleton import OPENSIM_GROUND


@pytest.fixture(scope="module")
def data(shared_data):
    f = shared_data / "opensim-gait2354"
    model = read_osim(f / "subject01_simbody.osim")
    raw = canonical_markers(read_capture(f / "subject01_walk1.trc"))
    markers, _, _ = prepare_markers(raw, set(model.markers), 0.1, 6.0)
    ik = read_opensim_motion(f / "subject01_walk1_ik.mot")
    return model, markers, ik


@pytest.fixture(scope="module")
def pose(data):
    """The model fitted to the measured markers, from its default pose."""
    model, markers, _ = data
    return pose_model(model, markers)


def _opensim_pose(model, ik, time):
    """OpenSim's IK solution (subject01_walk1_ik.mot) as coordinates and body poses in
    canonical lab axes (OpenSim's ground is x forwards, y up, z right)."""
    q = {}
    for c in model.coordinates:
        v = np.interp(time, ik.time, ik[c])
        q[c] = v if c in ("pelvis_tx", "pelvis_ty", "pelvis_tz") else np.radians(v)
    n = len(time)
    poses = {"ground": (np.repeat(OPENSIM_GROUND[None], n, axis=0), np.zeros((n, 3)))}
    for j in model.joints.values():
        poses[j.child.body] = child_pose(j, *poses[j.parent.body], q)
    return q, poses


def _markers_at_opensim_pose(model, markers, ik):
    """OpenSim's IK solution at every sixth frame (coordinates, bodies' poses) and the
    trial's model markers put exactly where the model puts them at it (10 Hz)."""
    q, poses = _opensim_pose(model, ik, ik.time[::6])
    names = [k for k in model.markers if k in markers.labels]
    pos = np.stack([poses[model.markers[k].body][0] @ model.markers[k].location
                    + poses[model.markers[k].body][1] for k in names], axis=1)
    return q, poses, Markers(pos, tuple(names), tuple(names), 10.0)


def test_recovers_a_known_pose(data):
    """Markers put exactly where the model puts them at OpenSim's IK solution: the fit
    finds that solution again, from the model's default pose."""
    model, markers, ik = data
    q, poses, synthetic = _markers_at_opensim_pose(model, markers, ik)
    pose = pose_model(model, synthetic)
    assert np.nanmax(pose.rms_m) < 1e-6
    # every coordinate moving a marked body, not the toes' (no marker on them)
    assert "mtp_angle_r" not in pose.solved and len(pose.solved) == 15
    for c in pose.solved:
        np.testing.assert_allclose(pose.coordinates[c], q[c], atol=1e-5, err_msg=c)
    np.testing.assert_allclose(pose.bodies["tibia_l"].origin, poses["tibia_l"][1], atol=1e-6)


def test_against_opensim_inverse_kinematics(data, pose):
    """On the measured markers (gaps filled, 6 Hz), against OpenSim's IK of the same
    trial.  Reached: knee 1.95 / 1.50 degrees RMS, ankle 1.93 / 1.51; markers 19 mm RMS
    on average.  The hip flexion differs by ~9 degrees: the pelvis' tilt, which OpenSim's
    setup (its marker weights, not in the model) holds closer to the pelvis markers."""
    model, markers, ik = data
    t = markers.time
    window = (t >= 0.4) & (t <= 1.6)
    for c, limit in (("knee_angle_r", 2.2), ("knee_angle_l", 1.8), ("ankle_angle_r", 2.2),
                     ("ankle_angle_l", 1.8), ("hip_adduction_r", 3.0),
                     ("hip_adduction_l", 3.0)):
        diff = np.degrees(pose.coordinates[c]) - np.interp(t, ik.time, ik[c])
        assert np.sqrt(np.mean(diff[window] ** 2)) < limit, c
    assert np.nanmean(pose.rms_m) < 0.021 and np.isfinite(pose.rms_m).all()
    assert len(pose.markers) == 31 and set(pose.bodies) >= {"pelvis", "femur_r", "toes_l"}
    # the same in blocks of frames (as a long capture is solved): every frame iterates
    # on its own, and a block's first frame is warm-started from the frame before it
    from gaitlab.model import opensim_ik

    block = opensim_ik.BLOCK
    try:
        opensim_ik.BLOCK = 64
        blocks = pose_model(model, markers)
    finally:
        opensim_ik.BLOCK = block
    for c in pose.coordinates:
        np.testing.assert_array_equal(blocks.coordinates[c], pose.coordinates[c], err_msg=c)
    np.testing.assert_array_equal(blocks.rms_m, pose.rms_m)


def test_the_job_steps_per_block_and_cancels_between_blocks(data, pose, monkeypatch,
                                                             ik_blocks_solved):
    """pose_model_job: one progress step per block (fractions increasing to 1), the same
    result as pose_model; cancelled after its first step, it has solved one block."""
    from gaitlab.errors import JobCancelled
    from gaitlab.jobs import run_job
    from gaitlab.model import opensim_ik

    model, markers, _ = data
    monkeypatch.setattr(opensim_ik, "BLOCK", 40)
    steps = []
    got = run_job(opensim_ik.pose_model_job(model, markers), steps.append)
    assert [s.fraction for s in steps] == [40 / 151, 80 / 151, 120 / 151, 1.0]
    assert steps[-1].message == "inverse kinematics: 151 of 151 frames"
    for c in pose.coordinates:
        np.testing.assert_array_equal(got.coordinates[c], pose.coordinates[c], err_msg=c)
    for b in pose.bodies:
        np.testing.assert_array_equal(got.bodies[b].origin, pose.bodies[b].origin)
    solved = ik_blocks_solved
    solved.clear()  # (only the blocks of the run cancelled below)
    seen = []
    with pytest.raises(JobCancelled):
        run_job(opensim_ik.pose_model_job(model, markers), seen.append, lambda: bool(seen))
    assert solved == [40] and len(seen) == 1


def test_compiled_solver_is_its_python_source(data, pose, monkeypatch):
    """The compiled kernel (gaitlab.model._ik_kernel) and its Python source, run
    uncompiled (every helper swapped for its py_func), solve frames alike."""
    from gaitlab.model import _ik_kernel, opensim_ik

    model, markers, _ = data
    few = Markers(markers.positions[60:63], markers.labels, markers.raw_labels,
                  markers.rate_hz)
    compiled = pose_model(model, few)
    for name in ("_function", "_turn", "_evaluate", "_try_pose", "_normal_equations",
                 "_solve_spd"):
        monkeypatch.setattr(_ik_kernel, name, getattr(_ik_kernel, name).py_func)
    monkeypatch.setattr(opensim_ik, "solve_frames", _ik_kernel.solve_frames.py_func)
    source = pose_model(model, few)
    for c in compiled.solved:
        np.testing.assert_allclose(source.coordinates[c], compiled.coordinates[c],
                                   atol=1e-12, rtol=0, err_msg=c)
    np.testing.assert_allclose(source.rms_m, compiled.rms_m, atol=1e-12, rtol=0)
    # (and these frames are the whole trial's, to the solver's tolerance)
    for c in compiled.solved:
        np.testing.assert_allclose(compiled.coordinates[c], pose.coordinates[c][60:63],
                                   atol=1e-6, err_msg=c)


def test_marker_weights(data):
    """OpenSim's IK weighs its markers by a setup file the model does not hold.  With the
    pelvis markers ten times as heavy as the others (OpenSim's usual gait setup), the
    hips and the trunk come within a degree of the shipped IK solution (equal weights:
    ~9 degrees of hip flexion and lumbar extension, the pelvis tilted by the legs)."""
    model, markers, ik = data
    heavy = pose_model(model, markers, weights={k: 10.0 for k in ("R.ASIS", "L.ASIS",
                                                                  "V.Sacral")})
    t = markers.time
    window = (t >= 0.4) & (t <= 1.6)
    for c, limit in (("hip_flexion_r", 1.2), ("hip_flexion_l", 1.0),
                     ("lumbar_extension", 1.2), ("knee_angle_r", 1.6)):
        diff = np.degrees(heavy.coordinates[c]) - np.interp(t, ik.time, ik[c])
        assert np.sqrt(np.mean(diff[window] ** 2)) < limit, c
    # a marker weighing nothing is left out
    light = pose_model(model, markers, weights={"Top.Head": 0.0}, iterations=2)
    assert "Top.Head" not in light.markers and len(light.markers) == 30
    with pytest.raises(ParameterError, match="weight of marker Sternum"):
        pose_model(model, markers, weights={"Sternum": -1.0})


def test_unseen_markers(data, pose):
    """A marker missing for a while weighs nothing there; a frame where the pelvis cannot
    be placed (fewer than three of its markers) is undefined, the others are not."""
    model, markers, _ = data
    pos = markers.positions.copy()
    pos[10:30, markers.index("R.Thigh.Front")] = np.nan
    pos[40:50, [markers.index(k) for k in ("R.Heel", "R.Toe.Tip", "R.Midfoot.Sup")]] = np.nan
    pos[5, markers.index("V.Sacral")] = np.nan
    gappy = pose_model(model, Markers(pos, markers.labels, markers.raw_labels,
                                      markers.rate_hz))
    assert np.isnan(gappy.rms_m[5]) and np.isnan(gappy.coordinates["knee_angle_r"][5])
    assert np.isnan(gappy.bodies["tibia_r"].origin[5]).all()
    rest = np.ones(markers.n_frames, bool)
    rest[5] = False
    for c in ("hip_flexion_r", "knee_angle_r", "ankle_angle_r"):
        diff = np.degrees(gappy.coordinates[c] - pose.coordinates[c])[rest]
        assert np.isfinite(diff).all() and np.abs(diff).max() < 3.0, c


def test_rigid_fit_of_one_body(data):
    """Each body alone on its own markers (what the inverse kinematics starts the pelvis
    from): three thigh markers put the femur 5-6 degrees from OpenSim's."""
    model, markers, ik = data
    fits = fit_bodies(model, markers, ["pelvis", "femur_r", "torso", "toes_r"])
    assert set(fits) == {"pelvis", "femur_r", "torso"}  # no marker on the toes
    assert fits["pelvis"].markers == ("R.ASIS", "L.ASIS", "V.Sacral")
    assert np.nanmax(fits["pelvis"].rms_m) < 0.004
    t = markers.time
    window = (t >= 0.4) & (t <= 1.6)
    _, poses = _opensim_pose(model, ik, t)
    cos = np.einsum("ni,ni->n", fits["femur_r"].rotation[:, :, 2], poses["femur_r"][0][:, :, 2])
    assert 4 < np.degrees(np.arccos(cos[window])).mean() < 7


def test_knee_generalized_force_is_the_virtual_work(data, pose):
    """The generalized force of the moving knee, for any wrench: the work the wrench does
    on the tibia per unit of knee angle, by finite differences of the joint's transform
    (the tibia's turn and the slide of the point the wrench acts at)."""
    model, markers, _ = data
    knee = model.joint("knee_l")
    femur = pose.bodies["femur_l"]
    geo = locate_joint(knee, femur, pose.coordinates)
    rng = np.random.default_rng(4)
    n = markers.n_frames
    force = rng.normal(0, 300, (n, 3))
    torque = rng.normal(0, 30, (n, 3))
    centre = geo.point + rng.normal(0, 0.03, (n, 3))  # gaitlab's knee centre is elsewhere
    q_knee = generalized_force(geo, "knee_angle_l", centre, force, torque)
    eps = 1e-6
    r0, o0 = child_pose(knee, femur.rotation, femur.origin, pose.coordinates)
    moved = dict(pose.coordinates, knee_angle_l=pose.coordinates["knee_angle_l"] + eps)
    r1, o1 = child_pose(knee, femur.rotation, femur.origin, moved)
    np.testing.assert_allclose(r0, geo.child.rotation, atol=1e-12)
    local = np.einsum("nji,nj->ni", r0, centre - o0)
    shift = np.einsum("nij,nj->ni", r1, local) + o1 - centre
    turn = r1 @ np.transpose(r0, (0, 2, 1))
    angle = 0.5 * np.stack([turn[:, 2, 1] - turn[:, 1, 2], turn[:, 0, 2] - turn[:, 2, 0],
                            turn[:, 1, 0] - turn[:, 0, 1]], axis=1)
    work = (np.einsum("ni,ni->n", force, shift) + np.einsum("ni,ni->n", torque, angle)) / eps
    np.testing.assert_allclose(q_knee, work, atol=1e-3 * np.abs(work).max())
    # the knee's axis is the femur's z axis; its point slides ~1.3 cm per radian
    np.testing.assert_allclose(geo.angular["knee_angle_l"], femur.rotation[:, :, 2], atol=1e-12)
    slide = np.linalg.norm(geo.linear["knee_angle_l"], axis=1)
    assert 0.005 < slide.mean() < 0.02


def test_joint_on_an_unplaced_parent_is_refused(data):
    model, markers, _ = data
    # a capture whose labels are not the model's: said, with the model file
    other = Markers(markers.positions, tuple(f"X{k}" for k in markers.labels),
                    markers.raw_labels, markers.rate_hz)
    with pytest.raises(ModelReadError, match=r"the capture has 0 of the root body pelvis's "
                       r"markers \(R.ASIS, L.ASIS, V.Sacral\), at least 3 needed") as info:
        pose_model(model, other)
    assert str(info.value).startswith(model.path)
    pelvis = BodyPose("pelvis", np.eye(3)[None], np.zeros((1, 3)), (), np.zeros(1))
    with pytest.raises(ValueError, match="parent pose of pelvis, expected femur_r"):
        locate_joint(model.joint("knee_r"), pelvis, {"knee_angle_r": np.zeros(1)})


def test_every_coordinate_of_a_known_pose(data):
    """model_coordinates: the root joint's coordinates (pelvis_tilt ... pelvis_tz)
    recovered from the placed pelvis, the others the fit's; markers put where the model
    puts them at OpenSim's IK solution give that solution back, every coordinate, in the
    model's order, from the default pose."""
    from gaitlab.model.opensim_coordinates import is_rotational, model_coordinates

    model, markers, ik = data
    q, _, synthetic = _markers_at_opensim_pose(model, markers, ik)
    names, pos = list(synthetic.labels), synthetic.positions.copy()
    pose = pose_model(model, synthetic)
    got = model_coordinates(model, pose)
    assert list(got) == list(model.coordinates)
    for c in model.coordinates:
        np.testing.assert_allclose(got[c], q[c], atol=1e-5, err_msg=c)
    assert is_rotational(model, "knee_angle_r") and not is_rotational(model, "pelvis_ty")
    # a frame where the pelvis is not placed: undefined throughout
    pos[2, names.index("V.Sacral")] = np.nan
    pos[2, names.index("R.ASIS")] = np.nan
    gappy = model_coordinates(model, pose_model(model, Markers(pos, tuple(names),
                                                               tuple(names), 10.0)))
    assert np.isnan(gappy["pelvis_tilt"][2]) and np.isnan(gappy["knee_angle_r"][2])
    assert np.isfinite(gappy["pelvis_tilt"][[0, 1, 3]]).all()


def test_root_coordinates_in_closed_form_and_by_gauss_newton(data, pose, monkeypatch):
    """The gait2354 root joint (three orthogonal turns, three shifts, linear) is inverted
    in closed form; Gauss-Newton (any other root joint) finds the same coordinates, and
    both put the pelvis where the fit placed it."""
    from gaitlab.model import opensim_coordinates as oc
    from gaitlab.model.opensim_joints import child_pose

    model, markers, _ = data
    closed = oc.model_coordinates(model, pose)
    monkeypatch.setattr(oc, "_closed_form", lambda *args: None)
    iterated = oc.model_coordinates(model, pose)
    n = markers.n_frames
    for c in ("pelvis_tilt", "pelvis_list", "pelvis_rotation", "pelvis_tx", "pelvis_ty",
              "pelvis_tz"):
        np.testing.assert_allclose(iterated[c], closed[c], atol=1e-10, err_msg=c)
    r, o = child_pose(model.joint("ground_pelvis"), np.repeat(OPENSIM_GROUND[None], n, 0),
                      np.zeros((n, 3)), closed)
    np.testing.assert_allclose(r, pose.bodies["pelvis"].rotation, atol=1e-12)
    np.testing.assert_allclose(o, pose.bodies["pelvis"].origin, atol=1e-12)
