"""OpenSim side of the benchmarks; runs inside the OpenSim venv (opensim + numpy only).

    python _opensim_worker.py ik '{"model": ..., "trc": ..., "start": 0.4, "end": 1.6, ...}'
    python _opensim_worker.py id '{"model": ..., "coordinates": ..., "external_loads": ...}'
    python _opensim_worker.py replay '{"model": ..., "motion": ..., "trc": ...}'
    python _opensim_worker.py loads '{"model": ..., "coordinates": ..., "external_loads": ...}'

Prints one JSON line.  Every time is measured here around the OpenSim call itself, so
interpreter start-up, ``import opensim`` and loading the model never count; both the
wall-clock time (``time.perf_counter``) and this process's CPU time
(``time.process_time``, all threads) are kept, each the best of ``repeat`` runs (the
figures most favourable to OpenSim).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import opensim as osim


class _Clock:
    """Wall-clock and CPU seconds of a block."""

    def __enter__(self):
        self.w0, self.c0 = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc):
        self.wall = time.perf_counter() - self.w0
        self.cpu = time.process_time() - self.c0

# The foot's toe joint carries no marker task in this marker set: hold it at zero, as
# the OpenSim example's result (mtp_angle = 0 throughout) shows it was held.
_HELD_AT_ZERO = ("mtp_angle_r", "mtp_angle_l")
_HELD_WEIGHT = 1000.0


def _quiet() -> None:
    osim.Logger.setLevelString("error")


def _marker_names(model: osim.Model, labels: set[str]) -> list[str]:
    ms = model.getMarkerSet()
    return [ms.get(i).getName() for i in range(ms.getSize()) if ms.get(i).getName() in labels]


def _task_set(names: list[str], weight: float) -> osim.IKTaskSet:
    tasks = osim.IKTaskSet()
    for n in names:
        t = osim.IKMarkerTask()
        t.setName(n)
        t.setApply(True)
        t.setWeight(weight)
        tasks.cloneAndAppend(t)
    for c in _HELD_AT_ZERO:
        t = osim.IKCoordinateTask()
        t.setName(c)
        t.setApply(True)
        t.setWeight(_HELD_WEIGHT)
        t.setValueType(osim.IKCoordinateTask.ManualValue)
        t.setValue(0.0)
        tasks.cloneAndAppend(t)
    return tasks


def _frames(times: list[float], start: float, end: float) -> list[int]:
    return [i for i, t in enumerate(times) if start - 1e-6 <= t <= end + 1e-6]


def ik(a: dict) -> dict:
    """InverseKinematicsTool on the window; then the same solve without file reading."""
    _quiet()
    out = Path(a["out_dir"])
    out.mkdir(parents=True, exist_ok=True)
    repeat = int(a.get("repeat", 3))
    model = osim.Model(a["model"])
    table = osim.TimeSeriesTableVec3(a["trc"])
    names = _marker_names(model, set(table.getColumnLabels()))
    weight = float(a.get("weight", 1.0))
    times = list(table.getIndependentColumn())
    frames = _frames(times, a["start"], a["end"])
    mot = out / "opensim_ik.mot"

    # 1. The tool, as a lab runs it: reads the TRC, solves every frame, writes the .mot.
    tool_s, tool_cpu = [], []
    for _ in range(repeat):
        tool = osim.InverseKinematicsTool()
        tool.setModel(model)
        tool.set_IKTaskSet(_task_set(names, weight))
        tool.setMarkerDataFileName(a["trc"])
        tool.setStartTime(a["start"])
        tool.setEndTime(a["end"])
        tool.setOutputMotionFileName(str(mot))
        tool.set_report_errors(False)
        with _Clock() as clock:
            ok = tool.run()
        tool_s.append(clock.wall)
        tool_cpu.append(clock.cpu)
        if not ok:
            return {"error": "InverseKinematicsTool.run() returned false"}

    # 2. The solver alone (what the tool runs per frame), markers already in memory.
    solver_s, solver_cpu, assemble_s, track_s = [], [], [], []
    for _ in range(repeat):
        state = model.initSystem()
        weights = osim.SetMarkerWeights()
        for n in names:
            weights.cloneAndAppend(osim.MarkerWeight(n, weight))
        mref = osim.MarkersReference(table, weights)
        cref = osim.SimTKArrayCoordinateReference()
        for c in _HELD_AT_ZERO:
            ref = osim.CoordinateReference(c, osim.Constant(0.0))
            ref.setWeight(_HELD_WEIGHT)
            cref.push_back(ref)
        solver = osim.InverseKinematicsSolver(model, mref, cref, float("inf"))
        solver.setAccuracy(1e-5)
        state.setTime(times[frames[0]])
        c0 = time.process_time()
        t0 = time.perf_counter()
        solver.assemble(state)
        t1 = time.perf_counter()
        for i in frames[1:]:
            state.setTime(times[i])
            solver.track(state)
        t2 = time.perf_counter()
        solver_cpu.append(time.process_time() - c0)
        solver_s.append(t2 - t0)
        assemble_s.append(t1 - t0)
        track_s.append((t2 - t1) / max(len(frames) - 1, 1))
    best = min(range(repeat), key=lambda k: solver_s[k])
    return {
        "opensim_version": osim.__version__,
        "frames": len(frames),
        "markers": len(names),
        "marker_weight": weight,
        "held_at_zero": list(_HELD_AT_ZERO),
        "tool_s": tool_s,
        "tool_best_s": min(tool_s),
        "tool_cpu_s": min(tool_cpu),
        "solver_s": solver_s,
        "solver_best_s": solver_s[best],
        "solver_cpu_s": min(solver_cpu),
        "assemble_s": assemble_s[best],
        "track_mean_s": track_s[best],
        "ik_mot": str(mot),
    }


def _id_tool(a: dict, model: osim.Model, start: float, end: float, out: Path, name: str):
    tool = osim.InverseDynamicsTool()
    tool.setModel(model)
    excluded = osim.ArrayStr()
    excluded.append("Muscles")  # generalized forces from the skeleton alone
    tool.setExcludedForces(excluded)
    tool.setCoordinatesFileName(a["coordinates"])
    tool.setExternalLoadsFileName(a["external_loads"])
    tool.setLowpassCutoffFrequency(float(a.get("cutoff_hz", 6.0)))
    tool.setStartTime(start)
    tool.setEndTime(end)
    tool.setResultsDir(str(out))
    tool.setOutputGenForceFileName(name)
    with _Clock() as clock:
        ok = tool.run()
    return clock.wall, clock.cpu, ok


def _rows(path: Path) -> int:
    lines = path.read_text().splitlines()
    head = next(i for i, s in enumerate(lines) if s.strip().lower() == "endheader")
    return sum(1 for s in lines[head + 2:] if s.strip())


def id_(a: dict) -> dict:
    """InverseDynamicsTool on the window (measured GRF as external loads), and on a
    short window to separate its fixed cost from the per-frame cost."""
    _quiet()
    out = Path(a["out_dir"])
    out.mkdir(parents=True, exist_ok=True)
    repeat = int(a.get("repeat", 3))
    model = osim.Model(a["model"])
    full_s, short_s, full_cpu, short_cpu = [], [], [], []
    short_end = a["start"] + float(a.get("short_s", 0.1))
    for _ in range(repeat):
        t, c, ok = _id_tool(a, model, a["start"], a["end"], out, "opensim_id.sto")
        if not ok:
            return {"error": "InverseDynamicsTool.run() returned false"}
        full_s.append(t)
        full_cpu.append(c)
        t, c, _ = _id_tool(a, model, a["start"], short_end, out, "opensim_id_short.sto")
        short_s.append(t)
        short_cpu.append(c)
    n_full = _rows(out / "opensim_id.sto")
    n_short = _rows(out / "opensim_id_short.sto")
    marginal = (min(full_cpu) - min(short_cpu)) / max(n_full - n_short, 1)
    return {
        "opensim_version": osim.__version__,
        "frames": n_full,
        "tool_s": full_s,
        "tool_best_s": min(full_s),
        "tool_cpu_s": min(full_cpu),
        "short_frames": n_short,
        "short_best_s": min(short_s),
        "short_cpu_s": min(short_cpu),
        "marginal_per_frame_s": marginal,
        "id_sto": str(out / "opensim_id.sto"),
    }


def replay(a: dict) -> dict:
    """Load a motion file into the model and pose it frame by frame: which columns the
    model takes, and how far its markers land from the measured ones (m)."""
    _quiet()
    model = osim.Model(a["model"])
    state = model.initSystem()
    table = osim.TimeSeriesTable(a["motion"])
    labels = list(table.getColumnLabels())
    coords = model.getCoordinateSet()
    names = [coords.get(i).getName() for i in range(coords.getSize())]
    in_degrees = table.getTableMetaDataAsString("inDegrees").strip().lower() == "yes"
    trc = osim.TimeSeriesTableVec3(a["trc"])
    scale = 0.001 if trc.getTableMetaDataAsString("Units").strip().lower() == "mm" else 1.0
    trc_labels = list(trc.getColumnLabels())
    markers = model.getMarkerSet()
    common = [markers.get(i).getName() for i in range(markers.getSize())
              if markers.get(i).getName() in trc_labels]
    trc_times = list(trc.getIndependentColumn())
    per_frame = []
    for r, t in enumerate(table.getIndependentColumn()):
        row = table.getRowAtIndex(r)
        for j, label in enumerate(labels):
            if label in names:
                c = coords.get(label)
                v = row[j]
                if in_degrees and c.getMotionType() == 1:  # rotational
                    v = v * 3.141592653589793 / 180.0
                c.setValue(state, v, False)
        model.realizePosition(state)
        k = min(range(len(trc_times)), key=lambda i: abs(trc_times[i] - t))
        measured = trc.getRowAtIndex(k)
        d = []
        for m in common:
            p = markers.get(m).getLocationInGround(state)
            q = measured[trc_labels.index(m)]
            if q[0] == q[0]:  # not NaN
                d.append(sum((p[i] - q[i] * scale) ** 2 for i in range(3)) ** 0.5)
        per_frame.append(sum(d) / len(d))
    return {
        "opensim_version": osim.__version__,
        "columns": labels,
        "taken": [x for x in labels if x in names],
        "model_coordinates_missing": [n for n in names if n not in labels],
        "markers": len(common),
        "frames": len(per_frame),
        "mean_marker_distance_m": sum(per_frame) / len(per_frame),
        "max_frame_marker_distance_m": max(per_frame),
    }


def loads(a: dict) -> dict:
    """InverseDynamicsTool once with the given coordinates and ExternalLoads file."""
    _quiet()
    out = Path(a["out_dir"])
    out.mkdir(parents=True, exist_ok=True)
    model = osim.Model(a["model"])
    _, _, ok = _id_tool(a, model, a["start"], a["end"], out, a.get("name", "id.sto"))
    if not ok:
        return {"error": "InverseDynamicsTool.run() returned false"}
    return {"opensim_version": osim.__version__, "id_sto": str(out / a.get("name", "id.sto")),
            "frames": _rows(out / a.get("name", "id.sto"))}


if __name__ == "__main__":
    task, args = sys.argv[1], json.loads(sys.argv[2])
    try:
        result = {"ik": ik, "id": id_, "replay": replay, "loads": loads}[task](args)
    except Exception as exc:  # reported to the benchmark, which prints it
        result = {"error": f"{type(exc).__name__}: {exc}"}
    print(json.dumps(result))
