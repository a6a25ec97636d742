"""File > New speaker from videos…: pick videos and a name, track and train them in a child
process with progress for each stage and Cancel, show the held-out table, load the model.

The work is ``pipeline.new_speaker.build_speaker_in_child``; ``NewSpeakerWorker`` only waits on
its pipe, so the event loop never waits on tracking or EM. Run as
``python -m lipsync_studio.ui.new_speaker VIDEO...`` it measures the window's worst event-loop
stall during the flow and prints one JSON object (``lipsync bench --gui`` does this).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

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

if TYPE_CHECKING:
    from lipsync_studio.ui.main_window import MainWindow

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
    """Owns the dialog and at most one ``NewSpeakerWorker``; loads the model it makes.

    ``train_config`` and ``data_dir`` are what the flow trains with and keeps the model in
    (defaults: ``TrainConfig()`` and the user data folder); tests make them small.

    Signals
    -------
    speakerMade(object) : the ``SpeakerResult`` of a finished flow (its model is loading)
    """

    speakerMade = Signal(object)

    def __init__(self, window: MainWindow) -> None:
        super().__init__(window)
        self.window = window
        self.dialog: NewSpeakerDialog | None = None
        self.worker: NewSpeakerWorker | None = None
        self.train_config = TrainConfig()
        self.data_dir: Path | None = None
        self.result: SpeakerResult | None = None

    def open_dialog(self) -> NewSpeakerDialog:
        if self.dialog is None:
            self.dialog = NewSpeakerDialog(self.window)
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
        try:
            name = check_name(name, data_dir=self.data_dir)
        except LipsyncError as exc:
            dialog.show_error(str(exc))
            return
        dialog.reset()
        dialog.set_running(True)
        self.worker = NewSpeakerWorker(
            list(videos), name, train_config=self.train_config, data_dir=self.data_dir, parent=self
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
        w = self.window
        head = w.pipeline.head if w.pipeline is not None else None
        w.load_pipeline(str(result.model_path), head.source if head is not None and head.source else None)
        w.statusBar().showMessage(f"speaker {result.name} made; loading {result.model_path.name}", 8000)
        self.speakerMade.emit(result)

    def _failed(self, text: str) -> None:
        if self.dialog is not None:
            self.dialog.show_error(text)
        self.window.show_error(text)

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


# -- the stall probe (``lipsync bench --gui``) ---------------------------------------------------
PROBE_CONFIG = TrainConfig(mixtures=4, aux_mixtures=4, history=3, histories=(3,), max_iter=10)
"""What the probe trains with: small, as the stall and not the model is measured (the work is
in the child process either way)."""


def measure_flow(
    videos: list[Path], *, model: str | None = None, cap_seconds: float = 600.0
) -> dict[str, object]:
    """The window's worst event-loop stall from Track and train to the new model loaded.

    Returns
    -------
    dict with ``new_speaker_stall_ms`` (the figure kept under 50 ms: the worst of
    ``new_speaker_work_stall_ms``, from Track and train to the table, and
    ``new_speaker_load_stall_ms``, the model loading), ``new_speaker_seconds``,
    ``new_speaker_videos``, ``new_speaker_ok`` and, when it failed, ``new_speaker_note``
    """
    import tempfile
    import time

    from PySide6.QtCore import QEvent, QSettings

    from lipsync_studio.ui.main_window import MainWindow
    from lipsync_studio.ui.stall_probe import StallProbe

    def wait(done: Callable[[], bool], seconds: float) -> bool:
        deadline = time.perf_counter() + seconds
        while not done() and time.perf_counter() < deadline:
            app.processEvents()
            time.sleep(0.001)
        return done()

    from lipsync_studio.ui.app import application

    app = application()
    with tempfile.TemporaryDirectory() as tmp:
        settings = QSettings(str(Path(tmp) / "bench.ini"), QSettings.Format.IniFormat)
        window = MainWindow(
            model=model, settings=settings, retrain_options={"cache_dir": Path(tmp) / "cache"}
        )
        window.resize(1400, 900)
        window.show()
        wait(lambda: window.worker.warm_ups_done > 0, 120)
        controller = window.new_speaker
        controller.train_config, controller.data_dir = PROBE_CONFIG, Path(tmp) / "data"
        dialog = controller.open_dialog()
        dialog.add_paths(list(videos))
        dialog.name.setText("bench")
        wait(lambda: False, 0.5)
        probe = StallProbe()
        probe.start()
        start = time.perf_counter()
        dialog.start_button.click()
        wait(lambda: controller.worker is None, cap_seconds)
        work_ms = probe.stop()
        # Loading the model it made is timed on its own: that is the window's own loading path.
        probe.start()
        made = controller.result is not None and wait(
            lambda: window.pipeline is not None and "bench" in window.pipeline.model_path, 120
        )
        wait(lambda: False, 1.0)
        load_ms = probe.stop()
        out: dict[str, object] = {
            "new_speaker_seconds": round(time.perf_counter() - start, 2),
            "new_speaker_stall_ms": round(max(work_ms, load_ms), 1),
            "new_speaker_work_stall_ms": round(work_ms, 1),
            "new_speaker_load_stall_ms": round(load_ms, 1),
            "new_speaker_videos": len(videos),
            "new_speaker_ok": bool(made and controller.result is not None),
        }
        if not out["new_speaker_ok"]:
            controller.shutdown()
            out["new_speaker_note"] = (
                window.errors[-1] if window.errors else f"not done in {cap_seconds:.0f} s"
            )
        window.close()
        # Deleted while the application exists: a GL view freed after it crashes on exit.
        window.deleteLater()
        app.sendPostedEvents(None, QEvent.Type.DeferredDelete)
        app.processEvents()
    return out


def main(argv: list[str] | None = None) -> int:
    import argparse
    import json

    p = argparse.ArgumentParser(prog="python -m lipsync_studio.ui.new_speaker")
    p.add_argument("videos", nargs="+", type=Path, help="videos of one speaker")
    p.add_argument("--model", help="the model the window opens first")
    args = p.parse_args(argv)
    print(json.dumps(measure_flow(list(args.videos), model=args.model)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
