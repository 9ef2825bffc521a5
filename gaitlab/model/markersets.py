"""Marker-set definitions: which label is which landmark, how each articular centre is built.

A marker set is a readable TOML file (``resources/markersets/*.toml``, or the user's own)
with these tables:

``[landmarks]``
    anatomical landmark -> the labels it may carry in a file, e.g.
    ``RASI = ["RASI", "R.ASIS", "R_ASIS"]``.  Matching ignores case.
``[pelvis]``
    ``right_asis``, ``left_asis`` and ``posterior`` (the sacrum marker, or both PSIS whose
    midpoint is used): the landmarks of the anatomical pelvis frame.
``[segments.<name>]``
    per body segment (``pelvis``, ``trunk``, ``head``, ``thigh_r``, ``shank_l``, ``foot_r``,
    ``upper_arm_r``, ``forearm_l``...):  ``cluster`` (technical markers, at least three,
    rigid on the segment), ``carries`` (landmarks fixed to the segment that a static trial
    can calibrate, e.g. epicondyles seen only in the static trial), ``right = [A, B]``
    (the vector from A to B points to the subject's right: the segment's medio-lateral
    reference), and for the foot ``long = [A, B]`` (heel to toe, the foot's long axis).
``[centres.<name>]`` (or ``[[centres.<name>]]``, alternatives tried in order)
    how an articular centre is built: ``method`` plus its keys; see
    :data:`CENTRE_METHODS`.  Keys that name points accept landmarks or centres built
    before.

:func:`choose_markerset` scores every built-in set against a capture's labels and takes
the best; :func:`load_markerset` reads a named built-in set or a user's file.
"""

from __future__ import annotations

import functools
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gaitlab.errors import GaitlabError, ParameterError
from gaitlab.resources import resource_path

__all__ = [
    "MARKERSET_DIR",
    "CENTRE_METHODS",
    "SEGMENT_NAMES",
    "CentreDef",
    "SegmentDef",
    "MarkerSet",
    "MarkerSetMatch",
    "MarkerSetError",
    "builtin_markerset_names",
    "load_markerset",
    "choose_markerset",
]

MARKERSET_DIR = resource_path("markersets")

#: Centre methods and the keys each one needs (optional keys in brackets in the docs).
CENTRE_METHODS: dict[str, tuple[str, ...]] = {
    # Harrington et al. (2007) J Biomech 40:595-602, regression on pelvis width and depth.
    "harrington2007": (),
    # Davis et al. (1991) Hum Mov Sci 10:575-587 (Plug-in Gait's hip), on leg length.
    "davis1991": (),
    # A fixed point of the pelvis frame, as fractions of the inter-ASIS width.
    "pelvis_offset": ("offset",),
    # Mean of two or more points (epicondyles, malleoli, wrist styloids...).
    "midpoint": ("landmarks",),
    # A landmark taken as the centre itself.
    "landmark": ("landmark",),
    # Plug-in Gait's chord function: the centre lies offset_m from the lateral marker, in
    # the plane (proximal centre, wand marker, lateral marker), the limb axis at right
    # angles to the marker-to-centre line.
    "chord": ("landmark", "plane", "proximal", "offset_m"),
    # A lateral marker moved offset_m medially, perpendicular to the limb.
    "medial_offset": ("landmark", "proximal", "medial", "offset_m"),
    # Rab et al. (2002) Gait Posture 15:113-119: the glenohumeral centre 17 % of the
    # acromion distance below the acromion marker.
    "rab2002": ("landmark", "pair"),
    # Functional centre: the point moving least between two segments' clusters (SCoRE,
    # Ehrig et al. 2006 J Biomech 39:2798-2809); a hinge keeps the point of its axis
    # closest to another centre.
    "functional": ("parent", "child"),
}

#: Segments gaitlab's skeleton knows (their parents and joints: gaitlab.model.skeleton).
SEGMENT_NAMES = (
    "pelvis", "trunk", "head",
    "thigh_r", "shank_r", "foot_r", "thigh_l", "shank_l", "foot_l",
    "upper_arm_r", "forearm_r", "hand_r", "upper_arm_l", "forearm_l", "hand_l",
)


