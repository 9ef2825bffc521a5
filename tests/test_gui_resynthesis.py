"""The Resynthesize dialog in a real window (pytest-qt, Xvfb), on a copy of the sample.

The dialog runs the core's resynthesis (MuJoCo) of a sample trial onto another trial's
character, one gait cycle (a few seconds); the tests check what it stored in the real
SQLite project (kind, parent, parameters), that the report it shows holds the stored
report's numbers, that the compare view holds both trials with the measured (plates)
and simulated contact GRF, and that the 3D view draws both skeletons at the cursor's
time.  A cancelled run leaves the project as it was, and so does closing the window in
the middle of one (which must not wait for the run's thread to time out).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from gaitlab_ui.main_window import MainWindow
from gaitlab_ui.resynthesis_dialog import STORING_FRACTION, ResynthesisDialog
from gaitlab_ui.settings import AppSettings
from PySide6.QtCore import Qt

from gaitlab.database.project import Project

pytestmark = pytest.mark.gui

SOURCE = "character1_erect_1"
OTHER = "character2_erect"


@pytest.fixture
def project_dir(sample_copy) -> Path:
    return sample_copy


def _dialog(window: MainWindow, project_dir: Path) -> ResynthesisDialog:
    window.open_project(project_dir)
    window.open_trial(SOURCE)
    dlg = window.resynthesize_dialog()
    assert isinstance(dlg, ResynthesisDialog) and dlg.source.name == SOURCE
    return dlg


def _listing(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*")
                  if not p.name.startswith("gaitlab.db"))


def test_resynthesis_onto_another_character_opens_beside_its_source(window, project_dir,
                                                                     qtbot):
    dlg = _dialog(window, project_dir)
    project = window.project
    src, other = project.trial(SOURCE), project.trial(OTHER)
    before = {t.id for t in project.trials()}
    # the other trial's character: its subject's mass and stature
    dlg.select_target(other.id)
    scale, mass = dlg.target_values()
    assert mass == 69.7 and scale == pytest.approx(1.70 / 1.80)
    assert not dlg.scale.isEnabled()  # only the custom target edits them
    assert dlg.scale.value() == pytest.approx(scale, abs=1e-3)
    dlg.cycles.setValue(1)
    dlg.name.setText("c1-as-c2")
    emitted: list[tuple[int, int]] = []
    dlg.resynthesized.connect(lambda s, n: emitted.append((s, n)))
    qtbot.mouseClick(dlg.run_button, Qt.MouseButton.LeftButton)
    assert dlg.is_running and not dlg.run_button.isEnabled() and dlg.cancel_button.isEnabled()
    qtbot.waitUntil(lambda: not dlg.is_running, timeout=60_000)
    assert dlg.error is None, dlg.error
    assert len(emitted) == 1 and dlg.new_trial is not None
    src_id, new_id = emitted[0]
    assert src_id == src.id and new_id not in before

    # in the real SQLite project (a connection of its own)
    with Project.open(project_dir, repair=False) as p:
        new = p.trial(new_id)
        assert new.name == "c1-as-c2" and new.kind == "resynthesized"
        assert new.parents == (src.id,) and new.subject == src.subject
        target = new.parameters["target"]
        assert target["mass_kg"] == pytest.approx(69.7)
        assert target["scale"] == pytest.approx(scale, abs=1e-3)
        assert new.parameters["settings"]["cycles"] == 1
        assert new.parameters["parent"] == SOURCE
        (rep_a,) = p.analyses(new_id)
        stored = json.loads((rep_a.result_dir / "report.json").read_text())
        assert p.load_capture(new_id).metadata.mass_kg == pytest.approx(69.7)
    assert stored["cycles"] == 1 and stored["target_mass_kg"] == pytest.approx(69.7)

    # the report's numbers, as the dialog shows them
    rows = dict(dlg.rows())
    assert rows["Tracking error, joints"] == f"{stored['joint_rmse_deg']:.2f}° RMSE"
    assert rows["Feedback share of the torque"] == f"{stored['feedback_share']:.2f}"
    assert rows["Root assist, force"] == f"{stored['assist_force_rms_pct_bw']:.1f} %BW RMS"
    key = f"Contact GRF vs source ({stored['grf_source']}), vertical r"
    assert rows[key] == f"{stored['grf_vertical_r']:.3f}"
    assert rows["Contact GRF, vertical RMSE"] == \
        f"{stored['grf_vertical_rmse_n_per_kg']:.2f} N/kg"
    assert 0.0 < stored["feedback_share"] < 1.0 and stored["joint_rmse_deg"] < 10.0

    # the compare view: both trials, the source the reference, plates vs contact GRF
    cmp_ = window.compare
    assert window.tabs.currentWidget() is cmp_
    assert cmp_.checked_ids() == sorted([src.id, new_id])
    assert cmp_.reference.currentData() == src.id
    assert cmp_.source.currentData() == "measured"
    assert {"measured"} <= set(cmp_.curves[src.id].grf) and \
        {"measured"} <= set(cmp_.curves[new_id].grf)
    # per kg of each one's own body: the target character's mass, not its subject's
    assert cmp_.curves[new_id].mass_kg == pytest.approx(69.7)
    assert cmp_.curves[src.id].mass_kg == pytest.approx(74.0)
    grf_rows = [r for r in cmp_.rows if r[0] == "c1-as-c2" and r[2].startswith("GRF")]
    assert grf_rows and grf_rows[0][1] == SOURCE
    stats = grf_rows[0][3]
    assert stats["n"] > 100 and np.isfinite(stats["rms_p"]) and stats["rms_p"] > 0
    # the simulated contact forces (the new trial's virtual plates), per kg of 69.7
    plates = window.project.load_capture(new_id).canonical_plates()
    t_new, f_new = cmp_.curves[new_id].grf["measured"]
    assert np.allclose(f_new, sum(np.nan_to_num(pl.force) for pl in plates) / 69.7)
    assert 3.0 < np.mean(f_new[:, 2]) < 15.0  # N/kg: the floor carries (most of) its weight

    # the 3D view: the new trial with its own skeleton and the source's
    qtbot.waitUntil(lambda: window.scene.skeleton_count == 2, timeout=30_000)
    scene = window.scene
    assert window.trial.id == new_id and scene.companion_name == SOURCE
    comp = scene.companion
    t = 0.5
    window.set_time(t)
    j = comp.frame_at(t)
    # the bones are the source's joint centres at the cursor's time
    for actor, bone in list(zip(scene.companion_bone_actors, comp.bones, strict=True))[:5]:
        m = actor.GetUserMatrix()
        start = comp.joint_centres[j, bone.proximal]
        if np.all(np.isfinite(start)) and not bone.start:
            assert actor.GetVisibility()
            got = np.array([m.GetElement(i, 3) for i in range(3)])
            assert np.allclose(got, start, atol=1e-6)
    # the two skeletons walk together: the scaled character's pelvis near the source's
    own = window.view.overlay
    names = list(own.joint_names)
    k = names.index("pelvis:origin")
    mine = own.joint_centres[own.frame_at(t), k]
    theirs = comp.joint_centres[j, list(comp.joint_names).index("pelvis:origin")]
    assert np.linalg.norm((mine - theirs)[:2]) < 0.15  # m, in the walking plane
    window.scene.render_now()


def test_cancel_mid_run_leaves_the_project_unchanged(window, project_dir, qtbot):
    dlg = _dialog(window, project_dir)
    ids = [t.id for t in window.project.trials()]
    files = _listing(project_dir)
    dlg.cycles.setValue(1)
    dlg.start()
    # past the source's analysis, in the resynthesis proper
    qtbot.waitUntil(lambda: dlg.progress.value() >= 160, timeout=30_000)
    assert dlg.progress.value() < 1000 * STORING_FRACTION and dlg.cancel_button.isEnabled()
    with qtbot.waitSignal(dlg.worker.done, timeout=30_000):
        qtbot.mouseClick(dlg.cancel_button, Qt.MouseButton.LeftButton)
    assert dlg.was_cancelled and dlg.new_trial is None and dlg.error is None
    assert "cancelled" in dlg.status.text()
    assert dlg.run_button.isEnabled() and not dlg.cancel_button.isEnabled()
    assert [t.id for t in window.project.trials()] == ids
    with Project.open(project_dir, repair=False) as p:
        assert [t.id for t in p.trials()] == ids
    assert _listing(project_dir) == files


def test_closing_the_window_mid_run_cancels_at_once(qtbot, project_dir, tmp_path):
    import time

    w = MainWindow(AppSettings(tmp_path / "settings.ini"), restore=False)
    qtbot.addWidget(w)
    w.show()
    dlg = _dialog(w, project_dir)
    ids = [t.id for t in w.project.trials()]
    files = _listing(project_dir)
    dlg.cycles.setValue(1)
    dlg.start()
    qtbot.waitUntil(lambda: dlg.progress.value() >= 50, timeout=30_000)
    t0 = time.perf_counter()
    w.close()  # cancels the run and waits for its thread
    assert time.perf_counter() - t0 < 5.0
    assert dlg.worker.wait(0)  # its thread has ended
    qtbot.waitUntil(lambda: dlg.was_cancelled and not dlg.is_running, timeout=2_000)
    assert dlg.new_trial is None
    w.deleteLater()
    qtbot.wait(10)
    with Project.open(project_dir, repair=False) as p:
        assert [t.id for t in p.trials()] == ids
    assert _listing(project_dir) == files


def test_comparing_the_open_trial_draws_the_other_skeleton(window, project_dir, qtbot):
    window.open_project(project_dir)
    p = window.project
    a, b, c = (p.trial(n).id for n in (SOURCE, "character1_erect_2", OTHER))
    window.open_trial(a)
    assert window.scene.skeleton_count == 0  # a capture: nothing analysed yet
    window.compare_trials([a, b])
    qtbot.waitUntil(lambda: window.scene.skeleton_count == 2, timeout=30_000)
    assert window.trial.id == a and window.scene.companion_name == "character1_erect_2"
    # the other trial's skeleton follows the cursor, at its own frames
    comp = window.scene.companion
    assert comp.n_frames == p.trial(b).frames
    window.set_time(1.0)
    assert window.scene._companion_moving[0].valid[comp.frame_at(1.0)]  # noqa: SLF001
    # another pair with the open trial: that one's skeleton instead
    window.compare_trials([a, c])
    qtbot.waitUntil(lambda: window.scene.companion_name == OTHER, timeout=30_000)
    assert window.scene.skeleton_count == 2
    # a comparison without it: removed; the open trial keeps its own
    window.compare_trials([b, c])
    qtbot.waitUntil(lambda: window.scene.companion is None, timeout=5_000)
    assert window.scene.skeleton_count == 1 and window.trial.id == a


def test_too_many_cycles_is_reported_in_the_dialog(window, project_dir, qtbot):
    dlg = _dialog(window, project_dir)
    ids = [t.id for t in window.project.trials()]
    dlg.cycles.setValue(20)  # the trial holds three
    dlg.start()
    qtbot.waitUntil(lambda: not dlg.is_running, timeout=30_000)
    assert dlg.new_trial is None and not dlg.was_cancelled
    assert dlg.error is not None and "cycles" in dlg.error and "at most" in dlg.error
    assert dlg.status.text() == f"resynthesis failed: {dlg.error}"
    assert "\n" not in dlg.error and "Traceback" not in dlg.error
    assert dlg.run_button.isEnabled() and dlg.rows() == []
    assert [t.id for t in window.project.trials()] == ids


def test_the_browser_menu_resynthesizes_the_trial_it_was_opened_on(window, project_dir):
    window.open_project(project_dir)
    tid = window.project.trial(OTHER).id
    menu = window.browser.build_menu([tid])
    (action,) = [a for a in menu.actions() if a.text() == "Resynthesize…"]
    assert action.isEnabled()
    action.trigger()
    dlg = window._resynthesis_dialog  # noqa: SLF001
    assert isinstance(dlg, ResynthesisDialog) and dlg.source.name == OTHER
    assert not dlg.is_running
    dlg.close()
    two = window.browser.build_menu([tid, window.project.trial(SOURCE).id])
    assert not [a for a in two.actions() if a.text() == "Resynthesize…"][0].isEnabled()


def test_the_dialog_offers_the_balance_strategies(window, project_dir):
    """The "Balance" choice: the core's strategies (BALANCE), the default first; the
    momentum plan gives the settings ``with_balance`` makes."""
    from gaitlab_ui.resynthesis_dialog import BALANCE_CHOICES

    from gaitlab.synthesis.resynthesis import BALANCE, ResynthesisSettings, with_balance

    dlg = _dialog(window, project_dir)
    assert [k for k, _ in BALANCE_CHOICES] == list(BALANCE)
    assert dlg.balance.currentData() == "whole-body"
    assert dlg.settings().reference.com_weight == ResynthesisSettings().reference.com_weight
    dlg.balance.setCurrentIndex(dlg.balance.findData("momentum-plan"))
    got = dlg.settings()
    want = with_balance(ResynthesisSettings(cycles=got.cycles), "momentum-plan")
    assert got.controller == want.controller and got.reference == want.reference
    assert got.controller.mpc_horizon_s > 0
    dlg.close()
