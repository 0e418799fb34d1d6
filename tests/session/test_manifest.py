"""Session manifest: round trip, atomic writes, and every validation error."""

from __future__ import annotations

import json
import os

import pytest

from studio.session import Session, SessionError, load_manifest
from studio.session.atomic import write_json_atomic
from studio.session.manifest import MANIFEST_NAME


def _edit(root, fn):
    p = root / MANIFEST_NAME
    data = json.loads(p.read_text())
    fn(data)
    p.write_text(json.dumps(data))


def _problems(root):
    with pytest.raises(SessionError) as err:
        load_manifest(root)
    return "\n".join(err.value.problems)


def test_round_trip(session_dir):
    s = Session.open(session_dir)
    m = s.manifest
    assert [c.id for c in m.rig.cameras] == ["cam1", "cam2", "cam3", "cam4"]
    assert m.rig.pairs()[2][1].id == "cam4" and m.rig.pairs()[2][1].filter == "longpass-475"
    assert m.take("neutral").videos["cam3"].frames == 5
    assert m.calibration.multispectral[0].images[0].band_nm == 400.0
    assert m.rig.lights[0].position_mm == (0.0, 0.0, 900.0)
    before = (session_dir / MANIFEST_NAME).read_text()
    s.save()
    again = Session.open(session_dir)
    assert again.manifest.to_dict() == m.to_dict()
    assert (session_dir / MANIFEST_NAME).read_text() == before
    assert s.take_windows() == {"neutral": (1.0, 2.5)}
    assert s.verify_videos() == []


def test_create_refuses_to_replace(session_dir):
    m = Session.open(session_dir).manifest
    with pytest.raises(FileExistsError, match="already holds a session"):
        Session.create(session_dir, m)


def test_add_artifact(session_dir):
    s = Session.open(session_dir)
    (session_dir / "derived" / "maps.exr").write_bytes(b"x")
    from studio.session import Artifact
    s.add_artifact(Artifact("maps", "chromophore-maps", "derived/maps.exr", step="chromophores"))
    assert [a.name for a in Session.open(session_dir).manifest.artifacts] == ["notes", "maps"]
    with pytest.raises(FileNotFoundError, match="does not exist"):
        s.add_artifact(Artifact("ghost", "x", "derived/ghost.bin"))


@pytest.mark.parametrize("edit, expected", [
    (lambda d: d.update(schema_version=99), "unknown version 99"),
    (lambda d: d.update(schema_version="1"), "schema_version: must be an integer"),
    (lambda d: d.update(format="something.else"), "not a studio session"),
    (lambda d: d["rig"]["cameras"].pop(3), "camera 'cam3' has no pair"),
    (lambda d: d["rig"]["cameras"][1].update(side="left"), "stereo pair 1 must be one left and one right"),
    (lambda d: d["rig"]["cameras"][1].update(side="up"), "side: must be 'left' or 'right'"),
    (lambda d: d["rig"]["cameras"][1].update(id="cam1"), "duplicate camera id 'cam1'"),
    (lambda d: d["rig"]["cameras"][0].update(resolution=[64]), "resolution: must be [width, height]"),
    (lambda d: d["rig"]["cameras"][0].pop("model"), "rig.cameras[0].model: missing"),
    (lambda d: d["rig"]["cameras"][0].update(frame_rate="fast"), "frame_rate: must be float"),
    (lambda d: d["rig"]["cameras"][0].update(lens="50mm"), "rig.cameras[0].lens: unknown field"),
    (lambda d: d["takes"][0]["videos"]["cam1"].update(path="../outside.mp4"), "escapes the session folder"),
    (lambda d: d["takes"][0]["videos"]["cam1"].update(path="/etc/passwd"), "is absolute"),
    (lambda d: d["takes"][0]["videos"]["cam1"].update(path="takes\\neutral\\cam1.mp4"), "backslashes"),
    (lambda d: d["takes"][0]["videos"]["cam1"].update(path="takes/neutral/missing.mp4"), "missing file"),
    (lambda d: d["takes"][0]["videos"]["cam1"].update(frames=0), "frames: must be ≥ 1"),
    (lambda d: d["takes"][0]["videos"].update(cam9={"path": "takes/neutral/cam1.mp4", "frames": 5}),
     "unknown camera 'cam9'"),
    (lambda d: d["takes"].append(dict(d["takes"][0])), "duplicate take name 'neutral'"),
    (lambda d: d["takes"][0].update(start=5.0, stop=1.0), "is before start"),
    (lambda d: d["calibration"]["boards"][0].update(pair=7), "no stereo pair 7"),
    (lambda d: d["calibration"]["multispectral"][0]["images"][0].update(exposure_ms=0), "exposure_ms: must be > 0"),
    (lambda d: d.update(rig_log="logs/none.jsonl"), "rig_log: missing file"),
])
def test_validation_errors(session_dir, edit, expected):
    _edit(session_dir, edit)
    assert expected in _problems(session_dir)


