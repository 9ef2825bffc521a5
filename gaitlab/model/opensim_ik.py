"""The pose of an OpenSim model that best fits measured markers (inverse kinematics).

OpenSim places a model's bodies by inverse kinematics: per frame, the coordinates that
minimise the squared distances between the model's markers and the measured ones, the
bodies held together by the joints.  Fitting each body alone to its own markers is not
the same: three soft-tissue thigh markers turn a femur 5-6 degrees away from where the
chain puts it (subject01_walk1 against OpenSim's IK), and the knee's axis with it.  This
is that least-squares problem, solved per frame by Levenberg-Marquardt with the
chain's analytic Jacobian, all frames of a block at once:

* the root body (the child of the ground's joint) is free: it starts at the rigid fit
  of its markers (:func:`gaitlab.model.opensim_joints.fit_bodies`) and moves by small
  rotations and translations;
* the coordinates solved are those of the joints on the way from the root to a body
  that carries a measured marker, unless the model locks them; the others stay at their
  default values (the gait2354 toes, which carry no marker);
* every marker weighs the same unless ``weights`` says otherwise (OpenSim's IK task
  weights are a setup file's, not the model's: subject01's, judging from its IK
  solution, held the pelvis markers ten times as tight, see tests/test_opensim_ik.py);
  a marker unseen in a frame weighs nothing there;
* the coordinates start from ``initial`` when given (e.g. gaitlab's own joint angles in
  OpenSim's names), else from their defaults.

Coordinates in the model's units (rad, m); positions in the markers' lab axes, m.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from gaitlab.capture.model import Markers
from gaitlab.errors import ModelReadError, check_number
from gaitlab.jobs import Job, Progress, run_job
from gaitlab.model.opensim_joints import BodyPose, child_pose, fit_bodies, locate_joint
from gaitlab.model.opensim_model import GROUND, OsimJoint, OsimModel

__all__ = ["ModelPose", "pose_model", "pose_model_job"]

_TOLERANCE = 1e-7  # largest step of a converged frame (rad, m)
#: Frames solved together (a block's Jacobians: ~16 kB a frame for gait2354).
BLOCK = 1024


@dataclass(frozen=True, eq=False)
class ModelPose:
    """The model fitted to the markers, frame by frame.

    coordinates: every coordinate of the joints below the root, ``(n,)`` (rad, m);
    solved: those the fit solved (the others are the model's defaults); bodies: the
    placed bodies (root and below); markers: the markers fitted; rms_m / max_m ``(n,)``:
    root-mean-square and largest model-to-measured marker distance, m (NaN where the
    root cannot be placed: fewer than three of its markers seen).
    """

    root: str
    coordinates: dict[str, np.ndarray]
    solved: tuple[str, ...]
    bodies: dict[str, BodyPose]
    markers: tuple[str, ...]
    rms_m: np.ndarray
    max_m: np.ndarray


def _rotation_vectors(v: np.ndarray) -> np.ndarray:
    """Rotations ``(n, 3, 3)`` of rotation vectors ``v (n, 3)`` (axis times angle, rad)."""
    angle = np.linalg.norm(v, axis=1)
    safe = np.where(angle > 0, angle, 1.0)
    k = np.zeros((v.shape[0], 3, 3))
    u = v / safe[:, None]
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -u[:, 2], u[:, 1], -u[:, 0]
    k[:, 1, 0], k[:, 2, 0], k[:, 2, 1] = u[:, 2], -u[:, 1], u[:, 0]
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def _tree(model: OsimModel) -> tuple[OsimJoint, list[OsimJoint]]:
    """The root joint and the other joints below it, parents first."""
    roots = [j for j in model.joints.values() if j.parent.body == GROUND]
    if len(roots) != 1:
        raise ModelReadError(model.path, f"{len(roots)} joints on the ground, one expected "
                             "(a single tree of bodies)")
    order: list[OsimJoint] = []
    frontier = [roots[0].child.body]
    while frontier:
        body = frontier.pop(0)
        for j in model.joints.values():
            if j.parent.body == body:
                order.append(j)
                frontier.append(j.child.body)
    return roots[0], order


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` over the last axis (broadcast; ``np.cross``'s formula, without its
    axis bookkeeping)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


class _Problem:
    """The least-squares problem: parameters per frame ``[rotation (3), translation (3),
    solved coordinates]``, each a step from the current root pose and coordinates.

    Every evaluation takes ``sel``, the frames (indices into the block) it is for: the
    solver keeps iterating only the frames that have not converged."""

    def __init__(self, model: OsimModel, order: list[OsimJoint], root: str,
                 names: tuple[str, ...], measured: np.ndarray, weight: np.ndarray):
        self.model = model
        self.order = order
        self.root = root
        self.names = names
        # bodies in the order of their markers (reproducible, unlike a set's)
        self.local = {b: [] for b in dict.fromkeys(model.markers[k].body for k in names)}
        self.slots = {b: [] for b in self.local}
        for i, k in enumerate(names):
            self.local[model.markers[k].body].append(model.markers[k].location)
            self.slots[model.markers[k].body].append(i)
        self.local = {b: np.stack(v) for b, v in self.local.items()}
        self.seen = np.isfinite(measured).all(axis=2)
        self.measured = np.where(self.seen[:, :, None], measured, 0.0)
        self.scale = np.sqrt(weight)[None, :, None]  # residuals times sqrt(weight)
        # per frame and marker: sqrt(weight) where seen, 0 where not
        self.factor = np.where(self.seen[:, :, None], self.scale, 0.0)
        # only the joints on the way to a marked body move a marker
        needed: set[str] = set()
        parent_joint = {j.child.body: j for j in order}
        for b in self.local:
            while b in parent_joint:
                needed.add(parent_joint[b].name)
                b = parent_joint[b].parent.body
        self.chain = [j for j in order if j.name in needed]
        self.solved = tuple(c for j in self.chain for c in j.coordinates
                            if not model.coordinates[c].locked)
        # per coordinate, its joint and the chain joints below it (what it moves)
        below: dict[str, list[OsimJoint]] = {}
        for k, j in enumerate(self.chain):
            moved = {j.child.body}
            sub = [j]
            for later in self.chain[k + 1:]:
                if later.parent.body in moved:
                    moved.add(later.child.body)
                    sub.append(later)
            for c in j.coordinates:
                below[c] = sub
        # per solved coordinate: its joint, and the markers its joint carries
        self.joint_of = {c: j.name for j in self.chain for c in j.coordinates}
        self.moved_markers = {
            c: np.array([i for b, slots in self.slots.items() for i in slots
                         if b in {sj.child.body for sj in below[c]}], dtype=np.int64)
            for c in self.solved}

    def bodies(self, rot: np.ndarray, origin: np.ndarray, q: Mapping[str, np.ndarray],
               every: bool = False) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Root and chain bodies' poses (``every``: all the bodies below the root)."""
        out = {self.root: (rot, origin)}
        for j in (self.order if every else self.chain):
            out[j.child.body] = child_pose(j, *out[j.parent.body], q)
        return out

    def _positions(self, placed) -> np.ndarray:
        """The model's markers ``(k, m, 3)`` on the placed bodies."""
        rot = placed[self.root][0]
        x = np.empty((rot.shape[0], len(self.names), 3))
        for b, loc in self.local.items():
            r, t = placed[b]
            x[:, self.slots[b], :] = (r @ loc.T).transpose(0, 2, 1) + t[:, None, :]
        return x

    def residual(self, rot, origin, q, sel: np.ndarray) -> np.ndarray:
        """Model minus measured marker positions ``(k, 3 m)`` of frames ``sel``, times
        the square roots of the weights, zero where unseen."""
        x = self._positions(self.bodies(rot, origin, q))
        out = (x - self.measured[sel]) * self.factor[sel]
        return out.reshape(out.shape[0], -1)

    def stepped(self, rot, origin, q, x: np.ndarray):
        """The pose after the parameter steps ``x (n, 6 + k)``."""
        turn = _rotation_vectors(x[:, :3])
        q2 = dict(q)
        for k, c in enumerate(self.solved):
            q2[c] = q[c] + x[:, 6 + k]
        return rot @ turn, origin + x[:, 3:6], q2

    def jacobian(self, rot, origin, q, sel: np.ndarray) -> np.ndarray:
        """``d residual / d parameters`` of frames ``sel``, transposed: ``(k, 6 + p,
        3 m)``, analytic: a marker ``x`` moves by ``(R e_k) x (x - o)`` for a small turn
        of the root about its own axis ``k`` (``R``, ``o`` its pose), by ``e_k`` for a
        shift, and for a coordinate of a joint above its body by the joint's columns,
        ``w_q x (x - p) + v_q`` (:func:`~gaitlab.model.opensim_joints.locate_joint`)."""
        placed = {self.root: (rot, origin)}
        located = {}
        for j in self.chain:
            parent = BodyPose(j.parent.body, *placed[j.parent.body], (), np.empty(0))
            geo = locate_joint(j, parent, q)
            placed[j.child.body] = (geo.child.rotation, geo.child.origin)
            located[j.name] = geo
        x = self._positions(placed)
        n, m = x.shape[:2]
        jac = np.zeros((n, 6 + len(self.solved), m, 3))
        arm = x - origin[:, None, :]
        for k in range(3):
            jac[:, k] = _cross(rot[:, None, :, k], arm)
            jac[:, 3 + k, :, k] = 1.0
        for i, c in enumerate(self.solved):
            geo = located[self.joint_of[c]]
            idx = self.moved_markers[c]
            jac[:, 6 + i, idx] = (_cross(geo.angular[c][:, None, :],
                                         x[:, idx] - geo.point[:, None, :])
                                  + geo.linear[c][:, None, :])
        jac *= self.factor[sel][:, None]
        return jac.reshape(n, jac.shape[1], 3 * m)


def pose_model(model: OsimModel, markers: Markers,
               initial: Mapping[str, np.ndarray] | None = None, *,
               weights: Mapping[str, float] | None = None,
               iterations: int = 40) -> ModelPose:
    """Fit ``model`` to ``markers`` (positions m, any lab axes) frame by frame (see the
    module); ``initial``: coordinate -> ``(n,)`` start values (rad, m); ``weights``:
    marker -> weight of its squared distance (1 for those not named; 0 leaves a marker
    out).  Long captures are solved in blocks of :data:`BLOCK` frames (the Jacobians of
    a block in memory); :func:`pose_model_job` is the same as a job."""
    return run_job(pose_model_job(model, markers, initial, weights=weights,
                                  iterations=iterations))


def pose_model_job(model: OsimModel, markers: Markers,
                   initial: Mapping[str, np.ndarray] | None = None, *,
                   weights: Mapping[str, float] | None = None,
                   iterations: int = 40) -> Job[ModelPose]:
    """:func:`pose_model` as a job (:mod:`gaitlab.jobs`): yields a
    :class:`~gaitlab.jobs.Progress` after each block of :data:`BLOCK` frames (fraction:
    the frames solved), so that a cancel takes effect between two blocks; returns the
    :class:`ModelPose`.  Every frame is solved on its own, so the blocks change nothing
    in the result."""
    n = markers.n_frames
    if weights is not None:
        for k, w in weights.items():
            check_number(f"weight of marker {k}", w, "a weight >= 0", low=0.0)
    if n <= BLOCK:
        pose = _pose_block(model, markers, initial, weights, iterations)
        yield Progress(1.0, f"inverse kinematics: {n} of {n} frames")
        return pose
    parts = []
    for a in range(0, n, BLOCK):
        b = min(a + BLOCK, n)
        sub = replace(markers, positions=markers.positions[a:b],
                      start_time_s=markers.start_time_s + a / markers.rate_hz)
        init = None if initial is None else {k: np.asarray(v)[a:b]
                                             for k, v in initial.items()}
        parts.append(_pose_block(model, sub, init, weights, iterations))
        yield Progress(b / n, f"inverse kinematics: {b} of {n} frames")
    first = parts[0]
    cat = np.concatenate
    bodies = {b: BodyPose(b, cat([p.bodies[b].rotation for p in parts]),
                          cat([p.bodies[b].origin for p in parts]), first.bodies[b].markers,
                          cat([p.bodies[b].rms_m for p in parts])) for b in first.bodies}
    return ModelPose(first.root, {c: cat([p.coordinates[c] for p in parts])
                                  for c in first.coordinates}, first.solved, bodies,
                     first.markers, cat([p.rms_m for p in parts]),
                     cat([p.max_m for p in parts]))


def _pose_block(model: OsimModel, markers: Markers,
                initial: Mapping[str, np.ndarray] | None,
                weights: Mapping[str, float] | None, iterations: int) -> ModelPose:
    root_joint, order = _tree(model)
    root = root_joint.child.body
    n = markers.n_frames
    weights = weights or {}
    names = tuple(k for k, m in model.markers.items() if k in markers.labels
                  and weights.get(k, 1.0) > 0
                  and (m.body == root or any(j.child.body == m.body for j in order)))
    start = fit_bodies(model, markers, [root]).get(root)
    if start is None:
        raise ModelReadError(model.path, f"fewer than three of the root body {root}'s "
                             "markers are in the capture: the model cannot be placed")
    measured = markers.positions[:, [markers.index(k) for k in names], :]
    q: dict[str, np.ndarray] = {}
    for j in order:
        for c in j.coordinates:
            v = None if initial is None else initial.get(c)
            q[c] = (np.array(v, dtype=float) if v is not None
                    else np.full(n, model.coordinates[c].default))
            q[c] = np.where(np.isfinite(q[c]), q[c], model.coordinates[c].default)
    problem = _Problem(model, order, root, names, measured,
                       np.array([float(weights.get(k, 1.0)) for k in names]))
    solved = problem.solved
    good = np.isfinite(start.rotation).all(axis=(1, 2))
    rot = np.where(good[:, None, None], start.rotation, np.eye(3))
    origin = np.where(good[:, None], start.origin, 0.0)
    every = np.arange(n)
    residual = problem.residual(rot, origin, q, every)
    # the frames still iterating, and their residuals, costs, Jacobians and damping
    act = every
    r0 = residual
    cost = np.sum(r0**2, axis=1)
    jac = problem.jacobian(rot, origin, q, act)
    damping = np.full(n, 1e-3)
    eye = np.eye(6 + len(solved))
    for _ in range(iterations):
        if act.size == 0:
            break
        jtj = jac @ jac.transpose(0, 2, 1)
        grad = (jac @ r0[:, :, None])[:, :, 0]
        diag = np.einsum("nii->ni", jtj)
        a = jtj + (damping[:, None] * (diag + 1e-12))[:, :, None] * eye
        x = -np.linalg.solve(a, grad[:, :, None])[:, :, 0]
        q_act = {c: v[act] for c, v in q.items()}
        rot2, origin2, q2 = problem.stepped(rot[act], origin[act], q_act, x)
        r2 = problem.residual(rot2, origin2, q2, act)
        cost2 = np.sum(r2**2, axis=1)
        better = cost2 < cost
        took = act[better]
        rot[took] = rot2[better]
        origin[took] = origin2[better]
        for c in solved:
            q[c][took] = q2[c][better]
        residual[took] = r2[better]
        r0 = np.where(better[:, None], r2, r0)
        cost = np.where(better, cost2, cost)
        # (floored: a coordinate no seen marker depends on keeps a solvable system)
        damping = np.where(better, np.maximum(damping / 3.0, 1e-9), damping * 4.0)
        # a frame is done when its step is below 0.1 um and 1e-7 rad (accepted or not:
        # a refused large step is retried, more damped); it then costs nothing more
        going = np.abs(x).max(axis=1) >= _TOLERANCE
        moved = better[going]
        act, r0, cost, damping = act[going], r0[going], cost[going], damping[going]
        jac = jac[going]
        if moved.any():  # the Jacobians at the accepted steps
            jac[moved] = problem.jacobian(rot[act[moved]], origin[act[moved]],
                                          {c: v[act[moved]] for c, v in q.items()},
                                          act[moved])
    r0 = residual
    placed = problem.bodies(rot, origin, q, every=True)
    dist = np.linalg.norm(r0.reshape(n, -1, 3) / problem.scale, axis=2)
    seen = problem.seen
    count = seen.sum(axis=1)
    rms = np.sqrt(np.sum(dist**2, axis=1) / np.maximum(count, 1))
    worst = np.max(np.where(seen, dist, 0.0), axis=1)
    bad = ~good | (count == 0)
    rms[bad] = worst[bad] = np.nan
    bodies = {}
    for b, (r, t) in placed.items():
        r = np.where(bad[:, None, None], np.nan, r)
        t = np.where(bad[:, None], np.nan, t)
        bodies[b] = BodyPose(b, r, t, tuple(k for k in names if model.markers[k].body == b),
                             rms)
    coords = {c: np.where(bad, np.nan, v) for c, v in q.items()}
    return ModelPose(root, coords, solved, bodies, names, rms, worst)
