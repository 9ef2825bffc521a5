"""Centre of pressure and free moment from a wrench, and anti-aliased plate resampling."""

from __future__ import annotations

import numpy as np
import pytest

from gaitlab.capture.model import ForcePlate
from gaitlab.dynamics._signal import resample
from gaitlab.dynamics.lab_inverse_dynamics import resample_plate, resample_plates
from gaitlab.dynamics.wrench import GroundReaction, cop_from_wrench


def test_cop_and_free_moment_round_trip():
    rng = np.random.default_rng(0)
    n = 200
    cop = np.column_stack([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), np.full(n, 0.02)])
    force = np.column_stack([rng.normal(0, 100, n), rng.normal(0, 50, n), rng.uniform(50, 900, n)])
    tz = rng.normal(0, 5, n)
    point = np.array([0.3, -0.2, 0.9])
    moment = np.cross(cop - point, force) + np.column_stack([0 * tz, 0 * tz, tz])
    c, t = cop_from_wrench(force, moment, point, 0.02)
    np.testing.assert_allclose(c, cop, atol=1e-12)
    np.testing.assert_allclose(t, tz, atol=1e-9)
    gr = GroundReaction.from_wrench("right", "foot_r", force, moment, point, 0.02)
    np.testing.assert_allclose(gr.moment_about(np.zeros(3)), moment + np.cross(point, force),
                               atol=1e-9)


def test_light_loads_keep_the_whole_wrench():
    force = np.array([[5.0, 2.0, 3.0], [0.0, 0.0, 0.0]])
    moment = np.array([[1.0, -2.0, 0.5], [0.0, 0.0, 0.0]])
    fallback = np.array([[0.1, 0.2, 0.0], [np.nan, np.nan, np.nan]])
    gr = GroundReaction.from_wrench("left", "foot_l", force, moment, np.zeros(3), 0.0,
                                    fallback_point=fallback)
    assert not gr.cop_defined.any()
    np.testing.assert_allclose(gr.cop[0], fallback[0])
    np.testing.assert_allclose(gr.moment_about(np.zeros(3)), moment, atol=1e-12)


def test_resampling_filters_what_would_alias():
    rate, kin = 1000.0, 100.0
    t = np.arange(3000) / rate
    slow = 100.0 * np.sin(2 * np.pi * 5 * t)
    x = slow + 30.0 * np.sin(2 * np.pi * 210 * t)  # 210 Hz folds onto 10 Hz at 100 Hz
    tk = np.arange(10, 290) / kin
    naive = np.interp(tk, t, x)
    good = resample(x, rate, 0.0, tk, cutoff_hz=0.4 * kin)
    truth = 100.0 * np.sin(2 * np.pi * 5 * tk)
    assert np.max(np.abs(naive - truth)) > 20.0
    assert np.max(np.abs(good - truth)) < 1.0
    # Beyond the source span: unknown, not zero.
    assert np.isnan(resample(x, rate, 0.0, np.array([-0.1, 3.5]))).all()


def test_plate_resampled_to_the_kinematics():
    rate = 1000.0
    t = np.arange(2000) / rate
    loaded = (t > 0.3) & (t < 1.5)
    fz = np.where(loaded, 700.0 * np.sin(np.pi * (t - 0.3) / 1.2), 0.0)
    force = np.column_stack([0.1 * fz, 0.0 * fz, fz])
    cop = np.column_stack([0.1 + 0.2 * (t - 0.3), np.full_like(t, 0.05), np.zeros_like(t)])
    cop[~loaded] = np.nan
    plate = ForcePlate("p1", 2, force, np.zeros_like(force), cop, rate)
    tk = np.arange(0, 200) / 100.0
    rp = resample_plate(plate, tk, cutoff_hz=None, kinematics_rate_hz=100.0)
    inside = (tk > 0.4) & (tk < 1.4)
    assert rp.loaded[inside].all() and not rp.loaded[tk < 0.28].any()
    np.testing.assert_allclose(rp.force[inside, 2], np.interp(tk[inside], t, fz), rtol=2e-3)
    np.testing.assert_allclose(rp.cop[inside, 0], 0.1 + 0.2 * (tk[inside] - 0.3), atol=1e-3)
    assert rp.cop[inside, 1] == pytest.approx(0.05, abs=1e-4)
    assert np.isnan(rp.cop[~rp.loaded]).all()


def test_plates_resampled_together_as_one_by_one(shared_data):
    """The force sets of one GRF file resampled as one block of columns: every field of
    every resampled plate the same, bit for bit, as when each is resampled alone."""
    from dataclasses import fields

    from gaitlab.io.mot_reader import read_grf_file

    d = shared_data / "opensim-gait2354"
    grf, xml = d / "subject01_walk1_grf.mot", d / "subject01_walk1_grf.xml"
    if not grf.exists():
        pytest.skip(f"{grf} not available")
    plates = read_grf_file(grf, xml)
    for tk, cutoff in ((0.4 + np.arange(73) / 60.0, None), (np.arange(-5, 400) / 150.0, 8.0)):
        together = resample_plates(plates, tk, cutoff, 1 / np.diff(tk)[0])
        alone = [resample_plate(p, tk, cutoff, 1 / np.diff(tk)[0]) for p in plates]
        assert len(together) == len(plates) == 2
        for a, b in zip(together, alone, strict=True):
            for f in fields(a):
                x, y = getattr(a, f.name), getattr(b, f.name)
                if isinstance(x, np.ndarray):
                    assert x.shape == y.shape and x.tobytes() == y.tobytes(), f.name
                else:
                    assert x == y or (x != x and y != y), f.name


def test_loaded_wrench_equals_numpy():
    """The resampled plate's loaded force and moment (compiled) against the numpy steps
    they replace, and against their own source: NaN, infinities and light loads."""
    import importlib

    lid = importlib.import_module("gaitlab.dynamics.lab_inverse_dynamics")
    rng = np.random.default_rng(5)
    for _ in range(20):
        both = rng.normal(size=(int(rng.integers(0, 60)), 6)) * 300
        both[rng.random(both.shape) < 0.1] = np.nan
        both[rng.random(both.shape) < 0.03] = -np.inf
        both[rng.random(both.shape) < 0.05] = -0.0
        want = lid._loaded_wrench_numpy(both, 20.0)
        for f in (lid._loaded_wrench, lid._loaded_wrench.py_func):
            got = f(both, 20.0)
            for g, w in zip(got, want, strict=True):
                assert g.shape == w.shape and g.tobytes() == w.tobytes()
