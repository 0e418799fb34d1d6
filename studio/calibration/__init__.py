"""Radiometric calibration, measurement side (issue 5 §1): chart footage → patch values, the
multispectral capture → patch radiance and the light. No Qt (``tests/test_architecture.py``).

* :mod:`~studio.calibration.frames` — average a camera's chart frames (code values, per-pixel std)
* :mod:`~studio.calibration.detection` — find the chart (OpenCV mcc, oriented and checked
  against the chart's spectra) or take four clicked corners; :class:`ChartDetection`
* :mod:`~studio.calibration.refine` — sub-pixel corners by template alignment (ECC)
* :mod:`~studio.calibration.sampling` — trimmed patch means, spread, flags
* :mod:`~studio.calibration.multispectral` — Robertson HDR merge, patch radiance, light spectrum
* :mod:`~studio.calibration.measure` — :func:`measure_camera`, one camera end to end
* :mod:`~studio.calibration.errors` — the clear-message error types
"""

from studio.calibration.detection import ChartDetection, detect_chart, detection_from_corners
from studio.calibration.errors import (CalibrationInputError, ChartFootageError, ChartNotFound,
                                       MultispectralDataError, WrongChart)
from studio.calibration.frames import FrameAverage, average_frames, chart_video_path
from studio.calibration.measure import ChartMeasurement, measure_camera
from studio.calibration.multispectral import (MultispectralCube, PatchRadiance, light_spectrum, load_cube,
                                              measure_multispectral, merge_robertson)
from studio.calibration.sampling import PatchSamples, sample_patches

__all__ = ["ChartDetection", "detect_chart", "detection_from_corners", "CalibrationInputError",
           "ChartFootageError", "ChartNotFound", "MultispectralDataError", "WrongChart", "FrameAverage",
           "average_frames", "chart_video_path", "ChartMeasurement", "measure_camera", "MultispectralCube",
           "PatchRadiance", "light_spectrum", "load_cube", "measure_multispectral", "merge_robertson",
           "PatchSamples", "sample_patches"]
