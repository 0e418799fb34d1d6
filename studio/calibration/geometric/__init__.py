"""Geometric calibration of the rig's cameras from ChArUco board footage (thesis §5.4).

- :mod:`.detect` — ChArUco corners per frame (OpenCV 5 ``CharucoDetector.detectBoard``);
- :mod:`.intrinsics` — :func:`calibrate_camera` / :func:`calibrate_detections`: K and the
  distortion model chosen on held-out views, outlier views rejected with reasons, 1σ;
- :mod:`.extrinsics` — every camera in one rig frame (stereoCalibrate links + bundle adjustment);
- :mod:`.pipeline` — the engine step over a session (``studio calibrate geometric``);
- :mod:`.store` — what is stored and how every later stage reads it (:class:`CameraGeometry`,
  :func:`load_rig_geometry`).
"""

from studio.calibration.geometric.intrinsics import IntrinsicsResult, TooFewViews, calibrate_camera
from studio.calibration.geometric.store import (CameraGeometry, GeometryStoreError, load_camera_geometry,
                                                load_rig_geometry, save_camera_geometry)

__all__ = ["CameraGeometry", "GeometryStoreError", "IntrinsicsResult", "TooFewViews", "calibrate_camera",
           "load_camera_geometry", "load_rig_geometry", "save_camera_geometry"]
