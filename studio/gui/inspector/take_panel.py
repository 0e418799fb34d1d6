"""The take inspector: a processed take's maps over time, two takes side by side, ROIs with their
Δhemoglobin time curves (*View → Take inspector*, Ctrl+6).

Binds :class:`studio.app.take_view.TakeView` (files, joint-estimate time curves) and
:class:`studio.app.take_view.Playback` (the timeline). Everything that reads or computes runs in
the engine: a flash's two maps are read and prepared (:func:`prepare_map`, with one range shared
by both sides so that colours compare) on a worker, at most one such job in flight — a scrub
that outruns the disk shows the latest flash asked for, never a queue of stale ones; each ROI's
curves are solved on a worker whenever it is moved (coalesced the same way). The GUI thread only
hands arrays to pyqtgraph.
"""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtGui import QKeySequence, QShortcut
from PySide6.QtWidgets import (QComboBox, QHBoxLayout, QLabel, QPushButton, QSlider, QSplitter, QVBoxLayout,
                               QWidget)

from studio.app.take_view import TEXTURE_VIEWS, Playback, Roi, TakeView, processed_takes
from studio.gui.inspector.map_view import MAP_STYLE, MapView, PreparedMap, display_rgb8, prepare_map
from studio.gui.inspector.time_curves import ROI_COLOURS, TimeCurves

__all__ = ["TakeInspectorPanel", "load_pair_step"]

NONE = "—"


def load_pair_step(ctx, views: list, flash_index: int, view: str) -> dict:
    """Engine step: the ``view`` of flash number ``flash_index`` of each TakeView in ``views``
    (the right take's flash clamped to its length), prepared for display with one shared range."""
    out = {}
    for k, tv in enumerate(views):
        if tv is None:
            continue
        ctx.progress(k / len(views), f"{tv.take}: {view}")
        f = tv.flashes[min(flash_index, len(tv.flashes) - 1)]
        data = tv.load(f, view)
        out[k] = (f, display_rgb8(data) if view in TEXTURE_VIEWS else prepare_map(view, data))
    maps = [p for _, p in out.values() if isinstance(p, PreparedMap)]
    if len(maps) > 1:  # one range for both sides: the same colour means the same value
        symmetric = MAP_STYLE.get(view, (None, False))[1]
        lo, hi = min(p.levels[0] for p in maps), max(p.levels[1] for p in maps)
        if symmetric:
            m = max(abs(lo), abs(hi))
            lo, hi = -m, m
        for p in maps:
            p.levels = (lo, hi)
    return out


