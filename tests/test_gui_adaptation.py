"""The adaptation dialogs and the study dialog, in a real window (pytest-qt, Xvfb).

The sample project (copied to a temporary folder) is opened in the real main window; a
trial is selected, the Adapt menu's dialogs are driven like a user would (typing into
the fields, clicking OK), and the tests check what the core stored in the real SQLite
project and what the window shows: the preview's numbers are the adapted body's, the
derived trial has its parent, parameters and analysis, the compare view shows both
trials and their validity verdicts as stored; a study writes its table (or, cancelled,
nothing).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from gaitlab_ui.adaptation_dialogs import (
    DIALOGS,
    NUMBER_ROWS,
    AdaptationDialog,
    parameters_from,
    stick_figure,
)
from gaitlab_ui.main_window import MainWindow
from gaitlab_ui.study_dialog import TABLE_COLUMNS, StudyDialog
from PySide6.QtCore import Qt

from gaitlab.adaptation.parameters import InterpolationParameters, RetargetParameters
from gaitlab.database.project import Project
from gaitlab.errors import ParameterError

pytestmark = pytest.mark.gui

TRIAL = "character1_erect_1"  # character1: 74.0 kg, 1.8 m (sample_data/README.md)


@pytest.fixture
def project_dir(sample_copy) -> Path:
    return sample_copy


def _select(window: MainWindow, project_dir: Path, name: str = TRIAL) -> int:
    window.open_project(project_dir)
    tid = window.project.trial(name).id
    window.browser.select_trials([tid])
    return tid


def _type(qtbot, dlg: AdaptationDialog, key: str, text: str) -> None:
    edit = dlg.editors[key]
    edit.selectAll()
    qtbot.keyClick(edit, Qt.Key.Key_Backspace)
    qtbot.keyClicks(edit, text)


def _table(table) -> list[list[str]]:
    return [[table.item(r, c).text() if table.item(r, c) else ""
             for c in range(table.columnCount())] for r in range(table.rowCount())]


def test_morphology_dialog_creates_analyses_and_compares_a_derived_trial(
        window, project_dir, qtbot):
    tid = _select(window, project_dir)
    existing = {t.id for t in window.project.trials()}
    action = window.adapt_actions["morphology"]
    window._update_adapt_actions()  # noqa: SLF001 - what opening the menu does
    assert action.isEnabled()
    action.trigger()
    dlg = window._adaptation_dialog  # noqa: SLF001
    assert isinstance(dlg, AdaptationDialog) and dlg.trial.id == tid
    assert dlg.wait_for_preview()
    assert not dlg.ok_button.isEnabled()  # scale 1, nothing else: no change
    before, same = dlg.preview_numbers
    assert before["stature_m"] == pytest.approx(same["stature_m"])
    assert before["mass_kg"] == pytest.approx(74.0)
    x0, z0 = stick_figure(dlg.original, dlg.frame_slider.value())

    _type(qtbot, dlg, "scale", "1.2")
    assert dlg.error.text() == "" and dlg.ok_button.isEnabled()
    qtbot.waitUntil(lambda: dlg.preview_key is not None
                    and dlg.preview_key[0].scale == 1.2, timeout=20_000)
    assert dlg.wait_for_preview()
    orig, adapted = dlg.preview_numbers
    # every length times 1.2; the mass by the tables' rule (stature squared)
    assert adapted["leg_m"] == pytest.approx(1.2 * orig["leg_m"], rel=1e-9)
    assert adapted["stature_m"] == pytest.approx(1.2 * orig["stature_m"], rel=1e-9)
    assert adapted["femur_tibia"] == pytest.approx(orig["femur_tibia"], rel=1e-9)
    assert adapted["mass_kg"] == pytest.approx(74.0 * 1.2**2, rel=1e-6)
    assert 0.8 < orig["leg_m"] < 1.0  # hip to ankle of a 1.8 m man
    legs = [k for k, *_r in NUMBER_ROWS].index("leg_m")
    assert dlg.table.item(legs, 1).text() == f"{orig['leg_m']:.3f}"
    assert dlg.table.item(legs, 2).text() == f"{adapted['leg_m']:.3f}"
    # the drawn figure is the adapted skeleton: its bones are 1.2 times as long
    xa, za = dlg.adapted_item.getData()
    bone0 = np.hypot(np.diff(x0[:2]), np.diff(z0[:2]))
    assert not np.allclose(xa, x0)
    xs, zs = stick_figure(dlg.adapted, dlg.adapted_frame(dlg.frame_slider.value()))
    np.testing.assert_allclose(xa, xs + dlg.adapted_shift)
    assert dlg.align_box.isChecked() and dlg.adapted_shift != 0.0
    np.testing.assert_allclose(za, zs)
    assert za.max() - za.min() > 1.1 * (z0.max() - z0.min())
    assert bone0 > 0

    qtbot.mouseClick(dlg.ok_button, Qt.MouseButton.LeftButton)
    runner = window._adaptation_runner  # noqa: SLF001
    assert runner is not None
    qtbot.waitUntil(lambda: not runner.is_running, timeout=60_000)
    assert runner.error is None, runner.error
    fractions = [f for f, _m in runner.progress_log]
    assert len(fractions) >= 4 and fractions == sorted(fractions)

    # stored in the real project: parent, parameters, analysis with validity
    with Project.open(project_dir, repair=False) as p:
        derived = [t for t in p.trials() if t.id not in existing]
        assert len(derived) == 1
        rec = derived[0]
        assert rec.kind == "retargeted" and rec.parents == (tid,)
        assert rec.parameters["retarget"]["scale"] == 1.2
        assert rec.parameters["retarget"]["femur_tibia"] is None
        (analysis,) = p.analyses(rec.id)
        assert analysis.status == "complete"
        assert analysis.summary["mass_kg"] == pytest.approx(74.0 * 1.44, rel=1e-3)
        assert analysis.summary["stature_m"] == pytest.approx(1.2 * orig["stature_m"],
                                                              rel=1e-3)
        validity = json.loads((analysis.result_dir / "validity.json").read_text())
        assert validity["verdict"] == analysis.summary["validity"]

    # the compare view: parent (reference) and derived trial, with the verdicts
    cv = window.compare
    assert window.tabs.currentWidget() is cv
    assert cv.checked_ids() == [tid, rec.id]
    assert cv.reference.currentData() == tid
    assert cv.curves[rec.id].mass_kg == pytest.approx(74.0 * 1.44, rel=1e-3)
    assert "estimated" in cv.curves[rec.id].grf and cv.curves[rec.id].cycle is not None
    header = [cv.validity_table.horizontalHeaderItem(c).text()
              for c in range(cv.validity_table.columnCount())]
    assert header == ["Check", TRIAL, rec.name]
    rows = _table(cv.validity_table)
    assert rows[0] == ["overall verdict", cv.validity[tid]["verdict"], validity["verdict"]]
    shown = {r[0]: r[2] for r in rows[1:]}
    for c in validity["checks"]:
        want = c["verdict"] if c["value"] is None else c["verdict"] + " ("
        assert shown[c["name"]].startswith(want)
    # the parent on the same checks (computed from its motion by the app)
    assert {c["name"] for c in cv.validity[tid]["checks"]} == \
        {c["name"] for c in validity["checks"]}
    assert rec.name in window.statusBar().currentMessage()
    assert window.project.verify().ok


@pytest.mark.parametrize(("kind", "values", "want"), [
    ("morphology", {"scale": "1.1", "femur_tibia": "", "upper_lower": "0.8",
                    "structure": 26, "gender": "female", "mass_kg": "80",
                    "mass_rule": "cube", "plant": "preserve"},
     (RetargetParameters(scale=1.1, upper_lower=0.8, structure=26, gender="female",
                         mass_kg=80.0, mass_rule="cube", plant="preserve"), None)),
    ("erect", {"erect": "0,9"}, (None, InterpolationParameters(erect=0.9))),
    ("step_length", {"step_length": " 1.3 ", "plant": "lock"},
     (None, InterpolationParameters(step_length=1.3))),
    ("velocity", {"velocity": "0.8"}, (None, InterpolationParameters(velocity=0.8))),
])
def test_each_dialog_maps_its_entries_to_the_core_parameters(kind, values, want):
    assert parameters_from(kind, values) == want
    assert set(values) <= set(DIALOGS[kind][1])


def test_invalid_values_show_the_core_message_and_disable_ok(window, project_dir, qtbot):
    tid = _select(window, project_dir)
    before = {t.id for t in window.project.trials()}
    # from the project browser's context menu
    menu = window.browser.build_menu([tid])
    (adapt,) = [a.menu() for a in menu.actions() if a.text() == "Adapt"]
    assert [a.text() for a in adapt.actions() if a.text()] == [
        "Morphology…", "Erect percentile…", "Step length…", "Velocity…", "Study…"]
    [a for a in adapt.actions() if a.text() == "Step length…"][0].trigger()
    dlg = window._adaptation_dialog  # noqa: SLF001
    assert dlg is not None and dlg.kind == "step_length" and dlg.trial.id == tid
    assert dlg.wait_for_preview()
    _type(qtbot, dlg, "step_length", "3")
    assert dlg.error.text() == str(ParameterError("step_length", 3.0,
                                                  "a value between 0.7 and 1.5"))
    assert not dlg.ok_button.isEnabled()
    _type(qtbot, dlg, "step_length", "long")
    assert dlg.error.text() == "invalid step_length='long': expected a number"
    assert not dlg.ok_button.isEnabled()
    _type(qtbot, dlg, "step_length", "1.2")
    assert dlg.error.text() == "" and dlg.ok_button.isEnabled()
    qtbot.waitUntil(lambda: dlg.preview_key is not None
                    and dlg.preview_key[1].step_length == 1.2, timeout=20_000)
    assert dlg.wait_for_preview()
    orig, adapted = dlg.preview_numbers
    # strides 1.2 times longer at the same cadence: 1.2 times faster
    assert adapted["speed_m_s"] == pytest.approx(1.2 * orig["speed_m_s"], rel=0.02)
    assert adapted["leg_m"] == pytest.approx(orig["leg_m"])
    assert 1.2 < orig["speed_m_s"] < 1.5  # the trial walks at 1.35 m/s
    # OK with an invalid value creates nothing
    _type(qtbot, dlg, "step_length", "0.5")
    assert not dlg.ok_button.isEnabled() and "0.7 and 1.5" in dlg.error.text()
    dlg.reject()
    assert window._adaptation_runner is None  # noqa: SLF001
    assert {t.id for t in window.project.trials()} == before


def test_a_study_can_be_cancelled_then_run(window, project_dir, qtbot, tmp_path):
    tid = _select(window, project_dir)
    before = {t.id for t in window.project.trials()}
    out = tmp_path / "studies" / "erect"
    dlg = window.study_dialog(out_dir=out)
    assert isinstance(dlg, StudyDialog) and dlg.trial.id == tid
    dlg.set_kind("erect")
    assert dlg.values() == [0.8, 0.9, 1.0, 1.1, 1.2]  # the method's range by default
    dlg.values_edit.setText("0.9 1.4")
    assert "between 0.8 and 1.2" in dlg.error.text() and not dlg.run_button.isEnabled()
    dlg.values_edit.setText("0.9 1.0 1.1")
    assert dlg.run_button.isEnabled()
    dlg.workers.setValue(1)

    # cancelled once the first value is done (its plot written): nothing is left
    worker = dlg.run()
    assert worker is not None and dlg.cancel_button.isEnabled()
    worker.progress.connect(lambda _f, m: dlg.cancel_button.click()
                            if m.startswith("erect =") else None)
    qtbot.waitUntil(lambda: not dlg.is_running, timeout=60_000)
    assert dlg.result is None and "cancelled" in dlg.status.text()
    messages = [m for _f, m in dlg.progress_log]
    assert "erect = 0.9" in messages and "writing the table and plots" not in messages
    assert not out.exists() and not out.parent.exists()
    assert {t.id for t in window.project.trials()} == before

    # run again with two values, to the end
    dlg.values_edit.setText("0.9 1.1")
    worker = dlg.run()
    qtbot.waitUntil(lambda: not dlg.is_running, timeout=60_000)
    assert dlg.result is not None, dlg.status.text()
    doc = json.loads((out / "table.json").read_text())
    assert [r["value"] for r in doc["rows"]] == [0.9, 1.1]
    assert sorted(p.name for p in out.iterdir()) == [
        "grf_erect_0_9.png", "grf_erect_1_1.png", "grf_erect_all.png", "table.csv",
        "table.json"]
    header = [dlg.table.horizontalHeaderItem(c).text() for c in range(len(TABLE_COLUMNS))]
    assert header == list(TABLE_COLUMNS)
    rows = _table(dlg.table)
    for shown, r in zip(rows, doc["rows"], strict=True):
        assert shown[0] == f"{r['value']:g}"
        assert shown[2] == f"{r['grf_scale']:.3f}"
        assert shown[5] == r["validity"]["verdict"]
        # a bent or more erect style on the same body: about its weight again
        assert 0.8 < r["grf_scale"] < 1.2
    assert str(out) in dlg.files_label.text()
    assert {t.id for t in window.project.trials()} == before  # a study adds no trial
