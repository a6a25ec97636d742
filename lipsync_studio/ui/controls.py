"""The control panel: method, L, articulation, beta, iterations, compare, metrics, voice
calibration, plot picks, audio, advanced r.

Widgets write to the ``AppState`` and follow its signals; buttons that start work (open, play,
record, train, calibrate) are exposed for the main window to connect. No maths here.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QIntValidator
from PySide6.QtWidgets import (
    QAbstractItemView,
    QCheckBox,
    QComboBox,
    QDoubleSpinBox,
    QFormLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QListWidget,
    QListWidgetItem,
    QProgressBar,
    QPushButton,
    QSlider,
    QSpinBox,
    QVBoxLayout,
    QWidget,
)

from lipsync_studio.config import SHAPE_SETS, SOLVERS
from lipsync_studio.errors import ParameterError
from lipsync_studio.pipeline.live import BLOCK_MS_CHOICES
from lipsync_studio.ui.state import AppState
from lipsync_studio.ui.stream import StreamPanel

SLIDER_STEPS = 1000
R_NOTE = "Moves no weight beyond rounding (the solver is invariant to rescaling theta): tune Iterations."


class LogSlider(QWidget):
    """A slider on a log scale between ``low`` and ``high`` with a numeric box beside it.

    Signals
    -------
    valueChanged(float)
    """

    valueChanged = Signal(float)

    def __init__(
        self,
        low: float,
        high: float,
        decimals: int,
        parent: QWidget | None = None,
        *,
        minimum: float | None = None,
    ) -> None:
        super().__init__(parent)
        self.low, self.high = math.log10(low), math.log10(high)
        self.slider = QSlider(Qt.Orientation.Horizontal)
        self.slider.setRange(0, SLIDER_STEPS)
        self.box = QDoubleSpinBox()
        self.box.setDecimals(decimals)
        self.box.setRange(minimum if minimum is not None else low, high)
        self.box.setSingleStep(10 ** (-decimals + 1))
        self.box.setKeyboardTracking(False)
        layout = QHBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.slider, 3)
        layout.addWidget(self.box, 1)
        self.slider.valueChanged.connect(self._from_slider)
        self.box.valueChanged.connect(self._from_box)

    def _to_slider(self, value: float) -> int:
        if value <= 0:
            return 0
        x = (math.log10(value) - self.low) / (self.high - self.low)
        return int(round(min(max(x, 0.0), 1.0) * SLIDER_STEPS))

    def _from_slider(self, position: int) -> None:
        value = 10 ** (self.low + (self.high - self.low) * position / SLIDER_STEPS)
        self.box.blockSignals(True)
        self.box.setValue(value)
        self.box.blockSignals(False)
        self.valueChanged.emit(float(self.box.value()))

    def _from_box(self, value: float) -> None:
        self.slider.blockSignals(True)
        self.slider.setValue(self._to_slider(value))
        self.slider.blockSignals(False)
        self.valueChanged.emit(float(value))

    def value(self) -> float:
        return float(self.box.value())

    def set_value(self, value: float) -> None:
        """Show ``value`` without emitting."""
        for w in (self.slider, self.box):
            w.blockSignals(True)
        self.box.setValue(value)
        self.slider.setValue(self._to_slider(value))
        for w in (self.slider, self.box):
            w.blockSignals(False)


class UnitSlider(LogSlider):
    """A ``LogSlider`` on a linear scale from 0 to 1."""

    def __init__(self, decimals: int = 2, parent: QWidget | None = None) -> None:
        super().__init__(0.01, 1.0, decimals, parent, minimum=0.0)

    def _to_slider(self, value: float) -> int:
        return int(round(min(max(value, 0.0), 1.0) * SLIDER_STEPS))

    def _from_slider(self, position: int) -> None:
        self.box.blockSignals(True)
        self.box.setValue(position / SLIDER_STEPS)
        self.box.blockSignals(False)
        self.valueChanged.emit(float(self.box.value()))


def _form(title: str) -> tuple[QGroupBox, QFormLayout]:
    box = QGroupBox(title)
    form = QFormLayout(box)
    form.setFieldGrowthPolicy(QFormLayout.FieldGrowthPolicy.AllNonFixedFieldsGrow)
    return box, form


def _progress_row() -> tuple[QWidget, QProgressBar, QPushButton]:
    """A progress bar with a Cancel button beside it, hidden until a long job shows it."""
    bar = QProgressBar()
    bar.setTextVisible(True)
    cancel = QPushButton("Cancel")
    row_widget = QWidget()
    row = QHBoxLayout(row_widget)
    row.setContentsMargins(0, 0, 0, 0)
    row.addWidget(bar, 1)
    row.addWidget(cancel)
    row_widget.setVisible(False)
    return row_widget, bar, cancel


class ControlsPanel(QWidget):
    """Every control, bound to ``state``."""

    def __init__(
        self, state: AppState, report_error: Callable[[str], None], parent: QWidget | None = None
    ) -> None:
        super().__init__(parent)
        self.state = state
        self.report_error = report_error
        layout = QVBoxLayout(self)
        layout.setContentsMargins(6, 6, 6, 6)

        box, form = _form("Conversion")
        self.method = QComboBox()
        self.history = QComboBox()
        self.history.setEditable(True)
        self.history.setValidator(QIntValidator(1, 999, self))
        self.history.setToolTip(
            "L, frames of previous visual state (eq. 11). Shipped values switch "
            "instantly; type another and press Enter to train it."
        )
        train_row, self.train_bar, self.train_cancel = _progress_row()
        self.train_row = train_row
        self.compare = QCheckBox("Compare conventional | proposed (| truth)")
        self.articulation = UnitSlider()
        self.articulation.setToolTip(
            "0: the conversion as it is; 1: the mouth moves with the training truth's variance "
            "(GMM conversion under-opens the mouth; 1 costs a little RMSE)"
        )
        self.beta = LogSlider(0.01, 1000.0, 2, minimum=0.0)
        self.r = LogSlider(0.01, 10.0, 3)
        self.r.setToolTip("Sigmoid slope of eq. 13, b = 1 / (1 + exp(-r theta)); see docs/solver.md")
        self.max_iter = QSpinBox()
        self.max_iter.setRange(1, 1000)
        self.solver = QComboBox()
        self.solver.addItems(list(SOLVERS))
        self.solver.setToolTip(
            "paper: the sigmoid form (eq. 13-14) per frame, Newton to convergence; lbfgs: the same by "
            "the paper's L-BFGS (stops at 1e-3); qp: the box QP"
        )
        self.shapes = QComboBox()
        self.shapes.addItems(list(SHAPE_SETS))
        self.shapes.setToolTip(
            "all: every blendshape of the head; mouth: only the jaw and mouth shapes are solved, "
            "brows and lids stay at rest"
        )
        form.addRow("Method", self.method)
        form.addRow("L (history)", self.history)
        form.addRow("", train_row)
        form.addRow("Articulation", self.articulation)
        form.addRow("beta", self.beta)
        form.addRow("Iterations", self.max_iter)
        form.addRow("Solver", self.solver)
        form.addRow("Shapes", self.shapes)
        form.addRow(self.compare)
        self.metrics = QLabel("No ground truth for this clip.")
        self.metrics.setTextFormat(Qt.TextFormat.RichText)
        self.metrics.setWordWrap(True)
        form.addRow(self.metrics)
        layout.addWidget(box)

        box, form = _form("Voice")
        self.voice_label = QLabel("Voice: as trained")
        self.voice_label.setWordWrap(True)
        self.voice_label.setToolTip(
            "A calibration moves where each GMM mixture listens to this voice (MAP adaptation "
            "of the audio means); the mapping to faces stays as trained"
        )
        self.calibrate_button = QPushButton("Calibrate…")
        self.calibrate_button.setToolTip("Calibrate to the voice in one or more audio files (5 s or more)")
        self.calibrate_mic_button = QPushButton("Microphone (20 s)")
        self.calibrate_mic_button.setToolTip("Record 20 s from the input device, then calibrate to it")
        self.clear_voice_button = QPushButton("Clear")
        self.clear_voice_button.setEnabled(False)
        buttons = QWidget()
        row = QHBoxLayout(buttons)
        row.setContentsMargins(0, 0, 0, 0)
        for button in (self.calibrate_button, self.calibrate_mic_button, self.clear_voice_button):
            row.addWidget(button)
        voice_row, self.voice_bar, self.voice_cancel = _progress_row()
        self.voice_row = voice_row
        form.addRow(self.voice_label)
        form.addRow(buttons)
        form.addRow(voice_row)
        layout.addWidget(box)

        box, form = _form("Plots")
        self.pca_list = QListWidget()
        self.weight_list = QListWidget()
        for lst in (self.pca_list, self.weight_list):
            lst.setSelectionMode(QAbstractItemView.SelectionMode.NoSelection)
            lst.setMaximumHeight(96)
        form.addRow("PCA", self.pca_list)
        form.addRow("Weights", self.weight_list)
        layout.addWidget(box)

        box, form = _form("Audio")
        self.open_button = QPushButton("Open…")
        self.play_button = QPushButton("Play")
        self.play_button.setCheckable(True)
        self.loop = QCheckBox("Loop")
        buttons = QWidget()
        row = QHBoxLayout(buttons)
        row.setContentsMargins(0, 0, 0, 0)
        for w in (self.open_button, self.play_button, self.loop):
            row.addWidget(w)
        self.time_label = QLabel("0.00 / 0.00 s")
        self.output_device = QComboBox()
        self.input_device = QComboBox()
        self.block_size = QComboBox()
        self.block_size.setToolTip(
            "Live input block: shorter blocks move the mouth sooner, longer ones ride out a busy machine"
        )
        for ms in BLOCK_MS_CHOICES:
            self.block_size.addItem(f"{ms} ms", ms)
        self.record_button = QPushButton("Record")
        self.record_button.setCheckable(True)
        self.level = QProgressBar()
        self.level.setRange(0, 100)
        self.level.setTextVisible(False)
        self.level.setMaximumHeight(10)
        self.latency = QLabel("")
        self.latency.setWordWrap(True)
        form.addRow(buttons)
        form.addRow("Position", self.time_label)
        form.addRow("Output", self.output_device)
        form.addRow("Input", self.input_device)
        form.addRow("Block", self.block_size)
        form.addRow(self.record_button)
        form.addRow("Level", self.level)
        form.addRow(self.latency)
        layout.addWidget(box)
        self.stream = StreamPanel()
        layout.addWidget(self.stream)

        box, form = _form("Model and head")
        self.model_label = QLabel()
        self.head_label = QLabel()
        for label in (self.model_label, self.head_label):
            label.setWordWrap(True)
        self.model_button = QPushButton("Model…")
        self.head_button = QPushButton("Head…")
        form.addRow(self.model_button, self.model_label)
        form.addRow(self.head_button, self.head_label)
        layout.addWidget(box)

        # r stays settable for the paper's form (eq. 13), but out of the way: it moves no weight.
        box, form = _form("Advanced")
        self.r_note = QLabel(R_NOTE)
        self.r_note.setWordWrap(True)
        form.addRow("r (eq. 13)", self.r)
        form.addRow(self.r_note)
        layout.addWidget(box)
        layout.addStretch(1)

        self.method.currentTextChanged.connect(self._method)
        self.articulation.valueChanged.connect(lambda v: self._guard(lambda: self.state.set_articulation(v)))
        self.beta.valueChanged.connect(lambda v: self._solver(beta=v))
        self.r.valueChanged.connect(lambda v: self._solver(r=v))
        self.max_iter.valueChanged.connect(lambda v: self._solver(max_iter=v))
        self.solver.currentTextChanged.connect(lambda v: self._solver(solver=v))
        self.shapes.currentTextChanged.connect(lambda v: self._solver(shapes=v))
        self.compare.toggled.connect(state.set_compare)
        self.loop.toggled.connect(lambda on: setattr(state, "loop", on))
        self.pca_list.itemChanged.connect(self._picked)
        self.weight_list.itemChanged.connect(self._picked)
        state.selectionChanged.connect(self.sync)
        state.resultsChanged.connect(self.show_metrics)
        state.compareChanged.connect(self.compare.setChecked)

    # -- writes to the state -------------------------------------------------------------------
    def _guard(self, change: Callable[[], None]) -> None:
        try:
            change()
        except ParameterError as exc:
            self.report_error(str(exc))
            self.sync()

    def _method(self, text: str) -> None:
        if text:
            self._guard(lambda: self.state.set_method(text))

    def _solver(self, **changes: float | int | str) -> None:
        self._guard(lambda: self.state.set_solver(**changes))

    def _picked(self, _item: QListWidgetItem) -> None:
        pca = [
            i
            for i in range(self.pca_list.count())
            if self.pca_list.item(i).checkState() == Qt.CheckState.Checked
        ]
        weights = [
            self.weight_list.item(i).text()
            for i in range(self.weight_list.count())
            if self.weight_list.item(i).checkState() == Qt.CheckState.Checked
        ]
        self.state.set_selection(pca=pca, weights=weights)

    def history_text(self) -> str:
        return self.history.currentText().strip()

    # -- follows the state ---------------------------------------------------------------------
    def sync(self) -> None:
        """Show the state's values in every control without emitting changes."""
        s = self.state
        widgets = (self.method, self.history, self.max_iter, self.solver, self.shapes,
                   self.pca_list, self.weight_list)  # fmt: skip
        for w in widgets:
            w.blockSignals(True)
        if [self.method.itemText(i) for i in range(self.method.count())] != list(s.methods):
            self.method.clear()
            self.method.addItems(list(s.methods))
        self.method.setCurrentText(s.method)
        self.history.clear()
        self.history.addItems([str(h) for h in s.histories])
        self.history.setCurrentText(str(s.history or ""))
        self.history.setEnabled(s.method == "proposed")
        self.articulation.set_value(s.convert_config.articulation)
        self.beta.set_value(s.solver.beta)
        self.r.set_value(s.solver.r)
        self.max_iter.setValue(s.solver.max_iter)
        self.solver.setCurrentText(s.solver.solver)
        self.shapes.setCurrentText(s.solver.shapes)
        self.compare.setChecked(s.compare)
        k = next(iter(s.results.pca.values())).shape[1] if s.results and s.results.pca else 10
        if self.pca_list.count() != k:
            self.pca_list.clear()
            for i in range(k):
                item = QListWidgetItem(f"c{i + 1}")
                item.setFlags(item.flags() | Qt.ItemFlag.ItemIsUserCheckable)
                self.pca_list.addItem(item)
        for i in range(self.pca_list.count()):
            on = i in s.selected_pca
            self.pca_list.item(i).setCheckState(Qt.CheckState.Checked if on else Qt.CheckState.Unchecked)
        if [self.weight_list.item(i).text() for i in range(self.weight_list.count())] != list(s.names):
            self.weight_list.clear()
            for name in s.names:
                item = QListWidgetItem(name)
                item.setFlags(item.flags() | Qt.ItemFlag.ItemIsUserCheckable)
                self.weight_list.addItem(item)
        chosen = set(s.selected_weights)
        for i in range(self.weight_list.count()):
            item = self.weight_list.item(i)
            item.setCheckState(Qt.CheckState.Checked if item.text() in chosen else Qt.CheckState.Unchecked)
        for w in widgets:
            w.blockSignals(False)

    def show_metrics(self) -> None:
        r = self.state.results
        if r is None or not r.metrics:
            self.metrics.setText("No ground truth for this clip.")
            return
        rows = "".join(
            f"<tr><td>{m}</td><td align='right'>{v['rmse']:.2f}</td>"
            f"<td align='right'>{v['smoothness_ratio']:.2f}</td></tr>"
            for m, v in r.metrics.items()
        )
        self.metrics.setText(
            "<b>Against ground truth</b><table cellspacing='4'>"
            "<tr><th align='left'>method</th><th>RMSE (eq. 15)</th><th>smoothness</th></tr>"
            f"{rows}</table>"
        )

    def set_devices(self, outputs: list[str], inputs: list[str], output: str, input_: str) -> None:
        for combo, names, current in (
            (self.output_device, outputs, output),
            (self.input_device, inputs, input_),
        ):
            combo.blockSignals(True)
            combo.clear()
            combo.addItems(names)
            if current in names:
                combo.setCurrentText(current)
            combo.blockSignals(False)

    def show_training(self, stage: str, done: int, total: int) -> None:
        self.train_row.setVisible(True)
        self.train_bar.setRange(0, max(total, 1))
        self.train_bar.setValue(done)
        self.train_bar.setFormat(f"{stage} %v/%m")

    def hide_training(self) -> None:
        self.train_row.setVisible(False)

    def show_voice_progress(self, text: str, done: int, total: int) -> None:
        """The voice row's bar: a countdown, or busy (``total`` 0) while calibrating."""
        self.voice_row.setVisible(True)
        self.voice_bar.setRange(0, max(total, 0))
        self.voice_bar.setValue(done)
        self.voice_bar.setFormat(text)
        self.voice_cancel.setVisible(total > 0)

    def hide_voice_progress(self) -> None:
        self.voice_row.setVisible(False)
