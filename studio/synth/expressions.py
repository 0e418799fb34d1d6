"""Takes of the virtual subject: neutral and the six basic expressions, over time.

Every take starts neutral (thesis ch. 6: "all starting from a neutral face") and moves to its
apex. A take is three things over time ``t`` ∈ [0, duration] s:

**Geometry.** Facial Action Coding System action units (Ekman & Friesen 1978, *FACS*) as smooth
displacement fields in the face layout (mm, along the skin's lateral, vertical and normal
directions), combined with the EMFACS prototypes of the basic emotions (Ekman, Friesen & Hager
2002, *FACS Investigator's Guide*, Table 10-1; also Jack et al. 2012, PNAS 109:7241):

* joy 6 + 12 + 25 · sadness 1 + 4 + 15 + 17 · surprise 1 + 2 + 5 + 26 · fear 1 + 2 + 4 + 5 + 7 + 20 + 26
* anger 4 + 5 + 7 + 23 + 17 · disgust 9 + 10 + 15 + 17

weighted by one onset curve (neutral, smooth rise from 15 % to 55 % of the take, apex held). A
small rigid head motion (≤ 1.5°, ≤ 2 mm; real performers are never still) runs in every take.

**Hemoglobin.** The map at time t is ``h(uv, t) = h0(uv) + g(t)·B_strain(uv) + e(t)·B_emotion(uv)``
— a linear model in the spirit of Jimenez et al. 2010 ("A practical appearance model for dynamic
facial color", SIGGRAPH Asia), who model expression-driven hemoglobin changes as maps blended by
the expression's weights:

* ``B_strain`` — blood displaced by the deformation: stretched skin pales (capillaries
  compressed by tension), compressed skin (folds) reddens slightly; proportional to the
  linearised areal strain of the displacement field, scaled by the local blood volume h0. (A
  modelling assumption of this virtual rig; the sign convention follows Jimenez et al.'s
  observation that expressions redistribute blood locally.)
* ``B_emotion`` — autonomic patterns: anger flushes forehead and cheeks (facial blood flow rises
  in anger: Drummond & Quah 2001, Psychophysiology 38:190), fear pales the face through
  vasoconstriction (Kreibig 2010, Biol. Psychol. 84:394, review: fear → peripheral
  vasoconstriction), joy reddens the cheeks mildly, sadness reddens around the eyes and nose,
  surprise and disgust change little; emotion-specific facial colour patterns exist and are
  recognised (Benitez-Quiroz, Srinivasan & Martinez 2018, PNAS 115:3581).

``e(t)`` lags the expression (blood flow follows the muscles by ≈ 0.3 s and rises more slowly).

All maps are in the UV chart of :mod:`studio.synth.face_layout`; displacements apply to any mesh
through its UVs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from studio.synth.face_layout import DEFAULT_LAYOUT, UV_SPAN_MM, FaceLayout, smoothstep, uv_grid, uv_to_mm

__all__ = ["EXPRESSIONS", "ACTION_UNITS", "Expression", "expression", "onset_curve", "TakeMotion",
           "au_displacement", "local_frames", "head_pose"]



def _g(x, y, cx, cy, rx, ry):
    return np.exp(-(((x - cx) / rx) ** 2 + ((y - cy) / ry) ** 2))


def au_displacement(au: int, x, y, L: FaceLayout = DEFAULT_LAYOUT) -> np.ndarray:
    """Displacement (..., 3) in mm of action unit ``au`` at full intensity, at face mm (x, y).

    Components: (lateral, up, normal) — lateral is toward the subject's left (+x), so symmetric
    motions use ``sign(x)``.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    ax, sx = np.abs(x), np.sign(x)
    d = np.zeros(x.shape + (3,))
    forehead_fall = smoothstep((L.hairline_y - y) / 30.0) * smoothstep((y - (L.eye_y + 4.0)) / 8.0)
    if au == 1:    # inner brow raiser (frontalis, medial)
        w = _g(ax, y, 14.0, L.brow_y + 6.0, 22.0, 22.0) * forehead_fall
        d[..., 1] = 6.0 * w
    elif au == 2:  # outer brow raiser (frontalis, lateral)
        w = _g(ax, y, L.brow_x + 12.0, L.brow_y + 4.0, 20.0, 20.0) * forehead_fall
        d[..., 1] = 5.0 * w
    elif au == 4:  # brow lowerer (corrugator, procerus): down and together
        w = _g(ax, y, 18.0, L.brow_y, 24.0, 14.0)
        d[..., 1] = -4.0 * w
        d[..., 0] = -3.0 * sx * w
        d[..., 2] = 1.0 * _g(x, y, 0.0, L.brow_y - 4.0, 10.0, 8.0)
    elif au == 5:  # upper lid raiser
        d[..., 1] = 2.0 * _g(ax, y, L.eye_x, L.eye_y + 6.0, 14.0, 5.0)
    elif au == 6:  # cheek raiser (orbicularis oculi, orbital): cheeks up, lower lid up
        w = _g(ax, y, L.cheek_x, L.cheek_y + 10.0, 22.0, 20.0)
        d[..., 1] = 4.5 * w + 1.5 * _g(ax, y, L.eye_x, L.eye_y - 6.0, 14.0, 4.0)
        d[..., 2] = 2.0 * w
    elif au == 7:  # lid tightener
        d[..., 1] = 1.5 * _g(ax, y, L.eye_x, L.eye_y - 5.0, 14.0, 4.0)
    elif au == 9:  # nose wrinkler: nose root and alae up, brows' inner ends down
        d[..., 1] = 3.0 * _g(ax, y, 8.0, L.nose_tip_y + 15.0, 16.0, 22.0) - 1.5 * _g(ax, y, 12, L.brow_y, 12, 8)
    elif au == 10:  # upper lip raiser
        d[..., 1] = 4.0 * _g(ax, y, 8.0, L.mouth_y + 5.0, 20.0, 9.0)
        d[..., 2] = 1.0 * _g(x, y, 0.0, L.mouth_y + 5.0, 18.0, 8.0)
    elif au == 12:  # lip corner puller (zygomaticus major): up, out and back
        w = _g(ax, y, L.mouth_rx, L.mouth_y, 16.0, 14.0)
        d[..., 0] = 6.0 * sx * w
        d[..., 1] = 6.0 * w
        d[..., 2] = -2.5 * w
    elif au == 15:  # lip corner depressor
        w = _g(ax, y, L.mouth_rx, L.mouth_y - 3.0, 14.0, 12.0)
        d[..., 1] = -4.5 * w
        d[..., 0] = 1.0 * sx * w
    elif au == 17:  # chin raiser (mentalis): chin and lower lip up
        w = _g(x, y, 0.0, L.chin_y + 18.0, 22.0, 16.0)
        d[..., 1] = 3.0 * w
        d[..., 2] = 1.5 * w
    elif au == 20:  # lip stretcher (risorius): corners out
        w = _g(ax, y, L.mouth_rx, L.mouth_y, 18.0, 12.0)
        d[..., 0] = 6.0 * sx * w
        d[..., 1] = -1.0 * w
    elif au == 23:  # lip tightener: lips thin and press
        up = _g(x, y, 0.0, L.mouth_y + 3.0, L.mouth_rx, 4.0)
        lo = _g(x, y, 0.0, L.mouth_y - 4.0, L.mouth_rx, 5.0)
        d[..., 1] = -1.2 * up + 1.2 * lo
        d[..., 2] = -1.0 * (up + lo)
    elif au in (25, 26):  # lips part / jaw drop: the jaw swings down (26), or the lips part (25)
        amp = 12.0 if au == 26 else 3.0
        # the lips separate along the mouth line; beside the mouth the skin stretches smoothly
        inside = smoothstep((L.mouth_rx + 1.0 - ax) / 5.0)
        width = 1.2 * inside + 22.0 * (1.0 - inside)
        below = smoothstep((L.mouth_y - y) / width + 0.5)
        side = smoothstep((80.0 - ax) / 35.0)               # fading toward the jaw's hinge
        d[..., 1] = -amp * below * side
        d[..., 2] = -0.25 * amp * below * side
        if au == 25:
            d[..., 1] += 1.0 * _g(x, y, 0.0, L.mouth_y + 3.0, L.mouth_rx, 3.0)
    else:
        raise KeyError(f"action unit {au} is not modelled; modelled: {sorted(ACTION_UNITS)}")
    return d


