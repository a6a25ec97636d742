"""Model, head and audio loading: pickers, drops, recent files, and a ``PipelineLoader`` thread
that reads a model, its head and its cached principal GMMs off the GUI thread. The main thread
installs what it reports; the newest request wins."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

from PySide6.QtCore import QObject, QThread, Signal
from PySide6.QtWidgets import QFileDialog

from lipsync_studio.core.gmm import JointGMM
from lipsync_studio.errors import LipsyncError
from lipsync_studio.pipeline.new_speaker import user_models
from lipsync_studio.pipeline.pipeline import Pipeline
from lipsync_studio.pipeline.retrain import load_cached_histories

if TYPE_CHECKING:
    from lipsync_studio.ui.main_window import MainWindow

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
    """Opens models, heads and audio for the window.

    Signals
    -------
    pipelineLoaded() : a model and head were loaded and installed in the window
    """

    pipelineLoaded = Signal()

    def __init__(self, window: MainWindow, cache_dir: Path | None) -> None:
        super().__init__(window)
        self.window = window
        self.cache_dir = cache_dir
        self._request = 0
        self._loaders: set[PipelineLoader] = set()
        self._restored = False
        self._waiting = False
        self._convert_waiting = False

    @property
    def loading(self) -> bool:
        """A load is in flight: conversions wait for its pipeline."""
        return self._waiting

    def load_pipeline(self, model: str | None = None, head: str | None = None) -> None:
        """Load a model and head (the bundled ones by default) on a thread; the window keeps its
        pipeline until the new one is ready, and keeps it with a message if loading fails."""
        self._request += 1
        self._waiting = True
        loader = PipelineLoader(self._request, model, head, self.cache_dir, self)
        loader.loaded.connect(self._loaded)
        loader.failed.connect(self._failed)
        loader.finished.connect(lambda: self._ended(loader))
        self._loaders.add(loader)
        loader.start()

    def defer_convert(self) -> None:
        """A conversion asked for while loading: it runs when the load ends either way."""
        self._convert_waiting = True

    def _ended(self, loader: PipelineLoader) -> None:
        self._loaders.discard(loader)
        loader.deleteLater()

    def _failed(self, request: int, text: str) -> None:
        if request != self._request:
            return
        self._waiting = False
        w = self.window
        w.show_error(text)
        if self._convert_waiting:
            self._convert_waiting = False
            w.request_convert()

    def _loaded(self, request: int, pipeline: Pipeline, gmms: dict[int, JointGMM]) -> None:
        if request != self._request:
            return  # a newer choice is on its way
        self._waiting = False
        w, state = self.window, self.window.state
        proposed = pipeline.model.proposed
        for history, gmm in gmms.items():
            try:
                if proposed is not None:
                    proposed.add_principal(history, gmm)
            except LipsyncError as exc:
                w.show_error(f"cached L={history} not used: {exc}")
        if state.results is not None and pipeline.names != state.names:
            # Results for another head's channels cannot be plotted or drawn on this one; the
            # clip is converted again below.
            state.results = None
        w.pipeline = pipeline
        w.voice.model_loaded(pipeline)
        w.worker.warm_up(pipeline)
        m = pipeline.model
        state.set_model_info(pipeline.names, m.methods, m.histories, m.history)
        if not self._restored:
            # Saved parameters are checked against what the first model offers.
            self._restored = True
            for text in w.settings.restore_parameters(state):
                w.show_error(text)
        if pipeline.head is not None:
            w.head_view.set_head(pipeline.head)
        w.controls.model_label.setText(
            Path(pipeline.model_path).name + f" ({m.kind}, L in {', '.join(map(str, m.histories)) or '-'})"
        )
        w.controls.head_label.setText(pipeline.head.name if pipeline.head else "none")
        w.controls.sync()
        self._convert_waiting = False
        if state.audio_path:
            w.request_convert()
        self.pipelineLoaded.emit()

    def choose_model(self) -> None:
        w = self.window
        # The picker opens on the user's own models (those File > New speaker made), if any.
        mine = user_models(w.new_speaker.data_dir)
        folder = str(mine[0].parent) if mine else ""
        path, _ = QFileDialog.getOpenFileName(w, "Open a model", folder, "Models (*.npz)")
        if path:
            head = w.pipeline.head if w.pipeline else None
            self.load_pipeline(path, head.source if head is not None and head.source else None)

    def choose_head(self) -> None:
        w = self.window
        path, _ = QFileDialog.getOpenFileName(w, "Open a head", "", "Heads (*.npz *.glb *.gltf *.obj)")
        if path and w.pipeline is not None:
            self.load_pipeline(w.pipeline.model_path, path)

    def choose_audio(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self.window, "Open audio", "", AUDIO_FILTER)
        if path:
            self.open_audio(path)

    def open_audio(self, path: str | Path) -> bool:
        """Load and convert a clip on the worker; the head and plots follow when it is done.

        Returns False (with a message) when ``path`` is not a file.
        """
        w = self.window
        path = str(path)
        if not Path(path).is_file():
            w.show_error(f"{path}: no such audio file")
            return False
        w.playback.forget_player()
        w.audio = None  # the previous clip is not what Play should play any more
        w.setWindowTitle("Lipsync Studio")  # named after the clip once it has converted
        w.state.set_audio(path)
        w.request_convert()
        return True

    def open_dropped(self, paths: list[str]) -> None:
        """Open the first dropped file (on the window or the head area); say so if more came."""
        if self.open_audio(paths[0]) and len(paths) > 1:
            self.window.statusBar().showMessage(
                f"opened {Path(paths[0]).name}; {len(paths) - 1} more dropped file(s) ignored "
                "(use `lipsync convert` for many files)",
                10000,
            )

    def shutdown(self) -> None:
        """Wait for loads in flight; what they read is dropped."""
        self._request += 1
        self._waiting = False
        for loader in list(self._loaders):
            loader.wait()
