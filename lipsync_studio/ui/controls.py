"""The control panel: a column of sections, each a widget of its own.

Conversion (method, L, articulation, beta, iterations, solver, shapes, Compare, metrics), Plots
(the PCA coefficients and weights plotted), Model and head, and Advanced (r) are bound to the
``AppState``: they write to it and follow its signals. Voice, Audio (playback and recording) and
Stream belong to the controllers that act on them (``voice``, ``playback``, ``recording``,
``stream``); each of those sections says what it shows through its methods and asks for what the
user starts through its signals, which the main window connects to the controllers. No maths here.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QIntValidator
from PySide6.QtWidgets import (
    QAbstractItemView,
    QCheckBox,
    QComboBox,
    QGroupBox,
    QLabel,
    QListWidget,
    QListWidgetItem,
    QPushButton,
    QSpinBox,
    QVBoxLayout,
    QWidget,
)

from lipsync_studio.config import SHAPE_SETS, SOLVERS
from lipsync_studio.errors import ParameterError
from lipsync_studio.ui.playback import PlaybackSection
from lipsync_studio.ui.recording import RecordingSection
from lipsync_studio.ui.state import AppState
from lipsync_studio.ui.stream import StreamPanel
from lipsync_studio.ui.voice import VoiceSection
from lipsync_studio.ui.widgets import LogSlider, UnitSlider, align_labels, form_on, progress_row

R_NOTE = "Moves no weight beyond rounding (the solver is invariant to rescaling theta): tune Iterations."

ReportError = Callable[[str], None]


def _guarded(report_error: ReportError, resync: Callable[[], None], change: Callable[[], None]) -> None:
    """Make a change to the state; a value it refuses is told and the widgets show the state."""
    try:
        change()
    except ParameterError as exc:
        report_error(str(exc))
        resync()


class ConversionSection(QGroupBox):
    """Method, L (with the bar of an L being trained), articulation, beta, iterations, solver,
    shapes, Compare and the metrics against ground truth.

    Signals
    -------
    historyChosen(str) : an L picked from the list or typed and entered (``training.py``
        switches to it or trains it)
    cancelTrainingRequested()
    """

    historyChosen = Signal(str)
    cancelTrainingRequested = Signal()

    def __init__(self, state: AppState, report_error: ReportError, parent: QWidget | None = None) -> None:
        super().__init__("Conversion", parent)
        self.state = state
        self.report_error = report_error
        self.method = QComboBox()
        self.history = QComboBox()
        self.history.setEditable(True)
        self.history.setValidator(QIntValidator(1, 999, self))
        self.history.setToolTip(
            "L, frames of previous visual state (eq. 11). Shipped values switch "
            "instantly; type another and press Enter to train it."
        )
        self.train_row, self.train_bar, self.train_cancel = progress_row()
        self.compare = QCheckBox("Compare conventional | proposed (| truth)")
        self.articulation = UnitSlider()
        self.articulation.setToolTip(
            "0: the conversion as it is; 1: the mouth moves with the training truth's variance "
            "(GMM conversion under-opens the mouth; 1 costs a little RMSE)"
        )
        self.beta = LogSlider(0.01, 1000.0, 2, minimum=0.0)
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
        self.metrics = QLabel("No ground truth for this clip.")
        self.metrics.setTextFormat(Qt.TextFormat.RichText)
        self.metrics.setWordWrap(True)
        form = form_on(self)
        form.addRow("Method", self.method)
        form.addRow("L (history)", self.history)
        form.addRow("", self.train_row)
        form.addRow("Articulation", self.articulation)
        form.addRow("beta", self.beta)
        form.addRow("Iterations", self.max_iter)
        form.addRow("Solver", self.solver)
        form.addRow("Shapes", self.shapes)
        form.addRow(self.compare)
        form.addRow(self.metrics)

        self.method.currentTextChanged.connect(self._method_picked)
        self.articulation.valueChanged.connect(lambda v: self._change(lambda: state.set_articulation(v)))
        self.beta.valueChanged.connect(lambda v: self._solver(beta=v))
        self.max_iter.valueChanged.connect(lambda v: self._solver(max_iter=v))
        self.solver.currentTextChanged.connect(lambda v: self._solver(solver=v))
        self.shapes.currentTextChanged.connect(lambda v: self._solver(shapes=v))
        self.compare.toggled.connect(state.set_compare)
        self.history.activated.connect(lambda _: self.historyChosen.emit(self.history_text()))
        line = self.history.lineEdit()
        if line is not None:
            line.returnPressed.connect(lambda: self.historyChosen.emit(self.history_text()))
        self.train_cancel.clicked.connect(self.cancelTrainingRequested)
        for signal in (state.choicesChanged, state.conversionChanged, state.solverChanged):
            signal.connect(self.sync)
        state.compareChanged.connect(self.compare.setChecked)
        state.resultsChanged.connect(self.show_metrics)
        self.sync()

    def _method_picked(self, text: str) -> None:
        if text:
            self._change(lambda: self.state.set_method(text))

    def _change(self, change: Callable[[], None]) -> None:
        _guarded(self.report_error, self.sync, change)

    def _solver(self, **changes: float | int | str) -> None:
        self._change(lambda: self.state.set_solver(**changes))

    def history_text(self) -> str:
        return self.history.currentText().strip()

    def sync(self) -> None:
        """Show the state's method, L values and parameters without emitting changes."""
        s = self.state
        combos = (self.method, self.history, self.max_iter, self.solver, self.shapes)
        for w in combos:
            w.blockSignals(True)
        if [self.method.itemText(i) for i in range(self.method.count())] != list(s.methods):
            self.method.clear()
            self.method.addItems(list(s.methods))
        self.method.setCurrentText(s.method)
        listed = [str(h) for h in s.histories]
        if [self.history.itemText(i) for i in range(self.history.count())] != listed:
            self.history.clear()
            self.history.addItems(listed)
        if self.history.currentText() != str(s.history or ""):
            self.history.setCurrentText(str(s.history or ""))
        self.history.setEnabled(s.method == "proposed")
        self.articulation.set_value(s.convert_config.articulation)
        self.beta.set_value(s.solver.beta)
        self.max_iter.setValue(s.solver.max_iter)
        self.solver.setCurrentText(s.solver.solver)
        self.shapes.setCurrentText(s.solver.shapes)
        self.compare.setChecked(s.compare)
        for w in combos:
            w.blockSignals(False)

    def show_metrics(self) -> None:
        """RMSE (eq. 15) and smoothness of each method against the clip's ground truth, if any."""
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

    def show_training(self, stage: str, done: int, total: int) -> None:
        """The bar of an L being trained: ``done`` of ``total`` in ``stage``."""
        self.train_row.setVisible(True)
        self.train_bar.setRange(0, max(total, 1))
        self.train_bar.setValue(done)
        self.train_bar.setFormat(f"{stage} %v/%m")

    def hide_training(self) -> None:
        self.train_row.setVisible(False)