class MarkerSetError(GaitlabError):
    """A marker-set file is missing, unreadable or inconsistent (the message says where)."""


@dataclass(frozen=True)
class CentreDef:
    """How one articular centre is built: ``method`` and its parameters (TOML keys)."""

    name: str
    method: str
    params: dict[str, Any] = field(default_factory=dict)

    def points(self) -> tuple[str, ...]:
        """Every landmark or centre name this definition reads."""
        p = self.params
        names: list[str] = []
        for key in ("landmark", "plane", "proximal", "nearest_to", "toward"):
            if isinstance(p.get(key), str):
                names.append(p[key])
        for key in ("landmarks", "pair", "medial"):
            if isinstance(p.get(key), list):
                names.extend(p[key])
        return tuple(names)


@dataclass(frozen=True)
class SegmentDef:
    """A segment's markers: technical cluster, carried landmarks, axis references."""

    name: str
    cluster: tuple[str, ...] = ()
    carries: tuple[str, ...] = ()
    right: tuple[str, str] | None = None
    long: tuple[str, str] | None = None


@dataclass(frozen=True)
class MarkerSet:
    """A parsed marker-set definition (see the module docstring for the file format)."""

    name: str
    title: str
    description: str
    source: str
    path: str
    landmarks: dict[str, tuple[str, ...]]
    pelvis: dict[str, Any]
    segments: dict[str, SegmentDef]
    centres: dict[str, tuple[CentreDef, ...]]
    defaults: dict[str, Any] = field(default_factory=dict)

    def bind(self, labels: tuple[str, ...] | list[str]) -> dict[str, str]:
        """Landmark -> the capture label that carries it, for every landmark found."""
        # every trial of a session has the same labels: each set of labels is bound once
        key = tuple(labels)
        bound = self._bound.get(key)
        if bound is None:
            if len(self._bound) >= 64:
                self._bound.clear()
            bound = self._bound[key] = self._bind(key)
        return dict(bound)

    @functools.cached_property
    def _bound(self) -> dict[tuple[str, ...], dict[str, str]]:
        return {}

    def _bind(self, labels: tuple[str, ...]) -> dict[str, str]:
        lower = {lab.lower(): lab for lab in labels}
        bound: dict[str, str] = {}
        for landmark, aliases in self.landmarks.items():
            for alias in aliases:
                hit = lower.get(alias.lower())
                if hit is not None:
                    bound[landmark] = hit
                    break
        return bound

    def score(self, labels: tuple[str, ...] | list[str]) -> float:
        """Fraction of ``labels`` this set recognises as one of its landmarks (0..1)."""
        if not labels:
            return 0.0
        return len(set(self.bind(labels).values())) / len(set(labels))

    def buildable(self, labels: tuple[str, ...] | list[str]) -> set[str]:
        """The centres whose landmarks ``labels`` carry (any alternative, recursively)."""
        have = set(self.bind(labels))
        p = self.pelvis
        pelvis_ok = (p.get("right_asis") in have and p.get("left_asis") in have and (
            all(q in have for q in p.get("posterior", [None]))
            or (p.get("posterior_pair") and all(q in have for q in p["posterior_pair"]))))
        done: set[str] = set()
        changed = True
        while changed:
            changed = False
            for name, alts in self.centres.items():
                if name in done:
                    continue
                for c in alts:
                    if c.method in ("harrington2007", "davis1991", "pelvis_offset"):
                        ok = pelvis_ok
                    elif c.method == "functional":
                        ok = all(len([q for q in self.segments[s].cluster if q in have]) >= 3
                                 if s in self.segments else False
                                 for s in (c.params["parent"], c.params["child"]))
                        near = c.params.get("nearest_to")
                        ok = ok and (near is None or near in done)
                    else:
                        ok = all(q in have or q in done for q in c.points())
                    if ok:
                        done.add(name)
                        changed = True
                        break
        return done

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary for model.json."""
        return {
            "name": self.name,
            "title": self.title,
            "description": self.description,
            "path": self.path,
            "source": self.source,
            "centres": {
                name: [{"method": c.method, **c.params} for c in alts]
                for name, alts in self.centres.items()
            },
        }


@dataclass(frozen=True)
class MarkerSetMatch:
    """The outcome of :func:`choose_markerset`: the set, its score, every set's score."""

    markerset: MarkerSet
    score: float
    scores: dict[str, float]
    how: str


