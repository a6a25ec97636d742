"""The File > New speaker dialog: videos and a name in, then one of two ways side by side:
Adapt the loaded model (about 1-5 minutes of video) or Train a model of the speaker's own
(20 minutes or more); a bar per stage of the way chosen, Cancel, and what was made."""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Signal, SignalInstance
from PySide6.QtWidgets import (
    QDialog,
    QDialogButtonBox,
    QFileDialog,
    QFormLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QListWidget,
    QProgressBar,
    QPushButton,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from lipsync_studio.core.evaluation import TRAINING_MEAN
from lipsync_studio.io.video import VIDEO_SUFFIXES
from lipsync_studio.io.voice_file import describe_voice
from lipsync_studio.pipeline.adapt_speaker import AdaptResult
from lipsync_studio.pipeline.new_speaker import SpeakerResult

VIDEO_FILTER = "Videos (" + " ".join(f"*{s}" for s in VIDEO_SUFFIXES) + ");;All files (*)"
ADAPT, TRAIN = "adapt", "train"
BARS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("tracking", "Tracking (videos)", (ADAPT, TRAIN)),
    ("adapting", "Adapting", (ADAPT,)),
    ("EM", "Training (EM fits)", (TRAIN,)),
    ("evaluating", "Evaluating", (TRAIN,)),
)
"""Progress bars: the stage each shows, its label, and the ways that have it."""
_BAR_OF = {
    "tracking": "tracking",
    "reading corpus": "EM",
    "EM": "EM",
    "evaluating": "evaluating",
    "adapting": "adapting",
}
_ADAPT_TEXT = (
    "Adapts the loaded model to this speaker's voice and face: quick, and good from a minute "
    "of speech. The result is a voice, kept in your data folder and active at once. A folder "
    "that lipsync track made is taken as it is."
)
_TRAIN_TEXT = (
    "Trains a model of this speaker's own from scratch, with 10 % of the videos held out to "
    "score it. Slower, and better than adapting only with plenty of video."
)


def table_rows(result: SpeakerResult) -> list[tuple[str, float, float]]:
    """(method, held-out RMSE, change against the training-mean baseline in %) for each method,
    the baseline last (its change is 0)."""
    base = result.table[TRAINING_MEAN]["rmse"] or float("nan")
    rows = []
    for method, row in result.table.items():
        if method != TRAINING_MEAN and row["rmse"] is not None:
            rows.append((method, float(row["rmse"]), 100.0 * (float(row["rmse"]) / base - 1.0)))
    return rows + [(TRAINING_MEAN, float(base), 0.0)]


def _way(title: str, text: str, button: QPushButton) -> QGroupBox:
    box = QGroupBox(title)
    layout = QVBoxLayout(box)
    label = QLabel(text)
    label.setWordWrap(True)
    layout.addWidget(label, 1)
    layout.addWidget(button)
    return box


