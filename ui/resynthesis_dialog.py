"""The "Resynthesize" dialog: a trial walked again by forward dynamics, in the background.

What ``gaitlab resynthesize PROJECT TRIAL [--target-mass KG] [--scale S] [--cycles N]
[--name NAME]`` does, with a dialog: the target character (the source's own, another
trial's -- its subject's mass and stature, or a derived trial's own morphology -- or a
custom scale and mass), the gait cycles to simulate and the new trial's name.  The core's
job (:func:`gaitlab.synthesis.resynthesis.resynthesize`) runs in a
:class:`~gaitlab_ui.job_controls.JobControls` (progress bar, Cancel); a cancelled run
stores nothing (the job stores the new trial in one transaction at its end, and the
dialog gives no cancel point once that has begun).  When it ends the dialog shows the
report's numbers -- tracking error, feedback share, root assist, contact GRF against the
source's -- and emits :attr:`ResynthesisDialog.resynthesized`; :func:`open_result` then
shows the new trial beside its source: in the compare view, and in the 3D view with both
skeletons (:func:`gaitlab_ui.companion.show_with_companion`).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (
    QAbstractItemView,
    QComboBox,
    QDialog,
    QDialogButtonBox,
    QDoubleSpinBox,
    QFormLayout,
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

from gaitlab.database.project import Project, TrialRecord
from gaitlab.errors import GaitlabError
from gaitlab.jobs import Job, run_job

from .job_controls import JobControls, ShowsJob
from .workers import JobWorker

__all__ = ["Morphology", "ResynthesisDialog", "morphology_of", "report_rows",
           "open_resynthesis_dialog", "open_result", "resynthesis_job", "STORING_FRACTION"]

log = logging.getLogger(__name__)

#: From this fraction on the core's job writes the new trial: no cancel point after it.
STORING_FRACTION = 0.96
#: The balance strategies offered (keys of gaitlab.synthesis.resynthesis.BALANCE), with
#: their labels.
BALANCE_CHOICES = (("whole-body", "Whole-body solve (default)"),
                   ("momentum-plan", "Momentum plan (slower)"))
#: The core's limits on the target character (ResynthesisSettings.validate).
SCALE_RANGE = (0.5, 2.0)
MASS_RANGE_KG = (10.0, 300.0)


@dataclass(frozen=True)
class Morphology:
    """A character's body mass (kg) and stature (m), either unknown (None)."""

    mass_kg: float | None
    stature_m: float | None

    def text(self) -> str:
        m = f"{self.mass_kg:.1f} kg" if self.mass_kg else "mass unknown"
        s = f"{self.stature_m:.2f} m" if self.stature_m else "stature unknown"
        return f"{m}, {s}"


def morphology_of(project: Project, rec: TrialRecord) -> Morphology:
    """The character a trial shows: a resynthesis' target (its parameters), a derived
    trial's own body (its capture), else its subject's."""
    target = (rec.parameters or {}).get("target")
    if isinstance(target, dict) and target.get("mass_kg") and target.get("stature_m"):
        return Morphology(float(target["mass_kg"]), float(target["stature_m"]))
    if rec.is_derived:
        meta = project.load_capture(rec).metadata
        if meta.mass_kg and meta.height_m:
            return Morphology(float(meta.mass_kg), float(meta.height_m))
    if rec.subject_id is not None:
        sub = project.subject(rec.subject_id)
        return Morphology(sub.mass_kg, sub.height_m)
    return Morphology(None, None)


def resynthesis_job(project: Project, trial_id: int, settings, name: str | None
                    ) -> Job[Any]:
    """The core's resynthesis of ``trial_id``, with no cancel point once it stores.

    The steps are the core's; from :data:`STORING_FRACTION` on (the new trial and its
    report are being written) the rest runs without yielding, so that a cancel can
    never arrive after the trial is stored.  Returns ``(TrialRecord, Resynthesis)``.
    """
    from gaitlab.synthesis.resynthesis import resynthesize

    job = resynthesize(project, trial_id, settings, name=name)
    while True:
        try:
            step = next(job)
        except StopIteration as stop:
            return stop.value
        yield step  # the last point at which a cancel stops everything
        if step.fraction >= STORING_FRACTION:
            return run_job(job)


def _num(value: Any, spec: str, unit: str = "") -> str:
    if not isinstance(value, int | float) or not math.isfinite(value):
        return "—"
    return f"{value:{spec}}{unit}"


