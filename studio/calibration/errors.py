"""Errors of the chart measurement, each naming the camera, the file or the chart at fault and
what the supervisor can do about it (issue 5, "Bad input").

All derive from :class:`CalibrationInputError` (a :class:`ValueError`), so a caller — the CLI,
the review panel — can catch one type and show the message as it is.
"""

from __future__ import annotations

__all__ = ["CalibrationInputError", "ChartNotFound", "WrongChart", "ChartFootageError",
           "MultispectralDataError"]


class CalibrationInputError(ValueError):
    """Input the measurement cannot use; the message says what and what to do."""


class ChartNotFound(CalibrationInputError):
    """The detector found no chart (or only a poor one) in a camera's image."""

    def __init__(self, camera: str | None, chart: str, reason: str = ""):
        self.camera = camera
        self.chart = chart
        self.reason = reason
        where = camera or "the image"
        msg = f"chart {chart} not found in {where}"
        if reason:
            msg += f" ({reason})"
        super().__init__(msg + ": click the four corners in the calibration review")


class WrongChart(CalibrationInputError):
    """The image holds another chart than the one asked for (or none that matches)."""

    def __init__(self, camera: str | None, asked: str, found: str | None, reason: str = ""):
        self.camera = camera
        self.asked = asked
        self.found = found
        where = camera or "the image"
        what = f"it looks like {found}" if found else "its patches do not match that chart"
        msg = f"{where} was expected to show chart {asked}, but {what}"
        if reason:
            msg += f" ({reason})"
        super().__init__(msg + ": check which recording belongs to which chart, or click the four "
                               "corners in the calibration review")


class ChartFootageError(CalibrationInputError):
    """A camera's chart video is missing, unreadable or too short."""


class MultispectralDataError(CalibrationInputError):
    """The multispectral capture lacks a band or exposure, or an image or its calibration is bad."""
