"""The chart as the camera saw it: captured vs reconstructed swatches, and ΔE laid out on the chart.

Two copies of the chart's grid side by side. Left: each patch split in two, the captured linear
value (left half) beside the fitted response's reconstruction (right half), both in display sRGB,
as thesis Fig. 4.2 compares them. Right: the same layout coloured by held-out ΔE2000 (green at 0,
amber at the pass threshold, red from the outlier threshold) with the value printed. Outliers
get a red frame on both, supervisor-excluded patches a grey cross, saturated and dark patches
(left out by the measurement) a label. Clicking a patch emits ``patch_clicked(key)``: the panel
toggles its exclusion and re-solves.
"""

from __future__ import annotations

import math

import numpy as np
from PySide6.QtCore import QEvent, QPointF, QRectF, Qt, Signal
from PySide6.QtGui import QColor, QFont, QLinearGradient, QPainter, QPen, QPixmap
from PySide6.QtWidgets import QComboBox, QHBoxLayout, QLabel, QSizePolicy, QToolTip, QVBoxLayout, QWidget

from studio.calibration.result import CameraCalibration, Thresholds
from studio.calibration.review import patch_grade
from studio.gui.calibration.style import BACKGROUND, de_colour, de_colours, swatch_colours, white_level

TITLE_H = 22
LEGEND_H = 26


def chart_layout(names: list[str], chart_name: str) -> tuple[int, int, list[int]]:
    """(rows, cols, grid position of each patch) for ``names`` of one chart.

    Known charts (:mod:`studio.core.charts`) give their real layout, row-major from the top-left;
    an unknown chart (or names that do not match) is laid out as a near-square grid in table order.
    """
    try:
        from studio.core.charts import chart

        c = chart(chart_name)
        index = {n: k for k, n in enumerate(c.patch_names)}
        if all(n in index for n in names):
            return c.rows, c.cols, [index[n] for n in names]
    except KeyError:
        pass
    cols = max(1, math.ceil(math.sqrt(len(names) * 1.4)))
    return math.ceil(len(names) / cols), cols, list(range(len(names)))


