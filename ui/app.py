"""The application: the QApplication, its look, and running the main window.

:func:`run_gui` is what ``gaitlab gui`` (:mod:`gaitlab_ui.gui_command`) calls;
:func:`main` runs the same from ``python -m gaitlab_ui.app [PROJECT] [--trial NAME]
[--time SECONDS] [--screenshot PNG]``.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from PySide6.QtCore import QEvent, Qt
from PySide6.QtGui import QColor, QPalette
from PySide6.QtWidgets import QApplication

from gaitlab import __version__
from gaitlab.cli.main import run_command
from gaitlab.errors import GaitlabError, ParameterError

from .settings import APPLICATION, ORGANISATION, AppSettings

__all__ = ["create_application", "run_gui", "main", "DEFAULT_SIZE"]

#: Window size (px) of a scripted screenshot.
DEFAULT_SIZE = (1600, 1000)


def _palette() -> QPalette:
    """A calm light palette on Fusion, the same on every platform."""
    p = QPalette()
    base, window, text = QColor("#ffffff"), QColor("#eef1f4"), QColor("#1b2631")
    p.setColor(QPalette.ColorRole.Window, window)
    p.setColor(QPalette.ColorRole.WindowText, text)
    p.setColor(QPalette.ColorRole.Base, base)
    p.setColor(QPalette.ColorRole.AlternateBase, QColor("#f5f7f9"))
    p.setColor(QPalette.ColorRole.Text, text)
    p.setColor(QPalette.ColorRole.Button, QColor("#e4e8ec"))
    p.setColor(QPalette.ColorRole.ButtonText, text)
    p.setColor(QPalette.ColorRole.Highlight, QColor("#2e6da4"))
    p.setColor(QPalette.ColorRole.HighlightedText, QColor("#ffffff"))
    p.setColor(QPalette.ColorRole.ToolTipBase, QColor("#fffbe6"))
    p.setColor(QPalette.ColorRole.ToolTipText, text)
    p.setColor(QPalette.ColorRole.PlaceholderText, QColor("#85929e"))
    return p


def create_application(argv: list[str] | None = None) -> QApplication:
    """The QApplication (the existing one if there is one), styled for gaitlab."""
    app = QApplication.instance()
    if app is None:
        app = QApplication(list(argv) if argv is not None else [sys.argv[0]])
    app.setOrganizationName(ORGANISATION)
    app.setApplicationName(APPLICATION)
    app.setApplicationDisplayName("gaitlab")
    app.setApplicationVersion(__version__)
    app.setStyle("Fusion")
    app.setPalette(_palette())
    app.setAttribute(Qt.ApplicationAttribute.AA_DontShowIconsInMenus, False)
    return app


def _check_display() -> None:
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
        or os.environ.get("QT_QPA_PLATFORM")
    ):
        raise GaitlabError(
            "no display: run gaitlab on a desktop, or under a virtual display "
            "(xvfb-run -a gaitlab ...; scripts/run.sh does this)"
        )


def run_gui(
    project: str | Path | None = None,
    *,
    trial: str | None = None,
    time_s: float | None = None,
    screenshot: str | Path | None = None,
    size: tuple[int, int] | None = None,
    settings_path: str | Path | None = None,
    camera: str | None = None,
) -> int:
    """Open the main window (optionally on ``project``, ``trial``, at ``time_s``, with the
    3D view's ``camera`` preset).

    With ``screenshot`` the window is drawn in that state, saved as a PNG and the
    function returns 0 without entering the event loop; the user's settings are read but
    never changed then.  Raises :class:`GaitlabError` for a bad project, trial or time.
    """
    _check_display()
    app = create_application()
    from .main_window import MainWindow  # after the QApplication: it builds widgets

    settings = AppSettings(settings_path, read_only=screenshot is not None)
    window = MainWindow(settings, restore=screenshot is None)
    if screenshot is not None or size is not None:
        w, h = size or DEFAULT_SIZE
        window.resize(w, h)
    try:
        if project is not None:
            window.open_project(project)
        else:
            window.open_initial_project()
        if trial is not None:
            if window.project is None:
                raise ParameterError("--trial", trial, "a trial of an open project "
                                     "(give the PROJECT folder)")
            ref: int | str = trial
            window.open_trial(ref)
        elif window.project is not None and screenshot is not None:
            first = window.browser.visible_trial_ids()
            if first:
                window.open_trial(first[0])
        if camera is not None:
            window.set_camera_preset(camera)
        if time_s is not None:
            window.set_time(float(time_s))
        window.show()
        if screenshot is not None:
            app.processEvents()
            window.wait_for_background()  # the skeleton of a stored analysis
            window.save_screenshot(screenshot)
            _destroy(window)
            return 0
    except BaseException:
        window.settings.read_only = True  # a failed start must not overwrite the layout
        _destroy(window)
        raise
    status = int(app.exec())
    _destroy(window)
    return status


def _destroy(window) -> None:
    """Close and delete ``window`` now, while the display is there (its slots hold
    references to it: left to the garbage collector it would outlive the display when
    the caller stops a virtual X server before exiting)."""
    window.close()
    window.deleteLater()
    QApplication.sendPostedEvents(None, QEvent.Type.DeferredDelete)
    QApplication.processEvents()


def main(argv: list[str] | None = None) -> int:
    """``python -m gaitlab_ui.app``: the arguments of ``gaitlab gui``, run directly.

    Errors a user can provoke are one line on standard error (exit status 1), as with
    the ``gaitlab`` command line.
    """
    import argparse

    from . import gui_command

    parser = argparse.ArgumentParser(prog="gaitlab gui", description=gui_command.HELP)
    gui_command.add_arguments(parser)
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    return run_command(gui_command.run, args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
