"""Ground reaction forces from kinematics: the whole-body wrench and its split between feet.

The ground must apply the wrench of equations (2)–(3) (see
:func:`gaitlab.dynamics.newton_euler.whole_body_wrench`): the force
``F = sum m_l (a_l - g)`` and, about the centre of mass ``G``, the moment
``M = dH_G/dt``.  In single support it all goes to the support foot (the method's
recursion from the free effectors to that foot); in flight the ground applies nothing.
In double support (2)–(3) do not say how ``F`` and ``M`` are shared between the feet; a
*distribution strategy* decides.  Three are implemented, pluggable through
:func:`estimate_grf`:

``MethodMinimumNorm`` ("method")
    The method's own equations: FR1, FR2 applied at the support points O1, O2,
    ``FR1 + FR2 = F`` and ``GO1 x FR1 + GO2 x FR2 = M``.  These six equations have rank
    five (a force along O1O2 can be moved from one foot to the other without changing
    either sum) and no point-contact solution balances the moment about the O1O2 axis,
    so (2) is solved exactly and (3) in the least-squares, minimum-norm sense
    (Moore–Penrose pseudo-inverse of the cross product by O1 - O2): the moment about the
    O1O2 axis stays unexplained and the force along O1O2 is shared equally.  Single
    support: the whole wrench, its centre of pressure solved from the moment balance.
``SmoothTransition`` ("smooth_transition")
    The trailing foot hands the load over to the leading foot along a transfer function
    ``s(tau)`` of the double-support time ``tau`` in [0, 1] (after the "smooth
    transition assumption" of Ren, Jones & Howard 2008, J Biomech 41:2750).  In
    ``"share"`` mode the trailing foot carries ``s(tau) F``; in ``"decay"`` mode its force
    at the start of double support times ``s(tau)`` (so its propulsive and the leading
    foot's braking forces can differ in sign, as measured); ``"hybrid"`` (the default)
    takes the anterior-posterior component by decay and the vertical and medio-lateral
    ones by share.  The leading foot takes the rest, so ``FR1 + FR2 = F`` exactly.  ``s``
    is linear (default), a cubic smoothstep or a normalised Gaussian-like exponential.
    The trailing foot is the one that leaves the ground when the double support ends.
    The centres of pressure and free moments then balance ``M`` exactly by a weighted
    least-change solve from the support points, and are clipped into each foot's
    support rectangle.
``ConstrainedLeastSquares`` ("constrained")
    Each foot pushes at the four corners of its support rectangle with forces inside an
    inscribed friction pyramid ``|fx| + |fy| <= mu fz``: non-negative combinations of four
    edge generators, so ``Fn >= 0``, the friction cone ``|Ft| <= mu Fn`` and the centre of
    pressure inside the rectangle hold by construction.  Per frame a non-negative least
    squares (``scipy.optimize.nnls``) matches ``F`` and ``M`` (force rows weighted far
    above the rest), pulls each foot's force towards the smooth-transition split and
    adds a small Tikhonov term so the solution is unique.  In single support the exact
    reaction is kept wherever it already satisfies the constraints, so only double
    support (and infeasible single-support frames) costs a solve.

:data:`DEFAULT_DISTRIBUTION` is what :func:`estimate_grf` uses when told nothing.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from scipy.optimize import nnls

from gaitlab.dynamics._signal import runs
from gaitlab.dynamics.body_motion import GRAVITY, BodyMotion, cross, nan_to_zero
from gaitlab.dynamics.contact_geometry import FootSupport, foot_supports
from gaitlab.dynamics.newton_euler import whole_body_wrench
from gaitlab.dynamics.support import SIDES, SupportPhases
from gaitlab.dynamics.wrench import MIN_COP_FORCE_N, GroundReaction
from gaitlab.errors import ParameterError

__all__ = [
    "DistributionProblem",
    "DistributionStrategy",
    "GrfEstimate",
    "MethodMinimumNorm",
    "SmoothTransition",
    "ConstrainedLeastSquares",
    "STRATEGIES",
    "DEFAULT_DISTRIBUTION",
    "estimate_grf",
    "distribution_problem",
    "transfer_share",
    "trailing_share",
]


@dataclass(frozen=True, eq=False)
class DistributionProblem:
    """What a strategy splits: the ground's wrench and where each foot can push.

    total_force ``(n, 3)`` N and total_moment ``(n, 3)`` N·m about ``reference`` (the
    centre of mass ``G``); feet: side -> :class:`FootSupport`; body_weight_n: m·g.
    """

    time: np.ndarray
    rate_hz: float
    total_force: np.ndarray
    total_moment: np.ndarray
    reference: np.ndarray
    feet: dict[str, FootSupport]
    floor_z: float
    body_weight_n: float
    support: SupportPhases | None = None

    @property
    def n_frames(self) -> int:
        return self.time.shape[0]

    def contact(self, side: str) -> np.ndarray:
        return self.feet[side].contact


class DistributionStrategy(Protocol):
    """Splits the ground's wrench between the feet (one :class:`GroundReaction` each)."""

    name: str

    def distribute(self, problem: DistributionProblem) -> dict[str, GroundReaction]: ...


