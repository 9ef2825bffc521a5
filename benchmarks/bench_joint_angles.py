"""Joint-angle reconstruction per frame: gaitlab against OpenSim's InverseKinematicsTool.

    python benchmarks/bench_joint_angles.py [--dof 38|26] [--long-frames N] [--no-opensim]

Same trial and frames on both sides: OpenSim's example subject01_walk1.trc, 0.4-1.6 s
(73 frames at 60 Hz), with the scaled model subject01_simbody.osim.

* OpenSim (its own venv, see ``_opensim_env.py``): an IK task set of every model marker
  the trial carries, weight 1 (OpenSim's "uniform" weighting), the toe joints held at 0;
  timed (a) ``InverseKinematicsTool.run()``, which reads the TRC, solves every frame and
  writes the .mot, and (b) the same ``InverseKinematicsSolver`` alone (assemble, then
  track frame by frame) with the markers already in memory.
* gaitlab: the subject's model is calibrated once beforehand from the static trial
  (centres, clusters, skeleton, rest posture: the counterpart of OpenSim's scaled model
  and its marker placement, which OpenSim also receives ready); timed, for the window's
  markers: the articular centres with static calibration (cluster fits rebuild the
  epicondyles and malleoli), the segment frames, the DH joint variables and the
  OpenSim-named joint angles.  No filtering on either side (OpenSim's IK has none).
* File reading is excluded on both sides for the headline ratio (solver vs solver), and
  included on both for the second one (tool.run() vs read_capture + reconstruction).

Prints the per-frame times and the ratios, and gaitlab's per-frame time on a long trial
(the window repeated to ``--long-frames`` frames), where fixed costs vanish.

The per-frame solvers are compiled by numba on first use and cached on disk; the timed
runs come after that.  The first use is measured too, in fresh processes: once with an
empty numba cache (compilation, as after a fresh install) and once with the cache that
compilation left (every later start).  ``--no-cold-start`` skips it.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402
from _opensim_env import opensim_ik_or_report  # noqa: E402

TARGET = 200.0


def _setup(dof: int):
    """The calibrated subject (untimed) and the window's canonical markers."""
    from gaitlab.io import read_capture
    from gaitlab.kinematics.gaps import fill_gaps
    from gaitlab.kinematics.joint_angles import reconstruct
    from gaitlab.model.joint_centres import compute_centres
    from gaitlab.model.markersets import choose_markerset

    walk = read_capture(C.WALK_TRC).canonical_markers()
    static = read_capture(C.STATIC_TRC).canonical_markers()
    ms = choose_markerset(walk.labels, static.labels).markerset
    static, _ = fill_gaps(static, 0.1, tuple(set(ms.bind(static.labels).values())))
    static_cs = compute_centres(ms, static, static=True)
    model = reconstruct(compute_centres(ms, walk, reference=static_cs), dof, static=static_cs)
    t = walk.time
    sel = (t >= C.WINDOW[0] - 1e-9) & (t <= C.WINDOW[1] + 1e-9)
    first = int(np.flatnonzero(sel)[0])
    window = replace(walk, positions=walk.positions[sel].copy(),
                     start_time_s=float(t[first]))
    return ms, static_cs, model, window


def _reconstruct_frames(ms, static_cs, model, dof, markers):
    """The timed work: markers -> centres (static calibration) -> joint angles."""
    from gaitlab.kinematics.joint_angles import (
        joint_variables,
        opensim_coordinates,
        solve_frames,
    )
    from gaitlab.model.joint_centres import compute_centres

    cs = compute_centres(ms, markers, reference=static_cs)
    frames = solve_frames(cs, dof, model.rest, model.child_offsets)
    q = joint_variables(model.skeleton, frames, cs)
    return opensim_coordinates(model.skeleton, q, frames)


# A fresh process: import, calibrate and reconstruct twice, timing each step (CPU, wall).
_COLD_START = r"""
import json, sys, time
def clock():
    return time.process_time(), time.perf_counter()
def since(c):
    return time.process_time() - c[0], time.perf_counter() - c[1]
out = {}
c = clock()
import numba  # noqa
out["numba_import"] = since(c)
c = clock()
sys.path.insert(0, sys.argv[1])
import bench_joint_angles as B
import gaitlab.io, gaitlab.kinematics.gaps, gaitlab.kinematics.joint_angles  # noqa
import gaitlab.model.joint_centres, gaitlab.model.markersets  # noqa
out["import"] = since(c)
for key in ("first", "second"):
    c = clock()
    ms, static_cs, model, window = B._setup(38)
    B._reconstruct_frames(ms, static_cs, model, 38, window)
    out[key] = since(c)
print(json.dumps(out))
"""


