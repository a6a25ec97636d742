"""The main window: head view over the plots, the control panel docked at the right.

The window lays out the widgets, builds the menus, shows errors, and wires state changes to
conversion requests (with frozen configs) and their results back into the state. Each other
job is a controller of its own, which the window's public methods delegate to:

- ``loading.LoadingController``: models, heads (loaded on a thread) and audio files
- ``playback.PlaybackController``: the player, the audio clock, seeking, the device pickers
- ``recording.RecordingController``: the recorder, live conversion and its readouts
- ``training.TrainingController``: switching L and training a new one
- ``export.ExportController``: the export job and its dialog
- ``voice.VoiceController``: calibrating the model to a voice, and its voice files
- ``stream.StreamController``: the Stream panel's sender, fed live and playback frames
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from PySide6.QtCore import QPoint, QSettings, Qt, QTimer, Signal
from PySide6.QtGui import (
    QAction,
    QCloseEvent,
    QDragEnterEvent,
    QDropEvent,
    QImage,
    QKeySequence,
    QPainter,
    QShowEvent,
)
from PySide6.QtWidgets import QDockWidget, QLabel, QMainWindow, QScrollArea, QSplitter, QWidget

from lipsync_studio.core.track import WeightTrack
from lipsync_studio.io.audio import Audio
from lipsync_studio.io.audio_device import Player, Recorder, RecordingStats
from lipsync_studio.pipeline.pipeline import Pipeline
from lipsync_studio.ui.controls import ControlsPanel
from lipsync_studio.ui.export import ExportController
from lipsync_studio.ui.head_view import HeadView
from lipsync_studio.ui.loading import LoadingController
from lipsync_studio.ui.logging_setup import StatusLogBridge
from lipsync_studio.ui.new_speaker import NewSpeakerController
from lipsync_studio.ui.pacing import RedrawPacer
from lipsync_studio.ui.playback import PlaybackController
from lipsync_studio.ui.plots import PlotPanel
from lipsync_studio.ui.recording import RecordingController
from lipsync_studio.ui.settings import Settings
from lipsync_studio.ui.state import AppState, ClipResult
from lipsync_studio.ui.stream import StreamController
from lipsync_studio.ui.training import TrainingController
from lipsync_studio.ui.voice import VoiceController
from lipsync_studio.ui.workers import (
    ConvertRequest,
    LiveWorker,
    PipelineWorker,
    RetrainWorker,
    SolveRequest,
    freeze_startup_objects,
    share_gil_with_the_gui,
)

logger = logging.getLogger(__name__)

CLOCK_MS = 16
"""Playhead refresh: about 60 Hz, each tick reading the audio clock."""
HEAD_SHARE, PLOTS_SHARE = 45, 55
"""How the window's height is split at first between the heads and the plots."""