class ChartCanvas(QWidget):
    patch_clicked = Signal(str)

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setMinimumSize(360, 220)
        self.setMouseTracking(True)
        self.cal: CameraCalibration | None = None
        self.chart = ""
        self.rows = self.cols = 0
        self.rows_of: list[int] = []      # patch-table row of each drawn patch
        self.positions: list[int] = []
        self.thresholds = Thresholds()
        self.grade = None
        self.pending: set[str] = set()    # keys whose exclusion changed and is being re-solved
        self.outliers: set[int] = set()
        self.selected: int | None = None
        self._cells: list[tuple[QRectF, QRectF]] = []

    def set_chart(self, cal: CameraCalibration | None, chart: str, thresholds: Thresholds,
                  outliers: set[int], pending: set[str]) -> None:
        self.cal, self.chart, self.thresholds = cal, chart, thresholds
        self.outliers, self.pending = outliers, pending
        self._picture = None
        if cal is None:
            self.rows_of, self.positions, self.rows, self.cols = [], [], 0, 0
        else:
            self.rows_of = [i for i, c in enumerate(cal.patches.chart) if c == chart]
            self.rows, self.cols, self.positions = chart_layout([cal.patches.name[i] for i in self.rows_of], chart)
            self._colours()
        self.update()

    def _colours(self) -> None:
        """Every drawn patch's colours and text, once per calibration (computed per paint, with
        ``PatchTable.used`` an ``np.isin`` per patch, a paint of the SG140 held the GUI thread
        60-90 ms)."""
        pt = self.cal.patches
        used = pt.used
        white = white_level(pt.observed[used], pt.neutral[used]) if used.any() else 1.0
        captured, fitted = swatch_colours(pt.observed, white), swatch_colours(pt.predicted, white)
        grade = self.grade = patch_grade(self.cal, self.thresholds)
        graded = de_colours(grade.values, grade.pass_max, grade.fail_at)
        grey = QColor("#3a3a3a")
        self._cell = {i: (QColor(*map(int, captured[i])), QColor(*map(int, fitted[i])),
                          QColor(*map(int, graded[i])) if used[i] else grey,
                          bool(used[i]), grade.text(i), pt.flag[i], pt.key(i)) for i in self.rows_of}

    # -- geometry ----------------------------------------------------------------------------
    def _layout(self) -> None:
        """Place the two copies side by side or one above the other, whichever gives bigger patches."""
        self._cells = []
        if not self.rows_of:
            return
        gap = 14.0
        avail_w, avail_h = self.width() - 2 * gap, self.height() - LEGEND_H - gap
        side = min((avail_w - gap) / 2 / self.cols, (avail_h - TITLE_H) / self.rows)
        stacked = min(avail_w / self.cols, (avail_h - 2 * TITLE_H - gap) / 2 / self.rows)
        cell = max(2.0, max(side, stacked))
        grid_w, grid_h = cell * self.cols, cell * self.rows
        if side >= stacked:
            top = gap / 2 + TITLE_H + (avail_h - TITLE_H - grid_h) / 2
            x0 = gap + (avail_w - 2 * grid_w - gap) / 2
            origins = ((x0, top), (x0 + grid_w + gap, top))
        else:
            block = TITLE_H + grid_h
            top = gap / 2 + TITLE_H + (avail_h - 2 * block - gap) / 2
            x0 = gap + (avail_w - grid_w) / 2
            origins = ((x0, top), (x0, top + block + gap))
        inset = cell * 0.07
        for pos in self.positions:
            r, c = divmod(pos, self.cols)
            self._cells.append(tuple(QRectF(x + c * cell + inset, y + r * cell + inset, cell - 2 * inset,
                                            cell - 2 * inset) for x, y in origins))
        self._grid = (origins, grid_w, grid_h)

    def patch_centre(self, key: str, side: int = 0) -> QPointF:
        """Widget position of a patch's centre (``side`` 0: swatches, 1: ΔE map)."""
        self._layout()
        k = [self.cal.patches.key(i) for i in self.rows_of].index(key)
        return self._cells[k][side].center()

    def patch_at(self, pos: QPointF) -> int | None:
        """Patch-table row under ``pos`` (either copy of the chart), or None."""
        self._layout()
        for k, rects in enumerate(self._cells):
            if any(r.contains(pos) for r in rects):
                return self.rows_of[k]
        return None

    # -- painting ----------------------------------------------------------------------------
    def paintEvent(self, event) -> None:
        """The chart from a cached picture (made again when the calibration, its state or the
        size changes), the selection drawn over it."""
        p = QPainter(self)
        key = (self.width(), self.height())
        if getattr(self, "_picture", None) is None or self._picture[0] != key:
            self._picture = (key, self._render())
        p.drawPixmap(0, 0, self._picture[1])
        if self.selected is not None and self.selected in self.rows_of and self._cells:
            p.setRenderHint(QPainter.RenderHint.Antialiasing)
            p.setPen(QPen(QColor("#3fd0ff"), 2.5))
            for rect in self._cells[self.rows_of.index(self.selected)]:
                p.drawRect(rect.adjusted(-3, -3, 3, 3))

    def _render(self) -> QPixmap:
        dpr = self.devicePixelRatioF()
        pixmap = QPixmap(self.size() * dpr)
        pixmap.setDevicePixelRatio(dpr)
        pixmap.fill(QColor(BACKGROUND))
        p = QPainter(pixmap)
        p.setRenderHint(QPainter.RenderHint.Antialiasing)
        self._layout()
        if not self._cells:
            p.setPen(QColor("#aaaaaa"))
            p.drawText(self.rect(), Qt.AlignmentFlag.AlignCenter, "no chart patches to show")
            p.end()
            return pixmap
        origins, grid_w, _ = self._grid
        p.setPen(QColor("#dddddd"))
        bold = QFont(self.font())
        bold.setBold(True)
        p.setFont(bold)
        side_by_side = origins[0][1] == origins[1][1]
        room = grid_w + (14.0 if side_by_side else 80.0)   # titles side by side must not overlap
        for (x0, y0), (text, short) in zip(origins, (("Captured │ reconstructed (fitted)", "Captured │ fitted"),
                                                     ("Held-out ΔE₀₀ on the chart", "Held-out ΔE₀₀"))):
            if p.fontMetrics().horizontalAdvance(text) > room:
                text = p.fontMetrics().elidedText(short, Qt.TextElideMode.ElideRight, int(room))
            p.drawText(QRectF(x0 + grid_w / 2 - room / 2, y0 - TITLE_H, room, TITLE_H), Qt.AlignmentFlag.AlignCenter,
                       text)
        small = QFont(self.font())
        small.setPointSizeF(max(6.0, min(9.0, self._cells[0][0].height() * 0.22)))
        p.setFont(small)
        white, dim = QColor("white"), QColor("#9a9a9a")
        for k, (left, right) in enumerate(self._cells):
            i = self.rows_of[k]
            captured, fitted, graded, used, text, _flag, _key = self._cell[i]
            half = QRectF(left.x(), left.y(), left.width() / 2, left.height())
            p.fillRect(half, captured)
            p.fillRect(half.translated(left.width() / 2, 0), fitted)
            p.fillRect(right, graded)
            if right.height() > 14:
                p.setPen(white if used else dim)
                p.drawText(right, Qt.AlignmentFlag.AlignCenter, text)
            self._decorate(p, i, left, right)
        self._legend(p, 14.0, self.height() - LEGEND_H + 4, self.width() - 28.0)
        p.end()
        return pixmap

    def _decorate(self, p: QPainter, i: int, left: QRectF, right: QRectF) -> None:
        flag, key = self._cell[i][5], self._cell[i][6]
        for rect in (left, right):
            if flag == "excluded":
                p.setPen(QPen(QColor("#d0d0d0"), 1.5))
                p.drawLine(rect.topLeft(), rect.bottomRight())
                p.drawLine(rect.topRight(), rect.bottomLeft())
            elif flag in ("saturated", "dark") and rect is left:
                # on its own dark plate: a saturated patch is near white, a dark one near black
                text = "SAT" if flag == "saturated" else "DARK"
                w = p.fontMetrics().horizontalAdvance(text) + 6
                h = p.fontMetrics().height() + 2
                plate = QRectF(rect.center().x() - w / 2, rect.center().y() - h / 2, w, h)
                p.fillRect(plate, QColor(0, 0, 0, 190))
                p.setPen(QColor("#ffe066"))
                p.drawText(plate, Qt.AlignmentFlag.AlignCenter, text)
            if i in self.outliers:
                p.setPen(QPen(QColor("#ff3b3b"), 2.5))
                p.drawRect(rect.adjusted(-1.5, -1.5, 1.5, 1.5))
            if key in self.pending:
                p.setPen(QPen(QColor("white"), 1.5, Qt.PenStyle.DashLine))
                p.drawRect(rect.adjusted(-2.5, -2.5, 2.5, 2.5))

    def _legend(self, p: QPainter, x: float, y: float, w: float) -> None:
        g_ = self.grade
        bar = QRectF(x, y, min(220.0, w * 0.3), 10)
        g = QLinearGradient(bar.topLeft(), bar.topRight())
        for v in np.linspace(0, 1, 9):
            g.setColorAt(float(v), de_colour(v * g_.fail_at, g_.pass_max, g_.fail_at))
        p.fillRect(bar, g)
        p.setPen(QColor("#cccccc"))
        judged = "" if g_.name == "ΔE₀₀" else " (filtered camera: judged by relative error, not ΔE)"
        p.drawText(QRectF(bar.right() + 8, y - 4, w - bar.width() - 8, 18), Qt.AlignmentFlag.AlignLeft,
                   f"held-out {g_.name} 0…{g_.fail_at * g_.scale:g}{g_.unit}{judged} · red frame: outlier · ✕ excluded")

    # -- interaction -------------------------------------------------------------------------
    def mousePressEvent(self, event) -> None:
        i = self.patch_at(event.position())
        if i is not None and event.button() == Qt.MouseButton.LeftButton:
            self.patch_clicked.emit(self.cal.patches.key(i))

    def event(self, e) -> bool:
        if e.type() == QEvent.Type.ToolTip:
            i = self.patch_at(QPointF(e.pos()))
            if i is None:
                QToolTip.showText(e.globalPos(), "click a patch to exclude or include it "
                                  "(the camera is re-solved at once)", self)
            else:
                pt = self.cal.patches
                QToolTip.showText(e.globalPos(), (
                    f"<b>{pt.key(i)}</b> ({pt.flag[i]})<br>ΔE₀₀ {pt.delta_e[i]:.2f}, held-out "
                    f"{pt.heldout_delta_e[i]:.2f}<br>observed {np.round(pt.observed[i], 4)}<br>"
                    f"fitted {np.round(pt.predicted[i], 4)}<br>click to "
                    f"{'include' if pt.flag[i] == 'excluded' else 'exclude'} and re-solve"), self)
            return True
        return super().event(e)


