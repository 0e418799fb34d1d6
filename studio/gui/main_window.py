"""The studio's main window: dockable panels from :mod:`studio.gui.panels`, saved layout, engine.

The window owns one :class:`~studio.engine.Engine` (worker threads) behind an
:class:`~studio.gui.bridge.EngineBridge`; panels submit their long work through
``window.engine_bridge.submit`` and never block the GUI thread. It also owns the studio's context,
``window.studio`` (:class:`studio.app.studio.StudioModel`): the open session every panel works in
(File → New / Open / Open recent), which panels follow through its ``session_opened`` signal or an
``open_session(path)`` method.

Every panel sits in a scroll area, so the window fits a 1366×768 screen whatever a panel's own
minimum size; View → a panel (Ctrl+1…) shows it and brings it to the front.
"""

from __future__ import annotations

from PySide6.QtCore import QByteArray, QSettings, Qt, QTimer, Signal
from PySide6.QtGui import QAction, QGuiApplication, QKeySequence
from PySide6.QtWidgets import (QDockWidget, QFileDialog, QFrame, QInputDialog, QLabel, QMainWindow, QMessageBox,
                               QScrollArea, QWidget)

from studio import __version__
from studio.app.studio import StudioModel
from studio.engine import Engine
from studio.gui.bridge import EngineBridge
from studio.gui.panels import PANELS, PanelSpec

LAYOUT_VERSION = 3  # bump when panels change so a stale saved layout is ignored, not misapplied


class _PanelScroll(QScrollArea):
    """A panel's scroll area: asks for the panel's natural size, needs little (the window fits a
    small screen and the panel scrolls there)."""

    def sizeHint(self):  # noqa: N802 (Qt API)
        w = self.widget()
        return w.sizeHint() if w is not None else super().sizeHint()

    def minimumSizeHint(self):  # noqa: N802 (Qt API)
        from PySide6.QtCore import QSize

        return QSize(240, 120)


