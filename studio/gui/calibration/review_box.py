"""Accept or reject a camera's calibration, with the reviewer's name and a note."""

from __future__ import annotations

import getpass

from PySide6.QtCore import Signal
from PySide6.QtWidgets import QGridLayout, QGroupBox, QLabel, QLineEdit, QPushButton

from studio.calibration.result import Review
from studio.gui.calibration.camera_list import REVIEW_COLOURS


def _user() -> str:
    try:
        return getpass.getuser()
    except (KeyError, OSError):   # no passwd entry (containers)
        return ""


class ReviewBox(QGroupBox):
    """``decided(status, reviewer, note)`` when Accept (Ctrl+Shift+A) or Reject (Ctrl+Shift+J) is pressed."""

    decided = Signal(str, str, str)

    def __init__(self, parent=None):
        super().__init__("Review", parent)
        grid = QGridLayout(self)
        self.status = QLabel("—")
        self.status.setWordWrap(True)
        grid.addWidget(self.status, 0, 0, 1, 3)
        grid.addWidget(QLabel("Reviewer"), 1, 0)
        self.reviewer = QLineEdit(_user())
        grid.addWidget(self.reviewer, 1, 1, 1, 2)
        grid.addWidget(QLabel("Note"), 2, 0)
        self.note = QLineEdit()
        self.note.setPlaceholderText("why (kept with the decision)")
        grid.addWidget(self.note, 2, 1, 1, 2)
        # the shortcuts live on the panel (active only when it has focus), not on the buttons,
        # whose shortcuts would act from any panel of the main window
        self.accept_button = QPushButton("Accept")
        self.accept_button.setToolTip("Accept this camera's calibration — Ctrl+Shift+A")
        self.reject_button = QPushButton("Reject")
        self.reject_button.setToolTip("Reject it (recorded in the session with your note) — Ctrl+Shift+J")
        self.accept_button.clicked.connect(lambda: self.decide("accepted"))
        self.reject_button.clicked.connect(lambda: self.decide("rejected"))
        grid.addWidget(self.accept_button, 3, 1)
        grid.addWidget(self.reject_button, 3, 2)

    def decide(self, status: str) -> None:
        """As if the Accept (``accepted``) or Reject (``rejected``) button were pressed."""
        self.decided.emit(status, self.reviewer.text().strip(), self.note.text().strip())

    def show_review(self, camera: str | None, review: Review | None) -> None:
        if camera is None or review is None:
            self.status.setText("—")
            return
        colour = REVIEW_COLOURS.get(review.status, "#9a9a9a")
        who = f" by {review.reviewer}" if review.reviewer else ""
        when = f" at {review.time}" if review.time else ""
        note = f"<br><i>{review.note}</i>" if review.note else ""
        self.status.setText(f"{camera}: <b style='color:{colour}'>{review.status}</b>{who}{when}{note}")
