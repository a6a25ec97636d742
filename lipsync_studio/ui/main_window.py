"""The main window: the head view over the plots, the control panel docked at the right, the
menus, the status bar and the title.

The window lays out the widgets, builds the menus and puts the app together: one ``AppState``
(the parameters, the model, the clip, its results, the microphone) and a controller for each
job, each given the state, its own section of the control panel and the services it needs,
never the window:

- ``conversion.ConversionController``: conversion and re-solving requests, and their results
- ``display.HeadDisplay``: the head view follows the state (playhead, results, live frames)
- ``loading.LoadingController``: models, heads (loaded on a thread) and audio files
- ``playback.PlaybackController``: the player, the audio clock, seeking, the device lists
- ``recording.RecordingController``: the recorder, live conversion and its readouts
- ``training.TrainingController``: switching L and training a new one
- ``export.ExportController``: the export job and its dialog
- ``voice.VoiceController``: calibrating the model to a voice, and its voice files
- ``stream.StreamController``: the Stream panel's sender, fed live and playback frames
- ``new_speaker.NewSpeakerController``: File > New speaker from videos (adapt or train)

Where one job's result starts another's (a take recorded is streamed, a speaker made is
loaded), the window connects the two; no controller knows another.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

from PySide6.QtCore import QPoint, QSettings, Qt
from PySide6.QtGui import (
    QAction,
    QCloseEvent,
    QImage,
    QKeySequence,
    QPainter,
    QShowEvent,
)
from PySide6.QtWidgets import QDockWidget, QLabel, QMainWindow, QMenu, QScrollArea, QSplitter, QWidget

from lipsync_studio.io.audio import Audio
from lipsync_studio.ui.controls import ControlsPanel
from lipsync_studio.ui.conversion import ConversionController
from lipsync_studio.ui.display import HeadDisplay
from lipsync_studio.ui.drops import catch_drops
from lipsync_studio.ui.export import ExportController
from lipsync_studio.ui.feedback import Feedback
from lipsync_studio.ui.folders import UserFolders
from lipsync_studio.ui.head_view import HeadView
from lipsync_studio.ui.loading import LoadingController
from lipsync_studio.ui.logging_setup import StatusLogBridge
from lipsync_studio.ui.new_speaker import NewSpeakerController
from lipsync_studio.ui.pacing import RedrawPacer
from lipsync_studio.ui.playback import PlaybackController
from lipsync_studio.ui.plots import PlotPanel
from lipsync_studio.ui.recording import RecordingController
from lipsync_studio.ui.settings import Settings
from lipsync_studio.ui.state import AppState
from lipsync_studio.ui.stream import StreamController
from lipsync_studio.ui.training import TrainingController
from lipsync_studio.ui.voice import VoiceController
from lipsync_studio.ui.workers import PipelineWorker, freeze_startup_objects, share_gil_with_the_gui

logger = logging.getLogger(__name__)

TITLE = "Lipsync Studio"
Shortcut = QKeySequence | QKeySequence.StandardKey
HEAD_SHARE, PLOTS_SHARE = 45, 55
"""How the window's height is split at first between the heads and the plots."""


