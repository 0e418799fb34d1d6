"""The viewer's 3-D view: a pyvistaqt ``QtInteractor`` showing the rig's cameras, a flash's mesh
and its pairs' clouds, coloured by the model's modes (:mod:`studio.app.viewer`).

Everything here runs on the GUI thread and only hands finished data to VTK: the PolyData of a
flash (every colour mode's array in it) was made on an engine worker; switching flash swaps the
mappers' inputs, switching mode selects another array — no actor is rebuilt, so VTK compiles its
shaders once. The interactor renders on demand (``auto_update=False``), never on a timer.

Renders are coalesced: every change asks for one (:meth:`SceneView.render`), and the view is
drawn once at the next turn of the event loop — a flash shown with its colours, its bar and a
preset is one render, not four (each is ≈ 15–30 ms of GUI-thread time in software OpenGL).
Lookup tables are made once, with the view, and so are the OpenGL shaders: software OpenGL
(llvmpipe) compiles each shader variant — RGB or mapped colours, triangles or points, the bar —
on the GUI thread the first time it is drawn (50–100 ms each), so the view draws a small stand-in
of each kind once when it is made (:meth:`SceneView._warm_shaders`), inside its one-time start.

Picking: a click (press and release within 4 px, seen by an event filter on the widget, before
VTK's camera style) asks VTK's z-buffer picker for the rig point under the cursor (one depth
read, whatever the mesh size); the model finds the vertex.
"""

from __future__ import annotations

import time

import numpy as np
from PySide6.QtCore import QEvent, QObject, Qt, QTimer, Signal
from PySide6.QtWidgets import QVBoxLayout, QWidget

#: colours of the drawing (RGB 0–1): clear cameras, filtered cameras, the picked vertex
CLEAR_CAMERA = (0.85, 0.88, 0.95)
FILTERED_CAMERA = (1.0, 0.62, 0.15)
PICK = (1.0, 0.1, 0.6)
BACKGROUND = "#202225"
#: the least time between two renders (ms): the GUI thread's other work runs in between
FRAME_GAP_MS = 30


