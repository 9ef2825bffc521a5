"""OpenSim inverse-kinematics task sets: the weights of the markers and coordinates.

OpenSim's InverseKinematicsTool weighs each marker's squared distance, and may pull
coordinates towards target values, by an IK task set -- not the model's: a setup file
(``<InverseKinematicsTool>`` holding an ``<IKTaskSet>``, or naming one by its ``file``
attribute) or a task-set file alone (``<IKTaskSet>``)::

    <IKMarkerTask name="R.ASIS"> <apply>true</apply> <weight>10</weight> </IKMarkerTask>
    <IKCoordinateTask name="subtalar_angle_r"> <apply>true</apply> <weight>1000</weight>
        <value_type>manual_value</value_type> <value>0</value> </IKCoordinateTask>

As OpenSim reads them (its InverseKinematicsTool's ``populateReferences``):

* a marker task applied weighs its marker by ``weight`` (absent: 0, OpenSim's default);
  a marker task not applied, or weighing 0, leaves its marker out; the model's markers
  the set does not name weigh 1 (OpenSim's default marker weight);
* a coordinate task applied adds ``weight * (q - target)^2`` to the cost: ``target``
  the coordinate's default value (``value_type`` ``default_value``) or ``value``
  (``manual_value``, in the coordinate's own units as OpenSim uses it: rad, m);
  ``from_file`` (targets from a coordinates file) is refused, naming the task.

:func:`read_ik_tasks` reads a file; :meth:`IKTasks.check` checks it against a model
(coordinate tasks on a coordinate the model does not have, or on its root joint's --
gaitlab's IK moves the root body freely -- are refused).  Errors raise
:class:`~gaitlab.errors.ModelReadError` naming the file and the element.
"""

from __future__ import annotations

import hashlib
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gaitlab.errors import ModelReadError
from gaitlab.model.opensim_model import GROUND, OsimModel

__all__ = ["IKTasks", "CoordinateTask", "read_ik_tasks"]

_VALUE_TYPES = ("default_value", "manual_value", "from_file")


@dataclass(frozen=True)
class CoordinateTask:
    """A coordinate pulled towards ``value`` (rad, m; None: its default) by ``weight``."""

    weight: float
    value: float | None


@dataclass(frozen=True, eq=False)
class IKTasks:
    """An IK task set read from ``path`` (``sha256`` of its bytes, and of the task-set
    file a setup names).  markers: marker -> weight of the tasks applied (0: left out);
    coordinates: coordinate -> :class:`CoordinateTask` of the tasks applied."""

    path: str
    sha256: str
    markers: dict[str, float]
    coordinates: dict[str, CoordinateTask]

    def check(self, model: OsimModel) -> IKTasks:
        """Raise :class:`ModelReadError` (naming this file and the task) for a coordinate
        task ``model`` cannot honour; returns self."""
        roots = {c for j in model.joints.values() if j.parent.body == GROUND
                 for c in j.coordinates}
        for name in self.coordinates:
            if name not in model.coordinates:
                raise ModelReadError(self.path, f"IKCoordinateTask {name!r}: no such "
                                     f"coordinate in {Path(model.path).name}")
            if name in roots:
                raise ModelReadError(
                    self.path, f"IKCoordinateTask {name!r}: a coordinate of the root "
                    f"joint, which gaitlab's inverse kinematics moves freely (not by its "
                    f"coordinates); set its task's <apply> to false")
        return self

    def targets(self, model: OsimModel) -> dict[str, tuple[float, float]]:
        """coordinate -> (weight, target rad / m) of the tasks weighing anything, the
        model's locked coordinates left out (held at their values, as OpenSim's)."""
        out = {}
        for name, t in self.coordinates.items():
            coord = model.coordinates.get(name)
            if coord is None or coord.locked or t.weight == 0:
                continue
            out[name] = (t.weight, coord.default if t.value is None else t.value)
        return out

    def to_dict(self) -> dict[str, Any]:
        """What model.json and summary.json record of the task set."""
        return {"path": self.path, "sha256": self.sha256,
                "markers": dict(self.markers),
                "coordinates": {k: {"weight": t.weight, "value": t.value}
                                for k, t in self.coordinates.items()}}


