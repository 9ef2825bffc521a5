"""Step length, erect percentile, velocity and blends on the real trial subject01_walk1,
the over-ground capture gait-raw.c3d and the sample project's character1_erect_1."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gaitlab.adaptation.derive import analysis_settings, motion_of_capture
from gaitlab.adaptation.dynamics import analyse_motion, reference_of
from gaitlab.adaptation.foot_planting import plant_above_floor, transformed_targets
from gaitlab.adaptation.interpolation import (
    BENT_POSTURE_DEG,
    blend,
    change_erect,
    gait_phase,
    interpolate,
    posture_offsets,
)
from gaitlab.adaptation.motion import Motion
from gaitlab.adaptation.parameters import BlendParameters, InterpolationParameters
from gaitlab.analysis.analyze import analyze
from gaitlab.dynamics.validity import walking_speed
from gaitlab.errors import ParameterError
from gaitlab.evaluation.validity import continuity, foot_sliding, ground_penetration
from gaitlab.io import read_capture
from gaitlab.jobs import run_job


@pytest.fixture(scope="module")
def motion(shared_data):
    folder = shared_data / "opensim-gait2354"
    cap = read_capture(folder / "subject01_walk1.trc")
    result = run_job(analyze(cap, analysis_settings(static=folder / "subject01_static.trc",
                                                    mass_kg=72.6)))
    return Motion.from_analysis(result, cap)


SAMPLE = Path(__file__).resolve().parents[1] / "sample_data"


@pytest.fixture(scope="module")
def gait_raw(shared_data):
    return motion_of_capture(read_capture(shared_data / "c3d-org" / "gait-raw.c3d"))


@pytest.fixture(scope="module")
def sample_erect():
    """character1_erect_1 of the sample project (74 kg, 1.8 m, male: its README)."""
    index = SAMPLE / "truth" / "index.json"
    if not index.is_file():
        pytest.fail(f"the sample project is missing: expected {index} (run `gaitlab sample`)")
    trial = next(t for t in json.loads(index.read_text())["trials"]
                 if t["name"] == "character1_erect_1")
    sha = trial["c3d_sha256"]
    cap = read_capture(SAMPLE / "originals" / sha[:2] / f"{sha}.c3d")
    return motion_of_capture(cap, mass_kg=74.0, height_m=1.8, gender="male")


def _feet(m: Motion) -> tuple[float, float, list]:
    """Penetration (mm), worst sliding per flat-foot phase (cm), continuity checks."""
    body, ref = m.body_motion(), reference_of(m)
    return (ground_penetration(body, m.support, ref).value,
            foot_sliding(body, m.support, ref).value, continuity(body))


def _speed(m: Motion) -> float:
    return walking_speed(m.body_motion(), m.support)


def _footholds(m: Motion, side: str) -> np.ndarray:
    """Ground-relative forward position of each flat foot (its mean), m."""
    pts = m.foot_points()[side]["ankle"]
    from gaitlab.adaptation.motion import flat_foot_frames, runs

    flat = flat_foot_frames(m.foot_points()[side], m.support.contact[side],
                            m.contact_heights[side], m.ground_z)
    x = pts[:, 0] - m.ground_velocity[0] * (m.time - m.time[0])
    return np.array([x[a:b].mean() for a, b in zip(*runs(flat), strict=True) if b - a >= 3])


def test_neutral_interpolation_and_blend_return_the_original(motion):
    assert interpolate(motion, InterpolationParameters()) is motion
    assert blend(motion, motion, BlendParameters(weight=0.0)) is motion
    assert change_erect(motion, 1.0) is motion
    assert not np.any(posture_offsets(motion, 1.0))


@pytest.mark.parametrize("name, value", [("step_length", 0.69), ("step_length", 1.51),
                                         ("erect", 0.79), ("erect", 1.21),
                                         ("velocity", 0.66), ("velocity", 1.34)])
def test_out_of_range_values_are_refused_by_name(name, value):
    with pytest.raises(ParameterError) as exc:
        InterpolationParameters(**{name: value})
    assert name in str(exc.value) and "between" in str(exc.value)
    with pytest.raises(ParameterError, match="weight"):
        BlendParameters(weight=1.5)


def test_velocity_plays_the_motion_faster_and_grows_the_double_hump(motion):
    fast = interpolate(motion, InterpolationParameters(velocity=1.33))
    slow = interpolate(motion, InterpolationParameters(velocity=0.67))
    assert fast.n_frames == pytest.approx((motion.n_frames - 1) / 1.33 + 1, abs=1)
    assert slow.n_frames == pytest.approx((motion.n_frames - 1) / 0.67 + 1, abs=1)
    np.testing.assert_allclose(fast.ground_velocity, 1.33 * motion.ground_velocity)
    assert _speed(fast) == pytest.approx(1.33 * _speed(motion), rel=0.05)
    # the same poses at the same phase: the knee's range is unchanged
    k = motion.column("knee_r.rz")
    assert np.ptp(fast.q[:, k]) == pytest.approx(np.ptp(motion.q[:, k]), rel=0.02)
    hump = {v: analyse_motion(m).validity.check("vertical GRF double hump").value
            for v, m in ((0.67, slow), (1.0, motion), (1.33, fast))}
    # valley over peaks: the deeper the valley, the larger the double hump
    assert hump[1.33] < hump[1.0] < hump[0.67]


@pytest.mark.parametrize("factor", [0.85, 1.15])
def test_step_length_scales_the_stride_and_keeps_the_feet_planted(motion, factor):
    out = interpolate(motion, InterpolationParameters(step_length=factor))
    assert out.n_frames == motion.n_frames
    np.testing.assert_allclose(out.ground_velocity, factor * motion.ground_velocity)
    assert _speed(out) == pytest.approx(factor * _speed(motion), rel=0.06)
    for side in ("right", "left"):
        a, b = _footholds(motion, side), _footholds(out, side)
        assert len(a) == len(b) >= 2
        assert np.diff(b) == pytest.approx(factor * np.diff(a), rel=0.05)  # strides
    body, ref = out.body_motion(), reference_of(out)
    assert foot_sliding(body, out.support, ref).value < 1.0
    assert ground_penetration(body, out.support, ref).value < 5.0


def test_erect_percentile_bends_or_straightens_the_whole_gait(motion):
    bent = interpolate(motion, InterpolationParameters(erect=0.9))
    erect = interpolate(motion, InterpolationParameters(erect=1.1))
    stance = motion.support.contact["right"]
    swing = ~stance

    def change(m, dof, frames=slice(None)):
        j = motion.column(dof)
        return float(np.degrees(np.mean(m.q[frames, j] - motion.q[frames, j])))

    # trunk and pelvis take the style's offsets exactly (half the bent style at 0.9)
    assert change(bent, "lumbar.rz") == pytest.approx(0.5 * BENT_POSTURE_DEG["lumbar.rz"])
    assert change(erect, "lumbar.rz") == pytest.approx(-0.5 * BENT_POSTURE_DEG["lumbar.rz"])
    assert change(bent, "root.rz") == pytest.approx(0.5 * BENT_POSTURE_DEG["root.rz"])
    # bent: knees flexed in stance and in swing (knee flexion is negative), pelvis lower
    assert change(bent, "knee_r.rz", stance) < -4.0
    assert change(bent, "knee_r.rz", swing) < -8.0
    assert change(bent, "hip_r.rz", swing) > 5.0
    z = motion.column("root.tz")
    assert bent.q[:, z].mean() < motion.q[:, z].mean() - 0.01
    # more erect: the swing leg extends (ankle plantarflexed, hip extended); a stance
    # knee cannot straighten beyond straight, so it keeps its footholds by flexing
    assert change(erect, "ankle_r.rz", swing) < -2.0
    assert change(erect, "hip_r.rz", swing) < -1.0
    assert change(erect, "knee_r.rz", swing) > -1.0
    for out in (bent, erect):
        body, ref = out.body_motion(), reference_of(out)
        assert foot_sliding(body, out.support, ref).value < 1.0
        assert ground_penetration(body, out.support, ref).value < 5.0


def test_blend_registers_the_gait_cycles(motion):
    frames, phase = gait_phase(motion, "right")
    assert phase[0] == 0.0 and phase[-1] == pytest.approx(1.0)  # one complete cycle
    bent = change_erect(motion, 0.9)
    half = blend(motion, bent, BlendParameters(weight=0.5))
    assert half.n_frames == pytest.approx(frames.size, abs=1)
    k = motion.column("knee_r.rz")
    mid_a = motion.q[frames, k].mean()
    mid_b = bent.q[frames, k].mean()
    assert min(mid_a, mid_b) < half.q[:, k].mean() < max(mid_a, mid_b)
    assert half.q[:, k].mean() == pytest.approx(0.5 * (mid_a + mid_b), abs=np.radians(2))
    # a motion blended with itself is itself over the registered cycle
    same = blend(motion, motion, BlendParameters(weight=0.5))
    hip = motion.column("hip_l.rz")
    assert np.max(np.abs(same.q[:, hip] - motion.q[frames[0]:frames[0] + same.n_frames, hip])
                  ) < np.radians(1.0)
    with pytest.raises(ParameterError, match="complete gait cycle"):
        short = motion.with_(time=motion.time[:50], q=motion.q[:50])
        blend(short, motion, BlendParameters(weight=0.5))


# Before the pelvis height was shared out with the legs (issue 6): gait-raw's step 0.7
# sank 6.3 mm, its step 1.5 6.4 mm, its erect 1.2 8.3 mm; the sample's step 0.7 7.3 mm;
# walk1's deep crouch (erect 0.8) 6.8 mm with 1.74 mm of position content above 12 Hz;
# walk1's time warps kept the capture's own 1.05 cm drift (1.16 cm at 1.33).
@pytest.mark.parametrize("params, pen_mm", [({"step_length": 0.7}, 3.5),
                                            ({"step_length": 1.5}, 3.5),
                                            ({"erect": 1.1}, 3.5),
                                            ({"erect": 1.2}, 4.0)])
def test_overground_interpolations_keep_the_stance_feet_on_the_floor(gait_raw, params,
                                                                     pen_mm):
    out = interpolate(gait_raw, InterpolationParameters(**params))
    pen, slide, cont = _feet(out)
    assert pen < pen_mm
    assert slide < 1.0
    assert all(c.verdict == "pass" for c in cont)


def test_sample_shorter_steps_do_not_sink(sample_erect):
    pen, slide, cont = _feet(interpolate(sample_erect,
                                         InterpolationParameters(step_length=0.7)))
    assert pen < 3.5 and slide < 1.0
    assert all(c.verdict == "pass" for c in cont)


def test_deep_crouch_is_solved_to_convergence_without_jerk(motion):
    out = interpolate(motion, InterpolationParameters(erect=0.8))
    pen, slide, cont = _feet(out)
    assert pen < 2.0 and slide < 1.0
    assert cont[0].value < 1.0 and cont[1].value < 0.05  # mm, m/s above 12 Hz
    # still the crouch: the pelvis stays lower than the original's throughout
    z = motion.column("root.tz")
    assert np.max(out.q[:, z] - motion.q[:, z]) < 0.0
    assert np.mean(out.q[:, z] - motion.q[:, z]) < -0.03


@pytest.mark.parametrize("factor", [0.67, 1.33])
def test_time_warped_feet_are_replanted_on_the_belt(motion, factor):
    pen, slide, cont = _feet(interpolate(motion, InterpolationParameters(velocity=factor)))
    assert pen < 2.0 and slide < 0.5
    assert all(c.verdict == "pass" for c in cont)
    warped = interpolate(motion, InterpolationParameters(velocity=factor, plant="preserve"))
    assert _feet(warped)[1] > 1.0  # the capture's own drift, time warped


def test_pelvis_and_legs_share_the_lift_where_the_legs_cannot_reach(motion):
    """The original's own foot path as targets, the pelvis 10 cm too low throughout:
    the legs cannot reach the footholds, the pelvis height rises where they run out of
    reach and the feet stay above the floor instead of sinking."""
    z = motion.column("root.tz")
    q = np.array(motion.q)
    q[:, z] -= 0.10
    targets = transformed_targets(motion, lambda p: np.asarray(p, float),
                                  motion.contact_heights, motion.ground_velocity,
                                  motion.ground_z, mode="lock", lift=True)
    out, report = plant_above_floor(motion.with_(q=q), targets)
    pen, slide, cont = _feet(out)
    assert pen < 5.0 and slide < 1.0
    assert all(c.verdict == "pass" for c in cont)
    rise = out.q[:, z] - q[:, z]
    assert rise.max() > 0.05 and rise.mean() > 0.005  # m: by 9 mm on average, 9 cm at most
    assert max(report.max_miss_m.values()) > 0.01  # the footholds are out of reach
