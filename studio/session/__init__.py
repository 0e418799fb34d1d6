"""The capture session on disk: manifest, takes, cameras, calibration captures, rig log, videos.

Qt-free. See :mod:`studio.session.manifest` for the folder layout and schema.
"""

from studio.session.manifest import (Artifact, BoardCapture, Calibration, Camera, ChartCapture,
                                     Light, Manifest, MultispectralCapture, MultispectralImage, Rig,
                                     SessionError, Take, Video, load_manifest, save_manifest)
from studio.session.session import Session
from studio.core.transfer import ToneCurve, tone_curve
from studio.session.video import VideoError, VideoReader, VideoWriter

__all__ = ["Artifact", "BoardCapture", "Calibration", "Camera", "ChartCapture", "Light", "Manifest",
           "MultispectralCapture", "MultispectralImage", "Rig", "SessionError", "Take", "Video",
           "load_manifest", "save_manifest", "Session", "ToneCurve", "tone_curve", "VideoError",
           "VideoReader", "VideoWriter"]
