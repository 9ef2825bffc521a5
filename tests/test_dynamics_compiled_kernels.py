"""The compiled kernels of the dynamics equal their pure-Python source on real data.

Every numba dispatcher of the modules the estimated-GRF inverse dynamics runs through
(support detection, the GRF split, Newton-Euler, generalized forces, the signal helpers)
is replaced by its ``.py_func`` and the whole chain is run again on subject01_walk1
(treadmill, 151 frames): support phases, ground reactions of every distribution, joint
loads and generalized forces must be the same, bit for bit.  The helpers that replaced
numpy calls (percentiles, medians, the zero-phase filter and its derivative) are also
checked against numpy and scipy themselves.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from numba.core.registry import CPUDispatcher

import gaitlab.analysis.generalized_forces as gen_mod
import gaitlab.dynamics._signal as signal_mod
import gaitlab.dynamics.body_motion as body_mod
import gaitlab.dynamics.contact_geometry as geometry_mod
import gaitlab.dynamics.grf_distribution as grf_mod
import gaitlab.dynamics.newton_euler as ne_mod
import gaitlab.dynamics.support as support_mod
from gaitlab.analysis.analyze import AnalysisSettings, analyze
from gaitlab.analysis.generalized_forces import generalized_forces
from gaitlab.dynamics import (
    SmoothTransition,
    detect_support,
    estimate_grf,
    inverse_dynamics,
    whole_body_wrench,
)
from gaitlab.dynamics._signal import (
    derivative,
    finite_median,
    finite_percentile,
    lowpass,
    lowpass_and_derivative,
)
from gaitlab.jobs import run_job

MODULES = (signal_mod, support_mod, geometry_mod, body_mod, grf_mod, ne_mod, gen_mod)

STRATEGIES = {
    "default": grf_mod.DEFAULT_DISTRIBUTION,
    "share": SmoothTransition(mode="share"),
    "hybrid_cubic": SmoothTransition(mode="hybrid", shape="cubic"),
    "decay_exponential": SmoothTransition(mode="decay", shape="exponential"),
    "no_clip": SmoothTransition(clip=False),
    "method": "method",
}


@pytest.fixture(scope="module")
def walk1(shared_data):
    """The analysis' body motion, skeleton, DH variables and segment rotations."""
    f = shared_data / "opensim-gait2354"
    settings = AnalysisSettings(static=f / "subject01_static.trc")
    result = run_job(analyze(f / "subject01_walk1.trc", settings))
    return (result.body_motion(), result.angles.skeleton, result.angles.q,
            result.segment_rotation)


def _python_kernels(monkeypatch) -> int:
    """Every compiled kernel of :data:`MODULES` replaced by its Python source (the
    modules look their kernels up at call time, so the sources call each other too)."""
    count = 0
    for mod in MODULES:
        for name, obj in list(vars(mod).items()):
            if isinstance(obj, CPUDispatcher):
                monkeypatch.setattr(mod, name, obj.py_func)
                count += 1
    return count


def _arrays(obj, prefix: str = "") -> dict[str, object]:
    """The arrays and scalars of a result, flattened by path."""
    out: dict[str, object] = {}
    if isinstance(obj, np.ndarray):
        out[prefix] = obj
    elif isinstance(obj, dict):
        for k, v in obj.items():
            out.update(_arrays(v, f"{prefix}.{k}"))
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            out.update(_arrays(v, f"{prefix}[{i}]"))
    elif dataclasses.is_dataclass(obj):
        for f in dataclasses.fields(obj):
            if f.name not in ("support", "supports"):
                out.update(_arrays(getattr(obj, f.name), f"{prefix}.{f.name}"))
    elif isinstance(obj, (float, int, str, bool)):
        out[prefix] = obj
    return out


def _run(walk1, strategies=STRATEGIES, ground_velocity=None):
    body, skeleton, q, rots = walk1
    body = dataclasses.replace(body)  # nothing cached from another run
    support = detect_support(body, ground_velocity=ground_velocity)
    out = {"support": _arrays(support), "stacked": _arrays(body.stacked),
           "com": body.centre_of_mass(), "wrench": whole_body_wrench(body)}
    for name, strategy in strategies.items():
        est = estimate_grf(body, support, strategy)
        loads = inverse_dynamics(body, est)
        out[name] = _arrays(est)
        out[name + ".loads"] = _arrays(loads)
        out[name + ".generalized"] = _arrays(generalized_forces(skeleton, q, loads, rots))
    return out


def _assert_same(a, b, path=""):
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            _assert_same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, path
        np.testing.assert_array_equal(a, b, err_msg=path)
    else:
        assert a == b or (a != a and b != b), path


def test_compiled_dynamics_equal_their_python_source(walk1, monkeypatch):
    compiled = _run(walk1)
    assert compiled["support"][".contact.right"].any()
    assert (compiled["support"][".phase"] == "double").any()
    assert _python_kernels(monkeypatch) >= 20
    python = _run(walk1)
    _assert_same(compiled, python)


