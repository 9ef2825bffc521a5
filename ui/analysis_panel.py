"""The analysis panel: the settings of ``gaitlab analyze`` per trial, a background run
with progress and cancel, and the analysis' statistics in tables.

The settings are those of :class:`gaitlab.analysis.analyze.AnalysisSettings` (mass,
height, gender, marker set, static trial, dof structure, cutoff, the double-support
split of the GRF, and a scaled OpenSim model whose joint definitions the hip, knee and
ankle moments are taken in).  Each trial keeps its own: the settings of its latest stored analysis
when it has one, the user's edits for the rest of the session.  "Analyse" runs the
core's :func:`~gaitlab_ui.analysis_runner.analysis_job` (the analysis, stored in the
project with :meth:`~gaitlab.database.project.Project.store_analysis`) in a
:class:`~gaitlab_ui.workers.JobWorker`: the window stays responsive, the progress bar
follows the job's steps, Cancel stops it between two steps (nothing is stored then).

The tables show the summary the analysis stored (:mod:`~gaitlab_ui.analysis_tables`):
the GRF statistics against the plates (RMS(p), E.A, CC.A, Deriv. per foot and
component), the residuals and the validity checks, with their verdicts.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QBrush, QColor
from PySide6.QtWidgets import (
    QAbstractItemView,
    QComboBox,
    QDoubleSpinBox,
    QFileDialog,
    QFormLayout,
    QGroupBox,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QProgressBar,
    QPushButton,
    QTableWidget,
    QTableWidgetItem,
    QTabWidget,
    QVBoxLayout,
    QWidget,
)

from gaitlab.database.project import Project, TrialRecord

from .analysis_runner import STATIC_PREFIX, static_trial_id, stored_model_path
from .analysis_tables import STAT_COLUMNS, AnalysisTables, CheckRow, fmt
from .job_controls import JobControls, ShowsJob
from .workers import JobWorker

__all__ = ["AnalysisPanel", "DEFAULT_SETTINGS", "VERDICT_COLOURS"]

log = logging.getLogger(__name__)

#: The settings a trial starts with (None: the core decides, and says how).
DEFAULT_SETTINGS: dict[str, Any] = {
    "mass_kg": None, "height_m": None, "gender": None, "markerset": None,
    "static": None, "dof": 38, "cutoff_hz": 6.0, "distribution": None,
    "osim_model": None, "ik_tasks": None,
}
VERDICT_COLOURS = {"pass": "#1e8449", "ok": "#1e8449", "good": "#1e8449",
                   "okay": "#b9770e", "warn": "#b9770e", "warning": "#b9770e",
                   "fail": "#c0392b", "bad": "#c0392b", "n/a": "#7f8c8d"}


def _builtin_markersets() -> tuple[str, ...]:
    try:
        from gaitlab.model.markersets import builtin_markerset_names

        return tuple(builtin_markerset_names())
    except Exception:  # noqa: BLE001 - an empty list is a usable fallback
        return ()


def _strategies() -> tuple[str, ...]:
    try:
        from gaitlab.dynamics import STRATEGIES

        return tuple(STRATEGIES)
    except Exception:  # noqa: BLE001
        return ()


class _Table(QTableWidget):
    def __init__(self, headers: list[str], parent: QWidget | None = None):
        super().__init__(0, len(headers), parent)
        self.setHorizontalHeaderLabels(headers)
        self.verticalHeader().setVisible(False)
        self.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        self.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        self.setAlternatingRowColors(True)
        self.setWordWrap(False)
        h = self.horizontalHeader()
        h.setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        h.setStretchLastSection(True)
        self.verticalHeader().setDefaultSectionSize(20)

    def set_rows(self, rows: list[list[str]], colours: list[str | None] | None = None,
                 tips: list[str] | None = None) -> None:
        self.setRowCount(len(rows))
        for i, row in enumerate(rows):
            for j, text in enumerate(row):
                it = QTableWidgetItem(text)
                if j > 0 and _looks_numeric(text):
                    it.setTextAlignment(Qt.AlignmentFlag.AlignRight
                                        | Qt.AlignmentFlag.AlignVCenter)
                if colours and colours[i] and j == len(row) - 1:
                    it.setForeground(QBrush(QColor(colours[i])))
                if tips and tips[i]:
                    it.setToolTip(tips[i])
                self.setItem(i, j, it)

    def cell_text(self, row: int, col: int) -> str:
        it = self.item(row, col)
        return it.text() if it is not None else ""


def _looks_numeric(text: str) -> bool:
    try:
        float(text.replace("–", "nan"))
        return True
    except ValueError:
        return False


class AnalysisPanel(QWidget, ShowsJob):
    """Settings, run/cancel and the statistics of the open trial's analysis."""

    #: an analysis finished and was stored: trial id, the job's result
    analysis_finished = Signal(int, object)
    #: a one-line message for the status bar
    message = Signal(str)

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.project: Project | None = None
        self.trial: TrialRecord | None = None
        self._settings: dict[int, dict[str, Any]] = {}
        self._running_trial: int | None = None

        self.title = QLabel("<i>No trial open</i>", self)
        self.title.setWordWrap(True)
        self.status = QLabel("", self)
        self.status.setWordWrap(True)
        self.status.setStyleSheet("color:#566573")

        form_box = QGroupBox("Settings (gaitlab analyze)", self)
        form = QFormLayout(form_box)
        form.setFieldGrowthPolicy(QFormLayout.FieldGrowthPolicy.AllNonFixedFieldsGrow)
        self.mass = QDoubleSpinBox(self)
        self.mass.setRange(0.0, 300.0)
        self.mass.setDecimals(1)
        self.mass.setSuffix(" kg")
        self.mass.setSpecialValueText("auto (plates, file, else estimated)")
        self.mass.setToolTip("Body mass; auto: from the plates, else the file, else "
                             "estimated from the stature")
        self.height = QDoubleSpinBox(self)
        self.height.setRange(0.0, 2.6)
        self.height.setDecimals(3)
        self.height.setSingleStep(0.01)
        self.height.setSuffix(" m")
        self.height.setSpecialValueText("auto (file, else from the segments)")
        self.gender = QComboBox(self)
        for text, value in (("auto (male, reported)", None), ("male", "male"),
                            ("female", "female")):
            self.gender.addItem(text, value)
        self.markerset = QComboBox(self)
        self.markerset.addItem("auto (from the labels)", None)
        for name in _builtin_markersets():
            self.markerset.addItem(name, name)
        self.static = QComboBox(self)
        self.dof = QComboBox(self)
        self.dof.addItem("38 dofs (spherical knees, ankles, elbows)", 38)
        self.dof.addItem("26 dofs (those as pins)", 26)
        self.cutoff = QDoubleSpinBox(self)
        self.cutoff.setRange(0.0, 100.0)
        self.cutoff.setDecimals(1)
        self.cutoff.setSuffix(" Hz")
        self.cutoff.setSpecialValueText("no filter")
        self.distribution = QComboBox(self)
        self.distribution.addItem("default", None)
        for name in _strategies():
            self.distribution.addItem(name.replace("_", " "), name)
        self.osim_model = QComboBox(self)
        self.osim_model.addItem("none (gaitlab's joints)", None)
        self.osim_model.setToolTip("A scaled OpenSim model (.osim) of the subject: the hip, "
                                   "knee and ankle moments in its joint definitions")
        self.osim_browse = QPushButton("Choose…", self)
        self.osim_browse.setToolTip("Choose an OpenSim model file (.osim)")
        self.osim_browse.clicked.connect(self._choose_osim_model)
        osim_row = QHBoxLayout()
        osim_row.addWidget(self.osim_model, 1)
        osim_row.addWidget(self.osim_browse)
        self.ik_tasks = QComboBox(self)
        self.ik_tasks.addItem("none (every marker weighs 1)", None)
        self.ik_tasks.setToolTip("An OpenSim IK setup or task set file (.xml): its marker "
                                 "weights and coordinate tasks weigh the OpenSim model's "
                                 "inverse kinematics")
        self.ik_browse = QPushButton("Choose…", self)
        self.ik_browse.setToolTip("Choose an OpenSim IK setup or task set file (.xml)")
        self.ik_browse.clicked.connect(self._choose_ik_tasks)
        ik_row = QHBoxLayout()
        ik_row.addWidget(self.ik_tasks, 1)
        ik_row.addWidget(self.ik_browse)
        form.addRow("Mass", self.mass)
        form.addRow("Height", self.height)
        form.addRow("Gender", self.gender)
        form.addRow("Marker set", self.markerset)
        form.addRow("Static trial", self.static)
        form.addRow("Structure", self.dof)
        form.addRow("Marker cutoff", self.cutoff)
        form.addRow("GRF split", self.distribution)
        form.addRow("OpenSim model", osim_row)
        form.addRow("IK task set", ik_row)
        self._fields = (self.mass, self.height, self.gender, self.markerset, self.static,
                        self.dof, self.cutoff, self.distribution, self.osim_model,
                        self.ik_tasks)
        for w in self._fields:
            sig = w.valueChanged if isinstance(w, QDoubleSpinBox) else w.currentIndexChanged
            sig.connect(self._remember)

        self.run_button = QPushButton("Analyse", self)
        self.run_button.setToolTip("Run the analysis of this trial in the background and "
                                   "store it in the project")
        self.run_button.clicked.connect(self._run_clicked)
        self.cancel_button = QPushButton("Cancel", self)
        self.cancel_button.clicked.connect(self.cancel)
        self.progress = QProgressBar(self)
        self.progress.setTextVisible(True)
        self.progress.setFormat("")
        self.job = JobControls(self.progress, self.cancel_button, self)
        self.job.progress.connect(self._on_progress)
        self.job.finished.connect(self._on_finished)
        self.job.failed.connect(self._on_failed)
        self.job.cancelled.connect(self._on_cancelled)
        self.job.done.connect(self._on_done)
        buttons = QHBoxLayout()
        buttons.addWidget(self.run_button)
        buttons.addWidget(self.cancel_button)
        buttons.addWidget(self.progress, 1)

        self.tabs = QTabWidget(self)
        self.grf_table = _Table(["Foot / plate", "Comp."]
                                + [t for _k, t in STAT_COLUMNS] + ["r"])
        self.residual_table = _Table(["Residual", "Value", "Guideline", "Verdict"])
        self.validity_table = _Table(["Check", "Value", "Expected", "Verdict"])
        self.facts_table = _Table(["", ""])
        self.facts_table.horizontalHeader().setVisible(False)
        grf_page = QWidget(self)
        gcol = QVBoxLayout(grf_page)
        gcol.setContentsMargins(0, 0, 0, 0)
        self.grf_caption = QLabel("", grf_page)
        self.grf_caption.setWordWrap(True)
        self.grf_caption.setStyleSheet("color:#566573")
        gcol.addWidget(self.grf_table, 1)
        gcol.addWidget(self.grf_caption)
        self.tabs.addTab(grf_page, "GRF vs plates")
        self.tabs.addTab(self.residual_table, "Residuals")
        self.tabs.addTab(self.validity_table, "Validity")
        self.tabs.addTab(self.facts_table, "Summary")

        col = QVBoxLayout(self)
        col.setContentsMargins(4, 4, 4, 4)
        col.addWidget(self.title)
        col.addWidget(form_box)
        col.addLayout(buttons)
        col.addWidget(self.status)
        col.addWidget(self.tabs, 1)
        self.tables: AnalysisTables | None = None
        self.set_trial(None, None)

    # ------------------------------------------------------------------ trial

    def set_project(self, project: Project | None) -> None:
        if self.is_running:
            self.cancel()
        self.project = project
        self._settings.clear()
        self.set_trial(None, None)

    def set_trial(self, project: Project | None, trial: TrialRecord | None,
                  stored_settings: dict[str, Any] | None = None) -> None:
        """Show ``trial``'s settings (its own edits, else ``stored_settings``, those of
        its latest stored analysis, else the defaults)."""
        if project is not None:
            self.project = project
        self.trial = trial
        self._fill_static_choices()
        on = trial is not None
        for w in (*self._fields, self.osim_browse, self.ik_browse):
            w.setEnabled(on)
        self.run_button.setEnabled(on and not self.is_running)
        if trial is None:
            self.title.setText("<i>No trial open.</i> Open a trial to analyse it.")
            self.show_tables(None)
            return
        self.title.setText(f"<b>{trial.name}</b> ({trial.kind}, {trial.frames} frames)")
        if trial.id not in self._settings:
            base = dict(DEFAULT_SETTINGS)
            for k, v in (stored_settings or {}).items():
                if k in base:
                    base[k] = v
            sid = static_trial_id(base.get("static"), self.project)
            if sid is not None:  # a stored analysis names its static trial by content
                base["static"] = f"{STATIC_PREFIX}{sid}"
            elif isinstance(base.get("static"), dict):
                base["static"] = None
            base["osim_model"] = stored_model_path(base.get("osim_model"))
            base["ik_tasks"] = stored_model_path(base.get("ik_tasks"))
            self._settings[trial.id] = base
        self._show_settings(self._settings[trial.id])

    def _fill_static_choices(self) -> None:
        self.static.blockSignals(True)
        self.static.clear()
        self.static.addItem("none", None)
        if self.project is not None:
            for t in self.project.trials():
                if t.stored_path and (self.trial is None or t.id != self.trial.id):
                    self.static.addItem(t.name, f"{STATIC_PREFIX}{t.id}")
        self.static.blockSignals(False)

    def _show_settings(self, s: dict[str, Any]) -> None:
        for w in self._fields:
            w.blockSignals(True)
        try:
            self.mass.setValue(float(s.get("mass_kg") or 0.0))
            self.height.setValue(float(s.get("height_m") or 0.0))
            self._select(self.gender, s.get("gender"))
            self._select(self.markerset, s.get("markerset"), add=True)
            self._select(self.static, s.get("static"), add=True)
            self._select(self.dof, int(s.get("dof") or 38))
            self.cutoff.setValue(float(s.get("cutoff_hz") or 0.0))
            self._select(self.distribution, s.get("distribution"))
            self._select(self.osim_model, s.get("osim_model"), add=True, short=True)
            self._select(self.ik_tasks, s.get("ik_tasks"), add=True, short=True)
        finally:
            for w in self._fields:
                w.blockSignals(False)

    @staticmethod
    def _select(box: QComboBox, value: Any, add: bool = False, short: bool = False) -> None:
        """Select ``value`` in ``box``; ``add``: added first when missing (``short``: shown
        by its file name, the whole path in the item's tooltip)."""
        i = box.findData(value)
        if i < 0 and add and value is not None:
            box.addItem(Path(str(value)).name if short else str(value), value)
            i = box.count() - 1
            box.setItemData(i, str(value), Qt.ItemDataRole.ToolTipRole)
        box.setCurrentIndex(max(i, 0))

    def _remember(self, *_args) -> None:
        if self.trial is not None:
            self._settings[self.trial.id] = self.settings()

    def settings(self) -> dict[str, Any]:
        """The settings shown, as ``AnalysisSettings`` keyword arguments (None: auto)."""
        return {
            "mass_kg": self.mass.value() or None,
            "height_m": self.height.value() or None,
            "gender": self.gender.currentData(),
            "markerset": self.markerset.currentData(),
            "static": self.static.currentData(),
            "dof": int(self.dof.currentData()),
            "cutoff_hz": self.cutoff.value() or None,
            "distribution": self.distribution.currentData(),
            "osim_model": self.osim_model.currentData(),
            # (a task set weighs the model's inverse kinematics: nothing without a model)
            "ik_tasks": (self.ik_tasks.currentData() if self.osim_model.currentData()
                         else None),
        }

    def set_settings(self, **values: Any) -> None:
        """Change some settings of the open trial (as if the user had typed them)."""
        if self.trial is None:
            return
        s = dict(self._settings.get(self.trial.id, DEFAULT_SETTINGS))
        unknown = set(values) - set(DEFAULT_SETTINGS)
        if unknown:
            raise KeyError(f"unknown analysis settings: {sorted(unknown)}")
        s.update(values)
        self._settings[self.trial.id] = s
        self._show_settings(s)

    def _choose_osim_model(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "OpenSim model of the subject", "",
                                              "OpenSim models (*.osim);;All files (*)")
        if path:
            self.set_settings(osim_model=path)

    def _choose_ik_tasks(self) -> None:
        path, _ = QFileDialog.getOpenFileName(
            self, "OpenSim IK setup or task set", "",
            "OpenSim IK setups and task sets (*.xml);;All files (*)")
        if path:
            self.set_settings(ik_tasks=path)

    # ------------------------------------------------------------------ running

    def _run_clicked(self) -> None:
        try:
            self.run()
        except Exception as e:  # noqa: BLE001 - a slot: report, never raise into Qt
            log.exception("could not start the analysis")
            self.message.emit(f"analysis not started: {e}")

    def run(self) -> JobWorker | None:
        """Analyse the open trial with the settings shown, in the background."""
        if self.project is None or self.trial is None:
            self.message.emit("open a trial to analyse it")
            return None
        if self.is_running:
            self.message.emit("an analysis is already running")
            return self.worker
        from .analysis_runner import analysis_job

        project, trial, settings = self.project, self.trial, self.settings()
        self._running_trial = trial.id
        self.run_button.setEnabled(False)
        self.progress.setFormat("starting…")
        self.status.setText(f"Analysing {trial.name}…")
        return self.job.start(lambda: analysis_job(project, trial.id, settings))

    def cancel(self) -> None:
        """Stop the running analysis at its next step (nothing is stored)."""
        if self.job.cancel():
            self.progress.setFormat("cancelling…")

    def _on_progress(self, fraction: float, message: str) -> None:
        self.progress.setFormat(f"{message or 'working'} – %p%")

    def _on_finished(self, result: object) -> None:
        tid = self._running_trial
        if getattr(result, "cached", False):  # the core found it stored with these settings
            self.progress.setFormat("already in the project")
            self.status.setText("This analysis (same settings, same gaitlab) was already "
                                "in the project: shown as stored.")
        else:
            self.progress.setFormat("done")
            self.status.setText("Analysis stored in the project.")
        if tid is not None:
            self.analysis_finished.emit(tid, result)

    def _on_failed(self, message: str) -> None:
        self.progress.setFormat("failed")
        self.status.setText(f"<span style='color:#c0392b'>Analysis failed: {message}</span>")
        self.message.emit(f"analysis failed: {message}")

    def _on_cancelled(self) -> None:
        self.progress.setFormat("cancelled")
        self.status.setText("Analysis cancelled; nothing was stored.")
        self.message.emit("analysis cancelled")

    def _on_done(self) -> None:
        self.run_button.setEnabled(self.trial is not None)
        self._running_trial = None

    def shutdown(self) -> None:
        """Stop a running analysis and wait for its thread (the window is closing)."""
        self.job.shutdown()

    # ------------------------------------------------------------------ tables

    def show_tables(self, tables: AnalysisTables | None, description: str = "") -> None:
        """Fill the tables from an analysis' summary (None: empty, "not analysed")."""
        self.tables = tables
        if tables is None:
            for t in (self.grf_table, self.residual_table, self.validity_table,
                      self.facts_table):
                t.set_rows([])
            self.grf_caption.setText("")
            if self.trial is not None and not self.is_running:
                self.status.setText("Not analysed yet: choose the settings and Analyse.")
            return
        if not self.is_running:
            self.status.setText(description or "Stored analysis")
        grf_rows = [[r.group, r.component] + [fmt(r.value(k)) for k, _t in STAT_COLUMNS]
                    + [fmt(r.r)] for r in tables.grf]
        self.grf_table.set_rows(grf_rows, tips=[
            f"{r.n_frames} frames compared; RMSE {fmt(r.rmse)} {r.unit}" if r.n_frames
            else "" for r in tables.grf])
        units = sorted({r.unit for r in tables.grf if r.unit})
        unit = units[0] if len(units) == 1 else "N/kg or N"
        self.grf_caption.setText(
            f"Estimated GRF against the plates. RMS(p), E.A in {unit}; Deriv. in {unit}/s; "
            "CC.A: mean Pearson r over components (on a component's row: its r)."
            if tables.grf else "No force plates to compare the estimated GRF with.")
        self._check_table(self.residual_table, tables.residuals)
        self._check_table(self.validity_table, tables.validity)
        facts = [[k, v] for k, v in tables.facts] + [["Note", n] for n in tables.notes]
        self.facts_table.set_rows(facts)

    @staticmethod
    def _check_table(table: _Table, rows: tuple[CheckRow, ...]) -> None:
        table.set_rows(
            [[r.name, r.shown_value(), r.expected, r.verdict] for r in rows],
            colours=[VERDICT_COLOURS.get(r.verdict.lower()) for r in rows],
            tips=[r.detail for r in rows])
