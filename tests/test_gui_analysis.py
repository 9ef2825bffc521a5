"""The analysis panel and the compare view, in a real window (pytest-qt, Xvfb).

Real captures are imported with the real importer and analysed by the core
(:func:`gaitlab.analysis.trial.analyze_trial`, through the application's runner); the
tests check that what the window shows is what the analysis stored: the estimated GRF
curves hold the stored file's numbers, the statistics table holds the summary's, the
compare table holds the method's statistics of the stored curves.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from gaitlab_ui.analysis_runner import analysis_job
from gaitlab_ui.analysis_tables import STAT_COLUMNS, fmt
from gaitlab_ui.compare_view import align
from gaitlab_ui.main_window import MainWindow

from gaitlab.database.importer import import_files
from gaitlab.database.project import Project
from gaitlab.evaluation.statistics import compare_curves
from gaitlab.io.mot_reader import read_opensim_motion
from gaitlab.jobs import run_job

pytestmark = pytest.mark.gui

FILES = ("c3d-org/gait-raw.c3d", "c3d-org/Eb015pi.c3d")


@pytest.fixture(scope="module")
def base_dir(tmp_path_factory, shared_data) -> Path:
    """Two real over-ground captures with plates, not analysed."""
    root = tmp_path_factory.mktemp("analysis") / "base"
    with Project.create(root) as p:
        results = run_job(import_files(p, [shared_data / f for f in FILES]))
    assert all(r.ok for r in results), [r.message for r in results]
    return root


@pytest.fixture(scope="module")
def analysed_dir(base_dir, tmp_path_factory) -> Path:
    """The same two trials, each analysed once by the application's runner."""
    root = tmp_path_factory.mktemp("analysed") / "project"
    shutil.copytree(base_dir, root)
    with Project.open(root) as p:
        for t in p.trials():
            run_job(analysis_job(p, t.id, {"dof": 38, "cutoff_hz": 6.0}))
        assert len(p.analyses()) == 2
    return root


@pytest.fixture
def fresh_dir(base_dir, tmp_path) -> Path:
    root = tmp_path / "project"
    shutil.copytree(base_dir, root)
    return root




def _table(table) -> list[list[str]]:
    return [[table.item(r, c).text() if table.item(r, c) else ""
             for c in range(table.columnCount())] for r in range(table.rowCount())]