@dataclass(frozen=True, eq=False)
class GrfEstimate:
    """Ground reactions estimated from kinematics.

    feet: side -> :class:`GroundReaction`.  total_force / total_moment: the ground wrench
    the motion needs (about ``reference`` = the centre of mass).  unexplained_force /
    unexplained_moment: the part of it the feet's reactions do not produce (the method's
    moment about O1O2, a clipped centre of pressure, a contact the kinematics missed...).
    """

    time: np.ndarray
    feet: dict[str, GroundReaction]
    total_force: np.ndarray
    total_moment: np.ndarray
    reference: np.ndarray
    strategy: str
    support: SupportPhases
    supports: dict[str, FootSupport]
    unexplained_force: np.ndarray
    unexplained_moment: np.ndarray

    def force(self, side: str) -> np.ndarray:
        return self.feet[side].force

    def cop(self, side: str) -> np.ndarray:
        return self.feet[side].cop


# --------------------------------------------------------------------------- helpers


def _whole_wrench_reaction(problem: DistributionProblem, side: str, frames: np.ndarray,
                           clip: bool) -> GroundReaction:
    """The whole ground wrench on one foot over ``frames`` (zero elsewhere)."""
    fs = problem.feet[side]
    f = np.where(frames[:, None], problem.total_force, 0.0)
    m = np.where(frames[:, None], problem.total_moment, 0.0)
    gr = GroundReaction.from_wrench(side, fs.segment, f, m, problem.reference,
                                    problem.floor_z, fallback_point=fs.point)
    cop, free = gr.cop.copy(), gr.free_moment.copy()
    cop[~frames] = np.nan
    free[~frames] = 0.0
    gr = GroundReaction(side, fs.segment, gr.force, cop, free, gr.cop_defined & frames)
    if clip:
        gr = _clip_reaction(gr, fs, problem)
    return gr


def _clip_reaction(gr: GroundReaction, fs: FootSupport, problem: DistributionProblem):
    """Move centres of pressure outside the support rectangle to its nearest point."""
    inside = fs.contains(gr.cop, tol=1e-9)
    move = gr.cop_defined & fs.contact & ~inside
    if not move.any():
        return gr
    cop = gr.cop.copy()
    cop[move] = fs.clip(gr.cop)[move]
    return GroundReaction(gr.side, gr.segment, gr.force, cop, gr.free_moment, gr.cop_defined)


def transfer_share(tau: np.ndarray, shape: str = "cubic", width: float = 0.4) -> np.ndarray:
    """The trailing foot's share ``s(tau)``, 1 at ``tau = 0`` falling to 0 at ``tau = 1``.

    ``"cubic"``: ``1 - 3 tau^2 + 2 tau^3`` (zero slope at both ends); ``"exponential"``:
    ``exp(-(tau / width)^2)``, shifted and scaled to reach exactly 0 at ``tau = 1``;
    ``"linear"``: ``1 - tau``.
    """
    t = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    if shape == "cubic":
        return 1.0 - 3.0 * t**2 + 2.0 * t**3
    if shape == "exponential":
        end = np.exp(-1.0 / width**2)
        return (np.exp(-((t / width) ** 2)) - end) / (1.0 - end)
    if shape == "linear":
        return 1.0 - t
    raise ParameterError("shape", shape, "cubic, exponential or linear")