def _cold_start(cache_dir: str | None) -> dict[str, tuple[float, float]] | str:
    """Times of :data:`_COLD_START` in a fresh interpreter with the numba cache in
    ``cache_dir`` (None: numba's own, the one the timed runs used)."""
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    try:
        done = subprocess.run([sys.executable, "-c", _COLD_START, str(Path(__file__).parent)],
                              env=env, capture_output=True, text=True, timeout=600,
                              cwd=str(C.REPO))
        return json.loads(done.stdout.strip().splitlines()[-1])
    except (subprocess.SubprocessError, ValueError, IndexError, OSError) as exc:
        return f"failed: {exc}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dof", type=int, choices=(38, 26), default=38)
    ap.add_argument("--long-frames", type=int, default=60000,
                    help="frames of the long trial for the marginal per-frame time")
    ap.add_argument("--no-opensim", action="store_true", help="gaitlab's numbers only")
    ap.add_argument("--no-cold-start", action="store_true",
                    help="skip the first-use times in fresh processes (numba compilation)")
    args = ap.parse_args()
    C.check_data()
    C.header(f"Joint angles per frame: gaitlab ({args.dof} dofs) vs OpenSim IK")
    from gaitlab.io import read_capture

    ms, static_cs, model, window = _setup(args.dof)
    n = window.n_frames
    work = lambda: _reconstruct_frames(ms, static_cs, model, args.dof, window)  # noqa: E731
    coords = work()
    g = C.best_of(work, runs=30, min_time_s=2.0)

    def with_reading():
        m = read_capture(C.WALK_TRC).canonical_markers()
        t = m.time
        sel = (t >= C.WINDOW[0] - 1e-9) & (t <= C.WINDOW[1] + 1e-9)
        first = int(np.flatnonzero(sel)[0])
        win = replace(m, positions=m.positions[sel], start_time_s=float(t[first]))
        return _reconstruct_frames(ms, static_cs, model, args.dof, win)

    g_read = C.best_of(with_reading, runs=10, min_time_s=1.0)

    from gaitlab.kinematics.joint_angles import reconstruct
    from gaitlab.model.joint_centres import compute_centres

    def rebuild_model():
        cs = compute_centres(ms, window, reference=static_cs)
        return reconstruct(cs, args.dof, static=static_cs)

    g_model = C.best_of(rebuild_model, runs=5, min_time_s=1.0)

    # the long trial: the window repeated (fixed costs amortised)
    reps = args.long_frames // n + 1
    long = replace(window, positions=np.tile(window.positions, (reps, 1, 1))[:args.long_frames])
    g_long = C.best_of(lambda: _reconstruct_frames(ms, static_cs, model, args.dof, long),
                       runs=2)

    print(f"frames: {C.WINDOW[0]}-{C.WINDOW[1]} s of {C.WALK_TRC.name}, {n} frames; times are "
          "process CPU time, best of N runs (wall-clock in brackets)")
    print("gaitlab (this interpreter):")
    print(f"  reconstruction, reading excluded: {C.ms(g.cpu_s)} for {n} frames = "
          f"{C.us(g.cpu_s / n)}/frame [{C.us(g.wall_s / n)}; {g.runs} runs]")
    print(f"  with read_capture of the TRC:     {C.ms(g_read.cpu_s)} = "
          f"{C.us(g_read.cpu_s / n)}/frame [{C.us(g_read.wall_s / n)}]")
    print(f"  model rebuilt from the window too (reconstruct(): geometry, skeleton, FK "
          f"error): {C.ms(g_model.cpu_s)} = {C.us(g_model.cpu_s / n)}/frame")
    from gaitlab.io.mot_reader import read_opensim_motion

    ref = read_opensim_motion(C.IK_MOT)
    sanity = [f"{c} {float(np.sqrt(np.mean((coords[c] - ref[c]) ** 2))):.1f} deg"
              for c in ("hip_flexion_r", "knee_angle_r", "ankle_angle_r")
              if c in coords and c in ref and len(coords[c]) == len(ref[c])]
    if sanity:
        print("  (its angles, unfiltered markers, against the example's subject01_walk1_ik.mot:"
              " RMS " + ", ".join(sanity) + ")")
    lf = args.long_frames
    print(f"  long trial, {lf} frames: {g_long.cpu_s:.2f} s = {C.us(g_long.cpu_s / lf)}/frame "
          f"[{C.us(g_long.wall_s / lf)}]")
    cold = {}
    if not args.no_cold_start:
        with tempfile.TemporaryDirectory() as empty:
            cold = {"empty_cache": _cold_start(empty), "cached": _cold_start(None)}
        print("  first use in a fresh process (static trial, calibration, reconstruction of "
              "the window; CPU [wall]):")
        for key, what in (("empty_cache", "empty numba cache (compiles, as after install)"),
                          ("cached", "numba cache filled (every later start)")):
            t = cold[key]
            if isinstance(t, str):
                print(f"    {what}: {t}")
                continue
            extra = t["first"][0] - t["second"][0]
            print(f"    {what}: import numba {C.ms(t['numba_import'][0])}, then gaitlab "
                  f"{C.ms(t['import'][0])}; first {C.ms(t['first'][0])} "
                  f"[{C.ms(t['first'][1])}], second {C.ms(t['second'][0])}: "
                  f"{C.ms(extra)} more the first time")

    result: dict = {"frames": n, "dof": args.dof,
                    "gaitlab_cpu_s": g.cpu_s, "gaitlab_wall_s": g.wall_s,
                    "gaitlab_read_cpu_s": g_read.cpu_s, "gaitlab_model_cpu_s": g_model.cpu_s,
                    "gaitlab_long_per_frame_cpu_s": g_long.cpu_s / lf, "cold_start": cold}
    run = opensim_ik_or_report(args.no_opensim, result, C.MODEL_OSIM, C.WALK_TRC, C.WINDOW)
    if run is None:
        return 0
    o, ik = run
    no = o["frames"]
    print(f"  InverseKinematicsTool.run() (reads the TRC, writes the .mot): "
          f"{C.ms(o['tool_cpu_s'])} for {no} frames = {C.us(o['tool_cpu_s'] / no)}/frame "
          f"[{C.us(o['tool_best_s'] / no)}]")
    print(f"  InverseKinematicsSolver alone, reading excluded: {C.ms(o['solver_cpu_s'])} "
          f"= {C.us(o['solver_cpu_s'] / no)}/frame [{C.us(o['solver_best_s'] / no)}] "
          f"(first-frame assemble {C.ms(o['assemble_s'])}, then "
          f"{C.us(o['track_mean_s'])}/frame tracking)")
    lines = []
    for c in ("hip_flexion_r", "knee_angle_r", "ankle_angle_r"):
        if c in ik and c in ref and len(ik[c]) == len(ref[c]):
            lines.append(f"{c} {float(np.sqrt(np.mean((ik[c] - ref[c]) ** 2))):.1f} deg")
    if lines:
        print("  (its result against the example's subject01_walk1_ik.mot, whose task weights "
              "differ: RMS " + ", ".join(lines) + ")")
    print()
    per_os, per_g = o["solver_cpu_s"] / no, g.cpu_s / n
    print(C.ratio_line("per frame, reading excluded (IK solver vs gaitlab reconstruction)",
                       per_os, per_g, TARGET))
    print(C.ratio_line("per frame, reading included (tool.run() vs read_capture + "
                       "reconstruction)", o["tool_cpu_s"] / no, g_read.cpu_s / n, TARGET))
    print(f"  wall-clock: {(o['solver_best_s'] / no) / (g.wall_s / n):,.1f}x and "
          f"{(o['tool_best_s'] / no) / (g_read.wall_s / n):,.1f}x")
    print(f"long trial (fixed costs amortised): OpenSim's solver {C.us(per_os)}/frame vs "
          f"gaitlab {C.us(g_long.cpu_s / lf)}/frame: {per_os / (g_long.cpu_s / lf):,.0f}x")
    result.update({"opensim": o, "ratio_excluding_reading": per_os / per_g,
                   "ratio_including_reading": (o["tool_cpu_s"] / no) / (g_read.cpu_s / n)})
    print(json.dumps({k: v for k, v in result.items() if k != "opensim"}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
