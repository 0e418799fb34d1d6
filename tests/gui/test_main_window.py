"""The main window: docks for every registered panel, saved and restored layout, activity panel."""

import time

import pytest

from gui_support import open_session
from PySide6.QtCore import Qt

from studio.gui.panels import PANELS

pytestmark = pytest.mark.gui


def test_every_registered_panel_is_docked_and_toggleable(main_window):
    assert set(main_window.docks) == {spec.key for spec in PANELS}
    for key, dock in main_window.docks.items():
        assert dock.toggleViewAction().isChecked(), key  # shown (tabbed docks may be behind)
        dock.toggleViewAction().trigger()
        assert not dock.isVisible()
        dock.toggleViewAction().trigger()


def test_layout_is_saved_on_close_and_restored(qtbot, studio_settings):
    from studio.gui.main_window import MainWindow

    w1 = MainWindow(settings=studio_settings)
    qtbot.addWidget(w1)
    w1.show()
    w1.docks["activity"].hide()
    w1.close()
    w2 = MainWindow(settings=studio_settings)
    qtbot.addWidget(w2)
    w2.show()
    assert not w2.docks["activity"].isVisible()
    w2.reset_layout()
    assert w2.docks["activity"].isVisible()
    w2.close()


def test_activity_panel_shows_progress_and_cancels_a_job(main_window, qtbot):
    activity = main_window.panels["activity"]

    def slow(ctx):
        for i in range(10000):
            time.sleep(0.002)
            ctx.progress(i / 10000, f"step {i}")

    bridge = main_window.engine_bridge.submit(slow, name="slow job")
    qtbot.waitUntil(lambda: activity.rows and activity.rows[0].bar.value() > 0, timeout=5000)
    row = activity.rows[0]
    assert row.name.text() == "slow job"
    assert row.message.text().startswith("step ")
    qtbot.mouseClick(row.cancel_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: row.state.text() == "cancelled", timeout=5000)
    assert bridge.job.state.value == "cancelled"


def test_job_failure_reaches_the_gui_thread(main_window, qtbot):
    def boom(ctx):
        raise RuntimeError("corrupt texture")

    bridge = main_window.engine_bridge.submit(boom, name="boom")
    row = main_window.panels["activity"].rows[0]
    assert row.bridge is bridge
    qtbot.waitUntil(lambda: "corrupt texture" in row.message.text(), timeout=5000)
    assert row.state.text() == "failed"
    assert "RuntimeError" in row.message.toolTip()


def test_open_session_reaches_the_panels_and_refuses_a_broken_one(main_window, qtbot, tmp_path):
    from studio.session import Manifest, Session
    from tests.session.conftest import make_rig

    seen = []
    main_window.panels["activity"].open_session = seen.append     # any panel may take sessions
    assert not open_session(main_window, qtbot, tmp_path / "nowhere")
    assert main_window.last_error[0] == "Cannot open session" and main_window.session_path is None
    root = Session.create(tmp_path / "s", Manifest("monday shoot", make_rig())).root
    assert open_session(main_window, qtbot, root)
    assert seen == [root] and main_window.session_path == root
    assert "monday shoot" in main_window.windowTitle()


def test_view_shortcuts_show_and_raise_never_hide(main_window, qtbot):
    """Ctrl+1 with the rig panel tabbed behind another brings it to the front (it used to close it)."""
    main_window.show_panel("inspector")
    for _ in range(2):
        main_window.panel_actions["rig"].trigger()
        assert main_window.docks["rig"].isVisible()
        qtbot.waitUntil(lambda: not main_window.docks["rig"].visibleRegion().isEmpty(), timeout=2000)
    assert main_window.panel_actions["rig"].shortcut().toString() == "Ctrl+1"
    # Ctrl+O means one thing: the window's open session
    from PySide6.QtGui import QKeySequence, QShortcut
    owners = [a.text() for a in main_window.findChildren(type(main_window.panel_actions["rig"]))
              if a.shortcut() == QKeySequence("Ctrl+O")]
    owners += [s.parent().objectName() for s in main_window.findChildren(QShortcut) if s.key() == QKeySequence("Ctrl+O")]
    assert owners == ["Open session…"], owners


@pytest.mark.heartbeat_report_only   # 27-57 ms over runs: one panel's first paint at 1366×768 (README, GUI heartbeat)
def test_the_window_fits_a_1366x768_screen(main_window, qtbot):
    hint = main_window.minimumSizeHint()
    assert hint.width() <= 1366 and hint.height() <= 768, hint
    main_window.resize(1366, 768)
    qtbot.waitUntil(lambda: main_window.width() <= 1366 and main_window.height() <= 768, timeout=2000)
    qtbot.wait(20)   # the resize's layout and paint, then a tab raised: two user events, not one turn
    for key in main_window.panels:
        main_window.show_panel(key)
        qtbot.wait(20)
        assert main_window.width() <= 1366 and main_window.height() <= 768, key


def test_recent_sessions_are_remembered(qtbot, studio_settings, tmp_path):
    from studio.gui.main_window import MainWindow
    from studio.session import Manifest, Session
    from tests.session.conftest import make_rig

    root = Session.create(tmp_path / "session", Manifest("tuesday", make_rig())).root
    w1 = MainWindow(settings=studio_settings)
    qtbot.addWidget(w1)
    assert open_session(w1, qtbot, tmp_path)           # the folder above: the session inside is found
    assert w1.session_path == root
    w1.close()
    w2 = MainWindow(settings=studio_settings)
    qtbot.addWidget(w2)
    actions = w2.recent_menu.actions()
    assert [a.text() for a in actions] == [str(root.resolve())]
    actions[0].trigger()
    qtbot.waitUntil(lambda: w2.studio.session is not None, timeout=10000)
    assert w2.studio.session.manifest.name == "tuesday"
    w2.close()
