"""Procedural skin maps: units, ranges, anatomy, determinism and size independence."""

import numpy as np
import pytest

from studio.synth.face_layout import REGION_NAMES, mm_to_uv, uv_to_mm
from studio.synth.skin_maps import HEMOGLOBIN_RANGE, MELANIN_RANGE, make_skin_maps


@pytest.fixture(scope="module")
def maps():
    return make_skin_maps(512, seed=7)


def _mean(a, mask, thr=0.9):
    return float(a[mask > thr].mean())


def test_shapes_dtypes_and_ranges(maps):
    for name, a in maps.arrays().items():
        assert a.shape == (512, 512) and a.dtype == np.float32, name
        assert np.all(np.isfinite(a)), name
    assert MELANIN_RANGE[0] <= maps.melanin.min() and maps.melanin.max() <= MELANIN_RANGE[1]
    assert HEMOGLOBIN_RANGE[0] <= maps.hemoglobin.min() and maps.hemoglobin.max() <= HEMOGLOBIN_RANGE[1]
    assert set(maps.regions) == set(REGION_NAMES)
    for name, m in maps.regions.items():
        assert m.min() >= 0 and m.max() <= 1 and m.max() > 0.99, name
    skin = maps.regions["skin"] > 0.9
    # the bulk of the skin lies in the typical real-skin ranges
    assert 0.02 <= np.median(maps.melanin[skin]) <= 0.07
    assert 0.002 <= np.median(maps.hemoglobin[skin]) <= 0.018
    assert 0.9 < np.median(maps.detail[skin]) < 1.05


def test_anatomy(maps):
    r = maps.regions
    base_hb = _mean(maps.hemoglobin, r["forehead"])
    assert _mean(maps.hemoglobin, r["cheeks"]) > base_hb * 1.4
    assert _mean(maps.hemoglobin, r["nose"]) > base_hb * 1.3
    assert _mean(maps.hemoglobin, r["lips"]) > _mean(maps.hemoglobin, r["cheeks"])
    assert _mean(maps.melanin, r["lips"]) < _mean(maps.melanin, r["forehead"])
    assert _mean(maps.melanin, r["brows"]) > 3 * _mean(maps.melanin, r["forehead"])
    assert _mean(maps.specular, r["t_zone"]) > 1.8 * _mean(maps.specular, r["cheeks"])
    # pores are densest on the nose and cheeks: more dark detail there than on the forehead
    def dark(mask):
        return float((maps.detail[mask > 0.9] < 0.93).mean())
    assert dark(r["nose"]) > dark(r["forehead"])


def test_freckles_and_moles():
    plain = make_skin_maps(256, seed=3, freckles=0.0, moles=0)
    spotted = make_skin_maps(256, seed=3, freckles=2.0, moles=6)
    diff = spotted.melanin - plain.melanin
    assert diff.min() >= -1e-6
    cheeks = spotted.regions["cheeks"] > 0.5
    assert (diff[cheeks] > 0.01).mean() > 0.02          # freckles on the cheeks
    assert (spotted.melanin > 0.12).sum() > (plain.melanin > 0.12).sum() + 20  # moles, dark
    # everything but melanin is untouched (independent random streams)
    np.testing.assert_array_equal(plain.hemoglobin, spotted.hemoglobin)


def test_deterministic_and_seed_dependent():
    a = make_skin_maps(128, seed=11)
    b = make_skin_maps(128, seed=11)
    c = make_skin_maps(128, seed=12)
    for k in a.arrays():
        np.testing.assert_array_equal(a.arrays()[k], b.arrays()[k])
    assert not np.allclose(a.melanin, c.melanin)


def test_same_face_at_every_size():
    small = make_skin_maps(128, seed=5)
    big = make_skin_maps(512, seed=5)
    down = big.hemoglobin.reshape(128, 4, 128, 4).mean(axis=(1, 3))
    corr = np.corrcoef(down.ravel(), small.hemoglobin.ravel())[0, 1]
    assert corr > 0.95, corr


def test_uv_mm_round_trip():
    u = np.array([0.1, 0.5, 0.9])
    v = np.array([0.2, 0.6, 0.95])
    np.testing.assert_allclose(mm_to_uv(*uv_to_mm(u, v)), (u, v))


# speed: benchmarks/bench_skin_maps.py (no wall-clock limits in tests)


@pytest.mark.parametrize("kwargs, words", [
    ({"size": 4}, "size"), ({"size": 64.5}, "size"), ({"size": 64, "melanin_base": 0.0}, "melanin_base"),
    ({"size": 64, "hemoglobin_base": 0.5}, "hemoglobin_base"), ({"size": 64, "freckles": -1}, "freckles"),
])
def test_bad_input(kwargs, words):
    with pytest.raises(ValueError, match=words):
        make_skin_maps(seed=0, **kwargs)
