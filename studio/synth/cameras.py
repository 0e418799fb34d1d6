"""The virtual rig's cameras and lights: geometry, spectral responses, camcorder pipeline, timing.

Eight camcorders in four stereo pairs around the face (thesis §5.1: "an array of four stereo
pairs ... zoomed to capture the fine-scale facial details"; one camera of each pair — here the
right one — behind the colour filter), nine white LED panels (thesis §5.1) at known positions,
each a CIE LED illuminant SPD (CIE 015:2018 LED-B3 by default).

Per camera, everything a real camcorder has and the pipeline must calibrate, drawn from the seed:

* **Intrinsics and distortion** (OpenCV model: fx, fy, cx, cy; k1, k2, p1, p2, k3) — a zoomed
  camcorder lens: focal length for a ≈ 270 mm tall field at 750 mm, ±3 % per camera, principal
  point within ±2 % of the image size, mild radial distortion.
* **Extrinsics**: ``x_cam = R·x_world + t`` (mm), OpenCV axes (x right, y down, z forward).
* **Spectral response** (33, 3): a real measured sensitivity from colour-science (Nikon 5100,
  NPL) perturbed per camera — each channel shifted by up to ±4 nm and multiplied by a smooth
  random factor (±≈6 %) — times the filter's transmittance on filtered cameras.
* **Camcorder pipeline** (thesis §4.1–4.2: no RAW; an unknown tone curve; no aperture control;
  white balance fixed): linear value ``k_c·(w_d·ρ_c + w_s)`` in the white-balanced pixel
  convention of :mod:`studio.core.primaries`, with per-channel gains ``k_c`` (exposure × a
  fixed white-balance error of a few %), Poisson–Gaussian sensor noise amplified by each
  channel's white-balance gain (the filter's light loss is made up by gain), a tone curve (a BT.709
  OETF with its exponent perturbed, a black pedestal and a highlight knee), 8-bit quantisation
  and H.264 compression.
* **Timing**: frame period 1001/30000 s with a clock error of a few ppm, rolling-shutter readout
  (≈ 85 % of the frame, Bradley et al. 2009 §3), recording start = trigger + a random camcorder
  latency (50–250 ms), so frames of different cameras are offset by arbitrary sub-frame times.

World frame: that of :mod:`studio.synth.face_mesh` (mm; X subject's left, Y up, Z forward).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from studio.core import library
from studio.core.spectra import WAVELENGTHS
from studio.core.transfer import ToneCurve

__all__ = ["VirtualCamera", "LedPanel", "RigLayout", "make_rig_layout", "perturbed_response",
           "camcorder_tone_curve", "look_at", "FRAME_PERIOD_S", "PAIR_VIEWS"]

FRAME_PERIOD_S = 1001.0 / 30000.0     # 29.97 fps progressive
#: Face point (mm) every pair aims near: between the eyes and the mouth, on the face's surface.
FACE_CENTRE = np.array([0.0, -30.0, 95.0])
WORKING_DISTANCE_MM = 750.0
BASELINE_MM = 110.0
FIELD_HEIGHT_MM = 235.0
#: (azimuth°, elevation°, aim offset (x, y) mm on the face) of each pair, seen from the subject:
#: azimuth > 0 toward the subject's left (+X), elevation > 0 from above.
PAIR_VIEWS = {1: (-26.0, 9.0, (-18.0, -8.0)), 2: (26.0, 9.0, (18.0, -8.0)),
              3: (-11.0, -13.0, (-8.0, -35.0)), 4: (11.0, -13.0, (8.0, -35.0))}


def look_at(centre: np.ndarray, target: np.ndarray, roll_deg: float = 0.0) -> np.ndarray:
    """World→camera rotation (3, 3) for a camera at ``centre`` looking at ``target``, image up
    ≈ world +Y (OpenCV axes: x right, y down, z forward)."""
    z = target - centre
    z = z / np.linalg.norm(z)
    down = np.array([0.0, -1.0, 0.0])
    y = down - (down @ z) * z
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    r = np.stack([x, y, z])
    if roll_deg:
        c, s = np.cos(np.radians(roll_deg)), np.sin(np.radians(roll_deg))
        r = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ r
    return r


def perturbed_response(base: np.ndarray, rng: np.random.Generator, shift_nm: float = 4.0,
                       ripple: float = 0.06) -> np.ndarray:
    """A measured response (33, 3) perturbed into another unit of the same model.

    Each channel is shifted by U(−shift_nm, shift_nm) and multiplied by exp(Σ a_k·P_k(λ)) with
    Legendre polynomials P_1..P_3 over 400–720 nm and a_k ~ N(0, ripple/2); peak renormalised to 1.
    """
    wl = WAVELENGTHS
    xs = (wl - 560.0) / 160.0
    out = np.empty_like(base)
    for c in range(3):
        shifted = np.interp(wl - rng.uniform(-shift_nm, shift_nm), wl, base[:, c])
        a = rng.normal(0.0, ripple / 2.0, 3)
        legendre = np.polynomial.legendre.legval(xs, np.concatenate([[0.0], a]))
        out[:, c] = shifted * np.exp(legendre)
    out = np.clip(out, 0.0, None)
    return out / out.max(axis=0, keepdims=True)


def camcorder_tone_curve(rng: np.random.Generator, samples: int = 1024) -> ToneCurve:
    """A camcorder's tone curve: BT.709-like with its exponent perturbed, pedestal and knee.

    code = pedestal + (1 − pedestal)·knee(OETF_γ(x)); OETF_γ is BT.709's with exponent
    0.45·(1 ± 4 %); the knee compresses codes above ≈ 0.82 smoothly toward 1 (camcorders'
    highlight knee). Strictly increasing, tabulated on ``samples`` linear values.
    """
    gamma = 0.45 * (1.0 + rng.uniform(-0.04, 0.04))
    pedestal = rng.uniform(0.008, 0.025)
    knee = rng.uniform(0.78, 0.86)
    x = np.linspace(0.0, 1.0, samples)
    lin = 4.5 * x
    a = 1.099 * np.power(np.maximum(x, 1e-12), gamma) - 0.099
    v = np.where(x < 0.018, lin * (1.099 * 0.018 ** gamma - 0.099) / (4.5 * 0.018), a)
    v = v / v[-1]
    over = np.maximum(v - knee, 0.0)
    span = 1.0 - knee
    # knee: slope 1 at the knee point, 1.6× compression toward the top, continuous derivative
    v = np.where(v > knee, knee + span * (1.0 - np.exp(-over / span * 1.6)) / (1.0 - np.exp(-1.6)) * 0.995, v)
    codes = pedestal + (1.0 - pedestal) * v
    codes += np.linspace(0.0, 1e-6, samples)  # strictly increasing even where flat in float
    return ToneCurve.from_table(np.clip(codes, 0.0, 1.0), "camcorder")


@dataclass
class VirtualCamera:
    """One camcorder of the virtual rig (see the module docstring for conventions and units)."""

    id: str
    number: int
    pair: int
    side: str
    filter_name: str | None
    width: int
    height: int
    K: np.ndarray                     # (3, 3) px
    dist: np.ndarray                  # (5,) k1 k2 p1 p2 k3
    R: np.ndarray                     # (3, 3) world → camera
    t: np.ndarray                     # (3,) mm
    response: np.ndarray              # (33, 3) effective (filter included), peak 1 on clear cameras
    gains: np.ndarray                 # (3,) linear gain per channel (exposure × white-balance error)
    tone: ToneCurve
    wb_gain: np.ndarray               # (3,) white-balance gain per channel (≥ 1; scales its noise)
    noise_shot: float                 # variance per unit linear signal (σ² = shot·x + read²)
    noise_read: float                 # σ of the signal-independent noise (linear units)
    frame_period: float               # s
    readout: float                    # s from the first to the last row
    latency: float                    # s from the record trigger to the first frame's start
    model: str = "virtual camcorder (Sony HDR-SR7 class)"

    @property
    def centre(self) -> np.ndarray:
        """Camera centre in world mm."""
        return -self.R.T @ self.t

    @property
    def row_time(self) -> float:
        """Delay (s) between consecutive rows' exposure starts (rolling shutter)."""
        return self.readout / max(self.height - 1, 1)

    def scaled(self, factor: int) -> "VirtualCamera":
        """The same camera sampled ``factor``× finer (for supersampling): pixel (i, j) of this
        camera covers the ``factor``² sub-pixels (factor·i + a, factor·j + b) of the result."""
        if factor == 1:
            return self
        import dataclasses

        K = self.K.copy()
        K[0, 0] *= factor
        K[1, 1] *= factor
        K[0, 2] = (K[0, 2] + 0.5) * factor - 0.5
        K[1, 2] = (K[1, 2] + 0.5) * factor - 0.5
        return dataclasses.replace(self, K=K, width=self.width * factor, height=self.height * factor)

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(points, dtype=np.float64) @ self.R.T + self.t

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (N, 2) with distortion, and camera depth z (N,), of world points.

        Uses :func:`cv2.projectPoints`, the same model calibration estimates.
        """
        import cv2

        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        rvec, _ = cv2.Rodrigues(self.R)
        px, _ = cv2.projectPoints(pts, rvec, self.t.astype(np.float64), self.K, self.dist)
        return px.reshape(-1, 2), self.to_camera(pts)[:, 2]

    def to_dict(self) -> dict:
        return {"id": self.id, "number": self.number, "pair": self.pair, "side": self.side,
                "filter": self.filter_name, "width": self.width, "height": self.height,
                "K": self.K.tolist(), "dist": self.dist.tolist(), "R": self.R.tolist(), "t": self.t.tolist(),
                "response": self.response.tolist(), "gains": self.gains.tolist(), "tone": self.tone.to_dict(),
                "wb_gain": self.wb_gain.tolist(),
                "noise_shot": self.noise_shot, "noise_read": self.noise_read,
                "frame_period": self.frame_period, "readout": self.readout, "latency": self.latency,
                "model": self.model}

    @classmethod
    def from_dict(cls, d: dict) -> "VirtualCamera":
        a = np.asarray
        return cls(d["id"], int(d["number"]), int(d["pair"]), d["side"], d["filter"], int(d["width"]),
                   int(d["height"]), a(d["K"], float), a(d["dist"], float), a(d["R"], float), a(d["t"], float),
                   a(d["response"], float), a(d["gains"], float), ToneCurve.from_dict(d["tone"]),
                   a(d["wb_gain"], float),
                   float(d["noise_shot"]), float(d["noise_read"]), float(d["frame_period"]),
                   float(d["readout"]), float(d["latency"]), d.get("model", ""))


@dataclass
class LedPanel:
    """A white LED panel: a Lambertian emitter at ``position`` (mm) facing ``normal``.

    Irradiance on a surface point at distance d: ``intensity·(d_ref/d)²·cos θ_emit·cos θ_in``
    with d_ref = 800 mm (so ``intensity`` is the on-axis irradiance at 800 mm, relative).
    """

    number: int
    name: str
    position: np.ndarray
    normal: np.ndarray
    intensity: float
    illuminant: str = library.DEFAULT_ILLUMINANT

    def to_dict(self) -> dict:
        return {"number": self.number, "name": self.name, "position": self.position.tolist(),
                "normal": self.normal.tolist(), "intensity": self.intensity, "illuminant": self.illuminant}

    @classmethod
    def from_dict(cls, d: dict) -> "LedPanel":
        return cls(int(d["number"]), d["name"], np.asarray(d["position"], float), np.asarray(d["normal"], float),
                   float(d["intensity"]), d.get("illuminant", library.DEFAULT_ILLUMINANT))


#: Panels of the rig configuration (resources/rig/default.toml): name → (position mm, intensity).
_PANELS = [("key left", (-420.0, 180.0, 680.0), 1.0), ("key right", (420.0, 180.0, 680.0), 1.0),
           ("fill left", (-780.0, -20.0, 320.0), 0.45), ("fill right", (780.0, -20.0, 320.0), 0.45),
           ("top", (0.0, 720.0, 420.0), 0.35), ("chin", (0.0, -520.0, 560.0), 0.3),
           ("rim left", (-620.0, 260.0, -260.0), 0.3), ("rim right", (620.0, 260.0, -260.0), 0.3),
           ("background", (0.0, 150.0, -500.0), 0.2)]


@dataclass
class RigLayout:
    cameras: list[VirtualCamera]
    lights: list[LedPanel]
    illuminant: str = library.DEFAULT_ILLUMINANT
    base_camera: str = library.DEFAULT_CAMERA
    filter_name: str = library.DEFAULT_FILTER
    extra: dict = field(default_factory=dict)

    def camera(self, cid: str) -> VirtualCamera:
        return next(c for c in self.cameras if c.id == cid)

    def pair(self, k: int) -> tuple[VirtualCamera, VirtualCamera]:
        left = next(c for c in self.cameras if c.pair == k and c.side == "left")
        right = next(c for c in self.cameras if c.pair == k and c.side == "right")
        return left, right


def make_rig_layout(width: int, height: int, seed: int, *, filter_name: str = library.DEFAULT_FILTER,
                    base_camera: str = library.DEFAULT_CAMERA,
                    illuminant: str = library.DEFAULT_ILLUMINANT) -> RigLayout:
    """The virtual rig for a resolution and seed (deterministic)."""
    rng = np.random.default_rng([int(seed), 31])
    base = library.camera_response(base_camera)
    _, transmittance = library.load_filter(filter_name)
    cams: list[VirtualCamera] = []
    light = library.illuminant(illuminant)
    clear_white = (base * light[:, None]).sum(axis=0)
    f_nominal = (height / 2.0) / (FIELD_HEIGHT_MM / 2.0 / WORKING_DISTANCE_MM)
    for pair, (az, el, (ox, oy)) in PAIR_VIEWS.items():
        target = FACE_CENTRE + np.array([ox, oy, 0.0])
        a, e = np.radians(az), np.radians(el)
        direction = np.array([np.sin(a) * np.cos(e), np.sin(e), np.cos(a) * np.cos(e)])
        mid = target + WORKING_DISTANCE_MM * direction
        r_mid = look_at(mid, target)
        right_vec = r_mid[0]  # camera x axis in world
        for side, sgn in (("left", -1.0), ("right", 1.0)):
            number = 2 * (pair - 1) + (1 if side == "left" else 2)
            centre = mid + sgn * BASELINE_MM / 2 * right_vec + rng.normal(0, 1.5, 3)
            aim = target + rng.normal(0, 4.0, 3)
            R = look_at(centre, aim, roll_deg=rng.normal(0, 0.8))
            t = -R @ centre
            f = f_nominal * (1 + rng.uniform(-0.03, 0.03))
            K = np.array([[f * (1 + rng.normal(0, 0.001)), 0.0, width / 2 - 0.5 + rng.uniform(-0.02, 0.02) * width],
                          [0.0, f, height / 2 - 0.5 + rng.uniform(-0.02, 0.02) * height], [0.0, 0.0, 1.0]])
            dist = np.array([rng.uniform(-0.12, 0.02), rng.uniform(-0.05, 0.15), rng.normal(0, 4e-4),
                             rng.normal(0, 4e-4), 0.0])
            resp = perturbed_response(base, rng)
            filt = filter_name if side == "right" else None
            if filt:
                resp = resp * transmittance[:, None]
            # white balance set once on a white card (then fixed): the filter's light loss per
            # channel is made up by channel gain, which amplifies that channel's sensor noise
            raw_white = (resp * light[:, None]).sum(axis=0)
            wb = clear_white / raw_white
            exposure = 0.52 * (1 + rng.uniform(-0.08, 0.08)) * (0.9 if filt else 1.0)
            gains = exposure * (1 + rng.uniform(-0.04, 0.04, 3))
            cams.append(VirtualCamera(
                f"cam{number}", number, pair, side, filt, int(width), int(height), K, dist, R, t, resp, gains,
                camcorder_tone_curve(rng), wb_gain=np.maximum(wb, 1.0), noise_shot=rng.uniform(2.0e-4, 3.5e-4),
                noise_read=rng.uniform(1.0e-3, 2.0e-3),
                frame_period=FRAME_PERIOD_S * (1 + rng.normal(0, 5e-6)),
                readout=FRAME_PERIOD_S * rng.uniform(0.82, 0.88), latency=rng.uniform(0.05, 0.25)))
    cams.sort(key=lambda c: c.number)
    lights = []
    for i, (name, pos, inten) in enumerate(_PANELS, start=1):
        p = np.array(pos)
        aim = FACE_CENTRE if name != "background" else np.array([0.0, 0.0, -1200.0])
        n = (aim - p) / np.linalg.norm(aim - p)
        lights.append(LedPanel(i, name, p, n, inten, illuminant))
    return RigLayout(cams, lights, illuminant, base_camera, filter_name)
