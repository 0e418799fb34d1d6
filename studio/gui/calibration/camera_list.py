"""The camera list: one row per rig camera with its badges and the supervisor's decision."""

from __future__ import annotations

from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QBrush, QColor, QFont, QPen
from PySide6.QtWidgets import (QAbstractItemView, QHeaderView, QStyle, QStyledItemDelegate, QStyleOptionViewItem,
                               QTableWidget, QTableWidgetItem)

from studio.calibration.review import CHECKS, CameraChecks
from studio.gui.calibration.style import badge_colour

REVIEW_COLOURS = {"accepted": "#2e9d57", "rejected": "#d64541", "pending": "#9a9a9a"}
COLUMNS = ["camera", "rig", "overall", *[CHECKS[k][3] for k in CHECKS], "review"]
FIRST_CHECK = 3


class _KeepColoursDelegate(QStyledItemDelegate):
    """Paints selected cells as unselected ones (badge colours stay) with a frame above and below."""

    def paint(self, painter, option, index) -> None:
        opt = QStyleOptionViewItem(option)
        selected = bool(opt.state & QStyle.StateFlag.State_Selected)
        opt.state &= ~QStyle.StateFlag.State_Selected
        super().paint(painter, opt, index)
        if selected:
            painter.save()
            painter.setPen(QPen(QColor("#1f8fcf"), 3))
            r = opt.rect
            painter.drawLine(r.topLeft(), r.topRight())
            painter.drawLine(r.bottomLeft(), r.bottomRight())
            painter.restore()


class CameraList(QTableWidget):
    """Rows in rig order; ``camera_selected(id)`` when the supervisor picks one (click or keys)."""

    camera_selected = Signal(str)

    def __init__(self, parent=None):
        super().__init__(0, len(COLUMNS), parent)
        self.setHorizontalHeaderLabels(COLUMNS)
        self.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        self.setSelectionMode(QAbstractItemView.SelectionMode.SingleSelection)
        self.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        self.verticalHeader().setVisible(False)
        self.verticalHeader().setMinimumSectionSize(24)
        self.setWordWrap(True)
        header = self.horizontalHeader()
        header.setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        header.setStretchLastSection(True)
        header.setDefaultAlignment(Qt.AlignmentFlag.AlignCenter | Qt.AlignmentFlag.AlignVCenter)
        header.setFixedHeight(40)
        for j, key in enumerate(CHECKS, start=FIRST_CHECK):   # the full names, since the titles are short
            self.horizontalHeaderItem(j).setToolTip(f"held-out = cross-validated; {CHECKS[key][0]}")
        self.cameras: list[str] = []
        self.checks: dict[str, CameraChecks | None] = {}
        self.itemSelectionChanged.connect(self._selected)
        # the selected row keeps its badge colours (a selection fill would hide them); the camera
        # cell of the selected row is marked instead (see _mark)
        self.setItemDelegate(_KeepColoursDelegate(self))

    def set_rows(self, rows: list[tuple[str, str, CameraChecks | None, str]]) -> None:
        """``rows``: (camera id, rig description ``short|full``, its checks or None if uncalibrated,
        review status)."""
        current = self.current_camera()
        self.blockSignals(True)
        self.setRowCount(len(rows))
        self.cameras = [r[0] for r in rows]
        self.checks = {r[0]: r[2] for r in rows}
        for i, (cam, description, checks, review) in enumerate(rows):
            item = QTableWidgetItem(cam)
            item.setToolTip(description.partition("|")[2] or description)
            item.setData(Qt.ItemDataRole.UserRole, cam)
            self.setItem(i, 0, item)
            short, _, full = description.partition("|")
            rig = QTableWidgetItem(short)
            rig.setToolTip(full or short)
            self.setItem(i, 1, rig)
            if checks is None:
                self._badge_cell(i, 2, "none", "none", f"{cam} has no radiometric calibration")
                for j in range(len(CHECKS)):
                    self._badge_cell(i, FIRST_CHECK + j, "—", "none", "")
            else:
                self._badge_cell(i, 2, checks.overall.upper(), checks.overall, "worst of the checks")
                for j, key in enumerate(CHECKS):
                    b = checks.badges.get(key, "none")
                    self._badge_cell(i, FIRST_CHECK + j, checks.text(key), b, f"{CHECKS[key][0]}: {b}")
            rev = QTableWidgetItem(review if checks is not None else "")
            rev.setForeground(QBrush(QColor(REVIEW_COLOURS.get(review, "#9a9a9a"))))
            rev.setTextAlignment(Qt.AlignmentFlag.AlignCenter)
            self.setItem(i, len(COLUMNS) - 1, rev)
        self.blockSignals(False)
        if current in self.cameras:
            self.select(current, emit=False)

    def fit_rows(self) -> None:
        """At least the height that shows every row without scrolling (a rig has eight cameras)."""
        self.resizeRowsToContents()
        h = self.horizontalHeader().height() + self.verticalHeader().length() + 2 * self.frameWidth() + 2
        self.setMinimumHeight(h)
        self.setMaximumHeight(h)

    def _badge_cell(self, row: int, col: int, text: str, badge: str, tip: str) -> None:
        item = QTableWidgetItem(text)
        item.setTextAlignment(Qt.AlignmentFlag.AlignCenter)
        item.setBackground(QBrush(badge_colour(badge)))
        item.setForeground(QBrush(QColor("white")))
        item.setData(Qt.ItemDataRole.UserRole, badge)
        item.setToolTip(tip)
        self.setItem(row, col, item)

    def badge(self, camera: str, column: str = "overall") -> str:
        """The badge shown for ``camera`` in ``column`` (``overall`` or a check key)."""
        col = COLUMNS.index(CHECKS[column][3] if column in CHECKS else column)
        return self.item(self.cameras.index(camera), col).data(Qt.ItemDataRole.UserRole)

    def current_camera(self) -> str | None:
        rows = self.selectionModel().selectedRows() if self.selectionModel() else []
        return self.cameras[rows[0].row()] if rows else None

    def select(self, camera: str, emit: bool = True) -> None:
        self.blockSignals(not emit)
        self.selectRow(self.cameras.index(camera))
        self.blockSignals(False)
        self._mark(camera)

    def _mark(self, camera: str | None) -> None:
        for r, cam in enumerate(self.cameras):
            item = self.item(r, 0)
            selected = cam == camera
            item.setText(f"▶ {cam}" if selected else cam)
            font = QFont(self.font())
            font.setBold(selected)
            item.setFont(font)
            item.setBackground(QBrush(QColor("#3fd0ff" if selected else "#00000000")))

    def _selected(self) -> None:
        cam = self.current_camera()
        self._mark(cam)
        if cam is not None:
            self.camera_selected.emit(cam)
