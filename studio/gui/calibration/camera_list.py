"""The camera list: one row per rig camera with its badges and the supervisor's decision.

A :class:`QTableView` over :class:`CameraModel`, whose cells (text, colours, tool tips) are made
once per :meth:`CameraList.set_rows`; marking the selected camera changes one column. (As a
``QTableWidget`` with columns sized to their contents, every ``setItem`` and every font or colour
set on an item re-measured the table: 70-230 ms of GUI thread per selection or threshold edit.)
"""

from __future__ import annotations

from PySide6.QtCore import QAbstractTableModel, QModelIndex, Qt, Signal
from PySide6.QtGui import QBrush, QColor, QFont
from PySide6.QtWidgets import QAbstractItemView, QHeaderView, QTableView

from studio.calibration.review import CHECKS, CameraChecks
from studio.gui.calibration.style import badge_colour

REVIEW_COLOURS = {"accepted": "#2e9d57", "rejected": "#d64541", "pending": "#9a9a9a"}
COLUMNS = ["camera", "rig", "overall", *[CHECKS[k][3] for k in CHECKS], "review"]
FIRST_CHECK = 3
BADGE_ROLE = Qt.ItemDataRole.UserRole
_ROOT = QModelIndex()
_CENTRE = int(Qt.AlignmentFlag.AlignCenter)
_WHITE = QBrush(QColor("white"))
_MARK = QBrush(QColor("#3fd0ff"))


