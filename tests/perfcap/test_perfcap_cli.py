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