class SceneView(QWidget):
    """The 3-D view. ``picked(x, y, z)`` when a click hits something (rig mm)."""

    picked = Signal(float, float, float)
    rendered = Signal(float)          # a render's GUI-thread CPU seconds

    def __init__(self, parent=None):
        super().__init__(parent)
        import pyvista as pv
        from pyvistaqt import QtInteractor

        self._pv = pv
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        self.plotter = QtInteractor(self, multi_samples=0, auto_update=False)
        self.plotter.set_background(BACKGROUND)
        layout.addWidget(self.plotter)   # a QOpenGLWidget itself
        self.actors: dict = {}
        self._data: dict = {}            # actor name → the PolyData it shows (its arrays)
        self._render_pending = False
        self._last_frame = 0.0
        self.last_render_cpu_s = 0.0
        self._tables = {"pair": _pair_table(pv)}     # colour maps, made once (the first costs ≈ 0.7 s)
        for cmap in ("viridis", "coolwarm", "RdBu_r"):
            self._tables[cmap] = _scalar_table(pv, cmap, (0.0, 1.0))
        self._bar_title: str | None = None
        self._press = None
        self._warm_shaders()
        self._clicks = _ClickFilter(self)
        self.plotter.installEventFilter(self._clicks)

    def _warm_shaders(self) -> None:
        """Draw a stand-in of every kind of actor the view uses, in every colour state, once."""
        pv = self._pv
        blob = pv.Sphere(radius=1.0, theta_resolution=8, phi_resolution=8)
        blob.point_data["Normals"] = np.asarray(blob.point_normals, np.float32)
        blob.point_data.active_normals_name = "Normals"
        blob.point_data["clear"] = np.full((blob.n_points, 3), 128, np.uint8)
        blob.point_data["confidence"] = np.linspace(0, 1, blob.n_points).astype(np.float32)
        blob.point_data["pair"] = np.ones(blob.n_points, np.float32)
        dots = pv.PolyData(np.asarray(blob.points))
        for key in ("clear", "confidence", "pair"):
            dots.point_data[key] = blob.point_data[key]
        self.show_flash({"mesh": blob, 1: dots}, "clear", "rgb", "", (0, 1), "", {"mesh": True, 1: True})
        self.plotter.reset_camera()
        self.render_now()
        for key, kind, cmap in (("confidence", "scalar", "viridis"), ("pair", "category", "")):
            self.set_colours(key, kind, cmap, (0, 1), key)
            self.render_now()
        self.set_colours("clear", "rgb", "", (0, 1), "")
        for name in ("mesh", "cloud 1"):
            self.actors[name].SetVisibility(False)

    # -- cameras --------------------------------------------------------------------------------
    def set_cameras(self, frustums: dict[str, np.ndarray], filtered: dict[str, bool]) -> None:
        """Draw each camera's viewing pyramid (centre + 4 corners, rig mm) and its id."""
        pv = self._pv
        for name in [n for n in self.actors if n.startswith("camera")]:
            self.plotter.remove_actor(self.actors.pop(name), render=False)
        if not frustums:
            return
        for group, colour in (("clear", CLEAR_CAMERA), ("filtered", FILTERED_CAMERA)):
            pts, lines = [], []
            for cid, f in frustums.items():
                if filtered.get(cid, False) != (group == "filtered"):
                    continue
                base = len(pts) * 5
                pts.append(f)
                for a, b in ((0, 1), (0, 2), (0, 3), (0, 4), (1, 2), (2, 3), (3, 4), (4, 1)):
                    lines.append((2, base + a, base + b))
            if not pts:
                continue
            poly = pv.PolyData(np.vstack(pts), lines=np.asarray(lines).ravel())
            self.actors[f"camera-{group}"] = self.plotter.add_mesh(poly, color=colour, line_width=2,
                                                                   name=f"camera-{group}", render=False,
                                                                   pickable=False, reset_camera=False)
        ids = list(frustums)
        self.actors["camera-labels"] = self.plotter.add_point_labels(
            np.array([frustums[c][0] for c in ids]), ids, font_size=11, text_color="white", shape=None,
            show_points=False, name="camera-labels", render=False, always_visible=True)

    # -- a flash ----------------------------------------------------------------------------------
    def show_flash(self, polys: dict, key: str, mode_kind: str, cmap: str, clim, title: str,
                   visible: dict[str, bool]) -> None:
        """Show a prepared flash (``polys``: "mesh" and pair → cloud PolyData with every mode's
        array) coloured by array ``key``; ``visible`` "mesh" / pair number → shown."""
        for name in [n for n in self.actors if n.startswith(("mesh", "cloud"))]:
            if name == "mesh" and "mesh" not in polys or name.startswith("cloud") and int(name[6:]) not in polys:
                self.actors[name].SetVisibility(False)
        for part, poly in polys.items():
            name = "mesh" if part == "mesh" else f"cloud {part}"
            actor = self.actors.get(name)
            if actor is None:
                style = {} if part == "mesh" else {"style": "points", "point_size": 3}
                actor = self.actors[name] = self.plotter.add_mesh(
                    poly, name=name, render=False, reset_camera=False, smooth_shading=part == "mesh",
                    scalars=key if key in poly.point_data else None, show_scalar_bar=False, **style)
                if part == "mesh":
                    actor.prop.specular = 0.15
            else:
                actor.mapper.SetInputData(poly)
            self._data[name] = poly
            actor.SetVisibility(bool(visible.get(part, False)))
        self.set_colours(key, mode_kind, cmap, clim, title)

    def set_colours(self, key: str, mode_kind: str, cmap: str, clim, title: str) -> None:
        """Colour every flash actor by array ``key`` (clouds lacking it by their pair)."""
        lut = None
        if mode_kind == "category":
            lut = self._tables["pair"]
        elif mode_kind != "rgb":
            lut = self._tables.get(cmap) or self._tables.setdefault(cmap, _scalar_table(self._pv, cmap, clim))
            lut.scalar_range = (float(clim[0]), float(clim[1]))
        for name, actor in self.actors.items():
            if not name.startswith(("mesh", "cloud")):
                continue
            m = actor.mapper
            data = self._data.get(name)
            arr = key if data is not None and key in data.point_data else "pair"
            m.SetScalarModeToUsePointFieldData()
            m.SelectColorArray(arr)
            m.ScalarVisibilityOn()
            if mode_kind == "rgb" and arr == key:
                m.SetColorModeToDirectScalars()
            else:
                use = lut if arr == key else self._tables["pair"]
                m.SetColorModeToMapScalars()
                m.SetLookupTable(use)
                m.SetUseLookupTableScalarRange(True)
        # one colour bar per mode, made once and shown or hidden (a new bar's text is rasterised
        # by FreeType on the GUI thread; its labels follow the shared lookup table's range)
        bars = self.plotter.scalar_bars
        for t in list(bars.keys()):
            bars[t].SetVisibility(t == title and lut is not None)
        self._bar_title = None
        mesh = self.actors.get("mesh")
        if lut is not None and mesh is not None:
            if title not in bars.keys():
                self.plotter.add_scalar_bar(title, mapper=mesh.mapper, n_labels=0 if mode_kind == "category" else 5,
                                            fmt="%.2f", color="white",
                                            vertical=True, position_x=0.86, position_y=0.2, height=0.6, width=0.05,
                                            title_font_size=13, label_font_size=12, render=False)
            self._bar_title = title

    def set_visible(self, part, on: bool) -> None:
        name = "mesh" if part == "mesh" else (f"cloud {part}" if isinstance(part, int) else f"camera-{part}")
        names = ["camera-clear", "camera-filtered", "camera-labels"] if part == "cameras" else [name]
        for n in names:
            if n in self.actors:
                self.actors[n].SetVisibility(on)
        self.render()

    def mark(self, point: np.ndarray | None, radius: float = 1.5) -> None:
        """A small sphere on the picked vertex (None: remove it)."""
        if "pick" in self.actors:
            self.plotter.remove_actor(self.actors.pop("pick"), render=False)
        if point is not None:
            s = self._pv.Sphere(radius=radius, center=tuple(float(x) for x in point), theta_resolution=12,
                                phi_resolution=12)
            self.actors["pick"] = self.plotter.add_mesh(s, color=PICK, name="pick", render=False, pickable=False,
                                                        reset_camera=False)
        self.render()

    # -- view -------------------------------------------------------------------------------------
    def set_view(self, position, focal_point, up, view_angle: float) -> None:
        cam = self.plotter.camera
        cam.position = tuple(float(x) for x in position)
        cam.focal_point = tuple(float(x) for x in focal_point)
        cam.up = tuple(float(x) for x in up)
        cam.view_angle = float(view_angle)
        self.plotter.renderer.ResetCameraClippingRange()
        self.render()

    def render(self) -> None:
        """Ask for a render: drawn once, at the next turn of the event loop but at least
        :data:`FRAME_GAP_MS` after the previous one ended (two renders back to back would hold
        the GUI thread for both; input and timers run between frames)."""
        if not self._render_pending:
            self._render_pending = True
            wait = FRAME_GAP_MS - (time.perf_counter() - self._last_frame) * 1000.0
            QTimer.singleShot(max(int(wait), 0), self, self.render_now)

    def render_now(self) -> None:
        self._render_pending = False
        # near and far planes around what is visible now (an actor shown after the view was set
        # would otherwise be clipped)
        self.plotter.renderer.ResetCameraClippingRange()
        cpu = time.thread_time()
        self.plotter.render()
        self.last_render_cpu_s = time.thread_time() - cpu
        self._last_frame = time.perf_counter()
        self.rendered.emit(self.last_render_cpu_s)

    def grab_image(self) -> np.ndarray:
        """The view as (H, W, 3) uint8 RGB, read back from OpenGL's front buffer (what is on
        screen: no extra render; the GUI thread must do it, the PNG is encoded on a worker)."""
        import vtk
        from vtk.util.numpy_support import vtk_to_numpy

        if self._render_pending:
            self.render_now()
        rw = self.plotter.ren_win
        w, h = rw.GetSize()
        arr = vtk.vtkUnsignedCharArray()
        rw.GetPixelData(0, 0, w - 1, h - 1, 1, arr, 0)
        return vtk_to_numpy(arr).reshape(h, w, -1)[::-1, :, :3].copy()

    def display_point(self, point) -> tuple[float, float]:
        """Where a rig point is drawn, in VTK display coordinates (origin bottom-left)."""
        ren = self.plotter.renderer
        ren.SetWorldPoint(float(point[0]), float(point[1]), float(point[2]), 1.0)
        ren.WorldToDisplay()
        x, y, _ = ren.GetDisplayPoint()
        return x, y

    def pick_display(self, x: float, y: float) -> np.ndarray | None:
        """The rig point drawn at display (x, y) from the z-buffer; None on the background."""
        import vtk

        if self._render_pending:
            self.render_now()
        ren = self.plotter.renderer
        picker = vtk.vtkWorldPointPicker()
        picker.Pick(x, y, 0.0, ren)
        # the background reads the far plane: nothing was hit there
        z = self.plotter.ren_win.GetZbufferDataAtPoint(int(x), int(y))
        if z >= 0.999999:
            return None
        return np.array(picker.GetPickPosition())

    def clicked(self, x: float, y: float) -> None:
        """A click at widget pixel (x, y) (origin top-left): pick there."""
        ratio = self.plotter.devicePixelRatioF()
        p = self.pick_display(x * ratio, (self.plotter.height() - 1 - y) * ratio)
        if p is not None:
            self.picked.emit(float(p[0]), float(p[1]), float(p[2]))

    def close(self) -> None:
        self.plotter.close()