class MainWindow(QMainWindow):
    """Lipsync Studio's window.

    Parameters
    ----------
    model, head : files to load (the bundled ones by default), on a thread: ``state.pipeline``
        is None until ``state.pipelineChanged``
    settings : QSettings to remember things in (the user's by default)
    retrain_options : extra keyword arguments for ``ensure_history``; its ``cache_dir`` is where
        new L values are cached (``folders.cache``)
    """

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
        self.setWindowTitle(TITLE)
        self.setAcceptDrops(True)
        options = dict(retrain_options or {})
        cache = options.pop("cache_dir", None)
        self.folders = UserFolders(cache=Path(str(cache)) if cache is not None else None)
        self.state = AppState(self)
        self.settings = Settings(settings)
        self.feedback = Feedback(self)
        self.feedback.shown.connect(lambda text, ms: self.statusBar().showMessage(text, ms))
        self.log_bridge = StatusLogBridge(self)
        self.log_bridge.record.connect(lambda text: self.statusBar().showMessage(text, 8000))

        self.pacer = RedrawPacer(self)
        self.head_view = HeadView()
        self.plots = PlotPanel(self.state, pacer=self.pacer)
        self.controls = ControlsPanel(self.state, self.feedback.error)
        self._build_layout()
        for text in self.settings.restore_parameters(self.state):
            self.feedback.error(text)
        # Before any controller's slot: the remembered method and L join the first conversion.
        self.state.pipelineChanged.connect(self._restore_model_choices)

        share_gil_with_the_gui()
        self.worker = PipelineWorker(self)
        self.worker.busy.connect(lambda busy: self.status_label.setText("working…" if busy else ""))
        self.worker.warmedUp.connect(freeze_startup_objects)
        self.worker.start()
        self._build_controllers(options)
        self._build_menus()
        self._connect()

        self.loading.load_pipeline(model, head)
        self.playback.refresh_devices()
        geometry, window_state = self.settings.geometry()
        if geometry is not None:
            self.restoreGeometry(geometry)
        if window_state is not None:
            self.restoreState(window_state)
        self._recent_menu_update()

    def _build_controllers(self, retrain_options: dict[str, object]) -> None:
        s, c, feedback = self.state, self.controls, self.feedback
        self.conversion = ConversionController(s, self.worker, feedback, self.pacer, self)
        self.display = HeadDisplay(s, self.head_view, self.pacer, self)
        self.loading = LoadingController(s, feedback, self.folders, self, self)
        self.playback = PlaybackController(s, c.playback, feedback, self.settings, self)
        self.recording = RecordingController(s, c.recording, feedback, self.settings, self)
        self.stream = StreamController(s, c.stream, self.settings, self)
        self.training = TrainingController(
            s,
            c.conversion,
            feedback,
            cache_dir=self.folders.cache,
            retrain_options=retrain_options,
            parent=self,
        )
        self.exporter = ExportController(s, feedback, self, self)
        self.voice = VoiceController(s, c.voice, feedback, self, self)
        self.new_speaker = NewSpeakerController(s, feedback, self.folders, self, self)

    def _connect(self) -> None:
        """What one job starts in another, and the widgets outside the control panel."""
        s, c = self.state, self.controls
        c.playback.openRequested.connect(self.loading.choose_audio)
        c.model.modelRequested.connect(self.loading.choose_model)
        c.model.headRequested.connect(self.loading.choose_head)
        self.recording.liveStarted.connect(self.stream.follow_live)
        self.new_speaker.speakerMade.connect(lambda result: self.loading.open_model(result.model_path))
        self.head_view.glFailed.connect(self.feedback.error)
        self.head_view.filesDropped.connect(self.loading.open_dropped)
        # Files dropped on the window; the head area, a window of its own, catches its own.
        catch_drops(self).dropped.connect(self.loading.open_dropped)
        self.plots.seekRequested.connect(self.playback.seek)
        s.audioChanged.connect(lambda _: self.setWindowTitle(TITLE))  # named once it converts
        s.converted.connect(self._converted)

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

    def _add_actions(
        self, menu: QMenu, actions: list[tuple[str, Shortcut | None, Callable[[], object]]]
    ) -> None:
        for text, key, slot in actions:
            action = QAction(text, self)
            if key is not None:
                action.setShortcut(key)
            action.triggered.connect(slot)
            menu.addAction(action)

    def _build_menus(self) -> None:
        bar = self.menuBar()
        file_menu = bar.addMenu("&File")
        self._add_actions(
            file_menu,
            [
                ("&Open audio…", QKeySequence.StandardKey.Open, self.loading.choose_audio),
                ("Open &model…", None, self.loading.choose_model),
                ("Open &head…", None, self.loading.choose_head),
                ("&Export…", QKeySequence("Ctrl+E"), self.exporter.open_dialog),
                ("&New speaker from videos…", None, lambda: self.new_speaker.open_dialog()),
            ],
        )
        self.recent_menu = file_menu.addMenu("Open &recent")
        file_menu.addSeparator()
        self._add_actions(file_menu, [("&Quit", QKeySequence.StandardKey.Quit, self.close)])
        self._add_actions(
            bar.addMenu("&Playback"),
            [
                ("Play / pause", QKeySequence(Qt.Key.Key_Space), self.controls.playback.toggle_play),
                ("Refresh devices", None, lambda: self.playback.refresh_devices(rescan=True)),
            ],
        )
        v = self.voice
        self._add_actions(
            bar.addMenu("&Voice"),
            [
                ("&Calibrate to this voice from files…", None, v.choose_files),
                ("Calibrate from 20 s of the &microphone", None, lambda: v.calibrate_from_microphone()),
                ("&Save voice…", None, v.choose_save),
                ("&Load voice…", None, v.choose_load),
                ("C&lear calibration", None, v.clear),
            ],
        )

    def _recent_menu_update(self) -> None:
        self.recent_menu.clear()
        for path in self.settings.recent_files():
            action = QAction(path, self)
            action.triggered.connect(lambda _=False, p=path: self.loading.open_audio(p))
            self.recent_menu.addAction(action)

    def _converted(self, audio: Audio) -> None:
        # Only a clip that converted names the window and becomes a recent file.
        self.setWindowTitle(f"{TITLE} — {Path(audio.path).name}")
        self.settings.add_recent(str(audio.path))
        self._recent_menu_update()

    def _restore_model_choices(self) -> None:
        """The first model is loaded: the remembered method and L, if it offers them."""
        self.state.pipelineChanged.disconnect(self._restore_model_choices)
        for text in self.settings.restore_model_choices(self.state):
            self.feedback.error(text)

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

    # -- showing and shutting down ------------------------------------------------------------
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
        self.settings.save_parameters(self.state)
        self.log_bridge.detach()
        self.head_view.release_gl()
