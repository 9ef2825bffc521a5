"""The sample project: synthetic captures of the method's table 1, with their ground truth.

Pronost & Dumont (2007), table 1: character 1 (74.0 kg) walking erect twice and bent,
character 2 (69.7 kg) erect and bent.  Here character 1 is a 1.80 m man, character 2 a
1.70 m woman (de Leva's male and female tables: both are exercised).  Each trial is about
three gait cycles of over-ground walking along +X (Z up), from mid-walk to mid-walk,
made by :mod:`~gaitlab.synthesis.sample_gait` (kinematics),
:mod:`~gaitlab.synthesis.sample_physics` (MuJoCo inverse dynamics and the contact model)
and written by :mod:`~gaitlab.synthesis.sample_c3d`: 49 markers (OpenSim gait2354 set)
at 100 Hz, no noise (the markers are exact), four virtual TYPE-2 force plates at 1000 Hz
under four consecutive stances.

The project folder (``sample_data/`` of the repository by default)::

    gaitlab.db, originals/, trials/      the gaitlab project (the five C3D imported, and
                                         the trials derived from them)
    analyses/                            the derived trials' analyses and reports
    truth/<trial>.npz, truth/<trial>.json  ground truth and how each trial was made
    truth/index.json                     the trials, subjects, conventions
    README.md                            what all this is

Ground truth (``truth/<trial>.npz``, every array at the marker rate, lab axes = the C3D's,
SI units, float32 but ``time_s``; written without pickle, read with
``np.load(..., allow_pickle=False)``):
``time_s``; per foot (``right``, ``left``) ``grf_<foot>_n``, ``cop_<foot>_m`` (NaN while
unloaded), ``free_moment_<foot>_nm``, ``load_share_<foot>``; ``grf_total_n``,
``moment_total_nm`` (about the lab origin); ``com_m``, ``com_acceleration_m_s2``;
``pelvis_origin_m``, ``pelvis_rotation``; per joint (hip, knee, ankle, lumbar, shoulder,
elbow, and neck and wrists for the loads) ``joint_centre_<j>_m``, ``joint_force_<j>_n``
and ``joint_moment_<j>_nm`` (parent on child, lab axes, about the joint centre),
``joint_moment_local_<j>_nm`` (child axes) and ``joint_angles_<j>_rad`` (``Ry Rx Rz``);
``root_residual`` (free-joint generalised force left over, N and N·m).

The derived trials (:mod:`~gaitlab.synthesis.sample_derived`): two adaptations and two
resyntheses of the captures, made with the commands' own jobs, so that the database shows
the whole cycle (captures, adaptations, resyntheses).

Regenerating in the same folder gives the same bytes: C3D and truth files (fixed seeds,
rounding before float32, deterministic zip entries), the trials' ``arrays.npz``
(:mod:`gaitlab.database.npz_file`), the project index (a fixed clock, counted folder
tokens and a final ``VACUUM``: :class:`ReproducibleProject`), the derived trials
(deterministic jobs; a resynthesis' machine-dependent speed is left out of its report).
The folder's absolute path is recorded as the imported files' source path.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from gaitlab.capture.model import Capture
from gaitlab.database.atomic import remove_path
from gaitlab.database.npz_file import npz_bytes
from gaitlab.database.project import DB_NAME, Project
from gaitlab.errors import ParameterError, ProjectError
from gaitlab.jobs import Job, Progress
from gaitlab.synthesis.sample_c3d import PlateSpec, plate_analog_labels, plate_channels, write_c3d
from gaitlab.synthesis.sample_character import Character, make_character
from gaitlab.synthesis.sample_derived import DERIVED, SampleDerived, derive_trial, derived_readme
from gaitlab.synthesis.sample_gait import (
    ANGLE_CONVENTIONS,
    JOINTS,
    STYLES,
    GaitMotion,
    build_gait,
    rot_z,
    trial_parameters,
)
from gaitlab.synthesis.sample_physics import Dynamics, build_model, compute_dynamics

__all__ = [
    "GENERATOR_VERSION",
    "CHARACTERS",
    "SampleTrial",
    "TRIALS",
    "MARKER_RATE_HZ",
    "ANALOG_RATE_HZ",
    "TrialResult",
    "generate_trial",
    "ReproducibleProject",
    "default_sample_dir",
    "build_sample_project",
    "load_truth",
    "write_npz",
]

GENERATOR_VERSION = "2"
MARKER_RATE_HZ = 100
ANALOG_RATE_HZ = 1000
N_PLATES = 4
PLATE_LENGTH_M = 0.6
PLATE_WIDTH_M = 0.45
FIXED_TIME = "2026-01-01T00:00:00.000+00:00"

#: The method's two characters: name -> (gender, body mass kg, stature m).
CHARACTERS: dict[str, tuple[str, float, float]] = {
    "character1": ("male", 74.0, 1.80),
    "character2": ("female", 69.7, 1.70),
}


@dataclass(frozen=True)
class SampleTrial:
    """One trial of the sample: its name, whose, which style, the seed of its variation."""

    name: str
    character: str
    style: str
    seed: int
    cycles: float = 3.0


#: The method's table 1 set.
TRIALS: tuple[SampleTrial, ...] = (
    SampleTrial("character1_erect_1", "character1", "erect", 11),
    SampleTrial("character1_erect_2", "character1", "erect", 12),
    SampleTrial("character1_bent", "character1", "bent", 13),
    SampleTrial("character2_erect", "character2", "erect", 21),
    SampleTrial("character2_bent", "character2", "bent", 22),
)


def default_sample_dir() -> Path:
    """``<repository>/sample_data``."""
    return Path(__file__).resolve().parents[2] / "sample_data"


@dataclass(frozen=True, eq=False)
class TrialResult:
    """What :func:`generate_trial` made: the C3D file, its ground truth and a summary."""

    trial: SampleTrial
    c3d_path: Path
    truth: dict[str, np.ndarray]
    info: dict[str, Any]
    character: Character
    motion: GaitMotion
    dynamics: Dynamics
    plates: tuple[PlateSpec, ...]


# --------------------------------------------------------------------------- one trial
def _character(name: str) -> Character:
    gender, mass, stature = CHARACTERS[name]
    return make_character(name, gender, mass, stature)


def _full_stances(motion: GaitMotion, duration: float) -> list[tuple[str, dict[str, float]]]:
    """Stances wholly inside the trial (with 0.1 s to spare), in time order."""
    out = []
    for side in "rl":
        for st in motion.stances(side, 0.0, duration):
            if st["heel_strike"] >= 0.1 and st["toe_off"] <= duration - 0.1:
                out.append((side, st))
    return sorted(out, key=lambda x: x[1]["heel_strike"])


def _plates(motion: GaitMotion, stances) -> tuple[list[PlateSpec], list[tuple[str, int]]]:
    """Up to :data:`N_PLATES` plates under consecutive stances in the middle of the trial,
    each centred under its footprint's sole, shorter than a step so that no foot ever
    lies on two plates."""
    f = motion.foot
    step = motion.S / 2.0
    length = min(PLATE_LENGTH_M, step - 0.04)
    take = stances
    if len(take) > N_PLATES:
        first = (len(take) - N_PLATES) // 2
        take = take[first:first + N_PLATES]
    plates, owners = [], []
    for i, (side, st) in enumerate(take):
        k = int(st["cycle"])
        mid = np.array([0.5 * (f.heel_x + f.toe_x), 0.0, f.sole_z])
        centre = motion.footprint(side, np.array([k]))[0] + rot_z(motion.yaw[side]) @ mid
        plates.append(PlateSpec(f"FP{i + 1}", (round(float(centre[0]), 4), 0.0, 0.0),
                                round(length, 4), PLATE_WIDTH_M))
        owners.append((side, k))
    return plates, owners


def _check_plates(motion: GaitMotion, plates, owners, t: np.ndarray) -> None:
    """Every stance's sole lies on its own plate only, whole; no other foot comes down on
    it (the owner may be low over it just before its heel strike and after toe off)."""
    corners = motion.character.foot.sole_corners()
    duty = motion.params.style.duty
    for side in "rl":
        rot, ankle = motion.foot_pose(side, t)
        k, u = motion.foot_phase(side, t)
        on = motion.load_share(side, t) > 0
        sole = ankle[:, None, :] + np.einsum("nij,mj->nmi", rot, corners)
        low = np.any(sole[..., 2] < 0.005, axis=1)  # a sole corner on the floor
        for plate, (o_side, o_k) in zip(plates, owners, strict=True):
            inside = plate.contains(sole)
            own = (side == o_side) & ((k == o_k) | ((k == o_k - 1) & (u >= duty)))
            stance = own & on & (k == o_k)
            if not np.all(inside[stance]):
                raise ValueError(f"{plate.name}: the {side} foot's sole leaves the plate")
            if np.any(low & np.any(inside, axis=1) & ~own):
                raise ValueError(f"{plate.name}: a foot it does not belong to comes down on it")


def _events(motion: GaitMotion, duration: float) -> list[tuple[str, str, float]]:
    ev = []
    for side, context in (("r", "Right"), ("l", "Left")):
        for st in motion.stances(side, 0.0, duration):
            for key, label in (("heel_strike", "Foot Strike"), ("toe_off", "Foot Off")):
                if 0.0 <= st[key] < duration:
                    ev.append((label, context, round(st[key], 6)))
    return sorted(ev, key=lambda e: (e[2], e[1], e[0]))


def _sole_checks(motion: GaitMotion, t: np.ndarray) -> dict[str, float]:
    """Largest stance slide (m) of the contact line a foot rolls about, per stance, and the
    deepest any sole corner goes below the floor (m, positive = penetration)."""
    corners = motion.character.foot.sole_corners()
    st = motion.params.style
    slide, depth = 0.0, 0.0
    for side in "rl":
        rot, ankle = motion.foot_pose(side, t)
        k, u = motion.foot_phase(side, t)
        sole = ankle[:, None, :] + np.einsum("nij,mj->nmi", rot, corners)
        depth = max(depth, float(-sole[..., 2].min()))
        stance = u < st.duty
        # heel corners are fixed until heel off, toe corners from foot flat on
        for cols, lo, hi in (([0, 1], 0.0, st.heel_off), ([2, 3], st.foot_flat, st.duty)):
            for kk in np.unique(k[stance]):
                m = (k == kk) & (u >= lo) & (u < hi)
                if m.sum() > 1:
                    p = sole[m][:, cols, :2]
                    slide = max(slide, float(np.max(np.linalg.norm(p - p[:1], axis=-1))))
    return {"stance_slide_m": slide, "sole_penetration_m": max(depth, 0.0)}


def _angular_momentum_rms(motion: GaitMotion) -> dict[str, float]:
    """RMS over one gait cycle of the whole-body angular momentum about the centre of mass
    (kg·m²/s) about the lab's x (roll), y (pitch) and z (yaw) axes."""
    t = np.arange(400) / 400.0 * motion.T
    _, ang = motion.angular_momentum(t)
    rms = np.sqrt(np.mean(ang**2, axis=0))
    return {axis: round(float(v), 4) for axis, v in zip("xyz", rms, strict=True)}


