"""The synthetic sample project: generator, C3D read-back, physics, project, CLI.

Short trials (1.5 gait cycles) keep the generator tests fast; the committed
``sample_data/`` project is checked as it is and one of its trials is regenerated to its
stored bytes.  A small project with derived trials (a retargeting, an interpolation and
a one-cycle resynthesis of one 2.2-cycle trial) is built twice into the same folder: the
same bytes, and a database that shows captures, adaptations and resyntheses.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from gaitlab.cli.main import main
from gaitlab.database.project import Project
from gaitlab.io import read_capture
from gaitlab.jobs import run_job
from gaitlab.synthesis.sample_derived import DERIVED, MACHINE_KEYS, SampleDerived
from gaitlab.synthesis.sample_project import (
    CHARACTERS,
    TRIALS,
    SampleTrial,
    build_sample_project,
    default_sample_dir,
    generate_trial,
    load_truth,
)

SAMPLE = default_sample_dir()
SHORT = SampleTrial("short_erect", "character1", "erect", 5)
G = 9.81


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    """A 1.5-cycle erect trial of character 1, generated once for the module."""
    folder = tmp_path_factory.mktemp("short")
    res = generate_trial(SHORT, folder, cycles=1.5)
    return res, read_capture(res.c3d_path)


def test_generation_is_bit_for_bit_reproducible(short, tmp_path):
    res, _ = short
    again = generate_trial(SHORT, tmp_path, cycles=1.5)
    assert _sha(again.c3d_path) == _sha(res.c3d_path)
    assert again.info["c3d_sha256"] == res.info["c3d_sha256"]
    for key, value in res.truth.items():
        assert np.array_equal(value, again.truth[key], equal_nan=True), key


def test_c3d_reads_back_as_a_synthetic_capture(short):
    res, cap = short
    assert cap.metadata.synthetic
    assert cap.metadata.subject == "character1"
    assert cap.metadata.mass_kg == pytest.approx(74.0)
    assert cap.metadata.height_m == pytest.approx(1.80)
    assert cap.n_frames == res.info["frames"] == int(round(1.5 * res.motion.T * 100))
    assert cap.rate_hz == 100.0
    assert cap.analogs.rate_hz == 1000.0
    assert cap.analogs.n_samples == 10 * cap.n_frames
    assert cap.lab_frame.vertical_axis == "+Z"
    assert cap.lab_frame.progression_axis == "+X"
    assert not cap.lab_frame.treadmill
    assert cap.warnings == ()
    assert len(cap.markers.labels) == 49 and "R.Toe.Med" in cap.markers.labels
    assert {e.label for e in cap.events} == {"Foot Strike", "Foot Off"}
    assert len(cap.force_plates) == len(res.plates) >= 2


def test_plates_read_back_the_true_ground_reaction(short):
    res, cap = short
    dyn = res.dynamics
    sides = {"right": "r", "left": "l"}
    for plate, spec in zip(cap.force_plates, res.info["plates"], strict=True):
        side = sides[spec["foot"]]
        k, _ = res.motion.foot_phase(side, dyn.time)
        mine = (k == spec["cycle"]) & (dyn.load_share[spec["foot"]] > 0)
        assert mine.sum() > 300  # a whole stance, at 1000 Hz
        want = np.where(mine[:, None], dyn.foot_force[spec["foot"]], 0.0)
        assert np.abs(plate.force - want).max() < 1.0  # N
        loaded = np.isfinite(plate.cop[:, 0])
        assert loaded.sum() > 0.9 * mine.sum()
        err = plate.cop[loaded, :2] - dyn.foot_cop[spec["foot"]][loaded, :2]
        assert np.abs(err).max() < 0.002  # m
        assert np.abs(plate.free_moment[loaded, 2]
                      - dyn.foot_free_moment[spec["foot"]][loaded, 2]).max() < 0.05  # N.m


def test_ground_reaction_is_the_bodys_momentum_change(short):
    res, _ = short
    tr = res.truth
    mass = res.dynamics.mass_kg
    assert mass == pytest.approx(74.0, abs=1e-9)
    expected = mass * (tr["com_acceleration_m_s2"] - np.array([0.0, 0.0, -G]))
    assert np.abs(tr["grf_total_n"] - expected).max() < 1.0
    feet = tr["grf_right_n"] + tr["grf_left_n"]
    assert np.abs(feet - tr["grf_total_n"]).max() < 1e-6
    # the feet's wrenches balance the whole motion: MuJoCo's free joint has nothing left
    assert np.abs(tr["root_residual"]).max() < 1e-6
    # and the moment of the feet's loads about the origin is the total moment
    moment = sum(np.cross(np.nan_to_num(tr[f"cop_{f}_m"]), tr[f"grf_{f}_n"])
                 + tr[f"free_moment_{f}_nm"] for f in ("right", "left"))
    assert np.abs(moment - tr["moment_total_nm"]).max() < 1e-6


def test_stance_feet_neither_slide_nor_sink(short):
    res, cap = short
    mo = res.motion
    corners = res.character.foot.sole_corners()
    st = mo.params.style
    t = np.arange(10 * cap.n_frames) / 1000.0
    for side in "rl":
        rot, ankle = mo.foot_pose(side, t)
        k, u = mo.foot_phase(side, t)
        sole = ankle[:, None, :] + np.einsum("nij,mj->nmi", rot, corners)
        assert sole[..., 2].min() > -0.002  # no sole corner below the floor
        for kk in np.unique(k[u < st.duty]):
            heel = (k == kk) & (u < st.heel_off)  # heel line fixed until heel off
            toe = (k == kk) & (u >= st.foot_flat) & (u < st.duty)  # toe line from foot flat
            for m, cols in ((heel, [0, 1]), (toe, [2, 3])):
                if m.sum() > 1:
                    p = sole[m][:, cols, :2]
                    assert np.linalg.norm(p - p[:1], axis=-1).max() < 0.005
    # the foot markers of the C3D: still while the foot is flat, never under the floor
    feet = [i for i, lab in enumerate(cap.markers.labels)
            if lab[:2] in ("R.", "L.") and lab.split(".")[1] in ("Heel", "Midfoot", "Toe")]
    pos = cap.markers.positions
    assert pos[:, feet, 2].min() > 0.0
    frames = np.arange(cap.n_frames) / 100.0
    for side, prefix in (("r", "R."), ("l", "L.")):
        k, u = mo.foot_phase(side, frames)
        idx = [i for i in feet if cap.markers.labels[i].startswith(prefix)]
        for kk in np.unique(k):
            flat = (k == kk) & (u >= st.foot_flat) & (u < st.heel_off)
            if flat.sum() > 1:
                p = pos[flat][:, idx, :]
                assert np.linalg.norm(p - p[:1], axis=-1).max() < 0.001


def test_erect_vertical_reaction_has_the_double_hump(short):
    res, _ = short
    tr = res.truth
    weight = res.dynamics.mass_kg * G
    fz = tr["grf_left_n"][:, 2] / weight  # the left stance is whole in the short trial
    on = np.flatnonzero(fz > 0.05)
    curve = fz[on[0]:on[-1] + 1]
    third = len(curve) // 3
    first, middle, last = curve[:third], curve[third:2 * third], curve[2 * third:]
    assert first.max() > 1.05 and last.max() > 1.05  # two peaks above body weight
    assert middle.min() < 0.9  # the mid-stance trough below it
    assert middle.min() < min(first.max(), last.max()) - 0.2


def test_gait_looks_like_walking(short):
    res, _ = short
    tr = res.truth
    from gaitlab.synthesis.sample_physics import anatomical

    knee = np.degrees(anatomical("knee_r", tr["joint_angles_knee_r_rad"]))[:, 0]
    hip = np.degrees(anatomical("hip_r", tr["joint_angles_hip_r_rad"]))[:, 0]
    assert 55 < knee.max() < 80 and knee.min() > 0  # swing peak, never hyperextended
    assert hip.max() > 30 and hip.min() < 0  # flexed at heel strike, extended in push-off
    assert 1.2 < res.motion.v < 1.45  # m/s, erect
    ap = tr["grf_total_n"][:, 0] / (res.dynamics.mass_kg * G)
    assert ap.min() < -0.1 and ap.max() > 0.1  # braking then propulsion


def test_sample_data_is_the_methods_table_1(tmp_path):
    if not (SAMPLE / "gaitlab.db").is_file():
        pytest.skip("sample_data/ not generated (run `gaitlab sample`)")
    with Project.open(SAMPLE, repair=False) as project:
        everything = project.trials()
        trials = [t for t in everything if t.kind == "capture"]
        assert [t.name for t in trials] == [t.name for t in TRIALS]
        subjects = {s.name: s for s in project.subjects()}
        assert sorted(round(s.mass_kg, 1) for s in subjects.values()) == [69.7, 74.0]
        for name, (gender, mass, height) in CHARACTERS.items():
            assert subjects[name].gender == gender
            assert subjects[name].mass_kg == mass and subjects[name].height_m == height
        index = json.loads((SAMPLE / "truth" / "index.json").read_text())
        for rec, entry in zip(trials, index["trials"], strict=True):
            assert rec.metadata["synthetic"] is True
            assert "synthetic" in rec.tags
            assert rec.subject == entry["character"]
            assert rec.source_sha256 == entry["c3d_sha256"]
            assert _sha(project.path_of(rec.stored_path)) == entry["c3d_sha256"]
        if "derived" in index:  # a sample made since the derived trials exist
            _check_derived(project, index["derived"], DERIVED)
            # issue 7: the counter-balanced gait walks again by forward dynamics, by its
            # own character and by character 2's body, with no root assist
            for entry in index["derived"]:
                if entry["method"] == "resynthesize":
                    assert entry["result"]["assist_force_rms_pct_bw"] == 0.0, entry["name"]
            assert [t.name for t in everything if t.is_derived] == [d.name for d in DERIVED]
        arrays, info = load_truth(SAMPLE, "character2_bent")
        assert info["subject"]["mass_kg"] == 69.7
        assert info["import"]["plate_force_error_max_n"] < 1.0
        assert arrays["grf_right_n"].shape == (info["frames"], 3)
    # one stored trial regenerated gives its stored bytes
    res = generate_trial(TRIALS[3], tmp_path)
    assert res.info["c3d_sha256"] == index["trials"][3]["c3d_sha256"]


def _check_derived(project: Project, listed: list[dict], specs) -> None:
    """The derived trials are in the database as the index lists them: kind, parents,
    parameters, their analyses (validity; the resynthesis report, machine numbers left
    out)."""
    kinds = {"retarget": "retargeted", "interpolate": "interpolated",
             "resynthesize": "resynthesized"}
    assert [e["name"] for e in listed] == [d.name for d in specs]
    for entry, spec in zip(listed, specs, strict=True):
        rec = project.trial(spec.name)
        parent = project.trial(spec.parent)
        assert rec.kind == entry["kind"] == kinds[spec.method]
        assert rec.parents == (parent.id,) and rec.subject == parent.subject
        assert rec.metadata["synthetic"] is True
        (analysis,) = project.analyses(rec.id)
        assert analysis.status == "complete"
        if spec.method == "resynthesize":
            assert rec.parameters["parent"] == spec.parent
            settings = rec.parameters["settings"]
            for key, value in spec.parameters.items():
                assert settings[key] == value, key
            report = json.loads((analysis.result_dir / "report.json").read_text())
            for key in MACHINE_KEYS:
                assert report[key] is None and analysis.summary[key] is None
            assert report["cycles"] == spec.parameters["cycles"]
            assert report["joint_rmse_deg"] == entry["result"]["joint_rmse_deg"]
            assert 0.0 < report["feedback_share"] < 1.0
            assert report["grf_source"] == "plates"  # the sample's plates
            cap = project.load_capture(rec)
            assert cap.metadata.mass_kg == pytest.approx(report["target_mass_kg"])
            assert [p.plate_type for p in cap.force_plates] == [0, 0]
        else:
            key = "retarget" if spec.method == "retarget" else "interpolation"
            for name, value in spec.parameters.items():
                assert rec.parameters[key][name] == value, name
            assert (analysis.result_dir / "validity.json").is_file()
            assert analysis.summary["validity"] == entry["result"]["validity"]


def _tree(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): _sha(p) for p in sorted(root.rglob("*")) if p.is_file()}


def test_derived_trials_regenerate_bit_for_bit(tmp_path):
    out = tmp_path / "proj"
    trial = SampleTrial("tiny_erect", "character1", "erect", 5)
    derived = (
        SampleDerived("tiny-scale0.9", "tiny_erect", "retarget", {"scale": 0.9}, "smaller"),
        SampleDerived("tiny-step1.2", "tiny_erect", "interpolate", {"step_length": 1.2},
                      "longer steps"),
        SampleDerived("tiny-resynth", "tiny_erect", "resynthesize", {"cycles": 1},
                      "its own body"),
    )
    # 2.2 cycles: a resynthesis needs a whole gait cycle between two strikes of a foot
    summary = run_job(build_sample_project(out, trials=(trial,), cycles=2.2,
                                           derived=derived))
    first = _tree(out)
    assert [d["name"] for d in summary["derived"]] == [d.name for d in derived]
    with Project.open(out, repair=False) as project:
        assert [(t.name, t.kind) for t in project.trials()] == [
            ("tiny_erect", "capture"), ("tiny-scale0.9", "retargeted"),
            ("tiny-step1.2", "interpolated"), ("tiny-resynth", "resynthesized")]
        index = json.loads((out / "truth" / "index.json").read_text())
        _check_derived(project, index["derived"], derived)
        assert project.verify().ok
    readme = (out / "README.md").read_text()
    assert "## Derived trials" in readme and "| tiny-resynth | resynthesized |" in readme
    # the same folder again: every byte the same, the database's included
    run_job(build_sample_project(out, force=True, trials=(trial,), cycles=2.2,
                                 derived=derived))
    assert _tree(out) == first


def test_derived_trials_need_their_parent(tmp_path):
    from gaitlab.errors import ParameterError

    bad = SampleDerived("x", "not_a_trial", "retarget", {"scale": 0.9})
    with pytest.raises(ParameterError, match="not_a_trial"):
        run_job(build_sample_project(tmp_path / "p", trials=TRIALS[:1], derived=(bad,)))
    assert not (tmp_path / "p").exists()


def test_build_a_small_project(tmp_path):
    out = tmp_path / "proj"
    trial = SampleTrial("tiny_bent", "character2", "bent", 7)
    summary = run_job(build_sample_project(out, trials=(trial,), cycles=1.5))
    assert summary["trials"][0]["import"]["plate_cop_error_max_m"] < 0.002
    assert not (out / ".staging").exists()
    with Project.open(out, repair=False) as project:
        (rec,) = project.trials()
        assert rec.name == "tiny_bent" and rec.subject == "character2"
        assert project.subject("character2").mass_kg == 69.7
        assert set(rec.tags) == {"bent", "character2", "synthetic"}
        assert project.verify().ok
        # nothing records where the project was built: it regenerates bit for bit anywhere
        assert rec.source_path == ".staging/tiny_bent.c3d"
        assert project.load_capture(rec).metadata.source_path == ".staging/tiny_bent.c3d"
    assert str(tmp_path) not in (out / "gaitlab.db").read_bytes().decode("latin-1")
    arrays, info = load_truth(out, "tiny_bent")
    assert info["checks"]["root_residual_force_max_n"] < 1e-6
    assert info["checks"]["stance_slide_m"] < 0.005
    assert info["checks"]["sole_penetration_m"] < 0.002
    knee = arrays["joint_angles_knee_r_rad"]
    assert np.degrees(-knee[:, 0].max()) < 0  # never hyperextended
    # the crouch: the stance knee stays flexed
    from gaitlab.synthesis.sample_physics import anatomical

    flex = np.degrees(anatomical("knee_r", knee))[:, 0]
    stance = arrays["load_share_right"] > 0.5
    assert flex[stance].min() > 20


def test_cli_refuses_to_overwrite(tmp_path, capsys):
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine")
    assert main(["sample", str(busy)]) == 1
    assert "not empty" in capsys.readouterr().err
    assert main(["sample", str(busy), "--force"]) == 1  # not a project: never removed
    assert "not a gaitlab project" in capsys.readouterr().err
    assert (busy / "notes.txt").read_text() == "mine"


def test_gait_is_counter_balanced(short):
    """Arms, trunk and the centre of mass's surge and sway counter-balance the legs: the
    whole-body angular momentum about the centre of mass stays in measured walking's range
    (Herr & Popovic 2008; the real subject01_walk1 comes out at 1.8 / 1.6 / 0.9 kg·m²/s
    RMS), and the centre of pressure stays under the foot."""
    res, _ = short
    checks = res.info["checks"]
    rms = checks["angular_momentum_rms_kg_m2_s"]
    assert rms["y"] < 2.5 and rms["x"] < 1.5 and rms["z"] < 1.5  # was 4.8 / 1.2 / 1.4
    assert max(checks["cop_outside_sole_max_m"].values()) < 0.04  # was 0.18 m
    tr = res.truth
    from gaitlab.synthesis.sample_physics import anatomical

    hip = np.degrees(anatomical("hip_r", tr["joint_angles_hip_r_rad"]))[:, 0]
    shoulder = np.degrees(anatomical("shoulder_r", tr["joint_angles_shoulder_r_rad"]))[:, 0]
    assert np.corrcoef(hip, shoulder)[0, 1] < -0.7  # the arm swings opposite to the leg
    assert 30 < np.ptp(shoulder) < 50  # deg, physiological arm swing


def test_angular_momentum_is_mujocos(short):
    import mujoco

    from gaitlab.synthesis.sample_physics import _qpos, build_model

    res, _ = short
    mo = res.motion
    model = build_model(res.character)
    d = mujoco.MjData(model)
    t = np.linspace(0.2, 1.2, 7)
    _, ours = mo.angular_momentum(t)
    h = 1e-4
    q0, _ = _qpos(model, mo, t)
    qm, _ = _qpos(model, mo, t - h)
    qp, _ = _qpos(model, mo, t + h)
    a, b = np.empty(model.nv), np.empty(model.nv)
    for i in range(t.size):
        mujoco.mj_differentiatePos(model, a, h, qm[i], q0[i])
        mujoco.mj_differentiatePos(model, b, h, q0[i], qp[i])
        d.qpos[:], d.qvel[:] = q0[i], 0.5 * (a + b)
        mujoco.mj_forward(model, d)
        mujoco.mj_subtreeVel(model, d)
        assert np.allclose(ours[i], d.subtree_angmom[1], atol=1e-4)
