"""The parameters of every adaptation: small frozen dataclasses that validate themselves.

A value outside its range is a :class:`~gaitlab.errors.ParameterError` naming the
parameter, its value and the range -- never a silent clamp.  Every parameter has a
*neutral* value (``None`` for "keep the character's own", or 1 for a factor); an
adaptation whose parameters are all neutral returns the original motion unchanged, the
very same arrays (:attr:`RetargetParameters.is_neutral`...).

Ranges are those the method studies (Pronost & Dumont 2007, sections 6.2 and 6.3):

=================  ==========  =========================================================
parameter          range       meaning
=================  ==========  =========================================================
scale              0.5 -- 2.0  every segment length times ``scale``
femur_tibia        0.7 -- 1.3  thigh / shank length, each leg's length kept (standard
                               0.95; ``None``: the character's own)
upper_lower        0.5 -- 1.1  (trunk + head) / (pelvis + thigh + shank), lengths
                               between joint centres, the sum kept (``None``: the
                               character's own, ~0.75 for adults)
structure          26 or 38    the skeleton's structure (``None``: unchanged)
step_length        0.7 -- 1.5  stride length times the factor, cadence kept
erect              0.8 -- 1.2  1: the rest posture; below: a bent style, above: more
                               erect than the rest posture (see interpolation)
velocity           0.67--1.33  walking speed times the factor by playing the motion
                               faster (cadence times the factor, strides kept)
weight             0 -- 1      blend of two motions: 0 the first, 1 the second
=================  ==========  =========================================================
"""

from __future__ import annotations

import math
import numbers
from dataclasses import asdict, dataclass, fields
from typing import Any

from gaitlab.errors import ParameterError

__all__ = [
    "RANGES",
    "STANDARD_FEMUR_TIBIA",
    "MASS_RULES",
    "PLANT_MODES",
    "RetargetParameters",
    "InterpolationParameters",
    "BlendParameters",
    "changed",
]

#: Allowed ranges, inclusive.
RANGES: dict[str, tuple[float, float]] = {
    "scale": (0.5, 2.0),
    "femur_tibia": (0.7, 1.3),
    "upper_lower": (0.5, 1.1),
    "step_length": (0.7, 1.5),
    "erect": (0.8, 1.2),
    "velocity": (0.67, 1.33),
    "weight": (0.0, 1.0),
    "mass_kg": (10.0, 300.0),
}

#: The method's standard thigh/shank length ratio.
STANDARD_FEMUR_TIBIA = 0.95

#: How the new body's mass follows the morphology when the user gives none:
#: ``tables``: the anthropometric tables' stature-mass relation (de Leva's reference
#: subjects' body-mass index, mass proportional to stature squared) applied to the
#: character's own mass; ``keep``: the character's mass; ``cube``: mass proportional to
#: the volume (stature cubed, same density and build).
MASS_RULES = ("tables", "keep", "cube")

#: How stance feet are re-planted: ``lock`` keeps the transformed original foot path and
#: removes any drift relative to the ground while the foot is flat; ``preserve`` keeps
#: the transformed original foot path as it is (it slides exactly as the original did).
PLANT_MODES = ("lock", "preserve")


#: Fields that say *how* an adaptation is carried out rather than what it changes.
_HOW = ("mass_rule", "plant", "side")
#: Neutral values of the factors (every other field is neutral when None).
_NEUTRAL = {"scale": 1.0, "step_length": 1.0, "erect": 1.0, "velocity": 1.0, "weight": 0.0}


def changed(params: Any) -> list[tuple[str, Any]]:
    """``(field, value)`` of every parameter of ``params`` that is not neutral, in the
    dataclass' order: what an adaptation changes, for names and descriptions."""
    out = []
    for f in fields(params):
        v = getattr(params, f.name)
        if f.name not in _HOW and v != _NEUTRAL.get(f.name) and v is not None:
            out.append((f.name, v))
    return out


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ParameterError(name, value, "a number")
    v = float(value)
    if not math.isfinite(v):
        raise ParameterError(name, value, "a finite number")
    return v


