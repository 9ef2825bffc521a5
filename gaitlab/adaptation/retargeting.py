"""Retargeting: the same joint-angle motion on another morphology (method, section 6.2).

:func:`retarget` is a pure function of a :class:`~gaitlab.adaptation.motion.Motion` and
:class:`~gaitlab.adaptation.parameters.RetargetParameters`:

1. **Lengths.**  Each segment gets a factor: the global ``scale`` for all; the
   ``femur_tibia`` ratio splits each leg's hip-to-ankle length into thigh and shank
   (the leg's length kept); the ``upper_lower`` ratio trades length between the upper
   body (trunk and head, with the arms) and the lower body (pelvis, thighs, shanks, with
   the feet), their sum kept.  A segment's factor scales its points (joint centres of its
   children, its end points, its attached markers), so the skeleton's DH parameters are
   rebuilt from the new geometry (:func:`gaitlab.model.skeleton.build_skeleton`).
2. **Structure.**  38 -> 26: knees, ankles and elbows become pins about their rest
   frame's flexion axis (their adduction and rotation dropped); 26 -> 38: they become
   spherical with zero adduction and rotation (the same motion exactly).
3. **Root.**  The root's trajectory follows the new leg length: positions scale by the
   lower body's factor about the point on the floor under the pelvis's first position,
   so a stance foot that rested on the floor still does, and the ground (a treadmill
   belt) moves that much faster.
4. **Feet.**  Where the original's feet touch the ground, their transformed path is the
   target of :func:`gaitlab.adaptation.foot_planting.plant_feet` (inverse kinematics of
   the legs and the root's height), drift relative to the ground removed while the foot
   is flat (``plant="lock"``) and lifted where it would sink.
5. **Body.**  Masses, centres of mass and inertias come from de Leva's tables on the new
   segment lengths (:func:`gaitlab.model.body_model.build_body_model`), for the user's
   mass or, by default, the character's mass times (new stature / stature)^2 (the
   tables' body-mass index; ``mass_rule``).

Neutral parameters return the motion itself.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from gaitlab.adaptation.foot_planting import plant_feet, transformed_targets
from gaitlab.adaptation.motion import Motion
from gaitlab.adaptation.parameters import RetargetParameters, changed
from gaitlab.model.body_model import BodyModel, Subject, build_body_model
from gaitlab.model.skeleton import Skeleton, build_skeleton

__all__ = [
    "LOWER_BODY",
    "UPPER_BODY",
    "body_lengths",
    "segment_factors",
    "scale_skeleton",
    "change_structure",
    "new_body",
    "retarget",
]

#: Segments of the lower and the upper body (the upper/lower ratio).
LOWER_BODY = ("pelvis", "thigh_r", "shank_r", "foot_r", "thigh_l", "shank_l", "foot_l")
UPPER_BODY = ("trunk", "head", "upper_arm_r", "forearm_r", "hand_r", "upper_arm_l",
              "forearm_l", "hand_l")

#: Joints whose kind differs between the 38 and the 26 structure.
_STRUCTURAL = ("knee_r", "knee_l", "ankle_r", "ankle_l", "elbow_r", "elbow_l")


def _norm(v) -> float:
    return float(np.linalg.norm(np.asarray(v, float)))


def body_lengths(skeleton: Skeleton) -> dict[str, float]:
    """Lengths between joint centres (m): thigh/shank per side, pelvis, trunk, head,
    ``upper`` (trunk + head), ``lower`` (pelvis + mean thigh + shank)."""
    ep = skeleton.end_points
    out: dict[str, float] = {}
    for s in ("r", "l"):
        out[f"thigh_{s}"] = _norm(ep[f"thigh_{s}"][f"knee_{s}"])
        out[f"shank_{s}"] = _norm(ep[f"shank_{s}"][f"ankle_{s}"])
    pel = ep["pelvis"]
    mid_hip = 0.5 * (np.asarray(pel["hip_r"]) + np.asarray(pel["hip_l"]))
    out["pelvis"] = _norm(np.asarray(pel["lumbar"]) - mid_hip)
    out["trunk"] = _norm(ep["trunk"]["neck"])
    out["head"] = _norm(ep["head"]["head_top"]) if "head_top" in ep.get("head", {}) else 0.0
    out["upper"] = out["trunk"] + out["head"]
    legs = 0.5 * (out["thigh_r"] + out["shank_r"] + out["thigh_l"] + out["shank_l"])
    out["lower"] = out["pelvis"] + legs
    return out


def segment_factors(skeleton: Skeleton, params: RetargetParameters) -> dict[str, float]:
    """The length factor of every segment for ``params`` (see the module docstring)."""
    f = {seg: float(params.scale) for seg in skeleton.segments}
    lengths = body_lengths(skeleton)
    if params.femur_tibia is not None:
        r = params.femur_tibia
        for s in ("r", "l"):
            t, sh = lengths[f"thigh_{s}"], lengths[f"shank_{s}"]
            leg = t + sh
            f[f"thigh_{s}"] *= (leg * r / (1.0 + r)) / t
            f[f"shank_{s}"] *= (leg / (1.0 + r)) / sh
    if params.upper_lower is not None:
        u, lo = lengths["upper"], lengths["lower"]
        new_lo = (u + lo) / (1.0 + params.upper_lower)
        fu, fl = params.upper_lower * new_lo / u, new_lo / lo
        for seg in skeleton.segments:
            f[seg] *= fl if seg in LOWER_BODY else fu if seg in UPPER_BODY else 1.0
    return f


def scale_skeleton(skeleton: Skeleton, factors: dict[str, float], note: str = "") -> Skeleton:
    """The skeleton with each segment's geometry times its factor (angles unchanged)."""
    joints = []
    for j in skeleton.joints:
        k = factors.get(j.parent, 1.0) if j.parent is not None else 1.0
        joints.append(replace(j, offset=np.asarray(j.offset, float) * k))
    points = {seg: {name: np.asarray(p, float) * factors.get(seg, 1.0)
                    for name, p in pts.items()}
              for seg, pts in skeleton.end_points.items()}
    lengths = {seg: v * factors.get(seg, 1.0) for seg, v in skeleton.lengths.items()}
    notes = tuple(skeleton.notes) + ((note,) if note else ())
    return build_skeleton(skeleton.structure, joints, points, lengths,
                          skeleton.geometry_source, notes)


