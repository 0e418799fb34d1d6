"""The take model the take inspector binds (studio.app.take_view): flashes and maps of a processed
take, joint-estimate ROI time curves, playback — on the tiny shoot processed by ``studio run``."""

from __future__ import annotations

import numpy as np
import pytest
from perfcap_truth import FIGURES

from studio.app.take_view import Playback, Roi, TakeView, processed_takes
from studio.session import Session

pytestmark = pytest.mark.timeout(1800)  # the shared fixture renders and processes the shoot (minutes)


def face_window(tv: TakeView, size: int) -> Roi:
    """A size × size window of the atlas whose texels are all on the face through one pair in
    the reference flash (found from the files, not hard-coded)."""
    from scipy.ndimage import uniform_filter

    _, c = tv.textures(tv.reference_flash, tv.reference_take)
    best = None
    for pair in np.unique(c[c >= 0]):
        share = uniform_filter((c == pair).astype(float), size, mode="constant")
        i, j = np.unravel_index(np.argmax(share), share.shape)
        if best is None or share[i, j] > best[0]:
            best = (share[i, j], i - size // 2, j - size // 2)
    _, r0, c0 = best
    return Roi(f"{size}²", (int(r0), int(r0) + size), (int(c0), int(c0) + size))


@pytest.fixture(scope="module")
def takes(processed):
    shoot, _ = processed
    s = Session.open(shoot.session)
    return s, {t: TakeView(s, t) for t in processed_takes(s)}


def test_processed_takes_their_flashes_and_maps(takes):
    s, views = takes
    assert set(views) == {"neutral", "anger"}
    a = views["anger"]
    assert a.reference_take == "neutral" and a.flashes == sorted(a.flashes)
    assert {"delta_hemoglobin", "hemoglobin", "melanin", "clear", "filtered"} <= set(a.views())
    hb = a.load(a.flashes[-1], "hemoglobin")
    rgb = a.load(a.flashes[-1], "clear")
    assert hb.shape == rgb.shape[:2] == (a.atlas_size(), a.atlas_size())
    assert np.isfinite(hb).mean() > 0.05 and np.nanmedian(hb) > 0
    with pytest.raises(KeyError, match="no flash 999"):
        a.load(999, "hemoglobin")
    with pytest.raises(ValueError, match="studio perfcap"):
        TakeView(s, "nosuch")


def test_time_curves_by_the_joint_estimate_and_their_error_falls_with_the_region(takes):
    _, views = takes
    neutral, anger = views["neutral"], views["anger"]
    big = face_window(neutral, 32)
    small = Roi("8²", (big.rows[0] + 12, big.rows[0] + 20), (big.cols[0] + 12, big.cols[0] + 20))
    curve_big, curve_small = anger.roi_curve(big), anger.roi_curve(small)
    for c in (curve_big, curve_small):
        assert list(c["flashes"]) == anger.flashes and c["neutral"] == neutral.flashes
        assert np.all(np.isfinite(c["relative_change"])) and np.all(c["relative_change_sigma"] > 0)
    assert curve_big["texels"].min() > 4 * curve_small["texels"].max()
    # statistical σ of the hemoglobin per flash falls as the region grows (the consistent estimator)
    assert np.all(curve_big["hemoglobin_sigma"] < curve_small["hemoglobin_sigma"])
    # the neutral take against itself: flat within its uncertainty
    flat = neutral.roi_curve(big)
    assert np.all(np.abs(flat["relative_change"]) < 2 * flat["relative_change_sigma"] + 1e-9)
    FIGURES["take curves: anger Δhemoglobin % per flash, 32² ROI (±1σ)"] = [
        f"{100 * k:+.1f} ± {100 * s:.1f}" for k, s in zip(curve_big["relative_change"], curve_big["relative_change_sigma"])]
    FIGURES["take curves: neutral Δhemoglobin % per flash, 32² ROI (±1σ)"] = [
        f"{100 * k:+.1f} ± {100 * s:.1f}" for k, s in zip(flat["relative_change"], flat["relative_change_sigma"])]


def test_playback_scrubs_and_wraps():
    seen = []
    p = Playback([3, 4, 5])
    p.changed.connect(lambda i, f: seen.append((i, f)))
    p.seek(2)
    p.step()
    p.step(-1)
    p.seek(99)
    assert seen == [(2, 5), (0, 3), (2, 5)]
    assert p.flash == 5


def test_mesh_points_and_texels_map_to_each_other(takes):
    _, views = takes
    a = views["anger"]
    f = a.flashes[-1]
    roi = face_window(a, 16)
    rows = np.arange(*roi.rows)
    cols = np.arange(*roi.cols)
    back = []
    for r in rows[::5]:
        for c in cols[::5]:
            p = a.point_at_texel(f, int(r), int(c))
            assert p is not None
            r2, c2, d = a.texel_at_point(f, p)
            back.append((abs(r2 - r), abs(c2 - c), d))
    back = np.array(back)
    # a texel's point goes back to the texel of its nearest vertex: within a triangle's size
    assert np.median(back[:, :2].max(axis=1)) <= 2 and back[:, 2].max() < 3.0
    assert a.point_at_texel(f, 0, 0) is None or np.isfinite(a.point_at_texel(f, 0, 0)).all()