def _event_frames(contact: np.ndarray, times: np.ndarray | None, t0: float, rate: float,
                  ) -> tuple[dict[int, float], dict[int, float]]:
    """Start frame -> onset and stop frame -> offset, in (fractional) frame units."""
    starts, stops = runs(contact)
    on, off = {}, {}
    if times is None:
        return on, off
    t_on, t_off = times
    if len(t_on) != len(starts) or len(t_off) != len(stops):
        return on, off
    for s, t in zip(starts, t_on, strict=True):
        if np.isfinite(t):
            on[int(s)] = (float(t) - t0) * rate
    for e, t in zip(stops, t_off, strict=True):
        if np.isfinite(t):
            off[int(e)] = (float(t) - t0) * rate
    return on, off


def trailing_share(contact_r: np.ndarray, contact_l: np.ndarray, shape: str = "cubic",
                   width: float = 0.4, support: SupportPhases | None = None):
    """Per double-support run: the trailing side, the share and the run bounds.

    Returns ``trail_is_right`` ``(n,)`` bool, ``share`` ``(n,)`` (the trailing foot's
    share, NaN outside double support) and the list of ``(start, stop, trailing side,
    complete)``.  The trailing foot is the one that leaves the ground when the double
    support ends (or, for a run still under way at the last frame, the one whose contact
    began first).  A run cut by the trial's first or last frame is given the median
    duration of the complete runs, so that ``tau`` keeps its meaning there.  When both
    feet arrive and stay together (a landing on both feet) the share is one half.
    With ``support`` (the phases the contacts come from), the double support runs from
    the leading foot's interpolated onset to the trailing foot's interpolated offset
    (:attr:`SupportPhases.onset_s`, ``offset_s``) rather than from frame boundaries.
    """
    n = len(contact_r)
    contact = {"right": np.asarray(contact_r, bool), "left": np.asarray(contact_l, bool)}
    events = {side: ({}, {}) for side in SIDES}
    if support is not None and support.onset_s and support.n_frames == n and n > 1:
        t0, rate = float(support.time[0]), float(support.rate_hz)
        for side in SIDES:
            if side in support.onset_s and side in support.offset_s:
                events[side] = _event_frames(
                    contact[side], (support.onset_s[side], support.offset_s[side]), t0, rate)
    ds = contact["right"] & contact["left"]
    share = np.full(n, np.nan)
    trail_right = np.zeros(n, dtype=bool)
    starts, stops = runs(ds)
    complete = (starts > 0) & (stops < n)
    typical = float(np.median(stops[complete] - starts[complete])) if complete.any() else None
    bounds = []
    for s, e in zip(starts, stops, strict=True):  # double-support runs, a few per gait cycle
        tr = None
        if e < n:
            leaving = [side for side in SIDES if not contact[side][e]]
            if len(leaving) == 1:
                tr = leaving[0]
        if tr is None and s > 0:
            arrived = [side for side in SIDES if not contact[side][s - 1]]
            if len(arrived) == 1:
                tr = "left" if arrived[0] == "right" else "right"
        if tr is None:
            share[s:e] = 0.5
            trail_right[s:e] = True
            bounds.append((int(s), int(e), None, False))
            continue
        ld = "left" if tr == "right" else "right"
        # boundaries in frame units: the frame-boundary instants, or the interpolated ones
        s0 = events[ld][0].get(int(s), float(s) - 0.5)
        e0 = events[tr][1].get(int(e), float(e) - 0.5)
        if not (s - 1.5 <= s0 <= s + 0.5):
            s0 = float(s) - 0.5
        if not (e - 1.5 <= e0 <= e + 0.5):
            e0 = float(e) - 0.5
        if typical is not None and s == 0 and e < n:
            s0 = e0 - typical
        elif typical is not None and e == n and s > 0:
            e0 = s0 + typical
        tau = (np.arange(s, e) - s0) / max(e0 - s0, 1.0)
        share[s:e] = transfer_share(tau, shape, width)
        trail_right[s:e] = tr == "right"
        bounds.append((int(s), int(e), tr, bool(s > 0 and e < n)))
    return trail_right, share, bounds


#: The modes of :class:`SmoothTransition`.
SMOOTH_MODES = ("decay", "share", "hybrid", "directed")

#: Height (m) above the centre of mass of the point the feet's forces are pointed at in
#: the ``"directed"`` mode (see :data:`DEFAULT_DISTRIBUTION` for how it was chosen).
PIVOT_ABOVE_COM_M = 0.3


