"""The stereo/mesh viewer panel: a session's reconstructed flashes in 3-D.

Binds :class:`studio.app.viewer.ViewerModel` (which flash, colour modes, presets, picking) to a
:class:`~studio.gui.viewer.scene.SceneView` (pyvistaqt), a :class:`~studio.gui.viewer.timeline.Timeline`
and a few controls. Reading the session and preparing each flash (PLY, display mesh, colours,
error to truth) run in the engine; one flash is prepared at a time and the latest one asked for
wins, so scrubbing or playback never queues work. A session is read only while the panel is on
screen, and the 3-D view (an OpenGL context and its shaders: ≈ 1.5–2 s of GUI thread once, the
viewer's one-time start) is made when the first flash is to be drawn: a hidden viewer, or one
showing a session without reconstructions, costs the other panels nothing.

On a virtual session (a ``studio synth`` folder: the truth beside the session) the panel gives the
model :class:`studio.reconstruct.evaluate.TruthErrors`, which adds the "error to truth" mode.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QFont, QGuiApplication, QKeySequence, QShortcut
from PySide6.QtWidgets import (QCheckBox, QComboBox, QFileDialog, QHBoxLayout, QLabel, QPushButton, QVBoxLayout,
                               QWidget)

from studio.app.viewer import MODES, FlashScene, ViewerModel
from studio.gui.viewer.timeline import Timeline


def _read_session(ctx, path):
    """Engine job: the session, its flash meshes and cameras, and the truth (virtual sessions)."""
    from studio.app.studio import StudioModel
    from studio.reconstruct.evaluate import truth_errors_for

    session = StudioModel.load(path)
    flashes, cams, problems = ViewerModel.read_session(session)
    truth = None
    if cams:
        try:
            truth = truth_errors_for(session.root, cams)
        except (OSError, ValueError) as exc:
            problems.append(f"ground truth beside the session not usable: {exc}")
    return session, flashes, cams, problems, truth


class ViewerPanel(QWidget):
    """The viewer. Scriptable: :meth:`open_session`, :meth:`show_flash`, :meth:`set_mode`,
    :meth:`apply_preset`, :meth:`pick_point`, :meth:`save_view`; ``scene_shown(take, flash)``
    when a flash is on screen, ``session_shown`` when a session's takes are listed,
    ``pick_shown(PickInfo|None)``, ``view_saved(path)``, ``step_failed(message)``."""

    session_shown = Signal()
    scene_shown = Signal(str, int)
    pick_shown = Signal(object)
    view_saved = Signal(str)
    step_failed = Signal(str)

    def __init__(self, window):
        super().__init__()
        self.window = window
        self.model = ViewerModel()
        self.scene_view = None
        self.scene: FlashScene | None = None
        self._session_path: Path | None = None
        self._loaded_path: Path | None = None
        self._visible = False
        self._loading: tuple[str, int] | None = None
        self._wanted: tuple[str, int] | None = None
        self._first_draw = True
        self._making_view = False
        self._build()
        self.model.takes_changed.connect(self._takes_changed)
        self.model.mode_changed.connect(self._mode_changed)
        studio = getattr(window, "studio", None)
        if studio is not None:   # the manifest changed (a reconstruction recorded): new flashes
            studio.session_changed.connect(self._session_changed)

    # -- layout --------------------------------------------------------------------------------
    def _build(self) -> None:
        self.take_box = QComboBox()
        self.take_box.setToolTip("Take (those with reconstructed flashes)")
        self.take_box.currentTextChanged.connect(self._take_chosen)
        self.mode_box = QComboBox()
        self.mode_box.setToolTip("Colour by")
        self.mode_box.currentIndexChanged.connect(self._mode_chosen)
        self.preset_box = QComboBox()
        self.preset_box.setToolTip("Camera presets: front, or each pair's view")
        self.preset_box.activated.connect(lambda _i: self.apply_preset(self.preset_box.currentText()))
        self.save_button = QPushButton("Save view…")
        self.save_button.setToolTip("Save the 3-D view as a PNG image (Ctrl+Shift+S)")
        self.save_button.clicked.connect(self._save_dialog)
        top = QHBoxLayout()
        for label, w in (("Take", self.take_box), ("Colour", self.mode_box), ("View", self.preset_box)):
            top.addWidget(QLabel(label))
            top.addWidget(w)
        top.addStretch(1)
        top.addWidget(self.save_button)
        self.show_boxes: dict = {}
        shows = QHBoxLayout()
        shows.addWidget(QLabel("Show"))
        for key, text, on in (("mesh", "Mesh", True), (1, "Cloud 1", False), (2, "Cloud 2", False),
                              (3, "Cloud 3", False), (4, "Cloud 4", False), ("cameras", "Cameras", True)):
            box = QCheckBox(text)
            box.setChecked(on)
            box.toggled.connect(lambda v, k=key: self._toggle(k, v))
            self.show_boxes[key] = box
            shows.addWidget(box)
        shows.addStretch(1)
        self.view_area = QVBoxLayout()
        self.placeholder = QLabel("Open a session with reconstructed flashes (studio reconstruct SESSION).")
        self.placeholder.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.placeholder.setMinimumSize(480, 320)
        self.view_area.addWidget(self.placeholder, 1)
        self.timeline = Timeline(self)
        self.timeline.flash_requested.connect(lambda f: self.show_flash(self.model.take, f))
        self.info = QLabel("")
        self.info.setFont(QFont("monospace", 9))
        self.info.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        self.info.setWordWrap(True)
        # fixed heights: a label growing would resize the OpenGL view, and a resized view
        # reallocates its framebuffers and redraws (≈ 150 ms of GUI thread in software OpenGL)
        self.info.setFixedHeight(self.info.fontMetrics().lineSpacing() * 6 + 4)
        self.status = QLabel("")
        self.status.setWordWrap(True)
        self.status.setFixedHeight(self.status.fontMetrics().lineSpacing() * 2 + 4)
        lay = QVBoxLayout(self)
        lay.addLayout(top)
        lay.addLayout(shows)
        lay.addLayout(self.view_area, 1)
        lay.addWidget(self.timeline)
        lay.addWidget(self.info)
        lay.addWidget(self.status)
        QShortcut(QKeySequence("Ctrl+Shift+S"), self, self._save_dialog)
        QShortcut(QKeySequence(Qt.Key.Key_Space), self, lambda: self.timeline.play_button.toggle())
        self._fill_modes()

    def _fill_modes(self) -> None:
        current = self.model.mode
        self.mode_box.blockSignals(True)
        self.mode_box.clear()
        for m in self.model.available_modes():
            self.mode_box.addItem(m.label, m.key)
        self.mode_box.setCurrentIndex(max(self.mode_box.findData(current), 0))
        self.mode_box.blockSignals(False)

    # -- the 3-D view (made when first on screen) -------------------------------------------------
    def panel_visible(self, on: bool) -> None:
        self._visible = on
        if on:
            if self._session_path is not None and self._session_path != self._loaded_path:
                self._load_session(self._session_path)

    def _ensure_view(self) -> bool:
        if self.scene_view is not None:
            return True
        if self._making_view:   # making the GL widget re-shows the dock: Qt calls back in here
            return False
        if QGuiApplication.platformName() in ("offscreen", "minimal"):
            self.placeholder.setText("The 3-D view needs OpenGL on a display (Qt runs on the "
                                     f"'{QGuiApplication.platformName()}' platform).")
            return False
        from studio.gui.viewer.scene import SceneView

        self._making_view = True
        try:
            view = SceneView(self)
        finally:
            self._making_view = False
        self.scene_view = view
        self.scene_view.picked.connect(lambda x, y, z: self.pick_point(np.array([x, y, z])))
        # what rendering costs here sets the display budget of the flashes prepared next
        self.scene_view.rendered.connect(lambda cpu: self.model.budget.rendered(
            cpu, len(self.scene.display.faces) if self.scene is not None and
            self.show_boxes["mesh"].isChecked() else 0))
        self.view_area.replaceWidget(self.placeholder, self.scene_view)
        self.placeholder.hide()
        self.view_area.setStretch(0, 1)
        return True

    # -- sessions ----------------------------------------------------------------------------------
    def open_session(self, path) -> None:
        """Show a session's reconstructed takes (read when the panel is on screen)."""
        self._session_path = Path(path)
        if self._visible:
            self._load_session(self._session_path)

    def _load_session(self, path: Path) -> None:
        self._loaded_path = path
        self.status.setText(f"reading {path.name}…")
        bridge = self.window.engine_bridge.create(_read_session, path, name=f"viewer: read {path.name}")
        bridge.finished.connect(self._session_read)
        bridge.failed.connect(lambda msg, _tb: self._failed(f"cannot read the session: {msg.splitlines()[0]}"))
        self.window.engine_bridge.start(bridge)

    def _session_changed(self, session) -> None:
        """Re-read when the open session's reconstructed flashes differ from those shown."""
        if session is None or self.model.session is None or Path(session.root) != Path(self.model.session.root):
            return
        if not self.model.shows(session.manifest):
            self._loaded_path = None
            if self._visible:
                self._load_session(Path(session.root))

    def _session_read(self, out) -> None:
        session, flashes, cams, problems, truth = out
        self.model.truth = truth
        self.scene = None
        self._first_draw = True
        self.model.set_session(session, flashes, cams, problems)
        note = [f"{len(cams)} calibrated cameras"] + problems
        if truth is not None:
            note.append(f"virtual session: error to truth available (frames aligned to {truth.alignment_rms_mm:.2f} mm)")
        if not flashes:
            note.insert(0, "no reconstructed flashes yet: run studio reconstruct " + str(session.root))
        self.status.setText("; ".join(note))
        self.session_shown.emit()

    def _takes_changed(self, takes: list) -> None:
        self._fill_modes()
        self.take_box.blockSignals(True)
        self.take_box.clear()
        self.take_box.addItems(takes)
        self.take_box.blockSignals(False)
        self.preset_box.clear()
        self.preset_box.addItems(list(self.model.presets()))
        self.preset_box.setCurrentIndex(max(self.preset_box.findText("front"), 0))
        if takes:
            self._take_chosen(takes[0])
        else:
            self.timeline.set_flashes([])

    def _take_chosen(self, take: str) -> None:
        if not take or take not in self.model.takes():
            return
        self.model.take = take
        flashes = self.model.flashes(take)
        self.timeline.set_flashes(flashes, flashes[0] if flashes else None)
        if flashes:
            self.show_flash(take, flashes[0])

    # -- flashes -----------------------------------------------------------------------------------
    def show_flash(self, take: str, flash: int) -> None:
        """Show a flash: at once if prepared, else once the engine has prepared it (the latest
        asked wins)."""
        scene = self.model.cached(take, flash)
        if scene is not None:
            self._draw(scene)
            return
        self._wanted = (take, flash)
        if self._loading is None:
            self._start_loading()

    def _start_loading(self, prefetch: tuple[str, int] | None = None) -> None:
        key = self._wanted or prefetch
        if key is None:
            return
        ahead = self._wanted is None          # a prefetch: prepared, not drawn
        self._wanted = None
        self._loading = key
        take, flash = key
        bridge = self.window.engine_bridge.create(self.model.prepare, take, flash,
                                                  name=f"viewer: {take} flash {flash}")
        bridge.finished.connect(lambda scene, k=key, pre=ahead: self._prepared(k, scene, pre))
        bridge.failed.connect(lambda msg, _tb, k=key: self._prepare_failed(k, msg))
        self.window.engine_bridge.start(bridge)

    def _prepared(self, key, scene: FlashScene, prefetched: bool) -> None:
        self._loading = None
        if self._wanted is not None:              # the user moved on meanwhile
            if self._wanted == key:
                self._wanted = None
                self._draw(scene)
            self._start_loading()
            return
        if not prefetched:
            self._draw(scene)

    def _prepare_failed(self, key, message: str) -> None:
        self._loading = None
        self._failed(f"{key[0]} flash {key[1]}: {message.splitlines()[0]}")
        self.timeline.ready()
        self._start_loading()

    def _draw(self, scene: FlashScene) -> None:
        if not self._ensure_view():
            return
        view = self.scene_view
        if self._first_draw:
            frustums = self.model.frustums()
            view.set_cameras(frustums, {c: self.model.cameras[c].filtered for c in frustums})
        self.scene = scene
        key, m, clim = self._mode_args(scene)
        visible = {"mesh": self.show_boxes["mesh"].isChecked()}
        visible.update({k: self.show_boxes[k].isChecked() for k in (1, 2, 3, 4)})
        view.show_flash(scene.polys, key, m.kind, m.cmap, clim or (0, 1), self._bar_title(m), visible)
        view.set_visible("cameras", self.show_boxes["cameras"].isChecked()
                         and not self.preset_box.currentText().startswith("pair"))
        if self._first_draw:
            self._first_draw = False
            presets = self.model.presets(scene)
            if "front" in presets:
                self.apply_preset("front")
            else:
                view.plotter.reset_camera()
        view.render()
        self.timeline.set_current(scene.flash)
        self.timeline.ready()
        d = scene.display
        shown = f"{len(d.faces):,} of {d.full_triangles:,} triangles shown" if d.reduced else f"{len(d.faces):,} triangles"
        self.status.setText(f"{scene.take} flash {scene.flash}: {shown}, {sum(len(p) for p, _ in scene.clouds.values()):,} "
                            f"cloud points shown; prepared in {scene.seconds:.2f} s")
        self.scene_shown.emit(scene.take, scene.flash)
        if self.timeline.playing() and self._loading is None:   # prepare the next one meanwhile
            nxt = self.model.step(1)
            if nxt is not None and self.model.cached(scene.take, nxt) is None:
                self._start_loading(prefetch=(scene.take, nxt))

    def _mode_args(self, scene: FlashScene):
        vals, m, clim = self.model.values(scene)
        if vals is None:   # a mode this flash lacks (error to truth beyond the truth's flashes)
            m = MODES["confidence"]
            clim = (0.0, 1.0)
        return m.key, m, clim

    @staticmethod
    def _bar_title(m) -> str:
        return f"{m.label} ({m.unit})" if m.unit else m.label

    # -- colour, visibility, presets ------------------------------------------------------------------
    def set_mode(self, key: str) -> None:
        self.model.set_mode(key)

    def _mode_chosen(self, index: int) -> None:
        key = self.mode_box.itemData(index)
        if key and key != self.model.mode:
            self.model.set_mode(key)

    def _mode_changed(self, key: str) -> None:
        i = self.mode_box.findData(key)
        if i >= 0 and i != self.mode_box.currentIndex():
            self.mode_box.blockSignals(True)
            self.mode_box.setCurrentIndex(i)
            self.mode_box.blockSignals(False)
        if self.scene is not None and self.scene_view is not None:
            k, m, clim = self._mode_args(self.scene)
            self.scene_view.set_colours(k, m.kind, m.cmap, clim or (0, 1), self._bar_title(m))
            self.scene_view.render()

    def _toggle(self, key, on: bool) -> None:
        if self.scene_view is not None:
            self.scene_view.set_visible(key, on)

    def apply_preset(self, name: str) -> None:
        """Look from a preset: ``front`` or ``pair k``."""
        view = self.model.presets(self.scene).get(name)
        if view is None or self.scene_view is None:
            return
        # from between a pair's cameras their own pyramids would cross the view: hidden there
        self.scene_view.set_visible("cameras", self.show_boxes["cameras"].isChecked() and not name.startswith("pair"))
        self.scene_view.set_view(view.position, view.focal_point, view.up, view.view_angle)
        i = self.preset_box.findText(name)
        if i >= 0:
            self.preset_box.setCurrentIndex(i)

    # -- picking -------------------------------------------------------------------------------------
    def pick_point(self, point: np.ndarray):
        """Show what is at a rig point (a click's z-buffer point): six values, cameras, error."""
        if self.scene is None:
            return None
        info = self.model.pick(self.scene, point)
        if info is None:
            self.info.setText("nothing of the mesh there")
            if self.scene_view is not None:
                self.scene_view.mark(None)
        else:
            self.info.setText("\n".join(info.lines()))
            if self.scene_view is not None:
                self.scene_view.mark(info.position, radius=max(self.scene.support_mm, 0.5))
        self.pick_shown.emit(info)
        return info

    # -- saving the view ----------------------------------------------------------------------------------
    def _save_dialog(self) -> None:
        if self.scene_view is None:
            return
        path, _ = QFileDialog.getSaveFileName(self, "Save view", "view.png", "PNG image (*.png)")
        if path:
            self.save_view(path)

    def save_view(self, path) -> None:
        """Save the 3-D view as a PNG: pixels read on the GUI thread (OpenGL), encoded and written
        in the engine (``view_saved(path)``)."""
        image = self.scene_view.grab_image()
        bridge = self.window.engine_bridge.create(ViewerModel.save_image, image, str(path), name="save the view")
        bridge.finished.connect(lambda p: (self.status.setText(f"view saved: {p}"), self.view_saved.emit(str(p))))
        bridge.failed.connect(lambda msg, _tb: self._failed(f"view not saved: {msg.splitlines()[0]}"))
        self.window.engine_bridge.start(bridge)

    # -- errors and closing ----------------------------------------------------------------------------------
    def _failed(self, message: str) -> None:
        self.status.setText(message)
        self.step_failed.emit(message)

    def shutdown(self) -> None:
        self.timeline.stop()
        if self.scene_view is not None:
            self.scene_view.close()