def change_structure(skeleton: Skeleton, q: np.ndarray, structure: int
                     ) -> tuple[Skeleton, np.ndarray]:
    """The skeleton in the other structure and the motion's dofs on it.

    Knees, ankles and elbows that are not riding become pins (26) about the rest frame's
    z (flexion) or balls (38); a pin keeps the ball's first (flexion) angle, a new ball
    gets zero adduction and rotation.
    """
    if structure == skeleton.structure:
        return skeleton, q
    joints = []
    for j in skeleton.joints:
        if j.name in _STRUCTURAL and j.kind in ("pin", "ball") and not j.riding:
            kind = j.spec.kind(structure) if j.spec is not None else j.kind
            coords = ((f"{j.name}.rz",) if kind == "pin"
                      else (f"{j.name}.rz", f"{j.name}.rx", f"{j.name}.ry"))
            j = replace(j, kind=kind, coordinates=coords)
        joints.append(j)
    note = f"structure changed from {skeleton.structure} to {structure} dofs by retargeting"
    new = build_skeleton(structure, joints, skeleton.end_points, skeleton.lengths,
                         skeleton.geometry_source, tuple(skeleton.notes) + (note,))
    old = {c: i for i, c in enumerate(skeleton.coordinates)}
    q_new = np.zeros((q.shape[0], new.n_dof))
    for i, c in enumerate(new.coordinates):
        if c in old:
            q_new[:, i] = q[:, old[c]]
    return new, q_new


