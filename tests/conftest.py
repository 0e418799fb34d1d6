"""Shared fixtures. GUI tests run under the virtual X server started by scripts/test."""

from __future__ import annotations

import os

import pytest

# Outside scripts/test (e.g. an IDE run without a display) fall back to Qt's offscreen platform;
# VTK-backed widgets then need a real X server and skip themselves.
if not os.environ.get("DISPLAY") and "QT_QPA_PLATFORM" not in os.environ:
    os.environ["QT_QPA_PLATFORM"] = "offscreen"


@pytest.fixture
def studio_settings(tmp_path):
    """A QSettings stored in a temporary INI file, so tests never touch the user's layout."""
    from PySide6.QtCore import QSettings

    return QSettings(str(tmp_path / "studio.ini"), QSettings.Format.IniFormat)


@pytest.fixture
def main_window(qtbot, studio_settings):
    """The real main window with every registered panel, closed (engine shut down) afterwards."""
    from studio.gui.app import make_app
    from studio.gui.main_window import MainWindow

    make_app()
    window = MainWindow(settings=studio_settings)
    qtbot.addWidget(window)
    window.show()
    qtbot.waitExposed(window)
    yield window
    window.close()
