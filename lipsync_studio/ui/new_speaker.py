"""File > New speaker from videos…: pick videos and a name, track and train them in a child
process with progress for each stage and Cancel, show the held-out table, load the model.

The work is ``pipeline.new_speaker.build_speaker_in_child``; ``NewSpeakerWorker`` only waits on
its pipe, so the event loop never waits on tracking or EM.
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path

from PySide6.QtCore import QObject, QThread, Signal
from PySide6.QtWidgets import (
    QDialog,
    QDialogButtonBox,
    QFileDialog,
    QFormLayout,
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

from lipsync_studio.config import TrainConfig
from lipsync_studio.core.evaluation import TRAINING_MEAN
from lipsync_studio.errors import LipsyncError
from lipsync_studio.io.video import VIDEO_SUFFIXES
from lipsync_studio.pipeline.new_speaker import (
    SpeakerCancelled,
    SpeakerResult,
    build_speaker_in_child,
    check_name,
)
from lipsync_studio.ui.feedback import Feedback
from lipsync_studio.ui.folders import UserFolders

logger = logging.getLogger(__name__)

VIDEO_FILTER = "Videos (" + " ".join(f"*{s}" for s in VIDEO_SUFFIXES) + ");;All files (*)"
BARS: tuple[tuple[str, str], ...] = (
    ("tracking", "Tracking (videos)"),
    ("EM", "Training (EM fits)"),
    ("evaluating", "Evaluating"),
)
"""Progress bars: the ``pipeline.new_speaker`` stage each shows, and its label."""
_BAR_OF = {"tracking": "tracking", "reading corpus": "EM", "EM": "EM", "evaluating": "evaluating"}


class NewSpeakerWorker(QThread):
    """Makes one speaker (``build_speaker_in_child``) and reports.

    Signals
    -------
    progress(str, int, int) : stage, done, total
    done(object) : the ``SpeakerResult``
    failed(str) : a message naming the file and the reason
    cancelled()
    """

    progress = Signal(str, int, int)
    done = Signal(object)
    failed = Signal(str)
    cancelled = Signal()

    def __init__(
        self,
        videos: list[Path],
        name: str,
        *,
        train_config: TrainConfig,
        data_dir: Path | None,
        parent: QObject | None = None,
    ) -> None:
        super().__init__(parent)
        self.setObjectName("lipsync-new-speaker-worker")
        self.videos, self.name = videos, name
        self.train_config, self.data_dir = train_config, data_dir
        self._stop = threading.Event()

    def cancel(self) -> None:
        self._stop.set()

    def run(self) -> None:
        try:
            result = build_speaker_in_child(
                self.videos,
                self.name,
                train_config=self.train_config,
                data_dir=self.data_dir,
                progress=lambda stage, done, total: self.progress.emit(stage, done, total),
                should_stop=self._stop.is_set,
            )
        except SpeakerCancelled:
            self.cancelled.emit()
        except LipsyncError as exc:
            self.failed.emit(str(exc))
        except Exception as exc:  # noqa: BLE001 - shown to the user, logged with traceback
            logger.exception("making speaker %s failed", self.name)
            self.failed.emit(f"making speaker {self.name!r} failed: {exc!r} (see the log file)")
        else:
            self.done.emit(result)


def table_rows(result: SpeakerResult) -> list[tuple[str, float, float]]:
    """(method, held-out RMSE, change against the training-mean baseline in %) for each method,
    the baseline last (its change is 0)."""
    base = result.table[TRAINING_MEAN]["rmse"] or float("nan")
    rows = []
    for method, row in result.table.items():
        if method != TRAINING_MEAN and row["rmse"] is not None:
            rows.append((method, float(row["rmse"]), 100.0 * (float(row["rmse"]) / base - 1.0)))
    return rows + [(TRAINING_MEAN, float(base), 0.0)]


class NewSpeakerDialog(QDialog):
    """Videos and a name in; a bar per stage, Cancel, and the held-out table out.

    Signals
    -------
    startRequested(list, str) : the videos (files and folders) and the name
    cancelRequested()
    """

    startRequested = Signal(list, str)
    cancelRequested = Signal()

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setWindowTitle("New speaker from videos")
        self.setMinimumWidth(520)
        layout = QVBoxLayout(self)
        layout.addWidget(QLabel("Videos of one speaker talking, facing the camera (a few minutes in all):"))
        self.videos = QListWidget()
        layout.addWidget(self.videos)
        row = QHBoxLayout()
        self.add_files = QPushButton("Add videos…")
        self.add_folder = QPushButton("Add folder…")
        self.remove = QPushButton("Remove")
        for button in (self.add_files, self.add_folder, self.remove):
            row.addWidget(button)
        row.addStretch(1)
        layout.addLayout(row)
        form = QFormLayout()
        self.name = QLineEdit()
        self.name.setPlaceholderText("e.g. Alex")
        form.addRow("Speaker name", self.name)
        self.bars: dict[str, QProgressBar] = {}
        for stage, label in BARS:
            bar = QProgressBar()
            bar.setRange(0, 1)
            bar.setValue(0)
            bar.setFormat("%v/%m")
            self.bars[stage] = bar
            form.addRow(label, bar)
        layout.addLayout(form)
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
        self.start_button = self.buttons.addButton("Track and train", QDialogButtonBox.ButtonRole.AcceptRole)
        self.cancel_button = self.buttons.addButton(QDialogButtonBox.StandardButton.Cancel)
        self.close_button = self.buttons.addButton(QDialogButtonBox.StandardButton.Close)
        layout.addWidget(self.buttons)
        self.add_files.clicked.connect(self._pick_files)
        self.add_folder.clicked.connect(self._pick_folder)
        self.remove.clicked.connect(self._remove_selected)
        self.start_button.clicked.connect(self._start)
        self.cancel_button.clicked.connect(self.cancelRequested)
        self.close_button.clicked.connect(self.close)
        self.set_running(False)

    # -- input -----------------------------------------------------------------------------------
    def add_paths(self, paths: list[str | Path]) -> None:
        """Add video files or folders to the list (each once)."""
        have = {self.videos.item(i).text() for i in range(self.videos.count())}
        for path in map(str, paths):
            if path not in have:
                self.videos.addItem(path)
                have.add(path)

    def _remove_selected(self) -> None:
        for item in self.videos.selectedItems():
            self.videos.takeItem(self.videos.row(item))

    def paths(self) -> list[Path]:
        return [Path(self.videos.item(i).text()) for i in range(self.videos.count())]

    def _pick_files(self) -> None:
        files, _ = QFileDialog.getOpenFileNames(self, "Videos of the speaker", "", VIDEO_FILTER)
        self.add_paths(list(files))

    def _pick_folder(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "A folder of videos of the speaker")
        if folder:
            self.add_paths([folder])

    def _start(self) -> None:
        if not self.paths():
            self.show_error("add some videos of the speaker first")
            return
        self.startRequested.emit(self.paths(), self.name.text())

    # -- feedback --------------------------------------------------------------------------------
    def set_running(self, running: bool) -> None:
        for widget in (self.add_files, self.add_folder, self.remove, self.name, self.start_button):
            widget.setEnabled(not running)
        self.cancel_button.setVisible(running)
        self.close_button.setVisible(not running)

    def reset(self) -> None:
        for bar in self.bars.values():
            bar.setRange(0, 1)
            bar.setValue(0)
        self.table.setVisible(False)
        self.status.setText("")

    def show_progress(self, stage: str, done: int, total: int) -> None:
        bar = self.bars.get(_BAR_OF.get(stage, ""))
        if bar is not None:
            bar.setRange(0, max(total, 1))
            bar.setValue(done)
            bar.setFormat(f"{stage} %v/%m")
        self.status.setText(f"{stage}…" if stage != "saving" else "saving the model…")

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
        lines += [f"skipped {line}" for line in result.skipped]
        self.status.setText("\n".join(lines))


class NewSpeakerController(QObject):
    """Owns the dialog and at most one ``NewSpeakerWorker``; says when a model is made.

    ``train_config`` is what the flow trains with (``TrainConfig()``; tests make it small), and
    the model and its corpus are kept in ``folders.data``.

    Parameters
    ----------
    feedback : where errors and news go
    folders : where the new speaker is kept
    dialog_parent : the widget the dialog opens over

    Signals
    -------
    speakerMade(object) : the ``SpeakerResult`` of a finished flow (the main window loads its
        model onto the head shown)
    """

    speakerMade = Signal(object)

    def __init__(
        self,
        feedback: Feedback,
        folders: UserFolders,
        dialog_parent: QWidget,
        parent: QObject | None = None,
    ) -> None:
        super().__init__(parent)
        self.feedback, self.folders, self.dialog_parent = feedback, folders, dialog_parent
        self.dialog: NewSpeakerDialog | None = None
        self.worker: NewSpeakerWorker | None = None
        self.train_config = TrainConfig()
        self.result: SpeakerResult | None = None

    def open_dialog(self) -> NewSpeakerDialog:
        if self.dialog is None:
            self.dialog = NewSpeakerDialog(self.dialog_parent)
            self.dialog.startRequested.connect(self.start)
            self.dialog.cancelRequested.connect(self.cancel)
        self.dialog.show()
        self.dialog.raise_()
        return self.dialog

    def start(self, videos: list[Path], name: str) -> None:
        dialog = self.open_dialog()
        if self.worker is not None:
            dialog.show_error("a speaker is being made already; wait or cancel it first")
            return
        data_dir = self.folders.data
        try:
            name = check_name(name, data_dir=data_dir)
        except LipsyncError as exc:
            dialog.show_error(str(exc))
            return
        dialog.reset()
        dialog.set_running(True)
        self.worker = NewSpeakerWorker(
            list(videos), name, train_config=self.train_config, data_dir=data_dir, parent=self
        )
        self.worker.progress.connect(dialog.show_progress)
        self.worker.done.connect(self._done)
        self.worker.failed.connect(self._failed)
        self.worker.cancelled.connect(lambda: dialog.show_error("cancelled; nothing was kept"))
        self.worker.finished.connect(self._finished)
        self.worker.start()

    def cancel(self) -> None:
        if self.worker is not None:
            self.worker.cancel()

    def _done(self, result: SpeakerResult) -> None:
        self.result = result
        if self.dialog is not None:
            self.dialog.show_result(result)
        self.feedback.status(f"speaker {result.name} made; loading {result.model_path.name}", 8000)
        self.speakerMade.emit(result)

    def _failed(self, text: str) -> None:
        if self.dialog is not None:
            self.dialog.show_error(text)
        self.feedback.error(text)

    def _finished(self) -> None:
        worker, self.worker = self.worker, None
        if self.dialog is not None:
            self.dialog.set_running(False)
        if worker is not None:
            worker.deleteLater()

    def shutdown(self) -> None:
        """Cancel a flow in flight and wait for its thread to end."""
        if self.worker is not None:
            self.worker.cancel()
            self.worker.wait()