class NewSpeakerDialog(QDialog):
    """Videos and a name in; Adapt or Train; a bar per stage, Cancel, and the result out.

    Signals
    -------
    startRequested(list, str) : train: the videos (files and folders) and the name
    adaptRequested(list, str) : adapt: the videos, folders or tracked corpus, and the name
    cancelRequested()
    """

    startRequested = Signal(list, str)
    adaptRequested = Signal(list, str)
    cancelRequested = Signal()

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setWindowTitle("New speaker from videos")
        self.setMinimumWidth(640)
        layout = QVBoxLayout(self)
        layout.addWidget(QLabel("Videos of one speaker talking, facing the camera, or a folder of them:"))
        self.videos = QListWidget()
        self.videos.setMinimumHeight(90)
        layout.addWidget(self.videos)
        row = QHBoxLayout()
        self.add_files = QPushButton("Add videos…")
        self.add_folder = QPushButton("Add folder…")
        self.remove = QPushButton("Remove")
        for button in (self.add_files, self.add_folder, self.remove):
            row.addWidget(button)
        row.addStretch(1)
        layout.addLayout(row)
        names = QFormLayout()
        self.name = QLineEdit()
        self.name.setPlaceholderText("e.g. Alex (a folder added names it)")
        names.addRow("Speaker name", self.name)
        layout.addLayout(names)
        self.adapt_button = QPushButton("Track and adapt")
        self.start_button = QPushButton("Track and train")
        ways = QHBoxLayout()
        ways.addWidget(_way("Adapt (about 1-5 minutes of video)", _ADAPT_TEXT, self.adapt_button))
        ways.addWidget(_way("Train (20 minutes or more)", _TRAIN_TEXT, self.start_button))
        layout.addLayout(ways)
        self.progress = QFormLayout()
        self.bars: dict[str, QProgressBar] = {}
        for stage, label, _ in BARS:
            bar = QProgressBar()
            bar.setFormat("%v/%m")
            self.bars[stage] = bar
            self.progress.addRow(label, bar)
        layout.addLayout(self.progress)
        self.status = QLabel("")
        self.status.setWordWrap(True)
        layout.addWidget(self.status)
        self.table = QTableWidget(0, 3)
        self.table.setHorizontalHeaderLabels(["Method", "Held-out RMSE", "vs training mean"])
        self.table.horizontalHeader().setStretchLastSection(True)
        self.table.verticalHeader().setVisible(False)
        self.table.setVisible(False)
        layout.addWidget(self.table)
        self.buttons = QDialogButtonBox()
        self.cancel_button = self.buttons.addButton(QDialogButtonBox.StandardButton.Cancel)
        self.close_button = self.buttons.addButton(QDialogButtonBox.StandardButton.Close)
        layout.addWidget(self.buttons)
        self.add_files.clicked.connect(self._pick_files)
        self.add_folder.clicked.connect(self._pick_folder)
        self.remove.clicked.connect(self._remove_selected)
        self.start_button.clicked.connect(lambda: self._start(self.startRequested))
        self.adapt_button.clicked.connect(lambda: self._start(self.adaptRequested))
        self.cancel_button.clicked.connect(self.cancelRequested)
        self.close_button.clicked.connect(self.close)
        self.reset(None)
        self.set_running(False)

    # -- input -----------------------------------------------------------------------------------
    def add_paths(self, paths: list[str | Path]) -> None:
        """Add video files or folders to the list (each once); the first folder names the
        speaker when no name is given."""
        have = {self.videos.item(i).text() for i in range(self.videos.count())}
        for path in map(str, paths):
            if path not in have:
                self.videos.addItem(path)
                have.add(path)
                if not self.name.text().strip() and Path(path).is_dir():
                    self.name.setText(Path(path).name)

    def _remove_selected(self) -> None:
        for item in self.videos.selectedItems():
            self.videos.takeItem(self.videos.row(item))

    def paths(self) -> list[Path]:
        return [Path(self.videos.item(i).text()) for i in range(self.videos.count())]

    def _pick_files(self) -> None:
        files, _ = QFileDialog.getOpenFileNames(self, "Videos of the speaker", "", VIDEO_FILTER)
        self.add_paths(list(files))

    def _pick_folder(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "A folder of videos of the speaker, or one tracked")
        if folder:
            self.add_paths([folder])

    def _start(self, signal: SignalInstance) -> None:
        if not self.paths():
            self.show_error("add some videos of the speaker first")
            return
        signal.emit(self.paths(), self.name.text())

    # -- feedback --------------------------------------------------------------------------------
    def set_running(self, running: bool) -> None:
        for widget in (self.add_files, self.add_folder, self.remove, self.name):
            widget.setEnabled(not running)
        self.start_button.setEnabled(not running)
        self.adapt_button.setEnabled(not running)
        self.cancel_button.setVisible(running)
        self.close_button.setVisible(not running)

    def reset(self, way: str | None) -> None:
        """Empty bars, the bars of ``way`` (ADAPT or TRAIN; None: none) shown, no result."""
        for stage, _, ways in BARS:
            bar = self.bars[stage]
            bar.setRange(0, 1)
            bar.setValue(0)
            bar.setFormat("%v/%m")
            self.progress.setRowVisible(bar, way in ways)
        self.table.setVisible(False)
        self.status.setText("")

    def show_progress(self, stage: str, done: int, total: int) -> None:
        bar = self.bars.get(_BAR_OF.get(stage, ""))
        if bar is not None:
            bar.setRange(0, max(total, 1))
            bar.setValue(done)
            bar.setFormat(f"{stage} %v/%m")
        self.status.setText(f"{stage}…" if stage != "saving" else "saving…")

    def show_error(self, text: str) -> None:
        self.status.setText(f"<span style='color:#c33'>{text}</span>")

    def show_result(self, result: SpeakerResult) -> None:
        rows = table_rows(result)
        self.table.setRowCount(len(rows))
        for i, (method, value, change) in enumerate(rows):
            cells = (method, f"{value:.3f}", "baseline" if method == TRAINING_MEAN else f"{change:+.1f} %")
            for j, text in enumerate(cells):
                self.table.setItem(i, j, QTableWidgetItem(text))
        self.table.resizeColumnsToContents()
        # Tall enough for every row: four lines need no scrolling.
        height = self.table.horizontalHeader().height() + 2 * self.table.frameWidth()
        self.table.setMinimumHeight(height + sum(self.table.rowHeight(i) for i in range(len(rows))))
        self.table.setVisible(True)
        self.adjustSize()
        lines = [
            f"{result.name}: trained on {len(result.trained_on)} videos, evaluated on "
            f"{len(result.held_out)} held out ({', '.join(result.held_out)}); saved as {result.model_path}"
        ]
        self._show_lines(lines, result.skipped)

    def show_adapted(self, result: AdaptResult) -> None:
        voice = result.adapted.meta["voice"]
        lines = [
            f"{result.name}: {describe_voice(voice)}, warp {voice['warp']:.2f}; saved as "
            f"{result.voice_path} and active now (Voice > Clear goes back to the model as trained)"
        ]
        self._show_lines(lines, result.skipped)

    def _show_lines(self, lines: list[str], skipped: list[str]) -> None:
        self.status.setText("\n".join(lines + [f"skipped {line}" for line in skipped]))
