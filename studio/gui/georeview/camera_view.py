"""One camera's geometric review: residual vectors on a board frame, histogram + QQ, per-view
RMS (outliers flagged, views excludable), coverage / uncertainty / cross-validation maps,
parameters ±σ. Binds to the arrays of :mod:`studio.calibration.geometric.diagnostics`."""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (QDoubleSpinBox, QHBoxLayout, QLabel, QSplitter, QTableWidget, QTableWidgetItem,
                               QTabWidget, QVBoxLayout, QWidget)

from studio.gui.calibration.style import BACKGROUND, BADGE_COLOURS
from studio.gui.georeview.plots import GridMap, HistQQ, badge_html, value_label

EXCLUDED = "#808080"


class ResidualField(QWidget):
    """The board frame with every corner's residual drawn as a vector × ``scale``."""

    def __init__(self, parent=None):
        super().__init__(parent)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        row = QHBoxLayout()
        self.caption = QLabel("—")
        row.addWidget(self.caption, 1)
        row.addWidget(QLabel("vector scale ×"))
        self.scale = QDoubleSpinBox()
        self.scale.setRange(1.0, 2000.0)
        self.scale.setValue(100.0)
        self.scale.setSingleStep(25.0)
        self.scale.valueChanged.connect(self._draw)
        row.addWidget(self.scale)
        layout.addLayout(row)
        self.plot = pg.PlotWidget(background=BACKGROUND)
        self.plot.getViewBox().invertY(True)
        self.plot.getViewBox().setAspectLocked(True)
        self.image = pg.ImageItem(axisOrder="row-major")
        self.plot.addItem(self.image)
        self.arrows = self.plot.plot(pen=pg.mkPen("#ff4f6a", width=2), connect="pairs")
        self.dots = self.plot.plot(pen=None, symbol="o", symbolSize=4, symbolBrush="#ffe066", symbolPen=None)
        layout.addWidget(self.plot, 1)
        self.frame = None

    def set_frame(self, frame) -> None:
        self.frame = frame
        if frame is None:
            self.image.clear()
            self.arrows.setData([], [])
            self.dots.setData([], [])
            self.caption.setText("no board frame (see the notes)")
            return
        self.image.setImage(frame.rgb)
        self._draw()

    def _draw(self) -> None:
        f = self.frame
        if f is None:
            return
        s = self.scale.value()
        ends = f.points + f.residuals * s
        xy = np.empty((2 * len(f.points), 2))
        xy[0::2], xy[1::2] = f.points, ends
        self.arrows.setData(xy[:, 0], xy[:, 1])
        self.dots.setData(f.points[:, 0], f.points[:, 1])
        rms = float(np.sqrt(np.mean(np.sum(f.residuals ** 2, axis=1)))) if len(f.residuals) else float("nan")
        self.caption.setText(f"{f.camera}, view {f.view}: {len(f.points)} corners, RMS {rms:.3f} px; "
                             f"residual (image − model) × {s:g}")


