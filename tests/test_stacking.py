"""gaitlab.stacking.stack against np.stack: values, shape, dtype, memory order."""

from __future__ import annotations

import numpy as np
import pytest

from gaitlab.stacking import stack


@pytest.mark.parametrize("shape", [(0,), (1,), (73,), (73, 3), (5, 3, 3), (4, 0, 2)])
@pytest.mark.parametrize("k", [1, 2, 13])
def test_stack_is_np_stack(shape, k):
    rng = np.random.default_rng(k)
    arrays = [rng.normal(size=shape) for _ in range(k)]
    if arrays[0].size:
        arrays[0].flat[0] = -0.0
        arrays[-1].flat[-1] = np.nan
    arrays.append(np.asfortranarray(rng.normal(size=shape)))  # another memory order
    arrays.append(rng.normal(size=shape + (2,))[..., 0])  # not contiguous
    for axis in range(len(shape) + 1):
        want = np.stack(arrays, axis=axis)
        got = stack(arrays, axis=axis)
        assert got.shape == want.shape and got.dtype == want.dtype
        assert np.array_equal(got, want, equal_nan=True)
        assert np.array_equal(np.signbit(got), np.signbit(want))
        assert got.flags.c_contiguous == want.flags.c_contiguous
    for axis in (-1, -2):
        assert np.array_equal(stack(arrays, axis=axis), np.stack(arrays, axis=axis),
                              equal_nan=True)


def test_stack_falls_back_on_np_stack():
    a, b = np.zeros((3, 2)), np.ones((3, 2), dtype=np.float32)
    assert stack([a, b]).dtype == np.stack([a, b]).dtype
    assert np.array_equal(stack([[1.0, 2.0], np.zeros(2)]), np.stack([[1.0, 2.0], np.zeros(2)]))
    assert np.array_equal(stack([np.float64(1.0), np.float64(2.0)]), [1.0, 2.0])
    with pytest.raises(ValueError):
        stack([np.zeros(2), np.zeros(3)])
    with pytest.raises(ValueError):
        stack([])
    ints = [np.arange(3), np.arange(3)]
    assert stack(ints).dtype == np.stack(ints).dtype
