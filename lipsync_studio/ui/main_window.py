"""The main window: head view over the plots, the control panel docked at the right.

It wires state changes to worker requests (with frozen configs), worker results back into the
state, and the audio clock (frames played) to the playhead. Errors go to the status bar.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor, wait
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
from PySide6.QtWidgets import (
    QCheckBox,
    QComboBox,
    QDialog,
    QDialogButtonBox,
    QDockWidget,
    QFileDialog,
    QFormLayout,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QMainWindow,
    QPushButton,
    QScrollArea,
    QSplitter,
    QVBoxLayout,
    QWidget,
)

from lipsync_studio.config import EXPORT_FPS, ConvertConfig
from lipsync_studio.core.track import WeightTrack
from lipsync_studio.errors import AudioDeviceError, LipsyncError
from lipsync_studio.io.audio import Audio
from lipsync_studio.io.audio_device import (
    Player,
    Recorder,
    RecordingStats,
    list_devices,
    recording_path,
    rescan_devices,
)
from lipsync_studio.pipeline.pipeline import Conversion, Pipeline
from lipsync_studio.pipeline.retrain import cached_histories, ensure_history
from lipsync_studio.ui.controls import ControlsPanel
from lipsync_studio.ui.head_view import HeadView
from lipsync_studio.ui.logging_setup import StatusLogBridge
from lipsync_studio.ui.pacing import RedrawPacer
from lipsync_studio.ui.plots import PlotPanel
from lipsync_studio.ui.settings import Settings
from lipsync_studio.ui.state import AppState, ClipResult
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
AUDIO_FILTER = "Audio (*.wav *.flac *.ogg *.mp3 *.m4a *.aiff);;All files (*)"
EXPORT_FORMATS: tuple[str, ...] = ("json", "fbx", "gltf", "csv")
EXPORT_SUFFIX = {"json": ".json", "fbx": ".fbx", "gltf": ".glb", "csv": ".csv"}
_EXPORTER = ThreadPoolExecutor(max_workers=1, thread_name_prefix="lipsync-export")
EXPORT_POLL_MS = 50
"""How often the window looks whether a background export is done."""
NO_OUTPUT = "no output sound device: playback is off (files still convert, render and export)"
NO_INPUT = "no input sound device: recording is off (connect a microphone, then Playback > Refresh devices)"


class MainWindow(QMainWindow):
    """Lipsync Studio's window.

    Parameters
    ----------
    model, head : files to load (the bundled ones by default)
    settings : QSettings to remember things in (the user's by default)
    retrain_options : extra keyword arguments for ``ensure_history`` (e.g. a cache folder)

    Signals
    -------
    resultsDrawn() : the head view drew a frame of the newest results
    trainingDone(int) : a new L is ready
    exportFinished(list, str) : an export from the dialog ended: the paths written, or an error
    """

    resultsDrawn = Signal()
    trainingDone = Signal(int)
    exportFinished = Signal(object, str)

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
        self.player: Player | None = None
        self.recorder: Recorder | None = None
        self.live_worker: LiveWorker | None = None
        self.retrain: RetrainWorker | None = None
        self.errors: list[str] = []
        self.last_recording: RecordingStats | None = None
        self._export: Future[list[Path]] | None = None
        self._export_poll = QTimer(self)
        self._export_poll.setInterval(EXPORT_POLL_MS)
        self._export_poll.timeout.connect(self._export_progress)
        self._generation = 0
        self._result_generation = -1
        self._solve_generation = 0
        self._drawn_generation = -1
        self._live_compute_ms = 0.0
        self._time_text = ""

        self.pacer = RedrawPacer(self)
        self.head_view = HeadView()
        self.plots = PlotPanel(self.state, pacer=self.pacer)
        self.controls = ControlsPanel(self.state, self.show_error)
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
        c.play_button.toggled.connect(self._play_toggled)
        c.record_button.toggled.connect(self._record_toggled)
        c.train_cancel.clicked.connect(self.cancel_training)
        c.history.activated.connect(lambda _: self.choose_history(c.history_text()))
        line = c.history.lineEdit()
        if line is not None:
            line.returnPressed.connect(lambda: self.choose_history(c.history_text()))
        c.model_button.clicked.connect(self.choose_model)
        c.head_button.clicked.connect(self.choose_head)
        c.output_device.currentTextChanged.connect(self._output_device)
        c.input_device.currentTextChanged.connect(lambda name: setattr(self.state, "input_device", name))

        self.load_pipeline(model, head)
        for text in self.settings.restore_parameters(self.state):
            self.show_error(text)
        self.controls.sync()
        self.refresh_devices()
        geometry, window_state = self.settings.geometry()
        if geometry is not None:
            self.restoreGeometry(geometry)
        if window_state is not None:
            self.restoreState(window_state)
        self._recent_menu_update()

    # -- menus ---------------------------------------------------------------------------------
    def _build_menus(self) -> None:
        file_menu = self.menuBar().addMenu("&File")
        for text, key, slot in (
            ("&Open audio…", QKeySequence.StandardKey.Open, self.choose_audio),
            ("Open &model…", None, self.choose_model),
            ("Open &head…", None, self.choose_head),
            ("&Export…", QKeySequence("Ctrl+E"), self.export_dialog),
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

    # -- model, head, audio --------------------------------------------------------------------
    def load_pipeline(self, model: str | None = None, head: str | None = None) -> bool:
        """Load a model and head (the bundled ones by default); False with a message on failure."""
        try:
            pipeline = Pipeline.load(model, head)
        except LipsyncError as exc:
            self.show_error(str(exc))
            return False
        for history in cached_histories(pipeline.model, self.retrain_options.get("cache_dir")):  # type: ignore[arg-type]
            try:
                ensure_history(pipeline.model, history, **self.retrain_options)  # type: ignore[arg-type]
            except LipsyncError as exc:
                self.show_error(str(exc))
        if self.state.results is not None and pipeline.names != self.state.names:
            # Results for another head's channels cannot be plotted or drawn on this one; the
            # clip is converted again below.
            self.state.results = None
        self.pipeline = pipeline
        self.worker.warm_up(pipeline)
        m = pipeline.model
        self.state.set_model_info(pipeline.names, m.methods, m.histories, m.history)
        if pipeline.head is not None:
            self.head_view.set_head(pipeline.head)
        self.controls.model_label.setText(
            Path(pipeline.model_path).name + f" ({m.kind}, L in {', '.join(map(str, m.histories)) or '-'})"
        )
        self.controls.head_label.setText(pipeline.head.name if pipeline.head else "none")
        self.controls.sync()
        if self.state.audio_path:
            self.request_convert()
        return True

    def choose_model(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open a model", "", "Models (*.npz)")
        if path:
            head = self.pipeline.head if self.pipeline else None
            self.load_pipeline(path, head.source if head is not None and head.source else None)

    def choose_head(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open a head", "", "Heads (*.npz *.glb *.gltf *.obj)")
        if path and self.pipeline is not None:
            self.load_pipeline(self.pipeline.model_path, path)

    def choose_audio(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open audio", "", AUDIO_FILTER)
        if path:
            self.open_audio(path)

    def open_audio(self, path: str | Path) -> bool:
        """Load and convert a clip on the worker; the head and plots follow when it is done.

        Returns False (with a message) when ``path`` is not a file.
        """
        path = str(path)
        if not Path(path).is_file():
            self.show_error(f"{path}: no such audio file")
            return False
        self.stop_playback()
        self.player = None
        self.audio = None  # the previous clip is not what Play should play any more
        self.setWindowTitle("Lipsync Studio")  # named after the clip once it has converted
        self.state.set_audio(path)
        self.request_convert()
        return True

    def dragEnterEvent(self, event: QDragEnterEvent) -> None:
        if event.mimeData().hasUrls():
            event.acceptProposedAction()

    def dropEvent(self, event: QDropEvent) -> None:
        paths = [u.toLocalFile() for u in event.mimeData().urls() if u.isLocalFile()]
        if paths:
            event.acceptProposedAction()
            self.open_dropped(paths)

    def open_dropped(self, paths: list[str]) -> None:
        """Open the first dropped file (on the window or the head area); say so if more came."""
        if self.open_audio(paths[0]) and len(paths) > 1:
            self.statusBar().showMessage(
                f"opened {Path(paths[0]).name}; {len(paths) - 1} more dropped file(s) ignored "
                "(use `lipsync convert` for many files)",
                10000,
            )

    # -- conversion ----------------------------------------------------------------------------
    def request_convert(self) -> None:
        if self.pipeline is None or not self.state.audio_path:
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
        if self.player is None or self.player.samples is not audio.samples:
            self.stop_playback()
            self.player = None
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

    # -- L -------------------------------------------------------------------------------------
    def choose_history(self, text: str) -> None:
        """Switch L: at once if the model has it, else train it on a worker (with progress)."""
        if self.pipeline is None or not text:
            return
        try:
            history = int(text)
        except ValueError:
            self.show_error(f"L must be a whole number, got {text!r}")
            return
        if history < 1:
            self.show_error(f"L must be at least 1, got {history}")
            return
        if history in self.pipeline.model.histories:
            self.state.set_history(history)
            self.controls.sync()
            return
        if self.retrain is not None:
            self.show_error(f"already training L={self.retrain.history}; wait or cancel it first")
            return
        self.retrain = RetrainWorker(self.pipeline, history, self, **self.retrain_options)
        self.retrain.progress.connect(self.controls.show_training)
        self.retrain.trained.connect(self._trained)
        self.retrain.failed.connect(self._training_failed)
        self.retrain.cancelled.connect(self._training_cancelled)
        self.retrain.finished.connect(self._training_finished)
        self.controls.show_training("starting", 0, 1)
        self.statusBar().showMessage(f"training a principal GMM for L={history} in the background…")
        self.retrain.start()

    def cancel_training(self) -> None:
        if self.retrain is not None:
            self.retrain.cancel()

    def _trained(self, history: int, trained: bool) -> None:
        self.state.add_history(history)
        self.state.set_history(history)
        self.controls.sync()
        self.statusBar().showMessage(
            f"L={history} {'trained and cached' if trained else 'loaded from cache'}", 8000
        )
        self.trainingDone.emit(history)

    def _training_failed(self, text: str) -> None:
        self.show_error(text)
        self.controls.sync()

    def _training_cancelled(self, history: int) -> None:
        self.statusBar().showMessage(f"training L={history} cancelled", 8000)
        self.controls.sync()

    def _training_finished(self) -> None:
        worker, self.retrain = self.retrain, None
        self.controls.hide_training()
        if worker is not None:
            worker.deleteLater()

    # -- playback ------------------------------------------------------------------------------
    def refresh_devices(self, rescan: bool = False) -> None:
        """Fill the device pickers; with ``rescan``, ask PortAudio to look again first (only
        while nothing plays or records, since that restarts PortAudio)."""
        try:
            if rescan:
                if self.recorder is not None or (self.player is not None and self.player.playing):
                    self.show_error("stop playback and recording before refreshing the devices")
                    return
                if self.player is not None:
                    self.player.close()
                    self.player = None
                rescan_devices()
            outputs = [d.name for d in list_devices("output")]
            inputs = [d.name for d in list_devices("input")]
        except AudioDeviceError as exc:
            outputs, inputs = [], []
            self.show_error(f"{exc}; playback and recording are off")
        saved_out, saved_in = self.settings.devices()
        self.controls.set_devices(outputs, inputs, saved_out, saved_in)
        self.state.output_device = self.controls.output_device.currentText()
        self.state.input_device = self.controls.input_device.currentText()
        self.controls.play_button.setEnabled(bool(outputs))
        self.controls.play_button.setToolTip("" if outputs else NO_OUTPUT)
        self.controls.record_button.setEnabled(bool(inputs))
        self.controls.record_button.setToolTip("" if inputs else NO_INPUT)
        if self.recorder is None:
            self.controls.latency.setText("" if inputs else NO_INPUT)
        missing = [text for text, found in ((NO_OUTPUT, outputs), (NO_INPUT, inputs)) if not found]
        if missing:
            self.statusBar().showMessage("; ".join(missing), 15000)
            logger.warning("%s", "; ".join(missing))

    def _output_device(self, name: str) -> None:
        self.state.output_device = name
        if self.player is not None:
            playing = self.player.playing
            self.stop_playback()
            self.player = None
            if playing:
                self.play()

    def _play_toggled(self, on: bool) -> None:
        if on:
            self.play()
        else:
            self.stop_playback()

    def play(self) -> bool:
        """Play the clip from the playhead; False (with a message) if there is no device."""
        if self.audio is None:
            self.show_error("open an audio file first")
            self._set_play_button(False)
            return False
        try:
            if self.player is None:
                self.player = Player(
                    self.audio.samples,
                    self.audio.sample_rate,
                    device=self.state.output_device or None,
                    loop=self.state.loop,
                )
            self.player.loop = self.state.loop
            if self.player.finished or self.state.position >= self.player.duration - 1e-3:
                self.state.set_position(0.0)
            self.player.seek(self.state.position)
            self.player.start()
        except (AudioDeviceError, LipsyncError) as exc:
            self.show_error(str(exc))
            self._set_play_button(False)
            return False
        self._set_play_button(True)
        return True

    def stop_playback(self) -> None:
        if self.player is not None:
            self.player.stop()
            self.state.set_position(self.player.position_seconds())
        self._set_play_button(False)

    def _set_play_button(self, on: bool) -> None:
        button = self.controls.play_button
        button.blockSignals(True)
        button.setChecked(on)
        button.setText("Pause" if on else "Play")
        button.blockSignals(False)

    def seek(self, seconds: float) -> None:
        duration = self.audio.seconds if self.audio is not None else 0.0
        t = float(np.clip(seconds, 0.0, max(duration, 0.0)))
        if self.player is not None:
            self.player.seek(t)
        self.state.set_position(t)

    def _tick(self) -> None:
        player = self.player
        if player is not None and player.device_lost:
            self.stop_playback()
            self.player = None
            self.show_error(
                f"playback stopped: the output device {player.device.name!r} went away; "
                "pick another output or use Playback > Refresh devices"
            )
        elif player is not None and player.playing:
            self.state.set_position(player.position_seconds())
        elif player is not None and self.controls.play_button.isChecked() and player.finished:
            self.stop_playback()
            self.state.set_position(player.duration)
        duration = self.audio.seconds if self.audio is not None else 0.0
        text = f"{self.state.position:.2f} / {duration:.2f} s"
        if text != self._time_text:
            self._time_text = text
            self.controls.time_label.setText(text)
        if self.recorder is not None:
            if self.recorder.device_lost:
                self._input_lost()
            else:
                self._update_record_readout()

    # -- recording -----------------------------------------------------------------------------
    def _record_toggled(self, on: bool) -> None:
        if on:
            self.start_recording()
        else:
            self.stop_recording()

    def start_recording(self, path: str | Path | None = None) -> bool:
        """Record from the input device to a WAV in the user data folder, converting live."""
        if self.pipeline is None or self.recorder is not None:
            return False
        from lipsync_studio.resources import user_data_dir

        target = Path(path) if path else recording_path(user_data_dir() / "recordings")
        config = self.state.convert_config
        if config.method == "trajectory":
            config = dataclasses.replace(config, method="proposed")
        try:
            session = self.pipeline.stream(config)
            recorder = Recorder(target, device=self.state.input_device or None)
            recorder.start()
        except LipsyncError as exc:
            self.show_error(f"{exc}; recording is off")
            self._set_record_button(False)
            return False
        self.recorder = recorder
        self.live_worker = LiveWorker(recorder, session, self)
        self.live_worker.frames.connect(self._live_frame)
        self.live_worker.failed.connect(self.show_error)
        self.live_worker.start()
        self._set_record_button(True)
        self.statusBar().showMessage(f"recording to {target}…")
        return True

    def _input_lost(self) -> None:
        """The input device went away mid-recording: keep the WAV so far, say so, and open it."""
        rec = self.recorder
        name = rec.device.name if rec is not None else "?"
        path = self.stop_recording()
        seconds = self.last_recording.seconds if path is not None and self.last_recording else 0.0
        where = f"the {seconds:.1f} s recorded so far are kept in {path}" if path else "nothing was kept"
        self.show_error(
            f"recording stopped: the input device {name!r} went away; {where}. "
            "Use Playback > Refresh devices to find it again"
        )

    def _live_frame(self, weights: np.ndarray, compute_ms: float) -> None:
        self._live_compute_ms = compute_ms
        self.state.liveFrame.emit(weights)

    def _update_record_readout(self) -> None:
        rec, live = self.recorder, self.live_worker
        if rec is None or live is None or self.pipeline is None:
            return
        self.controls.level.setValue(int(100 * min(rec.level, 1.0)))
        fc = self.pipeline.model.feature_config
        block_ms = 1000.0 * rec.blocksize / rec.sample_rate
        algorithmic_ms = 1000.0 * fc.win_length / fc.sample_rate
        compute_ms = 1000.0 * live.compute_seconds / max(live.blocks, 1)
        self.controls.latency.setText(
            f"block {block_ms:.0f} ms + device {1000 * rec.latency_seconds:.0f} ms, algorithmic "
            f"{algorithmic_ms:.0f} ms, compute {compute_ms:.1f} ms/block · xruns {rec.xruns} · "
            f"{rec.frames_written / rec.sample_rate:.1f} s"
        )

    def stop_recording(self) -> Path | None:
        """Stop, finish the WAV, and open it for offline conversion; returns its path."""
        rec, live = self.recorder, self.live_worker
        if rec is None:
            return None
        self.recorder = None
        try:
            stats = rec.stop()
        except AudioDeviceError as exc:
            self.show_error(str(exc))
            stats = None
        if live is not None:
            live.wait()
            self.live_worker = None
            live.deleteLater()
        self._set_record_button(False)
        self.controls.level.setValue(0)
        if stats is None:
            return None
        self.last_recording = stats
        self.statusBar().showMessage(
            f"recorded {stats.seconds:.2f} s to {stats.path} ({stats.xruns} xruns)", 10000
        )
        if stats.frames > 0:
            self.open_audio(stats.path)
        return stats.path

    def _set_record_button(self, on: bool) -> None:
        button = self.controls.record_button
        button.blockSignals(True)
        button.setChecked(on)
        button.setText("Stop recording" if on else "Record")
        button.blockSignals(False)

    # -- export --------------------------------------------------------------------------------
    def current_track(self, method: str | None = None) -> WeightTrack:
        """The WeightTrack of ``method`` (default: the current one) with the current parameters."""
        results, audio = self.state.results, self.audio
        if self.pipeline is None or results is None or audio is None:
            raise LipsyncError("nothing to export yet: open and convert an audio file first")
        method = method or self.state.method
        config: ConvertConfig = dataclasses.replace(self.state.convert_config, method=method)
        conversion = Conversion(method, results.fps, results.pca[method], results.weights[method])
        return self.pipeline.track(conversion, audio, config)

    def _export_job(
        self, fps: float | None, method: str | None, paths: dict[str, str | Path]
    ) -> Callable[[], list[Path]]:
        """The export as a job for any thread: at the clip's own rate the results on screen are
        written; at another rate the clip is converted and solved at that rate, so the files
        equal ``lipsync convert --fps`` with the same settings (not an interpolation)."""
        from lipsync_studio.io.export import write_exports
        from lipsync_studio.io.export.resample import check_fps

        unknown = set(paths) - set(EXPORT_SUFFIX)
        if unknown:
            raise LipsyncError(f"unknown export format(s): {', '.join(sorted(unknown))}")
        track = self.current_track(method)  # raises when there is nothing to export
        pipeline, audio = self.pipeline, self.audio
        assert pipeline is not None and audio is not None
        config: ConvertConfig = dataclasses.replace(self.state.convert_config, method=track.params["method"])
        rate = check_fps(fps) if fps is not None else track.fps

        def job() -> list[Path]:
            out = track
            if not math.isclose(rate, track.fps):
                at_rate = dataclasses.replace(config, fps=rate)
                out = pipeline.track(pipeline.convert_audio(audio, at_rate), audio, at_rate)
            return write_exports(
                out, pipeline.head,
                json=paths.get("json"), fbx=paths.get("fbx"), gltf=paths.get("gltf"), csv=paths.get("csv"),
            )  # fmt: skip

        return job

    def export(
        self, *, fps: float | None = None, method: str | None = None, **paths: str | Path
    ) -> list[Path]:
        """Write the current track in the given formats (keywords json, fbx, gltf, csv), now."""
        return self._export_job(fps, method, paths)()

    def export_dialog(self) -> None:
        if self.state.results is None:
            self.show_error("nothing to export yet: open and convert an audio file first")
            return
        dialog = ExportDialog(
            self,
            Path(self.state.audio_path).with_suffix(""),
            self.state.results.fps,
            [m for m in self.state.results.weights if m != "truth"],
            self.state.method,
        )
        if dialog.exec() != QDialog.DialogCode.Accepted:
            return
        if not dialog.stem.text().strip():
            self.show_error("nothing exported: give a file name for the export")
            return
        paths = dialog.paths()
        if not paths:
            self.show_error("nothing exported: tick at least one format")
            return
        self.export_in_background(fps=dialog.fps(), method=dialog.method(), **paths)

    def export_in_background(self, *, fps: float, method: str, **paths: Path) -> bool:
        """Write the exports on a thread (an hour of track takes seconds) and say when they are
        done (``exportFinished``); False, with a message, when it cannot start."""
        if self._export is not None and not self._export.done():
            self.show_error("an export is still being written; wait for it to finish")
            return False
        try:
            job = self._export_job(fps, method, dict(paths))
        except LipsyncError as exc:
            self.show_error(str(exc))
            self.exportFinished.emit([], str(exc))
            return False
        self._export = _EXPORTER.submit(job)
        self.statusBar().showMessage(f"exporting {', '.join(p.name for p in paths.values())}…")
        self._export_poll.start()
        return True

    def _export_progress(self) -> None:
        future = self._export
        if future is None or not future.done():
            return
        self._export_poll.stop()
        self._export = None
        try:
            written = future.result()
        except LipsyncError as exc:
            self.show_error(str(exc))
            self.exportFinished.emit([], str(exc))
            return
        except Exception as exc:  # noqa: BLE001 - anything else is a bug, told, not lost on stderr
            logger.exception("export failed")
            self.show_error(f"the export failed unexpectedly: {exc}; see the log file")
            self.exportFinished.emit([], str(exc))
            return
        self.statusBar().showMessage("wrote " + ", ".join(str(p) for p in written), 10000)
        self.exportFinished.emit(list(written), "")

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
        if self._export is not None:
            # Exports are all-or-nothing; finishing one beats leaving it half-staged.
            wait([self._export])
            self._export_progress()
        self.stop_recording()
        self.stop_playback()
        if self.retrain is not None:
            self.retrain.cancel()
            self.retrain.wait()
        self.worker.stop()
        self.settings.save_geometry(self.saveGeometry(), self.saveState())
        self.settings.save_devices(self.state.output_device, self.state.input_device)
        self.settings.save_parameters(self.state)
        self.log_bridge.detach()
        self.head_view.release_gl()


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
        self.formats = {f: QCheckBox(f"{f.upper()} ({EXPORT_SUFFIX[f]})") for f in EXPORT_FORMATS}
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
