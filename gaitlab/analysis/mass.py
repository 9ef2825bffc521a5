"""Which body mass the analysis uses, and why.

The user's value wins; then the force plates' -- the mean vertical reaction over whole
gait cycles when the plates see every contact of them
(:func:`gaitlab.dynamics.body_mass_from_plates`), else Newton's second law over the
single-support stances that land on a plate
(:func:`gaitlab.dynamics.body_mass.body_mass_from_stances`); then the file's own value;
last the estimate from the stature.  The plates are read with the support phases the
kinematics detect (never the other way round).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gaitlab.capture.model import ForcePlate
from gaitlab.dynamics import BodyMotion, SupportPhases, body_mass_from_plates
from gaitlab.dynamics._signal import runs
from gaitlab.dynamics.body_mass import BodyMassEstimate, body_mass_from_stances
from gaitlab.dynamics.lab_inverse_dynamics import plates_to_feet
from gaitlab.dynamics.support import SIDES
from gaitlab.errors import ParameterError

__all__ = ["PlateMass", "mass_from_plates", "MIN_MASS_KG", "MAX_MASS_KG"]

MIN_MASS_KG = 10.0
MAX_MASS_KG = 300.0


@dataclass(frozen=True)
class PlateMass:
    """What the plates say of the mass: the estimate used (or None) and every attempt."""

    estimate: BodyMassEstimate | None
    attempts: tuple[tuple[str, BodyMassEstimate], ...]

    @property
    def mass_kg(self) -> float | None:
        return None if self.estimate is None else self.estimate.mass_kg

    def to_dict(self) -> dict[str, Any]:
        def one(e: BodyMassEstimate) -> dict[str, Any]:
            return {"mass_kg": None if e.mass_kg is None else round(e.mass_kg, 3),
                    "measurable": e.measurable, "reason": e.reason,
                    "cycles": e.n_cycles or None,
                    "window_s": None if not np.isfinite(e.start_s)
                    else [round(e.start_s, 4), round(e.stop_s, 4)]}
        return {name: one(e) for name, e in self.attempts}


#: Frames at each end of a detected contact that need no plate under them: the detected
#: instants may precede or follow the plate's by a frame or two.
EDGE_S = 0.05


def _covered(support: SupportPhases, on_plate: dict[str, np.ndarray]) -> np.ndarray:
    """Frames where every foot in contact stands on a loaded plate (contact edges spared)."""
    edge = max(1, int(round(EDGE_S * support.rate_hz)))
    ok = np.ones(support.n_frames, dtype=bool)
    for s in SIDES:
        c = support.contact[s]
        core = c.copy()
        starts, stops = runs(c)
        for a, b in zip(starts, stops, strict=True):
            core[a:min(b, a + edge)] = False
            core[max(a, b - edge):b] = False
        ok &= ~core | on_plate[s]
    return ok


def mass_from_plates(body: BodyMotion, support: SupportPhases,
                     plates: Sequence[ForcePlate], feet: tuple | None = None) -> PlateMass:
    """The plates' body mass (see the module): whole cycles first, then stances.

    feet: ``plates_to_feet(body, plates)`` when the caller has it already.
    """
    attempts: list[tuple[str, BodyMassEstimate]] = []
    if not plates:
        return PlateMass(None, ())
    try:
        grf, _, _, _ = feet if feet is not None else plates_to_feet(body, plates)
    except ParameterError as exc:
        attempts.append(("plates", BodyMassEstimate(None, False, str(exc))))
        return PlateMass(None, tuple(attempts))
    fz = {s: grf[s].force[:, 2] for s in SIDES}
    on = {s: np.nan_to_num(fz[s]) > min(p.threshold_n for p in plates) for s in SIDES}
    try:
        whole = body_mass_from_plates(plates, support, body,
                                      covered=_covered(support, on))
    except ParameterError as exc:
        whole = BodyMassEstimate(None, False, str(exc))
    attempts.append(("whole cycles", whole))
    if whole.measurable and MIN_MASS_KG <= whole.mass_kg <= MAX_MASS_KG:
        return PlateMass(whole, tuple(attempts))
    stances = body_mass_from_stances(fz, on, support, body)
    attempts.append(("single-support stances", stances))
    if stances.measurable and MIN_MASS_KG <= stances.mass_kg <= MAX_MASS_KG:
        return PlateMass(stances, tuple(attempts))
    return PlateMass(None, tuple(attempts))
