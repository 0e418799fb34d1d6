"""A small but complete session on disk (real H.264 files) for the session tests."""

from __future__ import annotations

import numpy as np
import pytest

from studio.session import (Artifact, BoardCapture, Calibration, Camera, ChartCapture, Light,
                            Manifest, MultispectralCapture, MultispectralImage, Rig, Session, Take,
                            Video, VideoWriter)

W, H, FRAMES = 64, 48, 5


def make_rig() -> Rig:
    cams = []
    for pair in (1, 2):
        for side in ("left", "right"):
            n = 2 * (pair - 1) + (1 if side == "left" else 2)
            cams.append(Camera(f"cam{n}", n, pair, side, None if side == "left" else "longpass-475",
                               "test camcorder", (W, H), 29.97))
    return Rig("test rig", 29.97, cams, [Light(1, "key", "LED-B3", (0.0, 0.0, 900.0))],
               {"freq_hz": 29.97, "width_us": 2000, "phase_us": 0})


def write_video(path, frames=FRAMES, seed=0):
    rng = np.random.default_rng(seed)
    with VideoWriter(path, W, H, 29.97, crf=20) as w:
        for k in range(frames):
            w.write(rng.integers(0, 255, (H, W, 3), dtype=np.uint8))


@pytest.fixture
def session_dir(tmp_path):
    root = tmp_path / "session"
    rig = make_rig()
    videos = {}
    for c in rig.cameras:
        rel = f"takes/neutral/{c.id}.mp4"
        write_video(root / rel, seed=c.number)
        videos[c.id] = Video(rel, FRAMES)
    (root / "rig-log.jsonl").write_text('{"t":1.0,"mono":1.0,"kind":"take","action":"start","name":"neutral"}\n'
                                         '{"t":2.5,"mono":2.5,"kind":"take","action":"stop","name":"neutral"}\n')
    chart = "calibration/charts/cc24/cam1.mp4"
    write_video(root / chart, frames=3)
    (root / "calibration/multispectral").mkdir(parents=True)
    (root / "calibration/multispectral/b400.png").write_bytes(b"\x89PNG fake but readable")
    (root / "derived").mkdir()
    (root / "derived/notes.txt").write_text("x")
    m = Manifest("test", rig, [Take("neutral", "neutral", videos, 1.0, 2.5)],
                 Calibration([ChartCapture("colorchecker24", {"cam1": Video(chart, 3)})],
                             [MultispectralCapture("colorchecker24", "multispectral", 16,
                                                   [MultispectralImage(400.0, 10.0, "calibration/multispectral/b400.png")])],
                             [BoardCapture(1, {"type": "charuco"}, {"cam1": Video(chart, 3), "cam2": Video(chart, 3)})]),
                 [Artifact("notes", "text", "derived/notes.txt", step="test")], "rig-log.jsonl",
                 {"kind": "synthetic"})
    Session.create(root, m)
    return root
