"""Bad input to the geometric calibration (issue 9, "Bad input"): each gets a message naming the
camera and recording and saying what to do, and nothing calibrated before is lost.

The damaged inputs are real footage with something taken away — a camera's board views, the
rig-wide sweep's views of a pair (both at the level of the detected corners the pipeline takes),
the session's synchronisation — or a board description that does not match the filmed board.
"""

from __future__ import annotations

import copy
import shutil

import pytest

from studio.calibration.errors import CalibrationInputError
from studio.calibration.geometric import load_camera_geometry
from studio.calibration.geometric.detect import BoardMismatch, board_from_spec, detect_corners
from studio.calibration.geometric.pipeline import GeometricOptions, calibrate_session
from studio.session import Session
from studio.sync.reader import FlashReader


@pytest.fixture(scope="module")
def views(geo_views):
    return geo_views


#: what is tested here is the handling of bad input: two models and two held-out blocks keep it quick
QUICK = GeometricOptions(models=("k1", "k1k2"), folds=2)


@pytest.fixture
def calibrated_copy(geo_calibrated, tmp_path):
    session, _ = geo_calibrated
    root = tmp_path / "session"
    shutil.copytree(session.root, root)
    return Session.open(root)


def _files(session: Session) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(session.path("calibration/geometric").glob("*.json"))}


def test_camera_that_never_saw_the_board_fails_alone_and_keeps_its_calibration(calibrated_copy, views):
    before = _files(calibrated_copy)
    v = copy.copy(views)
    v.detections = {c: ({} if c == "cam5" else d) for c, d in views.detections.items()}
    v.detections["cam5"] = {name: copy.copy(d) for name, d in views.detections["cam5"].items()}
    for d in v.detections["cam5"].values():   # the board never in view: no corner in any flash
        d.ids, d.image_points, d.object_points = d.ids[:0], d.image_points[:0], d.object_points[:0]
    run = calibrate_session(None, calibrated_copy, views=v, options=QUICK)
    assert set(run.errors) == {"cam5"}
    msg = run.errors["cam5"]
    assert "cam5" in msg and "never saw the board" in msg and "calibration-board-pair3" in msg and "re-film" in msg
    assert _files(calibrated_copy)["cam5.json"] == before["cam5.json"]
    assert set(run.geometries) == {f"cam{i}" for i in range(1, 9)} - {"cam5"}


def test_too_few_views(calibrated_copy, views):
    before = _files(calibrated_copy)
    v = copy.copy(views)
    v.detections = dict(views.detections)
    v.detections["cam2"] = dict(list(views.detections["cam2"].items())[:4])
    run = calibrate_session(None, calibrated_copy, ["cam2"], views=v, options=QUICK)
    assert "cam2" in run.errors and "usable board views" in run.errors["cam2"] and "needs ≥ 6" in run.errors["cam2"]
    assert _files(calibrated_copy) == before


def test_pair_with_no_view_shared_with_the_rig(calibrated_copy, views):
    before = _files(calibrated_copy)
    v = copy.copy(views)
    v.detections = {c: ({n: d for n, d in dets.items() if not n.startswith("calibration-board-rig")}
                        if c in ("cam7", "cam8") else dets) for c, dets in views.detections.items()}
    run = calibrate_session(None, calibrated_copy, views=v, options=QUICK)
    assert set(run.errors) == {"cam7", "cam8"}
    for cam in ("cam7", "cam8"):
        assert cam in run.errors[cam] and "calibration-board-rig" in run.errors[cam] and "rig-wide" in run.errors[cam]
    after = _files(calibrated_copy)
    assert after["cam7.json"] == before["cam7.json"] and after["cam8.json"] == before["cam8.json"]
    assert load_camera_geometry(calibrated_copy, "cam1").provenance["reference_camera"] == "cam1"


def test_board_of_another_size_than_declared(geo_synced, tmp_path):
    root = tmp_path / "session"
    shutil.copytree(geo_synced.root, root)
    session = Session.open(root)
    m = session.manifest
    m.calibration.boards[1].board = {**m.calibration.boards[1].board, "squares_x": 5, "squares_y": 4}
    session.save()
    with pytest.raises(CalibrationInputError) as e:
        calibrate_session(None, Session.open(root))
    msg = str(e.value)
    assert "calibration-board-pair2" in msg and "camera cam3" in msg and "board description" in msg
    assert not session.path("calibration/geometric").exists()


def test_another_board_in_a_frame_is_named(geo_synced):
    """A 7×5 board of another dictionary declared for the 6×5 DICT_4X4_50 footage."""
    with FlashReader(geo_synced) as reader:
        frame = reader.image("calibration-board-rig", reader.flashes("calibration-board-rig")[3], "cam1")
    other = board_from_spec({"type": "charuco", "squares_x": 7, "squares_y": 5, "square_mm": 30,
                             "marker_mm": 22, "dictionary": "DICT_5X5_100"})
    d = detect_corners(frame.linear, other, where="camera cam1, recording calibration-board-rig")
    assert d.n == 0 and not d.ok   # another dictionary: no marker of it, so no corner (never wrong ones)
    bigger = board_from_spec({"type": "charuco", "squares_x": 4, "squares_y": 3, "square_mm": 36,
                              "marker_mm": 27, "dictionary": "DICT_4X4_50"})
    with pytest.raises(BoardMismatch) as e:
        detect_corners(frame.linear, bigger, where="camera cam1, recording calibration-board-rig")
    assert "cam1" in str(e.value) and "calibration-board-rig" in str(e.value)
    turned = board_from_spec({"type": "charuco", "squares_x": 5, "squares_y": 6, "square_mm": 36,
                              "marker_mm": 27, "dictionary": "DICT_4X4_50"})   # the same markers, laid out 5×6
    with pytest.raises(BoardMismatch):
        detect_corners(frame.linear, turned, where="camera cam1, recording calibration-board-rig")


def test_unsynchronised_session_says_to_sync(shoot):
    with pytest.raises(CalibrationInputError) as e:
        calibrate_session(None, Session.open(shoot.session, check_files=False))
    assert "studio sync" in str(e.value)
