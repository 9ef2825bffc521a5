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
from numba import njit
from scipy.optimize import nnls

from gaitlab.dynamics.body_motion import GRAVITY, BodyMotion, cross
from gaitlab.dynamics.body_motion import nan_to_num_scalar as _nz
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
    One compiled pass (:func:`_share_kernel`); a non-linear ``shape`` is applied to its
    ``tau`` by :func:`transfer_share`.
    """
    cr = np.asarray(contact_r, bool)
    cl = np.asarray(contact_l, bool)
    n = len(cr)
    times = []
    t0, rate = 0.0, 1.0
    use = support is not None and bool(support.onset_s) and support.n_frames == n and n > 1
    if use:
        t0, rate = float(support.time[0]), float(support.rate_hz)
    for side in SIDES:
        if use and side in support.onset_s and side in support.offset_s:
            times += [np.asarray(support.onset_s[side], dtype=float),
                      np.asarray(support.offset_s[side], dtype=float), True]
        else:
            times += [_NO_TIMES, _NO_TIMES, False]
    linear = shape == "linear"
    if not linear:
        transfer_share(np.zeros(1), shape, width)  # validates the shape
    trail_right, value, half, bs, be, btr = _share_kernel(
        cr, cl, *times, t0, rate, linear)
    if linear:
        share = value
    else:
        share = transfer_share(value, shape, width)
        share[half] = 0.5
    bounds = [(int(s), int(e), None if t < 0 else SIDES[t], bool(t >= 0 and s > 0 and e < n))
              for s, e, t in zip(bs.tolist(), be.tolist(), btr.tolist(), strict=True)]
    return trail_right, share, bounds


_NO_TIMES = np.zeros(0)


@njit(cache=True, error_model="numpy")
def _run_bounds(mask):  # pragma: no cover - compiled
    """Starts and stops (exclusive) of the True runs of ``mask`` (as :func:`runs`)."""
    n = mask.shape[0]
    count = 0
    for i in range(n):
        if mask[i] and (i == 0 or not mask[i - 1]):
            count += 1
    starts = np.empty(count, dtype=np.int64)
    stops = np.empty(count, dtype=np.int64)
    k = 0
    for i in range(n):
        if mask[i] and (i == 0 or not mask[i - 1]):
            starts[k] = i
        if mask[i] and (i == n - 1 or not mask[i + 1]):
            stops[k] = i + 1
            k += 1
    return starts, stops


@njit(cache=True, error_model="numpy")
def _event_at(mask, on_t, off_t, known, t0, rate):  # pragma: no cover - compiled
    """Per frame, the onset of the contact run starting there and the offset of the run
    stopping there (``(n + 1,)`` each), in fractional frame units (``(t - t0) rate``);
    NaN where unknown (or when the times do not match the runs, as in
    :func:`_event_frames`)."""
    n = mask.shape[0]
    on = np.full(n + 1, np.nan)
    off = np.full(n + 1, np.nan)
    if not known:
        return on, off
    starts, stops = _run_bounds(mask)
    if on_t.shape[0] != starts.shape[0] or off_t.shape[0] != stops.shape[0]:
        return on, off
    for k in range(starts.shape[0]):
        if np.isfinite(on_t[k]):
            on[starts[k]] = (on_t[k] - t0) * rate
        if np.isfinite(off_t[k]):
            off[stops[k]] = (off_t[k] - t0) * rate
    return on, off


@njit(cache=True, error_model="numpy")
def _share_kernel(cr, cl, on_r, off_r, known_r, on_l, off_l, known_l, t0, rate,
                  linear):  # pragma: no cover - compiled
    """:func:`trailing_share`'s rule on the two contact masks (see there).

    Returns ``trail_right`` ``(n,)``, the share (``linear``) or ``tau`` (else; the
    double-support time in [0, 1] before the transfer function) ``(n,)`` with NaN
    outside double support and 0.5 on runs without a trailing foot (``half``), and the
    runs' starts, stops and trailing side (0 right, 1 left, -1 none).
    """
    n = cr.shape[0]
    ev_on = np.full((2, n + 1), np.nan)
    ev_off = np.full((2, n + 1), np.nan)
    ev_on[0], ev_off[0] = _event_at(cr, on_r, off_r, known_r, t0, rate)
    ev_on[1], ev_off[1] = _event_at(cl, on_l, off_l, known_l, t0, rate)
    ds = cr & cl
    value = np.full(n, np.nan)
    half = np.zeros(n, dtype=np.bool_)
    trail_right = np.zeros(n, dtype=np.bool_)
    starts, stops = _run_bounds(ds)
    nr = starts.shape[0]
    trail = np.full(nr, -1, dtype=np.int64)
    # median duration of the runs not cut by the trial's ends (np.median's mean of the
    # two middle values)
    dur = np.empty(nr)
    m = 0
    for k in range(nr):
        if starts[k] > 0 and stops[k] < n:
            dur[m] = float(stops[k] - starts[k])
            m += 1
    has_typical = m > 0
    typical = 0.0
    if has_typical:
        d = np.sort(dur[:m])
        typical = d[m // 2] if m % 2 == 1 else (d[m // 2 - 1] + d[m // 2]) / 2.0
    for k in range(nr):
        s, e = starts[k], stops[k]
        tr = -1
        if e < n:
            leave_r, leave_l = not cr[e], not cl[e]
            if leave_r != leave_l:
                tr = 0 if leave_r else 1
        if tr < 0 and s > 0:
            arr_r, arr_l = not cr[s - 1], not cl[s - 1]
            if arr_r != arr_l:
                tr = 1 if arr_r else 0
        if tr < 0:
            for i in range(s, e):
                value[i] = 0.5
                half[i] = True
                trail_right[i] = True
            continue
        trail[k] = tr
        ld = 1 - tr
        # boundaries in frame units: the frame-boundary instants, or the interpolated ones
        s0 = ev_on[ld, s]
        if not np.isfinite(s0):
            s0 = float(s) - 0.5
        e0 = ev_off[tr, e]
        if not np.isfinite(e0):
            e0 = float(e) - 0.5
        if not (s - 1.5 <= s0 <= s + 0.5):
            s0 = float(s) - 0.5
        if not (e - 1.5 <= e0 <= e + 0.5):
            e0 = float(e) - 0.5
        if has_typical and s == 0 and e < n:
            s0 = e0 - typical
        elif has_typical and e == n and s > 0:
            e0 = s0 + typical
        span = e0 - s0
        if not span >= 1.0:
            span = 1.0
        for i in range(s, e):
            tau = (float(i) - s0) / span
            if linear:
                value[i] = 1.0 - min(max(tau, 0.0), 1.0)
            else:
                value[i] = tau
            trail_right[i] = tr == 0
    return trail_right, value, half, starts, stops, trail


#: The modes of :class:`SmoothTransition`.
SMOOTH_MODES = ("decay", "share", "hybrid", "directed")

#: Height (m) above the centre of mass of the point the feet's forces are pointed at in
#: the ``"directed"`` mode (see :data:`DEFAULT_DISTRIBUTION` for how it was chosen).
PIVOT_ABOVE_COM_M = 0.3


def _split_forces(problem: DistributionProblem, shape: str, width: float, mode: str,
                  pivot_above_com_m: float = 0.0):
    """Smooth-transition force per foot ``{side: (n, 3)}`` summing to the total.

    The per-frame work is compiled (:func:`_split_kernel`, then
    :func:`_directed_anterior_posterior` for ``"directed"``).
    """
    f = np.ascontiguousarray(problem.total_force, dtype=float)
    cr, cl = problem.contact("right"), problem.contact("left")
    trail_right, share, bounds = trailing_share(cr, cl, shape, width, problem.support)
    nb = len(bounds)
    bs = np.empty(nb, dtype=np.int64)
    be = np.empty(nb, dtype=np.int64)
    btr = np.empty(nb, dtype=np.int64)
    for k, (s, e, tr, _complete) in enumerate(bounds):  # double-support runs
        bs[k], be[k] = s, e
        btr[k] = -1 if tr is None else SIDES.index(tr)
    base = "share" if mode == "directed" else mode
    right, left = _split_kernel(f, cr, cl, share, bs, be, btr, _SPLIT_MODES[base])
    forces = {"right": right, "left": left}
    if mode == "directed":
        return _directed_anterior_posterior(problem, forces, pivot_above_com_m)
    return forces


_SPLIT_MODES = {"share": 0, "decay": 1, "hybrid": 2}


@njit(cache=True, error_model="numpy")
def _nan_max(a, b):  # pragma: no cover - compiled
    """``np.maximum`` of two floats (NaN when either is NaN)."""
    if np.isnan(a) or np.isnan(b):
        return np.nan
    return a if a >= b else b


@njit(cache=True, error_model="numpy")
def _nan_min(a, b):  # pragma: no cover - compiled
    """``np.minimum`` of two floats (NaN when either is NaN)."""
    if np.isnan(a) or np.isnan(b):
        return np.nan
    return a if a <= b else b


@njit(cache=True, error_model="numpy")
def _split_kernel(f, cr, cl, share, bs, be, btr, mode):  # pragma: no cover - compiled
    """The forces of :func:`_split_forces` before any ``"directed"`` turn.

    Single support: the whole force ``f`` ``(n, 3)`` N on the support foot.  Double
    support runs ``[bs, be)`` with trailing side ``btr`` (0 right, 1 left, -1 none:
    half each): the trailing foot carries ``share f`` (mode 0, "share"), or its force
    of the frame before the run times the share (1, "decay"; its vertical part kept in
    [0, max(F_z, 0)]), or the decayed anterior-posterior and shared other components
    (2, "hybrid"); the leading foot the rest.  Returns the right and left forces.
    """
    n = f.shape[0]
    out = np.zeros((2, n, 3))
    for i in range(n):
        if cr[i] and not cl[i]:
            for c in range(3):
                out[0, i, c] = f[i, c]
        elif cl[i] and not cr[i]:
            for c in range(3):
                out[1, i, c] = f[i, c]
    ft = np.empty(3)
    for k in range(bs.shape[0]):
        s, e, tr = bs[k], be[k], btr[k]
        if tr < 0:
            for i in range(s, e):
                for c in range(3):
                    out[0, i, c] = 0.5 * f[i, c]
                    out[1, i, c] = 0.5 * f[i, c]
            continue
        ld = 1 - tr
        decay = mode != 0 and s > 0
        if decay:
            for c in range(3):
                if not np.isfinite(f[s - 1, c]):
                    decay = False
        for i in range(s, e):
            sh = share[i]
            for c in range(3):
                ft[c] = f[i, c] * sh
            if decay:
                dx = f[s - 1, 0] * sh
                if mode == 1:
                    ft[1] = f[s - 1, 1] * sh
                    # The trailing foot cannot push down, nor carry more than the whole
                    # weight (np.clip: the lower bound, then the upper one).
                    dz = f[s - 1, 2] * sh
                    ft[2] = _nan_min(_nan_max(dz, 0.0), _nan_max(f[i, 2], 0.0))
                ft[0] = dx
            for c in range(3):
                out[tr, i, c] = ft[c]
                out[ld, i, c] = f[i, c] - ft[c]
    return out[0], out[1]


@njit(cache=True, error_model="numpy")
def _directed_kernel(right, left, f, g, o_r, o_l, cr, cl, floor_z,
                     pivot):  # pragma: no cover - compiled
    """:func:`_directed_anterior_posterior` in place on the ``right`` and ``left``
    forces ``(n, 3)`` N (``g`` the centre of mass, ``o_r``/``o_l`` the support points, m).
    """
    n = f.shape[0]
    for i in range(n):
        if not (cr[i] and cl[i]):
            continue
        h = (g[i, 2] + pivot) - floor_z
        hd = h if h > 0.1 else np.nan
        lean_r = right[i, 2] * (g[i, 0] - o_r[i, 0]) / hd
        lean_l = left[i, 2] * (g[i, 0] - o_l[i, 0]) / hd
        fz_r = _nan_max(right[i, 2], 0.0)
        fz_l = _nan_max(left[i, 2], 0.0)
        total_z = fz_r + fz_l
        miss = f[i, 0] - lean_r - lean_l
        if not (np.isfinite(miss) and total_z > 0):
            continue
        right[i, 0] = lean_r + (fz_r / total_z) * miss
        left[i, 0] = lean_l + (fz_l / total_z) * miss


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
    if (cr & cl).any():
        _directed_kernel(forces["right"], forces["left"], problem.total_force,
                         problem.reference, problem.feet["right"].point,
                         problem.feet["left"].point, cr, cl, float(problem.floor_z),
                         float(pivot_above_com_m))
    return forces


def _balance_cops(problem: DistributionProblem, forces: dict[str, np.ndarray],
                  sigma_cop_m: float, sigma_free_nm: float):
    """CoPs and vertical free moments that produce the total moment exactly.

    Unknowns per frame ``x = [cx_r, cy_r, cx_l, cy_l, T_r, T_l]`` with priors at the
    support points and zero; the total moment about G is linear in ``x`` once the
    forces are known, so the weighted least-change solution is closed form:
    ``x = x0 + W^-1 A^T (A W^-1 A^T)^-1 (b - A x0)``.  Compiled per frame
    (:func:`_balance_kernel`).  Returns side -> CoP ``(n, 3)`` m (NaN off the ground)
    and side -> free moment ``(n, 3)`` N·m.
    """
    fr, fl = problem.feet["right"], problem.feet["left"]
    cop_r, cop_l, free_r, free_l = _balance_kernel(
        problem.total_moment, problem.reference, float(problem.floor_z),
        forces["right"], forces["left"], fr.contact, fl.contact, fr.point, fl.point,
        float(sigma_cop_m) ** 2, float(sigma_free_nm) ** 2)
    return {"right": cop_r, "left": cop_l}, {"right": free_r, "left": free_l}


@njit(cache=True, error_model="numpy")
def _solve3(a, b, out):  # pragma: no cover - compiled
    """``out = a^-1 b`` for a ``(3, 3)`` matrix by Gaussian elimination with partial
    pivoting (``a`` and ``b`` are overwritten)."""
    for c in range(3):
        p = c
        for r in range(c + 1, 3):
            if abs(a[r, c]) > abs(a[p, c]):
                p = r
        if p != c:
            for k in range(3):
                a[c, k], a[p, k] = a[p, k], a[c, k]
            b[c], b[p] = b[p], b[c]
        for r in range(c + 1, 3):
            m = a[r, c] / a[c, c]
            for k in range(c, 3):
                a[r, k] -= m * a[c, k]
            b[r] -= m * b[c]
    for c in range(2, -1, -1):
        s = b[c]
        for k in range(c + 1, 3):
            s -= a[c, k] * out[k]
        out[c] = s / a[c, c]


@njit(cache=True, error_model="numpy")
def _balance_kernel(m, g, z0, f_r, f_l, on_r, on_l, p_r, p_l, w_cop,
                    w_free):  # pragma: no cover - compiled
    """:func:`_balance_cops` per frame: total moment ``m`` about ``g`` ``(n, 3)``, the
    feet's forces, contacts and support points, the prior variances of a CoP
    coordinate (m²) and of a free moment ((N·m)²).  Returns the CoPs and free moments
    of the right and left feet."""
    n = m.shape[0]
    cops = np.full((2, n, 3), np.nan)
    free = np.zeros((2, n, 3))
    a = np.zeros((3, 6))
    x0 = np.zeros(6)
    winv = np.zeros(6)
    awa = np.zeros((3, 3))
    resid = np.zeros(3)
    lam = np.zeros(3)
    b = np.zeros(3)
    fk = np.zeros(3)
    for t in range(n):
        for i in range(3):
            b[i] = m[t, i]
        for k in range(2):
            on = on_r[t] if k == 0 else on_l[t]
            for i in range(3):
                fk[i] = _nz(f_r[t, i] if k == 0 else f_l[t, i])
            if on:
                # (c - G) x F with c = (cx, cy, z0): the part at cx = cy = 0 goes to b.
                r0, r1, r2 = 0.0 - g[t, 0], 0.0 - g[t, 1], z0 - g[t, 2]
                b[0] -= r1 * fk[2] - r2 * fk[1]
                b[1] -= r2 * fk[0] - r0 * fk[2]
                b[2] -= r0 * fk[1] - r1 * fk[0]
            a[1, 2 * k] = -fk[2]
            a[2, 2 * k] = fk[1]
            a[0, 2 * k + 1] = fk[2]
            a[2, 2 * k + 1] = -fk[0]
            a[2, 4 + k] = 1.0
            if on:
                x0[2 * k] = _nz(p_r[t, 0] if k == 0 else p_l[t, 0])
                x0[2 * k + 1] = _nz(p_r[t, 1] if k == 0 else p_l[t, 1])
                winv[2 * k] = w_cop
                winv[2 * k + 1] = w_cop
                winv[4 + k] = w_free
            else:
                x0[2 * k] = 0.0
                x0[2 * k + 1] = 0.0
                winv[2 * k] = 0.0
                winv[2 * k + 1] = 0.0
                winv[4 + k] = 0.0
        finite = True
        for i in range(3):
            s = 0.0
            for j in range(6):
                s += a[i, j] * x0[j]
            resid[i] = b[i] - s
            if not np.isfinite(resid[i]):
                finite = False
        wsum = 0.0
        for j in range(6):
            wsum += winv[j]
        if wsum > 0 and finite:
            for i in range(3):
                for k in range(3):
                    s = 0.0
                    for j in range(6):
                        s += a[i, j] * winv[j] * a[k, j]
                    awa[i, k] = s + (1e-12 if i == k else 0.0)
            _solve3(awa, resid, lam)
        else:
            for i in range(3):
                lam[i] = 0.0
        for k in range(2):
            on = on_r[t] if k == 0 else on_l[t]
            if not on:
                continue
            for c in range(2):
                j = 2 * k + c
                s = 0.0
                for i in range(3):
                    s += a[i, j] * lam[i]
                cops[k, t, c] = x0[j] + winv[j] * s
            cops[k, t, 2] = z0
            s = 0.0
            for i in range(3):
                s += a[i, 4 + k] * lam[i]
            free[k, t, 2] = x0[4 + k] + winv[4 + k] * s
    return cops[0], cops[1], free[0], free[1]


@njit(cache=True, error_model="numpy")
def _reaction_kernel(on, force, cop, free, centre, u, v, half, floor_z, min_force,
                     clip):  # pragma: no cover - compiled
    """:func:`_reaction`, then (``clip``) :func:`_clip_reaction`, on one foot: the force,
    CoP and free moment kept on the contact frames, the CoP defined where the vertical
    force exceeds ``min_force`` N, and a defined CoP outside the support rectangle
    (centre, axes ``u``, ``v``, half sizes, 1e-9 m tolerance) moved to its nearest point.
    """
    n = on.shape[0]
    f_out = np.zeros((n, 3))
    c_out = np.full((n, 3), np.nan)
    t_out = np.zeros((n, 3))
    defined = np.zeros(n, dtype=np.bool_)
    for t in range(n):
        if not on[t]:
            continue
        for i in range(3):
            f_out[t, i] = force[t, i]
            c_out[t, i] = cop[t, i]
            t_out[t, i] = free[t, i]
        defined[t] = force[t, 2] > min_force and np.isfinite(cop[t, 0])
        if not (clip and defined[t]):
            continue
        d0 = c_out[t, 0] - centre[t, 0]
        d1 = c_out[t, 1] - centre[t, 1]
        d2 = c_out[t, 2] - centre[t, 2]
        # FootSupport.local's einsum, in its order: (first + third) + second
        lu = (d0 * u[t, 0] + d2 * u[t, 2]) + d1 * u[t, 1]
        lv = (d0 * v[t, 0] + d2 * v[t, 2]) + d1 * v[t, 1]
        hu, hv = half[t, 0], half[t, 1]
        if abs(lu) <= hu + 1e-9 and abs(lv) <= hv + 1e-9:
            continue
        lu = _nan_min(_nan_max(lu, -hu), hu)
        lv = _nan_min(_nan_max(lv, -hv), hv)
        for i in range(2):
            c_out[t, i] = centre[t, i] + lu * u[t, i] + lv * v[t, i]
        c_out[t, 2] = floor_z
    return f_out, c_out, t_out, defined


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
            # _reaction, then _clip_reaction, compiled per frame
            f, c, t, defined = _reaction_kernel(
                fs.contact, forces[side], cops[side], free[side], fs.centre, fs.u, fs.v,
                fs.half, float(fs.floor_z), MIN_COP_FORCE_N, bool(self.clip))
            out[side] = GroundReaction(side, fs.segment, f, c, t, defined)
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
#: centre of mass of Maus et al. 2010).  The smooth transition is also compiled (well
#: under 1 us a frame on a long capture, against ~0.25 ms a double-support frame for the
#: constrained NNLS).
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
    fr, fl = feet["right"], feet["left"]
    unexplained_f, unexplained_m = _unexplained_kernel(
        problem.total_force, problem.total_moment, g, fr.force, fr.cop, fr.free_moment,
        fl.force, fl.cop, fl.free_moment)
    return GrfEstimate(
        time=body.time,
        feet=feet,
        total_force=problem.total_force,
        total_moment=problem.total_moment,
        reference=g,
        strategy=strategy.name,
        support=support,
        supports=problem.feet,
        unexplained_force=unexplained_f,
        unexplained_moment=unexplained_m,
    )


@njit(cache=True, error_model="numpy")
def _unexplained_kernel(total_f, total_m, g, f_r, c_r, t_r, f_l, c_l,
                        t_l):  # pragma: no cover - compiled
    """The part of the ground wrench (``total_f`` N, ``total_m`` N·m about ``g``,
    ``(n, 3)``) that the two feet's reactions (force, CoP, free moment) do not produce:
    ``F - (F_r + F_l)`` and ``M - (M_r + M_l)`` with each foot's moment about ``g`` as
    :meth:`GroundReaction.moment_about` (NaNs as zero)."""
    n = total_f.shape[0]
    uf = np.empty((n, 3))
    um = np.empty((n, 3))
    mom = np.empty((2, 3))
    r = np.empty(3)
    f = np.empty(3)
    for t in range(n):
        for k in range(2):
            for i in range(3):
                f[i] = _nz(f_r[t, i] if k == 0 else f_l[t, i])
                r[i] = _nz((c_r[t, i] if k == 0 else c_l[t, i]) - g[t, i])
            tq = t_r[t] if k == 0 else t_l[t]
            mom[k, 0] = (r[1] * f[2] - r[2] * f[1]) + _nz(tq[0])
            mom[k, 1] = (r[2] * f[0] - r[0] * f[2]) + _nz(tq[1])
            mom[k, 2] = (r[0] * f[1] - r[1] * f[0]) + _nz(tq[2])
        for i in range(3):
            uf[t, i] = total_f[t, i] - (_nz(f_r[t, i]) + _nz(f_l[t, i]))
            um[t, i] = total_m[t, i] - (mom[0, i] + mom[1, i])
    return uf, um