class TakeInspectorPanel(QWidget):
    """The panel (module docstring). Signals for scripts and tests: ``takes_listed`` (names),
    ``flash_shown(index)`` once a flash's maps are on screen, ``curve_ready(roi, side)``."""

    takes_listed = Signal(list)
    mesh_point_requested = Signal(str, int, object)   # take, flash, rig point (3,) mm: a texel clicked
    texel_linked = Signal(int, int)                   # row, col probed from a mesh-viewer pick
    flash_shown = Signal(int)
    curve_ready = Signal(str, str)
    problem = Signal(str)

    def __init__(self, window):
        super().__init__()
        self.window = window
        self.session = None
        self.take_views: dict[str, TakeView] = {}     # every processed take of the session, read on a worker
        self.views: list[TakeView | None] = [None, None]
        self.playback = Playback()
        self.playback.changed.connect(self._seeked)   # moved only by the GUI thread (slider, timer, cursor)
        self.rois: list[tuple[Roi, str, list]] = []   # (roi, colour, its RectROI on each side)
        self._cache: OrderedDict = OrderedDict()      # (takes, flash index, view) → prepared maps
        self._loading = None                          # the key being loaded
        self._curve_jobs: dict[str, object] = {}      # roi name → bridge in flight
        self._curve_dirty: set[str] = set()

        self.take_a, self.take_b, self.view = QComboBox(), QComboBox(), QComboBox()
        self.take_a.setToolTip("The take on the left (solid curves)")
        self.take_b.setToolTip("The take on the right (dashed curves), e.g. neutral to compare against")
        self.view.setToolTip("The map or texture shown")
        for box in (self.take_a, self.take_b):
            box.currentTextChanged.connect(self._takes_changed)
        self.view.currentTextChanged.connect(lambda _t: self._request())
        self.add_roi_button = QPushButton("Add ROI")
        self.add_roi_button.setToolTip("A region whose Δ hemoglobin is followed over the take (joint estimate ±1σ)")
        self.add_roi_button.clicked.connect(lambda: self.add_roi())
        top = QHBoxLayout()
        for label, w in (("Take", self.take_a), ("beside", self.take_b), ("Show", self.view)):
            top.addWidget(QLabel(label))
            top.addWidget(w)
        top.addWidget(self.add_roi_button)
        top.addStretch(1)
        self.export_button = QPushButton("Export USD…")
        self.export_button.setToolTip("The take as a USD scene (mesh over time, textures and maps as EXR, "
                                      "the rig's cameras) and OBJ/PLY per flash: studio export")
        self.export_button.clicked.connect(self.open_export_dialog)
        self.export_dialog = None
        top.addWidget(self.export_button)

        self.map_a = self.map_b = self.curves = None   # made by _build_views
        self.titles = [QLabel(), QLabel()]

        self.play_button = QPushButton("▶ Play")
        self.play_button.setCheckable(True)
        self.play_button.setToolTip("Play the take's flashes (Space, in this panel)")
        play = QShortcut(QKeySequence("Space"), self, context=Qt.ShortcutContext.WidgetWithChildrenShortcut)
        play.activated.connect(self.play_button.toggle)
        self.play_button.toggled.connect(self._play_toggled)
        self.slider = QSlider(Qt.Orientation.Horizontal)
        self.slider.setToolTip("Scrub the take's flashes")
        self.slider.valueChanged.connect(self.playback.seek)
        self.flash_label = QLabel("no take")
        self.flash_label.setMinimumWidth(220)
        self.timer = QTimer(self)
        self.timer.timeout.connect(self._tick)
        timeline = QHBoxLayout()
        timeline.addWidget(self.play_button)
        timeline.addWidget(self.slider, 1)
        timeline.addWidget(self.flash_label)

        self.probe_label = QLabel("")
        self.status = QLabel("Open a session with a processed take (studio perfcap).")
        self.status.setWordWrap(True)

        self.split = QSplitter(Qt.Orientation.Vertical)
        lay = QVBoxLayout(self)
        lay.addLayout(top)
        lay.addWidget(self.split, 1)
        lay.addLayout(timeline)
        lay.addWidget(self.probe_label)
        lay.addWidget(self.status)
        self._build_views()
        self.split.hide()   # shown with the first processed take: an empty panel paints no pyqtgraph scene

    def _build_views(self) -> None:
        """The two map views and the curves plot (made with the panel, at start-up)."""
        if self.map_a is not None:
            return
        self.map_a, self.map_b = MapView(), MapView()
        sides = QSplitter(Qt.Orientation.Horizontal)
        for title, mv in zip(self.titles, (self.map_a, self.map_b)):
            mv.roi.hide()   # this panel's ROIs are its own (several, mirrored on both sides)
            mv.probed.connect(self._probed)
            mv.graphics.scene().sigMouseClicked.connect(lambda ev, mv=mv: self._map_clicked(mv, ev))
            box = QWidget()
            lay = QVBoxLayout(box)
            lay.setContentsMargins(0, 0, 0, 0)
            title.setStyleSheet("font-weight: bold")
            lay.addWidget(title)
            lay.addWidget(mv, 1)
            sides.addWidget(box)
        self.map_b.view.setXLink(self.map_a.view)
        self.map_b.view.setYLink(self.map_a.view)
        self.curves = TimeCurves()
        self.curves.seek_requested.connect(self._seek_flash)
        self.split.addWidget(sides)
        self.split.addWidget(self.curves)
        self.split.setStretchFactor(0, 3)
        self.split.setStretchFactor(1, 2)

    # -- session and takes -------------------------------------------------------------------
    def open_session(self, path) -> None:
        """List the session's processed takes (on a worker: it reads the manifest)."""
        from studio.session import Session

        def listing(ctx):
            s = Session.open(Path(path), check_files=False)
            views = {t: TakeView(s, t) for t in processed_takes(s)}
            for tv in views.values():   # the small files the GUI thread would otherwise read
                tv.views(), tv.neutral_flashes()
            return s, views

        bridge = self.window.engine_bridge.create(listing, name="processed takes")
        bridge.finished.connect(lambda r: self._listed(*r))
        bridge.failed.connect(lambda msg, tb: self._show_problem(msg))
        self.window.engine_bridge.start(bridge)

    def _listed(self, session, views: dict) -> None:
        self.session, self.take_views = session, views
        takes = list(views)
        self._cache.clear()
        for box, extra in ((self.take_a, []), (self.take_b, [NONE])):
            box.blockSignals(True)
            box.clear()
            box.addItems(extra + takes)
            box.blockSignals(False)
        self.split.setVisible(bool(takes))
        if not takes:
            self.status.setText(f"No take of {session.root} has a performance capture yet; "
                                f"run: studio perfcap {session.root}")
        else:
            # the first take that is not the reference on the left, the reference beside it
            ref = views[takes[0]].reference_take
            left = next((t for t in takes if t != ref), takes[0])
            self.take_a.setCurrentText(left)
            self.take_b.setCurrentText(ref if ref in takes and ref != left else NONE)
            self._takes_changed()
        self.takes_listed.emit(takes)

    def set_takes(self, left: str, right: str | None = None) -> None:
        self.take_a.setCurrentText(left)
        self.take_b.setCurrentText(right or NONE)

    def _takes_changed(self, *_args) -> None:
        if self.session is None or not self.take_a.currentText():
            return
        names = [self.take_a.currentText(), self.take_b.currentText()]
        self.views = [self.take_views.get(n) for n in names]
        if self.views[0] is None:
            return
        a = self.views[0]
        keep = self.view.currentText()
        self.view.blockSignals(True)
        self.view.clear()
        self.view.addItems(a.views())
        if keep in a.views():
            self.view.setCurrentText(keep)
        self.view.blockSignals(False)
        self.slider.blockSignals(True)
        self.slider.setRange(0, len(a.flashes) - 1)
        self.slider.blockSignals(False)
        self.playback.set_flashes(a.flashes)
        self.timer.setInterval(int(max(1000.0 / max(a.fps, 1e-3), 150)))
        self.status.setText(f"{a.take}: {len(a.flashes)} flashes; melanin and the Δ baseline from "
                            f"{a.reference_take} ({len(a.neutral_flashes())} flashes); curves: joint ROI "
                            "estimate ±1σ (incl. the model-mismatch floor)")
        for roi, _c, _items in self.rois:
            self._curves_for(roi)
        self._request()

    # -- timeline ----------------------------------------------------------------------------
    def _seeked(self, index: int, flash: int) -> None:
        self.slider.blockSignals(True)
        self.slider.setValue(index)
        self.slider.blockSignals(False)
        a = self.views[0]
        self.flash_label.setText(f"flash {flash} ({index + 1}/{len(a.flashes)}) · {flash / a.fps:.2f} s"
                                 if a else "")
        self.curves.set_cursor(flash)
        self._request()

    def _seek_flash(self, flash: int) -> None:
        a = self.views[0]
        if a:
            self.playback.seek(int(np.argmin(np.abs(np.array(a.flashes) - flash))))

    def _play_toggled(self, on: bool) -> None:
        self.play_button.setText("❚❚ Pause" if on else "▶ Play")
        (self.timer.start if on else self.timer.stop)()

    def _tick(self) -> None:
        if self._loading is None:   # play no faster than the maps arrive
            self.playback.step(1)

    # -- maps --------------------------------------------------------------------------------
    def _key(self):
        return (tuple(v.take if v else None for v in self.views), self.playback.index, self.view.currentText())

    def _request(self) -> None:
        if self.views[0] is None or not self.view.currentText():
            return
        key = self._key()
        if key in self._cache:
            self._cache.move_to_end(key)
            self._show(key, self._cache[key])
            return
        if self._loading is not None:
            return   # the job in flight re-requests the latest key when it ends
        self._loading = key
        bridge = self.window.engine_bridge.create(load_pair_step, list(self.views), key[1], key[2],
                                                  name=f"maps of flash {key[1]}")
        bridge.finished.connect(lambda out, key=key: self._loaded(key, out))
        bridge.failed.connect(lambda msg, tb: self._loaded(key, None, msg))
        bridge.cancelled.connect(lambda: self._loaded(key, None, "cancelled"))
        self.window.engine_bridge.start(bridge)

    def _loaded(self, key, out, error: str | None = None) -> None:
        self._loading = None
        if error:
            self._show_problem(error)
        else:
            self._cache[key] = out
            while len(self._cache) > 48:
                self._cache.popitem(last=False)
        if key != self._key():
            self._request()
        elif out is not None:
            self._show(key, out)

    def _show(self, key, out: dict, side: int = 0) -> None:
        """Show ``side``'s map, then the other side's in the next turn of the event loop: each
        repaint of a map view (its image and histogram) is its own GUI-thread slice."""
        if key != self._key():
            return   # superseded while the first side was painted
        view = key[2]
        mv, title, tv = (self.map_a, self.map_b)[side], self.titles[side], self.views[side]
        mv.setVisible(tv is not None)
        title.setVisible(tv is not None)
        if side in out:
            f, prepared = out[side]
            if isinstance(prepared, PreparedMap):
                mv.show_map(view, prepared.data, prepared)
            else:
                mv.show_map(view, prepared)
            title.setText(f"{tv.take} · flash {f}")
        if side == 0:
            QTimer.singleShot(0, lambda: self._show(key, out, 1))
        else:
            self.flash_shown.emit(key[1])

    def _probed(self, row: int, col: int) -> None:
        parts = []
        for mv, tv in zip((self.map_a, self.map_b), self.views):
            if tv is None or mv.data is None or mv.data.ndim != 2:
                continue
            unit = MAP_STYLE.get(mv.name, ("", False, 1.0, ""))[3]
            v = mv.data[row, col]
            parts.append(f"{tv.take}: {'off the face' if not np.isfinite(v) else f'{v:.3f} {unit}'}")
        self.probe_label.setText(f"texel ({row}, {col}): " + " · ".join(parts) if parts else "")

    # -- the mesh viewer link ----------------------------------------------------------------
    def _map_clicked(self, mv, event) -> None:
        """A texel clicked: its point on the tracked mesh (worker) → the mesh viewer picks there."""
        if event.button() != Qt.MouseButton.LeftButton:
            return
        hit = mv.texel_at(event.scenePos())
        side = 0 if mv is self.map_a else 1
        tv = self.views[side]
        if hit is None or tv is None:
            return
        flash = tv.flashes[min(self.playback.index, len(tv.flashes) - 1)]
        bridge = self.window.engine_bridge.create(lambda ctx: tv.point_at_texel(flash, *hit), name="texel → mesh")
        bridge.finished.connect(lambda p: p is not None and self._request_mesh_point(tv.take, flash, p))
        self.window.engine_bridge.start(bridge)

    def _request_mesh_point(self, take: str, flash: int, point) -> None:
        self.mesh_point_requested.emit(take, flash, point)
        viewer = getattr(self.window, "panels", {}).get("viewer")
        if viewer is None or not hasattr(viewer, "pick_point") or viewer.model.session is None \
                or flash not in viewer.model.flashes(take):
            return   # no mesh viewer on this session's take: the signal is all
        self._connect_viewer(viewer)
        scene = viewer.scene
        if scene is not None and (scene.take, scene.flash) == (take, flash):
            viewer.pick_point(np.asarray(point))
        else:   # the viewer loads the flash first (on its worker), then picks
            self._pending_pick = (take, flash, np.asarray(point))
            if viewer.model.take != take:
                viewer.take_box.setCurrentText(take)   # the viewer's own take chooser (its timeline follows)
            viewer.show_flash(take, flash)

    def _connect_viewer(self, viewer) -> None:
        if getattr(self, "_viewer_connected", False):
            return
        self._viewer_connected = True
        self._pending_pick = None

        def shown(take, flash):
            pend, self._pending_pick = self._pending_pick, None
            if pend is not None and pend[:2] == (take, flash):
                viewer.pick_point(pend[2])

        viewer.scene_shown.connect(shown)
        viewer.pick_shown.connect(lambda info: info is not None and viewer.scene is not None and self.link_pick(
            viewer.scene.take, viewer.scene.flash, info.position))

    def link_pick(self, take: str, flash: int, point) -> None:
        """A point picked on the mesh (rig mm, at ``take``'s ``flash``) → the texel under it, probed
        on both sides, the timeline at that flash (the texel found on a worker: a k-d tree)."""
        side = next((k for k, tv in enumerate(self.views) if tv is not None and tv.take == take), None)
        if side is None or flash not in self.views[side].flashes:
            self.probe_label.setText(f"the mesh pick is on {take} flash {flash}, not a take shown here")
            return
        tv = self.views[side]
        bridge = self.window.engine_bridge.create(lambda ctx: tv.texel_at_point(flash, point), name="mesh → texel")

        def done(hit):
            row, col, d = hit
            if side == 0:
                self.playback.seek(tv.flashes.index(flash))
            for mv in (self.map_a, self.map_b):
                mv.probe(row, col, pin=True)
            self.probe_label.setText(self.probe_label.text() + f"  (mesh pick, {d:.2f} mm from the tracked vertex)")
            self.texel_linked.emit(row, col)

        bridge.finished.connect(done)
        self.window.engine_bridge.start(bridge)

    # -- ROIs and their curves ---------------------------------------------------------------
    def add_roi(self, rows: tuple[int, int] | None = None, cols: tuple[int, int] | None = None) -> Roi:
        """A new ROI (default: a 24-texel square near the atlas centre), shown on both sides."""
        size = self.views[0].atlas_size() if self.views[0] else 512
        n = len(self.rois) + 1
        if rows is None or cols is None:
            r0 = int(size * (0.3 + 0.08 * (n - 1))) % (size - 24)
            rows, cols = (r0, r0 + 24), (int(size * 0.4), int(size * 0.4) + 24)
        roi = Roi(f"ROI {n}", tuple(map(int, rows)), tuple(map(int, cols)))
        colour = ROI_COLOURS[(n - 1) % len(ROI_COLOURS)]
        items = []
        for mv in (self.map_a, self.map_b):
            item = pg.RectROI([cols[0], rows[0]], [cols[1] - cols[0], rows[1] - rows[0]],
                              pen=pg.mkPen(colour, width=2), snapSize=1.0, translateSnap=True, scaleSnap=True)
            item.addScaleHandle([1, 1], [0, 0])
            mv.view.addItem(item)
            items.append(item)
        for k, item in enumerate(items):
            item.sigRegionChangeFinished.connect(lambda it, k=k, name=roi.name: self._roi_moved(name, k))
        self.rois.append((roi, colour, items))
        self._curves_for(roi)
        return roi

    def _roi_moved(self, name: str, side: int) -> None:
        for i, (roi, colour, items) in enumerate(self.rois):
            if roi.name != name:
                continue
            pos, size = items[side].pos(), items[side].size()
            new = Roi(name, (int(round(pos.y())), int(round(pos.y() + size.y()))),
                      (int(round(pos.x())), int(round(pos.x() + size.x()))))
            other = items[1 - side]
            other.blockSignals(True)
            other.setPos([new.cols[0], new.rows[0]])
            other.setSize([new.cols[1] - new.cols[0], new.rows[1] - new.rows[0]])
            other.blockSignals(False)
            if new != roi:
                self.rois[i] = (new, colour, items)
                self._curves_for(new)

    def _curves_for(self, roi: Roi) -> None:
        """Solve the ROI's curves for both takes on a worker (one job per ROI in flight)."""
        if self.views[0] is None:
            return
        if roi.name in self._curve_jobs:
            self._curve_dirty.add(roi.name)
            return
        views = list(self.views)

        def solve(ctx):
            return [None if tv is None else tv.roi_curve(roi, ctx.subrange(k / 2, (k + 1) / 2))
                    for k, tv in enumerate(views)]

        bridge = self.window.engine_bridge.create(solve, name=f"{roi.name} time curves")
        bridge.finished.connect(lambda res: self._curves_done(roi, res))
        bridge.failed.connect(lambda msg, tb: self._curves_done(roi, None, msg))
        bridge.cancelled.connect(lambda: self._curves_done(roi, None, "cancelled"))
        self._curve_jobs[roi.name] = bridge
        self.window.engine_bridge.start(bridge)

    def _curves_done(self, roi: Roi, result, error: str | None = None) -> None:
        self._curve_jobs.pop(roi.name, None)
        current = next((r for r, _c, _i in self.rois if r.name == roi.name), None)
        if roi.name in self._curve_dirty or current != roi:
            self._curve_dirty.discard(roi.name)
            if current is not None:
                self._curves_for(current)
            return
        colour = next(c for r, c, _i in self.rois if r.name == roi.name)
        if error:
            self._show_problem(f"{roi.name}: {error}")
            return
        for side, curve in zip("ab", result):   # each side drawn in its own turn of the event loop
            QTimer.singleShot(0, lambda side=side, curve=curve: self._draw_curve(roi, side, colour, curve))

    def _draw_curve(self, roi: Roi, side: str, colour: str, curve: dict | None) -> None:
        if curve is None:
            self.curves.remove_curve(roi.name, side)
            return
        peak = int(np.argmax(np.abs(curve["relative_change"])))
        label = (f"{roi.name} · {curve['take']} (peak {100 * curve['relative_change'][peak]:+.1f} ± "
                 f"{100 * curve['relative_change_sigma'][peak]:.1f} %)")
        self.curves.set_curve(roi.name, side, colour, curve, label)
        self.curve_ready.emit(roi.name, side)

    def open_export_dialog(self):
        """The export dialog for the left take (studio.gui.inspector.export_dialog)."""
        from studio.gui.inspector.export_dialog import ExportDialog

        if self.session is None or not self.take_views:
            self._show_problem("Open a session with a processed take first.")
            return None
        self.export_dialog = ExportDialog(self.window, self.session, list(self.take_views), self.take_a.currentText(),
                                          parent=self)
        self.export_dialog.show()
        return self.export_dialog

    # -- panel protocol ----------------------------------------------------------------------
    def _show_problem(self, message: str) -> None:
        self.status.setText(message)
        self.problem.emit(message)

    def busy_reason(self) -> str | None:
        d = self.export_dialog
        return "an export is running" if d is not None and d.bridge is not None else None

    def shutdown(self) -> None:
        self.timer.stop()