class MainWindow(QMainWindow):
    """Lipsync Studio's window.

    Parameters
    ----------
    model, head : files to load (the bundled ones by default), on a thread: ``pipeline`` is
        None until ``pipelineLoaded``
    settings : QSettings to remember things in (the user's by default)
    retrain_options : extra keyword arguments for ``ensure_history`` (e.g. a cache folder)

    Signals
    -------
    resultsDrawn() : the head view drew a frame of the newest results
    trainingDone(int) : a new L is ready
    exportFinished(list, str) : an export from the dialog ended: the paths written, or an error
    pipelineLoaded() : a model and head were loaded and are now the window's
    """

    resultsDrawn = Signal()
    trainingDone = Signal(int)
    exportFinished = Signal(object, str)
    pipelineLoaded = Signal()

    def __init__(
        self,
        *,
        model: str | None = None,
        head: str | None = None,
        settings: QSettings | None = None,
        retrain_options: dict[str, object] | None = None,
        parent: QWidget | None = None,
    ) -> None:
        super().__init__(parent)
        self.setWindowTitle("Lipsync Studio")
        self.setAcceptDrops(True)
        self.state = AppState(self)
        self.settings = Settings(settings)
        self.retrain_options = retrain_options or {}
        self.pipeline: Pipeline | None = None
        self.audio: Audio | None = None
        self.errors: list[str] = []
        self._generation = 0
        self._result_generation = -1
        self._solve_generation = 0
        self._drawn_generation = -1

        self.pacer = RedrawPacer(self)
        self.head_view = HeadView()
        self.plots = PlotPanel(self.state, pacer=self.pacer)
        self.controls = ControlsPanel(self.state, self.show_error)
        self._build_layout()
        self._build_menus()

        share_gil_with_the_gui()
        self.worker = PipelineWorker(self)
        self.worker.converted.connect(self._converted)
        self.worker.solved.connect(self._solved)
        self.worker.failed.connect(self.show_error)
        self.worker.busy.connect(lambda b: self.status_label.setText("working…" if b else ""))
        self.worker.warmedUp.connect(freeze_startup_objects)
        self.worker.start()
        self.log_bridge = StatusLogBridge(self)
        self.log_bridge.record.connect(lambda text: self.statusBar().showMessage(text, 8000))

        cache_dir = self.retrain_options.get("cache_dir")
        self.loading = LoadingController(self, Path(cache_dir) if cache_dir is not None else None)  # type: ignore[arg-type]
        self.loading.pipelineLoaded.connect(self.pipelineLoaded)
        self.playback = PlaybackController(self)
        self.recording = RecordingController(self)
        self.stream = StreamController(self)
        self.training = TrainingController(self, self.retrain_options)
        self.training.trainingDone.connect(self.trainingDone)
        self.exporter = ExportController(self)
        self.exporter.finished.connect(self.exportFinished)
        self.voice = VoiceController(self)
        self.voice.add_menu(self.menuBar())
        self.new_speaker = NewSpeakerController(self)

        self.clock = QTimer(self)
        self.clock.setInterval(CLOCK_MS)
        self.clock.timeout.connect(self._tick)
        self.clock.start()

        s = self.state
        s.conversionChanged.connect(self.request_convert)
        s.solverChanged.connect(self.request_solve)
        # New results or layouts redraw the head on its own pacer tick, after the plots; the
        # playhead (audio clock) redraws it at once.
        s.compareChanged.connect(lambda _: self.pacer.schedule("head", self._show_results))
        s.resultsChanged.connect(lambda: self.pacer.schedule("head", self._show_results))
        s.positionChanged.connect(lambda _: self._show_frame())
        s.liveFrame.connect(lambda w: self.head_view.set_frame([w], ["live"]))
        self.head_view.frameDrawn.connect(self._frame_drawn)
        self.head_view.glFailed.connect(self.show_error)
        self.head_view.filesDropped.connect(self.open_dropped)
        self.plots.seekRequested.connect(self.seek)
        c = self.controls
        c.open_button.clicked.connect(self.choose_audio)
        c.model_button.clicked.connect(self.choose_model)
        c.head_button.clicked.connect(self.choose_head)

        self.load_pipeline(model, head)
        self.controls.sync()
        self.refresh_devices()
        geometry, window_state = self.settings.geometry()
        if geometry is not None:
            self.restoreGeometry(geometry)
        if window_state is not None:
            self.restoreState(window_state)
        self._recent_menu_update()

    # -- layout and menus ----------------------------------------------------------------------
    def _build_layout(self) -> None:
        splitter = QSplitter(Qt.Orientation.Vertical)
        splitter.addWidget(self.head_view)
        splitter.addWidget(self.plots)
        splitter.setStretchFactor(0, 5)
        splitter.setStretchFactor(1, 4)
        self.splitter = splitter
        self._split_done = False
        self.setCentralWidget(splitter)
        dock = QDockWidget("Controls", self)
        dock.setObjectName("controls-dock")
        scroll = QScrollArea()
        scroll.setWidget(self.controls)
        scroll.setWidgetResizable(True)
        scroll.setMinimumWidth(360)
        dock.setWidget(scroll)
        dock.setFeatures(QDockWidget.DockWidgetFeature.DockWidgetMovable)
        self.addDockWidget(Qt.DockWidgetArea.RightDockWidgetArea, dock)
        self.status_label = QLabel()
        self.statusBar().addPermanentWidget(self.status_label)

    def _build_menus(self) -> None:
        file_menu = self.menuBar().addMenu("&File")
        for text, key, slot in (
            ("&Open audio…", QKeySequence.StandardKey.Open, self.choose_audio),
            ("Open &model…", None, self.choose_model),
            ("Open &head…", None, self.choose_head),
            ("&Export…", QKeySequence("Ctrl+E"), self.export_dialog),
            ("&New speaker from videos…", None, lambda: self.new_speaker.open_dialog()),
        ):
            action = QAction(text, self)
            if key is not None:
                action.setShortcut(key)
            action.triggered.connect(slot)
            file_menu.addAction(action)
        self.recent_menu = file_menu.addMenu("Open &recent")
        file_menu.addSeparator()
        quit_action = QAction("&Quit", self)
        quit_action.setShortcut(QKeySequence.StandardKey.Quit)
        quit_action.triggered.connect(self.close)
        file_menu.addAction(quit_action)
        play_menu = self.menuBar().addMenu("&Playback")
        toggle = QAction("Play / pause", self)
        toggle.setShortcut(QKeySequence(Qt.Key.Key_Space))
        toggle.triggered.connect(lambda: self.controls.play_button.toggle())
        play_menu.addAction(toggle)
        refresh = QAction("Refresh devices", self)
        refresh.triggered.connect(lambda: self.refresh_devices(rescan=True))
        play_menu.addAction(refresh)

    def _recent_menu_update(self) -> None:
        self.recent_menu.clear()
        for path in self.settings.recent_files():
            action = QAction(path, self)
            action.triggered.connect(lambda _=False, p=path: self.open_audio(p))
            self.recent_menu.addAction(action)

    # -- errors --------------------------------------------------------------------------------
    def show_error(self, text: str) -> None:
        """Tell the user in the status bar (and the log); never only on stderr."""
        self.errors.append(text)
        logger.warning("%s", text)
        self.statusBar().showMessage(text, 15000)

    # -- what the controllers hold, as the window's own -----------------------------------------
    @property
    def player(self) -> Player | None:
        return self.playback.player

    @property
    def recorder(self) -> Recorder | None:
        return self.recording.recorder

    @property
    def live_worker(self) -> LiveWorker | None:
        return self.recording.live_worker

    @property
    def last_recording(self) -> RecordingStats | None:
        return self.recording.last_recording

    @property
    def retrain(self) -> RetrainWorker | None:
        return self.training.retrain

    # -- model, head, audio (loading.py) -------------------------------------------------------
    def load_pipeline(self, model: str | None = None, head: str | None = None) -> None:
        """Load a model and head on a thread; see ``LoadingController.load_pipeline``."""
        self.loading.load_pipeline(model, head)

    def choose_model(self) -> None:
        self.loading.choose_model()

    def choose_head(self) -> None:
        self.loading.choose_head()

    def choose_audio(self) -> None:
        self.loading.choose_audio()

    def open_audio(self, path: str | Path) -> bool:
        """Load and convert a clip on the worker; False (with a message) when it is no file."""
        return self.loading.open_audio(path)

    def open_dropped(self, paths: list[str]) -> None:
        self.loading.open_dropped(paths)

    def dragEnterEvent(self, event: QDragEnterEvent) -> None:
        if event.mimeData().hasUrls():
            event.acceptProposedAction()

    def dropEvent(self, event: QDropEvent) -> None:
        paths = [u.toLocalFile() for u in event.mimeData().urls() if u.isLocalFile()]
        if paths:
            event.acceptProposedAction()
            self.open_dropped(paths)

    # -- conversion ----------------------------------------------------------------------------
    def request_convert(self) -> None:
        if not self.state.audio_path:
            return
        if self.pipeline is None or self.loading.loading:
            self.loading.defer_convert()
            return
        self._generation += 1
        same_clip = self.audio is not None and self.audio.path == self.state.audio_path
        self.worker.request_convert(
            ConvertRequest(
                self._generation,
                self.pipeline,
                self.state.audio_path,
                self.state.convert_config,
                self.audio if same_clip else None,
            )
        )

    def request_solve(self) -> None:
        results = self.state.results
        if self.pipeline is None or results is None:
            return
        self._solve_generation += 1
        self.worker.request_solve(
            SolveRequest(
                self._solve_generation,
                self._result_generation,
                self.pipeline,
                dict(results.pca),
                self.state.solver,
            )
        )

    def _converted(self, generation: int, audio: Audio, result: ClipResult) -> None:
        if generation != self._generation:
            return
        self.audio = audio
        self._result_generation = generation
        # Only a clip that converted becomes the window's clip and a recent file.
        self.setWindowTitle(f"Lipsync Studio — {Path(audio.path).name}")
        self.settings.add_recent(str(audio.path))
        self._recent_menu_update()
        self.playback.keep_player_for(audio.samples)
        message = f"converted {Path(audio.path).name}: {audio.seconds:.2f} s, {result.n_frames} frames"

        def controls() -> None:
            self.controls.sync()
            self.statusBar().showMessage(message, 5000)

        # Each redraw on its own pacer tick: controls, waveform, PCA plot, weight plot, head.
        self.pacer.schedule("controls", controls)
        times, values = result.waveform
        self.pacer.schedule("plot-waveform", lambda: self.plots.set_waveform(times, values, audio.seconds))
        self.state.set_results(result)

    def _solved(self, generation: int, basis: int, weights: dict[str, np.ndarray]) -> None:
        if generation != self._solve_generation or basis != self._result_generation:
            return
        self.state.set_weights(weights)

    def _show_frame(self) -> bool:
        """Show the frame at the playhead; True when the head view will repaint for it."""
        if self.recorder is not None:
            return False
        weights = self.state.frame_weights()
        return bool(weights) and self.head_view.set_frame(weights, self.state.shown_methods())

    def _show_results(self) -> None:
        """Blend the head's meshes for new results now and draw them at the next pacer tick."""
        if self.recorder is None:
            self.head_view.prepare(self.state.frame_weights())
        self.pacer.schedule("head-draw", self._draw_results)

    def _draw_results(self) -> None:
        if not self._show_frame():
            # The head already shows this frame: the new results are on screen as they are.
            self._frame_drawn()

    def _frame_drawn(self) -> None:
        if self.state.results is not None and self._drawn_generation != self._result_generation:
            self._drawn_generation = self._result_generation
            self.resultsDrawn.emit()

    # -- L (training.py) -----------------------------------------------------------------------
    def choose_history(self, text: str) -> None:
        """Switch L: at once if the model has it, else train it on a worker (with progress)."""
        self.training.choose(text)

    def cancel_training(self) -> None:
        self.training.cancel()

    # -- playback (playback.py) and recording (recording.py) -----------------------------------
    def refresh_devices(self, rescan: bool = False) -> None:
        """Fill the device pickers; with ``rescan``, ask PortAudio to look again first."""
        self.playback.refresh_devices(rescan=rescan)

    def play(self) -> bool:
        """Play the clip from the playhead; False (with a message) if there is no device."""
        return self.playback.play()

    def stop_playback(self) -> None:
        self.playback.stop()

    def seek(self, seconds: float) -> None:
        self.playback.seek(seconds)

    def start_recording(self, path: str | Path | None = None) -> bool:
        """Record from the input device to a WAV in the user data folder, converting live."""
        return self.recording.start(path)

    def stop_recording(self) -> Path | None:
        """Stop, finish the WAV, and open it for offline conversion; returns its path."""
        return self.recording.stop()

    def _tick(self) -> None:
        self.playback.tick()
        self.recording.tick()

    # -- export (export.py) --------------------------------------------------------------------
    def current_track(self, method: str | None = None) -> WeightTrack:
        """The WeightTrack of ``method`` (default: the current one) with the current parameters."""
        return self.exporter.current_track(method)

    def export(
        self, *, fps: float | None = None, method: str | None = None, **paths: str | Path
    ) -> list[Path]:
        """Write the current track in the given formats (keywords json, fbx, gltf, csv), now."""
        return self.exporter.export(fps=fps, method=method, **paths)

    def export_dialog(self) -> None:
        self.exporter.open_dialog()

    def export_in_background(self, *, fps: float, method: str, **paths: Path) -> bool:
        """Write the exports on a thread and say when they are done (``exportFinished``)."""
        return self.exporter.in_background(fps=fps, method=method, **paths)

    # -- screenshot ----------------------------------------------------------------------------
    def grab_window(self) -> QImage:
        """The whole window as it looks, the GL head view included (``grab`` leaves it blank)."""
        image = self.grab().toImage()
        head = self.head_view.grab_frame()
        if not head.isNull():
            ratio = image.devicePixelRatio()
            head.setDevicePixelRatio(ratio)
            painter = QPainter(image)
            painter.drawImage(self.head_view.mapTo(self, QPoint(0, 0)), head)
            painter.end()
        return image

    # -- shutdown ------------------------------------------------------------------------------
    def showEvent(self, event: QShowEvent) -> None:
        super().showEvent(event)
        if not self._split_done:
            # Stretch factors only share space beyond the size hints, and the GL container hints
            # small: left alone, the heads got a fifth of the height, chins cut off.
            self._split_done = True
            total = max(self.splitter.height(), 2)
            head = int(total * HEAD_SHARE / (HEAD_SHARE + PLOTS_SHARE))
            self.splitter.setSizes([head, total - head])

    def closeEvent(self, event: QCloseEvent) -> None:
        self.shutdown()
        super().closeEvent(event)

    def shutdown(self) -> None:
        """Stop sound, threads and timers and save settings; safe to call twice."""
        if getattr(self, "_shut_down", False):
            return
        self._shut_down = True
        self.clock.stop()
        self.exporter.shutdown()
        self.voice.shutdown()
        self.recording.stop()
        self.playback.stop()
        self.stream.shutdown()
        self.training.shutdown()
        self.new_speaker.shutdown()
        self.loading.shutdown()
        self.worker.stop()
        self.settings.save_geometry(self.saveGeometry(), self.saveState())
        self.settings.save_devices(self.state.output_device, self.state.input_device)
        self.settings.save_parameters(self.state)
        self.log_bridge.detach()
        self.head_view.release_gl()
