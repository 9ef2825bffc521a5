"""Re-planting the feet of an adapted motion by inverse kinematics.

An adaptation changes lengths, angles or the root's path, and with them where the feet
land.  Each adaptation says where the feet must be -- :class:`FootTargets`: per foot and
frame the target positions of its heel, toe and ankle (NaN where the foot is free) --
and :func:`plant_feet` moves the legs (hip, knee and ankle dofs of both sides) and the
root's height so that the feet reach them, all frames at once:

``min  sum_t sum_k w_k^2 |p_k(q_t) - T_kt|^2            (targets, where given)
     + sum_t sum_j lambda_j^2 (q_tj - q0_tj)^2           (stay close to the adapted q0)
     + mu^2 sum_t sum_j |d^2 (q - q0)_tj / dt^2|^2       (a smooth correction)
     + floors and knee limits``

* the first term uses the analytic Jacobian of the modified Denavit-Hartenberg chain
  (``z_k x (p - o_k)`` for a revolute frame ``k``, ``z_k`` for a prismatic one);
* the second keeps what the adaptation asked for (an exact target changes nothing);
  flexion is cheap, the hips' adduction and rotation dearer, the knees' and ankles'
  (spherical in the 38 structure, a few degrees in life) dearest;
* the third couples neighbouring frames: the correction has no kink where a contact
  starts or ends, it fades smoothly over a swing, and every frame's solution stays on
  the same branch of the leg's inverse kinematics as its neighbours' (a per-frame solve
  can flip a knee from flexed to hyperextended between two frames);
* one-sided terms, active only where violated, keep every heel and toe at or above its
  resting height over the floor (a swing foot is lifted rather than dragged through the
  ground) and every knee from extending beyond ``max(its adapted angle, 0)``.

Damped Gauss-Newton (Levenberg-Marquardt) on the sparse banded normal equations
(``scipy.sparse``), vectorised over frames.

Targets come from the adaptations (:func:`transformed_targets`): the original foot path
mapped to the new character (a similarity for a change of size), optionally with its
drift relative to the ground removed while the foot is flat (``lock``) and lifted where
it would sink below the floor.

:func:`plant_above_floor` (the interpolations') also applies the floor term to the
targeted stance feet, so that the pelvis height and the legs share the lift where a
foothold is out of the adapted legs' reach, and solves to convergence.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.linalg import solveh_banded

from gaitlab.adaptation.motion import (
    FLAT_TOLERANCE_M,
    FOOT_LANDMARKS,
    SIDES,
    Motion,
    flat_foot_frames,
    foot_segment,
    runs,
)

__all__ = [
    "FootTargets",
    "PlantReport",
    "plant_feet",
    "plant_above_floor",
    "transformed_targets",
    "LegChains",
]

#: Weights of the landmarks (per metre of miss).
LANDMARK_WEIGHTS = {"heel": 1.0, "toe": 1.0, "ankle": 0.7}
#: Regularisation: a change of 1 rad of a leg dof costs like a miss of this many metres;
#: a change of 1 m of the root's height like a miss of ROOT_COST metres.
FLEXION_COST = 0.01
HIP_OTHER_COST = 0.03
DISTAL_OTHER_COST = 0.15
ROOT_COST = 0.5
#: Smoothness: an acceleration of the correction of 1 rad/s^2 (m/s^2 for the root) costs
#: like a miss of SMOOTH_COST m -- a correction varying faster than ~6 Hz is dearer than
#: a millimetre's miss (0.5 m/rad leg lever / (2 pi 6 Hz)^2 ~ 3.5e-4).
SMOOTH_COST = 3.5e-4
#: Weight (per m) keeping heels and toes above their resting height over the floor.
FLOOR_WEIGHT = 3.0
#: A knee may not be extended beyond max(its adapted angle, 0) plus this (rad).
KNEE_MARGIN = np.radians(2.0)
#: Weight of that limit (per rad).
LIMIT_WEIGHT = 3.0
#: Sinking below the resting height tolerated before a stance foot is lifted (m).
LIFT_TOLERANCE_M = 0.002
#: Largest change of a dof in one Gauss-Newton step (rad, or m for the root).
MAX_STEP = 0.2
#: The solve stops when no dof moves by more than this in a step (rad, or m): 1e-4 rad
#: moves a foot by less than 0.1 mm.
CONVERGED = 1e-4


@dataclass(frozen=True, eq=False)
class FootTargets:
    """Where each foot must be: side -> landmark -> ``(n, 3)`` m (NaN: free)."""

    points: dict[str, dict[str, np.ndarray]]

    def anchored(self, side: str, n: int) -> np.ndarray:
        """Frames where the foot has at least one target."""
        out = np.zeros(n, dtype=bool)
        for p in self.points.get(side, {}).values():
            out |= np.isfinite(p).all(axis=1)
        return out


@dataclass(frozen=True)
class PlantReport:
    """How well the feet reached their targets.

    max_miss_m / rms_miss_m: side -> largest and RMS distance of a targeted landmark to
    its target after the solve; lifted_frames: side -> frames where the floor term holds
    a heel or toe up; iterations: Gauss-Newton iterations run.
    """

    max_miss_m: dict[str, float]
    rms_miss_m: dict[str, float]
    lifted_frames: dict[str, int]
    iterations: int

    def describe(self) -> str:
        parts = [f"{s}: max miss {self.max_miss_m[s] * 1000:.1f} mm, rms "
                 f"{self.rms_miss_m[s] * 1000:.1f} mm, {self.lifted_frames[s]} frames held "
                 "above the floor" for s in self.max_miss_m]
        return "feet re-planted by inverse kinematics (" + "; ".join(parts) + ")"


# --------------------------------------------------------------------------- kinematics
class LegChains:
    """The DH frames from the lab to each foot, for fast forward kinematics and Jacobians."""

    def __init__(self, motion_or_skeleton):
        skel = getattr(motion_or_skeleton, "skeleton", motion_or_skeleton)
        self.skeleton = skel
        by_segment = {f.segment: f.index for f in skel.frames if f.segment is not None}
        self.chains: dict[str, list[int]] = {}
        for side in SIDES:
            k = by_segment[foot_segment(side)]
            chain = []
            while k >= 0:
                chain.append(k)
                k = skel.frames[k].antecedent
            self.chains[side] = chain[::-1]
        coords = skel.coordinates
        self.root_z = coords.index("root.tz")
        self.leg_dofs = {s: [i for i, c in enumerate(coords)
                             if c.split(".")[0] in (f"hip_{s[0]}", f"knee_{s[0]}",
                                                    f"ankle_{s[0]}")] for s in SIDES}
        self.end_points = {}
        for side in SIDES:
            own = skel.end_points.get(foot_segment(side), {})
            pts = {"ankle": np.zeros(3)}
            if "heel" in own:
                pts["heel"] = np.asarray(own["heel"], float)
            if f"toe_{side[0]}" in own:
                pts["toe"] = np.asarray(own[f"toe_{side[0]}"], float)
            self.end_points[side] = pts

    def fk(self, q: np.ndarray, side: str):
        """World rotation and origin of each chain frame, and the foot's points."""
        skel = self.skeleton
        n = q.shape[0]
        rot, pos = skel.frame_transforms(q, self.chains[side])
        last = self.chains[side][-1]
        seg_r = (rot[last].reshape(-1, 3) @ skel.frames[last].segment_offset).reshape(n, 3, 3)
        points = {name: pos[last] + np.einsum("nij,j->ni", seg_r, loc)
                  for name, loc in self.end_points[side].items()}
        return rot, pos, points

    def jacobian(self, q: np.ndarray, side: str, dofs: list[int]):
        """Foot points and d(point)/d(dof) ``(n, 3, len(dofs))`` for each landmark."""
        rot, pos, points = self.fk(q, side)
        skel = self.skeleton
        frame_of = {skel.frames[k].coordinate: k for k in self.chains[side]
                    if skel.frames[k].coordinate is not None}
        n = q.shape[0]
        axes = np.zeros((n, len(dofs), 3))
        origins = np.zeros((n, len(dofs), 3))
        revolute = np.zeros(len(dofs), dtype=bool)
        for j, d in enumerate(dofs):
            k = frame_of.get(d)
            if k is None:
                continue
            axes[:, j] = rot[k][:, :, 2]
            origins[:, j] = pos[k]
            revolute[j] = skel.frames[k].sigma == 0
        jac = {}
        for name, p in points.items():
            cols = np.where(revolute[None, :, None],
                            np.cross(axes, p[:, None, :] - origins), axes)
            jac[name] = np.swapaxes(cols, 1, 2)
        return points, jac