class ViewsPlot(QWidget):
    """Per-view RMS bars (red: outlier by the calibration's rule, grey: excluded) and a table
    whose Exclude boxes (or a click on a bar) ask for exclusion: ``toggled(views, exclude)``."""

    toggled = Signal(list, bool)

    def __init__(self, parent=None):
        super().__init__(parent)
        layout = QHBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        self.plot = pg.PlotWidget(background=BACKGROUND, title="Per-view reprojection RMS (px)")
        self.plot.setLabel("bottom", "view (in time order)")
        self.plot.setLabel("left", "RMS (px)")
        self.plot.getAxis("left").enableAutoSIPrefix(False)
        self.bars = pg.BarGraphItem(x=[0], height=[0], width=0.8)
        self.plot.addItem(self.bars)
        self.limit = pg.InfiniteLine(angle=0, pen=pg.mkPen("#d64541", style=Qt.PenStyle.DashLine))
        self.plot.addItem(self.limit)
        self.plot.scene().sigMouseClicked.connect(self._clicked)
        layout.addWidget(self.plot, 3)
        self.table = QTableWidget(0, 4)
        self.table.setHorizontalHeaderLabels(["view", "RMS px", "flag", "exclude"])
        self.table.verticalHeader().setVisible(False)
        self.table.itemChanged.connect(self._item_changed)
        layout.addWidget(self.table, 2)
        self.views: list[str] = []
        self._filling = False

    def set_views(self, diag, excluded: set[str]) -> None:
        self.views = list(diag.views) + sorted(v for v in excluded if v not in diag.views)
        n = len(diag.views)
        colours = [BADGE_COLOURS["fail"] if diag.view_outlier[i] else "#5a8cff" for i in range(n)]
        colours = [EXCLUDED if v in excluded else c for v, c in zip(diag.views, colours)]
        self.bars.setOpts(x=np.arange(n), height=diag.view_rms, width=0.8, brushes=colours, pens=colours)
        limit = diag.outlier_limit_px if np.isfinite(diag.outlier_limit_px) else 0.0
        self.limit.setValue(limit)
        top = float(diag.view_rms.max()) * 1.25 if n else 1.0
        self.plot.setYRange(0, max(top, 1e-3), padding=0)
        self.plot.setXRange(-0.6, max(n - 0.4, 0.4), padding=0)
        where = "red dashes" if limit <= top else "above the plot"
        self.plot.setTitle(f"Per-view reprojection RMS (px) — outlier above {limit:.2f} px ({where}); "
                           f"{int(diag.view_outlier.sum())} outlier(s), {len(excluded)} excluded (grey)")
        self._filling = True
        self.table.setRowCount(len(self.views))
        for i, v in enumerate(self.views):
            rms = f"{diag.view_rms[i]:.3f}" if i < n else "—"
            flag = ("outlier" if i < n and diag.view_outlier[i] else "ok") if i < n else "excluded"
            for col, text in enumerate((v, rms, flag)):
                item = QTableWidgetItem(text)
                item.setFlags(item.flags() & ~Qt.ItemFlag.ItemIsEditable)
                if flag == "outlier":
                    item.setForeground(pg.mkColor(BADGE_COLOURS["fail"]))
                self.table.setItem(i, col, item)
            box = QTableWidgetItem()
            box.setFlags(Qt.ItemFlag.ItemIsUserCheckable | Qt.ItemFlag.ItemIsEnabled)
            box.setCheckState(Qt.CheckState.Checked if v in excluded else Qt.CheckState.Unchecked)
            self.table.setItem(i, 3, box)
        self._filling = False
        self.table.resizeColumnsToContents()

    def _item_changed(self, item) -> None:
        if self._filling or item.column() != 3:
            return
        self.toggled.emit([self.views[item.row()]], item.checkState() == Qt.CheckState.Checked)

    def _clicked(self, event) -> None:
        pos = self.plot.getViewBox().mapSceneToView(event.scenePos())
        i = int(round(pos.x()))
        if 0 <= i < len(self.views):
            box = self.table.item(i, 3)
            box.setCheckState(Qt.CheckState.Unchecked if box.checkState() == Qt.CheckState.Checked
                              else Qt.CheckState.Checked)


class ParamsTable(QTableWidget):
    """Parameters ±1σ (intrinsics px / unitless, rotation °, translation mm)."""

    def __init__(self, parent=None):
        super().__init__(0, 3, parent)
        self.setHorizontalHeaderLabels(["parameter", "value", "±1σ"])
        self.verticalHeader().setVisible(False)

    def set_params(self, params: dict[str, tuple[float, float]]) -> None:
        self.setRowCount(len(params))
        for i, (name, (v, s)) in enumerate(params.items()):
            for col, text in enumerate((name, f"{v:.5g}", f"{s:.3g}" if np.isfinite(s) else "—")):
                item = QTableWidgetItem(text)
                item.setFlags(item.flags() & ~Qt.ItemFlag.ItemIsEditable)
                self.setItem(i, col, item)
        self.resizeColumnsToContents()


