"""Export from the app: ``ExportDialog`` (formats, file name, rate, method) and the export job,
written by a thread the ``ExportController`` owns and ends in ``shutdown``."""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor, wait
from pathlib import Path

from PySide6.QtCore import QObject, QTimer, Signal
from PySide6.QtWidgets import (
    QCheckBox,
    QComboBox,
    QDialog,
    QDialogButtonBox,
    QFileDialog,
    QFormLayout,
    QHBoxLayout,
    QLineEdit,
    QPushButton,
    QVBoxLayout,
    QWidget,
)

from lipsync_studio.config import EXPORT_FPS, ConvertConfig
from lipsync_studio.core.track import WeightTrack
from lipsync_studio.errors import LipsyncError
from lipsync_studio.io.export import EXPORT_SUFFIX, check_export_formats
from lipsync_studio.io.export.resample import check_fps
from lipsync_studio.pipeline.export import export_clip
from lipsync_studio.pipeline.pipeline import Conversion
from lipsync_studio.ui.feedback import Feedback
from lipsync_studio.ui.state import AppState

logger = logging.getLogger(__name__)

EXPORT_POLL_MS = 50
"""How often the controller looks whether a background export is done."""


class ExportController(QObject):
    """Writes the current track to files, now (``export``) or on its own thread.

    Parameters
    ----------
    state : the app state: the pipeline, the clip, its results and the parameters
    feedback : where errors and news go
    dialog_parent : the widget the export dialog opens over

    Signals
    -------
    finished(list, str) : a background export ended: the paths written, or an error
    """

    finished = Signal(object, str)

    def __init__(
        self, state: AppState, feedback: Feedback, dialog_parent: QWidget, parent: QObject | None = None
    ) -> None:
        super().__init__(parent)
        self.state, self.feedback, self.dialog_parent = state, feedback, dialog_parent
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="lipsync-export")
        self._job: Future[list[Path]] | None = None
        self._poll = QTimer(self)
        self._poll.setInterval(EXPORT_POLL_MS)
        self._poll.timeout.connect(self._progress)

    def current_track(self, method: str | None = None) -> WeightTrack:
        """The WeightTrack of ``method`` (default: the current one) with the current parameters."""
        state = self.state
        results, audio, pipeline = state.results, state.audio, state.pipeline
        if pipeline is None or results is None or audio is None:
            raise LipsyncError("nothing to export yet: open and convert an audio file first")
        method = method or state.method
        config: ConvertConfig = dataclasses.replace(state.convert_config, method=method)
        conversion = Conversion(method, results.fps, results.pca[method], results.weights[method])
        return pipeline.track(conversion, audio, config)

    def _export_job(
        self, fps: float | None, method: str | None, paths: dict[str, str | Path]
    ) -> Callable[[], list[Path]]:
        """The export as a job for any thread (``pipeline.export.export_clip``): at the clip's own
        rate the results on screen are written; at another rate the clip is converted and solved
        at that rate, as ``lipsync convert --fps`` does. Raises before the job when the formats,
        the rate or the results are not there to export."""
        check_export_formats(paths)
        if fps is not None:
            check_fps(fps)
        track = self.current_track(method)  # raises when there is nothing to export
        pipeline, audio = self.state.pipeline, self.state.audio
        assert pipeline is not None and audio is not None
        config = self.state.convert_config
        return lambda: export_clip(pipeline, track, audio, paths, fps=fps, config=config)

    def export(
        self, *, fps: float | None = None, method: str | None = None, **paths: str | Path
    ) -> list[Path]:
        """Write the current track in the given formats (keywords json, fbx, gltf, csv), now."""
        return self._export_job(fps, method, paths)()

    def open_dialog(self) -> None:
        """Ask for formats, file name, rate and method, then export in the background."""
        state, results = self.state, self.state.results
        if results is None:
            self.feedback.error("nothing to export yet: open and convert an audio file first")
            return
        dialog = ExportDialog(
            self.dialog_parent,
            Path(state.audio_path).with_suffix(""),
            results.fps,
            [m for m in results.weights if m != "truth"],
            state.method,
        )
        if dialog.exec() != QDialog.DialogCode.Accepted:
            return
        if not dialog.stem.text().strip():
            self.feedback.error("nothing exported: give a file name for the export")
            return
        paths = dialog.paths()
        if not paths:
            self.feedback.error("nothing exported: tick at least one format")
            return
        self.in_background(fps=dialog.fps(), method=dialog.method(), **paths)

    def in_background(self, *, fps: float, method: str, **paths: Path) -> bool:
        """Write the exports on the owned thread (an hour of track takes seconds) and say when
        they are done (``finished``); False, with a message, when it cannot start."""
        if self._job is not None and not self._job.done():
            self.feedback.error("an export is still being written; wait for it to finish")
            return False
        try:
            job = self._export_job(fps, method, dict(paths))
        except LipsyncError as exc:
            self.feedback.error(str(exc))
            self.finished.emit([], str(exc))
            return False
        self._job = self._executor.submit(job)
        self.feedback.status(f"exporting {', '.join(p.name for p in paths.values())}…")
        self._poll.start()
        return True

    def _progress(self) -> None:
        future = self._job
        if future is None or not future.done():
            return
        self._poll.stop()
        self._job = None
        try:
            written = future.result()
        except LipsyncError as exc:
            self.feedback.error(str(exc))
            self.finished.emit([], str(exc))
            return
        except Exception as exc:  # noqa: BLE001 - anything else is a bug, told, not lost on stderr
            logger.exception("export failed")
            self.feedback.error(f"the export failed unexpectedly: {exc}; see the log file")
            self.finished.emit([], str(exc))
            return
        self.feedback.status("wrote " + ", ".join(str(p) for p in written), 10000)
        self.finished.emit(list(written), "")

    def shutdown(self) -> None:
        """Finish an export in flight, then end the thread: exports are all-or-nothing, and
        finishing one beats leaving it half-staged."""
        if self._job is not None:
            wait([self._job])
            self._progress()
        self._executor.shutdown(wait=True)


