"""Gravity, one value for all of gaitlab (the analysis, the sample's physics, MuJoCo).

A module of its own, without imports beyond numpy, so that anything (the desktop app's
views too) can use it without loading the dynamics.
"""

from __future__ import annotations

import numpy as np

__all__ = ["GRAVITY", "GRAVITY_M_S2"]

#: Gravitational acceleration, m/s² (magnitude).
GRAVITY_M_S2 = 9.81
#: Gravitational acceleration, m/s², canonical lab frame (X forward, Y left, Z up).
GRAVITY = np.array([0.0, 0.0, -GRAVITY_M_S2])
