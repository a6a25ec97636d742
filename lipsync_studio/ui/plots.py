"""Stacked pyqtgraph plots on one time axis: waveform, PCA trajectories, blendshape weights.

Every curve and the playheads are made once; new results only call ``setData`` and change
visibility. A click on any plot, or dragging a playhead, asks to seek.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import QWidget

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


def waveform_envelope(samples: np.ndarray, rate: int, bins: int = 4000) -> tuple[np.ndarray, np.ndarray]:
    """Min/max envelope of a clip for drawing: (times [shape=(2B,)], values [shape=(2B,)])."""
    n = len(samples)
    if n == 0:
        return np.zeros(0), np.zeros(0)
    bins = max(1, min(bins, n))
    edges = np.linspace(0, n, bins + 1).astype(int)
    lo = np.minimum.reduceat(samples, edges[:-1])
    hi = np.maximum.reduceat(samples, edges[:-1])
    t = edges[:-1] / rate
    return np.repeat(t, 2), np.column_stack([lo, hi]).reshape(-1)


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

    def __init__(self, state: AppState, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.state = state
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
        self._pca_legend = self.pca.addLegend(
            offset=(-8, 4), labelTextColor=(220, 220, 220), brush=(24, 26, 30, 200)
        )
        self._weight_legend = self.weights.addLegend(
            offset=(-8, 4), labelTextColor=(220, 220, 220), brush=(24, 26, 30, 200)
        )
        self._pca_curves: dict[tuple[str, int], pg.PlotDataItem] = {}
        self._weight_curves: dict[tuple[str, int], pg.PlotDataItem] = {}
        for method, colour in METHOD_COLOURS.items():
            for k in range(MAX_PCA):
                self._pca_curves[method, k] = self._curve(self.pca, colour, k)
            for k in range(MAX_WEIGHT_CURVES):
                self._weight_curves[method, k] = self._curve(self.weights, colour, k)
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
        state.resultsChanged.connect(self.update_results)
        state.selectionChanged.connect(self.update_results)
        state.compareChanged.connect(lambda _: self.update_results())
        state.positionChanged.connect(self.set_playhead)

    @staticmethod
    def _curve(plot: pg.PlotItem, colour: tuple[int, int, int], k: int) -> pg.PlotDataItem:
        curve = plot.plot(pen=pg.mkPen(colour, width=2 if k == 0 else 1.6, style=STYLES[k % len(STYLES)]))
        curve.setClipToView(True)
        curve.setDownsampling(auto=True, method="peak")
        curve.setVisible(False)
        return curve

    # -- data ----------------------------------------------------------------------------------
    def set_waveform(self, samples: np.ndarray, rate: int) -> None:
        t, v = waveform_envelope(samples, rate)
        self._wave_curve.setData(t, v)
        peak = float(np.max(np.abs(v))) if len(v) else 1.0
        self.wave.setYRange(-max(peak, 1e-3), max(peak, 1e-3), padding=0.05)
        duration = len(samples) / rate if rate else 0.0
        self.wave.setXRange(0.0, max(duration, 0.1), padding=0.0)
        for line in self.playheads:
            line.setBounds((0.0, max(duration, 0.0)))

    def plotted_methods(self) -> list[str]:
        """Methods drawn in the plots: the compared ones (with truth) or the current one with truth."""
        results = self.state.results
        methods = self.state.shown_methods()
        if results is not None and results.has_truth and "truth" not in methods:
            methods.append("truth")
        return [m for m in methods if results is not None and m in results.pca]

    def update_results(self) -> None:
        """Set every visible curve's data from the state; hide the rest.

        Colour tells the method (one legend entry each); line style tells the coefficient or
        blendshape, named in the plot's title.
        """
        results = self.state.results
        shown = self.plotted_methods()
        names = self.state.names
        chosen_weights = [names.index(n) for n in self.state.selected_weights if n in names][
            :MAX_WEIGHT_CURVES
        ]
        chosen_pca = [k for k in self.state.selected_pca if k < MAX_PCA]
        for legend in (self._pca_legend, self._weight_legend):
            legend.clear()
        top = 0.0
        for (method, k), curve in self._pca_curves.items():
            slot = chosen_pca.index(k) if k in chosen_pca else -1
            if results is not None and method in shown and slot >= 0 and k < results.pca[method].shape[1]:
                y = results.pca[method][:, k]
                curve.setData(np.arange(len(y)) / results.fps, y)
                curve.setPen(pg.mkPen(METHOD_COLOURS[method], width=2, style=STYLES[slot % len(STYLES)]))
                curve.setVisible(True)
                if slot == 0:
                    self._pca_legend.addItem(curve, method)
            else:
                curve.setVisible(False)
        for (method, slot), curve in self._weight_curves.items():
            if results is not None and method in shown and slot < len(chosen_weights):
                y = results.weights[method][:, chosen_weights[slot]]
                curve.setData(np.arange(len(y)) / results.fps, y)
                curve.setVisible(True)
                top = max(top, float(np.max(y)) if len(y) else 0.0)
                if slot == 0:
                    self._weight_legend.addItem(curve, method)
            else:
                curve.setVisible(False)
        self.pca.setTitle(
            "PCA coefficients: " + _style_key([f"c{k + 1}" for k in chosen_pca]),
            color=(210, 210, 210),
            size="10pt",
        )
        self.weights.setTitle(
            "Blendshape weights: " + _style_key([names[j] for j in chosen_weights]),
            color=(210, 210, 210),
            size="10pt",
        )
        self.pca.enableAutoRange(axis="y")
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
