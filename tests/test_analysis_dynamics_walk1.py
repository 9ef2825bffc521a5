"""``gaitlab analyze`` with dynamics on the treadmill trial subject01_walk1 (72.6 kg).

Every contact of this trial lands on one of its two plates, so the ground reactions
estimated from the kinematics (support from the markers, never from the plates) are
compared with the measured ones per foot over the whole trial, with the method's
statistics; the joint moments computed with the measured reactions are compared with
OpenSim's InverseDynamicsTool (opensim_inverse_dynamics.sto, 0.4-1.6 s).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gaitlab.analysis.analyze import AnalysisSettings, analyze
from gaitlab.analysis.dynamics_stage import run_dynamics
from gaitlab.analysis.generalized_forces import dof_axes
from gaitlab.cli.main import main
from gaitlab.dynamics import (
    ConstrainedLeastSquares,
    MethodMinimumNorm,
    SmoothTransition,
)
from gaitlab.evaluation.comparisons import compare_moments
from gaitlab.io import read_capture
from gaitlab.io.mot_reader import read_grf_file, read_opensim_motion
from gaitlab.jobs import run_job
from gaitlab.model.joint_centres import pelvis_frame
from gaitlab.model.opensim_model import read_osim

MASS = 72.6
FLEXION = [f"{c}_{s}_moment" for c in ("hip_flexion", "knee_angle", "ankle_angle")
           for s in "rl"]


def _folder(shared_data: Path) -> Path:
    return shared_data / "opensim-gait2354"


@pytest.fixture(scope="module")
def walk1(shared_data, tmp_path_factory):
    """The full analysis (with its GRF file and ExternalLoads), files and plots."""
    f = _folder(shared_data)
    out = tmp_path_factory.mktemp("walk1")
    settings = AnalysisSettings(out_dir=out, static=f / "subject01_static.trc",
                                grf=f / "subject01_walk1_grf.mot",
                                external_loads=f / "subject01_walk1_grf.xml")
    result = run_job(analyze(f / "subject01_walk1.trc", settings))
    return result, out


@pytest.fixture(scope="module")
def walk1_cli(shared_data, tmp_path_factory):
    """The command line, --grf without ExternalLoads: feet by centre-of-pressure proximity."""
    f = _folder(shared_data)
    out = tmp_path_factory.mktemp("walk1_cli")
    code = main(["analyze", str(f / "subject01_walk1.trc"), "--out", str(out), "--static",
                 str(f / "subject01_static.trc"), "--grf", str(f / "subject01_walk1_grf.mot"),
                 "--no-plots", "--json"])
    assert code == 0
    return out


def test_output_files(walk1, walk1_cli):
    result, out = walk1
    for name in ("model.json", "joint_angles.mot", "support.csv", "grf_estimated.mot",
                 "grf_estimated.xml", "inverse_dynamics.sto", "inverse_dynamics_measured.sto",
                 "summary.json", "grf.png", "joint_torques.png"):
        assert (out / name).is_file(), name
    for png in ("grf.png", "joint_torques.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not (walk1_cli / "grf.png").exists()
    # support.csv: one row per frame of joint_angles.mot
    lines = (out / "support.csv").read_text().splitlines()
    assert lines[0] == "time_s,right_contact,left_contact,phase"
    mot = read_opensim_motion(out / "joint_angles.mot")
    assert len(lines) - 1 == mot.n_rows == 151
    rows = [ln.split(",") for ln in lines[1:]]
    assert {r[3] for r in rows} == {"double", "single_right", "single_left"}
    for r in rows:
        both = r[1] == "1" and r[2] == "1"
        assert both == (r[3] == "double")


def test_estimated_grf_file_reads_back_in_the_input_axes(walk1, shared_data):
    result, out = walk1
    plates = read_grf_file(out / "grf_estimated.mot")  # sets found from the column names
    assert {p.foot for p in plates} == {"right", "left"}
    text = (out / "grf_estimated.mot").read_text()
    header = text.split("endheader")[1].split()[:19]
    assert header[0] == "time"
    for s in "rl":
        for stem in (f"ground_force_{s}_v", f"ground_force_{s}_p", f"ground_torque_{s}_"):
            for a in "xyz":
                assert stem + a in header
    # The TRC's lab is Y up: the vertical force is vy, body weight on average.
    total_vy = sum(p.force[:, 1] for p in plates)
    assert np.mean(total_vy) == pytest.approx(MASS * 9.81, rel=0.03)
    assert np.abs(sum(p.force[:, 2] for p in plates)).mean() < 0.1 * MASS * 9.81
    # ... and it matches the measured file, force set by force set.
    f = _folder(shared_data)
    measured = {p.foot: p for p in read_grf_file(f / "subject01_walk1_grf.mot",
                                                 f / "subject01_walk1_grf.xml")}
    for p in plates:
        m = measured[p.foot]
        vy = np.interp(p.time, m.time, m.force[:, 1])
        assert np.sqrt(np.mean((p.force[:, 1] - vy) ** 2)) / MASS < 0.4
    assert "calcn_r" in (out / "grf_estimated.xml").read_text()


def test_summary(walk1):
    result, out = walk1
    s = json.loads((out / "summary.json").read_text())
    assert s == json.loads(json.dumps(result.summary))
    # mass: the plates', over whole gait cycles (the OpenSim model's is 72.6 kg)
    assert s["mass"]["source"].startswith("plates: mean vertical force over")
    assert s["mass"]["kg"] == pytest.approx(MASS, abs=0.3)
    assert set(s["timings_s"]) >= {"read", "model", "kinematics", "dynamics"}
    assert all(v >= 0 for v in s["timings_s"].values()) and s["timings_s"]["read"] > 0
    ph = s["phases"]
    assert ph["treadmill"] and ph["ground_velocity_m_s"][0] == pytest.approx(-1.12, abs=0.05)
    assert ph["shares"]["none"] == 0 and 0.2 < ph["shares"]["double"] < 0.35
    assert s["grf_vs_measured"]["mode"] == "every contact measured"
    stats = s["grf_vs_measured"]["per_foot"]["right"]["statistics"]
    for key in ("rms_p", "euclidean_average", "correlation_average",
                "derivative_difference"):
        assert stats[key] is not None
    # residuals against OpenSim's guideline (RMS residual force 5-15 N for good data)
    res = s["residuals"]["measured"]
    assert max(res["force_rms_n"]) < 30
    names = [c["name"] for c in res["checks"]]
    assert "RMS residual force (N)" in names
    # contact timing against the plates (instants interpolated between the 60 Hz frames):
    # every event matched, within 15 ms (reached: 13 ms at worst, 5 ms on average)
    timing = s["contact_timing_vs_plates"]
    errors = []
    for side in ("right", "left"):
        for kind in ("strike", "off"):
            t = timing[side][kind]
            assert t["matched"] >= 2 and t["missed"] == 0
            assert t["max_abs_ms"] < 15
            errors += t["errors_ms"]
    assert np.mean(np.abs(errors)) < 8
    # validity of the estimated gait: double hump, peaks above weight, stance and DS
    verdicts = {c["name"]: c["verdict"] for c in s["validity"]}
    assert set(verdicts.values()) == {"pass"}, verdicts
    assert {c["name"]: c["verdict"] for c in s["validity_measured"]} == verdicts


def test_grf_accuracy_against_the_plates(walk1, walk1_cli):
    """Targets: vertical RMSE <= 0.35 N/kg and r >= 0.98; AP and ML RMSE <= 0.25 N/kg.

    Reached (default split, whole trial): right AP 0.142, ML 0.103, vertical 0.277
    (r 0.998); left AP 0.179, ML 0.105, vertical 0.205 (r 0.999).
    """
    result, _ = walk1
    per_foot = result.dynamics.per_foot
    for side, (ap, ml, v) in {"right": (0.16, 0.11, 0.30), "left": (0.2, 0.11, 0.23)}.items():
        c = per_foot[side]
        rmse = c.rmse_n_per_kg
        assert rmse[0] < ap and rmse[1] < ml and rmse[2] <= v, (side, rmse)
        assert c.r[2] > 0.997
        assert c.stats.correlation_average > 0.95
    # The same with the feet assigned by proximity (no ExternalLoads) from the CLI.
    cli = json.loads((walk1_cli / "summary.json").read_text())["grf_vs_measured"]
    assert {a["by"] for a in cli["assignments"]} == {"proximity"}
    for side in ("right", "left"):
        got = cli["per_foot"][side]["components"]
        assert got["vertical"]["rmse_n_per_kg"] == pytest.approx(
            per_foot[side].rmse_n_per_kg[2], abs=1e-6)


def test_default_split_is_the_most_accurate(walk1, shared_data):
    """Each split against the plates (vertical and anterior-posterior, N/kg, both feet)."""
    result, _ = walk1
    dyn = result.dynamics
    plates = read_capture(_folder(shared_data) / "subject01_walk1.trc",
                          grf=_folder(shared_data) / "subject01_walk1_grf.mot",
                          external_loads=_folder(shared_data) / "subject01_walk1_grf.xml"
                          ).canonical_plates()
    scores = {}
    for name, dist in {"method": MethodMinimumNorm(), "constrained": ConstrainedLeastSquares(),
                       "hybrid": SmoothTransition(mode="hybrid"),
                       "share": SmoothTransition(mode="share"),
                       "default": SmoothTransition()}.items():
        d = run_dynamics(dyn.body, dyn.support, result.angles.skeleton, result.angles.q,
                         result.segment_rotation, plates, distribution=dist)
        scores[name] = np.array([d.per_foot[s].rmse_n_per_kg for s in ("right", "left")])
    best_v = min(v[:, 2].max() for v in scores.values())
    best_ap = min(v[:, 0].max() for v in scores.values())
    assert scores["default"][:, 2].max() == pytest.approx(best_v, abs=1e-9)
    assert scores["default"][:, 0].max() == pytest.approx(best_ap, abs=0.005)
    # recorded: vertical method ~0.55, constrained ~0.41, smooth (any mode) 0.28/0.21;
    # anterior-posterior hybrid ~0.31, share ~0.43, default 0.14/0.18
    assert scores["method"][:, 2].min() > 0.45 and scores["constrained"][:, 2].min() > 0.35
    assert scores["hybrid"][:, 0].min() > 0.28 and scores["share"][:, 0].min() > 0.4


def test_generalized_forces_are_the_joint_axes_projection(walk1):
    """Power balance at every joint: sum_k Q_k dq_k/dt = tau . (w_child - w_parent).

    This holds for generalized forces (Q = J^T tau) and fails for lab-axis components.
    """
    result, _ = walk1
    dyn = result.dynamics
    skel = result.angles.skeleton
    q = result.angles.q
    qd = np.gradient(q, 1 / result.rate_hz, axis=0)
    col = {c: i for i, c in enumerate(skel.coordinates)}
    axes = dof_axes(skel, q)
    rot = result.segment_rotation
    inner = slice(5, -5)
    for joint in ("hip_r", "knee_l", "ankle_r", "lumbar", "shoulder_l"):
        j = skel.joint(joint)
        tau = dyn.loads.joints[joint].torque
        w_rel = sum(axes[c] * qd[:, col[c], None] for c in j.coordinates)
        # the relative angular velocity from the coordinates is the segments' own
        w_seg = (result.segment_angular_velocity[j.child]
                 - result.segment_angular_velocity[j.parent])
        assert np.abs(w_rel - w_seg)[inner].max() < 0.05 * np.abs(w_seg)[inner].max() + 0.05
        power_q = sum(dyn.generalized[f"{n}_moment"] * qd[:, col[c]] * (
            -1.0 if (joint.endswith("_l") and k > 0) else 1.0)
            for k, (n, c) in enumerate(zip(j.spec.coordinates, j.coordinates, strict=False)))
        power_t = np.einsum("ni,ni->n", tau, w_rel)
        np.testing.assert_allclose(power_q[inner], power_t[inner], atol=1e-6 * np.abs(
            power_t).max() + 1e-9)
    assert rot["pelvis"].shape[1:] == (3, 3)


@pytest.fixture(scope="module")
def opensim_id(shared_data):
    return read_opensim_motion(_folder(shared_data) / "opensim_inverse_dynamics.sto")


def _against_opensim(result, opensim_id, which="generalized_measured"):
    gen = getattr(result.dynamics, which)
    return compare_moments(result.time, gen, opensim_id.time,
                           {n: opensim_id[n] for n in FLEXION}, MASS, names=FLEXION,
                           window_s=(0.4, 1.6))


def test_joint_moments_against_opensim(walk1, opensim_id):
    """Targets RMSE <= 0.15 N·m/kg, r >= 0.9 for hip, knee and ankle flexion.

    With gaitlab's own (model-free, marker-defined) joints, reached: ankle 0.027/0.043
    (r 0.999/0.998), right knee 0.097 (r 0.986) -- on target; hip 0.199/0.206 (r 0.85),
    left knee 0.220 (r 0.89) -- not.  With the subject's scaled OpenSim model
    (``--osim subject01_simbody.osim``, tests/test_analysis_osim_walk1.py) every one is
    met: hip 0.100/0.118 (r 0.960/0.944), knee 0.037/0.124 (r 0.994/0.970), ankle
    0.018/0.032 (r 1.000/0.999).  Why the defaults differ (measured against OpenSim 4.6
    on the same model, IK and GRF files; OpenSim is not a dependency):

    * hip: not the projection -- gaitlab's hip_flexion axis is the pelvis z axis, within
      2.8 degrees of the model's, and projecting gaitlab's hip torques on the model's
      axis changes the RMSE by < 0.015.  It is the hip centre: Harrington et al. (2007)
      from the ASIS and sacrum markers puts it 35-39 mm in front of, 11-16 mm above and
      8 mm lateral to the scaled generic model's own centre relative to the same
      markers (30-33 mm in front of it in the lab, after OpenSim's IK pose).  Taken
      about the model's centre, gaitlab's torques give 0.090/0.100 (r 0.965/0.952); with
      the model's centre in the analysis, see the next test; ``--osim`` takes them about
      the model's hip as its inverse kinematics places it (0.100/0.118).
    * knee: OpenSim's knee is a moving-centre joint (the tibia translates 1.3 cm per
      radian of knee angle, adding F . dp/dq to knee_angle_moment) and its axis is the
      femur's z axis, 3 (right) and 5.5 (left) degrees from gaitlab's marker-defined
      axes; with the model's axis, centre and coupling applied to gaitlab's knee loads,
      0.035 right, 0.121 left in OpenSim's IK pose, 0.037 / 0.124 in ``--osim``'s own.
      The left-only rest is the reference file: OpenSim 4.6's
      InverseDynamicsTool re-run on the shipped model, IK, GRF and ExternalLoads (6 Hz,
      muscles excluded) reproduces opensim_inverse_dynamics.sto within 0.2-2 N·m RMS
      for the other hip, knee, ankle and lumbar moments but differs by 8.6 N·m RMS
      (mean 6 N·m) on knee_angle_l_moment; in stance, about the model's own knee centre
      and axis (with its coupling), the file's left knee moment lies 12 N·m from the
      quasi-static moment of the measured left reaction (3 N·m on the right).  Against
      that re-run gaitlab's left knee is 0.118 (r 0.962), on target.  gaitlab's own
      knees are symmetric (see :func:`test_knee_moments_are_the_measured_reactions_in_stance`).
    """
    cmp_ = _against_opensim(walk1[0], opensim_id)
    d = cmp_.to_dict()["coordinates"]
    assert set(d) == set(FLEXION)
    for name in ("ankle_angle_r_moment", "ankle_angle_l_moment", "knee_angle_r_moment"):
        assert cmp_.rmse_per_kg(name) <= 0.15 and cmp_.r(name) >= 0.9, name
    assert cmp_.rmse_per_kg("ankle_angle_r_moment") < 0.04
    for name in ("hip_flexion_r_moment", "hip_flexion_l_moment"):
        assert cmp_.rmse_per_kg(name) < 0.22 and cmp_.r(name) > 0.83, name
    assert cmp_.rmse_per_kg("knee_angle_l_moment") < 0.23 and cmp_.r(
        "knee_angle_l_moment") > 0.87
    # every statistic of the method is there
    for v in d.values():
        assert v["rms_p"] is not None and v["derivative_difference"] is not None


def _model_hip_offsets(osim: Path) -> dict[str, list[float]]:
    """The scaled OpenSim model's hip centres in its own ASIS/sacrum markers' pelvis frame,
    as fractions of its ASIS width (the ``pelvis_offset`` centre method's unit).

    From the .osim (:func:`gaitlab.model.opensim_model.read_osim`): the hip joints'
    pelvis offset frames and the pelvis markers' locations, all in the pelvis body
    frame.  No value is tuned to the reference moments.
    """
    model = read_osim(osim)
    markers = model.body_markers("pelvis")
    rot, origin = pelvis_frame(markers["R.ASIS"][None], markers["L.ASIS"][None],
                               markers["V.Sacral"][None])
    width = float(np.linalg.norm(markers["R.ASIS"] - markers["L.ASIS"]))
    out = {}
    for side in "rl":
        frame = model.joint(f"hip_{side}").parent
        assert frame.body == "pelvis" and not frame.orientation.any()
        out[side] = list(rot[0].T @ (frame.translation - origin[0]) / width)
    return out


def test_hip_moment_difference_is_the_hip_centre(shared_data, tmp_path, walk1, opensim_id):
    """With the reference model's own hip centres (relative to the same pelvis markers)
    in place of the Harrington regression, the hip flexion moments meet the target: the
    hip difference is where the two models put the hip, not the torque projection.

    Reached: right 0.094 (r 0.968), left 0.098 (r 0.948), against 0.199 / 0.206 (r 0.85)
    with the regression.  Here the model's centres enter gaitlab's own analysis through
    a marker set (``pelvis_offset``); ``--osim`` instead takes the loads about the
    model's whole joints (centre and axes, the knee's moving centre included) as its
    inverse kinematics places them: hip 0.100 / 0.118 (tests/test_analysis_osim_walk1.py).
    """
    from gaitlab.model.markersets import load_markerset

    f = _folder(shared_data)
    offsets = _model_hip_offsets(f / "subject01_simbody.osim")
    harrington = walk1[0].centres
    pw, pd = harrington.pelvis_width_m, harrington.pelvis_depth_m
    # the two models, relative to the ASIS markers: the model's hip 35-39 mm further back
    back = -offsets["r"][0] * pw - (0.24 * pd + 0.0099)
    assert 0.03 < back < 0.045, back
    text = Path(load_markerset("opensim-gait2354").path).read_text()
    for side in "rl":
        old = f'[centres.hip_{side}]\nmethod = "harrington2007"'
        assert old in text
        x, y, z = offsets[side]
        text = text.replace(old, f'[centres.hip_{side}]\nmethod = "pelvis_offset"\n'
                            f"offset = [{x:.6f}, {y:.6f}, {z:.6f}]")
    ms = tmp_path / "gait2354-model-hip.toml"
    ms.write_text(text)
    res = run_job(analyze(f / "subject01_walk1.trc", AnalysisSettings(
        static=f / "subject01_static.trc", grf=f / "subject01_walk1_grf.mot",
        external_loads=f / "subject01_walk1_grf.xml", markerset=str(ms), plots=False)))
    assert "fixed point of the pelvis frame" in res.model["centres"]["hip_r"]
    cmp_ = _against_opensim(res, opensim_id)
    # reached: right 0.094 (r 0.968), left 0.098 (r 0.948)
    for name in ("hip_flexion_r_moment", "hip_flexion_l_moment"):
        assert cmp_.rmse_per_kg(name) <= 0.11 and cmp_.r(name) >= 0.94, name
    base_cmp = _against_opensim(walk1[0], opensim_id)
    for name in ("ankle_angle_r_moment", "knee_angle_r_moment"):
        assert cmp_.rmse_per_kg(name) == pytest.approx(base_cmp.rmse_per_kg(name), abs=0.01)


def test_knee_moments_are_the_measured_reactions_in_stance(walk1, opensim_id):
    """No side-specific error in gaitlab's knees: where a foot carries more than half the
    weight, each knee's flexion moment is the quasi-static moment of that foot's measured
    reaction about the knee centre on the knee axis, within a few N·m (the foot and shank
    inertia) on both sides.  OpenSim's reference is not symmetric: its left knee lies
    ~20 N·m below gaitlab's in stance, its right ~4 N·m (see the previous test's notes).
    """
    result = walk1[0]
    dyn = result.dynamics
    axes = dof_axes(result.angles.skeleton, result.angles.q)
    t = result.time
    window = (t >= 0.4) & (t <= 1.6)
    offset = {}
    for s, side in (("r", "right"), ("l", "left")):
        gr = dyn.lab.grf[side]
        centre = dyn.lab.loads.joints[f"knee_{s}"].centre
        quasi_static = -np.einsum("ni,ni->n", np.cross(gr.cop - centre, gr.force)
                                  + gr.free_moment, axes[f"knee_{s}.rz"])
        q = dyn.generalized_measured[f"knee_angle_{s}_moment"]
        stance = gr.force[:, 2] > 0.5 * MASS * 9.81
        assert stance.sum() > 60
        diff = (q - quasi_static)[stance]
        # reached: mean -1.2 / -0.9 N·m, at most 3.5 / 2.5 N·m
        assert abs(diff.mean()) < 2.0 and np.abs(diff).max() < 5.0, side
        ref = np.interp(t, opensim_id.time, opensim_id[f"knee_angle_{s}_moment"])
        offset[side] = float(np.mean((ref - q)[stance & window]))
    # reached: right -3.8 N·m, left -19.6 N·m
    assert offset["left"] < -15 and abs(offset["right"]) < 6, offset
