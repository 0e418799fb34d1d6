"""What the virtual cameras film: the performing face, a colour chart, the moving board.

A scene renders one camera's global-shutter image of one flash instant, ``render(cam, t)``,
supersampled and blurred like a real lens (:func:`studio.synth.render.finish_flash`). Work
shared by all cameras at one instant (the deformed mesh, the colour texture of that instant's
hemoglobin) is done once per instant by :meth:`prepare`.
"""

from __future__ import annotations

import numpy as np

from studio.synth.board import BoardMotion, board_texture
from studio.synth.cameras import FACE_CENTRE, RigLayout, VirtualCamera
from studio.core.charts import BLACK_CARD_REFLECTANCE, Chart
from studio.synth.expressions import TakeMotion
from studio.synth.planar import PlanarTarget, rotation_xyz
from studio.synth.render import FlashImage, SubjectRenderer, finish_flash

__all__ = ["FaceScene", "ChartScene", "BoardScene", "chart_texture"]


class FaceScene:
    """The subject performing one take."""

    def __init__(self, renderer: SubjectRenderer, motion: TakeMotion, supersample: int = 2,
                 blur_sigma: float = 0.5):
        self.renderer = renderer
        self.motion = motion
        self.ss = int(supersample)
        self.blur = float(blur_sigma)
        self._t: float | None = None
        self._cams = [c.scaled(self.ss) for c in renderer.rig.cameras]
        self._blood_key: tuple[float, float] | None = None

    def prepare(self, t: float) -> None:
        if self._t == t:
            return
        m = self.motion
        self.vertices = m.vertices(t)
        self.normals = self.renderer.mesh.normals(self.vertices)
        self.cavity = self.renderer.cavity(self.vertices)
        key = (float(m.geometry_weight(t)), float(m.emotion_weight(t)))
        if key != self._blood_key:  # the blood is still (neutral, or the held apex): reuse
            self.hemoglobin = m.hemoglobin(self.renderer.maps.hemoglobin, t)
            self.textures = None  # release the previous textures before making the next
            self.textures = self.renderer.camera_textures(self.hemoglobin, self._cams)
            self._blood_key = key
        self._t = t

    def render(self, cam: VirtualCamera, t: float, want_aux: bool = False) -> FlashImage:
        self.prepare(t)
        img = self.renderer.render(cam.scaled(self.ss), self.vertices, self.normals, self.textures[cam.id],
                                   self.cavity, want_aux=want_aux)
        return finish_flash(img, self.ss, self.blur)


def chart_texture(chart: Chart, cam: VirtualCamera, illuminant: np.ndarray, px_per_mm: float = 2.0) -> np.ndarray:
    """(h, w, 3) white-balanced reflectance of ``chart`` as camera ``cam`` sees it.

    Each patch's value is Σλ R·S_c·L / Σλ S_c·L (the pixel convention), the card is black.
    """
    weights = cam.response * illuminant[:, None]
    colours = chart.spectra @ (weights / weights.sum(axis=0, keepdims=True))  # (P, 3)
    labels = chart.label_image(px_per_mm)
    tex = np.full(labels.shape + (3,), BLACK_CARD_REFLECTANCE, np.float32)
    inside = labels >= 0
    tex[inside] = colours[labels[inside]]
    return tex


class ChartScene:
    """A chart held still at the face's place, turned slightly toward the cameras' centre."""

    def __init__(self, chart: Chart, rig: RigLayout, illuminant: np.ndarray, supersample: int = 2,
                 blur_sigma: float = 0.5):
        self.chart = chart
        self.rig = rig
        self.target = PlanarTarget(chart.width_mm, chart.height_mm, grid=32)
        self.pose = (rotation_xyz(-2.0, 0.0, 1.5), FACE_CENTRE + np.array([0.0, -20.0, 10.0]))
        self.textures = {c.id: chart_texture(chart, c, illuminant) for c in rig.cameras}
        self.ss, self.blur = int(supersample), float(blur_sigma)
        self._cache: dict[str, FlashImage] = {}

    def prepare(self, t: float) -> None:
        pass

    def render(self, cam: VirtualCamera, t: float, want_aux: bool = False) -> FlashImage:
        if cam.id not in self._cache:  # a still scene: the same image at every flash
            img = self.target.render(cam.scaled(self.ss), self.pose, self.textures[cam.id], self.rig.lights)
            self._cache[cam.id] = finish_flash(img, self.ss, self.blur)
        return self._cache[cam.id]


class BoardScene:
    """The ChArUco board swept through one pair's working volume."""

    def __init__(self, motion: BoardMotion, rig: RigLayout, supersample: int = 2, blur_sigma: float = 0.5):
        self.motion = motion
        self.rig = rig
        self.texture = board_texture(motion.spec)
        self.ss, self.blur = int(supersample), float(blur_sigma)

    def prepare(self, t: float) -> None:
        pass

    def render(self, cam: VirtualCamera, t: float, want_aux: bool = False) -> FlashImage:
        img = self.motion.target.render(cam.scaled(self.ss), self.motion.pose(t), self.texture, self.rig.lights)
        return finish_flash(img, self.ss, self.blur)
