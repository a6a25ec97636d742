"""Widgets the control panel's sections are made of: log-scale and unit sliders with a number
box, forms, rows of buttons, combo boxes filled from the state, and a progress bar with Cancel
for long jobs."""

from __future__ import annotations

import math
from collections.abc import Sequence

from PySide6.QtCore import QSignalBlocker, Qt, Signal
from PySide6.QtWidgets import (
    QComboBox,
    QDoubleSpinBox,
    QFormLayout,
    QHBoxLayout,
    QProgressBar,
    QPushButton,
    QSlider,
    QWidget,
)

SLIDER_STEPS = 1000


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
        """Show ``value`` without emitting (nothing moves if the box shows it already, so that a
        slider being dragged is not set back by the change it made)."""
        if abs(value - self.box.value()) < 0.5 * 10 ** -self.box.decimals():
            return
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


def form_on(widget: QWidget) -> QFormLayout:
    """A form layout on ``widget`` (a section's group box) whose fields take the width given."""
    form = QFormLayout(widget)
    form.setFieldGrowthPolicy(QFormLayout.FieldGrowthPolicy.AllNonFixedFieldsGrow)
    return form


def button_row(*buttons: QWidget) -> QWidget:
    """``buttons`` side by side, as one row of a form."""
    row_widget = QWidget()
    row = QHBoxLayout(row_widget)
    row.setContentsMargins(0, 0, 0, 0)
    for button in buttons:
        row.addWidget(button)
    return row_widget


def progress_row() -> tuple[QWidget, QProgressBar, QPushButton]:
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


def align_labels(*forms: QFormLayout) -> None:
    """Give the labels of ``forms`` (stacked one over another) one width, so that their fields
    start in one column as in a single form."""
    labels: list[QWidget] = []
    for form in forms:
        for row in range(form.rowCount()):
            item = form.itemAt(row, QFormLayout.ItemRole.LabelRole)
            label = item.widget() if item is not None else None
            if label is not None:
                labels.append(label)
    width = max((label.sizeHint().width() for label in labels), default=0)
    for label in labels:
        label.setMinimumWidth(width)


def fill_combo(combo: QComboBox, names: Sequence[str], current: str) -> None:
    """List ``names`` in ``combo`` (if it lists others) and show ``current`` when it is one of
    them, without emitting."""
    with QSignalBlocker(combo):
        if [combo.itemText(i) for i in range(combo.count())] != list(names):
            combo.clear()
            combo.addItems(list(names))
        if current in names:
            combo.setCurrentText(current)
