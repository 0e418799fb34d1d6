"""One camera's chart footage → its patch values: average the frames, find the chart, sample.

:func:`measure_camera` is an engine step (``ctx`` a :class:`studio.engine.Progress`, or None): it
reports progress while decoding and can be cancelled between frames. Its result is cached in the
session (:mod:`studio.calibration.cache`), keyed by the video's content, the chart, the frames
averaged, the corners given and :data:`VERSION`: an unchanged camera is not decoded again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from studio.calibration.cache import MeasurementCache
from studio.calibration.detection import ChartDetection, detect_chart, detection_from_corners
from studio.calibration.errors import CalibrationInputError, ChartFootageError
from studio.calibration.frames import average_frames, chart_video
from studio.calibration.sampling import sample_patches
from studio.core.charts import chart as get_chart
from studio.engine.progress import Progress, as_progress
from studio.session import Session

__all__ = ["ChartMeasurement", "measure_camera", "VERSION"]

#: version of the chart measurement (averaging, detection, sampling): bump it when what they
#: compute from the same footage changes, so cached measurements are made again
VERSION = 1


@dataclass
class ChartMeasurement:
    """A camera's patch values of one chart.

    ``codes``: (P, 3) trimmed-mean code values in [0, 1] (R, G, B) of the frame average, patches
    in the chart's order. ``std``: (P, 3) spatial std of the kept pixels of the frame average.
    ``temporal_std``: (P, 3) mean over the patch of the per-pixel std between frames (the
    noise of one frame; the noise of ``codes`` is far lower). ``n_pixels``: (P,) pixels per
    patch. ``n_frames``: frames averaged. ``flags``: (P,) "ok" | "saturated" | "dark" |
    "outside" (see :mod:`studio.calibration.sampling`). ``detection``: where the chart was.
    """

    camera: str
    chart: str
    codes: np.ndarray
    std: np.ndarray
    temporal_std: np.ndarray
    n_pixels: np.ndarray
    n_frames: int
    flags: list[str]
    detection: ChartDetection

    @property
    def ok(self) -> np.ndarray:
        return np.array([f == "ok" for f in self.flags])


def measure_camera(session: Session, camera_id: str, chart_name: str, *, manual=None, n_frames: int | None = None,
                   ctx: Progress | None = None, cache: bool = True) -> ChartMeasurement:
    """Measure ``chart_name``'s patches in ``camera_id``'s chart footage.

    ``manual``: a :class:`ChartDetection` (e.g. saved in the session) or (4, 2) clicked corners
    (TL, TR, BR, BL of the patch grid as printed, image px) — used instead of detection.
    ``n_frames``: frames to average (default all). ``ctx``: job context (progress, cancel).
    ``cache``: reuse (and store) the session's cached measurement of these inputs.
    Raises :class:`~studio.calibration.errors.ChartFootageError` (no or unreadable footage),
    :class:`~studio.calibration.errors.ChartNotFound` / :class:`~studio.calibration.errors.WrongChart`.
    """
    chart = get_chart(chart_name)
    video = chart_video(session, chart_name, camera_id)
    path = session.path(video.path)
    store = MeasurementCache(session, "chart", VERSION)
    subject = f"{camera_id}-{chart_name}"
    key = None
    if cache:
        key = store.key([video.path], _params(session, camera_id, chart_name, manual, n_frames))
        hit = store.load(subject, key)
        if hit is not None:
            as_progress(ctx).progress(1.0, f"{camera_id}: {chart_name} measured (cached)")
            return _from_cache(camera_id, chart_name, *hit)
    wrong_size = session.video_problems(camera_id, video, decode=False).get("resolution")
    if wrong_size:   # chart geometry and corners are in this camera's pixels: another size is another video
        raise ChartFootageError(f"chart footage of camera {camera_id}: {wrong_size}")
    ctx = as_progress(ctx)
    avg = average_frames(path, n_frames, camera=camera_id, ctx=ctx.subrange(0.0, 0.8))
    ctx.progress(0.85, f"{camera_id}: finding {chart_name}")
    if isinstance(manual, ChartDetection):
        detection = manual
    elif manual is not None:
        detection = detection_from_corners(manual, chart_name, avg.image_size, camera=camera_id)
    else:
        detection = detect_chart(avg.mean, chart_name, camera=camera_id)
    if tuple(detection.image_size) != avg.image_size:
        raise CalibrationInputError(f"the chart corners given for {camera_id} belong to a {detection.image_size[0]}×"
                                    f"{detection.image_size[1]} image, its footage is {avg.image_size[0]}×"
                                    f"{avg.image_size[1]}: click them again")
    samples = sample_patches(avg.mean, detection, chart)
    noise = sample_patches(avg.std, detection, chart, trim=0.0, saturated=np.inf, clip=np.inf, dark=-np.inf)
    ctx.progress(1.0, f"{camera_id}: {chart_name} measured")
    m = ChartMeasurement(camera_id, chart_name, samples.mean, samples.std, noise.mean, samples.n_pixels,
                         avg.n_frames, samples.flags, detection)
    if key is not None:
        store.save(subject, key, {"codes": m.codes, "std": m.std, "temporal_std": m.temporal_std,
                                  "n_pixels": m.n_pixels, "flags": np.array(m.flags, dtype=str)},
                   {"n_frames": int(m.n_frames), "detection": m.detection.to_dict()})
    return m


def _params(session: Session, camera_id: str, chart_name: str, manual, n_frames: int | None) -> dict:
    """What a chart measurement depends on besides the video's bytes (its cache key)."""
    if isinstance(manual, ChartDetection):
        corners = manual.to_dict()
    elif manual is not None:
        corners = np.asarray(manual, dtype=float).tolist()
    else:
        corners = None
    return {"camera": camera_id, "chart": chart_name, "n_frames": n_frames, "manual": corners,
            "resolution": list(session.manifest.rig.camera(camera_id).resolution)}


def _from_cache(camera_id: str, chart_name: str, arrays: dict, meta: dict) -> ChartMeasurement:
    return ChartMeasurement(camera_id, chart_name, arrays["codes"], arrays["std"], arrays["temporal_std"],
                            arrays["n_pixels"], int(meta["n_frames"]), [str(f) for f in arrays["flags"]],
                            ChartDetection.from_dict(meta["detection"]))