class CameraModel(QAbstractTableModel):
    """Rows of (camera, rig, badges…, review); each cell a dict of role → value, made once."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self.cells: list[list[dict]] = []
        self.cameras: list[str] = []
        self.marked: str | None = None
        self._bold = QFont()
        self._bold.setBold(True)

    def set_rows(self, rows) -> None:
        self.beginResetModel()
        self.cameras = [r[0] for r in rows]
        self.cells = [self._row(*r) for r in rows]
        self.endResetModel()

    @staticmethod
    def _badge(text: str, badge: str, tip: str) -> dict:
        return {Qt.ItemDataRole.DisplayRole: text, Qt.ItemDataRole.TextAlignmentRole: _CENTRE,
                Qt.ItemDataRole.BackgroundRole: QBrush(badge_colour(badge)), Qt.ItemDataRole.ForegroundRole: _WHITE,
                BADGE_ROLE: badge, Qt.ItemDataRole.ToolTipRole: tip}

    def _row(self, cam: str, description: str, checks: CameraChecks | None, review: str) -> list[dict]:
        short, _, full = description.partition("|")
        row = [{Qt.ItemDataRole.DisplayRole: cam, Qt.ItemDataRole.ToolTipRole: full or description, BADGE_ROLE: cam},
               {Qt.ItemDataRole.DisplayRole: short, Qt.ItemDataRole.ToolTipRole: full or short}]
        if checks is None:
            row.append(self._badge("none", "none", f"{cam} has no radiometric calibration"))
            row += [self._badge("—", "none", "") for _ in CHECKS]
        else:
            row.append(self._badge(checks.overall.upper(), checks.overall, "worst of the checks"))
            for key in CHECKS:
                b = checks.badges.get(key, "none")
                row.append(self._badge(checks.text(key), b, f"{CHECKS[key][0]}: {b}"))
        row.append({Qt.ItemDataRole.DisplayRole: review if checks is not None else "",
                    Qt.ItemDataRole.ForegroundRole: QBrush(QColor(REVIEW_COLOURS.get(review, "#9a9a9a"))),
                    Qt.ItemDataRole.TextAlignmentRole: _CENTRE})
        return row

    def mark(self, camera: str | None) -> None:
        """Show ``camera`` as the one under review (▶, bold, highlighted): one column changes."""
        if camera == self.marked:
            return
        self.marked = camera
        if self.cameras:
            self.dataChanged.emit(self.index(0, 0), self.index(len(self.cameras) - 1, 0))

    def rowCount(self, parent=_ROOT) -> int:
        return 0 if parent.isValid() else len(self.cells)

    def columnCount(self, parent=_ROOT) -> int:
        return len(COLUMNS)

    def headerData(self, section, orientation, role=Qt.ItemDataRole.DisplayRole):
        if orientation != Qt.Orientation.Horizontal:
            return None
        if role == Qt.ItemDataRole.DisplayRole:
            return COLUMNS[section]
        if role == Qt.ItemDataRole.ToolTipRole and section >= FIRST_CHECK and section - FIRST_CHECK < len(CHECKS):
            key = list(CHECKS)[section - FIRST_CHECK]   # the full names, since the titles are short
            return f"held-out = cross-validated; {CHECKS[key][0]}"
        return None

    def data(self, index, role=Qt.ItemDataRole.DisplayRole):
        if not index.isValid():
            return None
        r, c = index.row(), index.column()
        if c == 0 and self.cameras[r] == self.marked:
            if role == Qt.ItemDataRole.DisplayRole:
                return f"▶ {self.cameras[r]}"
            if role == Qt.ItemDataRole.FontRole:
                return self._bold
            if role == Qt.ItemDataRole.BackgroundRole:
                return _MARK
        return self.cells[r][c].get(role)


class CameraList(QTableView):
    """Rows in rig order; ``camera_selected(id)`` when the supervisor picks one (click or keys)."""

    camera_selected = Signal(str)

    def __init__(self, parent=None):
        super().__init__(parent)
        self.table = CameraModel(self)
        self.setModel(self.table)
        # no selection highlight (it would hide the badge colours): the current row — clicked or
        # reached with the arrow keys — is the camera under review, marked in its camera cell by
        # the model. (A Python delegate that kept the colours under a selection repainted every
        # cell through Python: 20-60 ms a paint.)
        self.setSelectionMode(QAbstractItemView.SelectionMode.NoSelection)
        self.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        self.verticalHeader().setVisible(False)
        self.verticalHeader().setMinimumSectionSize(24)
        self.setWordWrap(True)
        header = self.horizontalHeader()
        header.setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        header.setStretchLastSection(True)
        header.setDefaultAlignment(Qt.AlignmentFlag.AlignCenter | Qt.AlignmentFlag.AlignVCenter)
        header.setFixedHeight(40)
        self.checks: dict[str, CameraChecks | None] = {}
        self.selectionModel().currentRowChanged.connect(lambda _now, _before: self._selected())
        self._quiet = False

    @property
    def cameras(self) -> list[str]:
        return self.table.cameras

    def set_rows(self, rows: list[tuple[str, str, CameraChecks | None, str]]) -> None:
        """``rows``: (camera id, rig description ``short|full``, its checks or None if uncalibrated,
        review status)."""
        current = self.current_camera()
        self.checks = {r[0]: r[2] for r in rows}
        self._quiet = True
        try:
            self.table.set_rows(rows)
        finally:
            self._quiet = False
        if current in self.cameras:
            self.select(current, emit=False)

    def fit_rows(self) -> None:
        """At least the height that shows every row without scrolling (a rig has eight cameras);
        measured when the rows are new (re-measuring wrapped text at every refresh: 60 ms)."""
        if getattr(self, "_fitted", None) == self.cameras:
            return
        self._fitted = list(self.cameras)
        self.resizeRowsToContents()
        h = self.horizontalHeader().height() + self.verticalHeader().length() + 2 * self.frameWidth() + 2
        self.setMinimumHeight(h)
        self.setMaximumHeight(h)

    def text(self, camera: str, column: str) -> str:
        """The text shown for ``camera`` in ``column`` (a column title, or a check key)."""
        col = COLUMNS.index(CHECKS[column][3] if column in CHECKS else column)
        return self.table.index(self.cameras.index(camera), col).data() or ""

    def badge(self, camera: str, column: str = "overall") -> str:
        """The badge shown for ``camera`` in ``column`` (``overall`` or a check key)."""
        col = COLUMNS.index(CHECKS[column][3] if column in CHECKS else column)
        return self.table.index(self.cameras.index(camera), col).data(BADGE_ROLE)

    def current_camera(self) -> str | None:
        row = self.currentIndex().row()
        return self.cameras[row] if 0 <= row < len(self.cameras) else None

    def select(self, camera: str, emit: bool = True) -> None:
        self._quiet = not emit
        try:
            self.setCurrentIndex(self.table.index(self.cameras.index(camera), 0))
        finally:
            self._quiet = False
        self.table.mark(camera)

    def _selected(self) -> None:
        cam = self.current_camera()
        self.table.mark(cam)
        if cam is not None and not self._quiet:
            self.camera_selected.emit(cam)
