"""The hemoglobin-map inspector: open a texture pair, invert it in the engine, inspect the maps.

Artists see hemoglobin, melanin, specular, diffuse, residual, uncertainty and Δ-hemoglobin maps
with colormap and range controls and a histogram, probe texels (six values, fitted parameters
±1σ, the model's reconstruction), measure ROIs, and export maps (EXR, 16-bit PNG). Every slow
step (reading textures, building a model's lookup surfaces, inverting, writing) runs in the
engine; this widget only reacts to results on the GUI thread.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtGui import QKeySequence, QShortcut
from PySide6.QtWidgets import (QComboBox, QDoubleSpinBox, QFileDialog, QGroupBox, QHBoxLayout,
                               QLabel, QMessageBox, QProgressBar, QPushButton, QSplitter, QTabBar,
                               QVBoxLayout, QWidget)

from studio.app.inspector import MODES, format_roi_estimate, invert_mode, roi_estimate_step, saturation_limit
from studio.core.chromophores import DEFAULT_NOISE
from studio.core.primaries import SixPrimaryModel
from studio.engine import chromophore_steps as steps
from studio.gui.bridge import show_progress
from studio.gui.inspector.map_view import MAP_STYLE, MapView, display_rgb8, prepare_map
from studio.gui.inspector.probe import ProbeWidget
from studio.gui.inspector.roi_stats import RoiTable, roi_statistics

TABS = [("hemoglobin", "Hemoglobin"), ("melanin", "Melanin"), ("specular", "Specular"),
        ("diffuse", "Diffuse"), ("residual", "Residual"), ("uncertainty", "Uncertainty"),
        ("delta_hemoglobin", "Δ Hemoglobin"), ("relative_change", "Change %"), ("clear", "Clear RGB"),
        ("filtered", "Filtered RGB")]


def _with_display(fn, pixels_of):
    """A job running ``fn`` and then, on the same worker thread, the uint8 display RGB of the
    texture it produced (``{"clear", "filtered"}``): returns ``(fn's result, display)``."""
    def job(ctx, *args):
        out = fn(ctx, *args)
        px = pixels_of(out)
        return out, {"clear": display_rgb8(px[..., :3]), "filtered": display_rgb8(px[..., 3:6])}

    job.__name__ = getattr(fn, "__name__", "job")
    return job


def _with_prepared_maps(fn):
    """A job running ``fn`` (an inversion returning a ChromophoreResult) and then, on the same
    worker thread, every map tab's :class:`PreparedMap`: returns ``(result, {tab: prepared})``.
    Scaling 4-Mtexel maps and their percentiles on the GUI thread held it 50–170 ms per run."""
    def job(ctx, *args):
        result = fn(ctx, *args)
        prepared = {}
        for key, _title in TABS:
            data = _map_of(result, key)
            if data is not None and data.ndim == 2:
                prepared[key] = prepare_map(key, data)
        return result, prepared

    job.__name__ = getattr(fn, "__name__", "job")
    return job


def _map_of(result, key: str) -> np.ndarray | None:
    """The result's map shown in tab ``key`` (None for the RGB tabs and absent Δ maps)."""
    if key in ("clear", "filtered"):
        return None
    if key == "delta_hemoglobin":
        return result.delta_hemoglobin
    if key == "relative_change":
        return result.relative_change
    return getattr(result.maps, key)


class InspectorPanel(QWidget):
    """The inspector. Scriptable: :meth:`load_sample`, :meth:`open_pair`, :meth:`run`,
    :meth:`probe`, :meth:`export`; signals tell when asynchronous steps end."""

    texture_loaded = Signal()
    result_ready = Signal(object)
    exported = Signal(list)
    step_failed = Signal(str)
    roi_estimated = Signal(dict)   # the joint ROI estimate shown (studio.app.inspector.roi_estimate)

    def __init__(self, window):
        super().__init__()
        self.window = window
        self.pixels: np.ndarray | None = None
        self.reference_pixels: np.ndarray | None = None
        self.saturation: float | None = None
        self.model: SixPrimaryModel = None  # built on first use (lookup surfaces: ~1 s)
        self.result: steps.ChromophoreResult | None = None
        self.source = ""
        self._job = None
        self._roi_job = None       # the joint ROI estimate running in the engine
        self._roi_pending = None   # the latest ROI asked for while one runs (coalesced)
        self.roi_joint: dict = {}
        self._probed: tuple[int, int] | None = None
        self.display: dict[str, np.ndarray] = {}   # "clear" / "filtered" → uint8 RGB for the tabs
        self.prepared: dict = {}                   # map tab → PreparedMap of the current result
        self._build()

    # -- layout ------------------------------------------------------------------------------
    def _build(self) -> None:
        self.open_button = QPushButton("Open pair…")
        self.open_button.setToolTip("Open a clear and a filtered texture (EXR, 16-bit PNG/TIFF) — Ctrl+Shift+O")
        self.open_button.clicked.connect(self._open_dialog)
        self.sample_button = QPushButton("Sample")
        self.sample_button.setToolTip("The built-in virtual face: a neutral and a flushed frame")
        self.sample_button.clicked.connect(lambda: self.load_sample())
        self.model_button = QPushButton("Camera pair…")
        self.model_button.clicked.connect(self._model_dialog)
        self.mode = QComboBox()
        for m in MODES.values():
            self.mode.addItem(m.label, m.key)
        self.ref_button = QPushButton("Reference…")
        self.ref_button.setToolTip("Open the reference frame's texture pair (temporal and Δ modes)")
        self.ref_button.clicked.connect(self._open_reference_dialog)
        self.noise = QDoubleSpinBox()
        self.noise.setDecimals(4)
        self.noise.setRange(0.0001, 0.1)
        self.noise.setSingleStep(0.0005)
        self.noise.setValue(DEFAULT_NOISE)
        self.noise.setToolTip("Per-channel pixel noise σ (linear units) for the uncertainty map")
        self.run_button = QPushButton("Run")
        self.run_button.setToolTip("Invert the texture in the engine — Ctrl+R")
        self.run_button.clicked.connect(lambda: self.run())
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.setEnabled(False)
        self.cancel_button.clicked.connect(self.cancel)
        self.export_button = QPushButton("Export…")
        self.export_button.setToolTip("Write every map as EXR and 16-bit PNG — Ctrl+E")
        self.export_button.clicked.connect(self._export_dialog)
        self.export_button.setEnabled(False)
        bar = QHBoxLayout()
        for w in (self.open_button, self.sample_button, self.model_button):
            bar.addWidget(w)
        bar.addSpacing(10)
        bar.addWidget(QLabel("Mode"))
        bar.addWidget(self.mode)
        bar.addWidget(self.ref_button)
        bar.addWidget(QLabel("σ"))
        bar.addWidget(self.noise)
        bar.addSpacing(10)
        for w in (self.run_button, self.cancel_button, self.export_button):
            bar.addWidget(w)
        bar.addStretch(1)

        self.tabs = QTabBar()
        for _key, label in TABS:
            self.tabs.addTab(label)
        self.tabs.currentChanged.connect(self._show_current)
        self.view = MapView()
        self.view.probed.connect(self.probe)
        self.view.roi_changed.connect(self._update_roi)
        left = QWidget()
        ll = QVBoxLayout(left)
        ll.setContentsMargins(0, 0, 0, 0)
        ll.addWidget(self.tabs)
        ll.addWidget(self.view, 1)

        self.probe_widget = ProbeWidget()
        probe_box = QGroupBox("Pixel probe (hover; click to pin)")
        QVBoxLayout(probe_box).addWidget(self.probe_widget)
        self.roi_table = RoiTable()
        roi_box = QGroupBox("ROI statistics (drag the blue rectangle)")
        roi_lay = QVBoxLayout(roi_box)
        roi_lay.addWidget(self.roi_table)
        self.roi_joint_label = QLabel("")
        self.roi_joint_label.setToolTip("One melanin and hemoglobin for the whole ROI, per-texel shading and "
                                        "specular, solved jointly: converges as the ROI grows (the table's "
                                        "mean of per-texel values keeps their noise bias). ±1σ.")
        self.roi_joint_label.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        roi_lay.addWidget(self.roi_joint_label)
        self.summary = QLabel("Open a texture pair or load the sample.")
        self.summary.setWordWrap(True)
        right = QWidget()
        rl = QVBoxLayout(right)
        rl.setContentsMargins(0, 0, 0, 0)
        rl.addWidget(probe_box)
        rl.addWidget(roi_box)
        rl.addWidget(self.summary)
        rl.addStretch(1)
        split = QSplitter(Qt.Orientation.Horizontal)
        split.addWidget(left)
        split.addWidget(right)
        split.setStretchFactor(0, 3)
        split.setStretchFactor(1, 2)
        split.setSizes([1000, 560])

        self.progress = QProgressBar()
        self.progress.setRange(0, 1000)
        self.progress.setTextVisible(True)
        self.progress.setFormat("idle")
        self.source_label = QLabel("")
        status = QHBoxLayout()
        status.addWidget(self.source_label, 1)
        status.addWidget(self.progress)
        lay = QVBoxLayout(self)
        lay.addLayout(bar)
        lay.addWidget(split, 1)
        lay.addLayout(status)
        # Ctrl+O is the window's (open a session) and nothing else's
        for seq, fn in (("Ctrl+Shift+O", self._open_dialog), ("Ctrl+R", self.run), ("Ctrl+E", self._export_dialog),
                        ("Escape", self.cancel)):
            sc = QShortcut(QKeySequence(seq), self)
            sc.setContext(Qt.ShortcutContext.WidgetWithChildrenShortcut)
            sc.activated.connect(fn)
        self._refresh_tabs()

    # -- loading -----------------------------------------------------------------------------
    def load_sample(self, size: int = 512) -> None:
        """Load the built-in sample (rendered in the engine): flushed frame + neutral reference."""
        def make(ctx, size):
            from studio.synth.sample_texture import make_sample

            ctx.progress(0.1, "rendering the sample face")
            return make_sample(size)

        self._submit(_with_display(make, lambda s: s.frames["flushed"]), size, name="render sample",
                     on_done=self._sample_ready)

    def _sample_ready(self, out) -> None:
        sample, self.display = out
        self.model = sample.model
        self.pixels = sample.frames["flushed"]
        self.reference_pixels = sample.frames["neutral"]
        self.saturation = 0.999
        self.source = "built-in sample (flushed frame; reference: neutral)"
        self.mode.setCurrentIndex(list(MODES).index("delta"))
        self._texture_ready()

    def open_pair(self, clear: str | Path, filtered: str | Path, reference: bool = False) -> None:
        """Read a texture pair in the engine; ``reference=True`` loads the reference frame."""
        def done(out):
            (pixels, sat), display = out
            if reference:
                if self.pixels is not None and pixels.shape != self.pixels.shape:
                    self._fail(f"the reference is {pixels.shape[1]}×{pixels.shape[0]} but the texture is "
                               f"{self.pixels.shape[1]}×{self.pixels.shape[0]}: they must share one UV layout")
                    return
                self.reference_pixels = pixels
                self.summary.setText(f"Reference frame: {Path(clear).name} + {Path(filtered).name}")
            else:
                self.pixels, self.display = pixels, display
                self.saturation = saturation_limit(sat)
                self.source = f"{Path(clear).name} + {Path(filtered).name}"
                self._texture_ready()

        self._submit(_with_display(steps.load_pair, lambda pair: pair[0]), clear, filtered,
                     name=f"read {Path(clear).name}", on_done=done)

    def _texture_ready(self) -> None:
        if not self.display or next(iter(self.display.values())).shape[:2] != self.pixels.shape[:2]:
            self._make_display()
        self.result, self.prepared = None, {}
        self._reprobe()
        self.export_button.setEnabled(False)
        h, w = self.pixels.shape[:2]
        self.source_label.setText(f"{self.source}: {w}×{h} texels")
        self.summary.setText("Texture loaded. Choose a mode and press Run (Ctrl+R).")
        self._refresh_tabs()
        self.tabs.setCurrentIndex([k for k, _ in TABS].index("clear"))
        self._show_current()
        self.texture_loaded.emit()

    def open_pair_frame(self, root, pair: int, take: str, frame: int | None = None) -> None:
        """A stereo pair's calibrated frame from a session (:func:`studio.app.pair_view.pair_frame`,
        in the engine): the pair's model from its accepted calibrations, both cameras' frame
        linearised and registered — no files picked by hand."""
        from studio.app.pair_view import pair_frame

        def done(out):
            pf, self.display = out
            self.model = pf.model
            self.pixels = pf.pixels
            self.reference_pixels = None
            self.saturation = pf.saturation * 0.999
            self.source = pf.source
            self.mode.setCurrentIndex(list(MODES).index("six"))
            self._texture_ready()

        self._submit(_with_display(pair_frame, lambda pf: pf.pixels), root, pair, take, frame,
                     name=f"pair {pair} of {take}", on_done=done)

    def _make_display(self) -> None:
        """The RGB tabs' display images for pixels set without them (scripts), in the engine."""
        self.display = {}
        pixels = self.pixels
        bridge = self.window.engine_bridge.create(
            lambda ctx: {"clear": display_rgb8(pixels[..., :3]), "filtered": display_rgb8(pixels[..., 3:6])},
            name="texture display")

        def done(display):
            if self.pixels is pixels:
                self.display = display
                if self.current_map() in display:
                    self._show_current()

        bridge.finished.connect(done)
        self.window.engine_bridge.start(bridge)

    def set_model(self, model: SixPrimaryModel) -> None:
        self.model = model
        self.result, self.prepared = None, {}
        self._refresh_tabs()
        self.summary.setText(f"Camera pair: {model.name}")

    # -- running -----------------------------------------------------------------------------
    def run(self, mode: str | None = None) -> None:
        """Invert the loaded texture in the engine (mode: six, three, temporal or delta)."""
        if self._job is not None:
            return
        if self.pixels is None:
            self._fail("load a texture pair (or the sample) first")
            return
        mode = mode or self.mode.currentData()
        if MODES[mode].needs_reference and self.reference_pixels is None:
            self._fail(f"{mode} mode needs a reference frame: open one with “Reference…”")
            return
        if self.model is None:
            self.model = SixPrimaryModel.from_library()
        self._submit(_with_prepared_maps(invert_mode), self.pixels, self.model, mode, self.reference_pixels, self.noise.value(),
                     self.saturation, name=f"{mode} inversion", on_done=self._result_ready)

    def cancel(self) -> None:
        if self._job is not None:
            self._job.job.cancel()
            self.progress.setFormat("cancelling…")

    def _result_ready(self, out) -> None:
        result, self.prepared = out
        self.result = result
        self.export_button.setEnabled(True)
        m = result.maps
        s = result.summary
        counts = ", ".join(f"{k}: {v:,}" for k, v in s["status"].items())
        hb = s.get("hemoglobin", {})
        text = (f"<b>{MODES[result.mode].label}</b>: inversion of {m.status.size:,} texels in {m.seconds:.2f} s "
                f"({m.status.size / max(m.seconds, 1e-9) / 1e6:.1f} Mtexel/s).<br>{counts}.")
        if hb:
            text += f"<br>Hemoglobin median {hb['median'] * 100:.3f} % (5–95 %: {hb['p5'] * 100:.3f}–{hb['p95'] * 100:.3f})."
        self.summary.setText(text)
        self._refresh_tabs()
        key = "delta_hemoglobin" if result.delta_hemoglobin is not None else "hemoglobin"
        index = [k for k, _ in TABS].index(key)
        if self.tabs.currentIndex() != index:
            self.tabs.setCurrentIndex(index)      # shows the map (currentChanged)
        else:
            self._show_current()

        def rest():   # the ROI table and the probe in the next event-loop turns: each stays short
            if self.result is not result:
                return
            self._update_roi(*self.view.roi_slices())
            QTimer.singleShot(0, self, lambda: (self._reprobe(), self.result_ready.emit(result))
                              if self.result is result else None)

        QTimer.singleShot(0, self, rest)

    def _reprobe(self) -> None:
        """The probe shows the texel it showed, from the data now loaded (never a previous run's)."""
        self.probe_widget.clear()
        if self._probed is not None and self.pixels is not None:
            row, col = self._probed
            if row < self.pixels.shape[0] and col < self.pixels.shape[1]:
                self.probe(row, col)

    # -- showing -----------------------------------------------------------------------------
    def _refresh_tabs(self) -> None:
        have = self.result is not None
        for i, (key, _) in enumerate(TABS):
            if key in ("clear", "filtered"):
                enabled = self.pixels is not None
            elif key in ("delta_hemoglobin", "relative_change"):
                enabled = have and self.result.delta_hemoglobin is not None
            else:
                enabled = have
            self.tabs.setTabEnabled(i, enabled)

    def current_map(self) -> str:
        return TABS[self.tabs.currentIndex()][0]

    def map_data(self, key: str) -> np.ndarray | None:
        if key in ("clear", "filtered"):   # display RGB made on the worker that read the texture
            return None if self.pixels is None else self.display.get(key)
        if self.result is None:
            return None
        return _map_of(self.result, key)

    def show_map(self, key: str) -> None:
        self.tabs.setCurrentIndex([k for k, _ in TABS].index(key))
        self._show_current()

    def _show_current(self) -> None:
        key = self.current_map()
        data = self.map_data(key)
        if data is not None:
            self.view.show_map(key, data, self.prepared.get(key))

    def probe(self, row: int, col: int) -> dict:
        """Show texel (row, col) in the probe; returns what is shown."""
        self._probed = (row, col)
        return self.probe_widget.show_texel(row, col, self.pixels, self.result, self.model)

    def _update_roi(self, rows, cols) -> None:
        if self.result is None:
            return
        m = self.result.maps
        maps = {"hemoglobin": m.hemoglobin, "melanin": m.melanin, "specular": m.specular,
                "uncertainty": m.uncertainty, "residual": m.residual}
        if self.result.delta_hemoglobin is not None:
            maps["delta_hemoglobin"] = self.result.delta_hemoglobin
            maps["relative_change"] = self.result.relative_change
        scales = {k: (MAP_STYLE[k][2], MAP_STYLE[k][3]) for k in maps}
        self.roi_table.update_stats(roi_statistics(maps, rows, cols), scales)
        self._roi_pending = (rows, cols)
        if self._roi_job is None:
            self._start_roi_estimate()

    def _start_roi_estimate(self) -> None:
        """The joint ROI estimate of the latest ROI, in the engine (ROI moves while one runs are
        coalesced into one more run)."""
        if self._roi_pending is None or self.result is None:
            return
        rows, cols = self._roi_pending
        self._roi_pending = None
        result = self.result
        reference = self.reference_pixels if MODES[result.mode].needs_reference else None
        self.roi_joint_label.setText("joint ROI estimate: solving…")
        bridge = self.window.engine_bridge.create(
            roi_estimate_step, self.pixels, self.model, result.mode, rows, cols, reference,
            self.noise.value(), self.saturation, name="ROI estimate")
        self._roi_job = bridge
        bridge.finished.connect(lambda est: self._roi_estimate_done(bridge, result, est))
        bridge.failed.connect(lambda msg, tb: self._roi_estimate_done(bridge, result, {"error": msg}))
        bridge.cancelled.connect(lambda: self._roi_estimate_done(bridge, result, {"error": "cancelled"}))
        self.window.engine_bridge.start(bridge)

    def _roi_estimate_done(self, bridge, result, est: dict) -> None:
        if self._roi_job is bridge:
            self._roi_job = None
        if self._roi_pending is not None:
            self._start_roi_estimate()
            return
        if result is not self.result:
            return
        self.roi_joint = est
        if "error" in est:
            self.roi_joint_label.setText(f"joint ROI estimate: {est['error']}")
        else:
            self.roi_joint_label.setText(format_roi_estimate(est))
        self.roi_estimated.emit(est)

    # -- export ------------------------------------------------------------------------------
    def export(self, folder: str | Path, formats=("exr", "png")) -> None:
        """Write every map of the current result to ``folder`` in the engine."""
        if self.result is None:
            self._fail("run an inversion before exporting")
            return
        prov = {"inputs": self.source, "model": self.model.to_dict() if self.model else None}
        self._submit(steps.export_maps, self.result, folder, formats, prov, name="export maps",
                     on_done=lambda paths: self._exported(paths, folder))

    def _exported(self, paths, folder) -> None:
        self.summary.setText(f"Exported {len(paths)} files to {folder}")
        self.exported.emit([str(p) for p in paths])

    # -- dialogs -----------------------------------------------------------------------------
    def _pick_pair(self, title: str):
        clear, _ = QFileDialog.getOpenFileName(self, f"{title}: clear camera texture", "",
                                               "Textures (*.exr *.png *.tif *.tiff)")
        if not clear:
            return None
        filtered, _ = QFileDialog.getOpenFileName(self, f"{title}: filtered camera texture",
                                                  str(Path(clear).parent), "Textures (*.exr *.png *.tif *.tiff)")
        return (clear, filtered) if filtered else None

    def _open_dialog(self) -> None:
        pair = self._pick_pair("Open texture pair")
        if pair:
            self.open_pair(*pair)

    def _open_reference_dialog(self) -> None:
        pair = self._pick_pair("Reference frame")
        if pair:
            self.open_pair(*pair, reference=True)

    def _export_dialog(self) -> None:
        if self.result is None:
            return
        folder = QFileDialog.getExistingDirectory(self, "Export maps to folder")
        if folder:
            self.export(folder)

    def _model_dialog(self) -> None:
        from studio.gui.inspector.model_dialog import ModelDialog

        dlg = ModelDialog(self, self.model)
        if dlg.exec():
            try:
                self.set_model(dlg.model())
            except (ValueError, KeyError, FileNotFoundError) as exc:
                self._fail(str(exc).strip("'\""))

    # -- engine plumbing ---------------------------------------------------------------------
    def _submit(self, fn, *args, name: str, on_done) -> None:
        if self._job is not None:
            self._fail("the inspector is busy; wait or cancel (Esc)")
            return
        bridge = self.window.engine_bridge.create(fn, *args, name=name)
        self._job = bridge
        for b in (self.run_button, self.open_button, self.sample_button, self.export_button):
            b.setEnabled(False)
        self.cancel_button.setEnabled(True)
        show_progress(self.progress, 0, f"{name}: %p%")
        bridge.progressed.connect(lambda f, m: show_progress(self.progress, int(f * 1000), f"{m or name}  %p%"))
        bridge.finished.connect(lambda value: self._job_done(bridge, on_done, value))
        bridge.failed.connect(lambda msg, tb: self._job_failed(bridge, name, msg, tb))
        bridge.cancelled.connect(lambda: self._job_cancelled(bridge, name))
        self.window.engine_bridge.start(bridge)

    def _release(self, bridge) -> None:
        if self._job is bridge:
            self._job = None
        for b in (self.run_button, self.open_button, self.sample_button):
            b.setEnabled(True)
        self.export_button.setEnabled(self.result is not None)
        self.cancel_button.setEnabled(False)

    def _job_done(self, bridge, on_done, value) -> None:
        self._release(bridge)
        show_progress(self.progress, 1000, f"done in {bridge.job.elapsed:.2f} s")
        on_done(value)

    def _job_failed(self, bridge, name, msg, tb) -> None:
        self._release(bridge)
        self.progress.setFormat("failed")
        self._fail(f"{name} failed: {msg}", tb)

    def _job_cancelled(self, bridge, name) -> None:
        self._release(bridge)
        self.progress.setFormat(f"{name} cancelled")
        self.summary.setText(f"{name} cancelled; nothing was changed.")

    def _fail(self, message: str, details: str = "") -> None:
        self.summary.setText(f"<span style='color:#e66'>{message}</span>")
        show = getattr(self.window, "show_error", None)
        if show is not None:
            show("Hemoglobin inspector", message, details)
        else:
            QMessageBox.warning(self, "Hemoglobin inspector", message)
        self.step_failed.emit(message)

    def shutdown(self) -> None:
        """Called by the main window on close: stop any running step."""
        self.cancel()
