"""What the virtual rig's ground truth says the measurement should find (tests only).

Corners: the chart's patch-grid corners (chart mm, z = 0) through the recorded chart pose and
each camera's projection (with its lens distortion). Codes: each patch's linear value as the
renderer makes it — gains · irradiance at the patch centre (:func:`studio.synth.render.shade`)
· the white-balanced patch colour (:func:`studio.synth.scenes.chart_texture`'s convention) —
through the camera's tone curve. Radiance: irradiance at the patch centre (seen from the
multispectral camera) · reflectance · the light's spectrum.
"""

from __future__ import annotations

import cv2
import numpy as np

from studio.calibration.geometry import grid_corners_mm
from studio.core import library
from studio.core.charts import chart as get_chart
from studio.synth.render import shade
from studio.synth.truth import GroundTruth


def _pose(gt: GroundTruth, chart_name: str):
    p = gt.recordings[f"calibration-{chart_name}"]["pose"]
    return np.asarray(p["R"], float), np.asarray(p["t"], float)


def _world(R, t, points_mm):
    p = np.asarray(points_mm, float)
    return np.c_[p, np.zeros(len(p))] @ R.T + t


def corners(gt: GroundTruth, chart_name: str, camera: str) -> np.ndarray:
    """(4, 2) true px of the patch grid's corners (TL, TR, BR, BL as printed) in ``camera``."""
    R, t = _pose(gt, chart_name)
    return gt.camera(camera).project(_world(R, t, grid_corners_mm(get_chart(chart_name))))[0]


def _irradiance(R, t, chart_name, viewer_centre, lights) -> np.ndarray:
    pts = _world(R, t, get_chart(chart_name).patch_centres_mm())
    normal = np.broadcast_to(R @ np.array([0.0, 0.0, 1.0]), pts.shape)
    return shade(pts, normal, viewer_centre, lights)[0].astype(np.float64)


def codes(gt: GroundTruth, chart_name: str, camera: str) -> np.ndarray:
    """(P, 3) code values in [0, 1] the camera should record of each patch (noise-free)."""
    cam = gt.camera(camera)
    ch = get_chart(chart_name)
    light = library.illuminant(gt.data["rig"]["illuminant"])
    weights = cam.response * light[:, None]
    colours = ch.spectra @ (weights / weights.sum(axis=0, keepdims=True))
    R, t = _pose(gt, chart_name)
    linear = cam.gains[None, :] * _irradiance(R, t, chart_name, cam.centre, gt.lights)[:, None] * colours
    return cam.tone.encode(np.clip(linear, 0.0, 1.0))


def multispectral_geometry(gt: GroundTruth):
    g = gt.recordings["multispectral"]
    geo, pose = g["geometry"], g["chart_pose"]
    return (np.asarray(geo["K"], float), np.asarray(geo["R"], float), np.asarray(geo["t"], float),
            np.asarray(pose["R"], float), np.asarray(pose["t"], float))


def multispectral_corners(gt: GroundTruth, chart_name: str) -> np.ndarray:
    K, Rc, tc, R, t = multispectral_geometry(gt)
    pts = _world(R, t, grid_corners_mm(get_chart(chart_name)))
    px, _ = cv2.projectPoints(pts, cv2.Rodrigues(Rc)[0], tc, K, np.zeros(5))
    return px.reshape(-1, 2)


def multispectral_radiance(gt: GroundTruth, chart_name: str) -> np.ndarray:
    """(P, 33) true relative spectral radiance of each patch seen by the multispectral camera."""
    K, Rc, tc, R, t = multispectral_geometry(gt)
    light = library.illuminant(gt.data["rig"]["illuminant"])
    e = _irradiance(R, t, chart_name, -Rc.T @ tc, gt.lights)
    return e[:, None] * get_chart(chart_name).spectra * light[None, :]
