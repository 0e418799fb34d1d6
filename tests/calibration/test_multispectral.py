"""The multispectral capture: HDR merge, patch radiance and the light, against the ground truth."""

from __future__ import annotations

import copy
import time

import numpy as np
import pytest
import calibration_truth as T
from calibration_figures import FIGURES

from studio.calibration import MultispectralDataError, measure_multispectral, merge_robertson
from studio.calibration.multispectral import robertson_weight
from studio.core import library
from studio.session import Session
from studio.core.charts import CHART_NAMES


@pytest.fixture(scope="module")
def radiance(session):
    out = {}
    for name in CHART_NAMES:
        t = time.perf_counter()
        out[name] = measure_multispectral(session, name)
        FIGURES[f"measure_multispectral {name} (s)"] = round(time.perf_counter() - t, 2)
    return out


def test_robertson_merge_recovers_a_linear_scene():
    rng = np.random.default_rng(0)
    x = rng.uniform(0.01, 30.0, (40, 50))                     # DN per ms
    t = np.array([4.0, 16.0, 64.0])
    z = np.clip(np.rint(x[None] * t[:, None, None]), 0, 4095)  # clipped where x·t > 4095
    est, clipped = merge_robertson(z, t, 4095)
    assert not clipped.any()
    np.testing.assert_allclose(est, x, rtol=0.02, atol=0.5 / 64)  # quantisation of the best exposure
    # the long exposure dominates where it is not clipped; clipped values get no weight
    assert robertson_weight(np.array([4095.0, 4014.0, 0.0]), 4095).tolist() == [0.0, 0.0, 0.0]
    est2, clipped2 = merge_robertson(np.full((3, 2, 2), 4095.0), t, 4095)
    assert clipped2.all() and np.allclose(est2, 4095 / 4.0)


@pytest.mark.parametrize("name", CHART_NAMES)
def test_patch_radiance_is_proportional_to_the_true_radiance(radiance, truth, name):
    r = radiance[name]
    true = T.multispectral_radiance(truth, name)
    ok = r.ok
    assert r.radiance.shape == true.shape == (len(true), 33) and ok.sum() >= 0.9 * len(ok)
    k = np.sum(r.radiance[ok] * true[ok]) / np.sum(true[ok] ** 2)  # relative units: one scale
    rel = np.abs(r.radiance[ok] / (k * true[ok]) - 1)
    corner_err = np.linalg.norm(r.detection.corners - T.multispectral_corners(truth, name), axis=1)
    FIGURES[f"multispectral {name}: radiance relative error median / p95"] = \
        f"{np.median(rel):.4f} / {np.percentile(rel, 95):.4f} (scale {k:.4f})"
    FIGURES[f"multispectral {name}: detection {r.detection.method}, corner error px max"] = f"{corner_err.max():.2f}"
    assert np.median(rel) < 0.01 and np.percentile(rel, 95) < 0.03
    assert corner_err.max() < 1.0


@pytest.mark.parametrize("name", CHART_NAMES)
def test_light_spectrum_matches_the_true_illuminant(radiance, truth, name):
    r = radiance[name]
    true = library.illuminant(truth.data["rig"]["illuminant"])    # 1 at 560 nm, as r.light
    rel = np.abs(r.light / true - 1)
    FIGURES[f"multispectral {name}: light spectrum relative error median / max"] = \
        f"{np.median(rel):.4f} / {rel.max():.4f} (from patches {r.light_patches})"
    assert r.light.shape == (33,) and len(r.light_patches) >= 2
    assert rel.max() < 0.02


def _without(session: Session, chart: str, keep) -> Session:
    m = copy.deepcopy(session.manifest)
    cap = next(c for c in m.calibration.multispectral if c.chart == chart)
    cap.images = [im for im in cap.images if keep(im)]
    return Session(m, session.root)


def test_a_missing_band_or_exposure_is_named(session):
    no_550 = _without(session, "sg140", lambda im: im.band_nm != 550.0)
    with pytest.raises(MultispectralDataError, match="sg140 lacks band.*550 nm.*recapture"):
        measure_multispectral(no_550, "sg140")
    first = {}

    def drop_one(im):  # the shortest exposure of 610 nm
        return not (im.band_nm == 610.0 and first.setdefault("t", im.exposure_ms) == im.exposure_ms)
    short = _without(session, "colorchecker24", drop_one)
    with pytest.raises(MultispectralDataError, match=r"every band needs 3 exposures, but 610 nm has 2"):
        measure_multispectral(short, "colorchecker24")
    m = copy.deepcopy(session.manifest)
    m.calibration.multispectral = [c for c in m.calibration.multispectral if c.chart != "sg140"]
    with pytest.raises(MultispectralDataError, match="no multispectral capture of chart sg140"):
        measure_multispectral(Session(m, session.root), "sg140")
    m = copy.deepcopy(session.manifest)
    m.calibration.multispectral[0].calibration = None
    with pytest.raises(MultispectralDataError, match="no factory calibration"):
        measure_multispectral(Session(m, session.root), m.calibration.multispectral[0].chart)


def test_a_missing_image_file_is_named(session, tmp_path):
    m = copy.deepcopy(session.manifest)
    cap = m.calibration.multispectral[0]
    cap.images[5].path = "calibration/multispectral/nowhere.png"
    with pytest.raises(MultispectralDataError, match="nowhere.png is missing"):
        measure_multispectral(Session(m, session.root), cap.chart)


def test_manual_corners_for_the_multispectral_image(session, truth, radiance):
    clicks = T.multispectral_corners(truth, "colorchecker24")
    r = measure_multispectral(session, "colorchecker24", manual=clicks)
    assert r.detection.method == "manual"
    np.testing.assert_allclose(r.radiance, radiance["colorchecker24"].radiance, rtol=0.01)


def test_band_flags_mark_clipped_and_dark_bands(session, radiance):
    from studio.calibration.multispectral import DARK_DN, load_cube, patch_radiance

    cube = load_cube(session, "colorchecker24")
    det = radiance["colorchecker24"].detection
    cube.saturated[3] = True                  # 430 nm clipped at every exposure
    cube.dn_longest[20] = DARK_DN / 2         # 600 nm: too few DN even at the longest exposure
    _, _, flags = patch_radiance(cube, det)
    assert set(flags[:, 3]) == {"saturated"} and set(flags[:, 20]) == {"dark"}
    assert set(flags[:, 10]) == {"ok"}
