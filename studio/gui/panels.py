"""The registry of dockable panels of the main window.

A panel is any QWidget built by ``factory(window)`` where ``window`` is the
:class:`~studio.gui.main_window.MainWindow` (it offers ``window.engine_bridge`` for background
work, ``window.show_error``, and ``window.studio``, the open session). To add a panel, append a
:class:`PanelSpec` to :data:`PANELS` (or call :func:`register` from a package's import); a panel that
has ``open_session(path)`` gets every session the window opens, ``busy_reason()`` is asked before the
window closes, ``shutdown()`` is called when it does.
Factories import their module lazily so a panel's heavy imports (VTK, say) cost nothing until used.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Callable

from PySide6.QtCore import Qt


@dataclass(frozen=True)
class PanelSpec:
    key: str  # stable objectName for saved layouts
    title: str
    target: str  # "module:callable" building the widget from the main window
    area: Qt.DockWidgetArea = Qt.DockWidgetArea.RightDockWidgetArea
    shortcut: str = ""
    tab_with: str = ""  # key of a panel to share a tabbed dock with (the first one is shown)
    below: str = ""     # key of a panel to sit under (a strip of the same dock area)

    def build(self, window) -> "object":
        module, _, attr = self.target.partition(":")
        factory: Callable = getattr(importlib.import_module(module), attr)
        return factory(window)


PANELS: list[PanelSpec] = [
    PanelSpec("inspector", "Hemoglobin inspector", "studio.gui.inspector.panel:InspectorPanel",
              Qt.DockWidgetArea.LeftDockWidgetArea, "Ctrl+2"),
    PanelSpec("activity", "Activity", "studio.gui.activity:ActivityPanel",
              Qt.DockWidgetArea.LeftDockWidgetArea, "Ctrl+0", below="inspector"),
    PanelSpec("rig", "Rig control", "studio.gui.rig.panel:RigPanel",
              Qt.DockWidgetArea.LeftDockWidgetArea, "Ctrl+1", tab_with="inspector"),
    PanelSpec("calibration", "Calibration review", "studio.gui.calibration.panel:CalibrationPanel",
              Qt.DockWidgetArea.LeftDockWidgetArea, "Ctrl+3", tab_with="inspector"),
    PanelSpec("browser", "Session browser", "studio.gui.browser:SessionBrowser",
              Qt.DockWidgetArea.LeftDockWidgetArea, "Ctrl+4", tab_with="inspector"),
    PanelSpec("viewer", "Stereo and mesh viewer", "studio.gui.viewer.panel:ViewerPanel",
              Qt.DockWidgetArea.LeftDockWidgetArea, "Ctrl+5", tab_with="inspector"),
    PanelSpec("takes", "Take inspector", "studio.gui.inspector.take_panel:TakeInspectorPanel",
              Qt.DockWidgetArea.LeftDockWidgetArea, "Ctrl+6", tab_with="inspector"),
    PanelSpec("georeview", "Geometry and sync review", "studio.gui.georeview.panel:GeoReviewPanel",
              Qt.DockWidgetArea.LeftDockWidgetArea, "Ctrl+7", tab_with="inspector"),
]


def register(spec: PanelSpec) -> PanelSpec:
    """Add a panel (a panel of that key is replaced) — for packages that bring one (a mesh viewer)."""
    PANELS[:] = [p for p in PANELS if p.key != spec.key] + [spec]
    return spec
