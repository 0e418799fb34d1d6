"""The per-patch table: sortable, filterable, with a Use checkbox that excludes or includes a patch.

A :class:`PatchModel` over the calibration's :class:`PatchTable` (one row per patch, nothing
copied), sorted and filtered by a :class:`QSortFilterProxyModel` on a numeric sort role so ΔE
columns sort as numbers. RGB columns show three values and sort by their magnitude. Exclusion:
untick *Use*, the context menu (Exclude / Include selected) or Del / Ins; saturated and dark
patches were left out by the measurement and cannot be included here.
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QAbstractTableModel, QModelIndex, QSortFilterProxyModel, Qt, Signal
from PySide6.QtGui import QAction, QBrush, QColor, QKeySequence
from PySide6.QtWidgets import (QAbstractItemView, QComboBox, QHBoxLayout, QHeaderView, QLabel,
                               QLineEdit, QMenu, QTableView, QVBoxLayout, QWidget)

from studio.app.review import TOGGLEABLE
from studio.calibration.result import CameraCalibration, relative_error
from studio.gui.calibration.style import FLAG_COLOURS

# the columns a supervisor sorts by come first; the RGB detail follows
COLUMNS = ("Use", "Chart", "Patch", "Held-out ΔE₀₀", "ΔE₀₀", "Held-out rel. err", "Flag", "Code RGB",
           "Observed RGB", "Predicted RGB", "Residual RGB")
SORT_ROLE = Qt.ItemDataRole.UserRole + 1
FILTERS = ("all patches", "used", "outliers", "excluded", "left out (saturated/dark)")
_ROOT = QModelIndex()


def _num(x: float) -> float:
    """Sort key of a number: patches left out (NaN) sort below every measured one."""
    return float(x) if np.isfinite(x) else -np.inf


def _fmt(x: float, spec: str = ".2f") -> str:
    return format(x, spec) if np.isfinite(x) else "—"


def _rgb(v: np.ndarray, digits: int = 4) -> str:
    return "  ".join(f"{x:.{digits}f}" for x in v)


class PatchModel(QAbstractTableModel):
    """``toggled(key, use)`` when the Use box of a patch is clicked."""

    toggled = Signal(str, bool)

    def __init__(self, parent=None):
        super().__init__(parent)
        self.cal: CameraCalibration | None = None
        self.outliers: set[int] = set()
        self.pending: set[str] = set()
        self._rows: list[dict] = []
        self._sort: list[dict] = []
        self._use: list[bool] = []

    def set_calibration(self, cal: CameraCalibration | None, outliers: set[int], pending: set[str]) -> None:
        """Show ``cal``'s patches. Every cell's text and sort key is computed here, once, in numpy:
        the view asks ``data`` thousands of times while sorting and painting, and computing there
        (``PatchTable.used`` is an ``np.isin`` per call) held the GUI thread 0.4-0.8 s."""
        self.beginResetModel()
        self.cal, self.outliers, self.pending = cal, outliers, pending
        self._rows, self._sort, self._use = [], [], []
        if cal is not None:
            p = cal.patches
            used = p.used
            keys = [p.key(i) for i in range(len(p))]
            rel = np.where(used, relative_error(p.observed, p.heldout).max(axis=1), np.nan)
            norms = {k: np.linalg.norm(getattr(p, a), axis=1) for k, a in
                     (("Code RGB", "code"), ("Observed RGB", "observed"), ("Predicted RGB", "predicted"),
                      ("Residual RGB", "residual"))}
            for r in range(len(p)):
                use = bool(used[r]) != (keys[r] in pending)
                flag = p.flag[r]
                if flag in ("ok", "outlier"):   # outliers follow the thresholds being edited, not the stored fit's
                    flag = "outlier" if r in outliers else "ok"
                if keys[r] in pending:
                    flag += " → " + ("ok" if use else "excluded") + " (re-solving)"
                self._use.append(use)
                self._rows.append({"Use": "", "Chart": p.chart[r], "Patch": p.name[r], "Code RGB": _rgb(p.code[r], 3),
                                   "Observed RGB": _rgb(p.observed[r]), "Predicted RGB": _rgb(p.predicted[r]),
                                   "Residual RGB": _rgb(p.residual[r]), "ΔE₀₀": _fmt(p.delta_e[r]),
                                   "Held-out ΔE₀₀": _fmt(p.heldout_delta_e[r]), "Held-out rel. err": _fmt(rel[r], ".1%"),
                                   "Flag": flag})
                self._sort.append({"Use": float(use), "Chart": p.chart[r], "Patch": p.name[r],
                                   **{k: float(v[r]) for k, v in norms.items()}, "ΔE₀₀": _num(p.delta_e[r]),
                                   "Held-out ΔE₀₀": _num(p.heldout_delta_e[r]), "Held-out rel. err": _num(rel[r]),
                                   "Flag": flag})
        self.endResetModel()

    def rowCount(self, parent=_ROOT) -> int:
        return 0 if parent.isValid() or self.cal is None else len(self.cal.patches)

    def columnCount(self, parent=_ROOT) -> int:
        return len(COLUMNS)

    def headerData(self, section, orientation, role=Qt.ItemDataRole.DisplayRole):
        if orientation == Qt.Orientation.Horizontal and role == Qt.ItemDataRole.DisplayRole:
            return COLUMNS[section]
        return None

    def used(self, row: int) -> bool:
        """Whether the patch is (or, with a re-solve pending, will be) used."""
        return self._use[row]

    def rel(self, row: int) -> float:
        """Held-out relative error of a used patch, worst channel (NaN when left out)."""
        return self._sort[row]["Held-out rel. err"]

    def flag_text(self, row: int) -> str:
        return self._rows[row]["Flag"]

    def data(self, index, role=Qt.ItemDataRole.DisplayRole):
        if not index.isValid() or self.cal is None:
            return None
        p, r, col = self.cal.patches, index.row(), COLUMNS[index.column()]
        if role == Qt.ItemDataRole.CheckStateRole and col == "Use":
            return Qt.CheckState.Checked if self.used(r) else Qt.CheckState.Unchecked
        if role == Qt.ItemDataRole.DisplayRole:
            return self._rows[r][col]
        if role == SORT_ROLE:
            return self._sort[r][col]
        if role == Qt.ItemDataRole.ForegroundRole:
            if not self.used(r):
                return QBrush(QColor("#8a8a8a"))
            if r in self.outliers and col in ("Held-out ΔE₀₀", "Flag"):
                return QBrush(QColor("#ff6b6b"))
        if role == Qt.ItemDataRole.BackgroundRole and col == "Flag":
            colour = FLAG_COLOURS.get("outlier" if r in self.outliers else p.flag[r])
            if colour:
                c = QColor(colour)
                c.setAlpha(90)
                return QBrush(c)
        if role == Qt.ItemDataRole.TextAlignmentRole and col not in ("Use", "Chart", "Patch", "Flag"):
            return int(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
        if role == Qt.ItemDataRole.ToolTipRole and col == "Use" and p.flag[r] not in TOGGLEABLE:
            return f"{p.flag[r]}: left out by the measurement"
        return None

    def flags(self, index):
        base = super().flags(index)
        if self.cal is not None and COLUMNS[index.column()] == "Use" and self.cal.patches.flag[index.row()] in TOGGLEABLE:
            return base | Qt.ItemFlag.ItemIsUserCheckable
        return base

    def setData(self, index, value, role=Qt.ItemDataRole.EditRole) -> bool:
        if role != Qt.ItemDataRole.CheckStateRole or COLUMNS[index.column()] != "Use":
            return False
        use = Qt.CheckState(value) == Qt.CheckState.Checked
        if use != self.used(index.row()):
            self.toggled.emit(self.cal.patches.key(index.row()), use)
        return True


class PatchFilter(QSortFilterProxyModel):
    """Text search over chart/patch names and a flag filter."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self.kind = FILTERS[0]
        self.text = ""
        self.setSortRole(SORT_ROLE)

    def set_filter(self, kind: str, text: str) -> None:
        self.beginFilterChange()   # Qt ≥ 6.9's replacement of invalidateFilter()
        self.kind, self.text = kind, text.lower()
        self.endFilterChange()

    def filterAcceptsRow(self, row, parent) -> bool:
        m: PatchModel = self.sourceModel()
        if m.cal is None:
            return False
        p = m.cal.patches
        if self.text and self.text not in p.key(row).lower():
            return False
        flag = p.flag[row]
        return {"all patches": True, "used": m.used(row), "outliers": row in m.outliers,
                "excluded": flag == "excluded" or (p.key(row) in m.pending and not m.used(row)),
                "left out (saturated/dark)": flag in ("saturated", "dark")}[self.kind]


