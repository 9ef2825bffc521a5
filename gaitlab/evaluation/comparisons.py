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
    "compare_forces_many",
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


def compare_forces_many(
    items: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray, str, str]],
    rate_hz: float,
    body_mass_kg: float,
    *,
    p: float = 2,
) -> list[ForceComparison]:
    """:func:`compare_forces` of each ``(estimated, measured, frames, side, what)``, the
    statistics of all of them computed together, over their selected frames end to end.

    A long capture compares hundreds of plate stretches; one call each costs ~50 small
    numpy reductions.  Here each statistic is one segmented reduction (``reduceat``) over
    the concatenated stretches, each stretch its own segment.  Per-component sums are
    taken frame after frame as before (the same numbers); the pooled sums (overall
    RMS(p), E.A, Deriv.) add in another order than numpy's pairwise sum and may differ in
    the last bit (relative ~1e-16).  Orders other than 2 fall back to one call each.
    """
    mass = float(body_mass_kg)
    if not mass > 0:
        raise ParameterError("body_mass_kg", body_mass_kg, "a positive mass")
    pf = st._check_p(p)
    rate = st._check_rate(rate_hz)
    out: list[ForceComparison | None] = []
    xs, ys, where = [], [], []
    for estimated, measured, frames, side, what in items:
        est = np.asarray(estimated, float)
        meas = np.asarray(measured, float)
        mask = np.asarray(frames, bool)
        if est.shape != meas.shape or est.ndim != 2 or mask.shape != est.shape[:1]:
            raise ParameterError("estimated/measured/frames",
                                 (est.shape, meas.shape, mask.shape),
                                 "(n, 3) forces and an (n,) frame mask")
        ok = mask & np.isfinite(est).all(axis=1) & np.isfinite(meas).all(axis=1)
        n_ok = int(ok.sum())
        if n_ok < 3:
            out.append(ForceComparison(side, n_ok, mass, None, what))
        elif pf != 2.0 or est.shape[1] != len(GRF_COMPONENTS):
            out.append(ForceComparison(side, n_ok, mass,
                                       _compare_curves_once(est[ok], meas[ok], rate, pf), what))
        else:
            out.append(None)
            xs.append(est[ok])
            ys.append(meas[ok])
            where.append((len(out) - 1, side, what))
    if not xs:
        return out  # type: ignore[return-value]
    for (i, side, what), stats in zip(where, _compare_segments(xs, ys, rate), strict=True):
        out[i] = ForceComparison(side, stats.n_frames, mass, stats, what)
    return out  # type: ignore[return-value]


def _compare_segments(xs: list[np.ndarray], ys: list[np.ndarray], rate: float
                      ) -> list[CurveComparison]:
    """:func:`_compare_curves_once` (p = 2) of each finite ``(m, 3)`` pair, m >= 3, as
    segmented reductions over the pairs end to end."""
    lengths = np.array([len(x) for x in xs])
    starts = np.concatenate(([0], np.cumsum(lengths)[:-1]))
    ends = starts + lengths
    seg = np.repeat(np.arange(len(xs)), lengths)
    x = np.concatenate(xs)
    y = np.concatenate(ys)
    m = lengths.astype(float)[:, None]
    add, big, small = np.add.reduceat, np.maximum.reduceat, np.minimum.reduceat
    # Every sample is valid (the caller kept finite frames only), so the masked
    # statistics reduce to plain ones: the same operations as _compare_curves_once.
    abs_d = np.abs(x - y)
    # RMS(2) pooled over the components, scaled by the largest error first.
    scale_o = big(abs_d.max(axis=1), starts)
    safe_o = np.where(scale_o > 0, scale_o, 1.0)
    mean_o = add(((abs_d / safe_o[seg, None]) ** 2.0).sum(axis=1), starts) / (3 * lengths)
    overall = mean_o ** (1.0 / 2.0) * safe_o
    # RMS(2) per component.
    scale = big(abs_d, starts, axis=0)
    safe = np.where(scale > 0, scale, 1.0)
    per = (add((abs_d / safe[seg]) ** 2.0, starts, axis=0) / m) ** (1.0 / 2.0) * safe
    # relative RMSE: over the span of the measured curve.
    span = big(y, starts, axis=0) - small(y, starts, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.where(span > 0, per / np.where(span > 0, span, 1), np.nan)
    # Pearson's r.
    mx = add(x, starts, axis=0) / m
    my = add(y, starts, axis=0) / m
    dx = x - mx[seg]
    dy = y - my[seg]
    sxy = add(dx * dy, starts, axis=0)
    sxx = add(dx * dx, starts, axis=0)
    syy = add(dy * dy, starts, axis=0)
    defined = ((big(x, starts, axis=0) != small(x, starts, axis=0))
               & (big(y, starts, axis=0) != small(y, starts, axis=0)))
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.where(defined, sxy / np.sqrt(np.where(defined, sxx * syy, 1.0)), np.nan)
    r = np.clip(r, -1.0, 1.0)
    # Euclidean average.
    ea = add(np.linalg.norm(x - y, axis=1), starts) / lengths
    # Derivative difference: np.gradient of each segment (central inside, one-sided at
    # both ends), as np.gradient computes them.
    dt = 1.0 / rate
    gx, gy = np.empty_like(x), np.empty_like(y)
    for g, f in ((gx, x), (gy, y)):
        g[1:-1] = (f[2:] - f[:-2]) / (2.0 * dt)
        g[starts] = (f[starts + 1] - f[starts]) / dt
        g[ends - 1] = (f[ends - 1] - f[ends - 2]) / dt
    abs_g = np.abs(gx - gy)
    deriv_per = add(abs_g, starts, axis=0) / m
    deriv = add(abs_g.sum(axis=1), starts) / (3 * lengths)
    out = []
    for k in range(len(xs)):
        n = int(lengths[k])
        per_k, rel_k, r_k = per[k].copy(), rel[k].copy(), r[k].copy()
        out.append(CurveComparison(
            p=2.0, n_frames=n, n_valid_frames=n, labels=GRF_COMPONENTS,
            rms_p=float(overall[k]), rmse=float(overall[k]),
            relative_rmse=st._nanmean(rel_k), correlation_average=st._nanmean(r_k),
            euclidean_average=float(ea[k]), derivative_difference=float(deriv[k]),
            rms_p_per_component=per_k, rmse_per_component=per_k.copy(),
            relative_rmse_per_component=rel_k, pearson_r_per_component=r_k,
            derivative_difference_per_component=deriv_per[k].copy()))
    return out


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
