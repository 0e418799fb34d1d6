"""The virtual rig: cameras and lights, tone curves, the rig log on a simulated clock, the job."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from studio.core import library
from studio.engine import Cancelled, Engine
from studio.rig.riglog import read_rig_log
from studio.session.exr import read_exr, write_exr
from studio.synth.cameras import FACE_CENTRE, camcorder_tone_curve, make_rig_layout
from studio.synth.face_mesh import make_face_mesh
from studio.synth.mesh_io import write_obj
from studio.synth.rig_script import LEAD_S, VirtualHost
from studio.synth.synthesize import synthesize
from studio.synth.truth import GroundTruth


def test_rig_layout():
    rig = make_rig_layout(320, 240, seed=4)
    assert [c.number for c in rig.cameras] == list(range(1, 9)) and len(rig.lights) == 9
    for k in range(1, 5):
        left, right = rig.pair(k)
        assert left.filter_name is None and right.filter_name == library.DEFAULT_FILTER
        baseline = np.linalg.norm(left.centre - right.centre)
        assert 100 < baseline < 125
        # the left camera is on the left in the right camera's image (x grows to the right)
        x_right_cam = (right.R @ (left.centre - right.centre))[0]
        assert x_right_cam < 0
    for cam in rig.cameras:
        px, z = cam.project(FACE_CENTRE[None])
        assert 0.25 * cam.width < px[0, 0] < 0.75 * cam.width and 0.2 * cam.height < px[0, 1] < 0.8 * cam.height
        assert 650 < z[0] < 850
    clear = [c.response for c in rig.cameras if c.side == "left"]
    assert min(np.abs(a - b).max() for i, a in enumerate(clear) for b in clear[i + 1:]) > 0.01  # all differ
    assert rig.camera("cam2").wb_gain[2] > 1.5  # blue is made up by gain behind the band-pass


def test_tone_curve_is_a_plausible_camcorder_curve():
    c = camcorder_tone_curve(np.random.default_rng(0))
    x = np.linspace(0, 1, 1001)
    v = c.encode(x)
    assert np.all(np.diff(v) > 0) and 0.005 < v[0] < 0.03 and v[-1] <= 1.0
    assert 0.38 < c.encode(0.18) < 0.5  # mid grey near BT.709's 0.41
    np.testing.assert_allclose(c.decode(v), x, atol=2e-3)


def test_virtual_host_logs_like_the_client(tmp_path):
    host = VirtualHost(tmp_path / "rig-log.jsonl", epoch=1000.0)
    host.connect()
    host.lights(True)
    cfg = host.configure_strobe(29.97, 2000)
    timing = host.record("t1", "joy", 1.2, strobe=True)
    host.close()
    records = read_rig_log(tmp_path / "rig-log.jsonl")
    assert records[0]["name"] == "BOOT" and records[0]["t"] >= 1000.0
    assert {r["action"] for r in records if r["kind"] == "take"} == {"start", "stop"}
    assert int(cfg["period_ns"]) == round(timing.period_s * 1e9)
    # a recording starts and ends dark: record, sync marks, the strobe, sync marks, record stop
    assert timing.trigger < timing.start < timing.marks[0] < timing.marks[1] < timing.strobe_on
    assert timing.strobe_on < timing.strobe_off < timing.marks[2] < timing.marks[3] < timing.stop_trigger
    # the strobe runs the asked duration; the recording adds the lead-in, the marks and the tail
    assert timing.strobe_off - timing.strobe_on == pytest.approx(1.2, abs=0.02)
    assert timing.marks[0] - timing.trigger == pytest.approx(LEAD_S, abs=0.02)
    flashes = timing.flash_times(10.0)
    assert flashes[-1] <= timing.strobe_off and np.allclose(np.diff(flashes), timing.period_s)
    assert not [r for r in records if r.get("name") == "WDOG"]  # heartbeats kept it alive


def test_exr_round_trip(tmp_path):
    ch = {"R": np.random.rand(5, 6).astype(np.float32), "depth": np.full((5, 6), 812.25, np.float32)}
    write_exr(tmp_path / "a.exr", ch)
    back = read_exr(tmp_path / "a.exr")
    assert back.keys() == ch.keys() and all(np.array_equal(back[k], ch[k]) for k in ch)
    with pytest.raises(ValueError, match="one shape"):
        write_exr(tmp_path / "b.exr", {"a": np.zeros((2, 2)), "b": np.zeros((3, 3))})
    (tmp_path / "c.exr").write_bytes(b"not an exr")
    with pytest.raises(ValueError, match="not a readable EXR"):
        read_exr(tmp_path / "c.exr")


def test_user_mesh(tmp_path):
    head = make_face_mesh(61)
    write_obj(tmp_path / "head.obj", head.vertices, head.faces, head.uv)
    r = synthesize(None, tmp_path / "out", "tiny", frames=2, expressions=["surprise"], calibration=False,
                   mesh=tmp_path / "head.obj")
    truth = GroundTruth(r.truth)
    assert truth.data["mesh"]["procedural"] is False and truth.mesh().n_faces == head.n_faces
    assert truth.depth("surprise", "cam1", 0).max() > 600


def test_cancel_leaves_nothing_behind(tmp_path):
    engine = Engine(max_workers=1)
    started = threading.Event()
    job = engine.submit(synthesize, tmp_path / "out", "tiny", frames=20, expressions=["joy"],
                        calibration=False)
    job.progressed.connect(lambda f, m: started.set() if "flash" in m else None)
    assert started.wait(60)
    job.cancel()
    assert job.wait(30)
    with pytest.raises(Cancelled):
        job.result()
    engine.shutdown()
    assert list((tmp_path / "out").iterdir()) == []  # no session, no truth, no partial folder
