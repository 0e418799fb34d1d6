"""Real damage to real videos, for provoking the sync flags (tests only).

Videos are decoded with the studio's reader and re-encoded with PyAV (libx264, BT.709 4:2:0, the
studio's own RGB → YUV conversion): a camera that dropped a frame, one that started late, a
recording filmed dark, a file damaged in the middle.
"""

from __future__ import annotations

from pathlib import Path

import av
import numpy as np

from studio.session.video import VideoReader, rgb_to_yuv420


def reencode(src: Path, dst: Path, frames: list[np.ndarray] | None = None, *, keep=None,
             keep_timestamps: bool = False) -> int:
    """Re-encode ``src`` into ``dst`` (may be the same file) with the frames ``keep(i)`` allows,
    or with ``frames`` (uint8 RGB) instead of the file's. ``keep_timestamps``: each kept frame keeps
    its original timestamp (a gap where frames were left out), else timestamps run on
    consecutively, as a camera that does not know it lost a frame writes them. Returns the count."""
    with VideoReader(src) as r:
        rate = r.frame_rate
        pics = frames if frames is not None else [r.read(i) for i in range(len(r))]
    idx = [i for i in range(len(pics)) if keep is None or keep(i)]
    tmp = dst.with_name(dst.name + ".tmp.mp4")
    with av.open(str(tmp), mode="w", format="mp4") as out:
        from fractions import Fraction

        s = out.add_stream("libx264", rate=Fraction(30000, 1001) if abs(rate - 29.97) < 0.01 else Fraction(rate))
        h, w = pics[0].shape[:2]
        s.width, s.height, s.pix_fmt = w, h, "yuv420p"
        s.options = {"crf": "18", "preset": "veryfast", "bf": "0", "g": "30"}
        cc = s.codec_context
        cc.colorspace, cc.color_primaries, cc.color_trc, cc.color_range = 1, 1, 1, 1
        for n, i in enumerate(idx):
            f = av.VideoFrame.from_ndarray(rgb_to_yuv420(np.ascontiguousarray(pics[i])), format="yuv420p")
            f.colorspace, f.color_range = 1, 1
            f.pts = i if keep_timestamps else n
            for p in s.encode(f):
                out.mux(p)
        for p in s.encode():
            out.mux(p)
    tmp.replace(dst)
    return len(idx)


def dark_copy(src: Path, dst: Path) -> int:
    """``dst``: as many frames as ``src``, every one the first (dark) frame of ``src``."""
    with VideoReader(src) as r:
        first = r.read(0)
        n = len(r)
    return reencode(src, dst, [first] * n)


def corrupt(path: Path, at: float = 0.5, size: int = 4096) -> None:
    """Overwrite ``size`` bytes at ``at`` (fraction) of the file with noise."""
    data = bytearray(path.read_bytes())
    i = int(len(data) * at)
    data[i:i + size] = np.random.default_rng(0).integers(0, 256, size, dtype=np.uint8).tobytes()
    path.write_bytes(bytes(data))


def _records(log: Path) -> list[str]:
    return log.read_text(encoding="utf-8").splitlines()


def _window(lines: list[str], recording: str) -> tuple[int, int]:
    import json

    start = stop = None
    for i, line in enumerate(lines):
        r = json.loads(line)
        if r.get("kind") == "take" and r.get("name") == recording:
            if r.get("action") == "start":
                start = i
            elif r.get("action") == "stop":
                stop = i
    assert start is not None and stop is not None, recording
    return start, stop


def _strobe_events(lines, a, b):
    import json

    out = []
    for i in range(a, b):
        r = json.loads(lines[i])
        if r.get("kind") == "rx" and r.get("type") == "event" and r.get("name") in ("STROBE ON", "STROBE OFF"):
            out.append((i, r))
    return out


def log_without_strobe(log: Path, recording: str) -> None:
    """The rig log as if the strobe had never run in ``recording`` (its STROBE ON/OFF removed)."""
    lines = _records(log)
    a, b = _window(lines, recording)
    drop = {i for i, _ in _strobe_events(lines, a, b)}
    log.write_text("\n".join(x for i, x in enumerate(lines) if i not in drop) + "\n", encoding="utf-8")


def log_without_mark(log: Path, recording: str, mark: int) -> None:
    """The rig log without the ``mark``-th sync mark of ``recording`` (0-based): the frames then
    hold light the log does not explain."""
    lines = _records(log)
    a, b = _window(lines, recording)
    ev = _strobe_events(lines, a, b)
    runs = [(ev[j][0], ev[j + 1][0]) for j in range(0, len(ev) - 1, 2)
            if ev[j][1]["name"] == "STROBE ON" and ev[j + 1][1]["fields"].get("pulses") == "1"]
    drop = set(runs[mark])
    log.write_text("\n".join(x for i, x in enumerate(lines) if i not in drop) + "\n", encoding="utf-8")


def log_with_extra_mark(log: Path, recording: str, t_us: int) -> None:
    """The rig log with one more single-pulse run at device time ``t_us`` in ``recording``: a
    flash the controller reports but no camera saw (the LED did not fire)."""
    import json

    lines = _records(log)
    a, b = _window(lines, recording)
    on = {"t": 0, "mono": 0, "kind": "rx", "type": "event", "name": "STROBE ON", "t_dev_us": t_us,
          "fields": {"t": str(t_us), "period_ns": "33368000", "width_ns": "2000000", "phase_ns": "8000", "count": "1"}}
    off = {"t": 0, "mono": 0, "kind": "rx", "type": "event", "name": "STROBE OFF", "t_dev_us": t_us + 2008,
           "fields": {"t": str(t_us + 2008), "pulses": "1", "reason": "count"}}
    lines[b:b] = [json.dumps(on), json.dumps(off)]
    log.write_text("\n".join(lines) + "\n", encoding="utf-8")
