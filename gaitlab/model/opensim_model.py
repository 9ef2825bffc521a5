"""A reader of OpenSim 4 model files (``.osim``), without OpenSim.

What gaitlab needs of a scaled model to take its joint definitions: the bodies (mass,
centre of mass, inertia), the markers (parent body, location) and the joints -- their
parent and child frames (a body, or a ``PhysicalOffsetFrame`` fixed on one) and, for a
``CustomJoint``, its ``SpatialTransform``: three rotation axes then three translation
axes, each a function of the joint's coordinates.  Everything is in the model's SI
units (m, kg, radians) and body axes (OpenSim's: x forwards, y up, z to the right, for
both sides); nothing is converted.

Functions read: ``Constant``, ``LinearFunction`` (``coefficients = slope, intercept``),
``SimmSpline`` and ``MultiplierFunction`` (a scale times another function).  OpenSim's
SimmSpline is *not* a natural spline: it is Forsythe, Malcolm & Moler's interpolating
cubic (Computer Methods for Mathematical Computations, 1977, routine SPLINE), whose end
conditions match the third derivative of the cubic through the four end points (with
three points: equal second derivatives over the two intervals; two points: a line),
and it extrapolates with its end intervals' cubics.  Any other function type is refused
with the file and the joint named (:class:`gaitlab.errors.ModelReadError`).

Only the OpenSim 4 layout (a ``JointSet`` of joints with sockets) is read; a 3.x file
(joints nested in their bodies, ``location_in_parent``) is refused as such.
"""

from __future__ import annotations

import functools
import hashlib
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gaitlab.errors import ModelReadError

__all__ = [
    "OsimBody",
    "OsimMarker",
    "OsimFrame",
    "OsimCoordinate",
    "Constant",
    "LinearFunction",
    "SimmSpline",
    "MultiplierFunction",
    "TransformAxis",
    "OsimJoint",
    "OsimModel",
    "read_osim",
    "frame_rotation",
    "axis_rotation",
]

GROUND = "ground"
# Two abscissae this close are the same point (OpenSim's EQUAL_WITHIN_ERROR).
_ROUNDOFF = 2e-13


# --------------------------------------------------------------------------- functions
@dataclass(frozen=True)
class Constant:
    """``f(q) = value``."""

    value: float

    def value_at(self, q: np.ndarray) -> np.ndarray:
        return np.full(np.shape(q), self.value, dtype=float)

    def derivative(self, q: np.ndarray) -> np.ndarray:
        return np.zeros(np.shape(q), dtype=float)


@dataclass(frozen=True)
class LinearFunction:
    """``f(q) = slope * q + intercept`` (OpenSim's ``coefficients``: slope, intercept)."""

    slope: float
    intercept: float

    def value_at(self, q: np.ndarray) -> np.ndarray:
        return self.slope * np.asarray(q, dtype=float) + self.intercept

    def derivative(self, q: np.ndarray) -> np.ndarray:
        return np.full(np.shape(q), self.slope, dtype=float)


