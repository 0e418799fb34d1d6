"""Python's cyclic garbage collection, run on the GUI thread only.

Why: the collector runs in whichever thread happens to allocate. When an engine worker (decoding
a JSON, say) triggered it, it freed the Qt wrappers of closed widgets (pyqtgraph items are full of
cycles) on that worker: Qt objects destroyed off their thread, and a lock-order deadlock between
shiboken and the GIL that froze the whole test suite in CI (the GUI thread waiting for the GIL in
a timer slot, the worker holding it inside ``json.loads``). pyqtgraph's answer
(``pyqtgraph.util.garbage_collector``, after E. Janssens 2014) is to turn automatic collection
off and collect from a GUI-thread timer; this does that with two refinements, because a
collection on the GUI thread is a stall of the GUI:

- the libraries the studio always loads are imported first and frozen (``gc.freeze``: moved to a
  generation no collection visits; reference counting still frees them): with them, a full
  collection visits ≈ 230k objects (≈ 110 ms here), without them a few ten thousand;
- a full (generation-2) collection runs only when the objects promoted to generation 2 since the
  last one exceed a quarter of those that survived it — CPython's own rule for automatic full
  collections (Modules/gcmodule.c, ``long_lived_pending > long_lived_total / 4``), which
  pyqtgraph's collector drops (it runs one every ten young ones, ≈ 40 ms every few seconds).
"""

from __future__ import annotations

import gc
import importlib

from PySide6.QtCore import QObject, QTimer

__all__ = ["GuiThreadCollector", "PRELOAD"]

#: imported and frozen before collection moves to the GUI thread (missing ones are skipped)
PRELOAD = ("colour", "cv2", "scipy.optimize", "scipy.ndimage", "pyvista", "pyvistaqt",
           "studio.gui.main_window")


class GuiThreadCollector(QObject):
    """Collects cyclic garbage from a timer on the thread that creates it (the GUI thread)."""

    def __init__(self, interval_ms: int = 100, parent: QObject | None = None):
        super().__init__(parent)
        for name in PRELOAD:
            try:
                importlib.import_module(name)
            except ImportError:   # an optional library missing is its panel's business
                pass
        gc.collect()
        gc.freeze()
        self.threshold = gc.get_threshold()
        self._long_lived = len(gc.get_objects(2))
        self.collections = [0, 0, 0]
        gc.disable()
        self.timer = QTimer(self)
        self.timer.setInterval(interval_ms)
        self.timer.timeout.connect(self.check)
        self.timer.start()

    def check(self) -> None:
        """One turn: young collections as CPython's thresholds ask, a full one by its rule."""
        c0, c1, c2 = gc.get_count()
        t0, t1, t2 = self.threshold
        if c0 <= t0:
            return
        if c1 <= t1:
            gc.collect(0)
            self.collections[0] += 1
            return
        if c2 > t2:
            old = len(gc.get_objects(2))
            if old - self._long_lived > self._long_lived / 4:
                gc.collect(2)
                self.collections[2] += 1
                self._long_lived = len(gc.get_objects(2))
                return
        gc.collect(1)
        self.collections[1] += 1
