"""The OpenSim model's inverse kinematics (``gaitlab analyze --osim``) per frame: gaitlab's
``pose_model`` against OpenSim's InverseKinematicsSolver on the same model and frames.

    python benchmarks/bench_opensim_ik.py [--long-frames N] [--no-opensim]

Same model, trial and frames on both sides: subject01_simbody.osim on subject01_walk1.trc,
0.4-1.6 s (73 frames at 60 Hz), markers unfiltered (OpenSim's IK filters nothing), every
model marker the trial carries weighing 1.

* OpenSim (its own venv, see ``_opensim_env.py``; the ``ik`` task of
  ``_opensim_worker.py``, the one bench_joint_angles.py runs): the toe joints held at 0
  (gaitlab leaves them at their default, 0: no marker moves them); timed, the
  ``InverseKinematicsSolver`` alone (assemble the first frame, then track the others,
  accuracy 1e-5), markers in memory, and ``InverseKinematicsTool.run()`` (reads the TRC,
  writes the .mot).
* gaitlab: :func:`gaitlab.model.opensim_ik.pose_model` from the model's default pose
  (what it solves: the pelvis placed by its markers' rigid fit, then Levenberg-Marquardt
  per frame to a step below 1e-7 rad / m), the model read beforehand (as OpenSim's is
  loaded before its timer starts), markers in memory.  Also on the whole trial (151
  frames) and on a long one (the trial repeated to ``--long-frames`` frames), where
  fixed costs vanish.

Prints the per-frame times, the ratio, and how far the two solutions are apart (hip,
knee and ankle angles, degrees RMS).  Times are process CPU time, best of N runs,
wall-clock in brackets (see README.md).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402
from _opensim_env import opensim_ik_or_report  # noqa: E402

COMPARED = ("hip_flexion_r", "hip_adduction_r", "knee_angle_r", "ankle_angle_r",
            "hip_flexion_l", "knee_angle_l", "ankle_angle_l")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--long-frames", type=int, default=30000,
                    help="frames of the long trial for the marginal per-frame time")
    ap.add_argument("--no-opensim", action="store_true", help="gaitlab's numbers only")
    args = ap.parse_args()
    C.check_data()
    C.header("OpenSim model inverse kinematics per frame: gaitlab pose_model vs OpenSim IK")
    from gaitlab.io import read_capture
    from gaitlab.model.opensim_ik import pose_model
    from gaitlab.model.opensim_model import read_osim

    model = read_osim(C.MODEL_OSIM)
    walk = read_capture(C.WALK_TRC).canonical_markers()
    t = walk.time
    sel = (t >= C.WINDOW[0] - 1e-9) & (t <= C.WINDOW[1] + 1e-9)
    window = replace(walk, positions=walk.positions[sel].copy(),
                     start_time_s=float(t[np.flatnonzero(sel)[0]]))
    n = window.n_frames
    pose = pose_model(model, window)  # (also the first use: numba's cached kernel loaded)
    g = C.best_of(lambda: pose_model(model, window), runs=10, min_time_s=2.0)
    g_trial = C.best_of(lambda: pose_model(model, walk), runs=5, min_time_s=1.0)
    lf = args.long_frames
    reps = lf // walk.n_frames + 1
    long = replace(walk, positions=np.tile(walk.positions, (reps, 1, 1))[:lf])
    g_long = C.best_of(lambda: pose_model(model, long), runs=2)

    print(f"frames: {C.WINDOW[0]}-{C.WINDOW[1]} s of {C.WALK_TRC.name}, {n} frames, "
          f"{len(pose.markers)} markers, {len(pose.solved)} coordinates solved")
    print("gaitlab pose_model (this interpreter):")
    print(f"  window: {C.ms(g.cpu_s)} = {C.us(g.cpu_s / n)}/frame "
          f"[{C.us(g.wall_s / n)}; {g.runs} runs]; markers {np.nanmean(pose.rms_m) * 1e3:.1f}"
          " mm RMS")
    nt = walk.n_frames
    print(f"  whole trial, {nt} frames: {C.ms(g_trial.cpu_s)} = {C.us(g_trial.cpu_s / nt)}"
          f"/frame [{C.us(g_trial.wall_s / nt)}]")
    print(f"  long trial, {lf} frames: {g_long.cpu_s:.2f} s = {C.us(g_long.cpu_s / lf)}/frame "
          f"[{C.us(g_long.wall_s / lf)}]")
    result: dict = {"frames": n, "gaitlab_cpu_s": g.cpu_s, "gaitlab_wall_s": g.wall_s,
                    "gaitlab_trial_per_frame_cpu_s": g_trial.cpu_s / nt,
                    "gaitlab_long_frames": lf,
                    "gaitlab_long_per_frame_cpu_s": g_long.cpu_s / lf}
    run = opensim_ik_or_report(args.no_opensim, result, C.MODEL_OSIM, C.WALK_TRC, C.WINDOW)
    if run is None:
        return 0
    o, ik = run
    no = o["frames"]
    print(f"  InverseKinematicsSolver alone: {C.ms(o['solver_cpu_s'])} for {no} frames = "
          f"{C.us(o['solver_cpu_s'] / no)}/frame [{C.us(o['solver_best_s'] / no)}] "
          f"(first-frame assemble {C.ms(o['assemble_s'])}, then "
          f"{C.us(o['track_mean_s'])}/frame tracking)")
    print(f"  InverseKinematicsTool.run() (reads the TRC, writes the .mot): "
          f"{C.ms(o['tool_cpu_s'])} = {C.us(o['tool_cpu_s'] / no)}/frame")
    diffs = {}
    if "time" in ik and ik.n_rows == n:
        for c in COMPARED:
            if c in ik:
                d = np.degrees(pose.coordinates[c]) - ik[c]
                diffs[c] = float(np.sqrt(np.mean(d**2)))
        print("  the two solutions apart (deg RMS): "
              + ", ".join(f"{c} {v:.2f}" for c, v in diffs.items()))
    print()
    per_os, per_g = o["solver_cpu_s"] / no, g.cpu_s / n
    wall = (o["solver_best_s"] / no) / (g.wall_s / n)
    print(f"per frame, window: OpenSim's solver {C.us(per_os)} vs gaitlab {C.us(per_g)}: "
          f"{per_os / per_g:,.1f}x  [wall-clock {wall:,.1f}x]")
    print(f"per frame, long trial (fixed costs amortised): gaitlab {C.us(g_long.cpu_s / lf)}: "
          f"{per_os / (g_long.cpu_s / lf):,.1f}x OpenSim's solver")
    result.update({"opensim_solver_per_frame_cpu_s": per_os,
                   "opensim_tool_per_frame_cpu_s": o["tool_cpu_s"] / no,
                   "ratio_window": per_os / per_g,
                   "ratio_long": per_os / (g_long.cpu_s / lf), "solutions_apart_deg": diffs})
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
