"""``gaitlab analyze INPUT --out DIR``: body model, joint angles and dynamics of a capture.

Writes model.json and joint_angles.mot (kinematics), support.csv, grf_estimated.mot
(+ .xml), inverse_dynamics.sto, inverse_dynamics_measured.sto (with plates or --grf),
summary.json and the PNG plots grf.png and joint_torques.png (dynamics).  With
``--osim MODEL`` the hip, knee and ankle moments are taken in that OpenSim model's
joint definitions (model.json and summary.json say which joints), and the model's
coordinates from its inverse kinematics are written as OpenSim's IK writes them
(model_ik.mot; the marker errors in summary.json and a line here).
"""

from __future__ import annotations

import argparse
import json
import sys

NAME = "analyze"
HELP = ("build the body model, joint angles and dynamics of a capture (model.json, .mot, "
        "GRF estimated from the kinematics, inverse dynamics, summary.json, plots)")


#: The double-support splits (gaitlab.dynamics.STRATEGIES; named here so that the
#: command line starts without importing the dynamics).
DISTRIBUTIONS = ("method", "smooth_transition", "constrained")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", metavar="INPUT", help="capture file (.c3d or .trc)")
    parser.add_argument("--out", metavar="DIR", required=True,
                        help="folder for the result files (created)")
    parser.add_argument("--mass", type=float, metavar="KG",
                        help="body mass, kg (default: the plates', else the file's, else "
                             "estimated from the stature)")
    parser.add_argument("--height", type=float, metavar="M", help="stature, m")
    parser.add_argument("--gender", choices=("male", "female"),
                        help="de Leva table to use (default: male, reported)")
    parser.add_argument("--markerset", metavar="NAME|FILE",
                        help="built-in marker set or TOML file (default: from the labels)")
    parser.add_argument("--static", metavar="FILE",
                        help="static standing trial that calibrates centres and lengths")
    parser.add_argument("--dof", type=int, choices=(38, 26), default=38,
                        help="skeleton structure: 38 (spherical knees, ankles, elbows) or 26 "
                             "(those six as pins); default 38")
    parser.add_argument("--cutoff", type=float, metavar="HZ", default=6.0,
                        help="low-pass cutoff of the markers, Hz (default 6; 0: no filter)")
    parser.add_argument("--grf", metavar="FILE",
                        help="ground-reaction file (OpenSim .mot) measured with the capture; "
                             "feet assigned by centre-of-pressure proximity unless "
                             "--external-loads says")
    parser.add_argument("--external-loads", metavar="XML", dest="external_loads",
                        help="OpenSim ExternalLoads XML naming the foot of each --grf force")
    parser.add_argument("--distribution", choices=DISTRIBUTIONS,
                        default="smooth_transition",
                        help="how the estimated GRF is shared between the feet in double "
                             "support (default smooth_transition)")
    parser.add_argument("--osim", metavar="MODEL", dest="osim",
                        help="scaled OpenSim model (.osim) of the subject: the hip, knee "
                             "and ankle moments in its joint definitions (placed on "
                             "the markers by inverse kinematics)")
    parser.add_argument("--ik-tasks", metavar="XML", dest="ik_tasks",
                        help="OpenSim IK setup or IK task set file whose marker weights "
                             "and coordinate tasks (default or manual values) weigh the "
                             "--osim model's inverse kinematics (default: every marker 1)")
    parser.add_argument("--no-plots", action="store_true", dest="no_plots",
                        help="do not draw grf.png and joint_torques.png")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _grf_line(summary: dict) -> list[str]:
    g = summary.get("grf_vs_measured")
    if not g:
        return ["  no plates or --grf: the estimated GRF is not compared"]
    lines = [f"  estimated GRF vs measured ({g['mode']}), RMSE N/kg (r):"]
    for side, c in g["per_foot"].items():
        comps = c.get("components") or {}
        parts = [f"{k.replace('_', '-')} {v['rmse_n_per_kg']:.2f} ({v['r']:.3f})"
                 for k, v in comps.items()
                 if v["rmse_n_per_kg"] is not None and v["r"] is not None]
        lines.append(f"    {side}: " + ", ".join(parts))
    return lines


