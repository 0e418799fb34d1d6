"""The studio's main window: dockable panels from :mod:`studio.gui.panels`, saved layout, engine.

The window owns one :class:`~studio.engine.Engine` (worker threads) behind an
:class:`~studio.gui.bridge.EngineBridge`; panels submit their long work through
``window.engine_bridge.submit`` and never block the GUI thread.
"""

from __future__ import annotations

from PySide6.QtCore import QByteArray, QSettings, Qt
from PySide6.QtGui import QAction, QKeySequence
from PySide6.QtWidgets import QDockWidget, QFileDialog, QLabel, QMainWindow, QMessageBox, QWidget

from studio import __version__
from studio.engine import Engine
from studio.gui.bridge import EngineBridge
from studio.gui.panels import PANELS, PanelSpec

LAYOUT_VERSION = 1  # bump when panels change so a stale saved layout is ignored, not misapplied


class MainWindow(QMainWindow):
    """Main window. ``panels[key]`` is each panel's widget, ``docks[key]`` its dock."""

    def __init__(self, settings: QSettings | None = None, engine: Engine | None = None,
                 panels: list[PanelSpec] | None = None):
        super().__init__()
        self.setWindowTitle(f"Six-primary studio {__version__}")
        self.resize(1500, 950)
        self.settings = settings or QSettings("six-primary-studio", "studio")
        self.engine = engine or Engine(max_workers=2)
        self.engine_bridge = EngineBridge(self.engine, self)
        self.panels: dict[str, QWidget] = {}
        self.docks: dict[str, QDockWidget] = {}
        self.setDockNestingEnabled(True)
        # Panels are docks; the central area only holds a hint and collapses to nothing.
        hint = QLabel("")
        hint.setMaximumSize(0, 0)
        self.setCentralWidget(hint)
        file_menu = self.menuBar().addMenu("&File")
        open_action = QAction("Open session…", self)
        open_action.setShortcut(QKeySequence.StandardKey.Open)
        open_action.triggered.connect(self._choose_session)
        file_menu.addAction(open_action)
        self.session_path = None
        self._view_menu = self.menuBar().addMenu("&View")
        specs = panels if panels is not None else PANELS
        for spec in specs:
            self._add_panel(spec)
        self._tab_fronts = [spec.tab_with for spec in specs if spec.tab_with in self.docks]
        for spec in specs:  # main work areas share tabs so each gets the full width
            if spec.tab_with in self.docks:
                self.tabifyDockWidget(self.docks[spec.tab_with], self.docks[spec.key])
                self.docks[spec.tab_with].raise_()

        self._view_menu.addSeparator()
        reset = QAction("Reset layout", self)
        reset.triggered.connect(self.reset_layout)
        self._view_menu.addAction(reset)
        help_menu = self.menuBar().addMenu("&Help")
        about = QAction("About", self)
        about.triggered.connect(self._about)
        help_menu.addAction(about)
        self._default_state = self.saveState(LAYOUT_VERSION)  # placement before any saved layout
        self._layout_restored = self.restore_layout()
        self._first_show = True
        self.statusBar().showMessage("Ready")

    # -- panels --------------------------------------------------------------------------------
    def show_panel(self, key: str) -> None:
        """Bring a panel's dock to the front (e.g. the tab of a tabbed dock)."""
        dock = self.docks[key]
        dock.show()
        dock.raise_()

    def _add_panel(self, spec: PanelSpec) -> None:
        widget = spec.build(self)
        dock = QDockWidget(spec.title, self)
        dock.setObjectName(f"dock-{spec.key}")
        dock.setWidget(widget)
        self.addDockWidget(spec.area, dock)
        toggle = dock.toggleViewAction()
        if spec.shortcut:
            toggle.setShortcut(QKeySequence(spec.shortcut))
        self._view_menu.addAction(toggle)
        self.panels[spec.key] = widget
        self.docks[spec.key] = dock

    # -- sessions ------------------------------------------------------------------------------
    def open_session(self, path) -> bool:
        """Open a capture session folder: validate it, then hand it to every panel that has an
        ``open_session(path)`` (the calibration review, say). A session that does not validate
        gets an error box naming its problems and changes nothing."""
        from pathlib import Path

        from studio.session import Session, SessionError

        try:
            session = Session.open(path, check_files=False)
        except (SessionError, FileNotFoundError, ValueError) as exc:
            self.show_error("Cannot open session", str(exc).splitlines()[0], str(exc))
            return False
        self.session_path = Path(session.root)
        for widget in self.panels.values():
            opener = getattr(widget, "open_session", None)
            if callable(opener):
                opener(self.session_path)
        self.setWindowTitle(f"Six-primary studio {__version__} — {session.manifest.name}")
        self.statusBar().showMessage(f"Session {session.manifest.name}: {self.session_path}")
        return True

    def _choose_session(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "Open session folder")
        if folder:
            self.open_session(folder)

    # -- layout --------------------------------------------------------------------------------
    def restore_layout(self) -> bool:
        """Apply the saved geometry and dock layout, if one was saved for this layout version."""
        geometry = self.settings.value("window/geometry")
        state = self.settings.value("window/state")
        ok = False
        if isinstance(geometry, QByteArray):
            self.restoreGeometry(geometry)
        if isinstance(state, QByteArray):
            ok = self.restoreState(state, LAYOUT_VERSION)
        return ok

    def save_layout(self) -> None:
        self.settings.setValue("window/geometry", self.saveGeometry())
        self.settings.setValue("window/state", self.saveState(LAYOUT_VERSION))
        self.settings.sync()

    def showEvent(self, event) -> None:  # noqa: N802 (Qt API)
        super().showEvent(event)
        if self._first_show:
            self._first_show = False
            if not self._layout_restored:
                self._size_default_docks()

    def _size_default_docks(self) -> None:
        bottom = [d for d in self.docks.values()
                  if self.dockWidgetArea(d) == Qt.DockWidgetArea.BottomDockWidgetArea]
        if bottom:  # the activity strip: a few rows, the work area gets the rest
            self.resizeDocks(bottom, [130] * len(bottom), Qt.Orientation.Vertical)

    def reset_layout(self) -> None:
        """Every panel visible, in its default place (tabs as registered)."""
        self.restoreState(self._default_state, LAYOUT_VERSION)
        for dock in self.docks.values():
            dock.setFloating(False)
            dock.show()
        for key in self._tab_fronts:  # the first panel of each tab group in front
            self.docks[key].raise_()
        self._size_default_docks()

    # -- messages ------------------------------------------------------------------------------
    def show_error(self, title: str, message: str, details: str = "") -> QMessageBox:
        """Non-modal error box (never blocks the event loop); also echoed in the status bar."""
        box = QMessageBox(QMessageBox.Icon.Warning, title, message, QMessageBox.StandardButton.Ok, self)
        if details:
            box.setDetailedText(details)
        box.setWindowModality(Qt.WindowModality.NonModal)
        box.show()
        self.statusBar().showMessage(f"{title}: {message}", 10000)
        self.last_error = (title, message)
        return box

    def _about(self) -> None:
        QMessageBox.about(self, "About", f"Six-primary facial capture studio {__version__}\n"
                          "Hemoglobin and melanin maps from six primaries (RGB + filtered RGB).")

    def closeEvent(self, event) -> None:  # noqa: N802 (Qt API)
        self.save_layout()
        for widget in self.panels.values():
            close = getattr(widget, "shutdown", None)
            if callable(close):
                close()
        self.engine.shutdown(cancel=True, timeout=5.0)
        super().closeEvent(event)