class ChartView(QWidget):
    """The chart selector and :class:`ChartCanvas`; re-emits ``patch_clicked``."""

    patch_clicked = Signal(str)

    def __init__(self, parent=None):
        super().__init__(parent)
        self.chart_box = QComboBox()
        self.chart_box.setMinimumContentsLength(15)
        self.chart_box.currentTextChanged.connect(lambda _t: self._redraw())
        self.summary = QLabel("")
        # a long summary must not widen the panel: it is clipped instead
        self.summary.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Preferred)
        bar = QHBoxLayout()
        bar.addWidget(QLabel("Chart"))
        bar.addWidget(self.chart_box)
        bar.addWidget(self.summary, 1)
        self.canvas = ChartCanvas()
        self.canvas.patch_clicked.connect(self.patch_clicked)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addLayout(bar)
        lay.addWidget(self.canvas, 1)
        self._args = (None, Thresholds(), set(), set())

    def set_calibration(self, cal: CameraCalibration | None, thresholds: Thresholds, outliers: set[int],
                        pending: set[str]) -> None:
        self._args = (cal, thresholds, outliers, pending)
        charts = list(dict.fromkeys(cal.patches.chart)) if cal is not None else []
        current = self.chart_box.currentText()
        self.chart_box.blockSignals(True)
        self.chart_box.clear()
        self.chart_box.addItems(charts)
        if current in charts:
            self.chart_box.setCurrentText(current)
        self.chart_box.blockSignals(False)
        self._redraw()

    def show_chart(self, chart: str) -> None:
        self.chart_box.setCurrentText(chart)

    def select_patch(self, row: int | None) -> None:
        """Highlight a patch-table row (and show its chart)."""
        cal = self._args[0]
        if cal is not None and row is not None and cal.patches.chart[row] != self.chart_box.currentText():
            self.show_chart(cal.patches.chart[row])
        self.canvas.selected = row
        self.canvas.update()

    def _redraw(self) -> None:
        cal, thresholds, outliers, pending = self._args
        chart = self.chart_box.currentText()
        self.canvas.set_chart(cal, chart, thresholds, outliers, pending)
        if cal is not None and chart:
            rows = self.canvas.rows_of
            in_use = cal.patches.used   # (an np.isin: once, not per patch)
            used = [i for i in rows if in_use[i]]
            grade = self.canvas.grade
            v = grade.values[used] * grade.scale
            text = (f"{len(used)}/{len(rows)} patches used · held-out {grade.name} median {np.median(v):.2f}{grade.unit}, "
                    f"max {v.max():.2f}{grade.unit}" if used else f"no used patches on {chart}")
            self.summary.setText(text)
        else:
            self.summary.setText("")
