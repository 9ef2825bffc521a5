"""make_frozen: the same frozen dataclass instances as their ``__init__``, quicker."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gaitlab.dynamics.body_motion import SegmentMotion
from gaitlab.dynamics.newton_euler import JointLoad
from gaitlab.frozen import make_frozen
from gaitlab.model.anthropometry import SegmentParameters, segment_parameters
from gaitlab.model.body_model import SegmentModel
from gaitlab.model.skeleton import DHFrame, SkeletonJoint


def _same(a, b) -> None:
    assert type(a) is type(b)
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.tobytes() == y.tobytes()
        else:
            assert x == y or (x != x and y != y), f.name


def test_make_frozen_is_the_init():
    values = (3, 1, 0, 0.1, -0.0, 0.3, 0.4, 0.5, 0.6, 2, "hip_r", "thigh_r", np.eye(3))
    a, b = make_frozen(DHFrame, *values), DHFrame(*values)
    _same(a, b)
    assert a.to_dict() == b.to_dict()
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.gamma = 1.0
    j = (None, "knee_r", "thigh_r", "shank_r", "pin", np.zeros(3), np.eye(3), ("knee_r.rz",),
         True, "why")
    _same(make_frozen(SkeletonJoint, *j), SkeletonJoint(*j))
    s = ("thigh_r", "pelvis", "thigh", 0.4, "markers", 7.0, np.zeros(3), np.eye(3), False,
         "de Leva", 0.1)
    _same(make_frozen(SegmentModel, *s), SegmentModel(*s))
    rng = np.random.default_rng(0)
    rot, v = np.broadcast_to(np.eye(3), (4, 3, 3)), rng.normal(size=(4, 3))
    jl = ("knee_r", "thigh_r", "shank_r", v, v + 1, v + 2, rot, rot)
    a, b = make_frozen(JointLoad, *jl), JointLoad(*jl)
    _same(a, b)
    assert a.force_in_child.tobytes() == b.force_in_child.tobytes()  # cached properties
    sm = ("shank_r", "thigh_r", "shank", 3.0, np.eye(3), rot, v, v, v, v, v, "knee_r", v)
    _same(make_frozen(SegmentMotion, *sm), SegmentMotion(*sm))
    p = segment_parameters("thigh", 0.41, 72.6, "male")
    _same(p, SegmentParameters(**{f.name: getattr(p, f.name)
                                  for f in dataclasses.fields(p)}))


def test_make_frozen_refuses_what_it_cannot_fill():
    with pytest.raises(TypeError):
        make_frozen(DHFrame, 1, 2)  # every field is needed

    @dataclasses.dataclass
    class Mutable:
        x: int

    with pytest.raises(TypeError):
        make_frozen(Mutable, 1)

    @dataclasses.dataclass(frozen=True)
    class Checked:
        x: int

        def __post_init__(self):
            raise ValueError

    with pytest.raises(TypeError):
        make_frozen(Checked, 1)
