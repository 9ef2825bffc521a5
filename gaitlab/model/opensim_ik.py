"""The pose of an OpenSim model that best fits measured markers (inverse kinematics).

OpenSim places a model's bodies by inverse kinematics: per frame, the coordinates that
minimise the squared distances between the model's markers and the measured ones, the
bodies held together by the joints.  Fitting each body alone to its own markers is not
the same: three soft-tissue thigh markers turn a femur 5-6 degrees away from where the
chain puts it (subject01_walk1 against OpenSim's IK), and the knee's axis with it.  This
is that least-squares problem, solved per frame by Levenberg-Marquardt with the
chain's analytic Jacobian (compiled: :mod:`gaitlab.model._ik_kernel`), frame after
frame in blocks of :data:`BLOCK` (:func:`pose_model_job` yields its progress per block;
a cancel stops between two):

* the root body (the child of the ground's joint) is free: it starts at the rigid fit
  of its markers (:func:`gaitlab.model.opensim_joints.fit_bodies`) and moves by small
  rotations and translations;
* the coordinates solved are those of the joints on the way from the root to a body
  that carries a measured marker, unless the model locks them; the others stay at their
  default values (the gait2354 toes, which carry no marker);
* every marker weighs the same unless ``weights`` says otherwise (OpenSim's IK task
  weights are a setup file's, not the model's: subject01's, judging from its IK
  solution, held the pelvis markers ten times as tight, see tests/test_opensim_ik.py;
  :mod:`gaitlab.model.opensim_tasks` reads such a file); a marker unseen in a frame
  weighs nothing there;
* ``coordinate_tasks`` (OpenSim's IKCoordinateTask) add ``weight * (q - target)^2`` to
  a frame's cost for a solved coordinate; a coordinate that moves no marker (the
  gait2354 toes) is set to its target, the optimum of its task alone;
* the coordinates start from ``initial`` when given (e.g. gaitlab's own joint angles in
  OpenSim's names), else from their defaults -- or from the previous frame's solution
  (root pose and solved coordinates) when the markers sit closer to it (the warm
  start: ~20% fewer iterations); each frame iterates until its own step is below
  1e-7 (rad, m), so frames, and blocks, do not wait for one another.

Coordinates in the model's units (rad, m); positions in the markers' lab axes, m.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from gaitlab.capture.model import Markers
from gaitlab.errors import ModelReadError, ParameterError, check_number
from gaitlab.jobs import Job, Progress, run_job
from gaitlab.model._ik_kernel import solve_frames
from gaitlab.model.opensim_joints import MIN_MARKERS, BodyPose, child_pose, fit_bodies
from gaitlab.model.opensim_model import (
    GROUND,
    Constant,
    LinearFunction,
    MultiplierFunction,
    OsimJoint,
    OsimModel,
)

__all__ = ["ModelPose", "check_markers", "pose_model", "pose_model_job"]

_TOLERANCE = 1e-7  # largest step of a converged frame (rad, m)
#: Frames per step of :func:`pose_model_job` (~0.2 s for gait2354 on one core).
BLOCK = 1024


@dataclass(frozen=True, eq=False)
class ModelPose:
    """The model fitted to the markers, frame by frame.

    coordinates: every coordinate of the joints below the root, ``(n,)`` (rad, m);
    solved: those the fit solved (the others are the model's defaults); bodies: the
    placed bodies (root and below); markers: the markers fitted; rms_m / max_m ``(n,)``:
    root-mean-square and largest model-to-measured marker distance, m (NaN where the
    root cannot be placed: fewer than three of its markers seen); errors_m ``(n, m)``:
    each marker's model-to-measured distance, m (NaN where it is unseen, or the root
    not placed).
    """

    root: str
    coordinates: dict[str, np.ndarray]
    solved: tuple[str, ...]
    bodies: dict[str, BodyPose]
    markers: tuple[str, ...]
    rms_m: np.ndarray
    max_m: np.ndarray
    errors_m: np.ndarray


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


def check_markers(model: OsimModel, labels, capture: str | None = None) -> None:
    """Raise :class:`ModelReadError` when a capture with these marker ``labels`` cannot
    place ``model``: fewer than three of its root body's markers among them (the message
    names the capture, the markers the model needs there, and those it has)."""
    root = _tree(model)[0].child.body
    wanted = list(model.body_markers(root))
    have = set(labels)
    if sum(k in have for k in wanted) >= MIN_MARKERS:
        return
    where = f"the capture {capture}" if capture else "the capture"
    raise ModelReadError(
        model.path, f"{where} has {sum(k in have for k in wanted)} of the root body "
        f"{root}'s markers ({', '.join(wanted) or 'none in the model'}), at least "
        f"{MIN_MARKERS} needed to place the model; its labels: "
        f"{', '.join(sorted(have)[:12])}{' ...' if len(have) > 12 else ''}")


class _Problem:
    """The least-squares problem: parameters per frame ``[rotation (3), translation (3),
    solved coordinates]``, each a step from the current root pose and coordinates; the
    model's chain as the flat arrays of the compiled solver (:meth:`arrays`)."""

    def __init__(self, model: OsimModel, order: list[OsimJoint], root: str,
                 names: tuple[str, ...], weight: np.ndarray,
                 tasks: Mapping[str, tuple[float, float]] | None = None):
        self.model = model
        self.order = order
        self.root = root
        self.names = names
        self.sqrt_weight = np.sqrt(weight)  # residuals times sqrt(weight)
        # only the joints on the way to a marked body move a marker
        marked = list(dict.fromkeys(model.markers[k].body for k in names))
        needed: set[str] = set()
        parent_joint = {j.child.body: j for j in order}
        for b in marked:
            while b in parent_joint:
                needed.add(parent_joint[b].name)
                b = parent_joint[b].parent.body
        self.chain = [j for j in order if j.name in needed]
        self.solved = tuple(c for j in self.chain for c in j.coordinates
                            if not model.coordinates[c].locked)
        #: the chain's coordinates (the solved ones and the locked ones), in joint order
        self.columns = tuple(c for j in self.chain for c in j.coordinates)
        #: coordinate tasks on solved coordinates: name -> (weight, target rad / m)
        self.tasks = {c: t for c, t in (tasks or {}).items() if c in self.solved}

    def bodies(self, rot: np.ndarray, origin: np.ndarray, q: Mapping[str, np.ndarray]
               ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """The poses of the root and every body below it."""
        out = {self.root: (rot, origin)}
        for j in self.order:
            out[j.child.body] = child_pose(j, *out[j.parent.body], q)
        return out

    def arrays(self) -> tuple:
        """The model's arguments of :func:`~gaitlab.model._ik_kernel.solve_frames`, from
        ``jparent`` to ``ttarget`` (see there and :func:`_function_arrays`)."""
        body_index = {self.root: 0}
        for k, j in enumerate(self.chain):
            body_index[j.child.body] = k + 1
        col = {c: i for i, c in enumerate(self.columns)}
        jparent = np.array([body_index[j.parent.body] for j in self.chain], np.int64)
        pr = np.array([j.parent.rotation for j in self.chain]).reshape(-1, 3, 3)
        pt = np.array([j.parent.translation for j in self.chain], float).reshape(-1, 3)
        cr = np.array([j.child.rotation for j in self.chain]).reshape(-1, 3, 3)
        ct = np.array([j.child.translation for j in self.chain], float).reshape(-1, 3)
        axes = [ax for j in self.chain for ax in j.axes]
        afirst = np.cumsum([0] + [len(j.axes) for j in self.chain]).astype(np.int64)
        akind = np.array([0 if ax.kind == "rotation" else 1 for ax in axes], np.int64)
        avec = np.array([ax.axis for ax in axes], float).reshape(-1, 3)
        acoord = np.array([col[ax.coordinates[0]] if ax.coordinates else -1 for ax in axes],
                          np.int64)
        aconst = np.array([0.0 if ax.coordinates else ax.constant for ax in axes])
        functions = _function_arrays([ax.function for ax in axes])
        qparam = np.array([6 + self.solved.index(c) if c in self.solved else -1
                           for c in self.columns], np.int64)
        joint_of = {c: k for k, j in enumerate(self.chain) for c in j.coordinates}
        qjoint = np.array([joint_of[c] for c in self.columns], np.int64)
        mbody = np.array([body_index[self.model.markers[k].body] for k in self.names],
                         np.int64)
        mloc = np.array([self.model.markers[k].location for k in self.names],
                        float).reshape(-1, 3)
        # which coordinate moves which marker: those of the joints above its body
        above: dict[str, set[str]] = {self.root: set()}
        for j in self.chain:
            above[j.child.body] = above[j.parent.body] | set(j.coordinates)
        moving = [[0, 1, 2, 3, 4, 5] + [6 + i for i, c in enumerate(self.solved)
                                        if c in above[self.model.markers[k].body]]
                  for k in self.names]
        nzcount = np.array([len(v) for v in moving], np.int64)
        nzcols = np.zeros((len(moving), max(nzcount, default=6)), np.int64)
        for k, v in enumerate(moving):
            nzcols[k, :len(v)] = v
        pcol = np.array([-1] * 6 + [self.columns.index(c) for c in self.solved], np.int64)
        tasks = list(self.tasks.items())
        tparam = np.array([6 + self.solved.index(c) for c, _ in tasks], np.int64)
        tcol = np.array([self.columns.index(c) for c, _ in tasks], np.int64)
        tsw = np.sqrt(np.array([float(w) for _, (w, _t) in tasks]))
        ttarget = np.array([float(t) for _, (_w, t) in tasks])
        return (jparent, pr, pt, cr, ct, afirst, akind, avec, acoord, aconst, *functions,
                qparam, pcol, qjoint, mbody, mloc, self.sqrt_weight, nzcols, nzcount,
                tparam, tcol, tsw, ttarget)


def _function_arrays(functions: list) -> tuple:
    """Per transform axis its function as ``fkind`` (0 constant, 1 linear, 2 SimmSpline),
    ``fscale`` (a MultiplierFunction's scales, multiplied), ``fslope``, ``fint`` (a
    line's slope and intercept, a constant's value in ``fint``) and ``fspl`` (a spline's
    first point and point count in the flat ``sx, sy, sb, sc, sd``: its points and
    cubic coefficients)."""
    kind, scale, slope, intercept, spl = [], [], [], [], []
    sx, sy, sb, sc, sd = [], [], [], [], []
    start = 0
    for f in functions:
        s = 1.0
        while isinstance(f, MultiplierFunction):
            s *= f.scale
            f = f.function
        scale.append(s)
        if isinstance(f, Constant):
            kind.append(0)
            slope.append(0.0)
            intercept.append(f.value)
            spl.append((0, 0))
        elif isinstance(f, LinearFunction):
            kind.append(1)
            slope.append(f.slope)
            intercept.append(f.intercept)
            spl.append((0, 0))
        else:  # SimmSpline (the reader refuses any other function)
            kind.append(2)
            slope.append(0.0)
            intercept.append(0.0)
            spl.append((start, f.x.size))
            start += f.x.size
            for dst, v in ((sx, f.x), (sy, f.y), (sb, f.b), (sc, f.c), (sd, f.d)):
                dst.append(np.asarray(v, float))
    flat = [np.concatenate(v) if v else np.zeros(1) for v in (sx, sy, sb, sc, sd)]
    return (np.array(kind, np.int64), np.array(scale, float), np.array(slope, float),
            np.array(intercept, float), np.array(spl, np.int64).reshape(-1, 2), *flat)


def pose_model(model: OsimModel, markers: Markers,
               initial: Mapping[str, np.ndarray] | None = None, *,
               weights: Mapping[str, float] | None = None,
               coordinate_tasks: Mapping[str, tuple[float, float]] | None = None,
               iterations: int = 40) -> ModelPose:
    """Fit ``model`` to ``markers`` (positions m, any lab axes) frame by frame (see the
    module); ``initial``: coordinate -> ``(n,)`` start values (rad, m); ``weights``:
    marker -> weight of its squared distance (1 for those not named; 0 leaves a marker
    out); ``coordinate_tasks``: coordinate -> (weight, target rad / m), see the module
    (e.g. :meth:`gaitlab.model.opensim_tasks.IKTasks.targets`).  Long captures are
    solved in blocks of :data:`BLOCK` frames (the Jacobians of a block in memory);
    :func:`pose_model_job` is the same as a job."""
    return run_job(pose_model_job(model, markers, initial, weights=weights,
                                  coordinate_tasks=coordinate_tasks,
                                  iterations=iterations))


def pose_model_job(model: OsimModel, markers: Markers,
                   initial: Mapping[str, np.ndarray] | None = None, *,
                   weights: Mapping[str, float] | None = None,
                   coordinate_tasks: Mapping[str, tuple[float, float]] | None = None,
                   iterations: int = 40) -> Job[ModelPose]:
    """:func:`pose_model` as a job (:mod:`gaitlab.jobs`): yields a
    :class:`~gaitlab.jobs.Progress` after each block of :data:`BLOCK` frames (fraction:
    the frames solved), so that a cancel takes effect between two blocks; returns the
    :class:`ModelPose`.  A block's first frame may start from the solution of the frame
    before it, as any other frame (the warm start, see the module), so the blocks change
    nothing in the result."""
    n = markers.n_frames
    if weights is not None:
        for k, w in weights.items():
            check_number(f"weight of marker {k}", w, "a weight >= 0", low=0.0)
    tasks = _coordinate_tasks(model, coordinate_tasks)
    if n <= BLOCK:
        pose, _ = _pose_block(model, markers, initial, weights, tasks, iterations, None)
        yield Progress(1.0, f"inverse kinematics: {n} of {n} frames")
        return pose
    parts = []
    last = None
    for a in range(0, n, BLOCK):
        b = min(a + BLOCK, n)
        sub = replace(markers, positions=markers.positions[a:b],
                      start_time_s=markers.start_time_s + a / markers.rate_hz)
        init = None if initial is None else {k: np.asarray(v)[a:b]
                                             for k, v in initial.items()}
        pose, last = _pose_block(model, sub, init, weights, tasks, iterations, last)
        parts.append(pose)
        yield Progress(b / n, f"inverse kinematics: {b} of {n} frames")
    first = parts[0]
    cat = np.concatenate
    bodies = {b: BodyPose(b, cat([p.bodies[b].rotation for p in parts]),
                          cat([p.bodies[b].origin for p in parts]), first.bodies[b].markers,
                          cat([p.bodies[b].rms_m for p in parts])) for b in first.bodies}
    return ModelPose(first.root, {c: cat([p.coordinates[c] for p in parts])
                                  for c in first.coordinates}, first.solved, bodies,
                     first.markers, cat([p.rms_m for p in parts]),
                     cat([p.max_m for p in parts]), cat([p.errors_m for p in parts]))


def _coordinate_tasks(model: OsimModel, tasks: Mapping[str, tuple[float, float]] | None
                      ) -> dict[str, tuple[float, float]]:
    """The coordinate tasks checked: each a coordinate of a joint below the root (the
    root's own are not parameters: the root body moves freely), a weight >= 0 and a
    finite target; locked coordinates and tasks weighing 0 left out."""
    if not tasks:
        return {}
    _, order = _tree(model)
    below = {c for j in order for c in j.coordinates}
    out = {}
    for c, (w, target) in tasks.items():
        if c not in below:
            raise ParameterError("coordinate task", c, "a coordinate of a joint below the "
                                 f"root body of {model.path}")
        check_number(f"weight of coordinate task {c}", w, "a weight >= 0", low=0.0)
        check_number(f"target of coordinate task {c}", target, "a finite value (rad, m)")
        if w > 0 and not model.coordinates[c].locked:
            out[c] = (float(w), float(target))
    return out


def _pose_block(model: OsimModel, markers: Markers,
                initial: Mapping[str, np.ndarray] | None,
                weights: Mapping[str, float] | None,
                tasks: Mapping[str, tuple[float, float]], iterations: int,
                last: tuple[np.ndarray, np.ndarray, np.ndarray] | None
                ) -> tuple[ModelPose, tuple[np.ndarray, np.ndarray, np.ndarray] | None]:
    """The frames of one block; ``last``: the solution (root rotation, origin, chain
    coordinates) of the frame before the block, its first frame's warm start; returns
    the pose and the solution of its own last frame."""
    root_joint, order = _tree(model)
    root = root_joint.child.body
    n = markers.n_frames
    weights = weights or {}
    names = tuple(k for k, m in model.markers.items() if k in markers.labels
                  and weights.get(k, 1.0) > 0
                  and (m.body == root or any(j.child.body == m.body for j in order)))
    start = fit_bodies(model, markers, [root]).get(root)
    if start is None:  # too few of the root's markers among the labels: said here
        check_markers(model, markers.labels)
        raise ModelReadError(model.path, f"the root body {root} cannot be placed")
    measured = markers.positions[:, [markers.index(k) for k in names], :]
    q: dict[str, np.ndarray] = {}
    for j in order:
        for c in j.coordinates:
            v = None if initial is None else initial.get(c)
            q[c] = (np.array(v, dtype=float) if v is not None
                    else np.full(n, model.coordinates[c].default))
            q[c] = np.where(np.isfinite(q[c]), q[c], model.coordinates[c].default)
    problem = _Problem(model, order, root, names,
                       np.array([float(weights.get(k, 1.0)) for k in names]), tasks)
    solved = problem.solved
    for c, (_, target) in tasks.items():
        if c not in solved:  # it moves no marker: its task's own optimum
            q[c] = np.full(n, target)
    good = np.isfinite(start.rotation).all(axis=(1, 2))
    rot = np.ascontiguousarray(np.where(good[:, None, None], start.rotation, np.eye(3)))
    origin = np.ascontiguousarray(np.where(good[:, None], start.origin, 0.0))
    seen = np.isfinite(measured).all(axis=2)
    columns = problem.columns
    qs = np.empty((n, len(columns)))
    for i, c in enumerate(columns):
        qs[:, i] = q[c]
    resid = np.empty((n, 3 * len(names) + len(problem.tasks)))
    taken = np.empty(n, np.int64)
    solve_frames(rot, origin, qs, np.ascontiguousarray(np.where(seen[:, :, None], measured,
                                                                0.0)),
                 seen, *problem.arrays(), iterations, _TOLERANCE, last is not None,
                 *(last or (np.eye(3), np.zeros(3), np.zeros(len(columns)))), resid, taken)
    for i, c in enumerate(columns):
        q[c] = qs[:, i]
    r0 = resid[:, :3 * len(names)]  # (the markers'; then the coordinate tasks')
    placed = problem.bodies(rot, origin, q)
    dist = np.linalg.norm(r0.reshape(n, -1, 3) / problem.sqrt_weight[None, :, None],
                          axis=2)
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
    errors = np.where(seen & ~bad[:, None], dist, np.nan)
    end = (rot[-1].copy(), origin[-1].copy(), qs[-1].copy()) if n else last
    return ModelPose(root, coords, solved, bodies, names, rms, worst, errors), end