# --------------------------------------------------------------------------- solving
def _cost(dof: str) -> float:
    if dof.startswith("root."):
        return ROOT_COST
    if dof.endswith(".rz"):
        return FLEXION_COST
    return HIP_OTHER_COST if dof.startswith("hip_") else DISTAL_OTHER_COST


def _second_difference(n: int) -> sp.csr_matrix:
    """``(n - 2, n)`` second-difference operator."""
    if n < 3:
        return sp.csr_matrix((0, n))
    ones = np.ones(n - 2)
    return sp.diags([ones, -2 * ones, ones], [0, 1, 2], shape=(n - 2, n), format="csr")


def _lower_band(a: sp.coo_matrix, u: int) -> np.ndarray:
    """The lower band ``(u + 1, N)`` of a symmetric sparse matrix (solveh_banded layout;
    the lower form, which LAPACK's threaded build also solves fastest)."""
    a = a.tocsr().tocoo()  # sums duplicate entries
    keep = (a.row >= a.col) & (a.row - a.col <= u)
    ab = np.zeros((u + 1, a.shape[0]))
    ab[a.row[keep] - a.col[keep], a.col[keep]] = a.data[keep]
    return ab


def _block_diag(blocks: np.ndarray) -> sp.csr_matrix:
    """Sparse block-diagonal matrix of ``(n, m, m)`` blocks."""
    n, m, _ = blocks.shape
    rows = (np.arange(n)[:, None, None] * m + np.arange(m)[None, :, None]).repeat(m, 2)
    cols = (np.arange(n)[:, None, None] * m + np.arange(m)[None, None, :]).repeat(m, 1)
    return sp.csr_matrix((blocks.ravel(), (rows.ravel(), cols.ravel())), shape=(n * m, n * m))