def _split_forces(problem: DistributionProblem, shape: str, width: float, mode: str,
                  pivot_above_com_m: float = 0.0):
    """Smooth-transition force per foot ``{side: (n, 3)}`` summing to the total."""
    if mode == "directed":
        forces = _split_forces(problem, shape, width, "share")
        return _directed_anterior_posterior(problem, forces, pivot_above_com_m)
    f = problem.total_force
    cr, cl = problem.contact("right"), problem.contact("left")
    n = problem.n_frames
    forces = {s: np.zeros((n, 3)) for s in SIDES}
    single_r = cr & ~cl
    single_l = cl & ~cr
    forces["right"][single_r] = f[single_r]
    forces["left"][single_l] = f[single_l]
    trail_right, share, bounds = trailing_share(cr, cl, shape, width, problem.support)
    for s, e, tr, _complete in bounds:  # double-support runs
        sl = slice(s, e)
        if tr is None:
            forces["right"][sl] = 0.5 * f[sl]
            forces["left"][sl] = 0.5 * f[sl]
            continue
        ld = "left" if tr == "right" else "right"
        sh = share[sl, None]
        ftrail = f[sl] * sh
        if mode != "share" and s > 0 and np.isfinite(f[s - 1]).all():
            decayed = f[s - 1][None, :] * sh
            # The trailing foot cannot push down, nor carry more than the whole weight.
            decayed[:, 2] = np.clip(decayed[:, 2], 0.0, np.maximum(f[sl, 2], 0.0))
            if mode == "decay":
                ftrail = decayed
            else:  # hybrid: anterior-posterior by decay, the rest by share
                ftrail[:, 0] = decayed[:, 0]
        forces[tr][sl] = ftrail
        forces[ld][sl] = f[sl] - ftrail
    return forces


def _directed_anterior_posterior(problem: DistributionProblem, forces: dict[str, np.ndarray],
                                 pivot_above_com_m: float) -> dict[str, np.ndarray]:
    """Double support: each foot's anterior-posterior force points it at the pivot.

    With the vertical (and medio-lateral) forces shared, each loaded foot's force is
    turned in the sagittal plane so that its line of action from the support point ``O``
    passes through the pivot ``P`` (``pivot_above_com_m`` above the centre of mass):
    ``F_x = F_z (P_x - O_x) / (P_z - O_z)``.  What the two feet then miss of the total
    anterior-posterior force (2) is shared in proportion to their vertical loads, so the
    sum stays exact.  Frames where a support point is unknown keep the shared force.
    """
    cr, cl = problem.contact("right"), problem.contact("left")
    ds = cr & cl
    if not ds.any():
        return forces
    pivot = problem.reference.copy()
    pivot[:, 2] += pivot_above_com_m
    lean = {}
    for s in SIDES:
        o = problem.feet[s].point
        with np.errstate(invalid="ignore", divide="ignore"):
            h = pivot[:, 2] - problem.floor_z
            lean[s] = forces[s][:, 2] * (pivot[:, 0] - o[:, 0]) / np.where(h > 0.1, h, np.nan)
    fz = {s: np.maximum(forces[s][:, 2], 0.0) for s in SIDES}
    total_z = fz["right"] + fz["left"]
    miss = problem.total_force[:, 0] - lean["right"] - lean["left"]
    ok = ds & np.isfinite(miss) & (total_z > 0)
    for s in SIDES:
        w = fz[s][ok] / total_z[ok]
        forces[s][ok, 0] = lean[s][ok] + w * miss[ok]
    return forces


