"""The body model of one subject: segments with length, mass, centre of mass and inertia.

Each skeleton segment gets its human-limb meaning from the skeleton's topology (its de Leva
kind: :data:`gaitlab.model.skeleton.SEGMENT_KINDS`), its length from the skeleton (the
markers' articular centres, or the stature for a segment no marker shows), then its mass,
centre of mass and inertia from de Leva (1996) by gender on a homogeneous cylinder of that
length (:mod:`gaitlab.model.anthropometry`).  Special cases, all written in the notes:

* the pelvis is de Leva's lower trunk (omphalion to mid-hip) over lumbar centre to
  mid-hip; the trunk above it is his upper and middle trunk together (suprasternale to
  omphalion), each a cylinder over its share of the lumbar-to-neck length, combined about
  their joint centre of mass;
* the head is de Leva's head to cervicale, from the top of the head to the neck centre;
* the foot runs from the heel to the toe along the foot's long axis;
* the hands (no markers) ride on the forearms with de Leva's length for the stature.

Stature and mass: the user's values win; then the file's; otherwise the stature is
estimated from the limb lengths and the mass from the stature, and the model says so.

Segment axes: x forwards, y up (proximal for the limbs), z right; a segment's inertia is
about its centre of mass in those axes, kg·m²; ``com_local`` is in m from the segment's
origin (its proximal joint centre; the pelvis: midway between the ASIS).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gaitlab.frozen import make_frozen
from gaitlab.model import anthropometry as anth
from gaitlab.model.skeleton import SEGMENT_KINDS, Skeleton

__all__ = [
    "SegmentModel",
    "BodyModel",
    "Subject",
    "resolve_subject",
    "build_body_model",
    "segment_dicts",
    "STATURE_SEGMENTS",
]

#: Segments whose lengths estimate the stature (centre to centre, as de Leva measures).
STATURE_SEGMENTS = {
    "thigh_r": "thigh", "thigh_l": "thigh",
    "shank_r": "shank_ankle_centre", "shank_l": "shank_ankle_centre",
    "upper_arm_r": "upper_arm", "upper_arm_l": "upper_arm",
    "forearm_r": "forearm", "forearm_l": "forearm",
}

# Their z (long, origin -> end), x (sagittal), y (transverse) axes in ours.
_M_DOWN = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
_M_FOOT = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True, eq=False)
class SegmentModel:
    """One segment's inertial model.

    kind: de Leva kind; length_m and length_source (``markers`` / ``stature``);
    mass_kg; com_local ``(3,)`` m in segment axes from its origin; inertia_local ``(3, 3)``
    kg·m² about the CoM, segment axes; riding: True when it rides on its parent;
    source: where the numbers come from (de Leva's row, cylinder).
    """

    name: str
    parent: str | None
    kind: str
    length_m: float
    length_source: str
    mass_kg: float
    com_local: np.ndarray
    inertia_local: np.ndarray
    riding: bool
    source: str
    mass_fraction: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "parent": self.parent,
            "kind": self.kind,
            "length_m": round(self.length_m, 6),
            "length_source": self.length_source,
            "mass_kg": round(self.mass_kg, 6),
            "mass_fraction": round(self.mass_fraction, 6),
            "com_m": np.round(self.com_local, 6).tolist(),
            "inertia_kg_m2": np.round(self.inertia_local, 8).tolist(),
            "riding": self.riding,
            "source": self.source,
        }


def segment_dicts(segments: Sequence[SegmentModel]) -> list[dict[str, Any]]:
    """``[s.to_dict() for s in segments]``, the same dicts, with the centres of mass and
    the inertias rounded as one block each (numpy's rounding is elementwise)."""
    try:
        coms = np.round(np.stack([s.com_local for s in segments]), 6).tolist()
        inertias = np.round(np.stack([s.inertia_local for s in segments]), 8).tolist()
    except ValueError:  # none, or of unequal shapes
        return [s.to_dict() for s in segments]
    return [{"name": s.name, "parent": s.parent, "kind": s.kind,
             "length_m": round(s.length_m, 6), "length_source": s.length_source,
             "mass_kg": round(s.mass_kg, 6), "mass_fraction": round(s.mass_fraction, 6),
             "com_m": com, "inertia_kg_m2": inertia, "riding": s.riding,
             "source": s.source}
            for s, com, inertia in zip(segments, coms, inertias, strict=True)]


@dataclass(frozen=True)
class Subject:
    """Stature, mass and gender and where each came from (``user``, ``file``, ``estimated``...)."""

    stature_m: float
    stature_source: str
    mass_kg: float
    mass_source: str
    gender: str
    gender_source: str
    notes: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {"stature_m": round(self.stature_m, 4), "stature_source": self.stature_source,
                "mass_kg": round(self.mass_kg, 3), "mass_source": self.mass_source,
                "gender": self.gender, "gender_source": self.gender_source}


@dataclass(frozen=True, eq=False)
class BodyModel:
    """The subject's body model: segments (root first), subject data, provenance."""

    segments: tuple[SegmentModel, ...]
    subject: Subject
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def mass_kg(self) -> float:
        return self.subject.mass_kg

    @property
    def total_segment_mass_kg(self) -> float:
        return float(sum(s.mass_kg for s in self.segments))

    def segment(self, name: str) -> SegmentModel:
        for s in self.segments:
            if s.name == name:
                return s
        raise KeyError(f"no segment named {name!r}")

    def to_dict(self) -> dict[str, Any]:
        return {
            "subject": self.subject.to_dict(),
            "total_segment_mass_kg": round(self.total_segment_mass_kg, 6),
            "segments": segment_dicts(self.segments),
            "notes": list(self.notes),
        }


def resolve_subject(
    limb_lengths: dict[str, float],
    *,
    gender: str | None = None,
    height_m: float | None = None,
    mass_kg: float | None = None,
    file_height_m: float | None = None,
    file_mass_kg: float | None = None,
) -> Subject:
    """Stature, mass and gender: the user's, else the file's, else estimated (and said)."""
    notes: list[str] = []
    if gender is None:
        g, g_src = "male", "assumed (not given): de Leva's male table"
        notes.append("gender not given: de Leva's male table used")
    else:
        g, g_src = gender, "user"
    if height_m is not None:
        h, h_src = float(height_m), "user"
    elif file_height_m:
        h, h_src = float(file_height_m), "file"
    else:
        lengths = {k: v for k, v in limb_lengths.items()
                   if k in STATURE_SEGMENTS and np.isfinite(v) and v > 0}
        if not lengths:
            h, h_src = anth.reference_stature_m(g), "assumed: de Leva's reference stature"
            notes.append("stature: no limb length measured; de Leva's mean stature used")
        else:
            kinds = {f"{STATURE_SEGMENTS[k]}_{k.rsplit('_', 1)[1]}": v
                     for k, v in lengths.items()}
            est = anth.estimate_stature(kinds, g)
            h, h_src = est.stature_m, "estimated from segment lengths: " + est.method
            notes.append(f"stature estimated from segment lengths: {h:.3f} m "
                         f"(spread {est.spread_m * 100:.1f} cm between segments)")
    if mass_kg is not None:
        m, m_src = float(mass_kg), "user"
    elif file_mass_kg:
        m, m_src = float(file_mass_kg), "file"
    else:
        est_m = anth.estimate_mass(h, g)
        m, m_src = est_m.mass_kg, "estimated from stature: " + est_m.method
        notes.append(f"mass estimated from the stature: {m:.1f} kg (give --mass to replace)")
    return Subject(h, h_src, m, m_src, g, g_src, tuple(notes))


def _ours(inertia: np.ndarray, m: np.ndarray) -> np.ndarray:
    return m @ inertia @ m.T


def _limb(kind: str, length: float, subject: Subject, down: bool = True):
    p = anth.segment_parameters(kind, length, subject.mass_kg, subject.gender)
    com = np.array([0.0, -p.com_from_proximal_m, 0.0]) if down else np.array(
        [0.0, p.com_from_proximal_m, 0.0])
    return p, com, _ours(p.inertia_com, _M_DOWN)


def _length(v: np.ndarray) -> float:
    """``float(np.linalg.norm(v))`` of a vector, the same value by numpy's own steps (the
    raveled vector's dot product with itself, its square root) without its dispatch."""
    x = np.asarray(v, dtype=float).ravel(order="K")
    return math.sqrt(float(x.dot(x)))


def build_body_model(skeleton: Skeleton, subject: Subject,
                     heel_local: dict[str, np.ndarray] | None = None) -> BodyModel:
    """Segment masses, CoM and inertias for every segment of ``skeleton``.

    heel_local: foot segment -> the heel point ``(3,)`` in the foot's axes (the foot's
    de Leva length runs from the heel to the toe); without it the foot runs from the ankle
    centre to the toe centre.
    """
    heel_local = heel_local or {}
    segs: list[SegmentModel] = []
    notes: list[str] = list(subject.notes)
    pts = skeleton.end_points
    riding = set(skeleton.riding())
    g = subject.gender
    h = subject.stature_m

    def ref_len(kind: str) -> float:
        return anth.reference_length_m(kind, g) / anth.reference_stature_m(g) * h

    for j in skeleton.joints:
        name = j.child
        kind = SEGMENT_KINDS[name]
        own = pts.get(name, {})
        src = "markers"
        if name == "pelvis":
            lumbar = own.get("lumbar")
            hips = [own[k] for k in ("hip_r", "hip_l") if k in own]
            if lumbar is not None and len(hips) == 2:
                midhip = 0.5 * (hips[0] + hips[1])
                length = _length(lumbar - midhip)
                axis_top = lumbar
                axis = (midhip - lumbar) / length
            else:
                length, src = ref_len("lower_trunk"), "stature"
                axis_top, axis = np.zeros(3), np.array([0.0, -1.0, 0.0])
            p = anth.segment_parameters("lower_trunk", length, subject.mass_kg, g)
            com = axis_top + p.com_from_proximal_m * axis
            inertia = _ours(p.inertia_com, _M_DOWN)
            source, frac = p.source, p.mass_fraction
        elif name == "trunk":
            length = _length(own["neck"]) if "neck" in own else float("nan")
            if not np.isfinite(length):
                length, src = ref_len("upper_trunk") + ref_len("middle_trunk"), "stature"
            lu = anth.reference_length_m("upper_trunk", g)
            lm = anth.reference_length_m("middle_trunk", g)
            up_len, mid_len = length * lu / (lu + lm), length * lm / (lu + lm)
            pu = anth.segment_parameters("upper_trunk", up_len, subject.mass_kg, g)
            pm = anth.segment_parameters("middle_trunk", mid_len, subject.mass_kg, g)
            # y up from the lumbar centre: upper trunk from the neck down, middle below it
            yu = length - pu.com_from_proximal_m
            ym = length - up_len - pm.com_from_proximal_m
            mass = pu.mass_kg + pm.mass_kg
            yc = (pu.mass_kg * yu + pm.mass_kg * ym) / mass
            com = np.array([0.0, yc, 0.0])
            inertia = np.zeros((3, 3))
            for part, y in ((pu, yu), (pm, ym)):
                d = np.array([0.0, y - yc, 0.0])
                inertia += _ours(part.inertia_com, _M_DOWN) + part.mass_kg * (
                    d @ d * np.eye(3) - np.outer(d, d))
            p = None
            source = (f"de Leva (1996) upper + middle trunk ({g}): {pu.mass_fraction * 100:.2f} "
                      f"+ {pm.mass_fraction * 100:.2f} % of body mass, cylinders over "
                      f"{up_len:.3f} + {mid_len:.3f} m of the lumbar-to-neck length")
            frac = pu.mass_fraction + pm.mass_fraction
            kind = "upper_trunk+middle_trunk"
        elif name == "head":
            # The neck centre (between the shoulder centres) lies below the cervicale, so
            # the marker distance is not de Leva's head length: his length for the stature,
            # from the top of the head towards the neck centre.
            length, src = ref_len("head_cervicale"), "stature"
            top = own.get("head_top")
            if top is not None and np.isfinite(top).all() and _length(top) > 0.05:
                axis = -top / _length(top)
                src = "stature (axis from the markers)"
            else:
                top, axis = np.array([0.0, length, 0.0]), np.array([0.0, -1.0, 0.0])
            p = anth.segment_parameters("head_cervicale", length, subject.mass_kg, g)
            com = top + p.com_from_proximal_m * axis
            inertia = _ours(p.inertia_com, _M_DOWN)
            source, frac = p.source, p.mass_fraction
        elif name.startswith("foot"):
            toe_name = "toe_" + name[-1]
            toe = own.get(toe_name)
            heel = heel_local.get(name)
            if toe is not None and heel is not None:
                length = _length(toe - heel)
                start, axis = heel, (toe - heel) / length
            elif toe is not None:
                length = _length(toe)
                start, axis = np.zeros(3), toe / length
                notes.append(f"{name}: no heel marker, the foot runs from the ankle centre "
                             "to the toe centre")
            else:
                length, src = ref_len("foot"), "stature"
                start, axis = np.zeros(3), np.array([1.0, 0.0, 0.0])
            p = anth.segment_parameters("foot", length, subject.mass_kg, g)
            com = start + p.com_from_proximal_m * axis
            inertia = _ours(p.inertia_com, _M_FOOT)
            source, frac = p.source, p.mass_fraction
        else:
            distal = {
                "thigh": "knee", "shank": "ankle", "upper": "elbow", "forearm": "wrist",
            }
            key = name.split("_")[0]
            end = distal.get(key)
            end_name = f"{end}_{name[-1]}" if end else None
            vec = own.get(end_name) if end_name else None
            if vec is not None and np.isfinite(vec).all() and name not in riding:
                length = _length(vec)
            else:
                length, src = ref_len(kind), "stature"
            p, com, inertia = _limb(kind, length, subject)
            source, frac = p.source, p.mass_fraction
        if p is not None:
            mass = p.mass_kg
        if name in riding:
            # its geometry is the neutral posture estimated from the stature
            src = "stature"
        segs.append(make_frozen(SegmentModel, name, j.parent, kind, length, src,
                                float(mass), com, inertia, j.riding, source, float(frac)))
        if src.startswith("stature"):
            notes.append(f"{name}: length {length:.3f} m from de Leva's proportions for the "
                         f"stature {h:.3f} m (no markers)")
    total = sum(s.mass_kg for s in segs)
    notes.append(f"segment masses add up to {total:.2f} kg for a body mass of "
                 f"{subject.mass_kg:.2f} kg (de Leva's fractions sum to "
                 f"{anth.whole_body_mass_fraction(g):.4f})")
    return BodyModel(tuple(segs), subject, tuple(notes))
