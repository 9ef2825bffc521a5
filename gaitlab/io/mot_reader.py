"""OpenSim tables (.mot, .sto) and ground-reaction files -> arrays and force plates.

An OpenSim table is text: header lines up to ``endheader`` (a name line, then
``key=value`` lines such as ``version=1``, ``nRows=1501``, ``nColumns=19``,
``inDegrees=yes``, and free comments), one row of column labels, then one row of numbers
per sample, separated by tabs or spaces.

A ground-reaction (GRF) table holds, per force set, the force ``<id>{x,y,z}`` (N), its
point of application ``<id>{x,y,z}`` (the centre of pressure, m) and a torque about that
point (N·m), all in ground axes.  OpenSim's force is the reaction acting on the body, so
it maps to :class:`~gaitlab.capture.model.ForcePlate` as is; its torque about the COP is
the plate's ``free_moment``.
"""

from __future__ import annotations

import io
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit

from gaitlab.capture.model import ForcePlate
from gaitlab.errors import CaptureReadError
from gaitlab.io._decimals import parse_decimal_table
from gaitlab.io.trc_reader import LENGTH_UNITS, read_text

__all__ = [
    "OpenSimTable",
    "ExternalForceSpec",
    "read_opensim_table",
    "read_opensim_motion",
    "read_external_loads",
    "read_grf_file",
    "find_force_sets",
]

_AXES = ("x", "y", "z")


def _header_int(path: str | Path, header: dict[str, str], *keys: str) -> int | None:
    lowered = {k.lower(): v for k, v in header.items()}
    for key in keys:
        if key.lower() in lowered:
            text = lowered[key.lower()]
            try:
                return int(float(text))
            except ValueError:
                raise CaptureReadError(path, f"header: {key}={text!r} is not a number") from None
    return None


def _scan_rows(path: str | Path, lines: list[str], first_line: int, n_cols: int,
               columns: list[str]) -> CaptureReadError:
    """Find the first ragged or non-numeric row (slow path, only after a failure)."""
    for i, line in enumerate(lines):
        cells = line.split()
        if not cells:
            continue
        line_no = first_line + i + 1
        if len(cells) != n_cols:
            return CaptureReadError(
                path, f"line {line_no}: expected {n_cols} columns, found {len(cells)}"
            )
        for j, cell in enumerate(cells):
            try:
                float(cell)
            except ValueError:
                return CaptureReadError(
                    path, f"line {line_no}, column {j + 1} ({columns[j]}): {cell[:30]!r} is "
                    "not a number"
                )
    return CaptureReadError(path, "the data rows cannot be read as numbers")


