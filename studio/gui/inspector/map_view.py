"""A map viewer: one 2-D map with colormap, range controls, histogram, a ROI and a pixel probe.

Built on pyqtgraph: an ImageItem in a locked-aspect ViewBox, a HistogramLUTItem (histogram plus
draggable levels and gradient), and a RectROI. Emits ``probed(row, col)`` when the user hovers or
clicks a texel and ``roi_changed(slice_rows, slice_cols)`` when the ROI moves. Masked (NaN)
texels are drawn transparent over a dark checker so they never read as data.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from functools import lru_cache

from PySide6.QtCore import QPointF, Qt, Signal
from PySide6.QtWidgets import (QCheckBox, QComboBox, QDoubleSpinBox, QHBoxLayout, QLabel, QVBoxLayout,
                               QWidget)

#: colormap, symmetric range, display scale (value shown = stored × scale) and unit label per map
MAP_STYLE = {
    "hemoglobin": ("inferno", False, 100.0, "% blood"),
    "melanin": ("cividis", False, 100.0, "% melanin"),
    "specular": ("CET-L1", False, 1.0, "w_s"),
    "diffuse": ("CET-L1", False, 1.0, "w_d"),
    "residual": ("magma", False, 1000.0, "×10⁻³ RMS"),
    "uncertainty": ("viridis", False, 100.0, "σ % blood"),
    "delta_hemoglobin": ("CET-D1A", True, 100.0, "Δ % blood"),
    "relative_change": ("CET-D1A", True, 100.0, "% change"),
    "clear": (None, False, 1.0, "clear RGB"),
    "filtered": (None, False, 1.0, "filtered RGB"),
}
COLORMAPS = ["inferno", "magma", "viridis", "cividis", "plasma", "turbo", "CET-L1", "CET-D1A", "CET-R4"]


@lru_cache(maxsize=None)
def colormap(name: str) -> pg.ColorMap:
    """A colormap by name, with 16 stops: pyqtgraph's own have 256, and its gradient editor makes
    one tick item per stop (75 ms on the GUI thread at every map switch); 16 linear segments of a
    perceptual map differ from it by under 1 % of the range."""
    full = pg.colormap.get(name)
    x = np.linspace(0.0, 1.0, 16)
    return pg.ColorMap(x, full.map(x, mode=pg.ColorMap.BYTE))   # (16, 4) uint8 RGBA


def display_rgb(linear: np.ndarray) -> np.ndarray:
    """Linear white-balanced RGB (H, W, 3) → display values in [0, 1] (sRGB-like 1/2.2 gamma)."""
    return np.clip(np.nan_to_num(linear), 0.0, 1.0) ** (1 / 2.2)


def display_rgb8(linear: np.ndarray) -> np.ndarray:
    """The same as uint8 (H, W, 3), through a 4096-entry table: what the inspector computes for a
    texture's RGB tabs on the worker thread that read it (12 M pow() on the GUI thread were 0.25 s)."""
    lut = np.round(np.linspace(0.0, 1.0, 4096) ** (1 / 2.2) * 255).astype(np.uint8)
    idx = np.clip(np.nan_to_num(np.asarray(linear[..., :3], dtype=np.float32)) * 4095.0, 0, 4095).astype(np.int32)
    return lut[idx]


#: maps wider or taller than this are shown, zoomed out, through a stride-2 copy: pyqtgraph
#: otherwise averages the full 2048² map down to the screen at every paint (≈ 60 ms of GUI
#: thread); zoomed in past 1:2 the full map is shown
LOD_PX = 1536