def _balance_cops(problem: DistributionProblem, forces: dict[str, np.ndarray],
                  sigma_cop_m: float, sigma_free_nm: float):
    """CoPs and vertical free moments that produce the total moment exactly.

    Unknowns per frame ``x = [cx_r, cy_r, cx_l, cy_l, T_r, T_l]`` with priors at the
    support points and zero; the total moment about G is linear in ``x`` once the
    forces are known, so the weighted least-change solution is closed form:
    ``x = x0 + W^-1 A^T (A W^-1 A^T)^-1 (b - A x0)``.
    """
    n = problem.n_frames
    g = problem.reference
    z0 = problem.floor_z
    a = np.zeros((n, 3, 6))
    b = problem.total_moment.copy()
    x0 = np.zeros((n, 6))
    winv = np.zeros((n, 6))
    for k, side in enumerate(SIDES):
        fk = nan_to_zero(forces[side])
        on = problem.contact(side)
        # (c - G) x F with c = (cx, cy, z0): the part at cx = cy = 0 goes to b.
        p0 = np.zeros((n, 3))
        p0[:, 2] = z0
        b -= np.where(on[:, None], cross(p0 - g, fk), 0.0)
        a[:, 1, 2 * k] = -fk[:, 2]
        a[:, 2, 2 * k] = fk[:, 1]
        a[:, 0, 2 * k + 1] = fk[:, 2]
        a[:, 2, 2 * k + 1] = -fk[:, 0]
        a[:, 2, 4 + k] = 1.0
        pt = problem.feet[side].point
        x0[:, 2 * k: 2 * k + 2] = np.where(on[:, None], np.nan_to_num(pt[:, :2]), 0.0)
        wc = np.where(on, sigma_cop_m**2, 0.0)
        winv[:, 2 * k] = wc
        winv[:, 2 * k + 1] = wc
        winv[:, 4 + k] = np.where(on, sigma_free_nm**2, 0.0)
    awa = np.einsum("nij,nj,nkj->nik", a, winv, a)
    resid = b - np.einsum("nij,nj->ni", a, x0)
    active = (winv.sum(axis=1) > 0) & np.isfinite(resid).all(axis=1)
    awa[~active] = np.eye(3)
    resid[~active] = 0.0
    lam = np.linalg.solve(awa + 1e-12 * np.eye(3), resid[..., None])[..., 0]
    x = x0 + winv * np.einsum("nij,ni->nj", a, lam)
    cops, free = {}, {}
    for k, side in enumerate(SIDES):
        c = np.full((n, 3), np.nan)
        on = problem.contact(side)
        c[on, 0] = x[on, 2 * k]
        c[on, 1] = x[on, 2 * k + 1]
        c[on, 2] = z0
        t = np.zeros((n, 3))
        t[:, 2] = np.where(on, x[:, 4 + k], 0.0)
        cops[side], free[side] = c, t
    return cops, free


def _reaction(side: str, fs: FootSupport, force, cop, free) -> GroundReaction:
    on = fs.contact
    force = np.where(on[:, None], force, 0.0)
    defined = on & (force[:, 2] > MIN_COP_FORCE_N) & np.isfinite(cop[:, 0])
    # A lightly loaded foot keeps the computed point (the moment stays exact) but its
    # centre of pressure is not reported as defined.
    cop = np.where(on[:, None], cop, np.nan)
    free = np.where(on[:, None], free, 0.0)
    return GroundReaction(side, fs.segment, force, cop, free, defined)


# --------------------------------------------------------------------------- strategies


@dataclass(frozen=True)
class MethodMinimumNorm:
    """The method's equations (2)–(3) at the support points, minimum-norm (see module)."""

    name: str = "method"

    def distribute(self, problem: DistributionProblem) -> dict[str, GroundReaction]:
        cr, cl = problem.contact("right"), problem.contact("left")
        out = {}
        for side, single in (("right", cr & ~cl), ("left", cl & ~cr)):
            out[side] = _whole_wrench_reaction(problem, side, single, clip=False)
        ds = cr & cl
        if not ds.any():
            return out
        g = problem.reference[ds]
        o1 = problem.feet["right"].point[ds]
        o2 = problem.feet["left"].point[ds]
        f = problem.total_force[ds]
        # (2) exactly: FR1 = F/2 + y, FR2 = F/2 - y.  (3) becomes d x y = r with
        # d = O1 - O2 and r = M - GO2 x F - d x F/2; its minimum-norm least-squares
        # solution is y = -(d x r) / |d|^2 (the pseudo-inverse of [d]x is -[d]x/|d|^2).
        d = o1 - o2
        r = problem.total_moment[ds] - cross(o2 - g, f) - cross(d, 0.5 * f)
        dd = np.einsum("ni,ni->n", d, d)
        y = np.zeros_like(f)
        ok = dd > 1e-8
        y[ok] = -cross(d[ok], r[ok]) / dd[ok, None]
        split = {"right": 0.5 * f + y, "left": 0.5 * f - y}
        for side, o in (("right", o1), ("left", o2)):
            gr = out[side]
            force, cop, free = gr.force.copy(), gr.cop.copy(), gr.free_moment.copy()
            force[ds] = split[side]
            cop[ds] = o
            free[ds] = 0.0
            defined = gr.cop_defined.copy()
            defined[ds] = force[ds, 2] > MIN_COP_FORCE_N
            out[side] = GroundReaction(side, gr.segment, force, cop, free, defined)
        return out


