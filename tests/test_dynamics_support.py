"""Support phases from kinematics: synthetic walking over ground and on a treadmill,
running with flight phases, and the real treadmill trial subject01_walk1 against its
force plates."""

from __future__ import annotations

import numpy as np
import pytest

from gaitlab.capture.model import LabFrame
from gaitlab.dynamics._signal import fill_short_gaps, hysteresis, remove_short_runs, runs
from gaitlab.dynamics.body_motion import FootContactPoints
from gaitlab.dynamics.support import (
    SupportParameters,
    contact_timing_error,
    detect_support_from_feet,
    phases_from_contacts,
)
from gaitlab.errors import ParameterError
from gaitlab.io.trc_reader import read_trc

FOOT_LENGTH = 0.24
HEEL_STRIKE_PITCH = 0.30  # rad, toes up at heel strike
TOE_OFF_PITCH = -0.55  # rad, heel up at toe off


def _smoothstep(s):
    s = np.clip(s, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def synthetic_gait(
    rate_hz: float = 100.0,
    n_cycles: int = 4,
    cycle_s: float = 1.1,
    duty: float = 0.61,
    speed: float = 1.3,
    treadmill: bool = False,
    clearance: float = 0.07,
    noise_m: float = 0.001,
    seed: int = 0,
):
    """Heel and toe markers of two feet, and the true contacts.

    In stance the foot rolls over the heel (pitch from toes-up to flat in the first 15 %
    of stance), stays flat, then rolls over the toe (heel off at 55 %); in swing the heel
    travels to the next footprint one stride ahead along a smooth arc.  On a treadmill
    every point moves back at belt speed: the same walk seen from a frame that moves
    with the subject.  ``duty < 0.5`` gives running with flight phases.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(n_cycles * cycle_s * rate_hz))) / rate_hz
    stride = speed * cycle_s
    feet, truth = {}, {}
    for side, offset, y in (("right", 0.0, -0.09), ("left", 0.5, 0.09)):
        phase_t = t / cycle_s - offset + 1.0  # cycles since the first strike (shifted)
        k = np.floor(phase_t)
        ph = phase_t - k
        stance = ph < duty
        s = np.where(stance, ph / duty, (ph - duty) / (1.0 - duty))
        foot_x = (k - 1.0 + offset) * stride  # footprint heel position of this stance
        pitch = np.where(s < 0.15, HEEL_STRIKE_PITCH * (1 - _smoothstep(s / 0.15)), 0.0)
        pitch = np.where(s > 0.55, TOE_OFF_PITCH * _smoothstep((s - 0.55) / 0.45), pitch)
        heel = np.zeros((t.size, 3))
        toe_fixed = pitch < 0
        heel[:, 0] = foot_x
        # Toe rocker: the toe stays, the heel rises around it.
        heel[toe_fixed, 0] = foot_x[toe_fixed] + FOOT_LENGTH - FOOT_LENGTH * np.cos(
            pitch[toe_fixed])
        heel[toe_fixed, 2] = -FOOT_LENGTH * np.sin(pitch[toe_fixed])
        # Swing: from the toe-off pose to the next heel strike pose one stride ahead.
        sw = ~stance
        lift = np.full_like(foot_x, -FOOT_LENGTH * np.sin(TOE_OFF_PITCH))
        h0 = np.stack([foot_x + FOOT_LENGTH * (1 - np.cos(TOE_OFF_PITCH)),
                       np.zeros_like(foot_x), lift], 1)
        h1 = np.stack([foot_x + stride, np.zeros_like(foot_x), np.zeros_like(foot_x)], 1)
        # Cubic Hermite progress: leaves at speed (push-off), lands at rest.
        a = (0.4 * (s**3 - 2 * s**2 + s) + 3 * s**2 - 2 * s**3)[:, None]
        arc = np.zeros((t.size, 3))
        arc[:, 2] = clearance * np.sin(np.pi * s)
        heel[sw] = ((1 - a) * h0 + a * h1 + arc)[sw]
        pitch[sw] = (TOE_OFF_PITCH + (HEEL_STRIKE_PITCH - TOE_OFF_PITCH) * _smoothstep(s))[sw]
        heel[:, 1] = y
        toe = heel + FOOT_LENGTH * np.stack([np.cos(pitch), np.zeros_like(pitch),
                                             np.sin(pitch)], 1)
        # Skin markers sit above the sole.
        heel_m = heel + [0.0, 0.0, 0.025]
        toe_m = toe + [0.0, 0.0, 0.015]
        if treadmill:
            heel_m[:, 0] -= speed * t
            toe_m[:, 0] -= speed * t
        heel_m += rng.normal(0, noise_m, heel_m.shape)
        toe_m += rng.normal(0, noise_m, toe_m.shape)
        feet[side] = FootContactPoints(side, f"foot_{side[0]}", {"heel": heel_m, "toe": toe_m},
                                       sole_offset_m=0.015)
        truth[side] = stance
    return t, feet, truth


def _event_errors_ms(detected: np.ndarray, truth: np.ndarray, rate: float):
    ds, de = runs(detected)
    ts, te = runs(truth)
    ts, te = ts[ts > 0], te[te < truth.size]
    strike = [1000.0 * (ds[np.argmin(np.abs(ds - s))] - s) / rate for s in ts]
    off = [1000.0 * (de[np.argmin(np.abs(de - e))] - e) / rate for e in te]
    return np.array(strike), np.array(off)


@pytest.mark.parametrize("treadmill", [False, True])
def test_walking_over_ground_and_on_a_treadmill(treadmill):
    rate = 100.0
    t, feet, truth = synthetic_gait(rate_hz=rate, treadmill=treadmill)
    sp = detect_support_from_feet(feet, t, rate)
    belt = np.linalg.norm(sp.ground_velocity[:2])
    if treadmill:
        assert belt == pytest.approx(1.3, abs=0.05)
        assert sp.treadmill
    else:
        assert belt < 0.05 and not sp.treadmill
    for side in ("right", "left"):
        strike, off = _event_errors_ms(sp.contact[side], truth[side], rate)
        assert strike.size >= 3 and off.size >= 3
        assert np.abs(strike).max() <= 30.0, strike
        assert np.abs(off).max() <= 20.0, off
        assert np.mean(sp.contact[side] == truth[side]) > 0.95
    fr = sp.phase_fractions()
    assert fr["none"] == 0.0
    assert 0.15 < fr["double"] < 0.30  # 2 x 11 % of the cycle
    assert sp.floor_z == pytest.approx(0.0, abs=0.005)


def test_running_with_flight_phases():
    rate = 200.0
    t, feet, truth = synthetic_gait(rate_hz=rate, cycle_s=0.7, duty=0.36, speed=3.5,
                                    clearance=0.15, treadmill=True, seed=3)
    sp = detect_support_from_feet(feet, t, rate)
    assert np.linalg.norm(sp.ground_velocity[:2]) == pytest.approx(3.5, abs=0.1)
    fr = sp.phase_fractions()
    true_fr = phases_from_contacts(truth["right"], truth["left"])
    assert np.mean(true_fr == "none") > 0.2
    assert fr["double"] == 0.0
    assert fr["none"] == pytest.approx(np.mean(true_fr == "none"), abs=0.03)
    for side in ("right", "left"):
        strike, off = _event_errors_ms(sp.contact[side], truth[side], rate)
        assert strike.size >= 3
        assert np.abs(strike).max() <= 20.0, strike
        assert np.abs(off).max() <= 20.0, off


def test_timing_error_against_measured_contacts():
    rate = 100.0
    t, feet, truth = synthetic_gait(rate_hz=rate)
    sp = detect_support_from_feet(feet, t, rate)
    # "Plates" at 1 kHz measuring the true contacts.
    fine_t = np.arange(int(t[-1] * 1000) + 1) / 1000.0
    measured = {s: np.interp(fine_t, t, truth[s].astype(float)) > 0.5 for s in truth}
    errors = contact_timing_error(sp, measured, 1000.0, start_time_s=0.0)
    for (_side, kind), e in errors.items():
        assert e.errors_ms.size >= 3 and e.missed == 0
        assert e.max_abs_ms <= (35.0 if kind == "strike" else 25.0)
    # A step off the plates is unmatched, not an error.
    measured["right"][:] = False
    errors = contact_timing_error(sp, measured, 1000.0, start_time_s=0.0)
    assert errors[("right", "strike")].errors_ms.size == 0
    assert errors[("right", "strike")].unmatched >= 3


def test_a_foot_held_in_the_air_is_never_in_contact():
    rate = 100.0
    t, feet, truth = synthetic_gait(rate_hz=rate)
    lifted = {k: p + [0.0, 0.0, 0.3] for k, p in feet["left"].points.items()}
    feet["left"] = FootContactPoints("left", "foot_l", lifted, 0.015)
    sp = detect_support_from_feet(feet, t, rate)
    assert not sp.contact["left"].any()
    assert np.mean(sp.contact["right"] == truth["right"]) > 0.95


def test_hysteresis_and_chatter_rules():
    strict = np.array([0, 0, 1, 0, 0, 0, 0, 0, 0, 0], bool)
    lenient = np.array([0, 1, 1, 1, 1, 0, 1, 1, 0, 0], bool)
    np.testing.assert_array_equal(hysteresis(strict, lenient),
                                  [0, 0, 1, 1, 1, 0, 0, 0, 0, 0])
    m = np.array([1, 1, 0, 1, 1, 0, 0, 0, 1, 0], bool)
    np.testing.assert_array_equal(fill_short_gaps(m, 1), [1, 1, 1, 1, 1, 0, 0, 0, 1, 0])
    np.testing.assert_array_equal(remove_short_runs(m, 2), [1, 1, 0, 1, 1, 0, 0, 0, 0, 0])
    with pytest.raises(ParameterError, match="height_on_m"):
        SupportParameters(height_on_m=0.05, height_off_m=0.03)


def _walk1(shared_data):
    folder = shared_data / "opensim-gait2354"
    cap = read_trc(folder / "subject01_walk1.trc")
    lab = LabFrame.from_axes("+Y", "+X")
    m = cap.markers
    pos = lab.to_canonical(m.positions)
    feet = {}
    for side, c in (("right", "R"), ("left", "L")):
        pts = {name: pos[:, m.index(f"{c}.{label}")] for name, label in
               (("heel", "Heel"), ("toe", "Toe.Tip"), ("met1", "Toe.Med"), ("met5", "Toe.Lat"))}
        feet[side] = FootContactPoints(side, f"foot_{side[0]}", pts)
    grf = np.loadtxt(folder / "subject01_walk1_grf.mot", skiprows=7)
    return m, feet, grf


def test_subject01_treadmill_contacts_against_its_plates(shared_data):
    """Real treadmill walking: contacts from markers only, timed against the plates."""
    m, feet, grf = _walk1(shared_data)
    sp = detect_support_from_feet(feet, m.time, m.rate_hz)
    assert sp.treadmill
    assert 1.0 < np.linalg.norm(sp.ground_velocity[:2]) < 1.4  # belt speed, m/s
    # ground_force_vy (Y up) is the right foot's, 1_ground_force_vy the left's (600 Hz).
    measured = {"right": grf[:, 2] > 20.0, "left": grf[:, 8] > 20.0}
    errors = contact_timing_error(sp, measured, 600.0, start_time_s=0.0)
    n_events = 0
    for e in errors.values():
        assert e.missed == 0 and e.unmatched == 0
        assert e.max_abs_ms <= 20.0, (e.side, e.kind, e.errors_ms)
        n_events += e.errors_ms.size
    assert n_events == 8
    fr = sp.phase_fractions()
    assert fr["none"] == 0.0
    assert 0.2 < fr["double"] < 0.4


def test_compiled_contact_rule_equals_its_python_source(shared_data, monkeypatch):
    """The contact rule is compiled (numba): the same function run as plain Python gives
    the same contacts, phases and event times on real treadmill walking."""
    import gaitlab.dynamics.support as support

    m, feet, _grf = _walk1(shared_data)
    compiled = detect_support_from_feet(feet, m.time, m.rate_hz)
    monkeypatch.setattr(support, "_contact_kernel", support._contact_kernel.py_func)
    python = detect_support_from_feet(feet, m.time, m.rate_hz)
    for side in ("right", "left"):
        np.testing.assert_array_equal(compiled.contact[side], python.contact[side])
        np.testing.assert_array_equal(compiled.onset_s[side], python.onset_s[side])
        np.testing.assert_array_equal(compiled.offset_s[side], python.offset_s[side])
        for mark, c in compiled.landmark_contact[side].items():
            np.testing.assert_array_equal(c, python.landmark_contact[side][mark])
    np.testing.assert_array_equal(compiled.phase, python.phase)
    assert compiled.contact["right"].any() and compiled.contact["left"].any()
