"""The science CLI for real: ``python -m studio`` in a subprocess, files in and out."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from studio.core.images import read_image, write_image


def studio(*args, check=True):
    proc = subprocess.run([sys.executable, "-m", "studio", *map(str, args)], capture_output=True,
                          text=True, timeout=300)
    if check and proc.returncode != 0:
        raise AssertionError(f"studio {' '.join(map(str, args))} failed ({proc.returncode}):\n{proc.stderr}")
    return proc


def test_chromophores_on_a_texture_pair_from_disk(tmp_path):
    from studio.core.primaries import SixPrimaryModel
    from studio.synth.sample_texture import make_sample

    sample = make_sample(96)
    write_image(tmp_path / "clear.exr", sample.frames["neutral"][..., :3])
    write_image(tmp_path / "filtered.exr", sample.frames["neutral"][..., 3:])
    sample.model.save(tmp_path / "pair.json")
    out = studio("chromophores", tmp_path / "clear.exr", tmp_path / "filtered.exr", "--model",
                 tmp_path / "pair.json", "--out", tmp_path / "maps", "--quiet")
    summary = json.loads(out.stdout)
    assert summary["mode"] == "six" and summary["solved"] == 96 * 96
    hb = read_image(tmp_path / "maps" / "hemoglobin.exr").pixels[..., 0]
    truth = sample.truth["neutral"]["hemoglobin"]
    assert np.median(np.abs(hb - truth) / truth) < 0.15
    index = json.loads((tmp_path / "maps" / "maps.json").read_text())
    assert index["maps"]["hemoglobin"]["units"].startswith("volume fraction")
    assert SixPrimaryModel.from_dict(index["provenance"]["model"]).name == sample.model.name


def test_chromophores_delta_on_the_sample(tmp_path):
    out = studio("chromophores", "--sample", "--mode", "delta", "--out", tmp_path, "--format", "exr", "--quiet",
                 "--roi", 150, 250, 190, 290)
    summary = json.loads(out.stdout)
    roi = summary["roi"]  # the joint ROI estimate with its 1σ
    assert roi["texels"] == 1600 and roi["box"] == [150, 250, 190, 290] and roi["mode"] == "delta"
    assert roi["relative_change"][1] > 0 and "±" in roi["text"]
    assert "delta_hemoglobin.exr" in {p.split("/")[-1] for p in summary["written"]}
    assert summary["mode"] == "delta" and summary["delta_hemoglobin"]["p95"] > 0   # not "temporal"
    from studio.synth.skin_maps import make_skin_maps

    delta = read_image(tmp_path / "delta_hemoglobin.exr").pixels[..., 0]
    regions = make_skin_maps(delta.shape[0], 1).regions
    assert np.nanmedian(delta[regions["cheeks"] > 0.8]) > 0.002  # the flushed cheeks
    assert abs(np.nanmedian(delta[regions["face"] < 0.05])) < 0.0005  # unchanged outside the face


@pytest.mark.parametrize("args, message", [
    (["chromophores", "missing_clear.png", "missing_filtered.png", "--out", "x"], "file not found"),
    (["chromophores", "--sample", "--out", "x", "--format", "jpg"], "--format"),
    (["chromophores", "--sample", "--out", "x", "--roi", "0", "0", "9999", "10"], "not inside"),
    (["chromophores", "a.png", "b.png", "--out", "x", "--mode", "temporal"], "file not found"),
    (["chromophores", "--sample", "--out", "x", "--filter", "longpass-475"], "brings its own camera pair"),
    (["chromophores", "a.png", "b.png", "--out", "x", "--filter", "longpass-999"], "unknown filter"),
    (["skin", "fit", "nothing.csv", "--out", "p.csv"], "not found"),
    (["filters", "rank", "--camera", "Nokia"], "unknown camera"),
])
def test_bad_input_gets_a_clear_error(tmp_path, args, message):
    proc = subprocess.run([sys.executable, "-m", "studio", *args], capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr


def test_skin_fit_csv_round_trip(tmp_path):
    from studio.core.skin import default_model

    skin = default_model()
    spectra = skin.reflectance(np.array([0.02, 0.06]), np.array([0.004, 0.012]), surface=0.02)
    wl = np.arange(380, 741, 10)
    src = tmp_path / "spectra.csv"
    with open(src, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["sample", *wl])
        for name, s in zip(("cheek", "forearm"), spectra):
            w.writerow([name, *(f"{100 * v:.3f}" for v in np.interp(wl, np.arange(400, 721, 10), s))])  # percent
    out = studio("skin", "fit", src, "--out", tmp_path / "params.csv")
    assert json.loads(out.stdout)["n"] == 2
    rows = list(csv.DictReader(open(tmp_path / "params.csv")))
    assert [r["id"] for r in rows] == ["cheek", "forearm"]
    assert float(rows[0]["melanin"]) == pytest.approx(0.02, rel=0.25)
    assert float(rows[1]["hemoglobin"]) == pytest.approx(0.012, rel=0.15)
    assert float(rows[0]["rmse"]) < 0.003


def test_filters_rank_with_a_user_filter(tmp_path):
    user = tmp_path / "my-notch.csv"
    wl = np.arange(380, 741, 5)
    user.write_text("wavelength_nm,transmittance\n" + "\n".join(
        f"{w},{0.05 if 530 <= w <= 590 else 0.9}" for w in wl))
    out = studio("filters", "rank", "--filter", user, "--json")
    data = json.loads(out.stdout)
    names = [f["name"] for f in data["filters"]]
    assert "my-notch" in names and len(names) == 21
    assert data["filters"][0]["rank"] == 1
    table = studio("filters", "rank", "--only-user", "--filter", user).stdout
    assert "my-notch" in table and "σ(Ch)/Ch" in table


def test_skin_fit_on_400_700_data_offers_the_option_it_names(tmp_path):
    from studio.core.skin import default_model

    s = default_model().reflectance(np.array([0.03]), np.array([0.008]), surface=0.02)[0]
    wl = np.arange(400, 701, 10)
    src = tmp_path / "short.csv"
    src.write_text("id," + ",".join(map(str, wl)) + "\nx," + ",".join(f"{v:.4f}" for v in s[:len(wl)]) + "\n")
    refused = studio("skin", "fit", src, "--out", tmp_path / "p.csv", check=False)
    assert refused.returncode == 2 and "--extrapolate-nm" in refused.stderr and "extrapolate_nm" not in refused.stderr
    out = studio("skin", "fit", src, "--out", tmp_path / "p.csv", "--extrapolate-nm", "20")
    assert json.loads(out.stdout)["n"] == 1


def test_skin_fit_warns_when_fits_end_at_a_bound(tmp_path):
    wl = np.arange(400, 721, 10)
    src = tmp_path / "grey.csv"   # flat grey cards: not skin
    src.write_text("id," + ",".join(map(str, wl)) + "\n" + "\n".join(
        f"g{k}," + ",".join(["0.5"] * len(wl)) for k in range(3)) + "\n")
    out = studio("skin", "fit", src, "--out", tmp_path / "p.csv", check=False)
    assert json.loads(out.stdout)["fraction_at_bound"] == 1.0
    assert "warning: 100% of the fits ended at a parameter bound" in out.stderr


# -- issue 14 §4: bad input refused, at the reader, before any work ------------------------------
def _skin_rows(n=3):
    from studio.core.skin import default_model

    return default_model().reflectance(np.linspace(0.02, 0.06, n), np.linspace(0.004, 0.012, n), surface=0.02)


def test_skin_fit_refuses_mixed_units_instead_of_rescaling(tmp_path):
    """One "45" in a file of fractions divided the whole file by 100 and fitted garbage, flagged
    valid; rows in mixed units passed too. Each is refused, naming the lines."""
    wl = np.arange(400, 721, 10)
    rows = _skin_rows(3)
    header = "id," + ",".join(map(str, wl))

    def write(name, table):
        path = tmp_path / name
        path.write_text(header + "\n" + "\n".join(f"s{k}," + ",".join(f"{v:.6g}" for v in r)
                                                    for k, r in enumerate(table)) + "\n")
        return path

    one_value = rows.copy()
    one_value[1, 5] = 45.0                         # a percent slipped in among fractions
    out = studio("skin", "fit", write("one.csv", one_value), "--out", tmp_path / "p.csv", check=False)
    assert out.returncode == 2 and "line 3" in out.stderr and "mixed units" in out.stderr
    assert not (tmp_path / "p.csv").exists()
    mixed_rows = rows.copy()
    mixed_rows[0] *= 100                           # one row in percent, the others in fractions
    out = studio("skin", "fit", write("rows.csv", mixed_rows), "--out", tmp_path / "p.csv", check=False)
    assert out.returncode == 2 and "mixed units" in out.stderr and "line 2" in out.stderr
    # one unit throughout, percent or fraction, fits the same
    a = json.loads(studio("skin", "fit", write("pct.csv", rows * 100), "--out", tmp_path / "a.csv").stdout)
    b = json.loads(studio("skin", "fit", write("frac.csv", rows), "--out", tmp_path / "b.csv").stdout)
    assert a["n"] == b["n"] == 3
    def fitted(name):
        return np.array([[float(x) for x in r[1:]] for r in list(csv.reader((tmp_path / name).open()))[1:]])

    np.testing.assert_allclose(fitted("a.csv"), fitted("b.csv"), rtol=1e-6, atol=1e-9)


def test_chromophores_refuses_8_bit_srgb_images(tmp_path):
    """8-bit PNGs are display images (sRGB); taken as linear they gave hemoglobin −37 %."""
    import cv2

    from studio.synth.sample_texture import make_sample

    sample = make_sample(32)
    for name, px in (("clear", sample.frames["neutral"][..., :3]), ("filtered", sample.frames["neutral"][..., 3:])):
        srgb = np.where(px <= 0.0031308, 12.92 * px, 1.055 * np.clip(px, 0, 1) ** (1 / 2.4) - 0.055)
        cv2.imwrite(str(tmp_path / f"{name}.png"), np.round(np.clip(srgb, 0, 1) * 255).astype(np.uint8)[..., ::-1])
    out = studio("chromophores", tmp_path / "clear.png", tmp_path / "filtered.png", "--out", tmp_path / "maps",
                 "--quiet", check=False)
    assert out.returncode == 2 and "clear.png" in out.stderr and "8-bit" in out.stderr and "linear 16-bit" in out.stderr
    assert not (tmp_path / "maps").exists()


def test_chromophores_out_being_a_file_fails_before_the_inversion(tmp_path, monkeypatch, capsys):
    from studio.app import inspector
    from studio.cli import main

    ran = []
    real = inspector.invert_mode
    monkeypatch.setattr(inspector, "invert_mode", lambda *a, **k: ran.append(1) or real(*a, **k))
    target = tmp_path / "maps"
    target.write_text("a file where the maps folder should go")
    assert main(["chromophores", "--sample", "--out", str(target), "--quiet"]) == 2
    assert "is a file" in capsys.readouterr().err and ran == []          # refused before any work
    assert target.read_text().startswith("a file")
    assert main(["chromophores", "--sample", "--out", str(target / "sub"), "--quiet"]) == 2
    assert "is a file" in capsys.readouterr().err and ran == []


def test_a_model_file_asking_a_huge_lookup_surface_is_refused(tmp_path):
    from studio.core.primaries import MAX_LUT_NODES, SixPrimaryModel
    from studio.synth.sample_texture import make_sample

    data = make_sample(8).model.to_dict()
    for bad in ([20000, 20000], [1, 96], [192], ["a", 3]):
        path = tmp_path / "pair.json"
        path.write_text(json.dumps({**data, "lut_size": bad}))
        with pytest.raises(ValueError, match=f"lut_size must be two"):
            SixPrimaryModel.load(path)
    path.write_text(json.dumps({**data, "lut_size": [MAX_LUT_NODES, 2]}))
    assert SixPrimaryModel.load(path).lut_size == (MAX_LUT_NODES, 2)   # the bound itself is allowed
