"""``gaitlab analyze --osim``: subject01_walk1's joint moments in the joint definitions of
its scaled OpenSim model (subject01_simbody.osim), against OpenSim's InverseDynamicsTool
(opensim_inverse_dynamics.sto, 0.4-1.6 s, measured GRF).

Targets (issue 4): hip, knee and ankle flexion RMSE <= 0.15 N·m/kg and r >= 0.9, both
sides.  Without the model (gaitlab's marker-defined joints, see
tests/test_analysis_dynamics_walk1.py) the hips (0.199 / 0.206) and the left knee (0.220)
miss them; with it every one is met.  Nothing here is tuned to the reference moments:
the model is placed on the markers by plain least squares (every marker weighing the
same) and gaitlab's joint loads are only taken about the model's joints.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gaitlab.analysis.analyze import AnalysisSettings, analyze
from gaitlab.cli.main import main
from gaitlab.evaluation.comparisons import compare_moments
from gaitlab.io import read_capture
from gaitlab.io.mot_reader import read_opensim_motion
from gaitlab.jobs import run_job
from gaitlab.model.opensim_model import read_osim

MASS = 72.6
FLEXION = [f"{c}_{s}_moment" for c in ("hip_flexion", "knee_angle", "ankle_angle")
           for s in "rl"]


def _folder(shared_data: Path) -> Path:
    return shared_data / "opensim-gait2354"


@pytest.fixture(scope="module")
def with_model(shared_data, tmp_path_factory) -> Path:
    """The command line with --osim (and the trial's GRF, ExternalLoads, static trial)."""
    f = _folder(shared_data)
    out = tmp_path_factory.mktemp("walk1_osim")
    code = main(["analyze", str(f / "subject01_walk1.trc"), "--out", str(out), "--static",
                 str(f / "subject01_static.trc"), "--grf", str(f / "subject01_walk1_grf.mot"),
                 "--external-loads", str(f / "subject01_walk1_grf.xml"), "--osim",
                 str(f / "subject01_simbody.osim"), "--no-plots", "--json"])
    assert code == 0
    return out


@pytest.fixture(scope="module")
def without_model(shared_data, tmp_path_factory) -> Path:
    """The same analysis without the model (only the files OpenSim's tools write)."""
    f = _folder(shared_data)
    out = tmp_path_factory.mktemp("walk1_default")
    run_job(analyze(f / "subject01_walk1.trc", AnalysisSettings(
        out_dir=out, static=f / "subject01_static.trc", grf=f / "subject01_walk1_grf.mot",
        external_loads=f / "subject01_walk1_grf.xml", plots=False, outputs="motion")))
    return out


@pytest.fixture(scope="module")
def opensim_id(shared_data):
    return read_opensim_motion(_folder(shared_data) / "opensim_inverse_dynamics.sto")


def _against_opensim(sto: Path, opensim_id, names=FLEXION):
    got = read_opensim_motion(sto)
    return compare_moments(got.time, {n: got[n] for n in names}, opensim_id.time,
                           {n: opensim_id[n] for n in names}, MASS, names=names,
                           window_s=(0.4, 1.6))


def test_flexion_moments_against_opensim(with_model, without_model, opensim_id):
    """Reached with the model (RMSE N·m/kg, r): hip 0.100 (0.960) / 0.118 (0.944), knee
    0.037 (0.994) / 0.124 (0.970), ankle 0.018 (1.000) / 0.032 (0.999), right / left;
    without it: hip 0.199 / 0.206, knee 0.097 / 0.220, ankle 0.027 / 0.043.

    Why the left knee stays the furthest: the reference file's own left knee moment
    (see tests/test_analysis_dynamics_walk1.py: re-running OpenSim 4.6 on the shipped
    files gives a left knee 8.6 N·m RMS from it, the other moments within 2 N·m).
    """
    cmp_ = _against_opensim(with_model / "inverse_dynamics_measured.sto", opensim_id)
    for name in FLEXION:  # the target, every one
        assert cmp_.rmse_per_kg(name) <= 0.15 and cmp_.r(name) >= 0.9, name
    reached = {"hip_flexion_r_moment": (0.11, 0.95), "hip_flexion_l_moment": (0.13, 0.93),
               "knee_angle_r_moment": (0.045, 0.99), "knee_angle_l_moment": (0.135, 0.96),
               "ankle_angle_r_moment": (0.025, 0.995), "ankle_angle_l_moment": (0.04, 0.995)}
    for name, (rmse, r) in reached.items():
        assert cmp_.rmse_per_kg(name) < rmse and cmp_.r(name) > r, name
    base = _against_opensim(without_model / "inverse_dynamics_measured.sto", opensim_id)
    for name in ("hip_flexion_r_moment", "hip_flexion_l_moment", "knee_angle_r_moment",
                 "knee_angle_l_moment"):
        assert cmp_.rmse_per_kg(name) < base.rmse_per_kg(name) - 0.04, name
    # the other two hip coordinates take the model's axes too, and are no worse
    others = ["hip_adduction_r_moment", "hip_adduction_l_moment", "hip_rotation_r_moment",
              "hip_rotation_l_moment"]
    cmp_o = _against_opensim(with_model / "inverse_dynamics_measured.sto", opensim_id, others)
    base_o = _against_opensim(without_model / "inverse_dynamics_measured.sto", opensim_id,
                              others)
    for name in others:
        assert cmp_o.rmse_per_kg(name) < base_o.rmse_per_kg(name) + 0.005, name


def _columns(sto: Path) -> dict[str, list[str]]:
    lines = sto.read_text().splitlines()
    h = lines.index("endheader")
    names = lines[h + 1].split("\t")
    rows = [ln.split("\t") for ln in lines[h + 2:]]
    return {n: [r[k] for r in rows] for k, n in enumerate(names)}


def test_only_the_model_joints_change(with_model, without_model):
    """Both inverse-dynamics files carry the model's hip, knee and ankle moments; every
    other column (pelvis residuals, lumbar, arms, the 38-dof knees' and ankles' other
    components) is gaitlab's own, to the last digit."""
    summary = json.loads((with_model / "summary.json").read_text())
    taken = set(summary["osim_model"]["columns"])
    assert taken == {f"{c}_{s}_moment" for s in "rl" for c in (
        "hip_flexion", "hip_adduction", "hip_rotation", "knee_angle", "ankle_angle")}
    for name in ("inverse_dynamics.sto", "inverse_dynamics_measured.sto"):
        a, b = _columns(with_model / name), _columns(without_model / name)
        assert list(a) == list(b), name
        for col in a:
            if col in taken:
                assert a[col] != b[col], (name, col)
            else:
                assert a[col] == b[col], (name, col)


def test_records(with_model):
    """summary.json and model.json say which model and which joints took its geometry."""
    summary = json.loads((with_model / "summary.json").read_text())
    model = json.loads((with_model / "model.json").read_text())
    rec = summary["osim_model"]
    assert model["osim_model"] == rec
    assert rec["path"].endswith("subject01_simbody.osim") and rec["mass_kg"] == 72.6
    assert rec["joints"] == {j: j for j in ("hip_r", "knee_r", "ankle_r", "hip_l", "knee_l",
                                            "ankle_l")}
    ik = rec["inverse_kinematics"]
    assert len(ik["markers"]) == 31 and "knee_angle_l" in ik["coordinates_solved"]
    assert 15 < ik["marker_rms_mm"] < 25  # reached 19.4 mm
    for doc in (summary, model):
        assert doc["settings"]["osim_model"] == rec["path"]
    assert any("joint definitions of subject01_simbody.osim" in a
               for a in model["assumptions"])


def test_progress_and_cancel_in_the_model_step(shared_data, monkeypatch,
                                                ik_blocks_solved):
    """The analysis yields the inverse kinematics' steps, block by block, and the model
    joints', within its model step (its expected share of the bar, model_share: 0.048
    on these 151 frames, from 0.8 of the rest), its fractions never going back;
    cancelled at the first of them, it stops there: one block solved."""
    from gaitlab.analysis.model_joints import model_share
    from gaitlab.errors import JobCancelled
    from gaitlab.model import opensim_ik

    f = _folder(shared_data)
    settings = AnalysisSettings(static=f / "subject01_static.trc",
                                grf=f / "subject01_walk1_grf.mot", plots=False,
                                osim_model=f / "subject01_simbody.osim", outputs="motion")
    monkeypatch.setattr(opensim_ik, "BLOCK", 80)
    steps = []
    run_job(analyze(f / "subject01_walk1.trc", settings), steps.append)
    fractions = [s.fraction for s in steps]
    assert fractions == sorted(fractions)
    share = model_share(read_osim(f / "subject01_simbody.osim"),
                        read_capture(f / "subject01_walk1.trc").markers)
    assert 0.045 < share < 0.05
    lo = 0.8 * (1 - share) / 0.95
    ik = [(s.fraction, s.message) for s in steps if s.message.startswith("inverse kin")]
    assert ik == [(pytest.approx(lo + 0.9 * share * 80 / 151), "inverse kinematics: 80 "
                   "of 151 frames"), (pytest.approx(lo + 0.9 * share),
                                      "inverse kinematics: 151 of 151 frames")]
    assert steps[fractions.index(ik[0][0]) - 1].message == "the OpenSim model's joints"
    # then the joints located, one step each (up to the next analysis step's 0.85)
    located = [s for s in steps if s.message.endswith(" located")]
    assert [s.message for s in located] == [f"the model's {j} located" for j in (
        "hip_r", "knee_r", "ankle_r", "hip_l", "knee_l", "ankle_l")]
    assert located[-1].fraction == pytest.approx(lo + share)
    solved = ik_blocks_solved
    solved.clear()  # (only the blocks of the run cancelled below)
    seen = []
    with pytest.raises(JobCancelled):
        run_job(analyze(f / "subject01_walk1.trc", settings), seen.append,
                lambda: bool(seen) and seen[-1].message.startswith("inverse kin"))
    assert solved == [80] and seen[-1].message == "inverse kinematics: 80 of 151 frames"


def test_a_capture_that_cannot_place_the_model_is_refused_before_the_work(shared_data):
    """gait-raw.c3d (Helen Hayes labels) with the gait2354 model: refused at the markers
    step, before any centre or angle is computed, naming the model, the capture and the
    pelvis markers the model needs."""
    from gaitlab.errors import ModelReadError

    f = _folder(shared_data)
    steps = []
    with pytest.raises(ModelReadError) as info:
        run_job(analyze(shared_data / "c3d-org" / "gait-raw.c3d", AnalysisSettings(
            osim_model=f / "subject01_simbody.osim", plots=False)), steps.append)
    text = str(info.value)
    assert text.startswith(str(f / "subject01_simbody.osim"))
    assert "gait-raw.c3d has 0 of the root body pelvis's markers (R.ASIS, L.ASIS, " in text
    assert "LASI" in text  # the capture's own labels, to see the naming difference
    assert [s.message for s in steps] == ["reading", "markers"]


def test_model_ik_against_opensim(with_model, shared_data):
    """model_ik.mot: the model's coordinates from gaitlab's IK, as OpenSim's IK writes
    them (inDegrees=yes, time and the model's coordinates in its order, angles in
    degrees, translations m), read back with gaitlab's own reader; against OpenSim's IK
    of the trial (subject01_walk1_ik.mot, 0.4-1.6 s).  Reached (RMS, degrees; m): pelvis
    tilt 7.73, list 2.20, rotation 1.23, tx / ty / tz 0.003 / 0.005 / 0.004; hip flexion
    8.85 / 8.53, adduction 2.24 / 1.78, rotation 4.22 / 4.97, knee 1.95 / 1.50, ankle 1.93
    / 1.51 (right / left).  The pelvis tilt and the hip flexion are the equal weights'
    (OpenSim's setup holds the pelvis markers tighter: tests/test_opensim_ik.py)."""
    got = read_opensim_motion(with_model / "model_ik.mot")
    ref = read_opensim_motion(_folder(shared_data) / "subject01_walk1_ik.mot")
    assert got.in_degrees is True and got.columns == ref.columns and got.n_rows == 151
    text = (with_model / "model_ik.mot").read_text().splitlines()
    assert text[:5] == ["Coordinates", "version=1", "nRows=151", "nColumns=24",
                        "inDegrees=yes"]
    window = (got.time >= 0.4 - 1e-9) & (got.time <= 1.6 + 1e-9)
    rms = {}
    for c in ref.columns[1:]:
        diff = got[c][window] - np.interp(got.time[window], ref.time, ref[c])
        rms[c] = float(np.sqrt(np.mean(diff ** 2)))
    limits = {"pelvis_tilt": (7.0, 8.2), "pelvis_list": (1.8, 2.6),
              "pelvis_rotation": (0.9, 1.6), "pelvis_tx": (0.0, 0.005),
              "pelvis_ty": (0.0, 0.007), "pelvis_tz": (0.0, 0.005),
              "hip_flexion_r": (8.2, 9.4), "hip_flexion_l": (8.0, 9.1),
              "hip_adduction_r": (1.9, 2.6), "hip_adduction_l": (1.4, 2.1),
              "hip_rotation_r": (3.7, 4.7), "hip_rotation_l": (4.5, 5.5),
              "knee_angle_r": (1.6, 2.3), "knee_angle_l": (1.2, 1.8),
              "ankle_angle_r": (1.6, 2.3), "ankle_angle_l": (1.2, 1.8)}
    for c, (lo, hi) in limits.items():
        assert lo <= rms[c] <= hi, (c, rms[c])
    assert rms["mtp_angle_r"] == 0.0  # no marker on the toes: the default, as OpenSim's
    # joint_angles.mot stays gaitlab's own angles (another pelvis definition)
    ours = read_opensim_motion(with_model / "joint_angles.mot")
    assert not np.allclose(ours["hip_flexion_r"], got["hip_flexion_r"], atol=0.5)


def test_model_ik_marker_errors(with_model):
    """summary.json's model_ik: the marker errors per frame summed up as OpenSim reports
    them (RMS, largest and its marker, m); reached 19.4 mm RMS on average, 74 mm at
    most, the right acromion the furthest in every frame (the shoulders' markers against
    a model without arms that move)."""
    summary = json.loads((with_model / "summary.json").read_text())
    e = summary["model_ik"]["marker_error"]
    assert summary["model_ik"]["file"] == "model_ik.mot" and "model_ik.mot" in summary["files"]
    assert e["frames"] == 151 and e["frames_not_placed"] == 0
    assert 0.018 < e["rms_m"]["mean"] < 0.021 and e["rms_m"]["mean"] < e["rms_m"]["max"]
    assert abs(e["rms_m"]["mean"] * 1000
               - summary["osim_model"]["inverse_kinematics"]["marker_rms_mm"]) < 0.01
    assert 0.06 < e["max_m"]["mean"] < e["max_m"]["max"] < 0.08
    assert e["max_m"]["marker"] == "R.Acromium" and 0 <= e["max_m"]["time_s"] <= 2.5
    assert e["most_often_largest"] == {"marker": "R.Acromium", "frames": 151}
    assert list(e["worst_markers_rms_m"])[:2] == ["R.Acromium", "L.Acromium"]
    from gaitlab.cli.commands.analyze import _model_ik_line

    assert _model_ik_line(summary) == (
        f"  model IK (model_ik.mot): marker error RMS {1000 * e['rms_m']['mean']:.1f} mm "
        f"(mean over 151 frames), max {1000 * e['max_m']['max']:.1f} mm (R.Acromium at "
        f"{e['max_m']['time_s']:.3f} s); most often the largest: R.Acromium")


def test_the_model_step_takes_its_expected_share_of_the_bar(shared_data):
    """The model step's share of the progress bar grows with the frames (its inverse
    kinematics' cost does, the rest of an analysis' less), towards the two-thirds it
    takes of a long capture's time: model_share 0.048 at 151 frames, 0.30 at 1,510,
    ~0.61 at 15,100 (measured there: the IK 2.4 of 4.2 s, 0.57).  On the trial tiled
    ten times the analysis' fractions still only grow, the IK's span is that share."""
    from dataclasses import replace

    from gaitlab.analysis.model_joints import model_share

    f = _folder(shared_data)
    model = read_osim(f / "subject01_simbody.osim")
    cap = read_capture(f / "subject01_walk1.trc")
    shares = []
    for reps in (1, 10, 100, 400):
        m = cap.markers
        shares.append(model_share(model, replace(m, positions=np.concatenate(
            [m.positions] * reps))))
    assert shares == sorted(shares) and 0.045 < shares[0] < 0.05
    assert 0.25 < shares[1] < 0.35 and 0.55 < shares[2] < 0.65 and shares[3] < 0.7
    long = replace(cap, markers=replace(cap.markers, positions=np.concatenate(
        [cap.markers.positions] * 10)))
    steps = []
    run_job(analyze(long, AnalysisSettings(static=f / "subject01_static.trc", plots=False,
                                           osim_model=f / "subject01_simbody.osim",
                                           outputs="motion")), steps.append)
    fractions = [s.fraction for s in steps]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    start = next(s.fraction for s in steps if s.message == "the OpenSim model's joints")
    end = [s.fraction for s in steps if s.message.endswith(" located")][-1]
    assert end - start == pytest.approx(shares[1])
    ik = [s.fraction for s in steps if s.message.startswith("inverse kinematics")]
    assert len(ik) == 2 and ik[-1] == pytest.approx(start + 0.9 * shares[1])