class ExportDialog(QDialog):
    """Pick formats, destination, rate and method for an export."""

    def __init__(self, parent: QWidget, stem: Path, fps: float, methods: list[str], method: str) -> None:
        super().__init__(parent)
        self.setWindowTitle("Export")
        layout = QVBoxLayout(self)
        form = QFormLayout()
        self.stem = QLineEdit(str(stem))
        browse = QPushButton("…")
        browse.clicked.connect(self._browse)
        row = QWidget()
        h = QHBoxLayout(row)
        h.setContentsMargins(0, 0, 0, 0)
        h.addWidget(self.stem, 1)
        h.addWidget(browse)
        form.addRow("File name (no suffix)", row)
        self.formats = {f: QCheckBox(f"{f.upper()} ({suffix})") for f, suffix in EXPORT_SUFFIX.items()}
        self.formats["json"].setChecked(True)
        for box in self.formats.values():
            form.addRow(box)
        self.rate = QComboBox()
        self.rate.addItems([f"{r:g}" for r in EXPORT_FPS])
        self.rate.setCurrentText(f"{fps:g}" if f"{fps:g}" in [f"{r:g}" for r in EXPORT_FPS] else "30")
        form.addRow("Frame rate", self.rate)
        self.methods = QComboBox()
        self.methods.addItems(methods)
        self.methods.setCurrentText(method)
        form.addRow("Method", self.methods)
        layout.addLayout(form)
        buttons = QDialogButtonBox(
            QDialogButtonBox.StandardButton.Ok | QDialogButtonBox.StandardButton.Cancel
        )
        buttons.accepted.connect(self.accept)
        buttons.rejected.connect(self.reject)
        layout.addWidget(buttons)

    def _browse(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Export to", self.stem.text())
        if path:
            self.stem.setText(str(Path(path).with_suffix("")))

    def paths(self) -> dict[str, Path]:
        stem = Path(self.stem.text())
        return {
            f: stem.with_name(stem.name + EXPORT_SUFFIX[f])
            for f, box in self.formats.items()
            if box.isChecked()
        }

    def fps(self) -> float:
        return float(self.rate.currentText())

    def method(self) -> str:
        return self.methods.currentText()