def generate_trial(trial: SampleTrial, folder: str | Path, *,
                   cycles: float | None = None) -> TrialResult:
    """Make ``trial``: its motion, physics, C3D file (``folder/<name>.c3d``) and truth.

    cycles: override the trial's length in gait cycles (shorter trials for tests).
    """
    if trial.character not in CHARACTERS:
        raise ParameterError("character", trial.character, "one of " + ", ".join(CHARACTERS))
    if trial.style not in STYLES:
        raise ParameterError("style", trial.style, "one of " + ", ".join(STYLES))
    character = _character(trial.character)
    params = trial_parameters(STYLES[trial.style], character, seed=trial.seed)
    motion = build_gait(character, params)
    n_cycles = trial.cycles if cycles is None else float(cycles)
    n_frames = int(round(n_cycles * params.period_s * MARKER_RATE_HZ))
    ratio = ANALOG_RATE_HZ // MARKER_RATE_HZ
    t_frames = np.arange(n_frames) / MARKER_RATE_HZ
    t_analog = np.arange(n_frames * ratio) / ANALOG_RATE_HZ
    duration = n_frames / MARKER_RATE_HZ
    dyn = compute_dynamics(build_model(character), motion, t_analog)
    pose = motion.pose(t_frames)
    markers = motion.markers(pose)

    stances = _full_stances(motion, duration)
    plates, owners = _plates(motion, stances)
    _check_plates(motion, plates, owners, t_analog)
    analogs = np.zeros((t_analog.size, 6 * len(plates)))
    feet = {"r": "right", "l": "left"}
    for i, (plate, (side, k)) in enumerate(zip(plates, owners, strict=True)):
        kk, _ = motion.foot_phase(side, t_analog)
        mine = (kk == k) & (dyn.load_share[feet[side]] > 0)
        force = np.where(mine[:, None], dyn.foot_force[feet[side]], 0.0)
        cop = np.where(mine[:, None], dyn.foot_cop[feet[side]], np.nan)
        free = np.where(mine[:, None], dyn.foot_free_moment[feet[side]], 0.0)
        analogs[:, 6 * i:6 * i + 6] = plate_channels(plate, force, cop, free)
    labels_a, units_a = plate_analog_labels(len(plates))

    gender, mass, stature = CHARACTERS[trial.character]
    description = (
        f"SYNTHETIC capture made by gaitlab (sample generator v{GENERATOR_VERSION}), not a "
        f"recording: {trial.character} ({gender}, {mass} kg, {stature} m) walking {trial.style}"
        f", seed {trial.seed}; plate forces from MuJoCo inverse dynamics of the motion")
    path = Path(folder) / f"{trial.name}.c3d"
    write_c3d(
        path,
        markers_m=markers,
        labels=[mk.label for mk in character.markers],
        descriptions=[f"virtual marker, {mk.description} ({mk.segment})"
                      for mk in character.markers],
        marker_rate_hz=MARKER_RATE_HZ,
        analogs=analogs,
        analog_labels=labels_a,
        analog_units=units_a,
        analog_rate_hz=ANALOG_RATE_HZ,
        plates=plates,
        subject=(trial.character, mass, stature),
        events=_events(motion, duration),
        info={"DESCRIPTION": description, "GENERATOR": f"gaitlab.synthesis {GENERATOR_VERSION}",
              "TRIAL": trial.name, "CHARACTER": trial.character, "STYLE": trial.style,
              "SEED": int(trial.seed)},
    )

    every = slice(None, None, ratio)
    truth: dict[str, np.ndarray] = {"time_s": t_frames}
    for foot in ("right", "left"):
        truth[f"grf_{foot}_n"] = dyn.foot_force[foot][every]
        truth[f"cop_{foot}_m"] = dyn.foot_cop[foot][every]
        truth[f"free_moment_{foot}_nm"] = dyn.foot_free_moment[foot][every]
        truth[f"load_share_{foot}"] = dyn.load_share[foot][every]
    truth["grf_total_n"] = dyn.total_force[every]
    truth["moment_total_nm"] = dyn.total_moment[every]
    truth["com_m"] = dyn.com[every]
    truth["com_acceleration_m_s2"] = dyn.com_acceleration[every]
    truth["pelvis_origin_m"] = pose.origin["pelvis"]
    truth["pelvis_rotation"] = pose.rotation["pelvis"]
    child = dict(JOINTS) | {"neck": "head", "wrist_r": "hand_r", "wrist_l": "hand_l"}
    for j, seg in child.items():
        truth[f"joint_centre_{j}_m"] = pose.origin[seg]
        truth[f"joint_force_{j}_n"] = dyn.joint_force[j][every]
        truth[f"joint_moment_{j}_nm"] = dyn.joint_moment[j][every]
    for j, _ in JOINTS:
        truth[f"joint_moment_local_{j}_nm"] = dyn.joint_moment_local[j][every]
        truth[f"joint_angles_{j}_rad"] = dyn.joint_angles[j][every]
    truth["root_residual"] = dyn.root_residual[every]

    weight = dyn.mass_kg * 9.81
    com_force = dyn.mass_kg * (dyn.com_acceleration - np.array([0.0, 0.0, -9.81]))
    info = {
        "trial": trial.name, "character": trial.character, "style": trial.style,
        "seed": trial.seed, "generator_version": GENERATOR_VERSION,
        "description": description,
        "c3d_file": path.name,
        "c3d_sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
        "frames": n_frames, "marker_rate_hz": MARKER_RATE_HZ,
        "analog_rate_hz": ANALOG_RATE_HZ, "duration_s": duration,
        "subject": {"name": trial.character, "gender": gender, "mass_kg": mass,
                    "height_m": stature, "model_mass_kg": dyn.mass_kg},
        "gait": params.to_dict(),
        "character_model": character.to_dict(),
        "plates": [{"name": p.name, "centre_m": list(p.centre), "length_m": p.length_m,
                    "width_m": p.width_m, "origin_m": p.origin().tolist(),
                    "foot": feet[side], "cycle": k}
                   for p, (side, k) in zip(plates, owners, strict=True)],
        "events": [list(e) for e in _events(motion, duration)],
        "angle_conventions": {j: {"components": c, "factors_on_y_x_z": list(f)}
                              for j, (c, f) in ANGLE_CONVENTIONS.items()},
        "checks": {
            "root_residual_force_max_n": float(np.abs(dyn.root_residual[:, :3]).max()),
            "root_residual_moment_max_nm": float(np.abs(dyn.root_residual[:, 3:]).max()),
            "grf_minus_m_a_g_max_n": float(np.abs(com_force - dyn.total_force).max()),
            "feet_sum_minus_total_max_n": float(np.abs(
                dyn.foot_force["right"] + dyn.foot_force["left"] - dyn.total_force).max()),
            "cop_outside_sole_max_m": dict(dyn.cop_outside_m),
            "friction_ratio_max": dict(dyn.friction_ratio),
            "peak_vertical_grf_bw": float(np.max([dyn.foot_force[f][:, 2].max()
                                                  for f in ("right", "left")]) / weight),
            **_sole_checks(motion, t_analog),
            "angular_momentum_rms_kg_m2_s": _angular_momentum_rms(motion),
        },
        "notes": list(motion.notes),
    }
    return TrialResult(trial, path, truth, info, character, motion, dyn, tuple(plates))