#: Modelled action units → FACS names.
ACTION_UNITS = {1: "inner brow raiser", 2: "outer brow raiser", 4: "brow lowerer", 5: "upper lid raiser",
                6: "cheek raiser", 7: "lid tightener", 9: "nose wrinkler", 10: "upper lip raiser",
                12: "lip corner puller", 15: "lip corner depressor", 17: "chin raiser",
                20: "lip stretcher", 23: "lip tightener", 25: "lips part", 26: "jaw drop"}


@dataclass(frozen=True)
class Expression:
    """An expression: AU intensities (0–1) and its emotional hemoglobin pattern."""

    name: str
    action_units: dict[int, float]
    #: region → Δ blood volume fraction at the apex (absolute), or "scale" → relative change of h0
    flush: dict[str, float] = field(default_factory=dict)
    pallor: float = 0.0      # relative decrease of h0 over the face at the apex (fear: 0.25)


EXPRESSIONS: dict[str, Expression] = {e.name: e for e in [
    Expression("neutral", {}),
    Expression("joy", {6: 1.0, 12: 1.0, 25: 0.8}, {"cheeks": 0.003, "face": 0.0008}),
    Expression("sadness", {1: 1.0, 4: 0.6, 15: 1.0, 17: 0.6},
               {"eyelids": 0.003, "under_eyes": 0.002, "nose": 0.002}),
    Expression("surprise", {1: 1.0, 2: 1.0, 5: 1.0, 26: 0.8}, {}, pallor=0.08),
    Expression("fear", {1: 1.0, 2: 0.8, 4: 0.5, 5: 1.0, 7: 0.5, 20: 1.0, 26: 0.5}, {}, pallor=0.25),
    Expression("anger", {4: 1.0, 5: 0.7, 7: 1.0, 23: 1.0, 17: 0.5},
               {"forehead": 0.004, "cheeks": 0.006, "nose": 0.003, "chin": 0.002, "face": 0.0015}),
    Expression("disgust", {9: 1.0, 10: 1.0, 15: 0.6, 17: 0.7}, {"nose": 0.001}),
]}