def read_opensim_table(path: str | Path) -> tuple[list[str], np.ndarray, dict[str, str]]:
    """Read an OpenSim .mot/.sto table.

    Returns ``(columns, data, header)``: the column labels, a float array
    ``(n_rows, n_columns)`` in the file's own units, and the header's ``key=value``
    pairs as strings (the first line, when it is not a pair, is under ``"name"``; free
    comment lines under ``"comments"``, joined by newlines).  ``nRows``/``nColumns`` (or
    the old ``datarows``/``datacolumns``), when given, are checked against what is read.
    """
    text, _ = read_text(path, digest=False)  # (the hash is not recorded)
    # The header and the label line are split off line by line; the data rows stay one
    # block (splitting a long capture's 360,000 rows into lines and joining them again
    # took ~0.3 s).  ``lines`` holds the lines up to the labels; ``starts[i]`` is the
    # offset of line i in ``text``.
    lines: list[str] = []
    starts: list[int] = []
    end = label_idx = None
    pos = 0
    while pos <= len(text):
        nl = text.find("\n", pos)
        stop = len(text) if nl < 0 else nl
        lines.append(text[pos:stop])
        starts.append(pos)
        i = len(lines) - 1
        if end is None and lines[i].strip().lower() == "endheader":
            end = i
        elif end is not None and lines[i].strip():
            label_idx = i
            break
        if nl < 0:
            break
        pos = nl + 1
    if end is None:
        raise CaptureReadError(path, "no 'endheader' line: not an OpenSim .mot/.sto table")
    header: dict[str, str] = {}
    comments = []
    for i, line in enumerate(lines[:end]):
        s = line.strip()
        if not s:
            continue
        if "=" in s:
            key, value = s.split("=", 1)
            header[key.strip()] = value.strip()
        elif i == 0:
            header["name"] = s
        else:
            comments.append(s)
    if comments:
        header["comments"] = "\n".join(comments)

    if label_idx is None:
        raise CaptureReadError(path, f"line {end + 2}: no column labels after 'endheader'")
    label_line = lines[label_idx].rstrip("\r")
    cells = label_line.split("\t") if "\t" in label_line else label_line.split()
    columns = [c.strip() for c in cells]
    while columns and not columns[-1]:
        columns.pop()
    if any(not c for c in columns):
        raise CaptureReadError(path, f"line {label_idx + 1}: a column label is empty")
    if len(set(columns)) != len(columns):
        dup = sorted({c for c in columns if columns.count(c) > 1})
        raise CaptureReadError(path, f"line {label_idx + 1}: repeated column labels {dup}")

    n_cols_hdr = _header_int(path, header, "nColumns", "datacolumns")
    if n_cols_hdr is not None and n_cols_hdr != len(columns):
        raise CaptureReadError(
            path, f"the header says nColumns={n_cols_hdr} but line {label_idx + 1} has "
            f"{len(columns)} column labels"
        )

    # the rows: what follows the label line ("\n".join of the lines after it)
    nl = text.find("\n", starts[label_idx])
    body = "" if nl < 0 else text[nl + 1:]
    if _NON_SPACE.search(body) is None:
        data = np.empty((0, len(columns)))
    else:
        try:
            data = parse_decimal_table(body, len(columns))
            if data is None:  # not plain decimals: numpy's parser (and its errors)
                data = np.loadtxt(io.StringIO(body), dtype=float, ndmin=2, comments=None)
        except ValueError:
            raise _scan_rows(path, body.split("\n"), label_idx + 1, len(columns), columns) from None
        if data.shape[1] != len(columns):
            raise _scan_rows(path, body.split("\n"), label_idx + 1, len(columns), columns)
    n_rows_hdr = _header_int(path, header, "nRows", "datarows")
    if n_rows_hdr is not None and n_rows_hdr != data.shape[0]:
        raise CaptureReadError(
            path, f"the header says nRows={n_rows_hdr} but {data.shape[0]} data rows were "
            "found" + (" (truncated file?)" if data.shape[0] < n_rows_hdr else "")
        )
    return columns, data, header


_NON_SPACE = re.compile(r"\S")


@dataclass(frozen=True, eq=False)
class OpenSimTable:
    """An OpenSim table (motion, generalized forces...), columns by name.

    data: ``(n_rows, n_columns)`` in the file's units (angles in degrees when
    ``in_degrees``; translations m; forces N; moments N·m).
    """

    path: str
    columns: tuple[str, ...]
    data: np.ndarray
    header: dict[str, str] = field(default_factory=dict)

    @property
    def in_degrees(self) -> bool | None:
        """The header's ``inDegrees`` (None when it does not say)."""
        value = {k.lower(): v for k, v in self.header.items()}.get("indegrees")
        return None if value is None else value.strip().lower() in ("yes", "true", "1")

    @property
    def time(self) -> np.ndarray:
        """The ``time`` column, s."""
        return self["time"]

    @property
    def n_rows(self) -> int:
        return self.data.shape[0]

    def __contains__(self, name: object) -> bool:
        return name in self.columns

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.data[:, self.columns.index(name)]
        except ValueError:
            lowered = [c.lower() for c in self.columns]
            if name.lower() in lowered:
                return self.data[:, lowered.index(name.lower())]
            raise KeyError(f"{self.path}: no column {name!r}") from None


def read_opensim_motion(path: str | Path) -> OpenSimTable:
    """Read any OpenSim table (IK ``.mot``, ID ``.sto``...) as an :class:`OpenSimTable`."""
    columns, data, header = read_opensim_table(path)
    return OpenSimTable(str(path), tuple(columns), data, header)


@dataclass(frozen=True)
class ExternalForceSpec:
    """Where one force set's columns are: ``<force_id>x`` ... (an OpenSim ExternalForce).

    torque_id may be None (no torque columns: zero free moment).
    """

    name: str
    force_id: str
    point_id: str
    torque_id: str | None
    foot: str | None = None
    body: str | None = None