@dataclass(frozen=True)
class SmoothTransition:
    """Smooth transfer of the load from the trailing to the leading foot (see module).

    shape: ``"linear"``, ``"cubic"`` or ``"exponential"`` (:func:`transfer_share`);
    mode: ``"decay"``, ``"share"``, ``"hybrid"`` (anterior-posterior force by decay,
    vertical and medio-lateral by share) or ``"directed"`` (vertical and medio-lateral
    by share, each foot's anterior-posterior force pointing its line of action at a
    pivot ``pivot_above_com_m`` above the centre of mass, see
    :func:`_directed_anterior_posterior`); sigma_cop_m / sigma_free_nm: how far a CoP
    may move from its support point relative to how large a free moment may grow when
    the moment is balanced; clip: keep the CoP inside the support rectangle.
    """

    shape: str = "linear"
    mode: str = "directed"
    width: float = 0.4
    sigma_cop_m: float = 0.05
    sigma_free_nm: float = 3.0
    clip: bool = True
    pivot_above_com_m: float = PIVOT_ABOVE_COM_M
    name: str = "smooth_transition"

    def __post_init__(self) -> None:
        if self.mode not in SMOOTH_MODES:
            raise ParameterError("mode", self.mode, ", ".join(SMOOTH_MODES))
        if not (np.isfinite(self.pivot_above_com_m) and -0.5 < self.pivot_above_com_m < 2.0):
            raise ParameterError("pivot_above_com_m", self.pivot_above_com_m,
                                 "a height above the centre of mass between -0.5 and 2 m")
        transfer_share(np.zeros(1), self.shape, self.width)  # validates the shape

    def forces(self, problem: DistributionProblem) -> dict[str, np.ndarray]:
        return _split_forces(problem, self.shape, self.width, self.mode,
                             self.pivot_above_com_m)

    def distribute(self, problem: DistributionProblem) -> dict[str, GroundReaction]:
        forces = self.forces(problem)
        cops, free = _balance_cops(problem, forces, self.sigma_cop_m, self.sigma_free_nm)
        out = {}
        for side in SIDES:
            fs = problem.feet[side]
            gr = _reaction(side, fs, forces[side], cops[side], free[side])
            out[side] = _clip_reaction(gr, fs, problem) if self.clip else gr
        return out


