"""``np.stack`` of a few equal-shaped arrays without its per-call checks.

``np.stack`` converts each input, checks that the shapes agree (a set of shapes), expands
each array's dimensions through ``normalize_axis_index`` and concatenates: ~10-15 us on
the 3-20 small arrays a 73-frame analysis stacks, a few dozen times an analysis.
:func:`stack` is the same concatenation -- the same values, shape and dtype -- for the
usual case (ndarrays of one shape, a non-negative axis) and ``np.stack`` itself
otherwise.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["stack"]

_ALL = slice(None)


def stack(arrays: Sequence[np.ndarray], axis: int = 0) -> np.ndarray:
    """``np.stack(arrays, axis=axis)``, the same array."""
    if not arrays:
        return np.stack(arrays, axis=axis)
    first = arrays[0]
    shape = getattr(first, "shape", None)
    for a in arrays:
        if type(a) is not np.ndarray or a.shape != shape:
            return np.stack(arrays, axis=axis)
    if axis == 0 and len(shape) >= 1:
        # one copy of the data, the new axis first: a view of that copy
        return np.concatenate(arrays).reshape((len(arrays), *shape))
    if not 0 <= axis <= len(shape):
        return np.stack(arrays, axis=axis)
    index = (_ALL,) * axis + (None,)
    return np.concatenate([a[index] for a in arrays], axis=axis)