class CameraView(QWidget):
    """The camera page: badges on top, then tabs Residuals · Views · Maps · Parameters."""

    toggled = Signal(str, list, bool)       # camera, views, exclude

    def __init__(self, parent=None, deferred: bool = False):
        super().__init__(parent)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        self.summary = value_label()
        layout.addWidget(self.summary)
        self.tabs = QTabWidget()
        layout.addWidget(self.tabs, 1)
        self.camera: str | None = None
        #: the children, one per step (each pyqtgraph view costs 20-60 ms of GUI thread to make)
        self.build = self._build_parts()
        if not deferred:
            for part in self.build:
                part()
            self.build = []

    def _build_parts(self) -> list:
        def residuals():
            self._res = QSplitter(Qt.Orientation.Horizontal)
            self.field = ResidualField()
            self._res.addWidget(self.field)
            self.tabs.addTab(self._res, "Residuals")

        def histqq():
            self.histqq = HistQQ()
            self._res.addWidget(self.histqq)
            self._res.setSizes([600, 500])

        def views():
            self.views = ViewsPlot()
            self.views.toggled.connect(lambda views, ex: self.toggled.emit(self.camera or "", views, ex))
            self.tabs.addTab(self.views, "Views")

        def maps_tab():
            self._maps = QWidget()
            self._maps_layout = QHBoxLayout(self._maps)
            self._maps_layout.setContentsMargins(0, 0, 0, 0)
            self.tabs.addTab(self._maps, "Maps")

        def grid(name, *args):
            def make():
                setattr(self, name, GridMap(*args))
                self._maps_layout.addWidget(getattr(self, name))
            return make

        def params():
            self.params = ParamsTable()
            self.tabs.addTab(self.params, "Parameters ±σ")

        return [residuals, histqq, views, maps_tab, grid("coverage", "Coverage (corners / cell)", "", "viridis"),
                grid("uncertainty", "Projection σ (px)", " px", "inferno"),
                grid("cross", "Cross-validation |Δ| / σ", "×", "magma"), params]

    def show_camera(self, camera: str, diag, plot, frame, verdict, excluded: set[str], checks: dict) -> None:
        for part in self.parts(camera, diag, plot, frame, verdict, excluded, checks):
            part()

    def parts(self, camera: str, diag, plot, frame, verdict, excluded: set[str], checks: dict) -> list:
        """Showing a camera as steps, one per turn of the event loop (the panel runs them)."""
        def summary():
            self.camera = camera
            badges = " ".join(badge_html(f"{checks[k][0]}: {verdict.text(k)}", verdict.badges.get(k, "none"))
                              for k in verdict.values)
            cv = (f"cross-validation (halves of {len(diag.halves[0])} and {len(diag.halves[1])} views): "
                  f"RMS difference {diag.cv_rms:.3f} px") if diag.halves[0] else ""
            notes = ("<br><i>" + "; ".join(diag.notes) + "</i>") if diag.notes else ""
            self.summary.setText(
                f"<b>{camera}</b> {badge_html(verdict.overall.upper(), verdict.overall)} — {len(diag.views)} views, "
                f"{len(diag.points)} corners, RMS {diag.rms:.3f} px, bias x {diag.bias[0]:+.3f} y {diag.bias[1]:+.3f} px,"
                f" σ x {diag.sigma[0]:.3f} y {diag.sigma[1]:.3f} px; {cv}<br>{badges}{notes}")

        def maps():
            cov = np.where(diag.coverage > 0, diag.coverage, np.nan)
            self.coverage.set_map(cov, diag.size, note=f"; {diag.coverage_share:.0%} of cells covered")
            self.uncertainty.set_map(diag.uncertainty, diag.size)
            top = float(np.nanmax(diag.cv_ratio)) if np.isfinite(diag.cv_ratio).any() else 5.0
            self.cross.set_map(diag.cv_ratio, diag.size, vmax=max(3.0, top))

        return [summary, lambda: self.field.set_frame(frame), lambda: self.histqq.set_plot(plot),
                lambda: self.views.set_views(diag, excluded), maps, lambda: self.params.set_params(diag.params)]