@dataclass(frozen=True)
class ConstrainedLeastSquares:
    """Contact forces at the support rectangle's corners in a friction pyramid (see module).

    mu: friction coefficient of the inscribed pyramid ``|fx| + |fy| <= mu fz``.
    moment_length_m: the length that turns a moment error into a force error
        (``|dM| / L`` weighs like ``|dF|``).
    force_weight: extra weight of the force equations (keeps ``sum F`` on the total).
    prior_weight: pull of each foot's force towards the smooth-transition split.
    tikhonov: small weight on the generator magnitudes (makes the solution unique).
    """

    mu: float = 0.8
    moment_length_m: float = 0.05
    force_weight: float = 30.0
    prior_weight: float = 1.0
    tikhonov: float = 1e-3
    prior: SmoothTransition = field(default_factory=SmoothTransition)
    name: str = "constrained"

    def __post_init__(self) -> None:
        if not self.mu > 0:
            raise ParameterError("mu", self.mu, "a positive friction coefficient")

    def generators(self) -> np.ndarray:
        """The four unit edge directions of the inscribed friction pyramid ``(4, 3)``."""
        g = np.array([[self.mu, 0, 1], [-self.mu, 0, 1], [0, self.mu, 1], [0, -self.mu, 1]])
        return g / np.linalg.norm(g, axis=1, keepdims=True)

    def distribute(self, problem: DistributionProblem) -> dict[str, GroundReaction]:
        n = problem.n_frames
        gen = self.generators()  # (4, 3)
        prior = self.prior.forces(problem)
        bw = max(problem.body_weight_n, 1.0)
        g_all = problem.reference
        ft, mt = problem.total_force, problem.total_moment
        wf, wm = self.force_weight / bw, 1.0 / (bw * self.moment_length_m)
        wp, wr = np.sqrt(self.prior_weight) / bw, np.sqrt(self.tikhonov) / bw
        # Columns for all frames at once: 4 corners x 4 generators per foot.
        cols_f, cols_m, usable = {}, {}, {}
        for s in SIDES:
            r = problem.feet[s].vertices() - g_all[:, None, :]  # (n, 4, 3)
            cf = np.broadcast_to(gen[None, None], (n, 4, 4, 3))
            cm = cross(r[:, :, None, :], cf)  # (n, 4, 4, 3)
            cols_f[s] = cf.reshape(n, 16, 3).transpose(0, 2, 1)  # (n, 3, 16)
            cols_m[s] = cm.reshape(n, 16, 3).transpose(0, 2, 1)
            usable[s] = problem.contact(s) & np.isfinite(r).all(axis=(1, 2))
        ok = np.isfinite(ft).all(axis=1) & np.isfinite(mt).all(axis=1)
        forces = {s: np.zeros((n, 3)) for s in SIDES}
        moments = {s: np.zeros((n, 3)) for s in SIDES}  # about the reference
        # Single support: the exact reaction is kept wherever it already satisfies the
        # constraints (Fn >= 0, |Ft| <= mu Fn, CoP in the rectangle); no solve needed.
        exact = np.zeros(n, dtype=bool)
        for s in SIDES:
            other = "left" if s == "right" else "right"
            single = usable[s] & ~problem.contact(other) & ok
            gr = _whole_wrench_reaction(problem, s, single, clip=False)
            f = gr.force
            with np.errstate(invalid="ignore"):
                good = single & gr.cop_defined & (f[:, 2] >= 0) & (
                    np.linalg.norm(f[:, :2], axis=1) <= self.mu * f[:, 2])
            good &= problem.feet[s].contains(gr.cop)
            forces[s][good] = ft[good]
            moments[s][good] = mt[good]
            exact |= good
        todo = (usable["right"] | usable["left"]) & ok & ~exact
        for i in np.flatnonzero(todo):  # one NNLS a frame
            sides = [s for s in SIDES if usable[s][i]]
            cf = np.concatenate([cols_f[s][i] for s in sides], axis=1)  # (3, k)
            cm = np.concatenate([cols_m[s][i] for s in sides], axis=1)
            k = cf.shape[1]
            a = np.zeros((6 + 3 * len(sides) + k, k))
            rhs = np.zeros(a.shape[0])
            a[:3], rhs[:3] = wf * cf, wf * ft[i]
            a[3:6], rhs[3:6] = wm * cm, wm * mt[i]
            for j, s in enumerate(sides):
                a[6 + 3 * j: 9 + 3 * j, 16 * j: 16 * j + 16] = wp * cols_f[s][i]
                rhs[6 + 3 * j: 9 + 3 * j] = wp * prior[s][i]
            a[6 + 3 * len(sides):] = wr * np.eye(k)
            beta, _ = nnls(a, rhs, maxiter=50 * k)
            for j, s in enumerate(sides):
                bs = beta[16 * j: 16 * j + 16]
                forces[s][i] = cols_f[s][i] @ bs
                moments[s][i] = cols_m[s][i] @ bs
        out = {}
        for s in SIDES:
            fs = problem.feet[s]
            gr = GroundReaction.from_wrench(s, fs.segment, forces[s], moments[s], g_all,
                                            problem.floor_z, fallback_point=fs.point)
            out[s] = _reaction(s, fs, gr.force, gr.cop, gr.free_moment)
        return out


#: The strategies by name.
STRATEGIES = {
    "method": MethodMinimumNorm,
    "smooth_transition": SmoothTransition,
    "constrained": ConstrainedLeastSquares,
}