class PlotsSection(QGroupBox):
    """Which PCA coefficients and which weights are plotted (ticked)."""

    def __init__(self, state: AppState, parent: QWidget | None = None) -> None:
        super().__init__("Plots", parent)
        self.state = state
        self.pca_list = QListWidget()
        self.weight_list = QListWidget()
        for lst in (self.pca_list, self.weight_list):
            lst.setSelectionMode(QAbstractItemView.SelectionMode.NoSelection)
            lst.setMaximumHeight(96)
            lst.itemChanged.connect(self._picked)
        form = form_on(self)
        form.addRow("PCA", self.pca_list)
        form.addRow("Weights", self.weight_list)
        state.choicesChanged.connect(self.sync)
        state.selectionChanged.connect(self.sync)
        self.sync()

    def _picked(self, _item: QListWidgetItem) -> None:
        self.state.set_selection(pca=_ticked_rows(self.pca_list), weights=_ticked_texts(self.weight_list))

    def sync(self) -> None:
        """List the model's coefficients and the head's channels, the state's picks ticked."""
        s = self.state
        for lst, texts, ticked in (
            (self.pca_list, [f"c{i + 1}" for i in range(s.n_pca)], {f"c{i + 1}" for i in s.selected_pca}),
            (self.weight_list, list(s.names), set(s.selected_weights)),
        ):
            lst.blockSignals(True)
            if [lst.item(i).text() for i in range(lst.count())] != texts:
                lst.clear()
                for text in texts:
                    item = QListWidgetItem(text)
                    item.setFlags(item.flags() | Qt.ItemFlag.ItemIsUserCheckable)
                    lst.addItem(item)
            for i in range(lst.count()):
                item = lst.item(i)
                item.setCheckState(
                    Qt.CheckState.Checked if item.text() in ticked else Qt.CheckState.Unchecked
                )
            lst.blockSignals(False)