def _foot_from_tokens(*texts: str | None) -> str | None:
    """'right'/'left' from name tokens (``calcn_r``, ``ground_force_l``, ``right``...)."""
    for text in texts:
        if not text:
            continue
        tokens = set(re.split(r"[^a-z0-9]+", text.lower())) - {""}
        right = bool(tokens & {"r", "right", "rfoot", "rightfoot"})
        left = bool(tokens & {"l", "left", "lfoot", "leftfoot"})
        if right != left:
            return "right" if right else "left"
    return None


def read_external_loads(xml_path: str | Path) -> tuple[ExternalForceSpec, ...]:
    """Parse an OpenSim ExternalLoads XML: one spec per enabled ExternalForce.

    The foot comes from ``applied_to_body`` (``calcn_r`` -> right, ``calcn_l`` -> left)
    or, failing that, from the force's name.  Forces or points expressed in a body other
    than ground are refused: turning them into lab axes needs the model's motion.
    """
    try:
        root = ET.parse(xml_path).getroot()
    except FileNotFoundError:
        raise CaptureReadError(xml_path, "cannot open the file") from None
    except ET.ParseError as exc:
        raise CaptureReadError(xml_path, f"not valid XML ({exc})") from None
    specs = []
    for elem in root.iter("ExternalForce"):
        def text(tag: str, elem: ET.Element = elem) -> str | None:
            child = elem.find(tag)
            value = None if child is None or child.text is None else child.text.strip()
            return value or None

        name = elem.get("name") or f"force{len(specs) + 1}"
        if (text("isDisabled") or "false").lower() in ("true", "1"):
            continue
        for tag in ("force_expressed_in_body", "point_expressed_in_body"):
            body = text(tag)
            if body is not None and body.lower() != "ground":
                raise CaptureReadError(
                    xml_path, f"ExternalForce {name!r}: {tag} is {body!r}; only forces "
                    "expressed in ground can be read"
                )
        force_id, point_id = text("force_identifier"), text("point_identifier")
        if force_id is None or point_id is None:
            raise CaptureReadError(
                xml_path, f"ExternalForce {name!r} lacks a force_identifier or point_identifier"
            )
        body = text("applied_to_body")
        specs.append(ExternalForceSpec(
            name=name, force_id=force_id, point_id=point_id,
            torque_id=text("torque_identifier"), foot=_foot_from_tokens(body, name), body=body,
        ))
    if not specs:
        raise CaptureReadError(xml_path, "no enabled ExternalForce in the file")
    return tuple(specs)


def _triplet(columns: list[str], stem: str) -> list[int] | None:
    """Indices of ``stem+x``, ``stem+y``, ``stem+z`` (exact, else case-insensitive)."""
    exact = {c: i for i, c in enumerate(columns)}
    idx = [exact.get(stem + a) for a in _AXES]
    if all(i is not None for i in idx):
        return idx  # type: ignore[return-value]
    lowered = {c.lower(): i for i, c in enumerate(columns)}
    idx = [lowered.get((stem + a).lower()) for a in _AXES]
    return idx if all(i is not None for i in idx) else None  # type: ignore[return-value]


def find_force_sets(columns: list[str]) -> tuple[ExternalForceSpec, ...]:
    """Recognise the force sets of a GRF table from its column names.

    Recognised: OpenSim's ``ground_force_v{x,y,z}`` / ``ground_force_p*`` /
    ``ground_torque_*`` with numbered copies (``1_ground_force_vx``...), the per-foot
    ``ground_force_r_vx`` / ``ground_torque_r_x`` (and ``_l_``, ``r_ground_force_vx``...),
    and any ``<prefix>_v{x,y,z}`` with ``<prefix>_p*`` and ``<prefix>_torque_*`` (or
    ``<prefix>_m*`` / ``<prefix>_moment_*``).  A set without point columns is skipped.
    """
    specs = []
    used_torques: set[str] = set()
    for col in columns:
        low = col.lower()
        if not low.endswith("_vx"):
            continue
        stem = col[:-1]  # e.g. "ground_force_v"
        if _triplet(columns, stem) is None:
            continue
        base = stem[:-2]  # e.g. "ground_force", "1_ground_force", "ground_force_r"
        point = base + "_p"
        if _triplet(columns, point) is None:
            continue
        torque_candidates = []
        if "force" in base.lower():
            i = base.lower().index("force")
            torque_candidates.append(base[:i] + "torque" + base[i + 5:] + "_")
        torque_candidates += [base + "_torque_", base + "_m", base + "_moment_"]
        torque = next(
            (t for t in torque_candidates
             if t.lower() not in used_torques and _triplet(columns, t) is not None), None
        )
        if torque is not None:
            used_torques.add(torque.lower())
        specs.append(ExternalForceSpec(
            name=base, force_id=stem, point_id=point, torque_id=torque,
            foot=_foot_from_tokens(base),
        ))
    return tuple(specs)


