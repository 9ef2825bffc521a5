"""A 10-minute capture at 100 Hz analysed end to end: time and peak memory.

    python benchmarks/bench_long_capture.py [--minutes 10] [--rate 100] [--keep DIR] [--osim]

The capture is OpenSim's example treadmill trial subject01_walk1 (markers 60 Hz, ground
reactions 600 Hz), resampled to ``--rate`` Hz by cubic splines and repeated end to end
for ``--minutes`` minutes: the repeated stretch is the one whose last frame best
matches its first in position and velocity (about two gait cycles of this treadmill
walk), with the small residual mismatch spread over the stretch as a linear ramp, so
that the markers and the ground reactions run on without a jump.  It is written to a
temporary TRC (mm) and a ground-reaction .mot (600 Hz, the plates' own rate) with an
ExternalLoads XML naming the feet; the static trial is the example's.

Then ``gaitlab analyze`` runs on it in a fresh child process (benchmarks/_pipeline.py),
after a warm-up analysis of the short example trial that loads the modules the analysis
imports on first use (``--cold``: none):
reading, calibration, kinematics, support, ground reactions from kinematics, inverse
dynamics (estimated and measured), body mass from the plates, the written files (PNG
plots left out).  Printed: the analysis' time (measured inside the child, from reading
the files to the last file written; interpreter start-up and imports apart), in process
CPU time as the other benchmarks (wall-clock alongside: on a shared machine it counts
the time spent waiting for a processor too), and the
child's peak resident memory (``resource.getrusage(RUSAGE_CHILDREN).ru_maxrss``), against
the targets: under 10 s and under 2 GB.  ``--osim``: the analysis (and its warm-up)
with the scaled model subject01_simbody.osim's joints too (``gaitlab analyze --osim``:
its inverse kinematics on every frame; the targets are those of the analysis without).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402

TARGET_S = 10.0
TARGET_MB = 2048.0
GRF_RATE = 600.0


def _read_trc(path: Path) -> tuple[list[str], np.ndarray]:
    """Header lines and the marker block (frames, 3 x markers), file units."""
    lines = path.read_text().splitlines()
    keys, values = lines[1].split("\t"), lines[2].split("\t")
    width = 3 * int(values[keys.index("NumMarkers")])
    rows = [r.split("\t") for r in lines[5:] if r.strip()]
    data = np.array([[float(c) if c.strip() else np.nan for c in r[2:2 + width]]
                     for r in rows])
    return lines[:5], data


def _read_mot(path: Path) -> tuple[list[str], list[str], np.ndarray]:
    lines = path.read_text().splitlines()
    head = next(i for i, s in enumerate(lines) if s.strip().lower() == "endheader")
    cols = lines[head + 1].split("\t")
    return lines[:head + 1], cols, np.loadtxt(lines[head + 2:], ndmin=2)


def _loop(x: np.ndarray, start: int, length: int) -> np.ndarray:
    """Rows ``start .. start + length - 1`` of ``x`` minus a ramp that makes the row after
    the last equal to the first (the stretch then repeats without a jump)."""
    delta = x[start + length] - x[start]
    ramp = np.arange(length)[:, None] / length
    return x[start:start + length] - ramp * delta


def _best_stretch(x: np.ndarray, rate: float) -> tuple[int, int]:
    """``(start, length)`` whose end best continues its start (position and velocity)."""
    n = x.shape[0]
    v = np.gradient(x, axis=0)
    scale_x = np.nanstd(x, axis=0) + 1e-9
    scale_v = np.nanstd(v, axis=0) + 1e-9
    best, arg = np.inf, (0, n - 1)
    for length in range(int(0.8 * rate), n - 2):
        for start in range(0, n - length - 1):
            dx = (x[start + length] - x[start]) / scale_x
            dv = (v[start + length] - v[start]) / scale_v
            cost = float(np.nanmean(dx * dx) + np.nanmean(dv * dv)) / length ** 0.5
            if cost < best:
                best, arg = cost, (start, length)
    return arg


def make_capture(folder: Path, minutes: float, rate: float) -> dict[str, Path | int | float]:
    """Write the long TRC, GRF .mot and ExternalLoads XML into ``folder``."""
    head, markers = _read_trc(C.WALK_TRC)
    src_rate = float(head[2].split("\t")[0])
    n_src = markers.shape[0]
    t_src = np.arange(n_src) / src_rate
    t_new = np.arange(0.0, t_src[-1], 1.0 / rate)
    m100 = CubicSpline(t_src, markers, axis=0)(t_new)
    start, length = _best_stretch(m100, rate)
    total = int(round(minutes * 60.0 * rate))
    reps = total // length + 1
    loop = _loop(m100, start, length)
    long_markers = np.tile(loop, (reps, 1))[:total]
    times = np.arange(total) / rate
    # TRC: the original header with the new rate and frame count
    keys, values = head[1].split("\t"), head[2].split("\t")
    for i, k in enumerate(keys):
        if i < len(values) and k.strip() in ("DataRate", "CameraRate", "OrigDataRate"):
            values[i] = f"{rate:.2f}"
        if i < len(values) and k.strip() in ("NumFrames", "OrigNumFrames"):
            values[i] = str(total)
    head = [head[0], head[1], "\t".join(values), head[3], head[4]]
    trc = folder / "long_walk.trc"
    block = np.column_stack([np.arange(1, total + 1), times, long_markers])
    with open(trc, "w") as f:
        f.write("\n".join(head) + "\n\n")
        np.savetxt(f, block, fmt=["%d", "%.5f"] + ["%.5f"] * long_markers.shape[1],
                   delimiter="\t")
    # GRF at 600 Hz over the same stretch of time, repeated the same way
    g_head, g_cols, grf = _read_mot(C.GRF_MOT)
    g_rate = 1.0 / float(np.median(np.diff(grf[:, 0])))
    k = int(round(g_rate / rate))
    g_loop = _loop(grf[:, 1:], start * k, length * k)
    g_total = total * k
    g_long = np.tile(g_loop, (reps, 1))[:g_total]
    g_time = np.arange(g_total) / g_rate
    g_head = [("nRows=" + str(g_total)) if h.startswith("nRows") else h for h in g_head]
    mot = folder / "long_walk_grf.mot"
    with open(mot, "w") as f:
        f.write("\n".join(s.rstrip("\t") for s in g_head) + "\n" + "\t".join(g_cols) + "\n")
        np.savetxt(f, np.column_stack([g_time, g_long]), fmt="%.6f", delimiter="\t")
    xml = folder / "long_walk_grf.xml"
    xml.write_text(C.GRF_XML.read_text().replace(C.GRF_MOT.name, mot.name))
    return {"trc": trc, "mot": mot, "xml": xml, "frames": total,
            "stretch_s": (start / rate, (start + length) / rate), "grf_rows": g_total}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--keep", metavar="DIR", help="write the capture and results here")
    ap.add_argument("--osim", action="store_true",
                    help="with the scaled OpenSim model's joints (--osim subject01_simbody.osim)")
    ap.add_argument("--cold", action="store_true",
                    help="no warm-up analysis in the child: its first-use imports count too")
    args = ap.parse_args()
    C.check_data()
    C.header(f"A {args.minutes:g}-minute capture at {args.rate:g} Hz analysed end to end"
             + (f" with --osim {C.MODEL_OSIM.name}" if args.osim else ""))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.keep) if args.keep else Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        cap = make_capture(folder, args.minutes, args.rate)
        print(f"capture: {cap['frames']} frames at {args.rate:g} Hz "
              f"({cap['frames'] / args.rate / 60:.1f} min; repeated stretch "
              f"{cap['stretch_s'][0]:.2f}-{cap['stretch_s'][1]:.2f} s of {C.WALK_TRC.name}), "
              f"{cap['grf_rows']} GRF rows at 600 Hz; TRC "
              f"{cap['trc'].stat().st_size / 1e6:.0f} MB, .mot "
              f"{cap['mot'].stat().st_size / 1e6:.0f} MB (written in "
              f"{time.perf_counter() - t0:.1f} s, not timed)")
        job = {"path": str(cap["trc"]), "static": str(C.STATIC_TRC), "grf": str(cap["mot"]),
               "external_loads": str(cap["xml"]), "out_dir": str(folder / "analysis")}
        if not args.cold:
            job["warm_up"] = {"path": str(C.WALK_TRC), "static": str(C.STATIC_TRC),
                              "grf": str(C.GRF_MOT), "external_loads": str(C.GRF_XML),
                              "out_dir": str(folder / "warm_up")}
        if args.osim:
            for j in (job, job.get("warm_up")):
                if j is not None:
                    j["osim_model"] = str(C.MODEL_OSIM)
        w0 = time.perf_counter()
        r = subprocess.run([sys.executable, str(Path(__file__).with_name("_pipeline.py")),
                            json.dumps(job)], capture_output=True, text=True, timeout=1800)
        child_wall = time.perf_counter() - w0
        peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
        if r.returncode != 0:
            print("the analysis FAILED:\n" + r.stderr[-3000:])
            return 1
        out = json.loads(r.stdout.strip().splitlines()[-1])
    print(f"analysis (child process): {out['frames']} frames, torques computed: "
          f"{out['torques']}, files: {', '.join(out['files'])}")
    stages = out.get("timings_s", {})
    if stages:
        print("  stages (timings_s): " + ", ".join(f"{k} {v:.2f} s" for k, v in stages.items()))
    warm = out.get("warm_up_seconds")
    cpu = out.get("analysis_cpu_seconds", out["seconds"])
    print(f"  time, reading to last file written: {cpu:.2f} s of process CPU time "
          f"[{out['seconds']:.2f} s wall-clock] ({cpu / out['frames'] * 1e6:.1f} us/frame); "
          f"the child in all "
          f"{child_wall:.2f} s: interpreter start-up and imports {out['import_seconds']:.2f} s"
          + (f", warm-up analysis of {C.WALK_TRC.name} (first-use imports) {warm:.2f} s"
             if warm is not None else ""))
    print(f"  peak memory (child's max RSS): {peak_mb:,.0f} MB "
          f"(after imports: {out['rss_after_imports_mb']:,.0f} MB)")
    print()
    ok_t = cpu < TARGET_S
    ok_m = peak_mb < TARGET_MB
    print(f"time {cpu:.2f} s CPU [{out['seconds']:.2f} s wall] vs target < {TARGET_S:g} s: "
          f"{'meets' if ok_t else 'ABOVE'}")
    print(f"peak memory {peak_mb:,.0f} MB vs target < {TARGET_MB:,.0f} MB: "
          f"{'meets' if ok_m else 'ABOVE'}")
    print(json.dumps({"frames": out["frames"], "cpu_seconds": cpu, "seconds": out["seconds"],
                      "child_wall_s": child_wall, "peak_rss_mb": peak_mb,
                      "timings_s": stages}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