def _solve(chains: LegChains, q0: np.ndarray, start: np.ndarray, targets: FootTargets,
           floors: dict[str, dict[str, float]], rate: float, use_root: bool,
           iterations: int, stance_floor_m: float | None = None
           ) -> tuple[np.ndarray, dict[str, int], int]:
    """The cost of the module docstring over all frames; returns the solved ``q``.

    stance_floor_m: when given, the floor term also holds the targeted (stance) heels and
    toes at or above their resting height less this (m), not only the free ones.
    """
    n = q0.shape[0]
    dofs: list[int] = []
    for s in SIDES:
        dofs += chains.leg_dofs[s]
    if use_root:
        dofs.append(chains.root_z)
    names = [chains.skeleton.coordinates[d] for d in dofs]
    m = len(dofs)
    lam2 = np.array([_cost(c) for c in names]) ** 2
    knees = np.array([c.startswith("knee_") and c.endswith(".rz") for c in names])
    base = q0[:, dofs]
    knee_max = np.maximum(base, 0.0) + KNEE_MARGIN
    d2 = _second_difference(n) * rate**2
    smooth = sp.kron(d2.T @ d2, sp.eye(m), format="csr") * SMOOTH_COST**2
    q = np.array(start, dtype=float)
    lifted = {s: 0 for s in SIDES}
    done = 0
    for done in range(1, iterations + 1):  # a handful of banded solves  # noqa: B007
        jtj = np.zeros((n, m, m))
        jtr = np.zeros((n, m))
        for s in SIDES:
            points, jac = chains.jacobian(q, s, dofs)
            low_any = np.zeros(n, dtype=bool)
            for name, p in points.items():
                t = targets.points.get(s, {}).get(name)
                on = np.zeros(n, dtype=bool) if t is None else np.isfinite(t).all(axis=1)
                if on.any():
                    w = LANDMARK_WEIGHTS.get(name, 1.0) * on
                    r = np.where(on[:, None], p - np.nan_to_num(t), 0.0) * w[:, None]
                    jw = jac[name] * w[:, None, None]
                    jtj += np.einsum("nki,nkj->nij", jw, jw)
                    jtr += np.einsum("nki,nk->ni", jw, r)
                floor = floors.get(s, {}).get(name)
                if floor is not None and name != "ankle":
                    level = np.full(n, floor)
                    held = ~on
                    if stance_floor_m is not None:
                        level[on] -= stance_floor_m
                        held = np.ones(n, dtype=bool)
                    low = held & (p[:, 2] < level)
                    if low.any():
                        low_any |= low
                        jz = jac[name][:, 2, :] * (FLOOR_WEIGHT * low)[:, None]
                        rz = (p[:, 2] - level) * FLOOR_WEIGHT * low
                        jtj += jz[:, :, None] * jz[:, None, :]
                        jtr += jz * rz[:, None]
            lifted[s] = int(low_any.sum())
        jtj += lam2[None, :, None] * np.eye(m)[None]
        jtr += lam2[None] * (q[:, dofs] - base)
        over = knees[None] & (q[:, dofs] > knee_max)
        wl = LIMIT_WEIGHT**2 * over
        jtj += wl[:, :, None] * np.eye(m)[None]
        jtr += wl * (q[:, dofs] - knee_max)
        diag = np.einsum("nii->ni", jtj)
        jtj += 1e-3 * diag[:, :, None] * np.eye(m)[None]  # Levenberg-Marquardt damping
        a = (_block_diag(jtj) + smooth).tocoo()
        g = jtr.ravel() + smooth @ (q[:, dofs] - base).ravel()
        step = -solveh_banded(_lower_band(a, 3 * m - 1), g, lower=True,
                              check_finite=False).reshape(n, m)
        big = float(np.abs(step).max())
        if big > MAX_STEP:
            step *= MAX_STEP / big
        q[:, dofs] += step
        if big < CONVERGED:
            break
    return q, lifted, done


