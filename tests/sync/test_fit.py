"""The clock fit against the virtual rig's truth, on a session the detectors were not tuned on."""

from __future__ import annotations

import numpy as np
from sync_truth import clock_errors, flash_audit

from studio.sync import load_sync
from studio.sync.edges import Edge
from studio.sync.events import recording_events
from studio.sync.fit import fit_camera


def test_every_camera_is_on_the_rig_clock(synced, truth):
    session, run = synced
    assert all(c.status == "synced" for rs in run.recordings.values() for c in rs.cameras.values())
    errs = clock_errors(load_sync(session), truth)
    start = np.abs([e.start_us for e in errs])
    assert len(errs) == 8 * 3 + 4 * 2 + 8      # take + 2 charts × 8 cameras, 4 boards × 2, the rig-wide board × 8
    # the targets: ≤ 50 µs median, ≤ 200 µs worst (Šmíd & Matas 2017: 300–500 µs σ)
    assert np.median(start) <= 50 and start.max() <= 200
    # the reported standard errors are honest: errors within 4 σ (and a µs of rendering rounding)
    assert all(abs(e.start_us) <= 4 * e.start_sigma_us + 3 for e in errs)
    # readout within a few rows' time; period: the recordings here are ≈ 1 s, so the period is
    # known to a few ppm only (the demo session's longer takes reach ≤ 5 ppm, docs/sync.md)
    assert max(abs(e.readout_us) for e in errs) < 60
    assert max(abs(e.period_ppm) for e in errs) < 15


def test_every_flash_found_none_invented(synced, truth):
    session, run = synced
    audit = flash_audit(load_sync(session), truth)
    assert audit["recorded"] > 0 and audit["missed"] == 0 and audit["invented"] == 0
    # and no flag on a clean session (tone curves aside: it has no radiometric calibration)
    flags = {k for rs in run.recordings.values() for c in rs.cameras.values() for k in c.flags} - {"nominal_tone"}
    assert not flags


def test_joint_fit_gets_better_with_more_recordings(synced, truth):
    # the period is the camera's: every recording adds information (the estimator averages)
    session, run = synced
    ev = recording_events(session.rig_log())
    cam = "cam1"
    edges = {r: [Edge.from_dict(e) for e in rs.cameras[cam].edges if e.get("label") is not None]
             for r, rs in run.recordings.items() if cam in rs.cameras}
    names = sorted(edges, key=lambda r: -len(edges[r]))
    one = fit_camera(cam, 240, {names[0]: edges[names[0]]}, ev, 1001 / 30000)
    all_ = fit_camera(cam, 240, edges, ev, 1001 / 30000)
    assert all_.frame_period_sigma_s < 0.9 * one.frame_period_sigma_s
    assert all_.readout_sigma_s < one.readout_sigma_s
    tl = truth.timeline(names[0], cam)
    assert abs(all_.frame_period_s / tl.frame_period - 1) < 4 * all_.frame_period_sigma_s / tl.frame_period + 1e-6
