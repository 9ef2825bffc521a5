"""The adaptation dialogs: Morphology, Erect percentile, Step length and Velocity.

One dialog class, :class:`AdaptationDialog`, parameterised by the fields it shows
(:data:`DIALOGS`); every field is a parameter of the core's dataclasses
(:class:`~gaitlab.adaptation.parameters.RetargetParameters`,
:class:`~gaitlab.adaptation.parameters.InterpolationParameters`), its range read from
:data:`~gaitlab.adaptation.parameters.RANGES`.  The values are validated by those
dataclasses themselves: an invalid value shows the core's
:class:`~gaitlab.errors.ParameterError` message under the fields and disables OK.

The preview: when the dialog opens, the trial's motion is analysed once in the
background (:func:`gaitlab.adaptation.derive.motion_of_trial`, ~0.2 s); whenever the
parameters change (debounced) the core's :func:`~gaitlab.adaptation.derive.adapt` runs
on it in the background (0.002-0.5 s: a retargeting or an interpolation with its feet
re-planted), and a sagittal stick figure of the adapted skeleton is drawn over the
original at the chosen frame, with a table of numbers (stature, leg length, ratios,
mass, dofs, speed, stride, cadence) for both.  On OK the dialog emits
:attr:`AdaptationDialog.requested` with an :class:`AdaptationRequest`; the main window
hands it to :class:`~gaitlab_ui.adaptation_runner.AdaptationRunner`, which creates and
analyses the derived trial in the background.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtWidgets import (
    QCheckBox,
    QComboBox,
    QDialog,
    QDialogButtonBox,
    QFormLayout,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QLineEdit,
    QSlider,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from gaitlab.adaptation.parameters import (
    MASS_RULES,
    PLANT_MODES,
    RANGES,
    InterpolationParameters,
    RetargetParameters,
)
from gaitlab.database.project import Project, TrialRecord
from gaitlab.errors import ParameterError

from .workers import JobWorker

__all__ = [
    "Field",
    "FIELDS",
    "DIALOGS",
    "AdaptationRequest",
    "AdaptationDialog",
    "parameters_from",
    "motion_numbers",
    "stick_figure",
    "NUMBER_ROWS",
    "finish_worker",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Field:
    """One parameter field of a dialog.

    key: the parameter's name in the core's dataclass; group: ``retarget`` or
    ``interpolate`` (``both`` for ``plant``); optional: an empty entry means "keep the
    character's own" (None); choices: (text, value) pairs for a combo box (else a number
    typed in a line edit); default: the entry the dialog opens with.
    """

    key: str
    label: str
    group: str
    optional: bool = False
    choices: tuple[tuple[str, Any], ...] = ()
    default: str = ""
    unit: str = ""
    tip: str = ""

    @property
    def range_text(self) -> str:
        if self.key not in RANGES:
            return ""
        lo, hi = RANGES[self.key]
        return f"{lo:g} – {hi:g}" + (f" {self.unit}" if self.unit else "")


_MASS_RULE_TEXT = {"tables": "tables (mass ∝ stature²)", "keep": "keep the character's",
                   "cube": "same density (mass ∝ stature³)"}
_PLANT_TEXT = {"lock": "lock (no drift while flat)", "preserve": "preserve the foot path"}

FIELDS: dict[str, Field] = {f.key: f for f in (
    Field("scale", "Global scale", "retarget", default="1",
          tip="Every segment length times this factor"),
    Field("femur_tibia", "Femur / tibia", "retarget", optional=True,
          tip="Thigh / shank length ratio, each leg's length kept (standard 0.95); "
              "empty: the character's own"),
    Field("upper_lower", "Upper / lower body", "retarget", optional=True,
          tip="(trunk + head) / (pelvis + thigh + shank), the sum kept (adults ~0.75); "
              "empty: the character's own"),
    Field("structure", "Structure", "retarget",
          choices=(("keep", None), ("38 dofs", 38), ("26 dofs", 26)),
          tip="26: knees, ankles and elbows become pins; 38: they become balls"),
    Field("gender", "Gender (de Leva table)", "retarget",
          choices=(("the character's", None), ("male", "male"), ("female", "female"))),
    Field("mass_kg", "Mass", "retarget", optional=True, unit="kg",
          tip="The new body's mass; empty: from the mass rule"),
    Field("mass_rule", "Mass rule", "retarget",
          choices=tuple((_MASS_RULE_TEXT[r], r) for r in MASS_RULES),
          tip="How the new body's mass follows its size when no mass is given"),
    Field("step_length", "Step length factor", "interpolate", default="1",
          tip="Stride length times the factor, cadence kept"),
    Field("erect", "Erect percentile", "interpolate", default="1",
          tip="1: the rest posture; below: a bent style (0.8: crouched); above: more "
              "erect than standing"),
    Field("velocity", "Velocity factor", "interpolate", default="1",
          tip="Walking speed times the factor: the motion played faster (cadence times "
              "the factor, strides kept)"),
    Field("plant", "Stance feet", "both",
          choices=tuple((_PLANT_TEXT[m], m) for m in PLANT_MODES),
          tip="How the stance feet are re-planted by inverse kinematics"),
)}

#: kind -> (title, fields shown)
DIALOGS: dict[str, tuple[str, tuple[str, ...]]] = {
    "morphology": ("Morphology", ("scale", "femur_tibia", "upper_lower", "structure",
                                  "gender", "mass_kg", "mass_rule", "plant")),
    "erect": ("Erect percentile", ("erect", "plant")),
    "step_length": ("Step length", ("step_length", "plant")),
    "velocity": ("Velocity", ("velocity",)),
}


@dataclass(frozen=True)
class AdaptationRequest:
    """What OK asks for: a derived trial of ``trial_id`` with these parameters."""

    trial_id: int
    retargeting: RetargetParameters | None
    interpolation: InterpolationParameters | None
    name: str | None = None


def _number(f: Field, raw: Any) -> float | None:
    if isinstance(raw, int | float) and not isinstance(raw, bool):
        return float(raw)
    text = str(raw if raw is not None else "").strip().replace(",", ".")
    if not text:
        if f.optional:
            return None
        raise ParameterError(f.key, "", "a number")
    try:
        return float(text)
    except ValueError:
        raise ParameterError(f.key, text, "a number") from None


def parameters_from(kind: str, values: dict[str, Any]
                    ) -> tuple[RetargetParameters | None, InterpolationParameters | None]:
    """The core's parameters for a dialog's entries (``key -> text or choice value``).

    Entries the dialog does not show keep their neutral value.  Raises the core's
    :class:`ParameterError` for a value it refuses.
    """
    if kind not in DIALOGS:
        raise ParameterError("adaptation", kind, "one of " + ", ".join(DIALOGS))
    keys = DIALOGS[kind][1]
    kw: dict[str, dict[str, Any]] = {"retarget": {}, "interpolate": {}}
    for key in keys:
        f = FIELDS[key]
        raw = values.get(key, f.default if not f.choices else f.choices[0][1])
        v = raw if f.choices else _number(f, raw)
        groups = ("retarget", "interpolate") if f.group == "both" else (f.group,)
        for g in groups:
            if v is not None or f.optional:
                kw[g][key] = v
    shown = {FIELDS[k].group for k in keys}
    retargeting = RetargetParameters(**kw["retarget"]) if "retarget" in shown else None
    interpolation = (InterpolationParameters(**kw["interpolate"])
                     if "interpolate" in shown else None)
    return retargeting, interpolation


# --------------------------------------------------------------------------- numbers
#: The preview table's rows: key, what the user reads, format.
NUMBER_ROWS = (
    ("stature_m", "Stature (m)", "{:.3f}"),
    ("leg_m", "Leg length, hip–ankle (m)", "{:.3f}"),
    ("femur_tibia", "Femur / tibia", "{:.3f}"),
    ("upper_lower", "Upper / lower body", "{:.3f}"),
    ("mass_kg", "Mass (kg)", "{:.1f}"),
    ("structure", "Structure (dofs)", "{:.0f}"),
    ("speed_m_s", "Walking speed (m/s)", "{:.2f}"),
    ("stride_m", "Stride length (m)", "{:.2f}"),
    ("cadence", "Cadence (steps/min)", "{:.0f}"),
    ("duration_s", "Duration (s)", "{:.2f}"),
)


def motion_numbers(motion) -> dict[str, float | None]:
    """The numbers the preview compares, from a :class:`~gaitlab.adaptation.Motion`.

    Lengths between joint centres (m, :func:`~gaitlab.adaptation.retargeting.body_lengths`),
    the body's stature and mass, the walking speed relative to the ground (m/s: the
    pelvis's mean forward velocity less the ground's), the gait cycle from the right
    foot's strikes (the support the core detects) and the stride it covers at that speed.
    """
    from gaitlab.adaptation.retargeting import body_lengths

    lengths = body_lengths(motion.skeleton)
    thigh = 0.5 * (lengths["thigh_r"] + lengths["thigh_l"])
    shank = 0.5 * (lengths["shank_r"] + lengths["shank_l"])
    t = np.asarray(motion.time, float)
    x = motion.q[:, motion.column("root.tx")]
    span = float(t[-1] - t[0]) if t.size > 1 else 0.0
    speed = ((float(x[-1] - x[0]) / span - float(motion.ground_velocity[0]))
             if span > 0 else None)
    cycle = None
    try:
        strikes = [e.time_s for e in motion.support.events()
                   if e.side == "right" and e.kind == "strike"]
        if len(strikes) >= 2:
            cycle = float(np.mean(np.diff(strikes)))
    except Exception:  # noqa: BLE001 - a preview number, not worth failing the preview
        log.debug("no support for the preview", exc_info=True)
    return {
        "stature_m": float(motion.body.subject.stature_m),
        "leg_m": thigh + shank,
        "femur_tibia": thigh / shank if shank > 0 else None,
        "upper_lower": (lengths["upper"] / lengths["lower"] if lengths["lower"] > 0
                        else None),
        "mass_kg": float(motion.mass_kg),
        "structure": float(motion.structure),
        "speed_m_s": speed,
        "stride_m": abs(speed) * cycle if speed is not None and cycle else None,
        "cadence": 120.0 / cycle if cycle else None,
        "duration_s": float(motion.n_frames / motion.rate_hz),
    }


_LEAF_POINTS = {"foot_r": ("heel", "toe_r"), "foot_l": ("heel", "toe_l"),
                "head": ("head_top",), "hand_r": ("hand_end_r",), "hand_l": ("hand_end_l",)}


def stick_figure(motion, frame: int) -> tuple[np.ndarray, np.ndarray]:
    """The skeleton at ``frame`` seen from the side: x (forward) and z (up), m, as
    pairs of points (one bone per pair: each joint centre to its parent's, and the
    feet's, head's and hands' end points) -- one forward kinematics of one frame."""
    frame = int(np.clip(frame, 0, motion.n_frames - 1))
    skel = motion.skeleton
    rots, origins = skel.forward_kinematics(motion.q[frame:frame + 1])
    pts: list[np.ndarray] = []
    for j in skel.joints:
        if j.parent is not None and j.parent in origins and j.child in origins:
            pts += [origins[j.parent][0], origins[j.child][0]]
    for seg, names in _LEAF_POINTS.items():
        own = skel.end_points.get(seg, {})
        if seg not in origins:
            continue
        ends = [origins[seg][0] + rots[seg][0] @ np.asarray(own[n], float)
                for n in names if n in own and np.isfinite(own[n]).all()]
        chain = [origins[seg][0], *ends, origins[seg][0]] if len(ends) > 1 else \
            [origins[seg][0], *ends]
        for a, b in zip(chain[:-1], chain[1:], strict=True):
            pts += [a, b]
    arr = np.asarray(pts, float).reshape(-1, 3)
    return arr[:, 0], arr[:, 2]


# --------------------------------------------------------------------------- the dialog
def finish_worker(worker: JobWorker, timeout_ms: int = 30_000) -> bool:
    """Cancel ``worker`` and let it end: its thread quits when its last signal reaches
    the GUI thread, so the events are processed meanwhile (a bare ``wait`` would block
    on a thread that only the GUI thread can stop).  True when it ended in time."""
    import time

    from PySide6.QtWidgets import QApplication

    worker.cancel()
    deadline = time.perf_counter() + timeout_ms / 1000
    while worker.is_running and time.perf_counter() < deadline:
        QApplication.processEvents()
        time.sleep(0.002)
    return not worker.is_running


class AdaptationDialog(QDialog):
    """Parameters of one adaptation of ``trial``, with a preview (see the module text).

    kind: a key of :data:`DIALOGS`.  The dialog analyses the trial's motion as soon as
    it is made; :attr:`preview_numbers` then holds ``(original, adapted)`` numbers
    (:func:`motion_numbers`) of the last preview.
    """

    #: an :class:`AdaptationRequest`, when the user clicks OK
    requested = Signal(object)
    #: emitted after each new preview is drawn
    preview_updated = Signal()

    def __init__(self, project: Project, trial: TrialRecord, kind: str,
                 parent: QWidget | None = None):
        super().__init__(parent)
        if kind not in DIALOGS:
            raise ParameterError("adaptation", kind, "one of " + ", ".join(DIALOGS))
        self.project, self.trial, self.kind = project, trial, kind
        title, keys = DIALOGS[kind]
        self.setWindowTitle(f"{title} — {trial.name}")
        self.resize(900, 560)
        self.original = None  # the trial's Motion, once analysed
        self.adapted = None
        self.preview_numbers: tuple[dict, dict] | None = None
        self.preview_key: tuple | None = None
        self._motion_worker: JobWorker | None = None
        self._preview_worker: JobWorker | None = None
        self._pending = False
        #: m added to the adapted figure's x (aligned at the pelvis), last drawn
        self.adapted_shift = 0.0

        # fields
        self.editors: dict[str, QLineEdit | QComboBox] = {}
        form = QFormLayout()
        for key in keys:
            f = FIELDS[key]
            if f.choices:
                w = QComboBox(self)
                for text, value in f.choices:
                    w.addItem(text, value)
                w.currentIndexChanged.connect(self._on_changed)
            else:
                w = QLineEdit(f.default, self)
                hint = f.range_text + (", empty: keep" if f.optional else "")
                w.setPlaceholderText("keep (the character's own)" if f.optional else "")
                w.setToolTip(f"{f.tip} ({hint})" if f.tip else hint)
                w.textChanged.connect(self._on_changed)
            if f.choices and f.tip:
                w.setToolTip(f.tip)
            w.setObjectName(key)
            self.editors[key] = w
            label = f.label + (f" ({f.range_text})" if f.range_text else "")
            form.addRow(label, w)
        self.name_edit = QLineEdit(self)
        self.name_edit.setPlaceholderText(f"{trial.name}-… (automatic)")
        form.addRow("New trial's name", self.name_edit)
        self.error = QLabel("", self)
        self.error.setWordWrap(True)
        self.error.setStyleSheet("color:#c0392b")
        self.status = QLabel("analysing the trial's motion for the preview…", self)
        self.status.setWordWrap(True)
        self.status.setStyleSheet("color:#566573")
        self.buttons = QDialogButtonBox(QDialogButtonBox.StandardButton.Ok
                                        | QDialogButtonBox.StandardButton.Cancel, self)
        self.ok_button = self.buttons.button(QDialogButtonBox.StandardButton.Ok)
        self.ok_button.setText("Create trial")
        self.buttons.accepted.connect(self._on_ok)
        self.buttons.rejected.connect(self.reject)
        left = QVBoxLayout()
        left.addLayout(form)
        left.addWidget(self.error)
        left.addStretch(1)
        left.addWidget(self.status)
        left.addWidget(self.buttons)

        # preview: the stick figures, the frame slider, the numbers
        self.plot = pg.PlotWidget(background="w")
        self.plot.setAspectLocked(True)
        self.plot.showGrid(x=True, y=True, alpha=0.2)
        self.plot.setLabel("bottom", "forward (m)")
        self.plot.setLabel("left", "up (m)")
        self.plot.setMinimumSize(300, 260)
        self.original_item = pg.PlotDataItem(connect="pairs",
                                             pen=pg.mkPen("#7f8c8d", width=2,
                                                          style=Qt.PenStyle.DashLine))
        self.adapted_item = pg.PlotDataItem(connect="pairs", pen=pg.mkPen("#1f6fb4", width=3))
        self.ground_item = pg.InfiniteLine(0.0, angle=0, pen=pg.mkPen("#566573", width=1))
        self.plot.addItem(self.ground_item)
        self.plot.addItem(self.original_item)
        self.plot.addItem(self.adapted_item)
        self.frame_slider = QSlider(Qt.Orientation.Horizontal, self)
        self.frame_slider.setEnabled(False)
        self.frame_slider.valueChanged.connect(self._draw)
        self.frame_label = QLabel("", self)
        self.align_box = QCheckBox("Align at the pelvis", self)
        self.align_box.setToolTip(
            "Draw the adapted figure where the original's pelvis is (off: both where "
            "they are in the lab: a longer stride or a scaled root path shows)")
        self.align_box.setChecked(kind in ("morphology", "erect"))
        self.align_box.toggled.connect(self._draw)
        self.table = QTableWidget(len(NUMBER_ROWS), 3, self)
        self.table.setHorizontalHeaderLabels(["", "Original", "Adapted"])
        self.table.verticalHeader().setVisible(False)
        self.table.setEditTriggers(QTableWidget.EditTrigger.NoEditTriggers)
        self.table.horizontalHeader().setSectionResizeMode(
            0, QHeaderView.ResizeMode.Stretch)
        self.table.verticalHeader().setDefaultSectionSize(20)
        for i, (_k, text, _f) in enumerate(NUMBER_ROWS):
            self.table.setItem(i, 0, QTableWidgetItem(text))
        right = QVBoxLayout()
        caption = QLabel("<span style='color:#7f8c8d'>- - original</span>  "
                         "<span style='color:#1f6fb4'>— adapted</span>, seen from the "
                         "side", self)
        right.addWidget(caption)
        right.addWidget(self.plot, 3)
        row = QHBoxLayout()
        row.addWidget(QLabel("Frame", self))
        row.addWidget(self.frame_slider, 1)
        row.addWidget(self.frame_label)
        row.addWidget(self.align_box)
        right.addLayout(row)
        right.addWidget(self.table, 2)
        top = QHBoxLayout(self)
        top.addLayout(left, 2)
        top.addLayout(right, 3)

        self._debounce = QTimer(self)
        self._debounce.setSingleShot(True)
        self._debounce.setInterval(150)
        self._debounce.timeout.connect(self._start_preview)
        self._validate()
        self._start_motion()

    # ------------------------------------------------------------------ entries

    def values(self) -> dict[str, Any]:
        """The entries: text of the number fields, data of the choices."""
        out: dict[str, Any] = {}
        for key, w in self.editors.items():
            out[key] = w.currentData() if isinstance(w, QComboBox) else w.text()
        return out

    def set_value(self, key: str, value: Any) -> None:
        """Set one entry (a number's text, or a choice's value)."""
        w = self.editors[key]
        if isinstance(w, QComboBox):
            i = w.findData(value)
            if i < 0:
                raise ParameterError(key, value, "one of the listed choices")
            w.setCurrentIndex(i)
        else:
            w.setText(str(value))

    def parameters(self):
        """``(retargeting, interpolation)`` for the entries (ParameterError if invalid)."""
        return parameters_from(self.kind, self.values())

    def request(self) -> AdaptationRequest:
        r, i = self.parameters()
        name = self.name_edit.text().strip() or None
        return AdaptationRequest(self.trial.id, r, i, name)

    def _validate(self):
        """Show the core's message for invalid entries; OK only for a real change."""
        try:
            r, i = self.parameters()
        except ParameterError as e:
            self.error.setText(str(e))
            self.ok_button.setEnabled(False)
            return None
        neutral = all(p is None or p.is_neutral for p in (r, i))
        self.error.setText("these values change nothing: the new trial would be the "
                           "same motion" if neutral else "")
        self.ok_button.setEnabled(not neutral)
        return r, i

    def _on_changed(self, *_args) -> None:
        try:
            if self._validate() is not None:
                self._debounce.start()
        except Exception as e:  # noqa: BLE001 - a slot: report, never raise into Qt
            log.exception("adaptation dialog")
            self.error.setText(f"{type(e).__name__}: {e}")

    def _on_ok(self) -> None:
        try:
            req = self.request()
        except ParameterError as e:
            self.error.setText(str(e))
            self.ok_button.setEnabled(False)
            return
        except Exception as e:  # noqa: BLE001 - a slot: report, never raise into Qt
            self.error.setText(f"{type(e).__name__}: {e}")
            return
        self.stop_workers()
        self.requested.emit(req)
        self.accept()

    # ------------------------------------------------------------------ background

    def _start_motion(self) -> None:
        project, trial = self.project, self.trial

        def job():
            from gaitlab.adaptation.derive import motion_of_trial
            from gaitlab.jobs import Progress

            yield Progress(0.0, "analysing the trial's motion")
            return motion_of_trial(project, trial)

        w = JobWorker(job, self)
        w.finished.connect(self._on_motion)
        w.failed.connect(lambda msg: self.status.setText(f"no preview: {msg}"))
        w.done.connect(lambda: setattr(self, "_motion_worker", None))
        self._motion_worker = w
        w.start()

    def _on_motion(self, motion) -> None:
        try:
            self.original = motion
            self.frame_slider.blockSignals(True)
            self.frame_slider.setRange(0, motion.n_frames - 1)
            self.frame_slider.setValue(motion.n_frames // 2)
            self.frame_slider.blockSignals(False)
            self.frame_slider.setEnabled(True)
            self.ground_item.setValue(float(motion.ground_z))
            self._start_preview()
        except Exception as e:  # noqa: BLE001 - a slot: report, never raise into Qt
            log.exception("preview")
            self.status.setText(f"no preview: {type(e).__name__}: {e}")

    def _start_preview(self) -> None:
        if self.original is None:
            return
        if self._preview_worker is not None:
            self._pending = True  # the latest entries are previewed when it ends
            return
        try:
            r, i = self.parameters()
        except ParameterError:
            return
        key = (r, i)
        original = self.original

        def job():
            from gaitlab.adaptation.derive import adapt
            from gaitlab.jobs import Progress

            yield Progress(0.0, "adapting")
            adapted = adapt(original, retargeting=r, interpolation=i)
            return key, adapted, motion_numbers(original), motion_numbers(adapted)

        self.status.setText("previewing…")
        w = JobWorker(job, self)
        w.finished.connect(self._on_preview)
        w.failed.connect(lambda msg: self.status.setText(f"no preview: {msg}"))
        w.done.connect(self._preview_done)
        self._preview_worker = w
        w.start()

    def _preview_done(self) -> None:
        self._preview_worker = None
        if self._pending:
            self._pending = False
            self._start_preview()

    def _on_preview(self, result) -> None:
        try:
            key, adapted, before, after = result
            self.adapted, self.preview_key = adapted, key
            self.preview_numbers = (before, after)
            for i, (k, _text, f) in enumerate(NUMBER_ROWS):
                for j, nums in ((1, before), (2, after)):
                    v = nums.get(k)
                    it = QTableWidgetItem("–" if v is None else f.format(v))
                    it.setTextAlignment(Qt.AlignmentFlag.AlignRight
                                        | Qt.AlignmentFlag.AlignVCenter)
                    if j == 2 and v is not None and before.get(k) is not None \
                            and f.format(v) != f.format(before[k]):
                        font = it.font()
                        font.setBold(True)
                        it.setFont(font)
                    self.table.setItem(i, j, it)
            self._draw()
            self.status.setText(f"preview: {adapted.n_frames} frames "
                                f"({len(adapted.notes)} note(s), hover to read)")
            self.status.setToolTip("\n".join(adapted.notes[-8:]))
            self.preview_updated.emit()
        except Exception as e:  # noqa: BLE001 - a slot: report, never raise into Qt
            log.exception("preview")
            self.status.setText(f"no preview: {type(e).__name__}: {e}")

    def adapted_frame(self, frame: int) -> int:
        """The adapted motion's frame at the same fraction of the trial (its timing may
        differ: velocity)."""
        if self.original is None or self.adapted is None:
            return frame
        n0, n1 = self.original.n_frames, self.adapted.n_frames
        return int(round(frame * (n1 - 1) / max(n0 - 1, 1)))

    def _draw(self, *_args) -> None:
        try:
            if self.original is None:
                return
            frame = self.frame_slider.value()
            self.original_item.setData(*stick_figure(self.original, frame))
            if self.adapted is not None:
                k = self.adapted_frame(frame)
                x, z = stick_figure(self.adapted, k)
                self.adapted_shift = 0.0
                if self.align_box.isChecked():
                    ix = self.original.column("root.tx")
                    self.adapted_shift = float(self.original.q[frame, ix]
                                               - self.adapted.q[k, ix])
                self.adapted_item.setData(x + self.adapted_shift, z)
            self.frame_label.setText(f"{frame} ({self.original.time[frame]:.2f} s)")
        except Exception as e:  # noqa: BLE001 - a slot: report, never raise into Qt
            log.exception("preview drawing")
            self.status.setText(f"preview not drawn: {type(e).__name__}: {e}")

    def stop_workers(self) -> None:
        """Cancel the preview's background work and wait for it (before closing)."""
        self._debounce.stop()
        self._pending = False
        for w in (self._motion_worker, self._preview_worker):
            if w is not None:
                finish_worker(w)

    def wait_for_preview(self, timeout_ms: int = 20_000) -> bool:
        """Process events until no preview work is left (True) or the time is up."""
        import time

        from PySide6.QtWidgets import QApplication

        deadline = time.perf_counter() + timeout_ms / 1000
        while time.perf_counter() < deadline:
            QApplication.processEvents()
            if self.original is not None and self._preview_worker is None \
                    and not self._pending and not self._debounce.isActive():
                return True
            time.sleep(0.005)
        return False

    def done(self, result: int) -> None:  # noqa: D102 - QDialog's accept/reject end here
        try:
            self.stop_workers()
        except Exception:  # noqa: BLE001
            log.exception("stopping the preview")
        super().done(result)
