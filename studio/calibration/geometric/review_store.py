"""The geometry & sync review's state in a session: thresholds, decisions, excluded views.

One JSON file, ``calibration/geometric/review.json`` (written atomically, read-modify-write under
the session's lock — :func:`studio.session.writer.session_lock` — and recorded as the manifest
artifact ``geometric-review`` through the one session writer)::

    {"format": "studio.geometric-review", "version": 1,
     "thresholds": {check: [pass, warn]},            # studio.calibration.geometric.review
     "decisions": {subject: {status, reviewer, time, note, fit}},
     "excluded": {camera: [view, ...]}}              # views the next solve leaves out

A subject is a camera id (its geometry), a pair ``camL-camR`` or ``sync``. ``fit`` identifies the
calibration the decision was made on (the geometry's creation time and RMS): a decision made on an
earlier fit reads back as pending (:func:`decision_for`). Nothing here is ever unpickled.
"""

from __future__ import annotations

import datetime as _dt
import json
from pathlib import Path

from studio.calibration.geometric.review import GeometryThresholds
from studio.calibration.result import Review
from studio.session import writer
from studio.session.atomic import write_json_atomic
from studio.session.manifest import Artifact
from studio.session.session import Session

__all__ = ["REVIEW_PATH", "ReviewStoreError", "load_state", "load_thresholds", "save_thresholds", "load_exclusions",
           "save_exclusions", "set_decision", "decision_for", "fit_id"]

REVIEW_PATH = "calibration/geometric/review.json"
_FORMAT = {"format": "studio.geometric-review", "version": 1}


class ReviewStoreError(ValueError):
    """The review file is damaged or foreign."""


def _session(session) -> Session:
    return session if isinstance(session, Session) else Session.open(session, check_files=False)


def load_state(session) -> dict:
    """The review file's content (an empty state when there is none)."""
    s = _session(session)
    path = s.path(REVIEW_PATH)
    if not path.exists():
        return {**_FORMAT, "thresholds": {}, "decisions": {}, "excluded": {}}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ReviewStoreError(f"{path}: unreadable ({e}); delete it to start the review afresh") from None
    if not isinstance(data, dict) or data.get("format") != _FORMAT["format"]:
        raise ReviewStoreError(f"{path} is not a geometry review file")
    for key in ("thresholds", "decisions", "excluded"):
        if not isinstance(data.setdefault(key, {}), dict):
            raise ReviewStoreError(f"{path}: {key!r} must be an object")
    return data


def _change(session, fn) -> dict:
    """Apply ``fn(state)`` to the state on disk, under the session's lock; write and record it."""
    s = _session(session)
    with writer.session_lock(s.root):
        state = load_state(s)
        fn(state)
        write_json_atomic(s.path(REVIEW_PATH), state)
        s.add_artifact(Artifact("geometric-review", "geometric-review", REVIEW_PATH, step="review geometric"))
    return state


def load_thresholds(session) -> GeometryThresholds:
    try:
        return GeometryThresholds.from_dict(load_state(session)["thresholds"])
    except ValueError as e:
        raise ReviewStoreError(f"{REVIEW_PATH}: {e}") from None


def save_thresholds(session, thresholds: GeometryThresholds) -> GeometryThresholds:
    _change(session, lambda st: st.__setitem__("thresholds", thresholds.to_dict()))
    return thresholds


def load_exclusions(session) -> dict[str, list[str]]:
    """camera → views the supervisor excluded (empty when none; a session without a review file
    has none)."""
    s = _session(session)
    if not s.path(REVIEW_PATH).exists():
        return {}
    return {str(c): sorted(map(str, v)) for c, v in load_state(s)["excluded"].items()}


def save_exclusions(session, exclusions: dict[str, list[str]]) -> None:
    clean = {c: sorted(set(v)) for c, v in exclusions.items() if v}
    _change(session, lambda st: st.__setitem__("excluded", clean))


def fit_id(geo) -> str:
    """What identifies a stored geometry's fit (its creation time and RMS)."""
    return f"{geo.provenance.get('created', '')}|{geo.rms_px:.6f}"


def set_decision(session, subject: str, status: str, reviewer: str, note: str = "", fit: str = "") -> Review:
    """Record accept/reject of ``subject`` (UTC time); returns the decision."""
    review = Review(status, reviewer, _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"), note)

    def put(st):
        st["decisions"][subject] = {"status": review.status, "reviewer": review.reviewer, "time": review.time,
                                    "note": review.note, "fit": fit}

    _change(session, put)
    return review


def decision_for(state: dict, subject: str, fit: str = "") -> Review:
    """The stored decision of ``subject``; pending when none, or when it was made on another fit."""
    d = state.get("decisions", {}).get(subject)
    if not isinstance(d, dict):
        return Review()
    if fit and d.get("fit", "") and d.get("fit") != fit:
        return Review("pending", "", "", f"previous decision ({d.get('status')} by {d.get('reviewer')}) was made on "
                                         "an earlier fit")
    try:
        return Review(str(d.get("status", "pending")), str(d.get("reviewer", "")), str(d.get("time", "")),
                      str(d.get("note", "")))
    except ValueError:
        return Review()
