"""Strobe synchronisation measured against the virtual rig's truth (tests and benchmarks only:
the pipeline never reads the truth).

* :func:`clock_errors` — per recording and camera the fitted clock minus the true timeline;
* :func:`flash_audit` — flashes each camera recorded whole (from its true timeline) against the
  ones the sync reports: found, missed, invented;
* :func:`reference_error` — an assembled frame against the truth's global-shutter reference image
  of the same flash, on the face, with a seam measure at the split row.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from studio.sync.tone import CameraTone
from studio.synth.truth import GroundTruth


def truth_tones(gt: GroundTruth) -> dict[str, CameraTone]:
    """Every camera's true tone curve as a :class:`CameraTone` (true linear = the reference's)."""
    codes = np.arange(256) / 255.0
    out = {}
    for cid, cam in gt.cameras.items():
        lut = np.repeat(cam.tone.decode(codes)[:, None], 3, axis=1).astype(np.float32)
        out[cid] = CameraTone(cid, lut, "truth")
    return out


@dataclass
class ClockError:
    recording: str
    camera: str
    start_us: float
    period_ppm: float
    readout_us: float
    start_sigma_us: float


def clock_errors(sync, gt: GroundTruth) -> list[ClockError]:
    """Fitted minus true: start (µs), frame period (ppm), readout (µs), for every synced camera."""
    out = []
    for rec, rs in sync.recordings.items():
        if rec not in gt.recordings:
            continue
        for cam, c in rs.cameras.items():
            if not c.synced:
                continue
            tl = gt.timeline(rec, cam)
            out.append(ClockError(rec, cam, (c.start_s - tl.start) * 1e6, (c.frame_period_s / tl.frame_period - 1) * 1e6,
                                  (c.readout_s - tl.readout) * 1e6, (c.start_sigma_s or np.nan) * 1e6))
    return out


def recorded_flashes(gt: GroundTruth, rec: str, cam: str, frames: int | None = None, first: int = 0) -> set[int]:
    """Flashes the camera's file frames ``first`` … ``first + frames − 1`` hold whole (truth)."""
    tl = gt.timeline(rec, cam)
    n = tl.frames if frames is None else frames
    w = gt.flash_width(rec)
    out = set()
    for f, t in enumerate(gt.flash_times(rec)):
        cover = np.zeros(tl.rows)
        for k in tl.frames_touched(t, w):
            if first <= k < first + n:
                cover += tl.weights(k, t, w)
        if cover.min() > 0.999:
            out.add(f)
    return out


def flash_audit(sync, gt: GroundTruth) -> dict[str, int]:
    """Totals over every (recording, camera): flashes recorded whole (truth), found, missed,
    invented (reported but not recorded whole, or not a flash of the recording)."""
    tot = {"recorded": 0, "found": 0, "missed": 0, "invented": 0}
    for rec, rs in sync.recordings.items():
        if rec not in gt.recordings:
            continue
        for cam, c in rs.cameras.items():
            truth = recorded_flashes(gt, rec, cam)
            got = set(c.flashes)
            tot["recorded"] += len(truth)
            tot["found"] += len(truth & got)
            tot["missed"] += len(truth - got)
            tot["invented"] += len(got - truth)
    return tot


@dataclass
class ReferenceError:
    """``median_rel`` median |Δ|/value on the face (after ``scale``, one factor per channel: 1 with
    the true tone curve); ``median_bias`` median signed Δ/value; ``noise_rel`` the same statistic
    for one frame's rows that hold the flash whole (what noise alone gives); ``seam`` the largest
    departure of a ramp row's median ratio from the other rows' (noisy: a row has few face
    pixels); ``band`` the median ratio over all the ramp rows' face pixels minus that over the rows
    holding the flash whole (the seam's systematic part, 0 = no seam)."""

    median_rel: float
    median_bias: float
    noise_rel: float
    seam: float
    band: float
    scale: np.ndarray
    split_row: float | None


def reference_error(frame, gt: GroundTruth, take: str, camera: str, fit_scale: bool) -> ReferenceError:
    """Compare an assembled :class:`studio.sync.FlashFrame` of the take's reference flash with the
    truth's reference image (module docstring). ``fit_scale``: allow one gain per channel (a
    calibration without RAW knows linear values only up to it)."""
    ref = gt.reference(take, camera)
    R = np.stack([ref["R"], ref["G"], ref["B"]], axis=-1).astype(np.float64)
    face = (ref["depth"] > 0) & (R.min(axis=-1) > 0.01)
    x = frame.linear.astype(np.float64)
    if fit_scale:
        scale = np.array([np.sum(x[..., c][face] * R[..., c][face]) / np.sum(x[..., c][face] ** 2) for c in range(3)])
    else:
        scale = np.ones(3)
    xs = x * scale
    rel = (xs - R) / R
    med = float(np.median(np.abs(rel[face])))
    bias = float(np.median(rel[face]))
    rows = np.arange(R.shape[0])
    full = frame.purity > 0.999
    ramp = (frame.purity < 0.98)
    # per-row median ratio on the face: a seam is a band of rows that reads brighter or darker
    ratio = np.full(R.shape[0], np.nan)
    for y in rows:
        m = face[y]
        if m.sum() >= 10:
            ratio[y] = np.median((xs[y][m] / R[y][m]).ravel())
    base = np.nanmedian(ratio[full]) if np.isfinite(ratio[full]).any() else np.nan
    seam = float(np.nanmax(np.abs(ratio[ramp] - base))) if np.isfinite(ratio[ramp]).any() else 0.0
    noise = float(np.median(np.abs(rel[face & full[:, None]]))) if (face & full[:, None]).any() else np.nan
    q = xs / np.where(R > 0, R, np.nan)
    in_ramp, in_full = face & ramp[:, None], face & full[:, None]
    band = float(np.median(q[in_ramp]) - np.median(q[in_full])) if in_ramp.any() and in_full.any() else 0.0
    return ReferenceError(med, bias, noise, seam, band, scale, frame.split_row)
