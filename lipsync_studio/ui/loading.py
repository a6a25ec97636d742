"""Model, head and audio loading: pickers, drops, and a ``PipelineLoader`` thread that reads a
model, its head and its cached principal GMMs off the GUI thread. The main thread puts what it
reports into the app state; the newest request wins."""

from __future__ import annotations

import logging
from pathlib import Path

from PySide6.QtCore import QObject, QThread, Signal
from PySide6.QtWidgets import QFileDialog, QWidget

from lipsync_studio.core.gmm import JointGMM
from lipsync_studio.errors import LipsyncError
from lipsync_studio.pipeline.new_speaker import user_models
from lipsync_studio.pipeline.pipeline import Pipeline
from lipsync_studio.pipeline.retrain import load_cached_histories
from lipsync_studio.ui.feedback import Feedback
from lipsync_studio.ui.folders import UserFolders
from lipsync_studio.ui.state import AppState

logger = logging.getLogger(__name__)

AUDIO_FILTER = "Audio (*.wav *.flac *.ogg *.mp3 *.m4a *.aiff);;All files (*)"


class PipelineLoader(QThread):
    """Load one model and head, and the principal GMMs cached for that model, then report.

    Signals
    -------
    loaded(int, object, object) : request number, Pipeline, and its cached principal GMMs
        (dict L -> JointGMM; a cache file that cannot be read is logged and skipped)
    failed(int, str) : request number, a message a person can act on
    """

    loaded = Signal(int, object, object)
    failed = Signal(int, str)

    def __init__(
        self,
        request: int,
        model: str | None,
        head: str | None,
        cache_dir: Path | None,
        parent: QObject | None = None,
    ) -> None:
        super().__init__(parent)
        self.setObjectName("lipsync-pipeline-loader")
        self.request, self.model, self.head, self.cache_dir = request, model, head, cache_dir

    def run(self) -> None:
        try:
            pipeline = Pipeline.load(self.model, self.head)
            gmms = load_cached_histories(pipeline.model, self.cache_dir)
        except LipsyncError as exc:
            self.failed.emit(self.request, str(exc))
        except Exception as exc:  # noqa: BLE001 - shown to the user, logged with traceback
            logger.exception("loading %s failed", self.model)
            self.failed.emit(self.request, f"loading the model failed: {exc!r} (see the log file)")
        else:
            self.loaded.emit(self.request, pipeline, gmms)


class LoadingController(QObject):
    """Opens models, heads and audio into the state: pickers, drops, and a ``PipelineLoader``
    thread per model; the newest request wins.

    Parameters
    ----------
    state : the app state the loaded pipeline and the opened clip go to
    feedback : where errors and news go
    folders : the user's models (Model… opens there) and the cache of new L values
    dialog_parent : the widget the file pickers open over
    """

    def __init__(
        self,
        state: AppState,
        feedback: Feedback,
        folders: UserFolders,
        dialog_parent: QWidget,
        parent: QObject | None = None,
    ) -> None:
        super().__init__(parent)
        self.state, self.feedback, self.folders, self.dialog_parent = state, feedback, folders, dialog_parent
        self._request = 0
        self._loaders: set[PipelineLoader] = set()

    def load_pipeline(self, model: str | None = None, head: str | None = None) -> None:
        """Load a model and head (the bundled ones by default) on a thread; the state keeps its
        pipeline until the new one is ready, and keeps it with a message if loading fails."""
        self._request += 1
        self.state.set_loading(True)
        loader = PipelineLoader(self._request, model, head, self.folders.cache, self)
        loader.loaded.connect(self._loaded)
        loader.failed.connect(self._failed)
        loader.finished.connect(lambda: self._ended(loader))
        self._loaders.add(loader)
        loader.start()

    def open_model(self, model: str | Path) -> None:
        """Load another model onto the head shown now."""
        pipeline = self.state.trained_pipeline
        head = pipeline.head if pipeline is not None else None
        self.load_pipeline(str(model), head.source if head is not None and head.source else None)

    def _ended(self, loader: PipelineLoader) -> None:
        self._loaders.discard(loader)
        loader.deleteLater()

    def _failed(self, request: int, text: str) -> None:
        if request != self._request:
            return
        self.state.set_loading(False)
        self.feedback.error(text)

    def _loaded(self, request: int, pipeline: Pipeline, gmms: dict[int, JointGMM]) -> None:
        if request != self._request:
            return  # a newer choice is on its way
        proposed = pipeline.model.proposed
        for history, gmm in gmms.items():
            try:
                if proposed is not None:
                    proposed.add_principal(history, gmm)
            except LipsyncError as exc:
                self.feedback.error(f"cached L={history} not used: {exc}")
        self.state.set_pipeline(pipeline)

    def choose_model(self) -> None:
        # The picker opens on the user's own models (those File > New speaker made), if any.
        mine = user_models(self.folders.data)
        folder = str(mine[0].parent) if mine else ""
        path, _ = QFileDialog.getOpenFileName(self.dialog_parent, "Open a model", folder, "Models (*.npz)")
        if path:
            self.open_model(path)

    def choose_head(self) -> None:
        path, _ = QFileDialog.getOpenFileName(
            self.dialog_parent, "Open a head", "", "Heads (*.npz *.glb *.gltf *.obj)"
        )
        pipeline = self.state.trained_pipeline
        if path and pipeline is not None:
            self.load_pipeline(pipeline.model_path, path)

    def choose_audio(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self.dialog_parent, "Open audio", "", AUDIO_FILTER)
        if path:
            self.open_audio(path)

    def open_audio(self, path: str | Path) -> bool:
        """Open a clip; the worker converts it and the head and plots follow when it is done.

        Returns False (with a message) when ``path`` is not a file.
        """
        path = str(path)
        if not Path(path).is_file():
            self.feedback.error(f"{path}: no such audio file")
            return False
        self.state.set_audio(path)
        return True

    def open_dropped(self, paths: list[str]) -> None:
        """Open the first dropped file (on the window or the head area); say so if more came."""
        if self.open_audio(paths[0]) and len(paths) > 1:
            self.feedback.status(
                f"opened {Path(paths[0]).name}; {len(paths) - 1} more dropped file(s) ignored "
                "(use `lipsync convert` for many files)",
                10000,
            )

    def shutdown(self) -> None:
        """Wait for loads in flight; what they read is dropped."""
        self._request += 1
        self.state.set_loading(False)
        for loader in list(self._loaders):
            loader.wait()
