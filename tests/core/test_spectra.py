"""The 33-band grid, resampling through colour-science, band averaging and spectral CSV files."""

import numpy as np
import pytest

from studio.core.spectra import (FINE_WAVELENGTHS, WAVELENGTHS, SpectralGridError, band_matrix,
                                 check_spectral, read_spectral_csv, resample, write_spectral_csv)


def test_grid_is_the_thesis_multispectral_bands():
    assert WAVELENGTHS.shape == (33,) and WAVELENGTHS[0] == 400 and WAVELENGTHS[-1] == 720
    assert np.all(np.diff(WAVELENGTHS) == 10)
    assert FINE_WAVELENGTHS[0] <= 390 and FINE_WAVELENGTHS[-1] >= 730


def test_resample_reproduces_a_smooth_spectrum_and_keeps_columns():
    wl = np.arange(380.0, 781.0, 5.0)
    values = np.stack([np.sin(wl / 60.0), np.exp(-((wl - 550) / 80) ** 2)], axis=1)
    out = resample(wl, values)
    assert out.shape == (33, 2)
    expected = np.stack([np.sin(WAVELENGTHS / 60.0), np.exp(-((WAVELENGTHS - 550) / 80) ** 2)], axis=1)
    np.testing.assert_allclose(out, expected, atol=1e-6)
    # irregular sampling goes through colour-science's cubic spline
    irregular = np.array([400, 415, 450, 480, 530, 560, 600, 650, 690, 720.0])
    out2 = resample(irregular, irregular / 1000.0)
    np.testing.assert_allclose(out2, WAVELENGTHS / 1000.0, atol=1e-6)


@pytest.mark.parametrize("wl, message", [
    (np.arange(0.4, 0.721, 0.01), "micrometres"),
    (np.arange(420.0, 721.0, 10.0), "cover"),
    (np.array([400.0, 500.0, 450.0, 720.0]), "increasing"),
])
def test_resample_refuses_wrong_units_and_gaps(wl, message):
    with pytest.raises(SpectralGridError, match=message):
        resample(wl, np.ones_like(wl))


def test_resample_extrapolates_only_when_asked():
    wl = np.arange(400.0, 681.0, 10.0)
    with pytest.raises(SpectralGridError):
        resample(wl, np.ones_like(wl))
    assert resample(wl, np.ones_like(wl), extrapolate_nm=40).shape == (33,)


def test_check_spectral_names_the_problem():
    with pytest.raises(SpectralGridError, match="33 bands"):
        check_spectral(np.ones((10, 31)), "camera response")
    assert check_spectral(np.ones((4, 33))).shape == (4, 33)


def test_band_matrix_averages_and_keeps_flat_spectra_flat():
    b = band_matrix()
    assert b.shape == (33, FINE_WAVELENGTHS.size)
    np.testing.assert_allclose(b @ np.ones(FINE_WAVELENGTHS.size), 1.0)
    # a line spectrum at 545 nm is shared by the 540 and 550 nm bands
    line = np.zeros(FINE_WAVELENGTHS.size)
    line[list(FINE_WAVELENGTHS).index(545.0)] = 1.0
    bands = b @ line
    assert set(np.flatnonzero(bands > 0)) == {14, 15}


def test_spectral_csv_round_trip_and_errors(tmp_path):
    path = tmp_path / "t.csv"
    write_spectral_csv(path, WAVELENGTHS, {"transmittance": np.linspace(0, 1, 33)}, ["Source: test"])
    wl, cols, comments = read_spectral_csv(path)
    np.testing.assert_allclose(wl, WAVELENGTHS)
    np.testing.assert_allclose(cols["transmittance"], np.linspace(0, 1, 33))
    assert comments == ["Source: test"]
    bad = tmp_path / "bad.csv"
    bad.write_text("nm,x\n400,1\n410,2\n")
    with pytest.raises(SpectralGridError, match="wavelength"):
        read_spectral_csv(bad)
    bad.write_text("wavelength_nm,x\n400,1\n410,abc\n")
    with pytest.raises(SpectralGridError, match="non-numeric"):
        read_spectral_csv(bad)