def test_background_analysis_reports_progress_and_is_stored_and_shown(window, fresh_dir,
                                                                       qtbot):
    window.open_project(fresh_dir)
    view = window.open_trial("gait-raw")
    assert view.overlay is None
    panel = window.analysis
    panel.set_settings(dof=26, cutoff_hz=5.0)
    worker = window.analyse()
    assert worker is not None and worker.is_running
    assert not panel.run_button.isEnabled() and panel.cancel_button.isEnabled()
    qtbot.waitUntil(lambda: not worker.is_running, timeout=30_000)
    # progress: several steps, in order, ending at 1, with the core's messages
    fractions = [f for f, _m in panel.progress_log]
    assert len(fractions) >= 6 and fractions == sorted(fractions) and fractions[-1] == 1.0
    assert any("joint angles" in m for _f, m in panel.progress_log)
    assert panel.progress.value() == 1000
    # stored in the database with the panel's settings
    (rec,) = window.project.analyses(view.trial_id)
    assert rec.status == "complete" and rec.settings["dof"] == 26
    assert rec.settings["cutoff_hz"] == 5.0
    # shown without reopening the trial: the estimated GRF curves are the stored file's
    ov = window.view.overlay
    assert ov is not None and {e.foot for e in ov.estimated_grf} == {"right", "left"}
    table = read_opensim_motion(rec.result_dir / "grf_estimated.mot")
    lab = view.capture.lab_frame
    want = lab.to_canonical(np.column_stack([table[f"ground_force_r_v{a}"] for a in "xyz"]))
    (fz,) = [c for c in window.plots.curves if c.name == "right Fz estimated"]
    x, y = fz.item.getData()
    # drawn on the analysis' frames: the file's rows where it has them, gaps elsewhere
    idx = np.searchsorted(x, table.time)
    np.testing.assert_allclose(x[idx], table.time)
    np.testing.assert_allclose(y[idx], want[:, 2])
    assert np.isnan(np.delete(y, idx)).all()
    assert 300 < float(np.nanmax(y)) < 1500  # a walking adult's vertical reaction, N
    # the torques plot holds the stored generalized forces
    ids = read_opensim_motion(rec.result_dir / "inverse_dynamics.sto")
    (knee,) = [c for c in window.plots.curves
               if c.plot == "torques" and c.name.endswith("knee flexion R estimated")]
    kx, ky = knee.item.getData()
    idx = np.searchsorted(kx, ids.time)
    np.testing.assert_allclose(ky[idx], ids["knee_angle_r_moment"])
    # the statistics table holds the summary's numbers (RMS(p), E.A, CC.A, Deriv.)
    summary = json.loads((rec.result_dir / "summary.json").read_text())
    right = summary["grf_vs_measured"]["per_foot"]["right"]
    rows = _table(panel.grf_table)
    header = [panel.grf_table.horizontalHeaderItem(c).text()
              for c in range(panel.grf_table.columnCount())]
    assert header[2:6] == ["RMS(p)", "E.A", "CC.A", "Deriv."]
    top = [r for r in rows if r[0] == "right foot" and r[1] == "3D"][0]
    per_kg = right["statistics_n_per_kg"]
    assert top[2:6] == [fmt(per_kg[k]) for k, _t in STAT_COLUMNS]
    vert = [r for r in rows if r[0] == "right foot" and r[1].startswith("Fz")][0]
    assert vert[4] == fmt(right["statistics"]["per_component"]["pearson_r"]["vertical"])
    validity = _table(panel.validity_table)
    assert validity and all(r[3] in ("pass", "fail", "n/a") for r in validity)
    assert any("RMS residual force" in r[0] for r in _table(panel.residual_table))
    # the browser's analysis columns follow
    item = window.browser._trial_items[view.trial_id]  # noqa: SLF001
    parent = item.parent()
    assert parent.child(item.row(), 6).text() == "complete"
    assert parent.child(item.row(), 7).text().endswith("N/kg")
    # the skeleton comes from the core's kinematics, in the background
    qtbot.waitUntil(lambda: window.view.overlay.has_skeleton, timeout=20_000)
    assert len(window.scene.bone_actors) >= 10


def test_a_running_analysis_can_be_cancelled(window, fresh_dir, qtbot):
    window.open_project(fresh_dir)
    view = window.open_trial("Eb015pi")
    worker = window.analyse()
    window.analysis.cancel_button.click()
    qtbot.waitUntil(lambda: not worker.is_running, timeout=30_000)
    assert window.statusBar().currentMessage() == "analysis cancelled"
    assert "cancelled" in window.analysis.status.text()
    assert window.project.analyses(view.trial_id) == []
    assert window.view.overlay is None and window.scene.bone_actors == []
    assert window.project.verify().ok  # no result folder left behind
    assert window.analysis.run_button.isEnabled()


def test_a_stored_analysis_is_shown_when_its_trial_opens(window, analysed_dir, qtbot):
    window.open_project(analysed_dir)
    view = window.open_trial("Eb015pi")
    ov = view.overlay
    assert ov is not None and ov.estimated_grf and ov.torques is not None
    assert ov.support and ov.support["right"].any() and ov.support["left"].any()
    assert window.last_open_ms < 3000
    assert window.analysis.grf_table.rowCount() > 0
    assert window.analysis.dof.currentData() == 38
    # support phases detected from the kinematics are shaded in every plot
    assert "kinematics" in window.plots.caption.text()
    # the skeleton follows (rebuilt by the core's kinematics with the stored settings)
    assert window.wait_for_background(20_000)
    ov = window.view.overlay
    assert ov.has_skeleton and len(window.scene.bone_actors) >= 10
    window.set_time(1.0)
    before = np.asarray(window.scene.joint_mesh.points).copy()
    np.testing.assert_allclose(before, np.nan_to_num(ov.joint_centres[ov.frame_at(1.0)]),
                               atol=1e-5)
    # drag the time cursor of the torque plot with the mouse, from 1 s to 3 s
    _drag_cursor(window, "torques", 3.0)
    assert window.cursor.time == pytest.approx(3.0, abs=0.05)
    after = np.asarray(window.scene.joint_mesh.points).copy()
    np.testing.assert_allclose(after, np.nan_to_num(ov.joint_centres[ov.frame_at(
        window.cursor.time)]), atol=1e-5)
    assert np.nanmax(np.linalg.norm(after - before, axis=1)) > 0.5  # it walked on
    assert all(ln.value() == pytest.approx(window.cursor.time)
               for ln in window.plots.cursor_lines)


