"""Helpers for GUI tests."""


def open_session(window, qtbot, path, timeout=20000) -> bool:
    """Open a session in the main window (read in the engine) and wait until it is shown; False
    when it could not be opened."""
    outcome = []
    window.session_ready.connect(lambda root: outcome.append(True))
    window.session_failed.connect(lambda why: outcome.append(False))
    window.open_session(path)
    qtbot.waitUntil(lambda: bool(outcome), timeout=timeout)
    return outcome[0]


def free_closed_widgets(qtbot) -> None:
    """Destroy what a test closed now, in its teardown: left to the next collection, a closed
    main window's Qt objects were destroyed inside the next test (320 ms of its GUI thread)."""
    from studio.gui.app import collect_garbage

    qtbot.wait(1)   # deleteLater runs
    collect_garbage()