#: The distribution :func:`estimate_grf` uses by default, chosen by measured accuracy.
#: subject01_walk1 (treadmill, 72.6 kg from its plates, every contact measured), the
#: full pipeline (gaitlab.analysis.analyze: 6 Hz, accelerations low-passed again at
#: 6 Hz, contact instants interpolated between frames), support from the markers, per
#: foot over the whole trial, RMSE N/kg right/left (anterior-posterior; medio-lateral;
#: vertical, vertical r):
#:   method                        0.50/0.49; 0.21/0.20; 0.56/0.54, 0.993/0.993
#:   constrained (directed prior)  0.14/0.18; 0.10/0.10; 0.42/0.41, 0.996/0.996
#:   smooth_transition, "share"    0.43/0.43; 0.10/0.11; 0.28/0.21, 0.998/0.999
#:   smooth_transition, "hybrid"   0.31/0.32; 0.10/0.11; 0.28/0.21, 0.998/0.999
#:   smooth_transition, "directed", pivot 0, 0.15, 0.3, 0.5 m above the centre of mass:
#:     anterior-posterior 0.22/0.26, 0.17/0.20, 0.14/0.18, 0.14/0.17 (the rest as "share")
#: (the linear vertical share matches the plates' own share within ~0.05 over each
#: double support; what error is left comes from the detected contacts' timing, a few
#: ms).  The over-ground captures (gait-raw, newwalk, Eb015pi; one comparison per loaded
#: plate) favour "directed" too for the anterior-posterior force (0.3 m: 0.29-0.62 N/kg,
#: mean 0.43; "share" 0.31-0.91, mean 0.55), and no split is best on all their vertical
#: forces (the moment-based splits win on gait-raw's right foot and newwalk --
#: constrained 0.77 N/kg, method 0.78-1.21 -- smooth_transition on gait-raw's left foot
#: and Eb015pi, where constrained fails at 3.7; see
#: tests/test_analysis_dynamics_overground.py).  The pivot is an effective one: with the
#: support point standing in for each foot's centre of pressure, the height that best
#: points the measured forces is 0.27 m above the centre of mass on subject01_walk1
#: (0.13 m with the measured centres of pressure, the "virtual pivot point" above the
#: centre of mass of Maus et al. 2010).  The smooth transition is also vectorised
#: (~7 us a frame, against ~0.25 ms a double-support frame for the constrained NNLS).
DEFAULT_DISTRIBUTION: DistributionStrategy = SmoothTransition()


def _strategy(distribution) -> DistributionStrategy:
    if isinstance(distribution, str):
        try:
            return STRATEGIES[distribution]()
        except KeyError:
            raise ParameterError("distribution", distribution, ", ".join(STRATEGIES)) from None
    if not hasattr(distribution, "distribute"):
        raise ParameterError("distribution", distribution, "a strategy or one of "
                             + ", ".join(STRATEGIES))
    return distribution


def distribution_problem(body: BodyMotion, support: SupportPhases) -> DistributionProblem:
    """The whole-body wrench about the centre of mass and the feet's contact geometry."""
    if support.n_frames != body.n_frames:
        raise ParameterError("support", support.n_frames, f"{body.n_frames} frames (the body's)")
    g = body.centre_of_mass()
    force, moment = whole_body_wrench(body, g)
    feet = foot_supports(body, support)
    weight = body.total_mass_kg * float(np.linalg.norm(GRAVITY))
    return DistributionProblem(body.time, body.rate_hz, force, moment, g, feet,
                               support.floor_z, weight, support)


def estimate_grf(
    body: BodyMotion,
    support: SupportPhases,
    distribution: DistributionStrategy | str = DEFAULT_DISTRIBUTION,
) -> GrfEstimate:
    """Ground reaction per foot from the motion alone (equations (2)–(3) and a split).

    ``support`` says which foot is on the ground in each frame (e.g. from
    :func:`gaitlab.dynamics.support.detect_support`); ``distribution`` is a strategy or
    its name (``"method"``, ``"smooth_transition"``, ``"constrained"``).
    """
    strategy = _strategy(distribution)
    problem = distribution_problem(body, support)
    feet = strategy.distribute(problem)
    g = problem.reference
    produced_f = sum(np.nan_to_num(feet[s].force) for s in SIDES)
    produced_m = sum(feet[s].moment_about(g) for s in SIDES)
    return GrfEstimate(
        time=body.time,
        feet=feet,
        total_force=problem.total_force,
        total_moment=problem.total_moment,
        reference=g,
        strategy=strategy.name,
        support=support,
        supports=problem.feet,
        unexplained_force=problem.total_force - produced_f,
        unexplained_moment=problem.total_moment - produced_m,
    )