def _str_list(path: Path, where: str, value: Any) -> tuple[str, ...]:
    if isinstance(value, str):
        return (value,)
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise MarkerSetError(f"{path}: {where} must be a label or a list of labels")
    return tuple(value)


def _pair(path: Path, where: str, value: Any) -> tuple[str, str] | None:
    if value is None:
        return None
    items = _str_list(path, where, value)
    if len(items) != 2:
        raise MarkerSetError(f"{path}: {where} must name exactly two points (from, to)")
    return items[0], items[1]


def _parse(path: Path, data: dict[str, Any]) -> MarkerSet:
    landmarks = {
        str(k): _str_list(path, f"[landmarks] {k}", v)
        for k, v in data.get("landmarks", {}).items()
    }
    if not landmarks:
        raise MarkerSetError(f"{path}: the [landmarks] table is missing or empty")
    segments: dict[str, SegmentDef] = {}
    for name, spec in data.get("segments", {}).items():
        if name not in SEGMENT_NAMES:
            raise MarkerSetError(
                f"{path}: unknown segment [segments.{name}]; known: {', '.join(SEGMENT_NAMES)}"
            )
        segments[name] = SegmentDef(
            name=name,
            cluster=_str_list(path, f"[segments.{name}] cluster", spec.get("cluster", [])),
            carries=_str_list(path, f"[segments.{name}] carries", spec.get("carries", [])),
            right=_pair(path, f"[segments.{name}] right", spec.get("right")),
            long=_pair(path, f"[segments.{name}] long", spec.get("long")),
        )
    centres: dict[str, tuple[CentreDef, ...]] = {}
    for name, specs in data.get("centres", {}).items():
        # One table, or an array of tables: alternatives tried in order.
        alts = []
        for spec in specs if isinstance(specs, list) else [specs]:
            method = spec.get("method")
            if method not in CENTRE_METHODS:
                raise MarkerSetError(
                    f"{path}: [centres.{name}] method {method!r} is not one of "
                    + ", ".join(CENTRE_METHODS)
                )
            params = {k: v for k, v in spec.items() if k != "method"}
            missing = [k for k in CENTRE_METHODS[method] if k not in params]
            if missing:
                raise MarkerSetError(
                    f"{path}: [centres.{name}] ({method}) lacks {', '.join(missing)}"
                )
            alts.append(CentreDef(name, method, params))
        centres[name] = tuple(alts)
    known = set(landmarks) | set(centres) | set(segments)
    for alts in centres.values():
        for c in alts:
            for p in c.points():
                if p not in known:
                    raise MarkerSetError(
                        f"{path}: [centres.{c.name}] names {p!r}, neither a landmark nor a "
                        "centre"
                    )
    pelvis = dict(data.get("pelvis", {}))
    return MarkerSet(
        name=str(data.get("name", path.stem)),
        title=str(data.get("title", data.get("name", path.stem))),
        description=str(data.get("description", "")).strip(),
        source=str(data.get("source", "")).strip(),
        path=str(path),
        landmarks=landmarks,
        pelvis=pelvis,
        segments=segments,
        centres=centres,
        defaults=dict(data.get("defaults", {})),
    )


def _read(path: Path) -> MarkerSet:
    """The marker set in ``path``, parsed once per version of the file (the analysis
    scores every built-in set against each capture)."""
    try:
        st = path.stat()
    except OSError:
        st = None
    if st is None:
        return _parse_file(path)
    return _read_cached(str(path), st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=64)