@dataclass(frozen=True, eq=False)
class SimmSpline:
    """OpenSim's SimmSpline through the points ``(x, y)`` (see the module).

    Per interval ``k``: ``y_k + b_k dx + c_k dx^2 + d_k dx^3`` with ``dx = q - x_k``;
    below ``x_0`` the first interval's cubic, from ``x_{n-1}`` on the last point's
    (its slope and curvature, the last interval's third derivative).
    """

    x: np.ndarray
    y: np.ndarray
    b: np.ndarray = field(init=False, repr=False)
    c: np.ndarray = field(init=False, repr=False)
    d: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        b, c, d = _fmm_coefficients(np.asarray(self.x, float), np.asarray(self.y, float))
        object.__setattr__(self, "b", b)
        object.__setattr__(self, "c", c)
        object.__setattr__(self, "d", d)

    def _interval(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = np.asarray(q, dtype=float)
        x = self.x
        n = x.size
        if n < 3:
            k = np.zeros(q.shape, dtype=np.int64)
        else:
            k = np.clip(np.searchsorted(x, q, side="left") - 1, 0, n - 2)
            k = np.where((q <= x[0]) | (np.abs(q - x[0]) <= _ROUNDOFF), 0, k)
            k = np.where((q >= x[-1]) | (np.abs(q - x[-1]) <= _ROUNDOFF), n - 1, k)
        return k, q - x[k]

    def value_at(self, q: np.ndarray) -> np.ndarray:
        k, dx = self._interval(q)
        return self.y[k] + dx * (self.b[k] + dx * (self.c[k] + dx * self.d[k]))

    def derivative(self, q: np.ndarray) -> np.ndarray:
        k, dx = self._interval(q)
        return self.b[k] + dx * (2.0 * self.c[k] + 3.0 * dx * self.d[k])


def _fmm_coefficients(x: np.ndarray, y: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cubic coefficients ``b, c, d`` (per point) of Forsythe, Malcolm & Moler's
    spline through ``(x, y)``, x strictly increasing.

    With ``s_i`` a third of the second derivative at ``x_i``, the interior rows are the
    usual continuity of the slope, ``h_{i-1} s_{i-1} + 2 (h_{i-1} + h_i) s_i + h_i s_{i+1}
    = Δ_i - Δ_{i-1}`` (``Δ`` the slopes of the chords, ``h`` the intervals); the end rows
    set the spline's third derivative on the end intervals to the one of the cubic
    through the four end points (their third divided difference).  A small dense solve:
    a model's splines have a dozen points.
    """
    n = x.size
    zeros = np.zeros(n)
    if n == 2:
        slope = (y[1] - y[0]) / max(x[1] - x[0], 1e-20)
        return np.full(2, slope), zeros, zeros.copy()
    h = np.diff(x)
    chord = np.diff(y) / h
    a = np.zeros((n, n))
    rhs = np.zeros(n)
    for i in range(1, n - 1):
        a[i, i - 1], a[i, i], a[i, i + 1] = h[i - 1], 2.0 * (h[i - 1] + h[i]), h[i]
        rhs[i] = chord[i] - chord[i - 1]
    a[0, 0], a[0, 1] = -h[0], h[0]
    a[-1, -2], a[-1, -1] = h[-1], -h[-1]
    if n > 3:
        # third divided differences of the first and last four points (times 6)
        first = ((chord[2] - chord[1]) / (x[3] - x[1])
                 - (chord[1] - chord[0]) / (x[2] - x[0])) / (x[3] - x[0])
        last = ((chord[-1] - chord[-2]) / (x[-1] - x[-3])
                - (chord[-2] - chord[-3]) / (x[-2] - x[-4])) / (x[-1] - x[-4])
        rhs[0] = first * h[0] ** 2
        rhs[-1] = -last * h[-1] ** 2
    s = np.linalg.solve(a, rhs)
    b = np.empty(n)
    d = np.empty(n)
    b[:-1] = chord - h * (s[1:] + 2.0 * s[:-1])
    b[-1] = chord[-1] + h[-1] * (s[-2] + 2.0 * s[-1])
    d[:-1] = (s[1:] - s[:-1]) / h
    d[-1] = d[-2]
    return b, 3.0 * s, d


@dataclass(frozen=True)
class MultiplierFunction:
    """``f(q) = scale * function(q)`` (how OpenSim's scaling scales a joint's path)."""

    function: Constant | LinearFunction | SimmSpline | MultiplierFunction
    scale: float

    def value_at(self, q: np.ndarray) -> np.ndarray:
        return self.scale * self.function.value_at(q)

    def derivative(self, q: np.ndarray) -> np.ndarray:
        return self.scale * self.function.derivative(q)


Function = Constant | LinearFunction | SimmSpline | MultiplierFunction


# --------------------------------------------------------------------------- model parts
@dataclass(frozen=True)
class OsimBody:
    """A body: mass (kg), centre of mass (m, body axes), inertia about the centre of
    mass ``Ixx Iyy Izz Ixy Ixz Iyz`` (kg·m²)."""

    name: str
    mass_kg: float
    com: np.ndarray
    inertia: np.ndarray


@dataclass(frozen=True)
class OsimMarker:
    """A marker fixed on ``body`` at ``location`` (m, body axes)."""

    name: str
    body: str
    location: np.ndarray


@dataclass(frozen=True)
class OsimFrame:
    """A frame fixed on ``body``: origin ``translation`` (m, body axes), axes turned by
    ``orientation`` (rad, body-fixed x-y-z).  A body's own frame has zero offsets."""

    name: str
    body: str
    translation: np.ndarray
    orientation: np.ndarray

    @functools.cached_property
    def rotation(self) -> np.ndarray:
        """The frame's axes in its body's axes ``(3, 3)`` (columns x, y, z)."""
        return frame_rotation(self.orientation)


def frame_rotation(xyz: np.ndarray) -> np.ndarray:
    """The rotation of a body-fixed x-y-z sequence of angles ``(3,)`` rad, ``(3, 3)``."""
    out = np.eye(3)
    for axis, angle in zip(np.eye(3), xyz, strict=True):
        out = out @ axis_rotation(axis, float(angle))
    return out


def axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by ``angle`` (rad) about the unit ``axis`` (Rodrigues), ``(3, 3)``."""
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return c * np.eye(3) + s * k + (1.0 - c) * np.outer(axis, axis)


@dataclass(frozen=True)
class OsimCoordinate:
    """A joint coordinate: its default value (rad, or m for a translation), whether the
    model locks it there, and its range ``(low, high)``."""

    name: str
    joint: str
    default: float
    locked: bool
    range: tuple[float, float]


@dataclass(frozen=True)
class TransformAxis:
    """One axis of a CustomJoint's SpatialTransform.

    kind: ``"rotation"`` (the child turns about ``axis`` by ``function(q)`` rad) or
    ``"translation"`` (the child's origin moves along ``axis`` by ``function(q)`` m).
    axis: unit vector; rotation axes are body-fixed (each one in the frame turned by
    the rotations before it), translation axes in the parent frame.  coordinates: the
    coordinates the function depends on (none for a constant, at most one here).
    """

    name: str
    kind: str
    axis: np.ndarray
    coordinates: tuple[str, ...]
    function: Function

    @functools.cached_property
    def constant(self) -> float | None:
        """The axis' value when it depends on no coordinate (rad or m), else None."""
        if self.coordinates:
            return None
        return float(self.function.value_at(np.zeros(1))[0])


@dataclass(frozen=True)
class OsimJoint:
    """A joint between ``parent`` and ``child`` frames; its six transform axes (three
    rotations then three translations) in ``axes`` -- a CustomJoint's own, a PinJoint's
    turn about z and a WeldJoint's nothing written the same way; a FreeJoint root has
    none (its child is placed freely)."""

    name: str
    kind: str
    parent: OsimFrame
    child: OsimFrame
    coordinates: tuple[str, ...]
    axes: tuple[TransformAxis, ...] = ()


@dataclass(frozen=True, eq=False)
class OsimModel:
    """An OpenSim model as read from ``path`` (see the module); sha256: the hash of the
    file's bytes (what a stored analysis made with it is keyed by)."""

    path: str
    name: str
    bodies: dict[str, OsimBody]
    markers: dict[str, OsimMarker]
    joints: dict[str, OsimJoint]
    coordinates: dict[str, OsimCoordinate] = field(default_factory=dict)
    sha256: str = ""

    @property
    def total_mass_kg(self) -> float:
        return float(sum(b.mass_kg for b in self.bodies.values()))

    def body_markers(self, body: str) -> dict[str, np.ndarray]:
        """The markers fixed on ``body``: name -> location (m, body axes)."""
        return {m.name: m.location for m in self.markers.values() if m.body == body}

    def joint(self, name: str) -> OsimJoint:
        try:
            return self.joints[name]
        except KeyError:
            raise ModelReadError(self.path, f"the model has no joint {name!r} (it has "
                                 f"{', '.join(self.joints) or 'none'})") from None


# --------------------------------------------------------------------------- reading
class _Reader:
    def __init__(self, path: Path):
        self.path = path

    def fail(self, problem: str) -> ModelReadError:
        return ModelReadError(self.path, problem)

    def text(self, elem: ET.Element, tag: str, where: str) -> str:
        child = elem.find(tag)
        if child is None or child.text is None:
            raise self.fail(f"{where}: no <{tag}>")
        return child.text.strip()

    def numbers(self, elem: ET.Element, tag: str, where: str, count: int | None = None
                ) -> np.ndarray:
        raw = self.text(elem, tag, where)
        try:
            values = np.array([float(v) for v in raw.split()], dtype=float)
        except ValueError:
            raise self.fail(f"{where}: <{tag}> is not a list of numbers: {raw!r}") from None
        if count is not None and values.size != count:
            raise self.fail(f"{where}: <{tag}> has {values.size} numbers, "
                            f"{count} expected: {raw!r}")
        if not np.isfinite(values).all():
            raise self.fail(f"{where}: <{tag}> has a non-finite number: {raw!r}")
        return values

    def function(self, elem: ET.Element, where: str) -> Function:
        tag = elem.tag
        if tag == "Constant":
            return Constant(float(self.numbers(elem, "value", where, 1)[0]))
        if tag == "LinearFunction":
            slope, intercept = self.numbers(elem, "coefficients", where, 2)
            return LinearFunction(float(slope), float(intercept))
        if tag == "SimmSpline":
            x = self.numbers(elem, "x", where)
            y = self.numbers(elem, "y", where)
            if x.size != y.size or x.size < 2:
                raise self.fail(f"{where}: SimmSpline needs as many x as y values, at "
                                f"least two (got {x.size} and {y.size})")
            if not np.all(np.diff(x) > 0):
                raise self.fail(f"{where}: SimmSpline x values are not increasing")
            return SimmSpline(x, y)
        if tag == "MultiplierFunction":
            holder = elem.find("function")
            inner = list(holder) if holder is not None else []
            if len(inner) != 1:
                raise self.fail(f"{where}: MultiplierFunction without one <function>")
            return MultiplierFunction(self.function(inner[0], where),
                                      float(self.numbers(elem, "scale", where, 1)[0]))
        raise self.fail(f"{where}: unsupported function type {tag} (gaitlab reads "
                        "Constant, LinearFunction, SimmSpline and MultiplierFunction)")

    def read(self) -> OsimModel:
        try:
            data = self.path.read_bytes()
        except OSError as exc:
            raise self.fail(f"cannot be read ({exc.strerror or exc})") from None
        try:
            root = ET.fromstring(data)
        except ET.ParseError as exc:
            raise self.fail(f"not well-formed XML ({exc})") from None
        model = root.find("Model")
        if root.tag != "OpenSimDocument" or model is None:
            raise self.fail("not an OpenSim model (no <OpenSimDocument><Model>)")
        bodies = self.bodies(model)
        markers = self.markers(model, bodies)
        coords: dict[str, OsimCoordinate] = {}
        joints = self.joints(model, bodies, coords)
        return OsimModel(str(self.path), model.get("name") or self.path.stem, bodies,
                         markers, joints, coords, hashlib.sha256(data).hexdigest())

    def bodies(self, model: ET.Element) -> dict[str, OsimBody]:
        out: dict[str, OsimBody] = {}
        bodyset = model.find("BodySet/objects")
        if bodyset is None:
            raise self.fail("the model has no <BodySet>")
        for b in bodyset.findall("Body"):
            name = b.get("name")
            where = f"body {name}"
            out[name] = OsimBody(name, float(self.numbers(b, "mass", where, 1)[0]),
                                 self.numbers(b, "mass_center", where, 3),
                                 self.numbers(b, "inertia", where, 6))
        if not out:
            raise self.fail("the model's <BodySet> has no bodies")
        return out

    def body_of(self, socket: str, bodies: dict[str, OsimBody], where: str) -> str:
        """The body a socket path (``/bodyset/femur_r``, ``../pelvis``, ``ground``) names."""
        name = socket.rstrip("/").rsplit("/", 1)[-1]
        if name == GROUND or name in bodies:
            return name
        raise self.fail(f"{where}: no body {socket!r} in the model")

    def markers(self, model: ET.Element, bodies: dict[str, OsimBody]
                ) -> dict[str, OsimMarker]:
        out: dict[str, OsimMarker] = {}
        for m in model.iterfind("MarkerSet/objects/Marker"):
            name = m.get("name")
            where = f"marker {name}"
            body = self.body_of(self.text(m, "socket_parent_frame", where), bodies, where)
            out[name] = OsimMarker(name, body, self.numbers(m, "location", where, 3))
        return out

    def joints(self, model: ET.Element, bodies: dict[str, OsimBody],
               coords: dict[str, OsimCoordinate]) -> dict[str, OsimJoint]:
        jointset = model.find("JointSet/objects")
        if jointset is None:
            if any(b.find("Joint") is not None for b in model.iter("Body")):
                raise self.fail("an OpenSim 3 model (joints inside bodies): open and save "
                                "it in OpenSim 4 first")
            raise self.fail("the model has no <JointSet>")
        out: dict[str, OsimJoint] = {}
        for j in jointset:
            if not isinstance(j.tag, str):
                continue  # a comment
            out[j.get("name")] = self.joint(j, bodies, coords)
        children = [j.child.body for j in out.values()]
        for body in set(children):
            if children.count(body) > 1:
                raise self.fail(f"body {body} is the child of several joints (closed "
                                "loops are not supported)")
        return out

    def frame(self, joint: ET.Element, socket: str, bodies: dict[str, OsimBody],
              where: str) -> OsimFrame:
        name = socket.rstrip("/").rsplit("/", 1)[-1]
        for f in joint.iterfind("frames/PhysicalOffsetFrame"):
            if f.get("name") == name:
                fw = f"{where}, frame {name}"
                body = self.body_of(self.text(f, "socket_parent", fw), bodies, fw)
                return OsimFrame(name, body, self.numbers(f, "translation", fw, 3),
                                 self.numbers(f, "orientation", fw, 3))
        body = self.body_of(socket, bodies, where)
        return OsimFrame(body, body, np.zeros(3), np.zeros(3))

    def coordinate(self, c: ET.Element, joint: str) -> OsimCoordinate:
        name = c.get("name")
        where = f"joint {joint}, coordinate {name}"
        default = c.find("default_value")
        low_high = (self.numbers(c, "range", where, 2) if c.find("range") is not None
                    else np.array([-np.inf, np.inf]))
        locked = (c.findtext("locked") or "false").strip().lower() == "true"
        value = 0.0 if default is None else float(self.numbers(c, "default_value", where,
                                                               1)[0])
        return OsimCoordinate(name, joint, value, locked,
                              (float(low_high[0]), float(low_high[1])))

    def joint(self, j: ET.Element, bodies: dict[str, OsimBody],
              known: dict[str, OsimCoordinate]) -> OsimJoint:
        name = j.get("name")
        where = f"joint {name}"
        parent = self.frame(j, self.text(j, "socket_parent_frame", where), bodies, where)
        child = self.frame(j, self.text(j, "socket_child_frame", where), bodies, where)
        if child.body == GROUND:
            raise self.fail(f"{where}: the ground cannot be a joint's child")
        coords = tuple(c.get("name") for c in j.iterfind("coordinates/Coordinate"))
        for c in j.iterfind("coordinates/Coordinate"):
            if c.get("name") in known:
                raise self.fail(f"{where}: coordinate {c.get('name')} is defined twice")
            known[c.get("name")] = self.coordinate(c, name)
        axes: list[TransformAxis] = []
        if j.tag in ("WeldJoint", "PinJoint"):
            if len(coords) != (j.tag == "PinJoint"):
                raise self.fail(f"{where}: a {j.tag} with {len(coords)} coordinates")
            # As a CustomJoint: a pin turns about its frames' z axis, a weld not at all.
            rot = [(np.array([0.0, 0.0, 1.0]), coords)] + [
                (e, ()) for e in (np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))]
            if j.tag == "WeldJoint":
                rot[0] = (rot[0][0], ())
            for k, (axis, used) in enumerate(rot):
                axes.append(TransformAxis(f"rotation{k + 1}", "rotation", axis, used,
                                          LinearFunction(1.0, 0.0) if used else Constant(0.0)))
            for k, axis in enumerate(np.eye(3)):
                axes.append(TransformAxis(f"translation{k + 1}", "translation", axis, (),
                                          Constant(0.0)))
        elif j.tag == "FreeJoint" and parent.body == GROUND:
            pass  # a free root: its body is placed by the markers, not by coordinates
        elif j.tag != "CustomJoint":
            raise self.fail(f"{where}: unsupported joint type {j.tag} (gaitlab reads "
                            "CustomJoint, PinJoint, WeldJoint and a FreeJoint root)")
        else:
            transform = j.find("SpatialTransform")
            if transform is None:
                raise self.fail(f"{where}: CustomJoint without a <SpatialTransform>")
            for ta in transform.findall("TransformAxis"):
                axes.append(self.transform_axis(ta, coords, where))
            if [a.kind for a in axes] != ["rotation"] * 3 + ["translation"] * 3:
                raise self.fail(f"{where}: its SpatialTransform must list rotation1-3 "
                                "then translation1-3")
        return OsimJoint(name, j.tag, parent, child, coords, tuple(axes))

    def transform_axis(self, ta: ET.Element, coords: tuple[str, ...], where: str
                       ) -> TransformAxis:
        name = ta.get("name") or ""
        aw = f"{where}, {name}"
        kind = "rotation" if name.startswith("rotation") else (
            "translation" if name.startswith("translation") else None)
        if kind is None:
            raise self.fail(f"{aw}: a TransformAxis must be rotation1-3 or translation1-3")
        axis = self.numbers(ta, "axis", aw, 3)
        norm = float(np.linalg.norm(axis))
        if norm < 1e-9:
            raise self.fail(f"{aw}: its axis is zero")
        holder = ta.find("coordinates")
        used = tuple((holder.text or "").split()) if holder is not None else ()
        for c in used:
            if c not in coords:
                raise self.fail(f"{aw}: coordinate {c!r} is not one of the joint's "
                                f"({', '.join(coords) or 'none'})")
        if len(used) > 1:
            raise self.fail(f"{aw}: functions of several coordinates are not supported")
        funcs = [e for e in ta if isinstance(e.tag, str)
                 and e.tag not in ("coordinates", "axis")]
        if len(funcs) != 1:
            raise self.fail(f"{aw}: expected one function, found {len(funcs)}")
        return TransformAxis(name, kind, axis / norm, used, self.function(funcs[0], aw))


@functools.lru_cache(maxsize=8)
def _read_cached(path: str, mtime_ns: int, size: int) -> OsimModel:
    return _Reader(Path(path)).read()


def read_osim(path: str | Path) -> OsimModel:
    """The OpenSim model in ``path`` (see the module); a file that cannot be used is a
    :class:`ModelReadError` naming it and the problem.  Read once per file version."""
    p = Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        raise ModelReadError(p, f"cannot be read ({exc.strerror or exc})") from None
    return _read_cached(str(p), st.st_mtime_ns, st.st_size)
