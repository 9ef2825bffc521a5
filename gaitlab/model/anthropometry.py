"""Segment masses, centres of mass and inertias from de Leva (1996), by gender.

The numbers live in ``resources/anthropometry/de_leva_1996.toml`` (de Leva P. (1996)
Adjustments to Zatsiorsky-Seluyanov's segment inertia parameters. J Biomech
29(9):1223-1230, Table 4), typed in per cent as the paper prints them; this module turns
them into SI quantities for one segment of a given length and a body of a given mass:

* **mass** = de Leva's fraction x body mass;
* **centre of mass** at de Leva's fraction of the segment length from the segment's
  ``origin`` endpoint (proximal for the limbs, cranial for the head and the trunk, as the
  paper measures it);
* **inertia** of a homogeneous cylinder of that mass and length, as the method (Pronost &
  Dumont 2007) models limbs: density rho gives the radius r = sqrt(m / (rho pi L)), then
  I_long = m r^2 / 2 and I_trans = m (3 r^2 + L^2) / 12 about the cylinder's centroid.
  de Leva's own radii of gyration give the alternative :func:`de_leva_inertia`.

Segment axes (the frame of :attr:`SegmentParameters.inertia_com`): z is the long axis,
from the ``origin`` endpoint to the ``end`` endpoint; x is the sagittal
(antero-posterior) axis and y the transverse (medio-lateral) axis, the axes de Leva's
"sagittal" and "transverse" radii of gyration are about. For a cylinder I_xx = I_yy.

When the user gives no stature or mass, :func:`estimate_stature` scales de Leva's mean
segment lengths to the measured ones, and :func:`estimate_mass` applies the reference
subjects' body-mass index; both say how in their ``method`` text.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from gaitlab.errors import GaitlabError, ParameterError
from gaitlab.frozen import make_frozen
from gaitlab.resources import resource_path

__all__ = [
    "TABLE_PATH",
    "GENDERS",
    "DEFAULT_DENSITY_KG_M3",
    "body_segments",
    "DeLevaRow",
    "DeLevaTable",
    "load_de_leva_table",
    "SegmentParameters",
    "segment_parameters",
    "de_leva_inertia",
    "cylinder_inertia",
    "segment_mass_fractions",
    "whole_body_mass_fraction",
    "segment_kinds",
    "reference_length_m",
    "reference_stature_m",
    "reference_mass_kg",
    "StatureEstimate",
    "estimate_stature",
    "MassEstimate",
    "estimate_mass",
]

TABLE_PATH = resource_path("anthropometry", "de_leva_1996.toml")

GENDERS = ("male", "female")

# Mean density of the human limbs, kg/m^3: whole-body and segment densities of living
# adults lie between about 1000 and 1100 kg/m^3 (Dempster 1955; Winter 2009, table 4.1).
DEFAULT_DENSITY_KG_M3 = 1050.0

# The segments that make up the whole body, each with how many times it appears (the
# limbs twice, left and right). Their de Leva mass fractions add up to 1 (male) and
# 0.9999 (female, the paper's rounding). The trunk's subdivisions (upper_trunk,
# middle_trunk, lower_trunk) and the alternative endpoint definitions are not listed:
# they describe the same mass again.
body_segments: tuple[tuple[str, int], ...] = (
    ("head", 1),
    ("trunk", 1),
    ("upper_arm", 2),
    ("forearm", 2),
    ("hand", 2),
    ("thigh", 2),
    ("shank", 2),
    ("foot", 2),
)

_SIDE_SUFFIXES = ("_right", "_left", "_r", "_l")


@dataclass(frozen=True)
class DeLevaRow:
    """One row of de Leva's table 4 for one gender, as fractions (not per cent).

    length_m: mean segment length of the reference subjects, m.
    mass_fraction: segment mass / body mass.
    com_fraction: CoM distance from ``origin`` / segment length.
    r_sagittal, r_transverse, r_longitudinal: radii of gyration about the CoM, about the
        sagittal (antero-posterior), transverse (medio-lateral) and longitudinal axes,
        as fractions of the segment length.
    origin, end: endpoint codes (``HJC``, ``KJC``...); ``part_of`` / ``alternative_of``
        name the main segment a subdivision or an alternative definition belongs to.
    """

    kind: str
    gender: str
    description: str
    origin: str
    end: str
    per_body: int
    length_m: float
    mass_fraction: float
    com_fraction: float
    r_sagittal: float
    r_transverse: float
    r_longitudinal: float
    part_of: str | None = None
    alternative_of: str | None = None


@dataclass(frozen=True)
class DeLevaTable:
    """The whole table: rows by ``(kind, gender)``, the reference subjects, the source."""

    rows: Mapping[tuple[str, str], DeLevaRow]
    kinds: tuple[str, ...]
    reference_stature_m: Mapping[str, float]
    reference_mass_kg: Mapping[str, float]
    endpoints: Mapping[str, str]
    citation: str
    path: str

    def row(self, kind: str, gender: str) -> DeLevaRow:
        """The row of ``kind`` for ``gender``; ParameterError names an unknown one."""
        g = _check_gender(gender)
        k = _check_kind(kind, self.kinds)
        return self.rows[(k, g)]


def _table_error(path: Path, problem: str) -> GaitlabError:
    return GaitlabError(f"{path}: {problem}")


@lru_cache(maxsize=4)
def load_de_leva_table(path: str | Path | None = None) -> DeLevaTable:
    """Read de Leva's table from its TOML file (the one in ``resources/`` by default)."""
    p = Path(path) if path is not None else TABLE_PATH
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise _table_error(p, f"cannot read the anthropometric table ({exc.strerror})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise _table_error(p, f"not valid TOML ({exc})") from exc
    try:
        citation = str(raw["source"]["citation"])
        stature = {g: float(raw["subjects"][g]["stature_mm"]) / 1000.0 for g in GENDERS}
        mass = {g: float(raw["subjects"][g]["mass_kg"]) for g in GENDERS}
        rows: dict[tuple[str, str], DeLevaRow] = {}
        for kind, seg in raw["segments"].items():
            for g in GENDERS:
                v = seg[g]
                rows[(kind, g)] = DeLevaRow(
                    kind=kind,
                    gender=g,
                    description=str(seg["description"]),
                    origin=str(seg["origin"]),
                    end=str(seg["end"]),
                    per_body=int(seg["per_body"]),
                    length_m=float(v["length_mm"]) / 1000.0,
                    mass_fraction=float(v["mass_percent"]) / 100.0,
                    com_fraction=float(v["com_percent"]) / 100.0,
                    r_sagittal=float(v["r_sagittal_percent"]) / 100.0,
                    r_transverse=float(v["r_transverse_percent"]) / 100.0,
                    r_longitudinal=float(v["r_longitudinal_percent"]) / 100.0,
                    part_of=seg.get("part_of"),
                    alternative_of=seg.get("alternative_of"),
                )
        kinds = tuple(raw["segments"])
        endpoints = {str(k): str(v) for k, v in raw.get("endpoints", {}).items()}
    except (KeyError, TypeError, ValueError) as exc:
        raise _table_error(p, f"missing or malformed entry {exc}") from exc
    # The composition of the whole body is fixed in code (body_segments); the file must
    # agree, or masses would no longer add up to the body mass.
    in_file = {k: rows[(k, "male")].per_body for k in kinds if rows[(k, "male")].per_body}
    if in_file != dict(body_segments):
        raise _table_error(p, f"per_body {in_file} differs from {dict(body_segments)}")
    return DeLevaTable(
        rows=rows,
        kinds=kinds,
        reference_stature_m=stature,
        reference_mass_kg=mass,
        endpoints=endpoints,
        citation=citation,
        path=str(p),
    )


def _check_gender(gender: object) -> str:
    if isinstance(gender, str) and gender.strip().lower() in GENDERS:
        return gender.strip().lower()
    raise ParameterError("gender", gender, "'male' or 'female'")


def _check_kind(kind: object, kinds: tuple[str, ...]) -> str:
    if isinstance(kind, str) and kind in kinds:
        return kind
    raise ParameterError("kind", kind, "a de Leva segment kind: " + ", ".join(kinds))


def _check_positive(name: str, value: object, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise ParameterError(name, value, f"a positive number ({unit})")
    v = float(value)
    if not math.isfinite(v) or v <= 0.0:
        raise ParameterError(name, value, f"a finite positive number ({unit})")
    return v


def segment_kinds() -> tuple[str, ...]:
    """Every segment kind of the table (main rows, trunk parts, alternative endpoints)."""
    return load_de_leva_table().kinds


def reference_length_m(kind: str, gender: str) -> float:
    """Mean length of ``kind`` in de Leva's reference subjects of ``gender``, m."""
    return load_de_leva_table().row(kind, gender).length_m


def reference_stature_m(gender: str) -> float:
    """Mean stature of de Leva's (Zatsiorsky-Seluyanov's) subjects: 1.741 m / 1.735 m."""
    return load_de_leva_table().reference_stature_m[_check_gender(gender)]


def reference_mass_kg(gender: str) -> float:
    """Mean body mass of de Leva's (Zatsiorsky-Seluyanov's) subjects: 73.0 kg / 61.9 kg."""
    return load_de_leva_table().reference_mass_kg[_check_gender(gender)]


def segment_mass_fractions(gender: str) -> dict[str, float]:
    """Segment mass / body mass for every kind of the table (see :data:`body_segments`)."""
    g = _check_gender(gender)
    table = load_de_leva_table()
    return {k: table.rows[(k, g)].mass_fraction for k in table.kinds}


def whole_body_mass_fraction(gender: str) -> float:
    """Sum of the fractions over :data:`body_segments`: 1.0 (male), 0.9999 (female)."""
    fractions = segment_mass_fractions(gender)
    return float(sum(fractions[k] * n for k, n in body_segments))


def cylinder_inertia(mass_kg: float, length_m: float, radius_m: float) -> np.ndarray:
    """Inertia of a homogeneous solid cylinder about its centroid, kg·m², ``(3, 3)``.

    The long axis is z: I_zz = m r^2 / 2, I_xx = I_yy = m (3 r^2 + L^2) / 12.
    """
    i_long = mass_kg * radius_m**2 / 2.0
    i_trans = mass_kg * (3.0 * radius_m**2 + length_m**2) / 12.0
    # np.diag([i_trans, i_trans, i_long]) written out (the same array, ~2x faster)
    return np.array([[i_trans, 0.0, 0.0], [0.0, i_trans, 0.0], [0.0, 0.0, i_long]])


def de_leva_inertia(
    kind: str, length_m: float, body_mass_kg: float, gender: str
) -> np.ndarray:
    """de Leva's own inertia about the segment's CoM, kg·m², ``(3, 3)``, segment axes.

    diag(m (r_sag L)^2, m (r_trans L)^2, m (r_long L)^2) with m = fraction x body mass and
    the radii of gyration of table 4 (x sagittal, y transverse, z longitudinal axis).
    """
    row = load_de_leva_table().row(kind, gender)
    length = _check_positive("length_m", length_m, "m")
    body_mass = _check_positive("body_mass_kg", body_mass_kg, "kg")
    m = row.mass_fraction * body_mass
    radii = np.array([row.r_sagittal, row.r_transverse, row.r_longitudinal]) * length
    return np.diag(m * radii**2)


@dataclass(frozen=True, eq=False)
class SegmentParameters:
    """The inertial parameters of one body segment, SI units.

    kind: de Leva segment kind (``thigh``, ``shank``...); gender: ``male`` / ``female``.
    mass_kg: segment mass, kg.
    length_m: segment length (``origin`` to ``end`` endpoint), m.
    com_from_proximal_m: distance of the CoM from the ``origin`` endpoint along the long
        axis, m. ``origin`` is the proximal joint for the limbs, and the cranial end for
        the head (vertex) and the trunk (suprasternale...), as de Leva measures it; the
        distance from the other end is ``length_m - com_from_proximal_m``.
    inertia_com: ``(3, 3)`` kg·m² about the CoM, segment axes, long axis LAST (z, from
        ``origin`` to ``end``); x sagittal (antero-posterior), y transverse.
    radius_m: radius of the homogeneous cylinder of this mass, length and density, m.
    source: where each number comes from, one line for reports.
    mass_fraction, com_fraction: de Leva's fractions used; origin, end: endpoint codes;
    inertia_model: ``"cylinder"`` or ``"de_leva"``; density_kg_m3: cylinder density.
    """

    kind: str
    gender: str
    mass_kg: float
    length_m: float
    com_from_proximal_m: float
    inertia_com: np.ndarray
    radius_m: float
    source: str
    mass_fraction: float = float("nan")
    com_fraction: float = float("nan")
    origin: str = ""
    end: str = ""
    inertia_model: str = "cylinder"
    density_kg_m3: float = DEFAULT_DENSITY_KG_M3

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready values (inertia as a nested list) for model.json."""
        return {
            "kind": self.kind,
            "gender": self.gender,
            "mass_kg": self.mass_kg,
            "length_m": self.length_m,
            "com_from_proximal_m": self.com_from_proximal_m,
            "inertia_com_kg_m2": self.inertia_com.tolist(),
            "radius_m": self.radius_m,
            "mass_fraction": self.mass_fraction,
            "com_fraction": self.com_fraction,
            "origin": self.origin,
            "end": self.end,
            "inertia_model": self.inertia_model,
            "density_kg_m3": self.density_kg_m3,
            "source": self.source,
        }


@lru_cache(maxsize=256)
def _source_text(row: DeLevaRow, how: str) -> str:
    """The report line of :func:`segment_parameters` for ``row`` (its text depends on
    the row and the inertia model only: made once each, not for every segment)."""
    return (
        f"de Leva (1996) table 4, {row.gender} {row.kind} ({row.origin} to {row.end}): "
        f"mass {100 * row.mass_fraction:.2f} % of body mass, CoM at "
        f"{100 * row.com_fraction:.2f} % of length from {row.origin}; inertia: {how}"
    )


def segment_parameters(
    kind: str,
    length_m: float,
    body_mass_kg: float,
    gender: str,
    *,
    density_kg_m3: float = DEFAULT_DENSITY_KG_M3,
    inertia: str = "cylinder",
) -> SegmentParameters:
    """Mass, CoM and inertia of one segment of ``length_m`` (m) in a body of ``body_mass_kg``.

    mass = de Leva's fraction x body mass; CoM at de Leva's fraction of ``length_m`` from
    the ``origin`` endpoint. ``inertia="cylinder"`` (default, the method's model): the
    inertia of a homogeneous cylinder of that mass and length and of density
    ``density_kg_m3`` (kg/m³), whose radius follows as r = sqrt(m / (rho pi L)).
    ``inertia="de_leva"``: de Leva's radii of gyration (:func:`de_leva_inertia`).

    The centroid-versus-CoM offset: a homogeneous cylinder's centroid is at L/2, de Leva's
    CoM is not (e.g. 0.41 L for a male thigh). The cylinder only models how the mass
    spreads about the centre of mass, so its centroidal tensor is used as the inertia
    about de Leva's CoM, without a parallel-axis term. Euler's equations need the
    inertia about the true CoM, which is the smallest over all points: adding m d^2
    (d = |CoM - L/2|) would describe the cylinder about a point that is not its centre of
    mass and over-estimate the rotational inertia, while the offset itself is already
    accounted for where it matters, by placing the mass at de Leva's CoM.
    """
    row = load_de_leva_table().row(kind, gender)
    length = _check_positive("length_m", length_m, "m")
    body_mass = _check_positive("body_mass_kg", body_mass_kg, "kg")
    density = _check_positive("density_kg_m3", density_kg_m3, "kg/m^3")
    if inertia not in ("cylinder", "de_leva"):
        raise ParameterError("inertia", inertia, "'cylinder' or 'de_leva'")
    mass = row.mass_fraction * body_mass
    radius = math.sqrt(mass / (density * math.pi * length))
    if inertia == "cylinder":
        tensor = cylinder_inertia(mass, length, radius)
        how = f"homogeneous cylinder, density {density:g} kg/m^3"
    else:
        tensor = de_leva_inertia(kind, length, body_mass, gender)
        how = "de Leva's radii of gyration"
    tensor.setflags(write=False)
    # SegmentParameters(kind=row.kind, gender=row.gender, ...), every field in order
    return make_frozen(
        SegmentParameters, row.kind, row.gender, mass, length, row.com_fraction * length,
        tensor, radius, _source_text(row, how), row.mass_fraction, row.com_fraction,
        row.origin, row.end, inertia, density)


@dataclass(frozen=True)
class StatureEstimate:
    """A stature estimated from segment lengths.

    stature_m: the estimate, m. per_segment: for each length given (by its key), the
    stature that segment alone implies (length / de Leva's length-to-stature ratio), m.
    method: how it was obtained, one sentence for the report. spread_m: standard
    deviation of the per-segment statures, m (how well the proportions agree).
    """

    stature_m: float
    per_segment: dict[str, float]
    method: str
    spread_m: float = float("nan")


def _kind_of_key(key: str, kinds: tuple[str, ...]) -> str:
    if key in kinds:
        return key
    for suffix in _SIDE_SUFFIXES:
        if key.endswith(suffix) and key[: -len(suffix)] in kinds:
            return key[: -len(suffix)]
    raise ParameterError(
        "lengths", key, "segment kinds, optionally with _r/_l: " + ", ".join(kinds)
    )


def estimate_stature(lengths: Mapping[str, float], gender: str) -> StatureEstimate:
    """Stature (m) from measured segment lengths (m), by de Leva's mean proportions.

    lengths: segment kind -> length, m; a kind may carry a side suffix (``thigh_r``,
    ``thigh_l``) so both sides count as two observations; NaN means "not measured" and is
    skipped. Each segment's reference ratio rho_i = mean length / mean stature of de
    Leva's subjects of ``gender``; the stature H minimises sum_i (l_i - H rho_i)^2, i.e.
    H = sum(l_i rho_i) / sum(rho_i^2), which weights the long (better measured) segments
    most.
    """
    g = _check_gender(gender)
    table = load_de_leva_table()
    keys: list[str] = []
    measured: list[float] = []
    ratios: list[float] = []
    for key, value in lengths.items():
        kind = _kind_of_key(key, table.kinds)
        if isinstance(value, float | np.floating) and math.isnan(value):
            continue
        length = _check_positive(f"lengths[{key!r}]", value, "m")
        keys.append(key)
        measured.append(length)
        ratios.append(table.rows[(kind, g)].length_m / table.reference_stature_m[g])
    if not keys:
        raise ParameterError(
            "lengths", dict(lengths), "at least one measured (finite, positive) segment length"
        )
    lv = np.asarray(measured)
    rho = np.asarray(ratios)
    stature = float(lv @ rho / (rho @ rho))
    per_segment = {k: float(v) for k, v in zip(keys, lv / rho, strict=True)}
    method = (
        f"least-squares scale of de Leva (1996) mean {g} segment lengths (reference "
        f"stature {table.reference_stature_m[g]:.3f} m) to {len(keys)} measured "
        f"segment lengths: {', '.join(keys)}"
    )
    return StatureEstimate(
        stature_m=stature,
        per_segment=per_segment,
        method=method,
        spread_m=float(np.std(lv / rho)),
    )


@dataclass(frozen=True)
class MassEstimate:
    """A body mass estimated from stature: mass_kg (kg), the BMI used (kg/m²), method."""

    mass_kg: float
    method: str
    bmi_kg_m2: float = float("nan")


def estimate_mass(stature_m: float, gender: str) -> MassEstimate:
    """Body mass (kg) from stature (m): the reference subjects' body-mass index x H².

    The BMI is that of de Leva's (Zatsiorsky-Seluyanov's) subjects of ``gender``, mean
    mass / mean stature²: 73.0 / 1.741² = 24.1 kg/m² (male), 61.9 / 1.735² = 20.6 kg/m²
    (female). Assumption: the subject has the build of those young adults; the estimate
    is only as good as that assumption, so a user-given mass always replaces it.
    """
    g = _check_gender(gender)
    h = _check_positive("stature_m", stature_m, "m")
    table = load_de_leva_table()
    bmi = table.reference_mass_kg[g] / table.reference_stature_m[g] ** 2
    method = (
        f"body-mass index of de Leva's (1996) {g} reference subjects "
        f"({table.reference_mass_kg[g]:.1f} kg, {table.reference_stature_m[g]:.3f} m: "
        f"{bmi:.2f} kg/m^2) x stature^2 ({h:.3f} m); assumes the subject's build is theirs"
    )
    return MassEstimate(mass_kg=bmi * h * h, method=method, bmi_kg_m2=bmi)
