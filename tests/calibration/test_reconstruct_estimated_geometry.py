"""Reconstruction from the session's *estimated* geometric calibration (``studio calibrate
geometric`` on the tiny shoot's board footage, with its σ): the four pairs agree within the
threshold the footprint and the σ allow and all go into the mesh; a camera knocked sideways after
calibration — an error of many σ — makes its pair disagree, named and left out."""

from __future__ import annotations

import shutil
import warnings
from dataclasses import replace

import numpy as np
import pytest

from studio.reconstruct.pipeline import Reconstructor
from studio.reconstruct.sources import SessionSource
from studio.session import Session

TAKE = "neutral"


@pytest.fixture(scope="module")
def estimated(geo_calibrated, tmp_path_factory):
    """A copy of the geometrically calibrated shoot with its take synchronised too."""
    from studio.sync import sync_session

    session, _ = geo_calibrated
    root = tmp_path_factory.mktemp("estimated-geometry") / "session"
    shutil.copytree(session.root, root)
    s = Session.open(root)
    sync_session(None, s, [TAKE])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)   # nominal tone curves: no radiometric calibration
        src = SessionSource(s)
    yield src
    src.close()


def test_the_pairs_of_an_estimated_calibration_are_kept(estimated):
    rc = Reconstructor(estimated)
    # the calibration's σ are read and allowed for, on top of the footprint's part
    assert all(c.sigma.get("tx", 0) > 0 for p in rc.pairs.values() for c in (p.left, p.right) if c.id != "cam1")
    assert all(t.calibration > 0 and t.threshold > t.matching for t in rc.tolerances.values())
    for f in estimated.flashes(TAKE)[:2]:
        res = rc.flash(TAKE, f)
        assert res.agreement.disagreeing == [], (res.agreement.per_pair, res.agreement.threshold)
        assert not any("agree" in p for p in res.problems), res.problems
        assert res.mesh.meta["pairs"] == [1, 2, 3, 4] and res.mesh.n_faces > 1000
        # every pair's agreement is within its threshold
        for k, mad in res.agreement.per_pair.items():
            assert mad < res.agreement.threshold[k], (k, mad, res.agreement.threshold)


def test_a_camera_moved_by_many_sigma_is_left_out_and_named(estimated):
    """cam8 (pair 4's filtered camera) moved 4 mm along its x axis after calibration: more than
    3σ of its tx (1.26 mm on this shoot), and — unlike the calibration's errors, which the two
    cameras of a pair share — a move of one camera against the other, along the baseline: pair
    4's surface shifts by ≈ 4 · z/B ≈ 29 mm, beyond the 9–15 mm its overlaps allow."""
    cams, problems = estimated.cameras()
    cam = cams["cam8"]
    shift = 4.0
    assert shift > 3 * cam.sigma["tx"], cam.sigma       # a real error, beyond the calibration's σ

    class Knocked:
        def cameras(self):
            moved = dict(cams)
            moved["cam8"] = replace(cam, t=cam.t + np.array([shift, 0.0, 0.0]))
            return moved, problems

        flashes = estimated.flashes
        image = estimated.image

    rc = Reconstructor(Knocked())
    res = rc.flash(TAKE, estimated.flashes(TAKE)[0])
    assert res.agreement.disagreeing == [4], (res.agreement.per_pair, res.agreement.threshold)
    named = [p for p in res.problems if p.startswith("pair 4: disagrees with every overlapping pair")]
    assert named and "allowed" in named[0], res.problems
    assert res.mesh.meta["pairs"] == [1, 2, 3] and res.pairs[4].skipped
