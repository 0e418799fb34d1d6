"""What the virtual rig's ground truth says the geometric calibration should find (tests only).

Board corners: the ChArUco corners (board frame, OpenCV's) through the recorded board pose of a
flash (:meth:`studio.synth.truth.GroundTruth.board_pose`) and the camera's true projection. Rig
frame: the calibration's is the reference camera's; the truth's cameras are moved into it by
that camera's true pose (x_ref = R_ref·X_world + t_ref).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from studio.synth.board import ChArUcoSpec
from studio.synth.planar import PlanarTarget
from studio.synth.truth import GroundTruth


def true_corners(gt: GroundTruth, recording: str, flash: int, camera: str, ids: np.ndarray) -> np.ndarray:
    """(N, 2) px: where camera's true model images the board's corners ``ids`` at ``flash``."""
    spec = ChArUcoSpec(**{k: v for k, v in gt.recordings[recording]["board"].items() if k != "type"})
    target = PlanarTarget(spec.width_mm, spec.height_mm, grid=2)
    pose = gt.recordings[recording]["board_poses"][flash]
    world = target.world((np.asarray(pose["R"]), np.asarray(pose["t"])), spec.corners_local()[ids])
    return gt.camera(camera).project(world)[0]


def true_rig_pose(gt: GroundTruth, camera: str, reference: str) -> tuple[np.ndarray, np.ndarray]:
    """The camera's true (R, t) in the reference camera's frame (x_cam = R·X_ref + t, mm)."""
    c, r = gt.camera(camera), gt.camera(reference)
    R = c.R @ r.R.T
    return R, c.t - R @ r.t


def rotation_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Angle (deg) of the rotation between two rotation matrices."""
    return float(np.degrees(np.linalg.norm(Rotation.from_matrix(Ra @ Rb.T).as_rotvec())))
