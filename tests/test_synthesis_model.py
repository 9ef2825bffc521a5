"""The MuJoCo model built from gaitlab's body model (subject01_walk1, both structures)."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from gaitlab.analysis.analyze import AnalysisSettings, analyze
from gaitlab.errors import GaitlabError, PhysicsError
from gaitlab.io import read_capture
from gaitlab.jobs import run_job
from gaitlab.synthesis.mujoco_model import (
    build_mujoco_model,
    matrix_from_quat,
    quat_from_matrix,
    scale_character,
)
from gaitlab.synthesis.reference import prepare_reference
from gaitlab.synthesis.resynthesis import source_ground_reaction


def _analysis(folder: Path, dof: int):
    cap = read_capture(folder / "subject01_walk1.trc", grf=folder / "subject01_walk1_grf.mot",
                       external_loads=folder / "subject01_walk1_grf.xml")
    res = run_job(analyze(cap, AnalysisSettings(mass_kg=72.6, dof=dof, plots=False,
                                                static=folder / "subject01_static.trc")))
    return cap, res


@pytest.fixture(scope="module", params=[38, 26])
def built(request, shared_data: Path):
    cap, res = _analysis(shared_data / "opensim-gait2354", request.param)
    grf, _, floor = source_ground_reaction(res)
    ref = prepare_reference(res.angles.skeleton, res.body, res.angles.q, res.time, grf, floor)
    ch = build_mujoco_model(res.angles.skeleton, res.body, ref.soles, floor)
    return request.param, res, ref, ch


def test_segments_joints_and_motors_mirror_the_body_model(built):
    dof, res, _, ch = built
    m = ch.model
    skel, body = res.angles.skeleton, res.body
    assert m.nbody == len(body.segments) + 1  # + world
    assert m.nu == skel.n_dof - 6 == len(ch.coordinates)
    assert m.nu == (33 if dof == 38 else 21)  # one motor per joint coordinate
    assert m.njnt == m.nu + 1  # hinges + the free root
    for seg in body.segments:
        b = m.bind(ch.bodies[seg.name])
        assert b.mass[0] == pytest.approx(seg.mass_kg, rel=1e-9)
        np.testing.assert_allclose(b.ipos, seg.com_local, atol=1e-12)
        # the compiled principal inertia is the segment's tensor's eigen-decomposition
        eig = np.sort(np.linalg.eigvalsh(0.5 * (seg.inertia_local + seg.inertia_local.T)))
        np.testing.assert_allclose(np.sort(b.inertia), eig, rtol=1e-6, atol=1e-12)
    assert ch.mass_kg == pytest.approx(body.total_segment_mass_kg, rel=1e-9)
    for side in ("right", "left"):
        assert len(ch.spheres[side]) == 4
        assert m.geom_size[ch.sphere_ids(side), 0] == pytest.approx(0.02)


def test_coordinates_mean_the_same_in_mujoco_and_gaitlab(built):
    _, res, _, ch = built
    q = res.angles.q[::10]
    qpos = ch.qpos_from_q(q)
    np.testing.assert_allclose(ch.q_from_qpos(qpos), q, atol=1e-9)
    rots, origins = res.angles.skeleton.forward_kinematics(q)
    d = mujoco.MjData(ch.model)
    worst = 0.0
    for k in range(q.shape[0]):
        d.qpos[:] = qpos[k]
        mujoco.mj_kinematics(ch.model, d)
        for seg, body in ch.bodies.items():
            worst = max(worst, float(np.abs(d.xpos[body.id] - origins[seg][k]).max()),
                        float(np.abs(d.xmat[body.id].reshape(3, 3) - rots[seg][k]).max()))
    assert worst < 1e-9


def test_quaternions_round_trip():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    np.testing.assert_allclose(quat_from_matrix(matrix_from_quat(q)), q, atol=1e-12)


def test_soles_are_calibrated_on_the_floor(built):
    _, _, ref, ch = built
    d = mujoco.MjData(ch.model)
    qpos = ch.qpos_from_q(ref.q)
    for side in ("right", "left"):
        lows = []
        for k in np.flatnonzero(ref.grf[side].force[:, 2] > 300):
            d.qpos[:] = qpos[k]
            mujoco.mj_kinematics(ch.model, d)
            lows.append(d.geom_xpos[ch.sphere_ids(side), 2].min() - 0.02 - ch.floor_z)
        lows = np.array(lows)
        # loaded: the lowest sphere sinks by about its penetration (mm), never floats
        assert np.median(lows) == pytest.approx(-0.007 * 0.9, abs=0.004)
        assert lows.max() < 0.004


def test_the_reference_reports_the_ground_reaction_its_kinematics_imply(built):
    dof, res, ref, _ = built
    kin = ref.report["kinematic_grf_vertical"]
    # the source's kinematics agree with its plates (walk1: r 0.98, 0.26 N/kg); the
    # re-planting's pelvis shifts (-1.5 cm before each heel strike) cost some of that
    # (38 dof: r 0.84, 0.89 N/kg): the ceiling of a tracking simulation's GRF r
    assert kin["source"]["r"] > 0.97 and kin["source"]["rmse_n_per_kg"] < 0.4
    assert 0.7 < kin["reference"]["r"] < kin["source"]["r"]
    if dof != 38:
        return
    # holding the whole-body centre of mass in the inverse kinematics keeps it
    from gaitlab.synthesis.reference import ReferenceSettings

    grf, _, floor = source_ground_reaction(res)
    held = prepare_reference(res.angles.skeleton, res.body, res.angles.q, res.time, grf,
                             floor, settings=ReferenceSettings(com_weight=3.0))
    k2 = held.report["kinematic_grf_vertical"]
    assert k2["reference"]["r"] > 0.97 and k2["reference"]["rmse_n_per_kg"] < 0.4
    assert held.report["ik_residual_mm_max"] < 200.0
    with pytest.raises(GaitlabError):
        ReferenceSettings(com_weight=-1.0).validate()


def test_another_character_scales_lengths_masses_and_inertias(built):
    _, res, _, _ = built
    skel, body = scale_character(res.angles.skeleton, res.body, 0.9, 55.0)
    assert body.mass_kg == 55.0
    assert body.total_segment_mass_kg == pytest.approx(
        res.body.total_segment_mass_kg * 55 / 72.6)
    thigh0, thigh = res.body.segment("thigh_r"), body.segment("thigh_r")
    assert thigh.length_m == pytest.approx(0.9 * thigh0.length_m)
    np.testing.assert_allclose(thigh.inertia_local,
                               thigh0.inertia_local * 55 / 72.6 * 0.81, rtol=1e-12)
    rots, o = skel.forward_kinematics(res.angles.q[:5])
    rots0, o0 = res.angles.skeleton.forward_kinematics(res.angles.q[:5])
    np.testing.assert_allclose(o["shank_r"] - o["thigh_r"],
                               0.9 * (o0["shank_r"] - o0["thigh_r"]), atol=1e-9)


def test_physics_error_is_a_gaitlab_error():
    e = PhysicsError("the character fell", 0.41)
    assert isinstance(e, GaitlabError)
    assert "t = 0.410 s" in str(e) and "fell" in str(e)
