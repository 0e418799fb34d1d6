"""The geometry & sync review as a Qt-free model: verdicts, excluded views, re-solves, decisions.

:class:`GeoReviewModel` holds what the supervisor reviews — a :class:`~studio.app.geo_review_steps.GeoReview`
read in the engine, the thresholds in force (and whether they are the saved ones), the views the
supervisor wants excluded, whether a re-solve runs — and the rules: every camera's, pair's and
sync's verdict (:mod:`studio.calibration.geometric.review`), when an exclusion needs a re-solve,
when a decision may be recorded (:meth:`decision_problem`). The panel binds to it and runs the
steps of :mod:`studio.app.geo_review_steps` in the engine; nothing here touches a file or Qt.

Signals (psygnal) fire on the thread that called the method — the GUI thread for the panel.
"""

from __future__ import annotations

from psygnal import Signal

from studio.calibration.geometric.review import (GeometryThresholds, Verdict, camera_verdict, pair_verdict,
                                                 sync_verdict)
from studio.calibration.geometric.review_store import decision_for, fit_id
from studio.calibration.result import Review
from studio.calibration.review import overall

__all__ = ["GeoReviewModel", "SYNC_SUBJECT"]

#: the decision subject of the session's strobe sync as a whole
SYNC_SUBJECT = "sync"


class GeoReviewModel:
    """What the supervisor reviews, and the rules of reviewing it (module docstring)."""

    loaded = Signal()
    changed = Signal()                 # verdicts, exclusions or decisions changed

    def __init__(self) -> None:
        self.review = None
        self.thresholds = GeometryThresholds()
        self.saved_thresholds: GeometryThresholds | None = None
        self.wanted: dict[str, set[str]] = {}
        self.resolving = False
        self.cameras: dict[str, Verdict] = {}
        self.pairs: dict[str, Verdict] = {}
        self.sync: dict[str, Verdict] = {}          # "recording/camera" → verdict

    # -- loading -------------------------------------------------------------------------------
    def load(self, review) -> None:
        self.review = review
        self.thresholds = review.thresholds
        self.saved_thresholds = review.thresholds if review.state.get("thresholds") else None
        self.wanted = {c: set(v) for c, v in review.state.get("excluded", {}).items()}
        self.resolving = False
        self._grade()
        self.loaded.emit()

    def _grade(self) -> None:
        r = self.review
        if r is None:
            return
        self.cameras = {c: camera_verdict(d, self.thresholds) for c, d in r.diagnostics.items()}
        self.pairs = {p: pair_verdict(d, self.thresholds) for p, d in r.pairs.items()}
        self.sync = {f"{rec}/{cam}": sync_verdict(f"{rec}/{cam}", t.edge_rms_us, t.missed_share, t.synced,
                                                  self.thresholds)
                     for rec, cams in r.sync.items() for cam, t in cams.items()}

    @property
    def thresholds_saved(self) -> bool:
        return self.saved_thresholds is not None and self.saved_thresholds == self.thresholds

    def set_thresholds(self, thresholds: GeometryThresholds) -> bool:
        if thresholds == self.thresholds:
            return False
        self.thresholds = thresholds
        self._grade()
        self.changed.emit()
        return True

    def thresholds_stored(self, thresholds: GeometryThresholds) -> None:
        self.saved_thresholds = thresholds

    def sync_overall(self) -> str:
        return overall(v.overall for v in self.sync.values())

    # -- exclusions ----------------------------------------------------------------------------
    def outlier_views(self, camera: str) -> list[str]:
        d = self.review.diagnostics.get(camera) if self.review else None
        return [v for v, bad in zip(d.views, d.view_outlier) if bad] if d is not None else []

    def toggle(self, camera: str, views: list[str], exclude: bool) -> list[str]:
        """Exclude (or bring back) views of ``camera``; returns the views whose state changed."""
        if self.review is None or camera not in self.review.geometries:
            return []
        known = set(self.review.geometries[camera].views_used) | set(self.wanted.get(camera, set()))
        wanted = self.wanted.setdefault(camera, set())
        changed = [v for v in views if v in known and (v in wanted) != exclude]
        (wanted.update if exclude else wanted.difference_update)(changed)
        if changed:
            self.changed.emit()
        return changed

    def exclusions(self) -> dict[str, list[str]]:
        return {c: sorted(v) for c, v in self.wanted.items() if v}

    def pending(self) -> bool:
        """Whether the exclusions differ from those the stored fit was solved with."""
        if self.review is None:
            return False
        stored = {c: set(v) for c, v in self.review.state.get("excluded", {}).items() if v}
        return {c: v for c, v in self.wanted.items() if v} != stored

    def begin_resolve(self) -> dict[str, list[str]] | None:
        """The exclusions to re-solve with, or None (one runs already, or nothing to do)."""
        if self.review is None or self.resolving or not self.pending():
            return None
        self.resolving = True
        return self.exclusions()

    def resolve_ended(self, review=None) -> None:
        self.resolving = False
        if review is not None:
            self.review = review
            self._grade()
        self.changed.emit()

    # -- decisions -----------------------------------------------------------------------------
    def subjects(self) -> list[str]:
        """What can be accepted or rejected: every calibrated camera, every pair, the sync."""
        if self.review is None:
            return []
        return list(self.review.geometries) + list(self.review.pairs) + ([SYNC_SUBJECT] if self.review.sync else [])

    def fit(self, subject: str) -> str:
        """The fit a decision on ``subject`` is about (a pair's: both cameras')."""
        g = self.review.geometries
        if subject in g:
            return fit_id(g[subject])
        if subject in self.review.pairs:
            p = self.review.pairs[subject]
            return fit_id(g[p.left]) + "&" + fit_id(g[p.right])
        return ""

    def decision(self, subject: str) -> Review:
        if self.review is None:
            return Review()
        return decision_for(self.review.state, subject, self.fit(subject))

    def verdict(self, subject: str) -> str:
        if subject in self.cameras:
            return self.cameras[subject].overall
        if subject in self.pairs:
            return self.pairs[subject].overall
        if subject == SYNC_SUBJECT:
            return self.sync_overall()
        return "none"

    def decision_problem(self, subject: str, reviewer: str) -> str:
        """Why a decision on ``subject`` cannot be recorded now ("" when it can)."""
        if self.review is None:
            return "open a session first"
        if subject not in self.subjects():
            return f"{subject!r} has nothing to review (calibrated: {', '.join(self.subjects()) or 'nothing'})"
        if self.resolving:
            return "the rig is being re-solved; review the new fit once it is shown"
        if self.pending() and subject != SYNC_SUBJECT:
            return "some excluded views were not re-solved; re-solve (Ctrl+R) before deciding"
        if not reviewer.strip():
            return "enter the reviewer's name before accepting or rejecting"
        return ""

    def decided(self, state: dict) -> None:
        self.review.state = state
        self.changed.emit()
