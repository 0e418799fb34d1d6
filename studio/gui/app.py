"""Create the QApplication and the main window."""

from __future__ import annotations

import sys

import pyqtgraph as pg
from PySide6.QtWidgets import QApplication


_collector = None


def make_app(argv: list[str] | None = None) -> QApplication:
    """Return the running QApplication or create one, with the studio's pyqtgraph defaults and
    the cyclic garbage collection moved to the GUI thread."""
    global _collector
    app = QApplication.instance() or QApplication(argv if argv is not None else sys.argv[:1])
    app.setApplicationName("studio")
    app.setOrganizationName("six-primary-studio")
    # Row-major images (our arrays are (rows, cols)), antialiased curves.
    pg.setConfigOptions(imageAxisOrder="row-major", antialias=True)
    if _collector is None:
        # Why: Python's cyclic collector runs in whichever thread happens to allocate. When an
        # engine worker (decoding a JSON, say) triggers it, it frees the Qt wrappers of closed
        # widgets (pyqtgraph items are full of cycles) on that worker: Qt objects destroyed off
        # their thread, and a lock-order deadlock between shiboken and the GIL that froze the
        # whole suite in CI (GUI thread waiting for the GIL in a timer slot, worker holding it
        # inside json.loads). pyqtgraph's collector turns automatic collection off and collects
        # from a GUI-thread timer with the same generation thresholds; every 100 ms keeps each
        # collection small (a worker allocates few objects in that time).
        _collector = GuiCollector(interval_ms=100)
    return app


class GuiCollector:
    """Python's cyclic garbage collection on the GUI thread, in steps that never hold it long.

    As pyqtgraph's ``GarbageCollector``: automatic collection off, a 100 ms GUI-thread timer
    collecting generation 0, 1 or 2 when their thresholds are passed. Unlike it, the objects a
    full (generation-2) collection leaves alive are then frozen (``gc.freeze``): they are the
    long-lived ones — modules, numba and colour-science tables, the windows — and a full
    collection that walks them all again held the GUI thread 125-140 ms with the calibration
    panel open (230,000 tracked objects), every few seconds. Frozen objects are still freed by
    reference counting; only a reference cycle among them that becomes garbage later is kept
    until :meth:`collect_all` (the cost: memory, never a dangling object).
    """

    def __init__(self, interval_ms: int = 100):
        import gc

        from PySide6.QtCore import QTimer

        self.threshold = gc.get_threshold()
        gc.disable()
        gc.freeze()   # what exists at start-up lives as long as the application
        self._started = False
        self.timer = QTimer()
        self.timer.timeout.connect(self.check)
        self.timer.start(interval_ms)

    def check(self) -> None:
        import gc

        l0, l1, l2 = gc.get_count()
        if l0 > self.threshold[0]:
            gc.collect(0)
            if l1 > self.threshold[1]:
                gc.collect(1)
                if l2 > self.threshold[2]:
                    if self._started:
                        gc.collect(2)
                    # the first time only freezes: what start-up made (imports, kernels, windows)
                    # lives as long as the application, and walking it took the 130 ms
                    self._started = True
                    gc.freeze()

    def collect_all(self) -> None:
        """Collect everything, frozen objects too, then freeze what is left: for a moment when
        a long GUI-thread pause does not matter (a window closed, quitting). A closed window's
        Qt objects are destroyed here, instead of in whatever collection comes next (a main
        window's took 320 ms)."""
        import gc

        gc.unfreeze()
        gc.collect()
        gc.freeze()


def collect_garbage() -> None:
    """:meth:`GuiCollector.collect_all` of the application's collector (if it has one)."""
    if _collector is not None:
        _collector.collect_all()


def run_gui(setup=None) -> int:
    """Open the main window, call ``setup(window)`` if given, and run the event loop."""
    from studio.gui.main_window import MainWindow

    app = make_app()
    window = MainWindow()
    # load (or, on a first run, compile) the numerical kernels while the user looks around
    window.engine_bridge.submit(lambda ctx: _warm(ctx), name="prepare numerical kernels")
    if setup is not None:
        setup(window)
    window.show()
    return app.exec()


def _warm(ctx) -> float:
    from studio.app.warmup import warm_up

    return warm_up(ctx.progress)