def _sample_rate(path: str | Path, time: np.ndarray) -> float:
    """Uniform sample rate from a time column, Hz (times may be rounded, e.g. 0.0017)."""
    if time.size < 2:
        raise CaptureReadError(path, "fewer than 2 samples: no sample rate")
    # compiled: np.isfinite(time).all(), steps = np.diff(time), the first step <= 0,
    # dt = (time[-1] - time[0]) / (n - 1) and np.max(np.abs(steps - dt)) > 0.5 dt
    problem, i, dt = _time_steps(np.ascontiguousarray(time, dtype=float))
    if problem == 1:
        raise CaptureReadError(path, "the time column holds non-numbers")
    if problem == 2:
        raise CaptureReadError(path, f"time does not increase at sample {i + 2} (t={time[i + 1]})")
    if problem == 3:
        raise CaptureReadError(path, "the time column is not uniformly sampled")
    rate = 1.0 / dt
    snapped = round(rate)
    return float(snapped) if snapped and abs(rate - snapped) < 1e-3 * rate else float(rate)


def _length_scale(path: str | Path, header: dict[str, str]) -> float:
    lowered = {k.lower(): v for k, v in header.items()}
    units = lowered.get("units") or lowered.get("lengthunits")
    if units is None:
        return 1.0  # OpenSim writes metres
    unit = units.strip().lower()
    if unit not in LENGTH_UNITS:
        raise CaptureReadError(path, f"header: units={units!r} is not a length unit")
    return LENGTH_UNITS[unit]


def read_grf_file(
    path: str | Path,
    external_loads: str | Path | None = None,
    threshold_n: float = 20.0,
) -> tuple[ForcePlate, ...]:
    """Read a ground-reaction .mot/.sto into one virtual ForcePlate per force set.

    ``external_loads`` (an OpenSim ExternalLoads XML) names the sets and the foot each
    acts on; without it the sets come from the column names
    (:func:`find_force_sets`), and the foot from ``_r``/``_l`` tokens when present.
    Force N (reaction on the body), COP m, free moment N·m (the torque about the COP).
    OpenSim writes metres; a ``units=mm`` (or ``cm``) header line scales the COP, and the
    torque, taken then as N·mm, by the same factor.  A COP beyond 20 m is refused as
    undeclared millimetres.  COP is NaN where the force magnitude is below
    ``threshold_n``; the force and torque are kept as the file gives them.
    """
    columns, data, header = read_opensim_table(path)
    lowered = [c.lower() for c in columns]
    if "time" not in lowered:
        raise CaptureReadError(path, "no 'time' column")
    time = data[:, lowered.index("time")]
    rate = _sample_rate(path, time)
    specs = read_external_loads(external_loads) if external_loads else find_force_sets(columns)
    if not specs:
        raise CaptureReadError(
            path, "no force set recognised in the column names (expected e.g. "
            "ground_force_vx/vy/vz with ground_force_px/py/pz)"
        )
    scale = _length_scale(path, header)
    plates = []
    for spec in specs:
        blame = external_loads or path
        f_idx = _triplet(columns, spec.force_id)
        p_idx = _triplet(columns, spec.point_id)
        for ident, idx in ((spec.force_id, f_idx), (spec.point_id, p_idx)):
            if idx is None:
                raise CaptureReadError(
                    blame, f"force {spec.name!r}: no columns {ident}x, {ident}y, {ident}z in "
                    f"{Path(path).name}"
                )
        t_idx = _triplet(columns, spec.torque_id) if spec.torque_id else None
        if spec.torque_id and t_idx is None:
            raise CaptureReadError(
                blame, f"force {spec.name!r}: no columns {spec.torque_id}x/y/z in "
                f"{Path(path).name}"
            )
        # compiled: data[:, f_idx].copy(), data[:, p_idx] * scale, data[:, t_idx] * scale
        # (numpy's gather of three strided columns cost ~20 us an array)
        force = _columns(data, np.asarray(f_idx, dtype=np.int64))
        cop = _scaled_columns(data, np.asarray(p_idx, dtype=np.int64), float(scale))
        torque = (_scaled_columns(data, np.asarray(t_idx, dtype=np.int64), float(scale))
                  if t_idx is not None else np.zeros_like(force))
        # compiled: cop[~(np.linalg.norm(force, axis=1) >= threshold_n)] = nan, and
        # np.nanmax(np.abs(cop)) over the loaded rows (NaN when none is finite)
        far = _unload_cop(force, cop, float(threshold_n))
        if far > 20.0:
            raise CaptureReadError(
                path, f"force {spec.name!r}: centre of pressure up to "
                f"{far:.0f} m from the origin; the file is probably "
                "in millimetres without saying so (add units=mm to its header)"
            )
        plates.append(ForcePlate(
            name=spec.name, plate_type=0, force=force, free_moment=torque, cop=cop,
            rate_hz=rate, start_time_s=float(time[0]), foot=spec.foot, threshold_n=threshold_n,
        ))
    return tuple(plates)



