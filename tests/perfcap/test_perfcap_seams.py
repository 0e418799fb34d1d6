"""Poisson seam blending and the contributing pair's hysteresis, on known textures."""

from __future__ import annotations

import numpy as np
from test_perfcap_flow import _look_at, _render
from test_perfcap_units import CENTRE, cap

from studio.perfcap.atlas import rasterize_atlas
from studio.perfcap.reference import build_reference
from studio.perfcap.seams import poisson_blend, texel_edges
from studio.perfcap.texture import TextureParams, texture_flash
from studio.reconstruct.cameras import Camera


def _seam_ratio(img, choice, size):
    """Mean squared log difference of 4-neighbours across the seam over that within a side."""
    g = np.log(img.reshape(size, size))
    c = choice.reshape(size, size)
    d = np.concatenate([(g[:, 1:] - g[:, :-1]).ravel(), (g[1:] - g[:-1]).ravel()]) ** 2
    across = np.concatenate([(c[:, 1:] != c[:, :-1]).ravel(), (c[1:] != c[:-1]).ravel()])
    return d[across].mean() / d[~across].mean()


def test_poisson_blending_hides_a_gain_step_and_keeps_the_interior():
    size = 96
    rows, cols = np.mgrid[:size, :size]
    rows, cols = rows.ravel(), cols.ravel()
    truth = 0.4 + 0.2 * np.sin(rows / 5.0) * np.cos(cols / 7.0)
    rng = np.random.default_rng(0)
    a = truth * (1 + 0.01 * rng.normal(size=truth.shape))
    b = 1.3 * truth * (1 + 0.01 * rng.normal(size=truth.shape))        # the other camera: 30 % brighter
    samples = np.stack([a, b])[:, :, None]
    choice = (cols >= size // 2).astype(int)
    raw = np.where(choice == 0, a, b)
    out = poisson_blend(samples, choice, texel_edges(rows, cols, size), decay_texels=8.0)[:, 0]
    assert _seam_ratio(raw, choice, size) > 10             # the step shows
    assert _seam_ratio(out, choice, size) < 1.2            # the target
    far = np.abs(cols - size // 2) > 40                      # ≥ 5 decay lengths from the seam
    np.testing.assert_allclose(out[far], raw[far], rtol=0.01)
    # an invalid texel stays invalid
    choice[0] = -1
    assert np.isnan(poisson_blend(samples, choice, texel_edges(rows, cols, size))[0, 0])


def _two_pairs() -> dict[str, Camera]:
    k = np.array([[700.0, 0, 160], [0, 700.0, 120], [0, 0, 1]])
    out = {}
    for pair, y in ((0, -40.0), (1, 40.0)):
        for cid, x, side in ((f"p{pair}l", -50.0, "left"), (f"p{pair}r", 50.0, "right")):
            r, t = _look_at(np.array([x, y, 0.0]), CENTRE - [0, 0, 100])
            out[cid] = Camera(cid, k, np.zeros(5), r, t, (320, 240), pair, side, side == "right")
    return out


def test_a_texel_keeps_its_pair_until_another_is_clearly_better():
    ref = build_reference(cap(resolution=48), np.zeros((1, 3)), atlas_size=96, hole_radius_mm=30)
    sampler = rasterize_atlas(ref)
    cams = _two_pairs()
    images = {c: _render(cam, ref.vertices, ref.faces, ref.vertices) for c, cam in cams.items()}
    for seams in ("poisson", "feather"):
        p = TextureParams(seams=seams, hysteresis=0.1)
        first = texture_flash(sampler, ref.vertices, cams, images, p)
        v = first.valid
        assert set(np.unique(first.contribution[v])) == {0, 1}
        again = texture_flash(sampler, ref.vertices, cams, images, p, previous=first.contribution)
        np.testing.assert_array_equal(again.contribution, first.contribution)   # nothing changed: no flip
        # everything assigned to pair 1 last flash: kept where pair 1 is within the hysteresis
        ones = np.where(v, 1, -1).astype(np.int16)
        held = texture_flash(sampler, ref.vertices, cams, images, p, previous=ones)
        assert (held.contribution[v] == 1).mean() > (first.contribution[v] == 1).mean() + 0.05
        assert (held.contribution[v] == 0).any()                                 # not where pair 0 is clearly better
        # the chromophore inputs are the contributing pair's own samples
        six = held.six()
        assert np.isfinite(six[v]).all() and six.shape[-1] == 6
