"""A stereo pair's calibrated frame for the inspector: the way from an accepted calibration to maps.

:func:`pair_frame` (an engine step) builds the pair's six-primary model from its two accepted
radiometric calibrations (:func:`studio.calibration.pipeline.pair_model`), reads one frame of a take
from both cameras, decodes each through its *calibrated* tone curve to linear values (the model's
units), and registers the filtered camera's image onto the clear one's with OpenCV's ECC alignment
(Evangelidis & Psarakis 2008, ``cv2.findTransformECC``, a homography). That is an image-space
preview: a homography aligns the face only where it is nearly planar at the pairs' 110 mm
baseline, and pixels the warp leaves empty are masked (NaN). Per-texel maps in UV need the
reconstruction's textures; the inspector takes those the same way once they exist.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from studio.engine.progress import Progress, as_progress

__all__ = ["PairFrame", "pair_frame", "default_frame"]


@dataclass
class PairFrame:
    pixels: np.ndarray        # (H, W, 6) float32 linear: clear RGB, filtered RGB (NaN outside the warp)
    model: object             # studio.core.primaries.SixPrimaryModel of the pair
    source: str               # what the pixels are, for the inspector's caption
    alignment: float          # ECC correlation of the registered images (1 = identical)
    saturation: float         # linear value of code 1.0 (the clip level), lowest of the six channels


def default_frame(session, take: str, camera: str | None = None, samples: int = 15) -> int:
    """The brightest of ``samples`` frames spread over a take (its first camera's video, or
    ``camera``'s): a frame lit by the strobe. The take begins and ends dark (lead-in, sync marks,
    tail), so a fixed frame — the middle, say — can be a dark one when the take is short."""
    from studio.session.video import VideoReader

    t = session.manifest.take(take)
    cam = camera if camera in t.videos else next(iter(t.videos))
    n = min(v.frames for v in t.videos.values())
    if n <= 1:
        return 0
    with VideoReader(session.path(t.videos[cam].path)) as reader:
        n = min(n, len(reader))
        candidates = sorted({int(round(x)) for x in np.linspace(0, n - 1, min(samples, n))})
        # reading in order: a seek per sample in an H.264 file is a decode from its keyframe
        levels = {i: float(reader.read(i).mean()) for i in candidates}
    return max(levels, key=levels.get)


def _synced_flash(session, take: str, left: str, right: str):
    """(flash, [left, right] linear (H, W, 3) float32) of the take's middle flash that both cameras
    recorded whole, from the strobe sync (studio sync); None when the take is not synced."""
    from studio.sync.errors import SyncError, SyncNotFoundError
    from studio.sync.reader import FlashReader

    try:
        reader = FlashReader(session)
        if take not in reader.recordings() or not {left, right} <= set(reader.cameras(take)):
            return None
        flashes = reader.flashes(take)
        if not flashes:
            return None
        flash = flashes[len(flashes) // 2]
        return flash, [reader.image(take, flash, c).linear for c in (left, right)]
    except (SyncError, SyncNotFoundError, FileNotFoundError, ValueError):
        return None


def pair_frame(ctx: Progress | None, root: str | Path, pair: int, take: str, frame: int | None = None) -> PairFrame:
    """Engine step: pair ``pair``'s frame ``frame`` of ``take`` (default: a lit one), linear and
    registered, with the pair's calibrated model. ``ValueError`` names what is missing (no
    footage, calibrations not accepted)."""
    import cv2

    from studio.calibration import store
    from studio.calibration.pipeline import pair_model
    from studio.session import Session
    from studio.session.video import VideoReader

    ctx = as_progress(ctx)
    session = Session.open(root, check_files=False)
    pairs = session.manifest.rig.pairs()
    if pair not in pairs:
        raise ValueError(f"the rig has no pair {pair}; pairs: {', '.join(map(str, pairs))}")
    left, right = pairs[pair]
    t = session.manifest.take(take)
    missing = [c.id for c in (left, right) if c.id not in t.videos]
    if missing:
        raise ValueError(f"take {take} has no footage from {', '.join(missing)} (import it first)")
    ctx.progress(0.05, f"pair {pair}: calibrated model")
    model = pair_model(session, pair)
    linear, clips = [], []
    synced = _synced_flash(session, take, left.id, right.id) if frame is None else None
    if synced is not None:   # one instant for both cameras: the middle flash, assembled
        flash, linear = synced
        where = f"flash {flash} (assembled from the synced frames)"
    else:
        # without a sync the two cameras' frame k are not one instant (they start apart): the
        # brightest frame of each camera's own video, or the frame asked for
        where = f"frame {frame}" if frame is not None else "each camera's brightest frame (take not synced)"
        for k, cam in enumerate((left, right)):
            idx = default_frame(session, take, cam.id) if frame is None else int(frame)
            ctx.progress(0.2 + 0.3 * k, f"{cam.id}: frame {idx}")
            tone = store.load_calibration(session, cam.id).tone_curve()
            with VideoReader(session.path(t.videos[cam.id].path)) as reader:
                code = reader.read(min(idx, len(reader) - 1)).astype(np.float64) / 255.0
            linear.append(tone.decode(code).astype(np.float32))
    for cam in (left, right):
        tone = store.load_calibration(session, cam.id).tone_curve()
        clips.append(float(np.min(tone.decode(np.ones((1, 3))))))
    ctx.progress(0.8, "registering the filtered camera onto the clear one (ECC)")
    grey = [cv2.GaussianBlur(np.clip(im.mean(axis=2), 0, None) ** (1 / 2.2), (0, 0), 1.5) for im in linear]
    warp = np.eye(3, dtype=np.float32)
    try:
        corr, warp = cv2.findTransformECC(grey[0], grey[1], warp, cv2.MOTION_HOMOGRAPHY,
                                          (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 200, 1e-6), None, 5)
    except cv2.error as exc:
        raise ValueError(f"pair {pair}: the two cameras' frames could not be registered ({exc}); "
                         "choose a frame where the face is lit") from None
    h, w = grey[0].shape
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    filtered = cv2.warpPerspective(linear[1], warp, (w, h), flags=flags, borderMode=cv2.BORDER_CONSTANT,
                                   borderValue=(np.nan, np.nan, np.nan))
    pixels = np.concatenate([linear[0], filtered], axis=2)
    ctx.progress(1.0, "pair frame ready")
    return PairFrame(pixels, model, f"{session.manifest.name}: pair {pair} ({left.id} + {right.id}), take {take}, "
                     f"{where} — image space, filtered view registered by ECC (ρ = {corr:.3f})",
                     float(corr), min(clips))
