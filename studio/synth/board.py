"""The geometric calibration board: a ChArUco board moved through each pair's working volume.

ChArUco (OpenCV's chessboard with ArUco markers in the white squares; Garrido-Jurado et al.
2014, "Automatic generation and detection of highly reliable fiducial markers under
occlusion", Pattern Recognition 47:2280) is the open equivalent of the CALTag grid the thesis
used (§5.4): corners are identified even when the board is partly out of view.

The board is a :class:`~studio.synth.planar.PlanarTarget` with OpenCV's own rendering of the
board as its reflectance texture (white 0.85, black 0.04), moved along a smooth seeded path —
positions spread over ±60 mm laterally, ±45 mm vertically and ±70 mm in depth around the face,
tilted up to ±35° — facing the pair, as an operator sweeps it "to cover rotation and
translation of the grid and also covering the entire space" (thesis §5.4).

Board frame (OpenCV's): origin at the board's top-left corner, x right, y down, z into the
board; ``pose(t)`` returns the planar target's pose (centre frame: x right, y up, z out of the
front), and :meth:`ChArUcoSpec.corners_local` converts OpenCV corner coordinates to it.

Pair 0 is the **rig-wide sweep**: the board held at the face, facing the front (between the
pairs' views), moved less (±25 mm, ±20 mm, ±40 mm, ±12°) so that most flashes show it to every
camera at once — the common views that link the four pairs into one rig frame (thesis §5.4
calibrates the pairs together the same way: one board seen by the whole array).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from studio.synth.cameras import FACE_CENTRE, PAIR_VIEWS, WORKING_DISTANCE_MM, look_at
from studio.synth.planar import PlanarTarget, rotation_xyz

__all__ = ["ChArUcoSpec", "BoardMotion", "board_texture"]

WHITE, BLACK = 0.85, 0.04


@dataclass(frozen=True)
class ChArUcoSpec:
    """A ChArUco board: squares (x, y), square and marker sizes (mm), ArUco dictionary name."""

    squares_x: int = 6
    squares_y: int = 5
    square_mm: float = 36.0
    marker_mm: float = 27.0
    dictionary: str = "DICT_4X4_50"

    @property
    def width_mm(self) -> float:
        return self.squares_x * self.square_mm

    @property
    def height_mm(self) -> float:
        return self.squares_y * self.square_mm

    def cv_board(self):
        import cv2

        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_mm, self.marker_mm, d)

    def corners_board(self) -> np.ndarray:
        """(C, 3) chessboard corners in OpenCV's board frame (mm), in ChArUco id order."""
        return np.asarray(self.cv_board().getChessboardCorners(), dtype=np.float64).reshape(-1, 3)

    def corners_local(self) -> np.ndarray:
        """(C, 3) the same corners in the planar target's centre frame (x right, y up)."""
        c = self.corners_board()
        return np.stack([c[:, 0] - self.width_mm / 2, self.height_mm / 2 - c[:, 1], np.zeros(len(c))], axis=1)

    def to_dict(self) -> dict:
        return {"type": "charuco", **asdict(self)}


def board_texture(spec: ChArUcoSpec, px_per_mm: float = 6.0) -> np.ndarray:
    """(h, w, 3) float32 reflectance of the board as OpenCV draws it."""
    w = int(round(spec.width_mm * px_per_mm))
    h = int(round(spec.height_mm * px_per_mm))
    img = spec.cv_board().generateImage((w, h), marginSize=0, borderBits=1)
    refl = BLACK + (WHITE - BLACK) * (img.astype(np.float32) / 255.0)
    return np.repeat(refl[..., None], 3, axis=2)


class BoardMotion:
    """A seeded smooth sweep of the board in front of stereo pair ``pair`` over ``duration`` s
    (pair 0: the rig-wide sweep, module docstring)."""

    #: sweep amplitudes: lateral, vertical, depth (mm), tilts about x, y, z (deg)
    PAIR_AMPLITUDE = (60.0, 45.0, 70.0, 32.0, 32.0, 15.0)
    RIG_AMPLITUDE = (25.0, 20.0, 40.0, 12.0, 12.0, 8.0)

    def __init__(self, spec: ChArUcoSpec, pair: int, duration: float, seed: int):
        self.spec = spec
        self.target = PlanarTarget(spec.width_mm, spec.height_mm, grid=40)
        self.duration = float(duration)
        rng = np.random.default_rng([int(seed), 53, int(pair)])
        az, el, (ox, oy) = PAIR_VIEWS[pair] if pair else (0.0, -2.0, (0.0, -20.0))
        a, e = np.radians(az), np.radians(el)
        self.toward = np.array([np.sin(a) * np.cos(e), np.sin(e), np.cos(a) * np.cos(e)])
        self.centre = FACE_CENTRE + np.array([ox, oy, 0.0]) + 40.0 * self.toward
        cam_mid = self.centre + WORKING_DISTANCE_MM * self.toward
        r_cam = look_at(cam_mid, self.centre)
        # board faces the pair: x along the camera's x, y up (−camera y), z toward the camera
        self.r_base = np.stack([r_cam[0], -r_cam[1], -r_cam[2]], axis=1)
        self.freq = rng.uniform(0.6, 1.4, 6) / max(self.duration, 1e-3)
        self.phase = rng.uniform(0, 2 * np.pi, 6)
        self.amp = np.array(self.PAIR_AMPLITUDE if pair else self.RIG_AMPLITUDE)  # mm, mm, mm, deg, deg, deg

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(R, t): board centre frame → world at time t (s)."""
        s = self.amp * np.sin(2 * np.pi * self.freq * float(t) + self.phase)
        r_cam = self.r_base
        offset = r_cam[:, 0] * s[0] + r_cam[:, 1] * s[1] + r_cam[:, 2] * s[2]
        R = self.r_base @ rotation_xyz(s[3], s[4], s[5])
        return R, self.centre + offset

    def corners_world(self, t: float) -> np.ndarray:
        """(C, 3) world positions of the ChArUco corners at time t."""
        return self.target.world(self.pose(t), self.spec.corners_local())