def _parse(path: Path) -> tuple[ET.Element, bytes]:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ModelReadError(path, f"cannot open the file ({exc.strerror})") from None
    try:
        return ET.fromstring(data), data
    except ET.ParseError as exc:
        raise ModelReadError(path, f"not valid XML ({exc})") from None


def _text(path: Path, task: ET.Element, tag: str) -> str | None:
    child = task.find(tag)
    return None if child is None or child.text is None else child.text.strip() or None


def _number(path: Path, task: ET.Element, tag: str, default: float) -> float:
    text = _text(path, task, tag)
    if text is None:
        return default
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or (tag == "weight" and value < 0):
        raise ModelReadError(path, f"{task.tag} {task.get('name')!r}: <{tag}> {text!r} is "
                             f"not {'a weight >= 0' if tag == 'weight' else 'a number'}")
    return value


def _flag(path: Path, task: ET.Element, tag: str, default: bool) -> bool:
    text = _text(path, task, tag)
    if text is None:
        return default
    if text.lower() not in ("true", "false", "1", "0"):
        raise ModelReadError(path, f"{task.tag} {task.get('name')!r}: <{tag}> {text!r} is "
                             "not true or false")
    return text.lower() in ("true", "1")


def read_ik_tasks(path: str | Path) -> IKTasks:
    """Read an OpenSim IK setup or IK task-set file (see the module)."""
    path = Path(path)
    root, data = _parse(path)
    digest = hashlib.sha256(data)
    sets = [root] if root.tag == "IKTaskSet" else list(root.iter("IKTaskSet"))
    if not sets:
        raise ModelReadError(path, "no <IKTaskSet> (an OpenSim IK setup or IK task set "
                             "file expected)")
    taskset, where = sets[0], path
    if taskset.get("file") and taskset.find("objects") is None:
        where = (path.parent / taskset.get("file")).resolve()
        if not where.is_file():
            raise ModelReadError(path, f"<IKTaskSet file={taskset.get('file')!r}>: no such "
                                 f"file ({where})")
        other, more = _parse(where)
        digest.update(more)
        found = [other] if other.tag == "IKTaskSet" else list(other.iter("IKTaskSet"))
        if not found:
            raise ModelReadError(where, "no <IKTaskSet>")
        taskset = found[0]
    objects = taskset.find("objects")
    markers: dict[str, float] = {}
    coordinates: dict[str, CoordinateTask] = {}
    for task in (objects if objects is not None else ()):
        if not isinstance(task.tag, str):
            continue  # a comment
        name = task.get("name")
        if task.tag not in ("IKMarkerTask", "IKCoordinateTask"):
            raise ModelReadError(where, f"<{task.tag} name={name!r}> in the IKTaskSet: "
                                 "IKMarkerTask or IKCoordinateTask expected")
        if not name:
            raise ModelReadError(where, f"an {task.tag} without a name")
        applied = _flag(where, task, "apply", True)
        weight = _number(where, task, "weight", 0.0)
        if task.tag == "IKMarkerTask":
            markers[name] = weight if applied else 0.0
            continue
        kind = _text(where, task, "value_type")
        if kind is None:  # (OpenSim 2's <from_file>true</from_file>)
            kind = "from_file" if _flag(where, task, "from_file", False) else "default_value"
        if kind not in _VALUE_TYPES:
            raise ModelReadError(where, f"IKCoordinateTask {name!r}: <value_type> {kind!r}, "
                                 f"expected {', '.join(_VALUE_TYPES)}")
        if not applied:
            continue
        if kind == "from_file":
            raise ModelReadError(where, f"IKCoordinateTask {name!r}: value_type from_file "
                                 "(targets from a coordinates file) is not supported; use "
                                 "default_value or manual_value, or set <apply> to false")
        value = _number(where, task, "value", 0.0) if kind == "manual_value" else None
        coordinates[name] = CoordinateTask(weight, value)
    return IKTasks(str(path), digest.hexdigest(), markers, coordinates)
