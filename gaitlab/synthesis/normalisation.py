"""Normalised forces and torques: per kilogram, or dimensionless (Hof 1996).

The method (Pronost & Dumont 2007, section 7) found body mass the most influential
morphological parameter and normalises the forces and torques its analysis extracts by
it, so that they can drive another character: ``F / m`` (N/kg) and ``C / m`` (N·m/kg),
then times the target's mass.  Hof (1996, *Gait & Posture* 4:222, "Scaling gait data to
body size") scales to dimensionless numbers instead: forces by body weight ``m g``,
moments by body weight times leg length ``m g l``, so that geometrically similar
characters of different sizes compare (and are driven) alike.

:func:`normalise` and :func:`denormalise` are exact inverses; :func:`scale_factor` is the
multiplier one mode applies to one kind of quantity.  :func:`cycle_grf` and
:func:`compare_cycles` make the method's table-3 comparison: each trial's normalised
ground reaction over its mean gait cycle against a reference trial's, with the method's
statistics (:mod:`gaitlab.evaluation.statistics`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gaitlab.errors import ParameterError
from gaitlab.gravity import GRAVITY_M_S2

__all__ = ["MODES", "GRAVITY_M_S2", "Morphology", "scale_factor", "normalise", "denormalise",
           "unit", "CycleGRF", "cycle_grf", "compare_cycles"]

#: ``none`` (raw), ``mass`` (per kg, the method's), ``dimensionless`` (Hof 1996).
MODES = ("none", "mass", "dimensionless")
KINDS = ("force", "torque")


@dataclass(frozen=True)
class Morphology:
    """What normalisation needs of a character: mass (kg) and leg length (m, hip centre to
    floor in standing; only the dimensionless mode uses it)."""

    mass_kg: float
    leg_length_m: float = float("nan")

    def __post_init__(self) -> None:
        if not (np.isfinite(self.mass_kg) and self.mass_kg > 0):
            raise ParameterError("mass", self.mass_kg, "a positive body mass in kg")


def _check(mode: str, kind: str) -> None:
    if mode not in MODES:
        raise ParameterError("normalise", mode, " | ".join(MODES))
    if kind not in KINDS:
        raise ParameterError("kind", kind, " | ".join(KINDS))


def scale_factor(mode: str, kind: str, morph: Morphology) -> float:
    """The divisor of ``kind`` (``force`` or ``torque``) in ``mode`` for ``morph``.

    none: 1; mass: m; dimensionless: m g (force) or m g l (torque).
    """
    _check(mode, kind)
    if mode == "none":
        return 1.0
    if mode == "mass":
        return float(morph.mass_kg)
    weight = morph.mass_kg * GRAVITY_M_S2
    if kind == "force":
        return weight
    if not (np.isfinite(morph.leg_length_m) and morph.leg_length_m > 0):
        raise ParameterError("leg length", morph.leg_length_m,
                             "a positive leg length in m (dimensionless torques)")
    return weight * float(morph.leg_length_m)


def normalise(values: np.ndarray, mode: str, kind: str, morph: Morphology) -> np.ndarray:
    """``values`` (N or N·m, any shape) divided by :func:`scale_factor`."""
    return np.asarray(values, float) / scale_factor(mode, kind, morph)


def denormalise(values: np.ndarray, mode: str, kind: str, morph: Morphology) -> np.ndarray:
    """Normalised ``values`` back to N or N·m for the character ``morph``."""
    return np.asarray(values, float) * scale_factor(mode, kind, morph)


def unit(mode: str, kind: str) -> str:
    """The unit of normalised ``kind`` values (for tables and plots)."""
    _check(mode, kind)
    if mode == "none":
        return "N" if kind == "force" else "N·m"
    if mode == "mass":
        return "N/kg" if kind == "force" else "N·m/kg"
    return "BW" if kind == "force" else "BW·L"


# --------------------------------------------------------------------------- table 3
@dataclass(frozen=True, eq=False)
class CycleGRF:
    """One trial's ground reaction over its gait cycle, normalised.

    curve / sd: ``(samples, 3)`` mean and standard deviation over the trial's whole
    cycles of the total ground reaction (anterior-posterior, medio-lateral, vertical;
    canonical axes), in :func:`unit` (``mode``, ``"force"``); percent: ``(samples,)`` 0-100 %
    of the cycle (heel strike to heel strike of one foot); source: ``plates`` or
    ``estimated``.
    """

    name: str
    mode: str
    curve: np.ndarray
    sd: np.ndarray
    percent: np.ndarray
    n_cycles: int
    cycle_s: float
    source: str
    morphology: Morphology

    @property
    def unit(self) -> str:
        return unit(self.mode, "force")


def cycle_grf(name: str, time: np.ndarray, force: np.ndarray, strikes_s, mode: str,
              morph: Morphology, source: str, samples: int = 101) -> CycleGRF:
    """The mean normalised total GRF ``force (n, 3)`` N over the cycles between
    consecutive heel strikes ``strikes_s`` (s) of one foot."""
    _check(mode, "force")
    t = np.asarray(time, float)
    f = np.asarray(force, float)
    strikes = np.sort(np.asarray(strikes_s, float))
    strikes = strikes[(strikes >= t[0]) & (strikes <= t[-1])]
    if strikes.size < 2:
        raise ParameterError(f"trial {name}", f"{strikes.size} heel strike(s)",
                             "at least one whole gait cycle (two heel strikes of one foot)")
    pct = np.linspace(0.0, 100.0, samples)
    curves = []
    for a, b in zip(strikes[:-1], strikes[1:], strict=True):
        ts = a + (b - a) * pct / 100.0
        curves.append(np.stack([np.interp(ts, t, np.nan_to_num(f[:, i])) for i in range(3)],
                               axis=1))
    arr = normalise(np.stack(curves), mode, "force", morph)
    return CycleGRF(name, mode, arr.mean(axis=0), arr.std(axis=0), pct, len(curves),
                    float(np.mean(np.diff(strikes))), source, morph)


def compare_cycles(cycles: list[CycleGRF], reference: int = 0) -> list[dict]:
    """The method's statistics (RMS(2), E.A, CC.A, Deriv.; section 7.1) of every trial's
    normalised cycle GRF against the reference's, over the normalised cycle (the
    derivative is per 1 % of the cycle)."""
    from gaitlab.evaluation.statistics import compare_curves

    if not cycles:
        raise ParameterError("trials", 0, "at least one trial")
    if not 0 <= reference < len(cycles):
        raise ParameterError("reference", reference, f"an index below {len(cycles)}")
    ref = cycles[reference]
    rows = []
    for c in cycles:
        cmp_ = compare_curves(c.curve, ref.curve, rate_hz=1.0, labels=("ap", "ml", "vertical"))
        rows.append({
            "trial": c.name, "source": c.source, "mass_kg": c.morphology.mass_kg,
            "cycles": c.n_cycles, "cycle_s": round(c.cycle_s, 4), "unit": c.unit,
            "reference": ref.name,
            "rms": cmp_.rmse, "ea": cmp_.euclidean_average, "cca": cmp_.correlation_average,
            "deriv": cmp_.derivative_difference,
            "vertical_r": float(cmp_.pearson_r_per_component[2]),
            "vertical_rmse": float(cmp_.rmse_per_component[2]),
            "vertical_peak": float(np.max(c.curve[:, 2])),
        })
    return rows