def expression(name: str) -> Expression:
    try:
        return EXPRESSIONS[name]
    except KeyError:
        raise KeyError(f"unknown expression {name!r}; known: {', '.join(EXPRESSIONS)}") from None


def onset_curve(t, duration: float, start: float = 0.15, apex: float = 0.55) -> np.ndarray:
    """Expression intensity in [0, 1]: 0 until ``start``·duration, smooth rise, 1 from ``apex``."""
    s = (np.asarray(t, dtype=np.float64) / duration - start) / (apex - start)
    return smoothstep(s)


def local_frames(mesh_uv: np.ndarray, positions: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """(N, 3, 3) per-vertex frames [lateral, up, normal] (rows, world mm directions).

    ``up`` is the world Y projected on the tangent plane; ``lateral`` = up × normal (points to
    the subject's left on the face).
    """
    n = normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-9)
    up = np.array([0.0, 1.0, 0.0]) - n[:, 1:2] * n
    up /= np.maximum(np.linalg.norm(up, axis=1, keepdims=True), 1e-9)
    lat = np.cross(up, n)
    return np.stack([lat, up, n], axis=1)


def head_pose(t, duration: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Rigid head motion: rotation (3, 3) and translation (3,) mm at time t (seeded, smooth)."""
    rng = np.random.default_rng([int(seed), 7])
    freqs = rng.uniform(0.15, 0.6, 6)
    phases = rng.uniform(0, 2 * np.pi, 6)
    amps = np.array([1.2, 1.5, 0.6, 1.5, 1.0, 2.0])  # deg (pitch, yaw, roll), mm (x, y, z)
    s = amps * (np.sin(2 * np.pi * freqs * float(t) + phases) - np.sin(phases))  # 0 at t = 0
    pitch, yaw, roll = np.radians(s[:3])
    cx, sx_ = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    cz, sz = np.cos(roll), np.sin(roll)
    rx = np.array([[1, 0, 0], [0, cx, -sx_], [0, sx_, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    # rotate about the neck (70 mm below and 60 mm behind the eyes), not the head's axis origin
    return rz @ ry @ rx, s[3:]


class TakeMotion:
    """The geometry and blood of one take on a mesh, evaluated at any time.

    Parameters
    ----------
    mesh : the neutral :class:`~studio.synth.face_mesh.FaceMesh` (its UVs locate the features).
    expression_name : one of :data:`EXPRESSIONS`.
    duration : take length (s).
    seed : seeds the head motion.
    hemoglobin0 : the neutral hemoglobin map (size, size) — the strain and pallor patterns scale
        with it.
    regions : the skin maps' region masks (for the flush patterns).
    """

    PIVOT = np.array([0.0, -70.0, -60.0])

    def __init__(self, mesh, expression_name: str, duration: float, seed: int,
                 hemoglobin0: np.ndarray, regions: dict[str, np.ndarray],
                 layout: FaceLayout | None = None, head_motion: bool = True):
        self.mesh = mesh
        self.expression = expression(expression_name)
        self.duration = float(duration)
        self.seed = int(seed)
        self.head_motion = head_motion
        L = layout or DEFAULT_LAYOUT
        x, y = mesh.face_mm()
        disp = np.zeros((mesh.n_vertices, 3))
        for au, w in self.expression.action_units.items():
            disp += w * au_displacement(au, x, y, L)
        frames = local_frames(mesh.uv, mesh.vertices.astype(np.float64), mesh.normals())
        #: (N, 3) world displacement at the apex (before head motion)
        self.apex_displacement = np.einsum("nk,nkj->nj", disp, frames).astype(np.float32)
        size = hemoglobin0.shape[0]
        self.strain_basis, self.emotion_basis = self._hemoglobin_bases(size, hemoglobin0, regions, L)

    # -- hemoglobin ----------------------------------------------------------------------------
    def _hemoglobin_bases(self, size, h0, regions, L) -> tuple[np.ndarray, np.ndarray]:
        u, v = uv_grid(size)
        x, y = uv_to_mm(u.astype(np.float64), v.astype(np.float64))
        disp = np.zeros((size, size, 3))
        for au, w in self.expression.action_units.items():
            disp += w * au_displacement(au, x, y, L)
        mm_per_texel = UV_SPAN_MM / size
        # rows run down in y: ∂/∂y = −∂/∂row
        ddx = np.gradient(disp[..., 0], mm_per_texel, axis=1)
        ddy = -np.gradient(disp[..., 1], mm_per_texel, axis=0)
        areal = ddx + ddy  # linearised areal strain (relative area change)
        # stretch pales, compression reddens half as much (fold pooling); 1 % area ↔ 1.5 % blood
        strain = -1.5 * h0 * np.where(areal > 0, areal, 0.5 * areal)
        emotion = np.zeros((size, size))
        for region, dh in self.expression.flush.items():
            emotion += dh * regions[region]
        if self.expression.pallor:
            emotion -= self.expression.pallor * h0 * np.clip(regions["face"] * 1.2, 0, 1)
        return strain.astype(np.float32), emotion.astype(np.float32)

    def geometry_weight(self, t) -> np.ndarray:
        return onset_curve(t, self.duration)

    def emotion_weight(self, t) -> np.ndarray:
        """Blood follows the muscles by ≈ 0.3 s and rises over a longer span."""
        lag = min(0.3, 0.15 * self.duration)
        return onset_curve(np.asarray(t) - lag, self.duration, start=0.15, apex=0.8)

    def hemoglobin(self, h0: np.ndarray, t: float) -> np.ndarray:
        """The hemoglobin map (size, size) float32 at time t (clipped to ≥ 0.0005)."""
        h = h0 + self.geometry_weight(t) * self.strain_basis + self.emotion_weight(t) * self.emotion_basis
        return np.maximum(h, 0.0005).astype(np.float32)

    # -- geometry --------------------------------------------------------------------------
    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        if not self.head_motion:
            return np.eye(3), np.zeros(3)
        return head_pose(t, self.duration, self.seed)

    def vertices(self, t: float) -> np.ndarray:
        """World vertex positions (N, 3) float32 mm at time t."""
        v = self.mesh.vertices.astype(np.float64) + float(self.geometry_weight(t)) * self.apex_displacement
        rot, trans = self.pose(t)
        v = (v - self.PIVOT) @ rot.T + self.PIVOT + trans
        return v.astype(np.float32)