#: the pairs' colours (Set1's first four, Brewer: distinct for colour-blind viewers too)
PAIR_COLOURS = {1: (0.894, 0.102, 0.110), 2: (0.216, 0.494, 0.722), 3: (0.302, 0.686, 0.290),
                4: (0.596, 0.306, 0.639)}


def _pair_table(pv):
    """A categorical lookup table: pair k → its colour (values 0.5–4.5, one colour per pair),
    annotated "pair k" in the bar."""
    import vtk

    rgba = np.array([[*rgb, 1.0] for _, rgb in sorted(PAIR_COLOURS.items())]) * 255
    lut = pv.LookupTable(values=rgba.astype(np.uint8))
    lut.scalar_range = (0.5, len(PAIR_COLOURS) + 0.5)
    for k in PAIR_COLOURS:
        lut.SetAnnotation(vtk.vtkVariant(float(k)), f"pair {k}")
    return lut


def _scalar_table(pv, cmap: str, clim):
    lut = pv.LookupTable(cmap=cmap, n_values=256)
    lut.scalar_range = (float(clim[0]), float(clim[1]))
    lut.nan_color = (0.45, 0.45, 0.45)   # no value (no true surface near): grey
    return lut


class _ClickFilter(QObject):
    """Tells a click (left press and release within 4 px) from a drag on the 3-D widget; passes
    every event on (VTK still turns the view)."""

    def __init__(self, view: SceneView):
        super().__init__(view)
        self.view = view
        self.press = None

    def eventFilter(self, obj, event) -> bool:  # noqa: N802 (Qt API)
        t = event.type()
        if t == QEvent.Type.MouseButtonPress and event.button() == Qt.MouseButton.LeftButton:
            self.press = event.position()
        elif t == QEvent.Type.MouseButtonRelease and event.button() == Qt.MouseButton.LeftButton and self.press:
            d = event.position() - self.press
            self.press = None
            if abs(d.x()) + abs(d.y()) <= 4:
                pos = event.position()
                QTimer.singleShot(0, self.view, lambda: self.view.clicked(pos.x(), pos.y()))
        return False
