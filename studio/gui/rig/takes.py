"""Takes: name (counting up), expression, start/stop, an unmistakable REC banner, the take list."""

from __future__ import annotations

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (QComboBox, QDoubleSpinBox, QGroupBox, QHBoxLayout, QLabel, QLineEdit,
                               QListWidget, QPushButton, QVBoxLayout)

EXPRESSIONS = ["neutral", "smile", "frown", "anger", "disgust", "fear", "surprise", "sadness",
               "talking", "after exercise"]
BANNER = {"idle": ("no take", "#30363d", "#c9d1d9"),
          "starting": ("● STARTING — recording, strobe follows the lead-in", "#9e6a03", "white"),
          "recording": ("● REC", "#da3633", "white"),
          "stopping": ("■ STOPPING — strobe off, recording ends after the tail", "#9e6a03", "white"),
          "failed": ("✖ TAKE FAILED — see the rig log", "#6e1b1b", "#ffb3ae")}


class TakeBox(QGroupBox):
    """``start_requested(name, expression, lead_s, tail_s)`` / ``stop_requested()``."""

    start_requested = Signal(str, str, float, float)
    stop_requested = Signal()

    def __init__(self):
        super().__init__("Take")
        lay = QVBoxLayout(self)
        row = QHBoxLayout()
        self.name = QLineEdit()
        self.name.setPlaceholderText("take name")
        self.name.setToolTip("counts up after each take (take-001, take-002, …)")
        self.expression = QComboBox()
        self.expression.setEditable(True)
        self.expression.addItems(EXPRESSIONS)
        self.lead = QDoubleSpinBox()
        self.tail = QDoubleSpinBox()
        for spin, value, tip in ((self.lead, 0.4, "s of dark after record start, before the strobe (≥ every "
                                  "camera's start latency)"), (self.tail, 0.2, "s of dark after the strobe stops")):
            spin.setRange(0.0, 5.0)
            spin.setDecimals(2)
            spin.setSingleStep(0.05)
            spin.setSuffix(" s")
            spin.setValue(value)
            spin.setToolTip(tip)
        row.addWidget(QLabel("Name"))
        row.addWidget(self.name, 2)
        row.addWidget(QLabel("Expression"))
        row.addWidget(self.expression, 2)
        row.addWidget(QLabel("lead"))
        row.addWidget(self.lead)
        row.addWidget(QLabel("tail"))
        row.addWidget(self.tail)
        lay.addLayout(row)
        buttons = QHBoxLayout()
        self.start_button = QPushButton("▶ Start take  (F5)")
        self.stop_button = QPushButton("■ Stop take  (F6)")
        for b in (self.start_button, self.stop_button):
            b.setStyleSheet("QPushButton { font-weight:bold; padding:5px 12px; }")
        self.start_button.setToolTip("strobe configured, record all, lead-in, strobe on")
        self.stop_button.setToolTip("strobe off, tail, stop recording on all cameras")
        self.start_button.clicked.connect(self._start)
        self.stop_button.clicked.connect(self.stop_requested.emit)
        self.banner = QLabel()
        self.banner.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.banner.setMinimumWidth(260)
        buttons.addWidget(self.start_button)
        buttons.addWidget(self.stop_button)
        buttons.addWidget(self.banner, 1)
        lay.addLayout(buttons)
        self.list = QListWidget()
        self.list.setMaximumHeight(90)
        self.list.setToolTip("takes of the open session (newest first)")
        lay.addWidget(self.list)
        self.show_state("idle")

    def _start(self) -> None:
        self.start_requested.emit(self.name.text().strip(), self.expression.currentText().strip(),
                                  self.lead.value(), self.tail.value())

    def show_state(self, state: str, clock: str = "", connected: bool = True) -> None:
        text, bg, fg = BANNER.get(state, BANNER["idle"])
        if state == "recording" and clock:
            text = f"● REC  {clock}"
        self.state = state
        self.banner.setText(text)
        self.banner.setStyleSheet(f"QLabel {{ background:{bg}; color:{fg}; font-weight:bold; font-size:15px; "
                                  "font-family:monospace; border-radius:4px; padding:4px 10px; }")
        busy = state in ("starting", "recording", "stopping")
        self.start_button.setEnabled(connected and not busy)
        self.stop_button.setEnabled(connected and state in ("starting", "recording", "failed"))
        for w in (self.name, self.expression, self.lead, self.tail):
            w.setEnabled(not busy)

    def show_takes(self, takes) -> None:
        """The session's takes (``studio.session.Take``), newest first."""
        self.list.clear()
        for t in reversed(takes):
            length = f"{t.stop - t.start:.1f} s" if t.start is not None and t.stop is not None else "running"
            footage = f"{len(t.videos)} videos" if t.videos else "footage not imported"
            self.list.addItem(f"{t.name} · {t.expression or '—'} · {length} · {footage}")
