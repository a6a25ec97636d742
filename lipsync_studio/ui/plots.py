"""Stacked pyqtgraph plots on one time axis: waveform, PCA trajectories, blendshape weights.

Every curve and the playheads are made once; new results only call ``setData`` and change
visibility. A click on any plot, or dragging a playhead, asks to seek.

Painting is what costs here (Qt's raster engine strokes every point of every curve), so:
each curve is cached as a pixmap (a moving playhead then blits instead of re-stroking every
curve), curves are peak-decimated to about two points per pixel column, pens are one pixel wide
(wider pens go through Qt's stroker, which is slower), and the two plots are refreshed on
separate ticks of the window's ``RedrawPacer``. The figures are in docs/gui-performance.md.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QPixmapCache
from PySide6.QtWidgets import QGraphicsItem, QWidget

from lipsync_studio.ui.pacing import RedrawPacer
from lipsync_studio.ui.state import AppState

METHOD_COLOURS: dict[str, tuple[int, int, int]] = {
    "conventional": (230, 140, 40),
    "proposed": (60, 160, 240),
    "trajectory": (170, 110, 220),
    "truth": (235, 235, 235),
}
STYLES = (
    Qt.PenStyle.SolidLine,
    Qt.PenStyle.DashLine,
    Qt.PenStyle.DotLine,
    Qt.PenStyle.DashDotLine,
    Qt.PenStyle.DashDotDotLine,
)
MAX_PCA = 10
MAX_WEIGHT_CURVES = 8
"""Weight names plotted at once; more would be unreadable."""
PIXMAP_CACHE_KB = 96 * 1024
"""Room for every visible curve's cached pixmap at 4K width; Qt's default (10 MB) would evict
them and silently bring back the full repaint on every playhead move."""


STYLE_NAMES = ("solid", "dashed", "dotted", "dash-dot", "dash-dot-dot")


def _style_key(labels: list[str]) -> str:
    """'c1 solid, c2 dashed, ...' for the plot titles."""
    return (
        ", ".join(f"{t} {STYLE_NAMES[i % len(STYLE_NAMES)]}" for i, t in enumerate(labels)) or "none picked"
    )


class PlotPanel(pg.GraphicsLayoutWidget):
    """Waveform, PCA and weight plots sharing the x (time) axis, with a playhead in each.

    Signals
    -------
    seekRequested(float) : seconds
    """

    seekRequested = Signal(float)

    def __init__(
        self, state: AppState, parent: QWidget | None = None, *, pacer: RedrawPacer | None = None
    ) -> None:
        super().__init__(parent)
        self.state = state
        self.pacer = pacer if pacer is not None else RedrawPacer(self)
        QPixmapCache.setCacheLimit(max(QPixmapCache.cacheLimit(), PIXMAP_CACHE_KB))
        self.setBackground((24, 26, 30))
        self.wave = self.addPlot(row=0, col=0)
        self.pca = self.addPlot(row=1, col=0)
        self.weights = self.addPlot(row=2, col=0)
        self.ci.layout.setRowStretchFactor(0, 2)
        self.ci.layout.setRowStretchFactor(1, 3)
        self.ci.layout.setRowStretchFactor(2, 3)
        titles = ("Waveform", "PCA coefficients", "Blendshape weights")
        for plot, title in zip((self.wave, self.pca, self.weights), titles, strict=True):
            plot.setTitle(title, color=(210, 210, 210), size="10pt")
            plot.showGrid(x=True, y=True, alpha=0.15)
            plot.setMenuEnabled(False)
            plot.getAxis("left").setWidth(48)
            plot.setMouseEnabled(x=True, y=False)
            plot.getViewBox().setDefaultPadding(0.02)
        self.pca.setXLink(self.wave)
        self.weights.setXLink(self.wave)
        self.wave.hideAxis("bottom")
        self.pca.hideAxis("bottom")
        self.weights.setLabel("bottom", "time", units="s")
        self.weights.setYRange(0.0, 1.0)
        self.wave.setYRange(-1.0, 1.0)
        self._wave_curve = self.wave.plot(pen=pg.mkPen((120, 200, 140), width=1))
        self._wave_curve.curve.setCacheMode(QGraphicsItem.CacheMode.DeviceCoordinateCache)
        self._legend_methods: dict[str, list[str]] = {"pca": [], "weights": []}
        self._pca_legend = self.pca.addLegend(
            offset=(-8, 4), labelTextColor=(220, 220, 220), brush=(24, 26, 30, 200)
        )
        self._weight_legend = self.weights.addLegend(
            offset=(-8, 4), labelTextColor=(220, 220, 220), brush=(24, 26, 30, 200)
        )
        # Made when first needed: every curve, hidden or not, does work on each change of the
        # shared time axis.
        self._pca_curves: dict[tuple[str, int], pg.PlotDataItem] = {}
        self._weight_curves: dict[tuple[str, int], pg.PlotDataItem] = {}
        self.playheads = []
        for plot in (self.wave, self.pca, self.weights):
            line = pg.InfiniteLine(
                pos=0.0,
                angle=90,
                movable=True,
                pen=pg.mkPen((250, 80, 80), width=2),
                hoverPen=pg.mkPen((255, 150, 150), width=3),
            )
            line.sigDragged.connect(self._dragged)
            plot.addItem(line)
            self.playheads.append(line)
        self.scene().sigMouseClicked.connect(self._clicked)
        state.converted.connect(lambda _: self.pacer.schedule("plot-waveform", self._show_waveform))
        state.resultsChanged.connect(self.refresh)
        state.selectionChanged.connect(self.refresh)
        state.compareChanged.connect(lambda _: self.refresh())
        state.positionChanged.connect(self.set_playhead)

    @staticmethod
    def _curve(
        pool: dict[tuple[str, int], pg.PlotDataItem], plot: pg.PlotItem, method: str, slot: int
    ) -> pg.PlotDataItem:
        """The curve of ``method`` in line-style ``slot`` of ``plot``, made on first use."""
        curve = pool.get((method, slot))
        if curve is None:
            colour = METHOD_COLOURS.get(method, (200, 200, 200))
            pen = pg.mkPen(colour, width=1, style=STYLES[slot % len(STYLES)])
            curve = plot.plot(pen=pen, autoDownsampleFactor=1.0)
            curve.setClipToView(True)
            curve.setDownsampling(auto=True, method="peak")
            curve.curve.setCacheMode(QGraphicsItem.CacheMode.DeviceCoordinateCache)
            pool[method, slot] = curve
        return curve

    # -- data ----------------------------------------------------------------------------------
    def set_waveform(self, times: np.ndarray, values: np.ndarray, duration: float) -> None:
        """Show a clip's min/max envelope (``waveform_envelope``) of ``duration`` seconds."""
        self._wave_curve.setData(times, values)
        peak = float(np.max(np.abs(values))) if len(values) else 1.0
        self.wave.setYRange(-max(peak, 1e-3), max(peak, 1e-3), padding=0.05)
        self.wave.setXRange(0.0, max(duration, 0.1), padding=0.0)
        for line in self.playheads:
            line.setBounds((0.0, max(duration, 0.0)))

    def _show_waveform(self) -> None:
        results, audio = self.state.results, self.state.audio
        if results is not None and audio is not None:
            times, values = results.waveform
            self.set_waveform(times, values, audio.seconds)

    def plotted_methods(self) -> list[str]:
        """Methods drawn in the plots: the compared ones (with truth) or the current one with truth."""
        results = self.state.results
        methods = self.state.shown_methods()
        if results is not None and results.has_truth and "truth" not in methods:
            methods.append("truth")
        return [m for m in methods if results is not None and m in results.pca]

    def refresh(self) -> None:
        """Redraw both plots from the state, each on its own tick of the pacer."""
        self.pacer.schedule("plot-pca", self.update_pca)
        self.pacer.schedule("plot-weights", self.update_weights)

    def update_results(self) -> None:
        """Redraw both plots from the state now."""
        self.update_pca()
        self.update_weights()

    def _legend(self, which: str, legend: pg.LegendItem, entries: list[tuple[pg.PlotDataItem, str]]) -> None:
        # Rebuilding a legend makes new graphics items; only do it when the methods change.
        methods = [m for _, m in entries]
        if methods == self._legend_methods[which] and len(legend.items) == len(entries):
            return
        legend.clear()
        for curve, method in entries:
            legend.addItem(curve, method)
        self._legend_methods[which] = methods

    @staticmethod
    def _title(plot: pg.PlotItem, text: str) -> None:
        # A new title relayouts the whole stack of plots: only when the text changes.
        if plot.titleLabel.text != text:
            plot.setTitle(text, color=(210, 210, 210), size="10pt")

    def update_pca(self) -> None:
        """Set the PCA plot's visible curves from the state; hide the rest.

        Colour tells the method (one legend entry each); line style tells the coefficient,
        named in the plot's title.
        """
        results = self.state.results
        shown = self.plotted_methods()
        chosen_pca = [k for k in self.state.selected_pca if k < MAX_PCA]
        entries: list[tuple[pg.PlotDataItem, str]] = []
        used: set[tuple[str, int]] = set()
        for method in shown if results is not None else []:
            pca = results.pca[method]  # type: ignore[union-attr]
            t = np.arange(len(pca)) / results.fps  # type: ignore[union-attr]
            for slot, k in enumerate(kk for kk in chosen_pca if kk < pca.shape[1]):
                curve = self._curve(self._pca_curves, self.pca, method, slot)
                curve.setData(t, pca[:, k])
                curve.setVisible(True)
                used.add((method, slot))
                if slot == 0:
                    entries.append((curve, method))
        for key, curve in self._pca_curves.items():
            if key not in used:
                curve.setVisible(False)
        self._legend("pca", self._pca_legend, entries)
        self._title(self.pca, "PCA coefficients: " + _style_key([f"c{k + 1}" for k in chosen_pca]))
        self.pca.enableAutoRange(axis="y")

    def update_weights(self) -> None:
        """Set the weight plot's visible curves from the state; hide the rest."""
        results = self.state.results
        shown = self.plotted_methods()
        names = self.state.names
        chosen_weights = [names.index(n) for n in self.state.selected_weights if n in names][
            :MAX_WEIGHT_CURVES
        ]
        entries: list[tuple[pg.PlotDataItem, str]] = []
        used: set[tuple[str, int]] = set()
        top = 0.0
        for method in shown if results is not None else []:
            weights = results.weights[method]  # type: ignore[union-attr]
            if weights.shape[1] != len(names):
                continue  # results for another head's channels, about to be replaced
            t = np.arange(len(weights)) / results.fps  # type: ignore[union-attr]
            for slot, j in enumerate(chosen_weights):
                curve = self._curve(self._weight_curves, self.weights, method, slot)
                y = weights[:, j]
                curve.setData(t, y)
                curve.setVisible(True)
                used.add((method, slot))
                top = max(top, float(np.max(y)) if len(y) else 0.0)
                if slot == 0:
                    entries.append((curve, method))
        for key, curve in self._weight_curves.items():
            if key not in used:
                curve.setVisible(False)
        self._legend("weights", self._weight_legend, entries)
        self._title(self.weights, "Blendshape weights: " + _style_key([names[j] for j in chosen_weights]))
        self.weights.setYRange(0.0, min(max(1.1 * top, 0.1), 1.0), padding=0.0)

    # -- playhead and seeking ------------------------------------------------------------------
    def set_playhead(self, seconds: float) -> None:
        for line in self.playheads:
            if not line.moving:
                line.blockSignals(True)
                line.setValue(seconds)
                line.blockSignals(False)

    def playhead_seconds(self) -> float:
        return float(self.playheads[0].value())

    def _dragged(self, line: pg.InfiniteLine) -> None:
        self.seekRequested.emit(float(line.value()))

    def _clicked(self, event: object) -> None:
        pos = event.scenePos()  # type: ignore[attr-defined]
        for plot in (self.wave, self.pca, self.weights):
            if plot.sceneBoundingRect().contains(pos):
                t = float(plot.getViewBox().mapSceneToView(pos).x())
                self.seekRequested.emit(max(t, 0.0))
                return
