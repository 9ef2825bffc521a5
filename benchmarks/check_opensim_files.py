"""Do gaitlab's OpenSim files open and work in OpenSim?  (An interoperability check.)

Not a speed benchmark: it lives here because it needs OpenSim, which only the benchmarks'
own environment has (see README.md, "OpenSim").  It runs ``gaitlab analyze`` on
subject01_walk1 (static trial and measured GRF given), then, in OpenSim 4.6 with the
example's scaled model ``subject01_simbody.osim``:

1. ``joint_angles.mot`` is read as a motion and the model is posed with it frame by
   frame: the columns OpenSim takes as its coordinates, and the mean distance of the
   model's markers from the measured ones — against the same figure for OpenSim's own
   IK result ``subject01_walk1_ik.mot``.  Names, signs, degrees and metres are right when
   the distance stays within a few centimetres: gaitlab's skeleton is its own (not the
   scaled model's), so its segment lengths and pelvis origin differ by about that much.
2. OpenSim's InverseDynamicsTool runs with gaitlab's ``grf_estimated.xml`` /
   ``grf_estimated.mot`` as external loads (and OpenSim's IK coordinates): the flexion
   moments of the hip, knee and ankle from gaitlab's *estimated* ground reactions,
   computed by OpenSim, against OpenSim's example result with the *measured* ones
   (``opensim_inverse_dynamics.sto``), RMSE in N·m/kg and r over 0.4–1.6 s.
3. The same tool runs with gaitlab's ``joint_angles.mot`` as its coordinates.

    python benchmarks/check_opensim_files.py [--keep DIR]

Ends with one JSON line; exits 1 when a file does not load.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import GAIT, GRF_MOT, IK_MOT, MASS_KG, MODEL_OSIM, STATIC_TRC, WALK_TRC, WINDOW
from _opensim_env import opensim_python, run_opensim

from gaitlab.io.mot_reader import read_opensim_table

MOMENTS = ("hip_flexion_r_moment", "hip_flexion_l_moment", "knee_angle_r_moment",
           "knee_angle_l_moment", "ankle_angle_r_moment", "ankle_angle_l_moment")


def _analyze(out: Path) -> None:
    cmd = [sys.executable, "-m", "gaitlab.cli.main", "analyze", str(WALK_TRC), "--static",
           str(STATIC_TRC), "--grf", str(GRF_MOT), "--out", str(out), "--mass", str(MASS_KG)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"gaitlab analyze failed: {r.stderr.strip()}")


def _moment_stats(ours: Path, ref: Path) -> dict:
    names_a, a, _ = read_opensim_table(ours)
    names_b, b, _ = read_opensim_table(ref)
    ta, tb = a[:, names_a.index("time")], b[:, names_b.index("time")]
    keep = (tb >= WINDOW[0]) & (tb <= WINDOW[1])
    out = {}
    for m in MOMENTS:
        x = np.interp(tb[keep], ta, a[:, names_a.index(m)])
        y = b[keep, names_b.index(m)]
        out[m] = {"rmse_nm_per_kg": float(np.sqrt(np.mean((x - y) ** 2)) / MASS_KG),
                  "r": float(np.corrcoef(x, y)[0, 1])}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", type=Path, help="keep gaitlab's and OpenSim's files here")
    args = ap.parse_args(argv)
    python, how = opensim_python()
    if python is None:
        print(f"OpenSim: NOT AVAILABLE ({how})")
        return 1
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        out = root / "gaitlab"
        _analyze(out)
        result: dict = {}
        ok = True
        for name, motion in (("gaitlab", out / "joint_angles.mot"), ("opensim_ik", IK_MOT)):
            r = run_opensim(python, "replay", {"model": str(MODEL_OSIM), "motion": str(motion),
                                               "trc": str(WALK_TRC)})
            if "error" in r:
                print(f"{name}: {motion.name} did not load in OpenSim: {r['error']}")
                ok = False
                continue
            result[f"replay_{name}"] = r
            absent = ", ".join(r["model_coordinates_missing"]) or "none"
            print(f"{motion.name}: OpenSim {r['opensim_version']} takes {len(r['taken'])} of "
                  f"{len(r['columns'])} columns as the model's coordinates "
                  f"(model coordinates absent: {absent}); posed, its {r['markers']} "
                  f"markers lie {100 * r['mean_marker_distance_m']:.2f} cm from the measured "
                  f"ones on average (worst frame {100 * r['max_frame_marker_distance_m']:.2f} "
                  f"cm, {r['frames']} frames)")
        common = {"model": str(MODEL_OSIM), "start": WINDOW[0], "end": WINDOW[1],
                  "cutoff_hz": 6.0}
        runs = {
            "estimated_grf": {**common, "coordinates": str(IK_MOT),
                              "external_loads": str(out / "grf_estimated.xml"),
                              "out_dir": str(root / "opensim_estimated"),
                              "name": "id_estimated_grf.sto"},
            "gaitlab_angles": {**common, "coordinates": str(out / "joint_angles.mot"),
                               "external_loads": str(GAIT / "subject01_walk1_grf.xml"),
                               "out_dir": str(root / "opensim_angles"),
                               "name": "id_gaitlab_angles.sto"},
        }
        for name, a in runs.items():
            r = run_opensim(python, "loads", a)
            if "error" in r:
                print(f"InverseDynamicsTool with {name}: FAILED ({r['error']})")
                ok = False
                continue
            stats = _moment_stats(Path(r["id_sto"]), GAIT / "opensim_inverse_dynamics.sto")
            result[f"id_{name}"] = {"frames": r["frames"], "moments": stats}
            what = ("gaitlab's estimated GRF (grf_estimated.xml), OpenSim's IK"
                    if name == "estimated_grf" else
                    "gaitlab's joint_angles.mot, the measured GRF")
            print(f"InverseDynamicsTool with {what}: {r['frames']} frames; flexion moments "
                  "against OpenSim's example (measured GRF, its IK), RMSE N·m/kg / r:")
            for m, s in stats.items():
                print(f"  {m:22s} {s['rmse_nm_per_kg']:.3f} / {s['r']:.3f}")
    print(json.dumps({"check": "opensim_files", "ok": ok, **result}))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
