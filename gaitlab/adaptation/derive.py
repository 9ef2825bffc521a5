"""Adapted motions as derived trials of a project: the functions the CLI and the app call.

* :func:`motion_of_trial` -- a trial's capture analysed (joint angles, body model) into a
  :class:`~gaitlab.adaptation.motion.Motion`;
* :func:`adapt` -- blend, retarget and interpolate a motion (a pure function of the
  motions and the parameters);
* :func:`create_derived_trial` -- the whole job (a generator of
  :class:`~gaitlab.jobs.Progress`): analyse the parent (and the blend's other trial),
  adapt, store the result as a ``retargeted`` or ``interpolated`` trial with its parents
  and parameters (its capture: the virtual markers), analyse its dynamics and validity,
  and store that analysis (joint angles, estimated GRF, validity, a C3D of the virtual
  markers) with the trial.
"""

from __future__ import annotations

import dataclasses
import json
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gaitlab.adaptation.dynamics import MotionDynamics, analyse_motion
from gaitlab.adaptation.export import (
    virtual_capture,
    write_c3d,
    write_grf_motion,
    write_opensim_motion,
)
from gaitlab.adaptation.interpolation import blend as blend_motions
from gaitlab.adaptation.interpolation import interpolate
from gaitlab.adaptation.motion import Motion
from gaitlab.adaptation.parameters import (
    BlendParameters,
    InterpolationParameters,
    RetargetParameters,
    changed,
)
from gaitlab.adaptation.retargeting import retarget
from gaitlab.errors import ParameterError
from gaitlab.jobs import Job, Progress

__all__ = [
    "DerivedTrial",
    "analysis_settings",
    "motion_of_capture",
    "motion_of_trial",
    "adapt",
    "derived_kind",
    "derived_parameters",
    "create_derived_trial",
]


@dataclass(frozen=True, eq=False)
class DerivedTrial:
    """What :func:`create_derived_trial` made: the trial's record, the adapted motion,
    its dynamics (support, GRF, validity) and the stored analysis's record."""

    record: Any
    motion: Motion
    dynamics: MotionDynamics
    analysis: Any


def analysis_settings(**kwargs: Any):
    """:class:`~gaitlab.analysis.analyze.AnalysisSettings` for the kinematics only."""
    from gaitlab.analysis.analyze import AnalysisSettings

    names = {f.name for f in dataclasses.fields(AnalysisSettings)}
    if "dynamics" in names:
        kwargs.setdefault("dynamics", False)  # the adaptation runs its own
    return AnalysisSettings(**{k: v for k, v in kwargs.items() if k in names})


def motion_of_capture(capture, **settings: Any) -> Motion:
    """Analyse ``capture`` (kinematics) and return its :class:`Motion`."""
    from gaitlab.analysis.analyze import analyze
    from gaitlab.jobs import run_job

    result = run_job(analyze(capture, analysis_settings(**settings)))
    return Motion.from_analysis(result, capture)


def motion_of_trial(project, trial, *, static=None, mass_kg: float | None = None) -> Motion:
    """A project trial analysed into a :class:`Motion`.

    The subject's mass and stature (from the project) are used when known; ``static``:
    a static trial of the subject (a trial of the project, or a file).
    """
    rec = project.trial(trial)
    capture = project.load_capture(rec)
    kwargs: dict[str, Any] = {}
    if rec.subject_id is not None:
        sub = project.subject(rec.subject_id)
        if sub.mass_kg:
            kwargs["mass_kg"] = sub.mass_kg
        if sub.height_m:
            kwargs["height_m"] = sub.height_m
        if sub.gender in ("male", "female"):
            kwargs["gender"] = sub.gender
    if mass_kg is not None:
        kwargs["mass_kg"] = mass_kg
    if static is not None:
        if isinstance(static, str | Path) and Path(static).is_file():
            kwargs["static"] = static
        else:
            kwargs["static"] = project.load_capture(static)
    return motion_of_capture(capture, **kwargs)


def adapt(motion: Motion, *, retargeting: RetargetParameters | None = None,
          interpolation: InterpolationParameters | None = None,
          other: Motion | None = None, blend: BlendParameters | None = None) -> Motion:
    """Blend with ``other`` (if given), then retarget, then interpolate."""
    out = motion
    if blend is not None:
        if other is None:
            raise ParameterError("blend", "no second motion", "a motion to blend with")
        out = blend_motions(out, other, blend)
    if retargeting is not None:
        out = retarget(out, retargeting)
    if interpolation is not None:
        out = interpolate(out, interpolation)
    return out