def new_body(motion: Motion, skeleton: Skeleton, stature_factor: float,
             params: RetargetParameters) -> BodyModel:
    """de Leva's segments on the new lengths, for the new stature and mass."""
    sub = motion.body.subject
    h = sub.stature_m * stature_factor
    gender = params.gender or sub.gender
    if params.mass_kg is not None:
        m, src = float(params.mass_kg), "user (retargeting)"
    elif params.mass_rule == "keep":
        m, src = sub.mass_kg, "the character's mass, kept (retargeting)"
    elif params.mass_rule == "cube":
        m = sub.mass_kg * stature_factor**3
        src = "the character's mass x (stature ratio)^3: same density and build (retargeting)"
    else:
        m = sub.mass_kg * stature_factor**2
        src = ("the character's mass x (stature ratio)^2: de Leva's reference body-mass "
               "index kept (retargeting)")
    subject = Subject(h, f"{sub.stature_source}; x {stature_factor:.4g} (retargeting)", m,
                      src, gender, sub.gender_source if gender == sub.gender else "user",
                      ())
    heel = {seg: np.asarray(pts["heel"], float) for seg, pts in skeleton.end_points.items()
            if "heel" in pts and np.isfinite(pts["heel"]).all()}
    return build_body_model(skeleton, subject, heel)


def retarget(motion: Motion, params: RetargetParameters) -> Motion:
    """``motion`` on the morphology ``params`` describes (see the module docstring)."""
    if params.is_neutral:
        return motion
    skel = motion.skeleton
    q = np.array(motion.q, dtype=float)
    factors = segment_factors(skel, params)
    morph = params.changes_morphology
    if morph:
        skel = scale_skeleton(skel, factors, f"retargeted: {_describe(params)}")
    structure_changed = params.structure is not None and params.structure != skel.structure
    if structure_changed:
        skel, q = change_structure(skel, q, params.structure)
    # root and ground follow the lower body's (the pelvis's) factor
    k = factors.get("pelvis", 1.0)
    col = {c: i for i, c in enumerate(skel.coordinates)}
    t_cols = [col["root.tx"], col["root.ty"], col["root.tz"]]
    centre = np.array([q[0, t_cols[0]], q[0, t_cols[1]], motion.ground_z])

    def transform(p: np.ndarray) -> np.ndarray:
        if k == 1.0:
            return np.asarray(p, float)
        return centre + k * (np.asarray(p, float) - centre)

    q[:, t_cols] = transform(q[:, t_cols])
    heights = {s: {name: v * factors.get(f"foot_{s[0]}", 1.0) for name, v in h.items()}
               for s, h in motion.contact_heights.items()}
    gv = np.asarray(motion.ground_velocity, float) * k
    stature_factor = float(params.scale)
    if morph or params.mass_kg is not None or params.gender is not None:
        body = new_body(motion, skel, stature_factor, params)
    else:
        body = motion.body
    markers = {lab: (seg, np.asarray(loc, float) * factors.get(seg, 1.0))
               for lab, (seg, loc) in motion.markers.items()}
    foot = float(np.mean([factors.get(f"foot_{s}", 1.0) for s in ("r", "l")]))
    moved = motion.with_(skeleton=skel, q=q, body=body, ground_velocity=gv,
                         size=motion.size * foot,
                         contact_heights=heights, markers=markers,
                         history=motion.history + (params.to_dict(),),
                         notes=motion.notes + (f"retargeted: {_describe(params)}",))
    similar = len(set(np.round(list(factors.values()), 12))) <= 1
    if similar and not structure_changed and params.plant == "preserve":
        return moved  # a similarity moves the feet exactly where the targets are
    feet = {s: factors.get(f"foot_{s[0]}", 1.0) for s in ("right", "left")}
    targets = transformed_targets(motion, transform, heights, gv, motion.ground_z,
                                  mode=params.plant, foot_scale=feet, lift=True)
    planted, _ = plant_feet(moved, targets)
    return planted


#: How each changed parameter reads in a retargeted motion's notes.
_LABEL = {"scale": "scale x{:g}", "femur_tibia": "femur/tibia {:g}",
          "upper_lower": "upper/lower {:g}", "structure": "{} dofs", "mass_kg": "mass {:g} kg",
          "gender": "{}"}


def _describe(params: RetargetParameters) -> str:
    return ", ".join(_LABEL[name].format(value) for name, value in changed(params)
                     if name in _LABEL) or "unchanged"

