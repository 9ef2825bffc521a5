"""The sample project's derived trials: adaptations and resyntheses of its captures.

So that the sample's database shows the whole cycle -- captures, adaptations,
resyntheses -- ``gaitlab sample`` derives, from the captures it has imported, the trials
listed in :data:`DERIVED` with the commands' own jobs:

* adaptations (:func:`gaitlab.adaptation.derive.create_derived_trial`, as
  ``gaitlab adapt``): character 1's first erect trial retargeted to scale 0.9
  (``retargeted``), and the same trial with steps 1.2 times longer (``interpolated``);
* resyntheses (:func:`gaitlab.synthesis.resynthesis.resynthesize`, as
  ``gaitlab resynthesize``): that trial walked again by forward dynamics in MuJoCo by its
  own character, and by character 2's body (scaled to her stature, 69.7 kg); kind
  ``resynthesized``, with their reports.

Everything is deterministic (the captures are, the jobs are, MuJoCo steps alike); the one
number that is not -- a resynthesis' speed, ``realtime_factor``, measured on the machine
that made it -- is left out (null) of the stored report, so that regenerating the sample
gives the same bytes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

from gaitlab.errors import ParameterError
from gaitlab.jobs import Job, forward

__all__ = ["SampleDerived", "DERIVED", "derive_trial", "derived_readme", "MACHINE_KEYS"]

#: Report numbers that measure the machine, not the data: left out of the sample.
MACHINE_KEYS = ("realtime_factor",)


@dataclass(frozen=True)
class SampleDerived:
    """One derived trial of the sample: its name, its parent (a sample trial's name),
    how it is made (``retarget`` / ``interpolate`` / ``resynthesize``) and with what
    (the parameters' keywords: :class:`~gaitlab.adaptation.parameters.RetargetParameters`
    / :class:`~gaitlab.adaptation.parameters.InterpolationParameters` /
    :class:`~gaitlab.synthesis.resynthesis.ResynthesisSettings`)."""

    name: str
    parent: str
    method: str
    parameters: dict[str, Any] = field(default_factory=dict)
    description: str = ""


#: Character 2's size relative to character 1's (statures 1.70 and 1.80 m), rounded.
CHARACTER2_SCALE = round(1.70 / 1.80, 4)

#: The sample's derived trials, made in this order.
DERIVED: tuple[SampleDerived, ...] = (
    SampleDerived("character1_erect_1-scale0.9", "character1_erect_1", "retarget",
                  {"scale": 0.9}, "retargeted to a character 0.9 times its size"),
    SampleDerived("character1_erect_1-step1.2", "character1_erect_1", "interpolate",
                  {"step_length": 1.2}, "interpolated to steps 1.2 times longer"),
    SampleDerived("character1_erect_1-resynth", "character1_erect_1", "resynthesize",
                  {"cycles": 2}, "resynthesised (MuJoCo) by its own character"),
    SampleDerived("character1_erect_1-resynth-as-character2", "character1_erect_1",
                  "resynthesize", {"cycles": 2, "scale": CHARACTER2_SCALE,
                                   "target_mass_kg": 69.7},
                  "resynthesised (MuJoCo) by character 2's body (1.70 m, 69.7 kg)"),
)

_METHODS = ("retarget", "interpolate", "resynthesize")


def derive_trial(project, spec: SampleDerived, lo: float = 0.0, hi: float = 1.0
                 ) -> Job[dict[str, Any]]:
    """Make ``spec``'s trial in ``project`` (a job); returns what the index lists of it:
    name, kind, parents, how it was made and, for a resynthesis, its report's numbers."""
    if spec.method not in _METHODS:
        raise ParameterError("derived method", spec.method, " or ".join(_METHODS))
    parent = project.trial(spec.parent)
    if spec.method == "resynthesize":
        from gaitlab.synthesis.resynthesis import ResynthesisSettings, resynthesize

        settings = ResynthesisSettings(**spec.parameters)
        rec, _resyn = yield from forward(
            resynthesize(project, parent, settings, name=spec.name), lo, hi)
        report = _strip_machine_numbers(project, rec)
        numbers = {k: report.get(k) for k in (
            "cycles", "duration_s", "target_mass_kg", "scale", "joint_rmse_deg",
            "pelvis_error_cm_rms", "feedback_share", "assist_force_rms_pct_bw",
            "grf_vertical_r")}
    else:
        from gaitlab.adaptation.derive import create_derived_trial
        from gaitlab.adaptation.parameters import InterpolationParameters, RetargetParameters

        kw: dict[str, Any] = {}
        if spec.method == "retarget":
            kw["retargeting"] = RetargetParameters(**spec.parameters)
        else:
            kw["interpolation"] = InterpolationParameters(**spec.parameters)
        made = yield from forward(create_derived_trial(project, parent, name=spec.name,
                                                        **kw), lo, hi)
        rec = made.record
        numbers = {"validity": made.dynamics.validity.verdict,
                   "mass_kg": round(made.motion.mass_kg, 3),
                   "stature_m": round(made.motion.body.subject.stature_m, 4)}
    return {"name": rec.name, "kind": rec.kind, "parents": [spec.parent],
            "method": spec.method, "parameters": dict(spec.parameters),
            "description": spec.description, "result": numbers}


def _strip_machine_numbers(project, rec) -> dict[str, Any]:
    """Store the resynthesis report of ``rec`` again without :data:`MACHINE_KEYS`
    (the analysis with the same settings is replaced); returns the report."""
    (stored,) = [a for a in project.analyses(rec.id)
                 if a.result_dir is not None and (a.result_dir / "report.json").is_file()]
    report = json.loads((stored.result_dir / "report.json").read_text(encoding="utf-8"))
    for key in MACHINE_KEYS:
        report[key] = None
    summary = {k: (None if k in MACHINE_KEYS else v) for k, v in stored.summary.items()}
    project.store_analysis(rec, stored.settings,
                           {"report.json": (json.dumps(report, indent=1) + "\n").encode()},
                           summary)
    return report


def _fmt(v: Any, spec: str) -> str:
    return format(v, spec) if isinstance(v, int | float) else "-"


def derived_readme(entries: list[dict[str, Any]]) -> str:
    """The README's section on the derived trials (from :func:`derive_trial`'s rows)."""
    if not entries:
        return ""
    rows = []
    for e in entries:
        r = e["result"]
        if e["method"] == "resynthesize":
            what = (f"target {_fmt(r.get('target_mass_kg'), '.1f')} kg, scale "
                    f"{_fmt(r.get('scale'), 'g')}; joints {_fmt(r.get('joint_rmse_deg'), '.2f')}"
                    f" deg RMSE, root assist {_fmt(r.get('assist_force_rms_pct_bw'), '.1f')} "
                    f"%BW RMS, GRF vertical r {_fmt(r.get('grf_vertical_r'), '.2f')}")
        else:
            what = (f"{_fmt(r.get('mass_kg'), '.1f')} kg, {_fmt(r.get('stature_m'), '.2f')} "
                    f"m; validity: {r.get('validity')}")
        rows.append(f"| {e['name']} | {e['kind']} | {', '.join(e['parents'])} | "
                    f"{e['description']} | {what} |")
    table = "\n".join(rows)
    return f"""
## Derived trials

Made from the captures by gaitlab's own commands (`gaitlab adapt`, `gaitlab
resynthesize`), stored with their parents and parameters, so that the project shows the
whole cycle: captures, adaptations, resyntheses.  Each adaptation carries its dynamics
and validity analysis, each resynthesis its report (`report.json`; its
`realtime_factor` is left out: it measures the machine that made it).

| trial | kind | parent | how | result |
|---|---|---|---|---|
{table}
"""