def derived_kind(retargeting, interpolation, blend) -> str:
    """``interpolated`` when the gait itself changes (interpolation, blend), else
    ``retargeted``."""
    if (interpolation is not None and not interpolation.is_neutral) or blend is not None:
        return "interpolated"
    return "retargeted"


def derived_parameters(retargeting, interpolation, blend, *, other_trial=None,
                       analysis: dict | None = None) -> dict[str, Any]:
    """The JSON parameters stored with a derived trial."""
    out: dict[str, Any] = {}
    if retargeting is not None:
        out["retarget"] = retargeting.to_dict()
    if interpolation is not None:
        out["interpolation"] = interpolation.to_dict()
    if blend is not None:
        out["blend"] = {**blend.to_dict(), "with_trial": other_trial}
    if analysis:
        out["analysis"] = analysis
    return out


#: Short name of each changed parameter in a derived trial's name.
_SLUG = {"scale": "scale{:g}", "femur_tibia": "ft{:g}", "upper_lower": "ul{:g}",
         "structure": "{}dof", "step_length": "step{:g}", "erect": "erect{:g}",
         "velocity": "vel{:g}", "weight": "blend{:g}"}


def _describe(retargeting, interpolation, blend) -> str:
    parts = [_SLUG[name].format(value)
             for params in (retargeting, interpolation, blend) if params is not None
             for name, value in changed(params) if name in _SLUG]
    return "-".join(parts) or "copy"


def create_derived_trial(
    project,
    trial,
    *,
    retargeting: RetargetParameters | None = None,
    interpolation: InterpolationParameters | None = None,
    blend: BlendParameters | None = None,
    other_trial=None,
    name: str | None = None,
    static=None,
    mass_kg: float | None = None,
) -> Job[DerivedTrial]:
    """Make, store and analyse a derived trial (see the module docstring).

    trial / other_trial: ids or names of the parent and of the blend's second motion;
    static: a static trial (or file) for the parents' analysis; mass_kg: the parents'
    mass when the project does not know it.  A generator: yields Progress, returns a
    :class:`DerivedTrial`.
    """
    if blend is not None and other_trial is None:
        raise ParameterError("blend", "no second trial", "--blend OTHER with --weight")
    parent = project.trial(trial)
    yield Progress(0.05, f"analysing {parent.name}")
    motion = motion_of_trial(project, parent, static=static, mass_kg=mass_kg)
    other = None
    parents = [parent.id]
    if other_trial is not None:
        other_rec = project.trial(other_trial)
        yield Progress(0.25, f"analysing {other_rec.name}")
        other = motion_of_trial(project, other_rec, static=static, mass_kg=mass_kg)
        parents.append(other_rec.id)
    yield Progress(0.45, "adapting")
    adapted = adapt(motion, retargeting=retargeting, interpolation=interpolation,
                    other=other, blend=blend if other is not None else None)
    yield Progress(0.65, "dynamics and validity")
    dyn = analyse_motion(adapted)
    kind = derived_kind(retargeting, interpolation, blend)
    analysis_info = {"static": None if static is None else str(static), "mass_kg": mass_kg}
    params = derived_parameters(retargeting, interpolation, blend,
                                other_trial=parents[1] if len(parents) > 1 else None,
                                analysis=analysis_info)
    trial_name = project.unique_trial_name(name or f"{parent.name}-"
                                           f"{_describe(retargeting, interpolation, blend)}")
    yield Progress(0.8, f"storing {trial_name}")
    capture = virtual_capture(adapted, name=trial_name, parameters=params,
                              subject=parent.subject)
    summary = {
        "validity": dyn.validity.verdict,
        "failed": dyn.validity.failed(),
        "mass_kg": round(adapted.mass_kg, 3),
        "stature_m": round(adapted.body.subject.stature_m, 4),
        "structure": adapted.structure,
        "frames": adapted.n_frames,
        "checks": {c.name: c.verdict for c in dyn.validity.checks},
    }
    with tempfile.TemporaryDirectory(prefix="gaitlab-derived-") as tmp:
        folder = Path(tmp)
        # every file first: a failure leaves the project unchanged
        write_opensim_motion(adapted, folder / "joint_angles.mot")
        write_grf_motion(adapted, dyn.grf, folder / "grf_estimated.mot")
        write_c3d(adapted, folder / "virtual_markers.c3d", name=trial_name, parameters=params)
        (folder / "validity.json").write_text(
            json.dumps(dyn.validity.to_dict(), indent=1) + "\n", encoding="utf-8")
        record = project.add_derived_trial(trial_name, kind, parents, params, capture)
        analysis = project.store_analysis(record, {"adaptation": params}, folder, summary)
    yield Progress(1.0, "done")
    return DerivedTrial(record, adapted, dyn, analysis)