# --------------------------------------------------------------------------- files
def write_npz(path: str | Path, arrays: Mapping[str, np.ndarray]) -> None:
    """Deterministic compressed ``.npz`` (see :mod:`gaitlab.database.npz_file`)."""
    Path(path).write_bytes(npz_bytes(arrays))


def _compact(truth: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The truth as stored: time in float64, everything else in float32 (7 significant
    digits: far below any tolerance a comparison with measured data needs)."""
    return {k: (v if k == "time_s" else np.asarray(v, dtype=np.float32))
            for k, v in truth.items()}


def _json_bytes(value: Any) -> bytes:
    return (json.dumps(value, indent=1, sort_keys=True, allow_nan=False) + "\n").encode()


def load_truth(project_dir: str | Path, trial: str) -> tuple[dict[str, np.ndarray], dict]:
    """The ground truth of ``trial`` in a sample project: (arrays, info)."""
    root = Path(project_dir) / "truth"
    with np.load(root / f"{trial}.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    return arrays, json.loads((root / f"{trial}.json").read_text(encoding="utf-8"))


# --------------------------------------------------------------------------- project
class ReproducibleProject(Project):
    """A :class:`Project` whose timestamps are fixed and whose folder tokens count up, so
    that building the same project twice gives the same index."""

    clock = staticmethod(lambda: FIXED_TIME)

    def new_token(self) -> str:
        self._tokens = getattr(self, "_tokens", 0) + 1
        return f"{self._tokens:012d}"

    def recorded_path(self, path: Path) -> str:
        """Files made inside the project (its staging folder) are recorded relative to
        its root, so that the index does not depend on where the project is built."""
        try:
            return path.absolute().relative_to(self.root.absolute()).as_posix()
        except ValueError:
            return super().recorded_path(path)

    def read_capture(self, path: Path) -> Capture:
        """:func:`gaitlab.io.read_capture`, the capture's source named as
        :meth:`recorded_path` records it."""
        from gaitlab.io import read_capture

        cap = read_capture(path)
        return replace(cap, metadata=replace(cap.metadata,
                                             source_path=self.recorded_path(Path(path))))

    def compact(self) -> None:
        """Rewrite the database file from its content alone (SQLite's ``VACUUM``), so
        that its bytes do not depend on how earlier writes left its pages (a row
        replaced by a shorter one: a resynthesis' report without its speed)."""
        self.conn.execute("VACUUM")


def _readme(results: list[TrialResult]) -> str:
    rows = "\n".join(
        f"| {r.trial.name} | {r.trial.character} | {r.trial.style} | {r.trial.seed} | "
        f"{r.info['gait']['speed_m_s']:.2f} | {r.info['gait']['period_s']:.3f} | "
        f"{r.info['frames']} | {len(r.plates)} |" for r in results)
    chars = "\n".join(f"| {n} | {g} | {m} | {h} |" for n, (g, m, h) in CHARACTERS.items())
    moments = "\n".join(
        f"| {r.trial.name} | " + " | ".join(
            f"{r.info['checks']['angular_momentum_rms_kg_m2_s'][a]:.2f}" for a in "xyz")
        + f" | {100 * max(r.info['checks']['cop_outside_sole_max_m'].values()):.1f} |"
        for r in results)
    return f"""# gaitlab sample project (SYNTHETIC data)

Everything here is **made by gaitlab** (`gaitlab sample` regenerates it bit for bit);
nothing is a recording.  The C3D files say so too (`GAITLAB:SYNTHETIC = 1`,
`GAITLAB:DESCRIPTION`).  The set is the method's table 1 (Pronost & Dumont 2007):

| character | gender | mass (kg) | height (m) |
|---|---|---|---|
{chars}

| trial | character | style | seed | speed (m/s) | cycle (s) | frames | plates |
|---|---|---|---|---|---|---|---|
{rows}

* markers: the OpenSim gait2354 full-body set (49), exact (no noise), 100 Hz, mm;
* force plates: four virtual TYPE-2 plates (0.6 x 0.45 m at most) in the floor under four
  consecutive stances, 1000 Hz; each plate carries one foot, whole;
* lab axes: X forward (walking direction), Y left, Z up; the floor is z = 0;
* the plate forces come from MuJoCo's inverse dynamics of the generating body (de Leva
  1996 masses, cylinders' inertias), not from gaitlab's estimator; the joint torques in
  `truth/` are MuJoCo's with those foot loads applied (free-joint residual ~1e-12).

`truth/<trial>.npz` (marker rate, SI, lab axes; `np.load(..., allow_pickle=False)`)
holds the ground truth: per-foot GRF, centre of pressure and free moment, the total
wrench, the centre of mass and its acceleration, the pelvis pose, every joint's centre,
force and moment (parent on child, about the joint centre) and angles.  `truth/<trial>.json`
says how the trial was made (character model, gait parameters, plates, events, checks).

The gait is counter-balanced: arms swing opposite the legs, the thorax counter-rotates
against the pelvis and pitches a little at twice the stride frequency, and the centre of
mass's surge and sway are those that put the centre of pressure the motion needs on the
contact model's path along each foot (heel to toe).  The whole-body angular momentum
about the centre of mass stays in the range of measured walking (RMS over a cycle about
the lab's x / y / z axes, kg·m²/s), and the centre of pressure under the foot, within a
few centimetres of the sole's outline (the farthest it strays outside, cm):

| trial | roll (x) | pitch (y) | yaw (z) | COP outside the sole (cm) |
|---|---|---|---|---|
{moments}

Known limit: the foot is one rigid segment rolling about its heel line and its toe tip
(no toe joint), so its metatarsal heads leave the floor earlier than a real forefoot's,
and a kinematic contact detector finds toe off early; ankle moments peak above measured
values.  The data stay exactly consistent with the motion (see `checks` in each
`truth/<trial>.json`).
"""


def build_sample_project(out: str | Path | None = None, *, force: bool = False,
                         trials: tuple[SampleTrial, ...] = TRIALS,
                         cycles: float | None = None,
                         derived: tuple[SampleDerived, ...] | None = None,
                         ) -> Job[dict[str, Any]]:
    """Build the sample project in ``out`` (default :func:`default_sample_dir`).

    derived: the trials derived from the captures (default
    :data:`~gaitlab.synthesis.sample_derived.DERIVED` when ``trials`` is the whole set,
    else none); each one's parent must be among ``trials``.

    ``out`` must be new or empty; with ``force`` an existing gaitlab project there is
    replaced (a folder that is not a project is never removed).  Yields
    :class:`~gaitlab.jobs.Progress`; returns a summary (trials, files, checks).
    """
    if derived is None:
        derived = DERIVED if trials == TRIALS else ()
    names = {t.name for t in trials}
    for d in derived:
        if d.parent not in names:
            raise ParameterError("derived trial parent", d.parent,
                                 "one of the sample's trials: " + ", ".join(sorted(names)))
    root = Path(out) if out is not None else default_sample_dir()
    root = root.absolute()
    if root.exists() and any(root.iterdir()):
        if not force:
            raise ProjectError(f"{root}: exists and is not empty (use --force to replace a "
                               "sample project)")
        if not (root / DB_NAME).is_file():
            raise ProjectError(f"{root}: not a gaitlab project; refusing to replace it")
        remove_path(root)
    # progress: a capture counts 1, an adaptation 1, a resynthesis 3 (measured shares)
    weights = [1.0] * len(trials) + [3.0 if d.method == "resynthesize" else 1.0
                                     for d in derived]
    total = sum(weights) + 1.0
    done = np.concatenate([[0.0], np.cumsum(weights)]) / total
    yield Progress(0.0, "creating the project")
    project = ReproducibleProject.create(root, name="gaitlab sample (synthetic)")
    staging = root / ".staging"
    results: list[TrialResult] = []
    try:
        for name, (gender, mass, height) in CHARACTERS.items():
            if any(t.character == name for t in trials):
                project.add_subject(name, gender=gender, mass_kg=mass, height_m=height)
        staging.mkdir()
        truth_dir = root / "truth"
        truth_dir.mkdir()
        for i, trial in enumerate(trials):
            yield Progress(float(done[i]), f"{trial.name}: motion, physics, C3D")
            res = generate_trial(trial, staging, cycles=cycles)
            rec = project.import_capture_file(res.c3d_path, read=project.read_capture,
                                              subject=trial.character,
                                              name=trial.name)
            for tag in ("synthetic", trial.style, trial.character):
                project.add_tag(rec, tag)
            stored = project.load_capture(rec)
            res.info["import"] = _read_back(stored, res)
            write_npz(truth_dir / f"{trial.name}.npz", _compact(res.truth))
            (truth_dir / f"{trial.name}.json").write_bytes(_json_bytes(res.info))
            results.append(res)
        made: list[dict[str, Any]] = []
        for k, spec in enumerate(derived, start=len(trials)):
            yield Progress(float(done[k]), f"{spec.name}: {spec.method}")
            made.append((yield from derive_trial(project, spec, float(done[k]),
                                                 float(done[k + 1]))))
        index = {
            "generator_version": GENERATOR_VERSION,
            "method": "Pronost & Dumont (2007) table 1",
            "subjects": {n: {"gender": g, "mass_kg": m, "height_m": h}
                         for n, (g, m, h) in CHARACTERS.items()},
            "trials": [{"name": r.trial.name, "character": r.trial.character,
                        "style": r.trial.style, "seed": r.trial.seed,
                        "c3d_sha256": r.info["c3d_sha256"]} for r in results],
            "derived": made,
            "axes": "lab: X forward, Y left, Z up (the C3D's); SI units",
        }
        (truth_dir / "index.json").write_bytes(_json_bytes(index))
        (root / "README.md").write_text(_readme(results) + derived_readme(made),
                                        encoding="utf-8")
        project.compact()
    finally:
        project.close()
        if staging.exists():
            remove_path(staging)
    yield Progress(1.0, "done")
    return {"root": str(root), "trials": [r.info for r in results], "derived": made}


def _read_back(capture, res: TrialResult) -> dict[str, Any]:
    """How the imported capture reads back against the truth (plates: force and COP)."""
    out: dict[str, Any] = {
        "synthetic": bool(capture.metadata.synthetic),
        "vertical_axis": capture.lab_frame.vertical_axis if capture.lab_frame else None,
        "progression_axis": capture.lab_frame.progression_axis if capture.lab_frame else None,
        "warnings": list(capture.warnings),
    }
    feet = {"r": "right", "l": "left"}
    worst_f, worst_cop = 0.0, 0.0
    dyn = res.dynamics
    motion = res.motion
    for plate, spec in zip(capture.force_plates, res.info["plates"], strict=True):
        side = "r" if spec["foot"] == "right" else "l"
        kk, _ = motion.foot_phase(side, dyn.time)
        mine = (kk == spec["cycle"]) & (dyn.load_share[feet[side]] > 0)
        want = np.where(mine[:, None], dyn.foot_force[feet[side]], 0.0)
        worst_f = max(worst_f, float(np.abs(plate.force - want).max()))
        ok = np.isfinite(plate.cop[:, 0]) & mine
        if ok.any():
            worst_cop = max(worst_cop, float(np.abs(
                plate.cop[ok, :2] - dyn.foot_cop[feet[side]][ok, :2]).max()))
    out["plate_force_error_max_n"] = worst_f
    out["plate_cop_error_max_m"] = worst_cop
    return out
