"""``calibrate_camera(images, board)`` (issue 9 §4) on a user's printed board: another size and
dictionary than the virtual rig's, imaged by a known pinhole camera (the board's image warped by
the homography K·[r1 r2 t] of each pose — exact for a plane through a distortion-free pinhole)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from studio.calibration.geometric import calibrate_camera

W, H = 640, 480
K_TRUE = np.array([[620.0, 0.0, 331.5], [0.0, 618.0, 236.0], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def printed():
    board = cv2.aruco.CharucoBoard((8, 6), 25.0, 18.0, cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_5X5_100))
    px_per_mm = 8
    art = board.generateImage((8 * 25 * px_per_mm, 6 * 25 * px_per_mm), marginSize=0, borderBits=1)
    # anti-aliasing before the ≈ 6× minification (the camera sees ≈ 1.4 px per mm)
    art = cv2.GaussianBlur(art.astype(np.float32), (0, 0), 2.5)
    rng = np.random.default_rng(7)
    images = []
    for i in range(14):
        R = cv2.Rodrigues(np.radians(rng.uniform(-30, 30, 3)) * np.array([1, 1, 0.3]))[0]
        t = np.array([rng.uniform(-60, -40), rng.uniform(-50, -25), rng.uniform(380, 520)])
        # board mm → image: K [r1 r2 t] · diag(1/px_per_mm); the board's centre near the optical axis
        # (source pixel u's centre is at (u + ½)/px_per_mm mm on the board)
        S = np.array([[1.0 / px_per_mm, 0, 0.5 / px_per_mm], [0, 1.0 / px_per_mm, 0.5 / px_per_mm], [0, 0, 1]])
        Hm = K_TRUE @ np.column_stack([R[:, 0], R[:, 1], t]) @ S
        img = cv2.warpPerspective(art, Hm, (W, H), flags=cv2.INTER_LINEAR, borderValue=128)
        noisy = np.clip(img.astype(np.float32) * 0.8 + 25 + rng.normal(0, 2.0, img.shape), 0, 255)
        images.append(cv2.cvtColor(noisy.astype(np.uint8), cv2.COLOR_GRAY2BGR) if i % 2 else noisy.astype(np.uint8))
    return board, images


def test_calibrate_camera_on_a_printed_board_of_another_size_and_dictionary(printed):
    board, images = printed
    r = calibrate_camera(images, board, camera="user")
    assert r.K.shape == (3, 3) and r.dist.shape == (5,) and len(r.per_view) + len(r.rejected) >= 12
    assert r.rms < 0.3
    assert abs(r.K[0, 0] / K_TRUE[0, 0] - 1) < 0.005 and abs(r.K[1, 1] / K_TRUE[1, 1] - 1) < 0.005
    assert abs(r.K[0, 2] - K_TRUE[0, 2]) < 2.0 and abs(r.K[1, 2] - K_TRUE[1, 2]) < 2.0
    # no distortion in these images: the held-out choice takes the fewest terms within tolerance
    assert r.model in ("k1", "k1k2") and abs(r.dist[0]) < 0.02
    assert set(r.sigma) >= {"fx", "fy", "cx", "cy", "k1"} and all(v > 0 for v in r.sigma.values())


def test_calibrate_camera_without_enough_views_says_so(printed):
    from studio.calibration.geometric import TooFewViews

    board, images = printed
    blank = [np.full((H, W), 128, np.uint8)] * 3
    with pytest.raises(TooFewViews) as e:
        calibrate_camera(images[:3] + blank, board, camera="user")
    assert "camera user" in str(e.value) and "needs ≥ 6" in str(e.value)
