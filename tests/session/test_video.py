"""H.264 writer and common reader: real files through PyAV, timestamps, seeks, linear frames."""

from __future__ import annotations

import numpy as np
import pytest

from studio.session import VideoError, VideoReader, VideoWriter, tone_curve
from studio.core.transfer import ToneCurve


def _frames(n, h=96, w=128):
    yy, xx = np.mgrid[0:h, 0:w]
    out = []
    for k in range(n):
        img = np.zeros((h, w, 3), np.uint8)
        img[..., 0] = (xx * 2) % 256
        img[..., 1] = (yy * 2 + 40) % 256
        img[..., 2] = 90
        img[20:40, 10 + 3 * k:30 + 3 * k] = (230, 200, 40)   # a moving patch identifies the frame
        out.append(img)
    return out


def test_write_decode_seek(tmp_path):
    frames = _frames(40)
    path = tmp_path / "v.mp4"
    with VideoWriter(path, 128, 96, 29.97, crf=14, gop=8) as w:
        for f in frames:
            w.write(f)
    with VideoReader(path) as r:
        assert len(r) == 40 and r.resolution == (128, 96)
        assert r.frame_rate == pytest.approx(30000 / 1001)
        np.testing.assert_allclose(np.diff(r.timestamps), 1001 / 30000, rtol=1e-6)
        assert r.timestamps[0] == 0.0
        # random access in any order lands on the right frame (the moving patch's position)
        for i in (17, 3, 39, 0, 25, 26, -1):
            a = r.read(i).astype(int)
            j = i % 40
            assert np.abs(a - frames[j]).mean() < 3.0, i
            others = [np.abs(a - frames[k]).mean() for k in range(40) if k != j]
            assert min(others) > np.abs(a - frames[j]).mean()
        seq = list(r.frames(10, 14))
        assert len(seq) == 4 and np.abs(seq[0].astype(int) - frames[10]).mean() < 3.0
        lin = r.read(5, "linear")
        assert lin.dtype == np.float32 and lin.shape == (96, 128, 3)
        np.testing.assert_allclose(lin, tone_curve("bt709").decode(r.read(5) / 255.0), atol=1e-6)
        with pytest.raises(IndexError, match="out of range"):
            r.read(40)


def test_atomic_and_abort(tmp_path):
    path = tmp_path / "v.mp4"
    with pytest.raises(RuntimeError):
        with VideoWriter(path, 64, 48, 25) as w:
            w.write(np.zeros((48, 64, 3), np.uint8))
            raise RuntimeError("crash mid-take")
    assert not path.exists() and list(tmp_path.iterdir()) == []
    with VideoWriter(path, 64, 48, 25) as w:
        w.write(np.zeros((48, 64, 3), np.uint8))
    assert path.exists()


def test_bad_input(tmp_path):
    with pytest.raises(VideoError, match="even"):
        VideoWriter(tmp_path / "odd.mp4", 63, 48, 25)
    with VideoWriter(tmp_path / "ok.mp4", 64, 48, 25) as w:
        with pytest.raises(VideoError, match=r"\(48, 64, 3\) uint8"):
            w.write(np.zeros((48, 64, 3), np.float32))
        w.write(np.zeros((48, 64, 3), np.uint8))
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"not a video at all" * 10)
    with pytest.raises(VideoError, match="not a readable video"):
        VideoReader(junk)
    with pytest.raises(VideoError, match="no such video"):
        VideoReader(tmp_path / "none.mp4")
    with pytest.raises(VideoError, match="no frames"):
        with VideoWriter(tmp_path / "empty.mp4", 64, 48, 25):
            pass


def test_tone_curves():
    x = np.linspace(0, 1, 101)
    for name in ("bt709", "srgb", "linear"):
        c = tone_curve(name)
        np.testing.assert_allclose(c.decode(c.encode(x)), x, atol=1e-9)
    assert tone_curve("bt709").encode(0.18) == pytest.approx(0.409, abs=1e-3)  # BT.709 mid grey
    table = ToneCurve.from_table(np.sqrt(np.linspace(0, 1, 257)), "sqrt")
    np.testing.assert_allclose(table.decode(table.encode(x)), x, atol=2e-3)
    assert ToneCurve.from_dict(table.to_dict()).name == "sqrt"
    with pytest.raises(ValueError, match="strictly increasing"):
        ToneCurve.from_table([0.0, 0.5, 0.5, 1.0])
    with pytest.raises(ValueError, match="unknown tone curve"):
        tone_curve("gamma3")


def test_a_garbled_h264_payload_is_a_video_error_naming_the_file(tmp_path):
    """Issue 14 §4: a damaged payload in an intact container raised FFmpeg's own
    ``av.error.InvalidDataError`` out of the reader; every caller handles VideoError."""
    from faults_support import garble_h264

    path = tmp_path / "cam2.mp4"
    with VideoWriter(path, 128, 96, 29.97, gop=8) as w:
        for f in _frames(12):
            w.write(f)
    garble_h264(path)
    with VideoReader(path) as r:                 # the container still opens and lists its frames
        assert len(r) == 12 and r.resolution == (128, 96)
        with pytest.raises(VideoError, match=r"cam2\.mp4: frame 0 could not be decoded: the video data is damaged"):
            r.read(0)
        with pytest.raises(VideoError, match="damaged"):
            list(r.frames())