def auto_levels_of(data: np.ndarray, symmetric: bool = False) -> tuple[float, float]:
    """1st-99th percentile of the finite values of a map (symmetric about 0 for difference maps).

    Subsampled to ≤ 400k values before masking: that pins the percentiles to well under a
    histogram bin, and keeps it short where it runs on the GUI thread."""
    vals = data.ravel()
    if vals.size > 400_000:
        vals = vals[:: vals.size // 400_000]
    vals = vals[np.isfinite(vals)]
    if vals.size == 0:
        return 0.0, 1.0
    lo, hi = np.percentile(vals, [1, 99])
    if symmetric:
        m = max(abs(lo), abs(hi), 1e-9)
        return -m, m
    return float(lo), float(hi if hi > lo else lo + 1e-6)


class PreparedMap:
    """A map ready to show: ``data`` (H, W) float32 in display units (stored × the map's scale),
    ``coarse`` its contiguous stride-2 copy for a zoomed-out view of a large map (or None) and
    ``levels`` its automatic range. Made by :func:`prepare_map` with numpy only, so an engine
    worker makes it and the GUI thread only hands arrays to pyqtgraph."""

    __slots__ = ("data", "coarse", "levels")

    def __init__(self, data: np.ndarray, coarse: np.ndarray | None, levels: tuple[float, float]):
        self.data, self.coarse, self.levels = data, coarse, levels


def prepare_map(name: str, data: np.ndarray) -> PreparedMap:
    """Scale a stored map (H, W) to display units and compute what showing it needs (any thread)."""
    _cmap, symmetric, scale, _unit = MAP_STYLE.get(name, ("viridis", False, 1.0, ""))
    shown = data if scale == 1.0 and data.dtype == np.float32 else np.multiply(data, scale, dtype=np.float32)
    coarse = np.ascontiguousarray(shown[::2, ::2]) if max(shown.shape[:2]) > LOD_PX else None
    return PreparedMap(shown, coarse, auto_levels_of(shown, symmetric))


#: maps with at least this many texels on screen are colour-mapped on a worker thread
OFF_THREAD_TEXELS = 512 * 512


def _colour_mapped(image: np.ndarray, levels, lut):
    """A float map (H, W) through ``levels`` and ``lut`` (or an RGB texture (H, W, 3) through
    ``levels``) to a QImage, NaN texels transparent —
    pyqtgraph's own conversion (``functions_qimage.try_make_qimage``), numpy and QImage only, so
    any thread may run it (a QImage may be made off the GUI thread; a QPixmap may not)."""
    from pyqtgraph import functions_qimage

    nans = np.isnan(image) if image.dtype.kind == "f" else None
    if nans is not None and nans.ndim == 3:
        nans = nans.any(axis=2)
    where = nans.nonzero() if nans is not None and nans.any() else None
    return functions_qimage.try_make_qimage(image, levels=levels, lut=lut, transparentLocations=where)


class OffThreadImageItem(pg.ImageItem):
    """An ImageItem that colour-maps a large map on a worker thread.

    pyqtgraph makes the QImage of a float image (levels, lookup table, NaNs transparent) in
    ``render``, called from ``paint`` on the GUI thread: 20-80 ms for the 1024² view of a 2048²
    map (the stall profiler, tests/stall_profile.py). Here a map of ``OFF_THREAD_TEXELS`` or
    more (or an RGB texture of as many) is converted by one worker thread; the picture it had
    stays on screen meanwhile and the new one is shown a paint later (levels dragged quickly: one
    picture at a time is made, then the latest asked for). The lookup table is taken on the GUI
    thread (it is the histogram's gradient). Smaller maps and auto-downsampled views (a large map
    zoomed in) go through pyqtgraph as before."""

    rendered = Signal(object, object)   # (key, future), from the worker: queued to the GUI thread

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        from concurrent.futures import ThreadPoolExecutor

        self._pool = ThreadPoolExecutor(1, thread_name_prefix="map-colours")
        self._pool.submit(int)   # its thread started now: the first submit waits for the OS to start it
        self._want = None   # key of the picture asked for
        self._have = None   # (key, QImage, the array it was made from: its id stays unique)
        self._next = None   # (key, image, levels, lut) to make when the worker is free
        self._running = False
        self.rendered.connect(self._on_rendered)

    def render(self):
        image = self.image
        if image is None or image.ndim not in (2, 3) or image.shape[0] * image.shape[1] < OFF_THREAD_TEXELS \
                or self.autoDownsample or self.axisOrder != "row-major":
            return super().render()
        lut = None if image.ndim == 3 else self.lut(image, 256) if callable(self.lut) else self.lut
        levels = None if self.levels is None else np.asarray(self.levels, float)
        key = (id(image), None if levels is None else tuple(levels.ravel()), id(lut))
        if self._have is not None and self._have[0] == key:
            self.qimage, self._renderRequired, self._unrenderable = self._have[1], False, False
            return
        if self._want != key:
            self._want = key
            self._next = (key, image, levels, lut)
            if not self._running:   # else it starts when the running one ends (levels dragged:
                self._start_next()  # no queue of stale pictures)
        # meanwhile the picture shown before, if it is of this map's size
        old = self._have
        self._unrenderable = old is None or old[2].shape != image.shape
        if not self._unrenderable:
            self.qimage = old[1]

    def _start_next(self) -> None:
        key, image, levels, lut = self._next
        self._next, self._running = None, True
        future = self._pool.submit(_colour_mapped, image, levels, lut)
        future.add_done_callback(lambda f, key=key, image=image: self.rendered.emit((key, image), f))

    def _on_rendered(self, key_image, future) -> None:
        key, image = key_image
        self._running = False
        if self._next is not None:
            self._start_next()
        if key != self._want:
            return   # a newer picture was asked for
        qimage = future.result() if future.exception() is None else None
        if qimage is None:   # a combination pyqtgraph's fast path does not take: its own way
            self._want = None
            self._renderRequired = True
            super().render()
            self.update()
            return
        self._have = (key, qimage, image)
        self._renderRequired = True
        self.update()


class MapView(QWidget):
    """Shows one map; the caller gives data with :meth:`show_map`."""

    probed = Signal(int, int)
    roi_changed = Signal(object, object)

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.name = ""
        self.data: np.ndarray | None = None
        self.graphics = pg.GraphicsLayoutWidget()
        self.graphics.setBackground("#1e1e1e")
        self.view = self.graphics.addViewBox(lockAspect=True, invertY=True)
        self.view.setMenuEnabled(False)
        # autoDownsample: a 4-Mtexel map is reduced to screen resolution before colour mapping
        self.image = OffThreadImageItem(axisOrder="row-major", autoDownsample=True)
        self.view.addItem(self.image)
        self.view.sigRangeChanged.connect(self._choose_lod)
        self.hist = pg.HistogramLUTItem(image=self.image, orientation="vertical")
        self.graphics.addItem(self.hist)
        self.roi = pg.RectROI([0, 0], [10, 10], pen=pg.mkPen("#3fd0ff", width=2))
        self.roi.addScaleHandle([1, 1], [0, 0])
        self.view.addItem(self.roi)
        self.roi.sigRegionChanged.connect(self._emit_roi)
        self.marker = pg.ScatterPlotItem(size=14, symbol="+", pen=pg.mkPen("#ffffff", width=2), brush=None)
        self.view.addItem(self.marker)
        self.pinned = False
        self.graphics.scene().sigMouseMoved.connect(self._hover)
        self.graphics.scene().sigMouseClicked.connect(self._click)

        for name in COLORMAPS:   # read from disk once, at start-up, not at the first map switch
            colormap(name)
        self.cmap = QComboBox()
        self.cmap.addItems(COLORMAPS)
        self.cmap.setToolTip("Colormap")
        self.cmap.currentTextChanged.connect(self._apply_cmap)
        self.auto = QCheckBox("Auto range")
        self.auto.setChecked(True)
        self.auto.setToolTip("Levels from the 1st-99th percentile of the valid texels")
        self.auto.toggled.connect(self._auto_toggled)
        self.lo = QDoubleSpinBox()
        self.hi = QDoubleSpinBox()
        for box in (self.lo, self.hi):
            box.setDecimals(3)
            box.setRange(-1e6, 1e6)
            box.setKeyboardTracking(False)
            box.valueChanged.connect(self._manual_levels)
        self.unit = QLabel("")
        self.unit.setMinimumWidth(90)
        controls = QHBoxLayout()
        controls.addWidget(QLabel("Colormap"))
        controls.addWidget(self.cmap)
        controls.addSpacing(12)
        controls.addWidget(self.auto)
        controls.addWidget(QLabel("min"))
        controls.addWidget(self.lo)
        controls.addWidget(QLabel("max"))
        controls.addWidget(self.hi)
        controls.addWidget(self.unit)
        controls.addStretch(1)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addLayout(controls)
        lay.addWidget(self.graphics, 1)
        self.hist.sigLevelsChanged.connect(self._levels_from_hist)
        self._updating = False
        #: per map: {"auto": bool, "levels": (lo, hi), "cmap": name} — a range or colormap chosen
        #: on one map stays with it and never leaks to the others
        self.view_state: dict[str, dict] = {}
        self.cmap.currentTextChanged.connect(self._remember)
        self.auto.toggled.connect(lambda _on: self._remember())

    # -- data --------------------------------------------------------------------------------
    def show_map(self, name: str, data: np.ndarray, prepared: PreparedMap | None = None) -> None:
        """Display a map (H, W) or an RGB texture (H, W, 3) in linear units; ``prepared`` (from
        :func:`prepare_map` on a worker) spares the GUI thread the scaling and the percentiles."""
        first = self.data is None or self.data.shape[:2] != data.shape[:2]
        self._remember()
        self.name = name
        cmap, symmetric, scale, unit = MAP_STYLE.get(name, ("viridis", False, 1.0, ""))
        self.scale = scale
        self._updating = True     # nothing below is the user's doing
        try:
            if data.ndim == 3:
                self.data = data
                rgb = data if data.dtype == np.uint8 else display_rgb(data[..., :3])
                self._set_image(rgb, (0, 255) if rgb.dtype == np.uint8 else (0, 1))
                self.hist.hide()
                self.unit.setText(unit)
                for w in (self.cmap, self.auto, self.lo, self.hi):
                    w.setEnabled(False)
                if first:
                    self._frame(data)
                return
            if prepared is None:
                prepared = prepare_map(name, data)
            self.data = prepared.data
            state = self.view_state.get(name, {"auto": True, "cmap": cmap})
            self.hist.show()
            for w in (self.cmap, self.auto):
                w.setEnabled(True)
            self.unit.setText(unit)
            self.cmap.setCurrentText(state["cmap"])
            self.auto.setChecked(state["auto"])
            for box in (self.lo, self.hi):
                box.setEnabled(not state["auto"])
            self._gradient(state["cmap"])
            lo_hi = prepared.levels if state["auto"] or "levels" not in state else state["levels"]
            self._set_image(self.data, lo_hi, prepared.coarse)
        finally:
            self._updating = False
        self.set_levels(*lo_hi)
        self._remember()
        if first:
            self._frame(data)

    def _set_image(self, data: np.ndarray, levels=None, coarse: np.ndarray | None = None) -> None:
        self._full, self._full_levels, self._coarse = data, levels, coarse
        self._lod = None
        self._choose_lod(force=True)

    def _choose_lod(self, *_args, force: bool = False) -> None:
        data = getattr(self, "_full", None)
        if data is None:
            return
        h, w = data.shape[:2]
        coarse = max(h, w) > LOD_PX
        if coarse:
            (x0, x1), _ = self.view.viewRange()
            px = max(self.view.width(), 1.0)
            coarse = (x1 - x0) / px > 2.0   # more than 2 texels per screen pixel: the coarse view loses nothing seen
        lod = 2 if coarse else 1
        if lod == self._lod and not force:
            return
        self._lod = lod
        extra = {} if self._full_levels is None else {"levels": self._full_levels}
        shown = data if lod == 1 else (self._coarse if self._coarse is not None else data[::lod, ::lod])
        self.image.setImage(shown, autoLevels=False, autoDownsample=lod == 1, **extra)
        self.image.setRect(0, 0, w, h)

    def _frame(self, data) -> None:
        """Fit the view to a map of a new size and place the ROI in it."""
        h, w = data.shape[:2]
        self.view.setRange(xRange=(0, w), yRange=(0, h), padding=0.02)
        self.roi.setPos([w * 0.35, h * 0.45])
        self.roi.setSize([w * 0.12, h * 0.12])

    def auto_levels(self, symmetric: bool = False) -> tuple[float, float]:
        """The shown map's automatic range (:func:`auto_levels_of`)."""
        if self.data is None:
            return 0.0, 1.0
        return auto_levels_of(self.data, symmetric)

    def set_levels(self, lo: float, hi: float) -> None:
        self._updating = True
        self.hist.setLevels(lo, hi)
        self.lo.setValue(lo)
        self.hi.setValue(hi)
        self._updating = False

    def levels(self) -> tuple[float, float]:
        return tuple(self.hist.getLevels())

    def _gradient(self, name: str) -> None:
        if getattr(self, "_gradient_shown", None) == name and self.hist.gradient.saveState() == self._gradient_state:
            return   # a map switch between maps of one colormap: its 16 gradient ticks are not made again
        self.hist.gradient.setColorMap(colormap(name))
        self.hist.gradient.showTicks(False)   # the map's stops are not for editing here
        self._gradient_shown, self._gradient_state = name, self.hist.gradient.saveState()

    def _remember(self, *_args) -> None:
        """Keep the shown map's colormap, auto flag and levels (its own, for when it is shown again)."""
        if self._updating or not self.name or self.data is None or self.data.ndim == 3:
            return
        self.view_state[self.name] = {"auto": self.auto.isChecked(), "cmap": self.cmap.currentText(),
                                      "levels": tuple(float(v) for v in self.hist.getLevels())}

    def _apply_cmap(self, name: str) -> None:
        if self._updating or self.data is None or self.data.ndim == 3:
            return
        self._gradient(name)
        self._remember()

    def _auto_toggled(self, on: bool) -> None:
        if self._updating:
            return
        self.lo.setEnabled(not on)
        self.hi.setEnabled(not on)
        if on and self.data is not None and self.data.ndim == 2:
            self.set_levels(*self.auto_levels(MAP_STYLE.get(self.name, (0, False))[1]))

    def _manual_levels(self) -> None:
        if self._updating or self.auto.isChecked():
            return
        self.hist.setLevels(self.lo.value(), self.hi.value())
        self._remember()

    def _levels_from_hist(self) -> None:
        if self._updating or self.data is None or self.data.ndim == 3:
            return
        lo, hi = self.hist.getLevels()
        self._updating = True
        self.lo.setValue(lo)
        self.hi.setValue(hi)
        self._updating = False
        if self.auto.isChecked() and self.hist.isUnderMouse():
            self.auto.setChecked(False)  # the user dragged the histogram's levels: keep them
        self._remember()

    # -- probe and ROI -----------------------------------------------------------------------
    def texel_at(self, scene_pos: QPointF) -> tuple[int, int] | None:
        if self.data is None:
            return None
        p = self.view.mapSceneToView(scene_pos)
        col, row = int(np.floor(p.x())), int(np.floor(p.y()))
        h, w = self.data.shape[:2]
        return (row, col) if 0 <= row < h and 0 <= col < w else None

    def probe(self, row: int, col: int, pin: bool = False) -> None:
        """Mark a texel and emit ``probed``; a pinned probe ignores hovering until unpinned."""
        if pin:
            self.pinned = True
        self.marker.setData([col + 0.5], [row + 0.5])
        self.probed.emit(row, col)

    def _hover(self, pos) -> None:
        if self.pinned:
            return
        hit = self.texel_at(pos)
        if hit:
            self.probed.emit(*hit)

    def _click(self, event) -> None:
        hit = self.texel_at(event.scenePos())
        if hit and event.button() == Qt.MouseButton.LeftButton:
            self.pinned = not (self.pinned and event.double())
            self.probe(*hit, pin=True)

    def roi_slices(self) -> tuple[slice, slice]:
        pos, size = self.roi.pos(), self.roi.size()
        h, w = self.data.shape[:2] if self.data is not None else (0, 0)
        r0, c0 = max(int(pos.y()), 0), max(int(pos.x()), 0)
        r1, c1 = min(int(pos.y() + size.y()), h), min(int(pos.x() + size.x()), w)
        return slice(r0, max(r1, r0 + 1)), slice(c0, max(c1, c0 + 1))

    def set_roi(self, rows: slice, cols: slice) -> None:
        self.roi.setPos([cols.start, rows.start])
        self.roi.setSize([cols.stop - cols.start, rows.stop - rows.start])

    def _emit_roi(self) -> None:
        if self.data is not None:
            self.roi_changed.emit(*self.roi_slices())
