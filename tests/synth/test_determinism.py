"""Same seed → same files, byte for byte (threads and all); another seed → another subject."""

from __future__ import annotations

import hashlib

from studio.synth.synthesize import synthesize


def _digest(folder):
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            out[str(p.relative_to(folder))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def test_same_seed_same_bytes(tmp_path):
    kw = dict(frames=3, expressions=["joy"], calibration=False)
    a = synthesize(None, tmp_path / "a", "tiny", seed=11, **kw)
    b = synthesize(None, tmp_path / "b", "tiny", seed=11, **kw)
    c = synthesize(None, tmp_path / "c", "tiny", seed=12, **kw)
    da, db, dc = _digest(a.out), _digest(b.out), _digest(c.out)
    assert da.keys() == db.keys() and len(da) > 50
    assert da == db
    videos = [k for k in da if k.endswith(".mp4")]
    assert len(videos) == 8 and all(da[k] != dc[k] for k in videos)
