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
