"""``gaitlab resynthesize PROJECT TRIAL``: walk a trial again by forward dynamics (MuJoCo).

``--balance momentum-plan`` uses the opt-in momentum plan
(:func:`gaitlab.synthesis.resynthesis.momentum_plan_controller`) instead of the default
whole-body solve.

Creates a trial of kind ``resynthesized`` (parent: TRIAL; parameters: the target
character and every setting) and prints its id and its report: tracking error against
the source, the share of the torque that came from feedback, the root assist (the
external help the simulation needed), the contact ground reaction against the source's,
and the round trip through gaitlab's own inverse dynamics.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

NAME = "resynthesize"
HELP = "resynthesise a trial by forward dynamics in MuJoCo (new 'resynthesized' trial)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("project", metavar="PROJECT", help="project folder")
    parser.add_argument("trial", metavar="TRIAL", help="trial id or name to resynthesise")
    parser.add_argument("--target-mass", type=float, metavar="KG",
                        help="the target character's mass (default: the source's)")
    parser.add_argument("--scale", type=float, default=1.0, metavar="S",
                        help="the target character's size relative to the source "
                             "(0.5-2.0, default 1)")
    parser.add_argument("--cycles", type=int, default=2, metavar="N",
                        help="gait cycles to simulate (default 2)")
    parser.add_argument("--name", metavar="NAME", help="name of the new trial")
    parser.add_argument("--mass", type=float, metavar="KG",
                        help="the source subject's mass (default: the trial subject's)")
    parser.add_argument("--static", metavar="FILE|TRIAL",
                        help="static standing trial (file or trial of the project) that "
                             "calibrates the source's model")
    parser.add_argument("--dof", type=int, choices=(38, 26), default=38,
                        help="skeleton structure (default 38)")
    parser.add_argument("--timestep", type=float, metavar="MS",
                        help="MuJoCo step in ms (default: gaitlab's)")
    parser.add_argument("--no-assist", action="store_true",
                        help="no root assist at all (the simulation may then fall)")
    parser.add_argument("--normalise", choices=("mass", "dimensionless"), default="mass",
                        help="feedforward normalisation (default mass, the method's)")
    parser.add_argument("--balance", choices=("whole-body", "momentum-plan"),
                        default="whole-body",
                        help="balance strategy: whole-body (default, ~20x real time) or "
                             "momentum-plan (the sole forces planned 0.3 s ahead on a "
                             "reference holding the centre of mass: less feedback, contact "
                             "GRF closer to the plates, ~1x real time)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _static(project, value: str | None):
    if value is None:
        return None
    if Path(value).is_file():
        return value
    return project.load_capture(int(value) if value.isdigit() else value)


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from gaitlab.analysis.analyze import AnalysisSettings
    from gaitlab.cli.progress import ProgressBar
    from gaitlab.database.project import Project
    from gaitlab.jobs import run_job
    from gaitlab.synthesis.resynthesis import (
        ResynthesisSettings,
        resynthesize,
        with_balance,
    )

    settings = with_balance(ResynthesisSettings(target_mass_kg=args.target_mass,
                                                scale=args.scale, cycles=args.cycles),
                            args.balance)
    ctl = replace(settings.controller, normalise=args.normalise)
    if args.no_assist:
        ctl = replace(ctl, assist_stiffness=0.0, assist_damping=0.0,
                      assist_rot_stiffness=0.0, assist_rot_damping=0.0,
                      assist_residual=False)
    settings = replace(settings, controller=ctl)
    if args.timestep is not None:
        settings = replace(settings, timestep_s=args.timestep / 1000.0)
    settings.validate()
    with Project.open(args.project) as project:
        rec = project.trial(int(args.trial) if args.trial.isdigit() else args.trial)
        mass = args.mass
        if mass is None and rec.subject_id is not None:
            mass = project.subject(rec.subject_id).mass_kg
        analysis = AnalysisSettings(mass_kg=mass, static=_static(project, args.static),
                                    dof=args.dof, plots=False)
        bar = ProgressBar("resynthesize", stream=sys.stderr)
        try:
            new, resyn = run_job(resynthesize(project, rec, settings,
                                              analysis_settings=analysis, name=args.name),
                                 on_progress=None if args.json else bar)
        finally:
            bar.close()
    report = resyn.report.to_dict()
    if args.json:
        print(json.dumps({"trial_id": new.id, "name": new.name, "parent": rec.id,
                          "report": report}))
        return 0
    print(f"trial {new.id} ({new.name}): resynthesis of {rec.id} ({rec.name}), "
          f"{report['cycles']} cycle(s), {report['duration_s']:.2f} s simulated at "
          f"{report['realtime_factor']:.1f}x real time")
    print(f"  target {report['target_mass_kg']:.1f} kg, scale {report['scale']:g}")
    print(f"  tracking: joints {report['joint_rmse_deg']:.2f} deg RMSE, pelvis "
          f"{report['pelvis_error_cm_rms']:.2f} cm RMS ({report['pelvis_error_cm_max']:.1f} "
          "max) against the source")
    print(f"  feedback share {report['feedback_share']:.2f} of the torque")
    print(f"  root assist: force {report['assist_force_rms_pct_bw']:.1f} %BW RMS, torque "
          f"{report['assist_torque_rms_nm']:.1f} N·m RMS "
          f"({report['assist_torque_rms_pct_bwl']:.1f} % BW x leg)")
    print(f"  contact GRF vs source ({report['grf_source']}): vertical r "
          f"{report['grf_vertical_r']:.3f}, RMSE {report['grf_vertical_rmse_n_per_kg']:.2f} "
          "N/kg")
    rt = report["round_trip"]
    print(f"  round trip: gaitlab's inverse dynamics within "
          f"{rt['torque_error_pct_of_rms']:.1f} % of the applied torques' RMS; GRF estimate "
          f"vs contact r {report['grf_estimate_vs_contact']['total_vertical_r']:.3f}")
    return 0
