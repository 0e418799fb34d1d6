"""The export dialog: a processed take → a USD scene with its textures, maps and cameras, OBJ/PLY
(what ``studio export`` does, the same step: :func:`studio.perfcap.export_take.export_take`).

Binds only: the options are :class:`ExportOptions`, the default destination
:func:`default_usd_path`; the export runs in the engine with a progress bar and Cancel, and the
dialog shows the step's summary when it ends.
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Signal
from PySide6.QtWidgets import (QCheckBox, QComboBox, QDialog, QFileDialog, QFormLayout, QHBoxLayout, QLabel,
                               QLineEdit, QProgressBar, QPushButton, QVBoxLayout, QWidget)

from studio.perfcap.export_take import EXPORT_MAPS, ExportOptions, default_usd_path, export_take

__all__ = ["ExportDialog"]


class ExportDialog(QDialog):
    """``exported(summary)`` when an export finished, ``export_failed(message)`` otherwise."""

    exported = Signal(dict)
    export_failed = Signal(str)

    def __init__(self, window, session, takes: list[str], take: str | None = None, parent: QWidget | None = None):
        super().__init__(parent)
        self.setWindowTitle("Export take as USD")
        self.window, self.session = window, session
        self.bridge = None
        self.take = QComboBox()
        self.take.addItems(takes)
        if take in takes:
            self.take.setCurrentText(take)
        self.path = QLineEdit()
        self.path.setMinimumWidth(420)
        self.take.currentTextChanged.connect(lambda t: self.path.setText(str(default_usd_path(session, t))))
        self.path.setText(str(default_usd_path(session, self.take.currentText())))
        browse = QPushButton("Browse…")
        browse.clicked.connect(self._browse)
        where = QHBoxLayout()
        where.addWidget(self.path, 1)
        where.addWidget(browse)
        self.obj, self.ply, self.cameras = QCheckBox("OBJ + MTL + PNG per flash"), QCheckBox("PLY per flash"), \
            QCheckBox("the rig's cameras (UsdGeomCamera)")
        for box in (self.obj, self.ply, self.cameras):
            box.setChecked(True)
        self.maps = {m: QCheckBox(m.replace("_", " ")) for m in EXPORT_MAPS}
        maps_row = QHBoxLayout()
        for box in self.maps.values():
            box.setChecked(True)
            maps_row.addWidget(box)
        form = QFormLayout()
        form.addRow("Take", self.take)
        form.addRow("USD file", where)
        form.addRow("Maps (EXR, bound as looks)", maps_row)
        form.addRow("Also", self.obj)
        form.addRow("", self.ply)
        form.addRow("", self.cameras)
        self.progress = QProgressBar()
        self.progress.setRange(0, 1000)
        self.message = QLabel("The scene's textures go into <name>_files/ beside it.")
        self.message.setWordWrap(True)
        self.export_button = QPushButton("Export")
        self.export_button.setDefault(True)
        self.export_button.clicked.connect(self.start)
        self.cancel_button = QPushButton("Close")
        self.cancel_button.clicked.connect(self._cancel_or_close)
        buttons = QHBoxLayout()
        buttons.addStretch(1)
        buttons.addWidget(self.export_button)
        buttons.addWidget(self.cancel_button)
        lay = QVBoxLayout(self)
        lay.addLayout(form)
        lay.addWidget(self.progress)
        lay.addWidget(self.message)
        lay.addLayout(buttons)

    def options(self) -> ExportOptions:
        return ExportOptions(obj=self.obj.isChecked(), ply=self.ply.isChecked(), cameras=self.cameras.isChecked(),
                             maps=tuple(m for m, box in self.maps.items() if box.isChecked()))

    def _browse(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "USD file", self.path.text(), "USD (*.usdc *.usda *.usd)")
        if path:
            self.path.setText(path)

    def start(self) -> None:
        """Run the export in the engine (progress here and in the activity panel)."""
        take, usd, opt = self.take.currentText(), Path(self.path.text()).expanduser(), self.options()
        self.bridge = self.window.engine_bridge.create(export_take, self.session, take, usd, opt,
                                                       name=f"export {take}")
        self.bridge.progressed.connect(lambda f, m: (self.progress.setValue(int(f * 1000)), self.message.setText(m)))
        self.bridge.finished.connect(self._done)
        self.bridge.failed.connect(lambda msg, tb: self._ended(f"Export failed: {msg}"))
        self.bridge.cancelled.connect(lambda: self._ended("Export cancelled; no scene was written."))
        self.export_button.setEnabled(False)
        self.cancel_button.setText("Cancel")
        self.window.engine_bridge.start(self.bridge)

    def _done(self, summary: dict) -> None:
        self.bridge = None
        self.export_button.setEnabled(True)
        self.cancel_button.setText("Close")
        self.progress.setValue(1000)
        self.message.setText(f"{summary['usd']}: {summary['flashes']} flashes, looks {', '.join(summary['looks'])}, "
                             f"{len(summary['cameras'])} cameras ({summary['seconds']:.1f} s). Open it in usdview "
                             "or Blender (File → Import → Universal Scene Description).")
        self.exported.emit(summary)

    def _ended(self, message: str) -> None:
        self.bridge = None
        self.export_button.setEnabled(True)
        self.cancel_button.setText("Close")
        self.message.setText(message)
        self.export_failed.emit(message)

    def _cancel_or_close(self) -> None:
        if self.bridge is not None:
            self.bridge.job.cancel()
        else:
            self.close()