def test_all_problems_reported_at_once(session_dir):
    def edit(d):
        d["rig"]["cameras"][0].update(side="up")
        d["takes"][0]["videos"]["cam2"].update(path="../x.mp4")
    _edit(session_dir, edit)
    text = _problems(session_dir)
    assert "rig.cameras[0].side" in text and "takes[0].videos.cam2.path" in text


def test_symlink_escaping_folder(session_dir, tmp_path):
    outside = tmp_path / "outside.mp4"
    outside.write_bytes(b"x")
    os.symlink(outside, session_dir / "takes" / "link.mp4")
    _edit(session_dir, lambda d: d["takes"][0]["videos"]["cam1"].update(path="takes/link.mp4"))
    assert "resolves outside the session folder" in _problems(session_dir)


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads any file")
def test_unreadable_file(session_dir):
    p = session_dir / "takes" / "neutral" / "cam2.mp4"
    p.chmod(0)
    try:
        assert "unreadable file 'takes/neutral/cam2.mp4'" in _problems(session_dir)
    finally:
        p.chmod(0o644)


def test_not_json_and_missing(session_dir, tmp_path):
    (session_dir / MANIFEST_NAME).write_text("{ not json")
    assert "not valid JSON" in _problems(session_dir)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert "session.json not found" in _problems(empty)


def test_save_validates_before_writing(session_dir):
    s = Session.open(session_dir)
    before = (session_dir / MANIFEST_NAME).read_text()
    s.manifest.rig.cameras[0].side = "middle"
    with pytest.raises(SessionError, match="side"):
        s.save()
    assert (session_dir / MANIFEST_NAME).read_text() == before


def test_atomic_write_leaves_old_file_on_failure(tmp_path):
    target = tmp_path / "data.json"
    write_json_atomic(target, {"a": 1})

    class Boom:
        pass
    with pytest.raises(TypeError):
        write_json_atomic(target, {"a": Boom()})
    assert json.loads(target.read_text()) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["data.json"]  # no temp file left behind


def test_crash_during_save_keeps_manifest(session_dir, monkeypatch):
    """A crash between writing the temp file and renaming it leaves the old manifest whole."""
    s = Session.open(session_dir)
    before = (session_dir / MANIFEST_NAME).read_text()

    def crash(src, dst):
        raise OSError("simulated power cut")
    monkeypatch.setattr(os, "replace", crash)
    s.manifest.name = "renamed"
    with pytest.raises(OSError, match="power cut"):
        s.save()
    monkeypatch.undo()
    assert (session_dir / MANIFEST_NAME).read_text() == before
    # no temporary file left; only the writer's (empty) lock file
    assert sorted(p.name for p in session_dir.iterdir() if p.name.startswith(".")) == [".session.lock"]
    assert (session_dir / ".session.lock").read_text() == ""


@pytest.mark.parametrize("token, shown", [("NaN", "NaN"), ("Infinity", "Infinity"), ("-Infinity", "-Infinity")])
def test_nan_and_infinity_are_refused_on_load_and_never_written(session_dir, token, shown):
    """Python's json reads NaN and ±Infinity, which JSON does not have (issue 14 §4: they were
    accepted and written back)."""
    import json as _json

    path = session_dir / "session.json"
    good = path.read_text()
    data = _json.loads(good)
    data["takes"][0]["start"] = "@@"
    path.write_text(_json.dumps(data).replace('"@@"', token))
    with pytest.raises(SessionError, match=rf"takes\[0\]\.start: {shown} is not a number JSON allows"):
        Session.open(session_dir)
    path.write_text(good)
    s = Session.open(session_dir)
    s.manifest.takes[0].start = float(token.replace("Infinity", "inf"))
    with pytest.raises(SessionError, match=rf"takes\[0\]\.start: {shown} cannot be written"):
        s.save()
    with pytest.raises(SessionError, match="cannot be written"):
        s.update(lambda m: setattr(m.takes[0], "stop", float(token.replace("Infinity", "inf"))))
    assert path.read_text() == good              # nothing was written


def test_a_manifest_nested_too_deeply_is_refused(tmp_path):
    (tmp_path / "session.json").write_text("[" * 200_000 + "]" * 200_000)
    with pytest.raises(SessionError, match="nested too deeply"):
        load_manifest(tmp_path)
