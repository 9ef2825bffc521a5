"""Estimated against measured: ground reactions per foot, generalized forces per coordinate.

Both comparisons use the method's statistics (:mod:`gaitlab.evaluation.statistics`):
RMS(p), E.A, CC.A and Deriv. of every curve, plus, per component, the RMSE and Pearson's
r.  Forces are compared in N and also reported per kilogram of body mass (N/kg), joint
moments in N·m and N·m/kg, so subjects of different masses read alike.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gaitlab.errors import ParameterError
from gaitlab.evaluation import statistics as st
from gaitlab.evaluation.statistics import CurveComparison, compare_curves

__all__ = [
    "GRF_COMPONENTS",
    "ForceComparison",
    "compare_forces",
    "MomentComparison",
    "compare_moments",
]

#: Names of the canonical force components (X forward, Y left, Z up).
GRF_COMPONENTS = ("anterior_posterior", "medio_lateral", "vertical")


def _num(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


@dataclass(frozen=True, eq=False)
class ForceComparison:
    """One foot's estimated force ``(n, 3)`` against its measured force, on ``frames``.

    stats: the method's statistics of the 3-D curve (N); per component:
    ``rmse_n_per_kg`` and ``r`` (Pearson), in :data:`GRF_COMPONENTS` order.
    """

    side: str
    n_frames: int
    body_mass_kg: float
    stats: CurveComparison | None
    what: str = ""

    @property
    def rmse_n_per_kg(self) -> np.ndarray:
        if self.stats is None:
            return np.full(3, np.nan)
        return self.stats.rmse_per_component / self.body_mass_kg

    @property
    def r(self) -> np.ndarray:
        if self.stats is None:
            return np.full(3, np.nan)
        return self.stats.pearson_r_per_component

    def component(self, name: str) -> dict[str, float | None]:
        k = GRF_COMPONENTS.index(name)
        return {"rmse_n_per_kg": _num(self.rmse_n_per_kg[k]), "r": _num(self.r[k])}

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"side": self.side, "frames": self.n_frames, "what": self.what,
                               "body_mass_kg": self.body_mass_kg}
        if self.stats is None:
            out["statistics"] = None
            return out
        s = self.stats
        out["statistics"] = s.to_dict()
        out["statistics_n_per_kg"] = {
            "rms_p": _num(s.rms_p / self.body_mass_kg),
            "euclidean_average": _num(s.euclidean_average / self.body_mass_kg),
            "correlation_average": _num(s.correlation_average),
            "derivative_difference": _num(s.derivative_difference / self.body_mass_kg),
        }
        out["components"] = {c: self.component(c) for c in GRF_COMPONENTS}
        return out


def compare_forces(
    estimated: np.ndarray,
    measured: np.ndarray,
    frames: np.ndarray,
    rate_hz: float,
    body_mass_kg: float,
    *,
    side: str = "",
    what: str = "",
    p: float = 2,
) -> ForceComparison:
    """The method's statistics of one foot's force over the ``frames`` mask (N and N/kg).

    Frames where either force is NaN are left out (see the statistics' gap rules); with
    fewer than three frames left the comparison is empty (``stats`` None).  The
    derivative difference is taken over the selected frames as one curve, so a mask made
    of several stretches is best compared stretch by stretch.
    """
    est = np.asarray(estimated, float)
    meas = np.asarray(measured, float)
    mask = np.asarray(frames, bool)
    if est.shape != meas.shape or est.ndim != 2 or mask.shape != est.shape[:1]:
        raise ParameterError("estimated/measured/frames", (est.shape, meas.shape, mask.shape),
                             "(n, 3) forces and an (n,) frame mask")
    if not body_mass_kg > 0:
        raise ParameterError("body_mass_kg", body_mass_kg, "a positive mass")
    ok = mask & np.isfinite(est).all(axis=1) & np.isfinite(meas).all(axis=1)
    if ok.sum() < 3:
        return ForceComparison(side, int(ok.sum()), float(body_mass_kg), None, what)
    stats = _compare_curves_once(est[ok], meas[ok], rate_hz, p)
    return ForceComparison(side, int(ok.sum()), float(body_mass_kg), stats, what)


def _compare_curves_once(x: np.ndarray, y: np.ndarray, rate_hz: float, p: float
                         ) -> CurveComparison:
    """:func:`compare_curves` of a force curve (labels :data:`GRF_COMPONENTS`), the same
    numbers by the same operations, each intermediate computed once.

    ``compare_curves`` recomputes the differences, the per-component errors and the
    derivatives in each of its ten statistics (~4 ms a call); a long capture compares
    hundreds of plate stretches.
    """
    pf = st._check_p(p)
    rate = st._check_rate(rate_hz)
    xa, ya, valid = st._pair(x, y)
    if xa.shape[1] != len(GRF_COMPONENTS) or xa.shape[0] < 2:
        return compare_curves(xa, ya, rate, p=pf, labels=GRF_COMPONENTS)
    abs_d = np.abs(np.where(valid, xa - ya, 0.0))
    flat_d, flat_v = abs_d.ravel(), valid.ravel()
    overall_p = float(st._power_mean(flat_d, flat_v, pf, 0))
    overall_2 = overall_p if pf == 2.0 else float(st._power_mean(flat_d, flat_v, 2.0, 0))
    per_p = np.asarray(st._power_mean(abs_d, valid, pf, 0), dtype=float)
    per_2 = per_p if pf == 2.0 else np.asarray(st._power_mean(abs_d, valid, 2.0, 0), float)
    # relative_rmse
    top = np.where(valid, ya, -np.inf).max(axis=0)
    bottom = np.where(valid, ya, np.inf).min(axis=0)
    span = top - bottom
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.where(valid.any(axis=0) & (span > 0), per_2 / np.where(span > 0, span, 1),
                       np.nan)
    rel = np.asarray(rel, dtype=float)
    # pearson_r
    n = valid.sum(axis=0)
    mx = st._masked_mean(xa, valid, 0)
    my = st._masked_mean(ya, valid, 0)
    dx = np.where(valid, xa - mx, 0.0)
    dy = np.where(valid, ya - my, 0.0)
    sxy = (dx * dy).sum(axis=0)
    sxx = (dx * dx).sum(axis=0)
    syy = (dy * dy).sum(axis=0)
    defined = (n >= 2) & ~st._constant(xa, valid) & ~st._constant(ya, valid)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.where(defined, sxy / np.sqrt(np.where(defined, sxx * syy, 1.0)), np.nan)
    r = np.asarray(np.clip(r, -1.0, 1.0), dtype=float)
    # euclidean_average
    rows = valid.all(axis=1)
    ea = float(np.linalg.norm(xa[rows] - ya[rows], axis=1).mean()) if rows.any() else math.nan
    # derivative_difference
    dt = 1.0 / rate
    with np.errstate(invalid="ignore"):
        gx = np.gradient(xa, dt, axis=0)
        gy = np.gradient(ya, dt, axis=0)
    gvalid = np.isfinite(gx) & np.isfinite(gy)
    abs_g = np.abs(np.where(gvalid, gx - gy, 0.0))
    deriv_per = np.asarray(st._masked_mean(abs_g, gvalid, 0), dtype=float)
    deriv = float(st._masked_mean(abs_g.ravel(), gvalid.ravel(), 0))
    return CurveComparison(
        p=pf, n_frames=int(xa.shape[0]), n_valid_frames=int(rows.sum()),
        labels=GRF_COMPONENTS, rms_p=overall_p, rmse=overall_2,
        relative_rmse=st._nanmean(rel), correlation_average=st._nanmean(r),
        euclidean_average=ea, derivative_difference=deriv,
        rms_p_per_component=per_p, rmse_per_component=per_2.copy() if per_2 is per_p
        else per_2, relative_rmse_per_component=rel, pearson_r_per_component=r,
        derivative_difference_per_component=deriv_per)


@dataclass(frozen=True, eq=False)
class MomentComparison:
    """Generalized forces against a reference, per coordinate (name -> statistics)."""

    body_mass_kg: float
    window_s: tuple[float, float]
    per_coordinate: dict[str, CurveComparison]

    def rmse_per_kg(self, name: str) -> float:
        return float(self.per_coordinate[name].rmse / self.body_mass_kg)

    def r(self, name: str) -> float:
        return float(self.per_coordinate[name].correlation_average)

    def to_dict(self) -> dict[str, Any]:
        out = {}
        for name, s in self.per_coordinate.items():
            d = s.to_dict()
            d.pop("per_component", None)
            d["rmse_per_kg"] = _num(s.rmse / self.body_mass_kg)
            d["r"] = _num(s.correlation_average)
            out[name] = d
        return {"body_mass_kg": self.body_mass_kg, "window_s": list(self.window_s),
                "coordinates": out}


def compare_moments(
    time: np.ndarray,
    estimated: Mapping[str, np.ndarray],
    ref_time: np.ndarray,
    reference: Mapping[str, np.ndarray],
    body_mass_kg: float,
    *,
    names: Sequence[str] | None = None,
    window_s: tuple[float, float] | None = None,
    p: float = 2,
) -> MomentComparison:
    """Each named generalized force against the reference's, on the reference's times.

    The estimate is linearly interpolated onto ``ref_time`` (within ``window_s`` when
    given, else the overlap of both); a name missing on either side is skipped.
    """
    t = np.asarray(time, float)
    rt = np.asarray(ref_time, float)
    lo, hi = window_s if window_s is not None else (max(t[0], rt[0]), min(t[-1], rt[-1]))
    sel = (rt >= lo - 1e-6) & (rt <= hi + 1e-6) & (rt >= t[0] - 1e-9) & (rt <= t[-1] + 1e-9)
    if sel.sum() < 3:
        raise ParameterError("window_s", (lo, hi), "a window holding at least 3 samples")
    rate = 1.0 / float(np.median(np.diff(rt[sel])))
    names = list(names) if names is not None else [n for n in reference if n in estimated]
    per = {}
    for name in names:
        if name not in estimated or name not in reference:
            continue
        est = np.asarray(estimated[name], float)
        good = np.isfinite(est)
        if good.sum() < 2:
            continue
        e = np.interp(rt[sel], t[good], est[good])
        per[name] = compare_curves(e, np.asarray(reference[name], float)[sel], rate, p=p,
                                   labels=(name,))
    return MomentComparison(float(body_mass_kg), (float(lo), float(hi)), per)
