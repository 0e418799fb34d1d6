"""`studio perfcap` on its own, and its bad input: named, nothing processed before lost."""

from __future__ import annotations

import contextlib
import io
import json
import shutil

import pytest

from studio.cli import main
from studio.perfcap.steps import PerfcapParams, perfcap_session

pytestmark = pytest.mark.timeout(1800)


@pytest.fixture
def copy(processed, tmp_path):
    shoot, _ = processed
    root = tmp_path / "session"
    shutil.copytree(shoot.session, root)
    return root


def test_cli_reprocesses_one_take_with_a_summary(copy):
    before = (copy / "perfcap" / "neutral" / "summary.json").read_bytes()
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["perfcap", str(copy), "--take", "anger", "--json", "--quiet"])
    assert code == 0
    report = json.loads(out.getvalue())
    (take,) = report["takes"]
    meshes = json.loads((copy / "reconstruction" / "anger" / "summary.json").read_text())["flashes"]
    assert take["take"] == "anger" and len(take["flashes"]) == sum(bool(e["triangles"]) for e in meshes) > 0
    assert all(e["tracking"]["matched"] > 0.5 and e["textures"]["valid_texels"] > 0 for e in take["flashes"])
    assert (copy / "perfcap" / "neutral" / "summary.json").read_bytes() == before   # other takes untouched


def test_a_missing_reference_take_is_named(copy):
    (copy / "perfcap" / "reference.npz").unlink()
    with pytest.raises(ValueError, match="no reference take 'smile'"):
        perfcap_session(None, copy, "anger", PerfcapParams(reference_take="smile"))
    assert (copy / "perfcap" / "anger" / "summary.json").is_file()   # what was processed stays


def test_an_unknown_take_is_a_usage_error(copy, capsys):
    assert main(["perfcap", str(copy), "--take", "fear", "--quiet"]) == 2
    assert "no take 'fear'" in capsys.readouterr().err


def test_cancel_stops_between_stages_and_keeps_the_flashes_done(copy):
    import threading

    from studio.engine import Cancelled, Engine

    neutral = copy / "perfcap" / "neutral"
    first = neutral / "flash-0001" / "textures.exr"
    before = first.read_bytes()
    shutil.rmtree(neutral / "flash-0002")
    (neutral / "summary.json").unlink()
    engine = Engine(max_workers=1)
    asked = threading.Event()

    job = engine.submit(perfcap_session, copy, "neutral", name="perfcap")

    def on_progress(fraction, message):
        if "flash 2" in message and not asked.is_set():   # the second flash has begun: cancel it
            asked.set()
            job.cancel()

    job.progressed.connect(on_progress)
    assert job.wait(600)
    engine.shutdown()
    with pytest.raises(Cancelled):
        job.result()
    assert asked.is_set()
    assert first.is_file() and first.read_bytes() != b""        # the first flash, done again, is whole
    assert not (neutral / "flash-0002" / "textures.exr").exists()   # the cancelled one left nothing half-made
    assert not (neutral / "summary.json").exists()                  # the take is not recorded as processed
    assert before  # (the first run's file existed before)


def test_a_pair_without_radiometric_calibration_is_named_and_gets_no_maps(copy):
    import numpy as np

    from studio.session.exr import read_exr

    (copy / "calibration" / "radiometric" / "cam7.json").unlink()   # pair 4's clear camera
    summary = perfcap_session(None, copy, "neutral")
    assert any(p.startswith("pair 4: no six-primary model") for p in summary["problems"]), summary["problems"]
    d = copy / "perfcap" / "neutral" / f"flash-{summary['flashes'][-1]['flash']:04d}"
    tex = read_exr(d / "textures.exr")
    hb = read_exr(d / "maps" / "hemoglobin.exr")["Y"]
    pair4 = tex["contribution"] == 4
    assert pair4.any() and not np.isfinite(hb[pair4]).any()          # textures kept, no maps
    others = (tex["valid"] > 0.5) & ~pair4
    assert np.isfinite(hb[others]).mean() > 0.9
