"""Regenerate the README's screenshots under a virtual X server:

    xvfb-run -a -s "-screen 0 1920x1080x24" .venv/bin/python scripts/screenshots.py

Opens the real main window on a throw-away settings file, loads the built-in sample, runs the
Δ-hemoglobin inversion in the engine, pins the probe on a cheek and saves PNGs to docs/img/.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from PySide6.QtCore import QSettings

from studio.gui.app import make_app
from studio.gui.main_window import MainWindow

OUT = Path(__file__).resolve().parent.parent / "docs" / "img"


def wait(app, predicate, timeout=180.0) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            sys.exit("timed out")
        app.processEvents()
        time.sleep(0.01)


def settle(app, seconds=0.4) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        app.processEvents()
        time.sleep(0.01)


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    app = make_app()
    settings = QSettings(str(Path(tempfile.mkdtemp()) / "s.ini"), QSettings.Format.IniFormat)
    window = MainWindow(settings=settings)
    window.resize(1600, 950)
    window.show()
    inspector = window.panels["inspector"]
    inspector.load_sample()
    wait(app, lambda: inspector.pixels is not None)
    inspector.run()
    wait(app, lambda: inspector.result is not None)
    inspector.view.set_roi(slice(250, 300), slice(120, 175))
    inspector.view.probe(280, 150, pin=True)
    settle(app)
    window.grab().save(str(OUT / "inspector.png"))
    inspector.show_map("hemoglobin")
    settle(app)
    inspector.grab().save(str(OUT / "inspector-hemoglobin.png"))
    window.show_panel("rig")
    settle(app)
    window.grab().save(str(OUT / "rig-panel.png"))
    window.close()
    print(f"screenshots in {OUT}")


if __name__ == "__main__":
    main()