def _drag_cursor(window: MainWindow, plot_key: str, t_end: float) -> None:
    """Press on the plot's cursor line, move the mouse in steps to ``t_end``, release."""
    from PySide6.QtCore import QEvent, QPoint, QPointF, Qt
    from PySide6.QtGui import QMouseEvent
    from PySide6.QtWidgets import QApplication

    plot = window.plots.plots[plot_key]
    line = window.plots._lines[plot_key]  # noqa: SLF001
    vb = plot.getViewBox()
    gv = window.plots.graphics
    y_mid = float(np.mean(vb.viewRange()[1]))

    def to_widget(t: float) -> QPoint:
        return gv.mapFromScene(vb.mapViewToScene(QPointF(t, y_mid)))

    start, end = to_widget(line.value()), to_widget(t_end)
    vp = gv.viewport()
    left, none = Qt.MouseButton.LeftButton, Qt.MouseButton.NoButton

    def send(kind, pos, button, buttons):
        QApplication.sendEvent(vp, QMouseEvent(kind, QPointF(pos), QPointF(vp.mapToGlobal(pos)),
                                               button, buttons,
                                               Qt.KeyboardModifier.NoModifier))

    send(QEvent.Type.MouseButtonPress, start, left, left)
    for f in np.linspace(0, 1, 8)[1:]:
        send(QEvent.Type.MouseMove,
             QPoint(int(start.x() + f * (end.x() - start.x())), start.y()), none, left)
    send(QEvent.Type.MouseButtonRelease, end, left, none)


def test_compare_view_shows_the_statistics_table(window, analysed_dir, qtbot):
    window.open_project(analysed_dir)
    ids = {t.name: t.id for t in window.project.trials()}
    window.compare_trials([ids["gait-raw"], ids["Eb015pi"]])
    cv = window.compare
    assert window.tabs.currentWidget() is cv
    assert cv.reference.currentData() == ids["gait-raw"]
    # layout of the method's tables 2 and 3: one row per trial and quantity
    header = [cv.table.horizontalHeaderItem(c).text() for c in range(cv.table.columnCount())]
    assert header == ["Trial", "Against", "Quantity", "RMS(p)", "E.A", "CC.A", "Deriv."]
    rows = _table(cv.table)
    assert [r[:2] for r in rows] == [["Eb015pi", "gait-raw"]] * len(rows)
    assert rows[0][2].startswith("GRF estimated (N/kg)")
    assert any("torque" in r[2] for r in rows)
    # the numbers are the core's statistics of the two stored, mass-normalised curves
    ref, other = cv.curves[ids["gait-raw"]], cv.curves[ids["Eb015pi"]]
    assert cv.time_mode.currentData() == "cycle"
    assert ref.cycle is not None and other.cycle is not None
    (rt, rv), (t, v) = ref.window(*ref.grf["estimated"], "cycle"), \
        other.window(*other.grf["estimated"], "cycle")
    assert rt[0] == pytest.approx(ref.cycle[0], abs=0.021)  # within a frame (50 Hz)
    assert rt[-1] == pytest.approx(ref.cycle[1], abs=0.021)
    x, ok = align(t, v, rt, "cycle")
    want = compare_curves(x[ok], rv[ok], 1 / np.median(np.diff(rt)))
    assert rows[0][3:7] == [fmt(want.rms_p), fmt(want.euclidean_average),
                            fmt(want.correlation_average), fmt(want.derivative_difference)]
    # normalised by mass: over a whole gait cycle the vertical reaction averages g
    for fz in (v[:, 2], rv[:, 2]):
        assert float(np.mean(fz)) == pytest.approx(9.81, abs=0.6)
    assert -1.0 <= want.correlation_average <= 1.0 and want.rms_p > 0
    # another time base gives other numbers, at once
    cv.time_mode.setCurrentIndex(cv.time_mode.findData("normalised"))
    assert _table(cv.table)[0][3] != rows[0][3]
    # measured GRF (plates) instead: the table follows
    cv.source.setCurrentIndex(cv.source.findData("measured"))
    rows = _table(cv.table)
    assert rows and rows[0][2].startswith("GRF measured")
    assert len(cv.plots["grf_z"].listDataItems()) == 2
