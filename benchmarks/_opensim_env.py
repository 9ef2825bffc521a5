"""OpenSim for the benchmarks, in its own virtual environment (never gaitlab's).

:func:`opensim_python` returns the interpreter of ``benchmarks/.opensim-venv`` (created
with ``pip install opensim numpy`` the first time; ``opensim`` is on PyPI, 4.6 supports
CPython 3.11), or None with the reason it cannot be had.  :func:`run_opensim` runs one
task of ``_opensim_worker.py`` in that interpreter as a subprocess and returns the JSON
it prints: the worker times its own work, so interpreter start-up, ``import opensim``
and model loading never count.

Environment: ``GAITLAB_BENCH_OPENSIM_PYTHON`` points at an existing interpreter that has
``opensim`` (skips the venv); ``GAITLAB_BENCH_NO_OPENSIM=1`` skips OpenSim altogether.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import venv
from pathlib import Path

HERE = Path(__file__).resolve().parent
VENV = HERE / ".opensim-venv"
WORKER = HERE / "_opensim_worker.py"
_PACKAGES = ("opensim", "numpy")


def _has_opensim(python: Path) -> str | None:
    """None when ``python`` imports opensim, else the error it printed."""
    try:
        r = subprocess.run([str(python), "-c", "import opensim; print(opensim.__version__)"],
                           capture_output=True, text=True, timeout=300)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return str(exc)
    if r.returncode != 0:
        return (r.stderr.strip().splitlines() or ["import opensim failed"])[-1]
    return None


def opensim_version(python: Path) -> str:
    r = subprocess.run([str(python), "-c", "import opensim; print(opensim.__version__)"],
                       capture_output=True, text=True, timeout=300)
    return r.stdout.strip()


def opensim_python(log=print) -> tuple[Path | None, str]:
    """The interpreter that runs OpenSim, creating the venv if needed; (None, why) if not."""
    if os.environ.get("GAITLAB_BENCH_NO_OPENSIM"):
        return None, "GAITLAB_BENCH_NO_OPENSIM is set"
    given = os.environ.get("GAITLAB_BENCH_OPENSIM_PYTHON")
    if given:
        err = _has_opensim(Path(given))
        return (Path(given), "given") if err is None else (None, f"{given}: {err}")
    py = VENV / "bin" / "python"
    if py.exists() and _has_opensim(py) is None:
        return py, "existing venv"
    log(f"[opensim] creating {VENV} and installing {' '.join(_PACKAGES)} from PyPI "
        "(once; a few minutes)...")
    try:
        venv.EnvBuilder(with_pip=True, clear=py.exists()).create(VENV)
        r = subprocess.run([str(py), "-m", "pip", "install", "--quiet", *_PACKAGES],
                           capture_output=True, text=True, timeout=1800)
    except (OSError, subprocess.SubprocessError) as exc:
        return None, f"could not create the OpenSim venv: {exc}"
    if r.returncode != 0:
        tail = " | ".join((r.stderr or r.stdout).strip().splitlines()[-3:])
        return None, f"pip install {' '.join(_PACKAGES)} failed: {tail}"
    err = _has_opensim(py)
    if err is not None:
        return None, f"opensim installed but does not import: {err}"
    return py, "venv created"


def opensim_or_report(skip: bool, result: dict) -> tuple[Path | None, str]:
    """The OpenSim interpreter for a benchmark and how it was had (see
    :func:`opensim_python`); None after printing why there is none (``skip``:
    ``--no-opensim``) and the benchmark's own JSON line ``result``."""
    if skip:
        print("\nOpenSim: skipped (--no-opensim)")
        print(json.dumps(result))
        return None, "skipped"
    py, how = opensim_python()
    if py is None:
        print(f"\nOpenSim: NOT AVAILABLE ({how}); gaitlab's numbers above only")
        print(json.dumps(result))
    return py, how


def run_opensim(python: Path, task: str, args: dict, timeout_s: float = 900) -> dict:
    """Run ``_opensim_worker.py task`` with ``args``; its JSON result (``error`` on failure).

    The worker runs in a temporary folder: OpenSim writes its ``opensim.log`` there.
    """
    try:
        with tempfile.TemporaryDirectory() as cwd:
            r = subprocess.run([str(python), str(WORKER), task, json.dumps(args)],
                               capture_output=True, text=True, timeout=timeout_s, cwd=cwd)
    except subprocess.TimeoutExpired:
        return {"error": f"OpenSim {task} took longer than {timeout_s:.0f} s"}
    for line in reversed(r.stdout.strip().splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    tail = " | ".join((r.stderr or r.stdout).strip().splitlines()[-3:])
    return {"error": f"OpenSim {task} failed (exit {r.returncode}): {tail}"}


def run_opensim_ik(python: Path, model: Path, trc: Path, window: tuple[float, float],
                   result: dict):
    """OpenSim's IK (``_opensim_worker.py ik``: tool and solver, five repeats) of ``trc``'s
    ``window`` (s) with ``model``: the worker's JSON and its .mot as a
    :class:`gaitlab.io.mot_reader.OpenSimTable`; None after printing the failure and the
    benchmark's own JSON line ``result``."""
    from gaitlab.io.mot_reader import read_opensim_motion

    with tempfile.TemporaryDirectory() as tmp:
        o = run_opensim(python, "ik", {"model": str(model), "trc": str(trc),
                                       "start": window[0], "end": window[1],
                                       "out_dir": tmp, "repeat": 5})
        if "error" in o:
            print(f"\nOpenSim: FAILED ({o['error']}); gaitlab's numbers above only")
            print(json.dumps(result))
            return None
        return o, read_opensim_motion(o["ik_mot"])


def opensim_ik_or_report(skip: bool, result: dict, model: Path, trc: Path,
                         window: tuple[float, float]):
    """OpenSim found (:func:`opensim_or_report`), its IK run (:func:`run_opensim_ik`) and
    the heading of its numbers printed (version, how it was found, marker tasks, the
    coordinates held): the worker's JSON and its .mot; None when OpenSim is skipped,
    missing or failed (the benchmark's JSON line ``result`` then printed)."""
    py, how = opensim_or_report(skip, result)
    if py is None:
        return None
    run = run_opensim_ik(py, model, trc, window, result)
    if run is None:
        return None
    o = run[0]
    print(f"OpenSim {opensim_version(py)} ({how}), {o['markers']} marker tasks, weight "
          f"{o['marker_weight']:g}, {', '.join(o['held_at_zero'])} held at 0:")
    return run


if __name__ == "__main__":  # python benchmarks/_opensim_env.py: install and report
    exe, how = opensim_python()
    print(exe, how, opensim_version(exe) if exe else "")
    sys.exit(0 if exe else 1)
