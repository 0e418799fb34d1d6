"""The calibration review as a Qt-free model: exclusions, queued re-solves, verdicts, decisions.

:class:`ReviewModel` holds what the supervisor is reviewing — the session's calibrations, the
thresholds (and whether they are the saved ones), the patches the supervisor wants excluded, the
re-solve running and those queued behind it — and the rules about it: the verdict of every
camera (:func:`studio.calibration.review.camera_checks`), which patches can be toggled, when a
re-solve starts or waits, when a decision may be recorded (:func:`decision_problem`, also used by
``studio calibrate review``). The review panel binds to it and runs the steps of
:mod:`studio.app.review_steps` in the engine; nothing here touches a file or Qt.

Signals (psygnal) fire on the thread that called the method — the GUI thread for the panel.
"""

from __future__ import annotations

from pathlib import Path

from psygnal import Signal

from studio.calibration.result import CameraCalibration, Thresholds
from studio.calibration.review import CameraChecks, camera_checks

__all__ = ["ReviewModel", "TOGGLEABLE", "decision_problem"]

#: patch flags a supervisor may exclude or bring back; the others were left out by the measurement
TOGGLEABLE = ("ok", "outlier", "excluded")


def decision_problem(session, camera: str, reviewer: str, pending: set[str] | None = None,
                     busy: bool = False) -> str:
    """Why a decision on ``camera`` cannot be recorded now ("" when it can). One rule for the
    panel and the CLI: a camera of the rig, with a calibration, no exclusion waiting for its
    re-solve, not being re-solved, and a reviewer's name."""
    ids = [c.id for c in session.manifest.rig.cameras]
    if camera not in ids:
        return f"the rig has no camera {camera!r}; its cameras are {', '.join(ids)}"
    from studio.calibration import store

    if not session.path(store.calibration_path(camera)).exists():
        return (f"{camera} has no radiometric calibration yet; run: studio calibrate radiometric "
                f"{session.root} --camera {camera}")
    if busy:
        return f"{camera} is being re-solved; review the new fit once it is shown"
    if pending:
        return (f"{camera} has exclusions that were not re-solved ({', '.join(sorted(pending))}); "
                "re-solve it (Ctrl+R) before deciding")
    if not reviewer.strip():
        return "enter the reviewer's name before accepting or rejecting"
    return ""