def _read_cached(path: str, mtime_ns: int, size: int) -> MarkerSet:
    return _parse_file(Path(path))


def _parse_file(path: Path) -> MarkerSet:
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise MarkerSetError(f"{path}: no such marker-set file") from None
    except tomllib.TOMLDecodeError as exc:
        raise MarkerSetError(f"{path}: not valid TOML ({exc})") from None
    except OSError as exc:
        raise MarkerSetError(f"{path}: cannot be read ({exc.strerror})") from None
    return _parse(path, data)


def builtin_markerset_names() -> tuple[str, ...]:
    """Names of the marker sets shipped in ``resources/markersets``."""
    return tuple(sorted(p.stem for p in MARKERSET_DIR.glob("*.toml")))


def load_markerset(name_or_path: str | Path) -> MarkerSet:
    """A built-in marker set by name, or the user's TOML file by path."""
    text = str(name_or_path)
    candidate = Path(text)
    if candidate.suffix.lower() == ".toml" or candidate.exists():
        return _read(candidate)
    builtin = MARKERSET_DIR / f"{text}.toml"
    if builtin.is_file():
        return _read(builtin)
    raise ParameterError(
        "markerset", text,
        "a built-in marker set (" + ", ".join(builtin_markerset_names()) + ") or a .toml file",
    )


def choose_markerset(
    labels: tuple[str, ...] | list[str],
    extra_labels: tuple[str, ...] | list[str] = (),
) -> MarkerSetMatch:
    """The built-in marker set whose landmarks best match ``labels``.

    extra_labels: labels of a static trial (landmarks seen only there, such as
    epicondyles, count too).  A set that can build both legs' centres from the labels
    beats one that cannot; then the higher score (the fraction of the labels the set
    recognises) wins; then the one that finds more of its own landmarks.
    """
    # Every trial of a session has the same labels: the choice is made once per label
    # lists and version of the built-in files (scoring every set costs ~1 ms).
    files = []
    for name in builtin_markerset_names():
        try:
            st = (MARKERSET_DIR / f"{name}.toml").stat()
            files.append((name, st.st_mtime_ns, st.st_size))
        except OSError:
            files.append((name, 0, 0))
    return _choose_cached(tuple(labels), tuple(extra_labels), tuple(files))


@functools.lru_cache(maxsize=64)
def _choose_cached(labels: tuple[str, ...], extra_labels: tuple[str, ...],
                   files: tuple) -> MarkerSetMatch:
    all_labels = list(labels) + [lab for lab in extra_labels if lab not in labels]
    best: tuple[tuple, MarkerSet] | None = None
    scores: dict[str, float] = {}
    legs = {"hip_r", "hip_l", "knee_r", "knee_l", "ankle_r", "ankle_l"}
    for name in builtin_markerset_names():
        ms = load_markerset(name)
        s = ms.score(all_labels)
        scores[ms.name] = s
        key = (legs <= ms.buildable(all_labels), s,
               len(ms.bind(all_labels)) / max(len(ms.landmarks), 1))
        if best is None or key > best[0]:
            best = (key, ms)
    if best is None or best[0][1] == 0.0:
        raise ParameterError(
            "markerset", None,
            "a marker set matching the capture's labels: none of the built-in sets ("
            + ", ".join(builtin_markerset_names()) + ") knows any of them; give --markerset FILE",
        )
    (legs_ok, s, _), ms = best
    n = len(ms.bind(all_labels))
    how = (f"chosen automatically: {n} of its {len(ms.landmarks)} landmarks found, "
           f"{100 * s:.0f} % of the labels recognised"
           + ("" if legs_ok else ", the legs' centres lack landmarks")
           + " (scores: " + ", ".join(f"{k} {v:.2f}" for k, v in sorted(scores.items())) + ")")
    return MarkerSetMatch(ms, s, scores, how)