def report_rows(report: dict[str, Any]) -> list[tuple[str, str]]:
    """The report's numbers as (quantity, value) rows, as the dialog shows them."""
    r = report
    rt = r.get("round_trip") or {}
    ge = r.get("grf_estimate_vs_contact") or {}
    return [
        ("Simulated", f"{r.get('cycles')} cycle(s), {_num(r.get('duration_s'), '.2f', ' s')}"
                      f" at {_num(r.get('realtime_factor'), '.1f', '×')} real time"),
        ("Target character", f"{_num(r.get('target_mass_kg'), '.1f', ' kg')}, scale "
                             f"{_num(r.get('scale'), 'g')} (source "
                             f"{_num(r.get('source_mass_kg'), '.1f', ' kg')})"),
        ("Tracking error, joints", _num(r.get("joint_rmse_deg"), ".2f", "° RMSE")),
        ("Tracking error, pelvis", f"{_num(r.get('pelvis_error_cm_rms'), '.2f', ' cm')} RMS"
                                   f" ({_num(r.get('pelvis_error_cm_max'), '.1f', ' cm')} "
                                   "max)"),
        ("Feedback share of the torque", _num(r.get("feedback_share"), ".2f")),
        ("Root assist, force", _num(r.get("assist_force_rms_pct_bw"), ".1f", " %BW RMS")),
        ("Root assist, torque",
         f"{_num(r.get('assist_torque_rms_nm'), '.1f', ' N·m')} RMS "
         f"({_num(r.get('assist_torque_rms_pct_bwl'), '.1f', ' % BW×leg')})"),
        (f"Contact GRF vs source ({r.get('grf_source', '?')}), vertical r",
         _num(r.get("grf_vertical_r"), ".3f")),
        ("Contact GRF, vertical RMSE", _num(r.get("grf_vertical_rmse_n_per_kg"), ".2f",
                                            " N/kg")),
        ("Contact GRF, horizontal RMSE", _num(r.get("grf_horizontal_rmse_n_per_kg"), ".2f",
                                              " N/kg")),
        ("Round trip: inverse dynamics error",
         _num(rt.get("torque_error_pct_of_rms_filtered"), ".1f", " % of the torques' RMS")),
        ("Round trip: GRF estimate vs contact, r", _num(ge.get("total_vertical_r"), ".3f")),
    ]


