"""The desktop application in a real window (pytest-qt, a virtual display, real files).

A project is made by importing real captures with the real importer; the tests drive the
real main window (tree, plots, 3D view, playback, import dialog) and check numbers: the
curves hold the plates' forces, the 3D actor holds the markers of the frame shown.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import destroy_window
from gaitlab_ui.main_window import MainWindow
from gaitlab_ui.project_browser import TRIAL_ID_ROLE
from gaitlab_ui.settings import AppSettings
from PySide6.QtCore import QEvent, QPoint, QPointF, Qt
from PySide6.QtGui import QMouseEvent, QWheelEvent
from PySide6.QtWidgets import QApplication

from gaitlab.database.importer import import_files
from gaitlab.database.project import Project
from gaitlab.jobs import run_job

pytestmark = pytest.mark.gui

FILES = ("c3d-org/gait-raw.c3d", "c3d-org/Eb015pi.c3d", "opensim-gait2354/subject01_walk1.trc")


@pytest.fixture(scope="module")
def project_dir(tmp_path_factory, shared_data) -> Path:
    """A project of three real captures (two C3D with plates, one TRC without)."""
    root = tmp_path_factory.mktemp("gui") / "project"
    with Project.create(root) as p:
        results = run_job(import_files(p, [shared_data / f for f in FILES]))
    assert [r.ok for r in results] == [True, True, True], [r.message for r in results]
    return root


@pytest.fixture
def window(qtbot, tmp_path):
    w = MainWindow(AppSettings(tmp_path / "settings.ini"), restore=False)
    w.resize(1400, 900)
    qtbot.addWidget(w)
    with qtbot.waitActive(w):  # the keyboard shortcuts need an active window
        w.show()
        w.activateWindow()
    yield w
    destroy_window(qtbot, w)


def _open(window: MainWindow, project_dir: Path, qtbot, name: str = "gait-raw"):
    """Open the project and double-click the trial ``name`` in the tree."""
    window.open_project(project_dir)
    tree = window.browser.tree
    proxy = window.browser.proxy
    target = None

    def walk(parent):
        nonlocal target
        for r in range(proxy.rowCount(parent)):
            idx = proxy.index(r, 0, parent)
            tid = idx.data(TRIAL_ID_ROLE)
            if tid is not None and window.project.trial(int(tid)).name == name:
                target = idx
            walk(idx)

    from PySide6.QtCore import QModelIndex

    walk(QModelIndex())
    assert target is not None, f"{name} not in the tree"
    tree.scrollTo(target)
    rect = tree.visualRect(target)
    with qtbot.waitSignal(window.browser.trial_activated, timeout=3000):
        # a click selects (Qt's double click needs the press that precedes it), then open
        qtbot.mouseClick(tree.viewport(), Qt.MouseButton.LeftButton, pos=rect.center())
        qtbot.mouseDClick(tree.viewport(), Qt.MouseButton.LeftButton, pos=rect.center())
    assert window.view is not None and window.view.name == name
    return window.view


def test_tree_lists_the_project_and_filters(window, project_dir):
    window.open_project(project_dir)
    b = window.browser
    assert b.trial_count() == 3
    names = {window.project.trial(i).name for i in b.visible_trial_ids()}
    assert names == {"gait-raw", "Eb015pi", "subject01_walk1"}
    b.set_filter("walk1")
    assert [window.project.trial(i).name for i in b.visible_trial_ids()] == ["subject01_walk1"]
    b.set_filter("capture")  # the kind column matches too
    assert len(b.visible_trial_ids()) == 3
    b.set_filter("")
    # a capture cannot be deleted: the context action is disabled for it
    menu = b.build_menu(b.visible_trial_ids()[:1])
    delete = [a for a in menu.actions() if a.text().startswith("Delete")][0]
    assert not delete.isEnabled()
    # the subject's mass appears when the file gives one (Eb015pi: 82.7 kg)
    eb = [i for i in b.visible_trial_ids() if window.project.trial(i).name == "Eb015pi"][0]
    row = b._trial_items[eb]  # noqa: SLF001
    mass = row.parent().child(row.row(), 4).text() if row.parent() else ""
    assert mass == "82.7"


def test_selecting_a_trial_plots_its_plate_forces(window, project_dir, qtbot):
    view = _open(window, project_dir, qtbot)
    capture = window.project.load_capture("gait-raw")
    plates = capture.canonical_plates()
    assert len(plates) == 2
    assert window.last_open_ms is not None and window.last_open_ms < 3000
    for i, p in enumerate(plates):
        for k, comp in enumerate("xyz"):
            recs = [c for c in window.plots.curves
                    if c.plot == f"grf_{comp}" and c.name.startswith(view.plates[i].label)]
            assert len(recs) == 1
            x, y = recs[0].item.getData()
            np.testing.assert_array_equal(x, p.time)
            np.testing.assert_array_equal(y, p.force[:, k])
    # vertical GRF of a walking adult: hundreds of newtons at its peak, on both plates
    peaks = [float(np.nanmax(p.force[:, 2])) for p in plates]
    assert all(500 < pk < 1500 for pk in peaks)


def test_moving_the_time_cursor_moves_the_markers(window, project_dir, qtbot):
    view = _open(window, project_dir, qtbot)
    markers = window.project.load_capture("gait-raw").canonical_markers()
    scene = window.scene

    def shown_matches(frame: int) -> None:
        pts = scene.marker_points()
        want = markers.positions[frame]
        valid = np.all(np.isfinite(want), axis=1)
        assert valid.sum() >= 10
        np.testing.assert_allclose(pts[valid], want[valid], atol=1e-5)

    shown_matches(0)
    before = scene.marker_points()
    # drag the cursor line of the vertical GRF plot with the mouse
    plot = window.plots.plots["grf_z"]
    line = window.plots.cursor_lines[2]
    gv = window.plots.graphics
    vb = plot.getViewBox()
    y_mid = float(np.mean(vb.viewRange()[1]))

    def to_widget(t: float) -> QPoint:
        scene_pt = vb.mapViewToScene(QPointF(t, y_mid))
        return gv.mapFromScene(scene_pt)

    start, end = to_widget(line.value()), to_widget(1.2)
    vp = gv.viewport()

    def send(kind, pos, button, buttons):
        ev = QMouseEvent(kind, QPointF(pos), QPointF(vp.mapToGlobal(pos)), button, buttons,
                         Qt.KeyboardModifier.NoModifier)
        QApplication.sendEvent(vp, ev)

    left = Qt.MouseButton.LeftButton
    send(QEvent.Type.MouseButtonPress, start, left, left)
    for f in np.linspace(0, 1, 6)[1:]:
        p = QPoint(int(start.x() + f * (end.x() - start.x())), start.y())
        send(QEvent.Type.MouseMove, p, Qt.MouseButton.NoButton, left)
    send(QEvent.Type.MouseButtonRelease, end, left, Qt.MouseButton.NoButton)
    assert window.cursor.time == pytest.approx(1.2, abs=0.05)
    frame = window.cursor.frame()
    assert scene.frame == frame
    assert not np.allclose(scene.marker_points(), before)
    shown_matches(frame)
    # every cursor line follows the one that was dragged
    assert all(ln.value() == pytest.approx(window.cursor.time) for ln in
               window.plots.cursor_lines)
    # setting the time (any view does this) moves the markers and the arrows too
    window.set_time(0.4)
    shown_matches(window.cursor.frame())
    assert view.n_frames == 142
    # a loaded plate draws its arrow; at 0.4 s neither plate is loaded in gait-raw
    window.set_time(1.3)  # both feet: double support
    assert any(a.GetVisibility() for a in scene.grf_actors)


def test_clicking_a_plot_seeks(window, project_dir, qtbot):
    _open(window, project_dir, qtbot)
    plot = window.plots.plots["grf_x"]
    vb = plot.getViewBox()
    gv = window.plots.graphics
    y_mid = float(np.mean(vb.viewRange()[1]))
    pos = gv.mapFromScene(vb.mapViewToScene(QPointF(2.0, y_mid)))
    qtbot.mouseClick(gv.viewport(), Qt.MouseButton.LeftButton, pos=pos)
    assert window.cursor.time == pytest.approx(2.0, abs=0.03)
    assert window.playback.slider.value() == window.cursor.frame()


def test_play_advances_time_and_keys_step(window, project_dir, qtbot):
    _open(window, project_dir, qtbot)
    cursor = window.cursor
    assert cursor.time == pytest.approx(cursor.start_s)
    window.scene.canvas.setFocus()  # keys pressed over the 3D view
    qtbot.keyClick(window, Qt.Key.Key_Right)
    assert cursor.frame() == 1
    qtbot.keyClick(window, Qt.Key.Key_End)
    assert cursor.frame() == cursor.n_frames - 1
    qtbot.keyClick(window, Qt.Key.Key_Home)
    assert cursor.frame() == 0
    window.playback.set_speed(2.0)
    qtbot.keyClick(window, Qt.Key.Key_Space)
    assert window.playback.is_playing
    qtbot.waitUntil(lambda: cursor.time > 0.3, timeout=5000)
    qtbot.waitUntil(lambda: window.scene.frame == cursor.frame() and window.scene.frame > 5,
                    timeout=2000)
    qtbot.keyClick(window, Qt.Key.Key_Space)
    assert not window.playback.is_playing
    t = cursor.time
    qtbot.wait(100)
    assert cursor.time == t


def test_importing_bad_files_lists_errors_and_changes_nothing(window, project_dir, qtbot,
                                                              shared_data):
    window.open_project(project_dir)
    before = [(t.id, t.name) for t in window.project.trials()]
    files_before = sorted(p.relative_to(project_dir).as_posix()
                          for p in project_dir.rglob("*")
                          if p.is_file() and not p.name.startswith("gaitlab.db"))
    bad = sorted((shared_data / "bad-input").glob("*.c3d"))
    assert len(bad) == 3
    dlg = window.import_files(bad)
    qtbot.waitUntil(lambda: not dlg.is_running and dlg.close_button.isEnabled(),
                    timeout=30_000)
    rows = dlg.rows()
    assert [r[1] for r in rows] == [p.name for p in bad]
    assert all(r[0] == "failed" for r in rows)
    for _status, _name, details in rows:
        assert details and "Traceback" not in details and "\n" not in details
    assert any("parameter section" in r[2] for r in rows)
    assert any("FORCE_PLATFORM:CHANNEL" in r[2] for r in rows)
    assert [(t.id, t.name) for t in window.project.trials()] == before
    files_after = sorted(p.relative_to(project_dir).as_posix()
                         for p in project_dir.rglob("*")
                         if p.is_file() and not p.name.startswith("gaitlab.db"))
    assert files_after == files_before
    assert window.browser.trial_count() == len(before)
    dlg.accept()


def test_importing_in_the_background_adds_the_trial(window, qtbot, tmp_path, shared_data):
    root = tmp_path / "fresh"
    window.create_project(root)
    assert window.browser.trial_count() == 0
    progress: list[float] = []
    dlg = window.import_files([shared_data / "c3d-org/TYPE-4a.c3d",
                               shared_data / "c3d-org/TYPE-4a.c3d"])
    dlg.worker.progress.connect(lambda f, _m: progress.append(f))
    qtbot.waitUntil(lambda: dlg.close_button.isEnabled(), timeout=30_000)
    rows = dlg.rows()
    assert [r[0] for r in rows] == ["imported", "skipped"]
    assert "already imported" in rows[1][2]
    assert window.browser.trial_count() == 1
    assert progress and progress[-1] == 1.0
    dlg.accept()
    (tid,) = window.browser.visible_trial_ids()
    view = window.open_trial(tid)
    assert len(view.plates) == 2 and view.n_frames == 360


def test_cancelled_import_keeps_the_project_consistent(window, qtbot, tmp_path, shared_data):
    window.create_project(tmp_path / "cancel")
    files = [shared_data / "c3d-org" / n for n in
             ("gait-raw.c3d", "Eb015pi.c3d", "TYPE-3.c3d", "newwalk.c3d")]
    dlg = window.import_files(files)
    dlg.cancel()
    qtbot.waitUntil(lambda: dlg.close_button.isEnabled(), timeout=30_000)
    assert dlg.was_cancelled
    assert "cancelled" in dlg.status.text()
    n = len(window.project.trials())
    assert n < len(files)
    assert window.project.verify().ok
    dlg.accept()


def test_trial_without_plates_and_labels_and_trails(window, project_dir, qtbot):
    view = _open(window, project_dir, qtbot, "subject01_walk1")
    assert view.plates == () and view.n_markers == 41
    assert "no force plates" in window.plots.plots["grf_z"].titleLabel.text
    window.labels_action.setChecked(True)
    window.trails_action.setChecked(True)
    window.set_time(1.0)
    labels = window.scene._label_data  # noqa: SLF001
    assert labels.GetNumberOfPoints() == int(np.all(np.isfinite(
        view.positions[window.cursor.frame()]), axis=1).sum())
    assert window.scene.trail_mesh.n_verts > view.n_markers  # several frames of trail
    for preset in ("sagittal", "frontal", "top", "follow", "oblique"):
        window.set_camera_preset(preset)
        assert window.scene.camera_preset == preset


def test_mouse_drag_rotates_and_wheel_zooms_the_3d_view(window, project_dir, qtbot):
    _open(window, project_dir, qtbot)
    canvas = window.scene.canvas
    cam = window.scene.plotter.camera
    start_pos, focus = np.array(cam.position), np.array(cam.focal_point)
    centre = canvas.rect().center()
    qtbot.mousePress(canvas, Qt.MouseButton.LeftButton, pos=centre)
    for dx in range(10, 110, 20):
        ev = QMouseEvent(QEvent.Type.MouseMove, QPointF(centre.x() + dx, centre.y()),
                         QPointF(canvas.mapToGlobal(QPoint(centre.x() + dx, centre.y()))),
                         Qt.MouseButton.NoButton, Qt.MouseButton.LeftButton,
                         Qt.KeyboardModifier.NoModifier)
        QApplication.sendEvent(canvas, ev)
    qtbot.mouseRelease(canvas, Qt.MouseButton.LeftButton, pos=centre + QPoint(100, 0))
    rotated = np.array(cam.position)
    # a horizontal drag turns the camera about the focal point: same distance, new place
    assert np.linalg.norm(rotated - start_pos) > 0.2
    assert np.linalg.norm(rotated - focus) == pytest.approx(
        np.linalg.norm(start_pos - focus), rel=1e-3)
    qtbot.waitUntil(lambda: canvas.image() is not None and not canvas._timer.isActive())  # noqa: SLF001
    d0 = np.linalg.norm(np.array(cam.position) - np.array(cam.focal_point))
    ev = QWheelEvent(QPointF(centre), QPointF(canvas.mapToGlobal(centre)), QPoint(0, 0),
                     QPoint(0, 120), Qt.MouseButton.NoButton, Qt.KeyboardModifier.NoModifier,
                     Qt.ScrollPhase.NoScrollPhase, False)
    QApplication.sendEvent(canvas, ev)
    d1 = np.linalg.norm(np.array(cam.position) - np.array(cam.focal_point))
    assert d1 < d0  # wheel forward zooms in
    # the camera the user placed is kept when the window is resized...
    placed = np.array(cam.position)
    window.resize(1300, 850)
    qtbot.waitUntil(lambda: tuple(window.scene.plotter.window_size) == (
        canvas.width(), canvas.height()))
    np.testing.assert_allclose(cam.position, placed)
    # ...and a preset frames the trial again
    window.set_camera_preset("sagittal")
    assert np.linalg.norm(np.array(cam.position) - placed) > 0.2


def test_plots_export_png_svg_csv(window, project_dir, qtbot, tmp_path):
    view = _open(window, project_dir, qtbot)
    png = window.plots.export_png(tmp_path / "grf.png")
    svg = window.plots.export_svg(tmp_path / "grf.svg")
    csv_path = window.plots.export_csv(tmp_path / "grf.csv")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert b"<svg" in svg.read_bytes()[:2000]
    lines = csv_path.read_text().splitlines()
    header = lines[0].split(",")
    assert header[0] == "time_s" and len(header) == 1 + 3 * len(view.plates)
    assert len(lines) == 1 + view.plates[0].time.size
    row = [float(v) for v in lines[101].split(",")]
    assert row[0] == pytest.approx(view.plates[0].time[100])
    assert row[1] == pytest.approx(view.plates[0].force[100, 0])


def test_window_remembers_the_last_project(qtbot, tmp_path, project_dir):
    settings_file = tmp_path / "remember.ini"
    w1 = MainWindow(AppSettings(settings_file), restore=True)
    qtbot.addWidget(w1)
    w1.open_initial_project(sample_root=tmp_path / "no-sample")
    assert w1.project is None
    assert "sample project" in w1.statusBar().currentMessage()
    w1.open_project(project_dir)
    w1.set_camera_preset("top")
    destroy_window(qtbot, w1)  # closing saves the settings
    w2 = MainWindow(AppSettings(settings_file), restore=True)
    qtbot.addWidget(w2)
    try:
        w2.open_initial_project(sample_root=tmp_path / "no-sample")
        assert w2.project is not None and w2.project.root == project_dir.absolute()
        assert w2.scene.camera_preset == "top"
        assert str(project_dir.absolute()) in w2.settings.recent_projects
    finally:
        destroy_window(qtbot, w2)


def test_background_kinematics_draws_the_skeleton_that_follows_the_cursor(
        window, project_dir, qtbot):
    from gaitlab.analysis.analyze import AnalysisSettings, analyze

    view = _open(window, project_dir, qtbot, "Eb015pi")
    assert window.scene.bone_actors == []
    progress: list[float] = []
    worker = window.run_kinematics()
    worker.progress.connect(lambda f, _m: progress.append(f))
    qtbot.waitUntil(lambda: window.view.overlay is not None, timeout=30_000)
    ov = window.view.overlay
    scene = window.scene
    assert len(scene.bone_actors) >= 10 and len(scene.com_actors) == 3
    # the core's own result, computed again here: the plotted angles are its angles
    result = run_job(analyze(view.capture, AnalysisSettings(mass_kg=view.mass_kg,
                                                             dynamics=False, plots=False)))
    # the joints picked by default: hip, knee and ankle flexion of the right side
    angle_curves = {c.name.split(": ")[1]: c for c in window.plots.curves
                    if c.plot == "angles"}
    assert set(angle_curves) == {"hip flexion R", "knee flexion R", "ankle dorsiflexion R"}
    x, y = angle_curves["hip flexion R"].item.getData()
    np.testing.assert_allclose(y, result.coordinates["hip_flexion_r"])
    np.testing.assert_allclose(x, result.time)
    # picking another joint and the left side redraws the angle plot with them
    window.plots.set_joints(["knee_angle", "hip_adduction"])
    window.plots.set_sides({"right", "left"})
    names = {c.name.split(": ")[1] for c in window.plots.curves if c.plot == "angles"}
    assert names == {"knee flexion R", "knee flexion L", "hip adduction R",
                     "hip adduction L"}

    def joints_shown() -> np.ndarray:
        return np.asarray(scene.joint_mesh.points).copy()

    window.set_time(2.0)
    j = ov.frame_at(2.0)
    np.testing.assert_allclose(joints_shown(), np.nan_to_num(ov.joint_centres[j]), atol=1e-5)
    hip = list(ov.joint_names).index("hip_r")
    np.testing.assert_allclose(ov.joint_centres[:, hip], result.angles.fk_points["hip_r"])
    before = joints_shown()
    window.set_time(4.0)  # two seconds later the walking skeleton is elsewhere
    after = joints_shown()
    assert np.linalg.norm(after[hip] - before[hip]) > 0.3
    # the bones moved with it: the thigh's matrix places it between hip and knee
    knee = list(ov.joint_names).index("knee_r")
    thigh = [b for b in ov.bones if b.proximal == ov.joint_names.index("thigh_r:origin")]
    assert thigh and thigh[0].distal == knee
    # the centre of mass is the core's (BodyMotion.centre_of_mass)
    np.testing.assert_allclose(ov.com, result.body_motion().centre_of_mass())


def test_background_kinematics_can_be_cancelled(window, project_dir, qtbot):
    _open(window, project_dir, qtbot, "Eb015pi")
    worker = window.run_kinematics()
    worker.cancel()
    qtbot.waitUntil(lambda: not worker.is_running, timeout=30_000)
    assert window.statusBar().currentMessage() == "analysis cancelled"
    assert window.view.overlay is None and window.scene.bone_actors == []


def test_derived_trials_nest_under_their_parent_and_can_be_deleted(window, qtbot, tmp_path,
                                                                    shared_data):
    root = tmp_path / "derived"
    with Project.create(root) as p:
        (res,) = run_job(import_files(p, [shared_data / "c3d-org/gait-raw.c3d"]))
        capture = p.load_capture(res.trial_id)
        child = p.add_derived_trial("gait-raw-resynth", "resynthesized", [res.trial_id],
                                    {"note": "test"}, capture)
    window.open_project(root)
    b = window.browser
    parent_item = b._trial_items[res.trial_id]  # noqa: SLF001
    child_item = b._trial_items[child.id]  # noqa: SLF001
    assert child_item.parent() is parent_item  # subject -> trial -> derived trial
    assert parent_item.parent().text() == "A22"
    assert parent_item.parent().child(parent_item.row(), 1).text() == "capture"
    assert parent_item.child(child_item.row(), 1).text() == "resynthesized"
    menu = b.build_menu([child.id])
    delete = [a for a in menu.actions() if a.text().startswith("Delete")][0]
    assert delete.isEnabled()
    assert b.delete_trials([child.id], confirm=False)
    assert [t.id for t in window.project.trials()] == [res.trial_id]
    assert b.trial_count() == 1


def test_dropping_files_on_the_window_imports_them(window, qtbot, tmp_path, shared_data):
    from PySide6.QtCore import QMimeData, QUrl
    from PySide6.QtGui import QDropEvent

    window.create_project(tmp_path / "dropped")
    mime = QMimeData()
    mime.setUrls([QUrl.fromLocalFile(str(shared_data / "bad-input/bad_parameter_section.c3d")),
                  QUrl.fromLocalFile(str(shared_data / "c3d-org/gait-raw.c3d"))])
    ev = QDropEvent(QPointF(300, 300), Qt.DropAction.CopyAction, mime,
                    Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier)
    window.dropEvent(ev)
    dlg = window._import_dialog  # noqa: SLF001
    qtbot.waitUntil(lambda: dlg.close_button.isEnabled(), timeout=30_000)
    assert [r[0] for r in dlg.rows()] == ["failed", "imported"]
    assert "corrupt parameter section" in dlg.rows()[0][2]
    assert window.browser.trial_count() == 1
    assert "1 failed" in window.statusBar().currentMessage()
    dlg.accept()
