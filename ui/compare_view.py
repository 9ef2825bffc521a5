"""The compare view: several trials' mass-normalised GRF and torques, with the method's
statistics against a reference trial.

The user checks two or more trials, picks the reference, where the GRF comes from (the
analysis' estimate from the kinematics, or the force plates) and the joint torques to
show.  Each trial's curves are divided by its body mass (N/kg, N·m/kg: the method's
normalisation, which makes subjects of different masses comparable) and drawn over one
another.  The table below follows the layout of the method's tables 2 and 3: one row per
trial and quantity compared with the reference, the columns RMS(p), E.A, CC.A and
Deriv. (:mod:`gaitlab.evaluation.statistics`, computed by the core's
:func:`~gaitlab.evaluation.statistics.compare_curves`).

To be compared sample by sample, two trials need one time base.  By default each trial
contributes its first complete gait cycle -- from a strike of the right foot to its next
one, the events the analysis detected from the kinematics (``summary.json``) -- and
that cycle is stretched onto the reference's (the x axis reads in % of the gait cycle).
The whole analysed trial can be stretched instead, or both read from their first frame
over the time they share.  The trial's curve is linearly interpolated at the
reference's sample times; the statistics then have the reference's rate and units
(Deriv. per second of the reference).

Beside the statistics, the **physical validity** table shows each compared trial's
verdicts (:mod:`gaitlab.evaluation.validity`), check by check: a derived trial's are
stored with its analysis (``validity.json``, written by
:func:`gaitlab.adaptation.derive.create_derived_trial`); a trial analysed by ``gaitlab
analyze`` shows its gait checks (``summary.json``); others can be given by the app
(:meth:`CompareView.set_validity`, e.g. the parent of a derived trial on the same
checks).  An adapted trial is normalised by its own body's mass (its analysis' summary),
and, having no detected events stored, its gait cycle is read from its estimated GRF
(the right foot's loading, which the estimate makes exactly zero in swing).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (
    QAbstractItemView,
    QComboBox,
    QDoubleSpinBox,
    QFormLayout,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QListWidget,
    QListWidgetItem,
    QSplitter,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from gaitlab.database.project import Project
from gaitlab.errors import GaitlabError, ParameterError
from gaitlab.evaluation.statistics import compare_curves

from .analysis_overlay import joint_label
from .analysis_tables import STAT_COLUMNS, fmt
from .plots import PlotLegend, curve_item
from .project_browser import trial_mass_kg
from .stored_analysis import latest_complete, load_stored_analysis

__all__ = ["CompareView", "TrialCurves", "align", "first_cycle", "cycle_from_grf",
           "stored_validity", "GRF_SOURCES", "TIME_MODES"]

log = logging.getLogger(__name__)

#: Where a trial's GRF comes from: key, what the user reads.
GRF_SOURCES = (("estimated", "estimated (analysis)"),
               ("measured", "measured (plates, summed)"))
#: How two trials are put on one time base: key, what the user reads.
TIME_MODES = (("cycle", "first gait cycle (%)"),
              ("normalised", "whole trial (%)"),
              ("absolute", "from the start (s)"))
_PALETTE = ("#1b2631", "#c0392b", "#1f6fb4", "#1e8449", "#7d3c98", "#ca6f1e", "#138d75",
            "#b7950b", "#922b21", "#5d6d7e")
_COMPONENTS = (("x", "GRF anteroposterior"), ("y", "GRF mediolateral"),
               ("z", "GRF vertical"))


@dataclass(frozen=True, eq=False)
class TrialCurves:
    """One trial's curves for the comparison, divided by its mass.

    grf: source -> (time ``(n,)`` s, force ``(n, 3)`` N/kg, canonical axes).
    torques: coordinate -> (time, ``(n,)`` N·m/kg), from the estimated GRF.
    """

    trial_id: int
    name: str
    mass_kg: float | None
    grf: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    torques: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    analysed: bool = False
    note: str = ""
    #: (start, end) s of the first complete gait cycle the analysis detected, or None
    cycle: tuple[float, float] | None = None

    def window(self, t: np.ndarray, v: np.ndarray, mode: str
               ) -> tuple[np.ndarray, np.ndarray] | None:
        """The part of a curve compared in ``mode`` (None: this trial has none)."""
        if mode != "cycle":
            return t, v
        if self.cycle is None:
            return None
        sel = (t >= self.cycle[0] - 1e-9) & (t <= self.cycle[1] + 1e-9)
        return (t[sel], v[sel]) if sel.sum() >= 3 else None


def first_cycle(summary: dict, side: str = "right") -> tuple[float, float] | None:
    """The first gait cycle of ``side`` among the analysis' contact events (strike to
    next strike), as the core detected them; None without two strikes."""
    events = (summary.get("phases") or {}).get("events") or []
    strikes = sorted(float(e["time_s"]) for e in events
                     if isinstance(e, dict) and e.get("side") == side
                     and e.get("kind") == "strike" and isinstance(e.get("time_s"), int | float))
    return (strikes[0], strikes[1]) if len(strikes) >= 2 else None


def cycle_from_grf(time: np.ndarray, force: np.ndarray) -> tuple[float, float] | None:
    """The first gait cycle of a foot from its estimated GRF ``(n, 3)``: from the first
    frame it becomes loaded to the next (the estimate is exactly zero in swing); None
    without two such strikes.  A trial loaded from its first frame does not count that
    frame as a strike."""
    f = np.nan_to_num(np.asarray(force, float))
    loaded = np.abs(f).sum(axis=1) > 0
    starts = np.flatnonzero(loaded[1:] & ~loaded[:-1]) + 1
    if starts.size < 2:
        return None
    t = np.asarray(time, float)
    return float(t[starts[0]]), float(t[starts[1]])


def stored_validity(rec) -> dict[str, Any] | None:
    """The validity verdicts of a stored analysis: ``{"verdict", "checks": [{"name",
    "value", "verdict", ...}], "source"}`` -- a derived trial's physical validity
    (``validity.json``), else the gait checks of ``gaitlab analyze``'s summary; None
    when it has neither."""
    if rec is None:
        return None
    folder = rec.result_dir
    if folder is not None and (folder / "validity.json").is_file():
        try:
            doc = json.loads((folder / "validity.json").read_text(encoding="utf-8"))
            if isinstance(doc, dict) and isinstance(doc.get("checks"), list):
                return {**doc, "source": "physical validity of the analysis"}
        except (OSError, ValueError):
            log.warning("unreadable validity.json in %s", folder)
    summary: Any = None
    if folder is not None and (folder / "summary.json").is_file():
        try:
            summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            summary = None
    summary = summary if isinstance(summary, dict) else dict(rec.summary or {})
    val = summary.get("validity")
    checks = [c for c in val if isinstance(c, dict)] if isinstance(val, list) else []
    if not checks:
        return None
    verdicts = {c.get("verdict") for c in checks}
    verdict = "fail" if "fail" in verdicts else "pass" if "pass" in verdicts else "n/a"
    return {"verdict": verdict, "checks": checks, "source": "gait checks of the analysis"}


def align(t: np.ndarray, v: np.ndarray, ref_t: np.ndarray, mode: str
          ) -> tuple[np.ndarray, np.ndarray]:
    """The curve ``v`` (sampled at ``t``) at the reference's times ``ref_t``.

    mode ``normalised`` (or ``cycle``, once cut to the cycle): both time spans stretched
    onto [0, 1]; ``absolute``: both read
    from their first sample.  Returns the values ``(m, ...)`` and the mask of reference
    samples the curve covers (elsewhere NaN).  Only finite samples are interpolated.
    """
    t = np.asarray(t, float)
    v = np.asarray(v, float)
    ref_t = np.asarray(ref_t, float)
    if mode in ("normalised", "cycle"):
        span, ref_span = t[-1] - t[0], ref_t[-1] - ref_t[0]
        u = (t - t[0]) / span if span > 0 else np.zeros_like(t)
        ru = (ref_t - ref_t[0]) / ref_span if ref_span > 0 else np.zeros_like(ref_t)
    elif mode == "absolute":
        u, ru = t - t[0], ref_t - ref_t[0]
    else:
        raise ParameterError("time mode", mode, " or ".join(k for k, _ in TIME_MODES))
    v2 = v.reshape(v.shape[0], -1)
    out = np.full((ref_t.size, v2.shape[1]), np.nan)
    for k in range(v2.shape[1]):
        ok = np.isfinite(v2[:, k])
        if ok.sum() < 2:
            continue
        inside = (ru >= u[ok][0]) & (ru <= u[ok][-1])
        out[inside, k] = np.interp(ru[inside], u[ok], v2[ok, k])
    covered = np.isfinite(out).all(axis=1)
    return out.reshape((ref_t.size, *v.shape[1:])), covered


class CompareView(QWidget):
    """Overlay and compare two or more trials (see the module text)."""

    #: a one-line message for the status bar
    message = Signal(str)

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.project: Project | None = None
        self._cache: dict[tuple[int, int | None], TrialCurves] = {}
        self.curves: dict[int, TrialCurves] = {}
        self.plots: dict[str, pg.PlotItem] = {}
        self._updating = False

        # controls
        self.trial_list = QListWidget(self)
        self.trial_list.setSelectionMode(QAbstractItemView.SelectionMode.NoSelection)
        self.trial_list.itemChanged.connect(self._on_checked)
        self.reference = QComboBox(self)
        self.reference.currentIndexChanged.connect(self._on_option)
        self.source = QComboBox(self)
        for key, text in GRF_SOURCES:
            self.source.addItem(text, key)
        self.source.setToolTip("The GRF compared: estimated from the kinematics by each "
                               "trial's analysis, or measured by its force plates (all "
                               "plates summed)")
        self.source.currentIndexChanged.connect(self._on_option)
        self.time_mode = QComboBox(self)
        for key, text in TIME_MODES:
            self.time_mode.addItem(text, key)
        self.time_mode.setToolTip(
            "How trials are put on one time base: each trial's first gait cycle (a strike "
            "of the right foot to the next, as its analysis detected them), or its whole "
            "analysed span, stretched onto the reference's; or both read from their start")
        self.time_mode.currentIndexChanged.connect(self._on_option)
        self.torque = QComboBox(self)
        self.torque.currentIndexChanged.connect(self._on_option)
        self.p_order = QDoubleSpinBox(self)
        self.p_order.setRange(1.0, 10.0)
        self.p_order.setDecimals(1)
        self.p_order.setValue(2.0)
        self.p_order.setToolTip("Order p of RMS(p) (2: the root mean square error)")
        self.p_order.valueChanged.connect(self._on_option)
        form = QFormLayout()
        form.addRow("Reference", self.reference)
        form.addRow("GRF", self.source)
        form.addRow("Time", self.time_mode)
        form.addRow("Torque", self.torque)
        form.addRow("RMS order p", self.p_order)
        left = QWidget(self)
        lcol = QVBoxLayout(left)
        lcol.setContentsMargins(4, 4, 4, 4)
        lcol.addWidget(QLabel("<b>Trials</b> (check two or more)", self))
        lcol.addWidget(self.trial_list, 1)
        lcol.addLayout(form)
        self.note = QLabel("", self)
        self.note.setWordWrap(True)
        self.note.setStyleSheet("color:#566573")
        lcol.addWidget(self.note)

        # plots
        self.graphics = pg.GraphicsLayoutWidget()
        self.graphics.setBackground("w")
        self.legend = None  # the plots are built the first time they are needed

        # the statistics table (the method's tables 2 and 3)
        self.table = QTableWidget(0, 3 + len(STAT_COLUMNS), self)
        self.table.setHorizontalHeaderLabels(
            ["Trial", "Against", "Quantity"] + [t for _k, t in STAT_COLUMNS])
        self.table.verticalHeader().setVisible(False)
        self.table.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        self.table.setAlternatingRowColors(True)
        self.table.horizontalHeader().setSectionResizeMode(
            QHeaderView.ResizeMode.ResizeToContents)
        self.table.horizontalHeader().setStretchLastSection(True)
        self.table.verticalHeader().setDefaultSectionSize(20)
        self.table_caption = QLabel("", self)
        self.table_caption.setWordWrap(True)
        self.table_caption.setStyleSheet("color:#566573")

        # the physical validity of every compared trial, check by check
        self.validity_table = QTableWidget(0, 1, self)
        self.validity_table.setHorizontalHeaderLabels(["Check"])
        self.validity_table.verticalHeader().setVisible(False)
        self.validity_table.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        self.validity_table.horizontalHeader().setSectionResizeMode(
            QHeaderView.ResizeMode.ResizeToContents)
        self.validity_table.verticalHeader().setDefaultSectionSize(20)
        self.validity_caption = QLabel("", self)
        self.validity_caption.setWordWrap(True)
        self.validity_caption.setStyleSheet("color:#566573")
        #: trial id -> validity given by the app (see :meth:`set_validity`)
        self._given_validity: dict[int, dict[str, Any]] = {}
        #: the validity table as data: trial id -> its verdicts (None: none known)
        self.validity: dict[int, dict[str, Any] | None] = {}

        right = QSplitter(Qt.Orientation.Vertical, self)
        right.addWidget(self.graphics)
        bottom = QSplitter(Qt.Orientation.Horizontal, self)
        stats = QWidget(self)
        bcol = QVBoxLayout(stats)
        bcol.setContentsMargins(4, 2, 4, 2)
        bcol.addWidget(self.table_caption)
        bcol.addWidget(self.table, 1)
        valid = QWidget(self)
        vcol = QVBoxLayout(valid)
        vcol.setContentsMargins(4, 2, 4, 2)
        vcol.addWidget(self.validity_caption)
        vcol.addWidget(self.validity_table, 1)
        bottom.addWidget(stats)
        bottom.addWidget(valid)
        bottom.setStretchFactor(0, 1)
        bottom.setStretchFactor(1, 1)
        right.addWidget(bottom)
        right.setStretchFactor(0, 3)
        right.setStretchFactor(1, 2)
        left.setFixedWidth(300)
        row = QHBoxLayout(self)
        row.setContentsMargins(0, 0, 0, 0)
        row.addWidget(left)
        row.addWidget(right, 1)
        #: the rows of the statistics table, as numbers: (trial, reference, quantity,
        #: {statistic key: value})
        self.rows: list[tuple[str, str, str, dict[str, float]]] = []

    def _ensure_plots(self) -> None:
        """Build the plots once (they cost ~0.1 s each: not before they are wanted)."""
        if self.plots:
            return
        for row, (comp, title) in enumerate(_COMPONENTS):
            self._new_plot(f"grf_{comp}", row, f"{title}, per kg of body mass", "N/kg")
        self._new_plot("torque", len(_COMPONENTS), "Joint torque, per kg of body mass",
                       "N·m/kg")
        self.legend = PlotLegend(self.plots["grf_z"], columns=2)

    def _new_plot(self, key: str, row: int, title: str, unit: str) -> pg.PlotItem:
        plot = self.graphics.addPlot(row=row, col=0)
        plot.setTitle(title, size="9pt", color="#2c3e50")
        plot.setLabel("left", unit)
        plot.showGrid(x=True, y=True, alpha=0.18)
        plot.getAxis("left").setWidth(58)
        plot.getAxis("left").enableAutoSIPrefix(False)  # N/kg stays N/kg, not "x0.001"
        if self.plots:
            plot.setXLink(next(iter(self.plots.values())))
        self.plots[key] = plot
        return plot

    # ------------------------------------------------------------------ trials

    def set_project(self, project: Project | None) -> None:
        self.project = project
        self._cache.clear()
        self._given_validity.clear()
        self.refresh_trials()

    def refresh_trials(self) -> None:
        """Re-read the project's trials (keeps the checked ones)."""
        checked = set(self.checked_ids())
        self._updating = True
        try:
            self.trial_list.clear()
            if self.project is not None:
                analysed = {a.trial_id for a in self.project.analyses()
                            if a.status == "complete"}
                for t in self.project.trials():
                    text = t.name + ("" if t.id in analysed else "  (not analysed)")
                    it = QListWidgetItem(text, self.trial_list)
                    it.setData(Qt.ItemDataRole.UserRole, t.id)
                    it.setFlags(it.flags() | Qt.ItemFlag.ItemIsUserCheckable)
                    it.setCheckState(Qt.CheckState.Checked if t.id in checked
                                     else Qt.CheckState.Unchecked)
        finally:
            self._updating = False
        self.update_comparison()

    def checked_ids(self) -> list[int]:
        out = []
        for i in range(self.trial_list.count()):
            it = self.trial_list.item(i)
            if it.checkState() == Qt.CheckState.Checked:
                out.append(int(it.data(Qt.ItemDataRole.UserRole)))
        return out

    def set_trials(self, ids: list[int], reference: int | None = None) -> None:
        """Compare the trials ``ids`` (the first, or ``reference``, as the reference)."""
        if self.project is None:
            raise GaitlabError("open a project to compare its trials")
        if len(ids) < 2:
            raise ParameterError("trials", ids, "two or more trials to compare")
        want = set(ids)
        self._updating = True
        try:
            for i in range(self.trial_list.count()):
                it = self.trial_list.item(i)
                on = int(it.data(Qt.ItemDataRole.UserRole)) in want
                it.setCheckState(Qt.CheckState.Checked if on else Qt.CheckState.Unchecked)
        finally:
            self._updating = False
        self._fill_reference(reference if reference is not None else ids[0])
        self.update_comparison()

    def _fill_reference(self, prefer: int | None = None) -> None:
        current = prefer if prefer is not None else self.reference.currentData()
        self.reference.blockSignals(True)
        self.reference.clear()
        for tid in self.checked_ids():
            self.reference.addItem(self.project.trial(tid).name, tid)
        i = self.reference.findData(current)
        self.reference.setCurrentIndex(max(i, 0))
        self.reference.blockSignals(False)

    def _on_checked(self, _item) -> None:
        if self._updating:
            return
        try:
            self._fill_reference()
            self.update_comparison()
        except Exception as e:  # noqa: BLE001 - a slot: report, never raise into Qt
            log.exception("comparison failed")
            self.message.emit(f"comparison failed: {e}")

    def _on_option(self, *_args) -> None:
        if self._updating:
            return
        try:
            self.update_comparison()
        except Exception as e:  # noqa: BLE001 - a slot: report, never raise into Qt
            log.exception("comparison failed")
            self.message.emit(f"comparison failed: {e}")

    # ------------------------------------------------------------------ data

    def trial_curves(self, trial_id: int) -> TrialCurves:
        """The normalised curves of one trial (read once per stored analysis)."""
        assert self.project is not None
        rec = self.project.trial(trial_id)
        stored = latest_complete(self.project.analyses(trial_id))
        key = (trial_id, stored.id if stored is not None else None)
        if key in self._cache:
            return self._cache[key]
        capture = self.project.load_capture(rec)
        overlay = None
        if stored is not None:
            overlay = load_stored_analysis(stored, capture.lab_frame)
        masses = {s.id: s.mass_kg for s in self.project.subjects()}
        # an adapted trial's analysis (create_derived_trial's: settings "adaptation")
        adapted = stored is not None and isinstance(stored.settings.get("adaptation"), dict)
        summary_mass = stored.summary.get("mass_kg") if adapted else None
        if not isinstance(summary_mass, int | float) or isinstance(summary_mass, bool) \
                or not summary_mass > 0:
            summary_mass = None
        # a derived trial's body is its own (a scaled character is heavier than its
        # subject): the mass its analysis used comes before the subject's
        mass = (overlay.mass_kg if overlay is not None and overlay.mass_kg else None) \
            or summary_mass or trial_mass_kg(rec, masses)
        grf: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        torques: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        note = ""
        if mass:
            if overlay is not None and overlay.estimated_grf and overlay.n_frames > 1:
                total = sum(np.nan_to_num(e.force) for e in overlay.estimated_grf)
                grf["estimated"] = (overlay.time, total / mass)
            plates = capture.canonical_plates() if capture.lab_frame is not None else ()
            plates = [p for p in plates if p.n_samples > 1]
            if plates and len({(p.n_samples, p.rate_hz) for p in plates}) == 1:
                total = sum(np.nan_to_num(p.force) for p in plates)
                grf["measured"] = (plates[0].time, total / mass)
            if overlay is not None and overlay.torques is not None:
                for c, v in overlay.torques.values.items():
                    torques[c] = (overlay.time, np.asarray(v, float) / mass)
        else:
            note = "body mass unknown: not normalised, left out"
        cycle = None
        if overlay is not None and overlay.tables is not None:
            cycle = first_cycle(dict(overlay.tables.summary))
        if cycle is None and adapted and overlay is not None and overlay.estimated_grf \
                and overlay.n_frames > 1:
            right = [e for e in overlay.estimated_grf if e.foot == "right"]
            if right:
                cycle = cycle_from_grf(overlay.time, right[0].force)
        out = TrialCurves(trial_id, rec.name, mass, grf, torques, stored is not None, note,
                          cycle)
        self._cache[key] = out
        return out

    # ------------------------------------------------------------------ drawing

    def update_comparison(self) -> None:
        """Redraw the curves and recompute the table for the checked trials."""
        for plot in self.plots.values():
            plot.clear()
        if self.legend is not None:
            self.legend.clear()
        self.rows = []
        self.table.setRowCount(0)
        ids = self.checked_ids()
        self._fill_validity(ids if self.project is not None else [])
        if self.project is None or len(ids) < 2:
            self.note.setText("Check two or more trials to compare them.")
            self.table_caption.setText("")
            return
        self._ensure_plots()
        self._fill_torque_choices(ids)
        if self.reference.count() != len(ids):
            self._fill_reference()
        ref_id = self.reference.currentData()
        source = self.source.currentData()
        mode = self.time_mode.currentData()
        coord = self.torque.currentData()
        curves = {tid: self.trial_curves(tid) for tid in ids}
        self.curves = curves
        ref = curves.get(ref_id)
        notes = [f"{c.name}: {c.note}" for c in curves.values() if c.note]
        missing = [c.name for c in curves.values() if source not in c.grf and not c.note]
        if missing:
            why = "no analysis" if source == "estimated" else "no force plates"
            notes.append(f"no {source} GRF ({why}): " + ", ".join(missing))
        self.note.setText("\n".join(notes))
        xlabel = {"cycle": "% of the gait cycle", "normalised": "% of the trial"}.get(
            mode, "time from the start (s)")
        if mode == "cycle":
            no_cycle = [c.name for c in curves.values() if c.cycle is None]
            if no_cycle:
                notes.append("no complete gait cycle detected: " + ", ".join(no_cycle))
        self.plots["torque"].setLabel("bottom", xlabel)
        for i, tid in enumerate(ids):
            c = curves[tid]
            colour = _PALETTE[i % len(_PALETTE)]
            width = 2.4 if tid == ref_id else 1.4
            grf = c.window(*c.grf[source], mode) if source in c.grf else None
            if grf is not None:
                t, f = grf
                x = self._x(t, mode)
                for k, (comp, _title) in enumerate(_COMPONENTS):
                    self.plots[f"grf_{comp}"].addItem(
                        curve_item(x, f[:, k], pg.mkPen(colour, width=width)))
                self.legend.add(colour, c.name + (" (reference)" if tid == ref_id else ""))
            tq = c.window(*c.torques[coord], mode) if coord and coord in c.torques else None
            if tq is not None:
                t, v = tq
                self.plots["torque"].addItem(
                    curve_item(self._x(t, mode), v, pg.mkPen(colour, width=width)))
        self.legend.show()
        self.plots["torque"].setTitle(
            f"Joint torque {joint_label(coord)}, per kg of body mass" if coord else
            "Joint torque: none analysed in every checked trial", size="9pt",
            color="#2c3e50")
        if ref is not None:
            self._fill_table(ref, [curves[t] for t in ids if t != ref_id], source, mode,
                             coord)

    @staticmethod
    def _x(t: np.ndarray, mode: str) -> np.ndarray:
        if mode in ("normalised", "cycle"):
            span = t[-1] - t[0]
            return 100.0 * (t - t[0]) / span if span > 0 else np.zeros_like(t)
        return t - t[0]

    def _fill_torque_choices(self, ids: list[int]) -> None:
        current = self.torque.currentData()
        common: list[str] | None = None
        if self.project is not None and len(ids) >= 2:
            for tid in ids:
                names = list(self.trial_curves(tid).torques)
                common = names if common is None else [n for n in common if n in names]
        self.torque.blockSignals(True)
        self.torque.clear()
        for c in common or []:
            self.torque.addItem(joint_label(c), c)
        i = self.torque.findData(current)
        if i < 0:
            i = self.torque.findData("knee_angle_r")
        self.torque.setCurrentIndex(max(i, 0))
        self.torque.blockSignals(False)

    def _fill_table(self, ref: TrialCurves, others: list[TrialCurves], source: str,
                    mode: str, coord: str | None) -> None:
        p = float(self.p_order.value())
        rows: list[tuple[str, str, str, dict[str, float]]] = []
        for c in others:
            pairs = []
            if source in c.grf and source in ref.grf:
                pairs.append((f"GRF {source} (N/kg)", c.grf[source], ref.grf[source]))
            if coord and coord in c.torques and coord in ref.torques:
                pairs.append((f"{joint_label(coord)} torque (N·m/kg)", c.torques[coord],
                              ref.torques[coord]))
            for quantity, cur, refc in pairs:
                cur, refc = c.window(*cur, mode), ref.window(*refc, mode)
                if cur is None or refc is None:
                    continue
                (t, v), (rt, rv) = cur, refc
                x, covered = align(t, v, rt, mode)
                rate = 1.0 / float(np.median(np.diff(rt))) if rt.size > 1 else 1.0
                y = np.asarray(rv, float)
                if covered.sum() < 3:
                    continue
                cmp_ = compare_curves(x[covered], y[covered], rate, p=p)
                rows.append((c.name, ref.name, quantity, {
                    "rms_p": cmp_.rms_p, "euclidean_average": cmp_.euclidean_average,
                    "correlation_average": cmp_.correlation_average,
                    "derivative_difference": cmp_.derivative_difference,
                    "n": float(covered.sum())}))
        self.rows = rows
        self.table.setRowCount(len(rows))
        for i, (name, against, quantity, stats) in enumerate(rows):
            cells = [name, against, quantity] + [fmt(stats[k]) for k, _t in STAT_COLUMNS]
            for j, text in enumerate(cells):
                it = QTableWidgetItem(text)
                if j >= 3:
                    it.setTextAlignment(Qt.AlignmentFlag.AlignRight
                                        | Qt.AlignmentFlag.AlignVCenter)
                    it.setToolTip(f"{int(stats['n'])} samples compared")
                self.table.setItem(i, j, it)
        how = {"cycle": "first gait cycles, each stretched onto the reference's",
               "normalised": "each trial stretched onto the reference's duration"}.get(
            mode, "each trial from its first frame, over the time both cover")
        self.table_caption.setText(
            f"Statistics against the reference {ref.name} (p = {p:g}; {how}). "
            "RMS(p), E.A: N/kg or N·m/kg; Deriv.: the same per second; CC.A: "
            "mean Pearson r over components.")

    # ------------------------------------------------------------------ validity

    def set_validity(self, trial_id: int, validity: dict[str, Any] | None,
                     source: str = "computed by the app") -> None:
        """Show ``validity`` (``MotionValidity.to_dict()``) for a trial that has none
        stored (None: forget it); kept while the project is open."""
        if validity is None:
            self._given_validity.pop(int(trial_id), None)
        else:
            self._given_validity[int(trial_id)] = {**validity, "source": source}
        self._fill_validity(self.checked_ids())

    def trial_validity(self, trial_id: int) -> dict[str, Any] | None:
        """The verdicts shown for a trial: stored with its latest analysis, else given."""
        if self.project is None:
            return None
        stored = stored_validity(latest_complete(self.project.analyses(trial_id)))
        return stored if stored is not None else self._given_validity.get(int(trial_id))

    def _fill_validity(self, ids: list[int]) -> None:
        table = self.validity_table
        table.clear()
        self.validity = {tid: self.trial_validity(tid) for tid in ids}
        names: list[str] = []
        for v in self.validity.values():
            for c in (v or {}).get("checks", []):
                if c.get("name") not in names:
                    names.append(str(c.get("name")))
        table.setColumnCount(1 + len(ids))
        table.setRowCount((1 + len(names)) if ids else 0)
        headers = ["Check"] + [self.project.trial(t).name if self.project else str(t)
                               for t in ids]
        table.setHorizontalHeaderLabels(headers)
        for j, name in enumerate(headers[1:], start=1):
            table.horizontalHeaderItem(j).setToolTip(name)
        table.horizontalHeader().setSectionResizeMode(0, QHeaderView.ResizeMode.Interactive)
        table.setColumnWidth(0, 230)
        if not ids:
            self.validity_caption.setText("")
            return
        colours = {"pass": "#1e8449", "fail": "#c0392b"}
        table.setItem(0, 0, QTableWidgetItem("overall verdict"))
        for r, name in enumerate(names, start=1):
            table.setItem(r, 0, QTableWidgetItem(name))
        for j, tid in enumerate(ids, start=1):
            v = self.validity[tid]
            if v is None:
                it = QTableWidgetItem("not analysed")
                it.setToolTip("no validity stored: analyse the trial")
                table.setItem(0, j, it)
                continue
            top = QTableWidgetItem(str(v.get("verdict", "")))
            top.setForeground(pg.mkColor(colours.get(v.get("verdict"), "#566573")))
            top.setToolTip(str(v.get("source", "")))
            font = top.font()
            font.setBold(True)
            top.setFont(font)
            table.setItem(0, j, top)
            by_name = {str(c.get("name")): c for c in v.get("checks", [])}
            for r, name in enumerate(names, start=1):
                c = by_name.get(name)
                if c is None:
                    continue
                value = c.get("value")
                text = str(c.get("verdict", ""))
                if isinstance(value, int | float) and not isinstance(value, bool):
                    text += f" ({fmt(float(value))})"
                it = QTableWidgetItem(text)
                it.setForeground(pg.mkColor(colours.get(c.get("verdict"), "#566573")))
                tip = [str(c[k]) for k in ("detail", "reference") if c.get(k)]
                if c.get("low") is not None or c.get("high") is not None:
                    tip.insert(0, f"range {fmt(c.get('low'))} – {fmt(c.get('high'))}")
                it.setToolTip("\n".join(tip))
                table.setItem(r, j, it)
        self.validity_caption.setText(
            "Physical validity of each trial (value in brackets; hover for the range "
            "and the reference).")

    def shutdown(self) -> None:
        """Remove the plots while they are all alive (before the window goes)."""
        for plot in self.plots.values():
            plot.clear()
        self.plots.clear()
        self.graphics.clear()
