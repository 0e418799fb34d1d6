"""The virtual subject's face layout: its UV parameterisation and where the features sit.

One layout is shared by everything that builds the virtual subject — the spatial skin maps
(:mod:`studio.synth.skin_maps`), the procedural head mesh and the expression patterns — so a
freckle, a lip or a flushed cheek lands on the same spot of the texture and of the geometry.

**UV convention.** The texture covers the front of the head as a cylinder-like chart:

* ``u`` ∈ [0, 1] runs across the face from the subject's right (u = 0, image left when facing
  the subject) to the subject's left (u = 1); ``v`` ∈ [0, 1] runs from below the chin (v = 0) to
  above the hairline (v = 1).
* The chart is isotropic at the reference head radius: one UV unit is :data:`UV_SPAN_MM` (225 mm)
  of skin both across (arc length) and up. Face coordinates in millimetres are
  ``x = (u − 0.5)·225`` (to the subject's left) and ``y = v·225 − 140`` (up, 0 at the eye line).
* A map of ``size`` texels is an array ``a[i, j]`` sampling ``u = (j + 0.5)/size`` and
  ``v = 1 − (i + 0.5)/size``: row 0 is the top of the head, so the array shows the face upright.

Feature positions and sizes are those of an average adult face (anthropometric means, e.g.
Farkas 1994, *Anthropometry of the Head and Face*: interpupillary ≈ 63 mm, nose height ≈ 50 mm,
mouth width ≈ 50 mm, lower face ≈ 70 mm) rounded to the millimetre.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["UV_SPAN_MM", "Y_OFFSET_MM", "FaceLayout", "DEFAULT_LAYOUT", "uv_grid", "uv_to_mm",
           "mm_to_uv", "REGION_NAMES", "smoothstep"]

#: Millimetres of skin per UV unit (both directions at the reference radius).
UV_SPAN_MM = 225.0
#: y (mm, 0 at the eye line) of v = 0.
Y_OFFSET_MM = -140.0

#: Names of the soft region masks :meth:`FaceLayout.regions` returns.
REGION_NAMES = ("face", "forehead", "brows", "eyes", "eyelids", "under_eyes", "nose", "nostrils",
                "cheeks", "lips", "chin", "t_zone", "skin")


def uv_grid(size: int) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) float32 arrays (size, size) at texel centres in the layout's array convention."""
    if int(size) != size or size < 8:
        raise ValueError(f"size must be an integer ≥ 8 texels, got {size!r}")
    c = (np.arange(int(size), dtype=np.float32) + 0.5) / np.float32(size)
    return np.broadcast_to(c[None, :], (size, size)), np.broadcast_to(1.0 - c[:, None], (size, size))


def uv_to_mm(u, v) -> tuple[np.ndarray, np.ndarray]:
    """Face coordinates (x, y) in mm of UV coordinates (x to the subject's left, y up)."""
    return (np.asarray(u) - 0.5) * UV_SPAN_MM, np.asarray(v) * UV_SPAN_MM + Y_OFFSET_MM


def mm_to_uv(x, y) -> tuple[np.ndarray, np.ndarray]:
    """UV coordinates of face coordinates (x, y) in mm; the inverse of :func:`uv_to_mm`."""
    return np.asarray(x) / UV_SPAN_MM + 0.5, (np.asarray(y) - Y_OFFSET_MM) / UV_SPAN_MM


def smoothstep(t):
    """Hermite smoothstep of t clipped to [0, 1]: 0 → 0, 1 → 1, zero slope at both ends."""
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _ellipse(x, y, cx, cy, rx, ry, soft=0.35):
    """Soft ellipse mask: 1 inside, 0 outside, a smooth edge of relative width ``soft``."""
    d = np.sqrt(((x - cx) / rx) ** 2 + ((y - cy) / ry) ** 2)
    return smoothstep((1.0 + soft / 2 - d) / soft)


