"""The rig in 3-D (pyvista, the mesh viewer's :class:`~studio.gui.viewer.scene.SceneView`): every
calibrated camera's frustum (orange: filtered), every board pose of the calibration, and where the
face sits (the rig-wide board sweep's centre, a sphere). Made when first shown: VTK's start costs
a second of GUI thread."""

from __future__ import annotations

import numpy as np
from PySide6.QtWidgets import QLabel, QVBoxLayout, QWidget


class RigView(QWidget):
    def __init__(self, parent=None):
        super().__init__(parent)
        self.layout_ = QVBoxLayout(self)
        self.layout_.setContentsMargins(0, 0, 0, 0)
        self.caption = QLabel("The rig: camera frustums, board poses (blue), the face's place (pink).")
        self.caption.setWordWrap(True)
        self.caption.setSizePolicy(self.caption.sizePolicy().horizontalPolicy(),
                                   self.caption.sizePolicy().Policy.Maximum)
        self.layout_.addWidget(self.caption)
        self.scene = None
        self.rig = None

    def ensure_scene(self) -> None:
        if self.scene is None:
            from studio.gui.viewer.scene import SceneView

            self.scene = SceneView(self)
            self.layout_.addWidget(self.scene, 1)
            if self.rig is not None:
                self.set_rig(self.rig)

    def set_rig(self, rig: dict) -> None:
        self.rig = rig
        if self.scene is None:
            return
        import pyvista as pv

        s = self.scene
        s.set_cameras(rig["frustums"], rig["filtered"])
        for name in ("boards", "face"):
            if name in s.actors:
                s.plotter.remove_actor(s.actors.pop(name), render=False)
        boards = rig["boards"]
        if len(boards):
            pts = boards.reshape(-1, 3)
            faces = np.hstack([np.full((len(boards), 1), 4), np.arange(len(pts)).reshape(-1, 4)]).ravel()
            s.actors["boards"] = s.plotter.add_mesh(pv.PolyData(pts, faces=faces), color="#5a8cff", opacity=0.35,
                                                    show_edges=True, edge_color="#9ab8ff", name="boards",
                                                    render=False, pickable=False, reset_camera=False)
        if np.all(np.isfinite(rig["face"])):
            s.actors["face"] = s.plotter.add_mesh(pv.Sphere(radius=60.0, center=rig["face"]), color="#ff6fb5",
                                                  opacity=0.6, name="face", render=False, pickable=False,
                                                  reset_camera=False)
        # seen from above and behind the cameras, looking toward the face (rig axes: y down, z forward)
        centres = np.array([f[0] for f in rig["frustums"].values()]) if rig["frustums"] else np.zeros((1, 3))
        face = rig["face"] if np.all(np.isfinite(rig["face"])) else centres.mean(axis=0) + [0, 0, 700]
        focal = 0.5 * (centres.mean(axis=0) + face)
        s.plotter.camera_position = [tuple(focal + np.array([350.0, -900.0, -1100.0])), tuple(focal), (0, -1, 0)]
        s.render()
        n = len(rig["frustums"])
        self.caption.setText(f"The rig: {n} camera frustums (orange: filtered), {len(boards)} board poses (blue), "
                             f"the face's place (pink: the rig-wide sweep's centre, at "
                             f"{np.linalg.norm(rig['face']):.0f} mm from the reference camera). Axes: mm, rig frame.")
