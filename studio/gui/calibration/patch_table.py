"""The per-patch table: sortable, filterable, with a Use checkbox that excludes or includes a patch.

A :class:`PatchModel` over the calibration's :class:`PatchTable` that sorts and filters itself
with numpy (``order``: the patches shown, in view order): ΔE columns sort as numbers, RGB columns
by their magnitude, left-out patches (NaN) last. Every cell is made once per calibration —
the fixed columns in the engine (:func:`studio.app.review_plots.patch_cells`), Use and Flag here
as the supervisor's edits change them — so painting and sorting only look values up. (A
``QSortFilterProxyModel`` asked ``data`` ≈ 2,400 times from Python per sort: 40-60 ms a reset.)
Exclusion: untick *Use*, the context menu (Exclude / Include selected) or Del / Ins; saturated
and dark patches were left out by the measurement and cannot be included here.
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QAbstractTableModel, QModelIndex, Qt, Signal
from PySide6.QtGui import QAction, QBrush, QColor, QKeySequence
from PySide6.QtWidgets import (QAbstractItemView, QComboBox, QHBoxLayout, QHeaderView, QLabel,
                               QLineEdit, QMenu, QTableView, QVBoxLayout, QWidget)

from studio.app.review import TOGGLEABLE
from studio.app.review_plots import PatchCells, patch_cells
from studio.calibration.result import CameraCalibration
from studio.gui.calibration.style import FLAG_COLOURS

# the columns a supervisor sorts by come first; the RGB detail follows
COLUMNS = ("Use", "Chart", "Patch", "Held-out ΔE₀₀", "ΔE₀₀", "Held-out rel. err", "Flag", "Code RGB",
           "Observed RGB", "Predicted RGB", "Residual RGB")
FILTERS = ("all patches", "used", "outliers", "excluded", "left out (saturated/dark)")
_ROOT = QModelIndex()
_RIGHT = int(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
_GREY = QBrush(QColor("#8a8a8a"))
_RED = QBrush(QColor("#ff6b6b"))


def _flag_brush(flag: str) -> QBrush | None:
    colour = FLAG_COLOURS.get(flag)
    if not colour:
        return None
    c = QColor(colour)
    c.setAlpha(90)
    return QBrush(c)


class PatchModel(QAbstractTableModel):
    """``toggled(key, use)`` when the Use box of a patch is clicked. Rows are view rows: row ``r``
    shows patch ``order[r]`` (:meth:`patch`)."""

    toggled = Signal(str, bool)

    def __init__(self, parent=None):
        super().__init__(parent)
        self.cal: CameraCalibration | None = None
        self.outliers: set[int] = set()
        self.pending: set[str] = set()
        self.cells: PatchCells | None = None
        self.order = np.empty(0, int)            # patch index of each view row
        self._order: list[int] = []              # the same as a list (indexed per cell painted)
        self._rows: dict[int, dict] = {}         # patch → {role: value per column}, made on first paint
        self.keys: list[str] = []
        self._use = np.empty(0, bool)
        self._flag: list[str] = []
        self._sort = (COLUMNS.index("Held-out ΔE₀₀"), Qt.SortOrder.DescendingOrder)
        self._filter = (FILTERS[0], "")
        self._brushes = {f: _flag_brush(f) for f in FLAG_COLOURS}

    # -- contents ----------------------------------------------------------------------------
    def set_calibration(self, cal: CameraCalibration | None, outliers: set[int], pending: set[str],
                        cells: PatchCells | None = None) -> None:
        """Show ``cal``'s patches; ``cells``: its fixed columns if the engine made them."""
        self.beginResetModel()
        if cal is not self.cal or cells is not None:
            self.cells = (cells or patch_cells(cal)) if cal is not None else None
            self.keys = [cal.patches.key(i) for i in range(len(cal.patches))] if cal is not None else []
        self.cal, self.outliers, self.pending = cal, outliers, pending
        self._use, self._flag = np.empty(0, bool), []
        if cal is not None:
            p = cal.patches
            self._use = p.used != np.array([k in pending for k in self.keys], bool)
            flags = []
            for r, f in enumerate(p.flag):
                if f in ("ok", "outlier"):   # outliers follow the thresholds being edited, not the stored fit's
                    f = "outlier" if r in outliers else "ok"
                if self.keys[r] in pending:
                    f += " → " + ("ok" if self._use[r] else "excluded") + " (re-solving)"
                flags.append(f)
            self._flag = flags
        self._rows = {}
        self.order = self._ordered()
        self._order = self.order.tolist()
        self.endResetModel()

    def patch_count(self) -> int:
        return 0 if self.cal is None else len(self.cal.patches)

    def patch(self, row: int) -> int:
        """Patch-table index shown in view row ``row``."""
        return int(self.order[row])

    def row_of(self, patch: int) -> int:
        """View row of patch ``patch`` (−1 when filtered out)."""
        hit = np.flatnonzero(self.order == patch)
        return int(hit[0]) if hit.size else -1

    def used(self, patch: int) -> bool:
        """Whether the patch is (or, with a re-solve pending, will be) used."""
        return bool(self._use[patch])

    def rel(self, patch: int) -> float:
        """Held-out relative error of a used patch, worst channel (NaN when left out)."""
        return float(self.cells.rel[patch])

    def flag_text(self, patch: int) -> str:
        return self._flag[patch]

    # -- sorting and filtering (numpy, then one layout change) --------------------------------
    def _visible(self) -> np.ndarray:
        if self.cal is None:
            return np.empty(0, bool)
        p, (kind, text) = self.cal.patches, self._filter
        n = len(p)
        flag = np.asarray(p.flag)
        pending = np.array([k in self.pending for k in self.keys], bool)
        mask = {"all patches": np.ones(n, bool), "used": self._use,
                "outliers": np.isin(np.arange(n), list(self.outliers)),
                "excluded": (flag == "excluded") | (pending & ~self._use),
                "left out (saturated/dark)": np.isin(flag, ["saturated", "dark"])}[kind]
        if text:
            mask = mask & np.array([text in k.lower() for k in self.keys], bool)
        return mask

    def _ordered(self) -> np.ndarray:
        if self.cal is None:
            return np.empty(0, int)
        col, order = COLUMNS[self._sort[0]], self._sort[1]
        if col == "Use":
            key = self._use.astype(float)
        elif col == "Flag":
            key = np.asarray(self._flag, str)
        else:
            key = self.cells.sort[col]
        idx = np.argsort(key, kind="stable")
        if order == Qt.SortOrder.DescendingOrder:
            idx = idx[::-1]
        return idx[self._visible()[idx]]

    def _relayout(self) -> None:
        """Re-sort and re-filter, keeping the selection on the same patches."""
        self.layoutAboutToBeChanged.emit()
        old = self.persistentIndexList()
        patches = [int(self.order[i.row()]) if 0 <= i.row() < len(self.order) else -1 for i in old]
        self.order = self._ordered()
        self._order = self.order.tolist()
        pos = {int(p): r for r, p in enumerate(self.order)}
        self.changePersistentIndexList(old, [self.index(pos[p], i.column()) if p in pos else QModelIndex()
                                             for p, i in zip(patches, old)])
        self.layoutChanged.emit()

    def sort(self, column: int, order=Qt.SortOrder.AscendingOrder) -> None:  # Qt API
        self._sort = (column, order)
        self._relayout()

    def set_filter(self, kind: str, text: str) -> None:
        self._filter = (kind, text.lower())
        self._relayout()

    # -- Qt model API ------------------------------------------------------------------------
    def rowCount(self, parent=_ROOT) -> int:
        return 0 if parent.isValid() else len(self.order)

    def columnCount(self, parent=_ROOT) -> int:
        return len(COLUMNS)

    def headerData(self, section, orientation, role=Qt.ItemDataRole.DisplayRole):
        if orientation == Qt.Orientation.Horizontal and role == Qt.ItemDataRole.DisplayRole:
            return COLUMNS[section]
        return None

    def data(self, index, role=Qt.ItemDataRole.DisplayRole):
        # a paint asks ≈ 7 roles of each visible cell (2,700 calls to show the tab): each row's
        # answers are made once, on its first paint, and looked up after (the branches per call
        # were 45-110 ms of GUI thread per paint of the tab, the stall profiler found)
        if not index.isValid():
            return None
        r = self._order[index.row()]
        row = self._rows.get(r)
        if row is None:
            row = self._rows[r] = self._row_roles(r)
        cells = row.get(role)
        return None if cells is None else cells[index.column()]

    def _row_roles(self, r: int) -> dict:
        """Every role's value of patch ``r``'s cells: {role: [value per column]}."""
        use, outlier, flag = bool(self._use[r]), r in self.outliers, self.cal.patches.flag[r]
        text = self.cells.text
        D, F, B = Qt.ItemDataRole.DisplayRole, Qt.ItemDataRole.ForegroundRole, Qt.ItemDataRole.BackgroundRole
        roles = {
            D: ["" if c == "Use" else self._flag[r] if c == "Flag" else text[c][r] for c in COLUMNS],
            Qt.ItemDataRole.CheckStateRole: [(Qt.CheckState.Checked if use else Qt.CheckState.Unchecked)
                                             if c == "Use" else None for c in COLUMNS],
            F: [(_GREY if not use else _RED if outlier and c in ("Held-out ΔE₀₀", "Flag") else None)
                for c in COLUMNS],
            B: [self._brushes.get("outlier" if outlier else flag) if c == "Flag" else None for c in COLUMNS],
            Qt.ItemDataRole.TextAlignmentRole: [None if c in ("Use", "Chart", "Patch", "Flag") else _RIGHT
                                                for c in COLUMNS],
        }
        if flag not in TOGGLEABLE:
            roles[Qt.ItemDataRole.ToolTipRole] = [f"{flag}: left out by the measurement" if c == "Use" else None
                                                  for c in COLUMNS]
        return {int(k): v for k, v in roles.items()}

    def flags(self, index):
        base = super().flags(index)
        if self.cal is not None and index.isValid() and COLUMNS[index.column()] == "Use" and \
                self.cal.patches.flag[self.patch(index.row())] in TOGGLEABLE:
            return base | Qt.ItemFlag.ItemIsUserCheckable
        return base

    def setData(self, index, value, role=Qt.ItemDataRole.EditRole) -> bool:
        if role != Qt.ItemDataRole.CheckStateRole or COLUMNS[index.column()] != "Use":
            return False
        use = Qt.CheckState(value) == Qt.CheckState.Checked
        r = self.patch(index.row())
        if use != self.used(r):
            self.toggled.emit(self.keys[r], use)
        return True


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
        self.view = QTableView()
        self.view.setModel(self.model)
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

    def set_calibration(self, cal, outliers: set[int], pending: set[str], cells: PatchCells | None = None) -> None:
        previous = self.model.cal
        self.model._filter = (self.kind.currentText(), self.search.text().lower())
        self.model.set_calibration(cal, outliers, pending, cells)
        if cal is not None and (previous is None or previous.camera != cal.camera):
            # worst first, by the metric that judges this camera (ΔE only on clear cameras)
            from studio.calibration.review import judged_by_de

            key = "Held-out ΔE₀₀" if judged_by_de(cal) else "Held-out rel. err"
            self.view.sortByColumn(COLUMNS.index(key), Qt.SortOrder.DescendingOrder)
        if cal is not None and not self._sized:
            self._size_columns()
            self._sized = True
        self._count()

    def _size_columns(self) -> None:
        """Widths from the header and each column's longest text, measured once with the font's
        metrics (``resizeColumnsToContents`` asked every cell's size hint: 50-80 ms)."""
        fm = self.view.fontMetrics()
        header = self.view.horizontalHeader()
        cells = self.model.cells
        for c, name in enumerate(COLUMNS):
            texts = self.model._flag if name == "Flag" else (cells.text.get(name, []) if cells else [])
            longest = max(texts, key=len, default="")
            room = 34 if name == "Use" else 18   # the check box; the cell's margins
            header.resizeSection(c, max(fm.horizontalAdvance(name) + 24, fm.horizontalAdvance(longest) + room))

    def _filter(self) -> None:
        self.model.set_filter(self.kind.currentText(), self.search.text())
        self._count()

    def _count(self) -> None:
        self.count.setText(f"{self.model.rowCount()} of {self.model.patch_count()} patches")

    def rows(self) -> int:
        """Patches shown (after the filter)."""
        return self.model.rowCount()

    def source_row(self, view_row: int) -> int:
        """Patch-table row of the patch shown in ``view_row``."""
        return self.model.patch(view_row)

    def view_row(self, key: str) -> int:
        """Row in the (sorted, filtered) view of the patch ``chart/name`` (−1 if hidden)."""
        return self.model.row_of(self.model.keys.index(key))

    def selected_keys(self) -> list[str]:
        rows = {self.source_row(ix.row()) for ix in self.view.selectionModel().selectedRows()}
        return [self.model.keys[r] for r in sorted(rows)]

    def _request(self, exclude: bool) -> None:
        if self.model.cal is None:
            return
        flags = dict(zip(self.model.keys, self.model.cal.patches.flag))
        keys = [k for k in self.selected_keys() if flags[k] in TOGGLEABLE]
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