@dataclass(frozen=True)
class FaceLayout:
    """Landmarks of the virtual face in face millimetres (see the module docstring).

    Symmetric features give the x of the subject's left one; the right one is mirrored.
    """

    eye_x: float = 32.0            # half interpupillary distance
    eye_y: float = 0.0
    eye_rx: float = 14.0           # palpebral fissure half-width
    eye_ry: float = 5.5
    brow_y: float = 17.0
    brow_x: float = 33.0
    brow_rx: float = 21.0
    brow_ry: float = 4.2
    nose_tip_y: float = -48.0
    nose_root_y: float = 2.0       # nasion, between the eyes
    nose_width: float = 17.0       # alar half-width is nose_width
    mouth_y: float = -73.0
    mouth_rx: float = 25.0
    upper_lip_ry: float = 6.0
    lower_lip_ry: float = 8.0
    cheek_x: float = 44.0
    cheek_y: float = -32.0
    chin_y: float = -112.0
    hairline_y: float = 72.0
    face_rx: float = 72.0          # half face width at the cheekbones
    face_cy: float = -25.0         # centre of the face oval
    face_ry: float = 100.0

    # -- region masks ------------------------------------------------------------------------
    def regions(self, x, y) -> dict[str, np.ndarray]:
        """Soft masks in [0, 1] of the named regions (:data:`REGION_NAMES`) at face mm (x, y).

        ``eyes`` is the open palpebral fissure (eyeball, not skin); ``skin`` is everything else.
        ``nostrils`` are the openings under the nose tip (cavities: renderers darken them).
        ``t_zone`` is the forehead, nose and chin: the oily, sebum-rich zone (Pierard et al.
        2004, "Seborrhoea", dermatology review: sebaceous gland density is highest there).
        """
        x = np.asarray(x, dtype=np.float32)
        y = np.asarray(y, dtype=np.float32)
        ax = np.abs(x)  # symmetric features
        face = _ellipse(x, y, 0.0, self.face_cy, self.face_rx, self.face_ry, soft=0.3)
        eyes = _ellipse(ax, y, self.eye_x, self.eye_y, self.eye_rx, self.eye_ry, soft=0.25)
        eyelids = _ellipse(ax, y, self.eye_x, self.eye_y + 4.0, self.eye_rx * 1.25, self.eye_ry * 2.0,
                           soft=0.5) * (1.0 - eyes)
        under = _ellipse(ax, y, self.eye_x + 1.0, self.eye_y - 10.0, self.eye_rx * 1.2, 6.0, soft=0.7)
        # brows: a gentle arch, thicker at the inner end
        t = (ax - (self.brow_x - self.brow_rx)) / (2 * self.brow_rx)
        arch = self.brow_y + 3.0 * np.sin(np.clip(t, 0, 1) * np.pi) - 2.0 * t
        thick = self.brow_ry * (1.2 - 0.5 * np.clip(t, 0, 1))
        brows = (smoothstep((1.0 - np.abs(y - arch) / thick) / 0.4)
                 * smoothstep(t / 0.08) * smoothstep((1.0 - t) / 0.15))
        forehead = (smoothstep((y - (self.brow_y + 6.0)) / 10.0)
                    * smoothstep((self.hairline_y - y) / 12.0)
                    * smoothstep((58.0 - ax) / 15.0))
        # nose: the bridge widens from the root to the alae, plus the tip and the alar wings
        s = np.clip((self.nose_root_y - y) / (self.nose_root_y - self.nose_tip_y), 0.0, 1.0)
        half_w = 7.0 + (self.nose_width - 7.0) * s ** 2
        bridge = (smoothstep((half_w - ax) / 4.0) * smoothstep((self.nose_root_y + 4.0 - y) / 6.0)
                  * smoothstep((y - (self.nose_tip_y - 6.0)) / 4.0))
        tip = _ellipse(x, y, 0.0, self.nose_tip_y, 11.0, 9.0, soft=0.5)
        alae = _ellipse(ax, y, self.nose_width - 4.0, self.nose_tip_y + 3.0, 7.0, 6.0, soft=0.5)
        nose = np.maximum(np.maximum(bridge, tip), alae)
        nostrils = _ellipse(ax, y, 6.5, self.nose_tip_y - 5.5, 3.8, 2.2, soft=0.6)
        cheeks = _ellipse(ax, y, self.cheek_x, self.cheek_y, 26.0, 22.0, soft=0.9) * (1.0 - nose)
        # lips: upper and lower vermilion with a cupid's bow, tapering to the corners
        tx = np.clip(ax / self.mouth_rx, 0.0, 1.0)
        taper = np.sqrt(np.clip(1.0 - tx ** 2.2, 0.0, 1.0))
        bow = 1.5 * np.exp(-((ax - 5.0) / 4.0) ** 2) - 1.0 * np.exp(-(x / 2.5) ** 2)
        up_h = self.upper_lip_ry * taper + bow * taper
        lo_h = self.lower_lip_ry * taper
        dy = y - self.mouth_y
        upper = smoothstep((up_h - dy) / 1.5) * smoothstep((dy + 0.6) / 0.6)
        lower = smoothstep((lo_h + dy) / 1.5) * smoothstep((0.6 - dy) / 0.6)
        lips = np.maximum(upper, lower) * smoothstep((1.0 - tx) / 0.06)
        chin = _ellipse(x, y, 0.0, self.chin_y + 12.0, 24.0, 16.0, soft=0.8)
        t_zone = np.maximum(np.maximum(forehead * smoothstep((40.0 - ax) / 25.0), nose), chin * 0.8)
        skin = 1.0 - eyes
        out = {"face": face, "forehead": forehead, "brows": brows, "eyes": eyes, "eyelids": eyelids,
               "under_eyes": under * (1.0 - eyes) * (1.0 - eyelids), "nose": nose, "nostrils": nostrils, "cheeks": cheeks,
               "lips": lips, "chin": chin, "t_zone": t_zone, "skin": skin}
        return {k: np.asarray(v, dtype=np.float32) for k, v in out.items()}


#: The layout of the built-in virtual subject.
DEFAULT_LAYOUT = FaceLayout()
