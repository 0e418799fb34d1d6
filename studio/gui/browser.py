"""The session browser: recordings and takes, each camera's video in a frame viewer, the state of
every processing step, and the way from accepted calibrations to a pair's maps.

Left, the open session's recordings (takes, colour charts, boards) and under each its cameras;
right, the frame viewer — scrub (slider, ←/→), play (Space) at the camera's frame rate — with the
frame's row profile beside it (mean code value per row: a flash that split between two frames
shows as a step, the dark lead-in and tail as near black; the exact split rows will come from
``studio.sync``) — and the step table (:func:`studio.app.steps.session_status`: step, subject,
state, detail or error). "Maps of pair …" opens the selected take's frame of a pair in the
hemoglobin inspector with the pair's calibrated model.

Frames are decoded by :class:`studio.app.frames.FrameServer` on its own thread; its answers come
back through a queued Qt signal, so scrubbing never holds the GUI thread.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QObject, Qt, QTimer, Signal
from PySide6.QtGui import QKeySequence, QShortcut
from PySide6.QtWidgets import (QComboBox, QHBoxLayout, QHeaderView, QLabel, QPushButton, QSlider, QSplitter,
                               QTableWidget, QTableWidgetItem, QTreeWidget, QTreeWidgetItem, QVBoxLayout, QWidget)

from studio.app.frames import FrameServer
from studio.app.steps import StepBoard

STATE_COLOURS = {"done": "#2e9d57", "missing": "#6b6b6b", "failed": "#d64541", "attention": "#d99a1e"}


class _Hop(QObject):
    frame = Signal(str, int, object, object)
    failed = Signal(str, str)


class FrameViewer(QWidget):
    """One video: the frame, its row profile, a scrub slider and play."""

    frame_shown = Signal(int)

    def __init__(self):
        super().__init__()
        self.server = FrameServer()
        self._hop = _Hop(self)
        self.server.frame_ready.connect(self._hop.frame.emit)
        self.server.failed.connect(self._hop.failed.emit)
        self._hop.frame.connect(self._show)
        self._hop.failed.connect(lambda path, msg: self.caption.setText(f"<span style='color:#ff7070'>{msg}</span>"))
        self.path: str | None = None
        self.frames = 0
        self.index = 0
        self.fps = 29.97
        self.profile: np.ndarray | None = None
        self.graphics = pg.GraphicsLayoutWidget()
        self.graphics.setBackground("#1e1e1e")
        self.view = self.graphics.addViewBox(lockAspect=True, invertY=True)
        self.view.setMenuEnabled(False)
        self.image = pg.ImageItem(axisOrder="row-major")
        self.view.addItem(self.image)
        self.rows = self.graphics.addPlot()
        self.rows.invertY(True)
        self.rows.setMaximumWidth(140)
        self.rows.setLabel("bottom", "row mean")
        self.rows.hideButtons()
        self.rows.setMouseEnabled(False, False)
        self.rows.setYLink(self.view)
        self.curve = self.rows.plot(pen=pg.mkPen("#f2cc60", width=1.5))
        self.slider = QSlider(Qt.Orientation.Horizontal)
        self.slider.valueChanged.connect(self.seek)
        self.play_button = QPushButton("▶ Play")
        self.play_button.setCheckable(True)
        self.play_button.toggled.connect(self._play)
        self.caption = QLabel("select a camera's video")
        self.caption.setWordWrap(True)
        self._timer = QTimer(self)
        self._timer.timeout.connect(self._advance)
        self._pending = False
        bar = QHBoxLayout()
        bar.addWidget(self.play_button)
        bar.addWidget(self.slider, 1)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.graphics, 1)
        lay.addLayout(bar)
        lay.addWidget(self.caption)
        for key, fn in (("Space", lambda: self.play_button.toggle()), ("Right", lambda: self.seek(self.index + 1)),
                        ("Left", lambda: self.seek(self.index - 1))):
            sc = QShortcut(QKeySequence(key), self)
            sc.setContext(Qt.ShortcutContext.WidgetWithChildrenShortcut)
            sc.activated.connect(fn)

    def open(self, path: str | Path, frames: int, fps: float, title: str) -> None:
        self.play_button.setChecked(False)
        self.path, self.frames, self.fps, self.title = str(path), int(frames), float(fps), title
        self.slider.blockSignals(True)
        self.slider.setRange(0, max(self.frames - 1, 0))
        self.slider.setValue(0)
        self.slider.blockSignals(False)
        self.index = 0
        self.server.request(self.path, 0)
        self._pending = True

    def seek(self, index: int) -> None:
        if self.path is None:
            return
        index = int(min(max(index, 0), self.frames - 1))
        self.index = index
        if self.slider.value() != index:
            self.slider.blockSignals(True)
            self.slider.setValue(index)
            self.slider.blockSignals(False)
        self.server.request(self.path, index)
        self._pending = True

    def _play(self, on: bool) -> None:
        self.play_button.setText("■ Pause" if on else "▶ Play")
        if on:
            self._timer.start(int(1000 / self.fps))
        else:
            self._timer.stop()

    def _advance(self) -> None:
        if self._pending:     # the decoder is behind: wait for it rather than pile up requests
            return
        if self.index + 1 >= self.frames:
            self.play_button.setChecked(False)
            return
        self.seek(self.index + 1)

    def _show(self, path: str, index: int, frame, profile) -> None:
        if path != self.path:
            return
        self._pending = False
        self.image.setImage(frame, autoLevels=False, levels=(0, 255))
        if self.profile is None or len(self.profile) != len(profile):
            self.view.autoRange(padding=0.01)
        self.profile = profile
        self.curve.setData(profile, np.arange(len(profile)) + 0.5)
        self.rows.setXRange(0, max(float(profile.max()) * 1.1, 10.0), padding=0)
        lit = float(profile.mean())
        steps = np.abs(np.diff(profile))
        split = int(np.argmax(steps)) + 1 if steps.size and steps.max() > 12 else None
        state = ("dark (lead-in or tail)" if lit < 8 else
                 f"split flash: step at row {split}" if split is not None else "lit")
        self.caption.setText(f"{self.title} · frame {index + 1}/{self.frames} · mean code {lit:.0f} · {state}")
        self.frame_shown.emit(index)

    def shutdown(self) -> None:
        self._timer.stop()
        self.server.close()


class SessionBrowser(QWidget):
    """The session browser panel (see the module docstring)."""

    def __init__(self, window):
        super().__init__()
        self.window = window
        self.studio = getattr(window, "studio", None)
        self.board = StepBoard()
        self.session = None
        self.title = QLabel("No session open — File → Open session… (Ctrl+O) or New session… (Ctrl+N)")
        self.title.setWordWrap(True)
        self.tree = QTreeWidget()
        self.tree.setHeaderLabels(["recording / camera", "frames"])
        self.tree.header().setSectionResizeMode(0, QHeaderView.ResizeMode.Stretch)
        self.tree.itemSelectionChanged.connect(self._selected)
        self.viewer = FrameViewer()
        self.steps = QTableWidget(0, 4)
        self.steps.setHorizontalHeaderLabels(["step", "subject", "state", "detail"])
        self.steps.verticalHeader().setVisible(False)
        self.steps.horizontalHeader().setSectionResizeMode(3, QHeaderView.ResizeMode.Stretch)
        self.steps.setEditTriggers(QTableWidget.EditTrigger.NoEditTriggers)
        self.pair_box = QComboBox()
        self.maps_button = QPushButton("Maps of this pair →")
        self.maps_button.setToolTip("open the selected take's frame of this pair in the hemoglobin inspector, with "
                                    "the pair's model from its accepted calibrations")
        self.maps_button.clicked.connect(self.open_pair_maps)
        self.refresh_button = QPushButton("↻")
        self.refresh_button.setToolTip("re-read the session's manifest (another process may have changed it)")
        self.refresh_button.setFixedWidth(30)
        self.refresh_button.clicked.connect(lambda: getattr(self.window, "reload_session", lambda: None)())
        left = QWidget()
        ll = QVBoxLayout(left)
        ll.setContentsMargins(0, 0, 0, 0)
        head = QHBoxLayout()
        head.addWidget(QLabel("<b>Recordings</b>"), 1)
        head.addWidget(self.refresh_button)
        ll.addLayout(head)
        ll.addWidget(self.tree, 1)
        pair_row = QHBoxLayout()
        pair_row.addWidget(self.pair_box, 1)
        pair_row.addWidget(self.maps_button)
        ll.addLayout(pair_row)
        right = QSplitter(Qt.Orientation.Vertical)
        right.addWidget(self.viewer)
        steps_box = QWidget()
        sl = QVBoxLayout(steps_box)
        sl.setContentsMargins(0, 0, 0, 0)
        sl.addWidget(QLabel("<b>Processing steps</b> (from the manifest's artifacts)"))
        sl.addWidget(self.steps)
        right.addWidget(steps_box)
        right.setSizes([520, 260])
        split = QSplitter(Qt.Orientation.Horizontal)
        split.addWidget(left)
        split.addWidget(right)
        split.setSizes([330, 900])
        split.setChildrenCollapsible(True)
        lay = QVBoxLayout(self)
        lay.addWidget(self.title)
        lay.addWidget(split, 1)
        if self.studio is not None:
            self.studio.session_opened.connect(self.show_session)
            self.studio.session_changed.connect(self.show_session)
            if self.studio.session is not None:
                self.show_session(self.studio.session)

    # -- the session -------------------------------------------------------------------------
    def show_session(self, session) -> None:
        self.session = session
        self.tree.clear()
        if session is None:
            self.title.setText("No session open")
            self.steps.setRowCount(0)
            return
        m = session.manifest
        self.title.setText(f"<b>{m.name}</b> — {session.root} · {len(m.takes)} takes · "
                           f"{len(m.rig.cameras)} cameras in {len(m.rig.pairs())} pairs")
        fps = {c.id: c.frame_rate for c in m.rig.cameras}
        groups = [("Takes", [(t.name, t.expression, t.videos) for t in m.takes]),
                  ("Colour charts", [(f"chart {c.chart}", "", c.videos) for c in m.calibration.charts]),
                  ("ChArUco boards", [(f"board, pair {b.pair}" if b.pair else "board, whole rig", "", b.videos) for b in m.calibration.boards])]
        first = None
        for title, recordings in groups:
            if not recordings:
                continue
            top = QTreeWidgetItem([title, str(len(recordings))])
            self.tree.addTopLevelItem(top)
            for name, expr, videos in recordings:
                rec = QTreeWidgetItem([f"{name}" + (f" · {expr}" if expr and expr != name else ""),
                                       "" if videos else "no footage"])
                rec.setData(0, Qt.ItemDataRole.UserRole, ("recording", name))
                top.addChild(rec)
                for cam, v in videos.items():
                    item = QTreeWidgetItem([cam, str(v.frames)])
                    item.setData(0, Qt.ItemDataRole.UserRole, ("video", name, cam, v.path, v.frames, fps.get(cam, 29.97)))
                    rec.addChild(item)
                    first = first or item
            top.setExpanded(True)
        self.pair_box.clear()
        for k, (l, r) in m.rig.pairs().items():
            self.pair_box.addItem(f"pair {k} ({l.id} + {r.id})", k)
        self.refresh_steps()
        if first is not None and self.viewer.path is None:
            first.parent().setExpanded(True)
            self.tree.setCurrentItem(first)

    def refresh_steps(self) -> None:
        if self.session is None:
            return
        rows = self.board.status(self.session.manifest)
        self.steps.setRowCount(len(rows))
        for i, r in enumerate(rows):
            for j, text in enumerate((r.title, r.subject, r.state, r.error or r.detail)):
                item = QTableWidgetItem(text)
                if j == 2:
                    item.setForeground(pg.mkColor(STATE_COLOURS.get(r.state, "#cccccc")))
                self.steps.setItem(i, j, item)
        self.steps.resizeColumnsToContents()
        self.step_rows = rows

    def selected_take(self) -> str | None:
        item = self.tree.currentItem()
        while item is not None:
            data = item.data(0, Qt.ItemDataRole.UserRole)
            if data and data[0] == "recording" and any(t.name == data[1] for t in self.session.manifest.takes):
                return data[1]
            item = item.parent()
        return None

    def _selected(self) -> None:
        item = self.tree.currentItem()
        data = item.data(0, Qt.ItemDataRole.UserRole) if item is not None else None
        if data and data[0] == "video":
            _, rec, cam, rel, frames, fps = data
            self.viewer.open(self.session.path(rel), frames, fps, f"{rec} · {cam}")

    def select_video(self, recording: str, camera: str) -> None:
        """Show ``camera``'s video of ``recording`` in the viewer (scripts and tests)."""
        for i in range(self.tree.topLevelItemCount()):
            top = self.tree.topLevelItem(i)
            for j in range(top.childCount()):
                rec = top.child(j)
                if rec.data(0, Qt.ItemDataRole.UserRole)[1] != recording:
                    continue
                for k in range(rec.childCount()):
                    if rec.child(k).text(0) == camera:
                        self.tree.setCurrentItem(rec.child(k))
                        return
        raise KeyError(f"no video of {camera} in {recording}")

    def open_pair_maps(self, pair: int | None = None, take: str | None = None) -> None:
        """The selected take's frame of a pair → the inspector (pair model from its calibrations)."""
        if self.session is None:
            return
        pair = pair if pair is not None else self.pair_box.currentData()
        take = take or self.selected_take() or next((t.name for t in self.session.manifest.takes if t.videos), None)
        if take is None:
            self.window.show_error("Session browser", "no take with footage to show")
            return
        inspector = self.window.panels.get("inspector")
        if inspector is None:
            return
        self.window.show_panel("inspector")
        frame = self.viewer.index if self.viewer.path and take in self.viewer.title and self.viewer.profile is not None \
            and float(self.viewer.profile.mean()) > 8 else None
        inspector.open_pair_frame(self.session.root, int(pair), take, frame)

    def shutdown(self) -> None:
        self.viewer.shutdown()