@njit(cache=True, error_model="numpy")
def _columns(data, idx):  # pragma: no cover - compiled
    """``data[:, idx].copy()`` of a 2-D float table: a new C-ordered ``(n, len(idx))``
    array."""
    n = data.shape[0]
    out = np.empty((n, idx.size))
    for t in range(n):
        for i in range(idx.size):
            out[t, i] = data[t, idx[i]]
    return out


@njit(cache=True, error_model="numpy")
def _scaled_columns(data, idx, scale):  # pragma: no cover - compiled
    """``data[:, idx] * scale`` of a 2-D float table: the same products, laid out as
    numpy lays out that product (column after column: Fortran order, which later
    reductions over the samples see), ``(n, len(idx))``."""
    n = data.shape[0]
    out = np.empty((idx.size, n))
    for i in range(idx.size):
        for t in range(n):
            out[i, t] = data[t, idx[i]] * scale
    return out.T


@njit(cache=True, error_model="numpy")
def _time_steps(time):  # pragma: no cover - compiled
    """``_sample_rate``'s checks of a time column ``(n,)``, n >= 2: (0, 0, dt) when it is
    uniform, dt = ``(time[-1] - time[0]) / (n - 1)``, s; (1, 0, nan) when a time is not
    finite; (2, i, nan) when step i (``time[i + 1] - time[i]``) is not positive, the
    first such; (3, 0, dt) when a step is further than dt / 2 from dt."""
    n = time.size
    for t in range(n):
        if not np.isfinite(time[t]):
            return 1, 0, np.nan
    for t in range(n - 1):
        if time[t + 1] - time[t] <= 0:
            return 2, t, np.nan
    dt = (time[n - 1] - time[0]) / (n - 1)
    for t in range(n - 1):
        if np.abs((time[t + 1] - time[t]) - dt) > 0.5 * dt:
            return 3, 0, dt
    return 0, 0, dt


@njit(cache=True, error_model="numpy")
def _unload_cop(force, cop, threshold):  # pragma: no cover - compiled
    """In place: the rows of ``cop`` whose force norm (numpy's: the squares added in
    order) is not at least ``threshold`` become NaN; returns the largest ``|cop|`` of
    the other rows (NaN when they hold no finite value)."""
    far = np.nan
    for t in range(force.shape[0]):
        a, b, c = force[t, 0], force[t, 1], force[t, 2]
        if not (np.sqrt(a * a + b * b + c * c) >= threshold):
            cop[t, 0] = np.nan
            cop[t, 1] = np.nan
            cop[t, 2] = np.nan
            continue
        for i in range(3):
            v = abs(cop[t, i])
            if not np.isnan(v) and (np.isnan(far) or v > far):
                far = v
    return far