def plant_feet(motion: Motion, targets: FootTargets, *, use_root: bool = True,
               iterations: int = 15, start: np.ndarray | None = None
               ) -> tuple[Motion, PlantReport]:
    """Move the legs (and the root's height) so that the feet reach ``targets``.

    start: ``(n, n_dof)`` where the solve starts (default the motion's own ``q``), e.g.
    the original motion's legs when the adaptation changed their angles: the solution
    then stays on the original's branch of the leg's inverse kinematics.  Returns the
    re-planted motion and how close the feet came (:class:`PlantReport`).
    """
    return _plant(motion, targets, use_root=use_root, iterations=iterations, start=start)


def _plant(motion: Motion, targets: FootTargets, *, use_root: bool = True,
           iterations: int = 15, start: np.ndarray | None = None,
           stance_floor_m: float | None = None) -> tuple[Motion, PlantReport]:
    """:func:`plant_feet`, optionally with the floor term on the stance feet too."""
    chains = LegChains(motion)
    floors = {s: {k: motion.ground_z + h for k, h in motion.contact_heights.get(s, {}).items()}
              for s in SIDES}
    q, lifted, its = _solve(chains, motion.q, motion.q if start is None else start, targets,
                            floors, motion.rate_hz, use_root, iterations, stance_floor_m)
    max_miss, rms_miss = {}, {}
    for s in SIDES:
        _, _, pts = chains.fk(q, s)
        d = []
        for name, p in pts.items():
            t = targets.points.get(s, {}).get(name)
            if t is not None:
                on = np.isfinite(t).all(axis=1)
                d.append(np.linalg.norm(p[on] - t[on], axis=1))
        d = np.concatenate(d) if d else np.zeros(0)
        max_miss[s] = float(d.max()) if d.size else 0.0
        rms_miss[s] = float(np.sqrt(np.mean(d**2))) if d.size else 0.0
    report = PlantReport(max_miss, rms_miss, lifted, its)
    return motion.with_(q=q, notes=motion.notes + (report.describe(),)), report


# --------------------------------------------------------------------------- targets
def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def transformed_targets(
    original: Motion,
    transform: Callable[[np.ndarray], np.ndarray],
    new_heights: dict[str, dict[str, float]],
    new_ground_velocity: np.ndarray,
    ground_z: float,
    *,
    mode: str = "lock",
    contact: dict[str, np.ndarray] | None = None,
    time: np.ndarray | None = None,
    lift: bool = False,
    foot_scale: dict[str, float] | None = None,
) -> FootTargets:
    """Targets for the feet of an adapted motion from the original's feet.

    transform: maps original positions ``(n, 3)`` to the new character's (a similarity
    for a change of size, the identity for a change of structure); it moves each foot's
    ankle, and the foot, its orientation kept, follows at its new size (``foot_scale``:
    side -> the new foot's length over the original's, default 1).  During the original's
    contacts (``contact``: side -> ``(n,)``, default its support phases) each landmark's
    target is its transformed position, lifted as a whole foot where a landmark would
    sink below ``ground_z`` + its new contact height.  ``mode="lock"`` also removes the
    foot's drift relative to the ground (``new_ground_velocity``) while it is flat: the
    flat foot is held where it is on average, the correction fading out over the heel
    and toe rockers.
    """
    pts = original.foot_points()
    n = original.n_frames
    t = original.time if time is None else time
    if contact is None:
        contact = original.support.contact
    out: dict[str, dict[str, np.ndarray]] = {}
    for side in SIDES:
        c = np.asarray(contact[side], dtype=bool)
        ankle = pts[side]["ankle"]
        moved = transform(ankle)
        fs = 1.0 if foot_scale is None else float(foot_scale.get(side, 1.0))
        tp = {k: moved + fs * (pts[side][k] - ankle) for k in FOOT_LANDMARKS
              if k in pts[side]}
        shift = np.zeros((n, 3))
        if mode == "lock":
            flat = flat_foot_frames(tp, c, new_heights[side], ground_z,
                                    FLAT_TOLERANCE_M * _size_ratio(new_heights, original))
            anchor = 0.5 * (tp["heel"] + tp["toe"]) if "heel" in tp and "toe" in tp \
                else tp["ankle"]
            gv = np.asarray(new_ground_velocity, float)[:2]
            for a, b in zip(*runs(c), strict=True):
                fa, fb = _longest_run(flat[a:b])
                if fb - fa < 2:
                    continue
                fa, fb = fa + a, fb + a
                rel = anchor[fa:fb, :2] - gv * (t[fa:fb, None] - t[fa])
                hold = rel.mean(axis=0)
                corr = np.zeros((b - a, 2))
                corr[fa - a:fb - a] = hold - rel
                # fade the correction out towards the contact's ends (rockers)
                if fa > a:
                    x = (t[a:fa] - t[a]) / max(t[fa] - t[a], 1e-9)
                    corr[:fa - a] = corr[fa - a] * _smoothstep(x)[:, None]
                if fb < b:
                    x = (t[b - 1] - t[fb:b]) / max(t[b - 1] - t[fb - 1], 1e-9)
                    corr[fb - a:] = corr[fb - a - 1] * _smoothstep(x)[:, None]
                shift[a:b, :2] = corr
        if lift:
            shift[:, 2] = np.where(c, _sink_depth(tp, new_heights[side], ground_z), 0.0)
        out[side] = {}
        for k, p in tp.items():
            tgt = np.full((n, 3), np.nan)
            tgt[c] = p[c] + shift[c]
            out[side][k] = tgt
    return FootTargets(out)


