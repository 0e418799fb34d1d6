"""Test data for the calibration review panel: a virtual shoot calibrated by the real pipeline.

:func:`make_calibrated_session` renders a short virtual shoot (the tiny preset: 8 cameras at
320×240 with both charts and the multispectral capture), runs
:func:`studio.calibration.pipeline.calibrate_session` on it, and then makes ``BAD_CAMERA``
deliberately bad the way a shoot goes wrong: glare on four patches (:data:`CORRUPTED`) and a shadow
over the grey patches (their codes 6 % low), re-fitted with the pipeline's own
:func:`~studio.calibration.pipeline.solve` — so its badges fail and its outliers show. Re-solves in
the tests use the pipeline's real :func:`~studio.calibration.pipeline.resolve`.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from studio.calibration import store
from studio.calibration.result import Review

BAD_CAMERA = "cam5"
CORRUPTED = ["colorchecker24/orange", "colorchecker24/cyan", "sg140/patch40", "sg140/patch120"]
W, H = 320, 240


def chart_corners(root: Path, camera: str = BAD_CAMERA, chart: str = "colorchecker24") -> np.ndarray:
    """(4, 2) where the pipeline found ``chart`` in ``camera``'s footage (TL, TR, BR, BL; px)."""
    return np.asarray(store.load_calibration(root, camera).detections[chart]["corners"])


def make_calibrated_session(root: Path, seed: int = 3) -> Path:
    """Render, calibrate and spoil (``BAD_CAMERA``) a virtual session at ``root`` (…/session)."""
    from studio.calibration.pipeline import CalibrationOptions, calibrate_session, patch_data, solve
    from studio.session import Session
    from studio.synth.presets import PRESETS
    from studio.synth.synthesize import synthesize

    assert root.name == "session"
    synthesize(None, root.parent, replace(PRESETS["tiny"], frames=1, chart_frames=3, board_frames=1),
               expressions=["neutral"], seed=seed)
    run = calibrate_session(None, root)
    assert not run.errors, run.errors
    cal = run.calibrations[BAD_CAMERA]
    data = patch_data(cal)
    keys = [f"{c}/{n}" for c, n in zip(data.chart, data.name)]
    code = data.code.copy()
    for k in CORRUPTED:                       # glare: brighter, bluish-white highlights
        code[keys.index(k)] += (0.10, 0.12, 0.16)
    code[data.neutral] *= 0.94                # a shadow over the grey patches
    data = replace(data, code=np.clip(code, 0.0, 0.99))
    camera = Session.open(root).manifest.rig.camera(BAD_CAMERA)
    bad = solve(BAD_CAMERA, data, np.asarray(cal.provenance["light"]), filter_name=camera.filter,
                options=CalibrationOptions(), provenance={"inputs": cal.provenance["inputs"],
                                                          "spoiled_by": "test: glare and a shadow"})
    store.save_calibration(root, bad)
    return root


def mark_reviewed(root: Path) -> None:
    """Give one camera an earlier decision (as a supervisor would have left it)."""
    store.set_review(root, "cam1", Review("accepted").status, "earlier reviewer", "looked fine")
