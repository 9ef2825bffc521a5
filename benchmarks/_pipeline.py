"""gaitlab's end-to-end analysis as the benchmarks run it: capture file -> joint torques.

:func:`analyze_file` is what ``gaitlab analyze INPUT --out DIR ...`` does (the same
:func:`gaitlab.analysis.analyze.analyze` job): read the capture (and the static trial and
the ground-reaction file), model, kinematics, support phases, ground reactions estimated
from the kinematics, inverse dynamics (estimated and measured reactions), written files.
The PNG plots are left out by default (drawing is not capture-to-torques).

:func:`calibrate_subject` calibrates the subject once on its static trial
(:func:`gaitlab.analysis.calibration.calibrate`, as a lab analysing many trials of one
subject does); ``analyze_file(..., calibration=cal, outputs="motion")`` then analyses a
trial with it and writes only what OpenSim's IK and ID tools write (joint_angles.mot,
inverse_dynamics*.sto).

Run as a script it analyses one capture in this (fresh) process and prints one JSON line
with its timings and this process's peak resident memory; bench_long_capture.py runs it
as a child process to measure the memory of the analysis alone.
"""

from __future__ import annotations

import dataclasses
import json
import resource
import sys
import time
from pathlib import Path


def settings_for(**kwargs):
    """:class:`AnalysisSettings` with the keywords it knows (others are dropped)."""
    from gaitlab.analysis.analyze import AnalysisSettings

    known = {f.name for f in dataclasses.fields(AnalysisSettings)}
    return AnalysisSettings(**{k: v for k, v in kwargs.items() if k in known and v is not None})


def calibrate_subject(static, trial=None, dof=38):
    """The subject calibrated on the static trial ``static`` (path), for trials with the
    labels of ``trial`` (a path; None: the static trial's own labels)."""
    from gaitlab.analysis.calibration import calibrate
    from gaitlab.io import read_capture

    labels = read_capture(trial).markers.labels if trial is not None else ()
    return calibrate(static, settings_for(dof=dof), trial_labels=labels)


def analyze_file(path: str | Path, *, static=None, grf=None, external_loads=None,
                 mass_kg=None, out_dir=None, dof=38, plots=False, **more):
    """Analyse ``path`` end to end; returns ``(AnalysisResult, seconds)`` (wall-clock).
    ``more``: further :class:`AnalysisSettings` (``calibration``, ``outputs``...)."""
    result, wall, _ = analyze_file_timed(path, static=static, grf=grf,
                                         external_loads=external_loads, mass_kg=mass_kg,
                                         out_dir=out_dir, dof=dof, plots=plots, **more)
    return result, wall


def analyze_file_timed(path: str | Path, *, static=None, grf=None, external_loads=None,
                       mass_kg=None, out_dir=None, dof=38, plots=False, **more):
    """As :func:`analyze_file`; returns ``(AnalysisResult, wall seconds, CPU seconds)``
    (this process's CPU time, ``time.process_time``)."""
    from gaitlab.analysis.analyze import analyze
    from gaitlab.jobs import run_job

    settings = settings_for(static=static, grf=grf, external_loads=external_loads,
                            mass_kg=mass_kg, out_dir=out_dir, dof=dof, plots=plots, **more)
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        result = run_job(analyze(Path(path), settings))
    except TypeError:  # an analyze() that takes a Capture only
        from gaitlab.io import read_capture

        capture = read_capture(path, grf=grf, external_loads=external_loads)
        result = run_job(analyze(capture, settings))
    return result, time.perf_counter() - t0, time.process_time() - c0


def has_torques(result) -> bool:
    """Whether the analysis computed joint loads (its dynamics stage ran)."""
    dyn = getattr(result, "dynamics", None)
    return dyn is not None and getattr(dyn, "loads", None) is not None


def _peak_rss_mb() -> float:
    # Linux reports ru_maxrss in KiB
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


if __name__ == "__main__":
    args = json.loads(sys.argv[1])
    t_start = time.perf_counter()
    c_start = time.process_time()
    import numpy  # noqa: F401  (imports counted apart from the analysis)

    import gaitlab.analysis.analyze  # noqa: F401

    t_imported = time.perf_counter()
    rss_imported = _peak_rss_mb()
    warm = args.pop("warm_up", None)
    warm_s = None
    if warm:
        # the modules the analysis imports on first use, loaded by a short analysis first
        # (start-up, not the analysis of the long capture)
        _, warm_s = analyze_file(warm.pop("path"), **warm)
    result, seconds, analysis_cpu = analyze_file_timed(args.pop("path"), **args)
    print(json.dumps({
        "seconds": seconds,
        "analysis_cpu_seconds": analysis_cpu,
        "cpu_seconds": time.process_time() - c_start,
        "import_seconds": t_imported - t_start,
        "warm_up_seconds": warm_s,
        "frames": int(len(result.time)),
        "rate_hz": float(result.rate_hz),
        "torques": has_torques(result),
        "timings_s": {k: float(v) for k, v in getattr(result, "timings_s", {}).items()},
        "files": sorted(getattr(result, "files", {}) or {}),
        "peak_rss_mb": _peak_rss_mb(),
        "rss_after_imports_mb": rss_imported,
    }))