class ResynthesisDialog(QDialog, ShowsJob):
    """Resynthesise ``trial_id`` of ``project`` (see the module text)."""

    #: (source trial id, new trial id) once the new trial is stored
    resynthesized = Signal(int, int)

    def __init__(self, project: Project, trial_id: int, parent: QWidget | None = None):
        super().__init__(parent)
        self.setWindowTitle("Resynthesize")
        self.resize(640, 780)
        self.project = project
        self.source = project.trial(int(trial_id))
        self.source_morphology = morphology_of(project, self.source)
        self.new_trial: TrialRecord | None = None
        self.report: dict[str, Any] | None = None
        self.error: str | None = None
        self.was_cancelled = False

        self.heading = QLabel(
            f"Walk <b>{self.source.name}</b> again by forward dynamics (MuJoCo): a new "
            "<i>resynthesized</i> trial of the project.", self)
        self.heading.setWordWrap(True)
        self.target = QComboBox(self)
        self.target.setToolTip("Who walks: the source's own character, another trial's "
                               "(its mass and stature, the scale relative to the source's), "
                               "or a custom scale and mass")
        self.scale = QDoubleSpinBox(self)
        self.scale.setRange(*SCALE_RANGE)
        self.scale.setDecimals(3)
        self.scale.setSingleStep(0.05)
        self.scale.setValue(1.0)
        self.scale.setToolTip("The target's size relative to the source (every segment)")
        self.mass = QDoubleSpinBox(self)
        self.mass.setRange(*MASS_RANGE_KG)
        self.mass.setDecimals(1)
        self.mass.setSuffix(" kg")
        self.mass.setValue(self.source_morphology.mass_kg or 70.0)
        self.cycles = QSpinBox(self)
        self.cycles.setRange(1, 20)
        self.cycles.setValue(2)
        self.cycles.setToolTip("Gait cycles to simulate from the trial's first frame")
        self.balance = QComboBox(self)
        for key, text in BALANCE_CHOICES:
            self.balance.addItem(text, key)
        self.balance.setToolTip(
            "How the simulated body keeps its balance: the whole-body solve (default, "
            "about 20x real time), or the momentum plan, which plans the soles' forces "
            "0.3 s ahead on a reference holding the centre of mass (less feedback, a "
            "contact GRF closer to the plates, about real time)")
        self.name = QLineEdit(self)
        self.name.setPlaceholderText(f"{self.source.name}-resynth")
        self.target_note = QLabel("", self)
        self.target_note.setStyleSheet("color:#566573")
        self.target_note.setWordWrap(True)
        self._fill_targets()
        self.target.currentIndexChanged.connect(self._on_target)
        self.scale.valueChanged.connect(self._on_target)
        self.mass.valueChanged.connect(self._on_target)
        form = QFormLayout()
        form.addRow("Source", QLabel(f"{self.source.name} ({self.source_morphology.text()})",
                                     self))
        form.addRow("Target character", self.target)
        form.addRow("Scale", self.scale)
        form.addRow("Mass", self.mass)
        form.addRow("", self.target_note)
        form.addRow("Gait cycles", self.cycles)
        form.addRow("Balance", self.balance)
        form.addRow("New trial's name", self.name)

        self.progress = QProgressBar(self)
        self.status = QLabel("", self)
        self.status.setWordWrap(True)
        self.status.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        self.table = QTableWidget(0, 2, self)
        self.table.setHorizontalHeaderLabels(["Report", "Value"])
        self.table.verticalHeader().setVisible(False)
        self.table.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        self.table.setAlternatingRowColors(True)
        self.table.horizontalHeader().setSectionResizeMode(
            0, QHeaderView.ResizeMode.ResizeToContents)
        self.table.horizontalHeader().setStretchLastSection(True)

        self.buttons = QDialogButtonBox(self)
        self.run_button = QPushButton("Resynthesize", self)
        self.run_button.setDefault(True)
        self.cancel_button = QPushButton("Cancel", self)
        self.close_button = QPushButton("Close", self)
        self.buttons.addButton(self.run_button, QDialogButtonBox.ButtonRole.ActionRole)
        self.buttons.addButton(self.cancel_button, QDialogButtonBox.ButtonRole.RejectRole)
        self.buttons.addButton(self.close_button, QDialogButtonBox.ButtonRole.AcceptRole)
        self.run_button.clicked.connect(self._on_run_clicked)
        self.cancel_button.clicked.connect(self.cancel)
        self.close_button.clicked.connect(self.accept)
        self.job = JobControls(self.progress, self.cancel_button, self)
        self.job.progress.connect(self._on_progress)
        self.job.finished.connect(self._on_finished)
        self.job.failed.connect(self._show_error)
        self.job.cancelled.connect(self._on_cancelled)
        self.job.done.connect(self._on_done)

        layout = QVBoxLayout(self)
        layout.addWidget(self.heading)
        layout.addLayout(form)
        layout.addWidget(self.progress)
        layout.addWidget(self.status)
        layout.addWidget(self.table, 1)
        layout.addWidget(self.buttons)
        self._on_target()

    # ------------------------------------------------------------------ the target

    def _fill_targets(self) -> None:
        """Same as the source; each subject and each derived trial with its own body
        (one entry per character); custom."""
        self.target.addItem("same as the source", ("same", None))
        seen: set[tuple] = set()
        src = self.source_morphology
        for rec in self.project.trials():
            if rec.id == self.source.id:
                continue
            try:
                m = morphology_of(self.project, rec)
            except GaitlabError as e:  # a damaged trial: left out of the list
                log.warning("trial %s left out of the targets: %s", rec.name, e)
                continue
            key = (round(m.mass_kg or 0, 2), round(m.stature_m or 0, 3))
            if not (m.mass_kg and m.stature_m) or key in seen:
                continue
            seen.add(key)
            who = rec.subject or rec.name
            label = f"like {rec.name} ({who}: {m.text()})" if rec.is_derived else \
                f"like {who} ({m.text()}, e.g. {rec.name})"
            self.target.addItem(label, ("trial", (rec.id, m)))
            if not src.stature_m:
                i = self.target.count() - 1
                self.target.model().item(i).setEnabled(False)
                self.target.setItemData(i, "the source's stature is unknown: no scale",
                                        Qt.ItemDataRole.ToolTipRole)
        self.target.addItem("custom scale and mass", ("custom", None))

    def select_target(self, trial_id: int | None = None, *, custom: bool = False) -> None:
        """Pick the target entry of ``trial_id``'s character (None: the source's own),
        or the custom entry."""
        for i in range(self.target.count()):
            kind, data = self.target.itemData(i)
            if (custom and kind == "custom") or (not custom and (
                    (trial_id is None and kind == "same")
                    or (kind == "trial" and data[0] == trial_id))):
                self.target.setCurrentIndex(i)
                return
        raise GaitlabError(f"trial {trial_id} has no character to resynthesise onto")

    def target_values(self) -> tuple[float, float | None]:
        """The (scale, target mass kg or None: the source's) the run will use."""
        kind, data = self.target.currentData()
        if kind == "same":
            return 1.0, None
        if kind == "trial":
            _tid, m = data
            scale = m.stature_m / self.source_morphology.stature_m
            return float(min(max(scale, SCALE_RANGE[0]), SCALE_RANGE[1])), m.mass_kg
        return float(self.scale.value()), float(self.mass.value())

    def _on_target(self, *_args) -> None:
        try:
            kind, _data = self.target.currentData()
            custom = kind == "custom"
            self.scale.setEnabled(custom and not self.is_running)
            self.mass.setEnabled(custom and not self.is_running)
            scale, mass = self.target_values()
            if not custom:
                self.scale.blockSignals(True)
                self.mass.blockSignals(True)
                self.scale.setValue(scale)
                self.mass.setValue(mass or self.source_morphology.mass_kg or 70.0)
                self.scale.blockSignals(False)
                self.mass.blockSignals(False)
            src = self.source_morphology
            stature = f", stature {scale * src.stature_m:.2f} m" if src.stature_m else ""
            mass_text = f"{mass:.1f} kg" if mass else "the source's mass"
            self.target_note.setText(f"The target: {mass_text}, scale {scale:.3g}{stature}; "
                                     "the torques are the source's per kg, scaled to it.")
        except Exception as e:  # noqa: BLE001 - a slot: report, never raise into Qt
            log.exception("target")
            self.target_note.setText(f"cannot use this target: {e}")

    def settings(self):
        """The :class:`~gaitlab.synthesis.resynthesis.ResynthesisSettings` of the form
        (validated: a bad value raises :class:`~gaitlab.errors.ParameterError`)."""
        from gaitlab.synthesis.resynthesis import ResynthesisSettings, with_balance

        scale, mass = self.target_values()
        return with_balance(ResynthesisSettings(target_mass_kg=mass, scale=scale,
                                                cycles=int(self.cycles.value())),
                            self.balance.currentData()).validate()

    # ------------------------------------------------------------------ running

    def _on_run_clicked(self) -> None:
        try:
            self.start()
        except GaitlabError as e:
            self._show_error(str(e))
        except Exception as e:  # noqa: BLE001 - a slot: report, never raise into Qt
            log.exception("could not start the resynthesis")
            self._show_error(f"cannot start: {type(e).__name__}: {e}")

    def start(self, settings=None) -> JobWorker:
        """Run the resynthesis in the background with the form's settings (or
        ``settings``); returns the worker."""
        if self.is_running:
            return self.worker
        settings = settings if settings is not None else self.settings()
        name = self.name.text().strip() or None
        project, trial_id = self.project, self.source.id
        self.new_trial, self.report, self.error, self.was_cancelled = None, None, None, False
        self.table.setRowCount(0)
        self.status.setText("starting…")
        worker = self.job.start(lambda: resynthesis_job(project, trial_id, settings, name))
        self._set_running(True)
        return worker

    def _set_running(self, on: bool) -> None:
        for w in (self.target, self.cycles, self.balance, self.name, self.run_button,
                  self.close_button):
            w.setEnabled(not on)
        self._on_target()

    def cancel(self) -> None:
        """Stop the run at its next step (nothing is stored); close when idle."""
        if self.job.cancel():
            self.status.setText("cancelling…")
        else:
            self.reject()

    def reject(self) -> None:  # Escape / the window's close while running = cancel
        if self.is_running:
            self.cancel()
            return
        super().reject()

    def shutdown(self) -> None:
        """Cancel a run and wait for its thread (the window is closing)."""
        self.job.shutdown()

    def _on_progress(self, fraction: float, message: str) -> None:
        self.status.setText(message)
        if fraction >= STORING_FRACTION:
            self.cancel_button.setEnabled(False)  # the trial is being written

    def _on_finished(self, result: object) -> None:
        try:
            new, resyn = result
            self.new_trial = new
            self.report = resyn.report.to_dict()
            rows = report_rows(self.report)
            self.table.setRowCount(len(rows))
            for i, (label, value) in enumerate(rows):
                self.table.setItem(i, 0, QTableWidgetItem(label))
                it = QTableWidgetItem(value)
                it.setTextAlignment(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
                self.table.setItem(i, 1, it)
            self.status.setText(f"trial {new.id} ({new.name}) stored: the resynthesis of "
                                f"{self.source.name}; shown beside it in the compare and 3D "
                                "views")
            self.resynthesized.emit(int(self.source.id), int(new.id))
        except Exception as e:  # noqa: BLE001 - a slot: report, never raise into Qt
            log.exception("could not show the resynthesis")
            self._show_error(f"the trial was stored but cannot be shown: {e}")

    def _show_error(self, message: str) -> None:
        self.error = message
        self.status.setText(f"resynthesis failed: {message}")
        self.status.setStyleSheet("color:#c0392b")

    def _on_cancelled(self) -> None:
        self.was_cancelled = True
        self.status.setText("resynthesis cancelled: nothing was added to the project")

    def _on_done(self) -> None:
        self._set_running(False)
        if self.error is None:
            self.status.setStyleSheet("")

    def rows(self) -> list[tuple[str, str]]:
        """The report table as text (for tests, logs)."""
        return [(self.table.item(i, 0).text(), self.table.item(i, 1).text())
                for i in range(self.table.rowCount())]


def open_result(window, source_id: int, new_id: int) -> None:
    """Show a new trial beside the trial it was made from: the project's lists
    refreshed, the compare view with both (the source as reference; the measured GRF
    -- plates and simulated contact -- when the trials have no estimate, read from
    their start when they have no analysed gait cycle), the 3D view with the new trial
    and its source's skeleton."""
    from .companion import show_with_companion

    try:
        window.browser.refresh()
        window.compare.refresh_trials()
        if callable(getattr(window, "show_comparison", None)):
            window.show_comparison(int(source_id), int(new_id))
        else:
            window.compare_trials([int(source_id), int(new_id)])
        compare = window.compare
        curves = list(compare.curves.values())
        if any("estimated" not in c.grf for c in curves):
            i = compare.source.findData("measured")
            if i >= 0:
                compare.source.setCurrentIndex(i)
        if any(c.cycle is None for c in curves):
            # no analysed gait cycles: read both from their start (a resynthesis keeps its
            # source's time base)
            i = compare.time_mode.findData("absolute")
            if i >= 0:
                compare.time_mode.setCurrentIndex(i)
        show_with_companion(window, int(new_id), int(source_id))
    except GaitlabError as e:
        window.show_message(str(e))
    except Exception as e:  # noqa: BLE001 - a slot: report, never raise into Qt
        log.exception("could not show the resynthesis")
        window.show_message(f"the resynthesis was stored but cannot be shown: {e}")


def open_resynthesis_dialog(window, trial_id: int | None = None) -> ResynthesisDialog | None:
    """The dialog for ``trial_id`` (default: the one trial selected in the project
    browser, else the open one), shown; its result is opened in the window
    (:func:`open_result`)."""
    if window.project is None:
        window.show_message("open a project to resynthesise one of its trials")
        return None
    if trial_id is None:
        selected = window.browser.selected_trial_ids()
        if len(selected) == 1:
            trial_id = selected[0]
        elif window.trial is not None:
            trial_id = window.trial.id
        else:
            window.show_message("open (or select) a trial to resynthesise it")
            return None
    old = getattr(window, "_resynthesis_dialog", None)
    if old is not None and old.is_running:
        old.raise_()
        window.show_message("a resynthesis is running: wait for it or cancel it")
        return old
    dlg = ResynthesisDialog(window.project, int(trial_id), window)
    dlg.resynthesized.connect(lambda s, n: open_result(window, s, n))
    window._resynthesis_dialog = dlg  # noqa: SLF001 - the window waits for it on close
    dlg.show()
    return dlg
