"""Dialog choosing the camera pair's six-primary model: library camera, filter and light, or a
saved model file (JSON)."""

from __future__ import annotations

from PySide6.QtWidgets import (QComboBox, QDialog, QDialogButtonBox, QFileDialog, QFormLayout,
                               QLabel, QPushButton, QVBoxLayout)

from studio.core import library
from studio.core.primaries import SixPrimaryModel


class ModelDialog(QDialog):
    """``model()`` builds the chosen :class:`SixPrimaryModel` (raises ValueError/KeyError)."""

    def __init__(self, parent=None, current: SixPrimaryModel | None = None):
        super().__init__(parent)
        self.setWindowTitle("Camera-pair model")
        self.path: str | None = None
        self.camera = QComboBox()
        self.camera.addItems(library.camera_names())
        self.camera.setCurrentText(library.DEFAULT_CAMERA)
        self.filter = QComboBox()
        self.filter.setEditable(True)
        self.filter.addItems(library.filter_names())
        self.filter.setCurrentText(library.DEFAULT_FILTER)
        self.filter.setToolTip("A built-in filter, or the path of a CSV (wavelength_nm, transmittance)")
        browse_filter = QPushButton("Filter CSV…")
        browse_filter.clicked.connect(self._browse_filter)
        self.light = QComboBox()
        self.light.addItems([n for n in library.illuminant_names() if n.startswith(("LED", "D65", "A"))])
        self.light.setCurrentText(library.DEFAULT_ILLUMINANT)
        load = QPushButton("Load model file…")
        load.clicked.connect(self._browse_model)
        self.source = QLabel(f"Current: {current.name}" if current else "")
        self.source.setWordWrap(True)
        form = QFormLayout()
        form.addRow("Camera (both sides)", self.camera)
        form.addRow("Filter (right camera)", self.filter)
        form.addRow("", browse_filter)
        form.addRow("Light", self.light)
        buttons = QDialogButtonBox(QDialogButtonBox.StandardButton.Ok | QDialogButtonBox.StandardButton.Cancel)
        buttons.accepted.connect(self.accept)
        buttons.rejected.connect(self.reject)
        lay = QVBoxLayout(self)
        lay.addWidget(QLabel("Responses are measured camera sensitivities (colour-science); calibrated "
                             "responses from the radiometric stage are loaded as model files."))
        lay.addLayout(form)
        lay.addWidget(load)
        lay.addWidget(self.source)
        lay.addWidget(buttons)

    def _browse_filter(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Filter transmittance", "", "CSV (*.csv)")
        if path:
            self.filter.setCurrentText(path)

    def _browse_model(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Camera-pair model", "", "Model (*.json)")
        if path:
            self.path = path
            self.source.setText(f"Model file: {path}")

    def model(self) -> SixPrimaryModel:
        if self.path:
            return SixPrimaryModel.load(self.path)
        return SixPrimaryModel.from_library(self.camera.currentText(), self.filter.currentText(),
                                            self.light.currentText())
