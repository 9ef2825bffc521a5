"""Inverse dynamics per frame, and capture to torques: gaitlab against OpenSim.

    python benchmarks/bench_inverse_dynamics.py [--long-frames N] [--no-opensim]

Same trial and frames: OpenSim's example subject01_walk1 (treadmill, 72.6 kg), 0.4-1.6 s.

1. Inverse dynamics per frame.  OpenSim: ``InverseDynamicsTool.run()`` with the measured
   ground reactions as external loads (subject01_walk1_grf.xml, muscles excluded, 6 Hz
   coordinate filter as in the example) and OpenSim's own IK result of the same frames
   as coordinates; the tool reads its files, filters and differentiates the coordinates
   and solves every frame -- timed as a whole (it cannot be split), and also on a short
   window to separate its per-frame cost from its fixed cost.  gaitlab: from the
   kinematics of the frames (the analysis' segment motion), support phases detected from
   the feet, ground reactions estimated from the motion alone (the default split),
   Newton-Euler joint loads and their generalized forces -- the harder problem, with no
   force plate.
2. End to end.  OpenSim: ``InverseKinematicsTool.run()`` + ``InverseDynamicsTool.run()``
   on the frames (the scaled model given: its calibration, the Scale tool, is not
   timed).  gaitlab, the same work: the subject calibrated once beforehand on the static
   trial (``gaitlab.analysis.calibration.calibrate``, untimed, the counterpart of the
   scaled model), then the analysis job on a TRC holding those frames with that
   calibration and ``outputs="motion"``: reading the TRC, the GRF file and the
   ExternalLoads XML, lab axes, gaps and filtering, articular centres, joint angles of
   the one requested structure (38 dofs), segment derivatives and their filters,
   support, estimated-GRF and measured-GRF inverse dynamics, and writing the files
   OpenSim's tools write (joint_angles.mot, inverse_dynamics.sto and
   inverse_dynamics_measured.sto).  Printed beside it, as a second line: the full
   ``gaitlab analyze`` job (the static trial read and calibrated, the 26-dof structure
   for comparison, the report's checks, model.json, summary.json, support.csv and
   grf_estimated.*; PNG plots left out).

Times are process CPU time, best of N runs (wall-clock in brackets).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402
from _opensim_env import opensim_or_report, opensim_version, run_opensim  # noqa: E402
from _pipeline import analyze_file, calibrate_subject, has_torques  # noqa: E402

TARGET_ID = 100.0
TARGET_E2E = 50.0


def _map_frames(obj, n: int, fn):
    """A copy of a dataclass whose frame arrays (first axis ``n``) go through ``fn``."""
    changes = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == n:
            changes[f.name] = fn(v)
        elif isinstance(v, dict) and v and all(isinstance(x, np.ndarray) for x in v.values()):
            changes[f.name] = {k: fn(x) if x.shape[:1] == (n,) else x for k, x in v.items()}
    return dataclasses.replace(obj, **changes)


def _motion_frames(bm, fn, time=None):
    """The body motion with every per-frame array mapped by ``fn`` (slice or tile)."""
    n = bm.n_frames
    segs = tuple(_map_frames(s, n, fn) for s in bm.segments)
    feet = {k: _map_frames(f, n, fn) for k, f in bm.feet.items()}
    t = fn(bm.time) if time is None else time
    return dataclasses.replace(bm, time=t, segments=segs, feet=feet)


def _dynamics(bm, skeleton, q, rots):
    """The timed work: support -> GRF from kinematics -> Newton-Euler -> generalized forces."""
    from gaitlab.dynamics import detect_support, estimate_grf, inverse_dynamics

    # A fresh BodyMotion of the same arrays: what it caches (its stacked segment arrays,
    # centre of mass) is computed in every timed run, as it is once per analysis.
    bm = dataclasses.replace(bm)
    support = detect_support(bm)
    estimate = estimate_grf(bm, support)
    loads = inverse_dynamics(bm, estimate)
    try:
        from gaitlab.analysis.generalized_forces import generalized_forces
    except ImportError:
        return loads
    return generalized_forces(skeleton, q, loads, rots)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--long-frames", type=int, default=60000)
    ap.add_argument("--no-opensim", action="store_true")
    args = ap.parse_args()
    C.check_data()
    C.header("Inverse dynamics per frame and capture to torques: gaitlab vs OpenSim")
    common = dict(static=str(C.STATIC_TRC), grf=str(C.GRF_MOT),
                  external_loads=str(C.GRF_XML), mass_kg=C.MASS_KG)

    # ---------------------------------------------------------------- gaitlab
    full, _ = analyze_file(C.WALK_TRC, **common)
    bm_full = full.body_motion()
    skel, q_full, rots_full = full.angles.skeleton, full.angles.q, full.segment_rotation
    t = full.time
    sel = (t >= C.WINDOW[0] - 1e-9) & (t <= C.WINDOW[1] + 1e-9)
    n = int(sel.sum())
    bm = _motion_frames(bm_full, lambda a: a[sel])
    q = q_full[sel]
    rots = {k: v[sel] for k, v in rots_full.items()}
    g_id = C.best_of(lambda: _dynamics(bm, skel, q, rots), runs=20, min_time_s=2.0)
    nf = bm_full.n_frames
    g_id_full = C.best_of(lambda: _dynamics(bm_full, skel, q_full, rots_full), runs=10,
                          min_time_s=1.0)
    reps = max(1, args.long_frames // nf)
    nl = reps * nf
    bm_long = _motion_frames(bm_full, lambda a: np.concatenate([a] * reps),
                             time=np.arange(nl) / bm_full.rate_hz)
    g_id_long = C.best_of(lambda: _dynamics(bm_long, skel, np.concatenate([q_full] * reps),
                                            {k: np.concatenate([v] * reps)
                                             for k, v in rots_full.items()}), runs=2)

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        window_trc = tmp / "subject01_walk1_window.trc"
        nw = C.crop_trc(C.WALK_TRC, window_trc, *C.WINDOW)
        # The calibrated path: the subject calibrated once (untimed), only OpenSim's files.
        cal = calibrate_subject(C.STATIC_TRC, window_trc)
        fast = {**{k: v for k, v in common.items() if k != "static"}, "calibration": cal,
                "outputs": "motion"}
        res_c, _ = analyze_file(window_trc, out_dir=tmp / "out_c", **fast)
        torques_c = has_torques(res_c)
        files_c = sorted(res_c.files)
        g_cal = C.best_of(lambda: analyze_file(window_trc, out_dir=tmp / "out_c", **fast),
                          runs=20, min_time_s=2.0)
        stages_c = getattr(res_c, "timings_s", {})
        g_cal_full = C.best_of(lambda: analyze_file(C.WALK_TRC, out_dir=tmp / "out_cf",
                                                    **fast), runs=5)
        # The full analyze job, as `gaitlab analyze` runs it.
        res_w, _ = analyze_file(window_trc, out_dir=tmp / "out_w", **common)
        torques = has_torques(res_w)
        g_e2e = C.best_of(lambda: analyze_file(window_trc, out_dir=tmp / "out_w", **common),
                          runs=5, min_time_s=2.0)
        g_e2e_full = C.best_of(lambda: analyze_file(C.WALK_TRC, out_dir=tmp / "out_f",
                                                    **common), runs=3)
        stages = getattr(res_w, "timings_s", {})

    print(f"frames: {C.WINDOW[0]}-{C.WINDOW[1]} s of {C.WALK_TRC.name}, {n} frames "
          f"(full trial {nf}); process CPU time, best of N runs [wall-clock]")
    print("gaitlab (this interpreter):")
    print(f"  support + GRF from kinematics + Newton-Euler + generalized forces: "
          f"{C.ms(g_id.cpu_s)} for {n} frames = {C.us(g_id.cpu_s / n)}/frame "
          f"[{C.us(g_id.wall_s / n)}]")
    print(f"    whole trial ({nf} frames): {C.us(g_id_full.cpu_s / nf)}/frame; long trial "
          f"({nl} frames): {g_id_long.cpu_s:.2f} s = {C.us(g_id_long.cpu_s / nl)}/frame")
    print(f"  end to end, subject calibrated beforehand, analysis of a {nw}-frame TRC (read "
          f"TRC + GRF + XML, 38-dof joint angles, derivatives, support, estimated- and "
          f"measured-GRF ID, {' + '.join(files_c)} written): {C.ms(g_cal.cpu_s)} = "
          f"{C.us(g_cal.cpu_s / nw)}/frame [{C.us(g_cal.wall_s / nw)}]"
          + ("" if torques_c else "  (NO torques computed?)"))
    if stages_c:
        print("    its stages (timings_s, wall): " + ", ".join(
            f"{k} {C.ms(v)}" for k, v in stages_c.items()))
    print(f"    whole trial ({nf} frames): {C.ms(g_cal_full.cpu_s)} = "
          f"{C.us(g_cal_full.cpu_s / nf)}/frame")
    print(f"  full gaitlab analyze job of the {nw}-frame TRC (also reads and calibrates the "
          f"static trial, the 26-dof comparison, report checks, model.json, summary.json, "
          f"support.csv, grf_estimated.*): {C.ms(g_e2e.cpu_s)} = "
          f"{C.us(g_e2e.cpu_s / nw)}/frame [{C.us(g_e2e.wall_s / nw)}]"
          + ("" if torques else "  (NO torques computed?)"))
    if stages:
        print("    its stages (timings_s, wall): " + ", ".join(
            f"{k} {C.ms(v)}" for k, v in stages.items()))
    print(f"    whole trial ({nf} frames): {C.ms(g_e2e_full.cpu_s)} = "
          f"{C.us(g_e2e_full.cpu_s / nf)}/frame")
    result: dict = {"frames": n, "gaitlab_id_cpu_s": g_id.cpu_s,
                    "gaitlab_id_long_per_frame_cpu_s": g_id_long.cpu_s / nl,
                    "gaitlab_e2e_cpu_s": g_cal.cpu_s, "gaitlab_e2e_frames": nw,
                    "gaitlab_e2e_full_cpu_s": g_cal_full.cpu_s,
                    "gaitlab_analyze_job_cpu_s": g_e2e.cpu_s,
                    "gaitlab_analyze_job_full_cpu_s": g_e2e_full.cpu_s}
    py, how = opensim_or_report(args.no_opensim, result)
    if py is None:
        return 0

    # ---------------------------------------------------------------- OpenSim
    with tempfile.TemporaryDirectory() as tmp:
        ik = run_opensim(py, "ik", {"model": str(C.MODEL_OSIM), "trc": str(C.WALK_TRC),
                                    "start": C.WINDOW[0], "end": C.WINDOW[1],
                                    "out_dir": tmp, "repeat": 3})
        coords = ik.get("ik_mot", str(C.IK_MOT)) if "error" not in ik else str(C.IK_MOT)
        od = run_opensim(py, "id", {"model": str(C.MODEL_OSIM), "coordinates": coords,
                                    "external_loads": str(C.GRF_XML), "start": C.WINDOW[0],
                                    "end": C.WINDOW[1], "cutoff_hz": 6.0, "out_dir": tmp,
                                    "repeat": 5})
    if "error" in od:
        print(f"\nOpenSim: FAILED ({od['error']}); gaitlab's numbers above only")
        print(json.dumps(result))
        return 0
    no = od["frames"]
    print(f"OpenSim {opensim_version(py)} ({how}):")
    print(f"  InverseDynamicsTool.run(), measured GRF, {no} frames: {C.ms(od['tool_cpu_s'])} = "
          f"{C.us(od['tool_cpu_s'] / no)}/frame [{C.us(od['tool_best_s'] / no)}]; on "
          f"{od['short_frames']} frames {C.ms(od['short_cpu_s'])}, so "
          f"{C.us(od['marginal_per_frame_s'])}/frame beyond its fixed cost")
    if "error" not in ik:
        e2e_os = ik["tool_cpu_s"] + od["tool_cpu_s"]
        print(f"  end to end: InverseKinematicsTool.run() {C.ms(ik['tool_cpu_s'])} "
              f"({ik['frames']} frames) + InverseDynamicsTool.run() {C.ms(od['tool_cpu_s'])} "
              f"= {C.ms(e2e_os)} = {C.us(e2e_os / ik['frames'])}/frame")
    else:
        e2e_os = None
        print(f"  end to end: IK failed ({ik['error']})")
    print()
    per_os, per_g = od["tool_cpu_s"] / no, g_id.cpu_s / n
    print(C.ratio_line("inverse dynamics per frame (OpenSim ID tool, measured GRF, vs gaitlab "
                       "support + estimated GRF + ID)", per_os, per_g, TARGET_ID))
    print(f"  beyond fixed costs: OpenSim {C.us(od['marginal_per_frame_s'])}/frame vs gaitlab "
          f"long trial {C.us(g_id_long.cpu_s / nl)}/frame: "
          f"{od['marginal_per_frame_s'] / (g_id_long.cpu_s / nl):,.1f}x")
    if e2e_os is not None:
        print(C.ratio_line("end to end per frame (OpenSim IK + ID, scaled model given, vs "
                           "gaitlab analysis, subject calibrated beforehand)",
                           e2e_os / ik["frames"], g_cal.cpu_s / nw, TARGET_E2E))
        print(f"  the full gaitlab analyze job (static trial and report included): "
              f"{(e2e_os / ik['frames']) / (g_e2e.cpu_s / nw):,.1f}x")
        result["ratio_e2e"] = (e2e_os / ik["frames"]) / (g_cal.cpu_s / nw)
        result["ratio_analyze_job"] = (e2e_os / ik["frames"]) / (g_e2e.cpu_s / nw)
    result.update({"ratio_id": per_os / per_g, "opensim_id": od,
                   "opensim_ik_tool_cpu_s": ik.get("tool_cpu_s")})
    print(json.dumps({k: v for k, v in result.items() if k != "opensim_id"}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
