"""Geometric calibration of the rig's cameras from ChArUco board footage (thesis §5.4).

What is stored and how every later stage reads it: :mod:`studio.calibration.geometric.store`
(:class:`CameraGeometry`, :func:`load_rig_geometry`).
"""

from studio.calibration.geometric.store import (CameraGeometry, GeometryStoreError, load_camera_geometry,
                                                load_rig_geometry, save_camera_geometry)

__all__ = ["CameraGeometry", "GeometryStoreError", "load_camera_geometry", "load_rig_geometry",
           "save_camera_geometry"]