def _ticked_rows(lst: QListWidget) -> list[int]:
    return [i for i in range(lst.count()) if lst.item(i).checkState() == Qt.CheckState.Checked]


def _ticked_texts(lst: QListWidget) -> list[str]:
    return [lst.item(i).text() for i in _ticked_rows(lst)]


class ModelSection(QGroupBox):
    """The model and head loaded, and the buttons that open others.

    Signals
    -------
    modelRequested(), headRequested() : Model… or Head… was clicked
    """

    modelRequested = Signal()
    headRequested = Signal()

    def __init__(self, state: AppState, parent: QWidget | None = None) -> None:
        super().__init__("Model and head", parent)
        self.state = state
        self.model_label = QLabel()
        self.head_label = QLabel()
        for label in (self.model_label, self.head_label):
            label.setWordWrap(True)
        self.model_button = QPushButton("Model…")
        self.head_button = QPushButton("Head…")
        form = form_on(self)
        form.addRow(self.model_button, self.model_label)
        form.addRow(self.head_button, self.head_label)
        self.model_button.clicked.connect(self.modelRequested)
        self.head_button.clicked.connect(self.headRequested)
        state.pipelineChanged.connect(self.show_model)
        state.choicesChanged.connect(self.show_model)

    def show_model(self) -> None:
        """The model file, its kind and L values, and the head's name."""
        pipeline = self.state.trained_pipeline
        if pipeline is None:
            return
        histories = ", ".join(map(str, self.state.histories)) or "-"
        self.model_label.setText(
            f"{Path(pipeline.model_path).name} ({pipeline.model.kind}, L in {histories})"
        )
        self.head_label.setText(pipeline.head.name if pipeline.head else "none")


class AdvancedSection(QGroupBox):
    """r of eq. 13: settable for the paper's form, but out of the way, since it moves no weight."""

    def __init__(self, state: AppState, report_error: ReportError, parent: QWidget | None = None) -> None:
        super().__init__("Advanced", parent)
        self.state = state
        self.r = LogSlider(0.01, 10.0, 3)
        self.r.setToolTip("Sigmoid slope of eq. 13, b = 1 / (1 + exp(-r theta)); see docs/solver.md")
        self.note = QLabel(R_NOTE)
        self.note.setWordWrap(True)
        form = form_on(self)
        form.addRow("r (eq. 13)", self.r)
        form.addRow(self.note)
        self.r.valueChanged.connect(
            lambda v: _guarded(report_error, self.sync, lambda: state.set_solver(r=v))
        )
        state.solverChanged.connect(self.sync)
        self.sync()

    def sync(self) -> None:
        self.r.set_value(self.state.solver.r)


class AudioBox(QGroupBox):
    """The Audio box: playback's rows over recording's, their labels in one column."""

    def __init__(self, playback: PlaybackSection, recording: RecordingSection) -> None:
        super().__init__("Audio")
        layout = QVBoxLayout(self)
        # The gap between the two forms is a gap between two rows of one.
        layout.setSpacing(max(playback.form.verticalSpacing(), 0))
        for section in (playback, recording):
            layout.addWidget(section)
        align_labels(playback.form, recording.form)


class ControlsPanel(QWidget):
    """Every section, top to bottom: Conversion, Voice, Plots, Audio, Stream, Model and head,
    Advanced."""

    def __init__(self, state: AppState, report_error: ReportError, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.conversion = ConversionSection(state, report_error)
        self.voice = VoiceSection(state)
        self.plots = PlotsSection(state)
        self.playback = PlaybackSection(state)
        self.recording = RecordingSection(state, report_error)
        self.audio = AudioBox(self.playback, self.recording)
        self.stream = StreamPanel()
        self.model = ModelSection(state)
        self.advanced = AdvancedSection(state, report_error)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(6, 6, 6, 6)
        for box in (
            self.conversion,
            self.voice,
            self.plots,
            self.audio,
            self.stream,
            self.model,
            self.advanced,
        ):
            layout.addWidget(box)
        layout.addStretch(1)