def _model_ik_line(summary: dict) -> str | None:
    """The --osim model's inverse kinematics in one line (marker errors, mm)."""
    e = (summary.get("model_ik") or {}).get("marker_error") or {}
    if "rms_m" not in e:
        return None
    mx = e["max_m"]
    return (f"  model IK ({summary['model_ik']['file'] or 'not written'}): marker error "
            f"RMS {1000 * e['rms_m']['mean']:.1f} mm (mean over {e['frames']} frames), "
            f"max {1000 * mx['max']:.1f} mm ({mx['marker']} at {mx['time_s']:.3f} s); "
            f"most often the largest: {e['most_often_largest']['marker']}")


def run(args: argparse.Namespace) -> int:
    from gaitlab.analysis.analyze import AnalysisSettings, analyze
    from gaitlab.cli.progress import ProgressBar
    from gaitlab.errors import ParameterError
    from gaitlab.jobs import run_job

    if args.cutoff is not None and args.cutoff < 0:
        raise ParameterError("cutoff", args.cutoff, "a positive frequency in Hz, or 0")
    settings = AnalysisSettings(
        out_dir=args.out, mass_kg=args.mass, height_m=args.height, gender=args.gender,
        markerset=args.markerset, static=args.static, dof=args.dof,
        cutoff_hz=None if not args.cutoff else args.cutoff, grf=args.grf,
        external_loads=args.external_loads, distribution=args.distribution,
        plots=not args.no_plots, osim_model=args.osim, ik_tasks=args.ik_tasks,
    ).validate()
    bar = ProgressBar("analyze", stream=sys.stderr)
    try:
        result = run_job(analyze(args.input, settings),
                         on_progress=None if args.json else bar)
    finally:
        bar.close()
    m = result.model
    s = result.summary
    if args.json:
        print(json.dumps({
            "input": m["input"]["path"],
            "files": result.files,
            "markerset": m["markerset"]["name"],
            "structure": m["skeleton"]["structure"],
            "n_dof": m["skeleton"]["n_dof"],
            "subject": m["subject"],
            "reconstruction_error_cm": m["reconstruction_error_cm"],
            "structure_comparison": m["structure_comparison"],
            "frames_written": m["motion_file"]["rows"],
            "assumptions": m["assumptions"],
            "mass": s.get("mass"),
            "phases": s.get("phases", {}).get("shares"),
            "grf_vs_measured": None if not s.get("grf_vs_measured") else {
                side: c.get("components")
                for side, c in s["grf_vs_measured"]["per_foot"].items()},
            "timings_s": result.timings_s,
            **({"model_ik": s["model_ik"]} if "model_ik" in s else {}),
        }))
        return 0
    sub = m["subject"]
    print(f"{m['input']['path']}: marker set {m['markerset']['name']} "
          f"({m['markerset']['how_chosen'].split(':')[0]}), {m['skeleton']['n_dof']} dofs")
    print(f"  stature {sub['stature_m']:.3f} m ({sub['stature_source'].split(':')[0]}), "
          f"mass {sub['mass_kg']:.1f} kg ({sub['mass_source'].split(':')[0]}), "
          f"{sub['gender']}")
    errs = ", ".join(f"{k} {v:.1f}" for k, v in m["reconstruction_error_cm"].items())
    print(f"  reconstruction error per limb (cm): {errs}")
    comp = m["structure_comparison"]
    if comp["mean_difference_cm"] is not None:
        print(f"  {comp['structures'][0]} vs {comp['structures'][1]} dofs: mean per-limb "
              f"difference {comp['mean_difference_cm']:.2f} cm")
    if s:
        shares = s["phases"]["shares"]
        print("  support: " + ", ".join(f"{k} {100 * v:.0f} %" for k, v in shares.items()))
        for line in _grf_line(s):
            print(line)
    line = _model_ik_line(s)
    if line:
        print(line)
    print(f"  {len(m['assumptions'])} assumptions listed in model.json")
    for path in result.files.values():
        print(f"  wrote {path}")
    return 0