def test_given_ground_velocity_and_gaps_equal_python_source(walk1, monkeypatch):
    """The other paths: the belt velocity given, and landmarks with gaps (filled, and one
    too long to fill, so the filter's NaN path runs)."""
    body, skeleton, q, rots = walk1
    feet = {}
    for side, foot in body.feet.items():
        pts = {k: np.array(v, dtype=float) for k, v in foot.points.items()}
        first = next(iter(pts))
        pts[first][40:44] = np.nan  # filled (0.1 s at 60 Hz is 6 frames)
        if side == "left":
            pts[first][90:110] = np.nan  # left NaN
        feet[side] = dataclasses.replace(foot, points=pts)
    gappy = (dataclasses.replace(body, feet=feet), skeleton, q, rots)
    few = {"default": STRATEGIES["default"]}
    compiled = [_run(gappy, few), _run(walk1, few, ground_velocity=np.array([-1.2, 0.0]))]
    _python_kernels(monkeypatch)
    python = [_run(gappy, few), _run(walk1, few, ground_velocity=np.array([-1.2, 0.0]))]
    _assert_same(compiled, python)
    assert np.isnan(compiled[0]["default"][".feet.left.force"]).sum() == 0


def test_percentile_and_median_are_numpys():
    rng = np.random.default_rng(3)
    for n in (1, 2, 3, 4, 7, 8, 73, 300):
        for case in range(6):
            v = rng.normal(size=n)
            if case == 1:
                v = np.round(v, 1)  # ties
            elif case == 2 and n > 2:
                v[::3] = np.nan
            elif case == 3:
                v = np.sort(v)
            elif case == 4:
                v = np.tile(rng.normal(size=5), n)[:n]
            for q in (0.0, 5.0, 50.0, 95.0, 100.0, 12.5):
                for fn in (finite_percentile, finite_percentile.py_func):
                    assert fn(v.copy(), q) == np.nanpercentile(v, q), (n, case, q)
            for fn in (finite_median, finite_median.py_func):
                assert fn(v.copy()) == np.nanmedian(v), (n, case)
    assert np.isnan(finite_percentile(np.full(4, np.nan), 50.0))
    assert np.isnan(finite_median(np.zeros(0)))


def test_nan_to_num_is_numpys():
    rng = np.random.default_rng(11)
    for shape in ((0,), (1,), (7,), (73, 3), (5, 4, 3)):
        x = rng.normal(size=shape) * 1e3
        x[rng.random(shape) < 0.2] = np.nan
        x[rng.random(shape) < 0.05] = np.inf
        x[rng.random(shape) < 0.05] = -np.inf
        x[rng.random(shape) < 0.05] = -0.0
        want = np.nan_to_num(x)
        for fn in (body_mod.nan_to_num, lambda a: body_mod._nan_to_num_flat.py_func(
                a.ravel()).reshape(a.shape)):
            got = fn(x)
            assert got.shape == want.shape and got.dtype == want.dtype
            assert np.array_equal(got, want) and np.array_equal(np.signbit(got),
                                                                np.signbit(want))
        got = body_mod.nan_to_num(x.T)  # not contiguous
        assert np.array_equal(got, np.nan_to_num(x.T))
        assert not np.shares_memory(body_mod.nan_to_num(x), x)


def test_filter_and_derivative_are_scipys_and_numpys(walk1):
    body = walk1[0]
    x = np.concatenate([p for f in body.feet.values() for p in f.points.values()], axis=1)
    y, dy = lowpass_and_derivative(x, body.rate_hz, 10.0)
    ref = lowpass(x, body.rate_hz, 10.0)
    np.testing.assert_array_equal(y, ref)
    np.testing.assert_array_equal(dy, derivative(ref, body.rate_hz))
    sos = signal_mod.butterworth_sos(4, 10.0 / (0.5 * body.rate_hz))
    py = signal_mod._filtfilt_gradient.py_func(sos, signal_mod._zi_for(sos), x, 72,
                                               1.0 / body.rate_hz)
    np.testing.assert_array_equal(py[0], y)
    np.testing.assert_array_equal(py[1], dy)
    # the scipy function itself, within rounding (its padding and initial conditions)
    from scipy.signal import sosfiltfilt

    np.testing.assert_allclose(y, sosfiltfilt(sos, x, axis=0, padtype="odd", padlen=72),
                               rtol=0, atol=1e-12)


@pytest.mark.parametrize("order", [2, 4, 6])
def test_filter_of_any_order_is_lowpass(walk1, order):
    """One, two (the unrolled cascade) and three sections: the values of lowpass()."""
    body = walk1[0]
    x = np.concatenate([p for p in body.feet["right"].points.values()], axis=1)
    y, dy = lowpass_and_derivative(x, body.rate_hz, 8.0, order=order)
    ref = lowpass(x, body.rate_hz, 8.0, order=order)
    np.testing.assert_array_equal(y, ref)
    np.testing.assert_array_equal(dy, derivative(ref, body.rate_hz))
    sos = signal_mod.butterworth_sos(order, 8.0 / (0.5 * body.rate_hz))
    work, zi = np.array(x), np.ones((x.shape[1], sos.shape[0], 2))
    signal_mod._sosfilt_columns.py_func(sos, work, zi)
    work_c, zi_c = np.array(x), np.ones((x.shape[1], sos.shape[0], 2))
    signal_mod._sosfilt_columns(sos, work_c, zi_c)
    np.testing.assert_array_equal(work, work_c)
    np.testing.assert_array_equal(zi, zi_c)