class MainWindow(QMainWindow):
    """Main window. ``panels[key]`` is each panel's widget, ``docks[key]`` its dock."""

    session_ready = Signal(str)     # a session was opened (its folder)
    session_failed = Signal(str)    # it could not be (why)

    def __init__(self, settings: QSettings | None = None, engine: Engine | None = None,
                 panels: list[PanelSpec] | None = None):
        super().__init__()
        self.setWindowTitle(f"Six-primary studio {__version__}")
        screen = QGuiApplication.primaryScreen()
        avail = screen.availableGeometry() if screen is not None else None
        self.resize(min(1500, avail.width()) if avail else 1500, min(950, avail.height()) if avail else 950)
        self.settings = settings or QSettings("six-primary-studio", "studio")
        self.engine = engine or Engine(max_workers=2)
        self.engine_bridge = EngineBridge(self.engine, self)
        recent = self.settings.value("sessions/recent") or []
        self.studio = StudioModel([recent] if isinstance(recent, str) else list(recent))
        self.studio.recent_changed.connect(self._recent_changed)
        self._closing_confirmed = False
        self.panels: dict[str, QWidget] = {}
        self.docks: dict[str, QDockWidget] = {}
        self.panel_actions: dict[str, QAction] = {}
        self.setDockNestingEnabled(True)
        # Panels are docks; the central area only holds a hint and collapses to nothing.
        hint = QLabel("")
        hint.setMaximumSize(0, 0)
        self.setCentralWidget(hint)
        file_menu = self.menuBar().addMenu("&File")
        for text, key, slot in (("New session…", QKeySequence.StandardKey.New, self._new_session),
                                ("Open session…", QKeySequence.StandardKey.Open, self._choose_session)):
            action = QAction(text, self)
            action.setShortcut(key)
            action.setShortcutContext(Qt.ShortcutContext.ApplicationShortcut)
            action.triggered.connect(slot)
            file_menu.addAction(action)
        self.recent_menu = file_menu.addMenu("Open recent")
        self._recent_changed(self.studio.recent)
        file_menu.addSeparator()
        quit_action = QAction("Quit", self)
        quit_action.setShortcut(QKeySequence.StandardKey.Quit)
        quit_action.triggered.connect(self.close)
        file_menu.addAction(quit_action)
        self.session_path = None
        self._view_menu = self.menuBar().addMenu("&View")
        specs = panels if panels is not None else PANELS
        for spec in specs:
            self._add_panel(spec)
        self._tab_fronts = [spec.tab_with for spec in specs if spec.tab_with in self.docks]
        for spec in specs:  # a strip under another panel (the activity under the work area)
            if spec.below in self.docks:
                self.splitDockWidget(self.docks[spec.below], self.docks[spec.key], Qt.Orientation.Vertical)
        for spec in specs:  # main work areas share tabs so each gets the full width
            if spec.tab_with in self.docks:
                self.tabifyDockWidget(self.docks[spec.tab_with], self.docks[spec.key])
                self.docks[spec.tab_with].raise_()
        self._strips = [(self.docks[s.below], self.docks[s.key]) for s in specs if s.below in self.docks]

        self._view_menu.addSeparator()
        toggles = self._view_menu.addMenu("Show or hide")
        for dock in self.docks.values():
            toggles.addAction(dock.toggleViewAction())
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
        """Show a panel's dock and bring it to the front (e.g. the tab of a tabbed dock) — never
        hides it: View → panel and its shortcut mean "take me there"."""
        dock = self.docks[key]
        dock.show()
        dock.raise_()
        self.panels[key].setFocus(Qt.FocusReason.ShortcutFocusReason)

    def _add_panel(self, spec: PanelSpec) -> None:
        widget = spec.build(self)
        dock = QDockWidget(spec.title, self)
        dock.setObjectName(f"dock-{spec.key}")
        scroll = _PanelScroll()          # a panel's minimum size never sets the window's
        scroll.setWidgetResizable(True)
        scroll.setFrameShape(QFrame.Shape.NoFrame)
        scroll.setWidget(widget)
        dock.setWidget(scroll)
        self.addDockWidget(spec.area, dock)
        # a tabbed dock behind another stays "visible" to Qt: panels that draw lazily learn here
        # when they come to the front (``panel_visible(bool)``)
        dock.visibilityChanged.connect(lambda on, w=widget: getattr(w, "panel_visible", lambda _on: None)(on))
        show = QAction(spec.title, self)
        if spec.shortcut:
            show.setShortcut(QKeySequence(spec.shortcut))
            show.setShortcutContext(Qt.ShortcutContext.ApplicationShortcut)
        show.triggered.connect(lambda _=False, k=spec.key: self.show_panel(k))
        self._view_menu.addAction(show)
        self.panel_actions[spec.key] = show
        self.panels[spec.key] = widget
        self.docks[spec.key] = dock

    # -- sessions ------------------------------------------------------------------------------
    def open_session(self, path) -> None:
        """Open a capture session folder (or the ``session`` inside a ``studio synth`` folder):
        read and validate it in the engine, then make it the studio's context (``window.studio``)
        and hand it to every panel that has an ``open_session(path)`` (the calibration review,
        say); ``session_ready(root)`` when done. A session that does not validate gets an error
        box naming its problems (``session_failed``) and changes nothing."""
        from studio.session import SessionError

        bridge = self.engine_bridge.create(lambda ctx, p: self.studio.load(p), path, name=f"open {path}")

        def failed(message, _tb):
            exc = bridge.job.error
            text = str(exc) if isinstance(exc, (SessionError, FileNotFoundError, ValueError)) else message
            self.show_error("Cannot open session", text.splitlines()[0], text)
            self.session_failed.emit(text)

        bridge.finished.connect(self._session_loaded)
        bridge.failed.connect(failed)
        self.engine_bridge.start(bridge)

    def reload_session(self) -> None:
        """Re-read the open session's manifest in the engine (a panel or another process wrote
        it); ``studio.session_changed`` when it is in."""
        session = self.studio.session
        if session is None:
            return
        bridge = self.engine_bridge.create(lambda ctx: session.reload(), name="re-read the session")
        bridge.finished.connect(lambda _m: self.studio.session_changed.emit(session)
                                if self.studio.session is session else None)
        self.engine_bridge.start(bridge)

    def _session_loaded(self, session) -> None:
        from pathlib import Path

        self.studio.set_session(session)
        path = self.session_path = Path(session.root)
        self.setWindowTitle(f"Six-primary studio {__version__} — {session.manifest.name}")
        self.statusBar().showMessage(f"Session {session.manifest.name}: {self.session_path}")
        openers = [op for w in self.panels.values() if callable(op := getattr(w, "open_session", None))]

        # one panel per turn of the event loop: each opener starts its reads (a job, a few
        # widgets), and seven of them in one turn held the GUI thread > 50 ms (the heartbeat)
        def next_panel() -> None:
            if self.session_path != path:
                return                          # another session was opened meanwhile
            if openers:
                openers.pop(0)(path)
                QTimer.singleShot(0, self, next_panel)
            else:
                self.session_ready.emit(str(path))

        next_panel()

    def _choose_session(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "Open session folder")
        if folder:
            self.open_session(folder)

    def new_session(self, folder, name: str) -> bool:
        """Create an empty session for this rig (the rig configuration's cameras and panels) in
        ``folder`` and open it; takes recorded in the rig panel go into it."""
        from studio.rig.config import RigConfigError, load_config

        try:
            session = self.studio.new(folder, name, load_config())
        except (FileExistsError, ValueError, OSError, RigConfigError) as exc:
            self.show_error("Cannot create session", str(exc).splitlines()[0], str(exc))
            return False
        self._session_loaded(session)
        return True

    def _new_session(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "New session: choose an empty folder")
        if not folder:
            return
        from pathlib import Path

        name, ok = QInputDialog.getText(self, "New session", "Session name:", text=Path(folder).name)
        if ok and name:
            self.new_session(folder, name)

    def _recent_changed(self, recent: list) -> None:
        self.settings.setValue("sessions/recent", list(recent))
        self.recent_menu.clear()
        for path in recent:
            action = self.recent_menu.addAction(path)
            action.triggered.connect(lambda _=False, p=path: self.open_session(p))
        self.recent_menu.setEnabled(bool(recent))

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
        """The strips (the activity panel) a few rows high; the work area above gets the rest."""
        strip = max(110, min(160, self.height() // 6))
        for above, below in self._strips:
            if not below.isFloating() and below.isVisible():
                self.resizeDocks([above, below], [max(self.height() - strip - 80, 200), strip],
                                 Qt.Orientation.Vertical)

    def resizeEvent(self, event) -> None:  # noqa: N802 (Qt API)
        super().resizeEvent(event)
        if not getattr(self, "_layout_restored", True) and not getattr(self, "_first_show", True):
            # a resized default layout keeps the work area large (once the layout has the new size)
            from PySide6.QtCore import QTimer

            QTimer.singleShot(0, self, self._size_default_docks)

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

    def _confirmed_close(self) -> None:
        self._closing_confirmed = True
        self.close()

    def _about(self) -> None:
        QMessageBox.about(self, "About", f"Six-primary facial capture studio {__version__}\n"
                          "Hemoglobin and melanin maps from six primaries (RGB + filtered RGB).")

    def busy_reasons(self) -> list[str]:
        """What closing now would interrupt (a take running, say), from every panel."""
        out = []
        for widget in self.panels.values():
            reason = getattr(widget, "busy_reason", None)
            if callable(reason) and reason():
                out.append(reason())
        return out

    def closeEvent(self, event) -> None:  # noqa: N802 (Qt API)
        reasons = self.busy_reasons()
        if reasons and not self._closing_confirmed:
            event.ignore()   # ask without blocking the event loop; close again on Yes
            box = QMessageBox(QMessageBox.Icon.Warning, "Quit during a take?",
                              "Quitting now would interrupt: " + "; ".join(reasons) + ". The rig is put in its "
                              "safe state (strobe off, recording stopped).",
                              QMessageBox.StandardButton.Yes | QMessageBox.StandardButton.Cancel, self)
            box.setDefaultButton(QMessageBox.StandardButton.Cancel)
            box.finished.connect(lambda r: self._confirmed_close() if r == QMessageBox.StandardButton.Yes else None)
            box.open()
            self.close_confirmation = box
            return
        self.save_layout()
        self.session_path = None                # panels still waiting to open the session do not
        for widget in self.panels.values():
            close = getattr(widget, "shutdown", None)
            if callable(close):
                close()
        self.engine.shutdown(cancel=True, timeout=5.0)
        super().closeEvent(event)
