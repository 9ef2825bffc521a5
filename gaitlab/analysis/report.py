"""The dynamics part of ``gaitlab analyze``'s output folder and of ``summary.json``.

Files (see :mod:`gaitlab.analysis.outputs` for their formats): ``support.csv``,
``grf_estimated.mot`` and ``grf_estimated.xml``, ``inverse_dynamics.sto``,
``inverse_dynamics_measured.sto`` (with plates or a GRF file), ``grf.png`` and
``joint_torques.png``.

``summary.json`` holds: the body mass used and where it came from; the support phases
(shares, events, treadmill, walking speed); for the estimated ground reactions against
the measured ones, per foot and per component, the method's statistics (RMS(p), E.A,
CC.A, Deriv.) with the RMSE in N/kg and Pearson's r, and per loaded plate when the
plates see only some contacts; the residual force and moment at the pelvis against
OpenSim's guideline; the validity checks; the contact timing errors against the plates;
``timings_s``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gaitlab import __version__
from gaitlab.analysis import outputs
from gaitlab.analysis.dynamics_stage import DynamicsResult
from gaitlab.analysis.generalized_forces import ROOT_COLUMNS, column_name
from gaitlab.analysis.mass import PlateMass
from gaitlab.capture.model import LabFrame
from gaitlab.dynamics.support import PHASES, SIDES
from gaitlab.model.body_model import Subject

__all__ = ["generalized_order", "dynamics_keep", "write_dynamics_files", "dynamics_summary"]


def generalized_order(mot_columns: Sequence[str]) -> list[str]:
    """The generalized-force columns in OpenSim's order for these coordinates."""
    return list(ROOT_COLUMNS) + [column_name(c) for c in mot_columns
                                 if not c.startswith("pelvis_")]


def dynamics_keep(dyn: DynamicsResult, keep: np.ndarray) -> np.ndarray:
    """The frames the dynamics files hold: joint_angles.mot's, where the estimate exists."""
    ok = keep.copy()
    for s in SIDES:
        ok &= np.isfinite(dyn.estimate.force(s)).all(axis=1)
    for name in ROOT_COLUMNS:
        ok &= np.isfinite(dyn.generalized[name])
    return ok


def write_dynamics_files(out: Path, dyn: DynamicsResult, time: np.ndarray, keep: np.ndarray,
                         lab: LabFrame, mot_columns: Sequence[str], source: str, settings,
                         notes: list[str], generalized_only: bool = False
                         ) -> dict[str, str]:
    """Write the dynamics files into ``out``; returns name -> path.  Notes are appended to
    ``notes`` (columns interpolated or zero).  generalized_only: only the generalized
    forces (inverse_dynamics.sto, inverse_dynamics_measured.sto: what OpenSim's
    inverse dynamics tool writes)."""
    files: dict[str, str] = {}
    ok = dynamics_keep(dyn, keep)
    name = Path(source).name
    if generalized_only:
        _write_generalized(out, dyn, time, ok, mot_columns, name, notes, files)
        return files
    files["support.csv"] = str(outputs.write_text(out / "support.csv",
                                                  outputs.support_csv(time, dyn.support, ok)))
    comments = [f"gaitlab {__version__} ground reactions estimated from the kinematics of "
                f"{name}", f"double-support split: {dyn.estimate.strategy}",
                "Forces N (on the body), points m, torques N.m, in the input's lab axes"]
    files["grf_estimated.mot"] = str(outputs.write_grf_mot(
        out / "grf_estimated.mot", time, dyn.estimate.feet, lab, ok, comments))
    files["grf_estimated.xml"] = str(outputs.write_text(
        out / "grf_estimated.xml", outputs.external_loads_xml("grf_estimated.mot")))
    _write_generalized(out, dyn, time, ok, mot_columns, name, notes, files)
    if getattr(settings, "plots", True):
        from gaitlab.analysis import plots

        mass = dyn.body.total_mass_kg
        est = {s: dyn.estimate.force(s) for s in SIDES}
        meas = None if dyn.lab is None else {s: dyn.lab.grf[s].force for s in SIDES}
        files["grf.png"] = str(plots.plot_grf(out / "grf.png", time, est, meas,
                                              dyn.support.contact, mass, ok, title=name))
        files["joint_torques.png"] = str(plots.plot_joint_torques(
            out / "joint_torques.png", time, dyn.generalized, dyn.generalized_measured, mass,
            ok, title=name))
    return files


def _write_generalized(out: Path, dyn: DynamicsResult, time: np.ndarray, ok: np.ndarray,
                       mot_columns: Sequence[str], name: str, notes: list[str],
                       files: dict[str, str]) -> None:
    """inverse_dynamics.sto (estimated GRF) and, with measured reactions,
    inverse_dynamics_measured.sto, into ``files``; their notes appended to ``notes``."""
    order = generalized_order(mot_columns)
    p, n1 = outputs.write_generalized(
        out / "inverse_dynamics.sto", time, dyn.generalized, order, ok,
        [f"gaitlab {__version__} generalized forces of {name} from the estimated GRF",
         "Units are S.I. units (second, meters, Newtons, ...)"])
    files["inverse_dynamics.sto"] = str(p)
    notes.extend(n1)
    if dyn.generalized_measured is not None:
        okm = ok & np.isfinite(dyn.generalized_measured[ROOT_COLUMNS[3]])
        p, n2 = outputs.write_generalized(
            out / "inverse_dynamics_measured.sto", time, dyn.generalized_measured, order, okm,
            [f"gaitlab {__version__} generalized forces of {name} from the measured GRF",
             "Units are S.I. units (second, meters, Newtons, ...)"])
        files["inverse_dynamics_measured.sto"] = str(p)
        notes.extend(n2)


