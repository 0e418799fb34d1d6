"""Filming one recording: flashes rendered in time order, composed into every camera's frames
through its rolling shutter, recorded by its sensor and encoded — streaming, frame by frame.

Memory stays constant whatever the take length: per camera only the frames a flash can still
reach (two or three) are held; frames are encoded as soon as no later flash can touch them.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from studio.session.video import VideoWriter
from studio.synth.cameras import VirtualCamera
from studio.synth.rig_script import TakeTiming
from studio.synth.render import FlashImage
from studio.synth.sensor import Sensor
from studio.synth.strobe import FrameComposer, ShutterTimeline

__all__ = ["camera_timeline", "film", "Filmed", "NOMINAL_RATE"]

#: the rate camcorders write in their files (their real clock differs by a few ppm)
NOMINAL_RATE = 29.97


def camera_timeline(cam: VirtualCamera, timing: TakeTiming, rng: np.random.Generator,
                    max_frames: int | None = None) -> ShutterTimeline:
    """When ``cam`` records during ``timing``: trigger + latency to stop trigger + latency."""
    start = timing.trigger + cam.latency
    stop = timing.stop_trigger + cam.latency + rng.normal(0.0, 0.004)
    frames = int(np.floor((stop - start) / cam.frame_period))
    if max_frames is not None:
        frames = min(frames, max_frames)
    if frames < 1:
        raise ValueError(f"recording {timing.name!r} is too short for camera {cam.id}")
    return ShutterTimeline(start, cam.frame_period, frames, cam.height, cam.readout, cam.frame_period)


@dataclass
class Filmed:
    """What filming a recording produced, per camera: its timeline and frame count."""

    timelines: dict[str, ShutterTimeline]
    flash_times: list[float]          # the strobe's flashes (numbered 0, 1, … from STROBE ON)
    aux_flash: int | None = None
    marks: list[float] = field(default_factory=list)   # sync-mark flashes (lit, not numbered)

    def frames(self, cam_id: str) -> int:
        return self.timelines[cam_id].frames


def film(scene, cameras: list[VirtualCamera], timing: TakeTiming, videos: dict[str, Path], seed: int,
         *, crf: int = 18, max_frames: int | None = None, scene_t0: float | None = None,
         on_flash: Callable[[int, float, dict[str, FlashImage], int | None], None] | None = None,
         aux_middle: bool = False,
         progress: Callable[[float, str], None] | None = None, workers: int = 2) -> Filmed:
    """Film ``scene`` with ``cameras`` over the recording ``timing``; write one video per camera.

    ``scene.render(cam, t)`` is called with scene time ``t = flash time − scene_t0`` (default:
    the first flash, STROBE ON). ``on_flash(index, flash_time, images, aux_index)`` sees every flash's
    images (for the ground truth; their ``linear`` is kept only within one flash of
    ``aux_index``, None elsewhere); with ``aux_middle`` the middle flash is rendered with auxiliary maps
    (its index is returned as ``aux_flash``).
    ``progress(fraction, message)`` is called per flash (it may raise to cancel). Cameras are
    rendered, recorded and encoded by ``workers`` threads (the kernels release the GIL);
    every camera keeps its own state and random stream, so the output does not depend on it.
    """
    if timing.strobe_on is None:
        raise ValueError(f"recording {timing.name!r} has no strobe: the virtual rig films under strobe only")
    t0 = timing.strobe_on if scene_t0 is None else scene_t0
    timelines, composers, sensors = {}, {}, {}
    for cam in cameras:
        rng = np.random.default_rng([int(seed), cam.number, 101])
        timelines[cam.id] = camera_timeline(cam, timing, rng, max_frames)
        composers[cam.id] = FrameComposer(timelines[cam.id], timing.width_s, shape=(cam.height, cam.width, 3))
        sensors[cam.id] = Sensor(cam, rng)
    first = min(tl.start for tl in timelines.values()) - max(c.frame_period for c in cameras) - timing.width_s
    until = max(composers[c.id].needs_flashes_until() for c in cameras)
    flashes = [t for t in timing.flash_times(until) if t >= first]
    marks = [t for t in timing.marks if first <= t <= until]
    # every flash lights the scene, the sync marks too; only the strobe's flashes are numbered
    events = sorted([(t, i) for i, t in enumerate(flashes)] + [(t, None) for t in marks])
    aux_flash = len(flashes) // 2 if aux_middle else None
    writers = {c.id: VideoWriter(videos[c.id], c.width, c.height, NOMINAL_RATE, crf=crf)
               for c in cameras}

    def camera_step(cam: VirtualCamera, tf: float, i: int | None) -> FlashImage:
        # one camera's whole path for one flash; each camera's state is touched by one thread
        img = scene.render(cam, tf - t0, want_aux=i is not None and i == aux_flash)
        for _, frame in composers[cam.id].add(tf, img.linear):
            writers[cam.id].write(sensors[cam.id].record(frame))
        if i is None or aux_flash is None or abs(i - aux_flash) > 1:
            img = FlashImage(None, img.depth, img.aux)  # only depth goes on: keep memory flat
        return img

    pool = ThreadPoolExecutor(max_workers=max(1, min(workers, len(cameras))), thread_name_prefix="camera")
    try:
        for n, (tf, i) in enumerate(events):
            if progress is not None:
                what = f"flash {i + 1}/{len(flashes)}" if i is not None else "sync mark"
                progress(n / max(len(events), 1), f"{timing.name}: {what}")
            scene.prepare(tf - t0)
            futures = {cam.id: pool.submit(camera_step, cam, tf, i) for cam in cameras}
            images = {cid: fut.result() for cid, fut in futures.items()}
            if on_flash is not None and i is not None:
                on_flash(i, tf, images, aux_flash)
        for cam in cameras:
            for _, frame in composers[cam.id].finish():
                writers[cam.id].write(sensors[cam.id].record(frame))
        for w in writers.values():
            w.close()
    except BaseException:
        pool.shutdown(wait=True, cancel_futures=True)
        for w in writers.values():
            w.abort()
        raise
    finally:
        pool.shutdown(wait=True)
    if progress is not None:
        progress(1.0, f"{timing.name}: done")
    return Filmed(timelines, flashes, aux_flash, marks)