def _sink_depth(points: dict[str, np.ndarray], heights: dict[str, float],
                ground_z: float, softness_m: float = 0.002,
                tolerance_m: float = LIFT_TOLERANCE_M) -> np.ndarray:
    """How far the lowest landmark is below its resting height, less a tolerance,
    smoothly (m, >= 0).

    A softplus of the deficit with a 2 mm knee: a hard ``max(0, deficit)`` would put a
    kink in the foot's path, an acceleration spike in the dynamics.  The tolerance leaves
    a capture's own millimetre dips (skin markers, the 5th-percentile resting height)
    alone.
    """
    deficit = np.full(next(iter(points.values())).shape[0], -np.inf)
    for k, p in points.items():
        h = heights.get(k)
        if h is not None:
            deficit = np.maximum(deficit, ground_z + h - p[:, 2])
    deficit = np.where(np.isfinite(deficit), deficit - tolerance_m, -1.0)
    return softness_m * np.logaddexp(0.0, deficit / softness_m)


def _size_ratio(new_heights, original: Motion) -> float:
    """How much bigger the new feet are (ratio of the heel's contact heights), >= 0.5."""
    r = []
    for s in SIDES:
        a = original.contact_heights.get(s, {}).get("ankle")
        b = new_heights.get(s, {}).get("ankle")
        if a and b:
            r.append(b / a)
    return max(0.5, float(np.mean(r))) if r else 1.0


def _longest_run(mask: np.ndarray) -> tuple[int, int]:
    s, e = runs(mask)
    if len(s) == 0:
        return 0, 0
    i = int(np.argmax(e - s))
    return int(s[i]), int(e[i])


def plant_above_floor(motion: Motion, targets: FootTargets, *,
                      start: np.ndarray | None = None, margin_m: float = LIFT_TOLERANCE_M,
                      iterations: int = 40) -> tuple[Motion, PlantReport]:
    """:func:`plant_feet` with the floor term on the stance feet too: every targeted heel
    and toe is held at or above its resting height less ``margin_m`` (m), the free ones
    at it, whatever the targets ask.

    The targets only ask (a miss is weighed against the legs' and the pelvis height's
    changes and their smoothness); where the adapted legs cannot reach a foothold the
    solve would rather sink the foot a few millimetres than move the pelvis.  The floor
    term, three times a target's weight and one-sided, makes the pelvis height (the
    root's, a regularised unknown of the same solve) and the legs share the lift instead.

    iterations: Gauss-Newton iterations at most; the solve stops when it has converged.
    A style far from the start (the crouch, its knees 24 deg away from the original's)
    needs ~30: stopped at 15, the crouch's heel strikes were left half solved -- jerky
    (1.7-2.5 mm of position content above 12 Hz) and sinking up to 6.8 mm.
    """
    return _plant(motion, targets, start=start, stance_floor_m=margin_m,
                  iterations=iterations)
