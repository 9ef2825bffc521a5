"""Shared fixtures: the real public captures beside the repository."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.fail(f"the shared captures are missing: expected them at {SHARED_DATA}")
    return SHARED_DATA


@pytest.fixture
def sample_copy(tmp_path) -> Path:
    """A copy of the sample project (tests never write into ``sample_data/``)."""
    import shutil

    from gaitlab.database.atomic import READ_ONLY_MODE

    sample = REPO / "sample_data"
    if not (sample / "gaitlab.db").is_file():
        pytest.fail(f"the sample project is missing: expected it at {sample} "
                    "(`gaitlab sample` makes it)")
    root = tmp_path / "sample"
    shutil.copytree(sample, root, ignore=shutil.ignore_patterns("*-wal", "*-shm"))
    # originals read-only, as gaitlab wrote them: a git checkout does not keep file modes
    for f in (root / "originals").rglob("*"):
        if f.is_file():
            f.chmod(READ_ONLY_MODE)
    return root


def destroy_window(qtbot, w) -> None:
    """Close and delete a window now, while the X server is there: the window's slots
    hold references to it, so it would otherwise live until interpreter exit, after
    pytest-xvfb has stopped the server (and Qt's exit then fails on the lost display)."""
    w.close()  # closes its dialogs, stops their workers, closes the project
    w.deleteLater()
    qtbot.wait(10)


@pytest.fixture
def window(qtbot, tmp_path):
    """The desktop app's main window, shown at 1400 x 900, with its own settings file."""
    from gaitlab_ui.main_window import MainWindow
    from gaitlab_ui.settings import AppSettings

    w = MainWindow(AppSettings(tmp_path / "settings.ini"), restore=False)
    w.resize(1400, 900)
    qtbot.addWidget(w)
    w.show()
    yield w
    destroy_window(qtbot, w)


@pytest.fixture
def ik_blocks_solved(monkeypatch) -> list[int]:
    """The frame count of each block the OpenSim model's inverse kinematics solves
    (``gaitlab.model.opensim_ik._pose_block`` wrapped), in order: what ran before a
    cancel."""
    from gaitlab.model import opensim_ik

    solved: list[int] = []
    block = opensim_ik._pose_block

    def counted(*args):
        solved.append(args[1].n_frames)
        return block(*args)

    monkeypatch.setattr(opensim_ik, "_pose_block", counted)
    return solved
