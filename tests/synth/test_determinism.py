"""Same seed → same files, byte for byte (threads and all); another seed → another subject."""

from __future__ import annotations

import hashlib

import numpy as np

from studio.synth.synthesize import synthesize


def _digest(folder):
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            out[str(p.relative_to(folder))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _describe_video_difference(a, b) -> str:
    """Where two videos of one camera differ: frame count, the first differing frame, the rows it
    differs in and by how much (8-bit codes) — what a failure needs to tell a renderer race (one
    camera, one flash band of rows) from an encoder or container difference (every frame)."""
    from studio.session.video import VideoReader

    with VideoReader(a) as ra, VideoReader(b) as rb:
        if len(ra) != len(rb):
            return f"{a.name}: {len(ra)} vs {len(rb)} frames"
        for k, (fa, fb) in enumerate(zip(ra.frames(), rb.frames())):
            d = np.abs(fa.astype(np.int16) - fb.astype(np.int16))
            if d.any():
                rows = np.flatnonzero(d.max(axis=(1, 2)))
                return (f"{a.name}: frame {k} of {len(ra)} first differs, rows {rows.min()}–{rows.max()} "
                        f"({rows.size} rows), max |Δ| {d.max()} codes, {np.count_nonzero(d)} values")
    return f"{a.name}: the decoded frames are equal (the difference is in the container or stream)"


def test_same_seed_same_bytes(tmp_path):
    kw = dict(frames=3, expressions=["joy"], calibration=False)
    a = synthesize(None, tmp_path / "a", "tiny", seed=11, **kw)
    b = synthesize(None, tmp_path / "b", "tiny", seed=11, **kw)
    c = synthesize(None, tmp_path / "c", "tiny", seed=12, **kw)
    da, db, dc = _digest(a.out), _digest(b.out), _digest(c.out)
    assert da.keys() == db.keys() and len(da) > 50
    differ = sorted(k for k in da if da[k] != db[k])
    assert not differ, "same seed, other bytes: " + "; ".join(
        _describe_video_difference(a.out / k, b.out / k) if k.endswith(".mp4") else k for k in differ)
    videos = [k for k in da if k.endswith(".mp4")]
    assert len(videos) == 8 and all(da[k] != dc[k] for k in videos)
