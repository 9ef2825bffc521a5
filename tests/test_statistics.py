"""The method's statistics: hand-computed values and the properties each must have."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gaitlab.errors import ParameterError
from gaitlab.evaluation import (
    CurveComparison,
    compare_curves,
    correlation_average,
    derivative_difference,
    euclidean_average,
    pearson_r,
    relative_rmse,
    rms_p,
    rmse,
)

X = np.array([1.0, 2.0, 3.0, 4.0])
Y = np.array([2.0, 4.0, 5.0, 9.0])  # d = x - y = [-1, -2, -2, -5]


def test_rms_p_by_hand():
    # |d| = 1, 2, 2, 5: mean |d| = 2.5; mean d^2 = 34/4 = 8.5; mean |d|^3 = 142/4 = 35.5.
    assert rms_p(X, Y, 1) == pytest.approx(2.5)
    assert rms_p(X, Y) == pytest.approx(math.sqrt(8.5))
    assert rmse(X, Y) == pytest.approx(2.9154759474)
    assert rms_p(X, Y, 3) == pytest.approx(35.5 ** (1 / 3))
    assert rms_p(X, Y, math.inf) == pytest.approx(5.0)
    assert rms_p(X, Y, 0.5) == pytest.approx(((1 + 2**0.5 * 2 + 5**0.5) / 4) ** 2)


def test_rms_p_per_component_and_pooled():
    x = np.zeros((2, 2))
    y = np.array([[1.0, 3.0], [1.0, 3.0]])
    np.testing.assert_allclose(rmse(x, y, per_component=True), [1.0, 3.0])
    # Overall pools every sample: sqrt((1 + 9 + 1 + 9) / 4) = sqrt(5).
    assert rmse(x, y) == pytest.approx(math.sqrt(5.0))
    np.testing.assert_allclose(rms_p(x, y, 1, per_component=True), [1.0, 3.0])
    assert rms_p(x, y, 1) == pytest.approx(2.0)
    assert rms_p(X, Y, per_component=True).shape == (1,)


def test_rms_p_grows_with_p_and_is_symmetric():
    rng = np.random.default_rng(7)
    x, y = rng.normal(size=(200, 3)), rng.normal(size=(200, 3))
    values = [rms_p(x, y, p) for p in (0.5, 1, 2, 3, 8, math.inf)]
    assert all(a <= b + 1e-12 for a, b in zip(values, values[1:], strict=False))
    assert rms_p(x, y, 3) == pytest.approx(rms_p(y, x, 3))
    # No overflow for large errors and large p.
    assert rms_p([1e200, 0.0], [0.0, 0.0], 4) == pytest.approx(1e200 / 2**0.25)


def test_nan_samples_are_gaps():
    x = np.array([1.0, np.nan, 3.0])
    y = np.array([1.0, 2.0, 5.0])
    assert rmse(x, y) == pytest.approx(math.sqrt(2.0))  # frames 0 and 2: d = 0, -2
    xy = np.array([[1.0, 0.0], [np.nan, 1.0], [3.0, 2.0]])
    ref = np.array([[1.0, 1.0], [2.0, 1.0], [5.0, 2.0]])
    per = rmse(xy, ref, per_component=True)
    np.testing.assert_allclose(per, [math.sqrt(2.0), math.sqrt(1 / 3)])
    assert rmse(xy, ref) == pytest.approx(1.0)  # sqrt((0 + 4 + 1 + 0 + 0) / 5)
    assert math.isnan(rmse([np.nan, 1.0], [1.0, np.nan]))
    assert euclidean_average(xy, ref) == pytest.approx((1.0 + 2.0) / 2)  # frame 1 left out


def test_pearson_r_by_hand():
    # x - 2.5 = [-1.5, -.5, .5, 1.5], y - 5 = [-3, -1, 0, 4]: sxy = 11, sxx = 5, syy = 26.
    assert pearson_r(X, Y) == pytest.approx(11 / math.sqrt(130))
    assert pearson_r(X, Y) == pytest.approx(0.9647638212)
    assert pearson_r(X, -Y) == pytest.approx(-11 / math.sqrt(130))
    assert pearson_r(3 * X + 7, Y) == pytest.approx(pearson_r(X, Y))  # affine invariance
    assert pearson_r(X, X) == pytest.approx(1.0)


def test_correlation_average_skips_constant_components():
    x = np.column_stack([X, X, np.full(4, 2.0)])
    y = np.column_stack([Y, -Y, np.full(4, 2.0)])  # third: identical constants
    r = pearson_r(x, y, per_component=True)
    np.testing.assert_allclose(r[:2], [11 / math.sqrt(130), -11 / math.sqrt(130)])
    assert math.isnan(r[2])  # undefined, not 1 and not 0
    assert correlation_average(x, y) == pytest.approx(0.0, abs=1e-12)
    assert correlation_average(x[:, [0, 2]], y[:, [0, 2]]) == pytest.approx(11 / math.sqrt(130))
    assert math.isnan(correlation_average(np.ones((5, 2)), np.ones((5, 2))))
    # A constant built from 0.1 sums exactly to itself: still recognised as constant.
    assert math.isnan(pearson_r(np.full(7, 0.1), np.arange(7.0)))
    assert math.isnan(pearson_r([1.0, np.nan], [2.0, 3.0]))  # one valid frame


def test_relative_rmse_by_hand():
    # RMSE = sqrt(8.5), range of the reference Y = 9 - 2 = 7.
    assert relative_rmse(X, Y) == pytest.approx(math.sqrt(8.5) / 7)
    x = np.column_stack([X, X])
    y = np.column_stack([Y, np.full(4, 3.0)])
    rel = relative_rmse(x, y, per_component=True)
    assert rel[0] == pytest.approx(math.sqrt(8.5) / 7) and math.isnan(rel[1])
    assert relative_rmse(x, y) == pytest.approx(math.sqrt(8.5) / 7)


def test_euclidean_average_by_hand():
    x = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
    y = np.array([[3.0, 4.0, 0.0], [1.0, 1.0, 1.0], [0.0, 0.0, 12.0]])
    assert euclidean_average(x, y) == pytest.approx((5.0 + 0.0 + 12.0) / 3)
    assert euclidean_average(X, Y) == pytest.approx(2.5)  # 1-D: mean |d|


def test_derivative_difference_by_hand():
    t = np.arange(4) / 10.0  # 10 Hz
    # x = 10 t has slope 10 everywhere, y = 0: Deriv. = 10.
    assert derivative_difference(10 * t, np.zeros(4), 10.0) == pytest.approx(10.0)
    # x = t^2 = [0, .01, .04, .09]: np.gradient gives [0.1, 0.2, 0.4, 0.5], mean 0.3.
    assert derivative_difference(t**2, np.zeros(4), 10.0) == pytest.approx(0.3)
    # An offset does not change derivatives.
    assert derivative_difference(X + 5.0, X, 100.0) == pytest.approx(0.0, abs=1e-12)
    two = np.column_stack([10 * t, t**2])
    np.testing.assert_allclose(
        derivative_difference(two, np.zeros((4, 2)), 10.0, per_component=True), [10.0, 0.3]
    )
    assert derivative_difference(two, np.zeros((4, 2)), 10.0) == pytest.approx(5.15)
    # Twice the rate halves the time step: derivatives double.
    assert derivative_difference(t**2, np.zeros(4), 20.0) == pytest.approx(0.6)


def test_derivative_skips_frames_next_to_a_gap():
    x = np.array([0.0, 1.0, 2.0, np.nan, 4.0, 5.0, 6.0])
    y = np.zeros(7)
    # Valid gradients: frame 0 (1), 1 (1), 5 (1), 6 (1); frames 2, 3, 4 touch the gap.
    assert derivative_difference(x, y, 1.0) == pytest.approx(1.0)


def test_identical_curves():
    rng = np.random.default_rng(3)
    x = np.cumsum(rng.normal(size=(100, 3)), axis=0)
    c = compare_curves(x, x.copy(), 100.0, p=3)
    assert c.rms_p == 0.0 and c.rmse == 0.0 and c.relative_rmse == 0.0
    assert c.euclidean_average == 0.0 and c.derivative_difference == 0.0
    assert c.correlation_average == pytest.approx(1.0)
    np.testing.assert_allclose(c.pearson_r_per_component, 1.0)


def test_compare_curves_holds_every_statistic():
    t = np.linspace(0.0, 1.0, 101)
    x = np.column_stack([np.sin(2 * np.pi * t), t, np.cos(2 * np.pi * t)])
    y = x + np.array([0.1, 0.0, -0.2])
    y[50, 1] = np.nan
    c = compare_curves(x, y, 100.0, labels=["ap", "vertical", "ml"])
    assert isinstance(c, CurveComparison)
    assert (c.n_frames, c.n_valid_frames, c.labels) == (101, 100, ("ap", "vertical", "ml"))
    np.testing.assert_allclose(c.rmse_per_component, [0.1, 0.0, 0.2], atol=1e-12)
    assert c.rmse == pytest.approx(math.sqrt((101 * 0.01 + 101 * 0.04) / 302))
    assert c.euclidean_average == pytest.approx(math.sqrt(0.05))
    np.testing.assert_allclose(c.pearson_r_per_component, 1.0)
    assert c.derivative_difference == pytest.approx(0.0, abs=1e-9)
    assert c.rms_p == c.rmse and c.p == 2.0
    d = c.to_dict()
    json.loads(json.dumps(d, allow_nan=False))  # strict JSON: no NaN
    assert d["per_component"]["rmse"]["ml"] == pytest.approx(0.2)
    assert set(d) >= {"rms_p", "rmse", "relative_rmse", "correlation_average",
                      "euclidean_average", "derivative_difference", "per_component"}
    # Undefined correlation of a constant component becomes null in JSON.
    flat = compare_curves(np.column_stack([t, np.ones(101)]), np.column_stack([t, np.ones(101)]),
                          100.0)
    assert flat.to_dict()["per_component"]["pearson_r"] == {"0": pytest.approx(1.0), "1": None}


@pytest.mark.parametrize(
    "call, name",
    [
        (lambda: rmse(np.zeros(3), np.zeros(4)), "y"),
        (lambda: rmse(np.zeros((2, 2, 2)), np.zeros((2, 2, 2))), "x"),
        (lambda: rmse(np.zeros(0), np.zeros(0)), "x"),
        (lambda: rms_p(X, Y, 0), "p"),
        (lambda: rms_p(X, Y, -2), "p"),
        (lambda: rms_p(X, Y, float("nan")), "p"),
        (lambda: derivative_difference(X, Y, 0.0), "rate_hz"),
        (lambda: derivative_difference([1.0], [1.0], 10.0), "x"),
        (lambda: compare_curves(X, Y, 10.0, labels=["a", "b"]), "labels"),
        (lambda: rmse(["a", "b"], ["c", "d"]), "x, y"),
    ],
)
def test_errors_name_the_parameter(call, name):
    with pytest.raises(ParameterError) as info:
        call()
    assert info.value.name == name


def _flat(d, prefix=""):
    """Leaves of a nested dict as ``{path: value}``."""
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def test_batched_force_comparisons_equal_one_call_each(shared_data):
    """compare_forces_many (the long-capture path) gives each stretch the statistics
    compare_forces gives it alone, on real plate forces: stretches of one stance, a
    gap-holding stretch, a stretch too short to compare."""
    from gaitlab.evaluation.comparisons import compare_forces, compare_forces_many
    from gaitlab.io.mot_reader import read_opensim_table

    names, data, _ = read_opensim_table(
        shared_data / "opensim-gait2354" / "subject01_walk1_grf.mot")
    cols = [names.index(f"ground_force_v{c}") for c in "xyz"]
    measured = data[::10, cols]  # 60 Hz
    n = measured.shape[0]
    t = np.arange(n) / 60.0
    estimated = measured * 1.05 + 20.0 * np.sin(2 * np.pi * 3 * t)[:, None]
    estimated[40:43] = np.nan
    items = []
    for i, (a, b) in enumerate(((5, 40), (38, 70), (70, 72), (90, 140))):
        mask = np.zeros(n, bool)
        mask[a:b] = True
        items.append((estimated, measured, mask, "right", f"stretch {i}"))
    batched = compare_forces_many(items, 60.0, 72.6)
    assert len(batched) == len(items)
    for item, got in zip(items, batched, strict=True):
        want = compare_forces(item[0], item[1], item[2], 60.0, 72.6, side=item[3],
                              what=item[4])
        g, w = _flat(got.to_dict()), _flat(want.to_dict())
        assert g.keys() == w.keys()
        for k, v in w.items():
            if isinstance(v, float):
                assert g[k] == pytest.approx(v, rel=1e-12, abs=1e-12), k
            else:
                assert g[k] == v, k
    assert batched[2].stats is None and batched[0].stats is not None