class PatchTableView(QWidget):
    """Table, filters and the exclude/include actions.

    ``exclusion_requested(keys, exclude)``; ``patch_selected(row)`` (patch-table row) on selection.
    """

    exclusion_requested = Signal(list, bool)
    patch_selected = Signal(object)

    def __init__(self, parent=None):
        super().__init__(parent)
        self.model = PatchModel(self)
        self.model.toggled.connect(lambda key, use: self.exclusion_requested.emit([key], not use))
        self.proxy = PatchFilter(self)
        self.proxy.setSourceModel(self.model)
        self.view = QTableView()
        self.view.setModel(self.proxy)
        self.view.setSortingEnabled(True)
        self.view.sortByColumn(COLUMNS.index("Held-out ΔE₀₀"), Qt.SortOrder.DescendingOrder)  # worst first
        self.view.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        self.view.setAlternatingRowColors(True)
        self.view.verticalHeader().setVisible(False)
        self.view.verticalHeader().setDefaultSectionSize(22)
        # widths from the header and the first rows, once per calibration: ResizeToContents measures
        # every cell on every layout pass (0.8 s on the GUI thread for 164 patches)
        self.view.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeMode.Interactive)
        self.view.horizontalHeader().setResizeContentsPrecision(24)
        self._sized = False
        self.view.setContextMenuPolicy(Qt.ContextMenuPolicy.CustomContextMenu)
        self.view.customContextMenuRequested.connect(self._menu)
        self.view.selectionModel().selectionChanged.connect(self._selection)
        self.exclude_action = QAction("Exclude selected patches and re-solve", self)
        self.exclude_action.setShortcut(QKeySequence.StandardKey.Delete)
        self.exclude_action.triggered.connect(lambda: self._request(True))
        self.include_action = QAction("Include selected patches and re-solve", self)
        self.include_action.setShortcut(QKeySequence("Ins"))
        self.include_action.triggered.connect(lambda: self._request(False))
        for a in (self.exclude_action, self.include_action):
            a.setShortcutContext(Qt.ShortcutContext.WidgetWithChildrenShortcut)
            self.view.addAction(a)
        self.kind = QComboBox()
        self.kind.addItems(FILTERS)
        self.search = QLineEdit()
        self.search.setPlaceholderText("search chart/patch…")
        self.search.setClearButtonEnabled(True)
        self.kind.currentTextChanged.connect(self._filter)
        self.search.textChanged.connect(self._filter)
        self.count = QLabel("")
        bar = QHBoxLayout()
        bar.addWidget(QLabel("Show"))
        bar.addWidget(self.kind)
        bar.addWidget(self.search, 1)
        bar.addWidget(self.count)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addLayout(bar)
        lay.addWidget(self.view, 1)

    def set_calibration(self, cal, outliers: set[int], pending: set[str]) -> None:
        previous = self.model.cal
        self.model.set_calibration(cal, outliers, pending)
        if cal is not None and (previous is None or previous.camera != cal.camera):
            # worst first, by the metric that judges this camera (ΔE only on clear cameras)
            from studio.calibration.review import judged_by_de

            key = "Held-out ΔE₀₀" if judged_by_de(cal) else "Held-out rel. err"
            self.view.sortByColumn(COLUMNS.index(key), Qt.SortOrder.DescendingOrder)
        if cal is not None and not self._sized:
            self.view.resizeColumnsToContents()
            self._sized = True
        self._filter()

    def _filter(self) -> None:
        self.proxy.set_filter(self.kind.currentText(), self.search.text())
        self.count.setText(f"{self.proxy.rowCount()} of {self.model.rowCount()} patches")

    def source_row(self, view_row: int) -> int:
        return self.proxy.mapToSource(self.proxy.index(view_row, 0)).row()

    def view_row(self, key: str) -> int:
        """Row in the (sorted, filtered) view of the patch ``chart/name`` (−1 if hidden)."""
        p = self.model.cal.patches
        src = [p.key(i) for i in range(len(p))].index(key)
        return self.proxy.mapFromSource(self.model.index(src, 0)).row()

    def selected_keys(self) -> list[str]:
        rows = {self.source_row(ix.row()) for ix in self.view.selectionModel().selectedRows()}
        return [self.model.cal.patches.key(r) for r in sorted(rows)]

    def _request(self, exclude: bool) -> None:
        p = self.model.cal.patches if self.model.cal is not None else None
        if p is None:
            return
        keys = [k for k in self.selected_keys() if p.flag[[p.key(i) for i in range(len(p))].index(k)] in TOGGLEABLE]
        if keys:
            self.exclusion_requested.emit(keys, exclude)

    def _menu(self, pos) -> None:
        menu = QMenu(self)
        menu.addAction(self.exclude_action)
        menu.addAction(self.include_action)
        menu.exec(self.view.viewport().mapToGlobal(pos))

    def _selection(self) -> None:
        rows = self.view.selectionModel().selectedRows()
        self.patch_selected.emit(self.source_row(rows[0].row()) if rows else None)