def _in_range(name: str, value: Any) -> float:
    v = _number(name, value)
    lo, hi = RANGES[name]
    if not lo <= v <= hi:
        raise ParameterError(name, value, f"a value between {lo:g} and {hi:g}")
    return v


@dataclass(frozen=True)
class RetargetParameters:
    """Retargeting onto another morphology (see the module table).

    scale: global scale of every segment.  femur_tibia: thigh/shank ratio at constant leg
    length (None: keep).  upper_lower: upper/lower body ratio at constant height (None:
    keep).  structure: 26 or 38 (None: keep).  mass_kg: the new body's mass (None: from
    ``mass_rule``); gender: de Leva table of the new body (None: the character's).
    plant: ``lock`` or ``preserve`` (:data:`PLANT_MODES`).
    """

    scale: float = 1.0
    femur_tibia: float | None = None
    upper_lower: float | None = None
    structure: int | None = None
    mass_kg: float | None = None
    mass_rule: str = "tables"
    gender: str | None = None
    plant: str = "lock"

    def __post_init__(self) -> None:
        object.__setattr__(self, "scale", _in_range("scale", self.scale))
        for name in ("femur_tibia", "upper_lower", "mass_kg"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, _in_range(name, v))
        if self.structure is not None and (isinstance(self.structure, bool)
                                           or self.structure not in (26, 38)):
            raise ParameterError("structure", self.structure, "26 or 38")
        if self.structure is not None:
            object.__setattr__(self, "structure", int(self.structure))
        if self.mass_rule not in MASS_RULES:
            raise ParameterError("mass_rule", self.mass_rule, " or ".join(MASS_RULES))
        if self.gender is not None and self.gender not in ("male", "female"):
            raise ParameterError("gender", self.gender, "male or female")
        if self.plant not in PLANT_MODES:
            raise ParameterError("plant", self.plant, " or ".join(PLANT_MODES))

    @property
    def changes_morphology(self) -> bool:
        return (self.scale != 1.0 or self.femur_tibia is not None
                or self.upper_lower is not None)

    @property
    def is_neutral(self) -> bool:
        """No change at all: no new length, structure, mass or gender."""
        return (not self.changes_morphology and self.structure is None
                and self.mass_kg is None and self.gender is None)

    def to_dict(self) -> dict[str, Any]:
        return {"adaptation": "retarget", **asdict(self)}


@dataclass(frozen=True)
class InterpolationParameters:
    """Interpolation of the gait: step length, erect percentile, walking velocity.

    All three are factors with neutral value 1; they are applied in that order (step
    length, then style, then speed).  plant: how stance feet are re-planted
    (:data:`PLANT_MODES`).
    """

    step_length: float = 1.0
    erect: float = 1.0
    velocity: float = 1.0
    plant: str = "lock"

    def __post_init__(self) -> None:
        for name in ("step_length", "erect", "velocity"):
            object.__setattr__(self, name, _in_range(name, getattr(self, name)))
        if self.plant not in PLANT_MODES:
            raise ParameterError("plant", self.plant, " or ".join(PLANT_MODES))

    @property
    def is_neutral(self) -> bool:
        return self.step_length == 1.0 and self.erect == 1.0 and self.velocity == 1.0

    def to_dict(self) -> dict[str, Any]:
        return {"adaptation": "interpolate", **asdict(self)}


@dataclass(frozen=True)
class BlendParameters:
    """A blend of two motions registered on their gait cycles: ``weight`` of the second.

    weight 0 returns the first motion unchanged; side: the foot whose strikes delimit the
    gait cycles (``right`` or ``left``).
    """

    weight: float = 0.5
    side: str = "right"
    plant: str = "lock"

    def __post_init__(self) -> None:
        object.__setattr__(self, "weight", _in_range("weight", self.weight))
        if self.side not in ("right", "left"):
            raise ParameterError("side", self.side, "right or left")
        if self.plant not in PLANT_MODES:
            raise ParameterError("plant", self.plant, " or ".join(PLANT_MODES))

    @property
    def is_neutral(self) -> bool:
        return self.weight == 0.0

    def to_dict(self) -> dict[str, Any]:
        return {"adaptation": "blend", **asdict(self)}
