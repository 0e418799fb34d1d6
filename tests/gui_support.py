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