def _residuals(checks, force_rms=None, moment_rms=None, force_max=None, moment_max=None):
    out: dict[str, Any] = {}
    if force_rms is not None:
        out["force_rms_n"] = np.round(force_rms, 3).tolist()
        out["moment_rms_nm"] = np.round(moment_rms, 3).tolist()
        out["force_max_n"] = np.round(force_max, 3).tolist()
        out["moment_max_nm"] = np.round(moment_max, 3).tolist()
        out["axes"] = "canonical lab axes: x forward, y left, z up"
    out["checks"] = [{"name": c.name, "value": c.value, "good": c.good, "okay": c.okay,
                      "verdict": c.verdict, "reference": c.reference} for c in checks]
    return out


def _timing(dyn: DynamicsResult) -> dict[str, Any] | None:
    if dyn.timing is None:
        return None
    out: dict[str, Any] = {}
    for (side, kind), te in dyn.timing.items():
        out.setdefault(side, {})[kind] = {
            "matched": int(te.errors_ms.size), "mean_ms": te.mean_ms,
            "mean_abs_ms": te.mean_abs_ms, "max_abs_ms": te.max_abs_ms,
            "missed": te.missed, "unmatched_detected": te.unmatched,
            "errors_ms": np.round(te.errors_ms, 2).tolist()}
    return out


def _validity(checks) -> list[dict[str, Any]]:
    return [{"name": c.name, "value": c.value, "range": [c.low, c.high], "verdict": c.verdict,
             "reference": c.reference, "detail": c.detail} for c in checks]


def _phases(dyn: DynamicsResult, keep: np.ndarray) -> dict[str, Any]:
    sup = dyn.support
    valid = keep & np.isfinite(dyn.body.centre_of_mass()).all(axis=1)
    n = max(int(valid.sum()), 1)
    return {
        "shares": {p: round(float(np.count_nonzero(sup.phase[valid] == p)) / n, 4)
                   for p in PHASES},
        "frames": int(valid.sum()),
        "frames_without_kinematics": int((~valid).sum()),
        "treadmill": bool(sup.treadmill),
        "ground_velocity_m_s": np.round(sup.ground_velocity, 4).tolist(),
        "floor_height_m": round(float(sup.floor_z), 4),
        "floor_from": "the plates' surface" if any(n.startswith("floor height from the plates")
                                                   for n in dyn.notes) else
        "the feet's landmarks at rest",
        "walking_speed_m_s": round(float(dyn.speed_m_s), 4)
        if np.isfinite(dyn.speed_m_s) else None,
        "events": [{"side": e.side, "kind": e.kind, "time_s": round(e.time_s, 4)}
                   for e in sup.events()],
        "notes": list(sup.notes),
    }


def dynamics_summary(dyn: DynamicsResult, subject: Subject, plate_mass: PlateMass | None,
                     settings, source: str, timings: dict[str, float], keep: np.ndarray,
                     files: dict[str, str]) -> dict[str, Any]:
    """The content of ``summary.json`` (see the module)."""
    grf: dict[str, Any] | None = None
    measured_res: dict[str, Any] | None = None
    if dyn.lab is not None:
        grf = {
            "mode": dyn.comparison_mode,
            "components": ["anterior_posterior", "medio_lateral", "vertical"],
            "statistics": "the method's (Pronost & Dumont 2007, 7.1): rms_p = RMS(p), "
                          "euclidean_average = E.A, correlation_average = CC.A, "
                          "derivative_difference = Deriv.; N, per kg in *_n_per_kg",
            "per_foot": {s: c.to_dict() for s, c in dyn.per_foot.items()},
            "per_plate": [st.to_dict() for st in dyn.stretches],
            "assignments": [{"plate": a.plate, "side": a.side, "start_s": a.start_s,
                             "stop_s": a.stop_s, "distance_m": a.distance_m, "by": a.by}
                            for a in dyn.lab.assignments],
        }
        lab = dyn.lab
        measured_res = _residuals(lab.checks, lab.residual_force_rms, lab.residual_moment_rms,
                                  lab.residual_force_max, lab.residual_moment_max)
    est_f = dyn.loads.residual_force
    est_m = dyn.loads.residual_moment
    good = np.isfinite(est_f).all(axis=1) & np.isfinite(est_m).all(axis=1)
    est_res = _residuals(dyn.estimate_checks,
                         np.sqrt(np.mean(est_f[good] ** 2, axis=0)),
                         np.sqrt(np.mean(est_m[good] ** 2, axis=0)),
                         np.abs(est_f[good]).max(axis=0), np.abs(est_m[good]).max(axis=0)) \
        if good.any() else _residuals(())
    return {
        "gaitlab_version": __version__,
        "input": source,
        "settings": settings.to_dict(),
        "mass": {
            "kg": round(float(subject.mass_kg), 3),
            "source": subject.mass_source,
            "order": "user > plates (whole cycles, else single-support stances) > file > "
                     "estimated from stature",
            "plates": None if plate_mass is None else plate_mass.to_dict(),
        },
        "distribution": dyn.estimate.strategy,
        "phases": _phases(dyn, keep),
        "grf_vs_measured": grf,
        "residuals": {
            "guideline": "OpenSim: RMS residual force good <= 5 N, okay <= 10 N (the "
                         "5-15 N range of the documentation); see checks",
            "measured": measured_res,
            "estimated": est_res,
        },
        "validity": _validity(dyn.validity),
        "validity_measured": _validity(dyn.validity_measured),
        "contact_timing_vs_plates": _timing(dyn),
        "timings_s": {k: round(float(v), 4) for k, v in timings.items()},
        "files": sorted(Path(f).name for f in files.values()),
        "notes": list(dyn.notes),
    }