class ReviewModel:
    """What the supervisor reviews, and the rules of reviewing it (see the module docstring)."""

    loaded = Signal()                  # a session's calibrations replaced the previous ones
    camera_changed = Signal(str)       # a camera's calibration, exclusions or decision changed
    thresholds_changed = Signal()      # every verdict may have changed

    def __init__(self) -> None:
        self.session = None
        self.root: Path | None = None
        self.cals: dict[str, CameraCalibration] = {}
        self.errors: dict[str, str] = {}
        self.thresholds = Thresholds()
        self.saved_thresholds: Thresholds | None = None   # as stored in the session (None: never saved)
        self.checks: dict[str, CameraChecks] = {}
        self.wanted: dict[str, set[str]] = {}    # camera → patches the supervisor wants excluded
        self.resolving: str | None = None        # camera whose re-solve runs
        self.queued: set[str] = set()            # cameras whose exclusions changed meanwhile
        self.plots: dict = {}                    # camera → studio.app.review_plots.CameraPlots of its fit

    # -- loading -----------------------------------------------------------------------------
    def load(self, loaded) -> None:
        """Take a :class:`studio.app.review_steps.LoadedSession` (read in the engine)."""
        self.root, self.session = loaded.root, loaded.session
        self.cals, self.errors = dict(loaded.cals), dict(loaded.errors)
        self.wanted = {cam: set(cal.excluded) for cam, cal in self.cals.items()}
        self.plots = dict(getattr(loaded, "plots", {}) or {})
        self.queued.clear()
        self.resolving = None
        self.thresholds = loaded.thresholds
        self.saved_thresholds = loaded.thresholds if loaded.thresholds_saved else None
        self._grade()
        self.loaded.emit()

    @property
    def thresholds_saved(self) -> bool:
        """Whether the thresholds in force are the ones saved in the session."""
        return self.saved_thresholds is not None and self.saved_thresholds == self.thresholds

    def filters(self) -> dict[str, str | None]:
        return {c.id: c.filter for c in self.session.manifest.rig.cameras} if self.session else {}

    def camera_rows(self) -> list[tuple[str, str]]:
        """(camera, ``short|full`` description) of every rig camera, in rig order."""
        if self.session is None:
            return []
        return [(c.id, (f"{c.pair}{c.side[0].upper()} {'filtered' if c.filter else 'clear'}"
                        f"|pair {c.pair} {c.side}, {c.filter or 'no filter'}"))
                for c in self.session.manifest.rig.cameras]

    # -- verdicts ----------------------------------------------------------------------------
    def _grade(self, cameras=None) -> None:
        for cam in cameras if cameras is not None else list(self.cals):
            self.checks[cam] = camera_checks(self.cals[cam], self.thresholds)
        for cam in set(self.checks) - set(self.cals):
            del self.checks[cam]

    def set_thresholds(self, thresholds: Thresholds) -> bool:
        """Grade every camera against new thresholds (not saved); False if nothing changed."""
        if thresholds == self.thresholds:
            return False
        self.thresholds = thresholds
        self._grade()
        self.thresholds_changed.emit()
        return True

    def thresholds_stored(self, thresholds: Thresholds) -> None:
        self.saved_thresholds = thresholds

    # -- exclusions --------------------------------------------------------------------------
    def pending(self, camera: str | None) -> set[str]:
        """Patches whose exclusion the supervisor changed and whose re-solve was not stored."""
        if camera not in self.cals:
            return set()
        p = self.cals[camera].patches
        stored = {p.key(i) for i, f in enumerate(p.flag) if f == "excluded"}
        return self.wanted.get(camera, set()) ^ stored

    def toggle(self, camera: str, keys: list[str], exclude: bool) -> tuple[list[str], list[str]]:
        """Exclude (or include) patches; returns (keys changed, keys refused: left out by the
        measurement, so they cannot be brought in)."""
        if camera not in self.cals:
            return [], list(keys)
        p = self.cals[camera].patches
        flags = {p.key(i): f for i, f in enumerate(p.flag)}
        refused = [k for k in keys if flags.get(k) not in TOGGLEABLE]
        ok = [k for k in keys if k not in refused]
        wanted = self.wanted.setdefault(camera, set())
        (wanted.update if exclude else wanted.difference_update)(ok)
        if ok:
            self.camera_changed.emit(camera)
        return ok, refused

    def is_excluded(self, camera: str, key: str) -> bool:
        return key in self.wanted.get(camera, set())

    # -- re-solves ---------------------------------------------------------------------------
    def begin_resolve(self, camera: str) -> list[str] | None:
        """The exclusions to re-solve ``camera`` with now, or None: it was queued behind the
        running re-solve (or is not calibrated)."""
        if camera not in self.cals:
            return None
        if self.resolving is not None:
            self.queued.add(camera)
            return None
        self.resolving = camera
        return sorted(self.wanted.get(camera, set()))

    def resolve_ended(self, cal: CameraCalibration | None = None, plots=None) -> str | None:
        """A re-solve ended (``cal``: its stored result, ``plots`` its plots' arrays; None: failed
        or cancelled). Returns the next queued camera whose exclusions still differ from its
        stored fit, if any."""
        self.resolving = None
        if cal is not None:
            self.cals[cal.camera] = cal
            if plots is not None:
                self.plots[cal.camera] = plots
            else:
                self.plots.pop(cal.camera, None)
            self._grade([cal.camera])
            self.camera_changed.emit(cal.camera)
        while self.queued:
            cam = self.queued.pop()
            if cam in self.cals and self.wanted.get(cam, set()) != set(self.cals[cam].excluded):
                return cam
        return None

    def cancel_queued(self) -> None:
        self.queued.clear()

    # -- decisions ---------------------------------------------------------------------------
    def decision_problem(self, camera: str, reviewer: str) -> str:
        if self.session is None:
            return "open a session first"
        return decision_problem(self.session, camera, reviewer, self.pending(camera),
                                busy=camera == self.resolving or camera in self.queued)

    def reviewed(self, cal: CameraCalibration) -> None:
        self.cals[cal.camera] = cal
        self._grade([cal.camera])
        self.camera_changed.emit(cal.camera)
