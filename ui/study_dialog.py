"""An influence study from the app: one adaptation parameter swept over a trial.

The study is the core's :func:`gaitlab.evaluation.studies.run_study` (what ``gaitlab
study`` runs) on the motion of a project trial
(:func:`gaitlab.adaptation.derive.motion_of_trial`), in the background with a progress
bar and Cancel; it writes ``table.csv``, ``table.json`` and the GRF plots to the chosen
folder and the dialog shows the table (GRF scale, vertical RMSE, CC.A, validity verdict
and failed checks per value), the fit, and where the files are.

A cancelled (or failed) study leaves no files: everything the study wrote that was not
in the folder before is removed (the folder too if the study made it).  The pool's
processes have all ended by then (the core waits for them when it is closed), so
nothing is written afterwards.  No trial is ever added to the project by a study.
"""

from __future__ import annotations

import logging
import os
import shutil
from pathlib import Path
from typing import Any

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (
    QComboBox,
    QDialog,
    QFileDialog,
    QFormLayout,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QLineEdit,
    QProgressBar,
    QPushButton,
    QSpinBox,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from gaitlab.adaptation.parameters import MASS_RULES
from gaitlab.database.project import Project, TrialRecord
from gaitlab.errors import GaitlabError, ParameterError
from gaitlab.evaluation.studies import DEFAULT_VALUES, KINDS, validate_values
from gaitlab.jobs import Job, Progress

from .adaptation_dialogs import finish_worker
from .analysis_tables import fmt
from .job_controls import JobControls, ShowsJob
from .workers import JobWorker

__all__ = ["StudyDialog", "study_job", "parse_values", "TABLE_COLUMNS"]

log = logging.getLogger(__name__)

#: The result table's columns.
TABLE_COLUMNS = ("Value", "Mass (kg)", "GRF scale", "Vertical RMSE (N)", "CC.A",
                 "Validity", "Failed checks")


def parse_values(kind: str, text: str) -> list[float]:
    """The values typed (spaces or commas between them; empty: the method's range),
    checked by the core (:func:`~gaitlab.evaluation.studies.validate_values`)."""
    parts = [p for p in text.replace(";", " ").replace(",", " ").split() if p]
    values = []
    for p in parts:
        try:
            values.append(float(p))
        except ValueError:
            raise ParameterError("values", p, "numbers separated by spaces") from None
    return validate_values(kind, values or None)


def _snapshot(folder: Path) -> set[Path] | Path:
    """The files under ``folder`` now; when it does not exist, the outermost folder
    that writing into it will create."""
    if not folder.exists():
        top = folder
        while not top.parent.exists() and top.parent != top:
            top = top.parent
        return top
    return {p for p in folder.rglob("*")}


def _remove_new(folder: Path, before: set[Path] | Path) -> None:
    if isinstance(before, Path):
        shutil.rmtree(before, ignore_errors=True)
        return
    if not folder.exists():
        return
    for p in sorted(folder.rglob("*"), key=lambda q: len(q.parts), reverse=True):
        if p in before:
            continue
        try:
            if p.is_dir():
                p.rmdir()
            else:
                p.unlink()
        except OSError:
            log.warning("could not remove %s", p)


def study_job(project: Project, trial_id: int, kind: str, values: list[float],
              out_dir: str | Path, *, workers: int | None = None,
              mass_rule: str = "tables") -> Job[Any]:
    """Analyse the trial's motion and run the study into ``out_dir`` (a job).

    Cancelled or failed: the files it wrote are removed (see the module text).
    """
    from gaitlab.adaptation.derive import motion_of_trial
    from gaitlab.evaluation.studies import run_study

    out = Path(out_dir)
    values = validate_values(kind, values)
    before = _snapshot(out)
    complete = False
    try:
        yield Progress(0.0, "analysing the trial's motion")
        motion = motion_of_trial(project, trial_id)
        inner = run_study(kind, motion, values, out, workers=workers, mass_rule=mass_rule)
        try:
            step = next(inner)
            while True:
                if step.fraction < 1.0:  # no cancel point once the table is written
                    yield Progress(0.05 + 0.95 * step.fraction, step.message)
                step = next(inner)
        except StopIteration as stop:
            result = stop.value
        finally:
            inner.close()  # a pool is shut down (its processes waited for) here
        complete = True
        return result
    finally:
        if not complete:
            _remove_new(out, before)


class StudyDialog(QDialog, ShowsJob):
    """Choose KIND, values and output folder; run the study (see the module text)."""

    #: the :class:`~gaitlab.evaluation.studies.StudyResult`, when a study completes
    study_finished = Signal(object)

    def __init__(self, project: Project, trial: TrialRecord, parent: QWidget | None = None,
                 out_dir: str | Path | None = None):
        super().__init__(parent)
        self.project, self.trial = project, trial
        self.setWindowTitle(f"Influence study — {trial.name}")
        self.resize(860, 560)
        self.result = None

        self.kind = QComboBox(self)
        for k in KINDS:
            self.kind.addItem(k, k)
        self.kind.currentIndexChanged.connect(self._on_kind)
        self.values_edit = QLineEdit(self)
        self.values_edit.setToolTip("Values to sweep, separated by spaces (empty: the "
                                    "method's range)")
        self.values_edit.textChanged.connect(self._validate)
        default_out = Path(out_dir) if out_dir is not None else \
            project.root.parent / f"{project.root.name}-studies" / trial.name
        self.out_edit = QLineEdit(str(default_out), self)
        self.out_edit.textChanged.connect(self._validate)
        browse = QPushButton("Browse…", self)
        browse.clicked.connect(self._browse)
        out_row = QHBoxLayout()
        out_row.addWidget(self.out_edit, 1)
        out_row.addWidget(browse)
        self.workers = QSpinBox(self)
        self.workers.setRange(1, max(1, os.cpu_count() or 1))
        self.workers.setValue(max(1, os.cpu_count() or 1))
        self.workers.setToolTip("Processes the sweep runs in (1: in the app's own)")
        self.mass_rule = QComboBox(self)
        for r in MASS_RULES:
            self.mass_rule.addItem(r, r)
        self.mass_rule.setToolTip("How a scaled body's mass follows its size")
        form = QFormLayout()
        form.addRow("Parameter (KIND)", self.kind)
        form.addRow("Values", self.values_edit)
        form.addRow("Output folder", out_row)
        form.addRow("Processes", self.workers)
        form.addRow("Mass rule (scale)", self.mass_rule)

        self.error = QLabel("", self)
        self.error.setWordWrap(True)
        self.error.setStyleSheet("color:#c0392b")
        self.progress = QProgressBar(self)
        self.status = QLabel("", self)
        self.status.setWordWrap(True)
        self.run_button = QPushButton("Run study", self)
        self.run_button.clicked.connect(self.run)
        self.cancel_button = QPushButton("Cancel study", self)
        self.cancel_button.clicked.connect(self.cancel)
        self.job = JobControls(self.progress, self.cancel_button, self)
        self.job.progress.connect(self._on_progress)
        self.job.finished.connect(self._on_finished)
        self.job.failed.connect(lambda msg: self.status.setText(f"study failed: {msg}"))
        self.job.cancelled.connect(lambda: self.status.setText(
            "study cancelled: nothing was written"))
        self.job.done.connect(self._on_done)
        self.close_button = QPushButton("Close", self)
        self.close_button.clicked.connect(self.reject)
        buttons = QHBoxLayout()
        buttons.addWidget(self.progress, 1)
        buttons.addWidget(self.run_button)
        buttons.addWidget(self.cancel_button)
        buttons.addWidget(self.close_button)

        self.table = QTableWidget(0, len(TABLE_COLUMNS), self)
        self.table.setHorizontalHeaderLabels(list(TABLE_COLUMNS))
        self.table.verticalHeader().setVisible(False)
        self.table.setEditTriggers(QTableWidget.EditTrigger.NoEditTriggers)
        self.table.horizontalHeader().setSectionResizeMode(
            QHeaderView.ResizeMode.ResizeToContents)
        self.table.horizontalHeader().setStretchLastSection(True)
        self.fit_label = QLabel("", self)
        self.fit_label.setWordWrap(True)
        self.files_label = QLabel("", self)
        self.files_label.setWordWrap(True)
        self.files_label.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)

        col = QVBoxLayout(self)
        col.addLayout(form)
        col.addWidget(self.error)
        col.addLayout(buttons)
        col.addWidget(self.status)
        col.addWidget(self.table, 1)
        col.addWidget(self.fit_label)
        col.addWidget(self.files_label)
        self._on_kind()

    # ------------------------------------------------------------------ entries

    def set_kind(self, kind: str) -> None:
        i = self.kind.findData(kind)
        if i < 0:
            raise ParameterError("kind", kind, "one of " + ", ".join(KINDS))
        self.kind.setCurrentIndex(i)

    def _on_kind(self, *_args) -> None:
        try:
            kind = self.kind.currentData()
            self.values_edit.setText(" ".join(f"{v:g}" for v in DEFAULT_VALUES[kind]))
            self.mass_rule.setEnabled(kind == "scale")
            self._validate()
        except Exception as e:  # noqa: BLE001 - a slot: report, never raise into Qt
            self.error.setText(f"{type(e).__name__}: {e}")

    def values(self) -> list[float]:
        return parse_values(self.kind.currentData(), self.values_edit.text())

    def _validate(self, *_args) -> bool:
        try:
            self.values()
            if not self.out_edit.text().strip():
                raise ParameterError("output folder", "", "a folder to write the study to")
        except ParameterError as e:
            self.error.setText(str(e))
            self.run_button.setEnabled(False)
            return False
        self.error.setText("")
        self.run_button.setEnabled(not self.is_running)
        return True

    def _browse(self) -> None:
        path = QFileDialog.getExistingDirectory(self, "Output folder of the study",
                                                self.out_edit.text())
        if path:
            self.out_edit.setText(path)

    # ------------------------------------------------------------------ running

    def run(self) -> JobWorker | None:
        """Start the study in the background (returns its worker, or None if invalid)."""
        if self.is_running or not self._validate():
            return None
        project, tid = self.project, self.trial.id
        kind, values = self.kind.currentData(), self.values()
        out = Path(self.out_edit.text().strip()).expanduser()
        workers, rule = self.workers.value(), self.mass_rule.currentData()
        self.result = None
        self.table.setRowCount(0)
        self.fit_label.setText("")
        self.files_label.setText("")
        self.status.setText(f"{kind} study of {self.trial.name}: {len(values)} values…")
        w = self.job.start(lambda: study_job(project, tid, kind, values, out,
                                             workers=workers, mass_rule=rule))
        self.run_button.setEnabled(False)
        return w

    def cancel(self) -> None:
        if self.job.cancel():
            self.status.setText("cancelling (the values being computed finish first)…")

    def _on_progress(self, _fraction: float, message: str) -> None:
        if message:
            self.status.setText(message)

    def _on_done(self) -> None:
        self._validate()

    def _on_finished(self, result) -> None:
        try:
            self.result = result
            self._show(result)
            self.study_finished.emit(result)
        except Exception as e:  # noqa: BLE001 - a slot: report, never raise into Qt
            log.exception("study result")
            self.status.setText(f"study done, but its table cannot be shown: {e}")

    def _show(self, result) -> None:
        rows = result.rows
        self.table.setRowCount(len(rows))
        for i, r in enumerate(rows):
            st = r["statistics"]
            failed = [c["name"] for c in r["validity"]["checks"] if c["verdict"] == "fail"]
            cells = [f"{r['value']:g}", f"{r['mass_kg']:.1f}", f"{r['grf_scale']:.3f}",
                     f"{r['vertical_rmse_n']:.1f}", fmt(st.get("correlation_average")),
                     r["validity"]["verdict"], ", ".join(failed)]
            for j, text in enumerate(cells):
                it = QTableWidgetItem(text)
                if j == 5:
                    it.setForeground(Qt.GlobalColor.darkGreen if text == "pass"
                                     else Qt.GlobalColor.darkRed)
                self.table.setItem(i, j, it)
        fit = result.fit or {}
        if "relation" in fit:
            self.fit_label.setText(f"fit: {fit['relation']}, a = {fit['a']:.3f}, "
                                   f"b = {fit['b']:.3f}, r = {fit['r']:.3f}")
        elif "compared" in fit:
            self.fit_label.setText(f"{fit['compared']}: equivalent mass change "
                                   f"{fit['equivalent_mass_kg']:.2f} kg")
        folder = Path(next(iter(result.files.values()))).parent if result.files else None
        n_png = sum(1 for n in result.files if n.endswith(".png"))
        self.files_label.setText(f"wrote table.csv, table.json and {n_png} plots to "
                                 f"{folder}" if folder else "no files written")
        self.status.setText(f"{result.kind} study done: {len(rows)} values")

    def done(self, r: int) -> None:  # noqa: D102 - closing cancels a running study
        try:
            if self.is_running:
                finish_worker(self.worker, 120_000)
        except GaitlabError:
            pass
        except Exception:  # noqa: BLE001
            log.exception("stopping the study")
        super().done(r)
