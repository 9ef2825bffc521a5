"""The capture: what a motion-capture file holds, in SI units and frames-first arrays.

Every reader returns a :class:`Capture`; every later step (model, kinematics, dynamics)
consumes one.  Conventions, fixed here once for the whole code base:

* lengths in metres, forces in newtons, moments in newton-metres, time in seconds;
  readers convert at the boundary (C3D and TRC millimetres are divided by 1000 there);
* arrays are frames first: markers ``(n_frames, n_markers, 3)``, plate forces
  ``(n_samples, 3)``;
* coordinates are kept in the file's own lab axes ("original"), untouched; the
  :class:`LabFrame` stores the rotation to gaitlab's canonical frame (X forward, Y left,
  Z up) so either can be had at any time;
* a missing marker sample is NaN in all three coordinates;
* plate forces are the ground reaction acting **on the body** (vertical component
  positive upwards), the free moment is about the centre of pressure, acting on the body.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

__all__ = [
    "Markers",
    "Analogs",
    "ForcePlate",
    "Event",
    "CaptureMetadata",
    "LabFrame",
    "Capture",
    "AXIS_NAMES",
]

AXIS_NAMES = ("X", "Y", "Z")


def _time(n: int, rate_hz: float, start_time_s: float) -> np.ndarray:
    return start_time_s + np.arange(n, dtype=float) / rate_hz


@dataclass(frozen=True, eq=False)
class Markers:
    """Marker trajectories.

    positions: ``(n_frames, n_markers, 3)`` float, metres, original lab axes, NaN = gap.
    labels: unique labels, subject prefixes (``IS070607:``) stripped; a label repeated in
        the file keeps its first occurrence as is and the others get ``#2``, ``#3``...
    raw_labels: the labels exactly as the file spells them.
    rate_hz: frame rate; start_time_s: time of the first frame.
    """

    positions: np.ndarray
    labels: tuple[str, ...]
    raw_labels: tuple[str, ...]
    rate_hz: float
    start_time_s: float = 0.0

    def __post_init__(self) -> None:
        p = self.positions
        if p.ndim != 3 or p.shape[2] != 3:
            raise ValueError(f"marker positions must be (frames, markers, 3), got {p.shape}")
        if len(self.labels) != p.shape[1] or len(self.raw_labels) != p.shape[1]:
            raise ValueError("one label and one raw label per marker are required")
        if len(set(self.labels)) != len(self.labels):
            raise ValueError("marker labels must be unique")

    @property
    def n_frames(self) -> int:
        return self.positions.shape[0]

    @property
    def n_markers(self) -> int:
        return self.positions.shape[1]

    @property
    def time(self) -> np.ndarray:
        """Time of each frame, s, ``(n_frames,)``."""
        return _time(self.n_frames, self.rate_hz, self.start_time_s)

    def index(self, label: str) -> int:
        try:
            return self.labels.index(label)
        except ValueError:
            raise KeyError(f"no marker labelled {label!r}") from None

    def __getitem__(self, label: str) -> np.ndarray:
        """Trajectory of one marker, ``(n_frames, 3)``, metres."""
        return self.positions[:, self.index(label), :]

    def __contains__(self, label: object) -> bool:
        return label in self.labels

    def valid_fraction(self) -> np.ndarray:
        """Fraction of frames in which each marker is seen, ``(n_markers,)``."""
        if self.n_frames == 0:
            return np.zeros(self.n_markers)
        return np.mean(np.all(np.isfinite(self.positions), axis=2), axis=0)


@dataclass(frozen=True, eq=False)
class Analogs:
    """Analog channels, scaled to the units the file gives (``units``).

    values: ``(n_samples, n_channels)`` float.
    """

    values: np.ndarray
    labels: tuple[str, ...]
    units: tuple[str, ...]
    rate_hz: float
    start_time_s: float = 0.0

    @property
    def n_samples(self) -> int:
        return self.values.shape[0]

    @property
    def time(self) -> np.ndarray:
        return _time(self.n_samples, self.rate_hz, self.start_time_s)


@dataclass(frozen=True, eq=False)
class ForcePlate:
    """One force plate, or one force set of a ground-reaction file (``plate_type`` 0).

    force: ``(n_samples, 3)`` N, ground reaction on the body, lab axes (original).
    free_moment: ``(n_samples, 3)`` N·m, the moment about the centre of pressure acting on
        the body (in practice only its vertical component is non-zero).
    cop: ``(n_samples, 3)`` m, centre of pressure in lab axes; NaN where the plate is
        unloaded (vertical force below ``threshold_n``).
    corners: ``(4, 3)`` m, plate corners in lab axes (NaN for a virtual plate).
    origin: ``(3,)`` m, FORCE_PLATFORM:ORIGIN as the file gives it (the transducer origin
        relative to the plate's top-surface centre, in plate axes).
    zero_offset: ``(6,)`` the force (N) and moment (N·m) removed as the plate's zero
        offset, measured on its unloaded samples.
    foot: ``"right"``, ``"left"`` or None, when the file says which foot loads it.
    """

    name: str
    plate_type: int
    force: np.ndarray
    free_moment: np.ndarray
    cop: np.ndarray
    rate_hz: float
    start_time_s: float = 0.0
    corners: np.ndarray = field(default_factory=lambda: np.full((4, 3), np.nan))
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))
    zero_offset: np.ndarray = field(default_factory=lambda: np.zeros(6))
    foot: str | None = None
    threshold_n: float = 20.0

    def __post_init__(self) -> None:
        n = self.force.shape[0]
        for name in ("force", "free_moment", "cop"):
            a = getattr(self, name)
            if a.shape != (n, 3):
                raise ValueError(f"plate {self.name}: {name} must be ({n}, 3), got {a.shape}")
        if self.foot not in (None, "right", "left"):
            raise ValueError(f"plate {self.name}: foot must be right, left or None")

    @property
    def n_samples(self) -> int:
        return self.force.shape[0]

    @property
    def time(self) -> np.ndarray:
        return _time(self.n_samples, self.rate_hz, self.start_time_s)

    def vertical_force(self, lab_frame: LabFrame) -> np.ndarray:
        """Vertical (upward) component of the ground reaction, N, ``(n_samples,)``."""
        return self.force @ lab_frame.up

    def loaded(self, lab_frame: LabFrame) -> np.ndarray:
        """Samples where the vertical force exceeds ``threshold_n``, boolean."""
        return self.vertical_force(lab_frame) > self.threshold_n


@dataclass(frozen=True)
class Event:
    """A labelled instant: ``label`` (e.g. "Foot Strike"), ``context`` (Left/Right/General)."""

    label: str
    context: str
    time_s: float


@dataclass(frozen=True)
class CaptureMetadata:
    """Where a capture came from and what it says of its subject.

    mass_kg and height_m are the file's own values (None when it has none).
    sha256 is the hash of the file's bytes as imported.
    """

    source_path: str
    sha256: str
    file_format: str
    subject: str | None = None
    mass_kg: float | None = None
    height_m: float | None = None
    manufacturer: str | None = None
    synthetic: bool = False
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class LabFrame:
    """The lab's axes and gaitlab's canonical frame (X forward, Y left, Z up).

    rotation: ``(3, 3)`` orthonormal, right-handed; ``canonical = original @ rotation.T``
        for row vectors (its rows are the forward, left and up unit vectors written in the
        original axes).
    vertical_axis / progression_axis: signed original axes such as ``"+Z"`` or ``"-X"``.
    treadmill: True when the body does not progress although its feet step.
    belt_speed_m_s: estimated belt speed for a treadmill trial, m/s.
    method: how the axes were found (for the report).
    """

    vertical_axis: str
    progression_axis: str
    rotation: np.ndarray
    treadmill: bool = False
    belt_speed_m_s: float | None = None
    method: str = ""

    @classmethod
    def from_axes(cls, vertical_axis: str, progression_axis: str, **kwargs: Any) -> LabFrame:
        up = _axis_vector(vertical_axis)
        fwd = _axis_vector(progression_axis)
        if abs(float(up @ fwd)) > 1e-9:
            raise ValueError(
                f"vertical axis {vertical_axis} and progression axis {progression_axis} "
                "must be perpendicular"
            )
        # np.cross(up, fwd), its formula on the two unit vectors' floats (the same
        # values, signed zeros included, without np.cross's ~40 us of argument handling)
        u0, u1, u2 = (float(v) for v in up)
        f0, f1, f2 = (float(v) for v in fwd)
        left = [u1 * f2 - u2 * f1, u2 * f0 - u0 * f2, u0 * f1 - u1 * f0]
        return cls(vertical_axis, progression_axis, np.array([fwd, left, up]), **kwargs)

    @property
    def up(self) -> np.ndarray:
        return self.rotation[2]

    @property
    def forward(self) -> np.ndarray:
        return self.rotation[0]

    def to_canonical(self, points: np.ndarray) -> np.ndarray:
        """Rotate ``(..., 3)`` vectors from the original lab axes to canonical axes."""
        return _rotate(points, self.rotation.T)

    def to_original(self, points: np.ndarray) -> np.ndarray:
        """Rotate ``(..., 3)`` vectors from canonical axes back to the original lab axes."""
        return _rotate(points, self.rotation)


def _rotate(points: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``points @ m`` for ``(..., 3)`` points and a ``(3, 3)`` matrix, the same values.

    The lab frame's matrices swap and negate axes (one +-1 per row and column): then
    each output component is one input component times +-1, which is what the product
    gives for finite points (the other terms are zeros), taken without the product.
    The product of a long capture goes to BLAS, whose threads wait for processors on a
    shared machine: the plates' 360,000 x 3 samples took 0.003 s on a quiet machine but
    0.19 s under load, the take 0.005 s either way (the markers: 0.03-0.07 s against
    0.04-0.05 s).
    Points with a NaN or infinite component take the product itself (``nan * 0`` makes
    their other components NaN there), as do other matrices and dtypes.
    """
    p = np.asarray(points)
    m = np.asarray(m, dtype=float)
    if (p.dtype != np.float64 or p.ndim < 1 or p.shape[-1] != 3 or m.shape != (3, 3)
            or p.size < 30_000):  # small arrays: the product's overhead is the smaller
        return p @ m
    nz = m != 0.0
    if not (np.all(nz.sum(axis=0) == 1) and np.all(np.abs(m[nz]) == 1.0)):
        return p @ m
    src = np.argmax(nz, axis=0)  # output column j takes input component src[j]
    sign = m[src, np.arange(3)]
    out = np.take(p, src, axis=-1)
    out *= sign
    if np.isfinite(out).all():
        return out
    # A point wholly NaN (a gap) is NaN either way; one partly NaN or with an infinity
    # takes the product.
    nan = np.isnan(out)
    fin = np.isfinite(out)
    bad = ~((fin[..., 0] & fin[..., 1] & fin[..., 2])
            | (nan[..., 0] & nan[..., 1] & nan[..., 2]))
    if bad.any():
        out[bad] = p[bad] @ m
    return out


def _axis_vector(signed_axis: str) -> np.ndarray:
    if len(signed_axis) != 2 or signed_axis[0] not in "+-" or signed_axis[1] not in AXIS_NAMES:
        raise ValueError(f"axis must look like '+Z' or '-X', got {signed_axis!r}")
    v = np.zeros(3)
    v[AXIS_NAMES.index(signed_axis[1])] = 1.0 if signed_axis[0] == "+" else -1.0
    return v


@dataclass(frozen=True, eq=False)
class Capture:
    """Everything read from one capture file (plus, optionally, its GRF file).

    ``warnings`` lists what the reader had to decide or could not read (repeated labels,
    plates it could not use...), for the import report.
    """

    metadata: CaptureMetadata
    markers: Markers | None = None
    analogs: Analogs | None = None
    force_plates: tuple[ForcePlate, ...] = ()
    events: tuple[Event, ...] = ()
    lab_frame: LabFrame | None = None
    warnings: tuple[str, ...] = ()

    @property
    def n_frames(self) -> int:
        return 0 if self.markers is None else self.markers.n_frames

    @property
    def rate_hz(self) -> float | None:
        return None if self.markers is None else self.markers.rate_hz

    @property
    def duration_s(self) -> float:
        if self.markers is not None and self.markers.n_frames:
            return self.markers.n_frames / self.markers.rate_hz
        if self.force_plates:
            p = self.force_plates[0]
            return p.n_samples / p.rate_hz
        return 0.0

    def canonical_markers(self) -> Markers:
        """The markers rotated to the canonical frame (X forward, Y left, Z up)."""
        if self.markers is None:
            raise ValueError(f"{self.metadata.source_path}: the capture holds no markers")
        if self.lab_frame is None:
            raise ValueError(f"{self.metadata.source_path}: the lab axes are unknown")
        return replace(self.markers, positions=self.lab_frame.to_canonical(self.markers.positions))

    def canonical_plates(self) -> tuple[ForcePlate, ...]:
        """The force plates with forces, moments, COP and corners in the canonical frame."""
        if self.lab_frame is None:
            raise ValueError(f"{self.metadata.source_path}: the lab axes are unknown")
        r = self.lab_frame.to_canonical
        return tuple(
            replace(p, force=r(p.force), free_moment=r(p.free_moment), cop=r(p.cop),
                    corners=r(p.corners))
            for p in self.force_plates
        )
