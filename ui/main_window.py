"""The main window: project browser, 3D view, plots and playback on one time cursor.

Layout: the project browser and the open trial's description on the left (a dock, with
the analysis panel as a second tab), the 3D view and the plots side by side in the
centre's "Trial" tab, the compare view in its "Compare" tab, the playback bar below.
Window geometry, dock layout, splitter positions and view options are remembered
(:class:`~gaitlab_ui.settings.AppSettings`), as are the recent projects; the window
opens on the last project, or on the sample project the first time.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from PySide6.QtCore import QByteArray, Qt, QTimer
from PySide6.QtGui import (
    QAction,
    QActionGroup,
    QCloseEvent,
    QDragEnterEvent,
    QDropEvent,
    QKeySequence,
)
from PySide6.QtWidgets import (
    QApplication,
    QDockWidget,
    QFileDialog,
    QLabel,
    QMainWindow,
    QMessageBox,
    QSplitter,
    QTabWidget,
    QVBoxLayout,
    QWidget,
)

from gaitlab import __version__
from gaitlab.capture.model import Capture
from gaitlab.database.project import DB_NAME, AnalysisRecord, Project, TrialRecord
from gaitlab.errors import GaitlabError, ParameterError, ProjectError
from gaitlab.io import SUPPORTED_SUFFIXES

from .analysis_overlay import AnalysisOverlay, overlay_from_results
from .analysis_panel import AnalysisPanel
from .compare_view import CompareView
from .import_dialog import ImportDialog
from .playback import PlaybackBar
from .plots import PlotPanel
from .project_browser import ProjectBrowser, trial_mass_kg
from .scene_view import CAMERA_PRESETS, SceneView
from .settings import AppSettings
from .slots import reported
from .stored_analysis import describe, kinematics_settings, latest_complete, load_stored_analysis
from .time_cursor import TimeCursor
from .trial_info import TrialInfoPanel
from .trial_view import TrialView

__all__ = ["MainWindow", "OverlayProvider", "default_overlay_provider", "find_sample_project"]

log = logging.getLogger(__name__)

#: Builds the analysis overlay of a trial from the project (or None when it has none):
#: the hook through which stored analysis results reach the views.
OverlayProvider = Callable[[Project, TrialRecord, Capture], AnalysisOverlay | None]

_REPO = Path(__file__).resolve().parents[1]


def default_overlay_provider(project: Project, rec: TrialRecord,
                             capture: Capture) -> AnalysisOverlay | None:
    """The overlay of the latest complete analysis stored for ``rec``: its curves, the
    support it detected, its estimated GRF and its statistics tables, read from the
    stored result files (:func:`~gaitlab_ui.stored_analysis.load_stored_analysis`).

    The skeleton is not stored: the main window rebuilds it in the background with the
    core's kinematics and the analysis' own settings.
    """
    rec_a = latest_complete(project.analyses(rec.id))
    if rec_a is None:
        return None
    return load_stored_analysis(rec_a, capture.lab_frame)


def find_sample_project(root: Path | None = None) -> Path | None:
    """The sample project gaitlab generates in ``sample_data/`` (None if not made yet)."""
    root = root if root is not None else _REPO / "sample_data"
    if (root / DB_NAME).is_file():
        return root
    if root.is_dir():
        for sub in sorted(p for p in root.iterdir() if p.is_dir()):
            if (sub / DB_NAME).is_file():
                return sub
    return None


class MainWindow(QMainWindow):
    """gaitlab's main window.

    settings: where to remember things (tests pass their own).  restore: apply the
    remembered geometry and layout.  overlay_provider: see :data:`OverlayProvider`.
    """

    def __init__(
        self,
        settings: AppSettings | None = None,
        *,
        restore: bool = True,
        overlay_provider: OverlayProvider | None = default_overlay_provider,
    ):
        super().__init__()
        self.settings = settings if settings is not None else AppSettings()
        self.overlay_provider = overlay_provider
        self.project: Project | None = None
        self.trial: TrialRecord | None = None
        self.view: TrialView | None = None
        #: milliseconds the last :meth:`open_trial` took (load, prepare, draw)
        self.last_open_ms: float | None = None
        self._import_dialog: ImportDialog | None = None

        self.setWindowTitle("gaitlab")
        self.setAcceptDrops(True)
        self.cursor = TimeCursor(self)

        self.scene = SceneView(self.cursor, self)
        self.plots = PlotPanel(self.cursor, self)
        self.playback = PlaybackBar(self.cursor, self)
        self.splitter = QSplitter(Qt.Orientation.Horizontal, self)
        self.splitter.addWidget(self.scene)
        self.splitter.addWidget(self.plots)
        self.splitter.setStretchFactor(0, 3)
        self.splitter.setStretchFactor(1, 2)
        self.splitter.setChildrenCollapsible(False)
        self.compare = CompareView(self)
        self.tabs = QTabWidget(self)
        self.tabs.setDocumentMode(True)
        self.tabs.addTab(self.splitter, "Trial")
        self.tabs.addTab(self.compare, "Compare")
        central = QWidget(self)
        col = QVBoxLayout(central)
        col.setContentsMargins(0, 0, 0, 0)
        col.setSpacing(0)
        col.addWidget(self.tabs, 1)
        col.addWidget(self.playback)
        self.setCentralWidget(central)

        self.browser = ProjectBrowser(self)
        self.info = TrialInfoPanel(self)
        self.left = QSplitter(Qt.Orientation.Vertical, self)
        self.left.addWidget(self.browser)
        self.left.addWidget(self.info)
        self.left.setStretchFactor(0, 3)
        self.left.setStretchFactor(1, 1)
        self.project_dock = QDockWidget("Project", self)
        self.project_dock.setObjectName("project_dock")
        self.project_dock.setWidget(self.left)
        self.project_dock.setFeatures(QDockWidget.DockWidgetFeature.DockWidgetMovable
                                      | QDockWidget.DockWidgetFeature.DockWidgetFloatable
                                      | QDockWidget.DockWidgetFeature.DockWidgetClosable)
        self.addDockWidget(Qt.DockWidgetArea.LeftDockWidgetArea, self.project_dock)
        self.analysis = AnalysisPanel(self)
        self.analysis_dock = QDockWidget("Analysis", self)
        self.analysis_dock.setObjectName("analysis_dock")
        self.analysis_dock.setWidget(self.analysis)
        self.analysis_dock.setFeatures(self.project_dock.features())
        self.addDockWidget(Qt.DockWidgetArea.LeftDockWidgetArea, self.analysis_dock)
        self.tabifyDockWidget(self.project_dock, self.analysis_dock)
        self.project_dock.raise_()
        self.analysis.analysis_finished.connect(self._on_analysis_finished)
        self.analysis.message.connect(self.show_message)
        self.compare.message.connect(self.show_message)
        from .companion import follow_comparisons

        follow_comparisons(self)  # two trials compared: both skeletons in the 3D view
        self._skeleton_worker = None

        self.browser.trial_activated.connect(self._on_trial_activated)
        self.browser.message.connect(self.show_message)
        self.browser.project_changed.connect(self._update_project_label)
        self.browser.export_requested.connect(self._export_trial)
        self.browser.analyse_requested.connect(self._analyse_requested)
        self.browser.compare_requested.connect(self.compare_trials)
        self._add_adapt_to_browser_menu()

        self.project_label = QLabel(self)
        self.statusBar().addPermanentWidget(self.project_label)
        self._shortcuts = self.playback.install_shortcuts(self)
        self._build_menus()
        self.resize(1600, 1000)
        self.resizeDocks([self.project_dock], [440], Qt.Orientation.Horizontal)
        self.left.setSizes([620, 260])
        self.splitter.setSizes([860, 640])
        if restore:
            self._restore_layout()
        self._update_project_label()

    # ------------------------------------------------------------------ menus

    def _build_menus(self) -> None:
        mb = self.menuBar()
        file = mb.addMenu("&File")

        def act(menu, text, slot, shortcut=None, tip=None) -> QAction:
            a = menu.addAction(text)
            a.triggered.connect(slot)
            if shortcut is not None:
                a.setShortcut(shortcut)
            if tip:
                a.setStatusTip(tip)
            return a

        act(file, "&New Project…", self._new_project_dialog, QKeySequence.StandardKey.New,
            "Create a project in a new folder")
        act(file, "&Open Project…", self._open_project_dialog, QKeySequence.StandardKey.Open)
        self.recent_menu = file.addMenu("Open &Recent")
        self.recent_menu.aboutToShow.connect(self._fill_recent_menu)
        act(file, "&Close Project", self.close_project)
        file.addSeparator()
        self.import_action = act(file, "&Import Files…", self._import_dialog_open, "Ctrl+I",
                                 "Import capture files (C3D, TRC, MOT) into the project")
        self.import_action.setIconText("Import…")
        export = file.addMenu("&Export")
        self.export_actions = [
            act(export, "Plots as PNG…", lambda: self._export_plots("png")),
            act(export, "Plots as SVG…", lambda: self._export_plots("svg")),
            act(export, "Curves as CSV…", lambda: self._export_plots("csv")),
        ]
        act(export, "3D view as PNG…", self._export_scene)
        act(export, "Window as PNG…", self._export_window)
        file.addSeparator()
        act(file, "&Quit", self.close, QKeySequence.StandardKey.Quit)

        view = mb.addMenu("&View")
        camera = view.addMenu("&Camera")
        group = QActionGroup(self)
        self.camera_actions: dict[str, QAction] = {}
        for i, name in enumerate(CAMERA_PRESETS):
            a = camera.addAction(name.capitalize())
            a.setCheckable(True)
            a.setShortcut(f"Ctrl+{i + 1}")
            a.triggered.connect(lambda _=False, n=name: self.set_camera_preset(n))
            group.addAction(a)
            self.camera_actions[name] = a
        self.camera_actions[self.scene.camera_preset].setChecked(True)
        self.labels_action = view.addAction("Marker &labels")
        self.labels_action.setIconText("Labels")
        self.labels_action.setCheckable(True)
        self.labels_action.setShortcut("L")
        self.labels_action.toggled.connect(self.scene.set_labels_visible)
        self.trails_action = view.addAction("Marker &trails")
        self.trails_action.setIconText("Trails")
        self.trails_action.setCheckable(True)
        self.trails_action.setShortcut("T")
        self.trails_action.toggled.connect(self.scene.set_trails_visible)
        view.addSeparator()
        view.addAction(self.project_dock.toggleViewAction())
        view.addAction(self.analysis_dock.toggleViewAction())

        analysis = mb.addMenu("&Analysis")
        self.analyse_action = act(
            analysis, "&Analyse this trial",
            lambda: self._analyse_requested([self.trial.id] if self.trial else []), "Ctrl+R",
            "Run gaitlab's analysis of the open trial with the panel's settings and store it")
        self.compare_action = act(
            analysis, "&Compare selected trials",
            lambda: self.compare_trials(self.browser.selected_trial_ids()), "Ctrl+M",
            "Overlay the selected trials' normalised GRF and torques, with statistics")
        analysis.addSeparator()
        self.kinematics_action = act(
            analysis, "Run &kinematics on this trial", self.run_kinematics, "Ctrl+K",
            "Reconstruct the skeleton and joint angles of the open trial (in the background)")
        self.clear_overlay_action = act(analysis, "&Hide analysis results",
                                        lambda: self.set_overlay(None))

        adapt = mb.addMenu("A&dapt")
        self.adapt_menu = adapt
        self.adapt_actions: dict[str, QAction] = {}
        for kind, text, tip in (
                ("morphology", "&Morphology…", "Retarget the trial onto another body: "
                 "scale, femur/tibia, upper/lower, structure, gender, mass"),
                ("erect", "&Erect percentile…", "Walk the trial in a bent or more erect "
                 "style"),
                ("step_length", "&Step length…", "Longer or shorter strides, cadence kept"),
                ("velocity", "&Velocity…", "Walk the trial faster or slower")):
            self.adapt_actions[kind] = act(
                adapt, text, lambda _=False, k=kind: self.adaptation_dialog(k), None,
                tip + "; the derived trial is analysed and compared with its parent")
        adapt.addSeparator()
        self.study_action = act(adapt, "S&tudy…", lambda: self.study_dialog(), None,
                                "Sweep one adaptation parameter over the trial and measure "
                                "its influence on the GRF and the validity")
        adapt.aboutToShow.connect(self._update_adapt_actions)
        sm = self.browser.tree.selectionModel()
        if sm is not None:  # the actions follow the browser's selection
            sm.selectionChanged.connect(lambda *_: self._update_adapt_actions())
        self._adaptation_dialog = None
        self._adaptation_runner = None
        self._study_dialog = None
        self._update_adapt_actions()

        synthesis = mb.addMenu("&Synthesis")
        self.resynthesize_action = act(
            synthesis, "&Resynthesize…", lambda: self.resynthesize_dialog(), None,
            "Walk the open trial again by forward dynamics (MuJoCo), as its own or "
            "another character; the result opens beside it")

        helpm = mb.addMenu("&Help")
        act(helpm, "&About gaitlab", self._about)
        self._build_toolbar()

    def _build_toolbar(self) -> None:
        tb = self.addToolBar("View")
        tb.setObjectName("view_toolbar")
        tb.setMovable(False)
        tb.setToolButtonStyle(Qt.ToolButtonStyle.ToolButtonTextOnly)
        tb.addAction(self.import_action)
        tb.addSeparator()
        tb.addWidget(QLabel(" Camera: ", self))
        for a in self.camera_actions.values():
            tb.addAction(a)
        tb.addSeparator()
        tb.addAction(self.labels_action)
        tb.addAction(self.trails_action)
        tb.addSeparator()
        tb.addWidget(QLabel(" Export: ", self))
        for a, text in zip(self.export_actions, ("PNG", "SVG", "CSV"), strict=True):
            b = tb.addAction(text)
            b.setToolTip(a.text().rstrip("…"))
            b.triggered.connect(a.trigger)
        self.view_toolbar = tb

    def _fill_recent_menu(self) -> None:
        self.recent_menu.clear()
        recent = self.settings.recent_projects
        if not recent:
            a = self.recent_menu.addAction("(none)")
            a.setEnabled(False)
        for p in recent:
            a = self.recent_menu.addAction(p)
            a.triggered.connect(lambda _=False, p=p: self._open_project_reporting(p))

    def _about(self) -> None:
        QMessageBox.about(
            self, "About gaitlab",
            f"<b>gaitlab {__version__}</b><br>Dynamics-based analysis and synthesis of "
            "human locomotion (after Pronost &amp; Dumont, 2007).",
        )

    # ------------------------------------------------------------------ settings

    def _restore_layout(self) -> None:
        s = self.settings
        geo = s.value("window/geometry")
        if isinstance(geo, QByteArray | bytes) and geo:
            self.restoreGeometry(geo)
        state = s.value("window/state")
        if isinstance(state, QByteArray | bytes) and state:
            self.restoreState(state)
        for key, splitter in (("window/splitter", self.splitter), ("window/left", self.left)):
            st = s.value(key)
            if isinstance(st, QByteArray | bytes) and st:
                splitter.restoreState(st)
        preset = s.value("view/camera", "oblique")
        if preset in CAMERA_PRESETS:
            self.set_camera_preset(str(preset))
        self.labels_action.setChecked(s.value("view/labels", False, bool))
        self.trails_action.setChecked(s.value("view/trails", False, bool))
        speed = s.value("playback/speed", 1.0, float)
        try:
            self.playback.set_speed(speed)
        except ValueError:
            pass
        self.playback.loop_box.setChecked(s.value("playback/loop", True, bool))
        joints = s.value("plots/joints")
        if isinstance(joints, str):  # QSettings gives a lone string for a short list
            joints = [joints] if joints else []
        if isinstance(joints, list) and all(isinstance(j, str) for j in joints):
            self.plots.set_joints([j for j in joints if j])
        sides = s.value("plots/sides")
        if isinstance(sides, str):
            sides = [sides]
        if isinstance(sides, list) and sides:
            self.plots.set_sides(set(sides))

    def save_settings(self) -> None:
        s = self.settings
        s.set_value("window/geometry", self.saveGeometry())
        s.set_value("window/state", self.saveState())
        s.set_value("window/splitter", self.splitter.saveState())
        s.set_value("window/left", self.left.saveState())
        s.set_value("view/camera", self.scene.camera_preset)
        s.set_value("view/labels", self.labels_action.isChecked())
        s.set_value("view/trails", self.trails_action.isChecked())
        s.set_value("playback/speed", self.playback.speed)
        s.set_value("playback/loop", self.playback.loop)
        s.set_value("plots/joints", list(self.plots.joints))
        s.set_value("plots/sides", sorted(self.plots.sides))
        s.sync()

    def open_initial_project(self, sample_root: Path | None = None) -> None:
        """Open the last project, or the sample project the first time (or say why not)."""
        last = self.settings.last_project
        if last and (Path(last) / DB_NAME).is_file():
            try:
                self.open_project(last)
                return
            except GaitlabError as e:
                self.show_message(f"could not reopen {last}: {e}")
                return
        sample = find_sample_project(sample_root)
        if sample is not None:
            try:
                self.open_project(sample)
                return
            except GaitlabError as e:
                self.show_message(f"could not open the sample project: {e}")
                return
        where = sample_root if sample_root is not None else _REPO / "sample_data"
        if last:
            self.show_message(f"No project open: {last} is gone, and the sample project "
                              f"({where}) has not been generated yet")
        else:
            self.show_message(f"No project open: the sample project ({where}) has not been "
                              "generated yet. Use File ▸ New Project or Open Project.")

    # ------------------------------------------------------------------ projects

    def show_message(self, text: str, timeout_ms: int = 0) -> None:
        """One line in the status bar (kept until the next one, unless timed)."""
        self.statusBar().showMessage(text, timeout_ms)

    def _update_project_label(self) -> None:
        if self.project is None:
            self.project_label.setText("no project")
            self.setWindowTitle("gaitlab")
            return
        n = self.browser.trial_count()
        self.project_label.setText(f"{self.project.name}: {n} trial{'s' * (n != 1)}")
        title = f"{self.project.name} — gaitlab"
        if self.trial is not None:
            title = f"{self.trial.name} · {title}"
        self.setWindowTitle(title)

    def open_project(self, path: str | Path) -> Project:
        """Open the project in ``path`` (raises :class:`ProjectError`)."""
        project = Project.open(Path(path))
        self.close_project()
        self.project = project
        self.browser.set_project(project)
        self.analysis.set_project(project)
        self.compare.set_project(project)
        self.settings.add_recent_project(project.root)
        self.info.show_trial(None, None)
        self._update_project_label()
        msg = f"opened project {project.root}"
        if project.repaired:
            msg += f" (removed {len(project.repaired)} leftover(s) of an interrupted write)"
        self.show_message(msg)
        return project

    def create_project(self, path: str | Path) -> Project:
        """Make a new project in ``path`` and open it."""
        Project.create(Path(path)).close()
        return self.open_project(path)

    def close_project(self) -> None:
        self.close_trial()
        if self.project is not None:
            self.project.close()
        self.project = None
        self.browser.set_project(None)
        self.analysis.set_project(None)
        self.compare.set_project(None)
        self._update_project_label()

    def _open_project_reporting(self, path: str | Path) -> None:
        try:
            self.open_project(path)
        except GaitlabError as e:
            self.settings.remove_recent_project(path)
            QMessageBox.warning(self, "Cannot open project", str(e))

    def _open_project_dialog(self) -> None:
        path = QFileDialog.getExistingDirectory(self, "Open project folder")
        if path:
            self._open_project_reporting(path)

    def _new_project_dialog(self) -> None:
        path = QFileDialog.getExistingDirectory(
            self, "New project: choose a new or empty folder")
        if path:
            try:
                self.create_project(path)
            except GaitlabError as e:
                QMessageBox.warning(self, "Cannot create project", str(e))

    # ------------------------------------------------------------------ trials

    def _on_trial_activated(self, trial_id: int) -> None:
        with reported(self.show_message, f"cannot open trial {trial_id}"):
            self.open_trial(trial_id)

    def open_trial(self, ref: int | str) -> TrialView:
        """Open a trial of the project (by id or name) in every view.

        Loads its arrays, prepares them once (:class:`TrialView`), builds the 3D actors
        and the curves, and puts the cursor at the trial's start.  Raises
        :class:`ProjectError` when there is no such trial.
        """
        if self.project is None:
            raise ProjectError("no project is open")
        t0 = time.perf_counter()
        self.playback.pause()
        rec = self.project.trial(ref)
        capture = self.project.load_capture(rec)
        masses = {s.id: s.mass_kg for s in self.project.subjects()}
        overlay = None
        stored = latest_complete(self.project.analyses(rec.id))
        if self.overlay_provider is not None:
            try:
                overlay = self.overlay_provider(self.project, rec, capture)
            except Exception as e:  # noqa: BLE001 - a damaged result must not stop the open
                log.warning("analysis results of %s not shown: %s", rec.name, e)
                self.show_message(f"analysis results of {rec.name} not shown: {e}")
        self._cancel_skeleton()
        mass = trial_mass_kg(rec, masses)
        if mass is None and overlay is not None:
            mass = overlay.mass_kg  # the analysis' (e.g. from the plates), for the arrows
        view = TrialView.from_capture(capture, name=rec.name, trial_id=rec.id,
                                      mass_kg=mass, overlay=overlay)
        self.trial, self.view = rec, view
        self.cursor.blockSignals(True)  # the views draw once, after they have the trial
        self.cursor.set_range(view.start_s, view.end_s, view.rate_hz, view.n_frames)
        self.cursor.blockSignals(False)
        self.playback._on_range(view.start_s, view.end_s, view.rate_hz or 0.0)  # noqa: SLF001
        self.plots.set_trial(view)
        self.scene.set_trial(view)
        self.info.show_trial(rec, view)
        self.analysis.set_trial(self.project, rec,
                                stored.settings if stored is not None else None)
        self.analysis.show_tables(overlay.tables if overlay is not None else None,
                                  describe(stored) if stored is not None else "")
        self.browser.select_trials([rec.id])
        self._update_project_label()
        self.last_open_ms = (time.perf_counter() - t0) * 1000
        if stored is not None and (overlay is None or not overlay.has_skeleton):
            self._rebuild_skeleton(stored)
        note = "" if view.canonical else "; lab axes unknown, shown as in the file"
        self.show_message(f"opened {rec.name}: {view.n_frames} frames, {len(view.plates)} "
                          f"plates ({self.last_open_ms:.0f} ms){note}")
        return view

    def close_trial(self) -> None:
        self.playback.pause()
        self._cancel_skeleton()
        self.trial = self.view = None
        self.cursor.set_range(0.0, 0.0, None, 0)
        self.plots.set_trial(None)
        self.scene.set_trial(None)
        self.info.show_trial(None, None)
        self.analysis.set_trial(None, None)

    def set_time(self, t: float) -> None:
        """Move the cursor to ``t`` s (raises :class:`ParameterError` outside the trial)."""
        if self.view is not None and not (self.cursor.start_s - 1e-9 <= t
                                          <= self.cursor.end_s + 1e-9):
            raise ParameterError("time", t, f"a time within {self.cursor.start_s:.3f}.."
                                            f"{self.cursor.end_s:.3f} s")
        self.cursor.set_time(t)

    def set_camera_preset(self, name: str) -> None:
        self.scene.set_camera_preset(name)
        if name in self.camera_actions:
            self.camera_actions[name].setChecked(True)

    # ------------------------------------------------------------------ analysis

    def set_overlay(self, overlay: AnalysisOverlay | None, *, plots: bool = True) -> None:
        """Show analysis results over the open trial (None: the capture alone).

        plots: redraw the plots too (False when only the 3D results changed, e.g. the
        skeleton arrived).
        """
        if self.view is None:
            return
        rebuild = (overlay is not None and overlay.mass_kg is not None
                   and self.view.mass_kg != overlay.mass_kg
                   and self._mass_from_project() is None)
        self.view = self.view.with_overlay(overlay)
        if rebuild:  # the analysis found the body mass: the arrows scale to its weight
            from dataclasses import replace

            self.view = replace(self.view, mass_kg=overlay.mass_kg)
            self.scene.set_trial(self.view)
        else:
            self.scene.set_overlay(overlay)
        if plots or rebuild:
            self.plots.set_trial(self.view)

    def _mass_from_project(self) -> float | None:
        if self.project is None or self.trial is None:
            return None
        return trial_mass_kg(self.trial, {s.id: s.mass_kg for s in self.project.subjects()})

    def _analyse_requested(self, ids: list) -> None:
        if not ids:
            self.show_message("open a trial to analyse it")
            return
        if len(ids) != 1:
            self.show_message("analyse one trial at a time (select two or more to compare)")
            return
        with reported(self.show_message, "cannot analyse"):
            if self.trial is None or self.trial.id != ids[0]:
                self.open_trial(int(ids[0]))
            self.analyse()

    def analyse(self):
        """Show the analysis panel and analyse the open trial in the background with its
        settings (:meth:`AnalysisPanel.run`); returns the worker (or None)."""
        self.analysis_dock.show()
        self.analysis_dock.raise_()
        return self.analysis.run()

    def _on_analysis_finished(self, trial_id: int, result: object) -> None:
        """A new analysis was stored: show it now if its trial is open, refresh the tree."""
        try:
            self.browser.refresh()
            self.compare.refresh_trials()
            if self.project is None or self.trial is None or self.trial.id != trial_id \
                    or self.view is None:
                return
            record = _record_in(result) or latest_complete(self.project.analyses(trial_id))
            overlay = None
            if record is not None:
                overlay = load_stored_analysis(record, self.view.capture.lab_frame)
            kin = overlay_from_results(_kinematics_in(result))
            overlay = overlay.merged(kin) if overlay is not None else kin
            self.set_overlay(overlay)
            if record is not None and (overlay is None or not overlay.has_skeleton):
                self._rebuild_skeleton(record)
            self.analysis.show_tables(overlay.tables if overlay is not None else None,
                                      describe(record) if record is not None else "")
            self.show_message(f"analysis of {self.trial.name} stored and shown")
        except Exception as e:  # noqa: BLE001 - a slot: report, never raise into Qt
            log.exception("could not show the new analysis")
            self.show_message(f"the analysis was stored but cannot be shown: {e}")

    # the skeleton of a stored analysis: the core's kinematics, in the background

    def _rebuild_skeleton(self, record: AnalysisRecord) -> None:
        from .workers import JobWorker

        if self.view is None or self.trial is None:
            return
        capture, trial_id, project = self.view.capture, self.trial.id, self.project

        def job():
            # in the worker thread, imports included (the first costs ~0.2 s)
            from gaitlab.analysis.analyze import analyze

            return analyze(capture, kinematics_settings(record, project))

        worker = JobWorker(job, self)

        def finished(result) -> None:
            try:
                if self.view is None or self.trial is None or self.trial.id != trial_id:
                    return
                kin = overlay_from_results(result)
                ov = self.view.overlay
                # the skeleton joins the stored curves; plots change only if there were none
                self.set_overlay(ov.merged(kin) if ov is not None else kin,
                                 plots=ov is None or ov.angles is None)
            except Exception as e:  # noqa: BLE001 - a slot: report, never raise into Qt
                log.exception("could not draw the skeleton")
                self.show_message(f"skeleton not shown: {e}")

        worker.finished.connect(finished)
        worker.failed.connect(lambda msg: self.show_message(f"skeleton not shown: {msg}"))
        worker.done.connect(lambda: setattr(self, "_skeleton_worker", None)
                            if self._skeleton_worker is worker else None)
        self._skeleton_worker = worker
        worker.start()

    def _cancel_skeleton(self) -> None:
        w = self._skeleton_worker
        if w is not None and w.is_running:
            w.cancel()
        self._skeleton_worker = None

    def wait_for_background(self, timeout_ms: int = 30_000) -> bool:
        """Process events until the skeleton of the open trial is built (True) or the
        time is up (False); for scripted screenshots and tests."""
        deadline = time.perf_counter() + timeout_ms / 1000
        while self._skeleton_worker is not None and time.perf_counter() < deadline:
            QApplication.processEvents()
            time.sleep(0.005)
        QApplication.processEvents()
        return self._skeleton_worker is None

    # ------------------------------------------------------------------ compare

    def compare_trials(self, ids: list) -> None:
        """Show the compare view with the trials ``ids`` (two or more)."""
        with reported(self.show_message, "comparison failed"):
            self.compare.set_trials([int(i) for i in ids])
            self.tabs.setCurrentWidget(self.compare)

    def show_comparison(self, source_id: int, derived_id: int) -> None:
        """Open the compare view with ``source_id`` (the reference) and ``derived_id``
        (a trial made from it), re-reading the project's trials first."""
        with reported(self.show_message, "comparison failed"):
            self.browser.refresh()
            self._update_project_label()
            self.compare.refresh_trials()
            self.compare.set_trials([int(source_id), int(derived_id)],
                                    reference=int(source_id))
            self.tabs.setCurrentWidget(self.compare)

    # ------------------------------------------------------------------ adaptation

    def _adapt_trial_id(self, trial_id: int | None = None) -> int | None:
        """The trial an Adapt action works on: the given one, else the one trial
        selected in the browser, else the open one."""
        if trial_id is not None:
            return int(trial_id)
        selected = self.browser.selected_trial_ids() if self.project is not None else []
        if len(selected) == 1:
            return selected[0]
        return self.trial.id if self.trial is not None else None

    def _add_adapt_to_browser_menu(self) -> None:
        """The browser's context menu gets an Adapt submenu and Resynthesize… for one
        trial."""
        import weakref

        # weak: the browser must not keep the window alive (tests delete windows early)
        window = weakref.ref(self)
        base = type(self.browser).build_menu

        def build_menu(ids: list[int]):
            self = window()
            menu = base(self.browser, ids)
            menu.addSeparator()
            sub = menu.addMenu("Adapt")
            sub.setEnabled(len(ids) == 1)
            for kind, text in (("morphology", "Morphology…"),
                               ("erect", "Erect percentile…"),
                               ("step_length", "Step length…"), ("velocity", "Velocity…")):
                sub.addAction(text).triggered.connect(
                    lambda _=False, k=kind: self.adaptation_dialog(k, ids[0]))
            sub.addSeparator()
            sub.addAction("Study…").triggered.connect(lambda: self.study_dialog(ids[0]))
            resyn = menu.addAction("Resynthesize…")
            resyn.setEnabled(len(ids) == 1)
            resyn.triggered.connect(lambda: self.resynthesize_dialog(ids[0]))
            return menu

        self.browser.build_menu = build_menu

    def _update_adapt_actions(self) -> None:
        on = self.project is not None and self._adapt_trial_id() is not None
        for a in (*self.adapt_actions.values(), self.study_action):
            a.setEnabled(on)

    def adaptation_dialog(self, kind: str, trial_id: int | None = None):
        """Open the adaptation dialog ``kind`` (``morphology``, ``erect``,
        ``step_length``, ``velocity``) for a trial (default: the selected or open one);
        returns it, or None with a message."""
        from .adaptation_dialogs import AdaptationDialog

        with reported(self.show_message, "cannot adapt"):
            tid = self._adapt_trial_id(trial_id)
            if self.project is None or tid is None:
                self.show_message("select or open a trial to adapt it")
                return None
            if self._adaptation_runner is not None and self._adaptation_runner.is_running:
                self.show_message("an adapted trial is being created; wait for it")
                return None
            old = self._adaptation_dialog
            if old is not None:
                old.close()
            dlg = AdaptationDialog(self.project, self.project.trial(tid), kind, self)
            dlg.requested.connect(self._on_adaptation_requested)
            dlg.finished.connect(dlg.deleteLater)
            dlg.destroyed.connect(lambda: setattr(self, "_adaptation_dialog", None))
            self._adaptation_dialog = dlg
            dlg.open()
            return dlg
        return None

    def _on_adaptation_requested(self, request) -> None:
        """OK in an adaptation dialog: create and analyse the trial in the background."""
        from .adaptation_runner import AdaptationRunner

        try:
            if self.project is None:
                return
            old = self._adaptation_runner
            if old is not None and not old.is_running:  # its dialog goes with it
                old.dialog.deleteLater()
                old.deleteLater()
            runner = AdaptationRunner(self.project, request, self)
            runner.finished.connect(self._on_derived_trial)
            runner.failed.connect(
                lambda msg: self.show_message(f"adaptation failed: {msg}"))
            runner.cancelled.connect(
                lambda: self.show_message("adaptation cancelled: no trial was created"))
            self._adaptation_runner = runner
            self.show_message(f"creating an adapted trial of "
                              f"{self.project.trial(request.trial_id).name}…")
            runner.start()
        except Exception as e:  # noqa: BLE001 - a slot: report, never raise into Qt
            log.exception("could not start the adaptation")
            self.show_message(f"cannot adapt: {type(e).__name__}: {e}")

    def _on_derived_trial(self, result) -> None:
        """A derived trial was stored: compare it with its parent, with the verdicts."""
        try:
            self.compare.set_validity(result.parent_id, result.parent_validity,
                                      "physical validity of its own motion (not stored)")
            self.show_comparison(result.parent_id, result.trial_id)
            rec, v = result.derived.record, result.validity
            failed = [c["name"] for c in v["checks"] if c["verdict"] == "fail"]
            self.show_message(f"created {rec.name} ({rec.kind}): physical validity "
                              f"{v['verdict']}" + (f", failed: {', '.join(failed)}"
                                                   if failed else ""))
        except Exception as e:  # noqa: BLE001 - a slot: report, never raise into Qt
            log.exception("could not show the derived trial")
            self.show_message(f"the trial was created but cannot be shown: {e}")

    def study_dialog(self, trial_id: int | None = None, out_dir=None):
        """Open the influence-study dialog for a trial (default: the selected or open
        one); returns it, or None with a message."""
        from .study_dialog import StudyDialog

        with reported(self.show_message, "cannot run a study"):
            tid = self._adapt_trial_id(trial_id)
            if self.project is None or tid is None:
                self.show_message("select or open a trial to study it")
                return None
            old = self._study_dialog
            if old is not None:
                old.close()
            dlg = StudyDialog(self.project, self.project.trial(tid), self, out_dir=out_dir)
            dlg.finished.connect(dlg.deleteLater)
            dlg.destroyed.connect(lambda: setattr(self, "_study_dialog", None))
            self._study_dialog = dlg
            dlg.show()
            return dlg
        return None

    def _shutdown_adaptation(self) -> None:
        """Stop the adaptation's background work (closing the window)."""
        for dlg in (self._adaptation_dialog, self._study_dialog):
            if dlg is not None:
                dlg.close()
        runner = self._adaptation_runner
        if runner is not None and runner.is_running:
            runner.stop()

    def resynthesize_dialog(self, trial_id: int | None = None):
        """Open the Resynthesize dialog for ``trial_id`` (default: the open trial);
        returns it (or None, with a message, when there is nothing to resynthesise)."""
        from .resynthesis_dialog import open_resynthesis_dialog

        with reported(self.show_message, "cannot resynthesise"):
            return open_resynthesis_dialog(self, trial_id)
        return None

    def run_kinematics(self):
        """Run the core's analysis (:func:`gaitlab.analysis.analyze.analyze`) on the open
        trial in the background, with a progress dialog that can cancel it; its skeleton,
        centre of mass and joint angles are then drawn.  Returns the worker (or None)."""
        if self.view is None or self.trial is None:
            self.show_message("open a trial to analyse it")
            return None
        from PySide6.QtWidgets import QProgressDialog

        from gaitlab.analysis.analyze import AnalysisSettings, analyze

        from .analysis_overlay import overlay_from_analysis
        from .workers import JobWorker

        capture, trial_id = self.view.capture, self.trial.id
        settings = AnalysisSettings(mass_kg=self.view.mass_kg, **_kinematics_only())
        worker = JobWorker(lambda: analyze(capture, settings), self)
        dlg = QProgressDialog(f"Analysing {self.trial.name}…", "Cancel", 0, 1000, self)
        dlg.setWindowTitle("Kinematics")
        dlg.setMinimumDuration(400)
        dlg.setAutoClose(False)
        dlg.setAutoReset(False)
        dlg.canceled.connect(worker.cancel)
        worker.progress.connect(lambda f, m: (dlg.setValue(int(1000 * f)),
                                              dlg.setLabelText(m or dlg.labelText())))

        def finished(result) -> None:
            if self.trial is None or self.trial.id != trial_id:
                return  # the user opened another trial meanwhile
            self.set_overlay(overlay_from_analysis(result))
            n = len(getattr(result, "assumptions", ()))
            self.show_message(f"kinematics of {self.trial.name}: skeleton and joint angles "
                              f"shown ({n} assumption(s), see the analysis report)")

        worker.finished.connect(finished)
        worker.failed.connect(lambda msg: self.show_message(f"analysis failed: {msg}"))
        worker.cancelled.connect(lambda: self.show_message("analysis cancelled"))
        worker.done.connect(dlg.close)
        worker.done.connect(lambda: setattr(self, "_analysis_worker", None))
        self._analysis_worker = worker
        self._analysis_dialog = dlg
        worker.start()
        return worker

    # ------------------------------------------------------------------ import

    def import_files(self, paths: Sequence[str | Path], *, wait: bool = False) -> ImportDialog:
        """Import ``paths`` in the background, showing the progress and result dialog."""
        if self.project is None:
            raise ProjectError("open or create a project before importing files")
        dlg = ImportDialog(self.project, paths, self)
        dlg.import_finished.connect(self._on_import_finished)
        self._import_dialog = dlg
        dlg.show()
        dlg.start()
        return dlg

    def _on_import_finished(self, results: list) -> None:
        self.browser.refresh()
        self._update_project_label()
        ok = [r for r in results if r.ok]
        bad = [r for r in results if not r.ok and not r.duplicate]
        msg = f"imported {len(ok)} of {len(results)} file(s)"
        if bad:
            msg += f"; {len(bad)} failed (see the import list)"
        self.show_message(msg)
        if len(ok) >= 1 and self.trial is None and ok[0].trial_id is not None:
            self.browser.select_trials([ok[0].trial_id])

    def _import_dialog_open(self) -> None:
        if self.project is None:
            self.show_message("open or create a project before importing files")
            return
        pattern = " ".join(f"*{s}" for s in SUPPORTED_SUFFIXES)
        paths, _ = QFileDialog.getOpenFileNames(self, "Import capture files", "",
                                                f"Captures ({pattern});;All files (*)")
        if paths:
            self.import_files(paths)

    def dragEnterEvent(self, e: QDragEnterEvent) -> None:  # noqa: N802
        if e.mimeData().hasUrls() and any(u.isLocalFile() for u in e.mimeData().urls()):
            e.acceptProposedAction()

    def dropEvent(self, e: QDropEvent) -> None:  # noqa: N802
        paths = [Path(u.toLocalFile()) for u in e.mimeData().urls() if u.isLocalFile()]
        projects = [p for p in paths if p.is_dir() and (p / DB_NAME).is_file()]
        if projects:
            self._open_project_reporting(projects[0])
            e.acceptProposedAction()
            return
        files = [p for p in paths if p.is_file()]
        if not files:
            return
        e.acceptProposedAction()
        try:
            self.import_files(files)
        except GaitlabError as err:
            self.show_message(str(err))

    # ------------------------------------------------------------------ export

    def _ask_save(self, title: str, suffix: str) -> Path | None:
        base = self.trial.name if self.trial is not None else "gaitlab"
        path, _ = QFileDialog.getSaveFileName(self, title, f"{base}.{suffix}",
                                              f"{suffix.upper()} (*.{suffix})")
        return Path(path) if path else None

    def _export_plots(self, kind: str) -> None:
        path = self._ask_save(f"Export plots as {kind.upper()}", kind)
        if path is None:
            return
        try:
            {"png": self.plots.export_png, "svg": self.plots.export_svg,
             "csv": self.plots.export_csv}[kind](path)
        except OSError as e:
            QMessageBox.warning(self, "Export failed", f"{path}: {e.strerror or e}")
            return
        self.show_message(f"saved {path}")

    def _export_scene(self) -> None:
        path = self._ask_save("Export 3D view", "png")
        if path is not None:
            self.scene.render_now()
            image = self.scene.canvas.image()
            if image is None or not image.save(str(path), "PNG"):
                QMessageBox.warning(self, "Export failed", f"{path}: cannot write the image")
                return
            self.show_message(f"saved {path}")

    def _export_window(self) -> None:
        path = self._ask_save("Export window", "png")
        if path is not None:
            self.save_screenshot(path)
            self.show_message(f"saved {path}")

    def _export_trial(self, trial_id: int) -> None:
        # EXTENSION POINT: trial export (C3D/TRC writers) belongs to the core; until it
        # exists the curves of the open trial can be exported as CSV.
        if self.trial is None or self.trial.id != trial_id:
            self._on_trial_activated(trial_id)
        self._export_plots("csv")

    def save_screenshot(self, path: str | Path) -> Path:
        """Render everything now and save the whole window as a PNG image."""
        path = Path(path)
        self.scene.render_now()
        QApplication.processEvents()
        self.scene.render_now()
        image = self.grab()
        if not image.save(str(path), "PNG"):
            raise ParameterError("screenshot", str(path), "a writable .png file path")
        return path

    # ------------------------------------------------------------------ closing

    def closeEvent(self, e: QCloseEvent) -> None:  # noqa: N802
        # an exception escaping a Qt event handler would take the process down
        try:
            dlg = self._import_dialog
            if dlg is not None and dlg.is_running:
                dlg.cancel()
                dlg.worker.wait()
            resyn = getattr(self, "_resynthesis_dialog", None)
            if resyn is not None:
                resyn.shutdown()
            for worker in (getattr(self, "_analysis_worker", None), self._skeleton_worker,
                           getattr(self, "_companion_worker", None)):
                if worker is not None and worker.is_running:
                    worker.cancel()
                    worker.wait()
            self._shutdown_adaptation()
            self.analysis.shutdown()
            self.playback.pause()
            self.save_settings()
            if self.project is not None:
                self.settings.last_project = self.project.root
                self.settings.sync()
            self.close_project()
        except Exception:  # noqa: BLE001
            log.exception("error while closing the main window")
        finally:
            self.scene.close()
            self.plots.shutdown()
            self.compare.shutdown()
        super().closeEvent(e)

    def deferred(self, fn: Callable[[], None]) -> None:
        """Run ``fn`` once the event loop turns (after the window is shown)."""
        QTimer.singleShot(0, fn)


def _record_in(result: object) -> AnalysisRecord | None:
    """The stored analysis among what an analysis job returned (None if not there)."""
    items = result if isinstance(result, tuple | list) else (result,)
    for it in items:
        if isinstance(it, AnalysisRecord):
            return it
        rec = getattr(it, "record", None)
        if isinstance(rec, AnalysisRecord):
            return rec
    return None


def _kinematics_in(result: object) -> object | None:
    """The core's kinematic result among what an analysis job returned."""
    items = result if isinstance(result, tuple | list) else (result,)
    for it in items:
        if hasattr(it, "angles") and hasattr(it, "segment_origin"):
            return it
        for name in ("result", "analysis", "kinematics"):
            sub = getattr(it, name, None)
            if sub is not None and hasattr(sub, "angles") and hasattr(sub, "segment_origin"):
                return sub
    return None


def _kinematics_only() -> dict[str, bool]:
    """AnalysisSettings keywords that switch the dynamics and plots off (when the core
    has them)."""
    from dataclasses import fields

    from gaitlab.analysis.analyze import AnalysisSettings

    names = {f.name for f in fields(AnalysisSettings)}
    return {k: False for k in ("dynamics", "plots") if k in names}
